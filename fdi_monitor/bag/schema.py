"""Message definitions: the lowest layer of the bag stack (schema -> CDR bytes -> bag).

A rosbag2 MCAP file stores, for each message type, one MCAP *schema* record with
``encoding = "ros2msg"``, ``name = "pkg/msg/Type"`` and, as data, the ``.msg`` text of the
type followed by the text of every type it depends on, each one introduced by a line of 80
``=`` and ``MSG: pkg/Type`` (the layout of ``rosbag2_cpp::LocalMessageDefinitionSource``).
``metadata.yaml`` additionally carries the type's ``type_description_hash`` (``RIHS01_...``,
REP 2011).

:class:`MessageSchema` is that triple.  It is built from

* the runtime's message classes (:func:`schema_from_class`: they carry their ROS type name,
  their full ``ros2msg`` text and their hash), or
* the ``rosbags`` Jazzy type store (:func:`schema_from_typestore`), used in tests and as a
  fallback for types the runtime does not know.

No ROS or DDS import happens here.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

__all__ = [
    "MessageSchema",
    "normalize_type_name",
    "schema_from_class",
    "schema_from_typestore",
    "jazzy_typestore",
    "resolve_schema",
]

_ROS_TYPE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/(msg|srv|action)/[A-Za-z][A-Za-z0-9_]*$")
_SHORT_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/([A-Za-z][A-Za-z0-9_]*)$")
_DDS_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)::(msg|srv|action)::dds_::([A-Za-z0-9_]+)_$")
_RIHS01 = re.compile(r"^RIHS01_[0-9a-f]{64}$")


def normalize_type_name(name: str) -> str:
    """Return the ``pkg/msg/Type`` spelling of a ROS 2 message type name.

    Accepts ``pkg/msg/Type``, ``pkg/Type`` and the DDS spelling ``pkg::msg::dds_::Type_``.

    Raises
    ------
    ValueError
        When ``name`` is none of these forms.
    """
    if not isinstance(name, str):
        raise ValueError(f"message type name {name!r}: expected a string like 'pkg/msg/Type'")
    name = name.strip()
    if _ROS_TYPE.match(name):
        return name
    m = _SHORT_TYPE.match(name)
    if m:
        return f"{m.group(1)}/msg/{m.group(2)}"
    m = _DDS_TYPE.match(name)
    if m:
        return f"{m.group(1)}/{m.group(2)}/{m.group(3)}"
    raise ValueError(f"message type name {name!r}: expected 'pkg/msg/Type', 'pkg/Type' or "
                     f"'pkg::msg::dds_::Type_'")


@dataclass(frozen=True)
class MessageSchema:
    """What a bag needs to know about one message type.

    Parameters
    ----------
    name : str
        ROS type name, ``pkg/msg/Type`` (other spellings are normalised).
    definition : str
        Full ``ros2msg`` text: the type's fields then its dependencies (rosbag2 layout).
        May be empty when unknown (readers then cannot decode, but bytes are kept).
    type_hash : str
        ``RIHS01_<64 hex>`` or ``""`` when unknown.
    encoding : str
        Schema encoding; ``"ros2msg"`` (or ``"ros2idl"`` for IDL definitions).
    """

    name: str
    definition: str = ""
    type_hash: str = ""
    encoding: str = "ros2msg"

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", normalize_type_name(self.name))
        if not isinstance(self.definition, str):
            raise ValueError(f"MessageSchema `definition` for {self.name}: expected str, got "
                             f"{type(self.definition).__name__}")
        if self.type_hash and not _RIHS01.match(self.type_hash):
            raise ValueError(f"MessageSchema `type_hash` = {self.type_hash!r} for {self.name}: "
                             f"expected 'RIHS01_' followed by 64 lowercase hex digits, or ''")
        if self.encoding not in ("ros2msg", "ros2idl"):
            raise ValueError(f"MessageSchema `encoding` = {self.encoding!r}: expected "
                             f"'ros2msg' or 'ros2idl'")


@lru_cache(maxsize=1)
def jazzy_typestore():
    """The ``rosbags`` type store for ROS 2 Jazzy: definitions of the types the runtime
    does not provide."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def schema_from_typestore(name: str, typestore: Any = None) -> MessageSchema:
    """Build the schema of ``name`` from a rosbags type store (Jazzy by default).

    Raises
    ------
    KeyError
        When the type store does not know the type.
    """
    name = normalize_type_name(name)
    if typestore is None:
        return _jazzy_schema(name)
    return _schema_of(name, typestore)


@lru_cache(maxsize=512)
def _jazzy_schema(name: str) -> MessageSchema:
    # generating the definition text and its hash takes milliseconds: once per type
    return _schema_of(name, jazzy_typestore())


def _schema_of(name: str, store: Any) -> MessageSchema:
    if name not in store.types:
        raise KeyError(f"message type {name!r} is not in the rosbags type store")
    definition, _ = store.generate_msgdef(name, ros_version=2)
    return MessageSchema(name=name, definition=definition, type_hash=store.hash_rihs01(name))


# Attribute names under which a message class may carry its metadata.  The runtime's
# classes (fdi_monitor.runtime.dds_msgs) use ``__ros_type__``, ``__ros2msg__`` and
# ``__type_hash__``; rosbags' dataclasses use ``__msgtype__``; rclpy classes are
# recognised from their module path (``pkg.msg._type``) and ``__name__``.
_NAME_ATTRS = ("__ros_type__", "ros_type_name", "ROS_TYPE_NAME", "_ros_type_name", "__msgtype__")
_DEF_ATTRS = ("__ros2msg__", "ros2msg", "ROS2MSG", "_ros2msg", "ros2msg_definition", "message_definition")
_HASH_ATTRS = ("__type_hash__", "type_hash", "TYPE_HASH", "_type_hash", "type_description_hash")


def _first_attr(obj: Any, names: tuple[str, ...]) -> Any:
    for attr in names:
        value = getattr(obj, attr, None)
        if callable(value) and not isinstance(value, type):
            try:
                value = value()
            except TypeError:
                continue
        if value:
            return value
    return None


def schema_from_class(cls: Any) -> MessageSchema:
    """Schema of a message class (runtime class, rclpy class or rosbags dataclass).

    Missing definition text or hash are filled from the rosbags Jazzy type store when it
    knows the type.

    Raises
    ------
    ValueError
        When no ROS type name can be found on ``cls``.
    """
    name = _first_attr(cls, _NAME_ATTRS)
    if name is None:
        module = getattr(cls, "__module__", "") or ""
        parts = module.split(".")
        if len(parts) >= 2 and parts[1] in ("msg", "srv", "action"):
            name = f"{parts[0]}/{parts[1]}/{cls.__name__}"
    if name is None:
        raise ValueError(f"message class {cls!r}: cannot find its ROS type name (expected "
                         f"one of the attributes {', '.join(_NAME_ATTRS)})")
    name = normalize_type_name(str(name))
    definition = _first_attr(cls, _DEF_ATTRS) or ""
    type_hash = _first_attr(cls, _HASH_ATTRS) or ""
    if isinstance(definition, bytes):
        definition = definition.decode("utf-8")
    if not definition or not type_hash:
        try:
            fallback = schema_from_typestore(name)
        except (KeyError, ImportError):
            fallback = None
        if fallback is not None:
            definition = definition or fallback.definition
            type_hash = type_hash or fallback.type_hash
    return MessageSchema(name=name, definition=str(definition), type_hash=str(type_hash))


def resolve_schema(spec: Any) -> MessageSchema:
    """Accept a :class:`MessageSchema`, a type name (looked up in the Jazzy type store) or a
    message class, and return a :class:`MessageSchema`."""
    if isinstance(spec, MessageSchema):
        return spec
    if isinstance(spec, str):
        return schema_from_typestore(spec)
    return schema_from_class(spec)
