#!/usr/bin/env python3
"""Soak of dmp_node at 500 Hz on the wall clock with a moving goal (issue 8).

    python tools/soak.py                  # 10 minutes
    python tools/soak.py --seconds 60

``lwr_driver`` and ``dmp_node`` run as their own processes (the installed console scripts,
as ``ros2 run`` starts them), on the wall clock, with the parameters of ``config/`` and in a
namespace of their own (``/soak_<pid>``: nothing else on the ROS domain can cross-talk). This
process publishes the partner's hand on ``human/hand`` at 100 Hz moving along a slow
figure-eight through the handover region, calls ``dmp/start``, checks every joint setpoint with
``tools/stress.py``'s ``SetpointMonitor`` (robot model and ``config/safety.yaml``) and samples
dmp_node's resident memory every second. At the end both nodes get SIGINT.

What a user relies on, and what is checked:

- every setpoint within the limits (violations: must be 0);
- no stall and no late-cycle burst. A cycle is *late* when its period (from the setpoint
  stamps, dmp_node's own clock) is longer than 5 nominal periods (10 ms: there dmp_node clamps
  its dt and the motion runs slower than real time). A *stall* is one period longer than
  ``joint_state_timeout_s`` (0.2 s, config/dmp_node.yaml): the loop then finds its inputs stale
  and stops the arm. A *burst* is a run of consecutive late cycles lasting longer than
  ``goal_timeout_s`` (0.5 s): the loop under 100 Hz for as long as the node itself waits for a
  silent hand before it gives up, a hesitation the partner sees. Single late cycles, a few in a
  row, are scheduling noise on a shared machine: they slow the motion, the limits hold per
  setpoint. So: no stall, no burst, and the node never went ``HOLDING`` (its log);
- memory does not grow: the resident set size after a 10 s warm-up, and its growth since
  (under ``--max-growth-mb``, 5 MB: the node's only growing buffers, the rate statistics, are
  capped at 100 000 periods, ~3 MB).

The two nodes run at ``nice -10`` when this process may raise priorities (as a control loop
runs above the desktop's work on a robot's computer; ros2_control uses real-time scheduling),
so that on a shared machine the kernel gives them the CPU they need; otherwise at the default
priority, and the report says which.

Reported, not judged (timing is for benchmarks, and on a shared machine the kernel decides):
the fraction of late cycles, the period percentiles, the CPU each node used, how far the
setpoints led the measured posture. On a machine of its own dmp_node holds 500 Hz with no
late cycle; under contention for the two cores some cycles are late but no burst forms.

Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

PERIOD_S = 0.002  # dmp_node's default rate, 500 Hz
LATE_PERIODS = 5.0  # dmp_node.MAX_LATE_PERIODS: beyond it the node clamps its dt
HAND_RATE_HZ = 100.0
#: The moving goal: a figure-eight (lwr_base, m) through the handover region, 8 s per loop
#: (peak hand speed 2 pi 0.2 / 8 ~ 0.16 m/s along y).
CENTRE = np.array([0.5, 0.0, -0.3])
AMPLITUDE = np.array([0.08, 0.2, 0.08])
LOOP_S = 8.0
WARM_UP_S = 10.0
STALL_S = 0.2  # dmp_node's joint_state_timeout_s (config/dmp_node.yaml)
BURST_S = 0.5  # dmp_node's goal_timeout_s (config/dmp_node.yaml)
NICENESS = -10


def _load_stress():
    name = "dmp_handover_stress"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("stress.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def hand_at(t: float) -> np.ndarray:
    """The partner's hand at time ``t`` (s) of the soak."""
    w = 2.0 * math.pi * t / LOOP_S
    return CENTRE + AMPLITUDE * np.array([math.sin(2.0 * w), math.sin(w), math.cos(w) - 1.0])


@dataclass
class SoakReport:
    """What :func:`run_soak` measured."""

    seconds: float
    monitor: dict[str, Any] = field(default_factory=dict)
    setpoints: int = 0
    periods_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (t s, MB)
    node_cycles: int | None = None
    cpu_fraction: dict[str, float] = field(default_factory=dict)  # of one core, per node
    exit_codes: dict[str, int] = field(default_factory=dict)
    tracebacks: int = 0
    held: int = 0  # times dmp_node logged "holding:"
    niceness: int = 0  # of the node processes
    max_growth_mb: float = 5.0

    @property
    def late(self) -> np.ndarray:
        return self.periods_s > LATE_PERIODS * PERIOD_S

    @property
    def late_fraction(self) -> float:
        return float(self.late.mean()) if self.late.size else 0.0

    @property
    def longest_burst(self) -> tuple[int, float]:
        """The longest run of consecutive late cycles: (cycles, seconds)."""
        longest, run, run_s = (0, 0.0), 0, 0.0
        for late, period in zip(self.late, self.periods_s, strict=True):
            run, run_s = (run + 1, run_s + period) if late else (0, 0.0)
            longest = max(longest, (run, run_s), key=lambda r: r[1])
        return longest

    @property
    def rss_growth_mb(self) -> float:
        """Largest RSS after the warm-up minus the RSS at its end."""
        after = [mb for t, mb in self.rss_mb if t >= WARM_UP_S]
        return max(after) - after[0] if after else 0.0

    @property
    def ok(self) -> bool:
        m = self.monitor
        return (
            self.setpoints > 0
            and m.get("violations", 1) == 0
            and self.longest_burst[1] <= BURST_S
            and (self.periods_s.max() if self.periods_s.size else 0.0) <= STALL_S
            and self.held == 0
            and self.rss_growth_mb < self.max_growth_mb
            and all(code == 0 for code in self.exit_codes.values())
            and self.tracebacks == 0
        )

    def table(self) -> str:
        p = self.periods_s if self.periods_s.size else np.zeros(1)
        m = self.monitor
        after = [mb for t, mb in self.rss_mb if t >= WARM_UP_S]
        rows = [
            f"dmp_handover soak: {self.seconds:.0f} s at 500 Hz (wall clock), moving goal, "
            f"nodes at nice {self.niceness}",
            f"  setpoints checked            {m.get('checked', 0)}"
            + (f" (dmp_node counted {self.node_cycles} cycles since its last start)"
               if self.node_cycles else ""),
            f"  limit violations             {m.get('violations', 0)}",
            f"  setpoint lead over the robot {m.get('peak_gap_periods', 0.0):.1f} periods of "
            "full speed (transport and driver lag)",
            f"  period p50 / p99 / max       {np.percentile(p, 50) * 1e3:.2f} / "
            f"{np.percentile(p, 99) * 1e3:.2f} / {p.max() * 1e3:.1f} ms",
            f"  late cycles (> {LATE_PERIODS * PERIOD_S * 1e3:.0f} ms)       "
            f"{int(self.late.sum())} ({self.late_fraction * 100:.3f} %)",
            f"  longest run of late cycles   {self.longest_burst[0]} cycles, "
            f"{self.longest_burst[1] * 1e3:.0f} ms (a burst: > {BURST_S * 1e3:.0f} ms; a "
            f"stall: one period > {STALL_S * 1e3:.0f} ms)",
            f"  dmp_node went HOLDING        {self.held} times",
            f"  dmp_node RSS                 {after[0] if after else 0:.1f} MB after "
            f"{WARM_UP_S:.0f} s, growth {self.rss_growth_mb:.2f} MB (limit "
            f"{self.max_growth_mb:.0f} MB)",
            "  CPU (share of one core)      " + ", ".join(
                f"{name} {share * 100:.0f} %" for name, share in self.cpu_fraction.items()),
            f"  exit codes after SIGINT      {self.exit_codes}, tracebacks {self.tracebacks}",
            f"  peak ratio to the limits     {m.get('peak_ratio', {})}",
        ]
        rows += [f"  ! {text}" for text in m.get("messages", [])[:10]]
        rows.append("RESULT: " + ("PASS" if self.ok else "FAIL"))
        return "\n".join(rows)


def _rss_mb(pid: int) -> float | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    match = re.search(r"^VmRSS:\s+(\d+) kB", status, flags=re.MULTILINE)
    return int(match.group(1)) / 1024.0 if match else None


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far (s)."""
    try:
        fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")


def _can_renice() -> bool:
    """Whether ``nice -n NICENESS`` takes effect here (root, or CAP_SYS_NICE)."""
    import subprocess

    nice = shutil.which("nice")
    if nice is None:
        return False
    done = subprocess.run([nice, "-n", str(NICENESS), nice], capture_output=True, text=True)
    return done.returncode == 0 and done.stdout.strip() == str(NICENESS)


def _commands(namespace: str, workdir: Path, niceness: int) -> dict[str, list[str]]:
    """The two nodes as ``ros2 run`` would start them, parameters from config/, wall clock."""
    import yaml

    from dmp_handover.orchestration import executable_path, load_graph_config, node_parameters

    cfg = load_graph_config()
    overrides = {"lwr_driver": {"use_sim_time": False},
                 "dmp_node": {"use_sim_time": False, "auto_start": False}}  # fmt: skip
    commands = {}
    for name, extra in overrides.items():
        params = node_parameters(name, cfg["nodes"][name], False, extra)
        path = workdir / f"{name}.params.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
        prefix = [str(shutil.which("nice")), "-n", str(niceness)] if niceness else []
        commands[name] = [*prefix, str(executable_path(cfg["nodes"][name]["executable"])),
                          "--ros-args", "-r", f"__ns:={namespace}", "--params-file", str(path)]
    return commands


def run_soak(seconds: float = 600.0, start_timeout_s: float = 60.0,
             progress: bool = False) -> SoakReport:  # fmt: skip
    """Run the soak for ``seconds`` (after start-up) and return the report."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    from dmp_handover.orchestration import ProcessGraph

    stress = _load_stress()
    report = SoakReport(seconds=seconds)
    # Between processes the measured posture arrives after the transport's and the starved
    # driver's latency: how far the setpoints lead it is reported, not judged (the jump check
    # is the deterministic tests' and the stress script's).
    # A restart (after a HOLD, which fails the soak anyway) is matched within 2 mrad of the
    # states this process measured: about half a period at full speed (A1: 3.8 mrad per 2 ms),
    # more than the driver moves between two of its 1 ms states.
    monitor = stress.make_monitor(rebase_tolerance=2e-3)
    monitor._gap = np.full(7, np.inf)
    namespace = f"/soak_{os.getpid()}"
    stamps: list[int] = []
    with tempfile.TemporaryDirectory(prefix="dmp_soak_") as tmp:
        workdir = Path(tmp)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        report.niceness = NICENESS if _can_renice() else 0
        graph = ProcessGraph(_commands(namespace, workdir, report.niceness), workdir, env)
        context = Context()
        rclpy.init(context=context)
        node = Node("soak", namespace=namespace, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        # Each setpoint is checked once a joint state stamped at or after it has arrived:
        # a starved checker takes its two queues in its own order, and a restart must be
        # matched with the state the node started from.
        pending: deque[tuple[int, list[float], list[float]]] = deque()
        latest = [-1]

        def check_pending(upto_ns: float) -> None:
            while pending and pending[0][0] <= upto_ns:
                stamp_ns, positions, velocities = pending.popleft()
                monitor.check(positions, velocities, stamp_ns)

        def on_setpoint(msg: JointTrajectory) -> None:
            point = msg.points[0]
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            pending.append((stamp_ns, list(point.positions), list(point.velocities)))
            stamps.append(stamp_ns)
            check_pending(latest[0])

        def on_joint_state(msg: JointState) -> None:
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if monitor.measured(msg.name, msg.position, stamp_ns):
                latest[0] = max(latest[0], stamp_ns)
                check_pending(latest[0])

        try:
            # deep queues: a starved checker falls behind (by up to 20 s) but misses nothing
            node.create_subscription(JointTrajectory, "lwr/joint_trajectory", on_setpoint,
                                     10_000)  # fmt: skip
            node.create_subscription(JointState, "joint_states", on_joint_state, 10_000)
            hand_pub = node.create_publisher(PoseStamped, "human/hand", 10)
            started = time.monotonic()

            def publish_hand() -> None:
                msg = PoseStamped()
                msg.header.frame_id = "lwr_base"
                msg.header.stamp = node.get_clock().now().to_msg()
                x, y, z = (float(v) for v in hand_at(time.monotonic() - started))
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
                msg.pose.orientation.w = 1.0
                hand_pub.publish(msg)

            node.create_timer(1.0 / HAND_RATE_HZ, publish_hand)
            client = node.create_client(Trigger, "dmp/start")
            deadline = time.monotonic() + start_timeout_s
            while not client.service_is_ready() or hand_pub.get_subscription_count() == 0 or \
                    not monitor._measured:
                if time.monotonic() > deadline or not all(graph.running().values()):
                    raise RuntimeError(f"the nodes did not start (logs in {workdir})")
                executor.spin_once(timeout_sec=0.05)
            while True:  # until dmp_node too has the hand and the joint states
                future = client.call_async(Trigger.Request())
                executor.spin_until_future_complete(future, timeout_sec=10.0)
                if future.done() and future.result().success:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"dmp/start refused: {future.result()}")
                end = time.monotonic() + 0.2
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.01)
            pid = graph.processes["dmp_node"].pid
            cpu_start = {n: _cpu_s(p.pid) for n, p in graph.processes.items()}
            soak_start = time.monotonic()
            next_sample = soak_start
            last_print = soak_start
            while (now := time.monotonic()) < soak_start + seconds:
                if not all(graph.running().values()):
                    raise RuntimeError(f"a node process ended (logs in {workdir})")
                if now >= next_sample:
                    rss = _rss_mb(pid)
                    if rss is not None:
                        report.rss_mb.append((now - soak_start, rss))
                    next_sample += 1.0
                if progress and now - last_print > 10.0:
                    last_print = now
                    print(f"  {now - soak_start:.0f} s: {monitor.checked} setpoints, "
                          f"{monitor.violations} violations", flush=True)  # fmt: skip
                executor.spin_once(timeout_sec=0.01)
            elapsed = time.monotonic() - soak_start
            for name, process in graph.processes.items():
                used, before = _cpu_s(process.pid), cpu_start[name]
                if used is not None and before is not None:
                    report.cpu_fraction[name] = (used - before) / elapsed
        finally:
            report.exit_codes = graph.shutdown()
            # what the nodes sent before they ended, still queued here, is checked too
            received, quiet_until = len(stamps), time.monotonic() + 0.3
            while time.monotonic() < quiet_until:
                executor.spin_once(timeout_sec=0.05)
                if len(stamps) > received:
                    received, quiet_until = len(stamps), time.monotonic() + 0.3
            check_pending(math.inf)
            executor.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=context)
            logs = {name: path.read_text() for name, path in graph.logs.items()}
    report.monitor = monitor.summary()
    report.setpoints = len(stamps)
    report.periods_s = np.diff(np.array(stamps, dtype=np.int64)) * 1e-9
    report.tracebacks = sum(text.count("Traceback") for text in logs.values())
    found = re.findall(r"control loop: (\d+) cycles", logs.get("dmp_node", ""))
    report.node_cycles = int(found[-1]) if found else None
    report.held = logs.get("dmp_node", "").count("holding:")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="duration (default 600)")
    parser.add_argument("--max-growth-mb", type=float, default=5.0,
                        help="resident memory growth allowed after the warm-up (default 5)")
    args = parser.parse_args(argv)
    report = run_soak(args.seconds, progress=True)
    report.max_growth_mb = args.max_growth_mb
    print(report.table())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
