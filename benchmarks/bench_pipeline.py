"""End-to-end benchmark: zsb-replay against the libraries' own read of the same log.

Writes a one-hour flight (50 Hz FluidPressure, 10 Hz NavSatFix, no truth channel) as a
ROS 2 bag with MCAP storage using rosbags' writer (plus the same flight as a ROS 1 bag and a
ROS 2 sqlite3 bag, and as CSV), then times, in one run:

* rosbags alone: ``AnyReader`` + ``deserialize_cdr`` of every message (the reference);
* mcap + mcap-ros2-support: ``iter_decoded_messages`` of the same .mcap file;
* mcap ``iter_messages`` without decoding (log-time order and unordered);
* ``zsb-replay LOG -o OUT.parquet`` end to end, as a separate process (wall time of the
  whole process, start-up included), on the .mcap file and on each bag form;
* the CSV reader alone.

Every figure is printed with its ratio to the reference and, where the performance issue
sets one, its target; the exit code is 1 when a target is missed.

Usage: ``python benchmarks/bench_pipeline.py [--duration-s 3600] [--cache DIR] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def best_of(repeat: int, func: Callable[[], object]) -> float:
    """Best wall time (s) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return min(times)


def make_logs(cache: Path, duration_s: float) -> dict[str, Path]:
    """Write (once) the flight in every form the benchmark needs."""
    import dataclasses

    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.writers import write_flight

    tag = f"flight_{int(duration_s)}s"
    paths = {
        "ros2-mcap": cache / f"{tag}_ros2_mcap",
        "ros1": cache / f"{tag}.bag",
        "ros2": cache / f"{tag}_ros2_sqlite",
        "csv": cache / f"{tag}.csv",
    }
    if all(p.exists() for p in paths.values()):
        return paths
    cache.mkdir(parents=True, exist_ok=True)
    params = SimulationParams(duration_s=duration_s, baro_rate_hz=50.0, gps_rate_hz=10.0)
    streams = simulate_flight(params, seed=42).streams
    # The benchmark flight carries only the two sensors (no truth channel).
    streams = dataclasses.replace(
        streams, truth_t_ns=None, h_true_m=None, a_true=None, b_true_m=None, truth_log_t_ns=None
    )
    for fmt, path in paths.items():
        if not path.exists():
            t = time.perf_counter()
            write_flight(path, streams, fmt)
            print(f"  wrote {path.name} ({fmt}) in {time.perf_counter() - t:.1f} s")
    return paths


def mcap_file(bag_dir: Path) -> Path:
    """The .mcap file inside a ROS 2 bag directory."""
    return next(bag_dir.glob("*.mcap"))


def size_mb(path: Path) -> float:
    """Size of a file or directory (MB)."""
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6
    return path.stat().st_size / 1e6


def rosbags_read(path: Path) -> int:
    """rosbags AnyReader + full deserialisation of every message."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if path.is_dir() else Stores.ROS1_NOETIC)
    n = 0
    with AnyReader([path], default_typestore=store) as reader:
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n


def rosbags_raw(path: Path) -> int:
    """rosbags AnyReader, raw bytes only."""
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([path]) as reader:
        for _ in reader.messages():
            n += 1
    return n


def mcap_decoded(path: Path) -> int:
    """mcap + mcap-ros2-support, decoded messages."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    n = 0
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _ in reader.iter_decoded_messages():
            n += 1
    return n


def mcap_raw(path: Path, ordered: bool) -> int:
    """mcap iter_messages without decoding."""
    from mcap.reader import make_reader

    n = 0
    with path.open("rb") as fh:
        for _ in make_reader(fh).iter_messages(log_time_order=ordered):
            n += 1
    return n


def zsb_replay_process(log: Path, repeat: int, extra: tuple[str, ...] = ()) -> float:
    """Best wall time (s) of the whole ``zsb-replay LOG -o OUT`` process."""
    exe = shutil.which("zsb-replay")
    cmd = [exe] if exe else [sys.executable, "-m", "zsb_replay"]
    out_dir = Path(tempfile.mkdtemp(prefix="zsb-bench-"))
    times = []
    try:
        for i in range(repeat):
            out = out_dir / f"out{i}.parquet"
            t = time.perf_counter()
            subprocess.run([*cmd, "-q", str(log), "-o", str(out), *extra], check=True)
            times.append(time.perf_counter() - t)
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    return min(times)


def csv_rows_per_s(path: Path, repeat: int) -> tuple[float, int]:
    """Rows per second of the CSV reader alone."""
    from zsb_replay.readers import read_log

    log = read_log(path)
    rows = sum(1 for _ in path.open("rb")) - 1
    del log
    t = best_of(repeat, lambda: read_log(path))
    return rows / t, rows


def main() -> int:
    """Run the benchmark; exit 1 when a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "zsb-bench")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    print(
        f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, numpy {np.__version__}"
    )
    print(f"flight: {args.duration_s:g} s at 50 Hz baro / 10 Hz GPS (cache {args.cache})")
    logs = make_logs(args.cache, args.duration_s)
    mcap = mcap_file(logs["ros2-mcap"])
    n = mcap_raw(mcap, ordered=False)
    print(f"ROS 2 MCAP by rosbags' writer: {size_mb(logs['ros2-mcap']):.1f} MB, {n} messages")

    rows: list[tuple[str, float, float, float | None]] = []  # label, seconds, reference, target
    ref = best_of(args.repeat, lambda: rosbags_read(logs["ros2-mcap"]))
    rows.append(("rosbags AnyReader + deserialize_cdr (reference)", ref, ref, None))
    rows.append(
        (
            "rosbags raw bytes, no decode",
            best_of(args.repeat, lambda: rosbags_raw(logs["ros2-mcap"])),
            ref,
            None,
        )
    )
    rows.append(
        (
            "mcap + mcap-ros2-support iter_decoded_messages",
            best_of(args.repeat, lambda: mcap_decoded(mcap)),
            ref,
            None,
        )
    )
    rows.append(
        (
            "mcap iter_messages, log-time order",
            best_of(args.repeat, lambda: mcap_raw(mcap, True)),
            ref,
            None,
        )
    )
    rows.append(
        (
            "mcap iter_messages, unordered",
            best_of(args.repeat, lambda: mcap_raw(mcap, False)),
            ref,
            None,
        )
    )
    rows.append(
        ("zsb-replay end to end, .mcap file", zsb_replay_process(mcap, args.repeat), ref, 0.5)
    )
    rows.append(
        (
            "zsb-replay end to end, ROS 2 bag dir (mcap)",
            zsb_replay_process(logs["ros2-mcap"], args.repeat),
            ref,
            0.5,
        )
    )
    for fmt, label in (("ros1", "ROS 1 bag"), ("ros2", "ROS 2 bag (sqlite3)")):
        ref_fmt = best_of(args.repeat, lambda p=logs[fmt]: rosbags_read(p))
        rows.append((f"rosbags read + deserialise, {label} (reference)", ref_fmt, ref_fmt, None))
        rows.append(
            (
                f"zsb-replay end to end, {label}",
                zsb_replay_process(logs[fmt], args.repeat),
                ref_fmt,
                0.8,
            )
        )

    missed = 0
    print()
    print(f"{'stage':<58} {'seconds':>8} {'ratio':>7} {'target':>8}")
    for label, seconds, reference, target in rows:
        ratio = seconds / reference
        verdict = ""
        if target is not None:
            ok = ratio <= target
            missed += not ok
            verdict = f"<= {target:.1f}x {'met' if ok else 'MISSED'}"
        print(f"{label:<58} {seconds:8.3f} {ratio:6.2f}x {verdict}")

    rate, nrows = csv_rows_per_s(logs["csv"], args.repeat)
    ok = rate >= 5e6
    missed += not ok
    print(
        f"{'CSV reader alone (' + str(nrows) + ' rows)':<58} {rate / 1e6:7.2f} M rows/s   target >= 5 M rows/s {'met' if ok else 'MISSED'}"
    )
    print()
    print("all targets met" if not missed else f"{missed} target(s) missed")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
