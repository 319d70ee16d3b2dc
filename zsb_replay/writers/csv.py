"""Write a :class:`~zsb_replay.writers.streams.FlightStreams` as one CSV file.

One row per distinct time stamp (the union of the baro, GPS and truth times, ascending),
with the header::

    timestamp_ns,baro_pressure_pa,gps_alt_m,gps_var_m2,lat_deg,lon_deg,gps_fix,h_true_m,a_true,b_true_m

(the three truth columns only when the streams carry truth). A cell is empty where the
stream has no sample at that time (and where a sample's value is NaN); ``gps_fix`` is 1
or 0. Floats are written as the shortest decimal that reads back to the same float64
(Arrow's CSV writer), so :class:`~zsb_replay.readers.csv_reader.CsvReader` gives back the
arrays bit for bit. A stream that has the same stamp twice gets a second row for it, so
nothing is lost. Only the header stamps are written (CSV has one clock).

Written with ``pyarrow.csv`` (vectorised: two million rows take a few seconds at most)
and atomically through :func:`zsb_replay.atomic.atomic_output`.
"""

# pyarrow is imported inside the functions that use it, by project rule, so that the CLI
# starts fast.

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_output
from .streams import FlightStreams

__all__ = ["CSV_COLUMNS", "TRUTH_COLUMNS", "write_csv"]

logger = logging.getLogger(__name__)

#: Columns always written, in order.
CSV_COLUMNS: tuple[str, ...] = (
    "timestamp_ns",
    "baro_pressure_pa",
    "gps_alt_m",
    "gps_var_m2",
    "lat_deg",
    "lon_deg",
    "gps_fix",
)
#: Columns written when the streams carry truth.
TRUTH_COLUMNS: tuple[str, ...] = ("h_true_m", "a_true", "b_true_m")

I64 = NDArray[np.int64]


def _occurrence(t_ns: I64) -> I64:
    """For each stamp, how many earlier elements of the stream have the same stamp."""
    n = t_ns.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(t_ns, kind="stable")
    sorted_t = t_ns[order]
    pos = np.arange(n, dtype=np.int64)
    run_start = np.zeros(n, dtype=bool)
    run_start[0] = True
    run_start[1:] = sorted_t[1:] != sorted_t[:-1]
    first_of_run = np.maximum.accumulate(np.where(run_start, pos, 0))
    occ = np.empty(n, dtype=np.int64)
    occ[order] = pos - first_of_run
    return occ


def _row_index(time_arrays: list[I64]) -> tuple[I64, list[I64]]:
    """Merge streams into rows: one row per (stamp, occurrence) pair, ascending.

    Args:
        time_arrays: Each stream's stamps (ns), any order.

    Returns:
        The row stamps, and for each stream the row of each of its elements.
    """
    sizes = [a.shape[0] for a in time_arrays]
    t_all = np.concatenate(time_arrays) if time_arrays else np.zeros(0, dtype=np.int64)
    k_all = np.concatenate([_occurrence(a) for a in time_arrays])
    total = t_all.shape[0]
    if total == 0:
        return np.zeros(0, dtype=np.int64), [np.zeros(0, dtype=np.int64) for _ in sizes]
    order = np.lexsort((k_all, t_all))
    t_sorted = t_all[order]
    k_sorted = k_all[order]
    new_row = np.ones(total, dtype=bool)
    new_row[1:] = (t_sorted[1:] != t_sorted[:-1]) | (k_sorted[1:] != k_sorted[:-1])
    row_sorted = np.cumsum(new_row) - 1
    row_of = np.empty(total, dtype=np.int64)
    row_of[order] = row_sorted
    row_t = t_sorted[new_row]
    splits = np.cumsum(sizes)[:-1]
    return row_t, list(np.split(row_of, splits))


def _float_column(n_rows: int, rows: I64, values: NDArray[np.float64]) -> Any:
    """An Arrow float64 column: the values at their rows, null elsewhere and for NaN."""
    import pyarrow as pa

    out = np.full(n_rows, np.nan, dtype=np.float64)
    out[rows] = values
    return pa.array(out, type=pa.float64(), from_pandas=True)


def write_csv(path: Path, streams: FlightStreams, *, force: bool = False) -> None:
    """Write the streams as a CSV file, one row per distinct time stamp.

    Args:
        path: Output file.
        streams: Baro, GPS and (optional) truth arrays; times int64 ns, values SI.
        force: Replace an existing output.

    Raises:
        OutputError: The output exists (without ``force``) or cannot be written.
        ValueError: The streams' arrays have inconsistent lengths (a programming error).
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    baro_t = np.asarray(streams.baro_t_ns, dtype=np.int64)
    gps_t = np.asarray(streams.gps_t_ns, dtype=np.int64)
    _check_lengths("baro", baro_t, [streams.baro_pressure_pa])
    _check_lengths(
        "gps",
        gps_t,
        [
            streams.gps_alt_m,
            streams.gps_var_m2,
            streams.gps_lat_deg,
            streams.gps_lon_deg,
            streams.gps_fix_ok,
        ],
    )
    times = [baro_t, gps_t]
    truth: list[NDArray[np.float64]] = []
    if streams.truth_t_ns is not None:
        truth_t = np.asarray(streams.truth_t_ns, dtype=np.int64)
        for name, arr in (
            ("h_true_m", streams.h_true_m),
            ("a_true", streams.a_true),
            ("b_true_m", streams.b_true_m),
        ):
            if arr is None:
                raise ValueError(f"truth_t_ns is set but {name} is None")
            truth.append(np.asarray(arr, dtype=np.float64))
        _check_lengths("truth", truth_t, list(truth))
        times.append(truth_t)
    row_t, rows = _row_index(times)
    n_rows = row_t.shape[0]
    baro_rows, gps_rows = rows[0], rows[1]

    columns: dict[str, Any] = {"timestamp_ns": pa.array(row_t, type=pa.int64())}
    columns["baro_pressure_pa"] = _float_column(
        n_rows, baro_rows, np.asarray(streams.baro_pressure_pa, dtype=np.float64)
    )
    for name, arr in (
        ("gps_alt_m", streams.gps_alt_m),
        ("gps_var_m2", streams.gps_var_m2),
        ("lat_deg", streams.gps_lat_deg),
        ("lon_deg", streams.gps_lon_deg),
    ):
        columns[name] = _float_column(n_rows, gps_rows, np.asarray(arr, dtype=np.float64))
    fix = np.zeros(n_rows, dtype=np.int8)
    has_gps = np.zeros(n_rows, dtype=bool)
    fix[gps_rows] = np.asarray(streams.gps_fix_ok, dtype=bool).astype(np.int8)
    has_gps[gps_rows] = True
    columns["gps_fix"] = pa.array(fix, type=pa.int8(), mask=~has_gps)
    if truth:
        for name, arr in zip(TRUTH_COLUMNS, truth, strict=True):
            columns[name] = _float_column(n_rows, rows[2], arr)
    table = pa.table(columns)
    header = (",".join(columns) + "\n").encode("ascii")
    options = pacsv.WriteOptions(
        include_header=False, quoting_style="none", batch_size=max(1024, min(n_rows, 65536))
    )
    with atomic_output(path, force=force) as tmp, pa.OSFile(str(tmp), "wb") as sink:
        sink.write(header)
        pacsv.write_csv(table, sink, write_options=options)
    logger.info("wrote %s: %d rows, %d columns", path, n_rows, len(columns))


def _check_lengths(stream: str, t_ns: I64, arrays: list[Any]) -> None:
    n = t_ns.shape[0]
    for arr in arrays:
        if np.shape(arr) != (n,):
            raise ValueError(
                f"{stream} arrays must all have the length of its stamps ({n}), "
                f"got shape {np.shape(arr)}"
            )
