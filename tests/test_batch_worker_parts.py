"""The batch worker's parts, in-process: the commit read back, uncommitted outputs, capture.

The pool runs :func:`zsb_replay.batch.worker.process_log` in its own processes; these tests
call the parts directly, so each outcome field is checked (and mutation testing sees them).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from pathlib import Path

import pytest
from conftest import make_streams

from zsb_replay import __version__
from zsb_replay.batch import worker
from zsb_replay.batch.runner import BatchOptions
from zsb_replay.writers import write_flight


def log_task(tmp_path: Path, log: Path) -> worker.LogTask:
    """A batch task for one log with the default options, its outputs in ``tmp_path``."""
    return worker.LogTask(
        rel=log.name,
        log_path=str(log),
        output=str(tmp_path / f"{log.name}.parquet"),
        sidecar=str(tmp_path / f"{log.name}.json"),
        report_path=None,
        outdir=str(tmp_path),
        config=BatchOptions().config,
        read_options=BatchOptions().read_options,
        smooth=False,
        compare=(),
        report="none",
        force=False,
        key="k",
    )


#: The fields a committed outcome reads back (wall_s, cpu_s, records: this batch's own).
BACK = (
    "rel", "status", "result", "message", "format", "figures", "warnings", "sha256",
    "processed_at", "run_wall_s", "has_output", "has_report", "traceback",
)  # fmt: skip


def _fields(out: worker.LogOutcome) -> dict[str, object]:
    return {name: getattr(out, name) for name in BACK}


def test_a_committed_log_reads_back_as_it_was_reported(tmp_path: Path) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)
    done = worker.process_log(task)
    assert done.status == "ok" and done.warnings and done.message == ""
    assert done.processed_at is not None and done.processed_at.endswith("Z")
    back = worker.committed_outcome(task)
    assert back is not None and _fields(back) == _fields(done)
    assert back.has_output and not back.has_report
    again = worker.process_log(task)  # unchanged: skipped, with the stored figures
    assert _fields(again) == {**_fields(done), "status": "skipped"}
    report = tmp_path / "x.csv.html"  # with a report asked for: there only once written
    with_report = dataclasses.replace(task, report_path=str(report))
    back = worker.committed_outcome(with_report)
    assert back is not None and not back.has_report
    report.write_text("a report")
    back = worker.committed_outcome(with_report)
    assert back is not None and back.has_report
    # An ok sidecar without its Parquet output is not a commit; nor another version's.
    sidecar = Path(task.sidecar)
    doc = json.loads(sidecar.read_text(encoding="utf-8"))
    sidecar.write_text(json.dumps({**doc, "version": __version__ + "x"}), encoding="utf-8")
    assert worker.committed_outcome(task) is None
    sidecar.write_text(json.dumps(doc), encoding="utf-8")
    Path(task.output).unlink()
    assert worker.committed_outcome(task) is None


def test_a_committed_error_reads_back_with_its_message_and_no_figures(tmp_path: Path) -> None:
    log = tmp_path / "no_gps.csv"
    lines = ["time_s,baro_pressure_pa"] + [f"{t / 10:.1f},{95000 + t:.1f}" for t in range(300)]
    log.write_text("\n".join(lines) + "\n")
    task = log_task(tmp_path, log)
    done = worker.process_log(task)
    assert (done.status, done.result) == ("error", "error") and done.message
    assert done.format == "csv" and Path(task.sidecar).is_file()
    back = worker.committed_outcome(task)
    assert back is not None and _fields(back) == _fields(done)
    assert back.figures == {} and not back.has_output
    again = worker.process_log(task)  # an error is cached like a success
    assert _fields(again) == {**_fields(done), "status": "skipped"}
    # A stored result that is neither ok nor error (a crash is never stored) is no commit.
    sidecar = Path(task.sidecar)
    doc = json.loads(sidecar.read_text(encoding="utf-8"))
    sidecar.write_text(json.dumps({**doc, "result": "crash"}), encoding="utf-8")
    assert worker.committed_outcome(task) is None


def test_remove_uncommitted_removes_outputs_only_without_their_sidecar(tmp_path: Path) -> None:
    log = tmp_path / "x.csv"
    log.write_text("not read\n")
    task = log_task(tmp_path, log)  # no report
    output, sidecar = Path(task.output), Path(task.sidecar)
    output.write_bytes(b"parquet")
    sidecar.write_text("{}")
    assert worker.remove_uncommitted(task) == [] and output.is_file()
    sidecar.unlink()
    assert worker.remove_uncommitted(task) == [task.output] and not output.exists()
    report = tmp_path / "x.csv.html"
    report.write_text("report")
    with_report = dataclasses.replace(task, report_path=str(report))
    assert worker.remove_uncommitted(with_report) == [str(report)] and not report.exists()
    assert worker.remove_uncommitted(with_report) == []


def test_captured_records_are_this_threads_and_a_bad_one_is_dropped(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Only the capture's handler (a CLI test may have left its stderr handler behind).
    monkeypatch.setattr(logging.getLogger("zsb_replay"), "handlers", [])
    log = logging.getLogger("zsb_replay.test_capture")
    with worker._captured(logging.INFO) as records:
        log.info("kept %d", 1)
        log.warning("broken %d", "not a number")  # its message cannot be formatted
        other = threading.Thread(target=log.warning, args=("another thread",))
        other.start()
        other.join()
        log.debug("below the level")
    assert records == [(logging.INFO, "kept 1")]
    with worker._captured(None) as records:
        log.info("below warning")
        log.warning("a warning")
    assert records == [(logging.WARNING, "a warning")]


@pytest.mark.parametrize("seconds", [8.0, 120.0])
def test_validate_in_the_worker_scores_the_log_or_says_why_not(
    tmp_path: Path, seconds: float
) -> None:
    from zsb_replay.simulate import SimulationParams, simulate_flight

    log = tmp_path / "x.csv"
    params = SimulationParams(duration_s=seconds, baro_rate_hz=10.0, gps_rate_hz=2.0)
    write_flight(log, simulate_flight(params, seed=1).streams, "csv")
    task = log_task(tmp_path, log)
    config = dataclasses.replace(
        task.config, tune=dataclasses.replace(task.config.tune, enabled=False)
    )
    done = worker.process_log(dataclasses.replace(task, config=config, validate=(1, 20.0)))
    assert done.status == "ok", done.message
    xval = {k: v for k, v in done.figures.items() if k.startswith("xval_")}
    notes = [w for w in done.warnings if w.startswith("--validate: ")]
    if seconds < 20.0:  # shorter than one outage
        assert len(notes) == 1 and xval and all(v is None for v in xval.values())
        assert (logging.WARNING, f"x.csv: {notes[0]}") in done.log_records
    else:
        assert notes == [] and xval["xval_rms_zsb_m"] > 0.0 and xval["xval_cover_zsb"] > 0.5
    doc = json.loads(Path(task.sidecar).read_text(encoding="utf-8"))
    assert doc["options"]["validate"] == [1, 20.0]


def test_a_crash_in_the_worker_is_an_outcome_with_its_traceback_and_no_outputs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)
    written = [Path(task.output), Path(task.sidecar)]

    def buggy(task: worker.LogTask, path: Path, t0: float) -> worker.LogOutcome:
        for p in written:
            p.write_text("half")
        raise RuntimeError("boom\n  in the filter")

    monkeypatch.setattr(worker, "_replay", buggy)
    t_before, c_before = time.perf_counter(), time.process_time()
    out = worker.process_log(task)
    wall_s, cpu_s = time.perf_counter() - t_before, time.process_time() - c_before
    assert (out.status, out.result) == ("crash", "crash")
    assert out.message == "internal error: RuntimeError: boom in the filter"
    assert out.format == "csv"  # what the log is, for the summary
    assert out.traceback is not None and "RuntimeError: boom" in out.traceback
    assert out.processed_at is not None and 0.0 < out.wall_s <= wall_s  # its own times
    assert out.cpu_s is not None and 0.0 <= out.cpu_s <= cpu_s
    assert out.rel == "x.csv"
    assert not any(p.exists() for p in written)
    assert worker._safe_format(str(tmp_path / "missing.csv")) is None


def test_worker_signals_ignore_ctrl_c_and_make_sigterm_an_exit() -> None:
    import signal

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        worker.worker_signals()
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        with pytest.raises(SystemExit) as stop:
            handler(signal.SIGTERM, None)
        assert stop.value.code == 128 + signal.SIGTERM
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_a_stored_result_stands_only_for_the_same_version_key_result_size_and_hash(
    tmp_path: Path,
) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)
    assert worker.process_log(task).status == "ok"
    doc = json.loads(Path(task.sidecar).read_text(encoding="utf-8"))

    def stands(**changes: object) -> bool:
        return worker._unchanged({**doc, **changes}, task, log)

    assert stands()
    assert not stands(version=__version__ + "x") and not stands(key="other")
    assert not stands(result="crash")  # never cached
    assert not stands(size=doc["size"] + 1)
    assert not stands(sha256=None) and not stands(sha256="0" * 64)
    output = Path(task.output)
    output.rename(tmp_path / "moved")
    assert not stands()  # an ok result needs its output
    assert stands(result="error")  # an error has none
    log.unlink()
    assert not stands(result="error")  # the log is gone: no size


def _fake_report_builder(built: list[tuple[Path, Path, bool]]) -> object:
    def builder() -> object:
        def build(parquet: Path, output: Path, *, force: bool = False) -> None:
            built.append((parquet, output, force))
            output.write_text("a report")

        return build

    return builder


def test_reports_are_built_beside_the_output_and_rebuilt_when_missing_on_a_skip(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zsb_replay.errors import OutputError

    built: list[tuple[Path, Path, bool]] = []
    monkeypatch.setattr(worker, "report_builder", _fake_report_builder(built))
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    report = tmp_path / "x.csv.html"
    task = dataclasses.replace(log_task(tmp_path, log), report_path=str(report), report="html")
    done = worker.process_log(task)
    assert done.status == "ok" and done.has_report
    assert built == [(Path(task.output), report, True)]
    again = worker.process_log(task)  # skipped; its report is there
    assert (again.status, again.has_report, len(built)) == ("skipped", True, 1)
    report.unlink()
    again = worker.process_log(task)  # skipped, and the missing report rebuilt
    assert (again.status, again.has_report) == ("skipped", True)
    assert built[1:] == [(Path(task.output), report, True)]
    assert 0.0 <= again.wall_s < 60.0

    def failing() -> object:
        def build(parquet: Path, output: Path, *, force: bool = False) -> None:
            raise OutputError(output, "cannot be written")

        return build

    report.unlink()
    monkeypatch.setattr(worker, "report_builder", failing)
    bad = worker.process_log(task)
    assert (bad.status, bad.result, bad.has_report) == ("error", "error", False)
    assert bad.message.startswith("report: ") and "cannot be written" in bad.message


def test_an_error_log_gets_no_report_on_a_skip(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    built: list[tuple[Path, Path, bool]] = []
    monkeypatch.setattr(worker, "report_builder", _fake_report_builder(built))
    log = tmp_path / "no_gps.csv"
    lines = ["time_s,baro_pressure_pa"] + [f"{t / 10:.1f},{95000 + t:.1f}" for t in range(300)]
    log.write_text("\n".join(lines) + "\n")
    report = tmp_path / "no_gps.csv.html"
    task = dataclasses.replace(log_task(tmp_path, log), report_path=str(report), report="html")
    assert worker.process_log(task).status == "error"
    again = worker.process_log(task)
    assert (again.status, again.result, again.has_report) == ("skipped", "error", False)
    assert built == [] and not report.exists()


def test_summary_figures_of_a_replayed_log(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)
    figures = worker.process_log(task).figures
    assert set(figures) == set(worker.FIGURE_COLUMNS)
    t_s = pq.read_table(task.output, columns=["t_s"]).column("t_s").to_numpy()
    assert figures["baro_samples"] == len(t_s)
    assert figures["duration_s"] == pytest.approx(float(t_s[-1] - t_s[0]), abs=1e-9)
    assert isinstance(figures["baro_channel"], str) and isinstance(figures["gps_channel"], str)
    assert 0 < figures["fixes_used"] <= 60 and figures["fixes_rejected"] >= 0
    assert (figures["logger_gap_count"], figures["longest_logger_gap_s"]) == (0, 0.0)
    assert figures["segments"] == 1
    assert figures["outage_count"] >= 0 and figures["longest_outage_s"] >= 0.0
    for name in (
        "final_a", "final_a_std", "final_b_m", "final_b_std_m", "nis_mean", "nis_inside_95",
        "completeness",
    ):  # fmt: skip
        assert isinstance(figures[name], float), name
    assert figures["warning_count"] == len(worker.process_log(task).warnings)


def test_log_size_of_a_file_and_of_a_bag_directory(tmp_path: Path) -> None:
    (tmp_path / "bag" / "sub").mkdir(parents=True)
    (tmp_path / "bag" / "a.db3").write_bytes(b"x" * 10)
    (tmp_path / "bag" / "sub" / "b.yaml").write_bytes(b"y" * 7)
    assert worker.log_size(tmp_path / "bag") == 17
    assert worker.log_size(tmp_path / "bag" / "a.db3") == 10


def test_processed_at_is_utc_to_the_second() -> None:
    import re

    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", worker._now())


def test_tuning_and_validation_figures_from_the_metadata() -> None:
    tuning = {
        "choice": "ml",
        "theta": {"q_b_scale": 1.5, "gps_tau_s": float("nan"), "not_a_figure": 1.0},
        "loglik": -10.0,
        "loglik_default": -12.0,
    }
    assert worker.figures_from_tuning(tuning) == {
        "tune_choice": "ml", "tune_q_b_scale": 1.5, "tune_gps_tau_s": None,
        "tune_loglik": -10.0, "tune_loglik_default": -12.0,
    }  # fmt: skip
    assert worker.figures_from_tuning({**tuning, "theta": None}) == {}
    assert worker.figures_from_tuning(None) == {}
    validation = {
        "estimators": {
            "zsb": {"rms_m": 1.25, "cover_2sigma": float("nan")},
            "kf2": "not scored",
            "bogus": {"rms_m": 3.0, "cover_2sigma": 0.5},
        }
    }
    assert worker.figures_from_validation(validation) == {
        "xval_rms_zsb_m": 1.25, "xval_cover_zsb": None,
    }  # fmt: skip
    assert worker.figures_from_validation({"estimators": []}) == {}
    assert worker.figures_from_validation(None) == {}


def test_the_replay_uses_the_tasks_config_options_smoothing_and_comparators(
    tmp_path: Path,
) -> None:
    import pyarrow.parquet as pq

    from zsb_replay.output.parquet import METADATA_KEY
    from zsb_replay.readers.base import ReadOptions

    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    base = log_task(tmp_path, log)
    measurement = dataclasses.replace(base.config.measurement, nis_gate=9.0)
    config = dataclasses.replace(base.config, measurement=measurement)
    task = dataclasses.replace(base, config=config, smooth=True, compare=("kf2",))
    assert worker.process_log(task).status == "ok"
    schema = pq.read_schema(task.output)
    meta = json.loads((schema.metadata or {})[METADATA_KEY])
    assert meta["config"]["measurement"]["nis_gate"] == 9.0
    assert {"h_smooth_m", "h_kf2_m"} <= set(schema.names)
    options = ReadOptions(pressure_unit="hPa")  # a Pa log read as hPa: implausible
    out = worker.process_log(dataclasses.replace(base, read_options=options, force=True))
    assert out.status == "error" and "the pressure unit is wrong" in out.message


def test_outputs_are_refused_outside_outdir_and_through_links_or_files(tmp_path: Path) -> None:
    from zsb_replay.errors import OutputError

    outdir = tmp_path / "out"
    outdir.mkdir()
    outside = r"/elsewhere/x\.parquet: resolves outside the output directory .*/out$"
    with pytest.raises(OutputError, match=outside):
        worker._prepare_parent(tmp_path / "elsewhere" / "x.parquet", outdir)
    (tmp_path / "real").mkdir()
    (outdir / "link").symlink_to(tmp_path / "real")
    linked = r"/out/link: is a symbolic link inside the output directory; not writing through it$"
    with pytest.raises(OutputError, match=linked):
        worker._prepare_parent(outdir / "link" / "x.parquet", outdir)
    (outdir / "file").write_text("")
    a_file = r"/out/file: is not a directory; remove it or choose another OUTDIR$"
    with pytest.raises(OutputError, match=a_file):
        worker._prepare_parent(outdir / "file" / "x.parquet", outdir)
    (outdir / "x.parquet").symlink_to(tmp_path / "real" / "x.parquet")
    with pytest.raises(
        OutputError, match=r"/out/x\.parquet: is a symbolic link; not writing through"
    ):
        worker._prepare_parent(outdir / "x.parquet", outdir)
    worker._prepare_parent(outdir / "a" / "b" / "x.parquet", outdir)
    assert (outdir / "a" / "b").is_dir()


def test_a_tuned_replay_reports_its_tuning_and_its_own_time(tmp_path: Path) -> None:
    from zsb_replay.simulate import SimulationParams, simulate_flight

    log = tmp_path / "x.csv"
    params = SimulationParams(duration_s=120.0, baro_rate_hz=10.0, gps_rate_hz=2.0)
    write_flight(log, simulate_flight(params, seed=1).streams, "csv")
    task = log_task(tmp_path, log)
    tune = dataclasses.replace(task.config.tune, min_span_s=60.0, max_evals=10)
    out = worker.process_log(
        dataclasses.replace(task, config=dataclasses.replace(task.config, tune=tune))
    )
    assert out.status == "ok"
    assert isinstance(out.figures["tune_choice"], str)
    assert isinstance(out.figures["tune_loglik"], float)
    assert out.run_wall_s is not None and 0.0 < out.run_wall_s <= out.wall_s < 60.0


def test_a_folder_that_cannot_be_created_is_an_output_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    from zsb_replay.errors import OutputError

    def full(self: Path, *args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "mkdir", full)
    cannot = r"/out/a: cannot create directory: No space left on device$"
    with pytest.raises(OutputError, match=cannot):
        worker._prepare_parent(tmp_path / "out" / "a" / "x.parquet", tmp_path / "out")


def test_an_outdir_reached_through_a_link_is_refused_for_a_top_level_output(
    tmp_path: Path,
) -> None:
    from zsb_replay.errors import OutputError

    (tmp_path / "real").mkdir()
    (tmp_path / "linked").symlink_to(tmp_path / "real")
    outside = r"/linked/x\.parquet: resolves outside the output directory .*/linked$"
    with pytest.raises(OutputError, match=outside):
        worker._prepare_parent(tmp_path / "linked" / "x.parquet", tmp_path / "linked")


def test_the_sidecar_records_the_log_its_run_and_its_result(tmp_path: Path) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = dataclasses.replace(log_task(tmp_path, log), smooth=True, compare=("kf2",))
    done = worker.process_log(task)
    doc = json.loads(Path(task.sidecar).read_text(encoding="utf-8"))
    assert doc["format"] == worker.SIDECAR_FORMAT and doc["tool"] == "zsb-replay batch"
    assert (doc["version"], doc["log"], doc["log_format"]) == (__version__, "x.csv", "csv")
    assert (doc["size"], doc["sha256"], doc["key"]) == (log.stat().st_size, done.sha256, "k")
    assert doc["options"] == {
        "config": task.config.to_dict(), "read_options": dataclasses.asdict(task.read_options),
        "smooth": True, "compare": ["kf2"], "validate": None,
    }  # fmt: skip
    assert (doc["result"], doc["message"], doc["figures"]) == ("ok", "", done.figures)
    assert doc["warnings"] == done.warnings and doc["processed_at"] == done.processed_at
    assert doc["run_wall_s"] == done.run_wall_s


def test_remove_leaves_folders_and_swallows_a_failed_unlink(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("x")
    worker._remove(tmp_path / "folder", None, tmp_path / "missing")
    assert (tmp_path / "folder").is_dir()

    def refused(self: Path, missing_ok: bool = False) -> None:
        raise PermissionError("read-only")

    monkeypatch.setattr(Path, "unlink", refused)
    worker._remove(tmp_path / "file")  # no exception: the batch goes on
    assert (tmp_path / "file").is_file()


def test_a_sidecar_through_a_link_or_unreadable_is_not_trusted(tmp_path: Path) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)
    assert worker.process_log(task).status == "ok"
    sidecar = Path(task.sidecar)
    assert worker._read_sidecar(sidecar) is not None
    link = tmp_path / "link.json"
    link.symlink_to(sidecar)
    assert worker._read_sidecar(link) is None
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = records.append  # type: ignore[method-assign]
    log_of_worker = logging.getLogger(worker.__name__)
    old = log_of_worker.level
    log_of_worker.addHandler(handler)
    log_of_worker.setLevel(logging.DEBUG)
    try:
        sidecar.write_text("{not json")
        assert worker._read_sidecar(sidecar) is None
    finally:
        log_of_worker.removeHandler(handler)
        log_of_worker.setLevel(old)
    assert [r.getMessage() for r in records] == [
        f"{sidecar}: unreadable sidecar; the log is replayed"
    ]


def test_a_failed_log_leaves_no_stale_report_and_an_unusable_output_is_its_error(
    tmp_path: Path,
) -> None:
    log = tmp_path / "no_gps.csv"
    lines = ["time_s,baro_pressure_pa"] + [f"{t / 10:.1f},{95000 + t:.1f}" for t in range(300)]
    log.write_text("\n".join(lines) + "\n")
    report = tmp_path / "no_gps.csv.html"
    report.write_text("a report of an earlier run")
    task = dataclasses.replace(log_task(tmp_path, log), report_path=str(report), report="html")
    Path(task.output).write_bytes(b"an output of an earlier run")
    failed = worker.process_log(task)
    assert failed.status == "error" and not report.exists() and not Path(task.output).exists()
    assert failed.processed_at is not None and failed.processed_at.endswith("Z")
    assert failed.run_wall_s is not None and 0.0 < failed.run_wall_s < 60.0
    (tmp_path / "elsewhere.parquet").write_bytes(b"")
    Path(task.output).symlink_to(tmp_path / "elsewhere.parquet")
    out = worker.process_log(dataclasses.replace(task, force=True))
    assert (out.rel, out.status, out.result, out.wall_s) == ("no_gps.csv", "error", "error", 0.0)
    assert out.message.endswith("is a symbolic link; not writing through it")


def test_a_sidecar_of_another_layout_is_not_trusted_and_one_is_written_readably(
    tmp_path: Path,
) -> None:
    sidecar = tmp_path / "x.json"
    good = {"format": worker.SIDECAR_FORMAT, "figures": {}, "warnings": []}
    for doc in (good, {**good, "format": 2}, [good], {**good, "figures": []}):
        sidecar.write_text(json.dumps(doc), encoding="utf-8")
        assert (worker._read_sidecar(sidecar) is not None) == (doc is good)
    worker._write_sidecar(sidecar, {"zeta": 1, "alpha": Path("/a/b")})  # str() for the rest
    assert sidecar.read_text(encoding="utf-8") == '{\n "alpha": "/a/b",\n "zeta": 1\n}\n'
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        worker._write_sidecar(sidecar, {"rms_m": float("nan")})  # figures hold None, never NaN


def test_a_sidecar_that_cannot_be_written_makes_the_log_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zsb_replay.errors import OutputError

    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = log_task(tmp_path, log)

    def full(path: Path, doc: object) -> None:
        raise OutputError(path, "no space left on device")

    monkeypatch.setattr(worker, "_write_sidecar", full)
    out = worker.process_log(task)
    assert (out.status, out.result) == ("error", "error")
    assert out.message == f"{task.sidecar}: no space left on device"
    assert out.figures  # the replay itself ran
    assert not Path(task.sidecar).exists()


@pytest.mark.parametrize(
    ("level", "kept"), [(None, ["a warning"]), (logging.INFO, ["a note", "a warning"])]
)
def test_the_worker_captures_records_at_the_tasks_level(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, level: int | None, kept: list[str]
) -> None:
    log = tmp_path / "x.csv"
    write_flight(log, make_streams(), "csv")
    task = dataclasses.replace(log_task(tmp_path, log), log_level=level)

    def noisy(task: worker.LogTask, path: Path, t0: float) -> worker.LogOutcome:
        logging.getLogger("zsb_replay.pipeline").info("a note")
        logging.getLogger("zsb_replay.pipeline").warning("a warning")
        raise RuntimeError("stop here")

    monkeypatch.setattr(worker, "_replay", noisy)
    out = worker.process_log(task)
    assert [message for _, message in out.log_records] == kept
