"""Batch mode under real signals: SIGINT, SIGTERM (once and twice), a worker killed mid-log.

Every test here runs ``zsb-replay batch`` as its own process and signals it with
``os.kill`` / ``os.killpg`` (a terminal's Ctrl-C reaches the whole process group; a CI
runner's cancel is a SIGTERM to the parent, often followed by a second). What the README
promises is what is asserted: the logs that finished are kept and summarised, the log in
flight leaves no temporary file and no output, the other logs are still processed after a
worker dies (also with ``-j 1``, where the dead worker must be replaced), and the exit code.

To have a log *in flight* when the signal arrives, the batch is started from a small
launcher that holds one log (``a_hold.csv``) inside its atomic output, with a half-written
temporary file, until a signal ends the worker; every other log is replayed for real. The
launcher also pins the pool's start method to ``fork`` so the worker inherits the hold.
A few in-process tests check the pool's own clean-up paths alone.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from zsb_replay.batch import BatchInterrupted, BatchOptions, run_batch
from zsb_replay.batch import runner as batch_runner
from zsb_replay.batch import worker as batch_worker
from zsb_replay.batch.results import LogRow
from zsb_replay.config import Config
from zsb_replay.readers.base import ReadOptions
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

HOLD = "a_hold.csv"
OTHERS = ("b.csv", "c.csv", "d.csv")
WAIT_S = 60.0

LAUNCHER = textwrap.dedent(
    """
    import os
    import signal
    import sys
    from pathlib import Path

    from zsb_replay.atomic import atomic_output
    from zsb_replay.batch import runner, worker

    real = worker._replay
    ready = Path(os.environ["ZSB_TEST_READY"])


    def replay(task, path, t0):
        if task.rel == os.environ["ZSB_TEST_HOLD"]:
            with atomic_output(Path(task.output), force=True) as tmp:
                tmp.write_bytes(b"half a parquet file")
                part = ready.with_name(ready.name + ".part")
                part.write_text(str(os.getpid()))
                os.replace(part, ready)  # the test never reads a half-written pid
                while True:
                    signal.pause()  # until SIGTERM (SystemExit) or SIGKILL
        return real(task, path, t0)


    worker._replay = replay
    init = runner.ProcessPool.__init__
    runner.ProcessPool.__init__ = lambda self, jobs, start_method=None: init(self, jobs, "fork")

    from zsb_replay.cli import entry

    sys.argv = ["zsb-replay", *sys.argv[1:]]
    entry()
    """
)


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("signal-archive")
    params = SimulationParams(duration_s=30.0, baro_rate_hz=10.0, gps_rate_hz=2.0)
    for i, name in enumerate((HOLD, *OTHERS)):
        write_flight(root / name, simulate_flight(params, seed=i).streams, "csv")
    return root


class Batch:
    """A ``zsb-replay batch`` process; its stderr goes to a file the test can poll."""

    def __init__(self, tmp_path: Path, archive: Path, jobs: int) -> None:
        self.proc, self.ready, self.out = _start(tmp_path, archive, jobs, tmp_path / "stderr")
        self.err_path = tmp_path / "stderr"

    def stderr(self) -> str:
        return self.err_path.read_text(encoding="utf-8", errors="replace")

    def reported(self, rel: str) -> bool:
        """The batch itself has received the log's outcome (its progress line is out)."""
        return re.search(rf"\] ok +{re.escape(rel)} ", self.stderr()) is not None

    def finish(self) -> tuple[int, str]:
        try:
            self.proc.wait(timeout=WAIT_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            pytest.fail("the batch did not stop")
        return self.proc.returncode, self.stderr()

    def wait_for(self, cond: Any, what: str) -> None:
        deadline = time.monotonic() + WAIT_S
        while not cond():
            if self.proc.poll() is not None:
                pytest.fail(f"batch ended (exit {self.proc.returncode}) before {what}:\n"
                            f"{self.stderr()}")  # fmt: skip
            if time.monotonic() > deadline:
                pytest.fail(f"timed out waiting for {what}")
            time.sleep(0.02)


@pytest.fixture
def batches() -> Iterator[list[Batch]]:
    """The batches a test starts; any still running at the end (a failed test) is killed."""
    started: list[Batch] = []
    yield started
    for batch in started:
        if batch.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(batch.proc.pid, signal.SIGKILL)
            batch.proc.wait()


def _start(
    tmp_path: Path, archive: Path, jobs: int, err_path: Path
) -> tuple[subprocess.Popen[str], Path, Path]:
    launcher = tmp_path / "launch_batch.py"
    launcher.write_text(LAUNCHER)
    ready = tmp_path / "ready"
    out = tmp_path / "out"
    # The numpy kernel: these flights are short, and numba would only add its import.
    env = dict(os.environ, ZSB_TEST_READY=str(ready), ZSB_TEST_HOLD=HOLD, ZSB_REPLAY_KERNEL="numpy")
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, str(launcher), "batch", str(archive), "-o", str(out), "-j", str(jobs)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=err,
            text=True,
            start_new_session=True,  # its own process group, as a terminal gives a command
        )
    return proc, ready, out


def _committed(out: Path, rel: str) -> bool:
    return (out / f"{rel}.parquet").is_file() and (out / f"{rel}.json").is_file()


def _temporaries(out: Path) -> list[str]:
    return sorted(p.name for p in out.rglob("*") if p.name.endswith(".tmp"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _summary(out: Path) -> dict[str, str]:
    return {r["path"]: r["status"] for r in pq.read_table(out / "summary.parquet").to_pylist()}


# --- SIGINT / SIGTERM -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("jobs", "signum", "times", "to_group"),
    [
        (2, signal.SIGINT, 1, True),  # Ctrl-C in a terminal: the whole process group
        (2, signal.SIGTERM, 1, False),  # a cancelled CI job: the parent only
        (1, signal.SIGINT, 2, True),  # Ctrl-C pressed twice
        (2, signal.SIGTERM, 2, False),  # a CI runner's second SIGTERM
    ],
    ids=["sigint-j2", "sigterm-j2", "sigint-twice-j1", "sigterm-twice-j2"],
)
def test_real_signal_stops_the_batch_cleanly(
    tmp_path: Path,
    archive: Path,
    batches: list[Batch],
    jobs: int,
    signum: int,
    times: int,
    to_group: bool,
) -> None:
    batch = Batch(tmp_path, archive, jobs)
    batches.append(batch)
    out = batch.out
    batch.wait_for(batch.ready.is_file, "the held log to start")
    worker_pid = int(batch.ready.read_text())
    assert _temporaries(out)  # the held log's half-written temporary file
    finished = OTHERS if jobs > 1 else ()
    for rel in finished:  # the other worker replays the rest meanwhile
        batch.wait_for(lambda rel=rel: batch.reported(rel), f"{rel} to finish")
    for _ in range(times):
        (os.killpg if to_group else os.kill)(batch.proc.pid, signum)
    code, err = batch.finish()
    assert code == 130, err
    assert "interrupted" in err.lower(), err
    assert _temporaries(out) == []
    assert not (out / f"{HOLD}.parquet").exists()
    assert not _alive(worker_pid)
    assert _summary(out) == dict.fromkeys(finished, "ok")
    for rel in finished:
        assert pq.read_metadata(out / f"{rel}.parquet").num_rows > 0
    assert (out / "summary.csv").is_file()
    assert "interrupted" in (out / "index.html").read_text(encoding="utf-8").lower()


# --- a worker killed mid-log ------------------------------------------------------------


@pytest.mark.parametrize("jobs", [1, 2])
def test_worker_killed_mid_log_the_rest_go_on(
    tmp_path: Path, archive: Path, batches: list[Batch], jobs: int
) -> None:
    batch = Batch(tmp_path, archive, jobs)
    batches.append(batch)
    out = batch.out
    batch.wait_for(batch.ready.is_file, "the held log to start")
    worker_pid = int(batch.ready.read_text())
    assert _temporaries(out)
    os.kill(worker_pid, signal.SIGKILL)  # nothing in the worker can clean up after this
    code, err = batch.finish()
    assert code == 1, err  # a log failed; the batch itself finished
    summary = _summary(out)
    assert summary == {HOLD: "crash", **dict.fromkeys(OTHERS, "ok")}
    for rel in OTHERS:
        assert _committed(out, rel)
    assert _temporaries(out) == []  # removed by the pool for the dead worker
    assert not (out / f"{HOLD}.parquet").exists()
    assert "killed by signal 9" in err


# --- the pool's own clean-up, alone -----------------------------------------------------


def _raw_temporary(output: Path) -> Path:
    """A temporary file named as atomic writes name theirs, that no ``with`` block removes."""
    tmp = output.with_name(f".{output.name}.0123abcd.tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_bytes(b"half")
    return tmp


def test_pool_close_removes_in_flight_temporaries(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The held worker exits on SIGTERM without removing its file (it is not inside an
    # atomic_output block): only ProcessPool.close can remove it.
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    holding = ctx.Event()
    real = batch_worker._replay

    def replay(task: Any, path: Path, t0: float) -> Any:
        if task.rel == HOLD:
            _raw_temporary(Path(task.output))
            holding.set()
            while True:
                signal.pause()
        assert holding.wait(WAIT_S)
        return real(task, path, t0)

    monkeypatch.setattr(batch_worker, "_replay", replay)

    class StopAfterFirst:
        def start(self, total: int) -> None:
            self.total = total

        def advance(self, row: LogRow) -> None:
            raise KeyboardInterrupt

    out = tmp_path / "out"
    with pytest.raises(BatchInterrupted):
        run_batch(
            archive, out, BatchOptions(jobs=2, start_method="fork"), progress=StopAfterFirst()
        )
    assert _temporaries(out) == []
    assert multiprocessing.active_children() == []


def test_dead_worker_is_replaced_and_its_temporaries_removed_with_one_job(
    archive: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = batch_worker._replay

    def replay(task: Any, path: Path, t0: float) -> Any:
        if task.rel == HOLD:
            _raw_temporary(Path(task.output))
            os.kill(os.getpid(), signal.SIGKILL)
        return real(task, path, t0)

    monkeypatch.setattr(batch_worker, "_replay", replay)
    started: list[int] = []
    start = batch_runner.ProcessPool._start_worker

    def counting(self: Any) -> Any:
        started.append(1)
        return start(self)

    monkeypatch.setattr(batch_runner.ProcessPool, "_start_worker", counting)
    out = tmp_path / "out"
    result = run_batch(archive, out, BatchOptions(jobs=1, start_method="fork"))
    statuses = {r.path: r.status for r in result.rows}
    assert statuses == {HOLD: "crash", **dict.fromkeys(OTHERS, "ok")}
    assert len(started) == 2  # the first worker, and one in place of the dead one
    assert _temporaries(out) == []


def test_pool_starts_its_workers_with_forkserver_where_the_platform_has_it() -> None:
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    pool = batch_runner.ProcessPool(2)  # no worker is started before run()
    assert pool._ctx.get_start_method() == ("forkserver" if "forkserver" in methods else "spawn")
    assert batch_runner.ProcessPool(2, "spawn")._ctx.get_start_method() == "spawn"


def _fake_process_log(task: Any) -> Any:
    """A pool worker's log: ``hold`` waits for a signal, ``die`` is killed, others finish."""
    if task.rel == "hold":
        while True:
            signal.pause()
    if task.rel == "die":
        os.kill(os.getpid(), signal.SIGKILL)
    return batch_worker.LogOutcome(rel=task.rel, status="ok", result="ok")


def test_pool_stop_keeps_an_outcome_sent_before_it_whatever_the_other_workers_hold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Four workers, in this order: idle, still on its log, dead, finished and reported but
    # not yet received. A stop (close with terminate) must receive the finished one's
    # outcome past each of the other three, and stop only the two that held their log.
    monkeypatch.setattr(batch_runner, "process_log", _fake_process_log)  # forked workers

    def task(rel: str) -> batch_worker.LogTask:
        base = tmp_path / "out" / rel
        return batch_worker.LogTask(
            rel=rel, log_path=str(tmp_path / rel), output=f"{base}.parquet",
            sidecar=f"{base}.json", report_path=None, outdir=str(tmp_path / "out"),
            config=Config(), read_options=ReadOptions(), smooth=False, compare=(),
            report="none", force=False, key="k",
        )  # fmt: skip

    pool = batch_runner.ProcessPool(4, "fork")
    idle, busy, dead, done = (pool._start_worker() for _ in range(4))
    for worker, rel in ((busy, "hold"), (dead, "die"), (done, "done")):
        worker.task = task(rel)
        worker.conn.send(worker.task)
    assert done.conn.poll(WAIT_S)  # its outcome is in the pipe
    dead.proc.join(WAIT_S)
    assert dead.proc.exitcode == -signal.SIGKILL
    assert idle.task is None and busy.proc.is_alive()
    pool.close(terminate=True)
    assert [(o.rel, o.status) for o in pool.late_outcomes] == [("done", "ok")]
    assert pool.stopped == ["hold", "die"]
    assert pool.in_flight() == []
    assert not busy.proc.is_alive()


def test_pool_workers_never_print_log_records_themselves(tmp_path: Path) -> None:
    # A forked worker inherits the batch's handlers (the CLI's stderr one); it must send
    # its records back instead of printing them (the batch prints them with -v only).
    import logging

    logs = tmp_path / "logs"
    logs.mkdir()
    params = SimulationParams(duration_s=8.0, baro_rate_hz=10.0, gps_rate_hz=2.0)
    write_flight(logs / "short.csv", simulate_flight(params, seed=1).streams, "csv")
    printed = tmp_path / "printed.txt"
    handler = logging.FileHandler(printed, encoding="utf-8")
    root = logging.getLogger("zsb_replay")
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.WARNING)  # the batch itself prints no records (no -v)
    try:
        options = BatchOptions(jobs=1, start_method="fork", validate=(1, 20.0))
        result = run_batch(logs, tmp_path / "out", options)
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        handler.close()
    (row,) = result.rows
    assert any(w.startswith("--validate: ") for w in row.warnings)  # the worker warned
    assert printed.read_text(encoding="utf-8") == ""
