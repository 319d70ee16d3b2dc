"""Horizontal distance between consecutive GPS fixes (for the process noise Q = q * dl)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["EARTH_RADIUS_M", "step_distances_m"]

#: Mean Earth radius (m), IUGG.
EARTH_RADIUS_M = 6_371_008.8


def step_distances_m(
    lat_deg: NDArray[np.float64], lon_deg: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Great-circle (haversine) distance from each fix to the previous fix with a position.

    Fixes without a position (NaN) get 0; the distance flown across them is counted at the
    next fix that has one, so no distance is lost.

    Args:
        lat_deg: Latitudes (deg), NaN where unknown.
        lon_deg: Longitudes (deg), NaN where unknown.

    Returns:
        Distances (m), same length; 0 for the first positioned fix and for fixes without
        a position.
    """
    out = np.zeros(lat_deg.shape[0], dtype=np.float64)
    known = np.flatnonzero(np.isfinite(lat_deg) & np.isfinite(lon_deg))
    if known.shape[0] < 2:
        return out
    lat = np.radians(lat_deg[known])
    lon = np.radians(lon_deg[known])
    dlat = lat[1:] - lat[:-1]
    dlon = lon[1:] - lon[:-1]
    h = np.sin(dlat / 2.0) ** 2 + np.cos(lat[1:]) * np.cos(lat[:-1]) * np.sin(dlon / 2.0) ** 2
    out[known[1:]] = 2.0 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))
    return out
