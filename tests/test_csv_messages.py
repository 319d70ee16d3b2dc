"""What the CSV reader says: each error, warning and selection line, worded exactly.

Users act on these messages (which option to pass, which column was taken as what), so
each is pinned here with the case that produces it; tests/test_csv_reader.py checks the
values read.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from zsb_replay.errors import ChannelError, ConfigError, DataError
from zsb_replay.readers.base import CsvOptions, ReadOptions
from zsb_replay.readers.csv_reader import CsvReader

T0 = 1_700_000_000_000_000_000


def _csv(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _reader(path: Path, **csv_options: object) -> CsvReader:
    return CsvReader(path, ReadOptions(csv=CsvOptions(**csv_options)))  # type: ignore[arg-type]


def _message(path: Path, exc: type[Exception], **csv_options: object) -> str:
    with pytest.raises(exc) as err:
        _reader(path, **csv_options).read()
    return str(err.value)


GOOD = f"timestamp_ns,baro_alt_m,gps_alt_m\n{T0},100,101\n{T0 + 10**9},100.5,\n"


# --------------------------------------------------------------------------- detect


@pytest.mark.parametrize(
    ("head", "found"),
    [
        (b"timestamp_ns,baro_alt_m\n1,2\n", True),
        (b"\xef\xbb\xbftimestamp_ns,baro_alt_m\n", True),  # a UTF-8 byte-order mark
        (b'"time";"p"\n', True),
        (b"t_s\tp\n", True),
        (b"timestamp_ns ,baro_alt_m\n", True),
        (b"Xt_s,a\n", False),
        (b"a,b\ntimestamp_ns,c\n", False),  # only the first line counts
        (b"timestamp_ns\n1\n", False),  # one field: no delimiter
        (b"timestamp_ns,a\x00\x01\n", False),  # binary
        (b"", False),
        (b"clock,a\n", False),
    ],
)
def test_detect(tmp_path: Path, head: bytes, found: bool) -> None:
    assert CsvReader.detect(tmp_path / "f.csv", head) is found


def test_detect_refuses_a_directory(tmp_path: Path) -> None:
    assert CsvReader.detect(tmp_path, b"timestamp_ns,a\n") is False


# --------------------------------------------------------------------------- missing columns


def test_no_time_column_lists_the_header_and_the_accepted_names(tmp_path: Path) -> None:
    path = _csv(tmp_path, "clock,baro_alt_m,gps_alt_m\n1,2,3\n")
    assert _message(path, ChannelError).endswith(
        "no time column (columns: 'clock', 'baro_alt_m', 'gps_alt_m'); accepted names: "
        "timestamp_ns, time_ns, t_ns, timestamp_us, time_us, t_us, timestamp_ms, time_ms, "
        "t_ms, timestamp_s, time_s, t_s, time, timestamp (or any *_ns, *_us, *_ms name with "
        "'time' or 'stamp' in it); name it with --csv-column time=NAME (a header name or a "
        "1-based column number) and --csv-unit time=s|ms|us|ns|iso"
    )


def test_no_baro_column(tmp_path: Path) -> None:
    path = _csv(tmp_path, "time_s,gps_alt_m\n1,3\n")
    assert _message(path, ChannelError).endswith(
        "no baro column (columns: 'time_s', 'gps_alt_m'); accepted names: baro_alt_m, "
        "baro_altitude_m, baro_alt, pressure_alt_m, baro_alt_ft, baro_altitude_ft, "
        "pressure_alt_ft, baro_pressure_pa, pressure_pa, pressure, baro_pressure_hpa, "
        "pressure_hpa, baro_pressure_kpa, pressure_kpa; name one with --csv-column "
        "baro_pressure=NAME (or baro_alt=NAME, a header name or a 1-based column number) and "
        "--csv-unit baro_pressure=Pa|hPa|kPa"
    )


def test_no_gps_column(tmp_path: Path) -> None:
    path = _csv(tmp_path, "time_s,pressure\n1,95000\n")
    assert _message(path, ChannelError).endswith(
        "no GPS altitude column (columns: 'time_s', 'pressure'); accepted names: gps_alt_m, "
        "gps_altitude_m, gps_alt, alt_msl_m, gps_alt_ft, gps_altitude_ft, alt_msl_ft; name "
        "one with --csv-column gps_alt=NAME (a header name or a 1-based column number) and "
        "--csv-unit gps_alt=m|ft"
    )


def test_headerless_listing_shows_the_first_row_up_to_20_cells(tmp_path: Path) -> None:
    wide = ",".join(str(i) for i in range(1, 22))
    path = _csv(tmp_path, f"{wide}\n{wide}\n")
    msg = _message(path, ChannelError, header=False)
    cells = ", ".join(f"{i}='{i}'" for i in range(1, 21))
    assert f"(no header row; 21 columns, first row: {cells}, ...)" in msg
    twenty = ",".join(str(i) for i in range(1, 21))
    path = _csv(tmp_path, f"{twenty}\n", name="twenty.csv")
    assert f"(no header row; 20 columns, first row: {cells});" in _message(
        path, ChannelError, header=False
    )


def test_no_usable_time_stamp_names_the_unit_and_format_options(tmp_path: Path) -> None:
    path = _csv(tmp_path, "time_s,baro_alt_m,gps_alt_m\n,100,101\n,100,\n")
    assert _message(path, DataError).endswith(
        "no row has a usable time stamp in column 'time_s'; check the unit (--csv-unit "
        "time=s|ms|us|ns|iso) or the text format (--csv-time-format)"
    )


# --------------------------------------------------------------------------- options


def test_an_unknown_role_lists_the_roles_and_the_columns(tmp_path: Path) -> None:
    path = _csv(tmp_path, GOOD)
    assert _message(path, ChannelError, columns={"speed": "baro_alt_m"}).endswith(
        "unknown CSV role 'speed' (in --csv-column/--csv-unit); roles are time, date, "
        "baro_alt, baro_pressure, gps_alt, gps_var, gps_std, lat, lon, gps_fix, h_true, "
        "a_true, b_true; columns: 'timestamp_ns', 'baro_alt_m', 'gps_alt_m'"
    )


def test_a_unit_for_a_role_without_units_names_the_option(tmp_path: Path) -> None:
    path = _csv(tmp_path, GOOD)
    with pytest.raises(ConfigError, match=r"CSV role 'lat' takes no unit \(got 'm'\)$") as err:
        _reader(path, units={"lat": "m"}).read()
    assert err.value.key == "--csv-unit lat"


def test_an_unknown_unit_lists_the_accepted_ones(tmp_path: Path) -> None:
    path = _csv(tmp_path, GOOD)
    with pytest.raises(ConfigError) as err:
        _reader(path, units={"gps_var": "cm2"}).read()
    assert str(err.value).endswith("unit 'cm2' for CSV role 'gps_var' is not one of ft2, m2")
    assert err.value.key == "--csv-unit gps_var"


def test_a_numeric_time_unit_with_a_time_format_is_refused(tmp_path: Path) -> None:
    path = _csv(tmp_path, GOOD)
    with pytest.raises(ConfigError) as err:
        _reader(path, units={"time": "s"}, time_format="%H:%M:%S").read()
    assert str(err.value).endswith(
        "time unit 's' is numeric, but a date column or a time format makes the time text; "
        "use iso or leave the unit out"
    )
    assert err.value.key == "--csv-unit time"


def test_an_explicit_iso_unit_with_a_time_format_is_text(tmp_path: Path) -> None:
    path = _csv(tmp_path, "when,baro_alt_m,gps_alt_m\n14/11/2023 22:13:20,100,101\n")
    log = _reader(
        path, columns={"time": "when"}, units={"time": "iso"}, time_format="%d/%m/%Y %H:%M:%S"
    ).read()
    assert list(log.baro.t_ns) == [T0]
    assert log.source.selection[0] == (
        "time: column 1 ('when') as text, format '%d/%m/%Y %H:%M:%S', naive = UTC "
        "(--csv-column time=when)"
    )


def test_a_column_named_by_header_is_found_in_any_case(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,Static,ALT\n{T0},95000,101\n")
    log = _reader(path, columns={"baro_pressure": "static", "gps_alt": "alt"}).read()
    assert log.source.selection == [
        "time: column 'timestamp_ns' as time in ns (header name)",
        "baro: column 2 ('Static') as pressure in Pa (--csv-column baro_pressure=static)",
        "gps: column 3 ('ALT') as altitude in m (--csv-column gps_alt=alt)",
    ]


def test_a_headerless_column_beyond_the_first_rows_width_is_found(tmp_path: Path) -> None:
    # The first row has 3 cells, a later one 4: column 4 exists.
    path = _csv(tmp_path, f"{T0},100,101\n{T0 + 10**9},100,102,7\n")
    log = _reader(
        path,
        header=False,
        columns={"time": "1", "baro_alt": "2", "gps_alt": "3", "lat": "4"},
        units={"time": "ns"},
    ).read()
    assert log.source.selection[3] == "gps: column 4 as latitude (deg) (--csv-column lat=4)"
    assert np.isnan(log.gps.lat_deg[0]) and log.gps.lat_deg[1] == 7.0


def test_a_generic_time_column_is_named_in_the_selection(tmp_path: Path) -> None:
    path = _csv(tmp_path, "gps_time_us,baro_alt_m,gps_alt_m\n1700000000000000,100,101\n")
    log = _reader(path).read()
    assert log.source.selection[0] == "time: column 'gps_time_us' as time in us (header name)"
    assert list(log.baro.t_ns) == [T0]


def test_a_time_column_without_a_unit_is_seconds_or_text(tmp_path: Path) -> None:
    path = _csv(tmp_path, "time,baro_alt_m,gps_alt_m\n1.5,100,101\n")
    log = _reader(path).read()
    assert list(log.baro.t_ns) == [1_500_000_000]
    assert log.source.selection[0] == "time: column 'time' as time in s (header name)"
    assert log.source.time_is_utc is False


def test_date_and_time_columns_are_joined_as_text(tmp_path: Path) -> None:
    path = _csv(tmp_path, "day,clock,baro_alt_m,gps_alt_m\n2023-11-14,22:13:20,100,101\n")
    log = _reader(path, columns={"date": "day", "time": "clock"}).read()
    assert list(log.baro.t_ns) == [T0]
    assert log.source.selection[0] == (
        "time: columns 1 ('day') (date) + 2 ('clock') (time) as text, ISO 8601, naive = UTC "
        "(--csv-column date=day; --csv-column time=clock)"
    )


# --------------------------------------------------------------------------- reading


def test_the_source_and_the_log_line_name_the_file(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = _csv(tmp_path, GOOD)
    with caplog.at_level(logging.INFO, logger="zsb_replay.readers.csv_reader"):
        log = _reader(path).read()
    assert log.source.path == str(path)
    assert f"{path}: 2 rows, 2 baro samples, 1 GPS rows" in [r.getMessage() for r in caplog.records]
    assert log.source.completeness == 1.0
    assert log.source.warnings == []


def test_one_baro_sample_and_one_fix_are_no_empty_channel(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,baro_alt_m,gps_alt_m\n{T0},100,101\n")
    assert _reader(path).read().source.warnings == []


def test_channels_without_a_value_in_any_timed_row_are_warned_about(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,baro_alt_m,gps_alt_m\n{T0},,\n,100,101\n")
    warnings = _reader(path).read().source.warnings
    assert "the baro columns have no value in any timed row" in warnings
    assert "the GPS columns have no value in any timed row" in warnings


def test_a_cut_last_line_is_dropped_and_its_bytes_counted(tmp_path: Path) -> None:
    text = f"timestamp_ns,baro_alt_m,gps_alt_m\n{T0},100,101\n{T0 + 10**9},100.5,10"
    path = _csv(tmp_path, text)
    log = _reader(path).read()
    full = len(text.encode())
    cut = len(f"{T0 + 10**9},100.5,10")
    assert log.source.completeness == pytest.approx((full - cut) / full, rel=1e-12)
    assert (
        f"the file ends in a line cut off at byte {full - cut} of {full} (no line end; "
        f"{cut} byte(s)): truncated? That line was dropped"
    ) in log.source.warnings[0]


def test_only_a_header_is_no_data(tmp_path: Path) -> None:
    path = _csv(tmp_path, "timestamp_ns,baro_alt_m,gps_alt_m\n")
    msg = _message(path, DataError)
    assert msg == f"{path}: the file has a header but no data rows; nothing to replay"


def test_rows_wider_than_the_header_name_the_delimiter_and_header_options(tmp_path: Path) -> None:
    path = _csv(tmp_path, "timestamp_ns,baro_alt_m\n1,2,3\n4,5,6\n")
    assert _message(path, DataError).endswith(
        "every data row has more fields than the header (2); check the delimiter "
        "(--csv-delimiter) or the header (--csv-no-header)"
    )


def test_a_vertical_sigma_in_feet_is_scaled_then_squared(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,baro_alt_m,gps_alt_m,vacc_ft\n{T0},100,101,10\n")
    log = _reader(path).read()
    assert log.gps.var_m2[0] == pytest.approx((10 * 0.3048) ** 2, rel=1e-12)


def test_bad_cells_of_every_column_are_counted_together(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,baro_alt_m,gps_alt_m\n{T0},x,101\n{T0 + 1},100,y\n")
    log = _reader(path).read()
    assert log.source.warnings == [
        "1 cell(s) of column 'baro_alt_m' (baro_alt) are not numbers; read as empty",
        "1 cell(s) of column 'gps_alt_m' (gps_alt) are not numbers; read as empty",
    ]
    assert log.source.counts["unparseable_cells"] == 2


def test_a_fix_flag_that_is_no_flag_is_warned_about(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,baro_alt_m,gps_alt_m,fix\n{T0},100,101,maybe\n")
    log = _reader(path).read()
    assert log.source.warnings == [
        "1 cell(s) of fix column 'fix' are neither 0/1 nor true/false; read as unknown"
    ]
    assert log.source.counts["unparseable_cells"] == 1


def test_untimed_rows_between_timed_ones_are_interpolated_and_warned_about(
    tmp_path: Path,
) -> None:
    rows = [f"{T0 + i * 10**9}" if i != 2 else "" for i in range(5)]
    body = "".join(f"{t},{100 + i},{101 + i}\n" for i, t in enumerate(rows))
    path = _csv(tmp_path, "timestamp_ns,baro_alt_m,gps_alt_m\n" + body)
    log = _reader(path, untimed="interpolate").read()
    assert list(log.baro.t_ns) == [T0 + i * 10**9 for i in range(5)]
    assert any(
        "1 rows without a time stamp in column 'timestamp_ns' were given one interpolated by "
        "row position between their timed neighbours" in w
        for w in log.source.warnings
    )


def test_a_headerless_column_wider_than_the_sniffed_rows_is_found(tmp_path: Path) -> None:
    # 300 rows of 3 cells (more than the 200 rows sniffed), then one of 4: column 4 exists.
    rows = [f"{T0 + i * 10**9},100,101" for i in range(300)] + [f"{T0 + 300 * 10**9},100,102,7"]
    path = _csv(tmp_path, "\n".join(rows) + "\n")
    log = _reader(
        path,
        header=False,
        columns={"time": "1", "baro_alt": "2", "gps_alt": "3", "lat": "4"},
        units={"time": "ns"},
    ).read()
    assert log.gps.lat_deg[-1] == 7.0 and np.isnan(log.gps.lat_deg[0])


def test_a_column_named_with_its_bracketed_unit_is_found(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns,Static (hPa),GPS Alt\n{T0},950,101\n")
    log = _reader(path, columns={"baro_pressure": "Static (hPa)", "gps_alt": "gps alt"}).read()
    assert log.baro.pressure_pa is not None and log.baro.pressure_pa[0] == 95000.0
    assert log.source.selection[1] == (
        "baro: column 2 ('Static (hPa)') as pressure in hPa "
        "(--csv-column baro_pressure=Static (hPa))"
    )


def test_a_numeric_time_unit_with_a_date_column_is_refused(tmp_path: Path) -> None:
    path = _csv(tmp_path, "day,clock,baro_alt_m,gps_alt_m\n2023-11-14,22:13:20,100,101\n")
    with pytest.raises(ConfigError, match="time unit 's' is numeric, but a date column") as err:
        _reader(path, columns={"date": "day", "time": "clock"}, units={"time": "s"}).read()
    assert err.value.key == "--csv-unit time"


def test_a_date_column_is_not_read_as_numbers(tmp_path: Path) -> None:
    path = _csv(tmp_path, "day,clock,baro_alt_m,gps_alt_m\n2023-11-14,22:13:20,100,101\n")
    log = _reader(path, columns={"date": "day", "time": "clock"}).read()
    assert log.source.warnings == []


def test_a_short_row_does_not_decide_the_time_unit(tmp_path: Path) -> None:
    path = _csv(tmp_path, "baro_alt_m,gps_alt_m,time\n100,101,5\n100,101\n")
    log = _reader(path).read()
    assert list(log.baro.t_ns) == [5 * 10**9]


def test_decimal_commas_with_semicolons(tmp_path: Path) -> None:
    path = _csv(tmp_path, f"timestamp_ns;baro_alt_m;gps_alt_m\n{T0};100,5;101,25\n")
    log = _reader(path).read()
    assert log.baro.alt_m[0] == 100.5 and log.gps.alt_m[0] == 101.25
