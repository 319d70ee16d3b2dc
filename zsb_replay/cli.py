"""The ``zsb-replay`` command line: a thin layer over :mod:`zsb_replay.pipeline`.

``zsb-replay LOG -o OUT.parquet`` is the main job (the same as ``zsb-replay run ...``).
Heavy modules are imported inside the commands, so ``--help`` starts fast. The options,
config loading and error handling that ``batch`` shares are in :mod:`zsb_replay.cli_options`.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from . import __version__
from .cli_options import VALIDATE_WINDOW_S, VALIDATE_WINDOWS, validate_window_options
from .cli_options import config_options as _config_options
from .cli_options import handle_errors as _handle_errors
from .cli_options import load_command_config as _config
from .cli_options import read_options as _read_options
from .cli_options import reading_options as _reading_options
from .cli_options import tune_option as _tune_option
from .errors import EXIT_INTERRUPTED, ConfigError
from .safety import escape_text, same_path

__all__ = ["main"]

logger = logging.getLogger("zsb_replay")

# Set by a command whose work is complete and whose outputs are closed (``run``): the
# console entry point (:func:`entry`) may then end the process without the interpreter's
# teardown.
_DONE: list[bool] = []


class _DefaultGroup(click.Group):
    """A group whose unknown first word is a log path for the default ``run`` command."""

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            return "run", self.commands["run"], args
        return super().resolve_command(ctx, args)

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        """Run the command line; every usage error is one line plus a hint (exit 2).

        Click's own usage block (four lines and the usage text) is replaced by
        ``zsb-replay: error: <what is wrong> (see 'zsb-replay CMD --help')``.
        """
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, False, **extra)
        except click.UsageError as exc:
            path = exc.ctx.command_path if exc.ctx is not None else "zsb-replay"
            click.echo(
                f"zsb-replay: error: {escape_text(exc.format_message())} "
                f"(see '{escape_text(path)} --help')",
                err=True,
            )
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(f"zsb-replay: error: {escape_text(exc.format_message())}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("zsb-replay: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        sys.exit(rv if isinstance(rv, int) else 0)

    def format_usage(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        formatter.write_usage(ctx.command_path, "[OPTIONS] LOG -o OUT.parquet [RUN OPTIONS]")
        formatter.write_usage(ctx.command_path, "[OPTIONS] COMMAND [ARGS]...", prefix="       ")


class _LevelFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"zsb-replay: {record.levelname.lower()}: {escape_text(record.getMessage())}"


def _setup_logging(verbose: int, quiet: int) -> None:
    level = logging.WARNING - 10 * verbose + 10 * quiet
    root = logging.getLogger("zsb_replay")
    root.setLevel(max(logging.DEBUG, min(level, logging.CRITICAL)))
    ours = [h for h in root.handlers if getattr(h, "_zsb", False)]
    if ours:
        # A later call in the same process (from Python, a test runner) writes to the
        # sys.stderr of now, not to the one of the first call.
        for h in ours:
            if isinstance(h, logging.StreamHandler):
                h.setStream(sys.stderr)
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_LevelFormatter())
        handler._zsb = True  # type: ignore[attr-defined]
        root.addHandler(handler)
    root.propagate = False


@click.group(cls=_DefaultGroup, invoke_without_command=True)
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
@click.option("-q", "--quiet", count=True, help="Less log output (errors only).")
@click.version_option(__version__, prog_name="zsb-replay")
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: int) -> None:
    r"""Replay UAV flight logs through the Zero-Scan-Back baro/GPS filter.

    The main job: zsb-replay LOG -o OUT.parquet (the same as 'zsb-replay run').
    LOG is an MCAP file, a ROS 1 bag, a ROS 2 bag directory, a CSV file, a PX4 ULog
    (.ulg), an ArduPilot DataFlash log (.bin) or an IGC flight-recorder file (.igc).

    \b
    Examples:
      zsb-replay inspect flight.ulg
      zsb-replay flight.ulg -o flight.parquet --report flight.html
      zsb-replay batch flights/ -o out/ --jobs 2
    """
    _setup_logging(verbose, quiet)
    ctx.meta["verbose"] = verbose > 0
    ctx.meta["quiet"] = quiet > 0
    if ctx.invoked_subcommand is None:
        click.echo(ctx.get_help())


@main.command()
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), required=True, help="Parquet file to write."
)
@click.option("--force", is_flag=True, help="Replace an existing output.")
@click.option("--smooth", is_flag=True, help="Also write the forward-backward smoothed estimates.")
@click.option(
    "--compare",
    metavar="NAMES",
    default="",
    help="Comparator estimators beside the ZSB, comma-separated: kf2, imm.",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(path_type=Path),
    default=None,
    metavar="FILE",
    help="Also build a report (.html or .pdf) from the written Parquet file.",
)
@_tune_option
@click.option(
    "--validate",
    "validate_flag",
    is_flag=True,
    help="Also cut GPS outages into the log and store how every estimator bridged them "
    "(the table of 'zsb-replay validate') in the metadata and the report.",
)
@validate_window_options()
@_config_options
@_reading_options
@_handle_errors
def run(
    log: Path,
    output: Path,
    force: bool,
    smooth: bool,
    compare: str,
    report_path: Path | None,
    tune: bool | None,
    validate_flag: bool,
    validate_windows: int,
    validate_window_s: float,
    **kw: Any,
) -> None:
    """Replay LOG and write the compensated height to a Parquet file."""
    from .atomic import check_output_path
    from .pipeline import ReplayResult, parse_compare
    from .pipeline import run as run_pipeline

    if report_path is not None and same_path(report_path, output):
        raise ConfigError(
            f"{report_path}: --report names the same file as -o; give the report its own "
            "name (.html or .pdf)",
            key="--report",
        )
    config_path = kw.get("config_path")
    inputs = [log, *([Path(config_path)] if config_path else [])]
    # Data safety first: an output that is an input, a directory or a device is exit 4.
    check_output_path(output, force=force, inputs=inputs)
    if output.suffix.lower() not in (".parquet", ".pq"):
        raise ConfigError(
            f"{output}: the output is a Parquet file; name it .parquet or .pq (for a report "
            "use --report FILE.html or .pdf)",
            key="--output",
        )
    config = _config(kw)
    options = _read_options(kw)
    names = parse_compare(compare)
    if report_path is not None:
        from .report import check_report_output

        check_report_output(report_path, force=force, option="--report", inputs=inputs)

    def add_validation(result: ReplayResult) -> None:
        from .validate import validate_result

        table = validate_result(
            result, count=validate_windows, width_s=validate_window_s, tune=tune
        )
        result.validation = table.to_dict()
        if not click.get_current_context().find_root().meta.get("quiet"):
            click.echo(table.format(), err=True)

    result = run_pipeline(
        log, output, config, options, force=force, smooth=smooth, compare=names, tune=tune,
        before_write=add_validation if validate_flag else None,
    )  # fmt: skip
    _log_run_details(result)
    if not click.get_current_context().find_root().meta.get("quiet"):
        click.echo(
            f"zsb-replay: wrote {escape_text(output)}: {_success_counts(result)}"
            + _tuning_text(result),
            err=True,
        )
    if report_path is not None:
        from .report import build_report

        build_report(output, report_path, force=force)
        if not click.get_current_context().find_root().meta.get("quiet"):
            click.echo(f"zsb-replay: wrote {escape_text(report_path)}", err=True)
    _DONE.append(True)


def _tuning_text(result: Any) -> str:
    """``; tuned (ml-cv): ...`` for the success line, or "" without tuning."""
    from .filter.tune import theta_text

    tuning = result.tuning
    if tuning is None:
        return ""
    return (
        f"; tuned ({tuning.method}, {tuning.choice}): {theta_text(tuning.theta)}, "
        f"log L {tuning.loglik:.1f} (default {tuning.loglik_default:.1f})"
    )


@main.command("validate")
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "--windows",
    type=click.IntRange(min=1),
    default=VALIDATE_WINDOWS,
    show_default=True,
    help="Number of GPS outages K cut into the log.",
)
@click.option(
    "--window-s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=VALIDATE_WINDOW_S,
    show_default=True,
    help="Length W of each outage (s).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the result to OUT.json (everything) or OUT.csv (the table).",
)
@click.option("--force", is_flag=True, help="Replace an existing output.")
@_tune_option
@_config_options
@_reading_options
@_handle_errors
def validate_cmd(
    log: Path,
    windows: int,
    window_s: float,
    as_json: bool,
    output: Path | None,
    force: bool,
    tune: bool | None,
    **kw: Any,
) -> None:
    """Cut K GPS outages of W s into LOG and measure how every estimator bridges them.

    The outages are evenly placed over the middle 70 % of the GPS span; forward ZSB,
    smoothed ZSB, KF2, KF2 RTS, IMM and the interpolated-offset baseline run on the same
    aligned table. Prints RMS and worst error inside the outages and the share of
    withheld fixes inside +-2 sigma, per estimator.
    """
    from .validate import validate_log, write_validation

    config = _config(kw)
    options = _read_options(kw)
    if output is not None:
        from .atomic import check_output_path

        if output.suffix.lower() not in (".json", ".csv"):
            raise ConfigError(f"write .json or .csv, got {output.name!r}", key="--output")
        config_path = kw.get("config_path")
        check_output_path(
            output, force=force, inputs=[log, *([Path(config_path)] if config_path else [])]
        )
    result = validate_log(log, config, options, count=windows, width_s=window_s, tune=tune)
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2))
    else:
        click.echo(f"{log}: {result.format()}")
    if output is not None:
        write_validation(result, output, force=force, inputs=(log,))
        if not click.get_current_context().find_root().meta.get("quiet"):
            click.echo(f"zsb-replay: wrote {output}", err=True)


def _success_counts(result: Any) -> str:
    """The success line's figures, the same as the output's metadata ``counts``.

    A fix the innovation gate rejected is not "used": the line says ``N fixes used (G
    gated, R not used)`` with N = ``counts.fixes_used``, G = ``counts.fixes_gated`` and R
    the fixes the alignment rejected (``counts.fixes_rejected``).
    """
    counts = result.counts()
    rejected = sum(counts.get("fixes_rejected", {}).values())
    gated = int(counts.get("fixes_gated", 0) or 0)
    used = int(counts.get("fixes_used", result.flight.n_fixes - gated))
    fin = result.final_estimates()
    n_seg = result.flight.n_segments
    segments = f"{n_seg} segments (logger gaps), " if n_seg > 1 else ""
    not_used = f"{gated} gated, {rejected} not used" if gated else f"{rejected} not used"
    return (
        f"{result.flight.n_rows} rows, {segments}{used} fixes used ({not_used}), "
        f"a = {fin['a']:.4f} +- {fin['a_std']:.4f}, "
        f"b = {fin['b_m']:.2f} +- {fin['b_std_m']:.2f} m, "
        f"{len(result.warnings)} warning(s)"
    )


def _log_run_details(result: Any) -> None:
    """With -v: the channels used and why, the kernel, and the time of every stage."""
    if not logger.isEnabledFor(logging.INFO):
        return
    source = result.source.to_dict()
    for role in ("baro", "gps"):
        channel = source.get(f"{role}_channel") or {}
        if channel.get("topic"):
            logger.info(
                "%s channel: %s (%s, %s messages)",
                role,
                channel.get("topic"),
                channel.get("msgtype") or "-",
                channel.get("count", "?"),
            )
    for line in source.get("selection", []) or []:
        logger.info("selection: %s", line)
    logger.info("kernel: %s (ZSB loop)", result.kernel)
    stages = ", ".join(f"{k.removesuffix('_s')} {v:.3f} s" for k, v in result.timings_s.items())
    if stages:
        logger.info("stage timings: %s", stages)


@main.command("config")
@click.option(
    "--check",
    "check_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Validate this config file instead of printing the defaults.",
)
@_handle_errors
def config_cmd(check_path: Path | None) -> None:
    """Print the default configuration as commented TOML (or check a file)."""
    from .config import DEFAULT_TOML, check_config
    from .errors import EXIT_CONFIG

    if check_path is None:
        click.echo(DEFAULT_TOML, nl=False)
        return
    problems = check_config(check_path)
    if not problems:
        click.echo(f"{escape_text(check_path)}: ok")
        return
    # Every problem at once, one line each, so one edit fixes them all.
    for exc in problems:
        click.echo(f"zsb-replay: error: {escape_text(exc)}", err=True)
    if len(problems) > 1:
        click.echo(f"zsb-replay: {len(problems)} problems in {escape_text(check_path)}", err=True)
    click.get_current_context().exit(EXIT_CONFIG)


@main.command()
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    required=True,
    help="Log to write (file, or directory for ROS 2 bags).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["mcap", "mcap-ros1", "ros1", "ros2", "ros2-mcap", "csv", "igc"]),
    default=None,
    help="Container (default: from the suffix: .mcap, .bag, .csv, .igc, none = ROS 2 bag dir).",
)
@click.option(
    "--profile",
    type=click.Choice(["multirotor", "glider", "balloon"]),
    default="multirotor",
    show_default=True,
    help="Flight shape: multirotor legs (600 s), glider thermals and glides (4 h), "
    "balloon ascent to 35 km, burst and descent (10,000 s).",
)
@click.option("--duration-s", type=float, default=None, help="Flight length (s; by profile).")
@click.option("--baro-rate-hz", type=float, default=None, help="By profile: 20, 1, 1 Hz.")
@click.option("--gps-rate-hz", type=float, default=None, help="By profile: 5, 1, 1 Hz.")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed.")
@click.option(
    "--outage",
    "outages",
    multiple=True,
    metavar="START:END",
    help="GPS outage from START to END seconds (repeatable), e.g. 600:900.",
)
@click.option("--a0", type=float, default=None, help="Initial true scale-factor error.")
@click.option("--b0-m", type=float, default=None, help="Initial true bias (m).")
@click.option("--gps-std-m", type=float, default=None, help="Typical GPS vertical 1-sigma (m).")
@click.option(
    "--gps-tau-s",
    type=float,
    default=None,
    help="Time constant of the correlated part of the GPS error (s; default 30).",
)
@click.option(
    "--gps-correlated-share",
    type=float,
    default=None,
    help="Share of the GPS error variance that is correlated, 0-1 (default 0: white).",
)
@click.option(
    "--cruise-agl-m",
    type=float,
    default=None,
    help="Cruise height above take-off (m); more height gives more climb (multirotor: 120).",
)
@click.option("--no-gps-variance", is_flag=True, help="Fixes report no vertical accuracy.")
@click.option("--force", is_flag=True, help="Replace an existing output.")
@_config_options
@_handle_errors
def simulate(
    output: Path,
    fmt: str | None,
    profile: str,
    duration_s: float | None,
    baro_rate_hz: float | None,
    gps_rate_hz: float | None,
    seed: int,
    outages: tuple[str, ...],
    a0: float | None,
    b0_m: float | None,
    gps_std_m: float | None,
    gps_tau_s: float | None,
    gps_correlated_share: float | None,
    cruise_agl_m: float | None,
    no_gps_variance: bool,
    force: bool,
    **kw: Any,
) -> None:
    """Write a simulated flight (with its truth) from the paper's error model.

    The process noise of the true a and b random walks is the config's [process_noise].
    """
    import dataclasses

    from .simulate import SimulationParams, parse_outage, profile_defaults, simulate_flight
    from .writers import format_for_path, write_flight

    kw["time_source"] = None
    config = _config(kw)
    pn = config.process_noise
    changes: dict[str, Any] = dict(profile_defaults(profile))
    for name, given in (
        ("duration_s", duration_s),
        ("baro_rate_hz", baro_rate_hz),
        ("gps_rate_hz", gps_rate_hz),
    ):
        if given is not None:
            changes[name] = given
    changes.update(
        {
            "profile": profile,
            "outages": tuple(parse_outage(o) for o in outages),
            "q_a_per_m": pn.q_a_per_m,
            "q_a_per_s": pn.q_a_per_s,
            "q_b_per_m": pn.q_b_per_m,
            "q_b_per_s": pn.q_b_per_s,
            "gps_reports_variance": not no_gps_variance,
        }
    )
    for name, value in (
        ("a0", a0),
        ("b0_m", b0_m),
        ("gps_std_m", gps_std_m),
        ("gps_tau_s", gps_tau_s),
        ("gps_correlated_share", gps_correlated_share),
        ("cruise_agl_m", cruise_agl_m),
    ):
        if value is not None:
            changes[name] = value
    params = dataclasses.replace(SimulationParams(), **changes)
    flight = simulate_flight(params, seed=seed)
    fmt = fmt or format_for_path(output)
    write_flight(output, flight.streams, fmt, force=force)
    if not click.get_current_context().find_root().meta.get("quiet"):
        s = flight.streams
        click.echo(
            f"zsb-replay: wrote {output} ({fmt}): {len(s.baro_t_ns)} baro, "
            f"{len(s.gps_t_ns)} GPS messages, {params.duration_s:g} s ({profile}), seed {seed}",
            err=True,
        )


@main.command()
@click.argument("parquet", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    required=True,
    help="Report to write: .html (self-contained) or .pdf.",
)
@click.option("--force", is_flag=True, help="Replace an existing report.")
@click.option(
    "--clock",
    type=click.Choice(["elapsed", "utc"]),
    default="elapsed",
    show_default=True,
    help="Time axis: time since the first baro sample, or a UTC clock (logs with UTC times).",
)
@_handle_errors
def report(parquet: Path, output: Path, force: bool, clock: str) -> None:
    """Build an HTML or PDF report from a Parquet file written by 'zsb-replay run'."""
    from .report import build_report

    build_report(parquet, output, force=force, clock=clock)
    if not click.get_current_context().find_root().meta.get("quiet"):
        click.echo(f"zsb-replay: wrote {escape_text(output)}", err=True)


from .batch.command import batch as _batch  # noqa: E402  (click and stdlib only)
from .cli_inspect import inspect as _inspect  # noqa: E402  (click and stdlib only)

main.add_command(_batch)
main.add_command(_inspect)

#: Each command's line in ``zsb-replay --help`` (whole, never cut with "...") and the
#: examples its own ``--help`` ends with.
_HELP: dict[str, tuple[str, tuple[str, ...]]] = {
    "run": (
        "Replay a log into a Parquet file (the default command).",
        (
            "zsb-replay run flight.mcap -o flight.parquet",
            "zsb-replay flight.bin -o flight.parquet --smooth --compare kf2,imm --report f.html",
        ),
    ),
    "inspect": (
        "List a log's channels and the baro and GPS a replay would use.",
        (
            "zsb-replay inspect flight.ulg",
            "zsb-replay inspect flight.ulg --all",
            "zsb-replay inspect DATALOG.TXT --json",
        ),
    ),
    "config": (
        "Print the default configuration, or check a file.",
        ("zsb-replay config > zsb.toml", "zsb-replay config --check zsb.toml"),
    ),
    "simulate": (
        "Write a simulated flight with its truth.",
        (
            "zsb-replay simulate -o sim.mcap --duration-s 1800 --outage 600:900",
            "zsb-replay simulate --profile balloon -o balloon.csv",
        ),
    ),
    "report": (
        "Build an HTML or PDF report from a Parquet output.",
        (
            "zsb-replay report flight.parquet -o flight.html",
            "zsb-replay report flight.parquet -o flight.pdf --clock utc",
        ),
    ),
    "validate": (
        "Cut GPS outages into a log and score how every estimator bridges them.",
        (
            "zsb-replay validate flight.igc",
            "zsb-replay validate flight.mcap --windows 5 --window-s 900 -o xval.json",
        ),
    ),
    "batch": (
        "Replay every log of a folder (parallel, incremental, CI thresholds).",
        (
            "zsb-replay batch flights/ -o out/ --jobs 2",
            "zsb-replay batch flights/ -o out/ --junit out/junit.xml --max-rms-m 3",
        ),
    ),
}


def _add_help() -> None:
    for name, (short, examples) in _HELP.items():
        command = main.commands[name]
        command.short_help = short
        lines = "\n".join(f"  {e}" for e in examples)
        command.epilog = f"\b\nExamples:\n{lines}"


_add_help()


#: glibc's ``mallopt`` parameters (malloc.h) and the size from which this process's
#: allocations are memory-mapped (bytes).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _MMAP_FROM_BYTES = -1, -3, 1 << 20


def _return_freed_memory() -> None:
    """Let glibc hand freed large arrays back to the system at once (Linux; else nothing).

    By default glibc raises its mmap threshold each time a mapped block is freed (up to
    32 MiB), after which a long flight's per-row arrays (29 MB each for 3.6 M rows) come
    from a heap that does not shrink: the peak RSS then carries every array already freed
    (60 MB more on a 100-hour flight). A fixed threshold keeps arrays above 1 MiB mapped.

    pyarrow (imported later, to write the Parquet file) is told to allocate from malloc too
    (``ARROW_DEFAULT_MEMORY_POOL=system``, unless set): its default pool, mimalloc, keeps
    the Parquet encoder's freed buffers, about 20 MB more at the 100-hour flight's peak.
    """
    if not sys.platform.startswith("linux"):
        return
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_FROM_BYTES)
        libc.mallopt(_M_TRIM_THRESHOLD, _MMAP_FROM_BYTES)
    except (OSError, AttributeError):  # not glibc (musl): its malloc returns memory anyway
        return


def entry() -> None:
    """The ``zsb-replay`` console command: :data:`main`, then a fast exit after a replay.

    After a successful ``run`` (output written and closed, report built) the process ends
    with ``os._exit`` once stdout, stderr and the log handlers are flushed, skipping the
    interpreter's teardown of numba, LLVM and the loaded modules (~0.1 s of a ~0.7 s
    replay). Every other command, and any error, exits normally. ``main`` itself (used by
    tests and by programs that embed the CLI) never does this, nor skip numba's BLAS check
    (:data:`zsb_replay.kernel.SKIP_NUMBA_BLAS_CHECK`), which this process, only a replay, does,
    nor change how the process allocates (:func:`_return_freed_memory`).
    """
    from . import kernel

    kernel.SKIP_NUMBA_BLAS_CHECK = True
    _return_freed_memory()
    try:
        main(prog_name="zsb-replay")
    except SystemExit as exc:
        if not _DONE or exc.code not in (None, 0):
            raise
    if not _DONE:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    logging.shutdown()
    os._exit(0)


if __name__ == "__main__":  # pragma: no cover
    entry()
