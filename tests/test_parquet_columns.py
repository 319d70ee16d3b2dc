"""Each column of the Parquet output holds what its name promises, for every estimator.

The values are checked against the result they were written from (the per-row estimates
of each estimator, the flight's time and pressure), the nulls against where the estimates
are undefined, and the file's encoding against what the module documents.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import make_streams

from zsb_replay.config import load_config
from zsb_replay.errors import OutputError
from zsb_replay.output import parquet
from zsb_replay.pipeline import ReplayResult, replay
from zsb_replay.writers import write_flight


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cols") / "flight.mcap"
    write_flight(path, make_streams(600, 120, seed=4), "mcap")
    return path


@pytest.fixture(scope="module")
def result(log_path: Path) -> ReplayResult:
    return replay(log_path, load_config(None), smooth=True, compare=("kf2", "imm"), tune=False)


def _col(table: pa.Table, name: str) -> np.ndarray:
    """A float column as numpy, null as NaN."""
    return np.asarray(table[name].to_numpy(zero_copy_only=False), dtype=np.float64)


def test_time_and_baro_columns(result: ReplayResult) -> None:
    table = parquet.build_table(result)
    flight = result.flight
    np.testing.assert_array_equal(
        _col(table, "t_s"), (flight.t_ns - flight.t0_ns).astype(np.float64) * 1e-9
    )
    assert table["timestamp"].type == pa.timestamp("ns", tz="UTC")
    np.testing.assert_array_equal(table["timestamp"].to_numpy().astype(np.int64), flight.t_ns)
    assert flight.baro_pressure_pa is not None
    np.testing.assert_array_equal(_col(table, "baro_pressure_pa"), flight.baro_pressure_pa)
    np.testing.assert_array_equal(_col(table, "baro_alt_m"), flight.baro_alt_m)


def test_every_estimator_s_columns_hold_its_row_estimates(result: ReplayResult) -> None:
    table = parquet.build_table(result)
    rows, est = result.rows_between(0, result.flight.n_rows)
    np.testing.assert_array_equal(_col(table, "cov_ab_zsb_m"), rows.cov_ab_m)
    expected = {
        "a_smooth": est["smooth"].a,
        "a_var_smooth": est["smooth"].a_var,
        "b_smooth_m": est["smooth"].b_m,
        "b_var_smooth_m2": est["smooth"].b_var_m2,
        "h_smooth_m": est["smooth"].h_m,
        "h_std_smooth_m": est["smooth"].h_std_m,
        "a_kf2": est["kf2"].a,
        "b_kf2_m": est["kf2"].b_m,
        "h_kf2_m": est["kf2"].h_m,
        "h_kf2_smooth_m": est["kf2_smooth"].h_m,
        "a_imm": est["imm"].a,
        "b_imm_m": est["imm"].b_m,
        "h_imm_m": est["imm"].h_m,
    }
    for name, values in expected.items():
        np.testing.assert_array_equal(_col(table, name), values, err_msg=name)
        # NaN (before the first fix, as b_init is "auto") is written as null.
        assert table[name].null_count == int(np.count_nonzero(np.isnan(values))), name
    assert table["h_kf2_m"].null_count > 0


def test_extra_columns_follow_the_documented_order_then_by_name(result: ReplayResult) -> None:
    from zsb_replay.schema import AUX_COLUMNS, ESTIMATOR_COLUMNS, OUTPUT_COLUMNS

    flight = dataclasses.replace(
        result.flight, aux={**result.flight.aux, "zz_custom": np.ones(result.flight.n_rows)}
    )
    table = parquet.build_table(dataclasses.replace(result, flight=flight))
    names = table.column_names
    contract = [c.name for c in OUTPUT_COLUMNS]
    assert names[: len(contract)] == contract
    known = [c.name for c in (*AUX_COLUMNS, *ESTIMATOR_COLUMNS)]
    rest = names[len(contract) :]
    assert rest[-1] == "zz_custom"
    assert rest[:-1] == [n for n in known if n in rest]


def test_alpha_a_holds_the_moving_nodes(result: ReplayResult) -> None:
    table = parquet.build_table(result)
    node_a = result.zsb.node_a
    assert node_a is not None
    row_fix = result.row_fix
    alpha_a = table["alpha_a"].combine_chunks()
    valid = np.array(alpha_a.is_valid())
    values = np.asarray(alpha_a.values).reshape(-1, result.params.m)
    np.testing.assert_array_equal(values[valid], node_a[row_fix[valid]].astype(np.float32))
    assert not np.all(values[valid] == values[valid][0])  # the nodes moved


def test_alpha_a_of_the_paper_form_is_its_grid(log_path: Path) -> None:
    config = load_config(None, {"filter.form": "paper"})
    res = replay(log_path, config, tune=False)
    table = parquet.build_table(res)
    alpha_a = table["alpha_a"].combine_chunks()
    valid = np.array(alpha_a.is_valid())
    values = np.asarray(alpha_a.values).reshape(-1, res.params.m)
    assert valid.any()
    np.testing.assert_array_equal(
        values[valid], np.broadcast_to(res.params.a_grid.astype(np.float32), values[valid].shape)
    )


def test_one_hypothesis_writes_its_alpha(log_path: Path) -> None:
    config = load_config(None, {"filter.form": "paper", "hypotheses.count": 1})
    res = replay(log_path, config, tune=False)
    alpha = parquet.build_table(res)["alpha"].combine_chunks()
    values = np.asarray(alpha.values)[np.array(alpha.is_valid())]
    np.testing.assert_array_equal(values, 1.0)


def test_rows_before_the_first_fix_alone_make_a_table(result: ReplayResult) -> None:
    first = int(result.flight.fix_row[0])
    assert first >= 1
    part = parquet.build_table(result, 0, first)
    assert part.num_rows == first
    assert part["alpha"].null_count == first and part["alpha_a"].null_count == first
    assert part.equals(parquet.build_table(result).slice(0, first))


def test_segments_are_written_per_row(result: ReplayResult) -> None:
    seg = np.zeros(result.flight.n_rows, dtype=np.int32)
    seg[300:] = 1
    flight = dataclasses.replace(result.flight, row_segment=seg)
    table = parquet.build_table(dataclasses.replace(result, flight=flight))
    assert table["segment"].type == pa.int32()
    np.testing.assert_array_equal(table["segment"].to_numpy(), seg)
    np.testing.assert_array_equal(parquet.build_table(result)["segment"].to_numpy(), 0)


def test_a_log_without_pressure_writes_a_null_pressure_column(tmp_path: Path) -> None:
    t = np.arange(200)
    lines = ["timestamp_ns,baro_alt_m,gps_alt_m"]
    for i in t:
        gps = f"{100.0 + 0.01 * i:.3f}" if i % 5 == 0 else ""
        lines.append(f"{1_700_000_000_000_000_000 + i * 100_000_000},{100.0 + 0.01 * i},{gps}")
    path = tmp_path / "alt.csv"
    path.write_text("\n".join(lines) + "\n")
    res = replay(path, load_config(None), tune=False)
    assert res.flight.baro_pressure_pa is None
    table = parquet.build_table(res)
    assert table["baro_pressure_pa"].null_count == 200


def test_the_file_is_zstd_without_dictionary_with_byte_stream_split_and_statistics(
    result: ReplayResult, tmp_path: Path
) -> None:
    out = tmp_path / "out.parquet"
    parquet.write_parquet(result, out)
    md = pq.ParquetFile(out).metadata
    assert md.num_row_groups == 1 and md.num_rows == result.flight.n_rows
    rg = md.row_group(0)
    by_name = {rg.column(i).path_in_schema: rg.column(i) for i in range(rg.num_columns)}
    h = by_name["h_zsb_m"]
    assert h.compression == "ZSTD"
    assert "BYTE_STREAM_SPLIT" in h.encodings
    assert not any("DICTIONARY" in e for e in h.encodings)
    assert h.is_stats_set and h.statistics.has_min_max
    t = by_name["timestamp"]
    assert "BYTE_STREAM_SPLIT" not in t.encodings  # integers: not split
    table, meta = parquet.read_output(out)
    assert table.equals(parquet.build_table(result))
    assert meta == json.loads(parquet.build_table(result).schema.metadata[parquet.METADATA_KEY])


def test_row_groups_each_carry_rows_in_order(
    result: ReplayResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(parquet, "ROW_GROUP_ROWS", 256)
    out = tmp_path / "groups.parquet"
    parquet.write_parquet(result, out)
    md = pq.ParquetFile(out).metadata
    assert [md.row_group(i).num_rows for i in range(md.num_row_groups)] == [256, 256, 88]
    assert pq.read_table(out).equals(parquet.build_table(result))


def test_the_output_never_replaces_its_input(result: ReplayResult) -> None:
    source = Path(result.source.path)
    before = source.read_bytes()
    with pytest.raises(OutputError):
        parquet.write_parquet(result, source, force=True)
    assert source.read_bytes() == before


def test_metadata_is_strict_json_with_numpy_scalars_as_numbers(
    result: ReplayResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(
        type(result), "metadata", lambda self: {"x": np.float32(1.5), "n": np.int64(3)}
    )
    meta = json.loads(parquet.build_table(result).schema.metadata[parquet.METADATA_KEY])
    assert meta == {"x": 1.5, "n": 3}
    monkeypatch.setattr(type(result), "metadata", lambda self: {"x": float("nan")})
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        parquet.build_table(result)
    monkeypatch.setattr(type(result), "metadata", lambda self: {"x": object()})
    with pytest.raises(TypeError, match=r"^not JSON serialisable: object$"):
        parquet.build_table(result)


def test_reading_some_columns_keeps_only_those_the_file_has(
    result: ReplayResult, tmp_path: Path
) -> None:
    out = tmp_path / "some.parquet"
    parquet.write_parquet(result, out)
    table, meta = parquet.read_output(out, columns=["h_zsb_m", "no_such_column", "t_s"])
    assert table.column_names == ["t_s", "h_zsb_m"] or table.column_names == ["h_zsb_m", "t_s"]
    assert (
        meta["source"] == json.loads(pq.read_schema(out).metadata[parquet.METADATA_KEY])["source"]
    )
    whole, _ = parquet.read_output(out, columns=None)
    assert whole.num_columns > 20
    none, _ = parquet.read_output(out, columns=[])
    assert none.num_columns == 0


def test_open_output_reads_the_metadata_and_refuses_other_files(
    result: ReplayResult, tmp_path: Path
) -> None:
    from zsb_replay.errors import LogError

    out = tmp_path / "open.parquet"
    parquet.write_parquet(result, out)
    pf, meta = parquet.open_output(out)
    assert pf.metadata.num_rows == result.flight.n_rows
    assert meta == parquet.read_output(out)[1]
    with pytest.raises(LogError, match=r"no such file; give a Parquet file written by zsb-replay$"):
        parquet.open_output(tmp_path / "missing.parquet")
    text = tmp_path / "text.parquet"
    text.write_text("not parquet")
    with pytest.raises(LogError, match=r"not a readable Parquet file \("):
        parquet.open_output(text)
    plain = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"x": [1.0]}), plain)
    with pytest.raises(LogError, match="not a zsb-replay output \\(no 'zsb_replay' metadata\\)"):
        parquet.open_output(plain)
