"""Hostile-input campaign: seeded mutants of every sample format and real log.

Each case copies one log, damages it (a truncation, 1, 8 or 64 random bytes, a zeroed
4 KiB block, or appended garbage), replays it with ``zsb-replay LOG -o OUT.parquet`` in a
forked child (the modules are imported once, in this process; the child's stdout and
stderr go to a file) under a time limit, and classifies the outcome:

* ``ok``: exit 0, heights and time span like the clean run's;
* ``clean error``: exit 2, 3 or 4 with exactly one ``zsb-replay: error:`` line and no
  other foreign output;
* ``traceback``: a Python traceback or an "Exception ignored" report on stderr;
* ``internal``: exit 70 (a bug);
* ``hang``: the time limit was reached;
* ``signal``: the child died of a signal;
* ``noise``: a line on stdout or stderr that is not zsb-replay's own (third-party prints);
* ``absurd``: exit 0, but heights far outside the clean run's range or a stretched time
  span (see :func:`absurd_reason`).

Only the first two are acceptable. ``tests/test_fuzz.py`` runs a small seeded share of
the same cases; this script runs the full campaign and prints the outcome table (the one
in the README's "Bad input and exit codes" section).

Usage: ``python benchmarks/fuzz.py [--cases-per-log 200] [--seed 20261216] [--timeout-s 30]
[--only NAME] [--show-failures]``
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shutil
import signal
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("ZSB_REAL_LOGS", REPO.parent / "shared" / "real_logs"))

#: The options the balloon CSV needs (headerless; see the real logs' README).
BALLOON_ARGS = (
    *("--csv-column", "baro_pressure=3", "--csv-column", "gps_alt=6"),
    *("--csv-column", "lat=10", "--csv-column", "lon=11"),
    *("--csv-column", "date=14", "--csv-column", "time=15"),
    *("--csv-unit", "gps_alt=ft", "--csv-no-header"),
    *("--csv-time-format", "%m/%d/%Y %H:%M:%S.%f"),
)

#: (name, path relative to the repo or the real-log folder, file to damage inside a bag
#: directory or None). Real logs are used only where present.
SAMPLES: tuple[tuple[str, Path, str | None], ...] = (
    ("mcap", REPO / "sample_logs" / "flight.mcap", None),
    ("mcap-ros1", REPO / "sample_logs" / "flight_ros1.mcap", None),
    ("bag", REPO / "sample_logs" / "flight.bag", None),
    ("csv", REPO / "sample_logs" / "flight.csv", None),
    ("ros2-db3", REPO / "sample_logs" / "flight_ros2", "flight_ros2.db3"),
    ("ros2-mcap", REPO / "sample_logs" / "flight_ros2_mcap", "flight_ros2_mcap.mcap"),
    ("px4-events", REAL / "px4" / "sample_px4_events.ulg", None),
    ("px4-small", REAL / "px4" / "sample_log_small.ulg", None),
    ("ardupilot", REAL / "ardupilot" / "log171.bin", None),
    ("balloon-csv", REAL / "balloon_csv" / "normalwesths-2023-04-21_arduino_DATALOG.TXT", None),
    ("igc", REAL / "igc" / "skydrop-2019-04-15.igc", None),
)

MUTATIONS = ("truncate", "bytes1", "bytes8", "bytes64", "zero4k", "append")

ACCEPTABLE = ("ok", "clean error")
CLASSES = ("ok", "clean error", "traceback", "internal", "hang", "signal", "noise", "absurd")


@dataclasses.dataclass(frozen=True)
class Reference:
    """The clean run of a log: its time span (s) and height range (m)."""

    span_s: float
    h_min_m: float
    h_max_m: float


@dataclasses.dataclass
class Outcome:
    """One case's result."""

    log: str
    mutation: str
    seed: int
    kind: str
    exit_code: int | None
    detail: str


def extra_args(name: str) -> list[str]:
    """The options a sample needs beyond ``LOG -o OUT``."""
    return list(BALLOON_ARGS) if name.startswith("balloon") else []


def available_samples(only: str | None = None) -> list[tuple[str, Path, str | None]]:
    """The samples whose files exist (real logs may be absent)."""
    out = [s for s in SAMPLES if s[1].exists()]
    if only:
        out = [s for s in out if s[0] in only.split(",")]
    return out


def mutate(data: bytes, mutation: str, rng: np.random.Generator) -> bytes:
    """Damage a log's bytes (seeded).

    Args:
        data: The clean bytes.
        mutation: One of :data:`MUTATIONS`.
        rng: The generator that chooses offsets and values.

    Returns:
        The damaged bytes.
    """
    n = len(data)
    buf = bytearray(data)
    if mutation == "truncate":
        cut = int(rng.integers(1, n))
        return bytes(buf[:cut])
    if mutation.startswith("bytes"):
        k = int(mutation[5:])
        where = rng.integers(0, n, size=k)
        values = rng.integers(0, 256, size=k)
        for w, v in zip(where, values, strict=True):
            buf[int(w)] = int(v)
        return bytes(buf)
    if mutation == "zero4k":
        start = int(rng.integers(0, max(1, n - 4096)))
        buf[start : start + 4096] = bytes(min(4096, n - start))
        return bytes(buf)
    if mutation == "append":
        extra = rng.integers(0, 256, size=int(rng.integers(1, 65536)), dtype=np.uint8)
        return bytes(buf) + extra.tobytes()
    raise ValueError(mutation)


def _child(args: list[str], out_fd: int, timeout_s: float) -> None:  # pragma: no cover
    """In the forked child: run the CLI with stdout/stderr on ``out_fd``; never returns."""
    code = 99
    try:
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115
        import logging

        zsb_logger = logging.getLogger("zsb_replay")
        for handler in list(zsb_logger.handlers):  # bound to the parent's streams
            zsb_logger.removeHandler(handler)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        from zsb_replay.cli import main

        try:
            main(args=args, prog_name="zsb-replay", standalone_mode=True)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 98
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def run_cli(args: list[str], timeout_s: float = 30.0) -> tuple[str, int | None, str]:
    """Run ``zsb-replay ARGS`` in a forked child with a time limit.

    Returns:
        ``("exit", code, output)``, ``("hang", None, output)`` or ``("signal", signum,
        output)``; output is stdout and stderr together.
    """
    with tempfile.TemporaryFile() as fh:
        pid = os.fork()
        if pid == 0:  # pragma: no cover
            _child(args, fh.fileno(), timeout_s)
        _, status = os.waitpid(pid, 0)
        fh.seek(0)
        text = fh.read().decode("utf-8", "replace")
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        if sig == signal.SIGALRM:
            return "hang", None, text
        return "signal", sig, text
    return "exit", os.WEXITSTATUS(status), text


def reference(
    name: str, log: Path, work: Path, timeout_s: float = 60.0, extra: tuple[str, ...] = ()
) -> Reference:
    """Replay the clean log and measure its span and height range."""
    out = work / "clean.parquet"
    args = [str(log), "-o", str(out), "--force", *extra_args(name), *extra]
    how, code, text = run_cli(args, timeout_s)
    if how != "exit" or code != 0:
        raise RuntimeError(f"clean run of {log} failed ({how} {code}): {text[-2000:]}")
    return _measure(out)


def _measure(out: Path) -> Reference:
    import pyarrow.parquet as pq

    table = pq.read_table(out, columns=["t_s", "h_zsb_m"])
    t = table.column("t_s").to_numpy(zero_copy_only=False)
    h = table.column("h_zsb_m").to_numpy(zero_copy_only=False)
    h = h[np.isfinite(h)]
    span = float(t.max() - t.min()) if t.shape[0] else 0.0
    lo, hi = (float(h.min()), float(h.max())) if h.shape[0] else (0.0, 0.0)
    return Reference(span, lo, hi)


def absurd_reason(out: Path, ref: Reference) -> str:
    """Why an exit-0 output is absurd ("" when it is not).

    Absurd: a time span longer than the clean run's by more than 10 % plus 60 s, or a
    finite ZSB height outside the clean run's range widened by the larger of 100 m and half
    that range.
    """
    got = _measure(out)
    if got.span_s > 1.1 * ref.span_s + 60.0:
        return f"time span {got.span_s:.6g} s (clean {ref.span_s:.6g} s)"
    margin = max(100.0, 0.5 * (ref.h_max_m - ref.h_min_m))
    if got.h_min_m < ref.h_min_m - margin or got.h_max_m > ref.h_max_m + margin:
        return (
            f"heights {got.h_min_m:.6g}..{got.h_max_m:.6g} m (clean {ref.h_min_m:.6g}.."
            f"{ref.h_max_m:.6g} m)"
        )
    return ""


def classify(how: str, code: int | None, text: str, out: Path, ref: Reference) -> tuple[str, str]:
    """The outcome class of one run and a one-line detail."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if how == "hang":
        return "hang", "time limit"
    if how == "signal":
        return "signal", f"signal {code}"
    if "Traceback (most recent call last)" in text or "Exception ignored" in text:
        tail = next((ln for ln in reversed(lines) if ln and not ln.startswith(" ")), "")
        return "traceback", tail[:200]
    if code == 70:
        return "internal", next((ln for ln in lines if "internal error" in ln), "")[:200]
    foreign = [ln for ln in lines if not ln.startswith("zsb-replay: ")]
    if foreign:
        return "noise", foreign[0][:200]
    if code == 0:
        why = absurd_reason(out, ref)
        return ("absurd", why) if why else ("ok", "")
    errors = [ln for ln in lines if ln.startswith("zsb-replay: error:")]
    if code in (2, 3, 4) and len(errors) == 1:
        return "clean error", errors[0][:200]
    return "noise", f"exit {code}: {lines[-1][:200] if lines else '(no output)'}"


def cases(
    samples: list[tuple[str, Path, str | None]], per_log: int, seed: int
) -> Iterator[tuple[str, Path, str | None, str, int]]:
    """Every (name, path, inner file, mutation, case seed), mutations in turn."""
    for i_s, (name, path, inner) in enumerate(samples):
        for k in range(per_log):
            yield name, path, inner, MUTATIONS[k % len(MUTATIONS)], seed + 100_003 * i_s + k


def run_case(
    name: str,
    path: Path,
    inner: str | None,
    mutation: str,
    case_seed: int,
    ref: Reference,
    work: Path,
    timeout_s: float,
    extra: tuple[str, ...] = (),
) -> Outcome:
    """Damage one copy of a log, replay it and classify the result (``extra``: more
    options, the same as the reference's)."""
    rng = np.random.default_rng(case_seed)
    case_dir = work / f"case-{case_seed}"
    if case_dir.exists():
        shutil.rmtree(case_dir)
    case_dir.mkdir()
    if inner is None:
        target = case_dir / path.name
        target.write_bytes(mutate(path.read_bytes(), mutation, rng))
        log = target
    else:
        log = case_dir / path.name
        shutil.copytree(path, log)
        damaged = log / inner
        damaged.write_bytes(mutate((path / inner).read_bytes(), mutation, rng))
    out = case_dir / "out.parquet"
    how, code, text = run_cli([str(log), "-o", str(out), *extra_args(name), *extra], timeout_s)
    kind, detail = classify(how, code, text, out, ref)
    shutil.rmtree(case_dir, ignore_errors=True)
    return Outcome(name, mutation, case_seed, kind, code, detail)


def warm_up() -> None:
    """Import the readers and load the ZSB kernel here, once, so forked children share it."""
    import logging

    import zsb_replay.cli
    import zsb_replay.output.parquet  # noqa: F401
    import zsb_replay.pipeline as pipeline
    from zsb_replay.readers import _register_builtin

    _register_builtin()
    logging.getLogger("zsb_replay").setLevel(logging.ERROR)
    pipeline.replay(REPO / "sample_logs" / "flight.mcap")


def campaign(
    per_log: int, seed: int, timeout_s: float, only: str | None = None
) -> tuple[list[Outcome], dict[str, Reference]]:
    """Run the campaign; returns every outcome and the clean references."""
    samples = available_samples(only)
    warm_up()
    outcomes: list[Outcome] = []
    refs: dict[str, Reference] = {}
    with tempfile.TemporaryDirectory(prefix="zsb-fuzz-") as tmp:
        work = Path(tmp)
        for name, path, _ in samples:
            refs[name] = reference(name, path, work)
        for name, path, inner, mutation, case_seed in cases(samples, per_log, seed):
            outcomes.append(
                run_case(name, path, inner, mutation, case_seed, refs[name], work, timeout_s)
            )
    return outcomes, refs


def table(outcomes: list[Outcome]) -> str:
    """The outcome table (Markdown): one row per log, one column per class."""
    logs = list(dict.fromkeys(o.log for o in outcomes))
    counts = Counter((o.log, o.kind) for o in outcomes)
    head = "| log | cases | " + " | ".join(CLASSES) + " |"
    rule = "|---|---|" + "---|" * len(CLASSES)
    rows = [head, rule]
    for log in [*logs, "all"]:
        mine = [o for o in outcomes if log in ("all", o.log)]
        cells = [
            str(sum(c for (lg, k), c in counts.items() if k == cls and log in ("all", lg)))
            for cls in CLASSES
        ]
        rows.append(f"| {log} | {len(mine)} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main() -> int:
    """Run the campaign from the command line; exit 1 when an outcome is not acceptable."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases-per-log", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261216)
    parser.add_argument("--timeout-s", type=float, default=30.0)
    parser.add_argument("--only", default=None, help="comma-separated sample names")
    parser.add_argument("--show-failures", action="store_true")
    ns = parser.parse_args()
    start = time.perf_counter()
    outcomes, _ = campaign(ns.cases_per_log, ns.seed, ns.timeout_s, ns.only)
    wall = time.perf_counter() - start
    print(table(outcomes))
    bad = [o for o in outcomes if o.kind not in ACCEPTABLE]
    print(f"\n{len(outcomes)} cases in {wall:.0f} s; {len(bad)} not acceptable")
    if ns.show_failures:
        for o in bad:
            print(f"  {o.log} {o.mutation} seed {o.seed}: {o.kind} (exit {o.exit_code}) {o.detail}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
