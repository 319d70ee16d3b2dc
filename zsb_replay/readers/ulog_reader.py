"""PX4 ULog (``.ulg``) reader, through pyulog.

One file on purpose: one format's reader, its channel choice and its decoding (listed
below), read top to bottom.

Channels and what is read from them
-----------------------------------
Every ULog topic instance is a channel named ``<message>`` for multi-instance 0 and
``<message>.<N>`` for instance N (``sensor_baro``, ``sensor_baro.1``); ``--baro-topic``
also accepts ``<message>.0`` and ``<message>_<N>`` (pyulog's CSV naming) for the same
channel.

* Baro (automatic choice, in this order): ``vehicle_air_data`` (``baro_alt_meter`` as the
  altitude, ``baro_pressure_pa`` carried beside it), the old ``sensor_combined``
  (``baro_alt_meter``, timed by ``baro_timestamp_relative``), ``sensor_baro``
  (``pressure`` only: older PX4 logged it in hPa, newer in Pa; the unit is detected from
  the values, converted to Pa and said in ``SourceInfo.selection``; the ISA altitude is
  computed downstream). Within a message the instance with the most samples wins.
* GPS: ``vehicle_gps_position``, else ``sensor_gps``; both field generations (``alt`` int32
  mm, ``lat``/``lon`` int32 1e-7 deg; ``altitude_msl_m``, ``latitude_deg``,
  ``longitude_deg``); ``epv`` (m, 1-sigma) gives the vertical variance ``epv**2``;
  ``fix_type < 3`` marks the message as no (3D) fix.
* Aux: PX4's own baro bias ``estimator_baro_bias`` (``bias``, ``bias_var``) as
  ``b_px4_m`` and ``b_var_px4_m2`` (held between samples). PX4 defines the bias as
  ``baro - height`` like ours (``z_baro - h0 = (1 + a)(H - h0) + b``, so ``b = z_baro - H``
  for ``a = 0``), but on the EKF's height datum. Older EKF2 (v1.15 and before:
  ``fuseBias(baro - (-pos_z))``) uses the local height above the EKF origin, so its bias
  contains the origin's altitude ``vehicle_local_position.ref_alt`` (the SITL sample:
  bias 488.05 m, ref_alt 487.96 m); newer EKF2 (``fuseBias(baro - gpos.altitude())``)
  uses the AMSL altitude, our datum. The reader subtracts ``ref_alt`` when that brings
  the bias closer to the log's median baro-minus-GPS difference, keeps it otherwise, and
  says which in ``SourceInfo.selection``. The sign is the same in both: no sign change.

Time
----
ULog timestamps are microseconds of boot time. With ``time_source = "header"`` each
sample's ``timestamp_sample`` (the sensor's sampling time) is used where the message has
a non-zero one, else ``timestamp`` (the publication time); ``"log"`` always uses
``timestamp``. When the GPS messages carry ``time_utc_usec`` (> 0) on 3D fixes, every
series is shifted to UTC by the median of ``time_utc_usec - t`` over those fixes
(``SourceInfo.time_is_utc``); otherwise the times stay boot time.

Damage
------
A light scan of the message stream (3-byte headers only) lists the channels, finds
where a truncated file ends and how much of it is usable (``SourceInfo.completeness``);
pyulog then decodes only the topics needed (``message_name_filter_list``). A file cut
inside the definitions, a bad header or an incompatible ULog flag is a
:class:`~zsb_replay.errors.CorruptLogError`; a file cut in the data section or with
corrupt messages is read up to / around the damage with a warning.
"""

# Heavy libraries (pyulog) are imported where a log is read, so --help stays fast.

from __future__ import annotations

import logging
import mmap
import os
import struct
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ChannelError, CorruptLogError, LogError
from ..isa import isa_altitude_m
from ..safety import captured_output, noise_warning
from ..schema import (
    F64,
    I64,
    AuxSeries,
    BaroSeries,
    ChannelInfo,
    GpsSeries,
    SensorLog,
    SourceInfo,
)
from .base import LogReader, ReadOptions, choose_channel, register_reader

__all__ = ["ULOG_MAGIC", "UlogReader"]

logger = logging.getLogger(__name__)

#: The first seven bytes of every ULog file.
ULOG_MAGIC = b"ULog\x01\x12\x35"
_SYNC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"

_BASIC_SIZES = {
    "int8_t": 1,
    "uint8_t": 1,
    "int16_t": 2,
    "uint16_t": 2,
    "int32_t": 4,
    "uint32_t": 4,
    "int64_t": 8,
    "uint64_t": 8,
    "float": 4,
    "double": 8,
    "bool": 1,
    "char": 1,
}
_KNOWN_TYPES = frozenset(b"FDIMPQARSOLCB")

#: The largest timestamp (us) an int64 holds; a data message's uint64 time above it is a
#: damaged one (2^63 us is 292,000 years).
_MAX_T_US = (1 << 63) - 1

#: Automatic choice order of baro and GPS messages (earlier wins).
BARO_MESSAGES = ("vehicle_air_data", "sensor_combined", "sensor_baro")
GPS_MESSAGES = ("vehicle_gps_position", "sensor_gps")
BIAS_MESSAGE = "estimator_baro_bias"

#: Largest pressure value (median) taken as hPa in ``sensor_baro.pressure``; 1200 hPa is
#: above any surface pressure and 1200 Pa is 29 km up, beyond a UAV's reach.
HPA_MAX = 1200.0

#: PX4's marker for an invalid relative timestamp (``RELATIVE_TIMESTAMP_INVALID``).
_REL_TS_INVALID = 2147483647

#: A GPS fix_type of at least this is a 3D fix.
FIX_3D = 3


@dataclass
class _Topic:
    name: str
    multi_id: int
    msg_id: int
    count: int = 0
    t_first_us: int | None = None
    t_last_us: int | None = None
    # Every message's time while the file is walked (8 bytes each), then only the median
    # interval between them (ns), the channel's steady rate.
    times_us: array[int] = field(default_factory=lambda: array("q"))
    interval_ns: int | None = None


@dataclass
class _Scan:
    """What the header-only walk over the file found."""

    size: int
    formats: dict[str, list[tuple[str, int, str]]] = field(default_factory=dict)
    topics: list[_Topic] = field(default_factory=list)
    usable_bytes: int = 0
    truncated_at: int | None = None
    corrupt_regions: int = 0
    skipped_bytes: int = 0
    in_data_section: bool = False


def _parse_format(payload: bytes) -> tuple[str, list[tuple[str, int, str]]]:
    text = payload.decode("ascii", errors="replace")
    name, _, body = text.partition(":")
    fields: list[tuple[str, int, str]] = []
    for raw in body.split(";"):
        part = raw.strip()
        if not part:
            continue
        type_str, _, fname = part.partition(" ")
        size = 0
        if "[" in type_str:
            base, _, rest = type_str.partition("[")
            size = int(rest.rstrip("]"))
            type_str = base
        fields.append((type_str, size, fname.strip()))
    return name, fields


def _type_size(
    type_name: str, formats: Mapping[str, list[tuple[str, int, str]]], depth: int = 0
) -> int:
    if type_name in _BASIC_SIZES:
        return _BASIC_SIZES[type_name]
    if depth > 16 or type_name not in formats:
        raise KeyError(type_name)
    return sum(_type_size(t, formats, depth + 1) * max(n, 1) for t, n, _ in formats[type_name])


def _timestamp_offset(name: str, formats: Mapping[str, list[tuple[str, int, str]]]) -> int:
    offset = 0
    for t, n, fname in formats[name]:
        if fname == "timestamp":
            return offset
        offset += _type_size(t, formats) * max(n, 1)
    raise KeyError("timestamp")


def _median_interval_ns(times_us: array[int]) -> int | None:
    """The median interval between consecutive messages (ns), or None below two."""
    if len(times_us) < 2:
        return None
    steps_us = np.diff(np.frombuffer(times_us, dtype=np.int64)).astype(np.float64)
    return int(np.median(steps_us)) * 1000


def _scan_ulog(path: Path) -> _Scan:
    """Walk the ULog message headers: topics, counts, time spans, truncation.

    Raises:
        CorruptLogError: Bad magic or a header shorter than 16 bytes.
        LogError: The file cannot be read.
    """
    try:
        with path.open("rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size < 16:
                raise CorruptLogError(path, "not a valid ULog file (bad or short header)")
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                return _walk(path, buf, size)
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None


def _walk(path: Path, buf: mmap.mmap, n: int) -> _Scan:
    if buf[: len(ULOG_MAGIC)] != ULOG_MAGIC:
        raise CorruptLogError(path, "not a valid ULog file (bad or short header)")
    scan = _Scan(size=n)
    unpack_hb = struct.Struct("<HB").unpack_from
    unpack_h = struct.Struct("<H").unpack_from
    unpack_q = struct.Struct("<Q").unpack_from
    subs: dict[int, tuple[_Topic, int]] = {}
    append_offsets: list[int] = []
    pos = 16
    while pos + 3 <= n:
        if append_offsets and pos >= append_offsets[0]:
            pos = append_offsets.pop(0)
            continue
        size, mtype = unpack_hb(buf, pos)
        end = pos + 3 + size
        if mtype not in _KNOWN_TYPES or size == 0:
            # Corrupt bytes: resynchronise on the next sync marker, as pyulog does.
            nxt = buf.find(_SYNC, pos + 1)
            scan.corrupt_regions += 1
            if nxt < 0:
                scan.skipped_bytes += n - pos
                pos = n
                break
            scan.skipped_bytes += nxt + len(_SYNC) - pos
            pos = nxt + len(_SYNC)
            continue
        if end > n:
            scan.truncated_at = pos
            break
        if mtype == 0x44:  # 'D'
            (msg_id,) = unpack_h(buf, pos + 3)
            sub = subs.get(msg_id)
            if sub is not None:
                topic, t_off = sub
                if t_off >= 0 and pos + 5 + t_off + 8 <= end:
                    (t_us,) = unpack_q(buf, pos + 5 + t_off)
                    if t_us <= _MAX_T_US:  # beyond int64: damaged, left out of the rates
                        if topic.t_first_us is None:
                            topic.t_first_us = t_us
                        topic.t_last_us = t_us
                        topic.times_us.append(t_us)
                topic.count += 1
        elif mtype == 0x46:  # 'F'
            try:
                name, fields = _parse_format(buf[pos + 3 : end])
            except ValueError:
                scan.corrupt_regions += 1
            else:
                scan.formats[name] = fields
        elif mtype == 0x41:  # 'A'
            scan.in_data_section = True
            if size >= 4:
                multi_id = buf[pos + 3]
                (msg_id,) = unpack_h(buf, pos + 4)
                name = buf[pos + 6 : end].decode("ascii", errors="replace")
                topic = _Topic(name=name, multi_id=multi_id, msg_id=msg_id)
                try:
                    t_off = _timestamp_offset(name, scan.formats)
                except (KeyError, ValueError):
                    t_off = -1
                subs[msg_id] = (topic, t_off)
                scan.topics.append(topic)
        elif mtype == 0x42 and size >= 40:  # 'B' flag bits
            incompat0 = buf[pos + 3 + 8]
            if incompat0 & 1:
                offs = struct.unpack_from("<3Q", buf, pos + 3 + 16)
                append_offsets = sorted(o for o in offs if 0 < o <= n)
        elif mtype in (0x4C, 0x43):  # 'L', 'C'
            scan.in_data_section = True
        pos = end
    scan.usable_bytes = (scan.truncated_at if scan.truncated_at is not None else n) - (
        scan.skipped_bytes
    )
    for topic in scan.topics:
        topic.interval_ns = _median_interval_ns(topic.times_us)
        topic.times_us = array("q")
    return scan


def _topic_label(name: str, multi_id: int) -> str:
    return name if multi_id == 0 else f"{name}.{multi_id}"


def _field_names(fields: list[tuple[str, int, str]]) -> set[str]:
    return {f for _, _, f in fields}


def _role(name: str, fields: set[str]) -> str | None:
    if name == "vehicle_air_data" and fields & {"baro_alt_meter", "baro_pressure_pa"}:
        return "baro"
    if name == "sensor_baro" and "pressure" in fields:
        return "baro"
    if name == "sensor_combined" and "baro_alt_meter" in fields:
        return "baro"
    if name in GPS_MESSAGES and fields & {"alt", "altitude_msl_m"}:
        return "gps"
    if name == BIAS_MESSAGE and "bias" in fields:
        return "aux"
    return None


def _column(data: Mapping[str, Any], name: str) -> F64:
    return np.asarray(data[name], dtype=np.float64)


@register_reader
class UlogReader(LogReader):
    """PX4 ULog files (``.ulg``) through pyulog; see the module documentation."""

    format = "ulog"
    suffixes = (".ulg",)

    def __init__(self, path: Path, options: ReadOptions) -> None:
        super().__init__(path, options)
        self._scan: _Scan | None = None
        self._channels: list[ChannelInfo] | None = None
        self._by_topic: dict[str, _Topic] = {}
        self._shift_ns: int | None = None

    @classmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """ULog files start with the magic bytes :data:`ULOG_MAGIC`."""
        return head.startswith(ULOG_MAGIC)

    # ------------------------------------------------------------------ channels
    def _get_scan(self) -> _Scan:
        if self._scan is None:
            self._scan = _scan_ulog(self.path)
        return self._scan

    def channels(self) -> list[ChannelInfo]:
        """Every topic instance, with count, time span (ns) and role.

        The spans are on the clock :meth:`read` returns: UTC when the GPS messages give
        it (one extra pass over the file, for the GPS topic only), else boot time.

        Raises:
            CorruptLogError: The file is not a readable ULog file.
        """
        return _shift_channels(self._log_channels(), self._utc_shift_ns())

    def _utc_shift_ns(self) -> int:
        if self._shift_ns is None:
            self._shift_ns = 0
            try:
                gps_ch = self._choose("gps", self.options.gps_topic, self.options.gps_field, [])
            except ChannelError:
                return 0
            ulog = self._load([gps_ch.msgtype])
            for d in ulog.data_list:
                if _topic_label(d.name, d.multi_id) == gps_ch.topic:
                    _, t_us, utc_us = self._read_gps(gps_ch, d.data, [])
                    fix = np.asarray(d.data["fix_type"]) >= FIX_3D if "fix_type" in d.data else None
                    if fix is not None:
                        found = _utc_offset_us(fix, utc_us, t_us)
                        self._shift_ns = 0 if found is None else found[0] * 1000
        return self._shift_ns

    def _log_channels(self) -> list[ChannelInfo]:
        """The channels with boot-time spans, from the header scan."""
        if self._channels is None:
            scan = self._get_scan()
            out: list[ChannelInfo] = []
            for topic in sorted(scan.topics, key=lambda t: (t.name, t.multi_id)):
                label = _topic_label(topic.name, topic.multi_id)
                fields = _field_names(scan.formats.get(topic.name, []))
                out.append(
                    ChannelInfo(
                        topic=label,
                        msgtype=topic.name,
                        encoding="ulog",
                        count=topic.count,
                        t_start_ns=None if topic.t_first_us is None else topic.t_first_us * 1000,
                        t_end_ns=None if topic.t_last_us is None else topic.t_last_us * 1000,
                        role=_role(topic.name, fields) if topic.count else None,
                        interval_ns=topic.interval_ns,
                    )
                )
                self._by_topic[label] = topic
            self._channels = out
        return self._channels

    def _normalise_topic(self, requested: str | None) -> str | None:
        """Accept ``name.0`` and ``name_N`` for the channel ``name`` / ``name.N``."""
        if requested is None:
            return None
        labels = {c.topic for c in self._log_channels()}
        if requested in labels:
            return requested
        base, dot, inst = requested.rpartition(".")
        if dot and inst.isdigit():
            cand = _topic_label(base, int(inst))
            if cand in labels:
                return cand
        base, us, inst = requested.rpartition("_")
        if us and inst.isdigit():
            cand = _topic_label(base, int(inst))
            if cand in labels:
                return cand
        return requested

    def choose(self, role: str, reasons: list[str] | None = None) -> ChannelInfo:
        """The channel :meth:`read` uses for a role (``baro`` or ``gps``), as in the options.

        This reader's automatic choice is by message type (see the module documentation),
        not :func:`~zsb_replay.readers.base.choose_channel`'s "most messages"; callers
        that show the choice (``zsb-replay inspect``) should ask here.

        Raises:
            ChannelError: No channel for the role, or a named one that is unusable.
        """
        requested, field_name = self.requested(role)
        return self._choose(role, requested, field_name, reasons if reasons is not None else [])

    def _choose(
        self, role: str, requested: str | None, field_name: str | None, reasons: list[str]
    ) -> ChannelInfo:
        channels = self._log_channels()
        scan = self._get_scan()
        requested = self._normalise_topic(requested)
        if requested is not None:

            def usable(c: ChannelInfo) -> bool:
                if field_name is not None:
                    fields = _field_names(scan.formats.get(c.msgtype, []))
                    return field_name in fields and c.count > 0
                return c.role == role

            return choose_channel(
                self.path, channels, role, requested, usable=usable, reasons=reasons
            )
        order = BARO_MESSAGES if role == "baro" else GPS_MESSAGES
        for message in order:
            cands = [c for c in channels if c.msgtype == message and c.role == role]
            if cands:
                chosen = choose_channel(self.path, cands, role, None)
                text = f"{role}: {chosen.topic} ({chosen.msgtype}), the preferred message"
                if len(cands) > 1:
                    text += f" ({len(cands)} instances: most messages, ties by name)"
                others = [c.topic for c in channels if c.role == role and c is not chosen]
                if others:
                    flag = "--baro-topic" if role == "baro" else "--gps-topic"
                    text += f"; also {', '.join(others)}: override with {flag}"
                reasons.append(text)
                return chosen
        return choose_channel(self.path, channels, role, None, reasons=reasons)

    # ------------------------------------------------------------------ reading
    def _load(self, names: list[str]) -> Any:
        from pyulog import ULog
        from pyulog.exceptions import ULogException

        try:
            with captured_output() as chatter:
                ulog = ULog(str(self.path), message_name_filter_list=names)
        except ULogException as exc:
            raise CorruptLogError(self.path, f"pyulog cannot parse the file: {exc}") from None
        except (OSError, MemoryError) as exc:
            raise LogError(self.path, f"cannot read the file: {exc}") from None
        except Exception as exc:  # pyulog lets struct/Value/Index errors through
            raise CorruptLogError(
                self.path, f"damaged ULog file ({type(exc).__name__}: {exc}); cannot decode it"
            ) from None
        self.chatter = chatter
        return ulog

    def _times_us(self, data: Mapping[str, Any]) -> I64:
        ts = np.asarray(data["timestamp"], dtype=np.int64)
        if self.options.time_source == "header" and "timestamp_sample" in data:
            sample = np.asarray(data["timestamp_sample"], dtype=np.int64)
            return np.where(sample > 0, sample, ts)
        return ts

    def read(self) -> SensorLog:
        """Read the chosen baro and GPS topics (and PX4's baro bias) column-wise.

        Raises:
            CorruptLogError: The file is damaged beyond use.
            ChannelError: No baro or GPS topic, or a named one that is unusable.
        """
        scan = self._get_scan()
        if not scan.in_data_section or not scan.topics:
            where = (
                f"it ends at byte {scan.truncated_at} of the definitions"
                if scan.truncated_at is not None
                else "it has no logged topics"
            )
            raise CorruptLogError(self.path, f"no ULog data section ({where}); nothing to read")
        reasons: list[str] = []
        warnings: list[str] = []
        counts: dict[str, int] = {}
        opts = self.options
        baro_ch = self._choose("baro", opts.baro_topic, opts.baro_field, reasons)
        gps_ch = self._choose("gps", opts.gps_topic, opts.gps_field, reasons)
        bias_chs = [
            c for c in self._log_channels() if c.msgtype == BIAS_MESSAGE and c.role == "aux"
        ]
        names = sorted({baro_ch.msgtype, gps_ch.msgtype, BIAS_MESSAGE, "vehicle_local_position"})
        ulog = self._load(names)
        if self.chatter:
            counts["library_messages"] = len(self.chatter)
            warnings.append(noise_warning("pyulog", self.chatter))

        datasets: dict[str, Any] = {}
        for d in ulog.data_list:
            datasets[_topic_label(d.name, d.multi_id)] = d

        def data_of(ch: ChannelInfo) -> Mapping[str, Any]:
            d = datasets.get(ch.topic)
            if d is None:
                raise CorruptLogError(
                    self.path,
                    f"topic {ch.topic} is listed in the file but pyulog decoded none of its "
                    f"{ch.count} messages; the file is damaged",
                )
            data: Mapping[str, Any] = d.data
            return data

        baro, baro_dev = self._read_baro(baro_ch, data_of(baro_ch), reasons, warnings, counts)
        gps, gps_t_us, utc_us = self._read_gps(gps_ch, data_of(gps_ch), reasons)

        aux: dict[str, AuxSeries] = {}
        if bias_chs:
            bias_ch = self._pick_bias(bias_chs, datasets, baro_dev)
            aux = self._read_bias(
                bias_ch, data_of(bias_ch), datasets=datasets, baro=baro, gps=gps, reasons=reasons
            )

        # Time base: boot time, or UTC from the GPS clock.
        time_is_utc = False
        shift_ns = 0
        found = _utc_offset_us(gps.fix_ok, utc_us, gps_t_us)
        if found is not None:
            offset_us, n_valid, spread_ms = found
            shift_ns = offset_us * 1000
            time_is_utc = True
            reasons.append(
                f"time: boot time shifted to UTC by the median time_utc_usec - timestamp "
                f"over {n_valid} 3D fixes ({offset_us * 1e-6:.6f} s; "
                f"median deviation {spread_ms:.1f} ms)"
            )
        else:
            reasons.append(
                "time: boot time (no GPS message with a 3D fix carries time_utc_usec > 0)"
            )
        which = (
            "timestamp_sample where non-zero, else timestamp"
            if opts.time_source == "header"
            else "timestamp (publication time)"
        )
        reasons.append(f"time stamps: {which}")
        self._shift_ns = shift_ns
        if shift_ns:
            baro = replace(baro, t_ns=baro.t_ns + shift_ns)
            gps = replace(gps, t_ns=gps.t_ns + shift_ns)
            aux = {k: replace(v, t_ns=v.t_ns + shift_ns) for k, v in aux.items()}

        completeness = 1.0
        if scan.truncated_at is not None:
            completeness = scan.usable_bytes / scan.size
            counts["truncated_bytes"] = scan.size - scan.truncated_at
            warnings.append(
                f"the file ends inside a message at byte {scan.truncated_at} of {scan.size} "
                "(truncated?); read everything before it"
            )
        if scan.corrupt_regions or ulog.file_corruption:
            completeness = scan.usable_bytes / scan.size
            counts["corrupt_regions"] = max(scan.corrupt_regions, 1)
            warnings.append(
                f"corrupt data in the file ({max(scan.corrupt_regions, 1)} region(s), "
                f"{scan.skipped_bytes} bytes skipped); the messages around them were read"
            )

        source = SourceInfo(
            path=str(self.path),
            format=self.format,
            channels=self.channels(),
            baro_channel=_shift_channels([baro_ch], shift_ns)[0],
            gps_channel=_shift_channels([gps_ch], shift_ns)[0],
            selection=reasons,
            time_source=opts.time_source,
            time_is_utc=time_is_utc,
            completeness=completeness,
            counts=counts,
            warnings=warnings,
        )
        return SensorLog(baro=baro, gps=gps, source=source, aux=aux)

    def _read_baro(
        self,
        ch: ChannelInfo,
        data: Mapping[str, Any],
        reasons: list[str],
        warnings: list[str],
        counts: dict[str, int],
    ) -> tuple[BaroSeries, int | None]:
        t_us = self._times_us(data)
        n = t_us.shape[0]
        field_name = self.options.baro_field
        dev: int | None = None
        for key in ("baro_device_id", "device_id"):
            if key in data and n:
                dev = int(np.asarray(data[key])[0])
                break
        pressure: F64 | None = None
        if field_name is not None:
            alt = _column(data, field_name)
            reasons.append(f"baro altitude: {ch.topic}.{field_name} (m), named with --baro-field")
        elif ch.msgtype == "vehicle_air_data":
            alt = (
                _column(data, "baro_alt_meter") if "baro_alt_meter" in data else np.full(n, np.nan)
            )
            if "baro_pressure_pa" in data:
                pressure = _column(data, "baro_pressure_pa")
            reasons.append(
                f"baro altitude: {ch.topic}.baro_alt_meter (PX4's pressure altitude)"
                + (", pressure from baro_pressure_pa (Pa)" if pressure is not None else "")
            )
        elif ch.msgtype == "sensor_combined":
            alt = _column(data, "baro_alt_meter")
            if "baro_timestamp_relative" in data:
                rel = np.asarray(data["baro_timestamp_relative"], dtype=np.int64)
                bad = rel == _REL_TS_INVALID
                t_us = np.asarray(data["timestamp"], dtype=np.int64) + np.where(bad, 0, rel)
                alt = np.where(bad, np.nan, alt)
                if np.any(bad):
                    counts["baro_invalid_relative_timestamp"] = int(np.count_nonzero(bad))
            reasons.append(
                f"baro altitude: {ch.topic}.baro_alt_meter (old PX4 layout), timed by "
                "timestamp + baro_timestamp_relative"
            )
        else:  # sensor_baro: pressure only
            raw = _column(data, "pressure")
            alt = np.full(n, np.nan)
            good = raw[np.isfinite(raw) & (raw > 0)]
            if self.options.pressure_unit is not None:
                pressure = raw
                reasons.append(
                    f"baro pressure: {ch.topic}.pressure, in {self.options.pressure_unit} "
                    "as named with --pressure-unit"
                )
            elif good.size and float(np.median(good)) < HPA_MAX:
                pressure = raw * 100.0
                med = float(np.median(good))
                reasons.append(
                    f"baro pressure: {ch.topic}.pressure is in hPa (median {med:.6g}, an older "
                    "PX4 unit convention), converted to Pa"
                )
                warnings.append(
                    f"{ch.topic}.pressure looks like hPa (median {med:.6g}); converted to Pa. "
                    "Pass --pressure-unit if that is wrong"
                )
                counts["baro_pressure_hpa"] = 1
            else:
                pressure = raw
                reasons.append(f"baro pressure: {ch.topic}.pressure (Pa)")
        return BaroSeries(t_ns=t_us * 1000, alt_m=alt, pressure_pa=pressure), dev

    def _read_gps(
        self, ch: ChannelInfo, data: Mapping[str, Any], reasons: list[str]
    ) -> tuple[GpsSeries, I64, I64]:
        t_us = self._times_us(data)
        n = t_us.shape[0]
        nan = np.full(n, np.nan)
        field_name = self.options.gps_field
        if "altitude_msl_m" in data:
            alt = _column(data, "altitude_msl_m")
            lat = _column(data, "latitude_deg") if "latitude_deg" in data else nan
            lon = _column(data, "longitude_deg") if "longitude_deg" in data else nan
            layout = "altitude_msl_m (m), latitude_deg/longitude_deg"
        elif "alt" in data:
            alt = _column(data, "alt") * 1e-3
            lat = _column(data, "lat") * 1e-7 if "lat" in data else nan
            lon = _column(data, "lon") * 1e-7 if "lon" in data else nan
            layout = "alt (int32 mm), lat/lon (int32 1e-7 deg)"
        else:
            alt, lat, lon = nan, nan, nan
            layout = "no altitude field"
        if field_name is not None:
            alt = _column(data, field_name)
            layout = f"{field_name} (m), named with --gps-field"
        var = _column(data, "epv") ** 2 if "epv" in data else nan.copy()
        if "fix_type" in data:
            fix_ok = np.asarray(data["fix_type"], dtype=np.int64) >= FIX_3D
        else:
            fix_ok = np.ones(n, dtype=bool)
        utc = (
            np.asarray(data["time_utc_usec"], dtype=np.int64)
            if "time_utc_usec" in data
            else np.zeros(n, dtype=np.int64)
        )
        reasons.append(
            f"GPS altitude: {ch.topic}.{layout}; variance epv^2"
            + ("" if "epv" in data else " (no epv: the configured default applies)")
            + "; fix_type < 3 is no fix"
        )
        gps = GpsSeries(
            t_ns=t_us * 1000,
            alt_m=np.ascontiguousarray(alt, dtype=np.float64),
            var_m2=np.ascontiguousarray(var, dtype=np.float64),
            lat_deg=np.ascontiguousarray(lat, dtype=np.float64),
            lon_deg=np.ascontiguousarray(lon, dtype=np.float64),
            fix_ok=fix_ok,
        )
        return gps, t_us, utc

    def _pick_bias(
        self, chans: list[ChannelInfo], datasets: Mapping[str, Any], baro_dev: int | None
    ) -> ChannelInfo:
        if baro_dev is not None:
            for c in chans:
                d = datasets.get(c.topic)
                if (
                    d is not None
                    and "device_id" in d.data
                    and len(d.data["device_id"])
                    and int(np.asarray(d.data["device_id"])[-1]) == baro_dev
                ):
                    return c
        return sorted(chans, key=lambda c: c.topic)[0]

    def _read_bias(
        self,
        ch: ChannelInfo,
        data: Mapping[str, Any],
        *,
        datasets: Mapping[str, Any],
        baro: BaroSeries,
        gps: GpsSeries,
        reasons: list[str],
    ) -> dict[str, AuxSeries]:
        t_us = self._times_us(data)
        t_ns = t_us * 1000
        bias = _column(data, "bias")
        bias_var = _column(data, "bias_var") if "bias_var" in data else np.full(bias.shape, np.nan)
        note = "as logged (no vehicle_local_position.ref_alt to compare datums)"
        lp = datasets.get("vehicle_local_position")
        if lp is not None and "ref_alt" in lp.data and bias.size:
            ref_alt = _column(lp.data, "ref_alt")
            ok = np.isfinite(ref_alt)
            if "z_global" in lp.data:
                ok &= np.asarray(lp.data["z_global"]).astype(bool)
            lp_t_us = self._times_us(lp.data)
            if np.any(ok):
                ref_t, ref_v = lp_t_us[ok], ref_alt[ok]
                order = np.argsort(ref_t, kind="stable")
                ref_t, ref_v = ref_t[order], ref_v[order]
                idx = np.clip(np.searchsorted(ref_t, t_us, side="right") - 1, 0, None)
                ref_at = ref_v[idx]
                local = bias - ref_at
                offset_gps = _baro_minus_gps_m(baro, gps)
                if offset_gps is not None and np.isfinite(offset_gps):
                    med_raw = float(np.nanmedian(bias))
                    med_local = float(np.nanmedian(local))
                    if abs(med_local - offset_gps) < abs(med_raw - offset_gps):
                        bias = local
                        note = (
                            "minus vehicle_local_position.ref_alt: PX4's bias is relative to the "
                            f"EKF origin's height (median baro - GPS {offset_gps:.2f} m, bias - "
                            f"ref_alt {med_local:.2f} m, bias {med_raw:.2f} m)"
                        )
                    else:
                        note = (
                            "as logged: PX4's bias is already on the altitude datum (median "
                            f"baro - GPS {offset_gps:.2f} m, bias {med_raw:.2f} m)"
                        )
        reasons.append(f"aux: b_px4_m and b_var_px4_m2 from {ch.topic}.bias/bias_var, {note}")
        return {
            "b_px4_m": AuxSeries(t_ns=t_ns, values=bias, interpolate=False),
            "b_var_px4_m2": AuxSeries(t_ns=t_ns.copy(), values=bias_var, interpolate=False),
        }


def _baro_minus_gps_m(baro: BaroSeries, gps: GpsSeries) -> float | None:
    """Median of (baro altitude - GPS altitude) at the 3D fixes, or None."""
    alt = baro.alt_m
    if baro.pressure_pa is not None and not np.any(np.isfinite(alt)):
        p = baro.pressure_pa
        alt = np.where(np.isfinite(p) & (p > 0), isa_altitude_m(np.where(p > 0, p, 1.0)), np.nan)
    good = np.isfinite(alt)
    fix = gps.fix_ok & np.isfinite(gps.alt_m)
    if np.count_nonzero(good) < 2 or not np.any(fix):
        return None
    order = np.argsort(baro.t_ns[good], kind="stable")
    bt = baro.t_ns[good][order].astype(np.float64)
    ba = alt[good][order]
    at_fix = np.interp(gps.t_ns[fix].astype(np.float64), bt, ba, left=np.nan, right=np.nan)
    diff = at_fix - gps.alt_m[fix]
    if not np.any(np.isfinite(diff)):
        return None
    return float(np.nanmedian(diff))


def _median_int(values: I64) -> int:
    """Exact median of int64 values (np.median goes through float64: 256 ns steps at 1e18)."""
    s = np.sort(values)
    k = s.shape[0]
    lo, hi = int(s[(k - 1) // 2]), int(s[k // 2])
    return lo + (hi - lo) // 2


def _utc_offset_us(
    fix_ok: np.ndarray[Any, Any], utc_us: I64, t_us: I64
) -> tuple[int, int, float] | None:
    """Median UTC - boot offset (us) over 3D fixes with a UTC time, their count, spread (ms)."""
    valid = fix_ok & (utc_us > 0)
    if not np.any(valid):
        return None
    diff = utc_us[valid] - t_us[valid]
    offset_us = _median_int(diff)
    spread_ms = float(np.median(np.abs(diff - offset_us))) * 1e-3
    return offset_us, int(np.count_nonzero(valid)), spread_ms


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
