"""Data safety: visible escapes for untrusted text, and input/output path checks.

Every string that comes from a log (topic, type, field and column names, text values) or
from a file name may hold terminal control sequences (colour, clear-screen, window-title or
clipboard-write escapes), line breaks that forge extra output lines, or bytes that are not
valid text. :func:`escape_text` turns all of them into visible escapes before such a
string reaches a terminal, an HTML page, an XML or CSV file.

:func:`check_input` makes sure a log is a regular file or a directory before anything is
opened (a FIFO would block forever, a device would stream without end);
:func:`check_not_input` makes sure an output never touches an input of the same run,
whatever ``--force`` says.
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import LogError, OutputError

__all__ = [
    "captured_output",
    "check_input",
    "check_not_input",
    "escape_text",
    "kind_of",
    "noise_warning",
    "same_path",
]

# C0 controls, DEL, C1 controls; the Unicode line and paragraph separators and the
# bidirectional embedding / override / isolate controls (they reorder what a reader sees).
_SPECIAL = {
    **{c: f"\\x{c:02x}" for c in range(0x20)},
    0x7F: "\\x7f",
    **{c: f"\\x{c:02x}" for c in range(0x80, 0xA0)},
    0x09: "\\t",
    0x0A: "\\n",
    0x0D: "\\r",
    0x2028: "\\u2028",
    0x2029: "\\u2029",
    **{c: f"\\u{c:04x}" for c in range(0x202A, 0x202F)},
    **{c: f"\\u{c:04x}" for c in range(0x2066, 0x206A)},
}
# Lone surrogates (undecodable bytes kept by ``surrogateescape``) cannot be encoded.
_SPECIAL.update({c: f"\\x{c - 0xDC00:02x}" for c in range(0xDC80, 0xDD00)})
_TABLE: dict[int, str] = dict(_SPECIAL)


def escape_text(text: object) -> str:
    r"""Return ``str(text)`` with every control character as a visible escape.

    C0 and C1 controls (ESC, BEL, NUL, ...) and DEL become ``\xNN``; TAB, LF and CR
    become ``\t``, ``\n`` and ``\r``; the Unicode line separators and bidirectional
    controls become ``\uNNNN``; undecodable bytes kept as lone surrogates become
    ``\xNN``. Printable text, including non-ASCII letters, is unchanged. The result is
    one line.

    Args:
        text: Any object; it is converted with ``str``.

    Returns:
        The escaped text.
    """
    s = str(text)
    if s.isprintable():  # fast path: nothing to escape (isprintable is False for all of them)
        return s
    out = s.translate(_TABLE)
    if any(0xD800 <= ord(ch) <= 0xDFFF for ch in out):
        out = "".join(f"\\u{ord(ch):04x}" if 0xD800 <= ord(ch) <= 0xDFFF else ch for ch in out)
    return out


def kind_of(mode: int) -> str:
    """A human name for the file type in an ``st_mode`` ("a FIFO", "a directory", ...)."""
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISREG(mode):
        return "a regular file"
    return "not a regular file"  # pragma: no cover


def check_input(path: Path) -> os.stat_result:
    """Make sure a log path is a readable regular file or directory, without reading it.

    Nothing is opened for reading beyond a non-blocking open of a regular file: a FIFO,
    a device or a socket is refused from its ``stat`` alone.

    Args:
        path: The log (file, or ROS 2 bag directory).

    Returns:
        The ``stat`` of the path (symbolic links followed).

    Raises:
        LogError: Missing, not a regular file or directory, or not readable (exit 3).
    """
    try:
        st = path.stat()
    except FileNotFoundError:
        raise LogError(path, "no such file or directory; check the path") from None
    except OSError as exc:  # ELOOP, ENAMETOOLONG, EACCES on a parent, ...
        raise LogError(path, f"cannot use the path: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        if not os.access(path, os.R_OK | os.X_OK):
            raise LogError(path, "cannot read the directory: permission denied")
        return st
    if not stat.S_ISREG(st.st_mode):
        raise LogError(
            path,
            f"is {kind_of(st.st_mode)}, not a log file; give a regular file or a ROS 2 bag "
            "directory (nothing was read from it)",
        )
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
    os.close(fd)
    return st


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def same_path(a: Path, b: Path) -> bool:
    """Whether two paths name the same file (after resolving links and ``..``)."""
    if _real(a) == _real(b):
        return True
    try:
        sa, sb = a.stat(), b.stat()
    except OSError:
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_not_input(output: Path, inputs: Iterable[Path], *, what: str = "output") -> None:
    """Refuse an output that is, or lies inside, one of this run's inputs.

    Paths are compared after resolving symbolic links and ``..`` (``./sub/../X.mcap`` is
    ``X.mcap``), and an existing output is also compared by device and inode (a hard link
    to the log is the log).

    Args:
        output: The path about to be written.
        inputs: The run's inputs (the log file or bag directory, a config file, ...).
        what: How to name the output in the message (``--report``, ``output``).

    Raises:
        OutputError: The output is an input or inside an input directory (exit 4).
    """
    real_out = _real(output)
    try:
        out_st: os.stat_result | None = output.stat()
    except OSError:
        out_st = None
    for item in inputs:
        real_in = _real(item)
        same = real_out == real_in
        if not same and out_st is not None:
            try:
                in_st = item.stat()
            except OSError:
                in_st = None
            same = in_st is not None and (in_st.st_dev, in_st.st_ino) == (
                out_st.st_dev,
                out_st.st_ino,
            )
        if same:
            raise OutputError(
                output,
                f"the {what} is the input {item}; it is never overwritten (not even with "
                "--force): choose another path",
            )
        if real_in.is_dir() and real_out.is_relative_to(real_in):
            raise OutputError(
                output,
                f"the {what} lies inside the input directory {item}; it is never written "
                "there (not even with --force): choose a path outside it",
            )


def _flush_c_stdio() -> None:
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def captured_output() -> Iterator[list[str]]:
    """Capture what a third-party library prints meanwhile, from Python or from C.

    ``sys.stdout``/``sys.stderr`` are redirected to memory and file descriptors 1 and 2 to
    a temporary file (C ``printf`` of compiled extensions such as pymavlink's indexer);
    on exit everything is restored and the yielded list is filled with the non-empty
    lines that were printed.

    Yields:
        The captured lines (filled when the ``with`` block ends).
    """
    lines: list[str] = []
    py_sink = io.StringIO()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    _flush_c_stdio()
    saved: list[int] = []
    with tempfile.TemporaryFile() as tmp:
        try:
            saved = [os.dup(1), os.dup(2)]
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
        except OSError:  # no descriptors 1/2 (a daemon): Python-level capture only
            for fd in saved:
                os.close(fd)
            saved = []
        try:
            with contextlib.redirect_stdout(py_sink), contextlib.redirect_stderr(py_sink):
                yield lines
        finally:
            _flush_c_stdio()
            if saved:
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                for fd in saved:
                    os.close(fd)
            tmp.seek(0)
            text = py_sink.getvalue() + tmp.read().decode("utf-8", "replace")
            lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())


def noise_warning(library: str, lines: list[str]) -> str:
    """One warning line for what a library printed (counted, the first line quoted)."""
    first = lines[0] if len(lines[0]) <= 120 else lines[0][:117] + "..."
    return (
        f"{library} reported {len(lines)} problem(s) while reading (first: {first!r}); the "
        "damaged records were skipped"
    )
