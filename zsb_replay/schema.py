"""The tables every reader produces and everything downstream consumes.

Two layers, both plain numpy arrays (no pandas, no pyarrow, so ``inspect`` stays light):

1. :class:`SensorLog`: what a reader returns. The selected baro channel as a
   :class:`BaroSeries`, the selected GPS channel as a :class:`GpsSeries`, optional auxiliary
   series (the simulator's truth, an autopilot's own estimate), and :class:`SourceInfo`
   (file, format, channels, counts, warnings). Values are as logged, in SI units, in the
   order read; NaN marks "not in the log". Readers do *not* clean: rejecting NaN,
   non-positive pressure and no-fix samples, sorting and dropping duplicates is done once,
   for every format alike, by :func:`zsb_replay.align.align`.

2. The aligned table (:class:`zsb_replay.align.AlignedFlight`): one row per baro sample,
   every valid fix attached to the first baro row at or after its time; its columns are
   listed in :data:`ALIGNED_COLUMNS`.

The Parquet output's columns are listed in :data:`OUTPUT_COLUMNS` (name, Arrow type,
nullability, unit, meaning); :mod:`zsb_replay.output.parquet` builds its Arrow schema from
that list, so this module is the single place the contract is written.

Times are int64 nanoseconds (``*_ns``): UTC epoch nanoseconds where the log's clock is
UTC (ROS header stamps, CSV datetimes), otherwise the log's own clock (boot time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ALIGNED_COLUMNS",
    "AUX_COLUMNS",
    "ESTIMATOR_COLUMNS",
    "F64",
    "I64",
    "OUTPUT_COLUMNS",
    "AuxSeries",
    "BaroSeries",
    "ChannelInfo",
    "ColumnSpec",
    "GpsSeries",
    "SchemaError",
    "SensorLog",
    "SourceInfo",
    "validate_sensor_log",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B1 = NDArray[np.bool_]

LogFormat = Literal["mcap", "ros1", "ros2", "csv", "ulog", "dataflash", "igc"]


class SchemaError(ValueError):
    """A reader produced arrays that break the schema (a bug in the reader, not the log)."""


@dataclass(frozen=True)
class ColumnSpec:
    """One column of a documented table.

    Attributes:
        name: Column name (carries the unit as a suffix).
        dtype: Arrow type as text (``"float64"``, ``"timestamp[ns, UTC]"``,
            ``"fixed_size_list<float32>[m]"``).
        nullable: Whether the column may be null.
        unit: Unit, or ``"-"`` for dimensionless.
        meaning: One line for the README.
    """

    name: str
    dtype: str
    nullable: bool
    unit: str
    meaning: str


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (topic, message name or CSV column group) of a log.

    Attributes:
        topic: Topic / message name as in the log.
        msgtype: Message type (``sensor_msgs/msg/FluidPressure``, ``BARO``, ``csv``).
        encoding: Serialisation (``cdr``, ``ros1``, ``ulog``, ``dataflash``, ``csv``).
        count: Number of messages.
        t_start_ns: First message time (ns), or None if unknown.
        t_end_ns: Last message time (ns), or None if unknown.
        role: ``"baro"``, ``"gps"``, ``"truth"``, ``"aux"`` or None when not usable as-is.
        interval_ns: Median interval between consecutive messages (ns), where the reader
            knows every message's time (DataFlash, ULog), else None.
    """

    topic: str
    msgtype: str
    encoding: str
    count: int
    t_start_ns: int | None = None
    t_end_ns: int | None = None
    role: str | None = None
    interval_ns: int | None = None

    @property
    def rate_hz(self) -> float | None:
        """Message rate (Hz) over the steady part, or None if it cannot be computed.

        With :attr:`interval_ns` it is one over the median interval, which a burst of
        messages at start-up or a pause does not move; else the mean over the span.
        """
        if self.t_start_ns is None or self.t_end_ns is None or self.count < 2:
            return None
        span_ns = self.t_end_ns - self.t_start_ns
        if self.interval_ns is not None and self.interval_ns > 0 and not self.bursty:
            return 1e9 / self.interval_ns
        return (self.count - 1) / (span_ns * 1e-9) if span_ns > 0 else None

    @property
    def bursty(self) -> bool:
        """Whether the messages come in bursts.

        True when the median interval is below a tenth of the mean (a parameter dump, a
        status block sent every few seconds); :attr:`rate_hz` is then the mean rate.
        """
        if self.interval_ns is None or self.t_start_ns is None or self.t_end_ns is None:
            return False
        if self.count < 2:
            return False
        mean_ns = (self.t_end_ns - self.t_start_ns) / (self.count - 1)
        return self.interval_ns * 10 < mean_ns

    @property
    def span_s(self) -> float | None:
        """Time from the first to the last message (s), or None if unknown."""
        if self.t_start_ns is None or self.t_end_ns is None:
            return None
        return (self.t_end_ns - self.t_start_ns) * 1e-9

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view (with the rate)."""
        return {
            "topic": self.topic,
            "msgtype": self.msgtype,
            "encoding": self.encoding,
            "count": self.count,
            "t_start_ns": self.t_start_ns,
            "t_end_ns": self.t_end_ns,
            "rate_hz": self.rate_hz,
            "interval_ns": self.interval_ns,
            "role": self.role,
        }


@dataclass(frozen=True)
class BaroSeries:
    """The selected barometer channel, as logged (not yet cleaned or sorted).

    Attributes:
        t_ns: Sample times (int64 ns).
        alt_m: Baro altitude (m) where the log carries one, NaN where it carries only
            pressure (the ISA altitude is then computed from ``pressure_pa``).
        pressure_pa: Static pressure (Pa), or None when the channel has no pressure.
        relative: True when ``alt_m`` is relative to a ground datum (ArduPilot
            ``BARO.Alt``) rather than a pressure altitude above the ISA reference.
    """

    t_ns: I64
    alt_m: F64
    pressure_pa: F64 | None = None
    relative: bool = False

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class GpsSeries:
    """The selected GPS channel, as logged (not yet cleaned or sorted).

    Attributes:
        t_ns: Fix times (int64 ns).
        alt_m: Altitude (m, MSL or ellipsoid as the receiver gives it).
        var_m2: Vertical variance (m^2) from the fix itself; NaN where it has none.
        lat_deg: Latitude (deg), NaN where the log has no horizontal position.
        lon_deg: Longitude (deg), NaN where the log has no horizontal position.
        fix_ok: False for messages that say there is no (3D) fix.
    """

    t_ns: I64
    alt_m: F64
    var_m2: F64
    lat_deg: F64
    lon_deg: F64
    fix_ok: B1

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class AuxSeries:
    """An extra time series carried to the output, interpolated to the baro times.

    Attributes:
        t_ns: Sample times (int64 ns).
        values: Values (float64), in the unit the output column name says.
        interpolate: Linear interpolation if True, previous-sample hold if False.
    """

    t_ns: I64
    values: F64
    interpolate: bool = True


@dataclass
class SourceInfo:
    """Where the data came from and what happened while reading it.

    Attributes:
        path: The log path as given.
        format: One of ``mcap``, ``ros1``, ``ros2``, ``csv``, ``ulog``, ``dataflash``.
        channels: Every channel found.
        baro_channel: The channel the baro series came from.
        gps_channel: The channel the GPS series came from.
        selection: Why those channels were chosen (human-readable lines).
        time_source: ``header`` or ``log``; ``file`` where the format has one clock;
            ``mixed`` when the baro and GPS channels ended up on different clocks (a
            header-less type beside a stamped one; a warning says so).
        time_is_utc: Whether the times are UTC epoch times (else the log's own clock).
        completeness: Share of the file's bytes that were read (1.0 for a whole file).
        counts: Reader-level counts (``decode_errors``, ``no_timestamp`` ...).
        warnings: Recoverable problems met while reading.
        sha256: Hex digest of the file's bytes (filled in by the pipeline).
        header: Facts from the file's own header where the format has one (IGC: logger,
            glider, pilot, altitude datums ``HFALG``/``HFALP``), by name.
    """

    path: str
    format: str
    channels: list[ChannelInfo] = field(default_factory=list)
    baro_channel: ChannelInfo | None = None
    gps_channel: ChannelInfo | None = None
    selection: list[str] = field(default_factory=list)
    time_source: str = "header"
    time_is_utc: bool = True
    completeness: float = 1.0
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    sha256: str | None = None
    header: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view for the Parquet metadata."""
        return {
            "path": self.path,
            "format": self.format,
            "sha256": self.sha256,
            "baro_channel": self.baro_channel.to_dict() if self.baro_channel else None,
            "gps_channel": self.gps_channel.to_dict() if self.gps_channel else None,
            "selection": list(self.selection),
            "time_source": self.time_source,
            "time_is_utc": self.time_is_utc,
            "completeness": self.completeness,
            "channels": [c.to_dict() for c in self.channels],
            "header": dict(self.header),
        }


@dataclass
class SensorLog:
    """What every reader returns: the selected channels' raw series and their source.

    Attributes:
        baro: The barometer series.
        gps: The GPS series.
        source: File, format, channels and reading diagnostics.
        aux: Extra output columns by name (``h_true_m``, ``a_true``, ``b_true_m``,
            ``b_px4_m`` ...), interpolated to the baro times in the output.
    """

    baro: BaroSeries
    gps: GpsSeries
    source: SourceInfo
    aux: dict[str, AuxSeries] = field(default_factory=dict)


def _check_1d(name: str, arr: np.ndarray[Any, Any], dtype: type[Any], n: int) -> None:
    if not isinstance(arr, np.ndarray):
        raise SchemaError(f"{name} must be a numpy array, got {type(arr).__name__}")
    if arr.dtype != np.dtype(dtype):
        raise SchemaError(f"{name} must be {np.dtype(dtype)}, got {arr.dtype}")
    if arr.ndim != 1 or arr.shape[0] != n:
        raise SchemaError(f"{name} must be 1-D of length {n}, got shape {arr.shape}")


def validate_sensor_log(log: SensorLog) -> None:
    """Check a reader's output against the schema (dtypes, shapes).

    Raises:
        SchemaError: A column has the wrong dtype or length (a reader bug).
    """
    n = len(log.baro.t_ns)
    _check_1d("baro.t_ns", log.baro.t_ns, np.int64, n)
    _check_1d("baro.alt_m", log.baro.alt_m, np.float64, n)
    if log.baro.pressure_pa is not None:
        _check_1d("baro.pressure_pa", log.baro.pressure_pa, np.float64, n)
    g = len(log.gps.t_ns)
    _check_1d("gps.t_ns", log.gps.t_ns, np.int64, g)
    for name in ("alt_m", "var_m2", "lat_deg", "lon_deg"):
        _check_1d(f"gps.{name}", getattr(log.gps, name), np.float64, g)
    _check_1d("gps.fix_ok", log.gps.fix_ok, np.bool_, g)
    for name, aux in log.aux.items():
        k = len(aux.t_ns)
        _check_1d(f"aux[{name}].t_ns", aux.t_ns, np.int64, k)
        _check_1d(f"aux[{name}].values", aux.values, np.float64, k)


# Columns of the aligned table (zsb_replay.align.AlignedFlight.rows): one row per baro sample.
ALIGNED_COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("t_ns", "int64", False, "ns", "baro sample time, ascending, unique"),
    ColumnSpec("baro_alt_m", "float64", False, "m", "baro altitude (ISA from pressure if needed)"),
    ColumnSpec("baro_pressure_pa", "float64", True, "Pa", "pressure where logged, else NaN"),
    ColumnSpec("gps_alt_m", "float64", True, "m", "last fix attached to this row, else NaN"),
    ColumnSpec("gps_var_m2", "float64", True, "m^2", "R_ref used for that fix, else NaN"),
)

# Auxiliary output columns with a fixed meaning (readers add them to SensorLog.aux).
AUX_COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("h_true_m", "float64", True, "m", "true height (simulated logs)"),
    ColumnSpec("a_true", "float64", True, "-", "true scale-factor error (simulated logs)"),
    ColumnSpec("b_true_m", "float64", True, "m", "true bias (simulated logs)"),
)

# The Parquet contract: one row per baro sample, ascending time.
OUTPUT_COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec("timestamp", "timestamp[ns, UTC]", False, "ns", "sample time"),
    ColumnSpec("t_s", "float64", False, "s", "seconds since the first baro sample"),
    ColumnSpec("baro_alt_m", "float64", False, "m", "baro altitude as logged, or ISA altitude"),
    ColumnSpec("baro_pressure_pa", "float64", True, "Pa", "pressure where the log carries it"),
    ColumnSpec("gps_alt_m", "float64", True, "m", "the fix attached to this row"),
    ColumnSpec("gps_var_m2", "float64", True, "m^2", "the variance used as R_ref for that fix"),
    ColumnSpec("a_zsb", "float64", True, "-", "scale-factor estimate"),
    ColumnSpec(
        "a_var_zsb", "float64", True, "-", "its variance (posterior Saa + Q_a since the fix)"
    ),
    ColumnSpec("b_zsb_m", "float64", True, "m", "bias estimate"),
    ColumnSpec("b_var_zsb_m2", "float64", True, "m^2", "its variance (Sbb + Q_b since the fix)"),
    ColumnSpec("cov_ab_zsb_m", "float64", True, "m", "covariance Sab of a and b"),
    ColumnSpec("h_zsb_m", "float64", True, "m", "reference height h0 + (baro - h0 - b)/(1 + a)"),
    ColumnSpec("h_std_zsb_m", "float64", True, "m", "its 1-sigma (first-order propagation)"),
    ColumnSpec("innovation_m", "float64", True, "m", "innovation of the collapsed prior"),
    ColumnSpec("innovation_var_m2", "float64", True, "m^2", "its variance S"),
    ColumnSpec("nis", "float64", True, "-", "normalised innovation squared r^2 / S"),
    ColumnSpec("n_eff", "float64", True, "-", "effective hypotheses 1 / sum(alpha^2)"),
    ColumnSpec(
        "alpha", "fixed_size_list<float32>[m]", True, "-", "node (hypothesis) weights after fix"
    ),
    ColumnSpec(
        "alpha_a", "fixed_size_list<float32>[m]", True, "-", "each node's a (same rows as alpha)"
    ),
    ColumnSpec(
        "segment", "int32", False, "-", "segment of the log (a new one after each logger gap)"
    ),
)

# Optional columns of the estimators beside the ZSB (``--smooth``, ``--compare kf2,imm``) and
# of an autopilot's own estimate carried by the log; after the contract columns and the truth.
ESTIMATOR_COLUMNS: tuple[ColumnSpec, ...] = (
    ColumnSpec(
        "baro_correction_m", "float64", True, "m", "speed term c V^2 tuning added to the baro"
    ),
    ColumnSpec("a_smooth", "float64", True, "-", "RTS-smoothed a (--smooth)"),
    ColumnSpec("a_var_smooth", "float64", True, "-", "its variance"),
    ColumnSpec("b_smooth_m", "float64", True, "m", "smoothed b"),
    ColumnSpec("b_var_smooth_m2", "float64", True, "m^2", "its variance"),
    ColumnSpec("h_smooth_m", "float64", True, "m", "smoothed reference height"),
    ColumnSpec("h_std_smooth_m", "float64", True, "m", "its 1-sigma"),
    ColumnSpec("a_kf2", "float64", True, "-", "two-state Kalman filter a (--compare kf2)"),
    ColumnSpec("b_kf2_m", "float64", True, "m", "two-state Kalman filter b"),
    ColumnSpec("h_kf2_m", "float64", True, "m", "its reference height"),
    ColumnSpec("h_kf2_smooth_m", "float64", True, "m", "its RTS-smoothed height (with --smooth)"),
    ColumnSpec("a_imm", "float64", True, "-", "IMM (paper ref. [1]) a (--compare imm)"),
    ColumnSpec("b_imm_m", "float64", True, "m", "IMM b"),
    ColumnSpec("h_imm_m", "float64", True, "m", "its reference height"),
    ColumnSpec("b_px4_m", "float64", True, "m", "PX4's own baro bias (estimator_baro_bias)"),
    ColumnSpec("b_var_px4_m2", "float64", True, "m^2", "its variance"),
)
