"""``dmp-handover demo``: the whole graph over a recording, recorded and evaluated."""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmp_handover.errors import InputError
from dmp_handover.orchestration.config import DRIVER_INITIAL_POSTURE, load_graph_config
from dmp_handover.orchestration.graph import Graph, build_graph
from dmp_handover.orchestration.realtime import REALTIME_CLOCKS, run_processes
from dmp_handover.orchestration.results import (
    RobotRun,
    demo_figures,
    demo_metrics,
    format_demo_metrics,
    read_robot_run,
)

#: The DMP shipped for real recordings: learned from the bundled real demonstration
#: (``make dmp-default``: ``dmp-handover learn bags/kth/P1_S1_handover_2``).
REAL_DMP_FILE = "dmp_kth.yaml"

@dataclass
class DemoSetup:
    """Where everything stands for a replay of one recording (docs/recordings.md,
    docs/ros_graph.md)."""

    bag: Path
    base_in_mocap: Any  # Transform: lwr_base in mocap (the receiver's shoulder)
    camera_in_base: Any  # Transform: depth_camera_link in lwr_base
    camera_from: str  # "recording" or "config"
    initial_posture: np.ndarray  # (7,) rad, the robot's posture at the start
    initial_tool: np.ndarray  # (3,) m in lwr_base, where that puts the tool
    initial_error_m: float  # distance from the receiver's hand at the start (IK error)
    receiver_onset_s: float | None  # when the receiver started moving (recording clock)
    exchange_time_s: float
    first_ns: int  # log time of the bag's first message (the recording clock's zero)
    has_skeleton: bool
    #: the DMP dmp_node runs: for a real recording (``/experiment/info`` ``real``) the shipped
    #: ``dmp_kth.yaml`` (learned from the real demonstration, with its exchange offset); else
    #: None, dmp_node's default (``dmp_default.yaml``, learned from the synthetic one)
    dmp_file: Path | None = None

    @property
    def receiver_onset_ns(self) -> int | None:
        """The receiver's onset on the recording's clock (ns since its epoch: the node clock's
        time under ``use_sim_time``, what ``dmp_node``'s ``start_time_s`` takes); None when the
        receiver never moves."""
        if self.receiver_onset_s is None:
            return None
        return self.first_ns + round(self.receiver_onset_s * 1e9)


def demo_setup(bag: Path, demo_config: Mapping[str, Any] | None = None) -> DemoSetup:
    """Place the robot and the camera for a replay of ``bag``.

    - ``lwr_base`` at the receiver's shoulder at the start of the recording, z up, x toward the
      giver's shoulder (docs/ros_graph.md), computed as ``dmp-handover learn`` and
      ``evaluate`` do (:func:`dmp_handover.experiment.learn.robot_frame_in_mocap`);
    - the camera from the recording's ``camera_in_mocap`` when it has one (section 2), else
      the configuration's ``camera_in_lwr_base``;
    - the robot's initial posture: the inverse kinematics of the receiver's hand at the start
      of the recording (palm toward the giver), so the robot starts where the human it replaces
      started.

    Raises
    ------
    RecordingError
        If the recording lacks what the demo needs (hands, shoulders).
    """
    from dmp_handover.experiment.learn import exchange_time_of, robot_frame_in_mocap
    from dmp_handover.experiment.metrics import smooth_track
    from dmp_handover.kinematics import LwrKinematics
    from dmp_handover.perception import detect_onset
    from dmp_handover.recordings import load_recording
    from dmp_handover.resources import data_file
    from dmp_handover.transforms import Transform

    demo_config = dict(demo_config or {})
    rec = load_recording(Path(bag))
    base_in_mocap = robot_frame_in_mocap(rec, "receiver")
    to_base = base_in_mocap.inverse()
    if rec.camera_in_mocap is not None:
        position, orientation = rec.camera_in_mocap
        camera_in_base = to_base @ Transform.from_pose(position, orientation)
        camera_from = "recording"
    else:
        default = demo_config.get("camera_in_lwr_base") or {}
        camera_in_base = Transform.from_pose(
            default.get("position", [0.0, 0.0, 0.4]),
            default.get("orientation", [-0.5, 0.5, -0.5, 0.5]),
        )
        camera_from = "config"
    receiver = rec.marker("receiver", "hand")
    giver = rec.marker("giver", "hand")
    receiver_base = to_base.apply(receiver.position)
    start_hand = smooth_track(receiver.t, receiver_base, [receiver.t[0]])[0]
    giver_start = to_base.apply(smooth_track(giver.t, giver.position, [giver.t[0]]))[0]
    k = LwrKinematics()
    toward = (giver_start - start_hand) * np.array([1.0, 1.0, 0.0])
    rotation = k.handover_rotation(toward if np.linalg.norm(toward) > 1e-3 else [1.0, 0.0, 0.0])
    ik = k.inverse_result(start_hand, k.ready_posture(), rotation=rotation)
    onset = detect_onset(receiver.t, receiver.position)
    exchange, _source = exchange_time_of(rec)
    return DemoSetup(
        bag=Path(bag),
        base_in_mocap=base_in_mocap,
        camera_in_base=camera_in_base,
        camera_from=camera_from,
        initial_posture=np.asarray(ik.q, dtype=float),
        initial_tool=k.forward(ik.q)[:3, 3].copy(),
        initial_error_m=float(ik.position_error_m),
        receiver_onset_s=None if onset is None else float(onset),
        exchange_time_s=float(exchange),
        first_ns=int(rec.start_time_ns),  # the recording clock's zero, as bag_replay's
        has_skeleton=rec.skeleton is not None,
        dmp_file=data_file(REAL_DMP_FILE) if (rec.info or {}).get("real") else None,
    )



@dataclass
class DemoResult:
    """What :func:`run_demo` measured and wrote."""

    out_dir: Path
    metrics: dict[str, Any]
    figures: list[Path] = field(default_factory=list)
    setup: DemoSetup | None = None
    run: RobotRun | None = None
    reference: Any = None  # evaluate's DrivenPath of the same formulation on the same bag


def _demo_overrides(setup: DemoSetup, out_dir: Path, demo_cfg: Mapping[str, Any],
                    mode: str) -> dict[str, dict[str, Any]]:  # fmt: skip
    if mode == "deterministic":
        replay = {"deterministic": True, "autoplay": False, "delay_s": 0.0,
                  "clock_step": float(demo_cfg.get("clock_step_s", 0.002))}  # fmt: skip
    else:  # real time: /clock every control period (2 ms), what a 500 Hz timer on it needs to
        # keep its rate; a faster clock only costs every node on simulated time a callback more
        period = float(demo_cfg.get("clock_step_s", 0.002))
        # after a stall of the machine the recording catches up at twice its speed at most,
        # so that a node on simulated time sees the same clock steps whatever the stall
        replay = {"deterministic": False, "autoplay": True, "rate": 1.0,
                  "clock_period_s": period, "max_clock_step_s": 2.0 * period,
                  "delay_s": float(demo_cfg.get("realtime_delay_s", 1.0))}  # fmt: skip
    return {
        "bag_replay": {"bag": str(setup.bag), "loop": False, **replay},
        "skeleton_adapter": {
            "camera_position": [float(v) for v in setup.camera_in_base.translation],
            "camera_orientation": [float(v) for v in setup.camera_in_base.quaternion],
        },
        "dmp_node": {"auto_start": demo_cfg.get("start", "receiver_onset") == "auto",
                     **({"dmp_file": str(setup.dmp_file)} if setup.dmp_file else {})},
        "lwr_driver": {DRIVER_INITIAL_POSTURE: [float(v) for v in setup.initial_posture]},
        "robot_recorder": {"output": str(out_dir / "robot")},
    }


def run_demo(
    bag: Path | None = None,
    out_dir: Path = Path("out/demo"),
    config: Mapping[str, Any] | str | Path | None = None,
    start: str | None = None,
    mode: str = "deterministic",
    progress: bool = True,
    figures: bool = True,
    quiet: bool = False,
    dispatch: str = "direct",
) -> DemoResult:
    """``dmp-handover demo``: the whole graph over a recording, recorded and evaluated.

    The giver's skeleton of the recording goes through ``skeleton_adapter`` to ``dmp_node``,
    whose setpoints drive ``lwr_driver``; ``robot_recorder`` records the robot's topics into
    ``DIR/robot``. The replay is deterministic (simulated time advanced by
    ``demo.clock_step_s`` per step, every callback run before the next step, by a
    :class:`DirectDispatcher`) so the result does not depend on the machine's speed. Then the
    robot's tool path is compared with the recorded receiver (docs/metrics.md) and with
    ``evaluate``'s path of the same formulation on the same recording.

    Parameters
    ----------
    bag : Path, optional
        The recording (default: the bundled demonstration).
    out_dir : Path
        Output directory: ``metrics.json``, ``robot/``, ``demo_*.png``. ``robot/`` must not
        exist yet (it is replaced if it holds a previous demo's bag).
    config : mapping or path, optional
        Graph configuration (default ``dmp_handover/data/graph.yaml``).
    start : str, optional
        ``receiver_onset`` or ``auto`` (default: the configuration's ``demo.start``).
    mode : str
        ``deterministic`` (default: simulated time stepped, independent of the machine's
        speed) or ``realtime`` (the recording played at its own speed, ``/clock`` every
        control period: measures the control rate the node holds on this machine).
    progress, figures, quiet : bool
        Progress bar on stderr; write the figures; do not print the metrics.
    dispatch : str
        Deterministic mode: ``direct`` (default: the nodes' callbacks run by a
        :class:`DirectDispatcher`, no DDS between them) or ``executor`` (rclpy's
        ``SingleThreadedExecutor`` over in-process DDS: the same result, about 10x slower).

    Returns
    -------
    DemoResult

    Raises
    ------
    InputError, RecordingError
        An unusable recording or configuration (names it).
    """
    from dmp_handover.recordings import default_demo_bag

    started_wall = time.perf_counter()
    cfg = load_graph_config(config)
    demo_cfg = dict(cfg["demo"])
    if start is not None:
        demo_cfg["start"] = start
    if mode not in ("deterministic", "realtime"):
        raise InputError(f"mode: expected deterministic or realtime, got {mode!r}")
    if dispatch not in ("direct", "executor"):
        raise InputError(f"dispatch: expected direct or executor, got {dispatch!r}")
    if demo_cfg.get("realtime_clock", "system") not in REALTIME_CLOCKS:
        raise InputError(f"demo.realtime_clock: expected one of {', '.join(REALTIME_CLOCKS)}, "
                         f"got {demo_cfg['realtime_clock']!r}")  # fmt: skip
    if demo_cfg.get("start", "receiver_onset") not in ("receiver_onset", "auto"):
        raise InputError(f"demo.start: expected receiver_onset or auto, got {demo_cfg['start']!r}")
    bag = Path(bag) if bag is not None else Path(default_demo_bag())
    if not bag.exists():
        raise InputError(f"--bag {bag}: no such recording")
    out_dir = Path(out_dir)
    robot_dir = out_dir / "robot"
    if robot_dir.exists():
        if not (robot_dir / "metadata.yaml").exists():
            raise InputError(f"--out {out_dir}: {robot_dir} exists and is not a previous bag")
        shutil.rmtree(robot_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    setup = demo_setup(bag, demo_cfg)
    start_mode = demo_cfg.setdefault("start", "receiver_onset")
    if start_mode == "receiver_onset" and setup.receiver_onset_s is None:
        raise InputError(f"{bag}: the receiver never starts moving: use start=auto")
    overrides = _demo_overrides(setup, out_dir, demo_cfg, mode)
    if not setup.has_skeleton:
        overrides["skeleton_adapter"] = None
    names = [n for n in cfg["nodes"] if not (n == "skeleton_adapter" and not setup.has_skeleton)]
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if mode == "deterministic":
        stats, dmp, label = _run_in_process(cfg, names, overrides, setup, demo_cfg, progress,
                                            direct=dispatch == "direct")  # fmt: skip
    else:
        stats, dmp, label = run_processes(cfg, names, overrides, setup, demo_cfg, out_dir)
    wall_s = time.perf_counter() - started_wall

    from dmp_handover.kinematics import LwrKinematics

    k = LwrKinematics()
    run = read_robot_run(robot_dir, stats.get("time_origin_ns", setup.first_ns), k.joint_names)
    metrics, reference = demo_metrics(setup, run, dmp, label)
    metrics["results"][0].update(
        {
            "wall_time_s": round(wall_s, 3),
            "mode": mode,
            "dmp_rate_hz": stats["rate_node_clock_hz"],
            "dmp_rate_wall_hz": stats["rate_wall_clock_hz"],
            "dmp_period_p99_s": stats["period_p99_s"],
            "dmp_period_max_s": stats["period_max_s"],
            "dmp_cycles": stats["cycles"],
            "dmp_late_cycles": stats["late_cycles"],
            **{key: stats[key] for key in ("cpu_share", "cpu_wait_share", "machine_share",
                                           "dmp_cpu_per_cycle_us") if key in stats},
            **({"realtime_clock": stats["clock"]} if "clock" in stats else {}),
            "start": demo_cfg.get("start", "receiver_onset"),
            "camera_from": setup.camera_from,
            "initial_ik_error_m": setup.initial_error_m,
        }
    )
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    paths: list[Path] = []
    if figures:
        paths = demo_figures(out_dir, setup, run, reference, k)
    result = DemoResult(out_dir, metrics, paths, setup, run, reference)
    if not quiet:
        print(format_demo_metrics(result))
    return result


#: How long past the receiver's onset (s of the recording) the deterministic demo asks
#: ``dmp/start`` again while it is refused for an input not there yet.
START_GRACE_S = 1.0


def _replay_deterministic(graph: Graph, setup: DemoSetup, demo_cfg: Mapping[str, Any],
                          progress: bool) -> dict[str, Any]:  # fmt: skip
    """Step the replay to its end, running the graph to idle after each step."""
    from tqdm import tqdm

    replay = graph.node("bag_replay")
    if not graph.wait_for_connections(float(demo_cfg.get("discovery_timeout_s", 10.0))):
        raise RuntimeError("the demo's nodes did not discover each other in time")
    start_mode = demo_cfg.get("start", "receiver_onset")
    start_ns = setup.receiver_onset_ns if start_mode == "receiver_onset" else None
    total_s = (replay.end_time_ns - replay.start_time_ns) * 1e-9
    bar = tqdm(total=round(total_s, 2), desc="demo", unit="sim s", disable=not progress,
               file=sys.stderr, bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s")  # fmt: skip
    started = False
    while replay.step():
        graph.spin_until_idle()
        if start_ns is not None and not started and replay.sim_time_ns >= start_ns:
            # as dmp_node's start_time_s in real time: a start refused for an input not there
            # yet (a receiver moving from the recording's first sample, before the first hand)
            # is asked again at each step, for START_GRACE_S of the recording at most
            ok, message = graph.call_trigger("dmp/start")
            if not ok and replay.sim_time_ns > start_ns + START_GRACE_S * 1e9:
                raise RuntimeError(f"dmp/start refused at the receiver's onset: {message}")
            started = ok
        bar.update(round((replay.sim_time_ns - replay.start_time_ns) * 1e-9, 2) - bar.n)
    bar.close()
    graph.spin_until_idle()
    return graph.node("dmp_node").rate.statistics()


def _run_in_process(cfg, names, overrides, setup, demo_cfg, progress, direct=True):
    """Deterministic mode: one process, stepped simulated time, the callbacks run directly
    (or by one executor)."""
    from dmp_handover.nodes.dmp_node import formulation_label

    graph = build_graph(cfg, overrides=overrides, nodes=names, isolated=True, direct=direct)
    try:
        if not setup.has_skeleton:
            graph.create_node(_mocap_hand_relay(graph.context, setup.base_in_mocap))
        stats = _replay_deterministic(graph, setup, demo_cfg, progress)
        dmp = graph.node("dmp_node").dmp
        graph.node("robot_recorder").close()
    finally:
        graph.shutdown()
    return stats, dmp, formulation_label(dmp)


def _mocap_hand_relay(context, base_in_mocap) -> type:
    """The class of a node republishing ``mocap/giver/hand`` as ``human/hand`` in ``lwr_base``.

    For recordings without the (optional) skeleton: the giver's hand comes from the mocap.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node

    to_base = base_in_mocap.inverse()

    class MocapHandRelay(Node):
        def __init__(self) -> None:
            super().__init__("mocap_hand_relay", context=context)
            self._pub = self.create_publisher(PoseStamped, "human/hand", 10)
            self.create_subscription(PoseStamped, "mocap/giver/hand", self._relay, 10)

        def _relay(self, msg: PoseStamped) -> None:
            p = msg.pose.position
            x, y, z = (float(v) for v in to_base.apply(np.array([p.x, p.y, p.z])))
            out = PoseStamped()
            out.header.stamp = msg.header.stamp
            out.header.frame_id = "lwr_base"
            out.pose.position.x, out.pose.position.y, out.pose.position.z = x, y, z
            out.pose.orientation.w = 1.0
            self._pub.publish(out)

    return MocapHandRelay

