"""The HTML report: one self-contained file, readable on screen and printable.

Images are inline base64 PNG (no network fetch, no script); the CSS is a short inline
style sheet with print rules (A4 landscape, one figure per page). Every string that comes
from the log or the metadata (file names, topics, message types, warnings, paths) goes
through :func:`html.escape`.
"""

from __future__ import annotations

import base64
import html
import io
import logging
from pathlib import Path

from ..safety import escape_text
from .data import ReportData
from .figures import ReportFigure, iter_figures
from .tables import summary_tables

__all__ = ["PNG_DPI", "render_html", "write_html"]

logger = logging.getLogger(__name__)

#: Resolution of the inline PNG figures (an A4-landscape figure is 1169 px wide at 100 dpi).
PNG_DPI = 110

_CSS = """
:root { color-scheme: light; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
  margin: 0 auto; padding: 1.2em 1.5em 3em; max-width: 1240px; color: #1b1b1b;
  line-height: 1.4; background: #fff; }
h1 { font-size: 1.5em; margin: 0 0 0.2em; overflow-wrap: anywhere; }
h2 { font-size: 1.2em; margin: 1.6em 0 0.4em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.0em; margin: 1.2em 0 0.3em; }
p.sub { color: #555; margin: 0 0 1em; overflow-wrap: anywhere; }
nav a { margin-right: 1em; }
table { border-collapse: collapse; font-size: 0.92em; }
th, td { border: 1px solid #d4d4d4; padding: 0.25em 0.6em; text-align: left;
  vertical-align: top; }
table.kv th { background: #f4f4f4; white-space: nowrap; font-weight: 600; }
table.kv td { overflow-wrap: anywhere; }
table.rms th { background: #f4f4f4; }
table.rms td.num { text-align: right; font-variant-numeric: tabular-nums; }
ul.warnings li { overflow-wrap: anywhere; margin-bottom: 0.2em; }
figure { margin: 0; }
figure img { width: 100%; height: auto; display: block; border: 1px solid #eee; }
figcaption { color: #444; font-size: 0.92em; margin-top: 0.3em; }
@page { size: A4 landscape; margin: 10mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 10pt; }
  nav { display: none; }
  section.figure { break-before: page; page-break-before: always; break-inside: avoid;
    page-break-inside: avoid; }
  section.figure h2 { margin-top: 0; }
  figure img { border: 0; max-height: 165mm; width: auto; max-width: 100%; }
  table { font-size: 8.5pt; }
  th, td { padding: 0.1em 0.4em; }
  table.rms, ul.warnings { break-inside: avoid; page-break-inside: avoid; }
}
"""


def _e(text: object) -> str:
    return html.escape(escape_text(text), quote=True)


def _png(fig: ReportFigure) -> str:
    buf = io.BytesIO()
    fig.figure.savefig(buf, format="png", dpi=PNG_DPI, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def render_html(data: ReportData) -> str:
    """The whole report as one HTML document.

    Args:
        data: The report data.

    Returns:
        The HTML text (UTF-8 when written).
    """
    tables = summary_tables(data)
    out: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>zsb-replay report: {_e(data.name)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>ZSB reference height report: {_e(data.name)}</h1>",
        f'<p class="sub">{_e(data.summary.path)} &rarr; {_e(data.parquet)}</p>',
    ]
    sections: list[str] = []
    nav: list[tuple[str, str]] = [("summary", "Summary")]
    for fig in iter_figures(data):
        nav.append((fig.key, fig.title))
        sections += [
            f'<section class="figure" id="{_e(fig.key)}">',
            f"<h2>{_e(fig.title)}</h2>",
            "<figure>",
            f'<img alt="{_e(fig.title)} of {_e(data.name)}" src="data:image/png;base64,'
            f'{_png(fig)}">',
            f"<figcaption>{_e(fig.caption)}</figcaption>",
            "</figure>",
            "</section>",
        ]
    out.append("<nav>" + "".join(f'<a href="#{_e(k)}">{_e(t)}</a>' for k, t in nav) + "</nav>")
    out += ['<section id="summary">', "<h2>Summary</h2>", '<table class="kv">']
    out += [f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in tables.rows]
    out += ["</table>", "<h3>Height accuracy</h3>", '<table class="rms">', "<tr>"]
    out += [f"<th>{_e(h)}</th>" for h in tables.rms_header]
    out.append("</tr>")
    for row in tables.rms_rows:
        cells = [f"<td>{_e(row[0])}</td>", *(f'<td class="num">{_e(v)}</td>' for v in row[1:])]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    out.append(f"<h3>Warnings ({len(tables.warnings)})</h3>")
    if tables.warnings:
        out.append('<ul class="warnings">')
        out += [f"<li>{_e(w)}</li>" for w in tables.warnings]
        out.append("</ul>")
    else:
        out.append("<p>none</p>")
    out.append("</section>")
    out += sections
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


def write_html(data: ReportData, path: Path) -> None:
    """Write the HTML report to ``path`` (the caller makes it atomic).

    Args:
        data: The report data.
        path: File to write.
    """
    text = render_html(data)
    path.write_text(text, encoding="utf-8")
    logger.debug("%s: %d bytes of HTML", path, len(text))
