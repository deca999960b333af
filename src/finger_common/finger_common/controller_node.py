"""One thin node for every controller: state and reference in, pressure_cmd out, in lockstep.

A controller core (no ROS) offers ``initial_state()`` (its memory cleared: the FMC's errors,
the PI's integrator, the LSTM's hidden state) and
``act(state, measurement, reference_preview) -> (pressure, next_state)``; the service
``~/reset`` clears the memory of a running controller. The node answers
each state stamp once, with the stamp of that state, as soon as it holds both the state and
the reference for that stamp; a state it has already answered (the simulator republishes while
it waits) gets the same answer again without touching the controller's memory.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Callable

from rclpy.node import Node

from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from . import ros_interface as ri


class ControllerNode(Node):
    def __init__(self, name: str, build: Callable[[Node], object]):
        super().__init__(name)
        self.controller = build(self)
        self.memory = self.controller.initial_state()
        self.references: OrderedDict[int, list[float]] = OrderedDict()
        self.pending: tuple[int, float] | None = None
        self.answered: tuple[int, float] | None = None  # (stamp, pressure) of the last answer
        self.pub = self.create_publisher(FluidPressure, ri.PRESSURE_CMD, ri.CONTROL_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS)
        self.create_subscription(JointTrajectory, ri.REFERENCE, self._on_reference, ri.CONTROL_QOS)

    def _on_reset(self, _request, response):
        """Clear the controller's memory (errors, integrator, hidden state), as at start."""
        self.memory = self.controller.initial_state()
        self.pending = None
        response.success, response.message = True, "controller memory cleared"
        return response

    def _on_state(self, msg: JointState):
        try:
            ns, theta = ri.read_state(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored state: {exc}", throttle_duration_sec=5.0)
            return
        if self.answered is not None and ns == self.answered[0]:
            self.pub.publish(ri.pressure_msg(ns, self.answered[1]))
            return
        if self.answered is not None and ns < self.answered[0]:
            return  # a late duplicate of an older state
        self.pending = (ns, theta)
        self._answer()

    def _on_reference(self, msg: JointTrajectory):
        try:
            ns, preview = ri.read_reference(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored reference: {exc}", throttle_duration_sec=5.0)
            return
        self.references[ns] = preview
        while len(self.references) > 200:
            self.references.popitem(last=False)
        self._answer()

    def _answer(self):
        if self.pending is None:
            return
        ns, theta = self.pending
        preview = self.references.get(ns)
        if preview is None:
            return
        pressure, self.memory = self.controller.act(self.memory, theta, preview)
        self.pending = None
        self.answered = (ns, pressure)
        self.pub.publish(ri.pressure_msg(ns, pressure))


def run(name: str, build: Callable[[Node], object], args=None) -> int:
    """main() of a controller node; ``build`` raises ValueError for a bad setting (one line, exit 2)."""
    return ri.run_node(name, lambda: ControllerNode(name, build), args)
