"""The mock LWR driver node: in-process, on simulated time (deterministic, load-independent).

The test publishes /clock itself and steps it; after each step it spins until the driver has
published the state of that time. Limits and tolerances come from the LWR model and from the
second-order response of JointDynamics (bandwidth 10 Hz, damping 1 by default).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration, Time  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from dmp_handover.kinematics import JOINT_NAMES, LwrKinematics  # noqa: E402
from dmp_handover.kinematics.mock_lwr import JointCommand, JointDynamics  # noqa: E402
from dmp_handover.nodes.lwr_driver import LwrDriver  # noqa: E402

pytestmark = pytest.mark.ros

START_S = 100.0  # simulated time at which the tests start
KIN = LwrKinematics()


def _ns(seconds: float) -> int:
    return round(seconds * 1e9)


class Rig:
    """A driver on simulated time, with a probe node that owns /clock and the command topic."""

    def __init__(self, **parameters) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        overrides = [Parameter("use_sim_time", value=True)]
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        self.driver = LwrDriver(context=self.context, parameter_overrides=overrides)
        self.probe = rclpy.create_node("lwr_driver_probe", context=self.context)
        self.states: list[JointState] = []
        self.poses: list[PoseStamped] = []
        self.probe.create_subscription(JointState, "joint_states", self.states.append, 100)
        self.probe.create_subscription(PoseStamped, "lwr/ee_pose", self.poses.append, 100)
        self.clock = self.probe.create_publisher(Clock, "/clock", 10)
        self.commands = self.probe.create_publisher(JointTrajectory, "lwr/joint_trajectory", 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.driver)
        self.executor.add_node(self.probe)
        self.now_ns = 0
        self.set_clock(_ns(START_S))

    def close(self) -> None:
        self.executor.shutdown()
        self.driver.destroy_node()
        self.probe.destroy_node()
        rclpy.shutdown(context=self.context)

    def _spin_until(self, condition, what: str, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def publish_clock(self, t_ns: int) -> None:
        self.now_ns = t_ns
        msg = Clock()
        msg.clock = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        self.clock.publish(msg)

    def set_clock(self, t_ns: int) -> JointState:
        """Publish /clock = t_ns (a whole number of cycles from START_S) and wait for the
        driver's state (joint_states and lwr/ee_pose) of that time."""
        self.publish_clock(t_ns)

        def arrived() -> bool:
            return any(_stamp(s) == t_ns for s in self.states[-3:]) and any(
                _stamp(p) == t_ns for p in self.poses[-3:]
            )

        self._spin_until(arrived, f"the driver's state at {t_ns} ns")
        return next(s for s in reversed(self.states) if _stamp(s) == t_ns)

    def tick_clock(self, t_ns: int) -> None:
        """Publish /clock = t_ns and wait until the driver's clock reads it (whether or not it
        publishes a state then)."""
        self.publish_clock(t_ns)
        self._spin_until(lambda: self.driver.get_clock().now().nanoseconds == t_ns,
                         f"the driver's clock at {t_ns} ns")  # fmt: skip

    def advance(self, duration_s: float, step_s: float) -> list[JointState]:
        """Step /clock by step_s until duration_s has passed; the states published meanwhile."""
        first = len(self.states)
        end = self.now_ns + _ns(duration_s)
        while self.now_ns < end:
            self.set_clock(min(end, self.now_ns + _ns(step_s)))
        return self.states[first:]

    def send(self, msg: JointTrajectory) -> None:
        """Publish a command and wait until the driver has taken or refused it."""
        before = self.driver.accepted_commands + self.driver.rejected_commands
        self.commands.publish(msg)
        self._spin_until(
            lambda: self.driver.accepted_commands + self.driver.rejected_commands > before,
            "the command to arrive",
        )


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _trajectory(positions_list, times_s=None, names=JOINT_NAMES, velocities=None, stamp_ns=0):
    msg = JointTrajectory()
    msg.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    msg.joint_names = list(names)
    for i, positions in enumerate(positions_list):
        point = JointTrajectoryPoint()
        point.positions = [float(v) for v in positions]
        if velocities is not None:
            point.velocities = [float(v) for v in velocities]
        t = 0.0 if times_s is None else times_s[i]
        point.time_from_start = Duration(sec=int(t), nanosec=round((t % 1) * 1e9))
        msg.points.append(point)
    return msg


@pytest.fixture
def rig():
    created = []

    def make(**parameters) -> Rig:
        created.append(Rig(**parameters))
        return created[-1]

    yield make
    for r in created:
        r.close()


def _q(state: JointState) -> np.ndarray:
    assert list(state.name) == list(JOINT_NAMES)
    return np.array(state.position)


# -- tests -------------------------------------------------------------------------------------


def test_holds_its_initial_posture_and_publishes_every_cycle(rig):
    initial = KIN.ready_posture() + np.array([0.1, -0.1, 0.2, 0.1, -0.3, 0.1, 0.5])
    r = rig(initial_posture=initial.tolist(), cycle_period=0.002)
    states = r.advance(0.05, 0.002)
    assert len(states) == 25  # 50 ms at 2 ms, one state per cycle
    stamps = np.array([_stamp(s) for s in states])
    np.testing.assert_array_equal(np.diff(stamps), 2_000_000)
    for s in states:
        np.testing.assert_array_equal(_q(s), initial)
        np.testing.assert_array_equal(np.array(s.velocity), 0.0)


def test_state_period_publishes_the_state_at_most_that_often(rig):
    """state_period 10 ms on a 2 ms cycle: /clock every cycle, a state every fifth (each
    still the state of its own time)."""
    r = rig(cycle_period=0.002, state_period=0.01)
    start, before = r.now_ns, len(r.states)
    for k in range(1, 51):  # 100 ms, /clock every cycle, each run before the next
        r.publish_clock(start + k * 2_000_000)
        for _ in range(5):
            r.executor.spin_once(timeout_sec=0.005)
    r.set_clock(start + 100_000_000)
    stamps = [_stamp(s) - start for s in r.states[before:]]
    assert stamps == [k * 10_000_000 for k in range(1, 11)]


def test_a_timer_every_state_period_moves_the_arm_as_one_every_cycle(rig):
    """state_period 10 ms on a 2 ms cycle: the timer fires every fifth cycle, and each command
    first integrates the cycles up to its receipt under the command it replaces. The arm's
    states are those of a driver whose timer runs every cycle, to the bit: the same cycles
    under the same commands (a stream of setpoints accelerating along a sine, one per cycle)."""
    q0 = KIN.ready_posture()
    direction = np.array([0.15, 0.2, 0.0, 0.1, 0.1, 0.2, 0.0])  # rad
    omega = 2 * math.pi * 1.5
    states = {}
    for state_period in (0.0, 0.01):
        r = rig(cycle_period=0.002, state_period=state_period)
        start = r.now_ns
        for k in range(100):  # 0.2 s
            t = k * 0.002
            q = q0 + direction * math.sin(omega * t)
            v = direction * omega * math.cos(omega * t)
            r.send(_trajectory([q], times_s=[0.01], velocities=v, stamp_ns=r.now_ns))
            r.tick_clock(r.now_ns + _ns(0.002))
        for end in (0.21, 0.22):  # the last commands followed to their end
            r.set_clock(start + _ns(end))
        states[state_period] = {_stamp(s) - start: _q(s) for s in r.states}
    every_state = states[0.01]
    assert sorted(every_state) == [k * 10_000_000 for k in range(23)]
    assert np.max(np.abs(every_state[200_000_000] - q0)) > 0.1  # the arm moved
    for stamp, q in every_state.items():
        np.testing.assert_array_equal(q, states[0.0][stamp], err_msg=f"at {stamp} ns")


def test_default_initial_posture_is_the_ready_posture(rig):
    r = rig()
    np.testing.assert_array_equal(_q(r.states[-1]), KIN.ready_posture())


def test_tracks_a_step_within_the_limits(rig):
    r = rig(cycle_period=0.001)
    q0 = KIN.ready_posture()
    target = q0 + np.array([0.3, 0.2, -0.25, 0.0, 0.4, -0.2, 1.0])
    r.send(_trajectory([target]))
    states = r.advance(1.5, 0.01)  # coarse /clock: 10 cycles per callback
    q = np.array([_q(s) for s in states])
    v = np.array([s.velocity for s in states])
    t = (np.array([_stamp(s) for s in states]) - _stamp(states[0])) * 1e-9
    assert np.all(q >= KIN.lower) and np.all(q <= KIN.upper)
    assert np.all(np.abs(v) <= KIN.velocity_limit * (1 + 1e-12))
    # published every 10 ms: the mean acceleration over each interval is within the limit
    accel = np.abs(np.diff(v, axis=0)) / np.diff(t)[:, None]
    a_max = r.driver.dynamics.acceleration_limit
    np.testing.assert_allclose(a_max, 2.0 * KIN.acceleration_limit)  # acceleration_scale
    assert np.all(accel <= a_max * (1 + 1e-9))
    # No overshoot: the error keeps its sign (the square-root law brakes within the limit).
    error = target - q
    assert np.all(error * np.sign(target - q0) >= -1e-9)
    # Settled well within 1 s: the largest move (1 rad on A6, 3.2 rad/s, 25.7 rad/s²)
    # accelerating at the limit and braking at half of it takes 3 v/a with v = sqrt(2 a d / 3),
    # 0.5 s, plus the linear tail 9.2 / omega = 0.15 s to 0.1 %.
    settled = t >= 1.0
    assert np.max(np.abs(error[settled])) < 1e-3


def test_tracks_a_ramp_with_velocity_feedforward(rig):
    r = rig()
    q0 = KIN.ready_posture()
    rate = np.array([0.0, 0.2, 0.0, -0.15, 0.0, 0.1, 0.0])  # rad/s
    times = np.linspace(0.0, 2.0, 11)
    start_ns = r.now_ns + _ns(0.1)
    r.send(_trajectory([q0 + rate * t for t in times], times_s=times, stamp_ns=start_ns))
    states = r.advance(2.3, 0.005)
    command = JointCommand(
        start_ns + np.round(times * 1e9).astype(np.int64), [q0 + rate * t for t in times]
    )
    errors, t_rel = [], []
    for s in states:
        q_cmd = command.sample(_stamp(s))[0]
        errors.append(np.abs(q_cmd - _q(s)))
        t_rel.append((_stamp(s) - start_ns) * 1e-9)
    errors, t_rel = np.array(errors), np.array(t_rel)
    # Transient: the arm starts at rest behind a command already moving at v; at most it lags
    # by what full acceleration accumulates (v²/2a) plus the linear lag 2 zeta v / omega.
    v, a = np.abs(rate), r.driver.dynamics.acceleration_limit
    bound = v**2 / (2 * a) + 2 * v / (2 * math.pi * 10.0)
    assert np.all(errors <= bound + 1e-12)
    # Steady state: with the velocity fed forward no lag is left. The transient (below the
    # bound above, 9 mrad) decays as (1 + omega t) exp(-omega t), 4e-10 of it after 0.4 s, and
    # the command is sampled at the start of every integration sub-step, where the
    # semi-implicit Euler step is exact on a ramp: nothing remains but rounding.
    steady = (t_rel >= 0.4) & (t_rel <= 2.0)
    assert np.all(errors[steady] <= 1e-9)


def _streamed_ramp(r, q0, rate, seconds, preview_s=0.0):
    """Stream the ramp q0 + rate t as dmp_node does (a state each 2 ms cycle, held 10 ms) for
    ``seconds``; the last message also carries the ramp's next ``preview_s`` every 50 ms as a
    preview (positions only). Returns the last message's stamp and the first's (ns)."""
    start_ns = r.now_ns
    for _ in range(round(seconds / 0.002)):
        t = (r.now_ns - start_ns) * 1e-9
        msg = _trajectory([q0 + rate * t], times_s=[0.01], velocities=rate, stamp_ns=r.now_ns)
        last = r.now_ns
        if r.now_ns + _ns(0.002) - start_ns >= _ns(seconds):
            for ahead in np.arange(1, round(preview_s / 0.05) + 1) * 0.05:
                point = JointTrajectoryPoint(positions=[float(v) for v in q0 + rate * (t + ahead)])
                point.time_from_start = Duration(sec=0, nanosec=round(ahead * 1e9))
                msg.points.append(point)
        r.send(msg)
        r.set_clock(r.now_ns + _ns(0.002))
    return last, start_ns


def test_a_stream_that_stops_goes_on_through_its_last_preview_and_holds_its_end(rig):
    """A ramp streamed as setpoints (the arm tracks it exactly with the velocity fed forward),
    then silence: with a 0.2 s preview on the last message the arm goes on along the ramp for
    the preview's 0.2 s (no lag: the preview's slope is the ramp's, within 1e-6 rad) and stops
    at its last point; without one it stops within the hold, 10 ms of the ramp past the last
    setpoint plus what braking at the acceleration limit adds (v^2 / 2a)."""
    q0 = KIN.ready_posture()
    rate = np.array([0.0, 0.2, 0.0, -0.15, 0.0, 0.1, 0.0])  # rad/s
    ends = {}
    for preview_s in (0.2, 0.0):
        r = rig(cycle_period=0.002)
        last_ns, start_ns = _streamed_ramp(r, q0, rate, 0.6, preview_s)
        states = r.advance(0.6, 0.002)
        t = np.array([(_stamp(s) - start_ns) * 1e-9 for s in states])
        q = np.array([_q(s) for s in states])
        last_s = (last_ns - start_ns) * 1e-9
        if preview_s:
            along = t <= last_s + preview_s
            ramp = q0 + np.outer(t[along], rate)
            assert np.max(np.abs(q[along] - ramp)) <= 1e-6
        ends[preview_s] = q[-1]
        a = r.driver.dynamics.acceleration_limit
        stop_bound = q0 + rate * (last_s + 0.01) + np.sign(rate) * rate**2 / (2 * a)
        if not preview_s:
            assert np.all(np.abs(q[-1] - q0) <= np.abs(stop_bound - q0) + 1e-9)
    np.testing.assert_allclose(ends[0.2], q0 + rate * (last_s + 0.2), atol=1e-6)


def test_position_only_tracking_lags_a_ramp_by_two_zeta_v_over_omega(rig):
    r = rig(velocity_feedforward=False, damping_ratio=0.8)
    q0 = KIN.ready_posture()
    v = 0.05  # rad/s: lag 2 zeta v / omega = 1.3 mrad, in the linear region of the response
    rate = np.array([v, 0, 0, 0, 0, 0, 0])
    times = np.linspace(0.0, 2.0, 5)
    r.send(_trajectory([q0 + rate * t for t in times], times_s=times))
    start_ns = r.now_ns
    states = r.advance(1.5, 0.01)
    final = states[-1]
    commanded = q0[0] + v * (_stamp(final) - start_ns) * 1e-9
    expected_lag = 2 * 0.8 * v / (2 * math.pi * 10.0)
    # within the command's sampling: without feed-forward it is held over each 1 ms cycle
    assert commanded - _q(final)[0] == pytest.approx(expected_lag, abs=v * 0.001)


@pytest.mark.parametrize(
    "bad",
    [
        "unknown_name",
        "missing_joint",
        "repeated_joint",
        "nan",
        "inf",
        "beyond_upper",
        "beyond_lower",
        "short_positions",
        "bad_velocities",
        "no_points",
        "times_back",
    ],
)
def test_bad_command_is_refused_and_the_arm_does_not_move(rig, bad):
    r = rig(cycle_period=0.005)
    q0 = KIN.ready_posture()
    target = q0 + 0.2
    names = list(JOINT_NAMES)
    msg = {
        "unknown_name": lambda: _trajectory([target], names=[*names[:6], "lwr_a7_joint"]),
        "missing_joint": lambda: _trajectory([target[:6]], names=names[:6]),
        "repeated_joint": lambda: _trajectory([target], names=[*names[:6], names[0]]),
        "nan": lambda: _trajectory([np.where(np.arange(7) == 3, np.nan, target)]),
        "inf": lambda: _trajectory([np.where(np.arange(7) == 5, np.inf, target)]),
        "beyond_upper": lambda: _trajectory(
            [np.where(np.arange(7) == 1, KIN.upper[1] + 1e-6, target)]
        ),
        "beyond_lower": lambda: _trajectory(
            [np.where(np.arange(7) == 0, KIN.lower[0] - 1e-6, target)]
        ),
        "short_positions": lambda: _trajectory([target[:5]]),
        "bad_velocities": lambda: _trajectory([target], velocities=[0.1, 0.2]),
        "no_points": lambda: _trajectory([]),
        "times_back": lambda: _trajectory([target, target + 0.1], times_s=[1.0, 0.5]),
    }[bad]()
    r.send(msg)
    assert r.driver.rejected_commands == 1 and r.driver.accepted_commands == 0
    for s in r.advance(0.2, 0.01):
        np.testing.assert_array_equal(_q(s), q0)
        np.testing.assert_array_equal(np.array(s.velocity), 0.0)
    # It keeps holding its last valid command: accept one, then refuse another bad one.
    r.send(_trajectory([target]))
    r.send(msg)
    assert r.driver.rejected_commands == 2 and r.driver.accepted_commands == 1
    final = r.advance(1.5, 0.05)[-1]
    np.testing.assert_allclose(_q(final), target, atol=1e-4)


def test_published_pose_is_the_forward_kinematics_of_the_published_joints(rig):
    r = rig(cycle_period=0.002)
    r.send(_trajectory([KIN.ready_posture() + np.array([0.4, 0.3, -0.3, 0.2, 0.5, -0.4, 0.8])]))
    r.advance(0.4, 0.01)
    poses = {_stamp(p): p for p in r.poses}
    matched = 0
    for s in r.states:
        pose = poses.get(_stamp(s))
        if pose is None:
            continue
        matched += 1
        assert pose.header.frame_id == "lwr_base"
        T = KIN.forward(_q(s))
        p, o = pose.pose.position, pose.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-12)
        x, y, z, w = o.x, o.y, o.z, o.w
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)
    assert matched >= 40


def test_coarse_clock_integrates_every_cycle_and_clock_going_back_resets(rig):
    r = rig(cycle_period=0.001)
    q0 = KIN.ready_posture()
    target = q0 + np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.1, 0.2])
    r.send(_trajectory([target]))
    t0 = r.now_ns
    state = r.advance(0.3, 0.05)[-1]  # 50 cycles per /clock step
    reference = JointDynamics(
        q0, KIN.lower, KIN.upper, KIN.velocity_limit, 2.0 * KIN.acceleration_limit, 0.001
    )
    for _ in range((_stamp(state) - t0) // 1_000_000):
        reference.step(target, np.zeros(7))
    np.testing.assert_allclose(_q(state), reference.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.velocity, reference.v, rtol=0, atol=1e-12)
    # The clock jumps back 1 s (rcl then calls the timer one period later): no integration,
    # the state is republished at the new time.
    r.publish_clock(r.now_ns - _ns(1.0))
    for _ in range(5):
        r.executor.spin_once(timeout_sec=0.01)
    back = r.set_clock(r.now_ns + 1_000_000)
    np.testing.assert_array_equal(_q(back), _q(state))
    assert _stamp(back) == r.now_ns
    later = r.advance(0.01, 0.01)[-1]  # and it goes on from there
    assert _stamp(later) == r.now_ns and not np.array_equal(_q(later), _q(state))


def test_parameters_are_checked(rig):
    with pytest.raises(ValueError, match="initial_posture"):
        rig(initial_posture=[0.0] * 6)
    with pytest.raises(ValueError, match="initial_posture"):
        rig(initial_posture=[0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # A2 beyond 120 deg
    r = rig()
    assert r.driver.set_parameters([Parameter("bandwidth_hz", value=20.0)])[0].successful
    assert r.driver.dynamics.bandwidth_hz == 20.0
    assert not r.driver.set_parameters([Parameter("damping_ratio", value=0.0)])[0].successful
    assert not r.driver.set_parameters([Parameter("cycle_period", value=0.01)])[0].successful
    assert not r.driver.set_parameters([Parameter("frame_id", value="")])[0].successful


def test_config_file_declares_the_defaults(rig):
    import yaml

    from dmp_handover.resources import config_file

    values = yaml.safe_load(config_file("lwr_driver.yaml").read_text())["/**/lwr_driver"][
        "ros__parameters"
    ]
    r = rig(**values)
    for name, value in values.items():
        assert r.driver.get_parameter(name).value == pytest.approx(value)
    np.testing.assert_array_equal(_q(r.states[-1]), KIN.ready_posture())


def test_a_setpoints_velocity_lapses_after_its_time_from_start(rig):
    """A stream of setpoints with velocities that stops: the arm ends where the last state led.

    The last setpoint (1 rad/s on A1, time_from_start 10 ms) is followed as a state for 10 ms,
    so the command ends 10 mrad past its position and is held there. Were its velocity fed
    forward for ever, the arm would settle where the position correction cancels it,
    v / (omega / 2 zeta) = 32 mrad or more away, or drift.
    """
    r = rig(cycle_period=0.002)
    target = KIN.ready_posture() + np.array([0.05, 0, 0, 0, 0, 0, 0])
    msg = _trajectory([target], times_s=[0.01], velocities=[1.0, 0, 0, 0, 0, 0, 0])
    r.send(msg)
    final = r.advance(1.0, 0.02)[-1]
    np.testing.assert_allclose(_q(final), target + np.array([0.01, 0, 0, 0, 0, 0, 0]), atol=1e-6)
    np.testing.assert_allclose(final.velocity, 0.0, atol=1e-6)


def test_follows_a_setpoint_stream_accelerating_at_the_planning_limit(rig):
    """dmp_node's stream: a setpoint (position, velocity) every 2 ms, stamped, along a
    trapezoidal speed profile on A2 that accelerates at LwrKinematics.acceleration_limit.

    Position-only tracking would lag by 2 zeta v / omega = 48 mrad at 1.5 rad/s. With the
    velocity and the stream's acceleration fed forward (and the arm's acceleration reserve), the
    command is exact except for one period after each switch of the acceleration (estimated
    from the previous period): its position is off by at most a T^2 and its velocity by a T,
    which the arm follows with an error of at most about a T / omega.
    """
    r = rig(cycle_period=0.001)
    q0 = KIN.ready_posture()
    a, v_top, period = KIN.acceleration_limit[1], 1.5, 0.002
    t_acc = v_top / a
    t_end = 2 * t_acc + 0.2

    def profile(t: float) -> tuple[float, float]:
        if t < t_acc:
            return 0.5 * a * t * t, a * t
        if t < t_end - t_acc:
            return 0.5 * a * t_acc**2 + v_top * (t - t_acc), v_top
        rest = max(t_end - t, 0.0)
        return v_top * (t_end - t_acc) - 0.5 * a * rest**2, a * rest

    start_ns = r.now_ns
    errors = []
    for k in range(round(t_end / period) + 150):
        t = k * period
        offset, speed = profile(t)
        q = q0.copy()
        q[1] += offset
        v = np.zeros(7)
        v[1] = speed
        msg = _trajectory([q], times_s=[period], velocities=v, stamp_ns=start_ns + _ns(t))
        r.send(msg)
        state = r.set_clock(start_ns + _ns(t + period))
        expected = q0[1] + profile(t + period)[0]
        errors.append(abs(_q(state)[1] - expected))
    omega = 2 * math.pi * 10.0
    assert max(errors) < a * period / omega + a * period**2  # 0.27 mrad
    assert errors[-1] < 1e-6  # and it ends on the last setpoint


def test_cycles_on_floats_equal_the_array_substeps_to_the_bit():
    """``follow_cycles`` (the driver's catch-up on floats) gives the numbers of the array
    sub-step of the model (:meth:`JointDynamics._substep` on :meth:`JointCommand.sample`),
    bit for bit, for setpoints, streamed states and trajectories, at the limits included."""
    rng = np.random.default_rng(0)
    ready = KIN.ready_posture()
    hits = 0
    for trial in range(40):
        q0 = np.clip(ready + rng.normal(0.0, 0.5, 7), KIN.lower, KIN.upper)
        cycle_s = (0.001, 0.002, 0.004)[trial % 3]
        args = (q0, KIN.lower, KIN.upper, KIN.velocity_limit, 2.0 * KIN.acceleration_limit,
                cycle_s, float(rng.uniform(1.0, 40.0)), float(rng.uniform(0.3, 2.0)))  # fmt: skip
        arrays, floats = JointDynamics(*args), JointDynamics(*args)
        cycle_ns, t_ns = round(cycle_s * 1e9), 0
        for _ in range(25):
            kind = rng.integers(4)
            target = np.clip(q0 + rng.normal(0.0, 1.0, 7), KIN.lower, KIN.upper)
            if kind == 3:  # where the arm is (at rest once it has settled there)
                command = JointCommand.setpoint(arrays.q.copy())
            elif kind == 0:
                command = JointCommand.setpoint(target)
            elif kind == 1:
                command = JointCommand.setpoint(target, rng.normal(0.0, 2.0, 7),
                                                rng.normal(0.0, 20.0, 7),
                                                t_ns + int(rng.integers(-3e6, 3e6)),
                                                float(rng.uniform(0.001, 0.01)))  # fmt: skip
            else:
                knots = t_ns - 10_000_000 + np.sort(rng.choice(50_000_000, 4, replace=False))
                command = JointCommand(knots, np.clip(q0 + rng.normal(0.0, 1.0, (4, 7)),
                                                      KIN.lower, KIN.upper))  # fmt: skip
            cycles = int(rng.integers(1, 6))
            for k in range(cycles):  # the model's definition: array sub-steps
                v_start, h_ns = arrays.v, arrays.cycle_s * 1e9 / arrays._substeps
                for i in range(arrays._substeps):
                    arrays._substep(*command.sample(t_ns + k * cycle_ns + round(i * h_ns)))
                arrays.a = (arrays.v - v_start) / arrays.cycle_s
            floats.follow_cycles(command, t_ns, cycles, cycle_ns)
            t_ns += cycles * cycle_ns
            for name in ("q", "v", "a"):
                np.testing.assert_array_equal(getattr(floats, name), getattr(arrays, name))
            hits += bool(np.any(np.abs(arrays.v) >= KIN.velocity_limit))
    assert hits > 0  # the velocity limit was reached (the saturations are exercised)
    rest = JointDynamics(*args)
    rest.follow_cycles(JointCommand.setpoint(rest.q.copy()), 0, 3, cycle_ns)  # at rest: stays
    assert np.array_equal(rest.q, args[0]) and not rest.v.any() and not rest.a.any()
