"""``armctl run --tracker stereo --stereo stereo.yaml``: markers measured during the run.

The camera observer hands every frame of a capture step to :meth:`StereoLiveTracker.on_frame`
(a non-blocking put into a bounded queue: when the tracker falls behind, frames are dropped
and counted, the control loop and the cameras never wait). A worker thread pairs the two
cameras' frames by trigger id, measures the markers (:class:`~armctl.vision.track.MarkerTracker`)
and logs ``/markers/measured`` (``armctl/msg/Markers`` records, as ``armctl track`` does)
and ``/camera/<name>/annotations`` (``foxglove.ImageAnnotations`` over the previews). With
``--stereo`` the run also logs ``foxglove.CameraCalibration`` for each camera
(:func:`armctl.vision.scene.calibration_messages`).

Closed loop (``armctl goto --tracker stereo``, protocol ``goto``/``path`` steps): a listener
added with :meth:`StereoLiveTracker.add_listener` gets every measurement as
``fn(t_mono_ns, sample, names, positions mm)`` (NaN rows: not seen; never invented), on the
log thread (measurements are handed over from the worker and delivered by ``on_sample``), as
the fake tracker does. While a listener wants markers (its owner's ``wants_markers()``, if it
has one), the tracker fires the software-triggered cameras itself from ``on_sample``: one
trigger at a time (the next once the last pair is measured, or after ``trigger_timeout_s``),
at most ``trigger_hz``, so the queue stays bounded and the pressure loop never waits.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import queue
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from armctl.cameras.writer import lower_priority
from armctl.errors import InputError
from armctl.log.cdr import Layout
from armctl.log.topics import markers
from armctl.vision.blobs import detect_blobs
from armctl.vision.scene import SCENE_TOPIC, annotations, calibration_messages, marker_scene
from armctl.vision.stereo_file import load_stereo
from armctl.vision.track import MarkerTracker, default_names, markers_record
from armctl.vision.triangulate import Stereo

MARKERS_TOPIC = "/markers/measured"


class StereoLiveTracker:
    """Observer measuring the markers from the camera observer's frames during a run."""

    name = "tracker-stereo"
    trigger_hz = 50.0  # closed loop: at most this many software triggers per second (wall)
    trigger_timeout_s = 0.5  # a trigger whose pair never got measured is given up after this

    def __init__(self, stereo_path: str | Path, live: bool = True, queue_pairs: int = 4) -> None:
        self.stereo_path = Path(stereo_path)
        self.sf = load_stereo(stereo_path)
        self.live = live
        self.cameras = [c.name for c in self.sf.cameras]
        self.tracker = MarkerTracker(Stereo.from_file(self.sf), names=default_names())
        self._q: queue.Queue = queue.Queue(maxsize=2 * queue_pairs)
        self._ctx: Any = None
        self._layout: Layout = markers(self.tracker.names, "stereo")
        self._thread: threading.Thread | None = None
        self._pending: dict[int, dict[str, Any]] = {}
        self._fault: str | None = None
        self.scale: dict[str, float] = {}
        self.n_written = 0
        self.n_dropped = 0
        self._pool: Any = None
        self._cams: Any = None
        self.listeners: list[Callable[[int, int, list[str], np.ndarray], None]] = []
        self._measured: deque[tuple[int, int, list[str], np.ndarray]] = deque(maxlen=64)
        self._trigger_t: int | None = None  # mono time of the trigger in flight (closed loop)
        self._done_t = -1  # mark time of the last pair measured
        self.n_triggered = 0

    def add_listener(self, fn: Callable[[int, int, list[str], np.ndarray], None]) -> None:
        """Call ``fn(t_mono_ns, sample, names, positions (n_markers, 3) mm, NaN = not seen)``
        on the log thread for every measurement (closed-loop control); the time and sample
        are the frames' capture mark. Needs software-triggered cameras (the tracker fires
        them while a listener wants markers)."""
        cams = self._cams
        if cams is not None and cams.config.trigger != "software":
            raise InputError(
                "a closed loop with the stereo tracker needs software-triggered cameras "
                f"(camera trigger is {cams.config.trigger!r})",
                field="--camera-opt",
            )
        self.listeners.append(fn)

    def attach(self, camera_observer: Any) -> None:
        """Check the stereo file against the cameras and subscribe to their frames."""
        cfgs = {c.name: c for c in camera_observer.config.resolved()}
        devs = {
            c.name: d
            for c, d in zip(
                camera_observer.config.resolved(), camera_observer._devices, strict=True
            )
        }
        missing = [n for n in self.cameras if n not in cfgs]
        if missing:
            raise InputError(
                f"made for cameras {', '.join(self.cameras)}; this run has {', '.join(cfgs)}",
                file=str(self.stereo_path),
                field="cameras",
            )
        for c in self.sf.cameras:
            serial = devs[c.name].info.serial
            if c.serial and serial and c.serial != serial:
                raise InputError(
                    f"camera {c.name}: made for serial {c.serial}, this camera is {serial}",
                    file=str(self.stereo_path),
                    field="cameras",
                )
            rc = cfgs[c.name]
            if [rc.width, rc.height] != list(self.sf.image_size):
                raise InputError(
                    f"made for {self.sf.image_size[0]}x{self.sf.image_size[1]} images, camera "
                    f"{c.name} records {rc.width}x{rc.height}",
                    file=str(self.stereo_path),
                    field="image_size",
                )
        prev = camera_observer.config.preview
        self.scale = {n: (1.0 / prev.factor if prev else 1.0) for n in self.cameras}
        if self.live:
            camera_observer.frame_listeners.append(self.on_frame)
            self._cams = camera_observer

    # ------------------------------------------------------------ Observer API
    def start(self, ctx: Any) -> None:
        self._ctx = ctx
        now = ctx.clock.wall_ns(__import__("time").monotonic_ns())
        for topic, msg in calibration_messages(self.sf, now):
            with contextlib.suppress(ValueError):  # the camera config has its own
                ctx.log.register(topic, "foxglove.CameraCalibration")
                ctx.log.write(topic, msg, now)
        if not self.live:
            return
        ctx.log.register_layout(
            MARKERS_TOPIC,
            self._layout,
            metadata={
                "tracker": "stereo",
                "stereo": self.stereo_path.name,
                "markers": ",".join(self.tracker.names),
            },
        )
        ctx.log.register(SCENE_TOPIC, "foxglove.SceneUpdate")
        for n in self.cameras:
            ctx.log.register(f"/camera/{n}/annotations", "foxglove.ImageAnnotations")
        self._pool = _start_pool(self.tracker.markers)
        self._warm_up()
        self._thread = threading.Thread(target=self._work, name="armctl-stereo", daemon=True)
        self._thread.start()

    def _warm_up(self) -> None:
        """Pay the first measurement's one-off costs (imports: ~0.7 s) before the run's first
        sample, so a closed loop's first marker is not late."""
        from scipy.optimize import linear_sum_assignment  # noqa: F401 - what naming imports

        w, h = self.sf.image_size
        px = np.array([[w / 2.0, h / 2.0], [w / 4.0, h / 4.0]])
        self.tracker.from_blobs(px, px)
        self.tracker.reset()

    def on_frame(self, camera: str, trigger: Any, image: np.ndarray) -> None:
        """From the camera observer's grab thread: never blocks."""
        if trigger is None or camera not in self.cameras or self._ctx is None:
            return
        try:
            self._q.put_nowait(
                (camera, trigger.trigger_id, trigger.sample, trigger.t_mark_ns, image)
            )
        except queue.Full:
            self.n_dropped += 1

    def on_capture(self, mono_ns: int, sample: int, label: str, tags: dict[str, Any]) -> None:
        return None

    def on_sample(self, mono_ns: int, sample: int, command_kpa: Any, measured_kpa: Any) -> None:
        """Log thread: deliver the measurements made since the last sample to the listeners
        and fire the cameras when a listener wants markers (never blocks)."""
        if not self.listeners or self._ctx is None:
            return
        while self._measured:
            t, k, names, pos = self._measured.popleft()
            for fn in self.listeners:
                fn(t, k, names, pos)
        busy = self._trigger_t is not None and self._done_t < self._trigger_t
        if busy and mono_ns - self._trigger_t < self.trigger_timeout_s * 1e9:
            return
        if self._trigger_t is not None and mono_ns - self._trigger_t < 1e9 / self.trigger_hz:
            return
        if not any(_wants(fn) for fn in self.listeners):
            return
        self._trigger_t = mono_ns
        self.n_triggered += 1
        self._cams.on_capture(mono_ns, sample, "stereo tracker", {"tracker": "stereo"})

    def fault(self) -> str | None:
        return self._fault

    def stop(self) -> None:
        if self._thread is not None:
            self._q.put(None)
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._ctx is not None and self.live:
            with contextlib.suppress(Exception):
                self._ctx.log.metadata(
                    "stereo_tracker",
                    {
                        "pairs_written": str(self.n_written),
                        "frames_dropped": str(self.n_dropped),
                        "triggered": str(self.n_triggered),
                    },
                )
        self._ctx = None

    # ------------------------------------------------------------ worker
    def _work(self) -> None:
        lower_priority()  # like the frame writers: the control loop comes first
        while True:
            item = self._q.get()
            if item is None:
                return
            cam, tid, sample, t_mark, img = item
            entry = self._pending.setdefault(tid, {"sample": sample, "t": t_mark})
            entry[cam] = img
            if not all(n in entry for n in self.cameras):
                if len(self._pending) > 8:  # a partner frame that never came
                    self._pending.pop(min(self._pending))
                continue
            self._pending.pop(tid)
            try:
                a, b = entry[self.cameras[0]], entry[self.cameras[1]]
                if self._pool is not None:  # detection in the helper process: no GIL shared
                    px0, px1 = self._pool.submit(detect_images, a, b, self.tracker.markers).result()
                else:
                    px0, px1 = detect_images(a, b, self.tracker.markers)
                r = self.tracker.from_blobs(px0, px1)
                ctx = self._ctx
                wall = ctx.clock.wall_ns(entry["t"])
                rec = markers_record(self._layout, entry["sample"], entry["t"], r)
                ctx.log.write_encoded(MARKERS_TOPIC, rec, wall)
                ctx.log.write(SCENE_TOPIC, marker_scene(r, wall), wall)
                for i, n in enumerate(self.cameras):
                    ctx.log.write(
                        f"/camera/{n}/annotations", annotations(r, i, wall, self.scale[n]), wall
                    )
                self.n_written += 1
                if self.listeners:  # to the log thread (on_sample), in order
                    self._measured.append((entry["t"], entry["sample"], r.names, r.position_mm))
                self._done_t = entry["t"]
            except Exception as e:  # noqa: BLE001 - a tracker failure ends the run safely
                self._fault = f"stereo tracker failed: {type(e).__name__}: {e}"
                return


@runtime_checkable
class WantsMarkers(Protocol):
    """The owner of a marker listener that wants markers only at times (a TipLoop: while
    its target is active)."""

    def wants_markers(self) -> bool: ...


def _wants(fn: Any) -> bool:
    """Does a listener want markers now? Its owner's ``wants_markers()``, else always."""
    owner = getattr(fn, "__self__", None)  # the object of a bound method
    return not isinstance(owner, WantsMarkers) or bool(owner.wants_markers())


def detect_images(a: np.ndarray, b: np.ndarray, mf: Any) -> tuple[np.ndarray, np.ndarray]:
    """Blob centres of a frame pair (runs in the helper process)."""
    return detect_blobs(a, mf).px, detect_blobs(b, mf).px


def _start_pool(mf: Any) -> Any:
    """One helper process (spawned, so no thread of the run is forked) for the detection,
    warmed up before the run's first sample; None (detection in the worker thread) if it
    cannot start."""
    try:
        pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
        blank = np.zeros((16, 16), dtype=np.uint8)
        pool.submit(detect_images, blank, blank, mf).result(timeout=60)
        return pool
    except Exception:  # noqa: BLE001 - fall back to the thread
        return None


class _StereoTrackerFactory:
    """The tracker registry's entry for ``stereo`` (an ``armctl.trackers.FrameTrackerFactory``):
    by name alone it refuses, since it needs ``--stereo`` and the run's cameras; the run
    builds it with :meth:`from_frames`."""

    def __call__(self, true_arm_path: Any = None) -> Any:
        raise InputError(
            "--tracker stereo needs a run with --stereo stereo.yaml and cameras",
            field="--tracker",
        )

    def from_frames(self, stereo_path: str | Path, frames: Any, *, live: bool) -> Any:
        tracker = StereoLiveTracker(stereo_path, live=live)
        tracker.attach(frames)
        return tracker


create_stereo_tracker = _StereoTrackerFactory()
