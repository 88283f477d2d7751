"""Every type hash the DDS backend announces equals the one rosidl generated for ROS 2 Jazzy.

The reference is the type description shipped with the ros-jazzy-* message wheels
(``share/<pkg>/msg/<Name>.json``, written by rosidl_generator_type_description), read from
the ROS 2 environment of ``make test``; skipped where rclpy is not installed.
"""
import json
import os
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from fdi_monitor.runtime import dds_msgs  # noqa: E402
from fdi_monitor.runtime._typeinfo import TYPE_INFO  # noqa: E402


def _type_description_file(ros_type: str) -> Path:
    # the wheels install into the environment's prefix (ament's AMENT_PREFIX_PATH is not set
    # in a plain venv; a sourced ROS workspace would add its prefixes)
    pkg, sub, name = ros_type.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes + [sys.prefix]:
        path = Path(prefix) / "share" / pkg / sub / f"{name}.json"
        if path.is_file():
            return path
    pytest.fail(f"no type description of {ros_type} under {prefixes + [sys.prefix]}: the "
                f"wheel of {pkg} is missing (pip install -e '.[ros]' names it)")


@pytest.mark.parametrize("ros_type", sorted(TYPE_INFO))
def test_type_hash_equals_rosidl(ros_type):
    path = _type_description_file(ros_type)
    description = json.loads(path.read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert TYPE_INFO[ros_type]["hash"] == hashes[ros_type], path
    # the types it refers to carry rosidl's hashes too
    for other, value in hashes.items():
        if other in TYPE_INFO:
            assert TYPE_INFO[other]["hash"] == value, (ros_type, other)


def test_all_message_types_are_checked():
    assert set(TYPE_INFO) == set(dds_msgs.MESSAGE_TYPES) and len(TYPE_INFO) == 21   # 20 + rosgraph_msgs/Clock


@pytest.mark.parametrize("ros_type", sorted(TYPE_INFO))
def test_dds_fields_equal_rosidl_fields(ros_type):
    """The DDS backend's classes have the rosidl classes' fields, in order."""
    import dataclasses

    from fdi_monitor.runtime.rclpy_backend import get_message_class

    theirs = list(get_message_class(ros_type).get_fields_and_field_types())
    ours = [f.name for f in dataclasses.fields(dds_msgs.MESSAGE_TYPES[ros_type])]
    assert ours == theirs
