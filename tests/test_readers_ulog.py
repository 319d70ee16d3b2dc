"""PX4 ULog reader: fixtures written byte by byte from the ULog spec into tmp_path."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zsb_replay.errors import ChannelError, CorruptLogError
from zsb_replay.readers.base import ReadOptions
from zsb_replay.readers.ulog_reader import ULOG_MAGIC, UlogReader
from zsb_replay.schema import SensorLog, validate_sensor_log

_CODES = {
    "uint64_t": "Q",
    "int64_t": "q",
    "uint32_t": "I",
    "int32_t": "i",
    "uint16_t": "H",
    "int16_t": "h",
    "uint8_t": "B",
    "int8_t": "b",
    "float": "f",
    "double": "d",
    "bool": "?",
}


def _msg(mtype: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(mtype)) + payload


class UlogBuilder:
    """A minimal ULog writer: header, flag bits, formats, subscriptions, data."""

    def __init__(self, start_us: int = 1_000_000) -> None:
        self.start_us = start_us
        self.formats: dict[str, list[tuple[str, str]]] = {}
        self.subs: list[tuple[int, int, str]] = []
        self.data: list[bytes] = []

    def topic(
        self,
        name: str,
        fields: Sequence[tuple[str, str]],
        rows: dict[str, Sequence[float] | np.ndarray],
        multi_id: int = 0,
    ) -> None:
        if name in self.formats:
            assert self.formats[name] == list(fields)
        self.formats[name] = list(fields)
        msg_id = len(self.subs)
        self.subs.append((multi_id, msg_id, name))
        n = len(rows["timestamp"])
        fmt = "<" + "".join(_CODES[t] for t, _ in fields)
        for i in range(n):
            values = []
            for t, f in fields:
                v = rows[f][i] if f in rows else 0
                values.append(float(v) if t in ("float", "double") else int(v))
            self.data.append(_msg("D", struct.pack("<H", msg_id) + struct.pack(fmt, *values)))

    def build(self) -> bytes:
        out = bytearray(ULOG_MAGIC + b"\x01" + struct.pack("<Q", self.start_us))
        out += _msg("B", bytes(8) + bytes(8) + bytes(24))
        for name, fields in self.formats.items():
            body = "".join(f"{t} {f};" for t, f in fields)
            out += _msg("F", f"{name}:{body}".encode())
        out += _msg("I", bytes([len("char[3] sys_name")]) + b"char[3] sys_name" + b"PX4")
        for multi_id, msg_id, name in self.subs:
            out += _msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        for d in self.data:
            out += d
        return bytes(out)

    def write(self, path: Path) -> Path:
        path.write_bytes(self.build())
        return path


AIR_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "baro_device_id"),
    ("float", "baro_alt_meter"),
    ("float", "baro_temp_celcius"),
    ("float", "baro_pressure_pa"),
]
SENSOR_BARO_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "device_id"),
    ("float", "pressure"),
    ("float", "temperature"),
]
GPS_OLD_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "time_utc_usec"),
    ("int32_t", "lat"),
    ("int32_t", "lon"),
    ("int32_t", "alt"),
    ("float", "eph"),
    ("float", "epv"),
    ("uint8_t", "fix_type"),
]
GPS_NEW_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("double", "latitude_deg"),
    ("double", "longitude_deg"),
    ("double", "altitude_msl_m"),
    ("uint64_t", "time_utc_usec"),
    ("float", "eph"),
    ("float", "epv"),
    ("uint8_t", "fix_type"),
]
BIAS_FIELDS = [
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "device_id"),
    ("float", "bias"),
    ("float", "bias_var"),
]
LPOS_FIELDS = [
    ("uint64_t", "timestamp"),
    ("float", "z"),
    ("float", "ref_alt"),
    ("bool", "z_global"),
]

UTC0_US = 1_700_000_000_000_000  # 2023-11-14


def _air(b: UlogBuilder, n: int = 50, t0_us: int = 2_000_000, alt0: float = 100.0) -> None:
    rng = np.random.default_rng(1)
    t = t0_us + np.arange(n) * 100_000
    b.topic(
        "vehicle_air_data",
        AIR_FIELDS,
        {
            "timestamp": t + 3000,
            "timestamp_sample": t,
            "baro_device_id": np.full(n, 77),
            "baro_alt_meter": alt0 + rng.normal(0, 0.1, n),
            "baro_pressure_pa": 100_000.0 + rng.normal(0, 5, n),
        },
    )


def _gps_old(b: UlogBuilder, n: int = 10, t0_us: int = 2_050_000, fix: Sequence[int] = ()) -> None:
    t = t0_us + np.arange(n) * 200_000
    b.topic(
        "vehicle_gps_position",
        GPS_OLD_FIELDS,
        {
            "timestamp": t,
            "time_utc_usec": UTC0_US + t + 7_000,  # boot -> UTC offset
            "lat": np.full(n, 473977420),
            "lon": np.full(n, 85455940),
            "alt": 488_000 + np.arange(n) * 10,  # mm
            "eph": np.full(n, 1.5),
            "epv": np.full(n, 2.0),
            "fix_type": list(fix) if fix else np.full(n, 3),
        },
    )


def _read(path: Path, **kw: Any) -> SensorLog:
    reader = UlogReader(path, ReadOptions(**kw))
    log = reader.read()
    validate_sensor_log(log)
    return log


def test_detect_by_magic() -> None:
    assert UlogReader.detect(Path("x"), ULOG_MAGIC + b"\x01" + bytes(8))
    assert not UlogReader.detect(Path("x.ulg"), b"\xa3\x95\x80")


def test_old_gps_fields_air_data_and_utc_shift(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    _gps_old(b, fix=[0, 2, 3, 3, 3, 3, 3, 3, 3, 3])
    log = _read(b.write(tmp_path / "a.ulg"))
    # Baro: logged baro_alt_meter as the altitude, pressure beside it, sample times.
    assert len(log.baro) == 50
    assert log.baro.pressure_pa is not None
    assert np.all(np.abs(log.baro.pressure_pa - 100_000) < 50)
    assert np.all(np.abs(log.baro.alt_m - 100) < 1)
    assert not log.baro.relative
    # GPS: mm -> m, 1e-7 deg -> deg, epv^2, fix_type < 3 -> no fix.
    np.testing.assert_allclose(log.gps.alt_m, 488.0 + np.arange(10) * 0.01)
    np.testing.assert_allclose(log.gps.lat_deg, 47.397742)
    np.testing.assert_allclose(log.gps.lon_deg, 8.545594)
    np.testing.assert_allclose(log.gps.var_m2, 4.0)
    assert log.gps.fix_ok.tolist() == [False, False] + [True] * 8
    # Time: UTC from the median offset over the 3D fixes (7 ms + UTC0).
    src = log.source
    assert src.time_is_utc
    assert int(log.baro.t_ns[0]) == (UTC0_US + 7_000 + 2_000_000) * 1000
    assert int(log.gps.t_ns[0]) == (UTC0_US + 7_000 + 2_050_000) * 1000
    assert any("UTC" in line for line in src.selection)
    assert src.format == "ulog"
    assert src.baro_channel is not None
    assert src.baro_channel.topic == "vehicle_air_data"
    assert src.completeness == 1.0


def test_log_time_source_uses_publication_time(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    _gps_old(b)
    path = b.write(tmp_path / "a.ulg")
    header = _read(path)
    log = _read(path, time_source="log")
    assert int(log.baro.t_ns[0] - header.baro.t_ns[0]) == 3_000_000  # timestamp - sample


def test_new_gps_field_names_sensor_gps_boot_time(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    n = 8
    t = 2_100_000 + np.arange(n) * 200_000
    b.topic(
        "sensor_gps",
        GPS_NEW_FIELDS,
        {
            "timestamp": t,
            "timestamp_sample": np.zeros(n),
            "latitude_deg": np.full(n, -35.36),
            "longitude_deg": np.full(n, 149.16),
            "altitude_msl_m": 590.0 + np.arange(n),
            "time_utc_usec": np.zeros(n),  # no UTC
            "epv": np.full(n, 0.5),
            "fix_type": [3, 3, 3, 1, 3, 3, 3, 3],
        },
    )
    log = _read(b.write(tmp_path / "g.ulg"))
    np.testing.assert_allclose(log.gps.alt_m, 590.0 + np.arange(n))
    np.testing.assert_allclose(log.gps.lat_deg, -35.36)
    np.testing.assert_allclose(log.gps.var_m2, 0.25)
    assert log.gps.fix_ok.tolist() == [True, True, True, False, True, True, True, True]
    assert not log.source.time_is_utc
    assert int(log.gps.t_ns[0]) == 2_100_000 * 1000  # timestamp_sample 0 -> timestamp
    chans = {c.topic: c for c in log.source.channels}
    assert chans["sensor_gps"].t_start_ns == 2_100_000 * 1000  # boot time, like the series
    assert log.source.gps_channel is not None
    assert log.source.gps_channel.msgtype == "sensor_gps"


@pytest.mark.parametrize(
    ("values", "factor", "unit_word"),
    [(np.full(6, 1002.9), 100.0, "hPa"), (np.full(6, 100_290.0), 1.0, "(Pa)")],
)
def test_sensor_baro_hpa_or_pa_detected(
    tmp_path: Path, values: np.ndarray, factor: float, unit_word: str
) -> None:
    b = UlogBuilder()
    _air(b)
    t = 2_000_000 + np.arange(6) * 1_000_000
    b.topic(
        "sensor_baro",
        SENSOR_BARO_FIELDS,
        {"timestamp": t, "timestamp_sample": t, "device_id": np.full(6, 5), "pressure": values},
    )
    _gps_old(b)
    log = _read(b.write(tmp_path / "s.ulg"), baro_topic="sensor_baro")
    assert log.baro.pressure_pa is not None
    np.testing.assert_allclose(log.baro.pressure_pa, values * factor, rtol=1e-6)
    assert np.all(np.isnan(log.baro.alt_m))  # ISA altitude is computed downstream
    assert any(unit_word in line for line in log.source.selection)
    assert (log.source.counts.get("baro_pressure_hpa") == 1) == (factor == 100.0)


def test_sensor_baro_pressure_unit_option_leaves_values(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    t = 2_000_000 + np.arange(6) * 1_000_000
    b.topic(
        "sensor_baro",
        SENSOR_BARO_FIELDS,
        {"timestamp": t, "timestamp_sample": t, "pressure": np.full(6, 1002.9)},
    )
    _gps_old(b)
    log = _read(b.write(tmp_path / "s.ulg"), baro_topic="sensor_baro", pressure_unit="hPa")
    assert log.baro.pressure_pa is not None
    np.testing.assert_allclose(log.baro.pressure_pa, 1002.9, rtol=1e-6)  # align converts


def test_instances_channels_and_topic_notations(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    for inst, p in ((0, 95_000.0), (1, 96_000.0)):
        t = 2_000_000 + np.arange(4 + inst) * 1_000_000
        b.topic(
            "sensor_baro",
            SENSOR_BARO_FIELDS,
            {"timestamp": t, "timestamp_sample": t, "pressure": np.full(t.size, p)},
            multi_id=inst,
        )
    b.topic("cpuload", [("uint64_t", "timestamp"), ("float", "load")], {"timestamp": [5, 6]})
    _gps_old(b)
    path = b.write(tmp_path / "i.ulg")
    chans = {c.topic: c for c in UlogReader(path, ReadOptions()).channels()}
    assert set(chans) == {
        "vehicle_air_data",
        "sensor_baro",
        "sensor_baro.1",
        "cpuload",
        "vehicle_gps_position",
    }
    assert chans["sensor_baro.1"].count == 5
    assert chans["sensor_baro.1"].msgtype == "sensor_baro"
    assert chans["sensor_baro.1"].encoding == "ulog"
    assert chans["sensor_baro.1"].role == "baro"
    assert chans["vehicle_gps_position"].role == "gps"
    assert chans["cpuload"].role is None
    # Spans on the clock read() returns: UTC from the GPS (UTC0 + 7 ms offset).
    assert chans["cpuload"].t_start_ns == (UTC0_US + 7_000 + 5) * 1000
    assert chans["sensor_baro"].t_end_ns == (UTC0_US + 7_000 + 5_000_000) * 1000
    for name in ("sensor_baro.1", "sensor_baro_1"):
        log = _read(path, baro_topic=name)
        assert log.source.baro_channel.topic == "sensor_baro.1"
        np.testing.assert_allclose(log.baro.pressure_pa, 96_000.0)
    log = _read(path, baro_topic="sensor_baro.0")
    np.testing.assert_allclose(log.baro.pressure_pa, 95_000.0)
    with pytest.raises(ChannelError, match=r"sensor_baro\.7.*not in the log"):
        _read(path, baro_topic="sensor_baro.7")
    with pytest.raises(ChannelError, match="cpuload"):
        _read(path, baro_topic="cpuload")


def test_air_data_preferred_over_more_frequent_sensor_baro(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b, n=5)
    t = 2_000_000 + np.arange(40) * 50_000
    b.topic(
        "sensor_baro",
        SENSOR_BARO_FIELDS,
        {"timestamp": t, "timestamp_sample": t, "pressure": np.full(40, 95_000.0)},
    )
    _gps_old(b)
    path = b.write(tmp_path / "p.ulg")
    assert UlogReader(path, ReadOptions()).choose("baro").topic == "vehicle_air_data"
    log = _read(path)
    assert log.source.baro_channel is not None
    assert log.source.baro_channel.topic == "vehicle_air_data"
    assert any("preferred" in line for line in log.source.selection)


def test_old_sensor_combined_baro(tmp_path: Path) -> None:
    b = UlogBuilder()
    n = 6
    t = 2_000_000 + np.arange(n) * 100_000
    rel = np.array([-400, -400, 2147483647, -400, -400, -400])
    b.topic(
        "sensor_combined",
        [
            ("uint64_t", "timestamp"),
            ("float", "gyro_rad"),
            ("int32_t", "baro_timestamp_relative"),
            ("float", "baro_alt_meter"),
        ],
        {"timestamp": t, "baro_timestamp_relative": rel, "baro_alt_meter": np.full(n, 55.0)},
    )
    _gps_old(b, n=3)
    log = _read(b.write(tmp_path / "c.ulg"))
    assert log.source.baro_channel.topic == "sensor_combined"
    assert int(log.baro.t_ns[0]) == (UTC0_US + 7_000 + 2_000_000 - 400) * 1000
    assert np.isnan(log.baro.alt_m[2])  # invalid relative timestamp: no baro sample
    assert np.count_nonzero(np.isfinite(log.baro.alt_m)) == 5
    assert log.source.counts["baro_invalid_relative_timestamp"] == 1


def _bias_log(tmp_path: Path, bias: float, ref_alt: float, with_lpos: bool = True) -> Path:
    b = UlogBuilder()
    _air(b, alt0=488.1)
    n = 10
    t = 2_050_000 + np.arange(n) * 200_000
    b.topic(
        "vehicle_gps_position",
        GPS_OLD_FIELDS,
        {
            "timestamp": t,
            "alt": np.full(n, 488_000),
            "epv": np.full(n, 1.0),
            "fix_type": np.full(n, 3),
        },
    )
    tb = 2_500_000 + np.arange(4) * 1_000_000
    b.topic(
        "estimator_baro_bias",
        BIAS_FIELDS,
        {
            "timestamp": tb,
            "timestamp_sample": tb,
            "device_id": np.full(4, 77),
            "bias": bias + np.arange(4) * 0.01,
            "bias_var": np.full(4, 0.04),
        },
    )
    if with_lpos:
        tl = 2_000_000 + np.arange(30) * 200_000
        b.topic(
            "vehicle_local_position",
            LPOS_FIELDS,
            {
                "timestamp": tl,
                "z": np.zeros(30),
                "ref_alt": np.full(30, ref_alt),
                "z_global": np.ones(30),
            },
        )
    return b.write(tmp_path / "bias.ulg")


def test_px4_bias_relative_to_ekf_origin_is_put_on_gps_datum(tmp_path: Path) -> None:
    # PX4 <= 1.15: bias = baro - local height = 488.1 - 0 with the origin at 487.95 m.
    log = _read(_bias_log(tmp_path, bias=488.1, ref_alt=487.95))
    b = log.aux["b_px4_m"]
    assert not b.interpolate
    np.testing.assert_allclose(b.values, 0.15 + np.arange(4) * 0.01, atol=1e-4)
    np.testing.assert_allclose(log.aux["b_var_px4_m2"].values, 0.04, rtol=1e-6)
    assert any("ref_alt" in line and "minus" in line for line in log.source.selection)


def test_px4_bias_on_altitude_datum_is_kept(tmp_path: Path) -> None:
    # Global-altitude EKF: bias = baro - AMSL height, already our convention.
    log = _read(_bias_log(tmp_path, bias=0.1, ref_alt=487.95))
    np.testing.assert_allclose(log.aux["b_px4_m"].values, 0.1 + np.arange(4) * 0.01, atol=1e-5)
    assert any("already on the altitude datum" in line for line in log.source.selection)


def test_px4_bias_without_local_position_as_logged(tmp_path: Path) -> None:
    log = _read(_bias_log(tmp_path, bias=488.1, ref_alt=0.0, with_lpos=False))
    np.testing.assert_allclose(log.aux["b_px4_m"].values[0], 488.1, rtol=1e-6)
    assert any("as logged" in line for line in log.source.selection)


def test_missing_baro_lists_channels(tmp_path: Path) -> None:
    b = UlogBuilder()
    _gps_old(b)
    b.topic("cpuload", [("uint64_t", "timestamp"), ("float", "load")], {"timestamp": [5]})
    with pytest.raises(
        ChannelError, match=r"no baro channel found; channels: cpuload .*vehicle_gps"
    ):
        _read(b.write(tmp_path / "nobaro.ulg"))


def test_missing_gps_lists_channels(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    with pytest.raises(ChannelError, match=r"no gps channel found; channels: vehicle_air_data"):
        _read(b.write(tmp_path / "nogps.ulg"))


def test_truncated_in_data_section_reads_what_is_there(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b, n=50)
    _gps_old(b, n=10)
    data = b.build()
    path = tmp_path / "cut.ulg"
    path.write_bytes(data[:-7])  # cut inside the last GPS message
    log = _read(path)
    assert len(log.baro) == 50
    assert len(log.gps) == 9
    last_start = len(data) - len(b.data[-1])  # the cut message starts here
    assert log.source.completeness == pytest.approx(last_start / (len(data) - 7))
    assert any("truncated" in w for w in log.source.warnings)
    assert log.source.counts["truncated_bytes"] > 0


def test_truncated_in_definitions_is_corrupt(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b)
    _gps_old(b)
    path = tmp_path / "cut.ulg"
    path.write_bytes(b.build()[:120])
    with pytest.raises(CorruptLogError, match="no ULog data section"):
        _read(path)


def test_bad_header_is_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "short.ulg"
    path.write_bytes(ULOG_MAGIC + b"\x01\x00")
    with pytest.raises(CorruptLogError, match="bad or short header"):
        _read(path)


def test_corrupt_bytes_in_the_middle_are_skipped(tmp_path: Path) -> None:
    b = UlogBuilder()
    _air(b, n=20)
    _gps_old(b, n=10)
    data = b.build()
    # Insert garbage followed by a sync marker between two data messages.
    cut = len(data) - 10 * len(b.data[-1])
    garbage = b"\x00\x00\x00" + bytes(range(5)) + b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
    path = tmp_path / "corrupt.ulg"
    path.write_bytes(data[:cut] + garbage + data[cut:])
    log = _read(path)
    assert len(log.baro) == 20
    assert len(log.gps) == 10
    assert log.source.completeness < 1.0
    assert any("corrupt" in w for w in log.source.warnings)


def test_a_damaged_timestamp_beyond_int64_is_not_an_internal_error(tmp_path: Path) -> None:
    """A data message's uint64 time of 2^64 - 1 (damaged bytes): the scan skips it in the
    rates (it used to raise OverflowError from its int64 array: exit 70)."""
    b = UlogBuilder()
    _air(b, n=20)
    _gps_old(b, n=10)
    data = bytearray(b.build())
    at = data.find(b.data[3]) + 5  # after the message header and id: its timestamp
    data[at : at + 8] = b"\xff" * 8
    path = tmp_path / "damaged_time.ulg"
    path.write_bytes(bytes(data))
    reader = UlogReader(path, ReadOptions())
    topics = {t.name: t for t in reader._get_scan().topics}
    air = topics["vehicle_air_data"]
    assert air.count == 20 and air.t_last_us is not None and air.t_last_us < 1 << 63
    log = reader.read()
    assert len(log.gps) == 10
    assert 0 < len(log.baro) <= 20
