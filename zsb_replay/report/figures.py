"""The report's plots: functions that draw into the axes they are given, and the figures.

One file on purpose: the PDF's panels and the figures assembled from them, the matplotlib
counterpart of :mod:`zsb_replay.report.interactive`.

Every ``plot_*`` function takes matplotlib axes and a :class:`~zsb_replay.report.data.ReportData`
and draws one panel (the evo style): they can be reused in a notebook or another layout.
:func:`iter_figures` assembles them into the report's figures, leaving out what the file
does not hold (no smoother columns: no forward-versus-smoothed figure; no truth: no error
panel). Figures are :class:`matplotlib.figure.Figure` objects made directly, never through
pyplot: no GUI backend and no global figure registry are involved (nothing to close, no
``matplotlib.use``), and they are rendered by the Agg (PNG) or PDF canvas when saved.
Styles are passed per call, never through the global ``rcParams``.

Large flights are decimated for drawing only (:mod:`zsb_replay.report.decimate`).
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..safety import escape_text
from ..schema import F64
from ..summary import CHI2_1_95, HEIGHT_COLUMNS
from .decimate import break_gaps, envelope, minmax, node_heatmap
from .story import (
    baro_for_drawing,
    flat_panels,
    minus_gps_panels,
    robust_lim,
    transient_end_s,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.collections import QuadMesh
    from matplotlib.figure import Figure

    from .data import ReportData

__all__ = [
    "ReportFigure",
    "iter_figures",
    "plot_alpha",
    "plot_estimates",
    "plot_forward_vs_smoothed",
    "plot_height_errors",
    "plot_height_minus_gps",
    "plot_heights",
    "plot_innovations",
    "plot_n_eff",
    "plot_nis",
    "plot_residuals",
]

#: Page size of every figure (in): A4 landscape.
FIGSIZE_IN = (11.69, 8.27)

#: Colour and line style of every series, so one estimator looks the same everywhere.
STYLE: dict[str, dict[str, Any]] = {
    "baro_alt_m": {"color": "0.55", "lw": 0.8},
    "gps": {"color": "black", "s": 4.0, "alpha": 0.6, "lw": 0},
    "h_zsb_m": {"color": "C0", "lw": 1.2},
    "h_smooth_m": {"color": "C1", "lw": 1.0},
    "h_kf2_m": {"color": "C2", "lw": 0.6, "alpha": 0.8},
    "h_kf2_smooth_m": {"color": "C2", "lw": 0.6, "ls": "--", "alpha": 0.8},
    "h_imm_m": {"color": "C4", "lw": 0.6, "alpha": 0.8},
    "truth": {"color": "C3", "lw": 0.9, "ls": ":"},
    "px4": {"color": "C5", "lw": 1.0},
}

#: The estimators beside the ZSB whose a and b are drawn, with their columns.
_COMPARATOR_AB = (
    ("KF2", "a_kf2", "b_kf2_m", "h_kf2_m"),
    ("IMM", "a_imm", "b_imm_m", "h_imm_m"),
)

_CHI2_Z975 = 1.959963984540054

#: Y limits of a panel (low, high), or None for matplotlib's own.
Lim = tuple[float, float] | None

#: Scatter series longer than this are thinned for drawing (see :func:`_points`).
MAX_POINTS = 6000


@dataclass
class ReportFigure:
    """One figure of the report.

    Attributes:
        key: Short identifier (``heights``, ``residuals``, ``hypotheses``, ``estimates``,
            ``smoothing``), used for HTML anchors.
        title: Section title.
        caption: One paragraph saying what the figure shows.
        figure: The matplotlib figure.
    """

    key: str
    title: str
    caption: str
    figure: Figure


# --- helpers ---------------------------------------------------------------------------


def _legend(ax: Axes) -> None:
    """Legend outside the axes, on the right, so it never covers data."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize=8,
            frameon=False,
        )


def _style(ax: Axes, data: ReportData, ylabel: str, *, xlabel: bool = True) -> None:
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.tick_params(labelsize=8)
    t0, t1 = float(data.t(data.t_s[:1])[0]), float(data.t(data.t_s[-1:])[0])
    if t1 > t0:
        ax.set_xlim(t0, t1)
    if data.clock == "utc" and data.time_is_utc and data.start_ns is not None:
        from matplotlib.ticker import FuncFormatter

        start_s = data.start_ns / 1e9 - float(data.t_s[0])
        scale = data.time_unit[0]

        def utc(x: float, _pos: int | None = None) -> str:
            stamp = dt.datetime.fromtimestamp(start_s + x * scale, tz=dt.UTC)
            return stamp.strftime("%H:%M:%S")

        ax.xaxis.set_major_formatter(FuncFormatter(utc))
        label = "time (UTC)"
    else:
        label = f"time since the first baro sample ({data.time_unit[1]})"
    if xlabel:
        ax.set_xlabel(label, fontsize=9)


def _line(ax: Axes, data: ReportData, t_s: F64, y: F64, label: str, **style: Any) -> None:
    x, v = break_gaps(*minmax(data.t(t_s), y))
    ax.plot(x, v, label=label, **style)


def _band(
    ax: Axes, data: ReportData, t_s: F64, lower: F64, upper: F64, label: str | None, **kw: Any
) -> None:
    x, lo, hi = break_gaps(*envelope(data.t(t_s), lower, upper))
    ax.fill_between(x, lo, hi, label=label, lw=0, **kw)


def _points(ax: Axes, data: ReportData, t_s: F64, y: F64, label: str, **style: Any) -> None:
    """Scatter points; a dense cloud is thinned evenly, its full range shaded behind it.

    Min/max decimation would draw only a cloud's edges (a hollow, misleading picture), so
    above :data:`MAX_POINTS` every k-th point is drawn and the minimum-to-maximum range of
    every pixel column is shaded, which keeps every outlier's extent visible.
    """
    ok = np.isfinite(y)
    t, v = data.t(t_s[ok]), y[ok]
    n = t.shape[0]
    if n > MAX_POINTS:
        step = math.ceil(n / MAX_POINTS)
        x, lo, hi = break_gaps(*envelope(t, v, v))
        color = style.get("color", "C0")
        ax.fill_between(x, lo, hi, color=color, alpha=0.12, lw=0)
        t, v = t[::step], v[::step]
        label = f"{label} (1 in {step}; shaded: full range)"
    ax.scatter(t, v, label=label, **style)


def _outages(ax: Axes, data: ReportData, *, label: bool = False) -> None:
    """Shade the GPS outages (merged where closer than a pixel); hatch the logger gaps."""
    spans = [(o.start_s, o.end_s) for o in data.summary.outages]
    scale = data.time_unit[0]
    pixel_s = (data.end_s - float(data.t_s[0])) / 1500.0
    merged: list[list[float]] = []
    for start, end in spans:
        if merged and start - merged[-1][1] <= pixel_s:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    for i, (start, end) in enumerate(merged):
        ax.axvspan(
            start / scale,
            end / scale,
            color="0.85",
            alpha=0.6,
            lw=0,
            zorder=0,
            label="GPS outage" if label and i == 0 else None,
        )
    for i, gap in enumerate(data.summary.logger_gaps):
        ax.axvspan(
            gap.start_s / scale,
            gap.end_s / scale,
            facecolor="none",
            edgecolor="0.45",
            hatch="//",
            lw=0,
            zorder=0,
            label="logger gap (new segment)" if label and i == 0 else None,
        )


def _focus(arrays: list[F64 | None], *, pad: float = 0.05, min_span: float = 0.0) -> Lim:
    """Y limits that show the given series (the ZSB and its references) in full.

    Comparators can run far off (the two-state KF through an outage); the limits follow
    the series that matter and the others are clipped, their legend entries saying so.

    Args:
        arrays: Series to show in full (None entries are skipped).
        pad: Margin, as a share of the span.
        min_span: Smallest span (flat lines stay legible).

    Returns:
        (low, high), or None when no series has a finite value.
    """
    parts = [a[np.isfinite(a)] for a in arrays if a is not None]
    parts = [p for p in parts if p.shape[0]]
    if not parts:
        return None
    lo = min(float(p.min()) for p in parts)
    hi = max(float(p.max()) for p in parts)
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - min_span / 2, mid + min_span / 2
    margin = pad * (hi - lo) if hi > lo else max(abs(hi), 1.0) * pad
    return lo - margin, hi + margin


def _clip_label(label: str, values: F64, lim: Lim) -> str:
    """The label, marked ``(clipped)`` when the series leaves the y limits."""
    if lim is None:
        return label
    v = values[np.isfinite(values)]
    if v.shape[0] and (float(v.min()) < lim[0] or float(v.max()) > lim[1]):
        return f"{label} (clipped)"
    return label


def _set_ylim(ax: Axes, lim: Lim) -> None:
    if lim is not None:
        ax.set_ylim(*lim)


def _std(var: F64 | None) -> F64 | None:
    return None if var is None else np.sqrt(np.maximum(var, 0.0))


def _at_fixes(data: ReportData, name: str) -> tuple[F64, F64] | None:
    values = data.col(name)
    if values is None:
        return None
    fix = data.fix & np.isfinite(values)
    return data.t_s[fix], values[fix]


def _gated(ax: Axes, data: ReportData, values: F64) -> None:
    """Mark the fixes the innovation gate rejected (drawn, not used by the filter)."""
    gated = data.gated & np.isfinite(values)
    if gated.any():
        label = f"gated, not used ({int(gated.sum())})"
        _points(
            ax, data, data.t_s[gated], values[gated], label, color="C3", marker="x", s=12.0, lw=0.8
        )


def _chi2_quantile(p_z: float, k: float) -> float:
    """Wilson-Hilferty approximation of a chi-square(k) quantile (z = normal quantile)."""
    c = 2.0 / (9.0 * k)
    return k * max(0.0, 1.0 - c + p_z * math.sqrt(c)) ** 3


# --- panels ----------------------------------------------------------------------------


def plot_heights(ax: Axes, data: ReportData) -> None:
    """GPS fixes, the ZSB and smoothed heights on top with ±2 sigma, thin comparators, raw baro.

    The raw baro is drawn without its offset from the GPS when that offset would stretch
    the axis (the legend says by how much); the y range follows the GPS, the ZSB, the
    smoother and the truth, and a comparator running outside it is marked "(clipped)".

    Args:
        ax: Axes to draw into.
        data: The report data.
    """
    _outages(ax, data, label=True)
    t = data.t_s
    baro, baro_label = baro_for_drawing(data)
    gps = _at_fixes(data, "gps_alt_m")
    truth = data.col("h_true_m")
    lim = robust_lim(
        [gps[1] if gps else None, data.col("h_zsb_m"), data.col("h_smooth_m"), truth, baro],
        q=0.001,
        pad=0.05,
        min_span=2.0,
        sample=data.sample_rows,
    )
    _line(ax, data, t, baro, _clip_label(baro_label, baro, lim), **STYLE["baro_alt_m"])
    if gps is not None:
        _points(ax, data, gps[0], gps[1], "GPS fixes", **STYLE["gps"])
    for name in ("h_kf2_m", "h_kf2_smooth_m", "h_imm_m"):
        values = data.col(name)
        if values is not None:
            label = _clip_label(HEIGHT_COLUMNS[name], values, lim)
            _line(ax, data, t, values, label, zorder=2, **STYLE[name])
    if truth is not None:
        _line(ax, data, t, truth, "truth", zorder=3, **STYLE["truth"])
    for name, std_name, label in (
        ("h_smooth_m", "h_std_smooth_m", "ZSB smoothed"),
        ("h_zsb_m", "h_std_zsb_m", "ZSB"),
    ):
        h, std = data.col(name), data.col(std_name)
        if h is None:
            continue
        color = STYLE[name]["color"]
        if std is not None:
            _band(
                ax,
                data,
                t,
                h - 2 * std,
                h + 2 * std,
                f"{label} ±2\u03c3",
                color=color,
                alpha=0.18,
                zorder=4,
            )
        _line(ax, data, t, h, label, zorder=5, **{**STYLE[name], "lw": 1.4})
    _set_ylim(ax, lim)
    _style(ax, data, "height (m)")
    _legend(ax)


def plot_height_minus_gps(ax: Axes, data: ReportData, *names: str) -> None:
    """Heights minus GPS at the fixes; one height gets the ±2 sigma of the difference.

    Args:
        ax: Axes to draw into.
        data: The report data.
        *names: Height columns (``h_zsb_m``, ``h_smooth_m``, ``h_kf2_m``, ...).
    """
    _outages(ax, data)
    gps = data.columns["gps_alt_m"]
    diffs: list[F64 | None] = []
    drawn: list[str] = []
    for name in names:
        h = data.col(name)
        if h is None:
            continue
        fix = data.fix & np.isfinite(h)
        t, d = data.t_s[fix], h[fix] - gps[fix]
        color = STYLE[name]["color"]
        std = data.col({"h_zsb_m": "h_std_zsb_m", "h_smooth_m": "h_std_smooth_m"}.get(name, ""))
        if std is not None and len(names) == 1:
            gv = data.col("gps_var_m2")
            two = 2 * np.sqrt(std[fix] ** 2 + (gv[fix] if gv is not None else 0.0))
            _band(ax, data, t, -two, two, "±2\u03c3 (height and GPS)", color=color, alpha=0.15)
        _points(ax, data, t, d, f"{HEIGHT_COLUMNS[name]} \u2212 GPS", color=color, s=3.0, lw=0)
        diffs.append(d)
        drawn.append(HEIGHT_COLUMNS[name])
    ax.axhline(0.0, color="black", lw=0.6)
    _set_ylim(ax, robust_lim(diffs, min_span=1.0, sample=data.sample_rows))
    title = drawn[0] if len(drawn) == 1 else "comparators"
    _style(ax, data, f"{title} \u2212 GPS (m)", xlabel=False)
    _legend(ax)


def plot_height_errors(ax: Axes, data: ReportData) -> None:
    """Height minus the truth for every estimator (simulated logs), with the ZSB's 1-sigma.

    Args:
        ax: Axes to draw into.
        data: The report data (must carry ``h_true_m``).
    """
    truth = data.col("h_true_m")
    if truth is None:
        return
    _outages(ax, data)
    t = data.t_s
    h_std = data.col("h_std_zsb_m")
    errors = {
        name: values - truth
        for name in HEIGHT_COLUMNS
        if name != "baro_alt_m" and (values := data.col(name)) is not None
    }
    lim = _focus(
        [errors.get("h_zsb_m"), errors.get("h_smooth_m"), h_std, None if h_std is None else -h_std],
        min_span=1.0,
    )
    if h_std is not None:
        _band(ax, data, t, -h_std, h_std, "ZSB ±1\u03c3", color="C0", alpha=0.15)
    for name, error in reversed(errors.items()):
        # Thin, and the ZSB on top of the others.
        style = {**STYLE[name], "lw": 0.7, "alpha": 0.8, "zorder": 3 if name == "h_zsb_m" else 2}
        _line(ax, data, t, error, _clip_label(HEIGHT_COLUMNS[name], error, lim), **style)
    ax.axhline(0.0, color="black", lw=0.6)
    _set_ylim(ax, lim)
    _style(ax, data, "height \u2212 truth (m)")
    _legend(ax)


def plot_innovations(ax: Axes, data: ReportData) -> None:
    """Innovations at the fixes with their ±2-sigma bounds from ``innovation_var_m2``.

    Args:
        ax: Axes to draw into.
        data: The report data.
    """
    r = data.col("innovation_m")
    s = data.col("innovation_var_m2")
    if r is None:
        return
    _outages(ax, data)
    fix = np.isfinite(r)
    t = data.t_s[fix]
    if s is not None:
        two_sigma = 2.0 * np.sqrt(np.maximum(s[fix], 0.0))
        _band(ax, data, t, -two_sigma, two_sigma, "±2\u03c3 (from S)", color="C0", alpha=0.18)
    used = ~data.gated[fix]
    _points(ax, data, t[used], r[fix][used], "innovation", color="C0", s=5.0, lw=0)
    _gated(ax, data, r)
    ax.axhline(0.0, color="black", lw=0.6)
    # Robust limits after the first-fix transient: the prior's wide band is clipped.
    settled = t >= transient_end_s(data)
    band = None if s is None else 2.0 * np.sqrt(np.maximum(s[fix], 0.0))
    lim = robust_lim(
        [r[fix][used], None if band is None else band[used], None if band is None else -band[used]],
        settled[used],
        min_span=1.0,
        sample=data.sample_rows,
    )
    _set_ylim(ax, lim)
    _style(ax, data, "innovation (m)", xlabel=False)
    _legend(ax)


def plot_residuals(ax: Axes, data: ReportData) -> None:
    """Post-fit residuals GPS - h at the fixes, for the ZSB and the smoother.

    Args:
        ax: Axes to draw into.
        data: The report data.
    """
    gps = data.columns["gps_alt_m"]
    _outages(ax, data)
    for name, color in (("h_zsb_m", "C0"), ("h_smooth_m", "C1")):
        h = data.col(name)
        if h is None:
            continue
        ok = data.fix & np.isfinite(h)
        label = f"GPS \u2212 {HEIGHT_COLUMNS[name]}"
        _points(ax, data, data.t_s[ok], gps[ok] - h[ok], label, color=color, s=4.0, lw=0)
    ax.axhline(0.0, color="black", lw=0.6)
    _style(ax, data, "post-fit residual (m)", xlabel=False)
    _legend(ax)


def plot_nis(ax: Axes, data: ReportData) -> None:
    """NIS at the fixes (log scale) with the chi-square(1) 95 % bound and a running mean.

    The running mean of W fixes is drawn with its two-sided 95 % band (chi-square(W) / W):
    a consistent filter keeps it near 1 and inside the band.

    Args:
        ax: Axes to draw into.
        data: The report data.
    """
    nis = data.col("nis")
    if nis is None:
        return
    _outages(ax, data)
    ok = np.isfinite(nis)
    t, v = data.t_s[ok], nis[ok]
    used = ~data.gated[ok]
    label = "NIS at the fixes"
    _points(ax, data, t[used], np.maximum(v[used], 1e-6), label, color="C0", s=4.0, lw=0)
    _gated(ax, data, nis)
    ax.axhline(CHI2_1_95, color="C3", lw=1.0, ls="--", label=f"χ²(1) 95 % bound {CHI2_1_95:.2f}")
    n = v.shape[0]
    w = int(min(200, max(5, n // 25)))
    if n >= 2 * w:
        csum = np.cumsum(np.concatenate([[0.0], v]))
        mean = (csum[w:] - csum[:-w]) / w
        tm = t[w - 1 :]  # trailing: each mean at its window's last fix
        lo = _chi2_quantile(-_CHI2_Z975, w) / w
        hi = _chi2_quantile(_CHI2_Z975, w) / w
        ax.axhspan(lo, hi, color="C2", alpha=0.15, lw=0, label=f"95 % band of a {w}-fix mean")
        _line(ax, data, tm, mean, f"running mean of {w} fixes", color="C2", lw=1.2)
    ax.set_yscale("log")
    _style(ax, data, "NIS (\u2212)")
    _legend(ax)


def plot_alpha(ax: Axes, data: ReportData) -> QuadMesh | None:
    """Heat map of where the scale factor's probability sits, on the a axis, over time.

    Each fix's node weights are put at each node's a (``alpha_a``; the moving form's nodes
    move from fix to fix), binned in time and a (:func:`~zsb_replay.report.decimate.
    node_heatmap`), with a_ZSB, a_smooth and the true a drawn over it.

    Args:
        ax: Axes to draw into.
        data: The report data.

    Returns:
        The heat map (for a colour bar), or None when the file has no probabilities.
    """
    from matplotlib import patheffects
    from matplotlib.colors import PowerNorm

    if data.alpha_t_s.shape[0] == 0:
        return None
    t_edges, a_edges, density = node_heatmap(data)
    top = float(np.nanmax(density)) if np.isfinite(density).any() else 1.0
    mesh = ax.pcolormesh(
        data.t(t_edges),
        a_edges,
        np.ma.masked_invalid(density),
        cmap="viridis",
        norm=PowerNorm(gamma=0.5, vmin=0.0, vmax=max(top, 1e-12)),
        shading="flat",
        rasterized=True,
    )
    outline = [patheffects.Stroke(linewidth=2.4, foreground="black"), patheffects.Normal()]
    for name, label, style in (
        ("a_zsb", "a ZSB", {"color": "white", "lw": 1.2, "path_effects": outline}),
        ("a_smooth", "a smoothed", {"color": "C1", "lw": 1.1, "ls": "--"}),
        ("a_true", "a truth", {"color": "C3", "lw": 1.0, "ls": ":"}),
    ):
        values = data.col(name)
        if values is not None:
            _line(ax, data, data.t_s, values, label, **style)
    ax.set_ylim(float(a_edges[0]), float(a_edges[-1]))
    _style(ax, data, "a (\u2212)", xlabel=False)
    for o in data.summary.outages:
        scale = data.time_unit[0]
        ax.axvspan(
            o.start_s / scale,
            o.end_s / scale,
            facecolor="none",
            edgecolor="0.8",
            hatch="//",
            lw=0,
            zorder=3,
        )
    ax.grid(False)
    _legend(ax)
    return mesh


def plot_n_eff(ax: Axes, data: ReportData) -> None:
    """The effective number of hypotheses 1 / sum(alpha^2) at the fixes.

    Args:
        ax: Axes to draw into.
        data: The report data.
    """
    at = _at_fixes(data, "n_eff")
    if at is None:
        return
    _outages(ax, data)
    m = data.grid.shape[0]
    _line(ax, data, at[0], at[1], f"n_eff (of m = {m})", color="C0", lw=1.0)
    top = max(2.0, float(np.nanmax(at[1])) * 1.15)
    ax.set_ylim(0.0, min(top, m * 1.05))
    _style(ax, data, "n_eff (\u2212)")
    _legend(ax)


def plot_estimates(ax_a: Axes | None, ax_b: Axes, data: ReportData) -> None:
    """Estimates of a and b with 1-sigma bands: forward, smoothed, comparators, truth, PX4.

    The y ranges show the ZSB (forward and smoothed, with their bands), the truth and the
    autopilot's estimate in full; a comparator running outside is clipped (legend says so).

    Args:
        ax_a: Axes for the scale-factor error a (None: not drawn, a pinned scale factor).
        ax_b: Axes for the bias b.
        data: The report data.
    """
    t = data.t_s
    step = float(np.median(np.diff(data.grid))) if data.grid.shape[0] > 1 else 1e-3
    for ax, kind in ((ax_a, "a"), (ax_b, "b")):
        if ax is None:
            continue
        _outages(ax, data)
        suffix, var_suffix = ("", "") if kind == "a" else ("_m", "_m2")
        focus: list[F64 | None] = []
        for est, label, color in (("zsb", "ZSB", "C0"), ("smooth", "ZSB smoothed", "C1")):
            mean = data.col(f"{kind}_{est}{suffix}")
            std = _std(data.col(f"{kind}_var_{est}{var_suffix}"))
            if mean is None:
                continue
            focus.append(mean)
            if std is not None:
                focus += [mean - std, mean + std]
                _band(
                    ax, data, t, mean - std, mean + std, f"{label} ±1\u03c3", color=color, alpha=0.2
                )
            _line(ax, data, t, mean, label, color=color, lw=1.1)
        truth = data.col("a_true" if kind == "a" else "b_true_m")
        focus.append(truth)
        if kind == "b" and (px4 := data.col("b_px4_m")) is not None:
            std = _std(data.col("b_var_px4_m2"))
            focus.append(px4)
            if std is not None:
                focus += [px4 - std, px4 + std]
                _band(ax, data, t, px4 - std, px4 + std, "PX4 ±1\u03c3", color="C5", alpha=0.15)
            _line(ax, data, t, px4, "PX4 estimator_baro_bias", **STYLE["px4"])
        min_span = (2.0 * step if data.grid_known else 1e-3) if kind == "a" else 1.0
        lim = robust_lim(
            focus, data.t_s >= transient_end_s(data), min_span=min_span, sample=data.sample_rows
        )
        for label, a_col, b_col, h_col in _COMPARATOR_AB:
            values = data.col(a_col if kind == "a" else b_col)
            if values is not None:
                _line(ax, data, t, values, _clip_label(label, values, lim), **STYLE[h_col])
        if truth is not None:
            _line(ax, data, t, truth, "truth", **STYLE["truth"])
        _set_ylim(ax, lim)
    if ax_a is not None:
        ax_a.ticklabel_format(axis="y", style="plain", useOffset=False)
        _style(ax_a, data, "scale-factor error a (\u2212)", xlabel=False)
        _legend(ax_a)
    _style(ax_b, data, "bias b (m)")
    _legend(ax_b)


def plot_forward_vs_smoothed(ax: Axes, data: ReportData, quantity: str = "h") -> None:
    """Smoothed minus forward estimate over time, against the forward 1-sigma.

    Args:
        ax: Axes to draw into.
        data: The report data (with the smoother's columns).
        quantity: ``"h"`` (height, m), ``"a"`` or ``"b"`` (m).

    Raises:
        ValueError: Unknown quantity.
    """
    cols = {
        "h": ("h_zsb_m", "h_smooth_m", "h_std_zsb_m", False, "height: smoothed \u2212 forward (m)"),
        "a": ("a_zsb", "a_smooth", "a_var_zsb", True, "a: smoothed \u2212 forward (\u2212)"),
        "b": ("b_zsb_m", "b_smooth_m", "b_var_zsb_m2", True, "b: smoothed \u2212 forward (m)"),
    }
    if quantity not in cols:
        raise ValueError(f"unknown quantity {quantity!r}; use h, a or b")
    fwd_name, smooth_name, spread_name, is_var, ylabel = cols[quantity]
    fwd, smooth = data.col(fwd_name), data.col(smooth_name)
    if fwd is None or smooth is None:
        return
    _outages(ax, data)
    t = data.t_s
    spread = data.col(spread_name)
    diff = smooth - fwd
    sd = None
    if spread is not None:
        sd = np.sqrt(np.maximum(spread, 0.0)) if is_var else spread
        _band(ax, data, t, -sd, sd, "forward ±1\u03c3", color="C0", alpha=0.15)
    lim = _focus([diff, sd, None if sd is None else -sd], min_span=1e-4 if quantity == "a" else 0.5)
    _line(ax, data, t, diff, "ZSB smoothed \u2212 forward", color="C1", lw=1.0)
    if quantity == "h":
        kf2, kf2_rts = data.col("h_kf2_m"), data.col("h_kf2_smooth_m")
        if kf2 is not None and kf2_rts is not None:
            d = kf2_rts - kf2
            label = _clip_label("KF2 RTS \u2212 forward", d, lim)
            _line(ax, data, t, d, label, color="C2", lw=0.8, ls="--")
    ax.axhline(0.0, color="black", lw=0.6)
    _set_ylim(ax, lim)
    if quantity == "a":
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3), useOffset=False)
    _style(ax, data, ylabel, xlabel=quantity == "b")
    _legend(ax)


# --- figures ---------------------------------------------------------------------------


def _figure(
    data: ReportData, title: str, nrows: int, ratios: list[float] | None = None
) -> tuple[Figure, list[Axes]]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE_IN, layout="constrained")
    fig.suptitle(escape_text(f"{data.name}: {title}"), fontsize=12, parse_math=False)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False, height_ratios=ratios)
    return fig, [ax for row in axes for ax in row]


def _caption(fig: Figure, text: str) -> None:
    """Put the caption at the foot of a figure (PDF pages carry their captions)."""
    import textwrap

    fig.supxlabel(
        textwrap.fill(text, 160), fontsize=8, ha="left", x=0.01, color="0.25", parse_math=False
    )


def iter_figures(data: ReportData, *, captions: bool = False) -> Iterator[ReportFigure]:
    """The report's figures, one at a time (each can be saved and dropped).

    Panels that would show nothing (a pinned scale factor: one heat-map stripe, n_eff flat
    at 1, a zero smoothed-minus-forward a) are left out; :func:`~zsb_replay.report.story.
    flat_panels` gives the line said instead (the summary lists them).

    Args:
        data: The report data.
        captions: Draw each figure's caption at its foot (for PDF pages).

    Yields:
        The figures that have data: heights, residuals, hypothesis probabilities,
        estimates, and forward versus smoothed when the smoother ran.
    """
    outage_note = " Grey: GPS outages." if data.summary.outages else ""
    flat = flat_panels(data)

    truth = data.has_truth
    minus_gps = minus_gps_panels(data)
    ratios = [3.0, *([1.0] * len(minus_gps)), *([1.3] if truth else [])]
    fig, axes = _figure(data, "heights over time", len(ratios), ratios)
    plot_heights(axes[0], data)
    for ax, names in zip(axes[1:], minus_gps, strict=False):
        plot_height_minus_gps(ax, data, *names)
    if truth:
        plot_height_errors(axes[-1], data)
    _bottom_label(data, axes)
    caption = (
        "Top: the GPS fixes, the ZSB (and smoothed) height with its ±2\u03c3 band on top, "
        "thin comparators and the raw baro (its offset from GPS taken out and noted when it "
        "would stretch the axis)." + outage_note + " Below: each estimator's height \u2212 "
        "GPS at the fixes with the ±2\u03c3 of the difference."
    )
    if truth:
        caption += " Last: each height minus the simulator's truth, with the ZSB's 1\u03c3."
    yield _finish(data, "heights", "Heights over time", caption, fig, captions)

    if data.has("innovation_m"):
        fig, axes = _figure(data, "residuals and consistency", 3)
        plot_innovations(axes[0], data)
        plot_residuals(axes[1], data)
        plot_nis(axes[2], data)
        caption = (
            "Top: the innovation of the collapsed prior at every fix with ±2\u221aS (limits from "
            "robust quantiles after the first-fix transient). Middle: the post-fit residual "
            "GPS \u2212 h. Bottom: the normalised innovation squared r\u00b2/S (log scale) "
            "against the 95 % \u03c7\u00b2(1) bound; a consistent filter has about 5 % above "
            "it and a running mean near 1."
        )
        yield _finish(data, "residuals", "Residuals and NIS", caption, fig, captions)

    heat = data.alpha_t_s.shape[0] > 0 and "heatmap" not in flat
    n_eff = data.has("n_eff") and "n_eff" not in flat
    if heat or n_eff:
        rows = [r for r, keep in ((2.2, heat), (1.0, n_eff)) if keep]
        fig, axes = _figure(data, "hypothesis probabilities", len(rows), rows)
        if heat:
            mesh = plot_alpha(axes[0], data)
            if mesh is not None:
                cbar = fig.colorbar(mesh, ax=axes[0], location="left", pad=0.01, fraction=0.03)
                cbar.set_label("probability share (\u221a scale)", fontsize=8)
                cbar.ax.tick_params(labelsize=7)
        if n_eff:
            plot_n_eff(axes[-1], data)
        _bottom_label(data, axes)
        caption = (
            "Top: where the probability of the scale factor sits after each fix, on the a "
            "axis (each node's weight at its own a, time-binned, held between fixes), with "
            "the collapsed estimate over it. Bottom: the effective number of hypotheses; "
            "near 1 the scale factor is pinned to one candidate."
        )
        yield _finish(data, "hypotheses", "Hypothesis probabilities", caption, fig, captions)

    if data.has("a_zsb", "b_zsb_m"):
        pinned = "a" in flat
        fig, axes = _figure(data, "scale-factor and bias estimates", 1 if pinned else 2)
        plot_estimates(None if pinned else axes[0], axes[-1], data)
        caption = (
            "The scale-factor error a and the bias b over time with 1\u03c3 bands: forward (ZSB) "
            "and smoothed where present, the comparators, the truth of a simulated log, and "
            "the autopilot's own bias estimate where the log carries it (PX4, in the ZSB's "
            "sign convention b = baro \u2212 height). Limits from robust quantiles after the "
            "first-fix transient."
        )
        if pinned:
            caption = flat["a"] + " " + caption.replace("The scale-factor error a and the", "The")
        yield _finish(data, "estimates", "a and b estimates", caption, fig, captions)

    if data.has_smoother:
        quantities = [q for q in ("h", "a", "b") if not (q == "a" and "smooth_a" in flat)]
        fig, axes = _figure(data, "forward versus smoothed", len(quantities))
        for ax, quantity in zip(axes, quantities, strict=True):
            plot_forward_vs_smoothed(ax, data, quantity)
        _bottom_label(data, axes)
        caption = (
            "The forward-backward smoothed estimate minus the forward (causal) one, for the "
            "height, a and b, against the forward 1\u03c3: differences well inside the band mean "
            "the causal estimate was already close to the best one."
        )
        yield _finish(data, "smoothing", "Forward versus smoothed", caption, fig, captions)

    validation = data.meta.get("validation")
    if isinstance(validation, dict) and isinstance(validation.get("estimators"), dict):
        from .validation import plot_validation

        fig, axes = _figure(data, "GPS outages cut in (run --validate)", 1)
        plot_validation(axes[0], validation)
        caption = (
            f"{validation.get('windows')} GPS outages of {validation.get('window_s')} s were cut "
            "into the log and every estimator ran without those fixes: the RMS of its height "
            "minus the withheld GPS against the time into the outage (README, Validation)."
        )
        yield _finish(data, "validation", "Outage validation", caption, fig, captions)


def _bottom_label(data: ReportData, axes: list[Axes]) -> None:
    """The time label on the last panel only."""
    for ax in axes[:-1]:
        ax.set_xlabel("")
    _style(axes[-1], data, axes[-1].get_ylabel())


def _finish(
    data: ReportData, key: str, title: str, caption: str, fig: Figure, captions: bool
) -> ReportFigure:
    del data
    if captions:
        _caption(fig, caption)
    return ReportFigure(key=key, title=title, caption=caption, figure=fig)
