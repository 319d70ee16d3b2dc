"""End to end: the same flight through every container, the Parquet contract."""

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from zsb_replay import __version__
from zsb_replay.config import Config
from zsb_replay.errors import OutputError
from zsb_replay.output.parquet import METADATA_KEY, read_output
from zsb_replay.pipeline import replay, run
from zsb_replay.readers import ReadOptions
from zsb_replay.schema import OUTPUT_COLUMNS
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight

CONTAINERS = {
    "mcap": "flight.mcap",
    "mcap-ros1": "flight-ros1.mcap",
    "ros1": "flight.bag",
    "ros2": "flight_ros2",
    "ros2-mcap": "flight_ros2_mcap",
    "csv": "flight.csv",
}


@pytest.fixture(scope="module")
def flight():
    params = SimulationParams(
        duration_s=120.0, baro_rate_hz=10.0, gps_rate_hz=2.0, outages=((60.0, 80.0),)
    )
    return simulate_flight(params, seed=7)


@pytest.fixture(scope="module")
def logs(flight, tmp_path_factory):
    root = tmp_path_factory.mktemp("containers")
    paths = {}
    for fmt, name in CONTAINERS.items():
        path = root / name
        write_flight(path, flight.streams, fmt)
        paths[fmt] = path
    return paths


@pytest.fixture(scope="module")
def results(logs):
    return {fmt: replay(path) for fmt, path in logs.items()}


def test_every_container_gives_the_same_table_and_height(results):
    ref = results["mcap"]
    for fmt, res in results.items():
        assert res.source.format == fmt.split("-")[0], fmt
        assert np.array_equal(res.flight.t_ns, ref.flight.t_ns), fmt
        assert np.array_equal(res.flight.baro_alt_m, ref.flight.baro_alt_m), fmt
        assert np.array_equal(res.flight.fix_t_ns, ref.flight.fix_t_ns), fmt
        assert np.array_equal(res.flight.fix_var_m2, ref.flight.fix_var_m2), fmt
        assert np.array_equal(res.rows.h_m, ref.rows.h_m, equal_nan=True), fmt
        assert np.array_equal(res.flight.aux["h_true_m"], ref.flight.aux["h_true_m"]), fmt


def test_outage_fixes_are_counted_not_used(results, flight):
    res = results["mcap"]
    s = flight.streams
    assert res.counts()["fixes_rejected"]["no_fix"] == int(np.count_nonzero(~s.gps_fix_ok))
    fix_t_s = res.flight.fix_t_s
    assert not np.any((fix_t_s > 60.5) & (fix_t_s < 79.5))


def test_the_filter_beats_the_raw_baro(results):
    res = results["mcap"]
    truth = res.flight.aux["h_true_m"]
    ok = np.isfinite(res.rows.h_m) & np.isfinite(truth)
    rms_zsb = np.sqrt(np.mean((res.rows.h_m[ok] - truth[ok]) ** 2))
    rms_baro = np.sqrt(np.mean((res.flight.baro_alt_m[ok] - truth[ok]) ** 2))
    assert rms_zsb < 0.25 * rms_baro
    assert rms_zsb < 3.0


def test_parquet_contract(logs, tmp_path: Path):
    out = tmp_path / "out.parquet"
    result = run(logs["ros2"], out)
    table = pq.read_table(out)
    names = [c.name for c in OUTPUT_COLUMNS]
    assert table.column_names[: len(names)] == names
    assert table.column_names[len(names) :] == ["h_true_m", "a_true", "b_true_m"]
    schema = table.schema
    assert schema.field("timestamp").type == pa.timestamp("ns", tz="UTC")
    m = Config().hypotheses.count
    assert schema.field("alpha").type == pa.list_(pa.field("item", pa.float32()), m)
    for spec in OUTPUT_COLUMNS:
        if spec.dtype == "float64":
            assert schema.field(spec.name).type == pa.float64(), spec.name
        if not spec.nullable:
            assert table.column(spec.name).null_count == 0, spec.name
    assert table.num_rows == result.flight.n_rows
    ts = table.column("timestamp").cast(pa.int64()).to_numpy()
    assert np.all(np.diff(ts) > 0)
    # Rows with a fix carry the fix and alpha; the others null.
    gps = table.column("gps_alt_m")
    alpha = table.column("alpha")
    assert gps.null_count == alpha.null_count == table.column("nis").null_count
    assert table.num_rows - gps.null_count == len(np.unique(result.flight.fix_row))
    a = np.stack(alpha.drop_null().to_numpy(zero_copy_only=False))
    assert np.allclose(a.sum(axis=1), 1.0, atol=1e-5)
    # b = "auto": rows before the first fix are null.
    first = int(result.flight.fix_row[0])
    assert table.column("h_zsb_m").null_count == first
    meta = json.loads(schema.metadata[METADATA_KEY])
    assert meta["version"] == __version__
    assert meta["config"] == Config().to_dict()
    assert len(meta["hypothesis_grid"]) == m
    src = meta["source"]
    assert src["format"] == "ros2" and src["path"] == str(logs["ros2"])
    assert len(src["sha256"]) == 64
    assert src["baro_channel"]["topic"] == "/baro"
    assert src["gps_channel"]["topic"] == "/gps/fix"
    assert src["time_source"] == "header"
    counts = meta["counts"]
    assert counts["baro_samples"] == table.num_rows
    assert counts["fixes_used"] == result.flight.n_fixes
    assert counts["fixes_rejected"]["no_fix"] > 0
    assert isinstance(meta["warnings"], list)
    # pandas reads it directly.
    df = pq.read_table(out).to_pandas()
    assert str(df["timestamp"].dtype).startswith("datetime64[ns, UTC]")
    table2, meta2 = read_output(out)
    assert meta2 == meta and table2.num_rows == table.num_rows


def test_rows_before_first_fix_carry_given_initial_values(logs):
    cfg = Config().with_overrides({"init.b": 5.0})
    res = replay(logs["mcap"], cfg)
    first = int(res.flight.fix_row[0])
    if first == 0:
        pytest.skip("the simulated flight has a fix on its first row")
    assert np.all(res.rows.b_m[:first] == 5.0)
    assert np.all(res.rows.a[:first] == 0.0)
    assert np.all(np.isfinite(res.rows.h_m[:first]))


def test_output_is_not_overwritten(logs, tmp_path: Path):
    out = tmp_path / "out.parquet"
    out.write_bytes(b"precious")
    with pytest.raises(OutputError, match="exists; pass --force"):
        run(logs["csv"], out)
    assert out.read_bytes() == b"precious"
    run(logs["csv"], out, force=True)
    assert pq.read_table(out).num_rows > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.parquet"]


def test_time_source_log(logs):
    cfg = Config().with_overrides({"alignment.time_source": "log"})
    res = replay(logs["mcap"], cfg, ReadOptions())
    header = replay(logs["mcap"])
    assert res.source.time_source == "log"
    assert not np.array_equal(res.flight.fix_t_ns, header.flight.fix_t_ns)


def test_truncated_log_is_replayed_up_to_the_cut(logs, tmp_path: Path):
    data = logs["mcap"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "cut.parquet"
    res = run(cut, out)
    meta = json.loads(pq.read_schema(out).metadata[METADATA_KEY])
    # By bytes, a cut chunk counted by the share of its content recovered: close to the
    # share of the rows recovered (it was 0.98 here when the bytes present were counted).
    whole = replay(logs["mcap"]).flight.n_rows
    assert 0 < res.flight.n_rows < whole
    assert abs(meta["completeness"] - res.flight.n_rows / whole) < 0.05
    assert any("truncated" in w for w in meta["warnings"])


def test_tuning_warnings_name_the_log_and_count_among_the_run_warnings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import zsb_replay.pipeline as pipeline

    params = SimulationParams(duration_s=600.0, baro_rate_hz=5.0, gps_rate_hz=1.0, outages=())
    path = tmp_path / "long.mcap"  # above tune.min_span_s, so it is tuned
    write_flight(path, simulate_flight(params, seed=3).streams, "mcap")

    real_tune = pipeline.tune

    def tune_that_warns(*args, **kwargs):
        out = real_tune(*args, **kwargs)
        out.warnings.append("tuning: the ML q_b_scale ran into its upper bound 100")
        return out

    monkeypatch.setattr(pipeline, "tune", tune_that_warns)
    with caplog.at_level("WARNING", logger="zsb_replay"):
        res = replay(path, tune=True)
    assert res.tuning is not None
    line = f"{path}: tuning: the ML q_b_scale ran into its upper bound 100"
    assert line in [r.getMessage() for r in caplog.records]
    assert res.warnings.count("tuning: the ML q_b_scale ran into its upper bound 100") == 1
