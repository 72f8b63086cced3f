"""``skeleton_adapter``: the partner's hand from ``body_tracking_data`` as ``human/hand``.

Subscribes ``body_tracking_data`` (``visualization_msgs/MarkerArray``, sensor-data QoS, the Azure
Kinect driver's skeleton in ``depth_camera_link``) and publishes ``human/hand``
(``geometry_msgs/PoseStamped`` in ``output_frame``, stamped with the hand marker's stamp): the
chosen hand of the partner (the body nearest the robot, or a fixed body id), transformed by the
static camera pose and smoothed by a One Euro filter. The work is done by
:class:`dmp_handover.perception.HandTracker`; this node converts messages and logs. The
subscription is raw: of each marker only the fields the tracker uses are read from the CDR
bytes (:func:`dmp_handover.nodes._skeleton_cdr.read_joint_markers`), which is 10x cheaper than
rclpy building the whole ``MarkerArray``; bytes that are not a ``MarkerArray`` are dropped
with a throttled warning.

Tracking loss: when the hand has not been seen for ``timeout_s`` (message stamps, and the node
clock when no message arrives at all) nothing is published, the loss is logged once, the filter
is reset; publishing resumes with the next valid hand. A clock or stamp that jumps back (a
looping replay) resets the same way. No message content can raise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from visualization_msgs.msg import MarkerArray

from dmp_handover.nodes._runtime import (
    ParameterSpec,
    ThrottledLog,
    declare_parameters,
    run_node,
)
from dmp_handover.nodes._skeleton_cdr import read_joint_markers
from dmp_handover.perception import HANDS, HandTracker
from dmp_handover.recordings.azure_kinect import CAMERA_FRAME
from dmp_handover.transforms import Transform

# Default camera pose in lwr_base: 0.4 m above the base, optical axis (camera z) along the
# robot's x (toward the giver), camera x (right) along -y, camera y (down) along -z.
DEFAULT_CAMERA_POSITION = [0.0, 0.0, 0.4]
DEFAULT_CAMERA_ORIENTATION = [-0.5, 0.5, -0.5, 0.5]
LOSS_CHECK_PERIOD_S = 0.05

PARAMETERS = (
    ParameterSpec(
        "camera_position",
        DEFAULT_CAMERA_POSITION,
        "position [x, y, z] of depth_camera_link in output_frame, metres",
    ),
    ParameterSpec(
        "camera_orientation",
        DEFAULT_CAMERA_ORIENTATION,
        "orientation [qx, qy, qz, qw] of depth_camera_link in output_frame (normalised here)",
    ),
    ParameterSpec(
        "hand", "right", "which hand of the partner to follow", choices=("right", "left")
    ),
    ParameterSpec(
        "body_id",
        -1,
        "Azure Kinect body id of the partner; -1 = the body nearest the robot base",
        low=-1,
        high=21_000_000,
    ),
    ParameterSpec(
        "min_cutoff",
        1.0,
        "One Euro filter cutoff at rest, Hz (lower: less jitter, more lag)",
        low=0.01,
        high=100.0,
    ),
    ParameterSpec(
        "beta",
        10.0,
        "One Euro filter cutoff slope, Hz per m/s of hand speed (higher: less lag when moving)",
        low=0.0,
        high=1000.0,
    ),
    ParameterSpec(
        "d_cutoff", 1.0, "One Euro filter cutoff of the speed estimate, Hz", low=0.01, high=100.0
    ),
    ParameterSpec(
        "timeout_s",
        0.5,
        "time without the hand after which tracking is lost and nothing is published, s",
        low=0.01,
        high=60.0,
    ),
    ParameterSpec(
        "switch_margin_m",
        0.2,
        "nearest-body selection keeps the current partner unless another body is nearer by "
        "more than this, m",
        low=0.0,
        high=10.0,
    ),
    ParameterSpec("camera_frame", CAMERA_FRAME, "frame the skeleton markers must be in"),
    ParameterSpec("output_frame", "lwr_base", "frame_id of human/hand (the robot base)"),
    ParameterSpec(
        "use_marker_orientation",
        False,
        "publish the hand marker's orientation (rotated into output_frame) instead of identity",
    ),
)


def camera_transform(position: Any, orientation: Any) -> Transform:
    """The camera pose parameters as a Transform; ValueError naming the bad parameter."""
    position = list(position)
    orientation = list(orientation)
    if len(position) != 3 or not all(math.isfinite(float(v)) for v in position):
        raise ValueError(f"camera_position: expected 3 finite numbers, got {position}")
    if len(orientation) != 4 or not all(math.isfinite(float(v)) for v in orientation):
        raise ValueError(f"camera_orientation: expected 4 finite numbers, got {orientation}")
    if float(np.linalg.norm(orientation)) < 1e-6:
        raise ValueError("camera_orientation: the zero quaternion is not a rotation")
    return Transform.from_pose(position, orientation)


class SkeletonAdapter(Node):
    """Node ``skeleton_adapter`` (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("node_name", "skeleton_adapter")
        super().__init__(**kwargs)
        self._throttled = ThrottledLog(self.get_logger())  # hot callbacks: once a second
        values = declare_parameters(self, PARAMETERS)
        self._check(values)
        self.tracker = HandTracker(
            camera_transform(values["camera_position"], values["camera_orientation"]),
            hand=values["hand"],
            body_id=values["body_id"],
            min_cutoff=values["min_cutoff"],
            beta=values["beta"],
            d_cutoff=values["d_cutoff"],
            timeout_s=values["timeout_s"],
            switch_margin_m=values["switch_margin_m"],
            camera_frame=values["camera_frame"],
            use_marker_orientation=values["use_marker_orientation"],
        )
        self._output_frame = values["output_frame"]
        self._last_hand_receipt_ns: int | None = None
        self.received_count = 0
        self.published_count = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.publisher = self.create_publisher(PoseStamped, "human/hand", 10)
        self.subscription = self.create_subscription(
            MarkerArray, "body_tracking_data", self._on_skeleton, qos_profile_sensor_data,
            raw=True,
        )
        self.loss_timer = self.create_timer(LOSS_CHECK_PERIOD_S, self._check_loss)
        body = "the nearest body" if values["body_id"] < 0 else f"body {values['body_id']}"
        self.get_logger().info(
            f"following the {values['hand']} hand of {body} on "
            f"{self.subscription.topic_name} -> {self.publisher.topic_name}"
        )

    # -- parameters ------------------------------------------------------------------------------
    @staticmethod
    def _check(values: dict[str, Any]) -> None:
        """Raise ValueError naming the first invalid value (ranges are checked by rclpy)."""
        camera_transform(values["camera_position"], values["camera_orientation"])
        if values["hand"] not in HANDS:
            raise ValueError(f"hand: expected one of {sorted(HANDS)}, got {values['hand']!r}")
        for name in ("camera_frame", "output_frame"):
            if not str(values[name]).strip("/"):
                raise ValueError(f"{name}: must not be empty")

    def _on_set_parameters(self, parameters: list) -> SetParametersResult:
        values = {spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS}
        values.update({p.name: p.value for p in parameters})
        try:
            self._check(values)
            self.tracker.filter.min_cutoff = values["min_cutoff"]
            self.tracker.filter.beta = values["beta"]
            self.tracker.filter.d_cutoff = values["d_cutoff"]
            changed = {p.name for p in parameters}
            self.tracker.configure(
                camera_in_base=(
                    camera_transform(values["camera_position"], values["camera_orientation"])
                    if changed & {"camera_position", "camera_orientation"}
                    else None
                ),
                hand=values["hand"] if "hand" in changed else None,
                body_id=values["body_id"] if "body_id" in changed else None,
                timeout_s=values["timeout_s"],
                switch_margin_m=values["switch_margin_m"],
                camera_frame=values["camera_frame"] if "camera_frame" in changed else None,
                use_marker_orientation=values["use_marker_orientation"],
            )
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._output_frame = values["output_frame"]
        return SetParametersResult(successful=True)

    # -- callbacks -------------------------------------------------------------------------------
    def _on_skeleton(self, data: bytes) -> None:
        """A ``body_tracking_data`` message, as its CDR bytes (the raw subscription)."""
        self.received_count += 1
        receipt_ns = self.get_clock().now().nanoseconds
        try:
            markers = read_joint_markers(data)
        except ValueError as exc:
            self._throttled.warning(f"body_tracking_data: message dropped: {exc}")
            return
        update = self.tracker.update(markers, receipt_ns=receipt_ns)
        for event in update.events:
            self.get_logger().info(event)
        if update.rejected:
            summary = ", ".join(f"{n} {reason}" for reason, n in sorted(update.rejected.items()))
            self._throttled.warning(f"body_tracking_data: dropped markers: {summary}")
        if update.position is None or update.stamp_ns is None:
            return
        self._last_hand_receipt_ns = receipt_ns
        out = PoseStamped()
        out.header.frame_id = self._output_frame
        out.header.stamp.sec, out.header.stamp.nanosec = divmod(update.stamp_ns, 1_000_000_000)
        (out.pose.position.x, out.pose.position.y, out.pose.position.z) = (
            float(v) for v in update.position
        )
        (
            out.pose.orientation.x,
            out.pose.orientation.y,
            out.pose.orientation.z,
            out.pose.orientation.w,
        ) = update.orientation
        self.publisher.publish(out)
        self.published_count += 1

    def _check_loss(self) -> None:
        """Declare loss when no hand has arrived for timeout_s of node-clock time."""
        if self._last_hand_receipt_ns is None:
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns < self._last_hand_receipt_ns:
            self.get_logger().info("clock jumped back: filter and tracking reset")
            self.tracker.reset()
            self._last_hand_receipt_ns = None
        elif (now_ns - self._last_hand_receipt_ns) * 1e-9 > self.tracker.timeout_s:
            if self.tracker.lose():
                self.get_logger().info(
                    f"lost the {self.tracker.hand} hand: no skeleton with it for more than "
                    f"{self.tracker.timeout_s} s"
                )
            self._last_hand_receipt_ns = None


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``skeleton_adapter`` executable."""
    return run_node(SkeletonAdapter, args)


if __name__ == "__main__":
    raise SystemExit(main())
