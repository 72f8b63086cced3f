"""Faults: the driver restarting or its feedback lost mid-motion, the skeleton lost
mid-motion, simulated time jumping back, SIGINT to the installed executables, and a short run
of the adversarial stress script.

The graph (``dmp_handover/data/graph.yaml`` parameters) runs in one process on a ``/clock`` the test
advances by one control period per step, every callback run before the next step
(``dmp_handover.testing.stress.SimGraph``): nothing depends on the machine's speed. Every joint
setpoint goes through ``SetpointMonitor`` (robot model and ``config/safety.yaml``): joint range,
speed and acceleration limits on the finite differences, workspace, tool speed, and no jump
away from the measured posture.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dmp_handover.nodes.dmp_node import State
from dmp_handover.testing import stress

pytestmark = pytest.mark.ros





PERIOD_S = stress.PERIOD_NS * 1e-9
HAND = np.array([0.55, 0.15, -0.3])  # a handover target in lwr_base (workspace, reachable)
#: Convergence of the arm on a still hand: the DMP (tau 0.69 s) has converged to well under a
#: millimetre 1.5 s after its start; 5 mm leaves room for the IK's 1 mm tolerance.
REACHED_M = 0.005
HANG_GUARD_S = 60.0  # only to fail instead of hanging (start-up on two busy cores)


@pytest.fixture
def sim():
    graphs = []

    def make(nodes=("dmp_node", "lwr_driver"), direct=True, **dmp_params):
        graph = stress.SimGraph(nodes=nodes, direct=direct,
                                overrides={"dmp_node": {"auto_start": False, **dmp_params}})
        graphs.append(graph)
        return graph

    yield make
    for graph in graphs:
        graph.close()


def _hand(position):
    return lambda g: g.send_hand(position)


def _assert_clean(g) -> None:
    m = g.monitor
    assert m.checked > 0
    assert m.violations == 0, m.messages
    assert m.jumps == 0, m.messages
    assert not g.exceptions


def _brake_bound_s(g, velocity: np.ndarray) -> float:
    """Longest the envelope's brake takes from the joint velocity ``velocity`` (rad/s):
    T = max_i |dq_i| / a_max,i (safety.SafetyEnvelope.stop), rounded up to whole periods."""
    T = float(np.max(np.abs(velocity) / g.monitor.limits.acceleration))
    return np.ceil(T / PERIOD_S) * PERIOD_S


@pytest.mark.parametrize("fault", ["restart_where_it_stopped", "restart_elsewhere",
                                   "restart_next_to_the_setpoint", "feedback_lost",
                                   "frozen_then_late_state"])  # fmt: skip
def test_driver_fault_mid_motion_holds_then_continues_from_the_measured_posture(sim, fault):
    """joint_states stop mid-motion (the driver dies, freezes, or only its feedback is lost):
    the arm brakes to rest and nothing more is sent; when they come back the setpoints start
    from the measured posture (the restarted driver's, wherever that is) and the motion goes on
    to the hand. A state from before the fault delivered late (what a frozen driver's middleware
    sends when it runs again) is not taken for the posture now."""
    g = sim()
    send = _hand(HAND)
    g.run(0.02, send)
    assert g.dmp_start()[0]
    g.run(0.25, send)
    velocity = g.setpoint_velocities[-1]
    assert np.max(np.abs(velocity)) > 0.3  # rad/s: the arm is moving
    fault_ns, count = g.now_ns, len(g.setpoints)
    down_s = 0.8
    posture = None
    if fault == "feedback_lost":
        g.mute_joint_feedback(True)
        g.run(down_s, send)
        g.mute_joint_feedback(False)
    elif fault == "frozen_then_late_state":
        before_ns, before_q = g.now_ns, g.measured_q.copy()
        g.freeze_driver(True)
        g.run(down_s, send)
        g.send_joint_state(stress.JOINT_NAMES, before_q, stamp_ns=before_ns)
        g.freeze_driver(False)
    elif fault == "restart_next_to_the_setpoint":
        # back a third of a period at full speed from the setpoint held (as a state a little
        # old, or a driver's tracking error): not elsewhere, the stream goes on from the setpoint
        g.stop_driver()
        g.run(down_s, send)
        offset = g.kinematics.velocity_limit * PERIOD_S / 3
        g.start_driver(g.setpoints[-1][1] + offset)
    else:
        posture = g.measured_q.copy() if fault == "restart_where_it_stopped" else \
            g.kinematics.ready_posture()
        g.restart_driver(down_s, posture, send)
    assert g.dmp_node.state is State.HOLDING
    # Stale after joint_state_timeout_s (0.2 s), then the brake; after it nothing is published.
    quiet_from_ns = fault_ns + round((0.2 + _brake_bound_s(g, velocity) + 2 * PERIOD_S) * 1e9)
    assert quiet_from_ns < g.now_ns
    during = [(t, q) for t, q in g.setpoints[count:]]
    assert during and all(t <= quiet_from_ns for t, _ in during)
    assert np.all(g.setpoint_velocities[len(g.setpoints) - 1] == 0.0)  # it ended at rest

    count, rebases = len(g.setpoints), g.monitor.rebases
    g.run(1.5, send)
    assert g.dmp_node.state is State.REACHED  # resumed, and on the still hand by now
    if posture is not None:
        # The first setpoint continues from the restarted driver's posture, at rest: one
        # period from rest moves at most a_max dt^2 / 2.
        first = g.setpoints[count][1]
        bound = g.monitor.limits.acceleration * PERIOD_S**2
        assert np.all(np.abs(first - posture) <= bound)
        assert g.monitor.rebases == rebases + 1
    elif fault in ("feedback_lost", "restart_next_to_the_setpoint"):
        # the robot at (or within a period at full speed of) the setpoint held: the stream
        # goes on from it, without a step
        held, first = g.setpoints[count - 1][1], g.setpoints[count][1]
        bound = g.monitor.limits.acceleration * PERIOD_S**2
        assert np.all(np.abs(first - held) <= bound)
        assert g.monitor.rebases == rebases
    assert np.linalg.norm(g.tool - HAND) < REACHED_M
    _assert_clean(g)


def test_skeleton_lost_mid_motion_decelerates_holds_and_resumes(sim):
    """The partner's skeleton disappears while the arm follows the moving hand: once the goal
    has been silent for goal_timeout_s the arm brakes to rest (joint steps never growing) and
    holds; when the skeleton comes back the motion resumes from the posture held, without
    restarting the setpoint stream, and reaches the hand."""
    g = sim(nodes=("skeleton_adapter", "dmp_node", "lwr_driver"), goal_timeout_s=0.1)
    velocity = np.array([0.0, -0.25, 0.0])  # m/s, the hand passing in front of the robot
    hand = {"p": HAND.copy()}
    states: list[tuple[int, State]] = []

    def moving_skeleton(g):
        hand["p"] = hand["p"] + velocity * PERIOD_S
        if g.steps % stress.SKELETON_EVERY_STEPS == 0:
            g.send_skeleton(hand["p"])
        states.append((len(g.setpoints), g.dmp_node.state))

    g.run(0.2, moving_skeleton)
    assert g.dmp_start()[0]
    g.run(0.5, moving_skeleton)
    assert g.dmp_node.state is State.RUNNING
    count, rebases = len(g.setpoints), g.monitor.rebases

    def nothing(g):
        states.append((len(g.setpoints), g.dmp_node.state))

    g.run(1.0, nothing)  # no skeleton: the adapter publishes nothing
    assert g.dmp_node.state is State.HOLDING
    # the first setpoint of HOLDING is the last of the list when the state is first seen
    braking_from = next(n for n, s in states if n >= count and s is State.HOLDING) - 1
    velocity = g.setpoint_velocities[braking_from - 1]  # the last setpoint of the motion
    assert np.max(np.abs(velocity)) > 0.05  # rad/s: it was moving when the hold began
    steps = np.abs(np.diff(g.setpoints_since(braking_from - 1), axis=0)).max(axis=1)
    # The brake decelerates at a constant rate: the joint steps never grow (rounding aside).
    assert np.all(np.diff(steps) <= 1e-12)
    stopped = int(np.argmax(steps == 0.0))  # steps[k]: from setpoint k - 1 to k of the brake
    assert steps[stopped] == 0.0 and np.all(steps[stopped:] == 0.0)  # then it holds
    assert stopped * PERIOD_S <= _brake_bound_s(g, velocity) + PERIOD_S

    hand["p"] = HAND + np.array([-0.1, 0.05, 0.05])
    velocity = np.zeros(3)
    g.run(1.5, moving_skeleton)
    assert g.dmp_node.state is State.REACHED  # resumed, and on the still hand by now
    assert g.monitor.rebases == rebases  # resumed from the setpoint held: no stream restart
    # The adapter's One Euro filter has converged on the still hand; the arm is on it.
    assert np.linalg.norm(g.tool - hand["p"]) < REACHED_M + 0.002
    _assert_clean(g)


def test_clock_jumping_back_resets_the_nodes_instead_of_integrating_a_negative_dt(sim):
    """A looping bag: simulated time jumps 3 s back mid-motion. dmp_node drops the motion
    (IDLE; its DMP integrator would raise on a negative dt), the driver resets its time base
    and holds, the adapter restarts its filter; a new motion then runs normally."""
    g = sim(nodes=("skeleton_adapter", "dmp_node", "lwr_driver"))

    def skeleton(g):
        if g.steps % stress.SKELETON_EVERY_STEPS == 0:
            g.send_skeleton(HAND)

    g.run(0.2, skeleton)
    assert g.dmp_start()[0]
    g.run(0.3, skeleton)
    last_setpoint = g.setpoints[-1][1]
    count, before_ns = len(g.setpoints), g.now_ns
    g.now_ns -= 3_000_000_000
    g.run(0.5, skeleton)
    assert g.now_ns < before_ns
    assert g.dmp_node.state is State.IDLE
    assert len(g.setpoints) == count  # IDLE: no setpoint
    # The driver did not integrate backwards: it came to rest on the last setpoint it got.
    np.testing.assert_allclose(g.measured_q, last_setpoint, atol=1e-9)
    assert g.adapter.published_count > 0
    ok, message = g.dmp_start()
    assert ok, message
    g.run(1.5, skeleton)
    assert np.linalg.norm(g.tool - HAND) < REACHED_M + 0.002
    _assert_clean(g)  # raise_exceptions: no callback raised either


def test_short_stress_run_finds_no_violation():
    """tools/stress.py, 1500 steps (3 s simulated) with seed 2: bad inputs of every kind and
    the faults at random; no limit violation, no jump, no crash, no invalid parameter taken."""
    report = stress.run_stress(seconds=HANG_GUARD_S, seed=2, max_steps=1500)
    assert report.steps == 1500, report.table()
    assert report.ok, report.table()
    assert report.messages_sent > 100
    assert report.monitor["checked"] > 200


# ---------------------------------------------------------------------------------- SIGINT
#: Fast DDS shared-memory segments of a participant: removed when it closes cleanly (the port
#: files ``fastrtps_port*`` are shared by every participant of the host and stay).
_SEGMENT = re.compile(r"/dev/shm/((?:fastrtps|fast_datasharing)_(?!port)[^\s/]+)")


def _shm_segments(pid: int) -> set[str]:
    """The Fast DDS segment files process ``pid`` has mapped."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return set()
    return {name.removesuffix(" (deleted)") for name in _SEGMENT.findall(maps)}


def test_sigint_ends_every_executable_cleanly_without_leaking_shared_memory(tmp_path):
    """Each installed console script in its own process group, SIGINT to the group: exit
    status 0, no traceback, the shared-memory segments it had mapped are gone, and the recorder
    closed its bag."""
    from dmp_handover.recordings import bundled_recordings

    bin_dir = Path(sys.executable).parent
    commands = {
        "dmp_node": [], "lwr_driver": [], "skeleton_adapter": [],
        "bag_replay": ["-p", f"bag:={bundled_recordings()[0]}"],
        "robot_recorder": ["-p", f"output:={tmp_path / 'robot'}"],
    }  # fmt: skip
    missing = [name for name in commands if not (bin_dir / name).is_file()]
    assert not missing, f"console scripts not installed (pip install -e .): {missing}"
    env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    processes, logs = {}, {}
    for name, args in commands.items():
        logs[name] = tmp_path / f"{name}.log"
        with logs[name].open("w") as log:
            processes[name] = subprocess.Popen(
                [str(bin_dir / name), "--ros-args", *args], stdout=log, stderr=log, env=env,
                start_new_session=True,
            )  # fmt: skip
    segments: dict[str, set[str]] = {}
    try:
        deadline = time.monotonic() + HANG_GUARD_S
        pending = set(processes)
        while pending and time.monotonic() < deadline:
            for name in list(pending):
                assert processes[name].poll() is None, logs[name].read_text()
                # up once its constructor logged and it has a DDS participant
                if "[INFO]" in logs[name].read_text() and _shm_segments(processes[name].pid):
                    pending.discard(name)
            time.sleep(0.2)
        assert not pending, {n: logs[n].read_text() for n in pending}
        time.sleep(1.0)  # spinning (a SIGINT inside rclpy's executor constructor is not ours)
        for name, process in processes.items():
            segments[name] = _shm_segments(process.pid)
            os.killpg(process.pid, signal.SIGINT)
        codes = {name: process.wait(timeout=HANG_GUARD_S) for name, process in processes.items()}
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
    for name, code in codes.items():
        text = logs[name].read_text()
        assert code == 0, f"{name} exited {code}:\n{text}"
        assert "Traceback" not in text, f"{name}:\n{text}"
        assert segments[name], name
        left = {s for s in segments[name] if (Path("/dev/shm") / s).exists()}
        assert not left, f"{name} left shared memory behind: {sorted(left)}"
    assert (tmp_path / "robot" / "metadata.yaml").is_file()  # the bag was closed
