"""What every node shares: running it alone, and declaring parameters with ranges.

``run_node`` is the body of each executable's ``main``: SIGINT and an external shutdown are a
normal end (no traceback). ``declare_parameters`` declares a table of ``ParameterSpec`` with a
description and a range, so that ``ros2 param describe`` tells the user what a value means and
out-of-range values are refused by rclpy itself.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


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


def run_node(
    node_factory: Callable[..., Node],
    args: Sequence[str] | None = None,
    executor_factory: Callable[[], Any] = SingleThreadedExecutor,
) -> int:
    """Initialise rclpy, spin one node until SIGINT or shutdown, and clean up.

    ``KeyboardInterrupt`` and ``ExternalShutdownException`` are the normal way to stop a node:
    they end it without a traceback. Returns the process exit status.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        executor = executor_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # refused configuration (a bad file, a bad parameter)
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
