"""Batch benchmark: 40 one-hour logs with ``--jobs 1`` and ``--jobs 2``, and the speed-up.

Writes (once, into a cache folder) 40 simulated one-hour flights (50 Hz baro, 10 Hz GPS,
different seeds) as ROS 2 MCAP files, then times ``zsb-replay batch ARCHIVE -o OUT
--force`` as a separate process (start-up, discovery, pool, every replay, summaries)
with one and with two worker processes, and a third, incremental run over the unchanged
archive (every log skipped after its hash is checked). Prints the wall times and the
speed-up; the target on two cores is 1.7x, and the exit code is 1 when it is missed.

Usage: ``python benchmarks/bench_batch.py [--logs 40] [--duration-s 3600] [--cache DIR]
[--repeat 1] [--target 1.7]``
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _write_one(args: tuple[Path, int, float]) -> None:
    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.writers import write_flight

    path, seed, duration_s = args
    params = SimulationParams(duration_s=duration_s, baro_rate_hz=50.0, gps_rate_hz=10.0)
    write_flight(path, simulate_flight(params, seed=seed).streams, "mcap", force=True)


def make_archive(cache: Path, n_logs: int, duration_s: float) -> Path:
    """Write (once) the archive of ``n_logs`` flights; return its folder."""
    archive = cache / f"archive_{n_logs}x{int(duration_s)}s"
    stamp = archive / ".complete.json"
    want = {"logs": n_logs, "duration_s": duration_s, "baro_hz": 50.0, "gps_hz": 10.0}
    if stamp.is_file() and json.loads(stamp.read_text()) == want:
        return archive
    shutil.rmtree(archive, ignore_errors=True)
    archive.mkdir(parents=True)
    jobs = [
        (archive / f"day{i // 10:02d}" / f"flight_{i:03d}.mcap", i, duration_s)
        for i in range(n_logs)
    ]
    for path, _, _ in jobs:
        path.parent.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(os.cpu_count() or 1) as pool:
        pool.map(_write_one, jobs)
    print(f"wrote {n_logs} logs into {archive} in {time.perf_counter() - t:.1f} s")
    stamp.write_text(json.dumps(want))
    return archive


def busy_core_s() -> float | None:
    """Core-seconds the whole machine has been busy since boot (Linux /proc/stat)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return None
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def background_cores(seconds: float = 5.0) -> float | None:
    """Cores the machine keeps busy without us (other users' jobs), sampled for a while."""
    start = busy_core_s()
    time.sleep(seconds)
    end = busy_core_s()
    return None if start is None or end is None else (end - start) / seconds


def time_batch(archive: Path, outdir: Path, jobs: int, *, force: bool) -> float:
    """Wall time (s) of one ``zsb-replay batch`` process (and how busy the machine was)."""
    cmd = [
        sys.executable,
        "-m",
        "zsb_replay",
        "-q",
        "batch",
        str(archive),
        "-o",
        str(outdir),
        "--jobs",
        str(jobs),
    ]
    if force:
        cmd.append("--force")
    busy0, t = busy_core_s(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall, busy1 = time.perf_counter() - t, busy_core_s()
    if busy0 is not None and busy1 is not None:
        print(
            f"  (--jobs {jobs}: the machine was busy {(busy1 - busy0) / wall:.2f} cores on "
            f"average during the run, ours and everyone else's)"
        )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.splitlines()[-40:])
        sys.exit(f"batch failed (exit code {proc.returncode}); its last lines:\n{tail}")
    import pyarrow.parquet as pq

    summary = pq.read_table(outdir / "summary.parquet", columns=["cpu_s", "wall_s"]).to_pydict()
    cpu, per_log = sum(summary["cpu_s"]), sum(summary["wall_s"])
    print(
        f"  (--jobs {jobs}: the workers used {cpu:.1f} s of CPU in {per_log:.1f} s of "
        f"per-log wall time: they ran {cpu / per_log:.0%} of the time they were busy)"
    )
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=40)
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument(
        "--cache",
        type=Path,
        default=Path(
            os.environ.get("ZSB_BENCH_CACHE", Path.home() / ".cache" / "zsb-replay-bench")
        ),
    )
    ap.add_argument("--repeat", type=int, default=1, help="runs per setting; the best counts")
    ap.add_argument("--target", type=float, default=1.7)
    args = ap.parse_args()

    archive = make_archive(args.cache, args.logs, args.duration_s)
    size_mb = sum(p.stat().st_size for p in archive.rglob("*.mcap")) / 1e6
    print(
        f"archive: {args.logs} x {args.duration_s:g} s flights (50 Hz baro, 10 Hz GPS), "
        f"{size_mb:.0f} MB of MCAP; {os.cpu_count()} cores"
    )
    bg = background_cores()
    if bg is not None:
        print(
            f"background load before the runs: {bg:.2f} cores busy (other processes); "
            "the speed-up is only meaningful on an otherwise idle machine"
        )
    walls: dict[int, float] = {}
    with tempfile.TemporaryDirectory(prefix="zsb-bench-batch-") as tmp:
        out = Path(tmp) / "out"
        # Interleaved (1, 2, 1, 2, ...) so that a change of the background load hits both.
        for _ in range(args.repeat):
            for jobs in (1, 2):
                wall = time_batch(archive, out, jobs, force=True)
                walls[jobs] = min(walls.get(jobs, wall), wall)
                print(f"--jobs {jobs}: {wall:7.1f} s wall ({wall / args.logs:.2f} s per log)")
        skip = time_batch(archive, out, 2, force=False)
        print(f"rerun, nothing changed (--jobs 2, every log skipped after hashing): {skip:.1f} s")
    print(f"best: --jobs 1 {walls[1]:.1f} s, --jobs 2 {walls[2]:.1f} s")
    speedup = walls[1] / walls[2]
    verdict = "ok" if speedup >= args.target else "MISSED"
    print(
        f"speed-up --jobs 2 over --jobs 1: {speedup:.2f}x (target >= {args.target:g}x): {verdict}"
    )
    return 0 if speedup >= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
