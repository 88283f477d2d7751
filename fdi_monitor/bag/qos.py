"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``).

rosbag2 keeps, per topic, the list of QoS profiles offered by the publishers it saw.  They
appear twice in a bag: in ``metadata.yaml`` (``topics_with_message_count[].topic_metadata``)
and in the MCAP channel metadata under the key ``offered_qos_profiles`` as a YAML string.
Bag format version 9 (ROS 2 Jazzy) writes the policies by name (``keep_last``,
``reliable`` ...) and durations as ``{sec, nsec}``, the "infinite" duration being
``RMW_DURATION_INFINITE`` = 2**63 - 1 ns = ``{sec: 9223372036, nsec: 854775807}``.
Version 8 (Iron) wrote the same mapping with integer enum values and the whole list as one
YAML string inside ``metadata.yaml``; :func:`parse_qos_profiles` reads both.

This module is plain data: it imports no ROS and no DDS.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any, Iterable, Sequence

import yaml

__all__ = [
    "DURATION_INFINITE_NS",
    "QosProfile",
    "parse_qos_profiles",
    "dump_qos_profiles",
    "qos_profiles_yaml",
    "qos_from_runtime",
]

#: ``RMW_DURATION_INFINITE`` in nanoseconds (rmw/time.h); rosbag2 writes it as sec/nsec.
DURATION_INFINITE_NS = 2**63 - 1

# Enum values follow rmw/types.h (they are what bag version 8 stores as integers).
_HISTORY = {"system_default": 0, "keep_last": 1, "keep_all": 2, "unknown": 3}
_RELIABILITY = {"system_default": 0, "reliable": 1, "best_effort": 2, "unknown": 3,
                "best_available": 4}
_DURABILITY = {"system_default": 0, "transient_local": 1, "volatile": 2, "unknown": 3,
               "best_available": 4}
_LIVELINESS = {"system_default": 0, "automatic": 1, "manual_by_node": 2, "manual_by_topic": 3,
               "unknown": 4, "best_available": 5}
_POLICIES = {"history": _HISTORY, "reliability": _RELIABILITY, "durability": _DURABILITY,
             "liveliness": _LIVELINESS}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def _policy_name(kind: str, value: Any) -> str:
    table = _POLICIES[kind]
    if isinstance(value, bool):  # bool is an int subclass: reject it explicitly
        raise ValueError(f"QoS `{kind}` = {value!r}: expected one of {sorted(table)}")
    if isinstance(value, int):
        for name, number in table.items():
            if number == value:
                return name
        raise ValueError(f"QoS `{kind}` = {value}: expected an rmw enum value in "
                         f"{sorted(table.values())}")
    name = str(value).strip().lower()
    if name not in table:
        raise ValueError(f"QoS `{kind}` = {value!r}: expected one of {sorted(table)}")
    return name


def _duration_ns(kind: str, value: Any) -> int:
    if isinstance(value, dict):
        try:
            ns = int(value["sec"]) * 1_000_000_000 + int(value["nsec"])
        except KeyError as err:
            raise ValueError(f"QoS `{kind}` = {value!r}: expected a mapping with `sec` and "
                             f"`nsec`") from err
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        ns = int(value)
    else:
        raise ValueError(f"QoS `{kind}` = {value!r}: expected nanoseconds or {{sec, nsec}}")
    if ns < 0:
        raise ValueError(f"QoS `{kind}` = {ns} ns: must be >= 0")
    return min(ns, DURATION_INFINITE_NS)


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile, in rosbag2's vocabulary.

    Parameters
    ----------
    history, reliability, durability, liveliness : str
        Policy names as rosbag2 >= 9 writes them (``keep_last``, ``reliable``,
        ``volatile``, ``automatic`` ...).  Integers (rmw enum values) are accepted too.
    depth : int
        History depth (0 when unknown, as for QoS learnt from discovery).
    deadline_ns, lifespan_ns, liveliness_lease_duration_ns : int
        Durations in ns; :data:`DURATION_INFINITE_NS` means "infinite" (the default).
    avoid_ros_namespace_conventions : bool
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = DURATION_INFINITE_NS
    lifespan_ns: int = DURATION_INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = DURATION_INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for kind in _POLICIES:
            object.__setattr__(self, kind, _policy_name(kind, getattr(self, kind)))
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            raise ValueError(f"QoS `depth` = {self.depth!r}: expected an integer >= 0")
        for kind in _DURATIONS:
            object.__setattr__(self, kind + "_ns", _duration_ns(kind, getattr(self, kind + "_ns")))
        object.__setattr__(self, "avoid_ros_namespace_conventions",
                           bool(self.avoid_ros_namespace_conventions))

    # -- rosbag2 mapping -------------------------------------------------------------
    def to_rosbag2(self, version: int = 9) -> dict:
        """The mapping rosbag2 writes for this profile (policies by name for ``version``
        >= 9, by rmw enum integer for 8)."""
        out: dict[str, Any] = {}
        for key in ("history", "depth", "reliability", "durability", "deadline", "lifespan",
                    "liveliness", "liveliness_lease_duration",
                    "avoid_ros_namespace_conventions"):
            if key in _POLICIES:
                name = getattr(self, key)
                out[key] = name if version >= 9 else _POLICIES[key][name]
            elif key in _DURATIONS:
                ns = getattr(self, key + "_ns")
                out[key] = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
            else:
                out[key] = getattr(self, key)
        return out

    @classmethod
    def from_rosbag2(cls, item: dict) -> "QosProfile":
        """Inverse of :meth:`to_rosbag2` (accepts both the v8 and the v9 spelling)."""
        if not isinstance(item, dict):
            raise ValueError(f"offered QoS profile {item!r}: expected a mapping")
        kwargs: dict[str, Any] = {}
        for kind in _POLICIES:
            if kind in item:
                kwargs[kind] = item[kind]
        if "depth" in item:
            kwargs["depth"] = int(item["depth"])
        for kind in _DURATIONS:
            if kind in item:
                kwargs[kind + "_ns"] = _duration_ns(kind, item[kind])
        if "avoid_ros_namespace_conventions" in item:
            kwargs["avoid_ros_namespace_conventions"] = item["avoid_ros_namespace_conventions"]
        return cls(**kwargs)

    def as_dict(self) -> dict:
        """Plain field dictionary (for logs and JSON)."""
        return asdict(self)


def dump_qos_profiles(profiles: Iterable[QosProfile], version: int = 9) -> list[dict]:
    """List of rosbag2 mappings, as ``metadata.yaml`` version 9 holds them."""
    return [p.to_rosbag2(version) for p in profiles]


def qos_profiles_yaml(profiles: Sequence[QosProfile], version: int = 9) -> str:
    """The YAML string stored in MCAP channel metadata under ``offered_qos_profiles``
    (and, for version 8, in ``metadata.yaml``).  Empty list -> empty string, as rosbag2."""
    return _dump_yaml(tuple(profiles), version)


@lru_cache(maxsize=256)
def _dump_yaml(profiles: tuple, version: int) -> str:
    items = dump_qos_profiles(profiles, version)
    if not items:
        return ""
    return yaml.dump(items, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper),
                     default_flow_style=False, sort_keys=False).strip()


@lru_cache(maxsize=256)
def _load_yaml(text: str | bytes) -> Any:
    # Every topic of a bag carries its QoS as a YAML string, mostly the same one: parse
    # each distinct text once, within the configuration files' alias bounds (a bag comes
    # from anywhere)
    from fdi_monitor.yamlsafe import safe_load_yaml_text

    return safe_load_yaml_text(text.decode("utf-8") if isinstance(text, bytes) else text,
                               "offered_qos_profiles")


def parse_qos_profiles(value: Any) -> list[QosProfile]:
    """Parse ``offered_qos_profiles`` from metadata (list, YAML string, or empty)."""
    if value is None or value == "" or value == []:
        return []
    if isinstance(value, (bytes, str)):
        value = copy.deepcopy(_load_yaml(value))
        if value is None:
            return []
    if not isinstance(value, list):
        raise ValueError(f"offered_qos_profiles = {value!r}: expected a list of mappings")
    return [QosProfile.from_rosbag2(item) for item in value]


def qos_from_runtime(profile: Any) -> QosProfile:
    """Convert a runtime QoS profile (``fdi_monitor.runtime.qos.QoSProfile`` or an object
    with the same attributes: reliability, durability, history, depth and durations in
    seconds or ``None``) to the rosbag2 vocabulary."""
    if isinstance(profile, QosProfile):
        return profile

    def ns(value: Any) -> int:
        return DURATION_INFINITE_NS if value is None else int(round(float(value) * 1e9))

    history = getattr(profile, "history", "keep_last")
    return QosProfile(
        history=history,
        depth=0 if history == "keep_all" else int(getattr(profile, "depth", 0) or 0),
        reliability=getattr(profile, "reliability", "reliable"),
        durability=getattr(profile, "durability", "volatile"),
        deadline_ns=ns(getattr(profile, "deadline", None)),
        lifespan_ns=ns(getattr(profile, "lifespan", None)),
        liveliness=getattr(profile, "liveliness", "automatic") or "automatic",
        liveliness_lease_duration_ns=ns(getattr(profile, "liveliness_lease", None)),
    )


# Presets matching rclcpp's named profiles, handy for tests and for the player.
QosProfile.SENSOR_DATA = QosProfile(history="keep_last", depth=5, reliability="best_effort")  # type: ignore[attr-defined]
QosProfile.DEFAULT = QosProfile()  # type: ignore[attr-defined]
