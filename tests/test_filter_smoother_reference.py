"""The RTS smoother against a plain-loop reference (algorithm.md §7), both forms, to 1e-12.

The reference below is written from the contract alone, in scalar Python: lists for the
3 x 3 matrices, a Gauss-Jordan inverse over the states whose one-step variance is not zero
(the contract's pseudo-inverse, so e without a correlated share passes through), the process
noise and the Gauss-Markov factor from their formulas, and the rows walked one at a time.
It shares no code with :mod:`zsb_replay.filter.smoother` beyond the forward pass it smooths
(the rows' plain loop is in ``row_reference.py``, shared with the KF2 and IMM tests).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from row_reference import interpolated_rows

from zsb_replay.filter import FixInputs, ZsbParams, run_zsb_filter, smooth_rows, zsb_smooth

Mat = list[list[float]]
TOL = 1e-12


# --------------------------------------------------------------------------- plain loops


def _zeros() -> Mat:
    return [[0.0] * 3 for _ in range(3)]


def _inverse_on(p: Mat, active: list[int]) -> Mat:
    """Inverse of p restricted to the active states (zero elsewhere), by Gauss-Jordan."""
    m = len(active)
    aug = [[p[active[i]][active[j]] for j in range(m)] + [float(i == j) for j in range(m)]
           for i in range(m)]  # fmt: skip
    for col in range(m):
        piv = max(range(col, m), key=lambda r: abs(aug[r][col]))
        aug[col], aug[piv] = aug[piv], aug[col]
        d = aug[col][col]
        aug[col] = [v / d for v in aug[col]]
        for r in range(m):
            if r != col:
                f = aug[r][col]
                aug[r] = [vr - f * vc for vr, vc in zip(aug[r], aug[col], strict=True)]
    out = _zeros()
    for i in range(m):
        for j in range(m):
            out[active[i]][active[j]] = aug[i][m + j]
    return out


def _forward_state(fwd: object, k: int) -> tuple[list[float], Mat]:
    """(a, b, e) and its covariance after fix k, as the forward pass left them."""
    cov = getattr(fwd, "state_cov", None)
    if cov is not None:
        e = float(fwd.gps_err_m[k])  # type: ignore[attr-defined]
        return [float(fwd.a[k]), float(fwd.b_m[k]), e], [  # type: ignore[attr-defined]
            [float(cov[k][i][j]) for j in range(3)] for i in range(3)
        ]
    s = _zeros()
    s[0][0] = float(fwd.a_var[k])  # type: ignore[attr-defined]
    s[0][1] = s[1][0] = float(fwd.cov_ab_m[k])  # type: ignore[attr-defined]
    s[1][1] = float(fwd.p_b_m2[k])  # type: ignore[attr-defined]
    return [float(fwd.a[k]), float(fwd.b_m[k]), 0.0], s  # type: ignore[attr-defined]


def _interval(params: ZsbParams, fixes: FixInputs, k: int, moving: bool) -> tuple[float, Mat]:
    """phi and Q of the interval that ends at fix k (algorithm.md §1, §8)."""
    dt, dl = float(fixes.dt_s[k]), float(fixes.dl_m[k])
    q = _zeros()
    q[0][0] = params.q_a_per_s * dt + params.q_a_per_m * dl
    q[1][1] = params.q_b_per_s * dt + params.q_b_per_m * dl
    phi = 0.0
    if moving and params.gps_share > 0.0 and params.gps_tau_s > 0.0:
        phi = math.exp(-dt / params.gps_tau_s)
        q[2][2] = (1.0 - phi * phi) * params.gps_share * float(fixes.r_ref_m2[k])
    return phi, q


def reference_rts(
    params: ZsbParams, fixes: FixInputs, fwd: object
) -> tuple[list[list[float]], list[Mat]]:
    """Smoothed (a, b, e) means and covariances at every fix, one fix and one entry at a time."""
    n = len(fixes)
    moving = getattr(fwd, "state_cov", None) is not None
    states = [_forward_state(fwd, k) for k in range(n)]
    x_s = [list(states[k][0]) for k in range(n)]
    s_s = [[list(r) for r in states[k][1]] for k in range(n)]
    reacquired = getattr(fwd, "reacquired", None)
    for k in range(n - 2, -1, -1):
        if reacquired is not None and bool(reacquired[k + 1]):
            continue
        x_k, s_k = states[k]
        phi, q = _interval(params, fixes, k + 1, moving)
        f = [1.0, 1.0, phi]
        p_pred = [[f[i] * s_k[i][j] * f[j] + q[i][j] for j in range(3)] for i in range(3)]
        top = max(p_pred[i][i] for i in range(3))
        active = [i for i in range(3) if p_pred[i][i] > 1e-13 * top]
        p_inv = _inverse_on(p_pred, active)
        g = [[sum(s_k[i][c] * f[c] * p_inv[c][j] for c in range(3)) for j in range(3)]
             for i in range(3)]  # fmt: skip
        d = [x_s[k + 1][i] - f[i] * x_k[i] for i in range(3)]
        x_s[k] = [x_k[i] + sum(g[i][j] * d[j] for j in range(3)) for i in range(3)]
        dm = [[s_s[k + 1][i][j] - p_pred[i][j] for j in range(3)] for i in range(3)]
        new = _zeros()
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for c in range(3):
                    for r in range(3):
                        acc += g[i][c] * dm[c][r] * g[j][r]
                new[i][j] = s_k[i][j] + acc
        for i in range(3):
            for j in range(i + 1, 3):
                new[i][j] = new[j][i] = 0.5 * (new[i][j] + new[j][i])
            new[i][i] = max(new[i][i], 0.0)
        s_s[k] = new
    return x_s, s_s


# --------------------------------------------------------------------------- fixtures


def _params(form: str, **kw: object) -> ZsbParams:
    base: dict[str, object] = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 101 if form == "paper" else 9),
        "q_a_per_m": 1e-9,
        "q_a_per_s": 1e-6 if form == "paper" else 2e-7,  # the paper form's a moves
        "q_b_per_m": 1e-4,
        "q_b_per_s": 0.02,
        "r_o_m2": 0.25,
        "h0_m": 100.0,
        "form": form,
    }
    base.update(kw)
    return ZsbParams(**base)  # type: ignore[arg-type]


def _fixes(seed: int, n: int, *, jump_at: int | None = None) -> FixInputs:
    """A climbing, descending flight; speeds differ per interval (first != last)."""
    rng = np.random.default_rng(seed)
    h = 400.0 + np.cumsum(rng.normal(0.0, 15.0, n))
    dt = rng.uniform(0.2, 3.0, n)
    dt[0] = 0.0
    dt[n // 3] = 0.0  # two fixes at one time
    speed = rng.uniform(2.0, 25.0, n)
    z_ref = h + rng.normal(0.0, 2.0, n)
    if jump_at is not None:
        z_ref[jump_at:] += 60.0  # the GPS datum jumps: gated fixes, then a re-acquisition
    return FixInputs(
        z_baro_m=100.0 + 1.015 * (h - 100.0) + 12.0 + rng.normal(0.0, 0.5, n),
        z_ref_m=z_ref,
        r_ref_m2=rng.uniform(2.0, 9.0, n),
        dt_s=dt,
        dl_m=dt * speed,
    )


CASES = {
    "paper": (_params("paper", b_init_m=3.0), _fixes(1, 160)),
    "paper-gated": (_params("paper", nis_gate=9.0), _fixes(2, 160, jump_at=120)),
    "moving-white": (_params("moving"), _fixes(3, 160)),
    "moving-correlated": (_params("moving", gps_share=0.8, gps_tau_s=20.0), _fixes(4, 160)),
    # The paper form has no e: its GPS share and tau (set here) must not enter the smoother.
    "paper-share-ignored": (
        _params("paper", gps_share=0.6, gps_tau_s=0.8),
        _fixes(6, 120),
    ),
    "moving-short-tau": (_params("moving", gps_share=0.6, gps_tau_s=0.8), _fixes(7, 120)),
    "moving-two-fixes": (_params("moving", gps_share=0.8, gps_tau_s=20.0), _fixes(8, 2)),
    "moving-reacquired": (
        _params("moving", gps_share=0.5, gps_tau_s=30.0, nis_gate=25.0, reacquire_fixes=5),
        _fixes(5, 160, jump_at=90),
    ),
}


def _close(got: np.ndarray, ref: list[float], what: str, floor: float = 1e-300) -> None:
    """Equal to 1e-12 relative, or 1e-12 of the array's largest value (at least ``floor``)."""
    ref_arr = np.asarray(ref, dtype=np.float64)
    scale = max(float(np.max(np.abs(ref_arr))), floor)
    np.testing.assert_allclose(got, ref_arr, rtol=TOL, atol=TOL * scale, err_msg=what)


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("case", list(CASES))
def test_smoother_equals_plain_loop_at_every_fix(case: str) -> None:
    params, fixes = CASES[case]
    fwd = run_zsb_filter(params, fixes, "numpy")
    sm = zsb_smooth(params, fixes, fwd)
    x_ref, s_ref = reference_rts(params, fixes, fwd)
    n = len(fixes)
    for i, name in enumerate(("a", "b_m", "gps_err_m")):
        floor = 0.01 if name == "a" else 1.0  # a's scale is 1 % (a pinned at 0 is ~1e-18)
        _close(getattr(sm, name), [x_ref[k][i] for k in range(n)], f"{case}: {name}", floor)
    for i in range(3):
        for j in range(3):
            got = sm.state_cov[:, i, j]
            _close(got, [s_ref[k][i][j] for k in range(n)], f"{case}: cov[{i}][{j}]")
    _close(sm.a_var, [s_ref[k][0][0] for k in range(n)], f"{case}: a_var")
    _close(sm.b_var_m2, [s_ref[k][1][1] for k in range(n)], f"{case}: b_var")
    _close(sm.cov_ab_m, [s_ref[k][0][1] for k in range(n)], f"{case}: cov_ab")
    # The fixture exercises what it is named for: the smoother moves the inner fixes (not
    # those after a gated run, whose forward prior has nothing newer to learn from).
    assert np.mean(np.abs(sm.b_m[:-1] - fwd.b_m[:-1]) > 1e-6) > 0.5
    assert np.mean(np.abs(sm.cov_ab_m[:-1] - fwd.cov_ab_m[:-1]) > 0.0) > 0.5
    if case.endswith("correlated"):
        assert np.max(np.abs(sm.gps_err_m)) > 0.01
    if case == "moving-reacquired":
        assert fwd.reacquired is not None
        assert int(np.sum(fwd.reacquired)) >= 1


@pytest.mark.parametrize("case", list(CASES))
def test_smoothed_rows_equal_plain_loop_at_every_row(case: str) -> None:
    params, fixes = CASES[case]
    sm = zsb_smooth(params, fixes, run_zsb_filter(params, fixes, "numpy"))
    fix_t = np.cumsum(fixes.dt_s) + 7.0
    row_t = np.arange(0.0, fix_t[-1] + 9.0, 0.37)  # rows before the first and after the last
    fix_row = np.searchsorted(row_t, fix_t).astype(np.int64)
    z = np.interp(row_t, fix_t, fixes.z_baro_m) + np.sin(row_t)
    rows = smooth_rows(params, sm, fix_t, fix_row, fixes.dt_s, fixes.dl_m, row_t, z)
    est = tuple(list(map(float, v)) for v in (sm.a, sm.a_var, sm.b_m, sm.b_var_m2, sm.cov_ab_m))
    ref = interpolated_rows(
        params, est, list(fix_t), [int(r) for r in fix_row], list(fixes.dt_s),  # type: ignore[arg-type]
        list(fixes.dl_m), list(row_t), list(z),
    )  # fmt: skip
    for got, key in (
        (rows.a, "a"), (rows.a_var, "av"), (rows.b_m, "b"), (rows.b_var_m2, "bv"),
        (rows.cov_ab_m, "c"), (rows.h_m, "h"), (rows.h_std_m, "hs"),
    ):  # fmt: skip
        _close(got, ref[key], f"{case}: rows {key}")
    assert np.any(fix_row > 0) and row_t[-1] > fix_t[-1]
    assert rows.fix_index.dtype == np.int64


def test_rows_around_a_single_fix_grow_with_time_only() -> None:
    # One fix, dt = 0: no interval has a speed, so the distance term is 0 on both sides.
    params = _params("moving", q_b_per_m=0.5, q_a_per_m=1e-6)
    fixes = FixInputs(*(np.array([v]) for v in (612.0, 600.0, 4.0, 0.0, 0.0)))
    sm = zsb_smooth(params, fixes, run_zsb_filter(params, fixes, "numpy"))
    row_t = np.array([0.0, 2.0, 5.0, 9.0])
    fix_t = np.array([5.0])
    rows = smooth_rows(
        params, sm, fix_t, np.array([2], dtype=np.int64), fixes.dt_s, fixes.dl_m, row_t,
        np.full(4, 612.0),
    )  # fmt: skip
    est = tuple([float(v[0])] for v in (sm.a, sm.a_var, sm.b_m, sm.b_var_m2, sm.cov_ab_m))
    ref = interpolated_rows(params, est, [5.0], [2], [0.0], [0.0], list(row_t), [612.0] * 4)  # type: ignore[arg-type]
    _close(rows.b_var_m2, ref["bv"], "b_var")
    _close(rows.a_var, ref["av"], "a_var")
    assert rows.b_var_m2[0] == pytest.approx(sm.b_var_m2[0] + params.q_b_per_s * 5.0, rel=1e-12)


def test_rows_without_a_fix_are_nan_in_every_column() -> None:
    params = _params("moving")
    empty = FixInputs(*(np.empty(0),) * 5)
    sm = zsb_smooth(params, empty)
    rows = smooth_rows(
        params, sm, np.empty(0), np.empty(0, dtype=np.int64), np.empty(0), np.empty(0),
        np.arange(3.0), np.ones(3),
    )  # fmt: skip
    for name in ("a", "a_var", "b_m", "b_var_m2", "h_m", "h_std_m", "cov_ab_m"):
        column = getattr(rows, name)
        assert isinstance(column, np.ndarray) and column.shape == (3,), name
        assert np.all(np.isnan(column)), name
    np.testing.assert_array_equal(rows.fix_index, [-1, -1, -1])
