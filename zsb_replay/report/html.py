"""The HTML report: one self-contained, interactive file (Bokeh, inline resources).

Page 1 is the verdict (one line per topic with a pass/warn/fail mark and what to do), then
the summary and its tables, then the figures of :mod:`zsb_replay.report.interactive`
(zoom, pan, hover, time axes linked across every figure, a legend click hides a series).
BokehJS is inlined (``Resources(mode="inline")``): nothing is fetched, the file works
offline. Every string that comes from the log or the metadata (file names, topics, message
types, warnings, paths) goes through :func:`html.escape` and never enters a Bokeh model.
"""

from __future__ import annotations

import html
import logging
from pathlib import Path

from ..safety import escape_text
from .data import ReportData
from .interactive import interactive_figures
from .tables import SummaryTables, summary_tables

__all__ = ["render_html", "write_html"]

logger = logging.getLogger(__name__)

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
table.verdict th { background: #f4f4f4; }
table.verdict td.mark { white-space: nowrap; font-weight: 600; }
table.verdict tr.pass td.mark { color: #1a7f37; }
table.verdict tr.warn td.mark { color: #9a6700; }
table.verdict tr.fail td.mark { color: #cf222e; }
table.verdict tr.info td.mark { color: #666; }
p.note { background: #f6f8fa; border-left: 3px solid #999; padding: 0.3em 0.6em; }
ul.warnings li { overflow-wrap: anywhere; margin-bottom: 0.2em; }
figure { margin: 0; }

figcaption { color: #444; font-size: 0.92em; margin-top: 0.3em; }
@page { size: A4 landscape; margin: 10mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 10pt; }
  nav { display: none; }
  section.figure { break-before: page; page-break-before: always; break-inside: avoid;
    page-break-inside: avoid; }
  section.figure h2 { margin-top: 0; }
  table { font-size: 8.5pt; }
  th, td { padding: 0.1em 0.4em; }
  table.rms, ul.warnings { break-inside: avoid; page-break-inside: avoid; }
}
"""


def _e(text: object) -> str:
    return html.escape(escape_text(text), quote=True)


def _table(header: list[str], rows: list[list[str]], cls: str) -> list[str]:
    out = [f'<table class="{cls}">', "<thead><tr>"]
    out += [f"<th>{_e(h)}</th>" for h in header]
    out.append("</tr></thead><tbody>")
    for row in rows:
        cells = [f"<td>{_e(row[0])}</td>", *(f'<td class="num">{_e(v)}</td>' for v in row[1:])]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return out


def _verdict(tables: SummaryTables) -> list[str]:
    out = ['<section id="verdict">', "<h2>Verdict</h2>", '<table class="verdict">']
    out.append(
        "<thead><tr><th>mark</th><th>topic</th><th>finding</th><th>what to do</th></tr></thead>"
    )
    out.append("<tbody>")
    for line in tables.verdict:
        out.append(
            f'<tr class="{_e(line.status)}"><td class="mark">{_e(line.mark)}</td>'
            f"<td>{_e(line.topic)}</td><td>{_e(line.finding)}</td><td>{_e(line.advice)}</td></tr>"
        )
    out += ["</tbody></table>", "</section>"]
    return out


def render_html(data: ReportData) -> str:
    """The whole report as one HTML document.

    Args:
        data: The report data.

    Returns:
        The HTML text (UTF-8 when written).
    """
    from bokeh.embed import components
    from bokeh.resources import Resources

    tables = summary_tables(data)
    figures = list(interactive_figures(data, data.clock))
    models = {f.key: f.model for f in figures if f.model is not None}
    script, divs = components(models) if models else ("", {})
    bokeh_js = Resources(mode="inline", components=["bokeh"]).render_js() if models else ""
    out: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>zsb-replay report: {_e(data.name)}</title>",
        f"<style>{_CSS}</style>",
        bokeh_js,
        "</head>",
        "<body>",
        f"<h1>ZSB reference height report: {_e(data.name)}</h1>",
        f'<p class="sub">{_e(data.summary.path)} &rarr; {_e(data.parquet)}</p>',
    ]
    nav = [("verdict", "Verdict"), ("summary", "Summary")]
    nav += [(f.key, f.title) for f in figures]
    out.append("<nav>" + "".join(f'<a href="#{_e(k)}">{_e(t)}</a>' for k, t in nav) + "</nav>")
    out += _verdict(tables)
    out += ['<section id="summary">', "<h2>Summary</h2>", '<table class="kv">']
    out += [f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in tables.rows]
    out += ["</table>", "<h3>Height accuracy</h3>"]
    out += _table(tables.rms_header, tables.rms_rows, "rms")
    if tables.phase_rows:
        out.append(
            "<h3>RMS of height \u2212 GPS per flight phase "
            "(by the vertical speed of the ZSB height)</h3>"
        )
        out += _table(tables.phase_header, tables.phase_rows, "rms phases")
    out.append(f"<h3>GPS outages and logger gaps ({len(tables.gap_rows)})</h3>")
    if tables.gap_rows:
        out += _table(tables.gap_header, tables.gap_rows, "rms gaps")
    else:
        out.append("<p>none</p>")
    if tables.validation_rows:
        out += ["<h3>Outage validation</h3>", f"<p>{_e(tables.validation_text)}</p>"]
        out += _table(tables.validation_header or [], tables.validation_rows, "rms validation")
    out.append(f"<h3>Warnings ({len(tables.warnings)})</h3>")
    if tables.warnings:
        out.append('<ul class="warnings">')
        out += [f"<li>{_e(w)}</li>" for w in tables.warnings]
        out.append("</ul>")
    else:
        out.append("<p>none</p>")
    out.append("</section>")
    for fig in figures:
        out += [f'<section class="figure" id="{_e(fig.key)}">', f"<h2>{_e(fig.title)}</h2>"]
        out += [f'<p class="note">{_e(n)}</p>' for n in fig.notes]
        if fig.model is not None:
            out += [
                "<figure>",
                divs[fig.key],
                f"<figcaption>{_e(fig.caption)}</figcaption>",
                "</figure>",
            ]
        out.append("</section>")
    out += [script, "</body>", "</html>", ""]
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
