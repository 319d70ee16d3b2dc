"""The moving ZSB (algorithm.md §6, §8, §11) compiled with numba: ``moving_filter``'s fast form.

:func:`moving_filter_compiled` takes and returns what
:func:`~zsb_replay.filter.moving.moving_filter` does (same inputs, outputs, warnings and
errors); every fix runs in one compiled loop, :func:`_moving_loop`, written after the numpy
form's :func:`~zsb_replay.filter.moving.moving_step` with the same expressions in the same
order: prediction of (a, b, e), the collapsed innovation, the gate with re-acquisition, the
node update and the collapse. ``tests/test_filter_moving_compiled.py`` holds it to the numpy
form at every fix and every output, to 1e-12.

Where the two differ, and why the results still agree:

* Sums over nodes run left to right (numpy's pairwise sums group the terms differently).
* The fix's log predictive density log sum_i pi_i N(r_i; S_i) is computed from the node
  weights already at hand, sum_i exp(log w_i - max) / sqrt(2 pi S_i), instead of a second
  log-sum-exp over log N(r_i; S_i): one exp and one log per node fewer; a sum of positive
  terms either way, so the two agree to rounding.
* The prior's normaliser log sum_i exp(-xi_i^2 / 2) is computed once while every node lies
  inside [a_min, a_max] (it is the same number at every such fix).

Compiled once and cached on disk (``cache=True``), like :mod:`._compiled_zsb`; the
pipeline makes :func:`first_call` behind the same file lock (:mod:`zsb_replay.kernel`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .moving import finish_moving_output, moving_buffers, node_offsets
from .zsb import (
    F64,
    FixInputs,
    ZsbOutput,
    ZsbParams,
    check_fixes,
    process_noise,
    writable_f64,
)

__all__ = ["first_call", "moving_filter_compiled"]

_LOG_2PI = math.log(2.0 * math.pi)
_SQRT_2PI = math.sqrt(2.0 * math.pi)


@njit(cache=True, nogil=True, inline="always")
def _nodes(m: int) -> range:  # pragma: no cover  (compiled)
    """range(m) with unsigned indices: no negative-index wrap-around, so the loops vectorise."""
    return range(np.uint64(0), np.uint64(m))


@njit(cache=True, nogil=True, error_model="numpy")
def _log_norm(log_prior: F64) -> float:  # pragma: no cover  (compiled)
    """The log of sum_i exp(log_prior_i), as the numpy form computes it."""
    m = log_prior.shape[0]
    lp_max = -np.inf
    for i in range(m):
        lp_max = max(lp_max, log_prior[i])
    total = 0.0
    for i in range(m):
        total += math.exp(log_prior[i] - lp_max)
    return lp_max + math.log(total)


@njit(cache=True, nogil=True, error_model="numpy")
def _moving_loop(
    xi: F64,
    a_min: float,
    a_max: float,
    h0: float,
    r_o: float,
    a_init: float,
    b_init: float,
    b_auto: bool,
    p_a_init: float,
    p_b_init: float,
    share: float,
    tau_s: float,
    nis_gate: float,
    reacquire: int,
    z_baro: F64,
    z_ref: F64,
    r_ref: F64,
    dt_s: F64,
    q_a_arr: F64,
    q_b_arr: F64,
    means: F64,
    covs: F64,
    inn_out: F64,
    inn_var_out: F64,
    loglik_out: F64,
    n_eff_out: F64,
    alpha: F64,
    node_a: F64,
    gated: NDArray[np.bool_],
    reacq: NDArray[np.bool_],
    work: F64,
) -> int:  # pragma: no cover  (compiled: coverage cannot see inside)
    """Every fix of the moving form; fills the output arrays (see ``moving_filter``).

    ``work``: (14, max(m, reacquire, 1)) float64 scratch.

    Returns:
        -1 on success, else the index of the first fix with a non-positive S_i.
    """
    n = z_baro.shape[0]
    m = xi.shape[0]
    nan = np.nan
    neg_inf = -np.inf
    keep = max(reacquire, 1)
    prior0 = work[0, :m]  # -xi^2 / 2
    log_prior = work[1, :m]
    a_i = work[2, :m]
    b_post = work[3, :m]
    e_post = work[4, :m]
    pbb_i = work[5, :m]
    pbe_i = work[6, :m]
    pee_i = work[7, :m]
    log_w = work[8, :m]
    w = work[9, :m]
    s_i = work[10, :m]
    root_s = work[11, :m]  # sqrt(2 pi S_i)
    run_y = work[12, :keep]  # the gated run's implied biases and their variances: the
    run_r = work[13, :keep]  # last ``keep`` of them
    for i in range(m):
        prior0[i] = -0.5 * xi[i] * xi[i]
    norm_all = _log_norm(prior0)
    x = np.empty(3)
    cov = np.empty((3, 3))
    x_p = np.empty(3)
    cov_p = np.empty((3, 3))
    initialised = False
    run = 0  # gated fixes in a row before this one
    for k in range(n):
        zb = z_baro[k] - h0
        zr = z_ref[k] - h0
        rr = r_ref[k]
        if share <= 0.0 or tau_s <= 0.0:
            s_e2 = 0.0
            s_n2 = rr
            phi = 0.0
        else:
            phi = math.exp(-dt_s[k] / tau_s)
            s_e2 = share * rr
            s_n2 = (1.0 - share) * rr
        if not initialised:
            b0 = zb - (1.0 + a_init) * zr if b_auto else b_init
            x_p[0] = a_init
            x_p[1] = b0
            x_p[2] = 0.0
            for i in range(3):
                for j in range(3):
                    cov_p[i, j] = 0.0
            cov_p[0, 0] = p_a_init
            cov_p[1, 1] = p_b_init
            cov_p[2, 2] = s_e2
        else:
            x_p[0] = x[0] * 1.0
            x_p[1] = x[1] * 1.0
            x_p[2] = x[2] * phi
            f0 = 1.0
            f2 = phi
            for i in range(3):
                fi = f2 if i == 2 else f0
                for j in range(3):
                    fj = f2 if j == 2 else f0
                    cov_p[i, j] = cov[i, j] * (fi * fj)
            cov_p[0, 0] += q_a_arr[k]
            cov_p[1, 1] += q_b_arr[k]
            cov_p[2, 2] += (1.0 - phi * phi) * s_e2
        # Innovation of the collapsed prior (linearised in a).
        g = 1.0 + x_p[0]
        innov = zb - g * (zr - x_p[2]) - x_p[1]
        h0v = zr - x_p[2]
        h2v = -g
        v0 = h0v * cov_p[0, 0] + cov_p[1, 0] + h2v * cov_p[2, 0]
        v1 = h0v * cov_p[0, 1] + cov_p[1, 1] + h2v * cov_p[2, 1]
        v2 = h0v * cov_p[0, 2] + cov_p[1, 2] + h2v * cov_p[2, 2]
        innov_var = (v0 * h0v + v1 + v2 * h2v) + r_o + g * g * s_n2
        reacquired = False
        if initialised and nis_gate > 0.0 and innov * innov > nis_gate * innov_var:
            # Append this fix's implied bias to the run (the last ``keep`` of them).
            y_new = zb - g * zr
            r_new = r_o + g * g * rr
            if run >= keep:
                for i in range(keep - 1):
                    run_y[i] = run_y[i + 1]
                    run_r[i] = run_r[i + 1]
                run_y[keep - 1] = y_new
                run_r[keep - 1] = r_new
                held = keep
            else:
                run_y[run] = y_new
                run_r[run] = r_new
                held = run + 1
            run += 1
            agree = False
            if reacquire > 0 and run >= reacquire:
                mean_y = 0.0
                for i in range(held):
                    mean_y += run_y[i]
                mean_y = mean_y / held
                agree = True
                for i in range(held):
                    if not abs(run_y[i] - mean_y) <= 3.0 * math.sqrt(run_r[i]):
                        agree = False
            if agree:
                # Re-acquire: b from this fix (a and its variance kept), then use the fix.
                saa_keep = cov_p[0, 0]
                x_p[1] = zb - (1.0 + x_p[0]) * zr
                x_p[2] = 0.0
                for i in range(3):
                    for j in range(3):
                        cov_p[i, j] = 0.0
                cov_p[0, 0] = saa_keep
                cov_p[1, 1] = p_b_init
                cov_p[2, 2] = s_e2
                reacquired = True
            else:
                for i in range(3):
                    x[i] = x_p[i]
                    means[k, i] = x_p[i]
                    for j in range(3):
                        cov[i, j] = cov_p[i, j]
                        covs[k, i, j] = cov_p[i, j]
                inn_out[k] = innov
                inn_var_out[k] = innov_var
                loglik_out[k] = nan
                n_eff_out[k] = nan
                for i in range(m):
                    alpha[k, i] = nan
                    node_a[k, i] = nan
                gated[k] = True
                continue
        run = 0
        # The node update and collapse (moving._update). The elementwise work over nodes
        # runs in loops without a branch or a running sum, so that they vectorise; the sums
        # run left to right in loops of their own (the same operations, in the same order,
        # as one loop per node would do them).
        a0 = x_p[0]
        b0 = x_p[1]
        e0 = x_p[2]
        saa = cov_p[0, 0]
        sd_a = math.sqrt(saa) if saa > 0.0 else 0.0
        n_inside = 0
        for i in _nodes(m):
            ai = a0 + sd_a * xi[i]
            a_i[i] = ai
            n_inside += (ai >= a_min) & (ai <= a_max) & (ai > -1.0)
        all_inside = n_inside == m
        if all_inside or n_inside == 0:
            for i in _nodes(m):
                log_prior[i] = prior0[i]
            log_norm = norm_all
        else:
            for i in _nodes(m):
                ai = a_i[i]
                inside = ai >= a_min and ai <= a_max and ai > -1.0
                log_prior[i] = prior0[i] if inside else neg_inf
            log_norm = _log_norm(log_prior)
        if saa > 0.0:
            beta_b = cov_p[0, 1] / saa
            beta_e = cov_p[0, 2] / saa
        else:
            beta_b = 0.0
            beta_e = 0.0
        p_bb = cov_p[1, 1] - beta_b * cov_p[0, 1]
        p_be = cov_p[1, 2] - beta_b * cov_p[0, 2]
        p_ee = cov_p[2, 2] - beta_e * cov_p[0, 2]
        for i in _nodes(m):
            da = a_i[i] - a0
            bi = b0 + beta_b * da
            ei = e0 + beta_e * da
            gi = 1.0 + a_i[i]
            ri = (zb - gi * zr) - (bi - gi * ei)
            ph_b = p_bb - gi * p_be
            ph_e = p_be - gi * p_ee
            r_meas = r_o + gi * gi * s_n2
            si = (ph_b - gi * ph_e) + r_meas
            k_b = ph_b / si
            k_e = ph_e / si
            b_post[i] = bi + k_b * ri
            e_post[i] = ei + k_e * ri
            pbb_i[i] = p_bb - k_b * k_b * si
            pbe_i[i] = p_be - k_b * k_e * si
            pee_i[i] = p_ee - k_e * k_e * si
            s_i[i] = si
            log_w[i] = log_prior[i] - 0.5 * (ri * ri / si)
            root_s[i] = _SQRT_2PI * math.sqrt(si)
        w_max = neg_inf
        for i in _nodes(m):
            if not s_i[i] > 0.0:
                return k
            w_max = max(w_max, log_w[i])
        w_sum = 0.0
        dens = 0.0
        for i in _nodes(m):
            wi = math.exp(log_w[i] - w_max)
            w[i] = wi
            w_sum += wi
            dens += wi / root_s[i]
        loglik = w_max + math.log(dens) - log_norm
        for i in _nodes(m):
            w[i] = w[i] / w_sum
        a = 0.0
        b = 0.0
        e = 0.0
        sq = 0.0
        for i in _nodes(m):
            wi = w[i]
            a += wi * a_i[i]
            b += wi * b_post[i]
            e += wi * e_post[i]
            sq += wi * wi
        c00 = 0.0
        c01 = 0.0
        c02 = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        for i in _nodes(m):
            wi = w[i]
            da = a_i[i] - a
            db = b_post[i] - b
            de = e_post[i] - e
            c00 += wi * da * da
            c01 += wi * da * db
            c02 += wi * da * de
            c11 += wi * (pbb_i[i] + db * db)
            c12 += wi * (pbe_i[i] + db * de)
            c22 += wi * (pee_i[i] + de * de)
        for i in _nodes(m):
            alpha[k, i] = w[i]
            node_a[k, i] = a_i[i]
        x[0] = a
        x[1] = b
        x[2] = e
        cov[0, 0] = c00
        cov[0, 1] = c01
        cov[1, 0] = c01
        cov[0, 2] = c02
        cov[2, 0] = c02
        cov[1, 1] = c11
        cov[1, 2] = c12
        cov[2, 1] = c12
        cov[2, 2] = c22
        for i in range(3):
            means[k, i] = x[i]
            for j in range(3):
                covs[k, i, j] = cov[i, j]
        inn_out[k] = innov
        inn_var_out[k] = innov_var
        loglik_out[k] = loglik
        n_eff_out[k] = 1.0 / sq
        reacq[k] = reacquired
        initialised = True
    return -1


def moving_filter_compiled(params: ZsbParams, fixes: FixInputs) -> ZsbOutput:
    """Run the moving form over every fix of a flight in compiled code.

    The same contract as :func:`~zsb_replay.filter.moving.moving_filter` (same inputs,
    same outputs to rounding, same warnings, same errors).

    Args:
        params: Filter parameters (``form`` is not looked at: this runs the moving form).
        fixes: The measurements of every fix, in time order.

    Returns:
        The outputs at every fix.

    Raises:
        ValueError: On non-finite or negative measurements, or a non-positive innovation
            variance (a caller bug).
    """
    check_fixes(fixes)
    n, m = len(fixes), params.m
    q_a, q_b = process_noise(params, fixes.dt_s, fixes.dl_m)
    q_a, q_b = writable_f64(q_a), writable_f64(q_b)
    xi = writable_f64(node_offsets(m, params.node_span))
    means, covs, inn, inn_var, loglik, n_eff, alpha, node_a, gated, reacq = moving_buffers(n, m)
    reacquire = int(params.reacquire_fixes)
    status = _moving_loop(
        xi,
        float(params.a_grid[0]),
        float(params.a_grid[-1]),
        float(params.h0_m),
        float(params.r_o_m2),
        float(params.a_init),
        0.0 if params.b_init_m is None else float(params.b_init_m),
        params.b_init_m is None,
        float(params.p_a_prior),
        float(params.p_b_init_m2),
        float(params.gps_share),
        float(params.gps_tau_s),
        float(params.nis_gate),
        reacquire,
        writable_f64(fixes.z_baro_m),
        writable_f64(fixes.z_ref_m),
        writable_f64(fixes.r_ref_m2),
        writable_f64(fixes.dt_s),
        q_a,
        q_b,
        means,
        covs,
        inn,
        inn_var,
        loglik,
        n_eff,
        alpha,
        node_a,
        gated,
        reacq,
        np.empty((14, max(m, reacquire, 1)), dtype=np.float64),
    )
    if status >= 0:
        raise ValueError(
            "moving ZSB innovation variance is not positive (P, R_o and R_ref are all 0 "
            "or a measurement is not finite)"
        )
    return finish_moving_output(
        params, means, covs, inn, inn_var, loglik, n_eff, alpha, node_a, gated, reacq, q_a, q_b
    )


def first_call() -> None:
    """Compile :func:`_moving_loop` (or load it from numba's cache) with a two-fix flight."""
    params = ZsbParams(
        a_grid=np.array([-0.01, 0.01]), q_a_per_m=0.0, q_a_per_s=1e-6, q_b_per_m=0.0,
        q_b_per_s=0.01, r_o_m2=1.0, h0_m=0.0,
    )  # fmt: skip
    ones = np.ones(2)
    moving_filter_compiled(params, FixInputs(ones, ones, ones, ones, ones))
