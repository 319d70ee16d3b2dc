"""The outage pieces of algorithm.md §10 (``zsb_replay.filter.outage``), against formulas.

``test_validate.py`` runs them through ``zsb-replay validate``; here each function is held to
what its docstring says, on small series whose answers are worked out by hand.
"""

from __future__ import annotations

import math
import re
import warnings
from typing import Any

import numpy as np
import pytest

from zsb_replay.filter import outage
from zsb_replay.filter.outage import (
    BRIDGE_ESTIMATORS,
    BridgeScore,
    FixSeries,
    bridge_heights,
    offset_baseline,
    outage_windows,
    score_bridging,
    window_mask,
)
from zsb_replay.filter.zsb import ZsbParams


def _series(t: list[float] | np.ndarray, offset: float | np.ndarray = 7.0) -> FixSeries:
    t = np.asarray(t, dtype=np.float64)
    baro = 500.0 + 50.0 * np.sin(t / 40.0)
    return FixSeries(t, baro, baro + offset, np.full(t.size, 4.0), np.ones(t.size))


def _params() -> ZsbParams:
    return ZsbParams(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, 9),
        q_a_per_m=1e-9,
        q_a_per_s=2.5e-8,
        q_b_per_m=6.4e-4,
        q_b_per_s=0.0178,
        r_o_m2=0.25,
        h0_m=0.0,
        form="moving",
    )


def _climbing(n: int = 600) -> tuple[FixSeries, np.ndarray]:
    """A climbing flight with a drifting bias and a scale-factor error, one 100 s window."""
    rng = np.random.default_rng(4)
    t = np.arange(float(n))
    h = 300.0 + 2.0 * t + 80.0 * np.sin(t / 25.0)
    b = 6.0 + 0.01 * t
    baro = 1.03 * h + b
    gps = h + rng.normal(0.0, 1.5, n)
    series = FixSeries(t, baro, gps, np.full(n, 2.25), np.full(n, 10.0))
    return series, window_mask(t, [(300.0, 400.0)])


# --- FixSeries.subset -----------------------------------------------------------------


def test_a_subset_sums_the_distance_across_dropped_fixes_and_keeps_the_first_own() -> None:
    s = FixSeries(*(np.arange(6.0) for _ in range(4)), np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]))
    kept = s.subset(np.array([False, False, True, False, False, True]))
    assert kept.t_s.tolist() == [2.0, 5.0]
    assert kept.dl_m.tolist() == [2.0, 3.0 + 4.0 + 5.0]  # its own dl, then 3 intervals
    assert len(s.subset(np.zeros(6, dtype=bool))) == 0


# --- outage_windows -------------------------------------------------------------------


def test_windows_of_an_exact_fit_over_a_span_not_starting_at_zero() -> None:
    # span 1000 s, middle 700 s, 2 parts of 350 s: two windows of 350 s fit exactly.
    t = np.array([1000.0, 2000.0])
    assert outage_windows(t, 2, 350.0) == [(1150.0, 1500.0), (1500.0, 1850.0)]
    assert outage_windows(t, 1, 0.5) == [(1499.75, 1500.25)]  # one short window: allowed


@pytest.mark.parametrize(
    ("t", "count", "width_s", "message"),
    [
        ([0.0, 100.0], 0, 10.0, "need count >= 1 and width_s > 0, got 0, 10.0"),
        ([0.0, 100.0], 1, 0.0, "need count >= 1 and width_s > 0, got 1, 0.0"),
        ([0.0, 100.0], 1, -5.0, "need count >= 1 and width_s > 0, got 1, -5.0"),
        ([0.0], 1, 10.0, "need at least two fixes to place outage windows"),
        (
            [1000.0, 2000.0],
            2,
            351.0,
            "2 windows of 351 s do not fit in the middle 70% of the GPS span (700 s of 1000 s)",
        ),
    ],
)
def test_windows_that_cannot_be_placed_say_why(
    t: list[float], count: int, width_s: float, message: str
) -> None:
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        outage_windows(np.array(t), count, width_s)


# --- bridge_heights -------------------------------------------------------------------


def test_bridge_heights_refuses_unknown_names_and_no_used_fix() -> None:
    s, held = _climbing(50)
    message = f"unknown estimator(s) ['kf3']; choose from {BRIDGE_ESTIMATORS}"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        bridge_heights(_params(), s, ~held, ("zsb", "kf3"))
    with pytest.raises(ValueError, match=r"^bridge_heights needs at least one used fix$"):
        bridge_heights(_params(), s, np.zeros(len(s), dtype=bool))


def test_each_estimator_alone_gives_what_it_gives_among_all() -> None:
    s, held = _climbing()
    every = bridge_heights(_params(), s, ~held, kernel="numpy")
    assert list(every) == list(BRIDGE_ESTIMATORS)
    for name in BRIDGE_ESTIMATORS:
        alone = bridge_heights(_params(), s, ~held, (name,), kernel="numpy")
        assert list(alone) == [name]
        for got, want in zip(alone[name], every[name], strict=True):
            assert np.array_equal(got, want, equal_nan=True), name


def _affine_residual(x: np.ndarray, y: np.ndarray) -> float:
    design = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(np.max(np.abs(design @ coef - y)))


def test_the_causal_estimators_hold_their_last_state_through_an_outage() -> None:
    # Holding one (a, b) makes the height an affine function of the baro inside the window;
    # the smoothers interpolate (a, b) across it, which is not.
    s, held = _climbing()
    out = bridge_heights(_params(), s, ~held, kernel="numpy")
    zb = s.z_baro_m[held]
    for name in ("zsb", "kf2", "imm"):
        assert _affine_residual(zb, out[name][0][held]) < 1e-8, name
    for name in ("smooth", "kf2_smooth"):
        assert _affine_residual(zb, out[name][0][held]) > 1e-4, name


def test_bridge_heights_runs_every_loop_with_its_kernel_and_the_smoother_on_its_forward(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: list[tuple[str, Any]] = []

    def spy(name: str, real: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            if name == "zsb_smooth":
                seen.append((name, kwargs.get("kernel")))
                seen.append(("forward given", args[2] is not None))
                return real(*args[:3], kernel="numpy")
            seen.append((name, args[-1]))
            return real(*args[:-1], "numpy")

        return run

    for name in ("run_zsb_filter", "run_kf2_filter", "run_kf2_rts", "run_imm_filter", "zsb_smooth"):
        monkeypatch.setattr(outage, name, spy(name, getattr(outage, name)))
    s, held = _climbing(200)
    bridge_heights(_params(), s, ~held, kernel="compiled-please")
    assert sorted(seen) == sorted(
        [
            ("run_zsb_filter", "compiled-please"),
            ("zsb_smooth", "compiled-please"),
            ("forward given", True),
            ("run_kf2_filter", "compiled-please"),
            ("run_kf2_rts", "compiled-please"),
            ("run_imm_filter", "compiled-please"),
        ]
    )
    # Only the loops an estimator asked for run.
    for names, loops in (
        (("kf2",), {"run_kf2_filter"}),
        (("kf2_smooth",), {"run_kf2_filter", "run_kf2_rts"}),
        (("zsb",), {"run_zsb_filter"}),
        (("smooth",), {"run_zsb_filter", "zsb_smooth", "forward given"}),
        (("imm",), {"run_imm_filter"}),
    ):
        seen.clear()
        bridge_heights(_params(), s, ~held, names, kernel="numpy")
        assert {name for name, _ in seen} == loops, names


# --- offset_baseline ------------------------------------------------------------------


def test_the_baseline_averages_the_offset_on_the_documented_intervals() -> None:
    # Window [100, 110): "before" is [100 - 10, 100), "after" is [110, 110 + 10). The fixes on
    # each interval's edges have offsets that would move either mean if taken wrongly.
    t = np.array([89.0, 90.0, 95.0, 100.0, 105.0, 110.0, 115.0, 120.0])
    offset = np.array([1000.0, 2.0, 4.0, 500.0, 500.0, 10.0, 20.0, -1000.0])
    s = _series(t, offset)
    h = offset_baseline(s, [(100.0, 110.0)], np.ones(t.size, dtype=bool), span_s=10.0)
    before, after = 3.0, 15.0  # means of (2, 4) and (10, 20)
    assert h[3] - s.z_baro_m[3] == pytest.approx(before, rel=1e-12)
    assert h[4] - s.z_baro_m[4] == pytest.approx(before + (after - before) * 0.5, rel=1e-12)
    assert np.all(np.isnan(h[[0, 1, 2, 5, 6, 7]]))


def test_a_window_with_fixes_on_one_side_holds_that_sides_mean_without_warnings() -> None:
    t = np.arange(0.0, 100.0)
    s = _series(t, np.where(t < 50.0, 3.0, 8.0))
    windows = [(0.0, 10.0), (90.0, 100.0)]  # nothing before the first, nothing after the last
    used = ~window_mask(t, windows)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice"
        h = offset_baseline(s, windows, used, span_s=20.0)
    np.testing.assert_allclose(h[:10] - s.z_baro_m[:10], 3.0, rtol=1e-12)
    np.testing.assert_allclose(h[90:] - s.z_baro_m[90:], 8.0, rtol=1e-12)


# --- BridgeScore and score_bridging ---------------------------------------------------


def test_a_score_as_json_names_every_field_and_writes_nan_as_none() -> None:
    score = BridgeScore(
        "smooth", 3, 1.5, math.nan, 0.9, (1.0, math.nan), (5.0, 15.0), (math.nan, 2.0)
    )
    assert score.to_dict() == {
        "name": "smooth",
        "n_fixes": 3,
        "rms_m": 1.5,
        "max_abs_m": None,
        "cover_2sigma": 0.9,
        "window_rms_m": [1.0, None],
        "curve_t_s": [5.0, 15.0],
        "curve_rms_m": [None, 2.0],
    }


def test_scores_against_a_hand_computed_example() -> None:
    # Two windows, [10, 14) and [20, 28): fixes at 10..13 and 20..27 are scored (14 and 28,
    # the ends, are not). Errors are chosen per fix; h_std = 3 and R_ref = 16 give a band
    # of 2 sqrt(9 + 16) = 10 m.
    t = np.arange(0.0, 32.0)
    s = FixSeries(t, np.zeros(32), np.zeros(32), np.full(32, 16.0), np.zeros(32))
    err = np.zeros(32)
    err[10:14] = [10.0, -9.5, 12.0, 1.0]  # on the band (inside), inside, outside, inside
    err[20:28] = [2.0, -2.0, 4.0, -4.0, 6.0, 6.0, 1.0, -1.0]
    err[[9, 14, 19, 28]] = 1000.0  # just outside each window: never scored
    windows = [(10.0, 14.0), (20.0, 28.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc = score_bridging("smooth", s, windows, err, np.full(32, 3.0), bins=4)
    scored = np.r_[err[10:14], err[20:28]]
    assert sc.name == "smooth" and sc.n_fixes == 12
    assert sc.rms_m == pytest.approx(math.sqrt(np.mean(scored**2)), rel=1e-12)
    assert sc.max_abs_m == 12.0
    assert sc.cover_2sigma == pytest.approx(11 / 12, rel=1e-12)
    assert sc.window_rms_m == pytest.approx(
        (math.sqrt(np.mean(err[10:14] ** 2)), math.sqrt(np.mean(err[20:28] ** 2))), rel=1e-12
    )
    # Time into the outage, bins of 8 / 4 = 2 s (the widest window): [0, 2) holds 10, 11,
    # 20, 21; [2, 4) holds 12, 13, 22, 23; [4, 6) 24, 25; [6, 8) 26, 27.
    assert sc.curve_t_s == (1.0, 3.0, 5.0, 7.0)
    groups = [[10, 11, 20, 21], [12, 13, 22, 23], [24, 25], [26, 27]]
    assert sc.curve_rms_m == pytest.approx(
        [math.sqrt(np.mean(err[g] ** 2)) for g in groups], rel=1e-12
    )
    assert len(score_bridging("x", s, windows, err, None).curve_rms_m) == 20  # the default


def test_a_band_that_the_variance_of_the_height_decides() -> None:
    # h_std = 3, R_ref = 16: band 10 m. An error of 9.5 m is inside it, 12 m outside; a band
    # from 2 h_std or h_std^3 would judge them otherwise.
    t = np.arange(0.0, 4.0)
    s = FixSeries(t, np.zeros(4), np.zeros(4), np.full(4, 16.0), np.zeros(4))
    err = np.array([9.5, 12.0, 9.5, 12.0])
    sc = score_bridging("x", s, [(0.0, 4.0)], err, np.full(4, 3.0))
    assert sc.cover_2sigma == 0.5


def test_a_window_without_scored_fixes_scores_nan_without_warnings() -> None:
    t = np.arange(0.0, 40.0)
    s = FixSeries(t, np.zeros(40), np.zeros(40), np.ones(40), np.zeros(40))
    h = np.where((t >= 20.0) & (t < 30.0), math.nan, 1.0)  # no height in the second window
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc = score_bridging("x", s, [(5.0, 10.0), (20.0, 30.0)], h, np.ones(40), bins=5)
        empty = score_bridging("x", s, [(20.0, 30.0)], h, np.ones(40), bins=5)
    assert sc.window_rms_m[0] == 1.0 and math.isnan(sc.window_rms_m[1])
    assert sc.n_fixes == 5 and sc.max_abs_m == 1.0
    assert empty.n_fixes == 0 and math.isnan(empty.rms_m) and math.isnan(empty.max_abs_m)
    assert math.isnan(empty.cover_2sigma) and all(math.isnan(x) for x in empty.curve_rms_m)


def test_adjacent_windows_in_any_order_count_a_shared_edge_fix_once() -> None:
    # outage_windows makes adjacent windows when they fit exactly: the fix on the shared
    # edge (t = 14) belongs to the second window only, whichever order they are given in.
    t = np.arange(0.0, 24.0)
    s = FixSeries(t, np.zeros(24), np.zeros(24), np.ones(24), np.zeros(24))
    err = np.where(t == 14.0, 8.0, 1.0)
    first, second = (10.0, 14.0), (14.0, 18.0)
    for windows in ([first, second], [second, first]):
        sc = score_bridging("x", s, windows, err, None, bins=2)
        rms_first, rms_second = sc.window_rms_m if windows[0] == first else sc.window_rms_m[::-1]
        assert rms_first == 1.0
        assert rms_second == pytest.approx(math.sqrt((64.0 + 3.0) / 4.0), rel=1e-12)
        # Time into the outage: t = 14 is 0 s into the second window (bins of 2 s).
        assert sc.curve_rms_m == pytest.approx([math.sqrt((64.0 + 3.0) / 4.0), 1.0], rel=1e-12)
