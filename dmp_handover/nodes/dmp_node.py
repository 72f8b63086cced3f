"""dmp_node: moves the LWR to the partner's hand with a learned DMP (CONTRACTS.md section 3).

A thin adapter between topics and the library: the DMP and its online integrator
(:mod:`dmp_handover.dmp`, eq 1-11), the causal goal-velocity estimate that feeds eq 11, the LWR
inverse kinematics (:mod:`dmp_handover.kinematics`), the safety envelope every setpoint passes
through (:mod:`dmp_handover.safety`) and the onset detector that starts a motion when the
partner's hand starts moving toward the robot (:mod:`dmp_handover.perception`).

States
------
``IDLE``
    No motion; the node publishes no setpoint (the driver holds its posture). With
    ``auto_start`` the onset detector watches the hand.
``RUNNING``
    Every control period (``rate_hz``, on the node clock, so on ``/clock`` under
    ``use_sim_time``): the latest goal (clamped into the workspace) and its velocity estimate
    step the DMP, IK turns the Cartesian setpoint into joint positions, the safety envelope
    limits them, and the node publishes the joint setpoint and the Cartesian setpoint. A still
    hand gives a still arm: after the DMP has converged it keeps the goal.
``HOLDING``
    The goal went silent for ``goal_timeout_s`` or ``joint_states`` went stale: the envelope
    decelerates the arm within its limits and the node publishes the held posture. Once the
    arm is at rest and both inputs are fresh again the motion resumes by itself: a new motion
    toward the hand from the posture held (``dmp/start`` does the same at any time,
    ``dmp/reset`` goes back to ``IDLE``). While ``joint_states`` are stale nothing is published
    once the arm is at rest (the driver holds the last setpoint; a driver that restarted is not
    sent a posture it is not in); when they come back after such a pause the node first holds
    the measured posture if the robot is elsewhere (more than one period at full speed from the
    setpoint held: the driver may have restarted there), so the setpoints continue from where
    the robot is, and otherwise goes on from the setpoint held, so the stream has no step.

A joint state counts from its stamp (the driver's clock must agree with this node's: the same
machine, simulated time or synchronised clocks; an unstamped one counts from its arrival), so a
state delivered late is not taken for the robot's posture now.

Time running backwards (a looping bag) resets the node to ``IDLE``. The DMP gains (formulation,
K, D, alpha, mu, sigma, kv, dmp_file) can be set at run time when no motion runs: the DMP is
relearned from its stored demonstration at once (a bad value is refused with the reason); while
``RUNNING`` such a change is refused.
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from dataclasses import fields
from enum import Enum
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from dmp_handover.dmp import DMP, GoalVelocityEstimator
from dmp_handover.kinematics import LwrKinematics
from dmp_handover.nodes._runtime import (
    ParameterSpec,
    ThrottledLog,
    declare_parameters,
    run_node,
)
from dmp_handover.perception import OnsetDetector
from dmp_handover.resources import config_file
from dmp_handover.safety import CONFIG_DESCRIPTIONS, EnvelopeStatus, SafetyEnvelope, SafetyLimits
from dmp_handover.transforms import quaternion_from_matrix

NODE_NAME = "dmp_node"
DEFAULT_DMP_FILE = "dmp_default.yaml"
#: Formulations of the DMP core (CONTRACTS.md section 1).
FORMULATIONS = ("original", "bio", "decoupled")
#: Orientation tasks of the IK (``orientation`` parameter).
ORIENTATIONS = ("palm", "full", "free")
#: Parameters that change the DMP itself: relearned by ``DMP.with_parameters`` between motions.
DMP_PARAMETERS = ("formulation", "K", "D", "alpha", "mu", "sigma", "kv")
#: Parameters that apply to a whole motion: refused while one runs.
MOTION_PARAMETERS = (*DMP_PARAMETERS, "dmp_file", "orientation")
#: A control period longer than this many nominal periods is a late cycle: dt is clamped to it.
MAX_LATE_PERIODS = 5.0
#: A cycle whose measured period is within this fraction of the nominal one integrates the
#: nominal period (timer jitter is not motion time).
NOMINAL_PERIOD_TOLERANCE = 0.5
#: Shortest time (s) between two warnings of the same kind.
WARNING_PERIOD_S = 1.0
#: Points kept in the ``path`` marker (10 Hz for a minute).
PATH_MARKER_POINTS = 600
#: Samples of the ``plan`` marker (a rollout to the current goal over the DMP's duration).
PLAN_MARKER_SAMPLES = 60
#: The hand must move this far before the ``plan`` marker is recomputed (m).
PLAN_REFRESH_M = 0.005

PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "dmp_file", "",
        "learned DMP, YAML written by `dmp-handover learn` in lwr_base coordinates; "
        "empty: the bundled config/dmp_default.yaml",
    ),
    ParameterSpec(
        "formulation", "decoupled",
        "DMP transformation system: original (eq 1), bio (eq 5), decoupled (eq 7, eq 11 with kv); "
        "default: the one stored in dmp_file",
        choices=FORMULATIONS,
    ),
    ParameterSpec(
        "K", 150.0, "goal-attractor stiffness K of eq 1, 5, 7 (dimensionless, time scaled by "
        "tau); default: stored in dmp_file", 1.0, 1.0e4,
    ),
    ParameterSpec(
        "D", 0.0, "damping D of eq 1, 5, 7 (dimensionless); 0: critical damping 2*sqrt(K); "
        "default: stored in dmp_file", 0.0, 1.0e3,
    ),
    ParameterSpec(
        "alpha", 4.0, "decay alpha of the canonical system, eq 4 (dimensionless); "
        "default: stored in dmp_file", 0.1, 50.0,
    ),
    ParameterSpec(
        "mu", 0.7, "centre mu of the goal weighting w_g, eq 9, in normalised time t/tau; "
        "default: stored in dmp_file", 0.0, 2.0,
    ),
    ParameterSpec(
        "sigma", 0.05, "width sigma of the goal weighting w_g, eq 9, in normalised time t/tau; "
        "default: stored in dmp_file", 1.0e-3, 1.0,
    ),
    ParameterSpec(
        "kv", 0.0, "goal-velocity gain Kv of eq 11 (dimensionless; decoupled only, 0 gives eq 7); "
        "default: stored in dmp_file", 0.0, 1.0e3,
    ),
    ParameterSpec(
        "orientation", "free",
        "tool orientation task of the IK (secondary to the position): palm = the palm normal "
        "toward the partner, roll free; full = the palm toward the partner, fingers down; free = "
        "no orientation task (the default: at the paper's DMP speeds the wrist motion a palm "
        "task needs uses up the joint speed limits and the hand arrives 3 cm late); applies "
        "from the next motion",
        choices=ORIENTATIONS,
    ),
    ParameterSpec(
        "rate_hz", 500.0, "control loop rate (Hz), on the node clock", 10.0, 2000.0,
        read_only=True,
    ),
    ParameterSpec(
        "base_frame", "lwr_base",
        "frame of the goal (human/hand must carry it) and of the published setpoints",
        read_only=True,
    ),
    ParameterSpec(
        "goal_timeout_s", 0.5,
        "goal silent for longer than this (s): the arm decelerates and holds; it resumes by "
        "itself (a new motion from the held posture) once the goal is back", 0.01, 10.0,
    ),
    ParameterSpec(
        "joint_state_timeout_s", 0.2,
        "joint_states older than this (s): no motion is started or continued (the arm "
        "brakes and holds; it resumes by itself once they are fresh again)", 0.005, 10.0,
    ),
    ParameterSpec(
        "goal_velocity_cutoff_hz", 5.0,
        "cut-off of the causal goal-velocity estimate fed to eq 11 (Hz)", 0.1, 100.0,
        read_only=True,
    ),
    ParameterSpec(
        "auto_start", True,
        "start a motion when the partner's hand starts moving toward the robot (onset)",
    ),
    ParameterSpec(
        "onset_speed_mps", 0.15,
        "onset: hand speed toward the robot above which it counts as moving (m/s)", 0.01, 5.0,
    ),
    ParameterSpec(
        "onset_duration_s", 0.1,
        "onset: how long the hand must keep moving toward the robot (s)", 0.0, 5.0,
    ),
    ParameterSpec(
        "marker_rate_hz", 10.0, "rate of the RViz markers on dmp/markers (Hz)", 0.1, 100.0,
        read_only=True,
    ),
)  # fmt: skip


def _safety_parameters() -> tuple[ParameterSpec, ...]:
    """``safety.*``: the envelope's limits (config/safety.yaml), joint limits from the model."""
    defaults = {f.name: f.default for f in fields(SafetyLimits)}
    defaults["jerk"] = 0.0 if defaults["jerk"] is None else defaults["jerk"]
    defaults.update(velocity_scale=1.0, acceleration_scale=1.0)
    ranges = {
        "keep_out_radius": (0.0, 2.0), "max_tool_speed": (0.01, 5.0),
        "velocity_scale": (0.01, 1.0), "acceleration_scale": (0.01, 1.0), "jerk": (0.0, 1.0e4),
        "joint_margin": (0.0, 0.5), "workspace_margin": (0.0, 0.5),
        "tool_speed_margin": (0.0, 0.95),
    }  # fmt: skip
    specs = []
    for name in SAFETY_KEYS:
        default = defaults[name]
        default = [float(v) for v in default] if isinstance(default, tuple) else float(default)
        low, high = ranges.get(name, (None, None))
        specs.append(ParameterSpec(f"safety.{name}", default, CONFIG_DESCRIPTIONS[name], low,
                                   high, read_only=True))  # fmt: skip
    return tuple(specs)


#: The safety limits dmp_node exposes (joint limits come from the robot model).
SAFETY_KEYS = (
    "workspace_min", "workspace_max", "keep_out_center", "keep_out_radius", "max_tool_speed",
    "velocity_scale", "acceleration_scale", "jerk", "joint_margin", "workspace_margin",
    "tool_speed_margin",
)  # fmt: skip
SAFETY_PARAMETERS = _safety_parameters()

SUBSCRIBES = {
    "human/hand": "geometry_msgs/msg/PoseStamped",
    "joint_states": "sensor_msgs/msg/JointState",
}
PUBLISHES = {
    "lwr/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "dmp/cartesian_setpoint": "geometry_msgs/msg/PoseStamped",
    "dmp/markers": "visualization_msgs/msg/MarkerArray",
}
SERVICES = {"dmp/start": "std_srvs/srv/Trigger", "dmp/reset": "std_srvs/srv/Trigger"}


class State(Enum):
    """What the control loop does this period."""

    IDLE = "idle"
    RUNNING = "running"
    HOLDING = "holding"


def formulation_label(dmp: DMP) -> str:
    """The CONTRACTS.md section 5 name of what ``dmp`` runs (``decoupled_kv`` if kv > 0)."""
    if dmp.formulation == "decoupled" and float(dmp.kv) > 0.0:
        return "decoupled_kv"
    return str(dmp.formulation)


def _uniform(value: object, name: str) -> float:
    """A per-dimension DMP value as one scalar parameter (its dimensions must agree)."""
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if not np.allclose(array, array[0]):
        raise ValueError(
            f"dmp_file: {name} differs between dimensions ({array.tolist()}); dmp_node "
            "exposes one value for all dimensions"
        )
    return float(array[0])


def _gains_of(dmp: DMP) -> dict[str, object]:
    """The node-parameter view of a DMP's gains (D = 0 stands for critical damping)."""
    K = float(dmp.K)
    D = float(dmp.D)
    return {
        "formulation": str(dmp.formulation),
        "K": K,
        "D": 0.0 if math.isclose(D, 2.0 * math.sqrt(K), rel_tol=1e-9) else D,
        "alpha": float(dmp.alpha),
        "mu": _uniform(dmp.mu, "mu"),
        "sigma": _uniform(dmp.sigma, "sigma"),
        "kv": float(dmp.kv),
    }


def _relearn(dmp: DMP, gains: dict[str, object]) -> DMP:
    """``dmp`` relearned with the gains that differ from its own (same object if none)."""
    current = _gains_of(dmp)
    changes = {k: v for k, v in gains.items() if v != current[k]}
    if not changes:
        return dmp
    if "D" in changes or "K" in changes:
        D = float(gains["D"])
        changes["D"] = None if D == 0.0 else D
    return dmp.with_parameters(**changes)


def resolve_dmp_file(value: str) -> Path:
    """The DMP file a ``dmp_file`` parameter names (empty: the bundled default)."""
    return config_file(DEFAULT_DMP_FILE) if not value else Path(value).expanduser()


def load_dmp_file(path: Path) -> DMP:
    """Load a 3-D DMP (ValueError naming the file otherwise)."""
    try:
        dmp = DMP.load(path)
    except UnicodeDecodeError as exc:  # a binary file: the decoder's message names no file
        raise ValueError(f"dmp_file {path}: not a text (YAML) file ({exc.reason})") from None
    if dmp.n_dims != 3:
        raise ValueError(f"dmp_file {path}: expected a 3-D (x, y, z) DMP, got {dmp.n_dims}-D")
    return dmp


def configured_dmp(parameters: dict[str, object]) -> DMP:
    """The DMP dmp_node runs with these parameters: ``dmp_file`` relearned with any gains given.

    The same rule as the node: gains not given keep the file's values; ``D = 0`` is critical
    damping.
    """
    dmp = load_dmp_file(resolve_dmp_file(str(parameters.get("dmp_file", ""))))
    gains = {**_gains_of(dmp), **{k: v for k, v in parameters.items() if k in DMP_PARAMETERS}}
    return _relearn(dmp, gains)


class RateMonitor:
    """Counts control cycles and late cycles; the rate actually held on node and wall clocks."""

    #: Periods kept for the percentiles, the latest ones (a minute at 500 Hz is 30 000).
    MAX_PERIODS = 100_000

    def __init__(self) -> None:
        # raw doubles allocated once (800 kB): the node's memory does not grow as they fill
        self._periods = array("d", bytes(8 * self.MAX_PERIODS))
        self.reset()

    def reset(self) -> None:
        self.cycles = 0
        self.late_cycles = 0
        self._first_node_s: float | None = None
        self._last_node_s = 0.0
        self._first_wall_s = 0.0
        self._last_wall_s = 0.0
        self._period_count = 0  # periods recorded; the ring holds the last MAX_PERIODS

    def record(self, node_time_s: float, late: bool) -> None:
        wall = time.perf_counter()
        if self._first_node_s is None:
            self._first_node_s, self._first_wall_s = node_time_s, wall
        else:
            self._periods[self._period_count % self.MAX_PERIODS] = node_time_s - self._last_node_s
            self._period_count += 1
        self._last_node_s, self._last_wall_s = node_time_s, wall
        self.cycles += 1
        self.late_cycles += int(late)

    def statistics(self) -> dict[str, float | int]:
        """Cycles, late cycles, mean rates over node and wall time (Hz), period percentiles (s)."""
        span_node = self._last_node_s - (self._first_node_s or 0.0)
        span_wall = self._last_wall_s - self._first_wall_s
        intervals = max(self.cycles - 1, 0)
        kept = min(self._period_count, self.MAX_PERIODS)
        periods = np.frombuffer(self._periods, count=kept).copy() if kept else np.zeros(1)
        return {
            "cycles": self.cycles,
            "late_cycles": self.late_cycles,
            "rate_node_clock_hz": intervals / span_node if span_node > 0 else 0.0,
            "rate_wall_clock_hz": intervals / span_wall if span_wall > 0 else 0.0,
            "period_p50_s": float(np.percentile(periods, 50)),
            "period_p99_s": float(np.percentile(periods, 99)),
            "period_max_s": float(periods.max()),
        }


class DmpNode(Node):
    """The DMP control loop: hand → DMP → IK → safety envelope → joint setpoints."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(**kwargs)
        self._kinematics = LwrKinematics()
        self._joint_names = list(self._kinematics.joint_names)
        # The DMP file decides the defaults of the gain parameters: declare them with its values.
        file_param = self.declare_parameter(
            "dmp_file", PARAMETERS[0].default, PARAMETERS[0].descriptor()
        )
        self._dmp_file = resolve_dmp_file(file_param.value)
        file_dmp = load_dmp_file(self._dmp_file)
        file_gains = _gains_of(file_dmp)
        specs = [
            ParameterSpec(s.name, file_gains.get(s.name, s.default), s.description, s.low,
                          s.high, s.read_only, s.choices)
            for s in PARAMETERS[1:]
        ]  # fmt: skip
        self._params = {
            "dmp_file": file_param.value,
            **declare_parameters(self, specs),
            **declare_parameters(self, SAFETY_PARAMETERS),
        }
        self._check_static(self._params)
        self._dmp = _relearn(file_dmp, {k: self._params[k] for k in DMP_PARAMETERS})

        self._period_s = 1.0 / float(self._params["rate_hz"])
        self._throttled = ThrottledLog(self.get_logger(), WARNING_PERIOD_S)
        self._dmp.step_table(self._period_s)  # the cycle then only applies precomputed maps
        self._frame = str(self._params["base_frame"])
        limits = SafetyLimits.from_dict(
            {key: self._params[f"safety.{key}"] for key in SAFETY_KEYS}, self._kinematics
        )
        self._envelope = SafetyEnvelope(self._kinematics, limits, self._period_s)
        self._workspace = self._envelope.goal_workspace
        self._estimator = GoalVelocityEstimator(
            3, cutoff_hz=float(self._params["goal_velocity_cutoff_hz"])
        )
        self._onset = self._new_onset_detector()
        self.rate = RateMonitor()

        self.state = State.IDLE
        self._integrator = None
        self._goal: np.ndarray | None = None
        self._goal_velocity = np.zeros(3)
        self._goal_received_s: float | None = None
        self._q_measured: np.ndarray | None = None
        self._joints_received_s: float | None = None
        self._paused = False  # HOLDING, at rest, joint_states stale: no setpoint published
        self._joint_index: list[int] | None = None
        self._joint_names_seen: list[str] | None = None
        self._q_command: np.ndarray | None = None
        self._rotation = np.eye(3)
        self._quaternion = (0.0, 0.0, 0.0, 1.0)  # of _rotation, for dmp/cartesian_setpoint
        self._orientation_task: dict[str, np.ndarray] = {}
        self._last_tick_ns: int | None = None
        self._motion_x0 = np.zeros(3)
        self._path: deque[Point] = deque(maxlen=PATH_MARKER_POINTS)
        self._plan: list[Point] = []
        self._plan_goal: np.ndarray | None = None
        self._setpoint = np.zeros(3)

        self._trajectory = JointTrajectory(joint_names=self._joint_names)
        self._trajectory.header.frame_id = self._frame
        self._point = JointTrajectoryPoint(
            time_from_start=Duration(sec=0, nanosec=round(self._period_s * 1e9))
        )
        self._trajectory.points = [self._point]
        self._cartesian = PoseStamped()
        self._cartesian.header.frame_id = self._frame

        self._trajectory_pub = self.create_publisher(JointTrajectory, "lwr/joint_trajectory", 10)
        self._cartesian_pub = self.create_publisher(PoseStamped, "dmp/cartesian_setpoint", 10)
        self._marker_pub = self.create_publisher(MarkerArray, "dmp/markers", 1)
        self.create_subscription(PoseStamped, "human/hand", self._on_hand, 10)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, 10)
        self.create_service(Trigger, "dmp/start", self._on_start)
        self.create_service(Trigger, "dmp/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._control_timer = self.create_timer(self._period_s, self._on_control_tick)
        self.create_timer(1.0 / float(self._params["marker_rate_hz"]), self._on_marker_tick)
        self.get_logger().info(
            f"DMP from {self._dmp_file} ({formulation_label(self._dmp)}, tau "
            f"{self._dmp.tau:.2f} s); control at {self._params['rate_hz']:g} Hz, "
            f"auto_start {'on' if self._params['auto_start'] else 'off'}"
        )

    # ------------------------------------------------------------------ configuration

    @staticmethod
    def _check_static(values: dict) -> None:
        for name, choices in (("formulation", FORMULATIONS), ("orientation", ORIENTATIONS)):
            if values[name] not in choices:
                raise ValueError(
                    f"{name}: expected one of {', '.join(choices)}, got {values[name]!r}"
                )

    def _new_onset_detector(self) -> OnsetDetector:
        # "Toward the robot": against lwr_base's x axis, which points at the partner (§3).
        return OnsetDetector(
            speed_threshold_mps=float(self._params["onset_speed_mps"]),
            duration_s=float(self._params["onset_duration_s"]),
            direction=(-1.0, 0.0, 0.0),
        )

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changed = {p.name: p.value for p in params}
        new = {**self._params, **changed}
        try:
            self._check_static(new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        differs = {k for k, v in changed.items() if k in self._params and v != self._params[k]}
        if differs & set(MOTION_PARAMETERS) and self.state is State.RUNNING:
            return SetParametersResult(
                successful=False,
                reason="a motion is running: " + ", ".join(sorted(differs)) + " can change "
                "between motions (after dmp/reset or once holding)",
            )
        dmp_changed = bool(differs & {"dmp_file", *DMP_PARAMETERS})
        if dmp_changed:
            try:
                path = resolve_dmp_file(str(new["dmp_file"]))
                base = load_dmp_file(path) if "dmp_file" in changed else self._dmp
                dmp = _relearn(base, {k: new[k] for k in DMP_PARAMETERS})
            except (ValueError, OSError) as exc:
                return SetParametersResult(successful=False, reason=" ".join(str(exc).split()))
            dmp.step_table(self._period_s)
            self._dmp, self._dmp_file = dmp, path
            self.get_logger().info(f"DMP now {formulation_label(dmp)} from {path}")
        self._params = new
        if {"onset_speed_mps", "onset_duration_s"} & changed.keys():
            self._onset = self._new_onset_detector()
        return SetParametersResult(successful=True)

    @property
    def dmp(self) -> DMP:
        """The DMP the next (or current) motion runs."""
        return self._dmp

    @property
    def kinematics(self) -> LwrKinematics:
        """The LWR model used for FK and IK."""
        return self._kinematics

    # ------------------------------------------------------------------ inputs
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_hand(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self._frame:
            self._warn(
                f"human/hand in frame '{msg.header.frame_id}', expected '{self._frame}': dropped")
            return
        p = msg.pose.position
        hand = np.array([p.x, p.y, p.z])
        if not np.all(np.isfinite(hand)):
            self._warn(
                "human/hand with a non-finite position: dropped")
            return
        goal, clamped = self._workspace.clamp(hand)
        if clamped:
            self._warn(
                f"hand {np.round(hand, 3).tolist()} outside the workspace: goal clamped to "
                f"{np.round(goal, 3).tolist()}")
        now = self._now_s()
        # The velocity estimate and the onset use the capture time (the stamp) when there is
        # one: arrival times carry the transport's jitter. Both restart on a time going back.
        stamp = msg.header.stamp
        sampled = stamp.sec + stamp.nanosec * 1e-9 if (stamp.sec or stamp.nanosec) else now
        self._goal = np.asarray(goal, dtype=float)
        self._goal_received_s = now
        self._goal_velocity = self._estimator.update(sampled, self._goal)
        if self.state is State.IDLE and self._params["auto_start"]:
            if self._onset.update(sampled, hand):
                ok, message = self.start_motion("onset of the partner's hand")
                if not ok:
                    self._warn(
                        f"auto-start refused: {message}")
                    self._onset = self._new_onset_detector()

    def _on_joint_states(self, msg: JointState) -> None:
        if list(msg.name) != self._joint_names_seen:
            try:
                index = [list(msg.name).index(n) for n in self._joint_names]
            except ValueError:
                self._warn(
                    f"joint_states lacks some of {self._joint_names}: dropped")
                return
            self._joint_names_seen, self._joint_index = list(msg.name), index
        if len(msg.position) != len(msg.name):
            self._warn(
                "joint_states with positions not matching names: dropped")
            return
        q = np.asarray(msg.position, dtype=float)[self._joint_index]
        if not np.all(np.isfinite(q)):
            self._warn(
                "joint_states with non-finite positions: dropped")
            return
        # A state counts from when it was measured (its stamp; never later than its arrival):
        # one delivered late (a driver that froze and came back sends what it had queued) is
        # not taken for the posture now, nor one older than the state already taken.
        now = self._now_s()
        stamp = msg.header.stamp
        measured_s = stamp.sec + stamp.nanosec * 1e-9 if stamp.sec or stamp.nanosec else now
        if measured_s - now > self._params["joint_state_timeout_s"]:  # of a time not yet come
            self._warn("joint_states stamped in the future: dropped")  # (clock jumped back)
            return
        measured_s = min(measured_s, now)
        if self._joints_received_s is not None and measured_s < self._joints_received_s:
            self._warn("joint_states older than the state already taken: dropped")
            return
        self._q_measured = q
        self._joints_received_s = measured_s

    def _fresh(self, received_s: float | None, timeout_s: float, now: float) -> bool:
        return received_s is not None and 0.0 <= now - received_s <= timeout_s

    # ------------------------------------------------------------------ services
    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.start_motion("dmp/start")
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self.reset_to_idle("dmp/reset")
        response.success, response.message = True, "idle"
        return response

    def start_motion(self, reason: str) -> tuple[bool, str]:
        """Start a motion from where the arm is toward the latest hand.

        x0 is the forward kinematics of the measured joints (where the tool really is), or of
        the setpoint held when a motion resumes from ``HOLDING`` with the joint feedback kept
        all along (the setpoints then go on without a jump); the goal is the latest hand.
        Returns ``(started, message)``.
        """
        now = self._now_s()
        if self.state is State.RUNNING:
            return False, "a motion is already running (dmp/reset first)"
        if not self._fresh(self._joints_received_s, self._params["joint_state_timeout_s"], now):
            return False, "no fresh joint_states: the robot's posture is unknown"
        if not self._fresh(self._goal_received_s, self._params["goal_timeout_s"], now):
            return False, "no fresh human/hand: no goal"
        # From HOLDING with the setpoints published all along: on from the setpoint held (or
        # still braking), the stream goes on without a jump. Otherwise (from IDLE, or after a
        # pause without joint_states) from the measured posture, at rest.
        resume = self.state is State.HOLDING and not self._paused
        q = self._q_command.copy() if resume else self._q_measured.copy()
        x0 = self._kinematics.forward(q)[:3, 3]
        self._integrator = self._dmp.start(x0=x0, goal=self._goal)
        if not resume:
            self._envelope.reset(q)
            self._paused = False
        self._q_command = q
        self._q_ik = q.copy()
        # Palm toward the partner: the horizontal direction from the tool to the hand (lwr_base's
        # x axis, which points at the partner, if the hand is right above or below the tool).
        toward = (self._goal - x0) * np.array([1.0, 1.0, 0.0])
        if np.linalg.norm(toward) < 1e-3:
            toward = np.array([1.0, 0.0, 0.0])
        self._rotation = self._kinematics.handover_rotation(toward)
        self._quaternion = tuple(float(v) for v in quaternion_from_matrix(self._rotation))
        self._orientation_task = {
            "palm": {"palm_normal": self._rotation[:, 2]},
            "full": {"rotation": self._rotation},
            "free": {},
        }[self._params["orientation"]]
        self._motion_x0 = x0
        self._setpoint = x0
        self._path.clear()
        self._plan_goal = None
        self.rate.reset()
        self.state = State.RUNNING
        message = (
            f"motion started ({reason}) from {np.round(x0, 3).tolist()} toward "
            f"{np.round(self._goal, 3).tolist()}"
        )
        self.get_logger().info(message)
        return True, message

    def _log_rate(self) -> None:
        stats = self.rate.statistics()
        if stats["cycles"] > 1:
            self.get_logger().info(
                f"control loop: {stats['cycles']} cycles at {stats['rate_node_clock_hz']:.1f} Hz "
                f"(node clock), {stats['rate_wall_clock_hz']:.1f} per wall second, period p99 "
                f"{stats['period_p99_s'] * 1e3:.2f} ms, max {stats['period_max_s'] * 1e3:.2f} ms, "
                f"{stats['late_cycles']} late"
            )

    def destroy_node(self) -> None:
        """Log the rate the control loop held (a motion still running at shutdown), destroy."""
        if self.state is not State.IDLE:
            self._log_rate()
        super().destroy_node()

    def reset_to_idle(self, reason: str) -> None:
        """Drop any motion and return to IDLE (auto-start re-armed)."""
        if self.state is not State.IDLE:
            self.get_logger().info(f"{self.state.value} -> idle ({reason})")
            self._log_rate()
        self.state = State.IDLE
        self._integrator = None
        self._onset = self._new_onset_detector()

    def _warn(self, message: str) -> None:
        """A warning at most once a second per message kind (:class:`ThrottledLog`)."""
        self._throttled.warning(message)

    def _hold(self, reason: str) -> None:
        self.get_logger().warning(f"holding: {reason}")
        self.state = State.HOLDING

    # ------------------------------------------------------------------ control loop
    def _on_control_tick(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        last, self._last_tick_ns = self._last_tick_ns, now_ns
        if last is None:
            return
        if now_ns < last:
            self._estimator.reset()
            self._goal_received_s = None
            self._joints_received_s = None
            self.reset_to_idle("time jumped back")
            return
        dt = (now_ns - last) * 1e-9
        if dt <= 0.0:
            return
        late = dt > MAX_LATE_PERIODS * self._period_s
        if late:
            self._warn(
                f"control cycle late by {dt * 1e3:.1f} ms: dt clamped")
            dt = MAX_LATE_PERIODS * self._period_s
        if self.state is State.IDLE:
            return
        self.rate.record(now_ns * 1e-9, late)
        now = now_ns * 1e-9
        joints_fresh = self._fresh(
            self._joints_received_s, self._params["joint_state_timeout_s"], now
        )
        if self.state is State.RUNNING:
            if not joints_fresh:
                self._hold("joint_states stale: braking to rest, then no setpoint until they "
                           "return")  # fmt: skip
            elif not self._fresh(self._goal_received_s, self._params["goal_timeout_s"], now):
                self._hold(f"human/hand silent for more than {self._params['goal_timeout_s']} s")
        elif joints_fresh and self._envelope.status == EnvelopeStatus.HOLDING:
            self._resume_when_ready(now)
        if self.state is State.RUNNING:
            # a fixed-rate loop integrates its nominal period (the DMP's precomputed maps);
            # a late cycle integrates the time that really passed (clamped above)
            if abs(dt - self._period_s) <= NOMINAL_PERIOD_TOLERANCE * self._period_s:
                dt = self._period_s
            self._setpoint = self._integrator.step(dt, self._goal, self._goal_velocity)
            # the IK follows the Cartesian setpoint from its own last solution (a continuous
            # joint path); the envelope then limits that path into the published setpoint
            ik = self._kinematics.solve(
                self._setpoint, self._q_ik,
                max_joint_step=self._kinematics.velocity_limit * dt, **self._orientation_task,
            )  # fmt: skip
            self._q_ik = ik.q
            q = self._envelope.filter(ik.q)
        elif not joints_fresh and self._envelope.status == EnvelopeStatus.HOLDING:
            self._paused = True  # at rest, robot unknown: the driver holds the last setpoint
            return
        else:
            q = self._envelope.stop()
        self._q_command = np.asarray(q, dtype=float)
        self._publish(now_ns)

    def _resume_when_ready(self, now: float) -> None:
        """HOLDING, at rest, fresh joint_states: re-base after a pause, resume if the hand is
        back."""
        if self._paused:
            offset = np.abs(self._q_measured - self._q_command)
            if np.any(offset > self._kinematics.velocity_limit * self._period_s):
                # the robot is elsewhere (a driver restarted there): restart from its posture
                self._q_command = self._q_measured.copy()
                self._envelope.reset(self._q_command)
                self.get_logger().info("joint_states back: holding the measured posture")
            else:
                # within one period at full speed of the setpoint held (the driver held it, the
                # state is its tracking error or a little old): going on from the setpoint keeps
                # the stream continuous, where a re-base would step by that offset
                self.get_logger().info("joint_states back: the robot holds the setpoint")
            self._paused = False
        if self._fresh(self._goal_received_s, self._params["goal_timeout_s"], now):
            self.start_motion("resumed: human/hand and joint_states fresh again")

    def _publish(self, now_ns: int) -> None:
        stamp = self._trajectory.header.stamp
        stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
        self._point.positions = self._q_command.tolist()
        self._point.velocities = self._envelope.state.dq.tolist()
        self._trajectory_pub.publish(self._trajectory)
        self._cartesian.header.stamp = stamp
        position = self._cartesian.pose.position
        position.x, position.y, position.z = (float(v) for v in self._setpoint)
        o = self._cartesian.pose.orientation
        o.x, o.y, o.z, o.w = self._quaternion
        self._cartesian_pub.publish(self._cartesian)

    # ------------------------------------------------------------------ markers
    def _on_marker_tick(self) -> None:
        if self._goal is None and self.state is State.IDLE:
            return
        stamp = self.get_clock().now().to_msg()
        markers = MarkerArray()
        if self._goal is not None:
            goal = self._marker(0, "goal", Marker.SPHERE, stamp, (0.1, 0.4, 1.0))
            goal.pose.position = Point(x=float(self._goal[0]), y=float(self._goal[1]),
                                       z=float(self._goal[2]))  # fmt: skip
            goal.scale.x = goal.scale.y = goal.scale.z = 0.06
            markers.markers.append(goal)
        if self.state is not State.IDLE:
            self._path.append(Point(x=float(self._setpoint[0]), y=float(self._setpoint[1]),
                                    z=float(self._setpoint[2])))  # fmt: skip
            path = self._marker(1, "path", Marker.LINE_STRIP, stamp, (1.0, 0.2, 0.1))
            path.points = list(self._path)
            path.scale.x = 0.01
            markers.markers.append(path)
            if self._goal is not None and (
                self._plan_goal is None
                or np.linalg.norm(self._goal - self._plan_goal) > PLAN_REFRESH_M
            ):
                t = np.linspace(0.0, self._dmp.tau, PLAN_MARKER_SAMPLES)
                planned = self._dmp.rollout(t, goal=self._goal, x0=self._motion_x0)
                self._plan = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in planned]
                self._plan_goal = self._goal.copy()
            plan = self._marker(2, "plan", Marker.LINE_STRIP, stamp, (0.2, 0.8, 0.2))
            plan.points = self._plan
            plan.scale.x = 0.005
            markers.markers.append(plan)
        self._marker_pub.publish(markers)

    def _marker(self, marker_id: int, ns: str, kind: int, stamp, rgb) -> Marker:
        marker = Marker(id=marker_id, ns=ns, type=kind, action=Marker.ADD)
        marker.header.frame_id = self._frame
        marker.header.stamp = stamp
        marker.pose.orientation.w = 1.0
        marker.color.r, marker.color.g, marker.color.b = rgb
        marker.color.a = 1.0
        return marker


def main(args=None) -> int:
    """Run dmp_node alone (``ros2 run dmp_handover dmp_node``)."""
    # rclpy's EventsExecutor holds 500 Hz where the SingleThreadedExecutor's wait set does not
    # (dmp-handover bench: 500 vs 444 Hz, 0.6 vs 4.8 % late cycles on a loaded 2-core machine)
    from rclpy.experimental import EventsExecutor

    return run_node(DmpNode, args, executor_factory=EventsExecutor)
