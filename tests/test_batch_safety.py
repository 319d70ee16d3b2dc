"""Batch safety (issue 11): symlink loops and unreadable entries are skipped with a note; a
log's Parquet, report and sidecar appear together or not at all; any number of
SIGINT/SIGTERM still write the summaries of what finished, and say what was left."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from conftest import make_streams
from test_batch_worker_parts import log_task

from zsb_replay.batch import runner, worker
from zsb_replay.batch.command import _sigterm_as_interrupt
from zsb_replay.batch.results import BatchInterrupted
from zsb_replay.batch.runner import BatchOptions, run_batch
from zsb_replay.pipeline import run
from zsb_replay.writers import write_flight


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("arch")
    for i in range(6):
        write_flight(root / f"f{i}.mcap", make_streams(seed=i), "mcap")
    # One replay here imports the readers and warms the kernels, so that workers forked
    # from this process (start_method="fork") start their first log as quickly as the
    # forkserver's preloaded ones.
    run(root / "f0.mcap", tmp_path_factory.mktemp("warm") / "f0.parquet")
    return root


def test_symlink_loops_are_skipped_with_a_note(archive: Path, tmp_path: Path) -> None:
    loops = tmp_path / "loops"
    loops.mkdir()
    write_flight(loops / "ok.mcap", make_streams(), "mcap")
    (loops / "a.mcap").symlink_to("b.mcap")
    (loops / "b.mcap").symlink_to("a.mcap")
    (loops / "d1").symlink_to("d2")
    (loops / "d2").symlink_to("d1")
    result = run_batch(loops, tmp_path / "out", BatchOptions(jobs=1))
    assert [r.path for r in result.rows] == ["ok.mcap"] and result.exit_code == 0
    assert sum("symbolic link loop" in n for n in result.notes) == 4, result.notes


def test_unreadable_entry_is_skipped_with_a_note(tmp_path: Path, monkeypatch) -> None:
    arch = tmp_path / "a"
    arch.mkdir()
    write_flight(arch / "ok.mcap", make_streams(), "mcap")
    write_flight(arch / "locked.mcap", make_streams(), "mcap")
    real_access = os.access

    def access(path: Any, mode: int, *args: Any, **kw: Any) -> bool:
        return False if Path(path).name == "locked.mcap" else real_access(path, mode, *args, **kw)

    monkeypatch.setattr("zsb_replay.batch.discover.os.access", access)
    result = run_batch(arch, tmp_path / "out", BatchOptions(jobs=1))
    assert [r.path for r in result.rows] == ["ok.mcap"]
    assert any("locked.mcap: cannot read it" in n for n in result.notes)


def test_sidecar_is_removed_first_and_written_last(archive: Path, tmp_path: Path, monkeypatch):
    out = tmp_path / "out"
    run_batch(archive, out, BatchOptions(jobs=1, include=("f0.mcap",)))
    sidecar = out / "f0.mcap.json"
    assert sidecar.is_file()
    seen = tmp_path / "seen.txt"  # the worker is another (forked) process
    real = worker._replay

    def replay(task: Any, path: Path, t0: float) -> Any:
        with seen.open("a") as fh:  # was the old sidecar there while the Parquet is written?
            fh.write(f"{sidecar.exists()}\n")
        return real(task, path, t0)

    monkeypatch.setattr(worker, "_replay", replay)
    options = BatchOptions(jobs=1, include=("f0.mcap",), force=True, start_method="fork")
    run_batch(archive, out, options)
    assert seen.read_text().split() == ["False"] and sidecar.is_file()


def test_stopped_log_leaves_no_parquet_without_its_sidecar(tmp_path: Path) -> None:
    task = dataclasses.replace(
        log_task(tmp_path, tmp_path / "x.mcap"),
        report_path=str(tmp_path / "x.mcap.html"),
        report="html",
    )
    Path(task.output).write_bytes(b"new parquet")
    Path(task.report_path or "").write_text("report")
    assert sorted(worker.remove_uncommitted(task)) == sorted([task.output, task.report_path])
    assert not Path(task.output).exists()
    Path(task.output).write_bytes(b"committed")
    Path(task.sidecar).write_text("{}")
    assert worker.remove_uncommitted(task) == [] and Path(task.output).exists()


def test_repeated_sigterm_still_writes_the_summaries(archive: Path, tmp_path: Path, monkeypatch):
    """A SIGTERM after the first log, another while the pool stops, a third while the
    summaries are written (as `timeout` and CI runners do): the summaries of what finished
    are written and every Parquet has its sidecar.

    Only f0 may finish, and only once f1 is inside its sidecar's atomic write (its Parquet
    committed, a temporary sidecar open); every log but f0 stops there until the pool
    terminates its worker. So which logs finish, and where f1 stands, do not depend on how
    fast the machine is (the waits' timeouts only bound a broken run).
    """
    out = tmp_path / "out"
    me = os.getpid()
    fork = multiprocessing.get_context("fork")
    f1_in_sidecar = fork.Event()
    release = fork.Event()  # never set: the workers are stopped
    real_sidecar = worker._write_sidecar

    def write_sidecar(path: Path, doc: Any) -> None:
        if path.name == "f0.mcap.json":
            assert f1_in_sidecar.wait(60.0)
            real_sidecar(path, doc)
            return
        from zsb_replay.atomic import atomic_output

        with atomic_output(path, force=True) as tmp:
            tmp.write_text("{")
            if path.name == "f1.mcap.json":
                f1_in_sidecar.set()
            release.wait(60.0)  # SIGTERM (SystemExit in the worker) ends the wait
            tmp.write_text("{}")

    class Progress:
        n = 0

        def start(self, total: int) -> None:
            pass

        def advance(self, row: Any) -> None:
            self.n += 1
            if self.n == 1:
                os.kill(me, signal.SIGTERM)

    real_remove = runner.remove_uncommitted

    def remove_uncommitted(task: Any) -> list[str]:
        os.kill(me, signal.SIGTERM)  # during the shutdown
        return real_remove(task)

    from zsb_replay.batch import outputs

    real_csv = outputs.write_summary_csv

    def write_summary_csv(result: Any, path: Path) -> None:
        os.kill(me, signal.SIGINT)  # while the summaries are written
        real_csv(result, path)

    monkeypatch.setattr(worker, "_write_sidecar", write_sidecar)  # the forked workers too
    monkeypatch.setattr(runner, "remove_uncommitted", remove_uncommitted)
    monkeypatch.setattr(outputs, "write_summary_csv", write_summary_csv)
    options = BatchOptions(jobs=2, start_method="fork")
    with _sigterm_as_interrupt() as received, pytest.raises(BatchInterrupted) as info:
        run_batch(archive, out, options, progress=Progress())
    result = info.value.result
    # f1 and f2 were in flight (two removals, each with its SIGTERM), then the SIGINT.
    assert received == [signal.SIGTERM] * 3 + [signal.SIGINT]
    for name in ("summary.csv", "summary.parquet", "index.html"):
        assert (out / name).is_file(), name
    assert result.interrupted and result.stopped == ["f1.mcap", "f2.mcap"]
    summary = pq.read_table(out / "summary.parquet").column("path").to_pylist()
    assert summary == ["f0.mcap"]
    # f1's committed Parquet had no sidecar: removed with it; no temporary is left.
    assert sorted(p.name for p in out.glob("f*.mcap.*")) == ["f0.mcap.json", "f0.mcap.parquet"]
    assert not list(out.glob(".*.tmp"))
    line = result.summary_line()
    assert "2 log(s) stopped mid-way" in line and "3 not started" in line, line


def test_a_log_stopped_after_its_commit_is_read_back_from_its_sidecar(tmp_path: Path) -> None:
    """A worker stopped after it wrote the sidecar (the commit) but before it reported: the
    summary still lists the log, from the sidecar (a race a loaded machine shows)."""
    log = tmp_path / "x.mcap"
    write_flight(log, make_streams(), "mcap")
    task = log_task(tmp_path, log)
    assert worker.committed_outcome(task) is None  # nothing committed yet
    done = worker.process_log(task)
    assert done.result == "ok"
    back = worker.committed_outcome(task)
    assert back is not None and (back.status, back.result) == ("ok", "ok")
    assert back.figures == done.figures and back.sha256 == done.sha256
    assert worker.committed_outcome(dataclasses.replace(task, key="other")) is None
    with log.open("ab") as fh:  # the log changed since that sidecar was written
        fh.write(b"\0")
    assert worker.committed_outcome(task) is None
