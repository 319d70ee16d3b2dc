"""The one exception hierarchy of zsb-replay.

Every error a user can cause (a bad log, a bad option, a bad config, an output that
cannot be written) is a :class:`ZsbError`. The command line catches exactly this root,
prints its one-line message and exits with :attr:`ZsbError.exit_code`; anything else
that escapes is a bug in zsb-replay.

Exit codes (also in the README):

=====  =======================================================================
code   meaning
=====  =======================================================================
0      success (warnings, if any, were logged and stored in the metadata)
1      a batch finished but a log failed or broke a threshold
2      usage error: bad option or bad config file (:class:`ConfigError`)
3      the input log cannot be used (:class:`LogError` and its subclasses)
4      the output cannot be written (:class:`OutputError`)
70     internal error (a bug: please report it, ``-v`` shows the traceback)
130    interrupted (Ctrl-C)
=====  =======================================================================
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "EXIT_BATCH_FAILURE",
    "EXIT_CONFIG",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_LOG",
    "EXIT_OK",
    "EXIT_OUTPUT",
    "ChannelError",
    "ConfigError",
    "CorruptLogError",
    "DataError",
    "LogError",
    "OutputError",
    "UnknownFormatError",
    "ZsbError",
]

EXIT_OK = 0
EXIT_BATCH_FAILURE = 1
EXIT_CONFIG = 2
EXIT_LOG = 3
EXIT_OUTPUT = 4
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130


class ZsbError(Exception):
    """Root of every error zsb-replay raises for a user-caused problem.

    Attributes:
        exit_code: The process exit code the CLI uses for this error.
    """

    exit_code: int = EXIT_LOG


class ConfigError(ZsbError):
    """A configuration value or command-line option is invalid.

    Args:
        message: What is wrong and what to do.
        key: The dotted config key (``"hypotheses.count"``) or option name, if any.
        source: The config file, if the value came from one.
    """

    exit_code = EXIT_CONFIG

    def __init__(self, message: str, *, key: str | None = None, source: Path | None = None) -> None:
        self.key = key
        self.source = source
        where = ""
        if source is not None:
            where = f"{source}: "
        if key is not None:
            where += f"[{key}] "
        super().__init__(f"{where}{message}")


class LogError(ZsbError):
    """The input log cannot be used.

    Args:
        path: The log file or directory the problem is in.
        message: What is wrong and what to do about it.
    """

    exit_code = EXIT_LOG

    def __init__(self, path: Path | str, message: str) -> None:
        self.path = Path(path)
        self.detail = message
        super().__init__(f"{self.path}: {message}")


class UnknownFormatError(LogError):
    """The file is not a log format zsb-replay reads."""


class CorruptLogError(LogError):
    """The file is damaged (bad magic, garbage records, or truncated to nothing usable)."""


class ChannelError(LogError):
    """No usable baro or GPS channel, or a named topic/column that does not exist."""


class DataError(LogError):
    """The channels exist but their data cannot be used (all NaN, no valid fix, ...)."""


class OutputError(ZsbError):
    """The output cannot be written (exists, unwritable directory, disk full).

    Args:
        path: The output path.
        message: What is wrong and what to do about it.
    """

    exit_code = EXIT_OUTPUT

    def __init__(self, path: Path | str, message: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")
