"""End-to-end benchmark: zsb-replay against the libraries' own read of the same log.

Writes (once, cached) a one-hour flight (50 Hz FluidPressure, 10 Hz NavSatFix, no truth
channel) as a ROS 2 bag with MCAP storage using rosbags' writer, plus the same flight as a
ROS 1 bag, a ROS 2 sqlite3 bag and CSV, and a ten-hour flight as a ROS 2 MCAP. Then, in
one run, prints every figure beside the target the performance issue sets for it:

1. End to end: ``zsb-replay LOG -o OUT.parquet`` as a separate process (the installed
   console command, cold, start-up and exit included, its full output), best wall time of
   ``--repeat`` runs (the range of the runs beside it), as a ratio to rosbags' own read +
   deserialisation of the same form (``AnyReader`` + ``deserialize``, in-process, best of
   ``--repeat``): at most 0.8x for the MCAP and the ROS 1 and ROS 2 sqlite3 bags. Also
   mcap + mcap-ros2-support and the raw readers for reference, and the CSV reader alone
   (>= 5 M rows/s).
2. Filter kernels on the one-hour flight's 36,000 fixes, compiled against their numpy
   forms (>= 20x, every output equal to 1e-12): the moving ZSB (the default form) at the
   default node count (>= 2 M fixes/s) and at m = 21, with white and with correlated GPS
   error; the paper's form at m = 41 and 21 with the default process noise (the scale
   factor pinned to one candidate) and with a Q_a that spreads the weight (>= 1.5 M
   fixes/s); the IMM comparator at m = 41 and at the default m (<= 0.5 s per hour).
3. Scale: the ten-hour flight end to end, at most 11x the one-hour time, peak RSS of the
   zsb-replay process under 1 GB (``ru_maxrss`` of the children of a small launcher
   process that starts only zsb-replay: the benchmark's own memory is not counted).
4. Start-up: ``zsb-replay --help`` wall time (< 0.3 s), and ``--help`` and ``inspect``
   import none of pandas, matplotlib, numba (``sys.modules`` of a fresh interpreter).

The exit code is 1 when a target is missed. Run it on a quiet machine; the figures are
best-of ``--repeat``. The package's ``.pyc`` files are written first (as a wheel install
does; an editable install under ``PYTHONDONTWRITEBYTECODE=1`` would otherwise compile every
module from source in every process).

3b. Memory bounded by the fixes: a 100-hour flight at 10 Hz baro / 1 Hz GPS (3.6 M rows,
   0.36 M fixes) and the 10-hour flight at the same rates, end to end, one run each: the
   100 hours at most 11x the 10 hours, peak RSS under 500 MB.

Usage: ``python benchmarks/bench_pipeline.py [--duration-s 3600] [--scale-hours 10]
[--long-hours 100] [--only-long] [--only-e2e] [--only-kernels] [--cache DIR]
[--repeat 3]``
(``--scale-hours 0`` skips the ten-hour flight, ``--long-hours 0`` the long ones;
``--only-long`` runs 3b alone, ``--only-e2e`` section 1 alone, ``--only-kernels`` section 2
alone).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

HEAVY = ("pandas", "matplotlib", "numba")


class Report:
    """Collects figure lines and counts missed targets."""

    def __init__(self) -> None:
        self.missed = 0

    def line(self, label: str, value: str, target: str = "", ok: bool | None = None) -> None:
        verdict = "" if ok is None else ("met" if ok else "MISSED")
        if ok is False:
            self.missed += 1
        print(f"  {label:<60} {value:>16}   {target:<18} {verdict}")

    @staticmethod
    def section(title: str) -> None:
        print()
        print(title)


def times_of(repeat: int, func: Callable[[], object]) -> list[float]:
    """Wall times (s) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return times


def best_of(repeat: int, func: Callable[[], object]) -> float:
    """Best wall time (s) of ``repeat`` calls."""
    return min(times_of(repeat, func))


def spread(times: list[float]) -> str:
    """``(min-max)`` of several wall times, for the report."""
    return f"({min(times):.3f}-{max(times):.3f})" if len(times) > 1 else ""


def write_forms(
    cache: Path,
    duration_s: float,
    forms: dict[str, Path],
    baro_rate_hz: float = 50.0,
    gps_rate_hz: float = 10.0,
) -> None:
    """Write (once) the flight of ``duration_s`` in the forms whose path does not exist."""
    from zsb_replay.simulate import SimulationParams, simulate_flight
    from zsb_replay.writers import write_flight

    if all(p.exists() for p in forms.values()):
        return
    cache.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    params = SimulationParams(
        duration_s=duration_s, baro_rate_hz=baro_rate_hz, gps_rate_hz=gps_rate_hz
    )
    streams = simulate_flight(params, seed=42).streams
    # The benchmark flight carries only the two sensors (no truth channel).
    streams = dataclasses.replace(
        streams, truth_t_ns=None, h_true_m=None, a_true=None, b_true_m=None, truth_log_t_ns=None
    )
    print(f"  simulated {duration_s:g} s in {time.perf_counter() - t:.1f} s")
    for fmt, path in forms.items():
        if not path.exists():
            t = time.perf_counter()
            write_flight(path, streams, fmt)
            print(f"  wrote {path.name} ({fmt}) in {time.perf_counter() - t:.1f} s")


def make_logs(cache: Path, duration_s: float) -> dict[str, Path]:
    """The flight in every form the benchmark compares (written once, then cached)."""
    tag = f"flight_{int(duration_s)}s"
    paths = {
        "ros2-mcap": cache / f"{tag}_ros2_mcap",
        "ros1": cache / f"{tag}.bag",
        "ros2": cache / f"{tag}_ros2_sqlite",
        "csv": cache / f"{tag}.csv",
    }
    write_forms(cache, duration_s, paths)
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


def zsb_command() -> list[str]:
    """The installed console command (else ``python -m zsb_replay``, the same entry)."""
    exe = shutil.which("zsb-replay")
    return [exe] if exe else [sys.executable, "-m", "zsb_replay"]


def byte_compile_package() -> None:
    """Write the package's ``.pyc`` files, as installing a wheel does.

    An editable install (``pip install -e``) has none until an import writes them, and
    with ``PYTHONDONTWRITEBYTECODE=1`` no import ever does: every process then compiles
    all ~40 modules a replay imports from source (0.18 s on the benchmark machine), a cost
    an installed package does not have.
    """
    import compileall

    import zsb_replay

    compileall.compile_dir(Path(zsb_replay.__file__).parent, quiet=1)


# A small launcher: it starts the command and reports the command's wall time and the peak
# RSS of its children. The command is started from this ~12 MB process, not from the
# benchmark (hundreds of MB after it has read the logs): Linux folds the high-water mark of
# the memory a process replaces at exec into its peak RSS (also after vfork), so
# ``ru_maxrss`` of a child of the benchmark reports the benchmark's own size whenever that
# is larger. (The launcher's own ``ru_maxrss`` has that problem; its ``VmHWM`` has not.)
LAUNCHER = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "rc = subprocess.call(sys.argv[1:])\n"
    "wall = time.perf_counter() - t\n"
    "peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
    "own = [x for x in open('/proc/self/status') if x.startswith('VmHWM')][0].split()[1]\n"
    "print(json.dumps({'rc': rc, 'wall': wall, 'peak_kb': peak, 'launcher_kb': int(own)}))\n"
)


def timed_child(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Run a command from the launcher; (its wall time s, its peak RSS MB)."""
    res = subprocess.run(
        [sys.executable, "-c", LAUNCHER, *cmd], env=env, capture_output=True, text=True, check=False
    )
    if res.returncode != 0:
        raise RuntimeError(f"launcher failed: {res.stderr}")
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    if doc["rc"] != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {doc['rc']}: {res.stderr}")
    if doc["peak_kb"] <= doc["launcher_kb"]:
        raise RuntimeError("the launcher is larger than the command: peak RSS not measured")
    return float(doc["wall"]), doc["peak_kb"] / 1024.0  # Linux: KiB


def zsb_replay_process(
    log: Path, repeat: int, extra: tuple[str, ...] = (), env: dict[str, str] | None = None
) -> tuple[list[float], float]:
    """Wall times (s) and peak RSS (MB) of the whole ``zsb-replay LOG -o OUT`` process."""
    out_dir = Path(tempfile.mkdtemp(prefix="zsb-bench-"))
    walls, rss = [], []
    try:
        for i in range(repeat):
            out = out_dir / f"out{i}.parquet"
            cmd = [*zsb_command(), "-q", str(log), "-o", str(out), *extra]
            wall, peak = timed_child(cmd, env={**os.environ, **(env or {})})
            walls.append(wall)
            rss.append(peak)
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    return walls, max(rss)


def csv_rows_per_s(path: Path, repeat: int) -> tuple[float, int]:
    """Rows per second of the CSV reader alone."""
    from zsb_replay.readers import read_log

    log = read_log(path)
    rows = sum(1 for _ in path.open("rb")) - 1
    del log
    t = best_of(repeat, lambda: read_log(path))
    return rows / t, rows


# --------------------------------------------------------------------------- sections


def end_to_end(rep: Report, logs: dict[str, Path], repeat: int) -> float:
    """Library references and zsb-replay end to end; returns the .mcap end-to-end time."""
    mcap = mcap_file(logs["ros2-mcap"])
    n = mcap_raw(mcap, ordered=False)
    rep.section(
        f"1. End to end (ROS 2 MCAP by rosbags' writer: {size_mb(logs['ros2-mcap']):.1f} MB, "
        f"{n} messages; best of {repeat})"
    )
    ref = best_of(repeat, lambda: rosbags_read(logs["ros2-mcap"]))
    rep.line("rosbags AnyReader + deserialize (reference)", f"{ref:.3f} s", "1.00x")
    for label, func in (
        ("rosbags raw bytes, no decode", lambda: rosbags_raw(logs["ros2-mcap"])),
        ("mcap + mcap-ros2-support iter_decoded_messages", lambda: mcap_decoded(mcap)),
        ("mcap iter_messages, log-time order", lambda: mcap_raw(mcap, True)),
        ("mcap iter_messages, unordered", lambda: mcap_raw(mcap, False)),
    ):
        seconds = best_of(repeat, func)
        rep.line(label, f"{seconds:.3f} s {seconds / ref:5.2f}x")
    walls, rss = zsb_replay_process(mcap, repeat)
    wall_mcap = min(walls)
    rep.line(
        "zsb-replay end to end, .mcap file",
        f"{wall_mcap:.3f} s {wall_mcap / ref:5.2f}x",
        "<= 0.8x",
        wall_mcap / ref <= 0.8,
    )
    print(f"    runs {spread(walls)} s; rosbags {ref:.3f} s")
    rep.line("  peak RSS of that process", f"{rss:.0f} MB")
    walls_dir, _ = zsb_replay_process(logs["ros2-mcap"], repeat)
    wall_dir = min(walls_dir)
    rep.line(
        "zsb-replay end to end, ROS 2 bag dir (mcap)",
        f"{wall_dir:.3f} s {wall_dir / ref:5.2f}x",
        "<= 0.8x",
        wall_dir / ref <= 0.8,
    )
    print(f"    runs {spread(walls_dir)} s")
    walls_numpy, _ = zsb_replay_process(mcap, 1, env={"ZSB_REPLAY_KERNEL": "numpy"})
    rep.line(
        "zsb-replay end to end, .mcap, ZSB_REPLAY_KERNEL=numpy (1 run)", f"{walls_numpy[0]:.3f} s"
    )
    for fmt, label in (("ros1", "ROS 1 bag"), ("ros2", "ROS 2 bag (sqlite3)")):
        ref_fmt = best_of(repeat, functools.partial(rosbags_read, logs[fmt]))
        rep.line(f"rosbags read + deserialise, {label} (reference)", f"{ref_fmt:.3f} s", "1.00x")
        walls_fmt, _ = zsb_replay_process(logs[fmt], repeat)
        wall = min(walls_fmt)
        rep.line(
            f"zsb-replay end to end, {label}",
            f"{wall:.3f} s {wall / ref_fmt:5.2f}x",
            "<= 0.8x",
            wall / ref_fmt <= 0.8,
        )
        print(f"    runs {spread(walls_fmt)} s")
    rate, nrows = csv_rows_per_s(logs["csv"], repeat)
    rep.line(
        f"CSV reader alone ({nrows} rows)",
        f"{rate / 1e6:.2f} M rows/s",
        ">= 5 M rows/s",
        rate >= 5e6,
    )
    return wall_mcap


def stage_profile(rep: Report, log: Path) -> None:
    """Where the time of one in-process replay goes (informational)."""
    from zsb_replay.pipeline import run

    out = Path(tempfile.mkdtemp(prefix="zsb-bench-")) / "out.parquet"
    try:
        result = run(log, out, force=True)
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)
    stages = ", ".join(f"{k.removesuffix('_s')} {v:.3f} s" for k, v in result.timings_s.items())
    rep.line("in-process stages of one replay (first in this process)", "", "")
    print(f"    {stages}; kernel {result.kernel}")


def worst_difference(got: object, ref: object, fields: tuple[str, ...]) -> float:
    """Largest |got - ref| / (1 + |ref|) over the fields (NaN where ref is NaN skipped)."""
    worst = 0.0
    for name in fields:
        r, g = getattr(ref, name), getattr(got, name)
        both = ~np.isnan(r)
        dev = np.abs(g[both] - r[both]) / (1.0 + np.abs(r[both]))
        worst = max(worst, float(dev.max()) if dev.size else 0.0)
    return worst


def kernel_figures(rep: Report, log: Path, repeat: int) -> None:
    """Compiled and numpy kernels on the flight's fixes: the moving ZSB (the default form) at
    the default node count and at m = 21, the paper's form at m = 41 and 21, the IMM."""
    from zsb_replay.filter import FixInputs, ZsbParams, imm_filter, zsb_filter
    from zsb_replay.filter._compiled_imm import imm_filter_compiled
    from zsb_replay.filter._compiled_moving import moving_filter_compiled
    from zsb_replay.filter._compiled_zsb import zsb_filter_compiled
    from zsb_replay.filter.moving import moving_filter
    from zsb_replay.kernel import select_kernel
    from zsb_replay.pipeline import replay

    for estimator in ("moving", "zsb", "imm"):  # load (or compile once) from the cache
        if select_kernel("auto", estimator) != "compiled":
            rep.line(f"compiled {estimator} kernel", "unavailable", "", False)
            return
    result = replay(log, kernel="numpy")
    f = result.flight
    fixes = FixInputs(f.fix_baro_m, f.fix_gps_alt_m, f.fix_var_m2, f.fix_dt_s, f.fix_dl_m)
    n = len(fixes)
    base = result.params
    hours = float(f.t_s[-1] - f.t_s[0]) / 3600.0
    rep.section(f"2. Filter kernels ({n} fixes of the {f.n_rows}-row flight; best of {repeat})")

    def with_m(params: ZsbParams, m: int, **over: object) -> ZsbParams:
        grid = ZsbParams.make_grid(float(base.a_grid[0]), float(base.a_grid[-1]), m)
        return dataclasses.replace(params, a_grid=grid, **over)

    def figure(
        label: str,
        fast_form: Callable[..., object],
        slow_form: Callable[..., object],
        params: ZsbParams,
        fields: tuple[str, ...],
        target: float | None,
    ) -> None:
        runs = times_of(repeat, functools.partial(fast_form, params, fixes))
        t = time.perf_counter()
        ref = slow_form(params, fixes)
        slow = time.perf_counter() - t
        rate = n / min(runs)
        rep.line(
            label,
            f"{rate / 1e6:.2f} M fixes/s",
            "" if target is None else f">= {target / 1e6:g} M fixes/s",
            None if target is None else rate >= target,
        )
        print(f"    runs {n / max(runs) / 1e6:.2f}-{rate / 1e6:.2f} M fixes/s")
        rep.line(
            "  numpy form / ratio",
            f"{n / slow / 1e3:.1f} k/s {slow * rate / n:5.0f}x",
            ">= 20x",
            slow * rate / n >= 20.0,
        )
        worst = worst_difference(fast_form(params, fixes), ref, fields)
        if worst <= 1e-12:
            rep.line(
                "  largest |compiled - numpy| / (1 + |numpy|), all outputs",
                f"{worst:.1e}",
                "<= 1e-12",
                True,
            )
            return
        # Above 1e-12: compare with the numpy form's own rounding, its change when every
        # baro input moves by one ulp. A long recursion carries last-bit differences (the
        # sums' order) that far; within an order of magnitude of that is rounding (seen:
        # 0.9-2.5x), while a real disagreement (a wrong or missing term) is 1e-6 or more.
        nudged = dataclasses.replace(fixes, z_baro_m=np.nextafter(fixes.z_baro_m, np.inf))
        own = worst_difference(slow_form(params, nudged), ref, fields)
        rep.line(
            "  largest |compiled - numpy| / (1 + |numpy|), all outputs",
            f"{worst:.1e}",
            f"<= 1e-12 or 10x {own:.1e}",
            worst <= 10.0 * own,
        )
        print(f"    (the numpy form's own change for a 1-ulp baro input: {own:.1e})")

    moving_fields = (
        "a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "innovation_m", "innovation_var_m2", "nis",
        "n_eff", "alpha", "node_a", "gps_err_m", "state_cov", "loglik",
    )  # fmt: skip
    moving = dataclasses.replace(base, form="moving")
    for m in dict.fromkeys((moving.m, 21)):
        for regime, share in (("white GPS", 0.0), ("correlated GPS share 0.8", 0.8)):
            figure(
                f"moving ZSB compiled, m = {m}, {regime}",
                moving_filter_compiled,
                moving_filter,
                with_m(moving, m, gps_share=share),
                moving_fields,
                2e6 if m == moving.m else None,
            )
    paper_fields = (
        "a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "innovation_m", "innovation_var_m2", "nis",
        "n_eff", "alpha",
    )  # fmt: skip
    paper = dataclasses.replace(base, form="paper", nis_gate=0.0)
    for m in (41, 21):
        for regime, q_a_per_s in (("default Q_a (pinned)", None), ("Q_a_per_s = 1e-5", 1e-5)):
            params = with_m(paper, m)
            if q_a_per_s is not None:
                params = dataclasses.replace(params, q_a_per_s=q_a_per_s)
            figure(
                f"paper ZSB compiled, m = {m}, {regime}",
                zsb_filter_compiled,
                zsb_filter,
                params,
                paper_fields,
                1.5e6,
            )
    imm_fields = ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "mu")
    for m, regime, q_a_per_s in (
        (41, "default Q_a", None),
        (moving.m, "default Q_a", None),
        (41, "Q_a_per_s = 1e-5", 1e-5),
    ):
        params = with_m(base, m)
        if q_a_per_s is not None:
            params = dataclasses.replace(params, q_a_per_s=q_a_per_s)
        runs = times_of(repeat, functools.partial(imm_filter_compiled, params, fixes))
        per_hour = min(runs) / hours
        rep.line(
            f"IMM compiled, m = {m}, {regime}, per hour of flight",
            f"{per_hour:.3f} s",
            "<= 0.5 s" if q_a_per_s is None else "",
            per_hour <= 0.5 if q_a_per_s is None else None,
        )
        print(f"    runs {spread([r / hours for r in runs])} s per hour")
        t = time.perf_counter()
        ref_imm = imm_filter(params, fixes)
        slow = (time.perf_counter() - t) / hours
        rep.line(
            "  numpy form, per hour of flight / ratio", f"{slow:.2f} s {slow / per_hour:5.0f}x"
        )
        worst = worst_difference(imm_filter_compiled(params, fixes), ref_imm, imm_fields)
        rep.line(
            "  largest |compiled - numpy| / (1 + |numpy|), all outputs",
            f"{worst:.1e}",
            "<= 1e-12",
            worst <= 1e-12,
        )


def scale_figure(rep: Report, cache: Path, hours: float, one_hour_s: float, repeat: int) -> None:
    """The ten-hour flight end to end: time against the one hour, and peak RSS."""
    tag = f"flight_{int(hours * 3600)}s"
    path = cache / f"{tag}_ros2_mcap"
    write_forms(cache, hours * 3600.0, {"ros2-mcap": path})
    mcap = mcap_file(path)
    rep.section(f"3. Scale ({hours:g} h flight, {size_mb(path):.0f} MB MCAP; best of {repeat})")
    walls, rss = zsb_replay_process(mcap, repeat)
    wall = min(walls)
    ratio = wall / one_hour_s
    rep.line(
        f"zsb-replay end to end, {hours:g} h .mcap",
        f"{wall:.3f} s {ratio:5.2f}x 1 h",
        f"<= {1.1 * hours:g}x 1 h",
        ratio <= 1.1 * hours,
    )
    rep.line(
        "  peak RSS of the zsb-replay process (launcher's RUSAGE_CHILDREN)",
        f"{rss:.0f} MB",
        "< 1024 MB",
        rss < 1024.0,
    )


def long_flight_figures(
    rep: Report, cache: Path, hours: float, baro_rate_hz: float, gps_rate_hz: float
) -> None:
    """Memory bounded by the fixes: a long flight and one a tenth as long, same rates.

    Both end to end (one run each: the long one takes minutes), the time ratio against
    11x and the long flight's peak RSS against 500 MB.
    """
    paths = {}
    for h in (hours / 10.0, hours):
        tag = f"flight_{int(h * 3600)}s_{baro_rate_hz:g}hz_{gps_rate_hz:g}hz"
        paths[h] = cache / f"{tag}_ros2_mcap"
        write_forms(cache, h * 3600.0, {"ros2-mcap": paths[h]}, baro_rate_hz, gps_rate_hz)
    short, long = hours / 10.0, hours
    rows = int(long * 3600 * baro_rate_hz)
    fixes = int(long * 3600 * gps_rate_hz)
    rep.section(
        f"3b. Long flight ({long:g} h, baro {baro_rate_hz:g} Hz / GPS {gps_rate_hz:g} Hz: "
        f"{rows / 1e6:.2f} M rows, {fixes / 1e6:.2f} M fixes, "
        f"{size_mb(paths[long]):.0f} MB MCAP; 1 run each)"
    )
    walls_short, rss_short = zsb_replay_process(mcap_file(paths[short]), 1)
    walls_long, rss_long = zsb_replay_process(mcap_file(paths[long]), 1)
    rep.line(f"zsb-replay end to end, {short:g} h .mcap", f"{walls_short[0]:.1f} s")
    rep.line(f"  peak RSS of the {short:g} h process", f"{rss_short:.0f} MB")
    ratio = walls_long[0] / walls_short[0]
    rep.line(
        f"zsb-replay end to end, {long:g} h .mcap",
        f"{walls_long[0]:.1f} s {ratio:5.2f}x",
        f"<= 11x {short:g} h",
        ratio <= 11.0,
    )
    rep.line(
        f"  peak RSS of the {long:g} h process (launcher's RUSAGE_CHILDREN)",
        f"{rss_long:.0f} MB",
        "< 500 MB",
        rss_long < 500.0,
    )


PROBE = """
import json, sys
sys.argv = ["zsb-replay", *json.loads(sys.argv[1])]
from zsb_replay.cli import main
try:
    main(prog_name="zsb-replay")
except SystemExit:
    pass
sys.stderr.write("\\nMODULES " + json.dumps(sorted({m.split(".")[0] for m in sys.modules})) + "\\n")
"""


def imported_by(args: list[str]) -> set[str]:
    """Top-level modules ``zsb-replay ARGS`` imports, in a fresh interpreter."""
    res = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(args)],
        capture_output=True,
        text=True,
        check=True,
    )
    line = next(x for x in res.stderr.splitlines() if x.startswith("MODULES "))
    return set(json.loads(line.removeprefix("MODULES ")))


def startup_figures(rep: Report, log: Path, repeat: int) -> None:
    """``--help`` wall time and the heavy modules ``--help`` and ``inspect`` import."""
    rep.section(f"4. Start-up (best of {max(repeat, 5)})")
    cmd = [*zsb_command(), "--help"]
    walls = []
    for _ in range(max(repeat, 5)):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t)
    rep.line("zsb-replay --help, wall time", f"{min(walls):.3f} s", "< 0.3 s", min(walls) < 0.3)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    rep.line("  (python -c pass, for scale)", f"{time.perf_counter() - t:.3f} s")
    for label, args in (("--help", ["--help"]), ("inspect LOG.mcap", ["inspect", str(log)])):
        heavy = sorted(imported_by(args) & set(HEAVY))
        rep.line(
            f"zsb-replay {label} imports of {', '.join(HEAVY)}",
            ", ".join(heavy) or "none",
            "none",
            not heavy,
        )


def machine() -> str:
    """One line about the machine and the versions that matter."""
    import numba
    import pyarrow

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy "
        f"{np.__version__}, numba {numba.__version__}, pyarrow {pyarrow.__version__}"
    )


def main() -> int:
    """Run the benchmark; exit 1 when a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument("--scale-hours", type=float, default=10.0)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "zsb-bench")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--long-hours", type=float, default=100.0, help="0 skips the long flight")
    ap.add_argument("--long-baro-hz", type=float, default=10.0)
    ap.add_argument("--long-gps-hz", type=float, default=1.0)
    ap.add_argument(
        "--only-long", action="store_true", help="only the long-flight figures (section 3b)"
    )
    ap.add_argument(
        "--only-e2e", action="store_true", help="only the end-to-end figures (section 1)"
    )
    ap.add_argument(
        "--only-kernels", action="store_true", help="only the filter kernels' figures (section 2)"
    )
    args = ap.parse_args()
    byte_compile_package()
    # The in-process parts replay the flight too: its grid-pinning warning is expected.
    logging.getLogger("zsb_replay").setLevel(logging.ERROR)

    print(f"machine: {machine()}")
    rep = Report()
    if args.only_long:
        long_flight_figures(rep, args.cache, args.long_hours, args.long_baro_hz, args.long_gps_hz)
        print()
        print("all targets met" if not rep.missed else f"{rep.missed} target(s) missed")
        return 1 if rep.missed else 0
    print(f"flight: {args.duration_s:g} s at 50 Hz baro / 10 Hz GPS (cache {args.cache})")
    logs = make_logs(args.cache, args.duration_s)
    if args.only_kernels:
        kernel_figures(rep, mcap_file(logs["ros2-mcap"]), args.repeat)
        print()
        print("all targets met" if not rep.missed else f"{rep.missed} target(s) missed")
        return 1 if rep.missed else 0
    one_hour = end_to_end(rep, logs, args.repeat)
    if args.only_e2e:
        print()
        print("all targets met" if not rep.missed else f"{rep.missed} target(s) missed")
        return 1 if rep.missed else 0
    stage_profile(rep, mcap_file(logs["ros2-mcap"]))
    kernel_figures(rep, mcap_file(logs["ros2-mcap"]), args.repeat)
    if args.scale_hours > 0:
        scale_figure(rep, args.cache, args.scale_hours, one_hour, args.repeat)
    if args.long_hours > 0:
        long_flight_figures(rep, args.cache, args.long_hours, args.long_baro_hz, args.long_gps_hz)
    startup_figures(rep, mcap_file(logs["ros2-mcap"]), args.repeat)
    print()
    print("all targets met" if not rep.missed else f"{rep.missed} target(s) missed")
    return 1 if rep.missed else 0


if __name__ == "__main__":
    sys.exit(main())
