"""Safety envelope between the DMP and the robot: joint, workspace and tool-speed limits.

The envelope is the last thing every joint setpoint goes through before it is published
(``dmp_node``). It is independent of the DMP: whatever target it is given (a jump, a NaN, a
configuration outside the joint range, a tool pose outside the workspace), the setpoint it
returns

- lies inside the joint range ``[lower, upper]``;
- changes no faster than the velocity limit and the acceleration limit allow;
- keeps the tool inside the :class:`Workspace` (a box in ``lwr_base`` minus a keep-out sphere
  around the robot's own base);
- keeps the tool's Cartesian speed under ``max_tool_speed``.

How
---
Each control cycle the setpoint follows the target along a time-optimal, acceleration-limited
(optionally jerk-limited) trajectory computed online by `Ruckig`_ (Berscheid and Kröger,
"Jerk-limited Real-time Trajectory Generation with Arbitrary Target States", RSS 2021). The
candidate for the next cycle is accepted only if, from its state, the *safety brake* (below)
would still bring the robot to rest inside the joint range and inside the workspace; otherwise
the step is blended toward the safety brake until it is acceptable (the brake itself always is,
by induction). Because every published setpoint is a sample of one continuous trajectory whose
velocity and acceleration never leave the limits, the finite differences of the published
samples obey the same limits (see :meth:`SafetyEnvelope.filter`).

The safety brake decelerates all joints along a straight line in joint space (phase
synchronised), at the largest constant deceleration that no joint's acceleration limit forbids:

.. math::

    T = \\max_i \\frac{|\\dot q_i|}{a_{\\max,i}}, \\qquad
    q(t) = q + \\dot q\\, t - \\frac{\\dot q}{2T} t^2 \\quad (0 \\le t \\le T), \\qquad
    q_{\\text{stop}} = q + \\frac{T}{2} \\dot q .

.. _Ruckig: https://github.com/pantor/ruckig

Conventions
-----------
``lwr_base`` (docs/ros_graph.md): origin at the receiver's shoulder (the robot's A2 axis),
z up, x horizontal toward the partner. The arm hangs from a mount whose flange is 0.31 m above
the origin (``kinematics/urdf/lwr4plus.urdf``). Handover targets are typically
x 0.2..0.7 m, y -0.4..0.4 m, z -0.6..-0.1 m.

The default tool speed limit, 1.2 m/s, is below the speed that ISO/TS 15066:2016 Annex A
(power and force limiting, transient contact) permits against the hand:
:math:`v_{\\max} = F_T / \\sqrt{\\mu k}` with the hand's transient force limit
F_T = 2 x 140 N, spring constant k = 75 N/mm and effective mass m_H = 0.6 kg, the robot's
effective mass m_R = M/2 + m_L = 8.5 kg for the 16 kg LWR 4+ holding 0.5 kg, so
mu = (1/m_H + 1/m_R)^-1 = 0.56 kg and v_max = 280 / sqrt(0.56 * 75000) = 1.37 m/s. It is a
default for a simulation, not a risk assessment; ISO 10218-1 reduced speed (0.25 m/s) is the
setting for teaching.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml
from ruckig import (
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

__all__ = [
    "CONFIG_DESCRIPTIONS",
    "EnvelopeState",
    "EnvelopeStatus",
    "SafetyEnvelope",
    "SafetyLimits",
    "Workspace",
]

# --------------------------------------------------------------------------------------------
# Workspace
# --------------------------------------------------------------------------------------------


def _point3(value: Any, name: str) -> np.ndarray:
    p = np.asarray(value, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector (x, y, z) in metres, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p.tolist()}")
    return p


class Workspace:
    """Where the tool may be: an axis-aligned box minus a keep-out sphere.

    .. math::

        \\mathcal W = \\{p : p_{\\min} \\le p \\le p_{\\max}\\}
                     \\setminus \\{p : \\lVert p - c \\rVert < r\\}

    The keep-out sphere (centre ``keep_out_center``, radius ``keep_out_radius``) surrounds the
    robot's own base and shoulder, so the tool (and the object it holds) never comes close to
    the mount. A sphere rather than a vertical cylinder because the arm hangs from its base:
    below the shoulder there is only the arm itself, which the joint limits look after.

    Parameters
    ----------
    minimum, maximum : array_like, shape (3,)
        Box corners in ``lwr_base``, metres; ``minimum < maximum`` on every axis.
    keep_out_center : array_like, shape (3,)
        Centre of the keep-out sphere, metres.
    keep_out_radius : float
        Radius of the keep-out sphere, metres (0 disables it).

    Raises
    ------
    ValueError
        Non-finite or misshapen corners, an empty box, a negative radius, or a sphere that
        covers the whole box (no allowed point left).
    """

    def __init__(
        self,
        minimum: Any,
        maximum: Any,
        keep_out_center: Any = (0.0, 0.0, 0.0),
        keep_out_radius: float = 0.0,
    ) -> None:
        self.minimum = _point3(minimum, "workspace_min")
        self.maximum = _point3(maximum, "workspace_max")
        if not np.all(self.minimum < self.maximum):
            raise ValueError(
                "workspace_min must be below workspace_max on every axis, got "
                f"{self.minimum.tolist()} and {self.maximum.tolist()}"
            )
        self.keep_out_center = _point3(keep_out_center, "keep_out_center")
        radius = float(keep_out_radius)
        if not math.isfinite(radius) or radius < 0.0:
            raise ValueError(f"keep_out_radius must be finite and >= 0 m, got {keep_out_radius}")
        self.keep_out_radius = radius
        self._box = (tuple(self.minimum.tolist()), tuple(self.maximum.tolist()))
        self._center = tuple(self.keep_out_center.tolist())
        corners = self._corners()
        if np.max(np.linalg.norm(corners - self.keep_out_center, axis=1)) <= radius:
            raise ValueError(
                f"keep_out_radius {radius} m covers the whole workspace box: no allowed point"
            )

    def __repr__(self) -> str:
        return (
            f"Workspace(minimum={self.minimum.tolist()}, maximum={self.maximum.tolist()}, "
            f"keep_out_center={self.keep_out_center.tolist()}, "
            f"keep_out_radius={self.keep_out_radius})"
        )

    def _corners(self) -> np.ndarray:
        lo, hi = self.minimum, self.maximum
        return np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )

    def shrunk(self, margin: float) -> Workspace:
        """The workspace with every boundary moved ``margin`` metres inward.

        Raises
        ------
        ValueError
            If ``margin`` is negative or leaves no allowed point.
        """
        margin = float(margin)
        if not math.isfinite(margin) or margin < 0.0:
            raise ValueError(f"workspace_margin must be finite and >= 0 m, got {margin}")
        if not np.all(self.maximum - self.minimum > 2.0 * margin):
            raise ValueError(
                f"workspace_margin {margin} m leaves no room in the workspace box "
                f"{self.minimum.tolist()}..{self.maximum.tolist()}"
            )
        radius = self.keep_out_radius + margin if self.keep_out_radius > 0.0 else 0.0
        return Workspace(self.minimum + margin, self.maximum - margin, self.keep_out_center, radius)

    def contains(self, point: Any) -> bool:
        """Whether ``point`` (3,) is in the workspace; False for NaN."""
        p = np.asarray(point, dtype=float)
        if not (np.all(p >= self.minimum) and np.all(p <= self.maximum)):
            return False
        d = p - self.keep_out_center
        return bool(d @ d >= self.keep_out_radius**2)

    def distance_outside(self, point: Any) -> float:
        """How far ``point`` (3,) is outside: distance to the box plus depth into the sphere.

        0 for a point inside. A cheap measure (not the exact distance to the set) used to
        check that a motion starting outside never moves further out. Plain-float arithmetic:
        it runs several times per control cycle.
        """
        x, y, z = point
        (x0, y0, z0), (x1, y1, z1) = self._box
        ex = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
        ey = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
        ez = z0 - z if z < z0 else (z - z1 if z > z1 else 0.0)
        outside = math.sqrt(ex * ex + ey * ey + ez * ez)
        r = self.keep_out_radius
        if r > 0.0:
            cx, cy, cz = self._center
            depth = r - math.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
            if depth > 0.0:
                outside += depth
        return outside

    def segment_clear(self, a: Any, b: Any) -> bool:
        """Whether the segment from ``a`` to ``b`` (3,) stays out of the keep-out sphere."""
        r = self.keep_out_radius
        if r <= 0.0:
            return True
        ax, ay, az = a
        abx, aby, abz = b[0] - ax, b[1] - ay, b[2] - az
        cx, cy, cz = self._center
        cax, cay, caz = cx - ax, cy - ay, cz - az
        length2 = abx * abx + aby * aby + abz * abz
        s = 0.0
        if length2 > 0.0:
            s = min(1.0, max(0.0, (cax * abx + cay * aby + caz * abz) / length2))
        dx, dy, dz = cax - s * abx, cay - s * aby, caz - s * abz
        return dx * dx + dy * dy + dz * dz >= r * r

    def clamp(self, point: Any) -> tuple[np.ndarray, bool]:
        """The allowed point nearest to ``point`` (for goals outside the workspace).

        The point is first clamped to the box; if that lands inside the keep-out sphere it is
        pushed out radially from the sphere's centre (along +x, toward the partner, from the
        centre itself). Where the radial push would leave the box, the nearest of the points
        where the sphere meets the box along the coordinate axes, or the nearest box corner
        outside the sphere, is used. The result is always inside the workspace.

        Parameters
        ----------
        point : array_like, shape (3,)
            A position in ``lwr_base``, metres.

        Returns
        -------
        point : numpy.ndarray, shape (3,)
            The clamped position (a copy).
        clamped : bool
            Whether it differs from the input.

        Raises
        ------
        ValueError
            If ``point`` is not a finite 3-vector (a NaN goal has no nearest point: the caller
            decides to hold instead).
        """
        p = _point3(point, "point")
        if self.contains(p):
            return p.copy(), False
        boxed = np.minimum(np.maximum(p, self.minimum), self.maximum)
        if self.contains(boxed):
            return boxed, True
        c, r = self.keep_out_center, self.keep_out_radius
        # Slightly more than r so that rounding never leaves the point a hair inside the sphere.
        r_out = r * (1.0 + 1e-12) + 1e-12
        d = boxed - c
        n = float(np.linalg.norm(d))
        direction = d / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])
        candidates = [c + direction * r_out]
        for axis in range(3):
            others = d.copy()
            others[axis] = 0.0
            rest = r_out**2 - others @ others
            if rest > 0.0:
                for sign in (1.0, -1.0):
                    q = boxed.copy()
                    q[axis] = c[axis] + sign * math.sqrt(rest)
                    candidates.append(q)
        candidates.extend(self._corners())
        best, best_d = None, math.inf
        for q in candidates:
            if self.contains(q):
                dq = float(np.linalg.norm(q - boxed))
                if dq < best_d:
                    best, best_d = np.asarray(q, dtype=float), dq
        # A corner outside the sphere exists (checked in __init__), so best is never None.
        assert best is not None
        return best.copy(), True


# --------------------------------------------------------------------------------------------
# Limits
# --------------------------------------------------------------------------------------------

#: Every key accepted by :meth:`SafetyLimits.from_dict` (and ``config/safety.yaml``), with its
#: meaning and unit, for declaring them as ROS parameters.
CONFIG_DESCRIPTIONS: dict[str, str] = {
    "lower": "lower joint limits, rad (7 values; default: the robot model)",
    "upper": "upper joint limits, rad (7 values; default: the robot model)",
    "velocity": "joint speed limits, rad/s (7 values; default: the robot model)",
    "acceleration": "joint acceleration limits, rad/s^2 (7 values; default: the robot model)",
    "jerk": "joint jerk limits, rad/s^3 (7 values, or one for every joint; [0.0]: none, "
    "acceleration-limited)",
    "velocity_scale": "fraction (0, 1] of the joint speed limits the envelope may use",
    "acceleration_scale": "fraction (0, 1] of the joint acceleration limits the envelope may use",
    "workspace_min": "workspace box lower corner in lwr_base, m (x, y, z)",
    "workspace_max": "workspace box upper corner in lwr_base, m (x, y, z)",
    "keep_out_center": "centre of the keep-out sphere around the robot's base, lwr_base, m",
    "keep_out_radius": "radius of the keep-out sphere around the robot's base, m (0: none)",
    "max_tool_speed": "maximum Cartesian tool speed, m/s",
    "joint_margin": "targets are kept this far inside the joint range, rad",
    "workspace_margin": "predicted tool positions are kept this far inside the workspace, m",
    "tool_speed_margin": "fraction of max_tool_speed kept in reserve during normal motion",
}

_VECTOR7 = ("lower", "upper", "velocity", "acceleration")


@dataclass(frozen=True, eq=False)
class SafetyLimits:
    """Every limit the :class:`SafetyEnvelope` enforces.

    Parameters
    ----------
    lower, upper : array_like, shape (n,)
        Joint range, rad.
    velocity : array_like, shape (n,)
        Joint speed limits, rad/s (> 0).
    acceleration : array_like, shape (n,)
        Joint acceleration limits, rad/s² (> 0).
    jerk : array_like, shape (n,) or (1,), optional
        Joint jerk limits, rad/s³ (> 0), one per joint or one for all. None, ``()`` or ``(0.0,)``
        (the default, so that the ROS parameter ``safety.jerk`` is a double array of one or
        seven values): acceleration-limited motion, stored as None. A jerk limit shapes
        normal motion; the safety brake may change the acceleration at once (position,
        velocity and acceleration limits always hold, jerk is a comfort limit).
    workspace_min, workspace_max : array_like, shape (3,)
        Box corners in ``lwr_base``, m. Default x -0.15..0.95, y -0.6..0.6, z -1.05..0.25:
        every handover target and the hanging rest pose (tool about 1 m below the shoulder),
        nothing behind the shoulder plane further than 0.15 m, nothing above the robot's mount
        flange (0.31 m).
    keep_out_center : array_like, shape (3,)
        Centre of the keep-out sphere, m. Default (0, 0, 0.1): between the shoulder (A2 axis,
        the origin) and the mount flange.
    keep_out_radius : float
        Radius of the keep-out sphere, m. Default 0.2: the A1/A2 housings (radius ~0.07 m)
        plus the object held in the hand (~0.1 m); still clear of the closest typical
        handover target (0.2, 0, -0.1) by 0.08 m.
    max_tool_speed : float
        Maximum Cartesian speed of the tool, m/s. Default 1.2 (see the module docstring,
        ISO/TS 15066 Annex A).
    joint_margin : float
        Targets are clipped this far inside the joint range, rad (default 0.02).
    workspace_margin : float
        The envelope keeps the tool's predicted stopping path this far inside the workspace, m
        (default 0.02); it absorbs the curvature of the tool's path between the checked points.
    tool_speed_margin : float
        Fraction of ``max_tool_speed`` kept in reserve during normal motion (default 0.05), so
        that the safety brake, along which the tool speed is not re-checked, stays under it.

    Raises
    ------
    ValueError
        A field of the wrong shape, non-finite, out of range (message names the field).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray | None = (0.0,)  # type: ignore[assignment]  # [0.0]: none (stored as None)
    workspace_min: np.ndarray = (-0.15, -0.6, -1.05)  # type: ignore[assignment]
    workspace_max: np.ndarray = (0.95, 0.6, 0.25)  # type: ignore[assignment]
    keep_out_center: np.ndarray = (0.0, 0.0, 0.1)  # type: ignore[assignment]
    keep_out_radius: float = 0.2
    max_tool_speed: float = 1.2
    joint_margin: float = 0.02
    workspace_margin: float = 0.02
    tool_speed_margin: float = 0.05

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        lower = self._vector("lower", self.lower, None)
        n = lower.shape[0]
        set_(self, "lower", lower)
        for name in ("upper", "velocity", "acceleration"):
            set_(self, name, self._vector(name, getattr(self, name), n))
        if not np.all(self.lower < self.upper):
            raise ValueError(
                f"lower must be below upper for every joint, got {self.lower} and {self.upper}"
            )
        for name in ("velocity", "acceleration"):
            if not np.all(getattr(self, name) > 0.0):
                raise ValueError(f"{name} limits must be > 0, got {getattr(self, name)}")
        jerk = self.jerk
        if jerk is not None:
            jerk = np.asarray(jerk, dtype=float)
            if jerk.size == 0 or (jerk.size == 1 and float(jerk.reshape(-1)[0]) == 0.0):
                jerk = None
            else:
                if jerk.size == 1:
                    jerk = np.full(n, float(jerk.reshape(-1)[0]))
                jerk = self._vector("jerk", jerk, n)
                if not np.all(jerk > 0.0):
                    raise ValueError(f"jerk limits must be > 0 (or 0 for none), got {jerk}")
        set_(self, "jerk", jerk)
        for name in ("workspace_min", "workspace_max", "keep_out_center"):
            set_(self, name, _point3(getattr(self, name), name))
        for name in (
            "keep_out_radius",
            "max_tool_speed",
            "joint_margin",
            "workspace_margin",
            "tool_speed_margin",
        ):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number, got {value!r}") from None
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
            set_(self, name, value)
        if self.max_tool_speed <= 0.0:
            raise ValueError(f"max_tool_speed must be > 0 m/s, got {self.max_tool_speed}")
        if self.tool_speed_margin >= 1.0:
            raise ValueError(f"tool_speed_margin must be in [0, 1), got {self.tool_speed_margin}")
        if not np.all(self.upper - self.lower > 2.0 * self.joint_margin):
            raise ValueError(f"joint_margin {self.joint_margin} rad leaves no joint range")
        # Both the workspace and its shrunk version must be non-empty: build them once to check.
        self.workspace.shrunk(self.workspace_margin)
        for f in fields(self):  # frozen means frozen: no in-place edits of the arrays either
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @staticmethod
    def _vector(name: str, value: Any, n: int | None) -> np.ndarray:
        v = np.array(value, dtype=float).reshape(-1) if np.ndim(value) <= 1 else None
        if v is None or v.size == 0 or (n is not None and v.shape != (n,)):
            shape = np.shape(value)
            expected = f"({n},)" if n is not None else "(n,) with n >= 1"
            raise ValueError(f"{name} must have shape {expected}, got shape {shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {v.tolist()}")
        return v

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return int(self.lower.shape[0])

    @property
    def workspace(self) -> Workspace:
        """The region the tool must stay in (box minus keep-out sphere)."""
        return Workspace(
            self.workspace_min, self.workspace_max, self.keep_out_center, self.keep_out_radius
        )

    # -- constructors -------------------------------------------------------------------------

    @classmethod
    def from_kinematics(cls, kinematics: Any, **overrides: Any) -> SafetyLimits:
        """Limits from a robot model (joint range, speeds, accelerations) plus overrides.

        Parameters
        ----------
        kinematics : LwrKinematics or similar
            Provides ``lower``, ``upper``, ``velocity_limit``, ``acceleration_limit`` (n,).
        **overrides
            Any field of :class:`SafetyLimits`, and ``velocity_scale`` / ``acceleration_scale``
            (fractions in (0, 1] of the model's limits).

        Raises
        ------
        ValueError
            Unknown override, or an invalid value (message names the field).
        """
        data = dict(overrides)
        base = {
            "lower": kinematics.lower,
            "upper": kinematics.upper,
            "velocity": kinematics.velocity_limit,
            "acceleration": kinematics.acceleration_limit,
        }
        for key, value in base.items():
            data.setdefault(key, value)
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], kinematics: Any = None) -> SafetyLimits:
        """Limits from a mapping with the keys of :data:`CONFIG_DESCRIPTIONS`.

        Joint limits missing from ``data`` come from ``kinematics``; ``velocity_scale`` and
        ``acceleration_scale`` multiply the joint speed and acceleration limits.

        Raises
        ------
        ValueError
            Unknown key, missing joint limits with no ``kinematics``, or an invalid value.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"safety limits must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - set(CONFIG_DESCRIPTIONS))
        if unknown:
            expected = ", ".join(sorted(CONFIG_DESCRIPTIONS))
            raise ValueError(f"unknown safety limit {unknown[0]!r}; expected one of: {expected}")
        values = dict(data)
        if kinematics is not None:
            values.setdefault("lower", kinematics.lower)
            values.setdefault("upper", kinematics.upper)
            values.setdefault("velocity", kinematics.velocity_limit)
            values.setdefault("acceleration", kinematics.acceleration_limit)
        missing = [name for name in _VECTOR7 if name not in values]
        if missing:
            raise ValueError(f"{missing[0]} missing: give it or pass the robot's kinematics")
        for scale_name, target in (
            ("velocity_scale", "velocity"),
            ("acceleration_scale", "acceleration"),
        ):
            scale = values.pop(scale_name, 1.0)
            try:
                scale = float(scale)
            except (TypeError, ValueError):
                raise ValueError(f"{scale_name} must be a number, got {scale!r}") from None
            if not (0.0 < scale <= 1.0):
                raise ValueError(f"{scale_name} must be in (0, 1], got {scale}")
            values[target] = cls._vector(target, values[target], None) * scale
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path, kinematics: Any = None) -> SafetyLimits:
        """Limits from a YAML file: a plain mapping, or a ROS 2 parameter file.

        In a parameter file (``<node or /**>: ros__parameters: safety: {...}``) the ``safety``
        section of the first node that has one is used; in a plain file the top-level mapping
        or its ``safety`` section.

        Raises
        ------
        ValueError
            The file is unreadable, not a mapping, or holds an invalid value (the message names
            the file and the field).
        """
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as error:
            raise ValueError(f"{path}: cannot read safety limits: {error}") from None
        section = _safety_section(data)
        if section is None:
            raise ValueError(f"{path}: no safety limits mapping found")
        try:
            return cls.from_dict(section, kinematics)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python mapping that :meth:`from_dict` reads back (jerk None -> 0.0)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                value = 0.0
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out


def _safety_section(data: Any) -> Mapping[str, Any] | None:
    if not isinstance(data, Mapping):
        return None
    for value in data.values():  # ROS 2 parameter file: node -> ros__parameters -> safety
        if isinstance(value, Mapping) and isinstance(value.get("ros__parameters"), Mapping):
            params = value["ros__parameters"]
            if isinstance(params.get("safety"), Mapping):
                return params["safety"]
    if isinstance(data.get("safety"), Mapping):
        return data["safety"]
    return data


# --------------------------------------------------------------------------------------------
# Envelope
# --------------------------------------------------------------------------------------------


class EnvelopeState(NamedTuple):
    """Joint position (rad) and velocity (rad/s) of the last setpoint."""

    q: np.ndarray
    dq: np.ndarray


class EnvelopeStatus:
    """What the envelope did in the last cycle (:attr:`SafetyEnvelope.status`)."""

    IDLE = "idle"  #: not reset yet
    TRACKING = "tracking"  #: following the target, no Cartesian limit active
    LIMITED = "limited"  #: step scaled toward the brake (workspace, tool speed or joint range)
    BRAKING = "braking"  #: safety brake (stop(), a NaN target, or no acceptable step)
    HOLDING = "holding"  #: at rest after a brake


class SafetyEnvelope:
    """Filters joint targets into setpoints that respect :class:`SafetyLimits`.

    Parameters
    ----------
    kinematics : LwrKinematics or similar
        ``forward(q) -> (4, 4)`` tool pose in ``lwr_base``.
    limits : SafetyLimits, optional
        Default: ``SafetyLimits.from_kinematics(kinematics)``.
    dt : float
        Nominal control period, s: the time between two :meth:`filter` (or :meth:`stop`) calls
        when they do not say otherwise. Each call may give its own ``dt`` (the time since the
        previous setpoint, as sampled): the limits are then judged on the setpoints' stamps.
    refinements : int
        Bisection steps used to find the largest acceptable step between the followed
        trajectory and the brake (each costs up to two forward kinematics).

    Raises
    ------
    ValueError
        ``dt`` not finite and > 0, or ``refinements`` < 0.

    Notes
    -----
    The per-cycle path works on plain Python floats: for 7 joints that is several times faster
    than numpy, whose per-call overhead dominates on such small vectors. Ruckig's input and
    output objects are allocated once.
    """

    def __init__(
        self,
        kinematics: Any,
        limits: SafetyLimits | None = None,
        dt: float = 0.01,
        refinements: int = 3,
    ) -> None:
        dt = float(dt)
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        if int(refinements) < 0:
            raise ValueError(f"refinements must be >= 0, got {refinements}")
        self.kinematics = kinematics
        self.limits = limits if limits is not None else SafetyLimits.from_kinematics(kinematics)
        self.dt = dt
        self._step_dt = dt  # the period of the current (last) call
        self.refinements = int(refinements)
        lim = self.limits
        n = lim.n_joints
        self._n = n
        self._forward: Callable[[np.ndarray], np.ndarray] = kinematics.forward
        self._workspace = lim.workspace.shrunk(lim.workspace_margin)
        self._lower: list[float] = lim.lower.tolist()
        self._upper: list[float] = lim.upper.tolist()
        self._target_lower = (lim.lower + lim.joint_margin).tolist()
        self._target_upper = (lim.upper - lim.joint_margin).tolist()
        self._vmax: list[float] = lim.velocity.tolist()
        self._inv_amax: list[float] = (1.0 / lim.acceleration).tolist()
        self._tool_speed = lim.max_tool_speed * (1.0 - lim.tool_speed_margin)
        self._tool_step = self._tool_speed * dt

        self._otg = Ruckig(n, dt)
        self._inp = InputParameter(n)
        self._out = OutputParameter(n)
        self._inp.max_velocity = lim.velocity.tolist()
        self._inp.max_acceleration = lim.acceleration.tolist()
        if lim.jerk is not None:
            self._inp.max_jerk = lim.jerk.tolist()
        self._inp.synchronization = Synchronization.Phase
        self._inp.target_acceleration = [0.0] * n
        self._inp.minimum_duration = dt

        self._zeros = [0.0] * n
        self._q = [0.0] * n
        self._dq = [0.0] * n
        self._ddq = [0.0] * n
        self._ruckig_has_state = False  # whether inp.current_* already hold (q, dq, ddq)
        self._tool: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._stop_tool: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._outside = 0.0  # distance_outside of the current tool position
        self._stop_outside = 0.0  # distance_outside of the tool where the brake would stop
        self._stop_lower = list(self._lower)  # joint range, widened after a reset outside it
        self._stop_upper = list(self._upper)
        self._widened = False
        self._last_target = [0.0] * n
        self._have_last_target = False
        self._last_slope = [0.0] * n  # (last target - the one before) / the period between
        self._last_target_dt = dt
        self._have_target_slope = False
        self._status = EnvelopeStatus.IDLE
        self._last_step = 0.0  # tool displacement over the last cycle, m

    # -- public ---------------------------------------------------------------------------------

    @property
    def goal_workspace(self) -> Workspace:
        """Clamp Cartesian goals to this: the tool can come to rest anywhere inside it.

        It is :attr:`SafetyLimits.workspace` shrunk by ``workspace_margin``.
        """
        return self._workspace

    @property
    def state(self) -> EnvelopeState:
        """Position (rad) and velocity (rad/s) of the last setpoint (new arrays)."""
        return EnvelopeState(np.array(self._q), np.array(self._dq))

    @property
    def status(self) -> str:
        """What the last cycle did: one of :class:`EnvelopeStatus`."""
        return self._status

    @property
    def tool_position(self) -> np.ndarray:
        """Tool position of the last setpoint in ``lwr_base``, m (new array)."""
        return np.array(self._tool)

    @property
    def tool_speed(self) -> float:
        """Cartesian tool speed over the last cycle, m/s."""
        return self._last_step / self._step_dt

    @property
    def acceleration(self) -> np.ndarray:
        """Joint acceleration (rad/s^2) of the last setpoint's state (new array)."""
        return np.array(self._ddq)

    @property
    def last_dt(self) -> float:
        """The period of the last :meth:`filter` or :meth:`stop` call, s."""
        return self._step_dt

    def _use_period(self, dt: float | None) -> None:
        """Set the period of this call: Ruckig's cycle, the minimum duration, the tool step."""
        if dt is None:
            dt = self.dt
        elif dt == self._step_dt:
            return
        else:
            dt = float(dt)
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
        if dt != self._step_dt:
            self._step_dt = dt
            self._otg.delta_time = dt
            self._inp.minimum_duration = dt
            self._tool_step = self._tool_speed * dt

    def reset(self, q_measured: Any) -> None:
        """Start from the measured joint position, at rest (no jump after a driver restart).

        A measured position outside the joint range or a tool outside the workspace is
        accepted as it is: from there the envelope allows only motions that do not go further
        out (targets are inside the range, so it moves back in).

        Raises
        ------
        ValueError
            If ``q_measured`` is not a finite vector of length n.
        """
        q = np.asarray(q_measured, dtype=float)
        if q.shape != (self._n,) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"q_measured must be {self._n} finite joint angles in rad, got {q_measured!r}"
            )
        self._q = q.tolist()
        self._dq = [0.0] * self._n
        self._ddq = [0.0] * self._n
        self._ruckig_has_state = False
        self._tool = self._stop_tool = self._tool_of(self._q)
        self._outside = self._stop_outside = self._workspace.distance_outside(self._tool)
        self._stop_lower = [min(a, b) for a, b in zip(self._lower, self._q, strict=True)]
        self._stop_upper = [max(a, b) for a, b in zip(self._upper, self._q, strict=True)]
        self._widened = self._stop_lower != self._lower or self._stop_upper != self._upper
        self._have_last_target = self._have_target_slope = False
        self._status = EnvelopeStatus.HOLDING
        self._last_step = 0.0

    def _ruckig_update(self, inp: InputParameter, out: OutputParameter) -> Result | None:
        """One ruckig cycle; None where ruckig raises (its Python binding throws on some
        numerically hard inputs instead of returning an error result): the caller brakes."""
        try:
            return self._otg.update(inp, out)
        except RuckigError:
            self._ruckig_has_state = False
            return None

    def filter(
        self, q_target: Any, dt: float | None = None, target_velocity: Any = None
    ) -> np.ndarray:
        r"""The setpoint for the next control cycle, following ``q_target`` within the limits.

        The target is clipped into the joint range (less ``joint_margin``) and followed by
        Ruckig's time-optimal trajectory, with the target's velocity estimated from the last
        three targets and their times (the slope of the quadratic through them at the last,
        exact for a target at constant acceleration however the calls are spaced; zero when
        they jump faster than the speed limits) and a minimum duration
        of one period, so that a target sequence that already respects every limit comes out
        unchanged (Ruckig then interpolates it exactly). The candidate state
        :math:`(q', \dot q')` after one period is accepted when

        - :math:`q'` and the brake's stop point :math:`q' + \tfrac{T'}{2}\dot q'` are in the
          joint range;
        - the tool at both points is inside :attr:`goal_workspace` and the segment between them
          clears the keep-out sphere (or, when the tool started outside, is no further out);
        - the tool's speed over the step, :math:`\lVert p(q') - p(q) \rVert / \Delta t`, and
          over the first step of the brake from :math:`(q', \dot q')` (which starts at the
          step's end velocity) are at most ``max_tool_speed * (1 - tool_speed_margin)``.

        Otherwise the step becomes the convex blend
        :math:`(1-\lambda)\,\text{candidate} + \lambda\,\text{brake}` with the smallest
        acceptable :math:`\lambda` found by bisection, and the brake (:math:`\lambda = 1`)
        when none is found. The brake is always acceptable: its stop point is the current
        state's, accepted a cycle earlier. It is the least-bad option when nothing else is: it
        never breaks the joint limits and stops as fast as they allow; the tool's path along
        it is only predicted (at its two ends), which ``workspace_margin`` and
        ``tool_speed_margin`` cover.

        Discretisation: the published samples lie on one continuous trajectory (each cycle
        starts from the previous state) whose velocity and acceleration stay within the limits
        (Ruckig's profiles, the constant-deceleration brake, and convex blends of the two,
        which start from the same state, all do). By the mean-value theorem
        :math:`|q_{k+1} - q_k| / \Delta t \le v_{\max}`, and the second difference is the
        acceleration averaged with a unit-area triangular kernel, so
        :math:`|q_{k+1} - 2q_k + q_{k-1}| / \Delta t^2 \le a_{\max}`, both exactly (up to
        rounding), with no discretisation term. With irregular periods (each call's ``dt``) the
        same holds on the setpoints' stamps: :math:`|q_{k+1} - q_k| \le v_{\max} \Delta t_k`
        and the second divided difference
        :math:`2\,|(q_{k+1} - q_k)/\Delta t_k - (q_k - q_{k-1})/\Delta t_{k-1}| /
        (\Delta t_k + \Delta t_{k-1}) \le a_{\max}` (its Peano kernel is positive with unit
        area).

        Parameters
        ----------
        q_target : array_like, shape (n,)
            Desired joint position, rad. NaN or inf anywhere means "hold": the envelope brakes
            to rest as :meth:`stop` does.
        dt : float, optional
            Time from the previous setpoint to this one, s (> 0); default the nominal
            :attr:`dt`. Ruckig's cycle, the minimum duration, the target's velocity estimate,
            the tool-speed step and the brake all use it.
        target_velocity : array_like, shape (n,), optional
            The target's velocity (rad/s) when the caller knows it (after a long gap the
            estimate from the targets is the velocity in its middle); default: estimated.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The joint setpoint, rad (a new array).

        Raises
        ------
        ValueError
            If ``q_target`` does not have shape (n,), or ``dt`` is not finite and > 0.
        RuntimeError
            If :meth:`reset` was never called.
        """
        self._use_period(dt)
        values = np.asarray(q_target, dtype=float)
        if values.shape != (self._n,):
            raise ValueError(f"q_target must have shape ({self._n},), got {values.shape}")
        if self._status == EnvelopeStatus.IDLE:
            raise RuntimeError("SafetyEnvelope.reset(q_measured) must be called before filter()")
        target = values.tolist()
        if not all(map(math.isfinite, target)):
            return self.stop(dt)
        target = [
            lo if t < lo else (hi if t > hi else t)
            for t, lo, hi in zip(target, self._target_lower, self._target_upper, strict=True)
        ]
        given_velocity, target_velocity = target_velocity, self._zeros
        dt = self._step_dt
        if self._have_last_target:
            # the target's velocity at its time: the derivative of the quadratic through the
            # last three targets (exact for a target moving at constant acceleration, at any
            # spacing of the calls), or the difference of the last two after a (re)start
            rate = 1.0 / dt
            slope = [(t - p) * rate for t, p in zip(target, self._last_target, strict=True)]
            estimate = slope
            if self._have_target_slope:
                w = dt / (dt + self._last_target_dt)
                estimate = [v + w * (v - u) for v, u in zip(slope, self._last_slope, strict=True)]
            self._last_slope = slope
            self._have_target_slope = True
            if given_velocity is not None:
                estimate = np.asarray(given_velocity, dtype=float).tolist()
            if all(abs(v) < m for v, m in zip(estimate, self._vmax, strict=True)):
                target_velocity = estimate  # else a jump, not a motion: arrive at rest
        self._last_target = target
        self._last_target_dt = dt
        self._have_last_target = True

        inp, out = self._inp, self._out
        if not self._ruckig_has_state:
            inp.current_position = self._q
            inp.current_velocity = self._dq
            inp.current_acceleration = self._ddq
        inp.target_position = target
        inp.target_velocity = target_velocity
        result = self._ruckig_update(inp, out)
        if result != Result.Working and result != Result.Finished:
            if target_velocity is not self._zeros:
                inp.target_velocity = self._zeros
                result = self._ruckig_update(inp, out)
            if result != Result.Working and result != Result.Finished:
                return self._commit(*self._brake_step(), EnvelopeStatus.BRAKING)

        cand_q, cand_dq = out.new_position, out.new_velocity
        checked = self._check(cand_q, cand_dq)
        if checked is not None:
            out.pass_to_input(inp)
            setpoint = self._commit(
                cand_q, cand_dq, out.new_acceleration, EnvelopeStatus.TRACKING, checked
            )
            self._ruckig_has_state = True
            return setpoint

        # Bisection for the smallest blend weight toward the brake that is acceptable.
        cand_ddq = out.new_acceleration
        bq, bdq, bddq = self._brake_step()
        low, high, best = 0.0, 1.0, None
        for _ in range(self.refinements):
            lam = 0.5 * (low + high)
            q = [c + lam * (b - c) for c, b in zip(cand_q, bq, strict=True)]
            dq = [c + lam * (b - c) for c, b in zip(cand_dq, bdq, strict=True)]
            checked = self._check(q, dq)
            if checked is not None:
                high = lam
                best = (q, dq, lam, checked)
            else:
                low = lam
        if best is not None:
            q, dq, lam, checked = best
            ddq = [c + lam * (b - c) for c, b in zip(cand_ddq, bddq, strict=True)]
            return self._commit(q, dq, ddq, EnvelopeStatus.LIMITED, checked)
        return self._commit(bq, bdq, bddq, EnvelopeStatus.BRAKING)

    def stop(self, dt: float | None = None) -> np.ndarray:
        r"""Brake to rest within the acceleration limits, then hold.

        One call per control cycle, like :meth:`filter`. From joint velocity :math:`\dot q`
        the robot is at rest after :math:`T = \max_i |\dot q_i| / a_{\max,i}`, that is within
        ``ceil(T / dt)`` cycles, on a straight line in joint space. ``dt``: the time since the
        previous setpoint (default the nominal :attr:`dt`), as in :meth:`filter`.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The joint setpoint, rad.

        Raises
        ------
        RuntimeError
            If :meth:`reset` was never called.
        """
        if self._status == EnvelopeStatus.IDLE:
            raise RuntimeError("SafetyEnvelope.reset(q_measured) must be called before stop()")
        self._use_period(dt)
        self._have_last_target = self._have_target_slope = False
        return self._commit(*self._brake_step(), EnvelopeStatus.BRAKING)

    # -- internals ------------------------------------------------------------------------------

    def _tool_of(self, q: list[float]) -> tuple[float, float, float]:
        x, y, z = self._forward(np.array(q))[:3, 3].tolist()
        return (x, y, z)

    def _brake_time(self, dq: list[float]) -> float:
        return max([abs(v) * i for v, i in zip(dq, self._inv_amax, strict=True)])

    def _brake_step(self) -> tuple[list[float], list[float], list[float]]:
        """State after one period of the constant-deceleration, phase-synchronised brake."""
        q, dq, dt = self._q, self._dq, self._step_dt
        T = self._brake_time(dq)
        if T <= dt:
            # At rest within this period, at the stop point q + dq T/2.
            h = 0.5 * T
            return (
                [a + v * h for a, v in zip(q, dq, strict=True)],
                list(self._zeros),
                list(self._zeros),
            )
        g = 1.0 / T
        f = dt - 0.5 * dt * dt * g
        return (
            [a + v * f for a, v in zip(q, dq, strict=True)],
            [v * (1.0 - dt * g) for v in dq],
            [-v * g for v in dq],
        )

    def _check(self, q: list[float], dq: list[float]) -> tuple | None:
        """Tool positions and how far out they are, if the state is acceptable, else None."""
        h = 0.5 * self._brake_time(dq)
        q_stop = [a + v * h for a, v in zip(q, dq, strict=True)]
        for a, s, lo, hi in zip(q, q_stop, self._stop_lower, self._stop_upper, strict=True):
            if a < lo or a > hi or s < lo or s > hi:
                return None
        tool = self._tool_of(q)
        (x, y, z), (x0, y0, z0) = tool, self._tool
        step = math.sqrt((x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2)
        if step > self._tool_step:
            return None
        ws = self._workspace
        outside = ws.distance_outside(tool)
        if outside > self._outside:
            return None
        if h > 0.0:
            stop_tool = self._tool_of(q_stop)
            stop_outside = ws.distance_outside(stop_tool)
        else:
            stop_tool, stop_outside = tool, outside
        if stop_outside > self._stop_outside:
            return None
        if self._stop_outside == 0.0 and not ws.segment_clear(tool, stop_tool):
            return None
        # The step's average speed is not enough: a brake from this state starts at the
        # step's end velocity. Its first step must be under the limit too (later ones slow
        # down along the same line).
        dt = self._step_dt
        if 2.0 * h > dt:
            f = dt - 0.5 * dt * dt / (2.0 * h)
            (x, y, z) = self._tool_of([a + v * f for a, v in zip(q, dq, strict=True)])
            (x0, y0, z0) = tool
            if (x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2 > self._tool_step * self._tool_step:
                return None
        elif stop_tool is not tool:
            (x, y, z), (x0, y0, z0) = stop_tool, tool
            if (x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2 > self._tool_step * self._tool_step:
                return None
        return tool, stop_tool, outside, stop_outside, q_stop, step

    def _commit(
        self,
        q: list[float],
        dq: list[float],
        ddq: list[float],
        status: str,
        checked: tuple | None = None,
    ) -> np.ndarray:
        self._ruckig_has_state = False
        if checked is None:  # the brake: same stop point as before, new tool position
            tool = self._tool_of(q)
            self._outside = self._workspace.distance_outside(tool)
            (x, y, z), (x0, y0, z0) = tool, self._tool
            self._last_step = math.sqrt((x - x0) ** 2 + (y - y0) ** 2 + (z - z0) ** 2)
        else:
            tool, self._stop_tool, self._outside, self._stop_outside, q_stop, step = checked
            self._last_step = step
            if self._widened:
                # The range only shrinks back toward [lower, upper] (after a reset outside it).
                self._stop_lower = [
                    min(lo, max(w, s))
                    for lo, w, s in zip(self._lower, self._stop_lower, q_stop, strict=True)
                ]
                self._stop_upper = [
                    max(hi, min(w, s))
                    for hi, w, s in zip(self._upper, self._stop_upper, q_stop, strict=True)
                ]
                self._widened = self._stop_lower != self._lower or self._stop_upper != self._upper
        self._tool = tool
        self._q, self._dq, self._ddq = q, dq, ddq
        if status == EnvelopeStatus.BRAKING and not any(dq):
            status = EnvelopeStatus.HOLDING
        self._status = status
        return np.array(q)
