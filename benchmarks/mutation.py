"""Mutation testing of the core modules with mutmut, one module at a time (not in CI: slow).

    python benchmarks/mutation.py                    # every module of MODULES
    python benchmarks/mutation.py align smoother     # some of them
    python benchmarks/mutation.py --list             # the modules and their test selection
    python benchmarks/mutation.py --survivors align  # also print each surviving mutant's diff
    python benchmarks/mutation.py --recheck align    # survivors against the current tests

Each module runs in its own scratch copy of the repository (``/tmp/zsb-mutation/<module>``,
reused on the next run so finished mutants are not run again; ``--fresh`` starts over),
with a ``[tool.mutmut]`` section that mutates that module only and runs only the tests that
exercise it, with ``ZSB_REPLAY_KERNEL=numpy`` (the compiled kernels are not mutated: mutmut's
trampolines cannot enter numba code, and they are held to the numpy forms by their own tests).
It prints, per module: mutants, killed, survived, timeouts and other outcomes, and the score
killed / (killed + survived + timeouts) over the mutants that ran, then the survivors that
are not in EQUIVALENT (the list of mutants judged equivalent, each with its reason, is kept
in the README's "Mutation testing" section and in EQUIVALENT below).

``--recheck`` runs no mutmut: after a finished run, it copies the current tests into the
scratch copy and runs each survivor's module tests once with that mutant switched on
(``MUTANT_UNDER_TEST``, the switch mutmut's trampolines read), so tests written for the
survivors are checked without a full rerun (a change to the tests makes mutmut test every
mutant of the functions they cover again). It prints the survivors the tests now kill and
the score with them counted as killed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRATCH = Path(os.environ.get("ZSB_MUTATION_DIR", "/tmp/zsb-mutation"))


def _batch_tests(*names: str) -> list[str]:
    return [f"tests/test_batch.py::{n}" for n in names]


#: module name -> (file(s) to mutate, tests that exercise them)
MODULES: dict[str, tuple[str | list[str], list[str]]] = {
    "smoother": (
        "zsb_replay/filter/smoother.py",
        ["tests/test_filter_smoother_reference.py", "tests/test_filter_smoother.py"],
    ),
    "compensate": (
        "zsb_replay/filter/compensate.py",
        ["tests/test_filter_compensate.py", "tests/test_filter_kf2.py", "tests/test_filter_imm.py"],
    ),
    "zsb": (
        "zsb_replay/filter/zsb.py",
        ["tests/test_filter_zsb.py"],  # not test_filter_boundary: it reads the mutated imports
    ),
    "moving": ("zsb_replay/filter/moving.py", ["tests/test_filter_moving.py"]),
    "kf2": ("zsb_replay/filter/kf2.py", ["tests/test_filter_kf2.py"]),
    "rts": (
        "zsb_replay/filter/rts.py",
        ["tests/test_filter_smoother_reference.py", "tests/test_filter_smoother.py"],
    ),
    "outage": (
        "zsb_replay/filter/outage.py",
        ["tests/test_outage.py", "tests/test_validate.py", "tests/test_tune.py"],
    ),
    "tune": (
        "zsb_replay/filter/tune.py",
        [
            "tests/test_tune_parts.py",
            "tests/test_speed_term.py",
            "tests/test_tune.py",
            "tests/test_validate.py",
            "tests/test_outage.py",
        ],
    ),
    "imm": ("zsb_replay/filter/imm.py", ["tests/test_filter_imm.py"]),
    "align": (
        "zsb_replay/align.py",
        [
            "tests/test_align.py",
            "tests/test_align_edges.py",
            "tests/test_align_parts.py",
            "tests/test_align_counts.py",
            "tests/test_segments.py",
        ],
    ),
    "csv_reader": (
        # the reader and the parts it was split into (roles, sniffing, parsing, time)
        ["zsb_replay/readers/csv_reader.py", "zsb_replay/readers/_csv_*.py"],
        ["tests/test_csv_reader.py", "tests/test_csv_parts.py", "tests/test_csv_messages.py"],
    ),
    # The batch tests replay whole archives (test_batch.py alone takes 30-100 s): the batch
    # modules get the in-process tests that reach each function, not the CLI ones.
    "runner": (
        "zsb_replay/batch/runner.py",
        [
            "tests/test_batch_signals.py",
            *_batch_tests(
                "test_statuses_and_messages",
                "test_rerun_skips_everything_and_keeps_rows",
                "test_usage_errors",
                "test_outdir_that_no_batch_wrote_is_refused",
                "test_log_named_like_a_summary_file_is_an_error",
                "test_outputs_never_leave_outdir",
                "test_crash_is_recorded_and_the_rest_go_on",
                "test_ctrl_c_stops_workers_keeps_finished_and_leaves_no_temporaries",
                "test_junit_xml",
                "test_thresholds_fail_logs_and_are_rechecked_on_skip",
                "test_fail_on_warning",
                "test_outdir_inside_archive_is_skipped",
                "test_default_jobs_is_the_cores_this_process_may_use",
            ),
            "tests/test_batch_safety.py::test_repeated_sigterm_still_writes_the_summaries",
            "tests/test_batch_safety.py::test_a_log_stopped_after_its_commit_is_read_back_from_its_sidecar",
            "tests/test_batch_safety.py::test_stopped_log_leaves_no_parquet_without_its_sidecar",
        ],
    ),
    # Most of worker.py runs in the pool's processes, where mutmut sees no coverage: its
    # mutants without a test are run with ``--recheck --untested`` (a fresh pytest each).
    "worker": (
        "zsb_replay/batch/worker.py",
        [
            "tests/test_batch_worker_parts.py",
            *_batch_tests(
                "test_process_log_in_process_skip_logic",
                "test_statuses_and_messages",
                "test_summary_rows_use_summarize_figures",
                "test_outputs_mirror_the_archive_and_match_single_log_runs",
                "test_rerun_skips_everything_and_keeps_rows",
                "test_removed_output_is_rebuilt",
                "test_thresholds_fail_logs_and_are_rechecked_on_skip",
                "test_crash_is_recorded_and_the_rest_go_on",
                "test_cli_report_option",
                "test_cli_report_unavailable_fails_clearly",
            ),
            "tests/test_batch_safety.py::test_sidecar_is_removed_first_and_written_last",
            "tests/test_batch_safety.py::test_stopped_log_leaves_no_parquet_without_its_sidecar",
            "tests/test_batch_safety.py::test_a_log_stopped_after_its_commit_is_read_back_from_its_sidecar",
            "tests/test_batch_signals.py::test_worker_killed_mid_log_the_rest_go_on",
        ],
    ),
    "parquet": (
        "zsb_replay/output/parquet.py",
        [
            "tests/test_parquet_row_groups.py",
            "tests/test_parquet_columns.py",
            "tests/test_pipeline.py",
            "tests/test_segments.py",
        ],
    ),
}

#: Mutants judged equivalent (no test can tell them apart from the original), by name as
#: mutmut prints it, with the reason. Kept in step with the README.
EQUIVALENT: dict[str, str] = {
    "zsb_replay.filter.smoother.x_forward_states__mutmut_4": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_6": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_17": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_20": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_25": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_27": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x__transitions__mutmut_11": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x__transitions__mutmut_13": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x__transitions__mutmut_16": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x__transitions__mutmut_18": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_rts_gains__mutmut_3": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_rts_gains__mutmut_5": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_36": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_38": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_3": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_5": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_33": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_35": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_122": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_124": "numpy's default dtype (float64, int64 on Linux) or float64 inputs: the same array",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_18": "copy=True dropped: s_f is never written, and the smoothed arrays are a copy of it",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_21": "copy=True dropped: s_f is never written, and the smoothed arrays are a copy of it",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_22": "copy=True dropped: s_f is never written, and the smoothed arrays are a copy of it",
    "zsb_replay.filter.smoother.x_forward_states__mutmut_11": "and -> or: the moving form sets state_cov and gps_err_m together, the paper form neither",
    "zsb_replay.filter.smoother.x__transitions__mutmut_26": "phi and Q_e for the paper form: its e has zero mean and variance, so the gain's e row and column are 0",
    "zsb_replay.filter.smoother.x__transitions__mutmut_27": "phi and Q_e for the paper form: its e has zero mean and variance, so the gain's e row and column are 0",
    "zsb_replay.filter.smoother.x__transitions__mutmut_28": "share >= 0 / tau >= 0: gps_split itself gives phi = 0 and s_e^2 = 0 there",
    "zsb_replay.filter.smoother.x__transitions__mutmut_30": "share >= 0 / tau >= 0: gps_split itself gives phi = 0 and s_e^2 = 0 there",
    "zsb_replay.filter.smoother.x_rts_gains__mutmut_30": "swapaxes(p, 2, 2), no symmetrisation: P_pred is symmetric to rounding, far below 1e-12",
    "zsb_replay.filter.smoother.x_rts_gains__mutmut_34": "pinv's rcond 1e-13 -> numpy's 7e-16: differs only for a singular value between them, which no state has (Q_a > 0)",
    "zsb_replay.filter.smoother.x_rts_gains__mutmut_37": "pinv's rcond 1e-13 -> numpy's 7e-16: differs only for a singular value between them, which no state has (Q_a > 0)",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_17": "n >= 1 instead of n > 1: with one fix the backward loop is empty",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_44": "cut as float zeros: 0.0/1.0 test like False/True",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_46": "cut as float zeros: 0.0/1.0 test like False/True",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_85": "clip when diag <= 0 or < 1: np.maximum(diag, 0) changes only negative entries",
    "zsb_replay.filter.smoother.x_zsb_smooth__mutmut_86": "clip when diag <= 0 or < 1: np.maximum(diag, 0) changes only negative entries",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_101": "clip bounds of lo: lo matters only for inner rows (0 <= k <= n-2); outer rows are overwritten",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_102": "clip bounds of lo: lo matters only for inner rows (0 <= k <= n-2); outer rows are overwritten",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_107": "clip bounds of lo: lo matters only for inner rows (0 <= k <= n-2); outer rows are overwritten",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_108": "clip bounds of lo: lo matters only for inner rows (0 <= k <= n-2); outer rows are overwritten",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_132": "the division's where: lam of outer rows is never used, no row lies in a zero-length interval",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_134": "the division's where: lam of outer rows is never used, no row lies in a zero-length interval",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_135": "the division's where: lam of outer rows is never used, no row lies in a zero-length interval",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_139": "the clip of lam: a row inside interval k has t_k <= t_j < t_k+1, so lam is in [0, 1) already",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_140": "the clip of lam: a row inside interval k has t_k <= t_j < t_k+1, so lam is in [0, 1) already",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_145": "the clip of lam: a row inside interval k has t_k <= t_j < t_k+1, so lam is in [0, 1) already",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_220": "np.where(None, ...) for a, b, cov: at an outer row lo = hi = the end fix, so the interpolation is the held value",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_227": "np.where(None, ...) for a, b, cov: at an outer row lo = hi = the end fix, so the interpolation is the held value",
    "zsb_replay.filter.smoother.x_interpolate_rows__mutmut_234": "np.where(None, ...) for a, b, cov: at an outer row lo = hi = the end fix, so the interpolation is the held value",
    "zsb_replay.filter.kf2.x__empty_output__mutmut_17": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x__empty_output__mutmut_19": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x_kf2_prior__mutmut_32": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x_kf2_prior__mutmut_34": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x_kf2_prior__mutmut_36": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_41": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.kf2.x_kf2_prior__mutmut_29": "b0 = None without fixes: None in a float64 array is NaN",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_16": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_17": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_18": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_21": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_22": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.kf2.x__smoother_gain__mutmut_25": "the threshold between the 2x2 inverse and the pseudo-inverse: both are P_pred^-1 whenever det > 0; it only picks the safer formula near singular",
    "zsb_replay.filter.compensate.x__last_speed_m_per_s__mutmut_14": "-2 for -1 as the no-interval marker: only its sign is tested (last >= 0)",
    "zsb_replay.filter.compensate.x__last_speed_m_per_s__mutmut_17": "maximum.accumulate of an empty array is the empty array",
    "zsb_replay.filter.compensate.x__last_speed_m_per_s__mutmut_21": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.compensate.x__last_speed_m_per_s__mutmut_23": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.compensate.x_check_row_inputs__mutmut_44": "n >= 1: one fix has no pair to be decreasing",
    "zsb_replay.filter.compensate.x_hold_rows__mutmut_30": "numpy's default integer dtype (int64 on Linux): the same array",
    "zsb_replay.filter.compensate.x_hold_rows__mutmut_32": "numpy's default integer dtype (int64 on Linux): the same array",
    "zsb_replay.filter.compensate.x_hold_rows__mutmut_67": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.compensate.x_hold_rows__mutmut_69": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.xǁZsbParamsǁmake_grid__mutmut_7": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.xǁZsbParamsǁmake_grid__mutmut_9": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.xǁZsbParamsǁmake_grid__mutmut_16": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.xǁZsbParamsǁmake_grid__mutmut_20": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.x_zsb_step__mutmut_38": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.x_zsb_step__mutmut_40": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.zsb.x_zsb_step__mutmut_64": "alpha[:] = None: None in a float64 array is NaN",
    "zsb_replay.filter.zsb.xǁZsbParamsǁ__post_init____mutmut_7": "copy=True dropped: np.array copies by default",
    "zsb_replay.filter.zsb.xǁZsbParamsǁ__post_init____mutmut_23": "the order check for one candidate too: np.diff is empty and np.all([]) is True",
    "zsb_replay.filter.zsb.x_process_noise__mutmut_4": "the intervals' dtype: the product with a float parameter is float64 whatever it is",
    "zsb_replay.filter.zsb.x_process_noise__mutmut_6": "the intervals' dtype: the product with a float parameter is float64 whatever it is",
    "zsb_replay.filter.zsb.x_process_noise__mutmut_9": "the intervals' dtype: the product with a float parameter is float64 whatever it is",
    "zsb_replay.filter.zsb.x_process_noise__mutmut_11": "the intervals' dtype: the product with a float parameter is float64 whatever it is",
    "zsb_replay.filter.zsb.x__epoch__mutmut_59": "-log(Q_a) for +log(Q_a): a term common to every hypothesis, it cancels in the normalisation",
    "zsb_replay.filter.zsb.x__epoch__mutmut_64": "no NaN guard: log_w is never NaN (S > 0 and finite inputs are checked; an overflowing term only makes it -inf)",
    "zsb_replay.filter.zsb.x__epoch__mutmut_71": "NaN mapped to +inf: log_w is never NaN (S > 0 and finite inputs are checked; an overflowing term only makes it -inf)",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_14": "numpy's default dtype (float64) for np.empty: the same array",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_16": "numpy's default dtype (float64) for np.empty: the same array",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_19": "numpy's default dtype (float64) for np.empty: the same array",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_21": "numpy's default dtype (float64) for np.empty: the same array",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_36": "gating also at nis_gate 0: _gate itself tests gate > 0, so no fix is gated",
    "zsb_replay.filter.zsb.x_zsb_filter__mutmut_80": "alpha[k] = None: None in a float64 array is NaN",
    "zsb_replay.filter.zsb.x_grid_pinning_warning__mutmut_3": "Q_a's dtype: np.maximum(q, 0.0) and np.sqrt give float64 whatever it is",
    "zsb_replay.filter.zsb.x_grid_pinning_warning__mutmut_5": "Q_a's dtype: np.maximum(q, 0.0) and np.sqrt give float64 whatever it is",
    "zsb_replay.filter.outage.x_bridge_heights__mutmut_103": "causal=None for the KF2 RTS rows: None is False, the value given",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_46": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_48": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_52": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_54": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_57": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_59": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_62": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_64": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_50": "the state arrays before the first fix as None: the first fix sets b, P and mu without reading them",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_55": "the state arrays before the first fix as None: the first fix sets b, P and mu without reading them",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_60": "the state arrays before the first fix as None: the first fix sets b, P and mu without reading them",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_108": "Q_a = 0 through the transition branch: T is then the identity, and the mixing gives mu, b and P back (to rounding)",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_111": "no transition-matrix cache: T recomputed at every fix, the same matrix",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_112": "the cache looked up by None: never found, T recomputed, the same matrix",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_114": "the cache evicts one entry later: only its size changes",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_136": "2.0 for 1.0 where c = 0: those entries are replaced by np.where(reach, ..., b or P)",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_166": "einsum subscripts in capitals: the same contraction",
    "zsb_replay.filter.tune.xǁThetaǁwith_unit__mutmut_11": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.xǁThetaǁwith_unit__mutmut_14": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.xǁThetaǁwith_unit__mutmut_15": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.x__bound_warnings__mutmut_4": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.x__bound_warnings__mutmut_7": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.x__bound_warnings__mutmut_9": "zip's strict changes nothing: u is to_unit(names) or a search point of that size",
    "zsb_replay.filter.tune.x__bound_warnings__mutmut_11": "a component on a bound sits on it exactly (u = 0 or 1, clipped there): never at 1e-9 itself",
    "zsb_replay.filter.tune.x__bound_warnings__mutmut_12": "a component on a bound sits on it exactly (u = 0 or 1, clipped there): never at 1e-9 itself",
    "zsb_replay.filter.tune.x_compass_search__mutmut_83": "a point on a bound sits on it exactly (u = 0 or 1, clipped there): never at 1e-9 itself",
    "zsb_replay.filter.tune.x_compass_search__mutmut_84": "a point on a bound sits on it exactly (u = 0 or 1, clipped there): never at 1e-9 itself",
    "zsb_replay.filter.tune.x_compass_search__mutmut_19": "the start is float64 already (to_unit): the same array",
    "zsb_replay.filter.tune.x_compass_search__mutmut_21": "the start is float64 already (to_unit): the same array",
    "zsb_replay.filter.tune.x_compass_search__mutmut_34": "improved = None: None is False",
    "zsb_replay.filter.tune.x_cv_windows__mutmut_26": "the index floor(q (n - 1)) lies in [0, n - 2] already (0 < q < 1)",
    "zsb_replay.filter.tune.x_cv_windows__mutmut_27": "the index floor(q (n - 1)) lies in [0, n - 2] already (0 < q < 1)",
    "zsb_replay.filter.tune.x_cv_windows__mutmut_36": "the index floor(q (n - 1)) lies in [0, n - 2] already (0 < q < 1)",
    "zsb_replay.filter.tune.x_cv_windows__mutmut_37": "the index floor(q (n - 1)) lies in [0, n - 2] already (0 < q < 1)",
    "zsb_replay.filter.tune.x_fit_moments__mutmut_5": "x + h0 for x - h0: a constant shift of the regressor, absorbed by the fit's intercept",
    "zsb_replay.filter.tune.x_fit_moments__mutmut_7": "GPS + baro for GPS - baro: they differ by 2 baro, linear in the regressor and removed by the fit",
    "zsb_replay.filter.tune.x_fit_moments__mutmut_16": "rcond=None dropped: numpy's default is None",
    "zsb_replay.filter.tune.x_fit_moments__mutmut_33": "span >= 6 dt for >: with >= 50 fixes at least 25 intervals are >= the median one, so the span exceeds 24 of them",
    "zsb_replay.filter.tune.x_fit_moments__mutmut_35": "span > 7 dt for 6 dt: with >= 50 fixes at least 25 intervals are >= the median one, so the span exceeds 24 of them",
    "zsb_replay.filter.tune.x_cv_rms_folds__mutmut_23": "every estimator run instead of the smoother only: the same smoothed heights, more work",
    "zsb_replay.filter.tune.x_delay_start__mutmut_17": "vv >= 0 for > 0: vv = 0 then fails the RMS test that follows, the same return",
    "zsb_replay.filter.tune.x_tune__mutmut_287": "the label without a finite candidate is read only by the tests against 'ml' and 'moments' that follow",
    "zsb_replay.filter.tune.x_tune__mutmut_288": "the label without a finite candidate is read only by the tests against 'ml' and 'moments' that follow",
    "zsb_replay.filter.tune.x_tune__mutmut_289": "the label without a finite candidate is read only by the tests against 'ml' and 'moments' that follow",
    "zsb_replay.filter.tune.x_tune__mutmut_292": "min over the (score, label, theta) tuples: the labels' order (default, midpoint, ml, moments) is alphabetical, so a tie goes the same way",
    "zsb_replay.filter.tune.x_tune__mutmut_294": "min over the (score, label, theta) tuples: the labels' order (default, midpoint, ml, moments) is alphabetical, so a tie goes the same way",
    "zsb_replay.filter.tune.x_tune__mutmut_300": "the .get default is read only for midpoint and moments, whose loglik is computed next",
    "zsb_replay.filter.tune.x_tune__mutmut_302": "the .get default is read only for midpoint and moments, whose loglik is computed next",
    "zsb_replay.filter.tune.x_tune__mutmut_116": "the unmeasured speed estimate's blocks are never read (only its coefficient and error go to the result)",
    "zsb_replay.filter.tune.x_tune__mutmut_121": "the unmeasured speed estimate's blocks are never read (only its coefficient and error go to the result)",
    "zsb_replay.filter.tune.x_delay_estimate__mutmut_34": "+y for -y: only the blocks' spread (np.std) is used, and std(-x) = std(x)",
    "zsb_replay.filter.tune.x__block_spread__mutmut_25": "xx >= 0 for > 0: a block with xx = 0 has an RMS of 0 and fails the RMS test that follows (min_rms > 0)",
    "zsb_replay.filter.tune.x__block_spread__mutmut_27": "moving[moving] = x for &= x: moving[moving] is all True, so True & x is x",
    "zsb_replay.filter.tune.x_speed_estimate__mutmut_41": "lstsq without rcond=None: None is NumPy 2's default",
    "zsb_replay.filter.tune.xǁTuneDataǁdecimated__mutmut_35": "the smoothed baro not handed on: TuneData recomputes it from the same rows, the same values",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_16": "numpy's default dtype: loglik is float64 already",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_19": "numpy's default dtype: loglik is float64 already",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_17": "copy=None: a view of the output's loglik, written only here and the output is not read after",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_20": "copy=True dropped: np.array copies by default",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_21": "copy=False: a view of the output's loglik, written only here and the output is not read after",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_43": "used[0] = None: None is False in a bool array",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_23": "the moving form's output always carries its gated mask: the branch for None is never taken",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_25": "the moving form's output always carries its gated mask: the branch for None is never taken",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_26": "the moving form's output always carries its gated mask: the branch for None is never taken",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_27": "the moving form's output always carries its gated mask: the branch for None is never taken",
    "zsb_replay.filter.tune.x_likelihood_and_nis__mutmut_28": "the moving form's output always carries its gated mask: the branch for None is never taken",
    "zsb_replay.filter.rts.x_rts_backward__mutmut_40": "the clip also entered at diag == 0: np.maximum(diag, 0) changes only negative entries",
    "zsb_replay.filter.rts.x_rts_backward__mutmut_41": "the clip also entered at diag < 1: np.maximum(diag, 0) changes only negative entries",
    "zsb_replay.align.xǁAlignedFlightǁrow_gps_between__mutmut_8": "side='left' dropped: numpy's searchsorted defaults to 'left'",
    "zsb_replay.align.xǁAlignedFlightǁrow_gps_between__mutmut_23": "rows[:+1]: marks more fixes of a shared row, assigned in order, so the last fix still wins",
    "zsb_replay.align.x_time_outliers__mutmut_62": "a float64 mask: stored into the bool out array, the same entries",
    "zsb_replay.align.x_time_outliers__mutmut_64": "a float64 mask: stored into the bool out array, the same entries",
    "zsb_replay.align.x__spike_candidates__mutmut_5": "t - t[1] for t - t[0]: a common shift, the gaps are the same",
    "zsb_replay.align.x__spike_candidates__mutmut_13": "blocks of one row: each with its neighbour rows, the same candidates",
    "zsb_replay.align.x__spike_candidates__mutmut_27": "two neighbour rows before a block instead of one: the block's rows see the same gaps",
    "zsb_replay.align.x__spike_candidates__mutmut_34": "two neighbour rows after a block instead of one: the block's rows see the same gaps",
    "zsb_replay.align.x__spike_candidates__mutmut_37": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x__spike_candidates__mutmut_38": "t + t0 for t - t0: the offset cancels in the gaps (float64 rounding of 3.4e18 ns: 512 ns)",
    "zsb_replay.align.x__spike_candidates__mutmut_75": "far[:-1] = for |=: far is all False before",
    "zsb_replay.align.x__spike_candidates__mutmut_95": "a longer slice of allowed: indexed by hit, which lies inside the block",
    "zsb_replay.align.x__clean_baro__mutmut_39": "factor != 2.0: the only factor that is not converted then is 1.0 (Pa), and x 1.0 is the same",
    "zsb_replay.align.x__clean_baro__mutmut_41": "errstate invalid: a finite factor times any float sets no invalid flag (NaN stays NaN quietly)",
    "zsb_replay.align.x__clean_baro__mutmut_43": "errstate invalid: a finite factor times any float sets no invalid flag (NaN stays NaN quietly)",
    "zsb_replay.align.x__clean_baro__mutmut_176": "errstate invalid: comparisons with NaN set no invalid flag",
    "zsb_replay.align.x__clean_baro__mutmut_201": "from_pressure=None: tested for truth, None is False",
    "zsb_replay.align.x__clean_baro__mutmut_208": "errstate invalid: comparisons with NaN set no invalid flag",
    "zsb_replay.align.x__clean_baro__mutmut_254": "no valid sample means some were rejected: baro_rejected is there",
    "zsb_replay.align.x__clean_baro__mutmut_256": "no valid sample means some were rejected: baro_rejected is there",
    "zsb_replay.align.x__clean_baro__mutmut_280": "n_bad > 0 means some were rejected: baro_rejected is there",
    "zsb_replay.align.x__clean_baro__mutmut_282": "n_bad > 0 means some were rejected: baro_rejected is there",
    "zsb_replay.align.x_align__mutmut_34": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x_align__mutmut_237": "side='left' dropped: numpy's searchsorted defaults to 'left'",
    "zsb_replay.align.x_align__mutmut_266": "clip's lower bound None: row 0 is a fix before the baro or exactly on its first stamp, both decided without the span",
    "zsb_replay.align.x_align__mutmut_277": "clip's lower bound None: searchsorted never returns below 0",
    "zsb_replay.align.x_align__mutmut_428": "a float64 mask of zeros: np.where reads 0.0 as False, count_nonzero counts none",
    "zsb_replay.align.x_align__mutmut_430": "a float64 mask of zeros: np.where reads 0.0 as False, count_nonzero counts none",
    "zsb_replay.align.x_align__mutmut_456": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x_align__mutmut_512": "k > 1 or True: with one fix the comparison of no pairs counts 0",
    "zsb_replay.align.x_align__mutmut_519": "k >= 1: with one fix the comparison of no pairs counts 0",
    "zsb_replay.align.x_align__mutmut_539": "datum if relative or True: the datum is 0.0 when the baro is not relative",
    "zsb_replay.align.xǁAlignedFlightǁsegment_bounds__mutmut_15": "fix_segment is always row_segment[fix_row] (align and segment() build it so)",
    "zsb_replay.align.x__sort_dedupe__mutmut_5": "n > 1 or True: with 0 or 1 sample there is no pair to be out of order, the count is 0",
    "zsb_replay.align.x__sort_dedupe__mutmut_12": "n >= 1: with 1 sample there is no pair to be out of order, the count is 0",
    "zsb_replay.align.x__sort_dedupe__mutmut_21": "numpy reads the sort kind case-insensitively: 'STABLE' is 'stable'",
    "zsb_replay.align.x__sort_dedupe__mutmut_26": "n >= 1: one sample shares no stamp",
    "zsb_replay.align.x__sort_dedupe__mutmut_65": "keep[...] = None: None is False in a bool array",
    "zsb_replay.align.x__aux_window__mutmut_30": "hi above 2**63 - 1: no int64 stamp is above it",
    "zsb_replay.align.x__aux_window__mutmut_32": "hi above 2**63 - 1: no int64 stamp is above it",
    "zsb_replay.align.x__aux_window__mutmut_33": "hi above 2**63 - 1: no int64 stamp is above it",
    "zsb_replay.align.x__aux_to_rows__mutmut_14": "numpy reads the sort kind case-insensitively: 'STABLE' is 'stable'",
    "zsb_replay.align.x__aux_to_rows__mutmut_16": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x__aux_to_rows__mutmut_23": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x__aux_to_rows__mutmut_59": "np.where(..., None): None becomes NaN in the float64 result",
    "zsb_replay.align.x__aux_to_rows__mutmut_66": "clip(idx, None, None): the rows with idx < 0 are masked by the where",
    "zsb_replay.align.x__aux_to_rows__mutmut_72": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x__aux_to_rows__mutmut_74": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x_row_segments__mutmut_8": "rows >= 1: one row has no gap",
    "zsb_replay.align.x_row_segments__mutmut_13": "cumsum's dtype: the result is stored in the int32 array anyway",
    "zsb_replay.align.x_row_segments__mutmut_15": "cumsum's dtype: the result is stored in the int32 array anyway",
    "zsb_replay.align.x__relative_baro_datum__mutmut_12": "slice(None, k) is slice(0, k)",
    "zsb_replay.align.x__relative_baro_datum__mutmut_14": "slice(k) is slice(0, k)",
    "zsb_replay.align.x_time_outliers__mutmut_9": "n <= 3: three stamps never break (100 times the median gap exceeds the larger of two)",
    "zsb_replay.align.x_time_outliers__mutmut_10": "n < 4: three stamps never break (100 times the median gap exceeds the larger of two)",
    "zsb_replay.align.x_time_outliers__mutmut_13": "unstable sort: equal stamps fall in one cluster, so their order changes no mask entry",
    "zsb_replay.align.x_time_outliers__mutmut_15": "unstable sort: equal stamps fall in one cluster, so their order changes no mask entry",
    "zsb_replay.align.x_time_outliers__mutmut_17": "numpy reads the sort kind case-insensitively: 'STABLE' is 'stable'",
    "zsb_replay.align.x_time_outliers__mutmut_19": "numpy's default dtype (float64): the same array",
    "zsb_replay.align.x_time_outliers__mutmut_31": "a 1 ns period without gaps: 100 ns is below the 60 s floor, as 0 is",
    "zsb_replay.align.x_time_outliers__mutmut_68": "zip's strict: starts and ends always have the same length",
    "zsb_replay.align.x_time_outliers__mutmut_71": "zip's strict: starts and ends always have the same length",
    "zsb_replay.align.x_time_outliers__mutmut_72": "zip's strict: starts and ends always have the same length",
    "zsb_replay.align.x__count_reject__mutmut_11": "no stream counts one reason twice (the baro's two 'nan' counts are in exclusive branches)",
    "zsb_replay.filter.moving.x__initial_mean_cov__mutmut_16": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.moving.x__initial_mean_cov__mutmut_18": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.moving.x__initial_mean_cov__mutmut_21": "numpy's default dtype (float64) for float inputs: the same array",
    "zsb_replay.filter.moving.x__update__mutmut_14": "sqrt(Saa) for Saa <= 0: Saa is a sum of w da^2 plus Q_a >= 0, and sqrt(0) is 0",
    "zsb_replay.filter.moving.x__update__mutmut_16": "Saa >= 0 for > 0: sqrt(0) is the 0 of the else branch",
    "zsb_replay.filter.moving.x__update__mutmut_63": "beta = 1 when Saa = 0: then Sab = Sae = 0 (a PSD covariance) and every a_i - a0 is 0",
    "zsb_replay.filter.moving.x__update__mutmut_38": "a_i >= -1 for > -1: ZsbParams needs a_min > -1, and a node below a_min is outside anyway",
    "zsb_replay.filter.moving.x__update__mutmut_40": "a_i > -2 for > -1: ZsbParams needs a_min > -1, and a node below a_min is outside anyway",
    "zsb_replay.filter.moving.x__update__mutmut_220": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x__update__mutmut_222": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_2": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_4": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_7": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_9": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_13": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_15": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_17": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_19": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_21": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_23": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_25": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_27": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_29": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_31": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_33": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_buffers__mutmut_35": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.moving.x_moving_step__mutmut_34": "from_fix=None at the first fix: tested for truth (from_fix or b_init_m is None), None is False",
    "zsb_replay.filter.moving.x_moving_step__mutmut_93": "the gated run kept to max(R, 2) fixes, not max(R, 1): the same for R >= 2; R = 1 re-acquires at its first gated fix, R = 0 never reads the run",
    "zsb_replay.batch.worker.x__skipped__mutmut_50": "a default for the sidecar's warnings: _read_sidecar returns None unless they are a list",
    "zsb_replay.batch.worker.x__skipped__mutmut_52": "a default for the sidecar's warnings: _read_sidecar returns None unless they are a list",
    "zsb_replay.batch.worker.x_committed_outcome__mutmut_88": "a default for the sidecar's warnings: _read_sidecar returns None unless they are a list",
    "zsb_replay.batch.worker.x_committed_outcome__mutmut_90": "a default for the sidecar's warnings: _read_sidecar returns None unless they are a list",
    "zsb_replay.batch.worker.x_committed_outcome__mutmut_43": "figures tested for a dict or True: _read_sidecar returns None unless they are a dict",
    "zsb_replay.filter.imm.x_prior_a_var__mutmut_6": "getattr without the None default: ZsbParams always has p_a_init",
    "zsb_replay.batch.runner.xǁProcessPoolǁ_collect_finished__mutmut_4": "break at a busy worker with nothing sent: close() collects again after every worker is stopped, when no pipe is without data or EOF",
    "zsb_replay.batch.runner.x__pool_worker__mutmut_6": "propagate = None: tested for truth, None is False",
    "zsb_replay.batch.runner.x__pool_worker__mutmut_7": "propagate = True: _captured sets it False around every task, and the worker logs nothing outside one",
    "zsb_replay.batch.worker.x__replay__mutmut_67": "a default for the output metadata's source: pipeline.run always writes it",
    "zsb_replay.batch.worker.x__replay__mutmut_69": "a default for the output metadata's source: pipeline.run always writes it",
    "zsb_replay.batch.worker.x__replay__mutmut_47": "every column read instead of those summarize needs: the same summary, read with more I/O",
    "zsb_replay.batch.worker.x__replay__mutmut_49": "every column read instead of those summarize needs: the same summary, read with more I/O",
    "zsb_replay.batch.worker.x__read_sidecar__mutmut_5": "encoding=None: the locale's, UTF-8 here (and in the C locale, PEP 538/540)",
    "zsb_replay.batch.worker.x__read_sidecar__mutmut_7": "'UTF-8' for 'utf-8': the same codec",
    "zsb_replay.batch.worker.x__write_sidecar__mutmut_5": "allow_nan=None: tested for truth, None is False",
    "zsb_replay.batch.worker.x__process__mutmut_30": "wall_s dropped: LogOutcome's default is 0.0, the value given",
    "zsb_replay.batch.worker.x__process__mutmut_57": "size '' when the log cannot be stat'ed: it cannot be hashed then either, and without a hash no sidecar is written",
    "zsb_replay.batch.worker.x__write_sidecar__mutmut_21": "encoding=None: the locale's, UTF-8 here (and in the C locale, PEP 538/540)",
    "zsb_replay.batch.worker.x__write_sidecar__mutmut_23": "no encoding: the locale's, UTF-8 here (and in the C locale, PEP 538/540)",
    "zsb_replay.batch.worker.x__write_sidecar__mutmut_27": "'UTF-8' for 'utf-8': the same codec",
    "zsb_replay.filter.imm.x_transition_matrix__mutmut_6": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_transition_matrix__mutmut_8": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_21": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_23": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_26": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_28": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_31": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_33": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_36": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_38": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_41": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_imm_filter__mutmut_43": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x__erfc_nonneg__mutmut_3": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x__erfc_nonneg__mutmut_5": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x__erfc_nonneg__mutmut_7": "x <= ERFC_ZERO: erfc(27.5) is 0.0 in float64 already, the value out holds",
    "zsb_replay.filter.imm.x_cell_masses__mutmut_8": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_cell_masses__mutmut_10": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_cell_masses__mutmut_18": "searchsorted without side: numpy's default side is 'left'",
    "zsb_replay.filter.imm.x__masses__mutmut_2": "another of the three cell formulas for cells with an edge within 1 of the mean (or on it): the same mass there, to 1.7e-16 (erfc(-x) = 2 - erfc(x)); the choice only keeps far-tail cells precise",
    "zsb_replay.filter.imm.x__masses__mutmut_3": "another of the three cell formulas for cells with an edge within 1 of the mean (or on it): the same mass there, to 1.7e-16 (erfc(-x) = 2 - erfc(x)); the choice only keeps far-tail cells precise",
    "zsb_replay.filter.imm.x__masses__mutmut_5": "another of the three cell formulas for cells with an edge within 1 of the mean (or on it): the same mass there, to 1.7e-16 (erfc(-x) = 2 - erfc(x)); the choice only keeps far-tail cells precise",
    "zsb_replay.filter.imm.x__masses__mutmut_6": "another of the three cell formulas for cells with an edge within 1 of the mean (or on it): the same mass there, to 1.7e-16 (erfc(-x) = 2 - erfc(x)); the choice only keeps far-tail cells precise",
    "zsb_replay.filter.imm.x__masses__mutmut_12": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x__masses__mutmut_14": "numpy's default dtype (float64): the same array",
    "zsb_replay.filter.imm.x_transition_matrix__mutmut_3": "q_a >= 0 for > 0: Q_a = 0 puts every edge at +-inf, the same identity (and imm_filter never asks for it)",
    "zsb_replay.readers._csv_parse.x__line_layout__mutmut_44": "starts as float64: no caller reads starts (widest_row and _padded_bytes take the ends and counts)",
    "zsb_replay.readers._csv_parse.x__line_layout__mutmut_54": "CR test of an empty line (>=): the byte before it is the newline ending the line before, never a CR",
    "zsb_replay.output.parquet.x_read_output__mutmut_15": "memory_map dropped: the same schema, read with more copying",
    "zsb_replay.output.parquet.x_read_output__mutmut_16": "memory_map=False: the same schema, read with more copying",
    "zsb_replay.output.parquet.x_read_output__mutmut_27": "memory_map dropped: the same table, read with more copying",
    "zsb_replay.output.parquet.x_read_output__mutmut_29": "memory_map=False: the same table, read with more copying",
    "zsb_replay.output.parquet.x__per_row__mutmut_3": "numpy's default dtype (float64): the same array",
    "zsb_replay.output.parquet.x__per_row__mutmut_5": "numpy's default dtype (float64): the same array",
    "zsb_replay.output.parquet.x__per_row__mutmut_12": "None stored in a float64 array is NaN",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_13": "lo = 0 for the first fix shown: a taller per-fix block, indexed from 0, the same rows",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_16": "lo = 1 without a fix shown: k is 0 then, every row takes the null pad row",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_24": "k = 1 without a fix shown: every row still takes the null pad row (local = k, usable False)",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_43": "m or True: m >= 1 always (a grid of at least one node)",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_47": "else False: m >= 1 always, the else is never taken",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_67": "reshape(None) keeps the (n, m) shape: from_numpy takes the same contiguous buffer",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_69": "reshape(-2): numpy reads any negative size as the unknown one",
    "zsb_replay.output.parquet.x__alpha_column__mutmut_88": "null_count dropped: pyarrow counts the validity bitmap's nulls itself",
    "zsb_replay.output.parquet.x_build_table__mutmut_8": "stop None passed on: slice(start, None) is slice(start, n_rows)",
    "zsb_replay.output.parquet.x_build_table__mutmut_17": "row_fix recomputed for the slice: the same values as the given one sliced",
    "zsb_replay.output.parquet.x_build_table__mutmut_36": "np.full(n, None) for the absent pressure: the float column reads None as null, like NaN",
    "zsb_replay.output.parquet.x_build_table__mutmut_46": "numpy's default dtype for int64 stamps: the same array",
    "zsb_replay.output.parquet.x_build_table__mutmut_48": "numpy's default dtype for int64 stamps: the same array",
    "zsb_replay.output.parquet.x_build_table__mutmut_68": "nullable=None: tested for truth, None is False",
    "zsb_replay.output.parquet.x_build_table__mutmut_72": "numpy's default dtype (float64): the same array",
    "zsb_replay.output.parquet.x_build_table__mutmut_75": "t_s nullable: it never holds NaN, so no null; Arrow equality ignores an all-valid bitmap",
    "zsb_replay.output.parquet.x_build_table__mutmut_79": "nullable=None: tested for truth, None is False",
    "zsb_replay.output.parquet.x_build_table__mutmut_82": "baro_alt_m nullable: aligned baro altitudes are never NaN",
    "zsb_replay.output.parquet.x_build_table__mutmut_138": "cov_ab_m is never None for the ZSB's rows (both forms fill it)",
    "zsb_replay.output.parquet.x_build_table__mutmut_140": "the None branch for cov_ab_m is never taken (both forms fill it)",
    "zsb_replay.output.parquet.x_build_table__mutmut_141": "the None branch for cov_ab_m is never taken (both forms fill it)",
    "zsb_replay.output.parquet.x_build_table__mutmut_142": "the None branch for cov_ab_m is never taken (both forms fill it)",
    "zsb_replay.output.parquet.x_build_table__mutmut_143": "the None branch for cov_ab_m is never taken (both forms fill it)",
    "zsb_replay.output.parquet.x_build_table__mutmut_233": "numpy's default dtype: row_segment is int32 already",
    "zsb_replay.output.parquet.x_build_table__mutmut_235": "numpy's default dtype: row_segment is int32 already",
    "zsb_replay.output.parquet.x__metadata_json__mutmut_2": "allow_nan=None: None is False",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_15": "bounds or [1]: only for n = 0, where bounds[1:] is empty either way",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_18": "start None: slice(None, stop) is slice(0, stop)",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_20": "meta=None: build_table then encodes the same metadata itself",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_24": "meta dropped: build_table then encodes the same metadata itself",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_85": "meta=None: build_table then encodes the same metadata itself (per row group)",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_89": "meta dropped: build_table then encodes the same metadata itself (per row group)",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_35": "no float32 column is written ('float' never matches): the float64 columns still split",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_36": "no float32 column is written ('float' never matches): the float64 columns still split",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_49": "write_statistics=None: pyarrow's default writes statistics",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_55": "write_statistics dropped: pyarrow's default writes statistics",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_57": "compression='ZSTD': pyarrow reads the codec name case-insensitively",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_60": "more pool threads: each group waits for the one before (pending.result()), one write at a time",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_61": "the pool threads' name: not observable in the file",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_62": "more pool threads: each group waits for the one before (pending.result()), one write at a time",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_63": "the pool threads' name: not observable in the file",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_64": "two pool threads: each group waits for the one before (pending.result()), one write at a time",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_65": "the pool threads' name: not observable in the file",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_66": "the pool threads' name: not observable in the file",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_70": "row_group_size None: each table written is at most ROW_GROUP_ROWS rows, one group either way",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_73": "row_group_size dropped: each table written is at most ROW_GROUP_ROWS rows, one group either way",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_93": "row_group_size None: each table written is at most ROW_GROUP_ROWS rows, one group either way",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_96": "row_group_size dropped: each table written is at most ROW_GROUP_ROWS rows, one group either way",
    "zsb_replay.readers._csv_time.x_interpolate_untimed__mutmut_11": "numpy's default dtype (float64): the same array",
    "zsb_replay.readers._csv_time.x_interpolate_untimed__mutmut_27": "steps >= 1: a pair of adjacent timed rows has no row to fill",
    "zsb_replay.readers._csv_time.x_interpolate_untimed__mutmut_31": "typical < 0: with a typical period of 0 every gap is skipped by the next two tests anyway",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_31": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_32": "null_scalar(None): a null of null type, which pc.if_else casts to the string null",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_45": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_51": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_58": "nulls of null type: read as all-NaN floats, the same invalid stamps",
    "zsb_replay.readers._csv_time.x_to_time_ns__mutmut_60": "nulls of null type: read as all-NaN floats, the same invalid stamps",
    "zsb_replay.readers._csv_time.x__parse_text_times__mutmut_12": "zero_copy_only=None: None is False",
    "zsb_replay.readers._csv_time.x__parse_text_times__mutmut_43": "numpy's default dtype: isna() is bool already",
    "zsb_replay.readers._csv_time.x__parse_text_times__mutmut_45": "numpy's default dtype: isna() is bool already",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_6": "a second naive cast: the mixed path after it casts the zoned cells as UTC, the same result",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_8": "a second naive cast: the mixed path after it casts the zoned cells as UTC, the same result",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_11": "an unknown zone name: the cast fails, the mixed path gives the same result",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_12": "'utc': the same zone",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_18": "break for continue: the mixed path after the loop gives the same result as the UTC cast",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_19": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_20": "null_scalar(None): a null of null type, which pc.if_else casts to the string null",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_24": "ignore_case: a lowercase 'z' zone parses neither way (pandas then reads it as not a time)",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_27": "ignore_case: a lowercase 'z' zone parses neither way (pandas then reads it as not a time)",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_28": "ignore_case: a lowercase 'z' zone parses neither way (pandas then reads it as not a time)",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_35": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_50": "None for the null string scalar: pc.if_else takes None as null",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_60": "an unknown zone name: the cast fails, pandas gives the same result",
    "zsb_replay.readers._csv_time.x__iso_times__mutmut_61": "'utc': the same zone",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_1": "errors=None: Arrow's strptime never raises here with error_is_null (it returns nulls)",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_16": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_20": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_23": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_60": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_64": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_70": "error_is_null: a raising strptime falls back to pandas, which parses the same cells",
    "zsb_replay.readers._csv_time.x__format_times__mutmut_96": "all cells null: the empty result and pandas' all-NaT one are the same",
    "zsb_replay.readers._csv_roles.x_unit_from_name__mutmut_24": "every CSV role has an ALIASES entry: the default is never used",
    "zsb_replay.readers._csv_roles.x_unit_from_name__mutmut_26": "every CSV role has an ALIASES entry: the default is never used",
    "zsb_replay.readers._csv_roles.x_selection_lines__mutmut_21": "the time role is handled before: every other role has a channel",
    "zsb_replay.readers._csv_roles.x_selection_lines__mutmut_23": "the time role is handled before: every other role has a channel",
    "zsb_replay.readers._csv_roles.x_selection_lines__mutmut_24": "the time role is handled before: every other role has a channel",
    "zsb_replay.readers._csv_roles.x_selection_lines__mutmut_25": "the time role is handled before: every other role has a channel",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_12": "decode() without a codec: UTF-8 is Python's default",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_15": "'UTF-8' is the same codec as 'utf-8'",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_23": "split without maxsplit: element 0 is the same first line",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_24": "rsplit: element 0 starts with the first line, and only the field before the first delimiter is read",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_25": "no 'XX\nXX' in the head: the whole head, whose field before the first delimiter is the first line's or holds a newline (no alias)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_26": "maxsplit 2: element 0 is the same first line",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_34": "re.split without maxsplit: the same first field, and at least two fields exactly when there is a delimiter",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁdetect__mutmut_37": "re.split maxsplit 2: the same first field, and at least two fields exactly when there is a delimiter",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_34": "_missing_message's last branch is the GPS one: any other argument gives it",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_35": "_missing_message's last branch is the GPS one: any other argument gives it",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_36": "_missing_message's last branch is the GPS one: any other argument gives it",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_85": "numpy's default dtype (float64): the same array",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_87": "numpy's default dtype (float64): the same array",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁread__mutmut_103": "fix_known and fix_ok are set together (to_fix), both None or neither",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_listing__mutmut_7": "a header row always has names: 'none' is never shown",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_listing__mutmut_8": "a header row always has names: 'none' is never shown",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_listing__mutmut_11": "a file without data rows is refused before a listing is made",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_resolve__mutmut_92": "the Column's role is rebuilt with the role at the end of _resolve",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_resolve__mutmut_119": "the Column's role is rebuilt with the role at the end of _resolve",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_resolve__mutmut_141": "the Column's role is rebuilt with the role at the end of _resolve",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_resolve__mutmut_182": "the Column's role is not read after _resolve (the dict key is)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_34": "read_table always counts file_bytes: the default is never used",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_36": "read_table always counts file_bytes: the default is never used",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_39": "read_table always counts file_bytes: the default is never used",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_42": "read_table always counts complete_bytes: the default is never used",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_44": "read_table always counts complete_bytes: the default is never used",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_49": "file_bytes is never 0 here (an empty file is refused when sniffed)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_51": "file_bytes is never 0 here (an empty file is refused when sniffed)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_65": "chunk(0) of a one-chunk column, combine_chunks of a many-chunk one: the same values for one chunk",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_66": "combine_chunks of a one-chunk column is that chunk",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_95": "a unit None has no scale either way (1.0)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_97": "both branches scale the column by the same factor (the std is squared later)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_98": "both branches scale the column by the same factor (the std is squared later)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_99": "both branches scale the column by the same factor (the std is squared later)",
    "zsb_replay.readers.csv_reader.xǁCsvReaderǁ_read_columns__mutmut_103": "scale != 2.0: no unit has the scale 2, and x 1.0 is the same",
    "zsb_replay.output.parquet.x_write_parquet__mutmut_3": "meta=None: build_table then encodes the same metadata itself (per row group)",
    "zsb_replay.output.parquet.x_read_output__mutmut_13": "memory_map dropped: the same table, read with more copying",
}

EXIT_STATUS = {
    0: "survived",
    1: "killed",
    3: "killed",
    -24: "timeout",
    24: "timeout",
    152: "timeout",
    255: "timeout",
    -11: "segfault",
    -9: "killed",
    33: "no_tests",
    34: "skipped",
    35: "suspicious",
    36: "timeout",
    37: "caught_by_type_check",
    None: "not_checked",
}


def _prepare(name: str, fresh: bool) -> Path:
    target, tests = MODULES[name]
    targets = [target] if isinstance(target, str) else target
    work = SCRATCH / name
    if fresh and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    # benchmarks/: tests load some of its scripts (conftest.load_benchmark).
    for sub in ("zsb_replay", "tests", "sample_logs", "benchmarks"):
        dst = work / sub
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(
            ROOT / sub, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
        )
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    text = re.sub(r"\n\[tool\.mutmut\].*?(?=\n\[|\Z)", "\n", text, flags=re.S)
    section = (
        "\n[tool.mutmut]\n"
        'source_paths = ["zsb_replay"]\n'
        'also_copy = ["benchmarks"]\n'
        f"only_mutate = {json.dumps(targets)}\n"
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
        'pytest_add_cli_args = ["-x", "-q", "-p", "no:cacheprovider"]\n'
    )
    (work / "pyproject.toml").write_text(text + section, encoding="utf-8")
    # On PYTHONPATH before the interpreter starts: a folder missing then is skipped for good
    # (and the editable install's unmutated code would be tested instead).
    (work / "mutants").mkdir(exist_ok=True)
    return work


def _results(work: Path, *, every: bool = False) -> list[tuple[str, str]]:
    """(mutant, status) of ``mutmut results`` (``every``: killed ones too)."""
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", *(["--all", "true"] if every else [])],
        cwd=work,
        capture_output=True,
        text=True,
        check=False,
    ).stdout
    pairs = (line.rsplit(":", 1) for line in out.splitlines() if ":" in line)
    return [(name.strip(), status.strip()) for name, status in pairs]


def _counts(work: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for _, status in _results(work, every=True):
        counts[status] = counts.get(status, 0) + 1
    return counts


def _survivors(work: Path, *, timeouts: bool = True) -> list[str]:
    wanted = ("survived", "timeout") if timeouts else ("survived",)
    return [name for name, status in _results(work) if status in wanted]


def _print_survivors(work: Path, names: list[str], show: bool) -> None:
    """One line per surviving mutant, with mutmut's diff of it when ``show``."""
    for s in names:
        print(f"    survived: {s}")
        if show:
            diff = subprocess.run(
                [sys.executable, "-m", "mutmut", "show", s],
                cwd=work,
                capture_output=True,
                text=True,
                check=False,
            ).stdout
            print("\n".join("      " + ln for ln in diff.splitlines()[1:]))


def run_module(
    name: str, *, fresh: bool, show: bool, max_children: int, mutants: list[str] | None = None
) -> dict[str, int]:
    """Run mutmut on one module (``mutants``: only the mutants matching these patterns)."""
    work = _prepare(name, fresh)
    env = dict(os.environ, ZSB_REPLAY_KERNEL="numpy", PYTHONPATH=str(work / "mutants"))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mutmut",
            "run",
            "--max-children",
            str(max_children),
            *(mutants or []),
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n")
    counts = _counts(work)
    killed = counts.get("killed", 0) + counts.get("caught by type check", 0)
    survived = counts.get("survived", 0)
    timeouts = counts.get("timeout", 0)
    survivors = _survivors(work)
    equivalent = [s for s in survivors if s in EQUIVALENT]
    live = [s for s in survivors if s not in EQUIVALENT]
    ran = killed + survived + timeouts
    judged = ran - len(equivalent)
    # An equivalent mutant that timed out (a loaded machine) counts as equivalent only.
    timeouts_killed = timeouts - len(set(equivalent) - set(_survivors(work, timeouts=False)))
    score = 100.0 * (killed + timeouts_killed) / judged if judged else float("nan")
    print(
        f"{name:<11} {sum(counts.values()):>5} mutants  killed {killed:>4}  survived {survived:>4}"
        f"  timeout {timeouts:>3}  other {sum(counts.values()) - ran:>3}  equivalent "
        f"{len(equivalent):>3}  score {score:5.1f} %  ({wall_s / 60:.1f} min)"
    )
    _print_survivors(work, live, show)
    return counts


def _untested(work: Path) -> list[str]:
    """The mutants mutmut ran no test for (no test of the selection reached their function)."""
    return [name for name, status in _results(work) if status == "no tests"]


def _pytest(
    cwd: Path, env: dict[str, str], tests: list[str], mutant: str
) -> subprocess.CompletedProcess[str]:
    """The tests in a fresh pytest with ``mutant`` switched on ("" for none), -x."""
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
        cwd=cwd,
        env=dict(env, MUTANT_UNDER_TEST=mutant),
        capture_output=True,
        text=True,
        check=False,
    )


def recheck_module(
    name: str,
    *,
    show: bool,
    only: list[str] | None = None,
    tests: list[str] | None = None,
    untested: bool = False,
    known: list[str] | None = None,
) -> None:
    """Run the current tests against each live survivor of a finished run (see the doc).

    ``known``: progress logs (stderr) of earlier rechecks of the same run and tests; the
    mutants they report killed count as killed and are not run again.

    With ``untested``, also the mutants mutmut found no test for: functions that run only
    in a child process (the batch pool's workers), whose coverage mutmut cannot see. They
    then count as mutants that ran.
    """
    work = SCRATCH / name
    if not (work / "mutants").is_dir():
        print(f"{name:<11} no earlier run in {work}")
        return
    tests = tests or MODULES[name][1]
    # A copy of the mutated sources beside today's tests (a run may still be going on).
    # (one per process: two rechecks of one module at once must not share it)
    check = SCRATCH / f"{name}-recheck-{os.getpid()}"
    shutil.rmtree(check, ignore_errors=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.meta", "*.spans")
    shutil.copytree(work / "mutants" / "zsb_replay", check / "zsb_replay", ignore=ignore)
    shutil.copytree(ROOT / "tests", check / "tests", ignore=ignore)
    shutil.copytree(ROOT / "sample_logs", check / "sample_logs", ignore=ignore)
    shutil.copytree(ROOT / "benchmarks", check / "benchmarks", ignore=ignore)
    shutil.copy(work / "mutants" / "pyproject.toml", check / "pyproject.toml")
    counts = _counts(work)
    killed = counts.get("killed", 0) + counts.get("caught by type check", 0)
    ran = killed + counts.get("survived", 0) + counts.get("timeout", 0)
    survivors = _survivors(work, timeouts=False)  # timeouts count as killed, as in the run
    if untested:
        extra = _untested(work)
        survivors += extra
        ran += len(extra)
    equivalent = [s for s in survivors if s in EQUIVALENT]
    live = [s for s in survivors if s not in EQUIVALENT]
    # ... except an equivalent one (a loaded machine): it counts as equivalent only.
    timeouts_equivalent = [
        s for s in _survivors(work) if s in EQUIVALENT and s not in set(survivors)
    ]
    equivalent += timeouts_equivalent
    known_killed: set[str] = set()
    for log in known or []:
        text = Path(log).read_text(encoding="utf-8", errors="replace")
        known_killed |= set(re.findall(r"^ +\[\d+/\d+\] killed: (\S+)$", text, flags=re.M))
    known_killed &= set(live)
    live = [s for s in live if s not in known_killed]
    if only:  # a part of them (the score then counts the others as alive)
        live = [s for s in live if any(part in s for part in only)]
    env = dict(os.environ, ZSB_REPLAY_KERNEL="numpy", PYTHONPATH=str(check))
    # First with no mutant switched on: tests that fail on the run's own sources (written
    # for a newer source) would "kill" every mutant.
    base = _pytest(check, env, tests, "")
    if base.returncode != 0:
        print(
            f"{name:<11} today's tests fail on the sources of the last run with no mutant "
            f"switched on (pytest exit {base.returncode}): the sources changed since; run "
            f"the module again instead of --recheck"
        )
        print(base.stdout[-1500:], base.stderr[-1500:], sep="\n")
        shutil.rmtree(check, ignore_errors=True)
        return
    still: list[str] = []
    for i, mutant in enumerate(live, 1):
        proc = _pytest(check, env, tests, mutant)
        if proc.returncode == 0:
            still.append(mutant)
        elif proc.returncode != 1:
            print(f"    {mutant}: pytest exit {proc.returncode}")
            print(proc.stdout[-1500:], proc.stderr[-1500:], sep="\n")
        # progress on stderr (a long recheck stopped early still shows how far it got)
        verdict = "alive" if proc.returncode == 0 else "killed"
        print(f"    [{i}/{len(live)}] {verdict}: {mutant}", file=sys.stderr, flush=True)
    now_killed = len(live) - len(still) + len(known_killed)
    judged = ran - len(equivalent)
    timeouts_killed = counts.get("timeout", 0) - len(timeouts_equivalent)
    score = 100.0 * (killed + timeouts_killed + now_killed) / judged if judged else 0.0
    print(
        f"{name:<11} {len(live) + len(known_killed):>4} live survivors: {now_killed} now killed"
        f" ({len(known_killed)} by earlier rechecks), {len(still)} "
        f"still alive; equivalent {len(equivalent)}; score {score:5.1f} %"
    )
    _print_survivors(work, still, show)
    shutil.rmtree(check, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"any of {', '.join(MODULES)}")
    parser.add_argument("--list", action="store_true", help="print the modules and tests")
    parser.add_argument("--fresh", action="store_true", help="discard earlier results")
    parser.add_argument("--survivors", action="store_true", help="print survivors' diffs")
    parser.add_argument("--max-children", type=int, default=1, help="parallel mutants")
    parser.add_argument(
        "--recheck", action="store_true", help="survivors of the last run against today's tests"
    )
    parser.add_argument(
        "--only", nargs="+", help="with --recheck: survivors whose name has one of these"
    )
    parser.add_argument(
        "--untested",
        action="store_true",
        help="with --recheck: also the mutants mutmut found no test for (run in child processes)",
    )
    parser.add_argument(
        "--known",
        nargs="+",
        help="with --recheck: earlier rechecks' progress logs; their killed mutants are not rerun",
    )
    parser.add_argument(
        "--tests",
        nargs="+",
        help="with --recheck: these test files, in this order (the likeliest killers first)",
    )
    parser.add_argument(
        "--mutants",
        nargs="+",
        help="with a run: only the mutants matching these patterns (mutmut's names, fnmatch: "
        "'zsb_replay.filter.moving.x_moving_step__mutmut_*'); they are run again even if done",
    )
    args = parser.parse_args()
    if args.list:
        for name, (target, tests) in MODULES.items():
            files = target if isinstance(target, str) else " ".join(target)
            print(f"{name:<11} {files}  <-  {' '.join(tests)}")
        return 0
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown module(s) {unknown}; use --list")
    for name in args.modules or list(MODULES):
        if args.recheck:
            recheck_module(
                name,
                show=args.survivors,
                only=args.only,
                tests=args.tests,
                untested=args.untested,
                known=args.known,
            )
        else:
            run_module(
                name,
                fresh=args.fresh,
                show=args.survivors,
                max_children=args.max_children,
                mutants=args.mutants,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
