"""Which form of an estimator's time loop runs: the compiled kernel when it can, else numpy.

This is the one place that decides it. Estimators with a compiled (numba) form, by name
(:data:`COMPILED`):

* ``"zsb"``: the paper's ZSB recursion (algorithm.md §2),
  :func:`~zsb_replay.filter.zsb.zsb_filter` /
  :func:`~zsb_replay.filter._compiled_zsb.zsb_filter_compiled`;
* ``"moving"``: the generalised ZSB with a moving node set (algorithm.md §6, §8, §11), the
  default form, :func:`~zsb_replay.filter.moving.moving_filter` /
  :func:`~zsb_replay.filter._compiled_moving.moving_filter_compiled`;
* ``"imm"``: the IMM comparator (algorithm.md §5), :func:`~zsb_replay.filter.imm.imm_filter`
  / :func:`~zsb_replay.filter._compiled_imm.imm_filter_compiled`;
* ``"kf2"`` and ``"kf2_rts"``: the two-state Kalman comparator and its RTS smoother
  (algorithm.md §5), :func:`~zsb_replay.filter.kf2.kf2_filter` /
  :func:`~zsb_replay.filter._compiled_kf2.kf2_filter_compiled` and
  :func:`~zsb_replay.filter.kf2.kf2_rts` /
  :func:`~zsb_replay.filter._compiled_kf2.kf2_rts_compiled` (one module, loaded and
  warmed separately: a run without ``--smooth`` never loads the smoother);
* ``"zsb_rts"``: the backward pass of the ZSB's RTS smoother (algorithm.md §7, either
  form), :func:`~zsb_replay.filter.rts.rts_backward` /
  :func:`~zsb_replay.filter._compiled_rts.rts_backward_compiled` (tuning smooths once per
  cross-validation fold and candidate).

:func:`run_zsb_filter` runs the form ``params.form`` names (:func:`estimator_of`).

Kernel names (:data:`KERNELS`):

* ``"numpy"``: the numpy form, the reference the compiled one is tested against;
* ``"compiled"``: the compiled form; an error if it cannot be loaded;
* ``"auto"`` (the default): the compiled form if it loads, else the numpy form; a compiled
  form that fails while running (anything but the caller's own :class:`ValueError`) is
  given up for the rest of the process and the numpy form runs instead.

A compiled module is imported on first use, not when this package is imported, so code
that never runs a filter never pays numba's import. :func:`load_compiled` imports it and
makes its first call (numba compiles it, or loads it from its on-disk cache, there);
the caller may pass a ``guard`` that runs that first call once across processes (the
pipeline's :func:`zsb_replay.kernel.select_kernel` does it behind a file lock). Why a
form could not be loaded is kept (:func:`compiled_status`) for the caller to log: this
package itself does not log, read the environment or touch files.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .imm import ImmOutput, imm_filter
from .kf2 import Kf2Output, kf2_filter, kf2_rts
from .moving import moving_filter
from .rts import rts_backward
from .zsb import F64, FixInputs, ZsbOutput, ZsbParams, zsb_filter

__all__ = [
    "COMPILED",
    "KERNELS",
    "CompileGuard",
    "FirstCall",
    "compiled_loaded",
    "compiled_status",
    "estimator_of",
    "load_compiled",
    "resolve_kernel",
    "run_imm_filter",
    "run_kf2_filter",
    "run_kf2_rts",
    "run_rts_backward",
    "run_zsb_filter",
    "use_compiled",
]

#: The kernel names the ``run_*`` functions accept.
KERNELS = ("auto", "compiled", "numpy")

#: Estimators with a compiled form -> the module of ``zsb_replay.filter`` that holds it.
COMPILED = {
    "zsb": "_compiled_zsb",
    "moving": "_compiled_moving",
    "imm": "_compiled_imm",
    "kf2": "_compiled_kf2",
    "kf2_rts": "_compiled_kf2",
    "zsb_rts": "_compiled_rts",
}

#: The first call of a compiled form: compiles it, or loads it from numba's cache.
FirstCall = Callable[[], None]

#: ``guard(estimator, first_call)`` runs ``first_call`` (once across processes, say).
CompileGuard = Callable[[str, FirstCall], None]

# The outcome of the one attempt to load each compiled form: (function or None, reason).
_loaded: dict[str, tuple[Callable[..., Any] | None, str]] = {}


def _check_estimator(estimator: str) -> None:
    if estimator not in COMPILED:
        raise ValueError(f"no compiled form of {estimator!r}; known: {', '.join(COMPILED)}")


def _import(estimator: str) -> tuple[Callable[..., Any], FirstCall]:
    """Import the compiled module of ``estimator``: (its filter function, its first call)."""
    if estimator == "zsb":
        from . import _compiled_zsb

        return _compiled_zsb.zsb_filter_compiled, _compiled_zsb.first_call
    if estimator == "moving":
        from . import _compiled_moving

        return _compiled_moving.moving_filter_compiled, _compiled_moving.first_call
    if estimator == "imm":
        from . import _compiled_imm

        return _compiled_imm.imm_filter_compiled, _compiled_imm.first_call
    if estimator == "zsb_rts":
        from . import _compiled_rts

        return _compiled_rts.rts_backward_compiled, _compiled_rts.first_call
    from . import _compiled_kf2

    if estimator == "kf2":
        return _compiled_kf2.kf2_filter_compiled, _compiled_kf2.first_call
    return _compiled_kf2.kf2_rts_compiled, _compiled_kf2.first_call_rts


def load_compiled(estimator: str = "zsb", guard: CompileGuard | None = None) -> tuple[bool, str]:
    """Import and warm the compiled form of ``estimator`` (once per process).

    Args:
        estimator: A name of :data:`COMPILED`.
        guard: Runs the first call (compile or cache load); None calls it directly.

    Returns:
        (True, "") or (False, why not: the exception that importing or compiling raised).

    Raises:
        ValueError: An estimator without a compiled form.
    """
    _check_estimator(estimator)
    if estimator not in _loaded:
        try:
            compiled, first = _import(estimator)
            if guard is None:
                first()
            else:
                guard(estimator, first)
        except Exception as exc:  # numba missing, no writable cache, a broken install
            _loaded[estimator] = (None, f"{type(exc).__name__}: {exc}")
        else:
            _loaded[estimator] = (compiled, "")
    func, reason = _loaded[estimator]
    return func is not None, reason


def estimator_of(params: ZsbParams) -> str:
    """The compiled estimator that runs ``params``' form: ``"moving"`` or ``"zsb"`` (paper)."""
    return "moving" if params.form == "moving" else "zsb"


def use_compiled(estimator: str, func: Callable[..., Any] | None, reason: str = "") -> None:
    """Use ``func`` as the compiled form of ``estimator`` from now on (None: unavailable).

    For tests, and for a caller that loaded the form some other way; ``func`` must honour
    the contract of the numpy form.
    """
    _check_estimator(estimator)
    _loaded[estimator] = (func, reason if func is None else "")


def compiled_loaded(estimator: str = "zsb") -> bool:
    """Whether the compiled form was loaded already (imports nothing)."""
    return estimator in _loaded and _loaded[estimator][0] is not None


def compiled_status(estimator: str = "zsb") -> tuple[bool, str]:
    """Whether the compiled form is usable (loading it on first call), and why not.

    Returns:
        (True, "") or (False, the reason: the exception that loading or running it raised).
    """
    return load_compiled(estimator)


def resolve_kernel(kernel: str = "auto", estimator: str = "zsb") -> str:
    """The kernel that ``kernel`` stands for here: ``"compiled"`` or ``"numpy"``.

    Args:
        kernel: One of :data:`KERNELS`.
        estimator: A name of :data:`COMPILED`.

    Returns:
        ``"compiled"`` or ``"numpy"``.

    Raises:
        ValueError: An unknown name, or ``"compiled"`` when it cannot be loaded.
    """
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; choose from {', '.join(KERNELS)}")
    if kernel == "numpy":
        return "numpy"
    ok, reason = compiled_status(estimator)
    if ok:
        return "compiled"
    if kernel == "compiled":
        raise ValueError(f"the compiled {estimator.upper()} kernel is not available ({reason})")
    return "numpy"


def _run(estimator: str, kernel: str, numpy_form: Callable[..., Any], *args: Any) -> Any:
    """Run ``estimator`` with the chosen kernel (see the module docstring for ``auto``)."""
    if resolve_kernel(kernel, estimator) == "numpy":
        return numpy_form(*args)
    func = _loaded[estimator][0]
    assert func is not None
    if kernel == "compiled":
        return func(*args)
    try:
        return func(*args)
    except ValueError:
        raise
    except Exception as exc:  # a broken cache or compiler: the numpy form still works
        _loaded[estimator] = (None, f"{type(exc).__name__} while running: {exc}")
        return numpy_form(*args)


def run_zsb_filter(params: ZsbParams, fixes: FixInputs, kernel: str = "auto") -> ZsbOutput:
    """Run the ZSB filter of ``params.form`` over every fix with the chosen kernel.

    The moving form (algorithm.md §6) or the paper's recursion (§2); for either, both
    kernels give the same outputs to rounding (tested to 1e-12 at every fix).

    Args:
        params: Filter parameters.
        fixes: The measurements of every epoch, in time order.
        kernel: One of :data:`KERNELS`.

    Returns:
        The outputs at every fix, as :func:`~zsb_replay.filter.moving.moving_filter` or
        :func:`~zsb_replay.filter.zsb.zsb_filter`.

    Raises:
        ValueError: Malformed measurements (a caller bug), an unknown kernel name, or
            ``"compiled"`` when it cannot be loaded.
    """
    if params.form == "moving":
        moved: ZsbOutput = _run("moving", kernel, moving_filter, params, fixes)
        return moved
    out: ZsbOutput = _run("zsb", kernel, zsb_filter, params, fixes)
    return out


def run_rts_backward(
    x_f: F64,
    s_f: F64,
    gain: F64,
    p_pred: F64,
    f: F64,
    cut: NDArray[np.bool_],
    kernel: str = "auto",
) -> tuple[F64, F64]:
    """The ZSB smoother's backward pass (:func:`~zsb_replay.filter.rts.rts_backward`).

    Both kernels give the same outputs to rounding (tested to 1e-12 at every fix).

    Args:
        x_f: (n, 3) forward means of (a, b, e).
        s_f: (n, 3, 3) forward covariances.
        gain: (n-1, 3, 3) RTS gains.
        p_pred: (n-1, 3, 3) one-step predictions.
        f: (n, 3) diagonal of F at each fix.
        cut: (n,) re-acquisition fixes (not smoothed across).
        kernel: One of :data:`KERNELS`.

    Returns:
        (x_s (n, 3), s_s (n, 3, 3)).

    Raises:
        ValueError: An unknown kernel name, or ``"compiled"`` when it cannot be loaded.
    """
    out: tuple[F64, F64] = _run("zsb_rts", kernel, rts_backward, x_f, s_f, gain, p_pred, f, cut)
    return out


def run_imm_filter(params: ZsbParams, fixes: FixInputs, kernel: str = "auto") -> ImmOutput:
    """Run the IMM comparator (algorithm.md §5) over every fix with the chosen kernel.

    Both kernels give the same outputs to rounding (tested to 1e-12 at every fix).

    Args:
        params: Filter parameters.
        fixes: The fixes in time order.
        kernel: One of :data:`KERNELS`.

    Returns:
        The outputs at every fix, as :func:`~zsb_replay.filter.imm.imm_filter`.

    Raises:
        ValueError: Malformed measurements, an unknown kernel name, or ``"compiled"``
            when it cannot be loaded.
    """
    out: ImmOutput = _run("imm", kernel, imm_filter, params, fixes)
    return out


def run_kf2_filter(params: ZsbParams, fixes: FixInputs, kernel: str = "auto") -> Kf2Output:
    """Run the two-state Kalman comparator (algorithm.md §5) with the chosen kernel.

    Both kernels give the same outputs to rounding (tested to 1e-12 at every fix).

    Args:
        params: Filter parameters.
        fixes: The fixes in time order.
        kernel: One of :data:`KERNELS`.

    Returns:
        The outputs at every fix, as :func:`~zsb_replay.filter.kf2.kf2_filter`.

    Raises:
        ValueError: Malformed measurements, a non-positive innovation variance, an unknown
            kernel name, or ``"compiled"`` when it cannot be loaded.
    """
    out: Kf2Output = _run("kf2", kernel, kf2_filter, params, fixes)
    return out


def run_kf2_rts(
    params: ZsbParams, fixes: FixInputs, forward: Kf2Output, kernel: str = "auto"
) -> Kf2Output:
    """RTS-smooth a KF2 run (algorithm.md §5) with the chosen kernel.

    Both kernels give the same outputs to rounding (tested to 1e-12 at every fix).

    Args:
        params: The parameters of the filter run (for Q).
        fixes: The fixes it ran on.
        forward: The output of :func:`run_kf2_filter` (either kernel).
        kernel: One of :data:`KERNELS`.

    Returns:
        The smoothed estimates, as :func:`~zsb_replay.filter.kf2.kf2_rts`.

    Raises:
        ValueError: ``forward`` and ``fixes`` differ in length, an unknown kernel name, or
            ``"compiled"`` when it cannot be loaded.
    """
    out: Kf2Output = _run("kf2_rts", kernel, kf2_rts, params, fixes, forward)
    return out
