"""Message classes of the DDS backend: names, fields, definitions and type hashes.

The precomputed ``ros2msg`` texts and RIHS01 hashes (fdi_monitor/runtime/_typeinfo.py)
must equal what rosbags' ROS 2 Jazzy typestore computes now, the DDS type names must be
rosidl's ``pkg::msg::dds_::Name_`` and the fields must be ROS's, in ROS order.
"""
import dataclasses

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime import _make_typeinfo, dds_msgs

import rosbags.typesys as rosbags_typesys
STORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
ROSIDL_HASHES = _make_typeinfo.rosidl_hash_store()   # rosbags hashes char as CHAR, rosidl as UINT8


def test_precomputed_type_info_equals_rosbags():
    from fdi_monitor.runtime._typeinfo import TYPE_INFO

    assert TYPE_INFO == _make_typeinfo.compute()        # the committed file is up to date
    assert set(TYPE_INFO) == set(dds_msgs.MESSAGE_TYPES)
    for ros_type, info in TYPE_INFO.items():
        assert info["hash"] == ROSIDL_HASHES.hash_rihs01(ros_type), ros_type
        assert info["ros2msg"] == STORE.generate_msgdef(ros_type, ros_version=2)[0], ros_type
        assert info["hash"].startswith("RIHS01_") and len(info["hash"]) == 7 + 64


@pytest.mark.parametrize("ros_type", sorted(dds_msgs.MESSAGE_TYPES))
def test_class_names_fields_and_hash(ros_type):
    cls = dds_msgs.MESSAGE_TYPES[ros_type]
    pkg, sub, name = ros_type.split("/")
    assert cls.__idl_typename__ == f"{pkg}::{sub}::dds_::{name}_"
    assert cls.__ros_type__ == ros_type
    assert cls.__type_hash__ == ROSIDL_HASHES.hash_rihs01(ros_type)
    assert cls.__ros2msg__ == STORE.generate_msgdef(ros_type, ros_version=2)[0]
    ours = [f.name for f in dataclasses.fields(cls)]
    theirs = [fname for fname, _ in STORE.fielddefs[ros_type][1]]
    assert ours == theirs
    assert runtime.ros_type_of(cls) == ros_type
    assert dds_msgs.get_message_class(f"{pkg}/{name}") is cls


def test_lookup_errors_name_the_type():
    with pytest.raises(KeyError, match="no_such_msgs/msg/Foo"):
        dds_msgs.get_message_class("no_such_msgs/msg/Foo")
    with pytest.raises(ValueError, match="expected 'pkg/msg/Name'"):
        dds_msgs.get_message_class("Vector3")


def test_diagnostic_level_constants_match_ros():
    consts = dict((n, v) for n, _t, v in STORE.fielddefs["diagnostic_msgs/msg/DiagnosticStatus"][0])
    status = dds_msgs.DiagnosticStatus
    for name in ("OK", "WARN", "ERROR", "STALE"):
        assert ord(getattr(status, name)) == consts[name]
        assert getattr(status, name) == bytes([consts[name]])   # rclpy: bytes of length 1
        assert getattr(status, name) == consts[name]            # and the int compares equal
    s = status(level=2)
    assert s.level == status.ERROR and isinstance(s.level, bytes)
    with pytest.raises(ValueError, match="ROS byte"):
        status(level=256)


def test_ros_defaults():
    q = dds_msgs.Quaternion()
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)   # Quaternion.msg: float64 w 1
    imu = dds_msgs.Imu()
    assert imu.orientation_covariance == [0.0] * 9
    assert dds_msgs.Gid().data == bytes(16)


def test_type_info_available_by_name():
    info = runtime.type_info("geometry_msgs/Vector3Stamped")
    assert info["hash"] == STORE.hash_rihs01("geometry_msgs/msg/Vector3Stamped")
    with pytest.raises(KeyError, match="nav_msgs"):
        runtime.type_info("nav_msgs/msg/Odometry")


def test_numpy_and_tuple_values_are_serialised_like_lists():
    import numpy as np
    from fdi_monitor.runtime.dds import serialize as _serialize

    a = dds_msgs.Float64MultiArray(data=np.array([1.0, 2.5, -3.0]))
    b = dds_msgs.Float64MultiArray(data=[1.0, 2.5, -3.0])
    assert _serialize(a) == _serialize(b)
    imu = dds_msgs.Imu(orientation_covariance=tuple(float(i) for i in range(9)))
    assert _serialize(imu) == _serialize(dds_msgs.Imu(orientation_covariance=[float(i) for i in range(9)]))


# Type hashes as ROS 2 Jazzy itself publishes them (e.g. in rmw_zenoh key expressions
# ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...`` and the type_description
# files under /opt/ros/jazzy/share), copied here as an anchor that does not come from rosbags.
JAZZY_PUBLISHED_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "std_msgs/msg/Header": "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    "builtin_interfaces/msg/Time": "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    "builtin_interfaces/msg/Duration": "RIHS01_e8d009f659816f758b75334ee1a9ca5b5c0b859843261f14c7f937349599d93b",
    "geometry_msgs/msg/Vector3": "RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d",
    "geometry_msgs/msg/Vector3Stamped": "RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a",
    "sensor_msgs/msg/Imu": "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b",
    "diagnostic_msgs/msg/DiagnosticArray": "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
}


@pytest.mark.parametrize("ros_type", sorted(JAZZY_PUBLISHED_HASHES))
def test_type_hash_equals_published_jazzy_value(ros_type):
    assert dds_msgs.MESSAGE_TYPES[ros_type].__type_hash__ == JAZZY_PUBLISHED_HASHES[ros_type]
