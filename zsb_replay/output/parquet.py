"""The Parquet output: the contract of :data:`zsb_replay.schema.OUTPUT_COLUMNS`.

One row per baro sample, ascending time; the contract columns first, in order, then the
auxiliary columns the log carried (truth, autopilot estimates). File metadata key
``zsb_replay`` holds a JSON object (tool version, effective config, hypothesis grid,
source, counts, warnings). Float columns are written with zstd, no dictionary and
byte-stream-split encoding (several times faster than pyarrow's defaults for float data,
and smaller). Readable directly by pandas, polars and DuckDB.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrow import f64_array as _f64
from .._arrow import from_numpy
from .._arrow import validity_bitmap as _validity
from ..atomic import atomic_output
from ..errors import LogError
from ..schema import AUX_COLUMNS, ESTIMATOR_COLUMNS, F64, OUTPUT_COLUMNS

if TYPE_CHECKING:
    from collections.abc import Sequence

    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..result import ReplayResult

__all__ = [
    "METADATA_KEY",
    "ROW_GROUP_ROWS",
    "build_table",
    "open_output",
    "read_output",
    "write_parquet",
]

#: The Parquet schema metadata key holding the run's JSON metadata.
METADATA_KEY = b"zsb_replay"

#: Rows per Parquet row group (2^15: about 11 minutes at 50 Hz, 55 minutes at 10 Hz). The
#: table is built and written one row group at a time, so this bounds the output's memory
#: (a group's table, the per-row estimates it is built from and the writer's buffers).
ROW_GROUP_ROWS = 1 << 15


def _per_row(values: F64, row_fix: np.ndarray[Any, Any]) -> F64:
    """Per-fix values shown on the row each fix is attached to (NaN elsewhere)."""
    padded = np.empty(values.shape[0] + 1, dtype=np.float64)
    padded[:-1] = values
    padded[-1] = np.nan
    out: F64 = padded[row_fix]  # row_fix == -1 picks the NaN pad
    return out


def _alpha_column(
    result: ReplayResult, row_fix: np.ndarray[Any, Any], *, nodes: bool = False
) -> pa.Array:
    """The ``alpha`` (or, with ``nodes``, ``alpha_a``) column of the rows ``row_fix`` stands for.

    A float32 list of m per row; null for a row without a fix, or whose fix was gated.
    ``alpha_a`` holds each node's a (the paper form's fixed grid at every fix).
    """
    import pyarrow as pa

    zsb = result.zsb
    n = int(row_fix.shape[0])
    m = int(result.params.a_grid.shape[0])
    # The fixes these rows show (a contiguous range): one float32 row each, plus a zero
    # row for the rows without one (row_fix == -1).
    shown = row_fix[row_fix >= 0]
    lo = int(shown.min()) if shown.size else 0
    k = int(shown.max()) + 1 - lo if shown.size else 0
    per_fix = np.zeros((k + 1, m), dtype=np.float32)
    per_fix[:k] = zsb.alpha[lo : lo + k]
    usable = np.zeros(k + 1, dtype=bool)
    usable[:k] = ~np.isnan(per_fix[:k, 0]) if m else True  # gated fixes: no alpha
    if nodes:
        per_fix[:k] = result.params.a_grid if zsb.node_a is None else zsb.node_a[lo : lo + k]
    per_fix[~usable] = 0.0
    local = np.where(row_fix >= 0, row_fix - lo, k)
    values = per_fix[local].reshape(-1)
    valid = usable[local]
    items = from_numpy(values, pa.float32())
    null_count = n - int(np.count_nonzero(valid))
    return pa.Array.from_buffers(
        pa.list_(pa.float32(), m), n, [_validity(valid)], null_count, children=[items]
    )


def build_table(
    result: ReplayResult,
    start: int = 0,
    stop: int | None = None,
    *,
    row_fix: np.ndarray[Any, Any] | None = None,
    meta: bytes | None = None,
) -> pa.Table:
    """The output table of one replay (or of its rows ``start:stop``), with its metadata.

    Args:
        result: A replay result.
        start: First row.
        stop: End row (exclusive); None for all.
        row_fix: ``result.row_fix`` if already computed (else the slice's is computed).
        meta: The encoded metadata JSON if already computed.

    Returns:
        A pyarrow Table whose schema carries the ``zsb_replay`` metadata.
    """
    import pyarrow as pa

    flight, zsb = result.flight, result.zsb
    sl = slice(start, flight.n_rows if stop is None else stop)
    begin, end = (int(i) for i in sl.indices(flight.n_rows)[:2])
    row_fix = result.row_fix_between(begin, end) if row_fix is None else row_fix[sl]
    n = int(row_fix.shape[0])
    rows, est = result.rows_between(begin, end)

    pressure = (
        flight.baro_pressure_pa[sl] if flight.baro_pressure_pa is not None else np.full(n, np.nan)
    )
    gps_alt, gps_var = flight.row_gps_between(begin, end)
    t_ns = np.ascontiguousarray(flight.t_ns[sl], dtype=np.int64)
    timestamp = from_numpy(t_ns, pa.timestamp("ns", tz="UTC"))
    columns: dict[str, pa.Array] = {
        "timestamp": timestamp,
        "t_s": _f64((t_ns - flight.t0_ns).astype(np.float64) * 1e-9, nullable=False),
        "baro_alt_m": _f64(flight.baro_alt_m[sl], nullable=False),
        "baro_pressure_pa": _f64(pressure, nullable=True),
        "gps_alt_m": _f64(gps_alt, nullable=True),
        "gps_var_m2": _f64(gps_var, nullable=True),
        "a_zsb": _f64(rows.a, nullable=True),
        "a_var_zsb": _f64(rows.a_var, nullable=True),
        "b_zsb_m": _f64(rows.b_m, nullable=True),
        "b_var_zsb_m2": _f64(rows.b_var_m2, nullable=True),
        "cov_ab_zsb_m": _f64(
            np.full(n, np.nan) if rows.cov_ab_m is None else rows.cov_ab_m, nullable=True
        ),
        "h_zsb_m": _f64(rows.h_m, nullable=True),
        "h_std_zsb_m": _f64(rows.h_std_m, nullable=True),
        "innovation_m": _f64(_per_row(zsb.innovation_m, row_fix), nullable=True),
        "innovation_var_m2": _f64(_per_row(zsb.innovation_var_m2, row_fix), nullable=True),
        "nis": _f64(_per_row(zsb.nis, row_fix), nullable=True),
        "n_eff": _f64(_per_row(zsb.n_eff, row_fix), nullable=True),
        "alpha": _alpha_column(result, row_fix),
        "alpha_a": _alpha_column(result, row_fix, nodes=True),
        "segment": from_numpy(
            np.zeros(n, dtype=np.int32)
            if flight.row_segment is None
            else np.ascontiguousarray(flight.row_segment[sl], dtype=np.int32),
            pa.int32(),
        ),
    }
    assert list(columns) == [c.name for c in OUTPUT_COLUMNS]
    known = [c.name for c in (*AUX_COLUMNS, *ESTIMATOR_COLUMNS)]
    extra: dict[str, F64] = {name: values[sl] for name, values in flight.aux.items()}
    if flight.baro_correction_m is not None:
        extra["baro_correction_m"] = flight.baro_correction_m[sl]
    if "smooth" in est:
        sm = est["smooth"]
        extra.update(
            a_smooth=sm.a,
            a_var_smooth=sm.a_var,
            b_smooth_m=sm.b_m,
            b_var_smooth_m2=sm.b_var_m2,
            h_smooth_m=sm.h_m,
            h_std_smooth_m=sm.h_std_m,
        )
    if "kf2" in est:
        extra.update(a_kf2=est["kf2"].a, b_kf2_m=est["kf2"].b_m, h_kf2_m=est["kf2"].h_m)
    if "kf2_smooth" in est:
        extra["h_kf2_smooth_m"] = est["kf2_smooth"].h_m
    if "imm" in est:
        extra.update(a_imm=est["imm"].a, b_imm_m=est["imm"].b_m, h_imm_m=est["imm"].h_m)
    for name in sorted(extra, key=lambda x: (known.index(x) if x in known else len(known), x)):
        columns[name] = _f64(extra[name], nullable=True)
    if meta is None:
        meta = _metadata_json(result)
    table = pa.Table.from_arrays(list(columns.values()), names=list(columns))
    return table.replace_schema_metadata({METADATA_KEY: meta})


def _metadata_json(result: ReplayResult) -> bytes:
    """The ``zsb_replay`` metadata of a replay, encoded."""
    return json.dumps(result.metadata(), allow_nan=False, default=_json_default).encode()


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_parquet(result: ReplayResult, path: Path, *, force: bool = False) -> None:
    """Write a replay's table to Parquet, atomically (temp file, then rename).

    Args:
        result: The replay result.
        path: The output file.
        force: Replace an existing output.

    Raises:
        OutputError: The output exists (without ``force``) or cannot be written.
    """
    import pyarrow.parquet as pq

    n = result.flight.n_rows
    meta = _metadata_json(result)
    # One row group per ROW_GROUP_ROWS rows, each built just before it is written, its
    # per-row estimates computed from the per-fix ones just in time: the memory the output
    # needs stays that of one row group (a 10-hour flight at 50 Hz has 1.8 M rows; its
    # alpha column alone is 0.3 GB as one table).
    bounds = list(range(0, n, ROW_GROUP_ROWS)) or [0]
    first = build_table(result, 0, min(n, ROW_GROUP_ROWS), meta=meta)
    floats = [f.name for f in first.schema if str(f.type) in ("double", "float")]
    with (
        atomic_output(path, force=force, inputs=(Path(result.source.path),)) as tmp,
        pq.ParquetWriter(
            tmp,
            first.schema,
            compression="zstd",
            use_dictionary=False,
            use_byte_stream_split=floats,
            write_statistics=True,
        ) as writer,
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="zsb-replay-write") as pool,
    ):
        # Each group is encoded and compressed (pyarrow, without the GIL) in the pool's one
        # thread while the next is built here: at most two groups' tables are alive, and
        # the writer sees one call at a time, in order.
        pending = pool.submit(writer.write_table, first, row_group_size=ROW_GROUP_ROWS)
        del first
        for start in bounds[1:]:
            stop = min(n, start + ROW_GROUP_ROWS)
            part = build_table(result, start, stop, meta=meta)
            pending.result()  # the previous group is written (its error raised here)
            pending = pool.submit(writer.write_table, part, row_group_size=ROW_GROUP_ROWS)
            del part  # the pool holds it until written
        pending.result()


def read_output(
    path: Path, columns: Sequence[str] | None = None
) -> tuple[pa.Table, dict[str, Any]]:
    """Read a zsb-replay Parquet file and its metadata, checking it is one.

    Args:
        path: A file written by :func:`write_parquet`.
        columns: Read only these of its columns (those it has); None reads every one.

    Returns:
        The table and the decoded ``zsb_replay`` metadata.

    Raises:
        LogError: Missing file, not Parquet, not written by zsb-replay, or missing
            contract columns.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.exists():
        raise LogError(path, "no such file; give a Parquet file written by zsb-replay")
    try:
        schema = pq.read_schema(path, memory_map=True) if columns is not None else None
        if schema is not None:
            columns = [c for c in columns or () if c in schema.names]
        table = pq.read_table(path, memory_map=True, columns=columns)  # mapped: less copying
    except (pa.ArrowException, OSError) as exc:
        raise LogError(path, f"not a readable Parquet file ({exc})") from None
    return table, _output_meta(path, table.schema if schema is None else schema)


def open_output(path: Path) -> tuple[pq.ParquetFile, dict[str, Any]]:
    """Open a zsb-replay Parquet file to read it a row group at a time, checking it is one.

    Args:
        path: A file written by :func:`write_parquet`.

    Returns:
        The open file and the decoded ``zsb_replay`` metadata.

    Raises:
        LogError: As :func:`read_output`.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.exists():
        raise LogError(path, "no such file; give a Parquet file written by zsb-replay")
    try:
        pf = pq.ParquetFile(path)  # not mapped: the pages read would count in its RSS
    except (pa.ArrowException, OSError) as exc:
        raise LogError(path, f"not a readable Parquet file ({exc})") from None
    return pf, _output_meta(path, pf.schema_arrow)


def _output_meta(path: Path, schema: pa.Schema) -> dict[str, Any]:
    """The decoded metadata of an output's (whole) schema; its contract columns checked."""
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise LogError(
            path,
            "not a zsb-replay output (no 'zsb_replay' metadata); make one with "
            "zsb-replay LOG -o OUT.parquet",
        )
    try:
        meta: dict[str, Any] = json.loads(raw)
    except ValueError:
        raise LogError(path, "the 'zsb_replay' metadata is not valid JSON") from None
    # ``segment`` came later than the other columns: outputs without it are one segment.
    missing = [c.name for c in OUTPUT_COLUMNS if c.name not in schema.names and c.name != "segment"]
    if missing:
        raise LogError(
            path, f"not a complete zsb-replay output: missing column(s) {', '.join(missing)}"
        )
    return meta
