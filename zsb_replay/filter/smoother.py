"""RTS smoothing of the ZSB's collapsed joint Gaussian (algorithm.md §7), pure numpy.

(The backward pass itself is :func:`~zsb_replay.filter.rts.rts_backward`, run through
:func:`~zsb_replay.filter.dispatch.run_rts_backward`: compiled when it loads.)

The forward pass (either form) leaves, after every fix k, the mean x_k of (a, b, e) and its
covariance S_k (the moving form carries the full 3 x 3; for the paper form it is built from
a_var, cov_ab and P with e = 0). The dynamics are random walks in a and b and a
Gauss-Markov process in e (F = diag(1, 1, phi)), with Q_{k+1} = diag(Q_a, Q_b,
(1 - phi^2) s_e^2) of the interval ending at fix k+1. Backward from the last fix:

    P_{k+1|k} = F S_k F^T + Q_{k+1}
    G_k       = S_k F^T P_{k+1|k}^+
    x_k^s     = x_k + G_k (x_{k+1}^s - F x_k)
    S_k^s     = S_k + G_k (S_{k+1}^s - P_{k+1|k}) G_k^T

(^+: the pseudo-inverse, so a state with zero variance, such as e without a correlated GPS
part, just passes through). At the last fix the smoothed estimate is the forward one, by
construction. The a-b line that the data pin down is smoothed jointly, never component by
component (the two-filter fusion of algorithm.md §4 did that and could make the height worse
than the forward filter). The smoother does not reach back across a fix where the forward
filter re-acquired the bias (the filter's prior was discarded there): the fix before it keeps
its forward estimate.

Between fixes (:func:`smooth_rows`) the smoothed mean is interpolated linearly in the
accumulated variance (a random-walk bridge); see :func:`interpolate_rows` for the variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compensate import I64, RowEstimates, interpolate_rows
from .dispatch import run_rts_backward, run_zsb_filter
from .moving import gps_split
from .zsb import F64, FixInputs, ZsbOutput, ZsbParams, process_noise

__all__ = [
    "SmootherOutput",
    "forward_states",
    "interpolate_rows",
    "rts_gains",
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
        cov_ab_m: Smoothed cross covariance of a and b (m).
        state_cov: (n, 3, 3) smoothed covariance of (a, b, e).
        gps_err_m: (n,) smoothed mean of the correlated GPS error e (m).
    """

    a: F64
    a_var: F64
    b_m: F64
    b_var_m2: F64
    cov_ab_m: F64
    state_cov: F64
    gps_err_m: F64

    def __len__(self) -> int:
        return int(self.a.size)


def forward_states(forward: ZsbOutput) -> tuple[F64, F64]:
    """The forward filter's (n, 3) means and (n, 3, 3) covariances of (a, b, e).

    Args:
        forward: Either form's output; the paper form has no e (mean and variance 0).

    Returns:
        (means, covariances).
    """
    n = len(forward)
    x = np.zeros((n, 3), dtype=np.float64)
    x[:, 0], x[:, 1] = forward.a, forward.b_m
    if forward.state_cov is not None and forward.gps_err_m is not None:
        x[:, 2] = forward.gps_err_m
        return x, np.array(forward.state_cov, dtype=np.float64, copy=True)
    cov = np.zeros((n, 3, 3), dtype=np.float64)
    cov[:, 0, 0] = forward.a_var
    cov[:, 0, 1] = cov[:, 1, 0] = forward.cov_ab_m
    cov[:, 1, 1] = forward.p_b_m2
    return x, cov


def _transitions(params: ZsbParams, fixes: FixInputs, moving: bool) -> tuple[F64, F64]:
    """Per fix k, F's e-factor phi and Q of the interval ending at k: (n,), (n, 3, 3)."""
    n = len(fixes)
    q_a, q_b = process_noise(params, fixes.dt_s, fixes.dl_m)
    phi = np.zeros(n, dtype=np.float64)
    q = np.zeros((n, 3, 3), dtype=np.float64)
    q[:, 0, 0], q[:, 1, 1] = q_a, q_b
    if moving and params.gps_share > 0.0 and params.gps_tau_s > 0.0:
        for k in range(n):
            s_e2, _, phi_k = gps_split(params, float(fixes.r_ref_m2[k]), float(fixes.dt_s[k]))
            phi[k] = phi_k
            q[k, 2, 2] = (1.0 - phi_k * phi_k) * s_e2
    return phi, q


def rts_gains(s_f: F64, phi: F64, q: F64) -> tuple[F64, F64]:
    """The RTS gains G_k and one-step predictions P_{k+1|k} for k = 0..n-2.

    Args:
        s_f: (n, 3, 3) forward covariances S_k.
        phi: (n,) e-factor of the interval ending at each fix.
        q: (n, 3, 3) process noise of the interval ending at each fix.

    Returns:
        (G, P_pred), each (n-1, 3, 3).
    """
    f = np.ones((phi.size, 3), dtype=np.float64)
    f[:, 2] = phi
    f_next = f[1:]  # F_{k+1} = diag(1, 1, phi_{k+1}) for the interval k..k+1
    s_k = s_f[:-1]
    sft = s_k * f_next[:, None, :]  # S_k F^T
    p_pred = f_next[:, :, None] * sft + q[1:]  # F S_k F^T + Q_{k+1}
    p_pred = 0.5 * (p_pred + np.swapaxes(p_pred, 1, 2))
    gain = sft @ np.linalg.pinv(p_pred, rcond=1e-13, hermitian=True)
    return gain, p_pred


def zsb_smooth(
    params: ZsbParams,
    fixes: FixInputs,
    forward: ZsbOutput | None = None,
    *,
    kernel: str = "numpy",
) -> SmootherOutput:
    """RTS smoothing of the forward ZSB estimates at every fix (algorithm.md §7).

    Args:
        params: Filter parameters (the forward pass's).
        fixes: The fixes in time order.
        forward: The forward run of the filter if already computed.
        kernel: Which form of the forward loop runs when ``forward`` is None (see
            :func:`~zsb_replay.filter.dispatch.run_zsb_filter`), and of the backward pass
            (:func:`~zsb_replay.filter.dispatch.run_rts_backward`): ``"numpy"`` the numpy
            form, otherwise the compiled one when it loads.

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
    x_f, s_f = forward_states(forward)
    if n > 1:
        phi, q = _transitions(params, fixes, forward.state_cov is not None)
        gain, p_pred = rts_gains(s_f, phi, q)
        f = np.ones((n, 3), dtype=np.float64)
        f[:, 2] = phi
        cut = np.zeros(n, dtype=bool)
        if forward.reacquired is not None:
            cut[:] = forward.reacquired
        backward = "numpy" if kernel == "numpy" else "auto"
        x_s, s_s = run_rts_backward(x_f, s_f, gain, p_pred, f, cut, backward)
    else:
        x_s, s_s = x_f.copy(), s_f.copy()
    return SmootherOutput(
        a=x_s[:, 0].copy(),
        a_var=s_s[:, 0, 0].copy(),
        b_m=x_s[:, 1].copy(),
        b_var_m2=s_s[:, 1, 1].copy(),
        cov_ab_m=s_s[:, 0, 1].copy(),
        state_cov=s_s,
        gps_err_m=x_s[:, 2].copy(),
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
