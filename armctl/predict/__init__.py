"""Predictions and their messages: ONE path for the runner and ``replay --predict-only``.

    p = Predictor(arm)
    items, offsets = p.encode(samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual)
    # items[offsets[i]:offsets[i + 1]]: (topic, message bytes, log_time_ns, None) of row i
    got = p.messages(...)   # the same by topic: structured arrays (CDR) or JSON bytes

The runner's publisher calls :meth:`Predictor.encode` with one sample at a time, ``replay
--predict-only`` with thousands: the same rows give the same bytes (tested), clip notes
events included. Topics: :data:`PREDICTION_TOPICS`; the binary ones' layouts:
:meth:`Predictor.layouts` (from :mod:`armctl.log.topics`).
"""

from armctl.predict.messages import (
    CLIP_NOTE_KPA,
    PREDICTION_TOPICS,
    VISUAL_RATE_HZ,
    Predictor,
    channel_names,
)

__all__ = ["CLIP_NOTE_KPA", "PREDICTION_TOPICS", "VISUAL_RATE_HZ", "Predictor", "channel_names"]
