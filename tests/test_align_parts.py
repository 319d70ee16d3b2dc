"""Alignment's smaller parts, each at the case that tells its rule apart (mutmut's survivors).

One segment cut out of a flight, duplicate and out-of-order samples, the segment split at
exactly ``max_gap_s``, auxiliary channels (empty, before the first row, on the edges of
their day window, at the int64 limits), and the time-outlier warning's UTC range.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from test_align import T0, S, make_log

from zsb_replay.align import align, baro_spikes, row_segments, time_outliers
from zsb_replay.config import Config
from zsb_replay.errors import DataError
from zsb_replay.schema import AuxSeries

DAY_NS = 86_400 * S
I64_MIN = -(2**63)
I64_MAX = 2**63 - 1


def _two_segments() -> tuple[object, np.ndarray]:
    """20 rows (a 690 s logger gap after row 9), pressure and altitude both logged, an aux
    channel, five fixes with variances."""
    bt = np.r_[np.arange(0.0, 10.0), np.arange(700.0, 710.0)]
    alt = 100.0 + bt / 10.0
    pressure = 101_325.0 - bt
    aux = {"h_true_m": AuxSeries(T0 + (bt * S).astype(np.int64), bt * 2.0)}
    log = make_log(
        bt,
        pressure=pressure,
        alt=alt,
        gps_t_s=[1, 2, 3, 701, 702.5],
        gps_alt=[101.0, 102.0, 103.0, 171.0, 172.0],
        var=[1.0, 2.0, 3.0, 4.0, 5.0],
        aux=aux,
    )
    return align(log, Config()), bt


def test_a_segment_is_every_field_cut_to_its_rows_and_fixes() -> None:
    f, _ = _two_segments()
    assert f.baro_pressure_pa is not None
    rows, fixes = f.segment_bounds()[1]
    assert (rows, fixes) == (slice(10, 20), slice(3, 5))
    s = f.segment(rows, fixes)
    for name in ("t_ns", "baro_alt_m", "baro_pressure_pa", "row_gps_alt_m", "row_gps_var_m2"):
        np.testing.assert_array_equal(getattr(s, name), getattr(f, name)[rows], err_msg=name)
    for name in ("fix_t_ns", "fix_baro_m", "fix_gps_alt_m", "fix_var_m2", "fix_dt_s", "fix_dl_m"):
        np.testing.assert_array_equal(getattr(s, name), getattr(f, name)[fixes], err_msg=name)
    assert s.aux.keys() == f.aux.keys()
    np.testing.assert_array_equal(s.aux["h_true_m"], f.aux["h_true_m"][rows])
    # fix_row indexes the segment's own rows: 701 s is row 11 of the flight, 1 of its own.
    assert s.fix_row.tolist() == [1, 3]
    np.testing.assert_array_equal(s.t_ns[s.fix_row], f.t_ns[f.fix_row[fixes]])
    assert s.row_gps_alt_m[1] == 171.0 and s.row_gps_var_m2[1] == 4.0
    # One segment on its own: int32 zeros of its own length.
    assert s.row_segment is not None and s.fix_segment is not None
    assert s.row_segment.dtype == np.int32 and s.row_segment.tolist() == [0] * 10
    assert s.fix_segment.dtype == np.int32 and s.fix_segment.tolist() == [0, 0]
    assert s.n_segments == 1
    # Its counts and warnings are copies: the segment's filter run may add to them.
    assert s.counts == f.counts and s.warnings == f.warnings
    s.counts["x"] = 1
    s.warnings.append("x")
    assert "x" not in f.counts and "x" not in f.warnings


def test_a_segment_of_a_flight_without_pressure_has_none() -> None:
    bt = np.r_[np.arange(0.0, 10.0), np.arange(700.0, 710.0)]
    log = make_log(bt, alt=np.zeros(20), gps_t_s=[1, 701], gps_alt=[0.0, 0.0])
    f = align(log, Config())
    assert f.baro_pressure_pa is None
    assert f.segment(*f.segment_bounds()[1]).baro_pressure_pa is None


def test_two_fixes_out_of_order_are_sorted() -> None:
    log = make_log(np.arange(0.0, 10.0), alt=np.zeros(10), gps_t_s=[5, 2], gps_alt=[50.0, 20.0])
    f = align(log, Config())
    assert f.fix_t_ns.tolist() == [T0 + 2 * S, T0 + 5 * S]
    assert f.fix_gps_alt_m.tolist() == [20.0, 50.0]
    assert f.counts["fixes_out_of_order"] == 1
    assert "fixes: 1 sample(s) were out of time order and have been sorted" in f.warnings


def test_two_fixes_at_one_time_exact_duplicate_and_conflict() -> None:
    bt = np.arange(0.0, 10.0)
    same = make_log(bt, alt=np.zeros(10), gps_t_s=[3, 3], gps_alt=[30.0, 30.0], var=[4.0, 4.0])
    f = align(same, Config())
    assert f.n_fixes == 1 and f.counts["fixes_rejected"] == {"duplicate": 1}
    assert "fixes: 1 exact duplicate sample(s) dropped" in f.warnings
    # NaN in one of the two only (the variance): not identical, a conflict; first kept.
    nan_one = make_log(
        bt, alt=np.zeros(10), gps_t_s=[3, 3], gps_alt=[30.0, 30.0], var=[4.0, np.nan]
    )
    f = align(nan_one, Config())
    assert f.n_fixes == 1 and f.counts["fixes_rejected"] == {"duplicate_time": 1}
    assert f.fix_var_m2.tolist() == [4.0]
    assert (
        "fixes: 1 sample(s) share a time stamp with another sample but differ in value; "
        "the first of each was kept"
    ) in f.warnings
    # NaN in both (no variance logged): identical, a duplicate.
    nan_both = make_log(bt, alt=np.zeros(10), gps_t_s=[3, 3], gps_alt=[30.0, 30.0])
    assert align(nan_both, Config()).counts["fixes_rejected"] == {"duplicate": 1}


def test_the_first_logged_of_same_time_fixes_is_kept_after_sorting_many() -> None:
    # 60 stamps, each logged twice with different altitudes, in descending time order: a
    # sort that is not stable (numpy's default, for more than 16 samples) would keep the
    # second of some pairs.
    times = np.repeat(np.arange(60.0, 0.0, -1.0), 2)
    first = 1000.0 + times
    alt = np.where(np.arange(times.size) % 2 == 0, first, first + 0.5)
    log = make_log(np.arange(0.0, 62.0), alt=np.zeros(62), gps_t_s=times, gps_alt=alt)
    f = align(log, Config())
    assert f.counts["fixes_rejected"] == {"duplicate_time": 60}
    np.testing.assert_array_equal(f.fix_gps_alt_m, 1000.0 + np.arange(1.0, 61.0))


def test_row_segments_split_only_beyond_max_gap() -> None:
    def seg(t_s: list[float], extra_ns: int = 0) -> list[int]:
        t = T0 + (np.asarray(t_s) * S).astype(np.int64)
        t[-1] += extra_ns
        out = row_segments(t, 600.0)
        assert out.dtype == np.int32
        return out.tolist()

    assert seg([0.0, 600.0]) == [0, 0]  # exactly max_gap_s: one segment
    assert seg([0.0, 600.0], extra_ns=1) == [0, 1]  # 1 ns more: two
    assert seg([0.0, 1.0, 700.0, 701.0, 1400.0]) == [0, 0, 1, 1, 2]
    assert seg([5.0]) == [0]
    assert row_segments(np.zeros(0, dtype=np.int64), 600.0).dtype == np.int32


def _aux_rows(aux: AuxSeries, rows_s: list[float] | None = None) -> tuple[np.ndarray, list[str]]:
    bt = [0.0, 1.0, 2.0, 3.0] if rows_s is None else rows_s
    log = make_log(bt, alt=np.zeros(len(bt)), gps_t_s=[1], gps_alt=[0], aux={"h_true_m": aux})
    f = align(log, Config())
    return f.aux["h_true_m"], f.warnings


def test_aux_channel_without_a_valid_sample_is_all_nan() -> None:
    for values in ([np.nan, np.nan], [], [np.nan]):
        t = T0 + np.arange(len(values), dtype=np.int64) * S
        for interpolate in (True, False):
            rows, _ = _aux_rows(AuxSeries(t, np.asarray(values, dtype=float), interpolate))
            assert rows.shape == (4,) and np.all(np.isnan(rows)), (values, interpolate)


def test_aux_channel_is_nan_before_its_first_sample_and_holds_one() -> None:
    t = T0 + np.array([1, 2], dtype=np.int64) * S  # rows at 0..3 s
    rows, _ = _aux_rows(AuxSeries(t, np.array([10.0, 20.0])))
    np.testing.assert_array_equal(rows, [np.nan, 10.0, 20.0, np.nan])
    rows, _ = _aux_rows(AuxSeries(t, np.array([10.0, 20.0]), interpolate=False))
    np.testing.assert_array_equal(rows, [np.nan, 10.0, 20.0, 20.0])
    # One valid sample: held from its time on.
    one = AuxSeries(T0 + np.array([1], dtype=np.int64) * S, np.array([5.0]), interpolate=False)
    np.testing.assert_array_equal(_aux_rows(one)[0], [np.nan, 5.0, 5.0, 5.0])
    # Unsorted samples are sorted first.
    t = T0 + np.array([2, 0, 1], dtype=np.int64) * S
    rows, _ = _aux_rows(AuxSeries(t, np.array([20.0, 0.0, 10.0])))
    np.testing.assert_array_equal(rows, [0.0, 10.0, 20.0, np.nan])


def test_aux_samples_on_the_edges_of_the_window_are_used() -> None:
    # A day before the first row and a day after the last (rows 0..3 s): inside the window,
    # so every row is interpolated between them; without them every row would be NaN.
    t = np.array([T0 - DAY_NS, T0 + 3 * S + DAY_NS], dtype=np.int64)
    rows, warnings = _aux_rows(AuxSeries(t, np.array([0.0, 1.0])))
    expected = (np.arange(4.0) * S + DAY_NS) / (2 * DAY_NS + 3 * S)
    np.testing.assert_allclose(rows, expected, rtol=1e-12)
    assert not any("auxiliary" in w for w in warnings)


def test_aux_sample_beyond_the_window_is_not_held_or_interpolated() -> None:
    t = np.array([T0 - DAY_NS - S, T0 + 2 * S], dtype=np.int64)
    for interpolate in (True, False):
        rows, warnings = _aux_rows(AuxSeries(t, np.array([-100.0, 2.0]), interpolate))
        assert np.isnan(rows[0]) and np.isnan(rows[1]) and rows[2] == 2.0, interpolate
        assert any("auxiliary channels: samples far outside" in w for w in warnings)


def test_aux_window_reaches_the_int64_limits_without_wrapping() -> None:
    # A baro that starts less than a day after the int64 minimum (two rows, 2**62 ns apart;
    # one fix exactly on the second, where fixes may be): the window is clipped to
    # [-2**63 + 1, 2**63 - 1], so a stamp at the int64 minimum is outside (ignored, a
    # warning) and one at -2**63 + 1 inside; the same at the maximum.
    low, high = I64_MIN + 10, -(2**62) + 10
    log = make_log([0.0, 1.0], alt=[0.0, 0.0], gps_t_s=[1.0], gps_alt=[0.0])
    log.baro.t_ns[:] = [low, high]
    log.gps.t_ns[:] = high

    def rows_for(stamps: list[int]) -> tuple[list[float], bool]:
        values = np.arange(len(stamps), dtype=float)
        log.aux.clear()
        log.aux["h_true_m"] = AuxSeries(np.array(stamps, dtype=np.int64), values, False)
        f = align(log, Config())
        warned = any("auxiliary channels" in w for w in f.warnings)
        return f.aux["h_true_m"].tolist(), warned

    assert rows_for([I64_MIN + 1]) == ([0.0, 0.0], False)
    values, warned = rows_for([I64_MIN, low])
    assert values == [1.0, 1.0] and warned  # the stamp at the minimum is not the held one

    low, high = 2**62 - 10, I64_MAX - 10_000
    log.baro.t_ns[:] = [low, high]
    log.gps.t_ns[:] = low
    assert rows_for([low, I64_MAX]) == ([0.0, 0.0], False)  # the maximum: after the rows


def test_time_outlier_warning_names_the_bulk_in_utc() -> None:
    # T0 is 2023-11-14T22:13:20Z; a corrupt stamp 30 years later is rejected.
    bt = np.arange(0.0, 20.0)
    log = make_log(bt, alt=np.zeros(20), gps_t_s=[1, 2], gps_alt=[0.0, 0.0])
    log.baro.t_ns[-1] = T0 + 30 * 365 * DAY_NS
    f = align(log, Config())
    assert f.counts["baro_rejected"] == {"time_outlier": 1}
    assert (
        "baro: 1 sample(s) with a time stamp far outside the log's bulk (2023-11-14T22:13:20Z "
        "to 2023-11-14T22:13:38Z) were rejected (a corrupt stamp)"
    ) in f.warnings


@pytest.mark.parametrize("interpolate", [True, False])
def test_aux_interpolation_mode_is_kept_per_channel(interpolate: bool) -> None:
    t = T0 + np.array([0, 2], dtype=np.int64) * S
    rows, _ = _aux_rows(AuxSeries(t, np.array([0.0, 2.0]), interpolate))
    assert rows[1] == (1.0 if interpolate else 0.0)


# --------------------------------------------------------------------------- time outliers


def _outliers(
    t_s: list[float] | np.ndarray, extra_ns: dict[int, int] | None = None, t0_ns: int = T0
) -> list[int]:
    t = t0_ns + np.round(np.asarray(t_s, dtype=float) * S).astype(np.int64)
    for i, ns in (extra_ns or {}).items():
        t[i] += ns
    mask = time_outliers(t)
    assert mask.dtype == np.bool_ and mask.shape == t.shape
    return np.flatnonzero(mask).tolist()


def test_time_outliers_with_fewer_than_three_stamps() -> None:
    assert _outliers([0.0, 1e8]) == [] and _outliers([5.0]) == []
    assert _outliers([0.0, 1.0, 2.0, 1e8]) == [3]


def test_time_outliers_are_found_in_any_order() -> None:
    t = np.r_[np.arange(0.0, 10.0), 1e8, np.arange(10.0, 20.0)]
    assert _outliers(t) == [10]
    assert _outliers(t[::-1]) == [10]
    assert _outliers(np.r_[-1e8, t]) == [0, 11]  # before the bulk too


def test_time_outlier_gap_floor_is_60_s_and_otherwise_100_periods() -> None:
    fast = np.arange(0.0, 2.0, 0.1)  # 10 Hz: 100 periods are 10 s, the 60 s floor rules
    end = fast[-1] + 60.0
    # (Stamps from 0 here: at 2023's stamps a float64 resolves 256 ns only.)
    assert _outliers(np.r_[fast, end], t0_ns=0) == []  # exactly 60 s: kept
    assert _outliers(np.r_[fast, end], {fast.size: 30}, t0_ns=0) == [fast.size]  # + 30 ns
    slow = np.arange(0.0, 20.0)  # 1 Hz: 100 periods, 100 s
    assert _outliers(np.r_[slow, slow[-1] + 99.0]) == []
    assert _outliers(np.r_[slow, slow[-1] + 101.0]) == [20]
    # The period is the median of the positive gaps: pairs 1 ns apart make it 1 ns (so the
    # 60 s floor rules), not the 1 s between the pairs.
    pairs = np.repeat(np.arange(0.0, 20.0), 2)
    bumps = dict.fromkeys(range(1, 40, 2), 1)
    assert _outliers(np.r_[pairs, 19.0 + 80.0], bumps, t0_ns=0) == [40]


def test_time_outliers_keep_the_bulk_and_real_second_flights() -> None:
    bulk = np.arange(0.0, 40.0)
    assert _outliers(np.r_[bulk, 1e6, 1e6]) == [40, 41]  # one stamp twice: rejected
    # A second cluster with at least 10 distinct stamps (and half its size) is a flight.
    second = 1e6 + np.arange(0.0, 12.0)
    assert _outliers(np.r_[bulk, second]) == []
    # 30 samples on 12 distinct stamps: fewer than half distinct, rejected.
    many = 1e6 + np.repeat(np.arange(0.0, 12.0), 3)[:30]
    assert _outliers(np.r_[bulk, many]) == list(range(40, 70))
    # A real second flight, then a lone stamp: the lone one is still rejected.
    assert _outliers(np.r_[bulk, second, 1e7]) == [52]
    # The largest cluster need not come first.
    assert _outliers(np.r_[-1e6, -1e6, bulk]) == [0, 1]


def test_time_outliers_of_equal_stamps_warn_nothing() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no median of an empty array
        assert _outliers([3.0, 3.0, 3.0, 3.0]) == []


# --------------------------------------------------------------------------- baro spikes


#: Uneven spacing: the gaps are 1, 2, ..., 10 s; each sample's allowed departure is
#: 10 m/s times the gap to its nearest neighbour plus the 10 m floor (first: 20 m, last:
#: 110 m, sample 5 at 15 s: 60 m).
SPIKE_T_S = np.cumsum(np.r_[0.0, np.arange(1.0, 11.0)])


def _spikes(alt: dict[int, float], t_s: np.ndarray = SPIKE_T_S) -> list[int]:
    t = T0 + np.round(t_s * S).astype(np.int64)
    a = np.zeros(t.shape[0])
    for i, v in alt.items():
        a[i] = v
    mask = baro_spikes(t, a, 10.0, 10.0)
    assert mask.dtype == np.bool_ and mask.shape == t.shape
    return np.flatnonzero(mask).tolist()


def test_spike_allowance_uses_each_sample_s_nearest_neighbour() -> None:
    assert _spikes({0: 19.0}) == [] and _spikes({0: 21.0}) == [0]  # first: 1 s, 20 m
    assert _spikes({10: 109.0}) == [] and _spikes({10: 111.0}) == [10]  # last: 10 s, 110 m
    assert _spikes({5: 59.0}) == [] and _spikes({5: 61.0}) == [5]  # inner: min(5, 6) s
    assert _spikes({}) == []


def test_three_samples_can_hold_a_spike_fewer_cannot() -> None:
    t = np.array([0.0, 1.0, 2.0])
    assert _spikes({1: 500.0}, t) == [1]
    assert _spikes({1: 500.0}, t[:2]) == []


def test_two_adjacent_spikes_are_both_found() -> None:
    # A 20 s first gap (allowance 210 m there) and then 1 s steps (20 m): samples 5 and 6
    # read 100 m, each with one small step (to the other) and one large.
    t = np.r_[0.0, 20.0 + np.arange(0.0, 14.0)]
    assert _spikes({5: 100.0, 6: 100.0}, t) == [5, 6]


def test_aux_samples_sharing_a_stamp_hold_the_last_logged() -> None:
    # 20 stamps logged twice each (50 s apart in the log order): a sort that is not stable
    # (numpy's default, above 16 samples) could put either first, and the hold takes the
    # last of equal stamps in the sorted order.
    stamps = np.tile(np.arange(20), 2)
    values = np.r_[np.zeros(20), np.arange(1.0, 21.0)]
    aux = AuxSeries(T0 + stamps.astype(np.int64) * S, values, interpolate=False)
    rows, _ = _aux_rows(aux, [float(k) for k in range(20)])
    np.testing.assert_array_equal(rows, np.arange(1.0, 21.0))


# --------------------------------------------------------------------------- baro cleaning


def _pressure_log(pressure: list[float] | np.ndarray, *, channel: bool = True) -> object:
    p = np.asarray(pressure, dtype=float)
    log = make_log(np.arange(float(p.size)), pressure=p, gps_t_s=[1.0], gps_alt=[100.0])
    if not channel:
        log.source.baro_channel = None
    return log


@pytest.mark.parametrize(("peak", "unit"), [(110.0, "kPa"), (110.5, "hPa"), (1099.9, "hPa")])
def test_a_pressure_peak_below_1100_pa_names_its_unit(peak: float, unit: str) -> None:
    log = _pressure_log(np.linspace(peak - 0.2, peak, 5))
    message = (
        f"baro pressure on /baro peaks at {peak:.6g}, which looks like {unit}, not Pa; if the "
        f"log really is in {unit}, pass --pressure-unit {unit}"
    )
    with pytest.raises(DataError, match="^" + re.escape(f"test.log: {message}") + "$"):
        align(log, Config())


def test_a_log_without_a_baro_channel_name_says_baro() -> None:
    log = _pressure_log([100.0, 101.0, 101.3], channel=False)
    with pytest.raises(DataError, match=r"^test\.log: baro pressure on baro peaks at 101\.3,"):
        align(log, Config())


def test_1100_pa_is_not_a_unit_error() -> None:
    f = align(_pressure_log(np.full(5, 1100.0)), Config())  # 30.9 km: thin but plausible
    assert f.counts["baro_read"] == 5 and f.counts["baro_samples"] == 5
    assert 30_000.0 < float(f.baro_alt_m[0]) < 32_000.0


def test_implausible_pressure_median_names_the_pressure_unit() -> None:
    # 96,000 Pa is +450 m on the standard day, -548 m with p0 = 90,000 Pa (below -500 m).
    log = _pressure_log(np.full(5, 96_000.0))
    assert align(log, Config()).counts["baro_samples"] == 5
    cold = Config().with_overrides({"isa.p0_pa": 90_000.0})
    message = (
        "baro altitude on /baro has median -547.707 m, outside the plausible -500 to 50000 m: "
        "the pressure unit is wrong: pass --pressure-unit with the unit the log is really in "
        "(Pa, hPa or kPa)"
    )
    with pytest.raises(DataError, match="^" + re.escape(f"test.log: {message}") + "$"):
        align(log, cold)


def test_implausible_altitude_median_names_the_field() -> None:
    # Exactly 100 km: still checked (the median band), not passed on to the unit check.
    for alt_m in (60_000.0, 100_000.0):
        log = make_log(np.arange(5.0), alt=np.full(5, alt_m), gps_t_s=[1.0], gps_alt=[100.0])
        message = (
            f"baro altitude on /baro has median {alt_m:.6g} m, outside the plausible -500 to "
            "50000 m: check the unit (mm? ft?) or the field named with --baro-field"
        )
        with pytest.raises(DataError, match="^" + re.escape(f"test.log: {message}") + "$"):
            align(log, Config())


def test_bad_pressures_are_counted_by_reason_at_the_range_edges() -> None:
    # 0 Pa: non-positive; 0.5 Pa: below the 1 Pa range; 1 Pa (79 km) and 120,000 Pa
    # (-1.5 km) are in the pressure range but outside the altitude range; 120,001 Pa is out.
    p = np.r_[np.full(40, 95_000.0), 0.0, 0.5, 1.0, 120_000.0, 120_001.0]
    f = align(_pressure_log(p), Config())
    assert f.counts["baro_rejected"] == {
        "non_positive_pressure": 1,
        "pressure_out_of_range": 2,
        "altitude_out_of_range": 2,
    }
    assert f.counts["baro_read"] == 45 and f.counts["baro_samples"] == 40
    assert (
        "baro: 5 of 45 sample(s) rejected (1 non positive pressure, 2 pressure out of range, "
        "2 altitude out of range)"
    ) in f.warnings


def test_a_logged_altitude_keeps_its_plausible_pressures_only() -> None:
    alt = np.full(6, 500.0)
    p = np.array([95_000.0, 0.0, 95_100.0, 200_000.0, np.nan, 95_200.0])
    log = make_log(np.arange(6.0), pressure=p, alt=alt, gps_t_s=[1.0], gps_alt=[500.0])
    f = align(log, Config())
    assert f.baro_pressure_pa is not None
    np.testing.assert_array_equal(
        f.baro_pressure_pa, [95_000.0, np.nan, 95_100.0, np.nan, np.nan, 95_200.0]
    )
    np.testing.assert_array_equal(f.baro_alt_m, alt)  # the altitude rows all stay


def test_a_pressure_that_overflows_its_unit_conversion_is_rejected_quietly() -> None:
    p = np.r_[np.full(20, 950.0), 1e307]  # hPa; the last one overflows to inf in Pa
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning
        f = align(_pressure_log(p), Config(), pressure_unit="hPa")
    assert f.counts["baro_rejected"] == {"nan": 1} and f.counts["baro_samples"] == 20


def test_logged_altitudes_out_of_range_are_rejected_and_most_is_a_unit_error() -> None:
    alt = np.r_[np.full(40, 500.0), -1000.0, -1000.5, 60_000.0, 60_000.5]
    log = make_log(np.arange(44.0), alt=alt, gps_t_s=[1.0], gps_alt=[500.0])
    f = align(log, Config())
    assert f.counts["baro_rejected"]["altitude_out_of_range"] == 2
    assert "baro: 2 of 44 sample(s) rejected (2 altitude out of range)" in f.warnings
    assert -1000.5 not in f.baro_alt_m and 60_000.5 not in f.baro_alt_m
    # Four of five out of range, on both sides (the median, 0 m, is plausible): no flight
    # does that, the unit or the field is wrong.
    most = make_log(
        np.arange(0.0, 500.0, 100.0), alt=[-2000.0, -2000.0, 0.0, 70_000.0, 70_000.0],
        gps_t_s=[200.0], gps_alt=[0.0],
    )  # fmt: skip
    with pytest.raises(DataError, match="has median magnitude 2000 m, not a plausible altitude"):
        align(most, Config())


@pytest.mark.parametrize(
    ("pressure", "alt", "why"),
    [
        (None, [np.nan] * 3, "3 nan"),
        ([0.0, -5.0, np.nan], None, "1 nan, 2 non positive pressure"),
    ],
)
def test_a_baro_without_a_valid_sample_says_why(pressure, alt, why) -> None:
    log = make_log([0.0, 1.0, 2.0], pressure=pressure, alt=alt, gps_t_s=[1.0], gps_alt=[0.0])
    message = f"test.log: baro channel /baro has no valid sample (3 read: {why})"
    with pytest.raises(DataError, match="^" + re.escape(message) + "$"):
        align(log, Config())
