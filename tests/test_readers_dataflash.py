"""ArduPilot DataFlash reader: fixtures written byte by byte (FMT messages, then data)."""

from __future__ import annotations

import struct
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zsb_replay.errors import ChannelError, CorruptLogError
from zsb_replay.readers.base import ReadOptions
from zsb_replay.readers.dataflash_reader import (
    DataflashReader,
    gps_to_utc_ns,
    leap_seconds_at_gps_ns,
)
from zsb_replay.schema import SensorLog, validate_sensor_log

_STRUCT = {
    "b": "b",
    "B": "B",
    "M": "B",
    "h": "h",
    "H": "H",
    "i": "i",
    "I": "I",
    "q": "q",
    "Q": "Q",
    "f": "f",
    "d": "d",
    "n": "4s",
    "N": "16s",
    "Z": "64s",
    "c": "h",
    "C": "H",
    "e": "i",
    "E": "I",
    "L": "i",
}
_HEAD = b"\xa3\x95"


class DfBuilder:
    """A minimal DataFlash writer: FMT messages, then packed data messages."""

    def __init__(self) -> None:
        self.out = bytearray(
            _HEAD
            + b"\x80"
            + struct.pack(
                "<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns"
            )
        )
        self.types: dict[str, tuple[int, str]] = {}
        self.msg_len: dict[str, int] = {}

    def fmt(self, name: str, chars: str, columns: str) -> None:
        type_id = 10 + len(self.types)
        st = "<" + "".join(_STRUCT[c] for c in chars)
        length = 3 + struct.calcsize(st)
        self.out += (
            _HEAD
            + b"\x80"
            + struct.pack(
                "<BB4s16s64s", type_id, length, name.encode(), chars.encode(), columns.encode()
            )
        )
        self.types[name] = (type_id, st)
        self.msg_len[name] = length

    def msg(self, name: str, *values: Any) -> None:
        type_id, st = self.types[name]
        self.out += _HEAD + bytes([type_id]) + struct.pack(st, *values)

    def write(self, path: Path) -> Path:
        path.write_bytes(bytes(self.out))
        return path


def _utc_ns(week: int, ms: int, leap: int) -> int:
    dt = datetime(1980, 1, 6, tzinfo=UTC) + timedelta(weeks=week, milliseconds=ms, seconds=-leap)
    return int((dt - datetime(1970, 1, 1, tzinfo=UTC)) / timedelta(microseconds=1)) * 1000


WEEK_NEW = 2100  # 2020-04: 18 leap seconds
GMS0 = 300_000_000


def _new_layout(
    b: DfBuilder, *, gpa: bool = True, ubx3: bool = False, gpa_shift_us: int = 0
) -> None:
    """Newer ArduPilot: TimeUS, instance field I, GPS GWk/GMS, GPA."""
    b.fmt("BARO", "QBff", "TimeUS,I,Alt,Press")
    b.fmt("GPS", "QBBIHBcLLe", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt")
    if gpa:
        b.fmt("GPA", "QBCCCC", "TimeUS,I,VDop,HAcc,VAcc,SAcc")
    if ubx3:
        b.fmt("UBX3", "QBfff", "TimeUS,Instance,hAcc,vAcc,sAcc")
    b.fmt("ATT", "Qcc", "TimeUS,Roll,Pitch")
    for k in range(40):
        t_us = 1_000_000 + k * 100_000
        for inst in (0, 1):
            b.msg("BARO", t_us + inst, inst, 0.1 * k + inst * 10, 95_000.0 - k - inst * 100)
        b.msg("ATT", t_us, 0, 0)
        if k % 2 == 0:
            j = k // 2
            status = 1 if j < 3 else 3
            week = 0 if j < 2 else WEEK_NEW
            alt_cm = 189_200 if j < 3 else 59_000 + j * 10
            b.msg(
                "GPS", t_us, 0, status, GMS0 + j * 200, week, 9, 150,
                -353_622_798, 1_491_659_262, alt_cm,
            )  # fmt: skip
            if gpa:
                b.msg("GPA", t_us + gpa_shift_us, 0, 100, 80, 50 + j, 40)
            if ubx3:
                b.msg("UBX3", t_us, 0, 0.8, 7.0, 0.2)


def _read(path: Path, **kw: Any) -> SensorLog:
    log = DataflashReader(path, ReadOptions(**kw)).read()
    validate_sensor_log(log)
    return log


def test_detect() -> None:
    assert DataflashReader.detect(Path("x"), b"\xa3\x95\x80" + bytes(10))
    assert not DataflashReader.detect(Path("x.bin"), b"\xa3\x95\x10")
    assert not DataflashReader.detect(Path("x.bin"), b"ULog\x01\x12\x35")


def test_new_layout_instances_accuracy_fix_and_utc(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b)
    path = b.write(tmp_path / "new.bin")
    chans = {c.topic: c for c in DataflashReader(path, ReadOptions()).channels()}
    assert {"BARO[0]", "BARO[1]", "GPS[0]", "GPA", "ATT", "FMT"} <= set(chans)
    assert chans["BARO[0]"].count == 40
    assert chans["BARO[1]"].role == "baro"
    assert chans["GPS[0]"].role == "gps"
    assert chans["ATT"].role is None
    offset = _utc_ns(WEEK_NEW, GMS0 + 3 * 200, 18) - 1_600_000 * 1000  # UTC - boot
    assert chans["BARO[1]"].t_start_ns == 1_000_001_000 + offset  # spans on read()'s clock
    assert chans["BARO[1]"].encoding == "dataflash"

    log = _read(path)
    src = log.source
    assert src.baro_channel is not None
    assert src.baro_channel.topic == "BARO[0]"
    assert log.baro.relative
    np.testing.assert_allclose(log.baro.alt_m, 0.1 * np.arange(40), atol=1e-5)
    assert log.baro.pressure_pa is not None
    np.testing.assert_allclose(log.baro.pressure_pa, 95_000.0 - np.arange(40))
    g = log.gps
    assert len(g) == 20
    assert g.fix_ok.tolist() == [False] * 3 + [True] * 17
    np.testing.assert_allclose(g.alt_m[:3], 1892.0)  # as logged; align drops no-fix
    np.testing.assert_allclose(g.alt_m[3:], 590.0 + np.arange(3, 20) * 0.1)
    np.testing.assert_allclose(g.lat_deg, -35.3622798)
    np.testing.assert_allclose(g.lon_deg, 149.1659262)
    np.testing.assert_allclose(g.var_m2, (0.5 + 0.01 * np.arange(20)) ** 2)
    # UTC: GPS week/ms with 18 leap seconds; the offset is exact in this fixture.
    assert src.time_is_utc
    expected = _utc_ns(WEEK_NEW, GMS0 + 3 * 200, 18) - (1_000_000 + 6 * 100_000) * 1000
    assert int(g.t_ns[3]) == _utc_ns(WEEK_NEW, GMS0 + 3 * 200, 18)
    assert int(log.baro.t_ns[0]) == expected + 1_000_000 * 1000
    assert any("18 leap seconds" in line for line in src.selection)
    assert any("GPA.VAcc" in line for line in src.selection)
    assert src.completeness == 1.0
    assert src.time_source == "file"


def test_named_instances(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b)
    path = b.write(tmp_path / "new.bin")
    log = _read(path, baro_topic="BARO[1]")
    np.testing.assert_allclose(log.baro.alt_m, 10 + 0.1 * np.arange(40), atol=1e-5)
    log = _read(path, baro_topic="BARO")
    assert log.source.baro_channel is not None
    assert log.source.baro_channel.topic == "BARO[0]"
    with pytest.raises(ChannelError, match=r"BARO\[5\].*not in the log; channels: ATT"):
        _read(path, baro_topic="BARO[5]")
    with pytest.raises(ChannelError, match="ATT"):
        _read(path, baro_topic="ATT")
    log = _read(path, baro_topic="ATT", baro_field="Roll")
    np.testing.assert_allclose(log.baro.alt_m, 0.0)


def test_gpa_preferred_over_ubx3(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b, gpa=True, ubx3=True)
    log = _read(b.write(tmp_path / "both.bin"))
    np.testing.assert_allclose(log.gps.var_m2[0], 0.25)


def test_ubx3_when_no_gpa(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b, gpa=False, ubx3=True)
    log = _read(b.write(tmp_path / "ubx.bin"))
    np.testing.assert_allclose(log.gps.var_m2, 49.0, rtol=1e-6)
    assert any("UBX3.vAcc" in line for line in log.source.selection)


def test_no_accuracy_message_gives_nan(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b, gpa=False)
    log = _read(b.write(tmp_path / "none.bin"))
    assert np.all(np.isnan(log.gps.var_m2))
    assert any("configured default" in line for line in log.source.selection)


def test_accuracy_too_far_in_time_is_not_matched(tmp_path: Path) -> None:
    b = DfBuilder()
    _new_layout(b, gpa_shift_us=5_000_000)  # all GPA after the last GPS message
    log = _read(b.write(tmp_path / "far.bin"))
    assert np.all(np.isnan(log.gps.var_m2))


WEEK_OLD = 1871  # 2015-11: 17 leap seconds


def _old_layout(b: DfBuilder, *, with_baro: bool = True, gps_has_t: bool = True) -> None:
    """APM:Copter 3.3 era: TimeMS boot time, BARO + BAR2, GPS time of week + T, UBX3."""
    if with_baro:
        b.fmt("BARO", "Iffcf", "TimeMS,Alt,Press,Temp,CRt")
        b.fmt("BAR2", "Iffcf", "TimeMS,Alt,Press,Temp,CRt")
    if gps_has_t:
        b.fmt(
            "GPS", "BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T"
        )
    else:
        b.fmt("GPS", "BIHBcLLe", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,Alt")
    b.fmt("UBX3", "IBfff", "TimeMS,Instance,hAcc,vAcc,sAcc")
    for k in range(30):
        t_ms = 11_000 + k * 100
        if with_baro:
            b.msg("BARO", t_ms, 0.5, 95_100.0, 2500, 0.0)
            b.msg("BAR2", t_ms, 1.5, 95_050.0, 2500, 0.0)
        if k % 2 == 0:
            j = k // 2
            status, week = (1, 0) if j < 2 else (3, WEEK_OLD)
            tow = 0 if j < 2 else 604_000_000 + j * 200
            common = (status, tow, week, 9, 150, -353_640_332, 1_491_647_457)
            if gps_has_t:
                b.msg("GPS", *common, 0, 59_000 + j, 0, 0, 0.0, t_ms + 7)
            else:
                b.msg("GPS", *common, 59_000 + j)
            b.msg("UBX3", t_ms + 7, 0, 0.9, 1.2, 0.3)


def test_old_layout_timems_t_bar2_and_ubx3(tmp_path: Path) -> None:
    b = DfBuilder()
    _old_layout(b)
    path = b.write(tmp_path / "old.bin")
    chans = {c.topic: c for c in DataflashReader(path, ReadOptions()).channels()}
    assert {"BARO", "BAR2", "GPS", "UBX3"} <= set(chans)
    reasons: list[str] = []
    chosen = DataflashReader(path, ReadOptions()).choose("baro", reasons)
    assert chosen.topic == "BARO"  # what read() uses, not BAR2 by name
    assert "first baro" in reasons[0]
    # Boot time from T (not TimeMS, the time of week), shifted to UTC like read().
    assert chans["GPS"].t_start_ns == _utc_ns(WEEK_OLD, 604_000_000 + 2 * 200, 17) - 400 * 10**6
    log = _read(path)
    assert log.source.baro_channel is not None
    assert log.source.baro_channel.topic == "BARO"  # the first baro, not BAR2 by name
    np.testing.assert_allclose(log.baro.alt_m, 0.5)
    np.testing.assert_allclose(log.gps.var_m2, 1.44, rtol=1e-6)
    assert log.gps.fix_ok.tolist() == [False, False] + [True] * 13
    np.testing.assert_allclose(log.gps.alt_m, 590.0 + np.arange(15) * 0.01)
    assert log.source.time_is_utc
    assert int(log.gps.t_ns[2]) == _utc_ns(WEEK_OLD, 604_000_000 + 2 * 200, 17)
    assert any("17 leap seconds" in line for line in log.source.selection)
    log2 = _read(path, baro_topic="BAR2")
    np.testing.assert_allclose(log2.baro.alt_m, 1.5)
    np.testing.assert_allclose(log2.baro.pressure_pa, 95_050.0)


def test_old_gps_without_boot_time_is_not_a_gps_channel(tmp_path: Path) -> None:
    b = DfBuilder()
    _old_layout(b, gps_has_t=False)
    path = b.write(tmp_path / "nogpst.bin")
    chans = {c.topic: c for c in DataflashReader(path, ReadOptions()).channels()}
    assert chans["BARO"].t_start_ns == 11_000 * 10**6  # no usable GPS: boot time
    with pytest.raises(ChannelError, match="no gps channel found"):
        _read(path)
    with pytest.raises(ChannelError, match="does not read as gps"):
        _read(path, gps_topic="GPS")


def test_missing_baro_lists_channels(tmp_path: Path) -> None:
    b = DfBuilder()
    _old_layout(b, with_baro=False)
    with pytest.raises(ChannelError, match=r"no baro channel found; channels: FMT .*GPS .*UBX3"):
        _read(b.write(tmp_path / "nobaro.bin"))


def test_truncated_file_reads_up_to_the_cut(tmp_path: Path) -> None:
    b = DfBuilder()
    _old_layout(b)
    data = bytes(b.out)
    path = tmp_path / "cut.bin"
    last = b.msg_len["BAR2"]  # the last message written
    path.write_bytes(data[:-5])  # cut inside it
    log = _read(path)
    assert len(log.baro) == 30
    assert len(log.gps) == 15
    assert len(_read(path, baro_topic="BAR2").baro) == 29
    assert log.source.counts["truncated_bytes"] == last - 5
    assert log.source.completeness == pytest.approx((len(data) - last) / (len(data) - 5))
    assert any("truncated" in w for w in log.source.warnings)


def test_garbage_between_messages_is_skipped(tmp_path: Path) -> None:
    b = DfBuilder()
    _old_layout(b)
    data = bytes(b.out)
    cut = len(data) // 2
    # Move the cut to a message boundary (the next header).
    cut = data.index(_HEAD, cut)
    garbage = bytes(range(1, 40))
    path = tmp_path / "garbage.bin"
    path.write_bytes(data[:cut] + garbage + data[cut:])
    log = _read(path)
    assert len(log.baro) == 30
    assert log.source.counts["skipped_bytes"] == len(garbage)
    assert any("skipped" in w for w in log.source.warnings)


def test_only_formats_is_corrupt(tmp_path: Path) -> None:
    b = DfBuilder()
    b.fmt("BARO", "Iff", "TimeMS,Alt,Press")
    with pytest.raises(CorruptLogError, match="no DataFlash messages"):
        _read(b.write(tmp_path / "empty.bin"))


def test_bad_format_character_is_corrupt(tmp_path: Path) -> None:
    b = DfBuilder()
    b.out += _HEAD + b"\x80" + struct.pack("<BB4s16s64s", 20, 8, b"BAD", b"Iy", b"TimeMS,X")
    b.out += _HEAD + bytes([20]) + bytes(5)
    with pytest.raises(CorruptLogError, match="pymavlink cannot index"):
        _read(b.write(tmp_path / "bad.bin"))


def test_leap_seconds_and_gps_to_utc() -> None:
    def gps_ns(d: datetime, leap: int) -> int:
        return int((d - datetime(1980, 1, 6, tzinfo=UTC)).total_seconds() + leap) * 10**9

    before = gps_ns(datetime(2016, 12, 31, 12, tzinfo=UTC), 17)
    after = gps_ns(datetime(2017, 1, 2, tzinfo=UTC), 18)
    old = gps_ns(datetime(2013, 6, 1, tzinfo=UTC), 16)
    assert leap_seconds_at_gps_ns(np.array([before, after, old, 0])).tolist() == [17, 18, 16, 0]
    got = gps_to_utc_ns(np.array([WEEK_OLD]), np.array([604_091_400]))
    assert int(got[0]) == _utc_ns(WEEK_OLD, 604_091_400, 17)
    assert datetime.fromtimestamp(int(got[0]) / 1e9, tz=UTC).date().isoformat() == "2015-11-21"
