"""reference_publisher: the desired tip angle on the simulator's clock, with a preview.

On every /clock tick t it publishes the reference stamped t + dt (and t itself, unless it
was already published ahead): point 0 is theta_r(stamp), points 1..preview_steps are
theta_r(stamp + i dt). The trajectory is a pure function
of time, so a republished tick gets the same reference and a run is repeatable.
"""
from __future__ import annotations

import sys

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from finger_common import ros_interface as ri
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from .reference import preview, trajectory_from_spec


class ReferencePublisher(Node):
    def __init__(self):
        super().__init__("reference_publisher")
        self.declare_parameter("trajectory", "test", ParameterDescriptor(
            description="'test', or a YAML mapping such as {kind: sine, amplitude: 0.3, offset: 0.6, frequency: 0.1}"))
        self.declare_parameter("preview_steps", 1, ParameterDescriptor(
            description="points after the current one", integer_range=[IntegerRange(from_value=1, to_value=1000, step=0)]))
        self.declare_parameter("dt", 0.05, ParameterDescriptor(
            description="spacing of the preview points [s]; the simulator's solver.dt",
            floating_point_range=[FloatingPointRange(from_value=1e-5, to_value=1.0, step=0.0)]))
        text = self.get_parameter("trajectory").value
        try:
            spec = yaml.safe_load(text) if text.strip().startswith("{") else text.strip()
        except yaml.YAMLError as exc:
            raise ValueError(f"parameter 'trajectory' is not a YAML mapping: {exc}".splitlines()[0]) from None
        self.trajectory = trajectory_from_spec(spec)
        self.n = self.get_parameter("preview_steps").value + 1
        self.dt = self.get_parameter("dt").value
        _check_plausible(self.trajectory, self.dt)
        self.ahead = None  # the stamp already published ahead
        self.last_tick = None
        self.pub = self.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
        self.create_subscription(Clock, ri.CLOCK, self._on_clock, ri.CONTROL_QOS)
        ri.refuse_runtime_changes(self)  # the trajectory and preview are read once
        self.get_logger().info(f"reference '{self.trajectory.name}', {self.trajectory.duration:g} s, "
                               f"preview {self.n - 1} step(s) of {self.dt:g} s")

    def _on_clock(self, msg: Clock):
        """Publish the reference of this tick (once) and of the next one, ahead of time.

        In lockstep the next state comes only after this tick's command, so the reference for it
        is already with the controller when it arrives: the loop's critical path loses two hops.
        """
        ns = ri.stamp_ns(msg.clock)
        dt_ns = int(round(self.dt * 1e9))
        # a repeated tick means the simulator is waiting (a controller may have just started):
        # send this tick's reference again too, since late joiners get no old samples
        fresh = ns == self.ahead and ns != self.last_tick
        stamps = [ns + dt_ns] if fresh else [ns, ns + dt_ns]
        self.last_tick = ns
        for stamp in stamps:
            self.pub.publish(ri.reference_msg(stamp, self.dt, preview(self.trajectory, stamp * 1e-9, self.dt, self.n)))
        self.ahead = ns + dt_ns


def _check_plausible(trajectory, dt: float) -> None:
    """Refuse (one line) a trajectory no finger can be asked to follow: values that are not numbers
    or beyond a turn, which every controller would refuse sample by sample."""
    import math

    from finger_common.lockstep import ANGLE_LIMIT

    n = min(int(trajectory.duration / dt) + 1, 100_000)
    step = trajectory.duration / max(n - 1, 1)
    for k in range(n):
        value = float(trajectory(k * step))
        if not (math.isfinite(value) and abs(value) <= ANGLE_LIMIT):
            raise ValueError(f"parameter 'trajectory': theta_r({k * step:g} s) = {value!r} rad is beyond a "
                             f"finger's angles (|theta_r| <= {ANGLE_LIMIT:.4f} rad)")


def main(args=None) -> int:
    return ri.run_node("reference_publisher", ReferencePublisher, args)


if __name__ == "__main__":
    sys.exit(main())
