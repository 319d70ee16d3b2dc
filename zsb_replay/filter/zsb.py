"""The Zero-Scan-Back recursion (algorithm.md §2), pure numpy.

One file on purpose: the three forms of one recursion and the one :func:`_epoch` they call,
the numpy reference the compiled kernel is held to.

The filter carries three numbers between GPS epochs: the collapsed scale-factor error
``a`` (dimensionless), the collapsed bias ``b`` (m) and its variance ``P`` (m^2). At every
epoch each of the m fixed candidates ``a_i`` runs one scalar Kalman update of the bias, the
candidates are weighted by their innovation likelihood times the random-walk transition
prior ``N(a_i - a_prev; Q_a)``, and everything is collapsed back to three numbers.

Weights are computed as logs and normalised with log-sum-exp: with realistic ``Q_a`` the
transition term is ``exp(-hundreds)`` and a product of densities would be 0/0.

Three forms of the same maths:

* :func:`zsb_step`: one epoch, a pure function of (params, state, measurement).
* :class:`ZsbFilter`: the same with the state held in the object (filterpy style).
* :func:`zsb_filter`: all epochs of a flight at once, arrays out.

All three call :func:`_epoch`, whose body is written per hypothesis so that a compiled
kernel can replace it with a plain loop: :mod:`zsb_replay.filter._compiled_zsb` (numba)
does, and :func:`zsb_replay.filter.dispatch.run_zsb_filter` chooses between the two. This
numpy form stays the reference the compiled kernel is tested against.

This module imports only numpy and the standard library; it raises :class:`ValueError`
for programming errors (user input is validated upstream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EPOCH_COLUMNS",
    "F64",
    "FORMS",
    "NIS_BAND",
    "NIS_MIN_FIXES",
    "NIS_TUNE_ADVICE",
    "PINNING_SPACING_FACTOR",
    "FixInputs",
    "ZsbFilter",
    "ZsbOutput",
    "ZsbParams",
    "ZsbState",
    "ZsbStep",
    "check_fixes",
    "finish_output",
    "grid_pinning_warning",
    "initial_state",
    "nis_consistency_warning",
    "nis_mean",
    "process_noise",
    "writable_f64",
    "zsb_filter",
    "zsb_step",
]

F64 = NDArray[np.float64]

#: The pinning warning fires when the median sqrt(Q_a) per fix is below the grid spacing
#: divided by this factor: the transition prior then holds ``a`` on its candidate. Measured
#: on simulated flights with 1000 m climbs (41 candidates, 0.0025 spacing): ``a`` never left
#: its candidate while sqrt(Q_a) stayed below about a quarter of the spacing.
PINNING_SPACING_FACTOR = 4.0

_LOG_2PI = math.log(2.0 * math.pi)

#: The forms of the filter: the generalised default and the paper's exact recursion.
FORMS = ("moving", "paper")


def _check_variance(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"ZsbParams.{name} must be a finite variance >= 0, got {value!r}")


@dataclass(frozen=True, eq=False)
class ZsbParams:
    """Everything the recursion needs besides the measurements.

    Attributes:
        a_grid: (m,) candidate scale-factor errors (dimensionless), strictly ascending,
            each with 1 + a > 0. Stored as a read-only float64 copy.
        q_a_per_m: Variance of a added per metre flown horizontally (1/m).
        q_a_per_s: Variance of a added per second (1/s).
        q_b_per_m: Variance of b added per metre flown horizontally (m^2/m).
        q_b_per_s: Variance of b added per second (m^2/s).
        r_o_m2: Baro noise variance R_o (m^2).
        h0_m: Altitude the baro scale is referenced to (m).
        a_init: Initial scale-factor error (dimensionless).
        b_init_m: Initial bias (m), or None for "auto": taken from the first fix as
            (z_baro - h0) - (1 + a_init)(z_ref - h0).
        p_b_init_m2: Initial bias variance (m^2).
        nis_gate: Innovation gate: a fix whose collapsed-prior NIS exceeds this is not
            used (the epoch only propagates the prior; its Q_a carries to the next epoch,
            as if the fix were not there). 0 = no gate. Never applied to the first fix.
        form: ``"moving"`` (the generalised ZSB of algorithm.md §6, :mod:`.moving`) or
            ``"paper"`` (the paper's exact recursion, §2, this module). The bounds of
            ``a_grid`` are the moving form's [a_min, a_max] and its size the node count.
        p_a_init: Initial variance of a (dimensionless^2) for the moving form; None for
            the variance of a uniform prior on [a_min, a_max] (see :attr:`p_a_prior`).
        gps_tau_s: Time constant tau of the correlated GPS error (s), algorithm.md §8.
        gps_share: Share s_e^2 / R_ref of the GPS variance that is correlated, in [0, 1).
        node_span: Half-width c of the moving node set, in prior standard deviations.
        reacquire_fixes: Gated fixes in a row that, when they agree with each other,
            re-initialise the bias (moving form; 0 = never).

    Raises:
        ValueError: On a malformed grid or a negative / non-finite parameter.
    """

    a_grid: F64
    q_a_per_m: float
    q_a_per_s: float
    q_b_per_m: float
    q_b_per_s: float
    r_o_m2: float
    h0_m: float
    a_init: float = 0.0
    b_init_m: float | None = None
    p_b_init_m2: float = 100.0
    nis_gate: float = 0.0
    form: str = "paper"
    p_a_init: float | None = None
    gps_tau_s: float = 0.0
    gps_share: float = 0.0
    node_span: float = 4.0
    reacquire_fixes: int = 0

    def __post_init__(self) -> None:
        grid = np.array(self.a_grid, dtype=np.float64, copy=True)
        if grid.ndim != 1 or grid.size == 0:
            raise ValueError(f"ZsbParams.a_grid must be a non-empty 1-D array, got {grid.shape}")
        if not np.all(np.isfinite(grid)):
            raise ValueError("ZsbParams.a_grid must be finite")
        if grid.size > 1 and not np.all(np.diff(grid) > 0.0):
            raise ValueError("ZsbParams.a_grid must be strictly ascending")
        if not grid[0] > -1.0:
            raise ValueError(f"ZsbParams.a_grid needs 1 + a > 0, got a = {float(grid[0])!r}")
        grid.setflags(write=False)
        object.__setattr__(self, "a_grid", grid)
        for name in (
            "q_a_per_m", "q_a_per_s", "q_b_per_m", "q_b_per_s", "r_o_m2", "p_b_init_m2",
            "nis_gate",
        ):  # fmt: skip
            _check_variance(name, float(getattr(self, name)))
        if not math.isfinite(self.h0_m):
            raise ValueError(f"ZsbParams.h0_m must be finite, got {self.h0_m!r}")
        if not (math.isfinite(self.a_init) and self.a_init > -1.0):
            raise ValueError(f"ZsbParams.a_init must be finite with 1 + a > 0, got {self.a_init!r}")
        if self.b_init_m is not None and not math.isfinite(self.b_init_m):
            raise ValueError(f"ZsbParams.b_init_m must be finite or None, got {self.b_init_m!r}")
        if self.form not in FORMS:
            raise ValueError(f"ZsbParams.form must be one of {FORMS}, got {self.form!r}")
        if self.p_a_init is not None:
            _check_variance("p_a_init", float(self.p_a_init))
        _check_variance("gps_tau_s", float(self.gps_tau_s))
        if not (math.isfinite(self.gps_share) and 0.0 <= self.gps_share < 1.0):
            raise ValueError(f"ZsbParams.gps_share must be in [0, 1), got {self.gps_share!r}")
        if not (math.isfinite(self.node_span) and self.node_span > 0.0):
            raise ValueError(f"ZsbParams.node_span must be > 0, got {self.node_span!r}")
        if self.reacquire_fixes < 0:
            raise ValueError(
                f"ZsbParams.reacquire_fixes must be >= 0, got {self.reacquire_fixes!r}"
            )

    @property
    def p_a_prior(self) -> float:
        """Initial variance of a (dimensionless^2).

        ``p_a_init``, or for None the variance (a_max - a_min)^2 / 12 of a uniform prior on
        the grid's bounds.
        """
        if self.p_a_init is not None:
            return float(self.p_a_init)
        return float((self.a_grid[-1] - self.a_grid[0]) ** 2 / 12.0)

    @property
    def m(self) -> int:
        """Number of hypotheses."""
        return int(self.a_grid.size)

    @property
    def grid_spacing(self) -> float:
        """Mean spacing of the candidate grid (dimensionless); 0 for a single candidate."""
        if self.a_grid.size < 2:
            return 0.0
        return float((self.a_grid[-1] - self.a_grid[0]) / (self.a_grid.size - 1))

    @staticmethod
    def make_grid(a_min: float, a_max: float, count: int) -> F64:
        """Evenly spaced candidates on [a_min, a_max].

        Args:
            a_min: Smallest candidate (dimensionless).
            a_max: Largest candidate (dimensionless).
            count: Number of candidates (>= 1); 1 gives the midpoint.

        Returns:
            The (count,) float64 grid.

        Raises:
            ValueError: If count < 1.
        """
        if count < 1:
            raise ValueError(f"grid count must be >= 1, got {count}")
        if count == 1:
            return np.array([(a_min + a_max) / 2.0], dtype=np.float64)
        return np.linspace(a_min, a_max, count, dtype=np.float64)


@overload
def process_noise(params: ZsbParams, dt_s: float, dl_m: float) -> tuple[float, float]: ...


@overload
def process_noise(params: ZsbParams, dt_s: F64, dl_m: F64) -> tuple[F64, F64]: ...


def process_noise(
    params: ZsbParams, dt_s: float | F64, dl_m: float | F64
) -> tuple[float, float] | tuple[F64, F64]:
    """Random-walk variances between two epochs (algorithm.md §1).

    Args:
        params: Filter parameters.
        dt_s: Time elapsed since the previous epoch (s), scalar or array.
        dl_m: Horizontal distance since the previous epoch (m), same shape.

    Returns:
        (Q_a, Q_b): Q_a = q_a_per_m dl + q_a_per_s dt (dimensionless^2) and
        Q_b = q_b_per_m dl + q_b_per_s dt (m^2).
    """
    if isinstance(dt_s, np.ndarray) or isinstance(dl_m, np.ndarray):
        dt = np.asarray(dt_s, dtype=np.float64)
        dl = np.asarray(dl_m, dtype=np.float64)
        q_a_arr: F64 = params.q_a_per_m * dl + params.q_a_per_s * dt
        q_b_arr: F64 = params.q_b_per_m * dl + params.q_b_per_s * dt
        return q_a_arr, q_b_arr
    q_a = params.q_a_per_m * float(dl_m) + params.q_a_per_s * float(dt_s)
    q_b = params.q_b_per_m * float(dl_m) + params.q_b_per_s * float(dt_s)
    return q_a, q_b


@dataclass(frozen=True, eq=False)
class FixInputs:
    """The measurements of every GPS epoch, in time order (all (n,) float64).

    Attributes:
        z_baro_m: Baro altitude at the fix's own time, already interpolated (m).
        z_ref_m: GPS altitude (m).
        r_ref_m2: R_ref of that fix (m^2).
        dt_s: Time since the previous fix (s); 0 for the first.
        dl_m: Horizontal distance since the previous fix (m); 0 for the first.

    Raises:
        ValueError: If the arrays are not 1-D of one length.
    """

    z_baro_m: F64
    z_ref_m: F64
    r_ref_m2: F64
    dt_s: F64
    dl_m: F64

    def __post_init__(self) -> None:
        n: int | None = None
        for name in ("z_baro_m", "z_ref_m", "r_ref_m2", "dt_s", "dl_m"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.ndim != 1:
                raise ValueError(f"FixInputs.{name} must be 1-D, got shape {arr.shape}")
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise ValueError(f"FixInputs.{name} has length {arr.size}, expected {n}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.z_baro_m.size)


@dataclass(frozen=True)
class ZsbState:
    """What the recursion carries between epochs.

    Attributes:
        a: Collapsed scale-factor error a^ZSB (dimensionless).
        b_m: Collapsed bias b^ZSB (m); NaN before the first epoch when b is "auto".
        p_b_m2: Bias variance P^ZSB (m^2).
        initialised: False before the first epoch. An uninitialised state takes its
            prior from the params (a_init, b_init_m or "auto", p_b_init_m2), not from
            these fields; :func:`initial_state` fills them with those values for display.
        a_var: Hypothesis spread of a after the last used fix, plus the Q_a of gated
            epochs since (for display of gated epochs).
        cov_ab_m: Cross term of the last used fix (m).
        q_a_pending: Q_a of gated epochs since the last used fix, added to the next
            epoch's transition prior.
    """

    a: float
    b_m: float
    p_b_m2: float
    initialised: bool
    a_var: float = 0.0
    cov_ab_m: float = 0.0
    q_a_pending: float = 0.0


def initial_state(params: ZsbParams) -> ZsbState:
    """The state before the first epoch.

    Args:
        params: Filter parameters.

    Returns:
        An uninitialised :class:`ZsbState` holding a_init, b_init_m (NaN for "auto") and
        p_b_init_m2.
    """
    b = math.nan if params.b_init_m is None else float(params.b_init_m)
    return ZsbState(float(params.a_init), b, float(params.p_b_init_m2), False)


@dataclass(frozen=True, eq=False)
class ZsbStep:
    """The outputs of one epoch.

    Attributes:
        a: a^ZSB_k = sum_i alpha_i a_i (eq. 13), dimensionless.
        a_var: Hypothesis spread sum_i alpha_i (a_i - a)^2 (dimensionless^2).
        b_m: b^ZSB_k = sum_i alpha_i b_i (eq. 14), m.
        p_b_m2: P^ZSB_k = sum_i alpha_i (P_i + (b_i - b)^2) (eq. 15), m^2.
        cov_ab_m: sum_i alpha_i (a_i - a)(b_i - b), m.
        innovation_m: Innovation of the collapsed prior (m).
        innovation_var_m2: Its variance S (m^2).
        nis: Normalised innovation squared r^2 / S.
        n_eff: Effective number of hypotheses 1 / sum alpha_i^2.
        alpha: (m,) posterior probabilities, summing to 1.
        q_a: Q_a of this epoch's interval (dimensionless^2).
        q_b: Q_b of this epoch's interval (m^2).
        gated: True when the fix failed the innovation gate and was not used: the
            estimates are the propagated prior, alpha and n_eff are NaN.
    """

    a: float
    a_var: float
    b_m: float
    p_b_m2: float
    cov_ab_m: float
    innovation_m: float
    innovation_var_m2: float
    nis: float
    n_eff: float
    alpha: F64
    q_a: float
    q_b: float
    gated: bool = False


def _gate(params: ZsbParams, state: ZsbState, innovation: float, innovation_var: float) -> bool:
    """Whether an epoch's fix fails the innovation gate (never the first fix)."""
    gate = params.nis_gate
    return state.initialised and gate > 0.0 and innovation * innovation > gate * innovation_var


def _collapsed_innovation(
    params: ZsbParams,
    a_prev: float,
    b_pred: float,
    p_pred: float,
    z_baro_m: float,
    z_ref_m: float,
    r_ref_m2: float,
) -> tuple[float, float]:
    """Innovation of the collapsed prior and its variance S (algorithm.md §2 notes)."""
    g = 1.0 + a_prev
    innovation = ((z_baro_m - params.h0_m) - g * (z_ref_m - params.h0_m)) - b_pred
    return innovation, p_pred + params.r_o_m2 + g * g * r_ref_m2


def _epoch(
    grid: F64,
    h0_m: float,
    r_o_m2: float,
    a_prev: float,
    b_pred_m: float,
    p_pred_m2: float,
    q_a: float,
    z_baro_m: float,
    z_ref_m: float,
    r_ref_m2: float,
    alpha_out: F64,
) -> tuple[float, float, float, float, float, float, float]:
    """One ZSB epoch given the predicted prior; writes alpha into ``alpha_out``.

    Vectorised over hypotheses here; every line is elementwise over i or a reduction over
    i, so a compiled kernel can write it as one loop.

    Returns:
        (a, a_var, b_m, p_b_m2, cov_ab_m, innovation_m, innovation_var_m2).

    Raises:
        ValueError: If some innovation variance S_i is not positive.
    """
    zb = z_baro_m - h0_m
    zr = z_ref_m - h0_m
    one_plus_a = 1.0 + grid
    r_meas = r_o_m2 + one_plus_a * one_plus_a * r_ref_m2  # R_o + (1 + a_i)^2 R_ref
    s = p_pred_m2 + r_meas
    if not np.all(s > 0.0):
        raise ValueError(
            "ZSB innovation variance is not positive (P_pred, R_o and R_ref are all 0 "
            "or a measurement is not finite)"
        )
    r = (zb - one_plus_a * zr) - b_pred_m
    gain = p_pred_m2 / s
    b_i = b_pred_m + gain * r
    p_i = gain * r_meas  # (1 - K_i) P_pred, written without the cancellation in 1 - K_i

    # Log weights: log N(r_i; S_i) + log N(a_i - a_prev; Q_a).
    log_w: F64 = -0.5 * (_LOG_2PI + np.log(s) + r * r / s)
    point_mass = not q_a > 0.0
    if not point_mass:
        d = grid - a_prev
        with np.errstate(over="ignore"):  # d^2 / Q_a may overflow to inf: weight 0
            log_w = log_w - 0.5 * (_LOG_2PI + math.log(q_a) + d * d / q_a)
        log_w = np.where(np.isnan(log_w), -np.inf, log_w)
        w_max = float(np.max(log_w))
        if math.isfinite(w_max):
            w = np.exp(log_w - w_max)
            alpha_out[:] = w / np.sum(w)
        else:
            point_mass = True
    if point_mass:
        # Q_a == 0 (or every log weight -inf): the transition prior is a point mass on the
        # candidate nearest a_prev (first on ties).
        j = int(np.argmin(np.abs(grid - a_prev)))
        alpha_out[:] = 0.0
        alpha_out[j] = 1.0
        a_hat = float(grid[j])
        b_hat = float(b_i[j])
        p_hat = float(p_i[j])
        a_var = 0.0
        cov_ab = 0.0
    else:
        a_hat = float(np.sum(alpha_out * grid))
        b_hat = float(np.sum(alpha_out * b_i))
        da = grid - a_hat
        db = b_i - b_hat
        p_hat = float(np.sum(alpha_out * (p_i + db * db)))
        a_var = float(np.sum(alpha_out * da * da))
        cov_ab = float(np.sum(alpha_out * da * db))

    # Innovation of the collapsed prior.
    g = 1.0 + a_prev
    innovation = (zb - g * zr) - b_pred_m
    innovation_var = p_pred_m2 + r_o_m2 + g * g * r_ref_m2
    return a_hat, a_var, b_hat, p_hat, cov_ab, innovation, innovation_var


def _prior(
    params: ZsbParams, state: ZsbState, z_baro_m: float, z_ref_m: float, q_b: float
) -> tuple[float, float, float]:
    """(a_prev, b_pred_m, p_pred_m2) for an epoch (first-epoch rules included)."""
    if state.initialised:
        return state.a, state.b_m, state.p_b_m2 + q_b
    a_prev = float(params.a_init)
    if params.b_init_m is None:
        b_pred = (z_baro_m - params.h0_m) - (1.0 + a_prev) * (z_ref_m - params.h0_m)
    else:
        b_pred = float(params.b_init_m)
    return a_prev, b_pred, float(params.p_b_init_m2) + q_b


def _check_measurement(
    z_baro_m: float, z_ref_m: float, r_ref_m2: float, dt_s: float, dl_m: float
) -> None:
    if not (math.isfinite(z_baro_m) and math.isfinite(z_ref_m)):
        raise ValueError(f"ZSB altitudes must be finite, got z_baro={z_baro_m}, z_ref={z_ref_m}")
    if not (math.isfinite(r_ref_m2) and r_ref_m2 >= 0.0):
        raise ValueError(f"ZSB r_ref_m2 must be a finite variance >= 0, got {r_ref_m2}")
    if not (math.isfinite(dt_s) and dt_s >= 0.0 and math.isfinite(dl_m) and dl_m >= 0.0):
        raise ValueError(f"ZSB dt_s and dl_m must be finite and >= 0, got {dt_s}, {dl_m}")


def zsb_step(
    params: ZsbParams,
    state: ZsbState,
    z_baro_m: float,
    z_ref_m: float,
    r_ref_m2: float,
    dt_s: float,
    dl_m: float,
) -> tuple[ZsbState, ZsbStep]:
    """Run one ZSB epoch (pure function).

    Args:
        params: Filter parameters.
        state: State after the previous epoch (or :func:`initial_state`).
        z_baro_m: Baro altitude at the fix's time (m).
        z_ref_m: GPS altitude (m).
        r_ref_m2: GPS vertical variance R_ref (m^2).
        dt_s: Time since the previous fix (s); 0 for the first.
        dl_m: Horizontal distance since the previous fix (m); 0 for the first.

    Returns:
        The new state and this epoch's outputs.

    Raises:
        ValueError: On non-finite or negative measurements (a caller bug).
    """
    z_baro_m, z_ref_m, r_ref_m2 = float(z_baro_m), float(z_ref_m), float(r_ref_m2)
    dt_s, dl_m = float(dt_s), float(dl_m)
    _check_measurement(z_baro_m, z_ref_m, r_ref_m2, dt_s, dl_m)
    q_a, q_b = process_noise(params, dt_s, dl_m)
    a_prev, b_pred, p_pred = _prior(params, state, z_baro_m, z_ref_m, q_b)
    alpha = np.empty(params.m, dtype=np.float64)
    innov, innov_var = _collapsed_innovation(
        params, a_prev, b_pred, p_pred, z_baro_m, z_ref_m, r_ref_m2
    )
    if _gate(params, state, innov, innov_var):
        alpha[:] = np.nan
        a_var_g = state.a_var + q_a
        gated = ZsbStep(
            a=a_prev, a_var=a_var_g, b_m=b_pred, p_b_m2=p_pred, cov_ab_m=state.cov_ab_m,
            innovation_m=innov, innovation_var_m2=innov_var, nis=innov * innov / innov_var,
            n_eff=math.nan, alpha=alpha, q_a=q_a, q_b=q_b, gated=True,
        )  # fmt: skip
        new_state = ZsbState(
            a_prev, b_pred, p_pred, True, a_var_g, state.cov_ab_m, state.q_a_pending + q_a
        )
        return new_state, gated
    a, a_var, b, p, cov_ab, innov, innov_var = _epoch(
        params.a_grid,
        float(params.h0_m),
        float(params.r_o_m2),
        a_prev,
        b_pred,
        p_pred,
        q_a + state.q_a_pending,
        z_baro_m,
        z_ref_m,
        r_ref_m2,
        alpha,
    )
    step = ZsbStep(
        a=a,
        a_var=a_var,
        b_m=b,
        p_b_m2=p,
        cov_ab_m=cov_ab,
        innovation_m=innov,
        innovation_var_m2=innov_var,
        nis=innov * innov / innov_var,
        n_eff=float(1.0 / np.sum(alpha * alpha)),
        alpha=alpha,
        q_a=q_a,
        q_b=q_b,
    )
    return ZsbState(a, b, p, True, a_var, cov_ab), step


class ZsbFilter:
    """The ZSB filter with its state held in the object (filterpy style).

    Attributes:
        params: Filter parameters.
        state: Current state; starts at :func:`initial_state`.
    """

    def __init__(self, params: ZsbParams) -> None:
        self.params = params
        self.state: ZsbState = initial_state(params)

    def step(
        self, z_baro_m: float, z_ref_m: float, r_ref_m2: float, dt_s: float, dl_m: float
    ) -> ZsbStep:
        """Process one GPS epoch and advance the state (arguments as :func:`zsb_step`).

        Returns:
            This epoch's outputs.
        """
        self.state, out = zsb_step(self.params, self.state, z_baro_m, z_ref_m, r_ref_m2, dt_s, dl_m)
        return out

    def reset(self) -> None:
        """Return to the state before the first epoch."""
        self.state = initial_state(self.params)


@dataclass(frozen=True, eq=False)
class ZsbOutput:
    """All epochs of one run; every array has length n (``alpha`` is (n, m)).

    Attributes:
        a: a^ZSB per epoch (dimensionless).
        a_var: Hypothesis spread of a (dimensionless^2).
        b_m: b^ZSB (m).
        p_b_m2: P^ZSB (m^2).
        cov_ab_m: Cross term sum alpha (a_i - a)(b_i - b) (m).
        innovation_m: Innovation of the collapsed prior (m).
        innovation_var_m2: Its variance S (m^2).
        nis: r^2 / S.
        n_eff: 1 / sum alpha^2.
        q_a: Q_a per epoch (dimensionless^2).
        q_b: Q_b per epoch (m^2).
        alpha: (n, m) posterior probabilities (NaN rows for gated epochs).
        warnings: One-line warnings for the user (grid pinning, gated fixes).
        gated: (n,) True where the fix failed the innovation gate and was not used.
        node_a: (n, m) node positions a_i per fix (moving form; None for the paper form,
            whose candidates are ``params.a_grid`` at every fix).
        gps_err_m: (n,) mean of the correlated GPS error e after each fix (moving form).
        state_cov: (n, 3, 3) covariance of (a, b, e) after each fix (moving form).
        loglik: (n,) log predictive density of each fix, NaN where gated (moving form).
        reacquired: (n,) True where the fix re-initialised the bias (moving form).
    """

    a: F64
    a_var: F64
    b_m: F64
    p_b_m2: F64
    cov_ab_m: F64
    innovation_m: F64
    innovation_var_m2: F64
    nis: F64
    n_eff: F64
    q_a: F64
    q_b: F64
    alpha: F64
    warnings: tuple[str, ...]
    gated: NDArray[np.bool_] | None = None
    node_a: F64 | None = None
    gps_err_m: F64 | None = None
    state_cov: F64 | None = None
    loglik: F64 | None = None
    reacquired: NDArray[np.bool_] | None = None

    def __len__(self) -> int:
        return int(self.a.size)


def writable_f64(values: F64) -> F64:
    """A writable C-contiguous float64 array: one compiled signature for every caller.

    The compiled kernels (``_compiled_*``) take their arrays through this, so a read-only
    or strided input (a Parquet column, a slice) neither fails nor compiles a second form.
    """
    arr = np.ascontiguousarray(values, dtype=np.float64)
    if not arr.flags.writeable:
        arr = arr.copy()
    return arr


def check_fixes(fixes: FixInputs) -> None:
    """Check the measurements of a whole flight (shared by every form of the filter).

    Args:
        fixes: The measurements of every epoch.

    Raises:
        ValueError: On non-finite altitudes or a negative / non-finite r_ref, dt or dl.
    """
    if not (np.all(np.isfinite(fixes.z_baro_m)) and np.all(np.isfinite(fixes.z_ref_m))):
        raise ValueError("FixInputs altitudes must be finite")
    for name in ("r_ref_m2", "dt_s", "dl_m"):
        arr = getattr(fixes, name)
        if not np.all(np.isfinite(arr) & (arr >= 0.0)):
            raise ValueError(f"FixInputs.{name} must be finite and >= 0")


#: Order of the per-epoch estimate columns the loops fill (rows of a (7, n) array).
EPOCH_COLUMNS = ("a", "a_var", "b_m", "p_b_m2", "cov_ab_m", "innovation_m", "innovation_var_m2")


def finish_output(
    params: ZsbParams,
    cols: F64,
    alpha: F64,
    gated: NDArray[np.bool_],
    q_a: F64,
    q_b: F64,
    n_eff: F64 | None = None,
) -> ZsbOutput:
    """Assemble a :class:`ZsbOutput` from the arrays a time loop filled.

    Args:
        params: Filter parameters.
        cols: (7, n) estimates in the order of :data:`EPOCH_COLUMNS`.
        alpha: (n, m) posterior probabilities (NaN rows for gated epochs).
        gated: (n,) True where the fix failed the innovation gate.
        q_a: (n,) Q_a per epoch (dimensionless^2).
        q_b: (n,) Q_b per epoch (m^2).
        n_eff: (n,) 1 / sum alpha^2 if the loop computed it, else computed here.

    Returns:
        The output, with the grid-pinning and innovation-gate warnings.
    """
    n = int(gated.size)
    inn, s = cols[5], cols[6]
    nis: F64 = inn * inn / s
    if n_eff is None:
        n_eff = 1.0 / np.sum(alpha * alpha, axis=1)
    warnings: list[str] = []
    warning = grid_pinning_warning(params, q_a)
    if warning is not None:
        warnings.append(warning)
    n_gated = int(np.count_nonzero(gated))
    if n_gated:
        warnings.append(
            f"{n_gated} of {n} fix(es) failed the innovation gate (NIS > "
            f"{params.nis_gate:g}) and were not used"
        )
    consistency = nis_consistency_warning(nis, gated)
    if consistency is not None:
        warnings.append(consistency)
    return ZsbOutput(
        a=cols[0],
        a_var=cols[1],
        b_m=cols[2],
        p_b_m2=cols[3],
        cov_ab_m=cols[4],
        innovation_m=inn,
        innovation_var_m2=s,
        nis=nis,
        n_eff=n_eff,
        q_a=q_a,
        q_b=q_b,
        alpha=alpha,
        warnings=tuple(warnings),
        gated=gated,
    )


def zsb_filter(params: ZsbParams, fixes: FixInputs) -> ZsbOutput:
    """Run the ZSB recursion over every epoch of a flight.

    Numpy-vectorised over hypotheses, a loop over time: the reference form. The compiled
    kernel (:mod:`zsb_replay.filter._compiled_zsb`, chosen by
    :func:`zsb_replay.filter.dispatch.run_zsb_filter`) is tested against it. ``n == 0``
    gives empty arrays.

    Args:
        params: Filter parameters.
        fixes: The measurements of every epoch, in time order.

    Returns:
        The outputs at every epoch, with the grid-pinning warning if it applies.

    Raises:
        ValueError: On non-finite or negative measurements (a caller bug).
    """
    n = len(fixes)
    m = params.m
    check_fixes(fixes)
    z_baro, z_ref, r_ref = fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2
    q_a, q_b = process_noise(params, fixes.dt_s, fixes.dl_m)

    cols = np.empty((len(EPOCH_COLUMNS), n), dtype=np.float64)
    alpha = np.empty((n, m), dtype=np.float64)
    grid = params.a_grid
    h0 = float(params.h0_m)
    r_o = float(params.r_o_m2)
    state = initial_state(params)
    a_col, a_var_col, b_col, p_col, cov_col, inn_col, s_col = cols
    gated = np.zeros(n, dtype=bool)
    gating = params.nis_gate > 0.0
    for k in range(n):
        zb_k, zr_k, rr_k = float(z_baro[k]), float(z_ref[k]), float(r_ref[k])
        a_prev, b_pred, p_pred = _prior(params, state, zb_k, zr_k, float(q_b[k]))
        if gating:
            innov, innov_var = _collapsed_innovation(
                params, a_prev, b_pred, p_pred, zb_k, zr_k, rr_k
            )
            if _gate(params, state, innov, innov_var):
                gated[k] = True
                alpha[k] = np.nan
                a_var_g = state.a_var + float(q_a[k])
                a_col[k], a_var_col[k], b_col[k], p_col[k] = a_prev, a_var_g, b_pred, p_pred
                cov_col[k], inn_col[k], s_col[k] = state.cov_ab_m, innov, innov_var
                state = ZsbState(
                    a_prev, b_pred, p_pred, True, a_var_g, state.cov_ab_m,
                    state.q_a_pending + float(q_a[k]),
                )  # fmt: skip
                continue
        a, a_var, b, p, cov_ab, innov, innov_var = _epoch(
            grid, h0, r_o, a_prev, b_pred, p_pred, float(q_a[k]) + state.q_a_pending, zb_k,
            zr_k, rr_k, alpha[k],
        )  # fmt: skip
        a_col[k], a_var_col[k], b_col[k], p_col[k] = a, a_var, b, p
        cov_col[k], inn_col[k], s_col[k] = cov_ab, innov, innov_var
        state = ZsbState(a, b, p, True, a_var, cov_ab)
    return finish_output(params, cols, alpha, gated, q_a, q_b)


#: The NIS mean outside this band, over at least :data:`NIS_MIN_FIXES` used fixes, means the
#: noise levels do not fit the log (a consistent filter's NIS mean is 1).
NIS_BAND = (0.5, 2.0)
NIS_MIN_FIXES = 50

#: The end of the consistency warning's advice; a caller that tuned replaces it.
NIS_TUNE_ADVICE = ", or let zsb-replay learn them (--tune)"


def nis_mean(nis: F64, used: NDArray[np.bool_]) -> tuple[float, int]:
    """The NIS mean over the used fixes, and their count.

    Args:
        nis: (n,) normalised innovation squared per fix.
        used: (n,) the fixes that count.

    Returns:
        (mean, count); the mean is NaN below :data:`NIS_MIN_FIXES` fixes (too few to judge).
    """
    n_used = int(np.count_nonzero(used))
    return (float(np.mean(nis[used])) if n_used >= NIS_MIN_FIXES else math.nan), n_used


def nis_consistency_warning(nis: F64, gated: NDArray[np.bool_] | None) -> str | None:
    """Say so when the NIS mean of the used fixes is outside :data:`NIS_BAND`.

    Args:
        nis: (n,) normalised innovation squared per fix.
        gated: (n,) True where the fix was not used, or None.

    Returns:
        A one-line warning saying what the mean means, or None.
    """
    used = np.isfinite(nis)
    if gated is not None:
        used &= ~gated
    mean, n_used = nis_mean(nis, used)
    if n_used < NIS_MIN_FIXES:
        return None
    lo, hi = NIS_BAND
    if mean < lo:
        return (
            f"NIS mean {mean:.3g} over {n_used} fixes is below {lo:g}: the noise levels do not "
            f"fit this log (set too high: the reported uncertainty is too large); lower "
            f"measurement.gps_var / process_noise{NIS_TUNE_ADVICE}"
        )
    if mean > hi:
        return (
            f"NIS mean {mean:.3g} over {n_used} fixes is above {hi:g}: the noise levels do not "
            f"fit this log (set too low: the filter is overconfident); raise "
            f"measurement.gps_var / process_noise{NIS_TUNE_ADVICE}"
        )
    return None


def grid_pinning_warning(params: ZsbParams, q_a: F64) -> str | None:
    """Say so when the transition prior pins a^ZSB to its candidate (algorithm.md §2).

    Looks at sqrt(Q_a) over the epochs after the first (the first has Q_a = 0 by
    construction) and compares its median with the grid spacing divided by
    :data:`PINNING_SPACING_FACTOR`.

    Args:
        params: Filter parameters.
        q_a: (n,) Q_a per epoch (dimensionless^2), as in :attr:`ZsbOutput.q_a`.

    Returns:
        A one-line warning, or None (a single candidate, fewer than two epochs, or a
        Q_a large enough for the scale factor to move).
    """
    q = np.asarray(q_a, dtype=np.float64)
    if params.m == 1 or q.size < 2:
        return None
    sigma = np.sqrt(np.maximum(q[1:], 0.0))
    if not np.any(sigma > 0.0):
        return (
            f"Q_a is 0 at every fix: the scale factor stays on the candidate nearest "
            f"init.a = {params.a_init:.3g} (raise process_noise.q_a_per_s or "
            f"process_noise.q_a_per_m to let it move)"
        )
    median = float(np.median(sigma))
    spacing = params.grid_spacing
    if median < spacing / PINNING_SPACING_FACTOR:
        return (
            f"median sqrt(Q_a) per fix {median:.3g} is below 1/{PINNING_SPACING_FACTOR:g} of "
            f"the hypothesis grid spacing {spacing:.3g}: the scale factor cannot move off its "
            f"candidate; raise process_noise.q_a_per_s / process_noise.q_a_per_m, or use a "
            f"finer grid (larger hypotheses.count or a narrower hypotheses.a_min..a_max)"
        )
    return None
