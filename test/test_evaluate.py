"""``dmp-handover evaluate``: the paper's experiment, its causality and its report."""

import json

import numpy as np
import pytest

from dmp_handover.experiment import report
from dmp_handover.experiment.evaluate import DmpSettings, drive

FIELDS = {"bag", "formulation", "rmse_m", "final_error_m", "reversal_m", "time_to_goal_s",
          "peak_speed_mps", "final_error_to_partner_m", "peak_speed_ratio", "arrival_time_error_s"}


@pytest.fixture(scope="module")
def bundled_bags():
    """The bundled recordings (they ship with the package: missing ones are an error)."""
    from dmp_handover.recordings import bundled_recordings

    return bundled_recordings()


# ---------------------------------------------------------------- synthetic DMP and hand --
def minimum_jerk(u):
    return 10 * u**3 - 15 * u**4 + 6 * u**5


@pytest.fixture(scope="module")
def reach_dmp():
    """A 3-D decoupled DMP learned on a 1 s minimum-jerk reach of (0.4, 0.1, 0.3) m."""
    from dmp_handover.dmp import DMP

    t = np.linspace(0.0, 1.0, 201)
    y = minimum_jerk(t)[:, None] * np.array([0.4, 0.1, 0.3])
    settings = DmpSettings()
    return DMP.learn(t, y, formulation="decoupled", K=settings.K, D=settings.D,
                     mu=settings.mu, sigma=settings.sigma, kv=settings.kv)


def giver_hand(t):
    """An observed hand moving from (0.8, 0, 0.3) toward (0.45, 0.1, 0.3) with 1 mm noise."""
    rng = np.random.default_rng(1)
    u = np.clip(t / 1.2, 0.0, 1.0)[:, None]
    path = np.array([0.8, 0.0, 0.3]) + minimum_jerk(u) * np.array([-0.35, 0.1, 0.0])
    return path + rng.normal(0.0, 0.001, path.shape)


@pytest.mark.parametrize("formulation", ["bio", "decoupled", "decoupled_kv"])
def test_generated_path_before_t_ignores_the_observed_future(reach_dmp, formulation):
    """Changing the observed hand after t_c leaves the generated path up to t_c unchanged."""
    dmp = reach_dmp.with_parameters(formulation="bio" if formulation == "bio" else "decoupled",
                                    kv=0.0 if formulation != "decoupled_kv" else reach_dmp.kv)
    t_obs = np.arange(0.0, 1.6, 0.01) + 0.003  # mocap clock, not aligned with the DMP steps
    obs = giver_hand(t_obs)
    t_c = 0.6
    changed = obs.copy()
    changed[t_obs >= t_c] += np.array([0.0, 0.3, -0.2])  # the hand jumps away from t_c on
    kw = dict(t_start=0.05, t_end=1.5, x0=np.zeros(3), goal_velocity=formulation == "decoupled_kv")
    a = drive(dmp, t_obs, obs, **kw)
    b = drive(dmp, t_obs, changed, **kw)
    before = a.t <= t_c
    np.testing.assert_array_equal(a.position[before], b.position[before])
    # and the change does matter afterwards (the test could fail if drive peeked ahead)
    assert np.max(np.abs(a.position[~before] - b.position[~before])) > 0.01


def test_rollout_drive_equals_the_online_integrator(reach_dmp):
    """The default (the motion's batch form) and the control-loop path (ClockedMotion stepping
    the online integrator) agree to round-off."""
    t_obs = np.arange(0.0, 1.6, 0.01) + 0.003
    obs = giver_hand(t_obs)
    kw = dict(t_start=0.05, t_end=1.5, x0=np.zeros(3), goal_velocity=True,
              include_times=(0.777,))
    fast = drive(reach_dmp, t_obs, obs, **kw)
    loop = drive(reach_dmp, t_obs, obs, online=True, **kw)
    np.testing.assert_array_equal(fast.t, loop.t)
    assert 0.777 in fast.t
    np.testing.assert_allclose(fast.position, loop.position, atol=1e-12)


def _held_grid_rollout(dmp, t_obs, obs, t_start, times, x0):
    """The DMP over ``times`` by one :meth:`DMP.rollout`, each step holding the latest sample
    observed at or before its start and its goal-velocity estimate (what ``drive`` computed
    before it ran the controller's motion)."""
    from dmp_handover.dmp import GoalVelocityEstimator

    latest = np.searchsorted(t_obs, times, side="right") - 1
    velocities = GoalVelocityEstimator(obs.shape[1]).update_many(t_obs, obs)[latest]
    return dmp.rollout(times - t_start, goal=obs[latest], x0=x0, goal_velocity=velocities)


def test_drive_equals_the_rollout_over_the_held_goal_grid(reach_dmp):
    """The controller's motion that drive runs is the held-goal DMP of the paper's experiment.

    On the grid both compute the same affine RK4 recursion (the same step maps, their times
    equal to round-off) with the same held goals: they agree to round-off, bounded by the
    steps times a few ulp of the amplitude (725 * 8 * 2.2e-16 * 0.8 m = 1e-12 m). Between grid
    points (0.777 s) drive interpolates where the rollout takes a split step: they differ by
    the interpolation error the motion clock documents (under 10 nm at h = 2 ms) plus one local
    RK4 error (far less); no sample falls inside that step, so both hold the same goal.
    """
    t_obs = np.arange(0.0, 1.6, 0.01) + 0.003  # never within 1 us of a grid time
    obs = giver_hand(t_obs)
    t_start, t_end, dt, x0 = 0.05, 1.5, 0.002, np.array([0.01, -0.02, 0.03])
    path = drive(reach_dmp, t_obs, obs, t_start, t_end, x0, dt=dt, goal_velocity=True,
                 include_times=(0.777,))  # fmt: skip
    on_grid = np.abs(((path.t - t_start) / dt) - np.round((path.t - t_start) / dt)) < 1e-6
    assert np.count_nonzero(~on_grid) == 1 and path.t[~on_grid][0] == 0.777
    grid = path.t[on_grid]
    reference = _held_grid_rollout(reach_dmp, t_obs, obs, t_start, grid, x0)
    steps = grid.size - 1
    round_off = steps * 8 * np.finfo(float).eps * np.abs(reference).max()
    assert np.abs(path.position[on_grid] - reference).max() <= round_off
    split = _held_grid_rollout(reach_dmp, t_obs, obs, t_start, path.t, x0)
    np.testing.assert_allclose(path.position[~on_grid], split[~on_grid], rtol=0, atol=1e-8)


def test_drive_is_what_the_controller_sets(reach_dmp):
    """drive's path is the HandoverController's Cartesian setpoints for the same hand stream.

    A controller at 500 Hz on a float clock with a perfect robot (joint states = the last
    setpoint), the hand observed at 100 Hz with the exchange offset as its goal offset; drive
    with the same samples, offset, start (the controller's motion start) and grid. The online
    mode steps the very same ClockedMotion on the same GoalHistory: equal bit for bit; the
    default batch mode differs by round-off only (the same maps, solved by LAPACK instead of
    stepped; bound as in the test above).
    """
    from dmp_handover.control import ControllerConfig, HandoverController
    from dmp_handover.dmp import DMP
    from dmp_handover.kinematics import LwrKinematics

    kinematics = LwrKinematics()
    t = np.linspace(0.0, 1.0, 201)
    a, b = np.array([0.3, 0.0, -0.5]), np.array([0.6, 0.05, -0.3])
    y = a + minimum_jerk(t)[:, None] * (b - a)
    settings = DmpSettings()
    dmp = DMP.learn(t, y, formulation="decoupled", K=settings.K, D=settings.D, mu=settings.mu,
                    sigma=settings.sigma, kv=settings.kv)
    offset = np.array([0.02, -0.01, 0.03])
    controller = HandoverController(dmp, kinematics, ControllerConfig(
        auto_start=False, rate_hz=500.0, exchange_offset=tuple(offset)))  # fmt: skip
    t_obs = 0.003 + 0.01 * np.arange(160)
    u = np.clip((t_obs - 0.2) / 0.8, 0.0, 1.0)[:, None]
    hand = np.array([0.65, 0.05, -0.3]) + minimum_jerk(u) * np.array([-0.1, -0.1, 0.05])
    assert not any(controller.envelope.goal_workspace.clamp(h + offset)[1] for h in hand)
    t_start, dt, t_inc = 0.1, 0.002, 0.7771
    ticks = np.concatenate([t_start + dt * np.arange(1, 651), [t_inc]])
    ticks.sort()
    q = kinematics.ready_posture()
    received = 0
    setpoints = []

    def observe_until(now):
        nonlocal received
        while received < t_obs.size and t_obs[received] <= now:
            controller.observe_hand(hand[received], t_obs[received], t_obs[received])
            received += 1
        controller.observe_joints(kinematics.joint_names, q, now, now)

    observe_until(t_start)
    assert controller.start(t_start)[0]
    for now in ticks.tolist():
        observe_until(now)
        setpoint = controller.tick(now)
        q = setpoint.positions
        setpoints.append(setpoint.position)
    setpoints = np.array(setpoints)
    kw = dict(t_start=t_start, t_end=float(ticks[-1]), x0=controller.motion_start, dt=dt,
              goal_velocity=True, include_times=(t_inc,), goal_offset=offset)
    for online in (True, False):
        path = drive(dmp, t_obs, hand, online=online, **kw)
        np.testing.assert_array_equal(path.t[1:], ticks)
        if online:
            np.testing.assert_array_equal(path.position[1:], setpoints)
        else:
            round_off = ticks.size * 8 * np.finfo(float).eps * np.abs(setpoints).max()
            assert np.abs(path.position[1:] - setpoints).max() <= round_off
    assert np.linalg.norm(setpoints[-1] - (hand[-1] + offset)) < 0.01  # it did follow the hand


def test_a_sample_at_a_grid_time_is_held_from_it_whatever_the_rounding(reach_dmp):
    """Samples at grid times (a 100 Hz recording, the DMP started on a sample): each is held
    from its grid time on, as the controller's GoalHistory does, whether the float times put it
    an ulp before or after the grid time (or 0.5 us after: the clock's float resolution)."""
    t_start, dt = 0.1, 0.002
    t_obs = t_start + 0.01 * np.arange(120)  # every fifth grid time, to rounding
    obs = giver_hand(t_obs)
    kw = dict(t_start=t_start, t_end=1.2, x0=np.zeros(3), dt=dt)
    exact = drive(reach_dmp, t_obs, obs, **kw)
    for shift in (-1e-12, 1e-12, 5e-7):
        moved = drive(reach_dmp, t_obs + shift, obs, **kw)
        np.testing.assert_array_equal(moved.position, exact.position)
    # held from the grid time, not one step later: a change at 0.5 s moves the path at 0.502 s
    changed = obs.copy()
    changed[np.round(t_obs, 9) >= 0.5] += 0.1
    after = drive(reach_dmp, t_obs, changed, **kw)
    first = int(np.flatnonzero(np.any(after.position != exact.position, axis=1))[0])
    assert exact.t[first] == pytest.approx(0.502, abs=1e-9)


def test_drive_starts_at_x0_on_a_fixed_step(reach_dmp):
    t_obs = np.arange(0.0, 1.0, 0.01)
    obs = giver_hand(t_obs)
    x0 = np.array([0.01, 0.02, 0.03])
    path = drive(reach_dmp, t_obs, obs, t_start=0.1, t_end=0.5, x0=x0, dt=0.002)
    np.testing.assert_allclose(path.t, 0.1 + 0.002 * np.arange(201))
    np.testing.assert_array_equal(path.position[0], x0)


def test_drive_refuses_an_unknown_goal_at_start(reach_dmp):
    t_obs = np.arange(0.2, 1.0, 0.01)
    with pytest.raises(ValueError, match="goal at start is unknown"):
        drive(reach_dmp, t_obs, giver_hand(t_obs), t_start=0.1, t_end=0.5, x0=np.zeros(3))


def test_decoupled_kv_follows_a_hand_moving_at_constant_speed(reach_dmp):
    # docs/dmp.md: kv = D removes the steady lag behind a goal moving at constant speed once
    # w_g = 1. With kv = 0 the steady lag of tau v' = K (g - x) - D v with x' = g' is
    # e = D tau g' / K (tau = 1 s here); with kv = D it is 0.
    from dmp_handover.dmp import DMP

    t = np.linspace(0.0, 1.0, 201)
    y = minimum_jerk(t)[:, None] * np.array([0.3])
    K = 150.0
    D = 2.0 * np.sqrt(K)
    speed = 0.1  # m/s
    t_obs = np.arange(0.0, 4.0, 0.01)
    obs = (0.3 + speed * t_obs)[:, None]
    lag = {}
    for kv in (0.0, D):
        dmp = DMP.learn(t, y, formulation="decoupled", K=K, D=D, kv=kv)
        path = drive(dmp, t_obs, obs, 0.0, 3.9, np.zeros(1), goal_velocity=kv > 0)
        lag[kv] = float(np.interp(3.9, t_obs, obs[:, 0]) - path.position[-1, 0])
    # The goal is a staircase (zero-order hold of 10 ms samples): seen through the DMP, whose
    # bandwidth (sqrt(K) = 12 rad/s) is far below the 628 rad/s of the steps, it is the ramp
    # delayed by half a sample period, which adds speed * 5 ms = 0.5 mm to either lag. The
    # estimator is exact at constant speed. Ripple of the staircase at the output: ~1e-7 m.
    hold_lag = speed * 0.01 / 2.0
    assert lag[0.0] == pytest.approx(D * speed / K + hold_lag, abs=1e-4)
    assert lag[D] == pytest.approx(hold_lag, abs=1e-4)


def test_velocity_term_removes_the_overshoot_past_an_approaching_hand():
    """The mechanism of Fig 6, on a synthetic 1-D exchange.

    The robot reaches from 0 toward +x (demonstrated: 0 -> 0.5 m in 1 s) while the partner's
    hand comes toward it, from 1.0 m to 0.55 m over 1.2 s. Writing the goal attractor for the
    error e = g - x once w_g = 1 (tau v' = K e - D v + kv tau g', tau x' = v):

        tau^2 e'' = tau^2 g'' - K e - D tau e' + (D - kv) tau g'

    Without kv the approaching goal (g' < 0) forces e below 0: the DMP passes the point where
    it meets the hand and has to come back (a reversal). kv = D cancels that forcing, leaving
    only the goal's acceleration. So the reversal must be clearly there without kv (more than
    the 2 cm goal tolerance) and at most half as large with kv = D.
    """
    from dmp_handover.dmp import DMP
    from dmp_handover.experiment.metrics import reversal

    t = np.linspace(0.0, 1.0, 201)
    y = 0.5 * minimum_jerk(t)
    t_obs = np.arange(0.0, 2.5, 0.01)
    hand = (1.0 - 0.45 * minimum_jerk(np.clip(t_obs / 1.2, 0.0, 1.0)))[:, None]
    K = 150.0
    D = 2.0 * np.sqrt(K)
    rev = {}
    for kv in (0.0, D):
        dmp = DMP.learn(t, y, formulation="decoupled", K=K, D=D, kv=kv)
        path = drive(dmp, t_obs, hand, 0.0, 2.4, np.zeros(1), goal_velocity=kv > 0)
        assert path.position[-1, 0] == pytest.approx(0.55, abs=1e-3)  # both end at the hand
        rev[kv] = reversal(path.position)
    assert rev[0.0] > 0.02
    assert rev[D] < 0.5 * rev[0.0]


# ------------------------------------------------------------------------------ report --
def rows_for(bags, **per_formulation):
    out = []
    for name, values in per_formulation.items():
        for bag, (rmse, final, rev, ttg) in zip(bags, values, strict=True):
            out.append({"bag": bag, "formulation": name, "rmse_m": rmse, "final_error_m": final,
                        "reversal_m": rev, "time_to_goal_s": ttg, "peak_speed_mps": 1.0})
    return out


BAGS = ["bags/a", "bags/b"]


def test_summary_means_and_worsts_by_hand():
    rows = rows_for(BAGS, bio=[(0.10, 0.01, 0.02, None), (0.20, 0.03, 0.00, 0.5)])
    s = report.summarise(rows)["bio"]
    assert s.rmse_mean == pytest.approx(0.15) and s.rmse_worst == pytest.approx(0.20)
    assert s.final_error_worst == pytest.approx(0.03)
    assert s.reversal_mean == pytest.approx(0.01)
    assert s.time_to_goal_mean == pytest.approx(0.5) and s.n_reached == 1


def test_claims_that_hold_and_that_do_not():
    rows = rows_for(
        BAGS,
        bio=[(0.10, 0.01, 0.00, 0.5), (0.10, 0.01, 0.00, 0.5)],
        decoupled=[(0.05, 0.01, 0.03, 0.5), (0.06, 0.01, 0.02, 0.5)],
        decoupled_kv=[(0.12, 0.01, 0.00, 0.5), (0.13, 0.025, 0.01, 0.5)],
    )
    claims = {c.label: c for c in report.check_claims(rows)}
    assert claims["a"].holds  # 5 mm < 25 mm
    assert not claims["b"].holds  # 25 mm on bag b
    assert "1/2" in claims["b"].evidence
    assert claims["c (decoupled)"].holds
    assert not claims["c (decoupled_kv)"].holds


def test_report_lists_tables_claims_and_figures(tmp_path):
    rows = rows_for(
        BAGS,
        original=[(0.2, 0.01, 0.0, 0.5)] * 2,
        bio=[(0.1, 0.01, 0.0, 0.5)] * 2,
        decoupled=[(0.05, 0.01, 0.03, 0.5)] * 2,
        decoupled_kv=[(0.04, 0.01, 0.0, 0.5)] * 2,
    )
    fig = tmp_path / "fig6_reversal_without_kv.png"
    path = report.write_report(
        tmp_path / "report.md", demo="bags/demo", sequences=BAGS, parameters={"K": 150},
        results=rows,
        sweeps=[report.SweepTable("Sweep of K", ["K", "x"], [["150", "1"]], "because")],
        figures=[("Fig 6", fig)], method_notes=["note"],
    )
    text = path.read_text()
    for formulation in ("original", "bio", "decoupled", "decoupled_kv"):
        assert f"| {formulation} |" in text
    assert "Sweep of K" in text and "because" in text
    assert "](fig6_reversal_without_kv.png)" in text
    assert "does NOT hold" not in text  # every claim holds on these rows


# ----------------------------------------------------------------------- unusable bags --
@pytest.fixture(scope="module")
def sequence():
    """One synthetic handover (not written), to derive broken recordings from."""
    from dmp_handover.recordings.synthesis import synthesize_sequence

    return synthesize_sequence(0, 1)


def write_variant(sequence, path, markers):
    from dataclasses import replace

    from dmp_handover.recordings.synthesis import write_sequence

    return write_sequence(replace(sequence, markers=markers), path)


def run_cli(args, capsys):
    from dmp_handover.cli import main

    status = main(args)
    return status, capsys.readouterr().err.strip().splitlines()


def test_evaluate_exits_2_on_a_bag_without_a_shoulder_marker(sequence, bundled_bags, tmp_path,
                                                             capsys):
    markers = [m for m in sequence.markers if m.topic != "/mocap/receiver/shoulder"]
    bag = write_variant(sequence, tmp_path / "no_shoulder", markers)
    status, err = run_cli(["evaluate", str(bag), "--out", str(tmp_path / "out")], capsys)
    assert status == 2
    assert len(err) == 1 and "no_shoulder" in err[0] and "/mocap/receiver/shoulder" in err[0]


def test_evaluate_exits_2_when_the_receiver_never_moves(sequence, bundled_bags, tmp_path,
                                                        capsys):
    from dataclasses import replace

    still = []
    for m in sequence.markers:
        if m.topic.startswith("/mocap/receiver/"):
            m = replace(m, position=np.broadcast_to(m.position[0], m.position.shape).copy())
        still.append(m)
    bag = write_variant(sequence, tmp_path / "still", still)
    status, err = run_cli(["evaluate", str(bag), "--out", str(tmp_path / "out")], capsys)
    assert status == 2
    assert len(err) == 1 and "still" in err[0] and "no motion" in err[0]


def test_evaluate_exits_2_on_a_corrupt_bag(sequence, bundled_bags, tmp_path, capsys):
    bag = write_variant(sequence, tmp_path / "corrupt", sequence.markers)
    (mcap,) = bag.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 3] + b"\0" * 64)
    status, err = run_cli(["evaluate", str(bag), "--out", str(tmp_path / "out")], capsys)
    assert status == 2
    assert len(err) == 1 and "corrupt" in err[0]
    assert not (tmp_path / "out" / "metrics.json").exists()  # nothing half-written


# ---------------------------------------------------------------- bundled recordings --
@pytest.fixture(scope="module")
def evaluation(tmp_path_factory, bundled_bags):
    from dmp_handover.experiment.evaluate import run_evaluation

    out = tmp_path_factory.mktemp("evaluate")
    return run_evaluation(None, None, out, progress=False)


@pytest.mark.slow
def test_metrics_json_has_every_field_for_every_sequence_and_formulation(evaluation,
                                                                        bundled_bags):
    data = json.loads(evaluation.metrics_file.read_text())
    demo, others = bundled_bags
    assert data["demo"] == str(demo)
    assert len(data["results"]) == len(report.FORMULATIONS) * len(others)
    for row in data["results"]:
        assert FIELDS <= set(row)
        assert row["formulation"] in report.FORMULATIONS
        for key in ("rmse_m", "final_error_m", "reversal_m", "peak_speed_mps"):
            assert np.isfinite(row[key]) and row[key] >= 0.0


@pytest.mark.slow
def test_velocity_term_removes_the_reversal(evaluation):
    """Claim (a): the reversal of decoupled_kv is below that of decoupled."""
    s = report.summarise(evaluation.rows)
    assert s["decoupled_kv"].reversal_mean < s["decoupled"].reversal_mean


@pytest.mark.slow
def test_decoupled_kv_ends_at_the_observed_hand_on_every_sequence(evaluation):
    """Claim (b): final error of decoupled_kv under 2 cm on every sequence."""
    finals = [r["final_error_m"] for r in evaluation.rows if r["formulation"] == "decoupled_kv"]
    assert max(finals) < 0.02


@pytest.mark.slow
def test_report_states_honestly_which_claims_hold(evaluation):
    """Each claim's verdict in report.md is what metrics.json says, whichever way it goes."""
    data = json.loads(evaluation.metrics_file.read_text())["results"]
    s = report.summarise(data)
    finals = [r["final_error_m"] for r in data if r["formulation"] == "decoupled_kv"]
    expected = {
        "a": s["decoupled_kv"].reversal_mean < s["decoupled"].reversal_mean,
        "b": max(finals) < 0.02,
        "c (decoupled)": s["decoupled"].rmse_mean < s["bio"].rmse_mean,
        "c (decoupled_kv)": s["decoupled_kv"].rmse_mean < s["bio"].rmse_mean,
    }
    text = evaluation.report_file.read_text()
    for label, holds in expected.items():
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {label} |"))
        assert ("does NOT hold" not in line) == holds, line
    line = next(ln for ln in text.splitlines() if ln.startswith("| c (decoupled) |"))
    assert f"{s['decoupled'].rmse_mean * 1e3:.1f} mm" in line
    for f in evaluation.figures:
        assert f.exists() and f"]({f.name})" in text
    names = {f.name for f in evaluation.figures}
    assert {"fig6_reversal_without_kv.png", "fig6_reversal_with_kv.png", "fig8_x_axis.png",
            "fig9_y_axis.png", "fig10_z_axis.png", "exchange_3d.png"} <= names
