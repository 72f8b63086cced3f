"""dmp_node alone, fed by a test publisher, on simulated time stepped by the test.

The rig publishes ``/clock`` in steps of one control period (2 ms), the partner's hand on
``human/hand`` and ``joint_states`` (a perfect driver: the measured joints are the last
setpoint), then runs the executor until no callback is ready, so every control cycle runs
exactly once per step and nothing depends on the machine's speed. The behaviour itself (states,
input policy, timing) is tested on a float clock in ``test_controller.py``; these tests check
that the node publishes what the controller computes, its parameters and services.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from dmp_handover.control import REACHED_DISTANCE_M, ControllerConfig, HandoverController
from dmp_handover.dmp import DMP
from dmp_handover.kinematics import LwrKinematics
from dmp_handover.nodes.dmp_node import STATE_QOS, DmpNode, State
from dmp_handover.nodes.forward_command_controller_mock import ForwardCommandControllerMock
from dmp_handover.nodes.joint_trajectory_controller_mock import JointTrajectoryControllerMock
from dmp_handover.nodes.lwr_driver import LwrDriver
from dmp_handover.safety import SafetyLimits

pytestmark = pytest.mark.ros

PERIOD_NS = 2_000_000  # 500 Hz, the default rate
PERIOD_S = PERIOD_NS * 1e-9
T0_NS = 100 * 1_000_000_000  # simulated time at the start of each test
START_HAND = np.array([0.65, 0.05, -0.3])  # a handover target in lwr_base, in the workspace


@pytest.fixture(scope="module")
def kinematics() -> LwrKinematics:
    return LwrKinematics()


@pytest.fixture(scope="module")
def dmp_file(tmp_path_factory, reach_dmp) -> str:
    """The 1 s minimum-jerk reach DMP of conftest (``reach_dmp``, kv = D) as a file."""
    path = tmp_path_factory.mktemp("dmp") / "dmp.yaml"
    reach_dmp.save(path)
    return str(path)


class Rig:
    """dmp_node plus a test publisher and a perfect driver, on stepped simulated time."""

    def __init__(self, dmp_file: str, kinematics: LwrKinematics, arm=None, **parameters) -> None:
        """``arm(context)``: a node that follows the commands and publishes joint_states
        (None: the rig's perfect driver, the setpoint's positions as the measured state)."""
        self.context = Context()
        rclpy.init(context=self.context)
        overrides = [Parameter("use_sim_time", value=True), Parameter("dmp_file", value=dmp_file)]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        self.node = DmpNode(context=self.context, parameter_overrides=overrides)
        self.arm = None if arm is None else arm(self.context)
        self.k = kinematics
        self.peer = Node("dmp_node_test_peer", context=self.context)
        self.states: list[tuple[str, dict]] = []
        self.peer.create_subscription(DiagnosticArray, "dmp/state", self._on_state, STATE_QOS)
        self.clock_pub = self.peer.create_publisher(Clock, "/clock", 10)
        self.hand_pub = self.peer.create_publisher(PoseStamped, "human/hand", 10)
        self.joint_pub = self.peer.create_publisher(JointState, "joint_states", 10)
        self.setpoints: list[tuple[int, np.ndarray]] = []
        self.cartesian: list[np.ndarray] = []
        self.peer.create_subscription(
            JointTrajectory, "lwr/joint_trajectory", self._on_setpoint, 100
        )
        self.peer.create_subscription(
            PoseStamped, "dmp/cartesian_setpoint", self._on_cartesian, 100
        )
        self.start_client = self.peer.create_client(Trigger, "dmp/start")
        self.reset_client = self.peer.create_client(Trigger, "dmp/reset")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        if self.arm is not None:
            self.executor.add_node(self.arm)
        self.now_ns = T0_NS
        self.q = kinematics.ready_posture()
        self.publish_joints = self.arm is None
        self._wait_for_connections()
        self.step()  # the first control cycle only starts the node's time base

    def _on_setpoint(self, msg: JointTrajectory) -> None:
        assert list(msg.joint_names) == list(self.k.joint_names)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.setpoints.append((stamp, np.array(msg.points[0].positions)))
        self.q = self.setpoints[-1][1]

    def _on_state(self, msg: DiagnosticArray) -> None:
        (status,) = msg.status
        assert status.name == "dmp_node: state"
        self.states.append((status.message, {v.key: v.value for v in status.values}))

    def _on_cartesian(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self.cartesian.append(np.array([p.x, p.y, p.z]))

    def _wait_for_connections(self) -> None:
        pubs = [self.clock_pub, self.hand_pub, self.joint_pub]
        for _ in range(500):
            # the node published its first state (idle) before the peer subscribed: latched
            if all(p.get_subscription_count() > 0 for p in pubs) and self.states and \
                    self.start_client.service_is_ready() and self.reset_client.service_is_ready():
                return
            self.executor.spin_once(timeout_sec=0.01)
        raise RuntimeError("test publishers never matched dmp_node")

    def idle(self) -> None:
        """Run callbacks until a batch finds none ready (rclpy ends every batch of a
        zero-timeout wait with TimeoutException, even one that did work)."""
        while True:
            ran = 0
            while True:
                try:
                    handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
                except TimeoutException:
                    break
                handler()
                handler.result()
                ran += 1
            if ran == 0:
                return

    def _stamp(self, msg_header) -> None:
        msg_header.stamp.sec, msg_header.stamp.nanosec = divmod(self.now_ns, 1_000_000_000)

    def send_hand(self, position, frame: str = "lwr_base") -> None:
        msg = PoseStamped()
        msg.header.frame_id = frame
        self._stamp(msg.header)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        msg.pose.orientation.w = 1.0
        self.hand_pub.publish(msg)

    def step(self, hand=None, n: int = 1) -> None:
        """Inputs first (hand, joints), then advance the clock by one period: one cycle each."""
        for _ in range(n):
            if hand is not None:
                self.send_hand(hand(self.now_ns) if callable(hand) else hand)
            if self.publish_joints:
                js = JointState(name=list(self.k.joint_names), position=[float(v) for v in self.q])
                self._stamp(js.header)
                self.joint_pub.publish(js)
            self.idle()
            self.now_ns += PERIOD_NS
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
            self.clock_pub.publish(clock)
            self.idle()

    def call(self, client) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        for _ in range(1000):
            if future.done():
                return future.result()
            self.executor.spin_once(timeout_sec=0.01)
        raise RuntimeError("service did not answer")

    def close(self) -> None:
        if not self.context.ok():
            return
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        if self.arm is not None:
            self.arm.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def make_rig(dmp_file, kinematics):
    rigs = []

    def make(arm=None, **parameters) -> Rig:
        rig = Rig(dmp_file, kinematics, arm, **parameters)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


def _assert_within_limits(rig: Rig, setpoints: list[np.ndarray]) -> None:
    """Positions inside the joint range, finite differences under the velocity limit.

    The envelope samples one trajectory whose velocity never exceeds the limit, so a finite
    difference over one period is at most v_max * dt; 1e-9 rad absorbs rounding.
    """
    q = np.array(setpoints)
    assert np.all(np.isfinite(q))
    assert np.all(q >= rig.k.lower - 1e-12) and np.all(q <= rig.k.upper + 1e-12)
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= rig.k.velocity_limit * PERIOD_S + 1e-9)


def test_gain_parameters_default_to_the_dmp_file(make_rig, dmp_file):
    rig = make_rig()
    stored = DMP.load(dmp_file)
    assert rig.node.get_parameter("formulation").value == "decoupled"
    assert rig.node.get_parameter("K").value == pytest.approx(stored.K)
    assert rig.node.get_parameter("D").value == 0.0  # critical damping, as stored
    assert rig.node.get_parameter("kv").value == pytest.approx(stored.kv)
    assert rig.node.get_parameter("mu").value == pytest.approx(0.7)
    assert rig.node.dmp.K == pytest.approx(stored.K)


def test_the_node_publishes_what_the_controller_computes(make_rig, kinematics, dmp_file):
    """The node turns messages into the controller's observations and its setpoints into
    messages: a HandoverController fed the same hand and joint states at the same times gives
    the same Cartesian and joint setpoints, stamped with the tick's time."""
    rig = make_rig(auto_start=False)

    def hand(now_ns: int) -> np.ndarray:  # the partner's hand drifting at 0.1 m/s toward -x
        return START_HAND + np.array([-0.1, 0.02, 0.0]) * (now_ns - T0_NS) * 1e-9

    controller = HandoverController(
        DMP.load(dmp_file), kinematics, ControllerConfig(auto_start=False),
        SafetyLimits.from_kinematics(kinematics),
    )  # fmt: skip
    names = list(kinematics.joint_names)
    q = rig.q.copy()
    for k in range(5):  # what the rig sent before the start (joints at rest, moving hand)
        now_ns = T0_NS + (k + 1) * PERIOD_NS
        controller.observe_hand(hand(now_ns), now_ns * 1e-9, now_ns * 1e-9)
        controller.observe_joints(names, q, now_ns * 1e-9, now_ns * 1e-9)
    rig.step(hand, n=5)
    assert rig.call(rig.start_client).success
    assert rig.node.state is State.RUNNING
    assert controller.start(rig.now_ns * 1e-9)[0]
    n_cycles = 400
    rig.setpoints.clear()
    rig.cartesian.clear()
    rig.step(hand, n=n_cycles)
    assert len(rig.setpoints) == n_cycles
    now_ns = T0_NS + 6 * PERIOD_NS
    for k in range(n_cycles):
        # the inputs of step k (at now_ns), then the tick one period later
        controller.observe_hand(hand(now_ns), now_ns * 1e-9, now_ns * 1e-9)
        controller.observe_joints(names, q, now_ns * 1e-9, now_ns * 1e-9)
        now_ns += PERIOD_NS
        setpoint = controller.tick(now_ns * 1e-9)
        q = setpoint.positions
        assert rig.setpoints[k][0] == now_ns  # stamped with the time it is meant for
        # Same operations on the same numbers: equal up to rounding.
        np.testing.assert_allclose(rig.cartesian[k], setpoint.position, atol=1e-9)
        np.testing.assert_allclose(rig.setpoints[k][1], setpoint.positions, atol=1e-9)
    # and the arm got somewhere: the tool moved toward the hand by more than 10 cm
    x0 = controller.motion_start
    assert np.linalg.norm(kinematics.forward(rig.q)[:3, 3] - x0) > 0.1


def test_exchange_offset_parameter_moves_the_goal(make_rig):
    rig = make_rig(auto_start=False)
    assert list(rig.node.get_parameter("exchange_offset").value) == []  # the DMP file's: none
    np.testing.assert_allclose(rig.node.controller.exchange_offset, 0.0)
    assert rig.node.set_parameters([Parameter("exchange_offset", value=[0.0, 0.05, 0.0])])[
        0].successful
    refused = rig.node.set_parameters([Parameter("exchange_offset", value=[0.0, 0.05])])[0]
    assert not refused.successful and "exchange_offset" in refused.reason
    rig.step(START_HAND, n=3)
    np.testing.assert_allclose(rig.node.controller.goal, START_HAND + np.array([0.0, 0.05, 0.0]))


def test_start_is_refused_without_a_goal_or_joint_states(make_rig):
    rig = make_rig(auto_start=False)
    rig.step(n=3)
    response = rig.call(rig.start_client)
    assert not response.success and "human/hand" in response.message
    assert rig.node.state is State.IDLE

    rig.publish_joints = False
    rig.step(START_HAND, n=200)  # 0.4 s without joint_states: stale (timeout 0.2 s)
    response = rig.call(rig.start_client)
    assert not response.success and "joint_states" in response.message
    assert rig.node.state is State.IDLE


def test_start_time_parameter_starts_the_motion_at_that_node_clock_time(make_rig):
    """``start_time_s`` (the node clock's seconds, simulated time here): the motion starts at
    the first control cycle at or after it, with no service call; set at run time, it arms
    again."""
    start_ns = T0_NS + 20 * PERIOD_NS + PERIOD_NS // 2  # between two cycles
    rig = make_rig(auto_start=False, start_time_s=start_ns * 1e-9)
    rig.step(START_HAND, n=10)  # the node clock at T0_NS + 11 periods
    assert rig.node.state is State.IDLE and rig.setpoints == []
    rig.step(START_HAND, n=12)
    assert rig.node.state is State.RUNNING
    first_stamp = rig.setpoints[0][0]
    # started at the first cycle after start_ns, its first setpoint one cycle later
    assert start_ns < first_stamp <= start_ns + 2 * PERIOD_NS
    assert rig.call(rig.reset_client).success
    rig.step(START_HAND, n=5)
    assert rig.node.state is State.IDLE  # once: the reset did not re-arm it
    later = rig.now_ns + 4 * PERIOD_NS
    assert rig.node.set_parameters([Parameter("start_time_s", value=later * 1e-9)])[0].successful
    rig.step(START_HAND, n=6)
    assert rig.node.state is State.RUNNING


def test_reset_returns_to_idle_and_stops_the_setpoints(make_rig):
    rig = make_rig(auto_start=False)
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rig.step(START_HAND, n=50)
    assert rig.node.state is State.RUNNING and len(rig.setpoints) == 50
    assert not rig.call(rig.start_client).success  # already running
    assert rig.call(rig.reset_client).success
    assert rig.node.state is State.IDLE
    count = len(rig.setpoints)
    rig.step(START_HAND, n=50)
    assert len(rig.setpoints) == count  # IDLE publishes nothing
    assert rig.call(rig.start_client).success  # a new motion from where the arm is


def test_silent_goal_decelerates_and_holds_within_limits(make_rig):
    rig = make_rig(auto_start=False, goal_timeout_s=0.1)
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rig.step(START_HAND, n=150)  # 0.3 s into the motion: the arm is moving
    assert rig.node.state is State.RUNNING
    moving = np.abs(rig.setpoints[-1][1] - rig.setpoints[-2][1]).max()
    assert moving > 1e-5
    rig.step(n=60)  # hand silent for 0.12 s > 0.1 s
    assert rig.node.state is State.HOLDING
    rig.step(n=500)  # the brake takes at most |dq| / a_max ~ 0.25 s
    last = [q for _, q in rig.setpoints[-50:]]
    np.testing.assert_array_equal(last[0], last[-1])  # at rest, holding
    _assert_within_limits(rig, [q for _, q in rig.setpoints])


def test_stale_joint_states_stop_the_motion(make_rig):
    rig = make_rig(auto_start=False)
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rig.step(START_HAND, n=100)
    rig.publish_joints = False
    rig.step(START_HAND, n=150)  # 0.3 s > joint_state_timeout_s 0.2 s
    assert rig.node.state is State.HOLDING


def test_no_setpoint_leaves_the_limits_whatever_the_goal(make_rig):
    """Goals that jump across (and beyond) the workspace, non-finite ones, foreign frames."""
    rig = make_rig(auto_start=False)
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rng = np.random.default_rng(7)
    for _ in range(40):
        jump = rng.uniform([-1.5, -1.5, -2.0], [2.0, 1.5, 1.0])
        rig.step(jump, n=15)
        rig.send_hand([np.nan, 0.0, 0.0])
        rig.send_hand([5.0, 5.0, 5.0], frame="depth_camera_link")
    assert rig.node.state is State.RUNNING
    assert len(rig.setpoints) > 500
    _assert_within_limits(rig, [q for _, q in rig.setpoints])


def test_dmp_gains_change_between_motions_only(make_rig):
    rig = make_rig(auto_start=False)
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rig.step(START_HAND, n=10)
    result = rig.node.set_parameters([Parameter("K", value=300.0)])[0]
    assert not result.successful and "running" in result.reason
    assert rig.node.dmp.K == pytest.approx(150.0)

    assert rig.call(rig.reset_client).success
    assert rig.node.set_parameters([Parameter("K", value=300.0)])[0].successful
    assert rig.node.dmp.K == pytest.approx(300.0)
    assert rig.node.dmp.D == pytest.approx(2.0 * np.sqrt(300.0))  # D = 0: critical damping
    assert rig.node.set_parameters([Parameter("mu", value=0.5)])[0].successful
    assert np.allclose(rig.node.dmp.mu, 0.5)

    refused = rig.node.set_parameters([Parameter("formulation", value="spline")])[0]
    assert not refused.successful and "formulation" in refused.reason
    out_of_range = rig.node.set_parameters([Parameter("K", value=-1.0)])[0]
    assert not out_of_range.successful
    missing = rig.node.set_parameters([Parameter("dmp_file", value="/nonexistent/dmp.yaml")])[0]
    assert not missing.successful
    assert rig.node.dmp.K == pytest.approx(300.0)  # nothing refused was applied
    assert rig.call(rig.start_client).success  # and the new DMP runs


def _step_until_reached(rig: Rig, max_steps: int = 2000) -> None:
    for _ in range(max_steps):
        if rig.node.state is State.REACHED:
            return
        rig.step(START_HAND)
    controller = rig.node.controller
    raise AssertionError(f"not reached: {controller.state.value} ({controller.state_reason})")


def test_state_topic_reports_each_change_latched_and_reached_accepts_gains(make_rig):
    """dmp/state: idle at start, running on dmp/start, reached once the DMP has reached the
    hand, idle on reset; a subscriber that joins late gets the last one (transient local); once
    reached, a gain change is accepted (between motions)."""
    rig = make_rig(auto_start=False)
    rig.step(START_HAND, n=3)
    assert [m for m, _ in rig.states] == ["idle"]
    assert rig.call(rig.start_client).success
    rig.step(START_HAND)
    assert rig.states[-1] == ("running", {"reason": "dmp/start",
                                          "goal": rig.states[-1][1]["goal"]})
    _step_until_reached(rig)
    rig.step(START_HAND)
    state, values = rig.states[-1]
    assert state == "reached" and "reached the goal" in values["reason"]
    assert [m for m, _ in rig.states] == ["idle", "running", "reached"]  # once per change

    late: list[str] = []
    rig.peer.create_subscription(DiagnosticArray, "dmp/state",
                                 lambda msg: late.append(msg.status[0].message), STATE_QOS)
    # the late subscriber gets the latched state once DDS has matched it (wall-clock discovery,
    # so step until it arrives, a bounded number of times; the state itself does not change)
    deadline = time.monotonic() + 10.0
    while not late and time.monotonic() < deadline:
        rig.step(START_HAND)
    assert late[:1] == ["reached"]  # the last state, though published before it joined
    assert set(late) == {"reached"}

    result = rig.node.set_parameters([Parameter("K", value=300.0)])[0]
    assert result.successful, result.reason
    assert rig.node.dmp.K == pytest.approx(300.0)
    assert rig.call(rig.reset_client).success
    rig.step(START_HAND)
    assert rig.states[-1][0] == "idle" and late[-1] == "idle"


def test_diagnostics_report_rate_inputs_envelope_and_state(make_rig):
    rig = make_rig(auto_start=False, hardware_id="lwr_test_arm")
    rig.node.diagnostics.timer.cancel()  # windows end where the test collects, not on wall time
    rig.step(START_HAND, n=3)
    assert rig.call(rig.start_client).success
    rig.node.diagnostics.collect()  # ends the report window before the motion
    rig.step(START_HAND, n=100)
    statuses = {s.name: s for s in rig.node.diagnostics.collect().status}
    assert set(statuses) == {"dmp_node: control loop", "dmp_node: inputs",
                             "dmp_node: safety envelope", "dmp_node: state"}
    assert all(s.hardware_id == "lwr_test_arm" for s in statuses.values())
    values = {k: {v.key: v.value for v in s.values} for k, s in statuses.items()}
    loop = values["dmp_node: control loop"]
    # 100 ticks one period apart on the simulated clock: every cycle ran, none late
    assert float(loop["rate_held"]) == pytest.approx(1.0, abs=1e-9)
    assert loop["late_cycles_window"] == "0"
    assert statuses["dmp_node: inputs"].level == bytes([0])
    # the rig publishes both inputs every step, one period before the tick
    assert float(values["dmp_node: inputs"]["hand_age_s"]) == pytest.approx(PERIOD_S)
    assert statuses["dmp_node: state"].message == "running"

    rig.publish_joints = False
    rig.step(START_HAND, n=200)  # 0.4 s without joint_states (timeout 0.2 s): holding
    statuses = {s.name: s for s in rig.node.diagnostics.collect().status}
    assert statuses["dmp_node: state"].message == "holding"
    assert statuses["dmp_node: state"].level == bytes([1])
    assert statuses["dmp_node: inputs"].level == bytes([1])
    assert "joint_states" in statuses["dmp_node: inputs"].message


LBR_NAMES = [f"lbr_A{i}" for i in range(1, 8)]


def _lwr_driver(context):
    return LwrDriver(context=context, parameter_overrides=[Parameter("use_sim_time", value=True)])


def _trajectory_mock(allow_velocity: bool):
    def make(context):
        return JointTrajectoryControllerMock(context=context, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("joints", value=LBR_NAMES),
            Parameter("allow_nonzero_velocity_at_trajectory_end", value=allow_velocity),
        ])  # fmt: skip
    return make


def _forward_mock(context):
    return ForwardCommandControllerMock(context=context, parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("joints", value=LBR_NAMES)])


OUTPUT_CASES = {
    "lwr": (_lwr_driver, {}),
    "jtc_positions_zero_stamp": (
        _trajectory_mock(False),
        {"output": "joint_trajectory_controller", "joint_names": LBR_NAMES},
    ),
    "jtc_velocities_setpoint_stamp": (
        _trajectory_mock(True),
        {"output": "joint_trajectory_controller", "joint_names": LBR_NAMES,
         "allow_nonzero_velocity_at_trajectory_end": True, "trajectory_stamp": "setpoint"},
    ),
    "forward_command": (
        _forward_mock, {"output": "forward_command_controller", "joint_names": LBR_NAMES},
    ),
}


def test_without_a_preview_each_setpoint_is_one_point(make_rig):
    rig = make_rig(auto_start=False, preview_s=0.0)
    received = []
    rig.peer.create_subscription(JointTrajectory, rig.node.command_topic, received.append, 1000)
    rig.step(START_HAND, n=5)
    assert rig.call(rig.start_client).success
    rig.step(START_HAND, n=100)
    assert len(received) > 50 and all(len(m.points) == 1 for m in received)


@pytest.mark.parametrize("case", sorted(OUTPUT_CASES))
def test_each_output_drives_its_controller_to_the_hand(make_rig, case):
    """dmp_node drives the mock LWR and each ros2_control mock to the hand: every command
    accepted, none refused, and the arm (its own joint_states, in its own joint names) ends
    within the controller's reach criterion of the goal.

    Tolerance: "reached" means the DMP's setpoint within REACHED_DISTANCE_M of the goal at under
    REACHED_SPEED_MPS; the DMP goes on converging, the IK solves the position exactly (no
    orientation task) and the simulated joints (10 Hz bandwidth, time constant 16 ms) settle
    within 0.5 s, so the arm's tool is within REACHED_DISTANCE_M of the goal."""
    arm, parameters = OUTPUT_CASES[case]
    rig = make_rig(arm=arm, auto_start=False, **parameters)
    kind = Float64MultiArray if rig.node.command_topic.endswith("commands") else JointTrajectory
    received = []
    rig.peer.create_subscription(kind, rig.node.command_topic, received.append, 1000)
    rig.step(START_HAND, n=5)
    response = rig.call(rig.start_client)
    assert response.success, response.message
    _step_until_reached(rig)
    rig.step(START_HAND, n=250)
    counts = rig.arm if case == "lwr" else rig.arm.controller
    accepted = counts.accepted_commands if case == "lwr" else counts.accepted
    rejected = counts.rejected_commands if case == "lwr" else counts.rejected
    assert rejected == 0
    assert accepted == len(received) > 500
    if kind is JointTrajectory:
        assert list(received[-1].joint_names) == (
            LBR_NAMES if "joint_names" in parameters else list(rig.k.joint_names))
        # time_from_start: how long the mock LWR may follow the state if the next is late
        # (setpoint_hold_s, 10 ms); the period for a trajectory controller, for which it is
        # when the point is to be reached
        hold = received[-1].points[0].time_from_start
        assert hold.sec == 0 and hold.nanosec == (10_000_000 if case == "lwr" else PERIOD_NS)
        # during the motion the setpoint's preview follows it: positions only, later, within
        # the joint range (the controller checks it: test_controller.py)
        previews = [m for m in received if len(m.points) > 1]
        assert len(previews) > 100
        for m in previews:
            times = [p.time_from_start.sec * 1e9 + p.time_from_start.nanosec for p in m.points]
            assert np.all(np.diff(times) > 0)
            assert times[-1] <= 0.25e9
            assert all(len(p.velocities) == 0 for p in m.points[1:])
            q = np.array([p.positions for p in m.points[1:]])
            assert np.all(q >= rig.k.lower) and np.all(q <= rig.k.upper)
    q = rig.arm.dynamics.q
    tool = rig.node.kinematics.forward(q)[:3, 3]
    assert np.linalg.norm(tool - rig.node.controller.goal) <= REACHED_DISTANCE_M
