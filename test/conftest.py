"""Test configuration: ROS 2 stays on this machine, each test process on its own domain."""

import os

# Before anything imports rclpy: discovery on localhost only (Jazzy's default multicasts off the
# machine), and a domain of this process's own so concurrent test runs never see each other.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("MPLBACKEND", "Agg")
if "AMENT_PREFIX_PATH" not in os.environ and os.environ.get("VIRTUAL_ENV"):
    os.environ["AMENT_PREFIX_PATH"] = os.environ["VIRTUAL_ENV"]
