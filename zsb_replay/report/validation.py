"""The report's tuning and outage-validation content (algorithm.md §9, §10).

Both come from the output's metadata (``tuning``, ``validation``), which ``run --tune`` and
``run --validate`` store: :func:`tuning_rows` gives summary-table rows, and
:func:`plot_validation` draws the RMS error against the time into the outage for each
estimator into the axes it is handed. matplotlib is not imported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..filter.tune import speed_term_text

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "ESTIMATOR_LABELS",
    "ValidationCurve",
    "plot_validation",
    "tuning_rows",
    "validation_curves",
]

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


@dataclass(frozen=True)
class ValidationCurve:
    """One estimator's curve of RMS against the time into the outage, ready to draw.

    Attributes:
        index: The estimator's position in the validation (its colour).
        label: The estimator's label.
        rms_text: Its RMS inside the outages (m, two decimals), "-" when absent.
        t_s: Centres of the time-into-outage bins (s).
        rms_m: RMS per bin (m), NaN where empty.
        baseline: Whether it is the interpolated-offset baseline (drawn dashed, black).
    """

    index: int
    label: str
    rms_text: str
    t_s: list[float]
    rms_m: list[float]
    baseline: bool


def validation_curves(validation: dict[str, Any]) -> list[ValidationCurve]:
    """The drawable curves of a replay's ``validation`` metadata (malformed entries skipped).

    Both report forms (the PDF's matplotlib figure and the HTML's Bokeh one) draw these.
    """
    curves = []
    estimators = validation.get("estimators", {})
    for i, (name, score) in enumerate(estimators.items()):
        if not isinstance(score, dict):
            continue
        t = [float(x) for x in score.get("curve_t_s", [])]
        y = [math.nan if v is None else float(v) for v in score.get("curve_rms_m", [])]
        if not t or len(t) != len(y):
            continue
        label = ESTIMATOR_LABELS.get(name, name)
        rms_text = _num(score.get("rms_m"), ".2f")
        curves.append(ValidationCurve(i, label, rms_text, t, y, name == "offset"))
    return curves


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
                f"delay {_num(th.get('gps_delay_s'), '.2f')} s"
                f"{speed_term_text(th.get('speed_term_s2_per_m'))}; log-likelihood "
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
    for c in validation_curves(validation):
        ax.plot(
            c.t_s, c.rms_m, marker=".", lw=1.2, label=f"{c.label}: {c.rms_text} m",
            ls="--" if c.baseline else "-",
            color="k" if c.baseline else f"C{c.index}",
        )  # fmt: skip
    ax.set_xlabel("time into the outage (s)", fontsize=9)
    ax.set_ylabel("RMS of height \u2212 withheld GPS (m)", fontsize=9)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=7, loc="upper left")
