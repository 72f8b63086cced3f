"""Perception library: One Euro filter, onset detection, skeleton parsing, partner selection,
and the hand tracker that skeleton_adapter runs."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dmp_handover.perception import (
    HandTracker,
    JointMarker,
    OneEuroFilter,
    OnsetDetector,
    body_reference_point,
    detect_onset,
    parse_body_markers,
    select_partner,
    smoothing_factor,
)
from dmp_handover.recordings.azure_kinect import HAND_LEFT, HAND_RIGHT, marker_id
from dmp_handover.transforms import Transform

# ---------------------------------------------------------------------------------------------
# One Euro filter


def test_first_sample_passes_and_a_constant_stays_exact():
    f = OneEuroFilter(min_cutoff=1.0, beta=0.5, d_cutoff=1.0)
    x = np.array([0.3, -0.2, 1.1])
    for i in range(20):
        np.testing.assert_array_equal(f.filter(i * 0.033, x), x)


def test_with_beta_zero_it_is_the_first_order_low_pass_of_its_cutoff():
    # y_n = y_{n-1} + alpha (x_n - y_{n-1}) with alpha = 1 / (1 + tau/dt), tau = 1/(2 pi fc):
    # the unit step response after n samples is 1 - (1 - alpha)^n exactly.
    fc, dt = 2.0, 0.01
    alpha = 1.0 / (1.0 + 1.0 / (2 * math.pi * fc) / dt)
    assert smoothing_factor(dt, fc) == pytest.approx(alpha)
    f = OneEuroFilter(min_cutoff=fc, beta=0.0)
    f.filter(0.0, [0.0])
    for n in range(1, 30):
        y = f.filter(n * dt, [1.0])
        assert y[0] == pytest.approx(1.0 - (1.0 - alpha) ** n, rel=1e-12)


def test_non_uniform_sampling_uses_each_interval():
    f = OneEuroFilter(min_cutoff=1.5, beta=0.0)
    f.filter(0.0, [0.0])
    y1 = f.filter(0.01, [1.0])[0]
    y2 = f.filter(0.05, [1.0])[0]  # a 40 ms gap
    a1, a2 = smoothing_factor(0.01, 1.5), smoothing_factor(0.04, 1.5)
    assert y1 == pytest.approx(a1)
    assert y2 == pytest.approx(y1 + a2 * (1.0 - y1))


def test_beta_cuts_the_lag_of_a_moving_point_to_that_of_its_speed_cutoff():
    # A ramp at speed v: the raw-sample derivative is exactly v, so the cutoff settles at
    # fc = min_cutoff + beta * v and the steady-state lag of exponential smoothing is
    # v * dt * (1 - alpha) / alpha = v * tau(fc), tau = 1 / (2 pi fc).
    v, dt = 1.0, 0.01
    direction = np.array([0.6, 0.0, 0.8])
    lags = {}
    for beta in (0.0, 2.0):
        f = OneEuroFilter(min_cutoff=1.0, beta=beta, d_cutoff=1.0)
        for n in range(2000):  # 20 s: the derivative filter (tau 0.16 s) has long converged
            t = n * dt
            y = f.filter(t, v * t * direction)
        lags[beta] = float(np.linalg.norm(v * t * direction - y))
        fc = 1.0 + beta * v
        assert lags[beta] == pytest.approx(v / (2 * math.pi * fc), rel=1e-3)
    assert lags[2.0] < lags[0.0] / 2.5


def test_filter_commutes_with_rotations_of_the_frame():
    rng = np.random.default_rng(0)
    R = Transform.from_pose([0, 0, 0], [0.3, -0.4, 0.5, 0.7]).rotation
    f, g = OneEuroFilter(1.0, 3.0, 1.0), OneEuroFilter(1.0, 3.0, 1.0)
    p = np.cumsum(rng.normal(0.0, 0.01, (100, 3)), axis=0)
    for i, pi in enumerate(p):
        np.testing.assert_allclose(R @ f.filter(i * 0.033, pi), g.filter(i * 0.033, R @ pi),
                                   atol=1e-12)  # fmt: skip


def test_time_going_back_resets_instead_of_using_a_negative_dt():
    f = OneEuroFilter(min_cutoff=1.0, beta=1.0)
    for i in range(10):
        f.filter(1.0 + i * 0.03, [float(i)])
    np.testing.assert_array_equal(f.filter(0.5, [42.0]), [42.0])  # passes through: a reset
    np.testing.assert_array_equal(f.filter(0.5, [7.0]), [42.0])  # same time: state unchanged


def test_reset_and_parameter_checks():
    f = OneEuroFilter()
    f.filter(0.0, [1.0, 2.0])
    f.filter(0.1, [2.0, 3.0])
    f.reset()
    assert f.value is None
    np.testing.assert_array_equal(f.filter(0.2, [5.0, 5.0]), [5.0, 5.0])
    with pytest.raises(ValueError, match="x"):
        f.filter(0.3, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="x"):
        f.filter(0.3, [math.nan, 1.0])
    for name, value in (("min_cutoff", 0.0), ("beta", -1.0), ("d_cutoff", math.inf)):
        with pytest.raises(ValueError, match=name):
            OneEuroFilter(**{name: value})


# ---------------------------------------------------------------------------------------------
# Onset detection

RATE = 100.0
NOISE_M = 0.0005  # sub-millimetre mocap noise (std per axis)


def min_jerk_reach(t, t0, duration, amplitude, direction):
    s = np.clip((t - t0) / duration, 0.0, 1.0)
    return amplitude * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * direction


def crossing_time(t0, duration, amplitude, threshold):
    # speed = A/T * 30 s^2 (1-s)^2; first s in (0, 0.5) where it equals the threshold
    s = np.linspace(0.0, 0.5, 500_001)
    speed = amplitude / duration * 30 * s**2 * (1 - s) ** 2
    return t0 + duration * s[np.argmax(speed >= threshold)]


def noisy_reach(seed, gaps=True):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 4.0, 1.0 / RATE)
    direction = np.array([-0.8, 0.0, 0.6])
    p = np.array([0.5, 0.1, 1.2]) + min_jerk_reach(t, 1.5, 1.0, 0.35, direction)
    p = p + rng.normal(0.0, NOISE_M, p.shape)
    keep = np.ones(t.size, bool)
    if gaps:  # missing messages: a few gaps of 2-4 samples, one right at the onset
        for start in (60, 152, 170, 230, 300):
            keep[start : start + rng.integers(2, 5)] = False
    return t[keep], p[keep], direction


def test_onset_of_a_noisy_reach_with_gaps_is_where_speed_crosses_the_threshold():
    # Tolerance: the estimate is dated at window centres, one per sample (<= 10 ms late, and
    # up to a gap's length at the gap); the least-squares slope of the min-jerk cubic over a
    # half-width h = 0.05 s window is biased by p''' h^2 / 10 = (60 A / T^3) h^2 / 10 = 5 mm/s,
    # i.e. 5 ms at the crossing's acceleration ~1 m/s^2; noise ~5 mm/s adds ~5 ms per sigma.
    # 40 ms + 5 ms + 3 sigma 15 ms = 60 ms covers the gap at the onset; without gaps: 30 ms.
    expected = crossing_time(1.5, 1.0, 0.35, 0.05)
    for seed in range(3):
        t, p, _ = noisy_reach(seed)
        onset = detect_onset(t, p)
        assert onset is not None
        assert abs(onset - expected) < 0.06
        t, p, _ = noisy_reach(seed, gaps=False)
        assert abs(detect_onset(t, p) - expected) < 0.03


def test_a_still_point_with_mocap_noise_never_starts():
    # 1 mm noise: slope noise ~9.5 mm/s per axis (module docstring); threshold 0.05 m/s
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 20.0, 1.0 / RATE)
    p = np.array([0.2, 0.3, 1.0]) + rng.normal(0.0, 2 * NOISE_M, (t.size, 3))
    assert detect_onset(t, p) is None


def test_a_single_glitch_is_not_an_onset():
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    p = np.zeros((t.size, 3))
    p[150] = [0.01, 0.0, 0.0]  # one 1 cm outlier sample
    assert detect_onset(t, p) is None


def test_direction_counts_only_motion_toward_it():
    t, p, direction = noisy_reach(0, gaps=False)
    assert detect_onset(t, p, direction=direction) is not None
    assert detect_onset(t, p, direction=-direction) is None
    assert detect_onset(t, p, direction=[0.0, 1.0, 0.0]) is None


def test_online_detector_matches_the_offline_function_and_reports_once():
    t, p, direction = noisy_reach(2)
    detector = OnsetDetector(0.05, 0.1, direction=direction)
    fired = [detector.update(ti, pi) for ti, pi in zip(t, p, strict=True)]
    first = fired.index(True)
    assert all(fired[first:]) and not any(fired[:first])
    assert detector.onset_time == detect_onset(t, p, direction=direction)
    # The onset is dated before the detection (the duration has to pass first).
    assert detector.onset_time <= t[first] - 0.1 + 1e-9


def test_online_detector_resets_when_time_jumps_back_and_ignores_bad_samples():
    t, p, _ = noisy_reach(0, gaps=False)
    detector = OnsetDetector()
    for ti, pi in zip(t, p, strict=True):
        detector.update(ti, pi)
    assert detector.detected
    detector.reset()
    assert detector.update(math.nan, [0, 0, 0]) is False
    assert detector.update(0.0, [math.inf, 0, 0]) is False
    # moving at 0.2 m/s for 60 ms (< duration), then the clock jumps back: the history is
    # dropped (no estimate mixing both sides), the run starts over
    for k in range(7):
        detector.update(5.0 + 0.01 * k, [0.002 * k, 0.0, 0.0])
    assert detector.speed == pytest.approx(0.2)
    assert not detector.detected
    detector.update(1.0, [0.1, 0.0, 0.0])
    assert detector.speed is None
    # and no estimate until the samples span half a window (a 2-sample slope is too noisy)
    detector.update(1.01, [0.2, 0.0, 0.0])
    assert detector.speed is None


def test_detect_onset_checks_its_arguments():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="t"):
        detect_onset(t[::-1], np.zeros((t.size, 3)))
    with pytest.raises(ValueError, match="positions"):
        detect_onset(t, np.zeros((t.size - 1, 3)))
    with pytest.raises(ValueError, match="direction"):
        detect_onset(t, np.zeros((t.size, 3)), direction=[1.0, 0.0])
    with pytest.raises(ValueError, match="speed_threshold_mps"):
        detect_onset(t, np.zeros((t.size, 3)), speed_threshold_mps=0.0)


# ---------------------------------------------------------------------------------------------
# Skeleton markers

CAM = "depth_camera_link"


def body(body_id, offset, joints=(0, 2, HAND_RIGHT, HAND_LEFT), stamp_ns=1_000_000_000):
    return [
        JointMarker(marker_id(body_id, j), CAM, stamp_ns, tuple(np.add(offset, [0.01 * j, 0, 0])))
        for j in joints
    ]


def test_empty_message_gives_no_body():
    parsed = parse_body_markers([])
    assert parsed.bodies == {} and not parsed.rejected


def test_several_bodies_are_grouped_by_id():
    parsed = parse_body_markers(body(1, [0, 0, 2]) + body(7, [0.5, 0, 3]))
    assert sorted(parsed.bodies) == [1, 7]
    assert sorted(parsed.bodies[7]) == sorted([0, 2, HAND_RIGHT, HAND_LEFT])
    np.testing.assert_allclose(parsed.bodies[7][HAND_RIGHT].position, [0.5 + 0.15, 0, 3])


def test_duplicate_ids_are_dropped_as_ambiguous_and_the_rest_kept():
    markers = body(1, [0, 0, 2])
    markers += [markers[2]._replace(position=(9.0, 9.0, 9.0))] * 2  # HAND_RIGHT three times
    parsed = parse_body_markers(markers)
    assert HAND_RIGHT not in parsed.bodies[1]
    assert HAND_LEFT in parsed.bodies[1]
    assert parsed.rejected["duplicate id"] == 3


def test_unknown_joints_wrong_frames_bad_values_are_dropped():
    good = body(2, [0, 0, 2], joints=(HAND_RIGHT,))
    bad = [
        JointMarker(marker_id(2, 40), CAM, 1, (0.0, 0.0, 1.0)),  # joint 40 does not exist
        JointMarker(marker_id(2, 3), "camera_base", 1, (0.0, 0.0, 1.0)),
        JointMarker(marker_id(2, 4), CAM, 1, (math.nan, 0.0, 1.0)),
        JointMarker(marker_id(2, 5), CAM, 1, (math.inf, 0.0, 1.0)),
        JointMarker(-3, CAM, 1, (0.0, 0.0, 1.0)),
        JointMarker(marker_id(2, 6), CAM, 1, (0.0, 1.0)),
        JointMarker(marker_id(2, 7), CAM, 1, (1e200, 0.0, 1.0)),
    ]
    parsed = parse_body_markers(good + bad)
    assert list(parsed.bodies[2]) == [HAND_RIGHT]
    assert parsed.rejected == {
        "unknown joint": 1,
        "wrong frame": 1,
        "non-finite position": 3,
        "negative id": 1,
        "implausible position": 1,
    }
    # a leading slash on the frame is the same frame
    assert parse_body_markers([good[0]._replace(frame_id="/" + CAM)]).bodies


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(
                st.integers(-(2**31), 2**31 - 1),
                st.builds(marker_id, st.integers(0, 3), st.sampled_from([2, HAND_RIGHT])),
            ),
            st.sampled_from([CAM, CAM, "/" + CAM, "", "other"]),
            st.integers(0, 2**63 - 1),
            st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3),
        ),
        max_size=40,
    )
)
def test_no_marker_content_makes_parsing_or_tracking_raise(raw):
    markers = [JointMarker(*m) for m in raw]
    parse_body_markers(markers)
    tracker = HandTracker(Transform.identity(), beta=1.0)
    tracker.update(markers, receipt_ns=5)
    tracker.update(markers[::-1], receipt_ns=1)


def test_body_reference_is_the_chest_else_the_mean_of_joints():
    np.testing.assert_allclose(body_reference_point({2: [1, 2, 3], 15: [9, 9, 9]}), [1, 2, 3])
    np.testing.assert_allclose(body_reference_point({8: [0, 0, 0], 15: [2, 0, 4]}), [1, 0, 2])
    with pytest.raises(ValueError, match="joints"):
        body_reference_point({})


def test_partner_is_the_nearest_body_with_hysteresis_or_a_fixed_id():
    refs = {3: np.array([1.0, 0, 0]), 5: np.array([1.3, 0, 0])}
    assert select_partner(refs) == 3
    assert select_partner(refs, current=5, switch_margin_m=0.5) == 5  # within the margin: keep
    assert select_partner(refs, current=5, switch_margin_m=0.1) == 3  # clearly nearer: switch
    assert select_partner(refs, current=9, switch_margin_m=0.5) == 3  # current gone
    assert select_partner(refs, body_id=5) == 5
    assert select_partner(refs, body_id=4) is None
    assert select_partner({}) is None


# ---------------------------------------------------------------------------------------------
# Hand tracker (what skeleton_adapter runs)

# Camera 2 m in front of the robot facing it: camera z -> base -x, camera x -> base y,
# camera y (down) -> base -z.
CAMERA_IN_BASE = Transform(
    np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]), [2.0, 0.0, 0.5]
)


def frame(bodies, stamp_s):
    ns = round(stamp_s * 1e9)
    markers = []
    for body_id, offset in bodies.items():
        markers += body(body_id, offset, stamp_ns=ns)
    return markers


def test_tracker_publishes_the_chosen_hand_of_the_nearest_body_in_the_robot_frame():
    tracker = HandTracker(CAMERA_IN_BASE, hand="left", min_cutoff=1.0, beta=0.0)
    # body 4 is 1.5 m from the camera (0.5 m from the robot), body 1 is 0.5 m from the camera
    out = tracker.update(frame({1: [0.0, 0.0, 0.5], 4: [0.2, -0.1, 1.5]}, 10.0))
    assert out.body_id == 4
    hand_cam = np.array([0.2 + 0.01 * HAND_LEFT, -0.1, 1.5])
    # first sample of a track: unfiltered, exactly the transformed point R p + t
    np.testing.assert_allclose(out.position, CAMERA_IN_BASE.apply(hand_cam), atol=1e-12)
    np.testing.assert_allclose(out.position, [2.0 - 1.5, 0.2 + 0.08, 0.5 + 0.1], atol=1e-12)
    assert out.stamp_ns == 10_000_000_000
    assert out.orientation == (0.0, 0.0, 0.0, 1.0)
    # the next sample is filtered: between the old and the new position, alpha of the way
    moved = tracker.update(frame({1: [0.0, 0.0, 0.5], 4: [0.2, -0.1, 1.4]}, 10.1))
    alpha = smoothing_factor(0.1, 1.0)
    assert moved.position[0] == pytest.approx(0.5 + alpha * 0.1)


def test_tracker_loses_the_hand_after_the_timeout_and_restarts_unfiltered():
    tracker = HandTracker(CAMERA_IN_BASE, timeout_s=0.5, min_cutoff=0.5)
    assert tracker.update(frame({2: [0, 0, 1.5]}, 1.0)).position is not None
    assert tracker.update(frame({2: [0, 0, 1.6]}, 1.1)).position is not None
    nothing = tracker.update([], receipt_ns=1_300_000_000)  # empty messages: nothing stale
    assert nothing.position is None and not nothing.events
    no_hand = [m for m in frame({2: [0, 0, 1.6]}, 1.7) if m.marker_id % 100 != HAND_RIGHT]
    lost = tracker.update(no_hand)
    assert lost.position is None and any("lost" in e for e in lost.events)
    assert not tracker.tracking
    assert not tracker.update(no_hand).events  # logged once
    back = tracker.update(frame({2: [0.3, 0, 1.2]}, 2.0))
    np.testing.assert_allclose(
        back.position, CAMERA_IN_BASE.apply([0.3 + 0.15, 0, 1.2]), atol=1e-12
    )  # unfiltered: the filter was reset, nothing of the old track leaks in
    assert any("tracking" in e for e in back.events)


def test_tracker_resets_when_time_jumps_back():
    tracker = HandTracker(CAMERA_IN_BASE, min_cutoff=0.5)
    tracker.update(frame({2: [0, 0, 1.5]}, 5.0))
    tracker.update(frame({2: [0, 0, 1.6]}, 5.1))
    again = tracker.update(frame({2: [0, 0, 1.0]}, 0.2))  # the replay looped
    np.testing.assert_allclose(again.position, CAMERA_IN_BASE.apply([0.15, 0, 1.0]), atol=1e-12)
    assert any("jumped back" in e for e in again.events)


def test_tracker_with_a_fixed_body_id_ignores_nearer_bodies():
    tracker = HandTracker(CAMERA_IN_BASE, body_id=1)
    out = tracker.update(frame({1: [0, 0, 0.5], 4: [0, 0, 1.5]}, 1.0))
    assert out.body_id == 1
    assert tracker.update(frame({4: [0, 0, 1.5]}, 1.1)).position is None


def test_tracker_rejects_out_of_range_configuration_and_keeps_old_values():
    tracker = HandTracker(CAMERA_IN_BASE)
    for kwargs in ({"hand": "both"}, {"timeout_s": 0.0}, {"body_id": -2},
                   {"switch_margin_m": -1.0}, {"camera_frame": ""}):  # fmt: skip
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            tracker.configure(**kwargs)
    assert tracker.hand == "right" and tracker.timeout_s == 0.5 and tracker.body_id == -1


def _online_onset(t, positions, **kwargs):
    detector = OnsetDetector(**kwargs)
    for ti, pi in zip(t, positions, strict=True):
        if detector.update(ti, pi):
            return detector.onset_time
    return None


@pytest.mark.parametrize("seed", range(12))
def test_detect_onset_is_the_online_detector_over_the_recording(seed):
    # the offline detector is vectorised: it must find the online rule's onset, sample for
    # sample, on reaches with noise, jittered spacing, short and long gaps and glitches
    rng = np.random.default_rng(seed)
    n = 400
    t = np.cumsum(rng.uniform(0.006, 0.014, n))
    for _ in range(rng.integers(0, 4)):  # gaps, some longer than max_gap_s (0.25 s)
        k = rng.integers(1, n)
        t[k:] += rng.choice([0.08, 0.2, 0.4])
    start = rng.uniform(t[0], t[-1])
    progress = np.clip((t - start) / rng.uniform(0.4, 1.2), 0.0, 1.0)
    reach = (10 * progress**3 - 15 * progress**4 + 6 * progress**5)[:, None]
    positions = reach * rng.normal(0.0, 0.3, 3) + rng.normal(0.0, 0.0008, (n, 3))
    glitches = rng.integers(0, n, 3)
    positions[glitches] += rng.normal(0.0, 0.05, (3, 3))
    kwargs = {"direction": [1.0, 0.0, 0.0]} if seed % 3 == 0 else {}
    if seed % 4 == 1:
        kwargs["window_s"] = 0.05
    expected = _online_onset(t, positions, **kwargs)
    got = detect_onset(t, positions, **kwargs)
    assert got == (pytest.approx(expected, abs=1e-12) if expected is not None else None)


#: Clock epochs (ns): zero, the recordings' (1.7e9 s) and the system clock's (1.8e9 s).
EPOCHS_NS = (0, 100 * 10**9, 1_700_000_000 * 10**9, 1_700_000_000_017_075_563,
             1_797_500_000 * 10**9, 1_797_506_902_306_802_511)  # fmt: skip


@pytest.mark.parametrize("epoch_ns", EPOCHS_NS)
def test_the_onset_does_not_depend_on_the_clocks_epoch(epoch_ns):
    """A 30 Hz camera (stamps in whole ns, 33333333 or 33333334 apart) and the default 0.1 s
    window and duration: window edges and durations fall on three periods, where the round-off
    of the clock's times in seconds decided whether a sample was in. A short move toward the
    robot (4 periods at 0.3 m/s, then still; the reach at 2.6 s) is an onset on every clock,
    online and offline; without the tolerance it was missed on two epochs of these six (the
    auto start on a KTH recording moved by 0.24 s between the recording's clock and the system
    clock)."""
    steps = np.tile([33_333_333, 33_333_333, 33_333_334], 40)[:119]
    t_ns = np.concatenate([[0], np.cumsum(steps)])
    i = np.arange(t_ns.size)
    x = np.where(i < 30, 0.0, -0.01 * np.minimum(i - 29, 4))
    x = np.where(i < 80, x, x - 0.03 * (i - 79))
    positions = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    t = (t_ns + epoch_ns) * 1e-9
    kwargs = {"direction": [-1.0, 0.0, 0.0], "speed_threshold_mps": 0.15}
    expected = 0.983  # the first move's onset: a t_mean 29.5 periods in
    for onset in (_online_onset(t, positions, **kwargs), detect_onset(t, positions, **kwargs)):
        assert onset is not None
        assert onset - epoch_ns * 1e-9 == pytest.approx(expected, abs=1e-3)
