"""Tests of the IMM over the hypothesis grid (zsb_replay.filter.imm)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zsb_replay.filter import FixInputs, ZsbParams, imm_filter, imm_rows, zsb_filter
from zsb_replay.filter.compensate import hold_rows
from zsb_replay.filter.imm import transition_matrix


def _params(**kw: object) -> ZsbParams:
    base = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 15),
        "q_a_per_m": 1e-8,
        "q_a_per_s": 2e-5,
        "q_b_per_m": 1e-4,
        "q_b_per_s": 0.02,
        "r_o_m2": 0.25,
        "h0_m": 20.0,
    }
    base.update(kw)
    return ZsbParams(**base)  # type: ignore[arg-type]


def _random_fixes(rng: np.random.Generator, n: int, *, jitter: bool = True) -> FixInputs:
    h = 600.0 + 500.0 * np.sin(np.arange(n) / 30.0) + rng.normal(0.0, 5.0, n)
    dt = rng.uniform(0.5, 2.0, n) if jitter else np.ones(n)
    dt[0] = 0.0
    return FixInputs(
        z_baro_m=20.0 + 1.02 * (h - 20.0) + 12.0 + rng.normal(0.0, 0.5, n),
        z_ref_m=h + rng.normal(0.0, 2.5, n),
        r_ref_m2=rng.uniform(4.0, 9.0, n),
        dt_s=dt,
        dl_m=dt * rng.uniform(5.0, 20.0, n),
    )


def _plain_imm(params: ZsbParams, fixes: FixInputs) -> dict[str, list]:
    """The IMM written per hypothesis with lists and math."""
    grid = [float(g) for g in params.a_grid]
    m = len(grid)
    h0 = params.h0_m
    out: dict[str, list] = {k: [] for k in ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "mu")}
    b = [0.0] * m
    p = [0.0] * m
    mu = [0.0] * m
    for k in range(len(fixes)):
        dt, dl = float(fixes.dt_s[k]), float(fixes.dl_m[k])
        q_a = params.q_a_per_m * dl + params.q_a_per_s * dt
        q_b = params.q_b_per_m * dl + params.q_b_per_s * dt
        zb = float(fixes.z_baro_m[k]) - h0
        zr = float(fixes.z_ref_m[k]) - h0
        if k == 0:
            a0 = params.a_init
            b0 = zb - (1 + a0) * zr if params.b_init_m is None else params.b_init_m
            if q_a > 0:
                w = [math.exp(-0.5 * (g - a0) ** 2 / q_a) for g in grid]
                c = [x / sum(w) for x in w]
            else:
                j0 = min(range(m), key=lambda j: abs(grid[j] - a0))
                c = [1.0 if j == j0 else 0.0 for j in range(m)]
            b_mix = [b0] * m
            p_mix = [params.p_b_init_m2] * m
        else:
            if q_a > 0:
                t = []
                for i in range(m):
                    row = [math.exp(-0.5 * (grid[j] - grid[i]) ** 2 / q_a) for j in range(m)]
                    t.append([x / sum(row) for x in row])
            else:
                t = [[1.0 if i == j else 0.0 for j in range(m)] for i in range(m)]
            c = [sum(t[i][j] * mu[i] for i in range(m)) for j in range(m)]
            b_mix, p_mix = [], []
            for j in range(m):
                if c[j] == 0.0:
                    b_mix.append(b[j])
                    p_mix.append(p[j])
                    continue
                wj = [t[i][j] * mu[i] / c[j] for i in range(m)]
                bj = sum(wj[i] * b[i] for i in range(m))
                b_mix.append(bj)
                p_mix.append(sum(wj[i] * (p[i] + (b[i] - bj) ** 2) for i in range(m)))
        log_mu = []
        for j in range(m):
            pp = p_mix[j] + q_b
            rm = params.r_o_m2 + (1 + grid[j]) ** 2 * float(fixes.r_ref_m2[k])
            s = pp + rm
            r = (zb - (1 + grid[j]) * zr) - b_mix[j]
            b[j] = b_mix[j] + pp / s * r
            p[j] = pp - pp / s * pp
            lc = math.log(c[j]) if c[j] > 0 else -math.inf
            log_mu.append(-0.5 * (math.log(2 * math.pi * s) + r * r / s) + lc)
        top = max(log_mu)
        e = [math.exp(x - top) for x in log_mu]
        mu = [x / sum(e) for x in e]
        a = sum(mu[j] * grid[j] for j in range(m))
        bb = sum(mu[j] * b[j] for j in range(m))
        out["a"].append(a)
        out["a_var"].append(sum(mu[j] * (grid[j] - a) ** 2 for j in range(m)))
        out["b_m"].append(bb)
        out["p_b_m2"].append(sum(mu[j] * (p[j] + (b[j] - bb) ** 2) for j in range(m)))
        out["cov_ab_m"].append(sum(mu[j] * (grid[j] - a) * (b[j] - bb) for j in range(m)))
        out["mu"].append(list(mu))
    return out


@pytest.mark.parametrize(
    ("b_init", "first_dt"),
    [(None, 0.0), (50.0, 0.0), (None, 3.0)],
)
def test_matches_a_plain_loop(b_init: float | None, first_dt: float) -> None:
    rng = np.random.default_rng(31)
    params = _params(b_init_m=b_init, a_init=0.012)
    fixes = _random_fixes(rng, 120)
    dt = fixes.dt_s.copy()
    dt[0] = first_dt  # Q_a > 0 at the first fix: the ZSB's transition prior from a_init
    fixes = FixInputs(fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, dt, fixes.dl_m)
    out = imm_filter(params, fixes)
    want = _plain_imm(params, fixes)
    for name in ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m"):
        ref = np.array(want[name])
        scale = float(np.max(np.abs(ref)))
        np.testing.assert_allclose(getattr(out, name), ref, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(out.mu, np.array(want["mu"]), rtol=1e-12, atol=1e-13)
    assert out.mu.shape == (120, 15)
    # The filter did move between hypotheses (not a trivial one-hot run).
    assert np.max(out.a_var) > 1e-6


def test_mu_sums_to_one_and_is_a_probability() -> None:
    rng = np.random.default_rng(32)
    params = _params(a_grid=ZsbParams.make_grid(-0.05, 0.05, 201), q_a_per_s=1e-6)
    out = imm_filter(params, _random_fixes(rng, 300, jitter=False))
    np.testing.assert_allclose(out.mu.sum(axis=1), 1.0, rtol=0, atol=1e-13)
    assert np.all(out.mu >= 0.0)
    assert np.all(np.isfinite(out.b_m))
    assert np.all(out.a_var >= 0.0)
    assert np.all(out.p_b_m2 > 0.0)
    # Mixture moments agree with mu.
    np.testing.assert_allclose(out.a, out.mu @ params.a_grid, rtol=1e-12)


def test_single_hypothesis_is_the_scalar_kf_and_the_zsb() -> None:
    rng = np.random.default_rng(33)
    params = _params(a_grid=np.array([0.02]), a_init=0.02)
    fixes = _random_fixes(rng, 200)
    imm = imm_filter(params, fixes)
    zsb = zsb_filter(params, fixes)
    np.testing.assert_allclose(imm.b_m, zsb.b_m, rtol=1e-13)
    np.testing.assert_allclose(imm.p_b_m2, zsb.p_b_m2, rtol=1e-13)
    np.testing.assert_array_equal(imm.a, 0.02)
    np.testing.assert_array_equal(imm.mu, 1.0)
    # The scalar Kalman filter by hand.
    b = (fixes.z_baro_m[0] - 20.0) - 1.02 * (fixes.z_ref_m[0] - 20.0)
    p = params.p_b_init_m2
    for k in range(len(fixes)):
        p += params.q_b_per_m * fixes.dl_m[k] + params.q_b_per_s * fixes.dt_s[k]
        z = (fixes.z_baro_m[k] - 20.0) - 1.02 * (fixes.z_ref_m[k] - 20.0)
        s = p + params.r_o_m2 + 1.02**2 * fixes.r_ref_m2[k]
        b += p / s * (z - b)
        p -= p * p / s
    assert imm.b_m[-1] == pytest.approx(b, rel=1e-12)
    assert imm.p_b_m2[-1] == pytest.approx(p, rel=1e-12)


def test_zero_q_a_gives_identity_transitions() -> None:
    grid = ZsbParams.make_grid(-0.05, 0.05, 11)
    np.testing.assert_array_equal(transition_matrix(grid, 0.0), np.eye(11))
    t = transition_matrix(grid, 1e-4)
    np.testing.assert_allclose(t.sum(axis=1), 1.0, rtol=1e-15)
    assert t[5, 5] > t[5, 6] > t[5, 7] > 0.0
    assert t[5, 6] == pytest.approx(t[5, 4], rel=1e-12)
    # Q_a = 0 at every fix: mu stays on the candidate nearest a_init, like the ZSB.
    params = _params(a_grid=grid, q_a_per_m=0.0, q_a_per_s=0.0, a_init=0.013)
    fixes = _random_fixes(np.random.default_rng(34), 60)
    imm = imm_filter(params, fixes)
    zsb = zsb_filter(params, fixes)
    np.testing.assert_array_equal(imm.mu[:, 6], 1.0)  # grid[6] = 0.01
    np.testing.assert_array_equal(imm.a, zsb.a)
    np.testing.assert_allclose(imm.b_m, zsb.b_m, rtol=1e-13)
    np.testing.assert_allclose(imm.p_b_m2, zsb.p_b_m2, rtol=1e-13)


def test_unreachable_hypotheses_stay_finite() -> None:
    # sqrt(Q_a) far below the spacing: c_j underflows to 0 away from the current mode.
    params = _params(a_grid=ZsbParams.make_grid(-0.05, 0.05, 101), q_a_per_s=1e-9)
    out = imm_filter(params, _random_fixes(np.random.default_rng(35), 100))
    assert np.any(out.mu == 0.0)
    assert np.all(np.isfinite(out.mu))
    np.testing.assert_allclose(out.mu.sum(axis=1), 1.0, atol=1e-13)
    assert np.all(np.isfinite(out.p_b_m2))


def test_rows_and_errors() -> None:
    rng = np.random.default_rng(36)
    params = _params(b_init_m=5.0)
    fixes = _random_fixes(rng, 30)
    out = imm_filter(params, fixes)
    fix_t = np.cumsum(fixes.dt_s) + 2.0
    row_t = np.arange(0.0, fix_t[-1] + 2.0, 0.5)
    fix_row = np.searchsorted(row_t, fix_t).astype(np.int64)
    z = np.interp(row_t, fix_t, fixes.z_baro_m)
    args = (fix_t, fix_row, fixes.dt_s, fixes.dl_m, row_t, z)
    rows = imm_rows(params, out, *args)
    est = (out.a, out.a_var, out.b_m, out.p_b_m2, out.cov_ab_m)
    ref = hold_rows(params, est, *args, prior=(0.0, 0.0, 5.0, 100.0))
    np.testing.assert_array_equal(rows.h_m, ref.h_m)
    np.testing.assert_array_equal(rows.h_std_m, ref.h_std_m)
    assert rows.b_m[0] == 5.0  # before the first fix: the prior
    assert rows.fix_index[-1] == 29
    empty = imm_filter(params, FixInputs(*(np.empty(0),) * 5))
    assert empty.mu.shape == (0, 15)
    bad = FixInputs(fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, -fixes.dt_s, fixes.dl_m)
    with pytest.raises(ValueError, match="dt_s must be finite and >= 0"):
        imm_filter(params, bad)
    no_noise = _params(r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0)
    zero_r = FixInputs(fixes.z_baro_m, fixes.z_ref_m, 0 * fixes.r_ref_m2, fixes.dt_s, fixes.dl_m)
    with pytest.raises(ValueError, match="innovation variance is not positive"):
        imm_filter(no_noise, zero_r)
