"""The backward pass of the ZSB's RTS smoother compiled with numba: ``rts_backward``'s fast form.

:func:`rts_backward_compiled` takes and returns what
:func:`~zsb_replay.filter.rts.rts_backward` does; its loop, :func:`_rts_loop`, spells out
the numpy form's 3 x 3 products element by element in the same order (``G d``, then
``(G D) G^T``, the symmetrisation and the clip of negative variances), sums left to right
(rounding only where numpy's BLAS call groups a product otherwise).
``tests/test_filter_smoother.py`` holds it to the numpy form at every fix, to 1e-12.

Tuning runs the smoother once per cross-validation fold and candidate (8 times on the
benchmark's one-hour flight): the numpy loop's per-fix overhead was a tenth of a replay.

Compiled once and cached on disk (``cache=True``), like :mod:`._compiled_zsb`; the
pipeline makes :func:`first_call` behind the same file lock (:mod:`zsb_replay.kernel`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .zsb import F64, writable_f64

__all__ = ["first_call", "rts_backward_compiled"]


@njit(cache=True, nogil=True, error_model="numpy")
def _rts_loop(
    x_f: F64,
    s_f: F64,
    gain: F64,
    p_pred: F64,
    f: F64,
    cut: NDArray[np.bool_],
    x_s: F64,
    s_s: F64,
) -> None:  # pragma: no cover  (compiled: coverage cannot see inside)
    """Fill ``x_s`` and ``s_s`` (copies of ``x_f`` and ``s_f`` on entry) backwards."""
    n = x_f.shape[0]
    d = np.empty(3)
    dm = np.empty((3, 3))
    t = np.empty((3, 3))
    s_k = np.empty((3, 3))
    for k in range(n - 2, -1, -1):
        if cut[k + 1]:
            continue
        for i in range(3):
            d[i] = x_s[k + 1, i] - f[k + 1, i] * x_f[k, i]
        for i in range(3):
            x_s[k, i] = x_f[k, i] + (
                gain[k, i, 0] * d[0] + gain[k, i, 1] * d[1] + gain[k, i, 2] * d[2]
            )
        for i in range(3):
            for j in range(3):
                dm[i, j] = s_s[k + 1, i, j] - p_pred[k, i, j]
        for i in range(3):
            for j in range(3):
                t[i, j] = (
                    gain[k, i, 0] * dm[0, j] + gain[k, i, 1] * dm[1, j] + gain[k, i, 2] * dm[2, j]
                )
        for i in range(3):
            for j in range(3):
                s_k[i, j] = s_f[k, i, j] + (
                    t[i, 0] * gain[k, j, 0] + t[i, 1] * gain[k, j, 1] + t[i, 2] * gain[k, j, 2]
                )
        negative = False
        for i in range(3):
            for j in range(3):
                s_s[k, i, j] = 0.5 * (s_k[i, j] + s_k[j, i])
            if s_s[k, i, i] < 0.0:
                negative = True
        if negative:
            for i in range(3):
                s_s[k, i, i] = max(s_s[k, i, i], 0.0)


def rts_backward_compiled(
    x_f: F64, s_f: F64, gain: F64, p_pred: F64, f: F64, cut: NDArray[np.bool_]
) -> tuple[F64, F64]:
    """The smoothed means and covariances at every fix, in compiled code.

    The same contract as :func:`~zsb_replay.filter.rts.rts_backward` (same inputs, same
    outputs to rounding).

    Returns:
        (x_s (n, 3), s_s (n, 3, 3)); new arrays, the inputs are not written.
    """
    x_s = np.array(x_f, dtype=np.float64, copy=True, order="C")
    s_s = np.array(s_f, dtype=np.float64, copy=True, order="C")
    _rts_loop(
        writable_f64(x_f),
        writable_f64(s_f),
        writable_f64(gain),
        writable_f64(p_pred),
        writable_f64(f),
        np.ascontiguousarray(cut, dtype=np.bool_),
        x_s,
        s_s,
    )
    return x_s, s_s


def first_call() -> None:
    """Compile :func:`_rts_loop` (or load it from numba's cache) on a two-fix run."""
    x = np.zeros((2, 3))
    s = np.ones((2, 3, 3))
    rts_backward_compiled(x, s, np.ones((1, 3, 3)), np.ones((1, 3, 3)), np.ones((2, 3)),
                          np.zeros(2, dtype=np.bool_))  # fmt: skip
