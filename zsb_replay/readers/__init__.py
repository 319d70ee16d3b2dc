"""Readers: one front over every log format.

>>> from zsb_replay.readers import open_log, ReadOptions
>>> reader = open_log(Path("flight.mcap"), ReadOptions())    # doctest: +SKIP
>>> reader.channels()                                         # doctest: +SKIP
>>> log = reader.read()                                       # a SensorLog  # doctest: +SKIP

The format is chosen by content (magic bytes, a ROS 2 bag directory's ``metadata.yaml``)
and then by suffix. Each format module registers itself with
:func:`~zsb_replay.readers.base.register_reader`; importing this package imports the
format modules (which import their heavy libraries only when a log is opened).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CorruptLogError, LogError, UnknownFormatError
from ..schema import SensorLog
from .base import CsvOptions, LogReader, ReadOptions, registered_readers

__all__ = ["CsvOptions", "LogReader", "ReadOptions", "detect_reader", "open_log", "read_log"]


def _register_builtin() -> None:
    # Imported for their registration side effect; order is detection priority.
    from . import csv_reader, dataflash_reader, mcap_reader, rosbag_reader, ulog_reader  # noqa: F401


def detect_reader(path: Path) -> type[LogReader]:
    """Find the reader class for a path.

    Raises:
        LogError: The path does not exist or cannot be read.
        CorruptLogError: The file is empty.
        UnknownFormatError: No registered format recognises it.
    """
    _register_builtin()
    if not path.exists():
        raise LogError(path, "no such file or directory; check the path")
    head = b""
    if path.is_file():
        try:
            with path.open("rb") as fh:
                head = fh.read(64)
        except OSError as exc:
            raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
        if not head:
            raise CorruptLogError(path, "the file is empty; nothing to replay")
    readers = registered_readers()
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
