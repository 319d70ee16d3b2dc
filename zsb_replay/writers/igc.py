"""Write a :class:`~zsb_replay.writers.streams.FlightStreams` as an IGC file (aerofiles).

An IGC file has one B record per fix, whole seconds of UTC time of day, and both
altitudes in whole metres. The records are written with aerofiles' ``igc.Writer``:

* the header: the ``A`` record (manufacturer ``XZS``, logger ``SIM``), ``HFDTE`` (the
  date of the first record), ``HFFTY``, ``HFGPS``, ``HFPRS``, ``HFALGALTGPS:GEO`` and
  ``HFALPALTPRESSURE:ISA``, and the I record declaring ``FXA`` (3 bytes) and ``SIU``
  (2 bytes);
* one B record per whole second that has a GPS message (the first message of that
  second): validity ``A`` for a fix and ``V`` otherwise, the pressure altitude of the
  baro pressure interpolated to that second (:func:`zsb_replay.isa.isa_altitude_m`, the
  standard atmosphere), the GNSS altitude (0 without a fix), FXA the inverse of the
  reader's mapping (FXA = 2 sigma_v / 1.5, from the fix's vertical variance; 999 when it
  has none) and SIU 9 (0 without a fix).

The truth is not written: an IGC file has no place for it. Times after midnight UTC
simply continue the time of day from 000000, as flight recorders do. Written atomically.
"""

from __future__ import annotations

import datetime as dt
import io
from pathlib import Path

import numpy as np

from ..atomic import atomic_output
from ..errors import ConfigError
from ..isa import isa_altitude_m
from .streams import FlightStreams

__all__ = ["write_igc"]

_FXA_UNKNOWN = 999
_SIU_FIX = 9


def write_igc(path: Path, streams: FlightStreams, *, force: bool = False) -> None:
    """Write the streams as an IGC file.

    Args:
        path: Output file (``.igc``).
        streams: What to write (baro pressure, GPS fixes; the truth is dropped).
        force: Replace an existing output.

    Raises:
        ConfigError: An altitude beyond the 5 characters of an IGC field.
        OutputError: The output exists or cannot be written.
    """
    from aerofiles.igc import Writer

    sec = np.floor_divide(streams.gps_t_ns, 1_000_000_000)
    order = np.argsort(sec, kind="stable")
    sec_sorted = sec[order]
    keep = order[np.r_[True, sec_sorted[1:] != sec_sorted[:-1]]] if sec.shape[0] else order
    t_s = sec[keep]
    b_t = streams.baro_t_ns
    rel = (t_s * 1_000_000_000 - b_t[0]).astype(np.float64)
    pressure = np.interp(rel, (b_t - b_t[0]).astype(np.float64), streams.baro_pressure_pa)
    p_alt = np.rint(isa_altitude_m(pressure)).astype(np.int64)
    fix = streams.gps_fix_ok[keep] & np.isfinite(streams.gps_alt_m[keep])
    g_alt = np.where(fix, np.rint(np.nan_to_num(streams.gps_alt_m[keep])), 0).astype(np.int64)
    var = streams.gps_var_m2[keep]
    fxa = np.where(
        fix & np.isfinite(var) & (var > 0),
        np.clip(np.rint(2.0 * np.sqrt(np.abs(var)) / 1.5), 1, 998),
        _FXA_UNKNOWN,
    ).astype(np.int64)
    if np.any(np.abs(p_alt) > 99_999) or np.any(np.abs(g_alt) > 99_999):
        raise ConfigError("an altitude does not fit the 5 characters of an IGC B record")
    lat = streams.gps_lat_deg[keep]
    lon = streams.gps_lon_deg[keep]

    start = dt.datetime.fromtimestamp(int(t_s[0]), tz=dt.UTC)
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.write_headers(
        {
            "manufacturer_code": "XZS",
            "logger_id": "SIM",
            "date": start.date(),
            "logger_type": "zsb-replay,simulate",
            "gps_receiver": "simulated",
            "pressure_sensor": "simulated",
        }
    )
    writer.write_fr_header("ALG", "GEO", subtype_long="ALTGPS")
    writer.write_fr_header("ALP", "ISA", subtype_long="ALTPRESSURE")
    writer.write_fix_extensions([("FXA", 3), ("SIU", 2)])
    for i in range(t_s.shape[0]):  # one B record per second: aerofiles writes line by line
        when = dt.datetime.fromtimestamp(int(t_s[i]), tz=dt.UTC).time()
        ok = bool(fix[i])
        writer.write_fix(
            when,
            latitude=float(lat[i]) if np.isfinite(lat[i]) else None,
            longitude=float(lon[i]) if np.isfinite(lon[i]) else None,
            valid=ok,
            pressure_alt=int(p_alt[i]),
            gps_alt=int(g_alt[i]),
            extensions=[int(fxa[i]), _SIU_FIX if ok else 0],
        )
    with atomic_output(path, force=force) as tmp:
        tmp.write_bytes(buf.getvalue())
