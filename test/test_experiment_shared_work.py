"""Work shared between formulations, settings and paths in ``evaluate`` gives the same numbers.

``evaluate`` plans each trial once (start, grid, held goal, goal-velocity estimate) and scores a
trial's paths together; these tests check that the results equal those of the per-path
functions (:func:`run_trial`, :func:`score` and the single-path metrics) bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from dmp_handover.experiment import evaluate, metrics
from dmp_handover.experiment.learn import (
    _butter_2,
    extract_demonstration,
    learn_demonstration,
    load_for_experiment,
    low_pass,
)


@pytest.fixture(scope="module")
def setup():
    """The demonstration's DMP, its four formulations and two prepared trials."""
    demo, bags = evaluate.resolve_bags(None, None)
    base = learn_demonstration(extract_demonstration(load_for_experiment(demo)))
    trials = [evaluate.load_trial(bag) for bag in bags[:2]]
    return base, evaluate.formulation_dmps(base, evaluate.DEFAULT_SETTINGS), trials


def test_planned_runs_equal_run_trial(setup):
    _, dmps, trials = setup
    for trial in trials:
        plan = evaluate.plan_trial(trial)
        for name in evaluate.FORMULATIONS:
            planned = evaluate.run_planned(dmps[name], plan, name)
            direct = evaluate.run_trial(dmps[name], trial, name)
            np.testing.assert_array_equal(planned.t, direct.t)
            np.testing.assert_array_equal(planned.position, direct.position)


def test_a_plan_without_the_estimate_refuses_decoupled_kv(setup):
    _, dmps, trials = setup
    plan = evaluate.plan_trial(trials[0], goal_velocity=False)
    assert plan.estimated is None
    evaluate.run_planned(dmps["decoupled"], plan, "decoupled")
    with pytest.raises(ValueError, match="goal-velocity estimate"):
        evaluate.run_planned(dmps["decoupled_kv"], plan, "decoupled_kv")


def test_scoring_paths_together_equals_scoring_each(setup):
    _, dmps, trials = setup
    for trial in trials:
        paths = [evaluate.run_trial(dmps[n], trial, n) for n in evaluate.FORMULATIONS]
        together = evaluate.score_paths(trial, paths)
        assert together == [evaluate.score(trial, p) for p in paths]  # exact, key order too
        assert [list(r) for r in together] == [list(evaluate.score(trial, paths[0]))] * 4
    # paths on different grids are scored one by one
    short = evaluate.DrivenPath(paths[0].t[:-5], paths[0].position[:-5])
    assert evaluate.score_paths(trials[-1], [paths[0], short]) == [
        evaluate.score(trials[-1], paths[0]),
        evaluate.score(trials[-1], short),
    ]
    assert evaluate.score_paths(trials[-1], []) == []


def test_evaluate_trials_with_and_without_given_plans(setup):
    base, _, trials = setup
    settings = evaluate.DEFAULT_SETTINGS
    offset = evaluate.exchange_offset_of(base)
    plans = [evaluate.plan_trial(t, goal_offset=offset) for t in trials]
    rows, _ = evaluate.evaluate_trials(base, trials, settings)
    assert evaluate.evaluate_trials(base, trials, settings, plans=plans)[0] == rows
    only = evaluate.evaluate_trials(base, trials, settings, ("decoupled",))[0]
    assert only == [r for r in rows if r["formulation"] == "decoupled"]
    with pytest.raises(ValueError, match="plans"):
        evaluate.evaluate_trials(base, trials, settings, plans=plans[:1])


def test_metrics_of_many_paths_equal_the_single_path_metrics():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 101)
    t_obs = np.sort(rng.uniform(-0.05, 1.05, 90))
    observed = np.column_stack([np.sin(t_obs), np.cos(t_obs), t_obs]) + rng.normal(0, 1e-3, (90, 3))
    goal = np.column_stack([np.sin(t), np.cos(t), t])
    paths = [goal + rng.normal(0.0, s, goal.shape) for s in (0.001, 0.01, 0.05)]
    paths.append(goal * np.linspace(0.0, 1.0, t.size)[:, None])  # reaches only at the end
    assert metrics.rmse_many(t, paths, t_obs, observed) == [
        metrics.rmse(t, p, t_obs, observed) for p in paths
    ]
    assert metrics.final_error_many(t, paths, t_obs, observed, 0.7) == [
        metrics.final_error(t, p, t_obs, observed, 0.7) for p in paths
    ]
    many = metrics.time_to_goal_many(t, paths, t_obs, observed, t_start=0.1)
    assert many == [metrics.time_to_goal(t, p, t_obs, observed, t_start=0.1) for p in paths]
    assert many[0] is not None
    for function in (metrics.rmse_many, metrics.time_to_goal_many):
        assert function(t, [], t_obs, observed) == []
    with pytest.raises(ValueError, match="generated"):
        metrics.rmse_many(t, [paths[0], paths[1][:-1]], t_obs, observed)
    with pytest.raises(ValueError, match="outside"):
        metrics.final_error_many(t, paths, t_obs, observed, 2.0)


def test_low_pass_filter_design_is_cached_and_unchanged():
    from scipy.signal import butter

    b, a = _butter_2(0.16)
    expected_b, expected_a = butter(2, 0.16)
    np.testing.assert_array_equal(b, expected_b)
    np.testing.assert_array_equal(a, expected_a)
    assert _butter_2(0.16)[0] is b and not b.flags.writeable
    t = np.arange(0.0, 1.0, 0.01)
    x = np.column_stack([np.sin(5 * t), t, t**2])
    from scipy.signal import filtfilt

    np.testing.assert_allclose(
        low_pass(t, x, 8.0), filtfilt(*butter(2, 8.0 / 50.0), x, axis=0), rtol=0, atol=1e-12
    )
