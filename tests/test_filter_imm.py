"""Tests of the IMM over the hypothesis grid (algorithm.md §5).

The numpy form (``zsb_replay.filter.imm``) and the compiled one (``_compiled_imm``) are
both held to a plain-loop implementation at every fix, to 1e-12.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable

import numpy as np
import pytest
from row_reference import held_rows

from zsb_replay.filter import FixInputs, ImmOutput, ZsbParams, imm_filter, imm_rows, zsb_filter
from zsb_replay.filter.imm import cell_masses, prior_a_var, transition_matrix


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


def _cell_mass(lo: float, hi: float) -> float:
    """Mass of the standard normal on [lo, hi], in the tail that keeps relative accuracy."""

    def q(z: float) -> float:  # upper tail probability
        return 0.5 * math.erfc(z / math.sqrt(2.0))

    if lo >= 0.0:
        return q(lo) - q(hi)
    if hi <= 0.0:
        return q(-hi) - q(-lo)
    return 1.0 - q(-lo) - q(hi)


def _plain_cells(grid: list[float], mean: float, var: float) -> list[float]:
    """Mass of N(mean, var) on each candidate's cell (edges halfway, outer cells to inf)."""
    m = len(grid)
    edges = [-math.inf] + [(grid[i] + grid[i + 1]) / 2 for i in range(m - 1)] + [math.inf]
    if var == 0.0:
        near = min(range(m), key=lambda i: abs(grid[i] - mean))
        return [1.0 if i == near else 0.0 for i in range(m)]
    sd = math.sqrt(var)
    return [_cell_mass((edges[i] - mean) / sd, (edges[i + 1] - mean) / sd) for i in range(m)]


def _plain_imm(params: ZsbParams, fixes: FixInputs) -> dict[str, list]:
    """The IMM of algorithm.md §5 written per hypothesis with lists and math."""
    grid = [float(g) for g in params.a_grid]
    m = len(grid)
    h0 = params.h0_m
    p_a = getattr(params, "p_a_init", None)
    if p_a is None:
        p_a = (grid[-1] - grid[0]) ** 2 / 12.0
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
            c = _plain_cells(grid, a0, p_a + q_a)
            b_mix = [b0] * m
            p_mix = [params.p_b_init_m2] * m
        else:
            # t[i][j]: from cell j to cell i.
            columns = [_plain_cells(grid, grid[j], q_a) for j in range(m)]
            t = [[columns[j][i] for j in range(m)] for i in range(m)]
            c = [sum(t[i][j] * mu[j] for j in range(m)) for i in range(m)]
            b_mix, p_mix = [], []
            for i in range(m):
                if c[i] == 0.0:
                    b_mix.append(b[i])
                    p_mix.append(p[i])
                    continue
                wi = [t[i][j] * mu[j] / c[i] for j in range(m)]
                bi = sum(wi[j] * b[j] for j in range(m))
                b_mix.append(bi)
                p_mix.append(sum(wi[j] * (p[j] + (b[j] - bi) ** 2) for j in range(m)))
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


def _compiled_imm() -> Callable[[ZsbParams, FixInputs], ImmOutput]:
    pytest.importorskip("numba")
    from zsb_replay.filter._compiled_imm import imm_filter_compiled

    return imm_filter_compiled


def _form(name: str) -> Callable[[ZsbParams, FixInputs], ImmOutput]:
    return imm_filter if name == "numpy" else _compiled_imm()


FORMS = ["numpy", "compiled"]


def assert_matches_plain(out: ImmOutput, want: dict[str, list]) -> None:
    """Every output at every fix to 1e-12 (relative to the output's scale)."""
    for name in ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m"):
        ref = np.array(want[name])
        scale = float(np.max(np.abs(ref)))
        np.testing.assert_allclose(getattr(out, name), ref, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(out.mu, np.array(want["mu"]), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(
    ("b_init", "first_dt", "q_a_per_s", "m"),
    [
        (None, 0.0, 2e-5, 15),
        (50.0, 0.0, 2e-5, 15),
        (None, 3.0, 2e-5, 15),
        (None, 0.0, 2.5e-8, 41),  # the default Q_a: sqrt(Q_a) ~ 1e-4 against 2.5e-3 spacing
        (None, 0.0, 0.0, 9),  # no transitions at all (only the spread prior)
        (None, 0.0, 1e-3, 7),  # sqrt(Q_a) far above the spacing: T spreads over every cell
    ],
)
def test_matches_a_plain_loop(
    form: str, b_init: float | None, first_dt: float, q_a_per_s: float, m: int
) -> None:
    rng = np.random.default_rng(31)
    params = _params(
        b_init_m=b_init,
        a_init=0.012,
        q_a_per_s=q_a_per_s,
        q_a_per_m=q_a_per_s / 100.0,
        a_grid=ZsbParams.make_grid(-0.05, 0.05, m),
    )
    fixes = _random_fixes(rng, 120)
    dt = fixes.dt_s.copy()
    dt[0] = first_dt  # Q_a > 0 at the first fix: it widens the prior on a
    fixes = FixInputs(fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, dt, fixes.dl_m)
    out = _form(form)(params, fixes)
    assert_matches_plain(out, _plain_imm(params, fixes))
    assert out.mu.shape == (120, m)
    # The filter did move between hypotheses (not a trivial one-hot run).
    assert np.max(out.a_var) > 1e-6


def test_transition_is_the_normal_integrated_over_each_cell() -> None:
    """T[i, j] = P(cell i | from a_j): the normal's mass between the halfway edges, the
    outer cells to +-inf; not the density sampled at the grid points and normalised."""
    spacing = 0.01
    grid = np.array([-spacing, 0.0, spacing])
    sd = spacing / 2.0  # the edges at +-1 sd and +-3 sd from the middle candidate
    t = transition_matrix(grid, sd * sd)
    phi = lambda z: 0.5 * math.erfc(-z / math.sqrt(2.0))  # noqa: E731
    assert t[1, 1] == pytest.approx(phi(1.0) - phi(-1.0), rel=1e-14)  # 0.6827
    assert t[2, 1] == pytest.approx(1.0 - phi(1.0), rel=1e-14)  # outer cell to +inf
    assert t[0, 0] == pytest.approx(phi(1.0), rel=1e-14)  # from the bottom cell
    assert t[1, 0] == pytest.approx(phi(3.0) - phi(1.0), rel=1e-14)
    assert t[2, 0] == pytest.approx(1.0 - phi(3.0), rel=1e-12)
    np.testing.assert_allclose(t.sum(axis=0), 1.0, rtol=0, atol=1e-15)  # columns: from j
    # A realistic Q_a (sqrt ~ 1e-4 against a 2.5e-3 spacing) still lets a move: the
    # neighbour's mass is tiny but not 0, where the sampled density gives exp(-312).
    grid = ZsbParams.make_grid(-0.05, 0.05, 41)
    t = transition_matrix(grid, 1e-8)
    assert t[21, 20] == pytest.approx(0.5 * math.erfc(0.00125 / math.sqrt(2e-8)), rel=1e-10)
    assert t[21, 20] > 1e-40
    assert 0.0 < t[22, 20] < 1e-300  # erfc(26.5)
    assert t[23, 20] == 0.0  # erfc(44.2) underflows: exactly 0, as the compiled band skips


def test_zero_q_a_gives_identity_transitions() -> None:
    grid = ZsbParams.make_grid(-0.05, 0.05, 11)
    np.testing.assert_array_equal(transition_matrix(grid, 0.0), np.eye(11))
    t = transition_matrix(grid, 1e-4)
    assert t[5, 5] > t[6, 5] > t[7, 5] > 0.0
    assert t[6, 5] == pytest.approx(t[4, 5], rel=1e-12)


def test_initial_mode_probabilities_spread_over_the_prior() -> None:
    """At the first fix the modes start from the prior on a integrated over the cells (the
    variance of a uniform prior on the grid's span), not one-hot at init.a."""
    grid = ZsbParams.make_grid(-0.05, 0.05, 11)
    masses = cell_masses(grid, 0.0, 0.1**2 / 12.0)
    assert masses.sum() == pytest.approx(1.0, rel=1e-15)
    assert masses[0] == pytest.approx(0.5 * math.erfc(0.045 / math.sqrt(2 * 0.1**2 / 12)))
    assert masses.min() > 0.05  # spread over every cell
    np.testing.assert_array_equal(cell_masses(grid, 0.013, 0.0), np.eye(11)[6])  # 0 var
    params = _params(a_grid=grid)
    assert prior_a_var(params) == pytest.approx(0.1**2 / 12.0, rel=1e-15)
    # A first fix that cannot tell the modes apart (the GPS at h0, so z_ref - h0 = 0, and
    # R_ref = 0: every r_i = 0 and S_i equal) leaves mu at the prior's masses.
    fixes = FixInputs(*(np.array([v]) for v in (600.0, 20.0, 0.0, 0.0, 0.0)))
    for form in FORMS:
        np.testing.assert_allclose(_form(form)(params, fixes).mu[0], masses, rtol=1e-13)


@pytest.mark.parametrize("form", FORMS)
def test_a_is_learnt_with_the_default_q_a(form: str) -> None:
    """With the default (physical) Q_a the old grid-sampled, one-hot IMM stayed on
    a_init; spread over the cells it finds the true scale factor from the climbs."""
    rng = np.random.default_rng(37)
    n = 600
    h = 600.0 + 800.0 * np.sin(np.arange(n) / 60.0)
    dt = np.full(n, 1.0)
    dt[0] = 0.0
    fixes = FixInputs(
        z_baro_m=1.02 * h + 12.0 + rng.normal(0.0, 0.5, n),
        z_ref_m=h + rng.normal(0.0, 2.0, n),
        r_ref_m2=np.full(n, 4.0),
        dt_s=dt,
        dl_m=dt * 10.0,
    )
    params = _params(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, 41),
        q_a_per_s=2.5e-8,
        q_a_per_m=1e-9,
        h0_m=0.0,
    )
    out = _form(form)(params, fixes)
    assert abs(out.a[-1] - 0.02) < 0.003
    assert out.b_m[-1] == pytest.approx(12.0, abs=3.0)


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


@pytest.mark.parametrize("form", FORMS)
def test_single_hypothesis_is_the_scalar_kf_and_the_zsb(form: str) -> None:
    rng = np.random.default_rng(33)
    params = _params(a_grid=np.array([0.02]), a_init=0.02)
    fixes = _random_fixes(rng, 200)
    imm = _form(form)(params, fixes)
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


@pytest.mark.parametrize("form", FORMS)
def test_unreachable_hypotheses_stay_finite(form: str) -> None:
    # sqrt(Q_a) far below the spacing and sharp fixes: the modes far from the data fall
    # to mu = 0 and the walk cannot bring them back (c_j = 0).
    params = _params(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, 101),
        q_a_per_s=1e-9,
        q_a_per_m=0.0,
        q_b_per_s=0.0,
        q_b_per_m=0.0,
        r_o_m2=0.01,
    )
    rng = np.random.default_rng(35)
    n = 100
    h = 600.0 + 500.0 * np.sin(np.arange(n) / 30.0)
    dt = np.ones(n)
    dt[0] = 0.0
    fixes = FixInputs(
        z_baro_m=20.0 + 1.02 * (h - 20.0) + 12.0 + rng.normal(0.0, 0.1, n),
        z_ref_m=h + rng.normal(0.0, 0.1, n),
        r_ref_m2=np.full(n, 0.01),
        dt_s=dt,
        dl_m=dt * 10.0,
    )
    out = _form(form)(params, fixes)
    assert np.any(out.mu == 0.0)
    assert np.all(np.isfinite(out.mu))
    np.testing.assert_allclose(out.mu.sum(axis=1), 1.0, atol=1e-13)
    assert np.all(np.isfinite(out.p_b_m2))
    assert_matches_plain(out, _plain_imm(params, fixes))


@pytest.mark.parametrize("form", FORMS)
def test_rows_and_errors(form: str) -> None:
    filt = _form(form)
    rng = np.random.default_rng(36)
    params = _params(b_init_m=5.0)
    fixes = _random_fixes(rng, 30)
    out = filt(params, fixes)
    fix_t = np.cumsum(fixes.dt_s) + 2.0
    row_t = np.arange(0.0, fix_t[-1] + 2.0, 0.5)
    fix_row = np.searchsorted(row_t, fix_t).astype(np.int64)
    z = np.interp(row_t, fix_t, fixes.z_baro_m)
    args = (fix_t, fix_row, fixes.dt_s, fixes.dl_m, row_t, z)
    rows = imm_rows(params, out, *args)
    est = tuple(list(map(float, v)) for v in (out.a, out.a_var, out.b_m, out.p_b_m2, out.cov_ab_m))
    plain = (list(fix_t), [int(r) for r in fix_row], list(fixes.dt_s), list(fixes.dl_m),
             list(row_t), list(z))  # fmt: skip
    ref = held_rows(params, est, *plain, prior=(0.0, 0.0, 5.0, 100.0))  # type: ignore[arg-type]
    for attr, key in (("a", "a"), ("a_var", "av"), ("b_m", "b"), ("b_var_m2", "bv"),
                      ("cov_ab_m", "c"), ("h_m", "h"), ("h_std_m", "hs")):  # fmt: skip
        want = np.asarray(ref[key])
        np.testing.assert_allclose(
            getattr(rows, attr), want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)),
            err_msg=attr,
        )  # fmt: skip
    assert fix_row[0] > 0  # rows before the first fix exist
    assert rows.b_m[0] == 5.0  # before the first fix: the prior
    assert rows.fix_index[-1] == 29
    empty = filt(params, FixInputs(*(np.empty(0),) * 5))
    assert empty.mu.shape == (0, 15)
    bad = FixInputs(fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, -fixes.dt_s, fixes.dl_m)
    with pytest.raises(ValueError, match="dt_s must be finite and >= 0"):
        filt(params, bad)
    no_noise = _params(r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0)
    zero_r = FixInputs(fixes.z_baro_m, fixes.z_ref_m, 0 * fixes.r_ref_m2, fixes.dt_s, fixes.dl_m)
    with pytest.raises(ValueError, match="innovation variance is not positive"):
        filt(no_noise, zero_r)


def test_prior_a_var_is_p_a_init_or_the_uniform_prior_on_the_grid() -> None:
    grid = ZsbParams.make_grid(-0.03, 0.05, 9)
    assert prior_a_var(_params(a_grid=grid, p_a_init=2e-4)) == 2e-4
    assert prior_a_var(_params(a_grid=grid, p_a_init=None)) == pytest.approx(
        0.08**2 / 12.0, rel=1e-12
    )


def test_zero_variance_on_a_cell_edge_puts_the_mass_on_the_lower_candidate() -> None:
    grid = np.array([-0.02, 0.0, 0.02, 0.04])
    for mean, cell in ((0.01, 1), (-0.01, 0), (0.03, 2), (0.011, 2)):
        masses = cell_masses(grid, mean, 0.0)  # 0.01 is halfway between 0 and 0.02: a tie
        np.testing.assert_array_equal(masses, np.eye(4)[cell])


def test_non_finite_gps_altitude_is_refused() -> None:
    from zsb_replay.filter.imm import check_imm_fixes

    ok = FixInputs(np.ones(3), np.ones(3), np.ones(3), np.ones(3), np.zeros(3))
    check_imm_fixes(ok)
    for field in ("z_baro_m", "z_ref_m"):
        bad = np.ones(3)
        bad[1] = math.nan
        with pytest.raises(ValueError, match=r"^FixInputs altitudes must be finite$"):
            check_imm_fixes(dataclasses.replace(ok, **{field: bad}))


def test_zero_innovation_variance_is_refused_with_its_message() -> None:
    no_noise = _params(r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0)
    # One fix: refused at it (not one fix later, where a NaN from 0 / 0 would also fail).
    fixes = FixInputs(np.full(1, 100.0), np.full(1, 90.0), np.zeros(1), np.zeros(1), np.zeros(1))
    with pytest.raises(
        ValueError,
        match=r"^IMM innovation variance is not positive \(P, R_o and R_ref are all 0\)$",
    ):
        imm_filter(no_noise, fixes)


def test_unreachable_modes_and_a_wild_fix_raise_no_floating_point_warning() -> None:
    # log(0) for the modes the walk cannot reach is -inf by design (divide ignored), and a
    # fix 2 km off (every mode's log-likelihood near -1e5) must still normalise: the weights
    # are exp(log_mu - max log_mu).
    params = _params(a_grid=ZsbParams.make_grid(-0.05, 0.05, 101), q_a_per_s=1e-9, q_a_per_m=0.0)
    rng = np.random.default_rng(37)
    fixes = _random_fixes(rng, 80)
    z_ref = fixes.z_ref_m.copy()
    z_ref[40] += 2000.0
    wild = FixInputs(fixes.z_baro_m, z_ref, fixes.r_ref_m2, fixes.dt_s, fixes.dl_m)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = imm_filter(params, wild)
    assert np.all(np.isfinite(out.mu)) and np.any(out.mu == 0.0)
    np.testing.assert_allclose(out.mu.sum(axis=1), 1.0, atol=1e-13)
    assert_matches_plain(out, _plain_imm(params, wild))


def test_an_imm_output_has_one_row_per_fix() -> None:
    fixes = _random_fixes(np.random.default_rng(38), 12)
    assert len(imm_filter(_params(), fixes)) == 12
