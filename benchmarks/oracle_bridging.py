"""How well an oracle that sees the withheld GPS bridges the outages `validate` cuts in.

    python benchmarks/oracle_bridging.py LOG [LOG ...] [--windows 5] [--window-s 900]

For each log: the same windows and withheld fixes as ``zsb-replay validate LOG --windows K
--window-s W`` (the longest segment, the defaults' GPS variance and delay), the interpolated
offset's RMS against the withheld GPS, and the RMS left by least-squares fits of the withheld
(GPS - baro) per window on [1, t], [1, t, baro height], [1, t, t^2, baro height] and
[1, t, baro height, baro vertical rate]: a bias that is a line (or a quadratic) in time,
with and without a scale factor on the baro height, and with a GPS delay (the rate's
coefficient is minus the delay, fitted per window as tuning fits one per flight), and with
the baro's speed term as well (the squared ground speed's coefficient, c of c V^2). The fits see the answer, so no estimator of the baro's error (a bias and a scale
factor) that does not see it can be expected below them: they bound what bridging can
reach against GPS that has its own error. Prints one line per log and the mean of the
ratios to the offset.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from zsb_replay.config import Config
from zsb_replay.filter.outage import offset_baseline
from zsb_replay.pipeline import default_theta, longest_segment, make_params, tune_data
from zsb_replay.validate import cut_windows, read_flight

FITS = {
    "line": ("t",),
    "line + scale": ("t", "z"),
    "quadratic + scale": ("t", "t2", "z"),
    "line + scale + delay": ("t", "z", "v"),
    "line + scale + delay + speed": ("t", "z", "v", "s"),
}


def bridging_floor(path: str, count: int, width_s: float) -> dict[str, float]:
    """RMS (m) of the offset baseline and of each oracle fit inside the windows."""
    config = Config()
    flight = longest_segment(read_flight(path, config))
    data = tune_data(flight, config)
    base = data.series(default_theta(config, make_params(config, flight.h0_m)))
    windows, held = cut_windows(base, count, width_s, path)
    offset = offset_baseline(base, windows, ~held)
    diff = base.z_ref_m - base.z_baro_m
    errors: dict[str, list[np.ndarray]] = {"offset": [], **{k: [] for k in FITS}}
    for lo, hi in windows:
        m = held & (base.t_s >= lo) & (base.t_s < hi)
        t = (base.t_s[m] - base.t_s[m].mean()) / width_s
        z = base.z_baro_m[m] - base.z_baro_m[m].mean()
        # The baro's vertical rate (m/s): its coefficient is minus a delay of the GPS.
        at = base.t_s[m]
        v = 0.5 * (
            np.interp(at + 1.0, data.row_t_s, data.row_baro_m)
            - np.interp(at - 1.0, data.row_t_s, data.row_baro_m)
        )
        # The squared ground speed ((m/s)^2): its coefficient is the baro's speed term.
        cols = {"t": t, "t2": t * t, "z": z, "v": v, "s": data.speed2_m2_s2[m]}
        errors["offset"].append(offset[m] - base.z_ref_m[m])
        for name, terms in FITS.items():
            x = np.column_stack([np.ones_like(t), *(cols[c] for c in terms)])
            coef, *_ = np.linalg.lstsq(x, diff[m], rcond=None)
            errors[name].append(x @ coef - diff[m])
    return {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in errors.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("logs", nargs="+")
    parser.add_argument("--windows", type=int, default=5)
    parser.add_argument("--window-s", type=float, default=900.0)
    args = parser.parse_args(argv)
    ratios: dict[str, list[float]] = {k: [] for k in FITS}
    for path in args.logs:
        rms = bridging_floor(path, args.windows, args.window_s)
        parts = [f"offset {rms['offset']:.2f} m"]
        for name in FITS:
            ratio = rms[name] / rms["offset"]
            ratios[name].append(ratio)
            parts.append(f"{name} {rms[name]:.2f} m ({ratio:.2f}x)")
        print(f"{path}: " + ", ".join(parts))
    print(
        "mean ratio to the offset: "
        + ", ".join(f"{k} {np.mean(v):.2f}x" for k, v in ratios.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
