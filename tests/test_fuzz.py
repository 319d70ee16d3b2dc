"""A seeded share of the hostile-input campaign (``benchmarks/fuzz.py`` runs all of it).

Every sample format and real log is truncated, hit with 1, 8 or 64 random bytes, given a
zeroed 4 KiB block or appended garbage; each mutant is replayed by the CLI in a forked
child with a time limit and must end ``ok`` (exit 0, heights and time span like the clean
run's) or as a ``clean error`` (one ``zsb-replay: error:`` line, exit 2-4): never a
traceback, an internal error, a hang, a signal, foreign output or an absurd result.
"""

from __future__ import annotations

import pytest
from conftest import load_benchmark

#: Cases per log (mutations in turn) and the seed base: new seeds, not the campaign's.
CASES_PER_LOG = 8
SEED = 424242
#: A fixed correlated GPS share: the "auto" choice runs the filter once per candidate share,
#: which the readers' and the alignment's robustness under test does not need (the campaign
#: in benchmarks/fuzz.py runs the defaults).
EXTRA = ("--set", "measurement.gps_correlated_share=0")


fuzz = load_benchmark("fuzz")


@pytest.fixture(scope="module")
def references(tmp_path_factory) -> dict:
    fuzz.warm_up()
    work = tmp_path_factory.mktemp("fuzz-ref")
    return {
        name: fuzz.reference(name, path, work, extra=EXTRA)
        for name, path, _ in fuzz.available_samples()
    }


@pytest.mark.parametrize("name", [s[0] for s in fuzz.SAMPLES])
def test_mutants_end_ok_or_as_a_clean_error(name, references, tmp_path):
    sample = next((s for s in fuzz.available_samples() if s[0] == name), None)
    if sample is None:
        pytest.skip(f"{name}: the log is absent (real logs live in ../shared/real_logs)")
    bad = []
    for case in fuzz.cases([sample], CASES_PER_LOG, SEED):
        outcome = fuzz.run_case(*case, references[name], tmp_path, 30.0, EXTRA)
        if outcome.kind not in fuzz.ACCEPTABLE:
            bad.append(f"{outcome.mutation} seed {outcome.seed}: {outcome.kind} {outcome.detail}")
    assert not bad, "\n".join(bad)


def test_classifier_flags_each_bad_outcome(tmp_path):
    ref = fuzz.Reference(span_s=100.0, h_min_m=0.0, h_max_m=100.0)
    out = tmp_path / "none.parquet"
    assert fuzz.classify("hang", None, "", out, ref)[0] == "hang"
    assert fuzz.classify("signal", 11, "", out, ref)[0] == "signal"
    tb = "Traceback (most recent call last):\n  File x\nValueError: y\n"
    assert fuzz.classify("exit", 3, tb, out, ref)[0] == "traceback"
    assert fuzz.classify("exit", 3, "Exception ignored in: <f>\n", out, ref)[0] == "traceback"
    assert fuzz.classify("exit", 70, "zsb-replay: internal error: x\n", out, ref)[0] == "internal"
    assert fuzz.classify("exit", 0, "bad header 0x00 at 5\n", out, ref)[0] == "noise"
    err = "zsb-replay: error: x: corrupt\n"
    assert fuzz.classify("exit", 3, err, out, ref) == ("clean error", err.strip())
    assert fuzz.classify("exit", 3, err + err, out, ref)[0] == "noise"
