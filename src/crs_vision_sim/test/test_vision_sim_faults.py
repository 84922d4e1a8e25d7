"""vision_sim's faults as node parameters: latency on the publication (stamp = image time), calibration errors
in the published camera_info only, drops, outliers and occlusion changed while running, descriptors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rclpy.parameter import Parameter

import crs_common.ros.conversions as rc
from crs_common.se3 import euler_to_T, inverse
from crs_vision_sim.faults import FAULT_RANGES
from crs_vision_sim.object_model import CUBE_POINTS

from .test_vision_sim_node import OBJECT_POSE, Harness, _camera_looking_at_object

pytestmark = pytest.mark.ros


def _true_pixels(T_base_camera: np.ndarray) -> np.ndarray:
    T_camera_object = inverse(T_base_camera) @ euler_to_T(OBJECT_POSE)
    rvec, _ = cv2.Rodrigues(T_camera_object[:3, :3])
    K = np.array([[600.0, 0.0, 640.0], [0.0, 600.0, 512.0], [0.0, 0.0, 1.0]])  # the simulated (true) camera
    uv, _ = cv2.projectPoints(CUBE_POINTS, rvec, T_camera_object[:3, 3], K, np.zeros(5))
    return uv.reshape(-1, 2)


def test_latency_delays_the_publication_and_keeps_the_image_stamp() -> None:
    h = Harness([Parameter("object_pose", value=OBJECT_POSE), Parameter("camera_rate", value=25.0),
                 Parameter("latency", value=0.1)])  # fmt: skip
    try:
        T = _camera_looking_at_object()
        arrivals: list[tuple[int, int]] = []  # (pose stamp at which it came, header stamp)
        for k in range(100):
            before = len(h.features)
            h.pose(T, 10_000_000 * k)
            arrivals += [(10_000_000 * k, rc.stamp_to_ns(f.header.stamp)) for f in h.features[before:]]
        truth = [rc.stamp_to_ns(t.header.stamp) for t in h.truth]
        assert truth == [40_000_000 * k for k in range(25)]  # images are taken on time
        assert [s for _, s in arrivals] == truth[: len(arrivals)]  # every frame, in order, stamped at its image
        assert all(at - s == 100_000_000 for at, s in arrivals)  # published exactly latency later
        assert len(arrivals) == 23  # the frames of 0.92 and 0.96 s are still in flight at 0.99 s
        assert len(h.infos) >= 1 and rc.stamp_to_ns(h.infos[-1].header.stamp) == arrivals[-1][1]
    finally:
        h.close()


def test_calibration_errors_change_the_camera_info_not_the_image() -> None:
    h = Harness([Parameter("object_pose", value=OBJECT_POSE), Parameter("focal_error", value=0.02),
                 Parameter("principal_point_error", value=3.0)])  # fmt: skip
    try:
        T = _camera_looking_at_object()
        h.pose(T, 0)
        k = np.asarray(h.infos[-1].k).reshape(3, 3)
        np.testing.assert_allclose(k, [[612.0, 0.0, 643.0], [0.0, 612.0, 515.0], [0.0, 0.0, 1.0]], rtol=1e-12)
        uv = rc.polygon_to_features(h.features[-1])
        np.testing.assert_allclose(uv, _true_pixels(T), atol=2e-4)  # the true camera's image
    finally:
        h.close()


def test_drops_outliers_and_occlusion_change_while_running() -> None:
    h = Harness([Parameter("object_pose", value=OBJECT_POSE), Parameter("camera_rate", value=100.0)])
    try:
        T = _camera_looking_at_object()
        h.pose(T, 0)
        assert len(h.features) == 1
        assert h.node.set_parameters([Parameter("drop_probability", value=1.0)])[0].successful
        for k in range(1, 4):
            h.pose(T, 10_000_000 * k)
        assert len(h.features) == 1 and len(h.truth) == 4  # dropped: no features, the truth still recorded
        assert h.node.injector.dropped == 3
        changes = [Parameter("drop_probability", value=0.0), Parameter("outlier_probability", value=1.0),
                   Parameter("outlier_px", value=30.0)]  # fmt: skip
        assert all(r.successful for r in h.node.set_parameters(changes))
        h.pose(T, 40_000_000)
        d = np.linalg.norm(rc.polygon_to_features(h.features[-1]) - _true_pixels(T), axis=1)
        np.testing.assert_allclose(d, 30.0, atol=1e-3)  # every point displaced by exactly outlier_px
        changes = [Parameter("outlier_probability", value=0.0), Parameter("occlusion_probability", value=1.0)]
        assert all(r.successful for r in h.node.set_parameters(changes))
        h.pose(T, 50_000_000)
        assert np.isnan(rc.polygon_to_features(h.features[-1])).all()
    finally:
        h.close()


def test_fault_parameters_have_descriptors_with_ranges_and_reject_bad_values() -> None:
    h = Harness([Parameter("object_pose", value=OBJECT_POSE)])
    try:
        for name, (lo, hi) in FAULT_RANGES.items():
            d = h.node.describe_parameter(name)
            assert d.floating_point_range[0].from_value == lo and d.floating_point_range[0].to_value == hi
            assert "fault" in d.description and not d.read_only
            assert h.node.get_parameter(name).value == (50.0 if name == "outlier_px" else 0.0)
        assert not h.node.set_parameters([Parameter("drop_probability", value=1.5)])[0].successful
        assert not h.node.set_parameters([Parameter("focal_error", value=-0.9)])[0].successful
        assert h.node.config.faults.drop_probability == 0.0
    finally:
        h.close()
