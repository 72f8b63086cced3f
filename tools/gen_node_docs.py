#!/usr/bin/env python3
"""Generate the README's node reference (between the ``<!-- nodes:begin/end -->`` markers).

Every node of the package is instantiated in a private ROS context and asked what it declares:
its parameters (type, default, range, description, whether they can change at run time), its
publishers, subscriptions and services. The graph diagram is drawn from the same answers, so
the README cannot drift from the code; ``test/test_readme_nodes.py`` fails if it does.

    python tools/gen_node_docs.py           # rewrite the README section
    python tools/gen_node_docs.py --check   # exit 1 if the README section is out of date
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
BEGIN = "<!-- nodes:begin -->"
END = "<!-- nodes:end -->"

#: Executables documented: the graph's, in the order of docs/ros_graph.md, then the others.
NODES = ("skeleton_adapter", "dmp_node", "lwr_driver", "bag_replay", "robot_recorder",
         "robot_description", "joint_trajectory_controller_mock",
         "forward_command_controller_mock")  # fmt: skip
#: Executables drawn in the graph diagram (the others stand beside it).
GRAPH_NODES = NODES[:5]
#: What each node is, one line.
SUMMARIES = {
    "skeleton_adapter": "The partner's hand from the Kinect-like skeleton (`body_tracking_data`, "
    "frame `depth_camera_link`) as `human/hand` in `lwr_base`, One Euro filtered.",
    "dmp_node": "The DMP control loop: goal = the partner's hand, start = the robot's measured "
    "posture; DMP step (eq 7-11) → LWR IK → safety envelope → joint setpoints.",
    "lwr_driver": "Mock KUKA LWR 4+ (FRI-like): follows the joint setpoints within the joint "
    "limits and publishes the measured joints and the tool pose.",
    "bag_replay": "Plays a recording's topics with their timing and publishes `/clock` "
    "(real time, or deterministic steps driven in-process).",
    "robot_recorder": "Records the robot's topics into a rosbag2 (MCAP) directory.",
    "robot_description": "The robot model for a real arm (RViz, other tools): the URDF with "
    "`lwr_tool` on `robot_description`, latched; `lwr_driver` publishes it itself.",
    "joint_trajectory_controller_mock": "Mock of ros2_control's `joint_trajectory_controller` "
    "over the simulated LWR (topic behaviour, see `docs/ros2_control.md`): the node name is the "
    "controller's name, so `-r __node:=arm_controller` gives `/arm_controller/joint_trajectory`.",
    "forward_command_controller_mock": "Mock of ros2_control's `forward_command_controller` "
    "(positions) over the simulated LWR; the node name is the controller's name.",
}
#: What a topic or service carries (shown next to its type).
MEANINGS = {
    "body_tracking_data": "Azure Kinect skeleton, `depth_camera_link`",
    "human/hand": "the partner's hand, `lwr_base` (the DMP goal)",
    "joint_states": "measured joint positions (rad)",
    "lwr/joint_trajectory": "joint setpoints (rad, rad/s; dmp_node sends one each cycle, "
                            "during a motion with its preview)",
    "lwr/ee_pose": "measured tool pose, `lwr_base`",
    "dmp/cartesian_setpoint": "the DMP's Cartesian setpoint, `lwr_base`",
    "dmp/markers": "RViz: goal, planned path, path so far",
    "dmp/state": "the controller's state (idle, running, reached, holding) and its reason, "
    "on every change (transient local)",
    "dmp/start": "start a motion now (from the measured posture to the hand); a held "
    "motion also resumes by itself once the hand and joint_states are fresh again",
    "dmp/reset": "abandon the motion, back to idle",
    "/clock": "the recording's log time (simulated time)",
    "experiment/info": "the recording's JSON metadata",
    "mocap/<subject>/<segment>": "motion-capture markers, `mocap`",
    "/diagnostics": "health: rate held, late cycles, input or command freshness, limits hit "
    "(1 Hz)",
    "robot_description": "the URDF with `lwr_tool` (transient local)",
    "joint_trajectory_controller/joint_trajectory": "joint trajectories (each replaces the "
    "last; zero stamp = now)",
    "forward_position_controller/commands": "joint positions (rad) in the order of `joints`",
}
#: Entities every rclpy node has: not documented per node.
BUILTIN_TOPICS = {"/rosout", "/parameter_events"}
BUILTIN_SERVICE_SUFFIXES = (
    "/describe_parameters", "/get_parameter_types", "/get_parameters", "/list_parameters",
    "/set_parameters", "/set_parameters_atomically", "/get_type_description",
)  # fmt: skip
IMPLICIT_PARAMETERS = ("use_sim_time", "start_type_description_service")
_TYPE_NAMES = {
    1: "bool", 2: "int", 3: "double", 4: "string", 5: "byte[]", 6: "bool[]", 7: "int[]",
    8: "double[]", 9: "string[]",
}  # fmt: skip


@dataclass
class ParameterDoc:
    name: str
    type: str
    default: Any
    range: str
    description: str
    runtime: bool


@dataclass
class NodeDoc:
    """What one node declares."""

    executable: str
    node_name: str
    parameters: list[ParameterDoc] = field(default_factory=list)
    publishes: dict[str, str] = field(default_factory=dict)
    subscribes: dict[str, str] = field(default_factory=dict)
    services: dict[str, str] = field(default_factory=dict)

    @property
    def parameter_names(self) -> set[str]:
        return {p.name for p in self.parameters}


def _interface_name(cls: type) -> str:
    package = cls.__module__.split(".")[0]
    kind = "srv" if hasattr(cls, "Request") else "msg"
    return f"{package}/{kind}/{cls.__name__}"


def _topic(name: str) -> str:
    """Relative names as the contract writes them; mocap markers collapsed into one pattern."""
    if name in ("/clock", "/diagnostics"):  # absolute by convention
        return name
    parts = name.lstrip("/").split("/")
    if parts[0] == "mocap" and len(parts) == 3:
        return "mocap/<subject>/<segment>"
    return name.lstrip("/")


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def _range(descriptor) -> str:
    for ranges in (descriptor.floating_point_range, descriptor.integer_range):
        if ranges:
            r = ranges[0]
            return f"{_format_value(r.from_value)} … {_format_value(r.to_value)}"
    return ""


def _static_defaults(module_name: str) -> dict[str, Any]:
    from dmp_handover.orchestration import declared_defaults

    return declared_defaults(module_name) or {}


def _overrides_for(executable: str, workdir: Path) -> dict[str, Any]:
    """Parameters a node needs to be instantiated here without side effects."""
    if executable == "robot_recorder":
        return {"output": str(workdir / "robot")}
    if executable == "bag_replay":
        return {"autoplay": False}
    return {}


def describe_node(executable: str, context, workdir: Path) -> NodeDoc:
    """Instantiate one node and read back what it declares."""
    from rclpy.parameter import Parameter

    from dmp_handover.nodes import EXECUTABLES
    from dmp_handover.orchestration import node_class

    module = EXECUTABLES[executable]
    overrides = _overrides_for(executable, workdir)
    node = node_class(module)(
        context=context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    try:
        defaults = _static_defaults(module)
        doc = NodeDoc(executable, node.get_name())
        for name in node.list_parameters([], 0).names:  # in declaration order
            if name in IMPLICIT_PARAMETERS:
                continue
            descriptor = node.describe_parameter(name)
            value = defaults.get(name) if name in overrides else node.get_parameter(name).value
            doc.parameters.append(ParameterDoc(
                name, _TYPE_NAMES.get(descriptor.type, "?"), value, _range(descriptor),
                " ".join(descriptor.description.split()), not descriptor.read_only,
            ))  # fmt: skip
        for pub in node.publishers:
            if pub.topic_name not in BUILTIN_TOPICS:
                doc.publishes[_topic(pub.topic_name)] = _interface_name(pub.msg_type)
        for sub in node.subscriptions:
            if sub.topic_name not in BUILTIN_TOPICS:
                doc.subscribes[_topic(sub.topic_name)] = _interface_name(sub.msg_type)
        for srv in node.services:
            if not srv.srv_name.endswith(BUILTIN_SERVICE_SUFFIXES):
                doc.services[_topic(srv.srv_name)] = _interface_name(srv.srv_type)
        return doc
    finally:
        node.destroy_node()


def describe_nodes(executables: Iterable[str] = NODES) -> list[NodeDoc]:
    """Every documented node, each instantiated in its turn in one private context."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    import rclpy.logging
    from rclpy.context import Context

    context = Context()
    # quiet nodes while they are described; --log-level sets the process's default logger
    # level, which outlives the context: restore it (a later node in this process, e.g. in
    # the test suite, must still warn)
    default_level = rclpy.logging.get_logger_effective_level("")
    rclpy.init(context=context, args=["--ros-args", "--log-level", "error"])
    try:
        with tempfile.TemporaryDirectory(prefix="gen_node_docs_") as workdir:
            return [describe_node(e, context, Path(workdir)) for e in executables]
    finally:
        rclpy.shutdown(context=context)
        rclpy.logging.set_logger_level("", default_level)


# ---------------------------------------------------------------------------------- markdown
def _mermaid(docs: list[NodeDoc]) -> list[str]:
    docs = [d for d in docs if d.executable in GRAPH_NODES]
    lines = ["```mermaid", "flowchart LR"]
    by_topic_pub: dict[str, list[str]] = {}
    by_topic_sub: dict[str, list[str]] = {}
    for doc in docs:
        lines.append(f"  {doc.executable}[{doc.executable}]")
        for topic in doc.publishes:
            by_topic_pub.setdefault(topic, []).append(doc.executable)
        for topic in doc.subscribes:
            by_topic_sub.setdefault(topic, []).append(doc.executable)
    lines.append("  outside([RViz, user, other tools])")
    edges: dict[tuple[str, str], list[str]] = {}
    for topic, publishers in by_topic_pub.items():
        if topic == "/clock":
            continue
        subscribers = [s for s in by_topic_sub.get(topic, []) if s != "robot_recorder"]
        for publisher in publishers:
            for subscriber in subscribers or ["outside"]:
                if subscriber == "outside" and topic in by_topic_sub:
                    continue  # recorded only: the recorder edge below shows it
                edges.setdefault((publisher, subscriber), []).append(topic)
    for (publisher, subscriber), topics in edges.items():
        label = "<br/>".join(t.replace("<subject>/<segment>", "*/*") for t in topics)
        lines.append(f"  {publisher} -->|{label}| {subscriber}")
    for doc in docs:
        if doc.services:
            lines.append(f"  outside -.->|{'<br/>'.join(doc.services)}| {doc.executable}")
    recorded = [t for t in by_topic_sub if "robot_recorder" in by_topic_sub[t]]
    if recorded:
        lines.append("  dmp_node & lwr_driver & skeleton_adapter -.->|recorded| robot_recorder")
    if "/clock" in by_topic_pub:
        lines.append("  bag_replay -.->|/clock, use_sim_time| dmp_node & lwr_driver")
    lines.append("```")
    return lines


FRAMES = [
    "| frame | what it is | where it is set |",
    "|---|---|---|",
    "| `mocap` | world of the recordings: floor between the two people, x from giver to "
    "receiver, z up | the recording |",
    "| `lwr_base` | robot base = the receiver's shoulder at the start of the recording, z up, x "
    "horizontal toward the giver's shoulder (docs/ros_graph.md) | `dmp_handover.transforms."
    "lwr_base_in_mocap`; every robot topic and `human/hand` are in it |",
    "| `depth_camera_link` | the Kinect (x right, y down, z forward) | `skeleton_adapter`'s "
    "`camera_position`, `camera_orientation` (pose in `lwr_base`); the demo takes it from the "
    "recording's `camera_in_mocap` when present |",
    "| `lwr_tool` | the hand that holds the object: 0.1 m along the flange z axis, z = palm "
    "normal | `dmp_handover.kinematics` |",
]


def _interfaces(title: str, items: dict[str, str]) -> list[str]:
    if not items:
        return []
    lines = [f"- {title}:"]
    for name, type_name in items.items():
        meaning = MEANINGS.get(name, "")
        lines.append(f"  - `{name}` ({type_name})" + (f": {meaning}" if meaning else ""))
    return lines


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render(docs: list[NodeDoc]) -> str:
    """The Markdown of the section (without the markers)."""
    out = [
        "<!-- Generated by tools/gen_node_docs.py from the nodes' declarations; do not edit by "
        "hand (test/test_readme_nodes.py checks it). -->",
        "",
        "## The ROS 2 graph",
        "",
        "`dmp-handover demo` runs it in one process (`dmp_handover.orchestration`, config "
        "`dmp_handover/data/graph.yaml`): `bag_replay` plays a recording, `skeleton_adapter` "
        "turns the "
        "giver's skeleton into `human/hand`, `dmp_node` moves the mock `lwr_driver` to it and "
        "`robot_recorder` records the robot. Every node also runs alone "
        "(`ros2 run dmp_handover <executable>` after `colcon build`, or the console script of the "
        "same name after `pip install`) and every name is relative, so it can be remapped.",
        "",
        *_mermaid(docs),
        "",
        "Frames (static transforms are node parameters; no tf2):",
        "",
        *FRAMES,
        "",
        "In the demo the robot stands where the receiver stood: `lwr_base` at the receiver's "
        "shoulder, and the robot's initial posture is the inverse kinematics of the receiver's "
        "hand at the start of the recording, so the robot starts where the human it replaces "
        "started. Every node also has rclpy's standard parameters `use_sim_time` (true in the "
        "deterministic demo: the nodes run on the recording's `/clock`; false in `demo "
        "--realtime` and the files of `dmp-handover params`: the system clock, as in a lab) "
        "and `start_type_description_service`.",
        "",
        "## Nodes",
    ]
    for doc in docs:
        out += ["", f"### `{doc.executable}`", "", SUMMARIES.get(doc.executable, ""), ""]
        out += _interfaces("Subscribes", doc.subscribes)
        out += _interfaces("Publishes", doc.publishes)
        out += _interfaces("Services", doc.services)
        out += [
            "",
            "| parameter | type | default | range | run time | description |",
            "|---|---|---|---|---|---|",
        ]
        for p in doc.parameters:
            out.append(
                f"| `{p.name}` | {p.type} | `{_cell(_format_value(p.default))}` | {p.range} | "
                f"{'yes' if p.runtime else 'no'} | {_cell(p.description)} |"
            )
    return "\n".join(out) + "\n"


def generate() -> str:
    """The section as it should be, from the nodes' declarations."""
    return render(describe_nodes())


def readme_section(text: str) -> str:
    """The text between the markers of a README (ValueError if they are missing)."""
    try:
        start = text.index(BEGIN) + len(BEGIN)
        end = text.index(END, start)
    except ValueError:
        raise ValueError(f"README: markers {BEGIN} ... {END} not found") from None
    return text[start:end].strip("\n") + "\n"


def replace_section(text: str, section: str) -> str:
    start = text.index(BEGIN) + len(BEGIN)
    end = text.index(END, start)
    return text[:start] + "\n" + section + text[end:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check; exit 1 if stale")
    parser.add_argument("--readme", default=str(README), help="README to update")
    args = parser.parse_args(argv)
    path = Path(args.readme)
    text = path.read_text()
    section = generate()
    if args.check:
        if readme_section(text) != section:
            print(f"{path}: node reference out of date; run tools/gen_node_docs.py",
                  file=sys.stderr)  # fmt: skip
            return 1
        return 0
    path.write_text(replace_section(text, section))
    print(f"updated {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
