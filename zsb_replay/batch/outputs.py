"""The batch's own files: summary Parquet and CSV, ``index.html`` and JUnit XML.

All are written atomically (temporary sibling, then rename), so a reader never sees a
half-written summary, and all hold one row (testcase) per log, sorted by path.

* ``summary.parquet`` / ``summary.csv``: :data:`~zsb_replay.batch.results.SUMMARY_COLUMNS`
  with fixed types (the same schema with zero rows); the CSV writes floats with ``repr``
  (they read back bit-exact) and missing values as empty cells.
* ``index.html``: a plain HTML page (no scripts) with the counts and a table of every log
  linking its Parquet output and report; every string is HTML-escaped and every link
  URL-quoted.
* JUnit XML: one ``testcase`` per log (``name`` = its relative path); ``failure`` for an
  error or a broken threshold, ``error`` for a crash, ``skipped`` for a log skipped as
  unchanged whose stored result passed (one whose stored result fails is a ``failure``, so
  CI keeps showing it).
"""

from __future__ import annotations

import csv
import datetime as dt
import html
import math
import re
import urllib.parse
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from .. import __version__
from ..atomic import atomic_output
from ..safety import escape_text
from .results import SUMMARY_COLUMNS, BatchResult, LogRow

__all__ = [
    "INDEX_HTML",
    "SUMMARY_CSV",
    "SUMMARY_PARQUET",
    "summary_schema",
    "write_index_html",
    "write_junit",
    "write_summary_csv",
    "write_summary_parquet",
]

SUMMARY_PARQUET = "summary.parquet"
SUMMARY_CSV = "summary.csv"
INDEX_HTML = "index.html"


def summary_schema() -> Any:
    """The pyarrow schema of ``summary.parquet``."""
    import pyarrow as pa

    types = {"str": pa.string(), "bool": pa.bool_(), "int": pa.int64(), "float": pa.float64()}
    return pa.schema(
        [
            pa.field(name, types[kind], nullable=name != "path")
            for name, (kind, _) in SUMMARY_COLUMNS.items()
        ]
    )


def write_summary_parquet(result: BatchResult, path: Path) -> None:
    """Write ``summary.parquet`` (one row per log) atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = summary_schema()
    records = [row.record() for row in result.rows]
    columns = {
        name: pa.array([r[name] for r in records], type=schema.field(name).type)
        for name in SUMMARY_COLUMNS
    }
    table = pa.table(columns, schema=schema)
    with atomic_output(path, force=True) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        # Six significant digits: metres to the millimetre below a kilometre, a to 1e-6
        # (summary.parquet keeps every digit).
        return f"{value:.6g}" if math.isfinite(value) else ""
    return escape_text(value)


def write_summary_csv(result: BatchResult, path: Path) -> None:
    """Write ``summary.csv`` (header, one row per log) atomically."""
    with atomic_output(path, force=True) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(SUMMARY_COLUMNS))
        for row in result.rows:
            writer.writerow([_csv_cell(v) for v in row.record().values()])


# --- index.html --------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.4em; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; position: sticky; top: 0; }
th::after { content: " \\2195"; color: #999; font-size: 0.8em; }
td.text { text-align: left; }
td.msg { text-align: left; white-space: normal; max-width: 40em; }
tr.ok td.status, tr.skipped-passed td.status { color: #176117; }
tr.threshold td.status, tr.skipped-failed td.status { color: #9a5b00; }
tr.error td.status, tr.crash td.status { color: #b00020; font-weight: bold; }
ul.counts li { display: inline; margin-right: 1.5em; }
"""


def _e(value: Any) -> str:
    return html.escape(escape_text("" if value is None else value), quote=True)


def _href(rel: str) -> str:
    return urllib.parse.quote(rel, safe="/")


def _num(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, fmt)


def _row_class(row: LogRow) -> str:
    if row.status == "skipped":
        return "skipped-passed" if row.passed else "skipped-failed"
    return row.status


#: index.html columns: header, figure/attribute, format ("" = text).
_INDEX_COLUMNS: list[tuple[str, str, str]] = [
    ("flight (s)", "duration_s", ".1f"),
    ("baro samples", "baro_samples", "d"),
    ("fixes used", "fixes_used", "d"),
    ("fixes not used", "fixes_rejected", "d"),
    ("outages", "outage_count", "d"),
    ("segments", "segments", "d"),
    ("final a", "final_a", ".5f"),
    ("final b (m)", "final_b_m", ".2f"),
    ("RMS raw baro - GPS (m)", "rms_gps_baro_alt_m", ".3f"),
    ("RMS ZSB - GPS (m)", "rms_gps_zsb_m", ".3f"),
    ("RMS ZSB - truth (m)", "rms_truth_zsb_m", ".3f"),
    ("NIS mean", "nis_mean", ".3f"),
    ("NIS inside 95 %", "nis_inside_95", ".1%"),
    ("warnings", "warning_count", "d"),
]


def write_index_html(result: BatchResult, path: Path) -> None:
    """Write ``index.html``: counts and a table of every log with links, atomically."""
    counts = result.counts()
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    th = result.thresholds
    limits = [
        f"--max-rms-m {th.max_rms_m:g}" if th.max_rms_m is not None else "",
        f"--max-nis-mean {th.max_nis_mean:g}" if th.max_nis_mean is not None else "",
        "--fail-on-warning" if th.fail_on_warning else "",
    ]
    limits_text = ", ".join(x for x in limits if x) or "none"
    title = f"zsb-replay batch: {result.archive}"
    lines = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f"<p>zsb-replay {_e(__version__)}, {_e(now)}; output directory {_e(result.outdir)}; "
        f"thresholds: {_e(limits_text)}; wall time {result.wall_s:.1f} s"
        + (
            "; <strong>interrupted</strong>: only the logs that finished are listed"
            if result.interrupted
            else ""
        )
        + "</p>",
        '<ul class="counts">',
        f"<li>{result.found} log(s) found</li>",
        *(
            f"<li>{_e(s)}: {counts[s]}</li>"
            for s in ("ok", "threshold", "error", "crash", "skipped")
        ),
        f"<li><strong>failed: {counts['failed']}</strong></li>",
        "</ul>",
        f'<p>Summary as <a href="{_href("summary.parquet")}">Parquet</a> and '
        f'<a href="{_href("summary.csv")}">CSV</a>.</p>',
    ]
    if result.found == 0:
        lines.append("<p><strong>No logs were found in the archive.</strong></p>")
    if result.notes:
        lines.append(
            "<details><summary>skipped while walking the archive "
            f"({len(result.notes)})</summary><ul>"
        )
        lines.extend(f"<li>{_e(n)}</li>" for n in result.notes)
        lines.append("</ul></details>")
    head = [
        "log",
        "format",
        "status",
        "message",
        *(h for h, _, _ in _INDEX_COLUMNS),
        "wall (s)",
        "output",
        "report",
    ]
    lines.append(
        "<table><thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead><tbody>"
    )
    for row in result.rows:
        status = row.status if row.status != "skipped" else f"skipped ({row.result})"
        cells = [
            f'<td class="text">{_e(row.path)}</td>',
            f'<td class="text">{_e(row.format or "-")}</td>',
            f'<td class="text status">{_e(status)}</td>',
            f'<td class="msg">{_e(row.message)}</td>',
        ]
        for _, name, fmt in _INDEX_COLUMNS:
            cells.append(f"<td>{_e(_num(row.figures.get(name), fmt))}</td>")
        cells.append(f"<td>{_e(_num(row.wall_s, '.2f'))}</td>")
        for link, label in ((row.output, "parquet"), (row.report, "report")):
            if link:
                cells.append(f'<td class="text"><a href="{_e(_href(link))}">{_e(label)}</a></td>')
            else:
                cells.append('<td class="text">-</td>')
        lines.append(f'<tr class="{_e(_row_class(row))}">' + "".join(cells) + "</tr>")
    lines.append("</tbody></table></body></html>")
    with atomic_output(path, force=True) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")


# --- JUnit XML ---------------------------------------------------------------------------

_XML_BAD = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def _x(text: Any, *, lines: bool = False) -> str:
    """Text safe for XML 1.0 and for a human.

    Controls become visible escapes (:func:`~zsb_replay.safety.escape_text`; with
    ``lines``, line by line, the line breaks kept); characters XML cannot hold, U+FFFD.
    """
    raw = "" if text is None else str(text)
    safe = "\n".join(map(escape_text, raw.split("\n"))) if lines else escape_text(raw)
    return _XML_BAD.sub("\ufffd", safe)


def _figures_text(row: LogRow) -> str:
    parts = []
    for name, value in row.figures.items():
        if value is not None:
            parts.append(
                f"{name} = {value:.6g}" if isinstance(value, float) else f"{name} = {value}"
            )
    return "\n".join(parts)


def write_junit(result: BatchResult, path: Path) -> None:
    """Write the JUnit XML report (one testcase per log) atomically.

    Args:
        result: The batch result.
        path: The XML file.

    Raises:
        OutputError: It cannot be written.
    """
    rows = result.rows
    failures = sum(1 for r in rows if not r.passed and r.result != "crash")
    errors = sum(1 for r in rows if r.result == "crash")
    skipped = sum(1 for r in rows if r.status == "skipped" and r.passed)
    total_time = sum(r.wall_s for r in rows)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    attrs = {
        "name": "zsb-replay batch",
        "tests": str(len(rows)),
        "failures": str(failures),
        "errors": str(errors),
        "skipped": str(skipped),
        "time": f"{total_time:.3f}",
    }
    suites = ET.Element("testsuites", attrs)
    suite = ET.SubElement(suites, "testsuite", {**attrs, "timestamp": stamp})
    props = ET.SubElement(suite, "properties")
    for name, value in (
        ("archive", result.archive),
        ("outdir", result.outdir),
        ("version", __version__),
        ("interrupted", result.interrupted),
    ):
        ET.SubElement(props, "property", {"name": name, "value": _x(value)})
    for row in rows:
        parent = row.path.rpartition("/")[0]
        classname = "zsb-replay" + ("." + parent.replace("/", ".") if parent else "")
        case = ET.SubElement(
            suite,
            "testcase",
            {"classname": _x(classname), "name": _x(row.path), "time": f"{row.wall_s:.3f}"},
        )
        unchanged = "unchanged since the last run: " if row.status == "skipped" else ""
        if row.result == "crash":
            el = ET.SubElement(case, "error", {"type": "crash", "message": _x(row.message)})
            el.text = _x(row.traceback or row.message, lines=True)
        elif not row.passed:
            el = ET.SubElement(
                case, "failure", {"type": row.result, "message": _x(unchanged + row.message)}
            )
            el.text = _x(f"{row.path}: {row.result}: {row.message}")
        elif row.status == "skipped":
            ET.SubElement(
                case,
                "skipped",
                {
                    "message": _x(
                        f"unchanged since {row.processed_at or 'the last run'}; "
                        "the stored result passed"
                    )
                },
            )
        out = _figures_text(row)
        if row.warnings:
            out += "\nwarnings:\n" + "\n".join(row.warnings)
        if out:
            ET.SubElement(case, "system-out").text = _x(out, lines=True)
    tree = ET.ElementTree(suites)
    ET.indent(tree)
    with atomic_output(path, force=True) as tmp:
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
