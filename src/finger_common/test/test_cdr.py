"""finger_common.cdr reads the state, the reference and the pressure command from their bytes
exactly as rclpy's deserialization followed by ros_interface's readers does, and refuses what
they refuse."""
import math
import random

import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from finger_common import cdr  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402


def both(read_bytes, read_message, message):
    """(the byte reader's result or error, the message reader's)."""
    out = []
    for read in (lambda: read_bytes(serialize_message(message)), lambda: read_message(message)):
        try:
            out.append(read())
        except ValueError as exc:
            out.append(("error", str(exc)))
    return out


@pytest.mark.parametrize("seed", range(40))
def test_a_state_reads_the_same_from_its_bytes(seed):
    rng = random.Random(seed)
    m = ri.state_msg(rng.randrange(0, 10**15), rng.choice([rng.uniform(-7, 7), math.inf, 1e300, -0.0]),
                     rng.uniform(-1, 1), rng.uniform(0, 1e4))
    m.header.frame_id = "x" * rng.randrange(0, 7)
    if seed % 5 == 1:
        m.name = ["tip_angle", "other"]
        m.position = [0.1, 0.2]
    if seed % 5 == 2:
        m.name = ["a" * rng.randrange(1, 9)]
    if seed % 5 == 3:
        m.velocity, m.effort = [], []
    fast, slow = both(cdr.read_state, ri.read_state, m)
    assert fast == slow


def test_a_nan_state_reads_as_nan():
    stamp, theta = cdr.read_state(serialize_message(ri.state_msg(5, math.nan, 0.0, 0.0)))
    assert stamp == 5 and math.isnan(theta)


@pytest.mark.parametrize("seed", range(40))
def test_a_reference_reads_the_same_from_its_bytes(seed):
    rng = random.Random(seed)
    angles = [rng.choice([rng.uniform(-7, 7), math.inf, 1e300]) for _ in range(rng.randrange(1, 30))]
    m = ri.reference_msg(rng.randrange(0, 10**15), 0.05, angles)
    m.header.frame_id = "f" * rng.randrange(0, 5)
    if seed % 4 == 1:  # other sequences filled in: they are skipped, not misread
        for p in m.points:
            p.velocities = [rng.random()] * rng.randrange(0, 3)
            p.effort = [1.0] * rng.randrange(0, 4)
    if seed % 4 == 2:
        m.joint_names = ["tip_angle", "b"]
    if seed % 4 == 3:
        m.points = []
    fast, slow = both(cdr.read_reference, ri.read_reference, m)
    assert fast == slow


def test_a_point_without_positions_and_truncated_bytes_are_refused_with_one_line():
    m = JointTrajectory()
    m.joint_names = ["tip_angle"]
    m.points = [JointTrajectoryPoint()]
    with pytest.raises(ValueError, match="truncated or malformed"):
        cdr.read_reference(serialize_message(m))
    data = serialize_message(ri.state_msg(5, 0.1, 0.0, 0.0))
    for cut in (6, 12, len(data) - 9):
        with pytest.raises(ValueError, match="truncated or malformed"):
            cdr.read_state(data[:cut])


def result(read, data):
    try:
        return read(data)
    except ValueError as exc:
        return ("error", str(exc))


@pytest.mark.parametrize("seed", range(12))
def test_the_fast_path_reads_what_the_general_reader_does_on_every_cut_of_the_bytes(seed):
    """read_state/read_reference take a shortcut for the nodes' own layout: on every prefix of a
    message (and the whole), with any frame_id, names and sequences, it gives the general reader's
    result or its error."""
    rng = random.Random(seed)
    state = ri.state_msg(rng.randrange(0, 10**15), rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 1e4))
    reference = ri.reference_msg(rng.randrange(0, 10**15), 0.05, [rng.uniform(-1, 1) for _ in range(rng.randrange(1, 5))])
    state.header.frame_id = reference.header.frame_id = "b" * rng.randrange(0, 9)
    if seed % 3 == 1:
        state.velocity, state.effort = [], [1.0] * rng.randrange(0, 3)
        for p in reference.points:
            p.velocities, p.accelerations = [rng.random()] * rng.randrange(0, 3), [0.5] * rng.randrange(0, 2)
    if seed % 3 == 2:
        state.name = reference.joint_names = ["tip_angle"[:rng.randrange(0, 10)]]
    for message, read, general in ((state, cdr.read_state, cdr.read_state_general),
                                   (reference, cdr.read_reference, cdr.read_reference_general)):
        data = serialize_message(message)
        for cut in range(len(data) + 1):
            assert result(read, data[:cut]) == result(general, data[:cut]), (type(message).__name__, cut)
        if seed % 3 != 2:  # the nodes' layout: the shortcut, not the general reader, read it
            assert (cdr._state_fast if read is cdr.read_state else cdr._reference_fast)(data) == read(data)


def test_another_encapsulation_is_left_to_rclpy():
    data = bytearray(serialize_message(JointState()))
    data[1] = 0  # big-endian CDR
    assert cdr.read_state(bytes(data)) is None and cdr.read_reference(bytes(data)) is None
    assert cdr.read_pressure(bytes(data)) is None


@pytest.mark.parametrize("seed", range(20))
def test_a_pressure_command_reads_the_same_from_its_bytes(seed):
    rng = random.Random(seed)
    value = rng.choice([rng.uniform(0, 3e4), -1000.0, math.inf, 1e30, -0.0])
    m = ri.pressure_msg(rng.randrange(0, 10**15), value)
    m.header.frame_id = "p" * rng.randrange(0, 9)  # every alignment of the value after it
    m.variance = rng.random()
    assert cdr.read_pressure(serialize_message(m)) == (ri.stamp_ns(m.header.stamp), m.fluid_pressure)


def test_a_nan_command_reads_as_nan_and_a_cut_one_is_refused():
    data = serialize_message(ri.pressure_msg(7, math.nan))
    stamp, value = cdr.read_pressure(data)
    assert stamp == 7 and math.isnan(value)
    for cut in (6, 12, len(data) - 9):
        with pytest.raises(ValueError, match="pressure_cmd message is truncated or malformed"):
            cdr.read_pressure(data[:cut])


def test_the_leading_stamp_of_a_clock_and_of_stamped_messages():
    from rosgraph_msgs.msg import Clock

    ns = 12 * 1_000_000_000 + 345
    for msg in (Clock(clock=ri.time_msg(ns)), ri.state_msg(ns, 0.1, 0.0, 5.0),
                ri.reference_msg(ns, 0.05, [0.1, 0.2]), ri.pressure_msg(ns, 1.0)):
        assert cdr.read_stamp(serialize_message(msg)) == ns, type(msg).__name__
    data = serialize_message(Clock(clock=ri.time_msg(ns)))
    assert cdr.read_stamp(data[:11]) is None
    assert cdr.read_stamp(b"\x00\x00" + data[2:]) is None  # big-endian: not read
