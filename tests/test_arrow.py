"""zsb_replay._arrow: Arrow <-> numpy through buffers, checked against pyarrow's own paths."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from zsb_replay._arrow import (
    f64_array,
    from_numpy,
    null_scalar,
    string_array,
    string_scalar,
    to_numpy_bool,
    to_numpy_f64,
    to_numpy_i64,
    valid_mask,
    validity_bitmap,
)


def _with_nulls(values: list[object], rng: np.random.Generator) -> list[object]:
    return [None if rng.random() < 0.3 else v for v in values]


# Slices whose offsets are not multiples of 8 exercise the bitmap shifts.
SLICES = [(0, None), (3, None), (5, 17), (11, 1), (40, 0)]


@pytest.mark.parametrize(("start", "length"), SLICES)
def test_to_numpy_f64_matches_pyarrow_on_slices(start: int, length: int | None) -> None:
    rng = np.random.default_rng(1)
    items = _with_nulls([float(x) for x in rng.normal(size=40)], rng)
    items[7] = float("nan")  # a present NaN stays present
    arr = pa.array(items, type=pa.float64()).slice(start, length)
    values, valid = to_numpy_f64(arr)
    assert valid.tolist() == [x is not None for x in arr.to_pylist()]
    expected = np.asarray(arr.to_numpy(zero_copy_only=False), dtype=np.float64)
    assert np.array_equal(values, expected, equal_nan=True)
    assert values.dtype == np.float64
    assert valid.dtype == np.bool_


@pytest.mark.parametrize(("start", "length"), SLICES)
def test_to_numpy_i64_and_bool_match_pyarrow_on_slices(start: int, length: int | None) -> None:
    rng = np.random.default_rng(2)
    ints = pa.array(
        _with_nulls([int(x) for x in rng.integers(-(10**18), 10**18, 40)], rng), type=pa.int64()
    ).slice(start, length)
    values, valid = to_numpy_i64(ints)
    assert values.tolist() == [0 if x is None else x for x in ints.to_pylist()]
    assert valid.tolist() == [x is not None for x in ints.to_pylist()]
    flags = pa.array(_with_nulls([bool(x) for x in rng.integers(0, 2, 40)], rng)).slice(
        start, length
    )
    bits, known = to_numpy_bool(flags)
    assert bits.tolist() == [bool(x) for x in flags.to_pylist()]  # null -> False
    assert known.tolist() == [x is not None for x in flags.to_pylist()]
    assert np.array_equal(valid_mask(flags), known)


def test_narrow_integers_timestamps_and_chunked_arrays() -> None:
    small = pa.array([1, None, -3], type=pa.int32())
    assert to_numpy_i64(small)[0].tolist() == [1, 0, -3]
    stamps = pa.array([5, None, 7], type=pa.timestamp("ns", tz="UTC"))
    assert to_numpy_i64(stamps)[0].tolist() == [5, 0, 7]
    chunked = pa.chunked_array([pa.array([1.5, None]), pa.array([2.5])])
    values, valid = to_numpy_f64(chunked)
    assert np.array_equal(values, [1.5, np.nan, 2.5], equal_nan=True)
    assert valid.tolist() == [True, False, True]
    assert to_numpy_f64(pa.array([1, None], type=pa.int16()))[1].tolist() == [True, False]
    all_null = pa.nulls(4, type=pa.int64())
    assert to_numpy_i64(all_null)[0].tolist() == [0, 0, 0, 0]
    assert not valid_mask(all_null).any()
    assert to_numpy_f64(pa.array([], type=pa.float64()))[0].shape == (0,)
    with pytest.raises(TypeError, match="not an integer"):
        to_numpy_i64(pa.array([1.0]))
    with pytest.raises(TypeError, match="not a boolean"):
        to_numpy_bool(pa.array([1]))


def test_from_numpy_builds_the_arrays_pyarrow_would() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=21)
    x[[2, 9, 20]] = np.nan
    arr = f64_array(x, nullable=True)
    assert arr.equals(pa.array(x, type=pa.float64(), from_pandas=True))
    assert arr.null_count == 3
    assert f64_array(x, nullable=False).null_count == 0
    mask = rng.random(21) < 0.5
    flags = from_numpy(mask, pa.bool_(), valid=~mask | (np.arange(21) % 3 == 0))
    assert flags.to_pylist() == [
        (bool(m) if (not m or i % 3 == 0) else None) for i, m in enumerate(mask)
    ]
    t = np.array([1, 2, 3], dtype=np.int64)
    assert from_numpy(t, pa.timestamp("ns")).cast(pa.int64()).to_pylist() == [1, 2, 3]
    assert validity_bitmap(np.ones(5, dtype=bool)) is None
    with pytest.raises(ValueError, match="cannot back"):
        from_numpy(np.zeros(3, dtype=np.float32), pa.float64())
    with pytest.raises(ValueError, match="validity mask"):
        from_numpy(t, pa.int64(), valid=np.ones(2, dtype=bool))


def test_strings_and_scalars() -> None:
    arr = string_array(["a", None, "", "héllo"])
    assert arr.to_pylist() == ["a", None, "", "héllo"]
    assert arr.null_count == 1
    assert string_scalar(" ").as_py() == " "
    assert string_scalar(None).is_valid is False
    assert null_scalar(pa.string()).type == pa.string()
    assert not null_scalar(pa.float64()).is_valid


def test_helpers_import_no_pandas() -> None:
    code = (
        "import sys, numpy as np, pyarrow as pa, pyarrow.compute as pc\n"
        "from zsb_replay import _arrow as A\n"
        "a = A.f64_array(np.array([1.0, np.nan, 3.0]), nullable=True)\n"
        "v, ok = A.to_numpy_f64(pc.fill_null(a, A.f64_array(np.zeros(1), nullable=False)[0]))\n"
        "s = pc.if_else(pc.equal(A.string_array(['x', '']), A.string_scalar('')),\n"
        "               A.null_scalar(pa.string()), A.string_array(['x', '']))\n"
        "b, known = A.to_numpy_bool(pc.is_in(s, value_set=A.string_array(['x'])))\n"
        "i, _ = A.to_numpy_i64(A.from_numpy(np.arange(3), pa.int64()))\n"
        "print(v.tolist(), b.tolist(), i.tolist(), 'pandas' in sys.modules)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[1.0, 0.0, 3.0] [True, False] [0, 1, 2] False"
