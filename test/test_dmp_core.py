"""The DMP core (docs/dmp.md): the paper's claims, shown on the library.

Tolerances come from the mathematics: exact identities (linearity, superposition) are checked
to round-off (1e-9 of the amplitude), approximations with the bound derived next to them.
"""

import math

import numpy as np
import pytest

from dmp_handover.dmp import DMP, GoalVelocityEstimator, goal_weight
from dmp_handover.dmp.basis import GaussianBasis
from dmp_handover.dmp.weighting import linear_term
from dmp_handover.errors import InputError

FORMULATIONS = ("original", "bio", "decoupled")


def min_jerk(u):
    """Minimum-jerk profile from 0 to 1 over u in [0, 1] (Flash & Hogan 1985)."""
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def reach_demo(n=1001, duration=1.0):
    """A smooth 3-D reach, at rest at both ends (what a DMP can reproduce from rest)."""
    t = np.linspace(0.0, duration, n)
    u = t / duration
    mj = min_jerk(u)
    y = np.column_stack([
        0.3 * mj,
        0.2 * np.sin(np.pi * u) ** 2 + 0.1 * mj,
        -0.2 * mj + 0.1 * np.sin(np.pi * u) ** 4 + 1.0,
    ])
    return t, y


def paper_demo(n=501):
    """The 1-D demonstration of the paper's Figs 1 and 5: from 0 to 1, with an overshoot."""
    t = np.linspace(0.0, 1.0, n)
    return t, min_jerk(t) + 0.3 * np.sin(np.pi * t) ** 2


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_reproduces_smooth_demonstration_within_half_a_percent(formulation):
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation=formulation)
    amplitude = np.ptp(y, axis=0)
    error = np.max(np.abs(dmp.rollout(t) - y), axis=0)
    assert np.all(error < 0.005 * amplitude), error / amplitude


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_reproduces_noisy_irregular_mocap_demonstration(formulation):
    # 100 Hz with 2 ms jitter, 5 % dropped samples and 0.3 mm noise: the smoothing
    # differentiator keeps the reproduction within 1 % of the 0.3 m amplitude (the noise
    # alone is 0.1 %; the rest is the window's bias on a 1 s reach).
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0 + 1e-9, 0.01) + rng.uniform(-0.002, 0.002, 101)
    t[0], t[-1] = 0.0, 1.0
    keep = np.ones(101, bool)
    keep[rng.choice(np.arange(2, 99), 5, replace=False)] = False
    t = t[keep]
    clean = 0.3 * min_jerk(t)
    y = clean + rng.normal(0.0, 0.0003, t.shape)
    y[0], y[-1] = 0.0, 0.3
    dmp = DMP.learn(t, y, formulation=formulation)
    assert np.max(np.abs(dmp.rollout(t - t[0]) - clean)) < 0.01 * 0.3


def test_original_scales_about_the_start_when_the_goal_moves():
    # eq 1 with y = x - x0 is linear in (g - x0) with y(0) = v(0) = 0, so the whole path
    # scales about x0 by (g' - x0) / (g - x0), to round-off.
    t, y = paper_demo()
    dmp = DMP.learn(t, y, formulation="original")
    base = dmp.rollout(t)
    moved = dmp.rollout(t, goal=1.5)
    assert np.allclose(moved - y[0], 1.5 * (base - y[0]), atol=1e-9, rtol=0)


def test_bio_goal_attractor_passes_shape_attractor_at_tau_ln2_over_alpha():
    t, y = reach_demo()
    for alpha in (4.0, 6.0):
        dmp = DMP.learn(t, y, formulation="bio", alpha=alpha)
        crossing = dmp.tau * math.log(2.0) / alpha
        w_goal = dmp.goal_attractor_weight([crossing - 1e-6, crossing, crossing + 1e-6])[:, 0]
        w_shape = 1.0 - w_goal  # eq 5: s and 1 - s
        assert w_goal[1] == pytest.approx(0.5, abs=1e-12)
        assert w_goal[0] < w_shape[0] and w_goal[2] > w_shape[2]
    assert math.log(2.0) / 4.0 == pytest.approx(0.173, abs=5e-4)  # the paper's 0.173 tau


def test_decoupled_ignores_a_goal_change_until_mu_minus_three_sigma_then_converges():
    # Until u = mu - 3 sigma, w_g <= Phi(-3) = 0.00135: the goal attractor has had almost no
    # influence (its double integral is ~1e-4 sigma^2 K dg), far inside the 1 % required.
    t, y = paper_demo()
    mu, sigma = 0.5, 0.05
    dmp = DMP.learn(t, y, formulation="decoupled", mu=mu, sigma=sigma)
    t_long = np.linspace(0.0, 3.0, 1501)
    base = dmp.rollout(t_long)
    moved = dmp.rollout(t_long, goal=1.5)
    change = 1.5 - 1.0
    early = t_long <= (mu - 3 * sigma) * dmp.tau
    assert np.max(np.abs(moved[early] - base[early])) < 0.01 * change
    assert abs(moved[-1] - 1.5) < 1e-3 * change


@pytest.mark.parametrize("formulation", ["bio", "decoupled"])
def test_goal_change_response_does_not_depend_on_the_learned_shape(formulation):
    # bio and decoupled are linear in (x, v, g) with the forcing entering additively: the
    # response to a goal change is the same for any demonstration (superposition).
    t, y1 = paper_demo()
    y2 = 0.4 * min_jerk(t) - 0.2 * np.sin(2 * np.pi * t) ** 2 + 0.1
    goal_change = 0.5
    differences = []
    for y in (y1, y2):
        dmp = DMP.learn(t, y, formulation=formulation)
        differences.append(dmp.rollout(t, goal=dmp.goal + goal_change) - dmp.rollout(t))
    assert np.allclose(differences[0], differences[1], atol=1e-9 * goal_change, rtol=0)
    # ...whereas the original formulation scales its learned shape with the goal
    dmps = [DMP.learn(t, y, formulation="original") for y in (y1, y2)]
    diff_original = [d.rollout(t, goal=d.goal + goal_change) - d.rollout(t) for d in dmps]
    assert np.max(np.abs(diff_original[0] - diff_original[1])) > 0.05 * goal_change


@pytest.mark.parametrize("K", [150.0, 400.0])
def test_goal_velocity_term_removes_the_lag_behind_a_constant_speed_goal(K):
    # Once w_g = 1, eq 11 in steady state (x' = c, v = tau c, v' = 0):
    # 0 = K (g - x) + kv tau c - D tau c  =>  lag g - x = (D - kv) tau c / K.
    t, y = paper_demo()
    speed = 0.4
    t_eval = np.linspace(0.0, 4.0, 4001)
    goal = (1.0 + speed * t_eval)[:, None]
    velocity = np.full_like(goal, speed)
    lags = {}
    for kv_name in ("zero", "D"):
        dmp = DMP.learn(t, y, formulation="decoupled", K=K)
        dmp = dmp.with_parameters(kv=dmp.D if kv_name == "D" else 0.0)
        path = dmp.rollout(t_eval, goal=goal, goal_velocity=velocity)
        # the goal is held over each step (zero-order hold, causal): on average it is half a
        # step late, so measure the lag from the goal half a step back
        step = t_eval[1] - t_eval[0]
        lags[kv_name] = goal[-1, 0] - speed * step / 2 - path[-1]
    expected = dmp.D * dmp.tau * speed / K
    # transient after w_g = 1 decays like exp(-sqrt(K) t / tau): < 1e-6 of the lag by t = 4
    assert lags["zero"] == pytest.approx(expected, rel=1e-3)
    assert abs(lags["D"]) < 1e-3 * expected


def test_step_and_rollout_agree_with_a_moving_goal_and_irregular_steps():
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation="decoupled", kv=5.0)
    rng = np.random.default_rng(0)
    t_eval = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.004, 600))])
    goal = y[-1] + 0.05 * np.column_stack([np.sin(t_eval), np.cos(2 * t_eval), t_eval])
    velocity = 0.05 * np.column_stack(
        [np.cos(t_eval), -2 * np.sin(2 * t_eval), np.ones_like(t_eval)]
    )
    expected = dmp.rollout(t_eval, goal=goal, goal_velocity=velocity)
    integrator = dmp.start()
    got = [integrator.position]
    for k in range(len(t_eval) - 1):
        got.append(integrator.step(t_eval[k + 1] - t_eval[k], goal[k], velocity[k]))
    assert np.allclose(np.array(got), expected, atol=1e-12, rtol=0)
    assert integrator.time == pytest.approx(t_eval[-1], abs=1e-12)
    # mocap-like periods (a fixed 10 ms, sometimes jittered) with the default velocity
    periods = np.where(rng.random(300) < 0.5, 0.01, rng.uniform(0.008, 0.012, 300))
    t_eval = np.concatenate([[0.0], np.cumsum(periods)])
    goal = y[-1] + 0.05 * np.sin(t_eval)[:, None]
    expected = dmp.rollout(t_eval, goal=goal)
    integrator = dmp.start()
    steps = zip(periods, goal[:-1], strict=True)
    got = [integrator.position] + [integrator.step(h, g) for h, g in steps]
    assert np.allclose(np.array(got), expected, atol=1e-12, rtol=0)
    # a fixed period (the chunked fast path) and the default backward-difference velocity
    t_fixed = np.arange(2000) * 0.002
    goal_fixed = y[-1] + 0.1 * np.column_stack([t_fixed, t_fixed**2, -t_fixed])
    expected = dmp.rollout(t_fixed, goal=goal_fixed)
    integrator = dmp.start(goal=goal_fixed[0])
    got = [integrator.position] + [integrator.step(0.002, g) for g in goal_fixed[:-1]]
    assert np.allclose(np.array(got), expected, atol=1e-12, rtol=0)


def test_step_past_its_table_agrees_with_rollout_once_settled():
    # a node tracking a still hand runs far past the table (4 tau): the maps there are
    # computed in chunks, and once they stop changing the last one is reused
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation="decoupled", kv=5.0)
    dt = 0.002
    dmp.step_table(dt)
    t_eval = np.arange(round(12 * dmp.tau / dt) + 1) * dt
    goal = y[-1] + 0.05 * np.column_stack([np.sin(t_eval), np.cos(t_eval), 0.1 * t_eval])
    expected = dmp.rollout(t_eval, goal=goal)
    integrator = dmp.start(goal=goal[0])
    got = [integrator.position] + [integrator.step(dt, g) for g in goal[:-1]]
    assert np.allclose(np.array(got), expected, atol=1e-12, rtol=0)
    assert integrator._settled is not None  # the reuse happened (else the test says nothing)


@pytest.mark.parametrize("n_dims", [1, 2, 3, 7])
def test_affine_step_kernel_is_the_step_map(n_dims):
    from dmp_handover.dmp.integrator import ROW_WIDTH, affine_step_kernel

    rng = np.random.default_rng(n_dims)
    row = rng.normal(size=(n_dims, ROW_WIDTH))
    x, v, g, gd, x0 = rng.normal(size=(5, n_dims))
    xs, vs, total = affine_step_kernel(n_dims)(
        row.ravel().tolist(), x.tolist(), v.tolist(), g.tolist(), gd.tolist(), x0.tolist()
    )
    inputs = np.stack([x, v, g, gd, x0, np.ones(n_dims)], axis=1)
    expected_x = np.einsum("dk,dk->d", row[:, [0, 1, 4, 5, 6, 7]], inputs)
    expected_v = np.einsum("dk,dk->d", row[:, [2, 3, 8, 9, 10, 11]], inputs)
    assert np.allclose(xs, expected_x, rtol=1e-14, atol=1e-14)
    assert np.allclose(vs, expected_v, rtol=1e-14, atol=1e-14)
    assert total == pytest.approx(expected_x.sum() + expected_v.sum(), rel=1e-12, abs=1e-12)
    with pytest.raises((TypeError, ValueError)):
        affine_step_kernel(n_dims)(row.ravel().tolist(), x.tolist(), v.tolist(),
                                   g.tolist()[:-1] if n_dims > 1 else [], gd.tolist(), x0.tolist())


def test_online_state_accessors():
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation="decoupled", mu=[0.6, 0.7, 0.8], sigma=[0.05, 0.1, 0.05])
    integrator = dmp.start()
    for _ in range(350):
        integrator.step(0.002, dmp.goal)
    assert integrator.time == pytest.approx(0.7)
    assert integrator.phase == pytest.approx(math.exp(-4.0 * 0.7))
    expected_w = goal_weight(0.7, np.array([0.6, 0.7, 0.8]), np.array([0.05, 0.1, 0.05]))
    assert np.allclose(integrator.weighting, expected_w)
    assert integrator.weighting[1] == pytest.approx(0.5 * linear_term(0.7))
    # velocity is dx/dt: compare with a finite difference of the positions
    before = integrator.position
    after = integrator.step(1e-5, dmp.goal)
    assert np.allclose((after - before) / 1e-5, integrator.velocity, rtol=1e-3, atol=1e-6)


def test_weighting_of_fig4_keeps_the_shape_attractor_alive_until_tau():
    u = np.linspace(0.0, 1.0, 1001)[:-1]
    w = goal_weight(u, 0.7, 0.05)
    assert np.all(1.0 - w > 0.0)
    assert linear_term(0.0) == pytest.approx(0.9) and linear_term(1.0) == pytest.approx(1.0)
    assert np.all(w <= goal_weight(u, 0.7, 0.05, linear=False))
    assert goal_weight(2.0, 0.7, 0.05) == pytest.approx(1.0)


def test_basis_centres_are_spread_evenly_in_time():
    basis = GaussianBasis(10, 4.0)
    times = -np.log(basis.centres) / 4.0
    assert np.allclose(np.diff(times), 1.0 / 9.0)
    normalised = basis.normalised(np.linspace(1e-6, 1.0, 50))
    assert np.allclose(normalised.sum(axis=1), 1.0)


def test_one_dimensional_in_and_out():
    t, y = paper_demo()
    dmp = DMP.learn(t, y)
    assert dmp.n_dims == 1
    assert dmp.rollout(t).shape == t.shape
    assert dmp.rollout(t, goal=np.full(t.shape, 1.2)).shape == t.shape
    assert dmp.start().step(0.01, 1.2).shape == (1,)


def test_with_parameters_relearns():
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation="decoupled", K=150.0)
    stiffer = dmp.with_parameters(K=600.0)
    assert stiffer.D == pytest.approx(2 * math.sqrt(600.0))
    assert np.max(np.abs(stiffer.rollout(t) - y)) < 0.005 * np.ptp(y)
    assert dmp.with_parameters(kv=3.0).kv == 3.0
    with pytest.raises(ValueError, match="unknown"):
        dmp.with_parameters(stiffness=3.0)


def test_save_load_round_trip(tmp_path):
    t, y = reach_demo()
    dmp = DMP.learn(t, y, formulation="decoupled", kv=4.0, mu=[0.6, 0.7, 0.8],
                    metadata={"frame": "lwr_base"})
    path = dmp.save(tmp_path / "dmp.yaml")
    loaded = DMP.load(path)
    assert "decoupled" in path.read_text()
    assert loaded.metadata == {"frame": "lwr_base"}
    for name in ("K", "D", "alpha", "kv", "tau", "n_basis", "formulation"):
        assert getattr(loaded, name) == getattr(dmp, name)
    assert np.array_equal(loaded.weights, dmp.weights)
    goal = y[-1] + 0.1
    assert np.array_equal(loaded.rollout(t, goal=goal), dmp.rollout(t, goal=goal))


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("formulation: [unclosed")
    with pytest.raises(ValueError, match=r"bad\.yaml"):
        DMP.load(bad)
    bad.write_text("format: something_else\n")
    with pytest.raises(ValueError, match=r"bad\.yaml.*format"):
        DMP.load(bad)
    with pytest.raises(ValueError, match=r"missing\.yaml"):
        DMP.load(tmp_path / "missing.yaml")
    binary = tmp_path / "weights.npz"  # a binary file given by mistake
    binary.write_bytes(b"PK\x03\x04\x14\x00\x00\x00\x08\x00\xff\xfe\x00")
    with pytest.raises(InputError, match=r"weights\.npz: not a text file"):
        DMP.load(binary)


def test_goal_velocity_estimator_is_exact_on_a_ramp_and_causal():
    estimator = GoalVelocityEstimator(2, cutoff_hz=5.0)
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.005, 0.02, 200))
    velocity = np.array([0.5, -0.2])
    for t in times:
        estimate = estimator.update(t, velocity * t)
    # the filter converges geometrically (time constant 32 ms) on the exact ramp slope
    assert np.allclose(estimate, velocity, rtol=1e-9)
    # time going back (a looping recording) restarts it instead of using a negative dt
    assert np.allclose(estimator.update(0.0, [0.0, 0.0]), 0.0)
    with pytest.raises(ValueError, match="goal"):
        estimator.update(1.0, [np.nan, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"t": [0.0, 0.5, 0.5, 1.0]}, "t must be strictly increasing"),
        ({"t": [0.0, np.nan, 0.6, 1.0]}, "t must be finite"),
        ({"t": [0.0, 0.3, 0.3 + 1e-16, 1.0]}, "duplicate"),
        ({"y": [0.0, 1.0, 2.0]}, "y must have shape"),
        ({"y": [0.0, np.inf, 1.0, 2.0]}, "y must be finite"),
        ({"formulation": "hoffmann"}, "formulation"),
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": [0.05, 0.05]}, "sigma"),
        ({"K": -1.0}, "K"),
        ({"D": -1.0}, "D"),
        ({"alpha": 0.0}, "alpha"),
        ({"n_basis": 5}, "fewer than n_basis"),
        ({"n_basis": 0}, "n_basis"),
        ({"kv": 2.0, "formulation": "bio"}, "kv"),
        ({"kv": np.nan}, "kv"),
    ],
)
def test_learn_rejects_bad_arguments(kwargs, match):
    args = {"t": [0.0, 0.3, 0.6, 1.0], "y": [0.0, 0.2, 0.8, 1.0], "n_basis": 3}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        DMP.learn(**args)


def test_rollout_and_step_reject_bad_arguments():
    t, y = reach_demo(n=101)
    dmp = DMP.learn(t, y)
    with pytest.raises(ValueError, match="t_eval must start at 0"):
        dmp.rollout(t + 1.0)
    with pytest.raises(ValueError, match="goal must have shape"):
        dmp.rollout(t, goal=np.zeros(2))
    with pytest.raises(ValueError, match="x0"):
        dmp.rollout(t, x0=[np.nan, 0.0, 0.0])
    integrator = dmp.start()
    with pytest.raises(ValueError, match="dt"):
        integrator.step(-0.001, dmp.goal)
    with pytest.raises(ValueError, match="goal"):
        integrator.step(0.001, [0.0, np.nan, 0.0])
    # the hot path checks its inputs on the result: every bad input still names itself, and
    # a refused step leaves the state where it was
    integrator.step(0.001, dmp.goal)
    before = (integrator.position, integrator.time)
    bad_steps = [
        ((0.001, np.zeros(4)), "goal must have 3 entries"),
        ((0.001, np.array([0.0, np.inf, 0.0])), "goal must be finite"),
        ((0.001, ["a", "b", "c"]), "goal must be 3 numbers"),
        ((0.001, None), "goal must have 3 entries"),
        ((0.001, dmp.goal, np.array([0.0, np.nan, 0.0])), "goal_velocity must be finite"),
        ((0.001, dmp.goal, [0.0, 0.0]), "goal_velocity must have 3 entries"),
        ((math.nan, dmp.goal), "dt must be a positive finite"),
    ]
    for args, match in bad_steps:
        with pytest.raises(ValueError, match=match):
            integrator.step(*args)
        assert np.array_equal(integrator.position, before[0]) and integrator.time == before[1]
    with pytest.raises(ValueError, match="original"):
        DMP.learn(t, np.column_stack([y[:, 0], np.sin(np.pi * t)]), formulation="original")


def test_goal_velocity_update_many_is_update_in_turn():
    from dmp_handover.dmp import GoalVelocityEstimator

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.04, 300))
    t[100] = t[99]  # a repeated stamp (ignored)
    t[200:] -= 1.0  # time going back (restart)
    goals = np.cumsum(rng.normal(0.0, 0.01, (300, 3)), axis=0)
    one = GoalVelocityEstimator(3, cutoff_hz=4.0)
    expected = np.array([one.update(ti, gi) for ti, gi in zip(t, goals, strict=True)])
    many = GoalVelocityEstimator(3, cutoff_hz=4.0)
    first, second = many.update_many(t[:150], goals[:150]), many.update_many(t[150:], goals[150:])
    got = np.vstack([first, second])
    assert np.array_equal(got, expected)  # the same arithmetic: bit for bit
    assert np.array_equal(many.velocity, one.velocity)
    with pytest.raises(ValueError, match="finite"):
        many.update_many([1.0, np.nan], [[0.0] * 3, [0.0] * 3])
