"""CDR serialisation of Python message objects into exactly the bytes a bag stores, without rclpy.

``rclpy.serialization.serialize_message`` on these wheels returns a buffer with stray trailing bytes
(and uninitialised padding), which ``rosbags`` rejects ("CDR message size mismatch"); messages that a
program builds itself (tests, sample bags) are therefore encoded with the ``rosbags`` serialiser of the
Jazzy type store (types the store lacks are registered from the ``ros2msg`` definition the bag's schema
holds). Any object with the message's field names as attributes (rclpy messages included) or a dict can
be encoded.
"""

from __future__ import annotations

import array
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Nodetype, Typestore

from crs_pbvs.bag.errors import MessageTypeError
from crs_pbvs.bag.msgdefs import SEPARATOR, message_definition, normalise_type_name

#: NumPy dtypes of the primitive sequences (rosbags takes those as arrays).
_ARRAY_DTYPES = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
    "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}  # fmt: skip


@lru_cache(maxsize=1)
def _typestore() -> Typestore:
    return get_typestore(Stores.ROS2_JAZZY)


def _known(type_name: str) -> Typestore:
    """The type store, with ``type_name`` (and its dependencies) registered from its definition if missing."""
    store = _typestore()
    if type_name not in store.fielddefs:
        definition = message_definition(type_name)
        types: dict[str, Any] = {}
        name, text = definition.name, definition.text
        for part in definition.text.split("\n" + SEPARATOR + "\n"):
            if part.startswith("MSG: "):
                name, _, text = part[len("MSG: ") :].partition("\n")
                name = normalise_type_name(name)
            else:
                text = part
            types.update(get_types_from_msg(text, name))
        store.register(types)
    return store


def _field(value: Any, name: str) -> Any:
    return value[name] if isinstance(value, dict) else getattr(value, name)


def _scalar(kind: str, value: Any) -> Any:
    if kind == "string":
        return str(value)
    if isinstance(value, bytes | bytearray):  # rclpy's byte/char is bytes of length 1
        value = value[0]
    if kind == "bool":
        return bool(value)
    if kind in ("float32", "float64"):
        return float(value)
    return int(value)


def _value(store: Typestore, nodetype: int, desc: Any, value: Any) -> Any:
    if nodetype == Nodetype.NAME:
        return _message(store, desc, value)
    if nodetype == Nodetype.BASE:
        return _scalar(desc[0], value)
    (item_type, item_desc), _ = desc  # ARRAY or SEQUENCE
    items = list(value.tolist() if isinstance(value, np.ndarray | array.array) else value)
    if item_type == Nodetype.BASE and item_desc[0] in _ARRAY_DTYPES:
        if isinstance(value, bytes | bytearray):
            items = list(value)
        return np.asarray([_scalar(item_desc[0], v) for v in items], dtype=_ARRAY_DTYPES[item_desc[0]])
    return [_value(store, item_type, item_desc, v) for v in items]


def _message(store: Typestore, type_name: str, value: Any) -> Any:
    _, fields = store.fielddefs[type_name]
    kwargs = {name: _value(store, nodetype, desc, _field(value, name)) for name, (nodetype, desc) in fields}
    return store.types[type_name](**kwargs)


def serialize(message: Any, type_name: str) -> bytes:
    """Little-endian CDR (encapsulation ``00 01 00 00``) of ``message`` as ``pkg/msg/Type``."""
    long_name = normalise_type_name(type_name)
    store = _known(long_name)
    try:
        return bytes(store.serialize_cdr(_message(store, long_name, message), long_name))
    except (TypeError, ValueError, AttributeError, KeyError) as exc:
        raise MessageTypeError(f"cannot encode {type(message).__name__} as {long_name}: {exc}") from None


def ros_type_name(message: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message instance (from its module path ``pkg.msg._type``)."""
    cls = type(message)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or parts[1] not in ("msg", "srv", "action"):
        raise MessageTypeError(f"expected a ROS message instance, got {cls.__module__}.{cls.__name__}")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"
