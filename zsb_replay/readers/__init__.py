"""Readers: one front over every log format.

>>> from zsb_replay.readers import open_log, ReadOptions
>>> reader = open_log(Path("flight.mcap"), ReadOptions())    # doctest: +SKIP
>>> reader.channels()                                         # doctest: +SKIP
>>> log = reader.read()                                       # a SensorLog  # doctest: +SKIP

The format is chosen by content (magic bytes, a ROS 2 bag directory's ``metadata.yaml``)
and then by suffix. Each format module registers itself with
:func:`~zsb_replay.readers.base.register_reader`. A file that starts with a format's magic
bytes (or a ROS 2 bag directory) imports only that format's module, which then confirms
it; anything else imports every format module and asks each in priority order (the
format modules import their heavy libraries only when a log is opened).
"""

from __future__ import annotations

import stat
from importlib import import_module
from pathlib import Path

from ..errors import CorruptLogError, LogError, UnknownFormatError
from ..safety import check_input
from ..schema import SensorLog
from .base import CsvOptions, LogReader, ReadOptions, registered_readers

__all__ = ["CsvOptions", "LogReader", "ReadOptions", "detect_reader", "open_log", "read_log"]


def _register_builtin() -> None:
    # Imported for their registration side effect; order is detection priority.
    from . import (  # noqa: F401
        csv_reader,
        dataflash_reader,
        igc_reader,
        mcap_reader,
        rosbag_reader,
        ulog_reader,
    )


# IGC before CSV: an IGC file is text that the CSV sniffer might take.
_BUILTIN_ORDER = (
    "igc_reader",
    "csv_reader",
    "dataflash_reader",
    "mcap_reader",
    "rosbag_reader",
    "ulog_reader",
)


def _priority(cls: type[LogReader]) -> int:
    """Detection priority of a reader class (lower first).

    The built-in formats in :func:`_register_builtin`'s order, however they came to be
    imported, then any other registered reader.
    """
    module = cls.__module__.rpartition(".")[2]
    if cls.__module__.startswith(__name__ + ".") and module in _BUILTIN_ORDER:
        return _BUILTIN_ORDER.index(module)
    return len(_BUILTIN_ORDER)


# Magic bytes no other format's detect() accepts (the CSV reader refuses NUL bytes, which
# all of these heads carry) -> the one module to import for it. Only a shortcut: that
# reader's own detect() must still accept the file, else every format is asked.
_MAGIC_MODULES: tuple[tuple[bytes, str], ...] = (
    (b"\x89MCAP0\r\n", "mcap_reader"),
    (b"#ROSBAG V2.0\n", "rosbag_reader"),
    (b"ULog\x01\x12\x35", "ulog_reader"),
    (b"\xa3\x95\x80", "dataflash_reader"),
)


def _by_magic(path: Path, head: bytes) -> type[LogReader] | None:
    """The reader for a log its magic bytes (or bag directory) identify, importing only it."""
    if path.is_dir():
        module = "rosbag_reader"
    else:
        module = next((mod for magic, mod in _MAGIC_MODULES if head.startswith(magic)), "")
        if not module:
            return None
    name = import_module(f"{__name__}.{module}").__name__
    for cls in registered_readers():
        if cls.__module__ == name and cls.detect(path, head):
            return cls
    return None


def detect_reader(path: Path) -> type[LogReader]:
    """Find the reader class for a path.

    Raises:
        LogError: The path does not exist, is not a regular file or directory (a FIFO, a
            device, a socket), or cannot be read.
        CorruptLogError: The file is empty.
        UnknownFormatError: No registered format recognises it.
    """
    st = check_input(path)  # a FIFO, device or socket is refused before any read
    head = b""
    if stat.S_ISREG(st.st_mode):
        try:
            with path.open("rb") as fh:
                head = fh.read(64)
        except OSError as exc:
            raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
        if not head:
            raise CorruptLogError(path, "the file is empty; nothing to replay")
    quick = _by_magic(path, head)
    if quick is not None:
        return quick
    _register_builtin()
    readers = sorted(registered_readers(), key=_priority)  # stable within a module
    for cls in readers:
        if cls.detect(path, head):
            return cls
    suffix = path.suffix.lower()
    for cls in readers:
        if suffix and suffix in cls.suffixes:
            return cls
    known = ", ".join(sorted({s for cls in readers for s in cls.suffixes}))
    if path.is_dir():
        raise UnknownFormatError(
            path,
            "directory is not a ROS 2 bag (no metadata.yaml); give a log file or a bag "
            f"directory (known log types: {known})",
        )
    raise UnknownFormatError(
        path, f"not a log format zsb-replay reads (known log types: {known}, ROS 2 bag dirs)"
    )


def open_log(path: Path | str, options: ReadOptions | None = None) -> LogReader:
    """Open a log with the reader its content (or suffix) calls for.

    Args:
        path: A log file, or a ROS 2 bag directory.
        options: Reading options (defaults if None).

    Returns:
        The opened reader.

    Raises:
        LogError: Missing, empty, unknown or unreadable log.
    """
    path = Path(path)
    cls = detect_reader(path)
    return cls(path, options or ReadOptions())


def read_log(path: Path | str, options: ReadOptions | None = None) -> SensorLog:
    """Open a log and read its chosen baro and GPS channels (see :func:`open_log`)."""
    return open_log(path, options).read()
