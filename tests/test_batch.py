"""Batch mode: discovery, statuses, skip-on-rerun, thresholds, summaries, JUnit, CLI.

One small archive of simulated flights in every container (plus broken logs) is written
once per module; tests that change it work on a copy. Flights are short (60 s at 10 Hz)
so a whole batch takes well under a second of filter time.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from zsb_replay.batch import BatchInterrupted, BatchOptions, BatchResult, Thresholds, run_batch
from zsb_replay.batch import worker as batch_worker
from zsb_replay.batch.discover import discover, matches
from zsb_replay.batch.outputs import summary_schema
from zsb_replay.batch.results import SUMMARY_COLUMNS, LogRow
from zsb_replay.batch.runner import MARKER
from zsb_replay.cli import main
from zsb_replay.config import Config
from zsb_replay.errors import ConfigError, OutputError
from zsb_replay.pipeline import run as run_single
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight

GOOD = {
    "a flight.mcap": "mcap",
    "sub dir/ünïcode.bag": "ros1",
    "sub dir/ros2 bag": "ros2",
    "csv/flight.csv": "csv",
    'csv/x<y>&"z.csv': "csv",
    "mcap1/old.mcap": "mcap-ros1",
}
BROKEN = {
    "broken/empty.bag": "empty",
    "broken/garbage.ulg": "garbage",
    "broken/no_gps.csv": "no GPS",
    "broken/truncated.mcap": "truncated to nothing",
}
TRUNCATED_OK = "broken/cut.mcap"
ALL_LOGS = sorted([*GOOD, *BROKEN, TRUNCATED_OK])
PASSING = sorted([*GOOD, TRUNCATED_OK])


def _flight(seed: int, duration_s: float = 60.0) -> Any:
    params = SimulationParams(duration_s=duration_s, baro_rate_hz=10.0, gps_rate_hz=2.0)
    return simulate_flight(params, seed=seed)


def make_archive(root: Path) -> Path:
    """Write the test archive under ``root`` (see GOOD, BROKEN)."""
    rng = np.random.default_rng(7)
    for i, (rel, fmt) in enumerate(sorted(GOOD.items())):
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        write_flight(path, _flight(seed=i).streams, fmt)
    broken = root / "broken"
    broken.mkdir()
    (broken / "empty.bag").write_bytes(b"")
    (broken / "garbage.ulg").write_bytes(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes())
    lines = ["time_s,baro_pressure_pa"] + [f"{t / 10:.1f},{95000 + t:.1f}" for t in range(300)]
    (broken / "no_gps.csv").write_text("\n".join(lines) + "\n")
    whole = (root / "a flight.mcap").read_bytes()
    (broken / "truncated.mcap").write_bytes(whole[:300])
    (broken / "cut.mcap").write_bytes(whole[: len(whole) * 7 // 10])
    # Not logs: a note, a hidden file, a file inside the bag directory is not its own log.
    (root / "notes.txt").write_text("not a log\n")
    (root / ".hidden.mcap").write_bytes(whole)
    return root


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_archive(tmp_path_factory.mktemp("archive"))


@pytest.fixture(scope="module")
def first_run(archive: Path, tmp_path_factory: pytest.TempPathFactory) -> BatchResult:
    out = tmp_path_factory.mktemp("out") / "batch out"
    return run_batch(archive, out, BatchOptions(jobs=2, junit=out / "junit.xml"))


def _rows(result: BatchResult) -> dict[str, LogRow]:
    return {row.path: row for row in result.rows}


# --- discovery ---------------------------------------------------------------------------


def test_discover_finds_every_log_and_not_inside_bag_dirs(archive: Path) -> None:
    found = discover(archive)
    assert [log.rel for log in found.logs] == ALL_LOGS
    bag = next(log for log in found.logs if log.rel == "sub dir/ros2 bag")
    assert bag.is_dir and bag.path == archive / "sub dir" / "ros2 bag"
    assert found.notes == []


def test_include_exclude_patterns(archive: Path) -> None:
    rels = lambda **kw: [log.rel for log in discover(archive, **kw).logs]  # noqa: E731
    assert rels(include=["*.mcap"]) == [
        "a flight.mcap",
        "broken/cut.mcap",
        "broken/truncated.mcap",
        "mcap1/old.mcap",
    ]
    assert rels(exclude=["broken"]) == sorted(GOOD)
    assert rels(include=["sub dir"], exclude=["*.bag"]) == ["sub dir/ros2 bag"]
    assert rels(include=["./csv/"]) == ["csv/flight.csv", 'csv/x<y>&"z.csv']
    assert rels(include=["nothing*"]) == []
    assert matches("a/b/c.mcap", ["a/b"]) and not matches("a/bc.mcap", ["a/b"])


def test_symlinks_out_of_the_archive_are_skipped_and_loops_walked_once(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    write_flight(outside / "secret.mcap", _flight(1).streams, "mcap")
    arch = tmp_path / "arch"
    (arch / "d").mkdir(parents=True)
    write_flight(arch / "d" / "f.mcap", _flight(2).streams, "mcap")
    (arch / "link.mcap").symlink_to(outside / "secret.mcap")
    (arch / "linkdir").symlink_to(outside)
    (arch / "d" / "loop").symlink_to(arch / "d")
    (arch / "inner.mcap").symlink_to(arch / "d" / "f.mcap")
    (arch / "dangling.mcap").symlink_to(tmp_path / "nope.mcap")
    found = discover(arch)
    assert [log.rel for log in found.logs] == ["d/f.mcap", "inner.mcap"]
    text = "\n".join(found.notes)
    assert "link.mcap: symbolic link pointing outside the archive" in text
    assert "linkdir: symbolic link pointing outside the archive" in text
    assert "dangling.mcap: broken symbolic link" in text


def test_outdir_inside_archive_is_skipped(tmp_path: Path) -> None:
    arch = tmp_path / "arch"
    arch.mkdir()
    write_flight(arch / "f.csv", _flight(3).streams, "csv")
    out = arch / "out"
    first = run_batch(arch, out, BatchOptions(jobs=1))
    assert [r.path for r in first.rows] == ["f.csv"]
    second = run_batch(arch, out, BatchOptions(jobs=1))
    # summary.csv and f.csv.parquet inside OUTDIR are not taken for logs.
    assert [(r.path, r.status) for r in second.rows] == [("f.csv", "skipped")]
    assert any("it is the output directory" in n for n in second.notes)


# --- statuses, summaries, JUnit ----------------------------------------------------------


def test_statuses_and_messages(first_run: BatchResult) -> None:
    rows = _rows(first_run)
    assert sorted(rows) == ALL_LOGS
    assert first_run.found == len(ALL_LOGS)
    for rel in GOOD:
        assert rows[rel].status == "ok", (rel, rows[rel].message)
        assert rows[rel].passed and rows[rel].message == ""
        assert rows[rel].output == f"{rel}.parquet"
        assert rows[rel].sidecar == f"{rel}.json"
        assert rows[rel].cpu_s > 0 and rows[rel].wall_s > 0
    formats = {"mcap": "mcap", "mcap-ros1": "mcap", "ros1": "ros1", "ros2": "ros2", "csv": "csv"}
    assert {rel: rows[rel].format for rel in GOOD} == {r: formats[f] for r, f in GOOD.items()}
    assert rows["broken/garbage.ulg"].format == "ulog"  # by its suffix
    assert rows["broken/empty.bag"].format is None
    for rel in BROKEN:
        row = rows[rel]
        assert row.status == "error" and row.result == "error" and not row.passed
        assert str(first_run.archive / rel) in row.message  # names the file
        assert "\n" not in row.message
        assert row.output is None
    assert "empty" in rows["broken/empty.bag"].message
    assert "ULog" in rows["broken/garbage.ulg"].message
    assert "gps" in rows["broken/no_gps.csv"].message.lower()
    assert "truncated" in rows["broken/truncated.mcap"].message
    half = rows[TRUNCATED_OK]
    assert half.status == "ok" and half.figures["completeness"] < 1.0
    assert half.figures["warning_count"] >= 1
    assert first_run.counts() == {
        "ok": len(PASSING),
        "threshold": 0,
        "error": len(BROKEN),
        "crash": 0,
        "skipped": 0,
        "failed": len(BROKEN),
    }
    assert first_run.exit_code == 1


def test_outputs_mirror_the_archive_and_match_single_log_runs(
    first_run: BatchResult, tmp_path: Path
) -> None:
    out = first_run.outdir
    for rel in ("a flight.mcap", "sub dir/ros2 bag", 'csv/x<y>&"z.csv'):
        batch_file = out / f"{rel}.parquet"
        assert batch_file.is_file()
        single = tmp_path / "single.parquet"
        run_single(first_run.archive / rel, single, force=True)
        a, b = pq.read_table(batch_file), pq.read_table(single)
        assert a.equals(b)
        assert a.schema.metadata == b.schema.metadata
    # No temporary files anywhere, nothing for the broken logs but their sidecars.
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert not (out / "broken" / "empty.bag.parquet").exists()
    assert (out / "broken" / "empty.bag.json").is_file()


def test_summary_rows_use_summarize_figures(first_run: BatchResult) -> None:
    from zsb_replay.output.parquet import read_output
    from zsb_replay.summary import summarize

    row = _rows(first_run)["a flight.mcap"]
    table, meta = read_output(first_run.outdir / "a flight.mcap.parquet")
    s = summarize(table, meta)
    assert row.figures["rms_gps_zsb_m"] == s.rms_vs_gps_m["h_zsb_m"]
    assert row.figures["rms_truth_zsb_m"] == s.rms_vs_truth_m["h_zsb_m"]
    assert row.figures["rms_gps_baro_alt_m"] == s.rms_vs_gps_m["baro_alt_m"]
    assert row.figures["nis_mean"] == s.nis_mean
    assert row.figures["final_b_m"] == s.final_b_m
    assert row.figures["fixes_used"] == s.fixes_used
    assert row.figures["baro_samples"] == table.num_rows == 600
    assert row.figures["rms_gps_kf2_m"] is None  # not run
    assert row.sha256 == meta["source"]["sha256"]


def test_summary_parquet_and_csv(first_run: BatchResult) -> None:
    table = pq.read_table(first_run.files["summary_parquet"])
    assert table.schema.remove_metadata().equals(summary_schema())
    assert table.column_names == list(SUMMARY_COLUMNS)
    records = table.to_pylist()
    assert [r["path"] for r in records] == ALL_LOGS
    for rec in records:
        row = _rows(first_run)[rec["path"]]
        assert rec == row.record()
    with first_run.files["summary_csv"].open(newline="", encoding="utf-8") as fh:
        lines = list(csv.DictReader(fh))
    assert [r["path"] for r in lines] == ALL_LOGS
    by_path = {r["path"]: r for r in lines}
    rec = next(r for r in records if r["path"] == "a flight.mcap")
    # Rounded to six significant digits (the Parquet summary keeps them all).
    cell = by_path["a flight.mcap"]["rms_gps_zsb_m"]
    assert cell == f"{rec['rms_gps_zsb_m']:.6g}" and len(cell.replace(".", "")) <= 7
    assert float(cell) == pytest.approx(rec["rms_gps_zsb_m"], rel=1e-5)
    assert by_path["a flight.mcap"]["passed"] == "true"
    assert by_path["broken/empty.bag"]["rms_gps_zsb_m"] == ""


def test_index_html_escapes_and_links(first_run: BatchResult) -> None:
    text = first_run.files["index"].read_text(encoding="utf-8")
    # One inline script (the sorting), nothing fetched from anywhere.
    assert text.lower().count("<script") == 1 and "<script>" in text
    assert " src=" not in text.lower() and "http" not in text.lower()
    assert "x&lt;y&gt;&amp;&quot;z.csv" in text
    assert "x<y>" not in text
    assert 'href="csv/x%3Cy%3E%26%22z.csv.parquet"' in text
    assert 'href="sub%20dir/%C3%BCn%C3%AFcode.bag.parquet"' in text
    assert text.count("<tr class=") == len(ALL_LOGS)
    assert "error: 4" in text


def test_junit_xml(first_run: BatchResult) -> None:
    root = ET.parse(first_run.outdir / "junit.xml").getroot()
    assert root.tag == "testsuites"
    suite = root.find("testsuite")
    assert suite is not None
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ALL_LOGS
    assert suite.get("tests") == str(len(ALL_LOGS))
    assert suite.get("failures") == str(len(BROKEN)) and suite.get("errors") == "0"
    failed = {c.get("name"): c.find("failure") for c in cases if c.find("failure") is not None}
    assert sorted(failed) == sorted(BROKEN)
    assert "empty" in (failed["broken/empty.bag"].get("message") or "")
    ok = next(c for c in cases if c.get("name") == "sub dir/ünïcode.bag")
    assert ok.get("classname") == "zsb-replay.sub dir"
    assert "rms_gps_zsb_m" in (ok.findtext("system-out") or "")


# --- incremental runs --------------------------------------------------------------------


def test_rerun_skips_everything_and_keeps_rows(first_run: BatchResult, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(first_run.outdir, out)
    again = run_batch(first_run.archive, out, BatchOptions(jobs=2, junit=out / "junit.xml"))
    rows, before = _rows(again), _rows(first_run)
    assert {r.status for r in again.rows} == {"skipped"}
    for rel, row in rows.items():
        assert row.result == before[rel].result
        assert row.passed == before[rel].passed
        assert row.figures == before[rel].figures
        assert row.message == before[rel].message
        assert row.processed_at == before[rel].processed_at
    assert again.exit_code == 1  # the stored errors still fail
    root = ET.parse(out / "junit.xml").getroot()
    suite = root.find("testsuite")
    assert suite is not None
    assert suite.get("skipped") == str(len(PASSING))
    skipped = [c for c in suite.findall("testcase") if c.find("skipped") is not None]
    assert len(skipped) == len(PASSING)
    failure = next(c for c in suite.findall("testcase") if c.get("name") == "broken/empty.bag")
    assert (failure.find("failure").get("message") or "").startswith("unchanged since")  # type: ignore[union-attr]


def test_changed_log_reruns_alone_and_force_reruns_all(archive: Path, tmp_path: Path) -> None:
    arch = tmp_path / "arch"
    shutil.copytree(archive, arch, symlinks=True)
    out = tmp_path / "out"
    opts = BatchOptions(jobs=2, exclude=("broken",))
    first = run_batch(arch, out, opts)
    assert first.exit_code == 0 and {r.status for r in first.rows} == {"ok"}
    # Same size, other bytes: the hash decides.
    target = arch / "csv" / "flight.csv"
    text = target.read_text()
    target.write_text(text.replace("1", "2", 1))
    assert len(target.read_text()) == len(text)
    # A ROS 2 bag directory changed by one file.
    write_flight(arch / "mcap1" / "old.mcap", _flight(99).streams, "mcap-ros1", force=True)
    second = run_batch(arch, out, opts)
    statuses = {r.path: r.status for r in second.rows}
    assert statuses.pop("csv/flight.csv") == "ok"
    assert statuses.pop("mcap1/old.mcap") == "ok"
    assert set(statuses.values()) == {"skipped"}
    third = run_batch(arch, out, opts)
    assert {r.status for r in third.rows} == {"skipped"}
    forced = run_batch(arch, out, BatchOptions(jobs=2, exclude=("broken",), force=True))
    assert {r.status for r in forced.rows} == {"ok"}
    # Another config: every log is replayed again.
    config = Config().with_overrides({"hypotheses.count": 21})
    other = run_batch(arch, out, BatchOptions(jobs=2, exclude=("broken",), config=config))
    assert {r.status for r in other.rows} == {"ok"}


def test_removed_output_is_rebuilt(archive: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    opts = BatchOptions(jobs=1, include=("a flight.mcap",))
    run_batch(archive, out, opts)
    (out / "a flight.mcap.parquet").unlink()
    again = run_batch(archive, out, opts)
    assert [(r.path, r.status) for r in again.rows] == [("a flight.mcap", "ok")]
    assert (out / "a flight.mcap.parquet").is_file()


# --- thresholds --------------------------------------------------------------------------


def test_thresholds_fail_logs_and_are_rechecked_on_skip(archive: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    strict = BatchOptions(jobs=2, exclude=("broken",), thresholds=Thresholds(max_rms_m=0.01))
    result = run_batch(archive, out, strict)
    assert {r.status for r in result.rows} == {"threshold"}
    assert all("--max-rms-m 0.01" in r.message for r in result.rows)
    assert result.exit_code == 1
    # Unchanged logs are skipped, and judged by today's thresholds.
    loose = run_batch(archive, out, BatchOptions(jobs=2, exclude=("broken",)))
    assert {(r.status, r.result, r.passed) for r in loose.rows} == {("skipped", "ok", True)}
    assert loose.exit_code == 0
    again = run_batch(archive, out, strict)
    assert {(r.status, r.result) for r in again.rows} == {("skipped", "threshold")}
    assert again.exit_code == 1


def test_threshold_reasons() -> None:
    figs = {"rms_gps_zsb_m": 2.0, "nis_mean": 1.5}
    assert Thresholds().reasons(figs, ["w"]) == []
    assert Thresholds(max_rms_m=2.0, max_nis_mean=1.5).reasons(figs, []) == []
    reasons = Thresholds(max_rms_m=1.0, max_nis_mean=1.0, fail_on_warning=True).reasons(
        figs, ["first  warning", "second"]
    )
    assert reasons == [
        "RMS of ZSB - GPS 2.000 m > --max-rms-m 1",
        "mean NIS 1.500 > --max-nis-mean 1",
        "2 warning(s) with --fail-on-warning, the first: first warning",
    ]
    assert Thresholds(max_rms_m=1.0).reasons({"rms_gps_zsb_m": None}, []) == [
        "RMS of ZSB - GPS is not available (no used fix)"
    ]
    with pytest.raises(ConfigError, match="max-rms-m"):
        Thresholds(max_rms_m=float("nan")).validate()


def test_fail_on_warning(archive: Path, tmp_path: Path) -> None:
    result = run_batch(
        archive,
        tmp_path / "out",
        BatchOptions(jobs=1, include=(TRUNCATED_OK,), thresholds=Thresholds(fail_on_warning=True)),
    )
    (row,) = result.rows
    assert row.status == "threshold" and "--fail-on-warning" in row.message


# --- safety: OUTDIR, symlinks ------------------------------------------------------------


def test_outputs_never_leave_outdir(archive: Path, tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text("{}")
    (out / "sub dir").symlink_to(outside, target_is_directory=True)
    result = run_batch(archive, out, BatchOptions(jobs=2, include=("sub dir", "a flight.mcap")))
    rows = _rows(result)
    assert rows["a flight.mcap"].status == "ok"
    for rel in ("sub dir/ünïcode.bag", "sub dir/ros2 bag"):
        assert rows[rel].status == "error"
        assert "symbolic link" in rows[rel].message
    assert list(outside.iterdir()) == []


def test_outdir_that_no_batch_wrote_is_refused(archive: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    opts = BatchOptions(jobs=1, include=("a flight.mcap",))
    with pytest.raises(OutputError, match="not empty and was not written by zsb-replay batch"):
        run_batch(archive, out, opts)
    result = run_batch(archive, out, BatchOptions(jobs=1, include=("a flight.mcap",), force=True))
    assert result.exit_code == 0
    assert (out / "precious.txt").read_text() == "keep me"
    assert (out / MARKER).is_file()


def test_log_named_like_a_summary_file_is_an_error(tmp_path: Path) -> None:
    arch = tmp_path / "arch"
    arch.mkdir()
    write_flight(arch / "summary", _flight(4).streams, "ros2")  # -> summary.parquet
    write_flight(arch / "ok.csv", _flight(5).streams, "csv")
    result = run_batch(arch, tmp_path / "out", BatchOptions(jobs=1))
    rows = _rows(result)
    assert rows["summary"].status == "error"
    assert "would overwrite the batch's own file" in rows["summary"].message
    assert rows["ok.csv"].status == "ok"
    assert pq.read_table(tmp_path / "out" / "summary.parquet").num_rows == 2


def test_usage_errors(archive: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        run_batch(tmp_path / "missing", tmp_path / "out")
    with pytest.raises(ConfigError, match="cannot be the archive"):
        run_batch(archive, archive)
    with pytest.raises(ConfigError, match="unknown comparator"):
        run_batch(archive, tmp_path / "out", BatchOptions(compare=("nope",)))
    with pytest.raises(ConfigError, match="unknown report format"):
        run_batch(archive, tmp_path / "out", BatchOptions(report="docx"))
    assert not (tmp_path / "out").exists()  # checked before anything is written


# --- crashes and Ctrl-C ------------------------------------------------------------------


def test_crash_is_recorded_and_the_rest_go_on(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = batch_worker._replay

    def buggy(task: Any, path: Path, t0: float) -> Any:
        if task.rel == "csv/flight.csv":
            raise RuntimeError("boom in the filter")
        if task.rel == "a flight.mcap":
            os.kill(os.getpid(), signal.SIGKILL)  # a worker that dies (a C library crash)
        return real(task, path, t0)

    monkeypatch.setattr(batch_worker, "_replay", buggy)
    junit = tmp_path / "j" / "junit.xml"
    result = run_batch(
        archive,
        tmp_path / "out",
        BatchOptions(jobs=2, exclude=("broken",), start_method="fork", junit=junit),
    )
    rows = _rows(result)
    crash = rows["csv/flight.csv"]
    assert crash.status == "crash" and not crash.passed
    assert crash.message == "internal error: RuntimeError: boom in the filter"
    assert crash.traceback is not None and "RuntimeError: boom in the filter" in crash.traceback
    died = rows["a flight.mcap"]
    assert died.status == "crash"
    assert "worker process died (killed by signal 9)" in died.message
    others = [r for r in result.rows if r.path not in ("csv/flight.csv", "a flight.mcap")]
    assert others and {r.status for r in others} == {"ok"}
    assert result.exit_code == 1
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("errors") == "2"
    # A crash is never cached: the next run replays the log.
    monkeypatch.setattr(batch_worker, "_replay", real)
    again = run_batch(archive, tmp_path / "out", BatchOptions(jobs=2, exclude=("broken",)))
    statuses = _rows(again)
    assert statuses["csv/flight.csv"].status == "ok"
    assert statuses["a flight.mcap"].status == "ok"


def test_ctrl_c_stops_workers_keeps_finished_and_leaves_no_temporaries(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zsb_replay.atomic import atomic_output

    ctx = multiprocessing.get_context("fork")
    writing = ctx.Event()
    never = ctx.Event()
    real = batch_worker._replay

    def replay(task: Any, path: Path, t0: float) -> Any:
        if task.rel == "a flight.mcap":
            with atomic_output(Path(task.output), force=True) as tmp:
                tmp.write_bytes(b"half a parquet file")
                writing.set()
                never.wait()  # until the batch is stopped
        assert writing.wait(60)
        return real(task, path, t0)

    monkeypatch.setattr(batch_worker, "_replay", replay)

    class StopAfterFirst:
        def start(self, total: int) -> None:
            self.total = total

        def advance(self, row: LogRow) -> None:
            raise KeyboardInterrupt

    out = tmp_path / "out"
    with pytest.raises(BatchInterrupted) as info:
        run_batch(
            archive,
            out,
            BatchOptions(jobs=2, include=("a flight.mcap", "csv/flight.csv"), start_method="fork"),
            progress=StopAfterFirst(),
        )
    result = info.value.result
    assert result.interrupted and result.exit_code == 130
    assert [(r.path, r.status) for r in result.rows] == [("csv/flight.csv", "ok")]
    assert multiprocessing.active_children() == []
    assert [p.name for p in out.rglob("*") if ".tmp" in p.name] == []
    assert not (out / "a flight.mcap.parquet").exists()
    assert (out / "csv" / "flight.csv.parquet").is_file()
    summary = pq.read_table(out / "summary.parquet").to_pylist()
    assert [r["path"] for r in summary] == ["csv/flight.csv"]
    assert "interrupted" in (out / "index.html").read_text()


def test_process_log_in_process_skip_logic(archive: Path, tmp_path: Path) -> None:
    from zsb_replay.batch.runner import _plan
    from zsb_replay.batch.worker import process_log, run_key
    from zsb_replay.readers.base import ReadOptions

    logs = [log for log in discover(archive).logs if log.rel == "csv/flight.csv"]
    options = BatchOptions()
    key = run_key(options.config, options.read_options, smooth=False, compare=())
    (out := tmp_path / "out").mkdir()
    (task,), _ = _plan(logs, out.resolve(), options, key, set())
    first = process_log(task)
    assert first.status == "ok" and first.has_output
    doc = json.loads(Path(task.sidecar).read_text())
    assert doc["sha256"] == first.sha256 and doc["key"] == key and doc["result"] == "ok"
    assert process_log(task).status == "skipped"
    # The key covers the config, the read options, smooth and compare (not their order).
    assert run_key(options.config, ReadOptions(baro_topic="/x"), smooth=False, compare=()) != key
    assert run_key(options.config, options.read_options, smooth=True, compare=()) != key
    assert run_key(Config(), ReadOptions(), smooth=False, compare=("imm", "kf2")) == run_key(
        Config(), ReadOptions(), smooth=False, compare=("kf2", "imm")
    )
    # A damaged sidecar is not trusted: the log is replayed.
    Path(task.sidecar).write_text("{not json")
    assert process_log(task).status == "ok"


# --- the command line --------------------------------------------------------------------


def _cli(*args: str) -> Any:
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_cli_exit_codes_and_progress(archive: Path, tmp_path: Path) -> None:
    res = _cli("batch", str(archive), "-o", str(tmp_path / "o1"), "--jobs", "2")
    assert res.exit_code == 1, res.output
    assert f"[ 1/{len(ALL_LOGS)}]" in res.stderr and "failed so far" in res.stderr
    assert "error     broken/empty.bag:" in res.stderr
    # The closing line agrees with itself: passed + failed = logs, the reasons add up.
    n_failed = len(ALL_LOGS) - len(PASSING)
    assert (
        f"{len(ALL_LOGS)} log(s): {len(PASSING)} passed, {n_failed} failed ({n_failed} error); "
        f"{len(ALL_LOGS)} replayed, 0 skipped as unchanged;" in res.stderr
    )
    res = _cli("batch", str(archive), "-o", str(tmp_path / "o2"), "-j", "2", "--exclude", "broken")
    assert res.exit_code == 0, res.output
    res = _cli(
        "batch",
        str(archive),
        "-o",
        str(tmp_path / "o2"),
        "-j",
        "2",
        "--exclude",
        "broken",
        "--max-rms-m",
        "0.01",
        "--junit",
        str(tmp_path / "j.xml"),
    )
    assert res.exit_code == 1
    assert "skipped/threshold" in res.stderr
    assert ET.parse(tmp_path / "j.xml").getroot().get("failures") == str(len(GOOD))


def test_cli_usage_errors_exit_2(archive: Path, tmp_path: Path) -> None:
    out = str(tmp_path / "out")
    res = _cli("batch", str(tmp_path / "missing"), "-o", out)
    assert res.exit_code == 2 and "does not exist" in res.output
    res = _cli("batch", str(archive), "-o", out, "--set", "hypotheses.count=0")
    assert res.exit_code == 2 and "hypotheses.count" in res.stderr
    res = _cli("batch", str(archive), "-o", out, "--compare", "nope")
    assert res.exit_code == 2 and "unknown comparator" in res.stderr
    res = _cli("batch", str(archive), "-o", out, "--jobs", "0")
    assert res.exit_code == 2
    res = _cli("batch", str(archive), "-o", str(archive))
    assert res.exit_code == 2 and "cannot be the archive" in res.stderr
    assert not (tmp_path / "out").exists()


def test_cli_empty_archive(tmp_path: Path) -> None:
    (empty := tmp_path / "empty").mkdir()
    (empty / "readme.txt").write_text("no logs here")
    res = _cli("batch", str(empty), "-o", str(tmp_path / "out"))
    assert res.exit_code == 1
    assert "no logs found under" in res.stderr and "--allow-empty" in res.stderr
    assert pq.read_table(tmp_path / "out" / "summary.parquet").num_rows == 0
    res = _cli("batch", str(empty), "-o", str(tmp_path / "out"), "--allow-empty")
    assert res.exit_code == 0
    assert "No logs were found" in (tmp_path / "out" / "index.html").read_text()


def test_cli_interrupt_exits_130(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from zsb_replay.batch import runner

    def interrupted(archive_: Any, outdir: Any, options: Any, progress: Any = None) -> Any:
        raise BatchInterrupted(
            BatchResult(Path(archive_), Path(outdir), [], found=3, interrupted=True)
        )

    monkeypatch.setattr(runner, "run_batch", interrupted)
    res = _cli("batch", str(archive), "-o", str(tmp_path / "out"))
    assert res.exit_code == 130
    assert "interrupted: 0 of 3 log(s)" in res.stderr


def test_cli_report_option(archive: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["batch", str(archive), "-o", str(out), "--report", "html", "--include", "a flight.mcap"]
    res = _cli(*args)
    assert res.exit_code == 0, res.stderr
    report = out / "a flight.mcap.html"
    assert report.is_file() and report.stat().st_size > 1000
    assert 'href="a%20flight.mcap.html"' in (out / "index.html").read_text()
    assert pq.read_table(out / "summary.parquet").column("report").to_pylist() == [
        "a flight.mcap.html"
    ]
    # A rerun skips the log; a removed report is rebuilt from the stored output.
    report.unlink()
    res = _cli(*args)
    assert res.exit_code == 0 and "skipped/ok" in res.stderr
    assert report.is_file()


def test_cli_report_unavailable_fails_clearly(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    # The report package cannot be imported (as when matplotlib is missing).
    monkeypatch.setitem(sys.modules, "zsb_replay.report", None)
    res = _cli("batch", str(archive), "-o", str(tmp_path / "out"), "--report", "pdf")
    assert res.exit_code == 2
    assert "zsb_replay.report.build_report" in res.stderr and "--report none" in res.stderr
    assert not (tmp_path / "out").exists()


def test_batch_has_every_reading_and_config_option_of_run() -> None:
    import click

    ctx = click.Context(main)
    # run-only: the log, its output, its report file (batch has --report FORMAT instead).
    run_only = {"log", "output", "report_path"}
    run_names = {p.name for p in main.commands["run"].get_params(ctx)} - run_only
    batch_names = {p.name for p in main.commands["batch"].get_params(ctx)}
    assert run_names <= batch_names, run_names - batch_names
    assert {"jobs", "include", "exclude", "scheduler", "junit", "max_rms_m"} <= batch_names


def test_cli_import_stays_light() -> None:
    code = (
        "import sys\n"
        "from zsb_replay.cli import main\n"
        "try:\n"
        "    main(['batch', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('pyarrow', 'pandas', 'dask', 'distributed', 'mcap', 'rosbags',"
        " 'numba', 'matplotlib', 'zsb_replay.batch.runner') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout, out.stdout + out.stderr
    assert "--max-rms-m" in out.stdout


def test_junit_and_index_survive_hostile_names_and_messages(tmp_path: Path) -> None:
    from zsb_replay.batch.outputs import write_index_html, write_junit

    rows = [
        LogRow("a\x01b.csv", "csv", "error", "error", False, message="bad \x1b[31mred\x00"),
        LogRow("<script>.mcap", None, "crash", "crash", False, message="x", traceback="tb"),
        LogRow("ok.mcap", "mcap", "skipped", "ok", True, figures={"rms_gps_zsb_m": 1.5}),
    ]
    result = BatchResult(tmp_path, tmp_path, rows, found=3)
    write_junit(result, tmp_path / "j.xml")
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    assert suite is not None
    assert (suite.get("failures"), suite.get("errors"), suite.get("skipped")) == ("1", "1", "1")
    names = [c.get("name") for c in suite.findall("testcase")]
    assert names == ["a\\x01b.csv", "<script>.mcap", "ok.mcap"]  # controls made visible
    failure = suite.find("testcase/failure")
    assert failure is not None and "\x1b" not in ET.tostring(failure, encoding="unicode")
    assert "\\x1b[31mred\\x00" in (failure.get("message") or "")
    write_index_html(result, tmp_path / "index.html")
    text = (tmp_path / "index.html").read_text()
    assert "\x1b" not in text and "\\x1b[31m" in text
    # The only script element is the page's own sorting; the hostile name is escaped.
    assert text.count("<script") == 1 and "<script>.mcap" not in text
    assert "&lt;script&gt;.mcap" in text


def test_default_jobs_is_the_cores_this_process_may_use(monkeypatch: pytest.MonkeyPatch) -> None:
    from zsb_replay.batch.runner import default_jobs

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 2, 5}, raising=False)
    assert default_jobs() == 3
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(), raising=False)
    assert default_jobs() == 1  # never 0 workers

    def refused(pid: int) -> set[int]:
        raise OSError("no affinity here")

    monkeypatch.setattr(os, "sched_getaffinity", refused, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    assert default_jobs() == 6
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown: one worker
    assert default_jobs() == 1
