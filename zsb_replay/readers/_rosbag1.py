"""A record walker for ROS 1 bags (format v2.0), for bags rosbags refuses.

rosbags reads a bag through its index (connection and chunk-info records at the end of the
file). A recording cut off by a power loss or a full disk has no index (the bag header's
``index_pos`` is 0 or points past the end), and ``rosbag`` would ask for ``rosbag reindex``.
This walker reads the records from the start instead:

* record = uint32 header length, header (fields ``uint32 len, name=value``), uint32 data
  length, data; the header's ``op`` field says what it is;
* op 0x03 bag header, 0x07 connection (header ``conn``, ``topic``; data = a connection
  header with ``type``, ``md5sum``, ``message_definition``), 0x05 chunk (header
  ``compression`` none/bz2/lz4 and ``size``; data = records), 0x02 message data (header
  ``conn``, ``time`` = uint32 sec + uint32 nsec; data = the message), 0x04 index data and
  0x06 chunk info (skipped);
* it stops at the first incomplete record, and recovers the complete records at the start
  of a cut chunk where the codec can decompress a prefix.
"""

from __future__ import annotations

import contextlib
import mmap
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CorruptLogError, LogError
from . import _rosmsg as rm
from ._roslog import Scan, ScanChannel, merge_channels, percent

__all__ = ["ROSBAG_MAGIC", "scan_bag1"]

ROSBAG_MAGIC = b"#ROSBAG V2.0\n"

_MSGDATA = 0x02
_BAGHEADER = 0x03
_IDXDATA = 0x04
_CHUNK = 0x05
_CHUNK_INFO = 0x06
_CONNECTION = 0x07
_MAX_CHUNK = 1 << 32

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")

Wanted = Callable[[str, str, str], bool]


class _DamagedError(Exception):
    """Internal: a record that is not what a bag record must be."""


@dataclass
class _Conn:
    topic: str
    msgtype: str
    msgdef: str
    wanted: bool
    times: list[int] = field(default_factory=list)
    payloads: list[bytes] = field(default_factory=list)


def _fields(buf: bytes | mmap.mmap, start: int, end: int) -> dict[str, bytes]:
    """Parse a record header (``len, name=value`` fields)."""
    out: dict[str, bytes] = {}
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise _DamagedError("header field length runs past the header")
        (n,) = _U32.unpack_from(buf, pos)
        if pos + 4 + n > end:
            raise _DamagedError("header field runs past the header")
        item = bytes(buf[pos + 4 : pos + 4 + n])
        name, sep, value = item.partition(b"=")
        if not sep:
            raise _DamagedError("header field without '='")
        out[name.decode("ascii", errors="replace")] = value
        pos += 4 + n
    return out


def _record(
    buf: bytes | mmap.mmap, pos: int, size: int
) -> tuple[dict[str, bytes], int, int] | None:
    """(header fields, data start, data end) of the record at pos; None if incomplete."""
    if pos + 4 > size:
        return None
    (hlen,) = _U32.unpack_from(buf, pos)
    hend = pos + 4 + hlen
    if hend + 4 > size:
        return None
    header = _fields(buf, pos + 4, hend)
    (dlen,) = _U32.unpack_from(buf, hend)
    dstart = hend + 4
    if dstart + dlen > size:
        return header, dstart, -1  # header complete, data cut
    return header, dstart, dstart + dlen


def _op(header: dict[str, bytes]) -> int:
    op = header.get("op")
    if op is None or len(op) != 1:
        raise _DamagedError("record without an op code")
    return op[0]


class _Walker:
    def __init__(self, path: Path, wanted: Wanted, collect: bool) -> None:
        self.path = path
        self.wanted = wanted
        self.collect = collect
        self.conns: dict[int, _Conn] = {}
        self.messages = 0
        self.orphans = 0
        self.partial_recovered = 0
        self.partial_used = 0  # bytes of a cut chunk's data that held complete records
        self.index_pos = -1

    def connection(self, header: dict[str, bytes], data: bytes) -> None:
        try:
            cid = _U32.unpack(header["conn"])[0]
            topic = header["topic"].decode("utf-8", errors="replace")
        except (KeyError, struct.error):
            raise _DamagedError("connection record without conn/topic") from None
        if cid in self.conns:
            return
        info = _fields(data, 0, len(data))
        msgtype = info.get("type", b"").decode("utf-8", errors="replace")
        msgdef = info.get("message_definition", b"").decode("utf-8", errors="replace")
        want = bool(msgtype) and self.wanted(topic, msgtype, "ros1")
        self.conns[cid] = _Conn(topic, msgtype, msgdef, want)

    def message(
        self, header: dict[str, bytes], buf: bytes | mmap.mmap, start: int, end: int
    ) -> None:
        try:
            cid = _U32.unpack(header["conn"])[0]
            sec, nsec = _TIME.unpack(header["time"])
        except (KeyError, struct.error):
            raise _DamagedError("message record without conn/time") from None
        self.messages += 1
        conn = self.conns.get(cid)
        if conn is None:
            self.orphans += 1
            return
        conn.times.append(sec * 1_000_000_000 + nsec)
        if conn.wanted and self.collect:
            conn.payloads.append(bytes(buf[start:end]))

    def inner(self, data: bytes, *, complete: bool) -> int:
        """Walk the records of a decompressed chunk; returns the bytes walked."""
        pos = 0
        size = len(data)
        while pos < size:
            rec = _record(data, pos, size)
            if rec is None or rec[2] < 0:
                if complete:
                    raise _DamagedError("a record inside a chunk runs past the chunk")
                return pos
            header, start, end = rec
            op = _op(header)
            if op == _MSGDATA:
                self.message(header, data, start, end)
            elif op == _CONNECTION:
                self.connection(header, data[start:end])
            else:
                raise _DamagedError(f"unexpected record op 0x{op:02x} inside a chunk")
            pos = end
        return pos

    def chunk(self, header: dict[str, bytes], comp_data: bytes, *, complete: bool) -> None:
        comp = header.get("compression", b"none").decode("ascii", errors="replace")
        try:
            usize = _U32.unpack(header["size"])[0]
        except (KeyError, struct.error):
            raise _DamagedError("chunk record without size") from None
        if usize > _MAX_CHUNK:
            raise _DamagedError(f"chunk claims {usize} bytes uncompressed")
        if comp not in ("none", "bz2", "lz4"):
            raise LogError(
                self.path,
                f"chunk compression {comp!r} is not supported (none, bz2, lz4); "
                "decompress the bag with `rosbag decompress`",
            )
        if complete:
            try:
                data = _inflate(comp_data, comp)
            except Exception as exc:
                raise _DamagedError(f"a {comp} chunk does not decompress ({exc})") from None
            if len(data) != usize:
                raise _DamagedError(f"a chunk inflates to {len(data)} bytes, not {usize}")
            self.inner(data, complete=True)
            return
        data = _inflate_prefix(comp_data, comp)
        before = self.messages
        walked = 0
        if data:
            # The cut may garble the tail; keep what was read before it.
            with contextlib.suppress(_DamagedError):
                walked = self.inner(data, complete=False)
        self.partial_recovered += self.messages - before
        if self.messages > before:
            self.partial_used = (
                walked if comp == "none" else round(len(comp_data) * walked / len(data))
            )


def _inflate(data: bytes, comp: str) -> bytes:
    if comp == "none":
        return data
    if comp == "bz2":
        import bz2

        return bz2.decompress(data)
    import lz4.frame  # type: ignore[import-untyped]

    return bytes(lz4.frame.decompress(data))


def _inflate_prefix(data: bytes, comp: str) -> bytes:
    try:
        if comp == "none":
            return data
        if comp == "bz2":
            import bz2

            return bz2.BZ2Decompressor().decompress(data)
        import lz4.frame

        return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
    except Exception:
        return b""


def scan_bag1(path: Path, wanted: Wanted, *, collect: bool = True) -> Scan:
    """Walk a ROS 1 bag's records from the start (see the module docstring).

    Args:
        path: The ``.bag`` file.
        wanted: ``(topic, msgtype, encoding) -> bool``: keep this channel's payloads.
        collect: Keep payloads (False: counts and time spans only).

    Returns:
        The scan; ``truncated`` when the bag is cut off.

    Raises:
        CorruptLogError: Not a v2.0 bag, or a damaged record.
        LogError: The file cannot be read.
    """
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
    with fh:
        try:
            buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            raise CorruptLogError(path, "the file is empty; nothing to replay") from None
        try:
            return _walk(path, buf, wanted, collect)
        finally:
            buf.close()


def _walk(path: Path, buf: mmap.mmap, wanted: Wanted, collect: bool) -> Scan:
    size = len(buf)
    if buf[: len(ROSBAG_MAGIC)] != ROSBAG_MAGIC:
        raise CorruptLogError(
            path, "not a ROS 1 bag of format 2.0 (bad magic); is it the right file?"
        )
    w = _Walker(path, wanted, collect)
    pos = len(ROSBAG_MAGIC)
    good = pos
    cut_at: int | None = None
    declared = size  # where the bag should end, as far as a cut record's lengths say
    used_in_cut = 0
    try:
        while pos < size:
            rec = _record(buf, pos, size)
            if rec is None:
                cut_at = pos
                if pos + 4 <= size:
                    declared = pos + 4 + _U32.unpack_from(buf, pos)[0] + 4
                break
            header, start, end = rec
            op = _op(header)
            if end < 0:
                cut_at = pos
                declared = start + _U32.unpack_from(buf, start - 4)[0]
                if op == _CHUNK:
                    w.chunk(header, bytes(buf[start:size]), complete=False)
                    if w.partial_used:
                        used_in_cut = (start - pos) + w.partial_used
                break
            if op == _BAGHEADER:
                try:
                    w.index_pos = struct.unpack("<Q", header["index_pos"])[0]
                except (KeyError, struct.error):
                    raise _DamagedError("bag header without index_pos") from None
            elif op == _CHUNK:
                w.chunk(header, bytes(buf[start:end]), complete=True)
            elif op == _CONNECTION:
                w.connection(header, bytes(buf[start:end]))
            elif op == _MSGDATA:
                w.message(header, buf, start, end)
            elif op not in (_IDXDATA, _CHUNK_INFO):
                raise _DamagedError(f"unknown record op 0x{op:02x}")
            good = end
            pos = end
    except _DamagedError as exc:
        raise CorruptLogError(
            path,
            f"damaged bag record near byte {pos} of {size}: {exc}. The bag is corrupt; "
            "try `rosbag reindex` / `rosbag fix`",
        ) from None
    truncated = cut_at is not None or (w.index_pos > 0 and w.index_pos >= size)
    warnings: list[str] = []
    completeness = 1.0
    if truncated:
        # share of the file's bytes (a cut record counted at its declared length) that
        # were read: complete records plus the recovered start of a cut chunk
        completeness = min(1.0, (good + used_in_cut) / max(size, declared))
    if truncated:
        extra = (
            f"; recovered {w.partial_recovered} messages from the cut chunk"
            if w.partial_recovered
            else ""
        )
        where = f" at byte {cut_at}" if cut_at is not None else ""
        warnings.append(
            f"log is truncated{where} (no index: the recording was cut off, e.g. by a power "
            f"loss or a full disk); read {percent(completeness)} of the file{extra}"
        )
    elif w.index_pos == 0:
        warnings.append(
            "the bag has no index (the recording was not closed); read record by record"
        )
    if w.orphans:
        warnings.append(f"{w.orphans} messages refer to connections the bag never defines")
    chans: list[ScanChannel] = []
    defs: list[rm.TypeDefinition] = []
    for conn in w.conns.values():
        times = np.asarray(conn.times, dtype=np.int64)
        raw = None
        if conn.wanted and collect:
            raw = rm.RawMessages.from_payloads(conn.payloads, conn.times)
        if conn.msgdef.strip():
            defs.append(rm.TypeDefinition(conn.msgtype, "msg", conn.msgdef))
        chans.append(
            ScanChannel(
                topic=conn.topic,
                msgtype=conn.msgtype,
                encoding="ros1",
                count=int(times.size),
                t_start_ns=int(times.min()) if times.size else None,
                t_end_ns=int(times.max()) if times.size else None,
                raw=raw,
            )
        )
    return Scan(
        path=path,
        format="ros1",
        channels=merge_channels(chans),
        definitions={"ros1": defs},
        truncated=truncated,
        completeness=completeness,
        warnings=warnings,
        counts={"messages_read": w.messages, "orphan_messages": w.orphans},
    )
