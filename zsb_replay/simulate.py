"""A simulated flight from the paper's barometer error model (algorithm.md §1).

One file on purpose: the trajectory profiles and the baro and GPS error models share the
parameters of :class:`SimulationParams` and one random generator.

:func:`simulate_flight` makes a complete :class:`~zsb_replay.writers.streams.FlightStreams`
(baro pressure, GPS fixes, and the truth) that any log writer can turn into a file:

* **Trajectory**, by ``profile`` (:data:`PROFILES`). ``multirotor``: the aircraft stands
  on the ground, takes off, climbs to the cruise height, flies legs joined by turns with a
  few climbs and descents between 40 % and 150 % of the cruise height, descends and
  lands. ``glider``: an aerotow to 600 m, then hours of thermalling climbs (circling, 1-3
  m/s, to 80-100 % of ``cruise_agl_m``, the cloud base) and straight glides (sinking about
  1 m/s down to 35-60 % of it), a final glide and the landing. ``balloon``: an ascent at
  a steady rate to the burst height ``cruise_agl_m`` (35 km above the ground by default),
  then the descent under a parachute, fast in the thin air and about 5 m/s near the ground
  (v = 5 m/s exp(h / 14 km), the square root of the density ratio), drifting with the
  wind. The multirotor and glider heights are Height, horizontal speed and heading are
  interpolated between waypoints with a C2 "smootherstep", so nothing jumps; the track is
  integrated from the speed and heading in a local east-north-up frame and converted to
  WGS-84 latitude and longitude.
* **Barometer.** The scale-factor error ``a`` and bias ``b`` are random walks per baro
  sample with variance increments ``q_per_m * dl + q_per_s * dt`` (eqs. 4-7); the baro
  altitude is ``z = h0 + (1 + a) (H - h0) + b + v`` and the logged quantity is the
  pressure that the standard atmosphere maps to ``z``
  (:func:`zsb_replay.isa.isa_pressure_pa`: eq. 1 below 11 km, the layered atmosphere of
  algorithm.md §12 above), in Pa.
* **GPS.** Fixes at their own times (half a baro period after the baro grid), altitude
  ``H + w`` with a per-fix 1-sigma that wanders smoothly in [0.6, 1.6] times
  ``gps_std_m``; the fix reports that sigma squared as its vertical variance (or NaN).
  Inside an outage the receiver keeps publishing "no fix" messages with NaN altitude.
* **Truth.** ``H``, ``a`` and ``b`` at the baro times.

Everything is vectorised (no Python loop per sample): ten hours at 50 Hz baro / 10 Hz
GPS (1.8 M baro samples) takes well under a second or two. The same parameters and seed
give identical arrays.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from .config import IsaConfig, ProcessNoiseConfig
from .errors import ConfigError
from .isa import isa_pressure_pa
from .writers.streams import FlightStreams

__all__ = [
    "PROFILES",
    "SimulatedFlight",
    "SimulationParams",
    "parse_outage",
    "profile_defaults",
    "simulate_flight",
]

logger = logging.getLogger(__name__)

F64 = NDArray[np.float64]

_DEFAULT_Q = ProcessNoiseConfig()

# WGS-84 ellipsoid.
_WGS84_A_M = 6_378_137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)

# Flight-shape constants (nominal values; shortened proportionally for short flights).
_GROUND_S = 5.0  # s on the ground before take-off and after landing
_CLIMB_M_S = 3.0  # nominal climb rate after take-off
_DESCENT_M_S = 2.0  # nominal descent rate before landing
_LEVEL_CHANGE_M_S = 2.5  # nominal rate of the cruise climbs and descents
_LEVEL_CHANGE_ACC_M_S2 = 0.5  # peak vertical acceleration of the cruise level changes
_TURN_DEG_S = 15.0  # nominal turn rate
_LEVEL_MIN, _LEVEL_MAX = 0.4, 1.5  # cruise levels, as a share of cruise_agl_m
_MAX_ALTITUDE_M = 80_000.0  # the layered standard atmosphere holds to 86 km

#: Flight profiles of :func:`simulate_flight`.
PROFILES = ("multirotor", "glider", "balloon")

# Glider: aerotow, thermals and glides.
_TOW_AGL_M = 600.0
_TOW_M_S = 3.0
_THERMAL_TURN_S = 25.0  # one circle
_GLIDE_SINK_M_S = 1.0
_FINAL_SINK_M_S = 1.2
# Balloon: descent speed 5 m/s exp(h / 14 km) (parachute in air of density exp(-h / 7 km)).
_CHUTE_M_S = 5.0
_CHUTE_SCALE_M = 14_000.0


def profile_defaults(profile: str) -> dict[str, float]:
    """The flight-shape parameters a profile starts from (the CLI's defaults).

    Returns:
        ``duration_s``, ``baro_rate_hz``, ``gps_rate_hz``, ``ground_alt_m``,
        ``cruise_agl_m`` and ``speed_m_s``.

    Raises:
        ConfigError: Unknown profile.
    """
    if profile == "glider":  # a 4-hour cross-country flight, IGC-like 1 s fixes
        return {
            "duration_s": 14_400.0,
            "baro_rate_hz": 1.0,
            "gps_rate_hz": 1.0,
            "ground_alt_m": 300.0,
            "cruise_agl_m": 1_800.0,
            "speed_m_s": 28.0,
        }
    if profile == "balloon":  # 35 km burst: about 2 h up at 5 m/s, 45 min down
        return {
            "duration_s": 10_000.0,
            "baro_rate_hz": 1.0,
            "gps_rate_hz": 1.0,
            "ground_alt_m": 200.0,
            "cruise_agl_m": 34_800.0,
            "speed_m_s": 15.0,
        }
    if profile == "multirotor":
        return {
            "duration_s": 600.0,
            "baro_rate_hz": 20.0,
            "gps_rate_hz": 5.0,
            "ground_alt_m": 450.0,
            "cruise_agl_m": 120.0,
            "speed_m_s": 12.0,
        }
    raise ConfigError(f"unknown profile {profile!r}; use {', '.join(PROFILES)}", key="profile")


_GPS_PHASE = 0.5  # GPS fixes fall this share of a baro period after the baro grid


@dataclass(frozen=True)
class SimulationParams:
    """Parameters of a simulated flight.

    Attributes:
        duration_s: Flight (log) duration (s).
        baro_rate_hz: Barometer sample rate (Hz).
        gps_rate_hz: GPS fix rate (Hz).
        start_time_ns: UTC epoch time of the first baro sample (ns).
        lat0_deg: Latitude of the take-off point (deg).
        lon0_deg: Longitude of the take-off point (deg).
        ground_alt_m: MSL altitude of the take-off point (m).
        cruise_agl_m: Cruise height above the take-off point (m).
        speed_m_s: Horizontal cruise speed (m/s).
        a0: Initial true scale-factor error (dimensionless; 0.01 is about +3 K).
        b0_m: Initial true bias (m), for example a QNH or datum offset.
        q_a_per_m: Variance of a added per metre flown horizontally (1/m).
        q_a_per_s: Variance of a added per second (1/s).
        q_b_per_m: Variance of b added per metre flown horizontally (m^2/m).
        q_b_per_s: Variance of b added per second (m^2/s).
        baro_noise_m: 1-sigma white noise of the baro altitude (m).
        gps_std_m: Typical GPS vertical 1-sigma (m); the per-fix sigma wanders in
            [0.6, 1.6] times this and is what the fix reports.
        gps_reports_variance: Whether fixes carry their vertical variance (False: NaN,
            a receiver that reports none).
        gps_tau_s: Time constant of the correlated part of the GPS error (s).
        gps_correlated_share: Share of the GPS error variance that is correlated (first-order
            Gauss-Markov with ``gps_tau_s``), in [0, 1]; the rest is white. 0 (the default)
            is white GPS noise, as the paper simulates; real receivers show 0.7-0.9 with
            tau of 10-600 s (README, "Correlated GPS error").
        outages: ``(start_s, end_s)`` intervals (s since the start) without a fix.
        h0_m: Altitude the baro scale is referenced to (m; 0 = ISA pressure altitude).
        baro_latency_s: Log (receive) time minus header stamp of baro messages (s).
        gps_latency_s: Log (receive) time minus header stamp of GPS messages (s).
        profile: Flight shape, one of :data:`PROFILES` (``cruise_agl_m`` is the cruise
            height, the glider's cloud base or the balloon's burst height above the
            ground; :func:`profile_defaults` gives each profile's usual values).

    Raises:
        ConfigError: A value is impossible; the error's key names the field.
    """

    duration_s: float = 600.0
    baro_rate_hz: float = 20.0
    gps_rate_hz: float = 5.0
    start_time_ns: int = 1_700_000_000_000_000_000
    lat0_deg: float = 47.3977
    lon0_deg: float = 8.5456
    ground_alt_m: float = 450.0
    cruise_agl_m: float = 120.0
    speed_m_s: float = 12.0
    a0: float = 0.01
    b0_m: float = 12.0
    q_a_per_m: float = _DEFAULT_Q.q_a_per_m
    q_a_per_s: float = _DEFAULT_Q.q_a_per_s
    q_b_per_m: float = _DEFAULT_Q.q_b_per_m
    q_b_per_s: float = _DEFAULT_Q.q_b_per_s
    baro_noise_m: float = 0.5
    gps_std_m: float = 2.5
    gps_reports_variance: bool = True
    gps_tau_s: float = 30.0
    gps_correlated_share: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    h0_m: float = 0.0
    baro_latency_s: float = 0.002
    gps_latency_s: float = 0.08
    profile: str = "multirotor"

    def __post_init__(self) -> None:
        """Validate every field (see the class docstring)."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("outages", "gps_reports_variance", "start_time_ns", "profile"):
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"must be a number, got {value!r}", key=f.name)
            if not math.isfinite(value):
                raise ConfigError(f"must be finite, got {value!r}", key=f.name)
        if not isinstance(self.gps_reports_variance, bool):
            raise ConfigError(
                f"must be true or false, got {self.gps_reports_variance!r}",
                key="gps_reports_variance",
            )
        if isinstance(self.start_time_ns, bool) or not isinstance(self.start_time_ns, int):
            raise ConfigError(
                f"must be an integer (ns), got {self.start_time_ns!r}", key="start_time_ns"
            )
        if not 0 <= self.start_time_ns < 2**62:
            raise ConfigError(
                f"must be a UTC epoch time in ns between 0 and 2^62, got {self.start_time_ns}",
                key="start_time_ns",
            )
        for name in ("duration_s", "baro_rate_hz", "gps_rate_hz"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"must be positive, got {getattr(self, name)}", key=name)
        if self.duration_s * self.baro_rate_hz > 1e9:
            raise ConfigError(
                f"{self.duration_s} s at {self.baro_rate_hz} Hz is more than 1e9 baro "
                "samples; shorten the flight or lower the rate",
                key="duration_s",
            )
        if not -89.0 <= self.lat0_deg <= 89.0:
            raise ConfigError(f"must be within [-89, 89] deg, got {self.lat0_deg}", key="lat0_deg")
        if not -180.0 <= self.lon0_deg <= 180.0:
            raise ConfigError(
                f"must be within [-180, 180] deg, got {self.lon0_deg}", key="lon0_deg"
            )
        for name in (
            "cruise_agl_m",
            "speed_m_s",
            "q_a_per_m",
            "q_a_per_s",
            "q_b_per_m",
            "q_b_per_s",
            "baro_noise_m",
            "gps_std_m",
            "baro_latency_s",
            "gps_latency_s",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"cannot be negative, got {getattr(self, name)}", key=name)
        if not self.a0 > -1.0:
            raise ConfigError(f"must be above -1 (1 + a > 0), got {self.a0}", key="a0")
        if not self.gps_tau_s > 0.0:
            raise ConfigError(f"must be positive, got {self.gps_tau_s}", key="gps_tau_s")
        if not 0.0 <= self.gps_correlated_share <= 1.0:
            raise ConfigError(
                f"must be in [0, 1], got {self.gps_correlated_share}", key="gps_correlated_share"
            )
        if self.profile not in PROFILES:
            raise ConfigError(
                f"unknown profile {self.profile!r}; use {', '.join(PROFILES)}", key="profile"
            )
        share = _LEVEL_MAX if self.profile == "multirotor" else 1.0
        top_m = self.ground_alt_m + share * self.cruise_agl_m
        if top_m > _MAX_ALTITUDE_M or self.ground_alt_m < -1000.0:
            raise ConfigError(
                f"the flight would reach {self.ground_alt_m} to {top_m} m; keep it between "
                f"-1000 m and {_MAX_ALTITUDE_M:.0f} m (the layered standard atmosphere), "
                + (
                    f"counting cruise levels up to {_LEVEL_MAX} x cruise_agl_m" if share > 1 else ""
                ),
                key="ground_alt_m" if self.ground_alt_m < -1000.0 else "cruise_agl_m",
            )
        if self.profile == "balloon" and _balloon_ascent_s(self) <= 0:
            raise ConfigError(
                f"{self.duration_s} s is too short for a balloon to {self.cruise_agl_m} m and "
                f"its descent ({_balloon_descent_s(self.cruise_agl_m):.0f} s); lengthen it",
                key="duration_s",
            )
        if not isinstance(self.outages, tuple):
            raise ConfigError("must be a tuple of (start_s, end_s) pairs", key="outages")
        for outage in self.outages:
            if (
                not isinstance(outage, tuple)
                or len(outage) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in outage)
            ):
                raise ConfigError(
                    f"each outage is a (start_s, end_s) pair of numbers, got {outage!r}",
                    key="outages",
                )
            start_s, end_s = outage
            if not 0.0 <= start_s < end_s <= self.duration_s:
                raise ConfigError(
                    f"outage {start_s}:{end_s} must satisfy 0 <= start < end <= duration "
                    f"({self.duration_s} s)",
                    key="outages",
                )


@dataclass(frozen=True)
class SimulatedFlight:
    """A simulated flight.

    Attributes:
        streams: The arrays to write as a log, truth included.
        params: The parameters it was made with.
        seed: The random seed it was made with.
    """

    streams: FlightStreams
    params: SimulationParams
    seed: int


def parse_outage(text: str) -> tuple[float, float]:
    """Parse an outage interval written ``START:END`` in seconds (``"600:900"``).

    Args:
        text: The interval, seconds since the start of the flight.

    Returns:
        ``(start_s, end_s)``.

    Raises:
        ConfigError: Not two numbers separated by a colon, negative, or start >= end.
    """
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError(
            f"outage {text!r} must be START:END in seconds, for example 600:900", key="--outage"
        )
    try:
        start_s, end_s = float(parts[0].strip()), float(parts[1].strip())
    except ValueError:
        raise ConfigError(
            f"outage {text!r} must be START:END in seconds, for example 600:900", key="--outage"
        ) from None
    if not (math.isfinite(start_s) and math.isfinite(end_s)):
        raise ConfigError(f"outage {text!r} must have finite times", key="--outage")
    if start_s < 0 or not start_s < end_s:
        raise ConfigError(
            f"outage {text!r} needs 0 <= START < END (seconds since the start)", key="--outage"
        )
    return start_s, end_s


def _ar1(u: F64, phi: float, block: int) -> F64:
    """y_0 = u_0, y_k = phi y_(k-1) + u_k, vectorised one block at a time.

    Within a block y_i = phi^i (y_prev phi + cumsum(u_j phi^-j)); ``block`` keeps phi^-block
    far from overflow (the caller chooses it so that block * dt / tau <= 50).
    """
    n = u.size
    out = np.empty(n, dtype=np.float64)
    prev = 0.0
    for start in range(0, n, block):  # one iteration per block of samples
        seg = u[start : start + block]
        j = np.arange(seg.size, dtype=np.float64)
        y = phi**j * (prev * phi + np.cumsum(seg * phi**-j))
        out[start : start + seg.size] = y
        prev = float(y[-1])
    return out


def _sample_count(span_s: float, rate_hz: float) -> int:
    """Number of samples k >= 0 with k / rate < span (at least 1)."""
    return max(1, math.ceil(span_s * rate_hz - 1e-9))


def _smootherstep_interp(t_s: F64, knots_s: F64, values: F64) -> F64:
    """Interpolate between knots with the C2 smootherstep ``u^3 (10 - 15 u + 6 u^2)``.

    The result passes through every knot with zero first and second derivative there,
    so a height profile built from it has no steps and no jumps in vertical speed.

    Args:
        t_s: Evaluation times (s), any order.
        knots_s: Strictly increasing knot times (s).
        values: Values at the knots.

    Returns:
        Interpolated values; constant beyond the first and last knot.
    """
    idx = np.clip(np.searchsorted(knots_s, t_s, side="right") - 1, 0, knots_s.shape[0] - 2)
    t_a = knots_s[idx]
    span = knots_s[idx + 1] - t_a
    u = np.clip((t_s - t_a) / span, 0.0, 1.0)
    s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    v_a = values[idx]
    return np.asarray(v_a + s * (values[idx + 1] - v_a), dtype=np.float64)


def _dedupe_knots(knots_s: list[float], values: list[float]) -> tuple[F64, F64]:
    """Drop knots that do not advance in time (keeps the later value)."""
    t = np.asarray(knots_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    keep = np.ones(t.shape[0], dtype=bool)
    keep[:-1] = np.diff(t) > 1e-9
    return t[keep], v[keep]


@dataclass(frozen=True)
class _Profile:
    """Waypoint knots of the flight: height above take-off, speed share and heading.

    ``agl_fn``, where set, gives the height above take-off (m) at any times (s) instead
    of the smootherstep through the height knots (the balloon's steady ascent).
    """

    agl_knots_s: F64
    agl_m: F64
    speed_knots_s: F64
    speed_share: F64
    heading_knots_s: F64
    heading_rad: F64
    agl_fn: Callable[[F64], F64] | None = None

    def agl(self, t_s: F64) -> F64:
        """Height above take-off (m) at times ``t_s`` (s)."""
        if self.agl_fn is not None:
            return self.agl_fn(t_s)
        return _smootherstep_interp(t_s, self.agl_knots_s, self.agl_m)


def _make_profile(params: SimulationParams, rng: np.random.Generator) -> _Profile:
    """The waypoints of the flight, by ``params.profile``."""
    if params.profile == "glider":
        return _glider_profile(params, rng)
    if params.profile == "balloon":
        return _balloon_profile(params, rng)
    return _multirotor_profile(params, rng)


def _balloon_descent_s(burst_agl_m: float) -> float:
    """Time (s) under the parachute from ``burst_agl_m`` to the ground."""
    return _CHUTE_SCALE_M / _CHUTE_M_S * (1.0 - math.exp(-burst_agl_m / _CHUTE_SCALE_M))


def _balloon_ascent_s(params: SimulationParams) -> float:
    """Time (s) of the balloon's ascent: what the flight leaves after ground and descent."""
    ground_s = min(_GROUND_S * 12, 0.02 * params.duration_s)
    return params.duration_s - 2.0 * ground_s - _balloon_descent_s(params.cruise_agl_m)


def _balloon_profile(params: SimulationParams, rng: np.random.Generator) -> _Profile:
    """Steady ascent to the burst height, parachute descent, drifting with the wind."""
    total_s = params.duration_s
    top = params.cruise_agl_m
    ground_s = min(_GROUND_S * 12, 0.02 * total_s)
    ascent_s = _balloon_ascent_s(params)
    burst_s = ground_s + ascent_s
    rate = top / ascent_s
    ease_s = min(30.0, 0.1 * ascent_s)  # the launch: 0 to the ascent rate in ease_s

    def agl(t_s: F64) -> F64:
        t = np.asarray(t_s, dtype=np.float64)
        up = np.clip(t - ground_s, 0.0, ascent_s)
        # Ascent: rate * (up - ease/2) after the easing, quadratic during it.
        h_up = np.where(up < ease_s, rate * up * up / (2.0 * ease_s), rate * (up - 0.5 * ease_s))
        h_up = h_up * top / (rate * (ascent_s - 0.5 * ease_s))  # exactly top at the burst
        # Descent: dh/dt = -v0 exp(h / L) => h = -L ln(exp(-H/L) + v0 (t - t_b) / L).
        down = np.clip(t - burst_s, 0.0, None)
        arg = math.exp(-top / _CHUTE_SCALE_M) + _CHUTE_M_S * down / _CHUTE_SCALE_M
        h_down = np.maximum(-_CHUTE_SCALE_M * np.log(np.minimum(arg, 1.0)), 0.0)
        out: F64 = np.where(t <= burst_s, h_up, h_down)
        return out

    speed_knots_s, speed_share = _dedupe_knots(
        [0.0, ground_s, ground_s + 120.0, total_s - ground_s, total_s],
        [0.0, 0.0, 1.0, 1.0, 0.0],
    )
    # The wind turns with height and time: a new direction every 20-40 minutes.
    n = max(2, int(total_s / 1800.0) + 2)
    h_knots = np.linspace(0.0, total_s, n)
    h_values = np.radians(rng.uniform(0.0, 360.0) + np.cumsum(rng.uniform(-60.0, 60.0, n)))
    return _Profile(
        agl_knots_s=np.array([0.0, total_s]),
        agl_m=np.array([0.0, 0.0]),
        speed_knots_s=speed_knots_s,
        speed_share=speed_share,
        heading_knots_s=h_knots,
        heading_rad=h_values,
        agl_fn=agl,
    )


def _glider_profile(params: SimulationParams, rng: np.random.Generator) -> _Profile:
    """Aerotow, then thermals (circling climbs) and glides, a final glide and the landing."""
    total_s = params.duration_s
    base = params.cruise_agl_m  # cloud base above the airfield
    ground_s = min(_GROUND_S * 12, 0.02 * total_s)
    land_s = total_s - ground_s
    tow_m = min(_TOW_AGL_M, base)
    t, h = ground_s, 0.0
    knots, heights = [0.0, ground_s], [0.0, 0.0]
    s_knots, s_share = [0.0, ground_s], [0.0, 0.0]
    head_t, head = [0.0], [float(rng.uniform(0.0, 2.0 * math.pi))]
    if tow_m > 0 and t + tow_m / _TOW_M_S + tow_m / _FINAL_SINK_M_S < land_s:
        t += tow_m / _TOW_M_S
        h = tow_m
        knots.append(t)
        heights.append(h)
        s_knots.append(t)
        s_share.append(0.9)
        head_t.append(t)
        head.append(head[-1])
    while True:
        # A thermal: circling at 1-3 m/s up to 80-100 % of the cloud base ...
        top = max(float(rng.uniform(0.8, 1.0)) * base, h)
        climb_s = (top - h) / float(rng.uniform(1.0, 3.0))
        if t + climb_s + top / _FINAL_SINK_M_S > land_s:
            climb_s = max(land_s - t - top / _FINAL_SINK_M_S, 0.0)
        if climb_s < 60.0:
            break
        t += climb_s
        h = top
        turns = max(1, round(climb_s / _THERMAL_TURN_S)) * float(rng.choice([-1.0, 1.0]))
        knots.append(t)
        heights.append(h)
        s_knots.append(t)
        s_share.append(0.85)
        head_t.append(t)
        head.append(head[-1] + 2.0 * math.pi * turns)
        # ... then a straight glide, sinking about 1 m/s, down to 35-60 % of it.
        low = float(rng.uniform(0.35, 0.6)) * base
        glide_s = max(h - low, 0.0) / (_GLIDE_SINK_M_S * float(rng.uniform(0.8, 1.2)))
        if t + glide_s + low / _FINAL_SINK_M_S > land_s:
            break
        t += glide_s
        h = low
        knots.append(t)
        heights.append(h)
        s_knots.append(t)
        s_share.append(1.0)
        head_t.append(t)
        head.append(head[-1] + math.radians(float(rng.uniform(-40.0, 40.0))))
    knots += [land_s, total_s]
    heights += [0.0, 0.0]
    s_knots += [land_s, total_s]
    s_share += [0.0, 0.0]
    head_t.append(total_s)
    head.append(head[-1])
    agl_knots_s, agl_m = _dedupe_knots(knots, heights)
    speed_knots_s, speed_share = _dedupe_knots(s_knots, s_share)
    heading_knots_s, heading_rad = _dedupe_knots(head_t, head)
    return _Profile(
        agl_knots_s=agl_knots_s,
        agl_m=agl_m,
        speed_knots_s=speed_knots_s,
        speed_share=speed_share,
        heading_knots_s=heading_knots_s,
        heading_rad=heading_rad,
    )


def _multirotor_profile(params: SimulationParams, rng: np.random.Generator) -> _Profile:
    """Draw the waypoints of take-off, cruise levels, turns, descent and landing."""
    total_s = params.duration_s
    agl = params.cruise_agl_m
    ground_s = min(_GROUND_S, 0.02 * total_s)
    climb_s = min(agl / _CLIMB_M_S, 0.25 * total_s) if agl > 0 else 0.0
    descent_s = min(agl / _DESCENT_M_S, 0.25 * total_s) if agl > 0 else 0.0
    cruise_start_s = ground_s + climb_s
    cruise_end_s = total_s - ground_s - descent_s
    cruise_s = max(cruise_end_s - cruise_start_s, 0.0)

    # Cruise: segments at different levels, joined by climbs and descents.
    segment_s = min(max(total_s / 6.0, 60.0), 300.0)
    n_segments = max(1, round(cruise_s / segment_s))
    levels = np.empty(n_segments, dtype=np.float64)
    levels[0] = agl
    levels[1:] = rng.uniform(_LEVEL_MIN, _LEVEL_MAX, n_segments - 1) * agl
    seg_len_s = cruise_s / n_segments
    knots = [0.0, ground_s, cruise_start_s]
    heights = [0.0, 0.0, agl]
    for i in range(1, n_segments):  # one iteration per cruise segment, not per sample
        seg_start_s = cruise_start_s + i * seg_len_s
        dh_m = abs(float(levels[i] - levels[i - 1]))
        # Long enough for the rate and for the smootherstep's peak acceleration,
        # 5.77 dh / T^2, to stay below _LEVEL_CHANGE_ACC_M_S2.
        change_s = max(dh_m / _LEVEL_CHANGE_M_S, math.sqrt(5.78 * dh_m / _LEVEL_CHANGE_ACC_M_S2))
        change_s = min(change_s, 0.5 * seg_len_s)
        knots += [seg_start_s, seg_start_s + change_s]
        heights += [float(levels[i - 1]), float(levels[i])]
    knots += [cruise_end_s, total_s - ground_s, total_s]
    heights += [float(levels[-1]), 0.0, 0.0]
    agl_knots_s, agl_m = _dedupe_knots(knots, heights)

    speed_knots_s, speed_share = _dedupe_knots(
        [
            0.0,
            ground_s,
            ground_s + 0.5 * climb_s,
            cruise_end_s + 0.5 * descent_s,
            total_s - ground_s,
            total_s,
        ],
        [0.0, 0.0, 1.0, 1.0, 0.0, 0.0],
    )

    # Legs: straight lines joined by turns of 30-150 degrees either way.
    leg_mean_s = min(120.0, max(total_s / 5.0, 1.0))
    n_max = int(total_s / (0.5 * leg_mean_s)) + 2
    leg_s = rng.uniform(0.5, 1.5, n_max) * leg_mean_s
    leg_start_s = np.concatenate([[0.0], np.cumsum(leg_s)[:-1]])
    n_legs = int(np.searchsorted(leg_start_s, total_s, side="left"))
    leg_start_s = leg_start_s[:n_legs]
    turns_deg = rng.uniform(30.0, 150.0, n_legs) * rng.choice([-1.0, 1.0], n_legs)
    turns_deg[0] = rng.uniform(0.0, 360.0)  # initial heading
    heading_deg = np.cumsum(turns_deg)
    turn_s = np.minimum(np.abs(turns_deg) / _TURN_DEG_S, 0.5 * leg_s[:n_legs])
    h_knots = np.empty(2 * n_legs - 1, dtype=np.float64)
    h_values = np.empty(2 * n_legs - 1, dtype=np.float64)
    h_knots[0], h_values[0] = 0.0, heading_deg[0]
    h_knots[1::2], h_values[1::2] = leg_start_s[1:], heading_deg[:-1]
    h_knots[2::2], h_values[2::2] = leg_start_s[1:] + turn_s[1:], heading_deg[1:]
    if h_knots.shape[0] == 1:
        h_knots = np.array([0.0, total_s])
        h_values = np.array([heading_deg[0], heading_deg[0]])
    heading_knots_s, heading_rad = _dedupe_knots(h_knots.tolist(), np.radians(h_values).tolist())
    return _Profile(
        agl_knots_s=agl_knots_s,
        agl_m=agl_m,
        speed_knots_s=speed_knots_s,
        speed_share=speed_share,
        heading_knots_s=heading_knots_s,
        heading_rad=heading_rad,
    )


def _enu_to_geodetic(
    east_m: F64, north_m: F64, up_m: F64, *, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[F64, F64]:
    """Local east-north-up offsets to WGS-84 latitude and longitude (deg).

    Goes through Earth-centred Earth-fixed coordinates; the geodetic latitude is found
    by fixed-point iteration (converges to far below a micro-degree in five steps).
    """
    lat0 = math.radians(lat0_deg)
    lon0 = math.radians(lon0_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_lon0, cos_lon0 = math.sin(lon0), math.cos(lon0)
    n0 = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * sin_lat0**2)
    x0 = (n0 + h0_m) * cos_lat0 * cos_lon0
    y0 = (n0 + h0_m) * cos_lat0 * sin_lon0
    z0 = (n0 * (1.0 - _WGS84_E2) + h0_m) * sin_lat0
    x = x0 - sin_lon0 * east_m - sin_lat0 * cos_lon0 * north_m + cos_lat0 * cos_lon0 * up_m
    y = y0 + cos_lon0 * east_m - sin_lat0 * sin_lon0 * north_m + cos_lat0 * sin_lon0 * up_m
    z = z0 + cos_lat0 * north_m + sin_lat0 * up_m
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _WGS84_E2))
    for _ in range(5):
        sin_lat = np.sin(lat)
        n = _WGS84_A_M / np.sqrt(1.0 - _WGS84_E2 * sin_lat * sin_lat)
        lat = np.arctan2(z + _WGS84_E2 * n * sin_lat, p)
    return np.degrees(lat), np.degrees(lon)


def simulate_flight(params: SimulationParams, seed: int = 0) -> SimulatedFlight:
    """Simulate a flight with the paper's barometer error model.

    Args:
        params: Flight and sensor parameters.
        seed: Seed of ``numpy.random.default_rng``; the same parameters and seed give
            identical arrays.

    Returns:
        The flight: streams (baro pressure in Pa, GPS fixes, truth H, a, b at the baro
        times) and the parameters and seed.
    """
    rng = np.random.default_rng(seed)
    isa = IsaConfig()
    total_s = params.duration_s

    # Time grids (ns since the start, and seconds).
    n_baro = _sample_count(total_s, params.baro_rate_hz)
    baro_rel_ns = np.rint(np.arange(n_baro, dtype=np.float64) * (1e9 / params.baro_rate_hz))
    baro_rel_ns_i = baro_rel_ns.astype(np.int64)
    gps_phase_s = _GPS_PHASE / params.baro_rate_hz
    n_gps = _sample_count(max(total_s - gps_phase_s, 0.0), params.gps_rate_hz)
    gps_rel_ns = np.rint(
        gps_phase_s * 1e9 + np.arange(n_gps, dtype=np.float64) * (1e9 / params.gps_rate_hz)
    ).astype(np.int64)
    baro_t_s: F64 = baro_rel_ns_i.astype(np.float64) * 1e-9
    gps_t_s: F64 = gps_rel_ns.astype(np.float64) * 1e-9

    # Trajectory: true height (MSL) and the horizontal track.
    profile = _make_profile(params, rng)
    h_true_m = params.ground_alt_m + profile.agl(baro_t_s)
    h_gps_m = params.ground_alt_m + profile.agl(gps_t_s)
    speed = params.speed_m_s * _smootherstep_interp(
        baro_t_s, profile.speed_knots_s, profile.speed_share
    )
    heading = _smootherstep_interp(baro_t_s, profile.heading_knots_s, profile.heading_rad)
    v_east = speed * np.sin(heading)
    v_north = speed * np.cos(heading)
    dt_s = np.diff(baro_t_s)
    east_m = np.concatenate([[0.0], np.cumsum(0.5 * (v_east[1:] + v_east[:-1]) * dt_s)])
    north_m = np.concatenate([[0.0], np.cumsum(0.5 * (v_north[1:] + v_north[:-1]) * dt_s)])
    dl_m = np.hypot(np.diff(east_m), np.diff(north_m))

    # Baro errors: random walks of a and b per baro sample, white noise v.
    q_a = params.q_a_per_m * dl_m + params.q_a_per_s * dt_s
    q_b = params.q_b_per_m * dl_m + params.q_b_per_s * dt_s
    w_a = rng.standard_normal(n_baro - 1) * np.sqrt(q_a)
    w_b = rng.standard_normal(n_baro - 1) * np.sqrt(q_b)
    a_true = params.a0 + np.concatenate([[0.0], np.cumsum(w_a)])
    b_true_m = params.b0_m + np.concatenate([[0.0], np.cumsum(w_b)])
    v_m = rng.standard_normal(n_baro) * params.baro_noise_m
    h0 = params.h0_m
    z_baro_m = h0 + (1.0 + a_true) * (h_true_m - h0) + b_true_m + v_m
    pressure_pa = isa_pressure_pa(z_baro_m, isa)

    # GPS: per-fix sigma wandering smoothly in [0.6, 1.6] x gps_std_m.
    periods_s = rng.uniform(60.0, 900.0, 3)
    phases = rng.uniform(0.0, 2.0 * math.pi, 3)
    wander = np.sin(2.0 * math.pi * gps_t_s[:, None] / periods_s + phases).mean(axis=1)
    sigma_m = params.gps_std_m * (1.1 + 0.5 * wander)
    # The error is a Gauss-Markov part (time constant gps_tau_s, a share of the variance) plus
    # white noise, as real receivers show (algorithm.md §8; README "Correlated GPS error").
    share = params.gps_correlated_share
    white_m = rng.standard_normal(n_gps)
    gps_err_m = sigma_m * white_m
    if share > 0.0:
        dt_gps_s = 1.0 / params.gps_rate_hz
        phi = math.exp(-dt_gps_s / params.gps_tau_s)
        u = rng.standard_normal(n_gps)
        u[1:] *= math.sqrt(1.0 - phi * phi)
        block = max(1, min(512, int(50.0 * params.gps_tau_s / dt_gps_s)))
        correlated_m = _ar1(u, phi, block)
        gps_err_m = sigma_m * (math.sqrt(share) * correlated_m + math.sqrt(1.0 - share) * white_m)
    gps_alt_m = h_gps_m + gps_err_m
    gps_var_m2 = sigma_m * sigma_m if params.gps_reports_variance else np.full(n_gps, np.nan)
    east_gps = np.interp(gps_t_s, baro_t_s, east_m)
    north_gps = np.interp(gps_t_s, baro_t_s, north_m)
    lat_deg, lon_deg = _enu_to_geodetic(
        east_gps,
        north_gps,
        h_gps_m - params.ground_alt_m,
        lat0_deg=params.lat0_deg,
        lon0_deg=params.lon0_deg,
        h0_m=params.ground_alt_m,
    )
    fix_ok = np.ones(n_gps, dtype=bool)
    for start_s, end_s in params.outages:  # one iteration per outage
        inside = (gps_t_s >= start_s) & (gps_t_s < end_s)
        fix_ok &= ~inside
    no_fix = ~fix_ok
    gps_alt_m[no_fix] = np.nan
    gps_var_m2 = np.where(no_fix, np.nan, gps_var_m2)
    lat_deg[no_fix] = np.nan
    lon_deg[no_fix] = np.nan

    # Pressure noise for FluidPressure.variance: dP/dz = -P g / (R T) at the ground.
    p_ground = float(isa_pressure_pa(np.array([params.ground_alt_m]), isa)[0])
    t_ground = isa.t0_k - isa.lapse_k_per_m * params.ground_alt_m
    dp_dz = p_ground * isa.g_m_per_s2 / (isa.r_j_per_kg_k * t_ground)
    baro_var_pa2 = float((params.baro_noise_m * dp_dz) ** 2)

    baro_t_ns = params.start_time_ns + baro_rel_ns_i
    gps_t_ns = params.start_time_ns + gps_rel_ns
    baro_latency_ns = round(params.baro_latency_s * 1e9)
    gps_latency_ns = round(params.gps_latency_s * 1e9)
    streams = FlightStreams(
        baro_t_ns=baro_t_ns,
        baro_pressure_pa=pressure_pa,
        gps_t_ns=gps_t_ns,
        gps_alt_m=gps_alt_m,
        gps_var_m2=np.asarray(gps_var_m2, dtype=np.float64),
        gps_lat_deg=lat_deg,
        gps_lon_deg=lon_deg,
        gps_fix_ok=fix_ok,
        truth_t_ns=baro_t_ns.copy(),
        h_true_m=h_true_m,
        a_true=a_true,
        b_true_m=b_true_m,
        baro_log_t_ns=baro_t_ns + baro_latency_ns,
        gps_log_t_ns=gps_t_ns + gps_latency_ns,
        truth_log_t_ns=None,
        baro_pressure_var_pa2=baro_var_pa2,
    )
    logger.debug(
        "simulated %d baro samples and %d fixes over %.1f s (seed %d)",
        n_baro,
        n_gps,
        total_s,
        seed,
    )
    return SimulatedFlight(streams=streams, params=params, seed=seed)
