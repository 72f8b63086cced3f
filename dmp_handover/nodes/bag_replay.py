"""``bag_replay``: play a recording's topics with their timing and publish ``/clock``.

Two modes:

- real time (``deterministic: false``): messages are published when the bag's log time, run at
  ``rate`` times real time from ``start_offset`` seconds after the bag's first message, reaches
  them; ``/clock`` follows the same time every ``clock_period_s`` (wall clock). ``loop`` starts
  over at the end. For a graph on the system clock (no ``/clock``, as in a lab),
  ``publish_clock: false`` and ``restamp: true`` give every played header the system time its
  recording time plays at (:mod:`dmp_handover.recordings.restamp`), and ``start_at_s`` plays the
  recording's start at a given system time, so that another node can be scheduled on it (the
  log line "started playing" gives the mapping).
- deterministic (``deterministic: true``): simulated time advances by ``clock_step`` per step,
  with no reference to the wall clock. :meth:`BagReplay.step` publishes every message with log
  time <= the new simulated time, then ``/clock``; the standalone node steps as fast as it can,
  and with a ``sync_topic`` waits until that topic has had a message since the last step (so
  the downstream nodes keep up; after ``sync_timeout_s`` of wall time it steps anyway). With
  ``autoplay: false`` nothing runs by itself: the caller (``dmp_handover.orchestration``)
  calls ``step()``.

Start-up (real-time mode). Nodes that are still being discovered when the replay starts
would miss its start (and, on simulated time, have no clock yet while the others run), so after
``delay_s`` the replay waits until (1) the nodes named in ``wait_for_nodes`` are on the graph
with topics of their own besides ``/rosout``, ``/parameter_events`` and ``/clock`` (their
constructor has created them: the node is up; with ``wait_for_nodes`` empty: until
``/clock`` or a played topic has any subscriber), and ``/clock`` has ``clock_subscribers`` of
them, (2) every subscriber discovered on those topics is matched, and (3) their number has not
changed for ``settle_s``; at most ``discovery_timeout_s``, then it plays anyway with a warning
naming what it waited for. Meanwhile ``/clock`` holds the recording's start time, so every node
on simulated time already has the recording's clock. ``dmp-handover params`` writes
``wait_for_nodes`` with the graph's other nodes.

End. Without ``loop``, once everything is published the node logs "finished replaying" and,
with ``exit_when_done`` (the default), ``exit_linger_s`` later the process ends with status 0
(as ``ros2 bag play`` does); in-process, :attr:`BagReplay.exit_requested` becomes True.

``/experiment/info`` is latched (transient local, depth 1): a subscriber that asks for
transient local durability gets the recording's metadata even if it starts after it was played.

``/clock`` (``rosgraph_msgs/Clock``) carries the bag's log time, so nodes run with
``use_sim_time: true`` see the recording's time. When the replay loops, simulated time jumps back
to the start; the nodes of this package reset their filters and timeouts on such a jump.

Topic names: each bag topic is published under its name without the leading "/", a relative
name resolved in this node's namespace and subject to remapping: ``/body_tracking_data`` is
published on ``body_tracking_data`` (``--ros-args -r __ns:=/sim`` gives
``/sim/body_tracking_data``; ``-r body_tracking_data:=/kinect/bodies`` renames it). A ``/clock``
topic in the bag is not replayed (this node publishes its own). Messages are published as the
recorded bytes (no deserialisation), read with ``rosbags.rosbag2.Reader``, which needs no message
definitions for bytes (:func:`dmp_handover.recordings.bag.open_bag`'s ``AnyReader`` reads what it
does not); the bag is opened once for its topics and the first pass.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg

from dmp_handover.errors import RecordingError
from dmp_handover.nodes._runtime import (
    ParameterSpec,
    declare_parameters,
    message_class,
    parameter_kwargs,
    run_node,
)
from dmp_handover.recordings.bag import RawMessage, iterate_connections, open_bag
from dmp_handover.recordings.restamp import Restamper

PARAMETERS = (
    ParameterSpec(
        "bag",
        "",
        "rosbag2 directory to play; empty = the bundled demonstration recording",
        read_only=True,
    ),
    ParameterSpec("rate", 1.0, "playback speed, times real time", low=0.01, high=100.0),
    ParameterSpec(
        "start_offset",
        0.0,
        "start this many seconds after the bag's first message, s",
        low=0.0,
        high=1.0e6,
        read_only=True,
    ),
    ParameterSpec("loop", False, "start over at the end of the bag"),
    ParameterSpec(
        "topics",
        [""],
        "bag topics to play (with or without the leading '/'); [''] or [] = all",
        read_only=True,
    ),
    ParameterSpec(
        "deterministic",
        False,
        "step simulated time by clock_step as fast as the graph keeps up, ignoring wall time",
        read_only=True,
    ),
    ParameterSpec(
        "clock_step",
        0.01,
        "simulated time advanced per deterministic step, s (keep it at most the period of the "
        "fastest topic so that subscribers' queues never overflow)",
        low=1.0e-4,
        high=10.0,
    ),
    ParameterSpec("publish_clock", True, "publish /clock (rosgraph_msgs/Clock) with the log time"),
    ParameterSpec(
        "clock_period_s",
        0.01,
        "real-time mode: wall-clock period of publishing due messages and /clock, s",
        low=0.001,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "max_clock_step_s",
        0.0,
        "real-time mode: the most /clock advances per publication, s; behind the wall clock "
        "after a stall of this machine, the replay catches up by at most this much per "
        "clock_period_s instead of jumping (a node on simulated time then never sees its "
        "inputs go stale in a jump); 0 = no bound: /clock follows the wall clock, as ros2 bag "
        "play --clock does",
        low=0.0,
        high=10.0,
    ),
    ParameterSpec(
        "restamp",
        False,
        "real-time mode: header stamps on the system clock, as a live sensor stamps its data: "
        "every non-zero std_msgs/Header stamp of a played message becomes the system time its "
        "recording time plays at (for a graph on the system clock: publish_clock false, the "
        "nodes' use_sim_time false); false = the recorded stamps",
        read_only=True,
    ),
    ParameterSpec(
        "start_at_s",
        0.0,
        "real-time mode: system time (s since the epoch) at which the recording's start "
        "(start_offset) plays, so that other nodes can be scheduled on the same clock; 0 = "
        "after delay_s and the discovery wait; a time already past when the wait ends plays "
        "from where the recording is at that time, with a warning. Settable until the first "
        "message plays (an orchestrator starts the replay with a far start, waits for its "
        "'started playing' log line, then sets the start it schedules the other nodes on)",
        low=0.0,
        high=1.0e10,
    ),
    ParameterSpec(
        "delay_s",
        0.5,
        "wall-clock wait before the first message so that subscribers are discovered, s",
        low=0.0,
        high=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "wait_for_nodes",
        [""],
        "real-time mode: play only once these nodes (names, or /namespace/name) are on the "
        "graph with topics of their own (their constructor done); [''] = none (then: once "
        "/clock or a played topic has any subscriber)",
        read_only=True,
    ),
    ParameterSpec(
        "clock_subscribers",
        0,
        "real-time mode: also wait until /clock has this many subscribers (the nodes on "
        "simulated time); 0 = no count",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParameterSpec(
        "settle_s",
        1.0,
        "real-time mode: then wait until every discovered subscriber of /clock and of the played "
        "topics is matched and their number has not changed for this long (nodes started "
        "together finish discovering), s; /clock holds the start time meanwhile",
        low=0.0,
        high=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "discovery_timeout_s",
        30.0,
        "longest wait for those subscribers before playing anyway (with a warning), s",
        low=0.0,
        high=600.0,
        read_only=True,
    ),
    ParameterSpec(
        "exit_when_done",
        True,
        "when not looping, end the process (ros2 run, console script) once the bag has "
        "played (after exit_linger_s); false = keep running",
    ),
    ParameterSpec(
        "exit_linger_s",
        0.5,
        "wall time between the last message and the end of the process, so that subscribers "
        "take the last messages, s",
        low=0.0,
        high=60.0,
    ),
    ParameterSpec(
        "autoplay",
        True,
        "play by itself; false = the in-process caller drives it (step() / play())",
        read_only=True,
    ),
    ParameterSpec(
        "sync_topic",
        "",
        "deterministic mode: wait for a message on this topic between steps; empty = no wait",
        read_only=True,
    ),
    ParameterSpec(
        "sync_type",
        "",
        "message type of sync_topic, e.g. sensor_msgs/msg/JointState; empty = discover it",
        read_only=True,
    ),
    ParameterSpec(
        "sync_timeout_s",
        1.0,
        "deterministic mode: step anyway after this much wall time without a sync message, s",
        low=0.001,
        high=600.0,
    ),
)
_PARAMETER_NAMES = {spec.name for spec in PARAMETERS}
_CLOCK_TOPIC = "/clock"
#: Real time, before playing: the ROS graph is asked whether everyone is up this often (s).
DISCOVERY_POLL_S = 0.05
#: Topics every node has (or every node on simulated time): not the sign that a node is up.
_COMMON_TOPICS = frozenset({"/rosout", "/parameter_events", _CLOCK_TOPIC})
_BAG_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: Latched topics (transient local, depth 1: a late subscriber asking for transient local gets
#: the last message, a volatile one the next): the recording's metadata.
LATCHED_TOPICS = frozenset({"/experiment/info"})
LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class _RawBag:
    """A bag opened for its raw messages: topics, first and last log time, then one pass.

    ``rosbags.rosbag2.Reader`` reads a rosbag2 bag's bytes without the message definitions
    (about 10 ms for the bundled recording, against 25 ms for opening ``AnyReader``); whatever it
    cannot open goes through :func:`~dmp_handover.recordings.bag.open_bag`, whose errors name the
    bag.

    Raises
    ------
    RecordingError
        If ``path`` is not a readable bag or holds no message.
    """

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2 import Reader

        self.path = Path(path)
        self._context = None
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception:  # noqa: BLE001 - ROS 1, missing, corrupt: open_bag reads or names it
            self._context = open_bag(self.path)
            reader = self._context.__enter__()
        self._reader = reader
        try:
            if reader.message_count == 0:
                raise RecordingError(f"recording {self.path}: contains no messages")
            self.topics = {topic: info.msgtype or "" for topic, info in reader.topics.items()}
            self.first_ns, self.last_ns = int(reader.start_time), int(reader.end_time) - 1
        except BaseException:
            self.close()
            raise

    def messages(self, topics: list[str]) -> Iterator[RawMessage]:
        """The messages of ``topics`` (those the bag has) in log-time order; the bag is closed
        at the end.

        Raises
        ------
        RecordingError
            If the bag's data is corrupt (naming the bag and the topics).
        """
        wanted = set(topics)
        connections = [c for c in self._reader.connections if c.topic in wanted]
        try:
            yield from iterate_connections(self._reader, self.path, connections, topics)
        finally:
            self.close()

    def close(self) -> None:
        """Close the reader; idempotent."""
        if self._reader is None:
            return
        reader, self._reader = self._reader, None
        if self._context is not None:
            self._context.__exit__(None, None, None)
        else:
            reader.close()


def raw_messages(path: Path, topics: list[str] | None = None) -> Iterator[RawMessage]:
    """The messages of a bag (of ``topics``, default all; a topic the bag lacks gives none) in
    log-time order, as ``bag_replay`` reads them: CDR bytes, one opening of the bag, opened (and
    checked) when this is called and closed when the iteration ends.

    Raises
    ------
    RecordingError
        If ``path`` is not a readable bag, holds no message, or its data is corrupt.
    """
    bag = _RawBag(path)
    return bag.messages(list(bag.topics) if topics is None else list(topics))


def bag_topics(path: Path) -> tuple[dict[str, str], int, int]:
    """``({topic: msgtype}, first log time ns, last log time ns)`` of a bag.

    Raises
    ------
    RecordingError
        If ``path`` is not a readable rosbag2 bag or holds no message.
    """
    bag = _RawBag(path)
    bag.close()
    return bag.topics, bag.first_ns, bag.last_ns


def _default_bag() -> Path:
    from dmp_handover.recordings import bundled_recordings

    try:
        return Path(bundled_recordings()[0])
    except (FileNotFoundError, IndexError, ValueError) as exc:
        raise RecordingError(f"bag: no bag given and no bundled recording found ({exc})") from exc


def _time_msg(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class BagReplay(Node):
    """Node ``bag_replay`` (see the module docstring).

    Keyword arguments named like a parameter (``bag=``, ``deterministic=``, ``clock_step=``...)
    are parameter overrides; the others go to ``rclpy.node.Node``.

    In-process API: :meth:`step`, :meth:`play`, :meth:`wait_for_subscribers`,
    :attr:`sim_time_ns`, :attr:`done`, :attr:`start_time_ns`, :attr:`end_time_ns`,
    :attr:`loop_count`, :attr:`published_count`.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs = parameter_kwargs(kwargs, _PARAMETER_NAMES)
        kwargs.setdefault("node_name", "bag_replay")
        super().__init__(**kwargs)
        values = declare_parameters(self, PARAMETERS)
        self._lock = threading.RLock()
        self._rate = float(values["rate"])
        self._loop = bool(values["loop"])
        self._clock_step_ns = round(values["clock_step"] * 1e9)
        self._publish_clock = bool(values["publish_clock"])
        self._sync_timeout_s = float(values["sync_timeout_s"])
        self._deterministic = bool(values["deterministic"])
        self._restamp = bool(values["restamp"])
        self._start_at_ns = round(float(values["start_at_s"]) * 1e9)
        if self._deterministic and (self._restamp or self._start_at_ns):
            raise ValueError("restamp, start_at_s: real-time mode only (deterministic is true)")

        self.bag_path = Path(values["bag"]) if values["bag"] else _default_bag()
        opened = _RawBag(self.bag_path)  # its first pass is the replay's (no second opening)
        try:
            first_ns, last_ns = opened.first_ns, opened.last_ns
            self._topics = self._select_topics(opened.topics, [t for t in values["topics"] if t])
            self.start_time_ns = first_ns + round(values["start_offset"] * 1e9)
            self.end_time_ns = last_ns
            if not self._topics:
                raise RecordingError(f"{self.bag_path}: no topic to replay")
            if self.start_time_ns > self.end_time_ns:
                raise RecordingError(
                    f"start_offset: {values['start_offset']} s is beyond the end of "
                    f"{self.bag_path} ({(last_ns - first_ns) * 1e-9:.3f} s long)"
                )
            self._messages: Iterator[Any] | None = None
            self._pending: Any = None
            self._rewind(opened)  # the reader now belongs to self._messages
        except BaseException:
            opened.close()
            raise
        self.done = False
        self.loop_count = 0
        self.published_count = 0

        self._bag_publishers = {
            topic: self.create_publisher(
                message_class(msgtype), topic.lstrip("/"),
                LATCHED_QOS if topic in LATCHED_TOPICS else _BAG_QOS,
            )
            for topic, msgtype in self._topics.items()
        }  # fmt: skip
        self._clock_publisher = self.create_publisher(ClockMsg, _CLOCK_TOPIC, 10)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._anchor: tuple[int, int] | None = None  # (steady ns, sim ns) of real-time playback
        self._system_anchor_ns = 0  # system time at which the anchor's sim ns plays
        self._restamper = None
        if self._restamp:
            self._restamper = Restamper(self._system_time_of)
            for topic, msgtype in self._topics.items():  # their code generated now, not later
                try:
                    self._restamper.has_header(msgtype)
                except RecordingError as exc:
                    self.get_logger().warning(f"{topic}: {exc}: played with its recorded stamps")
        self._sync_topic = values["sync_topic"]
        self._sync_type = values["sync_type"]
        self._sync_subscription = None
        self._last_step_wall = 0.0  # wall time of the last synced step; 0 = none yet
        self._clock_period_s = float(values["clock_period_s"])
        self._max_clock_step_ns = round(float(values["max_clock_step_s"]) * 1e9)
        self._delay_s = float(values["delay_s"])
        self._clock_subscribers = int(values["clock_subscribers"])
        self._wait_for_nodes = [n for n in values["wait_for_nodes"] if n]
        self._settle_s = float(values["settle_s"])
        self._settled: tuple[tuple[int, ...], float] | None = None  # (counts, since: monotonic)
        self._last_discovery_poll = -math.inf  # monotonic s of the last graph query
        self._playing_started = False  # real time: past the delay and the discovery wait
        self._discovery_timeout_s = float(values["discovery_timeout_s"])
        self._exit_when_done = bool(values["exit_when_done"])
        self._exit_linger_s = float(values["exit_linger_s"])
        self._done_wall: float | None = None
        #: True once the replay is over and the process should end (``exit_when_done``):
        #: :func:`dmp_handover.nodes._runtime.run_node` then returns.
        self.exit_requested = False
        self._timer = None
        if self._deterministic and self._sync_topic:
            self._ensure_sync_subscription()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        mode = "deterministic" if self._deterministic else f"real time x{self._rate}"
        self.get_logger().info(
            f"replaying {self.bag_path} ({len(self._topics)} topics, "
            f"{(self.end_time_ns - self.start_time_ns) * 1e-9:.2f} s, {mode})"
        )
        if values["autoplay"]:
            self.play()

    # -- setup -----------------------------------------------------------------------------------
    def _select_topics(self, available: dict[str, str], wanted: list[str]) -> dict[str, str]:
        available = {t: m for t, m in available.items() if t != _CLOCK_TOPIC}
        if not wanted:
            chosen = dict(available)
        else:
            by_name = {t.lstrip("/"): t for t in available}
            unknown = [w for w in wanted if w.lstrip("/") not in by_name]
            if unknown:
                raise RecordingError(
                    f"topics: {unknown} not in {self.bag_path} (it has {sorted(available)})"
                )
            chosen = {by_name[w.lstrip("/")]: available[by_name[w.lstrip("/")]] for w in wanted}
        playable = {}
        for topic, msgtype in chosen.items():
            try:
                message_class(msgtype)
            except ValueError as exc:
                self.get_logger().warning(f"{self.bag_path}: not replaying {topic}: {exc}")
                continue
            playable[topic] = msgtype
        return playable

    def _rewind(self, opened: _RawBag | None = None) -> None:
        """Restart reading at start_offset (from ``opened``, else the bag opened again);
        simulated time back to the start."""
        if self._messages is not None and hasattr(self._messages, "close"):
            self._messages.close()
        self._messages = (opened or _RawBag(self.bag_path)).messages(list(self._topics))
        self._pending = None
        self.sim_time_ns = self.start_time_ns
        for raw in self._messages:
            if raw.timestamp_ns >= self.start_time_ns:
                self._pending = raw
                break

    def _publish_until(self, sim_ns: int) -> None:
        """Publish every pending message with log time <= ``sim_ns``."""
        while self._pending is not None and self._pending.timestamp_ns <= sim_ns:
            raw = self._pending
            data = bytes(raw.data)
            if self._restamper is not None:
                try:
                    data = self._restamper(data, raw.msgtype)
                except RecordingError as exc:
                    self.get_logger().error(f"{raw.topic}: {exc}: played as recorded",
                                            throttle_duration_sec=5.0)  # fmt: skip
            self._bag_publishers[raw.topic].publish(data)
            self.published_count += 1
            self._pending = next(self._messages, None) if self._messages is not None else None

    def _publish_time(self, sim_ns: int) -> None:
        self.sim_time_ns = sim_ns
        if self._publish_clock:
            self._clock_publisher.publish(ClockMsg(clock=_time_msg(sim_ns)))

    # -- in-process API --------------------------------------------------------------------------
    def step(self) -> bool:
        """Advance simulated time by ``clock_step``: publish the messages due, then ``/clock``.

        At the end of the bag: with ``loop``, the next step jumps simulated time back to the
        start; without it, :attr:`done` becomes True.

        Returns
        -------
        bool
            False if the replay had already ended (nothing was published), else True.
        """
        with self._lock:
            if self.done:
                return False
            if self._pending is None:  # everything published: loop or stop
                if not self._loop:
                    self.done = True
                    return False
                self._rewind()
                self.loop_count += 1
                self._publish_until(self.sim_time_ns)
                self._publish_time(self.sim_time_ns)
                return True
            new_ns = self.sim_time_ns + self._clock_step_ns
            self._publish_until(new_ns)
            self._publish_time(new_ns)
            if self._pending is None and not self._loop:
                self.done = True
            return True

    def play(self) -> None:
        """Start the timer that plays the bag (real time or deterministic); idempotent."""
        if self._timer is not None:
            if self._timer.is_canceled():
                self._timer.reset()
            return
        self._started_wall = time.monotonic()
        if not self._deterministic:
            period = self._clock_period_s
        elif self._sync_topic:
            period = 1e-3  # steps come from sync messages; the timer handles the timeout
        else:
            period = 1e-4  # as fast as the executor allows
        self._timer = self.create_timer(period, self._on_timer, clock=self._steady)

    def wait_for_subscribers(self, timeout_s: float = 5.0, topics: list[str] | None = None) -> bool:
        """Wait (wall clock) until each replayed topic (or ``topics``) has a subscriber.

        Returns True if they all have one within ``timeout_s``. DDS discovery runs in the
        background, so no executor needs to spin meanwhile.
        """
        wanted = [t for t in self._bag_publishers if topics is None or t.lstrip("/") in
                  {w.lstrip("/") for w in topics}]  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while True:
            if all(self._bag_publishers[t].get_subscription_count() > 0 for t in wanted):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    def destroy_node(self) -> None:
        """Close the bag reader, then destroy the node."""
        with self._lock:
            if self._messages is not None and hasattr(self._messages, "close"):
                self._messages.close()
            self._messages, self._pending = None, None
            self.done = True
        super().destroy_node()

    @property
    def topics(self) -> dict[str, str]:
        """The replayed bag topics and their message types."""
        return dict(self._topics)

    def output_topic(self, bag_topic: str) -> str:
        """The resolved name a bag topic is published on."""
        return self._bag_publishers[bag_topic].topic_name

    # -- timers and parameters -------------------------------------------------------------------
    def _on_timer(self) -> None:
        if self.done:
            if self._done_wall is None:
                self._done_wall = time.monotonic()
                self.get_logger().info(f"finished replaying {self.bag_path}")
            if not (self._exit_when_done and not self._loop):
                if self._timer is not None:
                    self._timer.cancel()
            elif time.monotonic() - self._done_wall >= self._exit_linger_s:
                if self._timer is not None:
                    self._timer.cancel()
                self.exit_requested = True
            return
        waited = time.monotonic() - self._started_wall
        if waited < self._delay_s:
            return
        if not self._deterministic:
            if not self._playing_started:
                if not self._subscribers_ready(waited - self._delay_s):
                    self._publish_time(self.sim_time_ns)  # the clock holds the start meanwhile
                    return
                self._playing_started = True
            self._real_time_tick()
        elif not self._sync_topic:
            self.step()
        else:
            self._ensure_sync_subscription()
            waited = time.monotonic() - self._last_step_wall
            if self._last_step_wall and waited < self._sync_timeout_s:
                return
            if self._last_step_wall:
                self.get_logger().warning(
                    f"no message on {self._sync_topic} for {waited:.2f} s: stepping anyway",
                    throttle_duration_sec=5.0,
                )
            self._synced_step()

    # -- discovery ---------------------------------------------------------------------------
    def _waiting_for(self) -> list[str]:
        """What the replay still waits for before playing (empty: nothing)."""
        me = (self.get_name(), self.get_namespace())
        topics = [_CLOCK_TOPIC, *(p.topic_name for p in self._bag_publishers.values())]
        infos = {t: self.get_subscriptions_info_by_topic(t) for t in topics}
        others = {t: [i for i in v if (i.node_name, i.node_namespace) != me]
                  for t, v in infos.items()}  # fmt: skip
        missing = []
        endpoints: list[int] = []
        if self._wait_for_nodes:
            present = set()
            for name, namespace in self.get_node_names_and_namespaces():
                own = self._own_endpoints(name, namespace)
                if own:  # its constructor has created its topics: it is up
                    present |= {name, f"{namespace.rstrip('/')}/{name}"}
                    endpoints.append(own)
            missing += [f"node {n}" for n in self._wait_for_nodes if n not in present]
        elif not any(others.values()):
            missing.append("a subscriber of /clock or of a played topic")
        clock_count = len(others[_CLOCK_TOPIC])
        if clock_count < self._clock_subscribers:
            missing.append(f"{self._clock_subscribers - clock_count} more /clock subscribers")
        publishers = {_CLOCK_TOPIC: self._clock_publisher}
        publishers.update({p.topic_name: p for p in self._bag_publishers.values()})
        unmatched = [t for t, pub in publishers.items()
                     if pub.get_subscription_count() < len(infos[t])]  # fmt: skip
        if unmatched:
            missing.append("matching on " + ", ".join(unmatched))
        counts = (*(len(infos[t]) for t in topics), *endpoints)
        now = time.monotonic()
        if missing or self._settled is None or self._settled[0] != counts:
            self._settled = (counts, now)
        if not missing and now - self._settled[1] < self._settle_s:
            missing.append(f"{self._settle_s:g} s without a new subscriber")
        return missing

    def _own_endpoints(self, name: str, namespace: str) -> int:
        """How many topics a node publishes or subscribes besides every node's own (/rosout,
        /parameter_events) and /clock."""
        try:
            topics = [t for t, _ in self.get_publisher_names_and_types_by_node(name, namespace)]
            topics += [t for t, _ in self.get_subscriber_names_and_types_by_node(name, namespace)]
        except Exception:  # noqa: BLE001 - the node left the graph meanwhile
            return 0
        return len([t for t in topics if t not in _COMMON_TOPICS])

    def _subscribers_ready(self, waited_s: float) -> bool:
        """Real time: whether playing may start, ``waited_s`` into the discovery wait.

        The ROS graph is asked every :data:`DISCOVERY_POLL_S` at most (a query of it costs
        about 0.7 ms: every timer period would take a third of a core from the nodes that are
        starting up); ``/clock`` holds the start meanwhile at the timer's rate.
        """
        now = time.monotonic()
        if now - self._last_discovery_poll < DISCOVERY_POLL_S:
            return False
        self._last_discovery_poll = now
        missing = self._waiting_for()
        if not missing:
            return True
        if waited_s < self._discovery_timeout_s:
            return False
        self.get_logger().warning(
            f"still waiting for {'; '.join(missing)} after {waited_s:.1f} s: playing anyway"
        )
        return True

    def _synced_step(self) -> None:
        self._last_step_wall = time.monotonic()
        self.step()

    def _on_sync(self, _msg: bytes) -> None:
        if self._last_step_wall and not self.done:
            self._synced_step()

    def _system_time_of(self, sim_ns: int) -> int:
        """The system time (ns) at which the recording's time ``sim_ns`` plays (restamp)."""
        return self._system_anchor_ns + round((sim_ns - self._anchor[1]) / self._rate)

    def _set_anchor(self, steady_ns: int, sim_ns: int) -> None:
        """Real time from here: ``sim_ns`` plays now (steady ``steady_ns``)."""
        self._anchor = (steady_ns, sim_ns)
        self._system_anchor_ns = time.time_ns() - (self._steady.now().nanoseconds - steady_ns)

    def _first_anchor(self, steady_ns: int) -> None:
        """The start of playing: now, or at ``start_at_s`` (the steady time it maps to);
        logged with the mapping of the recording's time to the system clock."""
        if not self._start_at_ns:
            self._set_anchor(steady_ns, self.sim_time_ns)
        else:
            ahead_ns = self._start_at_ns - time.time_ns()  # > 0: the wait ended early
            if ahead_ns < 0:
                self.get_logger().warning(
                    f"start_at_s {self._start_at_ns * 1e-9:.3f} passed {-ahead_ns * 1e-9:.3f} s "
                    "before the nodes were ready: playing from where the recording is now"
                )
            self._anchor = (steady_ns + ahead_ns, self.sim_time_ns)
            self._system_anchor_ns = self._start_at_ns
        self.get_logger().info(
            f"started playing at x{self._rate:g} real time: recording time "
            f"{self._anchor[1] * 1e-9:.9f} s plays at system time "
            f"{self._system_anchor_ns * 1e-9:.9f} s"
            + (" (header stamps on the system clock)" if self._restamp else "")
        )

    def _real_time_tick(self) -> None:
        with self._lock:
            now = self._steady.now().nanoseconds
            if self._anchor is None:
                if self.loop_count == 0 and self.sim_time_ns == self.start_time_ns:
                    self._first_anchor(now)
                else:  # a rate change re-anchors where the replay is
                    self._set_anchor(now, self.sim_time_ns)
            if now < self._anchor[0]:  # start_at_s not yet come
                self._publish_time(self.sim_time_ns)
                return
            target = self._anchor[1] + round((now - self._anchor[0]) * self._rate)
            if self._pending is None:
                if not self._loop:
                    self.done = True
                    return
                self._rewind()
                self.loop_count += 1
                self._set_anchor(now, self.sim_time_ns)
                target = self.sim_time_ns
            if 0 < self._max_clock_step_ns < target - self.sim_time_ns:
                target = self.sim_time_ns + self._max_clock_step_ns  # behind: catching up
            self._publish_until(target)
            self._publish_time(target)
            if self._pending is None and not self._loop:
                self.done = True

    def _ensure_sync_subscription(self) -> None:
        if self._sync_subscription is not None:
            return
        msgtype = self._sync_type
        if not msgtype:
            resolved = self.resolve_topic_name(self._sync_topic)
            types = dict(self.get_topic_names_and_types()).get(resolved)
            if not types:
                return  # not discovered yet: steps go on at the sync timeout meanwhile
            msgtype = types[0]
        try:
            cls = message_class(msgtype)
        except ValueError as exc:
            self.get_logger().warning(f"sync_topic: {exc}", throttle_duration_sec=5.0)
            return
        self._sync_subscription = self.create_subscription(
            cls, self._sync_topic, self._on_sync, qos_profile_sensor_data, raw=True
        )

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        with self._lock:
            for p in parameters:
                if p.name == "start_at_s":
                    if self._deterministic:
                        return SetParametersResult(successful=False,
                                                   reason="start_at_s: real-time mode only")
                    if self.published_count or self.loop_count:
                        return SetParametersResult(
                            successful=False, reason="start_at_s: the recording already plays")
            for p in parameters:
                if p.name == "start_at_s":  # a new start before anything played: re-anchored
                    self._start_at_ns = round(float(p.value) * 1e9)
                    self._anchor = None
                elif p.name == "rate":
                    self._rate = float(p.value)
                    self._anchor = None  # re-anchor at the current simulated time
                elif p.name == "exit_when_done":
                    self._exit_when_done = bool(p.value)
                elif p.name == "exit_linger_s":
                    self._exit_linger_s = float(p.value)
                elif p.name == "loop":
                    self._loop = bool(p.value)
                    if self._loop and self.done:
                        self.done = False
                        self._done_wall = None
                        if self._timer is not None:
                            self.play()
                elif p.name == "clock_step":
                    self._clock_step_ns = round(float(p.value) * 1e9)
                elif p.name == "publish_clock":
                    self._publish_clock = bool(p.value)
                elif p.name == "max_clock_step_s":
                    self._max_clock_step_ns = round(float(p.value) * 1e9)
                elif p.name == "sync_timeout_s":
                    self._sync_timeout_s = float(p.value)
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``bag_replay`` executable."""
    return run_node(BagReplay, args)


if __name__ == "__main__":
    raise SystemExit(main())
