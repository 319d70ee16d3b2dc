"""The Parquet output written one row group at a time holds the same table as one write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import make_streams

from zsb_replay.config import load_config
from zsb_replay.output import parquet
from zsb_replay.pipeline import ReplayResult, replay
from zsb_replay.writers import write_flight


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> ReplayResult:
    path = tmp_path_factory.mktemp("rg") / "flight.mcap"
    write_flight(path, make_streams(900, 180, seed=9), "mcap")
    # A tight gate so that some fixes are gated: their alpha rows are null.
    return replay(path, load_config(None, {"measurement.nis_gate": 1.0}), smooth=True)


def test_row_groups_hold_the_same_table(
    result: ReplayResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = parquet.build_table(result)
    assert whole.num_rows == 900
    assert result.zsb.gated is not None and result.zsb.gated.any()
    one = tmp_path / "one.parquet"
    parquet.write_parquet(result, one)
    assert pq.ParquetFile(one).num_row_groups == 1
    monkeypatch.setattr(parquet, "ROW_GROUP_ROWS", 128)
    many = tmp_path / "many.parquet"
    parquet.write_parquet(result, many)
    assert pq.ParquetFile(many).num_row_groups == 8  # ceil(900 / 128)
    a, b = pq.read_table(one), pq.read_table(many)
    assert a.equals(whole) and b.equals(whole)
    assert a.schema.equals(b.schema, check_metadata=True)
    # Row slices of build_table are slices of the whole table.
    part = parquet.build_table(result, 300, 557)
    assert part.equals(whole.slice(300, 257))


def test_alpha_nulls_for_rows_without_fix_and_gated_fixes(result: ReplayResult) -> None:
    table = parquet.build_table(result)
    alpha = table["alpha"].combine_chunks()
    row_fix = result.row_fix
    assert result.zsb.gated is not None
    gated = np.zeros(row_fix.shape[0], dtype=bool)
    has = row_fix >= 0
    gated[has] = result.zsb.gated[row_fix[has]]
    valid = np.array(alpha.is_valid())
    np.testing.assert_array_equal(valid, has & ~gated)
    values = np.asarray(alpha.values).reshape(-1, result.params.m)
    np.testing.assert_allclose(
        values[valid], result.zsb.alpha[row_fix[valid]].astype(np.float32), rtol=0, atol=0
    )
    assert np.all(values[~valid] == 0.0)


def test_read_output_gives_back_the_table_and_metadata(
    result: ReplayResult, tmp_path: Path
) -> None:
    out = tmp_path / "out.parquet"
    parquet.write_parquet(result, out)
    from zsb_replay.errors import OutputError

    size = out.stat().st_size
    with pytest.raises(OutputError, match="output exists; pass --force"):
        parquet.write_parquet(result, out)  # an existing output is kept by default
    assert out.stat().st_size == size
    parquet.write_parquet(result, out, force=True)
    table, meta = parquet.read_output(out)
    assert table.equals(parquet.build_table(result))
    assert meta == result.metadata()
    # Written with the metadata of the whole flight in every row group's schema.
    assert (
        pq.ParquetFile(out).schema_arrow.metadata[parquet.METADATA_KEY]
        == table.schema.metadata[parquet.METADATA_KEY]
    )


def test_read_output_refuses_what_zsb_replay_did_not_write(
    result: ReplayResult, tmp_path: Path
) -> None:
    from zsb_replay.errors import LogError

    def refused(path: Path, message: str) -> None:
        with pytest.raises(LogError, match=message) as info:
            parquet.read_output(path)
        assert info.value.path == path
        assert str(info.value).startswith(f"{path}: ")

    refused(tmp_path / "none.parquet", r"no such file; give a Parquet file written by zsb-replay$")
    text = tmp_path / "text.parquet"
    text.write_text("t,alt\n1,2\n")
    refused(text, r"^.*: not a readable Parquet file \(.+\)$")
    table = parquet.build_table(result)
    plain = tmp_path / "plain.parquet"
    pq.write_table(table.replace_schema_metadata({}), plain)
    refused(
        plain,
        r"not a zsb-replay output \(no 'zsb_replay' metadata\); make one with "
        r"zsb-replay LOG -o OUT\.parquet$",
    )
    bad_json = tmp_path / "bad.parquet"
    pq.write_table(table.replace_schema_metadata({parquet.METADATA_KEY: b"{not json"}), bad_json)
    refused(bad_json, r"the 'zsb_replay' metadata is not valid JSON$")
    cut = tmp_path / "cut.parquet"
    pq.write_table(table.drop_columns(["h_zsb_m", "nis", "segment"]), cut)
    refused(cut, r"not a complete zsb-replay output: missing column\(s\) h_zsb_m, nis$")
    # Outputs older than the segment column are one segment: still read.
    old = tmp_path / "old.parquet"
    pq.write_table(table.drop_columns(["segment"]), old)
    assert "segment" not in parquet.read_output(old)[0].column_names
