"""ISA troposphere pressure altitude (algorithm.md §1, paper eq. 1), both directions.

``H = H_0 + (T_0 / L) * (1 - (P / P_0) ** (R L / g))`` with the reference values of
:class:`~zsb_replay.config.IsaConfig` and H_0 = 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import IsaConfig

__all__ = ["isa_altitude_m", "isa_pressure_pa"]


def isa_altitude_m(pressure_pa: ArrayLike, isa: IsaConfig | None = None) -> NDArray[np.float64]:
    """Pressure altitude (m) of static pressures (Pa).

    Args:
        pressure_pa: Static pressure (Pa), > 0.
        isa: Reference values (standard ISA when None).

    Returns:
        Altitude above the ISA reference (m), float64.
    """
    isa = isa or IsaConfig()
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    p = np.asarray(pressure_pa, dtype=np.float64)
    return (isa.t0_k / isa.lapse_k_per_m) * (1.0 - (p / isa.p0_pa) ** exponent)


def isa_pressure_pa(altitude_m: ArrayLike, isa: IsaConfig | None = None) -> NDArray[np.float64]:
    """Static pressure (Pa) at pressure altitudes (m): the inverse of :func:`isa_altitude_m`.

    Args:
        altitude_m: Pressure altitude (m), below t0 / L (44 km for ISA).
        isa: Reference values (standard ISA when None).

    Returns:
        Pressure (Pa), float64.
    """
    isa = isa or IsaConfig()
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    h = np.asarray(altitude_m, dtype=np.float64)
    return isa.p0_pa * (1.0 - h * isa.lapse_k_per_m / isa.t0_k) ** (1.0 / exponent)
