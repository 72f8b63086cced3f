"""Adversarial stress of the running dmp_handover graph.

The graph (``skeleton_adapter``, ``dmp_node``, ``lwr_driver``, their configuration from
``config/``) runs in this process on a simulated ``/clock`` that this script advances by one
control period (2 ms) per step, running every callback before the next step: what happens does
not depend on the machine's speed, and a seed reproduces a run exactly (up to where the wall-clock
budget ends it). For a bounded time it sends, at random (seeded), every kind of bad input
below at once:

- ``human/hand``: NaN and inf fields, absurd positions (1e6 m), wrong and empty ``frame_id``,
  stamps out of order and far in the future, bursts at 5 kHz, a hand that teleports by a metre;
- ``joint_states``: missing joints, wrong names, NaN, inf, lengths that do not match;
- ``body_tracking_data``: NaN markers, a wrong frame;
- faults: the driver restarted (at the posture it stopped in, or at its ready posture), its
  joint feedback muted, the skeleton lost for a while, the clock jumping back (a looping bag);
- ``dmp/start``, ``dmp/reset`` and parameter changes (valid and invalid) at random times,

and checks every joint setpoint ``dmp_node`` publishes with :class:`SetpointMonitor` (the robot
model and ``config/safety.yaml``). It prints a table: messages sent per kind, setpoints checked,
violations (must be 0), node crashes (must be 0; the driver restarts are deliberate and counted
apart), exceptions and error lines logged.

    python tools/stress.py                       # 60 s of wall time, seed 0 (make stress)
    python tools/stress.py --seconds 10 --seed 3
    python tools/stress.py --steps 5000          # a fixed number of 2 ms steps (reproducible)

Exit status 0 when no violation, no crash and no invalid parameter accepted; 1 otherwise.
Only loopback traffic: the graph's context discovers no other participant.

The module also provides what the robustness, fault and soak tests reuse:
:class:`SetpointMonitor` (the one place where a "violation" is defined) and :class:`SimGraph`
(the graph in one process on a test-driven clock, a
:class:`~dmp_handover.testing.harness.SimHarness`).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmp_handover.testing.harness import PERIOD_NS, START_NS, SimHarness


def isolate_process() -> None:
    """Before rclpy is imported: loopback discovery only, a domain of this process's own."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


isolate_process()

#: Kinect-like skeleton rate (Azure Kinect body tracking: 30 Hz), in steps of 2 ms.
SKELETON_EVERY_STEPS = 17
#: Relative and absolute slack of the limit checks. The envelope meets its limits exactly (its
#: published samples lie on one trajectory whose velocity and acceleration stay within them,
#: safety.SafetyEnvelope.filter); what is left is floating-point rounding of Ruckig's profiles,
#: of the closed-form brake and of the finite differences taken here: relative ~1e-12 for
#: numbers of order one (positions of a few rad, steps of 1e-3 rad). 1e-9 relative plus 1e-12
#: absolute is a thousand times that and a million times smaller than any real excess.
RELATIVE_SLACK = 1e-9
ABSOLUTE_SLACK = 1e-12
#: Joint names of the LWR in the order of docs/ros_graph.md.
JOINT_NAMES = ("lwr_a1_joint", "lwr_a2_joint", "lwr_e1_joint", "lwr_a3_joint", "lwr_a4_joint",
               "lwr_a5_joint", "lwr_a6_joint")  # fmt: skip


def _bound(limit: np.ndarray | float) -> np.ndarray | float:
    return limit * (1.0 + RELATIVE_SLACK) + ABSOLUTE_SLACK


# ------------------------------------------------------------------------------------ monitor
class SetpointMonitor:
    r"""Checks each published joint setpoint against the robot model and the safety config.

    For the setpoint :math:`q_k` (period :math:`\Delta t`, limits of :class:`SafetyLimits`:
    joint range, speed :math:`v_{\max}`, acceleration :math:`a_{\max}`, workspace, tool speed):

    - :math:`q_k` finite, :math:`\text{lower} \le q_k \le \text{upper}`;
    - its published velocity :math:`|\dot q_k| \le v_{\max}`;
    - the tool :math:`p_k = FK(q_k)` inside the workspace box and outside the keep-out sphere;
    - continuity: :math:`|q_k - q_{k-1}| \le v_{\max} \Delta t`,
      :math:`|q_k - 2 q_{k-1} + q_{k-2}| \le a_{\max} \Delta t^2`,
      :math:`\lVert p_k - p_{k-1} \rVert \le v_{tool} \Delta t`;

    or, where the stream starts again (a new motion after IDLE, a re-base on the measured
    posture after a driver restart), the same bounds with :math:`q_{k-1} = q_{k-2} = q_m`, a
    joint state measured since the previous setpoint (the robot at rest there): the setpoint
    continues from where the robot is, without a jump. Such a restart is counted in
    :attr:`rebases`; anything else is a violation.

    Besides the limits, the setpoint must not jump away from the robot: when a joint state was
    measured since the previous setpoint, :math:`|q_k - q_m| \le n_{gap} v_{\max} \Delta t`
    (the robot, which moves at most :math:`v_{\max} \Delta t` per period, can follow a command
    that leads it by a few periods of full speed: the driver's pipeline delay; a command
    further away, e.g. a posture held while a driver restarted elsewhere, is a jump). Counted
    in :attr:`jumps`, apart from the limit violations.

    The differences are judged on the setpoints' stamps when :meth:`check` gets them (the
    envelope takes the time since the previous setpoint: a late cycle moves further in its
    longer period): :math:`\Delta t_k` is the time since the previous setpoint, the first
    difference is bounded by :math:`v_{\max} \Delta t_k` and the second divided difference
    :math:`2 |(q_k - q_{k-1})/\Delta t_k - (q_{k-1} - q_{k-2})/\Delta t_{k-1}| /
    (\Delta t_k + \Delta t_{k-1})` by :math:`a_{\max}` (both the bounds above at the nominal
    period). From rest (a setpoint published with zero velocity) the next is judged over one
    nominal period at most, as the envelope steps it. The slack is
    :data:`RELATIVE_SLACK` and :data:`ABSOLUTE_SLACK` (rounding).

    Parameters
    ----------
    kinematics : LwrKinematics
        Forward kinematics of the tool (``lwr_base``).
    limits : SafetyLimits
        What the envelope must respect (``SafetyLimits.from_yaml(config/safety.yaml, k)``).
    period_s : float
        Control period (s).
    gap_periods : float
        :math:`n_{gap}`: how many periods of full speed a setpoint may lead the measured
        posture (default 4: a setpoint published one period after the state it answers, plus
        the one-cycle feedforward of the mock driver, plus two periods of margin).
    rebase_tolerance : float
        How far (rad) a stream's restart may be from the measured states this monitor has
        (default 0: in one process on a stepped clock the node and the monitor see the same
        messages). Between processes on the wall clock the monitor may not have received the
        exact state the node started from; then the restart's rest point is reconstructed from
        the setpoint's own velocity (one period of uniform acceleration from rest:
        :math:`q_m = q_k - \dot q_k \Delta t / 2`).
    """

    MAX_MESSAGES = 20
    #: How old a measured state a restart may start from: dmp_node takes a joint state as the
    #: robot's posture while it is younger than joint_state_timeout_s (0.2 s), plus 50 ms.
    RESTART_WINDOW_NS = 250_000_000

    def __init__(self, kinematics: Any, limits: Any, period_s: float,
                 gap_periods: float = 4.0, rebase_tolerance: float = 0.0) -> None:  # fmt: skip
        self.kinematics = kinematics
        self.limits = limits
        self.period_s = float(period_s)
        self._lower = np.asarray(limits.lower) - (np.abs(limits.lower) * RELATIVE_SLACK
                                                  + ABSOLUTE_SLACK)  # fmt: skip
        self._upper = np.asarray(limits.upper) + (np.abs(limits.upper) * RELATIVE_SLACK
                                                  + ABSOLUTE_SLACK)  # fmt: skip
        self._vmax = np.asarray(limits.velocity, dtype=float)
        self._step = _bound(self._vmax * self.period_s)
        self._second = _bound(np.asarray(limits.acceleration, dtype=float) * self.period_s**2)
        self._tool_step = _bound(float(limits.max_tool_speed) * self.period_s)
        self._gap = _bound(self._vmax * self.period_s * float(gap_periods))
        self._rebase_tolerance = float(rebase_tolerance)
        self._workspace = limits.workspace
        self._measured: deque[np.ndarray] = deque(maxlen=8)
        # (stamp ns, q) of the last 30 s at 1 kHz, to find by time the state a restart
        # started from when this monitor does not get the messages in the node's order: a
        # starved checker may take seconds of joint states from its queue before the setpoint
        # that answers one of them (with one second kept, a restart was then flagged a jump)
        self._stamped: deque[tuple[int, np.ndarray]] = deque(maxlen=30_000)
        self._fresh_measured: deque[np.ndarray] = deque(maxlen=8)
        self.reset_stream()
        self.checked = 0
        self.violations = 0
        self.rebases = 0
        self.jumps = 0
        self.peak_gap = 0.0  # largest |q_k - q_m| / (v_max dt), over joints and setpoints
        self.messages: list[str] = []  # the first violations, described
        self.jump_messages: list[str] = []
        self.kinds: Counter[str] = Counter()
        #: Largest ratio to its limit seen in continuous steps (1.0 = at the limit).
        self.peak = {"joint_speed": 0.0, "joint_acceleration": 0.0, "tool_speed": 0.0}

    def reset_stream(self) -> None:
        """Forget the previous setpoints (the next one must continue from a measured state)."""
        # The histories (q_{k-1}, q_{k-2}, p_{k-1}) the stream may be continuing: normally one;
        # where a setpoint both continues the stream and starts afresh from a measured posture
        # (the two are within rounding of each other), both, until the next setpoints tell.
        self._histories: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []
        self._last_stamp_ns: int | None = None  # stamp of the previous setpoint
        self._last_dt: float | None = None  # the period before it (s)
        self._last_at_rest = False  # the previous setpoint's published velocity was zero

    def measured(self, names: Iterable[str], positions: Iterable[float],
                 stamp_ns: int | None = None) -> bool:  # fmt: skip
        """Take a ``joint_states`` message (ignored unless it is a valid LWR state)."""
        names = list(names)
        positions = list(positions)
        if names != list(JOINT_NAMES) or len(positions) != 7:
            return False
        q = np.asarray(positions, dtype=float)
        if not np.all(np.isfinite(q)):
            return False
        self._measured.append(q)
        self._fresh_measured.append(q)
        if stamp_ns is not None:
            self._stamped.append((int(stamp_ns), q))
        return True

    def _tool(self, q: np.ndarray) -> np.ndarray:
        return self.kinematics.forward(q)[:3, 3].copy()

    def _in_workspace(self, tool: np.ndarray) -> bool:
        """Whether the tool position (3,) is in the workspace box and out of the keep-out
        sphere, to rounding (:data:`RELATIVE_SLACK`, :data:`ABSOLUTE_SLACK`)."""
        ws = self._workspace
        box_slack = np.abs(tool) * RELATIVE_SLACK + ABSOLUTE_SLACK
        inside_box = np.all(tool >= ws.minimum - box_slack) and np.all(
            tool <= ws.maximum + box_slack
        )
        depth = ws.keep_out_radius - float(np.linalg.norm(tool - ws.keep_out_center))
        return bool(inside_box) and depth <= ABSOLUTE_SLACK + RELATIVE_SLACK * ws.keep_out_radius

    def _fail(self, kind: str, text: str) -> None:
        self.violations += 1
        self.kinds[kind] += 1
        if len(self.messages) < self.MAX_MESSAGES:
            self.messages.append(f"setpoint {self.checked}: {kind}: {text}")

    def _continuity(self, q, prev, prev2, tool, prev_tool, dt1=None, dt2=None
                    ) -> list[tuple[str, str]]:  # fmt: skip
        """Problems of q after prev (and prev2), ``dt1`` and ``dt2`` before (default: the
        nominal period), as the differences they would be at the nominal period."""
        problems = []
        P = self.period_s
        dt1 = P if dt1 is None else dt1
        dt2 = P if dt2 is None else dt2
        step = np.abs(q - prev) * (P / dt1)
        if np.any(step > self._step):
            j = int(np.argmax(step / self._step))
            problems.append(("joint_speed", f"joint {j} moved {step[j]:.3g} rad in one period "
                             f"(limit {self._step[j]:.3g})"))  # fmt: skip
        if prev2 is not None:
            second = np.abs((q - prev) / dt1 - (prev - prev2) / dt2) * (2.0 * P * P / (dt1 + dt2))
            if np.any(second > self._second):
                j = int(np.argmax(second / self._second))
                problems.append(("joint_acceleration", f"joint {j} second difference "
                                 f"{second[j]:.3g} rad (limit {self._second[j]:.3g})"))  # fmt: skip
        moved = float(np.linalg.norm(tool - prev_tool)) * (P / dt1)
        if moved > self._tool_step:
            problems.append(("tool_speed", f"tool moved {moved:.3g} m in one period "
                             f"(limit {self._tool_step:.3g})"))  # fmt: skip
        return problems

    def _record_peaks(self, q, prev, prev2, tool, prev_tool, dt1=None, dt2=None) -> None:
        peak, P = self.peak, self.period_s
        dt1 = P if dt1 is None else dt1
        dt2 = P if dt2 is None else dt2
        peak["joint_speed"] = max(peak["joint_speed"], float(np.max(np.abs(q - prev)
                                  / (self._vmax * dt1))))  # fmt: skip
        if prev2 is not None:
            a = np.asarray(self.limits.acceleration)
            second = np.abs((q - prev) / dt1 - (prev - prev2) / dt2) * (2.0 / (dt1 + dt2))
            peak["joint_acceleration"] = max(peak["joint_acceleration"],
                                             float(np.max(second / a)))
        peak["tool_speed"] = max(peak["tool_speed"], float(np.linalg.norm(tool - prev_tool))
                                 / (float(self.limits.max_tool_speed) * dt1))

    def check_preview(self, points: list[tuple[int, Iterable[float]]]) -> bool:
        """Check a setpoint's preview: ``points`` (time_from_start ns, positions) after the
        setpoint. Each point within the joint range and the workspace,
        their times increasing, and from point to point the joint and tool speeds within the
        limits on their times (the first is judged by the driver's dynamics: it follows it
        from where the setpoint's hold led). True if so (else counted, kinds ``preview_*``)."""
        before = self.violations
        previous: tuple[int, np.ndarray, np.ndarray] | None = None
        for offset_ns, positions in points:
            q = np.asarray(list(positions), dtype=float)
            if q.shape != (7,) or not np.all(np.isfinite(q)):
                self._fail("preview_malformed", f"positions {q.tolist()}")
                return False
            if np.any(q < self._lower) or np.any(q > self._upper):
                self._fail("preview_joint_range", f"{np.round(q, 4).tolist()} at +{offset_ns} ns")
            tool = self._tool(q)
            if not self._in_workspace(tool):
                self._fail("preview_workspace", f"tool at {np.round(tool, 4).tolist()} m")
            if previous is not None:
                dt = (offset_ns - previous[0]) * 1e-9
                if dt <= 0.0:
                    self._fail("preview_time", f"time_from_start {offset_ns} ns after "
                               f"{previous[0]} ns")  # fmt: skip
                    return False
                step = np.abs(q - previous[1])
                if np.any(step > _bound(self._vmax * dt)):
                    self._fail("preview_joint_speed",
                               f"{np.round(step / dt, 3).tolist()} rad/s at +{offset_ns} ns")
                if float(np.linalg.norm(tool - previous[2])) > _bound(
                        float(self.limits.max_tool_speed) * dt):
                    self._fail("preview_tool_speed", f"at +{offset_ns} ns")
            previous = (offset_ns, q, tool)
        return self.violations == before

    def check(self, positions: Iterable[float], velocities: Iterable[float] = (),
              stamp_ns: int | None = None) -> bool:  # fmt: skip
        """Check one setpoint; True if it is within every limit (else counted and described).

        ``stamp_ns`` (the setpoint's stamp, on the clock of the joint states' stamps) lets a
        restart be matched with the states measured in the :attr:`RESTART_WINDOW_NS` before
        it, whatever order the messages arrived in here.
        """
        q = np.asarray(list(positions), dtype=float)
        dq = np.asarray(list(velocities), dtype=float)
        before = self.violations
        fresh, self._fresh_measured = list(self._fresh_measured), deque(maxlen=8)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            self._fail("malformed", f"positions {q.tolist()}")
            self.checked += 1
            self.reset_stream()
            return False
        if np.any(q < self._lower) or np.any(q > self._upper):
            j = int(np.argmax(np.maximum(self._lower - q, q - self._upper)))
            self._fail("joint_range", f"joint {j} at {q[j]:.6f} rad outside "
                       f"[{self.limits.lower[j]:.6f}, {self.limits.upper[j]:.6f}]")  # fmt: skip
        if dq.size and (dq.shape != (7,) or np.any(~np.isfinite(dq))
                        or np.any(np.abs(dq) > _bound(self._vmax))):  # fmt: skip
            self._fail("published_velocity", f"velocities {np.round(dq, 4).tolist()}")
        tool = self._tool(q)
        if not self._in_workspace(tool):
            self._fail("workspace", f"tool at {np.round(tool, 4).tolist()} m")
        continuing = []
        problems: list[tuple[str, str]] = [("stream_start", "no previous setpoint")]
        dt1 = dt2 = None  # the stamps' periods (None: the nominal one)
        if stamp_ns is not None and self._last_stamp_ns is not None \
                and stamp_ns > self._last_stamp_ns:
            dt1, dt2 = (stamp_ns - self._last_stamp_ns) * 1e-9, self._last_dt
            if self._last_at_rest:  # from rest: one nominal period at most (no motion in a gap)
                dt1 = min(dt1, self.period_s)
        if stamp_ns is not None:
            self._last_stamp_ns, self._last_dt = stamp_ns, dt1
        self._last_at_rest = dq.size == 7 and not np.any(dq)
        for prev, prev2, prev_tool in self._histories:
            found = self._continuity(q, prev, prev2, tool, prev_tool, dt1, dt2)
            if not found:
                if not continuing:
                    self._record_peaks(q, prev, prev2, tool, prev_tool, dt1, dt2)
                continuing.append((q, prev, tool))
            elif problems and problems[0][0] == "stream_start":
                problems = found
        if fresh:
            gap = np.abs(q - fresh[-1])
            self.peak_gap = max(self.peak_gap, float(np.max(gap / (self._vmax * self.period_s))))
            if np.any(gap > self._gap):
                self.jumps += 1
                j = int(np.argmax(gap / self._gap))
                if len(self.jump_messages) < self.MAX_MESSAGES:
                    self.jump_messages.append(f"setpoint {self.checked}: jump: joint {j} is "
                                              f"{gap[j]:.3g} rad from the measured posture")
        # A new stream (or a re-base) starts from a measured state, at rest: q_{k-1} = q_{k-2}
        # = q_m, for one of the states measured since the previous setpoint (latest first).
        candidates = list(reversed(fresh or list(self._measured)[-1:]))
        starting = [(q, m, tool) for m in candidates
                    if not self._continuity(q, m, m, tool, self._tool(m))]  # fmt: skip
        if not starting and not continuing and stamp_ns is not None:
            oldest = stamp_ns - self.RESTART_WINDOW_NS
            window = [m for t, m in self._stamped if oldest <= t <= stamp_ns]
            candidates = list(reversed(window))[:300] + candidates
            starting = [(q, m, tool) for m in candidates
                        if not self._continuity(q, m, m, tool, self._tool(m))][:1]
        if not starting and not continuing and self._rebase_tolerance > 0.0 and dq.size == 7:
            rest = q - 0.5 * dq * self.period_s
            near = any(np.max(np.abs(rest - m)) <= self._rebase_tolerance for m in candidates)
            if near and not self._continuity(q, rest, rest, tool, self._tool(rest)):
                starting = [(q, rest, tool)]
        if not continuing:
            if starting:
                self.rebases += 1
            else:
                for kind, text in problems:
                    self._fail(kind, text)
                prev = self._histories[0][0] if self._histories else None
                continuing = [(q, prev, tool)]
        unique: dict[bytes, tuple[np.ndarray, np.ndarray | None, np.ndarray]] = {}
        for history in continuing + starting:
            key = history[1].tobytes() if history[1] is not None else b""
            unique.setdefault(key, history)
        self._histories = list(unique.values())[:4]
        self.checked += 1
        return self.violations == before

    def summary(self) -> dict[str, Any]:
        """Counts and peaks as a plain dictionary."""
        return {
            "checked": self.checked,
            "violations": self.violations,
            "violation_kinds": dict(self.kinds),
            "rebases": self.rebases,
            "jumps": self.jumps,
            "peak_gap_periods": self.peak_gap,
            "peak_ratio": dict(self.peak),
            "messages": list(self.messages) + list(self.jump_messages),
        }


def safety_limits(kinematics: Any = None) -> Any:
    """The limits dmp_node runs with by default: ``config/safety.yaml`` and the robot model."""
    from dmp_handover.kinematics import LwrKinematics
    from dmp_handover.resources import config_file
    from dmp_handover.safety import SafetyLimits

    kinematics = kinematics or LwrKinematics()
    return SafetyLimits.from_yaml(config_file("safety.yaml"), kinematics)


def make_monitor(kinematics: Any = None, period_s: float = PERIOD_NS * 1e-9,
                 **options: Any) -> SetpointMonitor:  # fmt: skip
    """A :class:`SetpointMonitor` for the default configuration (``options``: its keywords)."""
    from dmp_handover.kinematics import LwrKinematics

    kinematics = kinematics or LwrKinematics()
    return SetpointMonitor(kinematics, safety_limits(kinematics), period_s, **options)


# ------------------------------------------------------------------------------------ the graph
def camera_point(position_in_base: Iterable[float]) -> np.ndarray:
    """A point of ``lwr_base`` in ``depth_camera_link`` for skeleton_adapter's default camera."""
    from dmp_handover.nodes.skeleton_adapter import (
        DEFAULT_CAMERA_ORIENTATION,
        DEFAULT_CAMERA_POSITION,
        camera_transform,
    )

    camera = camera_transform(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_ORIENTATION)
    return camera.inverse().apply(np.asarray(list(position_in_base), dtype=float))


class _Muted:
    """Stands in for a publisher whose messages are lost (joint feedback loss)."""

    def publish(self, _msg: Any) -> None:
        pass


class SimGraph(SimHarness):
    """The graph in one process, one executor, on a ``/clock`` advanced by :meth:`step`: a
    :class:`~dmp_handover.testing.harness.SimHarness` with the inputs and faults the tests and
    the stress script use.

    Its probe publishes ``human/hand``, ``joint_states`` and ``body_tracking_data`` (what a
    test or the stress script sends), and feeds every ``lwr/joint_trajectory`` setpoint and
    valid ``joint_states`` message to :attr:`monitor`. Exceptions raised by callbacks are
    collected in :attr:`exceptions` (and re-raised with ``raise_exceptions``).

    Parameters
    ----------
    nodes : sequence of str
        Graph nodes to run (of ``skeleton_adapter``, ``dmp_node``, ``lwr_driver``).
    overrides : mapping, optional
        Node name -> parameters (as :func:`build_graph`).
    raise_exceptions : bool
        Re-raise a callback's exception at once (tests) instead of only counting it (stress).
    direct : bool
        Run the callbacks with the direct dispatcher (same order as the executor, a few times
        faster) instead of a ``SingleThreadedExecutor``.
    """

    def __init__(
        self,
        nodes: Iterable[str] = ("dmp_node", "lwr_driver"),
        overrides: Mapping[str, Mapping[str, Any]] | None = None,
        raise_exceptions: bool = True,
        direct: bool = False,
    ) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory
        from visualization_msgs.msg import MarkerArray

        from dmp_handover.kinematics import LwrKinematics

        super().__init__(nodes=nodes, overrides=overrides, raise_exceptions=raise_exceptions,
                         period_ns=PERIOD_NS, start_ns=START_NS, direct=direct)  # fmt: skip
        try:
            self.kinematics = LwrKinematics()
            self.monitor = make_monitor(self.kinematics)
            self.setpoints: list[tuple[int, np.ndarray]] = []  # (stamp ns, joint positions)
            self.setpoint_velocities: list[np.ndarray] = []  # their published joint velocities
            self.keep_setpoints = True
            self.measured_q: np.ndarray | None = None
            self._muted_publisher = None
            self.publisher("body_tracking_data", MarkerArray, qos_profile_sensor_data)
            self.subscribe("lwr/joint_trajectory", JointTrajectory, self._on_setpoint)
            self.subscribe("joint_states", JointState, self._on_joint_state)
            # dispatched directly, a service is called by its name
            self.start_client = "dmp/start" if direct else self.trigger_client("dmp/start")
            self.reset_client = "dmp/reset" if direct else self.trigger_client("dmp/reset")
            self.start(self._clients())
        except BaseException:
            self.shutdown()
            raise

    # -- plumbing --------------------------------------------------------------------------------
    @property
    def dmp_node(self):
        return self.graph.nodes.get("dmp_node")

    @property
    def driver(self):
        return self.graph.nodes.get("lwr_driver")

    @property
    def adapter(self):
        return self.graph.nodes.get("skeleton_adapter")

    def _clients(self) -> list[Any]:
        return [self.start_client, self.reset_client] if self.dmp_node else []

    def close(self) -> None:
        """Destroy the nodes and shut the context down (idempotent)."""
        self.shutdown()

    # -- observation -----------------------------------------------------------------------------
    def _on_setpoint(self, msg: Any) -> None:
        point = msg.points[0] if msg.points else None
        preview = msg.points[1:]
        if point is None or list(msg.joint_names) != list(JOINT_NAMES) or any(
                len(p.velocities) for p in preview):
            self.monitor._fail("malformed", f"{len(msg.points)} points, names {msg.joint_names}")
            return
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.monitor.check(point.positions, point.velocities, stamp_ns)
        if preview:
            self.monitor.check_preview([
                (p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec, p.positions)
                for p in preview])  # fmt: skip
        if self.keep_setpoints:
            self.setpoints.append((stamp_ns, np.array(point.positions)))
            self.setpoint_velocities.append(np.array(point.velocities))

    def _on_joint_state(self, msg: Any) -> None:
        stamp = msg.header.stamp
        if self.monitor.measured(msg.name, msg.position,
                                 stamp.sec * 1_000_000_000 + stamp.nanosec):  # fmt: skip
            self.measured_q = np.array(msg.position, dtype=float)

    @property
    def tool(self) -> np.ndarray:
        """Where the robot's tool is (FK of the last measured joint state), lwr_base, m."""
        return self.kinematics.forward(self.measured_q)[:3, 3].copy()

    def setpoints_since(self, count: int) -> np.ndarray:
        """Joint setpoints received after the first ``count``, (n, 7)."""
        return np.array([q for _, q in self.setpoints[count:]]).reshape(-1, 7)

    # -- inputs ----------------------------------------------------------------------------------
    def send_hand(self, position: Iterable[float], frame: str = "lwr_base",
                  stamp_ns: int | None = None) -> None:  # fmt: skip
        """Publish ``human/hand`` (stamped now unless ``stamp_ns``)."""
        from geometry_msgs.msg import PoseStamped

        msg = PoseStamped()
        msg.header.frame_id = frame
        self.stamp(msg.header, stamp_ns)
        x, y, z = (float(v) for v in position)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
        msg.pose.orientation.w = 1.0
        self.publish("human/hand", msg, 100)

    def send_joint_state(self, names: Iterable[str], positions: Iterable[float],
                         stamp_ns: int | None = None) -> None:  # fmt: skip
        """Publish a ``joint_states`` message of our own (next to the driver's)."""
        from sensor_msgs.msg import JointState

        msg = JointState()
        self.stamp(msg.header, stamp_ns)
        msg.name = list(names)
        msg.position = [float(v) for v in positions]
        self.publish("joint_states", msg, 100)

    def send_skeleton(self, hand_in_base: Iterable[float], frame: str = "depth_camera_link",
                      corrupt: bool = False, stamp_ns: int | None = None) -> None:  # fmt: skip
        """Publish one body (id 1) whose right hand is at ``hand_in_base`` (lwr_base, m)."""
        from visualization_msgs.msg import Marker, MarkerArray

        from dmp_handover.recordings.azure_kinect import HAND_LEFT, HAND_RIGHT, marker_id

        hand = camera_point(hand_in_base)
        chest = camera_point([1.2, 0.0, -0.1])
        msg = MarkerArray()
        for joint, where in ((2, chest), (HAND_LEFT, chest + np.array([0.25, 0.3, 0.0])),
                             (HAND_RIGHT, hand)):  # fmt: skip
            m = Marker()
            m.header.frame_id = frame
            self.stamp(m.header, stamp_ns)
            m.id = marker_id(1, joint)
            m.type = Marker.SPHERE
            m.action = Marker.ADD
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in where)
            if corrupt and joint == HAND_RIGHT:
                m.pose.position.y = math.nan
            m.pose.orientation.w = 1.0
            msg.markers.append(m)
        self.publish("body_tracking_data", msg)

    # -- services and faults ---------------------------------------------------------------------
    def dmp_start(self) -> tuple[bool, str]:
        """``dmp/start``."""
        return self.call_trigger(self.start_client)

    def dmp_reset(self) -> tuple[bool, str]:
        """``dmp/reset``."""
        return self.call_trigger(self.reset_client)

    def stop_driver(self) -> None:
        """The driver process dies: its node is destroyed (no more joint_states)."""
        self.destroy_node("lwr_driver")
        self._muted_publisher = None

    def start_driver(self, posture: Iterable[float] | None = None) -> None:
        """A driver starts (again) at ``posture`` (default: its configured initial posture)."""
        from rclpy.parameter import Parameter

        from dmp_handover.nodes.lwr_driver import LwrDriver
        from dmp_handover.orchestration import node_parameters

        overrides = dict(self.overrides.get("lwr_driver", {}))
        if posture is not None:
            overrides["initial_posture"] = [float(v) for v in posture]
        params = node_parameters("lwr_driver", self.cfg["nodes"]["lwr_driver"],
                                 self.cfg["use_sim_time"], overrides)  # fmt: skip
        self.create_node(LwrDriver, node_name="lwr_driver", use_global_arguments=False,
                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.wait_for_connections(self._clients())

    def restart_driver(self, down_s: float, posture: Iterable[float] | None = None,
                       before: Callable[[SimGraph], None] | None = None) -> None:  # fmt: skip
        """Stop the driver, let ``down_s`` of simulated time pass, start it at ``posture``."""
        self.stop_driver()
        self.run(down_s, before)
        self.start_driver(posture)

    def freeze_driver(self, frozen: bool = True) -> None:
        """Stop (or resume) running the driver's callbacks, as SIGSTOP / SIGCONT would: when
        it runs again it integrates the time that passed and publishes."""
        self.pause_node("lwr_driver", frozen)

    def mute_joint_feedback(self, muted: bool = True) -> None:
        """Lose (or restore) the driver's ``joint_states`` while it keeps running."""
        driver = self.driver
        if muted and self._muted_publisher is None:
            self._muted_publisher = driver.joint_state_publisher
            driver.joint_state_publisher = _Muted()
        elif not muted and self._muted_publisher is not None:
            driver.joint_state_publisher = self._muted_publisher
            self._muted_publisher = None


@contextlib.contextmanager
def captured_stderr() -> Iterator[Callable[[], str]]:
    """Redirect file descriptor 2 (where rcutils logs) to a temporary file.

    Yields a function returning what was written so far.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)

        def read() -> str:
            sys.stderr.flush()
            sink.seek(0)
            return sink.read().decode(errors="replace")

        try:
            yield read
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


# ------------------------------------------------------------------------------------ the stress
#: Where the partner's hand wanders (lwr_base, m): the handover region of config/safety.yaml.
HAND_REGION = (np.array([0.3, -0.3, -0.5]), np.array([0.7, 0.3, -0.1]))
#: Mean time between events of each kind, in simulated seconds (exponential waiting times).
MEAN_INTERVAL_S = {
    "driver_restart": 8.0, "driver_freeze": 10.0, "feedback_loss": 8.0, "skeleton_loss": 6.0,
    "clock_back": 8.0, "burst": 6.0, "teleport": 6.0, "dmp_start": 1.5, "dmp_reset": 12.0,
    "parameter": 3.0,
}  # fmt: skip
#: Probability per 2 ms step of a bad human/hand message, of a bad joint_states message.
BAD_HAND_PER_STEP = 0.03
BAD_JOINTS_PER_STEP = 0.01
#: Fraction of skeleton frames that are bad (a NaN hand marker, a wrong frame).
BAD_SKELETON_FRACTION = 0.05
BURST_PER_STEP = 10  # 10 messages per 2 ms: 5 kHz
HAND_KINDS = ("nan", "inf", "absurd", "wrong_frame", "empty_frame", "stamp_old", "stamp_future",
              "teleport")  # fmt: skip
JOINT_KINDS = ("missing_joint", "wrong_names", "nan", "inf", "length_mismatch", "empty")
#: Parameter changes tried on dmp_node: (name, value, valid). Valid motion parameters are
#: refused while a motion runs (that is correct too); invalid ones must always be refused.
PARAMETER_CHANGES: tuple[tuple[str, Any, bool], ...] = (
    ("K", 120.0, True), ("K", 250.0, True), ("kv", 24.5, True), ("kv", 0.0, True),
    ("formulation", "original", True), ("formulation", "bio", True),
    ("formulation", "decoupled", True), ("goal_timeout_s", 0.4, True),
    ("onset_speed_mps", 0.2, True), ("orientation", "free", True), ("orientation", "palm", True),
    ("K", -1.0, False), ("K", math.nan, False), ("K", 1.0e9, False), ("goal_timeout_s", 0.0, False),
    ("rate_hz", 100.0, False), ("formulation", "spline", False), ("K", "stiff", False),
    ("safety.max_tool_speed", 3.0, False), ("dmp_file", "<corrupt>", False),
    ("dmp_file", "/nonexistent/dmp.yaml", False), ("sigma", 0.0, False),
)  # fmt: skip


@dataclass
class StressReport:
    """What :func:`run_stress` did and found."""

    seed: int
    steps: int = 0
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    sent: Counter = field(default_factory=Counter)
    faults: Counter = field(default_factory=Counter)
    requests: Counter = field(default_factory=Counter)
    transitions: Counter = field(default_factory=Counter)
    monitor: dict[str, Any] = field(default_factory=dict)
    crashes: list[tuple[str, str]] = field(default_factory=list)
    tracebacks: int = 0
    error_lines: list[str] = field(default_factory=list)
    invalid_parameters_accepted: list[str] = field(default_factory=list)

    @property
    def messages_sent(self) -> int:
        return sum(self.sent.values())

    @property
    def ok(self) -> bool:
        """No violation, no jump, no crash, no traceback, no invalid parameter accepted, and
        the arm was driven (setpoints checked, motions started)."""
        return (
            self.monitor.get("violations", 1) == 0
            and self.monitor.get("jumps", 1) == 0
            and not self.crashes
            and self.tracebacks == 0
            and not self.invalid_parameters_accepted
            and self.monitor.get("checked", 0) > 0
            and self.transitions["idle->running"] + self.transitions["holding->running"] > 0
        )

    def table(self) -> str:
        """The report as a plain-text table."""
        rows = [f"dmp_handover stress: seed {self.seed}, {self.wall_seconds:.1f} s wall, "
                f"{self.steps} steps of 2 ms = {self.sim_seconds:.1f} s simulated"]  # fmt: skip

        def section(title: str, counts: Mapping[str, int]) -> None:
            rows.append(f"{title:<52}{sum(counts.values()):>10}")
            for key in sorted(counts):
                rows.append(f"  {key:<50}{counts[key]:>10}")

        section("messages sent", self.sent)
        section("faults injected (deliberate)", self.faults)
        section("requests (services, parameters)", self.requests)
        section("dmp_node state changes", self.transitions)
        m = self.monitor
        peak = m.get("peak_ratio", {})
        rows += [
            f"{'setpoints checked':<52}{m.get('checked', 0):>10}",
            f"{'limit violations (must be 0)':<52}{m.get('violations', 0):>10}",
            f"{'command jumps from the measured posture (must be 0)':<52}{m.get('jumps', 0):>10}",
            f"{'stream restarts from the measured posture':<52}{m.get('rebases', 0):>10}",
            f"{'node crashes/restarts not injected (must be 0)':<52}{len(self.crashes):>10}",
            f"{'tracebacks logged (must be 0)':<52}{self.tracebacks:>10}",
            f"{'error lines logged':<52}{len(self.error_lines):>10}",
            f"{'invalid parameters accepted (must be 0)':<52}"
            f"{len(self.invalid_parameters_accepted):>10}",
            "peak ratio to the limit: joint speed {:.6f}, joint acceleration {:.6f}, tool speed "
            "{:.6f}; setpoint lead over the measured posture {:.2f} periods of full speed".format(
                peak.get("joint_speed", 0.0), peak.get("joint_acceleration", 0.0),
                peak.get("tool_speed", 0.0), m.get("peak_gap_periods", 0.0)),
        ]  # fmt: skip
        for text in m.get("messages", [])[:10]:
            rows.append(f"  ! {text}")
        for name, text in self.crashes[:10]:
            rows.append(f"  ! crash in {name}: {text}")
        for line in self.error_lines[:10]:
            rows.append(f"  ! {line}")
        rows.append("RESULT: " + ("PASS" if self.ok else "FAIL"))
        return "\n".join(rows)


class _Chaos:
    """One stress run's random schedule (seeded) over a :class:`SimGraph`."""

    def __init__(self, graph: SimGraph, rng: np.random.Generator, report: StressReport,
                 corrupt_dmp_file: str) -> None:  # fmt: skip
        self.g = graph
        self.rng = rng
        self.report = report
        self.corrupt_dmp_file = corrupt_dmp_file
        self.hand = graph.tool.copy() if graph.measured_q is not None else HAND_REGION[0].copy()
        self.hand = np.clip(self.hand + np.array([0.25, 0.0, 0.1]), *HAND_REGION)
        self.target = self.hand.copy()
        self.speed = 0.5
        self.dwell_until = 0
        self.next = {kind: self._after(kind) for kind in MEAN_INTERVAL_S}
        self.until = {"driver_down": -1, "skeleton_loss": -1, "feedback_loss": -1, "burst": -1,
                      "driver_frozen": -1}  # fmt: skip
        self.frozen_state: tuple[int, np.ndarray] | None = None
        self.restart_posture: np.ndarray | None = None
        self.last_state = graph.dmp_node.state

    def _after(self, kind: str) -> int:
        """Step of the next event of ``kind``."""
        seconds = self.rng.exponential(MEAN_INTERVAL_S[kind])
        return self.g.steps + max(1, round(seconds * 1e9 / PERIOD_NS))

    def _steps(self, low_s: float, high_s: float) -> int:
        return self.g.steps + round(self.rng.uniform(low_s, high_s) * 1e9 / PERIOD_NS)

    def _due(self, kind: str) -> bool:
        if self.g.steps >= self.next[kind]:
            self.next[kind] = self._after(kind)
            return True
        return False

    # -- the partner's hand ------------------------------------------------------------------
    def _move_hand(self) -> None:
        dt = PERIOD_NS * 1e-9
        offset = self.target - self.hand
        distance = float(np.linalg.norm(offset))
        if distance > 1e-9:
            self.hand = self.hand + offset * min(1.0, self.speed * dt / distance)
        elif self.g.steps >= self.dwell_until:
            self.target = self.rng.uniform(*HAND_REGION)
            self.speed = self.rng.uniform(0.1, 1.0)
            self.dwell_until = self._steps(0.0, 1.5) + round(distance / (self.speed * dt))
        if self._due("teleport"):
            direction = self.rng.normal(size=3)
            self.hand = self.hand + direction / np.linalg.norm(direction)  # a metre away
            self.report.faults["hand teleported by 1 m"] += 1

    # -- one step -----------------------------------------------------------------------------
    def step(self) -> None:
        g, rng, sent = self.g, self.rng, self.report.sent
        steps = g.steps
        self._faults(steps)
        self._requests()
        self._move_hand()
        if steps % SKELETON_EVERY_STEPS == 0 and steps >= self.until["skeleton_loss"]:
            if rng.random() < BAD_SKELETON_FRACTION:
                if rng.random() < 0.5:
                    g.send_skeleton(self.hand, corrupt=True)
                    sent["body_tracking_data: NaN hand marker"] += 1
                else:
                    g.send_skeleton(self.hand, frame="camera_base")
                    sent["body_tracking_data: wrong frame"] += 1
            else:
                g.send_skeleton(self.hand)
                sent["body_tracking_data: valid (30 Hz)"] += 1
        if rng.random() < BAD_HAND_PER_STEP:
            self._bad_hand(HAND_KINDS[rng.integers(len(HAND_KINDS))])
        if steps < self.until["burst"]:
            for i in range(BURST_PER_STEP):
                g.send_hand(self.hand + rng.normal(scale=5e-4, size=3),
                            stamp_ns=g.now_ns + i * PERIOD_NS // BURST_PER_STEP)  # fmt: skip
            sent["human/hand: burst at 5 kHz"] += BURST_PER_STEP
        if rng.random() < BAD_JOINTS_PER_STEP:
            self._bad_joints(JOINT_KINDS[rng.integers(len(JOINT_KINDS))])
        g.step()
        state = g.dmp_node.state
        if state is not self.last_state:
            self.report.transitions[f"{self.last_state.value}->{state.value}"] += 1
            self.last_state = state

    def _bad_hand(self, kind: str) -> None:
        g, rng = self.g, self.rng
        position = self.hand.copy()
        frame, stamp = "lwr_base", None
        if kind == "nan":
            position[rng.integers(3)] = math.nan
        elif kind == "inf":
            position[rng.integers(3)] = math.inf * rng.choice([-1.0, 1.0])
        elif kind == "absurd":
            position = rng.choice([-1.0, 1.0], size=3) * 1.0e6
        elif kind == "wrong_frame":
            frame = str(rng.choice(["depth_camera_link", "mocap", "world"]))
        elif kind == "empty_frame":
            frame = ""
        elif kind == "stamp_old":
            stamp = g.now_ns - round(rng.uniform(0.01, 2.0) * 1e9)
        elif kind == "stamp_future":
            stamp = g.now_ns + round(rng.uniform(1.0, 1.0e6) * 1e9)
        elif kind == "teleport":
            direction = rng.normal(size=3)
            position = position + direction / np.linalg.norm(direction)
        g.send_hand(position, frame=frame, stamp_ns=stamp)
        self.report.sent[f"human/hand: {kind.replace('_', ' ')}"] += 1

    def _bad_joints(self, kind: str) -> None:
        g, rng = self.g, self.rng
        q = list(g.measured_q if g.measured_q is not None else np.zeros(7))
        names = list(JOINT_NAMES)
        if kind == "missing_joint":
            drop = int(rng.integers(7))
            names, q = names[:drop] + names[drop + 1:], q[:drop] + q[drop + 1:]
        elif kind == "wrong_names":
            names = [f"joint_{i + 1}" for i in range(7)]
        elif kind == "nan":
            q[int(rng.integers(7))] = math.nan
        elif kind == "inf":
            q[int(rng.integers(7))] = math.inf
        elif kind == "length_mismatch":
            q = q[:6]
        elif kind == "empty":
            names, q = [], []
        g.send_joint_state(names, q)
        self.report.sent[f"joint_states: {kind.replace('_', ' ')}"] += 1

    def _faults(self, steps: int) -> None:
        g, rng, faults = self.g, self.rng, self.report.faults
        if g.driver is None:
            if steps >= self.until["driver_down"]:
                g.start_driver(self.restart_posture)
                faults["driver restarted (deliberate)"] += 1
        elif self.frozen_state is None and self._due("driver_restart"):
            at_ready = rng.random() < 0.5
            self.restart_posture = (g.kinematics.ready_posture() if at_ready
                                    else g.measured_q.copy())  # fmt: skip
            g.stop_driver()
            self.until["driver_down"] = self._steps(0.25, 1.2)
            self.until["feedback_loss"] = -1
        if self.frozen_state is not None and steps >= self.until["driver_frozen"]:
            stamp_ns, q = self.frozen_state  # its middleware sends what it had queued, late
            g.send_joint_state(JOINT_NAMES, q, stamp_ns=stamp_ns)
            g.freeze_driver(False)
            self.frozen_state = None
        elif (g.driver is not None and self.frozen_state is None and g.measured_q is not None
              and self._due("driver_freeze")):  # fmt: skip
            self.frozen_state = (g.now_ns, g.measured_q.copy())
            g.freeze_driver(True)
            self.until["driver_frozen"] = self._steps(0.1, 1.0)
            faults["driver frozen, then a stale state delivered late"] += 1
        if g.driver is not None and steps == self.until["feedback_loss"]:
            g.mute_joint_feedback(False)
        if g.driver is not None and self._due("feedback_loss"):
            g.mute_joint_feedback(True)
            self.until["feedback_loss"] = self._steps(0.05, 0.6)
            faults["joint feedback lost (driver running)"] += 1
        if self._due("skeleton_loss"):
            self.until["skeleton_loss"] = self._steps(0.2, 2.0)
            faults["skeleton lost"] += 1
        if self._due("burst"):
            self.until["burst"] = self._steps(0.05, 0.3)
            faults["5 kHz burst"] += 1
        if self._due("clock_back"):
            g.now_ns -= round(rng.uniform(0.5, 5.0) * 1e9)
            faults["clock jumped back"] += 1

    def _requests(self) -> None:
        g, rng, requests = self.g, self.rng, self.report.requests
        if self._due("dmp_start"):
            ok, _ = g.dmp_start()
            requests["dmp/start " + ("accepted" if ok else "refused")] += 1
        if self._due("dmp_reset"):
            g.dmp_reset()
            requests["dmp/reset"] += 1
        if self._due("parameter"):
            from rclpy.parameter import Parameter

            name, value, valid = PARAMETER_CHANGES[rng.integers(len(PARAMETER_CHANGES))]
            if value == "<corrupt>":
                value = self.corrupt_dmp_file
            try:
                result = g.dmp_node.set_parameters([Parameter(name, value=value)])[0]
                accepted = bool(result.successful)
            except Exception as exc:  # noqa: BLE001 - rclpy raises for some refusals
                accepted = False
                requests[f"parameter refused by raising {type(exc).__name__}"] += 1
            kind = "valid" if valid else "invalid"
            requests[f"parameter ({kind}) {'accepted' if accepted else 'refused'}"] += 1
            if accepted and not valid:
                self.report.invalid_parameters_accepted.append(f"{name}={value!r}")


def run_stress(seconds: float = 60.0, seed: int = 0, max_steps: int | None = None,
               progress: Callable[[StressReport], None] | None = None) -> StressReport:  # fmt: skip
    """Drive the graph with every bad input and fault at random for ``seconds`` (wall clock)
    or ``max_steps`` steps, whichever ends first; return the report."""
    rng = np.random.default_rng(seed)
    report = StressReport(seed=seed)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dmp_stress_") as tmp, captured_stderr() as log:
        corrupt = Path(tmp) / "corrupt_dmp.yaml"
        corrupt.write_bytes(b"format: dmp_handover.dmp\nversion: [\x00\xff")
        graph = SimGraph(nodes=("skeleton_adapter", "dmp_node", "lwr_driver"),
                         raise_exceptions=False)  # fmt: skip
        graph.keep_setpoints = False
        try:
            chaos = _Chaos(graph, rng, report, str(corrupt))
            last_progress = started
            while (max_steps is None or graph.steps < max_steps) and \
                    time.perf_counter() - started < seconds:
                chaos.step()
                if progress is not None and time.perf_counter() - last_progress > 5.0:
                    last_progress = time.perf_counter()
                    report.monitor = graph.monitor.summary()
                    report.steps = graph.steps
                    progress(report)
        finally:
            report.steps = graph.steps
            report.sim_seconds = graph.steps * PERIOD_NS * 1e-9
            report.monitor = graph.monitor.summary()
            report.crashes = list(graph.exceptions)
            graph.close()
        text = log()
    report.wall_seconds = time.perf_counter() - started
    report.tracebacks = text.count("Traceback")
    report.error_lines = [line for line in text.splitlines() if "[ERROR]" in line]
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=None,
                        help="wall-clock budget (default 60 s; with --steps: no limit)")
    parser.add_argument("--steps", type=int, default=None, help="number of 2 ms steps")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = parser.parse_args(argv)
    seconds = args.seconds if args.seconds is not None else (
        60.0 if args.steps is None else math.inf)  # fmt: skip

    def progress(report: StressReport) -> None:
        m = report.monitor
        print(f"  {report.steps} steps, {m['checked']} setpoints checked, "
              f"{m['violations']} violations", flush=True)  # fmt: skip

    report = run_stress(seconds, args.seed, args.steps, progress)
    print(report.table())
    return 0 if report.ok else 1
