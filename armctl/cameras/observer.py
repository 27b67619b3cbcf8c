"""The camera observer: cameras streaming into a run's log and folder.

Threads (none of them is the control loop):

* one grab thread per camera: fires software triggers (from capture marks) or free-runs,
  retrieves frames, maps their timestamps to the host clock, hands files to the writer and
  events to the pairing thread; latches the device clock when idle;
* the writer threads (:mod:`armctl.cameras.writer`): image files, SHA-256, frame metadata,
  previews;
* one pairing thread: feeds :class:`armctl.cameras.pairing.TriggerPairing` (each capture
  mark matched with a frame from every camera, tested without threads), writes
  ``/camera/trigger`` and warns (``/log``) about missed and late frames.

``on_capture`` only enqueues. A camera that fails or stops delivering sets :meth:`fault`, and
the runner ends the run through the safe state.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.cameras.base import CameraDevice, CameraError, CameraLost, FilmsScene, Frame
from armctl.cameras.clock import ClockFit
from armctl.cameras.config import CamerasConfig, ResolvedCamera
from armctl.cameras.frame_messages import frame_record
from armctl.cameras.pairing import Pair, Trigger, TriggerPairing
from armctl.cameras.schemas import CAMERA_CLOCK, CAMERA_TRIGGER
from armctl.cameras.writer import FrameJob, FrameWriter, PreviewJob
from armctl.log.cdr import Layout
from armctl.log.foxglove import camera_calibration, compressed_image, log_message
from armctl.log.topics import camera_frame

LATCH_PERIOD_S = 0.25
LATCH_SLACK_NS = 200_000  # a latch call this much slower than the fastest is discarded
CLOCK_LOG_PERIOD_S = 1.0
WARN_PERIOD_S = 2.0


@dataclass
class CameraCounters:
    frames: int = 0
    triggers: int = 0
    missed: int = 0  # trigger without frame, or device frame counter gaps
    late: int = 0  # paired frame further than late_ms from its mark, or a free-run gap
    files_dropped: int = 0
    incomplete: int = 0  # failed grab results

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


_Trigger = Trigger


@dataclass
class _Stream:
    cfg: ResolvedCamera
    dev: CameraDevice
    fit: ClockFit | None
    triggers: queue.Queue
    counters: CameraCounters = field(default_factory=CameraCounters)
    settings: dict[str, Any] = field(default_factory=dict)
    thread: threading.Thread | None = None
    last_preview_ns: int = 0
    last_clock_log_ns: int = 0
    last_block: int | None = None
    last_frame_ns: int | None = None
    last_frame_t: int | None = None
    clock_source: str = "none"
    latch_best_ns: int = 1 << 62
    file_pattern: str = ""  # its image files, relative to the log: {frame_index:06d}


class CameraObserver:
    """An :class:`armctl.runner.observers.Observer` for a set of cameras."""

    def __init__(self, backend: str, config: CamerasConfig, devices: list[CameraDevice]) -> None:
        self.name = "cameras"
        self.backend = backend
        self.config = config
        self._devices = devices
        self._streams: list[_Stream] = []
        self._frame_layouts: dict[str, Layout] = {}  # camera -> its /camera/<name>/frame
        self._events: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        # monotonic time (s) after which no grab waits any longer (set by stop())
        self._grab_deadline = float("inf")
        self._fault: str | None = None
        self._fault_lock = threading.Lock()
        self._next_trigger = 0
        self._ctx = None
        self._writer: FrameWriter | None = None
        self._pair_thread: threading.Thread | None = None
        self._late_ns = 0
        self._last_warn: dict[str, float] = {}
        self._started = False
        self._stopped = False
        self.pairs_written = 0
        self._arm = None
        self.true_arm_path: str | Path | None = None  # the fake frames' true arm (None: built-in)
        #: called from the grab threads with (camera name, trigger or None, image) for every
        #: frame received; a listener must never block (e.g. the live stereo tracker)
        self.frame_listeners: list[Any] = []
        self._latest_kpa: np.ndarray | None = None
        self._capture_kpa: np.ndarray | None = None
        self._latest_sample: int | None = None
        self._drawn: dict[int, int | None] = {}  # trigger id -> sample whose pressures were drawn
        self._scene: tuple[bytes, np.ndarray | None] = (b"", None)
        self._t0_ns: int | None = None  # the run's first sample (the true arm's fault clock)
        self.pairs_complete = 0

    # ------------------------------------------------------------------ Observer API
    def start(self, ctx) -> None:  # noqa: ANN001 - RunContext
        """Open the cameras, register the topics, start the threads. On any failure
        everything opened so far is released before the error propagates (the runner then
        ends the run through the safe state, exit 1)."""
        try:
            self._start(ctx)
        except BaseException:
            self._stop.set()
            if self._writer is not None:
                with contextlib.suppress(Exception):
                    self._writer.close(timeout_s=2.0)
            for s in self._streams:
                if s.thread is not None:
                    s.thread.join(timeout=2.0)
            for dev in self._devices:
                with contextlib.suppress(Exception):
                    dev.close()
            self._stopped = True
            raise

    def _start(self, ctx) -> None:  # noqa: ANN001
        self._ctx = ctx
        cfg = self.config
        self._late_ns = int(
            (cfg.late_ms * 1e6) if cfg.late_ms is not None else 1e9 / max(ctx.rate_hz, 1e-9)
        )
        self._open_devices(ctx)
        self._register_topics(ctx.log, ctx.run_dir)
        self._start_writer()
        for s in self._streams:
            s.dev.start(cfg.trigger, cfg.fps)
            s.settings = {**s.cfg.settings(), **s.dev.settings()}
            self._first_clock(s)
        now = time.monotonic_ns()
        self._log_setup(ctx, now)
        self._start_threads(now)
        self._started = True

    def _open_devices(self, ctx) -> None:  # noqa: ANN001 - RunContext
        """Open every camera; simulated ones film the true arm of the run."""
        for dev in self._devices:
            dev.open()
        filming = [d for d in self._devices if isinstance(d, FilmsScene)]  # simulated cameras
        if filming and getattr(ctx, "arm", None) is not None:  # they film the true arm
            from armctl.sim.truearm import load_true_arm  # lazy: scipy, for fake cameras only

            self._arm = load_true_arm(self.true_arm_path)  # what the fake tracker sees too
            self._arm.positions(np.zeros(self._arm.n_chambers))  # warm up before the run
            for dev in filming:
                dev.scene = self._scene_points

    def _register_topics(self, log: Any, run_dir: Any) -> None:
        """One stream per camera and the topics it writes (frames, clock, preview,
        calibration), besides /camera/trigger and /log."""
        cfg = self.config
        log_dir = Path(getattr(log, "path", Path(run_dir) / "x")).parent
        self._log_dir = log_dir
        self._img_dir = Path(run_dir) / "cameras"
        log.register("/camera/trigger", "armctl.CameraTrigger", schema=CAMERA_TRIGGER)
        log.register("/log", "foxglove.Log")
        for dev, rc in zip(self._devices, cfg.resolved(), strict=True):
            fit = ClockFit(dev.tick_hz) if dev.tick_hz else None
            s = _Stream(cfg=rc, dev=dev, fit=fit, triggers=queue.Queue(maxsize=64))
            self._streams.append(s)
            base = f"/camera/{rc.name}"
            meta = {"serial": dev.info.serial, "backend": self.backend, "model": dev.info.model}
            ext = "png" if cfg.image_format == "png" else "tiff"
            folder = Path(os.path.relpath(self._img_dir / rc.name, log_dir)).as_posix()
            s.file_pattern = f"{folder}/{rc.name}-{{frame_index:06d}}.{ext}"
            lay = camera_frame(rc.name, dev.info.serial, rc.pixel_format, s.file_pattern)
            self._frame_layouts[rc.name] = lay
            log.register_layout(f"{base}/frame", lay, metadata=meta)
            log.register(f"{base}/clock", "armctl.CameraClock", schema=CAMERA_CLOCK, metadata=meta)
            if cfg.preview is not None:
                log.register(f"{base}/preview", "foxglove.CompressedImage", metadata=meta)
            if rc.calibration is not None:
                log.register(f"{base}/calibration", "foxglove.CameraCalibration", metadata=meta)

    def _start_writer(self) -> None:
        """The frame writer's threads (files, SHA-256, frame messages, previews)."""
        cfg = self.config
        prev = cfg.preview
        self._writer = FrameWriter(
            image_format=cfg.image_format,
            png_level=cfg.png_level,
            queue_size=cfg.queue_frames * len(self._streams),
            threads=cfg.writer_threads,
            on_frame=self._frame_written,
            on_preview=self._preview_ready,
            on_error=self._set_fault,
            on_drop=lambda msg: self._warn("disk", msg, every_s=1.0),
            preview_factor=prev.factor if prev else 8,
            preview_format=prev.format if prev else "png",
            jpeg_quality=prev.jpeg_quality if prev else 80,
        )
        self._writer.start()

    def _log_setup(self, ctx, now: int) -> None:  # noqa: ANN001 - RunContext
        """Each camera's calibration (when it has one) and the ``cameras`` metadata record."""
        cfg = self.config
        log = ctx.log
        wall = ctx.clock.wall_ns(now)
        info = {}
        for s in self._streams:
            info[s.cfg.name] = {
                "serial": s.dev.info.serial,
                "model": s.dev.info.model,
                "settings": s.settings,
                "clock_source": s.clock_source,
            }
            if s.cfg.calibration is not None:
                cal = s.cfg.calibration
                log.write(
                    f"/camera/{s.cfg.name}/calibration",
                    camera_calibration(
                        wall,
                        s.cfg.name,
                        int(s.settings.get("width", s.cfg.width)),
                        int(s.settings.get("height", s.cfg.height)),
                        cal.K,
                        d=cal.D,
                        distortion_model=cal.distortion_model,
                        r=cal.R,
                        p=cal.projection(),
                    ),
                    wall,
                )
        log.metadata(
            "cameras",
            {
                "backend": self.backend,
                "trigger": cfg.trigger,
                "fps": str(cfg.fps),
                "image_format": cfg.image_format,
                "images_dir": os.path.relpath(self._img_dir, self._log_dir),
                "late_ns": str(self._late_ns),
                "cameras": info,
            },
        )

    def _start_threads(self, now: int) -> None:
        """The pairing thread, then one grab thread per camera."""
        self._pair_thread = threading.Thread(
            target=self._pair_loop, name="armctl-cam-pair", daemon=True
        )
        self._pair_thread.start()
        for s in self._streams:
            s.last_frame_ns = now
            s.thread = threading.Thread(
                target=self._grab_loop, args=(s,), name=f"armctl-cam-grab:{s.cfg.name}", daemon=True
            )
            s.thread.start()

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None:
        if self._arm is not None and self.config.trigger == "software":
            # the fake cameras draw the arm at the latest measured pressures as of this
            # capture (references, nothing computed on the loop), so both cameras show the
            # same instant; which sample that was goes into the "fake_scene" metadata
            self._capture_kpa = self._latest_kpa
            self._drawn[self._next_trigger] = self._latest_sample
        trig = _Trigger(self._next_trigger, int(mono_ns), int(sample), str(label), dict(tags))
        self._next_trigger += 1
        if self.config.trigger == "software":
            for s in self._streams:
                try:
                    s.triggers.put_nowait(trig)
                except queue.Full:
                    self._events.put(("missed", s.cfg.name, trig.trigger_id, "trigger queue full"))
        self._events.put(("capture", trig))

    def on_sample(
        self, mono_ns: int, sample: int, command_kpa: np.ndarray, measured_kpa: np.ndarray
    ) -> None:
        if self._arm is not None:  # only the fake cameras draw the arm
            if self._t0_ns is None:
                self._t0_ns = int(mono_ns)
            m = np.asarray(measured_kpa, dtype=float)
            kpa = np.where(np.isfinite(m), m, np.asarray(command_kpa, dtype=float))
            self._latest_kpa, self._latest_sample = kpa, int(sample)

    def _scene_points(self) -> np.ndarray | None:
        """Marker positions (base, segment ends, tip) of the simulated true arm, mm; None if
        unknown."""
        kpa = self._capture_kpa if self.config.trigger == "software" else self._latest_kpa
        if kpa is None:
            return None
        key = kpa.tobytes()
        cached = self._scene  # one tuple: grab threads may race here harmlessly
        if key == cached[0]:
            pts = cached[1]
        else:
            try:  # the true arm's markers, noiseless, after the base marker at the origin
                pts = np.vstack([np.zeros((1, 3)), self._arm.positions(kpa)])
                if not np.isfinite(pts).all():
                    pts = None
            except Exception:  # noqa: BLE001 - outside the calibration: no markers drawn
                pts = None
            self._scene = (key, pts)
        lose = self._arm.config.tracker.lose_tip_after_s  # fault injection, as the fake tracker
        t0 = self._t0_ns
        if pts is not None and lose is not None and t0 is not None and (
            time.monotonic_ns() - t0 >= lose * 1e9
        ):
            pts = pts[:-1]  # the tip marker is hidden from the cameras
        return pts

    def fault(self) -> str | None:
        return self._fault

    def status(self) -> dict[str, Any]:
        """Counters for the run status: per camera and for the writer."""
        w = self._writer.stats if self._writer else None
        out: dict[str, Any] = {
            "cameras_backend": self.backend,
            "camera_pairs": self.pairs_written,
            "camera_pairs_complete": self.pairs_complete,
        }
        for s in self._streams:
            for k, v in s.counters.as_dict().items():
                out[f"camera_{s.cfg.name}_{k}"] = v
        if w is not None:
            out.update(
                camera_files=w.files,
                camera_bytes=w.bytes,
                camera_files_dropped=w.dropped,
                camera_files_dropped_disk_full=w.dropped_disk,
                camera_previews=w.previews,
                camera_previews_dropped=w.previews_dropped,
            )
        if self._fault:
            out["camera_fault"] = self._fault
        return out

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        # Frames already triggered (or whose trigger is still queued) are waited for, at most
        # ``stop_grace_s``: the run's last capture step may be a few ms before the end. The
        # runner has vented the backend before stopping observers, so this never delays it.
        deadline = time.monotonic() + self.config.stop_grace_s
        self._grab_deadline = deadline  # a grab in progress gives up by then (-> missed)
        try:
            while (
                self._fault is None
                and time.monotonic() < deadline
                and any(self._outstanding(s) for s in self._streams)
            ):
                time.sleep(0.002)
        finally:
            self._stop.set()
        try:
            for s in self._streams:
                if s.thread is not None:
                    # a grab returns within 0.2 s of the deadline (one dev.grab slice)
                    s.thread.join(timeout=max(deadline - time.monotonic(), 0.0) + 1.0)
            for s in self._streams:
                s.dev.stop()
            if self._pair_thread is not None:
                self._events.put(("stop",))
                self._pair_thread.join(timeout=5.0)
            if self._writer is not None:
                self._writer.close(timeout_s=30.0)
            if self._started:
                for s in self._streams:
                    self._log_clock(s, time.monotonic_ns(), force=True)
                with contextlib.suppress(Exception):  # the log may already be closed
                    self._ctx.log.metadata(
                        "camera_status", {k: str(v) for k, v in self.status().items()}
                    )
                    if self._arm is not None and self.config.trigger == "software":
                        self._ctx.log.metadata(
                            "fake_scene",
                            {
                                "true_arm": str(self._arm.source),
                                "drawn_sample_by_trigger": {
                                    str(k): v for k, v in self._drawn.items()
                                },
                            },
                        )
        finally:
            for dev in self._devices:  # started or not: a device may hold a claim
                dev.close()

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _outstanding(s: _Stream) -> bool:
        """Triggers of this camera queued or fired whose frame is not yet handled."""
        return bool(s.triggers.unfinished_tasks) and s.thread is not None and s.thread.is_alive()

    def _set_fault(self, msg: str) -> None:
        with self._fault_lock:
            if self._fault is None:
                self._fault = msg
        self._warn("fault", f"camera fault: {msg}", level="ERROR", every_s=0.0)

    def _warn(self, key: str, msg: str, level: str = "WARNING", every_s: float = WARN_PERIOD_S):
        now = time.monotonic()
        if every_s and now - self._last_warn.get(key, -1e9) < every_s:
            return
        self._last_warn[key] = now
        try:
            t = self._ctx.clock.wall_ns(time.monotonic_ns())
            self._ctx.log.write("/log", log_message(t, level, msg, name="armctl.cameras"), t)
        except Exception:  # noqa: BLE001
            pass

    def _first_clock(self, s: _Stream) -> None:
        pair = self._latch(s)
        if pair is None:
            pair = self._latch(s)  # a second try if the first was preempted
        if pair is not None and s.fit is not None:
            s.fit.update(*pair)
            s.clock_source = "latch"
        elif s.fit is not None:
            s.fit = ClockFit(s.fit.tick_hz, source="frame")
            s.clock_source = "frame"  # until the first frame shows whether there are timestamps
        self._log_clock(s, time.monotonic_ns(), force=True)

    def _latch(self, s: _Stream) -> tuple[int, int] | None:
        """One latch pair, or None if unsupported or if the call took much longer than the
        fastest one seen (the thread was preempted: its midpoint would be off)."""
        t0 = time.monotonic_ns()
        pair = s.dev.latch()
        dt = time.monotonic_ns() - t0
        if pair is None:
            return None
        best = s.latch_best_ns = min(s.latch_best_ns, dt)
        if dt > max(LATCH_SLACK_NS, 2 * best) and s.fit is not None and s.fit.n > 0:
            return None
        return pair

    def _log_clock(self, s: _Stream, now: int, force: bool = False) -> None:
        if not force and now - s.last_clock_log_ns < CLOCK_LOG_PERIOD_S * 1e9:
            return
        s.last_clock_log_ns = now
        ctx = self._ctx
        base = {"camera": s.cfg.name, "serial": s.dev.info.serial, "t_mono_ns": now}
        if s.fit is None or not s.fit.ready or s.clock_source == "none":
            msg = {
                **base,
                "source": "none",
                "n": 0,
                "tick_hz": None,
                "slope_ns_per_tick": None,
                "drift_ppm": None,
                "ticks0": None,
                "host0_mono_ns": None,
                "envelope_shift_ns": None,
                "residual_rms_ns": None,
                "note": "device reports no timestamps: frame times are host times "
                "(software trigger, else receive)",
            }
        else:
            d = s.fit.as_dict()
            note = (
                "latched device clock vs host midpoint"
                if d["source"] == "latch"
                else "frame timestamps vs host receive, shifted to the lower envelope"
            )
            msg = {**base, **d, "note": note}
        with contextlib.suppress(Exception):
            ctx.log.write(f"/camera/{s.cfg.name}/clock", msg, ctx.clock.wall_ns(now))

    def _grab_loop(self, s: _Stream) -> None:
        cfg = self.config
        name = s.cfg.name
        next_latch = time.monotonic_ns()
        try:
            while not self._stop.is_set():
                now = time.monotonic_ns()
                if now >= next_latch:
                    s.dev.check()
                    if s.clock_source == "latch":
                        pair = self._latch(s)
                        if pair is not None:
                            s.fit.update(*pair)
                            self._log_clock(s, now)
                    next_latch = now + int(LATCH_PERIOD_S * 1e9)
                if cfg.trigger == "software":
                    try:
                        trig = s.triggers.get(timeout=0.02)
                    except queue.Empty:
                        s.last_frame_ns = time.monotonic_ns()  # nothing due: not lost
                        continue
                    try:
                        t_fire = s.dev.trigger()
                        s.counters.triggers += 1
                        frame = self._grab_for(s, cfg.trigger_timeout_s)
                        if frame is None:
                            s.counters.missed += 1
                            self._events.put(("missed", name, trig.trigger_id, "no frame"))
                            self._warn(
                                f"missed:{name}",
                                f"camera {name}: no frame within "
                                f"{cfg.trigger_timeout_s} s of trigger {trig.trigger_id} "
                                f"({trig.label})"
                                + (" (end of run)" if self._stop.is_set() else ""),
                            )
                            _check_not_lost(s, name, cfg.lost_after_s)
                            continue
                        self._handle(s, frame, trig, t_fire)
                    finally:
                        s.triggers.task_done()
                else:
                    frame = self._grab_for(s, 0.1)
                    if frame is None:
                        _check_not_lost(s, name, cfg.lost_after_s)
                        continue
                    self._handle(s, frame, None, None)
        except CameraError as e:
            self._set_fault(str(e))
        except Exception as e:  # noqa: BLE001 - any failure of a camera ends the run safely
            self._set_fault(f"camera {name}: {type(e).__name__}: {e}")
        finally:
            self._drain_triggers(s)

    def _drain_triggers(self, s: _Stream) -> None:
        """Triggers never fired (the run ended or the camera failed first): missed."""
        while True:
            try:
                trig = s.triggers.get_nowait()
            except queue.Empty:
                return
            s.counters.missed += 1
            self._events.put(("missed", s.cfg.name, trig.trigger_id, "not triggered"))
            self._warn(
                f"missed:{s.cfg.name}",
                f"camera {s.cfg.name}: trigger {trig.trigger_id} ({trig.label}) not fired "
                "before the end of the run",
            )
            s.triggers.task_done()

    def _grab_for(self, s: _Stream, timeout_s: float) -> Frame | None:
        deadline = time.monotonic() + timeout_s
        while True:
            # stop() may shorten the wait while we grab: never past its grace period
            left = min(deadline, self._grab_deadline) - time.monotonic()
            if left <= 0:
                return None
            frame = s.dev.grab(min(left, 0.2))
            if frame is not None:
                if frame.image is None:  # a failed grab result: counted, not a frame
                    s.counters.incomplete += 1
                    self._warn(
                        f"incomplete:{s.cfg.name}",
                        f"camera {s.cfg.name}: incomplete frame {frame.block_id}: "
                        f"{frame.extra.get('error', '')}",
                    )
                    continue
                return frame
            if self._stop.is_set() and self.config.trigger != "software":
                return None

    def _handle(self, s: _Stream, fr: Frame, trig: _Trigger | None, t_fire: int | None) -> None:
        """One frame received: counted, timed, shown to the listeners, written (file and
        ``/camera/<name>/frame``), maybe previewed, and handed to the pairing."""
        name = s.cfg.name
        idx = s.counters.frames
        s.counters.frames += 1
        s.last_frame_ns = fr.t_receive_ns
        self._count_lost_blocks(s, fr)
        t_frame, src, t_dev = self._frame_time(s, fr, t_fire)
        self._check_free_run_gap(s, t_frame)
        s.last_frame_t = t_frame
        wall = self._ctx.clock.wall_ns(t_frame)
        meta = self._frame_meta(s, fr, trig, idx, t_fire, t_dev, (t_frame, wall), src)
        for listener in self.frame_listeners:
            try:
                listener(name, trig, fr.image)
            except Exception as e:  # noqa: BLE001 - a listener must not stop the cameras
                self._warn(f"listener:{name}", f"frame listener failed: {e}")
        self._write_frame(s, fr, idx, meta, wall)
        self._maybe_preview(s, fr, wall)
        self._events.put(
            ("frame", name, trig.trigger_id if trig else None, idx, fr.block_id, t_frame)
        )

    def _count_lost_blocks(self, s: _Stream, fr: Frame) -> None:
        """Device frame counter gaps = frames the host never got: missed."""
        if fr.block_id is not None and s.last_block is not None and fr.block_id > s.last_block + 1:
            gap = fr.block_id - s.last_block - 1
            s.counters.missed += gap
            self._warn(
                f"gap:{s.cfg.name}",
                f"camera {s.cfg.name}: {gap} frame(s) lost before block {fr.block_id}",
            )
        if fr.block_id is not None:
            s.last_block = fr.block_id

    def _frame_time(self, s: _Stream, fr: Frame, t_fire: int | None) -> tuple[int, str, int | None]:
        """(host time of the frame, its source, the device time mapped to the host or None):
        the device clock when the frame has timestamps, else the trigger, else receipt."""
        t_dev = None
        if fr.device_ticks is not None and s.fit is not None:
            if s.clock_source == "frame":
                s.fit.update(fr.device_ticks, fr.t_receive_ns)
                self._log_clock(s, fr.t_receive_ns)
            t_dev = s.fit.to_host_ns(fr.device_ticks)
        elif s.clock_source != "none" and fr.device_ticks is None:
            s.clock_source = "none"
            self._log_clock(s, fr.t_receive_ns, force=True)
            self._warn(
                f"clock:{s.cfg.name}",
                f"camera {s.cfg.name}: no device timestamps; frame times are host times",
                level="INFO",
                every_s=0.0,
            )
        if t_dev is not None:
            return t_dev, "device", t_dev
        if t_fire is not None:
            return t_fire, "trigger", None
        return fr.t_receive_ns, "receive", None

    def _check_free_run_gap(self, s: _Stream, t_frame: int) -> None:
        """Free run: more than 1.5 frame periods since the last frame is late."""
        cfg = self.config
        if cfg.trigger != "free_run" or s.last_frame_t is None:
            return
        if t_frame - s.last_frame_t > 1.5e9 / cfg.fps:
            s.counters.late += 1
            self._warn(
                f"late:{s.cfg.name}",
                f"camera {s.cfg.name}: {(t_frame - s.last_frame_t) / 1e6:.1f} ms between frames "
                f"(expected {1e3 / cfg.fps:.1f} ms)",
            )

    def _frame_meta(
        self,
        s: _Stream,
        fr: Frame,
        trig: _Trigger | None,
        idx: int,
        t_fire: int | None,
        t_dev: int | None,
        t_frame_wall: tuple[int, int],
        src: str,
    ) -> dict[str, Any]:
        """The ``/camera/<name>/frame`` fields (file, sha256, file_bytes: once written), as
        a dict (:func:`armctl.cameras.frame_messages.frame_record` makes the record)."""
        clock = self._ctx.clock
        t_frame, wall = t_frame_wall
        st = s.settings
        h, w = fr.image.shape[:2]
        return {
            "camera": s.cfg.name,
            "serial": s.dev.info.serial,
            "frame_index": idx,
            "block_id": fr.block_id,
            "trigger_id": trig.trigger_id if trig else None,
            "label": trig.label if trig else None,
            "sample": trig.sample if trig else None,
            "t_receive_mono_ns": fr.t_receive_ns,
            "t_receive_wall_ns": clock.wall_ns(fr.t_receive_ns),
            "t_trigger_mono_ns": t_fire,
            "device_ticks": fr.device_ticks,
            "t_device_mono_ns": t_dev,
            "t_frame_mono_ns": t_frame,
            "t_frame_wall_ns": wall,
            "t_source": src,
            "exposure_us": float(st.get("exposure_us", s.cfg.exposure_us)),
            "gain_db": float(st.get("gain_db", s.cfg.gain_db)),
            "width": int(w),
            "height": int(h),
            "pixel_format": s.cfg.pixel_format,
            "file": None,
            "sha256": None,
            "file_bytes": None,
            "dropped": False,
        }

    def _write_frame(
        self, s: _Stream, fr: Frame, idx: int, meta: dict[str, Any], wall: int
    ) -> None:
        """Hand the image to the writer; when its queue is full, log the frame as dropped."""
        name = s.cfg.name
        rel = s.file_pattern.format(frame_index=idx)
        job = FrameJob(
            camera=name,
            image=fr.image,
            pixel_format=s.cfg.pixel_format,
            path=self._log_dir / rel,
            rel=rel,
            meta=meta,
            log_time_ns=wall,
        )
        if not self._writer.submit(job):
            s.counters.files_dropped += 1
            meta["dropped"] = True
            self._log_frame(name, meta, wall)
            self._warn(
                "disk",
                "disk cannot keep up: camera frames dropped (files not written)",
                every_s=WARN_PERIOD_S,
            )

    def _maybe_preview(self, s: _Stream, fr: Frame, wall: int) -> None:
        """A preview at most every 1/rate_hz (receive time), when previews are on."""
        prev = self.config.preview
        if prev is None or prev.rate_hz <= 0:
            return
        if fr.t_receive_ns - s.last_preview_ns < 1e9 / prev.rate_hz:
            return
        s.last_preview_ns = fr.t_receive_ns
        writer = self._writer
        ok = writer.submit_preview(PreviewJob(s.cfg.name, fr.image, s.cfg.pixel_format, wall, wall))
        if not ok and writer.load > 0.5:
            self._warn("preview", "writer queue over half full: previews dropped")

    def _frame_written(self, job: FrameJob) -> None:
        self._log_frame(job.camera, job.meta, job.log_time_ns)

    def _log_frame(self, camera: str, meta: dict[str, Any], wall: int) -> None:
        """``/camera/<camera>/frame``: the frame dict as an ``armctl/msg/CameraFrame`` record."""
        rec = frame_record(self._frame_layouts[camera], meta)
        self._ctx.log.write_encoded(f"/camera/{camera}/frame", rec, wall)

    def _preview_ready(self, job: PreviewJob, data: bytes) -> None:
        fmt = self.config.preview.format if self.config.preview else "png"
        self._ctx.log.write(
            f"/camera/{job.camera}/preview",
            compressed_image(job.t_ns, job.camera, data, fmt),
            job.log_time_ns,
        )

    # ------------------------------------------------------------------ pairing
    def _pair_loop(self) -> None:
        """Feed the pairing (:class:`armctl.cameras.pairing.TriggerPairing`) the grab
        threads' events; log each pair it completes."""
        pairing = TriggerPairing(
            [s.cfg.name for s in self._streams], self.config.trigger, self._late_ns
        )
        while True:
            ev = self._events.get()
            if ev[0] == "stop":
                break
            for pair in pairing.feed(ev):
                self._emit_pair(pair)
        for pair in pairing.finish():
            self._emit_pair(pair)

    def _emit_pair(self, pair: Pair) -> None:
        by_name = {s.cfg.name: s for s in self._streams}
        if self.config.trigger == "free_run":
            for n in pair.missed:
                by_name[n].counters.missed += 1
        for n, text in pair.late:
            by_name[n].counters.late += 1
            self._warn(f"latepair:{n}", text)
        msg = pair.message
        self.pairs_written += 1
        self.pairs_complete += int(msg["complete"])
        try:
            t = self._ctx.clock.wall_ns(msg["t_mark_mono_ns"])
            self._ctx.log.write("/camera/trigger", msg, t)
        except Exception:  # noqa: BLE001
            pass


def _check_not_lost(s: Any, name: str, lost_after_s: float) -> None:
    """CameraLost when stream ``s`` has had no frame for ``lost_after_s``."""
    if time.monotonic_ns() - s.last_frame_ns > lost_after_s * 1e9:
        raise CameraLost(f"camera {name} ({s.dev.info.serial}): no frame for {lost_after_s} s")
