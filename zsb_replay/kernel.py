"""Which ZSB kernel a replay uses, from the environment: ``ZSB_REPLAY_KERNEL``.

``ZSB_REPLAY_KERNEL`` = ``auto`` (default: the compiled numba kernel when it loads, else
the numpy form), ``compiled`` (the compiled kernel or an error) or ``numpy`` (the numpy
reference form; numba is then never imported).

The compiled kernel is cached on disk the first time it runs (about a second), so later
runs only load it: as a native object file loaded with llvmlite alone when possible
(:mod:`zsb_replay.native`, ~0.03 s; ``ZSB_REPLAY_NATIVE=0`` turns that off), else through
numba's own cache (~0.26 s: importing numba and its registries). numba looks for a
writable place in this order: ``NUMBA_CACHE_DIR`` if set, the ``__pycache__`` folder next to
``zsb_replay/filter/_compiled_zsb.py``, then its user-wide cache (``$XDG_CACHE_HOME/numba``
or ``~/.cache/numba``). When none of those is writable (a read-only install with a
read-only home), :func:`prepare_cache_dir` points ``NUMBA_CACHE_DIR`` at a private folder
in the temporary directory before numba is imported; if even that fails, the numpy form
runs and the reason is logged at debug level (``zsb-replay -vv``).
"""

from __future__ import annotations

import logging
import os
import stat
import sys
import tempfile
from pathlib import Path

from .errors import ConfigError

__all__ = [
    "ENV_VAR",
    "kernel_from_env",
    "prepare_cache_dir",
    "private_temp_folder",
    "select_kernel",
]

logger = logging.getLogger(__name__)

#: The environment variable that chooses the kernel.
ENV_VAR = "ZSB_REPLAY_KERNEL"

_CHOICES = ("auto", "compiled", "numpy")


def kernel_from_env() -> str:
    """The kernel named by ``ZSB_REPLAY_KERNEL`` (``"auto"`` when unset or empty).

    Returns:
        ``"auto"``, ``"compiled"`` or ``"numpy"``.

    Raises:
        ConfigError: Any other value.
    """
    value = os.environ.get(ENV_VAR, "").strip().lower()
    if not value:
        return "auto"
    if value not in _CHOICES:
        raise ConfigError(
            f"{ENV_VAR}={os.environ[ENV_VAR]!r} is not a kernel; set it to one of "
            f"{', '.join(_CHOICES)} (or unset it)"
        )
    return value


def _writable_dir(path: Path) -> bool:
    """Whether ``path`` is, or could be created as, a directory we can write into."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate.is_dir() and os.access(candidate, os.W_OK | os.X_OK)
    return False


def private_temp_folder() -> Path | None:
    """This user's cache folder in the temporary directory, created if needed.

    The temporary directory is shared: a folder there is used only if it is a real
    directory (not a link), owned by this user and writable by nobody else, since what is
    cached in it is machine code this process will run.

    Returns:
        The folder, or None when it cannot be made or is not safe to use.
    """
    uid = os.getuid() if hasattr(os, "getuid") else None
    folder = Path(tempfile.gettempdir()) / f"zsb-replay-numba-cache-{uid or 'user'}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        st = folder.lstat()
    except OSError as exc:
        logger.debug("no private cache folder (%s): %s", folder, exc)
        return None
    if not stat.S_ISDIR(st.st_mode) or (uid is not None and st.st_uid != uid):
        logger.debug("%s is not a directory of this user: not used", folder)
        return None
    if st.st_mode & 0o022:
        logger.debug("%s is writable by others: not used", folder)
        return None
    return folder if _writable_dir(folder) else None


def _numba_cache_candidates() -> list[Path]:
    """Where numba would cache the kernel without NUMBA_CACHE_DIR (in its order)."""
    in_tree = Path(__file__).resolve().parent / "filter" / "__pycache__"
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [in_tree, Path(xdg) / "numba"]


def prepare_cache_dir() -> str | None:
    """Give numba a writable cache folder when it would find none (before it is imported).

    Does nothing when numba is already imported, when ``NUMBA_CACHE_DIR`` is set, or when
    one of numba's own locations is writable.

    Returns:
        The folder ``NUMBA_CACHE_DIR`` was set to, or None when it was left alone.
    """
    if "numba" in sys.modules or os.environ.get("NUMBA_CACHE_DIR"):
        return None
    if any(_writable_dir(p) for p in _numba_cache_candidates()):
        return None
    fallback = private_temp_folder()
    if fallback is None:
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(fallback)
    logger.debug("numba cache: the package and home folders are read-only; using %s", fallback)
    return str(fallback)


def select_kernel(kernel: str | None = None) -> str:
    """Resolve the kernel a replay will use, loading the compiled one if it is wanted.

    Args:
        kernel: ``"auto"``, ``"compiled"`` or ``"numpy"``; None reads ``ZSB_REPLAY_KERNEL``.

    Returns:
        ``"compiled"`` or ``"numpy"``.

    Raises:
        ConfigError: An unknown name, or ``compiled`` when it cannot be loaded.
    """
    from .filter.dispatch import compiled_loaded, compiled_status, resolve_kernel, use_compiled

    name = kernel_from_env() if kernel is None else kernel
    if name not in _CHOICES:
        raise ConfigError(f"unknown ZSB kernel {name!r}; choose from {', '.join(_CHOICES)}")
    if name != "numpy" and not compiled_loaded():
        from .native import build_native_kernel, load_native_kernel

        native = load_native_kernel()  # without numba: ~0.03 s instead of ~0.26 s
        if native is None:
            prepare_cache_dir()
            native = build_native_kernel()  # imports numba; the next run loads the file
        if native is not None:
            use_compiled(native)
    try:
        resolved = resolve_kernel(name)
    except ValueError as exc:
        raise ConfigError(f"{exc}; set {ENV_VAR}=numpy to use the numpy form") from None
    if resolved == "numpy" and name == "auto":
        logger.debug("ZSB kernel: numpy (compiled kernel not available: %s)", compiled_status()[1])
    else:
        logger.debug("ZSB kernel: %s", resolved)
    return resolved
