"""``joint_trajectory_controller_mock``: ros2_control's joint_trajectory_controller, as a
streaming client sees it, over the simulated LWR 4+.

Subscribes ``~/joint_trajectory`` (``trajectory_msgs/JointTrajectory``; the node name is the
controller's name, so ``-r __node:=arm_controller`` gives ``/arm_controller/joint_trajectory``
as the real controller would) and publishes ``joint_states`` (``sensor_msgs/JointState``, the
controller's joint names) every update, as joint_state_broadcaster does. Each accepted message
replaces the trajectory; a zero ``header.stamp`` means now; points are interpolated by their
``time_from_start`` (linear, or cubic with velocities); a last point that still moves is refused
unless ``allow_nonzero_velocity_at_trajectory_end``; a partial goal is refused unless
``allow_partial_joints_goal``. Refusals are logged (throttled) with the real controller's
message; the arm goes on with its trajectory. See
:mod:`dmp_handover.kinematics.controller_mocks` and ``docs/ros2_control.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from trajectory_msgs.msg import JointTrajectory

from dmp_handover.errors import InputError
from dmp_handover.kinematics.controller_mocks import JointTrajectoryMock, TrajectoryPoint
from dmp_handover.nodes import _controller_mock
from dmp_handover.nodes._runtime import ParameterSpec, run_node

NODE_NAME = "joint_trajectory_controller"

PARAMETERS = (
    *_controller_mock.ARM_PARAMETERS,
    ParameterSpec(
        "allow_partial_joints_goal", False,
        "accept trajectories that name only some joints (the others hold)", read_only=True,
    ),
    ParameterSpec(
        "allow_nonzero_velocity_at_trajectory_end", False,
        "accept trajectories whose last point still moves (needed to stream single points with "
        "velocities)", read_only=True,
    ),
    ParameterSpec(
        "open_loop_control", False,
        "start each new trajectory from the last command instead of the measured state",
        read_only=True,
    ),
    ParameterSpec(
        "velocity_feedforward", True,
        "the simulated joints follow the sampled trajectory's velocity too (a stiff position "
        "loop); false: its position alone", read_only=True,
    ),
)  # fmt: skip


class JointTrajectoryControllerMock(_controller_mock.ControllerMockNode):
    """Node ``joint_trajectory_controller`` (see the module docstring).

    Attributes
    ----------
    controller : JointTrajectoryMock
        The controller's logic (``accepted``, ``rejected`` counts).
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(PARAMETERS, **kwargs)
        v = self.values
        self.controller = JointTrajectoryMock(
            self.joint_names, v["allow_partial_joints_goal"],
            v["allow_nonzero_velocity_at_trajectory_end"], v["open_loop_control"],
        )  # fmt: skip
        self._feedforward = bool(v["velocity_feedforward"])
        self.subscription = self.create_subscription(
            JointTrajectory, "~/joint_trajectory", self._on_trajectory, 10
        )
        topic = self.subscription.topic_name
        self.get_logger().info(f"mock joint_trajectory_controller on {topic}")

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            points = [
                TrajectoryPoint(list(p.positions), list(p.velocities), list(p.accelerations),
                                _controller_mock.duration_s(p.time_from_start))
                for p in msg.points
            ]  # fmt: skip
            self.controller.receive(
                list(msg.joint_names), points, _controller_mock.stamp_ns(msg.header.stamp),
                self.now_ns(),
            )  # fmt: skip
        except (InputError, ValueError, TypeError, OverflowError) as exc:
            self.throttled.error(f"trajectory refused: {exc}")

    def command(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        position, velocity = self.controller.update(t_ns, self.dynamics.q, self.dynamics.v)
        return position, velocity if self._feedforward else np.zeros_like(velocity)


def main(args: list[str] | None = None) -> int:
    """Run the mock alone (``ros2 run dmp_handover joint_trajectory_controller_mock``)."""
    return run_node(JointTrajectoryControllerMock, args)


if __name__ == "__main__":
    raise SystemExit(main())
