"""HTML and PDF reports: content, escaping, decimation, errors, and the CLI."""

from __future__ import annotations

import html
import json
import os
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from conftest import make_streams
from pypdf import PdfReader

from zsb_replay.cli import main
from zsb_replay.errors import EXIT_CONFIG, EXIT_LOG, EXIT_OUTPUT, ConfigError, LogError, OutputError
from zsb_replay.output.parquet import METADATA_KEY
from zsb_replay.pipeline import run as run_pipeline
from zsb_replay.report import build_report, load_report_data, report_format
from zsb_replay.report.decimate import (
    DRAW_BINS,
    break_gaps,
    envelope,
    heatmap_bins,
    minmax,
)
from zsb_replay.report.figures import (
    MAX_POINTS,
    iter_figures,
    plot_estimates,
    plot_heights,
    plot_innovations,
    plot_nis,
)
from zsb_replay.report.tables import summary_tables
from zsb_replay.writers import write_flight

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs" / "flight.mcap"
SCRIPT_TOPIC = "/baro<script>alert(1)</script>"


# --- fixtures ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def outputs(tmp_path_factory) -> dict[str, Path]:
    """The sample log replayed plainly and with --smooth --compare kf2,imm."""
    d = tmp_path_factory.mktemp("replays")
    plain, full = d / "plain.parquet", d / "full.parquet"
    run_pipeline(SAMPLE, plain)
    run_pipeline(SAMPLE, full, smooth=True, compare=("kf2", "imm"))
    return {"plain": plain, "full": full}


class _Doc(HTMLParser):
    """Collects what the tests look at: tags, images, headings, table rows, links."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.images: list[dict[str, str | None]] = []
        self.headings: list[str] = []
        self.rows: list[list[str]] = []
        self.links: list[str] = []
        self.items: list[str] = []
        self.external: list[str] = []
        self.script_srcs: list[str] = []
        self.bokeh_divs: list[str] = []
        self._cell: list[str] | None = None
        self._heading: list[str] | None = None
        self._item: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        attr = dict(attrs)
        if tag == "img":
            self.images.append(attr)
        for key in ("src", "href", "action", "data"):
            value = attr.get(key) or ""
            if value and not value.startswith(("#", "data:")):
                self.external.append(value)
        if tag == "script" and attr.get("src"):
            self.script_srcs.append(attr["src"])
        if tag == "div" and attr.get("data-root-id"):
            self.bokeh_divs.append(attr["data-root-id"])
        if tag in ("a", "link") and attr.get("href"):
            self.links.append(attr["href"])
        if tag == "tr":
            self.rows.append([])
        if tag in ("td", "th"):
            self._cell = []
        if tag in ("h1", "h2", "h3"):
            self._heading = []
        if tag == "li":
            self._item = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell))
            self._cell = None
        if tag in ("h1", "h2", "h3") and self._heading is not None:
            self.headings.append("".join(self._heading))
            self._heading = None
        if tag == "li" and self._item is not None:
            self.items.append("".join(self._item))
            self._item = None

    def handle_data(self, data):
        for buf in (self._cell, self._heading, self._item):
            if buf is not None:
                buf.append(data)

    def table(self) -> dict[str, list[str]]:
        """Rows by their first cell."""
        return {row[0]: row[1:] for row in self.rows if row}


def bokeh_roots(text: str) -> list[dict]:
    """The Bokeh document's root models, from the page's script (Bokeh's own encoding:
    HTML-escaped JSON in a JavaScript string, backslashes doubled)."""
    marker = "const docs_json = '"
    start = text.index(marker) + len(marker)
    raw = text[start : text.index("';", start)]
    docs = json.loads(html.unescape(raw.replace("\\\\", "\\")))
    (doc,) = docs.values()
    return doc["roots"]


def bokeh_objects(tree, name: str) -> list[dict]:
    """Every serialised Bokeh object of a type (full definitions, not references)."""
    found = []
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if node.get("type") == "object" and node.get("name") == name and "attributes" in node:
                found.append(node)
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found


def parse(path: Path) -> tuple[str, _Doc]:
    text = path.read_text(encoding="utf-8")
    doc = _Doc()
    doc.feed(text)
    doc.close()
    return text, doc


def col(path: Path, name: str) -> np.ndarray:
    return pq.read_table(path, columns=[name]).column(name).to_numpy(zero_copy_only=False)


def rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2)))


def meta_of(path: Path) -> dict:
    return json.loads(pq.read_schema(path).metadata[METADATA_KEY])


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def assert_clean_error(result, code: int, *needles: str) -> None:
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith("zsb-replay: error:")]
    assert len(lines) == 1, result.output
    for needle in needles:
        assert needle in lines[0], lines[0]


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


# --- HTML --------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["plain", "full"])
def test_html_content_matches_the_parquet(outputs, kind, tmp_path):
    parquet = outputs[kind]
    out = tmp_path / "r.html"
    build_report(parquet, out)
    text, doc = parse(out)

    # Self-contained and interactive: BokehJS inline, one plot layout per figure, nothing
    # fetched (no src/href leaves the file).
    expected = ["Heights over time", "Residuals and NIS", "Hypothesis probabilities"]
    expected += ["a and b estimates"] + (["Forward versus smoothed"] if kind == "full" else [])
    assert doc.images == [] and "link" not in doc.tags
    assert all(link.startswith("#") for link in doc.links)
    assert doc.external == [], doc.external
    assert "Bokeh" in text and doc.script_srcs == []
    roots = bokeh_roots(text)
    assert len(roots) == len(expected) == len(doc.bokeh_divs)
    figures = bokeh_objects(roots, "Figure")
    assert len(figures) >= 2 * len(expected)
    # One time axis for all of them (zooming one zooms all), legends hide series on click.
    x_ranges = {f["attributes"]["x_range"]["id"] for f in figures}
    assert len(x_ranges) == 1
    legends = bokeh_objects(roots, "Legend")
    assert legends and all(lg["attributes"]["click_policy"] == "hide" for lg in legends)
    assert bokeh_objects(roots, "HoverTool")
    for title in expected:
        assert title in doc.headings
    if kind == "plain":
        assert "Forward versus smoothed" not in text
    assert doc.headings[0] == "ZSB reference height report: flight.mcap"
    # The verdict comes first, before any figure.
    assert doc.headings[1] == "Verdict"
    assert text.index('id="verdict"') < text.index('class="figure"')

    # The numbers, recomputed here from the Parquet with numpy.
    table = doc.table()
    t_s, gps = col(parquet, "t_s"), col(parquet, "gps_alt_m")
    fix = np.isfinite(gps)
    meta = meta_of(parquet)
    assert table["Baro samples"] == [str(t_s.shape[0])]
    gated = int(meta["counts"].get("fixes_gated", 0))
    assert table["GPS fixes used"] == [str(int(np.count_nonzero(fix)) - gated)]
    assert meta["counts"]["fixes_used"] == int(np.count_nonzero(fix)) - gated
    assert table["GPS fixes not used"] == ["80 (no fix 80)"]
    assert table["Duration"][0].startswith(f"{t_s[-1] - t_s[0]:.1f} s")
    assert table["Final b (1\u03c3)"] == [
        f"{meta['final']['b_m']:.3f} \u00b1 {meta['final']['b_std_m']:.3f} m"
    ]
    nis = col(parquet, "nis")
    nis = nis[np.isfinite(nis)]
    assert table["NIS mean"][0].startswith(f"{nis.mean():.3f} ")
    assert table["NIS inside 95 % bound"][0].startswith(f"{100 * np.mean(nis <= 3.8415):.1f} %")
    assert table["Baro channel"][0].startswith("/baro (sensor_msgs/msg/FluidPressure")

    truth = col(parquet, "h_true_m")
    heights = {"raw baro": "baro_alt_m", "ZSB": "h_zsb_m"}
    if kind == "full":
        heights |= {"ZSB smoothed": "h_smooth_m", "KF2": "h_kf2_m", "KF2 RTS": "h_kf2_smooth_m"}
        heights |= {"IMM": "h_imm_m"}
    else:
        assert "KF2" not in table and "ZSB smoothed" not in table
    for label, name in heights.items():
        h = col(parquet, name)
        assert table[label] == [f"{rms(h[fix] - gps[fix]):.3f}", f"{rms(h - truth):.3f}"], label
    # The ZSB beats the raw baro by an order of magnitude against the truth.
    assert float(table["ZSB"][1]) < 0.1 * float(table["raw baro"][1])
    # Warnings are listed, one item each.
    assert len(doc.items) == len(meta["warnings"]) >= 1
    assert doc.items[0] == meta["warnings"][0]


def test_log_strings_are_escaped(tmp_path):
    streams = make_streams(n_baro=400, n_gps=60, baro_topic=SCRIPT_TOPIC)
    log = tmp_path / "fl<i>ght$x$&.mcap"
    write_flight(log, streams, "mcap")
    parquet = tmp_path / "o.parquet"
    run_pipeline(log, parquet)
    assert meta_of(parquet)["source"]["baro_channel"]["topic"] == SCRIPT_TOPIC

    out = tmp_path / "r.html"
    build_report(parquet, out)
    text, doc = parse(out)
    # Only zsb-replay's own scripts (BokehJS, its log level, the plots), no injected one.
    assert doc.tags.count("script") == 3 and doc.script_srcs == []
    assert "alert(1)" not in text.replace(html.escape(SCRIPT_TOPIC), "")
    assert "<i>" not in text and "i" not in doc.tags
    assert html.escape(SCRIPT_TOPIC) in text
    table = doc.table()
    assert table["Baro channel"][0].startswith(SCRIPT_TOPIC + " (")  # parsed back verbatim
    assert table["Source file"] == [str(log)]
    assert doc.headings[0] == f"ZSB reference height report: {log.name}"

    # The PDF draws the same strings literally ($...$ is not mathtext).
    pdf = tmp_path / "r.pdf"
    build_report(parquet, pdf)
    reader = PdfReader(pdf)
    assert reader.metadata.title == f"zsb-replay report: {log.name}"
    assert "$x$" in reader.pages[0].extract_text()


# --- PDF ---------------------------------------------------------------------------------


def _texts(figures) -> list[str]:
    return [t.get_text() for fig in figures for t in fig.texts]


def test_pdf_summary_wraps_long_lines_and_escapes_each_line(outputs):
    """A long value wraps onto real lines (it used to be drawn as one line with literal
    "\\n"s running off the page); a log string's own line break and ESC show as escapes."""
    import dataclasses

    from zsb_replay.report.figures import iter_figures
    from zsb_replay.report.pdf import summary_pages

    data = load_report_data(outputs["plain"])
    long = "a long warning " * 30
    notes = [long.strip(), "from the log:\nsecond line \x1b[31m"]
    pages = summary_pages(dataclasses.replace(data, notes=notes))
    texts = _texts(pages)
    wrapped = next(t for t in texts if t.startswith("• a long warning"))
    assert wrapped.count("\n") >= 2 and "\\n" not in wrapped
    assert max(len(line) for line in wrapped.split("\n")) <= 162
    assert "• from the log:\\nsecond line \\x1b[31m" in texts
    assert not [t for t in texts if "\x1b" in t]
    # Figure titles carry the log's file name: escaped too.
    named = dataclasses.replace(data, name="fl\x1bght.mcap")
    first = next(iter_figures(named)).figure
    assert first._suptitle.get_text().startswith("fl\\x1bght.mcap: ")


@pytest.mark.parametrize(("kind", "pages"), [("plain", 6), ("full", 7)])
def test_pdf_pages_and_metadata(outputs, kind, pages, tmp_path):
    out = tmp_path / "r.pdf"
    build_report(outputs[kind], out)
    reader = PdfReader(out)
    assert len(reader.pages) == pages
    assert reader.metadata.title == "zsb-replay report: flight.mcap"
    first = reader.pages[0].extract_text()
    assert "flight.mcap: summary" in first
    parquet = outputs[kind]
    gps, h = col(parquet, "gps_alt_m"), col(parquet, "h_zsb_m")
    fix = np.isfinite(gps)
    assert f"{rms(h[fix] - gps[fix]):.3f}" in first
    assert ("ZSB smoothed" in first) == (kind == "full")
    assert "Verdict" in first and first.index("Verdict") < first.index("Source file")
    assert "(continued, page 2)" in reader.pages[1].extract_text()
    titles = [reader.pages[i].extract_text() for i in range(2, pages)]
    assert "heights over time" in titles[0]
    assert "hypothesis probabilities" in titles[2]
    assert ("forward versus smoothed" in titles[-1]) == (kind == "full")


def test_long_summary_continues_on_further_pages(outputs, tmp_path):
    src = pq.read_table(outputs["plain"])
    meta = json.loads(src.schema.metadata[METADATA_KEY])
    meta["warnings"] = [f"warning {i}: " + "something went wrong " * (1 + i % 6) for i in range(70)]
    meta["completeness"] = 0.83
    parquet = tmp_path / "warned.parquet"
    pq.write_table(src.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode()}), parquet)
    out = tmp_path / "r.pdf"
    build_report(parquet, out)
    reader = PdfReader(out)
    summary = [p.extract_text() for p in reader.pages[: len(reader.pages) - 4]]
    assert len(summary) >= 2 and "(continued, page 2)" in summary[1]
    text = " ".join(summary)
    assert "Completeness 83.0 % of the log was read" in text
    assert "warning 0:" in text and "warning 69:" in text
    assert "heights over time" in reader.pages[len(summary)].extract_text()


# --- plot functions ----------------------------------------------------------------------


def _axes():
    from matplotlib.figure import Figure

    fig = Figure()
    return fig, fig.subplots(2, 1)


def test_plot_functions_draw_into_given_axes(outputs):
    data = load_report_data(outputs["full"])
    _, (ax, _) = _axes()
    plot_heights(ax, data)
    labels = ax.get_legend_handles_labels()[1]
    for label in ("raw baro", "GPS fixes", "ZSB", "ZSB smoothed", "KF2", "IMM", "truth"):
        assert label in labels
    assert "GPS outage" in labels  # the sample log has a 40 s outage
    assert ax.get_ylabel() == "height (m)"
    assert ax.get_xlabel().endswith("(s)")
    assert {f.key for f in iter_figures(data)} == {
        "heights",
        "residuals",
        "hypotheses",
        "estimates",
        "smoothing",
    }
    plain = load_report_data(outputs["plain"])
    assert "smoothing" not in {f.key for f in iter_figures(plain)}
    _, (ax_a, ax_b) = _axes()
    plot_estimates(ax_a, ax_b, plain)
    labels = ax_b.get_legend_handles_labels()[1]
    assert "ZSB" in labels and "ZSB smoothed" not in labels and "KF2" not in labels


def _with_columns(src: Path, dst: Path, **columns: np.ndarray) -> Path:
    table = pq.read_table(src)
    meta = table.schema.metadata
    for name, values in columns.items():
        field = pa.array(values, type=pa.float64())
        if name in table.column_names:
            table = table.set_column(table.column_names.index(name), name, field)
        else:
            table = table.append_column(name, field)
    pq.write_table(table.replace_schema_metadata(meta), dst)
    return dst


def test_px4_bias_and_clipped_comparator(outputs, tmp_path):
    src = outputs["full"]
    b = col(src, "b_zsb_m")
    kf2 = col(src, "h_kf2_m").copy()
    kf2[1500:1600] += 5000.0  # a comparator running far off
    parquet = _with_columns(
        src,
        tmp_path / "px4.parquet",
        b_px4_m=b + 0.3,
        b_var_px4_m2=np.full(b.shape[0], 0.04),
        h_kf2_m=kf2,
    )
    data = load_report_data(parquet)
    _, (ax_a, ax_b) = _axes()
    plot_estimates(ax_a, ax_b, data)
    labels = ax_b.get_legend_handles_labels()[1]
    assert "PX4 estimator_baro_bias" in labels and "PX4 \u00b11\u03c3" in labels
    _, (ax, _) = _axes()
    plot_heights(ax, data)
    labels = ax.get_legend_handles_labels()[1]
    assert "KF2 (clipped)" in labels and "IMM" in labels
    assert ax.get_ylim()[1] < 1000.0  # the y range follows the ZSB, not the runaway
    _, doc = parse_build(parquet, tmp_path / "px4.html")
    assert "PX4 baro bias" in doc.table()["Other series"][0]


def parse_build(parquet: Path, out: Path) -> tuple[str, _Doc]:
    build_report(parquet, out)
    return parse(out)


def test_gated_fixes_are_marked(outputs, tmp_path):
    """Fixes the innovation gate rejected keep their innovation but carry no alpha."""
    src = pq.read_table(outputs["plain"])
    fix_rows = np.flatnonzero(np.isfinite(col(outputs["plain"], "gps_alt_m")))[5:15]
    alpha = src.column("alpha").combine_chunks()
    valid = np.ones(src.num_rows, dtype=bool)
    valid[fix_rows] = False
    valid &= alpha.is_valid().to_numpy(zero_copy_only=False)
    m = alpha.type.list_size
    gated_alpha = pa.FixedSizeListArray.from_arrays(alpha.values, m, mask=pa.array(~valid))
    table = src.set_column(src.column_names.index("alpha"), "alpha", gated_alpha)
    meta = json.loads(src.schema.metadata[METADATA_KEY])
    meta["counts"]["fixes_gated"] = 10
    parquet = tmp_path / "gated.parquet"
    pq.write_table(
        table.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode()}), parquet
    )

    data = load_report_data(parquet)
    assert int(data.gated.sum()) == 10
    assert data.alpha.shape[0] == int(np.isfinite(col(parquet, "gps_alt_m")).sum()) - 10
    _, (ax_r, ax_n) = _axes()
    plot_innovations(ax_r, data)
    plot_nis(ax_n, data)
    for ax in (ax_r, ax_n):
        assert "gated, not used (10)" in ax.get_legend_handles_labels()[1]
    assert dict(summary_tables(data).rows)["GPS fixes gated"].startswith("10 ")


def test_hypotheses_row_says_what_the_form_does(outputs):
    """The moving form's nodes follow a's estimate (the grid only bounds them); the paper
    form's candidates are the grid itself, with its spacing."""
    import dataclasses

    data = load_report_data(outputs["plain"])
    assert data.meta["filter"]["form"] == "moving"
    moving = dict(summary_tables(data).rows)["Hypotheses"]
    assert moving == "15 nodes moving with a's estimate, allowed from -0.0500 to 0.0500"
    paper_meta = {**data.meta, "filter": {**data.meta["filter"], "form": "paper"}}
    paper = dict(summary_tables(dataclasses.replace(data, meta=paper_meta)).rows)["Hypotheses"]
    assert paper == "15 candidates a from -0.0500 to 0.0500 (spacing 0.0071)"


# --- decimation --------------------------------------------------------------------------


def test_minmax_keeps_extremes_and_envelope():
    rng = np.random.default_rng(3)
    n = 1_000_000
    t = np.arange(n) * 0.02
    y = rng.normal(0.0, 1.0, n)
    y[123_457] = 40.0  # a one-sample spike
    y[777_777] = -35.0
    y[10:20_000] = np.nan  # a gap in the estimate
    x, v = minmax(t, y, 1000)
    assert x.shape[0] <= 2 * 1000 and np.all(np.diff(x) >= 0)
    assert np.nanmax(v) == 40.0 and np.nanmin(v) == -35.0
    # Bins 1-19 hold only NaN and stay gaps; bin 0 has 10 finite samples, bin 20 on all.
    assert np.isfinite(v[:2]).all() and np.isnan(v[2:40]).all() and np.isfinite(v[40:]).all()
    short_t, short_y = minmax(t[:100], y[:100], 1000)
    assert np.array_equal(short_t, t[:100]) and np.array_equal(short_y, y[:100], equal_nan=True)
    xe, lo, hi = envelope(t, y - 1.0, y + 1.0, 500)
    assert xe.shape[0] <= 500 and np.nanmax(hi) == 41.0 and np.nanmin(lo) == -36.0


def test_break_gaps_and_heatmap_bins():
    t = np.array([0.0, 1.0, 2.0, 3.0, 30.0, 31.0, 32.0])
    x, y = break_gaps(t, t * 2)
    assert x.shape[0] == 8 and np.isnan(y[4]) and x[4] == 16.5
    assert break_gaps(t[:4], t[:4])[0].shape[0] == 4  # no gap, unchanged

    rows = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], dtype=np.float32)
    edges, binned = heatmap_bins(np.array([0.0, 0.5, 9.5]), rows, t_end=10.0, n_bins=3)
    assert edges.tolist() == pytest.approx([0.0, 10 / 3, 20 / 3, 10.0])
    # Bin 0 averages its two fixes, bin 1 (no fix) holds them, bin 2 has the last one.
    assert binned.tolist() == [[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]
    edges, binned = heatmap_bins(np.array([0.0, 9.0]), rows[:2], t_end=10.0, n_bins=2)
    assert binned.tolist() == [[1.0, 0.0], [0.0, 1.0]]


def test_large_flight_is_decimated_for_drawing_only(outputs, tmp_path):
    """About 100,000 rows (2.8 h at 10 Hz): every drawn series is bounded, the numbers use
    all rows."""
    src = pq.read_table(outputs["full"])
    reps = 34
    n = src.num_rows * reps
    cols = {}
    for name in src.column_names:
        c = src.column(name).combine_chunks()
        cols[name] = pa.concat_arrays([c] * reps)
    t_s = np.arange(n) * 0.1
    cols["t_s"] = pa.array(t_s)
    cols["timestamp"] = pa.array(
        1_700_000_000_000_000_000 + (t_s * 1e9).astype(np.int64), type=pa.timestamp("ns", "UTC")
    )
    big = pa.table(cols).replace_schema_metadata(src.schema.metadata)
    parquet = tmp_path / "big.parquet"
    pq.write_table(big, parquet)

    data = load_report_data(parquet)
    assert data.summary.baro_samples == n
    assert data.time_unit == (60.0, "min")
    fix = np.isfinite(np.asarray(big.column("gps_alt_m").to_numpy(zero_copy_only=False)))
    m = big.schema.field("alpha").type.list_size
    assert data.alpha.shape == (int(fix.sum()), m) and int(fix.sum()) > MAX_POINTS
    keys = []
    for fig in iter_figures(data):
        keys.append(fig.key)
        for ax in fig.figure.axes:
            for line in ax.get_lines():
                assert len(line.get_xdata()) <= 2 * DRAW_BINS + 200, (fig.key, line.get_label())
            for coll in ax.collections:
                assert len(coll.get_offsets()) <= MAX_POINTS + 2 * DRAW_BINS + 200, fig.key
            # The thinned clouds say so in their legend entries.
            labels = " ".join(ax.get_legend_handles_labels()[1])
            if fig.key == "residuals" and "innovation" in labels:
                assert "(1 in " in labels
    assert keys == ["heights", "residuals", "hypotheses", "estimates", "smoothing"]
    tables = summary_tables(data)
    rows = dict(tables.rows)
    assert rows["Baro samples"] == str(n)
    assert rows["Duration"].startswith(f"{t_s[-1]:.1f} s")
    gps, h = big.column("gps_alt_m").to_numpy(zero_copy_only=False), col(parquet, "h_zsb_m")
    zsb = next(r for r in tables.rms_rows if r[0] == "ZSB")
    assert zsb[1] == f"{rms(h[fix] - gps[fix]):.3f}"


# --- bad input ---------------------------------------------------------------------------


def test_bad_inputs(outputs, tmp_path):
    out = tmp_path / "r.html"
    text = tmp_path / "notes.parquet"
    text.write_text("not parquet")
    with pytest.raises(LogError, match="not a readable Parquet"):
        build_report(text, out)
    foreign = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"x": [1.0, 2.0]}), foreign)
    with pytest.raises(LogError, match="not a zsb-replay output"):
        build_report(foreign, out)
    with pytest.raises(LogError, match="no such file"):
        build_report(tmp_path / "missing.parquet", out)
    with pytest.raises(LogError, match="is a directory"):
        build_report(tmp_path, out)

    src = pq.read_table(outputs["plain"])
    dropped = tmp_path / "dropped.parquet"
    pq.write_table(src.drop_columns(["nis", "alpha"]), dropped)
    with pytest.raises(LogError, match=r"missing column\(s\) nis, alpha"):
        build_report(dropped, out)

    wrong = tmp_path / "wrong.parquet"
    i = src.column_names.index("h_zsb_m")
    as_text = pa.array([str(v) for v in range(src.num_rows)])
    pq.write_table(src.set_column(i, "h_zsb_m", as_text), wrong)
    with pytest.raises(LogError, match="column 'h_zsb_m' is string, not a number"):
        build_report(wrong, out)

    bad_meta = tmp_path / "meta.parquet"
    pq.write_table(src.replace_schema_metadata({METADATA_KEY: b"[1, 2]"}), bad_meta)
    with pytest.raises(LogError, match="metadata is not a JSON object"):
        build_report(bad_meta, out)
    meta = json.loads(src.schema.metadata[METADATA_KEY])
    meta["counts"]["fixes_rejected"] = "many"
    pq.write_table(src.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode()}), bad_meta)
    with pytest.raises(LogError, match=r"counts\.fixes_rejected"):
        build_report(bad_meta, out)

    empty = tmp_path / "empty.parquet"
    pq.write_table(src.slice(0, 0), empty)
    with pytest.raises(LogError, match="no rows"):
        build_report(empty, out)
    assert not out.exists() and leftovers(tmp_path) == []


def test_grid_missing_from_metadata_is_a_note(outputs, tmp_path):
    src = pq.read_table(outputs["plain"])
    meta = json.loads(src.schema.metadata[METADATA_KEY])
    del meta["hypothesis_grid"]
    parquet = tmp_path / "nogrid.parquet"
    pq.write_table(src.replace_schema_metadata({METADATA_KEY: json.dumps(meta).encode()}), parquet)
    _, doc = parse_build(parquet, tmp_path / "r.html")
    assert any("no usable hypothesis_grid" in item for item in doc.items)
    assert len(doc.bokeh_divs) == 4


def test_bad_outputs(outputs, tmp_path):
    parquet = outputs["plain"]
    with pytest.raises(
        ConfigError, match=r"\[--output\] .*r\.txt.*'\.txt'.*\.html, \.htm or \.pdf"
    ):
        build_report(parquet, tmp_path / "r.txt")
    with pytest.raises(ConfigError, match=r"\(none\)"):
        build_report(parquet, tmp_path / "report")

    existing = tmp_path / "r.pdf"
    existing.write_bytes(b"keep me")
    with pytest.raises(OutputError, match="--force"):
        build_report(parquet, existing)
    assert existing.read_bytes() == b"keep me"
    build_report(parquet, existing, force=True)
    assert len(PdfReader(existing).pages) == 6

    with pytest.raises(OutputError, match="does not exist"):
        build_report(parquet, tmp_path / "no_dir" / "r.html")
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(OutputError, match="not writable"):
            build_report(parquet, ro / "r.html")
    assert report_format(Path("R.HTM")) == "html" and report_format(Path("a.b.PDF")) == "pdf"
    assert leftovers(tmp_path) == []


def test_failure_while_drawing_leaves_nothing(outputs, tmp_path, monkeypatch):
    import zsb_replay.report.html as report_html

    def boom(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report_html, "render_html", boom)
    out = tmp_path / "r.html"
    with pytest.raises(KeyboardInterrupt):
        build_report(outputs["plain"], out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_report_code_is_not_imported_eagerly():
    code = (
        "import sys, zsb_replay, zsb_replay.cli, zsb_replay.report\n"
        "heavy = [m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'pyarrow')]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- CLI ---------------------------------------------------------------------------------


def test_cli_report(outputs, tmp_path):
    out = tmp_path / "r.pdf"
    result = invoke("report", outputs["full"], "-o", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output
    assert len(PdfReader(out).pages) == 7
    assert_clean_error(invoke("report", outputs["full"], "-o", out), EXIT_OUTPUT, "--force")
    quiet = invoke("-q", "report", outputs["plain"], "-o", out, "--force")
    assert quiet.exit_code == 0 and quiet.output == ""
    assert len(PdfReader(out).pages) == 6
    assert_clean_error(
        invoke("report", outputs["full"], "-o", tmp_path / "r.docx"), EXIT_CONFIG, "--output"
    )
    assert_clean_error(invoke("report", SAMPLE, "-o", tmp_path / "s.html"), EXIT_LOG, "Parquet")
    assert_clean_error(
        invoke("report", outputs["full"], "-o", tmp_path / "nope" / "r.html"),
        EXIT_OUTPUT,
        "does not exist",
    )
    help_text = invoke("report", "--help").output
    assert "--output" in help_text and "--force" in help_text


def test_cli_run_with_report(tmp_path):
    parquet, report = tmp_path / "o.parquet", tmp_path / "o.html"
    result = invoke(SAMPLE, "-o", parquet, "--smooth", "--report", report)
    assert result.exit_code == 0, result.output
    assert f"wrote {report}" in result.output
    _, doc = parse(report)
    assert len(doc.bokeh_divs) == 5
    assert doc.table()["Output file"] == [str(parquet)]
    # The report path is checked before the replay: nothing is written on a bad one.
    other = tmp_path / "p.parquet"
    assert_clean_error(
        invoke(SAMPLE, "-o", other, "--report", tmp_path / "p.txt"),
        EXIT_CONFIG,
        "[--report]",
        "p.txt",
    )
    assert_clean_error(
        invoke("run", SAMPLE, "-o", other, "--report", report), EXIT_OUTPUT, str(report), "--force"
    )
    assert not other.exists()
