"""The compiled moving ZSB against its numpy reference, and the dispatcher that chooses it.

Every output of :func:`moving_filter_compiled` (a, b, e and their covariance, innovation,
S, NIS, n_eff, the log predictive density, node weights and positions, gated, re-acquired,
warnings) is held against :func:`~zsb_replay.filter.moving.moving_filter` at every fix to
1e-12 (relative to each output's scale) over scenarios that exercise every branch: the gate
on and off, re-acquisition after a baro step, white and correlated GPS error, m = 1, 9, 15
and 21 nodes, the first-fix rules (b "auto" or given, p_a given or uniform, Q at the first
fix), nodes clipped at [a_min, a_max], and a seeded sweep.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_filter_zsb import make_params, simulate

from zsb_replay.filter import FixInputs, ZsbOutput, ZsbParams, dispatch, run_zsb_filter
from zsb_replay.filter.moving import moving_filter

pytest.importorskip("numba")
compiled = pytest.importorskip("zsb_replay.filter._compiled_moving")

TOL = 1e-12
FIELDS = (
    "a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "innovation_m", "innovation_var_m2", "nis",
    "n_eff", "alpha", "node_a", "gps_err_m", "state_cov", "loglik",
)  # fmt: skip


def assert_same(got: ZsbOutput, ref: ZsbOutput, tol: dict[str, float] | None = None) -> None:
    """Every output at every fix to 1e-12 of its own scale, NaN where NaN, flags equal.

    ``tol``: a larger tolerance for some outputs (see the seeded sweep).
    """
    assert len(got) == len(ref)
    for name in FIELDS:
        g, r = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert g.shape == r.shape, name
        assert np.array_equal(np.isnan(g), np.isnan(r)), name
        both = ~np.isnan(r)
        scale = float(np.max(np.abs(r[both]))) if both.any() else 0.0
        t = max(TOL, (tol or {}).get(name, 0.0))
        bad = np.abs(g[both] - r[both]) > t * np.abs(r[both]) + t * scale
        assert not bad.any(), (name, np.flatnonzero(bad)[:3], g[both][bad][:3], r[both][bad][:3])
    assert got.gated is not None and ref.gated is not None
    assert np.array_equal(got.gated, ref.gated)
    assert got.reacquired is not None and ref.reacquired is not None
    assert np.array_equal(got.reacquired, ref.reacquired)
    assert got.warnings == ref.warnings


def moving(**over: object) -> ZsbParams:
    """Moving-form parameters with the configuration's defaults (15 nodes, gate 25, ...)."""
    kw: dict[str, object] = {
        "a_grid": ZsbParams.make_grid(-0.05, 0.05, 15),
        "form": "moving",
        "nis_gate": 25.0,
        "reacquire_fixes": 5,
        "gps_tau_s": 30.0,
    }
    kw.update(over)
    return make_params(**kw)


def with_baro_step(fixes: FixInputs, at: int, step_m: float) -> FixInputs:
    """The same fixes with the baro jumping by ``step_m`` from fix ``at`` on."""
    z = fixes.z_baro_m.copy()
    z[at:] += step_m
    return dataclasses.replace(fixes, z_baro_m=z)


def with_outliers(fixes: FixInputs, where: list[int], off_m: float) -> FixInputs:
    z = fixes.z_ref_m.copy()
    z[where] += off_m
    return dataclasses.replace(fixes, z_ref_m=z)


def first_fix_moves(fixes: FixInputs) -> FixInputs:
    dt = fixes.dt_s.copy()
    dt[0] = 2.0
    return dataclasses.replace(fixes, dt_s=dt)


SCENARIOS = {
    "defaults_white": lambda: (moving(), simulate(1, 400)),
    "defaults_correlated": lambda: (moving(gps_share=0.8), simulate(2, 400)),
    "gate_off": lambda: (moving(nis_gate=0.0, gps_share=0.5), simulate(3, 300)),
    "gate_outliers": lambda: (moving(), with_outliers(simulate(4, 300), [50, 51, 200], 400.0)),
    "reacquire_after_baro_step": lambda: (
        moving(gps_share=0.3),
        with_baro_step(simulate(5, 300, gps_sd_m=(0.5, 1.0)), 150, 60.0),
    ),
    "gated_never_reacquired": lambda: (
        moving(reacquire_fixes=0),
        with_baro_step(simulate(6, 200, gps_sd_m=(0.5, 1.0)), 100, 60.0),
    ),
    "reacquire_after_many": lambda: (
        moving(reacquire_fixes=12, p_a_init=1e-4),
        with_baro_step(simulate(7, 200, gps_sd_m=(0.5, 1.0)), 60, 80.0),
    ),
    "m9": lambda: (moving(a_grid=ZsbParams.make_grid(-0.05, 0.05, 9)), simulate(8, 300)),
    "m21_correlated": lambda: (
        moving(a_grid=ZsbParams.make_grid(-0.05, 0.05, 21), gps_share=0.8),
        simulate(9, 300),
    ),
    "m1": lambda: (moving(a_grid=np.array([0.01]), a_init=0.01), simulate(10, 100)),
    "given_b_and_p_a": lambda: (
        moving(b_init_m=5.0, p_b_init_m2=16.0, p_a_init=1e-5, a_init=0.003),
        simulate(11, 300),
    ),
    "first_fix_with_q": lambda: (moving(gps_share=0.6), first_fix_moves(simulate(12, 200))),
    "nodes_clipped_at_the_bounds": lambda: (
        moving(a_grid=ZsbParams.make_grid(-0.02, 0.015, 15), a_init=0.012),
        simulate(13, 300, a_true=0.014),
    ),
    "relative_baro_h0": lambda: (
        moving(h0_m=512.0, q_a_per_s=1e-6, gps_share=0.8),
        simulate(14, 300, h0_m=512.0, base_m=512.0, swing_m=150.0, a_true=-0.02, b0_m=0.5),
    ),
    "large_q_a": lambda: (moving(q_a_per_s=1e-5, node_span=3.5), simulate(15, 300)),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_matches_numpy_on_every_scenario(name: str) -> None:
    params, fixes = SCENARIOS[name]()
    ref = moving_filter(params, fixes)
    got = compiled.moving_filter_compiled(params, fixes)
    assert_same(got, ref)


def test_scenarios_reach_the_branches_they_are_named_for() -> None:
    """The scenarios above are not vacuous: the gate fires, re-acquisition happens (and
    does not where it is off), nodes are clipped, e moves with a correlated share."""

    def run(name: str) -> ZsbOutput:
        params, fixes = SCENARIOS[name]()
        return moving_filter(params, fixes)

    out = run("gate_outliers")
    assert out.gated is not None and set(np.flatnonzero(out.gated)) >= {50, 51, 200}
    out = run("reacquire_after_baro_step")
    assert out.reacquired is not None and out.reacquired.any()
    out = run("gated_never_reacquired")
    assert out.reacquired is not None and not out.reacquired.any()
    assert out.gated is not None and out.gated.sum() > 20
    out = run("reacquire_after_many")
    assert out.reacquired is not None and out.reacquired.any()
    out = run("nodes_clipped_at_the_bounds")
    assert out.node_a is not None and np.nanmax(out.node_a) > 0.015
    assert np.any(np.isnan(out.alpha) | (out.alpha == 0.0))
    out = run("defaults_correlated")
    assert out.gps_err_m is not None and np.max(np.abs(out.gps_err_m)) > 0.1
    out = run("defaults_white")
    assert out.gps_err_m is not None and np.all(out.gps_err_m == 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_seeded_sweep_matches_numpy(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    m = int(rng.choice([3, 9, 15, 21]))
    params = moving(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, m),
        gps_share=float(rng.choice([0.0, 0.4, 0.8])),
        gps_tau_s=float(rng.uniform(5.0, 120.0)),
        nis_gate=float(rng.choice([0.0, 9.0, 25.0])),
        reacquire_fixes=int(rng.integers(0, 8)),
        q_a_per_s=float(10 ** rng.uniform(-9, -5)),
        a_init=float(rng.uniform(-0.01, 0.01)),
        b_init_m=float(rng.normal(5.0, 3.0)) if seed % 2 else None,
        node_span=float(rng.uniform(3.0, 4.5)),
    )
    fixes = simulate(200 + seed, 250, a_true=float(rng.uniform(-0.03, 0.03)))
    fixes = with_outliers(fixes, [int(x) for x in rng.integers(1, 250, 4)], 300.0)
    ref = moving_filter(params, fixes)
    # Some random draws are ill-conditioned (a model far from the data: weights exp(-q/2)
    # with q in the thousands amplify rounding): there 1e-12 is below the numpy form's own
    # rounding. The tolerance is 1e-12 or 4x how far the reference itself moves when its
    # input moves by one ulp, whichever is larger (a bug moves outputs by far more).
    nudged = moving_filter(
        params, dataclasses.replace(fixes, z_baro_m=fixes.z_baro_m * (1 + 2**-52))
    )
    tol = {}
    for name in FIELDS:
        r, q = np.asarray(getattr(ref, name)), np.asarray(getattr(nudged, name))
        both = ~np.isnan(r) & ~np.isnan(q)
        scale = float(np.max(np.abs(r[both]))) if both.any() else 1.0
        tol[name] = 4.0 * float(np.max(np.abs(q[both] - r[both]), initial=0.0)) / (scale or 1.0)
    assert max(tol.values()) < 1e-9  # the reference is stable enough for the test to mean something
    assert_same(compiled.moving_filter_compiled(params, fixes), ref, tol)


def test_errors_and_empty_input() -> None:
    params = moving()
    empty = FixInputs(*(np.empty(0),) * 5)
    assert len(compiled.moving_filter_compiled(params, empty)) == 0
    fixes = simulate(16, 20)
    bad = dataclasses.replace(fixes, r_ref_m2=-fixes.r_ref_m2)
    with pytest.raises(ValueError, match="r_ref_m2 must be finite"):
        compiled.moving_filter_compiled(params, bad)
    zero = moving(r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0, nis_gate=0.0)
    flat = dataclasses.replace(fixes, r_ref_m2=np.zeros(20))
    for form in (moving_filter, compiled.moving_filter_compiled):
        with pytest.raises(ValueError, match="innovation variance is not positive"):
            form(zero, flat)


def test_dispatcher_runs_the_moving_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    params, fixes = SCENARIOS["defaults_correlated"]()
    ref = moving_filter(params, fixes)
    assert np.array_equal(run_zsb_filter(params, fixes, "numpy").b_m, ref.b_m)
    assert dispatch.resolve_kernel("auto", "moving") == "compiled"
    fast = compiled.moving_filter_compiled(params, fixes)
    for name in ("auto", "compiled"):
        assert np.array_equal(run_zsb_filter(params, fixes, name).b_m, fast.b_m)
    monkeypatch.setattr(dispatch, "_loaded", {})
    dispatch.use_compiled("moving", None, "ImportError: numba")
    assert np.array_equal(run_zsb_filter(params, fixes, "auto").b_m, ref.b_m)  # fell back
    with pytest.raises(ValueError, match="compiled MOVING kernel is not available"):
        run_zsb_filter(params, fixes, "compiled")
