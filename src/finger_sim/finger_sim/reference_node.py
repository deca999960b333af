"""reference_publisher: the desired tip angle on the simulator's clock, with a preview.

On every /clock tick t it publishes the references stamped t and t + dt, each unless it went
out in the last ``RESEND_S`` (so once a step in a running loop, again while the simulator waits,
for a controller that joined late, and never once per tick of a flood of repeated ticks): point 0
is theta_r(stamp), points 1..preview_steps are theta_r(stamp + i dt). The trajectory is a pure
function of time, so a republished tick gets the same reference and a run is repeatable. A tick more than
10 s after the newest so far is not the simulator's (it steps by dt) and is ignored, counted and
warned about; an earlier one is a restarted simulator (or a replayed clock) and is followed. At start it warns about a trajectory beyond the
plant's static reach (``reachable_min``/``reachable_max``, set by the launcher from the simulator).
"""
from __future__ import annotations

import collections
import math
import sys
import time

import numpy as np
import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RclClock, ClockType
from std_msgs.msg import Header

from finger_common import auth, cdr
from finger_common import ros_interface as ri
from finger_common.lockstep import ANGLE_LIMIT, HORIZON_NS
from finger_common.ros.run_key import RunKey
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from .reference import preview, trajectory_from_spec


RESEND_S = 0.1
"""[wall s] a reference goes out again only this long after it last did: below the simulator's
republish period (0.2 s), above a loop step, so that a flood of one repeated tick is not answered
by a reference for each, which every controller would read (docs/ros-graph.md, "Under a flood")."""
SENT_KEPT = 16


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
        angles = [FloatingPointRange(from_value=-ANGLE_LIMIT, to_value=ANGLE_LIMIT, step=0.0)]
        for name, default, what in (("reachable_min", -ANGLE_LIMIT, "at 0 Pa"), ("reachable_max", ANGLE_LIMIT, "at p_max")):
            self.declare_parameter(name, default, ParameterDescriptor(
                description=f"[rad] the plant's static tip angle {what} (finger run and the launch file set it "
                            "from the simulator): a trajectory beyond it is warned about", floating_point_range=angles))
        self.key = RunKey.of(self)  # keyed: it follows the simulator's signed ticks (clock_tag), not /clock
        text = self.get_parameter("trajectory").value
        try:
            spec = yaml.safe_load(text) if text.strip().startswith("{") else text.strip()
        except yaml.YAMLError as exc:
            raise ValueError(f"parameter 'trajectory' is not a YAML mapping: {exc}".splitlines()[0]) from None
        self.trajectory = trajectory_from_spec(spec)
        self.n = self.get_parameter("preview_steps").value + 1
        self.dt = self.get_parameter("dt").value
        reach = (self.get_parameter("reachable_min").value, self.get_parameter("reachable_max").value)
        warning = check_plausible(self.trajectory, self.dt, reach)
        if warning:
            self.get_logger().warning(warning)
        self.sent: collections.OrderedDict[int, float] = collections.OrderedDict()  # stamp -> when (monotonic s)
        self.newest_tick = None
        self.pub = self.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_WRITER_QOS)
        self.ignored_ticks = ri.RareWarning(self.get_logger())
        self.follow = ri.follow_loop_time(self)  # one /clock subscription, not two: the TimeSource's goes
        # raw, in a LoopGroup (one reused wait set, ri.loop_spin): a tick costs its stamp's read
        if self.key.keyed:  # a Clock has no header to sign: the simulator's signed copy of each tick
            self.clock_sub = self.create_subscription(Header, auth.CLOCK_TAG, self._on_clocks, ri.CONTROL_QOS,
                                                      raw=True, callback_group=ri.LoopGroup())
        else:
            self.clock_sub = self.create_subscription(Clock, ri.CLOCK, self._on_clocks, ri.CONTROL_QOS, raw=True,
                                                      callback_group=ri.LoopGroup())
        self.pub_diag = self.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, ri.LATEST_QOS)
        self.reported, self.reported_at = 0, -math.inf
        self.create_timer(1.0, self._report_strangers, clock=RclClock(clock_type=ClockType.STEADY_TIME))
        ri.refuse_runtime_changes(self)  # the trajectory and preview are read once
        self.key.announce()
        self.get_logger().info(f"reference '{self.trajectory.name}', {self.trajectory.duration:g} s, "
                               f"preview {self.n - 1} step(s) of {self.dt:g} s")

    def _on_clocks(self, data: bytes):
        """This tick, then every one already queued (ri.take_queued): a flood of fake ticks must not
        outrun the node and delay the real one."""
        self._on_clock(data)
        for queued in ri.take_queued(self.clock_sub):
            self._on_clock(queued)

    def _on_clock(self, data: bytes):
        """Publish the reference of this tick (once) and of the next one, ahead of time.

        In lockstep the next state comes only after this tick's command, so the reference for it
        is already with the controller when it arrives: the loop's critical path loses two hops.
        """
        if not self.key.accepts(self.clock_sub.topic_name, data):
            if time.monotonic() - self.reported_at >= 1.0:  # the first at once, then at most once a second
                self._report_strangers()
            return
        try:
            if self.key.keyed:
                ns = ri.read_serialized(data, cdr.read_stamp, Header, lambda msg: ri.stamp_ns(msg.stamp))
            else:
                ns = ri.read_serialized(data, cdr.read_stamp, Clock, lambda msg: ri.stamp_ns(msg.clock))
        except ValueError as exc:
            problem = str(exc)
            self.ignored_ticks(lambda n: f"ignored a /clock message: {problem} ({n} so far)")
            return
        # a simulator only steps by dt: a tick far ahead of every tick so far is no simulator's (one
        # behind them is a restarted simulator, or a replayed bag's clock: followed, so neither can
        # make the real ticks look far ahead afterwards)
        if self.newest_tick is not None and ns - self.newest_tick > HORIZON_NS:
            ahead = (ns - self.newest_tick) * 1e-9
            self.ignored_ticks(lambda n: f"ignored a /clock tick {ahead:.0f} s ahead of the last ({n} so far): "
                                         "not the simulator's")
            return
        self.newest_tick = ns if self.newest_tick is None else max(ns, self.newest_tick)
        self.follow(ns)
        now = time.monotonic()
        for stamp in (ns, ns + int(round(self.dt * 1e9))):
            # a tick repeated after RESEND_S means the simulator is waiting (a controller may have
            # just started, and late joiners get no old samples): this tick's reference goes again
            if now - self.sent.get(stamp, -math.inf) < RESEND_S:
                continue
            self.key.publish(self.pub, ri.reference_msg(stamp, self.dt,
                                                        preview(self.trajectory, stamp * 1e-9, self.dt, self.n)))
            self.sent[stamp] = now
            self.sent.move_to_end(stamp)
            if len(self.sent) > SENT_KEPT:
                self.sent.popitem(last=False)


    def _report_strangers(self):
        """Ticks not signed with the run's key, on /diagnostics (WARN) at most once a second."""
        n = sum(self.key.refused.values())
        if n != self.reported:
            self.reported, self.reported_at = n, time.monotonic()
            self.get_logger().warning(f"{self.key.last_refusal} ({n} ignored so far)")
            self.key.publish(self.pub_diag, ri.diagnostics_msg(self.newest_tick or 0, self.get_fully_qualified_name(),
                                                               ri.WARN, self.key.last_refusal, self.key.counts()))


REACH_SLACK = 1e-3
"""[rad] how far past the reach a trajectory may go unwarned: a trajectory that starts at rest (0 rad)
is within it whatever the last digits of the model's rest angle."""


def check_plausible(trajectory, dt: float, reach: tuple[float, float] = (-ANGLE_LIMIT, ANGLE_LIMIT)) -> str:
    """Refuse (one line) a trajectory no finger can be asked to follow: values that are not numbers
    or beyond a turn, which every controller would refuse sample by sample. Return a warning when
    it leaves the plant's static reach: no pressure in [0, p_max] holds the tip there."""
    n = min(int(trajectory.duration / dt) + 1, 100_000)
    times = np.linspace(0.0, trajectory.duration, n) if n > 1 else np.zeros(1)
    values = np.asarray(trajectory(times), dtype=float).reshape(-1)
    bad = ~(np.isfinite(values) & (np.abs(values) <= ANGLE_LIMIT))
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"parameter 'trajectory': theta_r({times[k]:g} s) = {float(values[k])!r} rad is beyond a "
                         f"finger's angles (|theta_r| <= {ANGLE_LIMIT:.4f} rad)")
    low, high = reach
    for side, limit, outside, k in (("reachable_max", high, values > high + REACH_SLACK, int(np.argmax(values))),
                                    ("reachable_min", low, values < low - REACH_SLACK, int(np.argmin(values)))):
        if outside.any():
            first = times[int(np.argmax(outside))]
            return (f"trajectory '{trajectory.name}' goes beyond {side} = {limit:.4f} rad ({math.degrees(limit):.1f} deg, "
                    f"the plant's static tip angle {'at p_max' if side == 'reachable_max' else 'at 0 Pa'}) "
                    f"from {first:g} s, to {float(values[k]):.4f} rad ({math.degrees(values[k]):.1f} deg) at "
                    f"{times[k]:g} s: no controller can hold it there")
    return ""


def main(args=None) -> int:
    return ri.run_node("reference_publisher", ReferencePublisher, args)


if __name__ == "__main__":
    sys.exit(main())
