"""Live benchmarks of dmp_node in this process: control-cycle time, rate held, latency, memory.

One process, one private ``rclpy.context.Context`` on a domain of its own, discovery limited to
this machine. The graph is the real ``DmpNode`` (its configuration from ``config/``, IK, safety
envelope, publications) and a *partner* node that plays the rest of the world:

- ``human/hand`` at 100 Hz (the motion-capture rate of docs/recordings.md), the hand
  circling 5 cm around a point in front of the robot, each message stamped with its send time;
- ``joint_states`` at 100 Hz echoing the last setpoint (a robot that tracks perfectly; the mock
  ``lwr_driver`` at 1 kHz is an option: ``driver="lwr_driver"``);
- a subscription to ``lwr/joint_trajectory`` that notes when each setpoint arrives.

``DmpNode`` is measured through the public methods of its controller
(:class:`~dmp_handover.control.HandoverController`): ``observe_hand`` and ``tick`` are wrapped
with clock reads on the instance; what runs in between is the controller's own code, unchanged.

Definitions
-----------
cycle
    Wall time of one ``HandoverController.tick`` (DMP at the clock's time, IK, envelope); the
    node's publishing follows it (in transport out).
interval, late
    Wall time between the starts of two consecutive control callbacks; a cycle is *late* when
    its interval exceeds 1.5 nominal periods (it then took the place of a missed tick).
rate held
    Cycles minus one over the span between the first and the last cycle start (wall clock).
latency
    For each hand message: from ``publish`` of ``human/hand`` to the arrival, at the partner's
    subscription, of the first ``lwr/joint_trajectory`` computed from it; split into transport
    in (publish to ``_on_hand``), wait (to the start of the next control cycle), cycle, and
    transport out (end of that cycle to arrival).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from dmp_handover.benchmarks.timing import Stats, rss_mb
from dmp_handover.testing.harness import EXECUTORS

#: Rates of the partner's publications (Hz).
HAND_RATE_HZ = 100.0
JOINT_RATE_HZ = 100.0
#: The hand: a 5 cm circle at 0.5 Hz about a point in front of and below the shoulder (lwr_base).
HAND_CENTRE = (0.50, 0.05, -0.30)
HAND_RADIUS_M = 0.05
HAND_FREQUENCY_HZ = 0.5
#: A cycle is late when its interval exceeds this many nominal periods.
LATE_FACTOR = 1.5


def bench_domain_id() -> int:
    """ROS_DOMAIN_ID if set, otherwise one derived from the pid (101-200, away from tests')."""
    value = os.environ.get("ROS_DOMAIN_ID")
    if value and value.isdigit():
        return int(value)
    return 101 + os.getpid() % 100


@dataclass
class _Log:
    """Preallocated records of one live run (no allocation per cycle in the hot path)."""

    capacity: int
    tick_start: np.ndarray = field(init=False)
    tick_end: np.ndarray = field(init=False)
    tick_stamp: np.ndarray = field(init=False)  # stamp of the setpoint (us), 0: none
    tick_hand: np.ndarray = field(init=False)  # stamp of the latest hand the cycle used (us)
    ticks: int = 0
    hand_stamp: np.ndarray = field(init=False)
    hand_arrival: np.ndarray = field(init=False)
    hands: int = 0
    recording: bool = False

    def __post_init__(self) -> None:
        n = self.capacity
        self.tick_start = np.zeros(n, dtype=np.int64)
        self.tick_end = np.zeros(n, dtype=np.int64)
        self.tick_stamp = np.zeros(n, dtype=np.int64)
        self.tick_hand = np.zeros(n, dtype=np.int64)
        self.hand_stamp = np.zeros(n // 2, dtype=np.int64)
        self.hand_arrival = np.zeros(n // 2, dtype=np.int64)
        self.latest_hand = 0


def _time_controller(controller, log: _Log) -> None:
    """Wrap the controller's ``observe_hand`` and ``tick`` (instance attributes) with clock
    reads into ``log``; hand stamps and setpoint stamps are kept in microseconds."""
    clock = time.perf_counter_ns
    observe, tick = controller.observe_hand, controller.tick

    def timed_observe(position, stamp, now):
        arrival = clock()
        observe(position, stamp, now)
        if log.recording:
            key = round((stamp or now) * 1e6)
            log.latest_hand = key
            i = log.hands
            if i < len(log.hand_stamp):
                log.hand_stamp[i] = key
                log.hand_arrival[i] = arrival
                log.hands = i + 1

    def timed_tick(now):
        start = clock()
        setpoint = tick(now)
        end = clock()
        if log.recording:
            i = log.ticks
            if i < log.capacity:
                log.tick_start[i] = start
                log.tick_end[i] = end
                if setpoint is not None:
                    log.tick_stamp[i] = round(setpoint.stamp * 1e6)
                log.tick_hand[i] = log.latest_hand
                log.ticks = i + 1
        return setpoint

    controller.observe_hand = timed_observe
    controller.tick = timed_tick


def _partner_node_class():
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from dmp_handover.kinematics import JOINT_NAMES, READY_POSTURE

    clock = time.perf_counter_ns

    class Partner(Node):
        """The world around dmp_node: a moving hand, a perfect robot, a setpoint listener."""

        def __init__(self, capacity: int, echo_joints: bool, frame: str, **kwargs) -> None:
            super().__init__("bench_partner", **kwargs)
            self.recording = False
            self.sent: dict[int, int] = {}  # hand stamp (key) -> publish time (perf ns)
            # a stamp (ns) as the key the controller's wrappers log: its seconds, in us
            self.stamp_key = lambda ns: round(ns / 1000)
            self.arrival = np.zeros(capacity, dtype=np.int64)
            self.arrival_stamp = np.zeros(capacity, dtype=np.int64)
            self.arrivals = 0
            self._q = [float(v) for v in READY_POSTURE]
            self._hand = PoseStamped()
            self._hand.header.frame_id = frame
            self._hand.pose.orientation.w = 1.0
            self._hand_pub = self.create_publisher(PoseStamped, "human/hand", 10)
            self._t0 = time.monotonic()
            self.create_timer(1.0 / HAND_RATE_HZ, self._publish_hand)
            self.create_subscription(JointTrajectory, "lwr/joint_trajectory", self._on_setpoint, 10)
            if echo_joints:
                self._joints = JointState(name=list(JOINT_NAMES))
                self._joint_pub = self.create_publisher(JointState, "joint_states", 10)
                self.create_timer(1.0 / JOINT_RATE_HZ, self._publish_joints)

        def _publish_hand(self) -> None:
            t = time.monotonic() - self._t0
            w = 2.0 * math.pi * HAND_FREQUENCY_HZ * t
            p = self._hand.pose.position
            p.x = HAND_CENTRE[0] + HAND_RADIUS_M * math.cos(w)
            p.y = HAND_CENTRE[1] + HAND_RADIUS_M * math.sin(w)
            p.z = HAND_CENTRE[2] + 0.4 * HAND_RADIUS_M * math.sin(2.0 * w)
            stamp_ns = time.time_ns()
            self._hand.header.stamp.sec, self._hand.header.stamp.nanosec = divmod(
                stamp_ns, 1_000_000_000
            )
            if self.recording:  # keyed by the stamp in us, as the controller sees it
                self.sent[self.stamp_key(stamp_ns)] = clock()
            self._hand_pub.publish(self._hand)

        def _publish_joints(self) -> None:
            stamp = self._joints.header.stamp
            stamp.sec, stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
            self._joints.position = self._q
            self._joint_pub.publish(self._joints)

        def _on_setpoint(self, msg) -> None:
            arrival = clock()
            if msg.points:
                self._q = list(msg.points[0].positions)
            if self.recording and self.arrivals < len(self.arrival):
                i = self.arrivals
                self.arrival[i] = arrival
                self.arrival_stamp[i] = self.stamp_key(
                    msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                )
                self.arrivals = i + 1

    return Partner


def dmp_node_parameters(rate_hz: float) -> dict:
    """dmp_node's parameters as ``config/graph.yaml`` gives them, at ``rate_hz``, wall clock."""
    from dmp_handover.orchestration import load_graph_config, node_parameters

    cfg = load_graph_config()
    params = node_parameters(
        "dmp_node",
        cfg["nodes"]["dmp_node"],
        False,
        {"rate_hz": float(rate_hz), "auto_start": False},
    )
    params.pop("use_sim_time", None)
    return params


class LiveGraph:
    """dmp_node (timed), the partner, optionally lwr_driver, in one executor and context."""

    def __init__(
        self,
        rate_hz: float,
        executor: str = "single_threaded",
        driver: str = "echo",
        seconds: float = 10.0,
        timed: bool = True,
    ) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.parameter import Parameter

        if executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
        if driver not in ("echo", "lwr_driver"):
            raise ValueError(f"driver must be echo or lwr_driver, got {driver!r}")
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.rate_hz = float(rate_hz)
        from dmp_handover.orchestration import Graph
        from dmp_handover.testing.harness import in_process_executor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=bench_domain_id())
        self.nodes = []
        self.graph = Graph(self.context, in_process_executor(self.context, executor), {},
                           owns_context=True)  # fmt: skip
        self.executor = self.graph.executor
        try:
            capacity = int(rate_hz * seconds * 1.3) + 2000
            self.log = _Log(capacity) if timed else None
            params = dmp_node_parameters(rate_hz)
            overrides = [Parameter(k, value=v) for k, v in params.items()]
            from dmp_handover.nodes.dmp_node import DmpNode

            self.dmp_node = DmpNode(
                node_name="dmp_node",
                context=self.context,
                parameter_overrides=overrides,
                use_global_arguments=False,
            )
            if timed:
                _time_controller(self.dmp_node.controller, self.log)
            self.nodes.append(self.dmp_node)
            partner_cls = _partner_node_class()
            self.partner = partner_cls(
                capacity if timed else 1,
                driver == "echo",
                str(params.get("base_frame", "lwr_base")),
                context=self.context,
            )
            seconds = self.dmp_node.controller_seconds
            self.partner.stamp_key = lambda ns: round(seconds(ns) * 1e6)
            self.nodes.append(self.partner)
            if driver == "lwr_driver":
                from dmp_handover.nodes.lwr_driver import LwrDriver

                self.nodes.append(LwrDriver(context=self.context, use_global_arguments=False))
            for node in self.nodes:
                self.graph.add_node(node)
        except BaseException:
            self.close()
            raise

    def spin_for(self, seconds: float) -> None:
        """Spin the executor for ``seconds`` of wall time."""
        from rclpy.task import Future

        self.executor.spin_until_future_complete(Future(), timeout_sec=float(seconds))

    def start_motion(self, timeout_s: float = 10.0) -> None:
        """Spin until dmp_node has a hand and joint states, then start a motion."""
        deadline = time.monotonic() + timeout_s
        message = ""
        while time.monotonic() < deadline:
            self.spin_for(0.1)
            ok, message = self.dmp_node.start_motion("bench")  # as dmp/start does
            if ok:
                return
        raise RuntimeError(f"dmp_node did not start a motion: {message}")

    def record(self, seconds: float) -> None:
        """Spin ``seconds`` with the logs on."""
        if self.log is not None:
            self.log.recording = True
        self.partner.recording = True
        self.spin_for(seconds)
        if self.log is not None:
            self.log.recording = False
        self.partner.recording = False

    def close(self) -> None:
        """Destroy the nodes and the executor, shut the context down (idempotent)."""
        self.graph.shutdown()

    def __enter__(self) -> LiveGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------ analysis
def analyse(graph: LiveGraph) -> dict:
    """Cycle, rate and latency figures of a recorded live run."""
    log = graph.log
    n = log.ticks
    start, end = log.tick_start[:n], log.tick_end[:n]
    period_ns = 1e9 / graph.rate_hz
    intervals = np.diff(start)
    late = int(np.count_nonzero(intervals > LATE_FACTOR * period_ns))
    span_s = (start[-1] - start[0]) * 1e-9 if n > 1 else 0.0
    rate = (n - 1) / span_s if span_s > 0 else 0.0
    node_stats = graph.dmp_node.rate.statistics()
    result = {
        "requested_hz": graph.rate_hz,
        "held_hz": round(rate, 2),
        "cycles": n,
        "late_cycles": late,
        "late_share_pct": round(100.0 * late / max(len(intervals), 1), 3),
        "interval_ms": Stats.of_ns(intervals, "ms").as_dict(),
        "cycle_us": Stats.of_ns(end - start, "us").as_dict(),
        "node_rate_monitor": {
            k: (round(v, 6) if isinstance(v, float) else v) for k, v in node_stats.items()
        },
        "latency_us": latency(graph),
    }
    return result


def latency(graph: LiveGraph) -> dict:
    """Hand publish -> arrival of the first setpoint computed from that hand (see module doc)."""
    log, partner = graph.log, graph.partner
    n = log.ticks
    published = log.tick_stamp[:n] != 0
    tick_hand = log.tick_hand[:n][published]
    tick_stamp = log.tick_stamp[:n][published]
    tick_start = log.tick_start[:n][published]
    tick_end = log.tick_end[:n][published]
    arrival_by_stamp = dict(
        zip(
            partner.arrival_stamp[: partner.arrivals].tolist(),
            partner.arrival[: partner.arrivals].tolist(),
            strict=True,
        )
    )
    hand_arrival = dict(
        zip(
            log.hand_stamp[: log.hands].tolist(),
            log.hand_arrival[: log.hands].tolist(),
            strict=True,
        )
    )
    # first cycle that used each hand: tick_hand is non-decreasing, take the first occurrence
    hands, first = np.unique(tick_hand, return_index=True)
    total, transport_in, wait, cycle, transport_out = [], [], [], [], []
    for hand, k in zip(hands.tolist(), first.tolist(), strict=True):
        sent = partner.sent.get(hand)
        received = arrival_by_stamp.get(int(tick_stamp[k]))
        arrived = hand_arrival.get(hand)
        if sent is None or received is None or arrived is None:
            continue
        total.append(received - sent)
        transport_in.append(arrived - sent)
        wait.append(tick_start[k] - arrived)
        cycle.append(tick_end[k] - tick_start[k])
        transport_out.append(received - tick_end[k])
    return {
        "total": Stats.of_ns(total, "us").as_dict(),
        "transport_in": Stats.of_ns(transport_in, "us").as_dict(),
        "wait_for_cycle": Stats.of_ns(wait, "us").as_dict(),
        "cycle": Stats.of_ns(cycle, "us").as_dict(),
        "transport_out": Stats.of_ns(transport_out, "us").as_dict(),
        "excluding_wait": Stats.of_ns(np.subtract(total, wait), "us").as_dict(),
    }


def live_run(
    rate_hz: float,
    seconds: float,
    executor: str = "single_threaded",
    driver: str = "echo",
    warmup_s: float = 1.0,
) -> dict:
    """Run dmp_node at ``rate_hz`` for ``seconds`` (after a warm-up) and analyse it."""
    with LiveGraph(rate_hz, executor, driver, seconds + warmup_s) as graph:
        graph.start_motion()
        graph.spin_for(warmup_s)
        graph.record(seconds)
        out = analyse(graph)
        out.update(executor=executor, driver=driver, seconds=seconds)
        return out


#: Parts of the controller's tick timed by ``direct_cycles(breakdown=True)``: (label, a function
#: of the controller giving the object whose public method is wrapped, the method).
CYCLE_PARTS = (
    ("dmp_step", lambda c: c.motion, "sample"),
    ("ik_solve", lambda c: c.kinematics, "solve"),
    ("envelope_filter", lambda c: c.envelope, "filter"),
    ("rate_record", lambda c: c.rate, "record"),
)


def _wrap_parts(controller, samples: dict[str, list[int]]) -> None:
    """Wrap each part of :data:`CYCLE_PARTS` with a clock read (on the instance)."""
    counter = time.perf_counter_ns
    for label, owner_of, method in CYCLE_PARTS:
        owner = owner_of(controller)
        inner = getattr(owner, method, None)
        if inner is None:
            continue
        record = samples.setdefault(label, []).append

        def timed(*args, _inner=inner, _record=record, **kwargs):
            start = counter()
            result = _inner(*args, **kwargs)
            _record(counter() - start)
            return result

        setattr(owner, method, timed)


def direct_cycles(
    cycles: int,
    rate_hz: float = 500.0,
    jitter_s: float = 0.0,
    seed: int = 0,
    breakdown: bool = False,
) -> dict:
    """dmp_node's controller ticked directly on a float clock: the cycle's cost alone.

    No ROS at all: the controller is configured as dmp_node configures it (``config/``), the
    hand (100 Hz, the partner's circle) and the joint states (echoing the last setpoint) are
    handed to ``observe_hand`` and ``observe_joints``, and ``tick`` is timed. ``jitter_s`` adds
    Gaussian jitter to each period, as a timer on the wall clock has (the live run's interval
    p50-p99 spread is about 50-300 us on this machine); 0 gives the exact periods of
    deterministic replay.
    """
    from dmp_handover.control import ControllerConfig, HandoverController, configured_dmp
    from dmp_handover.kinematics import JOINT_NAMES, LwrKinematics
    from dmp_handover.nodes.dmp_node import SAFETY_KEYS
    from dmp_handover.safety import SafetyLimits

    params = dmp_node_parameters(rate_hz)
    kinematics = LwrKinematics()
    names = {f for f in ControllerConfig.__dataclass_fields__}
    config = {k: v for k, v in params.items() if k in names}
    offset = config.get("exchange_offset")
    config["exchange_offset"] = tuple(offset) if offset else None
    limits = SafetyLimits.from_dict(
        {k: params[f"safety.{k}"] for k in SAFETY_KEYS if f"safety.{k}" in params}, kinematics
    )
    controller = HandoverController(
        configured_dmp(params), kinematics, ControllerConfig(**config), limits
    )
    rng = np.random.default_rng(seed)
    period_s = 1.0 / rate_hz
    now = 1000.0
    q = list(kinematics.ready_posture())
    per_hand = max(1, round(rate_hz / HAND_RATE_HZ))

    def feed(k: int) -> None:
        w = 2.0 * math.pi * HAND_FREQUENCY_HZ * k / rate_hz
        hand = (HAND_CENTRE[0] + HAND_RADIUS_M * math.cos(w),
                HAND_CENTRE[1] + HAND_RADIUS_M * math.sin(w),
                HAND_CENTRE[2] + 0.4 * HAND_RADIUS_M * math.sin(2.0 * w))  # fmt: skip
        controller.observe_hand(hand, now, now)
        controller.observe_joints(JOINT_NAMES, q, now, now)

    feed(0)
    ok, message = controller.start(now, "bench")
    if not ok:
        raise RuntimeError(f"the controller did not start a motion: {message}")
    parts: dict[str, list[int]] = {}
    if breakdown:
        _wrap_parts(controller, parts)
    times = np.empty(cycles, dtype=np.int64)
    counter = time.perf_counter_ns
    jitter = rng.normal(0.0, jitter_s, cycles) if jitter_s > 0 else np.zeros(cycles)
    for k in range(cycles):
        now += max(1e-6, period_s + float(jitter[k]))
        if k % per_hand == 0:
            feed(k)
        start = counter()
        setpoint = controller.tick(now)
        times[k] = counter() - start
        if setpoint is not None:
            q = setpoint.positions.tolist()
    out = {
        **Stats.of_ns(times, "us").as_dict(),
        "rate_hz": rate_hz,
        "jitter_s": jitter_s,
        "state_at_end": controller.state.value,
        "late_cycles": controller.rate.late_cycles,
    }
    if breakdown:
        out["parts_us"] = {label: Stats.of_ns(v, "us").as_dict() for label, v in parts.items()}
    return out


def rss_run(
    seconds: float,
    rate_hz: float = 500.0,
    executor: str = "events",
    sample_every_s: float = 5.0,
    warmup_s: float = 5.0,
) -> dict:
    """RSS of this process while the plain dmp_node runs at ``rate_hz`` for ``seconds``.

    The growth is the last sample minus the first after the warm-up (allocator pools, first
    messages, JIT-like caches settle in the warm-up). The slope over the second half tells a
    leak (keeps growing) from a bounded buffer filling (levels off).
    """
    with LiveGraph(rate_hz, executor, "echo", seconds, timed=False) as graph:
        graph.start_motion()
        graph.spin_for(warmup_s)
        times, samples = [0.0], [rss_mb()]
        started = time.monotonic()
        while (elapsed := time.monotonic() - started) < seconds:
            graph.spin_for(min(sample_every_s, seconds - elapsed))
            times.append(time.monotonic() - started)
            samples.append(rss_mb())
        stats = graph.dmp_node.rate.statistics()
        state = graph.dmp_node.state.value
    t = np.asarray(times)
    r = np.asarray(samples)
    half = t >= t[-1] / 2
    slope = float(np.polyfit(t[half], r[half], 1)[0]) * 60.0 if half.sum() >= 2 else float("nan")
    return {
        "seconds": round(float(t[-1]), 1),
        "rate_hz": rate_hz,
        "executor": executor,
        "rss_start_mb": round(float(r[0]), 2),
        "rss_end_mb": round(float(r[-1]), 2),
        "growth_mb": round(float(r[-1] - r[0]), 3),
        "slope_second_half_mb_per_min": round(slope, 4),
        "samples_mb": [round(float(v), 2) for v in r],
        "sample_times_s": [round(float(v), 1) for v in t],
        "cycles": stats["cycles"],
        "state_at_end": state,
    }


def rss_run_in_subprocess(seconds: float, warmup_s: float = 5.0, rate_hz: float = 500.0) -> dict:
    """:func:`rss_run` in a fresh Python process (``python -m dmp_handover.benchmarks.ros``).

    In the benchmark's own process, memory freed by the earlier sections is reused by the
    allocator and hides growth; a fresh process shows what dmp_node itself needs.
    """
    import json
    import subprocess
    import sys

    command = [
        sys.executable,
        "-m",
        "dmp_handover.benchmarks.ros",
        "--rss",
        str(seconds),
        "--warmup",
        str(warmup_s),
        "--rate",
        str(rate_hz),
    ]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(bench_domain_id()))
    done = subprocess.run(
        command,
        capture_output=True,
        text=True,
        env=env,
        timeout=seconds + warmup_s + 120.0,
        check=False,
    )
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    if done.returncode != 0 or not lines:
        tail = " ".join(done.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"memory run failed (exit {done.returncode}): {tail}")
    return {**json.loads(lines[-1]), "process": "fresh"}


def _main() -> None:
    import argparse
    import json

    parser = argparse.ArgumentParser(description="dmp_node memory run (bench rss_growth_mb)")
    parser.add_argument("--rss", type=float, required=True, help="seconds")
    parser.add_argument("--warmup", type=float, default=5.0)
    parser.add_argument("--rate", type=float, default=500.0)
    args = parser.parse_args()
    print(json.dumps(rss_run(args.rss, rate_hz=args.rate, warmup_s=args.warmup)), flush=True)


if __name__ == "__main__":
    _main()
