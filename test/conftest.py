"""Test configuration: ROS 2 stays on this machine, each test process on its own domain."""

import os

# Before anything imports rclpy: discovery on localhost only (Jazzy's default multicasts off the
# machine), and a domain of this process's own so concurrent test runs never see each other.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("MPLBACKEND", "Agg")
# Decoded recordings are cached (dmp_handover/recordings/cache.py): the tests' temporary bags
# go to a cache of this test session, not the user's ~/.cache.
if "DMP_HANDOVER_CACHE" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["DMP_HANDOVER_CACHE"] = tempfile.mkdtemp(prefix="dmp_handover_test_cache_")
    atexit.register(shutil.rmtree, os.environ["DMP_HANDOVER_CACHE"], ignore_errors=True)
if "AMENT_PREFIX_PATH" not in os.environ and os.environ.get("VIRTUAL_ENV"):
    os.environ["AMENT_PREFIX_PATH"] = os.environ["VIRTUAL_ENV"]


import pytest


@pytest.fixture
def ros():
    """A private rclpy context and executor: ``(context, executor, add)``; ``add(node)``
    registers a node, destroyed with everything else at teardown."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    yield context, executor, add
    for node in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    rclpy.shutdown(context=context)


@pytest.fixture
def ros_context():
    """A private rclpy context, shut down at teardown (for tests that make their own nodes
    and executors)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture(scope="session")
def reach_dmp():
    """A 3-D decoupled DMP (kv = D) learned from a minimum-jerk reach of 1 s in lwr_base, from
    (0.3, 0, -0.5) to (0.6, 0.05, -0.3) m with a sideways and upward bow: the controller's
    tests' DMP (ROS-free)."""
    import numpy as np

    from dmp_handover.dmp import DMP

    t = np.linspace(0.0, 1.0, 201)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    x0, goal = np.array([0.3, 0.0, -0.5]), np.array([0.6, 0.05, -0.3])
    y = x0 + np.outer(s, goal - x0) + np.outer(np.sin(np.pi * t), [0.0, 0.04, 0.06])
    return DMP.learn(t, y, formulation="decoupled", K=150.0, mu=0.7, sigma=0.05,
                     kv=2.0 * np.sqrt(150.0))  # fmt: skip
