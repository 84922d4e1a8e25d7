"""The one pose-error metric against independent forms (scipy's rotation vector, cv2.Rodrigues)."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.metrics import pose_error
from crs_common.se3 import make_T


def _pose(rng):
    return make_T(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3))


@pytest.mark.parametrize("seed", range(5))
def test_pose_error_is_the_translation_distance_and_the_relative_rotation_angle(seed):
    rng = np.random.default_rng(seed)
    T_true = _pose(rng)
    small = Rotation.from_rotvec(rng.normal(size=3) * 10.0 ** rng.uniform(-7, 0)).as_matrix()
    T_est = make_T(small @ T_true[:3, :3], T_true[:3, 3] + rng.normal(size=3) * 1e-3)
    dt, dr = pose_error(T_est, T_true)
    assert dt == pytest.approx(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]), rel=1e-12)
    # Left and right relative rotations have the same angle; two libraries agree on it.
    angle_scipy = np.linalg.norm(Rotation.from_matrix(T_true[:3, :3].T @ T_est[:3, :3]).as_rotvec())
    angle_cv2 = np.linalg.norm(cv2.Rodrigues(T_est[:3, :3] @ T_true[:3, :3].T)[0])
    assert dr == pytest.approx(angle_scipy, rel=1e-6, abs=1e-12)
    assert dr == pytest.approx(angle_cv2, rel=1e-6, abs=1e-9)


def test_pose_error_is_zero_for_equal_poses_and_symmetric():
    rng = np.random.default_rng(7)
    a, b = _pose(rng), _pose(rng)
    assert pose_error(a, a) == (0.0, 0.0)
    assert pose_error(a, b) == pytest.approx(pose_error(b, a), abs=1e-15)
