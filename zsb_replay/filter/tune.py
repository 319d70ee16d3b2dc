"""Learning a flight's noise levels and GPS delay from the log itself (algorithm.md §9, §10).

One file on purpose: the two objectives, the optimiser and the methods that combine them,
all over one theta.

theta = (q_b scale, q_a scale, GPS noise scale, tau, correlated share, GPS delay):

* the scales multiply both parts of the configured random-walk intensities
  (``q_b_per_s`` and ``q_b_per_m``; ``q_a_per_s`` and ``q_a_per_m``) and every fix's R_ref;
* tau and the share are ``gps_tau_s`` and ``gps_share`` of §8;
* the delay is the GPS altitude latency (s): a fix stamped t measured the height at
  t - delay, so the baro is taken there;
* the speed term c (s^2/m) is a static-pressure error that grows with the square of the
  speed (a cockpit's or a logger case's pressure): c V^2 is added to the baro, V the
  ground speed from the fixes' positions. Like the delay it is measured by a regression
  (:func:`speed_estimate`), not searched.

Two objectives, both computed by running the filter (:func:`run_zsb_filter`, so a compiled
kernel speeds them up):

* :func:`log_likelihood`: the prediction-error log-likelihood, the sum over fixes of the
  log predictive density log sum_i pi_i N(r_i; S_i) (a gated fix counts with the collapsed
  prior's Gaussian density, so every theta is scored on every fix);
* :func:`cv_rms`: internal outage cross-validation: windows inside the data are withheld
  and the RMS of the smoothed height against their GPS is the score (§10 applied to the
  data the replay has).

:func:`compass_search` is the bounded optimiser (a pattern search over the box in
log space: polls +-step along each coordinate, moves to the first improvement, halves the
step when none improves). :func:`tune` runs one of the methods of :data:`METHODS`:

* ``"ml"``: the maximum-likelihood theta;
* ``"cv"``: the theta that bridges the internal windows best (pattern search on cv_rms);
* ``"ml-cv"``: the cross-validated choice among the defaults, the ML fit and their
  midpoint in log space (another than the default only when it bridges 5 % better, or
  when the default's NIS mean is outside NIS_BAND: it does not fit the log).

For speed the tuning runs on at most ``max_fixes`` fixes (every k-th, distances summed);
the noise levels are per second, per metre and per fix, so they carry over to the full
fix rate up to the white share of the GPS noise.

This module imports only numpy and the standard library.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import InitVar, dataclass, field

import numpy as np

from .dispatch import run_zsb_filter
from .outage import FixSeries, bridge_heights, window_mask
from .zsb import F64, NIS_BAND, FixInputs, ZsbParams, nis_mean

__all__ = [
    "METHODS",
    "THETA_BOUNDS",
    "DelayEstimate",
    "Moments",
    "SearchResult",
    "SpeedEstimate",
    "Theta",
    "TuneData",
    "TuneResult",
    "apply_theta",
    "compass_search",
    "cv_rms",
    "cv_rms_folds",
    "cv_windows",
    "delay_estimate",
    "delay_resolvable",
    "delay_start",
    "fit_moments",
    "likelihood_and_nis",
    "log_likelihood",
    "moment_theta",
    "speed_estimate",
    "speed_squared",
    "speed_term_text",
    "theta_text",
    "tune",
]

#: Tuning methods.
METHODS = ("ml", "cv", "ml-cv")

_LOG_2PI = math.log(2.0 * math.pi)

#: Bounds of each theta component; the first three and tau are searched in log space.
THETA_BOUNDS: dict[str, tuple[float, float]] = {
    "q_b_scale": (1.0e-2, 1.0e2),
    "q_a_scale": (1.0e-3, 1.0e3),
    "gps_scale": (1.0e-2, 1.0e3),
    "gps_tau_s": (5.0, 1800.0),
    "gps_share": (0.0, 0.95),
    "gps_delay_s": (-3.0, 2.0),
}
_LOG_NAMES = ("q_b_scale", "q_a_scale", "gps_scale", "gps_tau_s")
_AT_BOUND = 1e-9  # unit coordinates this close to 0 or 1 are on a bound

#: The GPS delay is fitted only when the baro's median sample interval is at most this (s).
#: A shift shorter than the baro's sample interval can only be applied by interpolating
#: the baro between its samples, and on a sparse baro (1 s or 4 s IGC records, slow CSV
#: loggers) that interpolation error is larger than the latency it corrects: on the 3-hour
#: glider flight (4 s records) a -0.25 s shift raised the likelihood by 80 and the 900 s
#: outage error from 4.40 to 4.65 m (README, "Tuning").
MAX_DELAY_BARO_INTERVAL_S = 0.5


@dataclass(frozen=True)
class Theta:
    """The tuned quantities (see the module docstring).

    Attributes:
        q_b_scale: Factor on q_b_per_s and q_b_per_m.
        q_a_scale: Factor on q_a_per_s and q_a_per_m.
        gps_scale: Factor on every fix's GPS variance R_ref.
        gps_tau_s: Time constant of the correlated GPS error (s).
        gps_share: Correlated share of the GPS variance, in [0, 1).
        gps_delay_s: GPS altitude latency (s).
        speed_term_s2_per_m: c of the baro's speed term c V^2 (m per (m/s)^2).
    """

    q_b_scale: float = 1.0
    q_a_scale: float = 1.0
    gps_scale: float = 1.0
    gps_tau_s: float = 60.0
    gps_share: float = 0.5
    gps_delay_s: float = 0.0
    speed_term_s2_per_m: float = 0.0

    def to_unit(self, names: Sequence[str]) -> F64:
        """The named components mapped onto [0, 1] over their bounds (log where logged)."""
        return np.array([_to_unit(n, float(getattr(self, n))) for n in names])

    def with_unit(self, names: Sequence[str], u: F64) -> Theta:
        """A copy with the named components set from unit coordinates."""
        return dataclasses.replace(
            self, **{n: _from_unit(n, float(x)) for n, x in zip(names, u, strict=True)}
        )

    def to_dict(self) -> dict[str, float]:
        """The components by name."""
        return dataclasses.asdict(self)


def theta_text(theta: Theta) -> str:
    """Theta in one line, as the success line and ``validate`` print it."""
    return (
        f"q_b x{theta.q_b_scale:.3g}, q_a x{theta.q_a_scale:.3g}, "
        f"GPS var x{theta.gps_scale:.3g}, tau {theta.gps_tau_s:.3g} s, "
        f"share {theta.gps_share:.2f}, delay {theta.gps_delay_s:.2f} s"
        + speed_term_text(theta.speed_term_s2_per_m)
    )


def speed_term_text(speed_term_s2_per_m: float | None) -> str:
    """``, speed term c V^2 with c = ... s^2/m`` where tuning applied one, else ""."""
    if not speed_term_s2_per_m:
        return ""
    return f", speed term c V^2 with c = {speed_term_s2_per_m:.3g} s^2/m"


def _to_unit(name: str, value: float) -> float:
    lo, hi = THETA_BOUNDS[name]
    value = min(max(value, lo), hi)
    if name in _LOG_NAMES:
        return (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (value - lo) / (hi - lo)


def _from_unit(name: str, u: float) -> float:
    lo, hi = THETA_BOUNDS[name]
    u = min(max(u, 0.0), 1.0)
    if name in _LOG_NAMES:
        return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
    return lo + u * (hi - lo)


@dataclass(frozen=True, eq=False)
class TuneData:
    """What tuning needs of a flight (pure arrays).

    Attributes:
        row_t_s: Baro sample times (s), ascending.
        row_baro_m: Baro altitude on the filter's datum (m).
        fix_t_s: Fix times (s) as aligned with ``base_delay_s``, ascending.
        fix_gps_m: GPS altitude (m).
        fix_var_m2: GPS variance R_ref as aligned (m^2).
        fix_dl_m: Horizontal distance since the previous fix (m).
        base_delay_s: The GPS delay the fix times were aligned with (s).
        smooth_baro_m: The baro's centred 1 s running mean (m), derived: the baro that
            :meth:`series` interpolates to shifted times.
        speed2_m2_s2: The squared ground speed at the fixes ((m/s)^2), derived
            (:func:`speed_squared`).
    """

    row_t_s: F64
    row_baro_m: F64
    fix_t_s: F64
    fix_gps_m: F64
    fix_var_m2: F64
    fix_dl_m: F64
    base_delay_s: float = 0.0
    smoothed: InitVar[F64 | None] = None
    speed2: InitVar[F64 | None] = None

    smooth_baro_m: F64 = field(init=False, repr=False)
    speed2_m2_s2: F64 = field(init=False, repr=False)

    def __post_init__(self, smoothed: F64 | None, speed2: F64 | None) -> None:
        # The baro's centred 1 s running mean (m): interpolating the raw samples to shifted
        # times would change the baro noise with the shift's phase (half the variance
        # midway between two samples), which makes the likelihood ripple in the delay.
        # ``smoothed``: that of the same rows, already computed (by :meth:`decimated`).
        if smoothed is None:
            smoothed = _running_mean(self.row_t_s, self.row_baro_m, 1.0)
        object.__setattr__(self, "smooth_baro_m", smoothed)
        # ``speed2``: that of the same fixes before decimation (summed distances over longer
        # intervals would smooth it differently).
        if speed2 is None:
            speed2 = speed_squared(self.fix_t_s, self.fix_dl_m)
        object.__setattr__(self, "speed2_m2_s2", speed2)

    def series(self, theta: Theta) -> FixSeries:
        """The fixes under theta: baro at the delayed time, R_ref scaled."""
        t = self.fix_t_s + (self.base_delay_s - theta.gps_delay_s)
        t = np.clip(t, self.row_t_s[0], self.row_t_s[-1])
        baro = np.interp(t, self.row_t_s, self.smooth_baro_m)
        if theta.speed_term_s2_per_m != 0.0:
            baro = baro + theta.speed_term_s2_per_m * self.speed2_m2_s2
        return FixSeries(
            self.fix_t_s, baro, self.fix_gps_m, self.fix_var_m2 * theta.gps_scale, self.fix_dl_m
        )

    def decimated(self, max_fixes: int, keep: np.ndarray | None = None) -> TuneData:
        """At most ``max_fixes`` fixes (every k-th of those in ``keep``), dl summed."""
        idx = np.arange(self.fix_t_s.size) if keep is None else np.flatnonzero(keep)
        step = max(1, math.ceil(idx.size / max(max_fixes, 1)))
        idx = idx[::step]
        cum = np.cumsum(self.fix_dl_m)
        dl = np.zeros(idx.size)
        if idx.size:
            dl[1:] = np.diff(cum[idx])
        return TuneData(
            self.row_t_s, self.row_baro_m, self.fix_t_s[idx], self.fix_gps_m[idx],
            self.fix_var_m2[idx], dl, self.base_delay_s, self.smooth_baro_m,
            self.speed2_m2_s2[idx],
        )  # fmt: skip


def apply_theta(params: ZsbParams, theta: Theta, base: ZsbParams | None = None) -> ZsbParams:
    """Filter parameters under theta: ``base``'s intensities scaled, tau and share set.

    Args:
        params: The parameters to change.
        theta: The tuned quantities (the delay, GPS scale and speed term act on the data,
            not here).
        base: Whose q values the scales multiply (default ``params``).
    """
    ref = base or params
    return dataclasses.replace(
        params,
        q_b_per_s=ref.q_b_per_s * theta.q_b_scale,
        q_b_per_m=ref.q_b_per_m * theta.q_b_scale,
        q_a_per_s=ref.q_a_per_s * theta.q_a_scale,
        q_a_per_m=ref.q_a_per_m * theta.q_a_scale,
        gps_tau_s=theta.gps_tau_s,
        gps_share=min(theta.gps_share, 0.999),
    )


def log_likelihood(params: ZsbParams, fixes: FixInputs, kernel: str = "auto") -> float:
    """The prediction-error log-likelihood of the fixes under params (§9).

    The sum over fixes of log sum_i pi_i N(r_i; S_i); a gated fix counts with the
    collapsed prior's density N(r; S), so a theta that gates more fixes is not favoured.
    The first fix (which only initialises the bias) is left out.
    """
    return likelihood_and_nis(params, fixes, kernel)[0]


def likelihood_and_nis(
    params: ZsbParams, fixes: FixInputs, kernel: str = "auto"
) -> tuple[float, float]:
    """:func:`log_likelihood` and the NIS mean of the used fixes, from one filter run.

    Returns:
        (log-likelihood, NIS mean; NaN below NIS_MIN_FIXES used fixes).
    """
    out = run_zsb_filter(params, fixes, kernel)
    if out.loglik is None:
        raise ValueError("log_likelihood needs the moving form (its output carries loglik)")
    ll = np.array(out.loglik, dtype=np.float64, copy=True)
    gated = np.zeros(ll.size, dtype=bool) if out.gated is None else out.gated
    r, s = out.innovation_m, out.innovation_var_m2
    ll[gated] = -0.5 * (_LOG_2PI + np.log(s[gated]) + r[gated] ** 2 / s[gated])
    used = ~gated
    used[0] = False
    return float(np.sum(ll[1:])), nis_mean(r * r / s, used)[0]


def cv_windows(
    t_s: F64, count: int, width_s: float, fold: int = 0, folds: int = 1
) -> list[tuple[float, float]]:
    """Internal cross-validation windows, centred on fix-count quantiles of the data.

    With one fold the windows are centred at the times of the fixes at (i + 1) / (count + 1)
    of the fix count, so they fall where the data are (not in outages the data already
    have); fold f of F shifts every centre by (f - (F - 1) / 2) / F of that spacing, so the
    folds' windows interleave. The width shrinks to at most a third of the spacing of the
    centres.

    Args:
        t_s: (n,) fix times (s), ascending.
        count: Windows per fold.
        width_s: Window length (s), before shrinking.
        fold: Which fold, 0 <= fold < folds.
        folds: Number of folds.

    Returns:
        (start, end) times (s) of the fold's windows; empty for fewer than 4 fixes.
    """
    n = t_s.size
    if n < 4 or count < 1:
        return []
    shift = (fold - (folds - 1) / 2.0) / folds
    q = (np.arange(count) + 1.0 + shift) / (count + 1.0)
    centres = t_s[np.clip((q * (n - 1)).astype(np.int64), 0, n - 1)]
    spacing = float(t_s[-1] - t_s[0]) / (count + 1)
    w = min(width_s, spacing / 1.5)
    return [(float(c - w / 2), float(c + w / 2)) for c in centres]


def cv_rms(
    params: ZsbParams,
    series: FixSeries,
    windows: Sequence[tuple[float, float]],
    kernel: str = "auto",
) -> float:
    """RMS (m) of the smoothed height against the GPS of the fixes withheld in windows."""
    return cv_rms_folds(params, series, [windows], kernel)


def cv_rms_folds(
    params: ZsbParams,
    series: FixSeries,
    folds: Sequence[Sequence[tuple[float, float]]],
    kernel: str = "auto",
) -> float:
    """The RMS (m) of :func:`cv_rms` pooled over folds: one filter run per fold.

    Each fold's windows are withheld together; the withheld fixes of every fold are
    pooled. NaN when no fold withholds a fix (or a fold withholds them all).
    """
    squares: list[F64] = []
    for windows in folds:
        held = window_mask(series.t_s, windows)
        if not np.any(held) or np.all(held):
            continue
        h, _ = bridge_heights(params, series, ~held, ("smooth",), kernel=kernel)["smooth"]
        err = h[held] - series.z_ref_m[held]
        squares.append(err[np.isfinite(err)] ** 2)
    pooled = np.concatenate(squares) if squares else np.zeros(0)
    return float(np.sqrt(np.mean(pooled))) if pooled.size else math.nan


def delay_resolvable(row_t_s: F64, max_interval_s: float = MAX_DELAY_BARO_INTERVAL_S) -> bool:
    """Whether a GPS delay can be fitted: the baro's median sample interval is short enough.

    Args:
        row_t_s: Baro sample times (s), ascending.
        max_interval_s: Longest median interval (s) at which the delay is fitted.

    Returns:
        True when there are at least two samples and their median interval is at most
        ``max_interval_s``.
    """
    if row_t_s.size < 2:
        return False
    return bool(float(np.median(np.diff(row_t_s))) <= max_interval_s)


def _rate_and_difference(data: TuneData, delay_s: float) -> tuple[F64, F64]:
    """The baro's vertical rate v and the GPS-minus-baro difference y at the fixes (m/s, m).

    Both high-passed (their 300 s running means removed), the baro taken at ``delay_s``.
    """
    t = data.fix_t_s
    at = np.clip(t + (data.base_delay_s - delay_s), data.row_t_s[0], data.row_t_s[-1])
    baro = np.interp(at, data.row_t_s, data.row_baro_m)
    ahead = np.interp(at + 1.0, data.row_t_s, data.row_baro_m)
    behind = np.interp(at - 1.0, data.row_t_s, data.row_baro_m)
    return _high_pass(t, 0.5 * (ahead - behind)), _high_pass(t, data.fix_gps_m - baro)


def delay_start(
    data: TuneData,
    lo_s: float = THETA_BOUNDS["gps_delay_s"][0],
    hi_s: float = THETA_BOUNDS["gps_delay_s"][1],
) -> float:
    """A start value of the GPS delay from the baro and GPS vertical motion (s).

    A GPS delayed by d reads H(t - d) ~ H(t) - v(t) d, so the GPS-minus-baro difference
    is correlated with the baro's vertical rate v: d = -sum(y v) / sum(v^2), with y and v
    high-passed (their 300 s running means removed, which also removes the bias and the
    slow scale-factor term). Two passes (the second at the first's delay), clipped to
    [lo_s, hi_s]. Returns ``base_delay_s`` when the flight is level (the rate's RMS is
    below 0.2 m/s) or has fewer than 20 fixes.
    """
    if data.fix_t_s.size < 20:
        return data.base_delay_s
    delay = data.base_delay_s
    for _ in range(2):
        v, y = _rate_and_difference(data, delay)
        vv = float(np.sum(v * v))
        if not vv > 0.0 or math.sqrt(vv / v.size) < MIN_DELAY_RATE_M_S:
            return data.base_delay_s
        delay = min(max(delay - float(np.sum(y * v)) / vv, lo_s), hi_s)
    return delay


#: A flight (or block) whose high-passed baro rate has an RMS below this (m/s) says
#: nothing about the delay.
MIN_DELAY_RATE_M_S = 0.2
#: The delay's standard error comes from blocks of this length (s)...
DELAY_BLOCK_S = 300.0
#: ...of which at least this many must show vertical motion...
DELAY_MIN_BLOCKS = 4
#: ...and the delay (or the speed term) is a candidate when it differs from the configured
#: one (from 0) by this many standard errors: the usual 95 % screen. Whether it is then
#: applied is the internal outages' to say (``cv_margin``); at 3 errors the speed term of
#: one real glider (2.3 errors) never reached them (README, "Tuning").
DELAY_SIGNIFICANCE = 2.0


@dataclass(frozen=True)
class DelayEstimate:
    """The GPS delay the vertical rates show (:func:`delay_estimate`).

    Attributes:
        delay_s: The regression's delay (:func:`delay_start`), s.
        stderr_s: Its standard error from the spread of the blocks' own delays (s); NaN
            with fewer than :data:`DELAY_MIN_BLOCKS` blocks.
        blocks: Blocks of :data:`DELAY_BLOCK_S` with vertical motion.
        base_s: The delay the fixes were aligned with (the configured one), s.
    """

    delay_s: float
    stderr_s: float
    blocks: int
    base_s: float

    @property
    def significant(self) -> bool:
        """Whether the delay differs from ``base_s`` by :data:`DELAY_SIGNIFICANCE` errors."""
        return _significant(self.delay_s - self.base_s, self.stderr_s, self.blocks)


def _significant(offset: float, stderr: float, blocks: int) -> bool:
    """Whether ``offset`` is :data:`DELAY_SIGNIFICANCE` standard errors from 0.

    The error must come from at least :data:`DELAY_MIN_BLOCKS` blocks. The one screen of
    the delay and the speed term.
    """
    if blocks < DELAY_MIN_BLOCKS or not math.isfinite(stderr):
        return False
    return abs(offset) >= DELAY_SIGNIFICANCE * stderr


def delay_estimate(
    data: TuneData,
    lo_s: float = THETA_BOUNDS["gps_delay_s"][0],
    hi_s: float = THETA_BOUNDS["gps_delay_s"][1],
) -> DelayEstimate:
    """The GPS delay the vertical rates show, and how sure it is (s).

    The delay is :func:`delay_start`'s. At that delay the flight is cut into blocks of
    :data:`DELAY_BLOCK_S`; each block with at least 5 fixes and a rate RMS of
    :data:`MIN_DELAY_RATE_M_S` gives its own correction -sum(y v) / sum(v^2), and the
    standard error is their standard deviation over the square root of their number.
    The regression is a property of the log, not of the noise levels, so one estimate
    serves every candidate theta: a logger that filters its baro (a baro lagging by
    1.6 s reads as a GPS delay of -1.6 s) is corrected whatever noise levels win.
    """
    delay = delay_start(data, lo_s, hi_s)
    t = data.fix_t_s
    if t.size < 20:
        return DelayEstimate(delay, math.nan, 0, data.base_delay_s)
    v, y = _rate_and_difference(data, delay)
    stderr, blocks = _block_spread(t, v, -y, MIN_DELAY_RATE_M_S)
    return DelayEstimate(delay, stderr, blocks, data.base_delay_s)


def _block_spread(t_s: F64, x: F64, r: F64, min_rms: float) -> tuple[float, int]:
    """The standard error of a regression slope from its spread over blocks.

    Each block of :data:`DELAY_BLOCK_S` with at least 5 fixes and an RMS of x of at least
    ``min_rms`` gives its own slope sum(r x) / sum(x^2); the standard error is their
    standard deviation over the square root of their number (NaN with fewer than
    :data:`DELAY_MIN_BLOCKS`).

    Returns:
        (the standard error, the blocks that counted).
    """
    block = np.floor((t_s - t_s[0]) / DELAY_BLOCK_S).astype(np.int64)
    xx = np.bincount(block, weights=x * x)
    rx = np.bincount(block, weights=r * x)
    n = np.bincount(block)
    moving = (n >= 5) & (xx > 0.0)
    moving[moving] &= np.sqrt(xx[moving] / n[moving]) >= min_rms
    own = rx[moving] / xx[moving]
    blocks = int(own.size)
    if blocks < DELAY_MIN_BLOCKS:
        return math.nan, blocks
    return float(np.std(own, ddof=1)) / math.sqrt(blocks), blocks


#: The ground speed's running mean over this span (s) before it is squared (position
#: noise, and a circling glider's ground speed swinging with the wind).
SPEED_SMOOTH_S = 20.0
#: A flight (or block) whose high-passed squared speed has an RMS below this ((m/s)^2)
#: says nothing about a speed term.
MIN_SPEED2_RMS_M2_S2 = 20.0


def speed_squared(fix_t_s: F64, fix_dl_m: F64) -> F64:
    """The squared ground speed at each fix ((m/s)^2).

    The speed into each fix (its horizontal distance from the previous one over the time
    between them; the first fix takes the second's), its :data:`SPEED_SMOOTH_S` running
    mean, squared. Zero with fewer than two fixes or without positions (``fix_dl_m`` 0).
    """
    n = fix_t_s.shape[0]
    if n < 2:
        return np.zeros(n)
    dt = np.diff(fix_t_s)
    speed = np.zeros(n)
    speed[1:] = np.divide(fix_dl_m[1:], dt, out=np.zeros(n - 1), where=dt > 0.0)
    speed[0] = speed[1]
    out: F64 = _running_mean(fix_t_s, speed, SPEED_SMOOTH_S) ** 2
    return out


@dataclass(frozen=True)
class SpeedEstimate:
    """The baro's speed term the fixes show (:func:`speed_estimate`).

    Attributes:
        coef_s2_per_m: c of c V^2 (m per (m/s)^2): GPS - baro grows by c per (m/s)^2.
        stderr_s2_per_m: Its standard error from the spread of the blocks' own c (NaN
            with fewer than :data:`DELAY_MIN_BLOCKS` blocks).
        blocks: Blocks of :data:`DELAY_BLOCK_S` whose squared speed varies enough.
    """

    coef_s2_per_m: float
    stderr_s2_per_m: float
    blocks: int

    @property
    def significant(self) -> bool:
        """Whether c differs from 0 by :data:`DELAY_SIGNIFICANCE` standard errors."""
        return _significant(self.coef_s2_per_m, self.stderr_s2_per_m, self.blocks)


def speed_estimate(data: TuneData, delay_s: float) -> SpeedEstimate:
    """The static-pressure speed term the fixes show, with the baro taken at ``delay_s``.

    A baro whose pressure port sees a share of the dynamic pressure (a cockpit, a logger's
    case, a static source's position error) reads off by about C_p V^2 / (2 g): the
    GPS-minus-baro difference then grows with the squared speed. y (GPS - baro) is
    regressed on the baro's vertical rate v and the squared ground speed s together, all
    three high-passed (300 s running means removed: the bias, the scale-factor term and
    the wind's slow change go); the rate's slope takes up what is left of a delay. The
    standard error is :func:`_block_spread`'s over the blocks, of y less the rate's part.
    Ground speed stands in for airspeed: the wind's share of it changes slowly and is
    high-passed away. No term (0, NaN, 0 blocks) with fewer than 20 fixes or a squared
    speed that varies less than :data:`MIN_SPEED2_RMS_M2_S2` (no positions, a hover).
    """
    t = data.fix_t_s
    if t.size < 20:
        return SpeedEstimate(0.0, math.nan, 0)
    s = _high_pass(t, data.speed2_m2_s2)
    if not math.sqrt(float(np.mean(s * s))) >= MIN_SPEED2_RMS_M2_S2:
        return SpeedEstimate(0.0, math.nan, 0)
    v, y = _rate_and_difference(data, delay_s)
    (slope_v, coef), *_ = np.linalg.lstsq(np.column_stack([v, s]), y, rcond=None)
    stderr, blocks = _block_spread(t, s, y - slope_v * v, MIN_SPEED2_RMS_M2_S2)
    return SpeedEstimate(float(coef), stderr, blocks)


@dataclass(frozen=True)
class Moments:
    """The GPS-minus-baro structure function's fit (method of moments, :func:`fit_moments`).

    Attributes:
        white_m2: Variance of the white part of the GPS error (m^2).
        correlated_m2: Variance of its correlated (Gauss-Markov) part (m^2).
        tau_s: The correlated part's time constant (s).
        drift_m2_per_s: Growth of the remaining difference's variance per second (m^2/s):
            the bias and scale-factor random walks together.
        lag_s: (L,) the lags the structure function was taken at (s).
        structure_m2: (L,) its values (m^2).
    """

    white_m2: float
    correlated_m2: float
    tau_s: float
    drift_m2_per_s: float
    lag_s: F64
    structure_m2: F64


#: E[x^2 | x^2 below its 98th percentile] for a standard normal x: the trimmed mean's
#: correction.
_TRIMMED_GAUSS = 0.8721


def _structure(t_s: F64, y: F64, lags_s: F64) -> tuple[F64, F64]:
    """The structure function D(L) = E[(y(t + L) - y(t))^2] at the given lags.

    Each fix is paired with the first fix at or after t + L; pairs whose lag is off by
    more than a quarter are dropped, lags with fewer than 20 pairs are skipped. The mean
    of the squares is 2 % trimmed (a GPS spike does not set it), corrected for a Gaussian.
    """
    out_l, out_d = [], []
    for lag in lags_s:
        j = np.searchsorted(t_s, t_s + lag)
        i = np.flatnonzero(j < t_s.size)
        j = j[i]
        got = t_s[j] - t_s[i]
        good = np.abs(got - lag) <= 0.25 * lag
        if np.count_nonzero(good) < 20:
            continue
        d2 = np.sort((y[j[good]] - y[i[good]]) ** 2)
        keep = max(1, int(0.98 * d2.size))
        out_l.append(float(np.mean(got[good])))
        out_d.append(float(np.mean(d2[:keep])) / _TRIMMED_GAUSS)
    return np.asarray(out_l), np.asarray(out_d)


#: Longest time constant (s) the moment fit gives the correlated GPS error. A slower wander
#: is, over an outage, indistinguishable from drift, and is fitted as drift (k) so the
#: smoother interpolates it from both sides of an outage instead of leaving it out.
MOMENT_TAU_MAX_S = 300.0


def fit_moments(
    series: FixSeries, h0_m: float, tau_max_s: float = MOMENT_TAU_MAX_S
) -> Moments | None:
    """Fit the GPS error and drift model to the GPS-minus-baro structure function.

    The difference y = GPS - baro, less its least-squares fit c0 + c1 (baro - h0) over
    the flight (the constant bias and scale factor the filter estimates anyway), has the
    structure function

        D(L) = 2 s_w^2 + 2 s_c^2 (1 - exp(-L / tau)) + k L

    under §8's GPS error (white s_w^2 plus a Gauss-Markov s_c^2 with tau) and random-walk
    bias and scale factor (k: their variance growth per second at the flight's heights).
    D is taken at 24 log-spaced lags from the median fix interval to a third of the span,
    and fitted in relative least squares: tau on a log grid over its bounds, the three
    non-negative coefficients exactly for each tau. Unlike the one-step likelihood, every
    time scale up to the span weighs the same, so the slow GPS wander that an outage's
    bridging depends on is measured rather than read as drift. The white part and the
    growth of D over outage-long lags are well determined; how one record splits a wander
    slower than a few minutes between the correlated part and the drift is not (a random
    walk over three hours is often fitted partly as a Gauss-Markov part at the tau cap),
    which is why this is a candidate that cross-validation judges, not the answer.

    Args:
        series: The fixes (GPS altitude, baro at the fix).
        h0_m: The scale reference h0 (m).
        tau_max_s: Longest tau tried (s), see :data:`MOMENT_TAU_MAX_S`.

    Returns:
        The fit; None with fewer than 50 fixes or 6 usable lags.
    """
    t = series.t_s
    if t.size < 50:
        return None
    x = series.z_baro_m - h0_m
    y = series.z_ref_m - series.z_baro_m
    design = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    y = y - design @ coef
    dt = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0])
    if not (dt > 0.0 and span > 6.0 * dt):
        return None
    lag, d = _structure(t, y, np.geomspace(dt, span / 3.0, 24))
    ok = d > 0.0
    lag, d = lag[ok], d[ok]
    if lag.size < 6:
        return None
    w = 1.0 / d
    best: tuple[float, float, F64] | None = None
    lo, hi = THETA_BOUNDS["gps_tau_s"]
    for tau in np.geomspace(lo, min(hi, tau_max_s), 32):
        x3 = np.column_stack([np.full_like(lag, 2.0), 2.0 * (1.0 - np.exp(-lag / tau)), lag])
        for mask in range(1, 8):  # non-negative least squares over the 7 active sets
            cols = [c for c in range(3) if mask >> c & 1]
            sub, *_ = np.linalg.lstsq(x3[:, cols] * w[:, None], d * w, rcond=None)
            if np.any(sub < 0.0):
                continue
            full = np.zeros(3)
            full[cols] = sub
            sse = float(np.sum(((x3 @ full - d) * w) ** 2))
            if best is None or sse < best[0]:
                best = (sse, float(tau), full)
    if best is None:
        return None
    _, tau, (white, corr, drift) = best
    return Moments(float(white), float(corr), tau, float(drift), lag, d)


def moment_theta(params: ZsbParams, series: FixSeries, default: Theta, moments: Moments) -> Theta:
    """The theta the structure-function fit implies (a candidate of ``ml-cv``).

    * GPS noise scale: (s_w^2 + s_c^2) over the median R_ref of the fixes;
    * share s_c^2 / (s_w^2 + s_c^2) and tau from the fit;
    * q_b and q_a scaled together by k over the default's k: the variance growth per
      second of b + a (z - h0) under the configured q values, at the flight's mean speed
      and mean square height above h0 (the fit cannot split b's drift from a's, so the
      configured split is kept).

    Every component is clipped to :data:`THETA_BOUNDS`; the delay stays the default's.
    """
    t = series.t_s
    span = float(t[-1] - t[0])
    speed = float(np.sum(series.dl_m)) / span if span > 0.0 else 0.0
    height2 = float(np.mean((series.z_baro_m - params.h0_m) ** 2))
    k0 = (
        params.q_b_per_s
        + params.q_b_per_m * speed
        + (params.q_a_per_s + params.q_a_per_m * speed) * height2
    )
    total = moments.white_m2 + moments.correlated_m2
    r_med = float(np.median(series.r_ref_m2))

    def clip(name: str, value: float) -> float:
        lo, hi = THETA_BOUNDS[name]
        return min(max(value, lo), hi)

    drift = moments.drift_m2_per_s / k0 if k0 > 0.0 else 1.0
    return dataclasses.replace(
        default,
        q_b_scale=clip("q_b_scale", drift),
        q_a_scale=clip("q_a_scale", drift),
        gps_scale=clip("gps_scale", total / r_med) if r_med > 0.0 and total > 0.0 else 1.0,
        gps_tau_s=clip("gps_tau_s", moments.tau_s),
        gps_share=clip("gps_share", moments.correlated_m2 / total) if total > 0.0 else 0.0,
    )


def _moment_candidate(
    params: ZsbParams, data: TuneData, default: Theta, names: Sequence[str]
) -> Theta | None:
    """The moments theta on all of ``data``'s fixes, only in the components of ``names``."""
    series = data.series(default)
    moments = fit_moments(series, params.h0_m)
    if moments is None:
        return None
    theta = moment_theta(params, series, default, moments)
    keep = {n: getattr(default, n) for n in THETA_BOUNDS if n not in names}
    return dataclasses.replace(theta, **keep)


def _running_mean(t_s: F64, x: F64, span_s: float) -> F64:
    """The mean of x over +-span_s / 2 around each time (uneven times allowed).

    Computed :data:`_MEAN_BLOCK` times at a time, so the temporaries stay that size (a
    100-hour flight's 3.6 M baro rows would need 0.2 GB of them at once).
    """
    n = x.shape[0]
    c = np.empty(n + 1, dtype=np.float64)
    c[0] = 0.0
    np.cumsum(x - x[0], out=c[1:])
    mean: F64 = np.empty(n, dtype=np.float64)
    for i in range(0, n, _MEAN_BLOCK):
        t = t_s[i : i + _MEAN_BLOCK]
        lo = np.searchsorted(t_s, t - span_s / 2, side="left")
        hi = np.searchsorted(t_s, t + span_s / 2, side="right")
        mean[i : i + _MEAN_BLOCK] = x[0] + (c[hi] - c[lo]) / np.maximum(hi - lo, 1)
    return mean


_MEAN_BLOCK = 1 << 16


def _high_pass(t_s: F64, x: F64, span_s: float = 300.0) -> F64:
    """The values minus their running mean over +-span_s / 2."""
    out: F64 = x - _running_mean(t_s, x, span_s)
    return out


@dataclass(frozen=True)
class SearchResult:
    """The outcome of :func:`compass_search`.

    Attributes:
        x: Best point (unit coordinates).
        value: Objective there.
        evaluations: Objective calls made.
        at_bound: Per coordinate, whether the best point is on a bound.
    """

    x: F64
    value: float
    evaluations: int
    at_bound: tuple[bool, ...]


def compass_search(
    objective: Callable[[F64], float],
    x0: F64,
    *,
    step: float = 0.125,
    min_step: float = 0.01,
    max_evals: int = 40,
    min_gain: float = 0.0,
) -> SearchResult:
    """Minimise ``objective`` over the unit box by compass (pattern) search.

    From x0, poll x +- step along each coordinate (clipped to [0, 1]); move to the first
    point that improves by more than ``min_gain``; when a whole poll does not, halve the
    step. Stop when the step is below ``min_step`` or after ``max_evals`` calls. A NaN
    objective counts as +inf. ``min_gain`` keeps a noisy, flat objective (a cross-
    validation score along a ridge) from wandering off to a bound on noise.

    Args:
        objective: f(u) of a point u in [0, 1]^d.
        x0: Start point.
        step: Initial step (unit coordinates).
        min_step: Smallest step.
        max_evals: Budget of objective calls (the start included).
        min_gain: Smallest decrease of the objective that counts as an improvement.

    Returns:
        The best point seen.
    """

    def f(u: F64) -> float:
        v = float(objective(u))
        return math.inf if math.isnan(v) else v

    x = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
    best = f(x)
    evals = 1
    d = x.size
    start = 0
    while step >= min_step and evals < max_evals:
        improved = False
        for j in range(d):
            i = (start + j) % d
            for sign in (1.0, -1.0):
                trial = x.copy()
                trial[i] = min(max(trial[i] + sign * step, 0.0), 1.0)
                if trial[i] == x[i]:
                    continue
                value = f(trial)
                evals += 1
                if value < best - min_gain:
                    x, best, improved = trial, value, True
                    start = i  # try the successful direction first next time
                    break
                if evals >= max_evals:
                    break
            if improved or evals >= max_evals:
                break
        if not improved:
            step *= 0.5
    at_bound = tuple(bool(v <= _AT_BOUND or v >= 1.0 - _AT_BOUND) for v in x)
    return SearchResult(x, best, evals, at_bound)


@dataclass
class TuneResult:
    """What :func:`tune` found.

    Attributes:
        method: The method that ran.
        theta: The chosen theta.
        default: The starting theta: the configured one, at the measured delay when
            that was significant (``delay_applied``).
        loglik: Log-likelihood of the chosen theta on the tuning fixes.
        loglik_default: That of the default.
        cv_rms_m: Internal cross-validation RMS of the chosen theta (m), NaN if not run.
        cv_rms_default_m: That of the default (m).
        candidates: For ``ml-cv``: the candidates' names, thetas and CV RMS.
        evaluations: Filter runs made.
        n_fixes: Fixes the tuning used (after decimation).
        delay_start_s: The cross-correlation start value of the delay (s).
        delay_stderr_s: Its standard error (s), NaN when not measured or too few blocks.
        delay_applied: Whether that delay was given to every candidate (the defaults
            included): it is significant (:attr:`DelayEstimate.significant`) and, for
            ``cv`` and ``ml-cv``, the defaults bridge the internal outages ``cv_margin``
            better at it than at the configured delay. Otherwise every candidate but the
            likelihood's search keeps the configured delay.
        cv_rms_configured_delay_m: The defaults' CV RMS at the configured delay (m), NaN
            when the measured delay was not significant or not cross-validated.
        speed_term_s2_per_m: The speed term c the fixes show (:func:`speed_estimate`),
            m per (m/s)^2; 0 when not measured.
        speed_stderr_s2_per_m: Its standard error, NaN when not measured or too few blocks.
        speed_applied: Whether c was given to every candidate: significant, and (``cv``,
            ``ml-cv``) the defaults bridge ``cv_margin`` better with it.
        cv_rms_without_speed_m: The defaults' CV RMS without the speed term (m), NaN when
            c was not significant or not cross-validated.
        warnings: Fits that ran into a bound, one line each.
        choice: Which theta won: ``default``, ``ml``, ``midpoint`` or ``cv``.
        nis_mean_default: The default's NIS mean on the tuning fixes (NaN with too few).
            Outside :data:`~zsb_replay.filter.zsb.NIS_BAND` the default does not fit the
            log, and ``ml-cv`` then takes any candidate that bridges better, without the
            margin.
    """

    method: str
    theta: Theta
    default: Theta
    loglik: float
    loglik_default: float
    cv_rms_m: float = math.nan
    cv_rms_default_m: float = math.nan
    candidates: list[dict[str, object]] = field(default_factory=list)
    evaluations: int = 0
    n_fixes: int = 0
    delay_start_s: float = 0.0
    delay_stderr_s: float = math.nan
    delay_applied: bool = False
    cv_rms_configured_delay_m: float = math.nan
    speed_term_s2_per_m: float = 0.0
    speed_stderr_s2_per_m: float = math.nan
    speed_applied: bool = False
    cv_rms_without_speed_m: float = math.nan
    warnings: list[str] = field(default_factory=list)
    choice: str = "default"
    nis_mean_default: float = math.nan

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (NaN as None)."""

        def clean(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            "method": self.method,
            "choice": self.choice,
            "theta": self.theta.to_dict(),
            "default": self.default.to_dict(),
            "loglik": clean(self.loglik),
            "loglik_default": clean(self.loglik_default),
            "cv_rms_m": clean(self.cv_rms_m),
            "cv_rms_default_m": clean(self.cv_rms_default_m),
            "candidates": self.candidates,
            "evaluations": self.evaluations,
            "n_fixes": self.n_fixes,
            "delay_start_s": self.delay_start_s,
            "delay_stderr_s": clean(self.delay_stderr_s),
            "delay_applied": self.delay_applied,
            "cv_rms_configured_delay_m": clean(self.cv_rms_configured_delay_m),
            "speed_term_s2_per_m": self.speed_term_s2_per_m,
            "speed_stderr_s2_per_m": clean(self.speed_stderr_s2_per_m),
            "speed_applied": self.speed_applied,
            "cv_rms_without_speed_m": clean(self.cv_rms_without_speed_m),
            "warnings": list(self.warnings),
            "nis_mean_default": clean(self.nis_mean_default),
        }


def tune(
    params: ZsbParams,
    data: TuneData,
    default: Theta,
    *,
    method: str = "ml-cv",
    names: Sequence[str] = tuple(THETA_BOUNDS),
    max_fixes: int = 1200,
    max_evals: int = 30,
    cv_count: int = 6,
    cv_width_s: float = 600.0,
    cv_gain: float = 0.005,
    cv_margin: float = 0.05,
    cv_folds: int = 2,
    moments_candidate: bool = True,
    measure_delay: bool = False,
    measure_speed: bool = False,
    kernel: str = "auto",
) -> TuneResult:
    """Choose theta for one flight (see the module docstring for the methods).

    Args:
        params: The configured filter parameters (their q values are what the scales
            multiply; tau and share are replaced by theta's).
        data: The flight's baro and fixes.
        default: The configured theta (scales 1, the configured tau, share and delay);
            it takes the measured delay when that is significant.
        method: One of :data:`METHODS`.
        names: The theta components to fit (the others stay at ``default``).
        max_fixes: At most this many fixes are used (every k-th).
        max_evals: Budget of filter runs of each search.
        cv_count: Internal cross-validation windows.
        cv_width_s: Their length (s), shrunk to fit.
        cv_gain: The cross-validation search moves only for a relative RMS gain above
            this (a flat, noisy score does not walk to a bound).
        cv_margin: ``ml-cv`` takes a candidate other than the default only when its CV RMS
            is below the default's by this share.
        cv_folds: Folds of cross-validation windows (interleaved; one filter run each, the
            RMS pooled).
        moments_candidate: ``ml-cv``: also offer the structure-function fit
            (:func:`fit_moments`, :func:`moment_theta`) to the cross-validation.
        measure_delay: Measure the GPS delay from the vertical rates
            (:func:`delay_estimate`) even when ``gps_delay_s`` is not in ``names`` (a
            baro too sparse for the likelihood to fit it). Either way, a significant
            delay is given to every candidate, the defaults included.
        measure_speed: Measure the baro's speed term (:func:`speed_estimate`) at the
            delay chosen; a significant one that bridges better (as the delay) is given to
            every candidate.
        kernel: Kernel of the ZSB loop.

    Returns:
        The result; ``theta`` is ``default`` when nothing beats it.

    Raises:
        ValueError: An unknown method or theta name.
    """
    if method not in METHODS:
        raise ValueError(f"unknown tuning method {method!r}; choose from {METHODS}")
    bad = [n for n in names if n not in THETA_BOUNDS]
    if bad:
        raise ValueError(f"unknown theta component(s) {bad}")
    names = tuple(names)
    small = data.decimated(max_fixes)
    evals = 0
    d0, stderr, significant = default.gps_delay_s, math.nan, False
    if "gps_delay_s" in names or measure_delay:
        measured = delay_estimate(small)
        d0, stderr, significant = measured.delay_s, measured.stderr_s, measured.significant

    def ll_nis_of(theta: Theta) -> tuple[float, float]:
        nonlocal evals
        evals += 1
        series = small.series(theta)
        return likelihood_and_nis(apply_theta(params, theta), series.inputs(), kernel)

    def ll_of(theta: Theta) -> float:
        return ll_nis_of(theta)[0]

    folds = [
        cv_windows(small.fix_t_s, cv_count, cv_width_s, fold, cv_folds) for fold in range(cv_folds)
    ]

    cv_seen: dict[Theta, float] = {}

    def cv_of(theta: Theta) -> float:
        nonlocal evals
        if theta not in cv_seen:
            evals += len(folds)
            series = small.series(theta)
            cv_seen[theta] = cv_rms_folds(apply_theta(params, theta), series, folds, kernel)
        return cv_seen[theta]

    # The configured noise levels at the delay the log shows become the candidate the
    # others must beat, when that delay is significant and (for the methods that
    # cross-validate) bridges the internal outages cv_margin better than the configured
    # delay: a latency of the logger is corrected whatever noise levels then win, but a
    # correlation with the vertical rate that is not a latency must not be.
    def bridges_better(before: Theta, after: Theta) -> tuple[bool, float]:
        """Whether ``after`` bridges cv_margin better, and ``before``'s CV RMS (m).

        The likelihood alone has no outages to ask: yes, and NaN.
        """
        if method == "ml":
            return True, math.nan
        old, new = cv_of(before), cv_of(after)
        better = math.isfinite(new) and (not math.isfinite(old) or new < old * (1.0 - cv_margin))
        return better, old

    applied, cv_configured = False, math.nan
    if significant:
        at_d0 = dataclasses.replace(default, gps_delay_s=d0)
        applied, cv_configured = bridges_better(default, at_d0)
        if applied:
            default = at_d0
    # The speed term likewise, at the delay just chosen.
    speed = SpeedEstimate(0.0, math.nan, 0)
    speed_applied, cv_without_speed = False, math.nan
    if measure_speed:
        speed = speed_estimate(small, default.gps_delay_s)
        if speed.significant:
            with_speed = dataclasses.replace(default, speed_term_s2_per_m=speed.coef_s2_per_m)
            speed_applied, cv_without_speed = bridges_better(default, with_speed)
            if speed_applied:
                default = with_speed
    # The likelihood's delay search (when it has one) starts from the regression's value.
    start = dataclasses.replace(default, gps_delay_s=d0) if "gps_delay_s" in names else default
    ll_default, nis_default = ll_nis_of(default)
    result = TuneResult(method, default, default, ll_default, ll_default)
    result.nis_mean_default = nis_default
    result.n_fixes = small.fix_t_s.size
    result.delay_start_s, result.delay_stderr_s, result.delay_applied = d0, stderr, applied
    result.cv_rms_configured_delay_m = cv_configured
    result.speed_term_s2_per_m = speed.coef_s2_per_m
    result.speed_stderr_s2_per_m = speed.stderr_s2_per_m
    result.speed_applied = speed_applied
    result.cv_rms_without_speed_m = cv_without_speed
    if method in ("ml", "ml-cv"):
        found = compass_search(
            lambda u: -ll_of(start.with_unit(names, u)),
            start.to_unit(names),
            max_evals=max_evals,
            min_gain=0.1,
        )
        ml = start.with_unit(names, found.x)
        ll_ml = -found.value
        result.warnings.extend(_bound_warnings("maximum-likelihood", names, ml))
        if method == "ml":
            if ll_ml > ll_default:
                result.theta, result.loglik, result.choice = ml, ll_ml, "ml"
        else:
            mid = default.with_unit(names, 0.5 * (default.to_unit(names) + found.x))
            trials = [("default", default), ("midpoint", mid), ("ml", ml)]
            if moments_candidate:
                mom = _moment_candidate(params, data, default, names)
                if mom is not None:
                    trials.append(("moments", mom))
            scored = []
            for label, theta in trials:
                scored.append((cv_of(theta), label, theta))
            result.candidates = [
                {"name": label, "theta": theta.to_dict(), "cv_rms_m": _clean(v)}
                for v, label, theta in scored
            ]
            result.cv_rms_default_m = scored[0][0]
            # A candidate other than the default must beat it by cv_margin: the scores of a
            # few withheld windows are noisy, and a wrong theta costs more than a right one
            # gains (algorithm.md §9's measured warning). Unless the default does not fit
            # the log (its NIS mean outside NIS_BAND, as the replay would warn): then it
            # has no claim to that protection, and the best bridge wins.
            lo, hi = NIS_BAND
            fits = math.isnan(nis_default) or lo <= nis_default <= hi
            bar = scored[0][0] * (1.0 - cv_margin) if fits else scored[0][0]
            finite = [
                s for s in scored if math.isfinite(s[0]) and (s[1] == "default" or s[0] < bar)
            ]
            label = "default"
            if finite:
                v, label, theta = min(finite, key=lambda s: s[0])
                result.theta, result.cv_rms_m, result.choice = theta, v, label
                result.loglik = {"default": ll_default, "ml": ll_ml}.get(label, math.nan)
                if label in ("midpoint", "moments"):
                    result.loglik = ll_of(theta)
            if label != "ml":  # the ML fit was not chosen: its bound hits do not matter
                result.warnings.clear()
            if label == "moments":  # clipped to the box, as a search can run into it
                result.warnings.extend(
                    _bound_warnings("structure-function fit's", names, result.theta)
                )
    else:
        result.cv_rms_default_m = cv_of(default)
        gain = cv_gain * result.cv_rms_default_m if math.isfinite(result.cv_rms_default_m) else 0.0
        found = compass_search(
            lambda u: cv_of(start.with_unit(names, u)),
            start.to_unit(names),
            max_evals=max_evals,
            min_gain=gain,
        )
        cv_theta = start.with_unit(names, found.x)
        if math.isfinite(found.value) and not found.value >= result.cv_rms_default_m:
            result.theta, result.cv_rms_m, result.choice = cv_theta, found.value, "cv"
            result.loglik = ll_of(cv_theta)
            result.warnings.extend(_bound_warnings("cross-validated", names, cv_theta))
        else:
            result.cv_rms_m = result.cv_rms_default_m
    if applied and "gps_delay_s" not in names:
        result.warnings.extend(_bound_warnings("measured", ("gps_delay_s",), result.theta))
    result.evaluations = evals
    return result


def _clean(x: float) -> float | None:
    return None if math.isnan(x) else x


def _bound_warnings(what: str, names: Sequence[str], theta: Theta) -> list[str]:
    """One line per tuned component of theta that sits on a bound of :data:`THETA_BOUNDS`.

    A share of 0 (white GPS noise) is a value, not a limit of the range, so it is not
    reported; nor is tau when the share is 0 (tau then changes nothing).
    """
    out = []
    for name, u in zip(names, theta.to_unit(names), strict=True):
        low, high = u <= _AT_BOUND, u >= 1.0 - _AT_BOUND
        if not (low or high):
            continue
        if name == "gps_share" and low:
            continue
        if name == "gps_tau_s" and theta.gps_share <= 0.0:
            continue
        lo, hi = THETA_BOUNDS[name]
        side = f"lower bound {lo:g}" if low else f"upper bound {hi:g}"
        out.append(
            f"tuning: the {what} {name} ran into its {side}; the flight may need a "
            f"value outside the range (set it in the config and tune the rest)"
        )
    return out
