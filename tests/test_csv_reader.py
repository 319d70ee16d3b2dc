import dataclasses
from pathlib import Path

import numpy as np
import pytest

from zsb_replay.errors import (
    ChannelError,
    ConfigError,
    CorruptLogError,
    DataError,
    OutputError,
)
from zsb_replay.readers import open_log, read_log
from zsb_replay.readers.base import CsvOptions, ReadOptions
from zsb_replay.readers.csv_reader import CsvReader
from zsb_replay.schema import validate_sensor_log
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers.csv import write_csv
from zsb_replay.writers.streams import FlightStreams

HEADER = (
    "timestamp_ns,baro_pressure_pa,gps_alt_m,gps_var_m2,lat_deg,lon_deg,gps_fix,"
    "h_true_m,a_true,b_true_m"
)
T0 = 1_700_000_000_000_000_000


def _write(tmp_path: Path, text: str | bytes, name: str = "log.csv") -> Path:
    path = tmp_path / name
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(text)
    return path


def _read(path: Path, **csv_options):
    log = CsvReader(path, ReadOptions(csv=CsvOptions(**csv_options))).read()
    validate_sensor_log(log)
    return log


def _bits(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.int64)


def _streams(**kw) -> FlightStreams:
    base = {
        "baro_t_ns": np.array([T0, T0 + 50], dtype=np.int64),
        "baro_pressure_pa": np.array([95000.5, 95001.25]),
        "gps_t_ns": np.array([T0 + 25], dtype=np.int64),
        "gps_alt_m": np.array([512.0]),
        "gps_var_m2": np.array([4.0]),
        "gps_lat_deg": np.array([47.0]),
        "gps_lon_deg": np.array([8.0]),
        "gps_fix_ok": np.array([True]),
    }
    base.update(kw)
    return FlightStreams(**base)


# ------------------------------------------------------------------ round trip


@pytest.mark.parametrize("reports_variance", [True, False])
def test_simulate_write_read_round_trip_is_exact(tmp_path, reports_variance):
    params = SimulationParams(
        duration_s=120.0,
        outages=((30.0, 45.0),),
        gps_reports_variance=reports_variance,
    )
    s = simulate_flight(params, seed=21).streams
    path = tmp_path / "flight.csv"
    write_csv(path, s)
    log = _read(path)
    assert np.array_equal(log.baro.t_ns, s.baro_t_ns)
    assert np.array_equal(_bits(log.baro.pressure_pa), _bits(s.baro_pressure_pa))
    assert np.all(np.isnan(log.baro.alt_m))
    assert np.array_equal(log.gps.t_ns, s.gps_t_ns)
    for got, want in (
        (log.gps.alt_m, s.gps_alt_m),
        (log.gps.var_m2, s.gps_var_m2),
        (log.gps.lat_deg, s.gps_lat_deg),
        (log.gps.lon_deg, s.gps_lon_deg),
    ):
        assert np.array_equal(got, want, equal_nan=True)
        finite = np.isfinite(want)
        assert np.array_equal(_bits(got[finite]), _bits(want[finite]))
    assert np.array_equal(log.gps.fix_ok, s.gps_fix_ok)
    assert np.count_nonzero(~log.gps.fix_ok) == 75
    assert sorted(log.aux) == ["a_true", "b_true_m", "h_true_m"]
    for name, want in (("h_true_m", s.h_true_m), ("a_true", s.a_true), ("b_true_m", s.b_true_m)):
        assert np.array_equal(log.aux[name].t_ns, s.truth_t_ns)
        assert np.array_equal(_bits(log.aux[name].values), _bits(want))
    src = log.source
    assert src.format == "csv"
    assert src.time_source == "file"
    assert src.time_is_utc is True
    assert src.completeness == 1.0
    assert src.counts["no_timestamp"] == 0
    assert src.counts["unparseable_cells"] == 0
    assert src.warnings == []
    assert src.baro_channel is not None
    assert src.baro_channel.topic == "baro_pressure_pa"
    assert src.baro_channel.count == len(s.baro_t_ns)
    assert src.gps_channel is not None
    assert src.gps_channel.count == len(s.gps_t_ns)
    assert src.gps_channel.t_start_ns == s.gps_t_ns[0]
    assert src.gps_channel.t_end_ns == s.gps_t_ns[-1]
    assert [c.role for c in src.channels] == ["baro", "gps", "truth"]
    assert "baro: column 'baro_pressure_pa' as pressure in Pa (header name)" in src.selection
    assert "time: column 'timestamp_ns' as time in ns (header name)" in src.selection


def test_writer_layout_empty_cells_and_fix_flags(tmp_path):
    s = _streams(
        gps_t_ns=np.array([T0 + 25, T0 + 50], dtype=np.int64),
        gps_alt_m=np.array([512.0, np.nan]),
        gps_var_m2=np.array([4.0, np.nan]),
        gps_lat_deg=np.array([47.0, np.nan]),
        gps_lon_deg=np.array([8.0, np.nan]),
        gps_fix_ok=np.array([True, False]),
    )
    path = tmp_path / "out.csv"
    write_csv(path, s)
    lines = path.read_text().splitlines()
    assert lines[0] == "timestamp_ns,baro_pressure_pa,gps_alt_m,gps_var_m2,lat_deg,lon_deg,gps_fix"
    assert lines[1:] == [
        f"{T0},95000.5,,,,,",
        f"{T0 + 25},,512,4,47,8,1",
        f"{T0 + 50},95001.25,,,,,0",  # same stamp as a baro sample: one row
    ]
    log = _read(path)
    assert np.array_equal(log.gps.fix_ok, [True, False])
    assert np.array_equal(log.baro.t_ns, s.baro_t_ns)


def test_writer_truth_columns_and_duplicate_and_unsorted_stamps(tmp_path):
    s = _streams(
        baro_t_ns=np.array([T0 + 100, T0, T0], dtype=np.int64),
        baro_pressure_pa=np.array([3.0, 1.0, 2.0]),
        truth_t_ns=np.array([T0, T0 + 100], dtype=np.int64),
        h_true_m=np.array([10.0, 11.0]),
        a_true=np.array([0.01, 0.02]),
        b_true_m=np.array([5.0, 6.0]),
    )
    path = tmp_path / "out.csv"
    write_csv(path, s)
    lines = path.read_text().splitlines()
    assert lines[0] == HEADER
    assert len(lines) == 1 + 4  # T0 twice (duplicate baro stamp), T0 + 25, T0 + 100
    log = _read(path)
    assert np.array_equal(log.baro.t_ns, [T0, T0, T0 + 100])
    assert np.array_equal(log.baro.pressure_pa, [1.0, 2.0, 3.0])
    assert np.array_equal(log.aux["h_true_m"].values, [10.0, 11.0])


def test_writer_floats_round_trip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(17)
    n = 5000
    values = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
    values[:6] = [5e-324, -0.0, 0.1 + 0.2, 1e16, 2.0**53 + 2, -1.7976931348623157e308]
    t = np.arange(n, dtype=np.int64) * 10
    s = _streams(
        baro_t_ns=t,
        baro_pressure_pa=values,
        gps_t_ns=t + 5,
        gps_alt_m=values[::-1].copy(),
        gps_var_m2=np.abs(values),
        gps_lat_deg=values,
        gps_lon_deg=values,
        gps_fix_ok=np.ones(n, dtype=bool),
    )
    path = tmp_path / "floats.csv"
    write_csv(path, s)
    log = _read(path)
    assert np.array_equal(_bits(log.baro.pressure_pa), _bits(values))
    assert np.array_equal(_bits(log.gps.alt_m), _bits(values[::-1]))
    assert np.signbit(log.baro.pressure_pa[1])


def test_writer_refuses_existing_output_unless_forced(tmp_path):
    path = tmp_path / "out.csv"
    path.write_text("old")
    with pytest.raises(OutputError, match="exists; pass --force"):
        write_csv(path, _streams())
    assert path.read_text() == "old"
    write_csv(path, _streams(), force=True)
    assert path.read_text().startswith("timestamp_ns,")


def test_writer_rejects_inconsistent_lengths(tmp_path):
    with pytest.raises(ValueError, match="baro arrays"):
        write_csv(tmp_path / "x.csv", _streams(baro_pressure_pa=np.array([1.0])))


# ------------------------------------------------------------- names and units


@pytest.mark.parametrize(
    ("header", "row", "t_ns", "baro", "gps_alt", "gps_var"),
    [
        (
            "time_s,pressure_hpa,gps_alt_ft,gps_std_m",
            "1700000000.25,1013.25,1000,2",
            T0 + 250_000_000,
            ("pressure", 101325.0),
            304.8,
            4.0,
        ),
        (
            "timestamp_ms,baro_alt_m,gps_altitude_m,vacc_m",
            "1700000000123,500.5,510.5,1.5",
            T0 + 123_000_000,
            ("alt", 500.5),
            510.5,
            2.25,
        ),
        (
            "t_us,pressure_kpa,alt_msl_m,epv_ft",
            "1700000000000001,95.5,400,10",
            T0 + 1000,
            ("pressure", 95500.0),
            400.0,
            (10 * 0.3048) ** 2,
        ),
        (
            " Time , Pressure , GPS_Alt , GPS_VAR_M2 ",
            "12.5,90000,700,9",
            12_500_000_000,
            ("pressure", 90000.0),
            700.0,
            9.0,
        ),
        (
            "t_ns,baro_alt_ft,gps_alt,gps_vacc_m",
            "42,1000,100,3",
            42,
            ("alt", 304.8),
            100.0,
            9.0,
        ),
        (
            "time_boot_ms,baro_altitude_m,gps_alt_m",
            "1500,20,30",
            1_500_000_000,
            ("alt", 20.0),
            30.0,
            None,
        ),
        (
            "timestamp_us,pressure_alt_m,gps_alt_m,gps_var_ft2",
            "7,20,30,1",
            7000,
            ("alt", 20.0),
            30.0,
            0.3048**2,
        ),
    ],
)
def test_header_names_and_units(tmp_path, header, row, t_ns, baro, gps_alt, gps_var):
    log = _read(_write(tmp_path, f"{header}\n{row}\n"))
    assert log.baro.t_ns.tolist() == [t_ns]
    kind, value = baro
    if kind == "pressure":
        assert log.baro.pressure_pa is not None
        assert log.baro.pressure_pa[0] == pytest.approx(value, rel=1e-15)
        assert np.isnan(log.baro.alt_m[0])
    else:
        assert log.baro.pressure_pa is None
        assert log.baro.alt_m[0] == pytest.approx(value, rel=1e-15)
    assert log.gps.alt_m[0] == pytest.approx(gps_alt, rel=1e-15)
    if gps_var is None:
        assert np.isnan(log.gps.var_m2[0])
    else:
        assert log.gps.var_m2[0] == pytest.approx(gps_var, rel=1e-12)
    assert log.gps.fix_ok.tolist() == [True]


def test_epoch_seconds_are_utc_and_relative_seconds_are_not(tmp_path):
    log = _read(_write(tmp_path, "time_s,pressure,gps_alt\n1700000000.5,1,2\n"))
    assert log.source.time_is_utc is True
    log = _read(_write(tmp_path, "time_s,pressure,gps_alt\n3.5,1,2\n", "rel.csv"))
    assert log.source.time_is_utc is False
    assert log.baro.t_ns.tolist() == [3_500_000_000]


def test_iso_datetimes_naive_is_utc_and_offsets_are_converted(tmp_path):
    text = (
        "time,pressure_pa,gps_alt_m\n"
        "2023-04-28T13:20:10.5Z,100000,1\n"
        "2023-04-28 13:20:11,100001,2\n"
        "2023-04-28T15:20:12.123456789+02:00,100002,3\n"
    )
    log = _read(_write(tmp_path, text))
    base = 1_682_688_010_000_000_000  # 2023-04-28T13:20:10Z
    assert log.baro.t_ns.tolist() == [
        base + 500_000_000,
        base + 1_000_000_000,
        base + 2_123_456_789,
    ]
    assert log.source.time_is_utc is True
    assert any("ISO 8601" in line for line in log.source.selection)


def test_naive_iso_only_uses_the_fast_path(tmp_path):
    text = "timestamp,baro_alt_m,gps_alt_m\n2023-04-28T13:20:10.25,5,6\n2023-04-28T13:20:11,7,8\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1_682_688_010_250_000_000, 1_682_688_011_000_000_000]


def test_lat_lon_and_fix_variants(tmp_path):
    text = (
        "time_s,baro_alt_m,gps_alt_m,latitude,lng,fix\n"
        "1,10,20,47.5,8.25,true\n"
        "2,11,,47.6,8.26,false\n"  # no altitude but fix 0: a no-fix GPS row
        "3,12,,,,1\n"  # no altitude, fix 1: no GPS row
        "4,13,23,47.7,8.27,0\n"
    )
    log = _read(_write(tmp_path, text))
    assert log.gps.t_ns.tolist() == [1_000_000_000, 2_000_000_000, 4_000_000_000]
    assert log.gps.fix_ok.tolist() == [True, False, False]
    assert np.array_equal(log.gps.alt_m, [20.0, np.nan, 23.0], equal_nan=True)
    assert log.gps.lat_deg.tolist() == [47.5, 47.6, 47.7]
    assert log.gps.lon_deg.tolist() == [8.25, 8.26, 8.27]
    assert len(log.baro) == 4
    assert log.source.gps_channel is not None
    assert log.source.gps_channel.count == 3


def test_fix_column_with_words_and_numbers_falls_back_to_text(tmp_path):
    text = "time_s,baro_alt_m,gps_alt_m,gps_fix\n1,1,1,yes\n2,1,1,3\n3,1,1,no\n4,1,1,maybe\n"
    log = _read(_write(tmp_path, text))
    assert log.gps.fix_ok.tolist() == [True, True, False, True]
    assert log.source.counts["unparseable_cells"] == 1
    assert any("fix column" in w for w in log.source.warnings)


def test_baro_altitude_and_pressure_both_kept(tmp_path):
    text = "t_s,baro_alt_m,baro_pressure_pa,gps_alt_m\n1,100,,\n2,,95000,\n3,,,50\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1_000_000_000, 2_000_000_000]
    assert np.array_equal(log.baro.alt_m, [100.0, np.nan], equal_nan=True)
    assert log.baro.pressure_pa is not None
    assert np.array_equal(log.baro.pressure_pa, [np.nan, 95000.0], equal_nan=True)
    assert log.gps.t_ns.tolist() == [3_000_000_000]
    assert log.source.baro_channel is not None
    assert log.source.baro_channel.topic == "baro_alt_m+baro_pressure_pa"


# ---------------------------------------------------------------- options


def test_headerless_file_with_numbered_columns(tmp_path):
    path = _write(tmp_path, "1.0,101325,100.0,2\n2.0,101300,,\n3.5,101290,101.5,3\n")
    log = _read(
        path,
        columns={"time": "1", "baro_pressure": "2", "gps_alt": "3", "gps_std": "4"},
        units={"baro_pressure": "Pa"},
    )
    assert log.baro.t_ns.tolist() == [1_000_000_000, 2_000_000_000, 3_500_000_000]
    assert log.baro.pressure_pa is not None
    assert log.baro.pressure_pa.tolist() == [101325.0, 101300.0, 101290.0]
    assert log.gps.alt_m.tolist() == [100.0, 101.5]
    assert log.gps.var_m2.tolist() == [4.0, 9.0]
    assert "baro: column 2 as pressure in Pa (--csv-column baro_pressure=2)" in (
        log.source.selection
    )
    assert log.source.baro_channel is not None
    assert log.source.baro_channel.topic == "column 2"


def test_header_option_overrides_detection(tmp_path):
    # A first row of numbers is data unless told otherwise.
    path = _write(tmp_path, "1,2,3\n4,5,6\n7,8,9\n")
    cols = {"time": "1", "baro_alt": "2", "gps_alt": "3"}
    assert len(_read(path, columns=cols).baro) == 3
    assert len(_read(path, columns=cols, header=True).baro) == 2
    named = _write(tmp_path, "t,alt,gps\n1,2,3\n", "named.csv")
    log = _read(named, columns={"time": "t", "baro_alt": "ALT", "gps_alt": "gps"})
    assert log.baro.alt_m.tolist() == [2.0]
    with pytest.raises(ChannelError, match="no header row, name columns by 1-based number"):
        _read(named, columns={"time": "t", "baro_alt": "alt", "gps_alt": "gps"}, header=False)


def test_units_option_overrides_the_name(tmp_path):
    path = _write(tmp_path, "time_ms,pressure,gps_alt_m\n1500,1013.25,100\n")
    log = _read(path, units={"time": "s", "baro_pressure": "hPa", "gps_alt": "ft"})
    assert log.baro.t_ns.tolist() == [1500 * 1_000_000_000]
    assert log.baro.pressure_pa is not None
    assert log.baro.pressure_pa[0] == pytest.approx(101325.0)
    assert log.gps.alt_m[0] == pytest.approx(30.48)


def test_date_and_time_columns_with_a_format(tmp_path):
    # Like a balloon logger: headerless, pressure in column 2, GPS feet in column 3,
    # date MM/DD/YYYY and time HH:MM:SS.s in columns 4 and 5.
    text = (
        "21.5,97946.00,\n"
        "25.1,98097.00,810,04/28/2023,13:20:10.0\n"
        "26.0,98100.00,809,04/28/2023,13:20:46.5\n"
    )
    log = _read(
        _write(tmp_path, text, "DATALOG.TXT"),
        columns={"time": "5", "date": "4", "baro_pressure": "2", "gps_alt": "3"},
        units={"gps_alt": "ft"},
        time_format="%m/%d/%Y %H:%M:%S.%f",
    )
    base = 1_682_688_010_000_000_000
    assert log.baro.t_ns.tolist() == [base, base + 36_500_000_000]
    assert log.gps.alt_m.tolist() == pytest.approx([810 * 0.3048, 809 * 0.3048])
    assert log.source.counts["no_timestamp"] == 1
    assert log.source.counts["short_rows"] == 1
    assert log.source.time_is_utc is True
    assert any("columns 4 (date) + 5 (time)" in line for line in log.source.selection)


def test_time_format_without_fraction_uses_strptime(tmp_path):
    text = "when,baro_alt_m,gps_alt_m\n28.04.2023 13:20:10,1,2\nbad,3,4\n"
    log = _read(_write(tmp_path, text), columns={"time": "when"}, time_format="%d.%m.%Y %H:%M:%S")
    assert log.baro.t_ns.tolist() == [1_682_688_010_000_000_000]
    assert log.source.counts["no_timestamp"] == 1


@pytest.mark.parametrize(
    ("text", "name", "options"),
    [
        ("t_s;baro_alt_m;gps_alt_m\n1,5;100,25;200,75\n", "semi.csv", {}),
        ("t_s\tbaro_alt_m\tgps_alt_m\n1.5\t100.25\t200.75\n", "tab.tsv", {}),
        ("t_s|baro_alt_m|gps_alt_m\n1.5|100.25|200.75\n", "pipe.csv", {"delimiter": "|"}),
    ],
)
def test_delimiters(tmp_path, text, name, options):
    log = _read(_write(tmp_path, text, name), **options)
    assert log.baro.t_ns.tolist() == [1_500_000_000]
    assert log.baro.alt_m.tolist() == [100.25]
    assert log.gps.alt_m.tolist() == [200.75]


def test_crlf_bom_quotes_and_latin1(tmp_path):
    text = '\ufeff"timestamp_ns","baro_alt_m","gps_alt_m","note"\r\n1,2,3,"a, b"\r\n4,5,6,x\r\n'
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1, 4]
    assert log.gps.alt_m.tolist() == [3.0, 6.0]
    latin = "time_s,baro_alt_m,gps_alt_m,temp_\xb0C\n1,2,3,20\n".encode("latin-1")
    log = _read(_write(tmp_path, latin, "latin.csv"))
    assert log.baro.alt_m.tolist() == [2.0]


# ------------------------------------------------------- ragged and bad rows


def test_short_rows_are_padded_with_empty_fields(tmp_path):
    text = (
        "timestamp_ns,baro_pressure_pa,gps_alt_m,gps_fix\n"
        "1,100000,\n"  # a logger that writes "t,p," without its GPS fields
        "2,100001\n"
        "3,100002,50,1\n"
        "4,,\n"
    )
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1, 2, 3]
    assert log.baro.pressure_pa is not None
    assert log.baro.pressure_pa.tolist() == [100000.0, 100001.0, 100002.0]
    assert log.gps.t_ns.tolist() == [3]
    assert log.source.counts["short_rows"] == 3
    assert any("fewer fields" in w for w in log.source.warnings)


def test_headerless_rows_wider_than_the_first_are_read(tmp_path):
    text = "1,100000\n2,100001,50,x\n\n3,100002,51,y\n"
    log = _read(_write(tmp_path, text), columns={"time": "1", "baro_pressure": "2", "gps_alt": "3"})
    assert log.baro.t_ns.tolist() == [1_000_000_000, 2_000_000_000, 3_000_000_000]
    assert log.gps.alt_m.tolist() == [50.0, 51.0]
    assert log.source.counts["short_rows"] == 1


def test_rows_longer_than_the_header_are_skipped_and_counted(tmp_path):
    text = "t_ns,baro_alt_m,gps_alt_m\n1,2,3\n4,5,6,7\n8,9,10\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1, 8]
    assert log.source.counts["long_rows"] == 1
    assert any("more fields" in w for w in log.source.warnings)


def test_rows_without_a_timestamp_are_dropped_and_counted(tmp_path):
    text = "timestamp_ns,baro_alt_m,gps_alt_m\n1,10,20\n,11,21\nabc,12,22\n4,13,23\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1, 4]
    assert log.gps.t_ns.tolist() == [1, 4]
    assert log.source.counts["no_timestamp"] == 2
    assert any("2 of 4 rows have no usable time stamp" in w for w in log.source.warnings)


def test_unparseable_cells_become_nan_and_are_counted(tmp_path):
    text = "time_s,pressure_pa,gps_alt_m\n1,100000,20\n2,n/a,21\n3,oops,x\n4, 100003 ,23\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [1_000_000_000, 4_000_000_000]  # "n/a" is empty
    assert log.baro.pressure_pa is not None
    assert log.baro.pressure_pa.tolist() == [100000.0, 100003.0]
    assert log.gps.t_ns.tolist() == [1_000_000_000, 2_000_000_000, 4_000_000_000]
    assert log.source.counts["unparseable_cells"] == 2
    assert any("column 'pressure_pa'" in w and "not numbers" in w for w in log.source.warnings)
    assert any("column 'gps_alt_m'" in w for w in log.source.warnings)


def test_decimal_nanoseconds_in_an_integer_column(tmp_path):
    text = "timestamp_ns,baro_alt_m,gps_alt_m\n1700000000000000000,1,2\n1.5e3,3,4\n"
    log = _read(_write(tmp_path, text))
    assert log.baro.t_ns.tolist() == [T0, 1500]


# ---------------------------------------------------------------- channels


def test_channels_without_reading_the_series(tmp_path):
    s = simulate_flight(SimulationParams(duration_s=20.0), seed=3).streams
    path = tmp_path / "f.csv"
    write_csv(path, s)
    reader = CsvReader(path, ReadOptions())
    infos = reader.channels()
    assert [(c.role, c.count) for c in infos] == [
        ("baro", len(s.baro_t_ns)),
        ("gps", len(s.gps_t_ns)),
        ("truth", len(s.truth_t_ns)),
    ]
    assert infos[0].t_start_ns == s.baro_t_ns[0]
    assert infos[0].t_end_ns == s.baro_t_ns[-1]
    assert infos[0].rate_hz == pytest.approx(20.0)
    assert all(c.msgtype == "csv" and c.encoding == "csv" for c in infos)


def test_channels_lists_what_exists_even_without_gps(tmp_path):
    reader = CsvReader(_write(tmp_path, "time_s,pressure\n1,2\n"), ReadOptions())
    assert [c.role for c in reader.channels()] == ["baro"]


def test_detect_by_content(tmp_path):
    assert CsvReader.detect(tmp_path / "x.log", b"timestamp_ns,baro_pressure_pa\n1,2")
    assert CsvReader.detect(tmp_path / "x", b'"time_s";"pressure"')
    assert not CsvReader.detect(tmp_path / "x.csv", b"a,b\n1,2\n")
    assert not CsvReader.detect(tmp_path / "x.mcap", b"\x89MCAP0\r\n")
    assert not CsvReader.detect(tmp_path / "x.bag", b"#ROSBAG V2.0\n")
    assert not CsvReader.detect(tmp_path, b"")
    assert CsvReader.suffixes == (".csv", ".txt", ".tsv")


# ------------------------------------------------------------------ errors


def test_no_time_column(tmp_path):
    path = _write(tmp_path, "clock,pressure,gps_alt\n1,2,3\n")
    with pytest.raises(ChannelError, match="no time column") as info:
        _read(path)
    message = str(info.value)
    assert str(path) in message
    assert "'clock', 'pressure', 'gps_alt'" in message
    assert "timestamp_ns" in message
    assert "--csv-column time=NAME" in message


def test_no_baro_column(tmp_path):
    path = _write(tmp_path, "time_s,temp,gps_alt\n1,2,3\n")
    with pytest.raises(ChannelError, match="no baro column") as info:
        _read(path)
    assert "--csv-column baro_pressure=NAME" in str(info.value)
    assert "'temp'" in str(info.value)
    assert "baro_alt_m" in str(info.value)


def test_no_gps_column(tmp_path):
    path = _write(tmp_path, "time_s,pressure\n1,2\n")
    with pytest.raises(ChannelError, match="no GPS altitude column") as info:
        _read(path)
    assert "--csv-column gps_alt=NAME" in str(info.value)
    assert "gps_alt_m" in str(info.value)


def test_headerless_missing_roles_show_the_first_row(tmp_path):
    path = _write(tmp_path, "1,2,3\n4,5,6\n")
    with pytest.raises(ChannelError, match=r"no header row; 3 columns, first row: 1='1'"):
        _read(path)


def test_binary_garbage_is_corrupt(tmp_path):
    rng = np.random.default_rng(5)
    path = _write(tmp_path, rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), "junk.csv")
    with pytest.raises(CorruptLogError, match="not a CSV text file"):
        _read(path)
    high = _write(tmp_path, bytes(range(128, 256)) * 40, "high.csv")
    with pytest.raises(CorruptLogError, match="not a CSV text file"):
        _read(high)


def test_empty_and_header_only_files(tmp_path):
    with pytest.raises(CorruptLogError, match="empty"):
        _read(_write(tmp_path, b"", "empty.csv"))
    with pytest.raises(CorruptLogError, match="only blank lines"):
        _read(_write(tmp_path, "\n\n  \n", "blank.csv"))
    with pytest.raises(DataError, match="header but no data rows"):
        _read(_write(tmp_path, "timestamp_ns,baro_alt_m,gps_alt_m\n", "header.csv"))


def test_header_narrower_than_every_row(tmp_path):
    path = _write(tmp_path, "t_s,baro_alt_m\n1,2,3\n4,5,6\n")
    with pytest.raises(DataError, match="every data row has more fields than the header"):
        _read(path)


def test_no_usable_timestamp_at_all(tmp_path):
    path = _write(tmp_path, "time,baro_alt_m,gps_alt_m\nnoon,1,2\nlater,3,4\n")
    with pytest.raises(DataError, match="no row has a usable time stamp"):
        _read(path)


def test_unknown_role_and_missing_columns(tmp_path):
    path = _write(tmp_path, "time_s,pressure,gps_alt\n1,2,3\n")
    with pytest.raises(ChannelError, match="unknown CSV role 'altitude'") as info:
        _read(path, columns={"altitude": "pressure"})
    assert "'time_s', 'pressure', 'gps_alt'" in str(info.value)
    with pytest.raises(ChannelError, match="unknown CSV role 'speed'"):
        _read(path, units={"speed": "m"})
    with pytest.raises(ChannelError, match=r"column 'press' \(from --csv-column baro_pressure"):
        _read(path, columns={"baro_pressure": "press"})
    with pytest.raises(ChannelError, match=r"column 4 .* does not exist; the file has 3 columns"):
        _read(path, columns={"gps_alt": "4"})
    with pytest.raises(ChannelError, match="date column needs a time column"):
        _read(path, columns={"date": "1"})


@pytest.mark.parametrize(
    ("units", "match"),
    [
        ({"baro_pressure": "psi"}, "unit 'psi' for CSV role 'baro_pressure'"),
        ({"lat": "rad"}, "takes no unit"),
        ({"time": "fortnight"}, "unit 'fortnight'"),
    ],
)
def test_bad_units_are_config_errors(tmp_path, units, match):
    path = _write(tmp_path, "time_s,pressure,gps_alt\n1,2,3\n")
    with pytest.raises(ConfigError, match=match):
        _read(path, units=units)


def test_bad_delimiter_option(tmp_path):
    path = _write(tmp_path, "time_s,pressure,gps_alt\n1,2,3\n")
    with pytest.raises(ConfigError, match="delimiter must be one character"):
        _read(path, delimiter=";;")


def test_options_dataclass_is_what_the_reader_reads(tmp_path):
    # ReadOptions carries CsvOptions; the reader takes nothing else.
    path = _write(tmp_path, "a,b,c\n1,2,3\n")
    opts = dataclasses.replace(
        ReadOptions(), csv=CsvOptions(columns={"time": "a", "baro_alt": "b", "gps_alt": "c"})
    )
    log = CsvReader(path, opts).read()
    assert log.gps.alt_m.tolist() == [3.0]


def test_front_opens_csv_by_content_and_by_suffix(tmp_path):
    for module in ("mcap_reader", "rosbag_reader"):
        pytest.importorskip(
            f"zsb_replay.readers.{module}", reason="the front imports every reader module"
        )
    s = simulate_flight(SimulationParams(duration_s=5.0), seed=1).streams
    by_content = tmp_path / "flight.log"
    write_csv(by_content, s)
    assert isinstance(open_log(by_content), CsvReader)
    assert np.array_equal(read_log(by_content).baro.t_ns, s.baro_t_ns)
    by_suffix = _write(tmp_path, "t,alt,gps\n1,2,3\n", "other.txt")
    assert isinstance(open_log(by_suffix), CsvReader)


# --- rows without a time stamp: --csv-untimed interpolate ---------------------------------


def test_untimed_rows_interpolated_between_timed_neighbours(tmp_path):
    import dataclasses

    from zsb_replay.readers.base import CsvOptions, ReadOptions
    from zsb_replay.readers.csv_reader import CsvReader, interpolate_untimed

    t = np.array([0, 10, 0, 0, 40, 0, 50, 0, 0, 0, 0, 0, 0, 0, 0, 1000], dtype=np.int64)
    valid = t > 0
    valid[0] = True
    out_t, out_v, filled = interpolate_untimed(t, valid)
    assert out_t[2:4].tolist() == [20, 30]
    assert out_t[5] == 45
    # 8 untimed rows across a 950-ns gap at a 10-ns period: not bridged (a logger restart).
    assert not out_v[7:15].any()
    assert filled == 3

    path = tmp_path / "logger.txt"
    path.write_text(
        "98000,,,\n"  # before the first timed row: stays untimed
        "98001,300,2023-04-28 13:00:00,\n"
        "98002,,,\n"
        "98003,,,\n"
        "98004,303,2023-04-28 13:00:30,\n"
    )
    base = CsvOptions(
        columns={"baro_pressure": "1", "gps_alt": "2", "time": "3"},
        header=False,
        time_format="%Y-%m-%d %H:%M:%S",
    )
    dropped = CsvReader(path, ReadOptions(csv=base)).read()
    assert len(dropped.baro) == 2 and dropped.source.counts["no_timestamp"] == 3
    assert any("--csv-untimed interpolate" in w for w in dropped.source.warnings)
    opts = ReadOptions(csv=dataclasses.replace(base, untimed="interpolate"))
    log = CsvReader(path, opts).read()
    assert log.baro.pressure_pa is not None
    assert log.baro.pressure_pa.tolist() == [98001, 98002, 98003, 98004]
    steps_s = np.diff(log.baro.t_ns) / 1e9
    assert np.allclose(steps_s, 10.0)
    assert log.source.counts["interpolated_timestamp"] == 2
    assert log.source.counts["no_timestamp"] == 1


@pytest.mark.parametrize(
    ("name", "sigma_m"),
    [
        ("gps_alt_std", 3.0),
        ("GPS_Alt_Std_m", 3.0),
        ("alt_std_m", 3.0),
        ("vacc", 3.0),
        ("VAcc [m]", 3.0),
        ("v_acc_ft", 3.0 * 0.3048),
        ("epv", 3.0),
        ("Vertical_Accuracy (m)", 3.0),
        ("vertical_accuracy_ft", 3.0 * 0.3048),
    ],
)
def test_accuracy_columns_by_name(tmp_path, name, sigma_m):
    log = _read(_write(tmp_path, f"time_s,baro_alt_m,gps_alt_m,{name}\n1,10,20,3\n2,11,21,3\n"))
    assert log.gps.var_m2.tolist() == pytest.approx([sigma_m**2] * 2, rel=1e-12)


def test_without_an_accuracy_column_the_default_variance_is_named(tmp_path):
    from zsb_replay.pipeline import replay

    rows = "".join(f"{t},{100 + t},{130 + t},9\n" for t in range(20))
    path = _write(tmp_path, "time_s,baro_alt_m,gps_alt_m,gps_alt_error\n" + rows)
    result = replay(path)
    line = [w for w in result.warnings if "no fix carries its own vertical accuracy" in w]
    assert line and "measurement.gps_var = 6.25 m^2 (2.50 m 1-sigma)" in line[0]
    assert np.all(result.flight.fix_var_m2 == 6.25)
    rows_std = "".join(f"{t},{100 + t},{130 + t},1.5\n" for t in range(20))
    with_std = _write(tmp_path, "time_s,baro_alt_m,gps_alt_m,gps_alt_std\n" + rows_std, "s.csv")
    assert not any("vertical accuracy" in w for w in replay(with_std).warnings)


# --- the parts: delimiter names, line layout, untimed rows, inspect's view ----------------


@pytest.mark.parametrize(
    ("option", "char"),
    [("tab", "\t"), ("TAB", "\t"), ("\\t", "\t"), ("comma", ","), ("Semicolon", ";"),
     ("space", " "), ("|", "|")],
)  # fmt: skip
def test_delimiter_option_by_name(tmp_path, option, char):
    text = char.join(["t_s", "baro_alt_m", "gps_alt_m"]) + "\n" + char.join(["1", "2", "3"]) + "\n"
    log = _read(_write(tmp_path, text), delimiter=option)
    assert log.baro.alt_m.tolist() == [2.0]
    assert log.gps.alt_m.tolist() == [3.0]


@pytest.mark.parametrize("option", ["\n", "\r", '"', "", "tabs", ",,"])
def test_delimiter_option_that_cannot_be_one_names_the_option(tmp_path, option):
    path = _write(tmp_path, "time_s,pressure,gps_alt\n1,2,3\n")
    with pytest.raises(ConfigError, match="delimiter must be one character") as info:
        _read(path, delimiter=option)
    assert info.value.key == "--csv-delimiter"


def _plain_layout(data: bytes, delimiter: bytes) -> tuple[list[int], list[int], list[int]]:
    """Start, content end and field count of each line, one character at a time."""
    starts, ends, fields = [], [], []
    quoted, start, delims = False, 0, 0
    for pos in range(len(data) + 1):
        ch = data[pos : pos + 1]
        if ch == b'"':
            quoted = not quoted
        elif ch == delimiter and not quoted:
            delims += 1
        elif (ch == b"\n" and not quoted) or (ch == b"" and pos > start):
            end = pos - 1 if pos > start and data[pos - 1 : pos] == b"\r" else pos
            starts.append(start)
            ends.append(end)
            fields.append(delims + 1 if end > start else 0)
            start, delims = pos + 1, 0
    return starts, ends, fields


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\n",
        b"1,2\n",
        b'a,"b,c",d\r\n"x\ny",2\n\n1,2,3',  # quoted delimiter and newline, CRLF, no last LF
        b'1,"2"\r\n\r\n"",,\n3',
        b"\r\n5\r",
        b'p;"q;r""s;t";u\n;;\n',
    ],
)
def test_line_layout_matches_a_plain_scan(data):
    from zsb_replay.readers._csv_parse import _line_layout

    delimiter = b";" if b";" in data else b","
    starts, ends, fields = _line_layout(np.frombuffer(data, dtype=np.uint8), delimiter[0])
    assert (starts.tolist(), ends.tolist(), fields.tolist()) == _plain_layout(data, delimiter)


def test_widest_row_of_a_file(tmp_path):
    from zsb_replay.readers._csv_parse import widest_row
    from zsb_replay.readers._csv_sniff import Sniff

    sniff = Sniff(";", False, [], 1, 0, "utf-8", ".", [], True)
    assert widest_row(_write(tmp_path, b'1;2\n"3;4";5;6;7\r\n8\n', "a.csv"), sniff) == 4
    assert widest_row(_write(tmp_path, b"", "empty.csv"), sniff) == 0


def test_headerless_rows_wider_than_the_sample_are_found(tmp_path):
    # A numbered column beyond the first rows' width: the whole file's widest row is used.
    text = "1,100000\n" * 3 + '2,100001,"x,y",50\n'
    log = _read(_write(tmp_path, text), columns={"time": "1", "baro_pressure": "2", "gps_alt": "4"})
    assert log.gps.alt_m.tolist() == [50.0]
    assert log.baro.t_ns.tolist() == [1_000_000_000] * 3 + [2_000_000_000]


def _untimed(t: list[int]) -> tuple[list[int], list[bool], int]:
    from zsb_replay.readers.csv_reader import interpolate_untimed

    t_ns = np.array([max(v, 0) for v in t], dtype=np.int64)
    out_t, out_v, filled = interpolate_untimed(t_ns, np.array([v >= 0 for v in t]))
    times = [int(v) if ok else -1 for v, ok in zip(out_t, out_v, strict=True)]
    return times, out_v.tolist(), filled


def test_untimed_rows_bridge_up_to_three_typical_periods():
    # -1: no time. Adjacent timed rows are 10 ns apart; a run at 30 ns a row (3 x) is
    # bridged, one at 31 ns is not, and nothing is filled before or after the timed rows.
    assert _untimed([-1, 0, 10, -1, 70, 80, -1])[0] == [-1, 0, 10, 40, 70, 80, -1]
    assert _untimed([0, 10, -1, 72, 82])[0] == [0, 10, -1, 72, 82]
    t, valid, filled = _untimed([0, 10, 20, -1, -1, 50, -1, 100, 110])
    assert t == [0, 10, 20, 30, 40, 50, 75, 100, 110] and all(valid) and filled == 3
    # The typical period is that of adjacent timed rows (10 ns here), not of the runs (35).
    assert _untimed([0, 10, -1, 80, -1, 150, -1, 220])[2] == 0
    # Without adjacent timed rows the median of the runs' periods is the typical one (20).
    t, _, filled = _untimed([0, -1, 20, -1, -1, -1, 100, -1, 1000])
    assert t == [0, 10, 20, 40, 60, 80, 100, -1, 1000] and filled == 4
    # A time that does not increase across a run: not bridged, nor is anything later
    # skipped for it.
    assert _untimed([0, 10, 20, -1, 20, 30, -1, 50])[0] == [0, 10, 20, -1, 20, 30, 40, 50]
    # Fewer than two timed rows: nothing to interpolate between.
    assert _untimed([-1, 5, -1]) == ([-1, 5, -1], [False, True, False], 0)
    assert _untimed([-1, -1])[2] == 0


def test_untimed_rows_at_one_nanosecond_a_row():
    # The smallest period (1 ns a row) is a period, not a zero; epoch stamps stay exact.
    assert _untimed([0, 1, 2, -1, 4, 5])[0] == [0, 1, 2, 3, 4, 5]
    assert _untimed([0, -1, 2])[0] == [0, 1, 2]
    epoch = [T0 + 1, T0 + 4, -1, -1, T0 + 13, -1, T0 + 17]
    assert _untimed(epoch)[0] == [T0 + 1, T0 + 4, T0 + 7, T0 + 10, T0 + 13, T0 + 15, T0 + 17]


def test_columns_seen_with_and_without_a_header(tmp_path):
    with_header = CsvReader(_write(tmp_path, "t_s,baro_alt_m\n1,2\n3,4\n", "h.csv"), ReadOptions())
    assert with_header.columns_seen() == (["t_s", "baro_alt_m"], [["1", "2"], ["3", "4"]], True)
    bare = CsvReader(_write(tmp_path, "1,2,3\n4,5,6\n", "b.csv"), ReadOptions())
    assert bare.columns_seen() == (["", "", ""], [["1", "2", "3"], ["4", "5", "6"]], False)
    forced = CsvReader(
        _write(tmp_path, "t_s,baro_alt_m\n1,2\n", "f.csv"),
        ReadOptions(csv=CsvOptions(header=False)),
    )
    names, rows, header = forced.columns_seen()
    assert (names, header) == (["", ""], False) and rows[0] == ["t_s", "baro_alt_m"]


@pytest.mark.parametrize(
    ("cells", "time_format", "want_s"),
    [
        (["2023-04-28T13:20:10.25", "2023-04-28 13:20:11"], None, [0.25, 1.0]),
        (["2023-04-28T13:20:10.5Z", "2023-04-28T15:20:11+02:00"], None, [0.5, 1.0]),
        (["2023-04-28T13:20:10Z", "2023-04-28 13:20:12"], None, [0.0, 2.0]),  # zoned and naive
        (["28.04.2023 13:20:10", "28.04.2023 13:20:12"], "%d.%m.%Y %H:%M:%S", [0.0, 2.0]),
        (["2023-04-28 13:20:10.5", "2023-04-28 13:20:11.000000001"], "%Y-%m-%d %H:%M:%S.%f",
         [0.5, 1.000000001]),
        (["2023-04-28 13:20:10:250", "2023-04-28 13:20:11:5"], "%Y-%m-%d %H:%M:%S:%f",
         [0.25, 1.5]),
        (["28.04.2023 13:20:10,75", "28.04.2023 13:20:11,125"], "%d.%m.%Y %H:%M:%S,%f",
         [0.75, 1.125]),
    ],
)  # fmt: skip
def test_times_pyarrow_parses_are_read_without_pandas(
    tmp_path, monkeypatch, cells, time_format, want_s
):
    # The documented fast path: these never import pandas (its import alone costs 0.3 s).
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` now fails
    text = "when,baro_alt_m,gps_alt_m\n" + "".join(f'"{c}",5,6\n' for c in cells)
    options = {"columns": {"time": "when"}}
    if time_format is not None:
        options["time_format"] = time_format
    log = _read(_write(tmp_path, text), **options)
    base = 1_682_688_010_000_000_000  # 2023-04-28T13:20:10Z
    assert log.baro.t_ns.tolist() == [base + round(s * 1e9) for s in want_s]


@pytest.mark.parametrize(
    ("cells", "time_format", "want_ns"),
    [
        # %f inside the format, a zone, a cell pyarrow cannot parse: pandas reads them.
        (["10.25 28/04/2023 13:20", "11.5 28/04/2023 13:20"], "%S.%f %d/%m/%Y %H:%M",
         [10_250_000_000, 11_500_000_000]),
        (["2023-04-28 15:20:10+0200", "2023-04-28 13:20:11+0000"], "%Y-%m-%d %H:%M:%S%z",
         [10_000_000_000, 11_000_000_000]),
        (["2023-04-28 13:20:10.5 UTC", "2023-04-28 13:20:11.5 UTC"], "%Y-%m-%d %H:%M:%S.%f %Z",
         [10_500_000_000, 11_500_000_000]),
    ],
)  # fmt: skip
def test_times_only_pandas_parses_are_read_with_it(tmp_path, cells, time_format, want_ns):
    text = "when,baro_alt_m,gps_alt_m\n" + "".join(f"{c},5,6\n" for c in cells)
    log = _read(_write(tmp_path, text), columns={"time": "when"}, time_format=time_format)
    base = 1_682_688_000_000_000_000  # 2023-04-28T13:20:00Z
    assert log.baro.t_ns.tolist() == [base + v for v in want_ns]


def test_an_exception_in_the_row_handler_is_a_corrupt_log_not_a_printed_warning(
    tmp_path, monkeypatch
):
    """pyarrow calls the invalid-row handler from C, where an exception would only be
    printed ("Exception ignored"); the reader turns it into an error naming the file."""
    import sys

    from zsb_replay.readers import _csv_parse

    class FailingState:
        needs_padding = False

        @property
        def long_rows(self) -> int:
            return 0

        @long_rows.setter
        def long_rows(self, value: int) -> None:
            if value:  # the handler's count of a long row, not the reset before the read
                raise RuntimeError("handler failed")

    monkeypatch.setattr(_csv_parse, "_RowState", FailingState)
    hook = sys.unraisablehook
    path = _write(tmp_path, "t_ns,baro_alt_m,gps_alt_m\n1,2,3\n4,5,6,7\n8,9,10\n")
    with pytest.raises(CorruptLogError, match=r"log\.csv.*a damaged row \(RuntimeError\)"):
        _read(path)
    assert sys.unraisablehook is hook  # restored
