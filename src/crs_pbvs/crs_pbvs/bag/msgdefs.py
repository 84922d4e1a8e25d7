"""Message definitions and type hashes of installed ROS 2 message types, as rosbag2 stores them.

A bag's schema for ``pkg/msg/Type`` is the ``ros2msg`` text that rosbag2's ``LocalMessageDefinitionSource``
builds: the root ``share/pkg/msg/Type.msg`` verbatim, then every dependency once, depth first with each
message's dependencies in sorted order, each as ``"\\n" + "=" * 80 + "\\nMSG: dep_pkg/DepType\\n" + text``.
The type hash (``RIHS01_<sha256 hex>``) is read from ``share/pkg/msg/Type.json`` (written by
rosidl_generator_type_description), so it is the hash the middleware itself announces.

Types without wheels here (:data:`TYPESTORE_TYPES`: ``tf2_msgs/msg/TFMessage``, which the recorder writes as
``/tf``) take both from ``rosbags``' Jazzy type store instead: its generated definition (same format,
comments stripped) and its RIHS01 hash of the type description (REP 2011), which the tests check against
the installed ``.json`` hashes of types that have one.

Files are found with ``ament_index_python``, so ``AMENT_PREFIX_PATH`` must include the environment's
prefix (DESIGN.md section 6): the first look-up puts ``sys.prefix`` on it if it is missing
(``crs_common.environment``), which is where the PyPI wheels install ``share/``. No rclpy here.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from crs_common.environment import ensure_environment_prefix
from crs_pbvs.bag.errors import MessageTypeError

SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)  # fmt: skip
#: Types whose definition and hash come from rosbags' Jazzy type store (no wheels, no share/ files).
TYPESTORE_TYPES = frozenset({"tf2_msgs/msg/TFMessage"})
_TYPE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$")
_FIELD_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_/]*)")


@dataclass(frozen=True)
class MessageDefinition:
    """Everything a bag needs to know about one message type.

    ``name`` is ``pkg/msg/Type``; ``text`` the full ``ros2msg`` definition (root plus dependencies);
    ``type_hash`` the ``RIHS01_...`` string of the type description.
    """

    name: str
    text: str
    type_hash: str


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or the short ``pkg/Type``) into ``(pkg, "msg", Type)``.

    Raises ``MessageTypeError`` for anything else, naming what was received.
    """
    match = _TYPE_NAME.match(type_name) if isinstance(type_name, str) else None
    if match is None:
        raise MessageTypeError(f"message type: expected 'pkg/msg/Type', got {type_name!r}")
    return match.group(1), match.group(2) or "msg", match.group(3)


def normalise_type_name(type_name: str) -> str:
    """Return the long form ``pkg/msg/Type`` of ``type_name`` (``pkg/Type`` is accepted)."""
    pkg, kind, name = split_type_name(type_name)
    return f"{pkg}/{kind}/{name}"


def _interface_file(type_name: str, suffix: str) -> Path:
    pkg, kind, name = split_type_name(type_name)
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    ensure_environment_prefix()
    try:
        share = Path(get_package_share_directory(pkg))
    except PackageNotFoundError:
        raise MessageTypeError(
            f"message type {type_name!r}: package {pkg!r} is not installed under AMENT_PREFIX_PATH"
        ) from None
    path = share / kind / f"{name}{suffix}"
    if not path.is_file():
        raise MessageTypeError(f"message type {type_name!r}: expected {path}, which does not exist")
    return path


def msg_dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of one ``.msg`` text as ``pkg/Type``, sorted, each once.

    A type without a package (``Point``) belongs to ``package``; constants (``byte OK=0``) have primitive
    types and are skipped like every primitive; array (``[]``, ``[3]``, ``[<=5]``) and bound (``<=22``)
    suffixes are stripped.
    """
    deps: set[str] = set()
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        match = _FIELD_TYPE.match(line)
        if match is None:
            continue
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        if "/" not in field_type:
            field_type = "std_msgs/Header" if field_type == "Header" else f"{package}/{field_type}"
        parts = field_type.split("/")
        deps.add(f"{parts[0]}/{parts[-1]}")
    return sorted(deps)


@lru_cache(maxsize=256)
def _msg_text(type_name: str) -> str:
    return _interface_file(type_name, ".msg").read_text(encoding="utf-8")


def definition_text(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``pkg/msg/Type`` as rosbag2 writes it into a schema record."""
    pkg, kind, _ = split_type_name(type_name)
    if kind != "msg":
        raise MessageTypeError(f"message type {type_name!r}: only 'pkg/msg/Type' definitions can be built")
    root = _msg_text(type_name)
    parts = [root]
    seen: set[str] = set()

    def append_dependencies(text: str, package: str) -> None:
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg = dep.split("/")[0]
            dep_text = _msg_text(dep)
            parts.append(f"\n{SEPARATOR}\nMSG: {dep}\n{dep_text}")
            append_dependencies(dep_text, dep_pkg)

    append_dependencies(root, pkg)
    return "".join(parts)


@lru_cache(maxsize=256)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash of ``pkg/msg/Type`` from its installed ``.json`` type description."""
    long_name = normalise_type_name(type_name)
    path = _interface_file(long_name, ".json")
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        found = next(h["hash_string"] for h in hashes if h["type_name"] == long_name)
    except (ValueError, KeyError, TypeError, StopIteration):
        raise MessageTypeError(f"message type {type_name!r}: no type hash for it in {path}") from None
    if not isinstance(found, str) or not found.startswith("RIHS01_"):
        raise MessageTypeError(f"message type {type_name!r}: expected an 'RIHS01_...' hash in {path}, got {found!r}")
    return found


@lru_cache(maxsize=256)
def message_definition(type_name: str) -> MessageDefinition:
    """Definition text and type hash of an installed message type (``pkg/msg/Type`` or ``pkg/Type``)."""
    long_name = normalise_type_name(type_name)
    if long_name in TYPESTORE_TYPES:
        return typestore_definition(long_name)
    return MessageDefinition(name=long_name, text=definition_text(long_name), type_hash=type_hash(long_name))


@lru_cache(maxsize=64)
def typestore_definition(type_name: str) -> MessageDefinition:
    """Definition text and RIHS01 hash of ``pkg/msg/Type`` from rosbags' ROS 2 Jazzy type store."""
    from rosbags.typesys import Stores, get_typestore

    long_name = normalise_type_name(type_name)
    store = get_typestore(Stores.ROS2_JAZZY)
    if long_name not in store.fielddefs:
        raise MessageTypeError(f"message type {type_name!r}: not in rosbags' ROS 2 Jazzy type store")
    text, _ = store.generate_msgdef(long_name, ros_version=2)
    return MessageDefinition(name=long_name, text=text, type_hash=store.hash_rihs01(long_name))
