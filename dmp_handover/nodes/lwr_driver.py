"""``lwr_driver``: a mock KUKA LWR 4+ in FRI joint position mode (docs/ros_graph.md).

Subscribes ``lwr/joint_trajectory`` (``trajectory_msgs/JointTrajectory``, the LWR joint names in
any order) and publishes, once per cycle, ``joint_states`` (``sensor_msgs/JointState``: name,
position, velocity; stamped with the time of the state on the node clock) and ``lwr/ee_pose``
(``geometry_msgs/PoseStamped`` in ``frame_id``: the tool pose, forward kinematics of the same
joint state).

With ``state_period`` the state is published at most that often (every cycle by default).

Commands. A single point is a setpoint. With ``velocities`` it is a state followed for its
``time_from_start`` (at least one cycle), moving at that velocity with the acceleration of the
stream (from the previous setpoint), then held: a stream that stops leaves no stale velocity
(:class:`dmp_handover.kinematics.mock_lwr.JointCommand`). Such a point followed by points with
positions only is a setpoint and its preview (dmp_node's ``preview_s``): after the
hold the arm goes on from where it led through those points, linearly by their
``time_from_start``, and holds the last one, so a stream that stalls keeps the motion going for
as long as the preview reaches. Other sets of several points are a trajectory, interpolated
linearly by their ``time_from_start`` from ``header.stamp`` (zero stamp: from receipt) and
starting from the command in force at receipt.
Robot model and health. The URDF (``share/dmp_handover/urdf/lwr4plus.urdf``, ``lwr_tool`` where
``tool_offset`` puts it) is published once on ``robot_description`` (``std_msgs/String``,
transient local, as robot_state_publisher does), and ``/diagnostics``
(``diagnostic_msgs/DiagnosticArray``, every second of wall time, ``hardware_id``) has two
statuses: ``lwr_driver: joint position loop`` (rate held on the node clock, late callbacks,
skipped clock jumps, callbacks ending at a position, speed or acceleration limit) and
``lwr_driver: command`` (commands accepted and refused, age of the last one).

A command with unknown, missing or repeated joint names, a NaN or infinity, a position outside
the joint limits, mismatched lengths or times that go back is refused with a throttled error
log: the arm keeps its last valid command. Nothing in a message can raise or move the arm.

Motion. A fixed cycle (``cycle_period``): every cycle the joints follow the command through the
second-order response of :class:`dmp_handover.kinematics.mock_lwr.JointDynamics` (bandwidth,
damping ratio) within the position, velocity and acceleration limits of the LWR 4+ (the
acceleration limit ``acceleration_scale`` times the conservative planning one). On each
timer callback the node integrates as many whole cycles as the node clock advanced since the
last one (so that a coarse ``/clock`` under ``use_sim_time`` integrates correctly) and publishes
once. Time going back resets the time base without integrating (and the arm holds its command,
whose times belonged to the old time line); a jump forward of more than ``max_catch_up_s``
integrates that much and skips the rest.

The timer runs every cycle, or every ``state_period`` where that is longer: then a command
first integrates the cycles up to its receipt under the command it replaces, so that each
command governs the cycles after it came, as with a timer every cycle, and a late callback
applies no command to the time before it came. The arm moves the same, with one wake-up per
state instead of one per cycle (a node process's wake-up costs 0.2-0.3 ms of CPU on a virtual
machine: docs/performance.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from dmp_handover.errors import InputError
from dmp_handover.kinematics import BASE_FRAME, READY_POSTURE, LwrKinematics
from dmp_handover.kinematics.lwr import DEFAULT_TOOL_OFFSET_M, robot_description
from dmp_handover.kinematics.mock_lwr import (
    JointCommand,
    JointDynamics,
    parse_joint_command,
    stream_setpoint,
)
from dmp_handover.nodes._diagnostics import ERROR, OK, WARN, CycleWindow, DiagnosticsReporter
from dmp_handover.nodes._runtime import (
    ParameterSpec,
    ThrottledLog,
    declare_parameters,
    run_node,
)

NODE_NAME = "lwr_driver"
#: Default ``hardware_id`` of the diagnostics: the simulated arm.
HARDWARE_ID = "kuka_lwr4plus_mock"
#: Period of /diagnostics, s (wall clock).
DIAGNOSTICS_PERIOD_S = 1.0

PARAMETERS = (
    ParameterSpec(
        "cycle_period",
        0.001,
        "control cycle, s (FRI: 1 ms); the node integrates and publishes at this period",
        low=0.001,
        high=0.1,
        read_only=True,
    ),
    ParameterSpec(
        "state_period",
        0.0,
        "joint_states and lwr/ee_pose at most this often on the node clock, s (the first "
        "cycle at or past it; as ros2_control's state publish rate): a consumer that closes "
        "no loop on them needs fewer than one per cycle, and each costs its subscribers a "
        "wake-up; 0 = every cycle. Longer than cycle_period, it is also the timer's period "
        "(each command integrates the cycles up to its receipt first)",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParameterSpec(
        "bandwidth_hz",
        10.0,
        "bandwidth of the joints' second-order response to the command, Hz",
        low=0.1,
        high=100.0,
    ),
    ParameterSpec(
        "damping_ratio", 1.0, "damping ratio of that response (1: critical)", low=0.1, high=5.0
    ),
    ParameterSpec(
        "acceleration_scale",
        2.0,
        "joint acceleration limit of the simulated arm, as a multiple of the conservative "
        "planning limit LwrKinematics.acceleration_limit (speed limit / 0.1 s): the reserve "
        "that lets the position loop catch up while the command itself accelerates at that limit",
        low=1.0,
        high=10.0,
        read_only=True,
    ),
    ParameterSpec(
        "velocity_feedforward",
        True,
        "follow the command's velocity and acceleration too (trajectory slopes, a setpoint's "
        "velocities): no lag on a ramp; false: the position alone, a ramp at v lags by "
        "2 damping_ratio v / (2 pi bandwidth_hz)",
    ),
    ParameterSpec(
        "initial_posture",
        [float(v) for v in READY_POSTURE],
        "joint positions at start, rad, LWR joint order (default: the ready posture)",
        read_only=True,
    ),
    ParameterSpec(
        "tool_offset",
        [0.0, 0.0, DEFAULT_TOOL_OFFSET_M],
        "tool (the hand) position in the flange frame, m; lwr/ee_pose is this point",
        read_only=True,
    ),
    ParameterSpec("frame_id", BASE_FRAME, "frame of lwr/ee_pose (the robot base)"),
    ParameterSpec(
        "max_catch_up_s",
        1.0,
        "most simulated time integrated in one callback, s; a larger clock jump is skipped",
        low=0.001,
        high=60.0,
    ),
    ParameterSpec(
        "hardware_id",
        HARDWARE_ID,
        "hardware_id of this driver's /diagnostics statuses",
        read_only=True,
    ),
    ParameterSpec(
        "command_timeout_s",
        0.5,
        "/diagnostics: a command older than this (node clock) is reported stale (WARN) while "
        "the arm is moving; the arm holds the last command whatever its age, s",
        low=0.001,
        high=600.0,
    ),
    ParameterSpec(
        "publish_robot_description",
        True,
        "publish the URDF (lwr_tool at tool_offset) on robot_description (std_msgs/String, "
        "transient local, as robot_state_publisher does)",
        read_only=True,
    ),
)


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class LwrDriver(Node):
    """Node ``lwr_driver`` (see the module docstring).

    Attributes
    ----------
    kinematics : LwrKinematics
        The model used for ``lwr/ee_pose`` (and the limits).
    dynamics : JointDynamics
        The simulated joints (``dynamics.q``, ``dynamics.v``).
    accepted_commands, rejected_commands : int
        Counts of ``lwr/joint_trajectory`` messages taken and refused.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("node_name", NODE_NAME)
        super().__init__(**kwargs)
        self._throttled = ThrottledLog(self.get_logger())  # hot callbacks: once a second
        values = declare_parameters(self, PARAMETERS)
        tool_offset = list(values["tool_offset"])
        if len(tool_offset) != 3 or not all(math.isfinite(v) for v in tool_offset):
            raise ValueError(f"tool_offset: expected 3 finite numbers, got {tool_offset}")
        self.kinematics = LwrKinematics(tool_offset=tool_offset)
        q0 = np.array(values["initial_posture"], dtype=float)
        if q0.shape != (7,) or not np.all(np.isfinite(q0)) or not self.kinematics.within_limits(q0):
            raise ValueError(
                f"initial_posture: expected 7 finite joint positions within the limits, got {q0}"
            )
        k = self.kinematics
        self._cycle_ns = round(float(values["cycle_period"]) * 1e9)
        self._state_period_ns = round(float(values["state_period"]) * 1e9)
        self._state_ns: int | None = None  # the time of the last published state
        self.dynamics = JointDynamics(
            q0,
            k.lower,
            k.upper,
            k.velocity_limit,
            k.acceleration_limit * float(values["acceleration_scale"]),
            self._cycle_ns * 1e-9,
            values["bandwidth_hz"],
            values["damping_ratio"],
        )
        self._feedforward = bool(values["velocity_feedforward"])
        # a joint at its speed or acceleration limit (to round-off), for the diagnostics
        self._limit_values = (self.dynamics.lower.tolist(), self.dynamics.upper.tolist(),
                              (self.dynamics.velocity_limit * (1.0 - 1e-9)).tolist(),
                              (self.dynamics.acceleration_limit * (1.0 - 1e-6)).tolist())
        self._max_catch_up_ns = round(float(values["max_catch_up_s"]) * 1e9)
        self._command = JointCommand.setpoint(q0)
        self._time_ns: int | None = None  # the time of self.dynamics' state
        self._no_velocity = np.zeros(7)
        self.accepted_commands = 0
        self.rejected_commands = 0
        self._command_ns: int | None = None  # node time of the last accepted command
        self._last_refusal = ""
        # the timer: every cycle, or every state (in whole cycles) where that is longer; then
        # each command integrates the cycles up to its receipt first (_on_trajectory)
        self._timer_ns = max(1, -(-self._state_period_ns // self._cycle_ns)) * self._cycle_ns
        self._catch_up_on_command = self._timer_ns > self._cycle_ns
        self._pending_cycles = 0  # cycles integrated since the last timer callback
        self._pending_skipped_s = 0.0  # clock jumps skipped since then
        self._window = CycleWindow(self._cycle_ns * 1e-9, callback_period_s=self._timer_ns * 1e-9)
        self._window_counts = {"accepted": 0, "rejected": 0, "at_position_limit": 0,
                               "at_velocity_limit": 0, "at_acceleration_limit": 0}  # fmt: skip
        self._command_timeout_ns = round(float(values["command_timeout_s"]) * 1e9)

        self._joint_state = JointState()
        self._joint_state.name = list(k.joint_names)
        self._pose = PoseStamped()
        self._pose.header.frame_id = str(values["frame_id"])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.joint_state_publisher = self.create_publisher(JointState, "joint_states", 10)
        self.pose_publisher = self.create_publisher(PoseStamped, "lwr/ee_pose", 10)
        self.subscription = self.create_subscription(
            JointTrajectory, "lwr/joint_trajectory", self._on_trajectory, 10
        )
        self.timer = self.create_timer(self._timer_ns * 1e-9, self._on_cycle)
        self.robot_description_publisher = None
        if values["publish_robot_description"]:
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)  # fmt: skip
            self.robot_description_publisher = self.create_publisher(
                String, "robot_description", latched
            )
            self.robot_description_publisher.publish(String(data=robot_description(tool_offset)))
        self.diagnostics = DiagnosticsReporter(self, str(values["hardware_id"]),
                                               DIAGNOSTICS_PERIOD_S)  # fmt: skip
        self.diagnostics.add_task("joint position loop", self._diagnose_loop)
        self.diagnostics.add_task("command", self._diagnose_command)
        self.get_logger().info(
            f"mock LWR 4+: {1e9 / self._cycle_ns:.0f} Hz, {values['bandwidth_hz']} Hz response, "
            f"commands on {self.subscription.topic_name}"
        )

    # -- parameters ------------------------------------------------------------------------------
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        try:
            if "frame_id" in values and not str(values["frame_id"]).strip("/"):
                raise ValueError("frame_id: must not be empty")
            if "bandwidth_hz" in values or "damping_ratio" in values:
                self.dynamics.set_response(
                    float(values.get("bandwidth_hz", self.dynamics.bandwidth_hz)),
                    float(values.get("damping_ratio", self.dynamics.damping_ratio)),
                )
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if "velocity_feedforward" in values:
            self._feedforward = bool(values["velocity_feedforward"])
        if "max_catch_up_s" in values:
            self._max_catch_up_ns = round(float(values["max_catch_up_s"]) * 1e9)
        if "command_timeout_s" in values:
            self._command_timeout_ns = round(float(values["command_timeout_s"]) * 1e9)
        if "frame_id" in values:
            self._pose.header.frame_id = str(values["frame_id"])
        return SetParametersResult(successful=True)

    # -- commands --------------------------------------------------------------------------------
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            points = [
                (
                    p.positions,
                    p.velocities,
                    p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                )
                for p in msg.points
            ]
            times_s, positions, velocity = parse_joint_command(
                self.kinematics.joint_names,
                msg.joint_names,
                points,
                self.kinematics.lower,
                self.kinematics.upper,
            )
            now_ns = self.get_clock().now().nanoseconds
            start_ns = _stamp_ns(msg.header.stamp) or now_ns
            if len(times_s) == 1 or velocity is not None:
                # a state followed for its time_from_start (at least a cycle), its
                # acceleration from the previous setpoint of the stream
                command = stream_setpoint(self._command, positions[0], velocity, start_ns,
                                          times_s[0], self._cycle_ns * 1e-9,
                                          self.dynamics.acceleration_limit)  # fmt: skip
                if len(times_s) > 1:  # a setpoint and its preview
                    knots = start_ns + np.round(times_s[1:] * 1e9).astype(np.int64)
                    command = command.with_preview(knots, positions[1:])
            else:
                knots = start_ns + np.round(times_s * 1e9).astype(np.int64)
                q_now = self._command.sample(now_ns)[0]
                if knots[0] > now_ns:  # from the command in force toward the first point
                    knots = np.concatenate(([now_ns], knots))
                    positions = np.vstack((q_now, positions))
                command = JointCommand(knots, positions)
        except (InputError, ValueError, TypeError, OverflowError) as exc:
            self.rejected_commands += 1
            self._window_counts["rejected"] += 1
            self._last_refusal = str(exc)
            self._throttled.error(f"lwr/joint_trajectory refused, holding the last command: {exc}")
            return
        if self._catch_up_on_command and self._time_ns is not None and now_ns >= self._time_ns:
            self._integrate_to(now_ns)  # the cycles before its receipt: the command it replaces
        self._command = command
        self._command_ns = now_ns
        self.accepted_commands += 1
        self._window_counts["accepted"] += 1

    # -- the cycle -------------------------------------------------------------------------------
    def _on_cycle(self) -> None:
        if not self.context.ok():  # shutting down (SIGINT)
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0:  # use_sim_time and no /clock yet: no time, no motion
            return
        if self._time_ns is None or now_ns < self._time_ns:
            self._window.record(now_ns, 0)
            self._pending_cycles, self._pending_skipped_s = 0, 0.0
            if self._time_ns is not None:
                # The command's times belong to the old time line: hold where it was.
                self._command = JointCommand.setpoint(self._command.sample(self._time_ns)[0])
                self._throttled.info("clock went back: time base reset, holding the command")
            self._time_ns = now_ns
            self._publish()
            return
        self._integrate_to(now_ns)
        if not self._pending_cycles:  # no whole cycle since the last callback
            return
        skipped_s = self._pending_skipped_s
        self._window.record(now_ns, self._pending_cycles, skipped_s)
        self._pending_cycles, self._pending_skipped_s = 0, 0.0
        self._count_limits()
        # (a clock that went back published above, and reset the state's time with it)
        if self._state_ns is None or skipped_s \
                or self._time_ns - self._state_ns >= self._state_period_ns:
            self._publish()

    def _integrate_to(self, now_ns: int) -> None:
        """Integrate the whole cycles from the arm's time up to ``now_ns`` under the command in
        force (at most ``max_catch_up_s``: the rest of a longer jump is skipped), counted for
        the next timer callback's statistics."""
        cycles = (now_ns - self._time_ns) // self._cycle_ns
        if cycles <= 0:
            return
        integrated = min(cycles, max(1, self._max_catch_up_ns // self._cycle_ns))
        if self._feedforward:  # the catch-up cycles in one call (on floats: see follow_cycles)
            self.dynamics.follow_cycles(self._command, self._time_ns, integrated, self._cycle_ns)
            self._time_ns += integrated * self._cycle_ns
        else:
            for _ in range(integrated):
                self.dynamics.step(self._command.sample(self._time_ns)[0], self._no_velocity)
                self._time_ns += self._cycle_ns
        if integrated < cycles:
            jump_s = (now_ns - self._time_ns) * 1e-9
            self._throttled.warning(f"clock jumped {jump_s:.3f} s ahead: skipped")
            self._time_ns = now_ns
            self._pending_skipped_s += jump_s
        self._pending_cycles += integrated

    # -- diagnostics -----------------------------------------------------------------------------
    def _count_limits(self) -> None:
        """Count the callbacks that end with a joint at a position, speed or acceleration
        limit of the simulated arm (the command asked for more than the arm can do)."""
        d, counts = self.dynamics, self._window_counts  # on floats: 7 joints, 3 questions
        lower, upper, speed, acceleration = self._limit_values
        if any(q <= low or q >= high for q, low, high in zip(d.q.tolist(), lower, upper,
                                                              strict=True)):  # fmt: skip
            counts["at_position_limit"] += 1
        if any(abs(v) >= top for v, top in zip(d.v.tolist(), speed, strict=True)):
            counts["at_velocity_limit"] += 1
        if any(abs(a) >= top for a, top in zip(d.a.tolist(), acceleration, strict=True)):
            counts["at_acceleration_limit"] += 1

    def _diagnose_loop(self) -> tuple[int, str, dict[str, Any]]:
        """``lwr_driver: joint position loop``: rate held, late callbacks, limits hit."""
        stats = self._window.report()
        counts = dict(self._window_counts)
        for key in ("at_position_limit", "at_velocity_limit", "at_acceleration_limit"):
            self._window_counts[key] = 0
        values = {
            "cycle_period_s": self._cycle_ns * 1e-9,
            "rate_held": stats["rate_held"] if stats["rate_held"] is not None else "n/a",
            "callbacks": stats["callbacks"],
            "cycles": stats["cycles"],
            "late_callbacks": stats["late_callbacks"],
            "skipped_s": stats["skipped_s"],
            **{k: counts[k] for k in ("at_position_limit", "at_velocity_limit",
                                       "at_acceleration_limit")},
        }  # fmt: skip
        if self._time_ns is None:
            return WARN, "no clock yet (use_sim_time: waiting for /clock)", values
        if stats["rate_held"] is None:
            return WARN, "clock not advancing", values
        problems = []
        if stats["rate_held"] < 0.99 or stats["skipped_s"] > 0.0:
            problems.append(f"rate held {stats['rate_held']:.1%}")
        if stats["late_callbacks"]:
            problems.append(f"{stats['late_callbacks']} late callbacks")
        limited = [k.removeprefix("at_").replace("_", " ") for k in
                   ("at_position_limit", "at_velocity_limit", "at_acceleration_limit")
                   if counts[k]]  # fmt: skip
        if limited:
            problems.append("at the " + ", ".join(limited))
        rate_hz = stats["rate_held"] * 1e9 / self._cycle_ns
        if problems:
            return WARN, f"{rate_hz:.0f} Hz; " + "; ".join(problems), values
        return OK, f"{rate_hz:.0f} Hz, every cycle on time", values

    def _diagnose_command(self) -> tuple[int, str, dict[str, Any]]:
        """``lwr_driver: command``: freshness of the last command, accepted and refused."""
        accepted, rejected = self._window_counts["accepted"], self._window_counts["rejected"]
        self._window_counts["accepted"] = self._window_counts["rejected"] = 0
        now_ns = self._time_ns
        age_s = None if self._command_ns is None or now_ns is None else (
            (now_ns - self._command_ns) * 1e-9)  # fmt: skip
        moving = bool(np.any(np.abs(self.dynamics.v) > 1e-3))
        values = {
            "accepted": accepted,
            "rejected": rejected,
            "accepted_total": self.accepted_commands,
            "rejected_total": self.rejected_commands,
            "command_age_s": age_s if age_s is not None else "none yet",
            "moving": moving,
        }
        if rejected and not accepted:
            return ERROR, f"every command refused: {getattr(self, '_last_refusal', '')}", values
        if rejected:
            return WARN, f"{rejected} commands refused", values
        if age_s is None:
            return OK, "no command yet: holding the initial posture", values
        if moving and age_s * 1e9 > self._command_timeout_ns:
            return WARN, f"moving on a command {age_s:.2f} s old", values
        return OK, f"last command {age_s:.3f} s ago", values

    def _publish(self) -> None:
        try:
            self._publish_state()
        except RuntimeError:  # rclpy's RCLError: SIGINT shut the context down mid-callback
            if self.context.ok():
                raise

    def _publish_state(self) -> None:
        self._state_ns = self._time_ns
        stamp = self._joint_state.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._time_ns, 1_000_000_000)
        self._joint_state.position = self.dynamics.q.tolist()
        self._joint_state.velocity = self.dynamics.v.tolist()
        self.joint_state_publisher.publish(self._joint_state)
        T = self.kinematics.forward(self.dynamics.q)
        header = self._pose.header
        header.stamp.sec, header.stamp.nanosec = stamp.sec, stamp.nanosec
        position, orientation = self._pose.pose.position, self._pose.pose.orientation
        position.x, position.y, position.z = T[:3, 3].tolist()
        # pinocchio's (Eigen's) coefficients are x, y, z, w
        orientation.x, orientation.y, orientation.z, orientation.w = (
            pin.Quaternion(T[:3, :3]).coeffs().tolist())  # fmt: skip
        self.pose_publisher.publish(self._pose)


def main(args: list[str] | None = None) -> int:
    """Run ``lwr_driver`` alone (``ros2 run dmp_handover lwr_driver``)."""
    return run_node(LwrDriver, args)


if __name__ == "__main__":
    raise SystemExit(main())
