"""The reference height of every baro sample (algorithm.md §3), pure numpy.

Each baro row j uses the estimates of the last fix k attached at or before it
(``fix_row[k] <= j``; the filter is causal). Between fixes a and b are held and their
variances grow with the time since the fix and the distance flown since it (the speed of
the last interval with dt > 0, times that time):

    a_var_j = a_var_k + q_a_per_m dl + q_a_per_s dt
    b_var_j = P_k     + q_b_per_m dl + q_b_per_s dt

and the height and its first-order standard deviation are, with u = z - h0 - b,

    h     = h0 + u / (1 + a)
    var_h = (b_var + R_o) / (1 + a)^2 + a_var u^2 / (1 + a)^4 + 2 cov_ab u / (1 + a)^3

Everything is vectorised over rows (``np.searchsorted``), no Python loop. The non-causal
counterpart of :func:`hold_rows`, :func:`interpolate_rows` (smoothed estimates interpolated
between fixes, algorithm.md §7), lives here too, for the ZSB's smoother and the KF2's RTS.
:func:`fixes_for_rows` says which few fixes a slice of rows needs, so the rows can be
computed a slice at a time over those fixes alone, with the same result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .zsb import F64, ZsbOutput, ZsbParams, process_noise

__all__ = [
    "FixEstimates",
    "RowEstimates",
    "check_row_inputs",
    "compensate",
    "fixes_for_rows",
    "hold_rows",
    "interpolate_rows",
    "row_heights",
]

I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class RowEstimates:
    """Estimates for every baro row; each array has length n_rows, NaN where none.

    Attributes:
        a: Scale-factor error used for the row (dimensionless).
        a_var: Its variance: hypothesis spread at the fix plus Q_a since (dimensionless^2).
        b_m: Bias used for the row (m).
        b_var_m2: Its variance: P at the fix plus Q_b since (m^2).
        h_m: Reference height h0 + (z - h0 - b) / (1 + a) (m).
        h_std_m: First-order standard deviation of h (m).
        fix_index: Index of the fix whose estimate the row uses; -1 before the first.
        cov_ab_m: Covariance of a and b used for the row (m), or None where the
            estimator has none.
    """

    a: F64
    a_var: F64
    b_m: F64
    b_var_m2: F64
    h_m: F64
    h_std_m: F64
    fix_index: I64
    cov_ab_m: F64 | None = None

    def __len__(self) -> int:
        return int(self.a.size)


def _as_1d(name: str, values: F64, n: int | None) -> F64:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or (n is not None and arr.size != n):
        want = "1-D" if n is None else f"1-D of length {n}"
        raise ValueError(f"compensate: {name} must be {want}, got shape {arr.shape}")
    return arr


def _last_speed_m_per_s(dt_s: F64, dl_m: F64) -> F64:
    """Horizontal speed dl/dt of the last interval with dt > 0 up to each fix (0 if none)."""
    n = dt_s.size
    moving = dt_s > 0.0
    idx = np.where(moving, np.arange(n), -1)
    last = np.maximum.accumulate(idx) if n else idx
    speed = np.zeros(n, dtype=np.float64)
    np.divide(dl_m, dt_s, out=speed, where=moving)
    result: F64 = np.where(last >= 0, speed[np.maximum(last, 0)], 0.0)
    return result


class MixtureEstimates(Protocol):
    """Per-fix estimates of a hypothesis mixture (the ZSB's, the IMM's): arrays of length n."""

    @property
    def a(self) -> F64: ...
    @property
    def a_var(self) -> F64: ...
    @property
    def b_m(self) -> F64: ...
    @property
    def p_b_m2(self) -> F64: ...
    @property
    def cov_ab_m(self) -> F64: ...


def compensate(
    params: ZsbParams,
    out: ZsbOutput | MixtureEstimates,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
) -> RowEstimates:
    """Compensate every baro sample with the latest ZSB estimates.

    Args:
        params: The parameters the filter ran with.
        out: The filter's outputs at the n fixes.
        fix_t_s: (n,) fix times (s), non-decreasing.
        fix_row: (n,) index of the first baro row at or after each fix's time
            (non-decreasing; several fixes may share a row; n_rows for a fix after the
            last row).
        fix_dt_s: (n,) time since the previous fix (s), as given to the filter.
        fix_dl_m: (n,) horizontal distance since the previous fix (m), as given to the filter.
        row_t_s: (n_rows,) baro sample times (s).
        row_baro_m: (n_rows,) baro altitudes z (m).

    Returns:
        The per-row estimates. Rows before the first fix hold the initial values
        (a_init, variance 0; b_init_m, p_b_init_m2) when b_init_m is given, NaN when it is
        "auto".

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    prior = None
    if params.b_init_m is not None:
        prior = (float(params.a_init), 0.0, float(params.b_init_m), float(params.p_b_init_m2))
    return hold_rows(
        params,
        (out.a, out.a_var, out.b_m, out.p_b_m2, out.cov_ab_m),
        fix_t_s,
        fix_row,
        fix_dt_s,
        fix_dl_m,
        row_t_s,
        row_baro_m,
        prior=prior,
    )


#: Per-fix estimates (a, a_var, b_m, b_var_m2, cov_ab_m), each (n,) float64.
FixEstimates = tuple[F64, F64, F64, F64, F64]


def check_row_inputs(
    n: int,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
) -> tuple[F64, I64, F64, F64, F64, F64]:
    """Validate and convert the per-fix and per-row arrays of :func:`compensate`.

    Returns:
        (fix_t_s, fix_row, fix_dt_s, fix_dl_m, row_t_s, row_baro_m) as float64 / int64.

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    fix_t = _as_1d("fix_t_s", fix_t_s, n)
    dt_fix = _as_1d("fix_dt_s", fix_dt_s, n)
    dl_fix = _as_1d("fix_dl_m", fix_dl_m, n)
    rows = np.asarray(fix_row)
    if rows.ndim != 1 or rows.size != n or not np.issubdtype(rows.dtype, np.integer):
        raise ValueError(f"compensate: fix_row must be 1-D integers of length {n}")
    rows = rows.astype(np.int64)
    if n > 1 and np.any(np.diff(rows) < 0):
        raise ValueError("compensate: fix_row must be non-decreasing")
    t = _as_1d("row_t_s", row_t_s, None)
    z = _as_1d("row_baro_m", row_baro_m, t.size)
    return fix_t, rows, dt_fix, dl_fix, t, z


def row_heights(
    params: ZsbParams, z_m: F64, a: F64, a_var: F64, b_m: F64, b_var_m2: F64, cov_ab_m: F64
) -> tuple[F64, F64]:
    """Reference height and its first-order 1-sigma from per-row estimates.

    With u = z - h0 - b: h = h0 + u / (1 + a) and
    var_h = (b_var + R_o) / (1 + a)^2 + a_var u^2 / (1 + a)^4 + 2 cov_ab u / (1 + a)^3.

    Returns:
        (h_m, h_std_m), NaN where an input is NaN.
    """
    h0 = float(params.h0_m)
    g = 1.0 + a
    u = z_m - h0 - b_m
    h: F64 = h0 + u / g
    var_h: F64 = (
        (b_var_m2 + params.r_o_m2) / (g * g) + a_var * u * u / g**4 + (2.0 * cov_ab_m * u / g**3)
    )
    h_std: F64 = np.sqrt(np.maximum(var_h, 0.0))  # NaN stays NaN
    return h, h_std


def hold_rows(
    params: ZsbParams,
    est: FixEstimates,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
    *,
    prior: tuple[float, float, float, float] | None,
) -> RowEstimates:
    """Causal per-row estimates from any per-fix (a, a_var, b, b_var, cov_ab) estimates.

    The body of :func:`compensate`, for any estimator with those five per-fix outputs.

    Args:
        params: The parameters the estimator ran with (process noise, R_o, h0).
        est: (a, a_var, b_m, b_var_m2, cov_ab_m) at the n fixes.
        fix_t_s: As :func:`compensate`.
        fix_row: As :func:`compensate`.
        fix_dt_s: As :func:`compensate`.
        fix_dl_m: As :func:`compensate`.
        row_t_s: As :func:`compensate`.
        row_baro_m: As :func:`compensate`.
        prior: (a, a_var, b_m, b_var_m2) for rows before the first fix, or None for NaN.

    Returns:
        The per-row estimates.

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    est_a, est_a_var, est_b, est_b_var, est_cov = est
    n = int(np.asarray(est_a).size)
    fix_t, rows, dt_fix, dl_fix, t, z = check_row_inputs(
        n, fix_t_s, fix_row, fix_dt_s, fix_dl_m, row_t_s, row_baro_m
    )
    n_rows = t.size

    # Row j uses the last fix k with fix_row[k] <= j.
    k = np.searchsorted(rows, np.arange(n_rows, dtype=np.int64), side="right") - 1
    has_fix = k >= 0
    kk = np.maximum(k, 0)

    a = np.full(n_rows, math.nan)
    a_var = np.full(n_rows, math.nan)
    b = np.full(n_rows, math.nan)
    b_var = np.full(n_rows, math.nan)
    cov = np.zeros(n_rows, dtype=np.float64)

    if n:
        speed = _last_speed_m_per_s(dt_fix, dl_fix)
        # Rows are at or after their fix by construction; clip rounding below zero.
        elapsed = np.maximum(t - fix_t[kk], 0.0)
        dist = speed[kk] * elapsed
        grow_a = params.q_a_per_m * dist + params.q_a_per_s * elapsed
        grow_b = params.q_b_per_m * dist + params.q_b_per_s * elapsed
        a = np.where(has_fix, est_a[kk], a)
        a_var = np.where(has_fix, est_a_var[kk] + grow_a, a_var)
        b = np.where(has_fix, est_b[kk], b)
        b_var = np.where(has_fix, est_b_var[kk] + grow_b, b_var)
        cov = np.where(has_fix, est_cov[kk], cov)

    if prior is not None:
        before = ~has_fix
        a[before], a_var[before], b[before], b_var[before] = prior

    h, h_std = row_heights(params, z, a, a_var, b, b_var, cov)
    return RowEstimates(
        a=a,
        a_var=a_var,
        b_m=b,
        b_var_m2=b_var,
        h_m=h,
        h_std_m=h_std,
        fix_index=np.where(has_fix, k, -1).astype(np.int64),
        cov_ab_m=np.where(np.isfinite(b), cov, np.nan),
    )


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
        return RowEstimates(
            nan, nan.copy(), nan.copy(), nan.copy(), h, h_std, fix_index, nan.copy()
        )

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
        a=a,
        a_var=a_var,
        b_m=b,
        b_var_m2=b_var,
        h_m=h,
        h_std_m=h_std,
        fix_index=fix_index,
        cov_ab_m=cov,
    )


#: Fixes looked at per step when :func:`fixes_for_rows` searches for an interval with
#: dt > 0 (the step grows fourfold each time; almost always the first fix looked at has one).
_SCAN_FIXES = 64


def _last_moving(dt_s: F64, k: int) -> int:
    """The last fix at or before ``k`` with dt > 0, or ``k`` when there is none."""
    stop, step = k + 1, _SCAN_FIXES
    while stop > 0:
        start = max(stop - step, 0)
        moving = np.flatnonzero(dt_s[start:stop] > 0.0)
        if moving.size:
            return start + int(moving[-1])
        stop, step = start, step * 4
    return k


def _first_moving(dt_s: F64, k: int) -> int:
    """The first fix at or after ``k`` with dt > 0, or -1 when there is none."""
    n = int(dt_s.shape[0])
    start, step = k, _SCAN_FIXES
    while start < n:
        stop = min(start + step, n)
        moving = np.flatnonzero(dt_s[start:stop] > 0.0)
        if moving.size:
            return start + int(moving[0])
        start, step = stop, step * 4
    return -1


def fixes_for_rows(fix_row: I64, fix_dt_s: F64, start: int, stop: int) -> slice:
    """The fixes that the per-row functions need for the rows ``start:stop`` alone.

    :func:`compensate`, :func:`hold_rows` and :func:`interpolate_rows` (and the estimators'
    row functions built on them) given only the fixes of the returned slice ``w`` (their
    estimates, times, dt and dl sliced by ``w``, ``fix_row[w] - start``) and the rows
    ``start:stop`` give the same values, bit for bit, as given every fix and every row and
    then sliced to ``start:stop``; only ``fix_index`` counts from ``w.start`` (add it where
    ``fix_index >= 0``). The slice holds:

    * from the last fix at or before row ``start`` (the fix that row holds), or from the
      last fix with dt > 0 before that one (the speed of the last interval with dt > 0
      grows the held variances), or from the first fix when row ``start`` has none;
    * to the fix after the one the last row holds (interpolation runs to the next fix);
    * when the first rows precede every fix: at least to the first fix with dt > 0 (its
      speed grows the variances of the rows before the first fix under interpolation).

    Args:
        fix_row: (n,) first baro row at or after each fix (non-decreasing), as
            :func:`compensate` takes it for every row of the flight.
        fix_dt_s: (n,) time since the previous fix (s).
        start: First row of the slice.
        stop: End row of the slice (exclusive).

    Returns:
        The slice of fixes (a few more than the slice's rows hold; empty for no row).
    """
    rows = np.asarray(fix_row)
    dt = np.asarray(fix_dt_s, dtype=np.float64)
    n = int(rows.shape[0])
    if stop <= start or n == 0:
        return slice(0, 0)
    held_first, held_last = (
        int(k) - 1 for k in np.searchsorted(rows, [start, stop - 1], side="right")
    )
    first = 0 if held_first < 0 else _last_moving(dt, held_first)
    end = min(held_last + 2, n)
    if held_first < 0:
        end = max(end, _first_moving(dt, end) + 1)
    return slice(first, end)
