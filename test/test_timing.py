"""Temporal coupling: DMPIntegrator.set_tau and the TimingCoupler."""

import math

import numpy as np
import pytest

from dmp_handover.dmp import DMP
from dmp_handover.dmp.timing import (
    MINIMUM_JERK_PEAK_ACCELERATION,
    MINIMUM_JERK_PEAK_SPEED,
    TimingCoupler,
    TimingLimits,
    demonstration_arrival,
)


def demo_dmp():
    t = np.linspace(0.0, 1.0, 501)
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    y = np.column_stack([0.4 * mj, 0.1 * np.sin(np.pi * t) ** 2, -0.2 * mj])
    dmp = DMP.learn(t, y, formulation="decoupled", K=300.0)
    return dmp.with_parameters(kv=dmp.D)


GOAL = np.array([0.45, 0.05, -0.18])


def moving_goal(k):
    return GOAL + 1e-4 * k


def test_unchanged_tau_is_bit_identical():
    dmp = demo_dmp()
    dmp.step_table(0.002)
    a, b = dmp.start(), dmp.start()
    b.set_tau(dmp.tau)
    for k in range(600):
        assert np.array_equal(a.step(0.002, moving_goal(k)), b.step(0.002, moving_goal(k)))
    assert a.time == b.time and np.array_equal(a.velocity, b.velocity)


def test_constant_tau_is_the_demonstration_slowed_down():
    # tau(t) = 2 tau0: a step dt is a step dt/2 of the demonstration's system, and tau dg/dt
    # is the same (set_tau's derivation), so the two integrations agree to round-off
    dmp = demo_dmp()
    slow, reference = dmp.start(), dmp.start()
    slow.set_tau(2.0 * dmp.tau)
    for k in range(500):
        x_slow = slow.step(0.002, moving_goal(k))
        x_ref = reference.step(0.001, moving_goal(k))
        np.testing.assert_allclose(x_slow, x_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(slow.velocity, reference.velocity / 2.0, atol=1e-12)
    assert slow.time == pytest.approx(1.0) and slow.normalised_time == pytest.approx(0.5)
    assert slow.tau == 2.0 * dmp.tau


def test_changing_tau_keeps_the_position_continuous_and_scales_the_velocity():
    dmp = demo_dmp()
    integrator = dmp.start()
    for _ in range(200):
        integrator.step(0.002, GOAL)
    x, v = integrator.position, integrator.velocity
    integrator.set_tau(1.25 * dmp.tau)
    # the state (x, v/tau * tau) is unchanged: velocity scales by tau_old / tau_new
    np.testing.assert_array_equal(integrator.position, x)
    np.testing.assert_allclose(integrator.velocity, v / 1.25, rtol=1e-12)
    u = integrator.normalised_time
    x_next = integrator.step(0.002, GOAL)
    # one step moves by about v dt (the speed is under 2 m/s here; second order in dt)
    assert np.linalg.norm(x_next - x) <= np.linalg.norm(v) / 1.25 * 0.002 * 1.05 + 1e-6
    assert integrator.normalised_time == pytest.approx(u + 0.002 / (1.25 * dmp.tau))


def test_the_motion_arrives_later_with_a_longer_tau():
    dmp = demo_dmp()
    ends = {}
    for ratio in (1.0, 1.5):
        integrator = dmp.start()
        integrator.set_tau(ratio * dmp.tau)
        path = np.array([integrator.step(0.002, GOAL) for _ in range(1500)])
        ends[ratio] = 0.002 * (np.flatnonzero(np.linalg.norm(path - GOAL, axis=1) > 0.02)[-1] + 1)
    assert ends[1.5] == pytest.approx(1.5 * ends[1.0], rel=0.02)


def test_set_tau_refuses_nonsense():
    integrator = demo_dmp().start()
    for tau in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="tau"):
            integrator.set_tau(tau)


def test_coupler_targets_the_arrival_within_its_bounds():
    coupler = TimingCoupler(1.0)
    # arrive in 1.2 s with 0.6 of the normalised time left: tau = 2.0 (= the upper bound)
    assert coupler.target(0.0, 0.4, 0.1, 1.2) == pytest.approx(2.0)
    assert coupler.target(0.0, 0.4, 0.1, 0.9) == pytest.approx(1.5)
    assert coupler.target(0.0, 0.4, 0.1, 5.0) == pytest.approx(2.0)  # max_tau_ratio
    assert coupler.target(0.0, 0.4, 0.0, 0.1) == pytest.approx(0.5)  # min_tau_ratio
    # the speed and acceleration bounds: 0.1 m in the remaining (1 - 0.5) tau at 1.2 m/s and
    # 5 m/s^2 peak (here the acceleration's is the higher)
    low, _ = coupler.bounds(0.5, 0.1)
    assert low == pytest.approx(max(MINIMUM_JERK_PEAK_SPEED * 0.1 / 1.2,
                                    math.sqrt(MINIMUM_JERK_PEAK_ACCELERATION * 0.1 / 5.0)) / 0.5)
    assert coupler.target(0.0, 0.5, 0.1, 0.2) == pytest.approx(low)
    # ... capped at tau0: a goal still far away never makes the motion slower than the paper's
    assert coupler.bounds(0.5, 0.6)[0] == pytest.approx(1.0)
    assert coupler.target(0.0, 0.5, 0.6, 0.2) == pytest.approx(1.0)
    # nothing to couple to: tau kept
    assert coupler.target(0.0, 0.5, 0.1, math.nan) == 1.0


def test_coupler_is_rate_limited_and_held_between_changes():
    limits = TimingLimits()
    coupler = TimingCoupler(1.0, limits=limits)
    taus = [coupler.update(0.002 * k, 0.0, 0.1, 0.002 * k + 1.9) for k in range(1000)]
    changes = np.flatnonzero(np.diff(taus))
    assert abs(taus[-1] - 1.9) <= limits.quantum * 1.9  # changes below the quantum are not made
    steps = np.diff(taus)[changes]
    assert np.all(np.abs(steps) <= limits.max_tau_rate * 0.002 * np.diff(np.r_[0, changes + 1])
                  + 1e-12 + limits.max_tau_rate * limits.min_interval_s)
    assert np.all(np.diff(changes) >= round(limits.min_interval_s / 0.002) - 1)


def test_auto_start_waits_for_the_predicted_arrival():
    coupler = TimingCoupler(0.8, arrival_u=0.9)
    assert not coupler.should_start(0.0, math.nan)
    assert not coupler.should_start(0.0, 1.0)  # 1.0 s ahead > 0.72 s of motion
    assert coupler.should_start(0.3, 1.0)


def test_demonstration_arrival():
    t = np.linspace(0.0, 1.0, 101)
    y = np.column_stack([t, 0 * t, 0 * t])
    assert demonstration_arrival(t, y, 0.02) == pytest.approx(0.98, abs=0.011)


@pytest.mark.parametrize("tau_scale", [1.0, 1.5])
def test_ahead_is_what_the_steps_would_give_and_leaves_the_integrator_where_it_was(tau_scale):
    """DMPIntegrator.ahead (the controller's preview): the positions after that many steps with
    the goal held are those of as many step() calls, to the bit (the same kernel on the same
    floats), at the demonstration's tau and a coupled one, past the step table too; the
    integrator itself has not moved."""
    dmp = demo_dmp()
    dmp.step_table(0.002)
    a, b = dmp.start(), dmp.start()
    for integrator in (a, b):
        if tau_scale != 1.0:
            integrator.set_tau(tau_scale * dmp.tau)
        for k in range(200):
            integrator.step(0.002, moving_goal(k), np.full(3, 0.05))
    velocity = np.full(3, 0.05)
    counts = [1, 25, 50, 400, 1500]  # 1500 steps: 3 s, past the table (TABLE_HORIZON_TAU tau)
    ahead = a.ahead(0.002, counts, GOAL, velocity)
    assert np.array_equal(a.position, b.position) and a.time == b.time  # not moved
    stepped = []
    for n in range(1, counts[-1] + 1):
        x = b.step(0.002, GOAL, velocity)
        if n in counts:
            stepped.append(x)
    np.testing.assert_array_equal(ahead, np.array(stepped))
