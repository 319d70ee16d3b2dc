"""One log of a batch: the task a worker process (or a Dask worker) runs.

One file on purpose: the whole life of one log in a batch (skip check, replay, summary,
report, sidecar), the one picklable task a worker runs.

:func:`process_log` takes a :class:`LogTask` (everything it needs, picklable, absolute
paths) and returns a :class:`LogOutcome`; it never raises for a problem with the log.

For each log it

1. reads the sidecar ``OUTDIR/<rel>.json`` of a previous run, if any, and skips the log
   (status ``skipped``, the stored figures kept) when the tool version, the run key
   (effective config and options, :func:`run_key`) and the content hash all match and the
   outputs are still there. The size of the file (or of a bag directory's files) is a
   cheap pre-check: a different size means changed without hashing; otherwise the
   SHA-256 decides;
2. otherwise replays it with :func:`zsb_replay.pipeline.run` (the single-log job, so the
   Parquet table is the one ``zsb-replay LOG -o OUT`` writes), computes the summary
   figures with :func:`zsb_replay.summary.summarize`, builds the report when asked, and
   writes the sidecar last (it is the commit mark of a finished log);
3. records a user-level problem (:class:`~zsb_replay.errors.ZsbError`) as ``error``, with
   its one-line message (cached like a success: the same bytes give the same error), and
   anything else as ``crash`` with the traceback (never cached).

Outputs are written atomically; the worker processes of the pool turn SIGTERM into
:class:`SystemExit`, so a batch that is stopped leaves no temporary file behind.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import hashlib
import json
import logging
import math
import os
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from .. import __version__
from ..config import Config
from ..errors import ConfigError, OutputError, ZsbError
from ..readers.base import ReadOptions
from ..safety import check_not_input

__all__ = [
    "FIGURE_COLUMNS",
    "SIDECAR_FORMAT",
    "LogOutcome",
    "LogTask",
    "figures_from_summary",
    "log_size",
    "process_log",
    "report_builder",
    "run_key",
]

logger = logging.getLogger(__name__)

#: Version of the sidecar JSON layout; a different one is never trusted for skipping.
SIDECAR_FORMAT = 1

#: Height columns of the output that get RMS figures, with the short name used in the
#: summary column names (``rms_gps_zsb_m``, ``rms_truth_zsb_m``).
RMS_COLUMNS: dict[str, str] = {
    "baro_alt_m": "baro_alt",
    "h_zsb_m": "zsb",
    "h_smooth_m": "smooth",
    "h_kf2_m": "kf2",
    "h_kf2_smooth_m": "kf2_smooth",
    "h_imm_m": "imm",
}

#: The per-log summary figures, in column order, with their kind (``str``, ``int``,
#: ``float``) and meaning. Units are in the names.
FIGURE_COLUMNS: dict[str, tuple[str, str]] = {
    "baro_channel": ("str", "baro topic used"),
    "gps_channel": ("str", "GPS topic used"),
    "duration_s": ("float", "time from the first to the last baro sample (s)"),
    "baro_samples": ("int", "rows of the output"),
    "fixes_used": ("int", "GPS fixes the filter used"),
    "fixes_rejected": ("int", "GPS fixes not used (all reasons)"),
    "outage_count": ("int", "GPS outages"),
    "longest_outage_s": ("float", "longest GPS outage (s)"),
    "segments": ("int", "segments of the log (split at logger gaps)"),
    "logger_gap_count": ("int", "logger gaps (nothing logged for over alignment.max_gap_s)"),
    "longest_logger_gap_s": ("float", "longest logger gap (s)"),
    "final_a": ("float", "scale-factor estimate after the last fix"),
    "final_a_std": ("float", "its 1-sigma"),
    "final_b_m": ("float", "bias estimate after the last fix (m)"),
    "final_b_std_m": ("float", "its 1-sigma (m)"),
    **{
        f"rms_gps_{short}_m": ("float", f"RMS of ({col} - GPS) at the used fixes (m)")
        for col, short in RMS_COLUMNS.items()
    },
    **{
        f"rms_truth_{short}_m": ("float", f"RMS of ({col} - truth) over all rows (m)")
        for col, short in RMS_COLUMNS.items()
    },
    **{
        f"xval_{kind}_{short}_m" if kind == "rms" else f"xval_{kind}_{short}": ("float", text)
        for short in ("zsb", "smooth", "kf2", "kf2_smooth", "imm", "offset")
        for kind, text in (
            ("rms", f"--validate: RMS of ({short} - withheld GPS) inside the outages (m)"),
            ("cover", f"--validate: share of withheld fixes inside {short}'s +-2 sigma"),
        )
    },
    "tune_choice": (
        "str",
        "tuning: the theta that won (default, ml, midpoint, moments, cv); empty untuned",
    ),
    **{
        f"tune_{name}": ("float", f"tuning: the fitted {name}")
        for name in (
            "q_b_scale",
            "q_a_scale",
            "gps_scale",
            "gps_tau_s",
            "gps_share",
            "gps_delay_s",
            "speed_term_s2_per_m",
        )
    },
    "tune_loglik": ("float", "tuning: log-likelihood of the fitted theta"),
    "tune_loglik_default": ("float", "tuning: log-likelihood of the default theta"),
    "nis_mean": ("float", "mean NIS over the fixes"),
    "nis_inside_95": ("float", "share of fixes with NIS inside the 95 % chi-square(1) bound"),
    "completeness": ("float", "share of the log's bytes read (below 1: truncated)"),
    "warning_count": ("int", "warnings of the run"),
}

Status = Literal["ok", "error", "crash", "skipped"]
Result = Literal["ok", "error", "crash"]


@dataclass(frozen=True)
class LogTask:
    """Everything a worker needs to process one log (picklable; absolute paths).

    Attributes:
        rel: The log's path relative to the archive (``/``-separated).
        log_path: The log (absolute).
        output: The Parquet file to write (absolute, inside ``outdir``).
        sidecar: The sidecar JSON to write (absolute).
        report_path: The report to write, or None (``report == "none"``).
        outdir: The batch's output directory (absolute, resolved).
        config: The effective configuration.
        read_options: Channel and format options.
        smooth: Also run the smoother.
        compare: Comparator estimators.
        report: ``none``, ``html`` or ``pdf``.
        force: Replay even when the stored result matches.
        key: The run key (:func:`run_key`) of config and options.
        log_level: Level at which the worker captures the zsb_replay log records to send
            back (None: warnings and above). They are never printed by the worker.
        validate: (K, W): also cut K GPS outages of W s into the log (``--validate``).
    """

    rel: str
    log_path: str
    output: str
    sidecar: str
    report_path: str | None
    outdir: str
    config: Config
    read_options: ReadOptions
    smooth: bool
    compare: tuple[str, ...]
    report: str
    force: bool
    key: str
    log_level: int | None = None
    validate: tuple[int, float] | None = None


@dataclass
class LogOutcome:
    """What processing one log gave (before the batch applies its thresholds).

    Attributes:
        rel: The log's relative path.
        status: ``ok`` (replayed), ``skipped`` (stored result kept), ``error`` (a problem
            with the log, or its outputs), ``crash`` (a bug).
        result: Outcome of the run the figures come from: ``ok``, ``error``, ``crash``
            (for ``skipped``: the stored run's).
        message: The one-line error message (empty when ok).
        format: The log's format (reader name), None when not recognised.
        figures: The summary figures (:data:`FIGURE_COLUMNS`; empty without a result).
        warnings: Warnings of the run the figures come from.
        sha256: Content hash of the log, None when it could not be read.
        processed_at: UTC time (ISO 8601) the figures were computed.
        wall_s: Time this batch spent on the log (s): check, replay, report.
        cpu_s: CPU time of the worker process meanwhile (s); well below ``wall_s`` means
            it waited (for the disk, or for a core other processes held).
        run_wall_s: Wall time of the replay the figures come from (s).
        has_output: The Parquet output exists.
        has_report: The report exists.
        traceback: The traceback of a crash.
        log_records: Captured log records ``(level, message)`` of the worker.
    """

    rel: str
    status: Status
    result: Result
    message: str = ""
    format: str | None = None
    figures: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    sha256: str | None = None
    processed_at: str | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    run_wall_s: float | None = None
    has_output: bool = False
    has_report: bool = False
    traceback: str | None = None
    log_records: list[tuple[int, str]] = field(default_factory=list)


def run_key(
    config: Config,
    read_options: ReadOptions,
    *,
    smooth: bool,
    compare: tuple[str, ...],
    validate: tuple[int, float] | None = None,
) -> str:
    """SHA-256 of everything besides the log's bytes that decides the Parquet output.

    The time source of the read options is the configuration's (as in
    :func:`zsb_replay.pipeline.replay`); the order of comparator names does not matter.
    The report format is not part of it: a missing report is built from the stored
    output.

    Returns:
        64 hex digits.
    """
    options = replace(read_options, time_source=config.alignment.time_source)
    doc = {
        "config": config.to_dict(),
        "read_options": asdict(options),
        "smooth": bool(smooth),
        "compare": sorted(set(compare)),
    }
    if validate is not None:
        doc["validate"] = [int(validate[0]), float(validate[1])]
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def log_size(path: Path) -> int:
    """Bytes of a log file, or of all files of a bag directory."""
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def _nan_to_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def report_builder() -> Callable[..., None]:
    """``zsb_replay.report.build_report(parquet, output, *, force=False)``.

    Raises:
        ConfigError: The report module (or a dependency of it) is not installed.
    """
    try:
        from ..report import build_report  # here, not at the top: matplotlib and bokeh
    except ImportError as exc:
        raise ConfigError(
            f"reports need zsb_replay.report.build_report, which this installation cannot "
            f"load ({exc}); use --report none",
            key="--report",
        ) from None
    return build_report


def figures_from_summary(summary: Any) -> dict[str, Any]:
    """The summary figures of :data:`FIGURE_COLUMNS` from a :class:`zsb_replay.summary.Summary`.

    Non-finite values are None (null in JSON and Parquet).
    """
    s = summary
    figures: dict[str, Any] = {
        "baro_channel": s.baro_channel,
        "gps_channel": s.gps_channel,
        "duration_s": float(s.duration_s),
        "baro_samples": int(s.baro_samples),
        "fixes_used": int(s.fixes_used),
        "fixes_rejected": int(sum(s.fixes_rejected.values())),
        "outage_count": len(s.outages),
        "longest_outage_s": float(s.longest_outage_s),
        "segments": int(s.segments),
        "logger_gap_count": len(s.logger_gaps),
        "longest_logger_gap_s": float(max((g.duration_s for g in s.logger_gaps), default=0.0)),
        "final_a": s.final_a,
        "final_a_std": s.final_a_std,
        "final_b_m": s.final_b_m,
        "final_b_std_m": s.final_b_std_m,
        "nis_mean": s.nis_mean,
        "nis_inside_95": s.nis_inside_95,
        "completeness": s.completeness,
        "warning_count": len(s.warnings),
    }
    for col, short in RMS_COLUMNS.items():
        figures[f"rms_gps_{short}_m"] = s.rms_vs_gps_m.get(col)
        figures[f"rms_truth_{short}_m"] = s.rms_vs_truth_m.get(col)
    return {name: _nan_to_none(figures.get(name)) for name in FIGURE_COLUMNS}


def figures_from_tuning(tuning: Any) -> dict[str, Any]:
    """The ``tune_*`` figures from a replay's ``tuning`` metadata (empty without tuning)."""
    if not isinstance(tuning, dict) or not isinstance(tuning.get("theta"), dict):
        return {}
    out: dict[str, Any] = {"tune_choice": tuning.get("choice")}
    for name, value in tuning["theta"].items():
        out[f"tune_{name}"] = _nan_to_none(value)
    out["tune_loglik"] = _nan_to_none(tuning.get("loglik"))
    out["tune_loglik_default"] = _nan_to_none(tuning.get("loglik_default"))
    return {k: v for k, v in out.items() if k in FIGURE_COLUMNS}


def figures_from_validation(validation: Any) -> dict[str, Any]:
    """The ``xval_*`` figures from a replay's ``validation`` metadata (empty without one)."""
    if not isinstance(validation, dict) or not isinstance(validation.get("estimators"), dict):
        return {}
    out: dict[str, Any] = {}
    for short, score in validation["estimators"].items():
        if isinstance(score, dict):
            out[f"xval_rms_{short}_m"] = _nan_to_none(score.get("rms_m"))
            out[f"xval_cover_{short}"] = _nan_to_none(score.get("cover_2sigma"))
    return {k: v for k, v in out.items() if k in FIGURE_COLUMNS}


# --- log capture -------------------------------------------------------------------------


class _Capture(logging.Handler):
    """Collects the records of the current thread (a worker may run several tasks)."""

    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.thread = threading.get_ident()
        self.records: list[tuple[int, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.thread == self.thread:
            with contextlib.suppress(Exception):
                self.records.append((record.levelno, record.getMessage()))


@contextlib.contextmanager
def _captured(level: int | None) -> Iterator[list[tuple[int, str]]]:
    """Capture the zsb_replay records of this task instead of printing them.

    In a worker the records are sent back to the batch, which prints them with ``-v``
    (the warnings are in the sidecar and the summary anyway); they are not propagated
    to the worker's own handlers (a Dask worker would print them on its stderr).
    """
    root = logging.getLogger("zsb_replay")
    handler = _Capture(logging.WARNING if level is None else level)
    old_level, old_propagate = root.level, root.propagate
    root.addHandler(handler)
    root.propagate = False
    if level is not None and (old_level == logging.NOTSET or level < old_level):
        root.setLevel(level)
    try:
        yield handler.records
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        root.propagate = old_propagate


# --- paths -------------------------------------------------------------------------------


def _prepare_parent(path: Path, outdir: Path) -> None:
    """Create the folders of ``path`` below ``outdir``, refusing any symbolic link.

    Raises:
        OutputError: A folder on the way (or the file itself) is a symbolic link or not a
            folder, or ``path`` resolves outside ``outdir``.
    """
    try:
        rel = path.relative_to(outdir)
    except ValueError:
        raise OutputError(path, f"resolves outside the output directory {outdir}") from None
    current = outdir
    for part in rel.parts[:-1]:
        current = current / part
        if current.is_symlink():
            raise OutputError(
                current, "is a symbolic link inside the output directory; not writing through it"
            )
        if current.exists() and not current.is_dir():
            raise OutputError(current, "is not a directory; remove it or choose another OUTDIR")
        try:
            current.mkdir(exist_ok=True)
        except OSError as exc:
            raise OutputError(current, f"cannot create directory: {exc.strerror or exc}") from None
    if path.is_symlink():
        raise OutputError(path, "is a symbolic link; not writing through it")
    if not path.parent.resolve().is_relative_to(outdir):  # pragma: no cover - belt and braces
        raise OutputError(path, f"resolves outside the output directory {outdir}")


def _remove(*paths: Path | None) -> None:
    for p in paths:
        if p is not None:
            with contextlib.suppress(OSError):
                if p.is_file() or p.is_symlink():
                    p.unlink()


# --- sidecar -----------------------------------------------------------------------------


def _read_sidecar(path: Path) -> dict[str, Any] | None:
    if path.is_symlink() or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        logger.debug("%s: unreadable sidecar; the log is replayed", path)
        return None
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT:
        return None
    if not isinstance(doc.get("figures"), dict) or not isinstance(doc.get("warnings"), list):
        return None
    return doc


def _write_sidecar(path: Path, doc: Mapping[str, Any]) -> None:
    from ..atomic import atomic_output

    text = json.dumps(doc, indent=1, sort_keys=True, allow_nan=False, default=str)
    with atomic_output(path, force=True) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _sha256(path: Path) -> str | None:
    from ..pipeline import file_sha256

    try:
        return file_sha256(path)
    except OSError:
        return None


def _detect_format(path: Path) -> str | None:
    from ..readers import detect_reader

    try:
        return detect_reader(path).format
    except ZsbError:
        return None


# --- the task ----------------------------------------------------------------------------


def _unchanged(prev: Mapping[str, Any], task: LogTask, path: Path) -> bool:
    """Whether the stored result still stands for this log, config and version."""
    if prev.get("version") != __version__ or prev.get("key") != task.key:
        return False
    result = prev.get("result")
    if result not in ("ok", "error"):
        return False
    if result == "ok" and not Path(task.output).is_file():
        return False
    try:
        if prev.get("size") != log_size(path):
            return False
    except OSError:
        return False
    stored = prev.get("sha256")
    return isinstance(stored, str) and stored == _sha256(path)


def _build_report(task: LogTask) -> None:

    assert task.report_path is not None
    report_builder()(Path(task.output), Path(task.report_path), force=True)


def _skipped(task: LogTask, prev: Mapping[str, Any], t0: float) -> LogOutcome:
    figures = {name: prev["figures"].get(name) for name in FIGURE_COLUMNS}
    out = LogOutcome(
        rel=task.rel,
        status="skipped",
        result=prev["result"],
        message=str(prev.get("message") or ""),
        format=prev.get("log_format"),
        figures=figures if prev["result"] == "ok" else {},
        warnings=[str(w) for w in prev.get("warnings", [])],
        sha256=prev.get("sha256"),
        processed_at=prev.get("processed_at"),
        run_wall_s=prev.get("run_wall_s"),
        has_output=Path(task.output).is_file(),
    )
    if task.report_path is not None and out.result == "ok":
        report = Path(task.report_path)
        if not report.is_file():
            try:
                _prepare_parent(report, Path(task.outdir))
                _build_report(task)
            except ZsbError as exc:
                out.status, out.result, out.message = "error", "error", f"report: {exc}"
        out.has_report = report.is_file()
    out.wall_s = time.perf_counter() - t0
    return out


def _replay(task: LogTask, path: Path, t0: float) -> LogOutcome:
    import pyarrow.parquet as pq

    from ..output.parquet import METADATA_KEY
    from ..pipeline import run
    from ..summary import HEIGHT_COLUMNS, summarize

    output = Path(task.output)
    report = Path(task.report_path) if task.report_path else None
    run(
        path,
        output,
        task.config,
        task.read_options,
        force=True,
        smooth=task.smooth,
        compare=task.compare,
        before_write=None if task.validate is None else functools.partial(_validate, task),
    )
    schema = pq.read_schema(output)
    meta = json.loads((schema.metadata or {})[METADATA_KEY])
    wanted = ["t_s", "gps_alt_m", "nis", "h_true_m", *HEIGHT_COLUMNS]
    table = pq.read_table(output, columns=[c for c in wanted if c in schema.names])
    summary = summarize(table, meta)
    run_wall_s = time.perf_counter() - t0
    if report is not None:
        _prepare_parent(report, Path(task.outdir))
        _build_report(task)
    source = meta.get("source", {})
    figures = figures_from_summary(summary)
    figures.update(figures_from_tuning(meta.get("tuning")))
    figures.update(figures_from_validation(meta.get("validation")))
    return LogOutcome(
        rel=task.rel,
        status="ok",
        result="ok",
        format=source.get("format"),
        figures=figures,
        warnings=list(summary.warnings),
        sha256=source.get("sha256"),
        processed_at=_now(),
        run_wall_s=run_wall_s,
        has_output=True,
        has_report=report is not None and report.is_file(),
    )


def _validate(task: LogTask, result: Any) -> None:
    """``--validate``: the outage validation into the result before it is written.

    A log too short for the windows keeps its replay; the validation is then missing
    (its figures empty) and a warning says why.
    """
    from ..errors import DataError
    from ..validate import validate_result

    assert task.validate is not None
    try:
        table = validate_result(result, count=task.validate[0], width_s=task.validate[1])
    except DataError as exc:
        line = f"--validate: {exc.detail}"
        logger.warning("%s: %s", task.rel, line)
        result.warnings.append(line)
        return
    result.validation = table.to_dict()


def _sidecar_doc(task: LogTask, out: LogOutcome, size: int | None) -> dict[str, Any]:
    return {
        "format": SIDECAR_FORMAT,
        "tool": "zsb-replay batch",
        "version": __version__,
        "log": task.rel,
        "log_format": out.format,
        "size": size,
        "sha256": out.sha256,
        "key": task.key,
        "options": {
            "config": task.config.to_dict(),
            "read_options": asdict(task.read_options),
            "smooth": task.smooth,
            "compare": list(task.compare),
            "validate": None if task.validate is None else list(task.validate),
        },
        "result": out.result,
        "message": out.message,
        "figures": out.figures,
        "warnings": out.warnings,
        "processed_at": out.processed_at,
        "run_wall_s": out.run_wall_s,
    }


def _process(task: LogTask, t0: float) -> LogOutcome:
    path = Path(task.log_path)
    outdir = Path(task.outdir)
    output, sidecar = Path(task.output), Path(task.sidecar)
    report = Path(task.report_path) if task.report_path else None
    try:
        for p in (output, sidecar, report):
            if p is not None:
                check_not_input(p, (path,))  # outputs never touch inputs, in batch too
                _prepare_parent(p, outdir)
    except OutputError as exc:
        return LogOutcome(task.rel, "error", "error", message=str(exc), wall_s=0.0)
    prev = None if task.force else _read_sidecar(sidecar)
    if prev is not None and _unchanged(prev, task, path):
        return _skipped(task, prev, t0)
    try:
        size: int | None = log_size(path)
    except OSError:
        size = None
    # The sidecar is the commit: it goes first and comes back last, so an interruption
    # anywhere in between leaves a Parquet (or report) without a sidecar, which the next
    # run redoes (and the interrupted batch removes).
    _remove(sidecar)
    try:
        out = _replay(task, path, t0)
    except ZsbError as exc:
        _remove(output, report)
        out = LogOutcome(
            rel=task.rel,
            status="error",
            result="error",
            message=" ".join(str(exc).split()),
            format=_detect_format(path),
            sha256=_sha256(path),
            processed_at=_now(),
            run_wall_s=time.perf_counter() - t0,
        )
    try:
        if out.sha256 is not None:  # (else the sidecar stays removed: nothing to key it by)
            _write_sidecar(sidecar, _sidecar_doc(task, out, size))
    except ZsbError as exc:
        out.status, out.result, out.message = "error", "error", str(exc)
    out.wall_s = time.perf_counter() - t0
    return out


def process_log(task: LogTask) -> LogOutcome:
    """Process one log of a batch: skip it, replay it, or record why it failed.

    Never raises for a problem with the log or an internal error (those become the
    ``error`` and ``crash`` outcomes); only :class:`KeyboardInterrupt` and
    :class:`SystemExit` pass.

    Args:
        task: The log and everything about how to process it.

    Returns:
        The outcome.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    with _captured(task.log_level) as records:
        try:
            out = _process(task, t0)
        except Exception as exc:
            tb = traceback.format_exc()
            for p in (task.output, task.report_path, task.sidecar):
                _remove(Path(p) if p else None)
            out = LogOutcome(
                rel=task.rel,
                status="crash",
                result="crash",
                message=f"internal error: {type(exc).__name__}: {' '.join(str(exc).split())}",
                format=_safe_format(task.log_path),
                traceback=tb,
                processed_at=_now(),
            )
            out.wall_s = time.perf_counter() - t0
    out.log_records = list(records)
    out.cpu_s = time.process_time() - c0
    return out


def _safe_format(path: str) -> str | None:
    try:
        return _detect_format(Path(path))
    except Exception:
        return None


def worker_signals() -> None:
    """Signal set-up of a pool worker: ignore Ctrl-C (the parent decides), SIGTERM exits.

    SIGTERM raises :class:`SystemExit` in the worker, so the ``with`` blocks of atomic
    outputs remove their temporary files on the way out.
    """
    import signal

    def _terminate(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminate)


def committed_outcome(task: LogTask) -> LogOutcome | None:
    """The outcome a stopped log's sidecar records, when the log was committed.

    A worker stopped (an interrupt) after it wrote a log's sidecar, the commit, but before
    it sent the outcome leaves a complete log: its figures are read back from the sidecar
    so the summary lists it (the next run skips it). Only a sidecar of this version and
    run key counts, with its Parquet output when the result is ``ok``.

    Returns:
        The outcome, or None when the log was not committed.
    """
    prev = _read_sidecar(Path(task.sidecar))
    if prev is None or prev.get("version") != __version__ or prev.get("key") != task.key:
        return None
    try:
        if prev.get("size") != log_size(Path(task.log_path)):
            return None  # an older run's sidecar of a log that changed since
    except OSError:
        return None
    result: Literal["ok", "error"]
    if prev.get("result") == "ok" and Path(task.output).is_file():
        result = "ok"
    elif prev.get("result") == "error":
        result = "error"
    else:
        return None
    stored = prev.get("figures") if isinstance(prev.get("figures"), dict) else {}
    assert isinstance(stored, dict)
    return LogOutcome(
        rel=task.rel,
        status=result,
        result=result,
        message=str(prev.get("message") or ""),
        format=prev.get("log_format"),
        figures={n: stored.get(n) for n in FIGURE_COLUMNS} if result == "ok" else {},
        warnings=[str(w) for w in prev.get("warnings", [])],
        sha256=prev.get("sha256"),
        processed_at=prev.get("processed_at"),
        run_wall_s=prev.get("run_wall_s"),
        has_output=Path(task.output).is_file(),
        has_report=task.report_path is not None and Path(task.report_path).is_file(),
    )


def remove_uncommitted(task: LogTask) -> list[str]:
    """Remove a stopped log's Parquet and report when its sidecar (the commit) is missing.

    A log's Parquet, report and sidecar appear together or not at all: the worker removes
    the old sidecar before it writes anything and writes the new one last.

    Returns:
        The files removed.
    """
    if Path(task.sidecar).exists():
        return []
    removed = []
    for p in (task.output, task.report_path):
        if p is not None and Path(p).is_file():
            _remove(Path(p))
            removed.append(p)
    return removed


def remove_temporaries(paths: list[str | None]) -> int:
    """Remove the temporary siblings (``.<name>.<8 hex>.tmp``) atomic writes of these paths left.

    Args:
        paths: Final output paths (None entries are ignored).

    Returns:
        How many were removed.
    """
    import re
    import shutil

    removed = 0
    for p in paths:
        if not p:
            continue
        final = Path(p)
        pattern = re.compile(rf"^\.{re.escape(final.name)}\.[0-9a-f]{{8}}\.tmp$")
        with contextlib.suppress(OSError):
            for entry in os.scandir(final.parent):
                if pattern.match(entry.name):
                    with contextlib.suppress(OSError):
                        if entry.is_dir(follow_symlinks=False):
                            shutil.rmtree(entry.path)
                        else:
                            os.unlink(entry.path)
                        removed += 1
    return removed
