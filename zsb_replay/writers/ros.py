"""ROS container writers: MCAP (ROS 2 or ROS 1 messages), ROS 1 bags, ROS 2 bags.

Every writer uses the real third-party writer (``mcap.writer.Writer``,
``rosbags.rosbag1.Writer``, ``rosbags.rosbag2.Writer``) and writes atomically through
:func:`zsb_replay.atomic.atomic_output`. The message mapping is documented in
:mod:`zsb_replay.writers.streams`; messages of all topics are interleaved in log-time order
(stable: baro, GPS, truth at equal times). FlightStreams carries no horizontal accuracy,
so a NavSatFix with a known variance gets it on the whole covariance diagonal
(``[0]``, ``[4]``, ``[8]``, type DIAGONAL_KNOWN); ROS 1 headers count ``seq`` from 0 per
topic; the truth's frame id is ``truth``.

Payloads are built column-wise with numpy (:func:`zsb_replay.readers._rosmsg.encode_rows`)
rather than message by message: for 180,000 FluidPressure messages rosbags' ``serialize_cdr``
takes ~0.6 s, the numpy path ~0.05 s; the tests check the bytes against rosbags'
serialisers. What remains is the container writers' own per-message cost (~0.5-0.7 s for
the 216,000 messages of a one-hour flight).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_output
from ..errors import OutputError
from ..readers import _rosmsg as rm
from .streams import FlightStreams

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["build_messages", "write_mcap", "write_rosbag1", "write_rosbag2"]

logger = logging.getLogger(__name__)

_NS = 1_000_000_000
_TRUTH_FRAME = "truth"


class _Topic:
    """One topic's serialised messages."""

    def __init__(
        self, topic: str, msgtype: str, payloads: list[bytes], log_t_ns: NDArray[np.int64]
    ) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.payloads = payloads
        self.log_t_ns = log_t_ns


def _check(path: Path, streams: FlightStreams) -> None:
    """Refuse inconsistent streams with a message naming the arrays."""
    n = len(streams.baro_t_ns)
    if len(streams.baro_pressure_pa) != n:
        raise OutputError(
            path, f"baro_pressure_pa has {len(streams.baro_pressure_pa)} values for {n} baro stamps"
        )
    g = len(streams.gps_t_ns)
    for name in ("gps_alt_m", "gps_var_m2", "gps_lat_deg", "gps_lon_deg", "gps_fix_ok"):
        if len(getattr(streams, name)) != g:
            raise OutputError(
                path, f"{name} has {len(getattr(streams, name))} values for {g} GPS stamps"
            )
    pairs: list[tuple[str, Any, int]] = [
        ("baro_log_t_ns", streams.baro_log_t_ns, n),
        ("gps_log_t_ns", streams.gps_log_t_ns, g),
    ]
    if streams.truth_t_ns is not None:
        k = len(streams.truth_t_ns)
        for name in ("h_true_m", "a_true", "b_true_m"):
            arr = getattr(streams, name)
            if arr is None or len(arr) != k:
                raise OutputError(path, f"{name} must have one value per truth stamp ({k})")
        pairs.append(("truth_log_t_ns", streams.truth_log_t_ns, k))
    for name, arr, size in pairs:
        if arr is not None and len(arr) != size:
            raise OutputError(path, f"{name} has {len(arr)} values for {size} stamps")
    stamps = [streams.baro_t_ns, streams.gps_t_ns]
    if streams.truth_t_ns is not None:
        stamps.append(streams.truth_t_ns)
    for arr in stamps + [a for _n, a, _s in pairs if a is not None]:
        a = np.asarray(arr, dtype=np.int64)
        if a.size and (a.min() < 0 or a.max() >= (2**31) * _NS):
            raise OutputError(
                path, "time stamps must lie between 1970 and 2038 (ROS time is 32-bit seconds)"
            )


def _stamp(t_ns: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    t = np.asarray(t_ns, dtype=np.int64)
    return t // _NS, t % _NS


def build_messages(
    streams: FlightStreams, store: Typestore, encoding: Literal["cdr", "ros1"]
) -> list[_Topic]:
    """Serialise the streams' baro, GPS and truth messages (see the module docstring).

    Args:
        streams: What to write.
        store: Typestore with the three message types.
        encoding: ``cdr`` (little endian) or ``ros1``.

    Returns:
        One entry per topic: baro, GPS, then truth (when the streams carry it).
    """
    ros1 = encoding == "ros1"
    out: list[_Topic] = []

    n = len(streams.baro_t_ns)
    sec, nsec = _stamp(streams.baro_t_ns)
    cols: dict[str, Any] = {
        "header.stamp.sec": sec,
        "header.stamp.nanosec": nsec,
        "fluid_pressure": np.asarray(streams.baro_pressure_pa, dtype=np.float64),
        "variance": float(streams.baro_pressure_var_pa2),
    }
    if ros1:
        cols["header.seq"] = np.arange(n, dtype=np.uint32)
    payloads = rm.encode_rows(
        store,
        rm.FLUID_PRESSURE,
        encoding,
        columns=cols,
        strings={"header.frame_id": streams.baro_frame_id},
        n=n,
    )
    log_t = streams.baro_log_t_ns if streams.baro_log_t_ns is not None else streams.baro_t_ns
    out.append(_Topic(streams.baro_topic, rm.FLUID_PRESSURE, payloads, np.asarray(log_t, np.int64)))

    g = len(streams.gps_t_ns)
    sec, nsec = _stamp(streams.gps_t_ns)
    var = np.asarray(streams.gps_var_m2, dtype=np.float64)
    known = np.isfinite(var)
    cov = np.zeros((g, 9), dtype=np.float64)
    for i in (0, 4, 8):
        cov[:, i] = np.where(known, var, 0.0)
    fix = np.asarray(streams.gps_fix_ok, dtype=bool)
    cols = {
        "header.stamp.sec": sec,
        "header.stamp.nanosec": nsec,
        "status.status": np.where(fix, 0, -1).astype(np.int8),
        "status.service": 1,
        "latitude": np.asarray(streams.gps_lat_deg, dtype=np.float64),
        "longitude": np.asarray(streams.gps_lon_deg, dtype=np.float64),
        "altitude": np.asarray(streams.gps_alt_m, dtype=np.float64),
        "position_covariance": cov,
        "position_covariance_type": np.where(known, 2, 0).astype(np.uint8),
    }
    if ros1:
        cols["header.seq"] = np.arange(g, dtype=np.uint32)
    payloads = rm.encode_rows(
        store,
        rm.NAV_SAT_FIX,
        encoding,
        columns=cols,
        strings={"header.frame_id": streams.gps_frame_id},
        n=g,
    )
    log_t = streams.gps_log_t_ns if streams.gps_log_t_ns is not None else streams.gps_t_ns
    out.append(_Topic(streams.gps_topic, rm.NAV_SAT_FIX, payloads, np.asarray(log_t, np.int64)))

    if streams.truth_t_ns is not None:
        k = len(streams.truth_t_ns)
        sec, nsec = _stamp(streams.truth_t_ns)
        cols = {
            "header.stamp.sec": sec,
            "header.stamp.nanosec": nsec,
            "point.x": np.asarray(streams.h_true_m, dtype=np.float64),
            "point.y": np.asarray(streams.a_true, dtype=np.float64),
            "point.z": np.asarray(streams.b_true_m, dtype=np.float64),
        }
        if ros1:
            cols["header.seq"] = np.arange(k, dtype=np.uint32)
        payloads = rm.encode_rows(
            store,
            rm.POINT_STAMPED,
            encoding,
            columns=cols,
            strings={"header.frame_id": _TRUTH_FRAME},
            n=k,
        )
        log_t = streams.truth_log_t_ns if streams.truth_log_t_ns is not None else streams.truth_t_ns
        out.append(
            _Topic(streams.truth_topic, rm.POINT_STAMPED, payloads, np.asarray(log_t, np.int64))
        )
    return out


def _interleave(topics: list[_Topic]) -> tuple[list[int], list[int], list[int]]:
    """(topic index, message index, log time) of every message in log-time order (stable)."""
    which = np.concatenate(
        [np.full(len(t.payloads), i, dtype=np.int64) for i, t in enumerate(topics)]
    )
    index = np.concatenate([np.arange(len(t.payloads), dtype=np.int64) for t in topics])
    log_t = np.concatenate([t.log_t_ns for t in topics])
    order = np.argsort(log_t, kind="stable")
    return which[order].tolist(), index[order].tolist(), log_t[order].tolist()


def write_mcap(
    path: Path,
    streams: FlightStreams,
    *,
    encoding: Literal["cdr", "ros1"] = "cdr",
    compression: Literal["none", "zstd", "lz4"] = "zstd",
    force: bool = False,
    chunk_size: int = 1 << 20,
) -> None:
    """Write an MCAP file of ROS 2 (``cdr``/``ros2msg``) or ROS 1 (``ros1``/``ros1msg``) messages.

    Args:
        path: Output ``.mcap`` file.
        streams: What to write.
        encoding: Message encoding.
        compression: Chunk compression.
        force: Replace an existing output.
        chunk_size: Chunk size (bytes, uncompressed); small values make many chunks.

    Raises:
        OutputError: The output exists (without ``force``), cannot be written, or the
            streams are inconsistent.
    """
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    from .. import __version__

    path = Path(path)
    _check(path, streams)
    ros1 = encoding == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    topics = build_messages(streams, store, encoding)
    which, index, log_t = _interleave(topics)
    comp = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
    if compression not in comp:
        raise OutputError(path, f"unknown MCAP compression {compression!r}; use none, zstd or lz4")
    with atomic_output(path, force=force) as tmp:
        try:
            with tmp.open("wb") as fh:
                writer = Writer(fh, compression=comp[compression], chunk_size=chunk_size)
                writer.start(
                    profile="ros1" if ros1 else "ros2", library=f"zsb-replay {__version__}"
                )
                ids: list[int] = []
                for t in topics:
                    if ros1:
                        text, _md5 = store.generate_msgdef(t.msgtype)
                        sid = writer.register_schema(
                            name=rm.ros1_name(t.msgtype), encoding="ros1msg", data=text.encode()
                        )
                        ids.append(writer.register_channel(t.topic, "ros1", sid))
                    else:
                        text, _ = store.generate_msgdef(t.msgtype, ros_version=2)
                        sid = writer.register_schema(
                            name=t.msgtype, encoding="ros2msg", data=text.encode()
                        )
                        ids.append(writer.register_channel(t.topic, "cdr", sid))
                payloads = [t.payloads for t in topics]
                add = writer.add_message
                for k, j, lt in zip(which, index, log_t, strict=True):
                    add(ids[k], lt, payloads[k][j], lt, j)
                writer.finish()  # type: ignore[no-untyped-call]
        except OSError:
            raise
        except Exception as exc:
            raise OutputError(path, f"MCAP writer failed: {exc}") from None
    logger.info("wrote %s (%d messages)", path, len(which))


def write_rosbag1(
    path: Path,
    streams: FlightStreams,
    *,
    compression: Literal["none", "bz2", "lz4"] = "none",
    force: bool = False,
    chunk_size: int = 1 << 20,
) -> None:
    """Write a ROS 1 bag (v2.0) with rosbags' writer.

    Args:
        path: Output ``.bag`` file.
        streams: What to write.
        compression: Chunk compression.
        force: Replace an existing output.
        chunk_size: Chunk size (bytes, uncompressed); small values make many chunks.

    Raises:
        OutputError: The output exists (without ``force``), cannot be written, or the
            streams are inconsistent.
    """
    from rosbags.rosbag1 import Writer, WriterError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    _check(path, streams)
    if compression not in ("none", "bz2", "lz4"):
        raise OutputError(path, f"unknown bag compression {compression!r}; use none, bz2 or lz4")
    store = get_typestore(Stores.ROS1_NOETIC)
    topics = build_messages(streams, store, "ros1")
    which, index, log_t = _interleave(topics)
    with atomic_output(path, force=force) as tmp:
        try:
            writer = Writer(tmp)
            writer.chunk_threshold = chunk_size
            if compression == "bz2":
                writer.set_compression(Writer.CompressionFormat.BZ2)
            elif compression == "lz4":
                writer.set_compression(Writer.CompressionFormat.LZ4)
            with writer:
                conns = [writer.add_connection(t.topic, t.msgtype, typestore=store) for t in topics]
                payloads = [t.payloads for t in topics]
                write = writer.write
                for k, j, lt in zip(which, index, log_t, strict=True):
                    write(conns[k], lt, payloads[k][j])
        except OSError:
            raise
        except (WriterError, ValueError) as exc:
            raise OutputError(path, f"ROS 1 bag writer failed: {exc}") from None
    logger.info("wrote %s (%d messages)", path, len(which))


def write_rosbag2(
    path: Path,
    streams: FlightStreams,
    *,
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
    force: bool = False,
) -> None:
    """Write a ROS 2 bag directory (metadata version 9) with rosbags' writer.

    The storage file is named after the directory (``<name>.db3`` / ``<name>.mcap``).

    Args:
        path: Output directory.
        streams: What to write.
        storage: Storage plugin.
        force: Replace an existing output.

    Raises:
        OutputError: The output exists (without ``force``), cannot be written, or the
            streams are inconsistent.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    _check(path, streams)
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise OutputError(path, f"unknown ROS 2 storage {storage!r}; use sqlite3 or mcap")
    store = get_typestore(Stores.ROS2_HUMBLE)
    topics = build_messages(streams, store, "cdr")
    which, index, log_t = _interleave(topics)
    with atomic_output(path, force=force, directory=True) as tmp:
        # rosbags refuses an existing directory and names the storage file after it: let it
        # create <tmp>/<name>, then move its files up into the temporary directory.
        tmp.mkdir()
        inner = tmp / path.name
        try:
            with Writer(inner, version=9, storage_plugin=plugins[storage]) as writer:
                conns = [writer.add_connection(t.topic, t.msgtype, typestore=store) for t in topics]
                payloads = [t.payloads for t in topics]
                write = writer.write
                for k, j, lt in zip(which, index, log_t, strict=True):
                    write(conns[k], lt, payloads[k][j])
        except OSError:
            raise
        except (WriterError, ValueError) as exc:
            raise OutputError(path, f"ROS 2 bag writer failed: {exc}") from None
        except Exception as exc:
            raise OutputError(path, f"ROS 2 bag writer failed: {exc}") from None
        for item in inner.iterdir():
            item.rename(tmp / item.name)
        inner.rmdir()
    logger.info("wrote %s (%d messages)", path, len(which))
