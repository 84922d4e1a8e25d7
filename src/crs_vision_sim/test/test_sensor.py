"""Simulated image features: exact projection, seeded noise, NaN rows for hidden points."""

import cv2
import numpy as np
import pytest

from crs_common.se3 import euler_to_T
from crs_vision_sim.camera import CameraError, PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS, transform_points
from crs_vision_sim.sensor import FeatureProjector, image_features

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


def _random_poses(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Poses with the cube anywhere from well inside the image to straddling its borders or behind the camera."""
    poses = []
    for _ in range(n):
        xyz = [rng.uniform(-0.6, 0.6), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 1.5)]
        poses.append(euler_to_T([*xyz, *rng.uniform(-np.pi, np.pi, 3)]))
    return poses


def _general_path(cam, T, points, model):
    """The masked general path the lean one replaces: transform, then PinholeCamera.features."""
    return cam.features(transform_points(T, points), model=model, reference_depth=float(T[2, 3]))


@pytest.mark.parametrize("model", ["perspective", "scaled_orthographic"])
def test_lean_paths_equal_the_general_path_on_random_poses(model):
    # project's lean path: bit-identical; project_rows (the pose's rows on floats, no NumPy): the same pixels to
    # rounding when every point is in view, None (the frame left to project) exactly when some point is not
    cam = PinholeCamera()
    rng = np.random.default_rng(12)
    projector = FeatureProjector(cam, CUBE_POINTS, model)
    cases = {"all visible": 0, "some hidden": 0}
    for T in _random_poses(rng, 3000):
        expected = _general_path(cam, T, CUBE_POINTS, model)
        np.testing.assert_array_equal(image_features(cam, T, model=model), expected)
        np.testing.assert_array_equal(projector.project(T), expected)
        pixels = projector.project_rows(_rows(T))
        if np.isnan(expected).any():
            assert pixels is None
        else:
            assert pixels is not None
            np.testing.assert_allclose(np.reshape(pixels, (-1, 2)), expected, rtol=0, atol=1e-10)
        cases["some hidden" if np.isnan(expected).any() else "all visible"] += 1
    assert min(cases.values()) > 300, cases  # both branches exercised


def test_lean_path_matches_opencv_project_points():
    cam = PinholeCamera()
    rng = np.random.default_rng(13)
    projector = FeatureProjector(cam)
    checked = 0
    for T in _random_poses(rng, 2000):
        uv = projector.project(T)
        if np.isnan(uv).any():
            continue
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        ref, _ = cv2.projectPoints(CUBE_POINTS, rvec, T[:3, 3], cam.K, None)
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(np.reshape(projector.project_rows(_rows(T)), (-1, 2)), ref.reshape(-1, 2),
                                   rtol=1e-12, atol=1e-9)  # fmt: skip
        checked += 1
    assert checked > 300


def test_projector_with_noise_draws_as_image_features():
    cam = PinholeCamera()
    poses = _random_poses(np.random.default_rng(14), 200)
    projector = FeatureProjector(cam, CUBE_POINTS, pixel_noise=0.7, rng=np.random.default_rng(3))
    rng = np.random.default_rng(3)
    for T in poses:
        np.testing.assert_array_equal(projector.project(T), image_features(cam, T, pixel_noise=0.7, rng=rng))


def test_projector_checks_its_inputs_once():
    cam = PinholeCamera()
    with pytest.raises(CameraError, match="projection model"):
        FeatureProjector(cam, model="fisheye")  # type: ignore[arg-type]
    with pytest.raises(CameraError, match="rng"):
        FeatureProjector(cam, pixel_noise=1.0)
    with pytest.raises(CameraError, match="points"):
        FeatureProjector(cam, np.zeros((8, 2)))
    with pytest.raises(CameraError, match="camera"):
        FeatureProjector("camera")  # type: ignore[arg-type]
    with pytest.raises(CameraError, match="projection model"):
        image_features(cam, T_camera_object, model="fisheye")  # type: ignore[arg-type]


def test_lean_path_leaves_a_point_at_zero_depth_to_the_general_path():
    # with min_depth 0 a point at z = 0 is "in front": the float path must not divide by it (ZeroDivisionError)
    # but hand the frame to the masked general path, which gives that point a NaN row as before
    cam = PinholeCamera(min_depth=0.0)
    T = np.eye(4)
    points = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.5], [0.0, 0.01, 0.6]])
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = _general_path(cam, T, points, "perspective")
        got = FeatureProjector(cam, points).project(T)
    assert np.isnan(got[0]).all()
    np.testing.assert_array_equal(got, expected)


def test_project_rows_leaves_a_noisy_frame_to_project():
    noisy = FeatureProjector(PinholeCamera(), CUBE_POINTS, pixel_noise=0.5, rng=np.random.default_rng(0))
    T = euler_to_T([0.0, 0.0, 0.8, 0.1, 0.0, 0.0])
    assert noisy.project_rows(_rows(T)) is None  # the noise: project's way (its generator)


def _rows(T: np.ndarray) -> tuple:
    """The top three rows of T as tuples of Python floats (what project_rows takes)."""
    return tuple(map(tuple, T[:3].tolist()))
