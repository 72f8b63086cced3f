"""Metrics of docs/metrics.md against values computed by hand on tiny synthetic paths."""

import numpy as np
import pytest

from dmp_handover.experiment import metrics


def straight_line(n=101, duration=1.0, start=(0.0, 0.0, 0.0), end=(0.3, 0.4, 0.0)):
    t = np.linspace(0.0, duration, n)
    u = (t / duration)[:, None]
    return t, np.asarray(start) + u * (np.asarray(end) - np.asarray(start))


def test_reversal_of_a_straight_line_is_zero():
    _, path = straight_line()
    assert metrics.reversal(path) == pytest.approx(0.0, abs=1e-15)


def test_reversal_of_a_path_that_turns_back_by_a_known_amount():
    # x: 0 -> 1 -> 0.8 travels 0.2 back. y: 0 -> -0.5 -> 0 -> 0.1 has net +0.1, TV 1.1, so it
    # travels (1.1 - 0.1) / 2 = 0.5 against its net direction (the whole first leg, 0.5).
    # z: monotonic, 0. Total 0.7.
    path = np.array(
        [
            [0.0, 0.0, 0.0],
            [1.0, -0.5, 0.1],
            [0.8, 0.0, 0.2],
            [0.8, 0.1, 0.3],
        ]
    )
    assert metrics.reversal(path) == pytest.approx(0.7, abs=1e-12)


def test_reversal_is_dense_sampling_independent():
    # the same turn back sampled finely: x = sin(pi u) * 1.0 over u in [0, 0.75] goes 0 -> 1 ->
    # sin(0.75 pi) = 0.7071; it travels 1 - 0.7071 back.
    u = np.linspace(0.0, 0.75, 10001)
    x = np.sin(np.pi * u)
    expected = 1.0 - np.sin(0.75 * np.pi)
    assert metrics.reversal(x) == pytest.approx(expected, abs=1e-6)


def test_reversal_of_a_return_trip_is_half_its_length():
    # 0 -> 1 -> 0: no net displacement, the split between "with" and "against" is symmetric.
    assert metrics.reversal(np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)


def test_rmse_of_a_constant_offset_is_the_offset():
    t, path = straight_line()
    ref = path + np.array([0.0, 0.0, 0.05])
    assert metrics.rmse(t, path, t, ref) == pytest.approx(0.05, abs=1e-12)


def test_rmse_uses_only_the_common_window_and_interpolates_the_reference():
    # generated over [0, 2] s, reference over [0.5, 1.5] s sampled coarsely; on a straight line
    # linear interpolation is exact, so a reference 3 cm to the side gives exactly 3 cm.
    t, path = straight_line(n=201, duration=2.0, end=(2.0, 0.0, 0.0))
    t_ref = np.linspace(0.5, 1.5, 7)
    ref = np.column_stack([t_ref, np.full(7, 0.03), np.zeros(7)])
    assert metrics.rmse(t, path, t_ref, ref) == pytest.approx(0.03, abs=1e-12)


def test_rmse_by_hand_for_a_growing_error():
    # error e(t) = t (m) on t = 0, 0.5, 1: RMS = sqrt((0 + 0.25 + 1) / 3)
    t = np.array([0.0, 0.5, 1.0])
    gen = np.zeros((3, 3))
    ref = np.column_stack([t, np.zeros(3), np.zeros(3)])
    assert metrics.rmse(t, gen, t, ref) == pytest.approx(np.sqrt(1.25 / 3.0))


def test_rmse_without_common_window_raises():
    t, path = straight_line()
    with pytest.raises(ValueError, match="common time window"):
        metrics.rmse(t, path, t + 5.0, path)


def test_final_error_at_exchange_time():
    t, path = straight_line(end=(1.0, 0.0, 0.0))  # x = t
    observed = np.column_stack([np.full_like(t, 0.5), np.full_like(t, 0.04), np.zeros_like(t)])
    # at t = 0.5 the generated hand is at (0.5, 0, 0), the observed at (0.5, 0.04, 0)
    assert metrics.final_error(t, path, t, observed, 0.5) == pytest.approx(0.04, abs=1e-12)


def test_final_error_averages_marker_noise_out():
    # observed hand at rest 0.1 m from the generated hand, with 5 mm white noise per axis. The
    # centred linear fit over +-50 ms at 100 Hz uses n = 11 samples (symmetric about the query,
    # so intercept and slope are uncorrelated): intercept std = 5 mm / sqrt(11) = 1.5 mm per axis.
    # The error is ~ |0.1 + n_x| (the side components add only (2 * 1.5e-3**2) / (2 * 0.1) m):
    # std ~1.5 mm, mean 0.1 m within 1.5 mm / sqrt(200) ~ 0.1 mm. A raw sample would scatter 5 mm.
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 1.0, 0.01)
    gen = np.zeros((t.size, 3))
    errors = []
    for _ in range(200):
        obs = np.array([0.1, 0.0, 0.0]) + rng.normal(0.0, 0.005, (t.size, 3))
        errors.append(metrics.final_error(t, gen, t, obs, 0.5))
    errors = np.asarray(errors)
    assert abs(np.mean(errors) - 0.1) < 0.0005  # 5 standard errors
    assert np.std(errors) < 0.0025  # well under the 5 mm of a raw sample


def test_smooth_track_is_exact_for_constant_velocity():
    t = np.linspace(0.0, 1.0, 101)
    track = np.column_stack([2.0 * t, -t, 0.5 + 0.0 * t])
    tq = np.array([0.3, 0.5, 0.995])
    np.testing.assert_allclose(metrics.smooth_track(t, track, tq), np.column_stack(
        [2.0 * tq, -tq, np.full(3, 0.5)]), atol=1e-12)


def test_smooth_track_equals_a_direct_least_squares_fit():
    # the closed form from cumulative sums against an explicit lstsq per query, on jittery
    # non-uniform samples with a gap; queries at the edges, in the gap and outside the track
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.015, 300)) + 10.0
    t[150:] += 0.3  # a gap longer than the window
    track = np.column_stack([np.sin(t), np.cos(2 * t), t]) + rng.normal(0.0, 1e-3, (300, 3))
    tq = np.concatenate([rng.uniform(t[0] - 0.1, t[-1] + 0.1, 200), [t[149] + 0.15]])
    h = metrics.SMOOTHING_HALF_WINDOW_S
    expected = metrics.interpolate_path(t, track, tq)
    for q, tt in enumerate(tq):
        w = np.abs(t - tt) <= h
        if w.sum() >= 2:
            design = np.column_stack([np.ones(w.sum()), t[w] - tt])
            expected[q] = np.linalg.lstsq(design, track[w], rcond=None)[0][0]
    np.testing.assert_allclose(metrics.smooth_track(t, track, tq), expected, atol=1e-9)


def test_time_to_goal_on_an_exponential_approach():
    # generated x(t) = 0.1 exp(-t / 0.2) approaching a goal at rest at 0: it enters and stays in
    # the 2 cm ball at t = 0.2 ln(0.1 / 0.02) = 0.3219 s; sampled every 1 ms, the first sample
    # inside is within 1 ms after that.
    t = np.arange(0.0, 2.0, 0.001)
    gen = np.column_stack([0.1 * np.exp(-t / 0.2), np.zeros_like(t), np.zeros_like(t)])
    obs = np.zeros_like(gen)
    ttg = metrics.time_to_goal(t, gen, t, obs)
    expected = 0.2 * np.log(5.0)
    assert expected <= ttg <= expected + 0.001


def test_time_to_goal_requires_staying_and_counts_from_start():
    t = np.arange(0.0, 1.0, 0.01)
    x = np.full_like(t, 0.1)
    x[(t >= 0.2) & (t < 0.3)] = 0.0  # in, then out again
    x[t >= 0.6] = 0.01  # in for good from t = 0.6
    gen = np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])
    obs = np.zeros_like(gen)
    assert metrics.time_to_goal(t, gen, t, obs, t_start=0.1) == pytest.approx(0.5)


def test_time_to_goal_is_none_if_never_reached():
    t, path = straight_line()
    obs = path + np.array([0.0, 0.0, 0.1])
    assert metrics.time_to_goal(t, path, t, obs) is None


def test_peak_speed_of_a_straight_line():
    t, path = straight_line()  # 0.5 m in 1 s
    assert metrics.peak_speed(t, path) == pytest.approx(0.5)


def test_closest_approach_time():
    t = np.linspace(0.0, 2.0, 201)
    a = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])
    b = np.column_stack([2.0 - t, np.full_like(t, 0.1), np.zeros_like(t)])
    assert metrics.closest_approach_time(t, a, t, b) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("t", "path", "match"),
    [
        (np.array([0.0, 1.0, 1.0]), np.zeros((3, 3)), "strictly increasing"),
        (np.array([0.0, 1.0]), np.zeros((3, 3)), "shape"),
        (np.array([0.0, 1.0]), np.array([[0.0, 0.0, np.nan], [0.0, 0.0, 0.0]]), "NaN"),
    ],
)
def test_bad_paths_are_rejected(t, path, match):
    with pytest.raises(ValueError, match=match):
        metrics.peak_speed(t, path)
