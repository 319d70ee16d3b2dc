"""The CSV reader's parts one at a time: header names to units and roles, the time parsers.

tests/test_csv_reader.py reads whole files; these pin down each rule of the parts the
reader was split into (readers/_csv_roles.py, readers/_csv_time.py), one case per rule.
"""

from __future__ import annotations

import pytest

from zsb_replay.readers._csv_roles import generic_time_column, unit_from_name


@pytest.mark.parametrize(
    ("role", "name", "unit"),
    [
        # time: the suffix of any name
        ("time", "clock_ns", "ns"),
        ("time", "clock_us", "us"),
        ("time", "clock_ms", "ms"),
        ("time", "clock_s", "s"),
        ("time", "Clock [ms]", "ms"),
        ("time", "clock", None),
        # an alias gives its own unit (pressure alone is Pa, a bare std is m)
        ("baro_pressure", "pressure", "Pa"),
        ("gps_std", "vacc", "m"),
        ("gps_alt", "GPS Alt", "m"),
        # pressure suffixes
        ("baro_pressure", "static_hpa", "hPa"),
        ("baro_pressure", "Static (hPa)", "hPa"),
        ("baro_pressure", "static_kpa", "kPa"),
        ("baro_pressure", "static_pa", "Pa"),
        ("baro_pressure", "static", None),
        ("baro_pressure", "static_m", None),
        # variance suffixes
        ("gps_var", "v_ft2", "ft2"),
        ("gps_var", "v_m2", "m2"),
        ("gps_var", "v", None),
        ("gps_var", "v_m", None),
        # lengths, for the length roles only
        ("baro_alt", "alt_ft", "ft"),
        ("baro_alt", "alt_m", "m"),
        ("gps_alt", "height_ft", "ft"),
        ("gps_std", "sigma_m", "m"),
        ("h_true", "truth_ft", "ft"),
        ("b_true", "offset_m", "m"),
        ("baro_alt", "alt", None),
        ("baro_alt", "alt_hpa", None),
        ("lat", "lat_m", None),
        ("a_true", "scale_m", None),
        ("gps_fix", "fix_ft", None),
    ],
)
def test_unit_from_name(role: str, name: str, unit: str | None) -> None:
    assert unit_from_name(role, name) == unit


@pytest.mark.parametrize(
    ("names", "index"),
    [
        (["a", "gps_time_us"], 1),
        (["a", "Stamp_ms"], 1),
        (["a", "t_ns", "time_ns"], 1),
        ([" TIME_MS "], 0),
        (["a", "x_ms", "time_s"], None),  # no time stem; _s is not a generic suffix
        (["a", "tt_ns"], None),
        (["a", "time_ns_x"], None),
        ([], None),
    ],
)
def test_generic_time_column(names: list[str], index: int | None) -> None:
    assert generic_time_column(names) == index


# --------------------------------------------------------------------------- selection lines


def test_selection_lines_name_every_column_its_role_unit_and_origin() -> None:
    from zsb_replay.readers._csv_roles import Column, selection_lines

    cols = {
        "time": Column("time", 0, "'t_ms'", "ms", "header name"),
        "baro_pressure": Column("baro_pressure", 1, "'p'", "hPa", "--csv-column baro_pressure=p"),
        "gps_alt": Column("gps_alt", 2, "3", "ft", "header name"),
        "gps_var": Column("gps_var", 3, "'v'", "m2", "header name"),
        "lat": Column("lat", 4, "'lat'", None, "header name"),
        "h_true": Column("h_true", 5, "'h'", "m", "header name"),
    }
    assert selection_lines(cols, None) == [
        "time: column 't_ms' as time in ms (header name)",
        "baro: column 'p' as pressure in hPa (--csv-column baro_pressure=p)",
        "gps: column 3 as altitude in ft (header name)",
        "gps: column 'v' as vertical variance in m^2 (header name)",
        "gps: column 'lat' as latitude (deg) (header name)",
        "truth: column 'h' as true height in m (header name)",
    ]
    cols["gps_var"] = Column("gps_var", 3, "'v'", "ft2", "header name")
    assert "gps: column 'v' as vertical variance in ft^2 (header name)" in selection_lines(
        cols, None
    )


def test_selection_lines_of_text_times() -> None:
    from zsb_replay.readers._csv_roles import Column, selection_lines

    iso = {"time": Column("time", 0, "'when'", "iso", "header name")}
    assert selection_lines(iso, None) == [
        "time: column 'when' as text, ISO 8601, naive = UTC (header name)"
    ]
    assert selection_lines(iso, "%d/%m/%Y %H:%M:%S") == [
        "time: column 'when' as text, format '%d/%m/%Y %H:%M:%S', naive = UTC (header name)"
    ]
    both = {
        "date": Column("date", 0, "'day'", None, "header name"),
        "time": Column("time", 1, "'clock'", "iso", "header name"),
    }
    assert selection_lines(both, None) == [
        "time: columns 'day' (date) + 'clock' (time) as text, ISO 8601, naive = UTC "
        "(header name; header name)"
    ]


# --------------------------------------------------------------------------- time parsing


def _ns(values: list[object], unit: str, fmt: str | None = None) -> tuple[list[int], list[bool]]:
    import pyarrow as pa

    from zsb_replay.readers._csv_time import to_time_ns

    t, v = to_time_ns(pa.array(values), unit, fmt)
    return [int(x) for x in t], [bool(x) for x in v]


def test_integer_times_up_to_the_int64_limit_of_their_unit() -> None:
    limit = (2**63 - 1) // 1000
    t, v = _ns([5, limit, limit + 1, -limit, None], "us")
    assert v == [True, True, False, True, False]
    assert t == [5000, limit * 1000, 0, -limit * 1000, 0]


def test_text_times_mix_integers_floats_and_overlong_digits() -> None:
    t, v = _ns(["12", "1.5", "x", None], "s")
    assert t == [12 * 10**9, 1_500_000_000, 0, 0] and v == [True, True, False, False]
    # More digits than int64 holds: every cell is read as a float.
    t, v = _ns(["123456789012345678901234", "2"], "ns")
    assert v == [False, True] and t[1] == 2


def test_float_times_are_exact_to_the_float_and_bounded() -> None:
    t, v = _ns([1.25, -0.5, float("nan"), 9.3e9, 9.1e9], "s")
    assert v == [True, True, False, False, True]
    assert t[:2] == [1_250_000_000, -500_000_000] and t[2] == 0 and t[3] == 0
    t, v = _ns([2.6, 9.2e18, 9.1e18], "ns")
    assert t[0] == 3 and v == [True, False, True]


def test_iso_times_naive_zoned_and_mixed() -> None:
    base = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z
    t, v = _ns(["2023-11-14T22:13:20", "2023-11-14T22:13:21"], "iso")
    assert t == [base, base + 10**9] and v == [True, True]
    t, v = _ns(["2023-11-14T23:13:20+01:00", "2023-11-14T22:13:21Z"], "iso")
    assert t == [base, base + 10**9] and v == [True, True]
    t, v = _ns(["2023-11-14T22:13:20", "2023-11-14T23:13:21+01:00", None], "iso")
    assert t[:2] == [base, base + 10**9] and v == [True, True, False]


def test_iso_text_arrow_refuses_goes_to_pandas() -> None:
    base = 1_700_000_000_000_000_000
    t, v = _ns(["2023-11-14T22:13:20", "not a time"], "iso")
    assert t == [base, 0] and v == [True, False]


def test_format_times_with_and_without_fractions() -> None:
    base = 1_700_000_000_000_000_000
    t, v = _ns(["14/11/2023 22:13:20", "bad"], "iso", "%d/%m/%Y %H:%M:%S")
    assert t == [base, 0] and v == [True, False]
    for sep in (".", ",", ":"):
        fmt = f"%d/%m/%Y %H:%M:%S{sep}%f"
        t, v = _ns([f"14/11/2023 22:13:20{sep}25", "x"], "iso", fmt)
        assert t == [base + 250_000_000, 0] and v == [True, False], sep


_T0_NS = 1_700_000_000_000_000_000
_T0_25_NS = 1_700_000_000_250_000_000


@pytest.mark.parametrize(
    ("cell", "fmt", "t_ns"),
    [
        ("2023-11-14 23:13:20 +0100", "%Y-%m-%d %H:%M:%S %z", _T0_NS),  # a zone: pandas
        ("20231114221320.25", "%Y%m%d%H%M%S.%f", _T0_25_NS),  # digits run together: Arrow
        ("22:13:20.250000 14/11/2023", "%H:%M:%S.%f %d/%m/%Y", _T0_25_NS),  # %f inside: pandas
        ("2023-11-14 22:13:20;25", "%Y-%m-%d %H:%M:%S;%f", _T0_25_NS),  # separator ';': pandas
        ("% 2023-11-14 22:13:20.25", "%% %Y-%m-%d %H:%M:%S.%f", _T0_25_NS),  # '%%': pandas
    ],
)
def test_formats_with_zones_and_fractions_are_parsed(cell: str, fmt: str, t_ns: int) -> None:
    t, v = _ns([cell], "iso", fmt)
    assert v == [True] and t == [t_ns]


def test_a_format_pandas_refuses_names_the_option() -> None:
    from zsb_replay.errors import ConfigError

    with pytest.raises(ConfigError, match="cannot use time format '%Y %z%': stray %") as err:
        _ns(["x"], "iso", "%Y %z%")  # a zone: pandas parses it, and refuses the format
    assert err.value.key == "--csv-time-format"


def test_a_format_matching_no_cell_gives_no_times() -> None:
    t, v = _ns(["nothing", "here"], "iso", "%Y-%m-%d %H:%M:%S.%f")
    assert v == [False, False] and t == [0, 0]


def test_float_nanoseconds_round_half_to_even() -> None:
    t, v = _ns([3.5, 2.5, -1.5], "ns")
    assert t == [4, 2, -2] and v == [True, True, True]


def test_a_zone_name_goes_to_pandas() -> None:
    t, v = _ns(["2023-11-14 22:13:20 UTC"], "iso", "%Y-%m-%d %H:%M:%S %Z")
    assert t == [1_700_000_000_000_000_000] and v == [True]


def test_a_fraction_after_an_unparseable_head_is_no_time() -> None:
    fmt = "%d/%m/%Y %H:%M:%S.%f"
    t, v = _ns(["99/99/2023 22:13:20.25", "14/11/2023 22:13:20.5"], "iso", fmt)
    assert v == [False, True] and t == [0, 1_700_000_000_500_000_000]
