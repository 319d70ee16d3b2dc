"""The PDF report: multi-page, the verdict and the summary first, then one figure per page.

Written with :class:`matplotlib.backends.backend_pdf.PdfPages`, every page an A4-landscape
:class:`matplotlib.figure.Figure`. The summary is laid out as text (label, value; the
accuracy table; the warnings), continuing on a further page when it does not fit. Text from
the log is drawn with mathtext off, so a ``$`` in a topic or file name stays a ``$``. The
document's Title metadata names the source log.
"""

from __future__ import annotations

import logging
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from .. import __version__
from ..safety import escape_text
from .data import ReportData
from .figures import FIGSIZE_IN, iter_figures
from .story import flat_panels
from .tables import SummaryTables, summary_tables

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["summary_pages", "write_pdf"]

logger = logging.getLogger(__name__)

_FONT_PT = 9.0
_LINE = _FONT_PT * 1.45 / (FIGSIZE_IN[1] * 72.0)  # line height, figure fraction
_TOP, _BOTTOM = 0.90, 0.05
_LEFT, _VALUE_X = 0.05, 0.25
_WRAP = 125  # characters per value line
_RMS_X = (0.05, 0.25, 0.45)
_VERDICT_X = 0.2


class _Pages:
    """Lays text lines out top to bottom, starting a new page when one is full."""

    def __init__(self, data: ReportData) -> None:
        self.data = data
        self.figures: list[Figure] = []
        self.y = 0.0
        self._new_page()

    def _new_page(self) -> None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=FIGSIZE_IN)
        n = len(self.figures) + 1
        title = f"{self.data.name}: summary" + (f" (continued, page {n})" if n > 1 else "")
        fig.text(
            _LEFT, 0.95, escape_text(title), fontsize=13, weight="bold", va="top", parse_math=False
        )
        self.figures.append(fig)
        self.y = _TOP

    def need(self, lines: int) -> None:
        if self.y - lines * _LINE < _BOTTOM:
            self._new_page()

    def heading(self, text: str) -> None:
        self.need(3)
        self.y -= 0.6 * _LINE
        self.text(_LEFT, text, weight="bold", size=_FONT_PT + 1)
        self.y -= 1.2 * _LINE

    def text(
        self,
        x: float,
        text: str | list[str],
        *,
        weight: str = "normal",
        size: float = _FONT_PT,
        color: str = "black",
    ) -> None:
        """Draw one line, or several (a list: the lines of a wrapped text), at the cursor.

        Each line is escaped on its own (a control character in a log string shows as its
        escape); the lines are then joined by the real line breaks of the layout.
        """
        lines = [text] if isinstance(text, str) else text
        self.figures[-1].text(
            x,
            self.y,
            "\n".join(escape_text(line) for line in lines),
            fontsize=size,
            weight=weight,
            va="top",
            color=color,
            parse_math=False,
        )

    def row(self, cells: list[tuple[float, str]], *, weight: str = "normal") -> None:
        wrapped = [(x, _wrap(t, _WRAP)) for x, t in cells]
        lines = max(len(w) for _, w in wrapped)
        self.need(lines)
        for x, w in wrapped:
            self.text(x, w, weight=weight)
        self.y -= lines * _LINE


def _wrap(text: str, width: int) -> list[str]:
    r"""The lines of ``text`` wrapped at ``width`` characters, escaped first.

    Escaping first keeps a log string's own line break visible as ``\n`` (textwrap would
    turn it into a space) and counts its escape's width.
    """
    return textwrap.wrap(escape_text(text), width) or [""]


def summary_pages(data: ReportData, tables: SummaryTables | None = None) -> list[Figure]:
    """The summary as one or more pages.

    Args:
        data: The report data.
        tables: Its formatted summary (computed when None).

    Returns:
        The summary figures (usually one).
    """
    tables = tables or summary_tables(data)
    pages = _Pages(data)
    pages.heading("Verdict")
    colors = {"pass": "#1a7f37", "warn": "#9a6700", "fail": "#cf222e", "info": "#666666"}
    for line in tables.verdict:
        text = line.finding + (f". What to do: {line.advice}" if line.advice else "")
        wrapped = _wrap(text, 135)
        topic = _wrap(line.topic, 12)
        n_lines = max(len(wrapped), len(topic))
        pages.need(n_lines)
        pages.text(_LEFT, line.mark, weight="bold", color=colors[line.status])
        pages.text(_LEFT + 0.055, topic)
        pages.text(_VERDICT_X, wrapped)
        pages.y -= n_lines * _LINE + 0.15 * _LINE
    pages.heading("Summary")
    for label, value in tables.rows:
        pages.row([(_LEFT, label), (_VALUE_X, value)])
    pages.heading("Height accuracy")
    pages.row(list(zip(_RMS_X, tables.rms_header, strict=False)), weight="bold")
    for row in tables.rms_rows:
        pages.row(list(zip(_RMS_X, row, strict=False)))
    _table(
        pages,
        "RMS of height \u2212 GPS per flight phase (by the vertical speed of the ZSB height)",
        tables.phase_header,
        tables.phase_rows,
    )
    _table(
        pages,
        f"GPS outages and logger gaps ({len(tables.gap_rows)})",
        tables.gap_header,
        tables.gap_rows,
        empty="none",
    )
    if tables.validation_rows:
        _table(
            pages,
            "Outage validation",
            tables.validation_header or [],
            tables.validation_rows,
            intro=tables.validation_text,
        )
    flat = flat_panels(data)
    if flat:
        pages.heading("Left out (nothing to draw)")
        for note in flat.values():
            pages.row([(_LEFT, note)])
    pages.heading(f"Warnings ({len(tables.warnings)})")
    if not tables.warnings:
        pages.row([(_LEFT, "none")])
    for warning in tables.warnings:
        lines = _wrap(warning, 160)
        pages.need(len(lines))
        pages.text(_LEFT, ["• " + lines[0], *("   " + rest for rest in lines[1:])])
        pages.y -= len(lines) * _LINE + 0.2 * _LINE
    return pages.figures


def _table(
    pages: _Pages,
    title: str,
    header: list[str],
    rows: list[list[str]],
    *,
    empty: str = "",
    intro: str = "",
) -> None:
    if not rows and not empty:
        return
    pages.heading(title)
    if intro:
        pages.row([(_LEFT, intro)])
    if not rows:
        pages.row([(_LEFT, empty)])
        return
    step = min(0.15, 0.9 / max(1, len(header)))
    xs = [_LEFT + i * step for i in range(len(header))]
    pages.row(
        [(x, textwrap.shorten(h, 28)) for x, h in zip(xs, header, strict=True)], weight="bold"
    )
    for row in rows:
        pages.row(list(zip(xs, row, strict=False)))


def _pages(data: ReportData) -> Iterator[Figure]:
    yield from summary_pages(data)
    for fig in iter_figures(data, captions=True):
        yield fig.figure


def write_pdf(data: ReportData, path: Path) -> int:
    """Write the PDF report to ``path`` (the caller makes it atomic).

    Args:
        data: The report data.
        path: File to write.

    Returns:
        The number of pages written.
    """
    from matplotlib.backends.backend_pdf import PdfPages

    metadata = {
        "Title": f"zsb-replay report: {data.name}",
        "Subject": f"ZSB reference height of {data.summary.path or data.name}",
        "Creator": f"zsb-replay {__version__}",
        "Keywords": "zsb-replay, barometer, GPS, reference height",
    }
    count = 0
    with PdfPages(path, metadata=metadata) as pdf:
        for fig in _pages(data):
            pdf.savefig(fig)
            count += 1
    logger.debug("%s: %d PDF pages", path, count)
    return count
