"""Perception: the partner's hand from a Kinect-like skeleton, filtering, movement onset.

ROS-free library code used by ``skeleton_adapter`` (and ``dmp_node``'s auto-start) and by the
offline evaluation.
"""

from dmp_handover.perception.hand_tracker import HandTracker, HandUpdate
from dmp_handover.perception.one_euro import OneEuroFilter, smoothing_factor
from dmp_handover.perception.onset import OnsetDetector, detect_onset
from dmp_handover.perception.skeleton import (
    HANDS,
    JointMarker,
    ParsedSkeleton,
    TrackedJoint,
    body_reference_point,
    parse_body_markers,
    select_partner,
)

__all__ = [
    "HANDS",
    "HandTracker",
    "HandUpdate",
    "JointMarker",
    "OneEuroFilter",
    "OnsetDetector",
    "ParsedSkeleton",
    "TrackedJoint",
    "body_reference_point",
    "detect_onset",
    "parse_body_markers",
    "select_partner",
    "smoothing_factor",
]
