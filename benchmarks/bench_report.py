"""Benchmark: the HTML report of a one-hour and a ten-hour 50 Hz flight, against its targets.

    python benchmarks/bench_report.py [--repeat N] [--cache DIR] [--skip-long]

A one-hour flight (180,000 baro samples at 50 Hz, 36,000 fixes at 10 Hz, simulated with
seed 42, with truth) is replayed once with ``--smooth --compare kf2,imm`` into a Parquet file
(cached in ``/tmp/zsb-bench``, or ``--cache DIR``); the ten-hour file is that output repeated
ten times end to end (1.8 M rows, times shifted), written as zsb-replay writes its outputs
(zstd, row groups of ``ROW_GROUP_ROWS``). Each figure is the best of N builds of
``build_report(parquet, report.html)`` in this process (reading the Parquet, the summary,
the verdict and tables, the Bokeh figures and writing the file), after one warm-up build
that pays for the imports. Prints each with its target, ``met`` or ``MISSED``; exits 1 when
one is missed. Targets: one hour <= 2 s, ten hours <= 6 s. Last, the long outputs: the
one-hour file repeated 20 times (3.6 M rows, as many as a 100-hour flight at 10 Hz) is
reported by the installed ``zsb-replay report`` in its own process, started from the pipeline
benchmark's small launcher (so its peak RSS is its own), and so is the pipeline benchmark's
100-hour flight (10 Hz / 1 Hz; its MCAP written and replayed once into the cache: minutes),
whose peak RSS has the target: under 500 MB. ``--skip-long`` leaves both out.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

CACHE = Path("/tmp/zsb-bench")
TARGETS_S = {"1 h": 2.0, "10 h": 6.0}
#: The one-hour output tiled this many times is the long output (3.6 M rows).
LONG_TIMES = 20
LONG_PEAK_MB = 500.0


def one_hour_parquet(cache: Path) -> Path:
    """The one-hour flight's replay (written once, then cached)."""
    from zsb_replay.pipeline import run
    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.writers import write_flight

    out = cache / "report_1h.parquet"
    if out.exists():
        return out
    cache.mkdir(parents=True, exist_ok=True)
    log = cache / "report_1h.mcap"
    if not log.exists():
        params = SimulationParams(duration_s=3600.0, baro_rate_hz=50.0, gps_rate_hz=10.0)
        write_flight(log, simulate_flight(params, seed=42).streams, "mcap")
    run(log, out, smooth=True, compare=("kf2", "imm"))
    return out


def tiled_parquet(src: Path, times: int) -> Path:
    """``src`` repeated ``times`` times end to end (times shifted), cached."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = src.parent / f"report_{times}h.parquet"
    if out.exists():
        return out
    table = pq.read_table(src)
    t_s = np.asarray(table.column("t_s").to_numpy(), dtype=np.float64)
    span = float(t_s[-1] - t_s[0]) + float(np.median(np.diff(t_s)))
    stamps = table.column("timestamp").cast(pa.int64()).to_numpy()
    from zsb_replay.output.parquet import ROW_GROUP_ROWS

    # One copy at a time (a 20-fold tiling held whole would take gigabytes).
    with pq.ParquetWriter(out, table.schema, compression="zstd") as writer:
        for k in range(times):
            part = table.set_column(
                table.column_names.index("t_s"), "t_s", pa.array(t_s + k * span)
            )
            shifted = pa.array(stamps + int(k * span * 1e9)).cast(
                table.schema.field("timestamp").type
            )
            part = part.set_column(part.column_names.index("timestamp"), "timestamp", shifted)
            writer.write_table(part, row_group_size=ROW_GROUP_ROWS)
    return out


def best_build(parquet: Path, repeat: int) -> float:
    """Best wall time (s) of building the HTML report of ``parquet``."""
    from zsb_replay.report import build_report

    html = parquet.parent / f"{parquet.stem}.html"
    times, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        build_report(parquet, html, force=True)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    size_mb = html.stat().st_size / 1e6
    print(
        f"  {parquet.name}: wall {', '.join(f'{x:.2f}' for x in times)} s, CPU "
        f"{', '.join(f'{x:.2f}' for x in cpu)} s (a loaded machine shows in the wall time "
        f"only); {size_mb:.1f} MB"
    )
    return min(times)


def hundred_hour_parquet(cache: Path) -> Path:
    """The pipeline benchmark's 100-hour flight (its MCAP cached there), replayed once."""
    import subprocess

    from bench_pipeline import mcap_file, write_forms, zsb_command

    out = cache / "report_100h_10hz_1hz.parquet"
    if out.exists():
        return out
    bag = cache / "flight_360000s_10hz_1hz_ros2_mcap"
    write_forms(cache, 360_000.0, {"ros2-mcap": bag}, 10.0, 1.0)
    subprocess.run([*zsb_command(), "-q", str(mcap_file(bag)), "-o", str(out)], check=True)
    return out


def report_process(parquet: Path) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of ``zsb-replay report`` alone, from the launcher."""
    from bench_pipeline import timed_child, zsb_command

    html = parquet.parent / f"{parquet.stem}.html"
    return timed_child([*zsb_command(), "-q", "report", str(parquet), "-o", str(html), "--force"])


def main() -> int:
    """Run the benchmark; 1 when a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cache", type=Path, default=CACHE, help="where the flights are kept")
    parser.add_argument(
        "--skip-long", action="store_true", help="leave out the long outputs (minutes, once)"
    )
    args = parser.parse_args()
    one = one_hour_parquet(args.cache)
    ten = tiled_parquet(one, 10)
    from zsb_replay.report import build_report

    build_report(one, args.cache / "warmup.html", force=True)  # imports (bokeh, matplotlib)
    missed = 0
    for label, parquet in (("1 h", one), ("10 h", ten)):
        best = best_build(parquet, args.repeat)
        ok = best <= TARGETS_S[label]
        missed += not ok
        verdict = "met" if ok else "MISSED"
        print(
            f"HTML report, {label} at 50 Hz: {best:.2f} s (target <= {TARGETS_S[label]:g} s) {verdict}"
        )
    if args.skip_long:
        return 1 if missed else 0
    # The long outputs, each reported by its own process: the pipeline benchmark's 100-hour
    # flight (10 Hz baro, 1 Hz GPS: 3.6 M rows, 0.36 M fixes, the default columns), against
    # the target, and the one-hour file repeated 20 times (3.6 M rows, 0.72 M fixes, the
    # smoother's and both comparators' columns too: the report holds every fix's row).
    for label, parquet, target in (
        ("100 h, 10 Hz / 1 Hz", hundred_hour_parquet(args.cache), LONG_PEAK_MB),
        ("1 h x 20, 50 Hz / 10 Hz, every column", tiled_parquet(one, LONG_TIMES), None),
    ):
        rows = pq.ParquetFile(parquet).metadata.num_rows
        wall, peak = report_process(parquet)
        text = f"HTML report, {label} ({rows / 1e6:.1f} M rows), its own process: {wall:.1f} s"
        if target is None:
            print(f"{text}, peak RSS {peak:.0f} MB")
            continue
        ok = peak < target
        missed += not ok
        verdict = "met" if ok else "MISSED"
        print(f"{text}, peak RSS {peak:.0f} MB (target < {target:g} MB) {verdict}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
