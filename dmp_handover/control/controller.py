"""The handover controller: the robot's behaviour, without ROS, on a float clock.

:class:`HandoverController` moves the arm's tool to the partner's hand with a learned DMP: the
goal is the observed hand (plus the exchange offset, clamped into the workspace), the start
the measured posture; each :meth:`~HandoverController.tick` samples the DMP (eq 1-11) at the
clock's time (:mod:`dmp_handover.control.motion_clock`), turns the Cartesian setpoint into
joints with the LWR inverse kinematics and passes them through the safety envelope
(:mod:`dmp_handover.safety`). A ROS node only translates: messages to :meth:`observe_hand` and
:meth:`observe_joints`, services to :meth:`start` and :meth:`reset`, parameters to
:meth:`reconfigure`, the returned :class:`Setpoint` to messages, :attr:`events` to its log.
Times are plain floats, seconds on the node clock.

States
------
``idle``
    No motion; no setpoint (the driver holds its posture). With ``auto_start`` the onset
    detector watches the hand and starts a motion when it moves toward the robot.
``running``
    Every tick: the DMP at the tick's time, the IK, the envelope, a setpoint. A still hand
    gives a still arm: after the DMP has converged it keeps the goal.
``reached``
    The motion has run its course (time since the start at least tau) and its setpoint is
    within :data:`REACHED_DISTANCE_M` of the goal at under :data:`REACHED_SPEED_MPS`. It keeps
    following the goal as ``running`` does (a moving hand is still followed); parameter changes
    that apply to a motion are accepted again (for the next motion).
``holding``
    The goal went silent for ``goal_timeout_s`` or the joint states went stale. Its phase
    (:class:`HoldPhase`): ``braking`` (the envelope decelerates the arm within its limits,
    setpoints published), ``at_rest`` (the held posture published), ``paused`` (at rest with
    the joint states stale: nothing is published, the driver holds the last setpoint, and a
    driver that restarted is not sent a posture it is not in). At rest with fresh joint states
    the motion resumes by itself once the hand is fresh: a new motion toward the hand from the
    posture held. After a pause the controller first re-bases on the measured posture if the
    robot is elsewhere (more than one nominal period at full speed from the setpoint held: the
    driver may have restarted there), so the setpoints continue from where the robot is, and
    otherwise goes on from the setpoint held, so the stream has no step.

Inputs
------
A joint state counts from its stamp (never later than its arrival; none: its arrival), so one
delivered late is not taken for the posture now; one stamped in the future by more than the
timeout (a clock that jumped back) or older than the state already taken is dropped. The hand's
stamp (its capture time) drives the goal-velocity estimate (eq 11) and the onset; its arrival
drives freshness and the zero-order hold of the goal. Time running backwards (a looping
recording) resets the controller to ``idle`` and forgets both inputs.

Timing
------
The motion's time is the clock's time: a slow, jittery or bursty loop changes how often
setpoints are sampled, never how long the motion takes. The IK's joint step bound and the
envelope's limits use the time since the previous setpoint (the setpoints' stamps), so a late
cycle neither breaks a limit nor slows the arm below what the limits allow. From rest the next
setpoint is one nominal period ahead at most: the arm stood still (the driver held the
setpoint), and a longer gap gives it no motion to account for. Late cycles (a period over
:data:`LATE_PERIODS` nominal ones) are counted in :attr:`rate`, not logged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from dmp_handover.control.dmp_config import (
    DMP_PARAMETERS,
    check_offset,
    exchange_offset_of,
    formulation_label,
    gains_of,
    load_dmp_file,
    relearn,
    resolve_dmp_file,
)
from dmp_handover.control.goal_model import (
    GOAL_MODEL_KEY,
    TIMING_KEY,
    GoalModel,
    GoalModelConfig,
    check_option,
    exchange_lag_of,
)
from dmp_handover.control.motion_clock import (
    ArrivalHistory,
    ClockedMotion,
    Coupling,
    GoalHistory,
    grid_period,
)
from dmp_handover.control.rate import RateMonitor
from dmp_handover.dmp import DMP, GoalVelocityEstimator
from dmp_handover.dmp.formulations import FORMULATIONS
from dmp_handover.dmp.timing import TimingCoupler, demonstration_arrival
from dmp_handover.perception import OnsetDetector
from dmp_handover.safety import EnvelopeStatus, SafetyEnvelope, SafetyLimits
from dmp_handover.transforms import quaternion_from_matrix

#: Orientation tasks of the IK.
ORIENTATIONS = ("palm", "full", "free")
#: Formulations of the DMP core.
FORMULATION_NAMES = tuple(FORMULATIONS)
#: Parameters that apply to a whole motion: refused while one runs (accepted once reached).
MOTION_PARAMETERS = (*DMP_PARAMETERS, "dmp_file", "orientation", "exchange_offset",
                     GOAL_MODEL_KEY, TIMING_KEY)  # fmt: skip
#: A cycle whose period exceeds this many nominal periods is counted late (it took the place of
#: a missed tick); the motion's time is the clock's time either way.
LATE_PERIODS = 1.5
#: IK iterations per tick: one at a regular rate. One iteration leaves a residual that grows
#: with the step (so with the tick's period): steady at a regular rate, but at irregular ticks
#: its changes would reach the envelope's velocity estimate as noise (accelerations near the
#: limits); two leave it negligible (its square). So for IRREGULAR_HOLD_S after a tick whose
#: period is off the nominal one by more than IRREGULAR_FRACTION the IK iterates twice (not
#: switching back and forth, which would itself step the residual).
IK_ITERATIONS = 1
IRREGULAR_IK_ITERATIONS = 2
IRREGULAR_FRACTION = 0.05
IRREGULAR_HOLD_S = 0.5
#: A period longer than this many nominal ones is a gap (the loop stalled): the IK catches up
#: along the DMP's path in steps of the nominal period, as a loop that had kept running would
#: have (its null-space posture task is a rate, integrated in time), in MAX_GAP_STEPS steps at
#: most (0.2 s at 500 Hz; a longer gap is caught up in longer steps).
GAP_PERIODS = 5.0
MAX_GAP_STEPS = 100
#: The preview (``preview_s``) is recomputed at most this often (s): about a camera frame (a
#: Kinect-like one at 30 Hz), as often as its goal changes. In between, its points still ahead
#: of the tick go out again: 30 ms old, they differ from fresh ones by the DMP's response to
#: the hand's motion since (the goal being held either way). A refresh (about 100 DMP grid
#: steps and one IK iteration per point) costs about three ticks' work: a fifth more per tick
#: at 500 Hz (``python tools/bench_stalls.py`` prints it).
PREVIEW_REFRESH_S = 0.03
#: Most points a preview has (``preview_s / preview_step_s``).
MAX_PREVIEW_POINTS = 50
#: A preview segment whose change of velocity would exceed the acceleration limit is given
#: more time, up to this many times what the speeds alone need (in PREVIEW_STRETCHES equal
#: ratios); past that the preview ends there.
PREVIEW_MAX_STRETCH = 4.0
PREVIEW_STRETCHES = 8
#: A preview segment lasts at least this fraction of a preview step (after a stretched one the
#: DMP's next point may be due at once).
PREVIEW_MIN_SEGMENT = 0.25
#: A segment at a speed limit gets this factor more time: its times go out rounded to the
#: nanosecond (``time_from_start``), which must not put it over the limit.
PREVIEW_TIME_SLACK = 1.0 + 1e-6
#: IK iterations per preview point: its points are a preview step apart (50 ms, centimetres of
#: the tool). One from the last point leaves millimetres (the residual grows with the step's
#: square); from the last point moved on by the path's slope (the seed of _compute_preview)
#: it leaves the curvature's, under 0.1 mm, as two iterations do at twice the cost.
PREVIEW_IK_ITERATIONS = 1
#: Reached: the setpoint within this distance of the goal (m). A hand closing on an object
#: takes it from within about a finger's width; 1 cm is also ten times the IK's tolerance.
REACHED_DISTANCE_M = 0.01
#: ... moving at under this speed (m/s): the distance above in 0.2 s, a human's reaction time,
#: so the partner sees an arm that has arrived, not one passing by.
REACHED_SPEED_MPS = 0.05


class State(Enum):
    """What the controller does (:attr:`HandoverController.state`)."""

    IDLE = "idle"
    RUNNING = "running"
    REACHED = "reached"
    HOLDING = "holding"


class HoldPhase(Enum):
    """Where a hold is (:attr:`HandoverController.hold_phase`)."""

    BRAKING = "braking"  #: decelerating within the limits, setpoints published
    AT_REST = "at_rest"  #: at rest, the held posture published
    PAUSED = "paused"  #: at rest, joint states stale: nothing published


@dataclass(frozen=True)
class Event:
    """Something for the node to log: ``level`` (``info``/``warning``), ``text``, and ``key``
    (a stable name of the kind of message, to throttle it by; None: log every one)."""

    level: str
    text: str
    key: str | None = None


_NO_PREVIEW_STAMPS = np.zeros(0)
_NO_PREVIEW_STAMPS.flags.writeable = False
_NO_PREVIEW_POSITIONS = np.zeros((0, 7))
_NO_PREVIEW_POSITIONS.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Setpoint:
    """What the driver gets each tick: the state the arm should be in at ``stamp``.

    Attributes
    ----------
    stamp : float
        The time the setpoint is meant for, s on the node clock (the tick's time).
    time_from_start : float
        Time since the motion started, s.
    positions, velocities, accelerations : ndarray, shape (7,)
        Joint state of the envelope's trajectory at ``stamp`` (rad, rad/s, rad/s^2): a driver
        may follow it by extrapolation until the next setpoint.
    position : ndarray, shape (3,)
        The DMP's Cartesian setpoint, ``lwr_base``, m (the last one while holding).
    velocity : ndarray, shape (3,)
        Its velocity, m/s (zero while holding).
    orientation : tuple of 4 floats
        The handover orientation of the tool (x, y, z, w) chosen at the start.
    preview_stamps : ndarray, shape (K,)
        Times after ``stamp`` (s, node clock, increasing) of the preview: the joint positions
        this controller would send then if no new hand came (``preview_s``; K = 0 without).
        Every ``preview_step_s`` of the motion's time, ``preview_s / preview_step_s`` of them
        when computed (the first half a step to a step and a half ahead; recomputed every
        :data:`PREVIEW_REFRESH_S`, in between the points still ahead).
    preview_positions : ndarray, shape (K, 7)
        The preview's joint positions, rad: within the envelope's joint range, speed,
        acceleration, tool speed and workspace (checked point by point from the setpoint,
        cut at the first that is not).
    """

    stamp: float
    time_from_start: float
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    orientation: tuple[float, float, float, float]
    preview_stamps: np.ndarray = field(default_factory=lambda: _NO_PREVIEW_STAMPS)
    preview_positions: np.ndarray = field(default_factory=lambda: _NO_PREVIEW_POSITIONS)


@dataclass(frozen=True)
class ControllerConfig:
    """The controller's settings (the node's parameters of the same names).

    ``exchange_offset``: None takes the DMP file's (``metadata["exchange_offset"]``, zero when
    absent); 3 values (m, ``lwr_base``) override it.

    ``goal_model`` (``observed``: the paper, the hand as observed; ``predicted``: the predicted
    end of the partner's reach) and ``timing`` (``fixed``: the paper, the demonstration's tau;
    ``coupled``: tau adapted to the partner's predicted arrival and, with ``auto_start``, the
    start too), :mod:`dmp_handover.control.goal_model`: None (or empty) takes the DMP file's
    (``metadata["goal_model"]``, ``metadata["timing"]``), the paper's when absent.

    ``preview_s`` (s, 0: none) and ``preview_step_s``: each setpoint of a motion also carries
    the joint positions the controller would send over the next ``preview_s`` if no new hand
    came, every ``preview_step_s`` (:attr:`Setpoint.preview_stamps`), so that a driver whose
    next setpoint is late follows the motion instead of stopping.
    """

    rate_hz: float = 500.0
    goal_timeout_s: float = 0.5
    joint_state_timeout_s: float = 0.2
    goal_velocity_cutoff_hz: float = 5.0
    auto_start: bool = True
    onset_speed_mps: float = 0.15
    onset_duration_s: float = 0.1
    orientation: str = "free"
    exchange_offset: tuple[float, float, float] | None = None
    goal_model: str | None = None
    timing: str | None = None
    preview_s: float = 0.0
    preview_step_s: float = 0.05

    def __post_init__(self) -> None:
        for name in (GOAL_MODEL_KEY, TIMING_KEY):
            if getattr(self, name) == "":  # the node parameter's empty: the DMP file's
                object.__setattr__(self, name, None)
            if getattr(self, name) is not None:
                check_option(name, getattr(self, name))
        if self.orientation not in ORIENTATIONS:
            raise ValueError(
                f"orientation: expected one of {', '.join(ORIENTATIONS)}, got {self.orientation!r}"
            )
        for name in ("rate_hz", "goal_timeout_s", "joint_state_timeout_s",
                     "goal_velocity_cutoff_hz"):  # fmt: skip
            value = float(getattr(self, name))
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"{name}: expected a positive number, got {value!r}")
        preview, step = float(self.preview_s), float(self.preview_step_s)
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"preview_step_s: expected a positive number, got {step!r}")
        if not (0.0 <= preview <= MAX_PREVIEW_POINTS * step):
            raise ValueError(
                f"preview_s: expected 0 (none) to {MAX_PREVIEW_POINTS} times preview_step_s "
                f"({MAX_PREVIEW_POINTS * step:g} s), got {preview!r}"
            )
        if self.exchange_offset is not None:
            offset = check_offset(self.exchange_offset)
            object.__setattr__(self, "exchange_offset", tuple(float(v) for v in offset))

    @property
    def period_s(self) -> float:
        """Nominal control period, s."""
        return 1.0 / float(self.rate_hz)


#: Settings :meth:`HandoverController.reconfigure` takes (others are fixed at construction).
RUNTIME_SETTINGS = (
    "goal_timeout_s", "joint_state_timeout_s", "auto_start", "onset_speed_mps",
    "onset_duration_s", "orientation", "exchange_offset", GOAL_MODEL_KEY, TIMING_KEY,
)  # fmt: skip


class HandoverController:
    """Moves the tool to the partner's hand: inputs in, setpoints out (see the module doc).

    Parameters
    ----------
    dmp : DMP
        The learned 3-D DMP in ``lwr_base``.
    kinematics : LwrKinematics
        Robot model (FK, IK, limits).
    config : ControllerConfig, optional
    limits : SafetyLimits, optional
        The envelope's limits; default from the robot model.
    dmp_file : Path, optional
        Where ``dmp`` came from (relearning after a change of gains keeps it).
    gains : mapping, optional
        The gain parameters in force (default: the DMP's own, :func:`gains_of`); a
        ``dmp_file`` change relearns the new file with them.
    """

    def __init__(
        self,
        dmp: DMP,
        kinematics: Any,
        config: ControllerConfig | None = None,
        limits: SafetyLimits | None = None,
        dmp_file: Path | None = None,
        gains: Mapping[str, object] | None = None,
    ) -> None:
        self.config = config if config is not None else ControllerConfig()
        self._kinematics = kinematics
        self._period_s = self.config.period_s
        self._grid_s = grid_period(self._period_s)
        self._check_dmp(dmp)
        self._dmp = dmp
        self._dmp_file = dmp_file
        self._gains = {**gains_of(dmp), **dict(gains or {})}
        dmp.step_table(self._grid_s)  # a tick then only applies precomputed maps
        self._envelope = SafetyEnvelope(
            kinematics, limits or SafetyLimits.from_kinematics(kinematics), self._period_s
        )
        self._workspace = self._envelope.goal_workspace
        self._velocity_limit = np.asarray(kinematics.velocity_limit, dtype=float)
        self._joint_names = list(kinematics.joint_names)
        self._estimator = GoalVelocityEstimator(3, cutoff_hz=self.config.goal_velocity_cutoff_hz)
        self._goals = GoalHistory()
        self._arrivals = ArrivalHistory()
        self._goal_model, self._timing, self._arrival_u = self._new_goal_model()
        self._onset = self._new_onset_detector()
        self.rate = RateMonitor()
        self._events: list[Event] = []
        self.dropped: dict[str, int] = {}
        self.limits_hit = 0  # ticks of a motion the envelope limited or braked
        self.starts = 0
        self.holds = 0
        self.time_jumps = 0

        self._state = State.IDLE
        self._state_reason = "not started"
        self._hold_phase: HoldPhase | None = None
        self._motion: ClockedMotion | None = None
        self._hand: np.ndarray | None = None  # the latest valid hand, as observed
        self._goal: np.ndarray | None = None  # the latest goal (hand + offset, clamped)
        self._goal_velocity = np.zeros(3)
        self._goal_received_s: float | None = None
        self._q_measured: np.ndarray | None = None
        self._joints_received_s: float | None = None
        self._joint_index: list[int] | None = None
        self._joint_names_seen: list[str] | None = None
        self._q_command: np.ndarray | None = None
        self._q_ik: np.ndarray | None = None
        self._last_tick_s: float | None = None
        self._irregular_until = -math.inf  # the IK iterates twice until then
        self._last_stamp_s = 0.0  # stamp of the last setpoint (or of the envelope's reset)
        self._scheduled_start_s: float | None = None  # start a motion at this time (once)
        self._schedule_refusal = ""  # why the scheduled start was last refused
        self._config_offset = self._configured_offset()
        self._motion_offset = self._config_offset  # the offset of the motion under way
        self._goals_offset = self._config_offset  # the offset of the goals in the history
        self._rotation = np.eye(3)
        self._quaternion = (0.0, 0.0, 0.0, 1.0)
        self._orientation_task: dict[str, np.ndarray] = {}
        self._motion_x0 = np.zeros(3)
        self._setpoint_x = np.zeros(3)
        self._setpoint_v = np.zeros(3)
        self._time_from_start = 0.0
        # the preview (config.preview_s): on a grid of preview_step_s since the motion's start,
        # a whole number of the DMP's grid steps
        self._preview_step_s = self._grid_s * max(
            1, round(float(self.config.preview_step_s) / self._grid_s))
        self._preview_count = round(float(self.config.preview_s) / self._preview_step_s)
        self._preview_stamps = _NO_PREVIEW_STAMPS
        self._preview_positions = _NO_PREVIEW_POSITIONS
        self._preview_refreshed_s = -math.inf
        limits = self._envelope.limits
        self._preview_lower = (limits.lower + limits.joint_margin).tolist()
        self._preview_upper = (limits.upper - limits.joint_margin).tolist()
        self._preview_tool_speed = limits.max_tool_speed * (1.0 - limits.tool_speed_margin)
        self.preview_cuts = 0  # previews cut short by a limit

    # ------------------------------------------------------------------ properties
    @property
    def scheduled_start(self) -> float | None:
        """When a motion is to start by itself (s, the controller's clock; None: not armed)."""
        return self._scheduled_start_s

    def schedule_start(self, at_s: float | None) -> None:
        """Start a motion at ``at_s`` (the controller's clock), once; None disarms.

        The first :meth:`tick` at or after ``at_s`` while ``idle`` calls :meth:`start` for
        ``at_s``: a start at a known time (a recording's receiver onset, an experiment's cue)
        without a service call's latency, the motion's time counted from ``at_s`` however late
        that tick comes (up to a gap's catch-up, :data:`MAX_GAP_STEPS` periods; a later one
        starts at the tick). A start refused there (an input not fresh yet) is tried again at
        every tick until it succeeds or is disarmed, with one warning per reason, and then
        starts at that tick. It fires once: :meth:`reset` does not re-arm it.
        """
        if at_s is not None:
            at_s = float(at_s)
            if not math.isfinite(at_s):
                raise ValueError(f"start time: expected a finite time (s), got {at_s!r}")
        self._scheduled_start_s = at_s
        self._schedule_refusal = ""

    @property
    def state(self) -> State:
        """What the controller does now."""
        return self._state

    @property
    def state_reason(self) -> str:
        """Why it is in :attr:`state` (the last transition's reason)."""
        return self._state_reason

    @property
    def hold_phase(self) -> HoldPhase | None:
        """Where a hold is (None unless :attr:`state` is ``holding``)."""
        return self._hold_phase if self._state is State.HOLDING else None

    @property
    def dmp(self) -> DMP:
        """The DMP the next (or current) motion runs."""
        return self._dmp

    @property
    def dmp_file(self) -> Path | None:
        """The file :attr:`dmp` came from."""
        return self._dmp_file

    @property
    def gains(self) -> dict[str, object]:
        """The gain parameters in force (``D = 0``: critical damping)."""
        return dict(self._gains)

    @property
    def kinematics(self) -> Any:
        """The robot model."""
        return self._kinematics

    @property
    def envelope(self) -> SafetyEnvelope:
        """The safety envelope every setpoint passes."""
        return self._envelope

    @property
    def period_s(self) -> float:
        """Nominal control period, s."""
        return self._period_s

    @property
    def grid_s(self) -> float:
        """The DMP's integration grid, s."""
        return self._grid_s

    @property
    def goal(self) -> np.ndarray | None:
        """The latest goal: hand plus exchange offset, clamped into the workspace (m)."""
        return None if self._goal is None else self._goal.copy()

    @property
    def goal_velocity(self) -> np.ndarray:
        """The latest estimate of the goal's velocity fed to eq 11, m/s."""
        return self._goal_velocity.copy()

    @property
    def goal_model(self) -> str:
        """The goal model in force (``observed``, ``predicted``): the setting, else the DMP
        file's, else the paper's."""
        return self._goal_model.config.kind

    @property
    def timing(self) -> str:
        """The timing in force (``fixed``, ``coupled``): the setting, else the DMP file's, else
        the paper's."""
        return self._timing

    @property
    def goal_estimate(self):
        """The goal model's latest :class:`~dmp_handover.control.goal_model.GoalEstimate`
        (point, uncertainty, predicted arrival), None before the first hand."""
        return self._estimate

    @property
    def exchange_offset(self) -> np.ndarray:
        """The offset added to the hand for the next motion's goal, m (``lwr_base``)."""
        return self._config_offset.copy()

    @property
    def motion(self) -> ClockedMotion | None:
        """The DMP motion under way (or the last one), None before the first start."""
        return self._motion

    @property
    def goal_received_s(self) -> float | None:
        """When the last goal was taken (its arrival, controller seconds; None: none yet)."""
        return self._goal_received_s

    @property
    def joints_received_s(self) -> float | None:
        """When the last joint state taken was measured (controller seconds; None: none)."""
        return self._joints_received_s

    @property
    def motion_start(self) -> np.ndarray:
        """Start point of the current (or last) motion, m."""
        return self._motion_x0.copy()

    @property
    def counters(self) -> dict[str, object]:
        """Plain counts: cycles, late cycles, dropped inputs by reason, limits hit, starts,
        holds, time jumps."""
        return {
            "cycles": self.rate.cycles,
            "late_cycles": self.rate.late_cycles,
            "dropped": dict(self.dropped),
            "limits_hit": self.limits_hit,
            "starts": self.starts,
            "holds": self.holds,
            "time_jumps": self.time_jumps,
        }

    def drain_events(self) -> list[Event]:
        """The events since the last call (oldest first), and forget them."""
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ helpers
    def _emit(self, level: str, text: str, key: str | None = None) -> None:
        self._events.append(Event(level, text, key))

    def _drop(self, reason: str, text: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        self._emit("warning", text, reason)

    def _new_onset_detector(self) -> OnsetDetector:
        # "Toward the robot": against lwr_base's x axis, which points at the partner.
        return OnsetDetector(
            speed_threshold_mps=float(self.config.onset_speed_mps),
            duration_s=float(self.config.onset_duration_s),
            direction=(-1.0, 0.0, 0.0),
        )

    def _new_goal_model(self) -> tuple[GoalModel, str, float]:
        """The goal model, the timing and the DMP's arrival (normalised time) of the options
        in force (settings, else the DMP file's metadata, else the paper's)."""
        metadata = self._dmp.metadata or {}
        kind = self.config.goal_model or metadata.get(GOAL_MODEL_KEY) or "observed"
        timing = self.config.timing or metadata.get(TIMING_KEY) or "fixed"
        check_option(GOAL_MODEL_KEY, kind)
        check_option(TIMING_KEY, timing)
        coupled = timing == "coupled"
        model = GoalModel(3, GoalModelConfig(kind=kind, predict_arrival=coupled,
                                             exchange_lag_s=exchange_lag_of(metadata)))
        arrival_u = demonstration_arrival(self._dmp.demo_t, self._dmp.demo_y) if coupled else 1.0
        self._arrivals.clear()
        self._estimate = None
        return model, timing, arrival_u

    def _should_start_coupled(self, sampled: float) -> bool:
        """``auto_start`` with ``timing: coupled``: the partner's predicted arrival (plus the
        exchange lag) is no farther than the DMP's own time to arrive (tau0 u_a)."""
        arrival = math.nan if self._estimate is None else self._estimate.arrival_time
        return math.isfinite(arrival) and sampled >= arrival - self._dmp.tau * self._arrival_u

    def _configured_offset(self) -> np.ndarray:
        if self.config.exchange_offset is not None:
            return np.array(self.config.exchange_offset, dtype=float)
        return exchange_offset_of(self._dmp)

    @staticmethod
    def _check_dmp(dmp: DMP) -> None:
        if dmp.n_dims != 3:
            raise ValueError(f"dmp: expected a 3-D (x, y, z) DMP, got {dmp.n_dims}-D")
        exchange_offset_of(dmp)
        metadata = dmp.metadata or {}
        for key in (GOAL_MODEL_KEY, TIMING_KEY):
            if metadata.get(key) is not None:
                check_option(key, metadata[key])
        exchange_lag_of(metadata)

    @staticmethod
    def _fresh(received_s: float | None, timeout_s: float, now: float) -> bool:
        return received_s is not None and 0.0 <= now - received_s <= timeout_s

    def _set_state(self, state: State, reason: str) -> None:
        self._state, self._state_reason = state, reason

    def _active_offset(self) -> np.ndarray:
        """The offset goals get now: the motion's own, or (idle) the one configured."""
        return self._config_offset if self._state is State.IDLE else self._motion_offset

    # ------------------------------------------------------------------ inputs
    def observe_hand(self, position: Sequence[float], stamp: float | None, now: float) -> None:
        """The partner's hand at ``position`` (3,) m in ``lwr_base``, captured at ``stamp`` (s;
        None or 0: unknown, taken as ``now``), received at ``now``.

        The goal is ``workspace_clamp(hand + exchange_offset)``. A non-finite position is
        dropped. With ``auto_start``, an onset of the hand toward the robot starts a motion.
        """
        hand = np.array(position, dtype=float).reshape(-1)
        if hand.shape != (3,) or not np.all(np.isfinite(hand)):
            self._drop("hand_not_finite", "human/hand with a non-finite position: dropped")
            return
        offset = self._active_offset()
        if offset is not self._goals_offset:
            self._goals.clear()
            self._goals_offset = offset
        # The velocity estimate, the onset and the goal model use the capture time: arrival
        # times carry the transport's jitter. All restart on a time going back.
        sampled = float(stamp) if stamp else float(now)
        point = hand
        if self._goal_model.predictor is not None:  # refit on a new sample, not every cycle
            self._estimate = self._goal_model.update(sampled, hand)
            point = self._estimate.point
            self._arrivals.append(float(now), self._estimate.arrival_time)
        goal, clamped = self._workspace.clamp(point + offset)
        if clamped:
            self._emit(
                "warning",
                f"hand {np.round(hand, 3).tolist()} outside the workspace: goal clamped to "
                f"{np.round(goal, 3).tolist()}",
                "goal_clamped",
            )
        self._hand = hand
        self._goal = goal
        self._goal_received_s = float(now)
        self._goal_velocity = self._estimator.update(sampled, goal)
        self._goals.append(float(now), goal, self._goal_velocity)
        if self._state is State.IDLE and self.config.auto_start:
            onset = self._onset.update(sampled, hand)
            coupled = self._timing == "coupled" and self._should_start_coupled(sampled)
            if onset or coupled:
                ok, message = self.start(now, "onset of the partner's hand" if onset else
                                         "the partner's predicted arrival is near")
                if not ok:
                    self._emit("warning", f"auto-start refused: {message}", "auto_start_refused")
                    self._onset = self._new_onset_detector()

    def observe_joints(
        self, names: Sequence[str], positions: Sequence[float], stamp: float | None, now: float
    ) -> None:
        """Measured joints: ``names`` and ``positions`` (rad) as a driver sends them, measured
        at ``stamp`` (s; None or 0: at arrival), received at ``now``."""
        names = list(names)
        if names != self._joint_names_seen:
            try:
                index = [names.index(n) for n in self._joint_names]
            except ValueError:
                self._drop("joints_missing",
                           f"joint_states lacks some of {self._joint_names}: dropped")  # fmt: skip
                return
            self._joint_names_seen, self._joint_index = names, index
        if len(positions) != len(names):
            self._drop("joints_mismatched",
                       "joint_states with positions not matching names: dropped")  # fmt: skip
            return
        q = np.asarray(positions, dtype=float)[self._joint_index]
        if not np.all(np.isfinite(q)):
            self._drop("joints_not_finite", "joint_states with non-finite positions: dropped")
            return
        # A state counts from when it was measured (never later than its arrival): one
        # delivered late is not taken for the posture now, nor one older than the one taken.
        measured = float(stamp) if stamp else float(now)
        if measured - now > self.config.joint_state_timeout_s:  # a time not yet come
            self._drop("joints_future", "joint_states stamped in the future: dropped")
            return
        measured = min(measured, float(now))
        if self._joints_received_s is not None and measured < self._joints_received_s:
            self._drop("joints_old", "joint_states older than the state already taken: dropped")
            return
        self._q_measured = q
        self._joints_received_s = measured

    # ------------------------------------------------------------------ commands
    def start(self, now: float, reason: str = "start",
              motion_start: float | None = None) -> tuple[bool, str]:  # fmt: skip
        """Start a motion from where the arm is toward the latest goal.

        x0 is the forward kinematics of the measured joints (where the tool really is), or of
        the setpoint held when a motion resumes from ``holding`` with the setpoints published
        all along (the stream then goes on without a step). The inputs must be fresh at
        ``now``; the motion's time runs from ``motion_start`` (s, at most ``now``; default
        ``now``): a start meant for an earlier time (:meth:`schedule_start`) whose first tick
        came late. Returns ``(started, message)``.
        """
        if self._state in (State.RUNNING, State.REACHED):
            return False, "a motion is already running (reset first)"
        if not self._fresh(self._joints_received_s, self.config.joint_state_timeout_s, now):
            return False, "no fresh joint_states: the robot's posture is unknown"
        if not self._fresh(self._goal_received_s, self.config.goal_timeout_s, now):
            return False, "no fresh human/hand: no goal"
        resume = self._state is State.HOLDING and self._hold_phase is not HoldPhase.PAUSED
        q = self._q_command.copy() if resume else self._q_measured.copy()
        x0 = self._kinematics.forward(q)[:3, 3]
        # the goals of this motion carry the offset in force now
        self._motion_offset = self._config_offset
        if self._motion_offset is not self._goals_offset:
            self._goals.clear()
            self._goals_offset = self._motion_offset
            self._goal = self._workspace.clamp(self._hand + self._motion_offset)[0]
            self._goals.append(self._goal_received_s, self._goal, self._goal_velocity)
        coupling = None
        if self._timing == "coupled":
            coupling = Coupling(TimingCoupler(float(self._dmp.tau), self._arrival_u),
                                self._arrivals)  # fmt: skip
        origin = float(now) if motion_start is None else min(float(motion_start), float(now))
        self._motion = ClockedMotion(self._dmp, x0, origin, self._grid_s, self._goals,
                                     coupling=coupling)  # fmt: skip
        if not resume:
            self._envelope.reset(q)
            self._last_stamp_s = origin
        self._q_command = q
        self._q_ik = q.copy()
        # Palm toward the partner: the horizontal direction from the tool to the goal
        # (lwr_base's x axis, which points at the partner, if the goal is above or below).
        toward = (self._goal - x0) * np.array([1.0, 1.0, 0.0])
        if np.linalg.norm(toward) < 1e-3:
            toward = np.array([1.0, 0.0, 0.0])
        self._rotation = self._kinematics.handover_rotation(toward)
        self._quaternion = tuple(float(v) for v in quaternion_from_matrix(self._rotation))
        self._orientation_task = {
            "palm": {"palm_normal": self._rotation[:, 2]},
            "full": {"rotation": self._rotation},
            "free": {},
        }[self.config.orientation]
        self._motion_x0 = x0
        self._setpoint_x = x0
        self._setpoint_v = np.zeros(3)
        self._time_from_start = 0.0
        self._hold_phase = None
        self.rate.reset()
        self.starts += 1
        self._set_state(State.RUNNING, reason)
        message = (
            f"motion started ({reason}) from {np.round(x0, 3).tolist()} toward "
            f"{np.round(self._goal, 3).tolist()}"
        )
        self._emit("info", message)
        return True, message

    def rate_summary(self) -> str | None:
        """One line on the rate the loop held since the motion started and where its CPU time
        went, per cycle (None: no cycles)."""
        stats = self.rate.statistics()
        if stats["cycles"] <= 1:
            return None
        return (
            f"control loop: {stats['cycles']} cycles at {stats['rate_node_clock_hz']:.1f} Hz "
            f"(node clock), {stats['rate_wall_clock_hz']:.1f} per wall second, period p99 "
            f"{stats['period_p99_s'] * 1e3:.2f} ms, max {stats['period_max_s'] * 1e3:.2f} ms, "
            f"{stats['late_cycles']} late; {self.rate.cpu.per_cycle_summary(stats['cycles'])}"
        )

    def reset(self, reason: str = "reset") -> None:
        """Drop any motion and return to ``idle`` (auto-start re-armed)."""
        if self._state is not State.IDLE:
            self._emit("info", f"{self._state.value} -> idle ({reason})")
            summary = self.rate_summary()
            if summary:
                self._emit("info", summary)
        self._set_state(State.IDLE, reason)
        self._hold_phase = None
        self._motion = None
        self._onset = self._new_onset_detector()

    def _hold(self, reason: str) -> None:
        self._emit("warning", f"holding: {reason}")
        self.holds += 1
        self._hold_phase = HoldPhase.BRAKING
        self._set_state(State.HOLDING, reason)

    # ------------------------------------------------------------------ the cycle
    def tick(self, now: float) -> Setpoint | None:
        """One control cycle at ``now``: the setpoint meant for ``now``, or None (nothing to
        send: idle, paused, or no time passed since the last setpoint)."""
        cpu = self.rate.cpu  # where the cycle's CPU time goes (the rate summary)
        cpu.start()
        now = float(now)
        if now == self._last_tick_s:  # the same clock reading again (a timer run twice): no
            return None  # time passed, not a cycle
        last, self._last_tick_s = self._last_tick_s, now
        if last is not None and now < last:
            self.time_jumps += 1
            self._estimator.reset()
            self._goal_model.reset()
            self._goals.clear()
            self._arrivals.clear()
            self._goal_received_s = None
            self._joints_received_s = None
            self.reset("time jumped back")
            return None
        if self._state is State.IDLE and self._scheduled_start_s is not None \
                and now >= self._scheduled_start_s:
            self._start_as_scheduled(now)
        if self._state is State.IDLE:
            return None
        late = last is not None and now - last > LATE_PERIODS * self._period_s
        self.rate.record(now, late)
        config = self.config
        joints_fresh = self._fresh(self._joints_received_s, config.joint_state_timeout_s, now)
        moving = self._state in (State.RUNNING, State.REACHED)
        if moving:
            if not joints_fresh:
                self._hold("joint_states stale: braking to rest, then no setpoint until they "
                           "return")  # fmt: skip
                moving = False
            elif not self._fresh(self._goal_received_s, config.goal_timeout_s, now):
                self._hold(f"human/hand silent for more than {config.goal_timeout_s} s")
                moving = False
        elif joints_fresh and self._envelope.status == EnvelopeStatus.HOLDING:
            moving = self._resume_when_ready(now)
        dt = now - self._last_stamp_s
        if dt <= 0.0:
            return None
        if self._envelope.status == EnvelopeStatus.HOLDING:
            dt = min(dt, self._period_s)  # from rest: no motion to account for in a gap
        envelope = self._envelope
        if moving:
            x, v, elapsed, q_target, target_velocity = self._step_motion(dt, now)
            cpu.lap("DMP and IK")
            q = envelope.filter(q_target, dt, target_velocity)
            cpu.lap("envelope")
            if envelope.status != EnvelopeStatus.TRACKING:
                self.limits_hit += 1
            self._setpoint_x, self._setpoint_v, self._time_from_start = x, v, elapsed
            if self._state is State.RUNNING:
                self._check_reached(elapsed)
            if self._preview_count and envelope.status == EnvelopeStatus.TRACKING:
                preview_stamps, preview_positions = self._preview(now, x, q)
            else:
                preview_stamps, preview_positions = self._no_preview()
            cpu.lap("preview")
        elif not joints_fresh and envelope.status == EnvelopeStatus.HOLDING:
            self._hold_phase = HoldPhase.PAUSED  # robot unknown: the driver holds the setpoint
            return None
        else:
            q = envelope.stop(dt)
            preview_stamps, preview_positions = self._no_preview()
            self._setpoint_v = np.zeros(3)
            if self._motion is not None:
                self._time_from_start = now - self._motion.start_s
            if envelope.status == EnvelopeStatus.HOLDING:
                self._hold_phase = HoldPhase.AT_REST
        self._q_command = q
        self._last_stamp_s = now
        setpoint = Setpoint(
            stamp=now,
            time_from_start=self._time_from_start,
            positions=q,
            velocities=envelope.state.dq,
            accelerations=envelope.acceleration,
            position=np.asarray(self._setpoint_x, dtype=float),
            velocity=np.asarray(self._setpoint_v, dtype=float),
            orientation=self._quaternion,
            preview_stamps=preview_stamps,
            preview_positions=preview_positions,
        )
        cpu.lap("rest of the tick")
        return setpoint

    def _no_preview(self) -> tuple[np.ndarray, np.ndarray]:
        self._preview_stamps = _NO_PREVIEW_STAMPS
        self._preview_positions = _NO_PREVIEW_POSITIONS
        self._preview_refreshed_s = -math.inf
        return self._preview_stamps, self._preview_positions

    def _preview(self, now: float, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The preview's points after ``now``: recomputed from the setpoint ``(x, q)`` every
        :data:`PREVIEW_REFRESH_S`, in between the last one's points still ahead."""
        if now - self._preview_refreshed_s >= PREVIEW_REFRESH_S:
            self._preview_stamps, self._preview_positions = self._compute_preview(now, x, q)
            self._preview_refreshed_s = now
        stamps = self._preview_stamps
        first = int(np.searchsorted(stamps, now, side="right"))
        if first == 0:
            return stamps, self._preview_positions
        return stamps[first:], self._preview_positions[first:]

    def _compute_preview(
        self, now: float, x: np.ndarray, q: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The DMP ahead of ``now`` with the latest goal held (:meth:`ClockedMotion.preview`),
        through the IK chained from the loop's own last solution, as the arm would follow it
        from the setpoint ``(x, q)`` and its velocity within the envelope's limits.

        Each point is the IK of the DMP's point (the loop's step bound at the nominal rate),
        reached no earlier than the DMP's time and no sooner than the joint speed, the tool
        speed and the joint acceleration (the change of velocity from one segment to the next)
        allow: where the envelope holds the arm behind the DMP at a limit, the preview follows
        the same path as fast as the limits let it. It ends before a point outside the joint
        range less the margin or the workspace, a segment through the keep-out zone, a change
        of velocity that no time of up to :data:`PREVIEW_MAX_STRETCH` times the segment's keeps
        within the acceleration limit, or ``preview_s`` (and half a step) ahead.
        """
        motion, step = self._motion, self._preview_step_s
        elapsed_now = now - motion.start_s
        # the first point at least half a step ahead: a shorter first segment would turn the
        # IK's residual into the velocity the checks judge
        first = math.floor(elapsed_now / step + 0.5) + 1
        elapsed = (first + np.arange(self._preview_count)) * step
        cartesian = motion.preview(elapsed)
        solve, task, forward = self._kinematics.solve, self._orientation_task, \
            self._kinematics.forward
        vmax = self._envelope.limits.velocity.tolist()
        amax = self._envelope.limits.acceleration.tolist()
        lower, upper = self._preview_lower, self._preview_upper
        workspace = self._envelope.goal_workspace
        tool_speed = self._preview_tool_speed
        limit = self._velocity_limit
        horizon = now + self.config.preview_s + 0.5 * step
        t_prev, x_prev = now, x.tolist()
        # the IK's seed: the loop's solution moved on by its slope (the setpoint's velocity over
        # the first segment, then the last segment's change): one iteration from there leaves
        # the residual of the path's curvature, not of the whole step
        q_last, slope = self._q_ik, self._envelope.state.dq
        q_before = q.tolist()
        v_prev = list(self._envelope.state.dq)
        dt_prev = 0.0  # the setpoint's velocity is instantaneous: half a segment to its mean
        t_dmp_prev = now
        stamps, positions = [], []
        for e, x_k in zip(elapsed.tolist(), cartesian, strict=True):
            t_dmp = motion.start_s + e
            span_dmp = t_dmp - t_dmp_prev
            seed = np.clip(q_last + np.asarray(slope) * span_dmp, self._kinematics.lower,
                           self._kinematics.upper)  # fmt: skip
            ik = solve(x_k, seed, max_joint_step=limit * span_dmp,
                       iterations=PREVIEW_IK_ITERATIONS, **task)  # fmt: skip
            slope = (ik.q - q_last) / span_dmp
            q_last, t_dmp_prev = ik.q, t_dmp
            q_k = ik.q.tolist()
            tool_k = forward(ik.q)[:3, 3].tolist()
            if not (
                all(lo <= value <= hi for value, lo, hi in zip(q_k, lower, upper, strict=True))
                and workspace.distance_outside(tool_k) == 0.0
                and workspace.segment_clear(x_prev, tool_k)
            ):
                self.preview_cuts += 1
                break
            steps = [b - a for a, b in zip(q_before, q_k, strict=True)]
            # no sooner than the DMP's time, the joint speeds and the tool speed allow
            dt = max(t_dmp - t_prev, PREVIEW_MIN_SEGMENT * step,
                     PREVIEW_TIME_SLACK * max(abs(d) / m for d, m in zip(steps, vmax,
                                                                         strict=True)),
                     PREVIEW_TIME_SLACK * math.dist(x_prev, tool_k) / tool_speed)  # fmt: skip
            for _ in range(PREVIEW_STRETCHES):
                span = 0.5 * (dt_prev + dt)
                if all(abs(d / dt - v) <= m * span * (1.0 + 1e-9)
                       for d, v, m in zip(steps, v_prev, amax, strict=True)):  # fmt: skip
                    break
                dt *= PREVIEW_MAX_STRETCH ** (1.0 / PREVIEW_STRETCHES)
            else:
                self.preview_cuts += 1
                break
            t_k = t_prev + dt
            if t_k > horizon:
                break
            stamps.append(t_k)
            positions.append(ik.q)
            v_prev = [d / dt for d in steps]
            t_prev, x_prev, q_before, dt_prev = t_k, tool_k, q_k, dt
        if not stamps:
            return _NO_PREVIEW_STAMPS, _NO_PREVIEW_POSITIONS
        return np.array(stamps), np.array(positions)

    def _start_as_scheduled(self, now: float) -> None:
        """The scheduled start, at the first tick at or after its time: the motion's clock
        starts at the scheduled time, so that a first tick that comes late (a loop that stalled
        or runs slow) does not delay the whole motion; its first cycle catches up along the
        DMP's path as after any gap. A tick later than a gap's catch-up covers
        (:data:`MAX_GAP_STEPS` periods), or a start refused before (the inputs were not fresh),
        starts the motion at the tick."""
        at = self._scheduled_start_s
        on_time = not self._schedule_refusal and now - at <= MAX_GAP_STEPS * self._period_s
        ok, message = self.start(now, f"scheduled at {at:.3f} s", at if on_time else None)
        if ok:
            self._scheduled_start_s, self._schedule_refusal = None, ""
        elif message != self._schedule_refusal:
            self._schedule_refusal = message
            self._emit("warning", f"scheduled start refused: {message} (tried again each cycle)")

    def _step_motion(
        self, dt: float, now: float
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray | None]:
        """The DMP at ``now`` (position, velocity, time since the start) and its joint target,
        ``dt`` after the last setpoint: the IK from its own last solution (a continuous joint
        path), and the target's velocity when the envelope cannot estimate it from its last
        two targets (after a gap)."""
        solve, task, limit = self._kinematics.solve, self._orientation_task, self._velocity_limit
        motion = self._motion
        gap = dt > GAP_PERIODS * self._period_s
        first = now - dt <= motion.start_s  # the first tick of a motion comes at any time
        if not (gap or first) and abs(dt - self._period_s) > IRREGULAR_FRACTION * self._period_s:
            self._irregular_until = now + IRREGULAR_HOLD_S
        iterations = IRREGULAR_IK_ITERATIONS if now < self._irregular_until else IK_ITERATIONS
        if not gap:
            x, v, elapsed = motion.sample(now)
            ik = solve(x, self._q_ik, max_joint_step=limit * dt, iterations=iterations, **task)
            self._q_ik = ik.q
            return x, v, elapsed, ik.q, None
        n = min(math.ceil(dt / self._period_s - 1e-9), MAX_GAP_STEPS)
        h = dt / n
        start = now - dt
        solutions = [self._q_ik]
        for i in range(1, n + 1):
            x, v, elapsed = motion.sample(now if i == n else start + i * h)
            ik = solve(x, solutions[-1], max_joint_step=limit * h, iterations=iterations,
                       **task)  # fmt: skip
            solutions.append(ik.q)
        self._q_ik = solutions[-1]
        # the slope at the end of the last steps: the quadratic through the last three
        q2, q1 = solutions[-1], solutions[-2]
        if n > 1:
            velocity = (3.0 * q2 - 4.0 * q1 + solutions[-3]) / (2.0 * h)
        else:
            velocity = (q2 - q1) / h
        return x, v, elapsed, q2, velocity

    def _check_reached(self, elapsed: float) -> None:
        if not self._motion.completed(elapsed) or self._goal is None:
            return
        distance = float(np.linalg.norm(self._setpoint_x - self._goal))
        speed = float(np.linalg.norm(self._setpoint_v))
        if distance <= REACHED_DISTANCE_M and speed <= REACHED_SPEED_MPS:
            reason = (
                f"reached the goal {elapsed:.2f} s after the start: {distance * 1e3:.1f} mm "
                f"from it at {speed:.3f} m/s"
            )
            self._set_state(State.REACHED, reason)
            self._emit("info", reason)

    def _resume_when_ready(self, now: float) -> bool:
        """Holding, at rest, fresh joint states: re-base after a pause, resume if the hand is
        back. Whether a motion runs now."""
        if self._hold_phase is HoldPhase.PAUSED:
            offset = np.abs(self._q_measured - self._q_command)
            if np.any(offset > self._velocity_limit * self._period_s):
                # the robot is elsewhere (a driver restarted there): restart from its posture
                self._q_command = self._q_measured.copy()
                self._envelope.reset(self._q_command)
                self._emit("info", "joint_states back: holding the measured posture")
            else:
                # within one period at full speed of the setpoint held (the driver held it, the
                # state is its tracking error or a little old): going on from the setpoint keeps
                # the stream continuous, where a re-base would step by that offset
                self._emit("info", "joint_states back: the robot holds the setpoint")
            self._hold_phase = HoldPhase.AT_REST
        if self._fresh(self._goal_received_s, self.config.goal_timeout_s, now):
            ok, _ = self.start(now, "resumed: human/hand and joint_states fresh again")
            return ok
        return False

    # ------------------------------------------------------------------ parameters
    def reconfigure(self, changes: Mapping[str, object]) -> tuple[bool, str]:
        """Change settings and gains, all or nothing: ``(accepted, reason)``.

        Keys: the gains (``formulation, K, D, alpha, mu, sigma, kv``), ``dmp_file`` (a path;
        empty: the bundled default), ``exchange_offset`` (3 values, or empty / None: the DMP
        file's) and :data:`RUNTIME_SETTINGS`. Those that apply to a whole motion
        (:data:`MOTION_PARAMETERS`) are refused while one is ``running`` and apply from the
        next motion otherwise; a new DMP is relearned at once, a bad value refused with the
        reason.
        """
        changes = dict(changes)
        unknown = sorted(set(changes) - set(MOTION_PARAMETERS) - set(RUNTIME_SETTINGS))
        if unknown:
            return False, f"{unknown[0]}: not a setting the controller can change"
        if "formulation" in changes and changes["formulation"] not in FORMULATION_NAMES:
            return False, (f"formulation: expected one of {', '.join(FORMULATION_NAMES)}, got "
                           f"{changes['formulation']!r}")  # fmt: skip
        if "exchange_offset" in changes:
            value = changes["exchange_offset"]
            if value is None or (hasattr(value, "__len__") and len(value) == 0):
                changes["exchange_offset"] = None
            else:
                try:
                    changes["exchange_offset"] = tuple(check_offset(value).tolist())
                except ValueError as exc:
                    return False, str(exc)
        gains = {**self._gains, **{k: v for k, v in changes.items() if k in DMP_PARAMETERS}}
        differs = {k for k, v in changes.items() if k in DMP_PARAMETERS and v != self._gains[k]}
        if "dmp_file" in changes:
            path = resolve_dmp_file(str(changes["dmp_file"]))
            if path != self._dmp_file:
                differs.add("dmp_file")
        settings = {k: v for k, v in changes.items() if k in RUNTIME_SETTINGS}
        differs |= {k for k, v in settings.items() if v != getattr(self.config, k)}
        if differs & set(MOTION_PARAMETERS) and self._state is State.RUNNING:
            return False, (
                "a motion is running: " + ", ".join(sorted(differs & set(MOTION_PARAMETERS)))
                + " can change between motions (after dmp/reset, once holding or once reached)"
            )
        try:
            config = replace(self.config, **settings)
        except (ValueError, TypeError) as exc:
            return False, str(exc)
        dmp, path = self._dmp, self._dmp_file
        if differs & {"dmp_file", *DMP_PARAMETERS}:
            try:
                if "dmp_file" in differs:
                    path = resolve_dmp_file(str(changes["dmp_file"]))
                    base = load_dmp_file(path)
                else:
                    base = self._dmp
                dmp = relearn(base, gains)
                self._check_dmp(dmp)
                dmp.step_table(self._grid_s)
            except (ValueError, OSError) as exc:
                return False, " ".join(str(exc).split())
        onset_changed = (config.onset_speed_mps, config.onset_duration_s) != (
            self.config.onset_speed_mps, self.config.onset_duration_s)  # fmt: skip
        self.config, self._dmp, self._dmp_file, self._gains = config, dmp, path, gains
        offset = self._configured_offset()
        if not np.array_equal(offset, self._config_offset):
            self._config_offset = offset
        if onset_changed:
            self._onset = self._new_onset_detector()
        if differs & {"dmp_file", GOAL_MODEL_KEY, TIMING_KEY}:
            self._goal_model, self._timing, self._arrival_u = self._new_goal_model()
        if differs & {"dmp_file", *DMP_PARAMETERS}:
            self._emit("info", f"DMP now {formulation_label(dmp)} from {path}")
        return True, ""
