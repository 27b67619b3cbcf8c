"""Predictions and their messages: ONE path for the runner and ``replay --predict-only``.

    p = Predictor(arm)
    items, offsets = p.encode(samples, t_mono_ns, wall_ns, cmd_kpa, measured_kpa, visual)
    # items[offsets[i]:offsets[i + 1]]: (topic, JSON bytes, log_time_ns, None) of row i

The runner's publisher calls :meth:`Predictor.encode` with one sample at a time, ``replay
--predict-only`` with thousands: the same rows give the same bytes (tested), clip notes
included. Topics: :data:`PREDICTION_TOPICS`.
"""

from armctl.predict.messages import (
    CLIP_NOTE_KPA,
    PREDICTION_TOPICS,
    VISUAL_RATE_HZ,
    Predictor,
    channel_names,
)

__all__ = ["CLIP_NOTE_KPA", "PREDICTION_TOPICS", "VISUAL_RATE_HZ", "Predictor", "channel_names"]
