"""The command line: main job, subcommands, and a clear error for every bad input."""

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from zsb_replay.cli import main
from zsb_replay.errors import EXIT_CONFIG, EXIT_LOG, EXIT_OUTPUT
from zsb_replay.simulate import SimulationParams, simulate_flight
from zsb_replay.writers import write_flight
from zsb_replay.writers.streams import FlightStreams

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def streams() -> FlightStreams:
    return simulate_flight(
        SimulationParams(duration_s=60.0, baro_rate_hz=10.0, gps_rate_hz=2.0), seed=3
    ).streams


@pytest.fixture(scope="module")
def mcap_log(streams, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "flight.mcap"
    write_flight(path, streams, "mcap")
    return path


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def assert_clean_error(result, code: int, *needles: str):
    assert result.exit_code == code, result.output
    text = result.output
    assert "Traceback" not in text
    lines = [ln for ln in text.splitlines() if ln.startswith("zsb-replay: error:")]
    assert len(lines) == 1, text
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_main_job_and_run_alias(mcap_log, tmp_path):
    out = tmp_path / "out.parquet"
    res = invoke(mcap_log, "-o", out)
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and str(out) in res.output
    assert pq.read_table(out).num_rows == 600
    out2 = tmp_path / "out2.parquet"
    res = invoke("run", mcap_log, "-o", out2, "--set", "hypotheses.count=11")
    assert res.exit_code == 0, res.output
    assert pq.read_schema(out2).field("alpha").type.list_size == 11


def test_verbosity(mcap_log, tmp_path, monkeypatch):
    import logging

    import zsb_replay.pipeline as pipeline

    real = pipeline.replay

    def replay(*args, **kwargs):  # one record at each level, from the library's logger
        probe = logging.getLogger("zsb_replay.pipeline")
        probe.debug("probe at debug")
        probe.info("probe at info")
        probe.warning("probe at warning")
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "replay", replay)
    runs = {}
    for flags in ((), ("-v",), ("-vv",), ("-q",)):
        res = invoke(*flags, mcap_log, "-o", tmp_path / f"o{len(runs)}.parquet")
        assert res.exit_code == 0, res.output
        runs[flags] = res.output
    shown = {
        flags: [lvl for lvl in ("debug", "info", "warning") if f"{lvl}: probe at {lvl}" in out]
        for flags, out in runs.items()
    }
    assert shown == {
        (): ["warning"],
        ("-v",): ["info", "warning"],
        ("-vv",): ["debug", "info", "warning"],
        ("-q",): [],
    }
    assert "zsb-replay: wrote" in runs[()] and "zsb-replay: wrote" in runs[("-v",)]
    assert runs[("-q",)] == ""


@pytest.mark.parametrize("cmd", [[], ["run"], ["inspect"], ["config"], ["simulate"]])
def test_help(cmd):
    res = invoke(*cmd, "--help")
    assert res.exit_code == 0
    assert "Usage:" in res.output


def test_inspect_text_and_json(mcap_log):
    res = invoke("inspect", mcap_log)
    assert res.exit_code == 0, res.output
    assert "/baro" in res.output and "/gps/fix" in res.output
    assert "uses baro: /baro" in res.output
    res = invoke("inspect", mcap_log, "--json")
    doc = json.loads(res.output)
    assert doc["format"] == "mcap"
    assert doc["baro"]["topic"] == "/baro" and doc["gps"]["topic"] == "/gps/fix"
    counts = {c["topic"]: c["count"] for c in doc["channels"]}
    assert counts["/baro"] == 600 and counts["/gps/fix"] == 120
    assert doc["problems"] == []


def test_config_prints_valid_toml_and_checks(tmp_path):
    res = invoke("config")
    assert res.exit_code == 0
    assert tomllib.loads(res.output)["hypotheses"]["count"] == 15
    good = tmp_path / "good.toml"
    good.write_text(res.output)
    assert invoke("config", "--check", good).exit_code == 0
    bad = tmp_path / "bad.toml"
    bad.write_text("[hypotheses]\ncount = -1\n")
    assert_clean_error(invoke("config", "--check", bad), EXIT_CONFIG, "hypotheses.count")


@pytest.mark.parametrize("fmt", ["mcap", "mcap-ros1", "ros1", "ros2", "ros2-mcap", "csv"])
def test_simulate_every_format_replays(fmt, tmp_path):
    log = tmp_path / f"sim_{fmt}"
    res = invoke("simulate", "-o", log, "--format", fmt, "--duration-s", "30", "--outage", "10:15")
    assert res.exit_code == 0, res.output
    res = invoke(log, "-o", tmp_path / "out.parquet")
    assert res.exit_code == 0, res.output
    assert "h_true_m" in pq.read_schema(tmp_path / "out.parquet").names


def test_simulate_cruise_height_and_correlated_gps(tmp_path):
    log = tmp_path / "sim.csv"
    args = ("simulate", "-o", log, "--duration-s", "600", "--gps-std-m", "5", "--seed", "2")
    res = invoke(*args, "--cruise-agl-m", "500", "--gps-correlated-share", "0.8")
    assert res.exit_code == 0, res.output
    table = pq_csv(log)
    fix = np.isfinite(table["gps_alt_m"])
    h_fix = np.interp(table["timestamp_ns"][fix], table["timestamp_ns"], table["h_true_m_filled"])
    err = table["gps_alt_m"][fix] - h_fix
    assert float(np.max(table["h_true_m_filled"])) >= 450 + 500  # cruise at 500 m above take-off
    assert float(np.corrcoef(err[:-1], err[1:])[0, 1]) > 0.6  # share * phi = 0.79 (white: 0)
    white = tmp_path / "white.csv"
    assert invoke(*args[:2], white, *args[3:]).exit_code == 0
    w = pq_csv(white)
    wfix = np.isfinite(w["gps_alt_m"])
    h_w = np.interp(w["timestamp_ns"][wfix], w["timestamp_ns"], w["h_true_m_filled"])
    werr = w["gps_alt_m"][wfix] - h_w
    assert abs(float(np.corrcoef(werr[:-1], werr[1:])[0, 1])) < 0.1
    res = invoke("simulate", "-o", tmp_path / "x.csv", "--gps-correlated-share", "1.5")
    assert_clean_error(res, EXIT_CONFIG, "gps_correlated_share")


def pq_csv(path):
    """The simulated CSV's columns as numpy arrays (truth forward-filled onto GPS rows)."""
    import pyarrow.csv as pacsv

    t = pacsv.read_csv(path)
    cols = {n: t.column(n).to_numpy(zero_copy_only=False).astype(float) for n in t.column_names}
    truth = cols["h_true_m"]
    known = np.isfinite(truth)
    cols["h_true_m_filled"] = np.interp(
        cols["timestamp_ns"], cols["timestamp_ns"][known], truth[known]
    )
    return cols


def test_simulate_bad_outage(tmp_path):
    res = invoke("simulate", "-o", tmp_path / "x.mcap", "--outage", "9:3")
    assert_clean_error(res, EXIT_CONFIG)
    assert not (tmp_path / "x.mcap").exists()


# --- every bad input: one line naming the file, a non-zero exit, no partial output ---


def test_missing_path(tmp_path):
    missing = tmp_path / "nope.mcap"
    assert_clean_error(
        invoke(missing, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(missing), "no such file"
    )


def test_unknown_format(tmp_path):
    f = tmp_path / "notes.docx"
    f.write_bytes(b"PK\x03\x04 not a log at all")
    assert_clean_error(
        invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f), "not a log format"
    )


def test_empty_file(tmp_path):
    f = tmp_path / "empty.mcap"
    f.touch()
    assert_clean_error(invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f), "empty")


@pytest.mark.parametrize("name", ["bad.mcap", "bad.bag"])
def test_corrupt_magic(tmp_path, name):
    f = tmp_path / name
    f.write_bytes(b"\x00garbage" * 200)
    assert_clean_error(invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f))
    assert not (tmp_path / "o.parquet").exists()


def test_garbage_records_in_mcap(mcap_log, tmp_path):
    data = bytearray(mcap_log.read_bytes())
    rng = np.random.default_rng(5)
    data[8:200] = rng.integers(0, 256, 192, dtype=np.uint8).tobytes()
    f = tmp_path / "garbled.mcap"
    f.write_bytes(bytes(data))
    assert_clean_error(invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f))


def test_corrupt_db3(streams, tmp_path):
    bag = tmp_path / "bag2"
    write_flight(bag, streams, "ros2")
    db3 = next(bag.glob("*.db3"))
    db3.write_bytes(b"SQLite format 3\x00" + b"\xff" * 4096)
    assert_clean_error(invoke(bag, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(bag))


def _streams_without(streams: FlightStreams, what: str) -> FlightStreams:
    import dataclasses

    e_i = np.zeros(0, dtype=np.int64)
    e_f = np.zeros(0)
    if what == "baro":
        return dataclasses.replace(streams, baro_t_ns=e_i, baro_pressure_pa=e_f, baro_log_t_ns=None)
    return dataclasses.replace(
        streams,
        gps_t_ns=e_i,
        gps_alt_m=e_f,
        gps_var_m2=e_f,
        gps_lat_deg=e_f,
        gps_lon_deg=e_f,
        gps_fix_ok=np.zeros(0, dtype=bool),
        gps_log_t_ns=None,
    )


@pytest.mark.parametrize(("missing", "flag"), [("baro", "--baro-topic"), ("gps", "--gps-topic")])
def test_no_channel(streams, tmp_path, missing, flag):
    f = tmp_path / "part.mcap"
    write_flight(f, _streams_without(streams, missing), "mcap")
    res = invoke(f, "-o", tmp_path / "o.parquet")
    assert_clean_error(res, EXIT_LOG, str(f), f"no {missing} channel", "channels:", flag)


def test_named_topic_missing(mcap_log, tmp_path):
    res = invoke(mcap_log, "-o", tmp_path / "o.parquet", "--baro-topic", "/baro2")
    assert_clean_error(res, EXIT_LOG, "/baro2", "not in the log", "/baro")


def test_gps_never_valid(streams, tmp_path):
    import dataclasses

    s = dataclasses.replace(streams, gps_fix_ok=np.zeros_like(streams.gps_fix_ok))
    f = tmp_path / "nofix.bag"
    write_flight(f, s, "ros1")
    assert_clean_error(
        invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f), "never has a usable fix"
    )


def test_all_nan(streams, tmp_path):
    import dataclasses

    s = dataclasses.replace(
        streams, baro_pressure_pa=np.full_like(streams.baro_pressure_pa, np.nan)
    )
    f = tmp_path / "nan.mcap"
    write_flight(f, s, "mcap")
    assert_clean_error(invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f), "no valid sample")


def test_csv_columns_not_matched(tmp_path):
    f = tmp_path / "odd.csv"
    f.write_text("when,how_high\n1,2\n2,3\n")
    assert_clean_error(invoke(f, "-o", tmp_path / "o.parquet"), EXIT_LOG, str(f), "--csv-column")


def test_existing_output(mcap_log, tmp_path):
    out = tmp_path / "o.parquet"
    out.write_bytes(b"keep me")
    assert_clean_error(invoke(mcap_log, "-o", out), EXIT_OUTPUT, str(out), "--force")
    assert out.read_bytes() == b"keep me"


def test_missing_output_folder(mcap_log, tmp_path):
    assert_clean_error(
        invoke(mcap_log, "-o", tmp_path / "no_dir" / "o.parquet"), EXIT_OUTPUT, "does not exist"
    )


def _read_only_case(log: Path, folder: Path) -> None:
    """The read-only-folder case itself: a clean error, nothing written into the folder."""
    ro = folder / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert_clean_error(invoke(log, "-o", ro / "o.parquet"), EXIT_OUTPUT, "not writable")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o700)


def _unprivileged(case, *args) -> None:
    """Run ``case(*args)`` in a forked child that has dropped root to ``nobody`` (65534).

    Root may write into a read-only folder, so as root the case runs as nobody; the child's
    exit status carries the result (an assertion's text goes to stderr).
    """
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 1
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            case(*args)
            code = 0
        except BaseException as exc:  # reported through the exit status
            sys.stderr.write(f"unprivileged case failed: {exc!r}\n")
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, "the case failed as user nobody (see stderr)"


def test_read_only_output_folder(mcap_log, tmp_path):
    if not (hasattr(os, "geteuid") and os.geteuid() == 0):
        _read_only_case(mcap_log, tmp_path)
        return
    # As root: nobody must read the log and enter the folder (pytest's tmp_path is 0700).
    import shutil
    import tempfile

    shared = Path(tempfile.mkdtemp(prefix="zsb-ro-"))
    try:
        shared.chmod(0o777)
        log = shared / "flight.mcap"
        shutil.copyfile(mcap_log, log)
        log.chmod(0o644)
        _unprivileged(_read_only_case, log, shared)
    finally:
        shutil.rmtree(shared, ignore_errors=True)


def test_bad_config(mcap_log, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[hypotheses]\na_min = 0.1\na_max = -0.1\n")
    out = tmp_path / "o.parquet"
    assert_clean_error(invoke(mcap_log, "-o", out, "--config", cfg), EXIT_CONFIG, str(cfg), "a_min")
    assert_clean_error(
        invoke(mcap_log, "-o", out, "--set", "init.colour=3"), EXIT_CONFIG, "init.colour"
    )
    assert not out.exists()


def test_internal_errors_are_reported_as_bugs(monkeypatch, mcap_log, tmp_path):
    import zsb_replay.pipeline as pipeline

    def boom(*_a, **_k):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(pipeline, "replay", boom)
    res = CliRunner().invoke(main, [str(mcap_log), "-o", str(tmp_path / "o.parquet")])
    assert res.exit_code == 70
    assert "internal error: RuntimeError: kaboom" in res.output
    assert "Traceback" not in res.output


def test_real_subprocess_on_a_sample_log(tmp_path):
    sample = REPO / "sample_logs" / "flight.mcap"
    if not sample.exists():
        pytest.fail("sample_logs/flight.mcap is missing (see sample_logs/README.md)")
    out = tmp_path / "out.parquet"
    proc = subprocess.run(
        [sys.executable, "-m", "zsb_replay", str(sample), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stderr
    assert pq.read_table(out).num_rows > 1000
    proc = subprocess.run(
        [sys.executable, "-m", "zsb_replay", str(sample), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert proc.returncode == EXIT_OUTPUT
    assert "Traceback" not in proc.stderr


def test_inspect_into_a_closed_pipe_is_no_internal_error(tmp_path):
    """`zsb-replay inspect LOG | head -1`: the pipe closes early; exit 141, no traceback."""
    sample = Path(__file__).resolve().parents[1] / "sample_logs" / "flight.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "zsb_replay", "inspect", str(sample)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "internal error" not in err and "Traceback" not in err
