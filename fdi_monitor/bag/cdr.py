"""CDR bytes: the middle layer of the bag stack.

Bags store messages as the exact CDR bytes (XCDR1 with the 4-byte RTPS encapsulation
header) that went over the wire; the recorder never re-serialises them.  A few places need
to look *into* those bytes without the runtime's message classes:

* the player and the tools read the ``std_msgs/Header`` stamp that starts every stamped
  message (:func:`header_stamp_ns`);
* the snapshot trigger reads the level of every ``DiagnosticStatus`` inside a
  ``diagnostic_msgs/msg/DiagnosticArray`` (:func:`decode_diagnostic_levels`).

Both go through the codec generated from the types' message definitions
(:mod:`fdi_monitor.bag.codec`), the one the column reader uses; full (de)serialisation of
message objects goes through ``rosbags`` (:func:`serialize`, :func:`deserialize`).
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from .codec import CodecError, FixedLayout, codec_for_type

__all__ = [
    "CdrError",
    "DiagnosticEntry",
    "decode_diagnostic_levels",
    "header_stamp_ns",
    "serialize",
    "deserialize",
]

#: Raised when CDR bytes are shorter than their content claims or are malformed.
CdrError = CodecError

_NS = 1_000_000_000


@lru_cache(maxsize=2)
def _time_layout(byte_order: str) -> FixedLayout:
    # A stamped message starts with its std_msgs/Header, whose first field is the
    # builtin_interfaces/Time stamp: the message's first bytes follow Time's layout.
    return codec_for_type("builtin_interfaces/msg/Time").layout_for_strings(
        byte_order=byte_order)


def header_stamp_ns(data: bytes | memoryview) -> int:
    """The ``header.stamp`` (ns) of a message whose first field is a ``std_msgs/Header``.

    Raises
    ------
    CdrError
        When ``data`` is shorter than a stamp or has no CDR encapsulation header.
    """
    view = memoryview(data)
    if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
        raise CdrError(f"CDR payload of {len(view)} bytes without a CDR_LE/CDR_BE "
                       f"encapsulation header")
    lay = _time_layout("<" if view[1] == 1 else ">")
    if len(view) < lay.size:
        raise CdrError(f"CDR payload of {len(view)} bytes: shorter than a header stamp")
    rec = np.frombuffer(view[:lay.size], dtype=lay.dtype)[0]
    return int(rec["sec"]) * _NS + int(rec["nanosec"])


class DiagnosticEntry(NamedTuple):
    """One ``DiagnosticStatus`` as the snapshot trigger sees it."""

    name: str
    level: int
    message: str
    hardware_id: str


def decode_diagnostic_levels(data: bytes | memoryview) -> tuple[int, list[DiagnosticEntry]]:
    """Decode a ``diagnostic_msgs/msg/DiagnosticArray`` CDR payload.

    Returns
    -------
    stamp_ns : int
        ``header.stamp`` in ns.
    statuses : list of DiagnosticEntry
        Name, level (0 OK, 1 WARN, 2 ERROR, 3 STALE), message and hardware id of each
        status (key/value pairs are skipped).

    Raises
    ------
    CdrError
        On truncated or malformed bytes.
    """
    msg = codec_for_type("diagnostic_msgs/msg/DiagnosticArray").decode(data)
    stamp = msg.header.stamp
    return stamp.sec * _NS + stamp.nanosec, [
        DiagnosticEntry(s.name, int(s.level), s.message, s.hardware_id) for s in msg.status]


def serialize(msg: Any, typename: str | None = None, typestore: Any = None) -> bytes:
    """CDR bytes of a ``rosbags`` message object (tests and tools only)."""
    from .schema import jazzy_typestore, normalize_type_name

    store = typestore if typestore is not None else jazzy_typestore()
    name = normalize_type_name(typename or msg.__msgtype__)
    return bytes(store.serialize_cdr(msg, name))


def deserialize(data: bytes | memoryview, typename: str, typestore: Any = None) -> Any:
    """Decode CDR bytes into a ``rosbags`` message object (tests and tools only)."""
    from .schema import jazzy_typestore, normalize_type_name

    store = typestore if typestore is not None else jazzy_typestore()
    return store.deserialize_cdr(bytes(data), normalize_type_name(typename))
