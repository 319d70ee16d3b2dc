"""The whole job: read a log, align it, run the ZSB filter, compensate every baro sample.

One file on purpose: the replay's stages in the order they run (read, align, tune,
estimate, the per-row estimates, write), read in one sitting.

>>> from zsb_replay.pipeline import replay, run
>>> result = replay("flight.mcap")                          # doctest: +SKIP
>>> run("flight.mcap", "flight.parquet")                    # doctest: +SKIP

:func:`replay` returns a :class:`ReplayResult` in memory; :func:`run` also writes the
Parquet file (atomically). The CLI is a thin layer over these two functions.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._memory import release_freed_memory
from .align import AlignedFlight, align
from .config import Config
from .errors import ConfigError, LogError
from .filter import (
    FixInputs,
    ImmOutput,
    Kf2Output,
    RowEstimates,
    SmootherOutput,
    ZsbOutput,
    ZsbParams,
    compensate,
    compiled_status,
    estimator_of,
    fixes_for_rows,
    imm_rows,
    kf2_rows,
    run_imm_filter,
    run_kf2_filter,
    run_kf2_rts,
    run_zsb_filter,
    smooth_rows,
    zsb_smooth,
)
from .filter.tune import Theta, TuneData, TuneResult, apply_theta, tune
from .filter.zsb import NIS_TUNE_ADVICE
from .readers import ReadOptions, open_log
from .result import ReplayResult
from .schema import F64, I64

__all__ = [
    "COMPARATORS",
    "Estimates",
    "FlightRows",
    "ReplayResult",
    "choose_gps_model",
    "estimate",
    "estimate_segments",
    "file_sha256",
    "fix_inputs",
    "make_params",
    "parse_compare",
    "replay",
    "run",
    "tune_data",
    "tune_flight",
]

#: Comparator estimators for ``--compare``: name -> description.
COMPARATORS = {
    "kf2": "two-state linear Kalman filter on [a, b] (with its RTS smoother under --smooth)",
    "imm": "the paper's reference [1] IMM over the same hypothesis grid",
}

logger = logging.getLogger(__name__)


def file_sha256(path: Path) -> str:
    """SHA-256 of a log's bytes (for a directory: of its files, in sorted path order)."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    # One buffer read into again and again: a new 1 MiB bytes per read (freed at once) makes
    # glibc raise its mmap threshold, and the replay's arrays, allocated meanwhile in the
    # other thread, then come from a heap that does not shrink (0.2 GB more peak RSS on a
    # 100-hour log).
    buf = bytearray(1 << 20)
    view = memoryview(buf)
    for p in files:
        if path.is_dir():
            digest.update(p.relative_to(path).as_posix().encode())
        with p.open("rb") as fh:
            while n := fh.readinto(buf):
                digest.update(view[:n])
    return digest.hexdigest()


def _hash_in_background(path: Path) -> Callable[[], str]:
    """Start :func:`file_sha256` of ``path`` in a thread; the returned call waits for it.

    Raises (from the returned call):
        LogError: The log cannot be read.
    """
    box: list[str | OSError] = []

    def work() -> None:
        try:
            box.append(file_sha256(path))
        except OSError as exc:
            box.append(exc)

    thread = threading.Thread(target=work, name="zsb-replay-sha256", daemon=True)
    thread.start()

    def result() -> str:
        thread.join()
        value = box[0]
        if isinstance(value, OSError):
            raise LogError(path, f"cannot read the file: {value.strerror or value}") from None
        return value

    return result


def make_params(config: Config, h0_m: float) -> ZsbParams:
    """Filter parameters from the configuration and the flight's scale reference."""
    hyp, pn, meas, init = config.hypotheses, config.process_noise, config.measurement, config.init
    return ZsbParams(
        a_grid=ZsbParams.make_grid(hyp.a_min, hyp.a_max, hyp.count),
        q_a_per_m=pn.q_a_per_m,
        q_a_per_s=pn.q_a_per_s,
        q_b_per_m=pn.q_b_per_m,
        q_b_per_s=pn.q_b_per_s,
        r_o_m2=meas.baro_var,
        h0_m=h0_m,
        a_init=init.a,
        b_init_m=None if init.b == "auto" else float(init.b),
        p_b_init_m2=init.p_b,
        nis_gate=meas.nis_gate,
        form=config.filter.form,
        p_a_init=None if init.p_a == "auto" else float(init.p_a),
        gps_tau_s=meas.gps_tau_s,
        gps_share=0.0 if meas.gps_correlated_share == "auto" else meas.gps_correlated_share,
        node_span=config.filter.node_span,
        reacquire_fixes=meas.reacquire_fixes,
    )


def default_theta(config: Config, params: ZsbParams) -> Theta:
    """The configured theta: scales 1, the params' GPS tau and share, the configured delay."""
    return Theta(
        gps_tau_s=params.gps_tau_s,
        gps_share=params.gps_share,
        gps_delay_s=config.alignment.gps_delay_s,
    )


def tune_data(flight: AlignedFlight, config: Config) -> TuneData:
    """The arrays tuning needs from an aligned flight."""
    return TuneData(
        row_t_s=flight.t_s,
        row_baro_m=flight.filter_baro_m,
        fix_t_s=flight.fix_t_s,
        fix_gps_m=flight.fix_gps_alt_m,
        fix_var_m2=flight.fix_var_m2,
        fix_dl_m=flight.fix_dl_m,
        base_delay_s=config.alignment.gps_delay_s,
    )


def longest_segment(flight: AlignedFlight) -> AlignedFlight:
    """The segment of the flight with the most fixes (the flight itself if it is one).

    Tuning and validation run on one continuous stretch: across a logger gap (two flights
    in one file) the filter restarts, and no outage should be cut into the gap.
    """
    bounds = flight.segment_bounds()
    if len(bounds) == 1:
        return flight
    rows, fixes = max(bounds, key=lambda b: b[1].stop - b[1].start)
    return flight.segment(rows, fixes)


def tunable(fix_t_s: F64, config: Config) -> bool:
    """Whether a flight is long enough to tune: 20 fixes and ``[tune] min_span_s``."""
    span = float(fix_t_s[-1] - fix_t_s[0]) if fix_t_s.size else 0.0
    if fix_t_s.size >= 20 and span >= config.tune.min_span_s:
        return True
    logger.info(
        "not tuned: the GPS span (%.0f s, %d fixes) is shorter than tune.min_span_s = %g s",
        span, fix_t_s.size, config.tune.min_span_s,
    )  # fmt: skip
    return False


def tune_flight(
    params: ZsbParams, data: TuneData, config: Config, kernel: str = "auto", source: str = ""
) -> TuneResult:
    """Learn theta for one flight with the ``[tune]`` settings (algorithm.md §9).

    With ``gps_correlated_share = "auto"`` the default's share is 0 (white GPS noise), and
    a correlated share comes only from a candidate that cross-validation prefers (a replay
    without tuning chooses the share by likelihood instead, :func:`choose_gps_model`).

    Args:
        params: The configured filter parameters.
        data: The flight's arrays (:func:`tune_data`), possibly with outages cut in.
        config: The configuration (``[tune]``, the default theta).
        kernel: Kernel of the ZSB loop.
        source: The log's path, which the logged warnings begin with.

    Returns:
        What tuning found; its warnings are logged here.
    """
    from .filter.tune import MAX_DELAY_BARO_INTERVAL_S, delay_resolvable

    tc = config.tune
    params = dataclasses.replace(params, form="moving")
    names = ["q_b_scale", "q_a_scale", "gps_scale", "gps_tau_s", "gps_share"]
    if tc.fit_delay and delay_resolvable(data.row_t_s):
        names.append("gps_delay_s")
    elif tc.fit_delay:
        logger.info(
            "the likelihood does not fit the GPS delay: the baro's median sample interval "
            "(%.3g s) is above %g s; the delay is measured from the vertical rates only",
            float(np.median(np.diff(data.row_t_s))), MAX_DELAY_BARO_INTERVAL_S,
        )  # fmt: skip
    default = default_theta(config, params)
    if config.measurement.gps_correlated_share == "auto":
        # Tuning decides the share by cross-validation: the protected default is white GPS
        # noise, and a correlated share must earn its place in a candidate (the moments or
        # the ML fit) by bridging the internal outages better. Measured on the real flights
        # (README "Tuning"), the likelihood's choice of 0.8 bridged worse on every one.
        default = dataclasses.replace(default, gps_share=0.0)
    result = tune(
        params,
        data,
        default,
        method=tc.method,
        names=names,
        max_fixes=tc.max_fixes,
        max_evals=tc.max_evals,
        cv_count=tc.cv_windows,
        cv_width_s=tc.cv_window_s,
        cv_margin=tc.cv_margin,
        cv_folds=tc.cv_folds,
        moments_candidate=tc.moments,
        measure_delay=tc.fit_delay,
        measure_speed=tc.fit_speed,
        kernel=kernel,
    )
    if result.delay_applied:
        logger.info(
            "tuning: the vertical rates show a GPS delay of %.2f s (+- %.2f s): the baro "
            "is taken there for every candidate", result.delay_start_s, result.delay_stderr_s,
        )  # fmt: skip
    if result.speed_applied:
        logger.info(
            "tuning: the baro reads %.3g m low per (m/s)^2 of ground speed (+- %.2g): that "
            "speed term is added to the baro for every candidate", result.speed_term_s2_per_m,
            result.speed_stderr_s2_per_m,
        )  # fmt: skip
    for line in result.warnings:
        logger.warning("%s%s", f"{source}: " if source else "", line)
    return result


def tuned_config(config: Config, theta: Theta) -> Config:
    """The configuration with theta's values written into it (q values, GPS, delay)."""
    pn, meas = config.process_noise, config.measurement
    return dataclasses.replace(
        config,
        process_noise=dataclasses.replace(
            pn,
            q_b_per_s=pn.q_b_per_s * theta.q_b_scale,
            q_b_per_m=pn.q_b_per_m * theta.q_b_scale,
            q_a_per_s=pn.q_a_per_s * theta.q_a_scale,
            q_a_per_m=pn.q_a_per_m * theta.q_a_scale,
        ),
        measurement=dataclasses.replace(
            meas,
            gps_tau_s=theta.gps_tau_s,
            gps_correlated_share=min(theta.gps_share, 0.999),
            gps_var=meas.gps_var * theta.gps_scale,
        ),
        alignment=dataclasses.replace(config.alignment, gps_delay_s=theta.gps_delay_s),
    )


def correct_speed(flight: AlignedFlight, speed_term_s2_per_m: float) -> AlignedFlight:
    """The flight with tuning's speed term c V^2 added to the baro the filter sees.

    V^2 is the squared ground speed of the fixes (:func:`~zsb_replay.filter.tune.
    speed_squared`, per segment), interpolated to the rows (``baro_correction_m``) and
    added at the fixes (``fix_baro_m``). ``baro_alt_m`` stays as logged.
    """
    from .filter.tune import speed_squared

    if speed_term_s2_per_m == 0.0 or flight.n_fixes < 2:
        return flight
    at_fix = np.zeros(flight.n_fixes)
    at_row = np.zeros(flight.n_rows)
    row_t_s, fix_t_s = flight.t_s, flight.fix_t_s
    for rows, fixes in flight.segment_bounds():
        t_fix = fix_t_s[fixes]
        if t_fix.size == 0:
            continue
        v2 = speed_squared(t_fix, flight.fix_dl_m[fixes])
        at_fix[fixes] = v2
        at_row[rows] = np.interp(row_t_s[rows], t_fix, v2)
    return dataclasses.replace(
        flight,
        fix_baro_m=flight.fix_baro_m + speed_term_s2_per_m * at_fix,
        baro_correction_m=speed_term_s2_per_m * at_row,
    )


def delay_gps(flight: AlignedFlight, extra_delay_s: float) -> AlignedFlight:
    """The flight with the baro at each fix taken ``extra_delay_s`` earlier (a tuned delay).

    A GPS delayed by d measured the height at t - d: the filter then compares the fix with
    the baro interpolated there (as tuning scored it). The fix stays attached to its row,
    so the output's layout (and its ``gps_alt_m`` column) is the log's.
    """
    if extra_delay_s == 0.0 or not flight.n_fixes:
        return flight
    t = np.clip(flight.fix_t_s - extra_delay_s, flight.t_s[0], flight.t_s[-1])
    return dataclasses.replace(flight, fix_baro_m=np.interp(t, flight.t_s, flight.filter_baro_m))


def scale_gps_variance(flight: AlignedFlight, scale: float) -> AlignedFlight:
    """The flight with every fix's R_ref multiplied by ``scale``."""
    if scale == 1.0:
        return flight
    return dataclasses.replace(flight, fix_var_m2=flight.fix_var_m2 * scale)


def parse_compare(text: str | None) -> tuple[str, ...]:
    """``"kf2,imm"`` -> ``("kf2", "imm")``; empty or None -> ``()``.

    Raises:
        ConfigError: An unknown comparator name.
    """
    names = tuple(dict.fromkeys(n.strip().lower() for n in (text or "").split(",") if n.strip()))
    unknown = [n for n in names if n not in COMPARATORS]
    if unknown:
        raise ConfigError(
            f"unknown comparator {', '.join(unknown)}; choose from {', '.join(COMPARATORS)}",
            key="--compare",
        )
    return names


@dataclass
class Estimates:
    """What the estimators produced for one aligned flight (or one segment of it), per fix.

    Only per-fix arrays: the per-row estimates are computed from them one row group at a
    time (:meth:`rows`), so a replay's memory follows the fixes, not the rows.

    Attributes:
        zsb: The ZSB filter's per-fix outputs.
        smoother: The smoother's per-fix output (``smooth=True``), else None.
        kf2: The KF2 comparator's per-fix output (``"kf2"`` compared), else None.
        kf2_smooth: Its RTS smoother's output (``"kf2"`` and ``smooth``), else None.
        imm: The IMM comparator's per-fix output (``"imm"`` compared), else None.
        kernel: The form of the ZSB loop that ran: ``"compiled"`` or ``"numpy"``.
    """

    zsb: ZsbOutput
    smoother: SmootherOutput | None
    kf2: Kf2Output | None
    kf2_smooth: Kf2Output | None
    imm: ImmOutput | None
    kernel: str

    @property
    def names(self) -> tuple[str, ...]:
        """The per-row estimators beside the ZSB, in column order."""
        have = {
            "smooth": self.smoother,
            "kf2": self.kf2,
            "kf2_smooth": self.kf2_smooth,
            "imm": self.imm,
        }
        return tuple(name for name, out in have.items() if out is not None)

    def rows(
        self, params: ZsbParams, grid: RowGrid, fixes: slice | None = None
    ) -> tuple[RowEstimates, dict[str, RowEstimates]]:
        """The per-row estimates of the rows ``grid`` describes (any contiguous slice).

        Args:
            params: The parameters the estimators ran with.
            grid: The fixes (times, rows relative to the slice's first row, intervals) and
                the slice's row times and baro altitudes; with ``fixes``, those fixes only.
            fixes: The fixes of these estimates that ``grid`` holds (from
                :func:`~zsb_replay.filter.fixes_for_rows`); None for every fix.

        Returns:
            (the ZSB's rows, the other estimators' rows by name); ``fix_index`` counts
            from ``fixes.start``.
        """
        est = self if fixes is None else self.take(fixes)
        rows = compensate(params, est.zsb, *grid)
        estimators: dict[str, RowEstimates] = {}
        if est.smoother is not None:
            estimators["smooth"] = smooth_rows(params, est.smoother, *grid)
        if est.kf2 is not None:
            estimators["kf2"] = kf2_rows(params, est.kf2, *grid, causal=True)
        if est.kf2_smooth is not None:
            estimators["kf2_smooth"] = kf2_rows(params, est.kf2_smooth, *grid, causal=False)
        if est.imm is not None:
            estimators["imm"] = imm_rows(params, est.imm, *grid)
        return rows, estimators

    def take(self, fixes: slice) -> Estimates:
        """The estimates of the fixes ``fixes`` only (views of the per-fix arrays)."""
        from .segments import take_fixes

        n = len(self.zsb)

        def part(out: Any) -> Any:
            return None if out is None else take_fixes(out, n, fixes)

        return Estimates(
            zsb=part(self.zsb),
            smoother=part(self.smoother),
            kf2=part(self.kf2),
            kf2_smooth=part(self.kf2_smooth),
            imm=part(self.imm),
            kernel=self.kernel,
        )


#: (fix_t_s, fix_row, fix_dt_s, fix_dl_m, row_t_s, row_baro_m): the arguments every
#: per-row function of :mod:`zsb_replay.filter` takes after its estimates.
RowGrid = tuple[F64, I64, F64, F64, F64, F64]


def fix_inputs(flight: AlignedFlight, fixes: slice | None = None) -> FixInputs:
    """The filter's inputs: the flight's fixes (or those of the slice ``fixes``)."""
    sl = slice(None) if fixes is None else fixes
    return FixInputs(
        z_baro_m=flight.fix_baro_m[sl],
        z_ref_m=flight.fix_gps_alt_m[sl],
        r_ref_m2=flight.fix_var_m2[sl],
        dt_s=flight.fix_dt_s[sl],
        dl_m=flight.fix_dl_m[sl],
    )


def estimate(
    params: ZsbParams,
    fixes: FixInputs,
    *,
    smooth: bool = False,
    compare: tuple[str, ...] = (),
    kernel: str = "auto",
    kernel_used: str = "numpy",
    timings_s: dict[str, float] | None = None,
) -> Estimates:
    """Run the ZSB filter (and the smoother and comparators asked for) on a flight's fixes.

    Args:
        params: Filter parameters.
        fixes: The fixes of the flight (or of one segment of it).
        smooth: Also run the smoother (and KF2's RTS smoother).
        compare: Comparator names of :data:`COMPARATORS`.
        kernel: The kernel asked for (``"auto"``, ``"compiled"``, ``"numpy"``).
        kernel_used: The kernel :func:`zsb_replay.kernel.select_kernel` chose for it.
        timings_s: Where to add the stage times (s), if given.

    Returns:
        The per-fix estimates. The ZSB's ``state_cov`` is dropped (None) once the smoother
        has run: nothing after it reads that covariance.
    """
    timings = {} if timings_s is None else timings_s
    t = time.perf_counter()
    zsb = run_zsb_filter(params, fixes, "auto" if kernel == "auto" else kernel_used)
    status = compiled_status(estimator_of(params)) if kernel_used == "compiled" else (True, "")
    if not status[0]:  # the compiled kernel failed; numpy ran
        logger.debug("ZSB kernel: numpy (the compiled kernel failed: %s)", status[1])
        kernel_used = "numpy"
    timings["filter_s"] = timings.get("filter_s", 0.0) + time.perf_counter() - t

    t = time.perf_counter()
    smoother = zsb_smooth(params, fixes, zsb, kernel=kernel_used) if smooth else None
    kf2 = kf2_smooth = imm = None
    from .kernel import select_kernel

    if "kf2" in compare:
        kf2_kernel = select_kernel(kernel, "kf2")
        kf2 = run_kf2_filter(params, fixes, "auto" if kernel == "auto" else kf2_kernel)
        if smooth:
            rts_kernel = select_kernel(kernel, "kf2_rts")
            kf2_smooth = run_kf2_rts(params, fixes, kf2, "auto" if kernel == "auto" else rts_kernel)
    if "imm" in compare:
        imm_kernel = select_kernel(kernel, "imm")
        imm = run_imm_filter(params, fixes, "auto" if kernel == "auto" else imm_kernel)
    if smooth or compare:
        timings["estimators_s"] = timings.get("estimators_s", 0.0) + time.perf_counter() - t
    # The (n, 3, 3) covariance is the smoother's input only (done): 26 MB on 100 hours.
    zsb = dataclasses.replace(zsb, state_cov=None)
    return Estimates(zsb, smoother, kf2, kf2_smooth, imm, kernel_used)


def choose_gps_model(
    config: Config, params: ZsbParams, flight: AlignedFlight, kernel: str = "auto"
) -> tuple[float, dict[float, float]] | None:
    """The correlated GPS share for ``gps_correlated_share = "auto"`` (moving form only).

    Each candidate runs through :func:`~zsb_replay.filter.dispatch.run_zsb_filter` with
    ``kernel`` (``"auto"``, ``"compiled"`` or ``"numpy"``).

    Returns:
        (share, {candidate share: log-likelihood}), or None when the share is fixed by the
        configuration, the form is the paper's, or the flight has fewer than 2 fixes.
    """
    if (
        config.measurement.gps_correlated_share != "auto"
        or params.form != "moving"
        or flight.n_fixes < 2
    ):
        return None
    from .filter.moving import choose_gps_share

    return choose_gps_share(
        params, fix_inputs(flight), run=lambda p, f: run_zsb_filter(p, f, kernel)
    )


@dataclass
class SegmentEstimates:
    """One segment's place in the flight and its estimates.

    Attributes:
        rows: The segment's rows in the flight.
        fixes: Its fixes in the flight.
        estimates: Its per-fix estimates, or None for a segment without a fix.
    """

    rows: slice
    fixes: slice
    estimates: Estimates | None


class FlightRows:
    """The per-row estimates of a flight, computed on demand for any slice of rows.

    Each segment's rows are compensated with that segment's estimates, its times counted
    from its own first row (as when the segment is replayed alone); rows of a segment
    without a fix are blank (NaN, ``fix_index`` -1). A slice's arrays hold only that slice:
    :func:`zsb_replay.output.parquet.write_parquet` asks for one row group at a time.
    """

    def __init__(
        self, params: ZsbParams, flight: AlignedFlight, parts: list[SegmentEstimates]
    ) -> None:
        self._params = params
        self._flight = flight
        self._parts = parts
        done = [p.estimates for p in parts if p.estimates is not None]
        self._names = done[0].names if done else ()

    def __call__(self, start: int, stop: int) -> tuple[RowEstimates, dict[str, RowEstimates]]:
        """The ZSB's and the other estimators' rows ``start:stop``."""
        from .segments import blank_like, concat_parts

        spans = [
            (part, max(start, part.rows.start), min(stop, part.rows.stop)) for part in self._parts
        ]
        spans = [(part, lo, hi) for part, lo, hi in spans if hi > lo] or [
            (self._parts[0], start, start)
        ]
        pieces = [(*self._part_rows(part, lo, hi), hi - lo) for part, lo, hi in spans]
        # The shape of a blank part: a zero-row part of a segment with estimates.
        first = next((p for p in self._parts if p.estimates is not None), None)
        template = (
            None if first is None else self._part_rows(first, first.rows.start, first.rows.start)[0]
        )
        if template is None:  # pragma: no cover - estimate_segments estimates one at least
            raise AssertionError("FlightRows: no segment has estimates")
        lengths = [n for _, _, n in pieces]
        offsets = [off for _, off, _ in pieces]
        joined = concat_parts(
            [p[0] if p is not None else blank_like(template[0], 0, n) for p, _, n in pieces],
            lengths,
            offsets,
        )
        estimators = {
            name: concat_parts(
                [
                    p[1][name] if p is not None else blank_like(template[1][name], 0, n)
                    for p, _, n in pieces
                ],
                lengths,
                offsets,
            )
            for name in self._names
        }
        return joined, estimators

    def _part_rows(
        self, part: SegmentEstimates, lo: int, hi: int
    ) -> tuple[tuple[RowEstimates, dict[str, RowEstimates]] | None, int]:
        """Rows ``lo:hi`` (inside the segment) from its estimates; None without a fix.

        Only the few fixes these rows need (:func:`~zsb_replay.filter.fixes_for_rows`) are
        looked at, so a row group's work and temporaries follow its own rows and fixes,
        not the segment's.

        Returns:
            (the rows or None, the flight's index of the fix their ``fix_index`` counts from).
        """
        if part.estimates is None:
            return None, int(part.fixes.start)
        f = self._flight
        s0 = int(part.rows.start)
        base_ns = f.t_ns[s0]
        fx = part.fixes
        used = fixes_for_rows(f.fix_row[fx], f.fix_dt_s[fx], lo, hi)
        k = slice(fx.start + used.start, fx.start + used.stop)
        grid: RowGrid = (
            (f.fix_t_ns[k] - base_ns).astype(np.float64) * 1e-9,
            f.fix_row[k] - lo,
            f.fix_dt_s[k],
            f.fix_dl_m[k],
            (f.t_ns[lo:hi] - base_ns).astype(np.float64) * 1e-9,
            f.filter_baro_between(lo, hi),
        )
        return part.estimates.rows(self._params, grid, used), int(k.start)


def after_tuning(warnings: tuple[str, ...], tuning: TuneResult) -> tuple[str, ...]:
    """The filter's warnings, the consistency warning's "--tune" advice replaced once tuned.

    Tuning chooses the noise levels that bridge outages best (``ml-cv``), which need not
    make every fix's NIS consistent; advising ``--tune`` after it ran would send the user
    in a circle.
    """
    note = (
        f"; tuning ran ({tuning.method}, chose {tuning.choice}): its choice is what bridged "
        "the internal outages best, which need not fit every fix, so the uncertainty band "
        "may be too narrow or too wide (zsb-replay validate measures its cover)"
    )
    return tuple(
        line[: -len(NIS_TUNE_ADVICE)] + note if line.endswith(NIS_TUNE_ADVICE) else line
        for line in warnings
    )


def estimate_segments(
    params: ZsbParams, flight: AlignedFlight, **kw: Any
) -> tuple[Estimates, FlightRows]:
    """:func:`estimate` once per segment of the flight (split at logger gaps), joined.

    Each segment is estimated on its own fixes (the filter restarts at its first fix);
    the per-fix outputs are concatenated (:func:`zsb_replay.segments.concat_parts`). The
    per-row estimates are left to the returned :class:`FlightRows`, which computes them for
    any slice of rows. Arguments as :func:`estimate`.

    Returns:
        (the joined per-fix estimates, the flight's rows on demand).
    """
    from .segments import concat_parts

    bounds = flight.segment_bounds()
    parts = [
        SegmentEstimates(rows, fixes, None)
        if fixes.stop <= fixes.start and len(bounds) > 1
        else SegmentEstimates(rows, fixes, estimate(params, fix_inputs(flight, fixes), **kw))
        for rows, fixes in bounds
    ]
    done = [p for p in parts if p.estimates is not None]
    lengths = [p.fixes.stop - p.fixes.start for p in done]
    starts = [int(p.fixes.start) for p in done]
    ests = [p.estimates for p in done if p.estimates is not None]

    def joined(name: str) -> Any:
        values = [getattr(e, name) for e in ests]
        return None if values[0] is None else concat_parts(values, lengths, starts)

    whole = Estimates(
        zsb=joined("zsb"),
        smoother=joined("smoother"),
        kf2=joined("kf2"),
        kf2_smooth=joined("kf2_smooth"),
        imm=joined("imm"),
        kernel=ests[0].kernel,
    )
    return whole, FlightRows(params, flight, parts)


def replay(
    path: Path | str,
    config: Config | None = None,
    read_options: ReadOptions | None = None,
    *,
    smooth: bool = False,
    compare: tuple[str, ...] = (),
    kernel: str | None = None,
    tune: bool | None = None,
) -> ReplayResult:
    """Replay one log through the ZSB filter, in memory.

    Args:
        path: The log (file, or ROS 2 bag directory).
        config: The configuration (defaults if None). ``alignment.time_source`` decides
            the time stamps used, whatever ``read_options.time_source`` says.
        read_options: Channel choice and format options.
        smooth: Also run the forward-backward smoother (and KF2's RTS smoother).
        compare: Comparator estimators to run beside the ZSB (names of :data:`COMPARATORS`).
        kernel: ``"auto"``, ``"compiled"`` or ``"numpy"``: which form of the ZSB loop runs
            (same results to rounding); None reads ``ZSB_REPLAY_KERNEL`` (default auto:
            the compiled kernel when it loads). See :mod:`zsb_replay.kernel`.
        tune: Learn the noise levels and GPS delay first (algorithm.md §9); None follows
            ``[tune] enabled``. The replay then runs with the learnt values.

    Returns:
        The result.

    Raises:
        ZsbError: Any problem with the log or the configuration.
    """
    from .kernel import kernel_from_env, select_kernel

    path = Path(path)
    wanted = kernel_from_env() if kernel is None else kernel
    config = config or Config()
    compare = parse_compare(",".join(compare))
    options = dataclasses.replace(
        read_options or ReadOptions(), time_source=config.alignment.time_source
    )
    timings: dict[str, float] = {}
    t = time.perf_counter()
    reader = open_log(path, options)
    digest = _hash_in_background(path)  # hashlib releases the GIL: overlaps the read
    log = reader.read()
    del reader  # it holds the raw payloads (0.4 GB for a 10-hour flight); the log has its data
    release_freed_memory()  # the decoding's freed buffers (0.1 GB for a 100-hour MCAP)
    timings["read_s"] = time.perf_counter() - t
    log.source.sha256 = digest()
    for line in log.source.warnings:
        logger.warning("%s: %s", path, line)

    t = time.perf_counter()
    flight = align(log, config, pressure_unit=options.pressure_unit)
    source = log.source
    del log  # the aligned flight holds copies of everything the rest needs
    release_freed_memory()
    timings["align_s"] = time.perf_counter() - t

    params = make_params(config, flight.h0_m)
    kernel_used = select_kernel(wanted, estimator_of(params))
    do_tune = (config.tune.enabled if tune is None else tune) and tunable(
        longest_segment(flight).fix_t_s, config
    )
    # Tuning chooses the share itself (on its fixes): no need for the two full runs.
    model_choice = (
        None
        if do_tune
        else choose_gps_model(config, params, flight, "auto" if wanted == "auto" else kernel_used)
    )
    if model_choice is not None:
        params = dataclasses.replace(params, gps_share=model_choice[0])
        logger.info(
            "%s: correlated GPS share %g chosen by likelihood (%s)",
            path,
            model_choice[0],
            ", ".join(f"{k:g}: {v:.1f}" for k, v in model_choice[1].items()),
        )
    if do_tune or smooth:  # tuning and --smooth run the smoother's backward pass
        select_kernel(wanted, "zsb_rts")  # loaded behind the compile lock
    tuning: TuneResult | None = None
    if do_tune:
        t = time.perf_counter()
        tuning = tune_flight(
            params, tune_data(longest_segment(flight), config), config, kernel_used, str(path)
        )
        theta = tuning.theta
        flight = delay_gps(flight, theta.gps_delay_s - config.alignment.gps_delay_s)
        flight = correct_speed(flight, theta.speed_term_s2_per_m)
        flight = scale_gps_variance(flight, theta.gps_scale)
        params = apply_theta(make_params(config, flight.h0_m), theta)
        timings["tune_s"] = time.perf_counter() - t
        release_freed_memory()  # tuning's per-row arrays
    est, flight_rows = estimate_segments(
        params,
        flight,
        smooth=smooth,
        compare=compare,
        kernel=wanted,
        kernel_used=kernel_used,
        timings_s=timings,
    )
    release_freed_memory()  # the estimators' work arrays
    zsb = est.zsb
    if tuning is not None:
        zsb = dataclasses.replace(zsb, warnings=after_tuning(zsb.warnings, tuning))
        est = dataclasses.replace(est, zsb=zsb)
    kernel_used = est.kernel
    for line in zsb.warnings:
        logger.warning("%s: %s", path, line)
    if zsb.gated is not None and zsb.gated.any():
        # Gated fixes reached the filter but did not update it: not "used".
        n_gated = int(np.count_nonzero(zsb.gated))
        flight.counts["fixes_gated"] = n_gated
        flight.counts["fixes_used"] = flight.n_fixes - n_gated
        rejected = flight.counts.setdefault("fixes_rejected", {})
        rejected["innovation_gate"] = n_gated
    if zsb.reacquired is not None and zsb.reacquired.any():
        flight.counts["bias_reacquired"] = int(np.count_nonzero(zsb.reacquired))
    tuned = [] if tuning is None else tuning.warnings  # logged by tune_flight
    warnings = [*source.warnings, *flight.warnings, *tuned, *zsb.warnings]
    return ReplayResult(
        flight=flight,
        source=source,
        config=config,
        params=params,
        zsb=zsb,
        row_source=flight_rows,
        smoother=est.smoother,
        estimator_names=est.names,
        warnings=warnings,
        timings_s=timings,
        kernel=kernel_used,
        gps_share_loglik={} if model_choice is None else model_choice[1],
        tuning=tuning,
    )


def run(
    path: Path | str,
    output: Path | str,
    config: Config | None = None,
    read_options: ReadOptions | None = None,
    *,
    force: bool = False,
    smooth: bool = False,
    compare: tuple[str, ...] = (),
    tune: bool | None = None,
    before_write: Callable[[ReplayResult], None] | None = None,
) -> ReplayResult:
    """Replay a log and write the Parquet output atomically.

    Args:
        path: The log.
        output: The Parquet file to write.
        config: The configuration (defaults if None).
        read_options: Channel choice and format options.
        force: Replace an existing output.
        smooth: Also run the forward-backward smoother.
        compare: Comparator estimators to run (names of :data:`COMPARATORS`).
        tune: Learn the noise levels first (None: ``[tune] enabled``).
        before_write: Called with the result before it is written (``run --validate``
            adds its outage validation to the result there).

    Returns:
        The result that was written.

    Raises:
        OutputError: The output exists (without ``force``), is the log or lies inside a
            bag directory given as the log, is a directory or not a regular file, or
            cannot be written; this is checked before the log is read, so no work is
            wasted.
        ZsbError: Any problem with the log or the configuration.
    """
    from .atomic import check_output_path
    from .output.parquet import write_parquet

    output = Path(output)
    check_output_path(output, force=force, inputs=(Path(path),))
    result = replay(path, config, read_options, smooth=smooth, compare=compare, tune=tune)
    if before_write is not None:
        before_write(result)
    t = time.perf_counter()
    write_parquet(result, output, force=force)
    result.timings_s["write_s"] = time.perf_counter() - t
    return result
