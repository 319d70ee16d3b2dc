"""Batch mode on Dask: a real LocalCluster (two worker processes on 127.0.0.1).

The same archive is run with the process pool and on the cluster; the summaries and every
Parquet output must be the same. Only loopback addresses are used.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from zsb_replay.batch import BatchOptions, BatchResult, run_batch
from zsb_replay.cli import main
from zsb_replay.errors import ConfigError
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight

#: Columns that differ between two runs of the same logs (times of the run itself).
RUN_COLUMNS = {"wall_s", "cpu_s", "run_wall_s", "processed_at"}


def _archive(root: Path) -> Path:
    params = SimulationParams(duration_s=60.0, baro_rate_hz=10.0, gps_rate_hz=2.0)
    for i, (rel, fmt) in enumerate(
        [("a.mcap", "mcap"), ("sub/b.bag", "ros1"), ("sub/c bag", "ros2"), ("d.csv", "csv")]
    ):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        write_flight(root / rel, simulate_flight(params, seed=10 + i).streams, fmt)
    (root / "broken.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    return root


def _summary(result: BatchResult) -> list[dict[str, Any]]:
    rows = pq.read_table(result.files["summary_parquet"]).to_pylist()
    return [{k: v for k, v in r.items() if k not in RUN_COLUMNS} for r in rows]


def test_local_cluster_matches_the_process_pool(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    arch = _archive(tmp_path / "arch")
    pool = run_batch(arch, tmp_path / "pool", BatchOptions(jobs=2))
    dask = run_batch(
        arch, tmp_path / "dask", BatchOptions(jobs=2, scheduler="local", scheduler_timeout_s=60)
    )
    assert [(r.path, r.status) for r in dask.rows] == [
        ("a.mcap", "ok"),
        ("broken.mcap", "error"),
        ("d.csv", "ok"),
        ("sub/b.bag", "ok"),
        ("sub/c bag", "ok"),
    ]
    assert dask.exit_code == pool.exit_code == 1
    assert _summary(dask) == _summary(pool)
    for row in pool.rows:
        if row.output is None:
            continue
        a = pq.read_table(tmp_path / "pool" / row.output)
        b = pq.read_table(tmp_path / "dask" / row.output)
        assert a.equals(b) and a.schema.metadata == b.schema.metadata
    # The skip logic is the same: a second run on the cluster skips everything.
    again = run_batch(arch, tmp_path / "dask", BatchOptions(jobs=2, scheduler="local"))
    assert {r.status for r in again.rows} == {"skipped"}
    assert again.exit_code == 1


def test_without_dask_the_option_fails_clearly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    arch = tmp_path / "arch"
    arch.mkdir()
    with pytest.raises(ConfigError, match=r"pip install 'zsb-replay\[dask\]'"):
        run_batch(arch, tmp_path / "out", BatchOptions(scheduler="local"))
    res = CliRunner().invoke(
        main, ["batch", str(arch), "-o", str(tmp_path / "out"), "--scheduler", "local"]
    )
    assert res.exit_code == 2
    assert "pip install 'zsb-replay[dask]'" in res.stderr
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler_is_a_usage_error(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    import socket

    # A loopback port nobody listens on: bind one, note it, close it.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    arch = _archive(tmp_path / "arch")
    options = BatchOptions(scheduler=f"tcp://127.0.0.1:{port}", scheduler_timeout_s=2)
    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler"):
        run_batch(arch, tmp_path / "out", options)
