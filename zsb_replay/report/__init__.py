"""HTML and PDF reports of a replay, built from its Parquet output.

>>> from zsb_replay.report import build_report
>>> build_report(Path("flight.parquet"), Path("flight.html"))      # doctest: +SKIP

The content is the same in both formats: a summary table (source, channels, counts,
outages, final a and b, RMS against GPS and the truth, NIS consistency, warnings) and the
figures of :mod:`zsb_replay.report.figures` (heights, residuals and NIS, hypothesis
probabilities, a and b estimates, forward versus smoothed). This package imports
matplotlib only inside the functions that draw, never at ``import zsb_replay`` time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from pathlib import Path

from ..atomic import atomic_output, check_output_path
from ..errors import ConfigError
from .data import ReportData, report_data
from .stream import load_report_data

__all__ = [
    "CLOCKS",
    "REPORT_SUFFIXES",
    "ReportData",
    "build_report",
    "check_report_output",
    "load_report_data",
    "report_data",
    "report_format",
]

logger = logging.getLogger(__name__)

#: The time axes of a report: since the first baro sample, or a UTC clock.
CLOCKS = ("elapsed", "utc")

#: Output suffixes and the report format each one means.
REPORT_SUFFIXES = {".html": "html", ".htm": "html", ".pdf": "pdf"}


def report_format(output: Path, *, option: str = "--output") -> str:
    """The report format for an output path, from its suffix.

    Args:
        output: The report file to write.
        option: The command-line option that named it (for the message).

    Returns:
        ``"html"`` or ``"pdf"``.

    Raises:
        ConfigError: The suffix is not .html, .htm or .pdf.
    """
    fmt = REPORT_SUFFIXES.get(output.suffix.lower())
    if fmt is None:
        raise ConfigError(
            f"{output}: cannot tell the report format from the suffix "
            f"{output.suffix or '(none)'!r}; name the file .html, .htm or .pdf",
            key=option,
        )
    return fmt


def check_report_output(
    output: Path,
    *,
    force: bool = False,
    option: str = "--output",
    inputs: Iterable[Path] = (),
) -> str:
    """Check a report path before any work is done (format, existing file, directory).

    Args:
        output: The report file to write.
        force: Allow replacing an existing file.
        option: The command-line option that named it (for the message).
        inputs: The run's inputs (the log, the Parquet file), never overwritten.

    Returns:
        The report format.

    Raises:
        ConfigError: Unknown suffix.
        OutputError: Exists without ``force``, or its directory is missing or unwritable.
    """
    fmt = report_format(output, option=option)
    check_output_path(output, force=force, inputs=inputs)
    return fmt


def build_report(
    parquet: Path, output: Path, *, force: bool = False, clock: str = "elapsed"
) -> None:
    """Build the HTML or PDF report of a zsb-replay Parquet file.

    The format comes from the output's suffix; the file is written atomically (a
    temporary sibling, then renamed), so a failed build leaves nothing behind.

    Args:
        parquet: A Parquet file written by ``zsb-replay LOG -o OUT.parquet``.
        output: The report to write: ``.html``/``.htm`` or ``.pdf``.
        force: Replace an existing report.
        clock: The time axis: ``"elapsed"`` (s, min or h since the first baro sample) or
            ``"utc"`` (a UTC clock, where the log's times are UTC; else elapsed).

    Raises:
        ConfigError: Unknown output suffix (key ``--output``) or clock.
        LogError: The Parquet file is missing, not a zsb-replay output, or malformed.
        OutputError: The report exists (without ``force``) or cannot be written.
    """
    parquet, output = Path(parquet), Path(output)
    inputs = (parquet,) if parquet.is_file() else ()  # else load_report_data says why
    if clock not in CLOCKS:
        raise ConfigError(f"unknown clock {clock!r}; use one of {', '.join(CLOCKS)}", key="--clock")
    fmt = check_report_output(output, force=force, inputs=inputs)
    start = time.perf_counter()
    data = load_report_data(parquet)
    data.clock = clock
    loaded = time.perf_counter()
    from .decimate import reuse_bins

    with atomic_output(output, force=force, inputs=inputs) as tmp, reuse_bins():
        if fmt == "pdf":
            from .pdf import write_pdf

            write_pdf(data, tmp)
        else:
            from .html import write_html

            write_html(data, tmp)
    logger.info(
        "wrote %s (%s report): read %.2f s, drawn %.2f s",
        output,
        fmt,
        loaded - start,
        time.perf_counter() - loaded,
    )
