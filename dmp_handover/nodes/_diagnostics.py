"""``/diagnostics`` for the nodes: statuses built as ``diagnostic_updater`` builds them.

ROS 2 robot drivers report their health on ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``,
read by ``rqt_robot_monitor``, ``diagnostic_aggregator``, ``ros2 topic echo /diagnostics``): one
``DiagnosticStatus`` per task, named ``"<node name>: <task>"``, with a ``hardware_id``, a level
(OK, WARN, ERROR, STALE), a one-line message and key/value details. This module gives

- :class:`CycleWindow`: ROS-free counters of a periodic loop over one report window (cycles,
  late cycles, skipped time, the node-clock span), from which the rate held is computed;
- :func:`diagnostic_status`: one status from a level, a message and values;
- :class:`DiagnosticsReporter`: the ``/diagnostics`` publisher of a node and a wall-clock timer
  (``period_s``, 1 Hz by default, as ``diagnostic_updater``) that calls the node's task
  functions and publishes their statuses in one array, stamped with the node clock.

A wall-clock (steady) timer rather than the node clock: under ``use_sim_time`` a stalled
``/clock`` is itself worth reporting, and a node clock that does not advance would stop the
reports.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

#: Levels (``DiagnosticStatus.level`` as an int: OK < WARN < ERROR; STALE = no data).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: The topic diagnostic_updater publishes on (absolute: one per system, whatever the namespace).
DIAGNOSTICS_TOPIC = "/diagnostics"

#: What a task function returns: level, message, values (shown as key/value pairs).
TaskResult = tuple[int, str, Mapping[str, Any]]


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def diagnostic_status(
    node_name: str,
    task: str,
    hardware_id: str,
    level: int,
    message: str,
    values: Mapping[str, Any] | None = None,
) -> DiagnosticStatus:
    """One ``DiagnosticStatus`` named ``"<node_name>: <task>"``.

    Parameters
    ----------
    node_name, task : str
        The node's name (``get_name()``) and what the status is about.
    hardware_id : str
        The device the status is about (e.g. ``kuka_lwr4plus`` or ``lwr_mock``).
    level : int
        :data:`OK`, :data:`WARN`, :data:`ERROR` or :data:`STALE`.
    message : str
        One line for a human.
    values : mapping, optional
        Details; numbers written with 6 significant digits.

    Raises
    ------
    ValueError
        If ``level`` is not one of the four levels.
    """
    if level not in (OK, WARN, ERROR, STALE):
        raise ValueError(f"level: expected 0 (OK), 1 (WARN), 2 (ERROR) or 3 (STALE), got {level}")
    return DiagnosticStatus(
        level=bytes([level]),
        name=f"{node_name}: {task}",
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=_text(v)) for k, v in (values or {}).items()],
    )


@dataclass
class CycleWindow:
    """Counters of a periodic loop over one report window (no ROS).

    ``record`` is called once per callback of the loop with the node-clock time and how many
    nominal cycles it ran; :meth:`report` gives the window's statistics and starts a new one at
    the last callback. The rate held over a window of node-clock span :math:`T` in which
    :math:`n` cycles of period :math:`h` ran is :math:`n h / T` (1: every cycle ran).

    Attributes
    ----------
    nominal_period_s : float
        The loop's period, s.
    late_factor : float
        A callback is late when its node-clock period exceeds ``late_factor`` callback periods.
    callback_period_s : float or None
        The period of the loop's callbacks, s, where it is longer than the cycle's (a callback
        that runs several cycles each time); None: ``nominal_period_s``.
    """

    nominal_period_s: float
    late_factor: float = 2.0
    callback_period_s: float | None = None
    callbacks: int = 0
    cycles: int = 0
    late: int = 0
    skipped_s: float = 0.0
    start_ns: int | None = None
    last_ns: int | None = None

    def __post_init__(self) -> None:
        if not self.nominal_period_s > 0.0:
            raise ValueError(f"nominal_period_s: must be > 0, got {self.nominal_period_s}")

    def record(self, now_ns: int, cycles: int = 1, skipped_s: float = 0.0) -> None:
        """One callback at node time ``now_ns`` that ran ``cycles`` cycles since the previous
        one (and skipped ``skipped_s`` seconds of a clock jump)."""
        self.callbacks += 1
        if self.start_ns is None or self.last_ns is None or now_ns < self.last_ns:
            self.start_ns = self.last_ns = now_ns  # the first, or the clock went back: restart
            return
        period_s = self.callback_period_s or self.nominal_period_s
        if (now_ns - self.last_ns) * 1e-9 > self.late_factor * period_s:
            self.late += 1
        self.last_ns = now_ns
        self.cycles += int(cycles)
        self.skipped_s += float(skipped_s)

    def report(self) -> dict[str, Any]:
        """The window's statistics (``rate_held`` None without a node-clock span), then a new
        window."""
        span_s = 0.0 if self.start_ns is None else (self.last_ns - self.start_ns) * 1e-9
        out = {
            "callbacks": self.callbacks,
            "cycles": self.cycles,
            "late_callbacks": self.late,
            "skipped_s": self.skipped_s,
            "span_s": span_s,
            "rate_held": self.cycles * self.nominal_period_s / span_s if span_s > 0.0 else None,
        }
        self.callbacks = self.cycles = self.late = 0
        self.skipped_s = 0.0
        self.start_ns = self.last_ns
        return out


class DiagnosticsReporter:
    """``/diagnostics`` of one node: task functions called every ``period_s`` (wall clock).

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its name prefixes every status, its clock stamps the array).
    hardware_id : str
        The ``hardware_id`` of every status.
    period_s : float
        Report period, s (default 1.0).

    Examples
    --------
    >>> reporter = DiagnosticsReporter(node, "lwr_mock")           # doctest: +SKIP
    >>> reporter.add_task("joint loop", lambda: (OK, "500 Hz", {}))  # doctest: +SKIP
    """

    def __init__(self, node: Any, hardware_id: str, period_s: float = 1.0) -> None:
        self._node = node
        self.hardware_id = str(hardware_id)
        self._tasks: list[tuple[str, Callable[[], TaskResult]]] = []
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.timer = node.create_timer(
            float(period_s), self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.last: DiagnosticArray | None = None

    def add_task(self, task: str, function: Callable[[], TaskResult]) -> None:
        """Report ``function()`` as the status ``"<node>: <task>"`` at every period."""
        self._tasks.append((str(task), function))

    def collect(self) -> DiagnosticArray:
        """The array of every task's status now (a task that raises reports ERROR)."""
        array = DiagnosticArray()
        array.header.stamp = self._node.get_clock().now().to_msg()
        name = self._node.get_name()
        for task, function in self._tasks:
            try:
                level, message, values = function()
            except Exception as exc:  # noqa: BLE001 - a broken report must not stop the node
                level, message, values = ERROR, f"diagnostic task failed: {exc}", {}
            array.status.append(
                diagnostic_status(name, task, self.hardware_id, level, message, values)
            )
        return array

    def publish(self) -> None:
        """Collect and publish now (the timer's callback)."""
        if not self._node.context.ok():
            return
        self.last = self.collect()
        try:
            self.publisher.publish(self.last)
        except RuntimeError:  # the context shut down meanwhile (SIGINT)
            if self._node.context.ok():
                raise
