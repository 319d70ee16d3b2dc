"""ROS 1 bags and ROS 2 bags.

ROS 1: ``.bag`` files of format 2.0. ROS 2: a directory with ``metadata.yaml`` and sqlite3
(``.db3``) or mcap storage.

Bags are opened with rosbags' ``AnyReader``: connections, counts and raw payloads come
from it; the type definitions are the bag's own (a bundled rosbags typestore supplies any
the bag lacks). Decoding is column-wise (:mod:`zsb_replay.readers._rosmsg`).

When rosbags refuses a bag (the common case: a recording cut off by a power loss or a full
disk, which leaves a ROS 1 bag without its index and a ROS 2 storage file shorter than its
header says), what is readable is recovered instead:

* ROS 1: a record walker (:mod:`zsb_replay.readers._rosbag1`);
* ROS 2 sqlite3: sqlite itself, then the database's leaf pages
  (:mod:`zsb_replay.readers._rosdb3`);
* ROS 2 mcap: the MCAP reader's own record walker
  (:func:`zsb_replay.readers.mcap_reader.scan_mcap`).

Only when nothing usable is left is it an error.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..errors import CorruptLogError, LogError
from ..schema import ChannelInfo, SensorLog
from . import _rosmsg as rm
from ._rosbag1 import ROSBAG_MAGIC, scan_bag1
from ._rosdb3 import SQLITE_MAGIC, scan_db3
from ._roslog import (
    Scan,
    ScanChannel,
    build_sensor_log,
    choose_ros_channel,
    merge_channels,
    wanted_channel,
)
from .base import LogReader, ReadOptions, register_reader
from .mcap_reader import MCAP_MAGIC, scan_mcap

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

__all__ = ["Ros1BagReader", "Ros2BagReader", "RosbagReader"]

logger = logging.getLogger(__name__)

Wanted = Callable[[str, str, str], bool]


def _is_ros2_dir(path: Path) -> bool:
    """A bag directory: metadata.yaml, or (a recording never closed) rosbag2's storage files.

    Without metadata.yaml, ``.db3`` files or ``.mcap`` files named after the directory
    (``<dir>_0.mcap``) qualify; a folder of unrelated ``.mcap`` logs does not.
    """
    if not path.is_dir():
        return False
    if (path / "metadata.yaml").is_file():
        return True
    for p in path.iterdir():
        if not p.is_file():
            continue
        if p.suffix == ".db3":
            return True
        if p.suffix == ".mcap" and (p.stem == path.name or p.stem.startswith(f"{path.name}_")):
            return True
    return False


class RosbagReader(LogReader):
    """ROS 1 and ROS 2 bags.

    ``RosbagReader(path, options)`` returns a :class:`Ros1BagReader` for a ``.bag`` file
    and a :class:`Ros2BagReader` for a ROS 2 bag directory (or a lone ``.db3`` file); the
    front (:func:`zsb_replay.readers.open_log`) detects those two directly.

    Args:
        path: The bag.
        options: Reading options.
    """

    format: ClassVar[str] = "ros1"

    def __new__(cls, path: Path, options: ReadOptions) -> RosbagReader:  # noqa: D102
        if cls is RosbagReader:
            path = Path(path)
            target: type[RosbagReader] = Ros2BagReader if _ros2_path(path) else Ros1BagReader
            return super().__new__(target)
        return super().__new__(cls)

    def __init__(self, path: Path, options: ReadOptions) -> None:
        super().__init__(Path(path), options)
        self._scan: Scan | None = None
        self._listing: list[ChannelInfo] | None = None

    @classmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """A ROS 1 bag file or a ROS 2 bag directory."""
        return Ros1BagReader.detect(path, head) or Ros2BagReader.detect(path, head)

    def channels(self) -> list[ChannelInfo]:
        """Every topic with its message count and log-time span."""
        if self._scan is not None:
            return self._scan.infos()
        if self._listing is None:
            self._listing = self._read_scan(collect=False).infos()
        return list(self._listing)

    def choose(self, role: str, reasons: list[str] | None = None) -> ChannelInfo:
        """The topic :meth:`read` uses for a role (same rule, same options)."""
        return choose_ros_channel(self.path, self.channels(), role, self.options, reasons)

    def read(self) -> SensorLog:
        """Read the chosen baro and GPS topics (and the simulator's truth)."""
        if self._scan is None:
            self._scan = self._read_scan(collect=True)
        return build_sensor_log(self._scan, self.options)

    def _read_scan(self, collect: bool) -> Scan:  # pragma: no cover - overridden
        raise NotImplementedError


def _ros2_path(path: Path) -> bool:
    if _is_ros2_dir(path) or path.name == "metadata.yaml":
        return True
    return path.suffix.lower() in (".db3",)


def _anyreader_scan(path: Path, fmt: str, wanted: Wanted, collect: bool) -> Scan:
    """Read a bag through rosbags' AnyReader (raises whatever rosbags raises)."""
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_typestore

    ros1 = fmt == "ros1"
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        conns: list[Connection] = list(reader.connections)
        defs: dict[str, list[rm.TypeDefinition]] = {}
        groups: dict[tuple[str, str, str], list[Connection]] = {}
        for c in conns:
            enc = "ros1" if ros1 else str(getattr(c.ext, "serialization_format", "cdr"))
            msgtype = rm.ros1_name(c.msgtype) if ros1 else c.msgtype
            groups.setdefault((c.topic, msgtype, enc), []).append(c)
            if c.msgdef.format == MessageDefinitionFormat.MSG and c.msgdef.data.strip():
                defs.setdefault(enc, []).append(rm.TypeDefinition(c.msgtype, "msg", c.msgdef.data))
            elif c.msgdef.format == MessageDefinitionFormat.IDL and c.msgdef.data.strip():
                defs.setdefault(enc, []).append(rm.TypeDefinition(c.msgtype, "idl", c.msgdef.data))
        # Time spans without reading payloads: the ROS 1 index has every message's time.
        spans: dict[int, tuple[int, int]] = {}
        if ros1:
            for sub in reader.readers:
                indexes = getattr(sub, "indexes", {})
                for c in conns:
                    entries = indexes.get(c.id) if c.owner is sub else None
                    if entries:
                        spans[id(c)] = (entries[0].time, entries[-1].time)
        want_conns = [c for key, cs in groups.items() if wanted(*key) for c in cs]
        per: dict[int, tuple[list[int], list[bytes]]] = {id(c): ([], []) for c in want_conns}
        n_read = 0
        if want_conns and (collect or not ros1):
            for conn, t, data in reader.messages(connections=want_conns):
                lists = per[id(conn)]
                lists[0].append(t)
                if collect:
                    lists[1].append(data)
                n_read += 1
        chans: list[ScanChannel] = []
        for (topic, msgtype, enc), cs in groups.items():
            times: list[int] = []
            payloads: list[bytes] = []
            count = 0
            starts: list[int] = []
            ends: list[int] = []
            for c in cs:
                count += int(c.msgcount)
                if id(c) in per and per[id(c)][0]:
                    times.extend(per[id(c)][0])
                    payloads.extend(per[id(c)][1])
                if id(c) in spans:
                    starts.append(spans[id(c)][0])
                    ends.append(spans[id(c)][1])
            if times:
                arr = np.asarray(times, dtype=np.int64)
                starts.append(int(arr.min()))
                ends.append(int(arr.max()))
                count = int(arr.size)
            raw = None
            if collect and wanted(topic, msgtype, enc):
                raw = rm.RawMessages.from_payloads(payloads, times)
                count = len(raw)
            chans.append(
                ScanChannel(
                    topic,
                    msgtype,
                    enc,
                    count,
                    min(starts) if starts else None,
                    max(ends) if ends else None,
                    raw,
                )
            )
    return Scan(
        path=path,
        format=fmt,
        channels=merge_channels(chans),
        definitions=defs,
        counts={"messages_read": n_read},
    )


def _storage_kind(path: Path) -> str | None:
    """``"mcap"`` or ``"sqlite3"`` by the file's magic, else None."""
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite3"
    return None


def _rosbags_message(exc: BaseException) -> str:
    text = " ".join(str(a) for a in getattr(exc, "args", ()) if a) or type(exc).__name__
    return text.splitlines()[0] if text else type(exc).__name__


@register_reader
class Ros1BagReader(RosbagReader):
    """ROS 1 bag files (format 2.0): rosbags' reader, or the record walker when it refuses."""

    format: ClassVar[str] = "ros1"
    suffixes: ClassVar[tuple[str, ...]] = (".bag",)

    @classmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """A file that starts with ``#ROSBAG V2.0``."""
        return head.startswith(ROSBAG_MAGIC)

    def _read_scan(self, collect: bool) -> Scan:
        path = self.path
        wanted = wanted_channel(self.options)
        try:
            with path.open("rb") as fh:
                head = fh.read(len(ROSBAG_MAGIC))
        except OSError as exc:
            raise LogError(path, f"cannot read the file: {exc.strerror or exc}") from None
        if head != ROSBAG_MAGIC:
            version = head.split(b"\n")[0][:20].decode("ascii", errors="replace")
            hint = f" (it says {version!r})" if head.startswith(b"#ROSBAG") else ""
            raise CorruptLogError(
                path, f"not a ROS 1 bag of format 2.0 (bad magic{hint}); is it the right file?"
            )
        try:
            return scan_bag1(path, wanted, collect=collect)
        except CorruptLogError as exc:
            damage = exc
        # A second opinion: rosbags reads through the bag's index, which may survive damage
        # the record walk stops at.
        try:
            scan = _anyreader_scan(path, "ros1", wanted, collect)
        except Exception as exc:
            logger.debug("%s: rosbags cannot read the bag either (%s)", path, _rosbags_message(exc))
            raise damage from None
        scan.warnings.insert(0, f"{damage.detail}; rosbags read the bag through its index")
        return scan


@register_reader
class Ros2BagReader(RosbagReader):
    """ROS 2 bag directories (metadata.yaml + sqlite3 or mcap storage), or a lone ``.db3``."""

    format: ClassVar[str] = "ros2"
    suffixes: ClassVar[tuple[str, ...]] = (".db3",)

    def __init__(self, path: Path, options: ReadOptions) -> None:
        path = Path(path)
        if path.name == "metadata.yaml" and path.is_file():
            path = path.parent
        super().__init__(path, options)

    @classmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """A directory with metadata.yaml (or storage files), its metadata.yaml, or a .db3."""
        if path.is_dir():
            return _is_ros2_dir(path)
        if path.name == "metadata.yaml":
            return True
        return head.startswith(SQLITE_MAGIC) and path.suffix.lower() == ".db3"

    def _read_scan(self, collect: bool) -> Scan:
        path = self.path
        wanted = wanted_channel(self.options)
        if not path.exists():
            raise LogError(path, "no such file or directory; check the path")
        files, meta = self._storage_files()
        mode = str(meta.get("compression_mode", "") or "").lower()
        if files and mode in ("", "none") and all(_storage_kind(f) for f in files):
            # Uncompressed storage: read it directly (fast, and recovers truncated files).
            return self._direct(files, meta, wanted, collect)
        try:
            scan = _anyreader_scan(path, "ros2", wanted, collect)
        except Exception as exc:
            reason = _rosbags_message(exc)
            logger.debug("%s: rosbags cannot read the bag (%s)", path, reason)
            if not files:
                raise CorruptLogError(
                    path, f"rosbags cannot read the bag ({reason}) and it has no .db3/.mcap file"
                ) from None
            if mode not in ("", "none"):
                raise CorruptLogError(
                    path,
                    f"rosbags cannot read the bag ({reason}); its {mode}-compressed storage "
                    "cannot be recovered by zsb-replay",
                ) from None
            bad = next((f for f in files if not _storage_kind(f)), files[0])
            raise CorruptLogError(
                bad, f"bag storage file is neither sqlite3 nor MCAP (bad magic); rosbags: {reason}"
            ) from None
        self._add_spans(scan)
        return scan

    def _storage_files(self) -> tuple[list[Path], dict[str, Any]]:
        """Storage files (from metadata.yaml where readable) and the metadata."""
        path = self.path
        if path.is_file():
            return [path], {}
        meta: dict[str, Any] = {}
        yaml_path = path / "metadata.yaml"
        if yaml_path.is_file():
            try:
                from ruamel.yaml import YAML

                doc = YAML(typ="safe").load(yaml_path.read_text(encoding="utf-8"))
                info = doc.get("rosbag2_bagfile_information", {}) if isinstance(doc, dict) else {}
                meta = info if isinstance(info, dict) else {}
            except Exception:
                meta = {}
        files: list[Path] = []
        for rel in meta.get("relative_file_paths", []) or []:
            candidate = path / Path(str(rel)).name
            if candidate.is_file():
                files.append(candidate)
        if not files:
            files = sorted(
                p for p in path.iterdir() if p.suffix in (".db3", ".mcap") and p.is_file()
            )
        return files, meta

    def _direct(
        self, files: list[Path], meta: dict[str, Any], wanted: Wanted, collect: bool
    ) -> Scan:
        """Read uncompressed storage files with zsb-replay's own MCAP / sqlite readers."""
        path = self.path
        expected_total = meta.get("message_count")
        per_file: dict[str, int] = {}
        for entry in meta.get("files", []) or []:
            if isinstance(entry, dict) and "path" in entry:
                per_file[Path(str(entry["path"])).name] = int(entry.get("message_count", 0))
        scans: list[Scan] = []
        for f in files:
            if _storage_kind(f) == "mcap":
                scans.append(scan_mcap(f, wanted, collect=collect, fmt="ros2"))
            else:
                expected = per_file.get(f.name)
                if expected is None and len(files) == 1 and isinstance(expected_total, int):
                    expected = expected_total
                scans.append(scan_db3(f, wanted, collect=collect, expected_messages=expected))
        sizes = [max(f.stat().st_size, 1) for f in files]
        completeness = sum(s.completeness * z for s, z in zip(scans, sizes, strict=True)) / sum(
            sizes
        )
        warnings: list[str] = []
        if not (path / "metadata.yaml").is_file() and path.is_dir():
            warnings.append("the bag has no metadata.yaml (the recording was not closed)")
        for s in scans:
            warnings.extend(f"{s.path.name}: {w}" if len(scans) > 1 else w for w in s.warnings)
        defs: dict[str, list[rm.TypeDefinition]] = {}
        counts: dict[str, int] = {}
        for s in scans:
            for enc, items in s.definitions.items():
                defs.setdefault(enc, []).extend(items)
            for k, v in s.counts.items():
                counts[k] = counts.get(k, 0) + v
        return Scan(
            path=path,
            format="ros2",
            channels=merge_channels(c for s in scans for c in s.channels),
            definitions=defs,
            truncated=any(s.truncated for s in scans),
            completeness=completeness,
            warnings=warnings,
            counts=counts,
        )

    def _add_spans(self, scan: Scan) -> None:
        """Fill in the time spans of topics whose payloads were not read."""
        if all(c.t_start_ns is not None or c.count == 0 for c in scan.channels):
            return
        try:
            files, _meta = self._storage_files()
            spans: dict[str, tuple[int, int]] = {}
            for f in files:
                with f.open("rb") as fh:
                    head = fh.read(16)
                if head.startswith(SQLITE_MAGIC):
                    sub = scan_db3(f, lambda *_: False, collect=False)
                elif head.startswith(MCAP_MAGIC):
                    sub = scan_mcap(f, lambda *_: False, collect=False)
                else:
                    continue
                for c in sub.channels:
                    if c.t_start_ns is None or c.t_end_ns is None:
                        continue
                    lo, hi = spans.get(c.topic, (c.t_start_ns, c.t_end_ns))
                    spans[c.topic] = (min(lo, c.t_start_ns), max(hi, c.t_end_ns))
        except LogError:
            return
        for c in scan.channels:
            if c.t_start_ns is None and c.topic in spans:
                c.t_start_ns, c.t_end_ns = spans[c.topic]
