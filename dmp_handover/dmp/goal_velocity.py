"""Causal estimate of the goal's velocity for the term of eq 11."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


class GoalVelocityEstimator:
    r"""Filtered backward difference of a sampled goal (a "dirty derivative").

    .. math::

        \hat{\dot g}_k = \hat{\dot g}_{k-1} + \left(1 - e^{-\Delta t_k / T}\right)
        \left(\frac{g_k - g_{k-1}}{\Delta t_k} - \hat{\dot g}_{k-1}\right),
        \qquad T = \frac{1}{2 \pi f_c}

    A first-order low-pass at the cutoff :math:`f_c` on the backward difference, discretised
    exactly for each sample interval, so jittery and non-uniform sampling (mocap, Kinect at
    30 Hz, dropped frames) is handled without resampling. It is causal (uses only past and
    present samples), exact in steady state for a goal moving at constant velocity, and lags
    by about :math:`T` (32 ms at 5 Hz) on a change of velocity. A sample at the same time as the
    previous one is ignored; a time that goes back (an out-of-order stamp, a looping recording)
    restarts the estimate from that sample.

    Parameters
    ----------
    n_dims : int
        Dimension of the goal.
    cutoff_hz : float
        Cutoff frequency :math:`f_c` (Hz), > 0. Human hand motion in a reach is mostly below
        2-3 Hz; 5 Hz passes it and attenuates mocap/Kinect noise.
    """

    def __init__(self, n_dims: int, cutoff_hz: float = 5.0) -> None:
        if int(n_dims) != n_dims or n_dims < 1:
            raise ValueError(f"n_dims must be a positive integer, got {n_dims!r}")
        if not (cutoff_hz > 0.0 and math.isfinite(cutoff_hz)):
            raise ValueError(f"cutoff_hz must be positive and finite, got {cutoff_hz!r}")
        self.n_dims = int(n_dims)
        self.cutoff_hz = float(cutoff_hz)
        self._time_constant = 1.0 / (2.0 * math.pi * self.cutoff_hz)
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next sample starts a new estimate at zero velocity."""
        self._last_time = math.nan
        self._last_goal = [0.0] * self.n_dims
        self._estimate = [0.0] * self.n_dims

    @property
    def velocity(self) -> NDArray[np.float64]:
        """The current estimate (units of the goal per second), shape (d,)."""
        return np.array(self._estimate)

    def update_many(self, t: ArrayLike, goals: ArrayLike) -> NDArray[np.float64]:
        """:meth:`update` with each sample in turn; the estimates after each, shape (n, d).

        The same arithmetic in the same order on plain floats (identical results), without
        the per-call conversions: for recordings, where it is called for every sample.
        """
        times = np.asarray(t, dtype=float).reshape(-1)
        values = np.asarray(goals, dtype=float).reshape(len(times), -1)
        if values.shape[1] != self.n_dims:
            raise ValueError(f"goals must have {self.n_dims} columns, got {values.shape[1]}")
        if not (np.all(np.isfinite(values)) and np.all(np.isfinite(times))):
            raise ValueError("t and goals must be finite")
        out = []
        time_constant = self._time_constant
        estimate = list(self._estimate)
        last_time, last = self._last_time, self._last_goal
        for ti, gi in zip(times.tolist(), values.tolist(), strict=True):
            dt = ti - last_time
            if math.isnan(dt) or dt < 0.0:  # first sample, or time went back: start again
                estimate = [0.0] * self.n_dims
                last_time, last = ti, gi
            elif dt > 0.0:
                gain = -math.expm1(-dt / time_constant)
                estimate = [
                    e + gain * ((g - p) / dt - e)
                    for e, g, p in zip(estimate, gi, last, strict=True)
                ]
                last_time, last = ti, gi
            out.append(estimate)
        self._estimate, self._last_time, self._last_goal = list(estimate), last_time, last
        return np.array(out, dtype=float).reshape(len(times), self.n_dims)

    def update(self, t: float, goal: ArrayLike) -> NDArray[np.float64]:
        """Take the goal observed at time ``t`` (s); return the velocity estimate (d,)."""
        values = np.asarray(goal, dtype=float).reshape(-1).tolist()
        if len(values) != self.n_dims or not all(math.isfinite(v) for v in values):
            raise ValueError(f"goal must hold {self.n_dims} finite values, got {values}")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        dt = t - self._last_time
        if math.isnan(dt) or dt < 0.0:  # first sample, or time went back: start again
            self.reset()
            self._last_time = t
            self._last_goal = values
            return self.velocity
        if dt == 0.0:
            return self.velocity
        gain = -math.expm1(-dt / self._time_constant)
        estimate = self._estimate
        last = self._last_goal
        for j in range(self.n_dims):
            estimate[j] += gain * ((values[j] - last[j]) / dt - estimate[j])
        self._last_time = t
        self._last_goal = values
        return self.velocity
