"""The soak's own ROS side: what it sees of every finger, and the stranger that sends bad commands."""
from __future__ import annotations

import array
import math
import struct
import threading
import time

from finger_bringup.soak_checks import StampTracker

from .nodes import DT_NS, Finger, now

REFUSED_VALUES = (math.nan, math.inf, -math.inf, -1000.0)
HUGE_VALUE = 1e12
FUTURE_NS = 50_000 * 1_000_000_000
"""How far ahead the fake /clock and state of a bad-inputs fault are (the controllers' horizon is 10 s)."""
FLOOD = 3000
"""Commands in one flood: stale and far-future stamps, each a valid pressure (1 kPa)."""


class Observer:
    """The soak's own ROS side, alive the whole run: diagnostics of every simulator, each finger's state
    stamps (raw, by the continuity rule), a stranger node that publishes bad commands, and the client
    that sets a simulator's max_steps at the end. Spins in a background thread."""

    def __init__(self, fingers: list[Finger], epoch: float):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import SetParameters
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import FluidPressure, JointState
        from trajectory_msgs.msg import JointTrajectory

        from finger_common import ros_interface as ri

        self.ri, self.rclpy, self.epoch, self.Clock = ri, rclpy, epoch, Clock
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("soak_observer", context=self.context, start_parameter_services=False)
        self.stranger = rclpy.create_node("soak_stranger", context=self.context, start_parameter_services=False)
        self.by_sim = {f"{f.ns}/finger_sim": f.ns for f in fingers}
        self.diag = {f.ns: dict(t=array.array("d"), step=array.array("d"), timeouts=array.array("d"),
                                last={}, done_step=None) for f in fingers}
        self.states = {f.ns: StampTracker(DT_NS) for f in fingers}
        self.pubs, self.param_clients = {}, {}
        self.input_pubs = {}
        self.refused_inputs = {f.ns: (array.array("d"), array.array("d"), array.array("d")) for f in fingers}
        """Each finger's controller's refused inputs as it reports them: (time, states, references)."""
        self.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self._on_diagnostics, ri.CONTROL_QOS)
        for f in fingers:
            self.node.create_subscription(JointState, f"{f.ns}/{ri.STATE}",
                                          lambda data, ns=f.ns: self._on_state(ns, data), ri.CONTROL_QOS, raw=True)
            self.pubs[f.ns] = self.stranger.create_publisher(FluidPressure, f"{f.ns}/{ri.PRESSURE_CMD}", ri.CONTROL_QOS)
            self.input_pubs[f.ns] = dict(
                reference=self.stranger.create_publisher(JointTrajectory, f"{f.ns}/{ri.REFERENCE}", ri.CONTROL_QOS),
                clock=self.stranger.create_publisher(Clock, f"{f.ns}/clock", ri.CONTROL_QOS))
            self.param_clients[f.ns] = self.node.create_client(SetParameters, f"{f.ns}/finger_sim/set_parameters")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.stranger)
        self.thread = threading.Thread(target=self._spin, name="soak-observer", daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # shutdown while spinning
            pass

    def _on_state(self, ns: str, data: bytes):
        sec, nanosec = struct.unpack_from("<iI", data, 4)  # after the 4-byte CDR encapsulation header
        self.states[ns].add(sec * 1_000_000_000 + nanosec, data, time.time_ns())

    def _on_diagnostics(self, msg):
        t = now() - self.epoch
        for status in msg.status:
            ns = self.by_sim.get(status.name)
            if ns is None:
                self._on_controller_status(t, status)
                continue
            values = {kv.key: kv.value for kv in status.values}
            d = self.diag[ns]
            try:
                d["t"].append(t)
                d["step"].append(float(values["step"]))
                d["timeouts"].append(float(values["timeouts"]))
            except (KeyError, ValueError):
                continue
            d["last"] = values
            if status.message.startswith("done after"):
                d["done_step"] = int(values["step"])

    def _on_controller_status(self, t: float, status) -> None:
        """A controller's report of refused inputs (its counts start again when it is restarted)."""
        ns, _, name = status.name.rpartition("/")
        values = {kv.key: kv.value for kv in status.values}
        if ns not in self.refused_inputs or not name.endswith("_controller") or "refused_state" not in values \
                and "refused_reference" not in values:
            return
        series = self.refused_inputs[ns]
        for column, value in zip(series, (t, values.get("refused_state", 0), values.get("refused_reference", 0))):
            column.append(float(value))

    def last_step(self, ns: str) -> int | None:
        return self.states[ns].steps(self.states[ns].last)

    def send_bad_commands(self, ns: str) -> tuple[int, int]:
        """NaN, ±inf and a negative value (to be refused), then a huge one (clamped if it wins the race
        with the controller, stale if not), all stamped with the newest state. Returns (refusable, huge)."""
        pub = self.pubs[ns]
        if pub.get_subscription_count() == 0:
            return 0, 0
        stamp = self.states[ns].last or 0
        for v in REFUSED_VALUES:
            pub.publish(self.ri.pressure_msg(stamp, v))
        pub.publish(self.ri.pressure_msg(stamp, HUGE_VALUE))
        return len(REFUSED_VALUES), 1

    def send_bad_inputs(self, ns: str) -> tuple[int, int]:
        """Into the controller: NaN, inf and 1e300 rad references and a /clock 50 000 s ahead.
        Returns the (states, references) to be refused. (No fake states: every subscriber of the
        state topic, the recorder and this observer too, would take them for the finger's; the
        controllers' refusal of those is test_hostile.py's.)"""
        ri, pubs = self.ri, self.input_pubs[ns]
        if pubs["reference"].get_subscription_count() == 0:
            return 0, 0
        stamp = self.states[ns].last or 0
        for value in (math.nan, math.inf, 1e300):
            pubs["reference"].publish(ri.reference_msg(stamp + DT_NS, DT_NS * 1e-9, [value, 0.3]))
        pubs["clock"].publish(self.Clock(clock=ri.time_msg(stamp + FUTURE_NS)))
        return 0, 3

    def flood(self, ns: str) -> int:
        """FLOOD valid-valued commands stamped where no step waits (before the loop's newest state
        and far after it), as fast as this process can publish them. Returns how many were sent."""
        pub = self.pubs[ns]
        if pub.get_subscription_count() == 0:
            return 0
        stamp = self.states[ns].last or 0
        for i in range(FLOOD):
            pub.publish(self.ri.pressure_msg(max(0, stamp - DT_NS * (1 + i % 50)) if i % 2 else stamp + FUTURE_NS,
                                             1000.0))
        return FLOOD

    def set_max_steps(self, ns: str, steps: int, timeout: float = 10.0) -> bool:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.param_clients[ns]
        if not client.wait_for_service(timeout_sec=timeout):
            return False
        value = Parameter("max_steps", Parameter.Type.INTEGER, int(steps)).to_parameter_msg()
        req = SetParameters.Request(parameters=[value])
        future = client.call_async(req)
        end = now() + timeout
        while not future.done() and now() < end:
            time.sleep(0.02)
        return future.done() and all(r.successful for r in future.result().results)

    def close(self):
        if getattr(self, "closed", False):
            return
        self.closed = True
        try:
            self.executor.shutdown(timeout_sec=2.0)
        finally:
            self.node.destroy_node()
            self.stranger.destroy_node()
            self.rclpy.try_shutdown(context=self.context)
            self.thread.join(timeout=2.0)
