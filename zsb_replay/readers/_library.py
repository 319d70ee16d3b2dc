"""The libraries' own reading path for the ROS containers (``ReadOptions.engine="library"``).

One file on purpose: the library engine for all three containers behind one switch, so
everything after the scan is shared.

Beside zsb-replay's fast column-wise walkers (:mod:`~zsb_replay.readers.mcap_reader`,
:mod:`~zsb_replay.readers._rosbag1`, :mod:`~zsb_replay.readers._rosdb3`) this module reads
the same files through the libraries the formats come with, into the same
:class:`~zsb_replay.readers._roslog.Scan`, so that everything after the scan (channel choice,
column-wise decoding, times, :class:`~zsb_replay.schema.SourceInfo`) is shared:

* **MCAP** through the ``mcap`` library. With a summary (footer, closing magic, chunk
  indexes) ``make_reader(...).iter_messages(log_time_order=False)`` yields every message in
  file order; channels and schemas come from the summary, and a listing without payloads
  reads only the chunks' MessageIndex records. The summary's message count is checked
  against what was read (the indexed reader does not see messages outside chunks); a
  mismatch or any library error sends the file through the non-seeking
  :class:`mcap.stream_reader.StreamReader` instead, which is also the path for a file
  without a summary. A file cut off (power loss, full disk) is read by the stream reader up
  to the cut: every complete record (the library reads complete chunks only, so a cut
  chunk's first messages are not recovered as the fast walker does); ``completeness`` is the
  stream position of the last complete record over the size the file should have.
* **ROS 1 and ROS 2 bags** through rosbags' ``AnyReader`` (the bag's own type definitions;
  rosbags' bundled ROS 1 Noetic / ROS 2 Humble typestore as ``default_typestore`` where the
  bag has none). A ROS 2 bag with MCAP storage that rosbags refuses (a recording cut off)
  is read through the ``mcap`` library's stream reader, file by file.

The payloads of the known types (FluidPressure, NavSatFix, the truth's PointStamped) are
decoded column-wise by :func:`~zsb_replay.readers._rosmsg.decode_fields`, exactly as with the
fast engine; other types and ``--baro-field`` / ``--gps-field`` go through the full
deserialiser: ``mcap_ros2`` / ``mcap_ros1`` decoder factories for MCAP (rosbags' typestore
where they cannot use the schema, e.g. ``ros2idl``), rosbags' typestore for bags.

Library exceptions never escape: damage is a :class:`~zsb_replay.errors.CorruptLogError`
naming the file and the byte, anything else a :class:`~zsb_replay.errors.LogError`.

:func:`run_engine` is the switch every ROS reader uses: ``fast`` (the walkers only),
``library`` (this module only), ``auto`` (the walkers; this module when a walker raises
:class:`~zsb_replay.readers._roslog.UnsupportedLayoutError`). Damage found by a fast walker
is not retried here, except a ROS 1 bag's (rosbags reads through the bag's index, which may
survive damage the record walk stops at): for MCAP and ROS 2 storage the libraries never
read more of a damaged or cut file than the walkers do.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, CorruptLogError, LogError
from . import _rosmsg as rm
from ._roslog import (
    FullDecoder,
    Scan,
    ScanChannel,
    UnsupportedLayoutError,
    merge_channels,
    percent,
)

if TYPE_CHECKING:
    from mcap.reader import McapReader
    from mcap.records import Channel, Message, Schema
    from mcap.summary import Summary
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

__all__ = [
    "FAST_ENGINE",
    "LibraryRefusedError",
    "decode_full",
    "library_version",
    "run_engine",
    "scan_bag_library",
    "scan_mcap_library",
]

logger = logging.getLogger(__name__)

#: How the fast engine is named in ``SourceInfo.selection``.
FAST_ENGINE = "fast walker (zsb-replay's own column-wise reader)"

ENGINES = ("auto", "fast", "library")

#: Appended to "truncated before any baro message" when the library left a cut chunk unread.
CUT_CHUNK_NOTE = (
    "; the mcap library reads complete chunks only, the default engine "
    "(--reader-engine auto) also recovers the messages at the start of the cut chunk"
)

Wanted = Callable[[str, str, str], bool]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_CODECS = ("", "zstd", "lz4")  # chunk compressions the mcap library decompresses
_CHUNK_OPCODE = 0x06


class LibraryRefusedError(Exception):
    """Internal: rosbags could not open or read a bag (the reason is its message).

    Args:
        reason: The library's message, first line only.
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


def library_version(dist: str) -> str:
    """Installed version of a distribution (``mcap``, ``rosbags``), ``?`` if unknown."""
    from importlib import metadata  # 13 ms to import: only when an engine runs

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:  # pragma: no cover - installed with the project
        return "?"


def library_message(exc: BaseException) -> str:
    """A library exception as one line (its first argument lines, or its class name)."""
    text = " ".join(str(a) for a in getattr(exc, "args", ()) if a) or type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


# --------------------------------------------------------------------------- the switch


def run_engine(
    path: Path, engine: str, *, fast: Callable[[], Scan], library: Callable[[], Scan]
) -> Scan:
    """Scan a ROS container with the engine asked for.

    Args:
        path: The log (for messages).
        engine: ``auto``, ``fast`` or ``library`` (``ReadOptions.engine``).
        fast: Scan with the fast walkers (may raise ``UnsupportedLayoutError``).
        library: Scan with the libraries.

    Returns:
        The scan, with :attr:`~zsb_replay.readers._roslog.Scan.engine` saying what read it.

    Raises:
        ConfigError: An unknown engine name.
        LogError: Whatever the engine that read the file raises; with ``fast``, a file the
            walkers do not handle.
    """
    if engine not in ENGINES:
        raise ConfigError(
            f"unknown reader engine {engine!r}; use auto, fast or library", key="--reader-engine"
        )
    if engine == "library":
        return library()
    try:
        scan = fast()
    except UnsupportedLayoutError as exc:
        if engine == "fast":
            raise LogError(
                path,
                f"{exc.reason}; read it with --reader-engine library (or auto, the default)",
            ) from None
        logger.debug("%s: %s; reading it with the library engine", path, exc.reason)
        try:
            scan = library()
        except LogError as lib:
            raise type(lib)(
                lib.path, f"{lib.detail} (and the fast walker cannot read it: {exc.reason})"
            ) from None
        scan.engine = f"{scan.engine}, because the fast walker cannot: {exc.reason}"
        return scan
    if not scan.engine:
        scan.engine = FAST_ENGINE
    return scan


# --------------------------------------------------------------------------- full decoding

_TIME_ALIASES = {"sec": "secs", "nanosec": "nsecs"}  # genpy (mcap_ros1) spells ROS 1 time so


def _field(msg: object, dotted: str) -> Any:
    value: Any = msg
    for part in dotted.replace("[", ".").replace("]", "").split("."):
        if part.isdigit():
            value = value[int(part)]
            continue
        try:
            value = getattr(value, part)
        except AttributeError:
            alias = _TIME_ALIASES.get(part)
            if alias is None:
                raise
            value = getattr(value, alias)
    return value


def _column(values: list[Any]) -> NDArray[Any]:
    if not values:
        return np.zeros(0, dtype=np.float64)
    arr = np.asarray(values)
    if arr.dtype.kind not in "biuf":
        arr = arr.astype(np.float64)
    return arr


def decode_full(
    raw: rm.RawMessages, deserialise: Callable[[bytes], object], fields: Sequence[str]
) -> rm.Decoded:
    """Decode fields message by message with a library's full deserialiser.

    Args:
        raw: The channel's payloads.
        deserialise: Payload -> message object (attributes, indexable arrays).
        fields: Dotted paths of numeric fields (``header.stamp.sec`` also finds genpy's
            ``secs``).

    Returns:
        The columns of the messages that decode (the others are counted and dropped).
    """
    n = len(raw)
    got: dict[str, list[Any]] = {f: [] for f in fields}
    keep: list[int] = []
    first_error: str | None = None
    for i in range(n):
        try:
            msg = deserialise(raw.payload(i))
            values = [_field(msg, f) for f in fields]
        except Exception as exc:  # any library's decode error: count it, skip the message
            if first_error is None:
                first_error = f"{type(exc).__name__}: {library_message(exc)}"
            continue
        keep.append(i)
        for f, v in zip(fields, values, strict=True):
            got[f].append(v)
    kept = np.asarray(keep, dtype=np.int64)
    return rm.Decoded(
        values={f: _column(v) for f, v in got.items()},
        log_t_ns=raw.log_t_ns[kept],
        keep=kept,
        errors=n - len(keep),
        fast=0,
        first_error=first_error,
    )


def _typestore_deserialiser(store: Typestore, ch: ScanChannel) -> Callable[[bytes], object]:
    name = rm.ros2_name(ch.msgtype)
    deser = store.deserialize_ros1 if ch.encoding == "ros1" else store.deserialize_cdr
    return lambda data: deser(data, name)


def _rosbags_decoder(ch: ScanChannel, store: Typestore, fields: Sequence[str]) -> rm.Decoded:
    raw = ch.raw if ch.raw is not None else rm.RawMessages.empty()
    return decode_full(raw, _typestore_deserialiser(store, ch), fields)


def _mcap_decoder(schemas: dict[tuple[str, str, str], Schema]) -> FullDecoder:
    """The mcap_ros2 / mcap_ros1 decoders for a file's channels (rosbags where they fail)."""

    def decode(ch: ScanChannel, store: Typestore, fields: Sequence[str]) -> rm.Decoded:
        raw = ch.raw if ch.raw is not None else rm.RawMessages.empty()
        schema = schemas.get((ch.topic, rm.ros2_name(ch.msgtype), ch.encoding))
        fn: Callable[[bytes], object] | None = None
        if schema is not None:
            try:
                if ch.encoding == "ros1":
                    from mcap_ros1.decoder import DecoderFactory as Ros1Factory

                    fn = Ros1Factory().decoder_for("ros1", schema)
                else:
                    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

                    fn = Ros2Factory().decoder_for("cdr", schema)
            except Exception as exc:  # a schema the decoder factory cannot parse
                logger.debug(
                    "%s: the mcap decoder cannot use the schema of %s (%s); using rosbags'",
                    ch.topic,
                    ch.msgtype,
                    library_message(exc),
                )
                fn = None
        if fn is None:
            fn = _typestore_deserialiser(store, ch)
        return decode_full(raw, fn, fields)

    return decode


# --------------------------------------------------------------------------- MCAP


class _CutError(Exception):
    """Internal: the file ends inside a record."""


class _DamagedError(Exception):
    """Internal: a record the library cannot make sense of (becomes CorruptLogError)."""


class _InconsistentError(Exception):
    """Internal: the summary does not describe the data (read the file as a stream)."""


class _StrictSource:
    """A file for the mcap stream reader that raises :class:`_CutError` on a short read.

    ``mcap``'s ``ReadDataStream`` only fails on an empty read, so a record cut inside its
    data would otherwise come back shortened; this makes every cut record an error and
    keeps the position of the bytes read.
    """

    def __init__(self, fh: IO[bytes]) -> None:
        self._fh = fh
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        data = self._fh.read(n)
        self.pos += len(data)
        if n > 0 and len(data) < n:
            raise _CutError
        return data


class _McapCollector:
    """Channels, their log times and the wanted payloads, as the library yields them."""

    def __init__(self, wanted: Wanted, collect: bool) -> None:
        self.wanted = wanted
        self.collect = collect
        self.schemas: dict[int, Schema] = {}
        self.chans: dict[int, tuple[str, str, str, int]] = {}  # topic, type, encoding, schema
        self.keep: dict[int, bool] = {}
        self.times: dict[int, list[int]] = {}
        self.payloads: dict[int, list[bytes]] = {}
        self.orphan_times: dict[int, list[int]] = {}
        self.orphan_payloads: dict[int, list[bytes]] = {}
        self.messages = 0

    def schema(self, rec: Schema) -> None:
        self.schemas[rec.id] = rec

    def channel(self, rec: Channel) -> None:
        if rec.id in self.chans:
            return
        schema = self.schemas.get(rec.schema_id)
        msgtype = schema.name if schema is not None else ""
        enc = rec.message_encoding
        self.chans[rec.id] = (rec.topic, msgtype, enc, rec.schema_id)
        self.keep[rec.id] = self.collect and bool(msgtype) and self.wanted(rec.topic, msgtype, enc)
        self.times.setdefault(rec.id, [])
        self.payloads.setdefault(rec.id, [])

    def message(self, rec: Message) -> None:
        self.messages += 1
        cid = rec.channel_id
        times = self.times.get(cid)
        if times is None or cid not in self.chans:
            self.orphan_times.setdefault(cid, []).append(rec.log_time)
            self.orphan_payloads.setdefault(cid, []).append(rec.data)
            return
        times.append(rec.log_time)
        if self.keep[cid]:
            self.payloads[cid].append(rec.data)

    def resolve_orphans(self) -> int:
        """Give messages to channels defined after them; returns those still orphaned."""
        left = 0
        for cid, times in self.orphan_times.items():
            if cid not in self.chans:
                left += len(times)
                continue
            self.times[cid] = times + self.times[cid]
            if self.keep[cid]:
                self.payloads[cid] = self.orphan_payloads[cid] + self.payloads[cid]
        self.orphan_times.clear()
        self.orphan_payloads.clear()
        return left

    def channels(self) -> list[ScanChannel]:
        out: list[ScanChannel] = []
        for cid, (topic, msgtype, enc, _sid) in self.chans.items():
            t = rm.ns_array(self.times[cid])
            raw = None
            if self.keep[cid]:
                raw = rm.RawMessages.from_payloads(self.payloads[cid], self.times[cid])
            out.append(
                ScanChannel(
                    topic=topic,
                    msgtype=msgtype,
                    encoding=enc,
                    count=int(t.size),
                    t_start_ns=int(t.min()) if t.size else None,
                    t_end_ns=int(t.max()) if t.size else None,
                    raw=raw,
                )
            )
        return merge_channels(out)

    def definitions(self) -> dict[str, list[rm.TypeDefinition]]:
        schemas = {sid: (s.name, s.encoding, bytes(s.data)) for sid, s in self.schemas.items()}
        used = {sid: enc for (_t, _m, enc, sid) in self.chans.values()}
        return rm.mcap_definitions(schemas, used)

    def decoder(self) -> FullDecoder:
        by_key: dict[tuple[str, str, str], Schema] = {}
        for topic, msgtype, enc, sid in self.chans.values():
            schema = self.schemas.get(sid)
            if schema is not None:
                by_key.setdefault((topic, rm.ros2_name(msgtype), enc), schema)
        return _mcap_decoder(by_key)


def scan_mcap_library(
    path: Path,
    wanted: Wanted,
    *,
    collect: bool = True,
    fmt: str = "mcap",
    expected_messages: int | None = None,
) -> Scan:
    """Read an MCAP file's channels (and the wanted payloads) with the ``mcap`` library.

    Args:
        path: The MCAP file.
        wanted: ``(topic, msgtype, encoding) -> bool``: keep this channel's payloads.
        collect: Keep payloads (False: counts and time spans only, for listings).
        fmt: Format name for the scan (``mcap``, or ``ros2`` for a bag's storage file).
        expected_messages: The file's message count where a bag's metadata.yaml lists it
            (a cut file's completeness is then by messages).

    Returns:
        The scan; ``truncated`` when the file was cut off.

    Raises:
        CorruptLogError: Bad magic, garbage records, a damaged chunk, an empty file.
        LogError: The file cannot be read, or a chunk compression the library lacks.
    """
    from mcap.reader import make_reader

    version = library_version("mcap")
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
    with fh:
        try:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(0)
            if size == 0:
                raise CorruptLogError(path, "the file is empty; nothing to replay")
            try:
                reader = make_reader(fh, validate_crcs=True)
            except Exception:  # InvalidMagic, or a file shorter than the magic
                raise CorruptLogError(
                    path, "not an MCAP file (bad magic); is it the right file?"
                ) from None
            summary = _summary(path, fh, reader, size)
            known = all(ci.compression in _CODECS for ci in getattr(summary, "chunk_indexes", ()))
            if summary is not None and summary.chunk_indexes and known:
                acc = _McapCollector(wanted, collect)
                try:
                    _read_indexed(fh, reader, summary, acc, collect)
                except Exception as exc:  # any library error: the stream reader decides
                    logger.debug(
                        "%s: the mcap library's indexed read failed (%s); reading the file "
                        "as a stream",
                        path,
                        library_message(exc),
                    )
                else:
                    return _mcap_scan(
                        path, fmt, acc, f"mcap {version} (library engine, indexed read)"
                    )
            return _read_stream(path, fh, size, wanted, collect, fmt, version, expected_messages)
        except OSError as exc:
            raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None


def _summary(path: Path, fh: IO[bytes], reader: McapReader, size: int) -> Summary | None:
    """The library's summary, when the file ends as a finished MCAP file should."""
    if size < 2 * len(_MCAP_MAGIC):
        return None
    fh.seek(size - len(_MCAP_MAGIC))
    if fh.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
        return None  # no closing magic: cut off, or never finished
    try:
        return reader.get_summary()
    except Exception as exc:  # a damaged footer or summary: the stream reader decides
        logger.debug("%s: the mcap library cannot read the summary (%s)", path, exc)
        return None


def _read_indexed(
    fh: IO[bytes], reader: McapReader, summary: Summary, acc: _McapCollector, collect: bool
) -> None:
    """Every message through the summary's chunk indexes (or their message indexes)."""
    from mcap.records import MessageIndex
    from mcap.stream_reader import StreamReader

    for schema in summary.schemas.values():
        acc.schema(schema)
    for channel in summary.channels.values():
        acc.channel(channel)
    chunks = summary.chunk_indexes
    if not collect and all(ci.message_index_offsets for ci in chunks):
        for ci in chunks:
            for cid, offset in ci.message_index_offsets.items():
                fh.seek(offset)
                rec = next(iter(StreamReader(fh, skip_magic=True).records))
                if not isinstance(rec, MessageIndex) or rec.channel_id != cid:
                    raise _InconsistentError("a chunk index points to something else")
                if cid not in acc.times:
                    raise _InconsistentError(f"channel {cid} is not in the summary")
                acc.times[cid].extend(t for t, _offset in rec.records)
                acc.messages += len(rec.records)
    else:
        for _schema, _channel, message in reader.iter_messages(log_time_order=False):
            acc.message(message)
        if acc.orphan_times:
            raise _InconsistentError("messages of channels the summary does not list")
    stats = summary.statistics
    if stats is not None and stats.message_count != acc.messages:
        raise _InconsistentError(
            f"the summary counts {stats.message_count} messages, the chunks hold {acc.messages}"
        )


def _checked_stream_reader(source: _StrictSource) -> Any:
    """The library's StreamReader, emitting chunks, refusing opcodes the spec reserves."""
    from mcap.stream_reader import StreamReader

    class _Checked(StreamReader):
        def _read_record(self, opcode: int, length: int) -> Any:
            if opcode == 0 or 0x0F < opcode < 0x80:
                raise _DamagedError(f"invalid record opcode 0x{opcode:02x}")
            return super()._read_record(opcode, length)

    return _Checked(cast(IO[bytes], source), emit_chunks=True)


#: MCAP record names by opcode (the spec's), for messages.
MCAP_RECORD_NAMES = {
    0x01: "Header",
    0x02: "Footer",
    0x03: "Schema",
    0x04: "Channel",
    0x05: "Message",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x08: "ChunkIndex",
    0x09: "Attachment",
    0x0A: "AttachmentIndex",
    0x0B: "Statistics",
    0x0C: "Metadata",
    0x0D: "MetadataIndex",
    0x0E: "SummaryOffset",
    0x0F: "DataEnd",
}


def mcap_truncation_warning(
    size: int, record_at: int, op: int | None, chunk_end: int | None
) -> str:
    """The start of the warning for a cut MCAP file, naming where it ends and in what.

    Args:
        size: The file's size (bytes): where it ends.
        record_at: The first byte of the record the cut falls in.
        op: That record's opcode, if its header is there.
        chunk_end: For a cut chunk, the byte it should end at.
    """
    where = f"the file ends at byte {size}"
    if op is not None:
        kind = MCAP_RECORD_NAMES.get(op, f"0x{op:02x}")
        where += f", inside a {kind} record that starts at byte {record_at}"
        if chunk_end is not None:
            where += f" and should end at byte {chunk_end}"
    return (
        f"log is truncated: {where} (no footer: the recording was cut off, e.g. by a power "
        "loss or a full disk)"
    )


def _read_stream(
    path: Path,
    fh: IO[bytes],
    size: int,
    wanted: Wanted,
    collect: bool,
    fmt: str,
    version: str,
    expected_messages: int | None = None,
) -> Scan:
    """The file front to back with the library's stream reader, up to a cut."""
    from mcap.exceptions import McapError, RecordLengthLimitExceeded, UnsupportedCompressionError
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import breakup_chunk

    fh.seek(0)
    source = _StrictSource(fh)
    reader = _checked_stream_reader(source)
    acc = _McapCollector(wanted, collect)
    good = len(_MCAP_MAGIC)  # end of the last complete record
    footer = False
    data_end = False  # the data section is complete (a DataEnd record was read)
    cut = False
    warnings: list[str] = []

    def take(rec: object) -> None:
        if isinstance(rec, Message):
            acc.message(rec)
        elif isinstance(rec, Channel):
            acc.channel(rec)
        elif isinstance(rec, Schema):
            acc.schema(rec)

    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                if record.compression not in _CODECS:
                    # (the library would take the bytes as uncompressed records)
                    raise LogError(
                        path,
                        f"chunk compression {record.compression!r} is not supported by the "
                        f"mcap library {version} (it reads none, zstd, lz4); recompress the "
                        "file with `mcap compress`",
                    )
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except UnsupportedCompressionError:
                    raise LogError(
                        path,
                        f"chunk compression {record.compression!r} is not supported by the "
                        f"mcap library {version}; recompress the file with `mcap compress`",
                    ) from None
                except Exception as exc:
                    kind = record.compression or "uncompressed"
                    raise _DamagedError(
                        f"a {kind} chunk does not decompress or fails its CRC check "
                        f"({library_message(exc)})"
                    ) from None
                for rec in inner:
                    take(rec)
            elif isinstance(record, Footer):
                footer = True
            elif isinstance(record, DataEnd):
                data_end = True
            else:
                take(record)
            good = source.pos
    except (_CutError, RecordLengthLimitExceeded):
        if footer:
            warnings.append("the file ends without MCAP's closing magic")
        else:
            cut = True
    except _DamagedError as exc:
        raise CorruptLogError(
            path,
            f"damaged MCAP record near byte {good} of {size}: {exc} (mcap {version}). The "
            "file is corrupt; try `mcap recover` or re-export the recording",
        ) from None
    except (McapError, struct.error, ValueError, UnicodeDecodeError, IndexError, KeyError) as exc:
        if footer:  # bytes after the footer that are not the closing magic
            warnings.append("the file ends without MCAP's closing magic")
        else:
            raise CorruptLogError(
                path,
                f"damaged MCAP record near byte {good} of {size} ({library_message(exc)}; "
                f"mcap {version}); the file is corrupt",
            ) from None
    completeness = 1.0
    extra = ""
    if cut:
        declared = size
        fh.seek(good)
        head = fh.read(9)
        op = None
        if len(head) >= 1 and (head[0] == 0 or 0x0F < head[0] < 0x80):
            # not a cut record: garbage whose "length" runs past the end of the file
            raise CorruptLogError(
                path,
                f"damaged MCAP record near byte {good} of {size}: invalid record opcode "
                f"0x{head[0]:02x} (mcap {version}). The file is corrupt; try `mcap recover` "
                "or re-export the recording",
            )
        if len(head) == 9:
            op, length = struct.unpack("<BQ", head)
            declared = good + 9 + length
        if data_end:
            completeness = 1.0
        elif expected_messages:
            completeness = min(1.0, acc.messages / expected_messages)
        else:
            completeness = min(1.0, good / max(size, declared))
        extra = (
            "; the cut chunk is not read (the mcap library reads complete chunks only)"
            if op == _CHUNK_OPCODE
            else ""
        )
        if data_end:
            read = "every message was read (only the summary section is cut)"
        elif expected_messages:
            read = f"read {acc.messages} of the {expected_messages} messages listed"
        else:
            read = f"read {percent(completeness)} of the file (by bytes)"
        warnings.insert(
            0,
            mcap_truncation_warning(size, good, op, declared if op == _CHUNK_OPCODE else None)
            + f"; {read}{extra}",
        )
    label = f"mcap {version} (library engine, stream read)"
    scan = _mcap_scan(
        path, fmt, acc, label, truncated=cut, completeness=completeness, warn=warnings
    )
    if extra:
        scan.truncation_note = CUT_CHUNK_NOTE
    return scan


def _mcap_scan(
    path: Path,
    fmt: str,
    acc: _McapCollector,
    label: str,
    *,
    truncated: bool = False,
    completeness: float = 1.0,
    warn: list[str] | None = None,
) -> Scan:
    orphans = acc.resolve_orphans()
    warnings = list(warn or [])
    if orphans:
        warnings.append(f"{orphans} messages refer to channels the file never defines")
    return Scan(
        path=path,
        format=fmt,
        channels=acc.channels(),
        definitions=acc.definitions(),
        truncated=truncated,
        completeness=completeness,
        warnings=warnings,
        counts={"messages_read": acc.messages, "orphan_messages": orphans},
        engine=label,
        decoder=acc.decoder(),
    )


# --------------------------------------------------------------------------- bags


def scan_bag_library(
    paths: Sequence[Path], fmt: str, wanted: Wanted, *, collect: bool = True
) -> Scan:
    """Read a bag with rosbags' ``AnyReader`` (raw payloads; times of every topic).

    Args:
        paths: The ``.bag`` file, or the ROS 2 bag directory (or its storage files when it
            has no ``metadata.yaml``).
        fmt: ``ros1`` or ``ros2``.
        wanted: ``(topic, msgtype, encoding) -> bool``: keep this topic's payloads.
        collect: Keep payloads (False: counts and time spans only).

    Returns:
        The scan (the first path is its path).

    Raises:
        LibraryRefusedError: rosbags cannot open or read the bag (its message).
    """
    try:
        return _anyreader_scan(paths, fmt, wanted, collect)
    except (LogError, UnsupportedLayoutError):  # pragma: no cover - not raised inside
        raise
    except Exception as exc:  # whatever rosbags raises for a bag it cannot read
        raise LibraryRefusedError(library_message(exc)) from None


def _anyreader_scan(paths: Sequence[Path], fmt: str, wanted: Wanted, collect: bool) -> Scan:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import MessageDefinitionFormat

    ros1 = fmt == "ros1"
    default = rm.default_typestore("ros1" if ros1 else "cdr")
    with AnyReader(list(paths), default_typestore=default) as reader:
        conns: list[Connection] = list(reader.connections)
        defs: dict[str, list[rm.TypeDefinition]] = {}
        groups: dict[tuple[str, str, str], list[Connection]] = {}
        for c in conns:
            enc = "ros1" if ros1 else str(getattr(c.ext, "serialization_format", "cdr"))
            msgtype = rm.ros1_name(c.msgtype) if ros1 else c.msgtype
            groups.setdefault((c.topic, msgtype, enc), []).append(c)
            text = c.msgdef.data
            if c.msgdef.format == MessageDefinitionFormat.MSG and text.strip():
                defs.setdefault(enc, []).append(rm.TypeDefinition(c.msgtype, "msg", text))
            elif c.msgdef.format == MessageDefinitionFormat.IDL and text.strip():
                defs.setdefault(enc, []).append(rm.TypeDefinition(c.msgtype, "idl", text))
        keep_ids = {id(c) for key, cs in groups.items() if collect and wanted(*key) for c in cs}
        times: dict[int, list[int]] = {id(c): [] for c in conns}
        payloads: dict[int, list[bytes]] = {id(c): [] for c in conns}
        spans: dict[int, tuple[int, int]] = {}
        if ros1:
            # ROS 1: counts and time spans from the bag's index; payloads of the wanted only.
            for sub in reader.readers:
                indexes = getattr(sub, "indexes", {})
                for c in conns:
                    entries = indexes.get(c.id) if c.owner is sub else None
                    if entries:
                        spans[id(c)] = (entries[0].time, entries[-1].time)
            read = [c for c in conns if id(c) in keep_ids]
        else:
            read = conns  # ROS 2: the storage has no per-topic spans; read every time
        n_read = 0
        if read:
            for conn, t, data in reader.messages(connections=read):
                key = id(conn)
                times[key].append(t)
                if key in keep_ids:
                    payloads[key].append(bytes(data))
                n_read += 1
        chans: list[ScanChannel] = []
        for (topic, msgtype, enc), cs in groups.items():
            count = 0
            all_t: list[int] = []
            raw_t: list[int] = []
            raw_p: list[bytes] = []
            starts: list[int] = []
            ends: list[int] = []
            for c in cs:
                key = id(c)
                if key in spans:
                    starts.append(spans[key][0])
                    ends.append(spans[key][1])
                if ros1 and key not in keep_ids:
                    count += int(c.msgcount)
                else:
                    count += len(times[key])
                    all_t.extend(times[key])
                if key in keep_ids:
                    raw_t.extend(times[key])
                    raw_p.extend(payloads[key])
            if all_t:
                starts.append(min(all_t))
                ends.append(max(all_t))
            raw = (
                rm.RawMessages.from_payloads(raw_p, raw_t)
                if collect and wanted(topic, msgtype, enc)
                else None
            )
            chans.append(
                ScanChannel(
                    topic,
                    msgtype,
                    enc,
                    count,
                    min(starts) if starts else None,
                    max(ends) if ends else None,
                    raw,
                )
            )
    version = library_version("rosbags")
    counts = {"messages_read": n_read}
    if ros1:
        # every message is in the bag's index (read or not), and rosbags reaches messages
        # through their connections: none is orphaned (the record walker counts those)
        counts = {"messages_read": sum(int(c.msgcount) for c in conns), "orphan_messages": 0}
    return Scan(
        path=paths[0],
        format=fmt,
        channels=merge_channels(chans),
        definitions=defs,
        counts=counts,
        engine=f"rosbags {version} AnyReader (library engine)",
        decoder=_rosbags_decoder,
    )
