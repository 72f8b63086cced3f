"""The Azure Kinect body-tracking skeleton as the ROS driver publishes it.

The Azure Kinect ROS driver publishes ``body_tracking_data`` as a ``MarkerArray`` with one
SPHERE marker per joint, ``id = body_id * 100 + joint`` and ``frame_id = depth_camera_link``
(x right, y down, z forward). Joint order: Azure Kinect Body Tracking SDK, ``k4abt_joint_id_t``.
"""

from __future__ import annotations

JOINT_NAMES: tuple[str, ...] = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT",
    "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT",
    "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT",
    "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT",
    "FOOT_RIGHT", "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)  # fmt: skip
JOINT_COUNT = len(JOINT_NAMES)  # 32
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
HAND_RIGHT = JOINT_INDEX["HAND_RIGHT"]  # 15
HAND_LEFT = JOINT_INDEX["HAND_LEFT"]  # 8
IDS_PER_BODY = 100
CAMERA_FRAME = "depth_camera_link"


def marker_id(body_id: int, joint: int) -> int:
    """The marker id of ``joint`` of body ``body_id`` (``body_id * 100 + joint``)."""
    return body_id * IDS_PER_BODY + joint


def split_marker_id(marker_id_value: int) -> tuple[int, int]:
    """``(body_id, joint)`` of a marker id; ``joint`` may be >= 32 for a foreign driver."""
    return divmod(int(marker_id_value), IDS_PER_BODY)
