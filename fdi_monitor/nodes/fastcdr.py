"""Fast CDR (XCDR1, little endian) codecs for the few fixed-layout messages of the nodes.

The nodes and the replay move ~10⁴–10⁵ small messages per second of data; the generic
Cyclone DDS Python (de)serialiser costs ~12–15 µs per ``Vector3Stamped``.  These messages
are a ``std_msgs/Header`` followed by float64 only, so ``struct`` does the job in ~1 µs:

* ``geometry_msgs/msg/Vector3Stamped`` — header, vector (3 doubles);
* ``geometry_msgs/msg/WrenchStamped`` — header, wrench.force, wrench.torque (6 doubles);
* ``sensor_msgs/msg/Imu`` — header, orientation (4), orientation_covariance (9),
  angular_velocity (3), angular_velocity_covariance (9), linear_acceleration (3),
  linear_acceleration_covariance (9).

Layout (classic CDR as ROS 2 puts on the wire and rosbag2 stores): a 4-byte encapsulation
header ``00 01 00 00`` (CDR_LE), then the payload with alignment relative to its start:
``int32 sec``, ``uint32 nanosec``, ``uint32 len`` + frame_id bytes + NUL, padding to 8,
doubles.  Byte equality with the Cyclone serialiser is checked in test_nodes_core.py.
"""
from __future__ import annotations

import struct
from types import SimpleNamespace

__all__ = ["FAST_TYPES", "encode_vector3_stamped", "decode", "CdrDecodeError"]

_HDR = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iII")
_D3 = struct.Struct("<3d")

# number of float64 after the header, per type
_NDOUBLES = {"geometry_msgs/msg/Vector3Stamped": 3, "geometry_msgs/msg/WrenchStamped": 6,
             "sensor_msgs/msg/Imu": 37}
_DOUBLES = {k: struct.Struct(f"<{n}d") for k, n in _NDOUBLES.items()}
FAST_TYPES = frozenset(_NDOUBLES)


class CdrDecodeError(ValueError):
    """Bytes that are not a valid CDR message of the expected type."""


def _frame_bytes(frame: str) -> bytes:
    b = frame.encode("utf-8") + b"\x00"
    return _U32.pack(len(b)) + b


def encode_vector3_stamped(sec: int, nanosec: int, frame: str, x: float, y: float, z: float,
                           _cache: dict = {}) -> bytes:  # noqa: B006 - deliberate memo of frames
    """CDR bytes of a ``geometry_msgs/msg/Vector3Stamped`` (with encapsulation header)."""
    fb = _cache.get(frame)
    if fb is None:
        fb = _cache[frame] = _frame_block(frame)
    return _HDR + struct.pack("<iI", sec, nanosec) + fb + _D3.pack(x, y, z)


def _frame_block(frame: str) -> bytes:
    """frame_id of a header and the padding after it to the 8-aligned doubles."""
    raw = _frame_bytes(frame)
    pos = 8 + len(raw)              # payload offset after sec, nanosec, frame_id
    return raw + b"\x00" * ((-pos) % 8)


class Vector3StampedPacker:
    """:func:`encode_vector3_stamped` for one frame_id, four messages at a time (the
    observer's output vectors of one sample)."""

    def __init__(self, frame: str):
        fb = _frame_block(frame)
        self._st = struct.Struct(f"<4siI{len(fb)}s3d")
        self._fb = fb

    def pack4(self, sec: int, nanosec: int, v) -> tuple[bytes, bytes, bytes, bytes]:
        """Four messages stamped ``sec, nanosec`` of ``v[0:3], v[3:6], v[6:9], v[9:12]``."""
        pk, fb = self._st.pack, self._fb
        return (pk(_HDR, sec, nanosec, fb, v[0], v[1], v[2]), pk(_HDR, sec, nanosec, fb, v[3], v[4], v[5]),
                pk(_HDR, sec, nanosec, fb, v[6], v[7], v[8]), pk(_HDR, sec, nanosec, fb, v[9], v[10], v[11]))


def flat_selector(slen: int, n_doubles: int, idx) -> tuple[struct.Struct, tuple | None]:
    """A struct reading, from a message of :data:`FAST_TYPES` with ``n_doubles`` float64
    after a header whose frame_id length field is ``slen``, everything :func:`decode_flat`
    checks and the doubles ``idx``: ``(first two bytes, sec, nanosec, slen, frame_id bytes,
    doubles…)``, and the positions of ``idx`` in those doubles (None: in order).  Its size
    covers all the doubles, so a message too short for :func:`decode_flat` is too short for it."""
    end = 16 + slen
    pos = end + ((-(end - 4)) % 8)
    fmt = f"<2s2xiII{slen - 1}s{pos - end + 1}x"
    idx = [int(i) for i in idx]
    lo, hi = min(idx), max(idx)
    if idx == list(range(lo, hi + 1)):
        return struct.Struct(fmt + f"{8 * lo}x{hi - lo + 1}d{8 * (n_doubles - hi - 1)}x"), None
    return struct.Struct(fmt + f"{n_doubles}d"), tuple(idx)


def _vec(a, b, c):
    return SimpleNamespace(x=a, y=b, z=c)


def decode_flat(type_name: str, data: bytes | memoryview) -> tuple[int, int, str, tuple]:
    """``(sec, nanosec, frame_id, doubles)`` of one of :data:`FAST_TYPES`, the float64 fields
    after the header in message order (no namespace objects: the observer's per-message path).

    Raises :class:`CdrDecodeError` on truncated or malformed bytes (same checks and texts as
    :func:`decode`).
    """
    st = _DOUBLES.get(type_name)
    if st is None:
        raise KeyError(f"fastcdr: no fast codec for {type_name!r}; known {sorted(FAST_TYPES)}")
    n = len(data)
    if n < 16 or data[:2] != b"\x00\x01":
        raise CdrDecodeError(f"{type_name}: {n} bytes without a CDR_LE encapsulation header")
    try:
        sec, nanosec, slen = _STAMP.unpack_from(data, 4)
        end = 16 + slen
        if slen < 1 or end > n:
            raise CdrDecodeError(f"{type_name}: frame_id length {slen} exceeds the message ({n} bytes)")
        frame = bytes(data[16:end - 1]).decode("utf-8")
        pos = end + ((-(end - 4)) % 8)
        if pos + st.size > n:
            raise CdrDecodeError(f"{type_name}: {n} bytes, expected at least {pos + st.size}")
        d = st.unpack_from(data, pos)
    except struct.error as exc:
        raise CdrDecodeError(f"{type_name}: {exc}") from None
    except UnicodeDecodeError:
        raise CdrDecodeError(f"{type_name}: frame_id is not UTF-8") from None
    return sec, nanosec, frame, d


def decode(type_name: str, data: bytes | memoryview):
    """Decode one of :data:`FAST_TYPES` into a namespace with the message's field names.

    Raises :class:`CdrDecodeError` on truncated or malformed bytes.
    """
    if type_name not in _DOUBLES:
        raise KeyError(f"fastcdr: no fast codec for {type_name!r}; known {sorted(FAST_TYPES)}")
    buf = data if isinstance(data, bytes) else bytes(memoryview(data))
    sec, nanosec, frame, d = decode_flat(type_name, buf)
    return namespace_of(type_name, sec, nanosec, frame, d)


def namespace_of(type_name: str, sec: int, nanosec: int, frame: str, d: tuple):
    """The message namespace of :func:`decode` from :func:`decode_flat`'s parts."""
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=frame)
    if type_name == "geometry_msgs/msg/Vector3Stamped":
        return SimpleNamespace(header=header, vector=_vec(*d))
    if type_name == "geometry_msgs/msg/WrenchStamped":
        return SimpleNamespace(header=header, wrench=SimpleNamespace(force=_vec(*d[0:3]),
                                                                     torque=_vec(*d[3:6])))
    return SimpleNamespace(header=header,
                           orientation=SimpleNamespace(x=d[0], y=d[1], z=d[2], w=d[3]),
                           orientation_covariance=list(d[4:13]), angular_velocity=_vec(*d[13:16]),
                           angular_velocity_covariance=list(d[16:25]),
                           linear_acceleration=_vec(*d[25:28]),
                           linear_acceleration_covariance=list(d[28:37]))


__all__ += ["decode_flat", "namespace_of", "Vector3StampedPacker", "flat_selector"]


_PADS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")
_STR_CACHE: dict[str, bytes] = {}


def _string_bytes(s: str) -> bytes:
    """``uint32 length`` + UTF-8 bytes + NUL; names, keys and messages repeat, so they are
    memoised (bounded: values that change every sample are not kept once it is full)."""
    enc = _STR_CACHE.get(s)
    if enc is None:
        b = s.encode("utf-8")
        enc = _U32.pack(len(b) + 1) + b + b"\x00"
        if len(_STR_CACHE) < 4096:
            _STR_CACHE[s] = enc
    return enc


def _put_string(buf: bytearray, s: str) -> None:
    buf += _PADS[(4 - len(buf)) % 4]   # uint32 length aligned to 4 in the payload (offset 4)
    buf += _string_bytes(s)


def encode_diagnostic_array(sec: int, nanosec: int, frame: str, statuses) -> bytes:
    """CDR bytes of a ``diagnostic_msgs/msg/DiagnosticArray``.

    ``statuses``: iterable of ``(level, name, message, hardware_id, [(key, value), ...])``
    (field order of ``DiagnosticStatus``).  Several times faster than the generic
    serialiser; byte equality is tested.

    The constant parts are cached: a status's head (level, name, message, hardware_id,
    number of values) and each key with its alignment padding, per position modulo 4; only
    the value strings are encoded per call, and the position is tracked modulo 4 instead of
    padding a growing buffer.
    """
    sb = _string_bytes
    fenc = sb(frame)
    m = len(fenc) & 3                     # payload offset of frame_id is 8 (aligned)
    statuses = list(statuses)
    parts = [_HDR, _SECNS.pack(sec, nanosec), fenc, _PADS[-m & 3], _U32.pack(len(statuses))]
    m = 0
    heads, keys = _HEAD_CACHE, _KEY_CACHE
    for level, name, message, hardware_id, values in statuses:
        hk = (m, level, name, message, hardware_id, len(values))
        head = heads.get(hk)
        if head is None:
            head = _head_bytes(*hk)
            if len(heads) < 1024:
                heads[hk] = head
        parts.append(head)
        m = 0                             # the head ends with the aligned uint32 count
        for k, v in values:
            kv = keys.get(k)
            if kv is None:
                kv = _key_variants(k)
                if len(keys) < 1024:
                    keys[k] = kv
            e = sb(v)
            parts.append(kv[m])
            parts.append(e)
            m = len(e) & 3
    return b"".join(parts)


_SECNS = struct.Struct("<iI")
_HEAD_CACHE: dict[tuple, bytes] = {}
_KEY_CACHE: dict[str, tuple[bytes, bytes, bytes, bytes]] = {}


def _head_bytes(m: int, level: int, name: str, message: str, hardware_id: str, n: int) -> bytes:
    """level octet at position ≡ m (mod 4), then the three strings and the values count."""
    buf = bytearray(_PADS[m])             # placeholder so that alignment is computed on len
    buf.append(int(level) & 0xFF)
    for text in (name, message, hardware_id):
        buf += _PADS[(4 - len(buf)) % 4]
        buf += _string_bytes(text)
    buf += _PADS[(4 - len(buf)) % 4]
    buf += _U32.pack(n)
    return bytes(buf[m:])


def _key_variants(key: str) -> tuple[bytes, bytes, bytes, bytes]:
    """For each position modulo 4 before the key: padding + key + padding to the value."""
    e = _string_bytes(key)
    tail = _PADS[-len(e) & 3]
    return tuple(_PADS[-m & 3] + e + tail for m in range(4))


__all__.append("encode_diagnostic_array")


class StatusArrayEncoder:
    """``DiagnosticArray`` CDR for a fixed set of statuses whose values end in a shared block.

    The observer publishes, per sample, one status per channel: a name and hardware id that
    never change, a level and message from a handful of possibilities, a few values of its
    own, and the same bookkeeping counters at the end of every status.  This encoder caches
    everything constant (heads per level/message, each key string with its padding) and
    encodes the shared counters once per array, so that only the numbers are encoded per
    call.  Output: the bytes :func:`encode_diagnostic_array` gives for the same statuses
    (tested byte for byte), i.e. what the generic serialiser writes.

    Parameters
    ----------
    names : sequence of str
        Status ``name`` per row (the row order of :meth:`encode`).
    hardware_id : str
        ``hardware_id`` of every status.
    """

    def __init__(self, names, hardware_id: str):
        self.names = tuple(names)
        self.hardware_id = str(hardware_id)
        self._heads: dict[tuple, bytes] = {}
        self._keys: dict[tuple, tuple] = {}

    def _aligned_keys(self, keys: tuple) -> tuple:
        kb = self._keys.get(keys)
        if kb is None:
            # a key always starts 4-aligned here (every value before it is padded), so the
            # aligned variant of each key is the one needed (string + padding to the value)
            kb = tuple(_key_variants(k)[0] for k in keys)
            if len(self._keys) < 256:
                self._keys[keys] = kb
        return kb

    def encode(self, sec: int, nanosec: int, rows, shared_keys: tuple, shared_texts) -> bytes:
        """``rows``: per status ``(level, message, keys, texts)`` (keys a tuple of str, texts
        the value strings as UTF-8 bytes); every status's values are its own followed by
        ``shared_keys`` / ``shared_texts`` (may be empty)."""
        lengths, nulpad = _LENGTHS, _NUL_PAD
        # Every value is padded to 4 except the very last of a status: what follows it is
        # the next status's level octet (alignment 1) or the end of the message.
        block = []
        for kb, b in zip(self._aligned_keys(shared_keys), shared_texts):
            n = len(b)
            block += (kb, lengths[n] if n < 256 else _U32.pack(n + 1), b, nulpad[n & 3])
        block_end = 0
        if block:
            b = block[-2]
            block[-1] = b"\x00"
            block_end = (len(b) + 1) & 3
        block_bytes = b"".join(block)
        parts = [_HDR, _SECNS.pack(sec, nanosec), _EMPTY_FRAME, _U32.pack(len(rows))]
        m = 0
        heads, names, hw = self._heads, self.names, self.hardware_id
        for j, (level, message, keys, texts) in enumerate(rows):
            n = len(keys) + len(shared_keys)
            hk = (m, j, level, message, n)
            head = heads.get(hk)
            if head is None:
                head = _head_bytes(m, level, names[j], message, hw, n)
                if len(heads) < 1024:
                    heads[hk] = head
            parts.append(head)
            m = 0                             # the head ends with the aligned uint32 count
            for kb, b in zip(self._aligned_keys(keys), texts):
                n = len(b)
                parts += (kb, lengths[n] if n < 256 else _U32.pack(n + 1), b, nulpad[n & 3])
            if block:
                parts.append(block_bytes)
                m = block_end
            elif keys:
                parts[-1] = b"\x00"
                m = (len(parts[-2]) + 1) & 3
        return b"".join(parts)


    def row_plan(self, rows, n_shared: int) -> tuple:
        """The constant parts of :meth:`encode` for rows whose leading values vary and whose
        other values are fixed, for :meth:`encode_plan`.

        ``rows``: per status ``(level, message, keys, n_var, fixed_texts)``: the first
        ``n_var`` keys take per-call texts, the others ``fixed_texts`` (UTF-8 bytes);
        ``n_shared`` (≥ 1) shared values follow every status's own values."""
        if n_shared < 1:
            raise ValueError("row_plan: the rows must end in a shared block (n_shared >= 1)")
        plan = []
        for j, (level, message, keys, n_var, fixed) in enumerate(rows):
            n = len(keys) + n_shared
            heads = []
            for m in range(4):
                hk = (m, j, level, message, n)
                head = self._heads.get(hk)
                if head is None:
                    head = _head_bytes(m, level, self.names[j], message, self.hardware_id, n)
                    if len(self._heads) < 1024:
                        self._heads[hk] = head
                heads.append(head)
            kb = self._aligned_keys(tuple(keys))
            # every own value is followed by another value (the shared block): padded to 4
            tail = b"".join(kb[n_var + i] + _U32.pack(len(b) + 1) + b + _NUL_PAD[len(b) & 3]
                            for i, b in enumerate(fixed))
            plan.append((tuple(heads), kb[:n_var], tail))
        return tuple(plan)

    def shared_block(self, shared_keys: tuple, shared_texts) -> tuple[bytes, int]:
        """``(bytes, m)``: the shared values as :meth:`encode` appends them to every status,
        and the position modulo 4 after them (:meth:`encode_plan`'s ``block``)."""
        lengths, nulpad = _LENGTHS, _NUL_PAD
        block = []
        for kb, b in zip(self._aligned_keys(shared_keys), shared_texts):
            n = len(b)
            block += (kb, lengths[n] if n < 256 else _U32.pack(n + 1), b, nulpad[n & 3])
        b = block[-2]
        block[-1] = b"\x00"
        return b"".join(block), (len(b) + 1) & 3

    def encode_plan(self, sec: int, nanosec: int, plan: tuple, texts, block: bytes, block_end: int) -> bytes:
        """:meth:`encode` of the rows of ``plan`` (:meth:`row_plan`) with the variable texts
        ``texts`` (all rows' in row order) and the shared ``block`` (:meth:`shared_block`):
        the same bytes, with only the variable values encoded per call."""
        lengths, nulpad = _LENGTHS, _NUL_PAD
        parts = [_HDR, _SECNS.pack(sec, nanosec), _EMPTY_FRAME, _U32.pack(len(plan))]
        m = 0
        i = 0
        for heads, kbs, tail in plan:
            parts.append(heads[m])
            for kb in kbs:
                b = texts[i]
                i += 1
                n = len(b)
                parts += (kb, lengths[n] if n < 256 else _U32.pack(n + 1), b, nulpad[n & 3])
            parts.append(tail)
            parts.append(block)
            m = block_end
        return b"".join(parts)


# a string's NUL and the padding after it to 4, by its byte length modulo 4 (the length
# field is 4 bytes, so only the text length decides); the length field of short strings
_NUL_PAD = (b"\x00" * 4, b"\x00" * 3, b"\x00" * 2, b"\x00")
_LENGTHS = tuple(_U32.pack(n + 1) for n in range(256))


# frame_id "" (uint32 1, NUL) at payload offset 8, then padding to the aligned status count
_EMPTY_FRAME = _U32.pack(1) + b"\x00" + _PADS[3]

__all__.append("StatusArrayEncoder")
