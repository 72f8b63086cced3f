"""Property-based tests of the DMP API (docs/dmp.md).

The contract for every public call: finite inputs give finite outputs or a ValueError naming
the argument; never another exception, never NaN or inf. Inputs range over what a user may
pass, valid or not: parameters inside and outside their valid ranges, non-uniform time,
arbitrary finite steps and goals. Magnitudes are bounded to physically meaningful values
(positions within 10 m, times within 100 s, stiffness up to 2000): a result that overflows
on astronomically large inputs is not what these tests look for.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dmp_handover.dmp import DMP

SETTINGS = settings(max_examples=50, deadline=None)

positions = st.floats(-10.0, 10.0, allow_nan=False)
time_steps = st.floats(1e-3, 0.5, allow_nan=False)


@st.composite
def demonstrations(draw):
    """(t, y): 2-120 non-uniform, strictly increasing samples of 1-3 finite dimensions."""
    n_dims = draw(st.integers(1, 3))
    n = draw(st.integers(2, 120))
    steps = draw(arrays(float, n - 1, elements=time_steps))
    t = draw(st.floats(-100.0, 100.0)) + np.concatenate([[0.0], np.cumsum(steps)])
    y = draw(arrays(float, (n, n_dims), elements=positions))
    if n_dims == 1 and draw(st.booleans()):
        y = y[:, 0]
    return t, y


def smooth_demonstrations():
    """A minimum-jerk-like reach with enough samples for any n_basis up to 50."""
    return st.builds(
        _reach,
        n=st.integers(60, 150),
        duration=st.floats(0.2, 5.0),
        start=arrays(float, 3, elements=st.floats(-1.0, 1.0)),
        end=arrays(float, 3, elements=st.floats(-1.0, 1.0)),
        n_dims=st.integers(1, 3),
    )


def _reach(n, duration, start, end, n_dims):
    t = np.linspace(0.0, duration, n)
    u = t / duration
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    y = start[:n_dims] + (end[:n_dims] + 0.05 - start[:n_dims]) * s[:, None]
    return t, y


any_parameters = st.fixed_dictionaries(
    {},
    optional={
        "formulation": st.sampled_from(["original", "bio", "decoupled", "nonsense"]),
        "n_basis": st.integers(-1, 60),
        "K": st.floats(-10.0, 2000.0),
        "D": st.none() | st.floats(-5.0, 200.0),
        "alpha": st.floats(-1.0, 30.0),
        "mu": st.floats(-0.5, 1.5) | st.lists(st.floats(-0.5, 1.5), min_size=1, max_size=4),
        "sigma": st.floats(-0.05, 0.5) | st.lists(st.floats(-0.05, 0.5), min_size=1, max_size=4),
        "kv": st.floats(-5.0, 100.0),
    },
)

valid_parameters = st.fixed_dictionaries(
    {
        "formulation": st.sampled_from(["original", "bio", "decoupled"]),
        "n_basis": st.integers(1, 50),
        "K": st.floats(1.0, 2000.0),
        "D": st.none() | st.floats(0.0, 200.0),
        "alpha": st.floats(0.1, 30.0),
        "mu": st.floats(0.0, 1.0),
        "sigma": st.floats(0.01, 0.5),
    }
).flatmap(
    lambda p: (
        st.just(p)
        if p["formulation"] != "decoupled"
        else st.builds(lambda kv: {**p, "kv": kv}, st.floats(0.0, 100.0))
    )
)


def learned(demo, parameters):
    """DMP.learn, or None if it refused with ValueError (any other exception propagates)."""
    t, y = demo
    try:
        return DMP.learn(t, y, **parameters)
    except ValueError:
        return None


def assert_finite(*values):
    for value in values:
        assert np.all(np.isfinite(np.asarray(value, dtype=float))), value


@st.composite
def evaluation(draw, n_dims):
    """(t_eval, goal, x0, goal_velocity) for rollout: any legal combination."""
    n = draw(st.integers(1, 80))
    t_eval = np.concatenate([[0.0], np.cumsum(draw(arrays(float, n - 1, elements=time_steps)))])
    goal = draw(
        st.none()
        | arrays(float, n_dims, elements=positions)
        | arrays(float, (n, n_dims), elements=positions)
    )
    x0 = draw(st.none() | arrays(float, n_dims, elements=positions))
    goal_velocity = draw(st.none() | arrays(float, (n, n_dims), elements=positions))
    return t_eval, goal, x0, goal_velocity


# -- learn ----------------------------------------------------------------------------------------


@SETTINGS
@given(demo=demonstrations(), parameters=any_parameters)
def test_learn_gives_a_finite_dmp_or_value_error(demo, parameters):
    dmp = learned(demo, parameters)
    if dmp is None:
        return
    t, y = demo
    y2 = y.reshape(len(t), -1)
    assert dmp.n_dims == y2.shape[1]
    assert math.isfinite(dmp.tau) and dmp.tau > 0
    np.testing.assert_array_equal(dmp.x0, y2[0])
    np.testing.assert_array_equal(dmp.goal, y2[-1])
    assert_finite(dmp.weights, dmp.K, dmp.D, dmp.alpha, dmp.mu, dmp.sigma, dmp.kv)


def test_learn_rejects_non_increasing_time_and_nan():
    t = np.linspace(0.0, 1.0, 60)
    y = np.sin(t)
    for bad_t, bad_y in [
        (t[::-1], y),
        (np.where(t > 0.5, 0.5, t), y),
        (t, np.where(t > 0.5, np.nan, y)),
    ]:
        try:
            DMP.learn(bad_t, bad_y)
        except ValueError:
            continue
        raise AssertionError("expected ValueError")


@pytest.mark.parametrize(
    "parameters",
    [
        {"alpha": 1e-100},
        {"alpha": 1e3},
        {"K": 1e12},
        {"K": 1e-300},
        {"sigma": 1e-300},
        {"sigma": 1e300},
        {"mu": 1e300},
        {"kv": 1e6},
        {"D": 0.0},
    ],
    ids=lambda p: "-".join(f"{k}={v:g}" for k, v in p.items()),
)
def test_extreme_parameters_give_finite_results_or_value_error(parameters):
    """Finite but extreme parameters, which random search reaches only by luck: either
    refused with ValueError, or learned and reproduced with finite numbers."""
    t = np.linspace(0.0, 1.0, 60)
    y = np.stack([np.sin(t), t], axis=1)
    try:
        dmp = DMP.learn(t, y, formulation="decoupled", **parameters)
    except ValueError:
        return
    assert_finite(dmp.weights, dmp.rollout(np.linspace(0.0, 2.0, 200)))


# -- rollout ---------------------------------------------------------------------------------------


@SETTINGS
@given(demo=smooth_demonstrations(), parameters=valid_parameters, data=st.data())
def test_rollout_is_finite_for_any_goal(demo, parameters, data):
    dmp = learned(demo, parameters)
    if dmp is None:  # e.g. "original" with a dimension that ends where it starts
        return
    t_eval, goal, x0, goal_velocity = data.draw(evaluation(dmp.n_dims))
    try:
        out = dmp.rollout(t_eval, goal=goal, x0=x0, goal_velocity=goal_velocity)
    except ValueError:
        raise AssertionError("valid rollout arguments were refused") from None
    expected = (len(t_eval),) if dmp.one_dimensional else (len(t_eval), dmp.n_dims)
    assert out.shape == expected
    assert_finite(out)


@settings(max_examples=20, deadline=None)
@given(
    demo=smooth_demonstrations(),
    parameters=valid_parameters,
    K=st.floats(1.0, 500.0),
    stride=st.integers(2, 100),
)
def test_rollout_does_not_depend_on_the_output_sampling(demo, parameters, K, stride):
    """With a constant goal the DMP is one ODE solution: asking for it at coarse times gives
    the same values as a fine rollout at those times. The fine grid (800 steps over 2 tau,
    h = tau / 400) resolves every stiffness drawn (natural frequency sqrt(K) / tau <= 22.4 /
    tau, so omega h <= 0.06). Tolerance: 1 % of the motion's scale, loose enough for any
    consistent scheme that keeps its own steps small (RK4 at omega h <= 0.5 errs by ~1e-4),
    tight enough to catch an integrator that steps only at the caller's sample times (with
    K = 150 and samples tau / 4 apart that one is unstable and runs off by orders of
    magnitude). Integration steps are the library's business, not the caller's choice of
    sample times."""
    dmp = learned(demo, {**parameters, "K": K})
    if dmp is None:
        return
    fine = np.linspace(0.0, 2.0 * dmp.tau, 801)
    goal = dmp.goal + 0.2
    reference = dmp.rollout(fine, goal=goal)
    coarse = dmp.rollout(fine[::stride], goal=goal)
    scale = 1.0 + np.max(np.abs(reference))
    np.testing.assert_allclose(coarse, reference[::stride], atol=1e-2 * scale)


@SETTINGS
@given(demo=smooth_demonstrations(), parameters=valid_parameters, data=st.data())
def test_rollout_with_bad_arguments_raises_value_error(demo, parameters, data):
    dmp = learned(demo, parameters)
    if dmp is None:
        return
    n = data.draw(st.integers(3, 30))  # n != d + 1: a 1-D DMP takes a (n,) goal as samples
    t_eval = np.linspace(0.0, 1.0, n)
    bad = data.draw(
        st.sampled_from(
            [
                {"t_eval": t_eval + 0.5},  # does not start at 0
                {"t_eval": t_eval[::-1]},
                {"goal": np.full(dmp.n_dims + 1, 0.3)},
                {"goal": np.full((n + 1, dmp.n_dims), 0.3)},
                {"goal": np.full(dmp.n_dims, np.nan)},
                {"x0": np.full(dmp.n_dims, np.inf)},
                {"goal_velocity": np.zeros((n - 1, dmp.n_dims))},
            ]
        )
    )
    arguments = {"t_eval": t_eval, **bad}
    try:
        dmp.rollout(**arguments)
    except ValueError:
        return
    raise AssertionError(f"expected ValueError for {list(bad)}")


# -- online integration ---------------------------------------------------------------


@SETTINGS
@given(demo=smooth_demonstrations(), parameters=valid_parameters, data=st.data())
def test_online_steps_are_finite_for_any_finite_dt_and_goal(demo, parameters, data):
    dmp = learned(demo, parameters)
    if dmp is None:
        return
    d = dmp.n_dims
    x0 = data.draw(st.none() | arrays(float, d, elements=positions))
    goal = data.draw(st.none() | arrays(float, d, elements=positions))
    integrator = dmp.start(x0=x0, goal=goal)
    steps = data.draw(
        st.lists(
            st.tuples(
                # dt >= 0.1 ms, or non-positive (ValueError). Not smaller: an integrator that
                # sizes a table by span / dt would allocate gigabytes for dt ~ 1e-9 and the
                # machine would kill the test run; test_online_steps_at_extreme_but_finite_dt
                # checks a tiny dt where such an allocation fails at once instead.
                st.floats(1e-4, 1.0) | st.sampled_from([0.0, -1e-3, -1.0]),
                arrays(float, d, elements=positions),
                st.none() | arrays(float, d, elements=positions),
            ),
            min_size=1,
            max_size=60,
        )
    )
    for dt, step_goal, goal_velocity in steps:
        try:
            x = integrator.step(dt, step_goal, goal_velocity)
        except ValueError:
            # refusing a non-positive dt is required; a sub-microsecond one is tolerated
            assert dt < 1e-6, f"step refused dt={dt}"
            continue
        assert dt > 0.0, "a non-positive dt must be refused"
        assert np.shape(x) == (d,)
        assert_finite(
            x, integrator.position, integrator.velocity, integrator.time, integrator.phase
        )
        assert_finite(integrator.weighting)


@pytest.mark.parametrize("dt", [1e-12, 1e-4, 0.3, 1.0, 5.0])
def test_online_steps_at_extreme_but_finite_dt(dt):
    """Cases the random search may miss: a tiny dt (must not size anything by 1/dt) and
    large ones (stiff dynamics stepped coarsely must not blow up), 200 steps each, with the
    paper's K = 150 over a 1 s demonstration."""
    t = np.linspace(0.0, 1.0, 100)
    dmp = DMP.learn(t, np.stack([np.sin(t), t], axis=1), formulation="decoupled", kv=10.0)
    integrator = dmp.start()
    for _ in range(200):
        try:
            x = integrator.step(dt, [1.0, 0.5])
        except ValueError:
            assert dt < 1e-6, f"step refused dt={dt}"
            return
        assert_finite(x, integrator.velocity)
    assert np.all(np.abs(x) < 10.0), f"a step to a goal 1 m away ran off to {x}"


# -- persistence ----------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(demo=smooth_demonstrations(), parameters=valid_parameters)
def test_save_load_reproduces_the_dmp(demo, parameters):
    dmp = learned(demo, parameters)
    if dmp is None:
        return
    t_eval = np.linspace(0.0, 1.5 * dmp.tau, 40)
    goal = dmp.goal + 0.1
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "dmp.yaml"
        dmp.save(path)
        loaded = DMP.load(path)
    again = DMP.from_dict(dmp.to_dict())
    expected = dmp.rollout(t_eval, goal=goal)
    assert_finite(expected)
    for copy in (loaded, again):
        assert copy.formulation == dmp.formulation
        np.testing.assert_allclose(copy.rollout(t_eval, goal=goal), expected, rtol=1e-9, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(text=st.text(max_size=200))
def test_loading_arbitrary_text_is_a_value_error_or_a_dmp(text):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "dmp.yaml"
        path.write_text(text)
        try:
            DMP.load(path)
        except ValueError:
            pass


@settings(max_examples=40, deadline=None)
@given(demo=smooth_demonstrations(), changes=any_parameters)
def test_with_parameters_gives_a_finite_dmp_or_value_error(demo, changes):
    dmp = learned(demo, {"formulation": "decoupled"})
    if dmp is None:
        return
    try:
        other = dmp.with_parameters(**changes)
    except ValueError:
        return
    assert_finite(other.weights, other.rollout(np.linspace(0.0, dmp.tau, 30)))
