#!/usr/bin/env python3
"""Soak of dmp_node at 500 Hz on the wall clock with a moving goal.

    python tools/soak.py                  # 10 minutes
    python tools/soak.py --seconds 60

``lwr_driver`` and ``dmp_node`` run as their own processes (the installed console scripts,
as ``ros2 run`` starts them), on the wall clock, with the parameters of ``config/`` (the
driver's cycle at dmp_node's 2 ms, ``SOAK_DRIVER_PERIOD_S``) and in a
namespace of their own (``/soak_<pid>``: nothing else on the ROS domain can cross-talk). This
process publishes the partner's hand on ``human/hand`` at 100 Hz moving along a slow
figure-eight through the handover region, calls ``dmp/start``, checks every joint setpoint with
``dmp_handover.testing.stress.SetpointMonitor`` (robot model and ``config/safety.yaml``) and samples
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
  setpoint. So: no stall, no burst, and the node never went ``HOLDING`` (its log). Except
  when the machine stalls: a stall during which this checker's own 10 ms loop stopped too
  (a gap of at least 0.1 s, with almost no CPU time of its own, overlapping it: the virtual
  machine or the kernel stopped every process) is the machine's, not the node's. It is
  reported, not failed; what is judged then is the node's reaction: it may go ``HOLDING``
  once per such stall (its inputs went stale), and must resume by itself, every setpoint
  within the limits;
- memory does not grow: the resident set size after a 10 s warm-up, and its growth since
  (under ``--max-growth-mb``, 5 MB: the node's only growing buffers, the rate statistics, are
  capped at 100 000 periods, ~3 MB).

The two nodes run at ``nice -10`` when this process may raise priorities (as a control loop
runs above the desktop's work on a robot's computer; ros2_control uses real-time scheduling),
so that on a shared machine the kernel gives them the CPU they need; otherwise at the default
priority, and the report says which.

The first and the last two checks are *safety* (they hold on any machine: with a hold, the
setpoints must go on until the end, the node resuming by itself); stalls, bursts and holds are
*timing*, which a machine of its own gives and a loaded one may not: ``--safety-only`` reports
them without judging them (what ``test/test_soak.py`` asserts in the test suite).

Reported, not judged (timing is for benchmarks, and on a shared machine the kernel decides):
the fraction of late cycles, the period percentiles, the CPU each node used, how far the
setpoints led the measured posture. On a machine of its own dmp_node holds 500 Hz with no
late cycle; under contention for the two cores some cycles are late but no burst forms.

Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import sys
import tempfile
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

PERIOD_S = 0.002  # dmp_node's default rate, 500 Hz
LATE_PERIODS = 5.0  # this report's late cycle (dmp_node counts its own at control.LATE_PERIODS)
HAND_RATE_HZ = 100.0
#: The moving goal: a figure-eight (lwr_base, m) through the handover region, 8 s per loop
#: (peak hand speed 2 pi 0.2 / 8 ~ 0.16 m/s along y).
CENTRE = np.array([0.5, 0.0, -0.3])
AMPLITUDE = np.array([0.08, 0.2, 0.08])
LOOP_S = 8.0
WARM_UP_S = 10.0
STALL_S = 0.2  # dmp_node's joint_state_timeout_s (config/dmp_node.yaml)
#: A gap of this checker's own 10 ms loop at least this long, in which it used under a fifth
#: of the time in CPU, overlapping a stall by at least as much, makes the stall the machine's
#: (every process stopped), not the node's.
MACHINE_GAP_S = 0.1
BURST_S = 0.5  # dmp_node's goal_timeout_s (config/dmp_node.yaml)
NICENESS = -10
#: The driver's cycle in the soak: dmp_node's period (its FRI default, 1 ms, doubles the joint
#: states dmp_node and this checker take for nothing dmp_node uses; on a 2-core machine the
#: driver's 1 kHz then took the cycles dmp_node's 500 Hz needs: 18-31 % of its setpoints sent)
SOAK_DRIVER_PERIOD_S = 0.002


def _load_stress():
    from dmp_handover.testing import stress

    return stress


def hand_at(t: float) -> np.ndarray:
    """The partner's hand at time ``t`` (s) of the soak."""
    w = 2.0 * math.pi * t / LOOP_S
    return CENTRE + AMPLITUDE * np.array([math.sin(2.0 * w), math.sin(w), math.cos(w) - 1.0])


@dataclass
class SoakReport:
    """What :func:`run_soak` measured."""

    seconds: float
    monitor: dict[str, Any] = field(default_factory=dict)
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (t s, MB)
    node_cycles: int | None = None
    cpu_fraction: dict[str, float] = field(default_factory=dict)  # of one core, per node
    exit_codes: dict[str, int] = field(default_factory=dict)
    tracebacks: int = 0
    held: int = 0  # times dmp_node logged "holding:"
    #: this process's own scheduling gaps longer than MACHINE_GAP_S: (start, end) ns, wall clock
    harness_gaps_ns: list[tuple[int, int]] = field(default_factory=list)
    #: stamps of the setpoints received, in arrival order
    stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_ns: int = 0  # wall clock when the soak ended (before SIGINT)
    lost_in_transport: int = 0  # setpoints DDS reported lost to this checker
    judge_timing: bool = True  # False: stalls and bursts reported, not judged
    niceness: int = 0  # of the node processes
    max_growth_mb: float = 5.0

    @property
    def setpoints(self) -> int:
        """Setpoints received."""
        return len(self.stamps_ns)

    @property
    def periods_s(self) -> np.ndarray:
        """The periods between consecutive setpoints (s, dmp_node's clock)."""
        return np.diff(self.stamps_ns) * 1e-9

    @property
    def machine_stalled(self) -> np.ndarray:
        """Per period: longer than STALL_S while this process was not running either.

        Such a period is the machine's (the virtual machine or the kernel stopped every
        process: the checker's own loop, which runs every 10 ms, shows a gap of its own over
        it), not the node's. What is judged there is the node's reaction: brake, hold, resume.
        """
        long = self.periods_s > STALL_S
        if not long.any() or not self.harness_gaps_ns:
            return np.zeros_like(long)
        starts, ends = self.stamps_ns[:-1], self.stamps_ns[1:]
        out = np.zeros_like(long)
        for k in np.flatnonzero(long):
            out[k] = any(
                min(ends[k], b) - max(starts[k], a) >= MACHINE_GAP_S * 1e9
                for a, b in self.harness_gaps_ns
            )
        return out

    @property
    def machine_stalls(self) -> int:
        return int(self.machine_stalled.sum())

    @property
    def node_stalls(self) -> int:
        """Periods longer than STALL_S that are not the machine's."""
        return int(((self.periods_s > STALL_S) & ~self.machine_stalled).sum())

    @property
    def late(self) -> np.ndarray:
        """Per period: late (longer than 5 nominal periods) and not a machine stall."""
        return (self.periods_s > LATE_PERIODS * PERIOD_S) & ~self.machine_stalled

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
    def safe(self) -> bool:
        """What holds on any machine: every setpoint within the limits, the loop running to the
        end, memory bounded, clean exits."""
        m = self.monitor
        return (
            self.setpoints > 0
            and m.get("violations", 1) == 0
            and self.ran_to_the_end
            and self.rss_growth_mb < self.max_growth_mb
            and all(code == 0 for code in self.exit_codes.values())
            and self.tracebacks == 0
        )

    @property
    def ran_to_the_end(self) -> bool:
        """The setpoints went on until the end (within goal_timeout_s): after any hold the
        node resumed by itself."""
        return bool(self.stamps_ns.size) and self.end_ns - int(self.stamps_ns[-1]) <= BURST_S * 1e9

    @property
    def timely(self) -> bool:
        """What a machine of its own should also give: no stall and no late-cycle burst of the
        node (the machine's own stalls excepted), no hold but one per machine stall."""
        return (
            self.longest_burst[1] <= BURST_S
            and self.node_stalls == 0
            and self.held <= self.machine_stalls
        )

    @property
    def conclusive(self) -> bool:
        """No setpoint was lost on its way to this checker (else the continuity across the
        loss is unknown, and a loss looks like a jump)."""
        return self.lost_in_transport == 0

    @property
    def ok(self) -> bool:
        return self.conclusive and self.safe and (self.timely or not self.judge_timing)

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
            f"  limit violations             {m.get('violations', 0)}"
            + ("" if self.conclusive else f" (inconclusive: {self.lost_in_transport} setpoints "
               "lost in transport to this checker)"),
            f"  setpoint lead over the robot {m.get('peak_gap_periods', 0.0):.1f} periods of "
            "full speed (transport and driver lag)",
            f"  period p50 / p99 / max       {np.percentile(p, 50) * 1e3:.2f} / "
            f"{np.percentile(p, 99) * 1e3:.2f} / {p.max() * 1e3:.1f} ms",
            f"  late cycles (> {LATE_PERIODS * PERIOD_S * 1e3:.0f} ms)       "
            f"{int(self.late.sum())} ({self.late_fraction * 100:.3f} %)",
            f"  longest run of late cycles   {self.longest_burst[0]} cycles, "
            f"{self.longest_burst[1] * 1e3:.0f} ms (a burst: > {BURST_S * 1e3:.0f} ms; a "
            f"stall: one period > {STALL_S * 1e3:.0f} ms)",
            f"  stalls (one period > {STALL_S * 1e3:.0f} ms)   {self.node_stalls} of the node, "
            f"{self.machine_stalls} of the machine (this process stalled too: "
            f"{len(self.harness_gaps_ns)} gaps > {MACHINE_GAP_S * 1e3:.0f} ms)",
            f"  dmp_node went HOLDING        {self.held} times (allowed: once per machine "
            "stall, resuming by itself)",
            f"  dmp_node RSS                 {after[0] if after else 0:.1f} MB after "
            f"{WARM_UP_S:.0f} s, growth {self.rss_growth_mb:.2f} MB (limit "
            f"{self.max_growth_mb:.0f} MB)",
            "  CPU (share of one core)      " + ", ".join(
                f"{name} {share * 100:.0f} %" for name, share in self.cpu_fraction.items()),
            f"  exit codes after SIGINT      {self.exit_codes}, tracebacks {self.tracebacks}",
            f"  peak ratio to the limits     {m.get('peak_ratio', {})}",
        ]
        rows += [f"  ! {text}" for text in m.get("messages", [])[:10]]
        rows.append(
            f"  safety {'PASS' if self.safe else 'FAIL'}, timing "
            f"{'PASS' if self.timely else 'FAIL'}"
            + ("" if self.judge_timing else " (reported, not judged: --safety-only)")
        )
        rows.append("RESULT: " + ("PASS" if self.ok else "FAIL"))
        return "\n".join(rows)


def _rss_mb(pid: int) -> float | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    match = re.search(r"^VmRSS:\s+(\d+) kB", status, flags=re.MULTILINE)
    return int(match.group(1)) / 1024.0 if match else None


def _commands(namespace: str, workdir: Path, niceness: int) -> dict[str, list[str]]:
    """The two nodes as ``ros2 run`` would start them, parameters from config/, wall clock."""
    import yaml

    from dmp_handover.orchestration import executable_path, load_graph_config, node_parameters

    cfg = load_graph_config()
    overrides = {"lwr_driver": {"use_sim_time": False, "cycle_period": SOAK_DRIVER_PERIOD_S},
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
    from geometry_msgs.msg import PoseStamped
    from rclpy.event_handler import SubscriptionEventCallbacks
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from dmp_handover.orchestration import ProcessGraph
    from dmp_handover.orchestration.processes import can_renice, process_cpu_seconds
    from dmp_handover.testing.harness import ProcessHarness, stamp_ns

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
    setpoint_stamps: list[int] = []
    with tempfile.TemporaryDirectory(prefix="dmp_soak_") as tmp:
        workdir = Path(tmp)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        report.niceness = NICENESS if can_renice(NICENESS) else 0
        harness = ProcessHarness(
            ProcessGraph(_commands(namespace, workdir, report.niceness), workdir, env), namespace
        )
        graph, node = harness.processes, harness.probe
        # The callbacks only store (a starved checker that checked as it went fell more than
        # its queues' 20 s behind and lost setpoints in transport, which then looked like
        # jumps); every setpoint is checked after the run, in stamp order, once the joint
        # states stamped up to it are measured: a restart is matched with the state the node
        # started from whatever order the two queues were taken in.
        joint_names = list(stress.JOINT_NAMES)
        setpoint_values = array("d")  # 14 per setpoint: positions, velocities
        state_stamps: list[int] = []
        state_values = array("d")  # 7 per state
        lost = [0]

        def on_setpoint(msg: JointTrajectory) -> None:
            point = msg.points[0]
            if len(point.positions) != 7 or len(point.velocities) not in (0, 7):
                setpoint_values.extend([math.nan] * 14)  # malformed: checked as such
            else:
                setpoint_values.extend(point.positions)
                setpoint_values.extend(point.velocities if len(point.velocities) else
                                       [math.nan] * 7)  # fmt: skip
            setpoint_stamps.append(stamp_ns(msg.header.stamp))

        def on_joint_state(msg: JointState) -> None:
            if list(msg.name) == joint_names and len(msg.position) == 7:
                state_values.extend(msg.position)
                state_stamps.append(stamp_ns(msg.header.stamp))

        def on_lost(info) -> None:  # rclpy QoSMessageLostInfo
            lost[0] = int(info.total_count)

        def check_all() -> None:
            states = np.frombuffer(state_values, dtype=float).reshape(-1, 7)
            values = np.frombuffer(setpoint_values, dtype=float).reshape(-1, 14)
            state_order = np.argsort(np.asarray(state_stamps, dtype=np.int64), kind="stable")
            point_order = np.argsort(np.asarray(setpoint_stamps, dtype=np.int64), kind="stable")
            def check(j: int) -> None:
                velocities = values[j, 7:] if np.all(np.isfinite(values[j, 7:])) else ()
                monitor.check(values[j, :7], velocities, setpoint_stamps[j])

            k = 0
            for i in state_order:
                state_ns = state_stamps[i]
                monitor.measured(joint_names, states[i], state_ns)
                while k < len(point_order) and setpoint_stamps[point_order[k]] <= state_ns:
                    check(point_order[k])
                    k += 1
            for j in point_order[k:]:
                check(j)

        try:
            # deep queues: a starved checker falls behind (by up to 20 s) but misses nothing
            harness.subscribe(
                "lwr/joint_trajectory", JointTrajectory, on_setpoint, 10_000,
                event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost),
            )  # fmt: skip
            harness.subscribe("joint_states", JointState, on_joint_state, 10_000)
            hand_pub = harness.publisher("human/hand", PoseStamped, 10)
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
            deadline = time.monotonic() + start_timeout_s
            client = harness.trigger_client("dmp/start")
            harness.start(lambda: client.service_is_ready() and bool(state_stamps)
                          and hand_pub.get_subscription_count() > 0, start_timeout_s)
            while True:  # until dmp_node too has the hand and the joint states
                ok, message = harness.call_trigger("dmp/start", 10.0)
                if ok:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"dmp/start refused: {message}")
                harness.spin_for(0.2)
            pid = graph.processes["dmp_node"].pid
            cpu_start = {n: process_cpu_seconds(p.pid) for n, p in graph.processes.items()}
            soak_start = time.monotonic()
            next_sample = soak_start
            last_print = soak_start
            last_wall_ns, last_cpu_s = time.time_ns(), time.process_time()
            while (now := time.monotonic()) < soak_start + seconds:
                # a gap of this loop in which this process got (almost) no CPU: it was not
                # running, nor busy checking (wall clock: the nodes' ROS system time)
                wall_ns, cpu_s = time.time_ns(), time.process_time()
                gap_s = (wall_ns - last_wall_ns) * 1e-9
                if gap_s >= MACHINE_GAP_S and cpu_s - last_cpu_s < 0.2 * gap_s:
                    report.harness_gaps_ns.append((last_wall_ns, wall_ns))
                last_wall_ns, last_cpu_s = wall_ns, cpu_s
                harness.check_running()
                if now >= next_sample:
                    rss = _rss_mb(pid)
                    if rss is not None:
                        report.rss_mb.append((now - soak_start, rss))
                    next_sample += 1.0
                if progress and now - last_print > 10.0:
                    last_print = now
                    print(f"  {now - soak_start:.0f} s: {len(setpoint_stamps)} setpoints, "
                          f"{len(state_stamps)} joint states (checked at the end)",
                          flush=True)  # fmt: skip
                harness.spin_once(0.01)
            report.end_ns = time.time_ns()
            elapsed = time.monotonic() - soak_start
            for name, process in graph.processes.items():
                used, before = process_cpu_seconds(process.pid), cpu_start[name]
                if used is not None and before is not None:
                    report.cpu_fraction[name] = (used - before) / elapsed
        finally:
            report.exit_codes = harness.stop_processes()
            # what the nodes sent before they ended, still queued here, is checked too
            harness.drain(lambda: len(setpoint_stamps))
            check_all()
            report.lost_in_transport = lost[0]
            harness.shutdown()
            logs = harness.logs()
    report.monitor = monitor.summary()
    report.stamps_ns = np.array(setpoint_stamps, dtype=np.int64)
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
    parser.add_argument("--safety-only", action="store_true",
                        help="judge only what holds on any machine (limits, the loop running "
                             "to the end, memory, exits); report stalls and bursts")
    args = parser.parse_args(argv)
    report = run_soak(args.seconds, progress=True)
    report.max_growth_mb = args.max_growth_mb
    report.judge_timing = not args.safety_only
    print(report.table())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
