"""``metadata.yaml``: the rosbag2 bag-directory index.

Written as rosbag2 Jazzy writes it (``version: 9``): ``storage_identifier: mcap``, the
relative path of every storage file, per-topic ``topic_metadata`` (name, type,
``serialization_format: cdr``, ``offered_qos_profiles`` as a list of mappings,
``type_description_hash``) with ``message_count``, start time and duration in ns, the
``files`` list, empty ``compression_format``/``compression_mode`` (MCAP compresses chunks
inside the storage file, which rosbag2 does not record here), ``custom_data`` and
``ros_distro``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from .qos import QosProfile, dump_qos_profiles, parse_qos_profiles, qos_profiles_yaml

__all__ = ["BAG_VERSION", "TopicEntry", "FileEntry", "build_metadata", "dump_metadata",
           "load_metadata", "parse_topics"]

#: Bag format version written (ROS 2 Jazzy's rosbag2 writes and reads 9).
BAG_VERSION = 9


@dataclass
class TopicEntry:
    """One topic of a bag: the rosbag2 ``topic_metadata`` plus its message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0

    def to_rosbag2(self, version: int = BAG_VERSION) -> dict:
        qos: Any = (dump_qos_profiles(self.offered_qos_profiles, version) if version >= 9
                    else qos_profiles_yaml(self.offered_qos_profiles, version))
        return {
            "topic_metadata": {
                "name": self.name,
                "type": self.type,
                "serialization_format": self.serialization_format,
                "offered_qos_profiles": qos,
                "type_description_hash": self.type_description_hash,
            },
            "message_count": int(self.message_count),
        }


@dataclass
class FileEntry:
    """One storage file of a bag (``files[]`` in ``metadata.yaml``)."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


def build_metadata(files: Sequence[FileEntry], topics: Sequence[TopicEntry], *,
                   ros_distro: str = "jazzy", custom_data: dict[str, str] | None = None,
                   version: int = BAG_VERSION) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (without the outer key)."""
    if version not in (8, 9):
        raise ValueError(f"bag metadata `version` = {version!r}: expected 8 or 9")
    if custom_data is not None:
        bad = {k: v for k, v in custom_data.items() if not isinstance(k, str)
               or not isinstance(v, str)}
        if bad:
            raise ValueError(f"bag metadata `custom_data` {bad!r}: keys and values must be "
                             f"strings (rosbag2 stores a map<string, string>)")
    count = sum(f.message_count for f in files)
    timed = [f for f in files if f.message_count]
    start = min((f.starting_time_ns for f in timed), default=0)
    end = max((f.starting_time_ns + f.duration_ns for f in timed), default=0)
    return {
        "version": version,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(max(0, end - start))},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(count),
        "topics_with_message_count": [t.to_rosbag2(version) for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": int(f.starting_time_ns)},
                "duration": {"nanoseconds": int(f.duration_ns)},
                "message_count": int(f.message_count),
            }
            for f in files
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ros_distro,
    }


def dump_yaml(data: Any) -> str:
    """Block-style YAML text of ``data`` (libyaml's emitter when PyYAML has it: a bag with
    a thousand topics otherwise takes seconds to close)."""
    return yaml.dump(data, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper),
                     default_flow_style=False, sort_keys=False)


def dump_metadata(info: dict, path: Path | None = None) -> str:
    """YAML text of ``{rosbag2_bagfile_information: info}``; written atomically to
    ``path`` (temporary file + rename) when given, so a reader never sees half a file."""
    text = dump_yaml({"rosbag2_bagfile_information": info})
    if path is not None:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return text


def load_metadata(path: Path) -> dict:
    """Read ``metadata.yaml`` and return its ``rosbag2_bagfile_information`` mapping.

    Raises
    ------
    BagError
        When the file is not YAML, not a rosbag2 metadata file or its version is not 1..9.
    """
    from .errors import BagError

    from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml

    path = Path(path)
    path.stat()   # a missing file stays FileNotFoundError
    try:
        # a bag comes from anywhere: its metadata is read within the configuration files'
        # bounds (size, aliases, expanded nodes)
        data = safe_load_yaml(path, "bag metadata")
    except (ConfigFileError, UnicodeDecodeError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BagError(f"{path}: not a YAML file ({first})") from None
    if not isinstance(data, dict) or "rosbag2_bagfile_information" not in data:
        raise BagError(f"{path}: expected a mapping with key `rosbag2_bagfile_information`")
    info = data["rosbag2_bagfile_information"]
    version = info.get("version") if isinstance(info, dict) else None
    if not isinstance(version, int) or not 1 <= version <= 9:
        raise BagError(f"{path}: `version` = {version!r}: expected an integer in 1..9")
    return info


def parse_topics(info: dict) -> list[TopicEntry]:
    """Topic entries of a loaded metadata mapping (any version)."""
    out = []
    for item in info.get("topics_with_message_count", []) or []:
        tm = item["topic_metadata"]
        out.append(TopicEntry(
            name=tm["name"], type=tm["type"],
            serialization_format=tm.get("serialization_format", "cdr"),
            offered_qos_profiles=parse_qos_profiles(tm.get("offered_qos_profiles")),
            type_description_hash=tm.get("type_description_hash", "") or "",
            message_count=int(item.get("message_count", 0)),
        ))
    return out
