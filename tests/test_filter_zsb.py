"""Conformance tests of the ZSB recursion (algorithm.md §2) against a plain-loop reference.

The reference below is written independently of ``zsb_replay.filter``: Python floats,
``math``, a loop over hypotheses and its own log-sum-exp. Every output of ``zsb_filter``,
``ZsbFilter.step`` and ``zsb_step`` is held against it at every epoch to 1e-12.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field

import numpy as np
import pytest

from zsb_replay.filter import (
    PINNING_SPACING_FACTOR,
    FixInputs,
    ZsbFilter,
    ZsbOutput,
    ZsbParams,
    ZsbState,
    grid_pinning_warning,
    initial_state,
    process_noise,
    zsb_filter,
    zsb_step,
)
from zsb_replay.filter.zsb import (
    NIS_TUNE_ADVICE,
    finish_output,
    nis_consistency_warning,
    writable_f64,
)

TOL = 1e-12
FIELDS = (
    "a",
    "a_var",
    "b_m",
    "p_b_m2",
    "cov_ab_m",
    "innovation_m",
    "innovation_var_m2",
    "nis",
    "n_eff",
    "q_a",
    "q_b",
)


# --------------------------------------------------------------------------------------
# The independent reference: algorithm.md §2 as plain loops over Python floats.
# --------------------------------------------------------------------------------------


@dataclass
class RefParams:
    grid: list[float]
    q_a_per_m: float
    q_a_per_s: float
    q_b_per_m: float
    q_b_per_s: float
    r_o: float
    h0: float
    a_init: float = 0.0
    b_init: float | None = None
    p_b_init: float = 100.0


@dataclass
class RefEpoch:
    values: dict[str, float] = field(default_factory=dict)
    alpha: list[float] = field(default_factory=list)


def ref_log_normal(x: float, var: float) -> float:
    return -0.5 * (math.log(2.0 * math.pi * var) + x * x / var)


def ref_log_sum_exp(values: list[float]) -> float:
    top = max(values)
    total = 0.0
    for v in values:
        total += math.exp(v - top)
    return top + math.log(total)


def ref_nearest(grid: list[float], a: float) -> int:
    best = 0
    for i in range(1, len(grid)):
        if abs(grid[i] - a) < abs(grid[best] - a):
            best = i
    return best


def ref_epoch(
    p: RefParams,
    a_prev: float,
    b_pred: float,
    p_pred: float,
    q_a: float,
    q_b: float,
    zb: float,
    zr: float,
    r_ref: float,
) -> RefEpoch:
    m = len(p.grid)
    b_i = [0.0] * m
    p_i = [0.0] * m
    log_w = [0.0] * m
    for i in range(m):
        ai = p.grid[i]
        z_i = (zb - p.h0) - (1.0 + ai) * (zr - p.h0)
        r_i = z_i - b_pred
        s_i = p_pred + p.r_o + (1.0 + ai) ** 2 * r_ref
        k_i = p_pred / s_i
        b_i[i] = b_pred + k_i * r_i
        p_i[i] = (1.0 - k_i) * p_pred
        log_w[i] = ref_log_normal(r_i, s_i)
        if q_a > 0.0:
            log_w[i] += ref_log_normal(ai - a_prev, q_a)
    usable = [w for w in log_w if not math.isnan(w) and w != -math.inf]
    if q_a > 0.0 and usable:
        lse = ref_log_sum_exp([w if not math.isnan(w) else -math.inf for w in log_w])
        alpha = [math.exp(w - lse) if not math.isnan(w) else 0.0 for w in log_w]
        # The reference normalises once more so that alpha sums to 1 to rounding.
        total = sum(alpha)
        alpha = [x / total for x in alpha]
    else:
        j = ref_nearest(p.grid, a_prev)
        alpha = [1.0 if i == j else 0.0 for i in range(m)]
    a = sum(alpha[i] * p.grid[i] for i in range(m))
    b = sum(alpha[i] * b_i[i] for i in range(m))
    pb = sum(alpha[i] * (p_i[i] + (b_i[i] - b) ** 2) for i in range(m))
    a_var = sum(alpha[i] * (p.grid[i] - a) ** 2 for i in range(m))
    cov = sum(alpha[i] * (p.grid[i] - a) * (b_i[i] - b) for i in range(m))
    n_eff = 1.0 / sum(x * x for x in alpha)
    g = 1.0 + a_prev
    innov = (zb - p.h0) - g * (zr - p.h0) - b_pred
    s = p_pred + p.r_o + g * g * r_ref
    return RefEpoch(
        values={
            "a": a,
            "a_var": a_var,
            "b_m": b,
            "p_b_m2": pb,
            "cov_ab_m": cov,
            "innovation_m": innov,
            "innovation_var_m2": s,
            "nis": innov * innov / s,
            "n_eff": n_eff,
            "q_a": q_a,
            "q_b": q_b,
        },
        alpha=alpha,
    )


def ref_filter(
    p: RefParams, rows: list[tuple[float, float, float, float, float]]
) -> list[RefEpoch]:
    """rows: (z_baro, z_ref, r_ref, dt, dl) per epoch."""
    out: list[RefEpoch] = []
    a = b = pb = 0.0
    for k, (zb, zr, r_ref, dt, dl) in enumerate(rows):
        q_a = p.q_a_per_m * dl + p.q_a_per_s * dt
        q_b = p.q_b_per_m * dl + p.q_b_per_s * dt
        if k == 0:
            a_prev = p.a_init
            auto_b = (zb - p.h0) - (1.0 + p.a_init) * (zr - p.h0)
            b_pred = auto_b if p.b_init is None else p.b_init
            p_pred = p.p_b_init + q_b
        else:
            a_prev, b_pred, p_pred = a, b, pb + q_b
        ep = ref_epoch(p, a_prev, b_pred, p_pred, q_a, q_b, zb, zr, r_ref)
        out.append(ep)
        a, b, pb = ep.values["a"], ep.values["b_m"], ep.values["p_b_m2"]
    return out


def to_ref(params: ZsbParams) -> RefParams:
    return RefParams(
        grid=[float(x) for x in params.a_grid],
        q_a_per_m=params.q_a_per_m,
        q_a_per_s=params.q_a_per_s,
        q_b_per_m=params.q_b_per_m,
        q_b_per_s=params.q_b_per_s,
        r_o=params.r_o_m2,
        h0=params.h0_m,
        a_init=params.a_init,
        b_init=params.b_init_m,
        p_b_init=params.p_b_init_m2,
    )


def fix_rows(fixes: FixInputs) -> list[tuple[float, float, float, float, float]]:
    return [
        (float(a), float(b), float(c), float(d), float(e))
        for a, b, c, d, e in zip(
            fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, fixes.dt_s, fixes.dl_m, strict=True
        )
    ]


# --------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------


def simulate(
    seed: int,
    n: int,
    *,
    h0_m: float = 0.0,
    base_m: float = 350.0,
    swing_m: float = 60.0,
    period_s: float = 240.0,
    a_true: float = 0.012,
    b0_m: float = 8.0,
    b_walk_m2_per_s: float = 0.0178,
    r_o_m2: float = 0.25,
    gps_sd_m: tuple[float, float] = (1.5, 4.0),
    speed_m_per_s: float = 8.0,
    gap: bool = True,
) -> FixInputs:
    """A multirotor survey: 1 Hz fixes with jitter (and one 20 s outage), climbs and descents."""
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.8, 1.2, n)
    if gap and n > 10:
        dt[n // 2] = 20.0
    dt[0] = 0.0
    t = np.cumsum(dt)
    height = base_m + swing_m * (1.0 - np.cos(2.0 * np.pi * t / period_s))
    dl = np.abs(rng.normal(speed_m_per_s, 1.0, n)) * dt
    b_true = b0_m + np.cumsum(rng.normal(0.0, 1.0, n) * np.sqrt(b_walk_m2_per_s * dt))
    r_ref = rng.uniform(*gps_sd_m, n) ** 2
    z_baro = h0_m + (1.0 + a_true) * (height - h0_m) + b_true + rng.normal(0, math.sqrt(r_o_m2), n)
    z_ref = height + rng.normal(0.0, 1.0, n) * np.sqrt(r_ref)
    return FixInputs(z_baro, z_ref, r_ref, dt, dl)


DEFAULT_GRID = ZsbParams.make_grid(-0.05, 0.05, 41)


def make_params(**over: object) -> ZsbParams:
    kw: dict[str, object] = {
        "a_grid": DEFAULT_GRID,
        "q_a_per_m": 1.0e-9,
        "q_a_per_s": 2.5e-8,
        "q_b_per_m": 6.4e-4,
        "q_b_per_s": 0.0178,
        "r_o_m2": 0.25,
        "h0_m": 0.0,
    }
    kw.update(over)
    return ZsbParams(**kw)  # type: ignore[arg-type]


def first_fix_moves(fx: FixInputs) -> FixInputs:
    """The same fixes with dt = 1 s (and dl = 0) at the first: Q_a > 0 from the start."""
    dt = fx.dt_s.copy()
    dt[0] = 1.0
    return FixInputs(fx.z_baro_m, fx.z_ref_m, fx.r_ref_m2, dt, np.zeros_like(dt))


def scenario(name: str) -> tuple[ZsbParams, FixInputs]:
    if name == "realistic_auto_b":
        return make_params(), simulate(1, 400)
    if name == "realistic_given_b":
        return make_params(b_init_m=3.0, p_b_init_m2=25.0, a_init=0.004), simulate(2, 400)
    if name == "relative_baro_h0":
        # Baro relative to the ground: h0 is the GPS altitude of the take-off point.
        fx = simulate(3, 300, h0_m=512.0, base_m=512.0, swing_m=150.0, a_true=-0.02, b0_m=0.5)
        return make_params(h0_m=512.0, q_a_per_s=1e-6), fx
    if name == "large_q_a":
        return make_params(q_a_per_s=1e-4, q_a_per_m=1e-6), simulate(4, 300)
    if name == "q_a_zero":
        return make_params(q_a_per_s=0.0, q_a_per_m=0.0, a_init=0.0137), simulate(5, 200)
    if name == "q_a_underflow":
        # sqrt(Q_a) ~ 3e-5 per fix against a grid spacing of 2.5e-3, a_init half-way between
        # two candidates and Q_a > 0 from the first fix on: every exp() of the transition
        # prior underflows to 0.
        return make_params(q_a_per_s=1e-9, q_a_per_m=0.0, a_init=0.00125), first_fix_moves(
            simulate(6, 200)
        )
    if name == "q_a_subnormal":
        # Q_a so small that d^2 / Q_a overflows: every log weight -inf when a_prev is off grid.
        fx = first_fix_moves(simulate(7, 100))
        return make_params(q_a_per_s=1e-320, q_a_per_m=0.0, a_init=0.0011), fx
    if name == "single_hypothesis":
        return make_params(a_grid=np.array([0.01]), q_a_per_s=1e-5), simulate(8, 300)
    if name == "m201":
        grid = ZsbParams.make_grid(-0.05, 0.05, 201)
        return make_params(a_grid=grid, q_a_per_s=1e-6, b_init_m=0.0), simulate(9, 250)
    raise AssertionError(name)


SCENARIOS = [
    "realistic_auto_b",
    "realistic_given_b",
    "relative_baro_h0",
    "large_q_a",
    "q_a_zero",
    "q_a_underflow",
    "q_a_subnormal",
    "single_hypothesis",
    "m201",
]


def close(actual: float, expected: float) -> bool:
    return abs(actual - expected) <= TOL + TOL * abs(expected)


def assert_epoch(k: int, got: dict[str, float], alpha: np.ndarray, ref: RefEpoch) -> None:
    for name in FIELDS:
        assert close(got[name], ref.values[name]), (k, name, got[name], ref.values[name])
    np.testing.assert_allclose(alpha, ref.alpha, rtol=TOL, atol=TOL, err_msg=f"alpha at {k}")


# --------------------------------------------------------------------------------------
# Conformance
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIOS)
def test_functional_form_matches_reference(name: str) -> None:
    params, fixes = scenario(name)
    ref = ref_filter(to_ref(params), fix_rows(fixes))
    out = zsb_filter(params, fixes)
    assert len(out) == len(fixes) == len(ref)
    assert out.alpha.shape == (len(fixes), params.m)
    for k, ep in enumerate(ref):
        got = {f: float(getattr(out, f)[k]) for f in FIELDS}
        assert_epoch(k, got, out.alpha[k], ep)
    assert np.all(np.isfinite(out.alpha))
    np.testing.assert_allclose(out.alpha.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", SCENARIOS)
def test_step_forms_match_reference_and_functional(name: str) -> None:
    params, fixes = scenario(name)
    ref = ref_filter(to_ref(params), fix_rows(fixes))
    out = zsb_filter(params, fixes)
    filt = ZsbFilter(params)
    state = initial_state(params)
    for k, row in enumerate(fix_rows(fixes)):
        step = filt.step(*row)
        state, pure = zsb_step(params, state, *row)
        for s in (step, pure):
            assert_epoch(k, {f: float(getattr(s, f)) for f in FIELDS}, s.alpha, ref[k])
        # The class form and the functional form are the same computation (filterpy style).
        for f in FIELDS:
            assert getattr(step, f) == getattr(out, f)[k], (k, f)
        np.testing.assert_array_equal(step.alpha, out.alpha[k])
        assert filt.state == state
        assert state == ZsbState(step.a, step.b_m, step.p_b_m2, True, step.a_var, step.cov_ab_m)


def test_realistic_scenario_exercises_mixing() -> None:
    # Guard against a conformance suite that only ever sees one-hot alphas.
    params, fixes = scenario("large_q_a")
    out = zsb_filter(params, fixes)
    assert np.median(out.n_eff) > 3.0
    assert np.all(out.a_var[1:] > 0.0)
    assert np.any(np.abs(out.cov_ab_m) > 1e-3)


def test_log_domain_is_needed_for_tiny_q_a() -> None:
    params, fixes = scenario("q_a_underflow")
    out = zsb_filter(params, fixes)
    # At the first two fixes a_prev lies between two candidates, and the naive
    # linear-domain transition prior is 0 for every candidate: normalising the product of
    # densities would be 0/0. The log domain keeps the likelihood's say.
    a_prev = [params.a_init, float(out.a[0])]
    for k in range(2):
        q_a = float(out.q_a[k])
        assert q_a == pytest.approx(1e-9, rel=0.25)
        naive = [
            math.exp(-0.5 * (a - a_prev[k]) ** 2 / q_a) / math.sqrt(2 * math.pi * q_a)
            for a in params.a_grid
        ]
        assert all(w == 0.0 for w in naive), k
        assert 0.0 < out.alpha[k].max() < 1.0, k
    assert np.all(np.isfinite(out.alpha))
    np.testing.assert_allclose(out.alpha.sum(axis=1), 1.0, atol=1e-12)
    # The weight stays on the two candidates either side of a_init, then settles on one.
    np.testing.assert_allclose(out.alpha[:, 20] + out.alpha[:, 21], 1.0, atol=1e-12)
    assert out.n_eff[-1] == pytest.approx(1.0)


def test_all_log_weights_minus_inf_fall_back_to_nearest_candidate() -> None:
    params = make_params(q_a_per_s=1e-320, q_a_per_m=0.0)
    grid = params.a_grid
    off_grid = float(grid[23] + 0.3 * (grid[24] - grid[23]))
    state = ZsbState(a=off_grid, b_m=5.0, p_b_m2=4.0, initialised=True)
    new, step = zsb_step(params, state, 412.0, 400.0, 6.25, 1.0, 0.0)
    assert step.q_a == pytest.approx(1e-320, rel=1e-3, abs=0)
    expected = np.zeros(params.m)
    expected[23] = 1.0
    np.testing.assert_array_equal(step.alpha, expected)
    assert step.a == grid[23]
    assert step.a_var == 0.0
    assert step.cov_ab_m == 0.0
    assert step.n_eff == 1.0
    assert math.isfinite(new.b_m)
    assert math.isfinite(new.p_b_m2)


# --------------------------------------------------------------------------------------
# Analytic cases
# --------------------------------------------------------------------------------------


def test_single_hypothesis_is_a_scalar_kalman_filter_with_known_steady_state() -> None:
    a = 0.01
    r_o, r_ref, q_b = 0.25, 6.25, 0.0178
    params = make_params(a_grid=np.array([a]), q_a_per_s=1e-6, q_b_per_m=0.0, q_b_per_s=q_b)
    rng = np.random.default_rng(11)
    n = 300
    height = 400.0 + 50.0 * np.sin(np.arange(n) / 20.0)
    dt = np.ones(n)
    dt[0] = 0.0
    z_baro = (1 + a) * height + 4.0 + rng.normal(0, 0.5, n)
    z_ref = height + rng.normal(0, 2.5, n)
    out = zsb_filter(params, FixInputs(z_baro, z_ref, np.full(n, r_ref), dt, np.zeros(n)))

    r_total = r_o + (1 + a) ** 2 * r_ref
    p_pred_ss = (q_b + math.sqrt(q_b * q_b + 4 * q_b * r_total)) / 2
    gain_ss = p_pred_ss / (p_pred_ss + r_total)
    p_pred = out.p_b_m2[:-1] + q_b
    gain = 1.0 - out.p_b_m2[1:] / p_pred
    assert gain[-1] == pytest.approx(gain_ss, rel=1e-9)
    assert p_pred[-1] == pytest.approx(p_pred_ss, rel=1e-9)
    assert gain[0] > 2 * gain_ss  # it really converged from a large initial P
    # b follows the scalar Kalman update on z = z_baro - (1 + a) z_ref.
    z = z_baro - (1 + a) * z_ref
    np.testing.assert_allclose(
        out.b_m[1:], out.b_m[:-1] + gain * (z[1:] - out.b_m[:-1]), rtol=1e-12
    )
    np.testing.assert_array_equal(out.alpha, np.ones((n, 1)))
    np.testing.assert_array_equal(out.a, np.full(n, a))
    np.testing.assert_array_equal(out.a_var, np.zeros(n))
    np.testing.assert_array_equal(out.n_eff, np.ones(n))
    np.testing.assert_allclose(out.innovation_var_m2[1:], p_pred + r_total, rtol=1e-12)
    assert out.warnings == ()


def climb_and_descend(n: int, climb_m_per_s: float, top_m: float, hold_s: float) -> np.ndarray:
    ramp = top_m / climb_m_per_s
    period = 2 * ramp + 2 * hold_s
    t = np.arange(n) % period
    return np.where(
        t < ramp,
        climb_m_per_s * t,
        np.where(
            t < ramp + hold_s,
            top_m,
            np.where(t < 2 * ramp + hold_s, top_m - climb_m_per_s * (t - ramp - hold_s), 0.0),
        ),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_scale_factor_on_the_grid_is_found(seed: int) -> None:
    # A fixed-wing survey from a take-off at h0: climbs at 10 m/s to 1000 m above it and
    # back, GPS 2.5 m, baro 0.5 m, a slowly drifting bias; Q_a lets a move (sqrt(Q_a) is
    # 0.3 of the grid spacing per fix).
    grid = ZsbParams.make_grid(-0.05, 0.05, 11)
    i_true = 7
    a_true = float(grid[i_true])
    assert a_true == pytest.approx(0.02)
    rng = np.random.default_rng(seed)
    n = 1200
    height = climb_and_descend(n, 10.0, 1000.0, 30.0)
    b_true = 5.0 + np.cumsum(rng.normal(0.0, 0.01, n))
    z_baro = (1 + a_true) * height + b_true + rng.normal(0, 0.5, n)
    z_ref = height + rng.normal(0, 2.5, n)
    dt = np.ones(n)
    dt[0] = 0.0
    params = make_params(a_grid=grid, q_a_per_m=0.0, q_a_per_s=9e-6, q_b_per_m=0.0, q_b_per_s=1e-3)
    out = zsb_filter(params, FixInputs(z_baro, z_ref, np.full(n, 6.25), dt, np.zeros(n)))
    assert out.warnings == ()
    assert out.a[0] == 0.0
    assert int(np.argmax(out.alpha[-1])) == i_true
    assert abs(out.a[-1] - a_true) < (grid[1] - grid[0]) / 2
    assert abs(out.b_m[-1] - b_true[-1]) < 3.0


def test_q_a_zero_keeps_a_on_the_candidate_nearest_a_init() -> None:
    params = make_params(q_a_per_m=0.0, q_a_per_s=0.0, a_init=0.0137)
    fixes = simulate(21, 300, a_true=-0.03, swing_m=200.0)
    out = zsb_filter(params, fixes)
    nearest = int(np.argmin(np.abs(params.a_grid - 0.0137)))
    assert params.a_grid[nearest] == pytest.approx(0.0125)
    np.testing.assert_array_equal(out.a, np.full(len(fixes), params.a_grid[nearest]))
    assert np.all(out.alpha[:, nearest] == 1.0)
    np.testing.assert_array_equal(out.n_eff, np.ones(len(fixes)))
    assert out.warnings == (
        "Q_a is 0 at every fix: the scale factor stays on the candidate nearest init.a = "
        "0.0137 (raise process_noise.q_a_per_s or process_noise.q_a_per_m to let it move)",
    )


def test_point_mass_takes_the_first_candidate_on_a_tie() -> None:
    grid = np.array([-0.5, 0.0, 0.5])
    for q_a_per_s in (0.0, 1e-320):  # explicit Q_a = 0, and the all -inf fallback
        params = make_params(a_grid=grid, q_a_per_s=q_a_per_s, q_a_per_m=0.0, a_init=0.25)
        _, step = zsb_step(params, initial_state(params), 420.0, 400.0, 4.0, 1.0, 0.0)
        np.testing.assert_array_equal(step.alpha, [0.0, 1.0, 0.0])
        assert step.a == 0.0


def test_b_auto_and_given_first_epoch() -> None:
    fixes = simulate(31, 5)
    auto = zsb_filter(make_params(a_init=0.01, q_a_per_s=0.0, q_a_per_m=0.0), fixes)
    b0 = fixes.z_baro_m[0] - 1.01 * fixes.z_ref_m[0]
    assert auto.innovation_m[0] == pytest.approx(0.0, abs=1e-9)
    assert auto.innovation_var_m2[0] == pytest.approx(100.0 + 0.25 + 1.01**2 * fixes.r_ref_m2[0])
    # The candidate nearest 0.01 is 0.01 itself: its b update leaves b at the auto value.
    assert auto.b_m[0] == pytest.approx(b0, abs=1e-9)
    given = zsb_filter(make_params(b_init_m=-7.0, p_b_init_m2=9.0), fixes)
    assert given.innovation_m[0] == pytest.approx(fixes.z_baro_m[0] - fixes.z_ref_m[0] + 7.0)
    assert given.innovation_var_m2[0] == pytest.approx(9.0 + 0.25 + fixes.r_ref_m2[0])


def test_empty_input_gives_empty_output() -> None:
    params = make_params()
    empty = np.zeros(0)
    out = zsb_filter(params, FixInputs(empty, empty, empty, empty, empty))
    assert isinstance(out, ZsbOutput)
    assert len(out) == 0
    assert out.alpha.shape == (0, params.m)
    for f in FIELDS:
        assert getattr(out, f).shape == (0,)
    assert out.warnings == ()


# --------------------------------------------------------------------------------------
# Pinning warning, process noise, parameters
# --------------------------------------------------------------------------------------


def test_pinning_warning_fires_for_tiny_q_a_and_names_both_numbers() -> None:
    params = make_params()  # the shipped defaults: sqrt(Q_a) ~ 2e-4 per 1 s fix
    fixes = simulate(41, 100, gap=False)
    out = zsb_filter(params, fixes)
    assert len(out.warnings) == 1
    text = out.warnings[0]
    median = float(np.median(np.sqrt(out.q_a[1:])))
    spacing = 0.1 / 40
    assert median < spacing / PINNING_SPACING_FACTOR
    assert f"{median:.3g}" in text
    assert f"{spacing:.3g}" in text
    assert "cannot move" in text
    assert "process_noise.q_a_per_s" in text
    assert "hypotheses.count" in text
    assert "\n" not in text
    assert grid_pinning_warning(params, out.q_a) == text


def test_pinning_warning_silent_for_large_q_a_and_single_hypothesis() -> None:
    fixes = simulate(42, 100)
    assert zsb_filter(make_params(q_a_per_s=1e-5), fixes).warnings == ()
    single = make_params(a_grid=np.array([0.0]), q_a_per_s=0.0, q_a_per_m=0.0)
    assert zsb_filter(single, fixes).warnings == ()
    assert grid_pinning_warning(make_params(), np.array([0.0])) is None


def test_pinning_threshold_is_the_module_constant() -> None:
    params = make_params()
    spacing = params.grid_spacing
    just_below = (0.99 * spacing / PINNING_SPACING_FACTOR) ** 2
    just_above = (1.01 * spacing / PINNING_SPACING_FACTOR) ** 2
    assert grid_pinning_warning(params, np.array([0.0, just_below, just_below])) is not None
    assert grid_pinning_warning(params, np.array([0.0, just_above, just_above])) is None


def test_process_noise_scalar_and_array() -> None:
    params = make_params(q_a_per_m=2e-9, q_a_per_s=3e-8, q_b_per_m=5e-4, q_b_per_s=0.02)
    q_a, q_b = process_noise(params, 2.0, 30.0)
    assert q_a == pytest.approx(2e-9 * 30 + 3e-8 * 2, rel=1e-15)
    assert q_b == pytest.approx(5e-4 * 30 + 0.02 * 2, rel=1e-15)
    qa_arr, qb_arr = process_noise(params, np.array([0.0, 2.0]), np.array([0.0, 30.0]))
    np.testing.assert_array_equal(qa_arr, [0.0, q_a])
    np.testing.assert_array_equal(qb_arr, [0.0, q_b])


def test_make_grid() -> None:
    np.testing.assert_array_equal(ZsbParams.make_grid(-0.05, 0.05, 1), [0.0])
    grid = ZsbParams.make_grid(-0.05, 0.05, 41)
    assert grid.shape == (41,)
    assert grid[0] == -0.05
    assert grid[-1] == 0.05
    with pytest.raises(ValueError, match="count"):
        ZsbParams.make_grid(0.0, 1.0, 0)


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"a_grid": np.array([0.01, 0.0])}, "ascending"),
        ({"a_grid": np.array([-1.0, 0.0])}, "1 \\+ a > 0"),
        ({"a_grid": np.zeros((2, 2))}, "1-D"),
        ({"a_grid": np.array([])}, "non-empty"),
        ({"q_a_per_s": -1e-9}, "q_a_per_s"),
        ({"r_o_m2": math.nan}, "r_o_m2"),
        ({"a_init": -1.5}, "a_init"),
        ({"b_init_m": math.inf}, "b_init_m"),
    ],
)
def test_params_reject_programming_errors(over: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_params(**over)


def test_params_grid_is_a_read_only_copy() -> None:
    grid = np.array([-0.01, 0.0, 0.01])
    params = make_params(a_grid=grid)
    grid[0] = 5.0
    assert params.a_grid[0] == -0.01
    with pytest.raises(ValueError, match="read-only"):
        params.a_grid[0] = 1.0


def test_bad_measurements_raise_value_error() -> None:
    params = make_params()
    with pytest.raises(ValueError, match="finite"):
        zsb_step(params, initial_state(params), math.nan, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="r_ref_m2"):
        zsb_step(params, initial_state(params), 1.0, 1.0, -1.0, 0.0, 0.0)
    one = np.ones(1)
    with pytest.raises(ValueError, match="dt_s"):
        zsb_filter(params, FixInputs(one, one, one, -one, one))
    with pytest.raises(ValueError, match="length"):
        FixInputs(one, np.ones(2), one, one, one)
    degenerate = make_params(r_o_m2=0.0, p_b_init_m2=0.0)
    with pytest.raises(ValueError, match="innovation variance"):
        zsb_step(degenerate, initial_state(degenerate), 1.0, 1.0, 0.0, 0.0, 0.0)


def test_filter_reset_and_initial_state() -> None:
    params = make_params(b_init_m=2.0, a_init=0.003)
    assert initial_state(params) == ZsbState(0.003, 2.0, 100.0, False)
    assert math.isnan(initial_state(make_params()).b_m)
    filt = ZsbFilter(params)
    first = filt.step(410.0, 400.0, 6.25, 0.0, 0.0)
    filt.step(411.0, 401.0, 6.25, 1.0, 8.0)
    filt.reset()
    again = filt.step(410.0, 400.0, 6.25, 0.0, 0.0)
    assert again.b_m == first.b_m
    np.testing.assert_array_equal(again.alpha, first.alpha)


# --- the innovation gate (opt-in: ZsbParams.nis_gate > 0) -----------------------------


def _gate_scenario(seed: int = 11, n: int = 120):
    rng = np.random.default_rng(seed)
    h = 100.0 + 400.0 * np.sin(np.linspace(0.0, 3.0, n)) ** 2
    a_true, b_true = 0.02, 7.0
    z_baro = a_true * h + h + b_true + rng.normal(0.0, 0.5, n)
    z_ref = h + rng.normal(0.0, 2.0, n)
    outliers = [30, 31, 77]
    z_ref[outliers] += np.array([900.0, 850.0, -1200.0])  # a stuck / glitching receiver
    fixes = FixInputs(
        z_baro_m=z_baro,
        z_ref_m=z_ref,
        r_ref_m2=np.full(n, 4.0),
        dt_s=np.r_[0.0, np.full(n - 1, 1.0)],
        dl_m=np.r_[0.0, np.full(n - 1, 15.0)],
    )
    return fixes, outliers


def _params(**kw):
    base = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 21),
        "q_a_per_m": 1e-8,
        "q_a_per_s": 2e-6,
        "q_b_per_m": 1e-3,
        "q_b_per_s": 0.02,
        "r_o_m2": 0.25,
        "h0_m": 0.0,
    }
    base.update(kw)
    return ZsbParams(**base)


def test_gate_off_changes_nothing() -> None:
    fixes, _ = _gate_scenario()
    plain = zsb_filter(_params(), fixes)
    assert plain.gated is not None and not plain.gated.any()
    assert np.array_equal(plain.b_m, zsb_filter(_params(nis_gate=0.0), fixes).b_m)


def test_gated_fix_is_as_if_it_were_not_there() -> None:
    """With the gate, the used epochs equal an ungated run without the outliers (their
    intervals merged into the next fix's), and gated epochs carry the propagated prior."""
    fixes, outliers = _gate_scenario()
    params = _params(nis_gate=100.0)
    out = zsb_filter(params, fixes)
    assert out.gated is not None
    assert np.flatnonzero(out.gated).tolist() == outliers
    keep = np.ones(len(fixes), dtype=bool)
    keep[outliers] = False
    dt, dl = fixes.dt_s.copy(), fixes.dl_m.copy()
    for k in sorted(outliers):  # merge a dropped interval into the next fix (in order)
        dt[k + 1] += dt[k]
        dl[k + 1] += dl[k]
    reduced = FixInputs(
        z_baro_m=fixes.z_baro_m[keep],
        z_ref_m=fixes.z_ref_m[keep],
        r_ref_m2=fixes.r_ref_m2[keep],
        dt_s=dt[keep],
        dl_m=dl[keep],
    )
    ref = ref_filter(to_ref(params), fix_rows(reduced))  # the plain loop, no gate
    used = np.flatnonzero(keep)
    for j, k in enumerate(used):
        for f in ("a", "b_m", "p_b_m2", "a_var", "cov_ab_m"):
            assert close(float(getattr(out, f)[k]), ref[j].values[f]), (k, f)
    for k in outliers:
        assert out.nis[k] > 100.0
        assert np.all(np.isnan(out.alpha[k])) and math.isnan(out.n_eff[k])
        prev = k - 1
        assert out.a[k] == out.a[prev] and out.b_m[k] == out.b_m[prev]
        assert out.p_b_m2[k] == pytest.approx(out.p_b_m2[prev] + out.q_b[k], rel=1e-12)
    assert any("innovation gate" in w and "3 of 120" in w for w in out.warnings)
    # The class and pure forms gate identically.
    filt = ZsbFilter(params)
    for k, row in enumerate(fix_rows(fixes)):
        step = filt.step(*row)
        assert step.gated == bool(out.gated[k])
        assert step.b_m == out.b_m[k] and step.a == out.a[k]


def test_first_fix_is_never_gated() -> None:
    fixes, _ = _gate_scenario()
    z_ref = fixes.z_ref_m.copy()
    z_ref[0] += 5000.0
    params = _params(nis_gate=1.0, b_init_m=0.0, p_b_init_m2=1.0)
    bad_first = FixInputs(
        z_baro_m=fixes.z_baro_m,
        z_ref_m=z_ref,
        r_ref_m2=fixes.r_ref_m2,
        dt_s=fixes.dt_s,
        dl_m=fixes.dl_m,
    )
    out = zsb_filter(params, bad_first)
    assert out.gated is not None and not out.gated[0]


def test_a_gated_step_keeps_the_prior_and_carries_its_q_a() -> None:
    # One used fix, then one 200 m off with the gate at 25: the step keeps the predicted
    # prior (a, b held, P and a's spread grown by this interval's noise), reports the
    # innovation it refused, and carries Q_a to the next used fix.
    params = make_params(nis_gate=25.0, q_a_per_s=1e-6, q_b_per_s=0.02, q_b_per_m=1e-4)
    state, _ = zsb_step(params, initial_state(params), 512.0, 500.0, 4.0, 0.0, 0.0)
    state = ZsbState(state.a, state.b_m, state.p_b_m2, True, 3e-4, 0.05, 1e-7)
    q_a, q_b = process_noise(params, 2.0, 30.0)
    new, step = zsb_step(params, state, 515.0, 300.0, 4.0, 2.0, 30.0)
    assert step.gated
    assert (step.a, step.b_m, step.p_b_m2) == (state.a, state.b_m, state.p_b_m2 + q_b)
    assert step.a_var == state.a_var + q_a and step.cov_ab_m == 0.05
    assert (step.q_a, step.q_b) == (q_a, q_b) and q_a > 0.0 and q_b > 0.0
    assert step.innovation_var_m2 > 0.0 and abs(step.innovation_m) > 150.0
    assert step.nis == pytest.approx(step.innovation_m**2 / step.innovation_var_m2, rel=1e-15)
    assert step.nis > 25.0
    assert math.isnan(step.n_eff) and step.alpha.shape == (params.m,)
    assert np.all(np.isnan(step.alpha))
    assert (new.a, new.b_m, new.p_b_m2, new.initialised) == (state.a, state.b_m, step.p_b_m2, True)
    assert (new.a_var, new.cov_ab_m) == (step.a_var, 0.05)
    assert new.q_a_pending == pytest.approx(1e-7 + q_a, rel=1e-15)


def test_bad_interval_is_a_value_error_naming_both() -> None:
    params = make_params()
    state = initial_state(params)
    for dt_s, dl_m in ((-1.0, 5.0), (1.0, -5.0), (math.inf, 5.0), (1.0, math.nan), (1.0, math.inf)):
        with pytest.raises(
            ValueError, match=rf"^ZSB dt_s and dl_m must be finite and >= 0, got {dt_s}, {dl_m}$"
        ):
            zsb_step(params, state, 500.0, 500.0, 4.0, dt_s, dl_m)


def test_a_one_candidate_grid_is_the_middle_of_the_range() -> None:
    grid = ZsbParams.make_grid(-0.02, 0.04, 1)
    assert grid.tolist() == [0.01] and grid.dtype == np.float64
    assert ZsbParams.make_grid(-0.02, 0.04, 4).tolist() == pytest.approx([-0.02, 0.0, 0.02, 0.04])
    with pytest.raises(ValueError, match=r"^grid count must be >= 1, got 0$"):
        ZsbParams.make_grid(-0.02, 0.04, 0)


# --- what the mutation run of this module showed unchecked -----------------------------


def test_a_gated_epoch_of_the_flight_form_holds_the_prior_and_reports_its_innovation() -> None:
    # h0 and a far from 0, so each term of the collapsed innovation shows: at every gated
    # epoch the flight form reports (z_b - h0) - (1 + a_prev)(z_ref - h0) - b_pred and
    # P_pred + R_o + (1 + a_prev)^2 R_ref, holds a, b, cov_ab and grows a's spread by Q_a.
    fixes, outliers = _gate_scenario()
    shifted = FixInputs(
        fixes.z_baro_m + 350.0, fixes.z_ref_m + 350.0, fixes.r_ref_m2, fixes.dt_s, fixes.dl_m
    )
    params = _params(nis_gate=100.0, h0_m=350.0, a_init=0.3, r_o_m2=0.8)
    out = zsb_filter(params, shifted)
    assert out.gated is not None and np.flatnonzero(out.gated).tolist() == outliers
    for k in outliers:
        prev = k - 1
        a_prev, b_pred = float(out.a[prev]), float(out.b_m[prev])
        p_pred = float(out.p_b_m2[prev]) + float(out.q_b[k])
        g = 1.0 + a_prev
        zb, zr = float(shifted.z_baro_m[k]), float(shifted.z_ref_m[k])
        assert out.innovation_m[k] == pytest.approx(
            (zb - 350.0) - g * (zr - 350.0) - b_pred, rel=1e-12
        )
        assert out.innovation_var_m2[k] == pytest.approx(
            p_pred + 0.8 + g * g * float(shifted.r_ref_m2[k]), rel=1e-12
        )
        assert out.a_var[k] == pytest.approx(float(out.a_var[prev]) + float(out.q_a[k]), rel=1e-12)
        assert out.cov_ab_m[k] == out.cov_ab_m[prev] and math.isfinite(float(out.cov_ab_m[k]))
        assert np.all(np.isnan(out.alpha[k]))
    # The step form gates the same fixes with the same numbers.
    filt = ZsbFilter(params)
    for k, row in enumerate(fix_rows(shifted)):
        step = filt.step(*row)
        assert step.gated == bool(out.gated[k])
        for f in ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "innovation_m", "innovation_var_m2"):
            assert close(getattr(step, f), float(getattr(out, f)[k])), (k, f)


@pytest.mark.parametrize("gate", [0.5, 0.9])
def test_a_gate_below_one_is_still_a_gate(gate: float) -> None:
    # A gate under 1 refuses most fixes of a consistent filter: every form applies it as set.
    fixes, _ = _gate_scenario()
    out = zsb_filter(_params(nis_gate=gate), fixes)
    assert out.gated is not None
    expected = out.nis > gate
    expected[0] = False  # never the first fix
    assert out.gated.any() and np.array_equal(out.gated, expected)


def test_a_fix_exactly_on_the_gate_is_used() -> None:
    # innovation^2 = 4 = gate * S exactly: not above the gate, so the fix is used.
    params = make_params(nis_gate=1.0, b_init_m=0.0, p_b_init_m2=1.0, r_o_m2=1.0)
    state = ZsbState(0.0, 0.0, 1.0, True, 0.0, 0.0)
    # S = P_pred (1) + R_o (1) + R_ref (2) = 4, innovation = 12 - 10 - 0 = 2.
    _, step = zsb_step(params, state, 12.0, 10.0, 2.0, 0.0, 0.0)
    assert (step.innovation_m, step.innovation_var_m2) == (2.0, 4.0)
    assert not step.gated
    _, step = zsb_step(params, state, 12.0 + 1e-9, 10.0, 2.0, 0.0, 0.0)
    assert step.gated


def test_small_innovation_variances_are_fine() -> None:
    # S = P_pred + R_o + (1 + a)^2 R_ref below 1 m^2 is a precise receiver, not an error.
    fixes, _ = _gate_scenario()
    small = FixInputs(fixes.z_baro_m, fixes.z_ref_m, np.full(len(fixes), 0.01), fixes.dt_s,
                      fixes.dl_m)  # fmt: skip
    params = _params(r_o_m2=0.01, p_b_init_m2=0.05, q_b_per_s=1e-4, q_b_per_m=0.0)
    out = zsb_filter(params, small)
    assert np.all(out.innovation_var_m2 < 1.0) and np.all(np.isfinite(out.b_m))
    ref = ref_filter(to_ref(params), fix_rows(small))
    assert all(close(float(out.b_m[k]), ref[k].values["b_m"]) for k in range(len(small)))


def test_a_zero_innovation_variance_is_refused_with_its_causes() -> None:
    params = make_params(r_o_m2=0.0, p_b_init_m2=0.0)
    fixes = FixInputs(np.ones(2), np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2))
    message = (
        "ZSB innovation variance is not positive (P_pred, R_o and R_ref are all 0 or a "
        "measurement is not finite)"
    )
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        zsb_filter(params, fixes)


def test_a_transition_prior_that_overflows_warns_nothing() -> None:
    # Q_a the smallest subnormal: d^2 / Q_a overflows to inf for every candidate but the
    # nearest (weight 0, as meant), without a floating-point warning.
    params = make_params(q_a_per_s=5e-324, q_a_per_m=0.0)
    fixes, _ = _gate_scenario()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = zsb_filter(params, first_fix_moves(fixes))
    assert np.all(np.isfinite(out.b_m)) and np.all(np.isfinite(out.alpha))


@pytest.mark.parametrize("which", ["z_baro_m", "z_ref_m"])
def test_a_non_finite_altitude_in_either_stream_is_refused(which: str) -> None:
    fixes, _ = _gate_scenario()
    arrays = {
        f: getattr(fixes, f).copy() for f in ("z_baro_m", "z_ref_m", "r_ref_m2", "dt_s", "dl_m")
    }
    arrays[which][5] = math.nan
    with pytest.raises(ValueError, match=r"^FixInputs altitudes must be finite$"):
        zsb_filter(make_params(), FixInputs(**arrays))


def test_fix_inputs_are_float64_and_one_dimensional() -> None:
    fixes = FixInputs([500, 510], [498, 507], [4, 4], [0, 1], [0, 10])  # type: ignore[arg-type]
    for f in ("z_baro_m", "z_ref_m", "r_ref_m2", "dt_s", "dl_m"):
        assert getattr(fixes, f).dtype == np.float64, f
    with pytest.raises(ValueError, match=r"^FixInputs\.z_ref_m must be 1-D, got shape \(1, 2\)$"):
        FixInputs(np.ones(2), np.ones((1, 2)), np.ones(2), np.ones(2), np.ones(2))


def test_process_noise_of_an_array_of_intervals_and_one_distance() -> None:
    params = make_params(q_a_per_m=1e-9, q_a_per_s=2e-8, q_b_per_m=1e-3, q_b_per_s=0.02)
    q_a, q_b = process_noise(params, np.array([1.0, 2.0]), 10.0)  # type: ignore[call-overload]
    np.testing.assert_allclose(q_a, [1e-8 + 2e-8, 1e-8 + 4e-8], rtol=1e-15)
    np.testing.assert_allclose(q_b, [0.01 + 0.02, 0.01 + 0.04], rtol=1e-15)


def _nis_message(mean: float, n: int, side: str) -> str:
    if side == "below":
        tail = (
            "is below 0.5: the noise levels do not fit this log (set too high: the reported "
            "uncertainty is too large); lower measurement.gps_var / process_noise"
        )
    else:
        tail = (
            "is above 2: the noise levels do not fit this log (set too low: the filter is "
            "overconfident); raise measurement.gps_var / process_noise"
        )
    return f"NIS mean {mean:.3g} over {n} fixes {tail}" + NIS_TUNE_ADVICE


def test_the_nis_warning_counts_only_used_finite_fixes() -> None:
    # 50 used fixes with NIS 1, 50 gated ones with NIS 10 and one non-finite NIS: the mean
    # over the used fixes is 1, in the band; any other set of fixes would leave it.
    nis = np.r_[np.ones(50), np.full(50, 10.0), math.inf]
    gated = np.r_[np.zeros(50, bool), np.ones(50, bool), False]
    assert nis_consistency_warning(nis, gated) is None
    assert nis_consistency_warning(nis[:100], None) == _nis_message(5.5, 100, "above")


@pytest.mark.parametrize(
    ("nis", "expected"),
    [
        (np.full(50, 10.0), _nis_message(10.0, 50, "above")),
        (np.full(50, 0.1), _nis_message(0.1, 50, "below")),
        (np.full(49, 10.0), None),  # too few fixes to judge
        (np.full(60, 0.5), None),  # on the band's edges: inside
        (np.full(60, 2.0), None),
    ],
)
def test_the_nis_warning_band_and_its_minimum_count(nis: np.ndarray, expected: str | None) -> None:
    assert nis_consistency_warning(nis, np.zeros(nis.size, bool)) == expected


def _cols(nis: np.ndarray) -> np.ndarray:
    cols = np.zeros((7, nis.size))
    cols[5], cols[6] = np.sqrt(nis), 1.0  # innovation, its variance: NIS = innovation^2
    return cols


def test_the_flight_output_carries_the_nis_warning_of_its_used_fixes() -> None:
    params = make_params()
    n = 60
    q = np.zeros(n)
    alpha = np.full((n, params.m), 1.0 / params.m)
    out = finish_output(params, _cols(np.full(n, 9.0)), alpha, np.zeros(n, bool), q, q)
    assert _nis_message(9.0, n, "above") in out.warnings
    gated = np.r_[np.zeros(50, bool), np.ones(10, bool)]
    nis = np.r_[np.ones(50), np.full(10, 100.0)]
    out = finish_output(params, _cols(nis), alpha, gated, q, q)
    assert not any(w.startswith("NIS mean") for w in out.warnings)
    assert any(w.startswith("10 of 60 fix(es) failed the innovation gate") for w in out.warnings)


def test_the_pinning_warning_with_two_epochs_and_on_its_threshold() -> None:
    params = make_params(a_grid=np.array([-0.125, 0.0, 0.125]))
    assert grid_pinning_warning(params, np.zeros(2)) is not None  # Q_a 0 after the first
    # sqrt(Q_a) exactly spacing / PINNING_SPACING_FACTOR (0.125 / 4 = 2^-5): not below it.
    assert params.grid_spacing / PINNING_SPACING_FACTOR == 2.0**-5
    assert grid_pinning_warning(params, np.full(5, 2.0**-10)) is None
    assert grid_pinning_warning(params, np.full(5, 2.0**-10 * 0.99)) is not None


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"a_grid": np.array([0.0, math.nan])}, "ZsbParams.a_grid must be finite"),
        ({"a_grid": np.array([0.0, 0.0])}, "ZsbParams.a_grid must be strictly ascending"),
        ({"a_grid": np.array([0.01, 0.0])}, "ZsbParams.a_grid must be strictly ascending"),
        ({"a_grid": np.array([-1.0, 0.0])}, "ZsbParams.a_grid needs 1 + a > 0, got a = -1.0"),
        (
            {"a_grid": np.zeros((2, 2))},
            "ZsbParams.a_grid must be a non-empty 1-D array, got (2, 2)",
        ),
        ({"h0_m": math.inf}, "ZsbParams.h0_m must be finite, got inf"),
        ({"a_init": -1.0}, "ZsbParams.a_init must be finite with 1 + a > 0, got -1.0"),
        ({"a_init": math.nan}, "ZsbParams.a_init must be finite with 1 + a > 0, got nan"),
        ({"b_init_m": math.inf}, "ZsbParams.b_init_m must be finite or None, got inf"),
        ({"form": "kalman"}, "ZsbParams.form must be one of ('moving', 'paper'), got 'kalman'"),
        ({"p_a_init": -1e-6}, "ZsbParams.p_a_init must be a finite variance >= 0, got -1e-06"),
        ({"gps_tau_s": -1.0}, "ZsbParams.gps_tau_s must be a finite variance >= 0, got -1.0"),
        ({"gps_share": 1.0}, "ZsbParams.gps_share must be in [0, 1), got 1.0"),
        ({"gps_share": 1.5}, "ZsbParams.gps_share must be in [0, 1), got 1.5"),
        ({"gps_share": -0.1}, "ZsbParams.gps_share must be in [0, 1), got -0.1"),
        ({"node_span": 0.0}, "ZsbParams.node_span must be > 0, got 0.0"),
        ({"node_span": -2.0}, "ZsbParams.node_span must be > 0, got -2.0"),
        ({"reacquire_fixes": -1}, "ZsbParams.reacquire_fixes must be >= 0, got -1"),
        ({"nis_gate": -1.0}, "ZsbParams.nis_gate must be a finite variance >= 0, got -1.0"),
    ],
)
def test_params_name_the_field_and_the_value(over: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        make_params(**over)


def test_params_accept_the_edges_of_their_ranges() -> None:
    params = make_params(
        a_grid=[-0.5, 0, 1],  # ints: stored as float64
        a_init=-0.999,
        p_a_init=0.0,
        gps_tau_s=0.0,
        gps_share=0.0,
        node_span=0.5,
        reacquire_fixes=0,
        r_o_m2=0.0,
    )
    assert params.a_grid.dtype == np.float64 and params.a_grid.tolist() == [-0.5, 0.0, 1.0]
    assert params.p_a_prior == 0.0
    assert make_params(p_a_init=2e-4, gps_share=0.999).p_a_prior == 2e-4
    assert make_params(a_grid=[0]).a_grid.dtype == np.float64  # one candidate: no order


def test_writable_f64_gives_the_compiled_kernels_one_layout() -> None:
    read_only = np.arange(6.0)
    read_only.setflags(write=False)
    strided = np.arange(12.0)[::2]
    for given in (read_only, strided, np.arange(6)):
        got = writable_f64(given)
        assert got.dtype == np.float64 and got.flags.writeable and got.flags.c_contiguous
        assert got.tolist() == np.asarray(given, dtype=np.float64).tolist()
        assert not np.shares_memory(got, given)
    plain = np.zeros(3)
    assert writable_f64(plain) is plain  # already the layout: no copy
