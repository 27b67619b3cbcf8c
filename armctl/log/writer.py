"""The run log: one MCAP file per run, JSON messages with jsonschema schemas.

    w = LogWriter("runs/x.mcap")                        # creates parent folders
    w.add_sink(sink)                                    # a LogSink sees it all (armctl.live)
    w.register("/pressure/command", "armctl.PressureCommand")
    w.write("/pressure/command", {...}, log_time_ns=t)  # thread-safe
    w.attach("protocol.yaml", text.encode(), "application/yaml")
    w.metadata("run", {"backend": "fake"})
    w.close({"exit_code": "0", "reason": "done"})       # writes "run_status", finishes

Crash safety: messages are buffered in a zstd chunk that is closed and handed to the OS at
least every ``flush_interval_s`` (checked on every write and by a small background thread),
so a crash or ``kill -9`` loses at most about that much. Attachments and metadata go to the OS
as soon as they are written. :func:`armctl.log.reader.open_log` reads truncated files.

Write failures (disk full, file-size limit, I/O error) are sticky and never raise from the
message path or from another thread: the first one is kept in :attr:`LogWriter.failure`
(e.g. "No space left on device (ENOSPC)"), every later message is dropped (counted in
``dropped_after_failure``) and nothing more is appended, so what reached the disk stays a
readable (truncated) log. The runner polls ``failure`` every sample and stops the run
through the safe state. ``register``/``attach``/``metadata`` raise
:class:`armctl.errors.WriteError` once the log has failed.

Encoding: compact JSON by orjson (numpy arrays and scalars directly); NaN/inf become ``null``.
Each channel numbers its messages 1, 2, 3, ... (MCAP ``sequence``).
Writes after :meth:`LogWriter.close` are dropped and counted in ``dropped_after_close``.
"""

from __future__ import annotations

import base64
import contextlib
import errno
import json
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import orjson

from armctl.errors import ArmctlError, WriteError
from armctl.log.schemas import encode_schema, get_schema
from armctl.outputs import OutputFile
from armctl.version import __version__

if TYPE_CHECKING:
    from armctl.log.cdr import Layout

PROFILE = "armctl"
#: the log format this writer writes once a binary topic is registered (metadata ``log``)
FORMAT = 2
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
ROS2MSG = "ros2msg"  # binary topics (armctl.log.cdr): schema encoding ...
CDR = "cdr"  # ... and message encoding


def _plain(o: Any) -> Any:
    """JSON ``default`` hook: numpy arrays/scalars, tuples and sets to plain Python."""
    tolist = getattr(o, "tolist", None)
    if tolist is not None:
        return tolist()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    if isinstance(o, bytes):
        return base64.b64encode(o).decode("ascii")
    raise TypeError(f"cannot log a value of type {type(o).__name__}")


def _finite(o: Any) -> Any:
    """Replace non-finite floats by None (after converting numpy values)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if hasattr(o, "tolist") or isinstance(o, (set, frozenset)):
        return _finite(_plain(o))
    return o


_ENCODER = json.JSONEncoder(
    separators=(",", ":"), allow_nan=False, ensure_ascii=False, default=_plain
)
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS
_dumps = orjson.dumps


def encode_message(obj: Any) -> bytes:
    """Compact strict JSON bytes (orjson: numpy arrays and scalars directly); NaN/inf are
    written as null."""
    try:
        return _dumps(obj, default=_plain, option=_OPTIONS)
    except orjson.JSONEncodeError:  # e.g. an int beyond 64 bits: the json module's way
        return _ENCODER.encode(_finite(obj)).encode("utf-8")


@runtime_checkable
class LogSink(Protocol):
    """Something that sees what the log gets as it is written (:meth:`LogWriter.add_sink`;
    the live view, :mod:`armctl.live`). Called from the writing thread, outside the writer's
    lock; it must be quick and never block. A sink that raises is dropped (the log goes on)."""

    def on_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: dict[str, str],
    ) -> None: ...

    def on_message(self, topic: str, data: bytes, log_time_ns: int) -> None: ...

    def on_close(self, status: dict[str, str]) -> None: ...


class _Channel:
    __slots__ = ("id", "schema_name", "schema_data", "seq", "info")

    def __init__(
        self, channel_id: int, schema_name: str, schema_data: bytes, info: tuple = ()
    ) -> None:
        self.id = channel_id
        self.schema_name = schema_name
        self.schema_data = schema_data
        self.seq = 0
        self.info = info  # (schema encoding, message encoding, metadata): for sinks


class LogWriter:
    """Thread-safe MCAP writer for one run (see the module docstring)."""

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float = 1.0,
        compression: str = "zstd",
        force: bool = False,
        background: bool = False,
    ) -> None:
        """``background``: compress chunks in a worker thread (bulk writers, see
        :class:`armctl.log.mcap_file.McapFileWriter`)."""
        import mcap  # lazy: the mcap package's version, only for the header

        # lazy: the file writer, only when a log is opened
        from armctl.log.mcap_file import McapFileWriter

        if flush_interval_s <= 0:
            raise ValueError("flush_interval_s must be > 0")
        self.path = Path(path)
        if compression not in ("zstd", "none"):
            raise ValueError("compression must be 'zstd' or 'none'")
        comp = "" if compression == "none" else "zstd"
        self.flush_interval_s = float(flush_interval_s)
        self._lock = threading.Lock()
        # created exclusively (O_EXCL); with force, written beside and renamed at close
        self._output = OutputFile(self.path, force=force, streaming=True, flag="--out")
        self._file = self._output.file
        self._writer = McapFileWriter(
            self._file,
            profile=PROFILE,
            library=f"armctl/{__version__} (mcap records {getattr(mcap, '__version__', '?')})",
            chunk_size=chunk_size,
            compression=comp,
            background=background,
        )
        self._file.flush()
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._channels: dict[str, _Channel] = {}
        self._binary = False  # a binary (CDR) topic registered: metadata "log" written
        self._pending = 0  # messages in the open chunk
        self._last_flush = time.monotonic()
        self._closed = False
        self.message_count = 0
        self.flush_count = 0
        self.dropped_after_close = 0
        self.dropped_after_failure = 0
        self.failure: str | None = None  # why the log could not be written (sticky)
        self._sinks: tuple[LogSink, ...] = ()
        self.sink_failure: str | None = None  # why a sink was dropped
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop, name=f"armctl-log-flush:{self.path.name}", daemon=True
        )
        self._flusher.start()

    # ------------------------------------------------------------------ registration
    def register(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | None = None,
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Add a JSON channel; returns its id. Registering the same topic and schema again
        returns the existing id; the same topic with another schema is a ValueError."""
        if schema is None:
            schema = get_schema(schema_name)
        return self._register(
            topic, schema_name, SCHEMA_ENCODING, encode_schema(schema), MESSAGE_ENCODING, metadata
        )

    def register_layout(
        self, topic: str, layout: Layout, metadata: dict[str, str] | None = None
    ) -> int:
        """Add a binary channel of fixed-size CDR messages (:mod:`armctl.log.cdr`): schema
        encoding ``ros2msg`` (the layout's text), message encoding ``cdr``. Write its messages
        with :meth:`write_encoded` (``layout.pack(...)`` or rows of ``layout.empty(n)``)."""
        if not self._binary:  # the log says its format once it holds a binary topic
            self._binary = True
            self.metadata("log", {"format": str(FORMAT)})
        return self._register(
            topic,
            layout.name,
            ROS2MSG,
            layout.msg_text.encode("utf-8"),
            CDR,
            metadata,
        )

    def register_raw(
        self,
        topic: str,
        schema: tuple[str, str, bytes, str],
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Add a channel with another log's schema as stored: ``(schema name, schema
        encoding, schema bytes, message encoding)`` (:meth:`armctl.log.reader.Log.raw_schema`)."""
        name, encoding, data, message_encoding = schema
        if message_encoding == CDR and not self._binary:
            self._binary = True
            self.metadata("log", {"format": str(FORMAT)})
        return self._register(topic, name, encoding, data, message_encoding, metadata)

    def copy_channel(self, log: Any, topic: str) -> int:
        """Register ``topic`` of another log (:class:`armctl.log.reader.Log`) here with its
        schema and metadata as stored, JSON or binary (a log derived from another: replay
        --predict-only, import-markers, track). A channel whose schema record is missing is
        registered with the built-in schema of its name."""
        info = log.topics()[topic]
        raw = log.raw_schema(topic)
        if raw is None:
            return self.register(topic, info.schema_name, metadata=info.metadata)
        return self.register_raw(topic, raw, info.metadata)

    def _register(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        data: bytes,
        message_encoding: str,
        metadata: dict[str, str] | None,
    ) -> int:
        with self._lock:
            self._check_open()
            ch = self._channels.get(topic)
            if ch is not None:
                binary = schema_encoding == ROS2MSG  # a layout's size is part of its schema
                if ch.schema_name != schema_name or (binary and ch.schema_data != data):
                    raise ValueError(
                        f"topic {topic!r} is already registered with schema {ch.schema_name!r}"
                    )
                return ch.id
            self._check_failed()
            try:
                sid = self._schemas.get((schema_name, data))
                if sid is None:
                    sid = self._writer.add_schema(schema_name, schema_encoding, data)
                    self._schemas[(schema_name, data)] = sid
                meta = {str(k): str(v) for k, v in (metadata or {}).items()}
                cid = self._writer.add_channel(topic, message_encoding, sid, meta)
                info = (schema_encoding, message_encoding, meta)
                self._channels[topic] = _Channel(cid, schema_name, data, info)
                self._file.flush()
            except OSError as e:
                self._fail(e)
                self._check_failed()
        for sink in self._sinks:
            try:
                sink.on_channel(topic, schema_name, schema_encoding, data, *info[1:])
            except Exception as e:  # noqa: BLE001 - a viewer never stops the log
                self._drop_sink(sink, e)
        return cid

    # ------------------------------------------------------------------ sinks
    def add_sink(self, sink: LogSink) -> None:
        """Show ``sink`` every channel (those registered so far at once) and every message
        written by :meth:`write`/:meth:`write_encoded`/:meth:`write_encoded_many` from now on,
        then the close status (the bulk copies of ``replay --predict-only`` are not shown)."""
        if not isinstance(sink, LogSink):
            raise TypeError(f"{type(sink).__name__} is not a LogSink")
        with self._lock:
            chans = [(t, c.schema_name, c.schema_data, c.info) for t, c in self._channels.items()]
            self._sinks = (*self._sinks, sink)
        try:
            for topic, name, data, (enc, msg_enc, meta) in chans:
                sink.on_channel(topic, name, enc, data, msg_enc, meta)
        except Exception as e:  # noqa: BLE001 - a viewer never stops the log
            self._drop_sink(sink, e)

    def _drop_sink(self, sink: LogSink, e: Exception) -> None:
        self._sinks = tuple(s for s in self._sinks if s is not sink)
        if self.sink_failure is None:
            self.sink_failure = f"{type(sink).__name__}: {type(e).__name__}: {e}"

    def topics(self) -> dict[str, str]:
        """Registered topics -> schema names."""
        with self._lock:
            return {t: c.schema_name for t, c in self._channels.items()}

    # ------------------------------------------------------------------ writing
    def write(
        self,
        topic: str,
        obj: Any,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Log one message (a JSON-able dict) on a registered topic. Thread-safe."""
        self.write_encoded(topic, encode_message(obj), log_time_ns, publish_time_ns)

    def write_encoded(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Like :meth:`write` for an already JSON-encoded message (bytes)."""
        self.write_encoded_many([(topic, data, log_time_ns, publish_time_ns)])

    def write_encoded_many(self, items: list[tuple[str, bytes, int, int | None]]) -> None:
        """Like :meth:`write_encoded` for many ``(topic, data, log_time_ns, publish_time_ns)``
        in order, under one lock acquisition (bulk writers: ``replay --predict-only``)."""
        with self._lock:
            if self._closed or self.failure is not None:
                self._count_dropped(len(items))
                return
            channels = self._channels
            add = self._writer.add_message
            try:
                for topic, data, log_time, pub in items:
                    try:
                        ch = channels[topic]
                    except KeyError:
                        raise KeyError(f"topic {topic!r} is not registered") from None
                    ch.seq += 1
                    log_time = int(log_time)
                    add(ch.id, ch.seq, log_time, log_time if pub is None else int(pub), data)
                    self.message_count += 1
                    self._pending += 1
                if time.monotonic() - self._last_flush >= self.flush_interval_s:
                    self._flush_locked()
            except OSError as e:
                self._fail(e)
        for sink in self._sinks:
            try:
                for topic, data, log_time, _ in items:
                    sink.on_message(topic, data, int(log_time))
            except Exception as e:  # noqa: BLE001 - a viewer never stops the log
                self._drop_sink(sink, e)

    def next_sequence(self, topic: str) -> tuple[int, int]:
        """``(channel id, sequence number of its next message)`` of a registered topic, for
        :meth:`write_record_groups` (one writer thread)."""
        with self._lock:
            try:
                ch = self._channels[topic]
            except KeyError:
                raise KeyError(f"topic {topic!r} is not registered") from None
            return ch.id, ch.seq + 1

    def write_record_groups(
        self, groups: list[tuple[str, Any, Any, Any, Any]], n_rows: int
    ) -> None:
        """Message records of several topics for rows 0 .. n_rows - 1 (a batch of samples),
        already framed with the channel ids and the sequence numbers of :meth:`next_sequence`
        (:func:`armctl.log.framing.frame`): per topic ``(topic, body, n + 1
        offsets in it, n log times, n rows (ascending))``. The topics' chunks are cut at the
        same rows (:meth:`McapFileWriter.add_record_groups`)."""
        with self._lock:
            n = sum(len(g[3]) for g in groups)
            if self._closed or self.failure is not None:
                self._count_dropped(n)
                return
            chans = [self._channels[g[0]] for g in groups]
            try:
                self._writer.add_record_groups(
                    [(ch.id, *g[1:]) for ch, g in zip(chans, groups, strict=True)], n_rows
                )
                for ch, g in zip(chans, groups, strict=True):
                    ch.seq += len(g[3])
                self.message_count += n
                self._pending += n
                if time.monotonic() - self._last_flush >= self.flush_interval_s:
                    self._flush_locked()
            except OSError as e:
                self._fail(e)

    def copy_chunks(self, path: str | Path, chunks: list[tuple[Any, int]]) -> int:
        """Copy one-channel chunks of another armctl log verbatim (no decompression):
        ``chunks`` are ``(ChunkIndex, channel id)`` of ``path``, the channel registered here
        under the same id. Returns the number of messages copied (``replay --predict-only``
        copies the recorded topics this way)."""
        n = 0
        with self._lock, open(path, "rb") as f:
            self._check_open()
            self._flush_locked()
            for ci, cid in chunks:
                f.seek(ci.chunk_start_offset)
                chunk = f.read(ci.chunk_length)
                f.seek(ci.message_index_offsets[cid])
                index = f.read(ci.message_index_length)
                before = self._writer._counts[cid]
                self._writer.copy_chunk(chunk, index, ci, cid)
                n += self._writer._counts[cid] - before
            self._channels_seq_from_counts()
            self.message_count += n
            self._file.flush()
        return n

    def _channels_seq_from_counts(self) -> None:
        """After copying: a channel's next sequence number continues after its copies."""
        counts = self._writer._counts
        for ch in self._channels.values():
            ch.seq = max(ch.seq, counts.get(ch.id, 0))

    def attach(
        self, name: str, data: bytes, media_type: str, log_time_ns: int | None = None
    ) -> None:
        """Store a file (protocol, arm, rig, ...) in the log; on disk when this returns."""
        t = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            self._check_open()
            self._check_failed()
            try:
                self._writer.add_attachment(t, t, name, media_type, bytes(data))
                self._file.flush()
            except OSError as e:
                self._fail(e)
                self._check_failed()

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """Store a named string->string record (values are converted with str())."""
        record = {str(k): _meta_str(v) for k, v in values.items()}
        with self._lock:
            self._check_open()
            self._check_failed()
            try:
                self._writer.add_metadata(name, record)
                self._file.flush()
            except OSError as e:
                self._fail(e)
                self._check_failed()

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS now."""
        with self._lock:
            if not self._closed and self.failure is None:
                try:
                    self._flush_locked()
                except OSError as e:
                    self._fail(e)

    def close(self, status: dict[str, Any] | None = None) -> None:
        """Write metadata ``run_status`` (``status`` plus ``closed_utc``) and finish the
        file. Idempotent: later calls do nothing."""
        with self._lock:
            if self._closed:
                return
            record = {str(k): _meta_str(v) for k, v in (status or {}).items()}
            record.setdefault("closed_utc", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
            try:
                if self.failure is None:
                    self._writer.close_chunk()  # every message is on disk before run_status
                    self._writer.add_metadata("run_status", record)
                    self._writer.finish()
            except OSError as e:
                self._fail(e)
            finally:
                self._closed = True
                self._stop.set()
                if self.failure is None:
                    try:
                        self._output.commit()  # fsync: a finished log survives a power cut
                    except ArmctlError as e:
                        self.failure = str(e)
                if self.failure is not None:
                    self._output.abandon()  # keep what reached the disk: a truncated log
        if self.failure is None:  # chunks cut small by the flushes: re-chunked once, atomically
            # lazy: the compaction reads the log back: reader imports at close only
            from armctl.log.compact import compact

            with contextlib.suppress(ArmctlError, OSError):  # else the log stays as written
                compact(self.path, self._writer.chunk_size, self._writer.compression)
        for sink in self._sinks:
            try:
                sink.on_close(record)
            except Exception as e:  # noqa: BLE001 - a viewer never stops the log
                self._drop_sink(sink, e)
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc is None:
            self.close({"exit_code": "0", "reason": "done"})
        else:
            self.close({"exit_code": "1", "reason": f"{type(exc).__name__}: {exc}"})

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"log {self.path} is closed")

    def _check_failed(self) -> None:
        if self.failure is not None:
            raise WriteError(f"the log {self.path} could not be written: {self.failure}")

    def _fail(self, e: OSError) -> None:
        """Remember the first write failure; nothing more is appended to the file."""
        if self.failure is None:
            name = errno.errorcode.get(e.errno or 0)
            why = e.strerror or str(e)
            self.failure = f"{why} ({name})" if name else why

    def _count_dropped(self, n: int) -> None:
        if self._closed:
            self.dropped_after_close += n
        else:
            self.dropped_after_failure += n

    def _flush_locked(self) -> None:
        self._writer.close_chunk()
        self._writer.drain()
        self._file.flush()
        self._pending = 0
        self.flush_count += 1
        self._last_flush = time.monotonic()

    def _flush_loop(self) -> None:
        period = min(0.25, self.flush_interval_s / 4)
        while not self._stop.wait(period):
            if self._pending and time.monotonic() - self._last_flush >= self.flush_interval_s:
                with self._lock:
                    if not self._closed and self._pending and self.failure is None:
                        try:
                            self._flush_locked()
                        except OSError as e:
                            self._fail(e)


def _meta_str(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, default=_plain, separators=(",", ":"))
    return str(v)
