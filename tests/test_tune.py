"""Tuning (algorithm.md §9): the search, the delay start, and recovery of known noise levels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from zsb_replay.filter import FixInputs, ZsbParams
from zsb_replay.filter.outage import FixSeries
from zsb_replay.filter.tune import (
    Theta,
    TuneData,
    TuneResult,
    apply_theta,
    compass_search,
    cv_rms,
    cv_rms_folds,
    cv_windows,
    delay_resolvable,
    delay_start,
    fit_moments,
    log_likelihood,
    moment_theta,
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


def test_cv_folds_interleave_and_one_fold_is_the_plain_windows() -> None:
    t = np.arange(0.0, 7000.0, 1.0)
    assert cv_windows(t, 6, 300.0, 0, 1) == cv_windows(t, 6, 300.0)
    f0, f1 = cv_windows(t, 6, 300.0, 0, 2), cv_windows(t, 6, 300.0, 1, 2)
    centres = sorted([(lo + hi) / 2 for lo, hi in f0 + f1])
    # Twelve distinct centres, alternating between the folds, half a spacing apart.
    assert np.allclose(np.diff(centres), 500.0, atol=2.0)
    assert [(lo + hi) / 2 for lo, hi in f0] == pytest.approx(centres[0::2], abs=1.0)
    # ... placed symmetrically about the one-fold centres (a quarter spacing either side).
    single = [(lo + hi) / 2 for lo, hi in cv_windows(t, 6, 300.0)]
    both = [((a0 + a1) / 2 + (b0 + b1) / 2) / 2 for (a0, a1), (b0, b1) in zip(f0, f1, strict=True)]
    assert both == pytest.approx(single, abs=1.0)
    data = synthetic(Q_B_DEFAULT, seed=5, duration_s=1800.0)
    series = data.series(Theta(gps_share=0.0))
    one = cv_rms(_params(), series, f0[:2])
    assert cv_rms_folds(_params(), series, [f0[:2]]) == one
    pooled = cv_rms_folds(_params(), series, [f0[:2], f1[:2]])
    assert pooled != one and math.isfinite(pooled)


def test_the_delay_is_resolvable_only_on_a_fast_baro() -> None:
    assert delay_resolvable(np.arange(0.0, 100.0, 0.2))
    assert delay_resolvable(np.arange(0.0, 100.0, 0.5))
    assert not delay_resolvable(np.arange(0.0, 100.0, 1.0))  # 1 Hz IGC records
    assert not delay_resolvable(np.arange(0.0, 100.0, 4.0))
    assert not delay_resolvable(np.array([0.0]))


def _moment_flight(
    white_m2: float, corr_m2: float, tau_s: float, drift_m2_s: float, seed: int
) -> FixSeries:
    """GPS - baro = constant-a term + white + Gauss-Markov + random walk, 1 Hz, 3 h."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 10800.0, 1.0)
    height = 900.0 + 500.0 * np.sin(2 * np.pi * t / 2400.0)
    phi = math.exp(-1.0 / tau_s)
    u = rng.normal(0.0, math.sqrt(corr_m2 * (1 - phi * phi)), t.size)
    gm = np.zeros(t.size)
    gm[0] = rng.normal(0.0, math.sqrt(corr_m2))
    for k in range(1, t.size):
        gm[k] = phi * gm[k - 1] + u[k]
    walk = np.cumsum(rng.normal(0.0, math.sqrt(drift_m2_s), t.size))
    baro = 1.01 * height + 20.0 + walk
    gps = height + gm + rng.normal(0.0, math.sqrt(white_m2), t.size)
    return FixSeries(t, baro, gps, np.full(t.size, 6.25), np.full(t.size, 20.0))


def _structure_model(white: float, corr: float, tau: float, drift: float, lag: float) -> float:
    return 2 * white + 2 * corr * (1 - math.exp(-lag / tau)) + drift * lag


@pytest.mark.parametrize(
    ("white", "corr", "tau", "drift"), [(1.0, 6.0, 60.0, 0.005), (3.0, 0.0, 60.0, 0.01)]
)
def test_moments_recover_the_gps_error_and_drift(
    white: float, corr: float, tau: float, drift: float
) -> None:
    flights = [_moment_flight(white, corr, tau, drift, seed=s) for s in range(3)]
    fits = [fit_moments(f, h0_m=0.0) for f in flights]
    for m in fits:
        assert m is not None
        assert m.lag_s.size == m.structure_m2.size >= 6
        assert m.white_m2 == pytest.approx(white, rel=0.15)
        # What bridging an outage depends on, the growth of GPS - baro over outage-long
        # lags, is recovered; how one record splits a slow wander between the correlated
        # part and the drift is not (fit_moments' docstring), so that is not asserted.
        for lag in (60.0, 300.0, 900.0):
            fitted = _structure_model(m.white_m2, m.correlated_m2, m.tau_s, m.drift_m2_per_s, lag)
            assert fitted == pytest.approx(_structure_model(white, corr, tau, drift, lag), rel=0.35)
    if corr > 0:  # a clear Gauss-Markov part: its variance and time constant
        assert float(np.median([m.correlated_m2 for m in fits])) == pytest.approx(corr, rel=0.3)  # type: ignore[union-attr]
        assert tau / 1.5 <= float(np.median([m.tau_s for m in fits])) <= tau * 1.5  # type: ignore[union-attr]


def test_moment_theta_maps_the_fit_onto_the_scales() -> None:
    series = _moment_flight(1.0, 6.0, 60.0, 0.005, seed=7)
    m = fit_moments(series, h0_m=0.0)
    assert m is not None
    params = dataclasses.replace(_params(), q_b_per_m=6.4e-4, q_a_per_m=1e-9)
    theta = moment_theta(params, series, Theta(gps_share=0.0, gps_delay_s=0.3), m)
    total = m.white_m2 + m.correlated_m2
    assert theta.gps_scale == pytest.approx(total / 6.25)
    assert theta.gps_share == pytest.approx(m.correlated_m2 / total)
    assert theta.gps_tau_s == pytest.approx(m.tau_s)
    assert theta.gps_delay_s == 0.3  # the delay is not the moments' business
    # k0: the configured variance growth per second of b + a (z - h0) at the mean speed.
    speed = float(np.sum(series.dl_m)) / float(series.t_s[-1] - series.t_s[0])
    k0 = (params.q_b_per_s + params.q_b_per_m * speed) + (
        params.q_a_per_s + params.q_a_per_m * speed
    ) * float(np.mean(series.z_baro_m**2))
    assert theta.q_b_scale == pytest.approx(m.drift_m2_per_s / k0)
    assert theta.q_a_scale == theta.q_b_scale
    assert fit_moments(FixSeries(*(np.zeros(10) for _ in range(5))), 0.0) is None


def test_moments_pair_fixes_only_at_their_lag_across_a_gap() -> None:
    # Two 1000 s blocks 4000 s apart: lags above 1000 s only have pairs across the gap, whose
    # real lag (4000 s or more) is far from the lag asked for; they must not be used.
    rng = np.random.default_rng(10)
    t = np.concatenate([np.arange(0.0, 1000.0), np.arange(5000.0, 6000.0)])
    baro = 500.0 + rng.normal(0.0, 1.0, t.size)
    gps = baro + np.where(t < 3000.0, 0.0, 40.0) + rng.normal(0.0, 1.0, t.size)
    m = fit_moments(FixSeries(t, baro, gps, np.ones(t.size), np.zeros(t.size)), 0.0)
    assert m is not None
    assert float(m.lag_s.max()) < 1000.0
    assert float(m.structure_m2.max()) < 10.0  # the 40 m step between the blocks is not seen


def test_ml_cv_offers_the_moments_candidate() -> None:
    data = synthetic(Q_B_DEFAULT, seed=8, duration_s=1800.0)
    names = ("q_b_scale", "gps_scale")
    start = Theta(gps_share=0.0)
    on = tune(_params(), data, start, names=names, max_evals=6, cv_width_s=200.0, cv_folds=2)
    off = tune(_params(), data, start, names=names, max_evals=6, cv_width_s=200.0,
               moments_candidate=False)  # fmt: skip
    names_on = [c["name"] for c in on.candidates]
    assert names_on == ["default", "midpoint", "ml", "moments"]
    assert [c["name"] for c in off.candidates] == ["default", "midpoint", "ml"]
    mom = next(c for c in on.candidates if c["name"] == "moments")["theta"]
    # Only the named components move: tau and the share stay the default's.
    assert mom["gps_tau_s"] == Theta(gps_share=0.0).gps_tau_s and mom["gps_share"] == 0.0
    assert on.evaluations > off.evaluations


def test_tune_flight_starts_from_white_gps_and_measures_the_delay_on_any_baro(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The likelihood searches the delay only on a fast baro; on a 1 Hz one the delay the
    vertical rates show is given to every candidate (it bridges the internal outages
    better), and with ``fit_delay = false`` neither happens."""
    from zsb_replay.config import load_config
    from zsb_replay.pipeline import tune_flight

    config = load_config(None, {"tune.max_evals": 8})
    assert config.measurement.gps_correlated_share == "auto"
    fast = synthetic(Q_B_DEFAULT, delay_s=0.6, seed=9, duration_s=1800.0)  # 5 Hz baro
    slow = dataclasses.replace(fast, row_t_s=fast.row_t_s[::5], row_baro_m=fast.row_baro_m[::5])
    caplog.set_level("INFO", logger="zsb_replay")
    on_fast = tune_flight(_params(), fast, config)
    assert "does not fit the GPS delay" not in caplog.text
    on_slow = tune_flight(_params(), slow, config)
    assert "likelihood does not fit the GPS delay: the baro's median sample interval (1 s)" in (
        caplog.text
    )
    assert "the vertical rates show a GPS delay of 0.6" in caplog.text
    for out in (on_fast, on_slow):
        assert out.default.gps_share == 0.0  # "auto": a correlated share must win the CV
        assert out.delay_start_s == pytest.approx(0.6, abs=0.15)
        assert out.delay_applied and out.default.gps_delay_s == out.delay_start_s
        assert out.cv_rms_default_m < 0.95 * out.cv_rms_configured_delay_m
    # Only the fast baro's likelihood search moves the delay off the measured one.
    assert {c["theta"]["gps_delay_s"] for c in on_slow.candidates} == {on_slow.delay_start_s}
    assert on_slow.theta.gps_delay_s == on_slow.delay_start_s
    off = tune_flight(_params(), slow, load_config(None, {"tune.fit_delay": False}))
    assert off.delay_start_s == 0.0 and not off.delay_applied
    assert math.isnan(off.delay_stderr_s) and math.isnan(off.cv_rms_configured_delay_m)
    assert all(c["theta"]["gps_delay_s"] == 0.0 for c in off.candidates)


@pytest.mark.parametrize(("gain", "applied"), [(0.10, True), (0.05, False), (0.03, False)])
def test_a_measured_delay_must_bridge_the_internal_outages_better(
    monkeypatch: pytest.MonkeyPatch, gain: float, applied: bool
) -> None:
    """A significant delay that bridges less than cv_margin (5 %) better than the
    configured one is a correlation with the vertical rate, not a latency: not applied."""
    import zsb_replay.filter.tune as tune_module

    data = synthetic(Q_B_DEFAULT, delay_s=0.8, seed=3, duration_s=1800.0)
    unshifted = data.decimated(1200).series(Theta()).z_baro_m  # what tuning runs on

    def fake_cv(params: ZsbParams, series: FixSeries, folds: object, kernel: str) -> float:
        return 1.0 - gain if not np.allclose(series.z_baro_m, unshifted) else 1.0

    monkeypatch.setattr(tune_module, "cv_rms_folds", fake_cv)
    out = tune(_params(), data, Theta(gps_share=0.0), names=("q_b_scale",), max_evals=4,
               cv_width_s=200.0, moments_candidate=False, measure_delay=True)  # fmt: skip
    assert out.delay_start_s == pytest.approx(0.8, abs=0.1)
    assert out.delay_stderr_s < 0.1 and out.delay_applied is applied
    assert out.cv_rms_configured_delay_m == 1.0
    delay = out.delay_start_s if applied else 0.0
    assert out.default.gps_delay_s == delay and out.theta.gps_delay_s == delay
    assert {c["theta"]["gps_delay_s"] for c in out.candidates} == {delay}
    assert out.to_dict()["delay_applied"] is applied
    # The likelihood alone has no outages to ask: a significant delay is applied.
    ml = tune(_params(), data, Theta(gps_share=0.0), names=("q_b_scale",), max_evals=4,
              method="ml", measure_delay=True)  # fmt: skip
    assert ml.delay_applied and ml.default.gps_delay_s == ml.delay_start_s
    assert math.isnan(ml.cv_rms_configured_delay_m)


@pytest.mark.parametrize(("var_factor", "chosen"), [(1.0, "default"), (16.0, "ml")])
def test_ml_cv_drops_the_margin_only_for_a_default_that_does_not_fit(
    monkeypatch: pytest.MonkeyPatch, var_factor: float, chosen: str
) -> None:
    """Candidates up to 4 % better than the default: inside the 5 % margin. A default whose
    NIS mean is inside the band keeps it; one 16x too noisy (NIS ~0.06) loses it."""
    import zsb_replay.filter.tune as tune_module

    base = synthetic(Q_B_DEFAULT * 4, seed=5, duration_s=1800.0)
    data = dataclasses.replace(base, fix_var_m2=base.fix_var_m2 * var_factor)
    default = Theta(gps_share=0.0)

    def fake_cv(params: ZsbParams, series: FixSeries, folds: object, kernel: str) -> float:
        # The default scores 1; every candidate that moved is 0.5-4.5 % better, the more
        # the further its GPS scale is from the logged R (the ML fit's x1/16 of a 16x R
        # wins): always inside the 5 % margin.
        scale = float(series.r_ref_m2[0]) / float(data.fix_var_m2[0])
        if math.isclose(params.q_b_per_s, Q_B_DEFAULT) and math.isclose(scale, 1.0):
            return 1.0
        return 0.995 - 0.01 * min(abs(math.log2(scale)), 4.0)

    monkeypatch.setattr(tune_module, "cv_rms_folds", fake_cv)
    out = tune(_params(), data, default, names=("q_b_scale", "gps_scale"), max_evals=10,
               cv_width_s=200.0, moments_candidate=False)  # fmt: skip
    nis = out.nis_mean_default
    assert (0.5 <= nis <= 2.0) if var_factor == 1.0 else nis < 0.2
    assert out.to_dict()["nis_mean_default"] == nis
    assert out.choice == chosen
    if chosen == "ml":
        assert out.theta.gps_scale < 0.25  # the fit found the logged variance too large


def test_the_consistency_advice_does_not_send_a_tuned_replay_back_to_tuning() -> None:
    from zsb_replay.filter.zsb import NIS_TUNE_ADVICE, nis_consistency_warning
    from zsb_replay.pipeline import after_tuning

    high = nis_consistency_warning(np.full(60, 5.0), None)
    assert high is not None and high.endswith(NIS_TUNE_ADVICE)
    other = "3 of 60 fix(es) failed the innovation gate"
    tuned = TuneResult("ml-cv", Theta(), Theta(), -1.0, -2.0, choice="moments")
    out = after_tuning((other, high), tuned)
    assert out[0] == other
    assert "--tune" not in out[1] and out[1].startswith(high[: -len(NIS_TUNE_ADVICE)])
    assert "tuning ran (ml-cv, chose moments)" in out[1]


@pytest.mark.parametrize("share", [0.95, 0.7])
def test_a_chosen_structure_function_fit_on_a_bound_is_warned_about(
    monkeypatch: pytest.MonkeyPatch, share: float
) -> None:
    """The moments theta is clipped to the box: clipped and chosen, it is warned about."""
    import zsb_replay.filter.tune as tune_module

    data = synthetic(Q_B_DEFAULT, seed=6, duration_s=1800.0)
    fitted = Theta(q_b_scale=0.5, q_a_scale=0.5, gps_scale=2.0, gps_tau_s=40.0,
                   gps_share=share)  # fmt: skip

    def fake_moments(*args: object) -> Theta:
        return fitted

    def fake_cv(params: ZsbParams, series: FixSeries, folds: object, kernel: str) -> float:
        return 0.5 if math.isclose(params.gps_share, share) else 1.0  # the moments theta wins

    monkeypatch.setattr(tune_module, "_moment_candidate", fake_moments)
    monkeypatch.setattr(tune_module, "cv_rms_folds", fake_cv)
    out = tune(_params(), data, Theta(gps_share=0.0), max_evals=6, cv_width_s=200.0,
               names=("q_b_scale", "q_a_scale", "gps_scale", "gps_tau_s", "gps_share"))  # fmt: skip
    assert out.choice == "moments"
    bound = [w for w in out.warnings if "ran into" in w]
    if share == 0.95:
        assert bound == [
            "tuning: the structure-function fit's gps_share ran into its upper bound 0.95; the "
            "flight may need a value outside the range (set it in the config and tune the rest)"
        ]
    else:
        assert bound == []


def test_bound_warnings_leave_out_a_white_share_and_its_tau() -> None:
    from zsb_replay.filter.tune import _bound_warnings

    names = ("q_a_scale", "gps_tau_s", "gps_share")
    white = Theta(q_a_scale=1.0, gps_tau_s=5.0, gps_share=0.0)  # share 0: a value, not a limit
    assert _bound_warnings("ML", names, white) == []
    edges = Theta(q_a_scale=1000.0, gps_tau_s=5.0, gps_share=0.5)
    found = _bound_warnings("ML", names, edges)
    assert [w.split(";")[0] for w in found] == [
        "tuning: the ML q_a_scale ran into its upper bound 1000",
        "tuning: the ML gps_tau_s ran into its lower bound 5",
    ]
    assert _bound_warnings("ML", ("gps_tau_s",), Theta(gps_tau_s=1800.0, gps_share=0.3)) == [
        "tuning: the ML gps_tau_s ran into its upper bound 1800; the flight may need a value "
        "outside the range (set it in the config and tune the rest)"
    ]
