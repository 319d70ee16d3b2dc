"""The parts of tuning (``zsb_replay.filter.tune``, algorithm.md §9) held to what they say.

``test_tune.py`` checks what tuning finds on simulated flights; here each rule is checked on
its own: the cross-validation score's definition, the delay's start value, the moments'
theta, the ``ml-cv`` choice (with the filter runs replaced by given scores), the filter-run
count and the kernel handed down, and the result's JSON.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import warnings
from typing import Any

import numpy as np
import pytest
from test_tune import Q_B_DEFAULT, _params, synthetic

from zsb_replay.config import Config
from zsb_replay.filter import outage
from zsb_replay.filter import tune as tune_mod
from zsb_replay.filter.outage import FixSeries, bridge_heights, window_mask
from zsb_replay.filter.tune import (
    DelayEstimate,
    Moments,
    Theta,
    TuneResult,
    compass_search,
    cv_rms,
    cv_rms_folds,
    cv_windows,
    delay_estimate,
    delay_resolvable,
    delay_start,
    fit_moments,
    log_likelihood,
    moment_theta,
    tune,
)

# --- the cross-validation score -------------------------------------------------------


def _fixes(n: int = 400) -> FixSeries:
    data = synthetic(Q_B_DEFAULT, duration_s=float(n + 2))
    return data.series(Theta(gps_share=0.0))


def test_the_cv_score_is_the_rms_of_the_smoothed_bridge_against_the_withheld_gps() -> None:
    s = _fixes()
    windows = [(100.0, 160.0), (250.0, 300.0)]
    held = window_mask(s.t_s, windows)
    h, _ = bridge_heights(_params(), s, ~held, ("smooth",), kernel="numpy")["smooth"]
    expected = math.sqrt(float(np.mean((h[held] - s.z_ref_m[held]) ** 2)))
    assert cv_rms(_params(), s, windows, kernel="numpy") == pytest.approx(expected, rel=1e-12)
    # Folds pool their withheld fixes; a fold that withholds nothing, or everything, is
    # left out (it has nothing to score, or nothing to run on).
    every = [(-1.0, 1e9)]
    folds = [[(-10.0, -5.0)], windows, every]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cv_rms_folds(_params(), s, folds, kernel="numpy") == pytest.approx(
            expected, rel=1e-12
        )
        assert math.isnan(cv_rms_folds(_params(), s, [[(-10.0, -5.0)], every], kernel="numpy"))
        assert math.isnan(cv_rms_folds(_params(), s, [], kernel="numpy"))


# --- the delay ------------------------------------------------------------------------


def test_the_delay_is_fitted_from_two_baro_samples_at_a_short_interval() -> None:
    assert delay_resolvable(np.array([0.0, 0.2]))
    assert not delay_resolvable(np.array([0.0]))
    assert not delay_resolvable(np.array([0.0, 4.0]))


@pytest.mark.parametrize("delay_s", [0.5, 1.2])
def test_the_delay_start_recovers_a_known_delay(delay_s: float) -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=delay_s, duration_s=1200.0)
    assert delay_start(data) == pytest.approx(delay_s, abs=0.1)


def test_the_delay_start_is_clipped_to_its_range() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=2.6, duration_s=1200.0)
    assert delay_start(data) == 2.0
    assert delay_start(data, hi_s=3.0) == pytest.approx(2.6, abs=0.15)


def test_a_level_flight_or_few_fixes_keep_the_aligned_delay() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=0.8, duration_s=1200.0)
    level = dataclasses.replace(
        data,
        row_baro_m=np.full(data.row_t_s.size, 500.0) + 0.05 * np.sin(data.row_t_s / 10.0),
        base_delay_s=0.3,
    )
    assert delay_start(level) == 0.3
    few = dataclasses.replace(data.decimated(19), base_delay_s=0.3)
    assert few.fix_t_s.size == 19 and delay_start(few) == 0.3
    twenty = data.decimated(20)
    assert twenty.fix_t_s.size == 20 and delay_start(twenty) != twenty.base_delay_s


# --- the structure-function fit's theta -----------------------------------------------


def _moments(white: float = 2.0, correlated: float = 6.0, drift: float = 0.01) -> Moments:
    return Moments(white, correlated, 70.0, drift, np.zeros(0), np.zeros(0))


def _flat(t: np.ndarray, r_ref: float = 4.0, z: float = 800.0) -> FixSeries:
    return FixSeries(t, np.full(t.size, z), np.full(t.size, z), np.full(t.size, r_ref),
                     np.full(t.size, 20.0))  # fmt: skip


def test_the_moments_theta_from_the_fit() -> None:
    p = dataclasses.replace(_params(), q_b_per_m=1e-4, q_a_per_m=1e-10, h0_m=100.0)
    t = np.arange(0.0, 1000.0)
    theta = moment_theta(p, _flat(t), Theta(), _moments())
    speed, height2 = 20.0 * 1000 / 999.0, 700.0**2  # dl summed over the span; z - h0
    k0 = p.q_b_per_s + p.q_b_per_m * speed + (p.q_a_per_s + p.q_a_per_m * speed) * height2
    assert theta.q_b_scale == pytest.approx(0.01 / k0, rel=1e-12)
    assert theta.q_a_scale == theta.q_b_scale
    assert theta.gps_scale == pytest.approx(8.0 / 4.0, rel=1e-12)
    assert theta.gps_share == pytest.approx(0.75, rel=1e-12)
    assert theta.gps_tau_s == 70.0
    # The time origin and the datum do not matter: the same flight later, or higher with
    # its h0.
    later = moment_theta(p, _flat(t + 5e4), Theta(), _moments())
    assert later == theta
    raised = moment_theta(dataclasses.replace(p, h0_m=1100.0), _flat(t, z=1800.0), Theta(),
                          _moments())  # fmt: skip
    assert raised.q_b_scale == pytest.approx(theta.q_b_scale, rel=1e-12)


def test_the_moments_theta_where_a_ratio_has_no_denominator() -> None:
    p = dataclasses.replace(_params(), q_b_per_m=1e-4)  # speed matters through q_b_per_m
    one = np.array([10.0])  # one fix: no span, speed 0
    theta = moment_theta(p, _flat(one), Theta(), _moments())
    assert theta.q_b_scale == pytest.approx(0.01 / (p.q_b_per_s + p.q_a_per_s * 800.0**2))
    half = np.array([10.0, 10.5])  # a span under a second: a speed like any other
    theta = moment_theta(p, _flat(half), Theta(), _moments())
    speed = 40.0 / 0.5
    k0 = p.q_b_per_s + p.q_b_per_m * speed + p.q_a_per_s * 800.0**2
    assert theta.q_b_scale == pytest.approx(0.01 / k0, rel=1e-12)
    still = dataclasses.replace(_params(), q_b_per_s=0.0, q_a_per_s=0.0)  # k0 = 0
    theta = moment_theta(still, _flat(np.arange(100.0)), Theta(), _moments())
    assert (theta.q_b_scale, theta.q_a_scale) == (1.0, 1.0)
    no_gps_error = moment_theta(_params(), _flat(np.arange(100.0)), Theta(), _moments(0.0, 0.0))
    assert (no_gps_error.gps_scale, no_gps_error.gps_share) == (1.0, 0.0)
    no_r_ref = moment_theta(_params(), _flat(np.arange(100.0), r_ref=0.0), Theta(), _moments())
    assert no_r_ref.gps_scale == 1.0
    # Small but positive variances are ratios like any other.
    small = moment_theta(_params(), _flat(np.arange(100.0), r_ref=0.25), Theta(),
                         _moments(0.2, 0.3))  # fmt: skip
    assert small.gps_scale == pytest.approx(2.0, rel=1e-12)
    assert small.gps_share == pytest.approx(0.6, rel=1e-12)


# --- tune(): what it runs and records --------------------------------------------------


def test_tune_refuses_an_unknown_component_by_name() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    with pytest.raises(ValueError, match=re.escape("unknown theta component(s) ['q_c_scale']")):
        tune(_params(), data, Theta(), names=("q_b_scale", "q_c_scale"))


def _count_runs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    kernels: list[str] = []
    for module in (tune_mod, outage):
        real = module.run_zsb_filter

        def run(params: Any, fixes: Any, kernel: str = "auto", _real: Any = real) -> Any:
            kernels.append(kernel)
            return _real(params, fixes, "numpy")

        monkeypatch.setattr(module, "run_zsb_filter", run)
    return kernels


@pytest.mark.parametrize("method", ["ml", "cv", "ml-cv"])
def test_tune_counts_its_filter_runs_and_hands_down_its_kernel(
    monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=1800.0)
    kernels = _count_runs(monkeypatch)
    out = tune(_params(), data, Theta(gps_share=0.0), method=method, names=("q_b_scale",),
               max_evals=4, cv_width_s=200.0, cv_folds=2, kernel="given")  # fmt: skip
    assert out.evaluations == len(kernels) and set(kernels) == {"given"}
    budget = {  # the default, then each search within its 4 runs (x 2 folds for the CV)
        "ml": 1 + 4,
        "cv": 1 + 2 + 4 * 2 + 1,  # + the chosen theta's likelihood
        "ml-cv": 1 + 4 + 4 * 2 + 2,  # + the 4 candidates' CV, 2 likelihoods
    }[method]
    assert len(kernels) <= budget
    assert out.n_fixes == data.decimated(1200).fix_t_s.size


def test_tune_decimates_and_records_how_many_fixes_it_used() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=1800.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_fixes=500, max_evals=2)  # fmt: skip
    assert out.n_fixes == data.decimated(500).fix_t_s.size < data.fix_t_s.size


def test_the_ml_fit_starts_from_the_delay_start_and_reports_its_own_likelihood() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=0.8, duration_s=1200.0)
    small = data.decimated(1200)
    d0 = delay_start(small)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("gps_delay_s",),
               max_evals=1)  # fmt: skip
    # The delay is significant, so the default takes it; the search starts there too.
    assert out.delay_start_s == d0 and out.delay_applied and out.default.gps_delay_s == d0
    assert out.theta.gps_delay_s == pytest.approx(d0, abs=1e-12)  # the start, not moved
    ll = log_likelihood(tune_mod.apply_theta(_params(), out.theta),
                        small.series(out.theta).inputs())  # fmt: skip
    configured = Theta(gps_share=0.0)
    ll_configured = log_likelihood(tune_mod.apply_theta(_params(), configured),
                                   small.series(configured).inputs())  # fmt: skip
    assert out.loglik == pytest.approx(ll, rel=1e-12) == out.loglik_default
    assert ll > ll_configured + 10.0


def test_an_ml_fit_no_better_than_the_default_keeps_the_default() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=1200.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_evals=1)  # fmt: skip
    assert (out.choice, out.theta, out.loglik) == ("default", out.default, out.loglik_default)


def test_an_ml_fit_on_a_bound_is_warned_about_by_name() -> None:
    # Baro bias frozen: q_b wants to go to 0, beyond the lower bound (as in test_tune.py).
    data = synthetic(1e-9, seed=3, duration_s=900.0)
    out = tune(_params(q_b_per_s=1.0), data, Theta(gps_share=0.0), method="ml",
               names=("q_b_scale",), max_evals=25)  # fmt: skip
    assert out.theta.q_b_scale == pytest.approx(0.01) and out.choice == "ml"
    assert out.warnings == [
        "tuning: the maximum-likelihood q_b_scale ran into its lower bound 0.01; the flight "
        "may need a value outside the range (set it in the config and tune the rest)"
    ]


def test_the_cv_windows_of_each_fold_are_those_of_cv_windows(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: list[list[list[tuple[float, float]]]] = []
    real = tune_mod.cv_rms_folds

    def spy(params: Any, series: Any, folds: Any, kernel: str = "auto") -> float:
        seen.append([list(f) for f in folds])
        return real(params, series, folds, kernel)

    monkeypatch.setattr(tune_mod, "cv_rms_folds", spy)
    data = synthetic(Q_B_DEFAULT, duration_s=1800.0)
    tune(_params(), data, Theta(gps_share=0.0), method="cv", names=("q_b_scale",), max_evals=2,
         cv_count=3, cv_width_s=150.0, cv_folds=2)  # fmt: skip
    t = data.decimated(1200).fix_t_s
    expected = [cv_windows(t, 3, 150.0, 0, 2), cv_windows(t, 3, 150.0, 1, 2)]
    assert seen and all(folds == expected for folds in seen)
    assert expected[0] != expected[1]


# --- the ml-cv choice, with given scores ----------------------------------------------


def _choose(monkeypatch: pytest.MonkeyPatch, scores: list[float], nis: float) -> TuneResult:
    """ml-cv with the candidates' CV scores (default, midpoint, ml, moments) given.

    The flight is the bound case of test_tune.py: its ML fit runs into q_b's lower bound, so
    the ML fit's warning shows whether it is kept (only when the ML fit is chosen).
    """
    queue = list(scores)
    monkeypatch.setattr(tune_mod, "cv_rms_folds", lambda *a, **k: queue.pop(0))
    real = tune_mod.likelihood_and_nis
    monkeypatch.setattr(tune_mod, "likelihood_and_nis", lambda *a, **k: (real(*a, **k)[0], nis))
    data = synthetic(1e-9, seed=3, duration_s=900.0)
    out = tune(_params(q_b_per_s=1.0), data, Theta(gps_share=0.0), method="ml-cv",
               names=("q_b_scale",), max_evals=25)  # fmt: skip
    assert not queue, "every candidate scored once"
    assert [c["name"] for c in out.candidates] == ["default", "midpoint", "ml", "moments"]
    assert [c["cv_rms_m"] for c in out.candidates] == scores
    assert out.cv_rms_default_m == scores[0]
    return out


@pytest.mark.parametrize(
    ("scores", "nis", "choice"),
    [
        ([10.0, 9.6, 9.7, 9.8], 1.0, "default"),  # none 5 % better
        ([10.0, 9.5, 9.7, 9.8], 1.0, "default"),  # exactly 5 % better is not better
        ([10.0, 9.4, 9.0, 9.5], 1.0, "ml"),  # the best of those 5 % better
        ([10.0, 9.4, 9.6, 9.0], 1.0, "moments"),
        ([10.0, 11.0, 9.8, 12.0], 1.0, "default"),  # the bar is the default's, not another's
        ([10.0, 9.6, 9.7, 9.8], 0.5, "default"),  # the NIS band's edges: the default fits
        ([10.0, 9.6, 9.7, 9.8], 2.0, "default"),
        ([10.0, 9.6, 9.7, 9.8], 3.0, "midpoint"),  # a default that does not fit: best wins
        ([10.0, 9.0, 9.5, 12.0], 3.0, "midpoint"),
        ([10.0, 11.0, 12.0, 13.0], 1.0, "default"),  # all worse
    ],
)
def test_ml_cv_takes_a_candidate_over_the_default_only_by_its_margin(
    monkeypatch: pytest.MonkeyPatch, scores: list[float], nis: float, choice: str
) -> None:
    out = _choose(monkeypatch, scores, nis)
    assert out.choice == choice
    best = ["default", "midpoint", "ml", "moments"].index(choice)
    assert out.cv_rms_m == scores[best]
    assert out.theta.to_dict() == out.candidates[best]["theta"]
    small = synthetic(1e-9, seed=3, duration_s=900.0).decimated(1200)
    ll = log_likelihood(tune_mod.apply_theta(_params(q_b_per_s=1.0), out.theta),
                        small.series(out.theta).inputs())  # fmt: skip
    assert out.loglik == pytest.approx(ll, rel=1e-9)  # the chosen theta's own likelihood
    if choice == "ml":
        assert any("maximum-likelihood q_b_scale ran into its lower bound" in w
                   for w in out.warnings)  # fmt: skip
    elif choice != "moments":
        assert out.warnings == []  # the ML fit's bound does not matter when not chosen


def test_the_cv_search_ignores_gains_under_half_a_percent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A nearly flat CV score: its best is 0.02 % below the default's, under the 0.5 % a
    # step must gain, so the search stays at the default.
    out = _cv_tuned(monkeypatch, lambda p: 10.0 + 0.05 * (_u_of(p) - 0.7) ** 2)
    assert out.choice == "default" and out.theta == out.default
    assert out.cv_rms_m == out.cv_rms_default_m


def test_the_cv_search_from_a_default_without_a_score_still_searches(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The default's CV score is NaN (no gain to ask for): any finite score beats it, and the
    # search goes on to the best.
    def score(p: Any, s: Any, f: Any, k: str = "auto") -> float:
        u = _u_of(p)
        return math.nan if abs(u - 0.5) < 1e-9 else 10.0 + 40.0 * (u - 0.7) ** 2

    monkeypatch.setattr(tune_mod, "cv_rms_folds", score)
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="cv", names=("q_b_scale",),
               max_evals=30)  # fmt: skip
    assert math.isnan(out.cv_rms_default_m) and out.choice == "cv"
    assert abs((math.log10(out.theta.q_b_scale) + 2.0) / 4.0 - 0.7) < 0.03


def test_a_cv_fit_on_a_bound_is_warned_about_and_scored_by_likelihood(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(
        tune_mod, "cv_rms_folds", lambda p, s, f, k="auto": 10.0 + 10.0 * (1.0 - _u_of(p))
    )
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="cv", names=("q_b_scale",),
               max_evals=30)  # fmt: skip
    assert out.choice == "cv" and out.theta.q_b_scale == pytest.approx(100.0)
    assert out.warnings == [
        "tuning: the cross-validated q_b_scale ran into its upper bound 100; the flight may "
        "need a value outside the range (set it in the config and tune the rest)"
    ]
    small = data.decimated(1200)
    ll = log_likelihood(tune_mod.apply_theta(_params(), out.theta),
                        small.series(out.theta).inputs())  # fmt: skip
    assert out.loglik == pytest.approx(ll, rel=1e-12)


# --- the result as JSON ---------------------------------------------------------------


def test_a_tuning_result_as_json_names_every_field_and_writes_nan_as_none() -> None:
    res = TuneResult("ml-cv", Theta(q_b_scale=2.0), Theta(), -10.0, -12.0, cv_rms_m=math.nan,
                     cv_rms_default_m=3.5, candidates=[{"name": "default"}], evaluations=7,
                     n_fixes=900, delay_start_s=0.25, delay_stderr_s=0.05,
                     delay_applied=True, cv_rms_configured_delay_m=math.nan,
                     speed_term_s2_per_m=0.002, speed_stderr_s2_per_m=math.nan,
                     speed_applied=False, cv_rms_without_speed_m=2.5, warnings=["w"],
                     choice="ml", nis_mean_default=math.nan)  # fmt: skip
    assert res.to_dict() == {
        "method": "ml-cv",
        "choice": "ml",
        "theta": Theta(q_b_scale=2.0).to_dict(),
        "default": Theta().to_dict(),
        "loglik": -10.0,
        "loglik_default": -12.0,
        "cv_rms_m": None,
        "cv_rms_default_m": 3.5,
        "candidates": [{"name": "default"}],
        "evaluations": 7,
        "n_fixes": 900,
        "delay_start_s": 0.25,
        "delay_stderr_s": 0.05,
        "delay_applied": True,
        "cv_rms_configured_delay_m": None,
        "speed_term_s2_per_m": 0.002,
        "speed_stderr_s2_per_m": None,
        "speed_applied": False,
        "cv_rms_without_speed_m": 2.5,
        "warnings": ["w"],
        "nis_mean_default": None,
    }
    assert tune_mod._clean(math.nan) is None and tune_mod._clean(1.5) == 1.5


def test_tunes_defaults_are_the_configs() -> None:
    # The replay hands every [tune] value down; a direct call of tune() gets the same.
    tc = Config().tune
    defaults = {k: p.default for k, p in inspect.signature(tune).parameters.items()}
    assert defaults["method"] == tc.method
    assert defaults["max_fixes"] == tc.max_fixes
    assert defaults["max_evals"] == tc.max_evals
    assert defaults["cv_count"] == tc.cv_windows
    assert defaults["cv_width_s"] == tc.cv_window_s
    assert defaults["cv_folds"] == tc.cv_folds
    assert defaults["cv_margin"] == tc.cv_margin
    assert defaults["moments_candidate"] == tc.moments


# --- the searches' stopping rules ------------------------------------------------------


def _u_of(params: Any) -> float:
    """q_b_scale of tuned params in unit coordinates ([0.01, 100] in log space)."""
    scale = params.q_b_per_s / _params().q_b_per_s
    return (math.log10(scale) + 2.0) / 4.0


def _cv_tuned(monkeypatch: pytest.MonkeyPatch, score: Any) -> TuneResult:
    """A CV tuning of q_b_scale whose CV score is ``score(params)``."""
    monkeypatch.setattr(tune_mod, "cv_rms_folds", lambda p, s, f, k="auto": score(p))
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    return tune(_params(), data, Theta(gps_share=0.0), method="cv", names=("q_b_scale",),
                max_evals=30)  # fmt: skip


def test_the_likelihood_search_moves_for_gains_above_a_tenth(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A log-likelihood peaked at u = 0.7: from 0.5 the steps of 0.125 and 0.0625 gain
    # 0.3-0.5, enough to move (the search stops for gains under 0.1), so it ends near 0.7.
    monkeypatch.setattr(
        tune_mod,
        "likelihood_and_nis",
        lambda p, f, k="auto": (-100.0 * (_u_of(p) - 0.7) ** 2, math.nan),
    )
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_evals=30)  # fmt: skip
    assert out.choice == "ml"
    assert abs((math.log10(out.theta.q_b_scale) + 2.0) / 4.0 - 0.7) < 0.02


def test_the_cv_search_moves_for_relative_gains_above_half_a_percent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A CV score of 10 m at its best (u = 0.7) and 11.6 m at the start: steps that gain more
    # than 0.5 % of the default's score (0.058 m) are taken.
    out = _cv_tuned(monkeypatch, lambda p: 10.0 + 40.0 * (_u_of(p) - 0.7) ** 2)
    assert out.cv_rms_default_m == pytest.approx(11.6, rel=1e-9)
    assert out.choice == "cv" and out.cv_rms_m < 10.01
    assert abs((math.log10(out.theta.q_b_scale) + 2.0) / 4.0 - 0.7) < 0.03


# --- the delay start, against its formula ----------------------------------------------


def _ref_high_pass(t: np.ndarray, x: np.ndarray, span_s: float = 300.0) -> np.ndarray:
    out = np.empty_like(x)
    for i, ti in enumerate(t):
        near = (t >= ti - span_s / 2) & (t <= ti + span_s / 2)
        out[i] = x[i] - float(np.mean(x[near]))
    return out


def _ref_delay_start(data: Any, lo_s: float = -3.0, hi_s: float = 2.0) -> float:
    """delay_start's docstring as plain code: two passes of d -= sum(y v) / sum(v^2)."""
    t, rows, baro_rows = data.fix_t_s, data.row_t_s, data.row_baro_m
    delay = data.base_delay_s
    for _ in range(2):
        at = np.minimum(np.maximum(t + (data.base_delay_s - delay), rows[0]), rows[-1])
        rate = 0.5 * (np.interp(at + 1.0, rows, baro_rows) - np.interp(at - 1.0, rows, baro_rows))
        v = _ref_high_pass(t, rate)
        y = _ref_high_pass(t, data.fix_gps_m - np.interp(at, rows, baro_rows))
        if math.sqrt(float(np.mean(v * v))) < 0.2:
            return float(data.base_delay_s)
        delay = min(max(delay - float(np.sum(y * v)) / float(np.sum(v * v)), lo_s), hi_s)
    return delay


@pytest.mark.parametrize(
    ("delay_s", "base_s"),
    [(0.9, 0.0), (0.4, 1.8), (-0.6, -0.9), (-0.9, 2.0), (1.9, -1.0), (-2.5, 0.0)],
)
def test_the_delay_start_is_its_formula(delay_s: float, base_s: float) -> None:
    # (1.9, -1.0): the second pass shifts the fixes before the baro rows' start; (-2.5, 0):
    # a lagging baro, past their end by 0.7 s (the clip to the rows matters).
    data = dataclasses.replace(
        synthetic(Q_B_DEFAULT, delay_s=delay_s, duration_s=600.0), base_delay_s=base_s
    )
    assert delay_start(data) == pytest.approx(_ref_delay_start(data), rel=1e-12, abs=1e-12)


def _ref_delay_estimate(data: Any) -> tuple[float, float, int]:
    """delay_estimate's docstring as plain code: per 300 s block with >= 5 fixes and a
    rate RMS >= 0.2 m/s, its own -sum(y v) / sum(v^2); the standard deviation of those
    over the square root of their number."""
    delay = _ref_delay_start(data)
    t, rows, baro_rows = data.fix_t_s, data.row_t_s, data.row_baro_m
    at = np.minimum(np.maximum(t + (data.base_delay_s - delay), rows[0]), rows[-1])
    rate = 0.5 * (np.interp(at + 1.0, rows, baro_rows) - np.interp(at - 1.0, rows, baro_rows))
    v = _ref_high_pass(t, rate)
    y = _ref_high_pass(t, data.fix_gps_m - np.interp(at, rows, baro_rows))
    own = []
    for k in range(int((t[-1] - t[0]) // 300.0) + 1):
        m = (t - t[0] >= 300.0 * k) & (t - t[0] < 300.0 * (k + 1))
        if m.sum() >= 5 and math.sqrt(float(np.mean(v[m] ** 2))) >= 0.2:
            own.append(-float(np.sum(y[m] * v[m])) / float(np.sum(v[m] ** 2)))
    if len(own) < 4:
        return delay, math.nan, len(own)
    return delay, float(np.std(own, ddof=1)) / math.sqrt(len(own)), len(own)


@pytest.mark.parametrize(("delay_s", "base_s"), [(0.8, 0.0), (-1.6, 0.0), (0.3, 0.5)])
def test_the_delay_estimate_and_its_standard_error_are_their_formula(
    delay_s: float, base_s: float
) -> None:
    data = dataclasses.replace(
        synthetic(Q_B_DEFAULT, delay_s=delay_s, duration_s=1800.0), base_delay_s=base_s
    )
    # 1.6 s behind: a logger that filters its baro; inside the range (lower bound -3 s).
    est = delay_estimate(data)
    ref = _ref_delay_start(data), *_ref_delay_estimate(data)[1:]
    assert (est.delay_s, est.stderr_s) == pytest.approx(ref[:2], rel=1e-9, abs=1e-12)
    assert est.blocks == ref[2] == 6 and est.base_s == base_s
    # The fixes were aligned with base_s: the measured delay is on top of it.
    assert est.delay_s == pytest.approx(delay_s + base_s, abs=0.1) and est.stderr_s < 0.05
    assert est.significant


def test_blocks_that_are_level_or_nearly_empty_give_no_standard_error() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=0.8, duration_s=1800.0)
    # Four fixes a block: none counts.
    sparse = data.decimated(24)
    est = delay_estimate(sparse)
    assert est.blocks == 0 and math.isnan(est.stderr_s) and not est.significant
    # Level after 750 s: three blocks move (the high-pass reaches 150 s past it).
    level = data.row_t_s > 750.0
    at_750 = float(data.row_baro_m[np.flatnonzero(level)[0]])  # no step: no rate there
    flat = dataclasses.replace(data, row_baro_m=np.where(level, at_750, data.row_baro_m))
    est = delay_estimate(flat)
    assert est.blocks == 3 and math.isnan(est.stderr_s) and not est.significant
    assert est.base_s == 0.0
    few = delay_estimate(data.decimated(19))
    assert (few.delay_s, few.blocks, few.base_s) == (0.0, 0, 0.0) and math.isnan(few.stderr_s)


@pytest.mark.parametrize(
    ("delay_s", "stderr_s", "blocks", "base_s", "significant"),
    [
        (0.5, 0.25, 4, 0.0, True),  # exactly 2 standard errors
        (0.49, 0.25, 4, 0.0, False),
        (0.5, 0.25, 3, 0.0, False),  # too few blocks
        (0.5, math.nan, 9, 0.0, False),
        (0.75, 0.125, 9, 0.5, True),  # 0.25 s from the configured delay: 2 errors
        (0.75, 0.125, 9, 0.51, False),
        (-0.5, 0.125, 9, 0.0, True),
    ],
)
def test_a_delay_is_significant_two_standard_errors_from_the_configured_one(
    delay_s: float, stderr_s: float, blocks: int, base_s: float, significant: bool
) -> None:
    assert DelayEstimate(delay_s, stderr_s, blocks, base_s).significant is significant


def test_blocks_of_five_fixes_count_and_the_range_is_the_callers() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=0.8, duration_s=1800.0)
    # Exactly 20 fixes, 5 in each of four 300 s blocks: the least that gives an error.
    keep = np.zeros(data.fix_t_s.size, dtype=bool)
    for k in range(4):
        keep[np.flatnonzero(data.fix_t_s >= 300.0 * k + 1.0)[:50:10]] = True
    twenty = data.decimated(20, keep)
    assert twenty.fix_t_s.size == 20
    est = delay_estimate(twenty)
    assert est.blocks == 4 and math.isfinite(est.stderr_s)
    assert est.stderr_s == pytest.approx(_ref_delay_estimate(twenty)[1], rel=1e-9)
    late = synthetic(Q_B_DEFAULT, delay_s=2.6, duration_s=1200.0)
    assert delay_estimate(late).delay_s == 2.0
    assert delay_estimate(late, hi_s=3.0).delay_s == pytest.approx(2.6, abs=0.15)


def test_the_likelihood_searches_from_the_measured_delay_even_when_it_is_not_applied() -> None:
    # 900 s: three 300 s blocks, no standard error, so the delay is not significant and the
    # default keeps the configured 0 s; the search still starts at the regression's value.
    data = synthetic(Q_B_DEFAULT, delay_s=0.8, duration_s=900.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("gps_delay_s",),
               max_evals=1)  # fmt: skip
    assert not out.delay_applied and out.default.gps_delay_s == 0.0
    assert out.delay_start_s == pytest.approx(0.8, abs=0.15)
    assert out.choice == "ml" and out.theta.gps_delay_s == out.delay_start_s


@pytest.mark.parametrize(("peak", "moves"), [(100.0, True), (0.5, False)])
def test_the_likelihood_search_stops_for_gains_under_a_tenth(
    monkeypatch: pytest.MonkeyPatch, peak: float, moves: bool
) -> None:
    # A log-likelihood peaked at u = 0.7, 0.01 * peak below its top at the start (u = 0.5):
    # at peak 100 a step gains up to 1, and the search moves; at peak 0.5 no step can gain
    # more than 0.005, under the 0.1 the search needs, so it stays at the default.
    monkeypatch.setattr(
        tune_mod,
        "likelihood_and_nis",
        lambda p, f, k="auto": (-peak * (_u_of(p) - 0.7) ** 2 / 0.04 * 0.01, math.nan),
    )
    data = synthetic(Q_B_DEFAULT, duration_s=600.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_evals=30)  # fmt: skip
    assert (out.choice == "ml") is moves


def test_no_measured_delay_warning_for_a_configured_or_a_searched_delay() -> None:
    # The configured delay on the bound, nothing measured: no warning of a measured delay.
    data = synthetic(Q_B_DEFAULT, duration_s=1800.0)
    out = tune(_params(), data, Theta(gps_share=0.0, gps_delay_s=2.0), method="ml",
               names=("q_b_scale",), max_evals=1)  # fmt: skip
    assert not out.delay_applied and out.warnings == []
    # A searched delay on its bound is the likelihood's to warn about, once.
    late = synthetic(Q_B_DEFAULT, delay_s=2.6, duration_s=1800.0)
    out = tune(_params(), late, Theta(gps_share=0.0), method="ml", names=("gps_delay_s",),
               max_evals=2)  # fmt: skip
    assert out.delay_applied and out.theta.gps_delay_s == 2.0
    assert [w.split(" ran into")[0] for w in out.warnings] == [
        "tuning: the maximum-likelihood gps_delay_s"
    ]


def test_a_measured_delay_on_its_bound_is_warned_about() -> None:
    data = synthetic(Q_B_DEFAULT, delay_s=-3.6, duration_s=1800.0)
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_evals=1, measure_delay=True)  # fmt: skip
    assert out.delay_applied and out.theta.gps_delay_s == -3.0
    assert out.warnings == [
        "tuning: the measured gps_delay_s ran into its lower bound -3; the flight may need "
        "a value outside the range (set it in the config and tune the rest)"
    ]
    inside = tune(_params(), synthetic(Q_B_DEFAULT, delay_s=-1.6, duration_s=1800.0),
                  Theta(gps_share=0.0), method="ml", names=("q_b_scale",), max_evals=1,
                  measure_delay=True)  # fmt: skip
    assert inside.delay_applied and inside.warnings == []


# --- the compass search, the CV windows and the bound warnings -------------------------


def _recorded(f: Any) -> tuple[Any, list[list[float]]]:
    seen: list[list[float]] = []

    def g(u: np.ndarray) -> float:
        seen.append([float(x) for x in u])
        return float(f(u))

    return g, seen


def test_the_compass_search_polls_each_coordinate_plus_then_minus_in_order() -> None:
    flat, seen = _recorded(lambda u: 1.0)
    found = compass_search(flat, np.array([0.5, 0.5, 0.5]), max_evals=7)
    assert seen == [
        [0.5, 0.5, 0.5],
        [0.625, 0.5, 0.5], [0.375, 0.5, 0.5],
        [0.5, 0.625, 0.5], [0.5, 0.375, 0.5],
        [0.5, 0.5, 0.625], [0.5, 0.5, 0.375],
    ]  # fmt: skip
    assert found.x.tolist() == [0.5, 0.5, 0.5]  # a flat objective: no move (not <=)


def test_the_compass_search_at_a_bound_polls_the_other_side_and_clips_its_start() -> None:
    f, seen = _recorded(lambda u: (u[0] - 0.2) ** 2)
    compass_search(f, np.array([1.5]), max_evals=2)
    assert seen == [[1.0], [0.875]]  # the start clipped to 1, the + poll skipped
    f, seen = _recorded(lambda u: 1.0)
    compass_search(f, np.array([0.95]), max_evals=2)
    assert seen == [[0.95], [1.0]]  # + step clipped to the box
    f, seen = _recorded(lambda u: 1.0)
    compass_search(f, np.array([-0.5]), max_evals=1)
    assert seen == [[0.0]]


def test_the_compass_search_budget_ends_a_poll_at_once() -> None:
    for budget in (2, 3):
        f, seen = _recorded(lambda u: 1.0)
        assert compass_search(f, np.full(3, 0.5), max_evals=budget).evaluations == budget
        assert len(seen) == budget


def test_the_compass_search_polls_at_the_smallest_step_too() -> None:
    # Steps 0.125, 0.0625, 0.03125 (= min_step): three polls of two trials after the start.
    f, seen = _recorded(lambda u: 1.0)
    compass_search(f, np.array([0.5]), step=0.125, min_step=0.03125, max_evals=100)
    assert len(seen) == 7


def test_the_compass_search_needs_a_gain_above_min_gain_and_leaves_nan() -> None:
    f = lambda u: 1.0 - 0.05 * u[0]  # noqa: E731  (0.00625 a step: under the 0.01 asked)
    assert compass_search(f, np.array([0.5]), min_gain=0.01, max_evals=20).x.tolist() == [0.5]
    nan_start = compass_search(
        lambda u: math.nan if u[0] > 0.55 else (u[0] - 0.3) ** 2, np.array([0.6]), max_evals=40
    )
    assert nan_start.x[0] <= 0.55 and math.isfinite(nan_start.value)


def test_the_compass_search_flags_either_bound() -> None:
    up = compass_search(lambda u: -float(u[0]), np.array([0.5]), max_evals=50)
    assert up.x.tolist() == [1.0] and up.at_bound == (True,)
    down = compass_search(lambda u: float(u[0]), np.array([0.5]), max_evals=50)
    assert down.x.tolist() == [0.0] and down.at_bound == (True,)


def test_theta_from_unit_coordinates_is_clipped_to_the_box() -> None:
    assert Theta().with_unit(("q_b_scale",), np.array([1.5])).q_b_scale == pytest.approx(100.0)
    assert Theta().with_unit(("q_b_scale",), np.array([-0.5])).q_b_scale == pytest.approx(0.01)


def test_cv_windows_by_hand() -> None:
    # 100 fixes at 1 s, 2 windows: centres at the fixes 1/3 and 2/3 of the way (33, 66), the
    # width shrunk to a third... of the centres' spacing 99 / 3 = 33 s over 1.5: 22 s.
    t = np.arange(0.0, 100.0)
    assert cv_windows(t, 2, 1000.0) == [(22.0, 44.0), (55.0, 77.0)]
    assert cv_windows(t, 2, 10.0) == [(28.0, 38.0), (61.0, 71.0)]
    # 4 fixes, 4 windows, fold 0 of 2: q = (i + 0.75) / 5, fix index floor(3 q) = 0, 1, 1, 2.
    t4 = np.array([0.0, 10.0, 20.0, 30.0])
    assert cv_windows(t4, 4, 100.0, 0, 2) == [(-2.0, 2.0), (8.0, 12.0), (8.0, 12.0), (18.0, 22.0)]
    assert cv_windows(t4, 1, 100.0) != []
    assert cv_windows(t4[:3], 1, 100.0) == [] and cv_windows(t, 0, 100.0) == []


def test_bound_warnings_go_on_past_a_skipped_component() -> None:
    at = Theta(gps_share=0.0, gps_tau_s=1800.0, q_b_scale=100.0)
    for names in (("gps_share", "q_b_scale"), ("gps_tau_s", "q_b_scale")):
        got = tune_mod._bound_warnings("maximum-likelihood", names, at)
        assert len(got) == 1 and "q_b_scale ran into its upper bound 100" in got[0], names


def test_the_structure_function_fit_needs_50_fixes_at_distinct_times_and_no_time_origin() -> None:
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 3000.0, 5.0)
    baro = 800.0 + 300.0 * np.sin(t / 400.0)
    gps = baro + 3.0 + rng.normal(0.0, 2.0, t.size)
    s = FixSeries(t, baro, gps, np.full(t.size, 4.0), np.zeros(t.size))
    got = fit_moments(s, 0.0)
    assert got is not None
    later = fit_moments(FixSeries(t + 1e5, baro, gps, s.r_ref_m2, s.dl_m), 0.0)
    assert later is not None
    assert (later.white_m2, later.correlated_m2, later.tau_s, later.drift_m2_per_s) == (
        pytest.approx(got.white_m2, rel=1e-9, abs=1e-12),
        pytest.approx(got.correlated_m2, rel=1e-9, abs=1e-12),
        pytest.approx(got.tau_s, rel=1e-9),
        pytest.approx(got.drift_m2_per_s, rel=1e-9, abs=1e-15),
    )
    fifty = FixSeries(*(a[:50] for a in (t, baro, gps, s.r_ref_m2, s.dl_m)))
    assert fit_moments(fifty, 0.0) is not None
    assert (
        fit_moments(FixSeries(*(a[:49] for a in (t, baro, gps, s.r_ref_m2, s.dl_m))), 0.0) is None
    )
    paired = np.repeat(t[:60], 2)  # every time twice: the median interval is 0
    twice = FixSeries(paired, np.repeat(baro[:60], 2), np.repeat(gps[:60], 2), np.full(120, 4.0),
                      np.zeros(120))  # fmt: skip
    assert fit_moments(twice, 0.0) is None


def test_decimation_keeps_every_fix_under_the_cap_and_one_at_a_cap_of_one() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=300.0)
    assert data.decimated(10**6).fix_t_s.tolist() == data.fix_t_s.tolist()
    assert data.decimated(1).fix_t_s.size == 1
    half = data.decimated(data.fix_t_s.size // 2)
    assert half.fix_t_s.tolist() == data.fix_t_s[::2].tolist()


def test_cv_rms_hands_down_its_kernel_and_windows_do_not_depend_on_the_time_origin(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: list[str] = []
    monkeypatch.setattr(tune_mod, "cv_rms_folds", lambda p, s, f, k="auto": seen.append(k) or 1.0)
    cv_rms(_params(), _fixes(50), [(10.0, 20.0)], kernel="given")
    assert seen == ["given"]
    t = np.arange(0.0, 100.0)
    shifted = cv_windows(t + 1000.0, 2, 1000.0)
    assert shifted == [(lo + 1000.0, hi + 1000.0) for lo, hi in cv_windows(t, 2, 1000.0)]


def test_tune_uses_at_most_1200_fixes_by_default() -> None:
    data = synthetic(Q_B_DEFAULT, duration_s=1203.0)  # 1201 fixes: every 2nd is taken
    assert data.fix_t_s.size == 1201
    out = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
               max_evals=1)  # fmt: skip
    assert out.n_fixes == 601


# --- the likelihood ---------------------------------------------------------------------


def _likelihood_by_hand(out: Any) -> tuple[float, float]:
    """§9's prediction-error log-likelihood and the NIS mean, from a filter's output."""
    total, nis = 0.0, []
    for k in range(1, len(out.innovation_m)):  # the first fix only initialises the bias
        r, s = float(out.innovation_m[k]), float(out.innovation_var_m2[k])
        if out.gated[k]:
            total += -0.5 * (math.log(2.0 * math.pi) + math.log(s) + r * r / s)
        else:
            total += float(out.loglik[k])
            nis.append(r * r / s)
    return total, (float(np.mean(nis)) if len(nis) >= 50 else math.nan)


@pytest.mark.parametrize("n", [51, 40, 600])
def test_the_likelihood_and_nis_mean_by_hand(n: int) -> None:
    # 600 fixes with a wild one (gated: it counts with the collapsed prior's density); 51
    # fixes leave exactly 50 used ones after the first (the NIS mean's minimum); 40 too few.
    data = synthetic(Q_B_DEFAULT, duration_s=float(n + 2))
    fixes = data.series(Theta(gps_share=0.0)).inputs()
    if n == 600:
        z_ref = fixes.z_ref_m.copy()
        z_ref[300] += 300.0
        fixes = tune_mod.FixInputs(fixes.z_baro_m, z_ref, fixes.r_ref_m2, fixes.dt_s, fixes.dl_m)
    out = tune_mod.run_zsb_filter(_params(), fixes, "numpy")
    assert out.gated is not None and bool(out.gated.any()) == (n == 600)
    ll, nis_mean = tune_mod.likelihood_and_nis(_params(), fixes)  # its default kernel
    want_ll, want_nis = _likelihood_by_hand(out)
    assert ll == pytest.approx(want_ll, rel=1e-12)
    if n == 40:
        assert math.isnan(nis_mean) and math.isnan(want_nis)
    else:
        assert nis_mean == pytest.approx(want_nis, rel=1e-12)


def test_the_likelihood_needs_the_moving_form() -> None:
    fixes = synthetic(Q_B_DEFAULT, duration_s=100.0).series(Theta()).inputs()
    paper = dataclasses.replace(_params(), form="paper")
    with pytest.raises(
        ValueError,
        match=r"^log_likelihood needs the moving form \(its output carries loglik\)$",
    ):
        log_likelihood(paper, fixes)
