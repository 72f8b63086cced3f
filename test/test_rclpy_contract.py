"""What the direct dispatcher (dmp_handover/orchestration/dispatch.py) relies on in rclpy.

Each test states one behaviour of rclpy's public API that the dispatcher's equality with the
executor rests on; if an rclpy release changes it, the test fails with a message that says what
changed, before a deterministic demo silently differs from the executor's.
"""

from __future__ import annotations

import inspect
import time

import pytest
from rclpy.clock import ROSClock
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.time_source import TimeSource
from rclpy.timer import Timer
from std_msgs.msg import Int32

from dmp_handover.orchestration import executor_batch
from dmp_handover.orchestration.dispatch import mark_called, takes_message_only

pytestmark = pytest.mark.ros

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CHANGED = "rclpy changed under the direct dispatcher: "


@pytest.fixture
def node(ros_context):
    created = []

    def factory(name, **kwargs):
        n = Node(name, context=ros_context, **kwargs)
        created.append(n)
        return n

    yield factory
    for n in reversed(created):
        n.destroy_node()


def test_the_public_attributes_the_dispatcher_reads_exist():
    for cls, names in (
        (Node, ("publishers", "subscriptions", "timers", "services", "create_publisher",
                "create_subscription", "create_timer", "create_service", "destroy_publisher",
                "destroy_subscription", "destroy_timer", "destroy_service",
                "add_post_set_parameters_callback", "remove_post_set_parameters_callback")),
        (Subscription, ("callback", "topic_name")),
        (Publisher, ("publish", "topic_name")),
        (Timer, ("is_ready", "time_until_next_call", "timer_period_ns", "reset",
                 "is_canceled", "clock")),
    ):  # fmt: skip
        missing = [n for n in names if not hasattr(cls, n)]
        assert not missing, f"{CHANGED}{cls.__name__} has no {missing}"
    assert isinstance(Timer.timer_period_ns, property) and Timer.timer_period_ns.fset, (
        f"{CHANGED}Timer.timer_period_ns can no longer be set"
    )
    params = inspect.signature(Node.create_publisher).parameters
    assert "publisher_class" in params, f"{CHANGED}Node.create_publisher has no publisher_class"


def test_create_publisher_builds_the_given_publisher_class(node):
    class Marked(Publisher):
        pass

    n = node("contract_pub")
    pub = n.create_publisher(Int32, "contract_x", RELIABLE, publisher_class=Marked)
    assert type(pub) is Marked, f"{CHANGED}publisher_class is not what create_publisher builds"
    subscription = n.create_subscription(Int32, "contract_x", lambda m: None, RELIABLE)
    assert (subscription.msg_type, subscription.raw) == (Int32, False), (
        f"{CHANGED}Subscription.msg_type / .raw"
    )
    assert subscription.qos_profile.depth == 10, f"{CHANGED}Subscription.qos_profile"

    def tick():
        return None

    assert n.create_timer(1.0, tick).callback is tick, f"{CHANGED}Timer.callback"


def test_node_entities_are_listed_in_creation_order(node):
    n = node("contract_order")
    subs = [n.create_subscription(Int32, f"t{i}", lambda m: None, RELIABLE) for i in range(3)]
    timers = [n.create_timer(10.0, lambda: None) for _ in range(3)]
    pubs = [n.create_publisher(Int32, f"p{i}", RELIABLE) for i in range(3)]
    assert [s for s in n.subscriptions if s in subs] == subs, f"{CHANGED}Node.subscriptions order"
    assert [t for t in n.timers if t in timers] == timers, f"{CHANGED}Node.timers order"
    assert [p for p in n.publishers if p in pubs] == pubs, f"{CHANGED}Node.publishers order"


def test_message_only_callbacks_are_told_apart_as_rclpy_does(node):
    n = node("contract_callback")
    n.create_subscription(Int32, "c1", lambda msg: None, RELIABLE)  # accepted by rclpy
    n.create_subscription(Int32, "c2", lambda msg, info: None, RELIABLE)
    assert takes_message_only(lambda msg: None)
    assert not takes_message_only(lambda msg, info: None)


def test_the_time_source_reads_clock_messages_with_a_bound_method(node):
    """The dispatcher hands /clock messages uncopied to the nodes' time sources, which it
    recognises by their subscription callback being a method of a TimeSource."""
    n = node("contract_sim", parameter_overrides=[Parameter("use_sim_time", value=True)])
    clock_subs = [s for s in n.subscriptions if s.topic_name == "/clock"]
    assert len(clock_subs) == 1, f"{CHANGED}use_sim_time no longer subscribes /clock once"
    owner = getattr(clock_subs[0].callback, "__self__", None)
    assert isinstance(owner, TimeSource), f"{CHANGED}the /clock callback is not a TimeSource's"


def test_the_executor_runs_a_nodes_timers_then_its_subscriptions_in_creation_order(
    ros_context, node
):
    """Within a node; across nodes rclpy's executor follows a set's order (the dispatcher
    fixes its own, see dispatch.py)."""
    log = []
    source, n = node("contract_source"), node("contract_entities")
    pub = source.create_publisher(Int32, "contract_order_topic", RELIABLE)
    for i in range(2):
        n.create_subscription(Int32, "contract_order_topic",
                              lambda m, i=i: log.append(f"subscription {i}"), RELIABLE)
        n.create_timer(0.001, lambda i=i: log.append(f"timer {i}"))
    executor = SingleThreadedExecutor(context=ros_context)
    for each in (source, n):
        executor.add_node(each)
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.publish(Int32(data=1))
        time.sleep(0.05)  # both timers due, the message in both subscriptions
        executor_batch(lambda timeout: _spin_once(executor, timeout))
    finally:
        executor.shutdown()
    assert log[:4] == ["timer 0", "timer 1", "subscription 0", "subscription 1"], (
        f"{CHANGED}the executor's order of a node's callbacks is now {log[:4]}"
    )


def _spin_once(executor, timeout):
    from rclpy.executors import TimeoutException

    try:
        handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=timeout)
    except TimeoutException:
        return False
    handler()
    return True


def test_mark_called_moves_a_timer_on_as_the_executors_call(ros_context, node):
    """A 5 ms timer on a stepped ROS clock, late by nothing, by less than a period, by exactly
    one and by several periods: the executor's call and :func:`mark_called` leave the same time
    to the next call and fire at the same steps (once per step: the next due time is past
    now)."""
    clock = ROSClock()
    source = TimeSource()
    source.attach_clock(clock)
    source.ros_time_is_active = True
    clock.set_ros_time_override(Time(nanoseconds=1_000_000_000))
    by_executor, by_hand = node("contract_exec"), node("contract_hand")
    fired_executor, fired_hand = [], []
    by_executor.create_timer(0.005, lambda: fired_executor.append(clock.now().nanoseconds),
                             clock=clock)  # fmt: skip
    timer = by_hand.create_timer(0.005, lambda: None, clock=clock)
    executor_timer = next(iter(by_executor.timers))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(by_executor)
    now = 1_000_000_000
    try:
        for step_ns in (2_000_000, 2_000_000, 1_000_000, 5_000_000, 3_000_000, 12_500_000,
                        10_000_000, 2_500_000, 7_000_000, 20_000_000, 1):  # fmt: skip
            now += step_ns
            clock.set_ros_time_override(Time(nanoseconds=now))
            executor_batch(lambda timeout: _spin_once(executor, timeout))
            executor_batch(lambda timeout: _spin_once(executor, timeout))
            if timer.is_ready():
                mark_called(timer)
                fired_hand.append(now)
            assert timer.time_until_next_call() == executor_timer.time_until_next_call(), (
                f"{CHANGED}a timer called by the executor at {now} ns is due in "
                f"{executor_timer.time_until_next_call()} ns, mark_called's in "
                f"{timer.time_until_next_call()} ns"
            )
            assert timer.timer_period_ns == 5_000_000
    finally:
        executor.shutdown()
    assert fired_hand == fired_executor, f"{CHANGED}timer firings {fired_executor}"
    assert len(fired_hand) >= 6


def test_a_timer_on_simulated_time_becomes_ready_only_when_its_clock_is_set(node):
    """The dispatcher asks a timer on simulated time again only after a /clock message (or a
    parameter change, which rclpy reports to post-set callbacks)."""
    from rclpy.clock import ClockType

    timed = node("sim_timed", parameter_overrides=[Parameter("use_sim_time", value=True)])
    changes = []
    timed.add_post_set_parameters_callback(changes.append)
    clock = timed.get_clock()
    clock.set_ros_time_override(Time(nanoseconds=1_000_000, clock_type=ClockType.ROS_TIME))
    timer = timed.create_timer(0.001, lambda: None)
    assert timer.clock.clock_type == ClockType.ROS_TIME and timer.clock.ros_time_is_active, (
        f"{CHANGED}a sim-time node's timer is not on its active ROS clock"
    )
    assert not timer.is_ready()
    time.sleep(0.005)  # wall time passes, simulated time does not
    assert not timer.is_ready(), f"{CHANGED}a sim-time timer became ready on wall time"
    clock.set_ros_time_override(Time(nanoseconds=2_000_000, clock_type=ClockType.ROS_TIME))
    assert timer.is_ready()
    timed.set_parameters([Parameter("use_sim_time", value=False)])
    assert changes and changes[-1][0].name == "use_sim_time", (
        f"{CHANGED}post-set parameter callbacks are not called"
    )
