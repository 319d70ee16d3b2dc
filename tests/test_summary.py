import math

import numpy as np
import pyarrow as pa

from zsb_replay.summary import CHI2_1_95, find_outages, summarize


def test_chi2_bound():
    # P(chi2_1 <= x) = erf(sqrt(x / 2))
    assert math.erf(math.sqrt(CHI2_1_95 / 2)) == pytest_approx(0.95)


def pytest_approx(x):
    import pytest

    return pytest.approx(x, abs=1e-12)


def test_find_outages():
    fixes = np.r_[np.arange(0.0, 10.0, 1.0), np.arange(30.0, 40.0, 1.0)]
    out = find_outages(fixes, end_s=60.0)
    assert [(o.start_s, o.end_s) for o in out] == [(9.0, 30.0), (39.0, 60.0)]
    assert find_outages(np.arange(0.0, 10.0), end_s=10.0) == []
    assert [(o.start_s, o.end_s) for o in find_outages(np.zeros(0), 5.0)] == [(0.0, 5.0)]


def test_summarize_figures():
    n = 10
    gps = np.full(n, np.nan)
    gps[[2, 5, 8]] = [100.0, 101.0, 102.0]
    h = np.full(n, 100.5)
    nis = np.full(n, np.nan)
    nis[[2, 5, 8]] = [0.5, 1.0, 5.0]
    table = pa.table(
        {
            "t_s": np.arange(n, dtype=float),
            "baro_alt_m": np.full(n, 110.0),
            "gps_alt_m": pa.array(gps, mask=np.isnan(gps)),
            "h_zsb_m": h,
            "h_true_m": np.full(n, 100.0),
            "nis": pa.array(nis, mask=np.isnan(nis)),
            "alpha": pa.array([[1.0] if np.isfinite(g) else None for g in gps]),
        }
    )
    meta = {
        "source": {
            "path": "f.mcap",
            "format": "mcap",
            "baro_channel": {"topic": "/b"},
            "gps_channel": None,
        },
        "counts": {"fixes_used": 3, "fixes_rejected": {"no_fix": 4}},
        "final": {"a": 0.01, "a_std": 0.001, "b_m": 2.0, "b_std_m": 0.5},
        "warnings": ["w"],
        "completeness": 0.5,
    }
    s = summarize(table, meta)
    assert s.baro_samples == 10 and s.fixes_used == 3 and s.fixes_rejected == {"no_fix": 4}
    assert s.duration_s == 9.0
    assert s.baro_channel == "/b" and s.gps_channel is None
    assert s.rms_vs_gps_m["h_zsb_m"] == pytest_approx(np.sqrt((0.25 + 0.25 + 2.25) / 3))
    assert s.rms_vs_gps_m["baro_alt_m"] == pytest_approx(np.sqrt((100 + 81 + 64) / 3))
    assert s.rms_vs_truth_m == {"baro_alt_m": pytest_approx(10.0), "h_zsb_m": pytest_approx(0.5)}
    assert s.nis_mean == pytest_approx(6.5 / 3)
    assert s.nis_inside_95 == pytest_approx(2 / 3)
    d = s.to_dict()
    assert d["outage_count"] == 0 and d["completeness"] == 0.5 and d["warnings"] == ["w"]


def test_relative_baro_on_the_gps_datum_and_gated_fixes_excluded():
    gps = np.array([np.nan, 600.0, 601.0, 650.0])
    table = pa.table(
        {
            "t_s": np.arange(4.0),
            "baro_alt_m": np.array([0.0, 10.0, 11.0, 12.0]),  # relative to the ground
            "gps_alt_m": pa.array(gps, mask=np.isnan(gps)),
            "h_zsb_m": np.array([np.nan, 600.0, 601.0, 602.0]),
            "nis": pa.array([np.nan, 1.0, 2.0, 900.0], mask=[True, False, False, False]),
            "alpha": pa.array([None, [1.0], [1.0], None]),  # the last fix was gated
        }
    )
    s = summarize(table, {"baro_datum_m": 590.0})
    # The accuracy figures count the used fixes only (the gated fix 48 m off is left out).
    assert s.rms_vs_gps_m["baro_alt_m"] == pytest_approx(0.0)
    assert s.rms_vs_gps_m["h_zsb_m"] == pytest_approx(0.0)
    assert s.nis_mean == pytest_approx(1.5)
    assert s.nis_inside_95 == pytest_approx(1.0)
