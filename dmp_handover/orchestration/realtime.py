"""The real-time demo: one process per node over DDS, the recording at its own speed."""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dmp_handover.control.rate import parse_per_cycle_summary
from dmp_handover.errors import InputError
from dmp_handover.orchestration.config import node_parameters
from dmp_handover.orchestration.graph import build_graph
from dmp_handover.orchestration.processes import ProcessGraph, machine_cpu_seconds
from dmp_handover.recordings.contract import INFO_TOPIC, SKELETON_TOPIC

_RATE_LINE = re.compile(
    r"control loop: (?P<cycles>\d+) cycles at (?P<rate>[\d.]+) Hz \(node clock\), "
    r"(?P<wall>[\d.]+) per wall second, period p99 (?P<p99>[\d.]+) ms, max (?P<max>[\d.]+) ms, "
    r"(?P<late>\d+) late"
)


#: ``demo.realtime_clock`` values: the graph on the system clock (no ``/clock``; the replay
#: stamps the recording's headers with the system time they play at, as a live camera does)
#: or on the recording's ``/clock`` (``use_sim_time``, the replay as ``ros2 bag play --clock``).
REALTIME_CLOCKS = ("system", "recording")
#: The recording's topics the graph takes (the rest, the motion capture, is not played).
GRAPH_INPUTS = (SKELETON_TOPIC, INFO_TOPIC)
#: On the system clock: bag_replay is started holding the recording's start this far ahead
#: (s since the epoch, the year 2286); once it logs that it is ready (the nodes discovered), its
#: start is set :data:`START_LEAD_S` ahead, and dmp_node's start at the receiver's onset on it.
HOLD_START_AT_S = 1.0e10
#: How long after the replay is ready the recording's start plays (s): two parameter calls.
START_LEAD_S = 1.0
#: The driver's state period in real time (s): 100 Hz, the tool path read from it at the
#: exchange to under 0.1 mm (linear interpolation of a reach at 10 m/s^2: a dt^2 / 8).
STATE_PERIOD_S = 0.01


def run_processes(cfg, names, overrides, setup, demo_cfg, out_dir):
    """Real-time mode: one process per node, the recording played at its own speed.

    ``demo.realtime_clock`` (:data:`REALTIME_CLOCKS`): ``system`` (the default) runs every node
    on the system clock, as in a lab: ``bag_replay`` publishes no ``/clock``, plays only the
    graph's inputs (:data:`GRAPH_INPUTS`) with their header stamps moved to the system time
    they play at (``restamp``); it starts holding the recording's start
    (:data:`HOLD_START_AT_S`) and, once it logs that the nodes are discovered, gets its
    ``start_at_s`` :data:`START_LEAD_S` ahead through its parameter service. ``recording`` runs
    them on the recording's ``/clock`` (every control period). The driver cycles at the
    control period and publishes its state every :data:`STATE_PERIOD_S`.

    With ``start: receiver_onset`` dmp_node gets the receiver's onset as its ``start_time_s``
    (the motion starts at the first control cycle at or after it, on the node's own clock, as
    the deterministic demo's ``dmp/start`` at that step does): on the system clock it is set
    (parameter service) with the replay's start, before the recording plays. With ``auto`` its
    onset detection starts it. This process only waits for the nodes to come up, then for
    ``bag_replay`` to end after the recording; it takes no ``/clock`` (a callback per control
    period for nothing). The control rate is read from dmp_node's log, the recording's time on
    the nodes' clock from bag_replay's (``stats["time_origin_ns"]``: where the recording's first
    message is on the nodes' clock).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from dmp_handover.nodes.bag_replay import bag_topics
    from dmp_handover.nodes.dmp_node import configured_dmp, formulation_label

    if not setup.has_skeleton:
        raise InputError(f"{setup.bag}: real-time mode needs the skeleton topic")
    clock = demo_cfg.get("realtime_clock", "system")  # checked by run_demo
    on_system_clock = clock == "system"
    if on_system_clock:
        cfg = {**cfg, "use_sim_time": False}
    overrides = {name: dict(values) for name, values in overrides.items()}
    # The mock FRI cycle at the control period (its tool path is the same as at 1 ms to
    # 0.01 mm: exact integration), its state at STATE_PERIOD_S: dmp_node closes no loop on
    # the joint states (it watches their freshness), and each one costs dmp_node and the
    # recorder a wake-up
    overrides.setdefault("lwr_driver", {}).update(
        cycle_period=float(demo_cfg.get("clock_step_s", 0.002)), state_period=STATE_PERIOD_S)
    onset = demo_cfg.get("start", "receiver_onset") == "receiver_onset"
    if onset and not on_system_clock:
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
        replay = dict(overrides.get("bag_replay", {}))
        replay.setdefault("discovery_timeout_s", timeout_s)
        replay["exit_when_done"] = True
        if on_system_clock:
            replay.update(publish_clock=False, restamp=True, start_at_s=HOLD_START_AT_S,
                          topics=[t for t in GRAPH_INPUTS if t in _topics], delay_s=0.0,
                          clock_subscribers=0)  # fmt: skip
        else:
            # the recording plays once every node on simulated time has matched /clock: a
            # node discovered late would miss the start (on a loaded machine a driver that had
            # no clock yet at the receiver's onset had published no joint state)
            replay["clock_subscribers"] = len([n for n in names if n != "bag_replay"])
        graphs.append(build_graph(cfg, overrides={**overrides, "bag_replay": replay},
                                  processes=True, workdir=logs, nodes=["bag_replay"]))  # fmt: skip
        replay_process = graphs[1].processes["bag_replay"]
        deadline = time.monotonic() + 2 * timeout_s + (last_ns - setup.first_ns) * 1e-9
        usage_before = playing_at_s = None
        while replay_process.poll() is None:  # bag_replay ends after the recording
            if time.monotonic() > deadline or not all(graphs[0].running().values()):
                raise RuntimeError(f"real-time demo did not complete (logs in {logs})")
            if playing_at_s is None and _playing(graphs[1].logs["bag_replay"]):
                playing_at_s = time.time()
                if on_system_clock:  # ready: the start, and dmp_node's on the same clock
                    playing_at_s += START_LEAD_S
                    _set_parameter(watcher, "bag_replay", "start_at_s", playing_at_s)
                    if onset:
                        _set_parameter(watcher, "dmp_node", "start_time_s", playing_at_s
                                       + (setup.receiver_onset_ns - setup.first_ns) * 1e-9)
            if usage_before is None and playing_at_s is not None and time.time() >= playing_at_s:
                usage_before = _usage(graphs)
            time.sleep(0.02)
        usage_after = _usage(graphs)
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
             "period_max_s": float(peak) * 1e-3, "clock": clock}  # fmt: skip
    per_cycle = parse_per_cycle_summary(
        next(line for line in reversed(text.splitlines()) if "control loop: " in line))
    if per_cycle:
        stats["dmp_cpu_per_cycle_us"] = per_cycle
    if on_system_clock:
        stats["time_origin_ns"] = replay_time_origin_ns(graphs[1].logs["bag_replay"],
                                                        setup.first_ns)  # fmt: skip
    if usage_before is not None and usage_after["wall"] > usage_before["wall"]:
        wall = usage_after["wall"] - usage_before["wall"]
        for key, kind in (("cpu_share", "cpu"), ("cpu_wait_share", "wait"),
                          ("machine_share", "machine")):  # fmt: skip
            if usage_before[kind] is not None and usage_after[kind] is not None:
                stats[key] = _shares(usage_before[kind], usage_after[kind], wall)
    return stats, dmp, formulation_label(dmp)


_STARTED = re.compile(r"started playing .*recording time (?P<rec>[\d.]+) s plays at system time "
                      r"(?P<sys>[\d.]+) s")  # fmt: skip


def replay_time_origin_ns(log: Path, first_ns: int) -> int:
    """Where the recording's first message (log time ``first_ns``) is on the system clock, from
    bag_replay's log (its last "started playing" line: the start it played at).

    Raises
    ------
    RuntimeError
        If the log has no such line.
    """
    found = list(_STARTED.finditer(log.read_text()))  # the last: the start it played at
    if not found:
        raise RuntimeError(f"bag_replay logged no start of playing ({log})")
    recording_ns, system_ns = (_ns(found[-1][k]) for k in ("rec", "sys"))
    return system_ns - (recording_ns - first_ns)


def _ns(seconds: str) -> int:
    """A logged time with 9 decimals as integer ns (no float rounding)."""
    whole, _, fraction = seconds.partition(".")
    return int(whole) * 1_000_000_000 + int((fraction + "000000000")[:9])


def _set_parameter(node, target: str, name: str, value: float, timeout_s: float = 10.0) -> None:
    """Set ``target``'s parameter ``name`` through its parameter services (rclpy's
    ``AsyncParameterClient``), or raise."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, target)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise RuntimeError(f"{target}: no parameter services within {timeout_s:g} s")
        future = client.set_parameters([Parameter(name, Parameter.Type.DOUBLE, float(value))])
        executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        result = future.result()
        if result is None:
            raise RuntimeError(f"{target}: setting {name} timed out after {timeout_s:g} s")
        if not result.results[0].successful:
            raise RuntimeError(f"{target}: {name} refused: {result.results[0].reason}")
    finally:
        executor.remove_node(node)
        executor.shutdown()


_REFUSED = re.compile(r"scheduled start refused: (.*)")


def _playing(log) -> bool:
    """Whether bag_replay's log says it has begun playing (after the discovery wait)."""
    try:
        return "started playing" in log.read_text()
    except OSError:
        return False


def _shares(before: Mapping[str, float | None], after: Mapping[str, float | None],
            wall_s: float) -> dict[str, float]:  # fmt: skip
    """Per key, the time counted between ``before`` and ``after`` as a share of ``wall_s``
    (cores): keys with a value on both sides."""
    return {name: round((after[name] - before[name]) / wall_s, 3) for name in after
            if after.get(name) is not None and before.get(name) is not None}  # fmt: skip


def _usage(graphs: list[ProcessGraph]) -> dict[str, Any]:
    """The graph's usage so far: each node process's CPU seconds (``cpu``) and its threads'
    seconds waiting for a CPU (``wait``), the machine's CPU seconds by kind (``machine``,
    :func:`machine_cpu_seconds`) and the monotonic clock (``wall``)."""
    cpu: dict[str, float | None] = {}
    wait: dict[str, float | None] = {}
    for graph in graphs:
        cpu.update(graph.cpu_seconds())
        wait.update(graph.wait_seconds())
    return {"cpu": cpu, "wait": wait, "machine": machine_cpu_seconds(), "wall": time.monotonic()}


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

