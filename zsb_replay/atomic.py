"""Atomic output: write to a temporary sibling, then rename over the final name.

Nothing is lost and nothing half-written is left behind: an existing output is refused
unless ``force`` is given, the temporary file (or directory, for ROS 2 bags) lives in the
same directory as the target (so the rename is atomic on one file system), and it is
removed when the write fails or is interrupted.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_output", "check_output_path"]


def check_output_path(path: Path, *, force: bool = False) -> None:
    """Refuse an output path that exists (unless ``force``) or whose directory is unusable.

    Args:
        path: The final output path.
        force: Allow replacing an existing output.

    Raises:
        OutputError: Exists without ``force``, is a directory where a file is expected,
            or its parent directory is missing or not writable.
    """
    if path.exists() and not force:
        raise OutputError(path, "output exists; pass --force to replace it or choose another path")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(path, f"directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(path, f"directory {parent} is not writable")


@contextlib.contextmanager
def atomic_output(path: Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it to ``path``.

    The caller writes a file (or creates a directory) at the yielded path. When the
    ``with`` block raises (including KeyboardInterrupt) the temporary is removed and the
    final path is untouched.

    Args:
        path: Final output path.
        force: Replace an existing output.

    Yields:
        The temporary path, in the same directory, named ``.<name>.<random>.tmp``.

    Raises:
        OutputError: See :func:`check_output_path`; also when the write fails with an
            OS error (disk full, permission denied).
    """
    check_output_path(path, force=force)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(path, "writer produced no output")  # pragma: no cover
        if path.is_dir() and not path.is_symlink():
            if not force:  # raced: appeared while writing
                raise OutputError(path, "output appeared while writing; not replacing it")
            shutil.rmtree(path)
        elif path.exists() and not force:
            raise OutputError(path, "output appeared while writing; not replacing it")
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise OutputError(path, f"cannot write output: {exc.strerror or exc}") from None
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp)
        elif tmp.exists() or tmp.is_symlink():
            tmp.unlink()
