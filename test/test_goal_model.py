"""The controller's options goal_model (observed, predicted) and timing (fixed, coupled)."""

from dataclasses import replace

import numpy as np
import pytest

from dmp_handover.control import ControllerConfig, GoalModel, GoalModelConfig, HandoverController
from dmp_handover.control.goal_model import GOAL_MODELS, TIMINGS
from dmp_handover.dmp import DMP
from dmp_handover.experiment.settings import DmpSettings


def minimum_jerk(u):
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u)


GIVER_START = np.array([0.75, 0.10, -0.35])
GIVER_END = np.array([0.55, 0.02, -0.25])  # 0.23 m reach
REACH_START_S, REACH_S = 0.3, 0.9


def giver(t):
    """A minimum-jerk reach of the giver, 30 Hz like a Kinect skeleton."""
    u = (np.asarray(t) - REACH_START_S) / REACH_S
    return GIVER_START + minimum_jerk(u)[..., None] * (GIVER_END - GIVER_START)


@pytest.fixture(scope="module")
def kinematics():
    from dmp_handover.kinematics import LwrKinematics

    return LwrKinematics()


@pytest.fixture(scope="module")
def reach_dmp():
    t = np.linspace(0.0, 1.0, 201)
    a, b = np.array([0.3, 0.0, -0.5]), np.array([0.5, 0.0, -0.3])
    s = DmpSettings()
    return DMP.learn(t, a + minimum_jerk(t)[:, None] * (b - a), formulation="decoupled", K=s.K,
                     D=s.D, mu=s.mu, sigma=s.sigma, kv=s.kv,
                     metadata={"exchange_lag_s": 0.05})  # fmt: skip


def test_cli_choices_are_the_controllers():
    from dmp_handover import cli

    assert cli.GOAL_MODELS == GOAL_MODELS and cli.TIMINGS == TIMINGS


def test_bad_options_are_refused_by_name(reach_dmp, kinematics):
    with pytest.raises(ValueError, match="goal_model"):
        ControllerConfig(goal_model="oracle")
    with pytest.raises(ValueError, match="timing"):
        ControllerConfig(timing="early")
    controller = HandoverController(reach_dmp, kinematics, ControllerConfig())
    ok, reason = controller.reconfigure({"timing": "sometimes"})
    assert not ok and "timing" in reason
    bad = DMP.learn(reach_dmp.demo_t, reach_dmp.demo_y, metadata={"goal_model": "psychic"})
    with pytest.raises(ValueError, match="goal_model"):
        HandoverController(bad, kinematics, ControllerConfig())


def test_the_paper_is_the_default(reach_dmp, kinematics):
    controller = HandoverController(reach_dmp, kinematics, ControllerConfig())
    assert (controller.goal_model, controller.timing) == ("observed", "fixed")
    model = GoalModel(3)
    estimate = model.update(0.0, [0.1, 0.2, 0.3])
    assert model.predictor is None and np.isnan(estimate.arrival_time)
    np.testing.assert_array_equal(estimate.point, [0.1, 0.2, 0.3])


def test_predicted_goal_is_never_farther_from_the_reach_end_than_the_hand():
    """From mid-reach to 80 % of it the predicted point is no farther from the true end than
    the hand (it lies between the hand and a fitted end point beyond it); the prediction is
    used (confidence > 0) there and never at rest. (Later, within about a centimetre of the
    end, the lognormal fit of a minimum-jerk reach overshoots it: docs/prediction_study.md.)"""
    model = GoalModel(3, GoalModelConfig(kind="predicted"))
    t = np.arange(0.0, REACH_START_S + REACH_S, 1.0 / 30.0)
    estimates = model.update_many(t, giver(t))
    late = [e for e in estimates if REACH_START_S + 0.5 * REACH_S <= e.time
            <= REACH_START_S + 0.8 * REACH_S]  # fmt: skip
    assert any(e.confidence > 0.0 for e in late)
    for e in late:
        hand_error = np.linalg.norm(giver(e.time) - GIVER_END)
        assert np.linalg.norm(e.point - GIVER_END) <= hand_error + 1e-12
        assert np.isfinite(e.arrival_time) == (e.confidence > 0.0)
    assert all(e.confidence == 0.0 for e in estimates if e.time < REACH_START_S)  # at rest


def _run(controller, kinematics, t_hand, hands, ticks, start_s):
    q = kinematics.ready_posture()
    received, out = 0, []

    def observe_until(now):
        nonlocal received
        while received < len(t_hand) and t_hand[received] <= now:
            controller.observe_hand(hands[received], t_hand[received], t_hand[received])
            received += 1
        controller.observe_joints(kinematics.joint_names, q, now, now)

    observe_until(start_s)
    assert controller.start(start_s)[0]
    for now in ticks:
        observe_until(now)
        setpoint = controller.tick(now)
        q = setpoint.positions
        out.append(setpoint)
    return out


@pytest.mark.parametrize(("goal_model", "timing"), [("predicted", "fixed"),
                                                     ("observed", "coupled"),
                                                     ("predicted", "coupled")])
def test_a_recording_cut_at_t_gives_the_same_setpoints_up_to_t(reach_dmp, kinematics,
                                                              goal_model, timing):
    """Causality: nothing observed after t changes a setpoint at or before t."""
    t_hand = np.arange(0.0, 1.6, 1.0 / 30.0)
    hands = giver(t_hand)
    ticks = (0.1 + 0.002 * np.arange(1, 701)).tolist()
    cut = 0.8
    config = ControllerConfig(auto_start=False, goal_model=goal_model, timing=timing,
                              exchange_offset=(-0.2, 0.0, 0.0))  # fmt: skip
    full = _run(HandoverController(reach_dmp, kinematics, config), kinematics, t_hand, hands,
                ticks, 0.1)  # fmt: skip
    keep = t_hand <= cut
    partial = _run(HandoverController(reach_dmp, kinematics, config), kinematics, t_hand[keep],
                   hands[keep], [t for t in ticks if t <= cut], 0.1)  # fmt: skip
    assert len(partial) > 300
    for a, b in zip(full, partial, strict=False):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.position, b.position)


def test_coupled_tau_follows_the_predicted_arrival_within_its_bounds(reach_dmp, kinematics):
    """A giver whose reach ends well after the demonstration's tau stretches the motion: tau
    grows above tau0 (bounded by 2 tau0), and the motion is not complete before the bound
    allows; the joint setpoints stay within the velocity limits (the envelope)."""
    t_hand = np.arange(0.0, 2.5, 1.0 / 30.0)
    hands = giver(t_hand)
    ticks = (0.1 + 0.002 * np.arange(1, 1101)).tolist()
    config = ControllerConfig(auto_start=False, timing="coupled", exchange_offset=(-0.2, 0, 0))
    controller = HandoverController(reach_dmp, kinematics, config)
    setpoints = _run(controller, kinematics, t_hand, hands, ticks, 0.1)
    taus = controller.motion.current_tau
    assert reach_dmp.tau < taus <= 2.0 * reach_dmp.tau + 1e-12
    dq = np.array([s.velocities for s in setpoints])
    assert np.all(np.abs(dq) <= np.asarray(kinematics.velocity_limit) * (1 + 1e-9))
    # it arrives at the goal after all (hand + offset)
    assert np.linalg.norm(setpoints[-1].position - (GIVER_END + np.array([-0.2, 0, 0]))) < 0.02


def test_evaluate_runs_the_controllers_options(reach_dmp, kinematics):
    """evaluate's option rows are the controller's setpoints (the same goal model, the same
    coupled ClockedMotion), bit for bit."""
    from dmp_handover.experiment import evaluate

    t_hand = np.arange(0.0, 1.6, 1.0 / 30.0)
    hands = giver(t_hand)
    start, dt = 0.1, 0.002
    ticks = (start + dt * np.arange(1, 651)).tolist()
    offset = np.array([-0.2, 0.0, 0.0])
    receiver = np.tile([0.3, 0.0, -0.5], (len(t_hand), 1))
    trial = evaluate.Trial("synthetic", "synthetic", t_hand, receiver, t_hand, hands,
                           onset_time=start, exchange_time=ticks[549], exchange_from="test",
                           end_time=ticks[-1], partner_peak_speed=0.5)  # fmt: skip
    plan = evaluate.plan_trial(trial, dt, goal_offset=offset, options=True,
                               exchange_lag_s=0.05)  # fmt: skip
    for goal_model, timing in (("predicted", "fixed"), ("predicted", "coupled")):
        config = ControllerConfig(auto_start=False, goal_model=goal_model, timing=timing,
                                  exchange_offset=tuple(offset))  # fmt: skip
        controller = HandoverController(reach_dmp, kinematics, config)
        setpoints = np.array([s.position for s in _run(controller, kinematics, t_hand, hands,
                                                       ticks, start)])  # fmt: skip
        path = evaluate.run_options(reach_dmp, replace(plan, x0=controller.motion_start),
                                    goal_model, timing)  # fmt: skip
        np.testing.assert_array_equal(path.t[1:], ticks)
        if timing == "coupled":
            np.testing.assert_array_equal(path.position[1:], setpoints)
        else:  # the batch solve: round-off
            bound = len(ticks) * 8 * np.finfo(float).eps * np.abs(setpoints).max()
            assert np.abs(path.position[1:] - setpoints).max() <= bound


def test_learn_stores_the_options_and_the_exchange_lag(tmp_path, kinematics, capsys):
    """``dmp-handover learn --goal-model predicted --timing coupled`` on a real handover: the
    file carries both options and the learned exchange lag, and a controller on that file runs
    them (its settings left empty); a bad choice exits 2."""
    from pathlib import Path

    from dmp_handover.cli import main
    from dmp_handover.control.goal_model import MAX_EXCHANGE_LAG_S

    bag = Path(__file__).resolve().parents[1] / "bags" / "kth" / "P1_S1_handover_2"
    out = tmp_path / "dmp.yaml"
    assert main(["learn", str(bag), "--out", str(out), "--goal-model", "predicted",
                 "--timing", "coupled"]) == 0  # fmt: skip
    dmp = DMP.load(out)
    assert (dmp.metadata["goal_model"], dmp.metadata["timing"]) == ("predicted", "coupled")
    assert abs(dmp.metadata["exchange_lag_s"]) <= MAX_EXCHANGE_LAG_S
    controller = HandoverController(dmp, kinematics, ControllerConfig(goal_model="", timing=""))
    assert (controller.goal_model, controller.timing) == ("predicted", "coupled")
    with pytest.raises(SystemExit) as exc:
        main(["learn", str(bag), "--out", str(out), "--timing", "sometimes"])
    assert exc.value.code == 2
    capsys.readouterr()
