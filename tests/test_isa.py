"""The layered standard atmosphere (algorithm.md §12) against the US 1976 table."""

from __future__ import annotations

import numpy as np
import pytest

from zsb_replay.config import IsaConfig
from zsb_replay.isa import LAYER_BASES_M, isa_altitude_m, isa_pressure_pa, layer_bases

# US Standard Atmosphere 1976, pressure (Pa) at geopotential altitude (m).
US1976 = [
    (0.0, 101325.0),
    (11_000.0, 22632.06),
    (20_000.0, 5474.89),
    (32_000.0, 868.02),
    (47_000.0, 110.91),
    (51_000.0, 66.94),
    (71_000.0, 3.9564),
]


@pytest.mark.parametrize(("h_m", "p_pa"), US1976)
def test_table_values(h_m: float, p_pa: float) -> None:
    # The table is rounded, and its R (8.31432 / 0.0289644) differs from ours in the 6th digit.
    assert float(isa_pressure_pa(h_m)) == pytest.approx(p_pa, rel=5e-5)
    assert float(isa_altitude_m(p_pa)) == pytest.approx(h_m, abs=1.0)


def test_round_trip_to_86_km_and_continuity_at_the_bases() -> None:
    h = np.linspace(-500.0, 86_000.0, 20_001)
    assert np.max(np.abs(isa_altitude_m(isa_pressure_pa(h)) - h)) < 1e-6
    for base in LAYER_BASES_M[1:]:
        below, above = isa_pressure_pa(np.array([base - 1e-6, base + 1e-6]))
        assert below == pytest.approx(above, rel=1e-9)


def test_the_troposphere_formula_is_unchanged_below_11_km() -> None:
    isa = IsaConfig(p0_pa=100_000.0, t0_k=280.0)  # configurable reference values
    p = np.linspace(25_000.0, 104_000.0, 1000)
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    paper = (isa.t0_k / isa.lapse_k_per_m) * (1.0 - (p / isa.p0_pa) ** exponent)
    assert np.array_equal(isa_altitude_m(p, isa), paper)
    # Above 11 km the layers follow on from the configured base (warmer day: higher).
    assert layer_bases(isa)[1][1] == pytest.approx(280.0 - 71.5)
    assert float(isa_altitude_m(1000.0, isa)) != float(isa_altitude_m(1000.0))


def test_the_troposphere_formula_alone_would_be_kilometres_low() -> None:
    isa = IsaConfig()
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    p = isa_pressure_pa(np.array([20_000.0, 32_000.0]))
    tropo = (isa.t0_k / isa.lapse_k_per_m) * (1.0 - (p / isa.p0_pa) ** exponent)
    low = np.array([20_000.0, 32_000.0]) - tropo
    assert 1000 < low[0] < 1200 and 5500 < low[1] < 5700  # what a balloon got before
