"""The Zero-Scan-Back barometer/GPS filter (algorithm.md §2-3), pure numpy.

* :func:`zsb_filter` / :class:`ZsbFilter` / :func:`zsb_step`: the recursion over GPS epochs.
* :func:`run_zsb_filter` / :func:`run_imm_filter` / :func:`run_kf2_filter` /
  :func:`run_kf2_rts`: the same as :func:`zsb_filter` / :func:`imm_filter` /
  :func:`kf2_filter` / :func:`kf2_rts`, run by the compiled (numba) kernel when it loads,
  else by the numpy form (``kernel="auto" | "compiled" | "numpy"``; the choice is made in
  :mod:`.dispatch`).
* :func:`compensate`: the reference height of every baro sample from those estimates;
  :func:`fixes_for_rows`: the few fixes a slice of rows needs for it.
* :func:`grid_pinning_warning`: says when the transition prior pins the scale factor.
* :func:`zsb_smooth` / :func:`smooth_rows`: forward-backward smoothing (algorithm.md §4).
* :func:`kf2_filter` / :func:`kf2_rts` / :func:`kf2_rows`: two-state Kalman comparator.
* :func:`imm_filter` / :func:`imm_rows`: the reference [1] style IMM comparator (§5).

This package imports only numpy and the standard library, so it can be used, tested and
compiled alone; numba is imported only by the ``_compiled_*`` modules and only when a compiled
kernel is first used.
"""

from __future__ import annotations

from .compensate import RowEstimates, compensate, fixes_for_rows
from .dispatch import (
    KERNELS,
    compiled_status,
    estimator_of,
    resolve_kernel,
    run_imm_filter,
    run_kf2_filter,
    run_kf2_rts,
    run_zsb_filter,
)
from .imm import ImmOutput, imm_filter, imm_rows
from .kf2 import Kf2Output, kf2_filter, kf2_rows, kf2_rts
from .smoother import SmootherOutput, smooth_rows, zsb_smooth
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
    "KERNELS",
    "PINNING_SPACING_FACTOR",
    "FixInputs",
    "ImmOutput",
    "Kf2Output",
    "RowEstimates",
    "SmootherOutput",
    "ZsbFilter",
    "ZsbOutput",
    "ZsbParams",
    "ZsbState",
    "ZsbStep",
    "compensate",
    "compiled_status",
    "estimator_of",
    "fixes_for_rows",
    "grid_pinning_warning",
    "imm_filter",
    "imm_rows",
    "initial_state",
    "kf2_filter",
    "kf2_rows",
    "kf2_rts",
    "process_noise",
    "resolve_kernel",
    "run_imm_filter",
    "run_kf2_filter",
    "run_kf2_rts",
    "run_zsb_filter",
    "smooth_rows",
    "zsb_filter",
    "zsb_smooth",
    "zsb_step",
]
