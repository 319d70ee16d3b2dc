import numpy as np
import pytest

from zsb_replay.align import align
from zsb_replay.config import Config, IsaConfig
from zsb_replay.errors import ConfigError, DataError
from zsb_replay.geo import step_distances_m
from zsb_replay.isa import isa_altitude_m, isa_pressure_pa
from zsb_replay.schema import (
    AuxSeries,
    BaroSeries,
    ChannelInfo,
    GpsSeries,
    SchemaError,
    SensorLog,
    SourceInfo,
)

T0 = 1_700_000_000_000_000_000
S = 1_000_000_000


def make_log(
    baro_t_s,
    pressure=None,
    alt=None,
    gps_t_s=(),
    gps_alt=(),
    var=None,
    lat=None,
    lon=None,
    fix_ok=None,
    relative=False,
    aux=None,
):
    bt = T0 + np.round(np.asarray(baro_t_s, dtype=float) * S).astype(np.int64)
    nb = bt.shape[0]
    if alt is None:
        alt_m = np.full(nb, np.nan)
        p = np.asarray(pressure, dtype=float)
    else:
        alt_m = np.asarray(alt, dtype=float)
        p = None if pressure is None else np.asarray(pressure, dtype=float)
    gt = T0 + np.round(np.asarray(gps_t_s, dtype=float) * S).astype(np.int64)
    ng = gt.shape[0]

    def col(v, default):
        return np.full(ng, default) if v is None else np.asarray(v, dtype=float)

    gps = GpsSeries(
        t_ns=gt,
        alt_m=np.asarray(gps_alt, dtype=float),
        var_m2=col(var, np.nan),
        lat_deg=col(lat, np.nan),
        lon_deg=col(lon, np.nan),
        fix_ok=np.ones(ng, dtype=bool) if fix_ok is None else np.asarray(fix_ok, dtype=bool),
    )
    source = SourceInfo(
        path="test.log",
        format="csv",
        baro_channel=ChannelInfo("/baro", "x", "x", nb),
        gps_channel=ChannelInfo("/gps", "x", "x", ng),
    )
    return SensorLog(BaroSeries(bt, alt_m, p, relative=relative), gps, source, aux=aux or {})


def test_isa_round_trip_and_reference_values():
    h = np.linspace(-400.0, 11000.0, 50)
    assert np.allclose(isa_altitude_m(isa_pressure_pa(h)), h, atol=1e-9)
    assert isa_altitude_m(101325.0) == pytest.approx(0.0, abs=1e-12)
    # ISA: 1000 m is 89874.6 Pa.
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=0.1)
    warm = IsaConfig(t0_k=298.15)
    assert isa_altitude_m(89874.6, warm) > isa_altitude_m(89874.6)


def test_step_distances():
    lat = np.array([0.0, 1.0, np.nan, 2.0])
    lon = np.zeros(4)
    d = step_distances_m(lat, lon)
    one_deg = 6_371_008.8 * np.pi / 180
    assert d[0] == 0.0
    assert d[1] == pytest.approx(one_deg, rel=1e-12)
    assert d[2] == 0.0
    assert d[3] == pytest.approx(one_deg, rel=1e-12)  # counted at the next positioned fix
    assert step_distances_m(np.array([np.nan]), np.array([np.nan])).tolist() == [0.0]


def test_pressure_converted_and_fixes_attached():
    bt = np.arange(0.0, 10.0, 0.5)
    alt_true = 100.0 + 2.0 * bt
    log = make_log(
        bt,
        pressure=isa_pressure_pa(alt_true),
        gps_t_s=[0.0, 1.25, 3.0],
        gps_alt=[99, 102, 106],
        var=[4.0, np.nan, 9.0],
    )
    f = align(log, Config())
    assert np.allclose(f.baro_alt_m, alt_true, atol=1e-9)
    assert f.fix_row.tolist() == [0, 3, 6]  # first baro row at or after each fix
    assert np.allclose(f.fix_baro_m, [100.0, 102.5, 106.0], atol=1e-9)  # interpolated
    assert f.fix_var_m2.tolist() == [4.0, 6.25, 9.0]  # own variance, else the default
    assert f.counts["fixes_default_variance"] == 1
    assert f.fix_dt_s.tolist() == [0.0, 1.25, 1.75]
    assert f.fix_dl_m.tolist() == [0.0, 0.0, 0.0]
    assert any("no horizontal position" in w for w in f.warnings)
    assert f.row_gps_alt_m[3] == 102 and np.isnan(f.row_gps_alt_m[2])
    assert f.h0_m == 0.0
    assert f.baro_pressure_pa is not None


def test_covariance_can_be_ignored():
    log = make_log([0, 1, 2], alt=[1, 2, 3], gps_t_s=[0.5], gps_alt=[2], var=[1.0])
    cfg = Config().with_overrides({"measurement.use_gps_covariance": False})
    assert align(log, cfg).fix_var_m2.tolist() == [6.25]


def test_rejections_are_counted():
    p = isa_pressure_pa(np.full(8, 50.0))
    p[1] = np.nan
    p[2] = -5.0
    log = make_log(
        np.arange(8.0),
        pressure=p,
        gps_t_s=[-1.0, 0.5, 1.5, 2.5, 9.0, 3.5],
        gps_alt=[50, 50, np.nan, 50, 50, 50],
        fix_ok=[True, True, True, False, True, True],
    )
    f = align(log, Config())
    assert f.counts["baro_rejected"] == {"nan": 1, "non_positive_pressure": 1}
    assert f.counts["baro_samples"] == 6
    assert f.counts["fixes_rejected"] == {
        "no_fix": 1,
        "nan": 1,
        "before_first_baro": 1,
        "after_last_baro": 1,
    }
    assert f.counts["fixes_used"] == 2
    assert any("not used" in w for w in f.warnings)


def test_sorting_and_duplicates():
    log = make_log(
        [0, 2, 1, 3, 3, 4, 4],
        alt=[0, 2, 1, 3, 3, 4, 9],
        gps_t_s=[2.0, 1.0, 1.0],
        gps_alt=[5, 6, 6],
    )
    f = align(log, Config())
    assert f.t_s.tolist() == [0, 1, 2, 3, 4]
    assert f.baro_alt_m.tolist() == [0, 1, 2, 3, 4]  # conflicting duplicate: first kept
    assert f.counts["baro_out_of_order"] == 1
    assert f.counts["baro_rejected"] == {"duplicate": 1, "duplicate_time": 1}
    assert f.counts["fixes_out_of_order"] == 1
    assert f.counts["fixes_rejected"] == {"duplicate": 1}
    assert f.fix_t_s.tolist() == [1.0, 2.0]


def test_fast_gps_two_fixes_on_one_row_both_used():
    log = make_log([0, 1, 2], alt=[0, 1, 2], gps_t_s=[0.2, 0.6, 1.0], gps_alt=[7, 8, 9])
    f = align(log, Config())
    assert f.fix_row.tolist() == [1, 1, 1]
    assert f.n_fixes == 3
    assert f.row_gps_alt_m[1] == 9  # the row shows the last
    assert f.counts["fixes_sharing_a_row"] == 2


def test_gps_delay_shifts_fix_times():
    log = make_log(np.arange(0.0, 5.0, 0.1), alt=np.arange(0.0, 50.0), gps_t_s=[2.0], gps_alt=[1])
    cfg = Config().with_overrides({"alignment.gps_delay_s": 0.25})
    f = align(log, cfg)
    assert f.fix_t_s[0] == pytest.approx(1.75)
    assert f.fix_baro_m[0] == pytest.approx(17.5)


def test_fix_in_a_baro_gap_is_rejected():
    bt = np.r_[np.arange(0.0, 5.0, 0.1), np.arange(20.0, 25.0, 0.1)]
    log = make_log(bt, alt=np.zeros(bt.shape[0]), gps_t_s=[1.0, 10.0, 21.0], gps_alt=[0, 0, 0])
    f = align(log, Config())
    assert f.counts["fixes_rejected"] == {"in_baro_gap": 1}
    assert f.n_fixes == 2


def test_distance_from_positions():
    log = make_log(
        np.arange(4.0),
        alt=np.zeros(4),
        gps_t_s=[0, 1, 2],
        gps_alt=[0, 0, 0],
        lat=[47.0, 47.001, 47.002],
        lon=[8.0, 8.0, 8.0],
    )
    f = align(log, Config())
    assert f.fix_dl_m[0] == 0.0
    assert f.fix_dl_m[1] == pytest.approx(111.2, rel=1e-3)
    assert not any("horizontal position" in w for w in f.warnings)


def test_hpa_pressure_is_a_units_error_with_a_fix():
    log = make_log([0, 1, 2], pressure=[1002.9, 1002.8, 1002.7], gps_t_s=[1], gps_alt=[100])
    with pytest.raises(DataError, match=r"test.log: .*looks like hPa.*--pressure-unit hPa"):
        align(log, Config())
    f = align(log, Config(), pressure_unit="hPa")
    assert f.baro_pressure_pa is not None and f.baro_pressure_pa[0] == pytest.approx(100290.0)
    with pytest.raises(ConfigError, match="unknown pressure unit"):
        align(log, Config(), pressure_unit="psi")


def test_implausible_altitudes_are_units_errors():
    log = make_log([0, 1], alt=[5e5, 5e5], gps_t_s=[0.5], gps_alt=[1])
    with pytest.raises(DataError, match=r"baro altitude .* not a plausible"):
        align(log, Config())
    log = make_log([0, 1], alt=[1, 1], gps_t_s=[0.5, 0.6], gps_alt=[450_000.0, 451_000.0])
    with pytest.raises(DataError, match=r"GPS altitude .*mm"):
        align(log, Config())


def test_unusable_data_errors():
    with pytest.raises(DataError, match=r"no valid sample .*2 nan"):
        align(make_log([0, 1], alt=[np.nan, np.nan], gps_t_s=[0.5], gps_alt=[1]), Config())
    with pytest.raises(DataError, match=r"never has a usable fix .*2 no fix"):
        align(
            make_log([0, 1], alt=[1, 1], gps_t_s=[0.2, 0.5], gps_alt=[1, 1], fix_ok=[0, 0]),
            Config(),
        )
    with pytest.raises(DataError, match="no samples"):
        align(make_log([], alt=[], gps_t_s=[0.5], gps_alt=[1]), Config())


def test_aux_interpolated_to_rows():
    aux = {
        "h_true_m": AuxSeries(T0 + np.array([0, 2 * S], dtype=np.int64), np.array([0.0, 2.0])),
        "b_px4_m": AuxSeries(
            T0 + np.array([0, 2 * S], dtype=np.int64), np.array([5.0, 6.0]), interpolate=False
        ),
    }
    log = make_log([0, 1, 2, 3], alt=np.zeros(4), gps_t_s=[1], gps_alt=[0], aux=aux)
    f = align(log, Config())
    assert f.aux["h_true_m"][:3].tolist() == [0.0, 1.0, 2.0] and np.isnan(f.aux["h_true_m"][3])
    assert f.aux["b_px4_m"].tolist() == [5.0, 5.0, 6.0, 6.0]


def test_relative_baro_gets_a_datum():
    bt = np.arange(0.0, 20.0, 1.0)
    rel = np.r_[np.zeros(5), np.linspace(0, 30, 15)]
    gps_alt = 590.0 + rel
    log = make_log(bt, alt=rel, gps_t_s=bt, gps_alt=gps_alt, relative=True)
    f = align(log, Config())
    assert f.baro_relative
    assert f.baro_datum_m == pytest.approx(590.0)
    assert f.h0_m == pytest.approx(590.0)
    assert np.allclose(f.fix_baro_m, gps_alt)
    assert f.baro_alt_m.tolist() == rel.tolist()  # stored as logged


def test_schema_violation_is_a_bug_not_a_user_error():
    log = make_log([0, 1], alt=[1, 1], gps_t_s=[0.5], gps_alt=[1])
    bad = SensorLog(BaroSeries(log.baro.t_ns.astype(float), log.baro.alt_m), log.gps, log.source)  # type: ignore[arg-type]
    with pytest.raises(SchemaError, match="int64"):
        align(bad, Config())
