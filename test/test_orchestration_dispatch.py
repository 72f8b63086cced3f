"""The direct dispatcher of deterministic runs: rounds, message passing, timers on simulated
time, services, and results equal to rclpy's executor (docs/performance.md #10-#12)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import replay_setpoints
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Int32, String

from dmp_handover.errors import InputError
from dmp_handover.orchestration import DirectDispatcher, build_graph, serialize_cdr

pytestmark = pytest.mark.ros

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


@pytest.fixture
def make(ros_context):
    """``make(name, dispatcher=None, **node kwargs)``: a node in ``ros_context`` (created for
    ``dispatcher`` and added to it, if given), destroyed at teardown."""
    nodes = []

    def factory(name, dispatcher=None, **kwargs):
        if dispatcher is None:
            node = Node(name, context=ros_context, **kwargs)
        else:
            node = dispatcher.create_node(Node, name, context=ros_context, **kwargs)
        nodes.append(node)
        return node

    yield factory
    for node in reversed(nodes):
        node.destroy_node()


def _sim_time():
    return [Parameter("use_sim_time", value=True)]


# ---------------------------------------------------------------------------------- rounds
def test_a_round_runs_what_is_ready_node_by_node_and_defers_what_it_publishes(make):
    """Nodes in the order added, one message per subscription per round, and what a round
    publishes handled in the next round (as after the executor's next wait)."""
    log = []
    dispatcher = DirectDispatcher()
    source = make("source", dispatcher)
    a, b = make("a", dispatcher), make("b", dispatcher)
    x = source.create_publisher(Int32, "x", RELIABLE)
    y = a.create_publisher(Int32, "y", RELIABLE)

    def a_on_x(msg):
        log.append(("a", "x", msg.data))
        y.publish(Int32(data=10 * msg.data))

    a.create_subscription(Int32, "x", a_on_x, RELIABLE)
    b.create_subscription(Int32, "x", lambda m: log.append(("b", "x", m.data)), RELIABLE)
    b.create_subscription(Int32, "y", lambda m: log.append(("b", "y", m.data)), RELIABLE)
    try:
        x.publish(Int32(data=1))
        x.publish(Int32(data=2))
        rounds = []
        while (ran := dispatcher.spin_round()) > 0:
            rounds.append(list(log))
            log.clear()
            assert ran == len(rounds[-1])
        assert rounds == [
            [("a", "x", 1), ("b", "x", 1)],
            [("a", "x", 2), ("b", "x", 2), ("b", "y", 10)],
            [("b", "y", 20)],
        ]
    finally:
        dispatcher.close()


def test_within_a_node_timers_run_before_subscriptions(make):
    log = []
    dispatcher = DirectDispatcher()
    node = make("node", dispatcher)
    pub = node.create_publisher(Int32, "z", RELIABLE)
    node.create_subscription(Int32, "z", lambda m: log.append("subscription"), RELIABLE)
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    timer = node.create_timer(0.001, lambda: log.append("timer"), clock=steady)
    try:
        time.sleep(0.005)  # the steady timer is due
        pub.publish(Int32(data=1))
        assert dispatcher.spin_round() == 2
        assert log == ["timer", "subscription"]
        timer.cancel()
        time.sleep(0.005)
        assert dispatcher.spin_round() == 0  # a cancelled timer is not ready
    finally:
        dispatcher.close()


def _timer_firings(clock_pub, dispatcher_or_graph, node, steps: int, step_ns: int,
                   times_ns=None) -> list[int]:  # fmt: skip
    """The times a 5 ms timer of ``node`` fires at while ``/clock`` takes ``steps`` steps of
    ``step_ns`` (or the times ``times_ns``)."""
    fired = []
    node.create_timer(0.005, lambda: fired.append(node.get_clock().now().nanoseconds))
    for t in times_ns if times_ns is not None else [k * step_ns for k in range(1, steps + 1)]:
        sec, nanosec = divmod(t, 1_000_000_000)
        clock_pub.publish(ClockMsg(clock=Time(sec=sec, nanosec=nanosec)))
        dispatcher_or_graph.spin_until_idle()
    return fired


def test_timers_fire_when_simulated_time_reaches_them(make):
    """A 5 ms timer on a /clock stepped by 2 ms fires at the first step at or past each due
    time, and sees that step's time (the time source runs a round before it)."""
    dispatcher = DirectDispatcher()
    replay = make("replay", dispatcher)
    clock_pub = replay.create_publisher(ClockMsg, "/clock", 10)
    node = make("timed", dispatcher, parameter_overrides=_sim_time())
    try:
        fired = _timer_firings(clock_pub, dispatcher, node, steps=15, step_ns=2_000_000)
    finally:
        dispatcher.close()
    assert fired == [t * 1_000_000 for t in (6, 10, 16, 20, 26, 30)]


#: A clock stepped by 2 ms from 1 s that jumps 1 s back at 1.04 s (a looping bag), goes on.
JUMPING_BACK_NS = [1_000_000_000 + k * 2_000_000 for k in range(1, 21)] + [
    k * 2_000_000 for k in range(1, 21)]


@pytest.mark.parametrize("times_ns", [None, JUMPING_BACK_NS], ids=["steady", "jumping_back"])
def test_timer_firings_equal_the_executors(ros_context, make, times_ns):
    """On a steady clock, and on one jumping back past the timer's last call (where rcl puts
    the next call one period from the new time), a dispatched timer fires when the executor's
    does."""
    from rclpy.executors import SingleThreadedExecutor

    from dmp_handover.orchestration import Graph

    replay = make("replay")
    clock_pub = replay.create_publisher(ClockMsg, "/clock", 10)
    node = make("timed", parameter_overrides=_sim_time())
    executor = SingleThreadedExecutor(context=ros_context)
    graph = Graph(ros_context, executor, {"replay": replay, "timed": node}, owns_context=False)
    for n in (replay, node):
        executor.add_node(n)
    deadline = time.monotonic() + 10.0
    while clock_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        graph.spin_once(0.01)
    try:
        by_executor = _timer_firings(clock_pub, graph, node, 15, 2_000_000, times_ns)
    finally:
        executor.shutdown()
    dispatcher = DirectDispatcher()
    replay2 = make("replay_direct", dispatcher)  # in the order of the executor's nodes
    other = make("timed_direct", dispatcher, parameter_overrides=_sim_time())
    clock2 = replay2.create_publisher(ClockMsg, "/clock", 10)
    try:
        direct = _timer_firings(clock2, dispatcher, other, 15, 2_000_000, times_ns)
    finally:
        dispatcher.close()
    assert by_executor == direct
    if times_ns is not None:  # it went on firing after the jump, every 5 ms or so
        assert sum(t < 1_000_000_000 for t in direct) >= 6


def test_a_paused_node_keeps_its_newest_messages_and_a_removed_one_gets_none(make):
    """As SIGSTOP: a paused node runs nothing and its subscription keeps the newest messages
    of its depth, handled on resuming; a removed node (its process gone) receives nothing."""
    dispatcher = DirectDispatcher()
    talker = make("talker", dispatcher)
    pub = talker.create_publisher(String, "chatter", RELIABLE)
    got = {"paused": [], "removed": []}
    paused = make("paused", dispatcher)
    paused.create_subscription(String, "chatter", lambda m: got["paused"].append(m.data),
                               QoSProfile(depth=3, reliability=ReliabilityPolicy.RELIABLE))
    removed = make("removed", dispatcher)
    removed.create_subscription(String, "chatter", lambda m: got["removed"].append(m.data),
                                RELIABLE)
    try:
        dispatcher.pause_node(paused)
        dispatcher.remove_node(removed)
        for k in range(5):
            pub.publish(String(data=str(k)))
        dispatcher.spin_until_idle()
        assert got == {"paused": [], "removed": []}
        dispatcher.pause_node(paused, False)
        dispatcher.spin_until_idle()
        assert got == {"paused": ["2", "3", "4"], "removed": []}
        with pytest.raises(ValueError, match="removed"):
            dispatcher.pause_node(removed)
    finally:
        dispatcher.close()


# ---------------------------------------------------------------------------------- messages
def test_qos_history_depth_and_compatibility_are_kept(make):
    got_keep2, got_reliable = [], []
    dispatcher = DirectDispatcher()
    pub_node, sub_node = make("pub", dispatcher), make("sub", dispatcher)
    reliable = pub_node.create_publisher(Int32, "r", RELIABLE)
    best_effort = pub_node.create_publisher(Int32, "b", BEST_EFFORT)
    sub_node.create_subscription(
        Int32, "r", lambda m: got_keep2.append(m.data),
        QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE),
    )  # fmt: skip
    sub_node.create_subscription(Int32, "b", lambda m: got_reliable.append(m.data), RELIABLE)
    try:
        for k in range(5):
            reliable.publish(Int32(data=k))
            best_effort.publish(Int32(data=k))
        dispatcher.spin_until_idle()
    finally:
        dispatcher.close()
    assert got_keep2 == [3, 4]  # keep-last 2: the oldest dropped
    assert got_reliable == []  # best effort to reliable: no match in DDS, none here


def test_raw_subscriptions_get_cdr_typed_ones_a_copy_made_at_publish(make):
    from rclpy.serialization import deserialize_message

    raw, typed = [], []
    dispatcher = DirectDispatcher()
    pub_node, sub_node = make("pub", dispatcher), make("sub", dispatcher)
    pub = pub_node.create_publisher(String, "s", RELIABLE)
    sub_node.create_subscription(String, "s", raw.append, RELIABLE, raw=True)
    sub_node.create_subscription(String, "s", typed.append, RELIABLE)
    try:
        msg = String(data="first")
        pub.publish(msg)
        msg.data = "refilled after publish"  # allowed by rclpy: the message was copied
        pub.publish(b"\x00\x01\x00\x00\x04\x00\x00\x00raw\x00")  # CDR bytes published
        dispatcher.spin_until_idle()
    finally:
        dispatcher.close()
    assert raw[0] == serialize_cdr(String(data="first")) and isinstance(raw[0], bytes)
    assert deserialize_message(raw[1], String).data == "raw"
    assert [m.data for m in typed] == ["first", "raw"]
    assert typed[0] is not msg


def test_wrong_type_is_refused_like_rclpy(make):
    dispatcher = DirectDispatcher()
    node = make("node", dispatcher)
    pub = node.create_publisher(String, "s", RELIABLE)
    try:
        with pytest.raises(TypeError, match="Expected"):
            pub.publish(Int32(data=1))
    finally:
        dispatcher.close()
    with pytest.raises(TypeError, match="Expected"):  # closed: rclpy's own publish refuses it
        pub.publish(Int32(data=1))
    pub.publish(String(data="over DDS"))  # and publishes the right type


def test_a_node_not_built_for_the_dispatcher_is_refused_naming_it(make):
    dispatcher = DirectDispatcher()
    with pytest.raises(TypeError, match=r"plain.*node_class"):
        dispatcher.add_node(make("plain"))
    dispatcher.close()


def test_entities_created_while_dispatching_are_picked_up(make):
    got = []
    dispatcher = DirectDispatcher()
    node = make("node", dispatcher)
    pub = node.create_publisher(Int32, "early", RELIABLE)
    try:

        def on_early(msg):
            late_pub = node.create_publisher(Int32, "late", RELIABLE)  # published at once
            late_pub.publish(Int32(data=msg.data + 1))

        node.create_subscription(Int32, "early", on_early, RELIABLE)
        node.create_subscription(Int32, "late", lambda m: got.append(m.data), RELIABLE)
        pub.publish(Int32(data=41))
        dispatcher.spin_until_idle()
    finally:
        dispatcher.close()
    assert got == [42]


def test_services_are_called_and_their_effects_handled(make):
    from std_srvs.srv import Trigger

    got = []
    dispatcher = DirectDispatcher()
    node = make("node", dispatcher)
    out = node.create_publisher(Int32, "started", RELIABLE)
    node.create_subscription(Int32, "started", lambda m: got.append(m.data), RELIABLE)

    def on_start(request, response):
        out.publish(Int32(data=7))
        response.success, response.message = True, "started"
        return response

    node.create_service(Trigger, "dmp/start", on_start)
    try:
        response = dispatcher.call_service("dmp/start")
        assert (response.success, response.message) == (True, "started")
        assert got == [7]  # run to idle after the call
        with pytest.raises(InputError, match="no node"):
            dispatcher.call_service("dmp/nothing")
    finally:
        dispatcher.close()


def test_runaway_graph_is_reported(make):
    dispatcher = DirectDispatcher()
    node = make("node", dispatcher)
    pub = node.create_publisher(Int32, "loop", RELIABLE)
    node.create_subscription(Int32, "loop", lambda m: pub.publish(m), RELIABLE)
    try:
        pub.publish(Int32(data=1))
        with pytest.raises(RuntimeError, match="still busy"):
            dispatcher.spin_until_idle(max_callbacks=100)
    finally:
        dispatcher.close()


# ---------------------------------------------------------------------------------- CDR bytes
def _cdr_cases():
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty, Float64MultiArray, Int64MultiArray, UInt8MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from visualization_msgs.msg import Marker, MarkerArray

    names = [f"lwr_a{i}_joint" for i in range(7)]
    return [
        String(data="ab"), String(data="\u00e9t\u00e9"), Empty(), UInt8MultiArray(data=[1, 2, 3]),
        Float64MultiArray(data=[]), Float64MultiArray(data=[1.0]), Int64MultiArray(data=[]),
        JointState(name=names, position=[0.1] * 7, velocity=[0.2] * 7), JointState(),
        JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
            positions=[0.1] * 7, velocities=[0.0] * 7,
            time_from_start=Duration(nanosec=2_000_000))]),
        MarkerArray(markers=[Marker(ns="ab", text="x"), Marker(ns="abc")]),
        ClockMsg(), PoseStamped(), PoseWithCovarianceStamped(),
    ]  # fmt: skip


def test_serialize_cdr_gives_the_bytes_dds_delivers(ros_context, make):
    """Length as DDS carries it (rclpy's serialize_message pads some types), readable by
    rosbags, and the same message back."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message, serialize_message

    from dmp_handover.nodes._runtime import message_class
    from dmp_handover.orchestration.cdr import cdr_writer
    from dmp_handover.recordings.bag import jazzy_typestore

    node = make("cdr")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    store = jazzy_typestore()
    oversized = written = 0
    try:
        for i, msg in enumerate(_cdr_cases()):
            received = []
            pub = node.create_publisher(type(msg), f"cdr{i}", RELIABLE)
            node.create_subscription(type(msg), f"cdr{i}", received.append, RELIABLE, raw=True)
            deadline = time.monotonic() + 10.0
            while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            pub.publish(msg)
            while not received and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            ours = serialize_cdr(msg)
            name = type(msg).__name__
            assert len(ours) == len(received[0]), name
            oversized += len(serialize_message(msg)) > len(ours)
            assert deserialize_message(ours, type(msg)) == msg, name
            msgtype = f"{type(msg).__module__.split('.')[0]}/msg/{name}"
            assert message_class(msgtype) is type(msg)
            store.deserialize_cdr(ours, msgtype)  # rosbags checks the length
            write = cdr_writer(type(msg))  # packed from the fields: the same but the padding
            if write is not None and not (isinstance(msg, String) and not msg.data.isascii()):
                packed = write(msg)
                assert len(packed) == len(ours), name
                assert deserialize_message(packed, type(msg)) == msg, name
                store.deserialize_cdr(packed, msgtype)
                written += 1
    finally:
        executor.shutdown()
    assert oversized >= 3  # the cases include what rclpy mis-sizes (else this tests nothing)
    assert written == len(_cdr_cases()) - 2  # all but Empty and the non-ASCII string


def test_typed_copies_equal_the_cdr_round_trip_and_are_independent(make):
    """Each typed subscriber gets what DDS would deliver (the CDR round trip), whether the
    copy is made from the fields or, for a value of another type than the field's own (an int
    in a double, a numpy scalar), by the round trip itself; refilling the published object
    afterwards, in place included, changes no copy."""
    import numpy as np
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import ColorRGBA

    from dmp_handover.orchestration.copying import NotCanonical, message_copier

    copied = 0
    for msg in _cdr_cases():
        copy = message_copier(type(msg))
        try:
            made = copy(msg)
        except NotCanonical:  # the non-ASCII string: the round trip encodes it
            assert isinstance(msg, String) and not msg.data.isascii()
            continue
        assert made == deserialize_message(serialize_cdr(msg), type(msg)), msg
        copied += 1
    assert copied == len(_cdr_cases()) - 1
    assert message_copier(ColorRGBA)(ColorRGBA(r=0.1)).r == np.float32(0.1)  # single precision
    odd = PoseStamped()
    odd.pose.orientation.w = 1  # an int, which rclpy's conversion reads as a double's bits
    odd_delivered = deserialize_message(serialize_cdr(odd), PoseStamped)
    with pytest.raises(NotCanonical):
        message_copier(PoseStamped)(odd)

    got = []
    dispatcher = DirectDispatcher()
    pub_node, sub_node = make("pub", dispatcher), make("sub", dispatcher)
    joints = pub_node.create_publisher(JointState, "j", RELIABLE)
    poses = pub_node.create_publisher(PoseStamped, "p", RELIABLE)
    for _ in range(2):
        sub_node.create_subscription(JointState, "j", got.append, RELIABLE)
    sub_node.create_subscription(PoseStamped, "p", got.append, RELIABLE)
    state = JointState(name=["a", "b"], position=[0.1, 0.2], velocity=[1.0, 2.0])
    try:
        joints.publish(state)
        poses.publish(odd)
        state.position[0] = 5.0  # in place: the published array itself
        state.name.append("c")
        odd.pose.position.x = np.float64(3.0)
        poses.publish(odd)
        dispatcher.spin_until_idle()
    finally:
        dispatcher.close()
    first, second, pose, numpy_pose = got
    expected = JointState(name=["a", "b"], position=[0.1, 0.2], velocity=[1.0, 2.0])
    assert first == expected and second == expected and first is not second
    assert first.position is not second.position
    assert pose == odd_delivered  # as DDS delivers it, whatever rclpy makes of the int
    assert type(numpy_pose.pose.position.x) is float and numpy_pose.pose.position.x == 3.0


# ---------------------------------------------------------------------------------- the graph
def _demo_like_overrides(tmp_path):
    from dmp_handover.recordings import bundled_recordings

    return {
        "bag_replay": {"bag": str(bundled_recordings()[0]), "deterministic": True,
                       "autoplay": False, "clock_step": 0.002, "delay_s": 0.0},
        "dmp_node": {"auto_start": False},
        "robot_recorder": {"output": str(tmp_path / "robot")},
    }  # fmt: skip


def _replay(graph, steps: int, start_step: int):
    """Setpoints of ``steps`` deterministic steps (dmp/start after ``start_step``) and the
    recorder's bag read back."""
    from dmp_handover.kinematics import LwrKinematics
    from dmp_handover.orchestration import read_robot_run

    trace = replay_setpoints(graph, steps, start_step)
    replay = graph.node("bag_replay")
    recorder = graph.node("robot_recorder")
    recorder.close()
    run = read_robot_run(recorder.output, replay.start_time_ns, LwrKinematics().joint_names)
    return trace, run


def test_direct_dispatch_gives_the_executors_results_bit_for_bit(tmp_path):
    """The same steps through rclpy's executor (over in-process DDS) and through the direct
    dispatcher: the same setpoints and the same recorded robot, to the last bit."""
    results = {}
    for direct in (False, True):
        overrides = _demo_like_overrides(tmp_path / str(direct))
        with build_graph(overrides=overrides, isolated=True, direct=direct) as graph:
            assert (graph.dispatcher is not None) is direct
            # 1.2 s of the recording, dmp/start after 0.9 s (about when the receiver moves)
            results[direct] = _replay(graph, steps=600, start_step=450)
    (trace_a, run_a), (trace_b, run_b) = results[False], results[True]
    assert len(trace_a) > 50  # the arm was commanded
    np.testing.assert_array_equal(trace_a, trace_b)
    for name in run_a.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(run_a, name), getattr(run_b, name), err_msg=name)
    assert len(run_a.t_joints) == 600  # a joint state every step, the first step's included


def test_bag_replay_reads_the_bytes_the_bag_holds():
    from dmp_handover.nodes.bag_replay import bag_topics, raw_messages
    from dmp_handover.recordings import bundled_recordings, iter_raw_messages, read_topics

    bag = bundled_recordings()[0]
    ours = [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in raw_messages(bag)]
    reference = [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in iter_raw_messages(bag)]
    assert ours == reference
    topics, first_ns, last_ns = bag_topics(bag)
    assert topics == read_topics(bag)
    assert (first_ns, last_ns) == (reference[0][2], reference[-1][2])
