"""Outage validation (algorithm.md §10): windows, withholding, the baseline, scores, the CLI."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from conftest import load_benchmark

from zsb_replay.align import align
from zsb_replay.cli import main
from zsb_replay.config import Config, load_config
from zsb_replay.errors import EXIT_CONFIG, EXIT_LOG, ConfigError
from zsb_replay.filter.outage import (
    FixSeries,
    bridge_heights,
    offset_baseline,
    outage_windows,
    score_bridging,
    window_mask,
    withhold,
)
from zsb_replay.pipeline import make_params
from zsb_replay.readers import ReadOptions, open_log
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.validate import VALIDATE_ESTIMATORS, validate_flight
from zsb_replay.writers import write_flight


def _series(n: int = 1000, offset: float | np.ndarray = 7.0) -> FixSeries:
    t = np.arange(n, dtype=np.float64)
    baro = 500.0 + 50.0 * np.sin(t / 40.0)
    return FixSeries(t, baro, baro + offset, np.full(n, 4.0), np.ones(n))


def test_windows_are_even_over_the_middle_70_percent() -> None:
    t = np.linspace(0.0, 10_000.0, 101)
    windows = outage_windows(t, 5, 600.0)
    centres = [(lo + hi) / 2 for lo, hi in windows]
    assert centres == pytest.approx([1500.0 + 1400.0 * (i + 0.5) for i in range(5)])
    assert all(hi - lo == pytest.approx(600.0) for lo, hi in windows)
    with pytest.raises(ValueError, match="do not fit"):
        outage_windows(t, 5, 1500.0)


def test_withholding_sums_the_distance_across_the_outage() -> None:
    s = _series(100)
    kept, held = withhold(s, [(10.0, 20.0)])
    assert np.count_nonzero(held) == 10
    assert len(kept) == 90
    after = int(np.searchsorted(kept.t_s, 20.0))
    assert kept.dl_m[after] == 11.0  # fixes 10..20 flown through
    fixes = kept.inputs()
    assert fixes.dt_s[after] == 11.0


def test_offset_baseline_is_exact_for_a_constant_offset_and_ramps_across_a_step() -> None:
    s = _series()
    win = [(400.0, 500.0)]
    _, held = withhold(s, win)
    h = offset_baseline(s, win, ~held)
    assert np.allclose(h[held], s.z_ref_m[held])
    assert np.all(np.isnan(h[~held]))
    step = np.where(np.arange(1000) < 450, 7.0, 9.0)
    s2 = _series(offset=step)
    h2 = offset_baseline(s2, win, ~held)
    assert h2[400] - s2.z_baro_m[400] == pytest.approx(7.0)
    assert h2[499] - s2.z_baro_m[499] == pytest.approx(7.0 + 2.0 * 99 / 100)


def test_coverage_uses_the_height_and_gps_variance() -> None:
    s = _series(200)
    win = [(50.0, 150.0)]
    h = s.z_ref_m + 1.0
    inside = dataclasses.replace(s, r_ref_m2=np.full(200, 0.3))  # 2 sqrt(0.3) = 1.10 > 1
    outside = dataclasses.replace(s, r_ref_m2=np.full(200, 0.2))  # 2 sqrt(0.2) = 0.89 < 1
    assert score_bridging("x", inside, win, h, np.zeros(200)).cover_2sigma == 1.0
    assert score_bridging("x", outside, win, h, np.zeros(200)).cover_2sigma == 0.0
    sc = score_bridging("x", s, win, h, None)
    assert math.isnan(sc.cover_2sigma)
    assert sc.rms_m == pytest.approx(1.0) and sc.n_fixes == 100


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    params = SimulationParams(duration_s=900.0, baro_rate_hz=5.0, gps_rate_hz=1.0, a0=0.02)
    path = tmp_path_factory.mktemp("val") / "sim.mcap"
    write_flight(path, simulate_flight(params, seed=11).streams, "mcap")
    return path


def _flight(path: Path, config: Config):
    return align(open_log(path, ReadOptions()).read(), config)


def test_withheld_gps_never_reaches_the_estimators(sim_log: Path) -> None:
    config = Config()
    flight = _flight(sim_log, config)
    s = FixSeries(
        flight.fix_t_s, flight.fix_baro_m, flight.fix_gps_alt_m, flight.fix_var_m2,
        flight.fix_dl_m,
    )  # fmt: skip
    win = outage_windows(s.t_s, 2, 100.0)
    held = window_mask(s.t_s, win)
    params = make_params(config, flight.h0_m)
    before = bridge_heights(params, s, ~held)
    moved = dataclasses.replace(s, z_ref_m=np.where(held, s.z_ref_m + 50.0, s.z_ref_m))
    after = bridge_heights(params, moved, ~held)
    for name in before:
        assert np.array_equal(before[name][0], after[name][0], equal_nan=True), name
        assert np.all(np.isfinite(before[name][0][held])), name


def test_validate_flight_scores_every_estimator_and_tunes_without_leaking(sim_log: Path) -> None:
    config = load_config(None, {"tune.max_evals": 6})
    flight = _flight(sim_log, config)
    v = validate_flight(flight, config, count=2, width_s=100.0, tune=True)
    assert list(v.scores) == list(VALIDATE_ESTIMATORS)
    assert v.n_withheld == 200
    assert all(v.scores[n].n_fixes == 200 for n in v.scores)
    assert v.tuning is not None and v.tuning.evaluations >= 6
    assert math.isnan(v.scores["offset"].cover_2sigma)
    assert 0.0 <= v.scores["smooth"].cover_2sigma <= 1.0
    # The withheld GPS does not move the tuning.
    held = window_mask(flight.fix_t_s, v.windows_s)
    moved = dataclasses.replace(
        flight, fix_gps_alt_m=np.where(held, flight.fix_gps_alt_m + 30.0, flight.fix_gps_alt_m)
    )
    v2 = validate_flight(moved, config, count=2, width_s=100.0, tune=True)
    assert v2.tuning is not None
    assert v2.tuning.theta == v.tuning.theta
    assert v2.scores["smooth"].rms_m > v.scores["smooth"].rms_m + 10.0


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_validate_command_table_json_and_csv(sim_log: Path, tmp_path: Path) -> None:
    res = invoke("validate", sim_log, "--windows", 2, "--window-s", 100, "--no-tune")
    assert res.exit_code == 0, res.output
    for name in VALIDATE_ESTIMATORS:
        assert f"\n{name} " in res.output
    res = invoke("validate", sim_log, "--windows", 2, "--window-s", 100, "--no-tune", "--json")
    doc = json.loads(res.output)
    assert set(doc["estimators"]) == set(VALIDATE_ESTIMATORS)
    assert doc["tuning"] is None and doc["n_withheld"] == 200
    out = tmp_path / "v.csv"
    res = invoke("validate", sim_log, "--windows", 2, "--window-s", 100, "--no-tune", "-o", out)
    assert res.exit_code == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["estimator"] for r in rows] == list(VALIDATE_ESTIMATORS)
    assert float(rows[1]["rms_m"]) == pytest.approx(doc["estimators"]["smooth"]["rms_m"])


def test_validate_command_errors(sim_log: Path, tmp_path: Path) -> None:
    res = invoke("validate", sim_log, "--windows", 5, "--window-s", 400, "--no-tune")
    assert res.exit_code == EXIT_LOG
    assert "do not fit" in res.output
    res = invoke("validate", sim_log, "-o", tmp_path / "v.txt", "--no-tune")
    assert res.exit_code == EXIT_CONFIG


def test_run_with_tune_and_validate_stores_both(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "o.parquet"
    res = invoke(
        "run", sim_log, "-o", out, "--smooth", "--tune", "--validate", "--validate-windows", 2,
        "--validate-window-s", 100, "--set", "tune.max_evals=6",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "tuned (ml-cv, " in res.output and "): q_b x" in res.output
    meta = json.loads(pq.read_schema(out).metadata[b"zsb_replay"])
    tuning = meta["tuning"]
    assert tuning["method"] == "ml-cv"
    assert isinstance(tuning["loglik"], float) and isinstance(tuning["loglik_default"], float)
    assert set(tuning["theta"]) == {
        "q_b_scale", "q_a_scale", "gps_scale", "gps_tau_s", "gps_share", "gps_delay_s",
        "speed_term_s2_per_m",
    }  # fmt: skip
    assert set(meta["validation"]["estimators"]) == set(VALIDATE_ESTIMATORS)
    from zsb_replay.report import build_report

    html = tmp_path / "o.html"
    build_report(out, html)
    text = html.read_text(encoding="utf-8")
    assert "Outage validation" in text and "time into the outage" in text
    assert "Tuning (ml-cv, chose" in text
    res = invoke("run", sim_log, "-o", tmp_path / "n.parquet", "--no-tune")
    assert "tuned" not in res.output
    meta = json.loads(pq.read_schema(tmp_path / "n.parquet").metadata[b"zsb_replay"])
    assert meta["tuning"] is None and meta["validation"] is None


def test_tune_config_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"tune\.method"):
        load_config(None, {"tune.method": "grid"})
    with pytest.raises(ConfigError, match=r"tune\.max_fixes"):
        load_config(None, {"tune.max_fixes": 3})
    with pytest.raises(ConfigError, match=r"tune\.cv_folds"):
        load_config(None, {"tune.cv_folds": 0})
    assert Config().tune.enabled is True


def test_batch_validate_adds_the_xval_columns_and_its_threshold(
    sim_log: Path, tmp_path: Path
) -> None:
    import shutil

    archive = tmp_path / "arch"
    archive.mkdir()
    shutil.copy(sim_log, archive / "long.mcap")
    short = SimulationParams(duration_s=60.0, baro_rate_hz=5.0, gps_rate_hz=1.0)
    write_flight(archive / "short.mcap", simulate_flight(short, seed=2).streams, "mcap")
    out = tmp_path / "out"
    res = invoke(
        "batch", archive, "-o", out, "--jobs", 1, "--no-tune", "--validate",
        "--validate-windows", 2, "--validate-window-s", 100, "--max-xval-rms-m", 1000,
    )  # fmt: skip
    rows = {r["path"]: r for r in csv.DictReader((out / "summary.csv").open())}
    long, short_row = rows["long.mcap"], rows["short.mcap"]
    for name in VALIDATE_ESTIMATORS:
        assert float(long[f"xval_rms_{name}_m"]) > 0.0
    assert float(long["xval_cover_smooth"]) <= 1.0
    assert long["xval_cover_offset"] == ""
    assert long["status"] == "ok"
    # The 60 s log cannot hold the windows: replayed, but without the figures, so the
    # threshold fails it.
    assert short_row["xval_rms_smooth_m"] == ""
    assert long["tune_choice"] == "" and long["tune_q_b_scale"] == ""  # --no-tune
    assert short_row["status"] == "threshold"
    assert "outage validation RMS is not available" in short_row["message"]
    assert res.exit_code == 1
    res = invoke(
        "batch", archive, "-o", out, "--jobs", 1, "--no-tune", "--validate",
        "--validate-windows", 2, "--validate-window-s", 100, "--max-xval-rms-m", 0.01, "--force",
    )  # fmt: skip
    rows = {r["path"]: r for r in csv.DictReader((out / "summary.csv").open())}
    assert rows["long.mcap"]["status"] == "threshold"
    assert "--max-xval-rms-m 0.01" in rows["long.mcap"]["message"]


def test_validate_output_never_replaces_the_log(tmp_path: Path) -> None:
    log = tmp_path / "flight.csv"
    flight = simulate_flight(SimulationParams(duration_s=400.0, gps_rate_hz=1.0), seed=5)
    write_flight(log, flight.streams, "csv")
    before = log.read_bytes()
    res = invoke("validate", log, "--windows", 2, "--window-s", 50, "--no-tune", "-o", log,
                 "--force")  # fmt: skip
    assert res.exit_code == 4
    assert log.read_bytes() == before


def test_batch_summary_carries_the_tuning(sim_log: Path, tmp_path: Path) -> None:
    import shutil

    archive = tmp_path / "arch"
    archive.mkdir()
    shutil.copy(sim_log, archive / "long.mcap")
    out = tmp_path / "out"
    res = invoke("batch", archive, "-o", out, "--jobs", 1, "--tune", "--set", "tune.max_evals=6")
    assert res.exit_code == 0, res.output
    (row,) = list(csv.DictReader((out / "summary.csv").open()))
    meta = json.loads(pq.read_schema(out / "long.mcap.parquet").metadata[b"zsb_replay"])
    assert row["tune_choice"] == meta["tuning"]["choice"]
    assert float(row["tune_q_b_scale"]) == pytest.approx(meta["tuning"]["theta"]["q_b_scale"])
    assert float(row["tune_loglik_default"]) == pytest.approx(meta["tuning"]["loglik_default"])


def test_each_estimators_band_uses_the_gps_variance_it_ran_with(
    sim_log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The ZSB forms are scored with the tuned R (the replay's gps_var_m2), KF2 with its own."""
    from zsb_replay import validate
    from zsb_replay.filter.tune import Theta, TuneResult

    config = Config()
    flight = _flight(sim_log, config)
    untuned = validate_flight(flight, config, count=2, width_s=100.0, tune=False)
    default = Theta(gps_tau_s=config.measurement.gps_tau_s, gps_share=0.0)
    small_r = dataclasses.replace(default, gps_scale=0.01)  # R / 100: a 0.25 m GPS sigma
    monkeypatch.setattr(
        validate, "tune_flight", lambda *a, **k: TuneResult("ml", small_r, default, 0.0, 0.0)
    )
    tuned = validate_flight(flight, config, count=2, width_s=100.0, tune=True)
    assert untuned.scores["smooth"].cover_2sigma > 0.9
    # With the configured R the band would still be >= 2 x 2.5 m wide and cover as much.
    assert tuned.scores["smooth"].cover_2sigma < 0.6
    assert tuned.scores["kf2_smooth"].cover_2sigma == untuned.scores["kf2_smooth"].cover_2sigma


def test_validate_reads_the_kernel_from_the_environment(
    sim_log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ZSB_REPLAY_KERNEL", "fastest")
    res = CliRunner().invoke(
        main, ["validate", str(sim_log), "--windows", "2", "--window-s", "100", "--no-tune"]
    )
    assert res.exit_code == EXIT_CONFIG, res.output
    assert "ZSB_REPLAY_KERNEL='fastest' is not a kernel" in res.output
    monkeypatch.setenv("ZSB_REPLAY_KERNEL", "numpy")
    res = invoke("validate", sim_log, "--windows", 2, "--window-s", 100, "--no-tune")
    assert res.exit_code == 0, res.output


def test_oracle_bridging_floor_is_nested_and_scores_the_validate_windows(sim_log: Path) -> None:
    # benchmarks/oracle_bridging.py bounds what bridging can reach (README, "Estimator
    # accuracy"): its fits are nested least squares, so each leaves no more than the last.
    rms = load_benchmark("oracle_bridging").bridging_floor(str(sim_log), 3, 100.0)
    assert rms["quadratic + scale"] <= rms["line + scale"] <= rms["line"]
    assert rms["line + scale + delay + speed"] <= rms["line + scale + delay"] <= rms["line + scale"]
    assert 0.0 < rms["line"] < rms["offset"]  # a climbing flight: the offset misses the slope
    val = validate_flight(_flight(sim_log, Config()), Config(), count=3, width_s=100.0, tune=False)
    assert rms["offset"] == pytest.approx(val.scores["offset"].rms_m, rel=1e-12)
