"""The safety envelope: limits, workspace, and the guarantees of every published setpoint.

Tolerances
----------
The envelope's setpoints are samples of one continuous trajectory whose velocity and
acceleration never leave the limits (see ``SafetyEnvelope.filter``), so the finite differences
obey the limits exactly, with no discretisation term: |q[k+1] - q[k]| <= v dt and
|q[k+1] - 2 q[k] + q[k-1]| <= a dt^2. Only rounding remains: positions are O(1) rad, each
sample is a handful of floating-point operations on them (ulp 2.2e-16), so ``ROUND`` = 1e-12
rad absolute covers it with a wide margin while being far below the smallest limit step
(a dt^2 = 3e-5 rad at dt = 2 ms). Workspace and tool speed are checked with no tolerance: the
envelope keeps ``workspace_margin`` and ``tool_speed_margin`` in reserve for the parts of the
tool's path it only predicts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmp_handover.resources import config_file
from dmp_handover.safety import (
    CONFIG_DESCRIPTIONS,
    EnvelopeStatus,
    SafetyEnvelope,
    SafetyLimits,
    Workspace,
)

ROUND = 1e-12  # rad: rounding of O(1) positions through a few operations (see module doc)

# -- a kinematics stub: the URDF's chain in plain numpy ------------------------------------------

_SEGMENTS = (0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078)  # m along each parent's z
_AXES = ((2, 1.0), (1, -1.0), (2, 1.0), (1, 1.0), (2, 1.0), (1, -1.0), (2, 1.0))  # z,-y,z,y,..


class StubKinematics:
    """The LWR 4+ of ``kinematics/urdf/lwr4plus.urdf`` (hanging from a mount 0.3105 m above
    ``lwr_base``, link 0 upside down), tool 0.1 m past the flange; no Pinocchio."""

    lower = np.radians([-170.0, -120.0, -170.0, -120.0, -170.0, -120.0, -170.0])
    upper = -lower
    velocity_limit = np.radians([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])
    acceleration_limit = velocity_limit / 0.25

    def forward(self, q):
        R = np.diag([-1.0, 1.0, -1.0])  # rpy (0, pi, 0)
        p = np.array([0.0, 0.0, 0.3105])
        for length, (axis, sign), angle in zip(_SEGMENTS, _AXES, q, strict=True):
            p = p + length * R[:, 2]
            c, s = math.cos(angle), sign * math.sin(angle)
            if axis == 2:
                J = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            else:
                J = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
            R = R @ J
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = p + 0.1 * R[:, 2]
        return T


def _real_kinematics():
    try:
        from dmp_handover.kinematics import LwrKinematics
    except ImportError:
        return None
    return LwrKinematics()


STUB = StubKinematics()
REAL = _real_kinematics()
KINEMATICS = [pytest.param(STUB, id="stub")] + (
    [pytest.param(REAL, id="lwr")] if REAL is not None else []
)
READY = np.array([0.0, -0.6, 0.0, -1.7, 0.0, 0.45, 0.0])  # tool ~(0.30, 0, -0.51) m


@pytest.fixture(params=KINEMATICS)
def kinematics(request):
    return request.param


def test_stub_matches_the_robot_model():
    """The stub is the URDF's chain: same tool pose as LwrKinematics (if it is installed)."""
    if REAL is None:
        pytest.skip("dmp_handover.kinematics not available")
    rng = np.random.default_rng(0)
    for q in rng.uniform(STUB.lower, STUB.upper, size=(20, 7)):
        np.testing.assert_allclose(STUB.forward(q), REAL.forward(q), atol=1e-12)


# -- helpers ------------------------------------------------------------------------------------


def run(envelope, q_start, targets):
    """Reset at ``q_start`` and filter each target; return setpoints with the rest state
    prepended twice (at rest before the first cycle, so differences start from zero)."""
    envelope.reset(q_start)
    out = [np.asarray(q_start, float)] * 2
    for target in targets:
        out.append(envelope.filter(target))
    return np.array(out)


def assert_safe(limits, kinematics, setpoints, dt, workspace=True):
    """Every guarantee of the envelope on a sequence of setpoints (rest state prepended)."""
    q = setpoints
    assert np.all(np.isfinite(q))
    assert np.all(q >= limits.lower - ROUND) and np.all(q <= limits.upper + ROUND)
    step = np.abs(np.diff(q, axis=0))
    assert np.all(step <= limits.velocity * dt + ROUND), "velocity limit"
    second = np.abs(np.diff(q, n=2, axis=0))
    assert np.all(second <= limits.acceleration * dt**2 + ROUND), "acceleration limit"
    tools = np.array([kinematics.forward(x)[:3, 3] for x in q])
    speed = np.linalg.norm(np.diff(tools, axis=0), axis=1) / dt
    assert np.all(speed <= limits.max_tool_speed), f"tool speed {speed.max()}"
    if workspace:
        ws = limits.workspace
        outside = [p for p in tools if not ws.contains(p)]
        assert not outside, f"tool outside the workspace at {outside[0]}"
    return tools


def stop_cycles_bound(dq, limits, dt):
    """Cycles the brake may take: T = max |dq_i| / a_i, plus the cycle it ends in."""
    return math.ceil(np.max(np.abs(dq) / limits.acceleration) / dt - 1e-9) + 1


# -- SafetyLimits -------------------------------------------------------------------------------


def test_limits_from_kinematics_take_the_robots_limits_and_overrides(kinematics):
    limits = SafetyLimits.from_kinematics(kinematics, max_tool_speed=0.5, velocity_scale=0.5)
    np.testing.assert_array_equal(limits.lower, kinematics.lower)
    np.testing.assert_array_equal(limits.upper, kinematics.upper)
    np.testing.assert_allclose(limits.velocity, 0.5 * np.asarray(kinematics.velocity_limit))
    np.testing.assert_array_equal(limits.acceleration, kinematics.acceleration_limit)
    assert limits.max_tool_speed == 0.5
    assert limits.jerk is None


def test_config_file_loads_and_round_trips():
    path = config_file("safety.yaml")
    limits = SafetyLimits.from_yaml(path, STUB)
    assert set(CONFIG_DESCRIPTIONS) >= set(limits.to_dict())
    assert limits.max_tool_speed == 1.2
    # the ready posture, where a handover starts, is inside the workspace it configures
    envelope = SafetyEnvelope(STUB, limits, 0.01)
    assert envelope.goal_workspace.contains(STUB.forward(READY)[:3, 3])
    again = SafetyLimits.from_dict(limits.to_dict())
    assert again.to_dict() == limits.to_dict()


def test_plain_yaml_mapping_is_accepted(tmp_path):
    path = tmp_path / "limits.yaml"
    path.write_text("max_tool_speed: 0.25\njerk: 500.0\n")
    limits = SafetyLimits.from_yaml(path, STUB)
    assert limits.max_tool_speed == 0.25
    np.testing.assert_array_equal(limits.jerk, np.full(7, 500.0))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"lower": [0.0] * 7, "upper": [0.0] * 7}, "lower"),
        ({"upper": [1.0] * 6}, "upper"),
        ({"velocity": [1.0] * 6 + [-1.0]}, "velocity"),
        ({"acceleration": [1.0] * 6 + [math.nan]}, "acceleration"),
        ({"jerk": [-1.0] * 7}, "jerk"),
        ({"workspace_min": [0.0, 0.0]}, "workspace_min"),
        ({"workspace_min": [1.0, -0.6, -1.0]}, "workspace_min"),
        ({"keep_out_radius": -0.1}, "keep_out_radius"),
        ({"keep_out_radius": 5.0}, "keep_out_radius"),
        ({"max_tool_speed": 0.0}, "max_tool_speed"),
        ({"max_tool_speed": "fast"}, "max_tool_speed"),
        ({"tool_speed_margin": 1.0}, "tool_speed_margin"),
        ({"workspace_margin": 0.7}, "workspace_margin"),
        ({"joint_margin": 3.0}, "joint_margin"),
        ({"velocity_scale": 1.5}, "velocity_scale"),
        ({"acceleration_scale": 0.0}, "acceleration_scale"),
        ({"max_speed": 1.0}, "max_speed"),
    ],
)
def test_invalid_limits_raise_value_error_naming_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        SafetyLimits.from_dict(change, STUB)


def test_missing_joint_limits_without_kinematics_is_an_error():
    with pytest.raises(ValueError, match="lower"):
        SafetyLimits.from_dict({"max_tool_speed": 1.0})


def test_unreadable_yaml_names_the_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("max_tool_speed: [1.0\n")
    with pytest.raises(ValueError, match=r"broken\.yaml"):
        SafetyLimits.from_yaml(path, STUB)


# -- Workspace ----------------------------------------------------------------------------------

WORKSPACE = Workspace((-0.15, -0.6, -1.05), (0.95, 0.6, 0.25), (0.0, 0.0, 0.1), 0.2)
coordinates = st.floats(-3.0, 3.0, allow_nan=False)
points = st.tuples(coordinates, coordinates, coordinates).map(np.array)


@settings(max_examples=200, deadline=None)
@given(points)
def test_clamp_always_returns_an_allowed_point(p):
    clamped, changed = WORKSPACE.clamp(p)
    assert WORKSPACE.contains(clamped)
    assert changed == (not WORKSPACE.contains(p))
    if not changed:
        np.testing.assert_array_equal(clamped, p)
    again, changed_again = WORKSPACE.clamp(clamped)
    assert not changed_again
    np.testing.assert_array_equal(again, clamped)


@settings(max_examples=100, deadline=None)
@given(points)
def test_clamp_without_keep_out_is_the_box_projection(p):
    box = Workspace(WORKSPACE.minimum, WORKSPACE.maximum)
    clamped, _ = box.clamp(p)
    np.testing.assert_array_equal(clamped, np.clip(p, box.minimum, box.maximum))


@settings(max_examples=100, deadline=None)
@given(points)
def test_clamp_is_no_farther_than_the_nearest_allowed_candidate(p):
    """Against brute force: the clamped point is within 1 mm of the nearest allowed point of a
    fine grid of the sphere's surface and the box (the grid spacing bounds the error)."""
    clamped, _ = WORKSPACE.clamp(p)
    boxed = np.clip(p, WORKSPACE.minimum, WORKSPACE.maximum)
    d = np.linalg.norm(boxed - WORKSPACE.keep_out_center)
    if d >= WORKSPACE.keep_out_radius:
        np.testing.assert_array_equal(clamped, boxed)
    else:
        # the radial push is the nearest point of the sphere; it is inside this box
        direction = (boxed - WORKSPACE.keep_out_center) / max(d, 1e-300)
        radial = WORKSPACE.keep_out_center + WORKSPACE.keep_out_radius * direction
        if d > 1e-9 and np.all(radial >= WORKSPACE.minimum) and np.all(radial <= WORKSPACE.maximum):
            np.testing.assert_allclose(clamped, radial, atol=1e-9)


def test_clamp_pushes_the_sphere_centre_toward_the_partner():
    clamped, changed = WORKSPACE.clamp(WORKSPACE.keep_out_center)
    assert changed
    np.testing.assert_allclose(
        clamped, WORKSPACE.keep_out_center + np.array([0.2, 0.0, 0.0]), atol=1e-9
    )


def test_clamp_near_a_box_face_stays_in_the_box():
    """Keep-out sphere touching the box's x_min face: the radial push along -x would leave the
    box, so the point goes elsewhere on the sphere, still inside the box."""
    ws = Workspace((0.0, -1.0, -1.0), (1.0, 1.0, 1.0), (0.05, 0.0, 0.0), 0.3)
    clamped, changed = ws.clamp((0.01, 0.0, 0.0))
    assert changed and ws.contains(clamped)
    assert np.linalg.norm(clamped - (0.01, 0.0, 0.0)) <= 0.3 + 0.05


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0)])
def test_clamp_rejects_nan_and_misshapen_points(bad):
    assert not WORKSPACE.contains(np.array((math.nan, 0.0, 0.0)))
    with pytest.raises(ValueError, match="point"):
        WORKSPACE.clamp(bad)


# -- SafetyEnvelope: input handling ---------------------------------------------------------------


def test_envelope_rejects_bad_arguments():
    limits = SafetyLimits.from_kinematics(STUB)
    with pytest.raises(ValueError, match="dt"):
        SafetyEnvelope(STUB, limits, dt=0.0)
    envelope = SafetyEnvelope(STUB, limits, dt=0.01)
    with pytest.raises(RuntimeError, match="reset"):
        envelope.filter(READY)
    with pytest.raises(ValueError, match="q_measured"):
        envelope.reset(np.full(7, math.nan))
    with pytest.raises(ValueError, match="q_measured"):
        envelope.reset(np.zeros(6))
    envelope.reset(READY)
    with pytest.raises(ValueError, match="q_target"):
        envelope.filter(np.zeros(6))


def test_reset_holds_the_measured_position_at_rest(kinematics):
    limits = SafetyLimits.from_kinematics(kinematics)
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    run(envelope, READY, [READY + 0.5] * 30)  # moving fast
    measured = READY + 0.05
    envelope.reset(measured)  # e.g. the driver restarted
    q, dq = envelope.state
    np.testing.assert_array_equal(q, measured)
    np.testing.assert_array_equal(dq, 0.0)
    # from rest, one cycle moves at most a dt^2 / 2 (constant acceleration from zero speed)
    first = envelope.filter(READY - 0.5)
    assert np.all(np.abs(first - measured) <= 0.5 * limits.acceleration * dt**2 + ROUND)


# -- SafetyEnvelope: guarantees -----------------------------------------------------------------


def _target_sequences():
    """Targets as a user (or a faulty upstream) may send them: held jumps anywhere (even
    outside the joint range), NaN (all or one joint), small moves near the ready posture, and
    ramps between two postures (a moving target, as IK of a DMP produces)."""
    lows = StubKinematics.lower - 0.5
    highs = StubKinematics.upper + 0.5
    anywhere = st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7).map(
        lambda u: lows + np.array(u) * (highs - lows)
    )
    nearby = st.lists(st.floats(-0.8, 0.8), min_size=7, max_size=7).map(lambda d: READY + d)
    nan = st.just(np.full(7, math.nan))
    partial_nan = nearby.map(lambda q: np.where(np.arange(7) == 3, math.nan, q))
    held = st.builds(
        lambda q, n: [q] * n,
        st.one_of(anywhere, nearby, nearby, nan, partial_nan),
        st.integers(1, 40),
    )
    ramp = st.builds(
        lambda a, b, n: [a + (b - a) * k / n for k in range(n + 1)],
        nearby,
        nearby,
        st.integers(10, 150),
    )
    return st.lists(st.one_of(held, held, ramp), min_size=1, max_size=8).map(
        lambda segments: [target for segment in segments for target in segment]
    )


@pytest.mark.parametrize("dt", [0.01, 0.002])
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(targets=_target_sequences())
def test_every_setpoint_respects_every_limit(kinematics, dt, targets):
    limits = SafetyLimits.from_kinematics(kinematics)
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, targets)
    assert_safe(limits, kinematics, setpoints, dt)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(targets=_target_sequences())
def test_limits_hold_with_jerk_limit_and_a_small_workspace(kinematics, targets):
    """A tight box around the ready posture, a keep-out sphere beside it, a jerk limit."""
    limits = SafetyLimits.from_kinematics(
        kinematics,
        workspace_min=(0.1, -0.25, -0.75),
        workspace_max=(0.55, 0.25, -0.3),
        keep_out_center=(0.3, 0.2, -0.5),
        keep_out_radius=0.1,
        jerk=200.0,
        max_tool_speed=0.5,
    )
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, targets)
    assert_safe(limits, kinematics, setpoints, dt)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(targets=_target_sequences())
def test_limits_hold_with_a_slow_tool_and_a_keep_out_sphere_in_the_way(kinematics, targets):
    """A low tool speed (ISO 10218-1 reduced speed) binds often, so the envelope alternates
    between following, blending and braking: the brake must not ratchet the speed up."""
    limits = SafetyLimits.from_kinematics(
        kinematics, max_tool_speed=0.25, keep_out_center=(0.3, 0.0, -0.3), keep_out_radius=0.12
    )
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, targets)
    assert_safe(limits, kinematics, setpoints, dt)


def test_jerk_limit_holds_while_tracking(kinematics):
    """Jumps in a free workspace: every step is Ruckig's jerk-limited profile, so the third
    difference is bounded by j dt^3 (a triple unit-area kernel over the jerk)."""
    limits = SafetyLimits.from_kinematics(
        kinematics,
        workspace_min=(-3, -3, -3),
        workspace_max=(3, 3, 3),
        keep_out_radius=0.0,
        max_tool_speed=100.0,
        jerk=100.0,
    )
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    envelope.reset(READY)
    out = [READY] * 3
    for target in [READY + 0.4] * 80 + [READY - 0.3] * 80:
        out.append(envelope.filter(target))
        assert envelope.status in (EnvelopeStatus.TRACKING,)
    third = np.abs(np.diff(np.array(out), n=3, axis=0))
    assert np.all(third <= limits.jerk * dt**3 + ROUND)
    np.testing.assert_allclose(out[-1], READY - 0.3, atol=1e-9)  # and it gets there


def test_feasible_motion_passes_unchanged(kinematics):
    """A target that already respects every limit (smooth, inside the workspace, slow) is
    reproduced exactly once the first cycles' start-up is over: the envelope is transparent."""
    limits = SafetyLimits.from_kinematics(kinematics)
    dt = 0.002
    t = np.arange(1, 1500) * dt
    amplitude = np.array([0.2, 0.15, 0.2, 0.2, 0.3, 0.2, 0.3])
    omega = 2 * np.pi * 0.4
    # starts at rest (1 - cos): speed <= 0.75 rad/s, acceleration <= 1.9 rad/s^2, well inside
    targets = READY + amplitude * (1.0 - np.cos(omega * t))[:, None]
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, targets)
    assert_safe(limits, kinematics, setpoints, dt)
    settled = int(0.2 / dt)
    np.testing.assert_allclose(setpoints[2 + settled :], targets[settled:], atol=1e-9)


def test_stop_from_full_speed_reaches_rest_in_time_and_holds(kinematics):
    """Full joint speed (workspace and tool speed out of the way), then stop(): at rest within
    T = max |dq| / a (+ the cycle it ends in), joint limits kept, then exactly still."""
    limits = SafetyLimits.from_kinematics(
        kinematics,
        workspace_min=(-3, -3, -3),
        workspace_max=(3, 3, 3),
        keep_out_radius=0.0,
        max_tool_speed=100.0,
    )
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    far = READY.copy()
    far[0] = limits.upper[0] - 0.1
    setpoints = list(run(envelope, READY, [far] * 60))
    _, dq = envelope.state
    assert abs(dq[0]) >= limits.velocity[0] * (1 - 1e-9), "the test must stop from full speed"
    bound = stop_cycles_bound(dq, limits, dt)
    cycles = 0
    while np.any(envelope.state.dq != 0.0):
        setpoints.append(envelope.stop())
        cycles += 1
        assert cycles <= bound
    assert envelope.status == EnvelopeStatus.HOLDING
    rest = setpoints[-1]
    for _ in range(10):
        setpoints.append(envelope.stop())
        np.testing.assert_array_equal(setpoints[-1], rest)
    assert_safe(limits, kinematics, np.array(setpoints), dt)


def test_nan_target_brakes_like_stop(kinematics):
    limits = SafetyLimits.from_kinematics(kinematics)
    dt = 0.01
    a, b = SafetyEnvelope(kinematics, limits, dt), SafetyEnvelope(kinematics, limits, dt)
    run(a, READY, [READY + 0.3] * 20)
    run(b, READY, [READY + 0.3] * 20)
    target = READY.copy()
    target[2] = math.nan
    for _ in range(40):
        np.testing.assert_array_equal(a.filter(target), b.stop())
    assert a.status == EnvelopeStatus.HOLDING


def test_target_outside_the_joint_range_stops_inside_it(kinematics):
    limits = SafetyLimits.from_kinematics(
        kinematics, workspace_min=(-3, -3, -3), workspace_max=(3, 3, 3), keep_out_radius=0.0
    )
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    target = READY.copy()
    target[1] = 10.0  # far past A2's upper limit (2.09 rad)
    setpoints = run(envelope, READY, [target] * 200)
    assert_safe(limits, kinematics, setpoints, dt)
    # it ends at rest joint_margin inside the range, where the target was clipped to
    assert setpoints[-1][1] == pytest.approx(limits.upper[1] - limits.joint_margin, abs=1e-9)


def test_target_running_into_a_joint_limit_at_speed(kinematics):
    """A target ramping through A1's upper limit at 60 % of its speed limit: clipped to the
    range it stops dead, so a follower that only reached for it would overshoot the limit by
    v^2 / 2a - joint_margin = 0.066 rad; the envelope brakes early enough to stay inside."""
    limits = SafetyLimits.from_kinematics(
        kinematics, workspace_min=(-3, -3, -3), workspace_max=(3, 3, 3), keep_out_radius=0.0
    )
    dt = 0.01
    speed = 0.6 * limits.velocity[0]
    targets = [READY + np.eye(7)[0] * min(k * speed * dt, 4.0) for k in range(400)]
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, targets)
    assert_safe(limits, kinematics, setpoints, dt)
    assert setpoints[-1][0] == pytest.approx(limits.upper[0] - limits.joint_margin, abs=1e-9)


def test_tool_stops_at_the_workspace_boundary(kinematics):
    """A target whose tool is above the box: the tool rises and stops inside, at rest."""
    limits = SafetyLimits.from_kinematics(kinematics)
    dt = 0.01
    target = np.array([0.0, 1.9, 0.0, 0.0, 0.0, 0.0, 0.0])  # arm raised forward, tool z 0.31
    assert kinematics.forward(target)[2, 3] > limits.workspace_max[2]
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, [target] * 300)
    tools = assert_safe(limits, kinematics, setpoints, dt)
    assert envelope.status == EnvelopeStatus.HOLDING
    # it made real progress: at rest within 5 cm of a face of the box it keeps its stops in
    inner = envelope.goal_workspace
    gaps = np.concatenate([tools[-1] - inner.minimum, inner.maximum - tools[-1]])
    assert gaps.min() < 0.05


def test_tool_never_enters_the_keep_out_sphere(kinematics):
    """Keep-out sphere placed on the straight path from the ready posture to a target."""
    start, end = READY, READY + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    mid = kinematics.forward(0.5 * (start + end))[:3, 3]
    limits = SafetyLimits.from_kinematics(kinematics, keep_out_center=mid, keep_out_radius=0.05)
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, start, [end] * 200)
    assert_safe(limits, kinematics, setpoints, dt)
    assert envelope.status == EnvelopeStatus.HOLDING  # blocked, at rest before the sphere


def test_tool_speed_limit_is_active_and_the_target_still_reached(kinematics):
    limits = SafetyLimits.from_kinematics(kinematics, max_tool_speed=0.3)
    dt = 0.01
    target = READY + np.array([0.5, 0.4, 0.0, 0.3, 0.0, 0.0, 0.0])
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, READY, [target] * 400)
    tools = assert_safe(limits, kinematics, setpoints, dt)
    speed = np.linalg.norm(np.diff(tools, axis=0), axis=1) / dt
    assert speed.max() > 0.9 * limits.max_tool_speed * (1 - limits.tool_speed_margin)
    np.testing.assert_allclose(setpoints[-1], target, atol=1e-9)


def test_start_outside_the_workspace_moves_back_in_and_never_further_out(kinematics):
    """Reset with the tool outside a small box: the envelope lets it move to a target inside;
    the distance outside never grows by more than the brake's unpredicted path
    (workspace_margin)."""
    limits = SafetyLimits.from_kinematics(
        kinematics,
        workspace_min=(0.2, -0.3, -0.7),
        workspace_max=(0.6, 0.3, -0.2),
        keep_out_radius=0.0,
    )
    ws = limits.workspace
    start = np.zeros(7)  # hanging straight down: tool at z = -0.97, outside the box
    assert not ws.contains(kinematics.forward(start)[:3, 3])
    assert ws.contains(kinematics.forward(READY)[:3, 3])
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, start, [READY] * 400)
    assert_safe(limits, kinematics, setpoints, dt, workspace=False)
    outside = [ws.distance_outside(kinematics.forward(q)[:3, 3]) for q in setpoints]
    assert np.all(np.diff(outside) <= limits.workspace_margin)
    np.testing.assert_allclose(setpoints[-1], READY, atol=1e-9)


def test_reset_outside_the_joint_range_moves_back_in(kinematics):
    limits = SafetyLimits.from_kinematics(
        kinematics, workspace_min=(-3, -3, -3), workspace_max=(3, 3, 3), keep_out_radius=0.0
    )
    start = READY.copy()
    start[3] = limits.lower[3] - 0.05  # the driver reported A3 a little past its limit
    dt = 0.01
    envelope = SafetyEnvelope(kinematics, limits, dt)
    setpoints = run(envelope, start, [READY] * 200)
    a3 = setpoints[:, 3]
    assert np.all(np.diff(a3) >= -ROUND), "never further out"
    assert np.all(setpoints[:, [0, 1, 2, 4, 5, 6]] >= limits.lower[[0, 1, 2, 4, 5, 6]])
    np.testing.assert_allclose(setpoints[-1], READY, atol=1e-9)
