import dataclasses
import time

import numpy as np
import pytest

from zsb_replay.errors import ConfigError
from zsb_replay.geo import step_distances_m
from zsb_replay.isa import isa_altitude_m, isa_pressure_pa
from zsb_replay.simulate import SimulationParams, parse_outage, simulate_flight

ARRAYS = (
    "baro_t_ns",
    "baro_pressure_pa",
    "gps_t_ns",
    "gps_alt_m",
    "gps_var_m2",
    "gps_lat_deg",
    "gps_lon_deg",
    "gps_fix_ok",
    "truth_t_ns",
    "h_true_m",
    "a_true",
    "b_true_m",
    "baro_log_t_ns",
    "gps_log_t_ns",
)


def _model_residual(flight):
    """z from the pressure minus the noise-free model h0 + (1 + a)(H - h0) + b."""
    s, p = flight.streams, flight.params
    z = isa_altitude_m(s.baro_pressure_pa)
    return z - (p.h0_m + (1.0 + s.a_true) * (s.h_true_m - p.h0_m) + s.b_true_m)


def test_same_seed_gives_identical_arrays():
    params = SimulationParams(duration_s=120.0, outages=((30.0, 40.0),))
    one = simulate_flight(params, seed=7)
    two = simulate_flight(params, seed=7)
    other = simulate_flight(params, seed=8)
    for name in ARRAYS:
        a, b = getattr(one.streams, name), getattr(two.streams, name)
        assert a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=True), name
    assert one.seed == 7
    assert one.params is params
    assert not np.array_equal(one.streams.baro_pressure_pa, other.streams.baro_pressure_pa)


@pytest.mark.parametrize(
    ("duration_s", "baro_hz", "gps_hz", "n_baro", "n_gps"),
    [
        (600.0, 20.0, 5.0, 12000, 3000),
        (10.0, 50.0, 10.0, 500, 100),
        (1.05, 20.0, 5.0, 21, 6),
        (3600.0, 50.0, 10.0, 180000, 36000),
    ],
)
def test_duration_and_rates_give_the_sample_counts(duration_s, baro_hz, gps_hz, n_baro, n_gps):
    params = SimulationParams(duration_s=duration_s, baro_rate_hz=baro_hz, gps_rate_hz=gps_hz)
    s = simulate_flight(params, seed=1).streams
    assert s.baro_t_ns.shape == (n_baro,)
    assert s.gps_t_ns.shape == (n_gps,)
    assert s.baro_t_ns.dtype == np.int64
    assert s.gps_t_ns.dtype == np.int64
    assert s.baro_t_ns[0] == params.start_time_ns
    assert np.all(np.diff(s.baro_t_ns) == round(1e9 / baro_hz))
    assert np.all(np.diff(s.gps_t_ns) == round(1e9 / gps_hz))
    assert s.baro_t_ns[-1] < params.start_time_ns + duration_s * 1e9
    assert s.gps_t_ns[-1] < params.start_time_ns + duration_s * 1e9
    # GPS fixes are not on the baro grid: half a baro period after it.
    assert np.intersect1d(s.baro_t_ns, s.gps_t_ns).size == 0
    assert s.gps_t_ns[0] - s.baro_t_ns[0] == round(0.5e9 / baro_hz)
    assert np.array_equal(s.truth_t_ns, s.baro_t_ns)


def test_latencies_and_topics():
    params = SimulationParams(duration_s=30.0, baro_latency_s=0.004, gps_latency_s=0.1)
    s = simulate_flight(params, seed=2).streams
    assert np.all(s.baro_log_t_ns - s.baro_t_ns == 4_000_000)
    assert np.all(s.gps_log_t_ns - s.gps_t_ns == 100_000_000)
    assert s.truth_log_t_ns is None
    assert s.has_truth
    # FluidPressure.variance: (0.5 m * dP/dz)^2 with dP/dz about 11 Pa/m at 450 m.
    assert 25.0 < s.baro_pressure_var_pa2 < 40.0


def test_baro_residual_has_the_configured_noise():
    params = SimulationParams(duration_s=600.0, baro_noise_m=0.5)
    residual = _model_residual(simulate_flight(params, seed=3))
    assert residual.shape == (12000,)
    assert abs(np.std(residual) - 0.5) < 0.02
    assert abs(np.mean(residual)) < 0.02


def test_model_holds_with_a_nonzero_scale_reference():
    params = SimulationParams(duration_s=300.0, h0_m=300.0, baro_noise_m=0.8, a0=-0.02)
    flight = simulate_flight(params, seed=4)
    residual = _model_residual(flight)
    assert abs(np.std(residual) - 0.8) < 0.04
    assert flight.streams.a_true[0] == -0.02
    # The same pressures do not fit the model with h0 = 0: off by -a * h0 (about 6 m).
    s = flight.streams
    wrong = isa_altitude_m(s.baro_pressure_pa) - ((1 + s.a_true) * s.h_true_m + s.b_true_m)
    assert np.mean(wrong) == pytest.approx(-np.mean(s.a_true) * 300.0, abs=0.05)
    assert np.mean(wrong) > 5.0


def test_noise_free_pressure_inverts_exactly_to_the_model_altitude():
    params = SimulationParams(duration_s=120.0, baro_noise_m=0.0)
    residual = _model_residual(simulate_flight(params, seed=5))
    assert np.max(np.abs(residual)) < 1e-9


def test_isa_pressure_round_trip_to_1e9_m():
    z = np.linspace(-500.0, 11000.0, 10001)
    assert np.max(np.abs(isa_altitude_m(isa_pressure_pa(z)) - z)) < 1e-9


def test_scale_and_bias_increments_have_the_time_variance():
    params = SimulationParams(
        duration_s=600.0, q_a_per_m=0.0, q_b_per_m=0.0, q_a_per_s=1e-6, q_b_per_s=0.04
    )
    s = simulate_flight(params, seed=6).streams
    dt = np.diff(s.baro_t_ns) * 1e-9
    za = np.diff(s.a_true) / np.sqrt(params.q_a_per_s * dt)
    zb = np.diff(s.b_true_m) / np.sqrt(params.q_b_per_s * dt)
    assert abs(np.std(za) - 1.0) < 0.03
    assert abs(np.std(zb) - 1.0) < 0.03
    assert abs(np.mean(za)) < 0.03
    assert s.a_true[0] == params.a0
    assert s.b_true_m[0] == params.b0_m


def test_scale_and_bias_increments_have_the_distance_variance():
    params = SimulationParams(
        duration_s=600.0, q_a_per_m=1e-7, q_b_per_m=0.01, q_a_per_s=0.0, q_b_per_s=0.0
    )
    s = simulate_flight(params, seed=9).streams
    distance_m = float(np.sum(step_distances_m(s.gps_lat_deg, s.gps_lon_deg)))
    assert 5000.0 < distance_m < 7200.0  # 12 m/s for most of 600 s
    # Sum of the squared increments estimates q_per_m * distance (12000 terms).
    assert np.sum(np.diff(s.a_true) ** 2) == pytest.approx(params.q_a_per_m * distance_m, 0.06)
    assert np.sum(np.diff(s.b_true_m) ** 2) == pytest.approx(params.q_b_per_m * distance_m, 0.06)
    # On the ground before take-off nothing moves, so nothing drifts.
    assert np.all(s.a_true[:20] == params.a0)
    assert np.all(s.b_true_m[:20] == params.b0_m)


def test_outages_carry_no_fix():
    params = SimulationParams(duration_s=300.0, outages=((100.0, 200.0), (250.0, 260.0)))
    s = simulate_flight(params, seed=10).streams
    t_s = (s.gps_t_ns - params.start_time_ns) * 1e-9
    inside = ((t_s >= 100.0) & (t_s < 200.0)) | ((t_s >= 250.0) & (t_s < 260.0))
    assert np.count_nonzero(inside) == 500 + 50
    assert np.array_equal(s.gps_fix_ok, ~inside)
    assert np.all(np.isnan(s.gps_alt_m[inside]))
    assert np.all(np.isnan(s.gps_var_m2[inside]))
    assert np.all(np.isfinite(s.gps_alt_m[~inside]))
    assert np.all(np.isfinite(s.gps_var_m2[~inside]))
    # The receiver keeps publishing through the outage.
    assert len(s.gps_t_ns) == 1500


def test_gps_noise_follows_the_reported_sigma():
    params = SimulationParams(duration_s=1200.0, gps_std_m=2.5)
    s = simulate_flight(params, seed=11).streams
    sigma = np.sqrt(s.gps_var_m2)
    assert sigma.min() >= 0.6 * 2.5 - 1e-12
    assert sigma.max() <= 1.6 * 2.5 + 1e-12
    assert sigma.max() - sigma.min() > 0.5  # it wanders
    h_at_fix = np.interp(s.gps_t_ns, s.truth_t_ns, s.h_true_m)
    normalised = (s.gps_alt_m - h_at_fix) / sigma
    assert abs(np.std(normalised) - 1.0) < 0.05
    assert abs(np.mean(normalised)) < 0.06


def test_receiver_without_variance_reports_nan():
    params = SimulationParams(duration_s=60.0, gps_reports_variance=False)
    s = simulate_flight(params, seed=12).streams
    assert np.all(np.isnan(s.gps_var_m2))
    assert np.all(np.isfinite(s.gps_alt_m))


def test_trajectory_takes_off_climbs_changes_level_and_lands():
    params = SimulationParams(duration_s=3600.0, cruise_agl_m=120.0, ground_alt_m=450.0)
    s = simulate_flight(params, seed=13).streams
    agl = s.h_true_m - params.ground_alt_m
    assert agl[0] == 0.0
    assert agl[-1] == pytest.approx(0.0, abs=1e-9)
    assert agl.min() >= -1e-9
    assert agl.max() >= 120.0
    assert agl.max() <= 1.5 * 120.0 + 1e-9
    # Cruise holds several levels between 40 % and 150 % of the cruise height.
    middle = agl[(s.baro_t_ns - s.baro_t_ns[0]) * 1e-9 > 300.0][:-20000]
    levels = np.unique(np.round(middle[np.abs(np.gradient(middle)) < 1e-9], 6))
    assert len(levels) >= 4
    assert levels.min() >= 0.4 * 120.0 - 1e-6
    # Smooth: no steps in height, bounded vertical speed and acceleration.
    dt = 1.0 / params.baro_rate_hz
    v = np.diff(s.h_true_m) / dt
    assert np.max(np.abs(v)) < 8.0
    assert np.max(np.abs(np.diff(v))) / dt < 1.0


def test_track_turns_and_flies_at_the_cruise_speed():
    params = SimulationParams(duration_s=1800.0, speed_m_s=12.0)
    s = simulate_flight(params, seed=14).streams
    assert s.gps_lat_deg[0] == pytest.approx(params.lat0_deg, abs=1e-9)
    assert s.gps_lon_deg[0] == pytest.approx(params.lon0_deg, abs=1e-9)
    step = step_distances_m(s.gps_lat_deg, s.gps_lon_deg)
    speed = step[1:] / 0.2
    assert np.median(speed) == pytest.approx(12.0, rel=0.02)
    assert speed.max() < 12.0 * 1.01
    # Turns: the course changes, so the track is not one straight line.
    north = (s.gps_lat_deg - params.lat0_deg) * 111_000.0
    east = (s.gps_lon_deg - params.lon0_deg) * 111_000.0 * np.cos(np.radians(params.lat0_deg))
    course = np.degrees(np.arctan2(np.diff(east), np.diff(north)))[np.diff(east) ** 2 > 1.0]
    assert np.ptp(course) > 90.0
    assert np.hypot(east[-1], north[-1]) < float(np.sum(step))


def test_short_flight_of_ten_seconds():
    s = simulate_flight(SimulationParams(duration_s=10.0), seed=15).streams
    assert len(s.baro_t_ns) == 200
    assert np.all(np.isfinite(s.baro_pressure_pa))
    assert s.h_true_m[0] == 450.0
    assert s.h_true_m.max() > 450.0


def test_ten_hour_flight_at_50_and_10_hz_is_generated():
    params = SimulationParams(duration_s=36000.0, baro_rate_hz=50.0, gps_rate_hz=10.0)
    start = time.perf_counter()
    s = simulate_flight(params, seed=16).streams
    elapsed = time.perf_counter() - start
    print(f"10 h at 50 Hz / 10 Hz: {elapsed:.2f} s")  # measured, not asserted
    assert s.baro_pressure_pa.shape == (1_800_000,)
    assert s.gps_alt_m.shape == (360_000,)
    assert np.all(np.isfinite(s.baro_pressure_pa))
    assert np.all(np.diff(s.baro_t_ns) > 0)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": float("nan")}, "duration_s"),
        ({"baro_rate_hz": -1.0}, "baro_rate_hz"),
        ({"gps_rate_hz": 0.0}, "gps_rate_hz"),
        ({"baro_noise_m": -0.1}, "baro_noise_m"),
        ({"gps_std_m": -1.0}, "gps_std_m"),
        ({"q_b_per_s": -1e-3}, "q_b_per_s"),
        ({"a0": -1.0}, "a0"),
        ({"lat0_deg": 95.0}, "lat0_deg"),
        ({"cruise_agl_m": 60000.0}, "cruise_agl_m"),  # 1.5 x 60 km: above 80 km
        ({"profile": "rocket"}, "profile"),
        ({"profile": "balloon", "duration_s": 600.0, "cruise_agl_m": 30000.0}, "duration_s"),
        ({"outages": ((50.0, 40.0),)}, "outages"),
        ({"outages": ((-1.0, 40.0),)}, "outages"),
        ({"outages": ((500.0, 700.0),)}, "outages"),
        ({"outages": ((1.0,),)}, "outages"),
        ({"start_time_ns": 1.5}, "start_time_ns"),
        ({"gps_reports_variance": 1}, "gps_reports_variance"),
        ({"speed_m_s": "fast"}, "speed_m_s"),
    ],
)
def test_invalid_parameters_raise_config_error_naming_the_field(change, key):
    with pytest.raises(ConfigError, match=rf"\[{key}\]") as info:
        dataclasses.replace(SimulationParams(), **change)
    assert info.value.key == key


@pytest.mark.parametrize(
    ("text", "expected"),
    [("600:900", (600.0, 900.0)), (" 1.5 : 2 ", (1.5, 2.0)), ("0:1e3", (0.0, 1000.0))],
)
def test_parse_outage(text, expected):
    assert parse_outage(text) == expected


@pytest.mark.parametrize("text", ["600", "a:b", "900:600", "-1:5", "1:2:3", "5:5", "nan:4", ""])
def test_parse_outage_rejects_bad_text(text):
    with pytest.raises(ConfigError, match="outage"):
        parse_outage(text)
