"""The scene for viewers without ROS: marker geometry against the kinematics, the rendered image against
OpenCV's projection, /tf serialisation and its type hash against independent references."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.se3 import euler_to_T, inverse
from crs_pbvs.bag.msgdefs import message_definition, typestore_definition
from crs_pbvs.scene.geometry import CameraPath, SceneState, cube_segments, scene_primitives
from crs_pbvs.scene.markers import marker_array, primitives_from_markers
from crs_pbvs.scene.tf import JointStateTf, decode_tf, scene_transforms, tf_message_cdr, typestore
from crs_robot_sim.kinematics import DH_TABLE, JOINT_LIMITS, JOINT_NAMES, dh_transform
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_EDGES, CUBE_POINTS
from crs_vision_sim.render import CURRENT_COLOUR, encode_image, render_view

Q0 = np.array([0.24, 0.20, 1.47, -0.16, 0.54])
T_BASE_OBJECT = euler_to_T([-0.27, -0.01, 0.28, 0.0, 0.0, 0.0])
T_TOOL0_CAMERA = euler_to_T([0.01, -0.02, 0.03, 0.1, -0.05, 0.2])


def _random_q(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])


def _dh_origins(q: np.ndarray) -> np.ndarray:
    """Frame origins by multiplying the DH matrices written out here (an independent product)."""
    T = np.eye(4)
    out = [T[:3, 3].copy()]
    for qi, (alpha, a, d) in zip(q, DH_TABLE, strict=True):
        T = T @ dh_transform(qi, d, a, alpha)
        out.append(T[:3, 3].copy())
    return np.array(out)


def test_arm_marker_points_are_the_dh_frame_origins_through_the_message() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _random_q(rng)
        msg = marker_array(scene_primitives(SceneState(q=q, T_tool0_camera=T_TOOL0_CAMERA)), 42)
        parts = primitives_from_markers(msg)
        np.testing.assert_allclose(parts["arm"].points, _dh_origins(q), atol=1e-12)
        assert parts["arm"].kind == "line_strip" and len(parts["arm"].points) == 6
        assert all(m.header.frame_id == "base_link" for m in msg.markers)
        assert msg.markers[0].action == msg.markers[0].DELETEALL


def test_camera_frustum_apex_is_the_camera_origin_and_its_rays_hit_the_image_corners() -> None:
    cam = PinholeCamera()
    q = Q0
    frames_tool0 = _dh_origins(q)
    parts = {p.name: p for p in scene_primitives(SceneState(q=q, T_tool0_camera=T_TOOL0_CAMERA), cam)}
    seg = parts["camera"].points.reshape(-1, 2, 3)
    T_base_camera = np.eye(4)
    for qi, (alpha, a, d) in zip(q, DH_TABLE, strict=True):
        T_base_camera = T_base_camera @ dh_transform(qi, d, a, alpha)
    np.testing.assert_allclose(T_base_camera[:3, 3], frames_tool0[-1])
    T_base_camera = T_base_camera @ T_TOOL0_CAMERA
    np.testing.assert_allclose(seg[:4, 0], np.tile(T_base_camera[:3, 3], (4, 1)), atol=1e-12)
    # each ray's far end, seen from the camera, projects (OpenCV) onto an image corner
    far_c = (inverse(T_base_camera) @ np.c_[seg[:4, 1], np.ones(4)].T).T[:, :3]
    uv, _ = cv2.projectPoints(far_c, np.zeros(3), np.zeros(3), cam.K, np.zeros(5))
    np.testing.assert_allclose(uv.reshape(-1, 2), [[0, 0], [cam.width, 0], [cam.width, cam.height], [0, cam.height]],
                               atol=1e-9)


def test_cube_segments_are_the_twelve_edges_of_side_0_1() -> None:
    seg = cube_segments(T_BASE_OBJECT).reshape(-1, 2, 3)
    assert len(seg) == 12 == len(CUBE_EDGES)
    np.testing.assert_allclose(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1), 0.1, atol=1e-12)
    np.testing.assert_allclose(seg.reshape(-1, 3).mean(axis=0), T_BASE_OBJECT[:3, 3], atol=1e-12)
    # every vertex has three edges
    counts = np.bincount(np.array(CUBE_EDGES).ravel(), minlength=8)
    assert counts.tolist() == [3] * 8


def test_scene_has_every_part_and_the_estimate_only_when_known() -> None:
    state = SceneState(q=Q0, T_base_object=T_BASE_OBJECT, T_base_cameradesired=np.eye(4),
                       camera_path=np.zeros((1, 3)))
    names = {p.name for p in scene_primitives(state)}
    assert names == {"arm", "joints", "camera", "camera_desired", "cube_true"}
    state.T_base_object_estimate = T_BASE_OBJECT
    state.camera_path = np.random.default_rng(0).normal(size=(5, 3))
    parts = {p.name: p for p in scene_primitives(state)}
    assert {"cube_estimate", "camera_path"} <= set(parts)
    assert parts["camera_desired"].colour[3] < parts["camera"].colour[3]  # ghosted
    np.testing.assert_allclose(parts["cube_estimate"].points, parts["cube_true"].points)


def test_camera_path_keeps_a_point_per_step_and_drops_the_oldest() -> None:
    path = CameraPath(min_step=0.01, max_points=3)
    for x in (0.0, 0.001, 0.02, 0.05, 0.051, 0.1):
        path.add([x, 0.0, 0.0])
    np.testing.assert_allclose(path.points[:, 0], [0.02, 0.05, 0.1])


def _dot_centroids(image: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    mask = np.all(np.abs(image.astype(int) - np.array(colour)) < 60, axis=2).astype(np.uint8)
    _, _, _, centroids = cv2.connectedComponentsWithStats(mask)
    return centroids[1:]


@pytest.mark.parametrize("scale", [0.5, 1.0])
def test_rendered_feature_dots_sit_where_opencv_projects_the_cube(scale: float) -> None:
    cam = PinholeCamera()
    T_camera_object = euler_to_T([0.02, 0.01, 0.3, 0.7, 0.5, 0.3])  # the 8 images >= 70 px apart
    rvec = Rotation.from_matrix(T_camera_object[:3, :3]).as_rotvec()
    uv_cv, _ = cv2.projectPoints(CUBE_POINTS, rvec, T_camera_object[:3, 3], cam.K, np.zeros(5))
    uv_cv = uv_cv.reshape(-1, 2)
    # dots only (no edges), so that each dot is one blob
    image = render_view(cam, None, uv_cv, scale=scale)
    found = _dot_centroids(image, CURRENT_COLOUR) / scale
    # match each projected point to its nearest dot
    dist = np.linalg.norm(found[None, :, :] - uv_cv[:, None, :], axis=2)
    assert len(found) == 8
    assert np.max(dist.min(axis=1)) < 0.35 / scale


def test_rendered_view_draws_edges_and_encodes_to_jpeg_and_png() -> None:
    cam = PinholeCamera()
    T_camera_object = euler_to_T([0.0, 0.0, 0.4, 0.0, 0.0, 0.0])
    image = render_view(cam, T_camera_object, scale=0.5)
    assert image.shape == (512, 640, 3)
    assert (image != image[0, 0]).any(axis=2).sum() > 200  # edges drawn
    for fmt, magic in (("jpeg", b"\xff\xd8"), ("png", b"\x89PNG")):
        data = encode_image(image, fmt)
        assert data[:len(magic)] == magic
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == image.shape
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(encode_image(image, "png"), np.uint8), 1), image)


def test_rihs01_of_the_type_store_equals_the_installed_json_hashes() -> None:
    """The hash /tf gets (rosbags' REP-2011 RIHS01) is checked on types whose .json hash is installed."""
    for type_name in ("sensor_msgs/msg/JointState", "visualization_msgs/msg/MarkerArray",
                      "geometry_msgs/msg/TransformStamped", "sensor_msgs/msg/CompressedImage"):
        assert typestore_definition(type_name).type_hash == message_definition(type_name).type_hash
    tf = message_definition("tf2_msgs/msg/TFMessage")
    assert tf.type_hash.startswith("RIHS01_") and len(tf.type_hash) == 7 + 64
    assert tf.text.startswith("geometry_msgs/TransformStamped[] transforms")


def test_joint_state_hash_matches_the_json_file_read_here() -> None:
    from ament_index_python.packages import get_package_share_directory

    path = Path(get_package_share_directory("sensor_msgs")) / "msg" / "JointState.json"
    hashes = json.loads(path.read_text())["type_hashes"]
    expected = next(h["hash_string"] for h in hashes if h["type_name"] == "sensor_msgs/msg/JointState")
    assert typestore().hash_rihs01("sensor_msgs/msg/JointState") == expected


def test_tf_message_round_trips_through_cdr() -> None:
    tfs = scene_transforms(1_234_567_891, Q0, T_TOOL0_CAMERA, T_BASE_OBJECT)
    back = decode_tf(tf_message_cdr(tfs))
    assert [(t.parent, t.child, t.stamp_ns) for t in back] == [
        ("base_link", "tool0", 1_234_567_891), ("tool0", "camera_optical_frame", 1_234_567_891),
        ("base_link", "object", 1_234_567_891),
    ]
    for a, b in zip(tfs, back, strict=True):
        np.testing.assert_allclose(b.T_parent_child, a.T_parent_child, atol=1e-12)
    np.testing.assert_allclose(back[0].T_parent_child[:3, 3], _dh_origins(Q0)[-1], atol=1e-12)


def test_joint_state_tf_follows_a_joint_state_and_its_period() -> None:
    store = typestore()
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    names = list(reversed(JOINT_NAMES))  # order by name, not by position

    def js(t_ns: int, q: np.ndarray) -> bytes:
        msg = JointState(header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=""),
                         name=names, position=np.ascontiguousarray(q[::-1], dtype=np.float64),
                         velocity=np.zeros(5), effort=np.zeros(0))
        return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))

    conv = JointStateTf(T_TOOL0_CAMERA, T_BASE_OBJECT, min_period_ns=20_000_000)
    first = conv(js(10_000_000, Q0))
    assert first is not None and first[0] == 10_000_000
    assert conv(js(20_000_000, Q0)) is None
    item = conv(js(30_000_000, Q0 + 0.1))
    assert item is not None
    tool0 = decode_tf(item[1])[0]
    np.testing.assert_allclose(tool0.T_parent_child[:3, 3], _dh_origins(Q0 + 0.1)[-1], atol=1e-12)


def test_joint_state_tf_quaternions_are_scipys_over_random_joints() -> None:
    """The recorder's /tf rotation (the closed form of crs_common.se3, so that the recorder, the scene node and the
    bridge do not import scipy.spatial) is scipy's ``Rotation.from_matrix(R).as_quat()`` of the arm's pose."""
    store = typestore()
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    conv = JointStateTf(T_TOOL0_CAMERA, T_BASE_OBJECT)
    rng = np.random.default_rng(7)
    for k in range(200):
        q = _random_q(rng)
        msg = JointState(header=Header(stamp=Time(sec=k, nanosec=0), frame_id=""), name=list(JOINT_NAMES),
                         position=q, velocity=np.zeros(5), effort=np.zeros(0))
        item = conv(bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
        assert item is not None
        tf = store.deserialize_cdr(item[1], "tf2_msgs/msg/TFMessage").transforms[0].transform
        got = np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w])
        T = np.eye(4)
        for qi, (alpha, a, d) in zip(q, DH_TABLE, strict=True):
            T = T @ dh_transform(qi, d, a, alpha)
        np.testing.assert_allclose(got, Rotation.from_matrix(T[:3, :3]).as_quat(), atol=1e-12)


def test_the_constant_parts_kept_between_drawings_are_what_they_would_be_computed_as() -> None:
    """The desired frustum and the true cube are kept per input bytes: the same arrays as computed afresh (bit for
    bit), read-only, a new pose gives new points, and a pose given as a list is computed (and checked) as before."""
    from crs_pbvs.scene.geometry import frustum_segments

    cam = PinholeCamera()
    T_desired = euler_to_T([0.3, -0.1, 0.5, 3.0, 0.1, -0.2])
    state = SceneState(q=Q0, T_base_object=T_BASE_OBJECT, T_base_cameradesired=T_desired)
    for _ in range(2):  # the second drawing takes the kept arrays
        parts = {p.name: p for p in scene_primitives(state, cam)}
        assert parts["camera_desired"].points.tobytes() == frustum_segments(T_desired, cam).tobytes()
        assert parts["cube_true"].points.tobytes() == cube_segments(T_BASE_OBJECT).tobytes()
        assert not parts["cube_true"].points.flags.writeable and not parts["camera_desired"].points.flags.writeable
    moved = T_BASE_OBJECT.copy()
    moved[0, 3] += 0.1
    state.T_base_object = moved
    np.testing.assert_allclose({p.name: p for p in scene_primitives(state, cam)}["cube_true"].points,
                               cube_segments(T_BASE_OBJECT) + np.array([0.1, 0.0, 0.0]), atol=1e-15)
    state.T_base_object = T_BASE_OBJECT.tolist()
    assert {p.name: p for p in scene_primitives(state, cam)}["cube_true"].points.tobytes() == parts[
        "cube_true"].points.tobytes()
    state.T_base_object = np.full((4, 4), np.nan)
    with pytest.raises(ValueError, match="T_base_object"):
        scene_primitives(state, cam)
