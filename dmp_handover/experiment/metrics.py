"""Metrics comparing a generated hand path with the recorded humans (docs/metrics.md).

Pure numpy functions on sampled paths: ``t`` of shape (N,) strictly increasing seconds and
positions of shape (N, 3) metres (any rigid frame: every metric here is invariant to rotations
and translations of the frame shared by its inputs, except :func:`reversal`, which is defined per
axis of the frame it is given and is therefore computed in the robot frame ``lwr_base``).

The observed (giver's) hand is measured, so noisy: where a metric compares against it at one
instant (:func:`final_error`, :func:`time_to_goal`) it uses :func:`smooth_track`, a centred local
linear fit over a short window. The evaluation is offline, so a centred (non-causal) estimate is
allowed here; it is unbiased for a hand moving at constant velocity and divides white marker
noise by about the square root of the number of samples in the window.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Distance under which the generated hand counts as "at the observed hand" (docs/metrics.md).
GOAL_TOLERANCE_M = 0.02

#: Half width of the centred window used to de-noise the observed hand (seconds).
SMOOTHING_HALF_WINDOW_S = 0.05


def _path(t: ArrayLike, positions: ArrayLike, name: str) -> tuple[NDArray, NDArray]:
    """Check and convert one sampled path: ``t`` (N,) increasing, ``positions`` (N, d)."""
    t = np.asarray(t, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if positions.ndim == 1:
        positions = positions[:, None]
    if t.ndim != 1 or positions.ndim != 2 or positions.shape[0] != t.shape[0]:
        raise ValueError(
            f"{name}: expected t of shape (N,) and positions of shape (N, d), got "
            f"{t.shape} and {positions.shape}"
        )
    if t.shape[0] < 2:
        raise ValueError(f"{name}: need at least 2 samples, got {t.shape[0]}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(positions))):
        raise ValueError(f"{name}: contains NaN or infinite values")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError(f"{name}: times must be strictly increasing")
    return t, positions


def interpolate_path(t: ArrayLike, positions: ArrayLike, t_query: ArrayLike) -> NDArray:
    """Linearly interpolate a sampled path at the query times (clamped at the ends).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, strictly increasing (s).
    positions : array_like, shape (N, d)
        Positions at ``t``.
    t_query : array_like, shape (M,)
        Times to evaluate.

    Returns
    -------
    ndarray, shape (M, d)
        Interpolated positions.
    """
    t, positions = _path(t, positions, "path")
    t_query = np.atleast_1d(np.asarray(t_query, dtype=float))
    columns = [np.interp(t_query, t, positions[:, k]) for k in range(positions.shape[1])]
    return np.column_stack(columns)


def smooth_track(
    t: ArrayLike,
    positions: ArrayLike,
    t_query: ArrayLike,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
) -> NDArray:
    """De-noise a measured track at the query times by a centred local linear fit.

    For every query time :math:`t_q` the samples with :math:`|t_i - t_q| \\le h` are fitted by
    least squares with a line per axis and the line is evaluated at :math:`t_q`:

    .. math::

        \\hat p(t_q) = \\arg\\min_{a + b (t - t_q)} \\sum_{|t_i - t_q| \\le h}
        \\lVert p_i - a - b (t_i - t_q) \\rVert^2 \\;\\Rightarrow\\; \\hat p(t_q) = a

    which is exact for a hand moving at constant velocity (no lag, unlike a causal filter) and
    reduces independent marker noise of standard deviation :math:`\\sigma` to about
    :math:`\\sigma / \\sqrt{n}` for :math:`n` samples in the window. Query times with fewer than
    two samples in their window fall back to linear interpolation (short gaps are allowed by
    the recording format, docs/recordings.md).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times of the measured track, strictly increasing (s).
    positions : array_like, shape (N, d)
        Measured positions.
    t_query : array_like, shape (M,)
        Times at which to estimate the position.
    half_window_s : float
        Half width :math:`h` of the window (s), > 0.

    Returns
    -------
    ndarray, shape (M, d)
        De-noised positions at ``t_query``.

    Raises
    ------
    ValueError
        If the track is malformed or ``half_window_s`` is not positive.
    """
    t, positions = _path(t, positions, "track")
    if not half_window_s > 0.0:
        raise ValueError(f"half_window_s must be > 0, got {half_window_s}")
    t_query = np.atleast_1d(np.asarray(t_query, dtype=float))
    out = interpolate_path(t, positions, t_query)
    # Window sums from cumulative sums (times centred on the track's mean for precision):
    # with dt_i = t_i - t_q, the intercept of the least-squares line is
    # a = (S2 * Sp - S1 * Spt) / (n * S2 - S1^2), S1 = sum dt, S2 = sum dt^2,
    # Sp = sum p, Spt = sum p dt.
    centre = float(np.mean(t))
    tc = t - centre
    qc = t_query - centre
    zero = np.zeros((1, positions.shape[1]))
    c_t = np.concatenate([[0.0], np.cumsum(tc)])
    c_tt = np.concatenate([[0.0], np.cumsum(tc * tc)])
    c_p = np.concatenate([zero, np.cumsum(positions, axis=0)])
    c_pt = np.concatenate([zero, np.cumsum(positions * tc[:, None], axis=0)])
    lo = np.searchsorted(t, t_query - half_window_s, side="left")
    hi = np.searchsorted(t, t_query + half_window_s, side="right")
    n = (hi - lo).astype(float)
    s_t = c_t[hi] - c_t[lo]
    s1 = s_t - n * qc
    s2 = (c_tt[hi] - c_tt[lo]) - 2.0 * qc * s_t + n * qc * qc
    sp = c_p[hi] - c_p[lo]
    spt = (c_pt[hi] - c_pt[lo]) - qc[:, None] * sp
    det = n * s2 - s1 * s1
    fit = (n >= 2) & (det > 1e-12 * np.maximum(n * s2, 1e-300))
    out[fit] = (s2[fit, None] * sp[fit] - s1[fit, None] * spt[fit]) / det[fit, None]
    return out


def rmse(t_gen: ArrayLike, generated: ArrayLike, t_ref: ArrayLike, reference: ArrayLike) -> float:
    """Root mean square 3-D distance between a generated path and a reference path.

    The reference is linearly interpolated onto the generated times that lie in the common time
    window :math:`[\\max(t^{gen}_0, t^{ref}_0), \\min(t^{gen}_{end}, t^{ref}_{end})]`:

    .. math::

        \\mathrm{RMSE} = \\sqrt{\\frac{1}{M} \\sum_{k:\\, t_k \\in W}
        \\lVert x^{gen}(t_k) - x^{ref}(t_k) \\rVert^2}

    Parameters
    ----------
    t_gen : array_like, shape (N,)
        Times of the generated path (s).
    generated : array_like, shape (N, d)
        Generated positions (m).
    t_ref : array_like, shape (R,)
        Times of the reference path (s), same clock as ``t_gen``.
    reference : array_like, shape (R, d)
        Reference positions (m), e.g. the recorded receiver's hand.

    Returns
    -------
    float
        The RMSE (m).

    Raises
    ------
    ValueError
        If a path is malformed, the dimensions differ or the time windows do not overlap.
    """
    return rmse_many(t_gen, [generated], t_ref, reference)[0]


def rmse_many(
    t_gen: ArrayLike, generated: Sequence[ArrayLike], t_ref: ArrayLike, reference: ArrayLike
) -> list[float]:
    """:func:`rmse` of several generated paths sampled at the same times ``t_gen``.

    The reference is interpolated once; each value equals :func:`rmse` of that path, bit for
    bit. ``generated`` is a sequence of (N, d) arrays; the other arguments and the errors are
    those of :func:`rmse`.
    """
    pairs = [_path(t_gen, g, "generated") for g in generated]
    if not pairs:
        return []
    t_gen, checked = pairs[0][0], [g for _, g in pairs]
    t_ref, reference = _path(t_ref, reference, "reference")
    for g in checked:
        if g.shape[1] != reference.shape[1]:
            raise ValueError(
                f"generated and reference have {g.shape[1]} and {reference.shape[1]} dims"
            )
    inside = (t_gen >= t_ref[0]) & (t_gen <= t_ref[-1])
    if not np.any(inside):
        raise ValueError("generated and reference paths have no common time window")
    ref = interpolate_path(t_ref, reference, t_gen[inside])
    return [float(np.sqrt(np.mean(np.sum((g[inside] - ref) ** 2, axis=1)))) for g in checked]


def final_error(
    t_gen: ArrayLike,
    generated: ArrayLike,
    t_obs: ArrayLike,
    observed: ArrayLike,
    exchange_time: float,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
) -> float:
    """Distance between the generated hand and the observed hand at the exchange time.

    .. math::

        e_{final} = \\lVert x^{gen}(t_x) - \\hat g(t_x) \\rVert

    with :math:`x^{gen}(t_x)` linearly interpolated from the generated samples and
    :math:`\\hat g(t_x)` the observed (giver's) hand de-noised by :func:`smooth_track` (a raw
    marker sample would add its measurement noise to the error).

    Parameters
    ----------
    t_gen, generated : array_like
        Generated path, (N,) s and (N, d) m.
    t_obs, observed : array_like
        Observed (giver's) hand, (R,) s and (R, d) m, same clock.
    exchange_time : float
        Time of the exchange (s), inside both time ranges. When a recording has no exchange
        time, use :func:`closest_approach_time` of the two humans' hands.
    half_window_s : float
        Half window of :func:`smooth_track` (s).

    Returns
    -------
    float
        The final error (m).

    Raises
    ------
    ValueError
        If a path is malformed or ``exchange_time`` is outside either path's time range.
    """
    return final_error_many(t_gen, [generated], t_obs, observed, exchange_time, half_window_s)[0]


def final_error_many(
    t_gen: ArrayLike,
    generated: Sequence[ArrayLike],
    t_obs: ArrayLike,
    observed: ArrayLike,
    exchange_time: float,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
) -> list[float]:
    """:func:`final_error` of several generated paths sampled at the same times ``t_gen``.

    The observed hand is de-noised once; each value equals :func:`final_error` of that path,
    bit for bit. ``generated`` is a sequence of (N, d) arrays; the other arguments and the
    errors are those of :func:`final_error`.
    """
    pairs = [_path(t_gen, g, "generated") for g in generated]
    if not pairs:
        return []
    t_gen, checked = pairs[0][0], [g for _, g in pairs]
    t_obs, observed = _path(t_obs, observed, "observed")
    for name, t in (("generated", t_gen), ("observed", t_obs)):
        if not t[0] <= exchange_time <= t[-1]:
            raise ValueError(
                f"exchange_time {exchange_time:.3f} s is outside the {name} path "
                f"[{t[0]:.3f}, {t[-1]:.3f}] s"
            )
    g = smooth_track(t_obs, observed, [exchange_time], half_window_s)[0]
    return [
        float(np.linalg.norm(interpolate_path(t_gen, x, [exchange_time])[0] - g)) for x in checked
    ]


def closest_approach_time(
    t_a: ArrayLike,
    positions_a: ArrayLike,
    t_b: ArrayLike,
    positions_b: ArrayLike,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
    tolerance_m: float = 0.0,
) -> float:
    """Time at which two measured hands are closest: the exchange-time fallback.

    .. math::

        t_x = \\min \\{t_k : \\lVert \\hat a(t_k) - \\hat b(t_k) \\rVert \\le
              \\min_j \\lVert \\hat a(t_j) - \\hat b(t_j) \\rVert + \\epsilon\\}

    (:math:`\\epsilon` = ``tolerance_m``; 0: the time of the minimum itself). Real hands hold
    the two ends of the object and stay about as close during the whole transfer, so the
    minimum may fall anywhere in that plateau; with a tolerance of a few millimetres the result is
    when the hands entered it, when they met
    (:data:`dmp_handover.perception.segmentation.EXCHANGE_TOLERANCE_M`).

    over the samples :math:`t_k` of ``t_a`` inside the time range of ``t_b``, both tracks
    de-noised by :func:`smooth_track` so that marker noise does not pick the minimum.

    Parameters
    ----------
    t_a, positions_a : array_like
        First hand, (N,) s and (N, d) m.
    t_b, positions_b : array_like
        Second hand, (R,) s and (R, d) m, same clock.
    half_window_s : float
        Half window of :func:`smooth_track` (s).
    tolerance_m : float
        :math:`\\epsilon` (m), >= 0.

    Returns
    -------
    float
        The time of closest approach (s).

    Raises
    ------
    ValueError
        If a track is malformed or the time ranges do not overlap.
    """
    t_a, positions_a = _path(t_a, positions_a, "hand a")
    t_b, positions_b = _path(t_b, positions_b, "hand b")
    inside = (t_a >= t_b[0]) & (t_a <= t_b[-1])
    if not np.any(inside):
        raise ValueError("the two hand tracks have no common time window")
    tq = t_a[inside]
    a = smooth_track(t_a, positions_a, tq, half_window_s)
    b = smooth_track(t_b, positions_b, tq, half_window_s)
    gap = np.linalg.norm(a - b, axis=1)
    return float(tq[np.argmax(gap <= gap.min() + max(0.0, float(tolerance_m)))])


def reversal(positions: ArrayLike) -> float:
    """Path length travelled against the net displacement, per axis, summed over the axes.

    Along one axis the path moves by increments :math:`\\Delta x_k = x_{k+1} - x_k`. Let
    :math:`P` be the length travelled in the direction of the net displacement
    :math:`\\Delta = x_{end} - x_0` and :math:`N` the length travelled against it. Then
    :math:`P + N = \\sum_k |\\Delta x_k| = TV` (the total variation) and
    :math:`P - N = |\\Delta|`, hence

    .. math::

        N = \\frac{TV - |\\Delta|}{2}, \\qquad
        \\mathrm{reversal} = \\sum_{axes} \\frac{\\sum_k |\\Delta x_k| - |x_{end} - x_0|}{2}

    which is 0 for a path monotonic along every axis. (For :math:`\\Delta = 0` the split is
    symmetric, :math:`N = TV / 2`.) Example: 0 → 1 → 0.8 travels 0.2 m back: TV = 1.2,
    :math:`|\\Delta|` = 0.8, N = 0.2.

    Parameters
    ----------
    positions : array_like, shape (N, d) or (N,)
        Sampled path (m), in the frame whose axes the metric is defined on.

    Returns
    -------
    float
        The summed reversal (m).

    Raises
    ------
    ValueError
        If ``positions`` is not a finite (N, d) array with N >= 2.
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim == 1:
        positions = positions[:, None]
    if positions.ndim != 2 or positions.shape[0] < 2 or not np.all(np.isfinite(positions)):
        raise ValueError(
            f"positions: expected a finite (N, d) array with N >= 2, got {positions.shape}"
        )
    total_variation = np.sum(np.abs(np.diff(positions, axis=0)), axis=0)
    net = np.abs(positions[-1] - positions[0])
    return float(np.sum(np.maximum(total_variation - net, 0.0) / 2.0))


def time_to_goal(
    t_gen: ArrayLike,
    generated: ArrayLike,
    t_obs: ArrayLike,
    observed: ArrayLike,
    tolerance_m: float = GOAL_TOLERANCE_M,
    t_start: float | None = None,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
) -> float | None:
    """First time after motion start from which the generated hand stays near the observed hand.

    .. math::

        t_{goal} = \\min \\{ t_k - t_{start} : \\lVert x^{gen}(t_j) - \\hat g(t_j) \\rVert
        \\le \\epsilon \\;\\; \\forall j \\ge k \\}

    over the generated samples inside the observed time range, with :math:`\\hat g` the observed
    hand de-noised by :func:`smooth_track` (raw marker noise would make the distance flicker
    across :math:`\\epsilon`).

    Parameters
    ----------
    t_gen, generated : array_like
        Generated path, (N,) s and (N, d) m.
    t_obs, observed : array_like
        Observed (giver's) hand, (R,) s and (R, d) m, same clock.
    tolerance_m : float
        :math:`\\epsilon` (m), > 0; 0.02 per docs/metrics.md.
    t_start : float, optional
        Motion start (s); default ``t_gen[0]``.
    half_window_s : float
        Half window of :func:`smooth_track` (s).

    Returns
    -------
    float or None
        :math:`t_{goal}` (s since ``t_start``), or None if the last sample is not within
        tolerance.

    Raises
    ------
    ValueError
        If a path is malformed, the paths do not overlap or ``tolerance_m`` is not positive.
    """
    return time_to_goal_many(
        t_gen, [generated], t_obs, observed, tolerance_m, t_start, half_window_s
    )[0]


def time_to_goal_many(
    t_gen: ArrayLike,
    generated: Sequence[ArrayLike],
    t_obs: ArrayLike,
    observed: ArrayLike,
    tolerance_m: float = GOAL_TOLERANCE_M,
    t_start: float | None = None,
    half_window_s: float = SMOOTHING_HALF_WINDOW_S,
) -> list[float | None]:
    """:func:`time_to_goal` of several generated paths sampled at the same times ``t_gen``.

    The observed hand is de-noised once at those times; each value equals
    :func:`time_to_goal` of that path, bit for bit. ``generated`` is a sequence of (N, d)
    arrays; the other arguments and the errors are those of :func:`time_to_goal`.
    """
    pairs = [_path(t_gen, g, "generated") for g in generated]
    if not pairs:
        return []
    t_gen, checked = pairs[0][0], [g for _, g in pairs]
    t_obs, observed = _path(t_obs, observed, "observed")
    if not tolerance_m > 0.0:
        raise ValueError(f"tolerance_m must be > 0, got {tolerance_m}")
    start = float(t_gen[0]) if t_start is None else float(t_start)
    inside = (t_gen >= t_obs[0]) & (t_gen <= t_obs[-1])
    if not np.any(inside):
        raise ValueError("generated and observed paths have no common time window")
    tq = t_gen[inside]
    goal = smooth_track(t_obs, observed, tq, half_window_s)
    out: list[float | None] = []
    for g in checked:
        distance = np.linalg.norm(g[inside] - goal, axis=1)
        outside = np.flatnonzero(distance > tolerance_m)
        if outside.size == 0:
            out.append(float(tq[0] - start))
        elif outside[-1] == tq.size - 1:
            out.append(None)
        else:
            out.append(float(tq[outside[-1] + 1] - start))
    return out


def peak_speed(t: ArrayLike, positions: ArrayLike) -> float:
    """Largest speed along a sampled path.

    .. math::

        v_{peak} = \\max_k \\frac{\\lVert x_{k+1} - x_k \\rVert}{t_{k+1} - t_k}

    (finite differences between consecutive samples, exact for piecewise-linear paths).

    Parameters
    ----------
    t : array_like, shape (N,)
        Times (s), strictly increasing.
    positions : array_like, shape (N, d)
        Positions (m).

    Returns
    -------
    float
        Peak speed (m/s).
    """
    t, positions = _path(t, positions, "path")
    return float(np.max(np.linalg.norm(np.diff(positions, axis=0), axis=1) / np.diff(t)))
