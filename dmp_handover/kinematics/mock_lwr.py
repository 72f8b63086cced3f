"""A mock of the LWR 4+ joint position interface (FRI joint position mode), without ROS.

Three pieces, used by the ``lwr_driver`` node:

- :func:`parse_joint_command`: checks a joint command (names, positions, velocities, times) and
  puts it in the robot's joint order; anything unusable raises :class:`InputError` with the reason.
- :class:`JointCommand`: what the arm is told to do, sampled at any time: a setpoint, or a
  trajectory interpolated linearly between its points by their times.
- :class:`JointDynamics`: how the arm follows it: a second-order response per joint, with the
  position, velocity and acceleration limits of the arm.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from dmp_handover.errors import InputError

# Integration sub-step: ω h at most this (semi-implicit Euler is accurate to ~0.5 % there).
_MAX_OMEGA_STEP = 0.05


class JointCommand:
    """A setpoint or a trajectory in joint space, sampled by time (nanoseconds).

    A trajectory (K >= 2 knots) is interpolated linearly,

    .. math::

        q_c(t) = q_i + \\frac{t - t_i}{t_{i+1} - t_i} (q_{i+1} - q_i), \\quad
        \\dot q_c(t) = \\frac{q_{i+1} - q_i}{t_{i+1} - t_i}, \\quad t_i \\le t < t_{i+1}

    before its first knot it is the first knot, after its last one it holds the last one at rest.

    A setpoint (K = 1) is a position, or a state (position :math:`q_0`, velocity :math:`v_0`,
    acceleration :math:`a_0` at :math:`t_0`) that holds for a while :math:`T` (the period of a
    stream of setpoints): for :math:`0 \\le \\tau = t - t_0 \\le T`

    .. math::

        q_c = q_0 + v_0 \\tau + \\tfrac12 a_0 \\tau^2, \\quad \\dot q_c = v_0 + a_0 \\tau,
        \\quad \\ddot q_c = a_0

    and after :math:`T` it holds where that led, at rest: a stream that stops leaves no stale
    velocity behind, or, given a preview (:meth:`with_preview`: the positions the stream would
    send next, at later times), goes on from there through the preview's points as a
    trajectory, and holds the last one.

    Parameters
    ----------
    knots_ns : array_like
        (K,) strictly increasing times, ns (any clock: the one :meth:`sample` is given).
    positions : array_like
        (K, n) joint positions, rad.
    """

    def __init__(self, knots_ns: Sequence[int], positions: np.ndarray) -> None:
        self.knots_ns = np.asarray(knots_ns, dtype=np.int64)
        self.positions = np.array(positions, dtype=float)
        if self.positions.ndim != 2 or self.positions.shape[0] != self.knots_ns.shape[0]:
            raise ValueError("positions: expected one row of joint positions per knot")
        if self.knots_ns.shape[0] > 1 and np.any(np.diff(self.knots_ns) <= 0):
            raise ValueError("knots_ns: must be strictly increasing")
        n = self.positions.shape[1]
        self._zero = np.zeros(n)
        self._velocity = self._zero
        self._acceleration = self._zero
        self._hold_s = 0.0
        self._then: JointCommand | None = None  # a setpoint's preview, after its hold
        if len(self.knots_ns) > 1:
            durations = np.diff(self.knots_ns).astype(float) * 1e-9
            self._slopes = np.diff(self.positions, axis=0) / durations[:, None]

    @classmethod
    def setpoint(
        cls,
        position: np.ndarray,
        velocity: np.ndarray | None = None,
        acceleration: np.ndarray | None = None,
        start_ns: int = 0,
        hold_s: float = 0.0,
    ) -> JointCommand:
        """A position, or a state (position, velocity, acceleration at ``start_ns``) that is
        followed for ``hold_s`` seconds (see the class docstring)."""
        command = cls([start_ns], np.asarray(position, dtype=float)[None, :])
        if velocity is not None and hold_s > 0.0:
            command._velocity = np.array(velocity, dtype=float)
            if acceleration is not None:
                command._acceleration = np.array(acceleration, dtype=float)
            command._hold_s = float(hold_s)
        return command

    def with_preview(self, knots_ns: Sequence[int], positions: np.ndarray) -> JointCommand:
        """This state setpoint, then, after its hold, a trajectory from where the hold led
        through ``positions`` (K, n) at ``knots_ns`` (K,), increasing; knots not after the end
        of the hold are dropped. Raises ValueError for a setpoint without a hold."""
        if len(self.knots_ns) != 1 or self._hold_s == 0.0:
            raise ValueError("with_preview: a preview follows a state setpoint with a hold")
        knots = np.asarray(knots_ns, dtype=np.int64)
        end_ns = self.start_ns + round(self._hold_s * 1e9)
        after = knots > end_ns
        if not np.any(after):
            return self
        hold_end = self.sample(end_ns)[0]
        self._then = JointCommand(
            np.concatenate(([end_ns], knots[after])),
            np.vstack((hold_end, np.asarray(positions, dtype=float)[after])),
        )
        return self

    @property
    def preview(self) -> JointCommand | None:
        """The trajectory followed after a setpoint's hold (:meth:`with_preview`), or None."""
        return self._then

    @property
    def velocity(self) -> np.ndarray:
        """A setpoint's velocity at its start (zero for a position or a trajectory)."""
        return self._velocity

    def holds_position(self, q: list[float]) -> bool:
        """Whether this is a position setpoint (no velocity, held forever) equal to ``q``
        joint by joint, and no joint of ``q`` is -0.0 (see :meth:`JointDynamics.follow_cycles`).
        """
        if len(self.knots_ns) != 1 or self._hold_s != 0.0:
            return False
        target = self.__dict__.get("_target")
        if target is None:
            target = self._target = self.positions[0].tolist()
        return q == target and all(x != 0.0 or math.copysign(1.0, x) > 0.0 for x in q)

    def sample_values(self, t_ns: int) -> tuple[list[float], list[float], list[float]]:
        """:meth:`sample` as lists of floats: the same numbers, computed with the same
        operations in the same order (for :meth:`JointDynamics.follow_cycles`)."""
        rows = self.__dict__.get("_rows")
        if rows is None:  # the values as floats, once (the command does not change)
            rows = self._rows = self.positions.tolist()
            self._zeros = self._zero.tolist()
            self._velocities, self._accelerations = (self._velocity.tolist(),
                                                     self._acceleration.tolist())  # fmt: skip
            self._slope_rows = self._slopes.tolist() if len(rows) > 1 else None
            self._knots = self.knots_ns.tolist()
        knots, zeros = self._knots, self._zeros
        if len(knots) == 1:
            if self._hold_s == 0.0:
                return rows[0], zeros, zeros
            elapsed = (t_ns - knots[0]) * 1e-9
            tau = min(max(elapsed, 0.0), self._hold_s)
            half = 0.5 * tau * tau
            v0, a0 = self._velocities, self._accelerations
            if elapsed > self._hold_s and self._then is not None:
                return self._then.sample_values(t_ns)
            position = [p + tau * v + half * a for p, v, a in zip(rows[0], v0, a0, strict=True)]
            if elapsed > self._hold_s:
                return position, zeros, zeros
            return position, [v + tau * a for v, a in zip(v0, a0, strict=True)], a0
        if t_ns >= knots[-1]:
            return rows[-1], zeros, zeros
        if t_ns < knots[0]:
            return rows[0], zeros, zeros
        i = bisect.bisect_right(knots, t_ns) - 1
        fraction = (t_ns - knots[i]) / float(knots[i + 1] - knots[i])
        return (
            [p + fraction * (n - p) for p, n in zip(rows[i], rows[i + 1], strict=True)],
            self._slope_rows[i],
            zeros,
        )

    @property
    def start_ns(self) -> int:
        """Time of the first knot, ns."""
        return int(self.knots_ns[0])

    @property
    def end_ns(self) -> int:
        """Time of the last knot, ns."""
        return int(self.knots_ns[-1])

    def sample(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The commanded position, velocity and acceleration (n,) at time ``t_ns``."""
        knots = self.knots_ns
        if len(knots) == 1:
            if self._hold_s == 0.0:
                return self.positions[0], self._zero, self._zero
            elapsed = (t_ns - int(knots[0])) * 1e-9
            if elapsed > self._hold_s and self._then is not None:
                return self._then.sample(t_ns)
            tau = min(max(elapsed, 0.0), self._hold_s)
            v0, a0 = self._velocity, self._acceleration
            position = self.positions[0] + tau * v0 + (0.5 * tau * tau) * a0
            if elapsed > self._hold_s:  # lapsed (at exactly T the next setpoint is due)
                return position, self._zero, self._zero
            return position, v0 + tau * a0, a0
        if t_ns >= knots[-1]:
            return self.positions[-1], self._zero, self._zero
        if t_ns < knots[0]:
            return self.positions[0], self._zero, self._zero
        i = int(np.searchsorted(knots, t_ns, side="right")) - 1
        fraction = (t_ns - int(knots[i])) / float(int(knots[i + 1]) - int(knots[i]))
        return (
            self.positions[i] + fraction * (self.positions[i + 1] - self.positions[i]),
            self._slopes[i],
            self._zero,
        )


def stream_setpoint(
    previous: JointCommand,
    position: np.ndarray,
    velocity: np.ndarray | None,
    start_ns: int,
    period_s: float,
    cycle_s: float,
    acceleration_limit: np.ndarray,
) -> JointCommand:
    """The command of a streamed setpoint, as the mock LWR takes it: a position, or with
    ``velocity`` a state at ``start_ns`` followed for ``period_s`` (at least ``cycle_s``), its
    acceleration the change of velocity from the ``previous`` setpoint of the stream (if it came
    within four such periods), within ``acceleration_limit`` (n,)."""
    if velocity is None:
        return JointCommand.setpoint(position)
    hold_s = max(period_s, cycle_s)
    acceleration = None
    gap_s = (start_ns - previous.start_ns) * 1e-9
    if len(previous.knots_ns) == 1 and 0.0 < gap_s <= 4.0 * hold_s:
        acceleration = np.clip(
            (velocity - previous.velocity) / gap_s, -acceleration_limit, acceleration_limit
        )
    return JointCommand.setpoint(position, velocity, acceleration, start_ns, hold_s)


def parse_joint_command(
    joint_names: Sequence[str],
    names: Sequence[str],
    points: Sequence[tuple[Sequence[float], Sequence[float], float]],
    lower: np.ndarray,
    upper: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Check a joint trajectory command and order it as ``joint_names``.

    Parameters
    ----------
    joint_names : sequence of str
        The robot's joints, in its order.
    names : sequence of str
        The command's joint names (any order, each robot joint exactly once).
    points : sequence of (positions, velocities, time_from_start_s)
        ``positions`` one per name (rad), ``velocities`` empty or one per name (rad/s),
        ``time_from_start_s`` >= 0, strictly increasing over the points (s).
    lower, upper : numpy.ndarray
        Joint position limits in ``joint_names`` order, rad.

    Returns
    -------
    times_s : numpy.ndarray
        (K,) the points' times from start, s.
    positions : numpy.ndarray
        (K, n) in ``joint_names`` order, rad.
    velocity : numpy.ndarray or None
        (n,) the velocities of the first point, if it has them and no other point does: a
        single point, or a setpoint followed by its preview (positions only).

    Raises
    ------
    InputError
        Unknown, missing or repeated joint names; no points; a point with the wrong number of
        values, a NaN or an infinity, a position outside the limits, or times that go back.
    """
    names = [str(name) for name in names]
    in_order = names == list(joint_names)  # the usual case: nothing to check or reorder
    if not in_order:
        index = {name: i for i, name in enumerate(joint_names)}
        unknown = [name for name in names if name not in index]
        if unknown:
            raise InputError(
                f"joint_names: unknown joints {unknown} (expected {list(joint_names)})"
            )
        missing = [name for name in joint_names if name not in names]
        if missing:
            raise InputError(f"joint_names: missing joints {missing}")
        if len(names) != len(joint_names):
            raise InputError(f"joint_names: repeated joints in {names}")
    if not points:
        raise InputError("points: no point")
    order = None if in_order else [names.index(name) for name in joint_names]
    n = len(joint_names)
    bounds = list(zip(lower.tolist(), upper.tolist(), strict=True))
    times = np.empty(len(points))
    positions = np.empty((len(points), n))
    velocity = None
    later_velocities = False  # a point after the first has velocities: a plain trajectory
    for k, (point_positions, point_velocities, time_s) in enumerate(points):
        if len(point_positions) != n:
            raise InputError(f"points[{k}]: {len(point_positions)} positions for {n} joints")
        if order is None:
            values = [float(v) for v in point_positions]
        else:
            values = [float(point_positions[i]) for i in order]
        # within the limits (finite limits: false for a NaN or an infinity too)
        if not all(low <= v <= high for v, (low, high) in zip(values, bounds, strict=True)):
            values = np.array(values)
            if not np.all(np.isfinite(values)):
                raise InputError(f"points[{k}]: positions must be finite, got {values}")
            outside = (values < lower) | (values > upper)
            bad = [joint_names[i] for i in np.flatnonzero(outside)]
            raise InputError(f"points[{k}]: positions outside the joint limits for {bad}")
        if len(point_velocities) not in (0, n):
            raise InputError(f"points[{k}]: {len(point_velocities)} velocities for {n} joints")
        if len(point_velocities):
            if order is None:
                speeds = [float(v) for v in point_velocities]
            else:
                speeds = [float(point_velocities[i]) for i in order]
            if not all(map(math.isfinite, speeds)):
                raise InputError(f"points[{k}]: velocities must be finite")
            if k == 0:
                velocity = np.array(speeds)
            else:
                later_velocities = True
        if not (math.isfinite(time_s) and time_s >= 0.0):
            raise InputError(f"points[{k}]: time_from_start must be finite and >= 0")
        if k and time_s <= times[k - 1]:
            raise InputError(f"points[{k}]: time_from_start must increase from point to point")
        times[k] = time_s
        positions[k] = values
    return times, positions, None if later_velocities else velocity


class JointDynamics:
    """The measured joints following the command: second order, within the arm's limits.

    Per joint, with :math:`e = q_c - q`, the second-order system of bandwidth :math:`\\omega` and
    damping ratio :math:`\\zeta` written as a velocity loop around a position loop,

    .. math::

        \\ddot q = \\mathrm{sat}_{a}\\big(\\ddot q_c + 2\\zeta\\omega\\,(v_d - \\dot q)\\big),
        \\quad v_d = \\mathrm{sat}_{v}\\big(\\dot q_c + s(e)\\big), \\quad
        s(e) = \\begin{cases}
            \\frac{\\omega}{2\\zeta} e & |e| \\le e_1 \\\\
            \\mathrm{sign}(e) \\sqrt{2 a_b (|e| - e_1 / 2)} & |e| > e_1
        \\end{cases}

    with :math:`e_1 = a_b (2\\zeta/\\omega)^2` and the braking acceleration :math:`a_b` half the
    acceleration limit. For small errors this is exactly
    :math:`\\ddot q = \\ddot q_c + \\omega^2 e + 2\\zeta\\omega(\\dot q_c - \\dot q)` (the command's
    velocity and acceleration fed forward: a feasible command is followed without lag); for
    large ones the square-root law lets the joint brake within its acceleration limit instead of
    overshooting, as the interpolator of a real position controller does. Positions stay within
    the limits (a joint reaching one stops there). Integrated by semi-implicit Euler in sub-steps
    of :math:`\\omega h \\le 0.05`.

    Parameters
    ----------
    q0 : array_like
        Initial positions (n,), rad (at rest).
    lower, upper, velocity_limit, acceleration_limit : array_like
        (n,) limits, rad, rad/s, rad/s².
    cycle_s : float
        The cycle (s) that :meth:`step` integrates.
    bandwidth_hz : float
        :math:`\\omega / 2\\pi`, Hz.
    damping_ratio : float
        :math:`\\zeta`.

    Raises
    ------
    ValueError
        Non-positive cycle, bandwidth or damping; q0 outside the limits.
    """

    def __init__(
        self,
        q0: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        acceleration_limit: np.ndarray,
        cycle_s: float,
        bandwidth_hz: float = 10.0,
        damping_ratio: float = 1.0,
    ) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0):
            raise ValueError(f"cycle_s: must be > 0, got {cycle_s}")
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        self.velocity_limit = np.array(velocity_limit, dtype=float)
        self.acceleration_limit = np.array(acceleration_limit, dtype=float)
        self._braking = 0.5 * self.acceleration_limit
        self.cycle_s = float(cycle_s)
        q0 = np.array(q0, dtype=float)
        if q0.shape != self.lower.shape or not np.all((q0 >= self.lower) & (q0 <= self.upper)):
            raise ValueError(f"q0: expected {self.lower.shape[0]} positions within the limits")
        self.q = q0
        self.v = np.zeros_like(q0)
        self.a = np.zeros_like(q0)
        self._zero = np.zeros_like(q0)
        self.set_response(bandwidth_hz, damping_ratio)

    def set_response(self, bandwidth_hz: float, damping_ratio: float) -> None:
        """Change :math:`\\omega / 2\\pi` (Hz) and :math:`\\zeta` (ValueError if not > 0)."""
        if not (math.isfinite(bandwidth_hz) and bandwidth_hz > 0):
            raise ValueError(f"bandwidth_hz: must be > 0, got {bandwidth_hz}")
        if not (math.isfinite(damping_ratio) and damping_ratio > 0):
            raise ValueError(f"damping_ratio: must be > 0, got {damping_ratio}")
        omega = 2.0 * math.pi * bandwidth_hz
        self.bandwidth_hz = float(bandwidth_hz)
        self.damping_ratio = float(damping_ratio)
        self._velocity_gain = 2.0 * damping_ratio * omega
        self._position_gain = omega / (2.0 * damping_ratio)
        self._linear_error = self._braking / self._position_gain**2
        self._substeps = max(1, math.ceil(omega * self.cycle_s / _MAX_OMEGA_STEP))
        self._h = self.cycle_s / self._substeps
        self._limits = None  # the float kernel's per-joint constants, made on its next call

    def _velocity_demand(self, error: np.ndarray) -> np.ndarray:
        magnitude = np.abs(error)
        far = np.sqrt(2.0 * self._braking * np.maximum(magnitude - 0.5 * self._linear_error, 0.0))
        return np.where(
            magnitude <= self._linear_error, self._position_gain * error, np.sign(error) * far
        )

    def step(
        self, q_command: np.ndarray, v_command: np.ndarray, a_command: np.ndarray | None = None
    ) -> None:
        """Integrate one cycle toward a constant command: ``q_command`` (n,), with the
        feed-forward velocity ``v_command`` and acceleration ``a_command`` (n,)."""
        a_command = self._zero if a_command is None else a_command
        v_start = self.v
        for _ in range(self._substeps):
            self._substep(q_command, v_command, a_command)
        self.a = (self.v - v_start) / self.cycle_s

    def follow(self, command: JointCommand, start_ns: int) -> None:
        """Integrate the cycle that starts at ``start_ns``, sampling ``command`` at the start of
        every sub-step (the semi-implicit Euler step then has no lag on a feasible command)."""
        self.follow_cycles(command, start_ns, 1, round(self.cycle_s * 1e9))

    def follow_cycles(self, command: JointCommand, start_ns: int, cycles: int,
                      cycle_ns: int) -> None:  # fmt: skip
        """:meth:`follow` for ``cycles`` consecutive cycles, the k-th starting at
        ``start_ns + k cycle_ns``: the same numbers as that many :meth:`follow` calls, on
        floats instead of 7-element arrays (a sub-step is about 20 small numpy operations of
        1-2 us each, the same arithmetic on floats a few us in all).

        Every operation is the one of :meth:`_substep` on each joint, in the same order (IEEE
        arithmetic, ``math.sqrt``: the same results to the bit; ``test/test_lwr_driver.py``
        compares them).
        """
        if cycles <= 0:
            return
        limits = self._limits
        if limits is None:
            limits = self._limits = tuple(zip(
                self.lower.tolist(), self.upper.tolist(), self.velocity_limit.tolist(),
                (-self.velocity_limit).tolist(), self.acceleration_limit.tolist(),
                (-self.acceleration_limit).tolist(), self._linear_error.tolist(),
                (0.5 * self._linear_error).tolist(), (2.0 * self._braking).tolist(),
                strict=True))  # fmt: skip
        gain, velocity_gain, h = self._position_gain, self._velocity_gain, self._h
        h_ns = self.cycle_s * 1e9 / self._substeps
        offsets = [round(i * h_ns) for i in range(self._substeps)]
        sqrt = math.sqrt
        q, v = self.q.tolist(), self.v.tolist()
        if command.holds_position(q) and all(x == 0.0 and math.copysign(1.0, x) > 0.0
                                             for x in v):  # fmt: skip
            # At rest at a constant command: every operation below gives its input back (the
            # error is +0.0, so are the demand, the acceleration and the velocity, and q + 0.0
            # is q for a q that is not -0.0): nothing moves, in any number of cycles.
            self.a = np.zeros_like(self.q)
            return
        v_start = v
        for k in range(cycles):
            cycle_start = start_ns + k * cycle_ns
            v_start = v
            for offset in offsets:
                q_c, v_c, a_c = command.sample_values(cycle_start + offset)
                new_q, new_v = [], []
                for qj, vj, qcj, vcj, acj, (low, high, vmax, vmin, amax, amin, linear, half,
                                           braking2) in zip(q, v, q_c, v_c, a_c, limits,
                                                            strict=True):
                    error = qcj - qj
                    magnitude = abs(error)
                    if magnitude <= linear:
                        demand = gain * error
                    else:
                        far = sqrt(braking2 * max(magnitude - half, 0.0))
                        demand = far if error > 0.0 else -far
                    demand = vcj + demand
                    demand = vmax if demand > vmax else (vmin if demand < vmin else demand)
                    acceleration = acj + velocity_gain * (demand - vj)
                    acceleration = (amax if acceleration > amax else
                                    (amin if acceleration < amin else acceleration))  # fmt: skip
                    vj = vj + h * acceleration
                    vj = vmax if vj > vmax else (vmin if vj < vmin else vj)
                    qj = qj + h * vj
                    if qj < low:
                        qj, vj = low, 0.0
                    elif qj > high:
                        qj, vj = high, 0.0
                    new_q.append(qj)
                    new_v.append(vj)
                q, v = new_q, new_v
        cycle_s = self.cycle_s
        self.q, self.v = np.array(q), np.array(v)
        self.a = np.array([(b - a) / cycle_s for a, b in zip(v_start, v, strict=True)])

    def _substep(self, q_command: np.ndarray, v_command: np.ndarray, a_command: np.ndarray) -> None:
        q, v, h = self.q, self.v, self._h
        v_limit, a_limit = self.velocity_limit, self.acceleration_limit
        demand = np.clip(v_command + self._velocity_demand(q_command - q), -v_limit, v_limit)
        acceleration = np.clip(a_command + self._velocity_gain * (demand - v), -a_limit, a_limit)
        v = np.clip(v + h * acceleration, -v_limit, v_limit)
        q = q + h * v
        low, high = q < self.lower, q > self.upper
        if low.any() or high.any():
            q = np.clip(q, self.lower, self.upper)
            v = np.where(low | high, 0.0, v)
        self.q, self.v = q, v

    def reset(self, q: np.ndarray) -> None:
        """Put the arm at rest at ``q`` (within the limits)."""
        self.q = np.clip(np.array(q, dtype=float), self.lower, self.upper)
        self.v = np.zeros_like(self.q)
        self.a = np.zeros_like(self.q)
