"""Tuning (algorithm.md §9): the search, the delay start, and recovery of known noise levels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from zsb_replay.filter import FixInputs, ZsbParams
from zsb_replay.filter.tune import (
    Theta,
    TuneData,
    apply_theta,
    compass_search,
    cv_windows,
    delay_start,
    log_likelihood,
    tune,
)

Q_B_DEFAULT = 0.0178


def _params(q_b_per_s: float = Q_B_DEFAULT) -> ZsbParams:
    return ZsbParams(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, 9),
        q_a_per_m=0.0,
        q_a_per_s=2.5e-9,
        q_b_per_m=0.0,
        q_b_per_s=q_b_per_s,
        r_o_m2=0.25,
        h0_m=0.0,
        form="moving",
        nis_gate=25.0,
    )


def synthetic(
    q_b_per_s: float, delay_s: float = 0.0, seed: int = 0, duration_s: float = 3600.0
) -> TuneData:
    """A flight with known noise: a 5 Hz baro, 1 Hz white-noise GPS delayed by delay_s."""
    rng = np.random.default_rng(seed)
    row_t = np.arange(0.0, duration_s, 0.2)

    def height(t: np.ndarray) -> np.ndarray:
        # Slow climbs and descents, and a fast +-30 m wave (a 60 s period: thermalling),
        # which is what makes the delay visible beside the bias drift.
        slow = 800.0 + 400.0 * np.sin(2 * np.pi * t / 900.0) + 100.0 * np.sin(t / 77.0)
        return slow + 30.0 * np.sin(2 * np.pi * t / 60.0)

    b = 12.0 + np.cumsum(rng.normal(0.0, math.sqrt(q_b_per_s * 0.2), row_t.size))
    baro = 1.01 * height(row_t) + b + rng.normal(0.0, 0.5, row_t.size)
    fix_t = np.arange(1.0, duration_s - 1.0, 1.0)
    gps = height(fix_t - delay_s) + rng.normal(0.0, 2.0, fix_t.size)
    return TuneData(row_t, baro, fix_t, gps, np.full(fix_t.size, 4.0), np.zeros(fix_t.size))


def test_compass_search_finds_an_interior_minimum_and_flags_a_bound() -> None:
    target = np.array([0.3, 0.71])
    found = compass_search(lambda u: float(np.sum((u - target) ** 2)), np.array([0.5, 0.5]),
                           max_evals=200, min_step=1e-3)  # fmt: skip
    assert np.allclose(found.x, target, atol=2e-3)
    assert found.at_bound == (False, False)
    edge = compass_search(lambda u: float(u[0]), np.array([0.5]), max_evals=200)
    assert edge.x[0] == 0.0
    assert edge.at_bound == (True,)
    assert edge.evaluations <= 200


def test_compass_search_keeps_to_its_budget() -> None:
    calls = []
    compass_search(lambda u: calls.append(1) or float(np.sum(u)), np.full(4, 0.5), max_evals=7)
    assert len(calls) == 7


def test_theta_unit_coordinates_round_trip_in_log_space() -> None:
    names = ("q_b_scale", "gps_share", "gps_delay_s")
    theta = Theta(q_b_scale=0.1, gps_share=0.25, gps_delay_s=0.5)
    u = theta.to_unit(names)
    assert u[0] == pytest.approx(0.25)  # 0.1 is a quarter of [1e-2, 1e2] in log space
    back = Theta().with_unit(names, u)
    assert back.q_b_scale == pytest.approx(0.1)
    assert back.gps_share == pytest.approx(0.25)
    assert back.gps_delay_s == pytest.approx(0.5)


def test_apply_theta_scales_both_parts_of_the_intensities() -> None:
    p = dataclasses.replace(_params(), q_b_per_m=1e-3, q_a_per_m=2e-9)
    q = apply_theta(p, Theta(q_b_scale=4.0, q_a_scale=0.5, gps_tau_s=30.0, gps_share=0.2))
    assert (q.q_b_per_s, q.q_b_per_m) == pytest.approx((4 * Q_B_DEFAULT, 4e-3))
    assert (q.q_a_per_s, q.q_a_per_m) == pytest.approx((1.25e-9, 1e-9))
    assert (q.gps_tau_s, q.gps_share) == (30.0, 0.2)


def test_gated_fixes_count_in_the_likelihood() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    series = data.series(Theta(gps_share=0.0))
    z_ref = series.z_ref_m.copy()
    z_ref[300] += 200.0  # one wild fix: gated, but it must still cost likelihood
    clean = series.inputs()
    wild = FixInputs(clean.z_baro_m, z_ref, clean.r_ref_m2, clean.dt_s, clean.dl_m)
    assert log_likelihood(_params(), wild) < log_likelihood(_params(), clean) - 100.0


@pytest.mark.parametrize("scale_true", [0.25, 4.0])
def test_ml_recovers_q_b_within_a_factor_of_two(scale_true: float) -> None:
    data = synthetic(Q_B_DEFAULT * scale_true, seed=1)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_fixes=1200, max_evals=25)  # fmt: skip
    assert scale_true / 2 <= out.theta.q_b_scale <= scale_true * 2
    assert out.loglik > out.loglik_default
    assert not out.warnings


def test_delay_start_and_fit_recover_the_gps_delay() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=0.6, seed=2, duration_s=1800.0)
    assert delay_start(data) == pytest.approx(0.6, abs=0.15)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("gps_delay_s",),
               max_fixes=2000, max_evals=25)  # fmt: skip
    assert out.theta.gps_delay_s == pytest.approx(0.6, abs=0.1)
    assert abs(out.delay_start_s - 0.6) <= 0.15


def test_a_fit_into_a_bound_is_warned_about() -> None:
    # Baro bias frozen, GPS noise tiny: q_b wants to go to 0, beyond the lower bound.
    data = synthetic(1e-9, seed=3, duration_s=900.0)
    data = dataclasses.replace(data, fix_var_m2=np.full(data.fix_t_s.size, 4.0))
    out = tune(_params(q_b_per_s=1.0), data, Theta(gps_share=0.0), method="ml",
               names=("q_b_scale",), max_evals=25)  # fmt: skip
    assert out.theta.q_b_scale == pytest.approx(0.01)
    assert any("q_b_scale ran into its lower bound" in w for w in out.warnings)


def test_cv_windows_fall_where_the_fixes_are() -> None:
    t = np.concatenate([np.arange(0.0, 1000.0), np.arange(3000.0, 4000.0)])  # a 2000 s gap
    windows = cv_windows(t, 4, 100.0)
    assert len(windows) == 4
    for lo, hi in windows:
        assert np.any((t >= lo) & (t < hi))
        assert hi - lo == pytest.approx(100.0)


def test_every_method_runs_and_reports_the_default() -> None:
    data = synthetic(Q_B_DEFAULT * 4, seed=4, duration_s=1800.0)
    for method in ("ml", "cv", "ml-cv"):
        out = tune(_params(), data, Theta(gps_share=0.0), method=method,
                   names=("q_b_scale", "gps_scale"), max_evals=8, cv_width_s=200.0)  # fmt: skip
        assert out.method == method
        assert out.default == Theta(gps_share=0.0)
        assert math.isfinite(out.loglik_default)
        assert out.evaluations >= 8
        doc = out.to_dict()
        assert doc["loglik_default"] == out.loglik_default
        if method != "ml":
            assert math.isfinite(out.cv_rms_default_m)
    with pytest.raises(ValueError, match="unknown tuning method"):
        tune(_params(), data, Theta(), method="grid")
