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
import stat
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import OutputError
from .safety import check_not_input, kind_of

__all__ = ["atomic_output", "check_output_path"]


def check_output_path(
    path: Path,
    *,
    force: bool = False,
    inputs: Iterable[Path] = (),
    directory: bool = False,
) -> None:
    """Refuse an output path that would lose data or cannot be written.

    Refused whatever ``force`` says: the path is one of ``inputs`` or lies inside one
    (symbolic links and ``..`` resolved, hard links compared by inode), it is an existing
    directory (unless ``directory``: a ROS 2 bag directory being replaced by another), or
    it exists and is not a regular file (a device, a FIFO, a socket). An existing regular
    file is refused unless ``force``.

    Args:
        path: The final output path.
        force: Allow replacing an existing regular file.
        inputs: The inputs of this run (the log, a config file, ...).
        directory: The output is a directory (a ROS 2 bag); an existing bag directory (one
            holding ``metadata.yaml``) or an empty directory may then be replaced with
            ``force``.

    Raises:
        OutputError: See above; also when its parent directory is missing or not writable.
    """
    check_not_input(path, inputs)
    try:
        st = path.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(path, f"cannot use the output path: {exc.strerror or exc}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            replaceable = (
                directory
                and not path.is_symlink()
                and ((path / "metadata.yaml").is_file() or not any(path.iterdir()))
            )
            if not replaceable:
                raise OutputError(
                    path,
                    "is a directory; an output never replaces a directory (not even with "
                    "--force): name a file",
                )
        elif not stat.S_ISREG(st.st_mode):
            raise OutputError(
                path,
                f"is {kind_of(st.st_mode)}; only a regular file is ever replaced (not even "
                "with --force): name a file",
            )
        if not force:
            raise OutputError(
                path, "output exists; pass --force to replace it or choose another path"
            )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(path, f"directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(path, f"directory {parent} is not writable")


@contextlib.contextmanager
def atomic_output(
    path: Path,
    *,
    force: bool = False,
    inputs: Iterable[Path] = (),
    directory: bool = False,
) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it to ``path``.

    The caller writes a file (or creates a directory) at the yielded path. When the
    ``with`` block raises (including KeyboardInterrupt) the temporary is removed and the
    final path is untouched.

    Args:
        path: Final output path.
        force: Replace an existing output (a regular file; see :func:`check_output_path`).
        inputs: The inputs of this run, never overwritten.
        directory: The output is a directory (a ROS 2 bag).

    Yields:
        The temporary path, in the same directory, named ``.<name>.<random>.tmp``.

    Raises:
        OutputError: See :func:`check_output_path`; also when the write fails with an
            OS error (disk full, permission denied).
    """
    check_output_path(path, force=force, inputs=inputs, directory=directory)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(path, "writer produced no output")  # pragma: no cover
        if path.exists() or path.is_symlink():
            # Checked again just before the rename: it may have appeared meanwhile.
            check_output_path(path, force=force, inputs=inputs, directory=directory)
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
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
