"""A slice of rows computed over only the fixes :func:`fixes_for_rows` names.

The Parquet writer computes each row group's per-row estimates from the few fixes that
group needs, not from every fix of the flight. Held against the per-row functions run over
every fix and every row at once, bit for bit, on fixes made to hit each reason a fix
outside the slice's own is needed: the next fix (interpolation), the last interval with
dt > 0 before the first held fix (the speed that grows held variances; also after a run of
more zero-dt fixes than one scan step) and the first interval with dt > 0 (rows before the
first fix under interpolation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from zsb_replay.filter import RowEstimates, ZsbParams, fixes_for_rows
from zsb_replay.filter.compensate import FixEstimates, hold_rows, interpolate_rows

FIELDS = ("a", "a_var", "b_m", "b_var_m2", "h_m", "h_std_m", "cov_ab_m")
PRIOR = (0.01, 0.0, 3.0, 100.0)


@dataclass
class Fixes:
    """Per-fix estimates and grid of a synthetic flight (10 Hz rows, ~1 Hz fixes)."""

    est: FixEstimates
    t_s: np.ndarray
    row: np.ndarray
    dt_s: np.ndarray
    dl_m: np.ndarray
    row_t_s: np.ndarray
    row_baro_m: np.ndarray


def make_params() -> ZsbParams:
    return ZsbParams(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, 9),
        q_a_per_m=1e-8,
        q_a_per_s=1e-6,
        q_b_per_m=6.4e-4,
        q_b_per_s=0.0178,
        r_o_m2=0.25,
        h0_m=100.0,
    )


def make_fixes(seed: int = 3) -> Fixes:
    """Rows before the first fix; the first two fixes at one time (dt = 0); 301 fixes at
    one time in the middle (a run of 300 zero-dt fixes, longer than a scan step); fixes
    sharing a row; speeds that change at every interval; one fix after the last row."""
    rng = np.random.default_rng(seed)
    n_rows = 3000
    row_t = 0.1 * np.arange(n_rows)
    t = np.sort(rng.uniform(5.0, 299.0, 240))
    t = np.concatenate([[5.0, 5.0], t[:120], np.full(300, t[120]), t[120:], [301.0]])
    dt = np.diff(t, prepend=t[0])
    dl = rng.uniform(0.0, 60.0, t.size) * (dt > 0)
    row = np.searchsorted(row_t, t, side="left").astype(np.int64)
    n = t.size
    est = (
        rng.normal(0.0, 0.01, n),
        rng.uniform(1e-6, 1e-4, n),
        rng.normal(5.0, 2.0, n),
        rng.uniform(0.1, 4.0, n),
        rng.normal(0.0, 1e-3, n),
    )
    baro = 300.0 + rng.normal(0.0, 20.0, n_rows)
    return Fixes(est, t, row, dt, dl, row_t, baro)


def slice_rows(fx: Fixes, start: int, stop: int, how: str) -> RowEstimates:
    """Rows ``start:stop`` from the fixes :func:`fixes_for_rows` names; fix_index shifted."""
    w = fixes_for_rows(fx.row, fx.dt_s, start, stop)
    args = (
        tuple(e[w] for e in fx.est),
        fx.t_s[w],
        fx.row[w] - start,
        fx.dt_s[w],
        fx.dl_m[w],
        fx.row_t_s[start:stop],
        fx.row_baro_m[start:stop],
    )
    p = make_params()
    if how == "interpolate":
        rows = interpolate_rows(p, *args)
    else:
        rows = hold_rows(p, *args, prior=PRIOR if how == "hold-prior" else None)
    shifted = np.where(rows.fix_index >= 0, rows.fix_index + w.start, -1)
    return RowEstimates(
        rows.a, rows.a_var, rows.b_m, rows.b_var_m2, rows.h_m, rows.h_std_m, shifted, rows.cov_ab_m
    )


def whole_rows(fx: Fixes, how: str) -> RowEstimates:
    args = (fx.est, fx.t_s, fx.row, fx.dt_s, fx.dl_m, fx.row_t_s, fx.row_baro_m)
    if how == "interpolate":
        return interpolate_rows(make_params(), *args)
    return hold_rows(make_params(), *args, prior=PRIOR if how == "hold-prior" else None)


def slices(fx: Fixes) -> list[tuple[int, int]]:
    n_rows = fx.row_t_s.size
    first, middle = int(fx.row[0]), int(fx.row[125])
    cases = [
        (0, first),  # every row before the first fix
        (0, first + 1),
        (first - 3, first + 40),
        (middle, middle + 25),  # starts on the row of the 301 fixes at one time
        (middle + 1, middle + 9),  # held fix: the last of those
        (n_rows - 20, n_rows),  # after the last fix, and the fix after the last row
        (0, n_rows),
        (5, 5),
    ]
    rng = np.random.default_rng(11)
    for _ in range(60):
        a, b = sorted(int(x) for x in rng.integers(0, n_rows + 1, 2))
        cases.append((a, b))
    cases += [(s, min(s + 128, n_rows)) for s in range(0, n_rows, 128)]  # row groups
    return cases


@pytest.mark.parametrize("how", ["hold", "hold-prior", "interpolate"])
def test_a_slice_over_its_fixes_is_the_whole_computation_sliced(how: str) -> None:
    fx = make_fixes()
    whole = whole_rows(fx, how)
    for start, stop in slices(fx):
        got = slice_rows(fx, start, stop, how)
        for name in (*FIELDS, "fix_index"):
            np.testing.assert_array_equal(
                getattr(got, name),
                getattr(whole, name)[start:stop],
                err_msg=f"{how} rows {start}:{stop} {name}",
            )


def test_a_slice_needs_only_the_fixes_near_it() -> None:
    fx = make_fixes()
    # 128 rows (12.8 s) of ~1 Hz fixes away from the zero-dt runs: about 15 fixes.
    w = fixes_for_rows(fx.row, fx.dt_s, 2000, 2128)
    held = np.searchsorted(fx.row, [2000, 2127], side="right") - 1
    assert w == slice(int(held[0]), int(held[1]) + 2)
    assert w.stop - w.start < 20
    # On the row of the 301 fixes at one time: back to the first of them, the last fix
    # with dt > 0 (300 fixes earlier).
    run = slice(122, 423)
    assert np.all(fx.dt_s[run.start + 1 : run.stop] == 0.0) and fx.dt_s[run.start] > 0.0
    row = int(fx.row[run.stop - 1])
    w = fixes_for_rows(fx.row, fx.dt_s, row, row + 5)
    assert w.start == run.start
    # Before the first fix: on to the first fix with dt > 0 (the third).
    assert fx.dt_s[:2].tolist() == [0.0, 0.0] and fx.dt_s[2] > 0.0
    assert fixes_for_rows(fx.row, fx.dt_s, 0, int(fx.row[0])) == slice(0, 3)


def test_no_rows_or_no_fixes_need_no_fix() -> None:
    fx = make_fixes()
    assert fixes_for_rows(fx.row, fx.dt_s, 7, 7) == slice(0, 0)
    none = np.zeros(0, dtype=np.int64)
    assert fixes_for_rows(none, np.zeros(0), 0, 10) == slice(0, 0)
