"""Replaying logs: ``drive`` re-drives recorded commands on a backend (``armctl replay``),
``schedule`` rebuilds a log's commands into a ``Schedule``, ``predict_only`` recomputes a log's
predictions with another arm (``armctl replay --predict-only``)."""
