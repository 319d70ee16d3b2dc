"""Tests of the generalised (moving) ZSB, algorithm.md §6 and §8, and its RTS smoother (§7).

* A plain-loop reference written here from algorithm.md (scalar Python, no numpy
  vectorisation) holds the numpy form to 1e-12 at every fix and output; the class form and the
  pure step are held to the whole-flight form at every step (filterpy style).
* The linear-Gaussian special case (a fixed and known) equals batch least squares to 1e-9.
* A matched-model Monte Carlo over 30 short seeded flights: the height NEES is consistent and
  the smoother is never worse than the forward filter; another over 40 flights with a GPS
  outage: the smoother bridges it at about half the forward error.
* The gate rejects a fix kilometres off; agreeing gated fixes re-acquire the bias.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from zsb_replay.filter import FixInputs, ZsbParams, compensate, zsb_filter, zsb_smooth
from zsb_replay.filter.moving import (
    MovingFilter,
    MovingState,
    _agree,
    choose_gps_share,
    gps_split,
    initial_moving_state,
    moving_filter,
    moving_step,
    node_offsets,
)
from zsb_replay.filter.smoother import smooth_rows
from zsb_replay.filter.zsb import ZsbOutput

# --------------------------------------------------------------------------- scenarios


def _params(**kw: object) -> ZsbParams:
    base: dict[str, object] = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 9),
        "q_a_per_m": 1e-9,
        "q_a_per_s": 2.5e-8,
        "q_b_per_m": 6.4e-4,
        "q_b_per_s": 0.0178,
        "r_o_m2": 0.25,
        "h0_m": 0.0,
        "form": "moving",
    }
    base.update(kw)
    return ZsbParams(**base)  # type: ignore[arg-type]


def _flight(
    seed: int,
    params: ZsbParams,
    n: int = 400,
    dt_s: float = 1.0,
    a0: float = 0.02,
    gps_var_m2: float = 6.25,
    speed_m_s: float = 12.0,
) -> tuple[FixInputs, np.ndarray, np.ndarray, np.ndarray]:
    """A flight from the filter's own model: (fixes, true h, true a, true b) at the fixes."""
    rng = np.random.default_rng(seed)
    # Climbs and descents between 100 and 1500 m, piecewise-constant rates of +-6 m/s.
    rates = rng.uniform(-6.0, 6.0, size=n // 40 + 1).repeat(40)[:n]
    h = np.abs(np.cumsum(rates * dt_s) + 600.0 - 100.0) % 1400.0 + 100.0
    dt = np.full(n, dt_s)
    dt[0] = 0.0
    dl = speed_m_s * dt
    q_a = params.q_a_per_m * dl + params.q_a_per_s * dt
    q_b = params.q_b_per_m * dl + params.q_b_per_s * dt
    a = a0 + np.cumsum(rng.standard_normal(n) * np.sqrt(q_a))
    b = 15.0 + np.cumsum(rng.standard_normal(n) * np.sqrt(q_b))
    share, tau = params.gps_share, params.gps_tau_s
    e = np.zeros(n)
    if share > 0.0:
        phi = math.exp(-dt_s / tau)
        e[0] = rng.standard_normal() * math.sqrt(share * gps_var_m2)
        for k in range(1, n):
            e[k] = phi * e[k - 1] + rng.standard_normal() * math.sqrt(
                (1.0 - phi * phi) * share * gps_var_m2
            )
    white = rng.standard_normal(n) * math.sqrt((1.0 - share) * gps_var_m2)
    z_ref = h + e + white
    z_baro = (1.0 + a) * h + b + rng.standard_normal(n) * math.sqrt(params.r_o_m2)
    fixes = FixInputs(z_baro, z_ref, np.full(n, gps_var_m2), dt, dl)
    return fixes, h, a, b


# --------------------------------------------------------------------------- plain loop


def _reference(params: ZsbParams, fixes: FixInputs) -> dict[str, list[float]]:
    """algorithm.md §6 + §8 written as plainly as possible: scalar loops over the nodes."""
    m = params.m
    xi = [float(v) for v in node_offsets(m, params.node_span)]
    a_lo, a_hi = float(params.a_grid[0]), float(params.a_grid[-1])
    out: dict[str, list[float]] = {k: [] for k in ("a", "b", "e", "saa", "sbb", "sab", "see")}
    out.update({"nis": [], "loglik": [], "gated": [], "reacquired": []})
    out.update({"innov": [], "innov_var": [], "q_a": [], "q_b": []})
    run_y: list[float] = []  # implied biases and their variances of the gated run so far
    run_r: list[float] = []
    reacq_n = params.reacquire_fixes
    nodes_out: dict[str, list[list[float]]] = {"node_a": [], "alpha": []}
    out["n_eff"] = []
    x: list[float] = []
    c: list[list[float]] = []
    for k in range(len(fixes)):
        zb = float(fixes.z_baro_m[k]) - params.h0_m
        zr = float(fixes.z_ref_m[k]) - params.h0_m
        rr = float(fixes.r_ref_m2[k])
        dt, dl = float(fixes.dt_s[k]), float(fixes.dl_m[k])
        qa = params.q_a_per_m * dl + params.q_a_per_s * dt
        qb = params.q_b_per_m * dl + params.q_b_per_s * dt
        out["q_a"].append(qa)
        out["q_b"].append(qb)
        if params.gps_share > 0.0:
            se2, sn2 = params.gps_share * rr, (1.0 - params.gps_share) * rr
            phi = math.exp(-dt / params.gps_tau_s)
        else:
            se2, sn2, phi = 0.0, rr, 0.0
        if k == 0:
            a0 = params.a_init
            b0 = zb - (1.0 + a0) * zr if params.b_init_m is None else params.b_init_m
            x = [a0, b0, 0.0]
            c = [[params.p_a_prior, 0.0, 0.0], [0.0, params.p_b_init_m2, 0.0], [0.0, 0.0, se2]]
        else:
            f = [1.0, 1.0, phi]
            x = [x[i] * f[i] for i in range(3)]
            c = [[c[i][j] * f[i] * f[j] for j in range(3)] for i in range(3)]
            c[0][0] += qa
            c[1][1] += qb
            c[2][2] += (1.0 - phi * phi) * se2
        g = 1.0 + x[0]
        r = zb - g * (zr - x[2]) - x[1]
        hh = [zr - x[2], 1.0, -g]
        s = sum(hh[i] * c[i][j] * hh[j] for i in range(3) for j in range(3)) + params.r_o_m2
        s += g * g * sn2
        out["nis"].append(r * r / s)
        out["innov"].append(r)
        out["innov_var"].append(s)
        gated = k > 0 and params.nis_gate > 0.0 and r * r > params.nis_gate * s
        reacquired = False
        if gated:
            # The implied bias of this fix and its variance, with the predicted a (§11).
            run_y.append(zb - g * zr)
            run_r.append(params.r_o_m2 + g * g * rr)
            last_y, last_r = run_y[-reacq_n:], run_r[-reacq_n:]
            mean_y = sum(last_y) / len(last_y) if reacq_n > 0 else 0.0
            if (
                reacq_n > 0
                and len(run_y) >= reacq_n
                and all(
                    abs(y - mean_y) <= 3.0 * math.sqrt(v)
                    for y, v in zip(last_y, last_r, strict=True)
                )
            ):
                # Re-acquire as at a first fix: b from this fix, e reset, a and Saa kept.
                gated, reacquired = False, True
                x = [x[0], zb - (1.0 + x[0]) * zr, 0.0]
                c = [[c[0][0], 0.0, 0.0], [0.0, params.p_b_init_m2, 0.0], [0.0, 0.0, se2]]
        out["reacquired"].append(1.0 if reacquired else 0.0)
        if gated:
            out["gated"].append(1.0)
            out["loglik"].append(math.nan)
            nodes_out["node_a"].append([math.nan] * m)
            out["n_eff"].append(math.nan)
            nodes_out["alpha"].append([math.nan] * m)
        else:
            run_y, run_r = [], []
            out["gated"].append(0.0)
            sd = math.sqrt(c[0][0])
            nodes = []
            for i in range(m):
                ai = x[0] + sd * xi[i]
                lp = -0.5 * xi[i] ** 2
                bb = x[1] + (c[0][1] / c[0][0]) * (ai - x[0]) if c[0][0] > 0 else x[1]
                ee = x[2] + (c[0][2] / c[0][0]) * (ai - x[0]) if c[0][0] > 0 else x[2]
                beta_b = c[0][1] / c[0][0] if c[0][0] > 0 else 0.0
                beta_e = c[0][2] / c[0][0] if c[0][0] > 0 else 0.0
                pbb = c[1][1] - beta_b * c[0][1]
                pbe = c[1][2] - beta_b * c[0][2]
                pee = c[2][2] - beta_e * c[0][2]
                gi = 1.0 + ai
                ri = zb - gi * zr - (bb - gi * ee)
                si = pbb - 2.0 * gi * pbe + gi * gi * pee + params.r_o_m2 + gi * gi * sn2
                kb = (pbb - gi * pbe) / si
                ke = (pbe - gi * pee) / si
                inside = a_lo <= ai <= a_hi
                nodes.append(
                    (ai, lp if inside else -math.inf, ri, si, bb + kb * ri, ee + ke * ri,
                     pbb - kb * kb * si, pbe - kb * ke * si, pee - ke * ke * si)
                )  # fmt: skip
            logw = [nd[1] - 0.5 * nd[2] ** 2 / nd[3] for nd in nodes]
            top = max(logw)
            w = [math.exp(v - top) for v in logw]
            tot = sum(w)
            w = [v / tot for v in w]
            nodes_out["node_a"].append([nd[0] for nd in nodes])
            nodes_out["alpha"].append(w)
            out["n_eff"].append(1.0 / sum(v * v for v in w))
            lps = [nd[1] for nd in nodes]
            norm = math.log(sum(math.exp(v) for v in lps))
            dens = sum(
                math.exp(nd[1] - 0.5 * nd[2] ** 2 / nd[3]) / math.sqrt(2 * math.pi * nd[3])
                for nd in nodes
            )
            out["loglik"].append(math.log(dens) - norm)
            a = sum(wi * nd[0] for wi, nd in zip(w, nodes, strict=True))
            b = sum(wi * nd[4] for wi, nd in zip(w, nodes, strict=True))
            e = sum(wi * nd[5] for wi, nd in zip(w, nodes, strict=True))
            saa = sum(wi * (nd[0] - a) ** 2 for wi, nd in zip(w, nodes, strict=True))
            sab = sum(wi * (nd[0] - a) * (nd[4] - b) for wi, nd in zip(w, nodes, strict=True))
            sae = sum(wi * (nd[0] - a) * (nd[5] - e) for wi, nd in zip(w, nodes, strict=True))
            sbb = sum(wi * (nd[6] + (nd[4] - b) ** 2) for wi, nd in zip(w, nodes, strict=True))
            sbe = sum(
                wi * (nd[7] + (nd[4] - b) * (nd[5] - e)) for wi, nd in zip(w, nodes, strict=True)
            )
            see = sum(wi * (nd[8] + (nd[5] - e) ** 2) for wi, nd in zip(w, nodes, strict=True))
            x = [a, b, e]
            c = [[saa, sab, sae], [sab, sbb, sbe], [sae, sbe, see]]
        for key, val in zip(
            ("a", "b", "e", "saa", "sbb", "sab", "see"),
            (x[0], x[1], x[2], c[0][0], c[1][1], c[0][1], c[2][2]),
            strict=True,
        ):
            out[key].append(val)
    return {**out, **nodes_out}  # type: ignore[dict-item]


SCENARIOS = {
    "white": {},
    "correlated": {"gps_share": 0.7, "gps_tau_s": 20.0},
    "b_given_m21": {"b_init_m": 10.0, "a_grid": ZsbParams.make_grid(-0.05, 0.05, 21)},
    "b_given_zero": {"b_init_m": 0.0},  # a given 0 m is not "auto"
    "gated": {"nis_gate": 4.0},
    "gate_below_one": {"nis_gate": 0.8},  # any positive gate is on, below 1 too
    "h0": {"h0_m": 350.0},  # heights referenced to 350 m, not 0
    "even_m10": {"a_grid": ZsbParams.make_grid(-0.05, 0.05, 10)},  # no node at xi = 0
    "narrow_bounds": {"a_grid": ZsbParams.make_grid(0.0, 0.03, 9), "p_a_init": 1e-3},
    # The first fix's outer nodes exactly on a_min and a_max: a node on a bound is inside.
    "nodes_on_bounds": {
        "a_grid": ZsbParams.make_grid(
            0.01 * float(node_offsets(9, 4.0)[0]), 0.01 * float(node_offsets(9, 4.0)[-1]), 9
        ),
        "p_a_init": 1e-4,  # sd 0.01
        "a_init": 0.0,
    },
}


def _assert_equals_reference(got: ZsbOutput, ref: dict[str, list[float]]) -> None:
    assert got.state_cov is not None and got.gps_err_m is not None and got.loglik is not None
    pairs = {
        "a": got.a, "b": got.b_m, "e": got.gps_err_m, "saa": got.a_var, "sbb": got.p_b_m2,
        "sab": got.cov_ab_m, "see": got.state_cov[:, 2, 2], "nis": got.nis,
        "loglik": got.loglik, "node_a": got.node_a, "alpha": got.alpha, "n_eff": got.n_eff,
        "innov": got.innovation_m, "innov_var": got.innovation_var_m2, "q_a": got.q_a,
        "q_b": got.q_b,
    }  # fmt: skip
    for key, arr in pairs.items():
        np.testing.assert_allclose(arr, ref[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert got.gated is not None and got.reacquired is not None
    assert got.gated.dtype == np.bool_ and got.reacquired.dtype == np.bool_
    np.testing.assert_array_equal(got.gated, np.array(ref["gated"]) > 0)
    np.testing.assert_array_equal(got.reacquired, np.array(ref["reacquired"]) > 0)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_numpy_form_equals_the_plain_loop_reference(name: str) -> None:
    params = _params(**SCENARIOS[name])
    fixes, *_ = _flight(3, params, n=120)
    got = moving_filter(params, fixes)
    _assert_equals_reference(got, _reference(params, fixes))
    assert got.gated is not None
    if name.startswith("gate"):
        assert 0 < int(np.count_nonzero(got.gated)) < len(fixes)


@pytest.mark.parametrize(("share", "run"), [(0.0, 3), (0.6, 3), (0.0, 1)])
def test_reacquisition_equals_the_plain_loop_reference(share: float, run: int) -> None:
    # A 60 m step of the GPS datum at fix 60: a run of gated fixes, then the re-acquisition
    # (b from the fix, e reset, a and Saa kept); b given, so "from the fix" is not "auto".
    # A run of 1 re-acquires at the first gated fix.
    params = _params(
        nis_gate=25.0, reacquire_fixes=run, gps_share=share, gps_tau_s=20.0, b_init_m=15.0,
        h0_m=200.0,
    )  # fmt: skip
    fixes, *_ = _flight(3, params, n=120)
    ref_m = fixes.z_ref_m.copy()
    ref_m[60:] -= 60.0
    stepped = dataclasses.replace(fixes, z_ref_m=ref_m)
    got = moving_filter(params, stepped)
    _assert_equals_reference(got, _reference(params, stepped))
    assert got.reacquired is not None and int(np.count_nonzero(got.reacquired)) >= 1


def test_class_and_step_forms_equal_the_flight_form_at_every_fix() -> None:
    params = _params(gps_share=0.5, gps_tau_s=30.0, nis_gate=9.0, reacquire_fixes=3)
    fixes, *_ = _flight(4, params, n=150)
    ref_m = fixes.z_ref_m.copy()
    ref_m[100:] += 50.0  # a datum step: gated fixes, then a re-acquisition
    fixes = dataclasses.replace(fixes, z_ref_m=ref_m)
    whole = moving_filter(params, fixes)
    assert whole.gated is not None and whole.reacquired is not None
    assert whole.gated.any() and whole.reacquired.any()
    assert whole.state_cov is not None and whole.loglik is not None
    assert whole.alpha is not None and whole.node_a is not None
    filt = MovingFilter(params)
    for k in range(len(fixes)):
        args = (fixes.z_baro_m[k], fixes.z_ref_m[k], fixes.r_ref_m2[k])
        step = filt.step(*args, fixes.dt_s[k], fixes.dl_m[k])
        assert step.x[0] == whole.a[k]
        assert step.x[1] == whole.b_m[k]
        np.testing.assert_array_equal(step.cov, whole.state_cov[k])
        assert step.gated is bool(whole.gated[k])
        assert step.reacquired is bool(whole.reacquired[k])
        # A gated fix's per-node outputs and figures are float NaN, as the flight form's.
        for got, want in ((step.alpha, whole.alpha[k]), (step.node_a, whole.node_a[k])):
            assert got.dtype == np.float64
            np.testing.assert_array_equal(got, want)
        for value, want in ((step.loglik, whole.loglik[k]), (step.n_eff, whole.n_eff[k])):
            assert isinstance(value, float)
            np.testing.assert_array_equal(value, want)
        assert (step.innovation_m, step.innovation_var_m2) == (
            whole.innovation_m[k], whole.innovation_var_m2[k]
        )  # fmt: skip
    filt.reset()
    assert not filt.state.initialised


def test_reacquisition_weighs_each_implied_bias_by_its_own_variance() -> None:
    # One gated fix before (implied bias 34 m, variance 9.25 m^2) and this one: a = 0.5, so
    # its implied bias is z_baro - 1.5 z_ref = 50 m with variance R_o + 1.5^2 R_ref = 9.25.
    # Both are 8 m from their mean, within 3 sd (9.12 m): the run agrees and re-acquires.
    params = _params(
        nis_gate=1.0, reacquire_fixes=2, b_init_m=5.0, a_grid=ZsbParams.make_grid(-0.9, 0.9, 9)
    )
    xi = node_offsets(params.m, params.node_span)
    cov = np.diag([1e-6, 1.0, 0.0])
    state = MovingState(np.array([0.5, 0.0, 0.0]), cov, True, 1, (34.0,), (9.25,))
    z_ref = 100.0
    z_baro = 50.0 + 1.5 * z_ref
    new, out = moving_step(params, xi, state, z_baro, z_ref, 4.0, 0.0, 0.0)
    assert out.reacquired and not out.gated
    # ... as a first fix would: b from the fix (not the given b_init_m), Saa kept.
    first = dataclasses.replace(params, a_init=0.5, p_a_init=1e-6, b_init_m=None)
    _, want = moving_step(first, xi, initial_moving_state(), z_baro, z_ref, 4.0, 0.0, 0.0)
    np.testing.assert_allclose(out.x, want.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.cov, want.cov, rtol=1e-12, atol=1e-15)
    assert new.gated_run == 0
    # 10 m from the mean is beyond 3 sd: the run disagrees, the fix stays gated.
    far = MovingState(state.x, cov, True, 1, (30.0,), (9.25,))
    after, out = moving_step(params, xi, far, z_baro, z_ref, 4.0, 0.0, 0.0)
    assert out.gated and not out.reacquired
    assert after.gated_run == 2 and after.gated_y_m == pytest.approx((30.0, 50.0), abs=1e-12)
    assert after.gated_r_m2 == pytest.approx((9.25, 9.25), rel=1e-15)


def test_node_offsets_have_unit_prior_variance() -> None:
    # An evenly spaced discrete Gaussian reaches unit variance from m = 11 or so; below, its
    # largest variance (measured 0.99999 at m = 9, 0.9956 at m = 5) is what the scale gives.
    for m, span, tol in ((15, 4.0, 1e-8), (21, 3.0, 1e-12), (9, 4.0, 2e-5), (5, 3.5, 5e-3)):
        xi = node_offsets(m, span)
        w = np.exp(-0.5 * xi * xi)
        assert float(np.sum(w * xi * xi) / np.sum(w)) == pytest.approx(1.0, abs=tol)
        np.testing.assert_allclose(xi, -xi[::-1], atol=1e-15)
        np.testing.assert_allclose(np.diff(xi), xi[1] - xi[0], rtol=1e-12)
    np.testing.assert_array_equal(node_offsets(1, 4.0), [0.0])


def test_flat_likelihood_keeps_the_prior_variance_of_a() -> None:
    # With an enormous GPS variance the fix tells nothing about a: Saa must not shrink.
    params = _params(
        q_a_per_s=0.0, q_a_per_m=0.0, p_a_init=1e-4, a_grid=ZsbParams.make_grid(-0.9, 0.9, 21)
    )
    fixes = FixInputs(
        np.array([100.0, 100.0, 100.0]),
        np.array([90.0, 90.0, 90.0]),
        np.full(3, 1e12),
        np.array([0.0, 1.0, 1.0]),
        np.zeros(3),
    )
    out = moving_filter(params, fixes)
    np.testing.assert_allclose(out.a_var, 1e-4, rtol=1e-9)


# --------------------------------------------------------------------------- least squares


def _batch_least_squares(
    params: ZsbParams, fixes: FixInputs, a: float
) -> tuple[np.ndarray, np.ndarray]:
    """MAP of (b_k, e_k) for a fixed a: the information form of the whole flight at once."""
    n = len(fixes)
    g = 1.0 + a
    share, tau = params.gps_share, params.gps_tau_s
    nx = 2 * n
    info = np.zeros((nx, nx))
    vec = np.zeros(nx)

    def add(row: np.ndarray, value: float, var: float) -> None:
        nonlocal info, vec
        info += np.outer(row, row) / var
        vec += row * value / var

    zb = fixes.z_baro_m - params.h0_m
    zr = fixes.z_ref_m - params.h0_m
    for k in range(n):
        rr = float(fixes.r_ref_m2[k])
        se2, sn2 = share * rr, (1.0 - share) * rr
        row = np.zeros(nx)
        row[2 * k], row[2 * k + 1] = 1.0, -g
        add(row, float(zb[k] - g * zr[k]), params.r_o_m2 + g * g * sn2)
        if k == 0:
            b0 = float(zb[0] - g * zr[0])
            row = np.zeros(nx)
            row[0] = 1.0
            add(row, b0, params.p_b_init_m2)
            row = np.zeros(nx)
            row[1] = 1.0
            add(row, 0.0, se2)
            continue
        dt, dl = float(fixes.dt_s[k]), float(fixes.dl_m[k])
        qb = params.q_b_per_m * dl + params.q_b_per_s * dt
        phi = math.exp(-dt / tau)
        row = np.zeros(nx)
        row[2 * k], row[2 * k - 2] = 1.0, -1.0
        add(row, 0.0, qb)
        row = np.zeros(nx)
        row[2 * k + 1], row[2 * k - 1] = 1.0, -phi
        add(row, 0.0, (1.0 - phi * phi) * se2)
    cov = np.linalg.inv(info)
    return cov @ vec, cov


def test_known_scale_factor_equals_batch_least_squares() -> None:
    # a fixed and known (p_a = 0, Q_a = 0): the moving form is a linear Kalman filter on
    # (b, e), the RTS smoother its smoother, and both equal the batch solution.
    params = _params(
        q_a_per_s=0.0, q_a_per_m=0.0, p_a_init=0.0, a_init=0.013, gps_share=0.6, gps_tau_s=15.0
    )
    fixes, *_ = _flight(5, params, n=60, a0=0.013)
    fwd = moving_filter(params, fixes)
    sm = zsb_smooth(params, fixes, fwd)
    mean, cov = _batch_least_squares(params, fixes, 0.013)
    np.testing.assert_allclose(fwd.a, 0.013, rtol=0, atol=1e-15)
    np.testing.assert_allclose(sm.b_m, mean[0::2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sm.gps_err_m, mean[1::2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sm.b_var_m2, np.diag(cov)[0::2], rtol=1e-9, atol=1e-12)
    # The forward filter at the last fix is the batch solution there too.
    assert fwd.b_m[-1] == pytest.approx(mean[-2], abs=1e-9)


# --------------------------------------------------------------------------- Monte Carlo


def _height_at_fixes(params: ZsbParams, fixes: FixInputs, est: object, smooth: bool) -> tuple:
    n = len(fixes)
    t = np.cumsum(fixes.dt_s)
    rows = np.arange(n, dtype=np.int64)
    grid = (t, rows, fixes.dt_s, fixes.dl_m, t, fixes.z_baro_m)
    out = smooth_rows(params, est, *grid) if smooth else compensate(params, est, *grid)  # type: ignore[arg-type]
    return out.h_m, out.h_std_m


@pytest.mark.parametrize("share", [0.0, 0.6])
def test_matched_model_monte_carlo(share: float) -> None:
    """30 seeded flights from the filter's own model: NEES near 1, smoother never worse."""
    params = _params(gps_share=share, gps_tau_s=20.0)
    nees_f, nees_s, mse_f, mse_s, nees_a = [], [], [], [], []
    for seed in range(30):
        fixes, h, a, _ = _flight(100 + seed, params, n=300)
        fwd = moving_filter(params, fixes)
        sm = zsb_smooth(params, fixes, fwd)
        hf, sf = _height_at_fixes(params, fixes, fwd, smooth=False)
        hs, ss = _height_at_fixes(params, fixes, sm, smooth=True)
        ef, es = hf[20:] - h[20:], hs[20:] - h[20:]  # past the first-fix transient
        nees_f.append(float(np.mean((ef / sf[20:]) ** 2)))
        nees_a.append(float(np.mean((fwd.a[20:] - a[20:]) ** 2 / fwd.a_var[20:])))
        nees_s.append(float(np.mean((es / ss[20:]) ** 2)))
        mse_f.append(float(np.mean(ef * ef)))
        mse_s.append(float(np.mean(es * es)))
        # Smoothed <= forward variance; the forward collapse is Gaussian only to within the
        # node discretisation, measured up to 0.3 % above near the end of a flight.
        assert np.all(sm.a_var <= fwd.a_var * 1.02)  # measured 1.014 at worst
        assert np.all(sm.b_var_m2 <= fwd.p_b_m2 * 1.02)
        assert float(np.mean(sm.b_var_m2[:-10] < fwd.p_b_m2[:-10])) > 0.9
    assert 0.7 <= float(np.mean(nees_f)) <= 1.4
    assert 0.7 <= float(np.mean(nees_s)) <= 1.4
    # The scale factor's own NEES: measured 1.42 (white) and 1.80 (correlated) in the mean,
    # 1.15-1.18 in the median: Saa is somewhat optimistic on some flights.
    assert 0.7 <= float(np.median(nees_a)) <= 1.5
    assert float(np.mean(nees_a)) < 2.5
    mse_f_arr, mse_s_arr = np.array(mse_f), np.array(mse_s)
    assert float(np.mean(mse_s_arr)) < 0.9 * float(np.mean(mse_f_arr))
    if share == 0.0:
        assert np.all(mse_s_arr <= 1.15 * mse_f_arr)  # every flight, within Monte Carlo noise
    else:
        # Correlated GPS leaves a 300-fix flight few independent errors: the smoother is
        # better in expectation, not on every draw (measured worse on 3 of 30, by up to 44 %).
        assert float(np.mean(mse_s_arr < mse_f_arr)) >= 0.85


@pytest.mark.parametrize("share", [0.0, 0.6])
def test_matched_model_monte_carlo_through_an_outage(share: float) -> None:
    """40 seeded flights with a 150 s GPS outage: the smoother bridges it better than holding.

    Inside the outage no fix constrains the bias: the forward filter holds its last estimate,
    the smoother bridges the two ends. Over the 40 flights (pooled RMS) the smoothed height
    is 0.47x (white) and 0.55x (correlated GPS) the forward one, and the forward h_std is
    honest there (NEES 1.05 and 1.25). The smoothed row variance is the documented upper
    bound of the bridge (interpolate_rows), so its NEES sits below 1 (0.69 and 0.88).
    A single draw can go either way (the truth may wander off the bridge): 10-flight blocks
    give 0.36-0.65, so only the pooled figure is asserted.
    """
    params = _params(gps_share=share, gps_tau_s=20.0)
    n, lo, hi = 500, 250, 400  # fixes lo..hi-1 withheld; the baro rows stay
    keep = np.r_[0:lo, hi:n]
    t_s = np.arange(n, dtype=np.float64)
    mse_f, mse_s, nees_f, nees_s = [], [], [], []
    for seed in range(40):
        full, h, _, _ = _flight(300 + seed, params, n=n)
        dt = np.diff(t_s[keep], prepend=0.0)
        fixes = FixInputs(
            full.z_baro_m[keep], full.z_ref_m[keep], full.r_ref_m2[keep], dt, 12.0 * dt
        )
        fwd = moving_filter(params, fixes)
        sm = zsb_smooth(params, fixes, fwd)
        grid = (t_s[keep], keep.astype(np.int64), dt, 12.0 * dt, t_s, full.z_baro_m)
        rows_f = compensate(params, fwd, *grid)
        rows_s = smooth_rows(params, sm, *grid)
        ef, es = rows_f.h_m[lo:hi] - h[lo:hi], rows_s.h_m[lo:hi] - h[lo:hi]
        mse_f.append(float(np.mean(ef * ef)))
        mse_s.append(float(np.mean(es * es)))
        nees_f.append(float(np.mean((ef / rows_f.h_std_m[lo:hi]) ** 2)))
        nees_s.append(float(np.mean((es / rows_s.h_std_m[lo:hi]) ** 2)))
    ratio = math.sqrt(sum(mse_s) / sum(mse_f))
    assert ratio <= 0.65  # measured 0.47 (white), 0.55 (correlated)
    assert 0.7 <= float(np.mean(nees_f)) <= 1.4
    assert 0.5 <= float(np.mean(nees_s)) <= 1.2  # conservative: below 1, never far above


def test_scale_factor_is_really_estimated() -> None:
    # The paper form pins a at init.a with physical Q_a; the moving form finds a0 = 0.02.
    params = _params()
    fixes, _, a_true, _ = _flight(7, params, n=900)
    moving = moving_filter(params, fixes)
    paper_params = dataclasses.replace(
        params, form="paper", a_grid=ZsbParams.make_grid(-0.05, 0.05, 41)
    )
    paper = zsb_filter(paper_params, fixes)
    err = moving.a[300:] - a_true[300:]
    assert float(np.sqrt(np.mean(err * err))) < 0.01  # measured 0.0075
    assert np.all(np.abs(paper.a) < 1e-12)  # pinned on its candidate at init.a
    assert any("cannot move" in w for w in paper.warnings)
    # ... and the posterior sd nearly covers the error (measured NEES of a: 3.4 on this
    # flight; 1.15-1.18 in the median over 30 shorter ones, see the Monte Carlo test).
    assert float(np.mean(err * err / moving.a_var[300:])) < 5.0


def test_likelihood_chooses_the_matching_gps_model() -> None:
    white = _params(gps_tau_s=30.0)
    fixes_w, *_ = _flight(8, white, n=400)
    share_w, scores_w = choose_gps_share(white, fixes_w)
    assert share_w == 0.0 and scores_w[0.0] > scores_w[0.8]
    corr = _params(gps_share=0.8, gps_tau_s=30.0)
    fixes_c, *_ = _flight(8, corr, n=400)
    share_c, scores_c = choose_gps_share(dataclasses.replace(corr, gps_share=0.0), fixes_c)
    assert share_c == 0.8 and scores_c[0.8] > scores_c[0.0]


# --------------------------------------------------------------------------- robustness


def test_smoother_equals_the_forward_filter_at_the_last_fix() -> None:
    params = _params(gps_share=0.6, gps_tau_s=20.0)
    fixes, *_ = _flight(11, params, n=200)
    fwd = moving_filter(params, fixes)
    sm = zsb_smooth(params, fixes, fwd)
    assert fwd.state_cov is not None and fwd.gps_err_m is not None
    assert sm.a[-1] == fwd.a[-1] and sm.b_m[-1] == fwd.b_m[-1]
    assert sm.gps_err_m[-1] == fwd.gps_err_m[-1]
    np.testing.assert_array_equal(sm.state_cov[-1], fwd.state_cov[-1])
    assert float(np.max(np.abs(sm.b_m[:-1] - fwd.b_m[:-1]))) > 0.1  # it does smooth


def test_pipeline_counts_reacquisitions(tmp_path: Path) -> None:
    from zsb_replay.pipeline import replay
    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.writers import write_flight

    sim = simulate_flight(SimulationParams(duration_s=300.0), seed=3)
    streams = sim.streams
    gps = streams.gps_alt_m.copy()
    gps[len(gps) // 2 :] -= 80.0  # the GPS datum steps by 80 m half-way
    log = tmp_path / "step.csv"
    write_flight(log, dataclasses.replace(streams, gps_alt_m=gps), "csv")
    result = replay(log, kernel="numpy")
    assert result.counts()["bias_reacquired"] == 1
    assert result.counts()["fixes_gated"] >= 4
    assert any("re-acquired" in w for w in result.warnings)


def test_gate_rejects_a_fix_kilometres_off_and_the_output_stays_put() -> None:
    params = _params(nis_gate=25.0, reacquire_fixes=5)
    fixes, *_ = _flight(9, params, n=300)
    bad_ref = fixes.z_ref_m.copy()
    bad_ref[150] += 3500.0
    bad = dataclasses.replace(fixes, z_ref_m=bad_ref)
    clean = moving_filter(params, fixes)
    out = moving_filter(params, bad)
    assert out.gated is not None and bool(out.gated[150])
    assert out.nis[150] > 1e4  # 3500^2 / S with S ~ 480 m^2 (a's sd times the height)
    np.testing.assert_allclose(out.b_m[:150], clean.b_m[:150], rtol=0, atol=0)
    # After the bad fix the estimates rejoin the clean run within a fraction of a metre.
    assert float(np.max(np.abs(out.b_m[151:] - clean.b_m[151:]))) < 0.5
    assert any("innovation gate" in w for w in out.warnings)


def test_agreeing_gated_fixes_reacquire_the_bias() -> None:
    # A 60 m step in the GPS datum at fix 200: five agreeing gated fixes, then b follows.
    params = _params(nis_gate=25.0, reacquire_fixes=5)
    fixes, *_ = _flight(10, params, n=300)
    ref = fixes.z_ref_m.copy()
    ref[200:] -= 60.0
    out = moving_filter(params, dataclasses.replace(fixes, z_ref_m=ref))
    assert out.reacquired is not None and out.gated is not None
    assert int(np.flatnonzero(out.reacquired)[0]) == 204
    assert np.all(out.gated[200:204]) and not out.gated[204]
    assert float(out.b_m[-1] - out.b_m[199]) == pytest.approx(60.0, abs=3.0)
    assert any("re-acquired" in w for w in out.warnings)
    # The smoother does not carry the step backwards across the re-acquisition.
    sm = zsb_smooth(params, dataclasses.replace(fixes, z_ref_m=ref), out)
    assert abs(float(sm.b_m[150] - out.b_m[150])) < 5.0
    # Gate off: no re-acquisition, the step is absorbed slowly.
    off = moving_filter(dataclasses.replace(params, nis_gate=0.0), fixes)
    assert off.reacquired is not None and not off.reacquired.any()


# --------------------------------------------------------------------------- small parts


def test_gps_split_is_white_without_a_share_or_a_time_constant() -> None:
    # algorithm.md §8: no correlated part (share 0, or tau 0) is white noise, phi = 0.
    for share, tau in ((0.0, 20.0), (0.7, 0.0), (0.0, 0.0)):
        params = _params(gps_share=share, gps_tau_s=tau)
        assert gps_split(params, 6.25, 1.0) == (0.0, 6.25, 0.0)
    for tau in (20.0, 0.5):  # any positive time constant, short ones too
        s_e2, s_n2, phi = gps_split(_params(gps_share=0.7, gps_tau_s=tau), 6.25, 2.0)
        assert (s_e2, s_n2) == pytest.approx((0.7 * 6.25, 0.3 * 6.25), rel=1e-15)
        assert phi == pytest.approx(math.exp(-2.0 / tau), rel=1e-15)
    # A share without a time constant runs as the white form, fix for fix.
    fixes, *_ = _flight(12, _params(), n=80)
    white = moving_filter(_params(), fixes)
    no_tau = moving_filter(_params(gps_share=0.7, gps_tau_s=0.0), fixes)
    assert no_tau.state_cov is not None and white.state_cov is not None
    np.testing.assert_array_equal(no_tau.b_m, white.b_m)
    np.testing.assert_array_equal(no_tau.state_cov, white.state_cov)


def test_gated_fixes_agree_within_three_sigma_of_their_mean() -> None:
    # Two implied biases 6 m apart with sd 1 m: each is 3 sigma from the mean, the bound.
    assert _agree((0.0, 6.0), (1.0, 1.0))
    assert not _agree((0.0, 7.0), (1.0, 1.0))  # 3.5 sigma
    assert _agree((0.0, 12.0), (4.0, 4.0))  # sd 2 m: 3 sigma again
    assert not _agree((0.0, 12.5, 6.0), (4.0, 4.0, 4.0))


def test_choose_gps_share_scores_every_fix_whatever_the_gate() -> None:
    params = _params(gps_tau_s=30.0)
    fixes, *_ = _flight(13, params, n=200)
    ref = fixes.z_ref_m.copy()
    ref[100] += 40.0  # a fix the gate would reject
    fixes = dataclasses.replace(fixes, z_ref_m=ref)
    gated = dataclasses.replace(params, nis_gate=4.0)
    assert moving_filter(dataclasses.replace(gated, gps_share=0.8), fixes).gated[100]  # type: ignore[index]
    share, scores = choose_gps_share(gated, fixes)
    for s in (0.0, 0.8):
        ungated = moving_filter(dataclasses.replace(params, gps_share=s), fixes)
        assert ungated.loglik is not None and np.all(np.isfinite(ungated.loglik))
        assert scores[s] == float(np.sum(ungated.loglik))
    assert share == max(scores, key=lambda s: scores[s])


def test_choose_gps_share_ranks_a_run_without_likelihood_last() -> None:
    params = _params(gps_tau_s=30.0)
    fixes, *_ = _flight(14, params, n=60)

    def run(p: ZsbParams, f: FixInputs) -> ZsbOutput:
        out = moving_filter(p, f)
        return dataclasses.replace(out, loglik=None) if p.gps_share == 0.0 else out

    share, scores = choose_gps_share(params, fixes, run=run)
    assert share == 0.8
    assert scores[0.0] == -math.inf and math.isfinite(scores[0.8])


def test_a_known_scale_factor_stays_put_inside_wide_bounds() -> None:
    # p_a = 0 and Q_a = 0: every node is a itself, even where the bounds would let nodes
    # spread (a unit spread would put several nodes inside [-0.9, 0.9]).
    params = _params(
        q_a_per_s=0.0, q_a_per_m=0.0, p_a_init=0.0, a_init=0.013,
        a_grid=ZsbParams.make_grid(-0.9, 0.9, 9),
    )  # fmt: skip
    fixes, *_ = _flight(15, params, n=40, a0=0.013)
    out = moving_filter(params, fixes)
    assert out.node_a is not None
    for arr in (out.a, out.node_a):  # to the rounding of the weighted sums
        np.testing.assert_allclose(arr, 0.013, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.a_var, 0.0, rtol=0, atol=1e-30)


def test_precise_sensors_equal_the_plain_loop_reference() -> None:
    # Centimetre GPS and a quiet baro: every innovation variance is well below 1 m^2.
    params = _params(r_o_m2=1e-4, q_b_per_s=1e-5, q_b_per_m=1e-7, p_b_init_m2=0.01)
    fixes, *_ = _flight(16, params, n=60, gps_var_m2=0.01)
    got = moving_filter(params, fixes)
    ref = _reference(params, fixes)
    assert float(np.max(got.innovation_var_m2[1:])) < 0.1  # after the first fix's a
    np.testing.assert_allclose(got.b_m, ref["b"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.a, ref["a"], rtol=1e-12, atol=1e-12)


def test_zero_noise_everywhere_is_refused_with_its_cause() -> None:
    params = _params(
        r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0, p_a_init=0.0,
        q_a_per_m=0.0, q_a_per_s=0.0,
    )  # fmt: skip
    match = (
        r"^moving ZSB innovation variance is not positive \(P, R_o and R_ref are all 0 "
        r"or a measurement is not finite\)$"
    )
    for n in (5, 1):  # S = 0 is refused at once, not only once NaN has spread from it
        fixes, *_ = _flight(17, params, n=n)
        flat = dataclasses.replace(fixes, r_ref_m2=np.zeros(n))
        with pytest.raises(ValueError, match=match):
            moving_filter(params, flat)


def test_warnings_count_the_gated_fixes_and_judge_the_nis_of_the_used_ones() -> None:
    # Three fixes kilometres off are gated; the NIS of the 117 used ones is consistent, so
    # the only warning is the gate's (with the gated NIS counted, its mean would be ~1e4).
    params = _params(nis_gate=25.0)
    fixes, *_ = _flight(18, params, n=120)
    ref_m = fixes.z_ref_m.copy()
    ref_m[[30, 60, 90]] += 3000.0
    out = moving_filter(params, dataclasses.replace(fixes, z_ref_m=ref_m))
    assert out.gated is not None and np.flatnonzero(out.gated).tolist() == [30, 60, 90]
    assert out.warnings == (
        "3 of 120 fix(es) failed the innovation gate (NIS > 25) and were not used",
    )
    # GPS variances given 100 times too small: the filter is overconfident, and says so.
    tight = dataclasses.replace(fixes, r_ref_m2=fixes.r_ref_m2 / 100.0)
    (warning,) = moving_filter(_params(), tight).warnings
    assert warning.startswith("NIS mean ") and " over 120 fixes is above 2:" in warning


def test_a_fix_exactly_on_the_gate_is_used() -> None:
    # No state variance and no process noise (dt = 0): S = R_o + R_ref = 0.25 + 0.75 = 1
    # and r = 2 exactly, so NIS = 4 = the gate: "exceeds" is strict, the fix is used.
    params = _params(nis_gate=4.0)
    xi = node_offsets(params.m, params.node_span)
    state = MovingState(np.zeros(3), np.zeros((3, 3)), True)
    _, out = moving_step(params, xi, state, 2.0, 0.0, 0.75, 0.0, 0.0)
    assert (out.innovation_m, out.innovation_var_m2) == (2.0, 1.0)
    assert not out.gated
    _, out = moving_step(params, xi, state, 2.0 + 1e-9, 0.0, 0.75, 0.0, 0.0)
    assert out.gated


def test_the_state_before_the_first_fix_is_all_nan_and_not_initialised() -> None:
    state = initial_moving_state()
    assert state.initialised is False and state.gated_run == 0
    for arr, shape in ((state.x, (3,)), (state.cov, (3, 3))):
        assert arr.shape == shape and arr.dtype == np.float64 and np.all(np.isnan(arr))
    assert MovingFilter(_params()).state.x.shape == (3,)
