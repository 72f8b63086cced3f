"""The topic behaviour of two ros2_control controllers, without ROS (mocks for tests and demos).

Real arms in ROS 2 take commands from ros2_control controllers (ros-controls/ros2_controllers,
Jazzy). Two of them are mocked here, as far as a client streaming commands sees them; the arm
that follows the command is :class:`dmp_handover.kinematics.mock_lwr.JointDynamics`, driven by
the nodes of ``dmp_handover/nodes/*_controller_mock.py``. ``docs/ros2_control.md`` gives the
real controllers' parameters.

:class:`JointTrajectoryMock` (``joint_trajectory_controller``, topic ``~/joint_trajectory``,
``trajectory_msgs/JointTrajectory``):

- **validation** as ``JointTrajectoryController::validate_trajectory_msg``: refused (the
  current trajectory goes on) if the message has no joint names or no points, names a joint
  the controller does not have, leaves a joint out unless ``allow_partial_joints_goal``, has a
  last point with a velocity above float epsilon (1.19e-7) unless
  ``allow_nonzero_velocity_at_trajectory_end``, a non-zero stamp with the last point already
  in the past, times from start that do not increase strictly, or fields of the wrong length.
  The mock also refuses NaN and infinite values (the real controller passes them on);
- **replacement**: each accepted message replaces the current trajectory at the controller's
  next update (no splicing of the old and new ones, as in Jazzy). The trajectory starts at
  ``header.stamp``, or, for a zero stamp, at that update ("start now"). Joints a partial goal
  leaves out hold the position commanded at that update;
- **sampling**: from the state at that update (the measured one, or the last command with
  ``open_loop_control``) to the first point, then point to point, by ``time_from_start``:
  linear in position when a point has no velocities, cubic (Hermite) when both ends have them
  (the controller's spline; accelerations are accepted but the mock stays cubic). Points
  already in the past are skipped (a past stamp jumps to where the trajectory is now). After
  the last point the last point is held;
- **not mocked**: path and goal tolerances (``constraints``: 0, not enforced, is the default),
  the action server, ``~/controller_state``, speed scaling.

:class:`ForwardCommandMock` (``forward_command_controller`` as a position controller, topic
``~/commands``, ``std_msgs/Float64MultiArray``): the data are positions in the configured joint
order; a message of another length is refused (the real controller logs "command size does not
match number of interfaces" and ignores it), and the mock refuses NaN and infinities too. The
last command is held until the next.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dmp_handover.errors import InputError

#: ``std::numeric_limits<float>::epsilon()``: the controller's "zero" velocity of a last point.
FLOAT_EPSILON = 1.1920928955078125e-07


@dataclass(frozen=True)
class TrajectoryPoint:
    """One point of a ``JointTrajectory``: values in the message's joint order."""

    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    time_from_start_s: float = 0.0


@dataclass
class _Trajectory:
    start_ns: int  # 0: start at the first update
    times_s: np.ndarray  # (K,)
    positions: np.ndarray  # (K, n), NaN for joints a partial goal leaves out
    velocities: np.ndarray | None  # (K, n) or None (positions only)
    given: np.ndarray  # (n,) bool: joints the message commands


class JointTrajectoryMock:
    """``joint_trajectory_controller``'s topic interface (see the module docstring).

    Parameters
    ----------
    joints : sequence of str
        The controller's ``joints`` parameter, in its order.
    allow_partial_joints_goal, allow_nonzero_velocity_at_trajectory_end, open_loop_control : bool
        The controller's parameters of the same names.
    """

    def __init__(
        self,
        joints: Sequence[str],
        allow_partial_joints_goal: bool = False,
        allow_nonzero_velocity_at_trajectory_end: bool = False,
        open_loop_control: bool = False,
    ) -> None:
        self.joints = tuple(str(j) for j in joints)
        if not self.joints or len(set(self.joints)) != len(self.joints):
            raise ValueError(f"joints: expected distinct joint names, got {list(joints)}")
        self.allow_partial_joints_goal = bool(allow_partial_joints_goal)
        self.allow_nonzero_velocity_at_trajectory_end = bool(
            allow_nonzero_velocity_at_trajectory_end
        )
        self.open_loop_control = bool(open_loop_control)
        self._pending: _Trajectory | None = None
        self._current: _Trajectory | None = None
        self._before: tuple[int, np.ndarray, np.ndarray] | None = None  # (ns, q, v)
        self._last_command: np.ndarray | None = None
        self._last_velocity: np.ndarray | None = None
        self.accepted = 0
        self.rejected = 0

    @property
    def active(self) -> bool:
        """Whether a trajectory was accepted (it is then followed, or its last point held)."""
        return self._current is not None or self._pending is not None

    def receive(
        self,
        joint_names: Sequence[str],
        points: Sequence[TrajectoryPoint],
        stamp_ns: int,
        now_ns: int,
    ) -> None:
        """A ``JointTrajectory`` message: validated, then it replaces the current trajectory
        at the next :meth:`update`.

        Parameters
        ----------
        joint_names : sequence of str
            The message's ``joint_names``.
        points : sequence of TrajectoryPoint
            Its points.
        stamp_ns : int
            ``header.stamp`` (ns; 0: start now).
        now_ns : int
            The controller's clock now (ns).

        Raises
        ------
        InputError
            The reason the controller refuses it (the current trajectory goes on).
        """
        try:
            trajectory = self._validated(joint_names, points, int(stamp_ns), int(now_ns))
        except InputError:
            self.rejected += 1
            raise
        self._pending = trajectory
        self.accepted += 1

    def _validated(self, joint_names, points, stamp_ns, now_ns) -> _Trajectory:
        names = [str(n) for n in joint_names]
        n = len(self.joints)
        if not self.allow_partial_joints_goal and len(names) != n:
            raise InputError("Joints on incoming trajectory don't match the controller joints.")
        if not names:
            raise InputError("Empty joint names on incoming trajectory.")
        if not points:
            raise InputError("Empty trajectory received.")
        for name in names:
            if name not in self.joints:
                raise InputError(f"Incoming joint {name} doesn't match the controller's joints.")
        if len(set(names)) != len(names):
            raise InputError(f"joint_names: repeated joints in {names}")
        last = points[-1]
        if not self.allow_nonzero_velocity_at_trajectory_end:
            for name, v in zip(names, last.velocities, strict=False):
                if abs(float(v)) > FLOAT_EPSILON:
                    raise InputError(
                        f"Velocity of last trajectory point of joint {name} is not zero: {v:.15f}"
                    )
        times = np.array([float(p.time_from_start_s) for p in points])
        if not np.all(np.isfinite(times)) or np.any(times < 0.0):
            raise InputError("time_from_start: must be finite and >= 0")
        if stamp_ns != 0 and stamp_ns + round(times[-1] * 1e9) < now_ns:
            raise InputError(
                f"Received trajectory with non-zero start time ({stamp_ns * 1e-9:f}) that ends "
                f"in the past ({(stamp_ns + times[-1] * 1e9) * 1e-9:f})"
            )
        if np.any(np.diff(times) <= 0.0):
            k = int(np.flatnonzero(np.diff(times) <= 0.0)[0])
            raise InputError(
                f"Time between points {k} and {k + 1} is not strictly increasing, it is "
                f"{times[k]:f} and {times[k + 1]:f} respectively"
            )
        index = [self.joints.index(name) for name in names]
        positions = np.full((len(points), n), np.nan)
        with_velocities = all(len(p.velocities) for p in points)
        velocities = np.zeros((len(points), n)) if with_velocities else None
        for k, point in enumerate(points):
            for field, values, allow_empty in (
                ("positions", point.positions, False),
                ("velocities", point.velocities, True),
                ("accelerations", point.accelerations, True),
            ):
                if allow_empty and len(values) == 0:
                    continue
                if len(values) != len(names):
                    raise InputError(
                        f"Mismatch between joint_names size ({len(names)}) and {field} "
                        f"({len(values)}) at point #{k}."
                    )
                if not all(math.isfinite(float(v)) for v in values):
                    raise InputError(f"points[{k}].{field}: must be finite")
            positions[k, index] = np.asarray(point.positions, dtype=float)
            if velocities is not None:
                velocities[k, index] = np.asarray(point.velocities, dtype=float)
        given = np.zeros(n, dtype=bool)
        given[index] = True
        return _Trajectory(stamp_ns, times, positions, velocities, given)

    def update(self, now_ns: int, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One controller update at ``now_ns`` with the measured state ``q``, ``v`` (n,):
        the commanded position and velocity (n,). Without any trajectory: hold ``q``."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if self._pending is not None:  # the new trajectory replaces the current one now
            trajectory, self._pending = self._pending, None
            held = self._last_command if self._last_command is not None else q
            trajectory.positions[:, ~trajectory.given] = held[~trajectory.given]
            if trajectory.velocities is not None:
                trajectory.velocities[:, ~trajectory.given] = 0.0
            if trajectory.start_ns == 0:
                trajectory.start_ns = int(now_ns)
            if self.open_loop_control and self._last_command is not None:
                self._before = (int(now_ns), self._last_command.copy(), self._last_velocity.copy())
            else:
                self._before = (int(now_ns), q.copy(), v.copy())
            self._current = trajectory
        if self._current is None:
            command, velocity = (self._last_command if self._last_command is not None else q,
                                 np.zeros_like(q))  # fmt: skip
        else:
            command, velocity = self._sample(int(now_ns))
        self._last_command, self._last_velocity = command.copy(), velocity.copy()
        return command, velocity

    def _sample(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        tr = self._current
        before_ns, q0, v0 = self._before
        knots_ns = tr.start_ns + np.round(tr.times_s * 1e9).astype(np.int64)
        cubic = tr.velocities is not None
        if t_ns < knots_ns[0]:  # from the state at the first update (before_ns <= t_ns)
            return _interpolate(before_ns, q0, v0 if cubic else None, knots_ns[0],
                                tr.positions[0], tr.velocities[0] if cubic else None, t_ns)
        if t_ns >= knots_ns[-1]:
            velocity = tr.velocities[-1].copy() if cubic else np.zeros_like(q0)
            return tr.positions[-1].copy(), velocity
        i = int(np.searchsorted(knots_ns, t_ns, side="right")) - 1
        return _interpolate(
            int(knots_ns[i]), tr.positions[i], tr.velocities[i] if cubic else None,
            int(knots_ns[i + 1]), tr.positions[i + 1], tr.velocities[i + 1] if cubic else None,
            t_ns,
        )  # fmt: skip


def _interpolate(
    a_ns: int,
    qa: np.ndarray,
    va: np.ndarray | None,
    b_ns: int,
    qb: np.ndarray,
    vb: np.ndarray | None,
    t_ns: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity at ``t_ns`` between two states: linear without velocities, else
    the cubic Hermite segment,

    .. math::

        q(s) = h_{00} q_a + h_{10} T v_a + h_{01} q_b + h_{11} T v_b, \\quad s = (t - t_a) / T

    with :math:`h_{00} = 2s^3 - 3s^2 + 1`, :math:`h_{10} = s^3 - 2s^2 + s`,
    :math:`h_{01} = -2s^3 + 3s^2`, :math:`h_{11} = s^3 - s^2`.
    """
    duration = (b_ns - a_ns) * 1e-9
    if duration <= 0.0:
        return np.array(qb, dtype=float), np.zeros_like(qb) if vb is None else np.array(vb)
    s = min(max((t_ns - a_ns) * 1e-9 / duration, 0.0), 1.0)
    if va is None or vb is None:
        return qa + s * (qb - qa), (qb - qa) / duration
    s2, s3 = s * s, s * s * s
    position = ((2 * s3 - 3 * s2 + 1) * qa + (s3 - 2 * s2 + s) * duration * va
                + (-2 * s3 + 3 * s2) * qb + (s3 - s2) * duration * vb)  # fmt: skip
    velocity = ((6 * s2 - 6 * s) * qa / duration + (3 * s2 - 4 * s + 1) * va
                + (-6 * s2 + 6 * s) * qb / duration + (3 * s2 - 2 * s) * vb)  # fmt: skip
    return position, velocity


class ForwardCommandMock:
    """``forward_command_controller``'s topic interface for positions (module docstring).

    Parameters
    ----------
    joints : sequence of str
        The controller's ``joints`` parameter: the order of the command's values.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(str(j) for j in joints)
        if not self.joints:
            raise ValueError("joints: expected at least one joint")
        self.command: np.ndarray | None = None
        self.accepted = 0
        self.rejected = 0

    def receive(self, data: Sequence[float]) -> np.ndarray:
        """A ``Float64MultiArray``'s data: the new position command (held until the next).

        Raises
        ------
        InputError
            A length other than the number of joints, or a NaN or infinity.
        """
        values = np.asarray(list(data), dtype=float)
        if values.shape != (len(self.joints),):
            self.rejected += 1
            raise InputError(
                f"command size ({values.size}) does not match number of interfaces "
                f"({len(self.joints)})"
            )
        if not np.all(np.isfinite(values)):
            self.rejected += 1
            raise InputError(f"commands: must be finite, got {values.tolist()}")
        self.command = values
        self.accepted += 1
        return values.copy()
