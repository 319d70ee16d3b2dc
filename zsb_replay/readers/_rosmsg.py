"""Shared ROS message logic: type names, roles, typestores and column-wise decoding.

Readers of ROS containers (MCAP, ROS 1 bags, ROS 2 bags) collect the raw payload bytes of
the channels they need into a :class:`RawMessages` (one concatenated byte buffer plus
start/length/log-time columns) and decode the fields they need column-wise with
:func:`decode_fields`:

* The message type is flattened (from the log's own definitions, through a rosbags
  typestore) into a list of fixed-size primitives and strings (:func:`flatten`).
* Payloads are grouped by length and, for CDR, by endianness; at each string (the header's
  ``frame_id``) a group is split by the string's length, so every group has one layout.
  Field values are gathered from all messages of a group at once with numpy.
* Payloads a layout does not account for (wrong total size, unknown CDR encapsulation,
  fields behind a sequence) go through rosbags' full deserialiser; messages it cannot
  decode either are counted as decode errors and dropped.

The same layout engine builds the payloads the ROS writers emit (:func:`encode_rows`);
tests check both directions against rosbags' own serialiser and deserialiser.

Encodings are ``"cdr"`` (ROS 2; 4-byte encapsulation header, alignment relative to its end,
little or big endian) and ``"ros1"`` (packed little endian).
"""

from __future__ import annotations

import dataclasses
import logging
import weakref
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..schema import ChannelInfo
from ..writers.streams import TRUTH_TOPIC
from .base import normalise_msgtype

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "FLUID_PRESSURE",
    "NAV_SAT_FIX",
    "POINT_STAMPED",
    "STAMP_FIELDS",
    "SUPPORTED_ENCODINGS",
    "Decoded",
    "FieldIssue",
    "Prim",
    "RawMessages",
    "Str",
    "TypeDefinition",
    "build_typestore",
    "channel_role",
    "check_field",
    "decode_fields",
    "default_typestore",
    "encode_rows",
    "field_listing",
    "flatten",
    "has_header",
    "mcap_definitions",
    "ros1_name",
    "ros2_name",
]

logger = logging.getLogger(__name__)

Encoding = Literal["cdr", "ros1"]

#: Message encodings the ROS readers decode.
SUPPORTED_ENCODINGS: frozenset[str] = frozenset({"cdr", "ros1"})

FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"

#: Dotted paths of the header stamp (seconds, nanoseconds) in ROS 1 and ROS 2 types.
STAMP_FIELDS = ("header.stamp.sec", "header.stamp.nanosec")

_U8 = NDArray[np.uint8]
_I64 = NDArray[np.int64]

# ROS primitive -> (numpy kind without byte order, size in bytes).
_PRIMS: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "int8": ("i1", 1),
    "uint8": ("u1", 1),
    "int16": ("i2", 2),
    "uint16": ("u2", 2),
    "int32": ("i4", 4),
    "uint32": ("u4", 4),
    "int64": ("i8", 8),
    "uint64": ("u8", 8),
    "float32": ("f4", 4),
    "float64": ("f8", 8),
}

# rosbags Nodetype values (rosbags.typesys.base.Nodetype), kept as ints so that this module
# does not import rosbags at import time.
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4


def ros2_name(msgtype: str) -> str:
    """``sensor_msgs/FluidPressure`` -> ``sensor_msgs/msg/FluidPressure`` (typestore key)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype.strip()


def ros1_name(msgtype: str) -> str:
    """``sensor_msgs/msg/FluidPressure`` -> ``sensor_msgs/FluidPressure`` (ROS 1 spelling)."""
    return normalise_msgtype(msgtype)


def channel_role(topic: str, msgtype: str, encoding: str) -> str | None:
    """What a channel can be used as without options.

    Args:
        topic: Topic name.
        msgtype: Message type, either spelling.
        encoding: Message encoding (``cdr``, ``ros1``; others are not decoded).

    Returns:
        ``"baro"`` for FluidPressure, ``"gps"`` for NavSatFix, ``"truth"`` for PointStamped
        on :data:`~zsb_replay.writers.streams.TRUTH_TOPIC`, else None.
    """
    if encoding not in SUPPORTED_ENCODINGS:
        return None
    name = ros2_name(msgtype)
    if name == FLUID_PRESSURE:
        return "baro"
    if name == NAV_SAT_FIX:
        return "gps"
    if name == POINT_STAMPED and topic == TRUTH_TOPIC:
        return "truth"
    return None


# --------------------------------------------------------------------------- typestores


@dataclass(frozen=True)
class TypeDefinition:
    """A message definition as stored in a log.

    Attributes:
        msgtype: Type name (either spelling).
        fmt: ``"msg"`` (ros1msg / ros2msg text) or ``"idl"`` (ros2idl).
        text: The definition text (with dependent definitions appended, as logs store it).
    """

    msgtype: str
    fmt: Literal["msg", "idl"]
    text: str


def default_typestore(encoding: str) -> Typestore:
    """The types bundled with rosbags: ROS 2 Humble for CDR, ROS 1 Noetic for ROS 1."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)


def _parse_definition(defn: TypeDefinition) -> dict[str, Any]:
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if defn.fmt == "msg":
        return dict(get_types_from_msg(defn.text, ros2_name(defn.msgtype)))
    sep = "=" * 80 + "\n"
    types: dict[str, Any] = {}
    if defn.text.startswith(f"{sep}IDL: "):
        for part in defn.text.split(sep)[1:]:
            _hdr, idl = part.split("\n", 1)
            types.update(get_types_from_idl(idl))
    else:
        types.update(get_types_from_idl(defn.text))
    return types


def _dependencies(fielddefs: Mapping[str, Any], name: str, out: dict[str, Any]) -> None:
    if name in out or name not in fielddefs:
        return
    out[name] = fielddefs[name]
    for _fname, desc in fielddefs[name][1]:
        node, spec = desc
        if node == _NAME:
            _dependencies(fielddefs, spec, out)
        elif node in (_ARRAY, _SEQUENCE) and spec[0][0] == _NAME:
            _dependencies(fielddefs, spec[0][1], out)


def build_typestore(
    definitions: Iterable[TypeDefinition],
    encoding: str,
    needed: Iterable[str] = (),
    warnings: list[str] | None = None,
) -> Typestore:
    """A typestore from a log's own definitions, completed from rosbags' bundled types.

    Args:
        definitions: The definitions the log carries (any may be broken; those are skipped
            with a warning).
        encoding: ``cdr`` or ``ros1`` (chooses the bundled store for missing types).
        needed: Type names that must be present; missing ones come from the bundled store.
        warnings: List that problems are appended to.

    Returns:
        A rosbags typestore keyed by ``pkg/msg/Type`` names.
    """
    from rosbags.typesys import Stores, TypesysError, get_typestore

    store = get_typestore(Stores.EMPTY)
    for defn in definitions:
        try:
            types = _parse_definition(defn)
            store.register(types)
        except (TypesysError, ValueError, KeyError, IndexError, AssertionError) as exc:
            if warnings is not None:
                warnings.append(
                    f"message definition of {defn.msgtype} in the log could not be used "
                    f"({exc}); using the bundled definition"
                )
    missing = [ros2_name(n) for n in needed if ros2_name(n) not in store.fielddefs]
    if missing:
        bundled = default_typestore(encoding)
        extra: dict[str, Any] = {}
        for name in missing:
            _dependencies(bundled.fielddefs, name, extra)
        extra = {k: v for k, v in extra.items() if k not in store.fielddefs}
        if extra:
            try:
                store.register(extra)
            except TypesysError as exc:  # pragma: no cover - defensive
                if warnings is not None:
                    warnings.append(f"bundled message definitions could not be added ({exc})")
    return store


# --------------------------------------------------------------------------- layouts


@dataclass(frozen=True)
class Prim:
    """A fixed-size primitive (or fixed array of primitives) in a flattened message.

    Attributes:
        name: Dotted path (``header.stamp.sec``, ``position_covariance``).
        kind: numpy kind without byte order (``f8``, ``i4``, ``?``).
        size: Size of one element (bytes).
        count: Number of elements (1 for a scalar).
    """

    name: str
    kind: str
    size: int
    count: int = 1


@dataclass(frozen=True)
class Str:
    """A string (uint32 length prefix, then bytes; CDR counts and writes a NUL).

    Attributes:
        name: Dotted path.
    """

    name: str


@dataclass(frozen=True)
class _Opaque:
    """Something the fixed layout engine does not follow (sequences, wide strings)."""

    name: str


Item = Prim | Str | _Opaque

# Per typestore (weakly held: ids of dead stores get reused) -> type name -> items.
_FLAT_CACHE: weakref.WeakKeyDictionary[Any, dict[str, tuple[Item, ...]]] = (
    weakref.WeakKeyDictionary()
)


def flatten(store: Typestore, msgtype: str) -> tuple[Item, ...]:
    """The wire items of a message type, in order, up to the first opaque item.

    Args:
        store: Typestore holding the type.
        msgtype: Type name (either spelling).

    Returns:
        Items; the last one is opaque when the type has a sequence or wide string, and
        nothing behind it has a fixed place.

    Raises:
        KeyError: The type is not in the store.
    """
    name = ros2_name(msgtype)
    per_store = _FLAT_CACHE.setdefault(store, {})
    cached = per_store.get(name)
    if cached is not None:
        return cached
    items: list[Item] = []
    _flatten_into(store.fielddefs, name, "", items)
    out = tuple(items)
    per_store[name] = out
    return out


def _flatten_into(
    fielddefs: Mapping[str, Any], typename: str, prefix: str, out: list[Item]
) -> bool:
    """Append the items of ``typename``; False when an opaque item ended the layout."""
    for fname, (node, spec) in fielddefs[typename][1]:
        path = f"{prefix}{fname}"
        if node == _BASE:
            if not _append_base(spec[0], path, 1, out):
                return False
        elif node == _NAME:
            if not _flatten_into(fielddefs, spec, f"{path}.", out):
                return False
        elif node == _ARRAY:
            (sub_node, sub_spec), length = spec
            if sub_node == _BASE:
                if sub_spec[0] == "string":
                    for i in range(length):
                        out.append(Str(f"{path}.{i}"))
                elif not _append_base(sub_spec[0], path, length, out):
                    return False
            else:
                for i in range(length):
                    if not _flatten_into(fielddefs, sub_spec, f"{path}.{i}.", out):
                        return False
        else:
            out.append(_Opaque(path))
            return False
    return True


def _append_base(prim: str, path: str, count: int, out: list[Item]) -> bool:
    if prim == "string":
        out.append(Str(path))
        return True
    if prim not in _PRIMS:
        out.append(_Opaque(path))
        return False
    kind, size = _PRIMS[prim]
    out.append(Prim(path, kind, size, count))
    return True


def _resolve(items: Sequence[Item], dotted: str) -> tuple[Prim, int] | None:
    """Find a numeric leaf: (item, element index) for ``a.b``, ``cov.8`` or ``cov[8]``."""
    path = dotted.replace("[", ".").replace("]", "")
    for item in items:
        if not isinstance(item, Prim):
            continue
        if item.name == path and item.count == 1:
            return item, 0
        if item.count > 1 and path.startswith(item.name + "."):
            rest = path[len(item.name) + 1 :]
            if rest.isdigit() and int(rest) < item.count:
                return item, int(rest)
    return None


def has_header(store: Typestore, msgtype: str) -> bool:
    """Whether the type starts with a std_msgs/Header (has ``header.stamp``)."""
    fielddefs: Mapping[str, Any] = store.fielddefs
    try:
        defs = fielddefs[ros2_name(msgtype)][1]
    except KeyError:
        return False
    for fname, (node, spec) in defs:
        if fname == "header" and node == _NAME:
            sub = {n for n, _ in fielddefs.get(spec, ((), ()))[1]}
            return "stamp" in sub
    return False


@dataclass(frozen=True)
class FieldIssue:
    """Why a dotted field cannot be used as a number.

    Attributes:
        reason: ``"missing"`` or ``"not numeric"``.
        fields: The numeric fields the type has (dotted paths).
    """

    reason: str
    fields: tuple[str, ...]


def field_listing(store: Typestore, msgtype: str) -> list[tuple[str, str]]:
    """Every leaf field of a type as (dotted path, ROS type); fixed arrays as ``name[N]``."""
    out: list[tuple[str, str]] = []
    _list_fields(store.fielddefs, ros2_name(msgtype), "", out, 0)
    return out


def _list_fields(
    fielddefs: Mapping[str, Any], typename: str, prefix: str, out: list[tuple[str, str]], depth: int
) -> None:
    if depth > 16 or typename not in fielddefs:
        return
    for fname, (node, spec) in fielddefs[typename][1]:
        path = f"{prefix}{fname}"
        if node == _BASE:
            out.append((path, spec[0]))
        elif node == _NAME:
            _list_fields(fielddefs, spec, f"{path}.", out, depth + 1)
        elif node == _ARRAY:
            (sub_node, sub_spec), length = spec
            sub = sub_spec[0] if sub_node == _BASE else sub_spec
            out.append((f"{path}[{length}]", f"{sub}[{length}]"))
        else:
            (sub_node, sub_spec), _bound = spec
            sub = sub_spec[0] if sub_node == _BASE else sub_spec
            out.append((f"{path}[]", f"{sub}[]"))


def check_field(store: Typestore, msgtype: str, dotted: str) -> FieldIssue | None:
    """Check that ``dotted`` names one numeric value of the type.

    Returns:
        None when it does, else what is wrong and the numeric fields there are.
    """
    listing = field_listing(store, msgtype)
    numeric = tuple(p for p, t in listing if t.split("[")[0] in _PRIMS)
    path = dotted.replace("[", ".").replace("]", "").strip(".")
    parts = path.split(".")
    names = ros2_name(msgtype)
    fielddefs: Mapping[str, Any] = store.fielddefs
    typename = names
    i = 0
    while i < len(parts):
        defs = dict(fielddefs[typename][1]) if typename in fielddefs else {}
        if parts[i] not in defs:
            return FieldIssue("missing", numeric)
        node, spec = defs[parts[i]]
        last = i == len(parts) - 1
        if node == _BASE:
            ok = last and spec[0] in _PRIMS
            return None if ok else FieldIssue("not numeric" if last else "missing", numeric)
        if node == _NAME:
            if last:
                return FieldIssue("not numeric", numeric)
            typename = spec
            i += 1
            continue
        (sub_node, sub_spec), length = spec
        if last or not parts[i + 1].isdigit():
            return FieldIssue("not numeric", numeric)
        if node == _ARRAY and int(parts[i + 1]) >= length:
            return FieldIssue("missing", numeric)
        if sub_node == _BASE:
            ok = i + 1 == len(parts) - 1 and sub_spec[0] in _PRIMS
            return None if ok else FieldIssue("not numeric", numeric)
        typename = sub_spec
        i += 2
    return FieldIssue("not numeric", numeric)  # pragma: no cover - loop always returns


# --------------------------------------------------------------------------- raw payloads


@dataclass
class RawMessages:
    """Raw payloads of one channel: one byte buffer and per-message columns.

    Attributes:
        data: Byte buffer the payloads live in (may be shared between channels).
        starts: Start of each payload in ``data`` (int64).
        lengths: Length of each payload (bytes, int64).
        log_t_ns: Log (receive) time of each message (int64 ns).
    """

    data: _U8
    starts: _I64
    lengths: _I64
    log_t_ns: _I64

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def payload(self, i: int) -> bytes:
        """The payload of message ``i`` as bytes."""
        s = int(self.starts[i])
        return self.data[s : s + int(self.lengths[i])].tobytes()

    @classmethod
    def from_payloads(
        cls, payloads: Sequence[bytes], log_t_ns: Sequence[int] | NDArray[np.int64]
    ) -> RawMessages:
        """Build from a list of payloads and their log times."""
        lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
        starts = np.zeros(len(payloads), dtype=np.int64)
        if len(payloads) > 1:
            np.cumsum(lengths[:-1], out=starts[1:])
        data = np.frombuffer(b"".join(payloads), dtype=np.uint8)
        return cls(data, starts, lengths, ns_array(log_t_ns))

    @classmethod
    def empty(cls) -> RawMessages:
        """No messages."""
        z = np.zeros(0, dtype=np.int64)
        return cls(np.zeros(0, dtype=np.uint8), z, z.copy(), z.copy())


# --------------------------------------------------------------------------- decoding


@dataclass
class Decoded:
    """Field columns of the decodable messages of a channel.

    Attributes:
        values: Dotted path -> values (float64, int64 or bool), one per kept message.
        log_t_ns: Log times of the kept messages.
        keep: Index (into the channel's messages) of each kept message.
        errors: Number of messages that could not be decoded (dropped).
        fast: Number of messages decoded by the column-wise path.
        first_error: Text of the first decode error, if any.
    """

    values: dict[str, NDArray[Any]]
    log_t_ns: _I64
    keep: _I64
    errors: int = 0
    fast: int = 0
    first_error: str | None = None


@dataclass
class _Path:
    rows: _I64
    pos: int
    item: int
    little: bool
    found: dict[str, int] = field(default_factory=dict)


def _gather(data: _U8, offsets: _I64, size: int) -> _U8:
    """Bytes ``[offsets[i], offsets[i] + size)`` of every row, as an (n, size) array.

    Taken from a read-only view of ``data`` as overlapping ``size``-byte windows, one per
    offset (an (n, size) index array was a third slower for 8-byte fields); an offset whose
    window runs past the end raises IndexError, as indexing the bytes did.
    """
    n_windows = data.shape[0] - size + 1
    if size < 1 or n_windows < 1:
        idx = offsets[:, None] + np.arange(size, dtype=np.int64)
        short: _U8 = data[idx]
        return short
    step = data.strides[0]
    windows = np.lib.stride_tricks.as_strided(
        data, shape=(n_windows, size), strides=(step, step), writeable=False
    )
    out: _U8 = windows[offsets]
    return out


def _read_column(data: _U8, offsets: _I64, kind: str, little: bool) -> NDArray[Any]:
    dt = np.dtype(kind).newbyteorder("<" if little else ">")
    raw = _gather(data, offsets, dt.itemsize)
    return np.ascontiguousarray(raw).view(dt)[:, 0].astype(dt.newbyteorder("="))


def _align(pos: int, size: int) -> int:
    a = min(size, 8)
    return (pos + a - 1) // a * a


def _fast_decode(
    raw: RawMessages,
    items: Sequence[Item],
    targets: Mapping[str, tuple[Prim, int]],
    encoding: Encoding,
) -> tuple[dict[str, NDArray[Any]], NDArray[np.bool_]]:
    """Column-wise decode of ``targets`` for every message whose layout is accounted for.

    Returns:
        (values over all messages (undefined where not ok), ok mask).
    """
    n = len(raw)
    ok = np.zeros(n, dtype=bool)
    values: dict[str, NDArray[Any]] = {
        name: np.zeros(n, dtype=np.dtype(prim.kind)) for name, (prim, _) in targets.items()
    }
    if n == 0:
        return values, ok
    cdr = encoding == "cdr"
    base = 4 if cdr else 0
    data, starts, lengths = raw.data, raw.starts, raw.lengths
    body_len = lengths - base
    # item index -> target names, and the index of the last item a target needs
    wanted: dict[int, list[str]] = {}
    index_of = {id(it): i for i, it in enumerate(items)}
    for name, (prim, _) in targets.items():
        wanted.setdefault(index_of[id(prim)], []).append(name)
    complete = not any(isinstance(it, _Opaque) for it in items)

    roots: list[_Path] = []
    all_rows = np.arange(n, dtype=np.int64)
    if cdr:
        valid = lengths >= 4
        rows = all_rows[valid]
        enc0 = data[starts[rows]]
        enc1 = data[starts[rows] + 1]
        for flag in (1, 0):
            sel = rows[(enc0 == 0) & (enc1 == flag)]
            if sel.size:
                roots.append(_Path(sel, 0, 0, bool(flag)))
    else:
        roots.append(_Path(all_rows, 0, 0, True))

    work = roots
    while work:
        path = work.pop()
        rows, pos, i = path.rows, path.pos, path.item
        split = False
        while i < len(items):
            it = items[i]
            if isinstance(it, Prim):
                if cdr:
                    pos = _align(pos, it.size)
                for name in wanted.get(i, ()):
                    path.found[name] = pos + targets[name][1] * it.size
                pos += it.size * it.count
                i += 1
            elif isinstance(it, Str):
                if cdr:
                    pos = _align(pos, 4)
                rows = rows[body_len[rows] >= pos + 4]
                if rows.size == 0:
                    break
                slen = _read_column(data, starts[rows] + base + pos, "u4", path.little)
                slen = slen.astype(np.int64)
                fits = body_len[rows] >= pos + 4 + slen
                rows, slen = rows[fits], slen[fits]
                for value in np.unique(slen):
                    sub = rows[slen == value]
                    work.append(
                        _Path(sub, pos + 4 + int(value), i + 1, path.little, dict(path.found))
                    )
                split = True
                break
            else:
                break
        if split or rows.size == 0:
            continue
        rest = body_len[rows] - pos
        if complete and i == len(items):
            good = (rest >= 0) & (rest <= 3) if cdr else rest == 0
        else:
            need = max((off + targets[nm][0].size for nm, off in path.found.items()), default=0)
            good = body_len[rows] >= need
            if len(path.found) < len(targets):
                good[:] = False  # a target lies behind an opaque item
        rows = rows[good]
        if rows.size == 0:
            continue
        for name, off in path.found.items():
            prim = targets[name][0]
            values[name][rows] = _read_column(
                data, starts[rows] + base + off, prim.kind, path.little
            )
        ok[rows] = True
    return values, ok


def _get_path(msg: object, dotted: str) -> Any:
    value: Any = msg
    for part in dotted.replace("[", ".").replace("]", "").split("."):
        value = value[int(part)] if part.isdigit() else getattr(value, part)
    return value


#: Messages decoded at a time by :func:`decode_fields` (its temporaries are a few dozen
#: bytes per message: one slice at a time keeps them off a long log's peak memory).
DECODE_SLICE = 1 << 18


def decode_fields(
    raw: RawMessages,
    store: Typestore,
    msgtype: str,
    encoding: Encoding,
    fields: Sequence[str],
) -> Decoded:
    """Decode numeric fields of every message of a channel.

    The messages are decoded :data:`DECODE_SLICE` at a time and the columns joined.

    Args:
        raw: The channel's payloads.
        store: Typestore holding the type (from the log's definitions).
        msgtype: The type name (either spelling).
        encoding: ``cdr`` or ``ros1``.
        fields: Dotted paths of numeric fields (checked with :func:`check_field`).

    Returns:
        The decoded columns; messages that fail to decode are dropped and counted.
    """
    n = len(raw)
    if n <= DECODE_SLICE:
        return _decode_slice(raw, store, msgtype, encoding, fields)
    parts: list[Decoded] = []
    for start in range(0, n, DECODE_SLICE):
        sl = slice(start, min(n, start + DECODE_SLICE))
        part = RawMessages(raw.data, raw.starts[sl], raw.lengths[sl], raw.log_t_ns[sl])
        dec = _decode_slice(part, store, msgtype, encoding, fields)
        parts.append(dataclasses.replace(dec, keep=dec.keep + start))
    return Decoded(
        values={f: np.concatenate([p.values[f] for p in parts]) for f in fields},
        log_t_ns=np.concatenate([p.log_t_ns for p in parts]),
        keep=np.concatenate([p.keep for p in parts]),
        errors=sum(p.errors for p in parts),
        fast=sum(p.fast for p in parts),
        first_error=next((p.first_error for p in parts if p.first_error is not None), None),
    )


def _decode_slice(
    raw: RawMessages,
    store: Typestore,
    msgtype: str,
    encoding: Encoding,
    fields: Sequence[str],
) -> Decoded:
    """:func:`decode_fields` of one slice of a channel's messages."""
    name = ros2_name(msgtype)
    items = flatten(store, name)
    targets: dict[str, tuple[Prim, int]] = {}
    for f in fields:
        hit = _resolve(items, f)
        if hit is not None:
            targets[f] = hit
    n = len(raw)
    if len(targets) == len(fields):
        fast_values, ok = _fast_decode(raw, items, targets, encoding)
    else:
        fast_values, ok = {}, np.zeros(n, dtype=bool)
    out: dict[str, NDArray[Any]] = {}
    slow_rows = np.flatnonzero(~ok)
    slow_ok = np.zeros(slow_rows.size, dtype=bool)
    slow_vals: dict[str, list[Any]] = {f: [] for f in fields}
    first_error: str | None = None
    if slow_rows.size:
        from rosbags.serde import SerdeError

        deser = store.deserialize_cdr if encoding == "cdr" else store.deserialize_ros1
        for j, row in enumerate(slow_rows.tolist()):
            try:
                msg = deser(raw.payload(row), name)
                got = [_get_path(msg, f) for f in fields]
            except (SerdeError, AttributeError, IndexError, KeyError, TypeError, ValueError) as exc:
                if first_error is None:
                    first_error = str(exc) or type(exc).__name__
                continue
            except Exception as exc:
                if first_error is None:
                    first_error = f"{type(exc).__name__}: {exc}"
                continue
            slow_ok[j] = True
            for f, v in zip(fields, got, strict=True):
                slow_vals[f].append(v)
    keep_mask = ok.copy()
    keep_mask[slow_rows[slow_ok]] = True
    keep = np.flatnonzero(keep_mask).astype(np.int64)
    for f in fields:
        col = fast_values[f].copy() if f in fast_values else np.zeros(n, dtype=np.float64)
        if slow_ok.any():
            slow_arr = np.asarray(slow_vals[f])
            if col.dtype.kind != slow_arr.dtype.kind and col.dtype.kind in "biu?":
                col = col.astype(np.result_type(col.dtype, slow_arr.dtype))
            col[slow_rows[slow_ok]] = slow_arr
        out[f] = col[keep]
    return Decoded(
        values=out,
        log_t_ns=raw.log_t_ns[keep],
        keep=keep,
        errors=int(n - keep.size),
        fast=int(ok.sum()),
        first_error=first_error,
    )


# --------------------------------------------------------------------------- encoding


def encode_rows(
    store: Typestore,
    msgtype: str,
    encoding: Encoding,
    *,
    columns: Mapping[str, NDArray[Any] | float | int],
    strings: Mapping[str, str],
    n: int,
) -> list[bytes]:
    """Serialise ``n`` messages of a fixed-layout type column-wise.

    Every string of the type must be given in ``strings`` (one value for all messages), so
    that all messages share one layout; fields missing from ``columns`` are zero.

    Args:
        store: Typestore holding the type.
        msgtype: Type name.
        encoding: ``cdr`` (little endian) or ``ros1``.
        columns: Dotted path -> values (arrays of length n, or scalars). Fixed arrays take
            an (n, count) array.
        strings: Dotted path -> string value.
        n: Number of messages.

    Returns:
        The payloads, identical to rosbags' ``serialize_cdr`` / ``serialize_ros1``.

    Raises:
        ValueError: The type has a sequence, or a column or string is unknown.
    """
    items = flatten(store, msgtype)
    cdr = encoding == "cdr"
    pos = 0
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    fill: dict[str, Any] = {}
    for it in items:
        if isinstance(it, _Opaque):
            raise ValueError(f"{msgtype} has a variable-length field {it.name}")
        if isinstance(it, Str):
            if it.name not in strings:
                raise ValueError(f"string {it.name} of {msgtype} not given")
            text = strings[it.name].encode()
            if cdr:
                pos = _align(pos, 4)
                text += b"\x00"
            names.append(f"{it.name}#len")
            formats.append("<u4")
            offsets.append(pos)
            fill[f"{it.name}#len"] = len(text)
            if text:
                names.append(f"{it.name}#text")
                formats.append(f"S{len(text)}")
                offsets.append(pos + 4)
                fill[f"{it.name}#text"] = text
            pos += 4 + len(text)
            continue
        if cdr:
            pos = _align(pos, it.size)
        dt: Any = "<" + it.kind if it.size > 1 else it.kind
        names.append(it.name)
        formats.append((dt, (it.count,)) if it.count > 1 else dt)
        offsets.append(pos)
        pos += it.size * it.count
    unknown = set(columns) - set(names)
    if unknown:
        raise ValueError(f"{msgtype} has no field(s) {sorted(unknown)}")
    base = 4 if cdr else 0
    offsets = [o + base for o in offsets]
    if cdr:
        names.append("#encapsulation")
        formats.append(("u1", (4,)))
        offsets.append(0)
        fill["#encapsulation"] = (0, 1, 0, 0)
    size = base + pos
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})
    arr = np.zeros(n, dtype=dtype)
    for key, value in fill.items():
        arr[key] = value
    for key, col in columns.items():
        arr[key] = col
    buf = arr.tobytes()
    return [buf[i * size : (i + 1) * size] for i in range(n)]


def channel_info(
    topic: str,
    msgtype: str,
    encoding: str,
    *,
    count: int,
    t_start_ns: int | None,
    t_end_ns: int | None,
) -> ChannelInfo:
    """A ChannelInfo with the role filled in by :func:`channel_role`."""
    return ChannelInfo(
        topic=topic,
        msgtype=msgtype,
        encoding=encoding,
        count=count,
        t_start_ns=t_start_ns,
        t_end_ns=t_end_ns,
        role=channel_role(topic, msgtype, encoding),
    )


def ns_array(values: Any) -> NDArray[np.int64]:
    """Stamps (ns) as int64; an unsigned stamp beyond int64's range becomes int64's maximum.

    MCAP and ROS 2 store log times as uint64: a corrupt one can exceed 2^63 - 1. It is
    kept (as the largest int64) for the alignment's time sanity to reject and count, rather
    than escaping as an OverflowError.
    """
    try:
        return np.asarray(values, dtype=np.int64)
    except OverflowError:
        wide = np.asarray(values, dtype=np.uint64)
        return np.minimum(wide, np.uint64(2**63 - 1)).astype(np.int64)


def mcap_definitions(
    schemas: dict[int, tuple[str, str, bytes]], used: dict[int, str]
) -> dict[str, list[TypeDefinition]]:
    """An MCAP file's schemas as type definitions by message encoding (``cdr`` / ``ros1``).

    Args:
        schemas: Schema id -> (name, schema encoding, data).
        used: Schema id -> message encoding of a channel that uses it.

    Returns:
        The ``ros2msg`` / ``ros2idl`` / ``ros1msg`` schemas with text, by message encoding.
    """
    defs: dict[str, list[TypeDefinition]] = {}
    for sid, (name, enc, data) in schemas.items():
        if enc in ("ros2msg", "ros1msg"):
            fmt = "msg"
        elif enc == "ros2idl":
            fmt = "idl"
        else:
            continue
        text = data.decode("utf-8", errors="replace")
        if not text.strip():
            continue
        family = "ros1" if enc == "ros1msg" else "cdr"
        if sid in used and used[sid] in SUPPORTED_ENCODINGS:
            family = used[sid]
        defs.setdefault(family, []).append(TypeDefinition(name, fmt, text))  # type: ignore[arg-type]
    return defs
