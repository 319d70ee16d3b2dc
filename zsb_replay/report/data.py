"""What a report draws: the columns of one zsb-replay Parquet file as numpy arrays.

:func:`report_data` takes a table of an output (read by
:func:`zsb_replay.report.stream.load_report_data`: every row, or for a long output the rows
the figures show), checks the metadata and the types of the columns the report uses, and
computes the summary figures once with :func:`zsb_replay.summary.summarize`. The plot
functions of :mod:`zsb_replay.report.figures` take the resulting :class:`ReportData`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import LogError
from ..schema import AUX_COLUMNS, ESTIMATOR_COLUMNS, F64, OUTPUT_COLUMNS
from ..summary import Summary, summarize_columns

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "FLOAT_COLUMNS",
    "REPORT_COLUMNS",
    "SAMPLE_ROWS",
    "AlphaRows",
    "ReportData",
    "alpha_rows",
    "assemble",
    "check_meta",
    "check_times",
    "first_time_ns",
    "float_column",
    "report_data",
    "time_unit",
]

logger = logging.getLogger(__name__)

#: Outputs of at most this many rows are read whole; robust y limits take at most this many
#: values of a series (evenly strided), and a longer output is read for drawing
#: (:mod:`zsb_replay.report.stream`).
SAMPLE_ROWS = 200_000

#: The float columns a report may draw (contract, truth, estimators, autopilot).
FLOAT_COLUMNS: tuple[str, ...] = tuple(
    c.name
    for c in (*OUTPUT_COLUMNS, *AUX_COLUMNS, *ESTIMATOR_COLUMNS)
    if c.dtype in ("float64", "float32")
)

#: Every column a report reads (the float ones, the probabilities, the first timestamp and
#: the segments); the output's other columns are not read.
REPORT_COLUMNS: tuple[str, ...] = (*FLOAT_COLUMNS, "alpha", "alpha_a", "timestamp", "segment")


@dataclass
class ReportData:
    """One replay's output, ready to draw.

    Attributes:
        name: The source log's file name (the report's title).
        parquet: The Parquet file the data came from.
        meta: Its ``zsb_replay`` metadata.
        summary: The summary figures (every row, not decimated).
        t_s: Seconds since the first baro sample, one per row.
        columns: The float columns present in the file, by name (NaN where null).
        alpha_row: Rows carrying hypothesis probabilities (the fixes the filter used; a
            fix rejected by the innovation gate has none).
        alpha_t_s: Times of those rows (s).
        alpha: Hypothesis probabilities at those rows, shape (len(alpha_t_s), m).
        grid: The candidate scale factors a_i (m values; candidate numbers 0..m-1 when the
            metadata has no usable ``hypothesis_grid``).
        grid_known: Whether ``grid`` came from the metadata.
        alpha_nodes: Each node's a at the rows of ``alpha`` (column ``alpha_a``; the
            moving form's nodes move from fix to fix), or None when the file has none.
        start_ns: Time of the first row (ns; UTC epoch when ``time_is_utc``), or None.
        time_is_utc: Whether the times are UTC.
        notes: Problems met while preparing the report (shown with the warnings).
        clock: The figures' time axis: ``"elapsed"`` or ``"utc"`` (a UTC clock, used only
            when ``time_is_utc``).
        file_rows: Rows of the output; more than ``t_s`` holds when a long output was read
            for drawing (:mod:`zsb_replay.report.stream`), None when every row was read.
        sample_rows: With ``file_rows``: the rows held that a stride over every row picks
            (the values robust y limits are taken from), else None.
        phase: With ``file_rows``: each held row's flight phase, worked out on every row.
        phase_time: With ``file_rows``: rows and seconds of each flight phase over every
            row (:func:`zsb_replay.report.story.phase_time`).
    """

    name: str
    parquet: Path
    meta: dict[str, Any]
    summary: Summary
    t_s: F64
    columns: dict[str, F64]
    alpha_row: NDArray[np.bool_]
    alpha_t_s: F64
    alpha: NDArray[np.float32]
    grid: F64
    grid_known: bool = True
    alpha_nodes: NDArray[np.float32] | None = None
    start_ns: int | None = None
    time_is_utc: bool = False
    notes: list[str] = field(default_factory=list)
    clock: str = "elapsed"
    file_rows: int | None = None
    sample_rows: NDArray[np.bool_] | None = None
    phase: NDArray[np.int8] | None = None
    phase_time: dict[int, tuple[int, float]] | None = None
    # Which columns hold a finite value, and the row times on the time axis: asked for
    # dozens of times per report, each an O(rows) pass.
    _finite: dict[str, bool] = field(default_factory=dict, repr=False, compare=False)
    _t_axis: list[tuple[float, F64]] = field(default_factory=list, repr=False, compare=False)

    def col(self, name: str) -> F64 | None:
        """A column, or None when the file lacks it or it holds no finite value."""
        values = self.columns.get(name)
        if values is None:
            return None
        finite = self._finite.get(name)
        if finite is None:
            finite = self._finite[name] = bool(np.isfinite(values).any())
        return values if finite else None

    def has(self, *names: str) -> bool:
        """Whether every named column is present with at least one finite value."""
        return all(self.col(n) is not None for n in names)

    @property
    def fix(self) -> NDArray[np.bool_]:
        """Rows with a GPS fix attached."""
        return np.isfinite(self.columns["gps_alt_m"])

    @property
    def gated(self) -> NDArray[np.bool_]:
        """Rows whose fix the innovation gate rejected (a fix, an innovation, no alpha)."""
        return self.fix & ~self.alpha_row & np.isfinite(self.columns["innovation_m"])

    @property
    def has_smoother(self) -> bool:
        """Whether the file holds the forward-backward smoother's columns."""
        return self.has("h_smooth_m", "a_smooth", "b_smooth_m")

    @property
    def has_truth(self) -> bool:
        """Whether the log carried the truth (simulated logs)."""
        return self.has("h_true_m")

    @property
    def end_s(self) -> float:
        """Time of the last row (s)."""
        return float(self.t_s[-1])

    @property
    def time_unit(self) -> tuple[float, str]:
        """Seconds per unit of the time axis and its name (s, min or h by duration)."""
        return time_unit(self.end_s - float(self.t_s[0]))

    def t(self, t_s: F64) -> F64:
        """Times in the time axis' unit."""
        unit = self.time_unit[0]
        if t_s is not self.t_s:
            return t_s / unit
        if not self._t_axis or self._t_axis[0][0] != unit:
            self._t_axis[:] = [(unit, t_s / unit)]
        return self._t_axis[0][1]


def time_unit(span_s: float) -> tuple[float, str]:
    """Seconds per unit of a time axis spanning ``span_s`` seconds, and the unit's name.

    Returns:
        (1, "s") up to 30 minutes, (60, "min") up to 5 hours, else (3600, "h").
    """
    if span_s <= 1800.0:
        return 1.0, "s"
    if span_s <= 5 * 3600.0:
        return 60.0, "min"
    return 3600.0, "h"


def _fail(path: Path, what: str) -> LogError:
    return LogError(path, f"{what}; regenerate it with zsb-replay LOG -o OUT.parquet")


def check_times(path: Path, t_s: F64) -> None:
    """Raise unless the row times are finite and ascending.

    Raises:
        LogError: They are not.
    """
    if not np.isfinite(t_s).all() or (np.diff(t_s) < 0).any():
        raise _fail(path, "column 't_s' is not finite and ascending")


def check_meta(path: Path, meta: Any) -> dict[str, Any]:
    """The ``zsb_replay`` metadata, checked for the types the report relies on.

    Raises:
        LogError: A field has the wrong type.
    """
    if not isinstance(meta, dict):
        raise _fail(path, "the 'zsb_replay' metadata is not a JSON object")
    for key in ("source", "counts", "final"):
        if key in meta and not isinstance(meta[key], dict):
            raise _fail(path, f"metadata field '{key}' is not a JSON object")
    for key in ("baro_channel", "gps_channel"):
        value = meta.get("source", {}).get(key)
        if value is not None and not isinstance(value, dict):
            raise _fail(path, f"metadata field 'source.{key}' is not a JSON object")
    rejected = meta.get("counts", {}).get("fixes_rejected", {})
    if not isinstance(rejected, dict) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in rejected.values()
    ):
        raise _fail(path, "metadata field 'counts.fixes_rejected' is not an object of counts")
    for key, value in meta.get("final", {}).items():
        if value is not None and not isinstance(value, int | float):
            raise _fail(path, f"metadata field 'final.{key}' is not a number")
    if not isinstance(meta.get("warnings", []), list):
        raise _fail(path, "metadata field 'warnings' is not a list")
    if not isinstance(meta.get("completeness", 1.0), int | float):
        raise _fail(path, "metadata field 'completeness' is not a number")
    return meta


def float_column(path: Path, table: pa.Table, name: str) -> F64:
    """A numeric column of an output as float64.

    Raises:
        LogError: The column is not a number type.
    """
    import pyarrow as pa

    col = table.column(name)
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        raise _fail(path, f"column '{name}' is {col.type}, not a number")
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)


#: Rows with hypothesis probabilities (or node a), their values (one row each) and m.
AlphaRows = tuple[NDArray[np.bool_], NDArray[np.float32], int]


def alpha_rows(path: Path, col: pa.ChunkedArray | pa.Array, name: str = "alpha") -> AlphaRows:
    """The rows with hypothesis probabilities (or node a) and their values, chunk by chunk.

    Raises:
        LogError: The column is not a fixed-size list of floats.
    """
    import pyarrow as pa

    if not pa.types.is_fixed_size_list(col.type) or not pa.types.is_floating(col.type.value_type):
        raise _fail(path, f"column '{name}' is {col.type}, not a fixed-size list of floats")
    m = int(col.type.list_size)
    valid_parts: list[NDArray[np.bool_]] = []
    value_parts: list[NDArray[np.float32]] = []
    for chunk in col.chunks if isinstance(col, pa.ChunkedArray) else [col]:
        valid = np.asarray(chunk.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
        flat = chunk.values.slice(chunk.offset * m, len(chunk) * m)
        vals = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float32)
        valid_parts.append(valid)
        value_parts.append(vals.reshape(len(chunk), m)[valid])
    if not valid_parts:
        return np.zeros(0, dtype=bool), np.zeros((0, m), dtype=np.float32), m
    return np.concatenate(valid_parts), np.concatenate(value_parts), m


def _grid(meta: dict[str, Any], m: int) -> F64 | None:
    grid = meta.get("hypothesis_grid")
    if not isinstance(grid, list) or len(grid) != m:
        return None
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in grid):
        return None
    values = np.asarray(grid, dtype=np.float64)
    if not np.isfinite(values).all() or (m > 1 and not (np.diff(values) > 0).all()):
        return None
    return values


def report_data(table: pa.Table, meta: dict[str, Any], parquet: Path) -> ReportData:
    """Prepare a zsb-replay output table for drawing.

    Args:
        table: The table, as read by :func:`zsb_replay.output.parquet.read_output`.
        meta: Its ``zsb_replay`` metadata.
        parquet: The file it came from (for messages and the report).

    Returns:
        The report data, with the summary figures.

    Raises:
        LogError: The table has no rows, a column has the wrong type, or the metadata is
            malformed.
    """
    meta = check_meta(parquet, meta)
    if table.num_rows == 0:
        raise LogError(parquet, "the output has no rows; nothing to report")
    names = set(table.column_names)
    columns = {n: float_column(parquet, table, n) for n in FLOAT_COLUMNS if n in names}
    segment = None
    if "segment" in names:
        segment = np.asarray(table.column("segment").to_numpy(zero_copy_only=False))
    return assemble(
        parquet,
        meta,
        columns,
        alpha_rows(parquet, table.column("alpha")),
        alpha_rows(parquet, table.column("alpha_a"), "alpha_a") if "alpha_a" in names else None,
        segment=segment,
        start_ns=first_time_ns(table.column("timestamp")),
    )


def first_time_ns(timestamp: pa.ChunkedArray) -> int | None:
    """The first time of a ``timestamp`` column (ns), None when it has nulls or no times."""
    import pyarrow as pa

    if pa.types.is_timestamp(timestamp.type) and timestamp.null_count == 0 and len(timestamp):
        return int(timestamp.cast(pa.int64())[0].as_py())
    return None


def assemble(
    parquet: Path,
    meta: dict[str, Any],
    columns: dict[str, F64],
    alpha: AlphaRows,
    alpha_a: AlphaRows | None,
    *,
    segment: NDArray[Any] | None,
    start_ns: int | None,
    rows: int | None = None,
    rms_vs_truth_m: dict[str, float] | None = None,
) -> ReportData:
    """The report data from an output's float columns, probabilities and segments.

    Args:
        parquet: The file they came from.
        meta: Its metadata (checked).
        columns: The float columns, one value per row held.
        alpha: The ``alpha`` column on those rows (:func:`alpha_rows`).
        alpha_a: The ``alpha_a`` column on those rows, if the file has one.
        segment: The ``segment`` column on those rows, if the file has one.
        start_ns: The first row's time (ns), or None.
        rows: Rows of the output when the columns hold some of them (None: all).
        rms_vs_truth_m: With ``rows``: the RMS against the truth over every row.

    Returns:
        The report data, with the summary figures.

    Raises:
        LogError: A column has the wrong type, the rows are not in time order, or the
            metadata cannot be summarised.
    """
    t_s = columns["t_s"]
    check_times(parquet, t_s)
    valid, probabilities, m = alpha
    alpha_nodes: NDArray[np.float32] | None = None
    if alpha_a is not None:
        node_valid, nodes, node_m = alpha_a
        if node_m == m and node_valid.shape == valid.shape and (node_valid == valid).all():
            alpha_nodes = nodes
    notes: list[str] = []
    grid = _grid(meta, m)
    grid_known = grid is not None
    if grid is None:
        notes.append(
            f"the metadata has no usable hypothesis_grid of {m} values; the heat map shows "
            "candidate numbers instead of a"
        )
        grid = np.arange(m, dtype=np.float64)
    try:
        summary = summarize_columns(
            columns.__getitem__,
            columns.keys(),
            meta,
            rows=t_s.shape[0] if rows is None else rows,
            alpha_null=~valid,
            segment=segment,
            rms_vs_truth_m=rms_vs_truth_m,
        )
    except (TypeError, ValueError, AttributeError, KeyError) as exc:
        raise _fail(parquet, f"the metadata cannot be summarised ({exc})") from None
    source = meta.get("source", {})
    src_path = str(source.get("path") or "")
    name = Path(src_path).name if src_path else parquet.name
    return ReportData(
        name=name or src_path or parquet.name,
        parquet=parquet,
        meta=meta,
        summary=summary,
        t_s=t_s,
        columns=columns,
        alpha_row=valid,
        alpha_t_s=t_s[valid],
        alpha=probabilities,
        grid=grid,
        grid_known=grid_known,
        alpha_nodes=alpha_nodes,
        start_ns=start_ns,
        time_is_utc=bool(source.get("time_is_utc", False)),
        notes=notes,
        file_rows=rows,
    )
