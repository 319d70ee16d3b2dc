"""simulate --profile glider|balloon: the flight shapes, every container (IGC included)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from zsb_replay.cli import main
from zsb_replay.config import Config
from zsb_replay.isa import isa_altitude_m
from zsb_replay.pipeline import replay
from zsb_replay.readers import open_log
from zsb_replay.simulate import SimulationParams, profile_defaults, simulate_flight
from zsb_replay.writers import FORMATS, write_flight
from zsb_replay.writers.csv import write_csv


def _params(profile: str, **changes: float) -> SimulationParams:
    values = {**profile_defaults(profile), **changes}
    return SimulationParams(profile=profile, **values)


def test_glider_climbs_in_thermals_and_glides_for_hours() -> None:
    flight = simulate_flight(_params("glider"), seed=4)
    s = flight.streams
    h = s.h_true_m - 300.0
    t = (s.baro_t_ns - s.baro_t_ns[0]) / 1e9
    assert t[-1] >= 4 * 3600 - 1
    assert h[0] == 0.0 and h[-1] == 0.0 and 1400.0 < h.max() <= 1800.0 + 1e-6
    # Climbs and glides alternate: count the climbs of more than 300 m.
    v = np.gradient(h, t)
    climbing = v > 0.3
    starts = np.flatnonzero(climbing[1:] & ~climbing[:-1])
    ends = np.flatnonzero(~climbing[1:] & climbing[:-1])
    gains = [h[e] - h[b] for b, e in zip(starts, ends[ends > starts[0]], strict=False)]
    assert sum(g > 300.0 for g in gains) >= 5
    assert np.all(v < 6.0) and np.all(v > -3.0)  # thermals 1-3 m/s, glides about -1 m/s
    # Circling: the track turns through many full circles while it climbs.
    dl = np.hypot(np.diff(s.gps_lat_deg), np.diff(s.gps_lon_deg))
    assert np.count_nonzero(dl) > 0.9 * dl.shape[0]


def test_balloon_ascends_to_35_km_bursts_and_descends() -> None:
    p = _params("balloon")
    s = simulate_flight(p, seed=2).streams
    h = s.h_true_m
    top = int(np.argmax(h))
    assert h[top] == pytest.approx(35_000.0, abs=5.0)
    t = (s.baro_t_ns - s.baro_t_ns[0]) / 1e9
    up = np.diff(h[:top]) / np.diff(t[:top])
    assert np.median(up[up > 0]) == pytest.approx(35_000 / t[top], rel=0.05)
    down = -np.diff(h[top:]) / np.diff(t[top:])
    assert down[5] > 40.0 and 4.0 < np.median(down[-300:-100]) < 6.0  # thin air: fast
    assert h[-1] == pytest.approx(200.0, abs=1.0)
    # The pressure at the top is the layered atmosphere's (574.6 Pa at 35 km).
    assert float(s.baro_pressure_pa[top]) < 700.0


def test_balloon_to_32_km_baro_is_the_standard_pressure_altitude(tmp_path: Path) -> None:
    p = _params("balloon", cruise_agl_m=31_800.0, duration_s=9000.0, baro_noise_m=0.0)
    flight = simulate_flight(p, seed=0)
    path = tmp_path / "balloon.csv"
    write_csv(path, flight.streams)
    # The default (moving) filter follows the scale factor up the 32 km climb: measured
    # 3.5 m RMS above 11 km (the paper's fixed, pinned grid gave 12-14 m).
    result = replay(path, Config())
    f = result.flight
    model = (1.0 + f.aux["a_true"]) * f.aux["h_true_m"] + f.aux["b_true_m"]
    assert float(np.max(np.abs(f.baro_alt_m - model))) < 1.0  # the troposphere: 5.7 km
    assert float(np.max(f.baro_alt_m)) > 32_000.0
    high = f.aux["h_true_m"] > 11_000.0
    err = result.rows.h_m[high] - f.aux["h_true_m"][high]
    assert float(np.sqrt(np.mean(err**2))) <= 5.0


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_balloon_in_every_container(tmp_path: Path, fmt: str) -> None:
    p = _params("balloon", duration_s=7000.0, baro_rate_hz=0.05, gps_rate_hz=0.05)
    flight = simulate_flight(p, seed=1)
    suffix = {"mcap": ".mcap", "mcap-ros1": ".mcap", "ros1": ".bag", "csv": ".csv"}
    path = tmp_path / f"b{suffix.get(fmt, '.igc' if fmt == 'igc' else '')}"
    write_flight(path, flight.streams, fmt)
    log = open_log(path).read()
    alt = isa_altitude_m(log.baro.pressure_pa) if log.baro.pressure_pa is not None else None
    alt = log.baro.alt_m if alt is None else alt
    assert float(np.nanmax(alt)) > 34_000.0  # through the layered atmosphere
    assert len(log.gps) == len(flight.streams.gps_t_ns)


def test_glider_as_igc_across_midnight(tmp_path: Path) -> None:
    path = tmp_path / "glider.igc"
    res = CliRunner().invoke(
        main, ["simulate", "--profile", "glider", "--duration-s", "7200", "-o", str(path)]
    )
    assert res.exit_code == 0, res.output
    assert "(glider)" in res.output
    flight = simulate_flight(_params("glider", duration_s=7200.0), seed=0)
    result = replay(path)
    f = result.flight
    assert f.n_rows == 7200 and f.n_fixes == 7200  # one B record per second
    t0 = dt.datetime.fromtimestamp(int(f.t_ns[0]) / 1e9, tz=dt.UTC)
    t1 = dt.datetime.fromtimestamp(int(f.t_ns[-1]) / 1e9, tz=dt.UTC)
    assert t0.date() == dt.date(2023, 11, 14) and t1.date() == dt.date(2023, 11, 15)
    assert np.all(np.diff(f.t_ns) == 10**9)
    # Whole metres: the pressure altitude of the simulated pressure, rounded.
    want = isa_altitude_m(flight.streams.baro_pressure_pa)
    assert float(np.max(np.abs(f.baro_alt_m - want))) <= 0.5 + 1e-6
    assert result.source.header["HFALP"] == "ISA"
    err = result.rows.h_m[f.fix_row] - f.fix_gps_alt_m
    assert float(np.sqrt(np.mean(err**2))) < 3.0
