"""Rigid transforms: the frame conventions every node and the evaluation rely on."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dmp_handover.transforms import (
    Transform,
    lwr_base_in_mocap,
    matrix_from_quaternion,
    normalized_quaternion,
    quaternion_from_matrix,
)

# Compositions of a few transforms of metre-scale translations: double rounding ~1e-15 per
# operation, so 1e-9 leaves orders of magnitude of margin while catching any convention error
# (which is O(1)).
TOL = 1e-9

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
quaternions = st.tuples(finite, finite, finite, finite).filter(
    lambda q: math.sqrt(sum(v * v for v in q)) > 1e-3
)
points = st.tuples(finite, finite, finite)


def transforms():
    return st.builds(Transform.from_pose, points, quaternions)


def test_quarter_turn_about_z_maps_x_to_y_then_translates():
    s = math.sqrt(0.5)
    T = Transform.from_pose([1.0, 2.0, 3.0], [0.0, 0.0, s, s])
    np.testing.assert_allclose(T.apply([1.0, 0.0, 0.0]), [1.0, 3.0, 3.0], atol=TOL)
    np.testing.assert_allclose(T.apply([0.0, 1.0, 0.0]), [0.0, 2.0, 3.0], atol=TOL)


def test_apply_accepts_one_point_or_many():
    T = Transform.from_pose([0.1, -0.2, 0.3], [0.1, 0.2, 0.3, 0.9])
    many = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 0.0]])
    out = T.apply(many)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[1], T.apply(many[1]), atol=TOL)
    with pytest.raises(ValueError, match="points"):
        T.apply([1.0, 2.0])


@settings(max_examples=50, deadline=None)
@given(transforms(), points)
def test_inverse_undoes_the_transform(T, p):
    np.testing.assert_allclose(T.inverse().apply(T.apply(p)), p, atol=TOL * 100)
    np.testing.assert_allclose((T @ T.inverse()).as_matrix(), np.eye(4), atol=TOL)


@settings(max_examples=50, deadline=None)
@given(transforms(), transforms(), points)
def test_composition_applies_right_then_left_like_matrices(A, B, p):
    np.testing.assert_allclose((A @ B).apply(p), A.apply(B.apply(p)), atol=TOL * 100)
    np.testing.assert_allclose((A @ B).as_matrix(), A.as_matrix() @ B.as_matrix(), atol=TOL * 100)


@settings(max_examples=50, deadline=None)
@given(quaternions)
def test_quaternion_round_trip_is_normalised_with_nonnegative_w(q):
    unit = normalized_quaternion(q)
    assert np.linalg.norm(unit) == pytest.approx(1.0)
    back = quaternion_from_matrix(matrix_from_quaternion(q))
    assert back[3] >= 0.0
    # q and -q are the same rotation
    assert min(np.abs(back - unit).max(), np.abs(back + unit).max()) < 1e-9


def test_matrix_round_trip_and_quaternion_property():
    T = Transform.from_pose([0.5, 0.0, -1.0], [0.0, 1.0, 0.0, 1.0])  # 90° about y
    same = Transform.from_matrix(T.as_matrix())
    np.testing.assert_allclose(same.as_matrix(), T.as_matrix(), atol=TOL)
    np.testing.assert_allclose(T.quaternion, [0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)], atol=TOL)
    np.testing.assert_allclose(T.apply([0.0, 0.0, 1.0]), [1.5, 0.0, -1.0], atol=TOL)


def test_apply_rotation_expresses_an_orientation_in_the_parent_frame():
    s = math.sqrt(0.5)
    T = Transform.from_pose([0.0, 0.0, 0.0], [0.0, 0.0, s, s])  # 90° about z
    q = T.apply_rotation([0.0, 0.0, s, s])  # another 90° about z -> 180°
    np.testing.assert_allclose(np.abs(q), [0.0, 0.0, 1.0, 0.0], atol=TOL)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: Transform.from_pose([0, 0, 0], [0, 0, 0, 0]), "quaternion"),
        (lambda: Transform.from_pose([0, 0, math.nan], [0, 0, 0, 1]), "position"),
        (lambda: Transform.from_pose([0, 0], [0, 0, 0, 1]), "position"),
        (lambda: Transform(np.diag([1.0, 1.0, -1.0]), np.zeros(3)), "rotation"),
        (lambda: Transform(np.ones((3, 3)), np.zeros(3)), "rotation"),
        (lambda: Transform.from_matrix(np.ones((4, 4))), "matrix"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_lwr_base_sits_at_the_receiver_shoulder_facing_the_giver():
    receiver = np.array([1.0, 2.0, 1.4])
    giver = np.array([2.0, 3.0, 1.6])  # 45° in the horizontal plane, 0.2 m higher
    T_mocap_base = lwr_base_in_mocap(receiver, giver)
    to_base = T_mocap_base.inverse()
    np.testing.assert_allclose(to_base.apply(receiver), [0.0, 0.0, 0.0], atol=TOL)
    # The giver's shoulder lies on the +x axis (horizontally), at its height difference.
    np.testing.assert_allclose(to_base.apply(giver), [math.sqrt(2.0), 0.0, 0.2], atol=TOL)
    # z is the mocap z (up), y = z × x points to the robot's left.
    np.testing.assert_allclose(T_mocap_base.rotation[:, 2], [0.0, 0.0, 1.0], atol=TOL)
    np.testing.assert_allclose(
        T_mocap_base.rotation[:, 1], [-math.sqrt(0.5), math.sqrt(0.5), 0.0], atol=TOL
    )


def test_lwr_base_needs_horizontally_separated_shoulders():
    with pytest.raises(ValueError, match="giver_shoulder"):
        lwr_base_in_mocap([0.0, 0.0, 1.4], [0.0, 0.0, 1.8])
    with pytest.raises(ValueError, match="receiver_shoulder"):
        lwr_base_in_mocap([0.0, math.inf, 1.4], [1.0, 0.0, 1.4])
