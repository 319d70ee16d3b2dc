"""Benchmark of tuning and validation against the replay of a one-hour flight (issue 10).

Writes (once, to a temporary folder or ``--cache``) a simulated one-hour flight at the
simulator's default rates (20 Hz baro, 5 Hz GPS: 18,000 fixes) as MCAP, then times, in
this process and best of ``--repeat``:

1. the replay with ``--smooth`` and tuning off (the reference);
2. the same replay with tuning on (the default ``[tune]`` settings): at most 3x (1);
3. ``validate`` with K = 5 windows of ``--window-s`` (default 300 s: five 600 s windows do
   not fit in the middle 70 % of one hour) and the default settings (tuning on, on the
   fixes outside the windows): at most 3x (1).

The exit code is 1 when a target is missed. Run it on a quiet machine.

Usage: ``python benchmarks/bench_tune.py [--duration-s 3600] [--window-s 300]
[--repeat 2] [--cache DIR]``
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def best_of(repeat: int, func: Callable[[], object]) -> tuple[float, object]:
    """Best wall time (s) of ``repeat`` calls, and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = func()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> int:
    """Run the benchmark; 1 when a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=3600.0)
    parser.add_argument("--window-s", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--cache", type=Path, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)

    from zsb_replay.pipeline import replay
    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.validate import validate_log
    from zsb_replay.writers import write_flight

    folder = args.cache or Path(tempfile.mkdtemp(prefix="zsb-bench-tune-"))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / f"sim-{args.duration_s:g}s.mcap"
    if not log.exists():
        flight = simulate_flight(SimulationParams(duration_s=args.duration_s), seed=0)
        write_flight(log, flight.streams, "mcap")
    replay(log, smooth=True, tune=False)  # warm the imports and caches

    t_off, r_off = best_of(args.repeat, lambda: replay(log, smooth=True, tune=False))
    t_on, r_on = best_of(args.repeat, lambda: replay(log, smooth=True, tune=True))
    t_val, val = best_of(args.repeat, lambda: validate_log(log, count=5, width_s=args.window_s))
    missed = 0
    n_fixes = r_off.flight.n_fixes  # type: ignore[attr-defined]
    print(f"one-hour flight: {log.name}, {n_fixes} fixes; best of {args.repeat}")
    for label, t, limit in (
        ("replay --smooth, tuning off", t_off, None),
        ("replay --smooth, tuning on (defaults)", t_on, 3.0),
        (f"validate, K = 5, W = {args.window_s:g} s (defaults)", t_val, 3.0),
    ):
        ratio = t / t_off
        verdict = ""
        if limit is not None:
            ok = ratio <= limit
            missed += not ok
            verdict = f"target <= {limit:g}x: {'met' if ok else 'MISSED'}"
        print(f"  {label:<45} {t:7.2f} s  {ratio:5.2f}x  {verdict}")
    tuning = r_on.tuning  # type: ignore[attr-defined]
    if tuning is not None:
        print(
            f"  tuning: {tuning.method}, {tuning.evaluations} filter runs on "
            f"{tuning.n_fixes} fixes, stage time {r_on.timings_s.get('tune_s', 0.0):.2f} s"  # type: ignore[attr-defined]
        )
    print(val.format())  # type: ignore[attr-defined]
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
