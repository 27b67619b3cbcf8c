"""Read an armctl MCAP log, complete or truncated, without ever modifying it.

    log = open_log("runs/x.mcap")        # InputError (exit 2) if missing or not MCAP
    log.truncated, log.error             # True + the reader's error text after a crash
    log.topics()                         # {topic: TopicInfo(schema_name, count, first_ns, ...)}
    log.metadata()                       # {"run": {...}, "run_status": {...}}
    log.attachments()                    # [Attachment(name, media_type, data, ...)]
    for topic, t_ns, obj in log.iter_messages(["/pressure/command"]):
        ...

A complete file (footer and summary present) is read through its index (messages in log-time
order; a topic filter skips chunks without that topic). Otherwise the file is read as a
stream (``NonSeekingReader``, file order) up to the first record that cannot be read: every
complete chunk, attachment and metadata record before it is recovered, ``truncated`` becomes
True and ``error`` says what stopped the read. Messages are JSON-decoded only for the
topics asked for.

Damage (bit flips, zeroed blocks, lengths that claim more than the file holds) never raises
anything but :class:`InputError` and never reads more than the file holds: every length
field is checked against the file (or its record) before anything is allocated, every chunk's
CRC is checked, a damaged chunk or record is skipped (``log.warnings`` says what, at which
offset), and a damaged index makes the reader fall back to reading the file front to back.
Counting a truncated file (``armctl info``) reads the message index records after each chunk
instead of decompressing it.

Speed: the summary's many ChunkIndex records are parsed with ``struct`` (mcap's reader for any
summary that is not plainly well formed); chunks are decompressed and CRC-checked in two
threads a few chunks ahead of the reading; :meth:`Log.read_columns` reads the per-sample topics
of armctl's writer as numpy columns through fixed layouts (:mod:`armctl.log.fastjson`), and
says when a topic does not fit its layout so the caller can take the general path.
"""

from __future__ import annotations

import bisect
import contextlib
import gc
import io
import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson

from armctl.errors import InputError
from armctl.log.crc import crc32

if TYPE_CHECKING:
    from armctl.log import cdr

FastSpec = Any  # (first message bytes) -> fastjson.Layout | None: see armctl.log.fastjson

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 256 * 1024 * 1024  # largest uncompressed chunk accepted (armctl writes 1 MiB)
MAX_WARNINGS = 20  # warnings kept per log (the count of skipped parts is always exact)


@dataclass
class TopicInfo:
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    channel_id: int
    metadata: dict[str, str] = field(default_factory=dict)
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None:
            return None
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if span > 0 else None


@dataclass
class Attachment:
    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    size: int
    data: bytes | None = None  # None in attachment_index()

    def text(self) -> str:
        return (self.data or b"").decode("utf-8", errors="replace")


@dataclass
class Message:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    schema_name: str
    data: bytes

    def decode(self) -> Any:
        return _loads(self.data)


class Log:
    """An opened log; see the module docstring. Cheap to create: reads lazily."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.truncated = False
        self.error: str | None = None
        self.profile = ""
        self.library = ""
        self._indexed = False
        self._summary: Any = None
        self._scan: _Scan | None = None
        self._span_cache: dict[int, tuple[int | None, int | None]] | None = None
        self.warnings: list[str] = []  # what was skipped (damaged chunks, records, index)
        self.skipped = 0  # how many damaged parts were skipped
        self.undecoded = 0  # messages read_json could not decode
        self._layouts: dict[str, cdr.Layout] | None = None
        self._open()

    def warn(self, text: str) -> None:
        self.skipped += 1
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(text)
        elif len(self.warnings) == MAX_WARNINGS:
            self.warnings.append("... (more damaged parts skipped)")

    def _degrade(self, what: str, e: BaseException) -> None:
        """The index is damaged: forget it and read the file front to back."""
        self.warn(f"the log's index is damaged ({what}: {_err(e)}); read front to back")
        self._indexed = False
        self._summary = None
        self._span_cache = None
        self._layouts = None
        self._scan = self._stream_scan()
        if self._scan.error is not None:
            self.truncated = True
            if self.error is None:
                self.error = self._scan.error

    # ----------------------------------------------------------------- opening
    def _open(self) -> None:
        from mcap.reader import SeekingReader

        try:
            size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                head = f.read(len(MAGIC))
                if head != MAGIC:
                    raise InputError("not an MCAP file (bad magic)", file=str(self.path))
                f.seek(max(0, size - len(MAGIC)))
                tail = f.read(len(MAGIC))
                f.seek(0)
                reader = SeekingReader(f)
                try:
                    header = reader.get_header()
                    self.profile, self.library = header.profile, header.library
                except Exception as e:  # noqa: BLE001 - a file cut inside its header
                    self.truncated = True
                    self.error = f"header: {_err(e)}"
                if self.truncated:
                    pass
                elif tail == MAGIC and size > 2 * len(MAGIC):
                    try:
                        self._summary = _quick_summary(f, size)
                    except Exception:  # noqa: BLE001 - anything unusual: mcap's own reader
                        f.seek(0)
                        self._summary = _NOT_READ
                    try:
                        if self._summary is _NOT_READ:
                            self._summary = reader.get_summary()
                    except Exception as e:  # noqa: BLE001 - garbage where a footer would be
                        self._summary = None
                        self.truncated = True
                        self.error = f"summary: {_err(e)}"
                    else:
                        sm = self._summary
                        self._indexed = (
                            sm is not None
                            and sm.statistics is not None
                            and (bool(sm.chunk_indexes) or sm.statistics.message_count == 0)
                        )
                else:
                    self.truncated = True
        except InputError:
            raise
        except FileNotFoundError:
            raise InputError("no such file", file=str(self.path)) from None
        except IsADirectoryError:
            raise InputError("is a directory, not an MCAP file", file=str(self.path)) from None
        except PermissionError:
            raise InputError("permission denied", file=str(self.path)) from None
        except OSError as e:
            raise InputError(f"cannot read: {e.strerror or e}", file=str(self.path)) from None
        if self._indexed:
            try:
                self._check_index()
            except Exception as e:  # noqa: BLE001 - any damage: read the file as a stream
                self._degrade("summary", e)
            return
        if not self._indexed:
            self._scan = self._stream_scan()
            if self._scan.error is not None:
                self.truncated = True
                self.error = self._scan.error if self.error is None else self.error
            elif self.truncated and self.error is None:
                self.error = "file ends without an MCAP footer (writer did not finish)"

    def _stream_scan(self) -> _Scan:
        """One pass over the stream: schemas, channels, counts, metadata, attachments."""
        scan = _Scan()
        walker = _StreamWalker(self.path, topics=None, want_data=False, warn=self.warn, count=True)
        try:
            for item in walker:
                if item[0] == "message":
                    scan.count(item[3], item[5])
                elif item[0] == "counted":
                    scan.count_many(*item[1:])
                elif item[0] == "metadata":
                    scan.metadata[item[1].name] = dict(item[1].metadata)
                elif item[0] == "attachment":
                    scan.attachments.append(_attachment(item[1]))
        except Exception as e:  # noqa: BLE001 - stop at the first unreadable record
            scan.error = _err(e)
        scan.schemas = walker.schemas
        scan.channels = walker.channels
        if scan.error is None and not walker.footer:
            scan.error = "the file ends without an MCAP footer (the writer did not finish)"
        return scan

    def _check_index(self) -> None:
        """Every offset and length of the summary lies inside the file (ValueError if not)."""
        size = self.path.stat().st_size
        sm = self._summary
        for ci in sm.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > size or ci.chunk_length < 9:
                raise ValueError(f"chunk index claims bytes past the end of the file ({size})")
            for off in ci.message_index_offsets.values():
                if off + 15 > size:
                    raise ValueError("a message index offset lies past the end of the file")
        for ix in [*sm.attachment_indexes, *sm.metadata_indexes]:
            if ix.offset + ix.length > size:
                raise ValueError(f"an index entry claims bytes past the end of the file ({size})")

    def _indexed_call(self, what: str, fn: Any) -> Any:
        """``fn()`` on the indexed file; on damage, degrade to the stream scan (None)."""
        if not self._indexed:
            return None
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - a damaged index or record
            self._degrade(what, e)
            return None

    # ----------------------------------------------------------------- summary data
    @property
    def complete(self) -> bool:
        return not self.truncated

    @property
    def indexed(self) -> bool:
        """Read through the file's index (a complete file whose summary is undamaged)."""
        return self._indexed

    def _schema_of(self, schemas: dict[int, Any], sid: int) -> tuple[str, str]:
        s = schemas.get(sid)
        return (s.name, s.encoding) if s is not None else ("", "")

    def _spans(self) -> dict[int, tuple[int | None, int | None]]:
        if self._span_cache is None:
            self._span_cache = _spans_from_index(self.path, self._summary)
        return self._span_cache

    def topics(self) -> dict[str, TopicInfo]:
        """Every channel (including those with no messages) with counts and time span."""
        got = self._indexed_call("message index", self._indexed_topics)
        return got if got is not None else self._scanned_topics()

    def _indexed_topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        s = self._summary
        stats = s.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        spans = self._spans()
        for cid, ch in s.channels.items():
            name, enc = self._schema_of(s.schemas, ch.schema_id)
            first, last = spans.get(cid, (None, None))
            out[ch.topic] = TopicInfo(
                ch.topic,
                name,
                enc,
                ch.message_encoding,
                cid,
                dict(ch.metadata),
                counts.get(cid, 0),
                first,
                last,
            )
        return out

    def _scanned_topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        scan = self._scan
        assert scan is not None
        for cid, ch in scan.channels.items():
            name, enc = self._schema_of(scan.schemas, ch.schema_id)
            n, first, last = scan.per_channel.get(cid, (0, None, None))
            out[ch.topic] = TopicInfo(
                ch.topic, name, enc, ch.message_encoding, cid, dict(ch.metadata), n, first, last
            )
        return out

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics().values())

    @property
    def start_ns(self) -> int | None:
        if self._indexed and self._summary.statistics is not None:
            st = self._summary.statistics
            return st.message_start_time if st.message_count else None
        firsts = [t.first_ns for t in self.topics().values() if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        if self._indexed and self._summary.statistics is not None:
            st = self._summary.statistics
            return st.message_end_time if st.message_count else None
        lasts = [t.last_ns for t in self.topics().values() if t.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def duration_s(self) -> float:
        a, b = self.start_ns, self.end_ns
        return (b - a) / 1e9 if a is not None and b is not None else 0.0

    def schemas(self) -> dict[str, dict[str, Any]]:
        """Schema name -> parsed JSON schema (jsonschema-encoded schemas only; a damaged one
        is left out with a warning)."""
        table = self._summary.schemas if self._indexed else self._scan.schemas  # type: ignore[union-attr]
        out: dict[str, dict[str, Any]] = {}
        for s in table.values():
            if s.encoding == "jsonschema":
                try:
                    obj = json.loads(s.data)
                except (ValueError, UnicodeDecodeError) as e:
                    self.warn(f"schema {s.name!r} is damaged ({type(e).__name__}); left out")
                    continue
                if isinstance(obj, dict):
                    out[s.name] = obj
        return out

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        got = self._indexed_call("metadata index", self._indexed_metadata)
        if got is not None:
            return got
        return {k: dict(v) for k, v in self._scan.metadata.items()}  # type: ignore[union-attr]

    def _indexed_metadata(self) -> dict[str, dict[str, str]]:
        from mcap.reader import SeekingReader

        out: dict[str, dict[str, str]] = {}
        with open(self.path, "rb") as f:
            r = SeekingReader(f)
            r._summary = self._summary  # reuse the summary already read
            for m in r.iter_metadata():
                out[m.name] = dict(m.metadata)
        return out

    def attachment_index(self) -> list[Attachment]:
        """Attachments without their data (name, media type, size, times)."""
        if not self._indexed:
            return [
                Attachment(a.name, a.media_type, a.log_time_ns, a.create_time_ns, a.size)
                for a in self._scan.attachments  # type: ignore[union-attr]
            ]
        return [
            Attachment(a.name, a.media_type, a.log_time, a.create_time, a.data_size)
            for a in self._summary.attachment_indexes
        ]

    def attachments(self) -> list[Attachment]:
        """Attachments with their data."""
        got = self._indexed_call("attachment index", self._indexed_attachments)
        if got is not None:
            return got
        return list(self._scan.attachments)  # type: ignore[union-attr]

    def _indexed_attachments(self) -> list[Attachment]:
        from mcap.reader import SeekingReader

        with open(self.path, "rb") as f:
            r = SeekingReader(f)
            r._summary = self._summary
            return [_attachment(a) for a in r.iter_attachments()]

    def attachment(self, name: str) -> Attachment | None:
        for a in self.attachments():
            if a.name == name:
                return a
        return None

    # ----------------------------------------------------------------- messages
    def _iter_tuples(
        self, topics: Iterable[str] | str | None
    ) -> Iterator[tuple[str, int, int, int, str, bytes]]:
        """(topic, log_time, publish_time, sequence, schema_name, data) for wanted topics."""
        wanted = {topics} if isinstance(topics, str) else (None if topics is None else set(topics))
        try:
            if self._indexed:
                yield from _indexed_messages(self.path, self._summary, wanted, self.warn)
                return
            for item in _StreamWalker(self.path, topics=wanted, want_data=True, warn=self.warn):
                if item[0] == "message":
                    _, topic, schema_name, _, seq, lt, pt, data = item
                    yield topic, lt, pt, seq, schema_name, data
        except Exception as e:  # noqa: BLE001 - truncated or corrupt data: stop cleanly
            self.truncated = True
            if self.error is None:
                self.error = _err(e)

    def iter_raw(self, topics: Iterable[str] | str | None = None) -> Iterator[Message]:
        """Undecoded messages (log-time order if indexed, else file order). Stops cleanly at
        the first unreadable record, setting ``truncated`` and ``error``."""
        for t in self._iter_tuples(topics):
            yield Message(*t)

    def read_json(
        self,
        topics: Iterable[str],
        *,
        until: dict[str, bytes] | None = None,
        having: dict[str, bytes] | None = None,
    ) -> dict[str, tuple[list[int], list[Any]]]:
        """Bulk read and decode: topic -> (log times, decoded messages) for the topics asked
        for, each topic in the order :meth:`iter_raw` gives (log-time order when indexed).

        An indexed file's chunks are cut into one JSON array per topic with numpy (the message
        index gives each message's place) and decoded by one orjson call; only the chunks of
        the topics asked for are decompressed. ``until[topic]``: decode each message only up
        to the first occurrence of these bytes (e.g. ``b',"segments":'``), closing the object
        there: a projection for messages whose wanted fields come first; the caller checks the
        fields it needs are there. ``having[topic]``: only the messages holding these bytes
        (before the cut; e.g. ``b'"source":"measured"'``), the others are not decoded.
        Undecodable messages are left out (counted in ``self.undecoded``). A truncated file
        takes the streaming path."""
        return self.read_columns(topics, until=until, having=having)[0]

    def read_columns(
        self,
        topics: Iterable[str],
        *,
        until: dict[str, bytes] | None = None,
        having: dict[str, bytes] | None = None,
        fast: dict[str, FastSpec] | None = None,
    ) -> tuple[dict[str, tuple[list[int], list[Any]]], dict[str, Any]]:
        """:meth:`read_json`, and for the topics of ``fast`` columns read without decoding
        each message (:mod:`armctl.log.fastjson`): ``fast[topic](first message)`` gives the
        topic's layout (numpy extract, row width[, C program]; None: none), read by the C
        parser when it is built (see _FastTopic). Returns (decoded, columns):
        ``columns[topic]`` is the tuple of column arrays of every message of ``topic`` read
        (the same messages, in the same order, :meth:`read_json` would decode), or None when
        the layout did not hold for every message, when the topic has no messages or when the
        file is not indexed; the fast topics are not in ``decoded`` (nothing of them is
        decoded, ``undecoded`` does not count them). Damaged chunks are skipped and reported
        as :meth:`read_json` does."""
        wanted = list(dict.fromkeys(topics))
        until = until or {}
        having = having or {}
        fast = {t: f for t, f in (fast or {}).items() if t in wanted}
        if self._indexed:
            try:
                return _bulk_json(self.path, self._summary, wanted, until, self, having, fast)
            except Exception as e:  # noqa: BLE001 - a damaged index: read front to back
                self._degrade("chunk index", e)
        general = [t for t in wanted if t not in fast]
        out: dict[str, tuple[list[int], list[Any]]] = {t: ([], []) for t in general}
        datas: dict[str, list[bytes]] = {t: [] for t in general}
        for topic, lt, _, _, _, data in self._iter_tuples(general):
            got = _projected(data, until.get(topic), having.get(topic))
            if got is None:
                continue
            data = got
            out[topic][0].append(lt)
            datas[topic].append(data)
        for t in general:
            objs, bad = loads_many(datas[t])
            if bad:  # keep times and objects paired: one by one
                good = [(lt, _try_loads(d)) for lt, d in zip(out[t][0], datas[t], strict=True)]
                good = [(lt, o) for lt, o in good if o is not None]
                out[t] = ([g[0] for g in good], [g[1] for g in good])
                self.undecoded += bad
            else:
                out[t] = (out[t][0], objs)
        return out, dict.fromkeys(fast)

    def iter_messages(
        self, topics: Iterable[str] | str | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` for the topics asked for (all if None):
        JSON as decoded by orjson, a binary (CDR) message as a dict of its fields (fixed
        arrays as lists). A binary message of the wrong length is left out and counted in
        ``undecoded``."""
        loads = _loads
        binary = self._binary_layouts()
        if binary:
            from armctl.log import cdr
        for topic, t, _, _, _, data in self._iter_tuples(topics):
            lay = binary.get(topic)
            if lay is None:
                yield topic, t, loads(data)
                continue
            if len(data) != lay.length or bytes(data[:4]) != cdr.HEADER:
                self.undecoded += 1
                continue
            yield topic, t, cdr.as_dicts(lay, lay.unpack(data))[0]

    # ----------------------------------------------------------------- binary topics
    @property
    def format(self) -> int:
        """The log format: 2 for logs with binary per-sample topics (metadata ``log``), 1
        for every log written before."""
        v = self.metadata().get("log", {}).get("format", "1")
        return int(v) if v.isdigit() else 1

    def _binary_layouts(self) -> dict[str, cdr.Layout]:
        """topic -> Layout of every channel with ``cdr`` messages of a fixed-size ros2msg
        schema (a schema outside that subset, or damaged: not read as columns, warned)."""
        if self._layouts is not None:
            return self._layouts
        sm: Any = self._summary if self._indexed else self._scan
        out: dict[str, cdr.Layout] = {}
        binary = [
            ch
            for ch in (sm.channels.values() if sm is not None else ())
            if ch.message_encoding == "cdr"
        ]
        if binary:
            from armctl.log import cdr

            for ch in binary:
                sch = sm.schemas.get(ch.schema_id)
                if ch.message_encoding != "cdr" or sch is None or sch.encoding != "ros2msg":
                    continue
                try:
                    out[ch.topic] = cdr.parse_msg(sch.name, bytes(sch.data).decode("utf-8"))
                except (cdr.SchemaError, UnicodeDecodeError) as e:
                    self.warn(f"topic {ch.topic}: schema not readable as columns ({e})")
        self._layouts = out
        return out

    def raw_schema(self, topic: str) -> tuple[str, str, bytes, str] | None:
        """(schema name, schema encoding, schema bytes, message encoding) of a topic, as
        stored (to copy a channel into another log verbatim); None for an unknown topic."""
        sm: Any = self._summary if self._indexed else self._scan
        for ch in (sm.channels if sm is not None else {}).values():
            if ch.topic == topic:
                sch = sm.schemas.get(ch.schema_id)
                if sch is None:
                    return None
                return sch.name, sch.encoding, bytes(sch.data), ch.message_encoding
        return None

    def layout(self, topic: str) -> cdr.Layout | None:
        """The fixed-size layout of a binary topic (None for JSON topics)."""
        return self._binary_layouts().get(topic)

    def table(self, topic: str) -> Any:
        """Every message of a per-sample topic as one numpy structured array in log-time
        order: ``log_time_ns`` (int64), then the message's fields (fixed arrays as (n, k)
        columns; e.g. ``t["kpa"]``, ``t["sample"]``). Binary topics are read without parsing
        (:mod:`armctl.log.columns`); the per-sample topics of format-1 logs (JSON) are decoded
        by orjson into the same columns (:mod:`armctl.log.topics`). ``.to_pandas()``-like
        use: ``pandas.DataFrame({k: t[k] for k in t.dtype.names})``. A topic that is neither
        is an InputError; damaged chunks are skipped with a warning."""
        lay = self.layout(topic)
        if lay is None:
            from armctl.log.topics import format1_table

            info = self.topics().get(topic)
            if info is None:
                raise InputError(f"the log has no topic {topic}", file=str(self.path))
            got = format1_table(self, topic, info.schema_name)
            if got is None:
                raise InputError(
                    f"{topic} ({info.schema_name}) is not a per-sample topic: read it with "
                    "iter_messages",
                    file=str(self.path),
                )
            return got
        if self._indexed:
            try:
                return self._indexed_table(topic, lay)
            except Exception as e:  # noqa: BLE001 - a damaged index: read front to back
                self._degrade("chunk index", e)
        from armctl.log import columns

        items = ((t, data) for _, t, _, _, _, data in self._iter_tuples([topic]))
        return columns.from_messages(lay, items, self.warn)

    def _indexed_table(self, topic: str, lay: cdr.Layout) -> Any:
        import numpy as np

        from armctl.log import columns

        cid = next(c for c, ch in self._summary.channels.items() if ch.topic == topic)
        chunks = [ci for ci in self._summary.chunk_indexes if cid in ci.message_index_offsets]
        chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
        decompress = _decompressor()
        size = self.path.stat().st_size
        parts = []
        bad = 0
        with open(self.path, "rb") as fh, _mapped(fh) as f:
            for ci in chunks:
                try:
                    pairs = columns.message_index(f, ci.message_index_offsets[cid], size, cid)
                    if not len(pairs):
                        continue
                    record = _read_record(f, ci.chunk_start_offset, ci.chunk_length, size, 0x06)
                    raw = _chunk_body(record, decompress)
                except Exception as e:  # noqa: BLE001 - a damaged chunk: skip it, say so
                    self.warn(f"chunk at offset {ci.chunk_start_offset} skipped: {_err(e)}")
                    continue
                recs, b = columns.gather(raw, pairs[:, 1].astype(np.int64), cid, lay)
                bad += b
                parts.append(recs)
        if bad:
            self.warn(
                f"{topic}: {bad} message(s) of the wrong shape left out (not {lay.length}-byte "
                f"{lay.name} records)"
            )
        return columns.to_table(lay, parts)

    def messages(self, topic: str) -> list[tuple[int, Any]]:
        """All ``(log_time_ns, obj)`` of one topic."""
        return [(t, obj) for _, t, obj in self.iter_messages([topic])]

    def __repr__(self) -> str:
        state = "truncated" if self.truncated else "complete"
        return f"<Log {self.path} {state}>"


class _Scan:
    def __init__(self) -> None:
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.per_channel: dict[int, tuple[int, int | None, int | None]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[Attachment] = []
        self.error: str | None = None

    def count_many(self, cid: int, n: int, first: int, last: int) -> None:
        m, a, b = self.per_channel.get(cid, (0, None, None))
        self.per_channel[cid] = (
            m + n,
            first if a is None or first < a else a,
            last if b is None or last > b else b,
        )

    def count(self, cid: int, t: int) -> None:
        n, a, b = self.per_channel.get(cid, (0, None, None))
        self.per_channel[cid] = (
            n + 1,
            t if a is None or t < a else a,
            t if b is None or t > b else b,
        )


def _spans_from_index(path: Path, summary: Any) -> dict[int, tuple[int | None, int | None]]:
    """Exact per-channel first/last log time from the message index records, reading only
    the chunks that can hold the extremes (no chunk is decompressed)."""
    import numpy as np

    by_channel: dict[int, list[Any]] = {}
    for ci in summary.chunk_indexes:
        for cid in ci.message_index_offsets:
            by_channel.setdefault(cid, []).append(ci)
    spans: dict[int, tuple[int | None, int | None]] = {}
    size = path.stat().st_size
    with open(path, "rb") as fh, _mapped(fh) as f:

        def times(ci: Any, cid: int) -> Any:
            """The log times of a MessageIndex record (none if another record is there)."""
            at = ci.message_index_offsets[cid]
            f.seek(at)
            head = f.read(15)
            if len(head) < 15:
                raise ValueError(f"message index at offset {at} past the end of the file")
            op, _, _, alen = struct.unpack("<BQHI", head)
            if op != 0x07:
                return np.zeros(0, np.uint64)
            if alen % 16 or alen > size - at - 15:
                raise ValueError(f"message index at offset {at} claims bytes it does not hold")
            return np.frombuffer(f.read(alen), "<u8")[0::2]

        for cid, chunks in by_channel.items():
            first: int | None = None
            for ci in sorted(chunks, key=lambda c: c.message_start_time):
                if first is not None and ci.message_start_time >= first:
                    break
                ts = times(ci, cid)
                if len(ts):
                    first = int(ts.min()) if first is None else min(first, int(ts.min()))
            last: int | None = None
            for ci in sorted(chunks, key=lambda c: c.message_end_time, reverse=True):
                if last is not None and ci.message_end_time <= last:
                    break
                ts = times(ci, cid)
                if len(ts):
                    last = int(ts.max()) if last is None else max(last, int(ts.max()))
            spans[cid] = (first, last)
    return spans


def _loads(data: bytes | memoryview) -> Any:
    """The one decode path for a message's JSON (orjson: bytes or memoryview, no copy)."""
    return orjson.loads(data)


def loads_many(datas: list[bytes]) -> tuple[list[Any], int]:
    """Decode many JSON messages in one call: (objects, number that could not be decoded and
    are left out)."""
    if not datas:
        return [], 0
    try:
        objs = orjson.loads(b"[" + b",".join(datas) + b"]")
        if len(objs) == len(datas):
            return objs, 0
    except orjson.JSONDecodeError:
        pass
    objs, bad = [], 0  # one bad message (or one holding a top-level comma list): one by one
    for d in datas:
        try:
            objs.append(orjson.loads(d))
        except orjson.JSONDecodeError:
            bad += 1
    return objs, bad


_MSG = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_REC = struct.Struct("<BQ")  # opcode, record length


@contextlib.contextmanager
def _mapped(f: Any) -> Iterator[Any]:
    """The file memory-mapped (seek and read as a file), or the file itself where it cannot
    be mapped. Thousands of small seeks and reads (a record, its message index, ...) then
    cost no system call, and the thread does not let go of the GIL for each: with the chunk
    threads running, getting it back again took as long as the read itself."""
    import mmap

    try:
        m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):  # empty, a pipe
        yield f
        return
    try:
        yield m
    finally:
        m.close()


def _read_record(f: Any, offset: int, length: int, size: int, opcode: int) -> bytes:
    """The body of the record at ``offset`` whose full length (with its 9-byte header) is
    ``length``, checked against the file ``size`` before reading (ValueError if damaged)."""
    if offset < 0 or length < 9 or offset + length > size:
        raise ValueError(f"record at offset {offset} claims bytes past the end of the file")
    f.seek(offset)
    head = f.read(9)
    op, n = _REC.unpack(head)
    if op != opcode or n != length - 9:
        raise ValueError(f"no record of kind 0x{opcode:02x} at offset {offset}")
    body = f.read(n)
    if len(body) != n:
        raise ValueError(f"record at offset {offset} is cut short")
    return body


def _chunk_body(body: bytes | memoryview, decompress: Any) -> bytes:
    """Decompressed records of a Chunk record body: every length checked against the record
    before use, the size bounded, the CRC verified (ValueError if damaged)."""
    if len(body) < 40:
        raise ValueError("chunk record too short")
    _, _, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
    at = 32 + clen
    if at + 8 > len(body):
        raise ValueError("chunk header runs past its record")
    compression = bytes(body[32:at]).decode("ascii", errors="replace")
    (rlen,) = struct.unpack_from("<Q", body, at)
    if rlen > len(body) - at - 8:
        raise ValueError("chunk data length claims more than its record holds")
    if usize > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk claims {usize} uncompressed bytes (limit {MAX_CHUNK_BYTES})")
    raw = decompress(compression, body[at + 8 : at + 8 + rlen], usize)
    if len(raw) != usize:
        raise ValueError("chunk decompressed to the wrong size")
    if crc and crc32(raw) != crc:
        raise ValueError("chunk CRC mismatch")
    return raw


def _indexed_messages(
    path: Path, summary: Any, wanted: set[str] | None, warn: Any = None
) -> Iterator[tuple[str, int, int, int, str, bytes]]:
    """Messages of an indexed file in log-time order (ties in file order).

    Reads the chunks the index says can hold wanted topics, in order of their start time,
    parses Message records with one ``struct.unpack_from`` each and only slices out the
    wanted ones. Overlapping chunks are merged: a message is released once no chunk still to
    be read can start before it."""
    names: dict[int, tuple[str, str]] = {}
    for cid, ch in summary.channels.items():
        sch = summary.schemas.get(ch.schema_id)
        names[cid] = (ch.topic, sch.name if sch is not None else "")
    ids = {cid for cid, (topic, _) in names.items() if wanted is None or topic in wanted}
    chunks = [
        ci
        for ci in summary.chunk_indexes
        if not ci.message_index_offsets or any(c in ids for c in ci.message_index_offsets)
    ]
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    decompress = _decompressor()
    unpack_msg = _MSG.unpack_from
    unpack_rec = _REC.unpack_from
    pending: list[tuple[int, int, int, int, int, int, bytes]] = []
    size = path.stat().st_size
    with open(path, "rb") as fh, _mapped(fh) as f:
        for k, ci in enumerate(chunks):
            try:
                record = _read_record(f, ci.chunk_start_offset, ci.chunk_length, size, 0x06)
                raw = _chunk_body(record, decompress)
            except Exception as e:  # noqa: BLE001 - a damaged chunk: skip it, say so
                if warn is None:
                    raise
                warn(f"chunk at offset {ci.chunk_start_offset} skipped: {_err(e)}")
                continue
            pos, end = 0, len(raw)
            while pos < end:
                if end - pos < 9:
                    break
                opcode, length = unpack_rec(raw, pos)
                body = pos + 9
                if body + length > end or (opcode == 0x05 and length < 22):
                    if warn is not None:
                        warn(f"chunk at offset {ci.chunk_start_offset}: a record runs past it")
                    break
                if opcode == 0x05:
                    cid, seq, lt, pt = unpack_msg(raw, body)
                    if cid in ids:
                        # ties in log time: in the order written (chunk offset, then place)
                        at = ci.chunk_start_offset
                        pending.append((lt, at, pos, cid, seq, pt, raw[body + 22 : body + length]))
                pos = body + length
            pending.sort()
            bound = chunks[k + 1].message_start_time if k + 1 < len(chunks) else None
            cut = len(pending) if bound is None else bisect.bisect_left(pending, (bound,))
            for lt, _, _, cid, seq, pt, data in pending[:cut]:
                topic, schema = names.get(cid, ("", ""))
                yield topic, lt, pt, seq, schema, data
            del pending[:cut]


def _decompressor() -> Any:
    import zstandard

    zstd = zstandard.ZstdDecompressor()

    def decompress(compression: str, data: bytes, size: int) -> bytes:
        if compression == "":
            return bytes(data)
        if compression == "zstd":
            claimed = zstandard.get_frame_parameters(data).content_size
            if claimed != zstandard.CONTENTSIZE_UNKNOWN and claimed != size:
                raise ValueError(f"zstd frame claims {claimed} bytes, the chunk {size}")
            return zstd.decompress(data, max_output_size=size)
        if compression == "lz4":  # pragma: no cover - not written by armctl
            import lz4.frame  # type: ignore[import-not-found]

            return lz4.frame.decompress(data)
        raise ValueError(f"unsupported chunk compression {compression!r}")

    return decompress


class _StreamWalker:
    """Reads an MCAP file front to back like mcap's ``NonSeekingReader`` (same records, same
    errors at a cut), but parses Message records with one ``struct`` call and only copies the
    data of wanted topics. Yields ``("message", topic, schema_name, channel_id, sequence,
    log_time, publish_time, data|None)``, ``("attachment", rec)``, ``("metadata", rec)``;
    raises at the first record that cannot be read. ``footer`` tells whether it got to the
    end of a finished file."""

    def __init__(
        self,
        path: Path,
        *,
        topics: set[str] | None,
        want_data: bool,
        warn: Any = None,
        count: bool = False,
    ) -> None:
        self.path = path
        self.topics = topics
        self.want_data = want_data
        self.warn = warn  # None: raise at the first damaged record; else skip it and say so
        self.count = count  # count messages from the message index records where possible
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.footer = False
        self._names: dict[int, tuple[str, str, bool]] = {}
        self._unknown: set[int] = set()

    def _record(self, opcode: int, body: bytes) -> Any:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Attachment as RAttachment
        from mcap.records import Channel, Metadata, Schema

        cls: Any = {0x03: Schema, 0x04: Channel, 0x09: RAttachment, 0x0C: Metadata}[opcode]
        return cls.read(ReadDataStream(io.BytesIO(body)))

    def _add(self, opcode: int, body: bytes) -> None:
        from mcap.exceptions import McapError

        rec = self._record(opcode, body)
        if opcode == 0x03:
            self.schemas[rec.id] = rec
            return
        if rec.schema_id != 0 and rec.schema_id not in self.schemas:
            if self.warn is None:
                raise McapError(f"no schema record found with id {rec.schema_id}")
            self.warn(f"channel {rec.topic!r}: its schema record is missing or damaged")
        self.channels[rec.id] = rec
        sch = self.schemas.get(rec.schema_id)
        wanted = self.topics is None or rec.topic in self.topics
        self._names[rec.id] = (rec.topic, sch.name if sch is not None else "", wanted)

    def _skip(self, what: str, pos: int, e: BaseException) -> None:
        """A damaged record: raise (no ``warn``) or skip it and say so."""
        if self.warn is None:
            raise e
        self.warn(f"{what} at offset {pos} skipped: {_err(e)}")

    def _messages(self, buf: bytes, pos: int, end: int) -> Iterator[tuple]:
        from mcap.exceptions import McapError

        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        names, want_data = self._names, self.want_data
        while pos < end:
            if end - pos < 9:
                raise McapError("chunk ends inside a record header")
            opcode, length = unpack_rec(buf, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end or (opcode == 0x05 and length < 22):
                raise McapError("record runs past the end of its chunk")
            if opcode == 0x05:
                cid, seq, lt, pt = unpack_msg(buf, body)
                info = names.get(cid)
                if info is None:
                    if self.warn is None:
                        raise McapError(f"no channel record found with id {cid}")
                    if cid not in self._unknown:
                        self._unknown.add(cid)
                        self.warn(f"messages of channel {cid} skipped: no channel record")
                elif info[2]:
                    data = buf[body + 22 : nxt] if want_data else None
                    yield ("message", info[0], info[1], cid, seq, lt, pt, data)
            elif opcode in (0x03, 0x04):
                self._add(opcode, buf[body:nxt])
            pos = nxt

    def _chunk(self, f: Any, pos: int, body: bytes | None, length: int, decompress: Any):
        """The messages of the chunk record at ``pos`` (its body read now if None)."""
        if body is None:
            here = f.tell()
            f.seek(pos + 9)
            body = f.read(length)
            f.seek(here)
        try:
            raw = _chunk_body(body, decompress)
            return list(self._messages(raw, 0, len(raw)))
        except Exception as e:  # noqa: BLE001 - zstd, CRC or record errors: a damaged chunk
            self._skip("chunk", pos, e)
            return []

    def _index_counts(self, body: bytes) -> tuple[int, int, int, int] | None:
        """(channel, count, first, last) of a MessageIndex record body, None if unusable."""
        if len(body) < 6:
            return None
        cid, alen = struct.unpack_from("<HI", body, 0)
        if alen % 16 or alen > len(body) - 6 or cid not in self._names:
            return None
        n = alen // 16
        if not n:
            return (cid, 0, 0, 0)
        import numpy as np

        times = np.frombuffer(body, "<u8", count=2 * n, offset=6)[0::2]
        return (cid, n, int(times.min()), int(times.max()))

    def __iter__(self) -> Iterator[tuple]:
        from mcap.exceptions import EndOfFile, InvalidMagic

        decompress = _decompressor()
        size = self.path.stat().st_size
        # count mode: a chunk is counted from the MessageIndex records that follow it; it is
        # decompressed only if they are missing or unusable (pending: [pos, length, counts, ok])
        pending: list[Any] | None = None

        def settle(index_complete: bool) -> Iterator[tuple]:
            nonlocal pending
            if pending is None:
                return
            cpos, clen, counts, ok = pending
            pending = None
            if ok and index_complete and counts:
                for c in counts:
                    if c[1]:
                        yield ("counted", *c)
            else:
                yield from self._chunk(f, cpos, None, clen, decompress)

        with open(self.path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise InvalidMagic(b"")
            pos = len(MAGIC)
            while True:
                head = f.read(9)
                if len(head) < 9:
                    yield from settle(False)
                    if not head:
                        return
                    raise EndOfFile()
                opcode, length = _REC.unpack(head)
                if length > size - pos - 9:  # a cut, or a length no file here can hold
                    yield from settle(opcode != 0x07)
                    raise EndOfFile()
                if opcode != 0x07:
                    yield from settle(True)
                rec_pos = pos
                pos += 9 + length
                if opcode == 0x06 and self.count:  # Chunk, counted from its index
                    f.seek(length, 1)
                    pending = [rec_pos, length, [], True]
                    continue
                body = f.read(length)
                if opcode == 0x07:  # MessageIndex
                    if pending is not None:
                        got = self._index_counts(body)
                        if got is None:
                            pending[3] = False
                        else:
                            pending[2].append(got)
                    continue
                if opcode == 0x06:  # Chunk
                    yield from self._chunk(f, rec_pos, body, length, decompress)
                    continue
                try:
                    if opcode == 0x05:  # a message outside chunks (unchunked files)
                        yield from self._messages(head + body, 0, 9 + length)
                    elif opcode in (0x03, 0x04):
                        self._add(opcode, body)
                    elif opcode == 0x09:
                        yield ("attachment", self._record(opcode, body))
                    elif opcode == 0x0C:
                        yield ("metadata", self._record(opcode, body))
                except Exception as e:  # noqa: BLE001 - a damaged record
                    self._skip(f"record 0x{opcode:02x}", rec_pos, e)
                    continue
                if opcode == 0x02:  # Footer
                    self.footer = True
                    return


_NOT_READ = object()
_CHUNK_INDEX = struct.Struct("<QQQQI")  # start, end time; chunk offset, length; offsets size


def _quick_summary(f: Any, size: int) -> Any:
    """The summary section as mcap's ``SeekingReader.get_summary`` reads it, with the many
    ChunkIndex records parsed by ``struct`` (the other records by mcap's own classes). Only
    for a summary whose every record is exactly as long as its fields, followed by the footer
    and the closing magic; anything else raises (ValueError), and the caller asks mcap."""
    from mcap import records as R
    from mcap.data_stream import ReadDataStream
    from mcap.reader import FOOTER_SIZE
    from mcap.summary import Summary

    f.seek(size - FOOTER_SIZE - len(MAGIC))
    tail = f.read(FOOTER_SIZE + len(MAGIC))
    opcode, length = _REC.unpack_from(tail, 0)
    if opcode != 0x02 or length != FOOTER_SIZE - 9 or tail[FOOTER_SIZE:] != MAGIC:
        raise ValueError("no plain footer")
    summary_start = struct.unpack_from("<Q", tail, 9)[0]
    if summary_start == 0:
        return None
    if not max(len(MAGIC), size - (64 << 20)) < summary_start <= size - len(tail):
        raise ValueError("summary start outside the file's last 64 MiB")
    f.seek(summary_start)
    buf = f.read(size - summary_start)
    classes: dict[int, Any] = {
        0x03: R.Schema,
        0x04: R.Channel,
        0x0A: R.AttachmentIndex,
        0x0B: R.Statistics,
        0x0D: R.MetadataIndex,
        0x0E: R.SummaryOffset,
    }
    summary = Summary()
    pos, end = 0, len(buf) - len(MAGIC)
    unpack_ci = _CHUNK_INDEX.unpack_from
    while True:
        if pos + 9 > end:
            raise ValueError("summary runs past the footer")
        opcode, length = _REC.unpack_from(buf, pos)
        body = pos + 9
        nxt = body + length
        if nxt > end:
            raise ValueError("summary record runs past the footer")
        if opcode == 0x08:  # ChunkIndex
            t0, t1, offset, clen, olen = unpack_ci(buf, body)
            at = body + 36
            if olen % 10 or at + olen + 12 > nxt:
                raise ValueError("odd chunk index")
            offsets = {}
            for k in range(at, at + olen, 10):
                cid, off = struct.unpack_from("<HQ", buf, k)
                offsets[cid] = off
            at += olen
            mi_len, slen = struct.unpack_from("<QI", buf, at)
            at += 12
            compression = str(buf[at : at + slen], "utf-8")
            at += slen
            if at + 16 != nxt:
                raise ValueError("odd chunk index")
            csize, usize = struct.unpack_from("<QQ", buf, at)
            summary.chunk_indexes.append(
                R.ChunkIndex(
                    message_index_offsets=offsets,
                    chunk_start_offset=offset,
                    chunk_length=clen,
                    compression=compression,
                    compressed_size=csize,
                    message_end_time=t1,
                    message_index_length=mi_len,
                    message_start_time=t0,
                    uncompressed_size=usize,
                )
            )
        elif opcode == 0x02:  # Footer: the one read above, then the magic
            if nxt != end:
                raise ValueError("a footer inside the summary")
            return summary
        elif opcode in classes:
            stream = ReadDataStream(io.BytesIO(buf[body:nxt]))
            rec = classes[opcode].read(stream)
            if stream.count != length:
                raise ValueError("odd summary record")
            if opcode == 0x0B:
                summary.statistics = rec
            elif opcode == 0x03:
                summary.schemas[rec.id] = rec
            elif opcode == 0x04:
                summary.channels[rec.id] = rec
            elif opcode == 0x0A:
                summary.attachment_indexes.append(rec)
            elif opcode == 0x0D:
                summary.metadata_indexes.append(rec)
        else:
            raise ValueError(f"record 0x{opcode:02x} in the summary")
        pos = nxt


def _attachment(rec: Any) -> Attachment:
    data = bytes(rec.data)
    return Attachment(rec.name, rec.media_type, rec.log_time, rec.create_time, len(data), data)


def _err(e: BaseException) -> str:
    text = str(e)
    if type(e).__name__ == "EndOfFile":
        text = text or "the file ends inside a record (the writer did not finish)"
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def open_log(path: str | Path) -> Log:
    """Open a log for reading (see the module docstring). InputError if missing/not MCAP."""
    return Log(Path(path))


@contextlib.contextmanager
def no_gc() -> Iterator[None]:
    """No cyclic garbage collection inside (bulk decoding makes millions of containers,
    none of them cyclic: each collection pass would walk them all again)."""
    on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if on:
            gc.enable()


def _try_loads(data: bytes) -> Any:
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return None


def _projected(data: bytes, cut: bytes | None, having: bytes | None) -> bytes | None:
    """One message for :meth:`Log.read_json`: up to ``cut`` (closed with "}"), or None when
    it does not hold ``having``."""
    if cut is not None:
        k = data.find(cut)
        if k > 0:
            data = data[:k] + b"}"
    if having is not None and having not in data:
        return None
    return data


def _message_rows(
    read_at: Any, at: int, size: int, raw: bytes, words: Any
) -> tuple[Any, Any, Any] | None:
    """(log times, where each JSON message starts, where it ends) in ``raw`` (a chunk's
    records) of the MessageIndex record at file offset ``at`` (``read_at(offset, n)`` reads
    the file; ``words``: raw's bytes as overlapping little-endian uint64); None when it
    lists none. ValueError when the index or its offsets are damaged."""
    import numpy as np

    if at < 0 or at + 15 > size:
        raise ValueError(f"message index offset {at} past the end of the file")
    opcode, _, _, alen = struct.unpack("<BQHI", read_at(at, 15))
    if opcode != 0x07 or alen % 16 or alen > size - at - 15:
        raise ValueError(f"no message index at offset {at}")
    # (int64 as astype would give, without a copy: the same bits)
    pairs = np.frombuffer(read_at(at + 15, alen), "<i8").reshape(-1, 2)
    if not len(pairs):
        return None
    offs = pairs[:, 1]
    if offs.min() < 0 or offs.max() + 30 > len(raw):
        raise ValueError("a message index points outside its chunk")
    rec_len = words[offs + 1].astype(np.int64)  # each record's length
    start = offs + 31  # the message's JSON starts here
    end = offs + 9 + rec_len
    if end.max() > len(raw) or rec_len.min() < 22:
        raise ValueError("a message index points outside its chunk")
    return pairs[:, 0], start, end


def _chunk_bodies(
    f: Any, chunks: list[Any], size: int, then: Any = None
) -> Iterator[tuple[Any, Any]]:
    """(chunk index, its decompressed records or the exception that stopped it), in the
    order of ``chunks``. The records are read here and decompressed and CRC-checked in two
    threads (zstd and crc32 let go of the GIL), up to AHEAD chunks ahead; ``then(ci, raw)``
    is called in the thread after (work done ahead for the caller: its own business, and
    it must not raise)."""
    import threading
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    local = threading.local()

    def work(body: bytes, ci: Any = None) -> bytes:
        dec = getattr(local, "decompress", None)
        if dec is None:
            dec = local.decompress = _decompressor()
        raw = _chunk_body(body, dec)
        if then is not None and ci is not None:
            then(ci, raw)
        return raw

    if WORKERS == 0:
        for ci in chunks:
            try:
                body = _read_record(f, ci.chunk_start_offset, ci.chunk_length, size, 0x06)
                yield ci, work(body)
            except Exception as e:  # noqa: BLE001
                yield ci, e
        return
    ahead: deque[tuple[Any, Any]] = deque()
    with ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="armctl-chunks") as pool:
        todo = iter(chunks)

        def submit() -> None:
            ci = next(todo, None)
            if ci is None:
                return
            try:
                body = _read_record(f, ci.chunk_start_offset, ci.chunk_length, size, 0x06)
            except Exception as e:  # noqa: BLE001 - reported with the chunk
                ahead.append((ci, e))
                return
            # a small chunk is decompressed here when its turn comes (a thread costs more)
            ahead.append((ci, body if len(body) < SMALL_CHUNK else pool.submit(work, body, ci)))

        for _ in range(AHEAD):
            submit()
        while ahead:
            ci, job = ahead.popleft()
            submit()
            if isinstance(job, BaseException):
                yield ci, job
                continue
            try:
                got = work(job) if isinstance(job, bytes) else job.result()
            except Exception as e:  # noqa: BLE001 - zstd, size or CRC errors: a damaged chunk
                yield ci, e
                continue
            yield ci, got


WORKERS = 2  # threads decompressing chunks (0: none, in the calling thread)
FAST_BATCH = 16384  # messages per call of a fast layout
AHEAD = 32  # chunks read and decompressed ahead (about 1 MiB each in armctl's logs)
SMALL_CHUNK = 16384  # chunk records smaller than this are decompressed in the reading thread


class _FastTopic:
    """The fast-layout columns of one topic, gathered chunk by chunk (see read_columns).

    With the C parser (:func:`armctl.log.fastjson.has_c_parser`) each chunk's messages are
    read where they are, by the layout's program; a chunk it refuses is read by the numpy
    extract alone. Without it, the first bytes of each message go into a batch matrix, and
    each full batch is read by the numpy extract at once.

    Either way the outcome is the numpy batches': the C path keeps count of where they would
    end and applies their two rules that span messages: a batch with no message kept (the
    state layout's commanded states only) is refused, and so is one with lists of two
    lengths (a list "as long as the first")."""

    def __init__(self, spec: FastSpec) -> None:
        self.spec = spec
        self.layout: Any = None
        self.program: Any = None  # the layout's C program, when the C parser reads it
        self.failed = False
        self.buf: Any = None
        self.fill = 0
        self.lengths: list[Any] = []
        self.lts: list[Any] = []
        self.parts: list[tuple[Any, ...]] = []
        self.rows = 0  # (C path) the numpy buffer's rows (0: none yet)
        self.kept = 0  # (C path) rows read in the current batch
        self.shape: Any = None  # (C path) the current batch's column shapes
        self.c_chunks = 0  # chunks the C parser read
        self.numpy_reads = 0  # chunks (C path) or batches the numpy extract read

    def add(self, raw: bytes, starts: Any, ends: Any, lts: Any, pre: Any = None) -> None:
        """The messages ``raw[starts[i]:ends[i]]`` with their log times; ``pre``: (program,
        columns or None) :meth:`c_part` gave for them already (in a chunk thread)."""
        import numpy as np

        from armctl.log import fastjson
        from armctl.log.fastjson import PAD_ROWS, rows_at

        if self.failed:
            return
        if self.layout is None:
            try:
                self.layout = self.spec(raw[int(starts[0]) : int(ends[0])])
            except Exception:  # noqa: BLE001 - a layout that cannot be made: the general path
                self.layout = None
            if self.layout is None:
                self.failed = True
                return
            if len(self.layout) > 2 and fastjson.has_c_parser():
                self.program = self.layout[2]
        n = len(starts)
        if self.program is not None:
            self._add_c(raw, starts, ends, lts, pre)
            return
        if self.buf is None or self.fill + n + PAD_ROWS > len(self.buf):
            self.flush()
            if self.buf is None or n + PAD_ROWS > len(self.buf):
                width = self.layout[1]
                self.buf = np.zeros((max(FAST_BATCH, n) + PAD_ROWS, width), np.uint8)
        rows_at(raw, starts, self.buf.shape[1], out=self.buf[self.fill : self.fill + n])
        self.fill += n
        self.lengths.append(ends - starts)
        self.lts.append(lts)

    @staticmethod
    def c_part(program: Any, raw: bytes, starts: Any, ends: Any, lts: Any) -> Any:
        """The C parser's columns of these messages, None if it refuses them (safe in any
        thread)."""
        from armctl.log import fastjson

        try:
            return fastjson.c_columns(program, raw, starts, ends, lts)
        except Exception:  # noqa: BLE001 - as a refusal: the numpy extract decides
            return None

    def _add_c(self, raw: bytes, starts: Any, ends: Any, lts: Any, pre: Any = None) -> None:
        import numpy as np

        from armctl.log.fastjson import PAD_ROWS, rows_at

        n = len(starts)
        if not self.rows or self.fill + n + PAD_ROWS > self.rows:  # a numpy batch ends here
            self.flush()
            if self.failed:
                return
            if not self.rows or n + PAD_ROWS > self.rows:
                self.rows = max(FAST_BATCH, n) + PAD_ROWS
        if pre is not None and pre[0] is self.program:
            part = pre[1]
        else:
            part = self.c_part(self.program, raw, starts, ends, lts)
        if part is None:  # a number the parser does not convert, or not the layout
            width = self.layout[1]
            buf = np.zeros((n + PAD_ROWS, width), np.uint8)
            rows_at(raw, starts, width, out=buf[:n])
            try:
                part = self.layout[0](buf, ends - starts, lts)
            except Exception:  # noqa: BLE001 - as in flush
                part = None
            self.numpy_reads += 1
            if part is None:
                self._fail()
                return
        else:
            self.c_chunks += 1
        self.fill += n
        if not len(part[0]):
            return
        shape = tuple(c.shape[1:] for c in part)
        if self.shape is None:
            self.shape = shape
        elif shape != self.shape:  # lists of two lengths in one batch: the numpy one refuses
            self._fail()
            return
        self.kept += len(part[0])
        self.parts.append(part)

    def _fail(self) -> None:
        self.failed = True
        self.parts, self.buf = [], None

    def flush(self) -> None:
        import numpy as np

        from armctl.log.fastjson import PAD_ROWS

        if self.failed or not self.fill:
            return
        if self.program is not None:  # (C path) the batch's end: its parts are read already
            empty = not self.kept
            self.fill, self.kept, self.shape = 0, 0, None
            if empty:  # the numpy extract finds no row to keep: None
                self._fail()
            return
        rows = self.buf[: self.fill + PAD_ROWS]
        lengths, lts = np.concatenate(self.lengths), np.concatenate(self.lts)
        self.fill, self.lengths, self.lts = 0, [], []
        try:
            part = self.layout[0](rows, lengths, lts)
        except Exception:  # noqa: BLE001 - orjson refused a token, a big int: the general path
            part = None
        self.numpy_reads += 1
        if part is None:
            self._fail()
        else:
            self.parts.append(part)

    def result(self) -> tuple[Any, ...] | None:
        import numpy as np

        self.flush()
        self.buf = None
        if self.failed or not self.parts:
            return None
        return tuple(np.concatenate([p[i] for p in self.parts]) for i in range(len(self.parts[0])))


def _bulk_json(
    path: Path,
    summary: Any,
    topics: list[str],
    until: dict[str, bytes],
    log: Log,
    having: dict[str, bytes],
    fast: dict[str, FastSpec] | None = None,
) -> tuple[dict[str, tuple[list[int], list[Any]]], dict[str, Any]]:
    """:meth:`Log.read_columns` for an indexed file (see there)."""
    import numpy as np

    fast = fast or {}
    quick = {t: _FastTopic(f) for t, f in fast.items()}
    general = [t for t in topics if t not in fast]
    ids = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
    chunks = [ci for ci in summary.chunk_indexes if any(c in ids for c in ci.message_index_offsets)]
    chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    times: dict[str, list[Any]] = {t: [] for t in general}
    parts: dict[str, list[bytes]] = {t: [] for t in general}
    size = path.stat().st_size
    with open(path, "rb") as fh, _mapped(fh) as f:

        def read_at(offset: int, n: int) -> bytes:
            f.seek(offset)
            return f.read(n)

        ready: dict[tuple[int, int], Any] = {}  # (chunk offset, channel): parsed in a thread
        then = None
        if hasattr(f, "__getitem__"):  # a memory map: the threads read it without seeking

            def then(ci: Any, raw: bytes) -> None:
                """The C parser's columns of the fast topics of a chunk, in the chunk
                thread (the same call the loop below would make, done ahead)."""
                try:
                    words = np.ndarray((max(0, len(raw) - 7),), "<u8", buffer=raw, strides=(1,))
                    for cid, at in ci.message_index_offsets.items():
                        q = quick.get(ids.get(cid, ""))
                        program = q.program if q is not None else None
                        if program is None or q is None or q.failed:
                            continue
                        got = _message_rows(lambda o, k: f[o : o + k], at, size, raw, words)
                        if got is not None:
                            part = q.c_part(program, raw, got[1], got[2], got[0])
                            ready[ci.chunk_start_offset, cid] = (program, part)
                except Exception:  # noqa: BLE001 - the loop reads it again, and says why
                    return

        for ci, raw in _chunk_bodies(f, chunks, size, then):
            got: list[tuple[str, bytes, Any]] = []
            rows: list[tuple[str, Any, Any, Any, Any]] = []
            try:  # a damaged chunk or message index: skip the chunk, say so
                if isinstance(raw, BaseException):
                    raise raw
                words = np.ndarray((max(0, len(raw) - 7),), "<u8", buffer=raw, strides=(1,))
                for cid, at in ci.message_index_offsets.items():
                    topic = ids.get(cid)
                    if topic is None:
                        continue
                    found = _message_rows(read_at, at, size, raw, words)
                    if found is None:
                        continue
                    lts, start, end = found
                    if topic in quick:
                        pre = ready.pop((ci.chunk_start_offset, cid), None)
                        rows.append((topic, start, end, lts, pre))
                        continue
                    cut = until.get(topic)
                    want = having.get(topic)
                    if want is not None:  # only the messages holding ``want`` (up to cut)
                        find = raw.find
                        pieces, kept = [], []
                        spans = zip(start.tolist(), end.tolist(), strict=True)
                        for i, (a, b) in enumerate(spans):
                            k = find(cut, a, b) if cut is not None else -1
                            e = k if k > 0 else b
                            if find(want, a, e) >= 0:
                                pieces.append(raw[a:k] + b"}" if k > 0 else raw[a:b])
                                kept.append(i)
                        if pieces:
                            got.append((topic, b",".join(pieces), lts[kept]))
                        continue
                    if cut is not None:  # each message up to ``cut``, closed with "}"
                        find = raw.find
                        pieces = []
                        for a, b in zip(start.tolist(), end.tolist(), strict=True):
                            k = find(cut, a, b)
                            pieces.append(raw[a:k] + b"}" if k > 0 else raw[a:b])
                        got.append((topic, b",".join(pieces), lts))
                        continue
                    mv = memoryview(raw)
                    spans = zip(start.tolist(), end.tolist(), strict=True)
                    got.append((topic, b",".join([mv[a:b] for a, b in spans]), lts))
            except Exception as e:  # noqa: BLE001
                log.warn(f"chunk at offset {ci.chunk_start_offset} skipped: {_err(e)}")
                continue
            for topic, text, lts in got:
                parts[topic].append(text)
                times[topic].append(lts)
            for topic, a, b, lts, pre in rows:
                quick[topic].add(raw, a, b, lts, pre)
    out: dict[str, tuple[list[int], list[Any]]] = {}
    for t in general:
        lts = np.concatenate(times[t]).tolist() if times[t] else []
        text = b",".join(parts[t])
        with no_gc():
            try:
                objs = orjson.loads(b"[" + text + b"]") if text else []
            except orjson.JSONDecodeError:
                objs = None
        if objs is None or len(objs) != len(lts):  # a corrupt message: one by one
            pairs_out = []
            quiet = lambda _msg: None  # noqa: E731 - skipped chunks were reported above
            for _, lt, _, _, _, data in _indexed_messages(path, summary, {t}, quiet):
                got_one = _projected(data, until.get(t), having.get(t))
                if got_one is None:
                    continue
                o = _try_loads(got_one)
                if o is None:
                    log.undecoded += 1
                else:
                    pairs_out.append((lt, o))
            out[t] = ([p[0] for p in pairs_out], [p[1] for p in pairs_out])
        else:
            out[t] = (lts, objs)
    return out, {t: q.result() for t, q in quick.items()}


__all__ = ["Attachment", "Log", "Message", "TopicInfo", "loads_many", "open_log"]
