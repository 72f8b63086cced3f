"""Real recordings (KTH): the importer, the segmentation and the experiment on the bundled bags.

Only the bundled bags (``bags/kth``) and CSV files written here are read: nothing of
``../shared``.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dmp_handover.cli import main as cli_main
from dmp_handover.errors import RecordingError
from dmp_handover.experiment import evaluate, learn
from dmp_handover.perception.segmentation import detect_reach_onset, drop_held_samples
from dmp_handover.recordings import bundled_real_recordings, kth, load_recording
from dmp_handover.recordings.reader import read_bag_index


@pytest.fixture(scope="module")
def real():
    demo, others = bundled_real_recordings()
    return demo, others


def test_bundled_real_bags_are_marked_real_two_pairs_and_licensed(real):
    demo, others = real
    index = read_bag_index(demo.parent)
    assert index["real"] is True and all(s["real"] for s in index["sequences"])
    assert len(others) + 1 >= 10
    pairs = {load_recording(p, skeleton=False).info["pair"] for p in [demo, *others]}
    assert len(pairs) >= 2
    for licence in ("LICENSE.handovers_dataset", "LICENSE.STLHandovers"):
        assert "MIT" in (demo.parent / licence).read_text()
    total = sum(f.stat().st_size for f in demo.parent.rglob("*") if f.is_file())
    assert total < 3 * 1024 * 1024


def test_raw_bag_follows_the_contract_frame_and_grip_exchange(real):
    demo, _ = real
    rec = load_recording(demo)
    info = rec.info
    assert info["kind"] == "raw" and info["exchange_from"].startswith("grip forces")
    giver = rec.marker("giver", "shoulder").position[:10].mean(axis=0)
    receiver = rec.marker("receiver", "shoulder").position[:10].mean(axis=0)
    # contract frame: x from giver to receiver, floor at z = 0 (shoulders 1.2-1.6 m up)
    assert receiver[0] - giver[0] > 0.8 and abs(receiver[1] + giver[1]) < 0.3
    assert 1.1 < giver[2] < 1.7 and 1.1 < receiver[2] < 1.7
    # held frames were dropped: no sample repeats the previous one
    hand = rec.marker("receiver", "hand").position
    assert not np.any(np.all(np.diff(hand, axis=0) == 0.0, axis=1))
    assert info["held_frames_dropped"] > 0
    # the segment lengths of a person: upper arm and forearm 0.2-0.35 m
    for subject in ("giver", "receiver"):
        s, e, h = (rec.marker(subject, seg).position for seg in ("shoulder", "elbow", "hand"))
        assert 0.2 < np.median(np.linalg.norm(e - s, axis=1)) < 0.35
        assert 0.2 < np.median(np.linalg.norm(h - e, axis=1)) < 0.35
    # at the grip-force exchange the hands hold the two ends of the baton (0.3-0.5 m apart)
    t_x = rec.exchange_time
    gap = np.linalg.norm(rec.marker("receiver", "hand").interpolate(t_x)
                         - rec.marker("giver", "hand").interpolate(t_x))
    assert 0.3 < gap < 0.5
    # the giver's skeleton: HAND_RIGHT is the recorded hand point (Kinect bias + noise <= ~5 cm)
    camera = rec.camera_in_mocap
    assert camera is not None and rec.skeleton is not None and len(rec.skeleton) > 100


def test_processed_bag_places_the_arm_from_anthropometry(real):
    _, others = real
    processed = [p for p in others if load_recording(p, skeleton=False).info["kind"]
                 == "processed"]
    assert processed
    rec = load_recording(processed[0], skeleton=False)
    stature = rec.info["statures"]["receiver"]
    s, e, h = (rec.marker("receiver", seg).position for seg in ("shoulder", "elbow", "hand"))
    np.testing.assert_allclose(np.linalg.norm(e - s, axis=1), 0.186 * stature, atol=1e-6)
    reach = np.linalg.norm(h - s, axis=1) < (0.186 + 0.146) * stature
    np.testing.assert_allclose(np.linalg.norm(h - e, axis=1)[reach], 0.146 * stature, atol=1e-6)
    assert rec.info["processed_scale_m"] == kth.DEFAULT_PROCESSED_SCALE_M


def _processed_csv(path, rows=40, pad=10):
    t = np.arange(rows + pad) / 24.0
    u = np.clip(t / (rows / 24.0), 0.0, 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    taker = np.column_stack([0.45 - 0.2 * s, 0.02 * s, -0.2 + 0.1 * s])
    giver = np.column_stack([-0.45 + 0.2 * s, -0.05 * s, -0.2 + 0.12 * s])
    cols = []
    for p in (taker, giver):
        v = np.gradient(p, t, axis=0)
        v[rows:] = 0.0
        cols += [p, v, np.gradient(v, t, axis=0)]
    data = np.column_stack([t, *cols])
    path.write_text(",".join(kth.PROCESSED_COLUMNS) + "\n"
                    + "\n".join(",".join(f"{x:.9g}" for x in row) for row in data) + "\n")
    return path


def test_processed_scale_scales_x_and_y_only(tmp_path):
    csv = _processed_csv(tmp_path / "P1_S1_handover_1.csv")
    a = kth.read_processed(csv, processed_scale=1.0)
    b = kth.read_processed(csv, processed_scale=1.25)
    pa, pb = a.markers[("receiver", "hand")][0], b.markers[("receiver", "hand")][0]
    np.testing.assert_allclose(pb[:, :2], 1.25 * pa[:, :2])
    np.testing.assert_allclose(pb[:, 2], pa[:, 2])
    assert len(a.t) == 40  # the padding (zero velocity) is dropped


def test_import_kth_writes_one_bag_per_source_and_round_trips(tmp_path):
    csv = _processed_csv(tmp_path / "P7_S2_handover_9.csv")
    assert cli_main(["import-kth", str(csv), "--out", str(tmp_path / "out"),
                     "--index", "P7_S2_handover_9"]) == 0
    rec = load_recording(tmp_path / "out" / "P7_S2_handover_9")
    memory = kth.read_processed(csv).recording()
    for key, track in memory.markers.items():
        np.testing.assert_allclose(rec.markers[key].position, track.position, atol=1e-12)
    assert rec.info["pair"] == 7 and rec.info["set"] == 2 and rec.info["real"] is True
    assert json.loads((tmp_path / "out" / "index.json").read_text())["real"] is True


@pytest.mark.parametrize("content, expected", [
    ("a,b\n1,2\n", "expected the columns"),
    (",".join(kth.PROCESSED_COLUMNS) + "\n" + ",".join(["1"] * 19) + "\n", "at least"),
    (",".join(kth.PROCESSED_COLUMNS) + "\n" + "\n".join([",".join(["x"] * 19)] * 20) + "\n",
     "expected numbers"),
])
def test_import_kth_rejects_bad_input_with_one_line_exit_2(tmp_path, capsys, content, expected):
    bad = tmp_path / "P1_S1_handover_1.csv"
    bad.write_text(content)
    assert cli_main(["import-kth", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and expected in err[0]
    folder = tmp_path / "P1_S1_handover_2"
    folder.mkdir()
    assert cli_main(["import-kth", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err


def test_reach_onset_skips_fidgeting_and_held_frames():
    t = np.arange(0.0, 3.0, 1 / 120)
    u = np.clip((t - 1.5) / 0.8, 0.0, 1.0)
    x = 0.4 * (10 * u**3 - 15 * u**4 + 6 * u**5)
    fidget = 0.03 * np.sin(np.pi * np.clip((t - 0.3) / 0.3, 0.0, 1.0)) ** 2  # 0.3-0.6 s
    p = np.column_stack([x + fidget, 0 * t, 0 * t])
    held = np.arange(p.shape[0]) % 10 == 5
    p[held] = p[np.flatnonzero(held) - 1]  # one sample in ten held
    onset = detect_reach_onset(t, p)
    assert onset is not None and not onset.already_moving
    # the reach starts at 1.5 s; the min-jerk speed reaches 0.05 m/s 0.1 s later
    assert 1.5 < onset.time < 1.65
    kept_t, kept = drop_held_samples(t, p)
    assert np.all(np.any(np.diff(kept, axis=0) != 0.0, axis=1))  # no repeat is left
    assert not np.isin(t[held & (t > 1.5) & (t < 2.3)], kept_t).any()  # held in motion: gone


def test_reach_onset_of_a_hand_already_moving_is_the_first_sample():
    t = np.arange(0.0, 1.0, 1 / 24)
    p = np.column_stack([0.5 * t - 0.4 * t**2, 0 * t, 0 * t])  # 0.5 m/s at t = 0
    onset = detect_reach_onset(t, p)
    assert onset is not None and onset.already_moving and onset.time == 0.0


def test_learn_stores_the_exchange_offset_of_the_real_demonstration(real, tmp_path):
    from dmp_handover.dmp import DMP

    demo, _ = real
    out = learn.learn_from_bag(demo, out_file=tmp_path / "dmp.yaml")
    offset = np.asarray(DMP.load(out).metadata["exchange_offset"])
    # lwr_base x points from the taker toward the giver: the taker's hand is a baton length
    # (0.3-0.5 m) behind the giver's along x
    assert -0.5 < offset[0] < -0.3 and np.linalg.norm(offset) < 0.55
    given = learn.learn_from_bag(demo, out_file=tmp_path / "d2.yaml",
                                 exchange_offset=[0.1, 0.0, 0.0])
    assert DMP.load(given).metadata["exchange_offset"] == [0.1, 0.0, 0.0]


def test_goal_offset_shifts_where_the_dmp_ends(real):
    demo, others = real
    demonstration = learn.extract_demonstration(learn.load_for_experiment(demo))
    base = learn.learn_demonstration(demonstration)
    trial = evaluate.load_trial(others[0])
    offset = np.array([-0.4, 0.0, 0.0])
    plain = evaluate.run_trial(base, trial, "decoupled")
    shifted = evaluate.run_trial(base, trial, "decoupled", goal_offset=offset)
    # the goal attractor is linear in the goal: the end moves by the offset times the share
    # the goal has reached (w_g -> 1 after mu); at least half of it after the run
    moved = shifted.position[-1] - plain.position[-1]
    assert moved[0] < 0.5 * offset[0] and abs(moved[1]) < 0.05


def test_pair_evaluation_on_the_bundled_real_bags(real, tmp_path):
    """Both designs and every variant on two recordings of each bundled pair (within pair
    needs two of a pair, across pairs two pairs: the rest of the bundle adds rows, not cases)."""
    from dmp_handover.experiment.pairs import run_pair_evaluation

    demo, others = real
    chosen, per_pair = [], {}
    for path in [demo, *others]:
        pair = load_recording(path, skeleton=False).info["pair"]
        if per_pair.get(pair, 0) < 2:
            per_pair[pair] = per_pair.get(pair, 0) + 1
            chosen.append(path)
    assert len(per_pair) >= 2 and set(per_pair.values()) == {2}
    ev = run_pair_evaluation(chosen, tmp_path, progress=False)
    data = json.loads(ev.metrics_file.read_text())
    rows = data["results"]
    assert {r["design"] for r in rows} == {"within pair", "across pairs"}
    assert {r["formulation"] for r in rows} == set(evaluate.VARIANTS)
    for r in rows:
        for key in ("final_error_to_partner_m", "peak_speed_ratio"):
            assert math.isfinite(r[key]) and r[key] >= 0.0
        assert r["peak_speed_ratio"] == pytest.approx(r["peak_speed_mps"]
                                                      / r["partner_peak_speed_mps"])
    replay = [r for r in rows if r["formulation"] == "replay"]
    assert all(r["arrival_time_error_s"] is not None for r in replay)
    text = ev.report_file.read_text()
    assert "Khanna" in text and "replay" in text and "Targets" in text


def test_the_recorded_taker_scores_as_a_human_taker(real):
    """The speed ratio compares like with like: the recorded taker's own approach, de-noised as
    the metric de-noises its reference, scores exactly 1: a reference peak taken over another
    window or with another smoother would not."""
    demo, others = real
    for path in (demo, *others[:3]):
        trial = evaluate.load_trial(path)
        smooth = learn.low_pass(trial.t_receiver, trial.receiver)  # as the trial's reference
        approach = (trial.t_receiver >= trial.onset_time) & (
            trial.t_receiver <= trial.exchange_time)
        own = evaluate.DrivenPath(trial.t_receiver[approach], smooth[approach])
        scores = evaluate.score(trial, own)
        assert scores.peak_speed_ratio == pytest.approx(1.0, abs=1e-12), path.name


def test_evaluate_mu_sets_when_every_dmp_turns_to_the_goal(real, tmp_path, capsys):
    """``evaluate --mu`` drives every DMP of the run with that goal weighting (eq 9-10): the
    rows are the library's with that setting, the report says so; a bad value exits 2 naming
    it."""
    from dataclasses import replace

    from dmp_handover.experiment.pairs import run_pair_evaluation
    from dmp_handover.experiment.settings import DEFAULT_SETTINGS

    demo, others = real
    bags = [str(p) for p in (demo, *others) if "P1_" in p.name][:4]
    rmse = {}
    for mu in ("0.7", "0.3"):
        out = tmp_path / mu
        assert cli_main(["evaluate", *bags, "--design", "within-pair", "--no-figures",
                         "--variants", "decoupled_kv", "--mu", mu, "--out", str(out)]) == 0
        assert f"mu = {mu}" in (out / "report.md").read_text()
        rmse[mu] = [r["rmse_m"] for r in json.loads((out / "metrics.json").read_text())[
            "results"]]
    library = run_pair_evaluation([Path(b) for b in bags], tmp_path / "lib",
                                  designs=("within pair",), variants=("decoupled_kv",),
                                  settings=replace(DEFAULT_SETTINGS, mu=0.3), progress=False)
    assert [r.rmse_m for r in library.rows["within pair"]] == rmse["0.3"]
    assert rmse["0.3"] != rmse["0.7"]
    capsys.readouterr()
    assert cli_main(["evaluate", *bags, "--design", "within-pair", "--mu", "nan",
                     "--out", str(tmp_path / "bad")]) == 2
    assert "mu" in capsys.readouterr().err


def test_reading_a_missing_source_names_it(tmp_path):
    with pytest.raises(RecordingError, match="no such"):
        kth.read_source(tmp_path / "nothing.csv")
