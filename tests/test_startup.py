"""Start-up cost of the command line: which heavy modules each command imports.

``zsb-replay --help`` and ``zsb-replay inspect`` must not import pandas, matplotlib or the
compiler (numba); a replay must not import pandas or matplotlib. Each check runs the real
command in a fresh interpreter and looks at ``sys.modules`` when it is done (no timing
here: the benchmark measures time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import make_streams

from zsb_replay.writers import write_flight

HEAVY = ("pandas", "matplotlib", "numba")

PROBE = """
import json, sys
sys.argv = ["zsb-replay", *json.loads(sys.argv[1])]
from zsb_replay.cli import main
code = 0
try:
    main(prog_name="zsb-replay")
except SystemExit as exc:
    code = exc.code or 0
with open({out!r}, "w") as fh:
    json.dump({{"code": code, "modules": sorted({{m.split(".")[0] for m in sys.modules}})}}, fh)
"""


def loaded_by(args: list[str], tmp_path: Path, env: dict[str, str] | None = None) -> set[str]:
    """Top-level modules imported by ``zsb-replay ARGS`` in a fresh interpreter."""
    out = tmp_path / "modules.json"
    res = subprocess.run(
        [sys.executable, "-c", PROBE.format(out=str(out)), json.dumps(args)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env={**os.environ, **(env or {})},
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert doc["code"] == 0, res.stderr
    modules = set(doc["modules"])
    assert "zsb_replay" in modules and "click" in modules  # the probe really ran the CLI
    return modules


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("startup")
    streams = make_streams(300, 60, seed=5)
    paths = {
        "mcap": folder / "flight.mcap",
        "ros1": folder / "flight.bag",
        "ros2": folder / "flight_ros2",
        "csv": folder / "flight.csv",
    }
    for fmt, path in paths.items():
        write_flight(path, streams, fmt)
    return paths


def test_help_imports_no_heavy_module(tmp_path: Path) -> None:
    loaded = loaded_by(["--help"], tmp_path)
    assert sorted(loaded & set(HEAVY)) == []
    # Nor the readers' or the output's libraries: --help is click and the standard library.
    assert sorted(loaded & {"pyarrow", "mcap", "rosbags", "numpy"}) == []


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2", "csv"])
def test_inspect_imports_no_heavy_module(fmt: str, logs: dict[str, Path], tmp_path: Path) -> None:
    loaded = loaded_by(["inspect", str(logs[fmt])], tmp_path)
    assert sorted(loaded & set(HEAVY)) == []


RUN_PROBE = """
import json, sys
from zsb_replay.pipeline import run
from zsb_replay.readers.base import CsvOptions, ReadOptions
log, out, fmt, report = sys.argv[1:5]
options = ReadOptions(csv=CsvOptions(time_format=fmt or None))
result = run(log, out, read_options=options)
with open(report, "w") as fh:
    json.dump(
        {
            "t_ns": result.flight.t_ns.tolist(),
            "fixes": result.flight.n_fixes,
            "modules": sorted({m.split(".")[0] for m in sys.modules}),
        },
        fh,
    )
"""


def _run_in_subprocess(log: Path, out: Path, time_format: str = "") -> dict[str, Any]:
    """``zsb_replay.pipeline.run`` on a log in a fresh interpreter: times, fixes, modules."""
    report = out.with_suffix(".json")
    res = subprocess.run(
        [sys.executable, "-c", RUN_PROBE, str(log), str(out), time_format, str(report)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    doc: dict[str, Any] = json.loads(report.read_text())
    return doc


def test_csv_replay_imports_no_pandas(logs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "csv.parquet"
    from zsb_replay.pipeline import replay

    doc = _run_in_subprocess(logs["csv"], out)
    same = replay(logs["csv"])  # in this process, whatever it has imported
    assert doc["t_ns"] == same.flight.t_ns.tolist()
    assert doc["fixes"] == same.flight.n_fixes > 0
    assert out.stat().st_size > 0
    assert "pyarrow" in doc["modules"]  # the reader and the output really used pyarrow
    assert sorted(set(doc["modules"]) & {"pandas", "matplotlib"}) == []


@pytest.mark.parametrize(
    ("stamps", "time_format"),
    [
        # ISO 8601, naive and with a zone, mixed, and a row without a time stamp.
        (["2023-04-28T13:20:10.5Z", "2023-04-28 13:20:11.25", "", "2023-04-28T15:20:12+02:00"], ""),
        # A strptime format ending in a fraction (the balloon loggers' layout).
        (
            ["04/28/2023 13:20:10.5", "04/28/2023 13:20:11.25", "", "04/28/2023 13:20:12.0"],
            "%m/%d/%Y %H:%M:%S.%f",
        ),
    ],
)
def test_csv_replay_of_text_times_imports_no_pandas(
    stamps: list[str], time_format: str, tmp_path: Path
) -> None:
    rows = ["time,baro_alt_m,gps_alt_m"]
    rows += [f"{s},{100 + i},{100.5 + i}" for i, s in enumerate(stamps)]
    log = tmp_path / "text_times.csv"
    log.write_text("\n".join(rows) + "\n")
    doc = _run_in_subprocess(log, tmp_path / "out.parquet", time_format)
    base = 1_682_688_010_000_000_000  # 2023-04-28T13:20:10Z; naive times are UTC
    # The row without a time stamp is dropped.
    assert doc["t_ns"] == [base + 500_000_000, base + 1_250_000_000, base + 2_000_000_000]
    assert sorted(set(doc["modules"]) & {"pandas", "matplotlib"}) == []


def test_replay_imports_neither_pandas_nor_matplotlib(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    import pyarrow.parquet as pq

    out = tmp_path / "out.parquet"
    loaded = loaded_by(["-q", str(logs["mcap"]), "-o", str(out)], tmp_path)
    assert out.stat().st_size > 0
    assert sorted(loaded & {"pandas", "matplotlib"}) == []
    meta = pq.read_schema(out).metadata[b"zsb_replay"]
    assert json.loads(meta)["kernel"] == "compiled"  # default ZSB_REPLAY_KERNEL=auto
    numpy_only = loaded_by(
        ["-q", str(logs["mcap"]), "-o", str(out), "--force"],
        tmp_path,
        env={"ZSB_REPLAY_KERNEL": "numpy"},
    )
    assert "numba" not in numpy_only


def test_console_entry_fast_exit_keeps_output_and_exit_codes(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    """``python -m zsb_replay`` (the console entry) ends a replay with os._exit: the output
    and the messages must still all be there, and errors keep their exit codes."""
    import pyarrow.parquet as pq

    out = tmp_path / "out.parquet"
    res = subprocess.run(
        [sys.executable, "-m", "zsb_replay", str(logs["csv"]), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert f"zsb-replay: wrote {out}" in res.stderr
    assert pq.read_table(out).num_rows == 300
    missing = subprocess.run(
        [
            sys.executable,
            "-m",
            "zsb_replay",
            str(tmp_path / "nope.mcap"),
            "-o",
            str(out),
            "--force",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert missing.returncode == 3
    assert "no such file or directory" in missing.stderr
    exists = subprocess.run(
        [sys.executable, "-m", "zsb_replay", str(logs["csv"]), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert exists.returncode == 4  # the output exists and --force was not given
    helped = subprocess.run(
        [sys.executable, "-m", "zsb_replay", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert helped.returncode == 0
    assert "LOG -o OUT.parquet" in helped.stdout
