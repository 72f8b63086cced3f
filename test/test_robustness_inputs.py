"""Bad input: ``human/hand``, ``joint_states``, parameters and files.

``human/hand`` and ``joint_states`` go to the graph (``dmp_node`` and ``lwr_driver``, the
``dmp_handover/data/graph.yaml`` parameters) running in one process on a ``/clock`` the test
advances by one control period per step (``dmp_handover.testing.stress.SimGraph``): the runs
are deterministic, so "a dropped message changes nothing" is checked bit for bit against a run
without it. Every setpoint goes through ``SetpointMonitor`` (robot model, ``config/safety.yaml``).
(``body_tracking_data`` and skeleton_adapter's parameters: test_skeleton_adapter.py.)
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter

from dmp_handover import cli
from dmp_handover.dmp import DMP
from dmp_handover.nodes._runtime import run_node
from dmp_handover.nodes.dmp_node import DmpNode, State
from dmp_handover.nodes.lwr_driver import LwrDriver
from dmp_handover.resources import config_file
from dmp_handover.testing import stress

pytestmark = pytest.mark.ros





JOINTS = list(stress.JOINT_NAMES)
HAND = np.array([0.55, 0.15, -0.3])  # a handover target in lwr_base (workspace, reachable)
#: The DMP (tau 0.69 s) has converged to well under a millimetre 1.5 s after its start; 5 mm
#: leaves room for the IK's 1 mm tolerance.
REACHED_M = 0.005
MOTION_STEPS = 300  # 0.6 s of motion: the arm accelerates and moves fast


def _graph(**dmp_params):
    return stress.SimGraph(overrides={"dmp_node": {"auto_start": False, **dmp_params}},
                           direct=True)


def _assert_clean(g) -> None:
    m = g.monitor
    assert m.checked > 0
    assert m.violations == 0, m.messages
    assert m.jumps == 0, m.messages
    assert not g.exceptions


def _motion(g, extra=None, steps: int = MOTION_STEPS, hand=HAND) -> np.ndarray:
    """A motion toward ``hand``; ``extra(g)`` publishes more before each step's good hand."""

    def before(g):
        if extra is not None:
            extra(g)
        g.send_hand(hand)

    g.run(0.02, before)
    ok, message = g.dmp_start()
    assert ok, message
    g.step(steps, before)
    return g.setpoints_since(0)


@pytest.fixture(scope="module")
def clean_trace():
    """The setpoints of a motion with nothing but the good hand (the reference)."""
    with _graph() as g:
        trace = _motion(g)
        _assert_clean(g)
    assert len(trace) == MOTION_STEPS
    return trace


# ---------------------------------------------------------------------------------- human/hand
def _bad_hands(g):
    for axis in range(3):
        for value in (math.nan, math.inf, -math.inf):
            p = HAND.copy()
            p[axis] = value
            g.send_hand(p)
    g.send_hand(HAND + 0.2, frame="depth_camera_link")
    g.send_hand(HAND - 0.2, frame="")


def test_non_finite_hands_and_foreign_or_empty_frames_are_dropped(clean_trace):
    """NaN or inf in any coordinate, a frame other than lwr_base, an empty frame_id: dropped
    before they touch anything, so the motion is bit for bit the one without them."""
    with _graph() as g:
        trace = _motion(g, _bad_hands)
        _assert_clean(g)
    np.testing.assert_array_equal(trace, clean_trace)


def test_absurd_hand_positions_keep_the_arm_in_its_limits_and_workspace():
    """A hand at 1e6 m (any signs) every 20 ms of a motion: the goal is clamped into the
    workspace, every setpoint stays within the limits; once they stop the arm reaches the
    hand."""
    rng = np.random.default_rng(0)

    def absurd(g):
        if g.steps % 10 == 0:
            g.send_hand(rng.choice([-1.0, 1.0], size=3) * 1.0e6)

    with _graph() as g:
        _motion(g, absurd)
        assert g.dmp_node.state in (State.RUNNING, State.REACHED)  # the motion goes on
        g.run(1.0, lambda g: g.send_hand(HAND))
        assert np.linalg.norm(g.tool - HAND) < REACHED_M
        _assert_clean(g)


def test_stamps_out_of_order_or_far_in_the_future_leave_the_goal_velocity_bounded():
    """One message in five of a hand moving at 0.2 m/s has a stamp 0.5 s old or 1e6 s ahead.

    The goal-velocity estimate (eq 11) is a low-passed difference quotient that restarts at
    zero when time goes back; along a straight line at speed v every quotient is v (two good
    samples), 0 (a restart) or |dg| / dt with dt >= 0.5 s (after an odd stamp): the estimate,
    a convex combination of them, never exceeds v. Between the odd stamps it recovers toward v:
    at least three quotients of good samples 2 ms apart, with the 5 Hz cut-off (time constant
    32 ms) 1 - exp(-6 ms / 32 ms) = 17 % of v. The motion runs on and reaches the hand once it
    stops.
    """
    speed = 0.2
    direction = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2.0)
    estimates = []

    def moving(g):
        t = (g.now_ns - stress.START_NS) * 1e-9
        p = HAND + direction * speed * min(t, 1.0)
        if g.steps % 5 == 0:
            odd = -0.5e9 if g.steps % 10 == 0 else 1.0e15
            g.send_hand(p, stamp_ns=g.now_ns + round(odd))
        else:
            g.send_hand(p)
        estimates.append(float(np.linalg.norm(g.dmp_node.controller.goal_velocity)))

    with _graph() as g:
        g.run(0.02, moving)
        assert g.dmp_start()[0]
        g.run(1.2, moving)
        assert g.dmp_node.state in (State.RUNNING, State.REACHED)  # the motion goes on
        assert max(estimates) <= speed * (1.0 + 1e-9)
        assert max(estimates) > 0.1 * speed  # the estimate does work between the odd stamps
        g.run(0.8, moving)  # the hand stopped at 1.0 s
        assert np.linalg.norm(g.tool - (HAND + direction * speed)) < REACHED_M
        _assert_clean(g)


def test_a_5_khz_burst_is_absorbed_one_setpoint_per_control_cycle():
    """Ten hand messages per 2 ms period (5 kHz) for a whole motion: each control cycle still
    publishes exactly one setpoint, one period after the previous, within the limits, and the
    arm reaches the hand (the burst's 0.5 mm noise averages out in the DMP)."""
    rng = np.random.default_rng(1)

    def burst(g):
        for i in range(9):  # the tenth is _motion's own message
            g.send_hand(HAND + rng.normal(scale=5e-4, size=3),
                        stamp_ns=g.now_ns - stress.PERIOD_NS + (i + 1) * 200_000)  # fmt: skip

    with _graph() as g:
        count = len(g.setpoints)
        _motion(g, burst, steps=400)
        stamps = np.array([t for t, _ in g.setpoints[count:]])
        assert len(stamps) == 400
        assert np.all(np.diff(stamps) == stress.PERIOD_NS)
        g.run(0.6, lambda g: g.send_hand(HAND))
        assert np.linalg.norm(g.tool - HAND) < REACHED_M
        _assert_clean(g)


def test_a_hand_teleporting_a_metre_is_followed_within_the_tool_speed_limit():
    """The hand jumps 1 m (a tracking glitch, or the partner swapped) mid-motion and stays:
    the arm goes there at no more than max_tool_speed (1 m/s, config/safety.yaml) and arrives.
    """
    start, there = np.array([0.5, -0.5, -0.25]), np.array([0.5, 0.5, -0.25])
    assert np.linalg.norm(there - start) == pytest.approx(1.0)
    with _graph() as g:
        _motion(g, steps=150, hand=start)
        g.run(1.8, lambda g: g.send_hand(there))
        assert np.linalg.norm(g.tool - there) < REACHED_M
        # it moved fast (the tool-speed limit shaped the move), never beyond the limit
        assert g.monitor.peak["tool_speed"] > 0.8
        _assert_clean(g)


# ---------------------------------------------------------------------------------- joint_states
def test_bad_joint_states_are_dropped_and_change_nothing(clean_trace):
    """A joint missing, wrong names, NaN, inf, fewer positions than names, an empty message:
    dropped, so the motion is bit for bit the one without them. A valid state with the joints
    in another order (the last measured one, permuted) is read by name and changes nothing
    either."""

    def bad_joints(g):
        q = list(g.measured_q)
        g.send_joint_state(JOINTS[:3] + JOINTS[4:], q[:3] + q[4:])
        g.send_joint_state([f"joint_{i}" for i in range(1, 8)], q)
        g.send_joint_state(JOINTS, [*q[:2], math.nan, *q[3:]])
        g.send_joint_state(JOINTS, [*q[:5], math.inf, *q[6:]])
        g.send_joint_state(JOINTS, q[:6])
        g.send_joint_state([], [])
        g.send_joint_state(JOINTS[::-1], q[::-1])

    with _graph() as g:
        trace = _motion(g, bad_joints)
        _assert_clean(g)
    np.testing.assert_array_equal(trace, clean_trace)


def test_stale_joint_states_refuse_a_start_and_stop_the_motion_saying_so(capfd):
    """No joint_states for longer than joint_state_timeout_s (0.2 s): no motion is started
    (the reply says why); a running motion brakes to rest, nothing more is published, and the
    log says so."""
    with _graph() as g:
        g.run(0.02, lambda g: g.send_hand(HAND))
        g.mute_joint_feedback(True)
        g.run(0.3, lambda g: g.send_hand(HAND))
        ok, message = g.dmp_start()
        assert not ok and "joint_states" in message
        g.mute_joint_feedback(False)
        g.run(0.02, lambda g: g.send_hand(HAND))
        assert g.dmp_start()[0]
        g.run(0.2, lambda g: g.send_hand(HAND))
        g.mute_joint_feedback(True)
        capfd.readouterr()
        g.run(0.5, lambda g: g.send_hand(HAND))
        count = len(g.setpoints)
        g.run(0.2, lambda g: g.send_hand(HAND))
        assert len(g.setpoints) == count  # no more setpoints: stop commanding motion
        assert np.all(g.setpoint_velocities[-1] == 0.0)  # the last one at rest
        assert g.dmp_node.state is State.HOLDING
        _assert_clean(g)
    assert "joint_states stale" in capfd.readouterr().err


# ---------------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("K", math.nan, "out of range"), ("K", 1.0e9, "out of range"),
        ("D", -1.0, "out of range"), ("alpha", 0.0, "out of range"),
        ("mu", 3.0, "out of range"), ("sigma", 0.0, "out of range"),
        ("kv", -1.0, "out of range"), ("goal_timeout_s", 0.0, "out of range"),
        ("joint_state_timeout_s", 20.0, "out of range"), ("onset_speed_mps", 0.0, "out of range"),
        ("onset_duration_s", -1.0, "out of range"), ("orientation", "sideways", "orientation"),
        ("rate_hz", 100.0, "read-only"), ("base_frame", "world", "read-only"),
        ("safety.max_tool_speed", 3.0, "read-only"), ("safety.workspace_max", [9.0] * 3,
                                                     "read-only"),
        ("K", "stiff", "type"), ("auto_start", "yes", "type"), ("K", 200, "type"),
    ],
)  # fmt: skip
def test_dmp_node_refuses_bad_parameters_with_a_reason_and_keeps_its_values(
    ros_context, name, value, reason
):
    node = DmpNode(context=ros_context)
    try:
        old, dmp = node.get_parameter(name).value, node.dmp
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful
        assert reason in result.reason, result.reason
        assert node.get_parameter(name).value == old
        assert node.dmp is dmp
    finally:
        node.destroy_node()


def test_dmp_node_applies_a_batch_of_parameters_all_or_nothing(ros_context):
    node = DmpNode(context=ros_context)
    try:
        K, dmp = node.get_parameter("K").value, node.dmp
        result = node.set_parameters_atomically(
            [Parameter("K", value=K + 50.0), Parameter("sigma", value=0.0)]
        )
        assert not result.successful and "sigma" in result.reason
        assert node.get_parameter("K").value == K and node.dmp is dmp
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("bandwidth_hz", 0.0, "out of range"), ("bandwidth_hz", math.nan, "out of range"),
        ("bandwidth_hz", 1.0e3, "out of range"), ("damping_ratio", 6.0, "out of range"),
        ("max_catch_up_s", 0.0, "out of range"), ("frame_id", "/", "frame_id"),
        ("velocity_feedforward", "yes", "type"), ("acceleration_scale", 3.0, "read-only"),
        ("initial_posture", [0.0] * 7, "read-only"), ("tool_offset", [0.0, 0.0, 0.2],
                                                      "read-only"),
    ],
)  # fmt: skip
def test_lwr_driver_refuses_bad_parameters_with_a_reason_and_keeps_its_values(
    ros_context, name, value, reason
):
    driver = LwrDriver(context=ros_context)
    try:
        old = driver.get_parameter(name).value
        response = (driver.dynamics.bandwidth_hz, driver.dynamics.damping_ratio)
        result = driver.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful
        assert reason in result.reason, result.reason
        assert driver.get_parameter(name).value == old
        assert (driver.dynamics.bandwidth_hz, driver.dynamics.damping_ratio) == response
        assert driver.pose_publisher is not None and driver._pose.header.frame_id == "lwr_base"
    finally:
        driver.destroy_node()


# ---------------------------------------------------------------------------------- files
@pytest.fixture(scope="module")
def bad_dmp_files(tmp_path_factory) -> dict[str, Path]:
    """DMP files that must be refused: garbage bytes, cut YAML, not a DMP, NaN weights, 1-D."""
    directory = tmp_path_factory.mktemp("dmp_files")
    text = config_file("dmp_default.yaml").read_text()
    files = {name: directory / f"{name}.yaml" for name in
             ("binary", "truncated", "not_a_dmp", "nan_weights", "one_dimensional")}  # fmt: skip
    files["binary"].write_bytes(bytes(range(128, 256)) * 4)
    files["truncated"].write_text(text[: len(text) // 2])
    files["not_a_dmp"].write_text("just: a mapping\n")
    data = yaml.safe_load(text)
    data["weights"][1][7] = float("nan")
    files["nan_weights"].write_text(yaml.safe_dump(data))
    t = np.linspace(0.0, 1.0, 101)
    DMP.learn(t, t**2, n_basis=10).save(files["one_dimensional"])
    files["directory"] = directory
    files["missing"] = directory / "missing.yaml"
    return files


BAD_DMP_FILES = ("binary", "truncated", "not_a_dmp", "nan_weights", "one_dimensional",
                 "directory", "missing")  # fmt: skip


@pytest.mark.parametrize("kind", BAD_DMP_FILES)
def test_dmp_node_with_a_bad_dmp_file_exits_2_with_one_line_naming_it(bad_dmp_files, kind,
                                                                       capsys):  # fmt: skip
    path = bad_dmp_files[kind]
    status = run_node(DmpNode, ["dmp_node", "--ros-args", "-p", f"dmp_file:={path}"])
    assert status == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(errors) == 1 and str(path) in errors[0], errors


@pytest.mark.parametrize("kind", BAD_DMP_FILES)
def test_a_bad_dmp_file_at_run_time_is_refused_and_the_old_dmp_kept(ros_context, bad_dmp_files,
                                                                    kind):  # fmt: skip
    node = DmpNode(context=ros_context)
    try:
        dmp = node.dmp
        path = str(bad_dmp_files[kind])
        result = node.set_parameters([Parameter("dmp_file", value=path)])[0]
        assert not result.successful and path in result.reason and "\n" not in result.reason
        assert node.dmp is dmp and node.get_parameter("dmp_file").value == ""
        good = str(config_file("dmp_default.yaml"))
        assert node.set_parameters([Parameter("dmp_file", value=good)])[0].successful
    finally:
        node.destroy_node()


@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory) -> dict[str, Path]:
    """Copies of a bundled recording: cut in half, a required topic removed, a corrupt chunk."""
    from dmp_handover.recordings import RecordingWriter, bundled_recordings, iter_raw_messages
    from dmp_handover.recordings.bag import read_topics

    source = Path(bundled_recordings()[0])
    directory = tmp_path_factory.mktemp("bags")
    bags = {}
    for kind in ("truncated", "corrupt_chunk"):
        bags[kind] = directory / kind
        shutil.copytree(source, bags[kind])
        (mcap,) = bags[kind].glob("*.mcap")
        data = bytearray(mcap.read_bytes())
        if kind == "truncated":
            data = data[: len(data) // 2]
        else:
            data[len(data) // 3 : len(data) // 3 + 4000] = bytes(4000)
        mcap.write_bytes(bytes(data))
    bags["missing_topic"] = directory / "missing_topic"
    dropped = "/mocap/receiver/hand"
    with RecordingWriter(bags["missing_topic"]) as writer:
        for topic, msgtype in read_topics(source).items():
            if topic != dropped:
                writer.add_connection(topic, msgtype)
        for raw in iter_raw_messages(source):
            if raw.topic != dropped:
                writer.write(raw.topic, raw.timestamp_ns, raw.data)
    return bags


@pytest.mark.parametrize("kind", ["truncated", "missing_topic", "corrupt_chunk"])
@pytest.mark.parametrize("command", ["learn", "evaluate", "evaluate --demo", "demo --bag"])
def test_commands_given_a_bad_bag_exit_2_with_one_line_naming_it(bad_bags, tmp_path, kind,
                                                                 command, capsys):  # fmt: skip
    bag = bad_bags[kind]
    argv = [*command.split(), str(bag), "--out", str(tmp_path / "out")]
    if command == "learn":
        argv[-1] = str(tmp_path / "dmp.yaml")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bag) in err[0], err
    if kind == "missing_topic":
        assert "/mocap/receiver/hand" in err[0]
    assert not (tmp_path / "dmp.yaml").exists()
