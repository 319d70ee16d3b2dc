"""The baro's speed term c V^2: measured from the fixes, gated, and applied to the replay.

A baro whose port sees a share of the dynamic pressure reads low by c V^2 (README "Tuning",
docs/algorithm.md implementation notes). These tests plant such a term in flights of known
truth and check that tuning finds it, applies it only where it bridges better, and that the
replay's heights and its ``baro_correction_m`` column carry it, with the logged baro kept.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from test_tune import Q_B_DEFAULT, _params, synthetic

from zsb_replay.cli import main
from zsb_replay.config import Config
from zsb_replay.filter import tune as tune_mod
from zsb_replay.filter.outage import FixSeries
from zsb_replay.filter.tune import (
    SpeedEstimate,
    Theta,
    TuneData,
    _block_spread,
    _high_pass,
    _rate_and_difference,
    speed_estimate,
    speed_squared,
    speed_term_text,
    theta_text,
    tune,
)
from zsb_replay.filter.zsb import ZsbParams
from zsb_replay.pipeline import correct_speed, longest_segment
from zsb_replay.validate import read_flight

C_TRUE = 0.006  # m per (m/s)^2: a 20 -> 45 m/s change moves the baro by 9.8 m


def _speed_m_s(t: np.ndarray) -> np.ndarray:
    """A glider's pattern: 20 m/s circling, 45 m/s between thermals, smooth changes."""
    return 32.5 + 12.5 * np.tanh(4.0 * np.sin(2 * np.pi * t / 240.0))


def _with_speed_term(data: TuneData, c: float) -> TuneData:
    """``data`` whose baro reads c V^2 low, V the ground speed its distances give."""
    dl = np.zeros(data.fix_t_s.size)
    dl[1:] = _speed_m_s(data.fix_t_s[1:]) * np.diff(data.fix_t_s)
    baro = data.row_baro_m - c * _speed_m_s(data.row_t_s) ** 2
    return TuneData(data.row_t_s, baro, data.fix_t_s, data.fix_gps_m, data.fix_var_m2, dl)


def _ref_speed_squared(t: np.ndarray, dl: np.ndarray) -> np.ndarray:
    speed = np.zeros(t.size)
    speed[1:] = [d / g if g > 0 else 0.0 for d, g in zip(dl[1:], np.diff(t), strict=True)]
    speed[0] = speed[1]
    mean = np.array([speed[np.abs(t - ti) <= 10.0].mean() for ti in t])
    out: np.ndarray = mean**2
    return out


def test_the_squared_speed_is_the_distance_rate_averaged_over_20_s() -> None:
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.5, 4.0, 300))
    t[40] = t[39]  # two fixes at one time: no speed into the second
    dl = rng.uniform(0.0, 80.0, t.size)
    got = speed_squared(t, dl)
    assert got == pytest.approx(_ref_speed_squared(t, dl), rel=1e-12)
    assert speed_squared(t[:1], dl[:1]).tolist() == [0.0]
    assert speed_squared(np.array([0.0, 4.0]), np.array([0.0, 100.0])).tolist() == [625.0] * 2
    assert speed_squared(t, np.zeros(t.size)).tolist() == [0.0] * t.size


def test_tune_data_adds_the_speed_term_and_decimation_keeps_the_full_rate_speed() -> None:
    data = _with_speed_term(synthetic(Q_B_DEFAULT, duration_s=1200.0), C_TRUE)
    assert data.speed2_m2_s2 == pytest.approx(speed_squared(data.fix_t_s, data.fix_dl_m))
    plain = data.series(Theta())
    for c in (C_TRUE, 1.0):
        corrected = data.series(Theta(speed_term_s2_per_m=c))
        assert corrected.z_baro_m - plain.z_baro_m == pytest.approx(c * data.speed2_m2_s2)
    small = data.decimated(100)
    idx = np.arange(0, data.fix_t_s.size, math.ceil(data.fix_t_s.size / 100))
    assert small.speed2_m2_s2 == pytest.approx(data.speed2_m2_s2[idx], rel=1e-12)


@pytest.mark.parametrize("c", [C_TRUE, -0.004])
def test_the_speed_estimate_recovers_a_planted_term(c: float) -> None:
    data = _with_speed_term(synthetic(Q_B_DEFAULT, seed=2, duration_s=3600.0), c)
    est = speed_estimate(data, 0.0)
    assert est.coef_s2_per_m == pytest.approx(c, rel=0.1)
    assert est.blocks == 12 and est.stderr_s2_per_m < abs(c) / 5 and est.significant


def test_the_speed_estimate_is_its_formula() -> None:
    """Plain least squares on [v, s] (all high-passed), the error over the blocks of y less
    the rate's part; 20 fixes are enough to estimate c (too few blocks for an error)."""
    data = _with_speed_term(synthetic(Q_B_DEFAULT, seed=5, duration_s=3600.0), C_TRUE)
    v, y = _rate_and_difference(data, 0.4)
    s = _high_pass(data.fix_t_s, data.speed2_m2_s2)
    x = np.column_stack([v, s])
    slope_v, c = np.linalg.solve(x.T @ x, x.T @ y)
    est = speed_estimate(data, 0.4)
    assert est.coef_s2_per_m == pytest.approx(c, rel=1e-9)
    ref = _block_spread(data.fix_t_s, s, y - slope_v * v, 20.0)
    assert (est.stderr_s2_per_m, est.blocks) == (pytest.approx(ref[0], rel=1e-9), ref[1])
    # The rate's slope matters: without it the blocks' spread is another.
    assert _block_spread(data.fix_t_s, s, y, 20.0)[0] != pytest.approx(ref[0], rel=1e-3)
    first = data.fix_t_s < 120.0  # 119 fixes, every 6th: 20 fixes over 2 min
    twenty = speed_estimate(data.decimated(20, first), 0.0)
    assert data.decimated(20, first).fix_t_s.size == 20
    assert twenty.coef_s2_per_m == pytest.approx(C_TRUE, rel=0.3) and twenty.blocks == 1
    assert math.isnan(twenty.stderr_s2_per_m)


def test_the_text_names_an_applied_term_only() -> None:
    assert speed_term_text(0.0) == "" and speed_term_text(None) == ""
    assert speed_term_text(-0.00243) == ", speed term c V^2 with c = -0.00243 s^2/m"
    theta = Theta(0.0775, 0.0775, 1.18, 80.1, 0.73, -0.52)
    line = "q_b x0.0775, q_a x0.0775, GPS var x1.18, tau 80.1 s, share 0.73, delay -0.52 s"
    assert theta_text(theta) == line
    with_term = dataclasses.replace(theta, speed_term_s2_per_m=-0.00243)
    assert theta_text(with_term) == line + ", speed term c V^2 with c = -0.00243 s^2/m"


def test_no_term_without_one_and_none_without_positions_or_fixes() -> None:
    data = _with_speed_term(synthetic(Q_B_DEFAULT, seed=2, duration_s=3600.0), 0.0)
    est = speed_estimate(data, 0.0)
    assert est.blocks == 12 and abs(est.coef_s2_per_m) < 2.0 * est.stderr_s2_per_m
    assert not est.significant
    still = dataclasses.replace(data, fix_dl_m=np.zeros(data.fix_t_s.size))
    assert speed_estimate(still, 0.0) == SpeedEstimate(0.0, math.nan, 0) or (
        speed_estimate(still, 0.0).blocks == 0
    )
    est = speed_estimate(still, 0.0)
    assert (est.coef_s2_per_m, est.blocks) == (0.0, 0) and math.isnan(est.stderr_s2_per_m)
    est = speed_estimate(data.decimated(19), 0.0)
    assert (est.coef_s2_per_m, est.blocks) == (0.0, 0) and math.isnan(est.stderr_s2_per_m)


@pytest.mark.parametrize(
    ("coef", "stderr", "blocks", "significant"),
    [
        (0.5, 0.25, 4, True),  # exactly 2 standard errors
        (-0.5, 0.25, 4, True),
        (0.49, 0.25, 4, False),
        (0.5, 0.25, 3, False),
        (0.5, math.nan, 9, False),
    ],
)
def test_a_speed_term_is_significant_two_standard_errors_from_zero(
    coef: float, stderr: float, blocks: int, significant: bool
) -> None:
    assert SpeedEstimate(coef, stderr, blocks).significant is significant


@pytest.mark.parametrize(("gain", "applied"), [(0.10, True), (0.05, False), (0.03, False)])
def test_a_speed_term_must_bridge_the_internal_outages_better(
    monkeypatch: pytest.MonkeyPatch, gain: float, applied: bool
) -> None:
    data = _with_speed_term(synthetic(Q_B_DEFAULT, seed=2, duration_s=1800.0), C_TRUE)
    plain = data.decimated(1200).series(Theta()).z_baro_m

    def fake_cv(params: ZsbParams, series: FixSeries, folds: object, kernel: str) -> float:
        return 1.0 - gain if not np.allclose(series.z_baro_m, plain) else 1.0

    monkeypatch.setattr(tune_mod, "cv_rms_folds", fake_cv)
    out = tune(_params(), data, Theta(gps_share=0.0), names=("q_b_scale",), max_evals=4,
               cv_width_s=200.0, moments_candidate=False, measure_speed=True)  # fmt: skip
    assert out.speed_term_s2_per_m == pytest.approx(C_TRUE, rel=0.1)
    assert out.speed_applied is applied and out.cv_rms_without_speed_m == 1.0
    c = out.speed_term_s2_per_m if applied else 0.0
    assert out.default.speed_term_s2_per_m == c == out.theta.speed_term_s2_per_m
    assert {cand["theta"]["speed_term_s2_per_m"] for cand in out.candidates} == {c}
    assert out.to_dict()["speed_applied"] is applied
    off = tune(_params(), data, Theta(gps_share=0.0), names=("q_b_scale",), max_evals=4,
               cv_width_s=200.0, moments_candidate=False)  # fmt: skip
    assert off.speed_term_s2_per_m == 0.0 and not off.speed_applied
    assert math.isnan(off.speed_stderr_s2_per_m) and math.isnan(off.cv_rms_without_speed_m)
    # The likelihood alone has no outages to ask: a significant term is applied.
    ml = tune(_params(), data, Theta(gps_share=0.0), method="ml", names=("q_b_scale",),
              max_evals=2, measure_speed=True)  # fmt: skip
    assert ml.speed_applied and ml.default.speed_term_s2_per_m == ml.speed_term_s2_per_m


# --- the replay ----------------------------------------------------------------------


def _glider_csv(path: Path, c: float, seed: int = 1) -> Path:
    """A one-hour 1 Hz CSV flight (positions, GPS, truth) whose baro reads c V^2 low."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 3600.0, 1.0)
    h = 1200.0 + 500.0 * np.sin(2 * np.pi * t / 1500.0) + 30.0 * np.sin(2 * np.pi * t / 90.0)
    speed = _speed_m_s(t)
    north_m = np.cumsum(speed)  # flying north at that speed
    b = 15.0 + np.cumsum(rng.normal(0.0, math.sqrt(Q_B_DEFAULT), t.size))
    baro = 1.01 * h + b - c * speed**2 + rng.normal(0.0, 0.3, t.size)
    gps = h + rng.normal(0.0, 2.0, t.size)
    pd.DataFrame(
        {
            "time_s": t,
            "baro_alt_m": baro,
            "gps_alt_m": gps,
            "lat_deg": 46.0 + north_m / 111_195.0,
            "lon_deg": np.full(t.size, 7.0),
            "h_true_m": h,
        }
    ).to_csv(path, index=False)
    return path


def test_correct_speed_adds_the_term_to_the_filters_baro_and_keeps_the_logged_one(
    tmp_path: Path,
) -> None:
    flight = longest_segment(read_flight(_glider_csv(tmp_path / "g.csv", C_TRUE), Config()))
    assert correct_speed(flight, 0.0) is flight and flight.baro_correction_m is None
    fixed = correct_speed(flight, C_TRUE)
    v2 = speed_squared(flight.fix_t_s, flight.fix_dl_m)
    assert fixed.fix_baro_m - flight.fix_baro_m == pytest.approx(C_TRUE * v2)
    assert fixed.baro_correction_m is not None
    assert fixed.baro_correction_m == pytest.approx(
        C_TRUE * np.interp(flight.t_s, flight.fix_t_s, v2)
    )
    assert np.array_equal(fixed.baro_alt_m, flight.baro_alt_m)
    assert fixed.filter_baro_m == pytest.approx(flight.filter_baro_m + fixed.baro_correction_m)
    assert fixed.filter_baro_between(10, 20) == pytest.approx(fixed.filter_baro_m[10:20])
    part = fixed.segment(slice(100, 200), slice(100, 200))
    assert part.baro_correction_m == pytest.approx(fixed.baro_correction_m[100:200])


def test_the_replay_learns_a_planted_speed_term_and_writes_its_column(tmp_path: Path) -> None:
    log = _glider_csv(tmp_path / "glider.csv", C_TRUE)
    runner = CliRunner()
    for label, extra in (("on", []), ("off", ["--set", "tune.fit_speed=false"])):
        out = tmp_path / f"{label}.parquet"
        res = runner.invoke(main, ["run", str(log), "-o", str(out), "--smooth", *extra])
        assert res.exit_code == 0, res.output
        table = pd.read_parquet(out)
        tuning = json.loads(pq.read_schema(out).metadata[b"zsb_replay"])["tuning"]
        if label == "on":
            c = tuning["theta"]["speed_term_s2_per_m"]
            assert tuning["speed_applied"] and c == pytest.approx(C_TRUE, rel=0.15)
            # V between 20 and 45 m/s (its 20 s mean: a little inside)
            assert float(table.baro_correction_m.min()) > c * 19.0**2
            assert float(table.baro_correction_m.max()) < c * 46.0**2
            # The logged baro is kept; the height is that of the corrected baro (the
            # output schema's h0 + (baro + correction - h0 - b) / (1 + a)).
            assert table.baro_alt_m.to_numpy() == pytest.approx(
                pd.read_csv(log).baro_alt_m.to_numpy()
            )
            h0 = json.loads(pq.read_schema(out).metadata[b"zsb_replay"])["h0_m"]
            rows = table.dropna(subset=["h_zsb_m"])
            z = rows.baro_alt_m + rows.baro_correction_m
            expected = h0 + (z - h0 - rows.b_zsb_m) / (1.0 + rows.a_zsb)
            assert rows.h_zsb_m.to_numpy() == pytest.approx(expected.to_numpy(), abs=1e-6)
        else:
            assert "baro_correction_m" not in table.columns
            assert not tuning["speed_applied"] and tuning["speed_term_s2_per_m"] == 0.0


def test_the_speed_term_bridges_outages_the_uncorrected_baro_cannot(tmp_path: Path) -> None:
    log = _glider_csv(tmp_path / "glider.csv", C_TRUE)
    runner = CliRunner()
    rms = {}
    for label, extra in (("on", []), ("off", ["--set", "tune.fit_speed=false"])):
        args = ["validate", str(log), "--windows", "3", "--window-s", "300", "--json", *extra]
        res = runner.invoke(main, args)
        assert res.exit_code == 0, res.output
        val = json.loads(res.stdout)
        assert val["tuning"]["speed_applied"] is (label == "on")
        rms[label] = val["estimators"]["smooth"]["rms_m"]
    # The baro swings by 9.8 m with the speed: uncorrected, each outage keeps that swing.
    assert rms["on"] < 0.6 * rms["off"]


def test_run_validate_tunes_again_from_the_logged_baro(tmp_path: Path) -> None:
    """``run --validate`` starts from the log's baro, not the replay's corrected one: the
    same figures as ``validate`` (a speed term added twice would change them)."""
    log = _glider_csv(tmp_path / "glider.csv", C_TRUE)
    runner = CliRunner()
    out = tmp_path / "v.parquet"
    args = ["run", str(log), "-o", str(out), "--smooth", "--validate"]
    res = runner.invoke(main, [*args, "--validate-windows", "3", "--validate-window-s", "300"])
    assert res.exit_code == 0, res.output
    meta = json.loads(pq.read_schema(out).metadata[b"zsb_replay"])
    assert meta["tuning"]["speed_applied"]
    stored = meta["validation"]
    res = runner.invoke(main, ["validate", str(log), "--windows", "3", "--window-s", "300",
                               "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    alone = json.loads(res.stdout)
    assert stored["tuning"]["theta"] == alone["tuning"]["theta"]
    assert stored["estimators"]["smooth"]["rms_m"] == pytest.approx(
        alone["estimators"]["smooth"]["rms_m"], rel=1e-9
    )
