"""``robot_recorder``: record the robot's topics into a rosbag2 (MCAP) directory.

Raw subscriptions (the bytes as received, no deserialisation) to ``topics``, written by
:class:`dmp_handover.recordings.RecordingWriter` (MCAP, zstd chunks) under their resolved names,
with the node clock as log time (simulated time under ``use_sim_time``, so a replayed run is
recorded on the recording's clock). The bag is finalised by :meth:`close`, which also runs when
the node is destroyed (SIGINT included).

Message types: ``types`` (parallel to ``topics``), else the known type of the package's robot
topics (docs/ros_graph.md), else discovered from the ROS graph once a publisher appears.
Reliability follows the publishers: best effort if every publisher seen offers only that,
reliable otherwise. A clock that jumps back (a looping replay) is logged and recording goes on:
the new pass then overlaps the previous one in log time.

In-process::

    rec = RobotRecorder(output="out/robot", topics=["joint_states"], context=ctx)
    ...  # spin
    rec.close()
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import WriterError

from dmp_handover.errors import InputError
from dmp_handover.nodes._runtime import (
    ParameterSpec,
    declare_parameters,
    message_class,
    parameter_kwargs,
    run_node,
)
from dmp_handover.recordings import RecordingWriter

ROBOT_TOPICS: dict[str, str] = {
    "joint_states": "sensor_msgs/msg/JointState",
    "lwr/ee_pose": "geometry_msgs/msg/PoseStamped",
    "lwr/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "dmp/cartesian_setpoint": "geometry_msgs/msg/PoseStamped",
    "human/hand": "geometry_msgs/msg/PoseStamped",
}
DISCOVERY_PERIOD_S = 0.2

PARAMETERS = (
    ParameterSpec(
        "output",
        "",
        "rosbag2 directory to create (must not exist); empty = robot_<date-time> here",
        read_only=True,
    ),
    ParameterSpec("topics", list(ROBOT_TOPICS), "topics to record", read_only=True),
    ParameterSpec(
        "types",
        [""],
        "message types parallel to topics (e.g. sensor_msgs/msg/JointState); '' or missing = "
        "the known robot topic type or discovered from the graph",
        read_only=True,
    ),
    ParameterSpec(
        "queue_depth", 1000, "subscription queue depth", low=1, high=100_000, read_only=True
    ),
)
_PARAMETER_NAMES = {spec.name for spec in PARAMETERS}


class RobotRecorder(Node):
    """Node ``robot_recorder`` (see the module docstring).

    Keyword arguments named like a parameter (``output=``, ``topics=``, ``types=``) are
    parameter overrides; the others go to ``rclpy.node.Node``.

    Raises
    ------
    InputError
        If ``output`` exists already or cannot be created (``RecordingError``), or ``types`` is
        longer than ``topics``.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs = parameter_kwargs(kwargs, _PARAMETER_NAMES)
        kwargs.setdefault("node_name", "robot_recorder")
        super().__init__(**kwargs)
        values = declare_parameters(self, PARAMETERS)
        topics = [t for t in values["topics"] if t]
        types = list(values["types"])
        if len(types) > len(topics) and any(types):
            raise InputError(f"types: {len(types)} types for {len(topics)} topics")
        types += [""] * (len(topics) - len(types))
        output = values["output"] or time.strftime("robot_%Y_%m_%d-%H_%M_%S")
        self.output = Path(output)
        self._lock = threading.Lock()
        self._closed = False
        self._bag = RecordingWriter(self.output, storage="mcap")
        self.counts: dict[str, int] = {}
        self.dropped = 0
        self.clock_jumps = 0
        self._last_stamp_ns = 0
        self._wanted: dict[str, str] = {}  # relative topic -> msgtype ('' = discover)
        self._topic_subscriptions: dict[str, Any] = {}
        self._depth = int(values["queue_depth"])
        for topic, msgtype in zip(topics, types, strict=True):
            self._wanted[topic] = msgtype or ROBOT_TOPICS.get(topic.lstrip("/"), "")
        self._subscribe_known()
        self._discovery_timer = None
        if len(self._topic_subscriptions) < len(self._wanted):
            self._discovery_timer = self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self.get_logger().info(f"recording {', '.join(self._wanted)} to {self.output}")

    @property
    def recorded_topics(self) -> dict[str, str]:
        """Resolved topic name -> message type of every subscription made so far."""
        return {
            sub.topic_name: self._wanted[topic]
            for topic, sub in self._topic_subscriptions.items()
            if sub is not None
        }

    def _subscribe_known(self) -> None:
        for topic, msgtype in self._wanted.items():
            if msgtype and topic not in self._topic_subscriptions:
                self._subscribe(topic, msgtype)

    def _discover(self) -> None:
        graph = dict(self.get_topic_names_and_types())
        for topic, msgtype in self._wanted.items():
            if topic in self._topic_subscriptions or msgtype:
                continue
            found = graph.get(self.resolve_topic_name(topic))
            if found:
                self._wanted[topic] = found[0]
                self._subscribe(topic, found[0])
        complete = len(self._topic_subscriptions) == len(self._wanted)
        if complete and self._discovery_timer is not None:
            self._discovery_timer.cancel()

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            cls = message_class(msgtype)
        except ValueError as exc:
            self.get_logger().error(f"not recording {topic}: {exc}")
            self._topic_subscriptions[topic] = None
            return
        resolved = self.resolve_topic_name(topic)
        offered = [i.qos_profile.reliability for i in self.get_publishers_info_by_topic(resolved)]
        reliability = (
            ReliabilityPolicy.BEST_EFFORT
            if offered and all(r == ReliabilityPolicy.BEST_EFFORT for r in offered)
            else ReliabilityPolicy.RELIABLE
        )
        with self._lock:
            if self._closed:
                return
            try:
                self._bag.add_connection(resolved, msgtype)
            except ValueError as exc:
                self.get_logger().error(f"not recording {topic}: {exc}")
                self._topic_subscriptions[topic] = None
                return
            self.counts[resolved] = 0
        self._topic_subscriptions[topic] = self.create_subscription(
            cls,
            topic,
            self._writer_for(resolved),
            QoSProfile(depth=self._depth, reliability=reliability),
            raw=True,
        )

    def _writer_for(self, resolved: str) -> Callable[[bytes], None]:
        def write(data: bytes) -> None:
            stamp = self.get_clock().now().nanoseconds
            with self._lock:
                if self._closed:
                    return
                if stamp < self._last_stamp_ns:
                    self.clock_jumps += 1
                    self.get_logger().warning(
                        f"clock jumped back by {(self._last_stamp_ns - stamp) * 1e-9:.3f} s "
                        "(a looping replay?): the new pass overlaps the recorded one in log time",
                        throttle_duration_sec=5.0,
                    )
                self._last_stamp_ns = stamp
                try:
                    self._bag.write(resolved, max(stamp, 0), data)
                except (OSError, ValueError, WriterError) as exc:  # disk full...: never raise
                    self.dropped += 1
                    self.get_logger().error(
                        f"{self.output}: cannot write {resolved}: {exc}", throttle_duration_sec=5.0
                    )
                    return
                self.counts[resolved] += 1

        return write

    def close(self) -> Path:
        """Finalise the bag (idempotent); messages arriving later are dropped. Returns its path."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._bag.close()
        return self.output

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``robot_recorder`` executable."""
    return run_node(RobotRecorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
