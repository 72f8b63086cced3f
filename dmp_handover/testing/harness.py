"""One harness for running the dmp_handover graph in tests, stress, soak and benchmarks.

Two graphs with the same small API:

- :class:`SimHarness`: the nodes in this process (:func:`~dmp_handover.orchestration.build_graph`,
  an executor or a :class:`~dmp_handover.orchestration.DirectDispatcher`) on a simulated
  ``/clock`` that :meth:`SimHarness.step` advances by one control period, running every callback
  before the next step: what happens does not depend on the machine's speed.
- :class:`ProcessHarness`: one process per node (a
  :class:`~dmp_handover.orchestration.ProcessGraph`) on the wall clock, observed from a node of
  this process; :meth:`ProcessHarness.shutdown` sends SIGINT to each node's process group.

Both have ``start()``, ``publish(topic, msg)``, ``collect(topic, msg_type)`` (a list the
messages of a topic are appended to), ``subscribe(topic, msg_type, callback)``,
``spin_for(seconds)``, ``call_trigger(service)`` and ``shutdown()`` (also as context managers).

    with SimHarness(nodes=["dmp_node", "lwr_driver"]) as h:
        setpoints = h.collect("lwr/joint_trajectory", JointTrajectory)
        h.start()
        h.publish("human/hand", hand)
        h.step(100)
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

#: Control period of dmp_node at its default rate (500 Hz), ns: one simulated step.
PERIOD_NS = 2_000_000
#: Simulated time at which a SimHarness starts (far from 0: a jump back stays positive).
START_NS = 1_000 * 1_000_000_000
#: Default depth of the queues of :meth:`collect` and of the harness's publishers.
QUEUE_DEPTH = 1000
#: Executors an in-process graph on the wall clock can run with (:func:`in_process_executor`).
EXECUTORS = ("single_threaded", "events")
#: Wall-clock bound of the waits for discovery and services (fail instead of hanging).
WAIT_TIMEOUT_S = 20.0


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` in nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class _Endpoints:
    """Publishers and subscriptions of the harness's own node (``self.probe``)."""

    probe: Any

    def _init_endpoints(self) -> None:
        self._publishers: dict[str, Any] = {}
        self._trigger_clients: dict[str, Any] = {}

    def publisher(self, topic: str, msg_type: type, qos: Any = QUEUE_DEPTH) -> Any:
        """The harness's publisher of ``topic`` (created on first use)."""
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self.probe.create_publisher(msg_type, topic, qos)
            self._publishers[topic] = pub
        return pub

    def publish(self, topic: str, msg: Any, qos: Any = QUEUE_DEPTH) -> None:
        """Publish ``msg`` on ``topic`` (its type is the message's)."""
        self.publisher(topic, type(msg), qos).publish(msg)

    def subscribe(self, topic: str, msg_type: type, callback: Callable[[Any], None],
                  qos: Any = QUEUE_DEPTH, **kwargs: Any) -> Any:  # fmt: skip
        """Call ``callback(msg)`` for each message of ``topic`` (``kwargs``: rclpy's, e.g.
        ``event_callbacks``); return the subscription."""
        return self.probe.create_subscription(msg_type, topic, callback, qos, **kwargs)

    def trigger_client(self, service: str) -> Any:
        """The harness's ``std_srvs/Trigger`` client of ``service`` (created on first use)."""
        from std_srvs.srv import Trigger

        client = self._trigger_clients.get(service)
        if client is None:
            client = self.probe.create_client(Trigger, service)
            self._trigger_clients[service] = client
        return client

    def collect(self, topic: str, msg_type: type, qos: Any = QUEUE_DEPTH) -> list[Any]:
        """A list that every message of ``topic`` received from now on is appended to."""
        messages: list[Any] = []
        self.subscribe(topic, msg_type, messages.append, qos)
        return messages


class SimHarness(_Endpoints):
    """The graph in one process on a ``/clock`` advanced by :meth:`step`.

    Built by :func:`~dmp_handover.orchestration.build_graph` from the graph configuration (the
    parameters of ``dmp-handover demo``), isolated from other processes
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` for its context). Its node :attr:`probe` publishes
    ``/clock`` and what :meth:`publish` is given and holds the subscriptions of
    :meth:`collect`. Exceptions raised by callbacks are collected in :attr:`exceptions` (node
    name, text) and re-raised with ``raise_exceptions``.

    Parameters
    ----------
    nodes : iterable of str, optional
        Nodes of the configuration to run (default all of it).
    overrides : mapping, optional
        Node name -> parameters (as :func:`build_graph`).
    config : mapping or path, optional
        The graph configuration (default ``dmp_handover/data/graph.yaml``).
    direct : bool
        Run the callbacks with a :class:`~dmp_handover.orchestration.DirectDispatcher` (faster,
        same order) instead of a ``SingleThreadedExecutor``.
    raise_exceptions : bool
        Re-raise a callback's exception at once (tests) instead of only collecting it (stress).
    period_ns, start_ns : int
        One step of the clock and where it starts.
    """

    def __init__(
        self,
        nodes: Iterable[str] | None = None,
        overrides: Mapping[str, Mapping[str, Any]] | None = None,
        config: Mapping[str, Any] | str | Path | None = None,
        direct: bool = False,
        raise_exceptions: bool = True,
        period_ns: int = PERIOD_NS,
        start_ns: int = START_NS,
    ) -> None:
        from rclpy.node import Node

        from dmp_handover.orchestration import build_graph, load_graph_config

        self.cfg = load_graph_config(config)
        self.overrides = {k: dict(v) for k, v in (overrides or {}).items()}
        self.raise_exceptions = raise_exceptions
        self.exceptions: list[tuple[str, str]] = []
        self.period_ns = int(period_ns)
        self.now_ns = int(start_ns)
        self.steps = 0
        self._init_endpoints()
        self.graph = build_graph(self.cfg, overrides=self.overrides,
                                 nodes=None if nodes is None else list(nodes),
                                 isolated=True, direct=direct)  # fmt: skip
        self.context = self.graph.context
        self.executor = self.graph.executor
        self._removed: set[Any] = set()  # nodes taken out of the executor (paused)
        try:
            self.probe = self.graph.create_node(Node, "harness_probe", context=self.context,
                                                start_parameter_services=False)  # fmt: skip
            self._clock_pub = self.publisher("/clock", _clock_type(), 10)
        except BaseException:
            self.graph.shutdown()
            raise

    # -- nodes -----------------------------------------------------------------------------------
    @property
    def nodes(self) -> dict[str, Any]:
        """Node name -> node (the graph's and the probe)."""
        return self.graph.nodes

    def node(self, name: str) -> Any:
        """The node called ``name`` (InputError if there is none)."""
        return self.graph.node(name)

    def create_node(self, cls: type, *args: Any, **kwargs: Any) -> Any:
        """Create a node of ``cls`` in the harness's context and add it to the graph."""
        kwargs.setdefault("context", self.context)
        return self.graph.create_node(cls, *args, **kwargs)

    def destroy_node(self, name: str) -> None:
        """Take the node ``name`` out of the graph and destroy it (a node process dying)."""
        node = self.graph.nodes.pop(name)
        if node in self._removed:
            self._removed.discard(node)
        elif self.executor is not None:
            self.executor.remove_node(node)
        else:
            self.graph.dispatcher.remove_node(node)
        node.destroy_node()

    def pause_node(self, name: str, paused: bool = True) -> None:
        """Stop (or resume) running the callbacks of node ``name``, as SIGSTOP / SIGCONT would:
        its subscriptions keep their queues' newest messages meanwhile."""
        node = self.graph.nodes[name]
        if self.executor is None:
            self.graph.dispatcher.pause_node(node, paused)
            return
        if paused and node not in self._removed:
            self.executor.remove_node(node)
            self._removed.add(node)
        elif not paused and node in self._removed:
            self.executor.add_node(node)
            self._removed.discard(node)

    # -- running ---------------------------------------------------------------------------------
    def start(self, clients: Iterable[Any] = ()) -> None:
        """Wait until the nodes see each other (and ``clients`` their services), then step
        once: the nodes' first cycle only starts their time base."""
        self.wait_for_connections(clients)
        self.step()

    def wait_for_connections(self, clients: Iterable[Any] = (),
                             timeout_s: float = WAIT_TIMEOUT_S) -> None:  # fmt: skip
        """Wait until every publisher sees the subscribers of its topic in the graph and every
        client of ``clients`` its service.

        Raises
        ------
        RuntimeError
            If they do not within ``timeout_s`` (wall clock).
        """
        if self.executor is None:
            return
        clients = list(clients)
        deadline = time.monotonic() + timeout_s
        while True:
            expected: dict[str, int] = {}
            for node in self.graph.nodes.values():
                for sub in node.subscriptions:
                    expected[sub.topic_name] = expected.get(sub.topic_name, 0) + 1
            publishers = [p for n in self.graph.nodes.values() for p in n.publishers
                          if p.topic_name in expected]  # fmt: skip
            if all(p.get_subscription_count() >= expected[p.topic_name] for p in publishers) \
                    and all(c.service_is_ready() for c in clients):
                return
            if time.monotonic() > deadline:
                raise RuntimeError("the graph's nodes did not discover each other in time")
            self.spin_once(0.01)

    def _caught(self, name: str, error: BaseException) -> None:
        self.exceptions.append((name, f"{type(error).__name__}: {error}"))
        if self.raise_exceptions:
            raise error

    def spin_once(self, timeout_s: float = 0.0) -> bool:
        """Run at most one ready callback (dispatched directly: one round); True if one ran."""
        from rclpy.executors import TimeoutException

        if self.executor is None:
            try:
                return self.graph.dispatcher.spin_round() > 0
            except Exception as error:  # noqa: BLE001 - a node's callback failed
                self._caught("?", error)
                return True
        try:
            handler, _entity, node = self.executor.wait_for_ready_callbacks(timeout_sec=timeout_s)
        except TimeoutException:
            return False
        handler()
        error = handler.exception()
        if error is not None:
            self._caught(node.get_name() if node is not None else "?", error)
        return True

    def spin_until_idle(self, max_callbacks: int = 100_000) -> int:
        """Run callbacks until none is ready (every message published so far is handled)."""
        from dmp_handover.orchestration import executor_batch, run_until_idle

        if self.executor is None:
            return run_until_idle(lambda: int(self.spin_once()), max_callbacks)
        return run_until_idle(lambda: executor_batch(self.spin_once), max_callbacks)

    def step(self, n: int = 1, before: Callable[[Any], None] | None = None) -> None:
        """Advance ``/clock`` by one period ``n`` times, running every callback after each.

        ``before(self)`` is called before each step (to publish inputs stamped ``now_ns``).
        """
        clock = _clock_type()()
        for _ in range(n):
            if before is not None:
                before(self)
            # One wait handles the inputs and /clock together; the timers the clock makes due
            # are only ready in the next wait, so every control cycle sees this step's inputs.
            self.now_ns += self.period_ns
            clock.clock.sec, clock.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
            self._clock_pub.publish(clock)
            self.spin_until_idle()
            self.steps += 1

    def run(self, seconds: float, before: Callable[[Any], None] | None = None) -> None:
        """:meth:`step` for ``seconds`` of simulated time."""
        self.step(round(seconds * 1e9 / self.period_ns), before)

    def spin_for(self, seconds: float) -> None:
        """:meth:`run`: on the simulated clock, ``seconds`` are simulated seconds."""
        self.run(seconds)

    def jump_clock(self, seconds: float) -> None:
        """Move the clock by ``seconds`` (negative: back, as a looping bag does) and step once."""
        self.now_ns += round(seconds * 1e9)
        self.step()

    def stamp(self, header: Any, at_ns: int | None = None) -> None:
        """Stamp ``header`` with the simulated time now (or ``at_ns``)."""
        at_ns = self.now_ns if at_ns is None else int(at_ns)
        header.stamp.sec, header.stamp.nanosec = divmod(at_ns, 1_000_000_000)

    def call_trigger(self, service: str | Any, timeout_s: float = WAIT_TIMEOUT_S
                     ) -> tuple[bool, str]:  # fmt: skip
        """Call a ``std_srvs/Trigger`` service (a name or a client of :attr:`probe`); the clock
        does not move meanwhile. Returns ``(success, message)``."""
        from std_srvs.srv import Trigger

        if isinstance(service, str):
            if self.executor is None:
                return self.graph.call_trigger(service)
            service = self.trigger_client(service)
        future = service.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f"{service.srv_name} did not answer within {timeout_s} s")
            self.spin_once(0.01)
        self.spin_until_idle()
        response = future.result()
        return bool(response.success), str(response.message)

    def shutdown(self) -> None:
        """Destroy the nodes and shut the context down (idempotent)."""
        for node in list(self._removed):  # paused: not in the executor
            self.graph.nodes = {k: v for k, v in self.graph.nodes.items() if v is not node}
            node.destroy_node()
        self._removed.clear()
        self.graph.shutdown()

    def __enter__(self) -> SimHarness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def _clock_type() -> type:
    from rosgraph_msgs.msg import Clock

    return Clock


class ProcessHarness(_Endpoints):
    """One process per node (a :class:`~dmp_handover.orchestration.ProcessGraph`), observed
    and fed from a node of this process on the wall clock.

    Parameters
    ----------
    processes : ProcessGraph
        The started node processes (``build_graph(processes=True)`` or
        ``ProcessGraph(commands, workdir, env)``); :meth:`shutdown` stops them with SIGINT.
    namespace : str
        Namespace of the harness's node (that of the nodes, when they run in one).
    executor : str
        ``single_threaded`` (default) or ``events`` (rclpy's experimental EventsExecutor).
    """

    def __init__(self, processes: Any, namespace: str = "/", executor: str = "single_threaded"
                 ) -> None:  # fmt: skip
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        self.processes = processes
        self._init_endpoints()
        self.context = Context()
        self._closed = False
        self.exit_codes: dict[str, int] = {}
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        rclpy.init(context=self.context)
        try:
            self.probe = Node("harness_probe", namespace=namespace, context=self.context,
                              start_parameter_services=False)  # fmt: skip
            self.executor = in_process_executor(self.context, executor)
            self.executor.add_node(self.probe)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            processes.shutdown()
            raise

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | str | Path | None = None,
                    overrides: Mapping[str, Mapping[str, Any]] | None = None,
                    nodes: list[str] | None = None, workdir: Path | None = None
                    ) -> ProcessHarness:  # fmt: skip
        """The nodes of a graph configuration, one process each (:func:`build_graph`)."""
        from dmp_handover.orchestration import build_graph

        return cls(build_graph(config, overrides=overrides, nodes=nodes, processes=True,
                               workdir=workdir))  # fmt: skip

    @property
    def workdir(self) -> Path:
        """Where the processes' parameter files and logs are."""
        return self.processes.workdir

    def running(self) -> dict[str, bool]:
        """Node name -> whether its process is still running."""
        return self.processes.running()

    def check_running(self) -> None:
        """Raise RuntimeError, naming them, if node processes ended."""
        ended = [n for n, alive in self.running().items() if not alive]
        if ended:
            raise RuntimeError(f"node process(es) ended: {', '.join(ended)} "
                               f"(logs in {self.workdir})")  # fmt: skip

    def spin_once(self, timeout_s: float = 0.01) -> None:
        """Run the harness node's ready callbacks once, waiting up to ``timeout_s``."""
        self.executor.spin_once(timeout_sec=timeout_s)

    def start(self, ready: Callable[[], bool] = lambda: True,
              timeout_s: float = 60.0) -> None:  # fmt: skip
        """Spin until ``ready()`` holds (e.g. a topic received, a service up).

        Raises
        ------
        RuntimeError
            If a node process ends or ``ready()`` still fails after ``timeout_s``.
        """
        self.spin_until(ready, timeout_s, "the nodes to start")

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float = WAIT_TIMEOUT_S,
                   what: str = "the condition") -> None:  # fmt: skip
        """Spin until ``predicate()`` holds; RuntimeError after ``timeout_s`` or when a node
        process ends."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self.check_running()
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what} (logs in {self.workdir})")
            self.spin_once(0.05)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time; RuntimeError if a node process ends meanwhile."""
        deadline = time.monotonic() + float(seconds)
        while (left := deadline - time.monotonic()) > 0.0:
            self.check_running()
            self.spin_once(min(left, 0.01))

    def call_trigger(self, service: str, timeout_s: float = WAIT_TIMEOUT_S
                     ) -> tuple[bool, str]:  # fmt: skip
        """Call a ``std_srvs/Trigger`` service of the nodes; ``(success, message)``."""
        from std_srvs.srv import Trigger

        client = self.trigger_client(service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False, f"service {service} not available"
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        if not future.done():
            return False, f"service {service} did not answer within {timeout_s} s"
        response = future.result()
        return bool(response.success), str(response.message)

    def stop_processes(self) -> dict[str, int]:
        """SIGINT every node's process group (kill after a time-out); return the exit codes.
        The harness node keeps running (what the nodes sent last can still be received)."""
        if not self.exit_codes:
            self.exit_codes = self.processes.shutdown()
        return self.exit_codes

    def drain(self, received: Callable[[], int], quiet_s: float = 0.3) -> None:
        """Spin until ``received()`` (a count) has not grown for ``quiet_s``."""
        count, quiet_until = received(), time.monotonic() + quiet_s
        while time.monotonic() < quiet_until:
            self.spin_once(0.05)
            if received() > count:
                count, quiet_until = received(), time.monotonic() + quiet_s

    def logs(self) -> dict[str, str]:
        """Node name -> what its process printed."""
        return {name: path.read_text() for name, path in self.processes.logs.items()}

    def shutdown(self) -> dict[str, int]:
        """Stop the processes (SIGINT), then the harness node; idempotent. Returns the exit
        codes."""
        import rclpy

        codes = self.stop_processes()
        if not self._closed:
            self._closed = True
            self.executor.shutdown()
            self.probe.destroy_node()
            rclpy.try_shutdown(context=self.context)
        return codes

    def __enter__(self) -> ProcessHarness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def in_process_executor(context: Any, kind: str = "single_threaded") -> Any:
    """An rclpy executor of ``context``: ``single_threaded`` or ``events`` (rclpy's
    experimental EventsExecutor).

    The EventsExecutor is built by :func:`dmp_handover.nodes._runtime.events_executor` (the
    node executables' own), which works under a captured stderr too.
    """
    if kind == "single_threaded":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    if kind != "events":
        raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
    from dmp_handover.nodes._runtime import events_executor

    return events_executor(context)
