"""The LWR 4+ model and its inverse kinematics (dmp_handover.kinematics).

Reference numbers are the issue's (KUKA LWR 4+ kinematics and limits); the mount is the package's
(lwr_base at the receiver's shoulder, the arm hanging from it).
"""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from dmp_handover.kinematics import JOINT_NAMES, URDF_PATH, LwrKinematics

# Published LWR 4+ figures (the issue): joint origins along z, axes, limits, speeds.
ORIGINS_Z = [0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078]
AXES = [(0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1)]
RANGE_DEG = [170, 120, 170, 120, 170, 120, 170]
SPEED_DEG_S = [110, 110, 128, 128, 204, 184, 184]
SHOULDER_TO_TOOL_M = 0.4 + 0.39 + 0.078 + 0.1  # A2-A3, A3-A5, A5-flange, default tool


@pytest.fixture(scope="module")
def k() -> LwrKinematics:
    return LwrKinematics()


def _elbow_offset(k: LwrKinematics, q: np.ndarray) -> np.ndarray:
    """The elbow's offset from the shoulder-wrist line (the shoulder is the lwr_base origin)."""
    elbow = k.frame_position(q, "lwr_a3_joint")
    wrist = k.frame_position(q, "lwr_a5_joint")
    axis = wrist / np.linalg.norm(wrist)
    return elbow - (elbow @ axis) * axis


# -- the model ---------------------------------------------------------------------------------


def test_urdf_has_the_published_kinematics_and_limits():
    joints = {j.get("name"): j for j in ET.parse(URDF_PATH).getroot().iter("joint")}
    for i, name in enumerate(JOINT_NAMES):
        joint = joints[name]
        assert joint.get("type") == "revolute"
        xyz = [float(v) for v in joint.find("origin").get("xyz").split()]
        assert xyz == pytest.approx([0.0, 0.0, ORIGINS_Z[i]], abs=1e-12)
        axis = tuple(float(v) for v in joint.find("axis").get("xyz").split())
        assert axis == AXES[i]
        limit = joint.find("limit")
        assert float(limit.get("upper")) == pytest.approx(math.radians(RANGE_DEG[i]), abs=1e-12)
        assert float(limit.get("lower")) == pytest.approx(-math.radians(RANGE_DEG[i]), abs=1e-12)
        assert float(limit.get("velocity")) == pytest.approx(math.radians(SPEED_DEG_S[i]), abs=1e-9)
        assert float(limit.get("effort")) > 0
    masses = [float(m.get("value")) for m in ET.parse(URDF_PATH).getroot().iter("mass")]
    assert sum(masses) == pytest.approx(16.0)  # KUKA: 16 kg


def test_limits_and_names_exposed_in_si_units(k):
    assert k.joint_names == JOINT_NAMES
    np.testing.assert_allclose(k.upper, np.radians(RANGE_DEG))
    np.testing.assert_allclose(k.lower, -np.radians(RANGE_DEG))
    np.testing.assert_allclose(k.velocity_limit, np.radians(SPEED_DEG_S))
    assert np.all(k.acceleration_limit > 0)
    with pytest.raises(ValueError):
        k.upper[0] = 0.0  # read-only


def test_base_to_flange_is_1_1785_m_and_the_arm_hangs_from_the_shoulder(k):
    q0 = np.zeros(7)
    base = k.frame_position(q0, "lwr_link_0")
    flange = k.frame_position(q0, "lwr_flange")
    assert np.linalg.norm(flange - base) == pytest.approx(1.1785, abs=1e-12)
    # Mount: the A2 axis (the robot's shoulder) at the lwr_base origin, the arm hanging down.
    np.testing.assert_allclose(k.frame_position(q0, "lwr_a2_joint"), 0.0, atol=1e-12)
    np.testing.assert_allclose(k.forward(q0)[:3, 3], [0, 0, -SHOULDER_TO_TOOL_M], atol=1e-12)
    # Positive A2 swings the arm forward, toward the partner (+x), as a shoulder flexion.
    q = q0.copy()
    q[1] = 0.5
    tool = k.forward(q)[:3, 3]
    np.testing.assert_allclose(
        tool, SHOULDER_TO_TOOL_M * np.array([math.sin(0.5), 0, -math.cos(0.5)]), atol=1e-12
    )


def test_tool_offset_translation_matrix_and_refusals():
    q = np.array([0.3, 0.4, -0.2, -1.2, 0.5, 0.6, -0.7])
    bare = LwrKinematics(tool_offset=np.zeros(3)).forward(q)
    default = LwrKinematics().forward(q)
    # Default tool: 0.1 m along the flange z axis, same orientation.
    np.testing.assert_allclose(default[:3, 3], bare[:3, 3] + 0.1 * bare[:3, 2], atol=1e-12)
    np.testing.assert_allclose(default[:3, :3], bare[:3, :3], atol=1e-12)
    offset = np.eye(4)
    offset[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    offset[:3, 3] = [0.02, 0.0, 0.15]
    np.testing.assert_allclose(
        LwrKinematics(tool_offset=offset).forward(q), bare @ offset, atol=1e-12
    )
    for bad in ([1.0, 2.0], np.eye(3), 2 * np.eye(4), [np.nan, 0, 0]):
        with pytest.raises(ValueError, match="tool_offset"):
            LwrKinematics(tool_offset=bad)


def test_jacobian_is_the_derivative_of_forward_kinematics(k):
    rng = np.random.default_rng(3)
    q = rng.uniform(k.lower, k.upper)
    J = k.jacobian(q)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        numeric = (k.forward(q + dq)[:3, 3] - k.forward(q - dq)[:3, 3]) / (2 * h)
        # central difference: error O(h^2 * |d3p/dq3|) ~ 1e-12 m for a 1 m arm
        np.testing.assert_allclose(J[:3, i], numeric, atol=1e-8)


def test_forward_refuses_malformed_q(k):
    for bad in (np.zeros(6), [np.nan] * 7):
        with pytest.raises(ValueError, match="q"):
            k.forward(bad)


# -- orientation and postures ------------------------------------------------------------------


def test_handover_rotation_turns_the_palm_toward_the_partner(k):
    for direction in ([1, 0, 0], [1, 1, -0.5], [0.2, -1, 0.3]):
        R = k.handover_rotation(direction)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        horizontal = np.array([direction[0], direction[1], 0.0])
        np.testing.assert_allclose(R[:, 2], horizontal / np.linalg.norm(horizontal), atol=1e-12)
        assert R[2, 0] == pytest.approx(-1.0)  # tool x straight down for a horizontal palm normal
    with pytest.raises(ValueError, match="direction"):
        k.handover_rotation([0, 0, 1])


def test_ready_posture_is_a_relaxed_hand_in_front_of_the_hip(k):
    q = k.ready_posture()
    assert k.within_limits(q)
    T = k.forward(q)
    assert T[0, 3] > 0.2 and T[2, 3] < -0.4 and abs(T[1, 3]) < 0.05
    assert math.degrees(math.acos(T[0, 2])) < 5  # palm toward +x, the partner
    assert _elbow_offset(k, q)[2] < 0  # elbow down
    # It is the posture the IK settles to for its own tool position: the rest of the null space.
    solved = k.inverse(T[:3, 3], q, palm_normal=[1, 0, 0])
    np.testing.assert_allclose(solved, q, atol=1e-3)


# -- inverse kinematics ------------------------------------------------------------------------


def test_inverse_of_forward_reaches_200_random_configurations(k):
    """At least 99 % of reachable targets (from random configurations) are reached within
    1 mm: two failures in 200 at most, which a solver that fails 5 % of them passes with a
    probability of 0.2 %."""
    rng = np.random.default_rng(0)
    q_true = rng.uniform(k.lower, k.upper, size=(200, 7))
    errors = []
    for q in q_true:
        result = k.inverse_result(k.forward(q)[:3, 3], k.ready_posture())
        assert k.within_limits(result.q)
        errors.append(result.position_error_m)
    success = np.mean(np.array(errors) <= 1e-3)
    assert success >= 0.99, f"IK success {success:.3f}"


def test_inverse_with_orientation_reaches_position_and_orientation(k):
    rng = np.random.default_rng(1)
    n = 60
    position_met = both_met = 0
    for q in rng.uniform(k.lower, k.upper, size=(n, 7)):
        T = k.forward(q)
        result = k.inverse_result(T[:3, 3], k.ready_posture(), rotation=T[:3, :3])
        assert k.within_limits(result.q)
        # The pose is reachable (it came from q). The position, the first task, is always met;
        # the orientation, secondary, may stall against a joint limit now and then.
        position_met += result.position_error_m <= 1e-3
        both_met += result.position_error_m <= 1e-3 and k.orientation_error(
            result.q, T[:3, :3]
        ) < math.radians(1.0)
    assert position_met >= 0.99 * n
    assert both_met >= 0.9 * n


def test_unreachable_target_gives_the_nearest_point_with_a_flag(k):
    target = np.array([1.2, 0.3, -0.9])  # 1.53 m from the shoulder: beyond reach
    result = k.inverse_result(target, k.ready_posture(), palm_normal=[1, 0, 0])
    assert not result.reached and k.within_limits(result.q)
    # The nearest reachable point lies on the reach sphere about the shoulder (the lwr_base
    # origin) toward the target; damped LS near the stretched-arm singularity stops within a few
    # mm of it.
    expected = np.linalg.norm(target) - SHOULDER_TO_TOOL_M
    assert result.position_error_m == pytest.approx(expected, abs=3e-3)
    q = k.ready_posture()
    for _ in range(200):  # in a loop: never raises, never leaves the limits
        step = k.solve(target, q, palm_normal=[1, 0, 0], max_joint_step=k.velocity_limit * 0.01)
        assert not step.reached and k.within_limits(step.q)
        q = step.q


def test_solve_holds_the_seed_on_non_finite_requests(k):
    seed = k.ready_posture()
    for position, q_seed, normal in (
        ([np.nan, 0, 0], seed, None),
        ([0.4, 0.0, -0.4], np.full(7, np.inf), None),
        ([0.4, 0.0, -0.4], seed, [0, 0, 0]),
        ([0.4, 0.0, -0.4], seed, [np.nan, 1, 0]),
    ):
        result = k.solve(position, q_seed, palm_normal=normal)
        assert not result.reached and result.position_error_m == math.inf
        assert np.all(np.isfinite(result.q)) and k.within_limits(result.q)
    with pytest.raises(ValueError, match="position"):
        k.solve([0.4, 0.0], seed)
    with pytest.raises(ValueError, match="max_joint_step"):
        k.solve([0.4, 0.0, -0.4], seed, max_joint_step=-1.0)


def test_joint_limits_are_never_exceeded_even_when_the_target_pulls_beyond(k):
    rng = np.random.default_rng(5)
    q = k.ready_posture()
    for _ in range(300):  # targets all around, far and near, some behind: limits get hit
        target = rng.uniform([-1.0, -1.0, -1.0], [1.0, 1.0, 0.6])
        q = k.solve(target, q, iterations=3).q
        assert np.all(q >= k.lower) and np.all(q <= k.upper)


def test_step_bound_holds_and_a_jump_is_caught_up_over_calls(k):
    q = k.ready_posture()
    bound = k.velocity_limit * 0.002  # 2 ms cycle
    target = np.array([0.55, 0.15, -0.3])
    calls, reached = 0, False
    while not reached and calls < 2000:
        result = k.solve(target, q, palm_normal=[1, 0, 0], max_joint_step=bound)
        assert np.all(np.abs(result.q - q) <= bound * (1 + 1e-12))
        q, reached, calls = result.q, result.reached, calls + 1
    assert reached
    # At most full speed on the slowest-moving joint: the catch-up takes at least the joint
    # distance divided by the speed limits, in cycles.
    assert calls >= np.max(np.abs(q - k.ready_posture()) / bound) - 1


def test_smooth_cartesian_path_gives_a_continuous_joint_path(k):
    """A handover-like reach: min-jerk from the ready hand to a hand in front, 1.2 s, 500 Hz."""
    dt, duration = 0.002, 1.2
    t = np.arange(0.0, duration + dt / 2, dt)
    s = t / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    start = k.forward(k.ready_posture())[:3, 3]
    goal = np.array([0.55, 0.15, -0.3])
    path = start + blend[:, None] * (goal - start)
    path[:, 1] += 0.03 * np.sin(2 * np.pi * s)  # and a lateral wobble, as a moving partner's hand
    bound = k.velocity_limit * dt
    q = k.ready_posture()
    steps, errors = [], []
    for p in path:
        result = k.solve(p, q, palm_normal=[1, 0, 0], max_joint_step=bound)
        steps.append(np.abs(result.q - q))
        errors.append(result.position_error_m)
        q = result.q
    steps = np.array(steps)
    # No joint moves faster than its velocity limit allows...
    assert np.all(steps <= bound * (1 + 1e-12))
    # ...and the bound did not bite: the hand tracked the path (1 mm) at every sample, so the
    # joint path is continuous by itself (a jump would show as a tracking error while the bound
    # spreads it over several cycles).
    assert max(errors) <= 1e-3
    assert _elbow_offset(k, q)[2] < 0  # still elbow down at the goal


def test_elbow_down_in_the_handover_region(k):
    for x in (0.3, 0.45, 0.6):
        for y in (-0.2, 0.0, 0.2):
            for z in (-0.5, -0.4, -0.3):
                result = k.inverse_result([x, y, z], k.ready_posture(), palm_normal=[1, 0, 0])
                assert result.reached
                assert _elbow_offset(k, result.q)[2] < 0, (x, y, z, result.q)
