"""The KUKA LWR 4+ of dmp_handover: its URDF loaded in Pinocchio, limits, tool, postures, IK.

``lwr_base`` is the receiver's shoulder (docs/ros_graph.md: z up, x horizontal toward the
partner) and the arm hangs from it (see the URDF's header for the mount and the sources of every
number). The tool is "the hand that holds the object": a frame fixed to the flange, by default
0.1 m along the flange z axis with the flange's orientation, so its z axis is the approach
direction: the palm normal, pointing out of the palm toward the partner in a handover.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin

from dmp_handover.kinematics.ik import IkResult, TaskPriorityIk

URDF_PATH = Path(__file__).resolve().parent / "urdf" / "lwr4plus.urdf"

JOINT_NAMES: tuple[str, ...] = (
    "lwr_a1_joint",
    "lwr_a2_joint",
    "lwr_e1_joint",
    "lwr_a3_joint",
    "lwr_a4_joint",
    "lwr_a5_joint",
    "lwr_a6_joint",
)

BASE_FRAME = "lwr_base"
FLANGE_FRAME = "lwr_flange"
TOOL_FRAME = "lwr_tool"

DEFAULT_TOOL_OFFSET_M = 0.1
"""Default tool: 0.1 m along the flange z axis (a short hand; the palm centre)."""

TIME_TO_FULL_SPEED_S = 0.1
"""Acceleration limit = velocity limit / this time. KUKA does not publish joint acceleration
limits for the LWR 4+ (it is torque limited). 0.1 s to full speed (19 rad/s^2 on A1/A2, 36 on
A4) is an assumption of the same order as the rated accelerations of a comparable 7-DoF
lightweight arm (Franka Panda: 15-20 rad/s^2). It matters: with 0.25 s the arm cannot follow the
paper's DMP on the bundled handovers (the demo's final error grows from 1.7 cm to 11 cm), so a
real LWR's limits should be measured and set here before trusting such a comparison."""

READY_POSTURE = np.array([0.0, -0.6, 0.0, -1.7, 0.0, math.pi / 2 - 1.1, 0.0])
"""The default start and rest posture, rad: upper arm hanging 34 deg behind the vertical, elbow
bent 97 deg, forearm forward and slightly up, wrist bent 27 deg so that the palm faces the
partner (tool z axis = +x exactly: A2 - A3 + A5 = pi/2); the tool is 0.30 m in front of the
shoulder and 0.51 m below it, near the hip, elbow down."""

POSTURE_WEIGHTS = np.array([0.1, 0.1, 1.0, 0.1, 0.1, 0.1, 0.3])
"""Null-space posture weights. E1 is weighted most: E1 = 0 keeps the elbow in the vertical plane
through the shoulder and the wrist, that is at the bottom of its swivel circle (elbow down, as a
human arm); A4 (forearm roll) is kept near 0 too. A1, A2, A3, A5 are nearly free, so that the
posture term does not fight the position of the hand."""


def _as_vector(value: object, size: int, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: must be finite, got {array}")
    return array


def _tool_placement(tool_offset: object) -> np.ndarray:
    if tool_offset is None:
        matrix = np.eye(4)
        matrix[2, 3] = DEFAULT_TOOL_OFFSET_M
        return matrix
    array = np.asarray(tool_offset, dtype=float)
    if array.shape == (3,):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"tool_offset: must be finite, got {array}")
        matrix = np.eye(4)
        matrix[:3, 3] = array
        return matrix
    if array.shape != (4, 4):
        raise ValueError(
            f"tool_offset: expected a translation (3,) or a 4x4 transform, got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError("tool_offset: must be finite")
    rotation = array[:3, :3]
    if (
        not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
        or np.linalg.det(rotation) < 0
        or not np.allclose(array[3], [0.0, 0.0, 0.0, 1.0])
    ):
        raise ValueError("tool_offset: the 4x4 transform must be homogeneous with a rotation block")
    return array.copy()


_TOOL_ORIGIN = re.compile(
    r'(<joint name="lwr_tool_joint" type="fixed">.*?<origin )xyz="[^"]*" rpy="[^"]*"', re.DOTALL
)


def robot_description(tool_offset: object = None) -> str:
    """The robot model as ``robot_description`` carries it: the URDF text, ``lwr_tool`` placed
    at ``tool_offset`` (as :class:`LwrKinematics` places it; default 0.1 m along the flange z).

    Parameters
    ----------
    tool_offset : array_like, optional
        A translation (3,) in m or a 4x4 homogeneous transform of the tool in the flange frame.

    Raises
    ------
    ValueError
        A malformed ``tool_offset``.
    """
    placement = _tool_placement(tool_offset)
    xyz = " ".join(f"{v:.9g}" for v in placement[:3, 3])
    rpy = " ".join(f"{v:.9g}" for v in pin.rpy.matrixToRpy(placement[:3, :3]))
    text, count = _TOOL_ORIGIN.subn(rf'\1xyz="{xyz}" rpy="{rpy}"', URDF_PATH.read_text(), 1)
    if count != 1:
        raise RuntimeError(f"{URDF_PATH}: no fixed lwr_tool_joint with an origin")
    return text


class LwrKinematics:
    """Forward and inverse kinematics of the LWR 4+ tool in ``lwr_base``.

    .. math::

        T_{base}^{tool}(q) = T_{base}^{flange}(q) \\, T_{flange}^{tool}

    with :math:`T_{base}^{flange}` from the URDF (Pinocchio) and :math:`T_{flange}^{tool}` the tool
    offset. The inverse kinematics is the task-priority damped least squares of
    :class:`~dmp_handover.kinematics.ik.TaskPriorityIk` (position first, orientation second,
    posture in the null space).

    Parameters
    ----------
    tool_offset : array_like, optional
        The tool frame in the flange frame: a translation (3,) in m, or a 4x4 homogeneous
        transform. Default: 0.1 m along the flange z axis, same orientation as the flange.
    rest_posture : array_like, optional
        Posture (7,) rad of the null-space task; default :data:`READY_POSTURE`.
    tolerance_m : float
        Position error under which an IK result counts as reached (default 1 mm).

    Raises
    ------
    ValueError
        A malformed ``tool_offset``, a ``rest_posture`` that is not 7 finite values within the
        limits, or a ``tolerance_m`` that is not positive.

    Notes
    -----
    Not thread-safe: each instance owns its Pinocchio data and solver buffers; use one per thread.
    """

    def __init__(
        self,
        tool_offset: object = None,
        rest_posture: object = None,
        tolerance_m: float = 1e-3,
    ) -> None:
        if not (np.isfinite(tolerance_m) and tolerance_m > 0):
            raise ValueError(f"tolerance_m: must be > 0, got {tolerance_m}")
        self.urdf_path = URDF_PATH
        model = pin.buildModelFromUrdf(str(URDF_PATH))
        names = tuple(model.names[1:])
        if names != JOINT_NAMES or model.nq != 7:  # the URDF is part of the package
            raise RuntimeError(f"{URDF_PATH}: unexpected joints {names}")
        flange_id = model.getFrameId(FLANGE_FRAME)
        flange = model.frames[flange_id]
        self.tool_offset = _tool_placement(tool_offset)
        placement = flange.placement * pin.SE3(self.tool_offset)
        if model.existFrame(TOOL_FRAME):  # the URDF's fixed lwr_tool, moved to tool_offset
            self._tool_id = model.getFrameId(TOOL_FRAME)
            for frame_id in (self._tool_id, model.frames[self._tool_id].parentFrame):
                if model.frames[frame_id].parentJoint != flange.parentJoint:
                    raise RuntimeError(f"{URDF_PATH}: {TOOL_FRAME} is not fixed to {FLANGE_FRAME}")
                model.frames[frame_id].placement = placement
        else:
            self._tool_id = model.addFrame(
                pin.Frame(TOOL_FRAME, flange.parentJoint, flange_id, placement,
                          pin.FrameType.OP_FRAME)
            )  # fmt: skip
        self.model = model
        self._data = model.createData()

        self.joint_names = JOINT_NAMES
        self.lower = self._frozen(model.lowerPositionLimit)
        self.upper = self._frozen(model.upperPositionLimit)
        self.velocity_limit = self._frozen(model.velocityLimit)
        self.effort_limit = self._frozen(model.effortLimit)
        self.acceleration_limit = self._frozen(model.velocityLimit / TIME_TO_FULL_SPEED_S)

        rest = READY_POSTURE if rest_posture is None else rest_posture
        rest = _as_vector(rest, 7, "rest_posture")
        if not self.within_limits(rest):
            raise ValueError(f"rest_posture: outside the joint limits: {rest}")
        self.rest_posture = self._frozen(rest)
        self._ik = TaskPriorityIk(
            model,
            self._tool_id,
            self.lower,
            self.upper,
            self.rest_posture,
            POSTURE_WEIGHTS,
            tolerance_m=tolerance_m,
            velocity_limit=self.velocity_limit,
        )
        self.tolerance_m = float(tolerance_m)

    @staticmethod
    def _frozen(values: np.ndarray) -> np.ndarray:
        array = np.array(values, dtype=float)
        array.setflags(write=False)
        return array

    # -- model --------------------------------------------------------------------------------

    @property
    def tool_frame_id(self) -> int:
        """Pinocchio frame index of the tool (for callers that use ``self.model`` directly)."""
        return self._tool_id

    def ready_posture(self) -> np.ndarray:
        """A relaxed start posture for a handover, rad (7,): a copy of :data:`READY_POSTURE`.

        The tool is in front of and below the shoulder (0.30 m forward, 0.51 m down), near the
        hip, palm toward the partner, elbow down.
        """
        return READY_POSTURE.copy()

    def within_limits(self, q: np.ndarray) -> bool:
        """True if every joint of ``q`` (7,) is within its position limits."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower) and np.all(q <= self.upper))

    def forward(self, q: object) -> np.ndarray:
        """The tool pose in ``lwr_base`` at joint positions ``q`` (7,) rad: a 4x4 transform.

        Raises
        ------
        ValueError
            ``q`` is not 7 finite values.
        """
        q = _as_vector(q, 7, "q")
        pin.forwardKinematics(self.model, self._data, q)
        return pin.updateFramePlacement(self.model, self._data, self._tool_id).homogeneous

    def frame_position(self, q: object, frame: str) -> np.ndarray:
        """Position (3,) in ``lwr_base`` of a URDF frame (e.g. ``"lwr_a3_joint"``, the elbow)."""
        q = _as_vector(q, 7, "q")
        if not self.model.existFrame(frame):
            raise ValueError(f"frame: unknown frame {frame!r}")
        frame_id = self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self._data, q)
        return pin.updateFramePlacement(self.model, self._data, frame_id).translation.copy()

    def jacobian(self, q: object) -> np.ndarray:
        """The tool Jacobian (6, 7) at ``q``: linear rows then angular, in ``lwr_base`` axes."""
        q = _as_vector(q, 7, "q")
        return pin.computeFrameJacobian(
            self.model, self._data, q, self._tool_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )

    # -- orientation --------------------------------------------------------------------------

    @staticmethod
    def handover_rotation(direction: object, horizontal: bool = True) -> np.ndarray:
        """The tool orientation (3, 3) in ``lwr_base`` that turns the palm toward ``direction``.

        .. math::

            z = \\frac{d}{\\lVert d \\rVert}, \\quad
            x = \\frac{-e_z + (e_z \\cdot z) z}{\\lVert -e_z + (e_z \\cdot z) z \\rVert}, \\quad
            y = z \\times x, \\quad R = [x \\; y \\; z]

        The tool z axis (the palm normal) points along ``direction``; the tool x axis points as
        far down as it can (for the default tool this is where the flange x axis points when the
        forearm is forward and A6 = 0, so A6 stays near the middle of its range).

        Parameters
        ----------
        direction : array_like
            (3,) toward the partner (e.g. the partner's hand minus the tool), in ``lwr_base``.
        horizontal : bool
            Use only the horizontal part of ``direction`` (the palm stays vertical). Default True.

        Raises
        ------
        ValueError
            ``direction`` is not 3 finite values or is (horizontally) zero.
        """
        d = _as_vector(direction, 3, "direction").copy()
        if horizontal:
            d[2] = 0.0
        norm = float(np.linalg.norm(d))
        if norm < 1e-9:
            raise ValueError(f"direction: needs a non-zero (horizontal) part, got {direction}")
        z = d / norm
        down = np.array([0.0, 0.0, -1.0])
        x = down - (down @ z) * z
        if np.linalg.norm(x) < 1e-6:  # palm straight up or down: any x; take -x of lwr_base
            x = np.array([-1.0, 0.0, 0.0]) - z[0] * z
        x /= np.linalg.norm(x)
        return np.column_stack((x, np.cross(z, x), z))

    def orientation_error(self, q: object, rotation: object) -> float:
        """Angle (rad) between the tool orientation at ``q`` and ``rotation`` (3, 3)."""
        R = self.forward(q)[:3, :3]
        return float(np.linalg.norm(pin.log3(np.asarray(rotation, dtype=float) @ R.T)))

    # -- inverse kinematics -------------------------------------------------------------------

    def solve(
        self,
        position: object,
        q_seed: object,
        rotation: object = None,
        max_joint_step: object = None,
        iterations: int = 1,
        palm_normal: object = None,
    ) -> IkResult:
        """A few IK iterations warm-started from ``q_seed``: the control-loop call.

        Never raises on the values of a well-shaped request: an unreachable ``position`` gives the
        nearest reachable point with ``reached=False``; a non-finite request holds the seed
        (clamped to the limits) with ``reached=False`` and an infinite error.

        Parameters
        ----------
        position : array_like
            Tool position (3,) in ``lwr_base``, m.
        q_seed : array_like
            Start (7,) rad, usually the last solution or the measured joints.
        rotation : array_like, optional
            Tool orientation (3, 3) as the secondary task (e.g. :meth:`handover_rotation`).
        max_joint_step : float or array_like, optional
            Bound (scalar or (7,)) on ``|q - q_seed|`` per joint, rad; in a loop of period dt,
            ``velocity_limit * dt``. The orientation and posture steps give way first; the
            position step is scaled as a whole (keeping its direction) only if it alone is too
            large. With a bound, the cycle dt is taken as ``max(max_joint_step /
            velocity_limit)`` and the lower tasks run at rates (posture 5 1/s, orientation
            correction at most 3 rad/s), the same at any loop rate.
        iterations : int
            Iterations in this call (default 1: a loop converges over successive calls).
        palm_normal : array_like, optional
            Instead of ``rotation``: only the direction (3,) the tool z axis (the palm normal)
            should point to, e.g. toward the partner; the roll about it is left to the posture
            task, which keeps the arm more human-like. Neither: the orientation is free.

        Returns
        -------
        IkResult
            ``q`` within the limits, the position error by forward kinematics, ``reached``.

        Raises
        ------
        ValueError
            Wrong shapes (a programming error, not a runtime condition).
        """
        position = np.asarray(position, dtype=float)
        q_seed = np.asarray(q_seed, dtype=float)
        if position.shape != (3,):
            raise ValueError(f"position: expected shape (3,), got {position.shape}")
        if q_seed.shape != (7,):
            raise ValueError(f"q_seed: expected shape (7,), got {q_seed.shape}")
        orientation = self._orientation_target(rotation, palm_normal)
        if max_joint_step is not None:
            max_joint_step = np.asarray(max_joint_step, dtype=float)
            if max_joint_step.shape != (7,):
                max_joint_step = np.broadcast_to(max_joint_step, (7,))
            if not max_joint_step.min() >= 0.0:  # also refuses NaN
                raise ValueError(f"max_joint_step: must be >= 0, got {max_joint_step}")
        if iterations < 1:
            raise ValueError(f"iterations: must be >= 1, got {iterations}")
        return self._ik.solve(position, q_seed, orientation, max_joint_step, iterations)

    @staticmethod
    def _orientation_target(rotation: object, palm_normal: object) -> np.ndarray | None:
        """The orientation task of the solver: a (3, 3) rotation, a unit (3,) axis, or None."""
        if rotation is not None:
            if palm_normal is not None:
                raise ValueError("rotation, palm_normal: give one orientation task, not both")
            rotation = np.asarray(rotation, dtype=float)
            if rotation.shape != (3, 3):
                raise ValueError(f"rotation: expected shape (3, 3), got {rotation.shape}")
            return rotation
        if palm_normal is not None:
            normal = np.asarray(palm_normal, dtype=float)
            if normal.shape != (3,):
                raise ValueError(f"palm_normal: expected shape (3,), got {normal.shape}")
            length = math.sqrt(normal @ normal)
            if length > 0.0:  # a zero or non-finite normal is caught by the solver's check
                normal = normal / length
            elif length == 0.0:
                normal = np.full(3, np.nan)
            return normal
        return None

    def inverse(
        self,
        position: object,
        q_seed: object,
        rotation: object = None,
        max_iterations: int = 300,
        palm_normal: object = None,
    ) -> np.ndarray:
        """Full IK (iterated to convergence) from ``q_seed``: joint positions (7,) rad.

        For off-line use and tests (a few ms). ``rotation``, ``palm_normal``: as in
        :meth:`solve`. See :meth:`inverse_result` for the error and the reached flag; an
        unreachable target gives the nearest reachable point.
        """
        return self.inverse_result(position, q_seed, rotation, max_iterations, palm_normal).q

    def inverse_result(
        self,
        position: object,
        q_seed: object,
        rotation: object = None,
        max_iterations: int = 300,
        palm_normal: object = None,
    ) -> IkResult:
        """Like :meth:`inverse`, with the position error and whether it is within tolerance.

        Iterates from ``q_seed`` (position first, then the orientation task) until the step
        vanishes; if that stalls (a local minimum against the joint limits), starts again from
        the rest posture turned about A1 and keeps the best.

        Raises
        ------
        ValueError
            Wrong shapes or non-finite values (off-line use: bad input is an error here).
        """
        position = _as_vector(position, 3, "position")
        q_seed = _as_vector(q_seed, 7, "q_seed")
        orientation = self._orientation_target(rotation, palm_normal)
        if orientation is not None and not np.all(np.isfinite(orientation)):
            raise ValueError("rotation, palm_normal: must be finite (and the normal non-zero)")
        return self._ik.converge(position, q_seed, orientation, int(max_iterations))
