"""The reach predictor: where and when the giver's reach ends, causally.

Synthetic reaches of the two models the predictor fits; tolerances from the grid's resolution
(durations on a log grid refined twice: a half cell is 2.2 % of T) and the noise.
"""

import math

import numpy as np
import pytest
from scipy.special import ndtr

from dmp_handover.perception.reach_prediction import (
    ReachPredictor,
    ReachPredictorConfig,
    minimum_jerk,
)

START = np.array([-0.55, -0.25, -0.20])
END = np.array([-0.15, -0.05, 0.00])  # 0.45 m away
AMPLITUDE = float(np.linalg.norm(END - START))
NOISE = 0.001  # m per axis: mocap


def minimum_jerk_reach(t, t0=0.4, duration=1.1, start=START, end=END):
    return start + (end - start) * minimum_jerk((t - t0) / duration)[:, None]


def lognormal_reach(t, t0=0.4, duration=1.1, sigma=0.3):
    since = np.maximum(t - t0, 1e-12)
    m = np.where(t > t0, ndtr((np.log(since) - np.log(duration)) / sigma + 2.0), 0.0)
    return START + (END - START) * m[:, None]


def feed(predictor, t, x):
    return [predictor.update(ti, xi) for ti, xi in zip(t, x, strict=True)]


def noisy(x, seed=0):
    return x + np.random.default_rng(seed).normal(0.0, NOISE, x.shape)


T = np.arange(0.0, 2.5, 1 / 200)  # 200 Hz mocap


def test_recovers_a_minimum_jerk_reach_from_its_first_70_percent():
    t0, duration = 0.4, 1.1
    predictor = ReachPredictor(config=ReachPredictorConfig(profile="minimum_jerk"))
    estimates = feed(predictor, T, noisy(minimum_jerk_reach(T, t0, duration)))
    e = estimates[int((t0 + 0.7 * duration) * 200)]
    assert e.reliable and e.reason == "fit"
    # the fit is polished off the grid: what is left is the noise of 1 mm over ~40 samples
    # (stored at 50 Hz) extrapolated to the end (a factor of a few): well under 1 cm
    assert np.linalg.norm(e.endpoint - END) < 0.01
    # arrival (within 2 cm of the end): m(tau) = 1 - 0.02 / 0.45
    tau_a = np.interp(1 - 0.02 / AMPLITUDE, minimum_jerk(np.linspace(0, 1, 10001)),
                      np.linspace(0, 1, 10001))
    assert abs(e.arrival_time - (t0 + tau_a * duration)) < 0.02
    assert abs(e.duration - duration) < 0.02 * duration
    # the reported spread is not smaller than the error it describes
    assert np.linalg.norm(e.endpoint - END) <= 3 * np.linalg.norm(e.endpoint_std) + 0.005


def test_recovers_a_lognormal_reach_late_in_the_reach():
    # the lognormal fit is less well determined than minimum jerk mid-reach (its start and its
    # asymmetry trade off, more so for a reach already under way at the first sample): at 80 %
    # of the reach it is nearer the end than the hand is, and within 4 cm
    t0, duration = -0.2, 1.2  # the reach began 0.2 s before the first sample
    estimates = feed(ReachPredictor(), T, noisy(lognormal_reach(T, t0, duration)))
    e = estimates[int((t0 + 0.8 * duration) * 200)]
    assert e.reliable
    error = np.linalg.norm(e.endpoint - END)
    assert error < 0.04 and error < np.linalg.norm(e.hand - END)
    assert e.endpoint_std.shape == (3,) and np.all(np.isfinite(e.endpoint_std))


def test_the_predicted_goal_is_never_farther_than_the_hand_mid_reach():
    t0, duration = 0.4, 1.1
    config = ReachPredictorConfig(profile="minimum_jerk")
    estimates = feed(ReachPredictor(config=config), T, noisy(minimum_jerk_reach(T, t0, duration)))
    closer = []
    for fraction in (0.5, 0.6, 0.7, 0.8):
        e = estimates[int((t0 + fraction * duration) * 200)]
        assert np.linalg.norm(e.goal - END) <= np.linalg.norm(e.hand - END) + 1e-9
        closer.append(np.linalg.norm(e.goal - END) < 0.5 * np.linalg.norm(e.hand - END))
    assert any(closer)


def test_at_rest_it_falls_back_to_the_observed_hand():
    x = noisy(np.broadcast_to(START, (len(T), 3)).copy())
    estimates = feed(ReachPredictor(), T, x)
    assert all(e.confidence == 0.0 for e in estimates)
    assert all(np.array_equal(e.goal, e.hand) for e in estimates)
    assert estimates[-1].reason == "rest"


def test_too_early_in_the_reach_it_falls_back():
    t0 = 0.4
    estimates = feed(ReachPredictor(), T, noisy(minimum_jerk_reach(T, t0, 1.1)))
    early = [e for e in estimates if e.time < t0 + 0.15]
    assert all(not e.reliable for e in early)
    assert all(np.array_equal(e.goal, e.hand) for e in early)


def test_a_corrective_sub_movement_restarts_the_fit():
    # the first reach stops short (at rest 0.1 m before END), then a second one corrects it
    # (Meyer et al. 1988): the prediction must follow the second, not the first
    short = END - np.array([0.1, 0.0, 0.0])
    first = minimum_jerk_reach(T, 0.2, 0.9, START, short)
    second = minimum_jerk_reach(T, 1.05, 0.6, np.zeros(3), END - short)
    estimates = feed(ReachPredictor(), T, noisy(first + second))
    e = estimates[int((1.05 + 0.75 * 0.6) * 200)]
    # the first reach's end is 0.1 m away: a prediction, if any, is nearer the corrected end
    assert not e.reliable or np.linalg.norm(e.endpoint - END) < 0.05
    assert np.linalg.norm(e.goal - END) <= np.linalg.norm(e.hand - END) + 0.005


def test_causal_a_cut_recording_gives_the_same_estimates_up_to_the_cut():
    x = noisy(minimum_jerk_reach(T))
    full = feed(ReachPredictor(), T, x)
    cut = int(0.9 * 200)
    part = feed(ReachPredictor(), T[:cut], x[:cut])
    for a, b in zip(full[:cut], part, strict=True):
        for u, v in zip(a, b, strict=True):
            if isinstance(u, np.ndarray):
                assert np.array_equal(u, v)
            else:
                assert u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v))


def test_an_estimate_does_not_depend_on_how_often_it_was_refitted():
    """The refit keeps the coarse grid's sums from one fit of a movement to the next and only
    adds the new samples: refitting at every sample gives, at the end, the estimate of a
    predictor that fits once there (round-off aside)."""
    x = noisy(lognormal_reach(T))
    end = int(1.3 * 200)  # late in the reach (t0 0.4 s, 1.1 s long): a confident fit
    often = feed(ReachPredictor(config=ReachPredictorConfig(refit_period_s=0.005)),
                 T[:end], x[:end])[-1]
    # refits at the first sample (too early to fit) and at the last one
    once = feed(ReachPredictor(config=ReachPredictorConfig(refit_period_s=T[end - 1])),
                T[:end], x[:end])[-1]
    assert often.reason == once.reason == "fit"
    np.testing.assert_allclose(often.endpoint, once.endpoint, rtol=0, atol=1e-9)
    assert often.arrival_time == pytest.approx(once.arrival_time, abs=1e-9)
    assert often.confidence == pytest.approx(once.confidence, abs=1e-9)


def test_time_going_back_restarts():
    predictor = ReachPredictor()
    feed(predictor, T, minimum_jerk_reach(T))
    e = predictor.update(0.0, START)
    assert e.reason in ("too early", "rest") and not e.reliable


@pytest.mark.parametrize("position", [[0.0, 0.0], [0.0, math.nan, 0.0], "abc"])
def test_bad_samples_are_refused(position):
    with pytest.raises(ValueError, match="update"):
        ReachPredictor().update(0.0, position)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="profile"):
        ReachPredictorConfig(profile="cubic")
    with pytest.raises(ValueError, match="min_duration_s"):
        ReachPredictorConfig(min_duration_s=3.0)
