"""ROS 2 nodes: thin adapters between topics and the library (CONTRACTS.md section 3).

Every node is a ``rclpy.node.Node`` subclass whose constructor takes ``**kwargs`` for ``Node``
(``context=``, ``parameter_overrides=``...), and a ``main(args=None)`` for ``ros2 run``.
"""
