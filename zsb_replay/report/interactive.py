"""The HTML report's figures: interactive Bokeh plots (zoom, pan, hover, linked time axes).

One file on purpose: every Bokeh figure of the HTML report and the canvas they share; the
only module that imports Bokeh.

Every figure of the report is a column of Bokeh plots sharing one time range, so zooming
one zooms all of them, on every page. A legend click hides a series. The same content as
the PDF's matplotlib figures (:mod:`zsb_replay.report.figures`): the decisions (limits,
what is left out, the notes said instead) come from :mod:`zsb_replay.report.story`.

Lines are decimated for drawing (:mod:`zsb_replay.report.decimate`), so a ten-hour flight
stays a few thousand points per series. No string of the log enters a Bokeh model: titles,
legends and tooltips are zsb-replay's own words (the page around the plots escapes the
log's strings). Bokeh is imported only here.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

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
    from bokeh.models import Model, Range1d
    from bokeh.plotting import figure as Figure  # noqa: N812

    from .data import ReportData

__all__ = ["InteractiveFigure", "interactive_figures"]

#: Scatter series longer than this are thinned evenly (the full range shaded behind).
MAX_POINTS = 6000

#: Colours (Bokeh's Category10, matplotlib's C0... order).
C = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]

#: Colour of every height column, as in the PDF.
COLORS = {
    "h_zsb_m": C[0],
    "h_smooth_m": C[1],
    "h_kf2_m": C[2],
    "h_kf2_smooth_m": "#98df8a",
    "h_imm_m": C[4],
}

_Z975 = 1.959963984540054

_TOOLS = "xpan,xwheel_zoom,reset,save"


@dataclass
class InteractiveFigure:
    """One figure of the HTML report.

    Attributes:
        key: Short identifier, as the PDF's (``heights``, ``residuals``, ...).
        title: Section title.
        caption: What the figure shows.
        model: The Bokeh layout (a column of plots), or None when every panel would be
            empty (the notes say why).
        notes: Lines said instead of panels that would be empty.
    """

    key: str
    title: str
    caption: str
    model: Model | None
    notes: list[str]


class _Canvas:
    """Makes plots on one shared time range, with the report's time axis."""

    def __init__(self, data: ReportData, clock: str) -> None:
        from bokeh.models import Range1d

        self.data = data
        self._items: dict[tuple[str, str], Any] = {}
        self.utc = clock == "utc" and data.start_ns is not None and data.time_is_utc
        t0, t1 = self.x(data.t_s[:1])[0], self.x(data.t_s[-1:])[0]
        if t1 <= t0:
            t1 = t0 + 1.0
        self.x_range: Range1d = Range1d(
            start=float(t0), end=float(t1), bounds=(float(t0), float(t1))
        )
        if self.utc:
            self.xlabel = "time (UTC)"
        else:
            self.xlabel = f"time since the first baro sample ({data.time_unit[1]})"

    def x(self, t_s: F64) -> F64:
        """Axis values of times (s since the first row): time units, or UTC epoch ms."""
        if self.utc and self.data.start_ns is not None:
            return self.data.start_ns / 1e6 + (t_s - float(self.data.t_s[0])) * 1e3
        return self.data.t(t_s)

    def plot(self, ylabel: str, *, height: int = 260, log: bool = False) -> Figure:
        from bokeh.models.annotations import Legend
        from bokeh.plotting import figure

        p = figure(
            height=height,
            sizing_mode="stretch_width",
            x_range=self.x_range,
            x_axis_type="datetime" if self.utc else "linear",
            y_axis_type="log" if log else "linear",
            tools=_TOOLS,
            active_scroll="xwheel_zoom",
            toolbar_location=None,
            output_backend="canvas",
        )
        p.yaxis.axis_label = ylabel
        p.xaxis.axis_label = self.xlabel
        p.add_layout(Legend(click_policy="hide", label_text_font_size="8pt"), "right")
        p.min_border_left = 70
        return p

    def add(self, p: Figure, glyph: Any, columns: dict[str, Any], label: str | None) -> Any:
        """One renderer of ``glyph`` over ``columns``, with its legend entry.

        The renderer is built directly (not through ``p.line``), so Bokeh derives its
        non-selection and muted looks in the browser instead of holding two more glyph
        models per series: a report has about a hundred series and every model costs.
        """
        from bokeh.core.properties import value
        from bokeh.models import ColumnDataSource
        from bokeh.models.annotations import LegendItem
        from bokeh.models.renderers import GlyphRenderer

        renderer = GlyphRenderer(
            data_source=ColumnDataSource(data=columns), glyph=glyph, name=label or None
        )
        p.renderers.append(renderer)
        if label:
            key = (p.id, label)
            item = self._items.get(key)
            if item is None:
                item = self._items[key] = LegendItem(label=value(label), renderers=[])
                p.legend[0].items.append(item)  # type: ignore[arg-type]
            item.renderers.append(renderer)
        return renderer

    def line(self, p: Figure, t_s: F64, y: F64, label: str, color: str, **kw: Any) -> Any:
        from bokeh.models import Line

        x, v = break_gaps(*minmax(self.x(t_s), y))
        glyph = Line(
            x="x",
            y="y",
            line_color=color,
            line_width=kw.get("line_width", 1.0),
            line_alpha=kw.get("alpha", 1.0),
            line_dash=kw.get("line_dash", "solid"),
        )
        return self.add(p, glyph, {"x": _clean(x), "y": _clean(v)}, label)

    def band(
        self, p: Figure, t_s: F64, lo: F64, hi: F64, label: str, color: str, alpha: float
    ) -> Any:
        x, a, b = break_gaps(*envelope(self.x(t_s), lo, hi))
        return self._varea(p, x, a, b, label, color, alpha)

    def _varea(
        self, p: Figure, x: F64, lo: F64, hi: F64, label: str, color: str, alpha: float
    ) -> Any:
        from bokeh.models import VArea

        glyph = VArea(x="x", y1="y1", y2="y2", fill_color=color, fill_alpha=alpha)
        columns = {"x": _clean(x), "y1": _clean(lo), "y2": _clean(hi)}
        return self.add(p, glyph, columns, label)

    def points(
        self,
        p: Figure,
        t_s: F64,
        y: F64,
        label: str,
        color: str,
        *,
        size: float = 3.0,
        marker: str = "circle",
        alpha: float = 0.7,
    ) -> Any:
        from bokeh.models import Scatter

        ok = np.isfinite(y)
        x, v = self.x(t_s[ok]), y[ok]
        n = x.shape[0]
        if n > MAX_POINTS:
            step = math.ceil(n / MAX_POINTS)
            bx, lo, hi = break_gaps(*envelope(x, v, v))
            label = f"{label} (1 in {step}; shaded: full range)"
            self._varea(p, bx, lo, hi, label, color, 0.12)
            x, v = x[::step], v[::step]
        glyph = Scatter(
            x="x",
            y="y",
            marker=marker,
            size=size,
            fill_color=color,
            line_color=color,
            fill_alpha=alpha,
            line_alpha=alpha,
        )
        return self.add(p, glyph, {"x": _clean(x), "y": _clean(v)}, label)

    def outages(self, p: Figure) -> None:
        from bokeh.models.annotations import BoxAnnotation

        data = self.data
        pixel_s = (data.end_s - float(data.t_s[0])) / 1500.0
        merged: list[list[float]] = []
        for o in data.summary.outages:
            if merged and o.start_s - merged[-1][1] <= pixel_s:
                merged[-1][1] = max(merged[-1][1], o.end_s)
            else:
                merged.append([o.start_s, o.end_s])
        for start, end in merged:
            lo, hi = self.x(np.array([start, end]))
            p.add_layout(
                BoxAnnotation(
                    left=float(lo),
                    right=float(hi),
                    fill_color="#bbbbbb",
                    fill_alpha=0.3,
                    level="underlay",
                )
            )
        for g in data.summary.logger_gaps:
            lo, hi = self.x(np.array([g.start_s, g.end_s]))
            p.add_layout(
                BoxAnnotation(
                    left=float(lo),
                    right=float(hi),
                    fill_color="#777777",
                    fill_alpha=0.15,
                    hatch_pattern="/",
                    hatch_color="#555555",
                    hatch_alpha=0.5,
                    level="underlay",
                )
            )

    def hover(self, p: Figure, renderers: list[Any], unit: str) -> None:
        from bokeh.models import HoverTool

        x_fmt = "@x{%F %T}" if self.utc else "@x{0.00}"
        p.add_tools(
            HoverTool(
                renderers=renderers,
                tooltips=[("series", "$name"), ("time", x_fmt), ("value", f"@y{{0.000}} {unit}")],
                formatters={"@x": "datetime"} if self.utc else {},
                mode="mouse",
            )
        )


def interactive_figures(data: ReportData, clock: str = "elapsed") -> Iterator[InteractiveFigure]:
    """The HTML report's figures, on one linked time axis.

    Args:
        data: The report data.
        clock: ``"elapsed"`` (time since the first baro sample) or ``"utc"`` (a clock axis,
            where the log's times are UTC).

    Yields:
        The figures that have data, in the PDF's order.
    """
    cv = _Canvas(data, clock)
    flat = flat_panels(data)

    plots = _heights(cv)
    caption = (
        "Top: the GPS fixes, the ZSB (and smoothed) height with its \u00b12\u03c3 band on top, "
        "thin comparators and the raw baro (its offset from GPS noted in the legend); grey: "
        "GPS outages. Below: each estimator's height \u2212 GPS at the fixes, with its "
        "\u00b12\u03c3. Drag to pan, wheel to zoom, click a legend entry to hide it."
    )
    yield InteractiveFigure("heights", "Heights over time", caption, _stack(cv, plots), [])

    if data.has("innovation_m"):
        plots = _residuals(cv)
        caption = (
            "Top: the innovation at every fix with \u00b12\u221aS (limits from robust quantiles "
            "after the first-fix transient). Middle: the post-fit residual GPS \u2212 h. "
            "Bottom: the NIS (log scale) against the 95 % \u03c7\u00b2(1) bound, with a "
            "running mean and its 95 % band."
        )
        yield InteractiveFigure("residuals", "Residuals and NIS", caption, _stack(cv, plots), [])

    if data.alpha_t_s.shape[0]:
        notes = [flat[k] for k in ("heatmap", "n_eff") if k in flat]
        plots = _hypotheses(cv, flat)
        if plots:
            caption = (
                "Top: where the probability of the scale factor sits over time, on the a "
                "axis (each node's a from alpha_a), with the collapsed a drawn over it. "
                "Bottom: the effective number of hypotheses."
            )
            yield InteractiveFigure(
                "hypotheses", "Hypothesis probabilities", caption, _stack(cv, plots), notes
            )
        else:
            yield InteractiveFigure("hypotheses", "Hypothesis probabilities", "", None, notes)

    if data.has("a_zsb", "b_zsb_m"):
        plots = _estimates(cv, flat)
        caption = (
            "The scale-factor error a and the bias b over time with 1\u03c3 bands: forward "
            "and smoothed, the comparators, the truth and the autopilot's own bias where "
            "present. Limits from robust quantiles after the first-fix transient."
        )
        notes = [flat["a"]] if "a" in flat else []
        yield InteractiveFigure("estimates", "a and b estimates", caption, _stack(cv, plots), notes)

    if data.has_smoother:
        plots = _smoothing(cv, flat)
        caption = (
            "Smoothed minus forward estimate of the height, a and b, against the forward 1\u03c3."
        )
        notes = [flat["smooth_a"]] if "smooth_a" in flat else []
        yield InteractiveFigure(
            "smoothing", "Forward versus smoothed", caption, _stack(cv, plots), notes
        )

    validation = data.meta.get("validation")
    if isinstance(validation, dict) and isinstance(validation.get("estimators"), dict):
        model = _validation_plot(validation)
        if model is not None:
            width = validation.get("window_s")
            width_text = f"{width:g}" if isinstance(width, int | float) else str(width)
            caption = (
                f"{validation.get('windows')} GPS outages of {width_text} s were "
                "cut into the log and every estimator rerun: the RMS of its height minus the "
                "withheld GPS against the time into the outage (README, Validation)."
            )
            yield InteractiveFigure("validation", "Outage validation", caption, model, [])


def _validation_plot(validation: dict[str, Any]) -> Model | None:
    """RMS of height - withheld GPS against the time into the outage, one line per estimator."""
    from bokeh.layouts import column
    from bokeh.models import ColumnDataSource
    from bokeh.models.annotations import Legend, LegendItem
    from bokeh.plotting import figure

    from .validation import validation_curves

    p = figure(
        height=300,
        sizing_mode="stretch_width",
        tools=_TOOLS,
        toolbar_location=None,
        output_backend="canvas",
    )
    p.xaxis.axis_label = "time into the outage (s)"
    p.yaxis.axis_label = "RMS of height \u2212 withheld GPS (m)"
    palette = list(COLORS.values())
    items = []
    for c in validation_curves(validation):
        source = ColumnDataSource({"t": c.t_s, "y": c.rms_m})
        r: Any = p.line(
            "t", "y", source=source, line_width=1.6,
            line_dash="dashed" if c.baseline else "solid",
            color="black" if c.baseline else palette[c.index % len(palette)],
        )  # fmt: skip
        rms = f"{c.rms_text} m" if c.rms_text != "-" else "-"
        items.append(LegendItem(label=f"{c.label}: {rms}", renderers=[r]))
    if not items:
        return None
    p.add_layout(Legend(items=items, click_policy="hide", label_text_font_size="8pt"), "right")
    model: Model = column(p, sizing_mode="stretch_width")
    return model


# --- figures ---------------------------------------------------------------------------------


def _heights(cv: _Canvas) -> list[Figure]:
    from bokeh.models.annotations import Span

    data = cv.data
    t = data.t_s
    p = cv.plot("height (m)", height=380)
    cv.outages(p)
    baro, baro_label = baro_for_drawing(data)
    gps = data.columns["gps_alt_m"]
    fix = data.fix
    hover: list[Any] = []
    zsb, smooth = data.col("h_zsb_m"), data.col("h_smooth_m")
    lim = _height_lim(data, baro)
    cv.line(p, t, baro, baro_label, "#8c8c8c", line_width=1.0)
    if fix.any():
        hover.append(cv.points(p, t[fix], gps[fix], "GPS fixes", "black", size=3.0, alpha=0.5))
    for name in ("h_kf2_m", "h_kf2_smooth_m", "h_imm_m"):
        values = data.col(name)
        if values is not None:
            dash = "dashed" if name == "h_kf2_smooth_m" else "solid"
            r = cv.line(
                p,
                t,
                values,
                HEIGHT_COLUMNS[name],
                COLORS[name],
                line_width=0.8,
                alpha=0.8,
                line_dash=dash,
            )
            r.visible = True
    truth = data.col("h_true_m")
    if truth is not None:
        cv.line(p, t, truth, "truth", C[3], line_width=1.0, line_dash="dotted")
    for name, label in (("h_smooth_m", "ZSB smoothed"), ("h_zsb_m", "ZSB")):
        h = zsb if name == "h_zsb_m" else smooth
        if h is None:
            continue
        std = data.col("h_std_zsb_m" if name == "h_zsb_m" else "h_std_smooth_m")
        if std is not None:
            cv.band(p, t, h - 2 * std, h + 2 * std, f"{label} \u00b12\u03c3", COLORS[name], 0.2)
        hover.append(cv.line(p, t, h, label, COLORS[name], line_width=1.6))
    if lim is not None:
        p.y_range = _range(lim)
    cv.hover(p, hover, "m")
    plots = [p]
    for names in minus_gps_panels(data):
        one = len(names) == 1
        title = HEIGHT_COLUMNS[names[0]] if one else "comparators"
        q = cv.plot(f"{title} \u2212 GPS (m)", height=170)
        cv.outages(q)
        diffs: list[F64 | None] = []
        rs = []
        for name in names:
            h = data.columns[name]
            d = h[fix] - gps[fix]
            diffs.append(d)
            std_name = {"h_zsb_m": "h_std_zsb_m", "h_smooth_m": "h_std_smooth_m"}.get(name, "")
            std = data.col(std_name)
            if std is not None:
                gv = data.col("gps_var_m2")
                two = 2 * np.sqrt(std[fix] ** 2 + (gv[fix] if gv is not None else 0.0))
                label = "\u00b12\u03c3 (height and GPS)"
                cv.band(q, t[fix], -two, two, label, COLORS[name], 0.15)
            label = f"{HEIGHT_COLUMNS[name]} \u2212 GPS"
            rs.append(cv.points(q, t[fix], d, label, COLORS[name], size=2.5))
        q.add_layout(Span(location=0, dimension="width", line_color="black", line_width=0.6))
        lim_d = robust_lim(diffs, min_span=1.0, sample=data.sample_rows)
        if lim_d is not None:
            q.y_range = _range(lim_d)
        cv.hover(q, rs, "m")
        plots.append(q)
    if truth is not None:
        q = cv.plot("height \u2212 truth (m)", height=200)
        cv.outages(q)
        std = data.col("h_std_zsb_m")
        if std is not None:
            cv.band(q, t, -std, std, "ZSB \u00b11\u03c3", C[0], 0.15)
        errs: list[F64 | None] = []
        # The comparators first and thin, the ZSB (and smoothed) on top.
        order = [*reversed(HEIGHT_COLUMNS)]
        for name in order:
            label = HEIGHT_COLUMNS[name]
            h = data.col(name)
            if name == "baro_alt_m" or h is None:
                continue
            errs.append(h - truth)
            cv.line(
                q, t, h - truth, label, COLORS[name], line_width=1.2 if name == "h_zsb_m" else 0.7
            )
        lim_e = robust_lim(errs[-2:], min_span=1.0, sample=data.sample_rows)
        if lim_e is not None:
            q.y_range = _range(lim_e)
        plots.append(q)
    return plots


def _residuals(cv: _Canvas) -> list[Figure]:
    from bokeh.models.annotations import Span

    data = cv.data
    t = data.t_s
    r = data.columns["innovation_m"]
    s = data.col("innovation_var_m2")
    fix = np.isfinite(r)
    settled = t >= transient_end_s(data)
    p = cv.plot("innovation (m)")
    cv.outages(p)
    two = None
    if s is not None:
        two = 2 * np.sqrt(np.maximum(s, 0.0))
        cv.band(p, t[fix], -two[fix], two[fix], "\u00b12\u221aS", C[0], 0.18)
    used = fix & ~data.gated
    hov = [cv.points(p, t[used], r[used], "innovation", C[0])]
    gated = data.gated & fix
    if gated.any():
        cv.points(
            p, t[gated], r[gated], f"gated, not used ({int(gated.sum())})", C[3], marker="x", size=6
        )
    p.add_layout(Span(location=0, dimension="width", line_color="black", line_width=0.6))
    lim = robust_lim(
        [np.where(used, r, np.nan), two, None if two is None else -two],
        settled,
        min_span=1.0,
        sample=data.sample_rows,
    )
    if lim is not None:
        p.y_range = _range(lim)
    cv.hover(p, hov, "m")

    q = cv.plot("post-fit residual GPS \u2212 h (m)")
    cv.outages(q)
    gps = data.columns["gps_alt_m"]
    res_all: list[F64 | None] = []
    hov = []
    for name, color in (("h_zsb_m", C[0]), ("h_smooth_m", C[1])):
        h = data.col(name)
        if h is None:
            continue
        ok = data.fix & np.isfinite(h)
        res = gps[ok] - h[ok]
        res_all.append(res)
        hov.append(cv.points(q, t[ok], res, f"GPS \u2212 {HEIGHT_COLUMNS[name]}", color, size=2.5))
    lim = robust_lim(res_all, min_span=1.0, sample=data.sample_rows)
    if lim is not None:
        q.y_range = _range(lim)
    cv.hover(q, hov, "m")

    n = cv.plot("NIS (\u2212)", log=True)
    cv.outages(n)
    nis = data.columns.get("nis", np.full_like(t, np.nan))
    ok = np.isfinite(nis) & ~data.gated
    hov = [cv.points(n, t[ok], np.maximum(nis[ok], 1e-6), "NIS at the fixes", C[0], size=2.5)]
    n.line(
        x=[cv.x_range.start, cv.x_range.end],
        y=[CHI2_1_95] * 2,
        color=C[3],
        line_dash="dashed",
        legend_label=f"\u03c7\u00b2(1) 95 % bound {CHI2_1_95:.2f}",
    )
    v, tv = nis[ok], t[ok]
    w = int(min(200, max(5, v.shape[0] // 25)))
    if v.shape[0] >= 2 * w:
        csum = np.cumsum(np.concatenate([[0.0], v]))
        mean = (csum[w:] - csum[:-w]) / w
        lo_w = _chi2_quantile(-_Z975, w) / w
        hi_w = _chi2_quantile(_Z975, w) / w
        n.varea(
            x=[cv.x_range.start, cv.x_range.end],
            y1=[lo_w, lo_w],
            y2=[hi_w, hi_w],
            fill_color=C[2],
            fill_alpha=0.15,
            legend_label=f"95 % band of a {w}-fix mean",
        )
        cv.line(n, tv[w - 1 :], mean, f"running mean of {w} fixes", C[2], line_width=1.4)
    if v.shape[0]:
        lo = max(1e-4, float(np.quantile(v, 0.01)) / 2)
        hi = max(10.0, float(np.quantile(v, 0.999)) * 2)
        n.y_range = _range((lo, hi))
    cv.hover(n, hov, "")
    return [p, q, n]


def _hypotheses(cv: _Canvas, flat: dict[str, str]) -> list[Figure]:
    from bokeh.models import LinearColorMapper
    from bokeh.models.annotations import ColorBar

    data = cv.data
    plots: list[Figure] = []
    if "heatmap" not in flat:
        t_edges, a_edges, density = node_heatmap(data)
        p = cv.plot("a (\u2212)", height=320)
        x0, x1 = cv.x(t_edges[:1])[0], cv.x(t_edges[-1:])[0]
        shown = np.sqrt(np.clip(density, 0.0, None))
        top = float(np.nanmax(shown)) if np.isfinite(shown).any() else 1.0
        mapper = LinearColorMapper(
            palette="Viridis256", low=0.0, high=max(top, 1e-12), nan_color="white"
        )
        p.image(
            image=[np.ma.filled(np.ma.masked_invalid(shown), np.nan)],
            x=float(x0),
            y=float(a_edges[0]),
            dw=float(x1 - x0),
            dh=float(a_edges[-1] - a_edges[0]),
            color_mapper=mapper,  # type: ignore[call-arg]
            level="image",
        )
        p.add_layout(
            ColorBar(color_mapper=mapper, title="\u221a share of the probability", width=8), "left"
        )
        for name, label, color, dash in (
            ("a_zsb", "a ZSB", "white", "solid"),
            ("a_smooth", "a smoothed", C[1], "dashed"),
            ("a_true", "a truth", C[3], "dotted"),
        ):
            values = data.col(name)
            if values is not None:
                cv.line(p, data.t_s, values, label, color, line_width=1.4, line_dash=dash)
        p.y_range = _range((float(a_edges[0]), float(a_edges[-1])))
        p.grid.visible = False
        plots.append(p)
    n_eff = data.col("n_eff")
    if "n_eff" not in flat and n_eff is not None:
        q = cv.plot("n_eff (\u2212)", height=200)
        cv.outages(q)
        ok = data.fix & np.isfinite(n_eff)
        r = cv.line(q, data.t_s[ok], n_eff[ok], f"n_eff (of m = {data.grid.shape[0]})", C[0])
        cv.hover(q, [r], "")
        plots.append(q)
    return plots


def _estimates(cv: _Canvas, flat: dict[str, str]) -> list[Figure]:

    data = cv.data
    t = data.t_s
    settled = t >= transient_end_s(data)
    plots: list[Figure] = []
    for kind in ("a", "b"):
        if kind == "a" and "a" in flat:
            continue
        unit, suffix, var_suffix = ("\u2212", "", "") if kind == "a" else ("m", "_m", "_m2")
        p = cv.plot("scale-factor error a (\u2212)" if kind == "a" else "bias b (m)")
        cv.outages(p)
        focus: list[F64 | None] = []
        hov = []
        for est, label, color in (("zsb", "ZSB", C[0]), ("smooth", "ZSB smoothed", C[1])):
            mean = data.col(f"{kind}_{est}{suffix}")
            if mean is None:
                continue
            var = data.col(f"{kind}_var_{est}{var_suffix}")
            if var is not None:
                sd = np.sqrt(np.maximum(var, 0.0))
                cv.band(p, t, mean - sd, mean + sd, f"{label} \u00b11\u03c3", color, 0.2)
                focus += [mean - sd, mean + sd]
            focus.append(mean)
            hov.append(cv.line(p, t, mean, label, color, line_width=1.4))
        for label, a_col, b_col, color in (
            ("KF2", "a_kf2", "b_kf2_m", C[2]),
            ("IMM", "a_imm", "b_imm_m", C[4]),
        ):
            values = data.col(a_col if kind == "a" else b_col)
            if values is not None:
                cv.line(p, t, values, label, color, line_width=0.8, alpha=0.8)
        truth = data.col("a_true" if kind == "a" else "b_true_m")
        if truth is not None:
            focus.append(truth)
            cv.line(p, t, truth, "truth", C[3], line_dash="dotted")
        if kind == "b" and (px4 := data.col("b_px4_m")) is not None:
            focus.append(px4)
            cv.line(p, t, px4, "PX4 estimator_baro_bias", C[5])
        lim = robust_lim(
            focus, settled, min_span=1e-4 if kind == "a" else 1.0, sample=data.sample_rows
        )
        if lim is not None:
            p.y_range = _range(lim)
        cv.hover(p, hov, unit if unit != "\u2212" else "")
        plots.append(p)
    return plots


def _smoothing(cv: _Canvas, flat: dict[str, str]) -> list[Figure]:

    data = cv.data
    t = data.t_s
    plots: list[Figure] = []
    for quantity, fwd_name, smooth_name, spread, is_var, ylabel in (
        ("h", "h_zsb_m", "h_smooth_m", "h_std_zsb_m", False, "height: smoothed \u2212 forward (m)"),
        ("a", "a_zsb", "a_smooth", "a_var_zsb", True, "a: smoothed \u2212 forward (\u2212)"),
        ("b", "b_zsb_m", "b_smooth_m", "b_var_zsb_m2", True, "b: smoothed \u2212 forward (m)"),
    ):
        if quantity == "a" and "smooth_a" in flat:
            continue
        fwd, smooth = data.col(fwd_name), data.col(smooth_name)
        if fwd is None or smooth is None:
            continue
        p = cv.plot(ylabel, height=200)
        cv.outages(p)
        sd_raw = data.col(spread)
        sd = None
        if sd_raw is not None:
            sd = np.sqrt(np.maximum(sd_raw, 0.0)) if is_var else sd_raw
            cv.band(p, t, -sd, sd, "forward \u00b11\u03c3", C[0], 0.15)
        diff = smooth - fwd
        r = cv.line(p, t, diff, "smoothed \u2212 forward", C[1])
        lim = robust_lim(
            [diff, sd, None if sd is None else -sd],
            t >= transient_end_s(data),
            min_span=1e-4 if quantity == "a" else 0.5,
            sample=data.sample_rows,
        )
        if lim is not None:
            p.y_range = _range(lim)
        cv.hover(p, [r], "")
        plots.append(p)
    return plots


def _stack(cv: _Canvas, plots: list[Figure]) -> Model:
    """The plots of one figure in a column, one toolbar, the time label on the last only."""
    from bokeh.layouts import gridplot

    for p in plots[:-1]:
        p.xaxis.axis_label = None
    plots[-1].xaxis.axis_label = cv.xlabel
    grid: Model = gridplot(
        [[p] for p in plots],
        merge_tools=True,
        toolbar_location="above",
        sizing_mode="stretch_width",
    )
    return grid


# --- shared with the PDF --------------------------------------------------------------------


def _height_lim(data: ReportData, baro: F64) -> tuple[float, float] | None:
    gps = data.columns["gps_alt_m"]
    return robust_lim(
        [gps[data.fix], data.col("h_zsb_m"), data.col("h_smooth_m"), data.col("h_true_m"), baro],
        q=0.001,
        pad=0.05,
        min_span=2.0,
        sample=data.sample_rows,
    )


def _chi2_quantile(p_z: float, k: float) -> float:
    """Wilson-Hilferty approximation of a chi-square(k) quantile (z = normal quantile)."""
    c = 2.0 / (9.0 * k)
    return k * max(0.0, 1.0 - c + p_z * math.sqrt(c)) ** 3


def _range(lim: tuple[float, float]) -> Range1d:
    from bokeh.models import Range1d

    return Range1d(start=float(lim[0]), end=float(lim[1]))


def _clean(values: F64) -> F64:
    """A float64 array for Bokeh (sent as binary; NaN stays NaN: a gap in a line)."""
    return np.ascontiguousarray(values, dtype=np.float64)
