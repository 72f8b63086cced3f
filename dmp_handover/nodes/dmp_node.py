"""dmp_node: moves the LWR to the partner's hand with a learned DMP.

The ROS side of :class:`~dmp_handover.control.HandoverController`, which owns the behaviour
(states, input policy, timing, start, hold and resume, parameter-change policy; see
:mod:`dmp_handover.control.controller`). This node declares the parameters and hands them to
the controller, converts ``human/hand`` and ``joint_states`` into its observations and the
``dmp/start`` / ``dmp/reset`` services into its commands, calls its :meth:`tick` on a timer
(``rate_hz`` on the node clock, so on ``/clock`` under ``use_sim_time``), publishes the
setpoints it returns and the RViz markers, and logs its events (warnings throttled per kind).

The published ``lwr/joint_trajectory`` starts with the setpoint: the header stamp is the time
the setpoint is meant for (the tick's time on the node clock), the first point holds the joint
positions, velocities and accelerations of the envelope's trajectory at that time, and its
``time_from_start`` is ``setpoint_hold_s`` (10 ms; at least the period), for which a driver may
follow that state until the next setpoint comes, as the mock ``lwr_driver`` does: a cycle that
comes late (a loaded machine) then neither stops the arm nor makes it catch up. During a motion
the points after it are the preview (``preview_s``, 0.2 s every ``preview_step_s``, 50 ms;
positions only): where the node would send the arm next if no new hand came
(:attr:`~dmp_handover.control.Setpoint.preview_stamps`), so that a driver whose next setpoint
is later still than the hold goes on along the motion (``lwr_driver`` does) instead of holding.

``output`` chooses where the setpoints go: ``lwr`` (``lwr/joint_trajectory`` as above, for the
mock LWR), ``joint_trajectory_controller`` (ros2_control: the same ``JointTrajectory``, the
setpoint and its preview, on ``command_topic``; the setpoint's positions only unless the
controller allows a last point that still moves, a zero stamp unless ``trajectory_stamp`` is
``setpoint``) or
``forward_command_controller`` (``std_msgs/Float64MultiArray`` of the positions on
``command_topic``). ``joint_names`` are the robot's names of the LWR's joints in the model's
order; the command carries them and ``joint_states`` is read through them. See
``docs/ros2_control.md``.

``dmp/state`` (latched: transient local, depth 1) reports every change of the controller's
state (idle, running, reached, holding) with its reason, and ``/diagnostics`` (every second of
wall time) the control rate held, late cycles, the freshness of the inputs, the setpoints the
envelope limited and the state, as ``dmp_node: <task>`` statuses.
"""

from __future__ import annotations

from collections import deque
from dataclasses import fields

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from dmp_handover.control import (
    DMP_PARAMETERS,
    GOAL_MODELS,
    ORIENTATIONS,
    RUNTIME_SETTINGS,
    TIMINGS,
    ControllerConfig,
    HandoverController,
    RateMonitor,
    Setpoint,
    State,
    configured_dmp,
    formulation_label,
    gains_of,
    load_dmp_file,
    relearn,
    resolve_dmp_file,
)
from dmp_handover.dmp import DMP
from dmp_handover.dmp.formulations import FORMULATIONS as _FORMULATIONS
from dmp_handover.kinematics import JOINT_NAMES, LwrKinematics
from dmp_handover.nodes._diagnostics import (
    OK,
    WARN,
    CycleWindow,
    DiagnosticsReporter,
    diagnostic_status,
)
from dmp_handover.nodes._runtime import (
    ParameterSpec,
    ThrottledLog,
    declare_parameters,
    run_node,
)
from dmp_handover.safety import CONFIG_DESCRIPTIONS, SafetyLimits

__all__ = [
    "PARAMETERS",
    "SAFETY_PARAMETERS",
    "DmpNode",
    "RateMonitor",
    "State",
    "configured_dmp",
    "formulation_label",
    "load_dmp_file",
    "resolve_dmp_file",
]  # fmt: skip

NODE_NAME = "dmp_node"
#: Formulations of the DMP core.
FORMULATIONS = tuple(_FORMULATIONS)
#: Shortest time (s) between two warnings of the same kind.
WARNING_PERIOD_S = 1.0
#: Points kept in the ``path`` marker (10 Hz for a minute).
PATH_MARKER_POINTS = 600
#: Samples of the ``plan`` marker (a rollout to the current goal over the DMP's duration).
PLAN_MARKER_SAMPLES = 60
#: The hand must move this far before the ``plan`` marker is recomputed (m).
PLAN_REFRESH_M = 0.005
_DEFAULTS = ControllerConfig()
#: Where the setpoints go: the mock LWR, or a ros2_control controller (docs/ros2_control.md).
OUTPUTS = ("lwr", "joint_trajectory_controller", "forward_command_controller")
#: ``command_topic`` by ``output`` when it is left empty.
DEFAULT_COMMAND_TOPICS = {
    "lwr": "lwr/joint_trajectory",
    "joint_trajectory_controller": "joint_trajectory_controller/joint_trajectory",
    "forward_command_controller": "forward_position_controller/commands",
}
#: ``header.stamp`` of a streamed JointTrajectory: zero (the controller's now) or the setpoint's.
TRAJECTORY_STAMPS = ("zero", "setpoint")
#: Default ``hardware_id`` of the /diagnostics statuses: the arm the node commands.
HARDWARE_ID = "kuka_lwr4plus"
#: Period of /diagnostics, s (wall clock, as diagnostic_updater).
DIAGNOSTICS_PERIOD_S = 1.0
#: /diagnostics: the control rate held below this fraction of rate_hz is a warning.
RATE_HELD_WARN = 0.95
#: The latched ``dmp/state`` topic: the last state for late joiners, as robot_description.
STATE_QOS = QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)  # fmt: skip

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
        "orientation", _DEFAULTS.orientation,
        "tool orientation task of the IK (secondary to the position): palm = the palm normal "
        "toward the partner, roll free; full = the palm toward the partner, fingers down; free = "
        "no orientation task (the default: at the paper's DMP speeds the wrist motion a palm "
        "task needs uses up the joint speed limits and the hand arrives 3 cm late); applies "
        "from the next motion",
        choices=ORIENTATIONS,
    ),
    ParameterSpec(
        "rate_hz", _DEFAULTS.rate_hz, "control loop rate (Hz), on the node clock", 10.0, 2000.0,
        read_only=True,
    ),
    ParameterSpec(
        "base_frame", "lwr_base",
        "frame of the goal (human/hand must carry it) and of the published setpoints",
        read_only=True,
    ),
    ParameterSpec(
        "goal_timeout_s", _DEFAULTS.goal_timeout_s,
        "goal silent for longer than this (s): the arm decelerates and holds; it resumes by "
        "itself (a new motion from the held posture) once the goal is back", 0.01, 10.0,
    ),
    ParameterSpec(
        "joint_state_timeout_s", _DEFAULTS.joint_state_timeout_s,
        "joint_states older than this (s): no motion is started or continued (the arm "
        "brakes and holds; it resumes by itself once they are fresh again)", 0.005, 10.0,
    ),
    ParameterSpec(
        "goal_velocity_cutoff_hz", _DEFAULTS.goal_velocity_cutoff_hz,
        "cut-off of the causal goal-velocity estimate fed to eq 11 (Hz)", 0.1, 100.0,
        read_only=True,
    ),
    ParameterSpec(
        "auto_start", _DEFAULTS.auto_start,
        "start a motion when the partner's hand starts moving toward the robot (onset)",
    ),
    ParameterSpec(
        "start_time_s", 0.0,
        "start a motion at this node-clock time (s since the clock's epoch: the recording's "
        "time under use_sim_time), once, as dmp/start would at that cycle but without a "
        "service call's latency, the motion's time counted from it even if the first cycle "
        "after it comes late (a refused start is tried again each cycle and then starts at "
        "that cycle); 0: none. Set it again to arm it again", 0.0, 1.0e10,
    ),
    ParameterSpec(
        "onset_speed_mps", _DEFAULTS.onset_speed_mps,
        "onset: hand speed toward the robot above which it counts as moving (m/s)", 0.01, 5.0,
    ),
    ParameterSpec(
        "onset_duration_s", _DEFAULTS.onset_duration_s,
        "onset: how long the hand must keep moving toward the robot (s)", 0.0, 5.0,
    ),
    ParameterSpec(
        "exchange_offset", [],
        "goal = the partner's hand plus this offset [dx, dy, dz] (m, lwr_base: the taker's "
        "hand minus the giver's at the exchange), clamped into the workspace; empty: the DMP "
        "file's metadata exchange_offset (none: zero, the hand itself); applies from the next "
        "motion",
    ),
    ParameterSpec(
        "goal_model", "",
        "where the DMP's goal is: observed = the partner's hand as observed (the paper), "
        "predicted = the end point of the partner's reach predicted from the hand so far "
        "(a causal fit of a human reach model; the observed hand while the prediction is "
        "unreliable), each plus exchange_offset; empty: the DMP file's metadata goal_model "
        "(none: observed); applies from the next motion",
        choices=("", *GOAL_MODELS),
    ),
    ParameterSpec(
        "timing", "",
        "the DMP's duration: fixed = the demonstration's tau (the paper), coupled = tau adapted "
        "online to the partner's predicted arrival (plus the DMP file's exchange_lag_s) within "
        "the speed and acceleration bounds of dmp.timing, and with auto_start the start when "
        "that arrival is one nominal motion away; empty: the DMP file's metadata timing (none: "
        "fixed); applies from the next motion",
        choices=("", *TIMINGS),
    ),
    ParameterSpec(
        "marker_rate_hz", 10.0, "rate of the RViz markers on dmp/markers (Hz)", 0.1, 100.0,
        read_only=True,
    ),
    ParameterSpec(
        "output", "lwr",
        "where the joint setpoints go: lwr = lwr/joint_trajectory (the mock lwr_driver), "
        "joint_trajectory_controller = a ros2_control JointTrajectoryController "
        "(trajectory_msgs/JointTrajectory each cycle: the setpoint and its preview), "
        "forward_command_controller = a ros2_control position forward_command_controller "
        "(std_msgs/Float64MultiArray); see "
        "docs/ros2_control.md",
        choices=OUTPUTS, read_only=True,
    ),
    ParameterSpec(
        "setpoint_hold_s", 0.01,
        "output lwr: time_from_start of each setpoint, how long the driver may follow its "
        "state (position, velocity, acceleration) when the next one is late, s (at least the "
        "period): a late cycle then neither stops the arm nor makes it catch up; 10 ms at "
        "1.2 m/s is 12 mm past the last setpoint the envelope checked, inside its 20 mm "
        "workspace margin",
        0.0, 0.1, read_only=True,
    ),
    ParameterSpec(
        "preview_s", 0.2,
        "output lwr and joint_trajectory_controller: each setpoint is followed by the joint "
        "positions the node would send over the next preview_s if no new hand came (the DMP "
        "with the goal held, through the IK, timed within the envelope's speed and "
        "acceleration limits, cut at its joint range and workspace), so that a driver whose "
        "next setpoint is late goes on along the motion instead of holding (the live graph's "
        "node process stalls for up to 0.17 s); 0 = none",
        0.0, 1.0, read_only=True,
    ),
    ParameterSpec(
        "preview_step_s", 0.05,
        "time between the preview's points (s; a multiple of the control grid): the driver "
        "interpolates linearly between them, a chord a dt^2/8 off the DMP's path (1-2.5 mm at "
        "50 ms for the tool's 3-8 m/s^2); 0.1 s halves the IK and message cost and did as well "
        "in one process with stalls (tools/bench_stalls.py), worse in the live graph side by "
        "side (docs/performance.md, Session 6)",
        0.002, 0.5, read_only=True,
    ),
    ParameterSpec(
        "command_topic", "",
        "topic of the setpoints; empty: lwr/joint_trajectory, "
        "joint_trajectory_controller/joint_trajectory or forward_position_controller/commands "
        "by output", read_only=True,
    ),
    ParameterSpec(
        "joint_names", list(JOINT_NAMES),
        "the robot's names of the LWR's 7 joints in the order A1, A2, E1, A3, A4, A5, A6 (e.g. "
        "lbr_A1 ... lbr_A7): the names of the command, and how joint_states is read",
        read_only=True,
    ),
    ParameterSpec(
        "allow_nonzero_velocity_at_trajectory_end", False,
        "output joint_trajectory_controller: the controller has this parameter true, so each "
        "point carries the setpoint's velocities and accelerations (cubic/quintic "
        "interpolation); false: positions only (linear), which the default controller accepts",
        read_only=True,
    ),
    ParameterSpec(
        "trajectory_stamp", "zero",
        "output joint_trajectory_controller: header.stamp of each message; zero = start at the "
        "controller's next update (any clock offset), setpoint = the tick's time on the node "
        "clock (the controller's clock must be the same; a message later than one period "
        "is refused as ending in the past)",
        choices=TRAJECTORY_STAMPS, read_only=True,
    ),
    ParameterSpec(
        "hardware_id", HARDWARE_ID, "hardware_id of this node's /diagnostics statuses",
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
    "dmp/state": "diagnostic_msgs/msg/DiagnosticArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
SERVICES = {"dmp/start": "std_srvs/srv/Trigger", "dmp/reset": "std_srvs/srv/Trigger"}




class DmpNode(Node):
    """The DMP control loop: hand → DMP → IK → safety envelope → joint setpoints."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(**kwargs)
        self._kinematics = LwrKinematics()
        # The DMP file decides the defaults of the gain parameters: declare them with its values.
        file_param = self.declare_parameter(
            "dmp_file", PARAMETERS[0].default, PARAMETERS[0].descriptor()
        )
        dmp_file = resolve_dmp_file(file_param.value)
        file_dmp = load_dmp_file(dmp_file)
        file_gains = gains_of(file_dmp)
        specs = [
            ParameterSpec(s.name, file_gains.get(s.name, s.default), s.description, s.low,
                          s.high, s.read_only, s.choices)
            for s in PARAMETERS[1:] if s.name != "exchange_offset"
        ]  # fmt: skip
        self._params = {
            "dmp_file": file_param.value,
            **declare_parameters(self, specs),
            "exchange_offset": self._declare_offset(),
            **declare_parameters(self, SAFETY_PARAMETERS),
        }
        self._check_choices(self._params)
        gains = {k: self._params[k] for k in DMP_PARAMETERS}
        limits = SafetyLimits.from_dict(
            {key: self._params[f"safety.{key}"] for key in SAFETY_KEYS}, self._kinematics
        )
        self._controller = HandoverController(
            relearn(file_dmp, gains), self._kinematics, self._config(self._params), limits,
            dmp_file=dmp_file, gains=gains,
        )  # fmt: skip
        self._period_s = self._controller.period_s
        self._throttled = ThrottledLog(self.get_logger(), WARNING_PERIOD_S)
        # The controller's times: seconds since a whole second of the node clock (the first
        # time seen), so that a period is exact to the ns (a wall-clock time in seconds since
        # 1970 has a resolution of 0.24 us, 1e-4 of a 2 ms period)
        self._epoch_ns: int | None = None
        self._frame = str(self._params["base_frame"])
        self._path: deque[Point] = deque(maxlen=PATH_MARKER_POINTS)
        self._plan: list[Point] = []
        self._plan_goal: np.ndarray | None = None
        self._setpoint_position = (0.0, 0.0, 0.0)

        self._output = str(self._params["output"])
        self._joint_names = self._check_joint_names(self._params["joint_names"])
        # joint_states in the robot's names read as the model's (None: the same names)
        model_names = tuple(self._kinematics.joint_names)
        self._to_model_names = (
            None if self._joint_names == model_names
            else dict(zip(self._joint_names, model_names, strict=True))
        )  # fmt: skip
        self._trajectory_velocities = self._output == "lwr" or bool(
            self._params["allow_nonzero_velocity_at_trajectory_end"]
        )
        self._zero_stamp = self._output == "joint_trajectory_controller" and (
            self._params["trajectory_stamp"] == "zero"
        )
        self._trajectory = JointTrajectory(joint_names=list(self._joint_names))
        self._trajectory.header.frame_id = self._frame
        hold_s = self._period_s
        if self._output == "lwr":
            hold_s = max(hold_s, float(self._params["setpoint_hold_s"]))
        self._hold_ns = round(hold_s * 1e9)  # the head point's time_from_start
        self._point = JointTrajectoryPoint(time_from_start=Duration(sec=0, nanosec=self._hold_ns))
        self._trajectory.points = [self._point]
        self._preview_source: np.ndarray | None = None  # the preview the points were made of
        self._preview_points: list[JointTrajectoryPoint] = []
        self._commands = Float64MultiArray()
        self._cartesian = PoseStamped()
        self._cartesian.header.frame_id = self._frame

        self.command_topic = str(self._params["command_topic"]) or DEFAULT_COMMAND_TOPICS[
            self._output
        ]
        if self._output == "forward_command_controller":
            self._command_pub = self.create_publisher(Float64MultiArray, self.command_topic, 10)
        else:
            self._command_pub = self.create_publisher(JointTrajectory, self.command_topic, 10)
        self._state_pub = self.create_publisher(DiagnosticArray, "dmp/state", STATE_QOS)
        self._published_state: tuple[State, str] | None = None
        self._publish_state()
        self._cycles = CycleWindow(self._period_s)
        self._limits_hit_reported = 0
        self.diagnostics = DiagnosticsReporter(
            self, str(self._params["hardware_id"]), DIAGNOSTICS_PERIOD_S
        )
        self.diagnostics.add_task("control loop", self._diagnose_loop)
        self.diagnostics.add_task("inputs", self._diagnose_inputs)
        self.diagnostics.add_task("safety envelope", self._diagnose_envelope)
        self.diagnostics.add_task("state", self._diagnose_state)
        self._cartesian_pub = self.create_publisher(PoseStamped, "dmp/cartesian_setpoint", 10)
        self._marker_pub = self.create_publisher(MarkerArray, "dmp/markers", 1)
        self.create_subscription(PoseStamped, "human/hand", self._on_hand, 10)
        self.create_subscription(JointState, "joint_states", self._on_joint_states, 10)
        self.create_service(Trigger, "dmp/start", self._on_start)
        self.create_service(Trigger, "dmp/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # start_time_s, as the clock's ns: armed on the controller at the next tick, once the
        # controller's epoch (the first time the node's clock reads) is known
        self._start_at_ns: int | None = self._start_ns(self._params["start_time_s"])
        self._last_tick_ns: int | None = None
        self._control_timer = self.create_timer(self._period_s, self._on_control_tick)
        self.create_timer(1.0 / float(self._params["marker_rate_hz"]), self._on_marker_tick)
        dmp = self._controller.dmp
        self.get_logger().info(
            f"DMP from {dmp_file} ({formulation_label(dmp)}, tau {dmp.tau:.2f} s); control at "
            f"{self._params['rate_hz']:g} Hz, auto_start "
            f"{'on' if self._params['auto_start'] else 'off'}; output {self._output} on "
            f"{self._command_pub.topic_name}"
        )

    # ------------------------------------------------------------------ configuration
    def _declare_offset(self) -> list[float]:
        """``exchange_offset``: a double[] whose default is empty (the DMP file's offset)."""
        spec = next(s for s in PARAMETERS if s.name == "exchange_offset")
        param = self.declare_parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, spec.descriptor())
        if param.type_ is Parameter.Type.NOT_SET:
            self.set_parameters([Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, [])])
            return []
        return [float(v) for v in param.value]

    @staticmethod
    def _check_choices(values: dict) -> None:
        for name, choices in (("formulation", FORMULATIONS), ("orientation", ORIENTATIONS),
                              ("output", OUTPUTS), ("trajectory_stamp", TRAJECTORY_STAMPS),
                              ("goal_model", ("", *GOAL_MODELS)),
                              ("timing", ("", *TIMINGS))):  # fmt: skip
            if values[name] not in choices:
                raise ValueError(
                    f"{name}: expected one of {', '.join(choices)}, got {values[name]!r}"
                )

    def _check_joint_names(self, names) -> tuple[str, ...]:
        """``joint_names``: 7 distinct non-empty names (ValueError naming the parameter)."""
        names = tuple(str(n) for n in names)
        expected = len(self._kinematics.joint_names)
        if len(names) != expected or len(set(names)) != len(names) or not all(names):
            raise ValueError(
                f"joint_names: expected {expected} distinct joint names (A1, A2, E1, A3, A4, "
                f"A5, A6), got {list(names)}"
            )
        return names

    @staticmethod
    def _config(params: dict) -> ControllerConfig:
        """The controller's settings from the parameters (ValueError naming a bad one)."""
        names = {f.name for f in fields(ControllerConfig)}
        values = {k: v for k, v in params.items() if k in names}
        offset = values.get("exchange_offset")
        values["exchange_offset"] = tuple(offset) if offset is not None and len(offset) else None
        for name in ("goal_model", "timing"):  # empty: the DMP file's
            values[name] = values.get(name) or None
        if params.get("output") == "forward_command_controller":  # positions only: no preview
            values["preview_s"] = 0.0
        return ControllerConfig(**values)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changed = {p.name: p.value for p in params if p.name in self._params}
        new = {**self._params, **changed}
        try:
            self._check_choices(new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        known = {*DMP_PARAMETERS, "dmp_file", *RUNTIME_SETTINGS}
        changes = {k: v for k, v in changed.items() if k in known and v != self._params[k]}
        if "dmp_file" in changes:  # a new file: relearned with the gains in force
            changes.update({k: new[k] for k in DMP_PARAMETERS})
        for name in ("goal_model", "timing"):  # empty: the DMP file's
            if name in changes:
                changes[name] = changes[name] or None
        ok, reason = self._controller.reconfigure(changes)
        self._log_events()
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        self._params = new
        if "start_time_s" in changed:  # armed (or disarmed: 0) even if set to the same value
            self._start_at_ns = self._start_ns(changed["start_time_s"])
            if self._start_at_ns is None:
                self._controller.schedule_start(None)
        return SetParametersResult(successful=True)

    @staticmethod
    def _start_ns(start_time_s: float) -> int | None:
        """``start_time_s`` as the clock's ns (None: 0, no scheduled start)."""
        return round(float(start_time_s) * 1e9) if start_time_s > 0.0 else None

    @property
    def controller(self) -> HandoverController:
        """The controller this node runs."""
        return self._controller

    @property
    def state(self) -> State:
        """The controller's state."""
        return self._controller.state

    @property
    def rate(self) -> RateMonitor:
        """The rate the control loop holds (the controller's counters)."""
        return self._controller.rate

    @property
    def dmp(self) -> DMP:
        """The DMP the next (or current) motion runs."""
        return self._controller.dmp

    @property
    def kinematics(self) -> LwrKinematics:
        """The LWR model used for FK and IK."""
        return self._kinematics

    # ------------------------------------------------------------------ inputs
    def controller_seconds(self, ns: int) -> float:
        """A node-clock time in ns as the controller's seconds (since the node's epoch)."""
        if self._epoch_ns is None:
            if ns <= 0:
                return ns * 1e-9
            self._epoch_ns = ns - ns % 1_000_000_000
        return (ns - self._epoch_ns) * 1e-9

    def _stamp_s(self, stamp) -> float | None:
        """A header stamp as the controller's seconds; None for an unset (zero) stamp."""
        if not (stamp.sec or stamp.nanosec):
            return None
        return self.controller_seconds(stamp.sec * 1_000_000_000 + stamp.nanosec)

    def _now_s(self) -> float:
        return self.controller_seconds(self.get_clock().now().nanoseconds)

    def _on_hand(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self._frame:
            self._throttled.warning(
                f"human/hand in frame '{msg.header.frame_id}', expected '{self._frame}': dropped")
            return
        cpu = self._controller.rate.cpu
        cpu.start()
        p = msg.pose.position
        self._controller.observe_hand((p.x, p.y, p.z), self._stamp_s(msg.header.stamp),
                                      self._now_s())  # fmt: skip
        self._log_events()
        cpu.lap("human/hand")

    def _on_joint_states(self, msg: JointState) -> None:
        cpu = self._controller.rate.cpu
        cpu.start()
        names = msg.name
        if self._to_model_names is not None:
            names = [self._to_model_names.get(n, n) for n in names]
        self._controller.observe_joints(
            names, msg.position, self._stamp_s(msg.header.stamp), self._now_s()
        )
        self._log_events()
        cpu.lap("joint_states")

    # ------------------------------------------------------------------ services
    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.start_motion("dmp/start")
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self.reset_to_idle("dmp/reset")
        response.success, response.message = True, "idle"
        return response

    def start_motion(self, reason: str) -> tuple[bool, str]:
        """Start a motion now (:meth:`HandoverController.start`): ``(started, message)``."""
        result = self._controller.start(self._now_s(), reason)
        if result[0]:
            self._path.clear()
            self._plan_goal = None
        self._log_events()
        return result

    def reset_to_idle(self, reason: str) -> None:
        """Drop any motion and return to idle (auto-start re-armed)."""
        self._controller.reset(reason)
        self._log_events()

    def destroy_node(self) -> None:
        """Log the rate the control loop held (a motion still running at shutdown), destroy."""
        if self.state is not State.IDLE:
            summary = self._controller.rate_summary()
            if summary:
                self.get_logger().info(summary)
        super().destroy_node()

    def _log_events(self) -> None:
        """``dmp/state`` if it changed, the controller's events to the log; a warning with a
        key at most once per WARNING_PERIOD_S per key."""
        self._publish_state()
        events = self._controller.drain_events()
        if not events:
            return
        logger = self.get_logger()
        for event in events:
            if event.level == "info":
                logger.info(event.text)
            elif event.key is None:
                logger.warning(event.text)
            else:
                self._throttled.warning(event.text)

    # ------------------------------------------------------------------ state and diagnostics
    def _publish_state(self) -> None:
        """``dmp/state`` if the controller's state or its reason changed since the last one.

        One ``DiagnosticStatus`` named ``dmp_node: state`` in a ``DiagnosticArray`` (a standard
        type with a stamp, shown by ``ros2 topic echo``): ``message`` the state (idle,
        running, reached, holding), the ``reason`` and, when holding, the ``hold_phase`` as
        values; level WARN while holding, OK otherwise.
        """
        controller = self._controller
        current = (controller.state, controller.state_reason)
        if current == self._published_state:
            return
        self._published_state = current
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status(self.get_name(), "state", self.diagnostics_hardware_id,
                                          *self._diagnose_state())]  # fmt: skip
        try:
            self._state_pub.publish(array)
        except RuntimeError:  # the context shut down meanwhile (SIGINT)
            if self.context.ok():
                raise

    @property
    def diagnostics_hardware_id(self) -> str:
        """The ``hardware_id`` of the statuses (parameter ``hardware_id``)."""
        return str(self._params["hardware_id"])

    def _diagnose_state(self) -> tuple[int, str, dict]:
        """``dmp_node: state``: the controller's state and why (WARN while holding)."""
        controller = self._controller
        values: dict[str, object] = {"reason": controller.state_reason}
        if controller.hold_phase is not None:
            values["hold_phase"] = controller.hold_phase.value
        if controller.goal is not None:
            values["goal"] = [round(float(v), 4) for v in controller.goal]
        level = WARN if controller.state is State.HOLDING else OK
        return level, controller.state.value, values

    def _diagnose_loop(self) -> tuple[int, str, dict]:
        """``dmp_node: control loop``: the rate held over the last report window (node clock),
        the late cycles in it (a tick more than two periods after the last), and in total."""
        window = self._cycles.report()
        rate_hz = float(self._params["rate_hz"])
        counters = self._controller.counters
        values = {
            "rate_hz": rate_hz, "rate_held": window["rate_held"],
            "late_cycles_window": window["late_callbacks"], "cycles_window": window["cycles"],
            "late_cycles_total": counters["late_cycles"], "cycles_total": counters["cycles"],
            "time_jumps": counters["time_jumps"],
        }  # fmt: skip
        held = window["rate_held"]
        if held is None:
            return OK, "no control cycle in the window (clock not running?)", values
        message = f"{held * rate_hz:.0f} of {rate_hz:g} Hz, {window['late_callbacks']} late"
        return (WARN if held < RATE_HELD_WARN else OK), message, values

    def _diagnose_inputs(self) -> tuple[int, str, dict]:
        """``dmp_node: inputs``: age of the last human/hand and joint_states (node clock) and
        the inputs dropped, by reason; WARN if one is stale while a motion runs or holds."""
        controller = self._controller
        now = self._now_s()
        config = controller.config
        ages = {}
        for name, received in (("human/hand", controller.goal_received_s),
                               ("joint_states", controller.joints_received_s)):  # fmt: skip
            ages[name] = None if received is None else max(0.0, now - received)
        stale = [
            name for name, timeout in (("human/hand", config.goal_timeout_s),
                                       ("joint_states", config.joint_state_timeout_s))
            if ages[name] is None or ages[name] > timeout
        ]  # fmt: skip
        values = {
            "hand_age_s": "never" if ages["human/hand"] is None else ages["human/hand"],
            "joint_states_age_s": (
                "never" if ages["joint_states"] is None else ages["joint_states"]
            ),
            **{f"dropped_{k}": v for k, v in sorted(controller.counters["dropped"].items())},
        }
        if not stale:
            return OK, "human/hand and joint_states fresh", values
        level = OK if controller.state is State.IDLE else WARN
        return level, "stale: " + ", ".join(stale), values

    def _diagnose_envelope(self) -> tuple[int, str, dict]:
        """``dmp_node: safety envelope``: setpoints the envelope limited (joint range, speed,
        acceleration, workspace, keep-out, tool speed) since the last report; WARN if any (the
        arm did not follow the DMP there)."""
        total = int(self._controller.limits_hit)
        window, self._limits_hit_reported = total - self._limits_hit_reported, total
        values = {"limited_window": window, "limited_total": total,
                  "envelope": str(self._controller.envelope.status)}  # fmt: skip
        if window:
            return WARN, f"{window} setpoints limited by the envelope", values
        return OK, "within the limits", values

    # ------------------------------------------------------------------ control loop
    def _on_control_tick(self) -> None:
        cpu = self._controller.rate.cpu  # where the cycle's CPU time goes (the rate summary)
        cpu.start()
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == self._last_tick_ns:  # the timer run twice at one clock reading (the
            return  # EventsExecutor on simulated time): no time passed, no cycle
        self._last_tick_ns = now_ns
        now = self.controller_seconds(now_ns)
        if self._start_at_ns is not None and now_ns > 0:
            self._controller.schedule_start(self.controller_seconds(self._start_at_ns))
            self._start_at_ns = None
        cpu.lap("timer callback")
        setpoint = self._controller.tick(now)  # its own pieces (from here)
        self._cycles.record(now_ns)
        self._log_events()
        cpu.lap("timer callback")  # (from the tick's last piece)
        if setpoint is not None:
            self._publish(setpoint, now_ns)
            cpu.lap("publishing")

    def _publish(self, setpoint: Setpoint, stamp_ns: int) -> None:
        """The setpoint on ``command_topic`` (by ``output``) and ``dmp/cartesian_setpoint``,
        stamped with the time it is meant for (``stamp_ns``: the tick's time, exact in ns)."""
        stamp = self._cartesian.header.stamp
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        if self._output == "forward_command_controller":
            self._commands.data = setpoint.positions.tolist()
            self._command_pub.publish(self._commands)
        else:
            if not self._zero_stamp:
                self._trajectory.header.stamp = stamp
            self._point.positions = setpoint.positions.tolist()
            if self._trajectory_velocities:
                self._point.velocities = setpoint.velocities.tolist()
                self._point.accelerations = setpoint.accelerations.tolist()
            self._set_preview(setpoint)
            self._command_pub.publish(self._trajectory)
        position = self._cartesian.pose.position
        x, y, z = self._setpoint_position = tuple(setpoint.position.tolist())
        position.x, position.y, position.z = x, y, z
        o = self._cartesian.pose.orientation
        o.x, o.y, o.z, o.w = setpoint.orientation
        self._cartesian_pub.publish(self._cartesian)

    def _set_preview(self, setpoint: Setpoint) -> None:
        """The setpoint's preview after the head point: positions only, ``time_from_start``
        from the setpoint's stamp, the points not after the head's dropped."""
        stamps = setpoint.preview_stamps
        if not len(stamps):
            if len(self._trajectory.points) > 1:
                self._trajectory.points = [self._point]
            return
        positions = setpoint.preview_positions
        source = positions if positions.base is None else positions.base
        if source is not self._preview_source:  # a new preview: its points' positions
            self._preview_source = source
            self._preview_points = [
                JointTrajectoryPoint(positions=row) for row in source.tolist()
            ]
        points = self._preview_points[len(self._preview_points) - len(stamps):]
        after = []
        for point, t in zip(points, stamps.tolist(), strict=True):
            offset_ns = round((t - setpoint.stamp) * 1e9)
            if offset_ns > self._hold_ns:
                point.time_from_start.sec, point.time_from_start.nanosec = divmod(
                    offset_ns, 1_000_000_000)
                after.append(point)
        self._trajectory.points = [self._point, *after]

    # ------------------------------------------------------------------ markers
    def _on_marker_tick(self) -> None:
        goal = self._controller.goal
        if goal is None and self.state is State.IDLE:
            return
        stamp = self.get_clock().now().to_msg()
        markers = MarkerArray()
        if goal is not None:
            sphere = self._marker(0, "goal", Marker.SPHERE, stamp, (0.1, 0.4, 1.0))
            sphere.pose.position = Point(x=float(goal[0]), y=float(goal[1]), z=float(goal[2]))
            sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.06
            markers.markers.append(sphere)
        if self.state is not State.IDLE:
            x, y, z = self._setpoint_position
            self._path.append(Point(x=x, y=y, z=z))
            path = self._marker(1, "path", Marker.LINE_STRIP, stamp, (1.0, 0.2, 0.1))
            path.points = list(self._path)
            path.scale.x = 0.01
            markers.markers.append(path)
            if goal is not None and (
                self._plan_goal is None
                or np.linalg.norm(goal - self._plan_goal) > PLAN_REFRESH_M
            ):
                dmp = self._controller.dmp
                t = np.linspace(0.0, dmp.tau, PLAN_MARKER_SAMPLES)
                planned = dmp.rollout(t, goal=goal, x0=self._controller.motion_start)
                self._plan = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in planned]
                self._plan_goal = goal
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
    return run_node(DmpNode, args)  # in rclpy's EventsExecutor, as every node executable
