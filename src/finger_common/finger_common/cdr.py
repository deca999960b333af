"""The state, the reference and the pressure command read straight from their serialized bytes
(CDR), without rclpy.

rclpy's ``deserialize_message`` builds a Python object per message, header and point, which under
a flood of hostile inputs was most of a controller's time (docs/ros-graph.md, "Under a flood").
The two fields a controller needs (the stamp, the angles) are at known places in
the CDR stream, so reading them with `struct` bounds the work per message: a refused message costs
a few microseconds. Layout (ROS 2's plain CDR, little-endian, encapsulation 0x0001): after the
4-byte encapsulation header, primitives aligned to their size from the start of the data; a
string is a uint32 length (with its NUL) and the bytes; a sequence a uint32 count and the items.
Any other encapsulation returns None: the caller deserializes the usual way.
"""
from __future__ import annotations

import struct

JOINT = "tip_angle"
CDR_LE = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = struct.Struct("<d")


class _Reader:
    def __init__(self, data: bytes):
        self.data, self.at = data, 4  # offsets count from the end of the encapsulation header

    def _align(self, n: int) -> None:
        self.at += -(self.at - 4) % n

    def u32(self) -> int:
        self._align(4)
        (v,) = _U32.unpack_from(self.data, self.at)
        self.at += 4
        return v

    def stamp_ns(self) -> int:
        sec, nanosec = _STAMP.unpack_from(self.data, self.at)  # at 4: aligned
        self.at += 8
        return sec * 1_000_000_000 + nanosec

    def string(self) -> str:
        n = self.u32()
        text = self.data[self.at:self.at + n]
        if n == 0 or len(text) != n:
            raise ValueError("truncated string")
        self.at += n
        return text[:-1].decode("utf-8", "replace")

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def doubles(self) -> list[float]:
        n = self.u32()
        if n == 0:
            return []
        self._align(8)
        end = self.at + 8 * n
        if end > len(self.data):
            raise ValueError("truncated sequence")
        values = list(struct.unpack_from(f"<{n}d", self.data, self.at))
        self.at = end
        return values

    def skip_doubles(self) -> None:
        n = self.u32()
        if n:
            self._align(8)
            self.at += 8 * n


def _read(data: bytes, what: str, body):
    """``body(reader)`` after the header (stamp, frame_id): (stamp, what body read); None if not
    little-endian CDR; ValueError naming `what` if it does not parse."""
    if data[:2] != CDR_LE:
        return None
    r = _Reader(data)
    try:
        stamp = r.stamp_ns()
        r.string()  # frame_id
        values = body(r)
        if r.at > len(data):
            raise ValueError
    except (struct.error, ValueError):
        raise ValueError(f"{what} message is truncated or malformed") from None
    return stamp, values


def _state_body(r: _Reader) -> tuple[list[str], list[float]]:
    names = r.strings()
    position = r.doubles()
    r.skip_doubles()  # velocity
    r.skip_doubles()  # effort
    return names, position


def _reference_body(r: _Reader) -> tuple[list[str], list[float]]:
    names = r.strings()
    preview = []
    for _ in range(r.u32()):  # points: positions, velocities, accelerations, effort, time_from_start
        positions = r.doubles()
        for _ in range(3):
            r.skip_doubles()
        r.u32()
        r.u32()
        if not positions:
            raise ValueError("a point without positions")
        preview.append(positions[0])
    return names, preview


def _pressure_body(r: _Reader) -> float:
    r._align(8)
    (pressure,) = _F64.unpack_from(r.data, r.at)
    r.at += 8
    return pressure


# The one layout the nodes write (one joint, tip_angle), read in one function with no reader object
# (about a quarter of the general reader's time: docs/ros-graph.md, "Under a flood"). Every other
# message, and every one this path cannot read, still goes to the general reader below, so the
# results and the errors are the same (test_cdr.py checks both paths on every cut of the bytes).
_HEAD = struct.Struct("<iII")  # stamp (sec, nanosec), frame_id's length
_ONE_TIP = _U32.pack(1) + _U32.pack(len(JOINT) + 1) + JOINT.encode() + b"\0"  # names: [JOINT]


def _after_names(data: bytes) -> tuple[int, int] | None:
    """(stamp [ns], the offset after the names) if the names are exactly [JOINT], else None."""
    sec, nanosec, n = _HEAD.unpack_from(data, 4)
    at = 16 + n
    at += -at % 4
    if n == 0 or data[at:at + len(_ONE_TIP)] != _ONE_TIP:
        return None
    at += len(_ONE_TIP)
    return sec * 1_000_000_000 + nanosec, at + -at % 4


def _skip_sequence(data: bytes, at: int) -> int:
    """The offset after a sequence of doubles at ``at`` (4-aligned)."""
    (n,) = _U32.unpack_from(data, at)
    at += 4
    return at + -(at - 4) % 8 + 8 * n if n else at


def _state_fast(data: bytes) -> tuple[int, float] | None:
    head = _after_names(data)
    if head is None:
        return None
    stamp, at = head
    if _U32.unpack_from(data, at)[0] != 1:  # one position
        return None
    at += 4
    at += -(at - 4) % 8
    (theta,) = _F64.unpack_from(data, at)
    at = _skip_sequence(data, _skip_sequence(data, at + 8))  # velocity, effort
    return (stamp, theta) if at <= len(data) else None


def _reference_fast(data: bytes) -> tuple[int, list[float]] | None:
    head = _after_names(data)
    if head is None:
        return None
    stamp, at = head
    (points,) = _U32.unpack_from(data, at)
    at += 4
    preview = []
    for _ in range(points):  # positions, velocities, accelerations, effort, time_from_start
        (n,) = _U32.unpack_from(data, at)
        if n == 0:
            return None
        at += 4
        at += -(at - 4) % 8
        preview.append(_F64.unpack_from(data, at)[0])
        at = _skip_sequence(data, _skip_sequence(data, _skip_sequence(data, at + 8 * n))) + 8
    return (stamp, preview) if preview and at <= len(data) else None


def _fast(read, data: bytes):
    try:
        return read(data)
    except struct.error:  # cut short: the general reader says so
        return None


def read_state(data: bytes) -> tuple[int, float] | None:
    """(stamp [ns], tip angle [rad]) of a serialized JointState, as ros_interface.read_state;
    ValueError if it is not a tip-angle state; None if not little-endian CDR."""
    if data[:2] != CDR_LE:
        return None
    return _fast(_state_fast, data) or read_state_general(data)


def read_state_general(data: bytes) -> tuple[int, float] | None:
    """`read_state` by the general reader: any names and sequences."""
    read = _read(data, "state", _state_body)
    if read is None:
        return None
    stamp, (names, position) = read
    if names != [JOINT] or len(position) != 1:
        raise ValueError(f"state message must carry one joint '{JOINT}', got names {names}")
    return stamp, position[0]


def read_reference(data: bytes) -> tuple[int, list[float]] | None:
    """(stamp [ns], [theta_r(t), theta_r(t + dt), ...]) of a serialized JointTrajectory, as
    ros_interface.read_reference; ValueError if it is not one; None if not little-endian CDR."""
    if data[:2] != CDR_LE:
        return None
    return _fast(_reference_fast, data) or read_reference_general(data)


def read_reference_general(data: bytes) -> tuple[int, list[float]] | None:
    """`read_reference` by the general reader: any names and points."""
    read = _read(data, "reference", _reference_body)
    if read is None:
        return None
    stamp, (names, preview) = read
    if names != [JOINT] or not preview:
        raise ValueError(f"reference must carry joint '{JOINT}' and at least one point")
    return stamp, preview


def read_stamp(data: bytes) -> int | None:
    """The stamp [ns] a serialized Clock or stamped message (its Header first) begins with; None if
    not little-endian CDR or shorter than a stamp."""
    if data[:2] != CDR_LE or len(data) < 12:
        return None
    return _Reader(data).stamp_ns()


def read_pressure(data: bytes) -> tuple[int, float] | None:
    """(stamp [ns], pressure [Pa]) of a serialized FluidPressure, the simulator's command; ValueError
    if it does not parse; None if not little-endian CDR."""
    return _read(data, "pressure_cmd", _pressure_body)
