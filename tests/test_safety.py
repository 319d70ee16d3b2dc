"""Data safety and hostile input (issue 11): outputs never touch inputs, inputs are files or
bag directories, usage errors are one line, config values are bounded, log strings are
escaped, readers and alignment hand over nothing physically impossible."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from conftest import load_benchmark, make_streams

from zsb_replay.cli import main
from zsb_replay.errors import EXIT_CONFIG, EXIT_LOG, EXIT_OUTPUT
from zsb_replay.pipeline import replay
from zsb_replay.readers._rosmsg import ns_array
from zsb_replay.safety import captured_output, escape_text
from zsb_replay.writers import write_flight

REPO = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("ZSB_REAL_LOGS", REPO.parent / "shared" / "real_logs"))


fuzz = load_benchmark("fuzz")


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def one_error_line(res, code: int, *needles: str) -> str:
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output and "Usage:" not in res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("zsb-replay: error:")]
    assert len(errors) == 1, res.stderr
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


def digest(path: Path) -> str:
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        h.update(str(p.relative_to(path) if path.is_dir() else p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def mcap_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("log") / "X.mcap"
    write_flight(path, make_streams(), "mcap")
    return path


@pytest.fixture
def log_copy(mcap_log: Path, tmp_path: Path) -> Path:
    path = tmp_path / "X.mcap"
    shutil.copy(mcap_log, path)
    (tmp_path / "sub").mkdir()
    return path


# --------------------------------------------------------------------- outputs and inputs


@pytest.mark.parametrize("spelling", ["X.mcap", "./sub/../X.mcap", "link.parquet", "hard.pq"])
def test_output_that_is_the_log_is_refused_even_with_force(log_copy, tmp_path, spelling):
    (tmp_path / "link.parquet").symlink_to(log_copy)
    os.link(log_copy, tmp_path / "hard.pq")
    before = digest(log_copy)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        res = invoke("X.mcap", "-o", spelling, "--force")
    finally:
        os.chdir(cwd)
    one_error_line(res, EXIT_OUTPUT, "is the input")
    assert digest(log_copy) == before


def test_bag_directory_output_is_refused_and_never_deleted(tmp_path):
    bag = tmp_path / "bag"
    write_flight(bag, make_streams(), "ros2")
    before = digest(bag)
    one_error_line(invoke(bag, "-o", bag, "--force"), EXIT_OUTPUT, "is the input")
    res = invoke(bag, "-o", bag / "inside.parquet", "--force")
    one_error_line(res, EXIT_OUTPUT, "inside the input directory")
    assert digest(bag) == before and not (bag / "inside.parquet").exists()


def test_existing_directory_and_fifo_outputs_are_refused(log_copy, tmp_path):
    folder = tmp_path / "keep.parquet"
    folder.mkdir()
    (folder / "precious.txt").write_text("x")
    one_error_line(invoke(log_copy, "-o", folder, "--force"), EXIT_OUTPUT, "is a directory")
    assert (folder / "precious.txt").read_text() == "x"
    fifo = tmp_path / "pipe.parquet"
    os.mkfifo(fifo)
    one_error_line(invoke(log_copy, "-o", fifo, "--force"), EXIT_OUTPUT, "FIFO")
    assert fifo.is_fifo()


def test_force_replaces_a_regular_file(log_copy, tmp_path):
    out = tmp_path / "out.parquet"
    out.write_bytes(b"old")
    assert invoke(log_copy, "-o", out, "--force").exit_code == 0
    assert pq.read_table(out).num_rows == 300


def test_report_equal_to_output_and_wrong_suffix_are_usage_errors(log_copy, tmp_path):
    out = tmp_path / "r.html"
    res = invoke(log_copy, "-o", out, "--report", tmp_path / "sub" / ".." / "r.html")
    one_error_line(res, EXIT_CONFIG, "--report")
    one_error_line(invoke(log_copy, "-o", tmp_path / "out.csv"), EXIT_CONFIG, ".parquet")
    assert not out.exists() and not (tmp_path / "out.csv").exists()


def test_fifo_and_device_logs_are_refused_without_reading(tmp_path):
    fifo = tmp_path / "log.mcap"
    os.mkfifo(fifo)
    how, code, text = fuzz.run_cli([str(fifo), "-o", str(tmp_path / "o.parquet")], 20.0)
    assert (how, code) == ("exit", EXIT_LOG), text
    assert "FIFO" in text and len(text.strip().splitlines()) == 1
    how, code, text = fuzz.run_cli(["inspect", "/dev/zero"], 20.0)
    assert (how, code) == ("exit", EXIT_LOG) and "character device" in text


def test_unreadable_log_is_exit_3_in_one_line(log_copy, monkeypatch):
    real_open = os.open

    def refuse(path, flags, *args, **kw):
        if Path(path) == log_copy:
            raise PermissionError(13, "Permission denied")
        return real_open(path, flags, *args, **kw)

    monkeypatch.setattr("zsb_replay.safety.os.open", refuse)
    one_error_line(invoke(log_copy, "-o", log_copy.with_suffix(".parquet")), EXIT_LOG, "denied")


@pytest.mark.parametrize(
    "args",
    [["--bogus"], [], ["--compare"], ["--time-source", "sometimes"]],
    ids=["unknown option", "missing -o", "missing value", "bad choice"],
)
def test_usage_errors_are_one_line_with_a_hint(log_copy, tmp_path, args):
    out = [] if args == [] else ["-o", tmp_path / "o.parquet"]
    res = invoke(log_copy, *out, *args)
    line = one_error_line(res, EXIT_CONFIG, "--help")
    assert len([ln for ln in res.stderr.splitlines() if ln.strip()]) == 1, line


# ------------------------------------------------------------------------- config bounds


@pytest.mark.parametrize(
    "override",
    [
        "alignment.gps_delay_s=1e300",
        "hypotheses.count=100000000",
        "measurement.gps_var=inf",
        "measurement.baro_var=nan",
        "alignment.max_vertical_speed_m_s=0",
    ],
)
def test_config_values_are_range_checked(log_copy, tmp_path, override):
    res = invoke(log_copy, "-o", tmp_path / "o.parquet", "--set", override)
    one_error_line(res, EXIT_CONFIG, override.split("=")[0])


# ------------------------------------------------------------------------------ escaping


def test_escape_text_makes_every_control_visible():
    text = "a\x1b[2J\x1b]0;title\x07\x1b]52;c;Zm9v\x07\r\nzsb-replay: error: x\x9b\u202e\udc9f"
    out = escape_text(text)
    assert out.isprintable() and "\n" not in out and "\x1b" not in out
    assert out.startswith("a\\x1b[2J\\x1b]0;title\\x07") and "\\r\\n" in out
    assert escape_text("Höhe /baro") == "Höhe /baro"


HOSTILE = "/baro\x1b[31m\x07\nzsb-replay: error: injected line\x1b]52;c;Zm9v\x07"


def test_hostile_topic_names_are_escaped_in_inspect_errors_warnings_and_html(tmp_path):
    log = tmp_path / "h.mcap"
    write_flight(log, make_streams(baro_topic=HOSTILE, gps_topic=HOSTILE + "gps"), "mcap")
    runs = [
        invoke("inspect", log),
        invoke(log, "-o", tmp_path / "o.parquet", "--report", tmp_path / "r.html"),
        invoke(log, "-o", tmp_path / "x.parquet", "--gps-topic", HOSTILE + "nope"),
    ]
    assert runs[0].exit_code == 0 and runs[1].exit_code == 0, runs[1].output
    assert runs[2].exit_code == EXIT_LOG
    for res in runs:
        assert "\x1b" not in res.output and "\x07" not in res.output
        assert not any(
            ln.startswith("zsb-replay: error: injected") for ln in res.output.splitlines()
        )
    assert "\\x1b[31m\\x07\\nzsb-replay: error: injected line" in runs[0].output
    html = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "\x1b" not in html and "\x07" not in html and "\\x1b[31m" in html


# ------------------------------------------------------------------ third-party noise


def test_captured_output_takes_python_and_c_level_prints():
    import ctypes

    with captured_output() as lines:
        print("from python")
        print("to stderr", file=sys.stderr)
        libc = ctypes.CDLL(None)
        libc.puts(b"from C")
    assert lines == ["from python", "to stderr", "from C"]


def test_pymavlink_noise_becomes_a_counted_warning(tmp_path):
    src = REAL / "ardupilot" / "log171.bin"
    if not src.exists():
        pytest.skip(f"real logs absent: {src}")
    log = tmp_path / "log171.bin"
    data = bytearray(src.read_bytes())
    data += bytes(np.random.default_rng(5).integers(0, 256, 4000, dtype=np.uint8))
    log.write_bytes(bytes(data))
    how, code, text = fuzz.run_cli([str(log), "-o", str(tmp_path / "o.parquet")], 60.0)
    assert (how, code) == ("exit", 0), text
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert all(ln.startswith("zsb-replay: ") for ln in lines), text
    assert any("pymavlink reported" in ln for ln in lines), text
    meta = json.loads(pq.read_schema(tmp_path / "o.parquet").metadata[b"zsb_replay"])
    assert meta["counts"]["library_messages"] >= 1


# -------------------------------------------------------------- time and value sanity


def test_uint64_stamps_beyond_int64_do_not_overflow():
    got = ns_array([2**64 - 1, 5])
    assert got.dtype == np.int64 and got.tolist() == [2**63 - 1, 5]


def test_one_corrupt_stamp_is_rejected_and_never_stretches_the_output(tmp_path):
    streams = make_streams(n_baro=600, n_gps=120)
    base = replay(_write(tmp_path / "clean.mcap", streams))
    for k, stamp in ((100, 32_000_000 * 10**9), (300, 2_130_000_000 * 10**9)):
        t = streams.baro_t_ns.copy()
        t[k] = stamp  # 1971 and 2037 (ROS time is 32-bit seconds)
        bad = make_streams(n_baro=600, n_gps=120, baro_t_ns=t)
        result = replay(_write(tmp_path / f"bad{k}.mcap", bad))
        span = result.flight.t_s[-1]
        assert span == pytest.approx(base.flight.t_s[-1], abs=0.05)
        assert result.counts()["baro_rejected"]["time_outlier"] == 1
        assert any("far outside the log's bulk" in w for w in result.warnings)


def _write(path: Path, streams) -> Path:
    write_flight(path, streams, "mcap" if path.suffix == ".mcap" else "csv")
    return path


def _flight_3000():
    return make_streams(n_baro=3000, n_gps=300, baro_dt_ns=100_000_000, gps_dt_ns=1_000_000_000)


def test_absurd_pressure_sample_changes_no_other_row(tmp_path):
    streams = _flight_3000()
    k = 1234
    p = streams.baro_pressure_pa.copy()
    p[k] = 1.26e191
    bad = replay(_write(tmp_path / "bad.mcap", make_streams(**_same(streams), baro_pressure_pa=p)))
    keep = np.ones(3000, dtype=bool)
    keep[k] = False
    dropped = make_streams(
        **_same(streams),
        baro_t_ns=streams.baro_t_ns[keep],
        baro_pressure_pa=streams.baro_pressure_pa[keep],
        baro_log_t_ns=streams.baro_log_t_ns[keep],
    )
    ref = replay(_write(tmp_path / "dropped.mcap", dropped))
    assert bad.counts()["baro_rejected"]["pressure_out_of_range"] == 1
    assert bad.flight.n_rows == 2999
    np.testing.assert_array_equal(bad.rows.h_m, ref.rows.h_m)
    clean = replay(_write(tmp_path / "clean.mcap", streams))
    assert np.nanmax(np.abs(np.delete(clean.rows.h_m, k) - bad.rows.h_m)) < 0.1


def _same(streams) -> dict:
    return {"n_baro": 3000, "n_gps": 300, "baro_dt_ns": 100_000_000, "gps_dt_ns": 1_000_000_000}


def test_gps_free_baro_sample_500_m_off_is_rejected_alone(tmp_path):
    streams = _flight_3000()
    t_gps = streams.gps_t_ns
    # A baro sample far from any fix time (between two fixes, 0.5 s from each).
    k = int(np.searchsorted(streams.baro_t_ns, t_gps[100] + 500_000_000))
    h = 44330.77 * (1 - (streams.baro_pressure_pa / 101325.0) ** 0.190263)
    p = streams.baro_pressure_pa.copy()
    p[k] = 101325.0 * (1 - (h[k] + 500.0) / 44330.77) ** (1 / 0.190263)
    result = replay(
        _write(tmp_path / "spike.mcap", make_streams(**_same(streams), baro_pressure_pa=p))
    )
    assert result.counts()["baro_rejected"] == {"spike": 1}
    assert result.flight.n_rows == 2999
    assert streams.baro_t_ns[k] not in set(result.flight.t_ns.tolist())


def test_pressure_unit_that_makes_the_median_implausible_is_exit_3(log_copy, tmp_path):
    res = invoke(log_copy, "-o", tmp_path / "o.parquet", "--pressure-unit", "hPa")
    one_error_line(res, EXIT_LOG, "--pressure-unit")


# ------------------------------------------------------------------------------- CSV


def test_csv_cut_inside_its_last_number_drops_that_line(tmp_path):
    path = _write(tmp_path / "f.csv", make_streams())
    data = path.read_bytes().rstrip(b"\n")
    last = data[data.rfind(b"\n") + 1 :]
    assert last.split(b",")[1], "the last row carries a pressure"
    cut = data[: data.rfind(b"\n") + 1] + last[: last.index(b".") - 2]
    path.write_bytes(cut)
    result = replay(path)
    assert result.flight.n_rows == 299
    assert result.source.completeness == pytest.approx((data.rfind(b"\n") + 1) / len(cut))
    assert result.source.completeness < 1.0
    assert any("cut off at byte" in w for w in result.warnings)
    whole = replay(_write(tmp_path / "g.csv", make_streams()))
    assert whole.source.completeness == 1.0 and whole.flight.n_rows == 300


def test_csv_encoding_error_is_one_line_exit_3(tmp_path):
    # A file whose start is UTF-8 (a bad byte there is read as Latin-1 text) with a byte
    # that is not UTF-8 after the sniffed start: pyarrow used to print "Exception ignored".
    path = _write(tmp_path / "f.csv", make_streams(n_baro=4000, n_gps=400))
    data = bytearray(path.read_bytes())
    assert len(data) > 300 * 1024
    data[len(data) - 5000] = 0xFF
    path.write_bytes(bytes(data))
    res = invoke(path, "-o", tmp_path / "o.parquet")
    one_error_line(res, EXIT_LOG, "not valid UTF-8")
    assert "Exception ignored" not in res.output


def test_csv_cr_inside_a_quoted_header_is_fine(tmp_path):
    path = tmp_path / "cr.csv"
    rows = ['"time_s","baro\ralt_m","gps_alt_m"']
    rows += [
        f"{i * 0.1:.1f},{100 + np.sin(i / 10):.3f},{101 + np.sin(i / 10):.3f}" for i in range(200)
    ]
    path.write_text("\n".join(rows) + "\n", newline="")
    res = invoke(path, "-o", tmp_path / "o.parquet", "--csv-column", "baro_alt=2")
    assert res.exit_code == 0, res.output
    assert pq.read_table(tmp_path / "o.parquet").num_rows == 200


# ------------------------------------------------------------------- MCAP truncation


def test_cut_zstd_chunk_completeness_follows_what_was_recovered(tmp_path):
    streams = make_streams(n_baro=3000, n_gps=300)
    full = tmp_path / "one-chunk.mcap"
    from zsb_replay.writers.ros import write_mcap

    write_mcap(full, streams, compression="zstd", chunk_size=1 << 30)  # one big chunk
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])
    from zsb_replay.readers import read_log

    log = read_log(cut)
    rows = len(log.baro) / 3000
    assert 0 < rows < 1
    assert abs(log.source.completeness - rows) < 0.05, (log.source.completeness, rows)
    note = log.source.warnings[0]
    assert note.startswith(f"log is truncated: the file ends at byte {int(0.6 * len(data))},")
    assert "inside a Chunk record" in note and "(by bytes)" in note


def test_cut_bag_storage_completeness_is_by_messages(tmp_path):
    bag = tmp_path / "bag"
    write_flight(bag, make_streams(n_baro=3000, n_gps=300), "ros2-mcap")
    store = next(bag.glob("*.mcap"))
    store.write_bytes(store.read_bytes()[: store.stat().st_size // 2])
    from zsb_replay.readers import read_log

    log = read_log(bag)
    total = 3000 + 300 + 3000  # baro, GPS, truth messages in metadata.yaml
    assert f"of the {total} messages listed" in log.source.warnings[0]
    read = int(log.source.warnings[0].split("read ")[1].split(" of")[0])
    assert log.source.completeness == pytest.approx(read / total)


def test_one_corrupt_igc_time_of_day_is_no_midnight_wrap(tmp_path):
    src = REAL / "igc" / "skydrop-2019-04-15.igc"
    if not src.exists():
        pytest.skip(f"real logs absent: {src}")
    lines = src.read_bytes().split(b"\n")
    b_rows = [i for i, ln in enumerate(lines) if ln.startswith(b"B")]
    k = b_rows[len(b_rows) // 2]
    hh = int(lines[k][1:3])
    lines[k] = lines[k][:1] + b"%02d" % ((hh + 12) % 24) + lines[k][3:]  # 12 h off
    bad = tmp_path / "bad.igc"
    bad.write_bytes(b"\n".join(lines))
    clean, result = replay(src), replay(bad)
    assert result.flight.n_segments == 1
    assert result.flight.t_s[-1] == pytest.approx(clean.flight.t_s[-1])
    assert result.counts()["baro_rejected"]["time_outlier"] == 1
