"""Deterministic dispatch of in-process nodes: their callbacks run in a fixed order, their
messages handed over in process."""

from __future__ import annotations

import functools
import inspect
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from dmp_handover.errors import InputError
from dmp_handover.orchestration.cdr import exact_cdr

#: idle, e.g. a zero-period timer, is a configuration error, reported instead of hanging).
MAX_CALLBACKS_PER_IDLE = 100_000

#: Node methods that change what the dispatcher routes (it rebuilds its tables after them).
_STRUCTURE_METHODS = (
    "create_publisher", "create_subscription", "create_timer", "create_service",
    "destroy_publisher", "destroy_subscription", "destroy_timer", "destroy_service",
)  # fmt: skip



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
                data = exact_cdr(self._serialize(msg), msg)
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


