"""The scene's frames as ``tf2_msgs/msg/TFMessage`` for bags (no rclpy; no tf2 wheels exist here).

``scene_transforms`` gives the tree ``base_link -> tool0 -> camera_optical_frame`` and ``base_link ->
object`` (``T_base_tool0`` from the DH kinematics, ``T_tool0_camera`` the hand-eye transform,
``T_base_object`` the object placement). A TFMessage is serialised to CDR with ``rosbags``' Jazzy type
store, which also gives the bag its definition text and RIHS01 type hash (``bag.msgdefs``); the
recorder writes it into the bag as ``/tf``, it is never published on DDS. :class:`JointStateTf` turns
each recorded ``/joint_states`` CDR message into the ``/tf`` message of the same stamp.
"""

from __future__ import annotations

import math
import struct
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from crs_common.ros import interfaces as itf
from crs_common.ros.cdr_peek import CdrPeekError, header_stamp_ns, peek_joint_state
from crs_common.ros.interfaces import BASE_FRAME, CAMERA_FRAME, OBJECT_FRAME, TOOL_FRAME
from crs_common.se3 import T_from_position_quaternion, check_transform, quaternion_xyzw, quaternion_xyzw_rows
from crs_common.validation import FloatArray
from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics, forward_kinematics_values

from .geometry import SceneError

TF_TOPIC = itf.TF.name
TF_TYPE = itf.TF.type_name


class FrameTransform(NamedTuple):
    """``T_parent_child`` (4,4) at ``stamp_ns``."""

    stamp_ns: int
    parent: str
    child: str
    T_parent_child: FloatArray


@lru_cache(maxsize=1)
def typestore() -> Any:
    """rosbags' ROS 2 Jazzy type store (message classes, CDR, definitions, hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def scene_transforms(
    stamp_ns: int, q: ArrayLike, T_tool0_camera: ArrayLike, T_base_object: ArrayLike
) -> list[FrameTransform]:
    """The scene's three transforms at ``stamp_ns`` for joint angles ``q`` (5,) rad."""
    return [
        FrameTransform(stamp_ns, BASE_FRAME, TOOL_FRAME, forward_kinematics(q)),
        FrameTransform(stamp_ns, TOOL_FRAME, CAMERA_FRAME, check_transform(T_tool0_camera, "T_tool0_camera")),
        FrameTransform(stamp_ns, BASE_FRAME, OBJECT_FRAME, check_transform(T_base_object, "T_base_object")),
    ]


def tf_message_cdr(transforms: list[FrameTransform]) -> bytes:
    """``tf2_msgs/msg/TFMessage`` of ``transforms``, serialised to CDR (little endian)."""
    store = typestore()
    types = store.types
    Time = types["builtin_interfaces/msg/Time"]
    Header = types["std_msgs/msg/Header"]
    Vector3 = types["geometry_msgs/msg/Vector3"]
    Quaternion = types["geometry_msgs/msg/Quaternion"]
    Transform = types["geometry_msgs/msg/Transform"]
    TransformStamped = types["geometry_msgs/msg/TransformStamped"]
    items = []
    for tf in transforms:
        t = tf.T_parent_child[:3, 3]
        x, y, z, w = quaternion_xyzw(tf.T_parent_child)
        sec, nanosec = divmod(int(tf.stamp_ns), 1_000_000_000)
        items.append(TransformStamped(
            header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=tf.parent),
            child_frame_id=tf.child,
            transform=Transform(
                translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
            ),
        ))
    msg = types[TF_TYPE](transforms=items)
    return bytes(store.serialize_cdr(msg, TF_TYPE))


def decode_tf(cdr: bytes) -> list[FrameTransform]:
    """The transforms of a CDR ``TFMessage`` (deserialised by rosbags)."""
    msg = typestore().deserialize_cdr(cdr, TF_TYPE)
    out = []
    for ts in msg.transforms:
        tr, rot = ts.transform.translation, ts.transform.rotation
        T = T_from_position_quaternion([tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w])
        out.append(FrameTransform(ts.header.stamp.sec * 1_000_000_000 + ts.header.stamp.nanosec,
                                  ts.header.frame_id, ts.child_frame_id, T))
    return out


class _TfMessageLayout:
    """The CDR of a ``TFMessage`` of fixed (parent, child) frames: a fixed layout (the strings do not change), so one
    precompiled ``struct`` writes it; per message only the stamps and each transform's 7 values are packed.

    XCDR1 little endian as :class:`~crs_common.ros.cdr_write.CdrBuffer` writes it: every primitive aligned to its size
    counted from the end of the 4-byte encapsulation header, padding zero (``test_markers_cdr``: rosbags' bytes)."""

    def __init__(self, frames: list[tuple[str, str]]) -> None:
        fmt, offset = ["<I"], 4  # the transform count
        self._strings: list[tuple[int, bytes, int, bytes]] = []
        for parent, child in frames:
            pad = -offset % 4
            fmt.append("x" * pad + "iI")  # header stamp: sec, nanosec
            offset += pad + 8
            strings: list[Any] = []
            for text in (parent, child):
                raw = text.encode() + b"\x00"
                pad = -offset % 4
                fmt.append("x" * pad + f"I{len(raw)}s")
                offset += pad + 4 + len(raw)
                strings += [len(raw), raw]
            self._strings.append((strings[0], strings[1], strings[2], strings[3]))
            pad = -offset % 8
            fmt.append("x" * pad + "7d")  # translation x y z, rotation x y z w
            offset += pad + 56
        self._struct = struct.Struct("".join(fmt))

    def pack(self, stamp_ns: int, values: list[tuple[float, ...]]) -> bytes:
        """The message at ``stamp_ns`` (every transform's stamp) with ``values[i]`` the 7 values of transform i."""
        if stamp_ns < 0:
            raise SceneError(f"tf stamp: expected a time >= 0 ns, got {stamp_ns}")
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        args: list[Any] = [len(self._strings)]
        for strings, seven in zip(self._strings, values, strict=True):
            args += (sec, nanosec, *strings, *seven)
        return _ENCAPSULATION + self._struct.pack(*args)


_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian, no options


class JointStateTf:
    """``/joint_states`` CDR -> the ``/tf`` CDR of the same stamp, at most one every ``min_period_ns``.

    Called for every recorded joint state, so it is lean: the joint state is read in place
    (:func:`~crs_common.ros.cdr_peek.peek_joint_state`), the two constant transforms are converted once, and per
    message only ``T_base_tool0`` (the kinematics' closed form on the checked joint angles, its quaternion in closed
    form) and the stamps change; the message is packed in one call (:class:`_TfMessageLayout`: the bytes rosbags
    writes, ``test_markers_cdr``).
    """

    def __init__(self, T_tool0_camera: ArrayLike, T_base_object: ArrayLike, min_period_ns: int = 0) -> None:
        self.T_tool0_camera = check_transform(T_tool0_camera, "T_tool0_camera")
        self.T_base_object = check_transform(T_base_object, "T_base_object")
        if min_period_ns < 0:
            raise SceneError(f"tf period: expected >= 0 ns, got {min_period_ns}")
        self.min_period_ns = int(min_period_ns)
        self._last_ns: int | None = None
        constant = scene_transforms(0, np.zeros(5), self.T_tool0_camera, self.T_base_object)[1:]
        # the constant transforms' 7 values (translation, quaternion x y z w), converted once
        self._constant = [
            (*tf.T_parent_child[:3, 3].tolist(), *quaternion_xyzw(tf.T_parent_child).tolist()) for tf in constant
        ]
        self._layout = _TfMessageLayout([(BASE_FRAME, TOOL_FRAME), *((tf.parent, tf.child) for tf in constant)])

    def joint_positions(self, joint_state_cdr: bytes) -> tuple[int, FloatArray]:
        """(stamp ns, q (5,) rad in the order of JOINT_NAMES) of a CDR JointState."""
        stamp_ns, q = self._joint_values(joint_state_cdr)
        return stamp_ns, np.array(q, dtype=np.float64)

    def _joint_values(self, joint_state_cdr: bytes) -> tuple[int, list[float]]:
        """(stamp ns, q as five finite Python floats in the order of JOINT_NAMES) of a CDR JointState."""
        try:
            msg = peek_joint_state(joint_state_cdr)
        except CdrPeekError as exc:
            raise SceneError(f"joint state: {exc}") from None
        names, position = msg.name, msg.position
        if tuple(names) == JOINT_NAMES and len(position) >= len(JOINT_NAMES):
            q = [float(v) for v in position[: len(JOINT_NAMES)]]
        else:
            listed = list(names)
            try:
                q = [float(position[listed.index(n)]) for n in JOINT_NAMES]
            except (ValueError, IndexError):
                raise SceneError(
                    f"joint state: expected positions of {list(JOINT_NAMES)}, got names {listed}"
                ) from None
        if not all(math.isfinite(v) for v in q):
            raise SceneError(f"joint state: expected finite joint positions, got {q}")
        return msg.stamp_ns, q

    def __call__(self, joint_state_cdr: bytes) -> tuple[int, bytes] | None:
        """(stamp ns, TFMessage CDR), or None when the previous one is younger than ``min_period_ns`` (told by the
        stamp read in place: a joint state that yields no /tf is not deserialised)."""
        if self._last_ns is not None and self.min_period_ns > 0:
            try:
                stamp_ns = header_stamp_ns(joint_state_cdr)
            except CdrPeekError as exc:
                raise SceneError(f"joint state: {exc}") from None
            if stamp_ns - self._last_ns < self.min_period_ns:
                return None
        stamp_ns, q = self._joint_values(joint_state_cdr)
        if self._last_ns is not None and stamp_ns - self._last_ns < self.min_period_ns:
            return None
        rows = forward_kinematics_values(q)
        tool0 = (rows[0][3], rows[1][3], rows[2][3], *quaternion_xyzw_rows(rows))
        cdr = self._layout.pack(stamp_ns, [tool0, *self._constant])
        self._last_ns = stamp_ns
        return stamp_ns, cdr
