"""``robot_description``: publish the LWR 4+ model (URDF with ``lwr_tool``) on
``robot_description``, for RViz and other tools, next to a real arm's driver.

``lwr_driver`` (the mock arm) publishes the model itself; with a real arm, whose ros2_control
driver may publish its own vendor model without the handover tool, this node gives the model the
package plans with: ``share/dmp_handover/urdf/lwr4plus.urdf`` with ``lwr_tool`` placed at
``tool_offset`` (as ``dmp_node``'s kinematics place it). It publishes once on
``robot_description`` (``std_msgs/String``, transient local, depth 1: what robot_state_publisher
publishes, so late subscribers such as RViz get it) and keeps running until stopped. It has no
joint state of its own: the transforms of the links come from robot_state_publisher (or any tool
that reads ``robot_description`` and ``joint_states``).
"""

from __future__ import annotations

import math
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from dmp_handover.kinematics.lwr import DEFAULT_TOOL_OFFSET_M, robot_description
from dmp_handover.nodes._runtime import ParameterSpec, declare_parameters, run_node

NODE_NAME = "robot_description"
#: robot_state_publisher's QoS of ``robot_description``.
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)

PARAMETERS = (
    ParameterSpec(
        "tool_offset",
        [0.0, 0.0, DEFAULT_TOOL_OFFSET_M],
        "lwr_tool (the hand) position in the flange frame, m",
        read_only=True,
    ),
)


class RobotDescription(Node):
    """Node ``robot_description`` (see the module docstring).

    Attributes
    ----------
    urdf : str
        The published model.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(**kwargs)
        values = declare_parameters(self, PARAMETERS)
        offset = list(values["tool_offset"])
        if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
            raise ValueError(f"tool_offset: expected 3 finite numbers, got {offset}")
        self.urdf = robot_description(offset)
        self.publisher = self.create_publisher(String, "robot_description", LATCHED)
        self.publisher.publish(String(data=self.urdf))
        self.get_logger().info(
            f"robot model on {self.publisher.topic_name} (lwr_tool at {offset} in lwr_flange)"
        )


def main(args: list[str] | None = None) -> int:
    """Run ``robot_description`` (``ros2 run dmp_handover robot_description``)."""
    return run_node(RobotDescription, args)


if __name__ == "__main__":
    raise SystemExit(main())
