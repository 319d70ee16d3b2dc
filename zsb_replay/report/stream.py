"""Reading an output for a report: only the columns it uses, only the rows it can show.

A 100-hour flight at 10 Hz is 3.6 M rows; a figure is 1,500 pixel columns wide, and every
line and band is drawn as the minimum and maximum of each pixel column
(:mod:`zsb_replay.report.decimate`). An output of at most
:data:`~zsb_replay.report.data.SAMPLE_ROWS` rows is read whole (only the columns in
:data:`~zsb_replay.report.data.REPORT_COLUMNS`). A longer one is read one row group at a
time, twice, and the report holds only these rows of it:

* every row with a fix or a per-fix value (GPS, innovation, NIS, n_eff, probabilities):
  the per-fix figures, points and numbers use all of them;
* every k-th row, k = ceil(rows / SAMPLE_ROWS): the rows a full read strides for the robust
  y limits (:attr:`ReportData.sample_rows`);
* the first and last row, both rows at every segment boundary, and the rows the outage
  table reads (each span's first and last row and the one before its last);
* in every pixel column of the time axis (split at the end of the first-fix transient),
  its first and last row and the rows of the minimum and the maximum of every series in
  :func:`drawn_series` (the columns and the combinations the figures draw, such as
  h +- 2 sigma and h - truth).

Min/max decimation of those rows gives the pixel columns of the full read, so the figures
are the same; the numbers printed are those of every row: the summary's RMS against the
truth and the time in each flight phase are accumulated over every row, and every other
figure is computed from rows that are all held (the fixes, the segment ends).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import LogError
from ..schema import F64
from ..summary import HEIGHT_COLUMNS, find_outages, find_segment_outages
from .data import (
    FLOAT_COLUMNS,
    REPORT_COLUMNS,
    SAMPLE_ROWS,
    AlphaRows,
    ReportData,
    alpha_rows,
    assemble,
    check_meta,
    check_times,
    first_time_ns,
    float_column,
    report_data,
    time_unit,
)
from .decimate import DRAW_BINS

if TYPE_CHECKING:
    import pyarrow.parquet as pq

__all__ = ["PER_FIX_COLUMNS", "drawn_series", "load_report_data", "read_for_drawing"]

logger = logging.getLogger(__name__)

#: Columns that hold a value only at the fixes: a row with one is always held.
PER_FIX_COLUMNS = ("gps_alt_m", "gps_var_m2", "innovation_m", "innovation_var_m2", "nis", "n_eff")

#: Read in the first pass: the time axis, the fixes, the segments, the phases, the transient.
_FIRST_PASS = ("t_s", "gps_alt_m", "segment", "h_zsb_m", "innovation_var_m2")

#: Height and spread columns of the +-2 sigma bands, and mean and variance of the +-1 sigma.
_SIGMA_BANDS = (("h_zsb_m", "h_std_zsb_m"), ("h_smooth_m", "h_std_smooth_m"))
_VAR_BANDS = (
    ("a_zsb", "a_var_zsb"),
    ("a_smooth", "a_var_smooth"),
    ("b_zsb_m", "b_var_zsb_m2"),
    ("b_smooth_m", "b_var_smooth_m2"),
    ("b_px4_m", "b_var_px4_m2"),
)
#: Smoothed and forward columns whose difference is drawn.
_DIFFS = (
    ("h_smooth_m", "h_zsb_m"),
    ("a_smooth", "a_zsb"),
    ("b_smooth_m", "b_zsb_m"),
    ("h_kf2_smooth_m", "h_kf2_m"),
)


def drawn_series(cols: dict[str, F64]) -> list[F64]:
    """Every per-row series the figures reduce to pixel columns, on some rows.

    The columns themselves, and the combinations drawn: heights +- 2 sigma, means +- 1
    sigma (sigma the square root of the variance), heights minus the truth, smoothed minus
    forward. A figure that draws a new per-row combination adds it here.

    Args:
        cols: Float columns by name, on the same rows.

    Returns:
        The series (in no particular order).
    """
    out = [v for k, v in cols.items() if k != "t_s"]
    for h, std in _SIGMA_BANDS:
        if h in cols and std in cols:
            out += [cols[h] - 2 * cols[std], cols[h] + 2 * cols[std]]
    for mean, var in _VAR_BANDS:
        if mean in cols and var in cols:
            sd = np.sqrt(np.maximum(cols[var], 0.0))
            out += [cols[mean] - sd, cols[mean] + sd]
    truth = cols.get("h_true_m")
    if truth is not None:
        out += [cols[c] - truth for c in HEIGHT_COLUMNS if c != "baro_alt_m" and c in cols]
    out += [cols[a] - cols[b] for a, b in _DIFFS if a in cols and b in cols]
    return out


def load_report_data(parquet: Path) -> ReportData:
    """Read a zsb-replay Parquet file for a report (only the columns and rows it draws).

    Args:
        parquet: A file written by ``zsb-replay LOG -o OUT.parquet``.

    Returns:
        The report data.

    Raises:
        LogError: Missing, not Parquet, not a zsb-replay output, missing or mistyped
            columns, malformed metadata, no rows.
    """
    from ..output.parquet import open_output, read_output

    if parquet.is_dir():
        raise LogError(parquet, "is a directory; give a Parquet file written by zsb-replay")
    pf, meta = open_output(parquet)
    if pf.metadata.num_rows <= SAMPLE_ROWS:
        table, meta = read_output(parquet, columns=REPORT_COLUMNS)
        data = report_data(table, meta, parquet)
    else:
        data = read_for_drawing(pf, meta, parquet)
    logger.debug(
        "%s: %d of %d rows held, %d fixes with probabilities, %d candidates",
        parquet,
        data.t_s.shape[0],
        data.file_rows or data.t_s.shape[0],
        data.alpha_t_s.shape[0],
        data.grid.shape[0],
    )
    return data


def read_for_drawing(pf: pq.ParquetFile, meta: dict[str, Any], parquet: Path) -> ReportData:
    """The report data of a long output: the rows the figures show, the figures of all.

    Args:
        pf: The open output (:func:`zsb_replay.output.parquet.open_output`).
        meta: Its metadata.
        parquet: Its path (for messages and the report).

    Returns:
        The report data, ``file_rows`` set.

    Raises:
        LogError: As :func:`zsb_replay.report.data.report_data`.
    """
    meta = check_meta(parquet, meta)
    names = set(pf.schema_arrow.names)
    n_rows = int(pf.metadata.num_rows)
    first = _first_pass(pf, parquet, names)
    step = -(-n_rows // SAMPLE_ROWS)
    # Pass 2: every column the report uses, on the rows held.
    wanted = [c for c in REPORT_COLUMNS if c in names and c != "timestamp"]
    floats = [c for c in FLOAT_COLUMNS if c in names]
    held = _Growing()
    widths: dict[str, int] = {}
    truth_sq: dict[str, list[float]] = {}
    datum = float(meta.get("baro_datum_m", 0.0) or 0.0)
    ts_nulls, start_ns = 0, None
    r0 = 0
    for g in range(pf.num_row_groups):
        chunk = pf.read_row_group(g, columns=[*wanted, "timestamp"])
        n = chunk.num_rows
        rows = np.arange(r0, r0 + n)
        ts = chunk.column("timestamp")
        ts_nulls += ts.null_count
        if g == 0:
            start_ns = first_time_ns(ts)
        cols = {c: float_column(parquet, chunk, c) for c in floats}
        keep = first.special[r0 : r0 + n] | (rows % step == 0)
        for c in PER_FIX_COLUMNS:
            if c in cols:
                keep |= np.isfinite(cols[c])
        for c in ("alpha", "alpha_a"):
            if c in chunk.column_names:
                keep |= np.asarray(chunk.column(c).is_valid().to_numpy(zero_copy_only=False))
        keep[_extremes(first.pixel(cols["t_s"]), drawn_series(cols))] = True
        if "h_true_m" in cols:
            truth = cols["h_true_m"]
            for c in HEIGHT_COLUMNS:
                if c in cols:
                    d = (cols[c] + datum if c == "baro_alt_m" else cols[c]) - truth
                    d = d[np.isfinite(d)]
                    acc = truth_sq.setdefault(c, [0.0, 0.0])
                    acc[0] += float(np.sum(d**2))
                    acc[1] += d.shape[0]
        idx = np.flatnonzero(keep)
        for c in wanted:
            if c in cols:
                held.add(c, cols[c][idx])
            elif c in ("alpha", "alpha_a"):  # the probabilities as numpy at once
                valid, values, m = alpha_rows(parquet, chunk.column(c).take(idx), c)
                held.add(f"{c}.valid", valid)
                held.add(f"{c}.values", values)
                widths[c] = m
            else:
                held.add(c, np.asarray(chunk.column(c).take(idx).to_numpy(zero_copy_only=False)))
        held.add("_row", rows[idx])
        del chunk, cols
        r0 += n
    import pyarrow as pa

    kept_rows = held.pop("_row")
    columns = {c: held.pop(c) for c in floats}
    probabilities: dict[str, AlphaRows] = {
        c: (held.pop(f"{c}.valid"), held.pop(f"{c}.values"), m) for c, m in widths.items()
    }
    segment = held.pop("segment") if "segment" in wanted else None
    del held
    pa.default_memory_pool().release_unused()  # what the row groups' decoding kept
    rms_truth = {c: math.sqrt(s / k) if k else math.nan for c, (s, k) in truth_sq.items()}
    data = assemble(
        parquet,
        meta,
        columns,
        probabilities["alpha"],
        probabilities.get("alpha_a"),
        segment=segment,
        start_ns=start_ns if ts_nulls == 0 else None,
        rows=n_rows,
        rms_vs_truth_m=rms_truth if "h_true_m" in columns else None,
    )
    data.sample_rows = kept_rows % step == 0
    if first.phase is not None:
        data.phase = first.phase[kept_rows]
        data.phase_time = first.phase_time
    return data


@dataclass
class _FirstPass:
    """What the first pass over a long output found (every row's, as the full read has it).

    Attributes:
        special: Rows always held (first, last, segment ends, the outage table's rows).
        phase: Flight phase of every row, or None without a ZSB height.
        phase_time: Rows and seconds in each phase.
        unit: Seconds per unit of the figures' time axis.
        t0: The axis' first time (in its unit).
        width: Width of a pixel column (in the axis' unit).
        settled_s: End of the first-fix transient (s).
    """

    special: NDArray[np.bool_]
    phase: NDArray[np.int8] | None
    phase_time: dict[int, tuple[int, float]] | None
    unit: float
    t0: float
    width: float
    settled_s: float

    def pixel(self, t_s: F64) -> NDArray[np.int64]:
        """The pixel column of each time, split at the transient's end (non-decreasing)."""
        bins = ((t_s / self.unit - self.t0) / self.width).astype(np.int64)
        ids: NDArray[np.int64] = np.minimum(bins, DRAW_BINS - 1)
        return (2 * ids + (t_s >= self.settled_s)).astype(np.int64)


def _first_pass(pf: pq.ParquetFile, parquet: Path, names: set[str]) -> _FirstPass:
    """Pass 1: the time axis, the fixes, the outages, the phases and the transient's end."""
    from .story import flight_phase, phase_time, settle_time_s

    n_rows = int(pf.metadata.num_rows)
    t_s = np.empty(n_rows)
    h = np.full(n_rows, np.nan) if "h_zsb_m" in names else None
    at_fix = np.zeros(n_rows, dtype=bool)
    segment = np.zeros(n_rows, dtype=np.int64) if "segment" in names else None
    fix_t: list[F64] = []
    fix_var: list[F64] = []
    read = [c for c in _FIRST_PASS if c in names]
    r0 = 0
    for g in range(pf.num_row_groups):
        chunk = pf.read_row_group(g, columns=read)
        r1 = r0 + chunk.num_rows
        t_s[r0:r1] = float_column(parquet, chunk, "t_s")
        at_fix[r0:r1] = np.isfinite(float_column(parquet, chunk, "gps_alt_m"))
        if h is not None:
            h[r0:r1] = float_column(parquet, chunk, "h_zsb_m")
        if segment is not None:
            segment[r0:r1] = float_column(parquet, chunk, "segment")
        if "innovation_var_m2" in names:
            var = float_column(parquet, chunk, "innovation_var_m2")
            ok = np.isfinite(var)
            fix_t.append(t_s[r0:r1][ok])
            fix_var.append(var[ok])
        r0 = r1
    check_times(parquet, t_s)
    special = np.zeros(n_rows, dtype=bool)
    special[[0, -1]] = True
    if segment is not None:
        bounds = np.flatnonzero(np.diff(segment) > 0) + 1
        special[bounds] = True
        special[bounds - 1] = True
        outages, gaps = find_segment_outages(t_s, at_fix, segment)
    else:
        outages, gaps = find_outages(t_s[at_fix], float(t_s[-1])), []
    del segment, at_fix
    for span in (*outages, *gaps):  # the rows story.gap_rows reads
        i0 = int(np.searchsorted(t_s, span.start_s, side="left"))
        i1 = min(int(np.searchsorted(t_s, span.end_s, side="right")) - 1, n_rows - 1)
        special[[min(i0, n_rows - 1), i1, max(i1 - 1, 0)]] = True
    phase, seconds = None, None
    if h is not None and np.isfinite(h).any():
        phase = flight_phase(t_s, h)
        seconds = phase_time(t_s, phase)
    del h
    settled_s = float(t_s[0])
    if fix_t:
        settled_s = settle_time_s(np.concatenate(fix_t), np.concatenate(fix_var))
    # The pixel columns as decimate.bin_starts makes them on the figures' time axis.
    unit = time_unit(float(t_s[-1] - t_s[0]))[0]  # as ReportData.time_unit
    t0, t1 = float(t_s[0] / unit), float(t_s[-1] / unit)
    width = (t1 - t0) / DRAW_BINS if t1 > t0 else 1.0
    return _FirstPass(special, phase, seconds, unit, t0, width, settled_s)


class _Growing:
    """Arrays appended to in place, their capacity doubled when full.

    One large allocation per array, which glibc maps and hands back when freed; thousands
    of small per-row-group pieces joined at the end would leave its heap fragmented (120 MB
    on a 100-hour flight).
    """

    def __init__(self) -> None:
        self._buf: dict[str, NDArray[Any]] = {}
        self._n: dict[str, int] = {}

    def add(self, name: str, values: NDArray[Any]) -> None:
        """Append values (rows) to the named array."""
        buf, n = self._buf.get(name), self._n.get(name, 0)
        need = n + values.shape[0]
        if buf is None or need > buf.shape[0]:
            cap = max(need, 2 * buf.shape[0] if buf is not None else 1 << 16)
            grown = np.empty((cap, *values.shape[1:]), dtype=values.dtype)
            if buf is not None:
                grown[:n] = buf[:n]
            self._buf[name] = buf = grown
        buf[n:need] = values
        self._n[name] = need

    def pop(self, name: str) -> NDArray[Any]:
        """The named array, exactly as long as what was added (its buffer dropped)."""
        buf, n = self._buf.pop(name), self._n.pop(name)
        return buf if n == buf.shape[0] else buf[:n].copy()


def _extremes(ids: NDArray[np.int64], series: list[F64]) -> NDArray[np.int64]:
    """Rows of the first and last row of every bin and of each series' min and max in it.

    Args:
        ids: Bin of every row (non-decreasing).
        series: Values on those rows (NaN ignored).

    Returns:
        Row indices (with repeats).
    """
    n = ids.shape[0]
    starts = np.flatnonzero(np.diff(ids, prepend=-1))
    ends = np.append(starts[1:] - 1, n - 1)
    found = [starts, ends]
    if series:
        y = np.stack(series)  # one series a row: the reductions run along contiguous rows
        counts = np.diff(np.append(starts, n)).astype(np.int64)
        where = np.arange(n)
        for reduce in (np.fmin, np.fmax):
            ext = np.repeat(reduce.reduceat(y, starts, axis=1), counts, axis=1)
            at = np.minimum.reduceat(np.where(y == ext, where, n), starts, axis=1)
            found.append(at[at < n])
    return np.concatenate(found)
