"""Rigid transforms between the package's frames (``mocap``, ``lwr_base``, ``depth_camera_link``).

A :class:`Transform` ``T_a_b`` is the pose of frame ``b`` in frame ``a``: it maps coordinates
expressed in ``b`` to coordinates expressed in ``a``,

.. math::

    p_a = R \\, p_b + t,

and composes like homogeneous matrices, ``T_a_c = T_a_b @ T_b_c``. Quaternions are ``[x, y, z,
w]`` (the ROS message order); all rotation arithmetic is done by
:class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "Transform",
    "lwr_base_in_mocap",
    "matrix_from_quaternion",
    "normalized_quaternion",
    "quaternion_from_matrix",
]

_ORTHONORMAL_TOLERANCE = 1e-6


def _finite_vector(value: ArrayLike, length: int, name: str) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=float)
    if array.shape != (length,):
        raise ValueError(f"{name}: expected shape ({length},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: must be finite, got {array.tolist()}")
    return array


def normalized_quaternion(quaternion_xyzw: ArrayLike, name: str = "quaternion") -> NDArray:
    """The unit quaternion ``q / |q|`` of a finite, non-zero ``[x, y, z, w]``.

    Parameters
    ----------
    quaternion_xyzw : array_like, shape (4,)
        Quaternion in ROS order; need not be normalised.
    name : str
        The argument name used in error messages.

    Returns
    -------
    numpy.ndarray, shape (4,)
        The unit quaternion.

    Raises
    ------
    ValueError
        If the quaternion has the wrong shape, is not finite, or has a norm below 1e-9.
    """
    q = _finite_vector(quaternion_xyzw, 4, name)
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise ValueError(f"{name}: zero quaternion {q.tolist()} is not a rotation")
    return q / norm


def matrix_from_quaternion(quaternion_xyzw: ArrayLike) -> NDArray[np.float64]:
    """The (3, 3) rotation matrix of a quaternion ``[x, y, z, w]`` (normalised first)."""
    return Rotation.from_quat(normalized_quaternion(quaternion_xyzw)).as_matrix()


def quaternion_from_matrix(rotation: ArrayLike) -> NDArray[np.float64]:
    """The unit quaternion ``[x, y, z, w]`` (w >= 0) of a (3, 3) rotation matrix."""
    q = Rotation.from_matrix(_rotation_matrix(rotation, "rotation")).as_quat()
    return -q if q[3] < 0 else q


def _rotation_matrix(value: ArrayLike, name: str) -> NDArray[np.float64]:
    R = np.asarray(value, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name}: must be finite")
    if np.max(np.abs(R.T @ R - np.eye(3))) > _ORTHONORMAL_TOLERANCE or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: not a proper rotation (R^T R != I or det(R) < 0)")
    return R


class Transform:
    """A rigid transform ``p_a = R p_b + t`` (the pose of frame b in frame a).

    Parameters
    ----------
    rotation : array_like, shape (3, 3)
        Proper rotation matrix (orthonormal within 1e-6, determinant +1).
    translation : array_like, shape (3,)
        Translation in metres.

    Raises
    ------
    ValueError
        If ``rotation`` is not a proper rotation or ``translation`` is not a finite 3-vector.
    """

    __slots__ = ("_rotation", "_translation")

    def __init__(self, rotation: ArrayLike, translation: ArrayLike) -> None:
        R = _rotation_matrix(rotation, "rotation")
        # Re-orthonormalise through scipy so that long compositions do not drift.
        self._rotation = Rotation.from_matrix(R).as_matrix()
        self._translation = _finite_vector(translation, 3, "translation").copy()
        self._rotation.setflags(write=False)
        self._translation.setflags(write=False)

    @classmethod
    def identity(cls) -> Transform:
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_pose(cls, position: ArrayLike, quaternion_xyzw: ArrayLike) -> Transform:
        """The transform of a pose: ``position`` (3,) metres, orientation ``[x, y, z, w]``.

        The quaternion is normalised; a zero or non-finite one raises ``ValueError``.
        """
        return cls(
            Rotation.from_quat(
                normalized_quaternion(quaternion_xyzw, "quaternion_xyzw")
            ).as_matrix(),
            _finite_vector(position, 3, "position"),
        )

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Transform:
        """The transform of a (4, 4) homogeneous matrix ``[[R, t], [0, 0, 0, 1]]``."""
        M = np.asarray(matrix, dtype=float)
        if M.shape != (4, 4):
            raise ValueError(f"matrix: expected shape (4, 4), got {M.shape}")
        if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"matrix: last row must be [0, 0, 0, 1], got {M[3].tolist()}")
        return cls(M[:3, :3], M[:3, 3])

    @property
    def rotation(self) -> NDArray[np.float64]:
        """The (3, 3) rotation matrix (read-only)."""
        return self._rotation

    @property
    def translation(self) -> NDArray[np.float64]:
        """The (3,) translation in metres (read-only)."""
        return self._translation

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """The rotation as a unit quaternion ``[x, y, z, w]`` with w >= 0."""
        return quaternion_from_matrix(self._rotation)

    def as_matrix(self) -> NDArray[np.float64]:
        """The (4, 4) homogeneous matrix."""
        M = np.eye(4)
        M[:3, :3] = self._rotation
        M[:3, 3] = self._translation
        return M

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map points from frame b to frame a: ``R p + t``.

        Parameters
        ----------
        points : array_like, shape (3,) or (N, 3)

        Returns
        -------
        numpy.ndarray
            Same shape as ``points``.
        """
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (3,) or p.ndim > 2:
            raise ValueError(f"points: expected shape (3,) or (N, 3), got {p.shape}")
        return p @ self._rotation.T + self._translation

    def apply_rotation(self, quaternion_xyzw: ArrayLike) -> NDArray[np.float64]:
        """Express an orientation given in frame b in frame a: ``q_a = q_R * q_b``."""
        q_b = Rotation.from_quat(normalized_quaternion(quaternion_xyzw, "quaternion_xyzw"))
        q = (Rotation.from_matrix(self._rotation) * q_b).as_quat()
        return -q if q[3] < 0 else q

    def inverse(self) -> Transform:
        """The inverse transform ``p_b = R^T (p_a - t)``."""
        return Transform(self._rotation.T, -self._rotation.T @ self._translation)

    def __matmul__(self, other: Transform) -> Transform:
        """Composition: ``(T_a_b @ T_b_c).apply(p) == T_a_b.apply(T_b_c.apply(p))``."""
        if not isinstance(other, Transform):
            return NotImplemented
        return Transform(
            self._rotation @ other._rotation,
            self._rotation @ other._translation + self._translation,
        )

    def __repr__(self) -> str:
        return (
            f"Transform(translation={np.round(self._translation, 6).tolist()}, "
            f"quaternion_xyzw={np.round(self.quaternion, 6).tolist()})"
        )


def lwr_base_in_mocap(
    receiver_shoulder: Sequence[float] | ArrayLike, giver_shoulder: Sequence[float] | ArrayLike
) -> Transform:
    """The pose of ``lwr_base`` in ``mocap`` when the robot stands in for the receiver.

    docs/ros_graph.md: the origin is the receiver's shoulder, z is up (the mocap z), x
    points horizontally from the receiver's shoulder toward the giver's shoulder, y = z × x:

    .. math::

        x = \\frac{P (s_g - s_r)}{\\lVert P (s_g - s_r) \\rVert}, \\quad
        z = e_z, \\quad y = z \\times x, \\quad
        T = \\left[\\,[x\\; y\\; z],\\; s_r\\,\\right]

    with :math:`P = \\mathrm{diag}(1, 1, 0)` the projection on the horizontal plane.

    Parameters
    ----------
    receiver_shoulder, giver_shoulder : array_like, shape (3,)
        The two shoulders in ``mocap``, metres.

    Returns
    -------
    Transform
        ``T_mocap_lwrbase``: ``.apply`` maps ``lwr_base`` coordinates to ``mocap``; its
        ``.inverse()`` maps mocap data into the robot's frame.

    Raises
    ------
    ValueError
        If a shoulder is not a finite 3-vector or the shoulders are less than 1 mm apart
        horizontally (x would be undefined).
    """
    receiver = _finite_vector(receiver_shoulder, 3, "receiver_shoulder")
    giver = _finite_vector(giver_shoulder, 3, "giver_shoulder")
    horizontal = (giver - receiver) * np.array([1.0, 1.0, 0.0])
    distance = float(np.linalg.norm(horizontal))
    if distance < 1e-3:
        raise ValueError(
            "giver_shoulder: must be at least 1 mm from receiver_shoulder horizontally "
            f"(got {distance:.2e} m), the x axis of lwr_base is undefined"
        )
    x = horizontal / distance
    z = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    return Transform(np.column_stack([x, y, z]), receiver)
