"""The real-time demo: one process per node over DDS, the recording at its own speed."""

from __future__ import annotations

import re
import time

from dmp_handover.errors import InputError
from dmp_handover.orchestration.config import node_parameters
from dmp_handover.orchestration.graph import build_graph
from dmp_handover.orchestration.processes import ProcessGraph

_RATE_LINE = re.compile(
    r"control loop: (?P<cycles>\d+) cycles at (?P<rate>[\d.]+) Hz \(node clock\), "
    r"(?P<wall>[\d.]+) per wall second, period p99 (?P<p99>[\d.]+) ms, max (?P<max>[\d.]+) ms, "
    r"(?P<late>\d+) late"
)


def run_processes(cfg, names, overrides, setup, demo_cfg, out_dir):
    """Real-time mode: one process per node, the recording played at its own speed.

    With ``start: receiver_onset`` dmp_node gets the receiver's onset as its ``start_time_s``
    (the motion starts at the first control cycle at or after it, on the node's own clock, as
    the deterministic demo's ``dmp/start`` at that step does); with ``auto`` its onset
    detection starts it. This process only waits for the nodes to come up, then for
    ``bag_replay`` to end after the recording; it takes no ``/clock`` (a callback per control
    period for nothing). The control rate is read from dmp_node's log.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from dmp_handover.nodes.bag_replay import bag_topics
    from dmp_handover.nodes.dmp_node import configured_dmp, formulation_label

    if not setup.has_skeleton:
        raise InputError(f"{setup.bag}: real-time mode needs the skeleton topic")
    overrides = {name: dict(values) for name, values in overrides.items()}
    if demo_cfg.get("start", "receiver_onset") == "receiver_onset":
        overrides.setdefault("dmp_node", {})["start_time_s"] = setup.receiver_onset_ns * 1e-9
    dmp = configured_dmp(node_parameters("dmp_node", cfg["nodes"]["dmp_node"], False,
                                         overrides.get("dmp_node")))  # fmt: skip
    _topics, _first, last_ns = bag_topics(setup.bag)
    context = Context()
    rclpy.init(context=context)
    watcher = Node("demo_watcher", context=context)
    logs = out_dir / "logs"
    # The replay starts last, once every other node is up: otherwise the start of the
    # recording would play to nodes still importing their libraries.
    graphs = [build_graph(cfg, overrides=overrides, processes=True, workdir=logs,
                          nodes=[n for n in names if n != "bag_replay"])]  # fmt: skip
    timeout_s = float(demo_cfg.get("discovery_timeout_s", 10.0)) + 50.0  # start-up, loaded CPUs
    try:
        _wait_for_nodes(watcher, graphs[0], cfg, timeout_s)
        # the recording plays once every node on simulated time has matched /clock: a node
        # discovered late would miss the start (on a loaded machine a driver that had no clock
        # yet at the receiver's onset had published no joint state)
        replay = dict(overrides.get("bag_replay", {}))
        replay["clock_subscribers"] = len([n for n in names if n != "bag_replay"])
        replay.setdefault("discovery_timeout_s", timeout_s)
        replay["exit_when_done"] = True
        graphs.append(build_graph(cfg, overrides={**overrides, "bag_replay": replay},
                                  processes=True, workdir=logs, nodes=["bag_replay"]))  # fmt: skip
        replay_process = graphs[1].processes["bag_replay"]
        deadline = time.monotonic() + 2 * timeout_s + (last_ns - setup.first_ns) * 1e-9
        cpu_before = wall_before = None
        while replay_process.poll() is None:  # bag_replay ends after the recording
            if time.monotonic() > deadline or not all(graphs[0].running().values()):
                raise RuntimeError(f"real-time demo did not complete (logs in {logs})")
            if cpu_before is None and _playing(graphs[1].logs["bag_replay"]):
                cpu_before, wall_before = _cpu_seconds(graphs), time.monotonic()
            time.sleep(0.02)
        cpu_after, wall_after = _cpu_seconds(graphs), time.monotonic()
        if replay_process.returncode != 0:
            raise RuntimeError(f"bag_replay ended with status {replay_process.returncode} "
                               f"(logs in {logs})")  # fmt: skip
    finally:
        for g in reversed(graphs):
            g.shutdown()
        watcher.destroy_node()
        rclpy.shutdown(context=context)
    graph = graphs[0]
    text = graph.logs["dmp_node"].read_text()
    found = _RATE_LINE.findall(text)
    if not found:
        refused = _REFUSED.findall(text)
        detail = f": the start was refused ({refused[-1]})" if refused else ""
        raise RuntimeError(
            f"dmp_node logged no control-loop statistics{detail} ({graph.logs['dmp_node']})"
        )
    cycles, rate, wall, p99, peak, late = found[-1]
    stats = {"cycles": int(cycles), "late_cycles": int(late), "rate_node_clock_hz": float(rate),
             "rate_wall_clock_hz": float(wall), "period_p99_s": float(p99) * 1e-3,
             "period_max_s": float(peak) * 1e-3}  # fmt: skip
    if cpu_before is not None and wall_after > wall_before:
        stats["cpu_share"] = {
            name: round((cpu_after[name] - cpu_before[name]) / (wall_after - wall_before), 3)
            for name in cpu_after
            if cpu_after.get(name) is not None and cpu_before.get(name) is not None
        }
    return stats, dmp, formulation_label(dmp)


_REFUSED = re.compile(r"scheduled start refused: (.*)")


def _playing(log) -> bool:
    """Whether bag_replay's log says it has begun playing (after the discovery wait)."""
    try:
        return "started playing" in log.read_text()
    except OSError:
        return False


def _cpu_seconds(graphs: list[ProcessGraph]) -> dict[str, float | None]:
    """Node name -> CPU seconds used by its process so far, over every graph."""
    used: dict[str, float | None] = {}
    for graph in graphs:
        used.update(graph.cpu_seconds())
    return used


#: A topic each node creates at the end of its constructor (docs/ros_graph.md): once the
#: ROS graph shows it, the node is running.
READY_TOPICS = {
    "skeleton_adapter": "human/hand", "dmp_node": "lwr/joint_trajectory",
    "lwr_driver": "lwr/ee_pose", "robot_recorder": "joint_states", "bag_replay": "/clock",
}  # fmt: skip


def _wait_for_nodes(observer, graph: ProcessGraph, cfg, timeout_s: float) -> None:
    """Wait (wall clock) until every node of ``graph`` shows its characteristic topic."""
    deadline = time.monotonic() + timeout_s
    wanted = {name: "/" + READY_TOPICS[cfg["nodes"][name]["executable"]].lstrip("/")
              for name in graph.commands}  # fmt: skip
    while time.monotonic() < deadline:
        if not all(graph.running().values()):
            raise RuntimeError(f"a node process ended while starting (logs in {graph.workdir})")
        ready = set()
        for name, namespace in observer.get_node_names_and_namespaces():
            if name not in wanted:
                continue
            topics = {t for t, _ in observer.get_publisher_names_and_types_by_node(name, namespace)}
            topics |= {
                t for t, _ in observer.get_subscriber_names_and_types_by_node(name, namespace)
            }
            if wanted[name] in topics:
                ready.add(name)
        if ready == set(wanted):
            time.sleep(0.5)  # and let the matching between them settle
            return
        time.sleep(0.1)
    raise RuntimeError(f"nodes did not start within {timeout_s:.0f} s (logs in {graph.workdir})")

