"""The fast theta*u, Rodrigues and transform-check forms of crs_common.se3 against scipy and OpenCV.

theta*u against scipy's ``Rotation.as_rotvec`` and OpenCV's ``Rodrigues`` over many random rotations and
where the formulas switch branches (near 0, near and at pi); Rodrigues' formula against both; the
transform check against the definition it implements, written with NumPy.
"""

import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.se3 import (
    ORTHONORMAL_TOL,
    TransformError,
    check_transform,
    rotation_from_thetau_values,
    rotvec_to_matrix,
    thetau,
    thetau_many,
    thetau_values,
)

RNG = np.random.default_rng(20261216)
N = 500


def random_rotations(n: int) -> np.ndarray:
    return Rotation.random(n, random_state=RNG).as_matrix()


def special_rotations() -> list[np.ndarray]:
    """Rotations where the formulas switch branches: identity, tiny angles, angles near and at pi."""
    out = [np.eye(3)]
    for axis in [*np.eye(3), *(-np.eye(3)), *RNG.normal(size=(20, 3))]:
        u = axis / np.linalg.norm(axis)
        for theta in (1e-12, 1e-8, 1e-5, 9.99e-4, 1e-3, 1.001e-3, 0.5, 3.0, np.pi - 1e-6, np.pi - 1e-9, np.pi):
            out.append(Rotation.from_rotvec(theta * u).as_matrix())
    return out


def same_rotation_vector(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """Equal, or (at theta = pi) the two equivalent vectors u pi and -u pi."""
    if np.allclose(a, b, atol=atol):
        return True
    return bool(abs(np.linalg.norm(a) - np.pi) < 1e-5 and np.allclose(a, -b, atol=atol))


def test_thetau_equals_scipy_and_opencv_over_random_rotations():
    for R in [*random_rotations(N), *special_rotations()]:
        ours = np.array(thetau_values(*R.ravel().tolist()))
        np.testing.assert_allclose(ours, Rotation.from_matrix(R).as_rotvec(), atol=2e-15 + 1e-12 * np.pi)
        np.testing.assert_array_equal(thetau(R), ours)
        assert np.linalg.norm(ours) <= np.pi * (1 + 1e-15)
        if np.linalg.norm(ours) > 1e-4:  # OpenCV's acos-based form rounds smaller angles to zero
            rvec = cv2.Rodrigues(R)[0].ravel()
            assert same_rotation_vector(ours, rvec, atol=1e-5), (ours, rvec)  # OpenCV: ~1e-6 near pi


def test_thetau_many_equals_thetau_values_and_scipy_row_by_row():
    """The vectorised form over a stack holding every branch (the four quaternion cases, tiny angles, pi)."""
    R = np.array([*random_rotations(N), *special_rotations()])
    R = np.concatenate([R, np.round(R, 0)[[np.allclose(r @ r.T, np.eye(3)) for r in np.round(R, 0)]]])  # exact axes
    ours = thetau_many(R)
    assert ours.shape == (len(R), 3)
    for r, tu in zip(R, ours, strict=True):
        ref = np.array(thetau_values(*r.ravel().tolist()))
        assert same_rotation_vector(tu, ref, atol=4e-15), (tu, ref)
        assert same_rotation_vector(tu, Rotation.from_matrix(r).as_rotvec(), atol=2e-15 + 1e-12 * np.pi)
    assert thetau_many(np.zeros((0, 3, 3))).shape == (0, 3)
    with pytest.raises(TransformError, match="expected shape"):
        thetau_many(np.zeros((4, 3)))


def test_thetau_at_exactly_pi_keeps_scipys_choice():
    for axis in [*np.eye(3), np.array([1.0, 1.0, 0.0]), np.array([0.0, -1.0, 1.0]), np.array([1.0, -2.0, 2.0])]:
        u = axis / np.linalg.norm(axis)
        R = 2 * np.outer(u, u) - np.eye(3)  # exactly theta = pi
        np.testing.assert_allclose(thetau(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-15)
        assert np.linalg.norm(thetau(R)) == pytest.approx(np.pi)


def test_thetau_of_a_slightly_non_orthonormal_matrix_is_scipys():
    R = random_rotations(1)[0] + 1e-9 * RNG.normal(size=(3, 3))
    np.testing.assert_allclose(thetau(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-15)


def test_rodrigues_equals_opencv_and_scipy():
    vectors = [
        *(Rotation.random(N, random_state=RNG).as_rotvec()),
        *(t * v / np.linalg.norm(v) for v in RNG.normal(size=(50, 3)) for t in (0.0, 1e-9, 1e-4, 2e-4, np.pi)),
    ]
    for v in vectors:
        R = np.array(rotation_from_thetau_values(*v.tolist()))
        np.testing.assert_array_equal(rotvec_to_matrix(v), R)
        np.testing.assert_allclose(R, cv2.Rodrigues(v.reshape(3, 1))[0], atol=1e-14)
        np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
        np.testing.assert_allclose(thetau_values(*R.ravel().tolist()), v if np.linalg.norm(v) < np.pi else
                                   Rotation.from_matrix(R).as_rotvec(), atol=1e-12)


def reference_check(T: np.ndarray) -> bool:
    """The definition check_transform implements, written with NumPy."""
    R = T[:3, :3]
    return bool(
        np.allclose(T[3], [0, 0, 0, 1])
        and np.abs(R.T @ R - np.eye(3)).max() <= ORTHONORMAL_TOL
        and np.linalg.det(R) >= 0
    )


def test_check_transform_accepts_and_rejects_as_its_definition():
    cases = []
    for R in random_rotations(100):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = RNG.normal(size=3)
        cases.append(T)
        for scale in (1e-8, 1e-7, 1e-6, 1e-5, 1e-3):
            bad = T.copy()
            bad[:3, :3] += scale * RNG.normal(size=(3, 3))
            cases.append(bad)
        flipped = T.copy()
        flipped[:3, 0] *= -1
        cases.append(flipped)
        last = T.copy()
        last[3, RNG.integers(4)] += RNG.choice([1e-9, 1e-3])
        cases.append(last)
    accepted = 0
    for T in cases:
        if reference_check(T):
            np.testing.assert_array_equal(check_transform(T), T)
            accepted += 1
        else:
            with pytest.raises(TransformError, match="expected"):
                check_transform(T)
    assert 0 < accepted < len(cases)
    assert math.isfinite(accepted)


def test_quaternions_equal_scipys_both_ways():
    from crs_common.se3 import T_from_position_quaternion, quaternion_xyzw

    for R in [*random_rotations(N), *special_rotations()]:
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = RNG.normal(size=3)
        q = quaternion_xyzw(T)
        np.testing.assert_allclose(q, Rotation.from_matrix(R).as_quat(), atol=1e-15)
        scaled = q * RNG.uniform(0.5, 2.0)  # need not be unit
        T_back = T_from_position_quaternion(T[:3, 3], scaled)
        np.testing.assert_allclose(T_back[:3, :3], Rotation.from_quat(scaled).as_matrix(), atol=2e-15)
        np.testing.assert_allclose(T_back, T, atol=2e-15)
    with pytest.raises(TransformError, match="non-zero quaternion"):
        T_from_position_quaternion([0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(TransformError, match="translation"):
        T_from_position_quaternion([0, 0], [0, 0, 0, 1])


def test_inverse_from_position_quaternion_is_the_inverse_of_the_pose():
    # the closed form [R^T, -R^T t] against numpy's general inverse and the rigid inverse of the same pose, over
    # random (non-unit) quaternions and positions; the same checks as T_from_position_quaternion
    from crs_common.se3 import T_from_position_quaternion, T_inverse_from_position_quaternion, inverse

    for _ in range(N):
        position, quaternion = RNG.normal(size=3) * RNG.uniform(0.01, 10.0), RNG.normal(size=4)
        T_a_b = T_from_position_quaternion(position.tolist(), quaternion.tolist())
        T_b_a = T_inverse_from_position_quaternion(position.tolist(), quaternion.tolist())
        np.testing.assert_allclose(T_b_a, np.linalg.inv(T_a_b), rtol=0, atol=1e-14 * (1 + np.abs(position).max()))
        np.testing.assert_allclose(T_b_a, inverse(T_a_b), rtol=0, atol=4e-15 * (1 + np.abs(position).max()))
        np.testing.assert_allclose(T_b_a @ T_a_b, np.eye(4), rtol=0, atol=1e-14 * (1 + np.abs(position).max()))
        assert np.array_equal(T_b_a[:3, :3], T_a_b[:3, :3].T)  # the very floats of the rotation, transposed
        np.testing.assert_array_equal(T_inverse_from_position_quaternion(position, quaternion), T_b_a)  # arrays too
    with pytest.raises(TransformError, match="non-zero quaternion"):
        T_inverse_from_position_quaternion([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TransformError, match="translation"):
        T_inverse_from_position_quaternion([0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(TransformError, match="finite"):
        T_inverse_from_position_quaternion([0.0, math.nan, 0.0], [0.0, 0.0, 0.0, 1.0])


def test_position_quaternion_is_the_translation_and_quaternion_xyzw():
    # the pose message's fields of a transform: its translation and, to the bit, the quaternion of quaternion_xyzw
    # (scipy's, to rounding), also for a block not orthonormal to 1e-12 (scipy's projection); the same checks
    from crs_common.se3 import position_quaternion_xyzw, quaternion_xyzw

    for R in [*random_rotations(N), *special_rotations(), Rotation.random(random_state=RNG).as_matrix() * (1 + 1e-10)]:
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = RNG.normal(size=3)
        position, quaternion = position_quaternion_xyzw(T)
        assert position == T[:3, 3].tolist() and all(type(v) is float for v in (*position, *quaternion))
        assert quaternion == quaternion_xyzw(T).tolist()
        np.testing.assert_allclose(quaternion, Rotation.from_matrix(R).as_quat(), atol=1e-15)
    T[3, 3] = 2.0
    with pytest.raises(TransformError, match="last row"):
        position_quaternion_xyzw(T)


def test_check_transform_fast_path_decides_as_the_full_checks():
    """A float64 (4, 4) array takes the float-only path; a list of the same numbers the full checks: same verdicts,
    also for NaN and infinity anywhere (each falls back to the full checks and their message)."""
    cases = []
    for R in random_rotations(50):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = RNG.normal(size=3)
        for scale in (0.0, 1e-7, 1e-5):
            near = T.copy()
            near[:3, :3] += scale * RNG.normal(size=(3, 3))
            cases.append(near)
        for value in (math.nan, math.inf, -math.inf):
            bad = T.copy()
            bad.flat[RNG.integers(16)] = value
            cases.append(bad)
        last = T.copy()
        last[3, 3] = 1.0 + 1e-9  # inside allclose's tolerance: accepted by the full checks only
        cases.append(last)
    for T in cases:
        try:
            expected = check_transform(T.tolist())
        except TransformError as exc:
            with pytest.raises(TransformError) as info:
                check_transform(T)
            assert str(info.value) == str(exc)
        else:
            np.testing.assert_array_equal(check_transform(T), expected)


def test_check_transform_rows_is_check_transform_with_the_rows():
    # the control step's form: the same verdicts and messages (arrays on the fast path, lists on the full checks)
    # and, when accepted, the transform with its rows as floats
    from crs_common.se3 import check_transform_rows

    cases = []
    for R in random_rotations(50):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = RNG.normal(size=3)
        bad = T.copy()
        bad[:3, :3] += 1e-5 * RNG.normal(size=(3, 3))
        nan = T.copy()
        nan.flat[RNG.integers(16)] = math.nan
        last = T.copy()
        last[3, 3] = 1.0 + 1e-9
        cases += [T, bad, nan, last]
    accepted = 0
    for T in cases:
        for given in (T, T.tolist()):
            try:
                expected = check_transform(given, "T")
            except TransformError as exc:
                with pytest.raises(TransformError) as info:
                    check_transform_rows(given, "T")
                assert str(info.value) == str(exc)
            else:
                got, rows = check_transform_rows(given, "T")
                np.testing.assert_array_equal(got, expected)
                assert rows == expected.tolist()
                accepted += 1
    assert 0 < accepted < 2 * len(cases)


def test_inverse_rows_and_compose_rows_are_the_inverse_and_the_product():
    # the rows of the inverse are T_inverse_from_position_quaternion's very floats; compose_rows is A @ B to
    # rounding (numpy's 4x4 product may sum in another order), both against numpy over random poses
    from crs_common.se3 import (
        T_from_position_quaternion,
        T_inverse_from_position_quaternion,
        T_inverse_rows_from_position_quaternion,
        compose_rows,
    )

    for _ in range(N):
        position, quaternion = RNG.normal(size=3) * RNG.uniform(0.01, 10.0), RNG.normal(size=4)
        rows = T_inverse_rows_from_position_quaternion(position.tolist(), quaternion.tolist())
        T_b_a = T_inverse_from_position_quaternion(position.tolist(), quaternion.tolist())
        assert all(type(v) is float for row in rows for v in row) and len(rows) == 3
        assert np.array_equal(np.array(rows), T_b_a[:3])
        p2, q2 = RNG.normal(size=3) * RNG.uniform(0.01, 10.0), RNG.normal(size=4)
        B = T_from_position_quaternion(p2, q2)
        AB = compose_rows(rows, tuple(map(tuple, B[:3].tolist())))
        scale = 1 + np.abs(position).max() + np.abs(p2).max()
        np.testing.assert_allclose(np.array(AB), (T_b_a @ B)[:3], rtol=0, atol=1e-14 * scale)
        general = np.linalg.inv(T_from_position_quaternion(position, quaternion)) @ B
        np.testing.assert_allclose(np.array(AB), general[:3], rtol=0, atol=1e-13 * scale)
    with pytest.raises(TransformError, match="non-zero quaternion"):
        T_inverse_rows_from_position_quaternion([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TransformError, match="finite"):
        T_inverse_rows_from_position_quaternion([0.0, math.inf, 0.0], [0.0, 0.0, 0.0, 1.0])
