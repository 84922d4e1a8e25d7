"""CDR serialisation of Python message objects into exactly the bytes a bag stores, without rclpy.

``rclpy.serialization.serialize_message`` on these wheels returns a buffer with stray trailing bytes
(and uninitialised padding), which ``rosbags`` rejects ("CDR message size mismatch"); messages that a
program builds itself (re-estimation, tests) are therefore encoded with ``mcap_ros2``'s encoder from
the same ``ros2msg`` definition the bag's schema holds. Any object with the message's field names as
attributes (rclpy messages included) or a dict can be encoded.
"""

from __future__ import annotations

import array
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from crs_pbvs.bag.errors import MessageTypeError
from crs_pbvs.bag.msgdefs import message_definition, normalise_type_name


@lru_cache(maxsize=64)
def _encoder(type_name: str) -> Callable[[Any], bytes | memoryview]:
    definition = message_definition(type_name)
    return serialize_dynamic(definition.name, definition.text)[definition.name]


def to_plain(value: Any) -> Any:
    """An rclpy message as nested dicts and lists (NumPy arrays and ``array.array`` become lists)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, bytes | bytearray):  # rclpy's byte is bytes of length 1; uint8[] may be bytes
        return value[0] if len(value) == 1 and isinstance(value, bytes) else list(value)
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, array.array | np.ndarray):
        return value.tolist()
    return value


def serialize(message: Any, type_name: str) -> bytes:
    """Little-endian CDR (encapsulation ``00 01 00 00``) of ``message`` as ``pkg/msg/Type``."""
    long_name = normalise_type_name(type_name)
    try:
        return bytes(_encoder(long_name)(to_plain(message)))
    except (TypeError, ValueError, AttributeError, KeyError) as exc:
        raise MessageTypeError(f"cannot encode {type(message).__name__} as {long_name}: {exc}") from None


def ros_type_name(message: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message instance (from its module path ``pkg.msg._type``)."""
    cls = type(message)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] not in ("msg", "srv", "action"):
        raise MessageTypeError(f"expected a ROS message instance, got {cls.__module__}.{cls.__name__}")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"
