"""Arrow <-> numpy through the arrays' buffers, without importing pandas.

pyarrow imports pandas (about 0.15 s) the first time it converts between Python or numpy
values and Arrow: ``pa.array(...)`` of a list or a numpy array, ``pa.scalar(...)``, a
``pyarrow.compute`` function called with a Python value (``pc.fill_null(arr, 0)``,
``pc.equal(arr, "")``) and ``Array.to_numpy()``. The helpers here build Arrow arrays and
scalars over numpy buffers (``pa.Array.from_buffers``, ``pa.py_buffer``) and read Arrow
arrays back as numpy views of their buffers (validity bitmaps unpacked with
``np.unpackbits``), so that readers and the Parquet output stay pandas-free.

Only the layouts the project uses are handled: fixed-width numeric, timestamp and boolean
arrays, and UTF-8 string arrays built from Python strings. pyarrow is imported inside the
functions (project rule: the command line starts without it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "f64_array",
    "from_numpy",
    "null_scalar",
    "string_array",
    "string_scalar",
    "to_numpy_bool",
    "to_numpy_f64",
    "to_numpy_i64",
    "valid_mask",
    "validity_bitmap",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B1 = NDArray[np.bool_]


# ------------------------------------------------------------------ numpy -> Arrow


def validity_bitmap(valid: NDArray[np.bool_]) -> pa.Buffer | None:
    """An Arrow validity bitmap (LSB first) for a boolean mask, or None when all valid.

    Args:
        valid: True where the value is present.
    """
    import pyarrow as pa

    if valid.all():
        return None
    return pa.py_buffer(np.packbits(valid, bitorder="little"))


def from_numpy(
    values: NDArray[Any], arrow_type: pa.DataType, valid: NDArray[np.bool_] | None = None
) -> pa.Array:
    """An Arrow array of a fixed-width type (or boolean) over a numpy array's buffer.

    No copy for contiguous numeric input of the matching width (the array keeps the numpy
    buffer alive); a boolean array is bit-packed.

    Args:
        values: One value per element; its dtype must have the byte width of
            ``arrow_type`` (int64 for ``timestamp("ns")``, float32 for ``float32()``).
        arrow_type: The Arrow type (``pa.float64()``, ``pa.int64()``,
            ``pa.timestamp("ns", tz="UTC")``, ``pa.bool_()``, ...).
        valid: True where the value is present; None for all present.

    Raises:
        ValueError: The dtype's width does not match the Arrow type.
    """
    import pyarrow as pa

    flat = np.ascontiguousarray(values).reshape(-1)
    n = int(flat.shape[0])
    if pa.types.is_boolean(arrow_type):
        data = pa.py_buffer(np.packbits(flat.astype(np.bool_, copy=False), bitorder="little"))
    else:
        if flat.dtype.itemsize * 8 != arrow_type.bit_width:
            raise ValueError(f"a {flat.dtype} array cannot back an Arrow {arrow_type} array")
        data = pa.py_buffer(flat)
    if valid is None:
        return pa.Array.from_buffers(arrow_type, n, [None, data], 0)
    mask = np.ascontiguousarray(valid, dtype=np.bool_).reshape(-1)
    if mask.shape[0] != n:
        raise ValueError(f"validity mask of {mask.shape[0]} for {n} values")
    null_count = n - int(np.count_nonzero(mask))
    return pa.Array.from_buffers(arrow_type, n, [validity_bitmap(mask), data], null_count)


def f64_array(values: ArrayLike, *, nullable: bool) -> pa.Array:
    """A float64 Arrow array over the values' own buffer (NaN = null when nullable).

    Args:
        values: The values (converted to contiguous float64; no copy if they already are).
        nullable: Make NaN values null.
    """
    import pyarrow as pa

    x = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    return from_numpy(x, pa.float64(), ~np.isnan(x) if nullable else None)


def string_array(items: Sequence[str | None]) -> pa.Array:
    """A UTF-8 string Arrow array of Python strings (None = null), built from buffers.

    Meant for small arrays (value sets for ``pc.is_in``, scalars); it loops in Python.
    """
    import pyarrow as pa

    encoded = [b"" if s is None else s.encode("utf-8") for s in items]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    offsets[1:] = np.cumsum([len(e) for e in encoded], dtype=np.int64)
    valid = np.array([s is not None for s in items], dtype=np.bool_)
    null_count = len(items) - int(np.count_nonzero(valid))
    return pa.Array.from_buffers(
        pa.string(),
        len(encoded),
        [validity_bitmap(valid), pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
        null_count,
    )


def string_scalar(text: str | None) -> pa.Scalar:
    """A string Arrow scalar (None for the null string), without ``pa.scalar``."""
    return string_array([text])[0]


def null_scalar(arrow_type: pa.DataType) -> pa.Scalar:
    """The null scalar of a type, without ``pa.scalar``."""
    import pyarrow as pa

    return pa.nulls(1, type=arrow_type)[0]


# ------------------------------------------------------------------ Arrow -> numpy


def _single(arr: Any) -> Any:
    """A ChunkedArray's chunks as one Array (an Array as is)."""
    import pyarrow as pa

    if isinstance(arr, pa.ChunkedArray):
        return arr.chunk(0) if arr.num_chunks == 1 else arr.combine_chunks()
    return arr


def _bits(buf: pa.Buffer, offset: int, n: int) -> B1:
    """Bits ``offset .. offset + n`` of an LSB-first bitmap as a bool array."""
    first = offset // 8
    shift = offset - 8 * first
    nbytes = (shift + n + 7) // 8
    raw = np.frombuffer(buf, dtype=np.uint8, count=nbytes, offset=first)
    bits = np.unpackbits(raw, count=shift + n, bitorder="little")[shift:]
    out: B1 = bits.view(np.bool_)
    return out


def valid_mask(arr: Any) -> B1:
    """True where an Arrow array (or ChunkedArray) has a value, False where it is null."""
    arr = _single(arr)
    n = len(arr)
    if arr.null_count == 0:
        return np.ones(n, dtype=np.bool_)
    if arr.null_count == n:
        return np.zeros(n, dtype=np.bool_)
    bitmap = arr.buffers()[0]
    if bitmap is None:  # pragma: no cover - a null count without a bitmap (null type)
        return np.zeros(n, dtype=np.bool_)
    return _bits(bitmap, arr.offset, n)


def _fixed(arr: Any, dtype: type[np.generic]) -> NDArray[Any]:
    """The data buffer of a fixed-width array as a numpy view (read-only)."""
    n = len(arr)
    item = np.dtype(dtype).itemsize
    data = arr.buffers()[1]
    if n == 0 or data is None:
        return np.zeros(n, dtype=dtype)
    return np.frombuffer(data, dtype=dtype, count=n, offset=arr.offset * item)


def to_numpy_f64(arr: Any) -> tuple[F64, B1]:
    """A numeric Arrow array as float64 values (NaN where null) and its validity.

    Args:
        arr: An Array or ChunkedArray of a numeric type (cast to float64 when it is not).

    Returns:
        The values (a read-only view of the Arrow buffer when nothing is null) and the
        mask of present values. A present NaN stays NaN with its mask True.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = _single(arr)
    if not pa.types.is_float64(arr.type):
        arr = pc.cast(arr, pa.float64())
    valid = valid_mask(arr)
    if arr.null_count == len(arr):
        return np.full(len(arr), np.nan), valid
    values: F64 = _fixed(arr, np.float64)
    if arr.null_count:
        values = np.where(valid, values, np.nan)
    return values, valid


def to_numpy_i64(arr: Any) -> tuple[I64, B1]:
    """An integer or timestamp Arrow array as int64 values (0 where null) and its validity.

    Args:
        arr: An Array or ChunkedArray of an integer type (cast to int64 when narrower) or a
            64-bit temporal type (timestamp, duration: the raw int64 counts).

    Returns:
        The values (a read-only view of the Arrow buffer when nothing is null) and the
        mask of present values.

    Raises:
        TypeError: Not an integer or 64-bit temporal array.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = _single(arr)
    t = arr.type
    if pa.types.is_integer(t) and not pa.types.is_int64(t):
        arr = pc.cast(arr, pa.int64())
    elif not (
        pa.types.is_int64(t)
        or pa.types.is_timestamp(t)
        or pa.types.is_duration(t)
        or pa.types.is_date64(t)
    ):
        raise TypeError(f"not an integer or 64-bit temporal Arrow array: {t}")
    valid = valid_mask(arr)
    if arr.null_count == len(arr):
        return np.zeros(len(arr), dtype=np.int64), valid
    values: I64 = _fixed(arr, np.int64)
    if arr.null_count:
        values = np.where(valid, values, 0)
    return values, valid


def to_numpy_bool(arr: Any) -> tuple[B1, B1]:
    """A boolean Arrow array as bool values (False where null) and its validity.

    Args:
        arr: An Array or ChunkedArray of type bool.

    Raises:
        TypeError: Not a boolean array.
    """
    import pyarrow as pa

    arr = _single(arr)
    if not pa.types.is_boolean(arr.type):
        raise TypeError(f"not a boolean Arrow array: {arr.type}")
    n = len(arr)
    valid = valid_mask(arr)
    if arr.null_count == n:  # also the empty array
        return np.zeros(n, dtype=np.bool_), valid
    values = _bits(arr.buffers()[1], arr.offset, n)
    if arr.null_count:
        values = values & valid
    return values, valid
