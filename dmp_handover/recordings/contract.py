"""Names and types of the recording format (docs/recordings.md).

One place for the topic names, message types and frames that every writer and reader of a
handover recording uses.
"""

from __future__ import annotations

import re

SUBJECTS: tuple[str, ...] = ("giver", "receiver")
SEGMENTS: tuple[str, ...] = ("shoulder", "elbow", "hand")

MOCAP_FRAME = "mocap"
CAMERA_FRAME = "depth_camera_link"

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
STRING = "std_msgs/msg/String"

SKELETON_TOPIC = "/body_tracking_data"
INFO_TOPIC = "/experiment/info"

MOCAP_TOPIC_PATTERN = re.compile(r"^/mocap/(?P<subject>[A-Za-z0-9_]+)/(?P<segment>[A-Za-z0-9_]+)$")

# Topics the loader needs by default: the two right hands (the paper uses only these).
REQUIRED_SEGMENTS: tuple[tuple[str, str], ...] = (("giver", "hand"), ("receiver", "hand"))


def mocap_topic(subject: str, segment: str) -> str:
    """The topic of one motion-capture marker, ``/mocap/<subject>/<segment>``."""
    return f"/mocap/{subject}/{segment}"


def expected_type(topic: str) -> str | None:
    """The message type docs/recordings.md fixes for ``topic``, or None for a free topic."""
    if MOCAP_TOPIC_PATTERN.match(topic):
        return POSE_STAMPED
    if topic == SKELETON_TOPIC:
        return MARKER_ARRAY
    if topic == INFO_TOPIC:
        return STRING
    return None
