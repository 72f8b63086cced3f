"""Handover synthesis: the motion model, determinism, and the bundled recordings' physiology.

The ranges checked on the bundled recordings are those of docs/recordings.md (taken from the
motor-control literature); each tolerance below says where its margin comes from.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dmp_handover.cli import main as cli_main
from dmp_handover.errors import RecordingError
from dmp_handover.recordings import bundled_recordings, load_recording
from dmp_handover.recordings.bag import jazzy_typestore, recording_differences
from dmp_handover.recordings.synthesis import (
    SCENARIOS,
    make_bags,
    minimum_jerk,
    reach_metrics,
    sequence_messages,
    synthesize_sequence,
)

REPO_BAGS = Path(__file__).resolve().parent.parent / "bags"


def _quiet(_line: str) -> None:
    pass


def _smoothed(track, window: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Positions on a uniform 100 Hz grid (gaps interpolated), then a 90 ms moving average.

    The mocap noise (0.15 mm per axis) differentiated at 100 Hz gives ~0.02 m/s per axis; the
    9-sample average divides it by 3, well under the 5 % onset threshold (>= 0.03 m/s).
    """
    t = np.arange(track.t[0], track.t[-1], 0.01)
    p = track.interpolate(t)
    kernel = np.ones(window) / window
    half = window // 2
    smooth = np.stack([np.convolve(p[:, k], kernel, mode="valid") for k in range(3)], axis=1)
    return t[half : len(t) - half], smooth


@pytest.fixture(scope="module")
def bundled():
    demo, others = bundled_recordings()
    return [load_recording(path) for path in [demo, *others]]


# ------------------------------------------------------------------ model
def test_minimum_jerk_profile():
    tau = np.linspace(0.0, 1.0, 100_001)
    s = minimum_jerk(tau)
    assert s[0] == 0.0 and s[-1] == 1.0
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-12)  # symmetric about tau = 1/2
    speed = np.gradient(s, tau)
    assert speed.max() == pytest.approx(1.875, rel=1e-6)  # Flash & Hogan: 15/8 at tau = 1/2
    assert np.all(speed >= -1e-12)  # monotonic: no reversal
    assert minimum_jerk(-1.0) == 0.0 and minimum_jerk(2.0) == 1.0


def test_arm_has_fixed_segment_lengths_and_a_real_elbow():
    sequence = synthesize_sequence(0, 0)
    model = sequence.model
    t = np.linspace(0.0, model.end_time, 400)
    for subject in ("giver", "receiver"):
        person = model.person(subject)
        arm = model.arm(subject, t)
        upper = np.linalg.norm(arm.elbow - arm.shoulder, axis=1)
        fore = np.linalg.norm(arm.palm - arm.elbow, axis=1)
        np.testing.assert_allclose(upper, person.upper_arm, atol=1e-9)
        np.testing.assert_allclose(fore, person.forearm_to_palm, atol=1e-9)
        # not a copy of the hand: the elbow is off the shoulder-hand line, and below it
        line = arm.palm - arm.shoulder
        line /= np.linalg.norm(line, axis=1, keepdims=True)
        rel = arm.elbow - arm.shoulder
        off_line = rel - np.sum(rel * line, axis=1, keepdims=True) * line
        assert np.min(np.linalg.norm(off_line, axis=1)) > 0.02
        assert np.all(off_line[:, 2] < 0.0)


def test_receiver_sees_the_site_change_after_the_visual_latency():
    """Double step: the receiver's estimate departs from the no-change case only after delta."""
    scenario = "site_change"
    sequence = synthesize_sequence(0, SCENARIOS.index(scenario))
    model = sequence.model
    p = model.params
    assert p.site_change_time is not None
    unchanged = model.with_params(exchange_site=p.initial_site, site_change_time=None)
    t = np.linspace(0.0, model.end_time, 2000)
    diff = np.linalg.norm(model.receiver_estimate(t) - unchanged.receiver_estimate(t), axis=1)
    seen = p.site_change_time + p.visual_latency
    assert np.all(diff[t <= seen] < 1e-12)
    assert diff[-1] == pytest.approx(np.linalg.norm(np.subtract(p.exchange_site, p.initial_site)))
    # and the giver's own hand departs from the straight reach at the change time
    giver_diff = np.linalg.norm(model.palm("giver", t) - unchanged.palm("giver", t), axis=1)
    assert np.all(giver_diff[t <= p.site_change_time] < 1e-12)
    assert giver_diff[-1] > 0.05


def test_receiver_starts_after_the_giver_and_rises_from_the_hip():
    for index in range(len(SCENARIOS)):
        model = synthesize_sequence(1, index).model
        p = model.params
        t = np.arange(0.0, model.end_time, 0.001)
        receiver = model.palm("receiver", t)
        start = np.linalg.norm(receiver - receiver[0], axis=1)
        moving = t[np.argmax(start > 0.005)]
        assert moving > p.giver_onset + 0.2  # lag >= 0.2 s
        shoulder_z = model.person("receiver").rest_shoulder[2]
        assert receiver[0, 2] < shoulder_z - 0.45  # hand by the hip
        final = model.palm("receiver", np.array([model.exchange_time]))[0]
        assert final[2] > receiver[0, 2] + 0.02  # it rises to the meeting point ...
        assert np.linalg.norm(final[:2] - receiver[0, :2]) > 0.3  # ... and extends the arm


# ------------------------------------------------------------------ determinism
def _serialised(sequence) -> list[tuple[int, str, bytes]]:
    store = jazzy_typestore()
    return [
        (log, topic, bytes(store.serialize_cdr(msg, msg.__msgtype__)))
        for log, topic, msg in sequence_messages(sequence)
    ]


def test_same_seed_same_messages_other_seed_other_messages():
    a = _serialised(synthesize_sequence(5, 2))
    b = _serialised(synthesize_sequence(5, 2))
    c = _serialised(synthesize_sequence(6, 2))
    assert a == b
    assert a != c


def _tree_bytes(directory: Path) -> dict[str, bytes]:
    return {
        str(f.relative_to(directory)): f.read_bytes() for f in directory.rglob("*") if f.is_file()
    }


def test_make_bags_is_byte_for_byte_reproducible(tmp_path):
    first = make_bags(tmp_path / "a", seed=3, count=2, progress=_quiet)
    second = make_bags(tmp_path / "b", seed=3, count=3, progress=_quiet)
    assert [p.name for p in second[:2]] == [p.name for p in first]
    for bag in first:  # same bytes, and a sequence does not depend on how many follow it
        assert _tree_bytes(bag) == _tree_bytes(tmp_path / "b" / bag.name)
    before = _tree_bytes(tmp_path / "a")
    make_bags(tmp_path / "a", seed=3, count=2, progress=_quiet)  # replaces in place
    assert _tree_bytes(tmp_path / "a") == before
    assert json.loads((tmp_path / "a" / "index.json").read_text())["demonstration"] == "handover_00"


def test_bundled_bags_regenerate_exactly(tmp_path):
    """`dmp-handover make-bags --seed 0 --out bags` reproduces the bundled recordings: the
    same messages (topics, types, log times, serialized bytes) and metadata, whatever zstd
    version compressed them."""
    assert cli_main(["make-bags", "--seed", "0", "--out", str(tmp_path)]) == 0
    index = json.loads((REPO_BAGS / "index.json").read_text())
    names = [s["name"] for s in index["sequences"]]
    assert (
        sorted(p.name for p in tmp_path.iterdir() if p.is_dir() and not p.name.startswith("."))
        == names
    )
    for file in ["index.json", "README.md"]:
        assert (tmp_path / file).read_bytes() == (REPO_BAGS / file).read_bytes(), file
    for name in names:  # by content: a newer compressor may write other .mcap bytes
        assert recording_differences(tmp_path / name, REPO_BAGS / name) == [], name


def test_make_bags_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="count"):
        make_bags(tmp_path, seed=0, count=0)
    with pytest.raises(ValueError, match="seed"):
        make_bags(tmp_path, seed=-1, count=1)
    (tmp_path / "handover_00").write_text("not a bag")
    with pytest.raises(RecordingError, match="handover_00"):
        make_bags(tmp_path, seed=0, count=1, progress=_quiet)
    assert cli_main(["make-bags", "--out", str(tmp_path / "x"), "--count", "0"]) == 2


# ------------------------------------------------------------------ physiology of the bundled set
def test_bundled_set_size_and_roles(bundled):
    assert len(bundled) >= 8
    assert bundled[0].info["role"] == "demonstration"
    assert all(r.info["role"] == "test" for r in bundled[1:])
    for rec in bundled:
        assert rec.exchange_time is not None and rec.camera_in_mocap is not None
        assert rec.skeleton is not None
        assert 2.0 <= rec.duration <= 5.0


def test_bundled_reaches_are_human(bundled):
    """Durations and peak speeds of both hands (Flash & Hogan 1985 bell-shaped reaches).

    The generator keeps the noise-free peak speed in 0.6-1.2 m/s; the 90 ms average lowers a
    minimum-jerk peak by < 2 % and leaves < 0.01 m/s of noise: bounds 0.55-1.25 m/s. The
    movement (speed above 5 % of its peak) of a minimum-jerk reach of T = 0.8-1.3 s lasts
    0.88 T = 0.70-1.15 s; a correction (feedback or double step) adds up to ~0.3 s, and the
    averaging widens the window by ~0.09 s: bounds 0.6-1.55 s.
    """
    for rec in bundled:
        for subject in ("giver", "receiver"):
            t, p = _smoothed(rec.marker(subject, "hand"))
            reach = reach_metrics(t, p)
            assert 0.55 <= reach["peak_speed"] <= 1.25, (rec.name, subject, reach)
            assert 0.6 <= reach["duration"] <= 1.55, (rec.name, subject, reach)


def test_bundled_receiver_lags_the_giver(bundled):
    """Receiver onset 0.2-0.45 s after the giver's; the 5 % onset criterion shifts each onset by
    0.059 T (T = 0.8-1.3 s), so the measured lag may differ by up to 0.03 s: 0.15-0.5 s."""
    for rec in bundled:
        onsets = {}
        for subject in ("giver", "receiver"):
            t, p = _smoothed(rec.marker(subject, "hand"))
            onsets[subject] = reach_metrics(t, p)["onset"]
        lag = onsets["receiver"] - onsets["giver"]
        assert 0.15 <= lag <= 0.5, (rec.name, lag)


def test_bundled_stillness_before_motion(bundled):
    """At least 0.5 s of quiet standing: the hands move less than the sway (three 0.5-1 mm
    sinusoids: <= 6 mm peak to peak) plus the mocap noise (4 sigma = 0.6 mm)."""
    for rec in bundled:
        for subject in ("giver", "receiver"):
            track = rec.marker(subject, "hand")
            first = track.position[track.t <= 0.5]
            assert np.max(np.ptp(first, axis=0)) < 0.007, rec.name


def test_bundled_distances_and_exchange_site(bundled):
    """Interpersonal distance 0.9-1.3 m, exchange near the midpoint at 0.9-1.1 m (Hansen et al.).

    Measured on the shoulders along x at t = 0: they sit at +-0.129 H laterally, so a yaw of
    up to 5 degrees shifts each by <= 0.02 m along x (bounds widened by 0.04 m). The site is the
    object's centre; the hands hold it at +-2.5 cm along x with a few mm of sway.
    """
    distances = []
    for rec in bundled:
        g0 = rec.marker("giver", "shoulder").position[0]
        r0 = rec.marker("receiver", "shoulder").position[0]
        distance = r0[0] - g0[0]
        distances.append(distance)
        assert 0.86 <= distance <= 1.34, rec.name
        te = rec.exchange_time
        g = rec.marker("giver", "hand").interpolate(te)
        r = rec.marker("receiver", "hand").interpolate(te)
        centre = 0.5 * (g + r)
        assert 0.885 <= centre[2] <= 1.115, rec.name
        # midpoint: site within 5 cm of the pair's centre, shoulders' yaw shift 2 cm
        assert abs(centre[0] - 0.5 * (g0[0] + r0[0])) <= 0.08, rec.name
    assert max(distances) - min(distances) > 0.25  # variety across the set


def test_bundled_hands_meet_at_the_exchange_time(bundled):
    """At exchange_time the palms are at their holding distance (grasp gap 3-5 cm, + 5 mm
    contact margin, + sway and noise < 5 mm): within 6 cm, within 1 cm of their closest
    approach, and they stay together during the transfer."""
    for rec in bundled:
        giver = rec.marker("giver", "hand")
        receiver = rec.marker("receiver", "hand")
        t = np.arange(max(giver.t[0], receiver.t[0]), min(giver.t[-1], receiver.t[-1]), 0.01)
        distance = np.linalg.norm(giver.interpolate(t) - receiver.interpolate(t), axis=1)
        te = rec.exchange_time
        at_exchange = np.linalg.norm(giver.interpolate(te) - receiver.interpolate(te))
        assert at_exchange <= 0.06, rec.name
        assert at_exchange <= distance.min() + 0.01, rec.name
        transfer_end = rec.info["transfer_end_time"]
        assert np.all(distance[(t >= te) & (t <= transfer_end)] <= 0.065), rec.name
        assert 0.5 <= t[-1] - te <= 1.15, rec.name  # the sequence ends ~0.5-1 s after


def test_bundled_partner_lags_in_several_sequences(bundled):
    """Paper Fig. 6: the giver's hand arrives after the receiver's feed-forward reach would."""
    late = [rec.info["giver_arrival_after_receiver"] for rec in bundled]
    assert sum(value >= 0.05 for value in late) >= 3
    changes = [rec for rec in bundled if rec.info["parameters"]["site_change_time"] is not None]
    assert len(changes) >= 2  # some givers change the site mid-motion


def test_bundled_arms_are_rigid_segments(bundled):
    """Shoulder-elbow and elbow-hand distances are constant up to the mocap noise (0.15 mm per
    axis: the distance's spread is ~0.2 mm) and anthropometric (Winter: 0.186 H and
    0.146 H + 0.35 * 0.108 H for H = 1.60-1.85 m)."""
    for rec in bundled:
        for subject in ("giver", "receiver"):
            tracks = {seg: rec.marker(subject, seg) for seg in ("shoulder", "elbow", "hand")}
            t = tracks["shoulder"].t
            t = t[
                (t >= max(tr.t[0] for tr in tracks.values()))
                & (t <= min(tr.t[-1] for tr in tracks.values()))
            ]
            s, e, h = (tracks[seg].interpolate(t) for seg in ("shoulder", "elbow", "hand"))
            upper = np.linalg.norm(e - s, axis=1)
            fore = np.linalg.norm(h - e, axis=1)
            # interpolating across a dropped sample of a moving marker adds < 1 mm
            assert np.std(upper) < 0.001 and np.std(fore) < 0.001, (rec.name, subject)
            assert 0.186 * 1.6 - 0.002 <= np.median(upper) <= 0.186 * 1.85 + 0.002
            assert 0.184 * 1.6 - 0.002 <= np.median(fore) <= 0.184 * 1.85 + 0.002


def test_bundled_mocap_sampling(bundled):
    for rec in bundled:
        for track in rec.markers.values():
            steps = np.diff(track.t)
            assert np.median(steps) == pytest.approx(0.01, abs=1e-6)  # 100 Hz
            assert steps.max() <= 0.1  # occasional drops and short occlusions only
            assert np.all(np.isfinite(track.position))
            latency = track.log_t - track.t
            assert np.all((latency >= 0.003 - 1e-9) & (latency <= 0.006 + 1e-9))


def test_bundled_kinect_hand_agrees_with_the_mocap(bundled):
    """The giver's Kinect HAND_RIGHT taken to mocap with camera_in_mocap lands on the mocap hand
    at the same capture time: a constant bias (<= 3 cm per axis) plus noise (<= 8 mm)."""
    from scipy.spatial.transform import Rotation

    for rec in bundled:
        position, quaternion = rec.camera_in_mocap
        t, hand = rec.skeleton.joint("HAND_RIGHT")
        mocap = rec.marker("giver", "hand")
        keep = (t >= mocap.t[0]) & (t <= mocap.t[-1])
        error = (
            Rotation.from_quat(quaternion).apply(hand[keep]) + position - mocap.interpolate(t[keep])
        )
        bias = np.median(error, axis=0)
        assert np.all(np.abs(bias) <= 0.03 + 0.004), rec.name
        assert np.all(np.std(error - bias, axis=0) <= 0.012), rec.name


def test_bundled_kinect_tracking_losses_are_short(bundled):
    for rec in bundled:
        frames = rec.skeleton.bodies
        has_hand = np.array([any(np.isfinite(p[15, 0]) for p in f.values()) for f in frames])
        runs, current = [], 0
        for present in has_hand:
            current = 0 if present else current + 1
            runs.append(current)
        # body (<= 6 frames) and hand (<= 5) losses are separated by >= 10 frames of tracking
        assert max(runs) <= 6, rec.name
        # at most one body loss and two hand losses: <= 16 of >= 2.3 s * 30 Hz = 69 frames
        assert np.mean(has_hand) >= 1 - 16 / 69, rec.name
    assert any(len(r.skeleton.body_ids) > 1 for r in bundled)  # a re-acquired body: new id
