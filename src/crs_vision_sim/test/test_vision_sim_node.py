"""vision_sim node in an isolated Context: frames triggered by the pose stream at camera_rate, features against
OpenCV's projectPoints, NaN for hidden points, ground truth, seeded noise, validated parameters."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo

from crs_common.ros import conversions as rc
from crs_common.ros.testing import NodeHarness
from crs_common.se3 import euler_to_T, inverse, make_T
from crs_vision_sim.faults import estimator_camera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features
from crs_vision_sim.vision_sim_node import VisionSimNode

pytestmark = pytest.mark.ros
OBJECT_POSE = [0.1, -0.05, 0.2, 0.3, 0.1, -0.2]


class Harness(NodeHarness[VisionSimNode]):
    def __init__(self, overrides: list[Parameter]) -> None:
        super().__init__(lambda context: VisionSimNode(context=context, parameter_overrides=overrides))
        self.features: list[PolygonStamped] = []
        self.truth: list[PoseStamped] = []
        self.infos: list[CameraInfo] = []
        self.probe.create_subscription(PolygonStamped, "/camera/features", self.features.append, 10)
        self.probe.create_subscription(PoseStamped, "/ground_truth/object_pose", self.truth.append, 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.probe.create_subscription(CameraInfo, "/camera/camera_info", self.infos.append, latched)
        self.poses = self.probe.create_publisher(PoseStamped, "/camera/pose", 10)
        assert self.spin_until(lambda: self.poses.get_subscription_count() == 1 and len(self.infos) == 1)

    def pose(self, T_base_camera: np.ndarray, stamp_ns: int) -> None:
        n = self.node.received["/camera/pose"]
        self.poses.publish(rc.T_to_pose_stamped(T_base_camera, stamp_ns, "base_link"))
        assert self.spin_until(lambda: self.node.received["/camera/pose"] > n)
        pub = self.node.published
        topics = (("/camera/features", self.features), ("/ground_truth/object_pose", self.truth))
        assert self.spin_until(lambda: all(len(got) == pub[topic] for topic, got in topics))


@pytest.fixture
def harness() -> Iterator[Harness]:
    h = Harness([Parameter("object_pose", value=OBJECT_POSE), Parameter("camera_rate", value=25.0)])
    yield h
    h.close()


def _camera_looking_at_object(distance: float = 0.5) -> np.ndarray:
    T_base_object = euler_to_T(OBJECT_POSE)
    T_object_camera = make_T(np.diag([1.0, -1.0, -1.0]), [0.02, -0.01, distance])  # z of the camera toward the object
    return T_base_object @ T_object_camera


def test_frames_follow_the_pose_stream_at_the_camera_rate(harness: Harness) -> None:
    T_base_camera = _camera_looking_at_object()
    for k in range(100):  # 1 s of poses at 100 Hz
        harness.pose(T_base_camera, 10_000_000 * k)
    stamps = [rc.stamp_to_ns(f.header.stamp) for f in harness.features]
    assert len(stamps) == 25  # 25 Hz: frames at the first pose at or after k / 25 s
    assert stamps == [40_000_000 * k for k in range(25)]
    assert [t.header.stamp for t in harness.truth] == [f.header.stamp for f in harness.features]


def test_features_match_opencv_and_truth_is_the_relative_pose(harness: Harness) -> None:
    T_base_camera = _camera_looking_at_object()
    harness.pose(T_base_camera, 0)
    uv = rc.polygon_to_features(harness.features[-1])
    T_camera_object = inverse(T_base_camera) @ euler_to_T(OBJECT_POSE)
    np.testing.assert_allclose(rc.pose_stamped_to_T(harness.truth[-1]), T_camera_object, atol=1e-12)
    rvec, _ = cv2.Rodrigues(T_camera_object[:3, :3])
    K = np.asarray(harness.infos[-1].k).reshape(3, 3)
    expected, _ = cv2.projectPoints(CUBE_POINTS, rvec, T_camera_object[:3, 3], K, np.zeros(5))
    np.testing.assert_allclose(uv, expected.reshape(-1, 2), atol=2e-4)  # Point32 is float32


def test_points_out_of_view_are_nan_and_keep_their_index(harness: Harness) -> None:
    T_base_camera = _camera_looking_at_object(0.5) @ make_T(np.eye(3), [0.5, 0.0, 0.0])  # object at the image edge
    harness.pose(T_base_camera, 0)
    uv = rc.polygon_to_features(harness.features[-1])
    T_camera_object = inverse(T_base_camera) @ euler_to_T(OBJECT_POSE)
    rvec, _ = cv2.Rodrigues(T_camera_object[:3, :3])
    K = np.asarray(harness.infos[-1].k).reshape(3, 3)
    ref = cv2.projectPoints(CUBE_POINTS, rvec, T_camera_object[:3, 3], K, np.zeros(5))[0].reshape(-1, 2)
    inside = (ref[:, 0] >= 0) & (ref[:, 0] < 1280) & (ref[:, 1] >= 0) & (ref[:, 1] < 1024)
    assert 0 < inside.sum() < 8  # the test really has both kinds of point
    np.testing.assert_array_equal(np.isnan(uv[:, 0]), ~inside)
    np.testing.assert_allclose(uv[inside], ref[inside], atol=2e-4)


def test_noise_is_seeded_and_can_change_at_run_time(harness: Harness) -> None:
    T_base_camera = _camera_looking_at_object()
    harness.pose(T_base_camera, 0)
    clean = rc.polygon_to_features(harness.features[-1])
    assert harness.node.set_parameters([Parameter("pixel_noise", value=1.0)])[0].successful
    harness.pose(T_base_camera, 40_000_000)
    noisy = rc.polygon_to_features(harness.features[-1]) - clean
    expected = np.random.default_rng(0).normal(0.0, 1.0, size=(8, 2))  # seed 0, first draw
    np.testing.assert_allclose(noisy, expected, atol=2e-4)
    bad = harness.node.set_parameters([Parameter("projection_model", value="fisheye")])[0]
    assert not bad.successful and "perspective" in bad.reason and "fisheye" in bad.reason
    assert not harness.node.set_parameters([Parameter("seed", value=3)])[0].successful  # read-only
    bad = harness.node.set_parameters([Parameter("object_pose", value=[0.0, 0.0])])[0]
    assert not bad.successful and "expected shape (6,)" in bad.reason


def test_features_are_image_features_of_one_stream_across_parameter_changes(harness: Harness) -> None:
    # The node's projector (rebuilt on every parameter change) against the general image_features with a generator
    # of the same seed: the same pixels to the bit (float32 on the wire) and the same draws, frame after frame.
    rng = np.random.default_rng(0)
    settings = {0: ("perspective", 0.0), 1: ("perspective", 1.5), 3: ("scaled_orthographic", 1.5),
                5: ("perspective", 0.5)}
    model, noise = settings[0]
    for k in range(7):
        if k in settings and settings[k] != (model, noise):
            model, noise = settings[k]
            params = [Parameter("projection_model", value=model), Parameter("pixel_noise", value=noise)]
            assert all(r.successful for r in harness.node.set_parameters(params))
        T_base_camera = _camera_looking_at_object(0.45 + 0.01 * k) @ make_T(np.eye(3), [0.01 * k, 0.0, 0.0])
        stamp = 40_000_000 * k
        cdr = serialize_message(rc.T_to_pose_stamped(T_base_camera, stamp, "base_link"))
        _, position, quaternion = rc.pose_stamped_cdr_fields(cdr)  # the node's pose, to the bit
        T_camera_object = rc.pose_fields_to_T_inverse(position, quaternion) @ euler_to_T(OBJECT_POSE)
        expected = image_features(harness.node.config.camera, T_camera_object, CUBE_POINTS, model, noise, rng)
        harness.pose(T_base_camera, stamp)
        got = np.array([(p.x, p.y) for p in harness.features[-1].polygon.points], dtype=np.float32)
        np.testing.assert_array_equal(got, expected.astype(np.float32))
    assert len(harness.features) == 7


def test_scaled_orthographic_model_uses_the_object_origin_depth(harness: Harness) -> None:
    assert harness.node.set_parameters([Parameter("projection_model", value="scaled_orthographic")])[0].successful
    T_base_camera = _camera_looking_at_object(0.4)
    harness.pose(T_base_camera, 0)
    uv = rc.polygon_to_features(harness.features[-1])
    T_camera_object = inverse(T_base_camera) @ euler_to_T(OBJECT_POSE)
    P_c = CUBE_POINTS @ T_camera_object[:3, :3].T + T_camera_object[:3, 3]
    z_ref = T_camera_object[2, 3]  # eq. (3): one depth, the object origin's, for every point
    expected = np.column_stack([640.0 + 600.0 * P_c[:, 0] / z_ref, 512.0 + 600.0 * P_c[:, 1] / z_ref])
    np.testing.assert_allclose(uv, expected, atol=2e-4)


def test_each_frames_camera_info_keeps_its_own_stamp(harness: Harness) -> None:
    """camera_info is written once per camera and restamped per frame: every message received keeps the stamp of
    its frame (a later frame does not alter an earlier message) and the same intrinsics."""
    T_base_camera = _camera_looking_at_object()
    for k in range(12):
        harness.pose(T_base_camera, 40_000_000 * k)
        assert harness.spin_until(lambda k=k: len(harness.infos) >= k + 2)  # the latched start-up one, then a frame's
    stamps = [rc.stamp_to_ns(i.header.stamp) for i in harness.infos[1:]]
    assert stamps == [rc.stamp_to_ns(f.header.stamp) for f in harness.features] == [40_000_000 * k for k in range(12)]
    assert all(list(i.k) == list(harness.infos[0].k) and i.header.frame_id == "camera_optical_frame"
               for i in harness.infos)


def test_publish_order_per_frame_and_camera_info_bytes(harness: Harness, monkeypatch: pytest.MonkeyPatch) -> None:
    # Per frame: a changed camera_info before the features, an unchanged one after them; then the ground truth. Each
    # camera_info is the told camera's message written at that frame's stamp (the restamped bytes, to the byte).
    node = harness.node
    sent: list[tuple[str, bytes]] = []

    def spy(label: str, publish: Callable[[bytes], None]) -> Callable[[bytes], None]:
        def recorded(data: bytes) -> None:
            sent.append((label, data))
            publish(data)

        return recorded

    for label, pub in (("info", node._pub_info), ("features", node._pub_features), ("truth", node._pub_truth)):
        monkeypatch.setattr(pub, "publish", spy(label, pub.publish))
    T_base_camera = _camera_looking_at_object()
    orders = []
    for k in range(4):
        if k == 2:
            assert node.set_parameters([Parameter("focal_error", value=0.01)])[0].successful
        sent.clear()
        stamp = 40_000_000 * k
        harness.pose(T_base_camera, stamp)
        orders.append([label for label, _ in sent])
        told = estimator_camera(node.config.camera, node.config.faults)
        expected = rc.camera_info_cdr(told.camera_info(), stamp, "camera_optical_frame")
        assert [data for label, data in sent if label == "info"] == [expected]
    unchanged, changed = ["features", "info", "truth"], ["info", "features", "truth"]
    assert orders == [unchanged, unchanged, changed, unchanged]


def test_the_fast_frame_publishes_what_the_general_path_publishes(harness: Harness, monkeypatch: pytest.MonkeyPatch):
    # Two nodes on one context, the same parameters and the same /camera/pose bytes, one with the fast frame
    # (_deliver_at_once) and one without it: every message they publish (features, camera_info, ground truth,
    # diagnostics: to the byte; images: their fields) is the same and in the same order, through hidden points, a
    # bad pose, pixel noise, a latency, dropped frames and a changed camera switched on and off while they run.
    overrides = [Parameter("object_pose", value=OBJECT_POSE), Parameter("camera_rate", value=25.0),
                 Parameter("image_rate", value=5.0)]  # fmt: skip
    nodes = [VisionSimNode(context=harness.context, parameter_overrides=overrides) for _ in range(2)]
    fast, general = nodes
    sent: list[list[tuple[str, object]]] = [[], []]
    for node, log in zip(nodes, sent, strict=True):
        pubs = (("info", node._pub_info), ("features", node._pub_features), ("truth", node._pub_truth),
                ("diag", node._pub_diag), ("image", node._pub_image))  # fmt: skip
        for label, pub in pubs:
            def recorded(msg: Any, label: str = label, log: list[tuple[str, object]] = log) -> None:
                # the image is a message object (its serialised padding is not initialised): its fields
                log.append((label, msg if isinstance(msg, bytes) else (msg.header.stamp, msg.format, bytes(msg.data))))

            monkeypatch.setattr(pub, "publish", recorded)
    taken = []
    at_once = fast._deliver_at_once
    monkeypatch.setattr(fast, "_deliver_at_once", lambda *a: taken.append(at_once(*a)) or taken[-1])
    monkeypatch.setattr(general, "_deliver_at_once", lambda *a: None)
    changes = {8: ("pixel_noise", 0.3), 12: ("pixel_noise", 0.0), 16: ("focal_error", 0.02), 20: ("latency", 0.05),
               24: ("latency", 0.0), 28: ("drop_probability", 0.5), 32: ("drop_probability", 0.0)}  # fmt: skip
    rng = np.random.default_rng(5)
    T0 = _camera_looking_at_object()
    for k in range(40):
        if k in changes:
            for node in nodes:
                assert node.set_parameters([Parameter(changes[k][0], value=changes[k][1])])[0].successful
        T = T0.copy()
        T[:3, 3] += rng.normal(0.0, 0.3 if k % 7 == 3 else 0.01, 3)  # now and then the cube partly out of view
        msg = rc.T_to_pose_stamped(T, 40_000_000 * k, "base_link")
        if k == 5:
            msg.pose.orientation.w = 0.0  # a zero quaternion: an error logged, no frame
        data = serialize_message(msg)
        for node in nodes:
            node._on_camera_pose(data)
    assert sent[0] == sent[1]
    labels = [label for label, _ in sent[0]]
    assert labels.count("features") > 25 and labels.count("image") >= 7
    assert sum(p is not None for p in taken) >= 15 and sum(p is None for p in taken) >= 10  # both paths taken
    for node in nodes:
        node.destroy_node()
