"""Read an armctl MCAP log, complete or truncated, without ever modifying it.

    log = open_log("runs/x.mcap")        # InputError (exit 2) if missing or not MCAP
    log.truncated, log.error             # True + the reader's error text after a crash
    log.topics()                         # {topic: TopicInfo(schema_name, count, first_ns, ...)}
    log.metadata()                       # {"run": {...}, "run_status": {...}}
    log.attachments()                    # [Attachment(name, media_type, data, ...)]
    log.chunk_index()                    # [ChunkIndex(chunk_start_offset, ...)], file order
    log.table("/pressure/measured")      # numpy structured array: log_time_ns, sample, kpa...
    log.table("/prediction/state", ["sample", "tip_mm"])   # those columns alone
    for topic, t_ns, obj in log.iter_messages(["/protocol/step"]):
        ...

:class:`Log` is a facade over the reader's parts, laid out as the ``mcap`` package's:
:mod:`armctl.log.records` (magic, opcodes, record and chunk bodies, the typed items),
:mod:`armctl.log.summary` (the summary and index), :mod:`armctl.log.indexed` (messages in
log-time order through the index), :mod:`armctl.log.stream_scan` (the damage-tolerant
front-to-back read), :mod:`armctl.log.columns` (binary topics as numpy columns) and
:mod:`armctl.log.json_reads` (JSON topics through orjson).

A complete file (footer and summary present) is read through its index. Otherwise the file
is read as a stream up to the first record that cannot be read: every complete chunk,
attachment and metadata record before it is recovered, ``truncated`` becomes True and
``error`` says what stopped the read. Damage (bit flips, zeroed blocks, lengths that claim
more than the file holds) never raises anything but :class:`InputError`: a damaged chunk or
record is skipped (``log.warnings`` says what, at which offset; ``log.skipped`` counts them),
and a damaged index makes the reader fall back to reading the file front to back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson

from armctl.errors import InputError
from armctl.log import summary as sm
from armctl.log.indexed import ALL_TIMES, Span, indexed_messages
from armctl.log.json_reads import Decoded, decode_topics, loads, loads_many, no_gc
from armctl.log.records import (
    MAGIC,
    Attachment,
    Message,
    Opcode,
    TopicInfo,
    attachment_of,
    err,
    parse,
    read_header,
    read_record,
)
from armctl.log.stream_scan import Scan, StreamWalker, scan

if TYPE_CHECKING:
    import numpy as np

    from armctl.log import cdr  # lazy: numpy with the CDR decoder, only for binary topics

_Counts = tuple[int, int | None, int | None]  # messages, first and last log time
MAX_WARNINGS = 20  # warnings kept per log (the count of skipped parts is always exact)
_loads = loads  # the decode of iter_messages (one name, so a test can count the calls)


class Log:
    """An opened log; see the module docstring. Cheap to create: reads lazily."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.truncated = False
        self.error: str | None = None
        self.profile = ""
        self.library = ""
        self.warnings: list[str] = []  # what was skipped (damaged chunks, records, index)
        self.skipped = 0  # how many damaged parts were skipped
        self.undecoded = 0  # messages read_json / iter_messages could not decode
        # topic -> the layout a format-1 table was decoded into (its columns' names), kept by
        # armctl.log.topics when it builds the table, so that nothing decodes the topic again
        self.format1_layouts: dict[str, cdr.Layout] = {}
        self._metadata: dict[str, dict[str, str]] | None = None  # metadata(), once read
        self._indexed = False
        self._summary: Any = None
        self._scan: Scan | None = None
        self._spans: dict[int, tuple[int | None, int | None]] | None = None
        self._layouts: dict[str, cdr.Layout] | None = None
        self._open()

    def warn(self, text: str) -> None:
        self.skipped += 1
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(text)
        elif len(self.warnings) == MAX_WARNINGS:
            self.warnings.append("... (more damaged parts skipped)")

    # ----------------------------------------------------------------- opening
    def _open(self) -> None:
        try:
            size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                if f.read(len(MAGIC)) != MAGIC:
                    raise InputError("not an MCAP file (bad magic)", file=str(self.path))
                f.seek(max(0, size - len(MAGIC)))
                tail = f.read(len(MAGIC))
                f.seek(0)
                try:
                    header = read_header(f, size)
                    self.profile, self.library = header.profile, header.library
                except Exception as e:  # noqa: BLE001 - a file cut inside its header
                    self.truncated, self.error = True, f"header: {err(e)}"
                if not self.truncated and tail == MAGIC and size > 2 * len(MAGIC):
                    try:
                        self._summary = sm.read_summary(f, size)
                        self._indexed = sm.is_indexed(self._summary)
                    except Exception as e:  # noqa: BLE001 - garbage where a footer would be
                        self.truncated, self.error = True, f"summary: {err(e)}"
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
                sm.check_index(self._summary, size)
            except Exception as e:  # noqa: BLE001 - any damage: read the file as a stream
                self._degrade("summary", e)
            return
        self._rescan()
        if self.truncated and self.error is None:
            self.error = "file ends without an MCAP footer (writer did not finish)"

    def _rescan(self) -> None:
        self._scan = scan(self.path, self.warn)
        if self._scan.error is not None:
            self.truncated = True
            self.error = self.error or self._scan.error

    def _degrade(self, what: str, e: BaseException) -> None:
        """The index is damaged: forget it and read the file front to back."""
        self.warn(f"the log's index is damaged ({what}: {err(e)}); read front to back")
        self._indexed, self._summary, self._spans, self._layouts = False, None, None, None
        self._rescan()

    def _indexed_call(self, what: str, fn: Callable[[], Any]) -> Any:
        """``fn()`` on the indexed file; on damage, degrade to the stream scan (None)."""
        if not self._indexed:
            return None
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - a damaged index or record
            self._degrade(what, e)
            return None

    @property
    def _records(self) -> Any:
        """The summary or the scan: ``schemas`` and ``channels`` by id, either way."""
        return self._summary if self._indexed else self._scan

    # ----------------------------------------------------------------- summary data
    @property
    def complete(self) -> bool:
        return not self.truncated

    @property
    def indexed(self) -> bool:
        """Read through the file's index (a complete file whose summary is undamaged)."""
        return self._indexed

    def topics(self) -> dict[str, TopicInfo]:
        """Every channel (including those with no messages) with counts and time span."""
        got = self._indexed_call("message index", self._indexed_topics)
        if got is not None:
            return got
        assert self._scan is not None
        return self._topic_infos(self._scan.per_channel)

    def _indexed_topics(self) -> dict[str, TopicInfo]:
        if self._spans is None:
            self._spans = sm.spans_from_index(self.path, self._summary)
        stats = self._summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else {}
        spans = self._spans
        per = {c: (counts.get(c, 0), *spans.get(c, (None, None))) for c in self._summary.channels}
        return self._topic_infos(per)

    def _topic_infos(self, per: dict[int, _Counts]) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        recs = self._records
        for cid, ch in recs.channels.items():
            s = recs.schemas.get(ch.schema_id)
            name, enc = (s.name, s.encoding) if s is not None else ("", "")
            n, first, last = per.get(cid, (0, None, None))
            meta = dict(ch.metadata)
            out[ch.topic] = TopicInfo(
                ch.topic, name, enc, ch.message_encoding, cid, meta, n, first, last
            )
        return out

    def chunk_index(self) -> list[Any]:
        """The chunk index of a log read through its index, in file order: the summary's
        ``mcap.records.ChunkIndex`` records (``chunk_start_offset``, ``chunk_length``,
        ``message_index_offsets`` {channel id: offset}, ``message_index_length``,
        ``message_start_time``/``message_end_time``, ``compression``, sizes), a channel id
        being :attr:`TopicInfo.channel_id`. [] when the log is read front to back (truncated,
        or its index damaged: see :attr:`indexed`). The records are the reader's own: do not
        modify them."""
        if not self._indexed:
            return []
        return sorted(self._summary.chunk_indexes, key=lambda c: c.chunk_start_offset)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics().values())

    @property
    def start_ns(self) -> int | None:
        st = self._summary.statistics if self._indexed else None
        if st is not None:
            return st.message_start_time if st.message_count else None
        firsts = [t.first_ns for t in self.topics().values() if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        st = self._summary.statistics if self._indexed else None
        if st is not None:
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
        out: dict[str, dict[str, Any]] = {}
        for s in self._records.schemas.values():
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
        """Metadata records by name (a later record of the same name wins); read once, a
        copy each call (an export asks for them once per table)."""
        if self._metadata is None:
            got = self._indexed_call("metadata index", self._indexed_metadata)
            if got is None:
                assert self._scan is not None
                got = self._scan.metadata
            self._metadata = got  # never changed here: each caller gets a copy
        return {k: dict(v) for k, v in self._metadata.items()}

    def _indexed_records(self, opcode: int, indexes: list[Any]) -> list[Any]:
        """The Metadata or Attachment records the summary's ``indexes`` point at, read where
        they say (each record's kind and length checked before use), as ``mcap.records`` has
        them: no ``SeekingReader`` (its import is ~8 ms of an export's start)."""
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            return [
                parse(opcode, read_record(f, ix.offset, ix.length, size, opcode)) for ix in indexes
            ]

    def _indexed_metadata(self) -> dict[str, dict[str, str]]:
        return {
            m.name: dict(m.metadata)
            for m in self._indexed_records(Opcode.METADATA, self._summary.metadata_indexes)
        }

    def _indexed_attachments(self) -> list[Attachment]:
        return [
            attachment_of(a)
            for a in self._indexed_records(Opcode.ATTACHMENT, self._summary.attachment_indexes)
        ]

    def attachment_index(self) -> list[Attachment]:
        """Attachments without their data (name, media type, size, times)."""
        if not self._indexed:
            assert self._scan is not None
            return [
                Attachment(a.name, a.media_type, a.log_time_ns, a.create_time_ns, a.size)
                for a in self._scan.attachments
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
        assert self._scan is not None
        return list(self._scan.attachments)

    def attachment(self, name: str) -> Attachment | None:
        return next((a for a in self.attachments() if a.name == name), None)

    # ----------------------------------------------------------------- messages
    def iter_raw(
        self, topics: Iterable[str] | str | None = None, *, span: Span | None = None
    ) -> Iterator[Message]:
        """Undecoded messages (log-time order if indexed, else file order). ``span``: only
        those whose log time is in it (ns, both ends included); a finished log's chunks
        outside it are not read. Stops cleanly at the first unreadable record, setting
        ``truncated`` and ``error``."""
        wanted = {topics} if isinstance(topics, str) else (None if topics is None else set(topics))
        try:
            if self._indexed:
                yield from indexed_messages(self.path, self._summary, wanted, self.warn, span)
                return
            walker = StreamWalker(self.path, topics=wanted, want_data=True, warn=self.warn)
            lo, hi = span if span is not None else ALL_TIMES
            yield from (m for m in walker if isinstance(m, Message) and lo <= m.log_time_ns <= hi)
        except Exception as e:  # noqa: BLE001 - truncated or corrupt data: stop cleanly
            self.truncated = True
            self.error = self.error or err(e)

    def iter_messages(
        self, topics: Iterable[str] | str | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` for the topics asked for (all if None):
        JSON as decoded by orjson, a binary (CDR) message as a dict of its fields (fixed
        arrays as lists). A binary message of the wrong length, or JSON that does not decode,
        is left out and counted in ``undecoded``."""
        binary = self._binary_layouts()
        for m in self.iter_raw(topics):
            lay = binary.get(m.topic)
            if lay is None:
                try:
                    obj = _loads(m.data)
                except orjson.JSONDecodeError:  # damaged (a chunk without a CRC)
                    self.undecoded += 1
                    continue
                yield m.topic, m.log_time_ns, obj
                continue
            from armctl.log import cdr  # lazy: numpy with the CDR decoder, only for binary topics

            if len(m.data) != lay.length or bytes(m.data[:4]) != cdr.HEADER:
                self.undecoded += 1
                continue
            yield m.topic, m.log_time_ns, cdr.as_dicts(lay, lay.unpack(m.data))[0]

    def messages(self, topic: str) -> list[tuple[int, Any]]:
        """All ``(log_time_ns, obj)`` of one topic."""
        return [(t, obj) for _, t, obj in self.iter_messages([topic])]

    def read_json(self, topics: Iterable[str]) -> Decoded:
        """Bulk read and decode: topic -> (log times, decoded messages), each topic in the
        order :meth:`iter_raw` gives, every topic's messages decoded by one orjson call.
        Undecodable messages are left out (counted in ``self.undecoded``)."""
        wanted = list(dict.fromkeys(topics))
        out, bad = decode_topics(self.iter_raw(wanted), wanted)
        self.undecoded += bad
        return out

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
        recs = self._records
        out: dict[str, cdr.Layout] = {}
        for ch in recs.channels.values() if recs is not None else ():
            sch = recs.schemas.get(ch.schema_id)
            if ch.message_encoding != "cdr" or sch is None or sch.encoding != "ros2msg":
                continue
            from armctl.log import cdr  # lazy: numpy with the CDR decoder, only for binary topics

            try:
                out[ch.topic] = cdr.parse_msg(sch.name, bytes(sch.data).decode("utf-8"))
            except (cdr.SchemaError, UnicodeDecodeError) as e:
                self.warn(f"topic {ch.topic}: schema not readable as columns ({e})")
        self._layouts = out
        return out

    def raw_schema(self, topic: str) -> tuple[str, str, bytes, str] | None:
        """(schema name, schema encoding, schema bytes, message encoding) of a topic, as
        stored (to copy a channel into another log verbatim); None for an unknown topic."""
        recs = self._records
        for ch in (recs.channels if recs is not None else {}).values():
            if ch.topic == topic:
                sch = recs.schemas.get(ch.schema_id)
                if sch is None:
                    return None
                return sch.name, sch.encoding, bytes(sch.data), ch.message_encoding
        return None

    def layout(self, topic: str) -> cdr.Layout | None:
        """The fixed-size layout of a binary topic (None for JSON topics)."""
        return self._binary_layouts().get(topic)

    def table(
        self, topic: str, fields: Iterable[str] | None = None, *, span: Span | None = None
    ) -> np.ndarray:
        """Every message of a per-sample topic as one numpy structured array in log-time
        order: ``log_time_ns`` (int64), then the message's fields (fixed arrays as (n, k)
        columns; e.g. ``t["kpa"]``, ``t["sample"]``). Binary topics are read without parsing
        (:mod:`armctl.log.columns`); the per-sample topics of format-1 logs (JSON) are decoded
        by orjson into the same columns (:mod:`armctl.log.topics`). ``fields``: only those
        columns (and ``log_time_ns``), for a reader that needs a few fields of a wide message
        (a KeyError names a field the topic does not have). As pandas (where installed):
        ``pandas.DataFrame({k: list(t[k]) if t[k].ndim > 1 else t[k] for k in
        t.dtype.names})``. A topic that is neither is an InputError; damaged chunks are
        skipped with a warning. ``span``: only the rows whose log time is in it (ns, both
        ends included); a finished log's chunks outside it are not read."""
        return self._table(topic, fields, False, span)

    def columns(
        self, topic: str, fields: Iterable[str] | None = None, *, span: Span | None = None
    ) -> dict[str, np.ndarray]:
        """The columns of :meth:`table` (``log_time_ns`` and ``fields``) as a dict, each its
        own array; an array field's (``kpa``: (n, 6)) column-major, each element's column
        (a chamber's ``[:, j]``) contiguous, as columnar files and writers want them
        (:func:`armctl.log.columns.column_major`). A binary topic of a finished log is
        copied once from its chunks into them, with no table between (bulk readers,
        :mod:`armctl.analysis`, :mod:`armctl.export`). ``span``: as :meth:`table`'s."""
        from armctl.log import columns  # lazy: numpy with the columns, only for tables

        got = self._table(topic, fields, True, span)
        return got if isinstance(got, dict) else columns.split(got)

    def _table(
        self, topic: str, fields: Iterable[str] | None, as_columns: bool, span: Span | None
    ) -> Any:
        from armctl.log import columns  # lazy: numpy with the columns, only for tables

        want = None if fields is None else tuple(f for f in fields if f != "log_time_ns")
        lay = self.layout(topic)
        if lay is None:
            got = self._format1_table(topic)
            return columns.in_span(got if want is None else _only(got, want), span)
        columns.table_dtype(lay, want)  # a field the topic lacks: KeyError, nothing read
        if self._indexed:
            try:
                return columns.indexed_table(
                    self.path, self._summary, topic, lay, self.warn, want, as_columns, span
                )
            except Exception as e:  # noqa: BLE001 - a damaged index: read front to back
                self._degrade("chunk index", e)
        items = ((m.log_time_ns, m.data) for m in self.iter_raw([topic], span=span))
        return columns.from_messages(lay, items, self.warn, want)

    def _format1_table(self, topic: str) -> np.ndarray:
        # lazy: numpy with the layouts, only for format-1 tables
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

    def __repr__(self) -> str:
        state = "truncated" if self.truncated else "complete"
        return f"<Log {self.path} {state}>"


def _only(table: np.ndarray, fields: tuple[str, ...]) -> np.ndarray:
    """The ``log_time_ns`` column and ``fields`` of a table (KeyError for one it lacks)."""
    missing = [f for f in fields if f not in (table.dtype.names or ())]
    if missing:
        raise KeyError(f"the table has no field {missing[0]!r}")
    return table[["log_time_ns", *fields]]


def open_log(path: str | Path) -> Log:
    """Open a log for reading (see the module docstring). InputError if missing/not MCAP."""
    return Log(Path(path))


__all__ = ["Attachment", "Log", "Message", "TopicInfo", "loads_many", "no_gc", "open_log"]
