"""The paper's experiment (Section IV) on recordings: ``dmp-handover evaluate``.

Learn the receiver's right hand from the demonstration sequence; for every other sequence and
every formulation start the DMP where and when that sequence's receiver started moving, drive it
with the giver's observed hand as the goal at every instant, and compare the generated path
with the receiver's recorded response (docs/cli.md, docs/metrics.md).

Conventions
-----------
- Frame: each recording's own robot frame ``lwr_base`` (docs/ros_graph.md: the receiver's
  shoulder at the start, z up, x toward the giver's shoulder), the frame the DMP node runs in and
  the frame ``dmp-handover learn`` writes. Every metric but ``reversal_m`` is invariant to that
  rigid change of frame; ``reversal_m`` is defined per axis of the robot frame.
- Time: the DMP starts (t = 0, phase 1) at the receiver's detected onset and runs on a fixed
  step ``dt`` until the exchange time (metadata, or the closest approach of the hands).
- Causality: at each step the goal is the latest giver sample observed at or before the start
  of the step (zero-order hold), and ``decoupled_kv`` gets the goal velocity from the core's
  causal :class:`~dmp_handover.dmp.GoalVelocityEstimator` updated with each sample as it
  arrives. Nothing from the future of the observed hand enters the generated path.
- One implementation: the DMP is driven by the robot controller's own motion code
  (:mod:`dmp_handover.control.motion_clock`: :class:`~dmp_handover.control.GoalHistory`,
  :class:`~dmp_handover.control.ClockedMotion` and its batch form
  :func:`~dmp_handover.control.motion_path`), i.e. the Cartesian part of
  :class:`~dmp_handover.control.HandoverController` with an ideal robot (no IK, no envelope,
  no workspace clamp), so the experiment and the robot loop cannot disagree.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmp_handover.control.controller import ControllerConfig
from dmp_handover.control.dmp_config import exchange_offset_of as controller_offset
from dmp_handover.control.goal_model import (
    GoalEstimate,
    GoalModel,
    GoalModelConfig,
    exchange_lag_of,
)
from dmp_handover.control.motion_clock import (
    TIME_TOLERANCE_S,
    ArrivalHistory,
    ClockedMotion,
    Coupling,
    GoalHistory,
    motion_path,
)
from dmp_handover.dmp import GoalVelocityEstimator
from dmp_handover.dmp.timing import TimingCoupler, demonstration_arrival
from dmp_handover.errors import InputError, RecordingError
from dmp_handover.experiment import metrics, report
from dmp_handover.experiment.learn import (
    Demonstration,
    exchange_time_of,
    extract_demonstration,
    learn_demonstration,
    load_for_experiment,
    low_pass,
    reach_onset,
    robot_frame_in_mocap,
)
from dmp_handover.experiment.results import Result, Scores
from dmp_handover.experiment.settings import (  # noqa: F401 - importable from here too
    DEFAULT_ALPHA,
    DEFAULT_N_BASIS,
    DEFAULT_SETTINGS,
    DmpSettings,
)
from dmp_handover.experiment.variants import (
    DMP_VARIANTS,
    OPTION_VARIANTS,
    REPLAY,
    VARIANTS,
    WITH_GOAL_VELOCITY,
    formulation_of,
    options_of,
)

#: The DMP formulations of the experiment (:data:`~.variants.DMP_VARIANTS`).
FORMULATIONS = DMP_VARIANTS

#: The arrival of ``arrival_time_error_s``: within this of where the path ends (m).
ARRIVAL_TOLERANCE_M = 0.02

#: Integration step of the DMP while driving it (s): 500 Hz, a control-loop rate.
DEFAULT_DT = 0.002

#: Cut-off of the causal goal-velocity estimator (Hz): the controller's default.
GOAL_VELOCITY_CUTOFF_HZ = ControllerConfig.goal_velocity_cutoff_hz

#: The DMP keeps running this long after the exchange (while both hands hold the object), so
#: that ``time_to_goal_s`` can tell a DMP that arrives shortly after the partner from one that
#: never arrives (s). Every other metric is computed on [onset, exchange].
RUN_AFTER_EXCHANGE_S = 0.5




@dataclass(frozen=True)
class Trial:
    """One recording prepared for driving: both right hands in its ``lwr_base``."""

    name: str
    path: Path
    t_receiver: NDArray  # (N,) s on the recording's clock
    receiver: NDArray  # (N, 3) m in lwr_base
    t_giver: NDArray  # (R,) s
    giver: NDArray  # (R, 3) m in lwr_base
    onset_time: float  # receiver's detected onset (s)
    exchange_time: float  # (s)
    exchange_from: str  # "exchange_time" or "closest approach"
    end_time: float  # end of the run: exchange + RUN_AFTER_EXCHANGE_S, within the giver track
    partner_peak_speed: float  # receiver's peak speed over [onset, exchange] (m/s, low-passed)
    already_moving: bool = False  # the receiver moved from the first sample on
    pair: int | None = None  # the recording's pair of people (info "pair"), if known

    @cached_property
    def giver_estimates(self) -> list[GoalEstimate]:
        """The ``predicted`` goal model run causally on the giver's hand, one estimate per
        sample (no exchange lag: it is the demonstration's, added by the caller); computed
        once per trial (about a millisecond per sample) and shared by every design."""
        model = GoalModel(self.giver.shape[1], GoalModelConfig(kind="predicted"))
        return model.update_many(self.t_giver, self.giver)


@dataclass(frozen=True)
class DrivenPath:
    """A generated hand path on the recording's clock."""

    t: NDArray  # (M,) s
    position: NDArray  # (M, 3) m


def load_trial(path: Path) -> Trial:
    """Load a recording and prepare it for driving.

    Parameters
    ----------
    path : Path
        A rosbag2 recording (docs/recordings.md).

    Returns
    -------
    Trial

    Raises
    ------
    RecordingError
        If the bag cannot be read, lacks a hand or shoulder topic, the receiver never moves, or
        the giver is not observed from the receiver's onset to the exchange.
    """
    return trial_of_recording(load_for_experiment(path), path)


def trial_of_recording(rec, path: Path | str | None = None) -> Trial:
    """:func:`load_trial` of a loaded :class:`~dmp_handover.recordings.Recording` (e.g. the
    in-memory import of a KTH file, :meth:`~dmp_handover.recordings.kth.KthHandover.recording`).

    The receiver's onset is :func:`~dmp_handover.experiment.learn.reach_onset` (held frames
    dropped, fidgeting skipped, a receiver already moving starts at the first sample).
    """
    path = rec.path if path is None else path
    to_robot = robot_frame_in_mocap(rec, "receiver").inverse()
    receiver = rec.marker("receiver", "hand")
    giver = rec.marker("giver", "hand")
    exchange, exchange_from = exchange_time_of(rec)
    reach = reach_onset(receiver, exchange)
    if reach is None:
        raise RecordingError(f"{path}: no motion of the receiver's hand found")
    onset = reach.time
    if exchange <= onset + 0.1:
        raise RecordingError(
            f"{path}: the receiver starts moving at {onset:.2f} s, not before the exchange at "
            f"{exchange:.2f} s"
        )
    if giver.t[0] > onset or giver.t[-1] < exchange:
        raise RecordingError(
            f"{path}: /mocap/giver/hand covers [{giver.t[0]:.2f}, {giver.t[-1]:.2f}] s, not the "
            f"receiver's motion [{onset:.2f}, {exchange:.2f}] s"
        )
    receiver_xyz = to_robot.apply(receiver.position)
    smooth = low_pass(receiver.t, receiver_xyz)
    approach = (receiver.t >= onset) & (receiver.t <= exchange)
    return Trial(
        name=rec.name,
        path=Path(path),
        t_receiver=receiver.t,
        receiver=receiver_xyz,
        t_giver=giver.t,
        giver=to_robot.apply(giver.position),
        onset_time=float(onset),
        exchange_time=float(exchange),
        exchange_from=exchange_from,
        end_time=float(min(exchange + RUN_AFTER_EXCHANGE_S, giver.t[-1])),
        partner_peak_speed=metrics.peak_speed(receiver.t[approach], smooth[approach]),
        already_moving=reach.already_moving,
        pair=(rec.info or {}).get("pair"),
    )


def drive(
    dmp,
    t_observed: ArrayLike,
    observed: ArrayLike,
    t_start: float,
    t_end: float,
    x0: ArrayLike,
    dt: float = DEFAULT_DT,
    goal_velocity: bool = False,
    cutoff_hz: float = GOAL_VELOCITY_CUTOFF_HZ,
    include_times: Sequence[float] = (),
    online: bool = False,
    goal_offset: ArrayLike | None = None,
) -> DrivenPath:
    """Run a DMP with an observed hand as its moving goal, causally, as the robot's controller
    does: its motion (:class:`~dmp_handover.control.ClockedMotion` on a
    :class:`~dmp_handover.control.GoalHistory`) with an ideal robot.

    The DMP starts at ``x0`` at ``t_start`` and is integrated on the grid
    :math:`t_k = t_{start} + k\\,dt` up to ``t_end``. During the step :math:`[t_k, t_k + dt]`
    the goal is the latest observed sample with time :math:`\\le t_k` (zero-order hold: linear
    interpolation toward the next sample would use the future; a sample within
    :data:`~dmp_handover.control.motion_clock.TIME_TOLERANCE_S` after :math:`t_k` counts as at
    it, the float resolution of a clock), a time between grid points (``t_end``,
    ``include_times``) is the cubic Hermite interpolant of the grid states, and with
    ``goal_velocity`` the eq 11 term gets

    .. math::

        \\dot g(t_k) = \\mathrm{GoalVelocityEstimator.update}(t_i, g_i),\\quad
        t_i = \\max \\{t_j \\le t_k\\}

    the estimator's output after the latest sample (it is updated once per observed sample,
    in order, and each output depends on that sample and earlier ones only). So the position
    at any time :math:`t` depends only on observed samples at or before the last grid point
    before :math:`t`. With ``dt`` at most
    :data:`~dmp_handover.control.motion_clock.MAX_GRID_S` this is the grid of a
    :class:`~dmp_handover.control.HandoverController` at ``rate_hz = 1 / dt``, and the path
    its Cartesian setpoints (``Setpoint.position``) at the same times, for the goal
    ``hand + goal_offset`` inside the workspace.

    Parameters
    ----------
    dmp : DMP
        The DMP to run (its formulation and gains).
    t_observed : array_like, shape (R,)
        Times of the observed hand (s), strictly increasing, ``t_observed[0] <= t_start``.
    observed : array_like, shape (R, d)
        Observed hand positions (m).
    t_start, t_end : float
        Start and end of the run (s, the observed clock).
    x0 : array_like, shape (d,)
        Start position of the DMP (m).
    dt : float
        Integration step (s), > 0.
    goal_velocity : bool
        Estimate the goal velocity online and pass it to the DMP (``decoupled_kv``).
    cutoff_hz : float
        Cut-off of the goal-velocity estimator (Hz).
    include_times : sequence of float
        Times inside (t_start, t_end) at which a sample is wanted exactly (e.g. the exchange):
        sampled there as a controller tick at that time would be.
    online : bool
        Feed the observed samples one by one to a :class:`~dmp_handover.control.GoalHistory`
        and sample the :class:`~dmp_handover.control.ClockedMotion` at each time (stepping the
        online integrator, as the controller does) instead of its batch form
        :func:`~dmp_handover.control.motion_path` (the default: several times faster, the same
        result to round-off).
    goal_offset : array_like, shape (d,), optional
        Added to every observed sample before it becomes the goal: the exchange offset (the
        robot's hand relative to the partner's at the exchange, ``metadata["exchange_offset"]``
        of a learned DMP). None: zero, the goal is the observed hand (the paper).

    Returns
    -------
    DrivenPath
        Times ``t_start + k dt`` (k = 0..M), ``t_end`` (after a last shorter step when
        ``t_end - t_start`` is not a multiple of ``dt``) and ``include_times``, and the
        positions there, starting at ``x0``.

    Raises
    ------
    ValueError
        If the observed hand starts after ``t_start`` or ``dt``/times are inconsistent.
    """
    inputs = _drive_inputs(
        t_observed, _offset(observed, goal_offset), t_start, t_end, dt, goal_velocity,
        cutoff_hz, include_times,
    )
    start = np.asarray(x0, dtype=float)
    if not online:
        return _run(dmp, inputs, start)
    # the controller's way: each sample enters the history when it is observed, and the
    # motion is sampled at each time (integrating the grid steps up to it)
    dmp.step_table(inputs.grid_s)
    history = GoalHistory(maxlen=max(len(inputs.goal_times), 1))
    received, goals, velocities = inputs.goal_times, inputs.goals, inputs.velocities
    n_received = 0

    def receive_until(t: float) -> None:
        nonlocal n_received
        while n_received < len(received) and received[n_received] <= t:
            history.append(float(received[n_received]), goals[n_received],
                           velocities[n_received])  # fmt: skip
            n_received += 1

    receive_until(inputs.t_start)
    motion = ClockedMotion(dmp, start, inputs.t_start, inputs.grid_s, history)
    path = np.empty((inputs.times.size, start.size))
    for k, t in enumerate(inputs.times.tolist()):
        receive_until(t)
        path[k] = motion.sample(t)[0]
    return DrivenPath(inputs.times, path)


def _offset(observed: ArrayLike, goal_offset: ArrayLike | None) -> NDArray:
    """The observed hand plus the exchange offset (the goal of :func:`drive`)."""
    obs = np.asarray(observed, dtype=float)
    if goal_offset is None:
        return obs
    offset = np.asarray(goal_offset, dtype=float).reshape(-1)
    if obs.ndim != 2 or offset.shape != (obs.shape[1],) or not np.all(np.isfinite(offset)):
        raise ValueError(
            f"goal_offset: expected {obs.shape[-1]} finite values, got {offset.tolist()}"
        )
    return obs + offset


def exchange_offset_of(dmp) -> NDArray:
    """``metadata["exchange_offset"]`` of a learned DMP (m, its frame), zeros when absent: the
    controller's reader (:func:`dmp_handover.control.exchange_offset_of`), a bad value as the
    experiment's InputError."""
    try:
        return controller_offset(dmp)
    except ValueError as err:
        raise InputError(str(err)) from err


@dataclass(frozen=True)
class _DriveInputs:
    """The sample times and the goal history of one run of :func:`drive`."""

    t_start: float  # s, the observed clock
    grid_s: float  # s, the integration grid (drive's dt)
    times: NDArray  # (M + 1,) s, the observed clock, from t_start: where the path is sampled
    goal_times: NDArray  # (R,) s, when each goal was observed
    goals: NDArray  # (R, d) observed hand plus the offset
    velocities: NDArray  # (R, d) goal-velocity estimate after each (zeros without it)


def _drive_inputs(
    t_observed: ArrayLike,
    observed: ArrayLike,
    t_start: float,
    t_end: float,
    dt: float,
    goal_velocity: bool,
    cutoff_hz: float,
    include_times: Sequence[float],
) -> _DriveInputs:
    """Check the arguments of :func:`drive` and build its sample times and goal history."""
    t_obs = np.asarray(t_observed, dtype=float)
    obs = np.asarray(observed, dtype=float)
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: must be a finite value > 0, got {dt}")
    if not t_end > t_start:
        raise ValueError(f"t_end ({t_end}) must be after t_start ({t_start})")
    if t_obs.ndim != 1 or obs.ndim != 2 or obs.shape[0] != t_obs.shape[0] or t_obs.size == 0:
        raise ValueError(f"observed: expected (R, d) samples at (R,) times, got {obs.shape}")
    if t_obs[0] > t_start + TIME_TOLERANCE_S:  # as the hold counts a sample at a grid time
        raise ValueError(
            f"t_observed: the observed hand starts at {t_obs[0]:.3f} s, after t_start "
            f"{t_start:.3f} s: the goal at start is unknown"
        )
    grid = t_start + dt * np.arange(math.floor((t_end - t_start) / dt + 1e-9) + 1)
    extra = [t for t in (t_end, *include_times) if t_start < t <= t_end]
    times = np.unique(np.concatenate([grid, extra]))
    times = times[np.concatenate([[True], np.diff(times) > 1e-9])]  # no sliver steps
    # the samples any step can hold (none after the last time)
    used = int(np.searchsorted(t_obs, times[-1] + TIME_TOLERANCE_S, side="right"))
    t_obs, obs = t_obs[:used], obs[:used]
    if goal_velocity:
        # the estimate after each observed sample depends on that sample and earlier ones
        # only, so holding it from the sample's time on is causal
        velocities = GoalVelocityEstimator(obs.shape[1], cutoff_hz=cutoff_hz).update_many(
            t_obs, obs
        )
    else:
        velocities = np.zeros_like(obs)
    return _DriveInputs(float(t_start), float(dt), times, t_obs, obs, velocities)


def _run(dmp, inputs: _DriveInputs, x0: NDArray) -> DrivenPath:
    """The controller's motion sampled at the inputs' times, in one batch (:func:`drive`'s
    default mode)."""
    positions, _ = motion_path(
        dmp, x0, inputs.t_start, inputs.grid_s, inputs.goal_times, inputs.goals,
        inputs.velocities, inputs.times,
    )
    return DrivenPath(inputs.times, positions)


def formulation_dmps(base, settings: DmpSettings) -> dict:
    """The DMPs of the experiment relearned from the base DMP's demonstration.

    ``original`` (eq 1-4), ``bio`` (eq 5) and ``decoupled`` (eq 7-10) run with kv = 0;
    ``decoupled_kv`` is the decoupled DMP with the velocity term of eq 11, and the option
    variants (:data:`~.variants.OPTION_VARIANTS`) run that same DMP.
    """
    common = dict(K=settings.K, D=settings.D, alpha=settings.alpha, mu=settings.mu,
                  sigma=settings.sigma, n_basis=settings.n_basis)
    dmps = {
        name: base.with_parameters(
            formulation=formulation_of(name),
            kv=settings.kv if name == WITH_GOAL_VELOCITY else 0.0, **common,
        )
        for name in DMP_VARIANTS
    }
    # the options run decoupled_kv (eq 7-11) with another goal model or timing
    return dmps | {name: dmps[WITH_GOAL_VELOCITY] for name in OPTION_VARIANTS}


def run_trial(dmp, trial: Trial, formulation: str, dt: float = DEFAULT_DT,
              goal_offset: ArrayLike | None = None) -> DrivenPath:  # fmt: skip
    """Drive one DMP with one trial's giver hand, from the receiver's onset to the run's end.

    The start position is the receiver's hand at its onset (de-noised, as the robot knows its
    own position exactly); the goal velocity is estimated for ``decoupled_kv`` only.
    """
    return drive(
        dmp,
        trial.t_giver,
        trial.giver,
        trial.onset_time,
        trial.end_time,
        start_position(trial),
        dt=dt,
        goal_velocity=formulation == "decoupled_kv",
        include_times=(trial.exchange_time,),
        goal_offset=goal_offset,
    )


def start_position(trial: Trial) -> NDArray:
    """The DMP's start: the receiver's hand at its onset, de-noised by ``smooth_track``."""
    return metrics.smooth_track(trial.t_receiver, trial.receiver, [trial.onset_time])[0]


@dataclass(frozen=True)
class TrialPlan:
    """What :func:`run_trial` computes from a trial alone, shared by every DMP driven with it.

    The start position, the sample times and the goal history do not depend on the DMP, nor
    does the goal-velocity estimate (``decoupled_kv``), so :func:`evaluate_trials` and :func:`sweep`
    compute them once per trial instead of once per formulation and setting; driving with a
    plan gives the same path as :func:`run_trial`, bit for bit.
    """

    x0: NDArray
    held: _DriveInputs  # goal velocity zero (kv = 0 formulations)
    estimated: _DriveInputs | None  # goal velocity estimated (decoupled_kv), if planned
    #: goal_model "predicted": the predicted exchange point plus the offset, with its estimated
    #: velocity (the option variants), if planned
    predicted: _DriveInputs | None = None
    #: the giver's predicted arrival plus the exchange lag (s, nan: none) after each giver
    #: sample, at the samples' times (timing "coupled"), if planned
    arrivals: NDArray | None = None


def plan_trial(trial: Trial, dt: float = DEFAULT_DT, goal_velocity: bool = True,
               goal_offset: ArrayLike | None = None, options: bool = False,
               exchange_lag_s: float = 0.0) -> TrialPlan:  # fmt: skip
    """The :class:`TrialPlan` of a trial (with the goal-velocity estimate if ``goal_velocity``;
    ``goal_offset`` as for :func:`drive`; with ``options`` the predicted goals and arrivals of
    the option variants, ``exchange_lag_s`` added to the arrivals)."""
    inputs = _drive_inputs(
        trial.t_giver, _offset(trial.giver, goal_offset), trial.onset_time, trial.end_time, dt,
        goal_velocity,
        GOAL_VELOCITY_CUTOFF_HZ, (trial.exchange_time,),
    )
    predicted = arrivals = None
    if options:
        estimates = trial.giver_estimates
        points = np.array([e.point for e in estimates])
        predicted = _drive_inputs(
            trial.t_giver, _offset(points, goal_offset), trial.onset_time, trial.end_time, dt,
            True, GOAL_VELOCITY_CUTOFF_HZ, (trial.exchange_time,),
        )
        arrivals = np.array([e.arrival_time for e in estimates]) + float(exchange_lag_s)
    if not goal_velocity:
        return TrialPlan(start_position(trial), inputs, None, predicted, arrivals)
    # the same times and goals with the velocity drive() holds at zero for kv = 0
    held = replace(inputs, velocities=np.zeros_like(inputs.goals))
    return TrialPlan(start_position(trial), held, inputs, predicted, arrivals)


def run_planned(dmp, plan: TrialPlan, formulation: str) -> DrivenPath:
    """:func:`run_trial` from a :class:`TrialPlan` of the trial (the same path); the option
    variants (:data:`~.variants.OPTIONS`) as the controller runs them (:func:`run_options`)."""
    if formulation in OPTION_VARIANTS:
        goal_model, timing = options_of(formulation)
        return run_options(dmp, plan, goal_model, timing)
    if formulation != "decoupled_kv":
        return _run(dmp, plan.held, plan.x0)
    if plan.estimated is None:
        raise ValueError("plan: made without the goal-velocity estimate that decoupled_kv needs")
    return _run(dmp, plan.estimated, plan.x0)


def run_options(dmp, plan: TrialPlan, goal_model: str = "observed",
                timing: str = "fixed") -> DrivenPath:  # fmt: skip
    """The controller's motion with the options ``goal_model`` and ``timing``
    (:mod:`dmp_handover.control.goal_model`) on a planned trial.

    ``predicted`` takes the goals from the predicted exchange point (plus the offset, its
    velocity estimated causally for eq 11); ``coupled`` steps the online
    :class:`~dmp_handover.control.ClockedMotion` with its :class:`~dmp_handover.control.
    motion_clock.Coupling` (tau set before each grid step from the arrival held at the step's
    start, what the controller does); ``fixed`` the batch :func:`motion_path`. The paper's
    ``("observed", "fixed")`` is ``decoupled_kv``.
    """
    inputs = plan.predicted if goal_model == "predicted" else plan.estimated
    if inputs is None or (timing == "coupled" and plan.arrivals is None):
        raise ValueError("plan: made without the inputs of the options (plan_trial(options=True))")
    if timing == "fixed":
        return _run(dmp, inputs, plan.x0)
    dmp.step_table(inputs.grid_s)
    goals = GoalHistory(maxlen=max(len(inputs.goal_times), 1))
    arrivals = ArrivalHistory(maxlen=max(len(inputs.goal_times), 1))
    for t, goal, velocity, arrival in zip(inputs.goal_times.tolist(), inputs.goals,
                                          inputs.velocities, plan.arrivals.tolist(),
                                          strict=False):  # fmt: skip
        goals.append(t, goal, velocity)
        arrivals.append(t, arrival)
    coupler = TimingCoupler(float(dmp.tau), _arrival_u(dmp))
    motion = ClockedMotion(dmp, plan.x0, inputs.t_start, inputs.grid_s, goals,
                           coupling=Coupling(coupler, arrivals))  # fmt: skip
    path = np.array([motion.sample(t)[0] for t in inputs.times.tolist()])
    return DrivenPath(inputs.times, path)


def _arrival_u(dmp) -> float:
    """Normalised time at which a DMP's demonstration arrives (:func:`demonstration_arrival`)."""
    return demonstration_arrival(dmp.demo_t, dmp.demo_y, ARRIVAL_TOLERANCE_M)


def approach_part(trial: Trial, path: DrivenPath) -> DrivenPath:
    """The part of a generated path from the receiver's onset to the exchange."""
    inside = path.t <= trial.exchange_time + 1e-9
    return DrivenPath(path.t[inside], path.position[inside])


def replay_path(base, trial: Trial, plan: TrialPlan) -> DrivenPath:
    """The ``replay`` baseline: the demonstration's path shifted to the trial's start, no DMP.

    .. math::

        x(t) = x_0 + y_{demo}(\\min(t - t_{onset}, \\tau)) - y_{demo}(0)

    on the plan's time grid (the demonstration interpolated linearly, held at its end after
    tau): what a robot that ignores the partner's hand and repeats the demonstrated motion
    would do. Every DMP number is to be read against it.
    """
    times = plan.held.times
    elapsed = np.clip(times - trial.onset_time, 0.0, float(base.demo_t[-1]))
    y = np.asarray(base.demo_y, dtype=float).reshape(len(base.demo_t), -1)
    shape = np.column_stack([np.interp(elapsed, base.demo_t, y[:, k]) for k in range(y.shape[1])])
    return DrivenPath(times, plan.x0 + shape - y[0])


def score(trial: Trial, path: DrivenPath, goal_offset: ArrayLike | None = None) -> Scores:
    """The metrics of docs/metrics.md for one generated path (see :mod:`metrics`).

    - ``rmse_m``: over the approach, onset to exchange (the recorded partner's response; after
      the exchange both humans hold the object).
    - ``final_error_m``: at the exchange, to the goal (the giver's hand plus ``goal_offset``).
    - ``reversal_m``, ``peak_speed_mps``, ``time_to_goal_s`` (to the goal): over the whole run,
      which goes on :data:`RUN_AFTER_EXCHANGE_S` after the exchange: the robot's motion does
      not stop when the humans' hands meet, and a reversal (the overshoot of Fig 6) or a late
      catch-up often happens just after it; cutting the path at the exchange would hide them.
    - ``final_error_to_partner_m``: to the recorded receiver's hand at the exchange (both
      de-noised): where a human taker's hand actually was.
    - ``peak_speed_ratio``: ``peak_speed_mps`` / the receiver's peak speed over the approach.
    - ``arrival_time_error_s``: the first time from which the path stays within
      :data:`ARRIVAL_TOLERANCE_M` of where it ends, minus the exchange time (negative: it
      arrived before the human took the object); None if it never settles before its end.
    - extra: ``reversal_per_axis_m`` (x, y, z of ``lwr_base``), the partner's peak speed and
      time to the exchange.
    """
    return score_paths(trial, [path], goal_offset)[0]


def score_paths(trial: Trial, paths: Sequence[DrivenPath],
                goal_offset: ArrayLike | None = None) -> list[Scores]:  # fmt: skip
    """:func:`score` of several paths of one trial (e.g. its formulations), in order.

    Paths on one time grid (all the paths of a :class:`TrialPlan`) share the reference parts
    of the metrics (the partner interpolated, the giver's hand de-noised), computed once;
    every value equals that of :func:`score`, bit for bit.
    """
    if not paths:
        return []
    t = paths[0].t
    if not all(p.t is t or np.array_equal(p.t, t) for p in paths[1:]):
        return [row for p in paths for row in score_paths(trial, [p], goal_offset)]
    positions = [p.position for p in paths]
    goal = _offset(trial.giver, goal_offset)
    approach = t <= trial.exchange_time + 1e-9  # approach_part
    rmse = metrics.rmse_many(t[approach], [x[approach] for x in positions], trial.t_receiver,
                             trial.receiver)
    final = metrics.final_error_many(t, positions, trial.t_giver, goal, trial.exchange_time)
    to_partner = metrics.final_error_many(t, positions, trial.t_receiver, trial.receiver,
                                          trial.exchange_time)
    to_goal = metrics.time_to_goal_many(t, positions, trial.t_giver, goal,
                                        t_start=trial.onset_time)
    rows = []
    for k, x in enumerate(positions):
        per_axis = [metrics.reversal(x[:, j]) for j in range(x.shape[1])]
        peak = metrics.peak_speed(t, x)
        away = np.linalg.norm(x - x[-1], axis=1) > ARRIVAL_TOLERANCE_M
        settled = int(np.flatnonzero(away)[-1]) + 1 if away.any() else 0
        arrival = float(t[settled]) - trial.exchange_time if settled < len(t) - 1 else None
        rows.append(Scores(
            rmse_m=rmse[k],
            final_error_m=final[k],
            reversal_m=float(sum(per_axis)),
            time_to_goal_s=to_goal[k],
            peak_speed_mps=peak,
            reversal_per_axis_m=per_axis,
            partner_peak_speed_mps=trial.partner_peak_speed,
            partner_time_to_exchange_s=trial.exchange_time - trial.onset_time,
            final_error_to_partner_m=to_partner[k],
            peak_speed_ratio=peak / trial.partner_peak_speed,
            arrival_time_error_s=arrival,
        ))
    return rows


def evaluate_trials(
    base,
    trials: Sequence[Trial],
    settings: DmpSettings,
    formulations: Sequence[str] = VARIANTS,
    dt: float = DEFAULT_DT,
    progress: bool = False,
    keep_paths: bool = False,
    plans: Sequence[TrialPlan] | None = None,
    goal_offset: ArrayLike | None = None,
    extra: dict | None = None,
) -> tuple[list[Result], dict]:
    """Metrics of every (trial, variant); optionally the generated paths.

    ``plans`` (:func:`plan_trial` of each trial at ``dt`` with ``goal_offset``, in order) are
    made here when not given; :func:`sweep` passes them so that they are made once for all its
    settings. ``goal_offset`` is the exchange offset added to the observed hand (default: the
    base DMP's ``metadata["exchange_offset"]``, zeros when absent). ``extra`` fields go into
    every row (``design``, ``demo``).

    Returns
    -------
    rows : list of Result
        ``metrics.json`` result rows (plus ``onset_time_s``, ``exchange_time_s``).
    paths : dict
        ``(trial name, variant) -> DrivenPath`` if ``keep_paths``, else empty.
    """
    from tqdm import tqdm

    offset = exchange_offset_of(base) if goal_offset is None else np.asarray(goal_offset, float)
    options = any(f in OPTION_VARIANTS for f in formulations)
    try:
        lag = exchange_lag_of(base.metadata) if options else 0.0
    except ValueError as err:
        raise InputError(str(err)) from err
    if plans is None:
        plans = [plan_trial(t, dt, goal_velocity=options or WITH_GOAL_VELOCITY in formulations,
                            goal_offset=offset, options=options, exchange_lag_s=lag)
                 for t in trials]  # fmt: skip
    if len(plans) != len(trials):
        raise ValueError(f"plans: expected one per trial ({len(trials)}), got {len(plans)}")
    if options:  # plans made for the paper's variants: add the options' inputs (the same rest)
        plans = [plan if plan.predicted is not None else
                 plan_trial(t, dt, goal_offset=offset, options=True, exchange_lag_s=lag)
                 for t, plan in zip(trials, plans, strict=True)]  # fmt: skip
    dmps = formulation_dmps(base, settings)
    fields = {"exchange_offset_m": [float(v) for v in offset], **(extra or {})}
    rows, paths = [], {}
    for trial, plan in tqdm(
        list(zip(trials, plans, strict=True)), desc="evaluate", unit="seq",
        disable=not progress, file=sys.stderr,
    ):
        driven = [replay_path(base, trial, plan) if name == REPLAY
                  else run_planned(dmps[name], plan, name) for name in formulations]
        for name, path, scores in zip(formulations, driven,
                                      score_paths(trial, driven, offset), strict=True):
            rows.append(Result.of(str(trial.path), name, scores, onset_time_s=trial.onset_time,
                                  exchange_time_s=trial.exchange_time, pair=trial.pair,
                                  **fields))
            if keep_paths:
                paths[(trial.name, name)] = path
    return rows, paths


def _aggregate(rows: Sequence[dict], formulation: str) -> dict:
    sel = [r for r in rows if r["formulation"] == formulation]
    return {
        "rmse_mean": float(np.mean([r["rmse_m"] for r in sel])),
        "final_worst": float(np.max([r["final_error_m"] for r in sel])),
        "reversal_mean": float(np.mean([r["reversal_m"] for r in sel])),
        "reached": sum(r["time_to_goal_s"] is not None for r in sel),
        "speed_ratio_worst": float(
            np.max([r["peak_speed_mps"] / r["partner_peak_speed_mps"] for r in sel])
        ),
        "n": len(sel),
    }


@dataclass(frozen=True)
class SweepResult:
    """One sweep: the parameter varied, the settings of each row and their aggregates."""

    parameter: str
    values: list[float]
    settings: list[DmpSettings]
    aggregates: list[dict]  # formulation -> _aggregate
    best_index: int | None  # None for an informational sweep
    rule: str


#: Sweep grids (one parameter at a time, the others at their defaults).
K_VALUES = (50.0, 100.0, 150.0, 300.0, 500.0, 1000.0, 2000.0)
DAMPING_RATIOS = (0.5, 0.7, 1.0, 1.5, 2.0)
KV_OVER_D = (0.0, 0.5, 1.0, 1.5, 2.0)
#: Informational: the paper's mu = 0.7 is kept whatever this sweep shows.
MU_VALUES = (0.5, 0.6, 0.7, 0.8)

#: Objective of each sweep, after the paper's role for the parameter.
SWEEP_RULES = {
    "rmse": (
        "among the rows where decoupled_kv is within 2 cm of the observed hand at the exchange "
        "on every sequence (claim b: the robot is at the hand when the humans exchange), the "
        "lowest mean RMSE of decoupled_kv to the recorded partner (the paper's criterion, "
        "Section IV; K and D set how the goal attractor follows the moving goal); if no row "
        "meets claim b, the lowest worst final error"
    ),
    "reversal": (
        "among the rows where decoupled_kv is within 2 cm of the observed hand at the exchange "
        "on every sequence (claim b), the lowest mean reversal of decoupled_kv (the purpose of "
        "the velocity term, eq 11: remove the reversal of Fig 6); if no row meets claim b, the "
        "lowest worst final error"
    ),
}


def best_row(aggregates: Sequence[dict], objective: str = "rmse",
             formulation: str = "decoupled_kv") -> int:
    """Index of the best sweep row by :data:`SWEEP_RULES` ``[objective]`` on ``formulation``.

    Rows meeting claim (b) (worst final error under 2 cm) first, the lowest mean RMSE
    (``"rmse"``) or mean reversal (``"reversal"``) among them; if none meets it, the row with
    the lowest worst final error.
    """
    key = {"rmse": "rmse_mean", "reversal": "reversal_mean"}[objective]
    rows = [a[formulation] for a in aggregates]
    reaching = [i for i, a in enumerate(rows) if a["final_worst"] < 0.02]
    if not reaching:
        return min(range(len(rows)), key=lambda i: rows[i]["final_worst"])
    return min(reaching, key=lambda i: rows[i][key])


def sweep(
    base, trials: Sequence[Trial], settings: DmpSettings, dt: float = DEFAULT_DT,
    progress: bool = False, goal_offset: ArrayLike | None = None,
) -> list[SweepResult]:
    """Sweeps of K, damping ratio, kv/D (and, informational, mu) around ``settings``.

    One parameter at a time, the others at ``settings``. K and the damping ratio are scored on
    ``decoupled`` and ``decoupled_kv`` and chosen by RMSE, kv/D on ``decoupled_kv`` by
    reversal (:data:`SWEEP_RULES`). The defaults are a fixed point of this procedure on the
    bundled recordings: each is the best row of its own sweep.
    """
    from tqdm import tqdm

    plan = [
        ("K", K_VALUES, "K", ("decoupled", "decoupled_kv"), "rmse"),
        ("damping ratio", DAMPING_RATIOS, "damping_ratio", ("decoupled", "decoupled_kv"), "rmse"),
        ("kv / D", KV_OVER_D, "kv_over_d", ("decoupled_kv",), "reversal"),
        ("mu", MU_VALUES, "mu", ("decoupled_kv",), None),
    ]
    total = sum(len(values) for _, values, _, _, _ in plan)
    bar = tqdm(total=total, desc="sweep", unit="cfg", disable=not progress, file=sys.stderr)
    offset = exchange_offset_of(base) if goal_offset is None else goal_offset
    plans = [plan_trial(trial, dt, goal_offset=offset) for trial in trials]  # every setting
    out = []
    for label, values, field_name, formulations, objective in plan:
        configs, aggs = [], []
        for value in values:
            cfg = replace(settings, **{field_name: value})
            rows, _ = evaluate_trials(base, trials, cfg, formulations, dt, plans=plans,
                                      goal_offset=offset)
            configs.append(cfg)
            aggs.append({f: _aggregate(rows, f) for f in formulations})
            bar.update()
        best = best_row(aggs, objective) if objective else None
        out.append(SweepResult(label, list(values), configs, aggs, best,
                               SWEEP_RULES[objective] if objective else ""))
    bar.close()
    return out


def resolve_bags(bags: Sequence[Path] | None, demo: Path | None) -> tuple[Path, list[Path]]:
    """The demonstration and the sequences to drive with (defaults: the bundled recordings).

    Raises
    ------
    InputError
        If no sequence is left to drive with.
    """
    if bags is None or demo is None:
        from dmp_handover.recordings import bundled_recordings

        bundled_demo, bundled_others = bundled_recordings()
        demo = Path(bundled_demo) if demo is None else Path(demo)
        if bags is None:
            bags = [Path(p) for p in bundled_others]
    bags = [Path(b) for b in bags if Path(b).resolve() != Path(demo).resolve()]
    if not bags:
        raise InputError("bags: no recording to drive the DMP with besides the demonstration")
    return Path(demo), bags


def load_source(path: Path):
    """A recording for the experiment: a bag (:func:`load_for_experiment`), or a KTH source
    (a processed CSV file or a raw handover folder) imported in memory, without a bag
    (:meth:`dmp_handover.recordings.kth.KthHandover.recording`, the default scale)."""
    from dmp_handover.recordings.kth import is_kth_source, read_source

    if is_kth_source(path):
        return read_source(path).recording()
    return load_for_experiment(path)


@dataclass
class Evaluation:
    """Everything ``run_evaluation`` computed."""

    demo: Demonstration
    trials: list[Trial]
    settings: DmpSettings
    rows: list[Result]
    paths: dict
    sweeps: list[SweepResult]
    figures: list[Path]
    metrics_file: Path
    report_file: Path


def run_evaluation(
    bags: list[Path] | None,
    demo: Path | None,
    out_dir: Path,
    *,
    settings: DmpSettings = DEFAULT_SETTINGS,
    dt: float = DEFAULT_DT,
    with_sweep: bool = True,
    with_figures: bool = True,
    progress: bool = True,
    exchange_offset: ArrayLike | None = None,
    variants: Sequence[str] | None = None,
) -> Evaluation:
    """``dmp-handover evaluate``: the paper's experiment; writes metrics.json, report.md, PNGs.

    Parameters
    ----------
    bags : list of Path or None
        Sequences to drive with (default: the bundled ones, without the demonstration).
    demo : Path or None
        Sequence to learn from (default: the bundled demonstration).
    out_dir : Path
        Output directory.
    settings : DmpSettings
        DMP parameters (default: :data:`DEFAULT_SETTINGS`, mu = 0.7, sigma = 0.05).
    dt : float
        Integration step (s).
    with_sweep, with_figures : bool
        Run the parameter sweeps / draw the figures.
    progress : bool
        Progress bars on stderr.
    exchange_offset : array_like, shape (3,), optional
        The goal's offset from the observed hand (m, lwr_base); default the one learned from
        the demonstration (``[0, 0, 0]`` gives the paper's goal, the hand itself).
    variants : sequence of str, optional
        Some of :data:`~.variants.VARIANTS` (default: all).

    Returns
    -------
    Evaluation

    Raises
    ------
    RecordingError, InputError
        For a recording that cannot be used (names the bag).
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    demo_path, bag_paths = resolve_bags(bags, demo)
    demonstration = extract_demonstration(load_source(demo_path), "receiver")
    trials = [trial_of_recording(load_source(p), p) for p in bag_paths]  # fail fast
    base = learn_demonstration(demonstration, settings)
    offset = exchange_offset_of(base) if exchange_offset is None else np.asarray(
        exchange_offset, dtype=float)
    rows, paths = evaluate_trials(base, trials, settings, VARIANTS if variants is None
                                  else tuple(variants), dt=dt, progress=progress,
                                  keep_paths=True, goal_offset=offset,
                                  extra={"demo": str(demo_path), "design": "demonstration"})
    sweeps = sweep(base, trials, settings, dt, progress, offset) if with_sweep else []

    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_file = out_dir / "metrics.json"
    metrics_file.write_text(json.dumps(
        {"demo": str(demo_path), "results": [r.to_json() for r in rows]}, indent=2))

    figures: list[tuple[str, Path]] = []
    if with_figures:
        # imported here: matplotlib is slow to import and only the figures need it
        from dmp_handover.experiment.trial_figures import evaluation_figures

        figures = evaluation_figures(out_dir, demonstration, trials, rows, paths)
    parameters = {
        "K": settings.K,
        "D": f"{settings.D:.3f} (damping ratio {settings.damping_ratio})",
        "kv (decoupled_kv)": f"{settings.kv:.3f} (= {settings.kv_over_d} D)",
        "mu, sigma": f"{settings.mu}, {settings.sigma}",
        "alpha": settings.alpha,
        "basis functions": settings.n_basis,
        "tau (demonstration duration)": f"{demonstration.t[-1]:.3f} s",
        "integration step": f"{dt * 1e3:.1f} ms",
        "goal-velocity estimator cut-off": f"{GOAL_VELOCITY_CUTOFF_HZ} Hz",
        "exchange offset (goal - observed hand, lwr_base)":
            "(" + ", ".join(f"{v * 1e3:.1f}" for v in offset) + ") mm"
            + (" (learned from the demonstration)" if exchange_offset is None else " (given)"),
    }
    elapsed = time.perf_counter() - started
    report_file = report.write_report(
        out_dir / "report.md",
        demo=str(demo_path),
        sequences=[str(t.path) for t in trials],
        parameters=parameters,
        results=rows,
        sweeps=[report.sweep_table(s, settings) for s in sweeps],
        figures=figures,
        method_notes=report.method_notes(demonstration, trials, RUN_AFTER_EXCHANGE_S, offset),
        discussion=report.discussion(rows, sweeps, DEFAULT_SETTINGS.K),
        elapsed_s=elapsed,
    )
    return Evaluation(demonstration, trials, settings, rows, paths, sweeps,
                      [p for _, p in figures], metrics_file, report_file)
