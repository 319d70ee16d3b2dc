"""What a report says about a flight, before any figure: the verdict, the tables, the notes.

One file on purpose: every decision a report states in words (verdict, tables, left-out
panels, y limits), shared by the HTML and the PDF layouts.

The HTML (Bokeh) and the PDF (matplotlib) reports draw the same content; what they say and
which panels they leave out is decided here once:

* :func:`verdict`: one line each for consistency, accuracy against GPS, outage bridging,
  a or nodes at a bound, data problems and the warnings, with a pass/warn/fail mark and
  what to do;
* :func:`gap_rows`: the GPS outages and logger gaps with the height change during each;
* :func:`phase_rows`: RMS against GPS and NIS per flight phase (climb, cruise, descent by
  the vertical speed of the ZSB height);
* :func:`validation_rows`: the outage validation of ``run --validate`` (metadata key
  ``validation``), where present;
* :func:`flat_panels`: the panels that would be empty (a pinned scale factor: one heat-map
  stripe, n_eff flat at 1, a zero smoothed-minus-forward a), each with the line said instead;
* :func:`robust_lim`: y limits from robust quantiles after the first-fix transient.

Strings are plain text; the writers escape them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..schema import F64
from ..summary import CHI2_1_95, HEIGHT_COLUMNS
from .data import SAMPLE_ROWS, ReportData

__all__ = [
    "MARKS",
    "PHASE_SPEED_M_S",
    "VerdictLine",
    "baro_for_drawing",
    "flat_panels",
    "gap_rows",
    "minus_gps_panels",
    "phase_rows",
    "robust_lim",
    "transient_end_s",
    "validation_rows",
    "verdict",
]

#: The mark of each verdict status, as drawn.
MARKS = {"pass": "\u2713 pass", "warn": "! warn", "fail": "\u2717 fail", "info": "\u2013 n/a"}

#: Vertical speed (m/s) above which a stretch is a climb (below minus it: a descent).
PHASE_SPEED_M_S = 0.5

#: Window of the vertical speed (s): the ZSB height's change over it.
PHASE_WINDOW_S = 10.0

#: Rows :func:`flight_phase` works on at once.
PHASE_BLOCK_ROWS = 1 << 16

#: A scale factor that moves less than this over the flight is pinned (not estimated).
PINNED_A = 1e-9

#: Rows of the gap table at most (the longest are kept, in time order).
MAX_GAP_ROWS = 40


@dataclass(frozen=True)
class VerdictLine:
    """One line of the verdict.

    Attributes:
        topic: What it is about (``consistency``, ``accuracy``, ...).
        status: ``pass``, ``warn``, ``fail`` or ``info`` (not measured).
        finding: What the numbers say.
        advice: What to do (empty when nothing).
    """

    topic: str
    status: str
    finding: str
    advice: str = ""

    @property
    def mark(self) -> str:
        """The status as drawn (a check, an exclamation mark or a cross, and the word)."""
        return MARKS[self.status]


# --- the verdict ------------------------------------------------------------------------


def verdict(data: ReportData) -> list[VerdictLine]:
    """The verdict of one replay, one line per topic, in reading order.

    Args:
        data: The report data.

    Returns:
        Consistency, accuracy, outage bridging, bounds, data problems, warnings.
    """
    return [
        _consistency(data),
        _accuracy(data),
        _bridging(data),
        _bounds(data),
        _data_problems(data),
        _warnings(data),
    ]


def _consistency(data: ReportData) -> VerdictLine:
    s = data.summary
    n = _used_nis_count(data)
    if n == 0 or not math.isfinite(s.nis_mean):
        return VerdictLine("consistency", "info", "no NIS (no fix was used)")
    finding = (
        f"NIS mean {s.nis_mean:.2f} (1 when consistent), {100.0 * s.nis_inside_95:.1f} % of "
        f"{n} fixes inside the 95 % bound {CHI2_1_95:.2f} (95 % when consistent)"
    )
    if n < 20:
        return VerdictLine("consistency", "warn", finding, "too few fixes to judge")
    if s.nis_mean < 0.5:
        status = "fail" if s.nis_mean < 0.25 else "warn"
        advice = "noise set too high (the 1\u03c3 bands are too wide): try --tune"
    elif s.nis_mean > 2.0 or s.nis_inside_95 < 0.9:
        status = "fail" if s.nis_mean > 4.0 or s.nis_inside_95 < 0.8 else "warn"
        advice = (
            "noise set too low, or GPS errors the model lacks (jumps, a delay): try --tune, "
            "and look at the residuals page"
        )
    else:
        return VerdictLine("consistency", "pass", finding)
    return VerdictLine("consistency", status, finding, advice)


def _accuracy(data: ReportData) -> VerdictLine:
    s = data.summary
    rms = s.rms_vs_gps_m.get("h_zsb_m", math.nan)
    if not math.isfinite(rms):
        return VerdictLine("accuracy", "info", "no RMS against GPS (no fix)")
    gps_std = _gps_std_m(data)
    raw = s.rms_vs_gps_m.get("baro_alt_m", math.nan)
    finding = f"ZSB \u2212 GPS RMS {rms:.2f} m at the fixes"
    if math.isfinite(raw):
        finding += f" (raw baro {raw:.2f} m)"
    if math.isfinite(gps_std):
        finding += f", GPS 1\u03c3 {gps_std:.2f} m"
    truth = s.rms_vs_truth_m.get("h_zsb_m", math.nan)
    if math.isfinite(truth):
        finding += f"; against the truth {truth:.2f} m"
    if not math.isfinite(gps_std) or rms <= 1.5 * gps_std:
        return VerdictLine("accuracy", "pass", finding)
    status = "warn" if rms <= 3.0 * gps_std else "fail"
    advice = (
        "the height leaves the GPS by more than its noise: look at the height \u2212 GPS "
        "panels; gated or stuck fixes, a GPS delay (--tune) or too little bias process noise"
    )
    return VerdictLine("accuracy", status, finding, advice)


def _bridging(data: ReportData) -> VerdictLine:
    validation = data.meta.get("validation")
    zsb = _validation_zsb(validation)
    if zsb is None:
        s = data.summary
        longest = s.longest_outage_s
        text = "not measured"
        if longest > 0:
            text += f" (longest GPS outage in the log {longest:.1f} s)"
        return VerdictLine("outage bridging", "info", text, "run with --validate to measure it")
    rms, cover = _num(zsb.get("rms_m")), _num(zsb.get("cover_2sigma"))
    width = _num(validation.get("window_s")) if isinstance(validation, dict) else math.nan
    count = validation.get("windows") if isinstance(validation, dict) else None
    finding = f"ZSB RMS {rms:.2f} m over {count} cut outage(s) of {width:g} s"
    if math.isfinite(cover):
        finding += f", {100.0 * cover:.0f} % inside \u00b12\u03c3 (95 % when honest)"
    if not math.isfinite(cover) or cover >= 0.9:
        return VerdictLine("outage bridging", "pass", finding)
    status = "warn" if cover >= 0.7 else "fail"
    return VerdictLine(
        "outage bridging",
        status,
        finding,
        "the 1\u03c3 grows too slowly in outages: raise process_noise.q_b_per_s or try --tune",
    )


def _bounds(data: ReportData) -> VerdictLine:
    lo, hi = _a_bounds(data)
    a = data.col("a_zsb")
    if a is None or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return VerdictLine("a at a bound", "info", "no scale-factor estimate")
    span = hi - lo
    settled = data.t_s >= transient_end_s(data)
    values = [a[settled]] if settled.any() else [a]
    nodes = data.alpha_nodes
    if nodes is not None and nodes.size:
        # Nodes that carry weight, after the first-fix transient (those outside the bounds
        # get none, by construction), where a is well determined (1 sigma <= a twentieth of
        # the grid): while the posterior of a is still wide, its +-4 sigma nodes reach the
        # bounds because of that width, not because a wants to lie beyond them.
        fixes = data.alpha_t_s >= transient_end_s(data)
        a_var = data.col("a_var_zsb")
        if a_var is not None:
            sd = np.sqrt(np.maximum(a_var[data.alpha_row], 0.0))
            fixes &= np.isfinite(sd) & (sd <= span / 20.0)
        weighted = (data.alpha > 0.01) & fixes[:, None]
        if weighted.any():
            values.append(nodes[weighted].astype(np.float64))
    low = min(float(np.nanmin(v)) for v in values)
    high = max(float(np.nanmax(v)) for v in values)
    final_a = data.summary.final_a
    if float(np.nanmax(a)) - float(np.nanmin(a)) < PINNED_A:
        return VerdictLine(
            "a at a bound",
            "info",
            f"a is pinned at {final_a:.5f} (not estimated; the paper form with this Q_a)",
            "with filter.form = moving (the default) a is estimated",
        )
    tol = 0.02 * span
    at = [name for name, hit in (("lower", low <= lo + tol), ("upper", high >= hi - tol)) if hit]
    finding = (
        f"final a {final_a:.5f}; a and its nodes between {low:.4f} and {high:.4f} "
        f"(bounds {lo:.4f} to {hi:.4f})"
    )
    if not at:
        return VerdictLine("a at a bound", "pass", finding)
    return VerdictLine(
        "a at a bound",
        "warn",
        finding + f": at the {' and '.join(at)} bound",
        "widen hypotheses.a_min / a_max (--set hypotheses.a_min=-0.1)",
    )


def _data_problems(data: ReportData) -> VerdictLine:
    s = data.summary
    counts = data.meta.get("counts", {})
    problems: list[str] = []
    rejected = sum(s.fixes_rejected.values())
    if rejected:
        reasons = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in s.fixes_rejected.items() if v)
        problems.append(f"{rejected} GPS messages not used ({reasons})")
    gated = counts.get("fixes_gated")
    if isinstance(gated, int) and gated > 0:
        problems.append(f"{gated} fixes gated")
    decode = counts.get("decode_errors")
    if isinstance(decode, int) and decode > 0:
        problems.append(f"{decode} messages not decoded")
    baro_read, baro_samples = counts.get("baro_read"), counts.get("baro_samples")
    if isinstance(baro_read, int) and isinstance(baro_samples, int) and baro_read > baro_samples:
        problems.append(f"{baro_read - baro_samples} baro samples dropped")
    if s.logger_gaps:
        problems.append(f"{len(s.logger_gaps)} logger gap(s) ({s.segments} segments)")
    if s.completeness < 1.0:
        problems.append(f"truncated log ({100.0 * s.completeness:.1f} % read)")
    if not problems:
        return VerdictLine("data", "pass", "no rejected samples, no logger gap, log complete")
    serious = s.completeness < 1.0 or (rejected > 0.2 * max(1, s.fixes_used + rejected))
    return VerdictLine(
        "data",
        "warn" if serious else "pass",
        "; ".join(problems),
        "see the gaps table and the warnings" if serious else "",
    )


def _warnings(data: ReportData) -> VerdictLine:
    count = len(data.summary.warnings)
    if count == 0:
        return VerdictLine("warnings", "pass", "none")
    first = data.summary.warnings[0]
    if len(first) > 140:
        first = first[:137] + "..."
    more = f" (and {count - 1} more)" if count > 1 else ""
    return VerdictLine("warnings", "warn", f"{count}: {first}{more}", "read them below")


# --- tables -------------------------------------------------------------------------------


def gap_rows(data: ReportData) -> list[list[str]]:
    """The GPS outages and logger gaps, in time order, with the height change in each.

    Args:
        data: The report data.

    Returns:
        Rows of kind, start (s), end (s), duration (s), ZSB height change (m), ZSB 1-sigma at
        the end (m). At most :data:`MAX_GAP_ROWS` rows (the longest), then a count row.
    """
    spans = [("GPS outage", o) for o in data.summary.outages]
    spans += [("logger gap", g) for g in data.summary.logger_gaps]
    if not spans:
        return []
    dropped = 0
    if len(spans) > MAX_GAP_ROWS:
        dropped = len(spans) - MAX_GAP_ROWS
        spans = sorted(spans, key=lambda s: -s[1].duration_s)[:MAX_GAP_ROWS]
    spans.sort(key=lambda s: s[1].start_s)
    t = data.t_s
    h = data.col("h_zsb_m")
    std = data.col("h_std_zsb_m")
    rows: list[list[str]] = []
    for kind, span in spans:
        change, end_std = math.nan, math.nan
        if h is not None:
            i0 = int(np.searchsorted(t, span.start_s, side="left"))
            i1 = min(int(np.searchsorted(t, span.end_s, side="right")) - 1, t.shape[0] - 1)
            if 0 <= i0 < t.shape[0] and i1 >= i0:
                change = float(h[i1] - h[i0])
                if std is not None:
                    end_std = float(std[max(i0, i1 - 1)])
        rows.append(
            [
                kind,
                f"{span.start_s:.1f}",
                f"{span.end_s:.1f}",
                f"{span.duration_s:.1f}",
                _fmt(change, 2),
                _fmt(end_std, 2),
            ]
        )
    if dropped:
        rows.append([f"... and {dropped} shorter", "", "", "", "", ""])
    return rows


#: Headings of :func:`gap_rows`.
GAP_HEADER = [
    "kind",
    "start (s)",
    "end (s)",
    "duration (s)",
    "height change (m)",
    "1\u03c3 at end (m)",
]


def phase_rows(data: ReportData) -> list[list[str]]:
    """RMS against GPS and NIS per flight phase (climb, cruise, descent).

    The phase of a row comes from the vertical speed of the ZSB height over
    :data:`PHASE_WINDOW_S` (climb above :data:`PHASE_SPEED_M_S`, descent below minus it).

    Args:
        data: The report data.

    Returns:
        Rows of phase, time share (%), fixes used, RMS of (h - GPS) of every height at
        them (m), their NIS mean; phases without a row are left out.
    """
    h = data.col("h_zsb_m")
    if h is None:
        return []
    t = data.t_s
    if data.phase is not None and data.phase_time is not None:
        phase, time_in = data.phase, data.phase_time  # worked out on every row at load
    else:
        phase = flight_phase(t, h)
        time_in = phase_time(t, phase)
    gps = data.columns["gps_alt_m"]
    nis = data.col("nis")
    fix = data.fix & ~data.gated
    heights = [c for c in HEIGHT_COLUMNS if c != "baro_alt_m" and data.col(c) is not None]
    total = max(float(t[-1] - t[0]), 1e-9)
    rows: list[list[str]] = []
    for code, name in ((1, "climb"), (0, "cruise / level"), (-1, "descent")):
        sel = phase == code
        n_rows, seconds = time_in.get(code, (0, 0.0))
        if not n_rows:
            continue
        share = 100.0 * seconds / total
        at = sel & fix
        row = [name, f"{share:.0f}", str(int(at.sum()))]
        for c in heights:
            values = data.columns[c]
            row.append(_fmt(_rms(values[at] - gps[at]), 2))
        nis_at = nis[at] if nis is not None else np.zeros(0)
        nis_at = nis_at[np.isfinite(nis_at)]
        row.append(_fmt(float(nis_at.mean()) if nis_at.shape[0] else math.nan, 2))
        rows.append(row)
    return rows


def phase_header(data: ReportData) -> list[str]:
    """Headings of :func:`phase_rows`."""
    heights = [c for c in HEIGHT_COLUMNS if c != "baro_alt_m" and data.col(c) is not None]
    return [
        "phase",
        "time (%)",
        "fixes",
        *(f"{HEIGHT_COLUMNS[c]} (m)" for c in heights),
        "NIS mean",
    ]


def flight_phase(t_s: F64, h_m: F64) -> np.ndarray[Any, np.dtype[np.int8]]:
    """The phase of every row: 1 climb, 0 cruise or level, -1 descent.

    Args:
        t_s: Row times (s), ascending.
        h_m: A height (m) at those rows (NaN rows count as level).

    Returns:
        One int8 per row.
    """
    ok = np.isfinite(h_m)
    phase = np.zeros(t_s.shape[0], dtype=np.int8)
    if ok.sum() < 2:
        return phase
    half = PHASE_WINDOW_S / 2
    tt, hh = t_s[ok], h_m[ok]
    # In blocks of rows: a 100-hour flight's temporaries would be six row-long arrays.
    for i in range(0, t_s.shape[0], PHASE_BLOCK_ROWS):
        t = t_s[i : i + PHASE_BLOCK_ROWS]
        ahead = np.interp(np.minimum(t + half, tt[-1]), tt, hh)
        behind = np.interp(np.maximum(t - half, tt[0]), tt, hh)
        span = np.minimum(t + half, tt[-1]) - np.maximum(t - half, tt[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            vz = np.where(span > 0, (ahead - behind) / span, 0.0)
        block = phase[i : i + PHASE_BLOCK_ROWS]
        block[vz > PHASE_SPEED_M_S] = 1
        block[vz < -PHASE_SPEED_M_S] = -1
    return phase


def phase_time(t_s: F64, phase: np.ndarray[Any, np.dtype[np.int8]]) -> dict[int, tuple[int, float]]:
    """Rows and time (s) in each flight phase (a row lasts until the next one).

    Args:
        t_s: Row times (s), ascending.
        phase: The phase of every row (:func:`flight_phase`).

    Returns:
        For each phase code present, its row count and its time (s).
    """
    dt = np.diff(t_s, append=t_s[-1])
    out: dict[int, tuple[int, float]] = {}
    for code in (1, 0, -1):
        sel = phase == code
        n = int(np.count_nonzero(sel))
        if n:
            out[code] = (n, float(dt[sel].sum()))
    return out


#: Headings of :func:`validation_rows`.
VALIDATION_HEADER = [
    "estimator",
    "fixes withheld",
    "RMS (m)",
    "max |error| (m)",
    "inside \u00b12\u03c3",
]


def validation_rows(data: ReportData) -> tuple[str, list[list[str]]]:
    """The outage validation table of ``run --validate``, where the metadata has one.

    Args:
        data: The report data.

    Returns:
        A one-line description and one row per estimator; ``("", [])`` without a
        ``validation`` entry.
    """
    v = data.meta.get("validation")
    if not isinstance(v, dict) or not isinstance(v.get("estimators"), dict):
        return "", []
    rows: list[list[str]] = []
    for name, score in v["estimators"].items():
        if not isinstance(score, dict):
            continue
        cover = _num(score.get("cover_2sigma"))
        rows.append(
            [
                str(name),
                str(score.get("n_fixes", "-")),
                _fmt(_num(score.get("rms_m")), 2),
                _fmt(_num(score.get("max_abs_m")), 2),
                f"{100.0 * cover:.0f} %" if math.isfinite(cover) else "-",
            ]
        )
    width = _num(v.get("window_s"))
    text = (
        f"{v.get('windows', '?')} GPS outage(s) of {_fmt(width, 0)} s cut into the log, "
        f"{v.get('n_withheld', '?')} fixes withheld; each estimator's error at them"
    )
    return text, rows


# --- empty panels and limits ----------------------------------------------------------------


def flat_panels(data: ReportData) -> dict[str, str]:
    """The panels that would show nothing, each with the one line said instead.

    Keys: ``heatmap`` (all the probability on one candidate at every fix), ``n_eff`` (1 at
    every fix), ``a`` (a constant: pinned), ``smooth_a`` (smoothed minus forward a is 0).

    Args:
        data: The report data.

    Returns:
        The flat panels' keys and their notes.
    """
    notes: dict[str, str] = {}
    a = data.col("a_zsb")
    pinned = a is not None and float(np.nanmax(a) - np.nanmin(a)) < PINNED_A
    if data.alpha.shape[0]:
        top = data.alpha.max(axis=1)
        if float(top.min()) > 0.999 and np.unique(data.alpha.argmax(axis=1)).shape[0] == 1:
            notes["heatmap"] = (
                "Hypothesis probabilities: all of it on one candidate at every fix "
                f"(a = {data.summary.final_a:.5f}); the heat map would be one stripe."
            )
    n_eff = data.col("n_eff")
    if n_eff is not None:
        v = n_eff[np.isfinite(n_eff)]
        if v.shape[0] and float(v.max() - v.min()) < 1e-6:
            notes["n_eff"] = f"n_eff is {float(v[0]):.3f} at every fix (the scale factor pinned)."
    if pinned and a is not None:
        notes["a"] = (
            f"a is {float(np.nanmedian(a)):.5f} at every row: pinned, not estimated (the "
            "paper form's transition prior with this Q_a)."
        )
    fwd, smooth = data.col("a_zsb"), data.col("a_smooth")
    if fwd is not None and smooth is not None:
        d = smooth - fwd
        if not np.isfinite(d).any() or float(np.nanmax(np.abs(d))) < PINNED_A:
            notes["smooth_a"] = "a: smoothed \u2212 forward is 0 at every row (a is pinned)."
    return notes


def transient_end_s(data: ReportData) -> float:
    """End of the first-fix transient (s): where sqrt(S) first falls within 2x its median.

    Args:
        data: The report data.

    Returns:
        A time (s); the first row's time when there are no innovation variances.
    """
    return settle_time_s(data.t_s, data.col("innovation_var_m2"))


def settle_time_s(t_s: F64, innovation_var_m2: F64 | None) -> float:
    """:func:`transient_end_s` from the row times and the innovation variances (m^2).

    Args:
        t_s: Row times (s), ascending (every row with a fix among them).
        innovation_var_m2: The innovation variance of those rows (NaN off the fixes), or
            None.

    Returns:
        A time (s).
    """
    s = innovation_var_m2
    t0 = float(t_s[0])
    if s is None:
        return t0
    ok = np.isfinite(s)
    if ok.sum() < 5:
        return t0
    sd = np.sqrt(np.maximum(s[ok], 0.0))
    limit = 2.0 * float(np.median(sd))
    settled = np.flatnonzero(sd <= limit)
    if settled.shape[0] == 0:
        return t0
    return float(t_s[ok][settled[0]])


#: The most values of one series :func:`robust_lim` takes its quantiles from.
ROBUST_SAMPLES = SAMPLE_ROWS


def robust_lim(
    arrays: list[F64 | None],
    keep: np.ndarray[Any, np.dtype[np.bool_]] | None = None,
    *,
    q: float = 0.005,
    pad: float = 0.15,
    min_span: float = 0.0,
    sample: np.ndarray[Any, np.dtype[np.bool_]] | None = None,
) -> tuple[float, float] | None:
    """Y limits from robust quantiles of some series (a spike or a transient is clipped).

    Args:
        arrays: Series (same length as ``keep`` when given; None entries are skipped).
        keep: Rows that count (after the first-fix transient), or None for all.
        q: Quantile cut at each end.
        pad: Margin, as a share of the span.
        min_span: Smallest span.
        sample: For the rows of a long output (:attr:`ReportData.sample_rows`): those a
            stride over every row picks; a series of that length takes its values there.

    Returns:
        (low, high), or None when no finite value counts.
    """
    parts: list[F64] = []
    for a in arrays:
        if a is None:
            continue
        # At most ROBUST_SAMPLES evenly strided values per series: the quantiles of a
        # 1.8 M-row flight move by far less than a pixel, and they cost a sort's worth.
        pick: slice | np.ndarray[Any, np.dtype[np.bool_]] = slice(
            None, None, -(-a.shape[0] // ROBUST_SAMPLES)
        )
        if sample is not None and sample.shape == a.shape:
            pick = sample
        v = a[pick]
        if keep is not None and keep.shape == a.shape:
            v = v[keep[pick]]
        v = v[np.isfinite(v)]
        if v.shape[0]:
            parts.append(v)
    if not parts:
        return None
    allv = np.concatenate(parts)
    lo, hi = (float(x) for x in np.quantile(allv, [q, 1.0 - q]))
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - min_span / 2, mid + min_span / 2
    margin = pad * (hi - lo) if hi > lo else max(abs(hi), 1.0) * pad
    return lo - margin, hi + margin


def baro_for_drawing(data: ReportData) -> tuple[F64, str]:
    """The raw baro as drawn: on the GPS datum, its offset from GPS taken out when large.

    A raw baro 50 m off would stretch the height axis and flatten everything else; it is
    drawn shifted by its median offset from the GPS at the fixes, and the legend says by
    how much.

    Args:
        data: The report data.

    Returns:
        The values to draw and their legend label.
    """
    baro = data.columns["baro_alt_m"]
    label = "raw baro"
    datum = data.meta.get("baro_datum_m")
    if data.meta.get("baro_relative") and isinstance(datum, int | float) and datum != 0:
        baro = baro + float(datum)
        label = f"raw baro + datum {float(datum):.1f} m"
    gps = data.columns["gps_alt_m"]
    fix = data.fix & np.isfinite(baro)
    if fix.any():
        offset = float(np.median(baro[fix] - gps[fix]))
        g = gps[fix]
        span = float(np.quantile(g, 0.99) - np.quantile(g, 0.01)) if g.shape[0] > 1 else 0.0
        if abs(offset) > max(3.0, 0.1 * span):
            baro = baro - offset
            sign = "\u2212" if offset > 0 else "+"
            label += f" {sign} {abs(offset):.1f} m (its offset from GPS)"
    return baro, label


def minus_gps_panels(data: ReportData) -> list[list[str]]:
    """The "height - GPS" panels of the heights page: the ZSB, the smoother, the comparators.

    The ZSB and the smoothed height get a panel each (with the ±2 sigma of the difference);
    the comparators (KF2, KF2 RTS, IMM) share one, each a series the legend can hide.

    Args:
        data: The report data.

    Returns:
        The height columns of each panel (none without a fix).
    """
    if not data.fix.any():
        return []
    present = [c for c in HEIGHT_COLUMNS if c != "baro_alt_m" and data.col(c) is not None]
    panels = [[c] for c in present if c in ("h_zsb_m", "h_smooth_m")]
    comparators = [c for c in present if c not in ("h_zsb_m", "h_smooth_m")]
    return panels + ([comparators] if comparators else [])


# --- helpers --------------------------------------------------------------------------------


def _fmt(value: float, digits: int) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def _num(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def _rms(x: F64) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.shape[0] else math.nan


def _used_nis_count(data: ReportData) -> int:
    nis = data.col("nis")
    if nis is None:
        return 0
    return int(np.count_nonzero(np.isfinite(nis) & ~data.gated))


def _gps_std_m(data: ReportData) -> float:
    var = data.col("gps_var_m2")
    if var is None:
        return math.nan
    v = var[data.fix & np.isfinite(var)]
    return float(np.sqrt(np.median(v))) if v.shape[0] else math.nan


def _validation_zsb(validation: Any) -> dict[str, Any] | None:
    if not isinstance(validation, dict):
        return None
    estimators = validation.get("estimators")
    if not isinstance(estimators, dict):
        return None
    zsb = estimators.get("zsb")
    return zsb if isinstance(zsb, dict) else None


def _a_bounds(data: ReportData) -> tuple[float, float]:
    hyp = data.meta.get("config", {}).get("hypotheses", {})
    lo, hi = _num(hyp.get("a_min")), _num(hyp.get("a_max"))
    if math.isfinite(lo) and math.isfinite(hi):
        return lo, hi
    if data.grid_known and data.grid.shape[0] > 1:
        return float(data.grid[0]), float(data.grid[-1])
    return math.nan, math.nan
