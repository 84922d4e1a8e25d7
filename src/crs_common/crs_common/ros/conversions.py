"""Message <-> array conversions shared by every node of the graph (DESIGN.md section 4).

Plain functions between ROS 2 message objects and NumPy arrays. They import message packages but never
rclpy, so cores and tests can use them without a ROS context. Conventions:

- a pose message carries ``T_a_b`` with ``header.frame_id = a``: position = translation of b in a,
  orientation = unit quaternion (x, y, z, w) of ``R_a_b``;
- ``/camera/features`` is a ``PolygonStamped`` whose point j is ``(u_j, v_j, 0)`` px of object point j,
  NaN for a point that is not visible, so the index always names the object point (Point32 is float32:
  pixels survive to ~1e-4 px);
- stamps are converted to and from integer nanoseconds (exact) or float seconds (for the cores).

The ``*_cdr`` functions are the same conversions to and from serialised messages (the bytes a ``raw=True``
subscription delivers and ``Publisher.publish(bytes)`` sends; :mod:`.cdr_peek` and :mod:`.cdr_write` hold the
layout): the graph's nodes use them on every message, with the same checks and the same errors.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Protocol

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    Point32,
    PolygonStamped,
    Pose,
    PoseStamped,
    PoseWithCovarianceStamped,
    TwistStamped,
)
from numpy.typing import ArrayLike
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, Header

from crs_common.se3 import (
    Rows34,
    T_from_position_quaternion,
    T_inverse_rows_from_position_quaternion,
    TransformError,
    check_transform,
    euler_rate_matrix,
    euler_zyx,
    position_quaternion_xyzw,
    quaternion_xyzw,
)
from crs_common.validation import CrsValueError, FloatArray, as_float_array

from . import cdr_peek, cdr_write


class ConversionError(CrsValueError):
    """A message whose content cannot be converted (wrong length, non-finite values, bad quaternion)."""


# -- stamps ---------------------------------------------------------------------------------------


def stamp_to_ns(stamp: TimeMsg) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _checked_stamp(stamp_ns: int) -> int:
    """``stamp_ns`` as an int, or a :class:`ConversionError` if it is negative (every stamp written here)."""
    if stamp_ns < 0:
        raise ConversionError(f"stamp: expected a time >= 0 ns, got {stamp_ns}")
    return int(stamp_ns)


def ns_to_stamp(ns: int) -> TimeMsg:
    """Integer nanoseconds (>= 0) -> ``builtin_interfaces/Time``."""
    sec, nanosec = divmod(_checked_stamp(ns), 1_000_000_000)
    return TimeMsg(sec=sec, nanosec=nanosec)


def stamp_to_seconds(stamp: TimeMsg) -> float:
    """``builtin_interfaces/Time`` -> float seconds."""
    return stamp_to_ns(stamp) * 1e-9


def seconds_to_stamp(t_s: float) -> TimeMsg:
    """Float seconds (>= 0) -> ``builtin_interfaces/Time`` (rounded to the nearest nanosecond)."""
    if not np.isfinite(t_s):
        raise ConversionError(f"stamp: expected a finite time in s, got {t_s}")
    return ns_to_stamp(round(t_s * 1e9))


def header(stamp_ns: int, frame_id: str = "") -> Header:
    """A ``std_msgs/Header`` with the stamp in nanoseconds and the frame id."""
    return fill_header(Header(), stamp_ns, frame_id)


def fill_header(h: Header, stamp_ns: int, frame_id: str = "") -> Header:
    """Set ``h``'s stamp (ns >= 0) and frame id in place and return it.

    The builders below fill the sub-messages a message constructor has already made (a constructor given
    ``header=...`` still builds its default Header first, so passing sub-messages costs twice)."""
    sec, nanosec = divmod(_checked_stamp(stamp_ns), 1_000_000_000)
    h.stamp.sec = sec
    h.stamp.nanosec = nanosec
    h.frame_id = frame_id
    return h


# -- poses ----------------------------------------------------------------------------------------


def T_to_pose_msg(T_a_b: ArrayLike) -> Pose:
    """``T_a_b`` (4,4) -> ``geometry_msgs/Pose`` (position, quaternion x y z w)."""
    return _fill_pose(Pose(), T_a_b)


def _fill_pose(pose: Pose, T_a_b: ArrayLike) -> Pose:
    try:
        T = check_transform(T_a_b, "T_a_b")
        qx, qy, qz, qw = quaternion_xyzw(T).tolist()
    except TransformError as exc:
        raise ConversionError(str(exc)) from exc
    p, o = pose.position, pose.orientation
    p.x, p.y, p.z = T[:3, 3].tolist()
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return pose


def pose_msg_to_T(pose: Pose) -> FloatArray:
    """``geometry_msgs/Pose`` -> ``T_a_b`` (4,4); raises :class:`ConversionError` for NaN or a zero quaternion."""
    p, o = pose.position, pose.orientation
    return pose_fields_to_T([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])


def pose_fields_to_T(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> FloatArray:
    """A pose's position (x, y, z) and orientation (x, y, z, w) -> ``T_a_b``, as :func:`pose_msg_to_T`."""
    try:
        return T_from_position_quaternion(position, quaternion_xyzw)
    except (TransformError, CrsValueError) as exc:
        raise ConversionError(f"pose message: {exc}") from exc


def pose_fields_to_T_inverse(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> FloatArray:
    """``inv(T_a_b)`` of a pose's position and orientation, in closed form (what ``inverse(pose_fields_to_T(...))``
    gives, to rounding); the same checks and errors as :func:`pose_fields_to_T`."""
    return np.array([*pose_fields_to_T_inverse_rows(position, quaternion_xyzw), (0.0, 0.0, 0.0, 1.0)])


def pose_fields_to_T_inverse_rows(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> Rows34:
    """The top three rows of :func:`pose_fields_to_T_inverse` (the same floats, checks and errors), as Python
    floats."""
    try:
        return T_inverse_rows_from_position_quaternion(position, quaternion_xyzw)
    except (TransformError, CrsValueError) as exc:
        raise ConversionError(f"pose message: {exc}") from exc


def _peek_error(exc: cdr_peek.CdrPeekError) -> ConversionError:
    return ConversionError(f"serialised message: {exc}")


def pose_stamped_cdr_fields(data: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """(stamp ns, position, quaternion x y z w) of a serialised ``PoseStamped`` (for :func:`pose_fields_to_T`)."""
    try:
        return cdr_peek.pose_stamped(data)
    except cdr_peek.CdrPeekError as exc:
        raise _peek_error(exc) from exc


def pose_stamped_cdr_to_T(data: bytes) -> tuple[int, FloatArray]:
    """A serialised ``PoseStamped`` -> (stamp ns, ``T_a_b``), as :func:`pose_stamped_to_T`."""
    stamp_ns, position, quaternion = pose_stamped_cdr_fields(data)
    return stamp_ns, pose_fields_to_T(position, quaternion)


def _pose_fields(T_a_b: ArrayLike) -> tuple[list[float], list[float]]:
    """(position, quaternion x y z w) of a rigid ``T_a_b`` (checked once, by :func:`position_quaternion_xyzw`)."""
    try:
        return position_quaternion_xyzw(T_a_b)
    except TransformError as exc:
        raise ConversionError(str(exc)) from exc


def T_to_pose_stamped_cdr(T_a_b: ArrayLike, stamp_ns: int, frame_id: str) -> bytes:
    """``T_a_b`` -> serialised ``PoseStamped`` with ``header.frame_id = a`` (as :func:`T_to_pose_stamped`)."""
    position, quaternion = _pose_fields(T_a_b)
    return cdr_write.write_pose_stamped(_checked_stamp(stamp_ns), frame_id, position, quaternion)


def _floats(value: ArrayLike, n: int | None, name: str, *, allow_nan: bool = False) -> list[float]:
    """``value`` as a list of n floats (None: any length), checked as :func:`as_float_array` checks it (whose
    error it raises); a float64 vector of finite values, the nodes' case, is taken without a NumPy reduction."""
    if type(value) is np.ndarray and value.ndim == 1 and value.dtype == np.float64 and (n is None or len(value) == n):
        items: list[float] = value.tolist()
        if math.isfinite(sum(items)):  # NaN or infinity anywhere (or an overflow): checked below
            return items
    shape = (n,)
    return as_float_array(value, shape, name, ConversionError, allow_nan=allow_nan).tolist()


def T_to_pose_stamped(T_a_b: ArrayLike, stamp_ns: int, frame_id: str) -> PoseStamped:
    """``T_a_b`` -> ``PoseStamped`` with ``header.frame_id = a``."""
    msg = PoseStamped()
    _fill_pose(msg.pose, T_a_b)
    fill_header(msg.header, stamp_ns, frame_id)
    return msg


def pose_stamped_to_T(msg: PoseStamped) -> FloatArray:
    """``PoseStamped`` -> ``T_a_b`` (a = ``msg.header.frame_id``)."""
    return pose_msg_to_T(msg.pose)


def T_to_pose_with_covariance(
    T_a_b: ArrayLike, covariance: ArrayLike, stamp_ns: int, frame_id: str
) -> PoseWithCovarianceStamped:
    """``T_a_b`` and a (6,6) covariance (row-major in the message: x, y, z, rot x, rot y, rot z)."""
    cov = as_float_array(covariance, (6, 6), "pose covariance (6, 6)", ConversionError)
    msg = PoseWithCovarianceStamped()
    fill_header(msg.header, stamp_ns, frame_id)
    _fill_pose(msg.pose.pose, T_a_b)
    msg.pose.covariance = [float(v) for v in cov.reshape(-1)]
    return msg


def covariance_euler_zyx_to_fixed_axes(covariance: ArrayLike, T_a_b: ArrayLike) -> FloatArray:
    """A (6,6) pose covariance over [x, y, z, phi, alpha, psi] (ZYX Euler, eq. (1)) -> the message convention.

    ``geometry_msgs/PoseWithCovariance`` orders the rotation part as small rotations about the fixed X, Y, Z
    axes of the parent frame a. For ``R = Rz(phi) Ry(alpha) Rx(psi)`` a change of the angles rotates by
    ``w = E [dphi, dalpha, dpsi]`` with the columns of E the three rotation axes in frame a:
    ``z``, ``Rz(phi) y`` and ``Rz(phi) Ry(alpha) x``; so ``C' = J C J^T`` with ``J = blockdiag(I3, E)``.
    """
    C = as_float_array(covariance, (6, 6), "pose covariance (6, 6)", ConversionError)
    phi, alpha, _ = euler_zyx(check_transform(T_a_b, "T_a_b")[:3, :3])
    E = euler_rate_matrix(phi, alpha)
    J = np.eye(6)
    J[3:, 3:] = E
    return np.asarray(J @ C @ J.T, dtype=np.float64)


# -- image features -------------------------------------------------------------------------------


def features_to_polygon(image_points: ArrayLike, stamp_ns: int, frame_id: str) -> PolygonStamped:
    """(N,2) pixels with NaN rows -> ``PolygonStamped`` with point j = (u_j, v_j, 0)."""
    uv = as_float_array(image_points, (None, 2), "image points (N, 2), px", ConversionError, allow_nan=True)
    msg = PolygonStamped()
    fill_header(msg.header, stamp_ns, frame_id)
    msg.polygon.points = [Point32(x=u, y=v, z=0.0) for u, v in uv.tolist()]
    return msg


def features_to_polygon_cdr(image_points: ArrayLike, stamp_ns: int, frame_id: str) -> bytes:
    """(N,2) pixels with NaN rows -> serialised ``PolygonStamped`` (as :func:`features_to_polygon`).

    A float64 (N, 2) array, the nodes' case, is checked on its Python floats (no infinity) without a NumPy
    reduction; anything else goes through :func:`as_float_array` (and its message)."""
    flat: list[float] | None = None  # u0, v0, u1, v1, ...
    if type(image_points) is np.ndarray and image_points.dtype == np.float64 and image_points.ndim == 2:
        if image_points.shape[1] == 2:
            flat = image_points.ravel().tolist()
            if any(c in _INFINITIES for c in flat):
                flat = None  # the full check below raises, with its message
    if flat is None:
        uv = as_float_array(image_points, (None, 2), "image points (N, 2), px", ConversionError, allow_nan=True)
        flat = uv.ravel().tolist()
    return pixels_to_polygon_cdr(flat, stamp_ns, frame_id)


def pixels_to_polygon_cdr(pixels: list[float], stamp_ns: int, frame_id: str) -> bytes:
    """Flat pixels ``[u0, v0, u1, v1, ...]`` (Python floats, finite or NaN: checked by the caller) -> serialised
    ``PolygonStamped``, the bytes of :func:`features_to_polygon_cdr` of the (N, 2) array of them."""
    try:
        return cdr_write.write_polygon_stamped_xy(_checked_stamp(stamp_ns), frame_id, pixels)
    except cdr_peek.CdrPeekError as exc:
        raise ConversionError(f"image points (N, 2), px: {exc}") from exc


def polygon_cdr_fields(data: bytes) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, coordinates x0 y0 z0 x1 ...) of a serialised ``PolygonStamped`` (for :func:`coords_to_features`)."""
    try:
        return cdr_peek.polygon_stamped(data)
    except cdr_peek.CdrPeekError as exc:
        raise _peek_error(exc) from exc


def coords_to_features(coords: Sequence[float]) -> FloatArray:
    """A polygon's coordinates (x0, y0, z0, x1, ...) -> (N,2) pixels, as :func:`polygon_to_features`.

    Coordinates whose sum is finite (no NaN, no infinity: every point visible, the usual frame) need neither
    the infinity test nor the NaN rows: the array is the (x, y) columns as they are."""
    uv = np.array(coords, dtype=np.float64).reshape(-1, 3)[:, :2].copy()
    if type(coords) in (tuple, list) and math.isfinite(sum(coords)):
        return uv
    return _features(uv)


def polygon_cdr_to_features(data: bytes) -> tuple[int, FloatArray]:
    """A serialised ``PolygonStamped`` -> (stamp ns, (N,2) pixels), as :func:`polygon_to_features`."""
    stamp_ns, coords = polygon_cdr_fields(data)
    return stamp_ns, coords_to_features(coords)


def polygon_to_features(msg: PolygonStamped) -> FloatArray:
    """``PolygonStamped`` -> (N,2) float64 pixels; a point with a NaN coordinate becomes a NaN row."""
    return _features(np.array([[p.x, p.y] for p in msg.polygon.points], dtype=np.float64).reshape(-1, 2))


_INFINITIES = (math.inf, -math.inf)  # ``x in _INFINITIES``: x is an infinity (NaN compares unequal to both)


def _features(uv: FloatArray) -> FloatArray:
    if np.isinf(uv).any():
        raise ConversionError(f"features: expected finite pixels or NaN, got infinity in {uv.tolist()}")
    uv[np.isnan(uv).any(axis=1)] = np.nan
    return uv


# -- joints and commands --------------------------------------------------------------------------


def joint_state(names: Sequence[str], position: ArrayLike, velocity: ArrayLike, stamp_ns: int) -> JointState:
    """A ``JointState`` with names, positions (rad) and velocities (rad/s)."""
    n = len(names)
    q = as_float_array(position, (n,), "joint positions (rad)", ConversionError)
    qdot = as_float_array(velocity, (n,), "joint velocities (rad/s)", ConversionError)
    msg = JointState()
    fill_header(msg.header, stamp_ns)
    msg.name = list(names)
    msg.position = q.tolist()
    msg.velocity = qdot.tolist()
    return msg


def joint_state_cdr(names: Sequence[str], position: ArrayLike, velocity: ArrayLike, stamp_ns: int) -> bytes:
    """A serialised ``JointState`` (as :func:`joint_state`)."""
    n = len(names)
    q = _floats(position, n, "joint positions (rad)")
    qdot = _floats(velocity, n, "joint velocities (rad/s)")
    return cdr_write.write_joint_state(_checked_stamp(stamp_ns), names, q, qdot)


class JointStateLike(Protocol):
    """What :func:`joint_positions` reads: a ``JointState`` or the fields of a serialised one
    (:func:`joint_state_fields`)."""

    @property
    def name(self) -> Sequence[str]: ...
    @property
    def position(self) -> Sequence[float]: ...


def joint_state_fields(data: bytes) -> cdr_peek.JointStateFields:
    """Stamp (ns), names, positions and velocities of a serialised ``JointState`` (for :func:`joint_positions`)."""
    try:
        return cdr_peek.peek_joint_state(data)
    except cdr_peek.CdrPeekError as exc:
        raise _peek_error(exc) from exc


def joint_positions(msg: JointStateLike, names: Sequence[str]) -> FloatArray:
    """Positions of ``msg`` in the order of ``names`` (rad); raises if a joint is missing or NaN."""
    if len(msg.position) == len(names) and tuple(msg.name) == tuple(names):  # the graph's own order
        position = msg.position
        if type(position) in (tuple, list) and math.isfinite(sum(position)):  # no NaN, no infinity: as they are
            return np.array(position, dtype=np.float64)
        ordered = np.array(position, dtype=np.float64)
        if math.isfinite(float(ordered.sum())) or np.isfinite(ordered).all():
            return ordered
    index = {name: i for i, name in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing or len(msg.position) != len(msg.name):
        raise ConversionError(
            f"joint state: expected positions for joints {list(names)}, got names {list(msg.name)} "
            f"with {len(msg.position)} positions"
        )
    q = [msg.position[index[n]] for n in names]
    return as_float_array(q, (len(names),), "joint positions (rad)", ConversionError)


def command_array(values: ArrayLike) -> Float64MultiArray:
    """Joint velocity command (rad/s) as ``std_msgs/Float64MultiArray`` (forward-command convention)."""
    v = as_float_array(values, (None,), "joint velocity command (rad/s)", ConversionError)
    return Float64MultiArray(data=v.tolist())


def command_values(msg: Float64MultiArray, n: int) -> FloatArray:
    """The n values of a command; raises :class:`ConversionError` for a wrong length or non-finite values."""
    return as_float_array(list(msg.data), (n,), "joint velocity command (rad/s)", ConversionError)


def command_array_cdr(values: ArrayLike) -> bytes:
    """A serialised ``Float64MultiArray`` command (as :func:`command_array`)."""
    return cdr_write.write_float64_multi_array(_floats(values, None, "joint velocity command (rad/s)"))


def command_cdr_values(data: bytes, n: int) -> FloatArray:
    """The n values of a serialised command (as :func:`command_values`)."""
    try:
        values = cdr_peek.float64_multi_array(data)
    except cdr_peek.CdrPeekError as exc:
        raise _peek_error(exc) from exc
    if len(values) == n and math.isfinite(sum(values)):  # the usual case, without NumPy's checks
        return np.array(values, dtype=np.float64)
    return as_float_array(list(values), (n,), "joint velocity command (rad/s)", ConversionError)


def error_twist(error: ArrayLike, stamp_ns: int, frame_id: str) -> TwistStamped:
    """The PBVS error [t (m); theta*u (rad)] as ``TwistStamped`` (linear = t, angular = theta*u)."""
    e = as_float_array(error, (6,), "PBVS error [t; theta*u]", ConversionError)
    msg = TwistStamped()
    fill_header(msg.header, stamp_ns, frame_id)
    lin, ang = msg.twist.linear, msg.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = e.tolist()
    return msg


def error_twist_cdr(error: ArrayLike, stamp_ns: int, frame_id: str) -> bytes:
    """The PBVS error as a serialised ``TwistStamped`` (as :func:`error_twist`)."""
    e = _floats(error, 6, "PBVS error [t; theta*u]")
    return cdr_write.write_twist_stamped(_checked_stamp(stamp_ns), frame_id, e[:3], e[3:])


def twist_to_error(msg: TwistStamped) -> FloatArray:
    """``TwistStamped`` -> (6,) [linear; angular]."""
    lin, ang = msg.twist.linear, msg.twist.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=np.float64)


# -- camera info ----------------------------------------------------------------------------------


class CameraInfoLike(Protocol):
    """What :func:`camera_info_msg` reads: the ``sensor_msgs/CameraInfo`` fields as plain values (row-major).

    ``crs_vision_sim.camera.PinholeCamera.camera_info()`` returns one (a ``CameraInfoFields``); a Protocol,
    so that this module does not depend on crs_vision_sim (the dependency points the other way).
    """

    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def distortion_model(self) -> str: ...
    @property
    def d(self) -> ArrayLike: ...
    @property
    def k(self) -> ArrayLike: ...
    @property
    def r(self) -> ArrayLike: ...
    @property
    def p(self) -> ArrayLike: ...


def camera_info_msg(fields: CameraInfoLike, stamp_ns: int, frame_id: str) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` from the camera's fields (K, R, P row-major; distortion model and d)."""
    msg = CameraInfo()
    fill_header(msg.header, stamp_ns, frame_id)
    msg.width = int(fields.width)
    msg.height = int(fields.height)
    msg.distortion_model = str(fields.distortion_model)
    msg.d = [float(v) for v in np.asarray(fields.d, dtype=np.float64).reshape(-1)]
    msg.k = as_float_array(fields.k, (9,), "CameraInfo k", ConversionError)
    msg.r = as_float_array(fields.r, (9,), "CameraInfo r", ConversionError)
    msg.p = as_float_array(fields.p, (12,), "CameraInfo p", ConversionError)
    return msg


def camera_info_cdr(fields: CameraInfoLike, stamp_ns: int, frame_id: str) -> bytes:
    """A serialised ``sensor_msgs/CameraInfo`` (as :func:`camera_info_msg`)."""
    k = as_float_array(fields.k, (9,), "CameraInfo k", ConversionError).tolist()
    r = as_float_array(fields.r, (9,), "CameraInfo r", ConversionError).tolist()
    p = as_float_array(fields.p, (12,), "CameraInfo p", ConversionError).tolist()
    d = [float(v) for v in np.asarray(fields.d, dtype=np.float64).reshape(-1)]
    return cdr_write.write_camera_info(_checked_stamp(stamp_ns), frame_id, int(fields.width), int(fields.height),
                                 str(fields.distortion_model), d, k, r, p)


# -- diagnostics ----------------------------------------------------------------------------------

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def _text(value: object) -> str:
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def diagnostic_status(
    name: str, level: bytes, message: str, values: Mapping[str, object] | None = None, hardware_id: str = ""
) -> DiagnosticStatus:
    """One ``DiagnosticStatus``; values become ``KeyValue`` strings (floats with full precision)."""
    status = DiagnosticStatus()
    status.level = level
    status.name = name
    status.message = message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in (values or {}).items()]
    return status


def diagnostic_array(stamp_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """A ``DiagnosticArray`` with the given stamp."""
    msg = DiagnosticArray()
    fill_header(msg.header, stamp_ns)
    msg.status = list(statuses)
    return msg


def diagnostic_array_cdr(
    stamp_ns: int, name: str, level: bytes, message: str, values: Mapping[str, object] | None = None,
    hardware_id: str = "",
) -> bytes:
    """A serialised ``DiagnosticArray`` of one status: :func:`diagnostic_array` of :func:`diagnostic_status`."""
    if not isinstance(level, bytes) or len(level) != 1:
        raise ConversionError(f"diagnostic level: expected one byte (OK, WARN, ERROR, STALE), got {level!r}")
    out = cdr_write.CdrBuffer()
    out.header(_checked_stamp(stamp_ns), "")
    out.uint32(1)
    out.octet(level[0])
    out.string(name)
    out.string(message)
    out.string(hardware_id)
    items = list((values or {}).items())
    out.uint32(len(items))
    for key, value in items:
        out.string(str(key))
        out.string(_text(value))
    return out.bytes()


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """The key/value pairs of a status as a dict."""
    return {kv.key: kv.value for kv in status.values}
