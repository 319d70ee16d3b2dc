"""Forward-backward (two-filter) smoothing of the ZSB estimates (algorithm.md §4), pure numpy.

The same ZSB recursion (:func:`~zsb_replay.filter.zsb.zsb_filter`, or its compiled form:
both passes go through :func:`~zsb_replay.filter.dispatch.run_zsb_filter`) runs a second
time over the time-reversed fixes. Interval k..k+1 gets the same process noise in both directions
(Q from dt_{k+1}, dl_{k+1}), and the backward filter starts at the last fix the way the
forward one starts at the first: a = a_init, b "auto" from that fix, P = p_b_init.

At fix k the forward *filtered* estimate (which has used fixes 0..k) is fused with the
backward *predicted* estimate (the backward filtered estimate at k+1, which has used fixes
k+1..n-1, propagated over interval k..k+1), so no fix counts twice:

    a-side:  forward (a_f, a_var_f)            backward (a_b[k+1], a_var_b[k+1] + Q_a,k+1)
    b-side:  forward (b_f, P_f)                backward (b_b[k+1], P_b[k+1] + Q_b,k+1)
    fused:   x_s = w x_f + (1 - w) x_b,  w = v_b / (v_f + v_b),  v_s = v_f v_b / (v_f + v_b)

separately for a and b (inverse-variance weighting). A zero variance takes all the weight;
both zero give the mean with variance 0. With the two sides treated as independent, the
cross term of the fused pair is cov_s = w_a w_b cov_f + (1 - w_a)(1 - w_b) cov_b: the
covariance of that linear combination, so (a_var, cov, b_var) stays positive semi-definite.
At the last fix there is no backward prediction and the smoothed values are the forward ones.

Between fixes (:func:`smooth_rows`) a and b are interpolated linearly in time; see
:func:`interpolate_rows` for the variance.

Caveat: the backward pass's prior (a_init pinned, b from the last fix) is not
uninformative, and both passes share a_init; the fusion treats them as independent, as
the design card asks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .compensate import (
    I64,
    FixEstimates,
    RowEstimates,
    _last_speed_m_per_s,
    check_row_inputs,
    row_heights,
)
from .dispatch import run_zsb_filter
from .zsb import F64, FixInputs, ZsbOutput, ZsbParams, process_noise

__all__ = [
    "SmootherOutput",
    "backward_fixes",
    "fuse",
    "interpolate_rows",
    "smooth_rows",
    "zsb_smooth",
]


@dataclass(frozen=True, eq=False)
class SmootherOutput:
    """Smoothed ZSB estimates at every fix; each array has length n.

    Attributes:
        a: Smoothed scale-factor error (dimensionless).
        a_var: Its variance (dimensionless^2).
        b_m: Smoothed bias (m).
        b_var_m2: Its variance (m^2).
        cov_ab_m: Cross term of the fused pair (m), see the module docstring.
        backward: The backward filter's outputs, re-ordered to forward time (index k is
            fix k; its ``q_a``/``q_b`` at k are those of interval k..k+1, 0 at the last).
    """

    a: F64
    a_var: F64
    b_m: F64
    b_var_m2: F64
    cov_ab_m: F64
    backward: ZsbOutput

    def __len__(self) -> int:
        return int(self.a.size)


def backward_fixes(fixes: FixInputs) -> FixInputs:
    """The fixes in reversed time order, each interval keeping its own dt and dl.

    Backward epoch j is fix n-1-j; the interval before it (from fix n-j) is forward
    interval n-1-j..n-j, whose dt and dl are stored at forward index n-j.

    Args:
        fixes: The fixes in forward time order.

    Returns:
        The reversed fixes, dt = dl = 0 at the first backward epoch.
    """
    zero = np.zeros(min(len(fixes), 1), dtype=np.float64)
    return FixInputs(
        z_baro_m=fixes.z_baro_m[::-1].copy(),
        z_ref_m=fixes.z_ref_m[::-1].copy(),
        r_ref_m2=fixes.r_ref_m2[::-1].copy(),
        dt_s=np.concatenate([zero, fixes.dt_s[:0:-1]]),
        dl_m=np.concatenate([zero, fixes.dl_m[:0:-1]]),
    )


def _reverse(out: ZsbOutput) -> ZsbOutput:
    """A backward run re-ordered to forward time (q_a/q_b shifted to the interval after)."""
    n = len(out)
    zero = np.zeros(min(n, 1), dtype=np.float64)
    return ZsbOutput(
        a=out.a[::-1].copy(),
        a_var=out.a_var[::-1].copy(),
        b_m=out.b_m[::-1].copy(),
        p_b_m2=out.p_b_m2[::-1].copy(),
        cov_ab_m=out.cov_ab_m[::-1].copy(),
        innovation_m=out.innovation_m[::-1].copy(),
        innovation_var_m2=out.innovation_var_m2[::-1].copy(),
        nis=out.nis[::-1].copy(),
        n_eff=out.n_eff[::-1].copy(),
        q_a=np.concatenate([out.q_a[:0:-1], zero]),
        q_b=np.concatenate([out.q_b[:0:-1], zero]),
        alpha=out.alpha[::-1].copy(),
        warnings=out.warnings,
    )


def fuse(x_f: F64, v_f: F64, x_b: F64, v_b: F64) -> tuple[F64, F64, F64]:
    """Inverse-variance fusion of two independent estimates, elementwise.

    Args:
        x_f: First estimate.
        v_f: Its variance (>= 0).
        x_b: Second estimate.
        v_b: Its variance (>= 0).

    Returns:
        (x, v, w): the fused estimate, its variance v_f v_b / (v_f + v_b), and the weight
        w = v_b / (v_f + v_b) of the first estimate (x = w x_f + (1 - w) x_b). A zero
        variance takes all the weight; both zero give w = 1/2 (the mean) and v = 0.
    """
    total = v_f + v_b
    both_zero = ~(total > 0.0)
    safe = np.where(both_zero, 1.0, total)
    w: F64 = np.where(both_zero, 0.5, v_b / safe)
    x: F64 = w * x_f + (1.0 - w) * x_b
    # w v_f and (1 - w) v_b are equal in exact arithmetic; the smaller one keeps the
    # fused variance at or below both inputs after rounding.
    v: F64 = np.minimum(w * v_f, (1.0 - w) * v_b)
    return x, v, w


def zsb_smooth(
    params: ZsbParams,
    fixes: FixInputs,
    forward: ZsbOutput | None = None,
    *,
    kernel: str = "numpy",
) -> SmootherOutput:
    """Two-filter smoothing of the ZSB estimates at every fix.

    Args:
        params: Filter parameters (the backward pass uses them with b_init "auto").
        fixes: The fixes in time order.
        forward: The forward run of ``zsb_filter(params, fixes)`` if already computed.
        kernel: Which form of the ZSB loop runs the passes: ``"numpy"`` (the reference
            :func:`~zsb_replay.filter.zsb.zsb_filter`, the default), ``"compiled"`` or
            ``"auto"`` (see :func:`~zsb_replay.filter.dispatch.run_zsb_filter`; the
            pipeline passes the kernel it chose).

    Returns:
        The smoothed estimates; at the last fix exactly the forward ones.

    Raises:
        ValueError: On malformed measurements, or a ``forward`` of another length.
    """
    n = len(fixes)
    if forward is None:
        forward = run_zsb_filter(params, fixes, kernel)
    elif len(forward) != n:
        raise ValueError(f"zsb_smooth: forward has {len(forward)} epochs, fixes have {n}")
    back_params = dataclasses.replace(params, b_init_m=None)
    backward = _reverse(run_zsb_filter(back_params, backward_fixes(fixes), kernel))

    a = forward.a.copy()
    a_var = forward.a_var.copy()
    b = forward.b_m.copy()
    b_var = forward.p_b_m2.copy()
    cov = forward.cov_ab_m.copy()
    if n > 1:
        # Backward prediction at fix k: backward filtered at k+1 plus Q of interval k..k+1.
        q_a, q_b = backward.q_a[:-1], backward.q_b[:-1]
        a_s, a_var_s, w_a = fuse(
            forward.a[:-1], forward.a_var[:-1], backward.a[1:], backward.a_var[1:] + q_a
        )
        b_s, b_var_s, w_b = fuse(
            forward.b_m[:-1], forward.p_b_m2[:-1], backward.b_m[1:], backward.p_b_m2[1:] + q_b
        )
        cov_s = (
            w_a * w_b * forward.cov_ab_m[:-1] + (1.0 - w_a) * (1.0 - w_b) * (backward.cov_ab_m[1:])
        )
        a[:-1], a_var[:-1], b[:-1], b_var[:-1], cov[:-1] = a_s, a_var_s, b_s, b_var_s, cov_s
    return SmootherOutput(a=a, a_var=a_var, b_m=b, b_var_m2=b_var, cov_ab_m=cov, backward=backward)


def _first_speed_m_per_s(dt_s: F64, dl_m: F64) -> float:
    """Horizontal speed of the first interval with dt > 0 (0 if none), m/s."""
    moving = np.flatnonzero(dt_s > 0.0)
    if moving.size == 0:
        return 0.0
    k = int(moving[0])
    return float(dl_m[k] / dt_s[k])


def interpolate_rows(
    params: ZsbParams,
    est: FixEstimates,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
) -> RowEstimates:
    """Non-causal per-row estimates from smoothed per-fix estimates.

    A row j between fix k (``fix_row[k] <= j``) and fix k+1 (``fix_row[k+1] > j``), at
    lambda = (t_j - t_k) / (t_{k+1} - t_k), takes

        x_j     = (1 - lambda) x_k + lambda x_{k+1}                    (x = a, b, cov_ab)
        var x_j = (1 - lambda) V_k + lambda V_{k+1} + lambda (1 - lambda) Q_{k+1}

    with Q_{k+1} = (Q_a, Q_b) of that interval from its dt and dl (the speed is taken as
    constant within an interval, so the accumulated variance is linear in time and the
    smoothed mean of the random walk is linear in time). Why this variance: given the
    values at both fixes, a random walk in between is a Brownian bridge with mean
    (1 - lambda) x_k + lambda x_{k+1} and variance lambda (1 - lambda) Q_{k+1}; and for any
    cross-covariance between the two fixes' errors,
    Var((1 - lambda) X + lambda Y) = (1 - lambda) Var X + lambda Var Y
    - lambda (1 - lambda) Var(X - Y), so the linear interpolation of the end covariances
    (a_var, cov_ab, b_var as one 2x2 matrix) bounds the unknown term from above. The row
    covariance is therefore conservative, exact at the fixes, and stays positive
    semi-definite.

    Rows before the first fix hold the first fix's values and rows after the last hold the
    last's, the variances growing with the elapsed time (and the distance at the speed of
    the first / last interval with dt > 0), as in :func:`compensate`. An interval with
    t_{k+1} = t_k holds no row; lambda is taken as 0 if one ever does.

    Args:
        params: The parameters the estimator ran with (process noise, R_o, h0).
        est: (a, a_var, b_m, b_var_m2, cov_ab_m) at the n fixes.
        fix_t_s: (n,) fix times (s), non-decreasing.
        fix_row: (n,) first baro row at or after each fix (non-decreasing).
        fix_dt_s: (n,) time since the previous fix (s), as given to the filter.
        fix_dl_m: (n,) horizontal distance since the previous fix (m).
        row_t_s: (n_rows,) baro sample times (s).
        row_baro_m: (n_rows,) baro altitudes z (m).

    Returns:
        The per-row estimates; ``fix_index`` is the fix at or before the row (-1 before the
        first). All NaN when there is no fix.

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    est_a, est_a_var, est_b, est_b_var, est_cov = (np.asarray(e, dtype=np.float64) for e in est)
    n = int(est_a.size)
    fix_t, rows, dt_fix, dl_fix, t, z = check_row_inputs(
        n, fix_t_s, fix_row, fix_dt_s, fix_dl_m, row_t_s, row_baro_m
    )
    n_rows = t.size
    k = np.searchsorted(rows, np.arange(n_rows, dtype=np.int64), side="right") - 1
    fix_index = np.where(k >= 0, k, -1).astype(np.int64)
    if n == 0:
        nan = np.full(n_rows, math.nan)
        h, h_std = row_heights(params, z, nan, nan, nan, nan, nan)
        return RowEstimates(nan, nan.copy(), nan.copy(), nan.copy(), h, h_std, fix_index)

    before = k < 0
    after = k >= n - 1
    inside = ~(before | after)
    lo = np.clip(k, 0, n - 1)
    hi = np.minimum(lo + 1, n - 1)

    # Interior rows: linear interpolation plus the Brownian-bridge term.
    span = fix_t[hi] - fix_t[lo]
    lam = np.zeros(n_rows, dtype=np.float64)
    np.divide(t - fix_t[lo], span, out=lam, where=inside & (span > 0.0))
    lam = np.clip(lam, 0.0, 1.0)
    q_a, q_b = process_noise(params, dt_fix, dl_fix)
    bridge = lam * (1.0 - lam)

    def interp(values: F64) -> F64:
        out: F64 = (1.0 - lam) * values[lo] + lam * values[hi]
        return out

    a = interp(est_a)
    b = interp(est_b)
    cov = interp(est_cov)
    a_var = interp(est_a_var) + bridge * q_a[hi]
    b_var = interp(est_b_var) + bridge * q_b[hi]

    # Outside the fixes: hold the end value, the variance growing with elapsed time.
    end = np.where(before, 0, n - 1)
    speed = np.where(
        before, _first_speed_m_per_s(dt_fix, dl_fix), _last_speed_m_per_s(dt_fix, dl_fix)[n - 1]
    )
    elapsed = np.abs(t - fix_t[end])
    dist = speed * elapsed
    grow_a = params.q_a_per_m * dist + params.q_a_per_s * elapsed
    grow_b = params.q_b_per_m * dist + params.q_b_per_s * elapsed
    outside = ~inside
    a = np.where(outside, est_a[end], a)
    b = np.where(outside, est_b[end], b)
    cov = np.where(outside, est_cov[end], cov)
    a_var = np.where(outside, est_a_var[end] + grow_a, a_var)
    b_var = np.where(outside, est_b_var[end] + grow_b, b_var)

    h, h_std = row_heights(params, z, a, a_var, b, b_var, cov)
    return RowEstimates(
        a=a, a_var=a_var, b_m=b, b_var_m2=b_var, h_m=h, h_std_m=h_std, fix_index=fix_index
    )


def smooth_rows(
    params: ZsbParams,
    sm: SmootherOutput,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
) -> RowEstimates:
    """The smoothed reference height of every baro sample (not causal).

    Arguments as :func:`~zsb_replay.filter.compensate.compensate`, with the smoother's
    output in place of the forward filter's; the interpolation and its variance are
    described in :func:`interpolate_rows`.

    Returns:
        The per-row smoothed estimates, heights and 1-sigma.

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    return interpolate_rows(
        params,
        (sm.a, sm.a_var, sm.b_m, sm.b_var_m2, sm.cov_ab_m),
        fix_t_s,
        fix_row,
        fix_dt_s,
        fix_dl_m,
        row_t_s,
        row_baro_m,
    )
