"""Movement onset: the first time a tracked point starts moving and keeps moving.

One rule, used online (:class:`OnsetDetector`, e.g. the partner's hand in ``dmp_node``) and
offline (:func:`detect_onset`, e.g. when the receiver starts moving in a mocap recording):

1. Velocity by a least-squares line through the samples of the last ``window_s`` seconds (at
   least the previous sample; no estimate until the samples span half a window), dated at the
   window's mean sample time. The least-squares slope is the exact velocity at that time for
   any motion of constant acceleration, so it has no lag and no bias for smooth motion, and
   averages the noise of every sample in the window.
2. Speed: the velocity's norm, or with a ``direction`` only its component along that direction
   (motion away from it counts as none).
3. Onset: the speed stays at or above ``speed_threshold_mps`` for ``duration_s``; the onset time
   is the time of the first estimate of that run.

Defaults, for 100 Hz mocap with sub-millimetre noise (std sigma_p <= 1 mm per axis):

- ``window_s = 0.1`` (11 samples): the slope's noise is sigma_p / sqrt(sum (t_i - t_mean)^2)
  = sigma_p / (0.01 s * sqrt(11 * 120 / 12)) ~ 9.5 sigma_p per second, <= 9.5 mm/s per axis.
- ``speed_threshold_mps = 0.05``: 5.3 standard deviations of that noise, so a still hand
  essentially never exceeds it (the norm of 3-D Gaussian noise exceeds 5.3 sigma with
  probability ~1e-6), while a handover reach (peak speed ~0.5-1.5 m/s) passes it within its
  first ~10 % of duration.
- ``duration_s = 0.1``: a single-sample glitch moves the slope with a sign that flips as the
  window passes over it, so it cannot hold the speed above the threshold for a whole window.
- ``max_gap_s = 0.25``: a longer gap (missing messages) forgets the history: the speed across
  it is unknown.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_DURATION_S",
    "DEFAULT_MAX_GAP_S",
    "DEFAULT_SPEED_THRESHOLD_MPS",
    "DEFAULT_WINDOW_S",
    "TIME_TOLERANCE_S",
    "OnsetDetector",
    "detect_onset",
]

DEFAULT_SPEED_THRESHOLD_MPS = 0.05
DEFAULT_DURATION_S = 0.1
DEFAULT_WINDOW_S = 0.1
DEFAULT_MAX_GAP_S = 0.25
#: Times closer than this (s) compare as equal in the window, gap and duration rules: a sample
#: exactly ``window_s`` old (a 30 Hz camera, a 0.1 s window) is in the window on every clock,
#: where the round-off of clock times (2.4e-7 s near 1.7e9 s since the epoch) put it in or out
#: depending on the clock's epoch (the onset of one recording moved by 0.2 s between the
#: recording's clock and the system clock). Far below any sampling period.
TIME_TOLERANCE_S = 1e-6


def _nonnegative(value: float, name: str, strict: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (strict and value == 0.0):
        bound = "> 0" if strict else ">= 0"
        raise ValueError(f"{name}: must be a finite value {bound}, got {value}")
    return value


class OnsetDetector:
    """Online movement-onset detection (the rule of the module docstring).

    .. math::

        \\hat{v}_k = \\frac{\\sum_i (t_i - \\bar{t})(p_i - \\bar{p})}{\\sum_i (t_i - \\bar{t})^2},
        \\quad s_k = \\lVert \\hat{v}_k \\rVert \\ \\text{or}\\ \\hat{v}_k \\cdot \\hat{d},
        \\quad t_{onset} = \\bar{t}_j \\ \\text{if}\\ s_k \\ge s_{th}\\ \\forall k:
        \\bar{t}_j \\le \\bar{t}_k \\le \\bar{t}_j + T_d

    Parameters
    ----------
    speed_threshold_mps : float
        :math:`s_{th}`, m/s (> 0).
    duration_s : float
        :math:`T_d`, seconds (>= 0): how long the speed must stay above the threshold.
    direction : array_like, shape (d,), optional
        Only motion toward this direction counts (normalised here).
    window_s : float
        Length of the velocity-estimation window, seconds (> 0).
    max_gap_s : float
        A longer interval between samples forgets the history, seconds (> 0).

    Raises
    ------
    ValueError
        If a parameter is out of range or ``direction`` is zero or not finite.
    """

    def __init__(
        self,
        speed_threshold_mps: float = DEFAULT_SPEED_THRESHOLD_MPS,
        duration_s: float = DEFAULT_DURATION_S,
        direction: ArrayLike | None = None,
        window_s: float = DEFAULT_WINDOW_S,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
    ) -> None:
        self.speed_threshold_mps = _nonnegative(speed_threshold_mps, "speed_threshold_mps", True)
        self.duration_s = _nonnegative(duration_s, "duration_s")
        self.window_s = _nonnegative(window_s, "window_s", True)
        self.max_gap_s = _nonnegative(max_gap_s, "max_gap_s", True)
        self.direction: NDArray[np.float64] | None = None
        if direction is not None:
            d = np.asarray(direction, dtype=float).reshape(-1)
            norm = float(np.linalg.norm(d)) if np.all(np.isfinite(d)) else 0.0
            if d.size == 0 or norm < 1e-12:
                raise ValueError(f"direction: must be a finite non-zero vector, got {d.tolist()}")
            self.direction = d / norm
        self._samples: deque[tuple[float, NDArray[np.float64]]] = deque()
        self._run_start: float | None = None
        self._onset_time: float | None = None
        self._speed: float | None = None

    @property
    def onset_time(self) -> float | None:
        """Time of the onset once detected (seconds, the samples' clock), else None."""
        return self._onset_time

    @property
    def detected(self) -> bool:
        """True once an onset has been detected (until :meth:`reset`)."""
        return self._onset_time is not None

    @property
    def speed(self) -> float | None:
        """The last speed estimate (m/s; signed along ``direction`` if given), or None."""
        return self._speed

    def reset(self) -> None:
        """Forget the samples and any detected onset."""
        self._samples.clear()
        self._run_start = None
        self._onset_time = None
        self._speed = None

    def update(self, t: float, position: ArrayLike) -> bool:
        """Add a sample; return True once the onset has been detected.

        Never raises on sample content: a non-finite time or position, or a position of another
        dimension than ``direction``, is ignored; a time equal to the previous one is ignored;
        an earlier time (a clock that jumped back) resets the detector first.

        Parameters
        ----------
        t : float
            Sample time, seconds.
        position : array_like, shape (d,)
            Position, metres.

        Returns
        -------
        bool
            Whether the onset has been detected (then :attr:`onset_time` is set).
        """
        if self._onset_time is not None:
            return True
        try:
            t = float(t)
            p = np.array(position, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return False
        if not math.isfinite(t) or p.size == 0 or not np.all(np.isfinite(p)):
            return False
        if self.direction is not None and p.shape != self.direction.shape:
            return False
        tol = TIME_TOLERANCE_S
        if self._samples:
            last_t, last_p = self._samples[-1]
            if p.shape != last_p.shape or t < last_t:
                self.reset()
            elif t == last_t:
                return False
            elif t - last_t > self.max_gap_s + tol:
                self._samples.clear()
                self._run_start = None
        self._samples.append((t, p))
        while len(self._samples) > 2 and self._samples[0][0] < t - self.window_s - tol:
            self._samples.popleft()
        if len(self._samples) < 2 or t - self._samples[0][0] < 0.5 * self.window_s - tol:
            return False  # too short a history (start, reset, after a long gap): no estimate
        times = np.fromiter((s[0] for s in self._samples), float, len(self._samples))
        points = np.stack([s[1] for s in self._samples])
        t_mean = float(times.mean())
        centred = times - t_mean
        velocity = centred @ (points - points.mean(axis=0)) / float(centred @ centred)
        if self.direction is None:
            speed = float(np.linalg.norm(velocity))
        else:
            speed = float(velocity @ self.direction)
        self._speed = speed
        if speed < self.speed_threshold_mps:
            self._run_start = None
            return False
        if self._run_start is None:
            self._run_start = t_mean
        if t_mean - self._run_start >= self.duration_s - tol:
            self._onset_time = self._run_start
            return True
        return False


def detect_onset(
    t: ArrayLike,
    positions: ArrayLike,
    speed_threshold_mps: float = DEFAULT_SPEED_THRESHOLD_MPS,
    duration_s: float = DEFAULT_DURATION_S,
    direction: ArrayLike | None = None,
    window_s: float = DEFAULT_WINDOW_S,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> float | None:
    """The movement onset of a recorded trajectory (the :class:`OnsetDetector` rule, offline).

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times, seconds (any spacing, gaps allowed).
    positions : array_like, shape (N,) or (N, d)
        Positions, metres.
    speed_threshold_mps, duration_s, direction, window_s, max_gap_s
        As for :class:`OnsetDetector` (defaults justified in the module docstring).

    Returns
    -------
    float or None
        The onset time (on the clock of ``t``), or None if the point never starts moving.

    Raises
    ------
    ValueError
        If ``t`` is not strictly increasing and finite, ``positions`` does not match it or is not
        finite, or a parameter is out of range.
    """
    times = np.asarray(t, dtype=float)
    if times.ndim != 1:
        raise ValueError(f"t: expected shape (N,), got {times.shape}")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0.0):
        raise ValueError("t: must be finite and strictly increasing")
    points = np.asarray(positions, dtype=float)
    if points.ndim == 1:
        points = points[:, None]
    if points.ndim != 2 or points.shape[0] != times.shape[0]:
        raise ValueError(
            f"positions: expected shape ({times.shape[0]},) or ({times.shape[0]}, d), "
            f"got {np.shape(positions)}"
        )
    if not np.all(np.isfinite(points)):
        raise ValueError("positions: must be finite")
    if direction is not None and np.asarray(direction).reshape(-1).shape != (points.shape[1],):
        raise ValueError(
            f"direction: expected {points.shape[1]} components, got {np.shape(direction)}"
        )
    # the parameters' checks, and the direction normalised, as online
    detector = OnsetDetector(speed_threshold_mps, duration_s, direction, window_s, max_gap_s)
    return _onset_vectorised(times, points, detector)


def _speed_estimates(
    times: NDArray[np.float64], points: NDArray[np.float64], detector: OnsetDetector
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]] | None:
    """The speed estimates of :meth:`OnsetDetector.update` over a whole recording, as arrays:
    ``(t_mean, speed, segment)`` of every sample that gives one (same rule, same windows; sums
    in another order, so speeds equal to round-off), or None if none does.

    Sample k's window is the samples from ``j_k = min(k - 1, max(s_k, i_k))`` to k, with
    ``s_k`` the first sample after the last gap longer than ``max_gap_s`` and ``i_k`` the
    first sample at or after ``t_k - window_s`` (both to :data:`TIME_TOLERANCE_S`; the online
    deque keeps at least two); it
    gives an estimate when it spans at least half a window. ``segment`` is ``s_k``.
    """
    n = len(times)
    if n < 2:
        return None
    tol = TIME_TOLERANCE_S
    gaps = np.flatnonzero(np.diff(times) > detector.max_gap_s + tol) + 1
    segment_start = np.zeros(n, dtype=np.int64)
    segment_start[gaps] = gaps
    segment_start = np.maximum.accumulate(segment_start)
    k = np.arange(n)
    first = np.searchsorted(times, times - detector.window_s - tol, side="left")
    first = np.minimum(k - 1, np.maximum(segment_start, first))
    span = times - times[np.maximum(first, 0)]
    estimate = (k > segment_start) & (span >= 0.5 * detector.window_s - tol)
    if not estimate.any():
        return None
    k, first = k[estimate], first[estimate]
    width = int(np.max(k - first)) + 1
    rows = first[:, None] + np.arange(width)
    inside = rows <= k[:, None]
    rows = np.minimum(rows, k[:, None])
    count = inside.sum(axis=1)
    t_win = np.where(inside, times[rows], 0.0)
    t_mean = t_win.sum(axis=1) / count
    centred = np.where(inside, t_win - t_mean[:, None], 0.0)
    p_win = points[rows]  # (m, width, d)
    p_mean = np.where(inside[..., None], p_win, 0.0).sum(axis=1) / count[:, None]
    velocity = np.einsum("mw,mwd->md", centred, p_win - p_mean[:, None, :])
    velocity /= np.einsum("mw,mw->m", centred, centred)[:, None]
    if detector.direction is None:
        speed = np.linalg.norm(velocity, axis=1)
    else:
        speed = velocity @ detector.direction
    return t_mean, speed, segment_start[k]


def _runs(speed: NDArray, segment: NDArray, threshold: float) -> tuple[NDArray, NDArray]:
    """``(fast, run_first)``: estimates at or above the threshold, and the index of the first
    estimate of the run each belongs to (runs within a segment; samples without an estimate
    neither break nor extend a run, as online)."""
    fast = speed >= threshold
    starts = fast & np.r_[True, ~fast[:-1] | (segment[1:] != segment[:-1])]
    run_first = np.maximum.accumulate(np.where(starts, np.arange(len(speed)), -1))
    return fast, run_first


def _onset_vectorised(times: NDArray[np.float64], points: NDArray[np.float64],
                      detector: OnsetDetector) -> float | None:  # fmt: skip
    """:meth:`OnsetDetector.update` over a whole recording, as arrays (see
    :func:`_speed_estimates`)."""
    estimates = _speed_estimates(times, points, detector)
    if estimates is None:
        return None
    t_mean, speed, segment = estimates
    fast, run_first = _runs(speed, segment, detector.speed_threshold_mps)
    elapsed = t_mean - t_mean[np.maximum(run_first, 0)]
    held = fast & (elapsed >= detector.duration_s - TIME_TOLERANCE_S)
    if not held.any():
        return None
    return float(t_mean[run_first[int(np.argmax(held))]])
