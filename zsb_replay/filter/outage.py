"""GPS outages cut into a flight, and how well each estimator bridges them (algorithm.md §10).

The pieces of the outage validation that are pure maths:

* :func:`outage_windows`: K windows of W s evenly placed over the middle share (70 %) of
  the GPS span.
* :func:`withhold`: the fixes outside the windows, with dt and dl summed across the
  withheld ones, as a filter sees a real outage.
* :func:`bridge_heights`: every estimator's height (and 1-sigma) at *every* fix, run on
  the fixes that were kept. The fixes themselves are the "rows": a withheld fix gets the
  height the estimator gives at its time from the baro interpolated to that time.
* :func:`offset_baseline`: the naive baseline, the baro plus its GPS offset (the mean over
  the 300 s before and after a window) interpolated linearly in time across the window.
* :func:`score_bridging`: RMS, worst error and +-2 sigma coverage at the withheld fixes, and
  the RMS against the time into the outage.

Estimator names: ``zsb`` (forward), ``smooth`` (RTS), ``kf2``, ``kf2_smooth``, ``imm``, and
``offset`` for the baseline.

This module imports only numpy and the standard library.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .compensate import compensate
from .dispatch import run_imm_filter, run_kf2_filter, run_kf2_rts, run_zsb_filter
from .imm import imm_rows
from .kf2 import kf2_rows
from .smoother import smooth_rows, zsb_smooth
from .zsb import F64, FixInputs, ZsbParams

__all__ = [
    "BRIDGE_ESTIMATORS",
    "OFFSET_SPAN_S",
    "BridgeScore",
    "FixSeries",
    "bridge_heights",
    "offset_baseline",
    "outage_windows",
    "score_bridging",
    "window_mask",
    "withhold",
]

#: The estimators :func:`bridge_heights` can run, in table order.
BRIDGE_ESTIMATORS = ("zsb", "smooth", "kf2", "kf2_smooth", "imm")

#: The naive baseline's offset is the mean GPS - baro over this long before and after (s).
OFFSET_SPAN_S = 300.0

B1 = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class FixSeries:
    """Every fix of a flight, with its time (all (n,) float64, ascending ``t_s``).

    Attributes:
        t_s: Fix times (s, any origin).
        z_baro_m: Baro altitude at each fix's time, on the filter's datum (m).
        z_ref_m: GPS altitude (m).
        r_ref_m2: GPS vertical variance R_ref (m^2).
        dl_m: Horizontal distance since the previous fix (m); 0 for the first.
    """

    t_s: F64
    z_baro_m: F64
    z_ref_m: F64
    r_ref_m2: F64
    dl_m: F64

    def __len__(self) -> int:
        return int(self.t_s.size)

    def inputs(self) -> FixInputs:
        """All fixes as the filter's :class:`FixInputs`."""
        dt = np.zeros(len(self))
        dt[1:] = np.diff(self.t_s)
        return FixInputs(self.z_baro_m, self.z_ref_m, self.r_ref_m2, dt, self.dl_m)

    def subset(self, keep: B1) -> FixSeries:
        """The fixes where ``keep`` is True; dl summed across the dropped ones."""
        cum = np.cumsum(self.dl_m)
        idx = np.flatnonzero(keep)
        dl = np.zeros(idx.size)
        if idx.size:
            c = cum[idx]
            dl[1:] = np.diff(c)
            dl[0] = self.dl_m[idx[0]]
        return FixSeries(
            self.t_s[idx], self.z_baro_m[idx], self.z_ref_m[idx], self.r_ref_m2[idx], dl
        )


def outage_windows(
    t_s: F64, count: int, width_s: float, middle: float = 0.7
) -> list[tuple[float, float]]:
    """K windows of W s evenly placed over the middle share of a span (§10).

    The middle ``middle`` of [t_first, t_last] is cut into K equal parts and each window
    is centred on one part.

    Args:
        t_s: Fix times (s), ascending.
        count: Number of windows K (>= 1).
        width_s: Window length W (s, > 0).
        middle: Share of the span the windows are spread over.

    Returns:
        The (start_s, end_s) of each window, in time order.

    Raises:
        ValueError: K < 1, W <= 0, or the windows do not fit (K W exceeds the middle
            part, so they would overlap).
    """
    if count < 1 or not width_s > 0.0:
        raise ValueError(f"need count >= 1 and width_s > 0, got {count}, {width_s}")
    if t_s.size < 2:
        raise ValueError("need at least two fixes to place outage windows")
    span = float(t_s[-1] - t_s[0])
    part = middle * span / count
    if width_s > part:
        raise ValueError(
            f"{count} windows of {width_s:g} s do not fit in the middle {middle:.0%} of the "
            f"GPS span ({middle * span:.0f} s of {span:.0f} s)"
        )
    start = float(t_s[0]) + 0.5 * (1.0 - middle) * span
    centres = start + part * (np.arange(count) + 0.5)
    return [(float(c - width_s / 2), float(c + width_s / 2)) for c in centres]


def window_mask(t_s: F64, windows: Sequence[tuple[float, float]]) -> B1:
    """Which times fall inside a window ([start, end))."""
    mask = np.zeros(t_s.size, dtype=bool)
    for lo, hi in windows:
        mask |= (t_s >= lo) & (t_s < hi)
    return mask


def withhold(series: FixSeries, windows: Sequence[tuple[float, float]]) -> tuple[FixSeries, B1]:
    """The fixes outside the windows, and the mask of the withheld ones."""
    held = window_mask(series.t_s, windows)
    return series.subset(~held), held


def bridge_heights(
    params: ZsbParams,
    series: FixSeries,
    used: B1,
    estimators: Sequence[str] = BRIDGE_ESTIMATORS,
    *,
    kf2_params: ZsbParams | None = None,
    kernel: str = "auto",
) -> dict[str, tuple[F64, F64]]:
    """Each estimator's height and 1-sigma at every fix, run on the used fixes only.

    Args:
        params: Filter parameters of the ZSB (forward, smoother) and the IMM.
        series: Every fix of the flight.
        used: (n,) which fixes the estimators see; the others are heights to predict.
        estimators: Names of :data:`BRIDGE_ESTIMATORS` to run.
        kf2_params: Parameters of the KF2 and its RTS (default: ``params``).
        kernel: Kernel of the ZSB, IMM, KF2 and RTS loops (see :func:`run_zsb_filter`).

    Returns:
        name -> ((n,) height (m), (n,) its 1-sigma (m)); NaN before the first used fix
        for the causal estimators.

    Raises:
        ValueError: An unknown estimator name, or no used fix.
    """
    unknown = [e for e in estimators if e not in BRIDGE_ESTIMATORS]
    if unknown:
        raise ValueError(f"unknown estimator(s) {unknown}; choose from {BRIDGE_ESTIMATORS}")
    if not np.any(used):
        raise ValueError("bridge_heights needs at least one used fix")
    train = series.subset(used)
    fixes = train.inputs()
    rows = np.flatnonzero(used).astype(np.int64)
    grid = (train.t_s, rows, fixes.dt_s, fixes.dl_m, series.t_s, series.z_baro_m)
    out: dict[str, tuple[F64, F64]] = {}
    if "zsb" in estimators or "smooth" in estimators:
        zsb = run_zsb_filter(params, fixes, kernel)
        if "zsb" in estimators:
            r = compensate(params, zsb, *grid)
            out["zsb"] = (r.h_m, r.h_std_m)
        if "smooth" in estimators:
            sm = zsb_smooth(params, fixes, zsb, kernel=kernel)
            r = smooth_rows(params, sm, *grid)
            out["smooth"] = (r.h_m, r.h_std_m)
    if "kf2" in estimators or "kf2_smooth" in estimators:
        kp = kf2_params or params
        kf2 = run_kf2_filter(kp, fixes, kernel)
        if "kf2" in estimators:
            r = kf2_rows(kp, kf2, *grid, causal=True)
            out["kf2"] = (r.h_m, r.h_std_m)
        if "kf2_smooth" in estimators:
            r = kf2_rows(kp, run_kf2_rts(kp, fixes, kf2, kernel), *grid, causal=False)
            out["kf2_smooth"] = (r.h_m, r.h_std_m)
    if "imm" in estimators:
        r = imm_rows(params, run_imm_filter(params, fixes, kernel), *grid)
        out["imm"] = (r.h_m, r.h_std_m)
    return {name: out[name] for name in estimators}


def offset_baseline(
    series: FixSeries,
    windows: Sequence[tuple[float, float]],
    used: B1,
    span_s: float = OFFSET_SPAN_S,
) -> F64:
    """The naive bridging of each window: baro plus its GPS offset, interpolated (§10).

    The offset GPS - baro is averaged over the used fixes in the ``span_s`` before a
    window and in the ``span_s`` after it; across the window it runs linearly in time
    from the first mean (at the window's start) to the second (at its end). With fixes on
    one side only, that side's mean holds.

    Args:
        series: Every fix.
        windows: The outage windows.
        used: Which fixes are not withheld.
        span_s: Averaging span on each side (s).

    Returns:
        (n,) the baseline height at every fix inside a window (m); NaN elsewhere, and in a
        window without a used fix within ``span_s`` on either side.
    """
    t = series.t_s
    offset = series.z_ref_m - series.z_baro_m
    h = np.full(t.size, math.nan)
    for lo, hi in windows:
        before = used & (t >= lo - span_s) & (t < lo)
        after = used & (t >= hi) & (t < hi + span_s)
        m_before = float(np.mean(offset[before])) if np.any(before) else math.nan
        m_after = float(np.mean(offset[after])) if np.any(after) else math.nan
        if math.isnan(m_before):
            m_before = m_after
        if math.isnan(m_after):
            m_after = m_before
        inside = (t >= lo) & (t < hi)
        frac = (t[inside] - lo) / (hi - lo)
        h[inside] = series.z_baro_m[inside] + m_before + (m_after - m_before) * frac
    return h


@dataclass(frozen=True)
class BridgeScore:
    """How one estimator bridged the withheld fixes.

    Attributes:
        name: The estimator.
        n_fixes: Withheld fixes scored.
        rms_m: RMS of height - GPS over them (m).
        max_abs_m: Largest |height - GPS| (m).
        cover_2sigma: Share with |height - GPS| <= 2 sqrt(h_std^2 + R_ref); NaN for an
            estimator without a 1-sigma.
        window_rms_m: RMS per window (m), NaN for a window without a scored fix.
        curve_t_s: Centres of the time-into-outage bins (s).
        curve_rms_m: RMS per bin over all windows (m), NaN where empty.
    """

    name: str
    n_fixes: int
    rms_m: float
    max_abs_m: float
    cover_2sigma: float
    window_rms_m: tuple[float, ...]
    curve_t_s: tuple[float, ...]
    curve_rms_m: tuple[float, ...]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (NaN as None)."""

        def clean(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            "name": self.name,
            "n_fixes": self.n_fixes,
            "rms_m": clean(self.rms_m),
            "max_abs_m": clean(self.max_abs_m),
            "cover_2sigma": clean(self.cover_2sigma),
            "window_rms_m": [clean(x) for x in self.window_rms_m],
            "curve_t_s": list(self.curve_t_s),
            "curve_rms_m": [clean(x) for x in self.curve_rms_m],
        }


def score_bridging(
    name: str,
    series: FixSeries,
    windows: Sequence[tuple[float, float]],
    h_m: F64,
    h_std_m: F64 | None,
    bins: int = 20,
) -> BridgeScore:
    """Score one estimator's heights at the fixes inside the windows.

    Args:
        name: The estimator's name.
        series: Every fix (the withheld GPS altitudes are the reference).
        windows: The outage windows.
        h_m: (n,) the estimator's height at every fix (m).
        h_std_m: (n,) its 1-sigma (m), or None.
        bins: Number of time-into-outage bins of the curve.

    Returns:
        The score; fixes where the height is NaN are not scored.
    """
    t = series.t_s
    err = h_m - series.z_ref_m
    held = window_mask(t, windows) & np.isfinite(err)
    n = int(np.count_nonzero(held))

    def rms(mask: B1) -> float:
        return float(np.sqrt(np.mean(err[mask] ** 2))) if np.any(mask) else math.nan

    cover = math.nan
    if h_std_m is not None and n:
        band = 2.0 * np.sqrt(h_std_m[held] ** 2 + series.r_ref_m2[held])
        cover = float(np.mean(np.abs(err[held]) <= band))
    per_window = tuple(rms(held & (t >= lo) & (t < hi)) for lo, hi in windows)
    width = max(hi - lo for lo, hi in windows)
    into = np.full(t.size, math.nan)
    for lo, hi in windows:
        inside = (t >= lo) & (t < hi)
        into[inside] = t[inside] - lo
    edges = np.linspace(0.0, width, bins + 1)
    curve = []
    for j in range(bins):
        curve.append(rms(held & (into >= edges[j]) & (into < edges[j + 1])))
    centres = tuple(float(x) for x in 0.5 * (edges[1:] + edges[:-1]))
    return BridgeScore(
        name=name,
        n_fixes=n,
        rms_m=rms(held),
        max_abs_m=float(np.max(np.abs(err[held]))) if n else math.nan,
        cover_2sigma=cover,
        window_rms_m=per_window,
        curve_t_s=centres,
        curve_rms_m=tuple(curve),
    )
