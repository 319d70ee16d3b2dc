"""The reader contract: options, the reader base class, the registry and channel choice.

Every log format is a :class:`LogReader` subclass registered with :func:`register_reader`
(like mcap's decoder factories: one front, formats plugged in). The front
(:func:`zsb_replay.readers.open_log`) asks each registered format whether it recognises
a path (by content first, suffix second) and opens it with the first that does.

A reader does two things:

* :meth:`LogReader.channels` lists every channel with type, encoding, count and time span
  and marks what each could be used as (``role``); this is what ``zsb-replay inspect``
  prints.
* :meth:`LogReader.read` returns a :class:`~zsb_replay.schema.SensorLog` for the chosen
  baro and GPS channels (and truth/aux channels where present), decoding column-wise.

Channel choice is shared by all formats: :func:`choose_channel`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

from ..errors import ChannelError
from ..schema import ChannelInfo, SensorLog

__all__ = [
    "CsvOptions",
    "LogReader",
    "ReadOptions",
    "choose_channel",
    "normalise_msgtype",
    "register_reader",
    "registered_readers",
    "requested_channel",
]

TimeSource = Literal["header", "log"]
ReaderEngine = Literal["auto", "fast", "library"]


@dataclass(frozen=True)
class CsvOptions:
    """How to read a CSV that does not follow the header-name convention.

    Attributes:
        columns: Role -> column, where a column is a header name or a 1-based column
            number (``"3"``). Roles: ``time``, ``date`` (joined with ``time`` when both
            are given), ``baro_alt``, ``baro_pressure``, ``gps_alt``, ``gps_var``,
            ``gps_std``, ``lat``, ``lon``, ``gps_fix``, ``h_true``, ``a_true``, ``b_true``.
        units: Role -> unit. ``time``: ``s``, ``ms``, ``us``, ``ns`` or ``iso``;
            altitudes and std: ``m`` or ``ft``; pressure: ``Pa``, ``hPa`` or ``kPa``;
            ``gps_var``: ``m2`` or ``ft2``.
        header: True/False to say whether the first row is a header; None to detect.
        delimiter: Field delimiter; None to detect (comma, semicolon, tab).
        time_format: ``strptime`` format for text times (joined ``date time`` when a date
            column is given); None for ISO 8601.
        untimed: Rows without a time stamp: ``"drop"`` them (counted), or
            ``"interpolate"`` a time by row position between their timed neighbours (for
            loggers that stamp only rows with a GPS fix).
    """

    columns: dict[str, str] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    header: bool | None = None
    delimiter: str | None = None
    time_format: str | None = None
    untimed: Literal["drop", "interpolate"] = "drop"


@dataclass(frozen=True)
class ReadOptions:
    """Options common to every reader.

    Attributes:
        baro_topic: Use this channel as the baro (topic / message name), not the automatic
            choice.
        gps_topic: Use this channel as the GPS.
        baro_field: Dotted field path holding an altitude in metres (``data``,
            ``point.z``, ``amsl``) for baro channels of a type that carries an altitude
            rather than a pressure.
        gps_field: Dotted field path holding the GPS altitude (m) for GPS channels that are
            not NavSatFix-like (no position, no covariance).
        time_source: ``header`` stamp (default) or ``log`` (receive) time.
        pressure_unit: Unit the log's pressure values are really in (``Pa``, ``hPa``,
            ``kPa``) when that is not what the message type says; None = as the type says.
            Applied downstream (in :func:`zsb_replay.align.align`), not by readers.
        csv: CSV column/unit options.
        engine: How the ROS containers (MCAP, ROS 1 and ROS 2 bags) are read. ``fast``:
            zsb-replay's own column-wise walkers only; ``library``: the ``mcap`` library and
            rosbags' ``AnyReader`` (the reference path); ``auto`` (default): the fast
            walkers, and the library engine for a file they do not handle (an unknown
            compression, a layout they do not parse). Other formats ignore it.
    """

    baro_topic: str | None = None
    gps_topic: str | None = None
    baro_field: str | None = None
    gps_field: str | None = None
    time_source: TimeSource = "header"
    pressure_unit: str | None = None
    csv: CsvOptions = field(default_factory=CsvOptions)
    engine: ReaderEngine = "auto"


class LogReader(abc.ABC):
    """One opened log of one format.

    Subclasses set :attr:`format` and implement :meth:`detect`, :meth:`channels` and
    :meth:`read`. They raise only :class:`~zsb_replay.errors.LogError` subclasses for
    problems with the log (never a library's own exception).

    Args:
        path: The log file or directory.
        options: Reading options.
    """

    format: ClassVar[str]
    #: File suffixes that suggest this format (lower case, with the dot).
    suffixes: ClassVar[tuple[str, ...]] = ()

    def __init__(self, path: Path, options: ReadOptions) -> None:
        self.path = path
        self.options = options

    @classmethod
    @abc.abstractmethod
    def detect(cls, path: Path, head: bytes) -> bool:
        """Whether this format recognises the path.

        Args:
            path: The path (file or directory).
            head: The file's first 64 bytes (empty for a directory).
        """

    @abc.abstractmethod
    def channels(self) -> list[ChannelInfo]:
        """Every channel in the log, with counts, time spans and roles."""

    @abc.abstractmethod
    def read(self) -> SensorLog:
        """Read the chosen baro and GPS channels (and truth/aux) column-wise."""

    def header(self) -> dict[str, str]:
        """Facts from the file's own header (logger, vehicle, datums), by name.

        ``{}`` where the format has none. ``zsb-replay inspect`` prints them.
        """
        return {}

    def requested(self, role: str) -> tuple[str | None, str | None]:
        """The topic and field the options name for a role (see :func:`requested_channel`)."""
        return requested_channel(self.options, role)

    def choose(self, role: str, reasons: list[str] | None = None) -> ChannelInfo:
        """The channel :meth:`read` uses for a role (``baro`` or ``gps``), with the options.

        The default is :func:`choose_channel` over :meth:`channels`; a format whose
        automatic choice differs (by message type, say) overrides this, so that what
        ``zsb-replay inspect`` shows is what a replay uses.

        Raises:
            ChannelError: No channel for the role, or a named one that is unusable.
        """
        requested, field_name = self.requested(role)
        usable = None if field_name is not None else (lambda c: c.role == role)
        return choose_channel(
            self.path, self.channels(), role, requested, usable=usable, reasons=reasons
        )


_REGISTRY: list[type[LogReader]] = []


def register_reader(cls: type[LogReader]) -> type[LogReader]:
    """Class decorator: plug a reader into the front (order of registration = priority)."""
    if cls not in _REGISTRY:
        _REGISTRY.append(cls)
    return cls


def registered_readers() -> Sequence[type[LogReader]]:
    """The registered reader classes, in priority order."""
    return tuple(_REGISTRY)


def requested_channel(options: ReadOptions, role: str) -> tuple[str | None, str | None]:
    """The topic and field the options name for a role (``baro`` or ``gps``), or None.

    Returns:
        ``(baro_topic, baro_field)`` or ``(gps_topic, gps_field)``.
    """
    if role == "baro":
        return options.baro_topic, options.baro_field
    return options.gps_topic, options.gps_field


def normalise_msgtype(msgtype: str) -> str:
    """``sensor_msgs/msg/FluidPressure`` and ``sensor_msgs/FluidPressure`` -> the latter."""
    return msgtype.replace("/msg/", "/")


def choose_channel(
    path: Path,
    channels: Sequence[ChannelInfo],
    role: str,
    requested: str | None,
    *,
    usable: Callable[[ChannelInfo], bool] | None = None,
    reasons: list[str] | None = None,
) -> ChannelInfo:
    """Pick the channel for a role (``baro`` or ``gps``), deterministically.

    With ``requested`` the channel of that topic is used (whatever its role mark, as
    long as ``usable`` accepts it). Otherwise among the channels marked with ``role``
    that have messages, the one with the most messages wins, ties broken by topic name.
    The reason is appended to ``reasons``.

    Args:
        path: The log, for error messages.
        channels: All channels of the log.
        role: ``"baro"`` or ``"gps"``.
        requested: A topic the user named, or None.
        usable: Extra check for a requested channel (for example: type is decodable).
        reasons: List the human-readable reason is appended to.

    Raises:
        ChannelError: The requested topic does not exist or is not usable, or no channel
            has the role; the message lists the channels there are.
    """
    listing = ", ".join(f"{c.topic} ({c.msgtype}, {c.count} msgs)" for c in channels) or "none"
    flag = "--baro-topic" if role == "baro" else "--gps-topic"
    if requested is not None:
        match = [c for c in channels if c.topic == requested]
        if not match:
            raise ChannelError(
                path,
                f"{role} topic {requested!r} (from {flag}) not in the log; channels: {listing}",
            )
        chosen = match[0]
        if usable is not None and not usable(chosen):
            hint = " --baro-field FIELD" if role == "baro" else " --gps-field FIELD"
            raise ChannelError(
                path,
                f"{role} topic {requested!r} has type {chosen.msgtype}, which zsb-replay does "
                f"not read as {role} by itself; name the altitude field with{hint}",
            )
        if reasons is not None:
            reasons.append(f"{role}: {chosen.topic} ({chosen.msgtype}), named with {flag}")
        return chosen
    candidates = [c for c in channels if c.role == role and c.count > 0]
    if not candidates:
        raise ChannelError(
            path,
            f"no {role} channel found; channels: {listing}. "
            f"Name one with {flag} (and --{role}-field for altitude-carrying types)",
        )
    ranked = sorted(candidates, key=lambda c: (-c.count, c.topic))
    chosen = ranked[0]
    if reasons is not None:
        if len(ranked) == 1:
            reasons.append(f"{role}: {chosen.topic} ({chosen.msgtype}), the only {role} channel")
        else:
            others = ", ".join(c.topic for c in ranked[1:])
            reasons.append(
                f"{role}: {chosen.topic} ({chosen.msgtype}) of {len(ranked)} candidates "
                f"(also {others}): most messages, ties by topic name; override with {flag}"
            )
    return chosen
