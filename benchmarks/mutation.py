"""Mutation testing of the core modules with mutmut, one module at a time (not in CI: slow).

    python benchmarks/mutation.py                    # every module of MODULES
    python benchmarks/mutation.py align smoother     # some of them
    python benchmarks/mutation.py --list             # the modules and their test selection
    python benchmarks/mutation.py --survivors align  # also print each surviving mutant's diff

Each module runs in its own scratch copy of the repository (``/tmp/zsb-mutation/<module>``,
reused on the next run so finished mutants are not run again; ``--fresh`` starts over),
with a ``[tool.mutmut]`` section that mutates that module only and runs only the tests that
exercise it, with ``ZSB_REPLAY_KERNEL=numpy`` (the compiled kernels are not mutated: mutmut's
trampolines cannot enter numba code, and they are held to the numpy forms by their own tests).
It prints, per module: mutants, killed, survived, timeouts and other outcomes, and the score
killed / (killed + survived + timeouts) over the mutants that ran, then the survivors that
are not in EQUIVALENT (the list of mutants judged equivalent, each with its reason, is kept
in the README's "Mutation testing" section and in EQUIVALENT below).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRATCH = Path(os.environ.get("ZSB_MUTATION_DIR", "/tmp/zsb-mutation"))

#: module name -> (file to mutate, tests that exercise it)
MODULES: dict[str, tuple[str, list[str]]] = {
    "smoother": (
        "zsb_replay/filter/smoother.py",
        ["tests/test_filter_smoother_reference.py", "tests/test_filter_smoother.py"],
    ),
    "compensate": (
        "zsb_replay/filter/compensate.py",
        ["tests/test_filter_compensate.py", "tests/test_filter_kf2.py", "tests/test_filter_imm.py"],
    ),
    "zsb": ("zsb_replay/filter/zsb.py", ["tests/test_filter_zsb.py", "tests/test_filter_boundary.py"]),
    "moving": ("zsb_replay/filter/moving.py", ["tests/test_filter_moving.py"]),
    "kf2": ("zsb_replay/filter/kf2.py", ["tests/test_filter_kf2.py"]),
    "imm": ("zsb_replay/filter/imm.py", ["tests/test_filter_imm.py"]),
    "align": (
        "zsb_replay/align.py",
        ["tests/test_align.py", "tests/test_align_edges.py", "tests/test_segments.py"],
    ),
    "csv_reader": ("zsb_replay/readers/csv_reader.py", ["tests/test_csv_reader.py"]),
    "runner": (
        "zsb_replay/batch/runner.py",
        ["tests/test_batch_signals.py", "tests/test_batch.py"],
    ),
    "worker": ("zsb_replay/batch/worker.py", ["tests/test_batch.py"]),
    "parquet": (
        "zsb_replay/output/parquet.py",
        ["tests/test_parquet_row_groups.py", "tests/test_pipeline.py"],
    ),
}

#: Mutants judged equivalent (no test can tell them apart from the original), by name as
#: mutmut prints it, with the reason. Kept in step with the README.
EQUIVALENT: dict[str, str] = {}

EXIT_STATUS = {
    0: "survived",
    1: "killed",
    3: "killed",
    -24: "timeout",
    24: "timeout",
    152: "timeout",
    255: "timeout",
    -11: "segfault",
    -9: "killed",
    33: "no_tests",
    34: "skipped",
    35: "suspicious",
    36: "timeout",
    37: "caught_by_type_check",
    None: "not_checked",
}


def _prepare(name: str, fresh: bool) -> Path:
    target, tests = MODULES[name]
    work = SCRATCH / name
    if fresh and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    for sub in ("zsb_replay", "tests", "sample_logs"):
        dst = work / sub
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(
            ROOT / sub, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
        )
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    text = re.sub(r"\n\[tool\.mutmut\].*?(?=\n\[|\Z)", "\n", text, flags=re.S)
    section = (
        "\n[tool.mutmut]\n"
        'source_paths = ["zsb_replay"]\n'
        f"only_mutate = [{json.dumps(target)}]\n"
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
        'pytest_add_cli_args = ["-x", "-q", "-p", "no:cacheprovider"]\n'
    )
    (work / "pyproject.toml").write_text(text + section, encoding="utf-8")
    # On PYTHONPATH before the interpreter starts: a folder missing then is skipped for good
    # (and the editable install's unmutated code would be tested instead).
    (work / "mutants").mkdir(exist_ok=True)
    return work


def _counts(work: Path) -> dict[str, int]:
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=work,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    counts: dict[str, int] = {}
    for line in out.splitlines():
        if ":" in line:
            status = line.rsplit(":", 1)[1].strip()
            counts[status] = counts.get(status, 0) + 1
    return counts


def _survivors(work: Path) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results"],
        cwd=work,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    return [
        line.rsplit(":", 1)[0].strip()
        for line in out.splitlines()
        if line.strip().endswith((": survived", ": timeout"))
    ]


def run_module(name: str, *, fresh: bool, show: bool, max_children: int) -> dict[str, int]:
    work = _prepare(name, fresh)
    env = dict(os.environ, ZSB_REPLAY_KERNEL="numpy", PYTHONPATH=str(work / "mutants"))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children)],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n")
    counts = _counts(work)
    killed = counts.get("killed", 0) + counts.get("caught by type check", 0)
    survived = counts.get("survived", 0)
    timeouts = counts.get("timeout", 0)
    survivors = _survivors(work)
    equivalent = [s for s in survivors if s in EQUIVALENT]
    live = [s for s in survivors if s not in EQUIVALENT]
    ran = killed + survived + timeouts
    judged = ran - len(equivalent)
    score = 100.0 * (killed + timeouts) / judged if judged else float("nan")
    print(
        f"{name:<11} {sum(counts.values()):>5} mutants  killed {killed:>4}  survived {survived:>4}"
        f"  timeout {timeouts:>3}  other {sum(counts.values()) - ran:>3}  equivalent "
        f"{len(equivalent):>3}  score {score:5.1f} %  ({wall_s / 60:.1f} min)"
    )
    for s in live:
        print(f"    survived: {s}")
        if show:
            diff = subprocess.run(
                [sys.executable, "-m", "mutmut", "show", s],
                cwd=work,
                capture_output=True,
                text=True,
                check=False,
            ).stdout
            print("\n".join("      " + ln for ln in diff.splitlines()[1:]))
    return counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"any of {', '.join(MODULES)}")
    parser.add_argument("--list", action="store_true", help="print the modules and tests")
    parser.add_argument("--fresh", action="store_true", help="discard earlier results")
    parser.add_argument("--survivors", action="store_true", help="print survivors' diffs")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutants")
    args = parser.parse_args()
    if args.list:
        for name, (target, tests) in MODULES.items():
            print(f"{name:<11} {target}  <-  {' '.join(tests)}")
        return 0
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown module(s) {unknown}; use --list")
    for name in args.modules or list(MODULES):
        run_module(name, fresh=args.fresh, show=args.survivors, max_children=args.max_children)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
