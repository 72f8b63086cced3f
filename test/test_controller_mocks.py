"""The ros2_control controller mocks: joint_trajectory_controller and forward_command_controller.

The logic (``dmp_handover.kinematics.controller_mocks``) is driven message by message with exact
times: interpolation by time_from_start is checked against its arithmetic, refusals against the
real controller's rules. The nodes are then driven over ROS on a simulated /clock the test
steps: a trajectory or a command moves the simulated arm there, a refused one does not move it.
After the command ends, the simulated joints (second order, 10 Hz, critically damped) are within
(1 + w t) exp(-w t) of the remaining error t seconds later: below 1e-9 of it after 0.5 s.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from dmp_handover.errors import InputError
from dmp_handover.kinematics import JOINT_NAMES, READY_POSTURE
from dmp_handover.kinematics.controller_mocks import (
    ForwardCommandMock,
    JointTrajectoryMock,
    TrajectoryPoint,
)

LBR = tuple(f"lbr_A{i}" for i in range(1, 8))
MS = 1_000_000
Q0 = np.array(READY_POSTURE)
V0 = np.zeros(7)


def _point(q, t_s, v=()) -> TrajectoryPoint:
    return TrajectoryPoint(list(q), list(v), (), t_s)


# -------------------------------------------------------------------------------- the logic
def test_a_zero_stamp_starts_now_and_interpolates_linearly_to_the_first_point():
    jtc = JointTrajectoryMock(LBR)
    target = Q0 + 0.2
    jtc.receive(LBR, [_point(target, 1.0)], stamp_ns=0, now_ns=5_000 * MS)
    q, v = jtc.update(5_000 * MS, Q0, V0)  # the first update after receipt: t = 0
    np.testing.assert_allclose(q, Q0, atol=1e-15)
    q, v = jtc.update(5_500 * MS, Q0, V0)  # half way in time: half way in position
    np.testing.assert_allclose(q, Q0 + 0.1, atol=1e-12)
    np.testing.assert_allclose(v, np.full(7, 0.2), atol=1e-12)  # 0.2 rad in 1 s
    q, v = jtc.update(7_000 * MS, Q0, V0)  # after the last point: held, at rest
    np.testing.assert_allclose(q, target, atol=1e-15)
    np.testing.assert_array_equal(v, 0.0)


def test_a_future_stamp_arrives_at_stamp_plus_time_from_start():
    jtc = JointTrajectoryMock(LBR)
    jtc.receive(LBR, [_point(Q0 + 0.3, 0.5)], stamp_ns=2_000 * MS, now_ns=1_000 * MS)
    jtc.update(1_000 * MS, Q0, V0)
    q, _ = jtc.update(2_500 * MS, Q0, V0)
    np.testing.assert_allclose(q, Q0 + 0.3, atol=1e-12)
    q, _ = jtc.update(1_750 * MS, Q0, V0)  # from now (1 s) to 2.5 s: half way at 1.75 s
    np.testing.assert_allclose(q, Q0 + 0.15, atol=1e-12)


def test_each_message_replaces_the_trajectory_from_the_state_at_that_update():
    jtc = JointTrajectoryMock(LBR)
    jtc.receive(LBR, [_point(Q0 + 1.0, 1.0)], 0, 0)
    jtc.update(1 * MS, Q0, V0)
    measured = Q0 + 0.05
    jtc.receive(LBR, [_point(Q0 - 0.2, 0.5)], 0, 100 * MS)  # not applied before the next update
    q, _ = jtc.update(100 * MS, measured, V0)
    np.testing.assert_allclose(q, measured, atol=1e-15)  # the new one starts at the measured state
    q, _ = jtc.update(600 * MS, measured, V0)
    np.testing.assert_allclose(q, Q0 - 0.2, atol=1e-15)  # and the old target is gone
    assert jtc.accepted == 2 and jtc.rejected == 0


def test_open_loop_control_starts_from_the_last_command():
    jtc = JointTrajectoryMock(LBR, open_loop_control=True)
    jtc.receive(LBR, [_point(Q0 + 0.4, 1.0)], 0, 0)
    jtc.update(0, Q0, V0)
    commanded, _ = jtc.update(500 * MS, Q0, V0)  # Q0 + 0.2
    jtc.receive(LBR, [_point(Q0, 1.0)], 0, 500 * MS)
    q, _ = jtc.update(500 * MS, Q0 + 0.05, V0)  # the measured state lags: ignored
    np.testing.assert_allclose(q, commanded, atol=1e-12)


def test_points_in_the_past_are_skipped():
    jtc = JointTrajectoryMock(LBR)
    points = [_point(Q0 + 0.1, 0.1), _point(Q0 + 0.2, 0.2), _point(Q0 + 0.3, 1.0)]
    jtc.receive(LBR, points, stamp_ns=1_000 * MS, now_ns=1_600 * MS)  # started 0.6 s ago
    q, _ = jtc.update(1_600 * MS, Q0, V0)  # where the trajectory is now, between 0.2 and 1.0 s
    np.testing.assert_allclose(q, Q0 + 0.2 + 0.1 * (0.6 - 0.2) / 0.8, atol=1e-12)


def test_velocities_give_the_cubic_spline_through_each_point_with_its_velocity():
    jtc = JointTrajectoryMock(LBR, allow_nonzero_velocity_at_trajectory_end=True)
    points = [_point(Q0, 0.0, V0), _point(Q0 + 0.1, 0.5, np.full(7, 0.3)),
              _point(Q0 + 0.3, 1.0, np.full(7, 0.5))]  # fmt: skip
    jtc.receive(LBR, points, 0, 0)
    jtc.update(0, Q0, V0)
    q, v = jtc.update(500 * MS, Q0, V0)
    np.testing.assert_allclose(q, Q0 + 0.1, atol=1e-12)
    np.testing.assert_allclose(v, 0.3, atol=1e-12)
    # Hermite at s = 1/2 of [0, 0.5]: (q0 + q1) / 2 + T (v0 - v1) / 8
    q, _ = jtc.update(250 * MS, Q0, V0)
    np.testing.assert_allclose(q, Q0 + 0.05 + 0.5 * (0.0 - 0.3) / 8, atol=1e-12)


@pytest.mark.parametrize(
    ("options", "names", "points", "stamp_ns", "reason"),
    [
        ({}, LBR, [_point(Q0, 0.1, np.full(7, 0.01))], 0, "Velocity of last trajectory point"),
        ({}, LBR[:6], [_point(Q0[:6], 0.1)], 0, "don't match the controller joints"),
        ({"allow_partial_joints_goal": True}, ("lbr_A1", "lbr_X9"), [_point([0.0, 0.0], 0.1)], 0,
         "Incoming joint lbr_X9"),
        ({}, JOINT_NAMES, [_point(Q0, 0.1)], 0, "Incoming joint lwr_a1_joint"),
        ({}, LBR, [], 0, "Empty trajectory"),
        ({}, LBR, [_point(Q0, 0.5), _point(Q0, 0.5)], 0, "not strictly increasing"),
        ({}, LBR, [_point(Q0[:5], 0.5)], 0, "Mismatch between joint_names size (7) and positions"),
        ({}, LBR, [_point(Q0, 0.5)], 1_000 * MS, "ends in the past"),
        ({}, LBR, [_point([np.nan, *Q0[1:]], 0.5)], 0, "must be finite"),
    ],
)  # fmt: skip
def test_the_controller_refuses_what_the_real_one_refuses(options, names, points, stamp_ns,
                                                          reason):  # fmt: skip
    jtc = JointTrajectoryMock(LBR, **options)
    with pytest.raises(InputError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        jtc.receive(names, points, stamp_ns, now_ns=2_000 * MS)
    assert jtc.rejected == 1 and not jtc.active
    q, _ = jtc.update(2_000 * MS, Q0, V0)  # nothing accepted: it holds
    np.testing.assert_array_equal(q, Q0)


def test_a_moving_last_point_is_accepted_when_allowed_and_a_partial_goal_holds_the_rest():
    jtc = JointTrajectoryMock(LBR, allow_nonzero_velocity_at_trajectory_end=True,
                              allow_partial_joints_goal=True)  # fmt: skip
    jtc.receive(("lbr_A3", "lbr_A1"), [_point([0.5, -0.5], 1.0, [0.1, 0.1])], 0, 0)
    jtc.update(0, Q0, V0)
    q, _ = jtc.update(1_000 * MS, Q0, V0)
    expected = Q0.copy()
    expected[2], expected[0] = 0.5, -0.5
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_forward_command_takes_positions_in_joint_order_and_refuses_other_lengths():
    fcc = ForwardCommandMock(LBR)
    np.testing.assert_array_equal(fcc.receive(list(Q0 + 0.1)), Q0 + 0.1)
    with pytest.raises(InputError, match=r"command size \(6\) does not match number of interfaces"):
        fcc.receive(list(Q0[:6]))
    with pytest.raises(InputError, match="finite"):
        fcc.receive([np.inf, *Q0[1:]])
    np.testing.assert_array_equal(fcc.command, Q0 + 0.1)  # the last valid command is held
    assert (fcc.accepted, fcc.rejected) == (1, 2)


# -------------------------------------------------------------------------------- the nodes
rclpy = pytest.importorskip("rclpy")


class Rig:
    """A mock node on a simulated /clock stepped by a probe, which also sends the commands."""

    def __init__(self, node_class, node_name: str, msg_type, topic: str, **parameters) -> None:
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        self.context = Context()
        rclpy.init(context=self.context)
        overrides = [Parameter("use_sim_time", value=True), Parameter("joints", value=list(LBR))]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        self.node = node_class(node_name=node_name, context=self.context,
                               parameter_overrides=overrides)  # fmt: skip
        self.probe = rclpy.create_node("mock_probe", context=self.context)
        self.states: list = []
        self.probe.create_subscription(JointState, "joint_states", self.states.append, 100)
        self.clock = self.probe.create_publisher(Clock, "/clock", 10)
        self.commands = self.probe.create_publisher(msg_type, topic, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self._clock_msg = Clock
        self.now_ns = 0
        self._spin_until(lambda: self.commands.get_subscription_count() > 0, "discovery")
        self.step(10_000 * MS)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()
        rclpy.shutdown(context=self.context)

    def _spin_until(self, condition, what: str, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def step(self, t_ns: int):
        from builtin_interfaces.msg import Time

        self.now_ns = t_ns
        self.clock.publish(self._clock_msg(clock=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)))

        def arrived() -> bool:
            return any(s.header.stamp.sec * 10**9 + s.header.stamp.nanosec == t_ns
                       for s in self.states[-3:])  # fmt: skip

        self._spin_until(arrived, f"the state at {t_ns} ns")
        return self.states[-1]

    def advance(self, seconds: float, step_s: float = 0.01):
        end = self.now_ns + round(seconds * 1e9)
        while self.now_ns < end:
            state = self.step(min(end, self.now_ns + round(step_s * 1e9)))
        return state

    def send(self, msg, counter) -> None:
        before = counter()
        self.commands.publish(msg)
        self._spin_until(lambda: counter() > before, "the command to be taken or refused")


@pytest.fixture
def rigs():
    made = []

    def make(*args, **kwargs):
        rig = Rig(*args, **kwargs)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.close()


@pytest.mark.ros
def test_the_trajectory_controller_mock_follows_a_trajectory_and_ignores_a_refused_one(rigs):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from dmp_handover.nodes.joint_trajectory_controller_mock import JointTrajectoryControllerMock

    rig = rigs(JointTrajectoryControllerMock, "arm_controller", JointTrajectory,
               "/arm_controller/joint_trajectory")  # fmt: skip
    assert rig.node.subscription.topic_name == "/arm_controller/joint_trajectory"
    assert rig.states[-1].name == list(LBR)
    counter = lambda: rig.node.controller.accepted + rig.node.controller.rejected  # noqa: E731
    target = Q0 + np.array([0.3, -0.2, 0.1, 0.2, -0.1, 0.1, 0.2])
    msg = JointTrajectory(joint_names=list(reversed(LBR)))  # any order of the names
    msg.points = [JointTrajectoryPoint(positions=list(reversed(target.tolist())),
                                       time_from_start=Duration(sec=1))]  # fmt: skip
    rig.send(msg, counter)
    state = rig.advance(1.5)
    np.testing.assert_allclose(state.position, target, atol=1e-6)

    moving = JointTrajectory(joint_names=list(LBR))  # a last point that moves: refused
    moving.points = [JointTrajectoryPoint(positions=list(Q0), velocities=[0.1] * 7,
                                          time_from_start=Duration(sec=1))]  # fmt: skip
    rig.send(moving, counter)
    assert rig.node.controller.rejected == 1
    state = rig.advance(1.0)
    np.testing.assert_allclose(state.position, target, atol=1e-6)  # still where it was


@pytest.mark.ros
def test_the_forward_command_controller_mock_goes_to_each_command(rigs):
    from std_msgs.msg import Float64MultiArray

    from dmp_handover.nodes.forward_command_controller_mock import ForwardCommandControllerMock

    rig = rigs(ForwardCommandControllerMock, "forward_position_controller", Float64MultiArray,
               "/forward_position_controller/commands")  # fmt: skip
    counter = lambda: rig.node.controller.accepted + rig.node.controller.rejected  # noqa: E731
    target = Q0 + 0.05
    rig.send(Float64MultiArray(data=target.tolist()), counter)
    state = rig.advance(1.0)
    np.testing.assert_allclose(state.position, target, atol=1e-6)
    rig.send(Float64MultiArray(data=[0.0] * 6), counter)  # wrong length: refused, held
    state = rig.advance(0.5)
    assert rig.node.controller.rejected == 1
    np.testing.assert_allclose(state.position, target, atol=1e-6)
