"""zsb-replay: UAV flight logs to an accurate reference height with the Zero-Scan-Back filter.

The library's front:

* :func:`zsb_replay.readers.open_log` / :func:`zsb_replay.readers.read_log`: any supported
  log to a :class:`~zsb_replay.schema.SensorLog`.
* :func:`zsb_replay.align.align`: the time-aligned baro/GPS table.
* :mod:`zsb_replay.filter`: the ZSB filter (pure numpy).
* :func:`zsb_replay.pipeline.replay` / :func:`zsb_replay.pipeline.run`: the whole job.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
