"""robot_recorder: raw messages into a rosbag2 MCAP bag, on the node clock, closed on demand,
on destruction and on SIGINT."""


import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from ros_helpers import executable, sigint_after_log, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dmp_handover.errors import InputError
from dmp_handover.nodes.recorder import ROBOT_TOPICS, RobotRecorder
from dmp_handover.recordings.bag import iter_raw_messages, jazzy_typestore, read_topics

pytestmark = pytest.mark.ros

JOINTS = ["lwr_a1_joint", "lwr_a2_joint", "lwr_e1_joint", "lwr_a3_joint", "lwr_a4_joint",
          "lwr_a5_joint", "lwr_a6_joint"]  # fmt: skip


def decoded(path, topic):
    store = jazzy_typestore()
    return [
        (m.timestamp_ns, store.deserialize_cdr(m.data, m.msgtype))
        for m in iter_raw_messages(path, topics=[topic])
    ]


def test_records_the_robot_topics_raw_including_empty_arrays(ros, tmp_path):
    context, executor, add = ros
    out = tmp_path / "robot"
    rec = add(RobotRecorder(output=out, context=context))
    assert set(rec.recorded_topics) == {"/" + t for t in ROBOT_TOPICS}
    source = add(Node("robot", context=context))
    joints = source.create_publisher(JointState, "joint_states", 10)
    hand = source.create_publisher(PoseStamped, "human/hand", 10)
    spin_until(executor, lambda: joints.get_subscription_count() and hand.get_subscription_count())
    spin_until(executor, lambda: rec.count_publishers("joint_states") > 0
               and rec.count_publishers("human/hand") > 0)  # fmt: skip
    empty = JointState()  # empty arrays: the case serialize_message mis-sizes
    empty.name = JOINTS
    joints.publish(empty)
    full = JointState(name=JOINTS, position=[0.1 * i for i in range(7)],
                      velocity=[0.0] * 7)  # fmt: skip
    joints.publish(full)
    for k in range(5):
        pose = PoseStamped()
        pose.header.frame_id = "lwr_base"
        pose.pose.position.x = float(k)
        hand.publish(pose)
    spin_until(
        executor, lambda: rec.counts["/joint_states"] == 2 and rec.counts["/human/hand"] == 5
    )
    assert rec.close() == out
    rec.close()  # idempotent
    assert read_topics(out) == {"/" + t: m for t, m in ROBOT_TOPICS.items()}
    js = decoded(out, "/joint_states")
    assert list(js[0][1].name) == JOINTS and len(js[0][1].position) == 0
    assert list(js[1][1].position) == pytest.approx([0.1 * i for i in range(7)])
    hands = decoded(out, "/human/hand")
    assert [m.pose.position.x for _, m in hands] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert all(m.header.frame_id == "lwr_base" for _, m in hands)
    times = [t for t, _ in js + hands]
    assert all(t > 0 for t in times)


def test_log_time_is_the_node_clock_simulated_under_use_sim_time(ros, tmp_path):
    context, executor, add = ros
    sim_time = [Parameter("use_sim_time", value=True)]
    rec = add(RobotRecorder(output=tmp_path / "sim", topics=["human/hand"], context=context,
                            parameter_overrides=sim_time))  # fmt: skip
    source = add(Node("robot", context=context))
    clock = source.create_publisher(Clock, "/clock", 10)
    hand = source.create_publisher(PoseStamped, "human/hand", 10)
    spin_until(executor, lambda: hand.get_subscription_count() > 0
               and clock.get_subscription_count() > 0)  # fmt: skip
    sim_ns = 1_234_567_890_123
    clock.publish(Clock(clock=rclpy.time.Time(nanoseconds=sim_ns).to_msg()))
    spin_until(executor, lambda: rec.get_clock().now().nanoseconds == sim_ns)
    spin_until(executor, lambda: rec.count_publishers("human/hand") > 0)
    hand.publish(PoseStamped())
    spin_until(executor, lambda: rec.counts["/human/hand"] == 1)
    # a looping replay: the clock jumps back; recording goes on, the jump is counted
    clock.publish(Clock(clock=rclpy.time.Time(nanoseconds=sim_ns // 2).to_msg()))
    spin_until(executor, lambda: rec.get_clock().now().nanoseconds == sim_ns // 2)
    hand.publish(PoseStamped())
    spin_until(executor, lambda: rec.counts["/human/hand"] == 2)
    assert rec.clock_jumps == 1 and rec.dropped == 0
    rec.close()
    assert [t for t, _ in decoded(tmp_path / "sim", "/human/hand")] == [sim_ns // 2, sim_ns]


def test_unknown_types_are_discovered_and_qos_follows_best_effort_publishers(ros, tmp_path):
    context, executor, add = ros
    source = add(Node("robot", context=context, namespace="cell"))
    status = source.create_publisher(String, "status", qos_profile_sensor_data)  # best effort
    rec = add(RobotRecorder(output=tmp_path / "disc", topics=["status"], namespace="cell",
                            context=context))  # fmt: skip
    spin_until(executor, lambda: "/cell/status" in rec.recorded_topics)
    assert rec.recorded_topics == {"/cell/status": "std_msgs/msg/String"}
    spin_until(executor, lambda: status.get_subscription_count() > 0)
    spin_until(executor, lambda: rec.count_publishers("status") > 0)
    status.publish(String(data="ready"))
    spin_until(executor, lambda: rec.counts["/cell/status"] == 1)
    rec.destroy_node()  # destroying the node closes the bag
    assert [m.data for _, m in decoded(tmp_path / "disc", "/cell/status")] == ["ready"]


def test_refuses_an_existing_output_and_mismatched_types(ros, tmp_path):
    context, _, _ = ros
    (tmp_path / "exists").mkdir()
    with pytest.raises(InputError, match="exists"):
        RobotRecorder(output=tmp_path / "exists", context=context)
    with pytest.raises(InputError, match="types"):
        RobotRecorder(output=tmp_path / "t", topics=["a"], types=["std_msgs/msg/String"] * 2,
                      context=context)  # fmt: skip


def test_sigint_finalises_the_bag(tmp_path):
    out = tmp_path / "sigint"
    # the ready log comes from the constructor, and sigint_after_log waits a second after it:
    # SIGINT while constructing cannot close a bag the caller never received
    status, output = sigint_after_log(
        [*executable("robot_recorder", "dmp_handover.nodes.recorder"),
         "--ros-args", "-p", f"output:={out}"],
        "recording",
    )  # fmt: skip
    assert status == 0
    assert "Traceback" not in output
    assert (out / "metadata.yaml").exists()
    assert read_topics(out) == {"/" + t: m for t, m in ROBOT_TOPICS.items()}
