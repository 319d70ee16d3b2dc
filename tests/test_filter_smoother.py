"""Tests of the RTS smoother of the ZSB (zsb_replay.filter.smoother, algorithm.md §7)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from zsb_replay.filter import (
    FixInputs,
    ZsbParams,
    compensate,
    smooth_rows,
    zsb_filter,
    zsb_smooth,
)
from zsb_replay.filter.smoother import interpolate_rows

# --------------------------------------------------------------------------- truth model


@dataclass
class Flight:
    t_s: np.ndarray  # baro rows
    h_true_m: np.ndarray
    a_true: np.ndarray
    b_true_m: np.ndarray
    z_baro_m: np.ndarray
    fix_row: np.ndarray
    fix_t_s: np.ndarray
    dt_s: np.ndarray
    dl_m: np.ndarray
    fixes: FixInputs
    params: ZsbParams
    outage_s: tuple[float, float]

    def rows_in_outage(self) -> np.ndarray:
        return (self.t_s > self.outage_s[0]) & (self.t_s < self.outage_s[1])


def simulate(
    seed: int,
    *,
    duration_s: float = 1200.0,
    row_dt_s: float = 0.5,
    fix_every: int = 2,
    outage_s: tuple[float, float] = (500.0, 700.0),
    q_a_per_s: float = 1e-7,
    q_b_per_s: float = 0.05,
    filter_q_a_per_s: float = 1e-9,
    r_o_m2: float = 0.25,
    r_ref_m2: float = 6.25,
    speed_m_per_s: float = 15.0,
    h_max_m: float = 1500.0,
    grid_count: int = 101,
) -> Flight:
    """Random-walk a and b, climbs and descents, z = h0 + (1 + a)(H - h0) + b + v, h0 = 0."""
    rng = np.random.default_rng(seed)
    n_rows = round(duration_s / row_dt_s) + 1
    t = np.arange(n_rows) * row_dt_s
    # Piecewise-constant climb rates (+-8 m/s for 50-150 s), folded into [0, h_max].
    seg_rows = rng.integers(round(50 / row_dt_s), round(150 / row_dt_s), size=100)
    rates = rng.uniform(-8.0, 8.0, size=100)
    rate = rates[np.searchsorted(np.cumsum(seg_rows), np.arange(n_rows), side="right")]
    climb = np.cumsum(rate) * row_dt_s + 50.0
    h = h_max_m - np.abs(np.mod(climb, 2.0 * h_max_m) - h_max_m)
    steps_a = rng.normal(0.0, math.sqrt(q_a_per_s * row_dt_s), n_rows - 1)
    steps_b = rng.normal(0.0, math.sqrt(q_b_per_s * row_dt_s), n_rows - 1)
    a = 0.01 + np.concatenate([[0.0], np.cumsum(steps_a)])
    b = 30.0 + np.concatenate([[0.0], np.cumsum(steps_b)])
    z = (1.0 + a) * h + b + rng.normal(0.0, math.sqrt(r_o_m2), n_rows)
    fix_row = np.arange(0, n_rows, fix_every)
    ft = t[fix_row]
    fix_row = fix_row[~((ft > outage_s[0]) & (ft < outage_s[1]))].astype(np.int64)
    ft = t[fix_row]
    z_ref = h[fix_row] + rng.normal(0.0, math.sqrt(r_ref_m2), fix_row.size)
    dt = np.diff(ft, prepend=ft[0])
    dl = speed_m_per_s * dt
    fixes = FixInputs(z[fix_row], z_ref, np.full(fix_row.size, r_ref_m2), dt, dl)
    params = ZsbParams(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, grid_count),
        q_a_per_m=0.0,
        q_a_per_s=filter_q_a_per_s,
        q_b_per_m=0.0,
        q_b_per_s=q_b_per_s,
        r_o_m2=r_o_m2,
        h0_m=0.0,
    )
    return Flight(t, h, a, b, z, fix_row, ft, dt, dl, fixes, params, outage_s)


def _rows(flight: Flight) -> tuple:
    return (flight.fix_t_s, flight.fix_row, flight.dt_s, flight.dl_m, flight.t_s, flight.z_baro_m)


def _small_params(**kw: object) -> ZsbParams:
    base = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 21),
        "q_a_per_m": 1e-8,
        "q_a_per_s": 1e-6,
        "q_b_per_m": 1e-4,
        "q_b_per_s": 0.02,
        "r_o_m2": 0.25,
        "h0_m": 0.0,
    }
    base.update(kw)
    return ZsbParams(**base)  # type: ignore[arg-type]


def _random_fixes(rng: np.random.Generator, n: int) -> FixInputs:
    h = np.cumsum(rng.normal(0.0, 20.0, n)) + 500.0
    dt = rng.uniform(0.5, 2.0, n)
    dt[0] = 0.0
    return FixInputs(
        z_baro_m=1.02 * h + 12.0 + rng.normal(0.0, 0.5, n),
        z_ref_m=h + rng.normal(0.0, 2.5, n),
        r_ref_m2=rng.uniform(4.0, 9.0, n),
        dt_s=dt,
        dl_m=dt * rng.uniform(5.0, 20.0, n),
    )


# --------------------------------------------------------------------------- RTS


def test_last_fix_equals_forward_exactly() -> None:
    rng = np.random.default_rng(11)
    params = _small_params(b_init_m=5.0)
    fixes = _random_fixes(rng, 300)
    fwd = zsb_filter(params, fixes)
    sm = zsb_smooth(params, fixes, fwd)
    assert sm.a[-1] == fwd.a[-1]
    assert sm.a_var[-1] == fwd.a_var[-1]
    assert sm.b_m[-1] == fwd.b_m[-1]
    assert sm.b_var_m2[-1] == fwd.p_b_m2[-1]
    assert sm.cov_ab_m[-1] == fwd.cov_ab_m[-1]
    # ... and elsewhere the smoother does change things.
    assert np.max(np.abs(sm.b_m[:-1] - fwd.b_m[:-1])) > 0.1


def test_forward_is_computed_when_not_given() -> None:
    rng = np.random.default_rng(12)
    params = _small_params()
    fixes = _random_fixes(rng, 50)
    a = zsb_smooth(params, fixes)
    b = zsb_smooth(params, fixes, zsb_filter(params, fixes))
    np.testing.assert_array_equal(a.b_m, b.b_m)
    np.testing.assert_array_equal(a.a, b.a)
    with pytest.raises(ValueError, match="forward has 49 epochs"):
        zsb_smooth(params, fixes, zsb_filter(params, FixInputs(*(x[:49] for x in _arrays(fixes)))))


def _arrays(fixes: FixInputs) -> tuple[np.ndarray, ...]:
    return (fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, fixes.dt_s, fixes.dl_m)


def test_one_and_zero_fixes() -> None:
    params = _small_params()
    one = FixInputs(*(np.array([v]) for v in (105.0, 100.0, 4.0, 0.0, 0.0)))
    fwd = zsb_filter(params, one)
    sm = zsb_smooth(params, one, fwd)
    assert sm.b_m[0] == fwd.b_m[0]
    assert sm.a[0] == fwd.a[0]
    empty = FixInputs(*(np.empty(0),) * 5)
    sm0 = zsb_smooth(params, empty)
    assert len(sm0) == 0


def test_zero_dt_intervals() -> None:
    rng = np.random.default_rng(17)
    fixes = _random_fixes(rng, 30)
    # Fixes 10 and 11 at one time: dt = dl = 0 for fix 11.
    dt, dl = fixes.dt_s.copy(), fixes.dl_m.copy()
    dt[11] = dl[11] = 0.0
    fixes = FixInputs(fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, dt, dl)
    params = _small_params()
    sm = zsb_smooth(params, fixes)
    assert np.all(np.isfinite(sm.a))
    assert np.all(np.isfinite(sm.b_var_m2))
    assert np.all(sm.a_var >= 0.0)
    # Rows: fixes 10 and 11 share their time and row.
    fix_t = np.cumsum(dt)
    row_t = np.arange(0.0, fix_t[-1] + 2.0, 0.1)
    fix_row = np.searchsorted(row_t, fix_t - 1e-9).astype(np.int64)
    z = np.interp(row_t, fix_t, fixes.z_baro_m)
    rows = smooth_rows(params, sm, fix_t, fix_row, dt, dl, row_t, z)
    assert np.all(np.isfinite(rows.h_m))
    assert np.all(np.isfinite(rows.h_std_m))
    assert not np.any(rows.fix_index == 10)  # the later of the two equal-time fixes is used
    assert np.any(rows.fix_index == 11)


# --------------------------------------------------------------------------- rows


def test_rows_interpolate_linearly_with_bridge_variance() -> None:
    params = _small_params()
    est = (
        np.array([0.01, 0.03]),  # a
        np.array([1e-6, 3e-6]),  # a_var
        np.array([10.0, 20.0]),  # b
        np.array([2.0, 4.0]),  # b_var
        np.array([1e-4, 3e-4]),  # cov
    )
    fix_t = np.array([10.0, 20.0])
    dt = np.array([0.0, 10.0])
    dl = np.array([0.0, 100.0])
    row_t = np.array([5.0, 10.0, 12.5, 15.0, 20.0, 30.0])
    fix_row = np.array([1, 4], dtype=np.int64)
    z = np.full(row_t.size, 500.0)
    rows = interpolate_rows(params, est, fix_t, fix_row, dt, dl, row_t, z)
    q_a = params.q_a_per_m * 100.0 + params.q_a_per_s * 10.0
    q_b = params.q_b_per_m * 100.0 + params.q_b_per_s * 10.0
    # At the fixes: the fix values exactly.
    assert rows.a[1] == 0.01
    assert rows.b_var_m2[1] == 2.0
    assert rows.a[4] == 0.03
    assert rows.b_var_m2[4] == 4.0
    # lambda = 0.25 and 0.5.
    assert rows.b_m[2] == pytest.approx(12.5, rel=1e-14)
    assert rows.b_var_m2[2] == pytest.approx(0.75 * 2.0 + 0.25 * 4.0 + 0.1875 * q_b, rel=1e-14)
    assert rows.a_var[3] == pytest.approx(2e-6 + 0.25 * q_a, rel=1e-14)
    assert rows.a[3] == pytest.approx(0.02, rel=1e-14)
    # Before the first fix: fix 0 held, variance grows with 5 s at the first speed (10 m/s).
    assert rows.b_m[0] == 10.0
    assert rows.b_var_m2[0] == pytest.approx(2.0 + params.q_b_per_m * 50 + params.q_b_per_s * 5)
    assert rows.fix_index[0] == -1
    # After the last: fix 1 held, 10 s at the last speed.
    assert rows.a[5] == 0.03
    assert rows.a_var[5] == pytest.approx(3e-6 + params.q_a_per_m * 100 + params.q_a_per_s * 10)
    np.testing.assert_array_equal(rows.fix_index, [-1, 0, 0, 0, 1, 1])
    # The height formula is compensate's.
    g = 1.0 + rows.a[3]
    u = 500.0 - rows.b_m[3]
    var_h = (rows.b_var_m2[3] + params.r_o_m2) / g**2 + rows.a_var[3] * u**2 / g**4
    var_h += 2.0 * 2e-4 * u / g**3
    assert rows.h_m[3] == pytest.approx(u / g, rel=1e-14)
    assert rows.h_std_m[3] == pytest.approx(math.sqrt(var_h), rel=1e-12)


def test_rows_with_no_fix_are_nan() -> None:
    params = _small_params()
    empty = (np.empty(0),) * 5
    rows = interpolate_rows(
        params, empty, np.empty(0), np.empty(0, dtype=np.int64), np.empty(0), np.empty(0),
        np.arange(3.0), np.ones(3),
    )  # fmt: skip
    assert np.all(np.isnan(rows.h_m))
    np.testing.assert_array_equal(rows.fix_index, [-1, -1, -1])


def test_rows_reject_bad_shapes() -> None:
    params = _small_params()
    sm = zsb_smooth(params, _random_fixes(np.random.default_rng(1), 5))
    with pytest.raises(ValueError, match="fix_row must be non-decreasing"):
        smooth_rows(
            params, sm, np.arange(5.0), np.array([0, 2, 1, 3, 4]), np.ones(5), np.ones(5),
            np.arange(6.0), np.ones(6),
        )  # fmt: skip
    with pytest.raises(ValueError, match="fix_t_s must be 1-D of length 5"):
        smooth_rows(
            params, sm, np.arange(4.0), np.arange(5), np.ones(5), np.ones(5),
            np.arange(6.0), np.ones(6),
        )  # fmt: skip


# --------------------------------------------------------------------------- simulated flights

SEEDS = (0, 1, 2, 3, 4)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def _height_errors(filter_q_a_per_s: float) -> np.ndarray:
    """Per seed: RMS height error (m) forward / smoothed, outside / inside the outage."""
    out = []
    for seed in SEEDS:
        flight = simulate(seed, filter_q_a_per_s=filter_q_a_per_s)
        params, fixes = flight.params, flight.fixes
        fwd = zsb_filter(params, fixes)
        sm = zsb_smooth(params, fixes, fwd)
        rf = compensate(params, fwd, *_rows(flight))
        rs = smooth_rows(params, sm, *_rows(flight))
        assert np.all(np.isfinite(rs.h_m))
        err_f = rf.h_m - flight.h_true_m
        err_s = rs.h_m - flight.h_true_m
        inside = flight.rows_in_outage()
        out.append(
            [_rms(err_f[~inside]), _rms(err_s[~inside]), _rms(err_f[inside]), _rms(err_s[inside])]
        )
    return np.array(out)


def test_smoothed_height_beats_forward_most_through_the_outage() -> None:
    # The filter's a is pinned (sqrt(Q_a) far below the grid spacing, as with the default
    # configuration), so forward and backward agree on a and the smoother improves b.
    # Measured means over seeds 0-4: outside the outage 1.13 m forward -> 0.84 m smoothed
    # (every seed better), through the 200 s outage 3.29 m -> 2.07 m (3 of 5 seeds better:
    # there the error of the pinned a times the height change dominates).
    fwd_out, sm_out, fwd_in, sm_in = _height_errors(1e-9).mean(axis=0)
    assert sm_out < 0.85 * fwd_out
    assert sm_in < 0.75 * fwd_in
    assert fwd_in - sm_in > 2.5 * (fwd_out - sm_out)  # measured 1.22 m vs 0.29 m


def test_smoothed_height_through_the_outage_with_a_free_to_move() -> None:
    # sqrt(Q_a) = 1e-3 per fix, the grid spacing: a moves. The hypothesis spread is then
    # not a calibrated variance of a, and forward and backward a (each converging from
    # a_init at its own end) can disagree; fused separately, a and b then no longer match.
    # Measured means over seeds 0-4: outside 1.05 m -> 1.01 m (2 of 5 seeds worse),
    # through the outage 2.59 m -> 2.05 m. Only the outage gain is asserted.
    _, _, fwd_in, sm_in = _height_errors(1e-6).mean(axis=0)
    assert sm_in < 0.9 * fwd_in


def test_smoothed_variance_never_exceeds_forward() -> None:
    for seed in SEEDS[:3]:
        flight = simulate(seed)
        params, fixes = flight.params, flight.fixes
        fwd = zsb_filter(params, fixes)
        sm = zsb_smooth(params, fixes, fwd)
        assert np.all(sm.a_var <= fwd.a_var)
        assert np.all(sm.b_var_m2 <= fwd.p_b_m2)
        assert np.mean(sm.b_var_m2[:-1] < 0.9 * fwd.p_b_m2[:-1]) > 0.9
        rf = compensate(params, fwd, *_rows(flight))
        rs = smooth_rows(params, sm, *_rows(flight))
        known = np.isfinite(rf.b_var_m2)
        assert known.sum() > 0.99 * known.size
        assert np.all(rs.b_var_m2[known] <= rf.b_var_m2[known])
        assert np.all(rs.h_std_m[known] <= rf.h_std_m[known] * (1.0 + 1e-12))
        # Through the outage the smoothed 1-sigma is much smaller than the forward one.
        inside = flight.rows_in_outage()
        assert np.mean(rs.h_std_m[inside]) < 0.7 * np.mean(rf.h_std_m[inside])
