"""A long output read for drawing (report/stream.py) says and draws what a full read does.

The output is written in many row groups and the sampling threshold is lowered, so a short
flight takes the streaming path; every printed figure is compared with the report data of
the whole table, and every drawn series' pixel columns with the full read's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from zsb_replay.output.parquet import METADATA_KEY
from zsb_replay.pipeline import run as run_pipeline
from zsb_replay.report import build_report, load_report_data, report_data, story, stream
from zsb_replay.report.decimate import envelope, minmax, node_heatmap
from zsb_replay.report.stream import drawn_series
from zsb_replay.report.tables import summary_tables
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight

SAMPLE_ROWS = 3000  # the streaming path for outputs above this (48,000 rows here)


@pytest.fixture(scope="module")
def long_output(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20-minute 40 Hz flight with two outages and two segments, in 1,000-row groups."""
    d = tmp_path_factory.mktemp("stream")
    params = SimulationParams(
        duration_s=1200.0,
        baro_rate_hz=40.0,
        gps_rate_hz=2.0,
        outages=((300.0, 360.0), (800.0, 830.0)),
    )
    log = d / "flight.mcap"
    write_flight(log, simulate_flight(params, seed=3).streams, "mcap")
    out = d / "flight.parquet"
    run_pipeline(log, out, smooth=True, compare=("kf2",))
    table = pq.read_table(out)
    meta = table.schema.metadata
    n = table.num_rows
    segment = np.where(np.arange(n) >= n // 2, 1, 0).astype(np.int32)  # a second segment
    table = table.set_column(table.column_names.index("segment"), "segment", pa.array(segment))
    many = d / "many_groups.parquet"
    pq.write_table(table.replace_schema_metadata(meta), many, row_group_size=1000)
    return many


@pytest.fixture
def both(long_output: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[object, object]:
    """(full read, streamed read) of the long output, with a lowered threshold."""
    monkeypatch.setattr(stream, "SAMPLE_ROWS", SAMPLE_ROWS)
    monkeypatch.setattr(story, "ROBUST_SAMPLES", SAMPLE_ROWS)
    table = pq.read_table(long_output)
    meta = json.loads(table.schema.metadata[METADATA_KEY])
    full = report_data(table, meta, long_output)
    part = load_report_data(long_output)
    return full, part


def test_the_long_output_is_read_in_part(both, long_output: Path) -> None:
    full, part = both
    assert pq.ParquetFile(long_output).num_row_groups > 40
    assert part.file_rows == full.t_s.shape[0] == 48_000
    assert 2 * 1500 < part.t_s.shape[0] < full.t_s.shape[0] / 2
    assert part.sample_rows is not None and int(part.sample_rows.sum()) == 48_000 // 16


def test_the_printed_figures_are_those_of_every_row(both) -> None:
    full, part = both
    a, b = full.summary.to_dict(), part.summary.to_dict()
    assert a["outage_count"] == 2 and a["segments"] == 2 and a["rms_vs_truth_m"]
    assert a.keys() == b.keys()
    for key, value in a.items():
        if key == "rms_vs_truth_m":  # summed row group by row group
            assert b[key] == pytest.approx(value, rel=1e-12)
        else:
            assert b[key] == value, key
    assert story.phase_rows(part) == story.phase_rows(full)
    assert story.gap_rows(part) == story.gap_rows(full)
    assert story.verdict(part) == story.verdict(full)
    assert story.flat_panels(part) == story.flat_panels(full)
    assert story.transient_end_s(part) == story.transient_end_s(full)
    ta, tb = summary_tables(full), summary_tables(part)
    assert tb.rows == ta.rows


def test_every_drawn_series_has_the_full_reads_pixel_columns(both) -> None:
    full, part = both
    series_full, series_part = drawn_series(full.columns), drawn_series(part.columns)
    assert len(series_full) == len(series_part) > 30
    tf, tp = full.t(full.t_s), part.t(part.t_s)
    for yf, yp in zip(series_full, series_part, strict=True):
        np.testing.assert_array_equal(minmax(tp, yp), minmax(tf, yf))
        np.testing.assert_array_equal(envelope(tp, yp, yp), envelope(tf, yf, yf))
    settled_f = full.t_s >= story.transient_end_s(full)
    settled_p = part.t_s >= story.transient_end_s(part)
    for name in ("h_zsb_m", "a_zsb", "b_smooth_m"):
        assert story.robust_lim([part.col(name)], settled_p, sample=part.sample_rows) == (
            story.robust_lim([full.col(name)], settled_f)
        )
    for got, want in zip(node_heatmap(part), node_heatmap(full), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_a_long_output_reports_in_both_forms(both, long_output: Path, tmp_path: Path) -> None:
    for suffix in ("html", "pdf"):
        out = tmp_path / f"report.{suffix}"
        build_report(long_output, out)
        assert out.stat().st_size > 10_000
