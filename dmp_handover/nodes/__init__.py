"""ROS 2 nodes: thin adapters between topics and the library (docs/ros_graph.md).

Every node is a ``rclpy.node.Node`` subclass whose constructor takes ``**kwargs`` for ``Node``
(``context=``, ``parameter_overrides=``...), and a ``main(args=None)`` for ``ros2 run``.
"""

#: Every node executable (the console scripts of setup.py) -> the module defining its node: the
#: graph's nodes (``dmp_handover.orchestration.NODE_MODULES``), the robot model publisher for a
#: real arm, and the mocks of the ros2_control controllers.
EXECUTABLES: dict[str, str] = {
    "skeleton_adapter": "dmp_handover.nodes.skeleton_adapter",
    "dmp_node": "dmp_handover.nodes.dmp_node",
    "lwr_driver": "dmp_handover.nodes.lwr_driver",
    "bag_replay": "dmp_handover.nodes.bag_replay",
    "robot_recorder": "dmp_handover.nodes.recorder",
    "robot_description": "dmp_handover.nodes.robot_description",
    "joint_trajectory_controller_mock": "dmp_handover.nodes.joint_trajectory_controller_mock",
    "forward_command_controller_mock": "dmp_handover.nodes.forward_command_controller_mock",
}
