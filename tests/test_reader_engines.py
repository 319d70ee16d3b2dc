"""The two reading engines of the ROS containers: fast walkers and the libraries' own path.

For every container zsb-replay writes, ``engine="library"`` (the mcap library, rosbags'
AnyReader, the mcap_ros2 / mcap_ros1 decoders) and ``engine="fast"`` (zsb-replay's walkers)
must give the same SensorLog, bit for bit; ``auto`` falls back to the library for a layout
the walkers do not handle; damaged and cut files give clear errors or partial reads through
the library as well. Fixtures are written in tmp_path with zsb-replay's writers, the mcap
writer and rosbags' writers and serialisers.
"""

from __future__ import annotations

import bz2
import json
import zlib
from collections.abc import Callable
from dataclasses import fields as dc_fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import CONTAINERS, make_streams
from conftest import write_container as write
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Schema
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from zsb_replay.errors import ConfigError, CorruptLogError, LogError
from zsb_replay.readers import (
    ReadOptions,
    _library,
    _roslog,
    mcap_reader,
    open_log,
    read_log,
    rosbag_reader,
)
from zsb_replay.readers import _rosmsg as rm
from zsb_replay.readers._roslog import UnsupportedLayoutError, percent
from zsb_replay.schema import SensorLog, validate_sensor_log
from zsb_replay.writers.ros import write_mcap

TS1 = get_typestore(Stores.ROS1_NOETIC)
TS2 = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_700_000_000_000_000_000


def read(path: Path, engine: str, **kw: Any) -> SensorLog:
    log = read_log(path, ReadOptions(engine=engine, **kw))  # type: ignore[arg-type]
    validate_sensor_log(log)
    return log


def assert_same_arrays(a: SensorLog, b: SensorLog) -> None:
    """Every series equal bit for bit (dtype and bytes), the same aux columns."""
    for part in ("baro", "gps"):
        sa, sb = getattr(a, part), getattr(b, part)
        for f in dc_fields(sa):
            x, y = getattr(sa, f.name), getattr(sb, f.name)
            if isinstance(x, np.ndarray):
                assert isinstance(y, np.ndarray), (part, f.name)
                assert x.dtype == y.dtype, (part, f.name, x.dtype, y.dtype)
                assert x.tobytes() == y.tobytes(), (part, f.name)
            else:
                assert x == y, (part, f.name)
    assert set(a.aux) == set(b.aux)
    for name in a.aux:
        assert a.aux[name].t_ns.tobytes() == b.aux[name].t_ns.tobytes(), name
        assert a.aux[name].values.tobytes() == b.aux[name].values.tobytes(), name


def assert_same_log(a: SensorLog, b: SensorLog) -> None:
    """The same SensorLog: arrays bit for bit and the same source (but for the reader line)."""
    assert_same_arrays(a, b)
    sa, sb = a.source, b.source
    assert sa.channels == sb.channels
    assert sa.baro_channel == sb.baro_channel
    assert sa.gps_channel == sb.gps_channel
    assert sa.counts == sb.counts
    assert sa.warnings == sb.warnings
    assert (sa.format, sa.time_source, sa.completeness) == (
        sb.format,
        sb.time_source,
        sb.completeness,
    )
    assert sa.selection[:-1] == sb.selection[:-1]


def reader_line(log: SensorLog) -> str:
    lines = [s for s in log.source.selection if s.startswith("reader: ")]
    assert len(lines) == 1, log.source.selection
    return lines[0]


# --------------------------------------------------------------------------- every container


@pytest.mark.parametrize("time_source", ["header", "log"])
@pytest.mark.parametrize("kind", CONTAINERS)
def test_library_and_fast_agree_on_every_container(
    kind: str, time_source: str, tmp_path: Path
) -> None:
    s = make_streams(n_baro=150, n_gps=30, seed=11)
    path = write(kind, tmp_path, s)
    fast = read(path, "fast", time_source=time_source)
    lib = read(path, "library", time_source=time_source)
    assert_same_log(fast, lib)
    assert len(lib.baro) == 150 and len(lib.gps) == 30
    want_t = s.baro_log_t_ns if time_source == "log" else s.baro_t_ns
    assert want_t is not None
    assert np.array_equal(lib.baro.t_ns, want_t)
    assert lib.source.time_source == time_source
    assert reader_line(fast).startswith("reader: fast walker")
    lib_name = "mcap" if kind.startswith("mcap") else "rosbags"
    assert lib_name in reader_line(lib) and "library engine" in reader_line(lib)
    # auto reads these with the fast walkers, so it is the fast result
    auto = read(path, "auto", time_source=time_source)
    assert_same_log(auto, fast)
    assert auto.source.selection == fast.source.selection
    # the listings agree too (counts, time spans, roles)
    assert (
        open_log(path, ReadOptions(engine="library")).channels()
        == open_log(path, ReadOptions(engine="fast")).channels()
    )


@pytest.mark.parametrize("kind", ["mcap-zstd", "mcap-ros1", "bag", "ros2-sqlite3"])
@pytest.mark.parametrize("frames", [("", "g"), ("b", "gp"), ("bar", "gps_"), ("baro_link_0", "x")])
def test_frame_id_lengths(kind: str, frames: tuple[str, str], tmp_path: Path) -> None:
    # every frame-id length shifts the CDR alignment of what follows it differently
    s = make_streams(n_baro=40, n_gps=8, seed=3, baro_frame_id=frames[0], gps_frame_id=frames[1])
    path = write(kind, tmp_path, s)
    fast, lib = read(path, "fast"), read(path, "library")
    assert_same_log(fast, lib)
    assert lib.baro.pressure_pa is not None
    assert lib.baro.pressure_pa.tobytes() == s.baro_pressure_pa.tobytes()
    assert lib.gps.alt_m.tobytes() == s.gps_alt_m.tobytes()


def test_one_hour_chunked_mcap_agrees(tmp_path: Path) -> None:
    # many chunks, message indexes, a listing through the library's message indexes
    s = make_streams(n_baro=6000, n_gps=1200, seed=5)
    path = write("mcap-zstd", tmp_path, s, chunk_size=20_000)
    fast, lib = read(path, "fast"), read(path, "library")
    assert_same_log(fast, lib)
    assert "indexed read" in reader_line(lib)
    listing = open_log(path, ReadOptions(engine="library")).channels()
    assert listing == open_log(path, ReadOptions(engine="fast")).channels()
    assert {c.topic: c.count for c in listing}["/baro"] == 6000


# --------------------------------------------------------------------------- hand-made logs


def _stamp(store: Any, t_ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def _header(store: Any, t_ns: int, frame: str) -> Any:
    h = store.types["std_msgs/msg/Header"]
    kw = {"seq": 0} if "seq" in h.__dataclass_fields__ else {}
    return h(stamp=_stamp(store, t_ns), frame_id=frame, **kw)


def fluid(store: Any, t_ns: int, p: float, frame: str = "baro") -> Any:
    f = store.types[rm.FLUID_PRESSURE]
    return f(header=_header(store, t_ns, frame), fluid_pressure=p, variance=0.5)


def navsat(store: Any, t_ns: int, alt: float, frame: str = "gps", status: int = 0) -> Any:
    st = store.types["sensor_msgs/msg/NavSatStatus"]
    n = store.types[rm.NAV_SAT_FIX]
    return n(
        header=_header(store, t_ns, frame),
        status=st(status=status, service=1),
        latitude=37.0 + alt * 1e-6,
        longitude=127.0 - alt * 1e-6,
        altitude=alt,
        position_covariance=np.arange(9, dtype=np.float64) + alt,
        position_covariance_type=2 if status >= 0 else 0,
    )


def point(store: Any, t_ns: int, z: float) -> Any:
    p = store.types["geometry_msgs/msg/PointStamped"]
    pt = store.types["geometry_msgs/msg/Point"]
    return p(header=_header(store, t_ns, "map"), point=pt(x=1.0, y=-2.0, z=z))


def float64(store: Any, _t_ns: int, v: float) -> Any:
    return store.types["std_msgs/msg/Float64"](data=v)


Make = Callable[[Any, int, float], Any]
Topic = tuple[str, str, Make, list[tuple[int, int, float]]]  # topic, type, make, (log t, stamp, v)


def write_topics(kind: str, where: Path, topics: list[Topic]) -> Path:
    """A log of hand-made messages in one of the containers (rosbags serialisers)."""
    where.mkdir(parents=True, exist_ok=True)
    ros1 = kind in ("mcap-ros1", "bag")
    store = TS1 if ros1 else TS2
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr
    events = sorted(
        (lt, k, bytes(ser(make(store, st, v), msgtype)))
        for k, (_t, msgtype, make, msgs) in enumerate(topics)
        for lt, st, v in msgs
    )
    if kind.startswith("mcap"):
        path = where / "log.mcap"
        with path.open("wb") as fh:
            w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=2000)
            w.start(profile="ros1" if ros1 else "ros2", library="test")
            ids = []
            for topic, msgtype, _m, _msgs in topics:
                if ros1:
                    text = store.generate_msgdef(msgtype)[0]
                    sid = w.register_schema(rm.ros1_name(msgtype), "ros1msg", text.encode())
                    ids.append(w.register_channel(topic, "ros1", sid))
                else:
                    text = store.generate_msgdef(msgtype, ros_version=2)[0]
                    sid = w.register_schema(msgtype, "ros2msg", text.encode())
                    ids.append(w.register_channel(topic, "cdr", sid))
            for lt, k, data in events:
                w.add_message(ids[k], lt, data, lt)
            w.finish()  # type: ignore[no-untyped-call]
        return path
    if kind == "bag":
        from rosbags.rosbag1 import Writer as Bag1Writer

        path = where / "log.bag"
        with Bag1Writer(path) as bw:
            conns = [bw.add_connection(t, m, typestore=store) for t, m, _mk, _ms in topics]
            for lt, k, data in events:
                bw.write(conns[k], lt, data)
        return path
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer

    path = where / "bag"
    plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
    with Bag2Writer(path, version=9, storage_plugin=plugin) as b2:
        conns2 = [b2.add_connection(t, m, typestore=store) for t, m, _mk, _ms in topics]
        for lt, k, data in events:
            b2.write(conns2[k], lt, data)
    return path


def field_log(kind: str, where: Path) -> tuple[Path, dict[str, Any]]:
    rng = np.random.default_rng(21)
    n = 40
    stamps = [T0 + i * 50_000_000 for i in range(n)]
    alts = rng.normal(250.0, 5.0, n).tolist()
    topics: list[Topic] = [
        (
            "/rel_alt",
            "std_msgs/msg/Float64",
            float64,
            [(t + 700, t, a) for t, a in zip(stamps, alts, strict=True)],
        ),
        (
            "/alt_point",
            "geometry_msgs/msg/PointStamped",
            point,
            [(t + 900, t, a + 1.0) for t, a in zip(stamps, alts, strict=True)],
        ),
        (
            "/baro",
            rm.FLUID_PRESSURE,
            fluid,
            [(t + 300, t, 95000.0 + i) for i, t in enumerate(stamps)],
        ),
        (
            "/fix",
            rm.NAV_SAT_FIX,
            navsat,
            [(t + 500, t, 240.0 + i) for i, t in enumerate(stamps[::4])],
        ),
    ]
    return write_topics(kind, where, topics), {"t": stamps, "alt": alts}


FIELD_KINDS = ["mcap-zstd", "mcap-ros1", "bag", "ros2-sqlite3", "ros2-mcap"]


@pytest.mark.parametrize("kind", FIELD_KINDS)
def test_baro_field_types_agree(kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path, ex = field_log(kind, tmp_path)
    used: list[str] = []
    orig = _library.decode_full

    def spy(raw: rm.RawMessages, fn: Callable[[bytes], object], fields: Any) -> rm.Decoded:
        used.append(getattr(fn, "__module__", "") or "")
        return orig(raw, fn, fields)

    monkeypatch.setattr(_library, "decode_full", spy)
    for topic, fld, want, t_key in (
        ("/alt_point", "point.z", [a + 1.0 for a in ex["alt"]], "header"),
        ("/rel_alt", "data", ex["alt"], "log"),
    ):
        opts = {"baro_topic": topic, "baro_field": fld}
        fast, lib = read(path, "fast", **opts), read(path, "library", **opts)
        assert_same_log(fast, lib)
        assert lib.baro.pressure_pa is None
        assert lib.baro.alt_m.tolist() == want
        if t_key == "header":
            assert lib.baro.t_ns.tolist() == ex["t"]
            assert lib.source.time_source == "header"
        else:  # Float64 has no header: log times, and the clocks differ (a warning says so)
            assert lib.baro.t_ns.tolist() == [t + 700 for t in ex["t"]]
            assert lib.source.time_source == "mixed"
    # the field options went through the full deserialiser of the library engine
    assert len(used) == 2
    if kind == "mcap-ros1":
        assert all(m.startswith("mcap_ros1") for m in used), used
    elif kind.startswith("mcap"):
        assert all(m.startswith("mcap_ros2") for m in used), used
    else:
        assert all(m == _library.__name__ for m in used), used  # rosbags' typestore


def test_gps_field_and_custom_types_through_mcap_ros2(tmp_path: Path) -> None:
    # a type only the log defines (with a sequence before the wanted field)
    from rosbags.typesys import get_types_from_msg

    store = get_typestore(Stores.ROS2_HUMBLE)
    alt_def = "std_msgs/Header header\nfloat32 monotonic\nfloat64[] samples\nfloat64 amsl\n"
    store.register(get_types_from_msg(alt_def, "my_msgs/msg/Altitude"))
    alt_type = store.types["my_msgs/msg/Altitude"]
    path = tmp_path / "custom.mcap"
    amsl = [100.0 + 0.25 * i for i in range(30)]
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.LZ4, chunk_size=1500)
        w.start(profile="ros2", library="test")
        text = store.generate_msgdef("my_msgs/msg/Altitude", ros_version=2)[0]
        a_id = w.register_channel(
            "/alt", "cdr", w.register_schema("my_msgs/msg/Altitude", "ros2msg", text.encode())
        )
        g_text = store.generate_msgdef(rm.NAV_SAT_FIX, ros_version=2)[0]
        g_id = w.register_channel(
            "/fix", "cdr", w.register_schema(rm.NAV_SAT_FIX, "ros2msg", g_text.encode())
        )
        for i, v in enumerate(amsl):
            t = T0 + i * 10**8
            msg = alt_type(
                header=_header(store, t, "f" * (i % 5)),
                monotonic=1.5 + i,
                samples=np.arange(i % 3, dtype=np.float64),
                amsl=v,
            )
            w.add_message(
                a_id,
                t + 10,
                bytes(store.serialize_cdr(msg, "my_msgs/msg/Altitude", little_endian=i % 2 == 0)),
                t + 10,
            )
            w.add_message(
                g_id,
                t + 20,
                bytes(store.serialize_cdr(navsat(store, t, 50.0 + i), rm.NAV_SAT_FIX)),
                t + 20,
            )
        w.finish()  # type: ignore[no-untyped-call]
    opts = {"baro_topic": "/alt", "baro_field": "amsl", "gps_field": "latitude"}
    fast, lib = read(path, "fast", **opts), read(path, "library", **opts)
    assert_same_log(fast, lib)
    assert lib.baro.alt_m.tolist() == amsl
    assert lib.gps.alt_m.tobytes() == fast.gps.alt_m.tobytes()
    assert np.allclose(lib.gps.alt_m, [37.0 + (50.0 + i) * 1e-6 for i in range(30)])
    mono = read(path, "library", baro_topic="/alt", baro_field="monotonic")
    assert mono.baro.alt_m.tolist() == [1.5 + i for i in range(30)]  # float32, exactly


def test_big_endian_cdr_and_mixed_frame_ids(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    frames = ["", "a", "ab", "abc", "abcd", "abcde", "abcdefgh", "baro_link_0"]
    baro, gps = [], []
    for i in range(48):
        t = T0 + i * 20_000_000 + int(rng.integers(0, 10**6))
        little = i % 3 != 0
        data = bytes(
            TS2.serialize_cdr(
                fluid(TS2, t, float(rng.normal(95000, 50)), frames[i % 8]),
                rm.FLUID_PRESSURE,
                little_endian=little,
            )
        )
        baro.append(
            (t + 5, data + b"\x00" * (i % 4 == 1))
        )  # trailing padding, as some middlewares write
        if i % 2 == 0:
            msg = navsat(
                TS2,
                t,
                float(rng.normal(300, 3)),
                frames[(i // 2) % 8],
                status=-1 if i % 10 == 0 else 0,
            )
            gps.append(
                (t + 7, bytes(TS2.serialize_cdr(msg, rm.NAV_SAT_FIX, little_endian=not little)))
            )
    path = tmp_path / "mixed.mcap"
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE, chunk_size=1 << 20)
        w.start(profile="ros2", library="test")
        ids = [
            w.register_channel(
                topic,
                "cdr",
                w.register_schema(
                    name, "ros2msg", TS2.generate_msgdef(name, ros_version=2)[0].encode()
                ),
            )
            for topic, name in (("/baro", rm.FLUID_PRESSURE), ("/gps", rm.NAV_SAT_FIX))
        ]
        for t, k, data in sorted([(t, 0, d) for t, d in baro] + [(t, 1, d) for t, d in gps]):
            w.add_message(ids[k], t, data, t)
        w.finish()  # type: ignore[no-untyped-call]
    fast, lib = read(path, "fast"), read(path, "library")
    assert_same_log(fast, lib)
    assert len(lib.baro) == 48 and len(lib.gps) == 24
    assert lib.source.counts["decode_errors"] == 0
    assert lib.gps.fix_ok.tolist() == [i % 10 != 0 for i in range(0, 48, 2)]


def test_undecodable_messages_are_counted_alike(tmp_path: Path) -> None:
    stamps = [T0 + i * 10**8 for i in range(20)]
    topics: list[Topic] = [
        (
            "/rel_alt",
            "std_msgs/msg/Float64",
            float64,
            [(t, t, 10.0 + i) for i, t in enumerate(stamps)],
        ),
        ("/fix", rm.NAV_SAT_FIX, navsat, [(stamps[0], stamps[0], 1.0)]),
    ]
    good = write_topics("mcap-zstd", tmp_path / "g", topics)
    # the same log with two cut Float64 payloads
    from mcap.reader import make_reader

    path = tmp_path / "bad.mcap"
    with good.open("rb") as src, path.open("wb") as fh:
        reader = make_reader(src)
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        ids: dict[int, int] = {}
        k = 0
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in ids:
                assert schema is not None
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
            data = msg.data
            if channel.topic == "/rel_alt":
                k += 1
                if k in (4, 9):
                    data = data[:-5]
            w.add_message(ids[channel.id], msg.log_time, data, msg.publish_time)
        w.finish()  # type: ignore[no-untyped-call]
    opts = {"baro_topic": "/rel_alt", "baro_field": "data"}
    fast, lib = read(path, "fast", **opts), read(path, "library", **opts)
    assert_same_arrays(fast, lib)
    assert lib.source.counts == fast.source.counts
    assert lib.source.counts["decode_errors"] == 2
    assert len(lib.baro) == 18
    assert 13.0 not in lib.baro.alt_m and 14.0 in lib.baro.alt_m
    assert any(
        "2 of 20 messages on '/rel_alt' could not be decoded" in w for w in lib.source.warnings
    )


# --------------------------------------------------------------------------- auto falls back


def test_auto_falls_back_on_an_unsupported_mcap_layout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = make_streams(n_baro=60, n_gps=12)
    path = write("mcap-lz4", tmp_path, s)
    lib = read(path, "library")

    def unsupported(*_a: Any, **_k: Any) -> Any:
        raise UnsupportedLayoutError("a layout the walker skips")

    monkeypatch.setattr(mcap_reader, "scan_mcap", unsupported)
    auto = read(path, "auto")
    assert_same_log(auto, lib)
    line = reader_line(auto)
    assert "mcap" in line and "library engine" in line
    assert "because the fast walker cannot: a layout the walker skips" in line
    with pytest.raises(
        LogError,
        match=r"flight\.mcap: a layout the walker skips; read it with --reader-engine library",
    ):
        read(path, "fast")
    # the listing falls back the same way
    assert open_log(path).channels() == open_log(path, ReadOptions(engine="library")).channels()


def test_auto_falls_back_on_an_unsupported_bag_layout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = make_streams(n_baro=60, n_gps=12)
    bag = write("bag-lz4", tmp_path / "a", s)
    ros2 = write("ros2-mcap", tmp_path / "b", s)
    lib1, lib2 = read(bag, "library"), read(ros2, "library")

    def compression(*_a: Any, **_k: Any) -> Any:
        # what the record walker raises for a chunk compression it does not read
        raise UnsupportedLayoutError("chunk compression 'zstd' is not supported (none, bz2, lz4)")

    monkeypatch.setattr(rosbag_reader, "scan_bag1", compression)
    auto1 = read(bag, "auto")
    assert_same_log(auto1, lib1)
    assert "rosbags" in reader_line(auto1) and "chunk compression 'zstd'" in reader_line(auto1)
    with pytest.raises(LogError, match=r"chunk compression 'zstd'.*--reader-engine library"):
        read(bag, "fast")

    def unsupported(*_a: Any, **_k: Any) -> Any:
        raise UnsupportedLayoutError("a storage layout the walker does not parse")

    monkeypatch.setattr(rosbag_reader.Ros2BagReader, "_direct", unsupported)
    auto2 = read(ros2, "auto")
    assert_same_log(auto2, lib2)
    assert "does not parse" in reader_line(auto2)
    with pytest.raises(LogError, match=r"does not parse; read it with --reader-engine library"):
        read(ros2, "fast")


def test_compressed_ros2_bag_needs_the_library(tmp_path: Path) -> None:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer

    from zsb_replay.writers.ros import build_messages

    s = make_streams(n_baro=40, n_gps=8)
    path = tmp_path / "zbag"
    w = Bag2Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    with w:
        for t in build_messages(s, TS2, "cdr"):
            c = w.add_connection(t.topic, t.msgtype, typestore=TS2)
            for lt, payload in zip(t.log_t_ns.tolist(), t.payloads, strict=True):
                w.write(c, lt, payload)
    with pytest.raises(LogError, match=r"file-compressed.*--reader-engine library"):
        read(path, "fast")
    auto, lib = read(path, "auto"), read(path, "library")
    assert_same_log(auto, lib)
    assert np.array_equal(auto.baro.t_ns, s.baro_t_ns)
    assert auto.gps.alt_m.tobytes() == s.gps_alt_m.tobytes()
    assert "file-compressed" in reader_line(auto)


def _mcap_bytes(records: list[Any], *, summary: list[Any] | None = None) -> bytes:
    """An MCAP file from records (a data section, then an optional summary section)."""
    rb = RecordBuilder()
    rb.write(b"\x89MCAP0\r\n")
    Header(profile="ros2", library="test").write(rb)
    for r in records:
        r.write(rb)
    DataEnd(0).write(rb)
    start = 0
    if summary:
        start = rb.count
        for r in summary:
            r.write(rb)
    Footer(summary_start=start, summary_offset_start=0, summary_crc=0).write(rb)
    rb.write(b"\x89MCAP0\r\n")
    return bytes(rb.end())  # type: ignore[no-untyped-call]


def _schema_channel(sid: int, cid: int, topic: str, name: str) -> tuple[Schema, Channel]:
    text = TS2.generate_msgdef(name, ros_version=2)[0].encode()
    return (
        Schema(id=sid, name=name, encoding="ros2msg", data=text),
        Channel(id=cid, topic=topic, message_encoding="cdr", schema_id=sid, metadata={}),
    )


def test_channels_only_in_the_summary_fall_back_to_the_library(tmp_path: Path) -> None:
    # messages come before the channel records that define them (the summary): the walker
    # does not attribute them, the library does
    sb, cb = _schema_channel(1, 1, "/baro", rm.FLUID_PRESSURE)
    sg, cg = _schema_channel(2, 2, "/fix", rm.NAV_SAT_FIX)
    msgs: list[Any] = []
    for i in range(30):
        t = T0 + i * 10**8
        data = bytes(TS2.serialize_cdr(fluid(TS2, t, 90000.0 + i), rm.FLUID_PRESSURE))
        msgs.append(Message(channel_id=1, log_time=t, data=data, publish_time=t, sequence=i))
        if i % 3 == 0:
            g = bytes(TS2.serialize_cdr(navsat(TS2, t, 10.0 + i), rm.NAV_SAT_FIX))
            msgs.append(Message(channel_id=2, log_time=t + 1, data=g, publish_time=t, sequence=i))
    msgs.append(Message(channel_id=9, log_time=T0, data=b"\x00" * 8, publish_time=T0, sequence=0))
    path = tmp_path / "late.mcap"
    path.write_bytes(_mcap_bytes(msgs, summary=[sb, sg, cb, cg]))
    with pytest.raises(LogError, match=r"come before the channel record.*--reader-engine library"):
        read(path, "fast")
    auto, lib = read(path, "auto"), read(path, "library")
    assert_same_log(auto, lib)
    assert lib.baro.pressure_pa is not None
    assert lib.baro.pressure_pa.tolist() == [90000.0 + i for i in range(30)]
    assert lib.gps.alt_m.tolist() == [10.0 + i for i in range(0, 30, 3)]
    assert lib.source.counts["orphan_messages"] == 1  # channel 9 is never defined
    assert "1 messages refer to channels the file never defines" in lib.source.warnings
    assert "stream read" in reader_line(lib)
    assert "come before the channel record" in reader_line(auto)


def test_unknown_chunk_compression_is_a_clear_error_in_every_engine(tmp_path: Path) -> None:
    sb, cb = _schema_channel(1, 1, "/baro", rm.FLUID_PRESSURE)
    inner = RecordBuilder()
    sb.write(inner)
    cb.write(inner)
    data = bytes(TS2.serialize_cdr(fluid(TS2, T0, 9e4), rm.FLUID_PRESSURE))
    Message(channel_id=1, log_time=T0, data=data, publish_time=T0, sequence=0).write(inner)
    raw = bytes(inner.end())  # type: ignore[no-untyped-call]
    chunk = Chunk(
        compression="bz2",
        data=bz2.compress(raw),
        message_start_time=T0,
        message_end_time=T0,
        uncompressed_crc=zlib.crc32(raw),
        uncompressed_size=len(raw),
    )
    path = tmp_path / "bz2.mcap"
    path.write_bytes(_mcap_bytes([chunk]))
    with pytest.raises(LogError, match=r"compression 'bz2' is not supported by the fast walker"):
        read(path, "fast")
    with pytest.raises(LogError, match=r"compression 'bz2' is not supported by the mcap library"):
        read(path, "library")
    with pytest.raises(LogError, match=r"not supported by the mcap library.*fast walker cannot"):
        read(path, "auto")
    with pytest.raises(ConfigError, match=r"unknown reader engine 'turbo'"):
        read(path, "turbo")


# --------------------------------------------------------------------------- damage


def test_bad_magic_and_garbage_through_the_library(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    junk = tmp_path / "x.mcap"
    junk.write_bytes(rng.bytes(3000))
    with pytest.raises(CorruptLogError, match=r"x\.mcap: not an MCAP file \(bad magic\)"):
        read(junk, "library")
    garbage = tmp_path / "g.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + bytes([0x00]) + rng.bytes(4000))
    with pytest.raises(
        CorruptLogError, match=r"g\.mcap: damaged MCAP record near byte 8.*opcode 0x00"
    ):
        read(garbage, "library")
    bag = tmp_path / "g.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(200))
    with pytest.raises(CorruptLogError, match=r"g\.bag: rosbags cannot read the bag"):
        read(bag, "library")
    renamed = tmp_path / "flight.rosbag"
    write("bag", tmp_path / "r", make_streams(n_baro=20, n_gps=4)).rename(renamed)
    with pytest.raises(LogError, match=r"\.bag suffix"):
        read(renamed, "library")
    assert len(read(renamed, "fast").baro) == 20


@pytest.mark.parametrize("comp", ["zstd", "lz4", "none"])
def test_damaged_chunk_is_corrupt_through_the_library(comp: str, tmp_path: Path) -> None:
    path = write(f"mcap-{comp}", tmp_path, make_streams(n_baro=200, n_gps=40))
    data = bytearray(path.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = bytes(64)
    path.write_bytes(bytes(data))
    for engine in ("fast", "library"):
        with pytest.raises(CorruptLogError, match=r"flight\.mcap: damaged MCAP record near byte"):
            read(path, engine)


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(start, end) of every chunk record, from the summary."""
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [
        (ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length)
        for ci in summary.chunk_indexes
    ]


@pytest.mark.parametrize("comp", ["zstd", "none"])
def test_truncated_mcap_through_the_library(comp: str, tmp_path: Path) -> None:
    s = make_streams(n_baro=600, n_gps=120)
    full = write(f"mcap-{comp}", tmp_path, s, chunk_size=4000)
    data = full.read_bytes()
    chunks = _chunks(full)
    ends = [e for _s, e in chunks]
    assert len(ends) > 6
    in_chunk = (ends[2] + ends[3]) // 2
    after_chunk = ends[4] + 5  # in the message index records after a chunk
    in_summary = ends[-1] + (len(data) - ends[-1]) // 2
    for cut in (in_chunk, after_chunk, in_summary, len(data) - 3):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        fast, lib = read(p, "fast"), read(p, "library")
        k = len(lib.baro)
        assert 0 < k <= len(fast.baro)
        assert np.array_equal(lib.baro.t_ns, s.baro_t_ns[:k])  # a prefix, nothing invented
        assert lib.baro.pressure_pa is not None
        assert lib.baro.pressure_pa.tobytes() == s.baro_pressure_pa[:k].tobytes()
        assert "stream read" in reader_line(lib)
        src = lib.source
        if cut == in_chunk:
            # the library reads complete chunks only: less than the walker, said so
            assert src.completeness <= fast.source.completeness
            # the complete records before the cut chunk, over the size the chunk says
            assert src.completeness == chunks[3][0] / chunks[3][1]
            note = src.warnings[0]
            assert note.startswith(
                f"log is truncated: the file ends at byte {cut}, inside a Chunk record that "
                f"starts at byte {chunks[3][0]} and should end at byte {chunks[3][1]} "
            )
            assert f"read {percent(src.completeness)} of the file (by bytes)" in note
            assert "complete chunks only" in note
            if comp == "none":
                assert k < len(fast.baro)
            continue
        # outside a chunk both engines read exactly the same
        assert_same_log(fast, lib)
        if cut == len(data) - 3:
            assert k == 600 and src.completeness == 1.0
            assert src.warnings == ["the file ends without MCAP's closing magic"]
        elif cut == in_summary:  # the data section is whole: every message was read
            assert src.completeness == 1.0 and k == 600
            assert "every message was read" in src.warnings[0]
        else:
            assert 0 < src.completeness < 1.0
            assert src.warnings[0].startswith(f"log is truncated: the file ends at byte {cut}")
    for cut in (12, 40):
        p = tmp_path / f"c{cut}.mcap"
        p.write_bytes(data[:cut])
        with pytest.raises(CorruptLogError, match=r"truncated before any baro message"):
            read(p, "library")


def test_cut_single_chunk_says_what_the_fast_engine_recovers(tmp_path: Path) -> None:
    s = make_streams(n_baro=300, n_gps=60)
    full = write("mcap-none", tmp_path, s)  # one chunk
    data = full.read_bytes()
    p = tmp_path / "half.mcap"
    p.write_bytes(data[: len(data) // 2])
    assert len(read(p, "fast").baro) > 0
    with pytest.raises(
        CorruptLogError, match=r"truncated before any baro.*default engine .*also recovers"
    ):
        read(p, "library")


def test_truncated_and_unindexed_bags_through_the_library(tmp_path: Path) -> None:
    s = make_streams(n_baro=600, n_gps=120)
    full = write("bag", tmp_path, s, chunk_size=5000)
    data = full.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        CorruptLogError,
        match=r"cut\.bag: rosbags cannot read the bag \(.*\); .*--reader-engine auto",
    ):
        read(cut, "library")
    assert 0 < len(read(cut, "auto").baro) < 600  # the record walker recovers it
    raw = bytearray(data)
    pos = raw.index(b"index_pos=") + len(b"index_pos=")
    raw[pos : pos + 8] = bytes(8)
    unindexed = tmp_path / "open.bag"
    unindexed.write_bytes(bytes(raw))
    with pytest.raises(CorruptLogError, match=r"rosbags cannot read the bag"):
        read(unindexed, "library")
    assert len(read(unindexed, "fast").baro) == 600


def test_truncated_ros2_bags_through_the_library(tmp_path: Path) -> None:
    s = make_streams(n_baro=600, n_gps=120, truth=False)
    bag = write("ros2-sqlite3", tmp_path / "a", s)
    db3 = next(bag.glob("*.db3"))
    db3.write_bytes(db3.read_bytes()[: int(db3.stat().st_size * 0.6)])
    with pytest.raises(
        CorruptLogError, match=r"rosbags cannot read the bag .*does not recover damaged sqlite3"
    ):
        read(bag, "library")
    assert 0 < len(read(bag, "auto").baro) < 600
    # MCAP storage: rosbags refuses the cut file, the mcap library's stream reads it
    bag2 = write("ros2-mcap", tmp_path / "b", s)
    store = next(bag2.glob("*.mcap"))
    write_mcap(store, s, chunk_size=4000, force=True)  # many chunks in the same place
    store.write_bytes(store.read_bytes()[: store.stat().st_size // 2])
    lib, fast = read(bag2, "library"), read(bag2, "fast")
    k = len(lib.baro)
    assert 0 < k <= len(fast.baro) < 600
    assert np.array_equal(lib.baro.t_ns, s.baro_t_ns[:k])
    assert lib.source.format == "ros2"
    assert lib.source.warnings[0].startswith("rosbags cannot read the bag")
    assert lib.source.warnings[1].startswith("log is truncated: the file ends at byte")
    assert "rosbags" in reader_line(lib) and "refused the bag" in reader_line(lib)
    assert 0 < lib.source.completeness <= fast.source.completeness


def test_ros2_bag_without_metadata_through_the_library(tmp_path: Path) -> None:
    s = make_streams(n_baro=50, n_gps=10)
    bag = write("ros2-sqlite3", tmp_path, s)
    (bag / "metadata.yaml").unlink()
    fast, lib = read(bag, "fast"), read(bag, "library")
    assert_same_arrays(fast, lib)
    assert lib.source.warnings == ["the bag has no metadata.yaml (the recording was not closed)"]
    assert lib.source.warnings == fast.source.warnings
    lone = next(bag.glob("*.db3"))
    assert_same_log(read(lone, "fast"), read(lone, "library"))


def test_ros1_second_opinion_is_auto_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    s = make_streams(n_baro=50, n_gps=10)
    path = write("bag", tmp_path, s)

    def damaged(p: Path, *_a: Any, **_k: Any) -> Any:
        raise CorruptLogError(p, "damaged bag record near byte 9")

    monkeypatch.setattr(rosbag_reader, "scan_bag1", damaged)
    auto = read(path, "auto")
    assert np.array_equal(auto.baro.t_ns, s.baro_t_ns)
    assert (
        auto.source.warnings[0]
        == "damaged bag record near byte 9; rosbags read the bag through its index"
    )
    assert "second opinion" in reader_line(auto)
    with pytest.raises(CorruptLogError, match=r"near byte 9"):
        read(path, "fast")  # the walkers only


# --------------------------------------------------------------------------- metadata, CLI


def test_engine_in_parquet_metadata_and_cli(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from zsb_replay.cli import main
    from zsb_replay.output.parquet import METADATA_KEY

    s = make_streams(n_baro=300, n_gps=60)
    log = write("mcap-zstd", tmp_path, s)
    runner = CliRunner()
    metas = {}
    for engine in ("library", "fast"):
        out = tmp_path / f"{engine}.parquet"
        res = runner.invoke(main, ["run", str(log), "-o", str(out), "--reader-engine", engine])
        assert res.exit_code == 0, res.output
        meta = json.loads(pq.read_schema(out).metadata[METADATA_KEY])
        metas[engine] = meta
        lines = [x for x in meta["source"]["selection"] if x.startswith("reader: ")]
        assert len(lines) == 1
        assert ("mcap" in lines[0] and "library engine" in lines[0]) == (engine == "library")
    assert metas["library"]["counts"] == metas["fast"]["counts"]
    res = runner.invoke(main, ["inspect", str(log), "--json", "--reader-engine", "library"])
    assert res.exit_code == 0, res.output
    listing = json.loads(res.output)
    assert {c["topic"]: c["count"] for c in listing["channels"]}["/baro"] == 300
    res = runner.invoke(main, ["inspect", str(log), "--reader-engine", "turbo"])
    assert res.exit_code == 2
    assert "turbo" in res.output


def test_library_engine_imports_stay_lazy() -> None:
    import subprocess
    import sys

    code = (
        "import sys; import zsb_replay.readers as r; r._register_builtin(); "
        "import zsb_replay.readers._library; "
        "heavy = ('mcap', 'rosbags', 'mcap_ros2', 'mcap_ros1'); "
        "print(','.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
    assert _roslog.UnsupportedLayoutError is UnsupportedLayoutError
