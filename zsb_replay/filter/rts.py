"""The backward pass of the ZSB's RTS smoother (algorithm.md §7), pure numpy: the reference.

Given the forward means and covariances and the gains and one-step predictions of
:func:`~zsb_replay.filter.smoother.rts_gains`, :func:`rts_backward` walks the fixes from the
last to the first:

    x_k^s = x_k + G_k (x_{k+1}^s - F_{k+1} x_k)
    S_k^s = S_k + G_k (S_{k+1}^s - P_{k+1|k}) G_k^T, symmetrised, negative variances
            (rounding around a zero one) set to 0

and leaves the fix before a re-acquisition at its forward estimate. The compiled form,
:func:`zsb_replay.filter._compiled_rts.rts_backward_compiled`, is held to this one
(``tests/test_filter_smoother.py``, to 1e-12); :func:`zsb_replay.filter.dispatch.run_rts_backward`
chooses between them. This module imports only numpy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .zsb import F64

__all__ = ["rts_backward"]


def rts_backward(
    x_f: F64, s_f: F64, gain: F64, p_pred: F64, f: F64, cut: NDArray[np.bool_]
) -> tuple[F64, F64]:
    """The smoothed means and covariances at every fix (the numpy reference).

    Args:
        x_f: (n, 3) forward means of (a, b, e).
        s_f: (n, 3, 3) forward covariances.
        gain: (n-1, 3, 3) RTS gains G_k.
        p_pred: (n-1, 3, 3) one-step predictions P_{k+1|k}.
        f: (n, 3) diagonal of F_k = diag(1, 1, phi_k), the interval ending at fix k.
        cut: (n,) fixes where the forward filter re-acquired the bias (not smoothed across).

    Returns:
        (x_s (n, 3), s_s (n, 3, 3)); new arrays, the inputs are not written.
    """
    n = x_f.shape[0]
    x_s, s_s = x_f.copy(), s_f.copy()
    for k in range(n - 2, -1, -1):
        if cut[k + 1]:
            continue  # the forward prior was discarded at k+1: keep the forward estimate
        g = gain[k]
        x_s[k] = x_f[k] + g @ (x_s[k + 1] - f[k + 1] * x_f[k])
        s_k = s_f[k] + g @ (s_s[k + 1] - p_pred[k]) @ g.T
        s_k = 0.5 * (s_k + s_k.T)
        diag = np.diagonal(s_k)
        if np.any(diag < 0.0):  # rounding around a zero variance (a pinned a, dt = 0)
            s_k[np.diag_indices(3)] = np.maximum(diag, 0.0)
        s_s[k] = s_k
    return x_s, s_s
