#!/usr/bin/env python3
"""What one received message costs a node process: the floor under the live graph.

A publisher in this process sends ``/clock`` at RATE Hz (default 500, the control rate); a
receiver process runs one node that does nothing else, in each configuration below, and its
CPU time (user + system, ``/proc/PID/stat``) over WINDOW seconds is printed as a share of one
core and per message:

- ``no subscription``: the node alone (DDS participant, executor idle);
- ``raw subscription`` / ``typed subscription``: a callback that does nothing, given the CDR
  bytes or the deserialised message;
- ``use_sim_time``: the node's time source takes ``/clock`` (what every node of the graph on
  the recording's clock pays); ``+ 500 Hz timer``: and a timer on that clock;

each with rclpy's ``SingleThreadedExecutor`` and its ``EventsExecutor`` (what the node
executables run). Usage: ``python tools/bench_message_cost.py [--rate HZ] [--window S]``. The
figures depend on the machine and its load, which the table states.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

CASES = (
    ("no subscription", "none"),
    ("raw subscription", "raw"),
    ("typed subscription", "typed"),
    ("use_sim_time", "sim"),
    ("use_sim_time + 500 Hz timer", "sim_timer"),
)
EXECUTORS = ("single_threaded", "events")
WARM_UP_S = 4.0


def receiver(case: str, executor: str) -> None:
    """The receiver process: one node in ``case``, spun by ``executor`` until SIGINT."""
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from dmp_handover.nodes._runtime import events_executor

    rclpy.init()
    sim = case.startswith("sim")
    node = Node("message_cost_receiver",
                parameter_overrides=[Parameter("use_sim_time", value=sim)])  # fmt: skip
    if case in ("raw", "typed"):
        node.create_subscription(Clock, "/clock", lambda _msg: None, 10, raw=case == "raw")
    if case == "sim_timer":
        node.create_timer(0.002, lambda: None)
    if executor == "events":
        spinner = events_executor()
    else:
        from rclpy.executors import SingleThreadedExecutor

        spinner = SingleThreadedExecutor()
    spinner.add_node(node)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    while not stop:
        spinner.spin_once(timeout_sec=0.1)
    spinner.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def measure(case: str, executor: str, rate_hz: float, window_s: float) -> float:
    """CPU share of one core the receiver used while ``/clock`` came at ``rate_hz``."""
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from dmp_handover.orchestration.processes import process_cpu_seconds

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("message_cost_clock", context=context)
    pub = node.create_publisher(Clock, "/clock", 10)
    proc = subprocess.Popen([sys.executable, __file__, "--receiver", case, executor],
                            start_new_session=True)  # fmt: skip
    try:
        period = 1.0 / rate_hz
        start = time.monotonic()
        k = 0
        before = None
        while True:
            k += 1
            now = time.monotonic()
            time.sleep(max(0.0, start + k * period - now))
            ns = 1_000_000_000 + round(k * period * 1e9)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
            pub.publish(msg)
            elapsed = time.monotonic() - start
            if before is None and elapsed >= WARM_UP_S:
                before, t0 = process_cpu_seconds(proc.pid), time.monotonic()
            if before is not None and elapsed >= WARM_UP_S + window_s:
                return (process_cpu_seconds(proc.pid) - before) / (time.monotonic() - t0)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=20)
        node.destroy_node()
        rclpy.shutdown(context=context)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=500.0, help="/clock rate (Hz)")
    parser.add_argument("--window", type=float, default=6.0, help="measured window (s)")
    parser.add_argument("--receiver", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.receiver:
        receiver(*args.receiver)
        return 0
    load = os.getloadavg()[0]
    rows = {}
    for _label, case in CASES:
        for executor in EXECUTORS:
            rows[case, executor] = measure(case, executor, args.rate, args.window)
    print(f"A node process receiving /clock at {args.rate:g} Hz ({os.cpu_count()} CPUs, load "
          f"average {load:.1f} before, {os.getloadavg()[0]:.1f} after): CPU share of one core, "
          "and per message")
    print()
    print("| node | SingleThreadedExecutor | EventsExecutor |")
    print("|---|---|---|")
    for label, case in CASES:
        cells = []
        for executor in EXECUTORS:
            share = rows[case, executor]
            cells.append(f"{share:.1%} ({share / args.rate * 1e6:.0f} us)")
        print(f"| {label} | {' | '.join(cells)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
