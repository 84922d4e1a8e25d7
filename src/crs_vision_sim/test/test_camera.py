"""Pinhole camera: eq. (2) against cv2.projectPoints, eq. (3) against eq. (2) far away, visibility, errors."""

import cv2
import numpy as np
import pytest

from crs_common.se3 import euler_to_T
from crs_vision_sim.camera import CameraError, PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS, transform_points

RNG = np.random.default_rng(3)


def test_paper_defaults():
    cam = PinholeCamera()
    np.testing.assert_allclose(cam.K, [[600, 0, 640], [0, 600, 512], [0, 0, 1]])
    assert (cam.width, cam.height) == (1280, 1024)


def test_intrinsics_are_settable():
    cam = PinholeCamera(focal_length=0.008, pixel_size=(1e-5, 2e-5), resolution=(640, 480), principal_point=(320, 240))
    np.testing.assert_allclose(cam.K, [[800, 0, 320], [0, 400, 240], [0, 0, 1]])


@pytest.mark.parametrize("cam", [PinholeCamera(), PinholeCamera(0.004, (8e-6, 9e-6), (800, 600), (410.5, 290.0))])
def test_perspective_projection_matches_opencv(cam):
    P_c = np.column_stack([RNG.uniform(-0.3, 0.3, 200), RNG.uniform(-0.3, 0.3, 200), RNG.uniform(0.2, 2.0, 200)])
    ref, _ = cv2.projectPoints(P_c, np.zeros(3), np.zeros(3), cam.K, np.zeros(5))
    np.testing.assert_allclose(cam.project(P_c), ref.reshape(-1, 2), atol=1e-9)


def test_scaled_orthographic_projection_approaches_perspective_far_away():
    cam = PinholeCamera()
    errors = []
    for z in (2.0, 20.0):
        P_c = transform_points(euler_to_T([0.05, -0.03, z, 0.3, 0.2, -0.4]), CUBE_POINTS)
        sop = cam.project_sop(P_c, reference_depth=z)
        errors.append(np.abs(sop - cam.project(P_c)).max())
    assert errors[1] < 0.05  # px, a 0.1 m cube 20 m away
    assert errors[1] < errors[0] / 20  # and the approximation error shrinks like 1 / Z^2


def test_sop_uses_one_reference_depth_for_all_points():
    cam = PinholeCamera()
    P_c = np.array([[0.1, 0.0, 1.0], [0.1, 0.0, 2.0]])
    uv = cam.project_sop(P_c, reference_depth=1.5)
    np.testing.assert_allclose(uv[:, 0], 640 + 600 * 0.1 / 1.5)


def test_visibility_mask_and_features_mark_points_outside_or_behind_with_nan():
    cam = PinholeCamera()
    P_c = np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.9, 1.0], [-1.06, -0.85, 1.0]])
    np.testing.assert_array_equal(cam.visible(P_c), [True, False, False, False, True])
    uv = cam.features(P_c)
    assert np.isnan(uv[[1, 2, 3]]).all()
    np.testing.assert_allclose(uv[0], [640, 512])
    np.testing.assert_allclose(uv[4], [640 - 636, 512 - 510])


def test_points_behind_the_camera_are_an_error_for_plain_projection():
    with pytest.raises(CameraError, match=r"in front of the camera.*point\(s\) \[1\]"):
        PinholeCamera().project([[0, 0, 1.0], [0, 0, -0.5]])


@pytest.mark.parametrize(
    ("points", "match"),
    [(np.zeros((3, 2)), r"expected shape \(N, 3\), got \(3, 2\)"), ([[0, np.nan, 1.0]], "finite")],
)
def test_bad_point_arrays_are_rejected(points, match):
    with pytest.raises(CameraError, match=match):
        PinholeCamera().project(points)


def test_bad_intrinsics_are_rejected():
    with pytest.raises(CameraError, match="> 0"):
        PinholeCamera(focal_length=-1.0)
    with pytest.raises(CameraError, match="finite"):
        PinholeCamera(principal_point=(np.nan, 0.0))


def test_camera_info_fields_round_trip():
    cam = PinholeCamera(principal_point=(630.0, 500.0))
    info = cam.camera_info()
    assert info.distortion_model == "plumb_bob"
    np.testing.assert_allclose(info.k.reshape(3, 3), cam.K)
    np.testing.assert_allclose(info.p.reshape(3, 4)[:, :3], cam.K)
    np.testing.assert_allclose(info.p.reshape(3, 4)[:, 3], 0.0)
    np.testing.assert_allclose(info.r.reshape(3, 3), np.eye(3))
    np.testing.assert_allclose(info.d, 0.0)
    again = PinholeCamera.from_camera_info(info.k, info.width, info.height)
    np.testing.assert_allclose(again.K, cam.K)
    assert again.resolution == cam.resolution


def test_cube_points_are_the_centred_cube_in_the_agreed_order():
    assert CUBE_POINTS.shape == (8, 3)
    np.testing.assert_allclose(np.abs(CUBE_POINTS), 0.05)
    np.testing.assert_allclose(CUBE_POINTS.mean(axis=0), 0.0, atol=1e-15)
    np.testing.assert_array_equal(
        np.sign(CUBE_POINTS[[0, 2, 4, 6]]), [[-1, -1, -1], [1, 1, -1], [-1, -1, 1], [1, 1, 1]]
    )
    assert len({tuple(p) for p in CUBE_POINTS}) == 8


def test_camera_info_message_round_trip() -> None:
    import crs_common.ros.conversions as rc

    camera = PinholeCamera()
    info = rc.camera_info_msg(camera.camera_info(), 3, "camera_optical_frame")
    np.testing.assert_array_equal(np.asarray(info.k).reshape(3, 3), camera.K)
    assert (info.width, info.height, info.distortion_model) == (1280, 1024, "plumb_bob")
    assert PinholeCamera.from_camera_info(np.asarray(info.k), info.width, info.height) == camera
