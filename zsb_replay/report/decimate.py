"""Decimation for drawing: keep what a screen can show, never change the numbers.

A 10-hour flight at 50 Hz has 1.8 million rows; a figure is about a thousand pixels wide.
Lines are reduced to the minimum and the maximum of every pixel column (so every spike and
the full envelope stay visible), bands to the lowest lower and the highest upper bound of
every column, and the hypothesis heat map to a few hundred time bins by averaging. Only the
drawing is decimated: the summary figures are computed from every row
(:func:`zsb_replay.summary.summarize`).

All functions take times ascending (the Parquet rows are) and are O(n).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..schema import F64, I64

if TYPE_CHECKING:
    from .data import ReportData

__all__ = [
    "DRAW_BINS",
    "HEATMAP_BINS",
    "bin_starts",
    "break_gaps",
    "envelope",
    "heatmap_bins",
    "minmax",
    "node_heatmap",
    "reuse_bins",
]

#: Pixel columns lines and bands are reduced to (a little above a full-width figure's).
DRAW_BINS = 1500

#: Time bins of the hypothesis heat map.
HEATMAP_BINS = 400

#: Fixes :func:`node_heatmap` works on at once.
HEATMAP_BLOCK_FIXES = 1 << 15


# While a report is drawn (:func:`reuse_bins`): the bins of the last few time arrays. A
# report reduces some fifty series, most of them on the same 1.8 M row times.
_BINS: list[list[tuple[F64, int, I64, F64]]] = []
_BINS_KEPT = 4


@contextlib.contextmanager
def reuse_bins() -> Iterator[None]:
    """Within this block, :func:`bin_starts` reuses the bins of equal time arrays.

    Equal means the same values (compared in full, O(n) and far cheaper than binning);
    the cache holds copies of at most four arrays and is dropped at the end of the block.
    """
    _BINS.append([])
    try:
        yield
    finally:
        _BINS.pop()


def bin_starts(t: F64, n_bins: int) -> tuple[I64, F64]:
    """Split ascending times into equal-width time bins.

    Args:
        t: Ascending times (any unit), at least one.
        n_bins: Number of bins over ``[t[0], t[-1]]``.

    Returns:
        The index of the first sample of every non-empty bin, and the centre time of each of
        those bins (same unit as ``t``).
    """
    if _BINS:
        cache = _BINS[-1]
        for kept_t, kept_bins, starts, centres in cache:
            if kept_bins == n_bins and kept_t.shape == t.shape and np.array_equal(kept_t, t):
                return starts, centres
        starts, centres = _bin_starts(t, n_bins)
        cache.insert(0, (t.copy(), n_bins, starts, centres))
        del cache[_BINS_KEPT:]
        return starts, centres
    return _bin_starts(t, n_bins)


def _bin_starts(t: F64, n_bins: int) -> tuple[I64, F64]:
    t0, t1 = float(t[0]), float(t[-1])
    width = (t1 - t0) / n_bins if t1 > t0 else 1.0
    ids = np.minimum(((t - t0) / width).astype(np.int64), n_bins - 1)
    starts = np.flatnonzero(np.diff(ids, prepend=-1)).astype(np.int64)
    centres = t0 + (ids[starts].astype(np.float64) + 0.5) * width
    return starts, centres


def minmax(t: F64, y: F64, n_bins: int = DRAW_BINS) -> tuple[F64, F64]:
    """Reduce a line to the minimum and maximum of every time bin.

    NaN values are ignored; a bin holding only NaN stays NaN (a gap in the line). Series of
    at most ``2 * n_bins`` samples are returned as they are.

    Args:
        t: Ascending times.
        y: Values (NaN = absent).
        n_bins: Time bins (pixel columns).

    Returns:
        Times and values to draw (two points per bin, at its centre: min then max).
    """
    if t.shape[0] <= 2 * n_bins:
        return t, y
    starts, centres = bin_starts(t, n_bins)
    lo = np.fmin.reduceat(y, starts)
    hi = np.fmax.reduceat(y, starts)
    return np.repeat(centres, 2), np.column_stack([lo, hi]).reshape(-1)


def envelope(t: F64, lower: F64, upper: F64, n_bins: int = DRAW_BINS) -> tuple[F64, F64, F64]:
    """Reduce a band to the lowest lower and highest upper bound of every time bin.

    Args:
        t: Ascending times.
        lower: Lower bound of the band (NaN = absent).
        upper: Upper bound of the band.
        n_bins: Time bins.

    Returns:
        Times, lower and upper bounds to draw (one point per bin); unchanged for short series.
    """
    if t.shape[0] <= 2 * n_bins:
        return t, lower, upper
    starts, centres = bin_starts(t, n_bins)
    return centres, np.fmin.reduceat(lower, starts), np.fmax.reduceat(upper, starts)


def break_gaps(t: F64, *series: F64, factor: float = 5.0) -> tuple[F64, ...]:
    """Insert a NaN point into every gap so lines and bands are not drawn across it.

    A gap is a step in time longer than ``factor`` times the median positive step (a GPS
    outage in a series of fixes; a missing stretch of baro samples).

    Args:
        t: Ascending times.
        *series: Values at those times.
        factor: Gap threshold in median steps.

    Returns:
        The times and every series, with a NaN (and the gap's middle time) inserted.
    """
    if t.shape[0] < 3:
        return (t, *series)
    dt = np.diff(t)
    positive = dt[dt > 0]
    if positive.shape[0] == 0:
        return (t, *series)
    gaps = np.flatnonzero(dt > factor * float(np.median(positive))) + 1
    if gaps.shape[0] == 0:
        return (t, *series)
    mid = 0.5 * (t[gaps - 1] + t[gaps])
    out_t = np.insert(t, gaps, mid)
    return (out_t, *(np.insert(np.asarray(y, dtype=np.float64), gaps, np.nan) for y in series))


def heatmap_bins(
    t: F64, values: NDArray[np.float32], t_end: float, n_bins: int = HEATMAP_BINS
) -> tuple[F64, NDArray[np.float64]]:
    """Average rows of a (time x candidate) matrix into equal time bins.

    The matrix holds the hypothesis probabilities after each fix; they hold until the next
    fix, so a bin without a fix takes the previous bin's values (the first bins before the
    first fix stay NaN).

    Args:
        t: Ascending times of the rows (fix times).
        values: Matrix of shape (len(t), m).
        t_end: End of the time axis (the last baro sample), >= t[-1].
        n_bins: Number of time bins (fewer when there are fewer rows).

    Returns:
        Bin edges (``k + 1`` times, from ``t[0]`` to ``t_end``) and the binned matrix of
        shape (k, m).
    """
    m = values.shape[1]
    t0 = float(t[0])
    t_end = max(float(t_end), float(t[-1]))
    k = max(1, min(n_bins, t.shape[0]))
    if t_end <= t0:
        return np.array([t0 - 0.5, t0 + 0.5]), values.astype(np.float64).mean(axis=0)[None, :]
    edges = np.linspace(t0, t_end, k + 1)
    ids = np.minimum(((t - t0) / (t_end - t0) * k).astype(np.int64), k - 1)
    starts = np.flatnonzero(np.diff(ids, prepend=-1))
    sums = np.add.reduceat(values.astype(np.float64), starts, axis=0)
    counts = np.diff(np.append(starts, t.shape[0])).astype(np.float64)
    out = np.full((k, m), np.nan)
    out[ids[starts]] = sums / counts[:, None]
    # Hold the last probabilities through bins without a fix (forward fill).
    filled = np.zeros(k, dtype=bool)
    filled[ids[starts]] = True
    last = np.maximum.accumulate(np.where(filled, np.arange(k), 0))
    out = out[last]
    return edges, out


def node_heatmap(
    data: ReportData, n_t: int = HEATMAP_BINS, n_a: int = 60
) -> tuple[F64, F64, NDArray[np.float64]]:
    """Where the scale factor's probability sits over time, on the true a axis.

    Each fix's node weights (``alpha``) are added into the a bin of each node's a
    (``alpha_a``; the fixed grid when the file has none), averaged over the fixes of each of
    ``n_t`` time bins and held through bins without a fix. The a axis spans the nodes that
    carry weight (robust quantiles) and the ZSB's a.

    Args:
        data: The report data (with at least one row of probabilities).
        n_t: Time bins at most.
        n_a: Bins of the a axis.

    Returns:
        Time edges (s), a edges, and the share of the probability in each cell, shape
        (n_a, k) (rows: a, columns: time; NaN before the first fix).
    """
    t = data.alpha_t_s
    n_fix = t.shape[0]
    blocks = range(0, n_fix, HEATMAP_BLOCK_FIXES)

    def block(i: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        alpha = data.alpha[i : i + HEATMAP_BLOCK_FIXES].astype(np.float64)
        if data.alpha_nodes is not None:
            nodes = data.alpha_nodes[i : i + HEATMAP_BLOCK_FIXES].astype(np.float64)
        else:
            nodes = np.broadcast_to(data.grid, alpha.shape)
        return alpha, nodes

    # A block of fixes at a time: the (fix x node) temporaries of a 100-hour flight would
    # be a dozen arrays of 43 MB each.
    parts = []
    for i in blocks:
        alpha, nodes = block(i)
        parts.append(nodes[alpha > 1e-3])
    weighted = np.concatenate(parts) if parts else np.zeros(0)
    del parts
    if weighted.shape[0] == 0:
        weighted = np.concatenate([block(i)[1].reshape(-1) for i in blocks])
    lo, hi = (float(x) for x in np.quantile(weighted, [0.001, 0.999]))
    del weighted
    a = data.col("a_zsb")
    if a is not None:
        lo, hi = min(lo, float(np.nanmin(a))), max(hi, float(np.nanmax(a)))
    if not hi > lo:
        lo, hi = lo - 1e-4, hi + 1e-4
    pad = 0.05 * (hi - lo)
    a_edges = np.linspace(lo - pad, hi + pad, n_a + 1)
    t0 = float(t[0])
    t_end = max(float(data.end_s), float(t[-1]))
    k = max(1, min(n_t, n_fix))
    t_edges = np.linspace(t0, t_end if t_end > t0 else t0 + 1.0, k + 1)
    t_ids_all = np.minimum(((t - t0) / (t_edges[-1] - t0) * k).astype(np.int64), k - 1)
    width = a_edges[1] - a_edges[0]
    steps = np.zeros(k * (n_a + 1))
    for i in blocks:
        alpha, nodes = block(i)
        t_ids = t_ids_all[i : i + HEATMAP_BLOCK_FIXES]
        # Each node's weight is spread evenly over its cell (half-way to its neighbours),
        # so a few nodes cover the a axis as a density would, not as stripes.
        if nodes.shape[1] < 2 or bool((nodes[:, 1:] >= nodes[:, :-1]).all()):
            sorted_nodes, sorted_alpha = nodes, alpha  # the usual case: nodes ascend already
        else:
            order = np.argsort(nodes, axis=1)
            sorted_nodes = np.take_along_axis(nodes, order, axis=1)
            sorted_alpha = np.take_along_axis(alpha, order, axis=1)
        if nodes.shape[1] > 1:
            mids = 0.5 * (sorted_nodes[:, 1:] + sorted_nodes[:, :-1])
            lower = np.concatenate([2 * sorted_nodes[:, :1] - mids[:, :1], mids], axis=1)
            upper = np.concatenate([mids, 2 * sorted_nodes[:, -1:] - mids[:, -1:]], axis=1)
        else:
            lower = upper = sorted_nodes
        first = np.clip(np.floor((lower - a_edges[0]) / width), 0, n_a - 1).astype(np.int64)
        last = np.clip(np.floor((upper - a_edges[0]) / width), 0, n_a - 1).astype(np.int64)
        covered = (last - first + 1).astype(np.float64)
        share = np.where(np.isfinite(sorted_alpha), sorted_alpha, 0.0) / covered
        row = t_ids[:, None] * (n_a + 1)
        steps += np.bincount(
            (row + first).reshape(-1), weights=share.reshape(-1), minlength=k * (n_a + 1)
        )
        steps -= np.bincount(
            (row + last + 1).reshape(-1), weights=share.reshape(-1), minlength=k * (n_a + 1)
        )
    sums = np.cumsum(steps.reshape(k, n_a + 1), axis=1)[:, :n_a]
    counts = np.bincount(t_ids_all, minlength=k).astype(np.float64)
    out = np.full((k, n_a), np.nan)
    has = counts > 0
    out[has] = sums[has] / counts[has, None]
    held = np.maximum.accumulate(np.where(has, np.arange(k), -1))
    at = np.where(held >= 0, held, 0)
    out = np.where((held >= 0)[:, None], out[at], np.nan)
    return t_edges, a_edges, out.T
