"""Plain-loop per-row estimates (algorithm.md §3, §7), one row at a time, for the tests.

The row outputs of every estimator (compensate, the smoother, KF2, the IMM) are held to
these loops rather than to the library's own ``hold_rows`` / ``interpolate_rows``, which
those outputs are built from. Written from the contract: a row takes the last fix at or
before it (``fix_row[k] <= j``); causal rows hold that fix with variances grown by the
process noise over the elapsed time and the distance at the last interval's speed;
non-causal rows interpolate linearly between fixes with the random-walk bridge term; the
height is h = h0 + (z - h0 - b) / (1 + a) with its first-order variance.
"""

from __future__ import annotations

import math

from zsb_replay.filter import ZsbParams

KEYS = ("a", "av", "b", "bv", "c", "h", "hs")


def _append(
    out: dict[str, list[float]],
    params: ZsbParams,
    z: float,
    a: float,
    av: float,
    b: float,
    bv: float,
    c: float,
) -> None:
    u = z - params.h0_m - b
    g = 1.0 + a
    var_h = (bv + params.r_o_m2) / g**2 + av * u * u / g**4 + 2.0 * c * u / g**3
    h_std = math.sqrt(max(var_h, 0.0)) if not math.isnan(var_h) else math.nan
    for key, v in zip(KEYS, (a, av, b, bv, c, params.h0_m + u / g, h_std), strict=True):
        out[key].append(v)


def held_rows(
    params: ZsbParams,
    est: tuple[list[float], list[float], list[float], list[float], list[float]],
    fix_t: list[float],
    fix_row: list[int],
    dt: list[float],
    dl: list[float],
    row_t: list[float],
    z: list[float],
    prior: tuple[float, float, float, float] | None,
) -> dict[str, list[float]]:
    """Causal rows: the last fix held, its variances growing; before it the prior (or NaN).

    Keys of the result as :func:`interpolated_rows`.
    """
    a_f, av_f, b_f, bv_f, c_f = est
    n = len(fix_t)
    out: dict[str, list[float]] = {key: [] for key in KEYS}
    for j, t in enumerate(row_t):
        k = -1
        for i in range(n):
            if fix_row[i] <= j:
                k = i
        if k < 0:
            a, av, b, bv = prior if prior is not None else (math.nan,) * 4
            _append(out, params, z[j], a, av, b, bv, 0.0 if prior is not None else math.nan)
            continue
        speed = 0.0
        for i in range(k + 1):
            if dt[i] > 0.0:
                speed = dl[i] / dt[i]
        el = max(t - fix_t[k], 0.0)
        av = av_f[k] + params.q_a_per_m * speed * el + params.q_a_per_s * el
        bv = bv_f[k] + params.q_b_per_m * speed * el + params.q_b_per_s * el
        _append(out, params, z[j], a_f[k], av, b_f[k], bv, c_f[k])
    return out


def interpolated_rows(
    params: ZsbParams,
    est: tuple[list[float], list[float], list[float], list[float], list[float]],
    fix_t: list[float],
    fix_row: list[int],
    dt: list[float],
    dl: list[float],
    row_t: list[float],
    z: list[float],
) -> dict[str, list[float]]:
    """Non-causal rows (linear between fixes plus the bridge term), one row at a time.

    Keys of the result: a, av (a_var), b, bv (b_var), c (cov_ab), h, hs (h_std).
    """
    a_f, av_f, b_f, bv_f, c_f = est
    n = len(fix_t)
    speeds = [dl[k] / dt[k] for k in range(n) if dt[k] > 0.0]
    first_speed = speeds[0] if speeds else 0.0
    last_speed = speeds[-1] if speeds else 0.0
    out: dict[str, list[float]] = {key: [] for key in ("a", "av", "b", "bv", "c", "h", "hs")}
    for j, t in enumerate(row_t):
        k = -1
        for i in range(n):
            if fix_row[i] <= j:
                k = i
        if 0 <= k < n - 1:
            span = fix_t[k + 1] - fix_t[k]
            lam = min(max((t - fix_t[k]) / span, 0.0), 1.0) if span > 0.0 else 0.0
            qa = params.q_a_per_s * dt[k + 1] + params.q_a_per_m * dl[k + 1]
            qb = params.q_b_per_s * dt[k + 1] + params.q_b_per_m * dl[k + 1]
            a = (1.0 - lam) * a_f[k] + lam * a_f[k + 1]
            b = (1.0 - lam) * b_f[k] + lam * b_f[k + 1]
            c = (1.0 - lam) * c_f[k] + lam * c_f[k + 1]
            av = (1.0 - lam) * av_f[k] + lam * av_f[k + 1] + lam * (1.0 - lam) * qa
            bv = (1.0 - lam) * bv_f[k] + lam * bv_f[k + 1] + lam * (1.0 - lam) * qb
        else:
            end, speed = (0, first_speed) if k < 0 else (n - 1, last_speed)
            el = abs(t - fix_t[end])
            a, b, c = a_f[end], b_f[end], c_f[end]
            av = av_f[end] + params.q_a_per_m * speed * el + params.q_a_per_s * el
            bv = bv_f[end] + params.q_b_per_m * speed * el + params.q_b_per_s * el
        _append(out, params, z[j], a, av, b, bv, c)
    return out
