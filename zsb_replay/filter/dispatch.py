"""Which form of the ZSB time loop runs: the compiled kernel when it can, else numpy.

* ``"numpy"``: :func:`~zsb_replay.filter.zsb.zsb_filter`, the reference form.
* ``"compiled"``: :func:`~zsb_replay.filter._compiled_zsb.zsb_filter_compiled` (numba,
  cached on disk); an error if it cannot be loaded.
* ``"auto"`` (the default): the compiled kernel if it loads, else the numpy form.

The compiled module is imported on first use, not when this package is imported, so
code that never runs the filter never pays numba's import. Why it could not be loaded
is kept (:func:`compiled_status`) for the caller to log; this package itself does not
log or read the environment (the pipeline does: ``ZSB_REPLAY_KERNEL``, see
:mod:`zsb_replay.kernel`).
"""

from __future__ import annotations

from collections.abc import Callable

from .zsb import FixInputs, ZsbOutput, ZsbParams, zsb_filter

__all__ = [
    "KERNELS",
    "compiled_loaded",
    "compiled_status",
    "resolve_kernel",
    "run_zsb_filter",
    "use_compiled",
]

#: The kernel names :func:`run_zsb_filter` accepts.
KERNELS = ("auto", "compiled", "numpy")

_Filter = Callable[[ZsbParams, FixInputs], ZsbOutput]

# The outcome of the one attempt to load the compiled kernel: (function or None, reason).
_loaded: list[tuple[_Filter | None, str]] = []


def _load_compiled() -> tuple[_Filter | None, str]:
    """Import the compiled kernel once; (its filter function or None, why not)."""
    if not _loaded:
        try:
            from ._compiled_zsb import zsb_filter_compiled
        except Exception as exc:  # numba missing, no writable cache, a broken install
            _loaded.append((None, f"{type(exc).__name__}: {exc}"))
        else:
            _loaded.append((zsb_filter_compiled, ""))
    return _loaded[0]


def use_compiled(func: _Filter) -> None:
    """Use ``func`` as the compiled kernel from now on (instead of importing numba's).

    ``zsb_replay.native`` registers the kernel it loaded from its object-file cache this
    way; ``func`` must honour the :func:`~zsb_replay.filter.zsb.zsb_filter` contract.
    """
    _loaded[:] = [(func, "")]


def compiled_loaded() -> bool:
    """Whether a compiled kernel was loaded or registered already (imports nothing)."""
    return bool(_loaded) and _loaded[0][0] is not None


def _mark_broken(reason: str) -> None:
    """Stop using the compiled kernel for the rest of the process."""
    _loaded[:] = [(None, reason)]


def compiled_status() -> tuple[bool, str]:
    """Whether the compiled kernel is usable (loading it on first call), and why not.

    Returns:
        (True, "") or (False, the reason: the exception that loading or running it raised).
    """
    func, reason = _load_compiled()
    return func is not None, reason


def resolve_kernel(kernel: str = "auto") -> str:
    """The kernel that ``kernel`` stands for here: ``"compiled"`` or ``"numpy"``.

    Args:
        kernel: One of :data:`KERNELS`.

    Returns:
        ``"compiled"`` or ``"numpy"``.

    Raises:
        ValueError: An unknown name, or ``"compiled"`` when it cannot be loaded.
    """
    if kernel not in KERNELS:
        raise ValueError(f"unknown ZSB kernel {kernel!r}; choose from {', '.join(KERNELS)}")
    if kernel == "numpy":
        return "numpy"
    ok, reason = compiled_status()
    if ok:
        return "compiled"
    if kernel == "compiled":
        raise ValueError(f"the compiled ZSB kernel is not available ({reason})")
    return "numpy"


def run_zsb_filter(params: ZsbParams, fixes: FixInputs, kernel: str = "auto") -> ZsbOutput:
    """Run the ZSB recursion over every epoch with the chosen kernel.

    Both kernels give the same outputs to rounding (tested to 1e-12 at every epoch). With
    ``"auto"``, a compiled kernel that fails for any reason other than the caller's input
    (which raises :class:`ValueError` in both forms) is given up for the rest of the process
    and the numpy form runs instead; :func:`compiled_status` then says why.

    Args:
        params: Filter parameters.
        fixes: The measurements of every epoch, in time order.
        kernel: One of :data:`KERNELS`.

    Returns:
        The outputs at every epoch, as :func:`~zsb_replay.filter.zsb.zsb_filter`.

    Raises:
        ValueError: Malformed measurements (a caller bug), an unknown kernel name, or
            ``"compiled"`` when it cannot be loaded.
    """
    if params.form == "moving":
        # The moving form (algorithm.md §6) runs its numpy reference form.
        from .moving import moving_filter

        return moving_filter(params, fixes)
    if resolve_kernel(kernel) == "numpy":
        return zsb_filter(params, fixes)
    func, _ = _load_compiled()
    assert func is not None
    if kernel == "compiled":
        return func(params, fixes)
    try:
        return func(params, fixes)
    except ValueError:
        raise
    except Exception as exc:  # a broken cache or compiler: the numpy form still works
        _mark_broken(f"{type(exc).__name__} while running: {exc}")
        return zsb_filter(params, fixes)
