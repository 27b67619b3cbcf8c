"""``armctl replay LOG --predict-only --arm FILE``: recompute every prediction, no hardware.

Copies every record of the source log except the prediction topics (``/prediction/*``,
``/tf``) into a new log, and writes new predictions from the RECORDED pressures with another
arm. The messages come from :class:`armctl.predict.Predictor`, the runner's own path, for
batches of thousands of samples: the same pressures give the bytes a run writes (tested).
Backbone (``/prediction/backbone``) and ``/tf`` are written at most at ``visual_rate_hz``
(default :data:`armctl.predict.VISUAL_RATE_HZ`, the runner's cap).
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from armctl.analysis.logdata import load_run, skipped_summary
from armctl.digest import sha256_file
from armctl.errors import InputError
from armctl.log.framing import frame
from armctl.log.reader import no_gc
from armctl.log.writer import LogWriter
from armctl.predict import PREDICTION_TOPICS, VISUAL_RATE_HZ, Predictor
from armctl.predict.messages import Deferred

MIN_VISUAL_RATE_HZ = 0.01  # --visual-rate at least (1e-300 Hz overflowed the sample step)
PREDICTION_PREFIXES = ("/prediction/", "/tf")
BATCH = 16384  # rows per batch: 8192 cost 3-5 % more CPU (per-batch numpy calls), 32768 no less
CHUNK_BYTES = 2 << 20  # a run's 1 MiB halves what a cut file loses; a bulk copy has no cut:
# half as many chunks to index and compress (9 % less time on the one-hour log)
AHEAD = 2  # batches predicted and not yet written (memory: a few MB each)


def _binary_sample(data: bytes, at: int) -> int:
    """The ``sample`` field (uint64 at ``at``) of a binary message."""
    if len(data) < at + 8:
        raise ValueError("message too short")
    return int.from_bytes(data[at : at + 8], "little")


def _sample_of(data: bytes) -> int:
    """The ``sample`` field of a JSON message (format 1)."""
    return int(orjson.loads(data)["sample"])


class _Rows:
    """The samples to predict (measured samples that have a command), encoded a batch at a
    time as the copy reaches them."""

    def __init__(self, data: Any, pred: Any, visual_every: int, batch: int) -> None:
        cs = data.command.sample
        ms = data.measured.sample
        pos: Any = np.minimum(np.searchsorted(cs, ms), max(len(cs) - 1, 0))
        has: Any = (cs[pos] == ms) if len(cs) else np.zeros(len(ms), dtype=bool)
        pos = pos[has]
        if len(pos) and has.all() and pos[-1] - pos[0] == len(pos) - 1:  # a run: views
            has, pos = slice(None), slice(int(pos[0]), int(pos[-1]) + 1)
        self.samples = ms[has]
        self.t_mono = data.command.t_mono_ns[pos]
        self.wall = data.measured.log_time_ns[has]
        self.cmd = data.command.values[pos]
        self.meas = data.measured.values[has]
        self.visual = self.samples % visual_every == 0
        self.row_of: dict[int, int] | None = None  # sample -> row, for messages() only
        self.pred = pred
        self.batch = batch
        self._start = -1
        self._items: list[Any] = []
        self._offsets: list[int] = []

    def write_all(self, w: Any, first_job: Any = None) -> int:
        """Every row's predictions, a batch at a time, to ``w``. This thread predicts; a
        second one writes the visual messages' text (:class:`Deferred`: the two cores
        share the work), frames each batch's messages as MCAP records and writes them for all
        topics at once (their chunks cut at the same rows), up to :data:`AHEAD` batches
        behind, so that neither waits for the other or for the compression. ``first_job()`` is
        the writing thread's first job (the copy of the recorded chunks, while the first
        batch is predicted). Returns the rows."""
        seq: dict[str, list[int]] = {}

        def head(topic: str, count: int) -> tuple[int, int]:
            """Sequence numbers are handed out here, ahead of the writes (same order)."""
            if topic not in seq:
                seq[topic] = list(w.next_sequence(topic))
            ch, first = seq[topic]
            seq[topic][1] += count
            return ch, first

        def frame_and_write(got: Any, heads: Any, sl: slice) -> None:
            wall = self.wall[sl]
            groups = []
            for tp, g in got.items():
                ch, first = heads[tp]
                msgs = g.messages.spliced() if isinstance(g.messages, Deferred) else g.messages
                body, offsets = frame(ch, first, wall[g.rows], msgs)
                groups.append((tp, body, offsets, wall[g.rows], g.rows))
            w.write_record_groups(groups, len(wall))

        n = len(self.samples)
        behind: deque[Future[Any]] = deque()
        with ThreadPoolExecutor(1, thread_name_prefix="armctl-render") as pool:
            if first_job is not None:
                behind.append(pool.submit(first_job))
            for a in range(0, n, self.batch):
                sl = slice(a, a + self.batch)
                got = self.pred.messages(*self._batch(sl))
                heads = {tp: head(tp, len(g.rows)) for tp, g in got.items()}
                behind.append(pool.submit(frame_and_write, got, heads, sl))  # in order
                while len(behind) > AHEAD or (behind and behind[0].done()):
                    behind.popleft().result()  # (its exception, if any)
            while behind:
                behind.popleft().result()
        return n

    def _batch(self, sl: slice) -> tuple[Any, ...]:
        """The encoder's arguments for rows ``sl``."""
        return (
            self.samples[sl], self.t_mono[sl], self.wall[sl], self.cmd[sl], self.meas[sl],
            self.visual[sl],
        )  # fmt: skip

    def messages(self, sample: int) -> list[Any]:
        """The prediction messages of ``sample`` (once; [] if it has none)."""
        if self.row_of is None:
            self.row_of = dict(zip(self.samples.tolist(), range(len(self.samples)), strict=True))
        r = self.row_of.pop(sample, None)
        if r is None:
            return []
        if not (0 <= r - self._start < len(self._offsets) - 1):
            a = (r // self.batch) * self.batch
            sl = slice(a, a + self.batch)
            self._items, self._offsets = self.pred.encode(*self._batch(sl))
            self._start = a
        k = r - self._start
        return self._items[self._offsets[k] : self._offsets[k + 1]]


def _pred_meta(topic: str, arm: Any) -> dict[str, str]:
    return {
        "source": "commanded" if "commanded" in topic else "measured",
        "units": "m (Foxglove)",
        "arm": str(arm.source),
    }


def _register_prediction(w: Any, pred: Any, topic: str, arm: Any) -> int:
    """Register a prediction topic as the runner does: binary ones with their layout."""
    lay = pred.layouts().get(topic)
    meta = _pred_meta(topic, arm)
    if lay is not None:
        return int(w.register_layout(topic, lay, metadata=meta))
    return int(w.register(topic, PREDICTION_TOPICS[topic], metadata=meta))


def _chunk_copy_plan(log: Any) -> list[tuple[Any, int]] | None:
    """``(ChunkIndex, channel id)`` of every chunk holding a recorded (non-prediction) topic,
    in file order, when each such chunk holds one channel (logs written since issue 11);
    None otherwise (older logs: copied message by message)."""
    if not log.indexed or log.truncated or log.skipped:  # damaged parts: never as stored
        return None
    names = {info.channel_id: tp for tp, info in log.topics().items()}
    plan = []
    for ci in log.chunk_index():  # in file order
        cids = list(ci.message_index_offsets)
        recorded = [c for c in cids if not names.get(c, "").startswith(PREDICTION_PREFIXES)]
        if not recorded:
            continue
        if len(cids) != 1:
            return None
        plan.append((ci, cids[0]))
    return plan


def _copy_and_predict(log: Any, topics: dict[str, Any], rows: _Rows, w: Any) -> int:
    """Older logs: every recorded message copied, each measured sample's predictions after
    it. Returns the samples predicted."""
    n_written = 0
    pending: list[tuple[str, bytes, int, int | None]] = []
    push, extend = pending.append, pending.extend
    copy_topics = [tp for tp in topics if not tp.startswith(PREDICTION_PREFIXES)]
    lay = log.layout("/pressure/measured")
    at = None if lay is None else lay.offsets["sample"]
    for m in log.iter_raw(copy_topics):
        if len(pending) >= 4096:
            w.write_encoded_many(pending)
            pending.clear()
        push((m.topic, m.data, m.log_time_ns, m.publish_time_ns))
        if m.topic == "/pressure/measured":
            try:
                s = _sample_of(m.data) if at is None else _binary_sample(m.data, at)
            except (ValueError, KeyError, TypeError, OverflowError, orjson.JSONDecodeError):
                continue  # a damaged message: copied, not re-predicted
            got = rows.messages(s)
            if got:
                extend(got)
                n_written += 1
    w.write_encoded_many(pending)
    return n_written


def predict_only(
    src: str | Path,
    out: str | Path,
    arm: Any,
    *,
    source_sha256: str | None = None,
    batch: int = BATCH,
    visual_rate_hz: float | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Write ``out``: the source log with every prediction recomputed by ``arm``: an arm,
    or a function that loads one (called on a thread while the source is read; its error,
    if any, is the one raised). ``source_sha256``: the source's, when known (else hashed in
    a thread meanwhile)."""
    with ThreadPoolExecutor(2, thread_name_prefix="armctl-predict-only") as pool, no_gc():
        # hashlib releases the GIL: the hash costs no time beside the predictions
        sha = pool.submit(sha256_file, src) if source_sha256 is None else None
        if callable(arm):  # e.g. an arm file's validation (pydantic) beside reading the log
            arm = pool.submit(arm)
        return _predict_only(src, out, arm, source_sha256 or "", batch, visual_rate_hz, force, sha)


def _predict_only(
    src: str | Path,
    out: str | Path,
    arm: Any,
    source_sha256: str,
    batch: int,
    visual_rate_hz: float | None,
    force: bool,
    sha: Any = None,
) -> dict[str, Any]:
    t_start = time.perf_counter()
    try:
        data, log = load_run(src, want_state=False, want_markers=False)
    finally:  # the arm's own error first (as before the log was read)
        if isinstance(arm, Future):
            arm = arm.result()
    if data.n_channels != int(arm.n_chambers):
        raise InputError(
            f"the log drives {data.n_channels} chambers but the arm has {arm.n_chambers}",
            field="--arm",
        )
    vis_rate = VISUAL_RATE_HZ if visual_rate_hz is None else float(visual_rate_hz)
    if not (np.isfinite(vis_rate) and vis_rate >= MIN_VISUAL_RATE_HZ):  # NaN fails it too
        raise InputError(
            f"must be a finite rate of at least {MIN_VISUAL_RATE_HZ:g} Hz, got {visual_rate_hz!r}",
            field="--visual-rate",
        )
    visual_every = max(1, int(np.ceil(data.rate_hz / vis_rate - 1e-9)))
    pred = Predictor(arm, defer_text=True)  # the visual text: written on the writing thread
    topics = log.topics()
    w = LogWriter(
        out, force=force, background=True, flush_interval_s=60.0, chunk_size=CHUNK_BYTES
    )
    try:
        plan = _chunk_copy_plan(log)
        ids: dict[str, int] = {}
        # in the source's channel order, so that copied chunks keep their channel ids
        for info in sorted(topics.values(), key=lambda i: i.channel_id):
            tp = info.topic
            if tp in PREDICTION_TOPICS:
                ids[tp] = _register_prediction(w, pred, tp, arm)
            elif not tp.startswith(PREDICTION_PREFIXES) or plan is not None:
                ids[tp] = w.copy_channel(log, tp)  # its schema as stored (JSON or binary)
        for tp in PREDICTION_TOPICS:
            if tp not in ids:
                _register_prediction(w, pred, tp, arm)
        if plan is not None and any(ids[i.topic] != i.channel_id for i in topics.values()):
            plan = None  # another writer's channel ids: copy message by message
        for a in log.attachments():
            if a.name.startswith("arm/"):
                continue
            w.attach(a.name, a.data or b"", a.media_type, a.log_time_ns)
        w.attach(
            f"arm/{Path(str(arm.source)).name}",
            (arm.source_text or "").encode(),
            "application/yaml",
        )
        for name, rec in data.metadata.items():
            if name in ("run_status", "log"):  # "log": written with the first binary topic
                continue
            if name == "run":
                rec = {**rec, "arm": str(arm.source), "predicted_by": "replay --predict-only"}
            w.metadata(name, rec)

        rows = _Rows(data, pred, visual_every, batch)
        if plan is not None:  # recorded topics: their chunks as stored; then the predictions
            n_written = rows.write_all(w, first_job=lambda: w.copy_chunks(src, plan))
        else:
            n_written = _copy_and_predict(log, topics, rows, w)
        skipped = skipped_summary(data)
        if sha is not None:
            source_sha256 = sha.result()
        w.metadata(
            "replay",
            {
                "mode": "predict-only",
                "source_path": str(Path(src).resolve()),
                "source_sha256": source_sha256,
                "arm": str(arm.source),
                "samples": n_written,
                "truncated_source": data.truncated,
            },
        )
        elapsed = time.perf_counter() - t_start
        status = {
            "exit_code": "0",
            "reason": "done",
            "mode": "predict-only",
            "samples": str(n_written),
        }
    except BaseException:
        w.close({"exit_code": "1", "reason": "predict-only failed"})
        raise
    w.close(status)
    return {
        "ok": True,
        "mode": "predict-only",
        "source": str(src),
        "source_sha256": source_sha256,
        "out": str(out),
        "arm": str(arm.source),
        "samples": n_written,
        "predictions_clipped": pred.clipped,
        "predictions_unknown": pred.unknown,
        "elapsed_s": round(elapsed, 3),
        "samples_per_s": round(n_written / elapsed, 1) if elapsed > 0 else None,
        "skipped": skipped,
    }


