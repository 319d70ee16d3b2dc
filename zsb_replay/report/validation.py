"""The report's tuning and outage-validation content (algorithm.md §9, §10).

Both come from the output's metadata (``tuning``, ``validation``), which ``run --tune`` and
``run --validate`` store: :func:`tuning_rows` gives summary-table rows, and
:func:`plot_validation` draws the RMS error against the time into the outage for each
estimator into the axes it is handed. matplotlib is not imported here.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["ESTIMATOR_LABELS", "plot_validation", "tuning_rows"]

#: Labels of the validation's estimators.
ESTIMATOR_LABELS = {
    "zsb": "ZSB forward",
    "smooth": "ZSB smoothed",
    "kf2": "KF2",
    "kf2_smooth": "KF2 RTS (default noise)",
    "imm": "IMM",
    "offset": "interpolated offset (baseline)",
}


def _num(value: Any, fmt: str) -> str:
    if isinstance(value, int | float) and math.isfinite(value):
        return format(value, fmt)
    return "-"


def tuning_rows(meta: dict[str, Any]) -> list[tuple[str, str]]:
    """Summary rows for the tuning and the validation in a replay's metadata (may be [])."""
    rows: list[tuple[str, str]] = []
    tuning = meta.get("tuning")
    if isinstance(tuning, dict) and isinstance(tuning.get("theta"), dict):
        th = tuning["theta"]
        rows.append(
            (
                f"Tuning ({tuning.get('method', '?')}, chose {tuning.get('choice', '?')})",
                f"q_b x{_num(th.get('q_b_scale'), '.3g')}, q_a x{_num(th.get('q_a_scale'), '.3g')}"
                f", GPS variance x{_num(th.get('gps_scale'), '.3g')}, tau "
                f"{_num(th.get('gps_tau_s'), '.3g')} s, share {_num(th.get('gps_share'), '.2f')}, "
                f"delay {_num(th.get('gps_delay_s'), '.2f')} s; log-likelihood "
                f"{_num(tuning.get('loglik'), '.1f')} (default "
                f"{_num(tuning.get('loglik_default'), '.1f')}); cross-validation RMS "
                f"{_num(tuning.get('cv_rms_m'), '.2f')} m (default "
                f"{_num(tuning.get('cv_rms_default_m'), '.2f')} m)",
            )
        )
    validation = meta.get("validation")
    if isinstance(validation, dict) and isinstance(validation.get("estimators"), dict):
        parts = []
        for name, score in validation["estimators"].items():
            if not isinstance(score, dict):
                continue
            text = f"{ESTIMATOR_LABELS.get(name, name)} {_num(score.get('rms_m'), '.2f')} m"
            cover = score.get("cover_2sigma")
            if isinstance(cover, int | float):
                text += f" ({100.0 * cover:.1f} % in \u00b12\u03c3)"
            parts.append(text)
        rows.append(
            (
                f"Outage validation ({validation.get('windows')} x "
                f"{_num(validation.get('window_s'), 'g')} s)",
                "RMS inside the outages: " + "; ".join(parts),
            )
        )
    return rows


def plot_validation(ax: Axes, validation: dict[str, Any]) -> None:
    """RMS of height - withheld GPS against the time into the outage, per estimator.

    Args:
        ax: Axes to draw into.
        validation: The ``validation`` object of a replay's metadata.
    """
    estimators = validation.get("estimators", {})
    for i, (name, score) in enumerate(estimators.items()):
        if not isinstance(score, dict):
            continue
        t = [float(x) for x in score.get("curve_t_s", [])]
        y = [math.nan if v is None else float(v) for v in score.get("curve_rms_m", [])]
        if not t or len(t) != len(y):
            continue
        baseline = name == "offset"
        label = f"{ESTIMATOR_LABELS.get(name, name)}: {_num(score.get('rms_m'), '.2f')} m"
        ax.plot(
            t, y, marker=".", lw=1.2, label=label, ls="--" if baseline else "-",
            color="k" if baseline else f"C{i}",
        )  # fmt: skip
    ax.set_xlabel("time into the outage (s)", fontsize=9)
    ax.set_ylabel("RMS of height \u2212 withheld GPS (m)", fontsize=9)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=7, loc="upper left")
