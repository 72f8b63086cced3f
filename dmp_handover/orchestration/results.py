"""What the demo's robot did: its recorded bag read back, the metrics and the figures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the demo module imports this one
    from dmp_handover.orchestration.demo import DemoResult, DemoSetup

@dataclass
class RobotRun:
    """What the robot did, read back from the recorded bag (recording clock, ``lwr_base``)."""

    t_tool: np.ndarray  # (N,) s
    tool: np.ndarray  # (N, 3) m, lwr/ee_pose
    t_joints: np.ndarray  # (M,) s
    joints: np.ndarray  # (M, 7) rad, joint_states
    t_setpoint: np.ndarray  # (S,) s, dmp/cartesian_setpoint (only while a motion runs)
    setpoint: np.ndarray  # (S, 3) m
    t_hand: np.ndarray  # (H,) s, human/hand as dmp_node saw it
    hand: np.ndarray  # (H, 3) m


def read_robot_run(path: Path, first_ns: int, joint_names: tuple[str, ...]) -> RobotRun:
    """Read the recorder's bag: stamps (simulated time) on the recording's clock.

    The messages are decoded with ``rosbags`` and the ROS 2 Jazzy definitions (a PoseStamped
    in 6 us against rclpy's 24 us); one they refuse is decoded by rclpy.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from rosbags.serde import SerdeError
    from sensor_msgs.msg import JointState

    from dmp_handover.nodes.bag_replay import raw_messages
    from dmp_handover.recordings.bag import jazzy_typestore

    store = jazzy_typestore()
    types = {"/joint_states": JointState}
    series: dict[str, tuple[list[float], list[Any]]] = {
        t: ([], []) for t in ("/lwr/ee_pose", "/joint_states", "/dmp/cartesian_setpoint",
                              "/human/hand")
    }  # fmt: skip
    for raw in raw_messages(path, topics=list(series)):
        times, values = series[raw.topic]
        try:
            msg = store.deserialize_cdr(raw.data, raw.msgtype)
        except (SerdeError, KeyError, ValueError):
            msg = deserialize_message(raw.data, types.get(raw.topic, PoseStamped))
        if raw.topic == "/joint_states":
            if list(msg.name) != list(joint_names):
                index = {n: i for i, n in enumerate(msg.name)}
                values.append([msg.position[index[n]] for n in joint_names])
            else:
                values.append(list(msg.position))
        else:
            p = msg.pose.position
            values.append([p.x, p.y, p.z])
        stamp = msg.header.stamp
        times.append((stamp.sec * 1_000_000_000 + stamp.nanosec - first_ns) * 1e-9)

    def arrays(topic: str, width: int) -> tuple[np.ndarray, np.ndarray]:
        times, values = series[topic]
        t = np.asarray(times, dtype=float)
        v = np.asarray(values, dtype=float).reshape(-1, width)
        previous = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
        keep = t > previous  # strictly increasing stamps (a repeated message is dropped)
        return t[keep], v[keep]

    t_tool, tool = arrays("/lwr/ee_pose", 3)
    t_joints, joints = arrays("/joint_states", len(joint_names))
    t_set, setpoint = arrays("/dmp/cartesian_setpoint", 3)
    t_hand, hand = arrays("/human/hand", 3)
    return RobotRun(t_tool, tool, t_joints, joints, t_set, setpoint, t_hand, hand)


def demo_metrics(setup: DemoSetup, run: RobotRun, dmp, label: str) -> tuple[dict, Any]:
    """docs/metrics.md for the robot's tool path, in ``lwr_base`` like ``evaluate``."""
    from dmp_handover.control import exchange_offset_of
    from dmp_handover.experiment import metrics
    from dmp_handover.experiment.evaluate import load_trial, run_trial

    trial = load_trial(setup.bag)
    if run.t_setpoint.size == 0:
        raise RuntimeError("the robot never started moving (no dmp/cartesian_setpoint)")
    motion_start = float(run.t_setpoint[0])
    window = (run.t_tool >= motion_start) & (run.t_tool <= setup.exchange_time_s)
    t, tool = run.t_tool[window], run.tool[window]
    if t.size < 2:
        raise RuntimeError("the robot's motion ended before the exchange time")
    # the goal dmp_node ran to: the giver's hand plus the DMP's exchange offset (docs/dmp.md)
    offset = exchange_offset_of(dmp)
    goal = trial.giver + offset
    ttg = metrics.time_to_goal(t, tool, trial.t_giver, goal, t_start=motion_start)
    row: dict[str, Any] = {
        "bag": str(setup.bag),
        "formulation": label,
        "rmse_m": metrics.rmse(t, tool, trial.t_receiver, trial.receiver),
        "final_error_m": metrics.final_error(run.t_tool, run.tool, trial.t_giver, goal,
                                             setup.exchange_time_s),
        "final_error_to_partner_m": metrics.final_error(
            run.t_tool, run.tool, trial.t_receiver, trial.receiver, setup.exchange_time_s),
        "reversal_m": metrics.reversal(tool),
        "time_to_goal_s": ttg,
        "peak_speed_mps": metrics.peak_speed(t, tool),
        "motion_start_s": motion_start,
        "receiver_onset_s": setup.receiver_onset_s,
        "exchange_time_s": setup.exchange_time_s,
        "exchange_offset_m": [float(v) for v in offset],
    }
    reference = run_trial(dmp, trial, label, goal_offset=offset)
    row["rmse_vs_evaluate_m"] = metrics.rmse(t, tool, reference.t, reference.position)
    demo_source = (dmp.metadata or {}).get("source") if hasattr(dmp, "metadata") else None
    return {"demo": str(demo_source or ""), "results": [row]}, reference


def format_demo_metrics(result: DemoResult) -> str:
    """The metrics as a few human-readable lines."""
    row = result.metrics["results"][0]
    ttg = row["time_to_goal_s"]
    lines = [
        f"demo: {row['bag']} ({row['formulation']}, start: {row['start']})",
        f"  RMSE to the recorded receiver   {row['rmse_m'] * 100:7.2f} cm",
        f"  final error at the exchange     {row['final_error_m'] * 100:7.2f} cm (to the goal: "
        "the giver's hand + the exchange offset)",
        f"  ... to the receiver's hand      {row['final_error_to_partner_m'] * 100:7.2f} cm",
        f"  reversal                        {row['reversal_m'] * 100:7.2f} cm",
        "  time to goal                    "
        + (f"{ttg:7.2f} s" if ttg is not None else "  never"),
        f"  peak speed                      {row['peak_speed_mps']:7.2f} m/s",
        f"  RMS to evaluate's path          {row['rmse_vs_evaluate_m'] * 100:7.2f} cm",
        f"  dmp_node control rate           {row['dmp_rate_hz']:7.1f} Hz on the node clock "
        f"({row['mode']}; {row['dmp_rate_wall_hz']:.0f} cycles per wall second), "
        f"{row['dmp_late_cycles']} late cycles",
        f"  wall time                       {row['wall_time_s']:7.1f} s",
        f"  written to {result.out_dir}",
    ]
    return "\n".join(lines)


def demo_figures(out_dir: Path, setup: DemoSetup, run: RobotRun, reference, k) -> list[Path]:
    """Tool path vs the recorded humans (per axis), and joints vs limits."""
    from dmp_handover.experiment import plotting
    from dmp_handover.experiment.evaluate import load_trial

    trial = load_trial(setup.bag)
    vlines = [(setup.exchange_time_s, "exchange", {"color": "grey", "ls": "--"})]
    if run.t_setpoint.size:
        vlines.append((float(run.t_setpoint[0]), "robot start", {"color": "tab:red", "ls": ":"}))
    panels = []
    for axis, name in enumerate(plotting.AXIS_NAMES):
        panels.append((name, [
            plotting.Curve(trial.t_giver, trial.giver[:, axis], "giver's hand (observed)",
                           {"color": plotting.OBSERVED_COLOUR}),
            plotting.Curve(trial.t_receiver, trial.receiver[:, axis], "receiver (recorded)",
                           {"color": plotting.OBSERVED_COLOUR, "ls": ":"}),
            plotting.Curve(reference.t, reference.position[:, axis], "evaluate (same DMP)",
                           {"color": "black", "ls": "--", "lw": 0.8}),
            plotting.Curve(run.t_tool, run.tool[:, axis], "robot tool (lwr/ee_pose)",
                           {"color": plotting.PROPOSED_COLOUR}),
        ]))  # fmt: skip
    paths = [plotting.plot_panels(out_dir / "demo_tool_path.png", panels,
                                  f"Robot tool vs the recorded humans, {setup.bag.name} "
                                  "(lwr_base)", "time (s)", "position (m)", vlines)]  # fmt: skip

    fig = plotting.new_figure(width=8.0, height=10.0)
    axes = fig.subplots(len(k.joint_names), 1, sharex=True)
    for j, (ax, name) in enumerate(zip(axes, k.joint_names, strict=True)):
        ax.plot(run.t_joints, run.joints[:, j], color=plotting.PROPOSED_COLOUR)
        ax.axhline(k.lower[j], color="grey", ls=":")
        ax.axhline(k.upper[j], color="grey", ls=":")
        ax.set_ylabel(f"{name.removeprefix('lwr_').removesuffix('_joint')} (rad)")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Joint positions (joint_states) and limits (dotted)")
    paths.append(plotting.save_figure(fig, out_dir / "demo_joints.png"))
    return paths

