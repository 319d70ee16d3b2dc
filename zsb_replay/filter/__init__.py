"""The Zero-Scan-Back barometer/GPS filter (algorithm.md §2-3), pure numpy.

* :func:`zsb_filter` / :class:`ZsbFilter` / :func:`zsb_step`: the recursion over GPS epochs.
* :func:`compensate`: the reference height of every baro sample from those estimates.
* :func:`grid_pinning_warning`: says when the transition prior pins the scale factor.

This package imports only numpy and the standard library, so it can be used, tested and
compiled alone.
"""

from __future__ import annotations

from .compensate import RowEstimates, compensate
from .zsb import (
    F64,
    PINNING_SPACING_FACTOR,
    FixInputs,
    ZsbFilter,
    ZsbOutput,
    ZsbParams,
    ZsbState,
    ZsbStep,
    grid_pinning_warning,
    initial_state,
    process_noise,
    zsb_filter,
    zsb_step,
)

__all__ = [
    "F64",
    "PINNING_SPACING_FACTOR",
    "FixInputs",
    "RowEstimates",
    "ZsbFilter",
    "ZsbOutput",
    "ZsbParams",
    "ZsbState",
    "ZsbStep",
    "compensate",
    "grid_pinning_warning",
    "initial_state",
    "process_noise",
    "zsb_filter",
    "zsb_step",
]
