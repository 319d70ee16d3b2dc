"""Log writers: a :class:`~zsb_replay.writers.streams.FlightStreams` into any container.

``write_flight(path, streams, fmt)`` dispatches to the real third-party writers (mcap,
rosbags) in :mod:`zsb_replay.writers.ros`, to :mod:`zsb_replay.writers.csv` and to the
IGC writer (aerofiles) in :mod:`zsb_replay.writers.igc`.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .streams import TRUTH_TOPIC, FlightStreams

__all__ = ["FORMATS", "TRUTH_TOPIC", "FlightStreams", "format_for_path", "write_flight"]

#: Output formats: name -> description.
FORMATS: dict[str, str] = {
    "mcap": "MCAP file, ROS 2 messages (cdr / ros2msg)",
    "mcap-ros1": "MCAP file, ROS 1 messages (ros1 / ros1msg)",
    "ros1": "ROS 1 bag (.bag)",
    "ros2": "ROS 2 bag directory, sqlite3 storage (.db3)",
    "ros2-mcap": "ROS 2 bag directory, mcap storage",
    "csv": "CSV, one row per time stamp",
    "igc": "IGC flight-recorder file (1 s B records, whole metres; no truth)",
}


def format_for_path(path: Path) -> str:
    """The format a path's suffix implies: .mcap, .bag, .csv, .igc; none = ROS 2 bag dir.

    Raises:
        ConfigError: A suffix that is none of these.
    """
    suffix = path.suffix.lower()
    by_suffix = {".mcap": "mcap", ".bag": "ros1", ".csv": "csv", ".igc": "igc", "": "ros2"}
    if suffix not in by_suffix:
        raise ConfigError(
            f"cannot tell the format from the suffix {suffix!r}; pass --format "
            f"({', '.join(FORMATS)})",
            key="--format",
        )
    return by_suffix[suffix]


def write_flight(path: Path, streams: FlightStreams, fmt: str, *, force: bool = False) -> None:
    """Write streams as a log of the given format (atomically).

    Args:
        path: Output file, or directory for the ROS 2 formats.
        streams: What to write.
        fmt: One of :data:`FORMATS`.
        force: Replace an existing output.

    Raises:
        ConfigError: Unknown format.
        OutputError: The output exists or cannot be written.
    """
    if fmt == "csv":
        from .csv import write_csv

        write_csv(path, streams, force=force)
        return
    if fmt == "igc":
        from .igc import write_igc

        write_igc(path, streams, force=force)
        return
    from . import ros

    if fmt == "mcap":
        ros.write_mcap(path, streams, encoding="cdr", force=force)
    elif fmt == "mcap-ros1":
        ros.write_mcap(path, streams, encoding="ros1", force=force)
    elif fmt == "ros1":
        ros.write_rosbag1(path, streams, force=force)
    elif fmt == "ros2":
        ros.write_rosbag2(path, streams, storage="sqlite3", force=force)
    elif fmt == "ros2-mcap":
        ros.write_rosbag2(path, streams, storage="mcap", force=force)
    else:
        raise ConfigError(
            f"unknown format {fmt!r}; use one of {', '.join(FORMATS)}", key="--format"
        )
