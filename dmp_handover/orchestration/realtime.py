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


#: Real-time demo: how long (s of the recording) past the receiver's onset dmp/start may be
#: asked again when it is refused (an input of a node on a loaded machine not fresh yet).
START_GRACE_S = 1.0


def run_processes(cfg, names, overrides, setup, demo_cfg, out_dir):
    """Real-time mode: one process per node, the recording played at its own speed.

    This process only watches ``/clock`` (to call ``dmp/start`` at the receiver's onset and to
    know when the recording is over); the control rate is read from dmp_node's log.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    from dmp_handover.nodes.bag_replay import bag_topics
    from dmp_handover.nodes.dmp_node import configured_dmp, formulation_label

    if not setup.has_skeleton:
        raise InputError(f"{setup.bag}: real-time mode needs the skeleton topic")
    dmp = configured_dmp(node_parameters("dmp_node", cfg["nodes"]["dmp_node"], False,
                                         overrides.get("dmp_node")))  # fmt: skip
    _topics, _first, last_ns = bag_topics(setup.bag)
    start_ns = (
        setup.first_ns + round(setup.receiver_onset_s * 1e9)
        if demo_cfg.get("start", "receiver_onset") == "receiver_onset" else None
    )  # fmt: skip
    context = Context()
    rclpy.init(context=context)
    watcher = Node("demo_watcher", context=context)
    now_ns = [0]
    watcher.create_subscription(Clock, "/clock", lambda m: now_ns.__setitem__(
        0, m.clock.sec * 1_000_000_000 + m.clock.nanosec), 10)  # fmt: skip
    client = watcher.create_client(Trigger, "dmp/start")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(watcher)
    logs = out_dir / "logs"
    # The replay starts last, once every other node is up: otherwise the start of the
    # recording would play to nodes still importing their libraries.
    graphs = [build_graph(cfg, overrides=overrides, processes=True, workdir=logs,
                          nodes=[n for n in names if n != "bag_replay"])]  # fmt: skip
    timeout_s = float(demo_cfg.get("discovery_timeout_s", 10.0)) + 50.0  # start-up, loaded CPUs
    future = None
    try:
        _wait_for_nodes(watcher, graphs[0], cfg, timeout_s)
        # the recording plays once every node on simulated time (and this watcher) has
        # matched /clock: a node discovered late would miss the start (on a loaded machine a
        # driver that had no clock yet at the receiver's onset had published no joint state)
        replay = dict(overrides.get("bag_replay", {}))
        replay["clock_subscribers"] = len([n for n in names if n != "bag_replay"]) + 1
        replay.setdefault("discovery_timeout_s", timeout_s)
        graphs.append(build_graph(cfg, overrides={**overrides, "bag_replay": replay},
                                  processes=True, workdir=logs, nodes=["bag_replay"]))  # fmt: skip
        deadline = time.monotonic() + timeout_s + (last_ns - setup.first_ns) * 1e-9
        started = start_ns is None
        refusal = ""
        while now_ns[0] < last_ns or not started:
            if time.monotonic() > deadline or not all(
                alive for g in graphs for alive in g.running().values()
            ):
                raise RuntimeError(f"real-time demo did not complete (logs in {logs})")
            executor.spin_once(timeout_sec=0.01)
            if started or now_ns[0] < start_ns:
                continue
            if future is None:
                future = client.call_async(Trigger.Request())
            elif future.done():
                reply = future.result()
                started, refusal, future = reply.success, reply.message, None
                # refused because an input is not fresh yet (a node of a loaded machine a
                # little late): ask again until START_GRACE_S of recording past the onset
                if not started and now_ns[0] > start_ns + START_GRACE_S * 1e9:
                    raise RuntimeError(f"dmp/start refused at the receiver's onset: {refusal}")
    finally:
        for g in reversed(graphs):
            g.shutdown()
        executor.shutdown()
        watcher.destroy_node()
        rclpy.shutdown(context=context)
    graph = graphs[0]
    found = _RATE_LINE.findall(graph.logs["dmp_node"].read_text())
    if not found:
        raise RuntimeError(f"dmp_node logged no control-loop statistics ({graph.logs['dmp_node']})")
    cycles, rate, wall, p99, peak, late = found[-1]
    stats = {"cycles": int(cycles), "late_cycles": int(late), "rate_node_clock_hz": float(rate),
             "rate_wall_clock_hz": float(wall), "period_p99_s": float(p99) * 1e-3,
             "period_max_s": float(peak) * 1e-3}  # fmt: skip
    return stats, dmp, formulation_label(dmp)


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

