"""pose_estimator node with the EKF: a re-initialisation after a gate lock-out is said in /diagnostics
(WARN, the estimate's message) and counted there (``reinitialisations``)."""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo

from crs_common.ros import conversions as rc
from crs_common.ros.testing import NodeHarness
from crs_common.se3 import euler_to_T
from crs_pose_estimation.pose_estimator_node import PoseEstimatorNode
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

pytestmark = pytest.mark.ros
CAMERA = PinholeCamera()


def test_reinitialisations_are_counted_in_diagnostics() -> None:
    every_frame = [Parameter("diagnostics_period", value=1e-3)]  # the status of each frame is read
    harness = NodeHarness(lambda context: PoseEstimatorNode(context=context, parameter_overrides=every_frame))
    node, probe, spin_until = harness.node, harness.probe, harness.spin_until
    diagnostics: list[DiagnosticArray] = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    features = probe.create_publisher(PolygonStamped, "/camera/features", 10)
    info = probe.create_publisher(
        CameraInfo, "/camera/camera_info", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )

    def frame(pose: list[float], stamp_ns: int) -> tuple[bytes, str, dict[str, str]]:
        n = len(diagnostics)
        uv = image_features(CAMERA, euler_to_T(pose), CUBE_POINTS)
        features.publish(rc.features_to_polygon(uv, stamp_ns, "camera_optical_frame"))
        assert spin_until(lambda: len(diagnostics) > n)
        status = diagnostics[-1].status[0]
        return status.level, status.message, rc.diagnostic_values(status)

    try:
        assert spin_until(lambda: features.get_subscription_count() == 1)
        info.publish(rc.camera_info_msg(CAMERA.camera_info(), 0, "camera_optical_frame"))
        assert spin_until(lambda: node.camera is not None)
        assert node.set_parameters([Parameter("estimator", value="ekf")])[0].successful
        here = [0.01, 0.0, 0.5, 0.2, 1.5, -0.3]  # near gimbal lock (86 deg)
        for k in range(1, 6):
            level, _, values = frame(here, k * 33_000_000)
            assert values["estimator"] == "ekf" and values["reinitialisations"] == "0"
        moved = [0.04, 0.02, 0.55, 0.5, 1.2, -0.3]  # the object moved far between two frames: gated out
        results = [frame(moved, (6 + k) * 33_000_000) for k in range(5)]
        assert [r[2]["reinitialisations"] for r in results] == ["0", "0", "0", "0", "1"]
        level, message, _ = results[-1]
        assert level == rc.WARN and "re-initialised from posit_ransac" in message
        level, _, values = frame(moved, 11 * 33_000_000)
        assert level == rc.OK and values["reinitialisations"] == "1"
    finally:
        harness.close()
