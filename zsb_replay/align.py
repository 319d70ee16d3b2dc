"""From a reader's raw :class:`~zsb_replay.schema.SensorLog` to the time-aligned table.

One file on purpose: all the cleaning and alignment, for every format alike (listed below),
in the order it runs.

This is the one place where data are cleaned, for every format alike:

* baro: pressure-only samples are converted to ISA altitude (algorithm.md §1); samples
  with NaN, non-positive pressure or a missing value are rejected; samples are sorted by
  time; exact duplicates dropped; samples with the same time but other values keep the
  first. Everything rejected or reordered is counted and reported.
* GPS: no-fix messages and NaN altitudes are rejected; fix times are shifted back by
  ``alignment.gps_delay_s``; sorted and de-duplicated like the baro; fixes outside the
  baro's time span (or in a baro gap) cannot be interpolated and are rejected with their
  reason; R_ref is each fix's own variance where the log has one and
  ``measurement.use_gps_covariance`` is on, else ``measurement.gps_var``.
* alignment: every used fix is attached to the first baro row at or after its time (so a
  row's estimate uses only fixes up to its own time) and carries the baro altitude
  linearly interpolated to the fix's own time; several fixes may share a row (fast GPS):
  the filter uses them all, the row shows the last.
* segments: a stretch longer than ``alignment.max_gap_s`` with no baro sample at all is a
  logger gap (two flights in one file, a logger restart). It splits the log into
  segments (``row_segment``, ``fix_segment``); the pipeline restarts the filter in each
  from its first fix, and the first fix of a segment has dt = dl = 0. A logger gap is not
  a GPS outage (baro logged, no fix); both are counted apart.

The result, :class:`AlignedFlight`, is what the filter, the writers and the report use.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import Config
from .errors import DataError
from .geo import step_distances_m
from .isa import isa_altitude_m
from .schema import F64, I64, AuxSeries, SensorLog, validate_sensor_log

__all__ = ["PRESSURE_UNITS", "AlignedFlight", "align", "row_segments"]

logger = logging.getLogger(__name__)

#: Pressure units a log may really be in, with their factor to Pa.
PRESSURE_UNITS = {"pa": 1.0, "hpa": 100.0, "mbar": 100.0, "kpa": 1000.0}

#: Largest plausible |altitude| (m); beyond it the values are in the wrong unit.
MAX_PLAUSIBLE_ALT_M = 100_000.0

#: Physical bounds of a baro sample (algorithm.md §11): outside them it is corrupt.
BARO_PRESSURE_RANGE_PA = (1.0, 120000.0)
BARO_ALT_RANGE_M = (-1000.0, 60000.0)

#: A baro sample is a spike (corrupt) when it departs from the median of its
#: 2 * BARO_SPIKE_HALF_WINDOW + 1 neighbourhood by more than
#: ``alignment.max_vertical_speed_m_s`` times the time to its nearest neighbour plus this
#: floor (m; well above baro noise and gust jumps).
BARO_SPIKE_FLOOR_M = 10.0
BARO_SPIKE_HALF_WINDOW = 5
#: The same test for GPS fixes, with a floor above GPS noise and re-acquisition jumps (m):
#: a fix hundreds of metres off its neighbours (a corrupt altitude) never reaches the filter.
GPS_SPIKE_FLOOR_M = 50.0

#: The median baro altitude (after the unit conversion) must lie in this band (m), else
#: the unit is wrong (a Pa log read as hPa is tens of kilometres below sea level).
PLAUSIBLE_MEDIAN_ALT_M = (-500.0, 50000.0)

#: Time sanity, for every reader alike: the baro's sorted stamps are split into clusters at
#: gaps longer than TIME_GAP_PERIODS median periods (at least TIME_GAP_MIN_S); the largest
#: cluster is the log's bulk, and another cluster is kept only when it holds at least
#: TIME_CLUSTER_MIN distinct stamps, most of them distinct (a second flight in the same
#: file, a logger restart: ``alignment.max_gap_s`` then makes it a segment of its own).
#: Every other stamp (a corrupt one stands alone; a zeroed block repeats one stamp) is
#: rejected and counted as a time outlier, so it can never stretch the output (the rows
#: are the baro samples). GPS fixes outside
#: the kept baro span are rejected as before the first / after the last baro sample, and a
#: fix stamp so far out that the delay shift would overflow is a time outlier.
TIME_GAP_MIN_S = 60.0
TIME_GAP_PERIODS = 100.0
TIME_CLUSTER_MIN = 10

#: A fix is interpolated only between baro samples at most this far apart: the larger of
#: this many median baro periods and :data:`MIN_BARO_GAP_S`.
BARO_GAP_PERIODS = 10.0
MIN_BARO_GAP_S = 1.0


@dataclass
class AlignedFlight:
    """The time-aligned baro/GPS table: one row per baro sample, plus the fixes.

    Row arrays (length n, ascending unique ``t_ns``):

    Attributes:
        t_ns: Baro sample times (ns).
        baro_alt_m: Baro altitude as logged, or ISA altitude from pressure (m).
        baro_pressure_pa: Pressure (Pa) where the log carries it, else None.
        aux: Auxiliary columns interpolated to the rows (``h_true_m`` ...).
        fix_t_ns: Used fix times after the GPS delay shift (ns), ascending.
        fix_row: Index of the first baro row at or after each fix (non-decreasing).
        fix_baro_m: Baro altitude interpolated to each fix's time, on the filter's datum (m).
        fix_gps_alt_m: GPS altitude of each fix (m).
        fix_var_m2: R_ref used for each fix (m^2).
        fix_dt_s: Time since the previous used fix (s), 0 for the first.
        fix_dl_m: Horizontal distance since the previous used fix (m), 0 for the first.
        h0_m: Scale reference altitude h0 the filter uses (m).
        baro_datum_m: Offset added to a relative baro altitude to put it on the GPS datum
            (m); 0 for a pressure-altitude baro.
        baro_relative: Whether the log's baro altitude is relative to a ground datum.
        counts: What was read, used, rejected (by reason) and reordered; ``segments``
            (number of segments) and ``logger_gaps`` (``[start_s, end_s]`` pairs: the
            last row before each gap and the first after it, s since the first row).
        warnings: Recoverable problems, one line each.
        row_segment: Segment of each row (int32, 0, 1, ...; a new one after each logger
            gap longer than ``alignment.max_gap_s``). None means one segment.
        fix_segment: Segment of each fix (int32, non-decreasing). None means one segment.
        baro_correction_m: Per row, what the filter adds to the baro (m): the speed term
            tuning found (``pipeline.correct_speed``); None for none. ``baro_alt_m``
            stays as logged.
    """

    t_ns: I64
    baro_alt_m: F64
    baro_pressure_pa: F64 | None
    aux: dict[str, F64]
    fix_t_ns: I64
    fix_row: I64
    fix_baro_m: F64
    fix_gps_alt_m: F64
    fix_var_m2: F64
    fix_dt_s: F64
    fix_dl_m: F64
    h0_m: float
    baro_datum_m: float = 0.0
    baro_relative: bool = False
    counts: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    row_segment: NDArray[np.int32] | None = None
    fix_segment: NDArray[np.int32] | None = None
    baro_correction_m: F64 | None = None

    @property
    def segments(self) -> NDArray[np.int32]:
        """Segment of each row (zeros when the flight is one segment)."""
        if self.row_segment is None:
            return np.zeros(self.n_rows, dtype=np.int32)
        return self.row_segment

    @property
    def n_segments(self) -> int:
        """Number of segments (1 without logger gaps)."""
        return 1 if self.row_segment is None or not self.n_rows else int(self.row_segment[-1]) + 1

    def segment_bounds(self) -> list[tuple[slice, slice]]:
        """Per segment, its rows and its fixes as slices of this flight's arrays."""
        if self.n_segments == 1:
            return [(slice(0, self.n_rows), slice(0, self.n_fixes))]
        seg = self.segments
        fseg = self.fix_segment if self.fix_segment is not None else seg[self.fix_row]
        out = []
        for k in range(self.n_segments):
            r0, r1 = np.searchsorted(seg, [k, k + 1])
            f0, f1 = np.searchsorted(fseg, [k, k + 1])
            out.append((slice(int(r0), int(r1)), slice(int(f0), int(f1))))
        return out

    def segment(self, rows: slice, fixes: slice) -> AlignedFlight:
        """The part of the flight in these rows and fixes (one segment), on its own.

        Its times (``t_s``, ``fix_t_s``) count from its own first row; ``fix_row`` indexes
        its own rows.
        """
        r0 = int(rows.start)
        seg = self.segments[rows]
        return dataclasses.replace(
            self,
            t_ns=self.t_ns[rows],
            baro_alt_m=self.baro_alt_m[rows],
            baro_pressure_pa=(
                None if self.baro_pressure_pa is None else self.baro_pressure_pa[rows]
            ),
            aux={name: values[rows] for name, values in self.aux.items()},
            fix_t_ns=self.fix_t_ns[fixes],
            fix_row=self.fix_row[fixes] - r0,
            fix_baro_m=self.fix_baro_m[fixes],
            fix_gps_alt_m=self.fix_gps_alt_m[fixes],
            fix_var_m2=self.fix_var_m2[fixes],
            fix_dt_s=self.fix_dt_s[fixes],
            fix_dl_m=self.fix_dl_m[fixes],
            counts=dict(self.counts),
            warnings=list(self.warnings),
            row_segment=np.zeros(seg.shape[0], dtype=np.int32),
            fix_segment=np.zeros(self.fix_t_ns[fixes].shape[0], dtype=np.int32),
            baro_correction_m=(
                None if self.baro_correction_m is None else self.baro_correction_m[rows]
            ),
        )

    def row_gps_between(self, start: int, stop: int) -> tuple[F64, F64]:
        """The GPS shown on rows ``start:stop``: each row's last attached fix (NaN where none).

        Computed from the fixes (not held per row): (altitude (m), R_ref (m^2)).
        """
        k0, k1 = (int(k) for k in np.searchsorted(self.fix_row, [start, stop], side="left"))
        rows = self.fix_row[k0:k1]
        last = np.ones(rows.shape[0], dtype=bool)
        last[:-1] = rows[1:] != rows[:-1]
        alt = np.full(stop - start, np.nan)
        var = np.full(stop - start, np.nan)
        alt[rows[last] - start] = self.fix_gps_alt_m[k0:k1][last]
        var[rows[last] - start] = self.fix_var_m2[k0:k1][last]
        return alt, var

    @property
    def row_gps_alt_m(self) -> F64:
        """Altitude of the last fix attached to each row, NaN where none (m)."""
        return self.row_gps_between(0, self.n_rows)[0]

    @property
    def row_gps_var_m2(self) -> F64:
        """R_ref of the last fix attached to each row, NaN where none (m^2)."""
        return self.row_gps_between(0, self.n_rows)[1]

    @property
    def n_rows(self) -> int:
        """Number of baro rows."""
        return int(self.t_ns.shape[0])

    @property
    def n_fixes(self) -> int:
        """Number of fixes the filter uses."""
        return int(self.fix_t_ns.shape[0])

    @property
    def t0_ns(self) -> int:
        """Time of the first baro sample (ns)."""
        return int(self.t_ns[0])

    @property
    def t_s(self) -> F64:
        """Row times in seconds since the first baro sample."""
        t_s: F64 = (self.t_ns - self.t_ns[0]).astype(np.float64) * 1e-9
        return t_s

    @property
    def fix_t_s(self) -> F64:
        """Fix times in seconds since the first baro sample."""
        t_s: F64 = (self.fix_t_ns - self.t_ns[0]).astype(np.float64) * 1e-9
        return t_s

    @property
    def filter_baro_m(self) -> F64:
        """Row baro altitudes on the filter's datum, ``baro_correction_m`` added (m).

        A relative baro is shifted by its datum.
        """
        return self.filter_baro_between(0, self.n_rows)

    def filter_baro_between(self, start: int, stop: int) -> F64:
        """:attr:`filter_baro_m` of rows ``start:stop`` only."""
        out: F64 = self.baro_alt_m[start:stop] + self.baro_datum_m
        if self.baro_correction_m is not None:
            out = out + self.baro_correction_m[start:stop]
        return out


def _sort_dedupe(
    t_ns: I64, values: list[F64], what: str, counts: dict[str, Any], warnings: list[str]
) -> tuple[I64, list[F64]]:
    """Sort by time; drop exact duplicates; keep the first of conflicting same-time samples."""
    n = t_ns.shape[0]
    out_of_order = int(np.count_nonzero(t_ns[1:] < t_ns[:-1])) if n > 1 else 0
    if out_of_order:
        order = np.argsort(t_ns, kind="stable")
        t_ns = t_ns[order]
        values = [v[order] for v in values]
        counts[f"{what}_out_of_order"] = out_of_order
        warnings.append(
            f"{what}: {out_of_order} sample(s) were out of time order and have been sorted"
        )
    if n > 1:
        same_t = np.flatnonzero(t_ns[1:] == t_ns[:-1]) + 1
        if same_t.shape[0]:
            identical = np.ones(same_t.shape[0], dtype=bool)
            for v in values:
                a, b = v[same_t], v[same_t - 1]
                identical &= (a == b) | (np.isnan(a) & np.isnan(b))
            dup = int(np.count_nonzero(identical))
            conflict = int(same_t.shape[0] - dup)
            keep = np.ones(n, dtype=bool)
            keep[same_t] = False
            t_ns = t_ns[keep]
            values = [v[keep] for v in values]
            rejected = counts.setdefault(f"{what}_rejected", {})
            if dup:
                rejected["duplicate"] = dup
                warnings.append(f"{what}: {dup} exact duplicate sample(s) dropped")
            if conflict:
                rejected["duplicate_time"] = conflict
                warnings.append(
                    f"{what}: {conflict} sample(s) share a time stamp with another sample but "
                    "differ in value; the first of each was kept"
                )
    return t_ns, values


def time_outliers(t_ns: I64) -> np.ndarray[Any, np.dtype[np.bool_]]:
    """Which stamps lie far outside the stream's bulk (see :data:`TIME_GAP_MIN_S`).

    Args:
        t_ns: The stream's stamps (ns), in any order.

    Returns:
        A mask, True for a rejected stamp.
    """
    n = int(t_ns.shape[0])
    out = np.zeros(n, dtype=bool)
    if n < 3:
        return out
    order = np.argsort(t_ns, kind="stable")
    ts = t_ns[order].astype(np.float64)  # float: no int64 wrap-around for any stamps
    gaps = np.diff(ts)
    positive = gaps[gaps > 0]
    period_ns = float(np.median(positive)) if positive.shape[0] else 0.0
    bound_ns = max(TIME_GAP_MIN_S * 1e9, TIME_GAP_PERIODS * period_ns)
    breaks = np.flatnonzero(gaps > bound_ns)
    if breaks.shape[0] == 0:
        return out
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks + 1, [n]))
    sizes = ends - starts
    largest = int(np.argmax(sizes))
    rejected = np.zeros(n, dtype=bool)
    for c, (a, b) in enumerate(zip(starts, ends, strict=True)):
        if c == largest:
            continue
        distinct = int(np.unique(ts[a:b]).shape[0])
        if distinct >= max(TIME_CLUSTER_MIN, 0.5 * (b - a)):
            continue
        rejected[a:b] = True
    out[order] = rejected
    return out


def baro_spikes(
    t_ns: I64, alt_m: F64, max_speed_m_s: float, floor_m: float = BARO_SPIKE_FLOOR_M
) -> np.ndarray[Any, np.dtype[np.bool_]]:
    """Which baro samples are isolated spikes (corrupt), judged against their neighbourhood.

    A sample is a spike when it departs from the median of the 2k + 1 samples around it
    (k = :data:`BARO_SPIKE_HALF_WINDOW`, the window shifted inward at the ends) by more than
    ``max_speed_m_s`` times the time to its nearest neighbour plus ``floor_m``
    (:data:`BARO_SPIKE_FLOOR_M`; :data:`GPS_SPIKE_FLOOR_M` for fixes). The median
    ignores up to k bad samples in the window, so one bad sample never makes its good
    neighbours look bad; a monotone climb or descent at any speed has its own sample as
    the median and is never rejected.

    Args:
        t_ns: Sample times (ns), ascending and unique.
        alt_m: Altitudes (m), finite.
        max_speed_m_s: The vertical speed limit (m/s).
        floor_m: The allowed departure at zero time (m).

    Returns:
        A mask, True for a spike.
    """
    n = int(t_ns.shape[0])
    out = np.zeros(n, dtype=bool)
    if n < 3:
        return out
    # Only a sample far from one of its neighbours can be a spike: the median is taken for
    # those alone (a few in a clean log), not for every row.
    cand, allowed = _spike_candidates(t_ns, alt_m, max_speed_m_s, floor_m)
    if cand.shape[0] == 0:
        return out
    w = min(n, 2 * BARO_SPIKE_HALF_WINDOW + 1)
    start = np.clip(cand - BARO_SPIKE_HALF_WINDOW, 0, n - w)
    window = alt_m[start[:, None] + np.arange(w)[None, :]]
    med = np.median(window, axis=1)
    out[cand] = np.abs(alt_m[cand] - med) > allowed
    return out


#: Rows :func:`_spike_candidates` looks at in one go (its temporaries are this long).
_SPIKE_BLOCK = 1 << 16


def _spike_candidates(
    t_ns: I64, alt_m: F64, max_speed_m_s: float, floor_m: float
) -> tuple[I64, F64]:
    """The samples far from a neighbour (n >= 3), and the departure each is allowed (m).

    The allowed departure is ``max_speed_m_s`` times the time to the nearest neighbour
    plus ``floor_m``. Worked out :data:`_SPIKE_BLOCK` rows at a time (each block with one
    neighbour row on either side), so the temporaries do not grow with the log.
    """
    n = int(t_ns.shape[0])
    t0 = t_ns[0]
    cands: list[I64] = []
    allowed_at: list[F64] = []
    for i in range(0, n, _SPIKE_BLOCK):
        j = min(n, i + _SPIKE_BLOCK)
        a, b = max(i - 1, 0), min(j + 1, n)  # the block and its neighbour rows
        rel_s = (t_ns[a:b] - t0).astype(np.float64) * 1e-9
        dt = np.diff(rel_s)
        nearest = np.empty(b - a)
        nearest[0], nearest[-1] = dt[0], dt[-1]  # used only at the log's ends
        nearest[1:-1] = np.minimum(dt[:-1], dt[1:])
        allowed = max_speed_m_s * nearest + floor_m
        step = np.abs(np.diff(alt_m[a:b]))
        far = np.zeros(b - a, dtype=bool)
        far[:-1] |= step > allowed[:-1]
        far[1:] |= step > allowed[1:]
        hit = np.flatnonzero(far[i - a : j - a])
        cands.append(hit + i)
        allowed_at.append(allowed[i - a : j - a][hit])
    return np.concatenate(cands), np.concatenate(allowed_at)


def _reject_time_outliers(
    t_ns: I64, what: str, counts: dict[str, Any], warnings: list[str]
) -> np.ndarray[Any, np.dtype[np.bool_]]:
    """Mask of stamps to keep; the rest are counted (``time_outlier``) and warned about."""
    bad = time_outliers(t_ns)
    k = _count_reject(counts, what, "time_outlier", bad)
    if k:
        good = t_ns[~bad]
        lo, hi = _fmt_utc(int(good.min())), _fmt_utc(int(good.max()))
        warnings.append(
            f"{what}: {k} sample(s) with a time stamp far outside the log's bulk ({lo} to "
            f"{hi}) were rejected (a corrupt stamp)"
        )
    keep: np.ndarray[Any, np.dtype[np.bool_]] = ~bad
    return keep


def _fmt_utc(t_ns: int) -> str:
    import datetime as dt

    try:
        return dt.datetime.fromtimestamp(t_ns / 1e9, tz=dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    except (OverflowError, OSError, ValueError):
        return f"{t_ns} ns"


def _count_reject(
    counts: dict[str, Any], what: str, reason: str, mask: np.ndarray[Any, Any]
) -> int:
    k = int(np.count_nonzero(mask))
    if k:
        rejected = counts.setdefault(f"{what}_rejected", {})
        rejected[reason] = rejected.get(reason, 0) + k
    return k


def _clean_baro(
    log: SensorLog,
    config: Config,
    pressure_factor: float,
    counts: dict[str, Any],
    warnings: list[str],
) -> tuple[I64, F64, F64 | None]:
    baro = log.baro
    path = log.source.path
    topic = log.source.baro_channel.topic if log.source.baro_channel else "baro"
    n_read = len(baro)
    counts["baro_read"] = n_read
    if n_read == 0:
        raise DataError(path, f"baro channel {topic} has no samples")
    in_time = _reject_time_outliers(baro.t_ns, "baro", counts, warnings)
    pressure = baro.pressure_pa
    from_pressure = pressure is not None and bool(np.all(np.isnan(baro.alt_m)))
    if pressure is not None and pressure_factor != 1.0:
        with np.errstate(over="ignore", invalid="ignore"):
            pressure = pressure * pressure_factor
    p_lo, p_hi = BARO_PRESSURE_RANGE_PA
    if from_pressure:
        assert pressure is not None
        finite = np.isfinite(pressure)
        _count_reject(counts, "baro", "nan", ~finite & in_time)
        nonpos = finite & (pressure <= 0)
        _count_reject(counts, "baro", "non_positive_pressure", nonpos & in_time)
        keep = finite & ~nonpos & in_time
        if np.any(keep):
            p_max = float(np.max(pressure[keep]))
            if p_max < 1100.0 and pressure_factor == 1.0:
                unit = "hPa" if p_max > 110.0 else "kPa"
                raise DataError(
                    path,
                    f"baro pressure on {topic} peaks at {p_max:.6g}, which looks like {unit}, "
                    f"not Pa; if the log really is in {unit}, pass --pressure-unit {unit}",
                )
            _check_median_altitude(
                path, topic, isa_altitude_m(pressure[keep], config.isa), from_pressure=True
            )
        out_of_range = keep & ((pressure < p_lo) | (pressure > p_hi))
        _count_reject(counts, "baro", "pressure_out_of_range", out_of_range)
        keep &= ~out_of_range
        alt = np.full(n_read, np.nan)
        alt[keep] = isa_altitude_m(pressure[keep], config.isa)
    else:
        alt = baro.alt_m
        finite = np.isfinite(alt)
        _count_reject(counts, "baro", "nan", ~finite & in_time)
        keep = finite & in_time
        if pressure is not None:
            with np.errstate(invalid="ignore"):
                plausible = np.isfinite(pressure) & (pressure >= p_lo) & (pressure <= p_hi)
            pressure = np.where(plausible, pressure, np.nan)
        if np.any(keep):
            med_abs = float(np.median(np.abs(alt[keep])))
            if med_abs <= MAX_PLAUSIBLE_ALT_M:  # beyond it: the range rule below refuses it
                _check_median_altitude(path, topic, alt[keep], from_pressure=False)
    a_lo, a_hi = BARO_ALT_RANGE_M
    with np.errstate(invalid="ignore"):
        alt_bad = keep & ((alt < a_lo) | (alt > a_hi))
    if np.count_nonzero(alt_bad) > 0.5 * np.count_nonzero(keep):
        # Most samples outside the altitude range: the unit or the field is wrong, even
        # where the median band above passed (+-100 km samples have a median near 0).
        raise _unit_error(path, f"baro altitude on {topic}", alt[keep], "mm? ft?", "--baro-field")
    _count_reject(counts, "baro", "altitude_out_of_range", alt_bad)
    keep &= ~alt_bad
    if not np.any(keep):
        rejected = counts.get("baro_rejected", {})
        why = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in rejected.items())
        raise DataError(path, f"baro channel {topic} has no valid sample ({n_read} read: {why})")
    n_bad = int(np.count_nonzero(in_time)) - int(np.count_nonzero(keep))
    if n_bad:
        rejected = counts.get("baro_rejected", {})
        why = ", ".join(
            f"{v} {k.replace('_', ' ')}" for k, v in rejected.items() if k != "time_outlier"
        )
        warnings.append(f"baro: {n_bad} of {n_read} sample(s) rejected ({why})")
    t_ns = baro.t_ns[keep]
    alt = alt[keep]
    cols = [alt] if pressure is None else [alt, pressure[keep]]
    t_ns, cols = _sort_dedupe(t_ns, cols, "baro", counts, warnings)
    spikes = baro_spikes(t_ns, cols[0], config.alignment.max_vertical_speed_m_s)
    n_spikes = _count_reject(counts, "baro", "spike", spikes)
    if n_spikes:
        t_ns = t_ns[~spikes]
        cols = [c[~spikes] for c in cols]
        warnings.append(
            f"baro: {n_spikes} sample(s) departing from their neighbours faster than "
            f"alignment.max_vertical_speed_m_s = {config.alignment.max_vertical_speed_m_s:g} "
            "m/s were rejected (a corrupt sample)"
        )
    counts["baro_samples"] = int(t_ns.shape[0])
    return t_ns, cols[0], (cols[1] if pressure is not None else None)


def _unit_error(path: Any, what: str, alt_m: F64, units: str, option: str) -> DataError:
    """The error for altitudes whose magnitude shows a wrong unit or field (exit 3)."""
    med = float(np.median(np.abs(alt_m)))
    return DataError(
        path,
        f"{what} has median magnitude {med:.6g} m, not a plausible altitude: check the unit "
        f"({units}) or the field named with {option}",
    )


def _check_median_altitude(path: Any, topic: str, alt_m: F64, *, from_pressure: bool) -> None:
    """Exit 3 when the median baro altitude shows the unit is wrong."""
    lo, hi = PLAUSIBLE_MEDIAN_ALT_M
    finite = alt_m[np.isfinite(alt_m)]
    if finite.shape[0] == 0:
        return
    med = float(np.median(finite))
    if lo <= med <= hi:
        return
    if from_pressure:
        hint = (
            "the pressure unit is wrong: pass --pressure-unit with the unit the log is really "
            "in (Pa, hPa or kPa)"
        )
    else:
        hint = "check the unit (mm? ft?) or the field named with --baro-field"
    raise DataError(
        path,
        f"baro altitude on {topic} has median {med:.6g} m, outside the plausible "
        f"{lo:g} to {hi:g} m: {hint}",
    )


def _aux_window(t_ns: I64) -> tuple[int, int]:
    """The stamps (ns) an auxiliary sample may have: the baro span plus a day each side."""
    day = 86_400 * 10**9
    lo = max(int(t_ns[0]) - day, -(2**63) + 1)
    hi = min(int(t_ns[-1]) + day, 2**63 - 1)
    return lo, hi


def _aux_outside(aux: AuxSeries, t_ns: I64) -> bool:
    lo, hi = _aux_window(t_ns)
    return bool(np.any((aux.t_ns < lo) | (aux.t_ns > hi)))


def _aux_to_rows(aux: AuxSeries, t_ns: I64, t0_ns: int) -> F64:
    lo, hi = _aux_window(t_ns)
    inside = (aux.t_ns >= lo) & (aux.t_ns <= hi)  # no int64 wrap-around below
    a_t, a_v = aux.t_ns[inside], aux.values[inside]
    order = np.argsort(a_t, kind="stable")
    at = (a_t[order] - t0_ns).astype(np.float64)
    av = a_v[order]
    good = np.isfinite(av)
    at, av = at[good], av[good]
    rt = (t_ns - t0_ns).astype(np.float64)
    if at.shape[0] == 0:
        empty: F64 = np.full(t_ns.shape[0], np.nan)
        return empty
    if aux.interpolate:
        interpolated: F64 = np.interp(rt, at, av, left=np.nan, right=np.nan)
        return interpolated
    idx = np.searchsorted(at, rt, side="right") - 1
    out = np.where(idx >= 0, av[np.clip(idx, 0, None)], np.nan)
    return np.asarray(out, dtype=np.float64)


def align(log: SensorLog, config: Config, *, pressure_unit: str | None = None) -> AlignedFlight:
    """Clean a reader's output and build the time-aligned baro/GPS table.

    Args:
        log: What a reader returned.
        config: The effective configuration (alignment, measurement, ISA sections).
        pressure_unit: The unit the log's pressures are really in (``Pa``, ``hPa``,
            ``kPa``), when not the message type's Pa.

    Returns:
        The aligned flight.

    Raises:
        DataError: No valid baro sample, no valid fix, values in an implausible unit.
        ConfigError: Unknown pressure unit.
    """
    validate_sensor_log(log)
    path = log.source.path
    counts: dict[str, Any] = {}
    warnings: list[str] = []
    factor = 1.0
    if pressure_unit is not None:
        key = pressure_unit.lower()
        if key not in PRESSURE_UNITS:
            from .errors import ConfigError

            raise ConfigError(
                f"unknown pressure unit {pressure_unit!r}; use Pa, hPa or kPa",
                key="--pressure-unit",
            )
        factor = PRESSURE_UNITS[key]

    t_ns, baro_alt, baro_p = _clean_baro(log, config, factor, counts, warnings)
    t0 = int(t_ns[0])
    rel_s = (t_ns - t0).astype(np.float64) * 1e-9

    # --- GPS ---------------------------------------------------------------------------
    gps = log.gps
    gps_topic = log.source.gps_channel.topic if log.source.gps_channel else "GPS"
    g_read = len(gps)
    counts["gps_read"] = g_read
    limit = 2**62  # far beyond any real stamp (year 2116); the delay shift cannot overflow
    gps_in_time = (gps.t_ns > -limit) & (gps.t_ns < limit)
    _count_reject(counts, "fixes", "time_outlier", ~gps_in_time)
    no_fix = ~gps.fix_ok & gps_in_time
    _count_reject(counts, "fixes", "no_fix", no_fix)
    nan_alt = gps.fix_ok & gps_in_time & ~np.isfinite(gps.alt_m)
    _count_reject(counts, "fixes", "nan", nan_alt)
    ok = gps.fix_ok & gps_in_time & np.isfinite(gps.alt_m)
    implausible = ok & (np.abs(gps.alt_m) > MAX_PLAUSIBLE_ALT_M)
    if np.any(ok) and np.count_nonzero(implausible) > 0.5 * np.count_nonzero(ok):
        raise _unit_error(path, f"GPS altitude on {gps_topic}", gps.alt_m[ok], "mm?", "--gps-field")
    _count_reject(counts, "fixes", "implausible_altitude", implausible)
    ok &= ~implausible

    delay_ns = round(config.alignment.gps_delay_s * 1e9)
    f_t = gps.t_ns[ok] - delay_ns
    f_alt = gps.alt_m[ok]
    f_var_log = gps.var_m2[ok]
    f_lat = gps.lat_deg[ok]
    f_lon = gps.lon_deg[ok]
    f_t, (f_alt, f_var_log, f_lat, f_lon) = _sort_dedupe(
        f_t, [f_alt, f_var_log, f_lat, f_lon], "fixes", counts, warnings
    )
    spikes = baro_spikes(f_t, f_alt, config.alignment.max_vertical_speed_m_s, GPS_SPIKE_FLOOR_M)
    if _count_reject(counts, "fixes", "spike", spikes):
        f_t, f_alt, f_var_log = f_t[~spikes], f_alt[~spikes], f_var_log[~spikes]
        f_lat, f_lon = f_lat[~spikes], f_lon[~spikes]

    # Fixes must lie inside the baro span, away from baro gaps, to be interpolated.
    before = f_t < t_ns[0]
    after = f_t > t_ns[-1]
    _count_reject(counts, "fixes", "before_first_baro", before)
    _count_reject(counts, "fixes", "after_last_baro", after)
    inside = ~before & ~after
    fix_row_all = np.searchsorted(t_ns, f_t, side="left")
    gap_ok = np.ones(f_t.shape[0], dtype=bool)
    if t_ns.shape[0] > 1:
        periods = np.diff(rel_s)
        max_gap_s = max(MIN_BARO_GAP_S, BARO_GAP_PERIODS * float(np.median(periods)))
        del periods  # a row-long temporary
        max_gap_s = min(max_gap_s, config.alignment.max_gap_s)  # never across a logger gap
        row = np.clip(fix_row_all, 1, t_ns.shape[0] - 1)
        exact = t_ns[np.clip(fix_row_all, 0, t_ns.shape[0] - 1)] == f_t
        span_s = rel_s[row] - rel_s[row - 1]
        gap_ok = exact | (span_s <= max_gap_s)
    in_gap = inside & ~gap_ok
    _count_reject(counts, "fixes", "in_baro_gap", in_gap)
    use = inside & gap_ok

    f_t, f_alt, f_var_log = f_t[use], f_alt[use], f_var_log[use]
    f_lat, f_lon = f_lat[use], f_lon[use]
    fix_row = fix_row_all[use].astype(np.int64)
    k = int(f_t.shape[0])
    counts["fixes_used"] = k
    rejected = counts.get("fixes_rejected", {})
    if k == 0:
        why = ", ".join(f"{v} {r.replace('_', ' ')}" for r, v in rejected.items()) or "none"
        raise DataError(
            path,
            f"GPS channel {gps_topic} never has a usable fix ({g_read} messages; rejected: "
            f"{why}); a replay needs at least one fix inside the baro's time span",
        )
    n_rej = sum(rejected.values())
    if n_rej:
        parts = ", ".join(f"{v} {r.replace('_', ' ')}" for r, v in rejected.items())
        warnings.append(f"GPS: {n_rej} of {g_read} message(s) not used ({parts})")

    # Segments: split at logger gaps (no baro sample for longer than max_gap_s).
    row_seg = row_segments(t_ns, config.alignment.max_gap_s)
    fix_seg = row_seg[fix_row]
    n_seg = int(row_seg[-1]) + 1
    counts["segments"] = n_seg
    gap_after = np.flatnonzero(np.diff(row_seg) > 0)
    counts["logger_gaps"] = [[float(rel_s[i]), float(rel_s[i + 1])] for i in gap_after]
    if n_seg > 1:
        longest = max(e - b for b, e in counts["logger_gaps"])
        empty = n_seg - int(np.unique(fix_seg).shape[0])
        warnings.append(
            f"{n_seg - 1} logger gap(s) (no baro sample for more than "
            f"alignment.max_gap_s = {config.alignment.max_gap_s:g} s; longest {longest:.0f} s) "
            f"split the log into {n_seg} segments; the filter restarts in each"
            + (f" ({empty} segment(s) have no fix and no estimates)" if empty else "")
        )

    # R_ref per fix.
    meas = config.measurement
    have_var = np.isfinite(f_var_log) & (f_var_log > 0)
    bad_var = np.isfinite(f_var_log) & (f_var_log <= 0)
    if np.any(bad_var):
        counts["fixes_bad_variance"] = int(np.count_nonzero(bad_var))
        warnings.append(
            f"GPS: {counts['fixes_bad_variance']} fix(es) report a non-positive vertical "
            f"variance; the default measurement.gps_var = {meas.gps_var} m^2 was used"
        )
    use_log_var = have_var if meas.use_gps_covariance else np.zeros(k, dtype=bool)
    if meas.use_gps_covariance and not np.any(have_var):
        warnings.append(
            "GPS: no fix carries its own vertical accuracy (a CSV names it in a column such "
            "as gps_std_m, vacc_m or epv_m); every fix uses the default measurement.gps_var "
            f"= {meas.gps_var:g} m^2 ({np.sqrt(meas.gps_var):.2f} m 1-sigma)"
        )
    f_var = np.where(use_log_var, f_var_log, meas.gps_var)
    counts["fixes_default_variance"] = int(k - np.count_nonzero(use_log_var))

    # Baro at each fix's own time.
    f_rel_s = (f_t - t0).astype(np.float64) * 1e-9
    f_baro = np.interp(f_rel_s, rel_s, baro_alt)

    # Time and distance between consecutive fixes.
    f_dt = np.zeros(k)
    f_dt[1:] = np.diff(f_rel_s)
    positioned = np.isfinite(f_lat) & np.isfinite(f_lon)
    f_dl = step_distances_m(f_lat, f_lon)
    starts = np.flatnonzero(np.diff(fix_seg) > 0) + 1  # first fix of each later segment
    f_dt[starts] = 0.0
    f_dl[starts] = 0.0
    if not np.all(positioned):
        missing = int(k - np.count_nonzero(positioned))
        counts["fixes_without_position"] = missing
        if missing == k:
            warnings.append(
                "GPS: the log has no horizontal position, so the distance flown is taken as "
                "0 and only the per-second process noise (q_*_per_s) applies"
            )
        else:
            warnings.append(
                f"GPS: {missing} fix(es) have no horizontal position; the distance across "
                "them is counted at the next fix with one"
            )
    shared = int(np.count_nonzero(fix_row[1:] == fix_row[:-1])) if k > 1 else 0
    if shared:
        counts["fixes_sharing_a_row"] = shared

    # Rows show the last fix attached to them (AlignedFlight.row_gps_between).

    # Datum and scale reference.
    relative = log.baro.relative
    datum = 0.0
    if relative:
        datum = _relative_baro_datum(f_alt, f_baro)
        warnings.append(
            f"baro altitude is relative to the ground at calibration; its datum was set to "
            f"{datum:.2f} m from the GPS altitude where the baro reads about 0"
        )
    if config.measurement.h0 == "auto":
        h0 = datum if relative else 0.0
    else:
        h0 = float(config.measurement.h0)

    aux = {name: _aux_to_rows(series, t_ns, t0) for name, series in log.aux.items()}
    if any(_aux_outside(series, t_ns) for series in log.aux.values()):
        warnings.append("auxiliary channels: samples far outside the baro's time span ignored")

    for line in warnings:
        logger.warning("%s: %s", path, line)
    return AlignedFlight(
        t_ns=t_ns,
        baro_alt_m=baro_alt,
        baro_pressure_pa=baro_p,
        aux=aux,
        fix_t_ns=f_t,
        fix_row=fix_row,
        fix_baro_m=f_baro + datum,
        fix_gps_alt_m=f_alt,
        fix_var_m2=f_var,
        fix_dt_s=f_dt,
        fix_dl_m=f_dl,
        h0_m=h0,
        baro_datum_m=datum,
        baro_relative=relative,
        counts=counts,
        warnings=warnings,
        row_segment=row_seg if n_seg > 1 else None,
        fix_segment=fix_seg.astype(np.int32) if n_seg > 1 else None,
    )


def row_segments(t_ns: I64, max_gap_s: float) -> NDArray[np.int32]:
    """Segment of each row: a new segment after every gap between rows over ``max_gap_s``.

    Args:
        t_ns: Row times (ns), ascending.
        max_gap_s: Longest gap (s) inside one segment.

    Returns:
        int32 segment numbers 0, 1, ... (non-decreasing).
    """
    seg = np.zeros(t_ns.shape[0], dtype=np.int32)
    if t_ns.shape[0] > 1:
        seg[1:] = np.cumsum(np.diff(t_ns) > round(max_gap_s * 1e9), dtype=np.int32)
    return seg


def _relative_baro_datum(gps_alt_m: F64, baro_rel_m: F64) -> float:
    """The GPS altitude where a relative baro reads zero (its ground at calibration).

    Uses the fixes whose baro reading is within 1 m of zero (the vehicle on the ground);
    if there are none, the median over the first ten fixes of ``gps - baro``.
    """
    near_zero = np.abs(baro_rel_m) < 1.0
    if np.count_nonzero(near_zero) >= 3:
        return float(np.median(gps_alt_m[near_zero] - baro_rel_m[near_zero]))
    first = slice(0, min(10, gps_alt_m.shape[0]))
    return float(np.median(gps_alt_m[first] - baro_rel_m[first]))
