"""What align() counts, says and returns for each kind of fix and sample it does not use.

Every reason a fix or a baro sample is dropped is counted under its own key and named in one
warning, worded exactly (the report, the batch summary and users' scripts read them); the
edges of each rule (a value on a bound, a gap exactly as long as allowed, a fix on a baro
stamp) go the documented way.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import warnings

import numpy as np
import pytest
from test_align import T0, S, make_log

from zsb_replay.align import (
    BARO_PRESSURE_RANGE_PA,
    MAX_PLAUSIBLE_ALT_M,
    PLAUSIBLE_MEDIAN_ALT_M,
    align,
    baro_spikes,
    time_outliers,
)
from zsb_replay.config import Config
from zsb_replay.errors import ConfigError, DataError
from zsb_replay.isa import isa_altitude_m, isa_pressure_pa
from zsb_replay.schema import ChannelInfo, SensorLog


def _with_gps_stamps(log: SensorLog, stamps: dict[int, int]) -> SensorLog:
    """The log with some fixes' stamps (ns) set exactly (beyond what float seconds hold)."""
    t_ns = log.gps.t_ns.copy()
    for i, stamp in stamps.items():
        t_ns[i] = stamp
    return dataclasses.replace(log, gps=dataclasses.replace(log.gps, t_ns=t_ns))


BARO_T = np.arange(0.0, 101.0)  # 101 rows, 1 Hz


def _rejecting_log() -> SensorLog:
    """One fix of every rejection reason among 20 good ones."""
    good_t = list(np.arange(10.5, 30.5))  # 20 fixes
    t = [*good_t, 40.5, 41.5, 42.5, 43.5, 44.5, 50.5, 51.5, 52.5, 60.0, 70.0, -5.0, 200.0]
    alt = [100.0] * 24 + [np.nan, 2e5] + [100.0] * 6  # 24: no altitude; 25: implausible
    ok = [True] * len(t)
    ok[22] = False  # no fix
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=alt, fix_ok=ok)
    # Time outliers: 21 on the upper limit of the stamps, 23 on the lower one.
    return _with_gps_stamps(log, {21: 2**62, 23: -(2**62)})


def test_every_rejected_fix_is_counted_under_its_reason(caplog: pytest.LogCaptureFixture) -> None:
    log = _rejecting_log()
    log = dataclasses.replace(log, gps=dataclasses.replace(log.gps, alt_m=log.gps.alt_m.copy()))
    log.gps.alt_m[26] = 900.0  # a spike among 100 m fixes, 1 s from its neighbours
    with caplog.at_level(logging.WARNING, logger="zsb_replay.align"):
        flight = align(log, Config())
    assert flight.counts["gps_read"] == 32
    assert flight.counts["fixes_rejected"] == {
        "time_outlier": 2,
        "no_fix": 1,
        "nan": 1,
        "implausible_altitude": 1,
        "spike": 1,
        "before_first_baro": 1,
        "after_last_baro": 1,
    }
    assert flight.counts["fixes_used"] == 32 - 8
    line = (
        "GPS: 8 of 32 message(s) not used (2 time outlier, 1 no fix, 1 nan, "
        "1 implausible altitude, 1 spike, 1 before first baro, 1 after last baro)"
    )
    assert line in flight.warnings
    assert f"test.log: {line}" in [r.getMessage() for r in caplog.records]
    # The spike's neighbours stayed, and no array kept the spike.
    assert 900.0 not in flight.fix_gps_alt_m
    assert flight.fix_gps_alt_m.shape == flight.fix_t_ns.shape == flight.fix_dl_m.shape


def test_a_fix_altitude_on_the_plausible_bound_is_kept() -> None:
    t = np.arange(10.5, 20.5)
    alt = np.full(10, MAX_PLAUSIBLE_ALT_M)
    alt[0] = -MAX_PLAUSIBLE_ALT_M - 1.0
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=alt)
    flight = align(log, Config())
    assert flight.counts["fixes_rejected"] == {"implausible_altitude": 1}
    assert flight.n_fixes == 9


def test_half_the_fixes_implausible_is_a_count_more_is_a_unit_error() -> None:
    t = np.arange(10.5, 14.5)
    half = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[100, 2e5, 2e5, 100])
    flight = align(half, Config())
    assert flight.counts["fixes_rejected"] == {"implausible_altitude": 2}
    most = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[100, 2e5, 2e5, 2e5])
    with pytest.raises(DataError) as err:
        align(most, Config())
    assert str(err.value).endswith(
        "GPS altitude on /gps has median magnitude 200000 m, not a plausible altitude: "
        "check the unit (mm?) or the field named with --gps-field"
    )


def test_no_usable_fix_names_the_channel_and_every_reason() -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[-5.0, 200.0], gps_alt=[1.0, 1.0])
    with pytest.raises(DataError) as err:
        align(log, Config())
    assert str(err.value).endswith(
        "GPS channel /gps never has a usable fix (2 messages; rejected: 1 before first baro, "
        "1 after last baro); a replay needs at least one fix inside the baro's time span"
    )
    empty = make_log(BARO_T, alt=np.full(101, 100.0))
    empty = dataclasses.replace(empty, source=dataclasses.replace(empty.source, gps_channel=None))
    with pytest.raises(DataError) as err:
        align(empty, Config())
    assert str(err.value).endswith(
        "GPS channel GPS never has a usable fix (0 messages; rejected: none); a replay needs "
        "at least one fix inside the baro's time span"
    )


def test_gps_delay_shifts_every_fix_by_exactly_its_nanoseconds() -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.5, 20.5], gps_alt=[100, 100])
    config = Config().with_overrides({"alignment.gps_delay_s": 1.0})
    flight = align(log, config)
    np.testing.assert_array_equal(flight.fix_t_ns, log.gps.t_ns - 10**9)


def test_a_fix_on_a_baro_stamp_belongs_to_that_row() -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.0, 20.5], gps_alt=[100, 100])
    flight = align(log, Config())
    np.testing.assert_array_equal(flight.fix_row, [10, 21])


def test_a_single_baro_row_holds_the_fix_at_its_own_time() -> None:
    log = make_log([5.0], alt=[100.0], gps_t_s=[5.0], gps_alt=[101.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no statistics of an empty gap list
        flight = align(log, Config())
    assert flight.n_fixes == 1
    assert "fixes_rejected" not in flight.counts


def _gap_log(baro_t: list[float], fix_t: list[float]) -> SensorLog:
    return make_log(
        baro_t, alt=np.full(len(baro_t), 100.0), gps_t_s=fix_t, gps_alt=[100.0] * len(fix_t)
    )


def test_a_fix_in_a_gap_between_the_first_two_or_last_two_rows_is_not_used() -> None:
    baro = [
        0.0,
        30.0,
        *np.arange(31.0, 60.0),
        90.0,
    ]  # 30 s gaps after the first row and before the last
    flight = align(_gap_log(baro, [15.0, 40.5, 75.0]), Config())
    assert flight.counts["fixes_rejected"] == {"in_baro_gap": 2}
    assert flight.n_fixes == 1


def test_two_rows_split_by_a_logger_gap_reject_the_fix_inside_it() -> None:
    config = Config().with_overrides({"alignment.max_gap_s": 50.0})
    flight = align(_gap_log([0.0, 100.0], [0.0, 50.0]), config)
    assert flight.counts["fixes_rejected"] == {"in_baro_gap": 1}


def test_a_gap_exactly_max_gap_s_long_still_holds_fixes() -> None:
    config = Config().with_overrides({"alignment.max_gap_s": 8.0})
    baro = [*np.arange(0.0, 10.0), *np.arange(17.0, 30.0)]  # an 8 s gap after row 9
    t = np.asarray(baro)
    assert t[10] * 1e9 * 1e-9 - t[9] * 1e9 * 1e-9 == 8.0  # no rounding at the edge
    flight = align(_gap_log(baro, [12.0, 20.5]), config)
    assert flight.n_fixes == 2 and flight.n_segments == 1


def test_logger_gaps_are_counted_in_seconds_from_the_first_row_and_warned_about() -> None:
    config = Config().with_overrides({"alignment.max_gap_s": 50.0})
    # The last row alone, 90 s on: a logger gap, yet too close to be a time outlier.
    baro = [*np.arange(0.0, 20.0), *np.arange(100.0, 120.0), 209.0]
    flight = align(_gap_log(baro, [5.5, 105.5]), config)
    assert flight.counts["segments"] == 3
    np.testing.assert_allclose(flight.counts["logger_gaps"], [[19.0, 100.0], [119.0, 209.0]])
    assert (
        "2 logger gap(s) (no baro sample for more than alignment.max_gap_s = 50 s; longest "
        "90 s) split the log into 3 segments; the filter restarts in each (1 segment(s) "
        "have no fix and no estimates)"
    ) in flight.warnings
    assert flight.fix_segment is not None and flight.fix_segment.dtype == np.int32
    np.testing.assert_array_equal(flight.fix_segment, [0, 1])
    assert flight.row_segment is not None
    np.testing.assert_array_equal(np.unique(flight.row_segment), [0, 1, 2])
    both = align(_gap_log(baro[:-1], [5.5, 105.5]), config)
    assert (
        "1 logger gap(s) (no baro sample for more than alignment.max_gap_s = 50 s; longest "
        "81 s) split the log into 2 segments; the filter restarts in each"
    ) in both.warnings
    assert both.fix_segment is not None and both.row_segment is not None
    np.testing.assert_array_equal(both.fix_segment, [0, 1])
    one = align(_gap_log(baro[:20], [5.5]), config)
    assert one.row_segment is None and one.fix_segment is None
    assert one.counts["segments"] == 1 and one.counts["logger_gaps"] == []


def test_the_accuracy_warning_only_when_no_fix_has_its_own() -> None:
    t = [10.5, 11.5]
    none = align(make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1]), Config())
    line = (
        "GPS: no fix carries its own vertical accuracy (a CSV names it in a column such as "
        "gps_std_m, vacc_m or epv_m); every fix uses the default measurement.gps_var = 6.25 "
        "m^2 (2.50 m 1-sigma)"
    )
    assert line in none.warnings
    some = align(
        make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1], var=[4.0, np.nan]),
        Config(),
    )
    assert not any("vertical accuracy" in w for w in some.warnings)
    np.testing.assert_array_equal(some.fix_var_m2, [4.0, 6.25])
    assert some.counts["fixes_default_variance"] == 1
    config = Config().with_overrides({"measurement.use_gps_covariance": False})
    off = align(
        make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1], var=[4.0, 4.0]),
        config,
    )
    assert not any("vertical accuracy" in w for w in off.warnings)
    np.testing.assert_array_equal(off.fix_var_m2, [6.25, 6.25])


def test_fixes_without_a_position_are_counted_and_named() -> None:
    t = [10.5, 11.5, 12.5]
    none = align(make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1, 1]), Config())
    assert none.counts["fixes_without_position"] == 3
    assert (
        "GPS: the log has no horizontal position, so the distance flown is taken as 0 and only "
        "the per-second process noise (q_*_per_s) applies"
    ) in none.warnings
    # A fix with a latitude but no longitude has no position either.
    lat, lon = [47.0, 47.0, 47.001], [8.0, np.nan, 8.0]
    some = align(
        make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1, 1], lat=lat, lon=lon),
        Config(),
    )
    assert some.counts["fixes_without_position"] == 1
    assert (
        "GPS: 1 fix(es) have no horizontal position; the distance across them is counted at "
        "the next fix with one"
    ) in some.warnings
    placed = align(
        make_log(
            BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=[1, 1, 1], lat=lat, lon=[8.0] * 3
        ),
        Config(),
    )
    assert "fixes_without_position" not in placed.counts


@pytest.mark.parametrize(
    ("fix_t", "shared"),
    [([10.2, 10.6], 1), ([10.2, 20.5, 20.6], 1), ([10.2, 10.4, 20.6], 1), ([10.5], 0)],
)
def test_fixes_sharing_a_row_are_counted(fix_t: list[float], shared: int) -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=fix_t, gps_alt=[1.0] * len(fix_t))
    flight = align(log, Config())
    assert flight.counts.get("fixes_sharing_a_row", 0) == shared


def test_row_gps_between_shows_each_row_s_last_fix_from_any_start() -> None:
    log = make_log(
        BARO_T,
        alt=np.full(101, 100.0),
        gps_t_s=[10.0, 12.2, 12.6, 15.0],
        gps_alt=[1.0, 2.0, 3.0, 4.0],
        var=[1.0, 2.0, 3.0, 4.0],
    )
    flight = align(log, Config())
    np.testing.assert_array_equal(flight.fix_row, [10, 13, 13, 15])
    alt, var = flight.row_gps_between(12, 16)
    np.testing.assert_array_equal(alt, [np.nan, 3.0, np.nan, 4.0])
    np.testing.assert_array_equal(var, [np.nan, 3.0, np.nan, 4.0])
    assert var.dtype == np.float64
    alt, _ = flight.row_gps_between(10, 11)
    np.testing.assert_array_equal(alt, [1.0])


def test_a_configured_datum_is_used_as_given() -> None:
    config = Config().with_overrides({"measurement.h0": 250.0})
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.5], gps_alt=[100.0])
    assert align(log, config).h0_m == 250.0


def test_the_pressure_unit_is_named_when_unknown_and_ignored_without_pressure() -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.5], gps_alt=[100.0])
    with pytest.raises(ConfigError, match="unknown pressure unit 'psi'; use Pa, hPa or kPa") as err:
        align(log, Config(), pressure_unit="psi")
    assert err.value.key == "--pressure-unit"
    flight = align(log, Config(), pressure_unit="hPa")  # an altitude log: nothing to convert
    np.testing.assert_array_equal(flight.baro_alt_m, 100.0)


def test_baro_from_pressure_uses_the_configured_isa() -> None:
    p = isa_pressure_pa(np.full(101, 500.0))
    log = make_log(BARO_T, pressure=p, gps_t_s=[10.5], gps_alt=[500.0])
    config = Config().with_overrides({"isa.t0_k": 298.15})
    flight = align(log, config)
    np.testing.assert_allclose(flight.baro_alt_m, isa_altitude_m(p, config.isa), rtol=0, atol=1e-9)
    assert abs(float(flight.baro_alt_m[0]) - 500.0) > 10.0


def test_pressures_on_the_plausible_bounds_are_kept() -> None:
    p_lo, p_hi = BARO_PRESSURE_RANGE_PA
    pressure = np.full(101, 95000.0)
    pressure[[3, 4]] = [p_lo, p_hi]
    pressure[5] = p_hi + 1.0
    log = make_log(
        BARO_T, pressure=pressure, alt=np.full(101, 100.0), gps_t_s=[10.5], gps_alt=[100.0]
    )
    flight = align(log, Config())
    assert flight.baro_pressure_pa is not None
    assert flight.baro_pressure_pa[3] == p_lo and flight.baro_pressure_pa[4] == p_hi
    assert np.isnan(flight.baro_pressure_pa[5])


@pytest.mark.parametrize("med", [PLAUSIBLE_MEDIAN_ALT_M[0], PLAUSIBLE_MEDIAN_ALT_M[1]])
def test_a_median_baro_altitude_on_the_plausible_bounds_is_accepted(med: float) -> None:
    log = make_log(BARO_T, alt=np.full(101, med), gps_t_s=[10.5], gps_alt=[med])
    assert align(log, Config()).n_rows == 101


def test_a_median_baro_altitude_outside_the_band_names_the_unit() -> None:
    log = make_log(BARO_T, alt=np.full(101, -600.0), gps_t_s=[10.5], gps_alt=[0.0])
    with pytest.raises(DataError) as err:
        align(log, Config())
    assert str(err.value).endswith(
        "baro altitude on /baro has median -600 m, outside the plausible -500 to 50000 m: "
        "check the unit (mm? ft?) or the field named with --baro-field"
    )


def test_half_the_baro_out_of_range_is_a_count_more_is_not() -> None:
    alt = np.full(100, 100.0)
    alt[:50] = 70000.0  # above the 60 km range, on half the samples
    log = make_log(np.arange(100.0), alt=alt, gps_t_s=[60.5], gps_alt=[100.0])
    flight = align(log, Config())
    assert flight.counts["baro_rejected"] == {"altitude_out_of_range": 50}
    assert "baro: 50 of 100 sample(s) rejected (50 altitude out of range)" in flight.warnings


def test_a_baro_far_off_in_median_is_a_unit_error() -> None:
    log = make_log(BARO_T, alt=np.full(101, 2e5), gps_t_s=[10.5], gps_alt=[100.0])
    with pytest.raises(DataError) as err:
        align(log, Config())
    assert str(err.value).endswith(
        "baro altitude on /baro has median magnitude 200000 m, not a plausible altitude: "
        "check the unit (mm? ft?) or the field named with --baro-field"
    )
    at_bound = make_log(
        BARO_T, alt=np.full(101, MAX_PLAUSIBLE_ALT_M), gps_t_s=[10.5], gps_alt=[1.0]
    )
    with pytest.raises(DataError, match="outside the plausible -500 to 50000 m"):
        align(at_bound, Config())  # on the magnitude bound: the median band says why


def test_a_baro_spike_is_counted_and_named_with_the_speed_limit() -> None:
    alt = np.full(101, 100.0)
    alt[50] = 400.0
    log = make_log(BARO_T, alt=alt, gps_t_s=[10.5], gps_alt=[100.0])
    flight = align(log, Config())
    assert flight.counts["baro_rejected"] == {"spike": 1}
    assert flight.counts["baro_samples"] == 100
    assert (
        "baro: 1 sample(s) departing from their neighbours faster than "
        "alignment.max_vertical_speed_m_s = 150 m/s were rejected (a corrupt sample)"
    ) in flight.warnings
    assert 400.0 not in flight.baro_alt_m


def test_the_baro_rejection_warning_leaves_time_outliers_to_their_own() -> None:
    t = np.r_[np.arange(100.0), 1e6]  # one stamp 11 days on
    alt = np.full(101, 100.0)
    alt[3] = np.nan
    log = make_log(t, alt=alt, gps_t_s=[10.5], gps_alt=[100.0])
    flight = align(log, Config())
    assert flight.counts["baro_rejected"] == {"time_outlier": 1, "nan": 1}
    assert "baro: 1 of 101 sample(s) rejected (1 nan)" in flight.warnings


def test_a_single_fix_is_never_out_of_order() -> None:
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.5], gps_alt=[100.0])
    flight = align(log, Config())
    assert "fixes_out_of_order" not in flight.counts
    assert flight.warnings == [
        "GPS: no fix carries its own vertical accuracy (a CSV names it in a column such as "
        "gps_std_m, vacc_m or epv_m); every fix uses the default measurement.gps_var = 6.25 "
        "m^2 (2.50 m 1-sigma)",
        "GPS: the log has no horizontal position, so the distance flown is taken as 0 and only "
        "the per-second process noise (q_*_per_s) applies",
    ]


def test_aux_samples_outside_the_window_are_warned_about() -> None:
    from zsb_replay.schema import AuxSeries

    aux = AuxSeries(
        t_ns=np.array([T0, T0 + 400 * 86_400 * S], dtype=np.int64),
        values=np.array([1.0, 2.0]),
        interpolate=False,
    )
    log = make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=[10.5], gps_alt=[100.0], aux={"x": aux})
    flight = align(log, Config())
    assert "auxiliary channels: samples far outside the baro's time span ignored" in flight.warnings


# --------------------------------------------------------------------------- the spike rule


def test_spike_window_is_eleven_samples_shifted_inward_at_the_ends() -> None:
    # Each high sample sits between low ones, so each is a candidate; the median of its
    # window of 11 (shifted inward at the ends) decides.
    t_ns = (np.arange(30) * S).astype(np.int64)
    alt = np.zeros(30)
    alt[[0, 2, 4, 6, 8]] = 500.0  # 5 of the first 11: the median is low, all are spikes
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [0, 2, 4, 6, 8]
    # 6 of the first 11, more than the median ignores: there the median is high, so the low
    # samples 1, 3, 5 look like spikes; 6, 8 and 10 have windows further in (1-11, 3-13,
    # 5-15) where the median is low again.
    alt[10] = 500.0
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [1, 3, 5, 6, 8, 10]
    mirrored = alt[::-1].copy()  # the same at the end, the window shifted inward
    assert list(np.flatnonzero(baro_spikes(t_ns, mirrored, 1.0))) == [19, 21, 23, 24, 26, 28]
    alt = np.zeros(30)
    alt[[12, 14, 16]] = 500.0  # the middle: 3 of 11
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [12, 14, 16]


def test_a_departure_exactly_as_allowed_is_no_spike() -> None:
    t_ns = (np.arange(20) * S).astype(np.int64)
    alt = np.zeros(20)
    alt[10] = 1.0 * 1.0 + 10.0  # speed 1 m/s x 1 s + the 10 m floor
    assert not np.any(baro_spikes(t_ns, alt, 1.0))
    alt[10] += 1e-9
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [10]


def test_one_spike_among_two_samples_is_not_judged() -> None:
    t_ns = np.array([0, S], dtype=np.int64)
    assert not np.any(baro_spikes(t_ns, np.array([0.0, 1e4]), 1.0))
    t_ns3 = np.array([0, S, 2 * S], dtype=np.int64)
    assert list(np.flatnonzero(baro_spikes(t_ns3, np.array([0.0, 1e4, 0.0]), 1.0))) == [1]


def test_spike_candidates_across_the_block_boundary(monkeypatch: pytest.MonkeyPatch) -> None:
    import zsb_replay.align as align_mod

    monkeypatch.setattr(align_mod, "_SPIKE_BLOCK", 8)
    t_ns = (np.arange(40) * S).astype(np.int64) + T0  # an absolute start: t0 is the first
    for spike in (7, 8, 15, 16, 0, 39):
        alt = np.linspace(0.0, 39.0, 40)
        alt[spike] += 300.0
        assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [spike], spike
    # The allowance uses the nearest neighbour's time across the boundary too.
    t_irregular = np.r_[np.arange(8) * 10.0, 71.0, 72.0, np.arange(10, 20) * 10.0]
    alt = np.zeros(20)
    alt[8] = 25.0  # 1 s from its right neighbour: allowed 1 x 1 + 10 m
    got = baro_spikes((t_irregular * S).astype(np.int64), alt, 1.0)
    assert list(np.flatnonzero(got)) == [8]


def test_time_outliers_with_repeated_stamps_use_the_positive_gaps() -> None:
    # 1 Hz stamps, each logged 4 times (the median gap would be 0), and a cluster 2 h on.
    bulk = np.repeat(np.arange(50) * S, 4)
    late = np.array([7200 * S, 7201 * S])
    got = time_outliers(np.r_[bulk, late].astype(np.int64))
    assert got.dtype == np.bool_
    assert int(np.count_nonzero(got)) == 2 and bool(got[-1]) and bool(got[-2])
    # Gap bound: 100 periods of 1 s, floored at 60 s: a cluster 90 s on is kept.
    near = np.r_[bulk, 50 * S + 90 * S, 50 * S + 91 * S].astype(np.int64)
    assert not np.any(time_outliers(near))


def test_time_outlier_dates_are_utc() -> None:
    from zsb_replay.align import _fmt_utc

    assert _fmt_utc(0) == "1970-01-01T00:00:00Z"
    assert _fmt_utc(T0) == "2023-11-14T22:13:20Z"


def test_channel_info_for_baro_is_named_in_unit_errors() -> None:
    log = make_log(BARO_T, alt=np.full(101, 2e5), gps_t_s=[10.5], gps_alt=[100.0])
    log = dataclasses.replace(
        log, source=dataclasses.replace(log.source, baro_channel=ChannelInfo("/alt", "x", "x", 101))
    )
    with pytest.raises(DataError, match="baro altitude on /alt has median magnitude"):
        align(log, Config())


def test_a_single_baro_sample_at_an_implausible_altitude_is_a_unit_error() -> None:
    log = make_log([5.0], alt=[-600.0], gps_t_s=[5.0], gps_alt=[0.0])
    with pytest.raises(DataError, match="has median -600 m, outside the plausible"):
        align(log, Config())


def test_a_fix_spike_is_judged_at_the_speed_limit_plus_the_50_m_floor() -> None:
    # Fixes 1 s apart: a fix may depart 150 m/s x 1 s + 50 m = 200 m from its neighbours.
    t = np.arange(10.5, 40.5)
    for off, rejected in ((180.0, False), (250.0, True)):
        alt = np.full(30, 100.0)
        alt[15] += off
        flight = align(make_log(BARO_T, alt=np.full(101, 100.0), gps_t_s=t, gps_alt=alt), Config())
        assert flight.counts.get("fixes_rejected", {}).get("spike", 0) == int(rejected), off


def test_a_lone_candidate_is_judged_by_its_window() -> None:
    # 10 is far from 11 (20 m in 20 s is within 11's allowance of 1 m/s x 20 s + 10 m, not
    # within 10's own 1 m/s x 1 s + 10 m): the only candidate, and 20 m off its median.
    t_s = np.r_[np.arange(11.0), 30.0 + 20.0 * np.arange(20)]  # 11 on: 20 s apart
    alt = np.zeros(31)
    alt[9], alt[10] = 10.0, 20.0
    got = baro_spikes((t_s * S).astype(np.int64), alt, 1.0)
    assert list(np.flatnonzero(got)) == [10]


def test_a_candidate_exactly_its_allowance_off_its_median_is_kept() -> None:
    t_ns = (np.arange(20) * S).astype(np.int64)
    alt = np.zeros(20)
    alt[9], alt[10] = -1.0, 11.0  # 10 is 12 m from 9 (a candidate), 11 m from the median
    assert not np.any(baro_spikes(t_ns, alt, 1.0))
    alt[10] = 11.0 + 1e-9
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [10]


def test_steps_exactly_the_allowance_make_no_candidate() -> None:
    # Each step is 11 m in 1 s, exactly 1 m/s x 1 s + 10 m: none is a candidate, so the
    # 22 m peak (22 m off its window's median) is not judged.
    t_ns = (np.arange(20) * S).astype(np.int64)
    alt = np.zeros(20)
    alt[9], alt[10], alt[11] = 11.0, 22.0, 11.0
    assert not np.any(baro_spikes(t_ns, alt, 1.0))
    alt[10] = 22.0 + 1e-9
    assert list(np.flatnonzero(baro_spikes(t_ns, alt, 1.0))) == [10]


def test_time_outlier_dates_are_utc_in_any_local_zone(monkeypatch: pytest.MonkeyPatch) -> None:
    from zsb_replay.align import _fmt_utc

    monkeypatch.setenv("TZ", "Asia/Tokyo")
    time.tzset()
    try:
        assert _fmt_utc(0) == "1970-01-01T00:00:00Z"
    finally:
        monkeypatch.undo()
        time.tzset()


def test_most_baro_samples_out_of_range_is_a_unit_error_whatever_the_median() -> None:
    # +-100 km samples: the median (0 m) passes the band, the range rule does not.
    alt = np.r_[np.full(50, 1e5), np.full(50, -1e5)]
    log = make_log(np.arange(100.0), alt=alt, gps_t_s=[10.5], gps_alt=[100.0])
    with pytest.raises(DataError) as err:
        align(log, Config())
    assert str(err.value).endswith(
        "baro altitude on /baro has median magnitude 100000 m, not a plausible altitude: "
        "check the unit (mm? ft?) or the field named with --baro-field"
    )
