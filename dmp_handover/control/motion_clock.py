r"""The motion's time is the clock's time: the DMP integrated on a fixed grid up to ``now``.

A control loop on a real clock does not tick at its nominal period: it jitters, runs steadily
slow, stalls, or catches up in bursts. So the motion is not advanced by "one period per tick":
the controller keeps the goals it observed, stamped with the time it received them
(:class:`GoalHistory`), and each tick integrates the DMP (eq 1-11, :class:`DMPIntegrator`) on a
fixed grid :math:`t_k = t_0 + k h` from where it was up to the tick's time
(:class:`ClockedMotion`):

- step :math:`[t_k, t_{k+1}]` holds the goal (and its velocity estimate, eq 11) observed last
  at or before :math:`t_k`: a zero-order hold, causal (known at :math:`t_k`), so the step
  needs nothing later than :math:`t_k` and can be taken as soon as the clock has passed
  :math:`t_k`;
- at a time :math:`t` inside a step the state is the cubic Hermite interpolant of the two grid
  states (positions and velocities at both ends). Inside a step the goal is constant and the
  solution smooth, so the interpolation error is at most
  :math:`h^4 \max|x^{(4)}| / 384`: for the handover DMPs (K = 300, tau 0.7 s, 0.3 m,
  :math:`|x^{(4)}| \lesssim (\sqrt K/\tau)^4 \cdot 0.3` m) under 10 nm at h = 2 ms.

The grid is the nominal period split into equal parts of at most :data:`MAX_GRID_S`, so the
DMP's precomputed step table (:meth:`DMP.step_table`) is used and every tick at the nominal
rate lands on a grid point. A slow, jittery or bursty loop changes how often the motion is
sampled, never how long it takes; a stall of 0.5 s costs 250 kernel steps of about 2 us.

When the whole goal history is known in advance (a recording: the paper's experiment),
:func:`motion_path` gives what :meth:`ClockedMotion.sample` would at many times at once, the
grid states from one banded solve over the same step maps (equal to round-off).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from dmp_handover.dmp import DMP
from dmp_handover.dmp.integrator import DMPIntegrator, integrate
from dmp_handover.dmp.timing import TimingCoupler

#: Longest grid step, s: the resolution of the goal's zero-order hold. A hand at 1.5 m/s
#: moves 3 mm in 2 ms; the DMP, a second-order low-pass with a time constant of
#: tau / sqrt(K) (about 40 ms), turns a hold delay of at most one step into a lag of well
#: under that.
MAX_GRID_S = 0.002
#: A goal received this long after a grid time still counts as received at it (s): the float
#: resolution of a wall-clock time in seconds (2.4e-7 s at 1.7e9 s), not a physical delay.
TIME_TOLERANCE_S = 1e-6
#: Goals kept at most (a 5 kHz burst for 0.8 s); the oldest go first.
MAX_GOALS = 4096


def grid_period(period_s: float, max_grid_s: float = MAX_GRID_S) -> float:
    """The integration grid for a loop of nominal period ``period_s``: ``period_s / n`` with
    the smallest whole ``n`` that makes it at most ``max_grid_s`` (so ticks at the nominal rate
    fall on grid points)."""
    if not (period_s > 0.0 and math.isfinite(period_s)):
        raise ValueError(f"period_s must be positive and finite, got {period_s!r}")
    return period_s / max(1, math.ceil(period_s / max_grid_s - 1e-9))


def hermite_weights(
    s: float | np.ndarray, h: float
) -> tuple[float | np.ndarray, ...]:
    """Weights of the cubic Hermite interpolant over a step of ``h`` at its fraction ``s``.

    ``(h00, h10, h01, h11, d00, d10, d01, d11)``: the position is
    ``h00 x0 + h10 v0 + h01 x1 + h11 v1`` and the velocity ``d00 x0 + d10 v0 + d01 x1 + d11 v1``
    for the states ``(x0, v0)``, ``(x1, v1)`` at the step's ends. ``s`` a float or an array
    (the same arithmetic either way, so :meth:`ClockedMotion.sample` and :func:`motion_path`
    interpolate bit for bit alike).
    """
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * h, -2 * s3 + 3 * s2, \
        (s3 - s2) * h
    d00, d10 = (6 * s2 - 6 * s) / h, 3 * s2 - 4 * s + 1
    d01, d11 = -d00, 3 * s2 - 2 * s
    return h00, h10, h01, h11, d00, d10, d01, d11


def held_index(received_s: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the goal :meth:`GoalHistory.at` holds at each of ``times``: the last received
    at or before the time (within :data:`TIME_TOLERANCE_S`), the first before it.
    ``received_s`` non-decreasing."""
    index = np.searchsorted(received_s, np.asarray(times, dtype=float) + TIME_TOLERANCE_S,
                            side="right") - 1  # fmt: skip
    return np.maximum(index, 0)


class GoalHistory:
    """The goals observed (bounded), each with its velocity estimate and the time received.

    Lookups (:meth:`at`) are made at non-decreasing times; samples older than the one a lookup
    found are dropped, since no later lookup needs them.
    """

    def __init__(self, maxlen: int = MAX_GOALS) -> None:
        self._samples: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        """Forget every goal."""
        self._samples.clear()

    def append(self, received_s: float, goal: np.ndarray, velocity: np.ndarray) -> None:
        """A goal (3,) and its velocity estimate (3,), m and m/s, received at ``received_s``."""
        self._samples.append((received_s, goal, velocity))

    def latest(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The last goal received ``(received_s, goal, velocity)``, or None."""
        return self._samples[-1] if self._samples else None

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The goal and velocity received last at or before ``t`` (zero-order hold).

        Before the first goal kept: the oldest one (there is none older). Raises IndexError
        when empty.
        """
        samples = self._samples
        limit = t + TIME_TOLERANCE_S
        while len(samples) > 1 and samples[1][0] <= limit:
            samples.popleft()
        _, goal, velocity = samples[0]
        return goal, velocity


class ArrivalHistory:
    """Predicted arrival times by the time they were received, read with the zero-order hold
    of :class:`~dmp_handover.control.GoalHistory` (the last received at or before a time;
    lookups at non-decreasing times)."""

    def __init__(self, maxlen: int = 4096) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        """Forget every arrival."""
        self._samples.clear()

    def append(self, received_s: float, arrival_s: float) -> None:
        """A predicted arrival (s; nan: none) received at ``received_s``."""
        self._samples.append((float(received_s), float(arrival_s)))

    def at(self, t: float) -> float:
        """The arrival received last at or before ``t`` (nan when none)."""
        samples = self._samples
        limit = t + TIME_TOLERANCE_S
        while len(samples) > 1 and samples[1][0] <= limit:
            samples.popleft()
        if not samples or samples[0][0] > limit:
            return math.nan
        return samples[0][1]


class ClockedMotion:
    """One DMP motion that started at ``start_s`` on the node clock, sampled at any time.

    Parameters
    ----------
    dmp : DMP
        The DMP, with the step table at ``grid_s`` computed (:meth:`DMP.step_table`).
    x0 : ndarray, shape (3,)
        Start position, m (at rest).
    start_s : float
        Time of the start on the node clock, s.
    grid_s : float
        Integration grid, s (:func:`grid_period`).
    goals : GoalHistory
        The goals the steps hold (shared with the controller, which appends to it).
    coupling : Coupling, optional
        Temporal coupling (``timing: coupled``): before each grid step tau is set from the
        partner's predicted arrival held at the step's start
        (:class:`~dmp_handover.dmp.timing.TimingCoupler`); None: the demonstration's tau (the
        paper).
    """

    def __init__(
        self, dmp: DMP, x0: np.ndarray, start_s: float, grid_s: float, goals: GoalHistory,
        coupling: Coupling | None = None,
    ) -> None:
        latest = goals.latest()
        self._integrator: DMPIntegrator = dmp.start(
            x0=x0, goal=None if latest is None else latest[1]
        )
        self.start_s = float(start_s)
        self.grid_s = float(grid_s)
        self._goals = goals
        self._k = 0  # grid points integrated: the integrator is at t_k = k * grid_s
        x = self._integrator.position
        self._before = (x, np.zeros_like(x))  # state at t_{k-1} (at t_0 before any step)
        self._after = (x, np.zeros_like(x))  # state at t_k
        self.tau = float(dmp.tau)
        self.coupling = coupling

    @property
    def normalised_time(self) -> float:
        """Normalised time u of the integrator (t / tau at the demonstration's tau)."""
        return self._integrator.normalised_time

    @property
    def current_tau(self) -> float:
        """The tau in force (s): :attr:`tau` unless coupled."""
        return self._integrator.tau

    def completed(self, elapsed: float) -> bool:
        """Whether the motion has run its course: ``elapsed >= tau`` (u >= 1 when coupled)."""
        if self.coupling is None:
            return elapsed >= self.tau
        return self._integrator.normalised_time >= 1.0 - 1e-9

    @property
    def grid_time(self) -> float:
        """Time since the start the integrator has reached, s (a grid point)."""
        return self._k * self.grid_s

    @property
    def phase(self) -> float:
        """Phase of the canonical system (eq 4) at :attr:`grid_time`."""
        return self._integrator.phase

    def sample(self, now_s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Position (3,) m, velocity (3,) m/s and time since the start (s) at ``now_s``.

        Integrates the grid steps up to the first grid point at or after ``now_s`` (each
        holding the goal received last at or before its start), then interpolates.
        """
        elapsed = max(0.0, float(now_s) - self.start_s)
        h = self.grid_s
        needed = math.ceil(elapsed / h - 1e-9)
        integrator, goals = self._integrator, self._goals
        coupling = self.coupling
        while self._k < needed:
            goal, velocity = goals.at(self.start_s + self._k * h)
            if coupling is not None:
                coupling.apply(integrator, self.start_s + self._k * h, goal, self._after[0])
            self._before = self._after
            x = integrator.step(h, goal, velocity)
            self._after = (x, integrator.velocity)
            self._k += 1
        t_after = self._k * h
        if elapsed >= t_after - 1e-12 or self._k == 0:
            return self._after[0], self._after[1], elapsed
        # cubic Hermite between t_{k-1} and t_k, s in [0, 1) (plain floats: a few us)
        (x0, v0), (x1, v1) = self._before, self._after
        s = (elapsed - (t_after - h)) / h
        h00, h10, h01, h11, d00, d10, d01, d11 = hermite_weights(s, h)
        a, b, c, d = x0.tolist(), v0.tolist(), x1.tolist(), v1.tolist()
        position = np.array([h00 * p + h10 * u + h01 * q + h11 * w
                             for p, u, q, w in zip(a, b, c, d, strict=True)])  # fmt: skip
        velocity = np.array([d00 * p + d10 * u + d01 * q + d11 * w
                             for p, u, q, w in zip(a, b, c, d, strict=True)])  # fmt: skip
        return position, velocity, elapsed

    def preview(self, elapsed_s: np.ndarray) -> np.ndarray:
        """Positions (K, 3) m at the times since the start ``elapsed_s`` (K,), increasing, at
        or after :attr:`grid_time`: what :meth:`sample` would give there if no goal came after
        the latest one (the zero-order hold the steps apply; tau held as it is now).

        A copy of the integrator steps on the grid from its current grid point, so the motion
        itself is not advanced; a time between two grid points takes the later one's state
        (at most one grid step, :data:`MAX_GRID_S`, ahead). Raises ValueError for a time
        before :attr:`grid_time`.
        """
        times = np.asarray(elapsed_s, dtype=float).reshape(-1)
        h = self.grid_s
        latest = self._goals.latest()
        if latest is None:
            raise ValueError("preview: no goal received")
        _, goal, velocity = latest
        needed = [math.ceil(t / h - 1e-9) for t in times.tolist()]
        if needed and needed[0] < self._k:
            raise ValueError(f"preview: time {times[0]} s is before the grid time "
                             f"{self._k * h} s")  # fmt: skip
        return self._integrator.ahead(h, [n - self._k for n in needed], goal, velocity)


class Coupling:
    """What couples a :class:`ClockedMotion`'s tau to the partner (``timing: coupled``).

    Parameters
    ----------
    coupler : TimingCoupler
        The bounded, rate-limited tau (:mod:`dmp_handover.dmp.timing`).
    arrivals : ArrivalHistory
        The partner's predicted arrival times as received (shared with their producer).
    """

    def __init__(self, coupler: TimingCoupler, arrivals: ArrivalHistory) -> None:
        self.coupler = coupler
        self.arrivals = arrivals

    def apply(self, integrator: DMPIntegrator, t: float, goal: np.ndarray,
              x: np.ndarray) -> None:  # fmt: skip
        """Set the integrator's tau for the step from ``t`` (s): the coupler's tau for the
        arrival held at ``t``, the distance from ``x`` to ``goal`` bounding it."""
        distance = math.sqrt(sum((a - b) ** 2 for a, b in zip(goal.tolist(), x.tolist(),
                                                               strict=True)))  # fmt: skip
        tau = self.coupler.update(t, integrator.normalised_time, distance, self.arrivals.at(t))
        if tau != integrator.tau:
            integrator.set_tau(tau)


def motion_path(
    dmp: DMP,
    x0: np.ndarray,
    start_s: float,
    grid_s: float,
    received_s: np.ndarray,
    goals: np.ndarray,
    goal_velocities: np.ndarray,
    times: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """A :class:`ClockedMotion`'s :meth:`~ClockedMotion.sample` at many times, all at once,
    when the whole goal history is known in advance (a recording, the paper's experiment).

    The motion of ``dmp`` from rest at ``x0`` started at ``start_s``, its :class:`GoalHistory`
    holding ``goals`` (R, d) with their velocity estimates ``goal_velocities`` (R, d), received
    at ``received_s`` (R,), non-decreasing: each grid step :math:`[t_k, t_{k+1}]` holds the goal
    received last at or before :math:`t_k` (:func:`held_index`, what :meth:`GoalHistory.at`
    finds), so a goal received after :math:`t_k` never enters it, and a time inside a step is the
    cubic Hermite interpolant of the grid states (:func:`hermite_weights`), exactly as
    :meth:`ClockedMotion.sample` does. The grid states come from one banded solve over the
    same step maps the online integrator steps through (:meth:`DMP.step_maps`, the step table
    of ``grid_s``): the two agree to round-off, and this costs about a microsecond per grid step
    instead of the online step's few.

    Parameters
    ----------
    dmp : DMP
    x0 : ndarray, shape (d,)
        Start position, m (at rest).
    start_s : float
        Time of the start, s (the clock of ``received_s`` and ``times``).
    grid_s : float
        Integration grid, s (:func:`grid_period`).
    received_s : ndarray, shape (R,)
    goals, goal_velocities : ndarray, shape (R, d)
        m and m/s.
    times : ndarray, shape (n,)
        Non-decreasing sample times, s.

    Returns
    -------
    positions, velocities : ndarray, shape (n, d)
        m and m/s at ``times`` (the start state before ``start_s``).
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    received = np.asarray(received_s, dtype=float).reshape(-1)
    goals = np.asarray(goals, dtype=float)
    goal_velocities = np.asarray(goal_velocities, dtype=float)
    start = np.asarray(x0, dtype=float).reshape(-1)
    if received.size == 0 or goals.shape != (received.size, start.size) or \
            goal_velocities.shape != goals.shape:  # fmt: skip
        raise ValueError(f"goals: expected ({received.size}, {start.size}) goals and velocities "
                         f"at {received.size} times, got {goals.shape} and "
                         f"{goal_velocities.shape}")  # fmt: skip
    h = float(grid_s)
    start_s = float(start_s)
    elapsed = np.maximum(0.0, times - start_s)
    needed = np.ceil(elapsed / h - 1e-9).astype(int)  # grid points integrated at each time
    n_steps = int(needed.max()) if needed.size else 0
    index = held_index(received, start_s + np.arange(n_steps + 1) * h)
    positions, states = integrate(
        dmp.step_maps(h, n_steps), start, goals[index], goal_velocities[index], states=True
    )
    velocities = states / float(dmp.tau)
    x, v = positions[needed], velocities[needed]
    inside = (needed > 0) & (elapsed < needed * h - 1e-12)
    if np.any(inside):
        k = needed[inside]
        s = (elapsed[inside] - (k * h - h)) / h
        h00, h10, h01, h11, d00, d10, d01, d11 = (
            w[:, None] for w in hermite_weights(s, h)
        )
        x0s, v0s, x1s, v1s = positions[k - 1], velocities[k - 1], positions[k], velocities[k]
        x[inside] = h00 * x0s + h10 * v0s + h01 * x1s + h11 * v1s
        v[inside] = d00 * x0s + d10 * v0s + d01 * x1s + d11 * v1s
    return x, v
