r"""Temporal coupling: the DMP's duration adapted online to the partner's predicted arrival.

A human taker times its reach to the giver's: it arrives when the giver's hand does. The DMP
of the paper runs at its demonstration's pace, :math:`\tau = \tau_0`. Here tau is chosen,
every cycle, so that the DMP reaches the normalised time at which its demonstration arrived,
:math:`u_a` (:func:`demonstration_arrival`), at the partner's predicted arrival time
:math:`t_a` (e.g. :class:`~dmp_handover.perception.reach_prediction.ReachPredictor`). With the
normalised time :math:`u` integrated as :math:`\dot u = 1/\tau(t)`
(:meth:`~dmp_handover.dmp.integrator.DMPIntegrator.set_tau`) and tau held from now on,

.. math::

    u + \frac{t_a - t}{\tau} = u_a \quad\Longrightarrow\quad
    \tau^* = \frac{t_a - t}{u_a - u} .

Bounds (:class:`TimingLimits`): the rest of the motion, a distance :math:`d` to the goal in a
time :math:`R = \tau (u_a - u)`, must stay inside the robot's limits; for a minimum-jerk-like
profile the peak speed is :math:`1.875\,d/R` and the peak acceleration
:math:`5.77\,d/R^2` (Flash and Hogan 1985), so

.. math::

    \tau \ge \frac{1}{u_a - u}\max\left(\frac{1.875\,d}{v_{\max}},
    \sqrt{\frac{5.77\,d}{a_{\max}}}\right)

(an estimate for the DMP's own profile; the safety envelope enforces the limits in any case;
:math:`u_a - u` is floored at :data:`MIN_REMAINING_U`, the goal attractor's settling time, and
the bound is capped at :math:`\tau_0`: it stops the coupling from shortening tau, it never
lengthens tau beyond the demonstration's for a goal still far away), and
:math:`\tau \in [r_{\min}\tau_0, r_{\max}\tau_0]` (hard: it wins over the speed bound) keeps
the motion a recognisable version of the demonstration. Smoothness: the velocity
:math:`\dot x = v/\tau` scales by
:math:`\tau_{old}/\tau_{new}` at a change, so tau moves toward its target at most at
``max_tau_rate`` (s per s), and changes smaller than ``quantum`` (relative) are not applied
(each new tau costs the integrator a new step map).

Start (``auto_start``): with the nominal tau the motion takes :math:`\tau_0 u_a` to arrive, so
:meth:`TimingCoupler.should_start` starts it once the partner's predicted arrival is that close
(a taker starts when the giver's reach is under way, not before it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["TimingCoupler", "TimingLimits", "demonstration_arrival"]

#: Peak speed and peak acceleration of a minimum-jerk motion over distance d in time T, in
#: units of d / T and d / T^2 (Flash and Hogan 1985): 15/8 and 10 / sqrt(3).
MINIMUM_JERK_PEAK_SPEED = 1.875
MINIMUM_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
#: Shortest rest of a motion in normalised time used by the speed bound: four time constants
#: tau / sqrt(K) of the goal attractor at K = 300 (0.058 each), about its settling time.
MIN_REMAINING_U = 0.25


@dataclass(frozen=True)
class TimingLimits:
    """Bounds of the coupled tau.

    Attributes
    ----------
    max_speed_mps : float
        Peak tool speed (the safety envelope's default, 1.2 m/s).
    max_acceleration_mps2 : float
        Peak tool acceleration, m/s^2 (5: a moderate value for a 7-dof arm carrying an object,
        well below the LWR 4+'s joint limits at handover distances).
    min_tau_ratio, max_tau_ratio : float
        tau stays in ``[min_tau_ratio, max_tau_ratio] * tau0``.
    max_tau_rate : float
        Largest ``|dtau/dt|`` (s/s).
    quantum : float
        Smallest relative change of tau applied.
    min_interval_s : float
        Shortest time between two changes of tau (each costs the integrator a new set of step
        maps, about a millisecond; held for 40 ms the cost is spread over 20 cycles at 500 Hz).
    """

    max_speed_mps: float = 1.2
    max_acceleration_mps2: float = 5.0
    min_tau_ratio: float = 0.5
    max_tau_ratio: float = 2.0
    max_tau_rate: float = 0.5
    quantum: float = 0.005
    min_interval_s: float = 0.04

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"TimingLimits.{name} must be positive and finite, got {value!r}")
        if not self.min_tau_ratio <= 1.0 <= self.max_tau_ratio:
            raise ValueError("TimingLimits: min_tau_ratio <= 1 <= max_tau_ratio expected, got "
                             f"{self.min_tau_ratio}, {self.max_tau_ratio}")


def demonstration_arrival(t: ArrayLike, y: ArrayLike, tolerance_m: float = 0.02) -> float:
    """Normalised time at which a demonstration arrives: from then on it stays within
    ``tolerance_m`` of its end point (the ``arrival_time_error_s`` rule).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), increasing.
    y : array_like, shape (T, d)
        Positions.

    Returns
    -------
    u_a : float
        In (0, 1]: ``(t_arrival - t[0]) / (t[-1] - t[0])``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float).reshape(len(t), -1)
    if len(t) < 2 or not t[-1] > t[0]:
        raise ValueError("demonstration_arrival: t must hold at least two increasing times")
    away = np.linalg.norm(y - y[-1], axis=1) > tolerance_m
    last_away = np.flatnonzero(away)
    k = int(last_away[-1]) + 1 if len(last_away) else 0
    return max(float((t[k] - t[0]) / (t[-1] - t[0])), 1e-3)


class TimingCoupler:
    """Online tau of a DMP from the partner's predicted arrival time (module docstring).

    Parameters
    ----------
    tau : float
        The demonstration's tau0 (s).
    arrival_u : float
        Normalised time at which the DMP arrives (:func:`demonstration_arrival`; 1 = its end).
    limits : TimingLimits, optional

    Examples
    --------
    Each control cycle (``timing: coupled``), after the predictor's update::

        if estimate.reliable:
            integrator.set_tau(coupler.update(now, integrator.normalised_time,
                                              distance_to_goal, estimate.arrival_time))
    """

    def __init__(
        self, tau: float, arrival_u: float = 1.0, limits: TimingLimits | None = None
    ) -> None:
        if not (tau > 0.0 and math.isfinite(tau)):
            raise ValueError(f"tau must be positive and finite, got {tau!r}")
        if not (0.0 < arrival_u <= 1.0):
            raise ValueError(f"arrival_u must be in (0, 1], got {arrival_u!r}")
        self.tau0 = float(tau)
        self.arrival_u = float(arrival_u)
        self.limits = limits or TimingLimits()
        self._tau = self.tau0
        self._last_time = math.nan

    @property
    def tau(self) -> float:
        """The tau last returned (tau0 before the first update)."""
        return self._tau

    def bounds(self, u: float, remaining_distance: float) -> tuple[float, float]:
        """Lowest and highest tau allowed at normalised time ``u`` with ``remaining_distance``
        (m) to the goal (module docstring); the speed bound is capped at tau0."""
        lim = self.limits
        low = lim.min_tau_ratio * self.tau0
        high = lim.max_tau_ratio * self.tau0
        # the rest of the motion lasts at least the goal attractor's settling time (its time
        # constant is tau / sqrt(K) ~ 0.06 tau; MIN_REMAINING_U is four of them), however
        # close u is to u_a: without this floor the bound diverges as u -> u_a and a goal
        # still d away freezes the DMP (tau -> inf)
        left = max(self.arrival_u - u, MIN_REMAINING_U)
        d = max(float(remaining_distance), 0.0)
        if d > 0.0:
            by_acceleration = MINIMUM_JERK_PEAK_ACCELERATION * d / lim.max_acceleration_mps2
            shortest = max(MINIMUM_JERK_PEAK_SPEED * d / lim.max_speed_mps,
                           math.sqrt(by_acceleration))
            # the bound keeps the coupling from shortening tau below what the limits allow; it
            # never lengthens tau beyond the demonstration's (at tau0 the motion is the paper's,
            # whose limits the safety envelope enforces): early in a handover the goal is far
            # (the partner has not come yet), and a bound on that distance would slow the
            # whole motion down
            low = max(low, min(shortest / left, self.tau0))
        return low, high

    def target(self, now: float, u: float, remaining_distance: float,
               arrival_time: float) -> float:
        """The bounded tau that arrives at ``arrival_time`` (s), before rate limiting; the
        current tau when there is nothing to couple to (no arrival time, or past ``arrival_u``)."""
        low, high = self.bounds(u, remaining_distance)
        left = self.arrival_u - u
        if not math.isfinite(arrival_time) or left <= 1e-6:
            wanted = self._tau
        else:
            wanted = (arrival_time - now) / left if arrival_time > now else low
        return min(max(wanted, low), high)

    def update(self, now: float, u: float, remaining_distance: float,
               arrival_time: float) -> float:
        """The tau to use from ``now`` (s): toward :meth:`target`, rate-limited, quantised.

        Parameters
        ----------
        now : float
            Current time (s), the clock of ``arrival_time``.
        u : float
            The integrator's normalised time
            (:attr:`~dmp_handover.dmp.integrator.DMPIntegrator.normalised_time`).
        remaining_distance : float
            Distance from the DMP's position to its goal (m).
        arrival_time : float
            Predicted arrival of the partner (s); nan: keep tau.
        """
        lim = self.limits
        low, high = self.bounds(u, remaining_distance)
        outside = not low <= self._tau <= high
        elapsed = now - self._last_time if math.isfinite(self._last_time) else math.inf
        if not outside and elapsed < lim.min_interval_s:
            return self._tau
        wanted = self.target(now, u, remaining_distance, arrival_time)
        step = lim.max_tau_rate * (min(elapsed, 1.0) if math.isfinite(elapsed)
                                   else lim.min_interval_s)
        proposed = min(max(wanted, self._tau - step), self._tau + step)
        # a bound the rate limit would violate (the remaining distance grew) is obeyed first
        proposed = min(max(proposed, low), high)
        if outside or abs(proposed - self._tau) >= lim.quantum * self._tau:
            self._tau = proposed
            self._last_time = now
        return self._tau

    def start_time(self, arrival_time: float) -> float:
        """When a motion at the nominal tau should start to arrive at ``arrival_time``."""
        return arrival_time - self.tau0 * self.arrival_u

    def should_start(self, now: float, arrival_time: float) -> bool:
        """``auto_start``: whether to start the motion now (the predicted arrival is no
        farther than the nominal motion's duration); False without a prediction."""
        return math.isfinite(arrival_time) and now >= self.start_time(arrival_time)
