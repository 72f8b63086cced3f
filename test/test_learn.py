"""``dmp-handover learn``: a DMP YAML in the robot frame, learned from one recorded hand."""

import numpy as np
import pytest

from dmp_handover.cli import main
from dmp_handover.dmp import DMP
from dmp_handover.errors import InputError
from dmp_handover.experiment.learn import (
    extract_demonstration,
    learn_from_bag,
    low_pass,
    robot_frame_in_mocap,
)
from dmp_handover.transforms import Transform


@pytest.fixture(scope="module")
def bundled_bags():
    """The bundled recordings (they ship with the package: missing ones are an error)."""
    from dmp_handover.recordings import bundled_recordings

    return bundled_recordings()


@pytest.fixture(scope="module")
def demo_recording(bundled_bags):
    from dmp_handover.recordings import load_recording

    return load_recording(bundled_bags[0])


@pytest.fixture(scope="module")
def learned(tmp_path_factory, bundled_bags):
    out = tmp_path_factory.mktemp("learn") / "dmp.yaml"
    return learn_from_bag(bundled_bags[0], "receiver", out)


def test_low_pass_keeps_a_slow_reach_and_removes_noise():
    # a 1 s minimum-jerk reach has its energy below ~2 Hz: the 8 Hz zero-phase filter leaves it
    # within 0.1 mm (its gain at 2 Hz is 1 - O((2/8)^4)). 1 mm white noise at 100 Hz keeps
    # the fraction int_0^50 |H(f)|^4 df / 50 = (8 / 50) int_0^inf (1 + x^4)^-2 dx = 0.16 * 0.83
    # = 13 % of its power through the forward-backward 2nd-order Butterworth: std ~0.37 mm.
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 2.0, 0.01)
    u = np.clip(t - 0.5, 0.0, 1.0)
    reach = (10 * u**3 - 15 * u**4 + 6 * u**5)[:, None] * np.array([0.3, 0.1, 0.2])
    noise = rng.normal(0.0, 0.001, reach.shape)
    clean = low_pass(t, reach)
    assert np.max(np.abs(clean - reach)) < 1e-4
    residual = low_pass(t, reach + noise) - clean
    assert np.std(residual) < 0.0005


def test_learned_file_is_a_decoupled_3d_dmp_in_lwr_base(learned):
    dmp = DMP.load(learned)
    assert dmp.n_dims == 3
    assert dmp.formulation == "decoupled"
    np.testing.assert_allclose(dmp.mu, 0.7)
    np.testing.assert_allclose(dmp.sigma, 0.05)
    assert dmp.metadata["frame"] == "lwr_base"
    assert dmp.metadata["subject"] == "receiver"


def test_robot_frame_sits_at_the_receiver_shoulder_facing_the_giver(demo_recording):
    frame = robot_frame_in_mocap(demo_recording, "receiver")
    to_robot = frame.inverse()
    start = slice(0, 5)
    shoulder_r = to_robot.apply(demo_recording.marker("receiver", "shoulder").position[start])
    shoulder_g = to_robot.apply(demo_recording.marker("giver", "shoulder").position[start])
    # averaged over 0.2 s of a standing person (sway of a few mm at most)
    assert np.max(np.abs(shoulder_r)) < 0.01
    assert np.all(shoulder_g[:, 0] > 0.3)  # the giver is in front, along +x
    assert np.max(np.abs(shoulder_g[:, 1])) < 0.01  # on the x axis
    np.testing.assert_allclose(frame.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_learned_dmp_reproduces_the_receiver_reach_in_lwr_base(learned, demo_recording):
    """The file's DMP, rolled out from its start to its goal, follows the recorded hand."""
    dmp = DMP.load(learned)
    meta = dmp.metadata
    frame = Transform.from_pose(meta["lwr_base_in_mocap"]["position"],
                                meta["lwr_base_in_mocap"]["orientation_xyzw"])
    hand = demo_recording.marker("receiver", "hand")
    t = np.linspace(0.0, dmp.tau, 400)
    rolled = dmp.rollout(t)
    recorded = frame.inverse().apply(hand.position)
    reference = np.column_stack(
        [np.interp(t + meta["onset_time_s"], hand.t, recorded[:, k]) for k in range(3)]
    )
    # marker noise 0.3 mm per axis, the low-pass residual (< 0.1 mm, see above) and the fit of
    # 50 basis functions to a smooth reach (sub-millimetre): 3 mm bounds all of it with margin,
    # while a wrong frame, segment or time base would be off by centimetres.
    assert np.max(np.linalg.norm(rolled - reference, axis=1)) < 0.003
    demo = extract_demonstration(demo_recording, "receiver")
    assert dmp.tau == pytest.approx(demo.t[-1])


def test_default_config_is_the_learned_bundled_demonstration(learned):
    from dmp_handover.resources import config_file

    shipped = DMP.load(config_file("dmp_default.yaml"))
    fresh = DMP.load(learned)
    assert shipped.metadata["frame"] == "lwr_base"
    assert shipped.metadata["source"] == fresh.metadata["source"]
    np.testing.assert_allclose(shipped.weights, fresh.weights, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(shipped.x0, fresh.x0, atol=1e-12)
    assert shipped.K == fresh.K and shipped.D == fresh.D and shipped.kv == fresh.kv


def test_exchange_time_falls_back_to_the_closest_approach_of_the_hands():
    from types import SimpleNamespace

    from dmp_handover.experiment.learn import exchange_time_of

    # a recording without /experiment/info: both hands reach (minimum jerk) and meet at rest at
    # t = 1.2 s, then part again; the closest approach is the meeting, found to a sample period
    # (the centred linear fit of both tracks is unbiased where they are smooth)
    def mj(u):
        u = np.clip(u, 0.0, 1.0)
        return 10 * u**3 - 15 * u**4 + 6 * u**5

    t = np.arange(0.0, 2.0, 0.01)
    parting = 0.1 * mj((t - 1.2) / 0.5)
    giver = np.column_stack([1.0 - 0.5 * mj(t / 1.2) + parting, 0.0 * t, 0.0 * t])
    receiver = np.column_stack([0.45 * mj(t / 1.2) - parting, 0.0 * t, 0.0 * t])
    tracks = {"giver": SimpleNamespace(t=t, position=giver),
              "receiver": SimpleNamespace(t=t, position=receiver)}
    rec = SimpleNamespace(exchange_time=None, marker=lambda who, segment: tracks[who])
    time, source = exchange_time_of(rec)
    assert source == "closest approach"
    # the hands have met when they first come within EXCHANGE_TOLERANCE_M of their closest
    # approach (0.05 m at 1.2 s): 1 - 0.95 s(u) <= 0.05 + tol, solved on the same samples
    from dmp_handover.perception.segmentation import EXCHANGE_TOLERANCE_M

    met = t[np.argmax(1.0 - 0.95 * mj(t / 1.2) <= 0.05 + EXCHANGE_TOLERANCE_M + 1e-12)]
    assert 1.0 < met < 1.2
    assert time == pytest.approx(met, abs=0.011)  # one sample period


def test_unknown_subject_is_refused(bundled_bags, tmp_path):
    with pytest.raises(InputError, match="subject"):
        learn_from_bag(bundled_bags[0], "robot", tmp_path / "x.yaml")


def test_cli_learn_on_a_missing_bag_exits_2(tmp_path, capsys):
    status = main(["learn", str(tmp_path / "nope"), "--out", str(tmp_path / "x.yaml")])
    assert status == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
