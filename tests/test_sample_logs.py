"""The bundled sample logs: present, small, identical content, and reproducible."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zsb_replay.pipeline import replay
from zsb_replay.readers import read_log

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
NAMES = [
    "flight.mcap",
    "flight_ros1.mcap",
    "flight.bag",
    "flight_ros2",
    "flight_ros2_mcap",
    "flight.csv",
]


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


@pytest.mark.parametrize("name", NAMES)
def test_sample_is_small(name):
    assert 0 < _size(SAMPLES / name) < 1_000_000


def test_every_sample_replays_to_the_same_height():
    results = [replay(SAMPLES / name) for name in NAMES]
    ref = results[0]
    assert ref.flight.n_rows == 3000
    assert ref.counts()["fixes_rejected"]["no_fix"] == 80  # the 150-190 s outage at 2 Hz
    for res in results[1:]:
        assert np.array_equal(res.rows.h_m, ref.rows.h_m, equal_nan=True)
        assert np.array_equal(res.flight.aux["h_true_m"], ref.flight.aux["h_true_m"])
    ok = np.isfinite(ref.rows.h_m)
    err = ref.rows.h_m[ok] - ref.flight.aux["h_true_m"][ok]
    assert np.sqrt(np.mean(err**2)) < 1.5


@pytest.mark.parametrize(("name", "fmt"), [("flight.csv", "csv"), ("flight.mcap", "mcap")])
def test_samples_are_reproducible(tmp_path, name, fmt):
    """make_samples.sh's command regenerates the same data (not necessarily the same bytes)."""
    out = tmp_path / name
    cmd = [
        sys.executable,
        "-m",
        "zsb_replay",
        "-q",
        "simulate",
        "-o",
        str(out),
        "--format",
        fmt,
        "--duration-s",
        "300",
        "--baro-rate-hz",
        "10",
        "--gps-rate-hz",
        "2",
        "--outage",
        "150:190",
        "--seed",
        "1",
    ]
    subprocess.run(cmd, check=True, timeout=120)
    a, b = read_log(SAMPLES / name), read_log(out)
    assert np.array_equal(a.baro.t_ns, b.baro.t_ns)
    # The pressure goes through x ** (1 / 0.190263): numpy builds differ in its last bit
    # (1.5e-11 Pa on 178 of the 3000 samples between numpy 2.4.6 here and the build that
    # wrote the samples), so to 1e-15 relative rather than bit for bit.
    assert np.allclose(a.baro.pressure_pa, b.baro.pressure_pa, rtol=1e-15, atol=0.0)
    assert np.array_equal(a.gps.alt_m, b.gps.alt_m, equal_nan=True)
    assert np.array_equal(a.gps.var_m2, b.gps.var_m2, equal_nan=True)
    assert np.array_equal(a.aux["h_true_m"].values, b.aux["h_true_m"].values)
