"""``forward_command_controller_mock``: ros2_control's forward_command_controller for joint
positions (``position_controllers/JointGroupPositionController``), over the simulated LWR 4+.

Subscribes ``~/commands`` (``std_msgs/Float64MultiArray``: one position per joint, rad, in the
order of ``joints``; the node name is the controller's name: ``-r
__node:=forward_position_controller``) and publishes ``joint_states`` every update. The last
command is held until the next; a command of the wrong length (or with NaN, infinity) is refused
with a throttled error log. See :mod:`dmp_handover.kinematics.controller_mocks`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray

from dmp_handover.errors import InputError
from dmp_handover.kinematics.controller_mocks import ForwardCommandMock
from dmp_handover.nodes import _controller_mock
from dmp_handover.nodes._runtime import run_node

NODE_NAME = "forward_position_controller"

PARAMETERS = (*_controller_mock.ARM_PARAMETERS,)


class ForwardCommandControllerMock(_controller_mock.ControllerMockNode):
    """Node ``forward_position_controller`` (see the module docstring).

    Attributes
    ----------
    controller : ForwardCommandMock
        The controller's logic (``command``, ``accepted``, ``rejected``).
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(PARAMETERS, **kwargs)
        self.controller = ForwardCommandMock(self.joint_names)
        self._zero = np.zeros(len(self.joint_names))
        self.subscription = self.create_subscription(
            Float64MultiArray, "~/commands", self._on_commands, 10
        )
        self.get_logger().info(f"mock forward_command_controller on {self.subscription.topic_name}")

    def _on_commands(self, msg: Float64MultiArray) -> None:
        try:
            self.controller.receive(msg.data)
        except (InputError, ValueError, TypeError) as exc:
            self.throttled.error(f"command refused: {exc}")

    def command(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        held = self.controller.command
        return (self.dynamics.q if held is None else held), self._zero


def main(args: list[str] | None = None) -> int:
    """Run the mock alone (``ros2 run dmp_handover forward_command_controller_mock``)."""
    return run_node(ForwardCommandControllerMock, args)


if __name__ == "__main__":
    raise SystemExit(main())
