"""The per-period messages as CDR bytes: sensor_msgs/JointState, rosgraph_msgs/Clock, std_msgs/Float64
and the fields of nav_msgs/Odometry the energy monitor reads.

rclpy turns every message it takes or publishes into a Python message object and back (JointState:
its names, three arrays, a nested header). In a two-process ping-pong that conversion is about half the
CPU of a round trip (benchmarks/pingpong.py with and without --raw), so the simulator, the
controller, the energy monitor and the launcher subscribe raw and publish bytes, which these
functions read and write. The wire is unchanged: any ROS 2 node, recorder or bag reader sees
ordinary messages.

The format is OMG XCDR1 plain CDR as Fast DDS writes it (checked byte for byte against its bytes in
test_cdr, and live in test_simulator_node): a 4-byte encapsulation header (00 01 = little endian, 00 00 = big),
then the fields, each aligned to its own size counted from the end of that header; a sequence is a
uint32 count and its elements, an empty double sequence has no alignment padding, a string is a
uint32 length including the terminating NUL. Nothing here imports rclpy (the encoders use the
generated message classes' type descriptions only).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from snake_sim.arrays import Floats

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
ENCAPSULATION_BE = b"\x00\x00\x00\x00"
_HEADER = 4  # bytes of encapsulation before the aligned payload
_NS = 1_000_000_000
JOINT_STATE_ARRAYS = ("position", "velocity", "effort")
_STAMP_LE = struct.Struct("<iI")


class CdrError(ValueError):
    """Bytes that are not the message they should be; the text says where and why."""


@dataclass(frozen=True)
class JointStateData:
    """A decoded sensor_msgs/JointState: the stamp in ns, names, and native float64 arrays."""

    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]


def _pad(offset: int, size: int) -> int:
    """Bytes of padding before a field of ``size`` bytes at payload ``offset``."""
    return -offset % size


def _encode_string(text: str) -> bytes:
    """A CDR string at a 4-aligned offset; the padding after it belongs to the next field."""
    raw = text.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw


def _encode_strings(texts: Sequence[str]) -> bytes:
    """A CDR string sequence at a 4-aligned offset."""
    out = bytearray(struct.pack("<I", len(texts)))
    for text in texts:
        out += b"\x00" * _pad(len(out), 4)
        out += _encode_string(text)
    return bytes(out)


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    sec, nanosec = divmod(int(stamp_ns), _NS)
    if not -2**31 <= sec < 2**31:
        raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return sec, nanosec


class JointStateEncoder:
    """Little-endian JointState bytes for fixed names, frame and array lengths: laid out once (a
    :class:`MessageTemplate`), and each :meth:`encode` writes the stamp and the values into it (no Python
    loop per element)."""

    def __init__(self, names: Sequence[str], position: int, velocity: int, effort: int, frame_id: str = "") -> None:
        from sensor_msgs.msg import JointState  # costly: ROS

        self.lengths = {"position": position, "velocity": velocity, "effort": effort}
        for field, count in self.lengths.items():
            if count < 0:
                raise ValueError(f"{field} length must be >= 0, got {count}")
        msg = JointState(name=list(names), **{field: [0.0] * count for field, count in self.lengths.items()})
        msg.header.frame_id = frame_id
        self._template = MessageTemplate(msg)
        self._stamp = self._template.stamp_offset("header.stamp")
        self._views = {}  # field -> its values inside the template (a sequence's doubles are contiguous)
        for field, count in self.lengths.items():
            if count:
                start = self._template.index(f"{field}[0]")
                self._views[field] = self._template.doubles[start:start + count]

    def encode(self, stamp_ns: int, position: Floats = (), velocity: Floats = (),
               effort: Floats = ()) -> bytes:
        """The message bytes; each array must have the length given at construction (ValueError)."""
        values = {"position": position, "velocity": velocity, "effort": effort}
        for field, count in self.lengths.items():
            if len(values[field]) != count:  # len, not np.size: a third of this call's time at 1 kHz
                raise ValueError(f"{field} needs {count} values, got {len(values[field])}")
        self._template.set_stamp(self._stamp, stamp_ns)
        for field, view in self._views.items():
            view[:] = values[field]
        return self._template.encode()


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock bytes."""
    return ENCAPSULATION_LE + struct.pack("<iI", *_split_stamp(stamp_ns))


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64 bytes."""
    return ENCAPSULATION_LE + struct.pack("<d", value)


def decode_float64(data: bytes) -> float:
    """std_msgs/Float64 bytes -> its value."""
    return float(_Reader(data).float64_array(1, "data")[0])


def decode_header_stamp(data: bytes) -> int:
    """The header stamp (ns) of any message whose first field is a std_msgs/Header (PoseStamped, ...)."""
    return _Reader(data).stamp("header.stamp")


class _Reader:
    """Bounds-checked reads from CDR bytes; every failure is a CdrError naming the field."""

    def __init__(self, data: bytes) -> None:
        if len(data) < _HEADER:
            raise CdrError(f"{len(data)} bytes: shorter than the CDR encapsulation header")
        head = bytes(data[:2])
        if head == ENCAPSULATION_LE[:2]:
            self.order = "<"
        elif head == ENCAPSULATION_BE[:2]:
            self.order = ">"
        else:
            raise CdrError(f"encapsulation {head.hex()} is not plain CDR (0001 or 0000)")
        self.data, self.offset = data, _HEADER

    def _take(self, size: int, align: int, what: str) -> int:
        start = self.offset + _pad(self.offset - _HEADER, align)
        if start + size > len(self.data):
            raise CdrError(f"{what}: needs {size} bytes at {start}, the message has {len(self.data)}")
        self.offset = start + size
        return start

    def uint32(self, what: str) -> int:
        return struct.unpack_from(self.order + "I", self.data, self._take(4, 4, what))[0]

    def int32(self, what: str) -> int:
        return struct.unpack_from(self.order + "i", self.data, self._take(4, 4, what))[0]

    def stamp(self, what: str) -> int:
        """A builtin_interfaces/Time, in ns."""
        sec = self.int32(what + ".sec")
        return sec * _NS + self.uint32(what + ".nanosec")

    def string(self, what: str) -> str:
        size = self.uint32(what)
        start = self._take(size, 1, what)
        if size == 0 or self.data[start + size - 1] != 0:
            raise CdrError(f"{what}: a string without its terminating NUL")
        try:
            return bytes(self.data[start:start + size - 1]).decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"{what}: not UTF-8 ({exc.reason})") from None

    def float64s_span(self, what: str) -> tuple[int, int]:
        """A double sequence (its count, then the values; no alignment when it is empty), skipped:
        (offset of its values, count)."""
        count = self.uint32(what)
        return (self._take(8 * count, 8, what) if count else self.offset), count

    def float64_array(self, count: int, what: str) -> NDArray[np.float64]:
        """A fixed-size double[count] (no count on the wire)."""
        start = self._take(8 * count, 8, what)
        # A copy: native, aligned and writable, whatever the buffer (numba and numpy want all three).
        return np.frombuffer(self.data, self.order + "f8", count, start).astype(np.float64)

    def skip_names(self, block: bytes) -> bool:
        """Whether ``block`` (an encoded name sequence) comes next; if so, skip it."""
        start = self.offset + _pad(self.offset - _HEADER, 4)
        if self.data[start:start + len(block)] != block:
            return False
        self.offset = start + len(block)
        return True


class JointStateDecoder:
    """sensor_msgs/JointState bytes -> :class:`JointStateData`. With ``expected_names`` the usual name list
    (the robot's joints, little endian) is recognised in one comparison instead of parsed string by string,
    and the layout of the last such message is kept: a message of the same length whose bytes outside the
    stamp and the values are the same (frame, names, counts, padding) is read at those offsets directly,
    a third of the time (the same result: everything checked is in the bytes compared)."""

    def __init__(self, expected_names: Sequence[str] = ()) -> None:
        self.expected = tuple(expected_names)
        self._block = _encode_strings(self.expected) if self.expected else None
        self._layout: _JointStateLayout | None = None

    def __call__(self, data: bytes) -> JointStateData:
        """A JointState's bytes decoded (the known layout without parsing when it matches)."""
        known = self._layout
        if known is not None and len(data) == known.size and all(data[a:b] == same for a, b, same in known.fixed):
            sec, nanosec = _STAMP_LE.unpack_from(data, _HEADER)
            position, velocity, effort = _doubles(data, "<", known.spans)
            return JointStateData(stamp_ns=sec * _NS + nanosec, frame_id=known.frame_id, name=self.expected,
                                  position=position, velocity=velocity, effort=effort)
        r = _Reader(data)
        stamp_ns = r.stamp("header.stamp")
        frame_id = r.string("header.frame_id")
        if self._block is not None and r.order == "<" and r.skip_names(self._block):
            names = self.expected
        else:
            count = r.uint32("name")
            if 4 * count > len(data):
                raise CdrError(f"name: {count} strings cannot fit in {len(data)} bytes")
            names = tuple(r.string(f"name[{i}]") for i in range(count))
        # Bytes after the last field are ignored, as rclpy's own deserializer does (its serialize_message
        # leaves 8 there after an empty array).
        spans = [r.float64s_span(field) for field in JOINT_STATE_ARRAYS]
        position, velocity, effort = _doubles(data, r.order, spans)
        if names is self.expected and r.order == "<":
            ends = [_HEADER + 8] + [start + 8 * count for start, count in spans]
            self._layout = _JointStateLayout(
                size=len(data), frame_id=frame_id, spans=tuple(spans),
                fixed=((0, _HEADER, bytes(data[:_HEADER])),
                       *((a, b, bytes(data[a:b])) for a, (b, _) in zip(ends, spans, strict=False))))
        return JointStateData(stamp_ns=stamp_ns, frame_id=frame_id, name=names,
                              position=position, velocity=velocity, effort=effort)


def _doubles(data: bytes, order: str, spans) -> list[NDArray[np.float64]]:
    """The double arrays at (offset, count) ``spans``, each a native, aligned, writable copy."""
    return [np.frombuffer(data, order + "f8", count, start).astype(np.float64) for start, count in spans]


@dataclass(frozen=True)
class _JointStateLayout:
    """Where a JointState's stamp and values sit, and the bytes around them (offset, end, bytes)."""

    size: int
    frame_id: str
    spans: tuple[tuple[int, int], ...]  # (offset, count) of position, velocity, effort
    fixed: tuple[tuple[int, int, bytes], ...]


def decode_joint_state(data: bytes) -> JointStateData:
    """One JointState's bytes, whatever its names (:class:`JointStateDecoder` for the hot path)."""
    return JointStateDecoder()(data)


@dataclass(frozen=True)
class OdometryData:
    """What a nav_msgs/Odometry says of the motion (the covariances are checked for length, not kept)."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position: NDArray[np.float64]  # x, y, z
    orientation: NDArray[np.float64]  # quaternion x, y, z, w
    linear: NDArray[np.float64]  # twist, in child_frame_id
    angular: NDArray[np.float64]


def decode_odometry(data: bytes) -> OdometryData:
    """nav_msgs/Odometry bytes -> :class:`OdometryData`; CdrError if they cannot be one."""
    r = _Reader(data)
    stamp_ns = r.stamp("header.stamp")
    frame_id = r.string("header.frame_id")
    child_frame_id = r.string("child_frame_id")
    pose = r.float64_array(7, "pose.pose")
    r.float64_array(36, "pose.covariance")
    twist = r.float64_array(6, "twist.twist")
    r.float64_array(36, "twist.covariance")
    return OdometryData(stamp_ns=stamp_ns, frame_id=frame_id, child_frame_id=child_frame_id,
                        position=pose[:3], orientation=pose[3:], linear=twist[:3], angular=twist[3:])


_BASIC = {"boolean": "?", "octet": "B", "char": "B", "uint8": "B", "int8": "b", "uint16": "H", "int16": "h",
          "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q", "float": "f", "double": "d"}


class MessageTemplate:
    """The CDR bytes of one ROS message whose strings and sequence lengths stay fixed, with its double
    fields writable in place by path ("pose.position.x", "poses[3].orientation.w"). Built from a
    generated rclpy message through its type description (``SLOT_TYPES``), so it serves any message type;
    for the decimated body messages, whose numbers change and whose layout does not."""

    def __init__(self, msg) -> None:
        self.buffer = bytearray(ENCAPSULATION_LE)
        self._leaves: dict[str, tuple[int, str]] = {}  # path -> (offset in the buffer, struct format)
        self._write_message(msg, "")
        # Every double sits at a payload offset that is a multiple of 8, so one view covers them all.
        self.doubles = np.frombuffer(self.buffer, "<f8", (len(self.buffer) - _HEADER) // 8, _HEADER)

    def _align(self, size: int) -> None:
        self.buffer += b"\x00" * _pad(len(self.buffer) - _HEADER, size)

    def _write_message(self, msg, prefix: str) -> None:
        for name, slot in zip(msg.get_fields_and_field_types(), type(msg).SLOT_TYPES, strict=True):
            self._write_value(getattr(msg, name), slot, prefix + name)

    def _write_value(self, value, slot, path: str) -> None:
        from rosidl_parser import definition as d  # costly: rosidl

        if isinstance(slot, d.BasicType):
            fmt = _BASIC.get(slot.typename)
            if fmt is None:
                raise TypeError(f"{path}: CDR of {slot.typename} is not written here")
            size = struct.calcsize(fmt)
            self._align(size)
            self._leaves[path] = (len(self.buffer), fmt)
            self.buffer += struct.pack("<" + fmt, ord(value) if isinstance(value, bytes | str) else value)
        elif isinstance(slot, d.AbstractString) and not isinstance(slot, d.AbstractWString):
            self._align(4)
            self.buffer += _encode_string(value)
        elif isinstance(slot, d.NamespacedType):
            self._write_message(value, path + ".")
        elif isinstance(slot, d.Array | d.AbstractSequence):
            if isinstance(slot, d.AbstractSequence):
                self._align(4)
                self.buffer += struct.pack("<I", len(value))
            for i, item in enumerate(value):
                self._write_value(item, slot.value_type, f"{path}[{i}]")
        else:
            raise TypeError(f"{path}: CDR of {type(slot).__name__} is not written here")

    def index(self, path: str) -> int:
        """Where the double field ``path`` is in :attr:`doubles`."""
        offset, fmt = self._leaves[path]
        if fmt != "d":
            raise TypeError(f"{path} is not a double")
        return (offset - _HEADER) // 8

    def stamp_offset(self, path: str) -> int:
        """Byte offset of the builtin_interfaces/Time at ``path`` (for :meth:`set_stamp`)."""
        offset, fmt = self._leaves[path + ".sec"]
        if fmt != "i" or self._leaves[path + ".nanosec"] != (offset + 4, "I"):
            raise TypeError(f"{path} is not a builtin_interfaces/Time")
        return offset

    def set_stamp(self, offset: int, stamp_ns: int) -> None:
        """Write a stamp into the template at ``offset``."""
        struct.pack_into("<iI", self.buffer, offset, *_split_stamp(stamp_ns))

    def encode(self) -> bytes:
        """The message's bytes."""
        return bytes(self.buffer)
