"""A recording's calibration as ROS 2 parameter files, one per node (``dmp-handover params``).

``dmp-handover demo`` places the robot and the camera for each recording
(:func:`dmp_handover.orchestration.demo_setup`: ``lwr_base`` at the receiver's shoulder, the
camera pose in ``lwr_base`` from the recording's ``camera_in_mocap``, the robot's initial
posture the inverse kinematics of the receiver's hand at the start). Nodes started one by one
(``ros2 run``, the console scripts) get the same values from the files this module writes:
``DIR/<node>.yaml`` for every node of the graph configuration, keyed ``/**/<node>:`` (so they
apply under any namespace), holding every parameter the demo gives that node (the shipped
``config/`` files, the graph's parameters, the recording's calibration) plus what a replay on
the system clock needs, as ``dmp-handover demo --realtime`` runs it (docs/ros_graph.md, "Time"):
no ``/clock`` (``use_sim_time`` false), ``bag_replay`` playing the graph's inputs with their
header stamps on the system clock (``restamp``) once the other nodes are up, the driver at the
control period with its state every 10 ms, and ``dmp_node`` starting by itself at the partner's
onset (nobody calls ``dmp/start`` at the receiver's onset, as the demo does; the header says how
to schedule it)::

    dmp-handover params bags/handover_03 --out params/handover_03
    skeleton_adapter --ros-args --params-file params/handover_03/skeleton_adapter.yaml
    ...
    bag_replay --ros-args --params-file params/handover_03/bag_replay.yaml   # last
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from dmp_handover.errors import InputError

#: The replay's tick on the wall clock (s): dmp_node's control period (2 ms at 500 Hz), so that a
#: message is published within a period of its time; after a stall it catches up at twice the
#: recording's speed at most (``max_clock_step_s``).
CLOCK_PERIOD_S = 0.002
#: Replay parameters that are the demo's and not a user's to keep (dmp-handover params sets them):
#: real time on the system clock, the headers restamped, no /clock.
_REPLAY = {"deterministic": False, "autoplay": True, "loop": False, "delay_s": 0.5,
           "clock_period_s": CLOCK_PERIOD_S, "max_clock_step_s": 2.0 * CLOCK_PERIOD_S,
           "publish_clock": False, "restamp": True}  # fmt: skip


def _nested(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{"safety.jerk": [0.0]}`` -> ``{"safety": {"jerk": [0.0]}}``, as parameter files nest."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        level = out
        for part in parents:
            level = level.setdefault(part, {})
        level[leaf] = value
    return out


def recording_parameters(
    bag: Path, config: Mapping[str, Any] | str | Path | None = None
) -> tuple[dict[str, dict[str, Any]], Any]:
    """Every node's parameters for a replay of ``bag`` with one process per node.

    Parameters
    ----------
    bag : Path
        The recording.
    config : mapping or path, optional
        Graph configuration (default: the bundled ``dmp_handover/data/graph.yaml``).

    Returns
    -------
    parameters : dict
        Node name -> {parameter name: value} (flat ROS names), the nodes of the configuration
        (``skeleton_adapter`` left out when the recording has no skeleton).
    setup : DemoSetup
        What :func:`~dmp_handover.orchestration.demo_setup` computed.

    Raises
    ------
    InputError, RecordingError
        A missing or unusable recording.
    """
    from dmp_handover.nodes.bag_replay import bag_topics
    from dmp_handover.orchestration import demo_setup, load_graph_config, node_parameters
    from dmp_handover.orchestration.realtime import GRAPH_INPUTS, STATE_PERIOD_S

    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"{bag}: no such recording")
    cfg = load_graph_config(config)
    cfg["use_sim_time"] = False  # the system clock: the replay restamps, no /clock
    setup = demo_setup(bag, cfg["demo"])
    names = [n for n in cfg["nodes"] if not (n == "skeleton_adapter" and not setup.has_skeleton)]
    executables = {n: cfg["nodes"][n]["executable"] for n in names}
    by_executable = {e: n for n, e in executables.items()}
    calibration: dict[str, dict[str, Any]] = {name: {} for name in names}
    if "bag_replay" in by_executable:
        recorded = bag_topics(bag)[0]
        calibration[by_executable["bag_replay"]] = {
            "bag": str(bag.resolve()), **_REPLAY, "use_sim_time": False,
            "topics": [t for t in GRAPH_INPUTS if t in recorded] or [""],
            "wait_for_nodes": [n for n in names if executables[n] != "bag_replay"] or [""],
        }  # fmt: skip
    if "skeleton_adapter" in by_executable:
        calibration[by_executable["skeleton_adapter"]] = {
            "camera_position": [float(v) for v in setup.camera_in_base.translation],
            "camera_orientation": [float(v) for v in setup.camera_in_base.quaternion],
        }
    if "dmp_node" in by_executable:
        calibration[by_executable["dmp_node"]] = {
            "auto_start": True, **({"dmp_file": str(setup.dmp_file)} if setup.dmp_file else {}),
        }
    if "lwr_driver" in by_executable:
        calibration[by_executable["lwr_driver"]] = {
            "initial_posture": [float(v) for v in setup.initial_posture],
            "cycle_period": CLOCK_PERIOD_S, "state_period": STATE_PERIOD_S,
        }  # fmt: skip
    for values in calibration.values():  # said in every file: a user's own files may differ
        values.setdefault("use_sim_time", False)
    parameters = {
        name: node_parameters(name, cfg["nodes"][name], cfg["use_sim_time"], calibration[name])
        for name in names
    }
    return parameters, setup


def write_parameter_files(
    bag: Path, out_dir: Path, config: Mapping[str, Any] | str | Path | None = None
) -> list[Path]:
    """Write ``out_dir/<node>.yaml`` for every node (see :func:`recording_parameters`).

    Returns
    -------
    list of Path
        The files written, in the graph's node order (``bag_replay`` is to be started last).
    """
    parameters, setup = recording_parameters(bag, config)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    header = [
        f"# {{node}}'s parameters for a replay of {Path(bag).resolve()} with one process per node,",
        "# written by `dmp-handover params` (dmp_handover.calibration) from the demo's set-up:",
        f"#   camera pose in lwr_base from the {setup.camera_from}; lwr_driver's initial posture:",
        "#   the IK of the receiver's hand at the start "
        f"({setup.initial_error_m * 1000:.1f} mm from it).",
        "#   {node} --ros-args --params-file {path}",
    ]
    if setup.receiver_onset_s is not None:
        onset = setup.receiver_onset_s
        header[-1:-1] = [
            f"#   the recorded receiver starts moving {onset:.6f} s after the recording's start:",
            "#   to start dmp_node there as the demo does, pick a system time S a few seconds",
            "#   ahead (s since the epoch) and give bag_replay -p start_at_s:=S and dmp_node",
            f"#   -p auto_start:=false -p start_time_s:=S+{onset:.6f}",
        ]

    paths = []
    for name, values in parameters.items():
        path = out_dir / f"{name}.yaml"
        text = "\n".join(header).format(node=name, path=path) + "\n"
        text += yaml.safe_dump({f"/**/{name}": {"ros__parameters": _nested(values)}},
                               sort_keys=False, default_flow_style=None, width=100)  # fmt: skip
        path.write_text(text)
        paths.append(path)
    order = sorted(paths, key=lambda p: p.stem == "bag_replay")
    return order
