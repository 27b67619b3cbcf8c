"""Frame files and previews, written by their own threads behind bounded queues.

Nothing here runs on the control loop. A frame that cannot be written because the disk is
full (or a file-size or quota limit is hit) is dropped and counted (``dropped_disk``) with a
warning through ``on_drop``; it is not a camera fault, and the pressure loop never waits.
A grab thread hands each frame to :meth:`submit`
(never blocks: a full queue drops the frame's file, counts it and says so) and, when a preview
is due, to :meth:`submit_preview`, which is refused while the frame queue is more than half
full: under disk pressure previews go first, frames second, pressure samples never (they do
not pass through here). Each written frame's metadata (with the file's path relative to the
log and its SHA-256) is logged by the writer thread once the file is on disk.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armctl.cameras.encode import downscale, encode_png, tiff_parts, to_preview8

DISK_FULL = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}
WRITER_NICE = 5  # writer threads yield the CPU to the control loop on a busy machine


def lower_priority(nice: int = WRITER_NICE) -> None:
    """Raise this thread's nice value (Linux: per thread). Best effort, never raises."""
    with contextlib.suppress(Exception):
        tid = threading.get_native_id()
        cur = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, max(cur, nice))


@dataclass(slots=True)
class FrameJob:
    camera: str
    image: np.ndarray
    pixel_format: str
    path: Path  # absolute
    rel: str  # relative to the log's folder
    meta: dict[str, Any]  # the frame's /camera/<name>/frame fields, file ones filled in here
    log_time_ns: int
    done: Callable[[FrameJob, int, str], None] | None = None  # (job, nbytes, sha256)


@dataclass(slots=True)
class PreviewJob:
    camera: str
    image: np.ndarray
    pixel_format: str
    log_time_ns: int
    t_ns: int  # wall ns for the message timestamp


@dataclass
class WriterStats:
    files: int = 0
    bytes: int = 0
    dropped: int = 0
    previews: int = 0
    previews_dropped: int = 0
    errors: int = 0
    dropped_disk: int = 0  # frames not written: disk full, file-size or quota limit
    seconds_busy: float = 0.0
    per_camera: dict[str, dict[str, int]] = field(default_factory=dict)


def encode_frame(
    image: np.ndarray, pixel_format: str, image_format: str, png_level: int
) -> list[bytes | memoryview]:
    """The image file as a list of buffers to write one after the other."""
    if pixel_format == "BGR8" and image.ndim == 3:
        image = np.ascontiguousarray(image[..., ::-1])
    if image_format == "png":
        return [encode_png(image, png_level)]
    return list(tiff_parts(image))


class FrameWriter:
    def __init__(
        self,
        *,
        image_format: str,
        png_level: int,
        queue_size: int,
        threads: int,
        on_frame: Callable[[FrameJob], None],
        on_preview: Callable[[PreviewJob, bytes], None] | None,
        on_error: Callable[[str], None],
        preview_factor: int = 8,
        preview_format: str = "png",
        jpeg_quality: int = 80,
        on_drop: Callable[[str], None] | None = None,
    ) -> None:
        self.image_format = image_format
        self.png_level = png_level
        self.preview_factor = preview_factor
        self.preview_format = preview_format
        self.jpeg_quality = jpeg_quality
        self._frames: queue.Queue[FrameJob | None] = queue.Queue(maxsize=queue_size)
        self._previews: queue.Queue[PreviewJob | None] = queue.Queue(maxsize=2)
        self._on_frame = on_frame
        self._on_preview = on_preview
        self._on_error = on_error
        self._on_drop = on_drop
        self._lock = threading.Lock()
        self.stats = WriterStats()
        self._threads = [
            threading.Thread(target=self._frame_loop, name=f"armctl-cam-write-{i}", daemon=True)
            for i in range(threads)
        ]
        self._preview_thread = threading.Thread(
            target=self._preview_loop, name="armctl-cam-preview", daemon=True
        )
        self._made_dirs: set[Path] = set()

    def start(self) -> None:
        for t in self._threads:
            t.start()
        self._preview_thread.start()

    @property
    def load(self) -> float:
        """Fraction of the frame queue in use (0..1)."""
        return self._frames.qsize() / max(self._frames.maxsize, 1)

    @staticmethod
    def _offer(q: queue.Queue, job: Any) -> bool:
        """Queue ``job`` without waiting; False if ``q`` is full."""
        try:
            q.put_nowait(job)
        except queue.Full:
            return False
        return True

    def submit(self, job: FrameJob) -> bool:
        if self._offer(self._frames, job):
            return True
        with self._lock:
            self.stats.dropped += 1
        return False

    def submit_preview(self, job: PreviewJob) -> bool:
        """Queue a preview unless frames wait (the frame queue over half full) or it is full."""
        if self.load <= 0.5 and self._offer(self._previews, job):
            return True
        with self._lock:
            self.stats.previews_dropped += 1
        return False

    def close(self, timeout_s: float = 20.0) -> bool:
        """Write what is queued, then stop the threads. True if everything was written."""
        for _ in self._threads:
            self._put_blocking(self._frames, timeout_s)
        self._put_blocking(self._previews, timeout_s)
        ok = True
        for t in [*self._threads, self._preview_thread]:
            t.join(timeout=timeout_s)
            ok = ok and not t.is_alive()
        return ok

    @staticmethod
    def _put_blocking(q: queue.Queue, timeout_s: float) -> None:
        with contextlib.suppress(queue.Full):
            q.put(None, timeout=timeout_s)

    @staticmethod
    def _jobs(q: queue.Queue) -> Iterator[Any]:
        """A writer thread's jobs from ``q``, at lower priority, until the stop mark (None)."""
        lower_priority()
        while (job := q.get()) is not None:
            yield job

    def _frame_loop(self) -> None:
        for job in self._jobs(self._frames):
            t0 = time.perf_counter()
            try:
                parts = encode_frame(job.image, job.pixel_format, self.image_format, self.png_level)
                h = hashlib.sha256()
                for part in parts:
                    h.update(part)
                digest = h.hexdigest()
                size = sum(len(part) if isinstance(part, bytes) else part.nbytes for part in parts)
                d = job.path.parent
                if d not in self._made_dirs:
                    d.mkdir(parents=True, exist_ok=True)
                    self._made_dirs.add(d)
                tmp = job.path.with_name(job.path.name + ".part")
                try:
                    with open(tmp, "wb") as f:
                        for part in parts:
                            f.write(part)
                    os.replace(tmp, job.path)
                except OSError as e:
                    if e.errno not in DISK_FULL:
                        raise
                    with contextlib.suppress(OSError):
                        tmp.unlink()
                    with self._lock:
                        self.stats.dropped_disk += 1
                    if self._on_drop is not None:
                        self._on_drop(f"frame {job.rel} dropped: {e.strerror or e}")
                    continue
            except Exception as e:  # noqa: BLE001 - reported as a camera fault
                with self._lock:
                    self.stats.errors += 1
                self._on_error(f"cannot write frame {job.rel}: {e}")
                continue
            job.meta["file"] = job.rel
            job.meta["sha256"] = digest
            job.meta["file_bytes"] = size
            with self._lock:
                self.stats.files += 1
                self.stats.bytes += size
                self.stats.seconds_busy += time.perf_counter() - t0
            try:
                self._on_frame(job)
            except Exception as e:  # noqa: BLE001
                self._on_error(f"cannot log frame {job.rel}: {e}")

    def encode_preview(self, image: np.ndarray, pixel_format: str) -> bytes:
        small = to_preview8(downscale(image, self.preview_factor), pixel_format)
        if self.preview_format == "jpeg":
            from PIL import Image  # lazy: Pillow, only for JPEG previews

            buf = io.BytesIO()
            Image.fromarray(small).save(buf, format="JPEG", quality=self.jpeg_quality)
            return buf.getvalue()
        return encode_png(small, 6)

    def _preview_loop(self) -> None:
        for job in self._jobs(self._previews):
            if self._on_preview is None:
                continue
            try:
                data = self.encode_preview(job.image, job.pixel_format)
                self._on_preview(job, data)
                with self._lock:
                    self.stats.previews += 1
            except Exception as e:  # noqa: BLE001
                self._on_error(f"preview failed: {e}")
