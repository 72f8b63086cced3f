"""Building and running the dmp_handover node graph from Python, without launch files.

:func:`build_graph` reads a graph configuration (``config/graph.yaml`` by default: node names,
executables, parameter files, parameters, remappings) and creates the nodes

- in this process, every node in one ``SingleThreadedExecutor`` of one ``Context``
  (:class:`Graph`), or run by a :class:`DirectDispatcher` (``direct=True``), which calls the
  nodes' callbacks itself in the executor's order and passes their messages without DDS, or
- one process per node (``processes=True``, :class:`ProcessGraph`), each started like
  ``ros2 run dmp_handover <executable>`` in its own process group and stopped with SIGINT.

Users can import it in their own scripts::

    from dmp_handover.orchestration import build_graph

    with build_graph(overrides={"bag_replay": {"bag": "bags/seq01"}}) as graph:
        graph.spin_for(10.0)

:func:`run_demo` is ``dmp-handover demo``: the recording is replayed in deterministic mode (the
replay advances simulated time by a fixed step and the graph then runs until no callback is
ready, so the result does not depend on the machine's speed; the callbacks are dispatched
directly, about 10x faster than through the executor and with the same result), the robot is
recorded, compared with the recorded receiver (the metrics of CONTRACTS.md section 5), and
figures are written. The real-time mode runs one process per node over DDS.
"""

from __future__ import annotations

import copy
import functools
import importlib
import inspect
import json
import operator
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from dmp_handover.errors import InputError

#: Executable name -> module that defines its node class (the console scripts of setup.py).
NODE_MODULES: dict[str, str] = {
    "bag_replay": "dmp_handover.nodes.bag_replay",
    "skeleton_adapter": "dmp_handover.nodes.skeleton_adapter",
    "dmp_node": "dmp_handover.nodes.dmp_node",
    "lwr_driver": "dmp_handover.nodes.lwr_driver",
    "robot_recorder": "dmp_handover.nodes.recorder",
}
DEFAULT_GRAPH_FILE = "graph.yaml"
#: The lwr_driver parameter holding its initial joint positions (rad).
DRIVER_INITIAL_POSTURE = "initial_posture"
#: Bound on the callbacks one :meth:`Graph.spin_until_idle` may run (a graph that never goes
#: idle, e.g. a zero-period timer, is a configuration error, reported instead of hanging).
MAX_CALLBACKS_PER_IDLE = 100_000
STOP_TIMEOUT_S = 10.0


# ---------------------------------------------------------------------------------- config
def _load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with libyaml's parser when PyYAML has it (the same safe constructor
    and resolver; 10-20x faster: a parameter file in 0.3 ms instead of 5)."""
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def load_graph_config(config: Mapping[str, Any] | str | Path | None = None) -> dict[str, Any]:
    """The graph configuration as a dictionary, checked.

    Parameters
    ----------
    config : mapping, path or None
        A dictionary shaped like ``config/graph.yaml``, a path to such a YAML file, or None for
        the bundled ``config/graph.yaml``.

    Returns
    -------
    dict
        A deep copy with ``nodes`` (name -> node entry), ``use_sim_time`` and ``demo``.

    Raises
    ------
    InputError
        If the file cannot be read or an entry is malformed (the message names it).
    """
    from dmp_handover.resources import config_dir, config_file

    if config is None:
        config = config_file(DEFAULT_GRAPH_FILE)
    if isinstance(config, str | Path):
        path = Path(config)
        try:
            data = _load_yaml(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(f"graph config {path}: cannot be read ({exc})") from exc
        base_dir = path.parent
    else:
        data = copy.deepcopy(dict(config))
        base_dir = config_dir()
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict) or not data["nodes"]:
        raise InputError("graph config: expected a mapping with a non-empty 'nodes' mapping")
    nodes = {}
    for name, entry in data["nodes"].items():
        entry = {} if entry is None else entry
        if not isinstance(entry, dict):
            raise InputError(f"graph config: node '{name}' must be a mapping")
        keys = {"executable", "module", "params_file", "params_files", "parameters", "remappings"}
        unknown = set(entry) - keys
        if unknown:
            raise InputError(f"graph config: node '{name}' has unknown keys {sorted(unknown)}")
        executable = entry.get("executable", name)
        if "module" not in entry and executable not in NODE_MODULES:
            raise InputError(
                f"graph config: node '{name}': unknown executable '{executable}' (one of "
                f"{', '.join(NODE_MODULES)}, or give 'module')"
            )
        parameters = entry.get("parameters") or {}
        remappings = entry.get("remappings") or {}
        if not isinstance(parameters, dict) or not isinstance(remappings, dict):
            raise InputError(f"graph config: node '{name}': parameters and remappings are mappings")
        files = entry.get("params_file") or entry.get("params_files") or []
        params_files = []
        for item in [files] if isinstance(files, str | Path) else list(files):
            path = Path(item)
            path = path if path.is_absolute() else base_dir / path
            if not path.is_file():
                raise InputError(f"graph config: node '{name}': params_file {path} not found")
            params_files.append(path)
        nodes[str(name)] = {
            "executable": executable,
            "module": entry.get("module", NODE_MODULES.get(executable)),
            "params_files": params_files,
            "parameters": dict(parameters),
            "remappings": {str(k): str(v) for k, v in remappings.items()},
        }
    return {
        "nodes": nodes,
        "use_sim_time": bool(data.get("use_sim_time", False)),
        "demo": dict(data.get("demo") or {}),
    }


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter mappings as ROS names: ``{"safety": {"jerk": 0.0}}`` -> ``safety.jerk``."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def params_from_file(path: Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (and of ``/**``) in a ROS 2 parameter file."""
    try:
        data = _load_yaml(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(f"params_file {path}: cannot be read ({exc})") from exc
    values: dict[str, Any] = {}
    for key in ("/**", node_name, "/" + node_name):
        section = data.get(key) if isinstance(data, dict) else None
        if isinstance(section, dict):
            values.update(_flatten(section.get("ros__parameters") or {}))
    return values


def node_class(module_name: str) -> type:
    """The ``rclpy.node.Node`` subclass a node module defines (``module:Class`` also accepted).

    Raises
    ------
    InputError
        If the module cannot be imported or defines no (or several) node classes.
    """
    from rclpy.node import Node

    module_name, _, class_name = module_name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"node module {module_name}: cannot be imported ({exc})") from exc
    if class_name:
        return getattr(module, class_name)
    classes = [
        obj for obj in vars(module).values()
        if inspect.isclass(obj) and issubclass(obj, Node) and obj.__module__ == module.__name__
    ]  # fmt: skip
    if len(classes) != 1:
        raise InputError(
            f"node module {module_name}: expected one Node subclass, found "
            f"{[c.__name__ for c in classes]} (write 'module: {module_name}:ClassName')"
        )
    return classes[0]


def _typed(value: Any, default: Any) -> Any:
    """A YAML value converted to the ROS type of a declared default (int 500 -> 500.0)."""
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and value and any(isinstance(v, float) for v in value):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def node_parameters(
    name: str, entry: Mapping[str, Any], use_sim_time: bool, overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The parameters one node gets: params_file, then ``parameters``, then ``overrides``."""
    values: dict[str, Any] = {}
    for path in entry.get("params_files", ()):
        values.update(params_from_file(path, name))
    values.update(_flatten(entry.get("parameters") or {}))
    values.update(_flatten(overrides or {}))
    if use_sim_time:
        values.setdefault("use_sim_time", True)
    declared = declared_defaults(str(entry["module"])) or {}
    return {k: _typed(v, declared.get(k)) for k, v in values.items()}


def declared_defaults(module_name: str) -> dict[str, Any] | None:
    """Parameter name -> default of the ``ParameterSpec`` tables a node module defines."""
    from dmp_handover.nodes._runtime import ParameterSpec

    try:
        module = importlib.import_module(module_name.partition(":")[0])
    except ImportError:
        return None
    defaults: dict[str, Any] = {}
    for value in vars(module).values():
        if isinstance(value, tuple) and value and all(isinstance(v, ParameterSpec) for v in value):
            defaults.update({spec.name: spec.default for spec in value})
    return defaults


# ---------------------------------------------------------------------------------- direct dispatch
#: Plain-CDR size (and alignment) of the IDL primitive types, by rosidl_parser's names.
_CDR_PRIMITIVES: dict[str, int] = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2, "short": 2, "unsigned short": 2,
    "int32": 4, "uint32": 4, "long": 4, "unsigned long": 4, "float": 4,
    "int64": 8, "uint64": 8, "long long": 8, "unsigned long long": 8, "double": 8,
}  # fmt: skip
#: Node methods that change what the dispatcher routes (it rebuilds its tables after them).
_STRUCTURE_METHODS = (
    "create_publisher", "create_subscription", "create_timer", "create_service",
    "destroy_publisher", "destroy_subscription", "destroy_timer", "destroy_service",
)  # fmt: skip


def _string_end(value: str, offset: int) -> int:
    """Offset after a CDR string at ``offset``: aligned uint32 length, UTF-8 bytes, NUL."""
    size = len(value) if value.isascii() else len(value.encode("utf-8"))
    return ((offset + 3) & -4) + 5 + size


@functools.cache
def _cdr_sizer(msg_class: type) -> Callable[[Any, int], int] | None:
    """``(message, offset) -> offset after it`` in plain CDR (XCDR1, as rmw_fastrtps writes),
    or None if the type has a field this does not size (wide strings, long double).

    Offsets count from the start of the payload (after the 4-byte encapsulation header); each
    primitive is aligned to its size, a string or sequence length to 4, the elements of an
    empty sequence not at all (Fast CDR writes nothing for them). A structure without fields
    is one byte (rosidl's ``structure_needs_at_least_one_member``).
    """
    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class

    def element(kind: Any) -> Callable[[Any, int], int] | None:
        if isinstance(kind, idl.BasicType):
            size = _CDR_PRIMITIVES.get(kind.typename)
            if size is None:
                return None
            return lambda _value, offset: ((offset + size - 1) & -size) + size
        if isinstance(kind, idl.AbstractString):
            return _string_end
        if isinstance(kind, idl.NamespacedType):
            return _cdr_sizer(message_class("/".join([*kind.namespaces, kind.name])))
        return None

    def member(kind: Any) -> Callable[[Any, int], int] | None:
        if not isinstance(kind, idl.AbstractNestedType):
            return element(kind)
        counted = isinstance(kind, idl.AbstractSequence)  # a sequence starts with its length
        if isinstance(kind.value_type, idl.BasicType):
            size = _CDR_PRIMITIVES.get(kind.value_type.typename)
            if size is None:
                return None

            def primitives(value: Any, offset: int) -> int:
                if counted:
                    offset = ((offset + 3) & -4) + 4
                n = len(value)
                return ((offset + size - 1) & -size) + n * size if n else offset

            return primitives
        each = element(kind.value_type)
        if each is None:
            return None

        def items(value: Any, offset: int) -> int:
            if counted:
                offset = ((offset + 3) & -4) + 4
            for item in value:
                offset = each(item, offset)
            return offset

        return items

    names = list(msg_class.get_fields_and_field_types())
    sizers = [member(kind) for kind in msg_class.SLOT_TYPES]
    if any(s is None for s in sizers):
        return None
    if not names:
        return lambda _message, offset: offset + 1
    fields = [(operator.attrgetter(n), s) for n, s in zip(names, sizers, strict=True)]

    def size_of(message: Any, offset: int) -> int:
        for get, sizer in fields:
            offset = sizer(get(message), offset)
        return offset

    return size_of


@functools.cache
def _may_be_oversized(msg_class: type) -> bool:
    """Whether rmw_fastrtps' size estimate can exceed a message of this type: an empty
    sequence of 8-byte numbers (its elements aligned although there are none) and a structure
    without fields (estimated 4 bytes, written as 1) are sized wrong."""
    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class

    if not msg_class.SLOT_TYPES:
        return True
    for kind in msg_class.SLOT_TYPES:
        value = kind.value_type if isinstance(kind, idl.AbstractNestedType) else kind
        if isinstance(value, idl.NamespacedType):
            if _may_be_oversized(message_class("/".join([*value.namespaces, value.name]))):
                return True
        elif isinstance(kind, idl.AbstractSequence) and isinstance(value, idl.BasicType):
            if _CDR_PRIMITIVES.get(value.typename, 8) >= 8:
                return True
    return False


def serialize_cdr(message: Any) -> bytes:
    """The CDR bytes of a ROS message as a raw DDS subscription receives them.

    rclpy's ``serialize_message`` gives the same bytes, but its buffer has the length of
    rmw_fastrtps' size *estimate*, which aligns the elements of an empty sequence of 8-byte
    numbers as if there were some: a ``JointState`` without efforts comes out 4 bytes too long,
    which ``rosbags`` refuses ("CDR message size mismatch"). For the types where that can
    happen, the exact length is computed from the message's fields and the bytes cut to it.

    Raises
    ------
    RuntimeError
        If the computed length exceeds rclpy's buffer (a type this sizing gets wrong).
    """
    from rclpy.serialization import serialize_message

    return _exact_cdr(serialize_message(message), message)


def _exact_cdr(data: bytes, message: Any) -> bytes:
    """rclpy's serialisation ``data`` of ``message`` cut to the length of its CDR."""
    cls = type(message)
    if not _may_be_oversized(cls):
        return data
    sizer = _cdr_sizer(cls)
    if sizer is None:  # wide strings: rclpy's bytes as they are
        return data
    end = 4 + sizer(message, 0)
    if end > len(data):
        raise RuntimeError(
            f"serialize_cdr: {cls.__name__} sized {end} bytes, more than rclpy's {len(data)}"
        )
    return data[:end] if end < len(data) else data


def run_until_idle(batch: Callable[[], int], max_callbacks: int = MAX_CALLBACKS_PER_IDLE) -> int:
    """Run ``batch()`` (it runs what is ready and returns how many callbacks that was) until a
    batch runs none; return the callbacks run in all.

    Raises
    ------
    RuntimeError
        If the graph is still busy after ``max_callbacks`` callbacks.
    """
    total = 0
    while total < max_callbacks:
        ran = batch()
        if ran == 0:
            return total
        total += ran
    raise RuntimeError(f"graph still busy after {max_callbacks} callbacks")


def executor_batch(spin_once: Callable[[float], bool]) -> int:
    """One batch of an rclpy executor: ``spin_once(0.0)`` until it finds nothing ready.

    rclpy's executor ends each batch of ready callbacks with a TimeoutException when the
    timeout is 0, even after work: idle is a batch that found nothing ready.
    """
    ran = 0
    while spin_once(0.0):
        ran += 1
    return ran


def _run_callback(callback: Callable[..., Any], *args: Any) -> None:
    """Call a node callback; a coroutine callback must finish without awaiting anything."""
    result = callback(*args)
    if inspect.iscoroutine(result):
        try:
            result.send(None)
        except StopIteration:
            return
        result.close()
        raise RuntimeError(
            f"callback {getattr(callback, '__qualname__', callback)} awaits: the direct "
            "dispatcher runs callbacks to completion (use the executor for it)"
        )


class DirectDispatcher:
    """Run the callbacks of in-process nodes directly, without rclpy's executor or DDS.

    What a ``SingleThreadedExecutor`` over one process's DDS does, with the same order, minus
    the wait set it builds for every callback (about 330 us; 65 % of a deterministic demo):

    - **Rounds.** A round collects the timers that are ready (on their own clocks) and the
      subscriptions that hold a message, node by node in the order the nodes were added and,
      within a node, timers then subscriptions in creation order (the order in which rclpy's
      executor visits them), and then runs them: a timer is called if still ready, a
      subscription takes its oldest message. What a round publishes is handled in the next
      rounds, as a message that arrives after the executor's wait is handled after its next
      wait. :meth:`spin_until_idle` runs rounds until one finds nothing to do.
    - **Messages.** ``publish`` of every publisher of the nodes is replaced while the
      dispatcher runs: a message goes to the queue of every subscription of the nodes on the
      same topic, of the same type and with a compatible QoS (``rclpy.qos.qos_check_compatible``),
      kept to that subscription's history depth; nothing goes over DDS. A raw subscription gets
      the CDR bytes (:func:`serialize_cdr`); a typed one its own copy (those bytes
      deserialised), so a publisher may refill its message object after ``publish`` as rclpy
      allows; the nodes' time sources get ``/clock`` messages as they are (they only read them).
      Bytes published (``bag_replay``) are deserialised for typed subscriptions.
    - **Services** are called with :meth:`call_service`. Clients, guard conditions and
      waitables (QoS events) of the nodes are not run, and a callback that takes message info
      is refused: no node of the package uses them in its graph.

    Subscriptions, timers, publishers and services that the nodes create or destroy while the
    dispatcher runs are picked up (their ``create_*``/``destroy_*`` methods are watched).

    Parameters
    ----------
    nodes : iterable of rclpy.node.Node
        The nodes, in the order their callbacks run within a round.
    """

    def __init__(self, nodes: Iterable[Any] = ()) -> None:
        from rclpy.exceptions import InvalidHandle
        from rclpy.serialization import deserialize_message, serialize_message

        self._nodes: list[Any] = []
        self._queues: dict[Any, deque] = {}
        # per node: ((timer, its handle), ...), ((subscription, its queue), ...)
        self._plan: tuple[tuple[tuple[tuple[Any, Any], ...], tuple[tuple[Any, deque], ...]], ...]
        self._plan = ()
        self._targets: dict[Any, tuple[tuple[deque, bool, type, bool], ...]] = {}
        self._hooked: dict[Any, Any] = {}  # publisher -> its node (publish replaced)
        self._serialize, self._deserialize = serialize_message, deserialize_message
        self._invalid_handle = InvalidHandle
        self._generation = 0  # tables rebuilt so many times
        self._closed = False
        self.callbacks_run = 0
        for node in nodes:
            self.add_node(node)

    @property
    def nodes(self) -> list[Any]:
        """The nodes, in round order."""
        return list(self._nodes)

    def add_node(self, node: Any) -> None:
        """Dispatch ``node``'s callbacks too (after those of the nodes added before)."""
        if self._closed:
            raise RuntimeError("dispatcher closed")
        if node in self._nodes:
            return
        for name in _STRUCTURE_METHODS:
            setattr(node, name, self._watched(getattr(node, name)))
        self._nodes.append(node)
        self._rebuild()  # its publishers publish here from now on

    def _watched(self, method: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(method)
        def watched(*args: Any, **kwargs: Any) -> Any:
            try:
                return method(*args, **kwargs)
            finally:  # at once: a publisher created in a callback may publish before it returns
                if not self._closed:
                    self._rebuild()

        return watched

    # -- routing tables ---------------------------------------------------------------------
    def _rebuild(self) -> None:
        from rclpy.qos import HistoryPolicy, QoSCompatibility, qos_check_compatible
        from rclpy.subscription import Subscription
        from rclpy.time_source import TimeSource

        self._generation += 1
        queues: dict[Any, deque] = {}
        by_topic: dict[str, list[Any]] = {}
        plan = []
        for node in self._nodes:
            subscriptions = []
            for sub in node.subscriptions:
                if sub._callback_type is not Subscription.CallbackType.MessageOnly:
                    raise RuntimeError(
                        f"{node.get_name()}: the callback of {sub.topic_name} takes message "
                        "info, which the direct dispatcher does not provide"
                    )
                queue = self._queues.get(sub)
                if queue is None:
                    qos = sub.qos_profile
                    keep_all = qos.history == HistoryPolicy.KEEP_ALL
                    queue = deque(maxlen=None if keep_all else max(1, int(qos.depth)))
                queues[sub] = queue
                subscriptions.append((sub, queue))
                by_topic.setdefault(sub.topic_name, []).append(sub)
            plan.append((tuple((t, t.handle) for t in node.timers), tuple(subscriptions)))
        targets: dict[Any, tuple[tuple[deque, bool, type, bool], ...]] = {}
        for node in self._nodes:
            for pub in node.publishers:
                if pub not in self._hooked:
                    pub.publish = functools.partial(self._publish, pub)
                    self._hooked[pub] = node
                matched = []
                for sub in by_topic.get(pub.topic_name, ()):
                    if sub.msg_type is not pub.msg_type:
                        continue  # DDS matches a topic's endpoints of one type only
                    compatible, _reason = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                    if compatible == QoSCompatibility.ERROR:
                        continue
                    trusted = isinstance(getattr(sub.callback, "__self__", None), TimeSource)
                    matched.append((queues[sub], bool(sub.raw), sub.msg_type, trusted))
                targets[pub] = tuple(matched)
        self._queues, self._plan, self._targets = queues, tuple(plan), targets

    def _publish(self, pub: Any, msg: Any) -> None:
        if isinstance(msg, pub.msg_type):
            data = None
        elif isinstance(msg, bytes):
            data = msg
        else:  # as rclpy's Publisher.publish
            raise TypeError(f"Expected {pub.msg_type}, got {type(msg)}")
        for queue, raw, msg_type, trusted in self._targets.get(pub, ()):
            if trusted and data is None:
                queue.append(msg)
                continue
            if data is None:  # the bytes DDS would carry: a snapshot of the message now
                data = _exact_cdr(self._serialize(msg), msg)
            queue.append(data if raw else self._deserialize(data, msg_type))

    # -- running --------------------------------------------------------------------------------
    def spin_round(self) -> int:
        """Run one round (see the class docstring); return how many callbacks ran."""
        if self._closed:
            raise RuntimeError("dispatcher closed")
        invalid = self._invalid_handle
        generation = self._generation
        batch: list[tuple[Any, Any]] = []  # (timer, handle) or (subscription, queue)
        for timers, subscriptions in self._plan:
            for timer, handle in timers:
                try:
                    if handle.is_timer_ready():
                        batch.append((timer, handle))
                except invalid:  # destroyed
                    continue
            for sub, queue in subscriptions:
                if queue:
                    batch.append((sub, queue))
        ran = 0
        for entity, held in batch:
            if held.__class__ is deque:  # a subscription and its queue
                if not held or (
                    generation != self._generation and self._queues.get(entity) is not held
                ):
                    continue  # emptied, or its subscription destroyed by an earlier callback
                _run_callback(entity.callback, held.popleft())
            else:  # a timer and its handle
                try:
                    with held:
                        if not held.is_timer_ready():  # cancelled meanwhile
                            continue
                        held.call_timer()
                except invalid:
                    continue
                _run_callback(entity.callback)
            ran += 1
        self.callbacks_run += ran
        return ran

    def spin_until_idle(self, max_callbacks: int = MAX_CALLBACKS_PER_IDLE) -> int:
        """Run rounds until one runs nothing; return how many callbacks ran.

        Raises
        ------
        RuntimeError
            If the nodes are still busy after ``max_callbacks`` callbacks.
        """
        return run_until_idle(self.spin_round, max_callbacks)

    def call_service(self, name: str, request: Any = None) -> Any:
        """Call a service of the nodes and run the graph to idle after it; return the response.

        Parameters
        ----------
        name : str
            The service's name; a relative name is taken in the root namespace
            (``dmp/start`` is ``/dmp/start``).
        request : optional
            The request (default: an empty request of the service's type).

        Raises
        ------
        InputError
            If no node offers the service.
        """
        wanted = "/" + name.lstrip("/")
        for node in self._nodes:
            for srv in node.services:
                if srv.service_name == wanted:
                    request = srv.srv_type.Request() if request is None else request
                    response = srv.callback(request, srv.srv_type.Response())
                    self.spin_until_idle()
                    return response
        raise InputError(f"service {name}: no node of the graph offers it")

    def close(self) -> None:
        """Give the nodes their own ``publish`` and ``create_*`` methods back; idempotent.

        Messages still queued are dropped; the nodes can then be spun by an executor again.
        """
        if self._closed:
            return
        self._closed = True
        for pub in self._hooked:
            pub.__dict__.pop("publish", None)
        for node in self._nodes:
            for name in _STRUCTURE_METHODS:
                node.__dict__.pop(name, None)
        self._hooked.clear()
        self._queues.clear()
        self._targets = {}
        self._plan = ()


# ---------------------------------------------------------------------------------- in-process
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

    def add_node(self, node) -> None:
        """Add a node created with this graph's ``context`` to its executor (or dispatcher)."""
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


# ---------------------------------------------------------------------------------- processes
def executable_path(executable: str) -> Path:
    """Where an executable is: next to this Python (venv ``bin``, colcon ``lib/dmp_handover``)
    or on ``PATH``.

    Raises
    ------
    InputError
        If it is nowhere.
    """
    here = Path(sys.argv[0]).resolve().parent if sys.argv and sys.argv[0] else None
    for directory in filter(None, (Path(sys.prefix) / "bin", here)):
        candidate = directory / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(executable)
    if found is None:
        raise InputError(f"executable '{executable}' not found (pip install or colcon build)")
    return Path(found)


class ProcessGraph:
    """One process per node (built by :func:`build_graph` with ``processes=True``).

    Each node runs its executable with ``--ros-args`` (node name, remappings, a parameter file
    written for it) in its own process group; :meth:`shutdown` sends SIGINT to each group (the
    nodes end cleanly) and kills what is left after a time-out.
    """

    def __init__(self, commands: dict[str, list[str]], workdir: Path, env: dict[str, str]):
        self.commands = commands
        self.workdir = workdir
        self.processes: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        for name, command in commands.items():
            log = workdir / f"{name}.log"
            self.logs[name] = log
            with log.open("w") as handle:
                self.processes[name] = subprocess.Popen(
                    command, stdout=handle, stderr=subprocess.STDOUT, env=env,
                    start_new_session=True,
                )  # fmt: skip

    def running(self) -> dict[str, bool]:
        """Node name -> whether its process is still running."""
        return {name: p.poll() is None for name, p in self.processes.items()}

    def spin_for(self, seconds: float) -> None:
        """Let the processes run for ``seconds``; raise if one of them ends meanwhile."""
        deadline = time.monotonic() + float(seconds)
        while time.monotonic() < deadline:
            ended = [n for n, alive in self.running().items() if not alive]
            if ended:
                raise RuntimeError(
                    f"node process(es) ended: {', '.join(ended)} (logs in {self.workdir})"
                )
            time.sleep(0.05)

    def shutdown(self, timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int]:
        """SIGINT every process group, wait, kill leftovers; return the exit codes."""
        for process in self.processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        codes = {}
        for name, process in self.processes.items():
            try:
                codes[name] = process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                codes[name] = process.wait()
        return codes

    def __enter__(self) -> ProcessGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def _process_command(name: str, entry: Mapping[str, Any], parameters: Mapping[str, Any],
                     workdir: Path) -> list[str]:  # fmt: skip
    params_file = workdir / f"{name}.params.yaml"
    params_file.write_text(yaml.safe_dump({name: {"ros__parameters": dict(parameters)}}))
    command = [str(executable_path(entry["executable"])), "--ros-args", "-r", f"__node:={name}",
               "--params-file", str(params_file)]  # fmt: skip
    for source, target in entry["remappings"].items():
        command += ["-r", f"{source}:={target}"]
    return command


# ---------------------------------------------------------------------------------- building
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
        See :func:`load_graph_config` (default: ``config/graph.yaml``).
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
        commands = {n: _process_command(n, cfg["nodes"][n], params[n], workdir) for n in selected}
        env = dict(os.environ)
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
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


# ---------------------------------------------------------------------------------- the demo
@dataclass
class DemoSetup:
    """Where everything stands for a replay of one recording (CONTRACTS.md sections 2, 3)."""

    bag: Path
    base_in_mocap: Any  # Transform: lwr_base in mocap (the receiver's shoulder)
    camera_in_base: Any  # Transform: depth_camera_link in lwr_base
    camera_from: str  # "recording" or "config"
    initial_posture: np.ndarray  # (7,) rad, the robot's posture at the start
    initial_tool: np.ndarray  # (3,) m in lwr_base, where that puts the tool
    initial_error_m: float  # distance from the receiver's hand at the start (IK error)
    receiver_onset_s: float | None  # when the receiver started moving (recording clock)
    exchange_time_s: float
    first_ns: int  # log time of the bag's first message (the recording clock's zero)
    has_skeleton: bool


def demo_setup(bag: Path, demo_config: Mapping[str, Any] | None = None) -> DemoSetup:
    """Place the robot and the camera for a replay of ``bag``.

    - ``lwr_base`` at the receiver's shoulder at the start of the recording, z up, x toward the
      giver's shoulder (CONTRACTS.md section 3), computed as ``dmp-handover learn`` and
      ``evaluate`` do (:func:`dmp_handover.experiment.learn.robot_frame_in_mocap`);
    - the camera from the recording's ``camera_in_mocap`` when it has one (section 2), else
      the configuration's ``camera_in_lwr_base``;
    - the robot's initial posture: the inverse kinematics of the receiver's hand at the start
      of the recording (palm toward the giver), so the robot starts where the human it replaces
      started.

    Raises
    ------
    RecordingError
        If the recording lacks what the demo needs (hands, shoulders).
    """
    from dmp_handover.experiment.learn import exchange_time_of, robot_frame_in_mocap
    from dmp_handover.experiment.metrics import smooth_track
    from dmp_handover.kinematics import LwrKinematics
    from dmp_handover.perception import detect_onset
    from dmp_handover.recordings import load_recording
    from dmp_handover.transforms import Transform

    demo_config = dict(demo_config or {})
    rec = load_recording(Path(bag))
    base_in_mocap = robot_frame_in_mocap(rec, "receiver")
    to_base = base_in_mocap.inverse()
    if rec.camera_in_mocap is not None:
        position, orientation = rec.camera_in_mocap
        camera_in_base = to_base @ Transform.from_pose(position, orientation)
        camera_from = "recording"
    else:
        default = demo_config.get("camera_in_lwr_base") or {}
        camera_in_base = Transform.from_pose(
            default.get("position", [0.0, 0.0, 0.4]),
            default.get("orientation", [-0.5, 0.5, -0.5, 0.5]),
        )
        camera_from = "config"
    receiver = rec.marker("receiver", "hand")
    giver = rec.marker("giver", "hand")
    receiver_base = to_base.apply(receiver.position)
    start_hand = smooth_track(receiver.t, receiver_base, [receiver.t[0]])[0]
    giver_start = to_base.apply(smooth_track(giver.t, giver.position, [giver.t[0]]))[0]
    k = LwrKinematics()
    toward = (giver_start - start_hand) * np.array([1.0, 1.0, 0.0])
    rotation = k.handover_rotation(toward if np.linalg.norm(toward) > 1e-3 else [1.0, 0.0, 0.0])
    ik = k.inverse_result(start_hand, k.ready_posture(), rotation=rotation)
    onset = detect_onset(receiver.t, receiver.position)
    exchange, _source = exchange_time_of(rec)
    return DemoSetup(
        bag=Path(bag),
        base_in_mocap=base_in_mocap,
        camera_in_base=camera_in_base,
        camera_from=camera_from,
        initial_posture=np.asarray(ik.q, dtype=float),
        initial_tool=k.forward(ik.q)[:3, 3].copy(),
        initial_error_m=float(ik.position_error_m),
        receiver_onset_s=None if onset is None else float(onset),
        exchange_time_s=float(exchange),
        first_ns=int(rec.start_time_ns),  # the recording clock's zero, as bag_replay's
        has_skeleton=rec.skeleton is not None,
    )


@dataclass
class RobotRun:
    """What the robot did, read back from the recorded bag (recording clock, ``lwr_base``)."""

    t_tool: np.ndarray  # (N,) s
    tool: np.ndarray  # (N, 3) m, lwr/ee_pose
    t_joints: np.ndarray  # (M,) s
    joints: np.ndarray  # (M, 7) rad, joint_states
    t_setpoint: np.ndarray  # (S,) s, dmp/cartesian_setpoint (only while a motion runs)
    setpoint: np.ndarray  # (S, 3) m
    t_hand: np.ndarray  # (H,) s, human/hand as dmp_node saw it
    hand: np.ndarray  # (H, 3) m


def read_robot_run(path: Path, first_ns: int, joint_names: tuple[str, ...]) -> RobotRun:
    """Read the recorder's bag: stamps (simulated time) on the recording's clock.

    The messages are decoded with ``rosbags`` and the ROS 2 Jazzy definitions (a PoseStamped
    in 6 us against rclpy's 24 us); one they refuse is decoded by rclpy.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    from rosbags.serde import SerdeError
    from sensor_msgs.msg import JointState

    from dmp_handover.nodes.bag_replay import raw_messages
    from dmp_handover.recordings.bag import jazzy_typestore

    store = jazzy_typestore()
    types = {"/joint_states": JointState}
    series: dict[str, tuple[list[float], list[Any]]] = {
        t: ([], []) for t in ("/lwr/ee_pose", "/joint_states", "/dmp/cartesian_setpoint",
                              "/human/hand")
    }  # fmt: skip
    for raw in raw_messages(path, topics=list(series)):
        times, values = series[raw.topic]
        try:
            msg = store.deserialize_cdr(raw.data, raw.msgtype)
        except (SerdeError, KeyError, ValueError):
            msg = deserialize_message(raw.data, types.get(raw.topic, PoseStamped))
        if raw.topic == "/joint_states":
            if list(msg.name) != list(joint_names):
                index = {n: i for i, n in enumerate(msg.name)}
                values.append([msg.position[index[n]] for n in joint_names])
            else:
                values.append(list(msg.position))
        else:
            p = msg.pose.position
            values.append([p.x, p.y, p.z])
        stamp = msg.header.stamp
        times.append((stamp.sec * 1_000_000_000 + stamp.nanosec - first_ns) * 1e-9)

    def arrays(topic: str, width: int) -> tuple[np.ndarray, np.ndarray]:
        times, values = series[topic]
        t = np.asarray(times, dtype=float)
        v = np.asarray(values, dtype=float).reshape(-1, width)
        previous = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
        keep = t > previous  # strictly increasing stamps (a repeated message is dropped)
        return t[keep], v[keep]

    t_tool, tool = arrays("/lwr/ee_pose", 3)
    t_joints, joints = arrays("/joint_states", len(joint_names))
    t_set, setpoint = arrays("/dmp/cartesian_setpoint", 3)
    t_hand, hand = arrays("/human/hand", 3)
    return RobotRun(t_tool, tool, t_joints, joints, t_set, setpoint, t_hand, hand)


@dataclass
class DemoResult:
    """What :func:`run_demo` measured and wrote."""

    out_dir: Path
    metrics: dict[str, Any]
    figures: list[Path] = field(default_factory=list)
    setup: DemoSetup | None = None
    run: RobotRun | None = None
    reference: Any = None  # evaluate's DrivenPath of the same formulation on the same bag


def _demo_overrides(setup: DemoSetup, out_dir: Path, demo_cfg: Mapping[str, Any],
                    mode: str) -> dict[str, dict[str, Any]]:  # fmt: skip
    if mode == "deterministic":
        replay = {"deterministic": True, "autoplay": False, "delay_s": 0.0,
                  "clock_step": float(demo_cfg.get("clock_step_s", 0.002))}  # fmt: skip
    else:  # real time: /clock every millisecond so that a 500 Hz timer on it can keep its rate
        replay = {"deterministic": False, "autoplay": True, "rate": 1.0, "clock_period_s": 0.001,
                  "delay_s": float(demo_cfg.get("realtime_delay_s", 1.0))}  # fmt: skip
    return {
        "bag_replay": {"bag": str(setup.bag), "loop": False, **replay},
        "skeleton_adapter": {
            "camera_position": [float(v) for v in setup.camera_in_base.translation],
            "camera_orientation": [float(v) for v in setup.camera_in_base.quaternion],
        },
        "dmp_node": {"auto_start": demo_cfg.get("start", "receiver_onset") == "auto"},
        "lwr_driver": {DRIVER_INITIAL_POSTURE: [float(v) for v in setup.initial_posture]},
        "robot_recorder": {"output": str(out_dir / "robot")},
    }


def run_demo(
    bag: Path | None = None,
    out_dir: Path = Path("out/demo"),
    config: Mapping[str, Any] | str | Path | None = None,
    start: str | None = None,
    mode: str = "deterministic",
    progress: bool = True,
    figures: bool = True,
    quiet: bool = False,
    dispatch: str = "direct",
) -> DemoResult:
    """``dmp-handover demo``: the whole graph over a recording, recorded and evaluated.

    The giver's skeleton of the recording goes through ``skeleton_adapter`` to ``dmp_node``,
    whose setpoints drive ``lwr_driver``; ``robot_recorder`` records the robot's topics into
    ``DIR/robot``. The replay is deterministic (simulated time advanced by
    ``demo.clock_step_s`` per step, every callback run before the next step, by a
    :class:`DirectDispatcher`) so the result does not depend on the machine's speed. Then the
    robot's tool path is compared with the recorded receiver (CONTRACTS.md section 5) and with
    ``evaluate``'s path of the same formulation on the same recording.

    Parameters
    ----------
    bag : Path, optional
        The recording (default: the bundled demonstration).
    out_dir : Path
        Output directory: ``metrics.json``, ``robot/``, ``demo_*.png``. ``robot/`` must not
        exist yet (it is replaced if it holds a previous demo's bag).
    config : mapping or path, optional
        Graph configuration (default ``config/graph.yaml``).
    start : str, optional
        ``receiver_onset`` or ``auto`` (default: the configuration's ``demo.start``).
    mode : str
        ``deterministic`` (default: simulated time stepped, independent of the machine's
        speed) or ``realtime`` (the recording played at its own speed, ``/clock`` every
        millisecond: measures the control rate the node holds on this machine).
    progress, figures, quiet : bool
        Progress bar on stderr; write the figures; do not print the metrics.
    dispatch : str
        Deterministic mode: ``direct`` (default: the nodes' callbacks run by a
        :class:`DirectDispatcher`, no DDS between them) or ``executor`` (rclpy's
        ``SingleThreadedExecutor`` over in-process DDS: the same result, about 10x slower).

    Returns
    -------
    DemoResult

    Raises
    ------
    InputError, RecordingError
        An unusable recording or configuration (names it).
    """
    from dmp_handover.recordings import default_demo_bag

    started_wall = time.perf_counter()
    cfg = load_graph_config(config)
    demo_cfg = dict(cfg["demo"])
    if start is not None:
        demo_cfg["start"] = start
    if mode not in ("deterministic", "realtime"):
        raise InputError(f"mode: expected deterministic or realtime, got {mode!r}")
    if dispatch not in ("direct", "executor"):
        raise InputError(f"dispatch: expected direct or executor, got {dispatch!r}")
    if demo_cfg.get("start", "receiver_onset") not in ("receiver_onset", "auto"):
        raise InputError(f"demo.start: expected receiver_onset or auto, got {demo_cfg['start']!r}")
    bag = Path(bag) if bag is not None else Path(default_demo_bag())
    if not bag.exists():
        raise InputError(f"--bag {bag}: no such recording")
    out_dir = Path(out_dir)
    robot_dir = out_dir / "robot"
    if robot_dir.exists():
        if not (robot_dir / "metadata.yaml").exists():
            raise InputError(f"--out {out_dir}: {robot_dir} exists and is not a previous bag")
        shutil.rmtree(robot_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    setup = demo_setup(bag, demo_cfg)
    start_mode = demo_cfg.setdefault("start", "receiver_onset")
    if start_mode == "receiver_onset" and setup.receiver_onset_s is None:
        raise InputError(f"{bag}: the receiver never starts moving: use start=auto")
    overrides = _demo_overrides(setup, out_dir, demo_cfg, mode)
    if not setup.has_skeleton:
        overrides["skeleton_adapter"] = None
    names = [n for n in cfg["nodes"] if not (n == "skeleton_adapter" and not setup.has_skeleton)]
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if mode == "deterministic":
        stats, dmp, label = _run_in_process(cfg, names, overrides, setup, demo_cfg, progress,
                                            direct=dispatch == "direct")  # fmt: skip
    else:
        stats, dmp, label = _run_processes(cfg, names, overrides, setup, demo_cfg, out_dir)
    wall_s = time.perf_counter() - started_wall

    from dmp_handover.kinematics import LwrKinematics

    k = LwrKinematics()
    run = read_robot_run(robot_dir, setup.first_ns, k.joint_names)
    metrics, reference = _demo_metrics(setup, run, dmp, label)
    metrics["results"][0].update(
        {
            "wall_time_s": round(wall_s, 3),
            "mode": mode,
            "dmp_rate_hz": stats["rate_node_clock_hz"],
            "dmp_rate_wall_hz": stats["rate_wall_clock_hz"],
            "dmp_period_p99_s": stats["period_p99_s"],
            "dmp_period_max_s": stats["period_max_s"],
            "dmp_cycles": stats["cycles"],
            "dmp_late_cycles": stats["late_cycles"],
            "start": demo_cfg.get("start", "receiver_onset"),
            "camera_from": setup.camera_from,
            "initial_ik_error_m": setup.initial_error_m,
        }
    )
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    paths: list[Path] = []
    if figures:
        paths = _demo_figures(out_dir, setup, run, reference, k)
    result = DemoResult(out_dir, metrics, paths, setup, run, reference)
    if not quiet:
        print(format_demo_metrics(result))
    return result


def _replay_deterministic(graph: Graph, setup: DemoSetup, demo_cfg: Mapping[str, Any],
                          progress: bool) -> dict[str, Any]:  # fmt: skip
    """Step the replay to its end, running the graph to idle after each step."""
    from tqdm import tqdm

    replay = graph.node("bag_replay")
    if not graph.wait_for_connections(float(demo_cfg.get("discovery_timeout_s", 10.0))):
        raise RuntimeError("the demo's nodes did not discover each other in time")
    start_mode = demo_cfg.get("start", "receiver_onset")
    start_ns = (
        setup.first_ns + round(setup.receiver_onset_s * 1e9)
        if start_mode == "receiver_onset" else None
    )  # fmt: skip
    total_s = (replay.end_time_ns - replay.start_time_ns) * 1e-9
    bar = tqdm(total=round(total_s, 2), desc="demo", unit="sim s", disable=not progress,
               file=sys.stderr, bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s")  # fmt: skip
    started = False
    while replay.step():
        graph.spin_until_idle()
        if start_ns is not None and not started and replay.sim_time_ns >= start_ns:
            ok, message = graph.call_trigger("dmp/start")
            if not ok:
                raise RuntimeError(f"dmp/start refused at the receiver's onset: {message}")
            started = True
        bar.update(round((replay.sim_time_ns - replay.start_time_ns) * 1e-9, 2) - bar.n)
    bar.close()
    graph.spin_until_idle()
    return graph.node("dmp_node").rate.statistics()


def _run_in_process(cfg, names, overrides, setup, demo_cfg, progress, direct=True):
    """Deterministic mode: one process, stepped simulated time, the callbacks run directly
    (or by one executor)."""
    from dmp_handover.nodes.dmp_node import formulation_label

    graph = build_graph(cfg, overrides=overrides, nodes=names, isolated=True, direct=direct)
    try:
        if not setup.has_skeleton:
            graph.add_node(_mocap_hand_relay(graph.context, setup.base_in_mocap))
        stats = _replay_deterministic(graph, setup, demo_cfg, progress)
        dmp = graph.node("dmp_node").dmp
        graph.node("robot_recorder").close()
    finally:
        graph.shutdown()
    return stats, dmp, formulation_label(dmp)


_RATE_LINE = re.compile(
    r"control loop: (?P<cycles>\d+) cycles at (?P<rate>[\d.]+) Hz \(node clock\), "
    r"(?P<wall>[\d.]+) per wall second, period p99 (?P<p99>[\d.]+) ms, max (?P<max>[\d.]+) ms, "
    r"(?P<late>\d+) late"
)


#: Real-time demo: how long (s of the recording) past the receiver's onset dmp/start may be
#: asked again when it is refused (an input of a node on a loaded machine not fresh yet).
START_GRACE_S = 1.0


def _run_processes(cfg, names, overrides, setup, demo_cfg, out_dir):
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


#: A topic each node creates at the end of its constructor (CONTRACTS.md section 3): once the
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


def _mocap_hand_relay(context, base_in_mocap):
    """A node republishing ``mocap/giver/hand`` as ``human/hand`` in ``lwr_base``.

    For recordings without the (optional) skeleton: the giver's hand comes from the mocap.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node

    to_base = base_in_mocap.inverse()

    class MocapHandRelay(Node):
        def __init__(self) -> None:
            super().__init__("mocap_hand_relay", context=context)
            self._pub = self.create_publisher(PoseStamped, "human/hand", 10)
            self.create_subscription(PoseStamped, "mocap/giver/hand", self._relay, 10)

        def _relay(self, msg: PoseStamped) -> None:
            p = msg.pose.position
            x, y, z = (float(v) for v in to_base.apply(np.array([p.x, p.y, p.z])))
            out = PoseStamped()
            out.header.stamp = msg.header.stamp
            out.header.frame_id = "lwr_base"
            out.pose.position.x, out.pose.position.y, out.pose.position.z = x, y, z
            out.pose.orientation.w = 1.0
            self._pub.publish(out)

    return MocapHandRelay()


def _demo_metrics(setup: DemoSetup, run: RobotRun, dmp, label: str) -> tuple[dict, Any]:
    """CONTRACTS.md section 5 for the robot's tool path, in ``lwr_base`` like ``evaluate``."""
    from dmp_handover.experiment import metrics
    from dmp_handover.experiment.evaluate import load_trial, run_trial

    trial = load_trial(setup.bag)
    if run.t_setpoint.size == 0:
        raise RuntimeError("the robot never started moving (no dmp/cartesian_setpoint)")
    motion_start = float(run.t_setpoint[0])
    window = (run.t_tool >= motion_start) & (run.t_tool <= setup.exchange_time_s)
    t, tool = run.t_tool[window], run.tool[window]
    if t.size < 2:
        raise RuntimeError("the robot's motion ended before the exchange time")
    ttg = metrics.time_to_goal(t, tool, trial.t_giver, trial.giver, t_start=motion_start)
    row: dict[str, Any] = {
        "bag": str(setup.bag),
        "formulation": label,
        "rmse_m": metrics.rmse(t, tool, trial.t_receiver, trial.receiver),
        "final_error_m": metrics.final_error(run.t_tool, run.tool, trial.t_giver, trial.giver,
                                             setup.exchange_time_s),
        "reversal_m": metrics.reversal(tool),
        "time_to_goal_s": ttg,
        "peak_speed_mps": metrics.peak_speed(t, tool),
        "motion_start_s": motion_start,
        "receiver_onset_s": setup.receiver_onset_s,
        "exchange_time_s": setup.exchange_time_s,
    }
    reference = run_trial(dmp, trial, label)
    row["rmse_vs_evaluate_m"] = metrics.rmse(t, tool, reference.t, reference.position)
    demo_source = (dmp.metadata or {}).get("source") if hasattr(dmp, "metadata") else None
    return {"demo": str(demo_source or ""), "results": [row]}, reference


def format_demo_metrics(result: DemoResult) -> str:
    """The metrics as a few human-readable lines."""
    row = result.metrics["results"][0]
    ttg = row["time_to_goal_s"]
    lines = [
        f"demo: {row['bag']} ({row['formulation']}, start: {row['start']})",
        f"  RMSE to the recorded receiver   {row['rmse_m'] * 100:7.2f} cm",
        f"  final error at the exchange     {row['final_error_m'] * 100:7.2f} cm",
        f"  reversal                        {row['reversal_m'] * 100:7.2f} cm",
        "  time to goal                    "
        + (f"{ttg:7.2f} s" if ttg is not None else "  never"),
        f"  peak speed                      {row['peak_speed_mps']:7.2f} m/s",
        f"  RMS to evaluate's path          {row['rmse_vs_evaluate_m'] * 100:7.2f} cm",
        f"  dmp_node control rate           {row['dmp_rate_hz']:7.1f} Hz on the node clock "
        f"({row['mode']}; {row['dmp_rate_wall_hz']:.0f} cycles per wall second), "
        f"{row['dmp_late_cycles']} late cycles",
        f"  wall time                       {row['wall_time_s']:7.1f} s",
        f"  written to {result.out_dir}",
    ]
    return "\n".join(lines)


def _demo_figures(out_dir: Path, setup: DemoSetup, run: RobotRun, reference, k) -> list[Path]:
    """Tool path vs the recorded humans (per axis), and joints vs limits."""
    from dmp_handover.experiment import plotting
    from dmp_handover.experiment.evaluate import load_trial

    trial = load_trial(setup.bag)
    vlines = [(setup.exchange_time_s, "exchange", {"color": "grey", "ls": "--"})]
    if run.t_setpoint.size:
        vlines.append((float(run.t_setpoint[0]), "robot start", {"color": "tab:red", "ls": ":"}))
    panels = []
    for axis, name in enumerate(plotting.AXIS_NAMES):
        panels.append((name, [
            plotting.Curve(trial.t_giver, trial.giver[:, axis], "giver's hand (observed)",
                           {"color": plotting.OBSERVED_COLOUR}),
            plotting.Curve(trial.t_receiver, trial.receiver[:, axis], "receiver (recorded)",
                           {"color": plotting.OBSERVED_COLOUR, "ls": ":"}),
            plotting.Curve(reference.t, reference.position[:, axis], "evaluate (same DMP)",
                           {"color": "black", "ls": "--", "lw": 0.8}),
            plotting.Curve(run.t_tool, run.tool[:, axis], "robot tool (lwr/ee_pose)",
                           {"color": plotting.PROPOSED_COLOUR}),
        ]))  # fmt: skip
    paths = [plotting.plot_panels(out_dir / "demo_tool_path.png", panels,
                                  f"Robot tool vs the recorded humans, {setup.bag.name} "
                                  "(lwr_base)", "time (s)", "position (m)", vlines)]  # fmt: skip

    fig = plotting.new_figure(width=8.0, height=10.0)
    axes = fig.subplots(len(k.joint_names), 1, sharex=True)
    for j, (ax, name) in enumerate(zip(axes, k.joint_names, strict=True)):
        ax.plot(run.t_joints, run.joints[:, j], color=plotting.PROPOSED_COLOUR)
        ax.axhline(k.lower[j], color="grey", ls=":")
        ax.axhline(k.upper[j], color="grey", ls=":")
        ax.set_ylabel(f"{name.removeprefix('lwr_').removesuffix('_joint')} (rad)")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Joint positions (joint_states) and limits (dotted)")
    paths.append(plotting.save_figure(fig, out_dir / "demo_joints.png"))
    return paths


def iter_node_modules() -> Iterator[tuple[str, str]]:
    """``(executable, module)`` of every node executable of the package."""
    yield from NODE_MODULES.items()


__all__ = [
    "NODE_MODULES",
    "DemoResult",
    "DemoSetup",
    "DirectDispatcher",
    "Graph",
    "ProcessGraph",
    "RobotRun",
    "build_graph",
    "demo_setup",
    "format_demo_metrics",
    "load_graph_config",
    "node_class",
    "node_parameters",
    "read_robot_run",
    "run_demo",
    "serialize_cdr",
]
