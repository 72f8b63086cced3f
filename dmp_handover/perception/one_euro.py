"""The One Euro filter: an adaptive low-pass filter for noisy, low-latency tracking.

Casiez, G., Roussel, N., Vogel, D. (2012). "1€ Filter: A Simple Speed-based Low-pass Filter for
Noisy Input in Interactive Systems". Proceedings of CHI 2012, pp. 2527-2530.
https://doi.org/10.1145/2207676.2208639

A first-order low-pass filter whose cutoff grows with the signal's speed: at rest the cutoff is
low (little jitter), in fast motion it is high (little lag).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["OneEuroFilter", "smoothing_factor"]


def smoothing_factor(dt: float, cutoff_hz: float) -> float:
    """The exponential smoothing factor of a first-order low-pass filter sampled after ``dt``.

    .. math::

        \\alpha = \\frac{1}{1 + \\tau / T_e}, \\qquad \\tau = \\frac{1}{2 \\pi f_c}

    (Casiez et al. 2012, eq. for :math:`\\alpha`; :math:`T_e` the sampling period.)

    Parameters
    ----------
    dt : float
        Time since the previous sample, seconds (> 0).
    cutoff_hz : float
        Cutoff frequency, Hz (> 0).

    Returns
    -------
    float
        :math:`\\alpha \\in (0, 1)`.
    """
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt)


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: must be a finite value > 0, got {value}")
    return value


class OneEuroFilter:
    """One Euro filter of a vector signal with non-uniform sampling.

    For each sample :math:`x_i` at time :math:`t_i` (:math:`T_e = t_i - t_{i-1}`):

    .. math::

        \\dot{x}_i = \\frac{x_i - x_{i-1}}{T_e}, \\quad
        \\hat{\\dot{x}}_i = \\hat{\\dot{x}}_{i-1}
            + \\alpha(T_e, f_d)\\,(\\dot{x}_i - \\hat{\\dot{x}}_{i-1}), \\\\
        f_c = f_{c,\\min} + \\beta \\,\\lVert \\hat{\\dot{x}}_i \\rVert, \\quad
        \\hat{x}_i = \\hat{x}_{i-1} + \\alpha(T_e, f_c)\\,(x_i - \\hat{x}_{i-1}).

    The derivative is taken between consecutive raw samples, as in the authors' reference
    implementation. The first sample after construction or :meth:`reset` passes through
    unchanged. For a
    vector signal the cutoff uses the norm of the filtered derivative (the speed), so all
    components share one cutoff and the filter commutes with rotations of the frame (filtering
    in the camera frame or in ``lwr_base`` gives the same path). For a scalar this is exactly
    Casiez et al.'s filter.

    Parameters
    ----------
    min_cutoff : float
        :math:`f_{c,\\min}`, Hz (> 0): the cutoff at rest; lower means less jitter, more lag.
    beta : float
        :math:`\\beta`, Hz per unit of speed (>= 0; for positions in metres, Hz·s/m): how much
        the cutoff rises with speed; higher means less lag in fast motion.
    d_cutoff : float
        :math:`f_d`, Hz (> 0): cutoff of the derivative's low-pass filter.

    Raises
    ------
    ValueError
        If a parameter is out of range.
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0) -> None:
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.d_cutoff = d_cutoff
        self._value: NDArray[np.float64] | None = None
        self._raw: NDArray[np.float64] | None = None
        self._derivative: NDArray[np.float64] | None = None
        self._time: float | None = None

    # Parameters may be changed between samples (e.g. from a ROS parameter callback).
    @property
    def min_cutoff(self) -> float:
        """Cutoff at rest, Hz."""
        return self._min_cutoff

    @min_cutoff.setter
    def min_cutoff(self, value: float) -> None:
        self._min_cutoff = _positive(value, "min_cutoff")

    @property
    def beta(self) -> float:
        """Cutoff slope, Hz per unit of speed."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        value = float(value)
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"beta: must be a finite value >= 0, got {value}")
        self._beta = value

    @property
    def d_cutoff(self) -> float:
        """Cutoff of the derivative filter, Hz."""
        return self._d_cutoff

    @d_cutoff.setter
    def d_cutoff(self, value: float) -> None:
        self._d_cutoff = _positive(value, "d_cutoff")

    @property
    def value(self) -> NDArray[np.float64] | None:
        """The last filtered value (a copy), or None before the first sample."""
        return None if self._value is None else self._value.copy()

    @property
    def time(self) -> float | None:
        """Time of the last accepted sample, or None."""
        return self._time

    def reset(self) -> None:
        """Forget the state: the next sample passes through unchanged."""
        self._value = None
        self._raw = None
        self._derivative = None
        self._time = None

    def filter(self, t: float, x: ArrayLike) -> NDArray[np.float64]:
        """Filter one sample.

        Parameters
        ----------
        t : float
            Sample time, seconds. Any spacing. A time equal to the previous one leaves the state
            unchanged and returns the current value; a time earlier than the previous one (a
            clock that jumped back, e.g. a looping replay) resets the filter first.
        x : array_like, shape (d,) or scalar
            The sample; must keep the same shape between resets.

        Returns
        -------
        numpy.ndarray
            The filtered value, same shape as ``x``.

        Raises
        ------
        ValueError
            If ``t`` or ``x`` is not finite, or ``x`` changed shape without a reset.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t}")
        x = np.array(x, dtype=float)
        if not np.all(np.isfinite(x)):
            raise ValueError(f"x: must be finite, got {x.tolist()}")
        if self._value is not None and x.shape != self._value.shape:
            raise ValueError(
                f"x: shape {x.shape} differs from the filtered shape {self._value.shape}"
            )
        if self._time is not None and t < self._time:
            self.reset()
        if self._value is None or self._raw is None or self._time is None:
            self._value = x
            self._raw = x
            self._derivative = np.zeros_like(x)
            self._time = t
            return x.copy()
        dt = t - self._time
        if dt == 0.0:
            return self._value.copy()
        assert self._derivative is not None
        raw_derivative = (x - self._raw) / dt
        self._derivative = self._derivative + smoothing_factor(dt, self._d_cutoff) * (
            raw_derivative - self._derivative
        )
        cutoff = self._min_cutoff + self._beta * float(np.linalg.norm(self._derivative))
        self._value = self._value + smoothing_factor(dt, cutoff) * (x - self._value)
        self._raw = x
        self._time = t
        return self._value.copy()

    __call__ = filter

    def __repr__(self) -> str:
        return (
            f"OneEuroFilter(min_cutoff={self._min_cutoff}, beta={self._beta}, "
            f"d_cutoff={self._d_cutoff})"
        )
