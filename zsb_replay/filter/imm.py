"""The paper's reference [1] style estimator: an IMM over the hypothesis grid (algorithm.md §5).

Where the ZSB collapses all hypotheses to one (a, b, P) every epoch, here every candidate
a_j keeps its own bias filter (b_j, P_j) and mode probability mu_j, and the hypotheses are
mixed through transition probabilities (interacting multiple models). Per epoch, with
Q_a, Q_b from the interval before it:

    T_ij   = N(a_j - a_i; Q_a) / sum_j' N(a_j' - a_i; Q_a)      (from i to j; Q_a = 0: I)
    c_j    = sum_i T_ij mu_i                                    (predicted mode probability)
    mu_i|j = T_ij mu_i / c_j                                    (mixing weights)
    b_0j   = sum_i mu_i|j b_i
    P_0j   = sum_i mu_i|j (P_i + (b_i - b_0j)^2)
    P-     = P_0j + Q_b
    z_j    = (z_baro - h0) - (1 + a_j)(z_ref - h0),  r_j = z_j - b_0j
    S_j    = P- + R_o + (1 + a_j)^2 R_ref,   K_j = P- / S_j
    b_j    = b_0j + K_j r_j,                 P_j = (1 - K_j) P-
    mu_j  ∝ N(r_j; S_j) c_j                  (log domain, log-sum-exp)

and the outputs are the mixture moments a = sum mu_j a_j, a_var = sum mu_j (a_j - a)^2,
b = sum mu_j b_j, P_b = sum mu_j (P_j + (b_j - b)^2), cov_ab = sum mu_j (a_j - a)(b_j - b).

The first epoch takes the ZSB's first-epoch prior: c_j = N(a_j - a_init; Q_a) normalised
(the candidate nearest a_init when Q_a = 0), every b_j = b_init (or "auto" from the first
fix) and P_j = p_b_init.

Vectorised over hypotheses: the m x m mixing is a few matrix operations, and T is kept for
the last few distinct Q_a values (constant fix rate: one matrix for the whole flight).
A hypothesis with c_j = 0 (unreachable) keeps its previous (b_j, P_j); its mu_j is 0.

This module imports only numpy and the standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .compensate import I64, RowEstimates, compensate
from .zsb import F64, FixInputs, ZsbParams, process_noise

__all__ = ["ImmOutput", "imm_filter", "imm_rows", "transition_matrix"]

_LOG_2PI = math.log(2.0 * math.pi)
_T_CACHE_SIZE = 8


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


def transition_matrix(grid: F64, q_a: float) -> F64:
    """Transition probabilities between the candidates over one interval.

    Args:
        grid: (m,) candidate scale-factor errors (dimensionless).
        q_a: Random-walk variance Q_a of the interval (dimensionless^2).

    Returns:
        (m, m) T with T[i, j] proportional to N(a_j - a_i; Q_a), each row summing to 1;
        the identity when Q_a is 0.
    """
    d = grid[None, :] - grid[:, None]
    return _transition(d * d, q_a)


def _transition(d2: F64, q_a: float) -> F64:
    """:func:`transition_matrix` from the squared candidate differences d2[i, j]."""
    with np.errstate(over="ignore"):
        scale = -0.5 / q_a if q_a > 0.0 else -math.inf
    if not math.isfinite(scale):  # Q_a = 0 (or so small that 1 / Q_a overflows)
        return np.eye(d2.shape[0], dtype=np.float64)
    with np.errstate(over="ignore"):
        t = np.exp(d2 * scale)  # the row maximum is 1, at j = i
    t /= np.sum(t, axis=1, keepdims=True)
    return t


def _first_prior(grid: F64, a_init: float, q_a: float) -> F64:
    """Predicted mode probabilities at the first epoch: the ZSB's transition from a_init."""
    if q_a > 0.0:
        d = grid - a_init
        with np.errstate(over="ignore"):
            log_c = -0.5 * (d * d) / q_a
        w_max = float(np.max(log_c))
        if math.isfinite(w_max):
            c = np.exp(log_c - w_max)
            result: F64 = c / np.sum(c)
            return result
    c = np.zeros(grid.size, dtype=np.float64)
    c[int(np.argmin(np.abs(grid - a_init)))] = 1.0
    return c


def imm_filter(params: ZsbParams, fixes: FixInputs) -> ImmOutput:
    """Run the IMM over every fix.

    Args:
        params: Filter parameters (grid, process noise, R_o, h0, initial values).
        fixes: The fixes in time order.

    Returns:
        The mixture estimates and mode probabilities at every fix.

    Raises:
        ValueError: On non-finite or negative measurements, or a non-positive innovation
            variance (P, R_o and R_ref all 0).
    """
    if not (np.all(np.isfinite(fixes.z_baro_m)) and np.all(np.isfinite(fixes.z_ref_m))):
        raise ValueError("FixInputs altitudes must be finite")
    for name in ("r_ref_m2", "dt_s", "dl_m"):
        arr = getattr(fixes, name)
        if not np.all(np.isfinite(arr) & (arr >= 0.0)):
            raise ValueError(f"FixInputs.{name} must be finite and >= 0")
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

    diff = grid[None, :] - grid[:, None]
    d2 = diff * diff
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
            c = _first_prior(grid, a0, qa_k)
            b_mix = np.full(m, b0)
            p_mix = np.full(m, float(params.p_b_init_m2))
        elif not qa_k > 0.0:
            c, b_mix, p_mix = mu, b, p  # T = I: no mixing
        else:
            t = cache.get(qa_k)
            if t is None:
                if len(cache) >= _T_CACHE_SIZE:
                    cache.pop(next(iter(cache)))
                t = cache[qa_k] = _transition(d2, qa_k)
            joint = t * mu[:, None]  # T_ij mu_i; mu_i|j = joint_ij / c_j
            c = mu @ t
            reach = c > 0.0
            c_safe = np.where(reach, c, 1.0)
            b_mix = np.where(reach, (b @ joint) / c_safe, b)
            # P_0j = sum_i mu_i|j (P_i + (b_i - b_0j)^2), without the cancellation of
            # E[b^2] - E[b]^2.
            spread = b[:, None] - b_mix[None, :]
            spread *= spread
            spread += p[:, None]
            p_mix = np.where(reach, np.einsum("ij,ij->j", joint, spread) / c_safe, p)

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
