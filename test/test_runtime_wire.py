"""Wire proof: the bytes the DDS backend puts on the wire equal ROS 2 CDR (rosbags, Jazzy).

Every message type is published through a real Cyclone DDS writer and taken back raw
from a DDS reader (loopback, one process); the received bytes must equal rosbags'
independent ``serialize_cdr`` of the same values, plus the zero padding to a multiple of
four bytes that rmw_cyclonedds also appends (``serdata_rmw::resize``).  The values are
drawn with a fixed seed and include empty and non-empty sequences, fixed arrays, strings
of every length modulo 8 (so every padding case after a string occurs) and non-ASCII text.
The reverse direction (rosbags bytes published raw → DDS reader deserialises them to the
same values) is checked too.
"""
import numpy as np
import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime import dds_msgs

import rosbags.typesys as rosbags_typesys
from rosbags.interfaces import Nodetype
STORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)

_DTYPES = {"float64": "<f8", "float32": "<f4", "uint8": "u1", "char": "u1", "byte": "u1",
           "int8": "i1", "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4",
           "uint64": "<u8", "int64": "<i8", "bool": "bool"}


def _random_base(rng, base):
    if base == "float64":
        return float(rng.choice([0.0, -0.0, 1.5, 1e300, -2.5e-310])) if rng.random() < 0.2 \
            else float(rng.normal(scale=1e3))
    if base == "uint32":
        return int(rng.integers(0, 2**32))
    if base == "int32":
        return int(rng.integers(-2**31, 2**31))
    if base in ("uint8", "char"):
        return int(rng.integers(0, 256))
    if base == "byte":
        return dds_msgs.RosByte(int(rng.integers(0, 256)))
    if base == "string":
        n = int(rng.integers(0, 10))
        text = "".join(rng.choice(list("abcXYZ_09 /")) for _ in range(n))
        return text + ("µ°" if rng.random() < 0.2 else "")
    raise AssertionError(f"no generator for {base}")


def _random_message(rng, ros_type, seq_len=None):
    """A DDS-backend instance of ``ros_type`` with random values (structure from rosbags)."""
    _consts, fields = STORE.fielddefs[ros_type]
    cls = dds_msgs.get_message_class(ros_type)
    kwargs = {}
    for name, (nodetype, detail) in fields:
        kwargs[name] = _random_field(rng, nodetype, detail, seq_len)
    return cls(**kwargs)


def _random_field(rng, nodetype, detail, seq_len):
    if nodetype == Nodetype.BASE:
        return _random_base(rng, detail[0])
    if nodetype == Nodetype.NAME:
        return _random_message(rng, detail, seq_len)
    (sub_type, sub_detail), length = detail
    if nodetype == Nodetype.SEQUENCE:
        length = int(rng.integers(0, 4)) if seq_len is None else seq_len
    return [_random_field(rng, sub_type, sub_detail, seq_len) for _ in range(length)]


def _to_rosbags(msg, ros_type):
    _consts, fields = STORE.fielddefs[ros_type]
    kwargs = {name: _conv(getattr(msg, name), nodetype, detail)
              for name, (nodetype, detail) in fields}
    return STORE.types[ros_type](**kwargs)


def _conv(value, nodetype, detail):
    if nodetype == Nodetype.BASE:
        # rosbags holds a ROS ``byte`` as a signed int8 (same octet on the wire)
        return int.from_bytes(value, "little", signed=True) if isinstance(value, bytes) else value
    if nodetype == Nodetype.NAME:
        return _to_rosbags(value, detail)
    (sub_type, sub_detail), _ = detail
    if sub_type == Nodetype.BASE and sub_detail[0] != "string":
        return np.array([_conv(v, sub_type, sub_detail) for v in value],
                        dtype=_DTYPES[sub_detail[0]])
    return [_conv(v, sub_type, sub_detail) for v in value]


def _reference_bytes(msg):
    ros_type = msg.__ros_type__
    ref = bytes(STORE.serialize_cdr(_to_rosbags(msg, ros_type), ros_type))
    return ref + b"\0" * (-len(ref) % 4)


def _cases():
    rng = np.random.default_rng(20261214)
    cases = []
    for ros_type in dds_msgs.MESSAGE_TYPES:
        cls = dds_msgs.get_message_class(ros_type)
        values = [cls()]                                             # ROS defaults
        values += [_random_message(rng, ros_type, seq_len=0)]        # empty sequences
        values += [_random_message(rng, ros_type, seq_len=n) for n in (1, 3)]
        values += [_random_message(rng, ros_type) for _ in range(4)]
        cases.append((ros_type, values))
    return cases


CASES = _cases()


@pytest.fixture(scope="module")
def dds_node():
    previous = runtime.select_backend("dds")
    runtime.init(["test_runtime_wire"])
    node = runtime.create_node("wire_probe")
    yield node
    runtime.shutdown()
    runtime.select_backend(previous)


def _roundtrip(node, cls, topic, payloads, raw_in):
    """Publish ``payloads`` (messages or bytes) through DDS and return what a reader got."""
    got = []
    sub = node.create_subscription(cls, topic, got.append, runtime.qos.RELIABLE_KEEP_ALL, raw=raw_in)
    pub = node.create_publisher(cls, topic, runtime.qos.RELIABLE_KEEP_ALL)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, node, 10.0)
    for payload in payloads:
        pub.publish(payload)
    assert runtime.spin_until(lambda: len(got) == len(payloads), node, 10.0), \
        f"{topic}: received {len(got)} of {len(payloads)}"
    node.destroy_subscription(sub)
    node.destroy_publisher(pub)
    return got


def test_every_message_type_is_covered():
    covered = {t for t, _ in CASES}
    for ros_type in ("builtin_interfaces/msg/Time", "std_msgs/msg/Header",
                     "std_msgs/msg/Float64MultiArray", "std_msgs/msg/MultiArrayLayout",
                     "std_msgs/msg/MultiArrayDimension", "geometry_msgs/msg/Vector3",
                     "geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/WrenchStamped",
                     "sensor_msgs/msg/Imu", "diagnostic_msgs/msg/KeyValue",
                     "diagnostic_msgs/msg/DiagnosticStatus", "diagnostic_msgs/msg/DiagnosticArray",
                     "rmw_dds_common/msg/ParticipantEntitiesInfo"):
        assert ros_type in covered
    # the generated values do exercise empty and non-empty sequences and all string paddings
    lengths = {len(v.header.frame_id) % 4 for t, vs in CASES if t.endswith("Vector3Stamped")
               for v in vs}
    assert lengths == {0, 1, 2, 3}


@pytest.mark.parametrize("ros_type,values", CASES, ids=[t for t, _ in CASES])
def test_wire_bytes_equal_rosbags_cdr(dds_node, ros_type, values):
    cls = dds_msgs.get_message_class(ros_type)
    topic = "wire/" + ros_type.replace("/", "_")
    received = _roundtrip(dds_node, cls, topic, values, raw_in=True)
    for i, (msg, raw) in enumerate(zip(values, received)):
        assert raw[:4] == b"\x00\x01\x00\x00", f"{ros_type}[{i}]: not XCDR1 little endian"
        assert raw == _reference_bytes(msg), f"{ros_type}[{i}] {msg!r}"


@pytest.mark.parametrize("ros_type,values", CASES, ids=[t for t, _ in CASES])
def test_rosbags_bytes_deserialise_to_same_values(dds_node, ros_type, values):
    cls = dds_msgs.get_message_class(ros_type)
    topic = "wire_in/" + ros_type.replace("/", "_")
    # rosbags output without padding: the DDS writer pads, the reader must still decode
    payloads = [bytes(STORE.serialize_cdr(_to_rosbags(m, ros_type), ros_type)) for m in values]
    received = _roundtrip(dds_node, cls, topic, payloads, raw_in=False)
    assert received == values


def test_raw_publish_keeps_encapsulation_options_and_zero_pads(dds_node):
    """``publish(bytes)`` is rmw_cyclonedds' ``serdata_rmw_from_serialized_message``: the
    bytes go out unchanged, zero-padded to a multiple of 4, the options field untouched
    (docs/runtime.md "Encapsulation options").  A payload with the XTypes padding count
    set, as Cyclone's own C writer produces, passes through byte for byte and decodes."""
    String = dds_msgs.get_message_class("std_msgs/msg/String")
    bare = bytes(STORE.serialize_cdr(STORE.types["std_msgs/msg/String"](data="ab"),
                                     "std_msgs/msg/String"))
    assert bare[:4] == b"\x00\x01\x00\x00" and len(bare) % 4 == 3   # 4 + 4 + "ab\0"
    cyclone_c = bare[:3] + b"\x01" + bare[4:] + b"\0"                # pad count 1 in options
    got = _roundtrip(dds_node, String, "wire/raw_options", [bare, cyclone_c], raw_in=True)
    assert got == [bare + b"\0", cyclone_c]
    decoded = _roundtrip(dds_node, String, "wire/raw_options_dec", [bare, cyclone_c],
                         raw_in=False)
    assert [m.data for m in decoded] == ["ab", "ab"]


def test_published_messages_have_options_zero(dds_node):
    """Messages are written as rmw_cyclonedds writes them: options ``00 00`` even when
    padding was added (rmw's ``put_rtps_header`` + ``serdata_rmw::resize``)."""
    String = dds_msgs.get_message_class("std_msgs/msg/String")
    msgs = [String(data="x" * k) for k in range(4)]
    got = _roundtrip(dds_node, String, "wire/options_zero", msgs, raw_in=True)
    assert {len(b) % 4 for b in got} == {0}
    assert {b[:4] for b in got} == {b"\x00\x01\x00\x00"}
    # header 4 + length 4 + k chars + NUL, then zero padding: every pad length 0..3 occurs
    pads = [len(b) - (8 + k + 1) for k, b in enumerate(got)]
    assert sorted(pads) == [0, 1, 2, 3]
    assert all(b[len(b) - p:] == b"\0" * p for b, p in zip(got, pads))
