"""HandoverController on a float clock, without ROS: states, inputs, timing, parameters.

The world is simulated here: the partner's hand observed at 100 Hz (each sample received 1 ms
after its capture), a perfect robot whose joint states (1 kHz) are the last setpoint, and the
controller's ticks at whatever times a test chooses. Everything is in seconds on one clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dmp_handover.control import (
    REACHED_DISTANCE_M,
    REACHED_SPEED_MPS,
    ControllerConfig,
    HandoverController,
    HoldPhase,
    State,
)
from dmp_handover.dmp import DMP
from dmp_handover.kinematics import LwrKinematics
from dmp_handover.safety import SafetyEnvelope, SafetyLimits

PERIOD_S = 0.002  # 500 Hz, the default rate
HAND = np.array([0.65, 0.05, -0.3])  # a handover target in lwr_base, in the workspace
#: The arm's longest lever: shoulder (A2) to the tool through the upper arm (0.40 m), the
#: forearm (0.39 m), the wrist to the flange (0.078 m) and the tool (0.1 m). A joint angle
#: error e moves the tool by at most e * LEVER_M, so 1 mm of the tool is 1 mm / LEVER_M.
LEVER_M = 0.40 + 0.39 + 0.078 + 0.1
TOOL_TOLERANCE_M = 1e-3
JOINT_TOLERANCE_RAD = TOOL_TOLERANCE_M / LEVER_M  # 1.03 mrad


@pytest.fixture(scope="module")
def kinematics() -> LwrKinematics:
    return LwrKinematics()


@pytest.fixture(scope="module")
def dmp(reach_dmp) -> DMP:
    """The 1 s minimum-jerk reach DMP (conftest ``reach_dmp``)."""
    return reach_dmp


def still(position=HAND):
    return lambda t: np.asarray(position, dtype=float)


def reach(a=HAND, b=(0.55, -0.05, -0.25), start_s=0.1, duration_s=0.8):
    """A hand moving from a to b (minimum jerk) from start_s for duration_s, then still."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)

    def hand(t):
        u = min(max((t - start_s) / duration_s, 0.0), 1.0)
        return a + (10 * u**3 - 15 * u**4 + 6 * u**5) * (b - a)

    return hand


class World:
    """The controller between a simulated hand and a perfect robot, on a float clock."""

    def __init__(self, dmp, kinematics, hand=None, limits=None, **config) -> None:
        config.setdefault("auto_start", False)
        self.c = HandoverController(dmp, kinematics, ControllerConfig(**config), limits)
        self.k = kinematics
        self.hand = hand if hand is not None else still()
        self.q = kinematics.ready_posture()
        self.now = 0.0
        self.hand_count = 0  # hand samples at 100 Hz, phase 3 ms: 0.003 + 0.01 n
        self.joint_count = 0  # joint states at 1 kHz: 0.001 n
        self.hand_on = True
        self.joints_on = True
        self.setpoints = []  # (stamp, Setpoint)

    def advance(self, until: float) -> None:
        """Inputs due up to ``until`` (hand at 100 Hz, joints at 1 kHz), in time order."""
        while True:
            t_hand = round(0.003 + 0.01 * self.hand_count, 9)
            t_joints = round(0.001 * self.joint_count, 9)
            t = min(t_hand, t_joints)
            if t > until:
                break
            if t_hand <= t_joints:
                if self.hand_on:
                    self.c.observe_hand(self.hand(t - 0.001), t - 0.001, t)
                self.hand_count += 1
            else:
                if self.joints_on:
                    self.c.observe_joints(self.k.joint_names, self.q, t, t)
                self.joint_count += 1
        self.now = until

    def tick(self, t: float):
        self.advance(t)
        setpoint = self.c.tick(t)
        if setpoint is not None:
            self.q = setpoint.positions
            self.setpoints.append(setpoint)
        return setpoint

    def run(self, seconds: float, period: float = PERIOD_S) -> None:
        start = self.now
        for n in range(1, round(seconds / period) + 1):
            self.tick(round(start + n * period, 9))

    def start(self):
        return self.c.start(self.now)


def _within_limits(kinematics, setpoints) -> None:
    """Positions in the joint range; velocity and acceleration on the setpoints' stamps: the
    first differences over their periods, the second divided differences (a kernel of unit
    area over the acceleration: exact bounds, 1e-9 for rounding)."""
    t = np.array([s.stamp for s in setpoints])
    q = np.array([s.positions for s in setpoints])
    assert np.all(np.diff(t) > 0.0)
    assert np.all(q >= kinematics.lower - 1e-12) and np.all(q <= kinematics.upper + 1e-12)
    dt = np.diff(t)[:, None]
    v = np.diff(q, axis=0) / dt
    assert np.all(np.abs(v) <= kinematics.velocity_limit * (1 + 1e-9) + 1e-9)
    a = 2.0 * np.diff(v, axis=0) / (dt[1:] + dt[:-1])
    assert np.all(np.abs(a) <= kinematics.acceleration_limit * (1 + 1e-6) + 1e-6)


# ---------------------------------------------------------------------------------- states
def test_start_needs_a_fresh_hand_and_fresh_joint_states(dmp, kinematics):
    w = World(dmp, kinematics)
    w.hand_on = False
    w.run(0.05)
    ok, message = w.start()
    assert not ok and "human/hand" in message and w.c.state is State.IDLE
    w.hand_on, w.joints_on = True, False
    w.run(0.4)  # joint_state_timeout_s 0.2
    ok, message = w.start()
    assert not ok and "joint_states" in message and w.c.state is State.IDLE
    assert w.setpoints == []  # idle: nothing to send


def test_a_motion_runs_reaches_the_hand_and_reset_returns_to_idle(dmp, kinematics):
    w = World(dmp, kinematics)
    w.run(0.05)
    assert w.start()[0] and w.c.state is State.RUNNING
    assert not w.start()[0]  # already running
    w.run(dmp.tau * 0.9)
    assert w.c.state is State.RUNNING  # the DMP has not run its course
    w.run(1.5)
    assert w.c.state is State.REACHED and "reached" in w.c.state_reason
    last = w.setpoints[-1]
    assert np.linalg.norm(last.position - w.c.goal) <= REACHED_DISTANCE_M
    assert np.linalg.norm(kinematics.forward(last.positions)[:3, 3] - HAND) < 0.002
    assert last.time_from_start == pytest.approx(last.stamp - w.setpoints[0].stamp + PERIOD_S)
    w.c.reset("test")
    assert w.c.state is State.IDLE
    count = len(w.setpoints)
    w.run(0.1)
    assert len(w.setpoints) == count
    assert w.start()[0]  # a new motion from where the arm is


def test_a_scheduled_start_fires_once_at_the_first_tick_at_or_after_its_time(dmp, kinematics):
    """``schedule_start``: the motion starts at the first tick at or after the time (none
    before), its time counted from the scheduled time; once (reset does not re-arm it); a
    start refused there (inputs not fresh) is tried again each tick, warned about once; None
    disarms."""
    w = World(dmp, kinematics)
    w.c.schedule_start(0.0515)  # between two ticks of the 2 ms loop
    w.run(0.05)
    assert w.c.state is State.IDLE and w.setpoints == [] and w.c.scheduled_start == 0.0515
    w.tick(0.052)
    assert w.c.state is State.RUNNING and "scheduled" in w.c.state_reason
    assert w.c.scheduled_start is None
    first = w.setpoints[0]  # that tick is the motion's first cycle, 0.5 ms into it
    assert first.stamp == pytest.approx(0.052)
    assert first.time_from_start == pytest.approx(0.0005)
    w.c.reset("test")
    w.run(0.1)
    assert w.c.state is State.IDLE  # fired once: not re-armed by the reset

    w = World(dmp, kinematics)
    w.joints_on = False
    w.run(0.3)  # joint states older than joint_state_timeout_s (0.2 s)
    w.c.schedule_start(w.now)
    w.run(0.01)
    assert w.c.state is State.IDLE and w.c.scheduled_start is not None
    refusals = [e for e in w.c.drain_events() if "scheduled start refused" in e.text]
    assert len(refusals) == 1 and "joint_states" in refusals[0].text
    w.joints_on = True
    w.run(0.004)  # fresh again: started at the next tick
    assert w.c.state is State.RUNNING and w.c.scheduled_start is None

    w = World(dmp, kinematics)
    w.c.schedule_start(0.02)
    w.c.schedule_start(None)
    w.run(0.1)
    assert w.c.state is State.IDLE
    with pytest.raises(ValueError, match="start time"):
        w.c.schedule_start(math.nan)


def test_a_scheduled_start_keeps_its_time_when_the_first_tick_comes_late(dmp, kinematics):
    """A start scheduled at 51.5 ms, the loop at 500 Hz, at 100 Hz, and at 500 Hz stalled
    until 0.15 s (its first tick 98.5 ms late): the DMP's setpoint is the 500 Hz run's at every
    tick within 1 mm, from the first tick on (the motion's time runs from the scheduled time,
    not from the tick; started at the tick, the stalled run's motion would run 98.5 ms behind,
    centimetres at the reach's speed). A first tick later than a gap's catch-up (0.2 s at 500
    Hz) starts the motion there."""

    def scheduled(period, first_tick, until=1.2):
        w = World(dmp, kinematics, hand=reach(), rate_hz=1.0 / period)
        w.c.schedule_start(0.0515)
        w.advance(0.05)
        for t in np.arange(round(first_tick / period), round(until / period) + 1) * period:
            w.tick(round(float(t), 9))
        return w

    reference = scheduled(PERIOD_S, PERIOD_S)
    t_ref = np.array([s.stamp for s in reference.setpoints])
    x_ref = np.array([s.position for s in reference.setpoints])
    moved = float(np.linalg.norm(x_ref[-1] - x_ref[0]))
    assert moved > 0.1  # the reach moved the setpoint by decimetres
    for period, first_tick in ((0.01, 0.06), (PERIOD_S, 0.15)):
        w = scheduled(period, first_tick)
        t = np.array([s.stamp for s in w.setpoints])
        x = np.array([s.position for s in w.setpoints])
        assert t[0] == pytest.approx(first_tick)
        assert w.setpoints[0].time_from_start == pytest.approx(first_tick - 0.0515)
        x_at = np.column_stack([np.interp(t, t_ref, x_ref[:, j]) for j in range(3)])
        assert float(np.linalg.norm(x - x_at, axis=1).max()) <= TOOL_TOLERANCE_M
        _within_limits(kinematics, w.setpoints)
    late = scheduled(PERIOD_S, 0.3)  # started at the tick: its first setpoint the next one's
    assert late.setpoints[0].stamp == pytest.approx(0.302)
    assert late.setpoints[0].time_from_start == pytest.approx(PERIOD_S)


def test_reached_needs_the_dmp_done_near_the_goal_and_at_rest(dmp, kinematics):
    """The first setpoint reported reached is at t >= tau, within the distance, under the
    speed; a hand that keeps moving is still followed after it."""
    w = World(dmp, kinematics, hand=reach(start_s=1.6, duration_s=0.8))
    w.run(0.05)
    w.start()
    states = []
    for _ in range(round(1.5 / PERIOD_S)):
        w.run(PERIOD_S)
        states.append((w.setpoints[-1], w.c.state))
    first = next(s for s, state in states if state is State.REACHED)
    assert first.time_from_start >= dmp.tau
    assert np.linalg.norm(first.velocity) <= REACHED_SPEED_MPS
    before = [s for s, state in states if state is State.RUNNING]
    assert before[-1].time_from_start < first.time_from_start
    w.run(1.5)  # the hand moves 11 cm from 1.6 s on: still followed
    assert w.c.state is State.REACHED
    assert np.linalg.norm(w.setpoints[-1].position - reach(start_s=1.6)(10.0)) < 0.002


def test_auto_start_on_the_onset_of_the_hand_toward_the_robot_only(dmp, kinematics):
    toward = reach(HAND, HAND + np.array([-0.3, 0.0, 0.0]), start_s=0.3, duration_s=0.75)
    away = reach(HAND, HAND + np.array([0.3, 0.0, 0.0]), start_s=0.3, duration_s=0.75)
    w = World(dmp, kinematics, hand=toward, auto_start=True)
    w.run(0.3)
    assert w.c.state is State.IDLE  # a still hand starts nothing
    w.run(0.3)
    assert w.c.state is State.RUNNING and "onset" in w.c.state_reason
    for hand, auto in ((away, True), (toward, False)):
        w = World(dmp, kinematics, hand=hand, auto_start=auto)
        w.run(1.2)
        assert w.c.state is State.IDLE


# ------------------------------------------------------------------------- hold and resume
def test_a_silent_hand_brakes_holds_and_the_motion_resumes_without_a_step(dmp, kinematics):
    w = World(dmp, kinematics, goal_timeout_s=0.1)
    w.run(0.05)
    w.start()
    w.run(0.3)
    assert np.abs(w.setpoints[-1].velocities).max() > 0.05  # moving
    w.hand_on = False
    w.run(0.15)
    assert w.c.state is State.HOLDING and "silent" in w.c.state_reason
    w.run(0.5)  # the brake takes at most |dq| / a_max ~ 0.25 s
    assert w.c.hold_phase is HoldPhase.AT_REST
    assert np.all(w.setpoints[-1].velocities == 0.0)
    held = w.setpoints[-1].positions
    count = len(w.setpoints)
    w.hand_on = True
    w.run(0.02)
    assert w.c.state is State.RUNNING and "resumed" in w.c.state_reason
    # the stream goes on from the posture held: one period from rest moves a_max dt^2 / 2
    first = w.setpoints[count].positions
    assert np.all(np.abs(first - held) <= kinematics.acceleration_limit * PERIOD_S**2)
    w.run(1.5)
    assert w.c.state is State.REACHED
    _within_limits(kinematics, w.setpoints)


@pytest.mark.parametrize("elsewhere", [False, True])
def test_stale_joint_states_pause_and_a_return_elsewhere_re_bases(dmp, kinematics, elsewhere):
    """joint_states stop: brake, then nothing is sent (paused); when they come back within a
    period at full speed of the setpoint held the stream goes on from it, from elsewhere (a
    driver restarted there) it starts again from the measured posture."""
    w = World(dmp, kinematics)
    w.run(0.05)
    w.start()
    w.run(0.25)
    w.joints_on = False
    w.run(0.8)
    assert w.c.state is State.HOLDING and w.c.hold_phase is HoldPhase.PAUSED
    count = len(w.setpoints)
    w.run(0.1)
    assert len(w.setpoints) == count  # paused: nothing published
    held = w.setpoints[-1].positions
    offset = kinematics.velocity_limit * PERIOD_S * (3.0 if elsewhere else 1.0 / 3.0)
    w.q = held + offset
    w.joints_on = True
    w.run(0.02)
    assert w.c.state is State.RUNNING
    first = w.setpoints[count].positions
    bound = kinematics.acceleration_limit * PERIOD_S**2
    assert np.all(np.abs(first - (held + offset if elsewhere else held)) <= bound)
    w.run(1.5)
    assert np.linalg.norm(kinematics.forward(w.q)[:3, 3] - HAND) < 0.005


def test_joint_states_late_future_or_out_of_order_are_not_taken(dmp, kinematics):
    w = World(dmp, kinematics)
    w.joints_on = False
    w.run(0.3)
    names, q = kinematics.joint_names, kinematics.ready_posture()
    w.c.observe_joints(names, q, w.now - 0.5, w.now)  # measured 0.5 s ago: stale on arrival
    assert not w.start()[0]
    w.c.observe_joints(names, q, w.now + 5.0, w.now)  # a time not yet come: dropped
    w.c.observe_joints(names, q, w.now, w.now)
    w.c.observe_joints(names, q, w.now - 0.01, w.now)  # older than the one taken: dropped
    w.c.observe_joints(names[:-1], q[:-1], w.now, w.now)  # a joint missing: dropped
    w.c.observe_joints(names, [math.nan] * 7, w.now, w.now)
    w.c.observe_hand([math.nan, 0.0, 0.0], w.now, w.now)
    dropped = w.c.counters["dropped"]
    assert dropped == {"joints_future": 1, "joints_old": 1, "joints_missing": 1,
                       "joints_not_finite": 1, "hand_not_finite": 1}  # fmt: skip
    events = w.c.drain_events()
    assert all(e.level == "warning" and e.key for e in events)
    assert w.start()[0]


def test_time_jumping_back_resets_to_idle_and_forgets_the_inputs(dmp, kinematics):
    w = World(dmp, kinematics)
    w.run(0.05)
    w.start()
    w.run(0.05)
    assert w.c.tick(w.now - 1.0) is None  # a looping replay starts over
    assert w.c.state is State.IDLE and "time jumped back" in w.c.state_reason
    assert not w.c.start(w.now - 1.0)[0]  # no fresh input on the new time line
    assert w.c.counters["time_jumps"] == 1


# ------------------------------------------------------------------------------ parameters
def test_motion_parameters_are_refused_while_running_and_apply_to_the_next_motion(
    dmp, kinematics
):
    w, twin = World(dmp, kinematics), World(dmp, kinematics)  # twin: no change made
    for world in (w, twin):
        world.run(0.05)
        world.start()
        world.run(0.1)
    ok, reason = w.c.reconfigure({"K": 300.0})
    assert not ok and "running" in reason and "K" in reason
    assert w.c.dmp.K == pytest.approx(150.0)
    assert w.c.reconfigure({"goal_timeout_s": 0.3})[0]  # not a motion parameter
    w.run(1.5)
    twin.run(1.5)
    assert w.c.state is State.REACHED
    assert w.c.reconfigure({"K": 300.0, "mu": 0.5})[0]  # reached: for the next motion
    assert w.c.dmp.K == pytest.approx(300.0) and np.allclose(w.c.dmp.mu, 0.5)
    assert w.c.dmp.D == pytest.approx(2.0 * np.sqrt(300.0))  # D = 0: critical damping
    w.run(0.1)
    twin.run(0.1)
    # the motion under way is the same (same operations on the same numbers)
    np.testing.assert_array_equal(w.setpoints[-1].position, twin.setpoints[-1].position)
    w.c.reset("test")
    assert w.start()[0]  # and the next motion runs the new DMP
    assert w.c.gains["K"] == 300.0


@pytest.mark.parametrize("changes, word", [
    ({"formulation": "spline"}, "formulation"),
    ({"K": -1.0}, "K"),
    ({"dmp_file": "/nonexistent/dmp.yaml"}, "nonexistent"),
    ({"orientation": "sideways"}, "orientation"),
    ({"exchange_offset": [0.1, 0.2]}, "exchange_offset"),
    ({"rate_hz": 100.0}, "rate_hz"),
])  # fmt: skip
def test_bad_changes_are_refused_with_a_reason_and_nothing_applied(dmp, kinematics, changes,
                                                                   word):
    c = HandoverController(dmp, kinematics, ControllerConfig(auto_start=False))
    ok, reason = c.reconfigure({"kv": 3.0, **changes})
    assert not ok and word in reason
    assert c.dmp is dmp and c.gains["kv"] == pytest.approx(float(dmp.kv))


# ---------------------------------------------------------------------------- exchange offset
def test_the_goal_is_the_hand_plus_the_exchange_offset(dmp, kinematics, tmp_path):
    offset = np.array([-0.05, 0.0, 0.02])
    with_offset = DMP.from_dict({**dmp.to_dict(), "metadata": {"exchange_offset": offset}})
    w = World(with_offset, kinematics)
    np.testing.assert_allclose(w.c.exchange_offset, offset)
    w.run(0.05)
    np.testing.assert_allclose(w.c.goal, HAND + offset)
    w.start()
    w.run(1.5)
    assert np.linalg.norm(kinematics.forward(w.q)[:3, 3] - (HAND + offset)) < 0.002
    # an explicit offset overrides the file's; absent everywhere it is zero
    explicit = HandoverController(with_offset, kinematics,
                                  ControllerConfig(exchange_offset=(0.0, 0.01, 0.0)))  # fmt: skip
    np.testing.assert_allclose(explicit.exchange_offset, [0.0, 0.01, 0.0])
    np.testing.assert_allclose(HandoverController(dmp, kinematics).exchange_offset, 0.0)
    # a goal outside the workspace is clamped into it
    far = HandoverController(dmp, kinematics, ControllerConfig(exchange_offset=(0.5, 0, 0)))
    far.observe_hand(HAND, 0.0, 0.0)
    assert far.envelope.goal_workspace.contains(far.goal) and far.goal[0] < HAND[0] + 0.5


# ---------------------------------------------------------------------------------- timing
def _schedules(rng):
    jitter = np.cumsum(rng.uniform(0.0015, 0.003, 2000))  # 1.5-3 ms: steadily 11 % slow
    regular = np.arange(1, 1251) * PERIOD_S
    stalls = regular[~(((regular > 0.3) & (regular < 0.42)) | ((regular > 0.6) & (regular < 0.9)))]
    bursty = np.sort(np.concatenate([regular[::5], regular[::5] + 1e-4]))  # 100 Hz pairs
    return {
        100: (100.0, np.arange(1, 251) * 0.01),
        250: (250.0, np.arange(1, 626) * 0.004),
        1000: (1000.0, np.arange(1, 2501) * 0.001),
        "jitter": (500.0, jitter[jitter <= 2.5]),
        "stalls": (500.0, stalls),
        "bursts": (500.0, bursty),
    }


def _run_schedule(dmp, kinematics, rate_hz, ticks):
    w = World(dmp, kinematics, hand=reach(), rate_hz=rate_hz)
    w.advance(0.05)
    assert w.start()[0]  # at 0.05 s in every run
    reached = None
    for t in ticks:
        if t <= 0.05:
            continue
        w.tick(float(t))
        if reached is None and w.c.state is State.REACHED:
            reached = float(t)
    return w, reached


def test_the_motion_takes_the_clock_time_whatever_the_loop_rate_jitter_or_stalls(
    dmp, kinematics
):
    """The same hand stream, the loop at 100, 250, 500, 1000 Hz, with jitter (periods of 1.5 to
    3 ms: 11 % slow on average), with stalls (0.12 s and 0.3 s without a tick) and in bursts:
    at every tick the Cartesian setpoint is the 500 Hz run's at that time within 1 mm and the
    joint setpoints within the angle that moves the tool 1 mm (1 mm / 0.97 m lever); the motion
    is reached at the 500 Hz run's time within one period of the run (or at its first tick
    after it). Every run's setpoints respect the joint limits judged on their stamps.

    A loop that advances the motion by the nominal period per tick when the tick is within 50 %
    of it, and by at most 5 periods otherwise, fails this: with the jitter every period is
    within 50 % of 2 ms, so its motion runs 11 % slow (55 ms behind after 0.5 s, centimetres
    at the reach's 0.3-0.5 m/s), and the stalls leave it 0.11 s and 0.29 s behind."""
    reference, reached_ref = _run_schedule(dmp, kinematics, 500.0, np.arange(1, 1251) * PERIOD_S)
    t_ref = np.array([s.stamp for s in reference.setpoints])
    x_ref = np.array([s.position for s in reference.setpoints])
    q_ref = np.array([s.positions for s in reference.setpoints])
    assert reached_ref is not None
    report = {}
    for name, (rate, ticks) in _schedules(np.random.default_rng(3)).items():
        w, reached = _run_schedule(dmp, kinematics, rate, ticks)
        t = np.array([s.stamp for s in w.setpoints])
        inside = (t >= t_ref[0]) & (t <= t_ref[-1])
        x = np.array([s.position for s in w.setpoints])[inside]
        q = np.array([s.positions for s in w.setpoints])[inside]
        # the 500 Hz path between its samples: linear interpolation errs by at most
        # a dt^2 / 8 (tool acceleration under 10 m/s^2: 5 um), joints alike
        x_at = np.column_stack([np.interp(t[inside], t_ref, x_ref[:, j]) for j in range(3)])
        q_at = np.column_stack([np.interp(t[inside], t_ref, q_ref[:, j]) for j in range(7)])
        dx = float(np.linalg.norm(x - x_at, axis=1).max())
        dq = float(np.abs(q - q_at).max())
        report[name] = (dx, dq, reached)
        assert dx <= TOOL_TOLERANCE_M, report
        assert dq <= JOINT_TOLERANCE_RAD, report
        first_tick_after = ticks[np.searchsorted(ticks, reached_ref - 1e-9)]
        assert reached is not None and (
            abs(reached - reached_ref) <= 1.0 / rate + 1e-9 or reached == first_tick_after
        ), report
        _within_limits(kinematics, w.setpoints)
        late = int(np.count_nonzero(np.diff(ticks[ticks > 0.05]) > 1.5 / rate))
        assert w.c.counters["late_cycles"] == late  # counted,
        assert not [e for e in w.c.drain_events() if "late" in e.text]  # not logged


def test_the_envelope_keeps_every_limit_on_the_stamps_of_irregular_periods(kinematics):
    """Targets jumping about the joint range, filtered at random periods of 0.2 to 20 ms:
    every setpoint's first and second divided differences on its stamps are within the speed
    and acceleration limits, and a target that moves within the limits is reached."""
    rng = np.random.default_rng(5)
    envelope = SafetyEnvelope(kinematics, SafetyLimits.from_kinematics(kinematics), PERIOD_S)
    q0 = kinematics.ready_posture()
    envelope.reset(q0)
    t, stamps, setpoints = 0.0, [0.0], [q0]
    for k in range(1500):
        dt = float(rng.uniform(0.0002, 0.02))
        t += dt
        if k % 100 < 60:  # a slow sinusoid about the ready posture
            target = q0 + 0.3 * np.sin(2.0 * t) * np.array([1, 0.5, 1, 0.5, 1, 1, 1])
        else:
            target = rng.uniform(kinematics.lower, kinematics.upper)
        q = envelope.filter(target, dt) if k % 50 else envelope.stop(dt)
        stamps.append(t)
        setpoints.append(q)

    class _Setpoint:
        def __init__(self, stamp, positions):
            self.stamp, self.positions = stamp, positions

    _within_limits(kinematics, [_Setpoint(s, q) for s, q in zip(stamps, setpoints, strict=True)])


# ---------------------------------------------------------------------------------- preview
def _preview_run(dmp, kinematics, hand, limits=None):
    w = World(dmp, kinematics, hand=hand, limits=limits, preview_s=0.2, preview_step_s=0.05)
    w.advance(0.05)
    assert w.start()[0]
    w.run(1.5)
    return w


def test_the_preview_is_where_the_controller_sends_the_arm_if_no_new_hand_comes(dmp,
                                                                               kinematics):
    """With the hand still (every new sample says what the preview assumed), each setpoint's
    preview points are the setpoints the controller sends at those times: their tool within
    0.1 mm (the preview's IK takes one iteration over a 50 ms step from the loop's solution
    moved on by the path's slope, which leaves the path's curvature, under 0.1 mm, where the
    loop takes one per 2 ms: PREVIEW_IK_ITERATIONS). The points lie every
    50 ms of the motion's time, in (stamp, stamp + 0.225 s], and respect the envelope's joint
    range and speed limit from one point to the next. There are preview_s / preview_step_s of
    them when computed (the first half a step to a step and a half ahead), fewer as the ticks
    until the next refresh (30 ms) pass them."""
    w = _preview_run(dmp, kinematics, still())
    stamps = np.array([s.stamp for s in w.setpoints])
    tool = np.array([s.position for s in w.setpoints])
    limits = w.c.envelope.limits
    compared = 0
    for s in w.setpoints[:-100]:  # each preview ends before the run does
        assert 3 <= len(s.preview_stamps) <= 4
        ahead = s.preview_stamps - s.stamp
        assert np.all(ahead > 0.0) and np.all(ahead <= 0.2 + 0.025 + 1e-9)
        on_grid = (s.preview_stamps - w.c.motion.start_s) / 0.05
        np.testing.assert_allclose(on_grid, np.round(on_grid), atol=1e-6)
        # speeds from point to point, and from the setpoint to a first point at least half a
        # step ahead (nearer ones are reused from a preview computed from an older setpoint)
        fresh = ahead[0] >= 0.025 - 1e-9
        q = np.vstack([s.positions, s.preview_positions]) if fresh else s.preview_positions
        times = np.concatenate([[s.stamp], s.preview_stamps]) if fresh else s.preview_stamps
        speed = np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
        assert np.all(speed <= limits.velocity * (1 + 1e-9))
        assert np.all(s.preview_positions >= limits.lower + limits.joint_margin - 1e-12)
        assert np.all(s.preview_positions <= limits.upper - limits.joint_margin + 1e-12)
        for t, qp in zip(s.preview_stamps, s.preview_positions, strict=True):
            j = int(np.argmin(np.abs(stamps - t)))
            assert abs(stamps[j] - t) < 1e-9
            assert np.linalg.norm(kinematics.forward(qp)[:3, 3] - tool[j]) <= 1e-4
            compared += 1
    assert compared > 2000 and w.c.preview_cuts == 0


def test_a_preview_stops_where_a_limit_would_be_crossed(dmp, kinematics):
    """A joint range that the motion runs into (A2's upper limit 0.05 rad inside the largest
    A2 of the free run): previews are cut before the point that would leave the range less
    the envelope's margin, so none goes where the envelope would not send the arm."""
    free = _preview_run(dmp, kinematics, still())
    reach_a2 = max(float(s.positions[1]) for s in free.setpoints)
    upper = kinematics.upper.copy()
    upper[1] = reach_a2 - 0.05
    limits = SafetyLimits.from_kinematics(kinematics, upper=upper)
    w = _preview_run(dmp, kinematics, still(), limits)
    assert w.c.preview_cuts > 0
    previews = [s.preview_positions for s in w.setpoints if len(s.preview_positions)]
    assert previews
    for positions in previews:
        assert np.all(positions[:, 1] <= upper[1] - limits.joint_margin + 1e-12)


def test_no_preview_while_braking_or_when_it_is_off(dmp, kinematics):
    """The preview is the motion's: none while the envelope brakes (the hand went silent), none
    with preview_s 0 (the default of the library's controller)."""
    w = World(dmp, kinematics, preview_s=0.2)
    w.advance(0.05)
    assert w.start()[0]
    w.run(0.3)
    assert len(w.setpoints[-1].preview_stamps) > 0
    w.hand_on = False
    w.run(0.8)  # goal_timeout_s 0.5: holding
    assert w.c.state is State.HOLDING
    assert len(w.setpoints[-1].preview_stamps) == 0
    off = World(dmp, kinematics)
    off.advance(0.05)
    assert off.start()[0]
    off.run(0.3)
    assert all(len(s.preview_stamps) == 0 for s in off.setpoints)


@pytest.mark.parametrize("changes, word", [
    ({"preview_s": -0.1}, "preview_s"),
    ({"preview_s": 10.0}, "preview_s"),
    ({"preview_step_s": 0.0}, "preview_step_s"),
])  # fmt: skip
def test_bad_preview_settings_are_refused_by_name(changes, word):
    with pytest.raises(ValueError, match=word):
        ControllerConfig(**changes)
