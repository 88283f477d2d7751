"""ROS 2 message types as Cyclone DDS IDL structs (the DDS backend's message classes).

Each class is a ``@final`` :class:`cyclonedds.idl.IdlStruct` dataclass whose DDS type name is
the one rosidl generates for ROS 2 (``<pkg>::msg::dds_::<Name>_``) and whose fields have the
same names, order and IDL types as the ROS 2 Jazzy ``.msg`` definitions, so the classic CDR
(XCDR1) bytes are the ones a ROS 2 node puts on the wire (checked in
``test/test_runtime_wire.py`` against rosbags' independent Jazzy CDR serialiser).

Every class also carries

* ``__ros_type__``  the ROS type string, e.g. ``"geometry_msgs/msg/Vector3Stamped"``;
* ``__ros2msg__``   the ``ros2msg`` definition text (MCAP schema data, rosbag2 style);
* ``__type_hash__`` the REP-2011 type hash ``RIHS01_<sha256 hex>``;

taken from :mod:`fdi_monitor.runtime._typeinfo` (precomputed with rosbags, verified by a test)
so that rosbags is not needed at run time.

Construction follows rclpy: keyword arguments, every field has the ROS default
(``Vector3Stamped(header=Header(frame_id="base"), vector=Vector3(x=1.0))``).
"""


from dataclasses import dataclass, field
from types import SimpleNamespace

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, byte, float64, int32, sequence, uint8, uint32

from fdi_monitor.runtime._typeinfo import TYPE_INFO

__all__ = ["MESSAGE_TYPES", "RosByte", "get_message_class", "packages", "ros_type_of"]


def _ros(ros_type: str):
    """Class decorator: attach the ROS name, definition text and type hash to an IDL struct."""

    def wrap(cls):
        info = TYPE_INFO[ros_type]
        cls.__ros_type__ = ros_type
        cls.__ros2msg__ = info["ros2msg"]
        cls.__type_hash__ = info["hash"]
        return cls

    return wrap


def _dds(ros_type: str) -> str:
    pkg, sub, name = ros_type.split("/")
    return f"{pkg}::{sub}::dds_::{name}_"


def _zeros9() -> list:
    return [0.0] * 9


# ---------------------------------------------------------------- builtin_interfaces
@_ros("builtin_interfaces/msg/Time")
@final
@dataclass
class Time(IdlStruct, typename=_dds("builtin_interfaces/msg/Time")):
    sec: int32 = 0
    nanosec: uint32 = 0


@_ros("builtin_interfaces/msg/Duration")
@final
@dataclass
class Duration(IdlStruct, typename=_dds("builtin_interfaces/msg/Duration")):
    sec: int32 = 0
    nanosec: uint32 = 0


# ---------------------------------------------------------------- std_msgs
@_ros("std_msgs/msg/Header")
@final
@dataclass
class Header(IdlStruct, typename=_dds("std_msgs/msg/Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@_ros("std_msgs/msg/String")
@final
@dataclass
class String(IdlStruct, typename=_dds("std_msgs/msg/String")):
    data: str = ""


@_ros("std_msgs/msg/Float64")
@final
@dataclass
class Float64(IdlStruct, typename=_dds("std_msgs/msg/Float64")):
    data: float64 = 0.0


@_ros("std_msgs/msg/MultiArrayDimension")
@final
@dataclass
class MultiArrayDimension(IdlStruct, typename=_dds("std_msgs/msg/MultiArrayDimension")):
    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@_ros("std_msgs/msg/MultiArrayLayout")
@final
@dataclass
class MultiArrayLayout(IdlStruct, typename=_dds("std_msgs/msg/MultiArrayLayout")):
    dim: sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: uint32 = 0


@_ros("std_msgs/msg/Float64MultiArray")
@final
@dataclass
class Float64MultiArray(IdlStruct, typename=_dds("std_msgs/msg/Float64MultiArray")):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: sequence[float64] = field(default_factory=list)


# ---------------------------------------------------------------- geometry_msgs
@_ros("geometry_msgs/msg/Vector3")
@final
@dataclass
class Vector3(IdlStruct, typename=_dds("geometry_msgs/msg/Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@_ros("geometry_msgs/msg/Vector3Stamped")
@final
@dataclass
class Vector3Stamped(IdlStruct, typename=_dds("geometry_msgs/msg/Vector3Stamped")):
    header: Header = field(default_factory=Header)
    vector: Vector3 = field(default_factory=Vector3)


@_ros("geometry_msgs/msg/Quaternion")
@final
@dataclass
class Quaternion(IdlStruct, typename=_dds("geometry_msgs/msg/Quaternion")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0  # Quaternion.msg declares "float64 w 1" (identity rotation)


@_ros("geometry_msgs/msg/Wrench")
@final
@dataclass
class Wrench(IdlStruct, typename=_dds("geometry_msgs/msg/Wrench")):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@_ros("geometry_msgs/msg/WrenchStamped")
@final
@dataclass
class WrenchStamped(IdlStruct, typename=_dds("geometry_msgs/msg/WrenchStamped")):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


# ---------------------------------------------------------------- sensor_msgs
@_ros("sensor_msgs/msg/Imu")
@final
@dataclass
class Imu(IdlStruct, typename=_dds("sensor_msgs/msg/Imu")):
    header: Header = field(default_factory=Header)
    orientation: Quaternion = field(default_factory=Quaternion)
    orientation_covariance: array[float64, 9] = field(default_factory=_zeros9)
    angular_velocity: Vector3 = field(default_factory=Vector3)
    angular_velocity_covariance: array[float64, 9] = field(default_factory=_zeros9)
    linear_acceleration: Vector3 = field(default_factory=Vector3)
    linear_acceleration_covariance: array[float64, 9] = field(default_factory=_zeros9)


# ---------------------------------------------------------------- diagnostic_msgs
@_ros("diagnostic_msgs/msg/KeyValue")
@final
@dataclass
class KeyValue(IdlStruct, typename=_dds("diagnostic_msgs/msg/KeyValue")):
    key: str = ""
    value: str = ""


class RosByte(bytes):
    """A ROS ``byte`` value: ``bytes`` of length one, as rclpy represents it (``b'\\x02'``).

    rclpy's generated classes hold ``byte`` fields as 1-byte ``bytes`` and expose constants
    such as ``DiagnosticStatus.ERROR == b'\\x02'``.  Cyclone's Python serialiser packs a
    ``byte`` member with :mod:`struct`, which accepts any object with ``__index__``; this
    subclass provides it, so one value works for both.  It also compares equal to the int
    of the same value, so ``status.level == 2`` and ``status.level == b'\\x02'`` both hold.
    """

    __slots__ = ()

    def __new__(cls, value=0):
        if isinstance(value, RosByte):
            return value
        if isinstance(value, (bytes, bytearray)):
            if len(value) != 1:
                raise ValueError(f"a ROS byte must be one byte long, got {bytes(value)!r}")
            return super().__new__(cls, bytes(value))
        try:
            number = int(value)
        except (TypeError, ValueError):
            raise TypeError(f"a ROS byte must be bytes of length 1 or an int in [0, 255], "
                            f"got {value!r}") from None
        if not 0 <= number <= 255:
            raise ValueError(f"a ROS byte must be in [0, 255], got {number}")
        return super().__new__(cls, bytes((number,)))

    def __index__(self) -> int:
        return self[0]

    __int__ = __index__

    def __eq__(self, other) -> bool:
        if isinstance(other, int) and not isinstance(other, bool):
            return self[0] == other
        return bytes.__eq__(self, other)

    def __ne__(self, other) -> bool:
        return not self.__eq__(other)

    __hash__ = bytes.__hash__

    def __repr__(self) -> str:
        return bytes.__repr__(self)


@_ros("diagnostic_msgs/msg/DiagnosticStatus")
@final
@dataclass
class DiagnosticStatus(IdlStruct, typename=_dds("diagnostic_msgs/msg/DiagnosticStatus")):
    # ROS ``byte`` (an octet on the wire).  The attribute always holds a RosByte, whatever
    # was assigned (int, bytes or a constant), see __setattr__ below.
    level: byte = RosByte(0)
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)

    def __setattr__(self, name, value):
        if name == "level":
            value = RosByte(value)
        object.__setattr__(self, name, value)


# Level constants exactly as rclpy's generated class exposes them (class attributes set
# after the dataclass is built so that they are not taken for fields).
DiagnosticStatus.OK = RosByte(0)
DiagnosticStatus.WARN = RosByte(1)
DiagnosticStatus.ERROR = RosByte(2)
DiagnosticStatus.STALE = RosByte(3)


@_ros("diagnostic_msgs/msg/DiagnosticArray")
@final
@dataclass
class DiagnosticArray(IdlStruct, typename=_dds("diagnostic_msgs/msg/DiagnosticArray")):
    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(default_factory=list)


# ---------------------------------------------------------------- rmw_dds_common (graph)
def _gid16() -> bytes:
    return bytes(16)


@_ros("rmw_dds_common/msg/Gid")
@final
@dataclass
class Gid(IdlStruct, typename=_dds("rmw_dds_common/msg/Gid")):
    # Jazzy: ``char[16] data`` (a DDS GUID); ROS ``char`` is an unsigned octet in IDL.
    data: array[uint8, 16] = field(default_factory=_gid16)

    def __setattr__(self, name, value):
        # Cyclone decodes an octet array as ``bytes``; hold it as bytes whatever was given
        if name == "data":
            value = bytes(value)
            if len(value) != 16:
                raise ValueError(f"Gid.data: expected 16 bytes, got {len(value)}")
        object.__setattr__(self, name, value)


@_ros("rmw_dds_common/msg/NodeEntitiesInfo")
@final
@dataclass
class NodeEntitiesInfo(IdlStruct, typename=_dds("rmw_dds_common/msg/NodeEntitiesInfo")):
    node_namespace: str = ""  # string<=256 in the .msg; bounds do not change the CDR bytes
    node_name: str = ""
    reader_gid_seq: sequence[Gid] = field(default_factory=list)
    writer_gid_seq: sequence[Gid] = field(default_factory=list)


@_ros("rmw_dds_common/msg/ParticipantEntitiesInfo")
@final
@dataclass
class ParticipantEntitiesInfo(IdlStruct,
                              typename=_dds("rmw_dds_common/msg/ParticipantEntitiesInfo")):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: sequence[NodeEntitiesInfo] = field(default_factory=list)


# ---------------------------------------------------------------- rosgraph_msgs
@_ros("rosgraph_msgs/msg/Clock")
@final
@dataclass
class Clock(IdlStruct, typename=_dds("rosgraph_msgs/msg/Clock")):
    clock: Time = field(default_factory=Time)


MESSAGE_TYPES: dict = {
    cls.__ros_type__: cls
    for cls in (Time, Duration, Header, String, Float64, MultiArrayDimension, MultiArrayLayout,
                Float64MultiArray, Vector3, Vector3Stamped, Quaternion, Wrench, WrenchStamped,
                Imu, KeyValue, DiagnosticStatus, DiagnosticArray, Gid, NodeEntitiesInfo,
                ParticipantEntitiesInfo, Clock)
}


def normalize_type_name(ros_type: str) -> str:
    """``"pkg/Name"`` or ``"pkg/msg/Name"`` → ``"pkg/msg/Name"``."""
    if not isinstance(ros_type, str):
        raise TypeError(f"ros_type must be a str like 'geometry_msgs/msg/Vector3', got {ros_type!r}")
    parts = ros_type.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"ros_type {ros_type!r}: expected 'pkg/msg/Name' or 'pkg/Name'")
    return "/".join(parts)


def get_message_class(ros_type: str):
    """DDS message class for a ROS type string (``"geometry_msgs/msg/Vector3Stamped"``)."""
    name = normalize_type_name(ros_type)
    try:
        return MESSAGE_TYPES[name]
    except KeyError:
        raise KeyError(f"message type {ros_type!r} is not provided by the DDS backend; "
                       f"known: {sorted(MESSAGE_TYPES)}") from None


def ros_type_of(msg_or_cls) -> str:
    """ROS type string of a DDS message class or instance."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    try:
        return cls.__ros_type__
    except AttributeError:
        raise TypeError(f"{cls!r} is not a fdi_monitor DDS message class") from None


def packages() -> SimpleNamespace:
    """Namespace ``msgs.<pkg>.<Name>`` over :data:`MESSAGE_TYPES` (``msgs.std_msgs.Header``)."""
    pkgs: dict = {}
    for ros_type, cls in MESSAGE_TYPES.items():
        pkg, _, name = ros_type.split("/")
        pkgs.setdefault(pkg, {})[name] = cls
    ns = SimpleNamespace(**{pkg: SimpleNamespace(**members) for pkg, members in pkgs.items()})
    ns.get = get_message_class
    return ns
