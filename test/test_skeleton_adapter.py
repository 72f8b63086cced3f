"""skeleton_adapter in an in-process executor: transform, filter, body selection, tracking loss,
bad messages, parameter refusals, time jumps, SIGINT."""

import math
import os

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import HANG_GUARD_S, executable, sigint_after_log, spin_until
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker, MarkerArray

from dmp_handover.nodes.skeleton_adapter import SkeletonAdapter, camera_transform
from dmp_handover.perception import OneEuroFilter
from dmp_handover.recordings.azure_kinect import HAND_LEFT, HAND_RIGHT, marker_id

pytestmark = pytest.mark.ros



class Probe(Node):
    """Publishes skeletons (and optionally /clock), collects human/hand."""

    def __init__(self, context):
        super().__init__("probe", context=context)
        self.skeleton = self.create_publisher(MarkerArray, "body_tracking_data", 10)
        self.clock = self.create_publisher(Clock, "/clock", 10)
        self.hands: list[PoseStamped] = []
        self.create_subscription(PoseStamped, "human/hand", self.hands.append, 10)


def skeleton(bodies, stamp_s, frame="depth_camera_link", joints=(2, HAND_LEFT, HAND_RIGHT)):
    """A MarkerArray: per body, joints at ``offset + 0.01 * joint`` along camera x."""
    msg = MarkerArray()
    sec, nsec = divmod(round(stamp_s * 1e9), 1_000_000_000)
    for body_id, offset in bodies.items():
        for j in joints:
            m = Marker()
            m.header.frame_id = frame
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            m.id = marker_id(body_id, j)
            m.type = Marker.SPHERE
            m.pose.position.x = float(offset[0] + 0.01 * j)
            m.pose.position.y = float(offset[1])
            m.pose.position.z = float(offset[2])
            msg.markers.append(m)
    return msg


def hand_camera(offset, joint=HAND_RIGHT):
    return np.array([offset[0] + 0.01 * joint, offset[1], offset[2]])


def position(pose):
    return np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])


def connected(executor, probe, adapter):
    spin_until(
        executor,
        lambda: (
            probe.skeleton.get_subscription_count() > 0
            and adapter.publisher.get_subscription_count() > 0
            and probe.count_publishers("human/hand") > 0
        ),
    )


def send(executor, probe, msg, expect_output=True):
    """Publish one skeleton and spin until the adapter has processed it."""
    before_seen, before_out = probe.hands[:], len(probe.hands)
    received = send.adapter.received_count
    probe.skeleton.publish(msg)
    spin_until(executor, lambda: send.adapter.received_count > received)
    if expect_output:
        spin_until(executor, lambda: len(probe.hands) > before_out)
        return probe.hands[-1]
    assert probe.hands == before_seen
    return None


def make(ros, **params):
    context, executor, add = ros
    adapter = SkeletonAdapter(
        context=context,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )
    add(adapter)
    probe = add(Probe(context))
    connected(executor, probe, adapter)
    send.adapter = adapter
    return adapter, probe, executor


def test_default_camera_pose_looks_along_the_robot_x_axis():
    # depth_camera_link: x right, y down, z forward; by default 0.4 m above the base, looking
    # toward the giver (+x of lwr_base): forward -> +x, right -> -y, down -> -z.
    T = camera_transform([0.0, 0.0, 0.4], [-0.5, 0.5, -0.5, 0.5])
    np.testing.assert_allclose(T.apply([0.0, 0.0, 1.0]), [1.0, 0.0, 0.4], atol=1e-12)
    np.testing.assert_allclose(T.apply([0.1, 0.0, 0.0]), [0.0, -0.1, 0.4], atol=1e-12)
    np.testing.assert_allclose(T.apply([0.0, 0.1, 0.0]), [0.0, 0.0, 0.3], atol=1e-12)


def test_publishes_the_nearest_partners_hand_in_lwr_base_filtered(ros):
    pos, quat = [0.1, -0.2, 0.5], [0.1, 0.2, -0.3, 0.9]
    _, probe, executor = make(
        ros, camera_position=pos, camera_orientation=quat, min_cutoff=1.0, beta=5.0
    )
    T = camera_transform(pos, quat)
    near, far = [0.0, 0.1, 1.2], [0.3, 0.0, 3.0]  # the camera faces the partner: near = nearer
    assert np.linalg.norm(T.apply(near)) < np.linalg.norm(T.apply(far))
    first = send(executor, probe, skeleton({4: far, 2: near}, 10.0))
    assert first.header.frame_id == "lwr_base"
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (10, 0)
    # first sample of a track is unfiltered: exactly R p + t of the right hand of body 2
    np.testing.assert_allclose(position(first), T.apply(hand_camera(near)), atol=1e-12)
    assert first.pose.orientation.w == 1.0
    # then the One Euro filter with the node's parameters, on the transformed samples
    reference = OneEuroFilter(min_cutoff=1.0, beta=5.0, d_cutoff=1.0)
    reference.filter(10.0, T.apply(hand_camera(near)))
    for k in range(1, 6):
        moved = [near[0], near[1], near[2] - 0.05 * k]
        out = send(executor, probe, skeleton({4: far, 2: moved}, 10.0 + k / 30))
        expected = reference.filter(10.0 + k / 30, T.apply(hand_camera(moved)))
        np.testing.assert_allclose(position(out), expected, atol=1e-12)
    raw = T.apply(hand_camera(moved))
    assert np.linalg.norm(position(out) - raw) > 1e-4  # it did filter (lag behind the motion)


def test_missing_bodies_and_bad_markers_publish_nothing_and_never_crash(ros):
    _, probe, executor = make(ros, timeout_s=5.0)
    body = {1: [0.0, 0.0, 1.5]}
    send(executor, probe, skeleton(body, 1.0))
    bad_messages = [
        MarkerArray(),  # empty
        skeleton({1: [math.nan, 0.0, 1.5]}, 1.1),  # NaN
        skeleton({1: [math.inf, 0.0, 1.5]}, 1.2),  # inf
        skeleton(body, 1.3, frame="camera_base"),  # wrong frame
        skeleton(body, 1.4, joints=(2, 40, 77)),  # unknown joints, no hand
        skeleton(body, 1.5, joints=(HAND_RIGHT, HAND_RIGHT, HAND_RIGHT)),  # duplicate ids
        skeleton({-1: [0.0, 0.0, 1.5]}, 1.6),  # negative ids
    ]
    delete_all = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])
    bad_messages.append(delete_all)
    good = serialize_message(skeleton(body, 1.65))
    bad_messages += [good[: len(good) // 2], b"\x00\x01\x00\x00", b"garbage!"]  # not CDR
    for msg in bad_messages:
        send(executor, probe, msg, expect_output=False)
    # still alive and tracking: a good message is published again
    out = send(executor, probe, skeleton(body, 1.7))
    assert out.header.stamp.sec == 1


def _full_markers(rng, n):
    """Markers with every field filled (sequences, texture, mesh, text), random actions."""
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import UVCoordinate

    msg = MarkerArray()
    for k in range(n):
        m = Marker()
        m.header.frame_id = ["depth_camera_link", "", "a/b\u00e9"][k % 3]
        m.header.stamp.sec, m.header.stamp.nanosec = int(rng.integers(-5, 10**6)), k * 7919
        m.ns, m.id, m.type = "x" * (k % 5), int(rng.integers(-(2**31), 2**31)), k % 11
        m.action = [Marker.ADD, Marker.ADD, Marker.DELETE, Marker.DELETEALL][k % 4]
        p, q = m.pose.position, m.pose.orientation
        p.x, p.y, p.z, q.x, q.y, q.z, q.w = (float(v) for v in rng.normal(size=7))
        m.scale.x, m.color.r, m.frame_locked = 0.1, 0.5, bool(k % 2)
        m.points = [Point(x=float(v)) for v in rng.normal(size=k % 3)]
        m.colors = [ColorRGBA(g=0.25)] * (k % 4)
        m.texture_resource = "t" * (k % 6)
        m.texture.header.frame_id, m.texture.format = "tex" * (k % 2), "png"[: k % 4]
        m.texture.data = bytes(range(k % 9))
        m.uv_coordinates = [UVCoordinate(u=0.5, v=0.25)] * (k % 3)
        m.text, m.mesh_resource, m.mesh_file.filename = "hi" * (k % 3), "m" * (k % 2), "f"
        m.mesh_file.data = bytes(k % 5)
        m.mesh_use_embedded_materials = bool(k % 3)
        msg.markers.append(m)
    return msg


def test_joint_markers_read_from_cdr_equal_rclpys_deserialisation():
    """The fields the adapter uses, read from the bytes, equal rclpy's deserialised message,
    in little- and big-endian CDR, whatever the other fields hold; bad bytes: ValueError."""
    from dmp_handover.nodes._skeleton_cdr import read_joint_markers
    from dmp_handover.orchestration import serialize_cdr
    from dmp_handover.recordings.bag import jazzy_typestore

    store = jazzy_typestore()
    rng = np.random.default_rng(3)
    for n in (0, 1, 2, 7, 40):
        msg = _full_markers(rng, n)
        data = serialize_cdr(msg)
        back = deserialize_message(data, MarkerArray)
        expected = [
            (m.id, m.header.frame_id, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
             (m.pose.position.x, m.pose.position.y, m.pose.position.z),
             (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
              m.pose.orientation.w))
            for m in back.markers if m.action == Marker.ADD
        ]  # fmt: skip
        assert [tuple(j) for j in read_joint_markers(data)] == expected
        assert [tuple(j) for j in read_joint_markers(serialize_message(msg))] == expected
        typed = store.deserialize_cdr(data, "visualization_msgs/msg/MarkerArray")
        big = store.serialize_cdr(typed, "visualization_msgs/msg/MarkerArray",
                                  little_endian=False)  # fmt: skip
        assert big[1] == 0  # big-endian encapsulation
        assert [tuple(j) for j in read_joint_markers(big)] == expected
        if n:
            for cut in (5, len(data) // 2, len(data) - 2):
                with pytest.raises(ValueError, match="body_tracking_data"):
                    read_joint_markers(data[:cut])
    with pytest.raises(ValueError, match="not a CDR"):
        read_joint_markers(b"\x07\x01\x00\x00\x00\x00\x00\x00")


def test_several_bodies_fixed_id_and_other_hand(ros):
    adapter, probe, executor = make(ros, body_id=7, hand="left")
    out = send(executor, probe, skeleton({1: [0, 0, 1.0], 7: [0.4, 0, 2.5]}, 1.0))
    T = camera_transform(adapter.get_parameter("camera_position").value,
                         adapter.get_parameter("camera_orientation").value)  # fmt: skip
    np.testing.assert_allclose(position(out), T.apply(hand_camera([0.4, 0, 2.5], HAND_LEFT)))
    send(executor, probe, skeleton({1: [0, 0, 1.0]}, 1.1), expect_output=False)


def test_tracking_loss_by_timeout_resets_the_filter(ros):
    adapter, probe, executor = make(ros, timeout_s=0.2, min_cutoff=0.5)
    T = adapter.tracker.camera_in_base
    send(executor, probe, skeleton({1: [0, 0, 1.5]}, 1.0))
    send(executor, probe, skeleton({1: [0, 0, 1.4]}, 1.03))
    assert adapter.tracker.tracking
    # No message at all: the node's timer declares the loss after timeout_s of its clock.
    spin_until(executor, lambda: not adapter.tracker.tracking)
    # Back (stamps continue): the first sample is unfiltered, nothing of the old track leaks in.
    out = send(executor, probe, skeleton({1: [0.2, 0, 1.0]}, 1.06))
    np.testing.assert_allclose(position(out), T.apply(hand_camera([0.2, 0, 1.0])), atol=1e-12)
    # Messages without the hand, stamped beyond the timeout: loss by message time too.
    send(executor, probe, skeleton({1: [0.2, 0, 1.0]}, 1.5, joints=(2,)), expect_output=False)
    assert not adapter.tracker.tracking


def test_time_jumping_back_resets_instead_of_filtering_with_negative_dt(ros):
    adapter, probe, executor = make(ros, min_cutoff=0.5, use_sim_time=True)
    T = adapter.tracker.camera_in_base
    for k in range(5):
        probe.clock.publish(Clock(clock=rclpy.time.Time(seconds=20.0 + k / 30).to_msg()))
        send(executor, probe, skeleton({1: [0, 0, 1.5 - 0.05 * k]}, 20.0 + k / 30))
    # the replay loops: clock and stamps jump back to 0.5 s
    probe.clock.publish(Clock(clock=rclpy.time.Time(seconds=0.5).to_msg()))
    out = send(executor, probe, skeleton({1: [0.3, 0, 2.0]}, 0.5))
    np.testing.assert_allclose(position(out), T.apply(hand_camera([0.3, 0, 2.0])), atol=1e-12)
    nxt = send(executor, probe, skeleton({1: [0.3, 0, 1.9]}, 0.5 + 1 / 30))
    assert np.all(np.isfinite(position(nxt)))
    between = (position(nxt) - position(out)) @ (
        T.apply(hand_camera([0.3, 0, 1.9])) - position(out)
    )
    assert between > 0  # moves toward the new sample: a normal filter step, dt > 0


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("hand", "both", "hand"),
        ("camera_orientation", [0.0, 0.0, 0.0, 0.0], "camera_orientation"),
        ("camera_position", [1.0, 2.0], "camera_position"),
        ("camera_position", [1.0, math.nan, 0.0], "camera_position"),
        ("min_cutoff", 0.0, ""),  # below the declared range: refused by rclpy
        ("timeout_s", 1000.0, ""),
        ("body_id", -5, ""),
        ("output_frame", "", "output_frame"),
    ],
)
def test_out_of_range_parameters_are_refused_and_old_values_kept(ros, name, value, reason):
    adapter, probe, executor = make(ros)
    old = adapter.get_parameter(name).value
    result = adapter.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert adapter.get_parameter(name).value == old
    send(executor, probe, skeleton({1: [0, 0, 1.5]}, 1.0))  # still working


def test_valid_parameters_apply_at_run_time(ros):
    adapter, probe, executor = make(ros)
    assert adapter.set_parameters([Parameter("hand", value="left")])[0].successful
    assert adapter.set_parameters([Parameter("beta", value=0.5)])[0].successful
    assert adapter.set_parameters([Parameter("output_frame", value="world")])[0].successful
    assert adapter.tracker.hand == "left" and adapter.tracker.filter.beta == 0.5
    out = send(executor, probe, skeleton({1: [0, 0, 1.5]}, 1.0))
    assert out.header.frame_id == "world"
    np.testing.assert_allclose(
        position(out), adapter.tracker.camera_in_base.apply(hand_camera([0, 0, 1.5], HAND_LEFT))
    )


def test_invalid_startup_parameters_raise_value_error_naming_them(ros):
    context, _, _ = ros
    with pytest.raises(ValueError, match="hand"):
        SkeletonAdapter(context=context, parameter_overrides=[Parameter("hand", value="both")])


def test_sigint_ends_the_executable_cleanly():
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    status, output = sigint_after_log(
        executable("skeleton_adapter", "dmp_handover.nodes.skeleton_adapter"),
        'following the', env=env,
    )
    assert status == 0
    assert "Traceback" not in output


@pytest.fixture(scope="module")
def synthetic_bags(tmp_path_factory):
    from dmp_handover.recordings.synthesis import make_bags

    return make_bags(tmp_path_factory.mktemp("synth"), seed=3, count=2, progress=lambda _: None)


def test_replayed_recording_gives_the_givers_hand_in_lwr_base(ros, synthetic_bags):
    """End to end: bag_replay -> skeleton_adapter with the recording's camera pose, against the
    giver's mocap hand expressed in lwr_base (docs/ros_graph.md frame). The Kinect hand joint is not
    the mocap hand marker (a few cm apart) and lags slightly through the filter, but a wrong
    frame, a wrong camera convention or the wrong body would be off by the interpersonal scale
    (~1 m; the second bag holds a second, farther body): 0.1 m separates the two."""
    from dmp_handover.nodes.bag_replay import BagReplay
    from dmp_handover.recordings import load_recording
    from dmp_handover.transforms import Transform, lwr_base_in_mocap

    context, executor, add = ros
    for path in synthetic_bags:
        rec = load_recording(path)
        base_in_mocap = lwr_base_in_mocap(
            rec.marker("receiver", "shoulder").position[0],
            rec.marker("giver", "shoulder").position[0],
        )
        camera_in_base = base_in_mocap.inverse() @ Transform.from_pose(*rec.camera_in_mocap)
        replay = add(BagReplay(bag=path, deterministic=True, autoplay=False, clock_step=0.01,
                               topics=["/body_tracking_data"], context=context,
                               node_name=f"replay_{path.name}"))  # fmt: skip
        adapter = add(SkeletonAdapter(context=context, node_name=f"adapter_{path.name}",
                                      parameter_overrides=[
            Parameter("use_sim_time", value=True),
            Parameter("camera_position", value=[float(v) for v in camera_in_base.translation]),
            Parameter("camera_orientation", value=[float(v) for v in camera_in_base.quaternion]),
        ]))  # fmt: skip
        hands = []
        sink = add(Node(f"sink_{path.name}", context=context))
        sink.create_subscription(PoseStamped, "human/hand", hands.append, 1000)
        assert replay.wait_for_subscribers(timeout_s=HANG_GUARD_S)
        spin_until(executor, lambda a=adapter: a.count_publishers("body_tracking_data") > 0
                   and a.publisher.get_subscription_count() > 0)  # fmt: skip
        while replay.step():
            spin_until(executor, lambda a=adapter, r=replay: a.received_count == r.published_count)
        spin_until(executor, lambda a=adapter, h=hands: len(h) == a.published_count)
        assert len(hands) > 0.5 * adapter.received_count  # the hand is tracked most of the time
        t = np.array([(h.header.stamp.sec * 10**9 + h.header.stamp.nanosec
                       - replay.start_time_ns) * 1e-9 for h in hands])  # fmt: skip
        giver = rec.marker("giver", "hand")
        inside = (t >= giver.t[0]) & (t <= giver.t[-1])
        mocap_hand = base_in_mocap.inverse().apply(giver.interpolate(t[inside]))
        error = np.linalg.norm(np.array([position(h) for h in hands])[inside] - mocap_hand, axis=1)
        assert np.median(error) < 0.1 and error.max() < 0.2
        for node in (replay, adapter, sink):
            executor.remove_node(node)
