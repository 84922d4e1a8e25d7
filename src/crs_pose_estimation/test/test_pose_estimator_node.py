"""pose_estimator node in an isolated Context: poses from features, failures said in /diagnostics (at once;
an unchanged status about once per ``diagnostics_period``), the estimator parameter (unknown names rejected
with the valid ones, switch on the next frame, EKF started from the last single-frame solution)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped, PoseWithCovarianceStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo

from crs_common.ros import conversions as rc
from crs_common.ros.testing import NodeHarness
from crs_common.se3 import make_T
from crs_pose_estimation import ESTIMATOR_NAMES
from crs_pose_estimation.pose_estimator_node import PoseEstimatorNode
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS, transform_points

pytestmark = pytest.mark.ros
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CAMERA = PinholeCamera()


#: The tests read the status of each frame: /diagnostics on every frame (frames are >= 1 ms apart).
EVERY_FRAME = [Parameter("diagnostics_period", value=1e-3)]


class Harness(NodeHarness[PoseEstimatorNode]):
    def __init__(self, overrides: list[Parameter] | None = None) -> None:
        params = EVERY_FRAME if overrides is None else overrides
        super().__init__(lambda context: PoseEstimatorNode(context=context, parameter_overrides=params))
        self.poses: list[PoseStamped] = []
        self.covariances: list[PoseWithCovarianceStamped] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.probe.create_subscription(PoseStamped, "/object_pose", self.poses.append, 10)
        self.probe.create_subscription(
            PoseWithCovarianceStamped, "/object_pose_with_covariance", self.covariances.append, 10
        )
        self.probe.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.features = self.probe.create_publisher(PolygonStamped, "/camera/features", 10)
        self.info = self.probe.create_publisher(CameraInfo, "/camera/camera_info", LATCHED)
        assert self.spin_until(lambda: self.features.get_subscription_count() == 1)

    def send_info(self) -> None:
        self.info.publish(rc.camera_info_msg(CAMERA.camera_info(), 0, "camera_optical_frame"))
        assert self.spin_until(lambda: self.node.camera is not None)

    def frame(self, uv: np.ndarray, stamp_ns: int) -> DiagnosticArray:
        n = len(self.diagnostics)
        self.features.publish(rc.features_to_polygon(uv, stamp_ns, "camera_optical_frame"))
        assert self.spin_until(lambda: len(self.diagnostics) > n)
        return self.diagnostics[-1]

    def frame_handled(self, uv: np.ndarray, stamp_ns: int) -> None:
        """Send one frame, wait until the node has handled it and whatever it published for it has arrived."""
        frames, sent = self.node.frames, self.node.published
        before = {"/object_pose": sent["/object_pose"] - len(self.poses), "/diagnostics": sent["/diagnostics"] -
                  len(self.diagnostics)}  # fmt: skip
        self.features.publish(rc.features_to_polygon(uv, stamp_ns, "camera_optical_frame"))
        assert self.spin_until(lambda: self.node.frames == frames + 1)
        assert self.spin_until(lambda: sent["/object_pose"] - len(self.poses) == before["/object_pose"]
                               and sent["/diagnostics"] - len(self.diagnostics) == before["/diagnostics"])


@pytest.fixture
def harness() -> Iterator[Harness]:
    h = Harness()
    yield h
    h.close()


def _view(t: float = 0.0):  # type: ignore[no-untyped-def]
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("XYZ", [0.3, -0.2 + 0.05 * t, 0.1]).as_matrix()
    T_camera_object = make_T(R, [0.02 + 0.01 * t, -0.01, 0.45])
    return T_camera_object, CAMERA.project(transform_points(T_camera_object, CUBE_POINTS))


def test_pose_from_features_with_the_image_stamp(harness: Harness) -> None:
    harness.send_info()
    T_true, uv = _view()
    diag = harness.frame(uv, 1_000_000_000)
    assert harness.spin_until(lambda: len(harness.poses) == 1)
    pose = harness.poses[-1]
    assert rc.stamp_to_ns(pose.header.stamp) == 1_000_000_000 and pose.header.frame_id == "camera_optical_frame"
    np.testing.assert_allclose(rc.pose_stamped_to_T(pose), T_true, atol=1e-6)
    values = rc.diagnostic_values(diag.status[0])
    assert diag.status[0].level == rc.OK and values["estimator"] == "posit" and values["n_points"] == "8"


def _fx(harness: Harness) -> float | None:
    return None if harness.node.camera is None else harness.node.camera.fx


def test_camera_info_is_read_when_it_changes_and_restamped_copies_are_skipped(harness: Harness) -> None:
    import dataclasses

    harness.send_info()
    first = harness.node.camera
    T_true, uv = _view()
    harness.frame(uv, 1_000_000_000)
    estimator = harness.node.estimator
    n = harness.node.received["/camera/camera_info"]
    for k, stamp in enumerate((5, 6), start=1):  # the same intrinsics, stamped with each frame (as vision_sim does)
        harness.info.publish(rc.camera_info_msg(CAMERA.camera_info(), stamp, "camera_optical_frame"))
        assert harness.spin_until(lambda k=k: harness.node.received["/camera/camera_info"] == n + k)  # depth 1
    assert harness.node.camera is first and harness.node.estimator is estimator  # nothing rebuilt
    longer = dataclasses.replace(CAMERA, focal_length=CAMERA.focal_length * 1.1)
    harness.info.publish(rc.camera_info_msg(longer.camera_info(), 7, "camera_optical_frame"))
    assert harness.spin_until(lambda: _fx(harness) == pytest.approx(longer.fx))
    harness.frame(longer.project(transform_points(T_true, CUBE_POINTS)), 2_000_000_000)
    assert harness.spin_until(lambda: len(harness.poses) == 2)
    assert harness.node.estimator is not estimator  # rebuilt with the new intrinsics
    np.testing.assert_allclose(rc.pose_stamped_to_T(harness.poses[-1]), T_true, atol=1e-6)
    harness.info.publish(rc.camera_info_msg(CAMERA.camera_info(), 8, "camera_optical_frame"))  # and back
    assert harness.spin_until(lambda: _fx(harness) == pytest.approx(CAMERA.fx))


def test_a_failed_frame_publishes_nothing_and_says_why(harness: Harness) -> None:
    _, uv = _view()
    diag = harness.frame(uv, 1)  # no camera_info yet
    assert diag.status[0].level == rc.ERROR and "camera_info" in diag.status[0].message
    harness.send_info()
    uv[3:] = np.nan  # 3 points left
    diag = harness.frame(uv, 2)
    assert diag.status[0].level == rc.ERROR
    assert "expected at least" in diag.status[0].message and "got 3" in diag.status[0].message
    assert harness.poses == [] and harness.node.failures == 2


def test_unknown_estimator_is_rejected_with_the_valid_names(harness: Harness) -> None:
    result = harness.node.set_parameters([Parameter("estimator", value="solvepnp")])[0]
    assert not result.successful
    assert "solvepnp" in result.reason and all(name in result.reason for name in ESTIMATOR_NAMES)
    assert harness.node.get_parameter("estimator").value == "posit"


def test_switch_takes_effect_next_frame_and_the_ekf_starts_from_the_last_solution(harness: Harness) -> None:
    harness.send_info()
    for k in range(3):
        harness.frame(_view(0.1 * k)[1], 100_000_000 * (k + 1))
    last = rc.pose_stamped_to_T(harness.poses[-1])
    assert harness.node.set_parameters([Parameter("estimator", value="ekf")])[0].successful
    assert harness.node.estimator.name == "posit"  # not before the next frame
    T_true, uv = _view(0.3)
    harness.frame(uv, 400_000_000)
    assert harness.node.estimator.name == "ekf"
    assert harness.node.switches == [(400_000_000, "posit", "ekf")]
    # Reset from the last POSIT pose, then one update: the EKF estimate is between that pose and the truth.
    est = rc.pose_stamped_to_T(harness.poses[-1])
    step = np.linalg.norm(T_true[:3, 3] - last[:3, 3])
    assert np.linalg.norm(est[:3, 3] - T_true[:3, 3]) <= step + 1e-9
    assert harness.spin_until(lambda: len(harness.covariances) == 1)
    cov = np.asarray(harness.covariances[-1].pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(cov, cov.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_an_unchanged_status_is_published_once_per_period_a_change_or_failure_at_once() -> None:
    h = Harness(overrides=[])  # the default diagnostics_period
    try:
        assert h.node.get_parameter("diagnostics_period").value == 1.0
        descriptor = h.node.describe_parameter("diagnostics_period")
        assert descriptor.description.endswith(", s") and descriptor.floating_point_range[0].from_value > 0
        h.send_info()
        ms = 1_000_000
        for k in range(10):  # 100 Hz for 0.1 s: one status (the first), a pose for each frame
            h.frame_handled(_view(0.01 * k)[1], 1000 * ms + 10 * ms * k)
        assert len(h.poses) == 10 and [rc.stamp_to_ns(d.header.stamp) for d in h.diagnostics] == [1000 * ms]
        uv = _view(0.2)[1]
        uv[3:] = np.nan  # 3 points left: a failure, at once and on every frame it happens
        for k in range(2):
            h.frame_handled(uv, 1100 * ms + 10 * ms * k)
        assert [d.status[0].level for d in h.diagnostics[1:]] == [rc.ERROR, rc.ERROR]
        assert "got 3" in h.diagnostics[-1].status[0].message
        assert rc.diagnostic_values(h.diagnostics[-1].status[0])["failures"] == "2"
        h.frame_handled(_view(0.3)[1], 1120 * ms)  # back to OK: a change, at once
        h.frame_handled(_view(0.3)[1], 1130 * ms)  # unchanged: not before 1 s after the last status
        uv = _view(0.3)[1]
        uv[7] = np.nan  # 7 points: the message changes ("pose from 7 points"), at once
        h.frame_handled(uv, 1140 * ms)
        h.frame_handled(uv, 2140 * ms)  # unchanged, but the period has passed
        stamps = [rc.stamp_to_ns(d.header.stamp) // ms for d in h.diagnostics]
        assert stamps == [1000, 1100, 1110, 1120, 1140, 2140]
        last = h.diagnostics[-1].status[0]
        assert last.level == rc.OK and "7 points" in last.message
        assert rc.diagnostic_values(last)["frames"] == "16"  # frames counted whether published or not
        assert len(h.poses) == 14
    finally:
        h.close()
