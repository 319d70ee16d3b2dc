"""How good the height is through a GPS outage, measured on any log (algorithm.md §10).

``zsb-replay validate LOG`` (and ``run --validate``, ``batch --validate``) cut K GPS outages
of W s into the log, evenly over the middle 70 % of the GPS span, and run every estimator on
the same aligned table with those fixes withheld:

* ``zsb`` (the forward filter) and ``smooth`` (its RTS smoother) and ``imm``, with the
  tuned noise levels when tuning is on (tuning then sees only the fixes outside the
  windows: nothing of what is scored leaks into the fit);
* ``kf2`` and ``kf2_smooth`` at the configured (default) noise, the usual engineering
  baseline;
* ``offset``: the baro plus its GPS offset (mean over the 300 s before and after each
  window) interpolated linearly across the window.

Each is scored at the withheld fixes against their GPS altitude: RMS, worst error, and the
share inside h +- 2 sqrt(h_std^2 + R_ref) (with R_ref at the configured scale, the GPS
variance the withheld fixes report).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .align import AlignedFlight, align
from .config import Config
from .errors import DataError
from .filter.outage import (
    BridgeScore,
    FixSeries,
    bridge_heights,
    offset_baseline,
    outage_windows,
    score_bridging,
    window_mask,
)
from .filter.tune import TuneData, TuneResult, apply_theta, theta_text
from .pipeline import (
    default_theta,
    longest_segment,
    make_params,
    tunable,
    tune_data,
    tune_flight,
)
from .readers import ReadOptions, open_log
from .result import ReplayResult

__all__ = [
    "VALIDATE_ESTIMATORS",
    "Validation",
    "validate_flight",
    "validate_log",
    "validate_result",
    "write_validation",
]

logger = logging.getLogger(__name__)

#: The estimators of a validation, in table order.
VALIDATE_ESTIMATORS = ("zsb", "smooth", "kf2", "kf2_smooth", "imm", "offset")


@dataclass
class Validation:
    """The outage validation of one log.

    Attributes:
        count: Number of windows K.
        width_s: Window length W (s).
        windows_s: (start, end) of each window, s since the first baro sample.
        n_withheld: Fixes withheld.
        scores: Per estimator (:data:`VALIDATE_ESTIMATORS`), its score.
        tuning: What tuning found on the fixes outside the windows, or None.
        elapsed_s: Wall time of the validation (s).
        notes: What the reader of the table should know (a log of several segments).
    """

    count: int
    width_s: float
    windows_s: list[tuple[float, float]]
    n_withheld: int
    scores: dict[str, BridgeScore]
    tuning: TuneResult | None = None
    elapsed_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN as None)."""
        return {
            "windows": self.count,
            "window_s": self.width_s,
            "windows_s": [list(w) for w in self.windows_s],
            "n_withheld": self.n_withheld,
            "estimators": {name: s.to_dict() for name, s in self.scores.items()},
            "tuning": None if self.tuning is None else self.tuning.to_dict(),
            "elapsed_s": self.elapsed_s,
            "notes": list(self.notes),
        }

    def table(self) -> list[dict[str, Any]]:
        """One row per estimator: ``estimator``, ``rms_m``, ``max_abs_m``, ``cover_2sigma``."""
        return [
            {
                "estimator": name,
                "n_fixes": s.n_fixes,
                "rms_m": s.rms_m,
                "max_abs_m": s.max_abs_m,
                "cover_2sigma": s.cover_2sigma,
            }
            for name, s in self.scores.items()
        ]

    def format(self) -> str:
        """The table as aligned text."""
        lines = [
            f"{self.count} GPS outage(s) of {self.width_s:g} s over the middle 70 % of the GPS "
            f"span: {self.n_withheld} fixes withheld"
        ]
        lines.extend(f"note: {n}" for n in self.notes)
        if self.tuning is not None:
            t = self.tuning
            lines.append(
                f"tuning ({t.method}, chose {t.choice}) on the other fixes: {theta_text(t.theta)}"
            )
        head = f"{'estimator':<12}{'rms_m':>8}{'max_m':>8}{'cover_2sigma':>14}"
        lines.append(f"{head}  window rms (m)")
        for name, s in self.scores.items():
            cover = "-" if math.isnan(s.cover_2sigma) else f"{s.cover_2sigma:.3f}"
            per = " ".join("-" if math.isnan(x) else f"{x:.2f}" for x in s.window_rms_m)
            lines.append(f"{name:<12}{s.rms_m:>8.2f}{s.max_abs_m:>8.2f}{cover:>14}  {per}")
        return "\n".join(lines)


def validate_flight(
    flight: AlignedFlight,
    config: Config,
    *,
    count: int = 5,
    width_s: float = 600.0,
    tune: bool | None = None,
    data: TuneData | None = None,
    kernel: str | None = None,
) -> Validation:
    """Cut K outages of W s into an aligned flight and score every estimator (§10).

    Args:
        flight: The aligned flight (as aligned with ``config``).
        config: The configuration: the default noise levels, ``[tune]``.
        count: Number of windows K.
        width_s: Window length W (s).
        tune: Tune on the fixes outside the windows first (None: ``[tune] enabled``).
        data: The flight's tuning arrays when not those of ``flight`` under ``config``
            (a replay's flight with a tuned GPS variance).
        kernel: Kernel of the ZSB, IMM and KF2 loops; None reads ``ZSB_REPLAY_KERNEL``
            (as a replay does).

    Returns:
        The validation.

    Raises:
        DataError: The windows do not fit in the flight, or hold no fix.
    """
    t0 = time.perf_counter()
    notes = []
    if data is None:
        if flight.n_segments > 1:
            notes.append(
                f"the log has {flight.n_segments} segments (logger gaps): validated on the "
                "one with the most fixes"
            )
        flight = longest_segment(flight)
        data = tune_data(flight, config)
    params0 = make_params(config, flight.h0_m)
    from .filter.dispatch import estimator_of
    from .kernel import kernel_from_env, select_kernel

    kernel = kernel_from_env() if kernel is None else kernel
    estimators = (estimator_of(params0), "moving", "zsb_rts", "imm", "kf2", "kf2_rts")
    for estimator in dict.fromkeys(estimators):
        select_kernel(kernel, estimator)  # compiled kernels loaded behind the compile lock
    base = data.series(default_theta(config, params0))
    windows, held = cut_windows(base, count, width_s, flight_path(flight))
    tuning: TuneResult | None = None
    if (config.tune.enabled if tune is None else tune) and tunable(base.t_s[~held], config):
        train = data.decimated(int(np.count_nonzero(~held)), keep=~held)
        tuning = tune_flight(params0, train, config, kernel, flight_path(flight))
        params = apply_theta(params0, tuning.theta)
        series = data.series(tuning.theta)
    else:
        if config.measurement.gps_correlated_share == "auto" and params0.form == "moving":
            # As a replay chooses it, but on the fixes outside the windows only.
            from .filter.moving import choose_gps_share

            share, _ = choose_gps_share(params0, base.subset(~held).inputs())
            params0 = dataclasses.replace(params0, gps_share=share)
        params, series = params0, base
    heights = bridge_heights(params, series, ~held, ("zsb", "smooth", "imm"), kernel=kernel)
    heights.update(bridge_heights(params0, base, ~held, ("kf2", "kf2_smooth"), kernel=kernel))
    scores: dict[str, BridgeScore] = {}
    for name in VALIDATE_ESTIMATORS[:-1]:
        h, sd = heights[name]
        # Each estimator's band uses the GPS variance it ran with: the tuned one for the
        # ZSB forms and the IMM (the replay's gps_var_m2), the configured one for KF2.
        scored = _with_var(series, base) if name in ("kf2", "kf2_smooth") else series
        scores[name] = score_bridging(name, scored, windows, h, sd)
    scores["offset"] = score_bridging(
        "offset", base, windows, offset_baseline(base, windows, ~held), None
    )
    return Validation(
        count=count,
        width_s=width_s,
        windows_s=windows,
        n_withheld=int(np.count_nonzero(held)),
        scores=scores,
        tuning=tuning,
        elapsed_s=time.perf_counter() - t0,
        notes=notes,
    )


def cut_windows(
    series: FixSeries, count: int, width_s: float, path: str
) -> tuple[list[tuple[float, float]], NDArray[np.bool_]]:
    """The K windows of W s :func:`validate_flight` cuts in, and the fixes they withhold.

    Args:
        series: The flight's fixes.
        count: Number of windows K.
        width_s: Window length W (s).
        path: The log, for the messages.

    Returns:
        (the windows (start, end) in s, the mask of the withheld fixes).

    Raises:
        DataError: The windows do not fit in the flight, or hold no fix.
    """
    try:
        windows = outage_windows(series.t_s, count, width_s)
    except ValueError as exc:
        raise DataError(path, f"cannot validate: {exc}; use fewer or shorter windows") from None
    held = window_mask(series.t_s, windows)
    if not np.any(held):
        raise DataError(path, "cannot validate: the windows hold no GPS fix")
    return windows, held


def _with_var(series: FixSeries, base: FixSeries) -> FixSeries:
    """``series`` with the GPS variance of ``base``."""
    return FixSeries(series.t_s, series.z_baro_m, series.z_ref_m, base.r_ref_m2, series.dl_m)


def flight_path(flight: AlignedFlight) -> str:
    """A name for error messages (the aligned flight does not keep its path)."""
    return str(flight.counts.get("path", "log"))


def validate_log(
    path: Path | str,
    config: Config | None = None,
    read_options: ReadOptions | None = None,
    *,
    count: int = 5,
    width_s: float = 600.0,
    tune: bool | None = None,
) -> Validation:
    """Read and align a log, then :func:`validate_flight` it.

    Raises:
        ZsbError: Any problem with the log or the configuration; DataError when the
            windows do not fit.
    """
    config = config or Config()
    flight = read_flight(path, config, read_options)
    return validate_flight(flight, config, count=count, width_s=width_s, tune=tune)


def read_flight(
    path: Path | str, config: Config, read_options: ReadOptions | None = None
) -> AlignedFlight:
    """Read and align a log as ``validate`` does (the time source and pressure unit given).

    Raises:
        ZsbError: Any problem with the log or the configuration.
    """
    path = Path(path)
    options = dataclasses.replace(
        read_options or ReadOptions(), time_source=config.alignment.time_source
    )
    log = open_log(path, options).read()
    flight = align(log, config, pressure_unit=options.pressure_unit)
    flight.counts.setdefault("path", str(path))
    return flight


def validate_result(
    result: ReplayResult, *, count: int, width_s: float, tune: bool | None = None
) -> Validation:
    """The validation of a replay's flight (``run --validate``).

    The replay's flight may carry a tuned GPS variance (and a baro at the fixes taken at
    the tuned delay; the validation takes the baro from the rows); the validation starts
    again from the configured values and tunes on the fixes outside its windows only.
    """
    config = result.config
    # The replay's speed term is tuning's; the validation tunes again from the log's baro.
    flight = dataclasses.replace(longest_segment(result.flight), baro_correction_m=None)
    data = tune_data(flight, config)
    if result.tuning is not None:  # the replay's flight carries the tuned GPS variance
        theta = result.tuning.theta
        data = TuneData(
            data.row_t_s, data.row_baro_m, data.fix_t_s, data.fix_gps_m,
            data.fix_var_m2 / theta.gps_scale, data.fix_dl_m, data.base_delay_s,
        )  # fmt: skip
    flight.counts.setdefault("path", str(result.source.path))
    return validate_flight(flight, config, count=count, width_s=width_s, tune=tune, data=data)


def write_validation(
    validation: Validation, output: Path, *, force: bool = False, inputs: tuple[Path, ...] = ()
) -> None:
    """Write the validation as JSON (``.json``) or its table as CSV (``.csv``), atomically.

    Raises:
        ConfigError: Another suffix.
        OutputError: The file exists (without ``force``), is one of ``inputs`` (the log),
            or cannot be written.
    """
    from .atomic import atomic_output, check_output_path
    from .errors import ConfigError

    suffix = output.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ConfigError(f"write .json or .csv, got {output.name!r}", key="--output")
    check_output_path(output, force=force, inputs=inputs)
    if suffix == ".json":
        text = json.dumps(validation.to_dict(), indent=2)
    else:
        buf = io.StringIO()
        rows = validation.table()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v)
                             for k, v in row.items()})  # fmt: skip
        text = buf.getvalue()
    with atomic_output(output, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")
