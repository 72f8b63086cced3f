"""The controller and the mock arm in one closed loop, ROS-free, with the control loop stalled.

On the live graph the control loop's process is sometimes not run for 80-170 ms (two cores,
five node processes, the hypervisor's steal: docs/performance.md, "The live graph"). The
driver (another process) goes on meanwhile with the last setpoint it got. This module replays
that in one process, deterministically: the :class:`~dmp_handover.control.HandoverController`
ticks at its rate except during the stalls (and receives nothing then: what came in is
delivered at the first tick after, with its capture stamps), and the mock LWR's joint model
(:class:`~dmp_handover.kinematics.mock_lwr.JointDynamics`, the ``lwr_driver`` defaults)
follows each setpoint as ``lwr_driver`` does: the state followed for ``setpoint_hold_s``, then
either held (no preview) or continued through the setpoint's preview (``preview_s``).

:func:`closed_loop` gives the tool's path; :func:`stall_table` compares runs with stalls
against the same run without, and ``python tools/bench_stalls.py`` prints it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dmp_handover.control import ControllerConfig, HandoverController
from dmp_handover.kinematics.mock_lwr import JointCommand, JointDynamics, stream_setpoint
from dmp_handover.perception.reach_prediction import minimum_jerk

#: lwr_driver's defaults in the live graph (docs/ros_graph.md): a 2 ms cycle, its state every
#: 10 ms, a 10 Hz critically damped joint response, twice the planning acceleration limit.
DRIVER_CYCLE_S = 0.002
STATE_PERIOD_S = 0.01
BANDWIDTH_HZ = 10.0
DAMPING_RATIO = 1.0
ACCELERATION_SCALE = 2.0
#: dmp_node's default setpoint_hold_s (s).
HOLD_S = 0.01
#: A Kinect-like camera: the hand at 30 Hz, each sample 1 ms in transport to the controller.
HAND_RATE_HZ = 30.0
TRANSPORT_S = 0.001


@dataclass(frozen=True)
class LoopRun:
    """A closed-loop run: the arm's tool position every driver cycle.

    Attributes
    ----------
    times : ndarray, shape (N,)
        Driver cycle times, s.
    tool : ndarray, shape (N, 3)
        The arm's tool position (forward kinematics of the simulated joints), ``lwr_base``, m.
    ticks : int
        Control ticks that ran.
    preview_points : float
        Mean preview points per setpoint.
    """

    times: np.ndarray
    tool: np.ndarray
    ticks: int
    preview_points: float


def closed_loop(
    dmp: Any,
    kinematics: Any,
    hand: Callable[[float], np.ndarray],
    duration_s: float,
    stalls: Sequence[tuple[float, float]] = (),
    preview_s: float = 0.0,
    preview_step_s: float = ControllerConfig.preview_step_s,
    start_s: float = 0.05,
    rate_hz: float = 500.0,
    hold_s: float = HOLD_S,
    q0: np.ndarray | None = None,
) -> LoopRun:
    """Run the controller against the mock arm for ``duration_s`` (s).

    Parameters
    ----------
    dmp, kinematics
        The DMP (``lwr_base``) and the robot model
        (:class:`~dmp_handover.kinematics.LwrKinematics`).
    hand : callable
        The partner's hand at a time (s) -> (3,) m, ``lwr_base``; sampled at
        :data:`HAND_RATE_HZ`.
    stalls : sequence of (start, length)
        Intervals (s) in which the controller neither ticks nor receives.
    preview_s, preview_step_s : float
        The controller's ``preview_s`` (0: none) and ``preview_step_s``: the arm continues
        through the preview after a setpoint's hold.
    start_s : float
        When ``dmp/start`` is called (s).
    rate_hz, hold_s : float
        The control rate and ``setpoint_hold_s``.
    q0 : ndarray, optional
        The arm's initial posture (default: the model's ready posture).
    """
    config = ControllerConfig(rate_hz=rate_hz, auto_start=False, preview_s=preview_s,
                              preview_step_s=preview_step_s)
    controller = HandoverController(dmp, kinematics, config)
    q0 = kinematics.ready_posture() if q0 is None else np.asarray(q0, dtype=float)
    arm = JointDynamics(q0, kinematics.lower, kinematics.upper, kinematics.velocity_limit,
                        kinematics.acceleration_limit * ACCELERATION_SCALE, DRIVER_CYCLE_S,
                        BANDWIDTH_HZ, DAMPING_RATIO)  # fmt: skip
    cycle_ns = round(DRIVER_CYCLE_S * 1e9)
    period_ns = round(1e9 / rate_hz)
    command = JointCommand.setpoint(q0)
    stalled = [(round(a * 1e9), round((a + b) * 1e9)) for a, b in stalls]
    names = list(kinematics.joint_names)
    inbox: list[tuple[float, str, Any, float]] = []  # (due, kind, value, capture stamp)
    next_hand, next_state, next_tick = 0.0, 0.0, 0
    started = False
    ticks, points = 0, 0
    times, tool = [], []
    steps = round(duration_s / DRIVER_CYCLE_S)
    for n in range(steps + 1):
        t_ns = n * cycle_ns
        t = t_ns * 1e-9
        while next_hand <= t + 1e-12:  # the camera: capture, then transport
            inbox.append((next_hand + TRANSPORT_S, "hand", hand(next_hand), next_hand))
            next_hand += 1.0 / HAND_RATE_HZ
        while next_state <= t + 1e-12:  # the driver's state, every STATE_PERIOD_S
            inbox.append((next_state + TRANSPORT_S, "joints", arm.q.copy(), next_state))
            next_state += STATE_PERIOD_S
        tick_due = next_tick * period_ns <= t_ns
        if tick_due:
            next_tick += 1
            if not any(a <= t_ns < b for a, b in stalled):
                inbox.sort(key=lambda item: item[0])
                while inbox and inbox[0][0] <= t + 1e-12:  # what came in since the last tick
                    _, kind, value, stamp = inbox.pop(0)
                    if kind == "hand":
                        controller.observe_hand(value, stamp, t)
                    else:
                        controller.observe_joints(names, value, stamp, t)
                if not started and t >= start_s:
                    started = controller.start(t)[0]
                setpoint = controller.tick(t)
                ticks += 1
                if setpoint is not None:
                    command = stream_setpoint(command, setpoint.positions, setpoint.velocities,
                                              t_ns, hold_s, DRIVER_CYCLE_S,
                                              arm.acceleration_limit)  # fmt: skip
                    if len(setpoint.preview_stamps):
                        points += len(setpoint.preview_stamps)
                        knots = np.round(setpoint.preview_stamps * 1e9).astype(np.int64)
                        command = command.with_preview(knots, setpoint.preview_positions)
        arm.follow_cycles(command, t_ns, 1, cycle_ns)
        times.append(t + DRIVER_CYCLE_S)
        tool.append(kinematics.forward(arm.q)[:3, 3])
    return LoopRun(np.array(times), np.array(tool), ticks, points / max(ticks, 1))


def reach_hand(a: Sequence[float] = (0.75, 0.25, -0.35), b: Sequence[float] = (0.55, 0.0, -0.25),
               start_s: float = 0.0, duration_s: float = 0.9) -> Callable[[float], np.ndarray]:
    """A giver's hand reaching from ``a`` to ``b`` (m, ``lwr_base``) with a minimum-jerk
    profile (Flash and Hogan 1985) from ``start_s`` for ``duration_s``, then still."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)

    def hand(t: float) -> np.ndarray:
        return a + float(minimum_jerk((t - start_s) / duration_s)) * (b - a)

    return hand


def deviation(run: LoopRun, reference: LoopRun) -> np.ndarray:
    """Distance (N,) m of ``run``'s tool from ``reference``'s at the same cycle times."""
    return np.linalg.norm(run.tool - reference.tool, axis=1)


def stall_table(dmp: Any, kinematics: Any, hand: Callable[[float], np.ndarray],
                duration_s: float, stall_lengths: Sequence[float], stall_at: Sequence[float],
                previews: Sequence[float]) -> list[dict[str, float]]:  # fmt: skip
    """For each stall length (s; stalls of that length starting at each of ``stall_at``) and
    preview (s): the tool's largest and final distance from the run without stalls."""
    rows = []
    for preview in previews:
        reference = closed_loop(dmp, kinematics, hand, duration_s, preview_s=preview)
        for length in stall_lengths:
            stalls = [(at, length) for at in stall_at]
            run = closed_loop(dmp, kinematics, hand, duration_s, stalls, preview_s=preview)
            gap = deviation(run, reference)
            rows.append({
                "preview_s": float(preview), "stall_s": float(length),
                "max_mm": float(gap.max() * 1e3), "final_mm": float(gap[-1] * 1e3),
                "points": run.preview_points,
            })  # fmt: skip
    return rows


def format_stall_table(rows: Sequence[dict[str, float]]) -> str:
    """The rows of :func:`stall_table` as a markdown table."""
    lines = ["| preview (s) | stall (s) | tool from the stall-free run: max / final (mm) | "
             "preview points per setpoint |", "|---|---|---|---|"]  # fmt: skip
    for row in rows:
        lines.append(f"| {row['preview_s']:g} | {row['stall_s']:g} | {row['max_mm']:.1f} / "
                     f"{row['final_mm']:.1f} | {row['points']:.1f} |")  # fmt: skip
    return "\n".join(lines)


__all__ = ["LoopRun", "closed_loop", "deviation", "format_stall_table", "reach_hand",
           "stall_table"]
