"""The compiled ZSB kernel against the numpy form, and the dispatcher that chooses between them.

Every output of :func:`zsb_filter_compiled` (a, a_var, b, P, cov_ab, innovation, S, NIS,
n_eff, alpha, gated, q_a, q_b, warnings) is held against :func:`zsb_filter` at every epoch
to 1e-12 on the conformance scenarios of ``test_filter_zsb.py`` (Q_a = 0 point mass, tiny
Q_a underflow, subnormal Q_a, m = 1, m = 201, b auto and given, the innovation gate), on a
seeded sweep of grids and noise levels, and with the vectorised log/exp forced on and off.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_filter_zsb import (
    FIELDS,
    SCENARIOS,
    _gate_scenario,
    _params,
    fix_rows,
    make_params,
    ref_filter,
    scenario,
    simulate,
    to_ref,
)

from zsb_replay.filter import (
    KERNELS,
    FixInputs,
    ZsbOutput,
    ZsbParams,
    compiled_status,
    dispatch,
    resolve_kernel,
    run_zsb_filter,
    zsb_filter,
    zsb_smooth,
)

numba = pytest.importorskip("numba")
compiled = pytest.importorskip("zsb_replay.filter._compiled_zsb")

TOL = 1e-12


def assert_same(got: ZsbOutput, ref: ZsbOutput) -> None:
    """Every output at every epoch to 1e-12 (absolute + relative), NaN where NaN."""
    assert len(got) == len(ref)
    for name in FIELDS:
        g, r = getattr(got, name), getattr(ref, name)
        assert g.shape == r.shape, name
        assert np.array_equal(np.isnan(g), np.isnan(r)), name
        ok = np.isnan(r) | (np.abs(g - r) <= TOL + TOL * np.abs(r))
        assert ok.all(), (name, int(np.argmin(ok)), g[~ok][:3], r[~ok][:3])
    assert got.alpha.shape == ref.alpha.shape
    assert np.array_equal(np.isnan(got.alpha), np.isnan(ref.alpha))
    np.testing.assert_allclose(got.alpha, ref.alpha, rtol=TOL, atol=TOL)
    if ref.gated is None:  # the smoother's re-ordered backward pass carries none
        assert got.gated is None
    else:
        assert got.gated is not None and np.array_equal(got.gated, ref.gated)
    assert got.warnings == ref.warnings


@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_matches_numpy_on_every_scenario(name: str) -> None:
    params, fixes = scenario(name)
    ref = zsb_filter(params, fixes)
    got = compiled.zsb_filter_compiled(params, fixes)
    assert_same(got, ref)
    np.testing.assert_allclose(got.alpha.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("vector_min", [1, 10**9], ids=["vector-log-exp", "libm-log-exp"])
@pytest.mark.parametrize("name", ["large_q_a", "m201", "relative_baro_h0", "q_a_underflow"])
def test_both_log_exp_paths_match_numpy(name: str, vector_min: int) -> None:
    params, fixes = scenario(name)
    assert_same(compiled._filter(params, fixes, vector_min), zsb_filter(params, fixes))


def test_gate_matches_numpy_and_marks_the_same_fixes() -> None:
    fixes, outliers = _gate_scenario()
    params = _params(nis_gate=100.0)
    ref = zsb_filter(params, fixes)
    got = compiled.zsb_filter_compiled(params, fixes)
    assert got.gated is not None
    assert np.flatnonzero(got.gated).tolist() == outliers
    assert_same(got, ref)
    assert any("innovation gate" in w for w in got.warnings)


def test_first_fix_is_never_gated() -> None:
    fixes, _ = _gate_scenario()
    z_ref = fixes.z_ref_m.copy()
    z_ref[0] += 5000.0
    bad_first = dataclasses.replace(fixes, z_ref_m=z_ref)
    params = _params(nis_gate=1.0, b_init_m=0.0, p_b_init_m2=1.0)
    got = compiled.zsb_filter_compiled(params, bad_first)
    assert got.gated is not None and not got.gated[0]
    assert_same(got, zsb_filter(params, bad_first))


def sweep_cases() -> list[tuple[int, int, float, bool, float]]:
    cases = []
    for seed, m in enumerate((1, 2, 7, 41, 201)):
        for q_a_per_s in (0.0, 1e-12, 1e-9, 1e-6, 1e-4):
            for given_b in (False, True):
                gate = 25.0 if (seed + given_b) % 2 else 0.0
                cases.append((seed, m, q_a_per_s, given_b, gate))
    return cases


@pytest.mark.parametrize(("seed", "m", "q_a_per_s", "given_b", "gate"), sweep_cases())
def test_seeded_sweep_matches_numpy(
    seed: int, m: int, q_a_per_s: float, given_b: bool, gate: float
) -> None:
    rng = np.random.default_rng(seed)
    fixes = simulate(100 + seed, 120, a_true=float(rng.uniform(-0.03, 0.03)))
    params = make_params(
        a_grid=ZsbParams.make_grid(-0.05, 0.05, m),
        q_a_per_s=q_a_per_s,
        q_a_per_m=q_a_per_s / 10.0,
        a_init=float(rng.uniform(-0.01, 0.01)),
        b_init_m=float(rng.normal(5.0, 3.0)) if given_b else None,
        nis_gate=gate,
    )
    assert_same(compiled.zsb_filter_compiled(params, fixes), zsb_filter(params, fixes))


def test_weights_far_below_the_largest_are_dropped_not_kept() -> None:
    """A flight at 3 km with 0.3 m GPS: the weights fall off by hundreds of log units
    across the grid. The numpy form keeps weights down to exp(-745); the kernel sets those
    below exp(-600) of the largest to 0.

    At 3 km the innovation is the difference of two 4500 m altitudes, so a last-bit
    difference in a^ZSB shows up ~4500 times larger in it (and in the NIS): there the
    numpy form and the independent plain-loop reference of test_filter_zsb.py already
    differ by ~1e-12. The kernel is held to the same closeness to numpy as that reference.
    """
    fixes = simulate(21, 200, base_m=3000.0, swing_m=1500.0, gps_sd_m=(0.3, 0.5))
    params = make_params(a_grid=ZsbParams.make_grid(-0.05, 0.05, 201), q_a_per_s=1e-5)
    ref = zsb_filter(params, fixes)
    got = compiled.zsb_filter_compiled(params, fixes)
    tiny = (ref.alpha > 0.0) & (ref.alpha < math.exp(-601.0))
    assert tiny.any()  # the numpy form has such weights here
    assert np.all(got.alpha[tiny] == 0.0)
    assert got.alpha[got.alpha > 0.0].min() > math.exp(-601.0)
    np.testing.assert_allclose(got.alpha, ref.alpha, rtol=0, atol=1e-12)
    plain = ref_filter(to_ref(params), fix_rows(fixes))
    for name in FIELDS:
        r = getattr(ref, name)
        ref_dev = np.max(np.abs(np.array([e.values[name] for e in plain]) - r))
        dev = np.max(np.abs(getattr(got, name) - r))
        assert dev <= max(TOL + TOL * np.max(np.abs(r)), 4.0 * ref_dev), (name, dev, ref_dev)


def test_empty_input_and_read_only_arrays() -> None:
    params, fixes = scenario("realistic_auto_b")
    empty = FixInputs(*(np.zeros(0) for _ in range(5)))
    out = compiled.zsb_filter_compiled(params, empty)
    assert len(out) == 0 and out.alpha.shape == (0, params.m)
    frozen = {}
    for f in dataclasses.fields(fixes):
        arr = getattr(fixes, f.name).copy()
        arr.setflags(write=False)
        frozen[f.name] = arr
    assert_same(
        compiled.zsb_filter_compiled(params, FixInputs(**frozen)), zsb_filter(params, fixes)
    )


def test_bad_measurements_raise_the_same_value_errors() -> None:
    params, fixes = scenario("realistic_auto_b")
    bad = fixes.z_ref_m.copy()
    bad[3] = np.nan
    broken = dataclasses.replace(fixes, z_ref_m=bad)
    with pytest.raises(ValueError, match="altitudes must be finite"):
        compiled.zsb_filter_compiled(params, broken)
    with pytest.raises(ValueError, match="altitudes must be finite"):
        zsb_filter(params, broken)
    neg = dataclasses.replace(fixes, dt_s=-fixes.dt_s)
    with pytest.raises(ValueError, match="dt_s must be finite"):
        compiled.zsb_filter_compiled(params, neg)
    # R_o = 0, R_ref = 0, P = 0, Q_b = 0: S_i = 0 at the first epoch.
    zero = make_params(r_o_m2=0.0, p_b_init_m2=0.0, q_b_per_m=0.0, q_b_per_s=0.0)
    flat = dataclasses.replace(fixes, r_ref_m2=np.zeros(len(fixes)))
    for form in (zsb_filter, compiled.zsb_filter_compiled):
        with pytest.raises(ValueError, match="innovation variance is not positive"):
            form(zero, flat)


# --- the dispatcher ------------------------------------------------------------------


def test_dispatcher_runs_the_chosen_kernel() -> None:
    params, fixes = scenario("large_q_a")
    assert KERNELS == ("auto", "compiled", "numpy")
    assert compiled_status() == (True, "")
    assert resolve_kernel("auto") == "compiled"
    assert resolve_kernel("numpy") == "numpy"
    ref = zsb_filter(params, fixes)
    by_numpy = run_zsb_filter(params, fixes, "numpy")
    assert np.array_equal(by_numpy.b_m, ref.b_m) and np.array_equal(by_numpy.alpha, ref.alpha)
    fast = compiled.zsb_filter_compiled(params, fixes)
    for name in ("auto", "compiled"):
        got = run_zsb_filter(params, fixes, name)
        assert np.array_equal(got.b_m, fast.b_m) and np.array_equal(got.alpha, fast.alpha)
    with pytest.raises(ValueError, match="unknown kernel 'fortran'"):
        run_zsb_filter(params, fixes, "fortran")
    with pytest.raises(ValueError, match="no compiled form of 'offset'"):
        resolve_kernel("auto", "offset")


def test_dispatcher_falls_back_when_the_compiled_kernel_cannot_load(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    params, fixes = scenario("realistic_auto_b")
    monkeypatch.setattr(dispatch, "_loaded", {})
    dispatch.use_compiled("zsb", None, "ImportError: No module named 'numba'")
    assert compiled_status() == (False, "ImportError: No module named 'numba'")
    assert resolve_kernel("auto") == "numpy"
    ref = zsb_filter(params, fixes)
    assert np.array_equal(run_zsb_filter(params, fixes).b_m, ref.b_m)
    with pytest.raises(ValueError, match=r"compiled ZSB kernel is not available.*numba"):
        run_zsb_filter(params, fixes, "compiled")


def test_dispatcher_gives_up_a_kernel_that_fails_while_running(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    params, fixes = scenario("realistic_auto_b")

    def broken(p: ZsbParams, f: FixInputs) -> ZsbOutput:
        raise RuntimeError("cache file truncated")

    monkeypatch.setattr(dispatch, "_loaded", {})
    dispatch.use_compiled("zsb", broken)
    with pytest.raises(RuntimeError, match="truncated"):
        run_zsb_filter(params, fixes, "compiled")  # asked for explicitly: no fallback
    out = run_zsb_filter(params, fixes, "auto")
    assert np.array_equal(out.b_m, zsb_filter(params, fixes).b_m)
    ok, reason = compiled_status()
    assert not ok and "RuntimeError while running: cache file truncated" in reason
    # Input errors are the caller's: raised, not swallowed, in both forms.
    dispatch.use_compiled("zsb", compiled.zsb_filter_compiled)
    bad = dataclasses.replace(fixes, r_ref_m2=-fixes.r_ref_m2 - 1.0)
    with pytest.raises(ValueError, match="r_ref_m2 must be finite"):
        run_zsb_filter(params, bad, "auto")
    assert compiled_status() == (True, "")


@pytest.mark.parametrize("name", ["realistic_auto_b", "m201"])
def test_smoother_through_either_kernel(name: str) -> None:
    params, fixes = scenario(name)
    ref = zsb_smooth(params, fixes, kernel="numpy")
    got = zsb_smooth(params, fixes, kernel="compiled")
    for field in ("a", "a_var", "b_m", "b_var_m2", "cov_ab_m", "state_cov", "gps_err_m"):
        np.testing.assert_allclose(getattr(got, field), getattr(ref, field), rtol=TOL, atol=TOL)


def test_imm_through_the_dispatcher(monkeypatch: pytest.MonkeyPatch) -> None:
    from zsb_replay.filter import imm_filter, run_imm_filter

    params, fixes = scenario("large_q_a")
    ref = imm_filter(params, fixes)
    assert np.array_equal(run_imm_filter(params, fixes, "numpy").mu, ref.mu)
    assert resolve_kernel("auto", "imm") == "compiled"
    fast = run_imm_filter(params, fixes, "compiled")
    np.testing.assert_allclose(fast.b_m, ref.b_m, rtol=TOL)
    monkeypatch.setattr(dispatch, "_loaded", {})
    dispatch.use_compiled("imm", None, "ImportError: numba")
    assert np.array_equal(run_imm_filter(params, fixes, "auto").mu, ref.mu)  # fell back
    with pytest.raises(ValueError, match="compiled IMM kernel is not available"):
        run_imm_filter(params, fixes, "compiled")


# --- the environment switch and the on-disk cache (fresh interpreters) ---------------


def _python(code: str, env: dict[str, str], timeout: float = 120.0) -> dict[str, Any]:
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=timeout,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    doc: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    doc["stderr"] = res.stderr
    return doc


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import make_streams

    from zsb_replay.writers import write_flight

    path = tmp_path_factory.mktemp("kernel") / "flight.csv"
    write_flight(path, make_streams(400, 80, seed=3), "csv")
    return path


REPLAY = (
    "import json, logging, sys\n"
    "{pre}\n"
    "logging.basicConfig(level=logging.DEBUG, stream=sys.stderr)\n"
    "from zsb_replay.pipeline import replay\n"
    "r = replay({log!r})\n"
    "print(json.dumps({{'kernel': r.kernel, 'numba': 'numba' in sys.modules,\n"
    "                  'b': float(r.zsb.b_m[-1])}}))\n"
)


def test_env_numpy_never_imports_numba(small_log: Path) -> None:
    doc = _python(REPLAY.format(pre="", log=str(small_log)), {"ZSB_REPLAY_KERNEL": "numpy"})
    assert doc["kernel"] == "numpy"
    assert doc["numba"] is False
    fast = _python(REPLAY.format(pre="", log=str(small_log)), {"ZSB_REPLAY_KERNEL": ""})
    assert fast["kernel"] == "compiled"
    assert fast["numba"] is True
    assert math.isclose(float(fast["b"]), float(doc["b"]), rel_tol=1e-12, abs_tol=1e-12)


def test_without_numba_the_numpy_form_runs_and_says_why(small_log: Path) -> None:
    pre = "sys.modules['numba'] = None  # as if numba were not installed"
    doc = _python(REPLAY.format(pre=pre, log=str(small_log)), {"ZSB_REPLAY_KERNEL": "auto"})
    assert doc["kernel"] == "numpy"
    assert "compiled kernel not available" in str(doc["stderr"])
    assert "numba" in str(doc["stderr"])


def test_bad_env_value_is_a_config_error(monkeypatch: pytest.MonkeyPatch, small_log: Path) -> None:
    from zsb_replay.errors import ConfigError
    from zsb_replay.kernel import kernel_from_env
    from zsb_replay.pipeline import replay

    monkeypatch.setenv("ZSB_REPLAY_KERNEL", "gpu")
    with pytest.raises(ConfigError, match="ZSB_REPLAY_KERNEL='gpu' is not a kernel"):
        kernel_from_env()
    with pytest.raises(ConfigError, match="ZSB_REPLAY_KERNEL"):
        replay(small_log)
    monkeypatch.setenv("ZSB_REPLAY_KERNEL", " Numpy ")
    assert kernel_from_env() == "numpy"
    assert replay(small_log).kernel == "numpy"


CACHE_RUN = (
    "import json, sys\n"
    "from pathlib import Path\n"
    "import zsb_replay.kernel as K\n"
    "K._numba_cache_candidates = lambda: [Path('/dev/null/pkg'), Path('/dev/null/home')]\n"
    "chosen = K.prepare_cache_dir()\n"
    "from zsb_replay.filter import _compiled_zsb as C\n"
    "import test_filter_zsb as T\n"
    "p, f = T.scenario('large_q_a')\n"
    "C.zsb_filter_compiled(p, f)\n"
    "st = C._zsb_loop.stats\n"
    "print(json.dumps({'dir': chosen, 'hits': sum(st.cache_hits.values()),\n"
    "                  'misses': sum(st.cache_misses.values())}))\n"
)


def test_read_only_install_caches_in_a_private_temp_folder(tmp_path: Path) -> None:
    """Package and home not writable: NUMBA_CACHE_DIR goes to a private temp folder, the
    first run compiles into it and the next one loads from it (no compile per run)."""
    env = {
        "TMPDIR": str(tmp_path),
        "PYTHONPATH": os.pathsep.join(
            [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]
        ),
    }
    env_clean = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    first = _run_clean(CACHE_RUN, {**env_clean, **env})
    folder = Path(str(first["dir"]))
    assert folder.parent == tmp_path and folder.name.startswith("zsb-replay-numba-cache-")
    assert first["misses"] >= 1  # compiled on the first run...
    assert any(folder.rglob("*.nbi"))  # ...and cached there
    second = _run_clean(CACHE_RUN, {**env_clean, **env})
    assert second["dir"] == first["dir"]
    assert second["hits"] >= 1 and second["misses"] == 0  # loaded, not compiled


def _run_clean(code: str, env: dict[str, str]) -> dict[str, Any]:
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    out: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def test_prepare_cache_dir_leaves_a_writable_setup_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    from zsb_replay import kernel

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    # numba is already imported in this process: never touch its configuration.
    assert "numba" in sys.modules
    assert kernel.prepare_cache_dir() is None
    assert "NUMBA_CACHE_DIR" not in os.environ
    assert kernel._writable_dir(Path(kernel.__file__).parent)
    assert not kernel._writable_dir(Path("/dev/null/x"))


# --- compile once: the first compilation behind a file lock -------------------------


COLD_RUN = (
    "import json, logging, sys\n"
    "import numba  # imported before the barrier: only the compilation races\n"
    "import zsb_replay.kernel as K\n"
    "handler = logging.StreamHandler(sys.stderr)\n"
    "logging.getLogger('zsb_replay').addHandler(handler)\n"
    "logging.getLogger('zsb_replay').setLevel(logging.DEBUG)\n"
    "print('ready', flush=True)\n"
    "sys.stdin.readline()  # the barrier: every process is up before any compiles\n"
    "K.select_kernel('compiled')\n"
    "from zsb_replay.filter import _compiled_zsb as C\n"
    "st = C._zsb_loop.stats\n"
    "print(json.dumps({'hits': sum(st.cache_hits.values()),\n"
    "                  'misses': sum(st.cache_misses.values())}), flush=True)\n"
)


def test_concurrent_cold_processes_compile_once(tmp_path: Path) -> None:
    """4 cold processes (an empty NUMBA_CACHE_DIR) start their first kernel call together:
    exactly one compiles, the other three wait for the lock and load numba's cache."""
    cache = tmp_path / "numba-cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "ZSB_REPLAY_KERNEL": "auto"}
    errs = [(tmp_path / f"stderr{i}.txt").open("w") for i in range(4)]
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", COLD_RUN],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=err,  # a file: a full pipe could block a process holding the lock
            text=True,
            env=env,
        )
        for err in errs
    ]
    try:
        for proc in procs:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        for proc in procs:
            assert proc.stdin is not None
            proc.stdin.write("go\n")
            proc.stdin.flush()
        results = [proc.communicate(timeout=600) for proc in procs]
    finally:
        for proc, err in zip(procs, errs, strict=True):
            if proc.poll() is None:
                proc.kill()
            err.close()
    logs = [(tmp_path / f"stderr{i}.txt").read_text() for i in range(4)]
    for proc, log in zip(procs, logs, strict=True):
        assert proc.returncode == 0, log
    docs = [json.loads(out.strip().splitlines()[-1]) for out, _ in results]
    compiled_by = [d for d in docs if d["misses"] > 0]
    assert len(compiled_by) == 1, docs  # numba compiled in exactly one process...
    assert all(d["hits"] >= 1 for d in docs if d["misses"] == 0), docs  # ...the rest loaded
    assert sum("zsb kernel: compiling" in e for e in logs) == 1
    assert sum("compiled by another process" in e for e in logs) == 3
    assert len(list(cache.glob("zsb-replay-zsb-*.compiled"))) == 1
    # A warm process finds the marker and takes no lock (nothing to wait for).
    again = subprocess.run(
        [sys.executable, "-c", COLD_RUN.replace("sys.stdin.readline()", "pass")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=True,
    )
    warm = json.loads(again.stdout.strip().splitlines()[-1])
    assert warm["misses"] == 0 and warm["hits"] >= 1
    assert "compiling" not in again.stderr


def test_cold_batch_compiles_once(tmp_path: Path) -> None:
    """The first, cold ``zsb-replay batch`` with 2 workers compiles the kernel once, not
    once per worker (numba's own cache log counts the saves)."""
    from conftest import make_streams

    from zsb_replay.writers import write_flight

    archive = tmp_path / "flights"
    archive.mkdir()
    for seed in range(3):
        write_flight(archive / f"f{seed}.csv", make_streams(300, 60, seed=seed), "csv")
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"),
        "NUMBA_DEBUG_CACHE": "1",
        "ZSB_REPLAY_KERNEL": "auto",
    }
    res = subprocess.run(
        [sys.executable, "-m", "zsb_replay", "-q", "batch", str(archive), "-o",
         str(tmp_path / "out"), "--jobs", "2"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert len(list((tmp_path / "out").glob("f*.csv.parquet"))) == 3
    loop = re.compile(r"_compiled_\w+\.(\w+_loop)")
    saves = Counter(
        m.group(1) for x in res.stdout.splitlines() if "data saved" in x and (m := loop.search(x))
    )
    loads = Counter(
        m.group(1) for x in res.stdout.splitlines() if "data loaded" in x and (m := loop.search(x))
    )
    assert saves and set(saves.values()) == {1}, res.stdout  # each kernel compiled once
    assert sum(loads.values()) >= 1, res.stdout  # the other worker loaded what the first compiled


def test_compile_once_without_a_cache_folder_just_calls(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from zsb_replay import kernel

    calls: list[int] = []
    monkeypatch.setattr(kernel, "cache_folder", lambda: None)
    kernel.compile_once("zsb", lambda: calls.append(1))
    assert calls == [1]
    monkeypatch.setattr(kernel, "cache_folder", lambda: tmp_path / "c")
    kernel.compile_once("zsb", lambda: calls.append(2))  # compiles, leaves the marker
    kernel.compile_once("zsb", lambda: calls.append(3))  # loads
    assert calls == [1, 2, 3]
    assert (tmp_path / "c" / kernel.LOCK_NAME).is_file()
    assert len(list((tmp_path / "c").glob("zsb-replay-zsb-*.compiled"))) == 1
    with pytest.raises(RuntimeError, match="boom"):  # a failed compile leaves no marker
        kernel.compile_once("imm", lambda: (_ for _ in ()).throw(RuntimeError("boom")))
    assert not list((tmp_path / "c").glob("zsb-replay-imm-*.compiled"))


def test_private_temp_folder_refuses_a_shared_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import tempfile

    from zsb_replay import kernel

    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    folder = kernel.private_temp_folder()
    assert folder is not None and folder.parent == tmp_path
    assert (folder.stat().st_mode & 0o777) == 0o700
    folder.chmod(0o777)  # someone else could plant machine code in it
    assert kernel.private_temp_folder() is None
    folder.chmod(0o700)
    folder.rmdir()
    folder.symlink_to(tmp_path)  # a link is not this user's private folder either
    assert kernel.private_temp_folder() is None


BLAS_RUN = (
    "import json, sys\n"
    "cov_before = 'coverage' in sys.modules\n"
    "import zsb_replay.kernel as K\n"
    "K.SKIP_NUMBA_BLAS_CHECK = {skip}\n"
    "from zsb_replay.pipeline import replay\n"
    "r = replay({log!r})\n"
    "loaded = 'scipy.linalg' in sys.modules\n"
    "cov = 'coverage' in sys.modules\n"
    "import scipy.linalg\n"
    "try:\n"
    "    import coverage\n"
    "    cov_name = coverage.__name__\n"
    "except ImportError:\n"
    "    cov_name = None\n"
    "print(json.dumps({{'kernel': r.kernel, 'loaded': loaded, 'b': float(r.zsb.b_m[-1]),\n"
    "                  'linalg': scipy.linalg.__name__, 'cov_before': cov_before,\n"
    "                  'cov': cov, 'cov_name': cov_name}}))\n"
)


def test_console_command_skips_numbas_optional_imports(small_log: Path) -> None:
    """numba's start-up imports scipy.linalg to look for a BLAS, and coverage to report
    compiled lines; the console command hides both while numba starts (the kernels use no
    BLAS; a running measurement has imported coverage already, and it is then not hidden):
    same kernel, same numbers, and both still import afterwards."""
    pytest.importorskip("scipy")
    default = _python(BLAS_RUN.format(skip=False, log=str(small_log)), {})
    if not default["loaded"]:
        pytest.skip("this numba does not import scipy.linalg at start-up")
    skipped = _python(BLAS_RUN.format(skip=True, log=str(small_log)), {})
    assert skipped["loaded"] is False
    assert skipped["kernel"] == default["kernel"] == "compiled"
    assert skipped["b"] == default["b"]
    assert skipped["linalg"] == "scipy.linalg"
    if default["cov_name"] is not None and default["cov"] and not default["cov_before"]:
        # coverage is installed, numba imported it, and no measurement had loaded it
        assert skipped["cov"] is skipped["cov_before"]
        assert skipped["cov_name"] == "coverage"


def test_entry_sets_the_blas_skip(monkeypatch: pytest.MonkeyPatch) -> None:
    from zsb_replay import cli, kernel

    monkeypatch.setattr(kernel, "SKIP_NUMBA_BLAS_CHECK", False)
    monkeypatch.setattr(cli, "_DONE", [])  # no replay finished: entry() returns normally
    seen: list[bool] = []
    monkeypatch.setattr(cli, "main", lambda **kw: seen.append(kernel.SKIP_NUMBA_BLAS_CHECK))
    cli.entry()
    assert seen == [True]
