"""The wire codec of the 1 kHz messages, with nothing behind it but `struct`: CDR as rclpy
serializes it, the serialized sensor_msgs/JointState reader the controller and the driver take
their inputs with, and the serialized templates they rewrite in place to send, JointState's
written here. (Reading bags, the other templates and message types: cdam_control.bag, which
uses rosbags.)"""

from __future__ import annotations

import struct
from collections.abc import Sequence

NS = 1_000_000_000
MAX_JOINT_NAMES = 64  # a JointState naming more is refused before its names are read
# The bound of every node's `max_stamp_lead` [s]: a message stamped further ahead of the clock is
# refused, so one accepted early stamp never outlasts the watchdogs (a safety rule: not raisable).
MAX_STAMP_LEAD = 0.2


def stamp_value(sec: int, nanosec: int) -> int:
    """A received builtin_interfaces/Time as ns; a non-normalised one (nanosec ≥ 1e9, which an
    ordinary message can carry) raises ValueError: written back it would not fit an int32."""
    if nanosec >= NS:
        raise ValueError(f"stamp not normalised: nanosec {nanosec} ≥ 1e9 (sec {sec})")
    return sec * NS + nanosec


class Cdr:
    """A reader of little- or big-endian CDR: each read aligns as CDR does and moves on."""

    __slots__ = ("buf", "end", "pos")

    def __init__(self, raw: bytes | memoryview) -> None:
        self.buf = bytes(raw)
        if len(self.buf) < 4 or self.buf[0] != 0 or self.buf[1] not in (0, 1):
            raise ValueError("not a CDR payload")
        self.end = "<" if self.buf[1] == 1 else ">"
        self.pos = 4

    def align(self, n: int) -> None:
        """Skip to the next multiple of `n` bytes after the 4-byte encapsulation header."""
        self.pos += (-(self.pos - 4)) % n

    def u32(self) -> int:
        """Read an unsigned 32-bit integer."""
        self.align(4)
        (v,) = struct.unpack_from(self.end + "I", self.buf, self.pos)
        self.pos += 4
        return v

    def i32(self) -> int:
        """Read a signed 32-bit integer."""
        self.align(4)
        (v,) = struct.unpack_from(self.end + "i", self.buf, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        """Read a CDR string (its length, with the NUL, then the bytes)."""
        n = self.u32()
        s = self.buf[self.pos : self.pos + n - 1].decode()
        self.pos += n
        return s

    def strings(self) -> list[str]:
        """Read a sequence of strings."""
        return [self.string() for _ in range(self.u32())]

    def stamp(self) -> int:
        """Read a std_msgs/Header (stamp, frame_id) and return the stamp in nanoseconds."""
        sec = self.i32()
        nsec = self.u32()
        self.string()  # frame_id
        return stamp_value(sec, nsec)


# --- 1 kHz messages without message objects ------------------------------------------------
# rclpy converts a message object to C and back on every publish and take (~5–12 µs a message
# hot, three to five times that on a CPU whose caches the other processes of the loop took).
# The loop's messages keep one layout, so a serialized template is rewritten in place to send,
# and a received message that shares the last one's layout is read at its offsets.


class Template:
    """A serialized message whose stamp (bytes 4–12: a Header first) and double arrays at
    `arrays` ((offset, count) each) are rewritten for each message sent."""

    __slots__ = ("_raw", "arrays", "stamped")

    def __init__(self, raw: bytes, arrays: Sequence[tuple[int, int]], stamped: bool = True) -> None:
        if raw[:4] != b"\x00\x01\x00\x00":
            raise ValueError("a template must be little-endian CDR")
        self._raw = bytes(raw)
        self.arrays = tuple(arrays)
        self.stamped = stamped

    def fill(self, stamp_ns: int, *values: Sequence[float]) -> bytes:
        """The message with this stamp and these arrays (each of the template's length)."""
        buf = bytearray(self._raw)
        if self.stamped:
            sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
            struct.pack_into("<iI", buf, 4, sec, nsec)
        for (off, n), v in zip(self.arrays, values, strict=True):
            if len(v) != n:
                raise ValueError(f"template array at {off}: {len(v)} values for {n}")
            struct.pack_into(f"<{n}d", buf, off, *v)
        return bytes(buf)


def joint_state_template(names: Sequence[str], n_position: int, n_velocity: int, n_effort: int) -> Template:
    """A Template of sensor_msgs/JointState with these `names` and array sizes, the non-empty
    arrays filled in order, written as little-endian CDR field by field (an empty frame_id), so
    that it ends where its CDR does. rclpy's `serialize_message` can run past that: it sizes the
    buffer by rmw_fastrtps's estimate, which pads an empty array of doubles and leaves the padding
    unwritten, and a strict reader (rosbags) refuses such a message ("CDR message size mismatch")."""
    buf = bytearray(b"\x00\x01\x00\x00")

    def align(n: int) -> None:
        buf.extend(bytes((-(len(buf) - 4)) % n))

    def u32(v: int) -> None:
        align(4)
        buf.extend(struct.pack("<I", v))

    def string(text: str) -> None:
        data = text.encode()
        u32(len(data) + 1)
        buf.extend(data + b"\x00")

    buf.extend(struct.pack("<iI", 0, 0))  # the stamp, rewritten by `fill`
    string("")  # frame_id
    u32(len(names))
    for name in names:
        string(name)
    arrays = []
    for n in (n_position, n_velocity, n_effort):
        if n < 0:
            raise ValueError(f"an array of {n} values")
        u32(n)
        if n:
            align(8)
            arrays.append((len(buf), n))
            buf.extend(bytes(8 * n))
    return Template(bytes(buf), arrays)


class JointStateReader:
    """Stamp, names and one array (`field`: position, velocity or effort) of serialized
    sensor_msgs/JointState messages. A message is parsed field by field the first time its
    layout is seen; the next ones with the same bytes outside the stamp and the arrays (frame_id,
    names, counts) are read at its offsets. Anything that is not a JointState raises ValueError."""

    FIELDS = ("position", "velocity", "effort")
    __slots__ = ("_field", "_fixed", "_names", "_pos", "_size")

    def __init__(self, field: str = "position") -> None:
        if field not in self.FIELDS:
            raise ValueError(f"field: '{field}' is not one of {', '.join(self.FIELDS)}")
        self._field = self.FIELDS.index(field)
        self._size = -1
        self._fixed: tuple[tuple[int, int, bytes], ...] = ()
        self._names: list[str] = []
        self._pos = (0, 0)

    def read(self, raw: bytes) -> tuple[int, list[str], tuple[float, ...]]:
        """(stamp [ns], names, values) of one serialised JointState: a message laid out as the last
        one is read in place, any other is parsed."""
        if len(raw) == self._size and all(raw[a:b] == part for a, b, part in self._fixed):
            off, n = self._pos
            return stamp_value(*struct.unpack_from("<iI", raw, 4)), self._names, struct.unpack_from(f"<{n}d", raw, off)
        return self._parse(raw)

    def _parse(self, raw: bytes) -> tuple[int, list[str], tuple[float, ...]]:
        """Stamp, names and values of a message parsed field by field."""
        spans = [(0, 4)]  # the bytes that carry meaning besides stamp and arrays (not padding)
        try:
            c = Cdr(raw)
            stamp = c.stamp()
            spans.append((12, c.pos))  # frame_id
            c.align(4)
            spans.append((c.pos, c.pos + 4))
            names = []
            count = c.u32()
            if count > MAX_JOINT_NAMES:  # refused before parsing: the parse time grows with it
                raise ValueError(f"{count:,} joint names; at most {MAX_JOINT_NAMES}")
            for _ in range(count):
                c.align(4)
                at = c.pos
                names.append(c.string())
                spans.append((at, c.pos))
            arrays = []
            for _ in range(3):
                c.align(4)
                spans.append((c.pos, c.pos + 4))
                n = c.u32()
                if n:
                    c.align(8)
                if c.pos + 8 * n > len(c.buf):
                    raise ValueError(f"an array of {n} doubles runs past the end ({len(c.buf)} bytes)")
                arrays.append((c.pos, n))
                c.pos += 8 * n
            off, n = arrays[self._field]
            values = struct.unpack_from(f"{c.end}{n}d", c.buf, off)
        except (struct.error, IndexError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"not a serialized sensor_msgs/JointState ({exc})") from None
        if c.end == "<":  # the layout of the next ones
            self._fixed = tuple((a, b, bytes(raw[a:b])) for a, b in spans if b > a)
            self._size, self._names, self._pos = len(raw), names, arrays[self._field]
        return stamp, names, values
