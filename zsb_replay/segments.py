"""Joining per-segment estimator outputs into one flight's outputs.

A log split by logger gaps (:mod:`zsb_replay.align`) is estimated one segment at a time;
the outputs are dataclasses of arrays (per fix or per row) whose fields the estimators
own and extend. :func:`concat_parts` joins any such dataclass without naming its fields:
every array whose first axis has the part's length is concatenated, ``*fix_index`` int
arrays are shifted to the whole flight's fix numbering (``-1`` stays ``-1``), nested
dataclasses are joined the same way, tuples and lists of warnings are merged (each line
once) and anything else is taken from the first part. :func:`blank_like` makes the part
of a segment that has no fix (NaN floats, ``-1`` ints, ``False`` bools). :func:`take_fixes`
goes the other way: a few consecutive fixes of an output, as views.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = ["blank_like", "concat_parts", "take_fixes"]

T = TypeVar("T")


def _is_dataclass_instance(obj: object) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def concat_parts(parts: Sequence[T], lengths: Sequence[int], fix_offsets: Sequence[int]) -> T:
    """Join the outputs of consecutive segments into one.

    Args:
        parts: One dataclass instance per segment, all of the same type.
        lengths: The length of each part along its first axis (fixes or rows).
        fix_offsets: Index of each part's first fix in the whole flight (added to the
            ``*fix_index`` arrays).

    Returns:
        One instance of the same type over all the parts.
    """
    if len(parts) == 1 and fix_offsets[0] == 0:
        return parts[0]
    first = parts[0]
    values: dict[str, Any] = {}
    for f in dataclasses.fields(first):  # type: ignore[arg-type]
        if not f.init:
            continue
        items = [getattr(p, f.name) for p in parts]
        values[f.name] = _join(f.name, items, lengths, fix_offsets)
    joined: T = type(first)(**values)
    return joined


def _join(name: str, items: list[Any], lengths: Sequence[int], offsets: Sequence[int]) -> Any:
    arrays = [x for x in items if isinstance(x, np.ndarray)]
    if arrays and len(arrays) < len(items):  # optional array (None in some parts)
        template = arrays[0]
        items = [
            x
            if isinstance(x, np.ndarray)
            else _blank_array(template, n, template.shape[0] if template.ndim else 0)
            for x, n in zip(items, lengths, strict=True)
        ]
        arrays = items
    if arrays:
        if not all(a.ndim and a.shape[0] == n for a, n in zip(arrays, lengths, strict=True)):
            return items[0]  # not per fix/row (a grid, say): the same in every part
        if name.endswith("fix_index") and np.issubdtype(arrays[0].dtype, np.integer):
            arrays = [np.where(a >= 0, a + off, a) for a, off in zip(arrays, offsets, strict=True)]
        return np.concatenate(arrays, axis=0)
    if all(_is_dataclass_instance(x) for x in items):
        return concat_parts(items, lengths, offsets)
    if all(isinstance(x, tuple | list) for x in items) and all(
        isinstance(v, str) for x in items for v in x
    ):
        merged = list(dict.fromkeys(v for x in items for v in x))
        return tuple(merged) if isinstance(items[0], tuple) else merged
    return items[0]


def _blank_array(template: np.ndarray[Any, Any], n: int, n_template: int) -> np.ndarray[Any, Any]:
    shape = (n, *template.shape[1:]) if template.ndim and template.shape[0] == n_template else None
    if shape is None:
        return template
    if np.issubdtype(template.dtype, np.floating):
        return np.full(shape, np.nan, dtype=template.dtype)
    if np.issubdtype(template.dtype, np.integer):
        return np.full(shape, -1, dtype=template.dtype)
    return np.zeros(shape, dtype=template.dtype)


def blank_like(template: T, n_template: int, n: int) -> T:
    """A part of ``n`` entries shaped like ``template`` (of ``n_template``), all blank.

    Arrays along the first axis become NaN (floats), -1 (ints) or False (bools); nested
    dataclasses likewise; everything else is kept.
    """
    values: dict[str, Any] = {}
    for f in dataclasses.fields(template):  # type: ignore[arg-type]
        if not f.init:
            continue
        value = getattr(template, f.name)
        if isinstance(value, np.ndarray):
            value = _blank_array(value, n, n_template)
        elif _is_dataclass_instance(value):
            value = blank_like(value, n_template, n)
        elif isinstance(value, tuple | list) and all(isinstance(v, str) for v in value):
            value = type(value)()
        values[f.name] = value
    blank: T = type(template)(**values)
    return blank


def take_fixes(out: T, n: int, fixes: slice) -> T:
    """The fixes ``fixes`` of an output of ``n`` fixes: the same type, its arrays as views.

    Every array whose first axis has length ``n`` is sliced along it (no copy), nested
    dataclasses likewise; everything else (warnings, grids) is kept as it is.
    """
    values: dict[str, Any] = {}
    for f in dataclasses.fields(out):  # type: ignore[arg-type]
        if not f.init:
            continue
        value = getattr(out, f.name)
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == n:
            value = value[fixes]
        elif _is_dataclass_instance(value):
            value = take_fixes(value, n, fixes)
        values[f.name] = value
    part: T = type(out)(**values)
    return part
