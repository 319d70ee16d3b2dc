"""The summary table's content, as text, shared by the HTML and the PDF report.

The figures themselves come from :func:`zsb_replay.summary.summarize` (held in
:attr:`ReportData.summary`); this module only formats them. Strings are plain text, not
escaped: the HTML writer escapes them, the PDF writer draws them without mathtext.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from typing import Any

from .. import __version__
from ..summary import CHI2_1_95, HEIGHT_COLUMNS
from .data import ReportData
from .story import (
    GAP_HEADER,
    VALIDATION_HEADER,
    VerdictLine,
    gap_rows,
    phase_header,
    phase_rows,
    validation_rows,
    verdict,
)

__all__ = ["SummaryTables", "summary_tables"]


@dataclass(frozen=True)
class SummaryTables:
    """The summary, ready to lay out.

    Attributes:
        rows: (label, value) pairs of the main table.
        rms_header: Column headings of the accuracy table.
        rms_rows: One row per height column: label, RMS vs GPS and (with truth) vs truth.
        warnings: The run's warnings and the report's own notes.
        verdict: The verdict lines (page 1, before any figure).
        gap_header: Headings of the outages and logger gaps table.
        gap_rows: Its rows (none without outages or gaps).
        phase_header: Headings of the per-phase table.
        phase_rows: Its rows.
        validation_text: What the validation table is (empty without one).
        validation_header: Its headings.
        validation_rows: Its rows (none without a ``validation`` metadata entry).
    """

    rows: list[tuple[str, str]]
    rms_header: list[str]
    rms_rows: list[list[str]]
    warnings: list[str]
    verdict: list[VerdictLine]
    gap_header: list[str]
    gap_rows: list[list[str]]
    phase_header: list[str]
    phase_rows: list[list[str]]
    validation_text: str = ""
    validation_header: list[str] | None = None
    validation_rows: list[list[str]] | None = None


def fmt_m(value: float, digits: int = 3) -> str:
    """A length in metres as text (``-`` when not finite)."""
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def _fmt_std(value: float) -> str:
    if not math.isfinite(value):
        return "-"
    return f"{value:.5f}" if value == 0 or value >= 1e-5 else f"{value:.1e}"


def _duration(seconds: float) -> str:
    text = f"{seconds:.1f} s"
    if seconds >= 60:
        whole = round(seconds)
        h, rest = divmod(whole, 3600)
        minutes, s = divmod(rest, 60)
        text += f" ({h} h {minutes:02d} min {s:02d} s)" if h else f" ({minutes} min {s:02d} s)"
    return text


def _channel(info: Any) -> str:
    if not isinstance(info, dict) or not info.get("topic"):
        return "-"
    msgtype = str(info.get("msgtype") or "")
    parts = [msgtype if msgtype != info["topic"] else ""]
    if isinstance(info.get("count"), int):
        parts.append(f"{info['count']} messages")
    rate = info.get("rate_hz")
    if isinstance(rate, int | float) and math.isfinite(rate):
        parts.append(f"{rate:.1f} Hz")
    detail = ", ".join(p for p in parts if p)
    return f"{info['topic']} ({detail})" if detail else str(info["topic"])


def _extra_columns(data: ReportData) -> str:
    groups = (
        ("truth", ("h_true_m", "a_true", "b_true_m")),
        ("ZSB smoother", ("h_smooth_m",)),
        ("KF2", ("h_kf2_m",)),
        ("KF2 RTS", ("h_kf2_smooth_m",)),
        ("IMM", ("h_imm_m",)),
        ("PX4 baro bias", ("b_px4_m",)),
    )
    present = [name for name, cols in groups if any(data.has(c) for c in cols)]
    return ", ".join(present) if present else "none"


def summary_tables(data: ReportData) -> SummaryTables:
    """Format a report's summary.

    Args:
        data: The report data.

    Returns:
        The summary tables, as plain text.
    """
    s = data.summary
    meta = data.meta
    source = meta.get("source", {})
    rows: list[tuple[str, str]] = [
        ("Source file", s.path or "-"),
        ("Format", s.format or "-"),
        ("Baro channel", _channel(source.get("baro_channel"))),
        ("GPS channel", _channel(source.get("gps_channel"))),
        ("Other series", _extra_columns(data)),
    ]
    if data.start_ns is not None and data.time_is_utc:
        start = dt.datetime.fromtimestamp(data.start_ns / 1e9, tz=dt.UTC)
        rows.append(("Start (UTC)", start.strftime("%Y-%m-%d %H:%M:%S")))
    else:
        rows.append(("Clock", "the log's own clock (not UTC)"))
    rows += [
        ("Duration", _duration(s.duration_s)),
        ("Baro samples", str(s.baro_samples)),
        ("GPS fixes used", str(s.fixes_used)),
    ]
    gated = meta.get("counts", {}).get("fixes_gated")
    if isinstance(gated, int) and gated > 0:
        rows.append(("GPS fixes gated", f"{gated} of the fixes failed the innovation gate"))
    rejected = sum(s.fixes_rejected.values())
    reasons = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in s.fixes_rejected.items() if v)
    rows.append(("GPS fixes not used", f"{rejected} ({reasons})" if rejected else "0"))
    if s.outages:
        longest = max(s.outages, key=lambda o: o.duration_s)
        rows.append(
            (
                "GPS outages",
                f"{len(s.outages)}, longest {longest.duration_s:.1f} s "
                f"(from {longest.start_s:.1f} s to {longest.end_s:.1f} s)",
            )
        )
    else:
        rows.append(("GPS outages", "none"))
    if s.logger_gaps:
        longest = max(s.logger_gaps, key=lambda o: o.duration_s)
        rows.append(
            (
                "Segments (logger gaps)",
                f"{s.segments}: {len(s.logger_gaps)} gap(s) with nothing logged, longest "
                f"{longest.duration_s:.1f} s (from {longest.start_s:.1f} s to "
                f"{longest.end_s:.1f} s); the filter restarts in each segment",
            )
        )
    rows += [
        ("Final a (1\u03c3)", f"{s.final_a:.5f} ± {_fmt_std(s.final_a_std)}"),
        ("Final b (1\u03c3)", f"{fmt_m(s.final_b_m)} ± {fmt_m(s.final_b_std_m)} m"),
        ("NIS mean", f"{s.nis_mean:.3f} (1 for a consistent filter)"),
        (
            "NIS inside 95 % bound",
            f"{100.0 * s.nis_inside_95:.1f} % of the fixes below the χ²(1) 95 % quantile "
            f"{CHI2_1_95:.2f} (95 % for a consistent filter)",
        ),
    ]
    if s.completeness < 1.0:
        rows.append(("Completeness", f"{100.0 * s.completeness:.1f} % of the log was read"))
    grid = data.grid
    if data.grid_known and grid.shape[0] > 1:
        filt = meta.get("filter")
        if isinstance(filt, dict) and filt.get("form") == "moving":
            # The moving form's nodes follow a's posterior; the grid is only their bounds.
            text = (
                f"{grid.shape[0]} nodes moving with a's estimate, allowed from "
                f"{grid[0]:.4f} to {grid[-1]:.4f}"
            )
        else:
            text = (
                f"{grid.shape[0]} candidates a from {grid[0]:.4f} to {grid[-1]:.4f} "
                f"(spacing {(grid[-1] - grid[0]) / (grid.shape[0] - 1):.4f})"
            )
        rows.append(("Hypotheses", text))
    from .validation import tuning_rows

    rows += tuning_rows(meta)
    rows += [
        ("Output file", str(data.parquet)),
        (
            "Written by",
            f"{meta.get('tool', 'zsb-replay')} {meta.get('version', '?')}; report by "
            f"zsb-replay {__version__}",
        ),
    ]
    header = ["height", "RMS vs GPS at the fixes (m)"]
    truth = bool(s.rms_vs_truth_m)
    if truth:
        header.append("RMS vs truth (m)")
    rms_rows = []
    for col, label in HEIGHT_COLUMNS.items():
        if col not in s.rms_vs_gps_m:
            continue
        row = [label, fmt_m(s.rms_vs_gps_m[col])]
        if truth:
            row.append(fmt_m(s.rms_vs_truth_m.get(col, math.nan)))
        rms_rows.append(row)
    validation_text, validation = validation_rows(data)
    return SummaryTables(
        rows=rows,
        rms_header=header,
        rms_rows=rms_rows,
        warnings=[*s.warnings, *data.notes],
        verdict=verdict(data),
        gap_header=GAP_HEADER,
        gap_rows=gap_rows(data),
        phase_header=phase_header(data),
        phase_rows=phase_rows(data),
        validation_text=validation_text,
        validation_header=VALIDATION_HEADER,
        validation_rows=validation,
    )
