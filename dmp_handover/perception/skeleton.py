"""Reading the Kinect-like skeleton: validating markers, grouping them into bodies, picking the
partner and the partner's hand.

The input follows docs/recordings.md (the Azure Kinect ROS driver's ``body_tracking_data``):
one marker per joint, ``id = body_id * 100 + joint``, positions in ``depth_camera_link``. This
module is ROS-free: the node turns each ``visualization_msgs/Marker`` into a :class:`JointMarker`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from dmp_handover.recordings.azure_kinect import (
    CAMERA_FRAME,
    HAND_LEFT,
    HAND_RIGHT,
    JOINT_COUNT,
    JOINT_INDEX,
    split_marker_id,
)

__all__ = [
    "HANDS",
    "JointMarker",
    "ParsedSkeleton",
    "TrackedJoint",
    "body_reference_point",
    "parse_body_markers",
    "select_partner",
]

HANDS: dict[str, int] = {"right": HAND_RIGHT, "left": HAND_LEFT}
_SPINE_CHEST = JOINT_INDEX["SPINE_CHEST"]
MAX_RANGE_M = 100.0  # a joint farther than this from the camera is not a measurement


class JointMarker(NamedTuple):
    """One marker of ``body_tracking_data`` as plain values."""

    marker_id: int
    frame_id: str
    stamp_ns: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class TrackedJoint:
    """A validated joint: position (3,) in the camera frame, its marker's stamp and orientation."""

    position: NDArray[np.float64]
    stamp_ns: int
    orientation: tuple[float, float, float, float]


@dataclass(frozen=True)
class ParsedSkeleton:
    """The valid joints of one message, by body, and why other markers were dropped.

    ``bodies[body_id][joint]`` is a :class:`TrackedJoint`; ``rejected`` counts dropped markers
    by reason ("non-finite position", "implausible position", "wrong frame", "negative id",
    "unknown joint", "duplicate id", "malformed marker").
    """

    bodies: dict[int, dict[int, TrackedJoint]] = field(default_factory=dict)
    rejected: Counter[str] = field(default_factory=Counter)


def _normalise_frame(frame_id: str) -> str:
    return frame_id[1:] if frame_id.startswith("/") else frame_id


def parse_body_markers(
    markers: Iterable[JointMarker], frame_id: str = CAMERA_FRAME
) -> ParsedSkeleton:
    """Validate markers and group them by body and joint; never raises on marker content.

    A marker is dropped (and counted in ``rejected``) if its position is not three finite
    numbers or is farther than ``MAX_RANGE_M`` (100 m) from the camera, its frame is not
    ``frame_id`` (a leading "/" is ignored), its id is negative, its joint (``id % 100``) is not
    an Azure Kinect joint (>= 32), or another marker of the same message has the same id (an
    ambiguous joint: all copies are dropped).

    Parameters
    ----------
    markers : iterable of JointMarker
    frame_id : str
        The frame the positions must be expressed in.

    Returns
    -------
    ParsedSkeleton
    """
    expected_frame = _normalise_frame(frame_id)
    rejected: Counter[str] = Counter()
    by_id: dict[int, TrackedJoint] = {}
    duplicated: set[int] = set()
    isfinite = math.isfinite
    for marker in markers:
        try:
            marker_id = int(marker.marker_id)
            given = marker.position
            if not (type(given) is tuple and len(given) == 3
                    and all(type(v) is float for v in given)):  # fmt: skip
                given = tuple(np.array(given, dtype=float).reshape(-1).tolist())
            orientation = tuple(float(v) for v in marker.orientation)
            stamp_ns = int(marker.stamp_ns)
            frame = _normalise_frame(str(marker.frame_id))
        except (TypeError, ValueError, AttributeError, OverflowError):
            rejected["malformed marker"] += 1
            continue
        # three plain floats (what the node reads) are checked without numpy
        if len(given) != 3 or not all(isfinite(v) for v in given):
            rejected["non-finite position"] += 1
            continue
        if max(abs(v) for v in given) > MAX_RANGE_M:
            rejected["implausible position"] += 1
            continue
        position = np.array(given)
        if frame != expected_frame:
            rejected["wrong frame"] += 1
            continue
        if marker_id < 0:
            rejected["negative id"] += 1
            continue
        if marker_id % 100 >= JOINT_COUNT:
            rejected["unknown joint"] += 1
            continue
        if marker_id in by_id or marker_id in duplicated:
            rejected["duplicate id"] += 1 + (marker_id in by_id)
            by_id.pop(marker_id, None)
            duplicated.add(marker_id)
            continue
        by_id[marker_id] = TrackedJoint(position, stamp_ns, orientation)  # type: ignore[arg-type]
    bodies: dict[int, dict[int, TrackedJoint]] = {}
    for marker_id, joint in by_id.items():
        body_id, joint_index = split_marker_id(marker_id)
        bodies.setdefault(body_id, {})[joint_index] = joint
    return ParsedSkeleton(bodies, rejected)


def body_reference_point(joints: Mapping[int, NDArray[np.float64]]) -> NDArray[np.float64]:
    """Where a body is: its SPINE_CHEST if tracked, else the mean of its tracked joints.

    Parameters
    ----------
    joints : mapping joint index -> position (3,)
        At least one joint.

    Raises
    ------
    ValueError
        If ``joints`` is empty.
    """
    if not joints:
        raise ValueError("joints: a body needs at least one tracked joint")
    if _SPINE_CHEST in joints:
        return np.asarray(joints[_SPINE_CHEST], dtype=float)
    return np.mean([np.asarray(p, dtype=float) for p in joints.values()], axis=0)


def select_partner(
    references: Mapping[int, NDArray[np.float64]],
    current: int | None = None,
    body_id: int = -1,
    switch_margin_m: float = 0.0,
    origin: NDArray[np.float64] | None = None,
) -> int | None:
    """The body the robot hands over to.

    With ``body_id >= 0``: that body if present. Otherwise the body nearest to ``origin`` (the
    robot base), with hysteresis: the ``current`` partner is kept while it is present and no
    other body is nearer by more than ``switch_margin_m`` (two people at similar distances do
    not make the selection flicker).

    Parameters
    ----------
    references : mapping body id -> reference point (3,)
        Where each visible body is (see :func:`body_reference_point`), in the robot's frame.
    current : int, optional
        The partner selected so far.
    body_id : int
        A fixed body id, or -1 for the nearest body.
    switch_margin_m : float
        Hysteresis margin, metres (>= 0).
    origin : numpy.ndarray, shape (3,), optional
        The point distances are measured from; default the frame origin.

    Returns
    -------
    int or None
        The partner's body id, or None if no suitable body is visible.
    """
    if body_id >= 0:
        return body_id if body_id in references else None
    if not references:
        return None
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=float)
    distances = {b: float(np.linalg.norm(np.asarray(p) - o)) for b, p in references.items()}
    nearest = min(distances, key=lambda b: (distances[b], b))
    if (
        current is not None
        and current in distances
        and math.isfinite(switch_margin_m)
        and distances[current] <= distances[nearest] + switch_margin_m
    ):
        return current
    return nearest
