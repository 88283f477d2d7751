"""CDR bytes: the middle layer of the bag stack.

Bags store messages as the exact CDR bytes (XCDR1 with the 4-byte RTPS encapsulation
header) that went over the wire; the recorder never re-serialises them.  A few places need
to look *into* those bytes without the runtime's message classes:

* the snapshot trigger reads the level of every ``DiagnosticStatus`` inside a
  ``diagnostic_msgs/msg/DiagnosticArray`` (:func:`decode_diagnostic_levels`);
* the player and the tools read the ``std_msgs/Header`` stamp that starts every stamped
  message (:func:`header_stamp_ns`).

Both are small hand-written decoders of the OMG CDR rules (alignment relative to the end
of the encapsulation header, strings as uint32 length including the NUL, sequences as a
uint32 count).  Full (de)serialisation for tests goes through ``rosbags``
(:func:`serialize`, :func:`deserialize`).
"""
from __future__ import annotations

import struct
from typing import Any, NamedTuple

__all__ = [
    "CdrError",
    "CdrReader",
    "DiagnosticEntry",
    "decode_diagnostic_levels",
    "header_stamp_ns",
    "serialize",
    "deserialize",
]

# Encapsulation identifiers (RTPS 9.4.2.12): CDR_BE / CDR_LE (XCDR1); PL_CDR variants are
# not used by ROS 2 message payloads.
_ENCAPS = {b"\x00\x00": ">", b"\x00\x01": "<"}


class CdrError(ValueError):
    """Raised when CDR bytes are shorter than their content claims or are malformed."""


class CdrReader:
    """Sequential reader over one CDR payload (encapsulation header included)."""

    __slots__ = ("buf", "pos", "end", "fmt")

    def __init__(self, data: bytes | memoryview):
        buf = memoryview(data)
        if len(buf) < 4:
            raise CdrError(f"CDR payload of {len(buf)} bytes: shorter than the 4-byte "
                           f"encapsulation header")
        fmt = _ENCAPS.get(bytes(buf[:2]))
        if fmt is None:
            raise CdrError(f"CDR encapsulation {bytes(buf[:2]).hex()}: expected 0000 (CDR_BE) "
                           f"or 0001 (CDR_LE)")
        self.buf = buf[4:]
        self.pos = 0
        self.end = len(self.buf)
        self.fmt = fmt

    def _align(self, size: int) -> None:
        self.pos += (-self.pos) % size

    def _take(self, size: int) -> memoryview:
        if self.pos + size > self.end:
            raise CdrError(f"CDR payload truncated: need {size} bytes at offset {self.pos}, "
                           f"{self.end - self.pos} left")
        view = self.buf[self.pos:self.pos + size]
        self.pos += size
        return view

    def scalar(self, code: str) -> Any:
        size = struct.calcsize(code)
        self._align(size)
        return struct.unpack(self.fmt + code, self._take(size))[0]

    def uint8(self) -> int:
        return self._take(1)[0]

    def int32(self) -> int:
        return self.scalar("i")

    def uint32(self) -> int:
        return self.scalar("I")

    def string(self) -> str:
        n = self.uint32()
        if n == 0:  # some writers emit length 0 for the empty string
            return ""
        raw = bytes(self._take(n))
        if raw[-1:] != b"\x00":
            raise CdrError(f"CDR string at offset {self.pos - n} is not NUL-terminated")
        return raw[:-1].decode("utf-8", errors="replace")

    def sequence_length(self, min_element_size: int = 1) -> int:
        n = self.uint32()
        # A count larger than the bytes left cannot be right: refuse before looping.
        if n * min_element_size > self.end - self.pos:
            raise CdrError(f"CDR sequence of {n} elements does not fit in the "
                           f"{self.end - self.pos} bytes left")
        return n


def header_stamp_ns(data: bytes | memoryview) -> int:
    """The ``header.stamp`` (ns) of a message whose first field is a ``std_msgs/Header``."""
    r = CdrReader(data)
    sec = r.int32()
    nanosec = r.uint32()
    return sec * 1_000_000_000 + nanosec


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
    r = CdrReader(data)
    sec = r.int32()
    nanosec = r.uint32()
    r.string()  # frame_id
    out: list[DiagnosticEntry] = []
    for _ in range(r.sequence_length(17)):  # level + 4 string lengths at least
        level = r.uint8()
        name = r.string()
        message = r.string()
        hardware_id = r.string()
        for _ in range(r.sequence_length(8)):
            r.string()
            r.string()
        out.append(DiagnosticEntry(name, level, message, hardware_id))
    return sec * 1_000_000_000 + nanosec, out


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
