"""Deterministic dispatch of in-process nodes: their callbacks run in a fixed order, their
messages handed over in process, with rclpy's public API only.

What the dispatcher relies on in rclpy (``test/test_rclpy_contract.py`` fails, naming it, if
an rclpy release changes it):

- ``Node.create_publisher(..., publisher_class=...)`` builds the publisher from the given
  ``rclpy.publisher.Publisher`` subclass (here one whose ``publish`` routes in process);
- ``Node.publishers``, ``Node.subscriptions``, ``Node.timers``, ``Node.services`` list the
  entities in creation order, and ``SingleThreadedExecutor`` visits the nodes in the order they
  were added and, within a node, its ready timers then its subscriptions in that order;
- ``Subscription.callback``, ``.msg_type``, ``.qos_profile``, ``.raw``, ``.topic_name``;
  ``Timer.callback``, ``.is_ready()``, ``.time_until_next_call()``, ``.timer_period_ns``
  (read and set) and ``.reset()``, which restarts the period from now;
- ``Timer.clock`` with ``clock_type`` and ``ros_time_is_active``: a timer on an active ROS
  clock (simulated time) becomes ready only when that clock is set (a time source's
  ``/clock`` callback); ``Node.add_post_set_parameters_callback`` reports parameter changes
  (``use_sim_time``);
- an executor's call of a timer moves its next due time on by one period, or by as many whole
  periods as bring it past now when it is late (rcl's ``rcl_timer_call``): the dispatcher does
  the same through ``timer_period_ns`` and ``reset`` (:func:`mark_called`);
- a timer whose clock jumps back past its last call is next due one period from the new time
  (rcl's time-jump callback of the timer, which compares with the last call time
  ``rcl_timer_call`` keeps); the dispatcher's timers are moved by ``reset``, which does not
  keep it, so on a ``/clock`` that goes back it resets them (:func:`after_jump_back`).

Across nodes, rclpy's executor takes its nodes from a ``set`` (an order of object hashes, not
of ``add_node`` calls): the dispatcher fixes one, the order of :meth:`DirectDispatcher.add_node`.
The graph's results do not depend on it (``test/test_orchestration_dispatch.py`` compares the
demo's setpoints and recorded bag with the executor's, bit for bit).
"""

from __future__ import annotations

import inspect
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from dmp_handover.errors import InputError
from dmp_handover.orchestration.cdr import cdr_writer, exact_cdr
from dmp_handover.orchestration.copying import NotCanonical, message_copier

#: Bound on the callbacks one :meth:`Graph.spin_until_idle` may run (a graph that never goes
#: idle, e.g. a zero-period timer, is a configuration error, reported instead of hanging).
MAX_CALLBACKS_PER_IDLE = 100_000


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


def takes_message_only(callback: Callable[..., Any]) -> bool:
    """Whether a subscription callback takes the message alone (not also its message info),
    decided from its signature as ``rclpy.subscription.Subscription`` decides it."""
    try:
        inspect.signature(callback).bind(object())
    except TypeError:
        return False
    return True


def mark_called(timer: Any) -> None:
    """Move ``timer``'s next due time on as an executor's call of it does, with public API.

    An executor that runs a due timer moves its due time on by one period, or, when the timer
    is late by a period or more, by as many whole periods as bring it past now (missed periods
    are skipped, not caught up). ``Timer.reset()`` restarts a period from now, so with
    the period set for that one reset to the time from now to the new due time, the timer is
    where the executor's call would have put it; then the period is set back.

    Parameters
    ----------
    timer : rclpy.timer.Timer
        A timer that is ready (due, not cancelled).
    """
    period = timer.timer_period_ns
    until = timer.time_until_next_call()  # <= 0: due that long ago
    if until is None:  # cancelled
        return
    ahead = until + period
    if ahead <= 0 and period > 0:
        ahead += (-ahead // period + 1) * period  # the first whole period after now
    if ahead == period:  # on time (the deterministic replay's case): one reset does it
        timer.reset()
        return
    timer.timer_period_ns = max(0, ahead)
    try:
        timer.reset()
    finally:
        timer.timer_period_ns = period


def after_jump_back(timers: Iterable[Any]) -> None:
    """Put ``timers`` where rcl puts a timer whose clock jumped back past its last call: its
    next call one period from now (rcl ``timer.c``, ``_rcl_timer_time_jump``; an executor calls
    ``rcl_timer_call``, which keeps the last call time this rule compares with, the dispatcher
    moves timers with ``reset``, which does not). A timer due further than a period ahead has
    had its clock moved back past its last call; it is reset (next call one period from now)."""
    from rclpy.exceptions import InvalidHandle

    for timer in timers:
        try:
            until = timer.time_until_next_call()  # None: cancelled
            if until is not None and until > timer.timer_period_ns:
                timer.reset()
        except InvalidHandle:  # destroyed
            continue


class DirectDispatcher:
    """Run the callbacks of in-process nodes directly, without rclpy's executor or DDS.

    What a ``SingleThreadedExecutor`` over one process's DDS does, with the same order, minus
    the wait set it builds for every callback (about 330 us; 65 % of a deterministic demo):

    - **Nodes.** The nodes are created from :meth:`node_class` (``build_graph(direct=True)``
      does it): a subclass of the node's class whose publishers are built by rclpy from a
      ``Publisher`` subclass that hands messages to the dispatcher (``publisher_class`` of
      ``Node.create_publisher``), and whose ``create_*``/``destroy_*`` methods tell the
      dispatcher that what it routes changed. :meth:`create_node` creates one and adds it.
    - **Rounds.** A round collects the timers that are ready (on their own clocks) and the
      subscriptions that hold a message, node by node in the order the nodes were added (the
      executor's order of nodes is that of a set) and, within a node, timers then
      subscriptions in creation order (the order in which rclpy's executor visits a node's
      entities), and then runs them: a timer is called if still ready, a
      subscription takes its oldest message. What a round publishes is handled in the next
      rounds, as a message that arrives after the executor's wait is handled after its next
      wait. :meth:`spin_until_idle` runs rounds until one finds nothing to do. A timer on
      simulated time found not ready is not asked again until a time source has taken a
      ``/clock`` message or a node's parameters changed (nothing else moves that clock; a
      timer's period shortened by a callback is seen then); timers on other clocks are asked
      every round.
    - **Messages.** ``publish`` of the nodes' publishers, while the dispatcher runs, puts a
      message in the queue of every subscription of the nodes on the same topic, of the same
      type and with a compatible QoS (``rclpy.qos.qos_check_compatible``), kept to that
      subscription's history depth; nothing goes over DDS. A raw subscription gets the CDR
      bytes (those of :func:`~dmp_handover.orchestration.cdr.serialize_cdr`, packed from the
      fields by :func:`~dmp_handover.orchestration.cdr.cdr_writer` where it can: the same
      message in the same length, 3-4x cheaper; only the padding bytes, which rclpy leaves
      uninitialised, differ); a typed one its own copy, made at ``publish``, so a publisher
      may refill its message object after ``publish`` as rclpy allows. The copy is what those
      bytes deserialise to, made directly from the fields
      (:func:`~dmp_handover.orchestration.copying.message_copier`, 10-25x cheaper than the CDR
      round trip), or by the round trip where a field holds a value of another type than the
      round trip gives back. The nodes' time sources get ``/clock`` messages as they are (they
      only read them). Bytes published (``bag_replay``) are deserialised for typed
      subscriptions. After :meth:`close`, ``publish`` goes to DDS again.
    - **Services** are called with :meth:`call_service`. Clients, guard conditions and
      waitables (QoS events) of the nodes are not run, and a callback that takes message info
      is refused: no node of the package uses them in its graph.

    Parameters
    ----------
    nodes : iterable of rclpy.node.Node
        Nodes created from :meth:`node_class` of this dispatcher, in the order their callbacks
        run within a round (more with :meth:`add_node`).
    """

    def __init__(self, nodes: Iterable[Any] = ()) -> None:
        from rclpy.exceptions import InvalidHandle
        from rclpy.publisher import Publisher
        from rclpy.serialization import deserialize_message, serialize_message

        dispatcher = self

        class RoutedPublisher(Publisher):
            """A publisher whose messages the dispatcher hands over (DDS once it is closed)."""

            def publish(self, msg: Any) -> None:
                if dispatcher._closed:
                    super().publish(msg)
                else:
                    dispatcher._publish(self, msg)

        self._publisher_class = RoutedPublisher
        self._node_classes: dict[type, type] = {}
        self._nodes: list[Any] = []
        self._queues: dict[Any, deque] = {}
        # per node: (timers, ((subscription, its queue), ...))
        self._plan: tuple[tuple[tuple[Any, ...], tuple[tuple[Any, deque], ...]], ...] = ()
        # per publisher: (queue, raw, message type, trusted, copier) of each matched subscription
        self._targets: dict[Any, tuple[tuple[deque, bool, type, bool, Any], ...]] = {}
        self._writers: dict[type, Any] = {}  # message type -> its CDR writer (or None)
        self._serialize, self._deserialize = serialize_message, deserialize_message
        self._invalid_handle = InvalidHandle
        self._generation = 0  # tables rebuilt so many times
        self._epoch = 0  # bumped whenever simulated time may have changed
        self._simulated_timers: set[Any] = set()
        self._not_ready_at: dict[Any, int] = {}
        self._time_subscriptions: frozenset[Any] = frozenset()
        # per time subscription: its node's timers, and the last /clock time it took (ns)
        self._time_timers: dict[Any, tuple[Any, ...]] = {}
        self._time_taken_ns: dict[Any, int] = {}
        self._reclassify = False
        self._closed = False
        self._paused: set[Any] = set()
        self.callbacks_run = 0
        for node in nodes:
            self.add_node(node)

    @property
    def nodes(self) -> list[Any]:
        """The nodes, in round order."""
        return list(self._nodes)

    def node_class(self, cls: type) -> type:
        """A subclass of the node class ``cls`` whose nodes this dispatcher can run.

        Its publishers hand their messages to the dispatcher, and creating or destroying a
        publisher, subscription, timer or service updates what the dispatcher routes.
        """
        routed = self._node_classes.get(cls)
        if routed is not None:
            return routed
        dispatcher = self
        publisher_class = self._publisher_class

        def changed(result: Any) -> Any:
            if not dispatcher._closed:  # at once: a publisher created in a callback may
                dispatcher._rebuild()  # publish before the callback returns
            return result

        def create_publisher(node: Any, *args: Any, **kwargs: Any) -> Any:
            given = kwargs.pop("publisher_class", publisher_class)
            if not issubclass(given, publisher_class):
                raise TypeError(f"{node.get_name()}: publisher_class {given.__name__} cannot "
                                "be routed by the direct dispatcher")  # fmt: skip
            return changed(cls.create_publisher(node, *args, publisher_class=given, **kwargs))

        namespace: dict[str, Any] = {"create_publisher": create_publisher,
                                     "__module__": cls.__module__,
                                     "__doc__": cls.__doc__}  # fmt: skip
        for name in ("create_subscription", "create_timer", "create_service",
                     "destroy_publisher", "destroy_subscription", "destroy_timer",
                     "destroy_service"):  # fmt: skip
            base = getattr(cls, name)
            namespace[name] = lambda node, *a, _base=base, **k: changed(_base(node, *a, **k))
        routed = type(cls.__name__, (cls,), namespace)
        routed.__qualname__ = cls.__qualname__
        self._node_classes[cls] = routed
        return routed

    def create_node(self, cls: type, *args: Any, **kwargs: Any) -> Any:
        """Create a node of class ``cls`` (a subclass of :meth:`node_class`) and add it."""
        node = self.node_class(cls)(*args, **kwargs)
        self.add_node(node)
        return node

    def add_node(self, node: Any) -> None:
        """Dispatch ``node``'s callbacks too (after those of the nodes added before).

        Raises
        ------
        TypeError
            If ``node`` was not created from :meth:`node_class` of this dispatcher (its
            messages would go over DDS, unseen).
        """
        if self._closed:
            raise RuntimeError("dispatcher closed")
        if node in self._nodes:
            return
        if type(node) not in self._node_classes.values():
            raise TypeError(
                f"node {node.get_name()}: not created from DirectDispatcher.node_class "
                "(create it with dispatcher.create_node(cls, ...) or build_graph(direct=True))"
            )
        self._nodes.append(node)
        node.add_post_set_parameters_callback(self._on_parameters_set)
        self._rebuild()

    def remove_node(self, node: Any) -> None:
        """Stop dispatching ``node`` (as an executor's ``remove_node``): its callbacks no
        longer run and its subscriptions no longer receive; its publishers still hand over."""
        if node in self._nodes:
            self._nodes.remove(node)
            self._paused.discard(node)
            node.remove_post_set_parameters_callback(self._on_parameters_set)
            self._rebuild()

    def pause_node(self, node: Any, paused: bool = True) -> None:
        """Run none of ``node``'s callbacks (``paused``) or run them again, as SIGSTOP / SIGCONT
        would: while paused its subscriptions still receive, each queue keeping its depth's
        newest messages (what DDS keeps for a reader that does not take), and a timer due
        meanwhile runs once on resuming, its next time moved past now (rcl's timer call)."""
        if node not in self._nodes:
            raise ValueError(f"pause_node: {node.get_name()} is not dispatched")
        if paused != (node in self._paused):
            (self._paused.add if paused else self._paused.discard)(node)
            self._rebuild()

    # -- routing tables ---------------------------------------------------------------------
    def _rebuild(self) -> None:
        from rclpy.qos import HistoryPolicy, QoSCompatibility, qos_check_compatible
        from rclpy.time_source import TimeSource

        self._generation += 1
        queues: dict[Any, deque] = {}
        by_topic: dict[str, list[Any]] = {}
        plan = []
        for node in self._nodes:
            subscriptions = []
            for sub in node.subscriptions:
                if not takes_message_only(sub.callback):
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
            if node not in self._paused:  # a paused node receives, but nothing of it runs
                plan.append((tuple(node.timers), tuple(subscriptions)))
        self._time_subscriptions = frozenset(
            sub for node in self._nodes for sub in node.subscriptions
            if isinstance(getattr(sub.callback, "__self__", None), TimeSource)
        )  # fmt: skip
        self._time_timers = {sub: tuple(node.timers) for node in self._nodes
                             for sub in node.subscriptions if sub in self._time_subscriptions}
        self._time_taken_ns = {sub: ns for sub, ns in self._time_taken_ns.items()
                               if sub in self._time_subscriptions}  # of nodes still here
        targets: dict[Any, tuple[tuple[deque, bool, type, bool, Any], ...]] = {}
        for node in self._nodes:
            for pub in node.publishers:
                matched = []
                for sub in by_topic.get(pub.topic_name, ()):
                    if sub.msg_type is not pub.msg_type:
                        continue  # DDS matches a topic's endpoints of one type only
                    compatible, _reason = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                    if compatible == QoSCompatibility.ERROR:
                        continue
                    trusted = isinstance(getattr(sub.callback, "__self__", None), TimeSource)
                    copier = None if sub.raw or trusted else message_copier(sub.msg_type)
                    matched.append((queues[sub], bool(sub.raw), sub.msg_type, trusted, copier))
                targets[pub] = tuple(matched)
                if any(raw for _q, raw, *_rest in matched):
                    self._writers.setdefault(pub.msg_type, cdr_writer(pub.msg_type))
        self._queues, self._plan, self._targets = queues, tuple(plan), targets
        self._classify_timers()

    def _publish(self, pub: Any, msg: Any) -> None:
        if isinstance(msg, pub.msg_type):
            data = None
        elif isinstance(msg, bytes):
            data = msg
        else:  # as rclpy's Publisher.publish
            raise TypeError(f"Expected {pub.msg_type}, got {type(msg)}")
        for queue, raw, msg_type, trusted, copier in self._targets.get(pub, ()):
            if data is None and not raw:
                if trusted:
                    queue.append(msg)
                    continue
                if copier is not None:
                    try:
                        queue.append(copier(msg))  # what the bytes below deserialise to
                        continue
                    except NotCanonical:
                        pass
            if data is None:  # the bytes DDS would carry: a snapshot of the message now
                data = self._cdr(msg)
            queue.append(data if raw else self._deserialize(data, msg_type))

    def _classify_timers(self) -> None:
        """Which timers run on simulated time (a ROS-time clock with ``/clock`` active): their
        readiness changes only when a time source takes a ``/clock`` message (or a parameter
        changes, e.g. ``use_sim_time``), so one seen not ready need not be asked again before
        then. The others (steady, system time) are asked every round."""
        from rclpy.clock import ClockType

        simulated = set()
        for timers, _subscriptions in self._plan:
            for timer in timers:
                try:
                    clock = timer.clock
                    if clock.clock_type == ClockType.ROS_TIME and clock.ros_time_is_active:
                        simulated.add(timer)
                except self._invalid_handle:
                    continue
        self._simulated_timers = simulated
        self._not_ready_at = {}  # simulated timer -> the clock epoch it was seen not ready in
        self._epoch += 1

    def _on_parameters_set(self, _parameters: Any) -> None:
        """A node's parameters changed (``use_sim_time`` among them, perhaps): ask every
        timer again."""
        self._reclassify = True

    def _cdr(self, msg: Any) -> bytes:
        """The CDR bytes of ``msg``: packed from its fields by the type's writer, or by rclpy
        (cut to their exact length) for a type without one or a value the writer leaves to
        rclpy's conversion."""
        writer = self._writers.get(type(msg))
        if writer is not None:
            try:
                return writer(msg)
            except NotCanonical:
                pass
        return exact_cdr(self._serialize(msg), msg)

    # -- running --------------------------------------------------------------------------------
    def spin_round(self) -> int:
        """Run one round (see the class docstring); return how many callbacks ran."""
        if self._closed:
            raise RuntimeError("dispatcher closed")
        invalid = self._invalid_handle
        if self._reclassify:
            self._reclassify = False
            self._classify_timers()
        generation = self._generation
        epoch, simulated, not_ready_at = self._epoch, self._simulated_timers, self._not_ready_at
        batch: list[tuple[Any, deque | None]] = []  # (timer, None) or (subscription, queue)
        for timers, subscriptions in self._plan:
            for timer in timers:
                if not_ready_at.get(timer) == epoch:
                    continue  # simulated time has not moved since it was not ready
                try:
                    if timer.is_ready():
                        batch.append((timer, None))
                    elif timer in simulated:
                        not_ready_at[timer] = epoch
                except invalid:  # destroyed
                    continue
            for sub, queue in subscriptions:
                if queue:
                    batch.append((sub, queue))
        ran = 0
        time_subscriptions = self._time_subscriptions
        for entity, queue in batch:
            if queue is not None:  # a subscription and its queue
                if not queue or (
                    generation != self._generation and self._queues.get(entity) is not queue
                ):
                    continue  # emptied, or its subscription destroyed by an earlier callback
                msg = queue.popleft()
                _run_callback(entity.callback, msg)
                if entity in time_subscriptions:
                    self._epoch += 1  # a node's clock moved: its timers may be due
                    taken = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
                    if taken < self._time_taken_ns.get(entity, taken):
                        after_jump_back(self._time_timers.get(entity, ()))
                    self._time_taken_ns[entity] = taken
            else:  # a timer
                try:
                    if not entity.is_ready():  # cancelled meanwhile
                        continue
                    mark_called(entity)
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
        """Stop dispatching; idempotent. Messages still queued are dropped; the nodes'
        publishers publish over DDS from now on, so an executor can spin the nodes again."""
        if self._closed:
            return
        self._closed = True
        for node in self._nodes:
            try:
                node.remove_post_set_parameters_callback(self._on_parameters_set)
            except ValueError:  # already removed
                pass
        self._queues.clear()
        self._targets = {}
        self._plan = ()
