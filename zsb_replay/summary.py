"""Summary figures of one replay, computed from its Parquet table and metadata.

The report's summary table and the batch summary use the same numbers, computed here once:
counts, outages, final estimates, RMS of (h - GPS) at the fixes for every height column
present (raw baro, ZSB, smoother, comparators), RMS against the truth where the log carries
it, and NIS consistency (mean, share inside the 95 % chi-square(1) bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .schema import F64

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "CHI2_1_95",
    "HEIGHT_COLUMNS",
    "Outage",
    "Summary",
    "find_outages",
    "find_segment_outages",
    "summarize",
    "summarize_columns",
]

#: 95 % quantile of the chi-square distribution with one degree of freedom.
CHI2_1_95 = 3.841458820694124

#: Height columns that get RMS figures, with the label the report and batch use.
HEIGHT_COLUMNS: dict[str, str] = {
    "baro_alt_m": "raw baro",
    "h_zsb_m": "ZSB",
    "h_smooth_m": "ZSB smoothed",
    "h_kf2_m": "KF2",
    "h_kf2_smooth_m": "KF2 RTS",
    "h_imm_m": "IMM",
}

#: A gap between used fixes longer than this many median fix intervals (and at least
#: :data:`MIN_OUTAGE_S`) is a GPS outage.
OUTAGE_INTERVALS = 5.0
MIN_OUTAGE_S = 2.0


@dataclass(frozen=True)
class Outage:
    """A stretch of the flight without a used GPS fix.

    Attributes:
        start_s: Last fix before it (s since the first baro sample).
        end_s: First fix after it, or the end of the log (s).
    """

    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        """Length (s)."""
        return self.end_s - self.start_s


@dataclass
class Summary:
    """The summary figures of one replay.

    Attributes:
        path: Source log path.
        format: Source format.
        baro_channel: Baro topic used.
        gps_channel: GPS topic used.
        duration_s: Time from the first to the last baro sample (s).
        baro_samples: Rows.
        fixes_used: Fixes the filter used.
        fixes_rejected: Fixes not used, by reason.
        outages: GPS outages (baro logged, no fix), inside the segments.
        segments: Segments of the log (split at logger gaps).
        logger_gaps: Stretches with nothing logged between segments (last row before,
            first row after).
        final_a: Scale factor after the last fix.
        final_a_std: Its 1-sigma.
        final_b_m: Bias after the last fix (m).
        final_b_std_m: Its 1-sigma (m).
        rms_vs_gps_m: RMS of (h - GPS) at the fixes the filter used (gated ones excluded),
            by height column.
        rms_vs_truth_m: RMS of (h - truth) over all rows, by height column (if truth).
        nis_mean: Mean NIS over the fixes the filter used (gated fixes excluded).
        nis_inside_95: Share of those fixes with NIS inside the 95 % chi-square(1) bound.
        completeness: Share of the log's bytes read.
        warnings: Warnings of the run.
    """

    path: str
    format: str
    baro_channel: str | None
    gps_channel: str | None
    duration_s: float
    baro_samples: int
    fixes_used: int
    fixes_rejected: dict[str, int]
    outages: list[Outage]
    final_a: float
    final_a_std: float
    final_b_m: float
    final_b_std_m: float
    segments: int = 1
    logger_gaps: list[Outage] = field(default_factory=list)
    rms_vs_gps_m: dict[str, float] = field(default_factory=dict)
    rms_vs_truth_m: dict[str, float] = field(default_factory=dict)
    nis_mean: float = math.nan
    nis_inside_95: float = math.nan
    completeness: float = 1.0
    warnings: list[str] = field(default_factory=list)

    @property
    def longest_outage_s(self) -> float:
        """Duration of the longest outage (s), 0 without outages."""
        return max((o.duration_s for o in self.outages), default=0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view (outages as [start_s, end_s] pairs)."""
        d = asdict(self)
        d["outages"] = [[o.start_s, o.end_s] for o in self.outages]
        d["outage_count"] = len(self.outages)
        d["longest_outage_s"] = self.longest_outage_s
        d["logger_gaps"] = [[o.start_s, o.end_s] for o in self.logger_gaps]
        d["logger_gap_count"] = len(self.logger_gaps)
        d["longest_logger_gap_s"] = max((o.duration_s for o in self.logger_gaps), default=0.0)
        return d


def find_outages(fix_t_s: F64, end_s: float) -> list[Outage]:
    """GPS outages: gaps between used fixes (and after the last) that are too long.

    Args:
        fix_t_s: Times of the used fixes (s), ascending.
        end_s: Time of the last baro sample (s).

    Returns:
        The outages, in time order.
    """
    if fix_t_s.shape[0] == 0:
        return [Outage(0.0, end_s)] if end_s > 0 else []
    gaps = np.diff(fix_t_s)
    typical = float(np.median(gaps)) if gaps.shape[0] else 0.0
    limit = max(MIN_OUTAGE_S, OUTAGE_INTERVALS * typical)
    out = [Outage(float(fix_t_s[i]), float(fix_t_s[i + 1])) for i in np.flatnonzero(gaps > limit)]
    if end_s - float(fix_t_s[-1]) > limit:
        out.append(Outage(float(fix_t_s[-1]), end_s))
    return out


def find_segment_outages(
    t_s: F64, at_fix: np.ndarray[Any, Any], segment: np.ndarray[Any, Any]
) -> tuple[list[Outage], list[Outage]]:
    """GPS outages inside each segment, and the logger gaps between segments.

    Args:
        t_s: Row times (s), ascending.
        at_fix: Rows that carry a fix.
        segment: Segment of each row (non-decreasing).

    Returns:
        ``(outages, logger_gaps)``. Within each segment the outages are those of
        :func:`find_outages` (the stretch before a segment's first fix is not one; a
        segment without any fix is one whole); the fix interval that sets "too long" is
        the median over all the segments. With one segment this is :func:`find_outages`.
    """
    fix_t = t_s[at_fix]
    gaps = np.diff(fix_t)
    seg_fix = segment[at_fix]
    inside = gaps[seg_fix[1:] == seg_fix[:-1]] if gaps.shape[0] else gaps
    typical = float(np.median(inside)) if inside.shape[0] else 0.0
    limit = max(MIN_OUTAGE_S, OUTAGE_INTERVALS * typical)
    outages: list[Outage] = []
    logger_gaps: list[Outage] = []
    starts = np.flatnonzero(np.diff(segment) > 0) + 1
    bounds = [0, *starts.tolist(), int(t_s.shape[0])]
    for k in range(len(bounds) - 1):
        r0, r1 = bounds[k], bounds[k + 1]
        if k:
            logger_gaps.append(Outage(float(t_s[r0 - 1]), float(t_s[r0])))
        seg_t = t_s[r0:r1]
        f_t = seg_t[at_fix[r0:r1]]
        start, end = float(seg_t[0]), float(seg_t[-1])
        if f_t.shape[0] == 0:
            if end > start:
                outages.append(Outage(start, end))
            continue
        d = np.diff(f_t)
        outages.extend(Outage(float(f_t[i]), float(f_t[i + 1])) for i in np.flatnonzero(d > limit))
        if end - float(f_t[-1]) > limit:
            outages.append(Outage(float(f_t[-1]), end))
    return outages, logger_gaps


def _col(table: pa.Table, name: str) -> F64:
    return np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=np.float64)


def _rms(x: F64) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.shape[0] else math.nan


def summarize(table: pa.Table, meta: dict[str, Any]) -> Summary:
    """Summary figures from a zsb-replay output table and its metadata.

    Args:
        table: The Parquet table (as read by :func:`zsb_replay.output.parquet.read_output`).
        meta: Its ``zsb_replay`` metadata.

    Returns:
        The summary.
    """
    names = table.column_names
    alpha_null = None
    if "alpha" in names:
        alpha_null = np.asarray(table.column("alpha").is_null().to_numpy(zero_copy_only=False))
    segment = None
    if "segment" in names:
        segment = np.asarray(table.column("segment").to_numpy(zero_copy_only=False))
    return summarize_columns(
        lambda name: _col(table, name),
        names,
        meta,
        rows=int(table.num_rows),
        alpha_null=alpha_null,
        segment=segment,
    )


def summarize_columns(
    column: Callable[[str], F64],
    names: Collection[str],
    meta: dict[str, Any],
    *,
    rows: int,
    alpha_null: np.ndarray[Any, Any] | None = None,
    segment: np.ndarray[Any, Any] | None = None,
    rms_vs_truth_m: dict[str, float] | None = None,
) -> Summary:
    """Summary figures from an output's columns (every row, or a subset that keeps them).

    A subset of the rows gives the same figures as every row when it holds every row with
    a fix, the first and last row, and both rows at every segment boundary, and the RMS
    against the truth (over every row) is given (:mod:`zsb_replay.report.stream`).

    Args:
        column: A column by name, as float64 (one value per row of the subset).
        names: The columns present.
        meta: The ``zsb_replay`` metadata.
        rows: Rows of the output (the baro samples).
        alpha_null: Rows without hypothesis probabilities (None: no ``alpha`` column).
        segment: Segment of each row (None: no ``segment`` column, one segment).
        rms_vs_truth_m: RMS of (h - truth) over every row, by height column, when the
            columns are a subset; None computes it from the columns.

    Returns:
        The summary.
    """
    t_s = column("t_s")
    gps = column("gps_alt_m")
    at_fix = np.isfinite(gps)
    # A baro logged relative to the ground is compared on the GPS datum.
    datum = float(meta.get("baro_datum_m", 0.0) or 0.0)

    def height(col: str) -> F64:
        values = column(col)
        return values + datum if col == "baro_alt_m" else values

    rms_truth: dict[str, float] = {}
    if rms_vs_truth_m is not None:
        rms_truth = dict(rms_vs_truth_m)
    elif "h_true_m" in names:
        truth = column("h_true_m")
        rms_truth = {col: _rms(height(col) - truth) for col in HEIGHT_COLUMNS if col in names}
    # Fixes the innovation gate rejected (a fix on the row but no alpha) are not part of
    # the filter's consistency figures.
    gated = np.zeros(t_s.shape[0], dtype=bool)
    if alpha_null is not None:
        gated = at_fix & np.asarray(alpha_null, dtype=bool)
    nis = column("nis")
    nis = nis[np.isfinite(nis) & ~gated]
    # Accuracy at the fixes the filter used: a gated fix is one the filter judged an outlier
    # (its count is in the summary beside it).
    used = at_fix & ~gated
    rms_gps = {col: _rms(height(col)[used] - gps[used]) for col in HEIGHT_COLUMNS if col in names}
    source = meta.get("source", {})
    counts = meta.get("counts", {})
    final = meta.get("final", {})
    fix_t = t_s[at_fix]
    end_s = float(t_s[-1]) if t_s.shape[0] else 0.0
    logger_gaps: list[Outage] = []
    if segment is not None and t_s.shape[0]:
        outages, logger_gaps = find_segment_outages(t_s, at_fix, np.asarray(segment))
    else:
        outages = find_outages(fix_t, end_s)
    return Summary(
        path=str(source.get("path", "")),
        format=str(source.get("format", "")),
        baro_channel=(source.get("baro_channel") or {}).get("topic"),
        gps_channel=(source.get("gps_channel") or {}).get("topic"),
        duration_s=end_s - (float(t_s[0]) if t_s.shape[0] else 0.0),
        baro_samples=rows,
        fixes_used=int(counts.get("fixes_used", int(np.count_nonzero(at_fix)))),
        fixes_rejected={str(k): int(v) for k, v in counts.get("fixes_rejected", {}).items()},
        outages=outages,
        segments=len(logger_gaps) + 1,
        logger_gaps=logger_gaps,
        final_a=float(final.get("a", math.nan)),
        final_a_std=float(final.get("a_std", math.nan)),
        final_b_m=float(final.get("b_m", math.nan)),
        final_b_std_m=float(final.get("b_std_m", math.nan)),
        rms_vs_gps_m=rms_gps,
        rms_vs_truth_m=rms_truth,
        nis_mean=float(np.mean(nis)) if nis.shape[0] else math.nan,
        nis_inside_95=float(np.mean(nis <= CHI2_1_95)) if nis.shape[0] else math.nan,
        completeness=float(meta.get("completeness", 1.0)),
        warnings=[str(w) for w in meta.get("warnings", [])],
    )
