"""The compiled backward pass of the ZSB smoother against its numpy reference (to 1e-12).

:func:`rts_backward_compiled` is held to :func:`~zsb_replay.filter.rts.rts_backward` at every
fix, for the smoothed means and covariances of (a, b, e), over the paper form, the moving
form with white and correlated GPS error, a re-acquisition (not smoothed across), a zero
interval, and a hand-made step whose covariance comes out negative and is clipped; and the
dispatcher's choice of form through :func:`zsb_smooth`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_filter_moving_compiled import moving, with_baro_step
from test_filter_zsb import make_params, simulate

from zsb_replay.filter import FixInputs, ZsbParams, dispatch, run_zsb_filter, zsb_smooth
from zsb_replay.filter.rts import rts_backward
from zsb_replay.filter.smoother import SmootherOutput

pytest.importorskip("numba")
compiled = pytest.importorskip("zsb_replay.filter._compiled_rts")

TOL = 1e-12
FIELDS = ("a", "a_var", "b_m", "b_var_m2", "cov_ab_m", "state_cov", "gps_err_m")


def assert_close(got: np.ndarray, ref: np.ndarray) -> None:
    """|got - ref| <= 1e-12 (|ref| + the array's scale), NaN where NaN."""
    assert got.shape == ref.shape
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    both = ~np.isnan(ref)
    scale = float(np.max(np.abs(ref[both]))) if both.any() else 0.0
    bad = np.abs(got[both] - ref[both]) > TOL * np.abs(ref[both]) + TOL * scale
    assert not bad.any(), (np.flatnonzero(bad)[:3], got[both][bad][:3], ref[both][bad][:3])


def zero_interval(fixes: FixInputs, at: int) -> FixInputs:
    dt, dl = fixes.dt_s.copy(), fixes.dl_m.copy()
    dt[at] = dl[at] = 0.0
    return dataclasses.replace(fixes, dt_s=dt, dl_m=dl)


SCENARIOS = {
    "paper_form": lambda: (make_params(), simulate(21, 300)),
    "moving_white": lambda: (moving(), simulate(22, 400)),
    "moving_correlated": lambda: (moving(gps_share=0.8), simulate(23, 400)),
    "reacquired": lambda: (
        moving(gps_share=0.3),
        with_baro_step(simulate(24, 300, gps_sd_m=(0.5, 1.0)), 150, 60.0),
    ),
    "zero_interval_pinned_a": lambda: (
        moving(q_a_per_s=0.0, q_a_per_m=0.0, p_a_init=0.0),
        zero_interval(simulate(25, 200), 80),
    ),
    "m21_relative_h0": lambda: (
        moving(a_grid=ZsbParams.make_grid(-0.05, 0.05, 21), h0_m=512.0, gps_share=0.8),
        simulate(26, 300, h0_m=512.0, base_m=512.0, swing_m=150.0, a_true=-0.02),
    ),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_smoother_matches_numpy(name: str) -> None:
    params, fixes = SCENARIOS[name]()
    fwd = run_zsb_filter(params, fixes, "numpy")
    ref = zsb_smooth(params, fixes, fwd, kernel="numpy")
    got = zsb_smooth(params, fixes, fwd, kernel="compiled")
    for field in FIELDS:
        assert_close(np.asarray(getattr(got, field)), np.asarray(getattr(ref, field)))
    if name == "reacquired":
        assert fwd.reacquired is not None and fwd.reacquired.any()
        k = int(np.flatnonzero(fwd.reacquired)[0]) - 1
        assert got.b_m[k] == fwd.b_m[k]  # not smoothed across the re-acquisition


def test_negative_variances_are_clipped_in_both_forms() -> None:
    """A step whose smoothed covariance has a negative diagonal: set to 0, off-diagonal kept."""
    rng = np.random.default_rng(5)
    n = 6
    x_f = rng.normal(size=(n, 3))
    s_f = np.zeros((n, 3, 3))
    gain = np.repeat(np.eye(3)[None], n - 1, axis=0) * 0.5
    p_pred = np.repeat((np.eye(3) * 4.0 + 0.1)[None], n - 1, axis=0)
    f = np.ones((n, 3))
    f[:, 2] = 0.9
    cut = np.zeros(n, dtype=bool)
    cut[3] = True  # fix 2 keeps its forward estimate
    ref = rts_backward(x_f, s_f, gain, p_pred, f, cut)
    got = compiled.rts_backward_compiled(x_f, s_f, gain, p_pred, f, cut)
    for g, r in zip(got, ref, strict=True):
        assert_close(g, r)
    diag = np.diagonal(got[1], axis1=1, axis2=2)
    assert np.all(diag >= 0.0)
    assert np.all(diag[:2] == 0.0)  # 0 + 0.25 (0 - 4) clipped
    # Fix 1 from fix 2's forward zeros: 0.25 (0 - P); its off-diagonal is not clipped.
    assert got[1][1, 0, 1] == pytest.approx(0.25 * -0.1, rel=1e-14)
    assert np.array_equal(got[0][2], x_f[2]) and np.array_equal(got[1][2], s_f[2])
    assert np.array_equal(got[0][-1], x_f[-1])


def test_inputs_are_not_written() -> None:
    params, fixes = SCENARIOS["moving_correlated"]()
    fwd = run_zsb_filter(params, fixes, "numpy")
    cov = np.array(fwd.state_cov, copy=True)
    zsb_smooth(params, fixes, fwd, kernel="compiled")
    assert np.array_equal(fwd.state_cov, cov)


def test_smoother_backward_follows_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """``kernel="numpy"`` runs the numpy backward pass, any other the compiled one."""
    params, fixes = SCENARIOS["moving_white"]()
    fwd = run_zsb_filter(params, fixes, "numpy")
    seen: list[str] = []
    real = compiled.rts_backward_compiled

    def spy(*args: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seen.append("compiled")
        return real(*args)

    dispatch.load_compiled("zsb_rts")
    monkeypatch.setitem(dispatch._loaded, "zsb_rts", (spy, ""))
    sm: SmootherOutput = zsb_smooth(params, fixes, fwd, kernel="numpy")
    assert seen == []
    assert zsb_smooth(params, fixes, fwd, kernel="auto").b_m[0] == pytest.approx(sm.b_m[0])
    assert seen == ["compiled"]
