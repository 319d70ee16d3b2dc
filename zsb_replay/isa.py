"""Standard-atmosphere pressure altitude (algorithm.md §1 and §12), both directions.

Below 11 km this is the paper's troposphere formula (eq. 1),
``H = (T_0 / L) * (1 - (P / P_0) ** (R L / g))``, with the reference values of
:class:`~zsb_replay.config.IsaConfig` (H_0 = 0), computed with exactly that expression.
Above it the layered standard atmosphere (ICAO 1993 = US 1976 up to 86 km, algorithm.md
§12): geopotential base heights 0, 11, 20, 32, 47, 51, 71 km with temperature gradients
-L (the configured lapse, standard 6.5 K/km), 0, +1.0, +2.8, 0, -2.8 and -2.0 K/km. Each
layer's base temperature and pressure follow from the layer below, so with the standard
reference values the table of US 1976 is reproduced (20 km: 5474.89 Pa; 32 km: 868.02
Pa; 47 km: 110.91 Pa) and the pressure altitude is the standard one at every height.
Heights are geopotential metres, the convention of pressure altitude. The top layer
(from 71 km) is continued above 84.852 km (0.37 Pa) rather than cut off.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import IsaConfig

__all__ = [
    "LAYER_BASES_M",
    "LAYER_GRADIENTS_K_PER_M",
    "isa_altitude_m",
    "isa_pressure_pa",
    "layer_bases",
]

#: Geopotential base heights of the standard atmosphere's layers (m).
LAYER_BASES_M: tuple[float, ...] = (0.0, 11_000.0, 20_000.0, 32_000.0, 47_000.0, 51_000.0, 71_000.0)

#: Temperature gradients dT/dh of the layers above the troposphere (K/m); the
#: troposphere's is ``-isa.lapse_k_per_m``.
LAYER_GRADIENTS_K_PER_M: tuple[float, ...] = (0.0, 0.0010, 0.0028, 0.0, -0.0028, -0.0020)


def _gradients(isa: IsaConfig) -> tuple[float, ...]:
    return (-isa.lapse_k_per_m, *LAYER_GRADIENTS_K_PER_M)


@lru_cache(maxsize=16)
def layer_bases(isa: IsaConfig) -> tuple[tuple[float, float, float], ...]:
    """Base height (m), temperature (K) and pressure (Pa) of every layer.

    Args:
        isa: Reference values (layer 0's base).

    Returns:
        One ``(h_m, t_k, p_pa)`` per layer, ascending height.
    """
    out = [(0.0, isa.t0_k, isa.p0_pa)]
    g_over_r = isa.g_m_per_s2 / isa.r_j_per_kg_k
    grads = _gradients(isa)
    for i in range(1, len(LAYER_BASES_M)):
        h_b, t_b, p_b = out[-1]
        beta = grads[i - 1]
        dh = LAYER_BASES_M[i] - h_b
        t_top = t_b + beta * dh
        if beta == 0.0:
            p_top = p_b * float(np.exp(-g_over_r * dh / t_b))
        else:
            p_top = p_b * (t_top / t_b) ** (-g_over_r / beta)
        out.append((LAYER_BASES_M[i], t_top, p_top))
    return tuple(out)


def isa_altitude_m(pressure_pa: ArrayLike, isa: IsaConfig | None = None) -> NDArray[np.float64]:
    """Standard pressure altitude (m) of static pressures (Pa), to 86 km and beyond.

    Args:
        pressure_pa: Static pressure (Pa), > 0.
        isa: Reference values (standard ISA when None).

    Returns:
        Geopotential pressure altitude above the reference (m), float64. Pressures above
        the troposphere's base (below sea level) stay in layer 0.
    """
    isa = isa or IsaConfig()
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    p = np.asarray(pressure_pa, dtype=np.float64)
    # Layer 0: the paper's formula, as it always was (exact below 11 km).
    h = np.asarray((isa.t0_k / isa.lapse_k_per_m) * (1.0 - (p / isa.p0_pa) ** exponent))
    bases = layer_bases(isa)
    grads = _gradients(isa)
    r_over_g = isa.r_j_per_kg_k / isa.g_m_per_s2
    if not np.any(p < bases[1][2]):
        return np.asarray(h, dtype=np.float64)
    h = np.array(h, dtype=np.float64, copy=True)
    for i in range(1, len(bases)):
        h_b, t_b, p_b = bases[i]
        upper = bases[i + 1][2] if i + 1 < len(bases) else 0.0
        mask = (p < p_b) & (p >= upper) if i + 1 < len(bases) else p < p_b
        if not np.any(mask):
            continue
        ratio = p[mask] / p_b
        beta = grads[i]
        if beta == 0.0:
            h[mask] = h_b - r_over_g * t_b * np.log(ratio)
        else:
            h[mask] = h_b + (t_b / beta) * (ratio ** (-r_over_g * beta) - 1.0)
    return h


def isa_pressure_pa(altitude_m: ArrayLike, isa: IsaConfig | None = None) -> NDArray[np.float64]:
    """Static pressure (Pa) at standard pressure altitudes (m).

    The inverse of :func:`isa_altitude_m`.

    Args:
        altitude_m: Geopotential pressure altitude (m). The top layer (-2 K/km) reaches
            0 K near 178 km; above that the result is NaN.
        isa: Reference values (standard ISA when None).

    Returns:
        Pressure (Pa), float64.
    """
    isa = isa or IsaConfig()
    exponent = isa.r_j_per_kg_k * isa.lapse_k_per_m / isa.g_m_per_s2
    h = np.asarray(altitude_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        p = np.asarray(isa.p0_pa * (1.0 - h * isa.lapse_k_per_m / isa.t0_k) ** (1.0 / exponent))
    if not np.any(h > LAYER_BASES_M[1]):
        return np.asarray(p, dtype=np.float64)
    p = np.array(p, dtype=np.float64, copy=True)
    bases = layer_bases(isa)
    grads = _gradients(isa)
    g_over_r = isa.g_m_per_s2 / isa.r_j_per_kg_k
    for i in range(1, len(bases)):
        h_b, t_b, p_b = bases[i]
        mask = (h > h_b) & (h <= bases[i + 1][0]) if i + 1 < len(bases) else h > h_b
        if not np.any(mask):
            continue
        dh = h[mask] - h_b
        beta = grads[i]
        if beta == 0.0:
            p[mask] = p_b * np.exp(-g_over_r * dh / t_b)
        else:
            t = t_b + beta * dh
            with np.errstate(invalid="ignore"):
                p[mask] = np.where(t > 0, p_b * (np.abs(t) / t_b) ** (-g_over_r / beta), np.nan)
    return p
