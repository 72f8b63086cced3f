"""The canonical system: the phase variable shared by all transformation systems (eq 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def phase(t: ArrayLike, tau: float, alpha: float) -> NDArray[np.float64]:
    r"""Phase of the canonical system at time ``t``, in closed form.

    The canonical system (eq 4) and its analytical solution with :math:`s(0) = 1`:

    .. math::

        \tau \dot{s} = -\alpha s \quad\Longrightarrow\quad s(t) = e^{-\alpha t / \tau}

    Parameters
    ----------
    t : array_like
        Time since the start of the motion, in seconds.
    tau : float
        Temporal scaling, the duration of the demonstration (s), > 0.
    alpha : float
        Decay rate, > 0. ``alpha = 4`` gives :math:`s(\tau) \approx 0.018`.

    Returns
    -------
    s : ndarray
        Phase, same shape as ``t``, in (0, 1] for t >= 0.
    """
    return np.exp(-(alpha / tau) * np.asarray(t, dtype=float))


@dataclass(frozen=True)
class CanonicalSystem:
    r"""The canonical system :math:`\tau \dot{s} = -\alpha s` (eq 4, eq 7c).

    One canonical system drives every dimension of a multi-dimensional DMP; the phase removes
    the explicit time dependency of the forcing term and scales the motion in time with tau.

    Parameters
    ----------
    tau : float
        Temporal scaling (s): the duration of the demonstration, :math:`t_f - t_0`.
    alpha : float
        Decay rate of the phase.
    """

    tau: float
    alpha: float

    def phase(self, t: ArrayLike) -> NDArray[np.float64]:
        """Phase :math:`s(t) = e^{-\\alpha t/\\tau}` (analytical solution of eq 4)."""
        return phase(t, self.tau, self.alpha)

    def phase_rate(self, t: ArrayLike) -> NDArray[np.float64]:
        r"""Time derivative :math:`\dot{s} = -\frac{\alpha}{\tau} s(t)` (eq 4)."""
        return -(self.alpha / self.tau) * self.phase(t)

    def time_of_phase(self, s: ArrayLike) -> NDArray[np.float64]:
        r"""Inverse of the phase: :math:`t = -\frac{\tau}{\alpha} \ln s`."""
        return -(self.tau / self.alpha) * np.log(np.asarray(s, dtype=float))
