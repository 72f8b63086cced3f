"""A stalled control loop against the mock arm, ROS-free (:mod:`dmp_handover.benchmarks.stalls`).

The live graph's control process is sometimes not run for 80-170 ms. The arm should not notice:
with dmp_node's preview the driver goes on along the motion the controller would have sent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dmp_handover.benchmarks.stalls import (
    DRIVER_CYCLE_S,
    HOLD_S,
    closed_loop,
    deviation,
    format_stall_table,
    reach_hand,
    stall_table,
)
from dmp_handover.control import ControllerConfig
from dmp_handover.kinematics import LwrKinematics
from dmp_handover.kinematics.mock_lwr import JointCommand

STALL_S = 0.15
STALLS = [(0.3, STALL_S), (0.6, STALL_S)]  # mid-reach and on the approach
PREVIEW_STEP_S = ControllerConfig.preview_step_s  # the controller's default
BANDWIDTH_HZ = 10.0  # the mock arm's joint response (lwr_driver's default)


@pytest.fixture(scope="module")
def kinematics() -> LwrKinematics:
    return LwrKinematics()


@pytest.fixture(scope="module")
def dmp(reach_dmp):
    """The 1 s minimum-jerk reach DMP of the controller's tests (conftest ``reach_dmp``)."""
    return reach_dmp


def _still(t: float) -> np.ndarray:
    return np.array([0.6, 0.05, -0.3])


def test_a_stalled_loop_leaves_the_arm_on_its_path_with_the_preview(dmp, kinematics):
    """Two stalls of 0.15 s, the hand still (what the preview assumes): with the preview the
    tool stays within the error of following the preview's chords (50 ms), a a_max dt^2 / 8 off
    the path plus the lag of the arm's 10 Hz response to their corners (a velocity step of
    a_max dt, a lag of that over omega), a_max the tool's largest acceleration during the
    stalls in the run without them; without a preview the arm stops after the 10 ms hold,
    and falls behind by at least half what the tool travels in the rest of the stall."""
    reference = closed_loop(dmp, kinematics, _still, 1.6, preview_s=0.2)
    velocity = np.gradient(reference.tool, DRIVER_CYCLE_S, axis=0)
    acceleration = np.gradient(velocity, DRIVER_CYCLE_S, axis=0)
    followed = np.zeros(len(reference.times), dtype=bool)  # where the arm follows a preview
    for start, length in STALLS:
        followed |= (reference.times > start) & (reference.times <= start + length)
    a_max = float(np.linalg.norm(acceleration[followed], axis=1).max())
    omega = 2.0 * math.pi * BANDWIDTH_HZ
    bound = a_max * PREVIEW_STEP_S**2 / 8.0 + a_max * PREVIEW_STEP_S / omega
    stalled = closed_loop(dmp, kinematics, _still, 1.6, STALLS, preview_s=0.2)
    assert stalled.ticks < reference.ticks - 140  # 2 x 75 ticks did not run
    assert deviation(stalled, reference).max() <= bound

    held_reference = closed_loop(dmp, kinematics, _still, 1.6)
    held = closed_loop(dmp, kinematics, _still, 1.6, STALLS)
    gap = deviation(held, held_reference)
    for start, length in STALLS:
        i = round(start / DRIVER_CYCLE_S)
        speed = float(np.linalg.norm(np.gradient(held_reference.tool, DRIVER_CYCLE_S,
                                                 axis=0)[i]))  # fmt: skip
        during = (held.times > start) & (held.times <= start + length)
        assert gap[during].max() >= 0.5 * speed * (length - HOLD_S)
    assert gap.max() > 10 * bound


def test_the_stall_table_reports_each_stall_and_preview(dmp, kinematics):
    """The benchmark's table: a row per preview and stall length, the deviations in mm."""
    rows = stall_table(dmp, kinematics, reach_hand(), 1.2, [0.1], [0.4], [0.0, 0.2])
    assert [(r["preview_s"], r["stall_s"]) for r in rows] == [(0.0, 0.1), (0.2, 0.1)]
    assert rows[1]["max_mm"] < rows[0]["max_mm"]
    assert rows[0]["points"] == 0.0 and rows[1]["points"] > 0.0
    table = format_stall_table(rows)
    assert table.count("\n") == 3 and "| 0.2 | 0.1 |" in table


def test_a_preview_needs_a_state_setpoint_with_a_hold():
    with pytest.raises(ValueError, match="with_preview"):
        JointCommand.setpoint(np.zeros(7)).with_preview([10], np.zeros((1, 7)))


def test_the_stress_monitor_flags_a_preview_beyond_a_limit(kinematics):
    """The robustness tests' monitor judges each setpoint's preview too: a preview within the
    limits passes, one whose segment outruns a joint's speed limit, leaves the joint range or
    goes back in time is counted, by kind."""
    from dmp_handover.safety import SafetyLimits
    from dmp_handover.testing.stress import SetpointMonitor

    limits = SafetyLimits.from_kinematics(kinematics)
    monitor = SetpointMonitor(kinematics, limits, 0.002)
    q = kinematics.ready_posture()
    step = np.zeros(7)
    step[1] = 0.9 * limits.velocity[1] * 0.05  # 90 % of A2's speed limit over 50 ms
    good = [(50_000_000, q + step), (100_000_000, q + 2 * step)]
    assert monitor.check_preview(good) and monitor.violations == 0
    assert not monitor.check_preview([(50_000_000, q + step), (60_000_000, q + 2 * step)])
    assert monitor.kinds["preview_joint_speed"] == 1
    outside = q.copy()
    outside[0] = limits.upper[0] + 0.1
    assert not monitor.check_preview([(50_000_000, outside)])
    assert monitor.kinds["preview_joint_range"] == 1
    assert not monitor.check_preview([(50_000_000, q), (50_000_000, q)])
    assert monitor.kinds["preview_time"] == 1
