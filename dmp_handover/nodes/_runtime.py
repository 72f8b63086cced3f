"""What every node shares: running it alone, and declaring parameters with ranges.

``run_node`` is the body of each executable's ``main``: SIGINT and an external shutdown are a
normal end (no traceback). ``declare_parameters`` declares a table of ``ParameterSpec`` with a
description and a range, so that ``ros2 param describe`` tells the user what a value means and
out-of-range values are refused by rclpy itself.
"""

from __future__ import annotations

import importlib
import math
import re
import signal
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

#: Longest time (s) between a stop signal and the spin loop noticing it.
_STOP_POLL_S = 0.05


class ThrottledLog:
    """Log messages at most once per ``period_s`` per message kind, for hot callbacks.

    A message's kind is its text up to the first number, list or quoted value, so "cycle late
    by 3.1 ms" and "cycle late by 4.0 ms" share one throttle. The throttle is decided here,
    before rclpy is called: rclpy's own ``throttle_duration_sec`` builds the caller's
    information (``inspect`` reads the source file and walks ``sys.modules``) on every call,
    which costs 0.3-1.4 ms even when the message is then suppressed: more than a 2 ms cycle
    can spend, and a late cycle that logs makes the next one late.
    """

    _KIND = re.compile(r"[-\d\['\"]")

    def __init__(self, logger: Any, period_s: float = 1.0) -> None:
        self._logger = logger
        self._period_s = float(period_s)
        self._last: dict[str, float] = {}

    def _due(self, message: str) -> bool:
        key = self._KIND.split(message, maxsplit=1)[0]
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < self._period_s:
            return False
        self._last[key] = now
        return True

    def info(self, message: str) -> None:
        if self._due(message):
            self._logger.info(message)

    def warning(self, message: str) -> None:
        if self._due(message):
            self._logger.warning(message)

    def error(self, message: str) -> None:
        if self._due(message):
            self._logger.error(message)


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: name, default, description (with units), optional range.

    ``low``/``high`` give a FloatingPointRange for floats and an IntegerRange for ints;
    ``read_only`` parameters cannot be changed after start-up; ``choices`` is documented in the
    description and checked by the node's own parameter callback.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None

    def descriptor(self) -> ParameterDescriptor:
        description = self.description
        if self.choices:
            description += " (one of: " + ", ".join(self.choices) + ")"
        d = ParameterDescriptor(description=description, read_only=self.read_only)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high))]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high))
                ]
        return d


def declare_parameters(node: Node, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; return the values in force (overrides applied)."""
    values = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        values[spec.name] = param.value
    return values


def parameter_specs(module: Any) -> list[ParameterSpec]:
    """Every ``ParameterSpec`` a node module declares (its tuples of specs, in module order)."""
    specs: list[ParameterSpec] = []
    for value in vars(module).values():
        if isinstance(value, tuple) and value and all(isinstance(v, ParameterSpec) for v in value):
            specs.extend(value)
    return specs


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list | tuple):
        inner = [_type_name(v) for v in value] or ["string"]
        return ("double" if "double" in inner else inner[0]) + "[]"
    return type(value).__name__


def help_text(executable: str, module: Any) -> str:
    """``<executable> --help``: what the node is, how to run it, and every parameter it
    declares (type, default, range, whether it can change at run time, description)."""
    doc = (module.__doc__ or "").strip().split("\n\n", 1)[0]
    lines = [
        f"usage: {executable} [-h] [--ros-args [-p NAME:=VALUE] [--params-file FILE] "
        "[-r FROM:=TO] [-r __ns:=/NS] [-r __node:=NAME]]",
        "",
        textwrap.fill(" ".join(doc.split()), 100),
        "",
        "Parameters (ros2 param describe <node> <name> at run time; ROS types are strict: a "
        "double needs a decimal point):",
    ]
    for spec in parameter_specs(module):
        facts = [_type_name(spec.default), f"default {spec.default!r}"]
        if spec.low is not None and spec.high is not None and not isinstance(spec.default, list):
            facts.append(f"{spec.low:g} ... {spec.high:g}")
        facts.append("read-only" if spec.read_only else "run time")
        lines.append(f"  {spec.name} ({', '.join(facts)})")
        lines += textwrap.wrap(spec.descriptor().description, 94, initial_indent="      ",
                               subsequent_indent="      ")  # fmt: skip
    lines += ["", "Every node also has use_sim_time (bool, default False)."]
    return "\n".join(lines) + "\n"


def _wants_help(argv: Sequence[str]) -> bool:
    """Whether the command line before ``--ros-args`` asks for ``-h`` / ``--help``."""
    before = list(argv)
    if "--ros-args" in before:
        before = before[: before.index("--ros-args")]
    return any(a in ("-h", "--help") for a in before)


def events_executor(context: Any = None) -> Any:
    """rclpy's EventsExecutor (``rclpy.experimental``) of ``context`` (default: rclpy's).

    Every node executable spins in one: it dispatches from C++ what the
    ``SingleThreadedExecutor`` dispatches by building a wait set in Python for every callback
    (about 0.3 ms each, which a 500 Hz control loop, a 500 Hz driver and a ``/clock`` of the
    same rate cannot afford on two cores: ``docs/performance.md``). Its constructor calls
    ``faulthandler.enable()``, which needs a real file behind ``sys.stderr``: under a captured
    stderr (pytest) the process's original stderr is lent to it for the call.
    """
    from rclpy.experimental import EventsExecutor

    captured = sys.stderr
    try:
        captured.fileno()
    except (AttributeError, OSError, ValueError):
        sys.stderr = sys.__stderr__
    try:
        return EventsExecutor(context=context)
    finally:
        sys.stderr = captured


def run_node(
    node_factory: Callable[..., Node],
    args: Sequence[str] | None = None,
    executor_factory: Callable[[], Any] = events_executor,
) -> int:
    """Initialise rclpy, spin one node until SIGINT/SIGTERM or shutdown, and clean up.

    SIGINT and SIGTERM only set a flag that the spin loop checks between callbacks (every
    ``_STOP_POLL_S`` at most): no ``KeyboardInterrupt`` is ever raised inside rclpy's own code
    (where it can leave half-built tasks and messages behind, and print tracebacks), so a node
    stopped by a signal ends cleanly with status 0, its bag written and its DDS participant
    closed. A refused configuration (a bad file, a bad parameter) exits with status 2. A node
    whose ``exit_requested`` attribute becomes True (``bag_replay`` at the end of its bag) ends
    the same way, with status 0.

    ``-h`` or ``--help`` before ``--ros-args`` prints :func:`help_text` (the parameters of the
    node's module) and returns 0 without initialising rclpy or creating the node.
    """
    argv = sys.argv[1:] if args is None else list(args)
    if _wants_help(argv):
        module = sys.modules.get(getattr(node_factory, "__module__", ""), None)
        executable = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "node"
        sys.stdout.write(help_text(executable, module) if module else f"usage: {executable}\n")
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {
        signum: signal.signal(signum, lambda *_: stop.set())
        for signum in (signal.SIGINT, signal.SIGTERM)
    }
    node = None
    executor = None
    status = 0
    try:
        node = node_factory()
        executor = executor_factory()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and not getattr(node, "exit_requested", False):
            executor.spin_once(timeout_sec=_STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:  # refused configuration (file, parameter)
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        status = 2
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return status


def parameter_kwargs(kwargs: dict[str, Any], names: set[str]) -> dict[str, Any]:
    """Move keyword arguments named like parameters into ``parameter_overrides``.

    ``BagReplay(bag="x", deterministic=True, context=ctx)`` is then the same as passing
    ``parameter_overrides=[Parameter("bag", value="x"), ...]``; explicit keywords win.
    """
    overrides = [Parameter(k, value=_plain(v)) for k, v in kwargs.items() if k in names]
    rest = {k: v for k, v in kwargs.items() if k not in names}
    if overrides:
        named = {p.name for p in overrides}
        rest["parameter_overrides"] = [
            p for p in rest.get("parameter_overrides", []) if p.name not in named
        ] + overrides
    return rest


def _plain(value: Any) -> Any:
    """A Python value as a ROS parameter value (paths as strings, [] as the empty string list)."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value] if value else [""]
    return value


def message_class(msgtype: str) -> type:
    """The Python class of a ROS 2 message type name (``pkg/msg/Name``).

    Raises
    ------
    ValueError
        If the name is malformed or the package is not importable.
    """
    parts = msgtype.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type: expected 'pkg/msg/Name', got {msgtype!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type {msgtype!r} is not available: {exc}") from exc

