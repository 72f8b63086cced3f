"""What the ros2_control controller mocks share: the simulated arm behind the controller.

A ros2_control controller writes a command into the hardware's command interfaces every update
of the controller manager and ``joint_state_broadcaster`` publishes the hardware's state. The
mocks (:mod:`dmp_handover.nodes.joint_trajectory_controller_mock`,
:mod:`dmp_handover.nodes.forward_command_controller_mock`) do both in one node: every
``cycle_period`` of the node clock (the controller manager's ``update_rate``) the controller's
command is computed (:mod:`dmp_handover.kinematics.controller_mocks`), the joints follow it
through :class:`dmp_handover.kinematics.mock_lwr.JointDynamics` (the same simulated LWR 4+ as
``lwr_driver``: second-order response, joint position, speed and acceleration limits), and
``joint_states`` is published with the controller's joint names. Under ``use_sim_time`` the
whole cycles the clock advanced by are integrated at each callback, as in ``lwr_driver``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from dmp_handover.kinematics import JOINT_NAMES, READY_POSTURE, LwrKinematics
from dmp_handover.kinematics.mock_lwr import JointDynamics
from dmp_handover.nodes._runtime import ParameterSpec, ThrottledLog, declare_parameters

ARM_PARAMETERS = (
    ParameterSpec(
        "joints",
        list(JOINT_NAMES),
        "the controller's joints (its `joints` parameter), the LWR's 7 joints in the order A1, "
        "A2, E1, A3, A4, A5, A6 under the robot's own names (e.g. lbr_A1 ... lbr_A7)",
        read_only=True,
    ),
    ParameterSpec(
        "cycle_period",
        0.001,
        "controller update period, s (the controller manager's 1 / update_rate)",
        low=0.001,
        high=0.1,
        read_only=True,
    ),
    ParameterSpec(
        "initial_posture",
        [float(v) for v in READY_POSTURE],
        "joint positions at start, rad, in the order of joints",
        read_only=True,
    ),
    ParameterSpec(
        "bandwidth_hz", 10.0, "bandwidth of the simulated joints' response, Hz", low=0.1,
        high=100.0, read_only=True,
    ),
    ParameterSpec(
        "damping_ratio", 1.0, "damping ratio of that response", low=0.1, high=5.0,
        read_only=True,
    ),
    ParameterSpec(
        "acceleration_scale",
        2.0,
        "joint acceleration limit of the simulated arm as a multiple of "
        "LwrKinematics.acceleration_limit (as lwr_driver's)",
        low=1.0,
        high=10.0,
        read_only=True,
    ),
    ParameterSpec(
        "max_catch_up_s",
        1.0,
        "most simulated time integrated in one callback, s; a larger clock jump is skipped",
        low=0.001,
        high=60.0,
        read_only=True,
    ),
)  # fmt: skip


class ControllerMockNode(Node):
    """Base of the controller mocks: subclasses implement :meth:`command` (position, velocity
    feed-forward at a time) and create their command subscription.

    Attributes
    ----------
    dynamics : JointDynamics
        The simulated joints, in the order of ``joints``.
    joint_names : tuple of str
        The ``joints`` parameter.
    """

    def __init__(self, specs: tuple[ParameterSpec, ...], **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.throttled = ThrottledLog(self.get_logger())
        self.values = declare_parameters(self, specs)  # ARM_PARAMETERS and its own
        names = [str(n) for n in self.values["joints"]]
        if len(names) != len(JOINT_NAMES) or len(set(names)) != len(names) or not all(names):
            raise ValueError(f"joints: expected 7 distinct joint names, got {names}")
        self.joint_names = tuple(names)
        k = LwrKinematics()
        q0 = np.array(self.values["initial_posture"], dtype=float)
        if q0.shape != (7,) or not np.all(np.isfinite(q0)) or not k.within_limits(q0):
            raise ValueError(
                f"initial_posture: expected 7 finite joint positions within the limits, got {q0}"
            )
        self._cycle_ns = round(float(self.values["cycle_period"]) * 1e9)
        self.dynamics = JointDynamics(
            q0, k.lower, k.upper, k.velocity_limit,
            k.acceleration_limit * float(self.values["acceleration_scale"]),
            self._cycle_ns * 1e-9, self.values["bandwidth_hz"], self.values["damping_ratio"],
        )  # fmt: skip
        self._max_catch_up_ns = round(float(self.values["max_catch_up_s"]) * 1e9)
        self._time_ns: int | None = None
        self._state = JointState()
        self._state.name = list(self.joint_names)
        self.joint_state_publisher = self.create_publisher(JointState, "joint_states", 10)
        self.timer = self.create_timer(self._cycle_ns * 1e-9, self._on_cycle)

    def command(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """The controller's position and velocity command (7,) at node time ``t_ns``."""
        raise NotImplementedError

    def now_ns(self) -> int:
        """The node clock, ns."""
        return self.get_clock().now().nanoseconds

    def _on_cycle(self) -> None:
        if not self.context.ok():
            return
        now_ns = self.now_ns()
        if now_ns == 0:  # use_sim_time and no /clock yet
            return
        if self._time_ns is None or now_ns < self._time_ns:
            self._time_ns = now_ns  # first callback, or the clock went back: new time base
            self._publish()
            return
        cycles = (now_ns - self._time_ns) // self._cycle_ns
        if cycles <= 0:
            return
        limit = max(1, self._max_catch_up_ns // self._cycle_ns)
        for _ in range(min(cycles, limit)):
            position, velocity = self.command(self._time_ns)
            self.dynamics.step(position, velocity)
            self._time_ns += self._cycle_ns
        if cycles > limit:
            self.throttled.warning(
                f"clock jumped {(now_ns - self._time_ns) * 1e-9:.3f} s ahead: skipped"
            )
            self._time_ns = now_ns
        self._publish()

    def _publish(self) -> None:
        stamp = self._state.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._time_ns, 1_000_000_000)
        self._state.position = self.dynamics.q.tolist()
        self._state.velocity = self.dynamics.v.tolist()
        try:
            self.joint_state_publisher.publish(self._state)
        except RuntimeError:  # SIGINT shut the context down mid-callback
            if self.context.ok():
                raise


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` as ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def duration_s(duration: Any) -> float:
    """A ``builtin_interfaces/Duration`` as s."""
    return float(duration.sec) + float(duration.nanosec) * 1e-9


__all__ = ["ARM_PARAMETERS", "ControllerMockNode", "duration_s", "stamp_ns"]
