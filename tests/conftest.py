"""Fixtures shared by the test files: small, seeded FlightStreams to write logs from.

``make_streams(...)`` builds a short flight (a few hundred baro samples, tens of fixes)
with everything a reader has to carry: header stamps and slightly later receive times,
fixes without a fix and without a variance, and the simulator's truth. Use it directly
(``from conftest import make_streams``) or through the ``streams_factory`` fixture.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from zsb_replay.writers.streams import FlightStreams

T0_NS = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z


def make_streams(
    n_baro: int = 300,
    n_gps: int = 60,
    *,
    seed: int = 0,
    t0_ns: int = T0_NS,
    baro_dt_ns: int = 20_000_000,
    gps_dt_ns: int = 100_000_000,
    truth: bool = True,
    log_delay_ns: int | None = 3_000_000,
    no_fix_every: int = 7,
    no_var_every: int = 5,
    **overrides: Any,
) -> FlightStreams:
    """A short flight as FlightStreams (seeded; all values finite unless said).

    Args:
        n_baro: Baro samples (50 Hz by default).
        n_gps: GPS fixes (10 Hz by default).
        seed: numpy Generator seed.
        t0_ns: First stamp (UTC epoch ns).
        baro_dt_ns: Baro period (ns).
        gps_dt_ns: GPS period (ns).
        truth: Include the truth (h, a, b at the baro stamps).
        log_delay_ns: Receive time = stamp + this + jitter (0..1 ms); None: log = stamp.
        no_fix_every: Every k-th fix reports no fix (0: never).
        no_var_every: Every k-th fix has no variance (NaN; 0: never).
        **overrides: FlightStreams fields to replace (topics, frame ids, arrays).

    Returns:
        The streams.
    """
    rng = np.random.default_rng(seed)
    baro_t = t0_ns + np.arange(n_baro, dtype=np.int64) * baro_dt_ns
    gps_t = t0_ns + np.arange(n_gps, dtype=np.int64) * gps_dt_ns + 1_000_000
    h_baro = 120.0 + 10.0 * np.sin(np.arange(n_baro) / 50.0)
    pressure = 101325.0 * (1.0 - 2.25577e-5 * h_baro) ** 5.25588 + rng.normal(0.0, 1.5, n_baro)
    gps_alt = 120.0 + 10.0 * np.sin(np.arange(n_gps) / 10.0) + rng.normal(0.0, 2.0, n_gps)
    var = np.full(n_gps, 6.25) + rng.uniform(0.0, 1.0, n_gps)
    fix = np.ones(n_gps, dtype=bool)
    if no_var_every:
        var[::no_var_every] = np.nan
    if no_fix_every:
        fix[3::no_fix_every] = False
    fields: dict[str, Any] = {
        "baro_t_ns": baro_t,
        "baro_pressure_pa": pressure,
        "gps_t_ns": gps_t,
        "gps_alt_m": gps_alt,
        "gps_var_m2": var,
        "gps_lat_deg": 37.5 + rng.normal(0.0, 1e-4, n_gps),
        "gps_lon_deg": 127.0 + rng.normal(0.0, 1e-4, n_gps),
        "gps_fix_ok": fix,
        "baro_pressure_var_pa2": 2.25,
    }
    if log_delay_ns is not None:
        fields["baro_log_t_ns"] = baro_t + log_delay_ns + rng.integers(0, 1_000_000, n_baro)
        fields["gps_log_t_ns"] = gps_t + log_delay_ns + rng.integers(0, 1_000_000, n_gps)
    if truth:
        fields["truth_t_ns"] = baro_t.copy()
        fields["h_true_m"] = h_baro
        fields["a_true"] = np.full(n_baro, 0.01) + rng.normal(0.0, 1e-4, n_baro)
        fields["b_true_m"] = np.linspace(-2.0, 3.0, n_baro)
        if log_delay_ns is not None:
            fields["truth_log_t_ns"] = baro_t + 1
    fields.update(overrides)
    return FlightStreams(**fields)


@pytest.fixture
def streams_factory() -> Callable[..., FlightStreams]:
    """The :func:`make_streams` factory."""
    return make_streams


@pytest.fixture
def streams() -> FlightStreams:
    """A default short flight (300 baro samples, 60 fixes, with truth)."""
    return make_streams()


#: The ROS containers the writers make, as ``write_container`` kinds.
CONTAINERS = [
    "mcap-zstd",
    "mcap-lz4",
    "mcap-none",
    "mcap-ros1",
    "bag",
    "bag-lz4",
    "bag-bz2",
    "ros2-sqlite3",
    "ros2-mcap",
]


def write_container(kind: str, where: Path, streams: FlightStreams, **kw: Any) -> Path:
    """Write streams as ``mcap-<zstd|lz4|none>``, ``mcap-ros1``, ``bag[-<lz4|bz2>]`` or
    ``ros2-<sqlite3|mcap>`` into the folder ``where``; returns the log path."""
    from zsb_replay.writers.ros import write_mcap, write_rosbag1, write_rosbag2

    where.mkdir(parents=True, exist_ok=True)
    if kind.startswith("mcap"):
        path = where / "flight.mcap"
        if kind == "mcap-ros1":
            write_mcap(path, streams, encoding="ros1", **kw)
        else:
            write_mcap(path, streams, compression=kind.split("-")[1], **kw)
    elif kind.startswith("bag"):
        path = where / "flight.bag"
        comp = kind.split("-")[1] if "-" in kind else "none"
        write_rosbag1(path, streams, compression=comp, **kw)
    else:
        path = where / "flight"
        write_rosbag2(path, streams, storage=kind.split("-")[1], **kw)
    return path


def load_benchmark(name: str) -> Any:
    """The script ``benchmarks/<name>.py`` as a module (loaded once, kept in sys.modules)."""
    import importlib.util
    import sys

    key = f"zsb_benchmark_{name}"
    if key not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(key, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]
