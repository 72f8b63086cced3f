"""A recording's calibration as ROS 2 parameter files, one per node (``dmp-handover params``).

``dmp-handover demo`` places the robot and the camera for each recording
(:func:`dmp_handover.orchestration.demo_setup`: ``lwr_base`` at the receiver's shoulder, the
camera pose in ``lwr_base`` from the recording's ``camera_in_mocap``, the robot's initial
posture the inverse kinematics of the receiver's hand at the start). Nodes started one by one
(``ros2 run``, the console scripts) get the same values from the files this module writes:
``DIR/<node>.yaml`` for every node of the graph configuration, keyed ``/**/<node>:`` (so they
apply under any namespace), holding every parameter the demo gives that node (the shipped
``config/`` files, the graph's parameters, the recording's calibration) plus, for a replay on
the wall clock, ``bag_replay``'s start-up wait for the other nodes, and ``dmp_node`` starting by
itself at the partner's onset (nobody calls ``dmp/start`` at the receiver's onset, as the demo
does)::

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

#: /clock period of a replay on the wall clock (s): dmp_node's control period (2 ms at 500 Hz),
#: the rate its timer on simulated time needs to keep (as the real-time demo does); a faster
#: clock costs every node on simulated time one more callback per message and gains nothing.
CLOCK_PERIOD_S = 0.002
#: Replay parameters that are the demo's and not a user's to keep (dmp-handover params sets them).
_REPLAY = {"deterministic": False, "autoplay": True, "loop": False, "delay_s": 0.5,
           "clock_period_s": CLOCK_PERIOD_S, "max_clock_step_s": 2.0 * CLOCK_PERIOD_S}  # fmt: skip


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
    from dmp_handover.orchestration import demo_setup, load_graph_config, node_parameters

    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"{bag}: no such recording")
    cfg = load_graph_config(config)
    setup = demo_setup(bag, cfg["demo"])
    names = [n for n in cfg["nodes"] if not (n == "skeleton_adapter" and not setup.has_skeleton)]
    executables = {n: cfg["nodes"][n]["executable"] for n in names}
    by_executable = {e: n for n, e in executables.items()}
    calibration: dict[str, dict[str, Any]] = {name: {} for name in names}
    if "bag_replay" in by_executable:
        calibration[by_executable["bag_replay"]] = {
            "bag": str(bag.resolve()), **_REPLAY, "use_sim_time": False,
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
            "initial_posture": [float(v) for v in setup.initial_posture]
        }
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
    if setup.receiver_onset_ns is not None:
        onset = setup.receiver_onset_ns * 1e-9
        header.insert(-1, f"#   the recorded receiver starts moving at {onset:.6f} s (the "
                          "recording's clock): dmp_node's start_time_s for the demo's start")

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
