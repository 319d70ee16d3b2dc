"""Logger gaps split a log into segments; the filter restarts in each (align, pipeline)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import T0_NS, make_streams

from zsb_replay.config import Config
from zsb_replay.errors import ConfigError
from zsb_replay.output.parquet import read_output
from zsb_replay.pipeline import replay, run
from zsb_replay.segments import blank_like, concat_parts, take_fixes
from zsb_replay.summary import find_outages, find_segment_outages, summarize
from zsb_replay.writers.csv import write_csv
from zsb_replay.writers.streams import FlightStreams

GAP_NS = 2 * 3600 * 10**9  # two hours between the flights


def _joined(a: FlightStreams, b: FlightStreams) -> FlightStreams:
    """Two flights' streams as one log (b after a)."""
    fields = {}
    for f in dataclasses.fields(FlightStreams):
        x, y = getattr(a, f.name), getattr(b, f.name)
        fields[f.name] = np.concatenate([x, y]) if isinstance(x, np.ndarray) else x
    return FlightStreams(**fields)


@pytest.fixture
def two_flights(tmp_path: Path) -> tuple[Path, Path]:
    first = make_streams(seed=1, no_fix_every=0, log_delay_ns=None)
    second = make_streams(seed=2, t0_ns=T0_NS + GAP_NS, no_fix_every=0, log_delay_ns=None)
    both = tmp_path / "both.csv"
    alone = tmp_path / "second.csv"
    write_csv(both, _joined(first, second))
    write_csv(alone, second)
    return both, alone


def test_a_logger_gap_splits_and_the_filter_restarts(two_flights: tuple[Path, Path]) -> None:
    both, alone = two_flights
    res = replay(both)
    f = res.flight
    assert f.n_segments == 2
    assert f.counts["segments"] == 2
    (gap,) = f.counts["logger_gaps"]
    assert gap[1] - gap[0] == pytest.approx(GAP_NS / 1e9 - 299 * 0.02, abs=1e-6)
    start = int(np.searchsorted(f.t_ns, T0_NS + GAP_NS))
    assert np.all(f.segments[:start] == 0) and np.all(f.segments[start:] == 1)
    first_fix_2 = int(np.searchsorted(f.fix_t_ns, T0_NS + GAP_NS))
    assert f.fix_dt_s[first_fix_2] == 0.0 and f.fix_dl_m[first_fix_2] == 0.0
    assert any("split the log into 2 segments" in w for w in res.warnings)
    # The second segment's estimates are those of its flight replayed alone (to the
    # rounding of the baro interpolated at the fixes on the longer time axis).
    ref = replay(alone)
    for name in ("a", "b_m", "h_m", "h_std_m"):
        got = getattr(res.rows, name)[start:]
        want = getattr(ref.rows, name)
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9, equal_nan=True), name
    assert np.allclose(res.zsb.b_m[first_fix_2:], ref.zsb.b_m, rtol=1e-9, atol=1e-9)
    want_index = np.where(ref.rows.fix_index >= 0, ref.rows.fix_index + first_fix_2, -1)
    assert np.array_equal(res.rows.fix_index[start:], want_index)
    # With a longer max_gap_s the two flights are one segment (the second one differs).
    one = replay(both, Config().with_overrides({"alignment.max_gap_s": 3 * 3600.0}))
    assert one.flight.n_segments == 1
    assert not np.array_equal(one.rows.b_m[start:], ref.rows.b_m, equal_nan=True)


def test_segment_column_summary_and_report_table(two_flights, tmp_path) -> None:
    both, _ = two_flights
    out = tmp_path / "both.parquet"
    run(both, out, smooth=True, compare=("kf2",))
    table, meta = read_output(out)
    assert table.schema.field("segment").type == pa.int32()
    seg = table.column("segment").to_numpy()
    assert seg[0] == 0 and seg[-1] == 1 and np.all(np.diff(seg) >= 0)
    s = summarize(table, meta)
    assert s.segments == 2
    assert len(s.logger_gaps) == 1
    assert s.logger_gaps[0].duration_s > 7000
    assert all(o.duration_s < 7000 for o in s.outages)  # the gap is not a GPS outage
    d = s.to_dict()
    assert d["logger_gap_count"] == 1 and d["longest_logger_gap_s"] > 7000
    from zsb_replay.report import load_report_data
    from zsb_replay.report.tables import summary_tables

    tables = summary_tables(load_report_data(out))
    assert "Segments (logger gaps)" in str(tables)


def test_a_segment_without_a_fix_has_blank_rows(tmp_path: Path) -> None:
    first = make_streams(seed=1, no_fix_every=0, log_delay_ns=None, truth=False)
    later = make_streams(seed=3, t0_ns=T0_NS + GAP_NS, log_delay_ns=None, truth=False)
    both = dataclasses.replace(  # the second part has baro samples only
        first,
        baro_t_ns=np.concatenate([first.baro_t_ns, later.baro_t_ns]),
        baro_pressure_pa=np.concatenate([first.baro_pressure_pa, later.baro_pressure_pa]),
    )
    path = tmp_path / "f.csv"
    write_csv(path, both)
    res = replay(path, smooth=True)
    start = int(np.searchsorted(res.flight.t_ns, T0_NS + GAP_NS))
    assert res.flight.n_segments == 2
    assert np.all(np.isfinite(res.rows.h_m[1:start]))
    assert np.all(np.isnan(res.rows.h_m[start:]))
    assert np.all(np.isnan(res.estimators["smooth"].h_m[start:]))
    assert np.all(res.rows.fix_index[start:] == -1)
    assert any("1 segment(s) have no fix" in w for w in res.warnings)


def test_max_gap_must_be_positive() -> None:
    with pytest.raises(ConfigError, match=r"\[alignment.max_gap_s\] must be positive"):
        Config().with_overrides({"alignment.max_gap_s": 0.0})


def test_segment_outages_match_find_outages_on_one_segment() -> None:
    t = np.arange(100.0)
    at_fix = np.ones(100, dtype=bool)
    at_fix[40:60] = False
    outages, gaps = find_segment_outages(t, at_fix, np.zeros(100, dtype=np.int32))
    assert gaps == []
    assert outages == find_outages(t[at_fix], 99.0)
    seg = (t >= 70).astype(np.int32)
    t2 = np.where(t >= 70, t + 5000, t)
    outages, gaps = find_segment_outages(t2, at_fix, seg)
    assert [(g.start_s, g.end_s) for g in gaps] == [(69.0, 5070.0)]
    assert [(o.start_s, o.end_s) for o in outages] == [(39.0, 60.0)]


@dataclasses.dataclass
class _Inner:
    x: np.ndarray


@dataclasses.dataclass
class _Part:
    a: np.ndarray
    alpha: np.ndarray
    fix_index: np.ndarray
    grid: np.ndarray
    inner: _Inner
    warnings: tuple[str, ...]
    gated: np.ndarray | None = None
    name: str = "p"


def test_concat_parts_is_generic_over_the_fields() -> None:
    grid = np.array([0.0, 1.0, 2.0, 3.0, 4.0])  # not per entry: kept as it is
    p1 = _Part(
        np.array([1.0, 2.0]),
        np.ones((2, 3)),
        np.array([-1, 1]),
        grid,
        _Inner(np.array([5.0, 6.0])),
        ("w1", "w2"),
        None,
    )
    p2 = _Part(
        np.array([3.0]),
        np.zeros((1, 3)),
        np.array([0]),
        grid,
        _Inner(np.array([7.0])),
        ("w2", "w3"),
        np.array([True]),
    )
    j = concat_parts([p1, p2], [2, 1], [0, 2])
    assert j.a.tolist() == [1.0, 2.0, 3.0]
    assert j.alpha.shape == (3, 3)
    assert j.fix_index.tolist() == [-1, 1, 2]  # shifted to the whole flight, -1 kept
    assert j.grid is grid
    assert j.inner.x.tolist() == [5.0, 6.0, 7.0]
    assert j.warnings == ("w1", "w2", "w3")
    assert j.gated is not None and j.gated.tolist() == [False, False, True]
    b = blank_like(p1, 2, 4)
    assert b.a.shape == (4,) and np.all(np.isnan(b.a))
    assert b.fix_index.tolist() == [-1, -1, -1, -1]
    assert b.alpha.shape == (4, 3) and b.warnings == ()


def test_take_fixes_slices_the_per_fix_arrays_as_views() -> None:
    grid = np.arange(5.0)  # not per fix: kept
    part = _Part(
        np.arange(4.0),
        np.arange(12.0).reshape(4, 3),
        np.array([-1, 0, 1, 2]),
        grid,
        _Inner(np.arange(10.0, 14.0)),
        ("w",),
        np.array([False, True, False, True]),
        name="q",
    )
    t = take_fixes(part, 4, slice(1, 3))
    assert t.a.tolist() == [1.0, 2.0] and np.shares_memory(t.a, part.a)
    assert t.alpha.tolist() == [[3.0, 4.0, 5.0], [6.0, 7.0, 8.0]]
    assert t.fix_index.tolist() == [0, 1]
    assert t.inner.x.tolist() == [11.0, 12.0]
    assert t.gated is not None and t.gated.tolist() == [True, False]
    assert t.grid is grid and t.warnings == ("w",) and t.name == "q"


def test_old_outputs_without_segment_still_read(tmp_path: Path, two_flights) -> None:
    both, _ = two_flights
    out = tmp_path / "o.parquet"
    run(both, out)
    table = pq.read_table(out)
    old = tmp_path / "old.parquet"
    pq.write_table(table.drop(["segment"]), old)
    t, meta = read_output(old)
    assert summarize(t, meta).segments == 1


def test_cli_says_how_many_segments(two_flights, tmp_path) -> None:
    from click.testing import CliRunner

    from zsb_replay.cli import main

    both, alone = two_flights
    res = CliRunner().invoke(main, ["run", str(both), "-o", str(tmp_path / "b.parquet")])
    assert res.exit_code == 0, res.output
    assert "2 segments (logger gaps)" in res.output
    res = CliRunner().invoke(main, ["run", str(alone), "-o", str(tmp_path / "a.parquet")])
    assert "segments" not in res.output
