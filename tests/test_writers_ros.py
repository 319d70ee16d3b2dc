"""ROS container writers: payload bytes, interleaving, third-party readability, atomicity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import make_streams
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from zsb_replay.errors import OutputError
from zsb_replay.readers import _rosmsg as rm
from zsb_replay.writers.ros import build_messages, write_mcap, write_rosbag1, write_rosbag2
from zsb_replay.writers.streams import TRUTH_TOPIC, FlightStreams

TS2 = get_typestore(Stores.ROS2_HUMBLE)
TS1 = get_typestore(Stores.ROS1_NOETIC)


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
@pytest.mark.parametrize("frame", ["", "b", "baro_link", "a_frame_id_of_19_ch"])
def test_payloads_equal_rosbags_serialisers(encoding: str, frame: str) -> None:
    store = TS1 if encoding == "ros1" else TS2
    s = make_streams(n_baro=25, n_gps=25, baro_frame_id=frame, gps_frame_id=frame + "x")
    topics = build_messages(s, store, encoding)  # type: ignore[arg-type]
    assert [t.topic for t in topics] == ["/baro", "/gps/fix", TRUTH_TOPIC]
    deser = store.deserialize_cdr if encoding == "cdr" else store.deserialize_ros1
    ser = store.serialize_cdr if encoding == "cdr" else store.serialize_ros1
    for t in topics:
        for i, payload in enumerate(t.payloads):
            msg = deser(payload, t.msgtype)
            assert bytes(ser(msg, t.msgtype)) == payload  # the serialiser's own bytes
            assert (
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                == {
                    "/baro": s.baro_t_ns,
                    "/gps/fix": s.gps_t_ns,
                    TRUTH_TOPIC: s.truth_t_ns,
                }[t.topic][i]
            )
            if encoding == "ros1":
                assert msg.header.seq == i
    baro = deser(topics[0].payloads[3], rm.FLUID_PRESSURE)
    assert baro.fluid_pressure == s.baro_pressure_pa[3]
    assert baro.variance == s.baro_pressure_var_pa2
    assert baro.header.frame_id == frame
    for i in range(25):
        fix = deser(topics[1].payloads[i], rm.NAV_SAT_FIX)
        known = np.isfinite(s.gps_var_m2[i])
        assert fix.status.status == (0 if s.gps_fix_ok[i] else -1)
        assert fix.position_covariance_type == (2 if known else 0)
        assert fix.position_covariance[8] == (s.gps_var_m2[i] if known else 0.0)
        assert fix.altitude == s.gps_alt_m[i]
        assert fix.latitude == s.gps_lat_deg[i]
    truth = deser(topics[2].payloads[7], rm.POINT_STAMPED)
    assert (truth.point.x, truth.point.y, truth.point.z) == (
        s.h_true_m[7],  # type: ignore[index]
        s.a_true[7],  # type: ignore[index]
        s.b_true_m[7],  # type: ignore[index]
    )


def test_encode_rows_refuses_variable_length_types() -> None:
    with pytest.raises(ValueError, match=r"variable-length"):
        rm.encode_rows(
            TS2,
            "sensor_msgs/msg/BatteryState",
            "cdr",
            columns={},
            strings={"header.frame_id": ""},
            n=1,
        )
    with pytest.raises(ValueError, match=r"no field"):
        rm.encode_rows(
            TS2,
            rm.FLUID_PRESSURE,
            "cdr",
            columns={"pressure": 1.0},
            strings={"header.frame_id": ""},
            n=1,
        )


@pytest.mark.parametrize(
    ("encoding", "compression"),
    [("cdr", "zstd"), ("cdr", "lz4"), ("cdr", "none"), ("ros1", "zstd")],
)
def test_mcap_is_read_by_the_mcap_library(encoding: str, compression: str, tmp_path: Path) -> None:
    from mcap_ros1.decoder import DecoderFactory as Ros1Decoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    s = make_streams(n_baro=120, n_gps=30)
    path = tmp_path / "f.mcap"
    write_mcap(path, s, encoding=encoding, compression=compression, chunk_size=2000)  # type: ignore[arg-type]
    factory = Ros1Decoders() if encoding == "ros1" else Ros2Decoders()
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[factory])
        header = reader.get_header()
        assert header.profile == ("ros1" if encoding == "ros1" else "ros2")
        summary = reader.get_summary()
        assert summary is not None
        assert {c.message_encoding for c in summary.channels.values()} == {encoding}
        assert {sc.encoding for sc in summary.schemas.values()} == {
            "ros1msg" if encoding == "ros1" else "ros2msg"
        }
        assert {ci.compression for ci in summary.chunk_indexes} == {
            "" if compression == "none" else compression
        }
        assert len(summary.chunk_indexes) > 1
        times, pressures = [], []
        file_order = []
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            file_order.append(message.log_time)
            if channel.topic == "/baro":
                st = decoded.header.stamp  # ROS 2: sec/nanosec; genpy (ROS 1): secs/nsecs
                if encoding == "ros1":
                    times.append(st.secs * 10**9 + st.nsecs)
                else:
                    times.append(st.sec * 10**9 + st.nanosec)
                pressures.append(decoded.fluid_pressure)
    assert file_order == sorted(file_order)  # interleaved in log-time order
    assert len(file_order) == 120 + 30 + 120
    assert times == s.baro_t_ns.tolist()
    assert pressures == s.baro_pressure_pa.tolist()


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_rosbag1_is_read_by_rosbags(compression: str, tmp_path: Path) -> None:
    s = make_streams(n_baro=80, n_gps=20)
    path = tmp_path / "f.bag"
    write_rosbag1(path, s, compression=compression)  # type: ignore[arg-type]
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "/baro": rm.FLUID_PRESSURE,
            "/gps/fix": rm.NAV_SAT_FIX,
            TRUTH_TOPIC: rm.POINT_STAMPED,
        }
        stamps = [t for _c, t, _d in reader.messages()]
        fixes = [
            reader.deserialize(d, c.msgtype)
            for c, _t, d in reader.messages()
            if c.topic == "/gps/fix"
        ]
    assert stamps == sorted(stamps)
    want = np.sort(np.concatenate([s.baro_log_t_ns, s.gps_log_t_ns, s.truth_log_t_ns]))  # type: ignore[list-item]
    assert stamps == want.tolist()
    assert [f.altitude for f in fixes] == s.gps_alt_m.tolist()
    assert path.read_bytes().startswith(b"#ROSBAG V2.0\n")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_is_read_by_rosbags(storage: str, tmp_path: Path) -> None:
    s = make_streams(n_baro=80, n_gps=20, truth=False)
    path = tmp_path / "flight"
    write_rosbag2(path, s, storage=storage)  # type: ignore[arg-type]
    ext = "db3" if storage == "sqlite3" else "mcap"
    assert sorted(p.name for p in path.iterdir()) == sorted(["metadata.yaml", f"flight.{ext}"])
    assert not list(tmp_path.glob(".*tmp"))  # no temporary left behind
    with AnyReader([path]) as reader:
        assert {c.topic for c in reader.connections} == {"/baro", "/gps/fix"}
        baro = [
            reader.deserialize(d, c.msgtype).fluid_pressure
            for c, _t, d in reader.messages()
            if c.topic == "/baro"
        ]
        log_t = [t for c, t, _d in reader.messages() if c.topic == "/gps/fix"]
    assert baro == s.baro_pressure_pa.tolist()
    assert log_t == s.gps_log_t_ns.tolist()  # type: ignore[union-attr]


@pytest.mark.parametrize("kind", ["mcap", "bag", "ros2"])
def test_existing_output_needs_force(kind: str, tmp_path: Path) -> None:
    s = make_streams(n_baro=10, n_gps=3)
    small = make_streams(n_baro=4, n_gps=2)
    name = {"mcap": "f.mcap", "bag": "f.bag", "ros2": "f"}[kind]
    path = tmp_path / name
    fn = {"mcap": write_mcap, "bag": write_rosbag1, "ros2": write_rosbag2}[kind]
    fn(path, s)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(OutputError, match=r"output exists; pass --force"):
        fn(path, small)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    fn(path, small, force=True)
    if kind == "ros2":
        with AnyReader([path]) as reader:
            assert sum(c.msgcount for c in reader.connections if c.topic == "/baro") == 4
    else:
        with AnyReader([path]) if kind == "bag" else _mcap_count(path) as reader:
            assert sum(c.msgcount for c in reader.connections if c.topic == "/baro") == 4
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


class _mcap_count:  # noqa: N801 - used like AnyReader above
    def __init__(self, path: Path):
        self.path = path

    def __enter__(self) -> _mcap_count:
        with self.path.open("rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None
        assert summary.statistics is not None
        counts = summary.statistics.channel_message_counts

        class C:
            def __init__(self, topic: str, n: int):
                self.topic, self.msgcount = topic, n

        self.connections = [C(c.topic, counts.get(c.id, 0)) for c in summary.channels.values()]
        return self

    def __exit__(self, *exc: object) -> None:
        return None


def test_missing_directory_and_bad_streams_are_output_errors(tmp_path: Path) -> None:
    s = make_streams(n_baro=10, n_gps=3)
    with pytest.raises(OutputError, match=r"does not exist; create it first"):
        write_mcap(tmp_path / "nope" / "f.mcap", s)
    bad = FlightStreams(**{**s.__dict__, "gps_alt_m": s.gps_alt_m[:2]})
    with pytest.raises(OutputError, match=r"gps_alt_m has 2 values for 3 GPS stamps"):
        write_rosbag1(tmp_path / "f.bag", bad)
    early = FlightStreams(**{**s.__dict__, "baro_t_ns": s.baro_t_ns - s.baro_t_ns[0] - 5})
    with pytest.raises(OutputError, match=r"between 1970 and 2038"):
        write_rosbag2(tmp_path / "b", early)
    with pytest.raises(OutputError, match=r"unknown MCAP compression"):
        write_mcap(tmp_path / "g.mcap", s, compression="gzip")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_failing_writer_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rosbags.rosbag2 import Writer

    def boom(*_a: object, **_k: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Writer, "write", boom)
    with pytest.raises(OutputError, match=r"No space left on device"):
        write_rosbag2(tmp_path / "b", make_streams(n_baro=5, n_gps=2))
    assert list(tmp_path.iterdir()) == []
