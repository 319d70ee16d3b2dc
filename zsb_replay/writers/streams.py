"""The container-independent content of a flight log to be written.

The simulator produces a :class:`FlightStreams`; each container writer
(:mod:`zsb_replay.writers.ros` for MCAP / ROS 1 / ROS 2, :mod:`zsb_replay.writers.csv`)
turns it into a file with the real third-party writer. Tests build small
:class:`FlightStreams` by hand to make reader fixtures.

Message mapping used by the ROS containers:

* baro: ``sensor_msgs/FluidPressure`` on :attr:`FlightStreams.baro_topic`:
  ``fluid_pressure`` = pressure (Pa), ``variance`` = :attr:`FlightStreams.baro_pressure_var_pa2`.
* GPS: ``sensor_msgs/NavSatFix`` on :attr:`FlightStreams.gps_topic`: ``status.status`` =
  0 (STATUS_FIX) where ``gps_fix_ok`` else -1 (STATUS_NO_FIX); latitude, longitude,
  altitude; ``position_covariance`` diagonal ``[0]``, ``[4]``, ``[8]`` all = the vertical
  variance (FlightStreams carries no horizontal accuracy), ``[8]`` being the one read, and
  ``position_covariance_type`` = 2 (DIAGONAL_KNOWN) where the variance is finite, else
  0 (UNKNOWN) and zeros.
* truth (optional): ``geometry_msgs/PointStamped`` on :attr:`FlightStreams.truth_topic`:
  ``point.x`` = true height (m), ``point.y`` = true scale-factor error a, ``point.z`` =
  true bias b (m).

Header stamps are the ``*_t_ns`` arrays; the log (receive) times are the ``*_log_t_ns``
arrays (equal to the stamps when None).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["TRUTH_TOPIC", "FlightStreams"]

TRUTH_TOPIC = "/zsb_replay/truth"


@dataclass(frozen=True)
class FlightStreams:
    """Arrays to write as one log. All times int64 ns (UTC epoch), all values SI.

    Attributes:
        baro_t_ns: Baro header stamps.
        baro_pressure_pa: Static pressure (Pa).
        gps_t_ns: GPS header stamps.
        gps_alt_m: GPS altitude (m); NaN allowed where ``gps_fix_ok`` is False.
        gps_var_m2: Vertical variance (m^2); NaN = the receiver reports none.
        gps_lat_deg: Latitude (deg).
        gps_lon_deg: Longitude (deg).
        gps_fix_ok: False where the receiver reports no fix.
        truth_t_ns: Truth sample times, or None for a log without truth.
        h_true_m: True height (m).
        a_true: True scale-factor error.
        b_true_m: True bias (m).
        baro_log_t_ns: Baro receive times, or None (= stamps).
        gps_log_t_ns: GPS receive times, or None (= stamps).
        truth_log_t_ns: Truth receive times, or None (= stamps).
        baro_pressure_var_pa2: Value for FluidPressure.variance (Pa^2), 0 = unknown.
        baro_topic: Baro topic name.
        gps_topic: GPS topic name.
        truth_topic: Truth topic name.
        baro_frame_id: Header frame id of baro messages.
        gps_frame_id: Header frame id of GPS messages.
    """

    baro_t_ns: NDArray[np.int64]
    baro_pressure_pa: NDArray[np.float64]
    gps_t_ns: NDArray[np.int64]
    gps_alt_m: NDArray[np.float64]
    gps_var_m2: NDArray[np.float64]
    gps_lat_deg: NDArray[np.float64]
    gps_lon_deg: NDArray[np.float64]
    gps_fix_ok: NDArray[np.bool_]
    truth_t_ns: NDArray[np.int64] | None = None
    h_true_m: NDArray[np.float64] | None = None
    a_true: NDArray[np.float64] | None = None
    b_true_m: NDArray[np.float64] | None = None
    baro_log_t_ns: NDArray[np.int64] | None = None
    gps_log_t_ns: NDArray[np.int64] | None = None
    truth_log_t_ns: NDArray[np.int64] | None = None
    baro_pressure_var_pa2: float = 0.0
    baro_topic: str = "/baro"
    gps_topic: str = "/gps/fix"
    truth_topic: str = TRUTH_TOPIC
    baro_frame_id: str = "baro_link"
    gps_frame_id: str = "gps_link"

    @property
    def has_truth(self) -> bool:
        """Whether the streams carry the simulator's truth."""
        return self.truth_t_ns is not None
