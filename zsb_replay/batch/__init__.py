"""Batch runs over a log archive: ``zsb-replay batch ARCHIVE -o OUTDIR``.

>>> from zsb_replay.batch import BatchOptions, Thresholds, run_batch
>>> result = run_batch("archive", "out", BatchOptions(jobs=2))   # doctest: +SKIP
>>> result.exit_code, result.counts()                             # doctest: +SKIP

:func:`run_batch` finds every log under the archive
(:func:`~zsb_replay.batch.discover.discover`), replays each with the single-log pipeline
in a pool of worker processes (or on a Dask cluster), skips logs whose bytes, options and
tool version match a stored result, checks the CI thresholds, and writes
``summary.parquet``, ``summary.csv``, ``index.html`` (and a JUnit XML file when asked).

The names are imported lazily, so that importing :mod:`zsb_replay.batch.command` (which
the command line does at start-up) costs nothing beyond click and the standard library.
The archive walk itself is :func:`zsb_replay.batch.discover.discover`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .discover import Discovery, FoundLog
    from .results import BatchInterrupted, BatchResult, LogRow, Thresholds
    from .runner import BatchOptions, BatchProgress, run_batch

__all__ = [
    "BatchInterrupted",
    "BatchOptions",
    "BatchProgress",
    "BatchResult",
    "Discovery",
    "FoundLog",
    "LogRow",
    "Thresholds",
    "run_batch",
]

_HOME = {
    "BatchInterrupted": "results",
    "BatchResult": "results",
    "LogRow": "results",
    "Thresholds": "results",
    "BatchOptions": "runner",
    "BatchProgress": "runner",
    "run_batch": "runner",
    "Discovery": "discover",
    "FoundLog": "discover",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)


def __dir__() -> list[str]:
    return sorted(__all__)
