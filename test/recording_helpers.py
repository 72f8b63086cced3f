"""Messages for the recording tests, built with rosbags' Jazzy typestore."""

from __future__ import annotations

from dmp_handover.recordings.bag import jazzy_typestore

STORE = jazzy_typestore()


def mocap_pose(stamp_ns: int, x: float, frame: str = "mocap"):
    """A ``geometry_msgs/PoseStamped`` at ``(x, 0, 1)`` (rosbags message)."""
    t = STORE.types
    sec, nsec = divmod(stamp_ns, 10**9)
    return t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame
        ),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=0.0, z=1.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
