"""The nodes of a graph configuration in one process (:class:`Graph`) or one process per node
(:func:`build_graph`)."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dmp_handover.errors import InputError
from dmp_handover.orchestration.config import load_graph_config, node_class, node_parameters
from dmp_handover.orchestration.dispatch import (
    MAX_CALLBACKS_PER_IDLE,
    DirectDispatcher,
    executor_batch,
    run_until_idle,
)
from dmp_handover.orchestration.processes import ProcessGraph, process_command


class Graph:
    """Nodes of one process, run by one executor or by a :class:`DirectDispatcher`
    (built by :func:`build_graph`).

    Attributes
    ----------
    nodes : dict
        Node name -> node object.
    executor : rclpy.executors.SingleThreadedExecutor or None
        None when the graph is dispatched directly.
    dispatcher : DirectDispatcher or None
        The direct dispatcher (``build_graph(direct=True)``), else None.
    context : rclpy.context.Context
    """

    def __init__(self, context, executor, nodes: dict[str, Any], owns_context: bool,
                 dispatcher: DirectDispatcher | None = None) -> None:  # fmt: skip
        self.context = context
        self.executor = executor
        self.dispatcher = dispatcher
        self.nodes = nodes
        self._owns_context = owns_context
        self._closed = False

    def node(self, name: str):
        """The node called ``name``."""
        try:
            return self.nodes[name]
        except KeyError:
            raise InputError(f"graph: no node '{name}' (nodes: {', '.join(self.nodes)})") from None

    def create_node(self, cls: type, *args: Any, **kwargs: Any):
        """Create a node of class ``cls`` (arguments as its constructor's) and add it: the
        way to add a node to a graph run by a dispatcher, which must build the node's class.
        """
        if self.dispatcher is not None:
            cls = self.dispatcher.node_class(cls)
        node = cls(*args, **kwargs)
        self.add_node(node)
        return node

    def add_node(self, node) -> None:
        """Add a node created with this graph's ``context`` to its executor (or dispatcher:
        the node must then come from ``dispatcher.node_class``, see :meth:`create_node`)."""
        self.nodes[node.get_name()] = node
        if self.dispatcher is not None:
            self.dispatcher.add_node(node)
        else:
            self.executor.add_node(node)

    def spin_once(self, timeout_s: float | None = 0.0) -> bool:
        """Run at most one ready callback, waiting up to ``timeout_s``; True if one ran.

        Dispatched directly: one round (every callback ready now), without waiting.
        """
        from rclpy.executors import TimeoutException

        if self.dispatcher is not None:
            return self.dispatcher.spin_round() > 0
        try:
            handler, _entity, _node = self.executor.wait_for_ready_callbacks(timeout_sec=timeout_s)
        except TimeoutException:
            return False
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        return True

    def spin_until_idle(self, max_callbacks: int = MAX_CALLBACKS_PER_IDLE) -> int:
        """Run ready callbacks until none is ready; return how many ran.

        In one process, a publication is delivered to the subscriptions of the same context
        before ``publish`` returns, so "no callback ready" means the effects of everything
        published so far have been handled: the step of a deterministic run is complete.

        Raises
        ------
        RuntimeError
            If the graph is still busy after ``max_callbacks`` callbacks.
        """
        if self.dispatcher is not None:
            return self.dispatcher.spin_until_idle(max_callbacks)
        return run_until_idle(lambda: executor_batch(self.spin_once), max_callbacks)

    def spin_for(self, seconds: float) -> None:
        """Spin the executor for ``seconds`` of wall-clock time (live operation)."""
        deadline = time.monotonic() + float(seconds)
        while (left := deadline - time.monotonic()) > 0.0:
            if not self.spin_once(min(left, 0.1)) and self.dispatcher is not None:
                time.sleep(min(left, 0.001))  # nothing ready: let the clocks move on

    def wait_for_connections(self, timeout_s: float = 10.0) -> bool:
        """Wait until every publisher of the graph sees the graph's subscribers of its topic.

        Discovery inside one process is quick but not instantaneous; a deterministic run starts
        only when every connection is up so that no early message is lost. Returns False if
        some connection is still missing after ``timeout_s`` (wall clock). Dispatched
        directly, nothing goes over DDS: True at once.
        """
        if self.dispatcher is not None:
            return True
        expected: dict[str, int] = {}
        for node in self.nodes.values():
            for sub in node.subscriptions:
                expected[sub.topic_name] = expected.get(sub.topic_name, 0) + 1
        publishers = [p for n in self.nodes.values() for p in n.publishers
                      if p.topic_name in expected]  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while True:
            if all(p.get_subscription_count() >= expected[p.topic_name] for p in publishers):
                return True
            if time.monotonic() > deadline:
                return False
            self.spin_once(0.01)

    def call_trigger(self, service: str, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Call a ``std_srvs/Trigger`` service from inside the graph; ``(success, message)``.

        Dispatched directly, the service's callback is called at once and the graph run to
        idle after it.
        """
        from std_srvs.srv import Trigger

        if self.dispatcher is not None:
            try:
                response = self.dispatcher.call_service(service, Trigger.Request())
            except InputError:
                return False, f"service {service} not available"
            return bool(response.success), str(response.message)
        caller = self._caller()
        client = caller.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return False, f"service {service} not available"
            future = client.call_async(Trigger.Request())
            deadline = time.monotonic() + timeout_s
            while not future.done() and time.monotonic() < deadline:
                self.spin_once(0.01)
            if not future.done():
                return False, f"service {service} did not answer within {timeout_s} s"
            response = future.result()
            return bool(response.success), str(response.message)
        finally:
            caller.destroy_client(client)

    def _caller(self):
        from rclpy.node import Node

        caller = self.nodes.get("_orchestration")
        if caller is None:
            caller = Node("orchestration", context=self.context)
            self.nodes["_orchestration"] = caller
            self.executor.add_node(caller)
        return caller

    def shutdown(self) -> None:
        """Destroy every node (closing recorders) and the executor; idempotent."""
        import rclpy

        if self._closed:
            return
        self._closed = True
        if self.dispatcher is not None:
            self.dispatcher.close()
        for node in reversed(list(self.nodes.values())):
            if self.executor is not None:
                self.executor.remove_node(node)
            node.destroy_node()
        if self.executor is not None:
            self.executor.shutdown()
        if self._owns_context:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()



def build_graph(
    config: Mapping[str, Any] | str | Path | None = None,
    context=None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    nodes: list[str] | None = None,
    processes: bool = False,
    workdir: Path | None = None,
    isolated: bool = False,
    direct: bool = False,
) -> Graph | ProcessGraph:
    """Create the nodes of a graph configuration.

    Parameters
    ----------
    config : mapping, path or None
        See :func:`load_graph_config` (default: ``dmp_handover/data/graph.yaml``).
    context : rclpy.context.Context, optional
        In-process only: an initialised context to create the nodes in; default a new one
        (initialised here and shut down by :meth:`Graph.shutdown`).
    overrides : mapping, optional
        Node name -> parameters that replace the configuration's.
    nodes : list of str, optional
        Only these nodes of the configuration.
    processes : bool
        One process per node instead of one executor in this process.
    workdir : Path, optional
        ``processes=True``: where the parameter files and logs go (default: a temporary dir).
    isolated : bool
        In-process with a context created here: discover no other process
        (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` for this context), so that nothing outside can
        publish into the graph or see it. Deterministic runs use it: another ROS process on the
        same domain (a second demo, a test) would otherwise feed its messages in.
    direct : bool
        In-process: run the nodes' callbacks with a :class:`DirectDispatcher` (no executor, no
        DDS between the nodes) instead of a ``SingleThreadedExecutor``. Deterministic runs use
        it: the same callbacks in the same rounds, without rclpy's wait set.

    Returns
    -------
    Graph or ProcessGraph

    Raises
    ------
    InputError
        An unknown node name, a bad configuration; ValueError from a node refusing its
        parameters.
    """
    cfg = load_graph_config(config)
    overrides = dict(overrides or {})
    selected = list(cfg["nodes"]) if nodes is None else list(nodes)
    unknown = [n for n in [*selected, *overrides] if n not in cfg["nodes"]]
    if unknown:
        raise InputError(f"graph: unknown node(s) {unknown} (nodes: {', '.join(cfg['nodes'])})")
    params = {
        name: node_parameters(name, cfg["nodes"][name], cfg["use_sim_time"], overrides.get(name))
        for name in selected
    }
    if processes:
        workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="dmp_handover_"))
        workdir.mkdir(parents=True, exist_ok=True)
        commands = {n: process_command(n, cfg["nodes"][n], params[n], workdir) for n in selected}
        env = dict(os.environ)
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        # Fast DDS's synchronous publishing (rmw_fastrtps' default) sends in the publisher's
        # call: a subscriber that falls behind (the recorder) then stalls dmp_node's cycle (a
        # 304 ms gap measured; 14 ms asynchronous, docs/performance.md). A user's value wins.
        env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
        env["PYTHONUNBUFFERED"] = "1"
        return ProcessGraph(commands, workdir, env)

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    owns_context = context is None
    if isolated and not owns_context:
        raise InputError("isolated: only for a context created by build_graph (context=None)")
    saved_range = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    if isolated:  # read by the middleware when the context and its participant are created
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    if owns_context:
        context = Context()
        rclpy.init(context=context)
    dispatcher = DirectDispatcher() if direct else None
    executor = None if direct else SingleThreadedExecutor(context=context)
    created: dict[str, Any] = {}
    graph = Graph(context, executor, created, owns_context, dispatcher)
    try:
        for name in selected:
            entry = cfg["nodes"][name]
            cls = node_class(entry["module"])
            if dispatcher is not None:
                cls = dispatcher.node_class(cls)
            remaps = [a for s, t in entry["remappings"].items() for a in ("-r", f"{s}:={t}")]
            node = cls(
                node_name=name,
                context=context,
                parameter_overrides=[Parameter(k, value=v) for k, v in params[name].items()],
                cli_args=["--ros-args", *remaps] if remaps else None,
                use_global_arguments=False,
            )
            created[name] = node
            if dispatcher is not None:
                dispatcher.add_node(node)
            else:
                executor.add_node(node)
    except BaseException:
        graph.shutdown()
        raise
    finally:
        if isolated:
            if saved_range is None:
                os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
            else:
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved_range
    return graph


