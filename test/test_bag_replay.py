"""bag_replay: deterministic stepping, real-time playback, /clock, loop, offsets, topic names,
and a looping replay driving skeleton_adapter."""

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import HANG_GUARD_S, executable, sigint_after_log, spin_until
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Empty, String
from visualization_msgs.msg import MarkerArray

from dmp_handover.errors import RecordingError
from dmp_handover.nodes.bag_replay import BagReplay
from dmp_handover.nodes.skeleton_adapter import SkeletonAdapter
from dmp_handover.recordings.azure_kinect import HAND_RIGHT, marker_id
from dmp_handover.recordings.bag import RecordingWriter, jazzy_typestore

pytestmark = pytest.mark.ros

T0_NS = 1_700_000_000 * 10**9
MOCAP_PERIOD_NS = 10_000_000  # 100 Hz
SKELETON_PERIOD_NS = 33_333_333  # 30 Hz
N_MOCAP, N_SKELETON = 50, 15
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _header(store, ns, frame):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)


def _pose(store, ns, x):
    t = store.types
    return t["geometry_msgs/msg/PoseStamped"](
        header=_header(store, ns, "mocap"),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=0.0, z=1.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def _skeleton(store, ns, z):
    t = store.types
    Marker = t["visualization_msgs/msg/Marker"]
    marker = Marker(
        header=_header(store, ns, "depth_camera_link"),
        ns="",
        id=marker_id(1, HAND_RIGHT),
        type=2,
        action=0,
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.1, y=0.0, z=float(z)),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        scale=t["geometry_msgs/msg/Vector3"](x=0.05, y=0.05, z=0.05),
        color=t["std_msgs/msg/ColorRGBA"](r=1.0, g=0.0, b=0.0, a=1.0),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        frame_locked=False,
        points=[],
        colors=[],
        texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](
            header=_header(store, 0, ""), format="", data=np.zeros(0, np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )
    return t["visualization_msgs/msg/MarkerArray"](markers=[marker])


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """0.49 s of /mocap/giver/hand (x = index), /body_tracking_data (z = 1 + index/10) at
    30 Hz and one /experiment/info, written as MCAP."""
    path = tmp_path_factory.mktemp("bags") / "small"
    store = jazzy_typestore()
    with RecordingWriter(path) as writer:
        writer.write("/experiment/info", T0_NS, store.types["std_msgs/msg/String"](data="{}"))
        for i in range(N_MOCAP):
            ns = T0_NS + i * MOCAP_PERIOD_NS
            writer.write("/mocap/giver/hand", ns, _pose(store, ns, i))
        for i in range(N_SKELETON):
            ns = T0_NS + i * SKELETON_PERIOD_NS
            writer.write("/body_tracking_data", ns, _skeleton(store, ns, 1.0 + i / 10))
    return path


def log_times(topics=None):
    times = [("/experiment/info", T0_NS)]
    times += [("/mocap/giver/hand", T0_NS + i * MOCAP_PERIOD_NS) for i in range(N_MOCAP)]
    times += [("/body_tracking_data", T0_NS + i * SKELETON_PERIOD_NS) for i in range(N_SKELETON)]
    return sorted(t for topic, t in times if topics is None or topic in topics)


class Probe(Node):
    def __init__(self, context, tick_topic=None):
        super().__init__("probe", context=context)
        self.poses, self.skeletons, self.infos, self.clocks = [], [], [], []
        self.pose_arrivals_ns = []  # system time at which each pose was taken
        self.create_subscription(PoseStamped, "mocap/giver/hand", self._on_pose, RELIABLE)
        self.create_subscription(MarkerArray, "body_tracking_data", self.skeletons.append, RELIABLE)
        self.create_subscription(String, "experiment/info", self.infos.append, RELIABLE)
        self.create_subscription(Clock, "/clock", self._on_clock, RELIABLE)
        self.ticks_left = 0
        self.tick = self.create_publisher(Empty, tick_topic, 10) if tick_topic else None

    def _on_pose(self, msg):
        self.poses.append(msg)
        self.pose_arrivals_ns.append(time.time_ns())

    def _on_clock(self, msg):
        self.clocks.append(msg.clock.sec * 10**9 + msg.clock.nanosec)
        if self.tick is not None and self.ticks_left > 0:
            self.ticks_left -= 1
            self.tick.publish(Empty())


def connect(executor, replay, probe):
    assert replay.wait_for_subscribers(timeout_s=HANG_GUARD_S)
    spin_until(
        executor,
        lambda: all(
            probe.count_publishers(t) > 0
            for t in ("mocap/giver/hand", "body_tracking_data", "experiment/info", "/clock")
        ),
    )


def test_deterministic_steps_publish_every_message_due_then_the_clock(ros, bag):
    context, executor, add = ros
    replay = add(BagReplay(bag=bag, deterministic=True, autoplay=False, clock_step=0.01,
                           context=context))  # fmt: skip
    probe = add(Probe(context))
    connect(executor, replay, probe)
    times = log_times()
    assert replay.start_time_ns == T0_NS and replay.end_time_ns == times[-1]
    steps = 0
    while replay.step():
        steps += 1
        assert replay.sim_time_ns == T0_NS + steps * 10_000_000
        # published so far: exactly the messages with log time <= simulated time
        assert replay.published_count == sum(t <= replay.sim_time_ns for t in times)
    assert replay.done and not replay.step()
    assert steps == 49  # the last message is at 0.49 s
    spin_until(executor, lambda: len(probe.clocks) == steps and len(probe.poses) == N_MOCAP
               and len(probe.skeletons) == N_SKELETON and len(probe.infos) == 1)  # fmt: skip
    assert [p.pose.position.x for p in probe.poses] == list(range(N_MOCAP))  # bytes as recorded
    assert [round((s.markers[0].pose.position.z - 1.0) * 10) for s in probe.skeletons] == list(
        range(N_SKELETON)
    )
    assert probe.clocks == [T0_NS + k * 10_000_000 for k in range(1, steps + 1)]


def test_loop_jumps_simulated_time_back_to_the_start(ros, bag):
    context, _, add = ros
    replay = add(BagReplay(bag=bag, deterministic=True, autoplay=False, loop=True,
                           clock_step=0.05, start_offset=0.1, context=context))  # fmt: skip
    start = T0_NS + 100_000_000
    sim = []
    for _ in range(30):
        assert replay.step()
        sim.append(replay.sim_time_ns)
    assert replay.loop_count >= 2 and not replay.done
    jumps = [i for i in range(1, len(sim)) if sim[i] < sim[i - 1]]
    assert len(jumps) == replay.loop_count
    assert all(sim[i] == start for i in jumps)
    per_loop = sum(t >= start for t in log_times())
    assert replay.published_count >= per_loop * replay.loop_count


def test_start_offset_skips_earlier_messages_and_topics_select(ros, bag):
    context, _, add = ros
    replay = add(BagReplay(bag=bag, deterministic=True, autoplay=False, start_offset=0.25,
                           topics=["mocap/giver/hand"], context=context))  # fmt: skip
    assert list(replay.topics) == ["/mocap/giver/hand"]
    while replay.step():
        pass
    assert replay.published_count == sum(t >= T0_NS + 250_000_000 for t in log_times(
        {"/mocap/giver/hand"}))  # fmt: skip
    with pytest.raises(RecordingError, match="/nope"):
        BagReplay(bag=bag, topics=["/nope"], autoplay=False, context=context)
    with pytest.raises(RecordingError, match="start_offset"):
        BagReplay(bag=bag, start_offset=5.0, autoplay=False, context=context)
    with pytest.raises(RecordingError, match="missing"):
        BagReplay(bag=bag.parent / "missing", autoplay=False, context=context)


def test_topics_are_published_under_relative_names(ros, bag):
    context, _, add = ros
    replay = add(BagReplay(
        bag=bag, autoplay=False, namespace="sim", context=context,
        cli_args=["--ros-args", "-r", "body_tracking_data:=/kinect/bodies"],
    ))  # fmt: skip
    assert replay.output_topic("/mocap/giver/hand") == "/sim/mocap/giver/hand"
    assert replay.output_topic("/body_tracking_data") == "/kinect/bodies"


def test_real_time_playback_delivers_everything_on_a_monotonic_clock(ros, bag):
    context, executor, add = ros
    probe = add(Probe(context))
    replay = add(BagReplay(bag=bag, rate=10.0, delay_s=0.0, autoplay=False, context=context))
    connect(executor, replay, probe)
    replay.play()
    spin_until(executor, lambda: replay.done)
    spin_until(executor, lambda: len(probe.poses) == N_MOCAP
               and len(probe.skeletons) == N_SKELETON and len(probe.infos) == 1)  # fmt: skip
    assert [p.pose.position.x for p in probe.poses] == list(range(N_MOCAP))
    spin_until(executor, lambda: probe.clocks and probe.clocks[-1] >= log_times()[-1])
    assert all(b >= a for a, b in zip(probe.clocks, probe.clocks[1:], strict=False))
    assert probe.clocks[0] >= T0_NS


@pytest.mark.parametrize("max_step_s", [0.004, 0.0])
def test_real_time_clock_steps_are_bounded_after_a_stall(ros, bag, max_step_s):
    """``max_clock_step_s``: after a stall of the replaying process (here 0.25 s without a
    callback), /clock catches up in steps of at most that much instead of jumping; 0 keeps
    the unbounded clock of ``ros2 bag play`` (a jump of the stall's length)."""
    context, executor, add = ros
    probe = add(Probe(context))
    replay = add(BagReplay(bag=bag, rate=1.0, delay_s=0.0, autoplay=False, clock_period_s=0.002,
                           max_clock_step_s=max_step_s, context=context))  # fmt: skip
    connect(executor, replay, probe)
    replay.play()
    spin_until(executor, lambda: len(probe.clocks) > 5 and probe.clocks[-1] > T0_NS)
    time.sleep(0.25)  # the stall: nothing runs, the wall clock goes on
    spin_until(executor, lambda: replay.done)
    spin_until(executor, lambda: probe.clocks[-1] >= log_times()[-1])
    steps = np.diff(probe.clocks)
    assert np.all(steps >= 0)
    if max_step_s:
        assert steps.max() <= round(max_step_s * 1e9)
    else:
        assert steps.max() >= 0.2e9
    assert len(probe.poses) == N_MOCAP  # nothing lost either way


def _stamp_ns(header):
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def test_restamped_playback_puts_the_recording_on_the_system_clock_at_start_at(ros, bag):
    """``restamp`` and ``start_at_s``, for a graph on the system clock: started holding its
    start far ahead, the replay plays nothing until ``start_at_s`` is set; then the recording's
    start plays at it, every header stamp is the system time its recording time plays at (at
    rate 2, half the recorded intervals), no message is published before its stamp, an unset
    stamp (the marker's texture) stays unset, no /clock goes out, and once it plays its start
    can no longer be moved."""
    context, executor, add = ros
    probe = add(Probe(context))
    replay = add(BagReplay(bag=bag, rate=2.0, delay_s=0.0, autoplay=False, restamp=True,
                           start_at_s=1.0e10, publish_clock=False, clock_period_s=0.002,
                           settle_s=0.0, context=context))  # fmt: skip
    connect(executor, replay, probe)
    replay.play()
    held_until = time.monotonic() + 0.3
    spin_until(executor, lambda: time.monotonic() > held_until)
    assert replay.published_count == 0 and not probe.poses
    start_at = time.time() + 0.2
    assert replay.set_parameters([Parameter("start_at_s", value=start_at)])[0].successful
    spin_until(executor, lambda: replay.done and len(probe.poses) == N_MOCAP
               and len(probe.skeletons) == N_SKELETON)  # fmt: skip
    late = replay.set_parameters([Parameter("start_at_s", value=start_at + 1.0)])[0]
    assert not late.successful and "already plays" in late.reason
    origin = round(start_at * 1e9)
    assert [_stamp_ns(p.header) for p in probe.poses] == [
        origin + i * MOCAP_PERIOD_NS // 2 for i in range(N_MOCAP)]
    assert [_stamp_ns(m.markers[0].header) for m in probe.skeletons] == [
        origin + round(i * SKELETON_PERIOD_NS / 2) for i in range(N_SKELETON)]
    assert all(_stamp_ns(m.markers[0].texture.header) == 0 for m in probe.skeletons)
    # published when its time came (the system and steady clocks read 1 ms apart at most)
    lateness = np.subtract(probe.pose_arrivals_ns, [_stamp_ns(p.header) for p in probe.poses])
    assert lateness.min() >= -1_000_000
    assert probe.clocks == []
    assert [p.pose.position.x for p in probe.poses] == list(range(N_MOCAP))


def test_restamp_and_start_at_are_refused_in_deterministic_mode(ros, bag):
    context, _, _ = ros
    for extra in ({"restamp": True}, {"start_at_s": 1.0e9}):
        with pytest.raises(ValueError, match="real-time mode only"):
            BagReplay(bag=bag, deterministic=True, autoplay=False, context=context, **extra)


def test_standalone_deterministic_mode_waits_for_the_sync_topic(ros, bag):
    context, executor, add = ros
    probe = add(Probe(context, tick_topic="tick"))
    replay = add(BagReplay(bag=bag, deterministic=True, delay_s=0.0, sync_topic="tick",
                           sync_type="std_msgs/msg/Empty", sync_timeout_s=600.0,
                           autoplay=False, context=context))  # fmt: skip
    connect(executor, replay, probe)
    spin_until(executor, lambda: probe.count_subscribers("tick") > 0)
    probe.ticks_left = 10  # the "downstream graph" answers the first 10 clock ticks only
    replay.play()
    spin_until(executor, lambda: len(probe.clocks) == 11)
    end = time.monotonic() + 0.3
    while time.monotonic() < end:  # no answer: no progress (the sync timeout is 10 minutes)
        executor.spin_once(timeout_sec=0.01)
    assert len(probe.clocks) == 11 and replay.sim_time_ns == T0_NS + 11 * 10_000_000
    probe.ticks_left = 1000
    probe.tick.publish(Empty())
    spin_until(executor, lambda: replay.done)
    spin_until(executor, lambda: len(probe.poses) == N_MOCAP)


def test_a_looping_replay_resets_the_adapter_cleanly(ros, bag):
    context, executor, add = ros
    replay = add(BagReplay(bag=bag, deterministic=True, autoplay=False, loop=True,
                           topics=["/body_tracking_data"], clock_step=0.01,
                           context=context))  # fmt: skip
    adapter = add(SkeletonAdapter(context=context, parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("min_cutoff", value=0.5)]))  # fmt: skip
    hands = []

    class Sink(Node):
        def __init__(self):
            super().__init__("sink", context=context)
            self.create_subscription(PoseStamped, "human/hand", hands.append, RELIABLE)

    add(Sink())
    assert replay.wait_for_subscribers(timeout_s=HANG_GUARD_S)
    spin_until(executor, lambda: adapter.count_publishers("body_tracking_data") > 0
               and adapter.publisher.get_subscription_count() > 0)  # fmt: skip
    while replay.loop_count < 2:
        replay.step()
        spin_until(executor, lambda: adapter.received_count == replay.published_count)
    spin_until(executor, lambda: len(hands) == adapter.published_count)
    assert adapter.published_count == replay.published_count  # every frame gave a hand
    stamps = [h.header.stamp.sec * 10**9 + h.header.stamp.nanosec for h in hands]
    z = [h.pose.position for h in hands]
    restarts = [i for i, s in enumerate(stamps) if s == T0_NS]
    assert len(restarts) == 3  # the first frame, then after each of the two loops
    T = adapter.tracker.camera_in_base
    raw_first = T.apply([0.1, 0.0, 1.0])
    for i in restarts:  # each restart is unfiltered: the jump back reset the filter
        np.testing.assert_allclose([z[i].x, z[i].y, z[i].z], raw_first, atol=1e-12)


def test_sigint_ends_the_executable_cleanly(bag):
    # rate 0.2: SIGINT arrives during playback, before the first loop. (Each loop reopens the
    # bag, and rosbags exec()s generated code when opening; CPython turns a KeyboardInterrupt
    # raised inside exec() of a string into a SIGINT exit status -2 even when it is caught.)
    status, output = sigint_after_log(
        [*executable("bag_replay", "dmp_handover.nodes.bag_replay"), "--ros-args",
         "-p", f"bag:={bag}", "-p", "loop:=true", "-p", "rate:=0.2"],
        'replaying',
    )
    assert status == 0
    assert "Traceback" not in output


def test_parameters_out_of_range_or_read_only_are_refused(ros, bag):
    context, _, add = ros
    replay = add(BagReplay(bag=bag, deterministic=True, autoplay=False, context=context))
    for name, value in (("rate", 0.0), ("clock_step", -0.01), ("bag", "/elsewhere"),
                        ("deterministic", False), ("sync_timeout_s", 1e9)):  # fmt: skip
        old = replay.get_parameter(name).value
        result = replay.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason
        assert replay.get_parameter(name).value == old
    assert replay.set_parameters([Parameter("clock_step", value=0.02)])[0].successful
    replay.step()
    assert replay.sim_time_ns == T0_NS + 20_000_000
