"""The whole job: read a log, align it, run the ZSB filter, compensate every baro sample.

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

from .align import AlignedFlight, align
from .config import Config
from .errors import ConfigError, LogError
from .filter import (
    FixInputs,
    RowEstimates,
    SmootherOutput,
    ZsbOutput,
    ZsbParams,
    compensate,
    compiled_status,
    estimator_of,
    imm_rows,
    kf2_filter,
    kf2_rows,
    kf2_rts,
    run_imm_filter,
    run_zsb_filter,
    smooth_rows,
    zsb_smooth,
)
from .readers import ReadOptions, open_log
from .result import ReplayResult

__all__ = [
    "COMPARATORS",
    "Estimates",
    "ReplayResult",
    "choose_gps_model",
    "estimate",
    "estimate_segments",
    "file_sha256",
    "make_params",
    "parse_compare",
    "replay",
    "run",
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
    for p in files:
        if path.is_dir():
            digest.update(p.relative_to(path).as_posix().encode())
        with p.open("rb") as fh:
            while chunk := fh.read(1 << 20):
                digest.update(chunk)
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
    """What the estimators produced for one aligned flight (or one segment of it).

    Attributes:
        zsb: The ZSB filter's per-fix outputs.
        rows: The ZSB's per-row estimates.
        smoother: The smoother's per-fix output (``smooth=True``), else None.
        estimators: Per-row estimates of the other estimators, by name.
        kernel: The form of the ZSB loop that ran: ``"compiled"`` or ``"numpy"``.
    """

    zsb: ZsbOutput
    rows: RowEstimates
    smoother: SmootherOutput | None
    estimators: dict[str, RowEstimates]
    kernel: str


def estimate(
    params: ZsbParams,
    flight: AlignedFlight,
    *,
    smooth: bool = False,
    compare: tuple[str, ...] = (),
    kernel: str = "auto",
    kernel_used: str = "numpy",
    timings_s: dict[str, float] | None = None,
) -> Estimates:
    """Run the ZSB filter (and the smoother and comparators asked for) on an aligned flight.

    Args:
        params: Filter parameters.
        flight: The aligned baro/GPS table.
        smooth: Also run the smoother (and KF2's RTS smoother).
        compare: Comparator names of :data:`COMPARATORS`.
        kernel: The kernel asked for (``"auto"``, ``"compiled"``, ``"numpy"``).
        kernel_used: The kernel :func:`zsb_replay.kernel.select_kernel` chose for it.
        timings_s: Where to add the stage times (s), if given.

    Returns:
        The estimates.
    """
    timings = {} if timings_s is None else timings_s
    t = time.perf_counter()
    fixes = FixInputs(
        z_baro_m=flight.fix_baro_m,
        z_ref_m=flight.fix_gps_alt_m,
        r_ref_m2=flight.fix_var_m2,
        dt_s=flight.fix_dt_s,
        dl_m=flight.fix_dl_m,
    )
    zsb = run_zsb_filter(params, fixes, "auto" if kernel == "auto" else kernel_used)
    status = compiled_status(estimator_of(params)) if kernel_used == "compiled" else (True, "")
    if not status[0]:  # the compiled kernel failed; numpy ran
        logger.debug("ZSB kernel: numpy (the compiled kernel failed: %s)", status[1])
        kernel_used = "numpy"
    grid = (
        flight.fix_t_s,
        flight.fix_row,
        flight.fix_dt_s,
        flight.fix_dl_m,
        flight.t_s,
        flight.filter_baro_m,
    )
    rows = compensate(params, zsb, *grid)
    timings["filter_s"] = timings.get("filter_s", 0.0) + time.perf_counter() - t

    t = time.perf_counter()
    smoother: SmootherOutput | None = None
    estimators: dict[str, RowEstimates] = {}
    if smooth:
        smoother = zsb_smooth(params, fixes, zsb, kernel=kernel_used)
        estimators["smooth"] = smooth_rows(params, smoother, *grid)
    if "kf2" in compare:
        kf2 = kf2_filter(params, fixes)
        estimators["kf2"] = kf2_rows(params, kf2, *grid, causal=True)
        if smooth:
            rts = kf2_rts(params, fixes, kf2)
            estimators["kf2_smooth"] = kf2_rows(params, rts, *grid, causal=False)
    if "imm" in compare:
        from .kernel import select_kernel

        imm_kernel = select_kernel(kernel, "imm")
        imm = run_imm_filter(params, fixes, "auto" if kernel == "auto" else imm_kernel)
        estimators["imm"] = imm_rows(params, imm, *grid)
    if smooth or compare:
        timings["estimators_s"] = timings.get("estimators_s", 0.0) + time.perf_counter() - t
    return Estimates(zsb, rows, smoother, estimators, kernel_used)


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

    fixes = FixInputs(
        z_baro_m=flight.fix_baro_m,
        z_ref_m=flight.fix_gps_alt_m,
        r_ref_m2=flight.fix_var_m2,
        dt_s=flight.fix_dt_s,
        dl_m=flight.fix_dl_m,
    )
    return choose_gps_share(params, fixes, run=lambda p, f: run_zsb_filter(p, f, kernel))


def estimate_segments(params: ZsbParams, flight: AlignedFlight, **kw: Any) -> Estimates:
    """:func:`estimate` once per segment of the flight (split at logger gaps), joined.

    Each segment is estimated on its own slice (the filter restarts at its first fix);
    the per-fix and per-row outputs are concatenated (:func:`zsb_replay.segments.concat_parts`);
    a segment without a fix gets blank rows (NaN). Arguments as :func:`estimate`.
    """
    from .segments import blank_like, concat_parts

    bounds = flight.segment_bounds()
    if len(bounds) == 1:
        return estimate(params, flight, **kw)
    parts: list[Estimates | None] = []
    for rows, fixes in bounds:
        has_fix = fixes.stop > fixes.start
        parts.append(estimate(params, flight.segment(rows, fixes), **kw) if has_fix else None)
    done = [p for p in parts if p is not None]
    template = done[0]
    n_template = len(template.rows.a)
    row_parts: list[RowEstimates] = []
    row_lengths = [rows.stop - rows.start for rows, _ in bounds]
    fix_offsets = [fixes.start for _, fixes in bounds]
    for part, n in zip(parts, row_lengths, strict=True):
        row_parts.append(
            part.rows if part is not None else blank_like(template.rows, n_template, n)
        )
    with_fix = [i for i, p in enumerate(parts) if p is not None]
    fix_lengths = [bounds[i][1].stop - bounds[i][1].start for i in with_fix]
    fix_starts = [fix_offsets[i] for i in with_fix]
    estimators: dict[str, RowEstimates] = {}
    for name in template.estimators:
        est_parts = [
            p.estimators[name] if p is not None else blank_like(template.rows, n_template, n)
            for p, n in zip(parts, row_lengths, strict=True)
        ]
        estimators[name] = concat_parts(est_parts, row_lengths, fix_offsets)
    smoother = None
    if template.smoother is not None:
        smoother = concat_parts(
            [p.smoother for p in done if p.smoother is not None], fix_lengths, fix_starts
        )
    return Estimates(
        zsb=concat_parts([p.zsb for p in done], fix_lengths, fix_starts),
        rows=concat_parts(row_parts, row_lengths, fix_offsets),
        smoother=smoother,
        estimators=estimators,
        kernel=template.kernel,
    )


def replay(
    path: Path | str,
    config: Config | None = None,
    read_options: ReadOptions | None = None,
    *,
    smooth: bool = False,
    compare: tuple[str, ...] = (),
    kernel: str | None = None,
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
    timings["read_s"] = time.perf_counter() - t
    log.source.sha256 = digest()
    for line in log.source.warnings:
        logger.warning("%s: %s", path, line)

    t = time.perf_counter()
    flight = align(log, config, pressure_unit=options.pressure_unit)
    source = log.source
    del log  # the aligned flight holds copies of everything the rest needs
    timings["align_s"] = time.perf_counter() - t

    params = make_params(config, flight.h0_m)
    kernel_used = select_kernel(wanted, estimator_of(params))
    model_choice = choose_gps_model(
        config, params, flight, "auto" if wanted == "auto" else kernel_used
    )
    if model_choice is not None:
        params = dataclasses.replace(params, gps_share=model_choice[0])
        logger.info(
            "%s: correlated GPS share %g chosen by likelihood (%s)",
            path,
            model_choice[0],
            ", ".join(f"{k:g}: {v:.1f}" for k, v in model_choice[1].items()),
        )
    est = estimate_segments(
        params,
        flight,
        smooth=smooth,
        compare=compare,
        kernel=wanted,
        kernel_used=kernel_used,
        timings_s=timings,
    )
    zsb = est.zsb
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
    warnings = [*source.warnings, *flight.warnings, *zsb.warnings]
    return ReplayResult(
        flight=flight,
        source=source,
        config=config,
        params=params,
        zsb=zsb,
        rows=est.rows,
        smoother=est.smoother,
        estimators=est.estimators,
        warnings=warnings,
        timings_s=timings,
        kernel=kernel_used,
        gps_share_loglik={} if model_choice is None else model_choice[1],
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
    result = replay(path, config, read_options, smooth=smooth, compare=compare)
    t = time.perf_counter()
    write_parquet(result, output, force=force)
    result.timings_s["write_s"] = time.perf_counter() - t
    return result
