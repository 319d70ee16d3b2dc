"""Alignment at its edges: the baro-gap threshold, the relative-baro datum, GPS variances.

Each test sits on the boundary its rule draws, so a changed threshold, a dropped condition
or a datum taken from the wrong fixes fails here (issue 15's survivors in ``align.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_align import T0, S, make_log

from zsb_replay.align import BARO_GAP_PERIODS, MIN_BARO_GAP_S, align
from zsb_replay.config import Config
from zsb_replay.schema import AuxSeries


def _gapped(period_s: float, gap_s: float) -> tuple[np.ndarray, float]:
    """Baro rows every period_s over 0-10 s and 10 + gap_s to 20 s; a fix mid-gap."""
    before = np.arange(0.0, 10.0 + period_s / 2, period_s)
    after = before[-1] + gap_s + np.arange(0.0, 10.0, period_s)
    return np.r_[before, after], float(before[-1] + gap_s / 2)


@pytest.mark.parametrize(
    ("period_s", "threshold_s"),
    [(0.05, MIN_BARO_GAP_S), (0.25, BARO_GAP_PERIODS * 0.25)],  # 1 s floor; 10 periods
)
def test_fix_in_a_baro_gap_just_under_and_just_over_the_threshold(
    period_s: float, threshold_s: float
) -> None:
    assert threshold_s in (1.0, 2.5)  # the rule: max(1 s, 10 median periods)
    for gap_s, rejected in ((0.95 * threshold_s, False), (1.05 * threshold_s, True)):
        bt, fix_t = _gapped(period_s, gap_s)
        log = make_log(
            bt, alt=np.zeros(bt.size), gps_t_s=[1.0, fix_t, 15.0], gps_alt=[0.0, 0.0, 0.0]
        )
        f = align(log, Config())
        if rejected:
            assert f.counts["fixes_rejected"] == {"in_baro_gap": 1}, gap_s
            assert f.n_fixes == 2
        else:
            assert "fixes_rejected" not in f.counts or not f.counts["fixes_rejected"], gap_s
            assert f.n_fixes == 3
            assert f.fix_t_s[1] == pytest.approx(fix_t)


def test_baro_gap_threshold_never_exceeds_the_logger_gap() -> None:
    # 1 Hz baro: ten periods are 10 s, but alignment.max_gap_s = 6 s caps the fix's gap.
    bt = np.r_[np.arange(0.0, 30.0), np.arange(37.0, 60.0)]  # a 8 s gap: a logger gap
    log = make_log(bt, alt=np.zeros(bt.size), gps_t_s=[5.0, 33.0, 50.0], gps_alt=[0, 0, 0])
    f = align(log, Config().with_overrides({"alignment.max_gap_s": 6.0}))
    assert f.counts["fixes_rejected"] == {"in_baro_gap": 1}
    assert f.counts["segments"] == 2


def test_relative_datum_comes_from_the_fixes_on_the_ground() -> None:
    # Exactly three fixes on the ground (|baro| < 1 m): GPS = 590 + baro. Four more at
    # |baro| = 1.0 m (not < 1) and the flight say 600 m, so a datum from any other subset
    # (all fixes, the first ten, |baro| <= 1 or < 2, four or more ground fixes needed)
    # comes out near 600 m.
    bt = np.arange(0.0, 60.0, 1.0)
    rel = np.r_[-0.5, 0.3, 0.9, 1.0, -1.0, 1.0, 1.0, np.linspace(5.0, 300.0, 53)]
    gps_alt = np.where(np.abs(rel) < 1.0, 590.0 + rel, 600.0 + rel)
    log = make_log(bt, alt=rel, gps_t_s=bt, gps_alt=gps_alt, relative=True)
    f = align(log, Config())
    assert f.baro_datum_m == pytest.approx(590.0, abs=1e-9)
    assert f.h0_m == pytest.approx(590.0, abs=1e-9)
    assert np.allclose(f.fix_baro_m, rel + 590.0)
    assert any("datum was set to 590.00 m" in w for w in f.warnings)


def test_relative_datum_without_three_ground_fixes_uses_the_first_ten() -> None:
    # Only two fixes read near 0 (not enough): the median of gps - baro over the first ten
    # fixes (650, 650, 700 x3, 720 x5: 710 m) is taken, not over the two (650), the first
    # nine or the ten after the first (720), nor over all (the later fixes say 800).
    bt = np.arange(0.0, 40.0, 1.0)
    rel = np.r_[0.1, -0.2, np.linspace(5.0, 200.0, 38)]
    offset = np.r_[650.0, 650.0, np.full(3, 700.0), np.full(5, 720.0), np.full(30, 800.0)]
    log = make_log(bt, alt=rel, gps_t_s=bt, gps_alt=rel + offset, relative=True)
    f = align(log, Config())
    assert f.baro_datum_m == pytest.approx(710.0, abs=1e-9)


def test_aux_samples_outside_the_day_window_are_dropped_with_a_warning() -> None:
    day_s = 86_400
    t = T0 + np.array([-(day_s + 1) * S, -day_s * S, 0, 2 * S, (2 + day_s) * S], dtype=np.int64)
    aux = {"h_true_m": AuxSeries(t, np.array([-100.0, 7.0, 0.0, 2.0, 9.0]), interpolate=False)}
    log = make_log([0, 1, 2, 3], alt=np.zeros(4), gps_t_s=[1], gps_alt=[0], aux=aux)
    f = align(log, Config())
    assert any("auxiliary channels: samples far outside" in w for w in f.warnings)
    assert f.aux["h_true_m"].tolist() == [0.0, 0.0, 2.0, 2.0]
    # On the window's edges (a day before the first row, a day after the last): no warning.
    edge = T0 + np.array([-day_s * S, 0, (3 + day_s) * S], dtype=np.int64)
    aux = {"h_true_m": AuxSeries(edge, np.array([1.0, 2.0, 3.0]))}
    log = make_log([0, 1, 2, 3], alt=np.zeros(4), gps_t_s=[1], gps_alt=[0], aux=aux)
    f = align(log, Config())
    assert not any("auxiliary" in w for w in f.warnings)


def test_one_segment_bounds_cover_every_row_and_fix() -> None:
    log = make_log(np.arange(0.0, 10.0, 0.5), alt=np.zeros(20), gps_t_s=[1, 2, 3], gps_alt=[0] * 3)
    f = align(log, Config())
    ((rows, fixes),) = f.segment_bounds()
    assert (rows.start, rows.stop, fixes.start, fixes.stop) == (0, 20, 0, 3)
    bare = dataclasses.replace(f, row_segment=None, fix_segment=None)
    assert bare.segment_bounds() == [(slice(0, 20), slice(0, 3))]


def test_non_positive_gps_variance_takes_the_default() -> None:
    bt = np.arange(0.0, 10.0, 0.5)
    log = make_log(
        bt,
        alt=np.zeros(bt.size),
        gps_t_s=[0.5, 1.5, 2.5, 3.5, 4.5],
        gps_alt=np.zeros(5),
        var=[4.0, 0.0, -1.0, np.nan, 1e-6],
    )
    cfg = Config()
    f = align(log, cfg)
    default = cfg.measurement.gps_var
    assert f.fix_var_m2.tolist() == [4.0, default, default, default, 1e-6]
    assert f.counts["fixes_bad_variance"] == 2
    assert f.counts["fixes_default_variance"] == 3
    assert any("2 fix(es) report a non-positive vertical variance" in w for w in f.warnings)
    np.testing.assert_array_equal(f.row_gps_var_m2[f.fix_row], f.fix_var_m2)


def test_two_segment_bounds_with_and_without_fix_segments() -> None:
    bt = np.r_[np.arange(0.0, 10.0), np.arange(700.0, 710.0)]  # a 690 s logger gap
    log = make_log(bt, alt=np.zeros(20), gps_t_s=[1, 2, 3, 701, 702], gps_alt=[0] * 5)
    f = align(log, Config())
    assert f.n_segments == 2
    want = [(slice(0, 10), slice(0, 3)), (slice(10, 20), slice(3, 5))]
    assert f.segment_bounds() == want
    assert dataclasses.replace(f, fix_segment=None).segment_bounds() == want
