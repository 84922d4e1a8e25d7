"""Simulated image features: exact projection, seeded noise, NaN rows for hidden points."""

import numpy as np
import pytest

from crs_common.se3 import euler_to_T
from crs_vision_sim.camera import CameraError, PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS, transform_points
from crs_vision_sim.sensor import image_features

T_camera_object = euler_to_T([0.02, -0.03, 0.5, 0.3, -0.2, 0.1])


def test_noise_free_features_are_the_perspective_projection():
    cam = PinholeCamera()
    uv = image_features(cam, T_camera_object)
    np.testing.assert_allclose(uv, cam.project(transform_points(T_camera_object, CUBE_POINTS)))


def test_noise_is_reproducible_for_a_seed_and_has_the_requested_spread():
    cam = PinholeCamera()
    a = image_features(cam, T_camera_object, pixel_noise=1.0, rng=np.random.default_rng(5))
    b = image_features(cam, T_camera_object, pixel_noise=1.0, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    exact = image_features(cam, T_camera_object)
    rng = np.random.default_rng(6)
    residuals = np.concatenate(
        [(image_features(cam, T_camera_object, pixel_noise=2.0, rng=rng) - exact).ravel() for _ in range(500)]
    )
    assert residuals.std() == pytest.approx(2.0, rel=0.05)


def test_sop_model_uses_the_object_origin_depth():
    cam = PinholeCamera()
    uv = image_features(cam, T_camera_object, model="scaled_orthographic")
    np.testing.assert_allclose(uv, cam.project_sop(transform_points(T_camera_object, CUBE_POINTS), 0.5))


def test_hidden_points_are_nan_rows():
    cam = PinholeCamera()
    # the cube straddles the left image border: some vertices fall outside the image
    T = euler_to_T([-0.56, 0.0, 0.5, 0.0, 0.0, 0.0])
    uv = image_features(cam, T, pixel_noise=0.5, rng=np.random.default_rng(1))
    hidden = np.isnan(uv).any(axis=1)
    assert 0 < hidden.sum() < 8
    np.testing.assert_array_equal(hidden, ~cam.visible(transform_points(T, CUBE_POINTS)))


def test_noise_needs_a_generator_and_a_valid_sigma():
    with pytest.raises(CameraError, match="rng"):
        image_features(PinholeCamera(), T_camera_object, pixel_noise=1.0)
    with pytest.raises(CameraError, match="pixel_noise"):
        image_features(PinholeCamera(), T_camera_object, pixel_noise=-1.0, rng=np.random.default_rng())
