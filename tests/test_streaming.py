"""Memory bounded by the fixes: per-row estimates are computed one row group at a time.

A replay keeps only per-fix estimates; :meth:`ReplayResult.rows_between` computes the rows of
any slice, and the Parquet writer asks for one row group at a time. These tests hold the
slices to the per-row functions run over the whole flight at once (what the pipeline did
before), check that writing never builds every row's estimates, and that the MCAP walker
releases the mapped pages it has read.
"""

from __future__ import annotations

import dataclasses
import mmap
import os
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import T0_NS, make_streams

from zsb_replay.config import load_config
from zsb_replay.filter import RowEstimates, compensate, smooth_rows
from zsb_replay.output import parquet
from zsb_replay.pipeline import ReplayResult, replay, run
from zsb_replay.readers._roslog import RELEASE_STEP, release_pages
from zsb_replay.writers import write_flight
from zsb_replay.writers.csv import write_csv

FIELDS = ("a", "a_var", "b_m", "b_var_m2", "h_m", "h_std_m", "fix_index", "cov_ab_m")
SLICES = [(0, 1), (0, 900), (127, 389), (500, 900), (899, 900), (300, 300)]


@pytest.fixture(scope="module")
def flight_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stream") / "flight.mcap"
    write_flight(path, make_streams(900, 180, seed=4), "mcap")
    return path


@pytest.fixture(scope="module")
def result(flight_mcap: Path) -> ReplayResult:
    return replay(flight_mcap, load_config(None, {"measurement.nis_gate": 1.0}), smooth=True)


def _whole_flight(result: ReplayResult) -> tuple[RowEstimates, RowEstimates]:
    """The ZSB's and the smoother's rows computed over the whole flight in one call."""
    f, p = result.flight, result.params
    grid = (f.fix_t_s, f.fix_row, f.fix_dt_s, f.fix_dl_m, f.t_s, f.filter_baro_m)
    assert result.smoother is not None
    return compensate(p, result.zsb, *grid), smooth_rows(p, result.smoother, *grid)


def _assert_rows_equal(got: RowEstimates, want: RowEstimates, sl: slice) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name)[sl], err_msg=name)


@pytest.mark.parametrize(("start", "stop"), SLICES)
def test_a_slice_of_rows_is_the_whole_flight_sliced(
    result: ReplayResult, start: int, stop: int
) -> None:
    zsb_ref, smooth_ref = _whole_flight(result)
    rows, others = result.rows_between(start, stop)
    assert list(others) == ["smooth"]
    _assert_rows_equal(rows, zsb_ref, slice(start, stop))
    _assert_rows_equal(others["smooth"], smooth_ref, slice(start, stop))
    np.testing.assert_array_equal(result.row_fix_between(start, stop), result.row_fix[start:stop])


def test_writing_never_holds_every_rows_estimates(
    flight_mcap: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(parquet, "ROW_GROUP_ROWS", 128)
    out = tmp_path / "out.parquet"
    res = run(flight_mcap, out, smooth=True)
    # The whole-flight rows are a cached property: the writer must not have asked for them.
    assert "_all_rows" not in res.__dict__
    zsb_ref, _ = _whole_flight(res)
    table = pq.read_table(out)
    assert pq.ParquetFile(out).num_row_groups == 8
    np.testing.assert_array_equal(table["h_zsb_m"].to_numpy(), zsb_ref.h_m)
    np.testing.assert_array_equal(table["h_std_zsb_m"].to_numpy(), zsb_ref.h_std_m)
    np.testing.assert_array_equal(table["t_s"].to_numpy(), res.flight.t_s)


def test_slices_across_segments_and_a_segment_without_fix(tmp_path: Path) -> None:
    first = make_streams(seed=1, no_fix_every=0, log_delay_ns=None, truth=False)
    later = make_streams(seed=3, t0_ns=T0_NS + 2 * 3600 * 10**9, log_delay_ns=None, truth=False)
    third = make_streams(seed=5, t0_ns=T0_NS + 4 * 3600 * 10**9, log_delay_ns=None, truth=False)
    streams = {}
    for f in dataclasses.fields(first):
        x, y, z = (getattr(s, f.name) for s in (first, later, third))
        streams[f.name] = np.concatenate([x, y, z]) if isinstance(x, np.ndarray) else x
    # The middle flight has baro samples only: its segment has no fix.
    keep = (streams["gps_t_ns"] < later.baro_t_ns[0]) | (streams["gps_t_ns"] > later.baro_t_ns[-1])
    for name, values in list(streams.items()):
        if name.startswith("gps_") and isinstance(values, np.ndarray):
            streams[name] = values[keep]
    path = tmp_path / "three.csv"
    write_csv(path, dataclasses.replace(first, **streams))
    res = replay(path, smooth=True)
    assert res.flight.n_segments == 3
    (r0, f0), (r1, _), (r2, f2) = res.flight.segment_bounds()
    whole, others = res.rows_between(0, res.flight.n_rows)
    assert np.all(np.isnan(whole.h_m[r1])) and np.all(whole.fix_index[r1] == -1)
    assert np.all(np.isfinite(whole.h_m[r2.start + 5 :]))
    # Fix numbers are the whole flight's: the third segment's rows use its own fixes.
    used = whole.fix_index[r2][whole.fix_index[r2] >= 0]
    assert used.min() >= f2.start and used.max() < f2.stop
    for start, stop in ((r0.stop - 7, r2.start + 9), (r1.start, r1.stop), (r1.stop - 1, r2.stop)):
        rows, part = res.rows_between(start, stop)
        _assert_rows_equal(rows, whole, slice(start, stop))
        _assert_rows_equal(part["smooth"], others["smooth"], slice(start, stop))
    assert f0.start == 0


def test_release_pages_drops_whole_pages_of_a_walked_range(tmp_path: Path) -> None:
    path = tmp_path / "blob.bin"
    size = RELEASE_STEP * 2 + 12345
    payload = np.random.default_rng(7).integers(0, 256, size, dtype=np.uint8).tobytes()
    path.write_bytes(payload)
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        assert release_pages(buf, 0, RELEASE_STEP // 2) == 0  # too little to release yet
        end = release_pages(buf, 100, size)
        page = mmap.PAGESIZE
        assert end == (size // page) * page and end > RELEASE_STEP
        assert buf[:] == payload  # the released pages read back from the file


def test_decoding_in_slices_reads_the_same_log(
    flight_mcap: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zsb_replay.readers import _rosmsg, read_log

    whole = read_log(flight_mcap)
    monkeypatch.setattr(_rosmsg, "DECODE_SLICE", 7)  # 900 baro messages: 129 slices
    sliced = read_log(flight_mcap)
    for series in ("baro", "gps"):
        a, b = getattr(whole, series), getattr(sliced, series)
        arrays = [
            f.name for f in dataclasses.fields(a) if isinstance(getattr(a, f.name), np.ndarray)
        ]
        assert "t_ns" in arrays
        for name in arrays:
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    assert sliced.source.warnings == whole.source.warnings


def test_the_written_table_is_the_whole_table(
    flight_mcap: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Row groups of 128 rows give the table built over every row at once, column by column."""
    monkeypatch.setattr(parquet, "ROW_GROUP_ROWS", 128)
    out = tmp_path / "groups.parquet"
    res = run(flight_mcap, out, smooth=True, compare=("kf2", "imm"))
    assert pq.ParquetFile(out).num_row_groups == 8
    written = pq.read_table(out)
    whole = parquet.build_table(res)
    assert written.schema.names == whole.schema.names
    for name in whole.schema.names:
        assert written[name].equals(whole[name]), name
    # The columns the rows take from the fixes, against references built row by row here.
    f, zsb = res.flight, res.zsb
    gps = np.full(f.n_rows, np.nan)
    var = np.full(f.n_rows, np.nan)
    shown = np.full(f.n_rows, -1)
    for k in range(f.n_fixes):  # a row shows the last fix attached to it
        gps[f.fix_row[k]], var[f.fix_row[k]], shown[f.fix_row[k]] = (
            f.fix_gps_alt_m[k],
            f.fix_var_m2[k],
            k,
        )
    np.testing.assert_array_equal(written["gps_alt_m"].to_numpy(zero_copy_only=False), gps)
    np.testing.assert_array_equal(written["gps_var_m2"].to_numpy(zero_copy_only=False), var)
    alpha = written["alpha"].to_pylist()
    assert sum(a is not None for a in alpha) > 100
    for row, k in enumerate(shown):
        usable = k >= 0 and not np.isnan(zsb.alpha[k, 0])
        want = zsb.alpha[k].astype(np.float32).tolist() if usable else None
        assert alpha[row] == want, row


def test_the_result_drops_the_state_covariance_once_smoothed(result: ReplayResult) -> None:
    # The smoother ran on it (its output is there); nothing after it reads the (n, 3, 3).
    assert result.smoother is not None and result.smoother.state_cov.shape[1:] == (3, 3)
    assert result.zsb.state_cov is None
    assert result.zsb.node_a is not None and result.zsb.node_a.shape[0] == result.flight.n_fixes


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc settings")
@pytest.mark.parametrize(("before", "after"), [(None, "system"), ("mimalloc", "mimalloc")])
def test_the_console_command_puts_pyarrow_on_malloc(
    monkeypatch: pytest.MonkeyPatch, before: str | None, after: str
) -> None:
    import ctypes

    from zsb_replay import cli

    calls: list[tuple[int, int]] = []

    class FakeLibc:
        def mallopt(self, option: int, value: int) -> int:
            calls.append((option, value))
            return 1

    monkeypatch.setattr(ctypes, "CDLL", lambda name: FakeLibc())
    if before is None:
        monkeypatch.delenv("ARROW_DEFAULT_MEMORY_POOL", raising=False)
    else:
        monkeypatch.setenv("ARROW_DEFAULT_MEMORY_POOL", before)
    cli._return_freed_memory()
    assert os.environ["ARROW_DEFAULT_MEMORY_POOL"] == after  # a user's choice is kept
    assert len(calls) == 2
