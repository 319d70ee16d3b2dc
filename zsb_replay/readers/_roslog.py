"""What every ROS container reader shares once the raw messages are collected.

One file on purpose: what every ROS container reader shares after collecting (the
:class:`Scan` and :func:`build_sensor_log`).

A container reader (MCAP, ROS 1 bag, ROS 2 bag) produces a :class:`Scan`: every channel with
its counts and time span, the raw payloads of the channels that could be needed (see
:func:`wanted_channel`), the message definitions the log carries, and what went wrong while
reading (truncation, damaged records). :func:`build_sensor_log` turns a scan into a
:class:`~zsb_replay.schema.SensorLog`: it chooses the baro and GPS channels, checks the
``--baro-field`` / ``--gps-field`` options against the types, decodes column-wise
(:func:`~zsb_replay.readers._rosmsg.decode_fields`), picks header or log times and fills in
:class:`~zsb_replay.schema.SourceInfo`.

Two engines produce scans (``ReadOptions.engine``): zsb-replay's own container walkers
(``fast``) and the libraries' own reading path (``library``: the ``mcap`` library, rosbags'
``AnyReader``; :mod:`zsb_replay.readers._library`). A walker that meets a file it does not
handle (an unknown compression, a layout it does not parse) raises
:class:`UnsupportedLayoutError`, an internal signal that ``auto`` answers by reading the file
with the library engine. :attr:`Scan.engine` says which engine read the file (it ends up in
``SourceInfo.selection``); :attr:`Scan.decoder` is the library engine's full deserialiser
for types other than the known ones and for ``--baro-field`` / ``--gps-field``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import mmap
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ChannelError, CorruptLogError, DataError, LogError
from ..schema import AuxSeries, BaroSeries, ChannelInfo, GpsSeries, SensorLog, SourceInfo
from ..writers.streams import TRUTH_TOPIC
from . import _rosmsg as rm
from ._rosearly import (
    NAVSAT_FIELDS,
    TRUTH_FIELDS,
    EarlyDecoded,
    EarlyDecoder,
    NeedPayloadsError,
)
from .base import LogReader, ReadOptions, choose_channel, requested_channel

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "COLUMNWISE_TYPES",
    "Collector",
    "EarlyDecoded",
    "EarlyDecoder",
    "Found",
    "FullDecoder",
    "NeedPayloadsError",
    "Scan",
    "ScanChannel",
    "UnsupportedLayoutError",
    "WantedChannels",
    "build_sensor_log",
    "choose_ros_channel",
    "merge_channels",
    "percent",
    "wanted_channel",
]

logger = logging.getLogger(__name__)


#: Types the library engine still decodes column-wise (the ones read without options).
COLUMNWISE_TYPES: frozenset[str] = frozenset({rm.FLUID_PRESSURE, rm.NAV_SAT_FIX, rm.POINT_STAMPED})


@contextlib.contextmanager
def map_file(path: Path) -> Iterator[mmap.mmap]:
    """The file's bytes, memory-mapped read-only for a container walk.

    Raises:
        LogError: The file cannot be opened or mapped.
        CorruptLogError: The file is empty.
    """
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
    with fh:
        try:
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            raise CorruptLogError(path, "the file is empty; nothing to replay") from None
        except OSError as exc:
            raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
        try:
            yield buf
        finally:
            buf.close()


#: Bytes a walker reads past the last released page before it releases again (16 MiB).
RELEASE_STEP = 1 << 24


def release_pages(buf: mmap.mmap, start: int, end: int) -> int:
    """Drop the mapped pages of ``buf[start:end]`` that a walk is done with from the RSS.

    A read-only file mapping's pages stay resident while it is mapped, so walking a 400 MB
    log would hold 400 MB; after this the kernel drops them from the process (they stay in
    the page cache, and a later access reads them again). Only whole pages inside the range
    are released.

    Returns:
        Where the released range ends (``start`` when nothing was released): pass it as
        the next call's ``start``.
    """
    page = mmap.PAGESIZE
    lo = -(-start // page) * page
    hi = (end // page) * page
    if hi - lo < RELEASE_STEP or not hasattr(mmap, "MADV_DONTNEED"):
        return start
    try:
        buf.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
    except (OSError, ValueError):  # pragma: no cover - the release is only an economy
        return start
    return hi


class UnsupportedLayoutError(Exception):
    """Internal: a fast walker cannot handle this file (not damage: a layout it does not parse).

    Raised by the container walkers for an unknown chunk compression, an MCAP layout they
    skip (messages before the channel records that define them) or a bag layout they do not
    parse. The readers answer it with the library engine (``engine="auto"``) or turn it into
    a :class:`~zsb_replay.errors.LogError` (``engine="fast"``); it never reaches the user.

    Args:
        reason: What the walker does not handle (one line, no path).
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


def percent(share: float) -> str:
    """A share as ``"96.3 %"``, rounded down (a cut file never reads as 100.0 %)."""
    return f"{math.floor(share * 1000.0) / 10.0:.1f} %"


@dataclass
class ScanChannel:
    """One channel of a scanned log.

    Attributes:
        topic: Topic name.
        msgtype: Message type as the log spells it.
        encoding: Message encoding (``cdr``, ``ros1``, or something not decoded).
        count: Number of messages found.
        t_start_ns: First log time (ns), None when unknown or no messages.
        t_end_ns: Last log time (ns), None when unknown or no messages.
        raw: The collected payloads, or None when they were not collected.
        early: The channel's fields decoded during the walk (:class:`EarlyDecoder`), then
            ``raw`` is None.
    """

    topic: str
    msgtype: str
    encoding: str
    count: int
    t_start_ns: int | None = None
    t_end_ns: int | None = None
    raw: rm.RawMessages | None = None
    early: EarlyDecoded | None = None

    def info(self) -> ChannelInfo:
        """The listing entry (with the role)."""
        return rm.channel_info(
            self.topic,
            self.msgtype,
            self.encoding,
            count=self.count,
            t_start_ns=self.t_start_ns,
            t_end_ns=self.t_end_ns,
        )


#: The library engine's full deserialiser: (channel, typestore, dotted fields) -> columns.
FullDecoder = Callable[[ScanChannel, "Typestore", Sequence[str]], rm.Decoded]


@dataclass
class Scan:
    """A read pass over a ROS container.

    Attributes:
        path: The log.
        format: ``mcap``, ``ros1`` or ``ros2``.
        channels: Every channel.
        definitions: Message definitions by encoding (``cdr`` / ``ros1``).
        truncated: Whether the log was cut off (power loss, full disk).
        completeness: Share of the file's bytes that were read (1.0 for a whole file).
        warnings: Recoverable problems met while reading.
        counts: Reader-level counts (``messages_read`` ...).
        engine: What read the file (``fast walker ...``, ``mcap 1.6.0 (library engine)``),
            reported as a ``reader:`` line in ``SourceInfo.selection``; empty = not said.
        decoder: The full deserialiser the library engine decodes other types and field
            options with; None = column-wise (with rosbags for what that cannot place).
        truncation_note: Appended to the error for a file truncated before any baro/GPS
            message (``"; ..."``: what another engine would recover), or empty.
    """

    path: Path
    format: str
    channels: list[ScanChannel]
    definitions: dict[str, list[rm.TypeDefinition]] = field(default_factory=dict)
    truncated: bool = False
    completeness: float = 1.0
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    engine: str = ""
    decoder: FullDecoder | None = None
    truncation_note: str = ""

    def infos(self) -> list[ChannelInfo]:
        """Every channel's listing entry."""
        return [c.info() for c in self.channels]


@dataclass(frozen=True)
class WantedChannels:
    """The predicate a scan uses to decide whose payloads to keep (see :func:`wanted_channel`).

    Attributes:
        named: Topics named by ``--baro-topic`` / ``--gps-topic``.
        decode_early: Walkers may decode the usual channels' fields as they walk
            (:class:`EarlyDecoder`) instead of keeping their payloads.
        want_header: Header stamps are wanted (``time_source`` ``header``).
    """

    named: frozenset[str]
    decode_early: bool
    want_header: bool

    def __call__(self, topic: str, msgtype: str, encoding: str) -> bool:
        """Keep this channel's payloads."""
        if encoding not in rm.SUPPORTED_ENCODINGS:
            return False
        return topic in self.named or rm.channel_role(topic, msgtype, encoding) is not None


def wanted_channel(options: ReadOptions, *, decode_early: bool = True) -> WantedChannels:
    """The predicate a scan uses to decide whose payloads to keep.

    A channel is kept when it has a role (baro, GPS, truth type) or is named by
    ``--baro-topic`` / ``--gps-topic``. Its fields may be decoded during the walk
    (``decode_early``) unless a topic or field option asks for something other than the
    usual fields of the usual types.
    """
    named = frozenset(t for t in (options.baro_topic, options.gps_topic) if t is not None)
    plain = not named and options.baro_field is None and options.gps_field is None
    return WantedChannels(named, decode_early and plain, options.time_source == "header")


def merge_channels(channels: Iterable[ScanChannel]) -> list[ScanChannel]:
    """Merge channels with the same topic, type and encoding (split files, re-registrations)."""
    out: dict[tuple[str, str, str], ScanChannel] = {}
    for ch in channels:
        key = (ch.topic, rm.ros2_name(ch.msgtype), ch.encoding)
        have = out.get(key)
        if have is None:
            out[key] = ch
            continue
        starts = [t for t in (have.t_start_ns, ch.t_start_ns) if t is not None]
        ends = [t for t in (have.t_end_ns, ch.t_end_ns) if t is not None]
        raw = have.raw
        if have.raw is not None and ch.raw is not None:
            raw = _concat_raw([have.raw, ch.raw])
        elif ch.raw is not None:
            raw = ch.raw
        early = have.early
        if have.early is not None and ch.early is not None:
            early = have.early.joined(ch.early)
        elif ch.early is not None:
            early = ch.early
        if raw is not None and early is not None:
            if len(raw):
                # One part decoded during the walk, another kept as payloads: read again.
                raise NeedPayloadsError(f"channel {ch.topic!r} was read in two forms")
            raw = None
        out[key] = ScanChannel(
            have.topic,
            have.msgtype,
            have.encoding,
            have.count + ch.count,
            min(starts) if starts else None,
            max(ends) if ends else None,
            raw,
            early,
        )
    return list(out.values())


def _concat_raw(parts: list[rm.RawMessages]) -> rm.RawMessages:
    offsets = np.cumsum([0] + [p.data.shape[0] for p in parts[:-1]])
    return rm.RawMessages(
        data=np.concatenate([p.data for p in parts]),
        starts=np.concatenate([p.starts + int(o) for p, o in zip(parts, offsets, strict=True)]),
        lengths=np.concatenate([p.lengths for p in parts]),
        log_t_ns=np.concatenate([p.log_t_ns for p in parts]),
    )


# --------------------------------------------------------------------------- collecting

_I64 = NDArray[np.int64]

#: Payloads found in one buffer: channel key -> (starts, lengths, log times), int64 arrays.
Found = dict[int, tuple[_I64, _I64, _I64]]

_KEEP_WHOLE = 0.25  # keep a buffer whole when the wanted payloads are at least this share


class Collector:
    """Log times of every channel and the payloads of the wanted ones, from many buffers.

    Container walkers hand over each decompressed chunk with the payload positions of the
    wanted channels (:meth:`block`), the times of messages whose payloads are not needed
    (:meth:`seen`), and single messages (:meth:`loose`). A chunk mostly made of wanted
    payloads is kept whole; otherwise its wanted payloads are gathered (numpy) into a
    compact buffer. :meth:`finish` joins everything into one buffer shared by the
    channels' :class:`~zsb_replay.readers._rosmsg.RawMessages`.

    With an :class:`EarlyDecoder`, the channels it plans for are decoded from each buffer
    as it comes (:meth:`early`) and their payloads are not kept.

    Args:
        collect: Keep payloads (False: times only).
        early: Decodes the usual channels during the walk, or None.
    """

    def __init__(self, collect: bool, early: EarlyDecoder | None = None) -> None:
        self.collect = collect
        self._early = early if collect else None
        self._spans: dict[int, list[tuple[int, int, int]]] = {}  # (count, first, last) parts
        self._parts: dict[
            int, list[tuple[int, NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]]
        ] = {}
        self._blocks: list[NDArray[np.uint8]] = []
        self._loose: list[bytes] = []
        self._loose_meta: dict[int, tuple[list[int], list[int]]] = {}
        self._loose_times: dict[int, list[int]] = {}
        self._data: NDArray[np.uint8] | None = None
        self._base: NDArray[np.int64] | None = None

    def seen(self, key: int, times: NDArray[np.int64]) -> None:
        """Messages of a channel whose payloads are not kept."""
        self._add_span(key, times)

    def _add_span(self, key: int, times: NDArray[np.int64]) -> None:
        if times.shape[0]:
            span = (int(times.shape[0]), int(times.min()), int(times.max()))
            self._spans.setdefault(key, []).append(span)

    def seen_one(self, key: int, t: int) -> None:
        """One message of a channel whose payload is not kept."""
        self._loose_times.setdefault(key, []).append(t)

    def loose(self, key: int, payload: bytes, t: int) -> None:
        """One message with its payload (outside any chunk)."""
        idx, times = self._loose_meta.setdefault(key, ([], []))
        idx.append(len(self._loose))
        times.append(t)
        self._loose.append(payload)

    def block(self, u8: NDArray[np.uint8], found: Found) -> None:
        """Payloads of wanted channels in one buffer (their times are recorded too)."""
        for key, (_s, _l, times) in found.items():
            self._add_span(key, times)
        if not self.collect or not found:
            return
        if self._early is not None:
            early = self._early
            found = {
                key: (starts, lengths, times)
                for key, (starts, lengths, times) in found.items()
                if not early.decode(key, rm.RawMessages(u8, starts, lengths, times))
            }
            if not found:
                return
        total = sum(int(v[1].sum()) for v in found.values())
        if total >= _KEEP_WHOLE * u8.shape[0]:
            block = len(self._blocks)
            self._blocks.append(u8)
            for key, (starts, lengths, times) in found.items():
                self._parts.setdefault(key, []).append((block, starts, lengths, times))
            return
        for key, (starts, lengths, times) in found.items():
            cum = np.zeros(lengths.shape[0], dtype=np.int64)
            if lengths.shape[0] > 1:
                np.cumsum(lengths[:-1], out=cum[1:])
            n_bytes = int(lengths.sum())
            idx = np.repeat(starts - cum, lengths) + np.arange(n_bytes, dtype=np.int64)
            block = len(self._blocks)
            self._blocks.append(u8[idx])
            self._parts.setdefault(key, []).append((block, cum, lengths, times))

    def finish(self) -> None:
        """Join the kept buffers (call once, after the last chunk)."""
        try:
            self._finish()
        finally:
            if self._early is not None:
                self._early.close()  # it refers back to the walker

    def _finish(self) -> None:
        if self._loose_meta:
            lens = np.fromiter(map(len, self._loose), dtype=np.int64, count=len(self._loose))
            offsets = np.zeros(lens.shape[0], dtype=np.int64)
            if lens.shape[0] > 1:
                np.cumsum(lens[:-1], out=offsets[1:])
            block = len(self._blocks)
            self._blocks.append(np.frombuffer(b"".join(self._loose), dtype=np.uint8))
            loose = self._blocks[block]
            for key, (idx, times) in self._loose_meta.items():
                t = rm.ns_array(times)
                sel = np.asarray(idx, dtype=np.int64)
                self._add_span(key, t)
                if not self.collect:
                    continue
                part = rm.RawMessages(loose, offsets[sel], lens[sel], t)
                if self._early is None or not self._early.decode(key, part):
                    self._parts.setdefault(key, []).append((block, offsets[sel], lens[sel], t))
            self._loose_meta.clear()
            self._loose.clear()
        for key, ts in self._loose_times.items():
            self._add_span(key, rm.ns_array(ts))
        self._loose_times.clear()
        sizes = [b.shape[0] for b in self._blocks]
        base = np.zeros(len(sizes), dtype=np.int64)
        if len(sizes) > 1:
            np.cumsum(sizes[:-1], out=base[1:])
        if not self._blocks:
            self._data = np.zeros(0, dtype=np.uint8)
        elif len(self._blocks) == 1:
            self._data = self._blocks[0]
        else:
            # Copied in one block at a time, each dropped once copied: the peak is the joined
            # buffer plus one block, not twice every payload (a 100-hour log: 0.4 GB less).
            data = np.empty(int(sum(sizes)), dtype=np.uint8)
            for i in range(len(self._blocks) - 1, -1, -1):
                block_bytes = self._blocks.pop()
                data[base[i] : base[i] + sizes[i]] = block_bytes
                del block_bytes
            self._data = data
        self._blocks.clear()
        self._base = base

    def span(self, key: int) -> tuple[int, int | None, int | None]:
        """A channel's message count and first and last log times (after :meth:`finish`)."""
        parts = self._spans.get(key, [])
        if not parts:
            return 0, None, None
        return sum(p[0] for p in parts), min(p[1] for p in parts), max(p[2] for p in parts)

    def early(self, key: int) -> EarlyDecoded | None:
        """A channel's fields decoded during the walk (after :meth:`finish`), or None."""
        return None if self._early is None else self._early.result(key)

    def raw(self, key: int) -> rm.RawMessages:
        """The kept payloads of a channel (after :meth:`finish`)."""
        parts = self._parts.get(key, [])
        if not parts or self._data is None or self._base is None:
            return rm.RawMessages.empty()
        base = self._base
        return rm.RawMessages(
            data=self._data,
            starts=np.concatenate([s + base[b] for b, s, _l, _t in parts]),
            lengths=np.concatenate([p[2] for p in parts]),
            log_t_ns=np.concatenate([p[3] for p in parts]),
        )


# --------------------------------------------------------------------------- building


class _Context:
    """Typestores (built on demand) and the running warnings of one read."""

    def __init__(self, scan: Scan, options: ReadOptions) -> None:
        self.scan = scan
        self.options = options
        self.path = scan.path
        self.warnings: list[str] = list(scan.warnings)
        self.errors = 0
        self._stores: dict[str, Typestore] = {}
        self._needed: dict[str, set[str]] = {}
        for ch in scan.channels:
            if ch.encoding in rm.SUPPORTED_ENCODINGS and ch.msgtype:
                self._needed.setdefault(ch.encoding, set()).add(rm.ros2_name(ch.msgtype))

    def store(self, encoding: str) -> Typestore:
        if encoding not in self._stores:
            self._stores[encoding] = rm.build_typestore(
                self.scan.definitions.get(encoding, []),
                encoding,
                needed=self._needed.get(encoding, ()),
                warnings=self.warnings,
            )
        return self._stores[encoding]


def _fields_text(fields: Iterable[str]) -> str:
    names = list(fields)
    if not names:
        return "none"
    shown = ", ".join(names[:24])
    return shown + (f", ... ({len(names)} in all)" if len(names) > 24 else "")


def _check_value_field(ctx: _Context, ch: ScanChannel, dotted: str, role: str, flag: str) -> None:
    store = ctx.store(ch.encoding)
    name = rm.ros2_name(ch.msgtype)
    if name not in store.fielddefs:
        raise ChannelError(
            ctx.path,
            f"{role} topic {ch.topic!r} has type {ch.msgtype}, whose definition is neither in "
            f"the log nor among the bundled ROS types; {flag} cannot be read from it",
        )
    issue = rm.check_field(store, name, dotted)
    if issue is None:
        return
    what = "is not a field of" if issue.reason == "missing" else "is not a number in"
    raise ChannelError(
        ctx.path,
        f"{role} field {dotted!r} (from {flag}) {what} {ch.msgtype} on topic {ch.topic!r}; "
        f"its numeric fields are: {_fields_text(issue.fields)}",
    )


def choose_ros_channel(
    path: Path,
    infos: list[ChannelInfo],
    role: str,
    options: ReadOptions,
    reasons: list[str] | None = None,
) -> ChannelInfo:
    """The channel a ROS reader uses for a role (``baro`` or ``gps``).

    Without a field option only FluidPressure (baro) / NavSatFix (GPS) channels qualify; with
    ``--baro-field`` / ``--gps-field`` any channel whose encoding is decoded (cdr, ros1).

    Raises:
        ChannelError: No channel for the role, a named one that does not exist, or one that
            cannot be used (its type, or an encoding zsb-replay does not decode).
    """
    requested, field_name = requested_channel(options, role)
    wanted_type = rm.FLUID_PRESSURE if role == "baro" else rm.NAV_SAT_FIX
    if requested is not None:
        for info in infos:
            if info.topic == requested and info.encoding not in rm.SUPPORTED_ENCODINGS:
                raise ChannelError(
                    path,
                    f"{role} topic {requested!r} has encoding {info.encoding!r}, which "
                    "zsb-replay does not decode (it reads cdr and ros1 messages)",
                )

    def usable(info: ChannelInfo) -> bool:
        if field_name is not None:
            return info.encoding in rm.SUPPORTED_ENCODINGS
        return rm.ros2_name(info.msgtype) == wanted_type

    return choose_channel(path, infos, role, requested, usable=usable, reasons=reasons)


def _choose(ctx: _Context, infos: list[ChannelInfo], role: str, reasons: list[str]) -> ChannelInfo:
    scan = ctx.scan
    requested = ctx.options.baro_topic if role == "baro" else ctx.options.gps_topic
    try:
        return choose_ros_channel(ctx.path, infos, role, ctx.options, reasons)
    except ChannelError:
        if not scan.truncated:
            raise
        exists = requested is not None and any(c.topic == requested for c in infos)
        if exists:
            raise
        what = f"{role} topic {requested!r}" if requested else f"{role} message"
        raise CorruptLogError(
            ctx.path,
            f"log is truncated before any {what} (read {percent(scan.completeness)} of "
            "the file); nothing to replay. Check the recording (disk full, power loss)"
            f"{scan.truncation_note}",
        ) from None


def _decode(
    ctx: _Context, ch: ScanChannel, fields: list[str], role: str
) -> tuple[rm.Decoded, NDArray[np.int64], str]:
    """Decode ``fields`` (plus stamps when wanted); returns (decoded, times, time source)."""
    raw = ch.raw if ch.raw is not None else rm.RawMessages.empty()
    early = ch.early
    n = len(raw) if early is None else early.count
    if n == 0:
        if ctx.scan.truncated:
            raise CorruptLogError(
                ctx.path,
                f"log is truncated before any {role} message on {ch.topic!r} (read "
                f"{percent(ctx.scan.completeness)} of the file); nothing to replay"
                f"{ctx.scan.truncation_note}",
            )
        raise DataError(
            ctx.path,
            f"{role} topic {ch.topic!r} has no messages; name another with --{role}-topic",
        )
    store = ctx.store(ch.encoding)
    name = rm.ros2_name(ch.msgtype)
    want_header = ctx.options.time_source == "header"
    header = want_header and rm.has_header(store, name)
    all_fields = list(fields) + (list(rm.STAMP_FIELDS) if header else [])
    enc: rm.Encoding = "ros1" if ch.encoding == "ros1" else "cdr"
    field_option = ctx.options.baro_field if role == "baro" else ctx.options.gps_field
    if role not in ("baro", "gps"):
        field_option = None
    full = ctx.scan.decoder
    if early is not None:
        if early.fields != tuple(all_fields) or early.layout != rm.flatten(store, name):
            raise NeedPayloadsError(f"{role} topic {ch.topic!r} is wanted in another form")
        dec = early.decoded
    elif full is not None and (field_option is not None or name not in COLUMNWISE_TYPES):
        dec = full(ch, store, all_fields)
    else:
        dec = rm.decode_fields(raw, store, name, enc, all_fields)
    ctx.errors += dec.errors
    if dec.errors:
        first = f" (first error: {dec.first_error})" if dec.first_error else ""
        ctx.warnings.append(
            f"{dec.errors} of {n} messages on {ch.topic!r} could not be decoded and "
            f"were skipped{first}"
        )
    if dec.keep.size == 0:
        raise DataError(
            ctx.path,
            f"none of the {n} messages on {role} topic {ch.topic!r} ({ch.msgtype}) "
            f"could be decoded{': ' + dec.first_error if dec.first_error else ''}",
        )
    source = "log"
    times = dec.log_t_ns
    if want_header and not header:
        ctx.warnings.append(
            f"{role} topic {ch.topic!r} ({ch.msgtype}) has no header stamp; using the log "
            "(receive) time for it"
        )
    elif header:
        sec = dec.values.pop(rm.STAMP_FIELDS[0]).astype(np.int64)
        nsec = dec.values.pop(rm.STAMP_FIELDS[1]).astype(np.int64)
        stamps = sec * 1_000_000_000 + nsec
        if not stamps.any():
            ctx.warnings.append(
                f"header stamps of {role} topic {ch.topic!r} are all zero; using the log "
                "(receive) time for it"
            )
        else:
            times = stamps
            source = "header"
    return dec, np.ascontiguousarray(times, dtype=np.int64), source


def _f64(values: NDArray[Any]) -> NDArray[np.float64]:
    return np.ascontiguousarray(values, dtype=np.float64)


def build_sensor_log(scan: Scan, options: ReadOptions) -> SensorLog:
    """Choose, decode and time-stamp the baro, GPS and truth channels of a scan.

    Args:
        scan: The container reader's scan (with payloads of the wanted channels).
        options: Reading options.

    Returns:
        The sensor log (values as logged, not cleaned or sorted).

    Raises:
        ChannelError: No usable baro/GPS channel, an unknown topic, or a bad field option.
        CorruptLogError: The log is truncated before any baro/GPS message.
        DataError: A chosen channel has no decodable messages.
    """
    ctx = _Context(scan, options)
    by_info: dict[int, ScanChannel] = {}
    infos: list[ChannelInfo] = []
    for ch in scan.channels:
        info = ch.info()
        by_info[id(info)] = ch
        infos.append(info)
    reasons: list[str] = []

    baro_info = _choose(ctx, infos, "baro", reasons)
    gps_info = _choose(ctx, infos, "gps", reasons)
    if scan.engine:
        reasons.append(f"reader: {scan.engine}")
    baro_ch = by_info[id(baro_info)]
    gps_ch = by_info[id(gps_info)]
    if options.baro_field is not None:
        _check_value_field(ctx, baro_ch, options.baro_field, "baro", "--baro-field")
    if options.gps_field is not None:
        _check_value_field(ctx, gps_ch, options.gps_field, "gps", "--gps-field")

    # ---- baro
    if options.baro_field is not None:
        dec, baro_t, baro_src = _decode(ctx, baro_ch, [options.baro_field], "baro")
        baro = BaroSeries(t_ns=baro_t, alt_m=_f64(dec.values[options.baro_field]), pressure_pa=None)
    else:
        dec, baro_t, baro_src = _decode(ctx, baro_ch, ["fluid_pressure"], "baro")
        baro = BaroSeries(
            t_ns=baro_t,
            alt_m=np.full(baro_t.shape[0], np.nan),
            pressure_pa=_f64(dec.values["fluid_pressure"]),
        )

    # ---- gps
    navsat = rm.ros2_name(gps_ch.msgtype) == rm.NAV_SAT_FIX
    if navsat:
        fields = list(NAVSAT_FIELDS)
        if options.gps_field is not None and options.gps_field not in fields:
            fields.append(options.gps_field)
        dec, gps_t, gps_src = _decode(ctx, gps_ch, fields, "gps")
        v = dec.values
        cov_type = v["position_covariance_type"]
        alt_key = options.gps_field if options.gps_field is not None else "altitude"
        gps = GpsSeries(
            t_ns=gps_t,
            alt_m=_f64(v[alt_key]),
            var_m2=np.where(cov_type != 0, _f64(v["position_covariance.8"]), np.nan),
            lat_deg=_f64(v["latitude"]),
            lon_deg=_f64(v["longitude"]),
            fix_ok=np.ascontiguousarray(v["status.status"] >= 0, dtype=np.bool_),
        )
    else:
        assert options.gps_field is not None  # usable_gps guarantees it
        dec, gps_t, gps_src = _decode(ctx, gps_ch, [options.gps_field], "gps")
        k = gps_t.shape[0]
        gps = GpsSeries(
            t_ns=gps_t,
            alt_m=_f64(dec.values[options.gps_field]),
            var_m2=np.full(k, np.nan),
            lat_deg=np.full(k, np.nan),
            lon_deg=np.full(k, np.nan),
            fix_ok=np.ones(k, dtype=np.bool_),
        )

    # ---- truth (simulated logs)
    aux: dict[str, AuxSeries] = {}
    truths = [by_info[id(i)] for i in infos if i.role == "truth" and i.count > 0]
    truths = [
        c
        for c in truths
        if (c.raw is not None and len(c.raw) > 0) or (c.early is not None and c.early.count > 0)
    ]
    if truths:
        tch = max(truths, key=lambda c: c.count)
        try:
            tdec, truth_t, _src = _decode(ctx, tch, list(TRUTH_FIELDS), "truth")
        except DataError as exc:
            ctx.warnings.append(f"truth topic {TRUTH_TOPIC!r} ignored: {exc.detail}")
        else:
            for key, col in (
                ("h_true_m", "point.x"),
                ("a_true", "point.y"),
                ("b_true_m", "point.z"),
            ):
                aux[key] = AuxSeries(truth_t, _f64(tdec.values[col]), interpolate=True)

    if baro_src == gps_src:
        time_source = baro_src
    else:
        time_source = "mixed"
        ctx.warnings.append(
            f"baro times come from the {baro_src} clock and GPS times from the {gps_src} "
            "clock; check that they agree (or use --time-source log)"
        )
    counts = dict(scan.counts)
    counts["decode_errors"] = counts.get("decode_errors", 0) + ctx.errors
    counts["baro_messages"] = len(baro)
    counts["gps_messages"] = len(gps)
    source = SourceInfo(
        path=str(scan.path),
        format=scan.format,
        channels=infos,
        baro_channel=baro_info,
        gps_channel=gps_info,
        selection=reasons,
        time_source=time_source,
        time_is_utc=True,
        completeness=scan.completeness,
        counts=counts,
        warnings=ctx.warnings,
    )
    for w in ctx.warnings:  # the pipeline reports them; keep the library quiet
        logger.debug("%s: %s", scan.path, w)
    return SensorLog(baro=baro, gps=gps, source=source, aux=aux)


class ScanReader(LogReader):
    """Base of the ROS container readers: one scan, listed, chosen from and decoded.

    Subclasses implement :meth:`_read_scan` (the container walk, or the library engine);
    the channel listing, the channel choice and the decoding into a
    :class:`~zsb_replay.schema.SensorLog` are the same for every ROS container.

    Args:
        path: The log.
        options: Reading options.
    """

    def __init__(self, path: Path, options: ReadOptions) -> None:
        super().__init__(Path(path), options)
        self._scan: Scan | None = None
        self._listing: list[ChannelInfo] | None = None
        self._decode_early = True

    def channels(self) -> list[ChannelInfo]:
        """Every channel with its message count and log-time span."""
        if self._scan is not None:
            return self._scan.infos()
        if self._listing is None:
            self._listing = self._read_scan(collect=False).infos()
        return list(self._listing)

    def choose(self, role: str, reasons: list[str] | None = None) -> ChannelInfo:
        """The channel :meth:`read` uses for a role (same rule, same options)."""
        return choose_ros_channel(self.path, self.channels(), role, self.options, reasons)

    def read(self) -> SensorLog:
        """Read the chosen baro and GPS channels (and the simulator's truth).

        The walkers decode the usual channels as they walk (:class:`EarlyDecoder`); when
        that does not fit what the channel choice needs, the log is read again keeping the
        payloads.
        """
        try:
            if self._scan is None:
                self._scan = self._read_scan(collect=True)
            return build_sensor_log(self._scan, self.options)
        except NeedPayloadsError as exc:
            logger.debug("%s: reading again with the payloads (%s)", self.path, exc)
            self._decode_early = False
            self._scan = self._read_scan(collect=True)
            return build_sensor_log(self._scan, self.options)

    def _wanted(self) -> WantedChannels:
        """Which channels the scan keeps (and whether it may decode them early)."""
        return wanted_channel(self.options, decode_early=self._decode_early)

    def _read_scan(self, collect: bool) -> Scan:  # pragma: no cover - abstract
        """Scan the log: channel spans, and the wanted payloads when ``collect``."""
        raise NotImplementedError
