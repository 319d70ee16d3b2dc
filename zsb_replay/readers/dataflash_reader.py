"""ArduPilot DataFlash (``.bin``) reader: pymavlink's index, numpy decoding.

One file on purpose: one format's reader (pymavlink's index, the formats, the column
decoding and the channel choice), read top to bottom.

pymavlink's :class:`~pymavlink.DFReader.DFReader_binary` builds, with its compiled
indexer, the byte offset of every message per message type and parses the ``FMT``
messages. Decoding message by message through it costs tens of microseconds each, so
this reader takes only the index and the formats from it and decodes the few columns it
needs straight from the file bytes with numpy (one gather per column). pymavlink's
own clock set-up is skipped (it may walk the whole log), and its console chatter is
captured.

Channels and what is read from them
-----------------------------------
Every message type is a channel named by its type (``GPA``, ``UBX3``). Baro and GPS
types that carry an instance field (``I`` in newer logs, or the field FMTU marks as the
instance) are listed per instance: ``BARO[0]``, ``BARO[1]``, ``GPS[0]``; older logs
have ``BARO`` and ``BAR2`` (the second barometer), ``GPS`` and ``GPS2``.
``--baro-topic BARO`` means the first instance.

* Baro: ``BARO`` (first instance), else ``BAR2``/``BAR3``: ``Alt`` (m, relative to the
  ground at calibration, so ``BaroSeries.relative`` is True) and ``Press`` (Pa).
* GPS: ``GPS`` (first instance), else ``GPS2``: ``Alt`` (m MSL), ``Lat``/``Lng`` (deg),
  ``Status >= 3`` is a 3D fix (anything less is returned with ``fix_ok`` False). The
  vertical 1-sigma comes from ``GPA.VAcc`` where the log has GPA messages for that
  receiver, else ``UBX3.vAcc``, else NaN (the configured default then applies); an
  accuracy message is matched to the nearest GPS message of the same receiver within half
  a GPS period (at most :data:`MAX_MATCH_S`).
* Time: ``TimeUS`` (us of boot time), or in old logs ``TimeMS`` (ms of boot time); old
  ``GPS`` messages carry the boot time in ``T`` (their ``TimeMS`` is the GPS time of week).
  GPS week and milliseconds (``GWk``/``GMS``, or ``Week``/``TimeMS`` in old logs) give UTC
  (GPS epoch 1980-01-06 minus the leap seconds in force on the log's date); when there are
  3D fixes with a week, every series is shifted to UTC by the median offset.
"""

# Heavy libraries (pymavlink) are imported where a log is read, so --help stays fast.

from __future__ import annotations

import contextlib
import logging
import re
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ChannelError, CorruptLogError, LogError
from ..safety import captured_output, noise_warning
from ..schema import F64, I64, BaroSeries, ChannelInfo, GpsSeries, SensorLog, SourceInfo
from .base import LogReader, ReadOptions, choose_channel, register_reader

__all__ = ["DF_MAGIC", "DataflashReader", "gps_to_utc_ns", "leap_seconds_at_gps_ns"]

logger = logging.getLogger(__name__)

#: Every DataFlash message starts with these two bytes; a log starts with an FMT (0x80).
DF_MAGIC = b"\xa3\x95"
FMT_TYPE = 0x80

#: Format characters -> (numpy dtype, multiplier pymavlink applies).
_NP_TYPES: dict[str, tuple[str, float | None]] = {
    "b": ("i1", None),
    "B": ("u1", None),
    "M": ("u1", None),
    "h": ("<i2", None),
    "H": ("<u2", None),
    "i": ("<i4", None),
    "I": ("<u4", None),
    "q": ("<i8", None),
    "Q": ("<u8", None),
    "f": ("<f4", None),
    "d": ("<f8", None),
    "g": ("<f2", None),
    "n": ("S4", None),
    "N": ("S16", None),
    "Z": ("S64", None),
    "a": ("S64", None),  # int16[32], kept as bytes
    "c": ("<i2", 0.01),
    "C": ("<u2", 0.01),
    "e": ("<i4", 0.01),
    "E": ("<u4", 0.01),
    "L": ("<i4", 1e-7),
}

BARO_TYPES = ("BARO", "BAR2", "BAR3")
GPS_TYPES = ("GPS", "GPS2")
#: A GPS Status of at least this is a 3D fix.
FIX_3D = 3
#: Largest time distance (s) at which an accuracy message is matched to a GPS message.
MAX_MATCH_S = 0.25

_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
_UNIX_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_GPS_EPOCH_UNIX_NS = int((_GPS_EPOCH - _UNIX_EPOCH).total_seconds()) * 1_000_000_000
_WEEK_NS = 7 * 86400 * 1_000_000_000

#: UTC date from which GPS time is ahead of UTC by the given number of seconds.
LEAP_SECONDS: tuple[tuple[datetime, int], ...] = tuple(
    (datetime(y, m, 1, tzinfo=UTC), n)
    for (y, m, n) in (
        (1981, 7, 1),
        (1982, 7, 2),
        (1983, 7, 3),
        (1985, 7, 4),
        (1988, 1, 5),
        (1990, 1, 6),
        (1991, 1, 7),
        (1992, 7, 8),
        (1993, 7, 9),
        (1994, 7, 10),
        (1996, 1, 11),
        (1997, 7, 12),
        (1999, 1, 13),
        (2006, 1, 14),
        (2009, 1, 15),
        (2012, 7, 16),
        (2015, 7, 17),
        (2017, 1, 18),
    )
)
# The same steps in GPS nanoseconds since the GPS epoch (the instant after the step).
_LEAP_GPS_NS = np.array(
    [(int((d - _GPS_EPOCH).total_seconds()) + n) * 1_000_000_000 for d, n in LEAP_SECONDS],
    dtype=np.int64,
)
_LEAP_COUNT = np.array([0] + [n for _, n in LEAP_SECONDS], dtype=np.int64)


def leap_seconds_at_gps_ns(gps_ns: I64) -> I64:
    """GPS - UTC (s) in force at GPS times given as ns since the GPS epoch."""
    return _LEAP_COUNT[np.searchsorted(_LEAP_GPS_NS, gps_ns, side="right")]


def gps_to_utc_ns(week: I64, ms_of_week: I64) -> I64:
    """UTC epoch nanoseconds of GPS week and milliseconds of week.

    Args:
        week: GPS week number (full, not modulo 1024).
        ms_of_week: Milliseconds into the week.

    Returns:
        Nanoseconds since 1970-01-01 UTC (leap seconds removed).
    """
    gps_ns = week.astype(np.int64) * _WEEK_NS + ms_of_week.astype(np.int64) * 1_000_000
    return _GPS_EPOCH_UNIX_NS + gps_ns - leap_seconds_at_gps_ns(gps_ns) * 1_000_000_000


@dataclass
class _Format:
    type_id: int
    name: str
    length: int
    chars: str
    columns: list[str]
    offsets: I64
    instance_field: str | None = None
    col_offset: dict[str, int] = field(default_factory=dict)
    body_len: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        pos = 0
        for char, col in zip(self.chars, self.columns, strict=False):
            self.col_offset[col] = pos
            pos += np.dtype(_NP_TYPES[char][0]).itemsize
        self.body_len = pos

    def char_of(self, col: str) -> str:
        return self.chars[self.columns.index(col)]


@dataclass
class _Index:
    size: int
    formats: dict[str, _Format]
    covered_bytes: int
    truncated_at: int | None
    chatter: list[str]


def _open_index(path: Path) -> _Index:
    """Index the log with pymavlink (offsets per type, formats), without its clock.

    Raises:
        CorruptLogError: pymavlink cannot index the file or it has no FMT messages.
        LogError: The file cannot be read.
    """
    from pymavlink import DFReader

    class _NoClockReader(DFReader.DFReader_binary):  # type: ignore[misc]
        def init_clock(self) -> None:
            self.clock = None

    try:
        with captured_output() as chatter:
            reader = _NoClockReader(str(path))
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
    except Exception as exc:  # pymavlink raises bare Exceptions for bad formats
        raise CorruptLogError(
            path, f"pymavlink cannot index the DataFlash log ({type(exc).__name__}: {exc})"
        ) from None
    try:
        size = int(reader.data_len)
        formats: dict[str, _Format] = {}
        covered = 0
        truncated_at: int | None = None
        for type_id, fmt in reader.formats.items():
            if not isinstance(type_id, int) or not 0 <= type_id < 256:
                continue
            offs = np.asarray(reader.offsets[type_id], dtype=np.int64)
            length = int(fmt.len)
            if offs.size:
                whole = offs + length <= size
                if not np.all(whole):
                    truncated_at = int(offs[~whole].min())
                offs = offs[whole]
            if offs.size:
                covered += int(offs.size) * length
            chars = "".join(str(c) for c in fmt.format)
            if any(c not in _NP_TYPES for c in chars):
                logger.debug("%s: %s has an unknown format character", path, fmt.name)
                continue
            entry = _Format(
                type_id=type_id,
                name=str(fmt.name),
                length=length,
                chars=chars,
                columns=list(fmt.columns),
                offsets=offs,
                instance_field=fmt.instance_field,
            )
            if entry.body_len != length - 3:
                raise CorruptLogError(
                    path,
                    f"FMT of {entry.name} declares {length} bytes but its fields "
                    f"{chars!r} take {entry.body_len + 3}; the log is damaged",
                )
            formats[entry.name] = entry
    finally:
        with contextlib.suppress(Exception):
            reader.close()
    if not any(f.offsets.size for n, f in formats.items() if n != "FMT"):
        raise CorruptLogError(path, "no DataFlash messages after the FMT definitions")
    return _Index(
        size=size,
        formats=formats,
        covered_bytes=covered,
        truncated_at=truncated_at,
        chatter=chatter,
    )


class _Decoder:
    """Column gathers from the file bytes (a read-only numpy memmap)."""

    def __init__(self, path: Path) -> None:
        try:
            self.buf = np.memmap(path, dtype=np.uint8, mode="r")
        except (OSError, ValueError) as exc:
            raise LogError(path, f"cannot map the file: {exc}") from None

    def raw(self, fmt: _Format, col: str, rows: I64 | None = None) -> np.ndarray[Any, Any]:
        char = fmt.char_of(col)
        dtype = np.dtype(_NP_TYPES[char][0])
        offs = fmt.offsets if rows is None else fmt.offsets[rows]
        start = offs + 3 + fmt.col_offset[col]
        idx = start[:, None] + np.arange(dtype.itemsize, dtype=np.int64)[None, :]
        gathered = np.ascontiguousarray(self.buf[idx])
        return gathered.view(dtype).reshape(offs.shape[0])

    def num(self, fmt: _Format, col: str, rows: I64 | None = None) -> F64:
        """A numeric column as float64 with pymavlink's multiplier applied."""
        char = fmt.char_of(col)
        values = self.raw(fmt, col, rows).astype(np.float64)
        mult = _NP_TYPES[char][1]
        if mult is not None:
            values = values / round(1.0 / mult)
        return values

    def int64(self, fmt: _Format, col: str, rows: I64 | None = None) -> I64:
        return self.raw(fmt, col, rows).astype(np.int64)


def _instance_col(fmt: _Format) -> str | None:
    if "I" in fmt.columns:
        return "I"
    if fmt.instance_field is not None and fmt.instance_field in fmt.columns:
        return fmt.instance_field
    if "Instance" in fmt.columns:
        return "Instance"
    return None


def _boot_time_col(fmt: _Format) -> tuple[str, int] | None:
    """The boot-time column of a type and its unit in ns, or None."""
    if "TimeUS" in fmt.columns:
        return "TimeUS", 1000
    if fmt.name in GPS_TYPES and "T" in fmt.columns:
        return "T", 1_000_000
    if fmt.name in GPS_TYPES and "Week" in fmt.columns:
        return None  # old GPS without T: TimeMS is GPS time of week, not boot time
    if "TimeMS" in fmt.columns:
        return "TimeMS", 1_000_000
    return None


def _role(fmt: _Format) -> str | None:
    if fmt.name in BARO_TYPES and "Alt" in fmt.columns:
        return "baro"
    if fmt.name in GPS_TYPES and "Alt" in fmt.columns and "Status" in fmt.columns:
        return "gps"
    return None


_TOPIC_RE = re.compile(r"^(?P<name>[A-Za-z0-9_]+)(\[(?P<inst>\d+)\])?$")


@dataclass
class _Chan:
    info: ChannelInfo
    fmt: _Format
    instance: int | None
    rows: I64 | None


@register_reader
class DataflashReader(LogReader):
    """ArduPilot DataFlash binary logs (``.bin``); see the module documentation."""

    format = "dataflash"
    suffixes = (".bin",)

    def __init__(self, path: Path, options: ReadOptions) -> None:
        super().__init__(path, options)
        self._index: _Index | None = None
        self._decoder: _Decoder | None = None
        self._chans: list[_Chan] | None = None
        self._shift_ns: int | None = None

    @classmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """A DataFlash log starts with 0xA3 0x95 and the FMT message type 0x80."""
        return len(head) >= 3 and head[:2] == DF_MAGIC and head[2] == FMT_TYPE

    def _get_index(self) -> tuple[_Index, _Decoder]:
        if self._index is None or self._decoder is None:
            self._index = _open_index(self.path)
            self._decoder = _Decoder(self.path)
        return self._index, self._decoder

    def _all_chans(self) -> list[_Chan]:
        if self._chans is not None:
            return self._chans
        index, dec = self._get_index()
        out: list[_Chan] = []
        for name in sorted(index.formats):
            fmt = index.formats[name]
            if not fmt.offsets.size:
                continue
            role = _role(fmt)
            tcol = _boot_time_col(fmt)
            inst_col = _instance_col(fmt) if role is not None else None
            groups: list[tuple[int | None, I64 | None]] = [(None, None)]
            if inst_col is not None:
                inst = dec.int64(fmt, inst_col)
                groups = [
                    (int(i), np.flatnonzero(inst == i).astype(np.int64)) for i in np.unique(inst)
                ]
            for instance, rows in groups:
                n = int(fmt.offsets.size if rows is None else rows.size)
                t0: int | None = None
                t1: int | None = None
                interval: int | None = None
                if tcol is not None:
                    t = dec.int64(fmt, tcol[0], rows) * tcol[1]
                    t0, t1 = int(t[0]), int(t[-1])
                    if n >= 2:
                        interval = int(np.median(np.diff(t)))
                topic = name if instance is None else f"{name}[{instance}]"
                info = ChannelInfo(
                    topic=topic,
                    msgtype=name,
                    encoding="dataflash",
                    count=n,
                    t_start_ns=t0,
                    t_end_ns=t1,
                    role=role if tcol is not None else None,
                    interval_ns=interval,
                )
                out.append(_Chan(info=info, fmt=fmt, instance=instance, rows=rows))
        self._chans = out
        return out

    def channels(self) -> list[ChannelInfo]:
        """Every message type (baro/GPS types per instance) with count, span and role.

        The spans are on the clock :meth:`read` returns: UTC when the GPS gives it, else
        boot time.

        Raises:
            CorruptLogError: The file cannot be indexed as a DataFlash log.
        """
        if self._shift_ns is None:
            self._shift_ns = 0
            try:
                gps_c = self._choose("gps", self.options.gps_topic, self.options.gps_field, [])
                g_t = self._times_ns(gps_c)
            except ChannelError:
                gps_c = None
            if gps_c is not None:
                _, dec = self._get_index()
                fix_ok = (
                    dec.int64(gps_c.fmt, "Status", gps_c.rows) >= FIX_3D
                    if "Status" in gps_c.fmt.columns
                    else np.ones(g_t.shape[0], dtype=bool)
                )
                found = self._utc_offset(gps_c, g_t, fix_ok)
                self._shift_ns = 0 if found is None else found[0]
        return _shift_channels([c.info for c in self._all_chans()], self._shift_ns)

    def _utc_offset(
        self, gps_c: _Chan, g_t: I64, fix_ok: np.ndarray[Any, Any]
    ) -> tuple[int, str] | None:
        """Median UTC - boot offset (ns) over 3D fixes with a GPS week, and how it was got."""
        _, dec = self._get_index()
        g_fmt, g_rows = gps_c.fmt, gps_c.rows
        week_col, ms_col = ("GWk", "GMS") if "GWk" in g_fmt.columns else ("Week", "TimeMS")
        if week_col not in g_fmt.columns or ms_col not in g_fmt.columns:
            return None
        week = dec.int64(g_fmt, week_col, g_rows)
        ms = dec.int64(g_fmt, ms_col, g_rows)
        valid = fix_ok & (week > 0)
        if not np.any(valid):
            return None
        utc = gps_to_utc_ns(week[valid], ms[valid])
        diff = utc - g_t[valid]
        shift_ns = _median_int(diff)
        spread_ms = float(np.median(np.abs(diff - shift_ns))) * 1e-6
        first_gps_ns = week[valid][:1] * _WEEK_NS + ms[valid][:1] * 1_000_000
        leap = int(leap_seconds_at_gps_ns(first_gps_ns)[0])
        note = (
            f"the median offset of the GPS clock ({week_col}/{ms_col}, {leap} leap seconds) "
            f"over {int(np.count_nonzero(valid))} 3D fixes (median deviation {spread_ms:.1f} ms)"
        )
        return shift_ns, note

    def choose(self, role: str, reasons: list[str] | None = None) -> ChannelInfo:
        """The channel :meth:`read` uses for a role (``baro`` or ``gps``), as in the options.

        This reader's automatic choice is by message type (see the module documentation),
        not :func:`~zsb_replay.readers.base.choose_channel`'s "most messages"; callers
        that show the choice (``zsb-replay inspect``) should ask here.

        Raises:
            ChannelError: No channel for the role, or a named one that is unusable.
        """
        requested, field_name = self.requested(role)
        return self._choose(
            role, requested, field_name, reasons if reasons is not None else []
        ).info

    def _choose(
        self, role: str, requested: str | None, field_name: str | None, reasons: list[str]
    ) -> _Chan:
        chans = self._all_chans()
        infos = [c.info for c in chans]
        by_topic = {c.info.topic: c for c in chans}
        if requested is not None:
            if requested not in by_topic:
                # "BARO" when the log has BARO[0], BARO[1]: the first instance.
                match = _TOPIC_RE.match(requested)
                if match and match.group("inst") is None:
                    inst = sorted(
                        (c.instance, c.info.topic)
                        for c in chans
                        if c.info.msgtype == requested and c.instance is not None
                    )
                    if inst:
                        requested = inst[0][1]

            def usable(info: ChannelInfo) -> bool:
                fmt = by_topic[info.topic].fmt
                if _boot_time_col(fmt) is None:
                    return False
                if field_name is not None:
                    return field_name in fmt.columns
                return info.role == role

            info = choose_channel(self.path, infos, role, requested, usable=usable, reasons=reasons)
            return by_topic[info.topic]
        order = BARO_TYPES if role == "baro" else GPS_TYPES
        flag = "--baro-topic" if role == "baro" else "--gps-topic"
        for name in order:
            cands = sorted(
                (c for c in chans if c.info.msgtype == name and c.info.role == role),
                key=lambda c: (c.instance if c.instance is not None else -1, c.info.topic),
            )
            if cands:
                chosen = cands[0]
                others = [c.info.topic for c in chans if c.info.role == role and c is not chosen]
                text = f"{role}: {chosen.info.topic} ({name}), the first {role}"
                if others:
                    text += f"; also {', '.join(others)}: override with {flag}"
                reasons.append(text)
                return chosen
        info = choose_channel(self.path, infos, role, None, reasons=reasons)
        return by_topic[info.topic]

    def _times_ns(self, chan: _Chan) -> I64:
        tcol = _boot_time_col(chan.fmt)
        if tcol is None:
            raise ChannelError(
                self.path,
                f"{chan.info.topic} messages carry no boot time (TimeUS, TimeMS or T); "
                "they cannot be put on the baro's clock",
            )
        _, dec = self._get_index()
        return dec.int64(chan.fmt, tcol[0], chan.rows) * tcol[1]

    def read(self) -> SensorLog:
        """Read the chosen baro and GPS channels column-wise.

        Raises:
            CorruptLogError: The file cannot be indexed.
            ChannelError: No baro or GPS channel (the message lists the channels there
                are), or a named one that is unusable.
        """
        index, dec = self._get_index()
        opts = self.options
        reasons: list[str] = []
        warnings: list[str] = []
        counts: dict[str, int] = {}
        baro_c = self._choose("baro", opts.baro_topic, opts.baro_field, reasons)
        gps_c = self._choose("gps", opts.gps_topic, opts.gps_field, reasons)

        # --- baro
        b_t = self._times_ns(baro_c)
        b_col = opts.baro_field or "Alt"
        b_alt = dec.num(baro_c.fmt, b_col, baro_c.rows)
        b_p = dec.num(baro_c.fmt, "Press", baro_c.rows) if "Press" in baro_c.fmt.columns else None
        reasons.append(
            f"baro altitude: {baro_c.info.topic}.{b_col} (m, relative to the ground at "
            "calibration)" + (", pressure from Press (Pa)" if b_p is not None else "")
        )
        baro = BaroSeries(t_ns=b_t, alt_m=b_alt, pressure_pa=b_p, relative=True)

        # --- GPS
        g_fmt, g_rows = gps_c.fmt, gps_c.rows
        g_t = self._times_ns(gps_c)
        n = g_t.shape[0]
        g_col = opts.gps_field or "Alt"
        g_alt = dec.num(g_fmt, g_col, g_rows)
        nan = np.full(n, np.nan)
        lat = dec.num(g_fmt, "Lat", g_rows) if "Lat" in g_fmt.columns else nan
        lon = dec.num(g_fmt, "Lng", g_rows) if "Lng" in g_fmt.columns else nan
        if "Status" in g_fmt.columns:
            fix_ok = dec.int64(g_fmt, "Status", g_rows) >= FIX_3D
        else:
            fix_ok = np.ones(n, dtype=bool)
        var, acc_note = self._vertical_variance(gps_c, g_t)
        reasons.append(
            f"GPS altitude: {gps_c.info.topic}.{g_col} (m); Status < 3 is no fix; "
            f"vertical accuracy {acc_note}"
        )
        gps = GpsSeries(
            t_ns=g_t,
            alt_m=g_alt,
            var_m2=var,
            lat_deg=lat,
            lon_deg=lon,
            fix_ok=fix_ok,
        )

        # --- UTC
        found = self._utc_offset(gps_c, g_t, fix_ok)
        shift_ns = 0
        time_is_utc = found is not None
        if found is not None:
            shift_ns, note = found
            reasons.append(f"time: boot time shifted to UTC by {note}")
        self._shift_ns = shift_ns
        if not time_is_utc:
            reasons.append("time: boot time (no 3D fix with a GPS week in the log)")
        if shift_ns:
            baro = replace(baro, t_ns=baro.t_ns + shift_ns)
            gps = replace(gps, t_ns=gps.t_ns + shift_ns)

        # --- damage
        completeness = min(1.0, index.covered_bytes / index.size) if index.size else 0.0
        if index.truncated_at is not None:
            counts["truncated_bytes"] = index.size - index.truncated_at
            warnings.append(
                f"the file ends inside a message at byte {index.truncated_at} of {index.size} "
                "(truncated?); read everything before it"
            )
        skipped = index.size - index.covered_bytes - counts.get("truncated_bytes", 0)
        if skipped > 0:
            counts["skipped_bytes"] = skipped
            warnings.append(f"{skipped} byte(s) are not DataFlash messages and were skipped")
        if index.chatter:
            counts["library_messages"] = len(index.chatter)
            warnings.append(noise_warning("pymavlink", index.chatter))

        source = SourceInfo(
            path=str(self.path),
            format=self.format,
            channels=self.channels(),
            baro_channel=_shift_channels([baro_c.info], shift_ns)[0],
            gps_channel=_shift_channels([gps_c.info], shift_ns)[0],
            selection=reasons,
            time_source="file",
            time_is_utc=time_is_utc,
            completeness=completeness,
            counts=counts,
            warnings=warnings,
        )
        return SensorLog(baro=baro, gps=gps, source=source)

    def _vertical_variance(self, gps_c: _Chan, g_t: I64) -> tuple[F64, str]:
        """Per GPS message, VAcc^2 from the nearest GPA (else UBX3) message, or NaN."""
        index, dec = self._get_index()
        n = g_t.shape[0]
        if gps_c.instance is not None:
            receiver = gps_c.instance
        elif gps_c.info.msgtype in GPS_TYPES:
            receiver = GPS_TYPES.index(gps_c.info.msgtype)  # GPS -> 0, GPS2 -> 1
        else:
            receiver = 0
        for name, col in (("GPA", "VAcc"), ("UBX3", "vAcc")):
            fmt = index.formats.get(name)
            if fmt is None or col not in fmt.columns or not fmt.offsets.size:
                continue
            tcol = _boot_time_col(fmt)
            if tcol is None:
                continue
            inst_col = _instance_col(fmt)
            rows: I64 | None = None
            if inst_col is not None:
                rows = np.flatnonzero(dec.int64(fmt, inst_col) == receiver).astype(np.int64)
                if not rows.size:
                    continue
            a_t = dec.int64(fmt, tcol[0], rows) * tcol[1]
            acc = dec.num(fmt, col, rows)
            matched, tol_s = _match_nearest(g_t, a_t)
            ok = matched >= 0
            var = np.full(n, np.nan)
            var[ok] = acc[matched[ok]] ** 2
            k = int(np.count_nonzero(ok))
            note = (
                f"{name}.{col}^2 matched to {k} of {n} GPS messages (nearest within "
                f"{tol_s * 1e3:.0f} ms)"
            )
            return var, note
        return np.full(n, np.nan), "not logged (no GPA.VAcc or UBX3.vAcc): configured default"


def _match_nearest(t: I64, ref_t: I64) -> tuple[I64, float]:
    """Index of the nearest ``ref_t`` to each ``t`` within a tolerance, or -1.

    The tolerance is half the median spacing of ``t``, capped to [1 ms, MAX_MATCH_S].
    """
    order = np.argsort(ref_t, kind="stable")
    rs = ref_t[order]
    spacing_s = 2 * MAX_MATCH_S
    if t.shape[0] > 1:
        spacing_s = float(np.median(np.abs(np.diff(t)))) * 1e-9
    tol_s = min(MAX_MATCH_S, max(1e-3, 0.5 * spacing_s))
    tol_ns = round(tol_s * 1e9)
    pos = np.searchsorted(rs, t)
    left = np.clip(pos - 1, 0, rs.shape[0] - 1)
    right = np.clip(pos, 0, rs.shape[0] - 1)
    d_left = np.abs(t - rs[left])
    d_right = np.abs(rs[right] - t)
    best = np.where(d_right < d_left, right, left)
    dist = np.minimum(d_left, d_right)
    out = np.where(dist <= tol_ns, order[best], -1).astype(np.int64)
    return out, tol_s


def _median_int(values: I64) -> int:
    """Exact median of int64 values (np.median goes through float64: 256 ns steps at 1e18)."""
    s = np.sort(values)
    k = s.shape[0]
    lo, hi = int(s[(k - 1) // 2]), int(s[k // 2])
    return lo + (hi - lo) // 2


def _shift_channels(channels: list[ChannelInfo], shift_ns: int) -> list[ChannelInfo]:
    """The channels with their time spans moved by ``shift_ns``."""
    if not shift_ns:
        return list(channels)
    return [
        replace(
            c,
            t_start_ns=None if c.t_start_ns is None else c.t_start_ns + shift_ns,
            t_end_ns=None if c.t_end_ns is None else c.t_end_ns + shift_ns,
        )
        for c in channels
    ]
