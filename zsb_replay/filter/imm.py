"""The paper's reference [1] style estimator: an IMM over the hypothesis grid (algorithm.md §5).

Where the ZSB collapses all hypotheses to one (a, b, P) every epoch, here every candidate
a_j keeps its own bias filter (b_j, P_j) and mode probability mu_j, and the hypotheses are
mixed through transition probabilities (interacting multiple models).

**Cells.** Candidate a_i stands for the cell [e_i, e_(i+1)] of scale factors nearest to it:
the edges lie halfway between neighbouring candidates and the outer cells reach to -inf
and +inf. A random walk N(a_j, Q_a) started on candidate j lands in cell i with

    T_ij = integral over cell i of N(x; a_j, Q_a) dx                (from j to i)

(columns sum to 1; Q_a = 0 gives the identity). Sampling the normal at the grid points
instead would make T the identity for any realistic Q_a (sqrt(Q_a) ~ 1e-4 per fix against a
2.5e-3 spacing) and the IMM a pinned filter. The cell masses are computed from ``erfc`` of
the edges' distances in units of sqrt(2 Q_a), in the tail that keeps their relative
accuracy; a tail mass that underflows is exactly 0.

**Start.** The initial mode probabilities spread the prior on a over the cells:
c_i = the mass of N(a_init, p_a + Q_a) in cell i, with p_a the prior variance of a (the
params' ``p_a_init`` where they carry one, else the variance (a_max - a_min)^2 / 12 of a
uniform prior on the grid's span) and Q_a that of the interval before the first fix. Every
b_j starts at b_init (or "auto" from the first fix) with P_j = p_b_init.

**Per fix**, with Q_a, Q_b of the interval before it:

    c_i    = sum_j T_ij mu_j                                 (predicted mode probability)
    mu_j|i = T_ij mu_j / c_i                                 (mixing weights)
    b_0i   = sum_j mu_j|i b_j
    P_0i   = sum_j mu_j|i (P_j + (b_j - b_0i)^2)
    P-     = P_0i + Q_b
    r_i    = (z_baro - h0) - (1 + a_i)(z_ref - h0) - b_0i
    S_i    = P- + R_o + (1 + a_i)^2 R_ref,   K_i = P- / S_i
    b_i    = b_0i + K_i r_i,                 P_i = K_i (R_o + (1 + a_i)^2 R_ref)
    mu_i  ∝ N(r_i; S_i) c_i                  (log domain, log-sum-exp)

A mode with c_i = 0 (unreachable) is not mixed: it updates its own previous (b_i, P_i)
and its mu_i is 0. The outputs are the mixture moments a = sum mu_i a_i, a_var = sum mu_i
(a_i - a)^2, b = sum mu_i b_i, P_b = sum mu_i (P_i + (b_i - b)^2), cov_ab = sum mu_i
(a_i - a)(b_i - b).

Three forms, held together by tests: the plain loop of ``tests/test_filter_imm.py``; this
numpy form (:func:`imm_filter`: the m x m mixing as matrix operations, T kept for the last
few distinct Q_a); the compiled one (:mod:`zsb_replay.filter._compiled_imm`, chosen by
:func:`zsb_replay.filter.dispatch.run_imm_filter`), which evaluates only the band of T
that is not exactly 0.

This module imports only numpy and the standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .compensate import I64, RowEstimates, compensate
from .zsb import F64, FixInputs, ZsbParams, process_noise

__all__ = [
    "ERFC_ZERO",
    "ImmOutput",
    "cell_edges",
    "cell_masses",
    "check_imm_fixes",
    "imm_filter",
    "imm_rows",
    "prior_a_var",
    "transition_matrix",
]

_LOG_2PI = math.log(2.0 * math.pi)
_T_CACHE_SIZE = 8

#: erfc(x) is exactly 0.0 in float64 from x = 27.2264 on; beyond this it is not evaluated.
ERFC_ZERO = 27.5


@dataclass(frozen=True, eq=False)
class ImmOutput:
    """IMM estimates at every fix; each array has length n (``mu`` is (n, m)).

    Attributes:
        a: Mixture mean of a (dimensionless).
        a_var: Mixture variance of a (hypothesis spread, dimensionless^2).
        b_m: Mixture mean of b (m).
        p_b_m2: Mixture variance of b: sum mu_j (P_j + (b_j - b)^2) (m^2).
        cov_ab_m: sum mu_j (a_j - a)(b_j - b) (m).
        mu: (n, m) mode probabilities after each epoch, each row summing to 1.
    """

    a: F64
    a_var: F64
    b_m: F64
    p_b_m2: F64
    cov_ab_m: F64
    mu: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.a.size)


def cell_edges(grid: F64) -> F64:
    """The m - 1 inner cell edges: halfway between neighbouring candidates (dimensionless)."""
    edges: F64 = 0.5 * (grid[:-1] + grid[1:])
    return edges


def prior_a_var(params: ZsbParams) -> float:
    """The prior variance of a: ``params.p_a_init`` if set, else a uniform prior's on the grid.

    Returns:
        The variance (dimensionless^2): (a_max - a_min)^2 / 12 without ``p_a_init``.
    """
    value = getattr(params, "p_a_init", None)
    if value is not None:
        return float(value)
    span = float(params.a_grid[-1] - params.a_grid[0])
    return span * span / 12.0


def _erfc_nonneg(x: F64) -> F64:
    """erfc(x) for x >= 0 (inf allowed), element-wise; 0.0 where it underflows."""
    out = np.zeros(x.shape, dtype=np.float64)
    live = x < ERFC_ZERO
    out[live] = [math.erfc(v) for v in x[live].tolist()]
    return out


def _masses(lo: F64, hi: F64) -> F64:
    """Mass of N(0, 1/2) on [lo, hi] (erfc units: u = (edge - mean) / sqrt(2 var)), lo <= hi.

    Every erfc argument is >= 0: a cell above the mean is (erfc(lo) - erfc(hi)) / 2, one
    below it (erfc(-hi) - erfc(-lo)) / 2, the one holding it 1 - (erfc(-lo) + erfc(hi)) / 2.
    """
    above = lo >= 0.0
    below = hi <= 0.0
    mid = ~(above | below)
    out = np.empty(lo.shape, dtype=np.float64)
    out[above] = 0.5 * (_erfc_nonneg(lo[above]) - _erfc_nonneg(hi[above]))
    out[below] = 0.5 * (_erfc_nonneg(-hi[below]) - _erfc_nonneg(-lo[below]))
    out[mid] = 1.0 - 0.5 * (_erfc_nonneg(-lo[mid]) + _erfc_nonneg(hi[mid]))
    return out


def cell_masses(grid: F64, mean: float, var: float) -> F64:
    """Probability of each candidate's cell under N(mean, var).

    Args:
        grid: (m,) ascending candidates (dimensionless).
        mean: Mean of the normal (dimensionless).
        var: Its variance (dimensionless^2); 0 puts all mass on the cell holding ``mean``
            (the nearest candidate, the lower one on a tie).

    Returns:
        (m,) cell masses, summing to 1 to rounding.
    """
    edges = cell_edges(grid)
    if not var > 0.0:
        out = np.zeros(grid.size, dtype=np.float64)
        out[int(np.searchsorted(edges, mean, side="left"))] = 1.0
        return out
    scale = math.sqrt(2.0 * var)
    u = (edges - mean) / scale
    lo = np.concatenate(([-math.inf], u))
    hi = np.concatenate((u, [math.inf]))
    return _masses(lo, hi)


def transition_matrix(grid: F64, q_a: float) -> F64:
    """Transition probabilities between the candidates' cells over one interval.

    Args:
        grid: (m,) ascending candidate scale-factor errors (dimensionless).
        q_a: Random-walk variance Q_a of the interval (dimensionless^2).

    Returns:
        (m, m) T with T[i, j] the probability of moving from cell j to cell i (each column
        sums to 1); the identity when Q_a is 0.
    """
    m = grid.size
    if not q_a > 0.0:
        return np.eye(m, dtype=np.float64)
    edges = cell_edges(grid)
    scale = math.sqrt(2.0 * q_a)
    u = (edges[:, None] - grid[None, :]) / scale  # u[k, j]: edge k seen from candidate j
    lo = np.concatenate((np.full((1, m), -math.inf), u))  # lower edge of cell i, row i
    hi = np.concatenate((u, np.full((1, m), math.inf)))
    return _masses(lo.ravel(), hi.ravel()).reshape(m, m)


def check_imm_fixes(fixes: FixInputs) -> None:
    """Raise ValueError unless the fixes are finite (and the variances, dt, dl >= 0)."""
    if not (np.all(np.isfinite(fixes.z_baro_m)) and np.all(np.isfinite(fixes.z_ref_m))):
        raise ValueError("FixInputs altitudes must be finite")
    for name in ("r_ref_m2", "dt_s", "dl_m"):
        arr = getattr(fixes, name)
        if not np.all(np.isfinite(arr) & (arr >= 0.0)):
            raise ValueError(f"FixInputs.{name} must be finite and >= 0")


def imm_filter(params: ZsbParams, fixes: FixInputs) -> ImmOutput:
    """Run the IMM over every fix (the numpy form).

    Args:
        params: Filter parameters (grid, process noise, R_o, h0, initial values).
        fixes: The fixes in time order.

    Returns:
        The mixture estimates and mode probabilities at every fix.

    Raises:
        ValueError: On non-finite or negative measurements, or a non-positive innovation
            variance (P, R_o and R_ref all 0).
    """
    check_imm_fixes(fixes)
    n = len(fixes)
    grid = params.a_grid
    m = grid.size
    h0 = float(params.h0_m)
    r_o = float(params.r_o_m2)
    one_plus_a = 1.0 + grid
    q_a, q_b = process_noise(params, fixes.dt_s, fixes.dl_m)

    a_col = np.empty(n, dtype=np.float64)
    a_var_col = np.empty(n, dtype=np.float64)
    b_col = np.empty(n, dtype=np.float64)
    p_col = np.empty(n, dtype=np.float64)
    cov_col = np.empty(n, dtype=np.float64)
    mu_out = np.empty((n, m), dtype=np.float64)

    cache: dict[float, F64] = {}
    b = np.zeros(m, dtype=np.float64)
    p = np.zeros(m, dtype=np.float64)
    mu = np.zeros(m, dtype=np.float64)
    for k in range(n):
        zb = float(fixes.z_baro_m[k]) - h0
        zr = float(fixes.z_ref_m[k]) - h0
        qa_k = float(q_a[k])
        if k == 0:
            a0 = float(params.a_init)
            b0 = (zb - (1.0 + a0) * zr) if params.b_init_m is None else float(params.b_init_m)
            c = cell_masses(grid, a0, prior_a_var(params) + qa_k)
            b_mix = np.full(m, b0)
            p_mix = np.full(m, float(params.p_b_init_m2))
        elif not qa_k > 0.0:
            c, b_mix, p_mix = mu, b, p  # T = I: no mixing
        else:
            t = cache.get(qa_k)
            if t is None:
                if len(cache) >= _T_CACHE_SIZE:
                    cache.pop(next(iter(cache)))
                t = cache[qa_k] = transition_matrix(grid, qa_k)
            joint = t * mu[None, :]  # T_ij mu_j; mu_j|i = joint_ij / c_i
            c = t @ mu
            reach = c > 0.0
            c_safe = np.where(reach, c, 1.0)
            b_mix = np.where(reach, (joint @ b) / c_safe, b)
            # P_0i = sum_j mu_j|i (P_j + (b_j - b_0i)^2), without the cancellation of
            # E[b^2] - E[b]^2.
            spread = b[None, :] - b_mix[:, None]
            spread *= spread
            spread += p[None, :]
            p_mix = np.where(reach, np.einsum("ij,ij->i", joint, spread) / c_safe, p)

        p_pred = p_mix + float(q_b[k])
        r_meas = r_o + one_plus_a * one_plus_a * float(fixes.r_ref_m2[k])
        s = p_pred + r_meas
        if not np.all(s > 0.0):
            raise ValueError("IMM innovation variance is not positive (P, R_o and R_ref are all 0)")
        r = (zb - one_plus_a * zr) - b_mix
        gain = p_pred / s
        b = b_mix + gain * r
        p = gain * r_meas  # (1 - K) P-, without the cancellation
        with np.errstate(divide="ignore"):
            log_mu = -0.5 * (_LOG_2PI + np.log(s) + r * r / s) + np.log(c)
        mu = np.exp(log_mu - np.max(log_mu))
        mu /= np.sum(mu)

        a_hat = float(mu @ grid)
        b_hat = float(mu @ b)
        da = grid - a_hat
        db = b - b_hat
        a_col[k] = a_hat
        a_var_col[k] = float(mu @ (da * da))
        b_col[k] = b_hat
        p_col[k] = float(mu @ (p + db * db))
        cov_col[k] = float(mu @ (da * db))
        mu_out[k] = mu
    return ImmOutput(a=a_col, a_var=a_var_col, b_m=b_col, p_b_m2=p_col, cov_ab_m=cov_col, mu=mu_out)


def imm_rows(
    params: ZsbParams,
    out: ImmOutput,
    fix_t_s: F64,
    fix_row: I64,
    fix_dt_s: F64,
    fix_dl_m: F64,
    row_t_s: F64,
    row_baro_m: F64,
) -> RowEstimates:
    """Causal per-row reference heights from IMM estimates, as compensate does for the ZSB.

    Arguments as :func:`~zsb_replay.filter.compensate.compensate` with the IMM's output.
    Rows before the first fix take (a_init, 0, b_init_m, p_b_init_m2) when b_init_m is
    given, NaN for "auto".

    Returns:
        The per-row estimates, heights and 1-sigma.

    Raises:
        ValueError: On arrays of the wrong shape or a decreasing ``fix_row``.
    """
    return compensate(params, out, fix_t_s, fix_row, fix_dt_s, fix_dl_m, row_t_s, row_baro_m)
