"""Messages <-> plain numbers: the state, command, reference and diagnostics messages the graph uses."""
from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import FluidPressure, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .topics import JOINT

__all__ = ['Time', 'DiagnosticArray', 'DiagnosticStatus', 'KeyValue', 'FluidPressure', 'JointState',
           'JointTrajectory', 'JointTrajectoryPoint',  # the graph's message types, for the nodes' one import
           'OK', 'WARN', 'ERROR', 'time_msg', 'stamp_ns', 'state_msg', 'read_state', 'pressure_msg',
           'reference_msg', 'read_reference', 'diagnostics_msg', 'read_serialized']

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def time_msg(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def state_msg(ns: int, angle: float, velocity: float, pressure: float) -> JointState:
    """The finger's state: tip angle [rad], its rate [rad/s], and as effort the applied pressure [Pa]."""
    m = JointState()
    m.header.stamp = time_msg(ns)
    m.name = [JOINT]
    m.position = [float(angle)]
    m.velocity = [float(velocity)]
    m.effort = [float(pressure)]
    return m


def read_state(m: JointState) -> tuple[int, float]:
    """(stamp [ns], tip angle [rad]); ValueError if the message is not a tip-angle state."""
    if list(m.name) != [JOINT] or len(m.position) != 1:
        raise ValueError(f"state message must carry one joint '{JOINT}', got names {list(m.name)}")
    return stamp_ns(m.header.stamp), float(m.position[0])


def pressure_msg(ns: int, pressure: float) -> FluidPressure:
    m = FluidPressure()
    m.header.stamp = time_msg(ns)
    m.fluid_pressure = float(pressure)
    return m


def reference_msg(ns: int, dt: float, angles) -> JointTrajectory:
    """Reference at the stamp (point 0) and its preview, points dt apart."""
    m = JointTrajectory()
    m.header.stamp = time_msg(ns)
    m.joint_names = [JOINT]
    for i, a in enumerate(angles):
        p = JointTrajectoryPoint()
        p.positions = [float(a)]
        t = int(round(i * dt * 1e9))
        p.time_from_start.sec, p.time_from_start.nanosec = t // 1_000_000_000, t % 1_000_000_000
        m.points.append(p)
    return m


def read_reference(m: JointTrajectory) -> tuple[int, list[float]]:
    """(stamp [ns], [theta_r(t), theta_r(t + dt), ...])."""
    if list(m.joint_names) != [JOINT] or not m.points:
        raise ValueError(f"reference must carry joint '{JOINT}' and at least one point")
    return stamp_ns(m.header.stamp), [float(p.positions[0]) for p in m.points]


def diagnostics_msg(ns: int, node_name: str, level, message: str, values: dict) -> DiagnosticArray:
    a = DiagnosticArray()
    a.header.stamp = time_msg(ns)
    s = DiagnosticStatus(level=level, name=node_name, message=message, hardware_id="finger")
    s.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    a.status = [s]
    return a


def read_serialized(data: bytes, read_bytes, kind, read_message):
    """What ``read_bytes`` (finger_common.cdr) reads from a raw message, or, for another
    encapsulation, ``read_message`` of rclpy's deserialization; ValueError, one line, for bytes
    that do not parse (rclpy's own refusal is a RuntimeError naming its C++ source)."""
    values = read_bytes(data)
    if values is not None:  # the usual case, first: an import here cost a flooded node 1.8 us a message
        return values
    from rclpy.serialization import deserialize_message

    try:
        return read_message(deserialize_message(data, kind))
    except RuntimeError as exc:
        raise ValueError(" ".join(str(exc).split(", at ")[0].split())) from None
