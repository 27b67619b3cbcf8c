"""Messages framed as MCAP Message records, a whole topic's batch at once (bulk writers).

The prediction room hands over messages; the log room makes the records: a fixed-size binary
topic's messages (a structured array, :mod:`armctl.log.cdr`) are framed by one numpy
assignment, JSON messages (a list of bytes) with :func:`armctl.log.mcap_file.message_headers`,
JSON text not yet joined (:class:`armctl.predict.skeleton.Spliced`) by writing the headers
as the prefixes of its one copy.
Both give ``(body, offsets)`` for :meth:`armctl.log.writer.LogWriter.write_record_groups`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from armctl.log.mcap_file import message_headers

_OPCODE_MESSAGE = 0x05
_FIXED = 2 + 4 + 8 + 8  # channel, sequence, log time, publish time: the record length's rest
_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)  # a Message record's header (31 bytes, packed)


def frame(
    channel_id: int, first_sequence: int, log_times: Any, messages: np.ndarray | list[bytes] | Any
) -> tuple[bytes, np.ndarray]:
    """``(body, offsets)``: the m messages as Message records (publish time = log time,
    sequence numbers from ``first_sequence``), and the m + 1 record offsets in ``body``."""
    m = len(messages)
    times = np.asarray(log_times, dtype=np.int64).reshape(-1)
    seq = (first_sequence + np.arange(m, dtype=np.int64)) & 0xFFFFFFFF
    if isinstance(messages, np.ndarray):
        size = messages.dtype.itemsize
        rec_dtype = np.dtype([*_HEAD.descr, ("msg", f"V{size}")])
        rec = _headers(rec_dtype, channel_id, seq, times, size)
        rec["msg"] = np.ascontiguousarray(messages).view(np.dtype(("V", size)))
        return rec.tobytes(), np.arange(m + 1, dtype=np.int64) * rec.dtype.itemsize
    if not isinstance(messages, list):  # Spliced: its sizes, and join(the headers)
        sizes = np.asarray(messages.sizes, dtype=np.int64)
        head = _headers(_HEAD, channel_id, seq, times, sizes)
        offsets = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(sizes + _HEAD.itemsize, out=offsets[1:])
        return messages.join(head.view(np.uint8).reshape(m, _HEAD.itemsize)), offsets
    sizes = np.fromiter(map(len, messages), np.int64, m)
    heads = message_headers(channel_id, seq, times, sizes)
    parts: list[bytes] = [b""] * (2 * m)
    parts[0::2] = heads
    parts[1::2] = messages
    offsets = np.zeros(m + 1, dtype=np.int64)
    if m:
        np.cumsum(sizes + len(heads[0]), out=offsets[1:])
    return b"".join(parts), offsets


def _headers(dtype: np.dtype, channel_id: int, seq: Any, times: Any, sizes: Any) -> np.ndarray:
    """Records of ``dtype`` (the header's fields first) with their headers filled in, for
    messages of ``sizes`` bytes; every other byte is the caller's to set."""
    rec = np.empty(len(seq), dtype=dtype)
    rec["op"] = _OPCODE_MESSAGE
    rec["len"] = _FIXED + np.asarray(sizes, dtype=np.int64)
    rec["ch"] = channel_id
    rec["seq"] = seq
    rec["log"] = times
    rec["pub"] = times
    return rec
