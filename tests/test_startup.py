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


CSV_PANDAS = pytest.mark.xfail(
    strict=True,
    reason="the CSV reader converts with pyarrow's Python-scalar paths (pa.scalar, pc.fill_null "
    "with a Python value, Array.to_numpy), each of which makes pyarrow import pandas",
)


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2", pytest.param("csv", marks=CSV_PANDAS)])
def test_inspect_imports_no_heavy_module(fmt: str, logs: dict[str, Path], tmp_path: Path) -> None:
    loaded = loaded_by(["inspect", str(logs[fmt])], tmp_path)
    assert sorted(loaded & set(HEAVY)) == []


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
