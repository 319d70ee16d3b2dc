"""The kernel a replay uses, from the environment, and numba's on-disk cache around it.

``ZSB_REPLAY_KERNEL`` = ``auto`` (default: the compiled numba kernel when it loads, else
the numpy form), ``compiled`` (the compiled kernel or an error) or ``numpy`` (the numpy
reference form; numba is then never imported). The decision itself is made in one place,
:mod:`zsb_replay.filter.dispatch`; this module, above the filter package, reads the
environment, prepares the cache folder, holds the file lock and logs.

The compiled kernels are cached by numba (``cache=True``): the first run after an install
or upgrade compiles them (a few seconds), later runs load them. numba looks for a writable
place in this order: ``NUMBA_CACHE_DIR`` if set, the ``__pycache__`` folder next to
``zsb_replay/filter/_compiled_*.py``, then its user-wide cache (``$XDG_CACHE_HOME/numba``
or ``~/.cache/numba``). When none of those is writable (a read-only install with a
read-only home), :func:`prepare_cache_dir` points ``NUMBA_CACHE_DIR`` at a private folder
in the temporary directory before numba is imported; if even that fails, the numpy form
runs and the reason is logged at debug level (``zsb-replay -vv``).

**Compile once.** Left alone, every cold process compiles at the same time (a batch of 8
workers: 8 compilations). :func:`compile_once` puts the first call of a kernel behind an
exclusive ``fcntl.flock`` on ``zsb-replay-compile.lock`` in that cache folder: the first
process compiles and leaves a marker (``zsb-replay-<estimator>-<key>.compiled``, keyed by
the kernels' source, its path, Python and numba); the others wait for the lock, find the
marker and load numba's cache. Once the marker exists no lock is taken at all. Deleting
the cache folder deletes the marker with it; a marker left behind by hand-deleted numba
files only costs what it costs without the lock (each cold process compiles, once).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import platform
import stat
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from .errors import ConfigError

__all__ = [
    "ENV_VAR",
    "LOCK_NAME",
    "SKIP_NUMBA_BLAS_CHECK",
    "cache_folder",
    "compile_once",
    "kernel_from_env",
    "prepare_cache_dir",
    "private_temp_folder",
    "select_kernel",
]

logger = logging.getLogger(__name__)

#: The environment variable that chooses the kernel.
ENV_VAR = "ZSB_REPLAY_KERNEL"

#: The lock file, in the cache folder, that the first compilation is made behind.
LOCK_NAME = "zsb-replay-compile.lock"

_FILTER_DIR = Path(__file__).resolve().parent / "filter"

#: Set by the console command (:func:`zsb_replay.cli.entry`), which owns its process: numba's
#: start-up then skips its check for a BLAS and its coverage support (see
#: :func:`_numba_start_up`).
SKIP_NUMBA_BLAS_CHECK = False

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
    in_tree = _FILTER_DIR / "__pycache__"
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


def cache_folder() -> Path | None:
    """The folder numba caches the kernels in (its own order), or None when none is writable."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    return next((p for p in _numba_cache_candidates() if _writable_dir(p)), None)


def _marker_key() -> str:
    """What the cached kernels depend on: their source and its path, Python, numba."""
    digest = hashlib.sha256()
    for source in sorted(_FILTER_DIR.glob("_compiled_*.py")):
        digest.update(str(source).encode() + b"\0" + source.read_bytes() + b"\0")
    numba = sys.modules.get("numba")
    for part in (sys.version, platform.machine(), getattr(numba, "__version__", "?")):
        digest.update(str(part).encode() + b"\0")
    return digest.hexdigest()[:24]


def _take_lock(path: Path) -> int | None:
    """Open ``path`` (created if needed) and wait for an exclusive ``flock`` on it.

    Returns:
        The file descriptor holding the lock (closing it releases the lock; so does the
        process ending), or None where ``fcntl`` does not exist (no lock).
    """
    try:
        import fcntl
    except ImportError:  # not POSIX
        return None
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        os.close(fd)
        raise
    return fd


def _write_marker(path: Path) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(f"compiled by pid {os.getpid()} at {time.time():.0f}\n")
    os.replace(tmp, path)


def compile_once(estimator: str, first_call: Callable[[], None]) -> None:
    """Make a compiled kernel's first call, compiling it at most once across processes.

    A :data:`~zsb_replay.filter.dispatch.CompileGuard` (see the module docstring). Without
    a usable cache folder or lock, ``first_call`` just runs.

    Args:
        estimator: The kernel's name (``"zsb"``, ``"imm"``), part of the marker's name.
        first_call: Compiles the kernel or loads it from numba's cache.
    """
    folder = cache_folder()
    if folder is None:
        first_call()
        return
    marker = folder / f"zsb-replay-{estimator}-{_marker_key()}.compiled"
    if marker.is_file():
        first_call()  # compiled before: numba loads its cache
        return
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = _take_lock(folder / LOCK_NAME)
    except OSError as exc:
        logger.debug("no compile lock in %s (%s): compiling without it", folder, exc)
        first_call()
        return
    try:
        if marker.is_file():  # another process compiled it while this one waited
            logger.debug("%s kernel: compiled by another process; loading the cache", estimator)
            first_call()
            return
        logger.debug("%s kernel: compiling (first run; cached in %s)", estimator, folder)
        t = time.perf_counter()
        first_call()
        logger.debug("%s kernel: compiled in %.1f s", estimator, time.perf_counter() - t)
        try:
            _write_marker(marker)
        except OSError as exc:
            logger.debug("cannot write the compile marker %s: %s", marker, exc)
    finally:
        if fd is not None:
            os.close(fd)  # releases the lock


@contextlib.contextmanager
def _numba_start_up() -> Iterator[None]:
    """Around a kernel's import and first call: numba's start-up without two optional looks.

    * The first call loads numba's lowering registries; one of them checks for a BLAS by
      importing ``scipy.linalg`` when SciPy is installed (with ``numpy.f2py``: 0.1-0.45 s
      on the 2-core benchmark machine, a tenth of a one-hour replay). The kernels use no
      BLAS.
    * ``import numba`` imports ``coverage`` when it is installed (0.15-0.18 s there) to
      tell a running measurement which lines of compiled code ran. A measurement that runs
      has imported ``coverage`` already; then it is not hidden.

    With :data:`SKIP_NUMBA_BLAS_CHECK` set, whichever of the two is not loaded yet is hidden
    (import -> ImportError) while numba starts (for ``scipy.linalg``: only before numba's
    registries are loaded): numba then runs without a BLAS in this process (numba code
    calling ``np.dot`` or ``np.linalg`` would fail here, which is why only the console
    command, whose process is only a replay, sets it) and without coverage support, and
    both modules import normally afterwards.
    """
    hide: list[str] = []
    if SKIP_NUMBA_BLAS_CHECK:
        if "scipy.linalg" not in sys.modules and "numba.np.arraymath" not in sys.modules:
            hide.append("scipy.linalg")
        if "coverage" not in sys.modules and "numba" not in sys.modules:
            hide.append("coverage")
    for name in hide:
        sys.modules[name] = None  # type: ignore[assignment]  # import -> ImportError
    try:
        yield
    finally:
        for name in hide:
            placeholder: object = sys.modules.get(name, sys)
            if placeholder is None:
                del sys.modules[name]


def select_kernel(kernel: str | None = None, estimator: str = "zsb") -> str:
    """Resolve the kernel an estimator will use, loading the compiled one if it is wanted.

    Args:
        kernel: ``"auto"``, ``"compiled"`` or ``"numpy"``; None reads ``ZSB_REPLAY_KERNEL``.
        estimator: Whose kernel (a name of :data:`zsb_replay.filter.dispatch.COMPILED`).

    Returns:
        ``"compiled"`` or ``"numpy"``.

    Raises:
        ConfigError: An unknown name, or ``compiled`` when it cannot be loaded.
    """
    from .filter import dispatch

    name = kernel_from_env() if kernel is None else kernel
    if name not in _CHOICES:
        raise ConfigError(f"unknown ZSB kernel {name!r}; choose from {', '.join(_CHOICES)}")
    if name != "numpy" and not dispatch.compiled_loaded(estimator):
        prepare_cache_dir()
        with _numba_start_up():
            dispatch.load_compiled(estimator, compile_once)
    try:
        resolved = dispatch.resolve_kernel(name, estimator)
    except ValueError as exc:
        raise ConfigError(f"{exc}; set {ENV_VAR}=numpy to use the numpy form") from None
    if resolved == "numpy" and name == "auto":
        why = dispatch.compiled_status(estimator)[1]
        logger.debug("%s kernel: numpy (compiled kernel not available: %s)", estimator, why)
    else:
        logger.debug("%s kernel: %s", estimator, resolved)
    return resolved
