"""One thin node for every controller: state and reference in, pressure_cmd out, in lockstep.

A controller core (no ROS) offers ``initial_state()`` (its memory cleared: the FMC's errors,
the PI's integrator, the LSTM's hidden state) and
``act(state, measurement, reference_preview) -> (pressure, next_state)``; the service
``~/reset`` clears the memory of a running controller. The node answers
each state stamp once, with the stamp of that state, as soon as it holds both the state and
the reference for that stamp; a state it has already answered (the simulator republishes while
it waits) gets the same answer again without touching the controller's memory (the rules are
`lockstep.Answerer`'s).
"""
from __future__ import annotations

import functools
import math
import time
from typing import Any, Callable, NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from . import auth, cdr
from . import ros_interface as ri
from .lockstep import MESSAGE_BYTES_LIMIT, Answerer
from .ros.run_key import RunKey


class Reader(NamedTuple):
    """How one input topic is read: its message type, the fast reader of its serialized bytes
    (finger_common.cdr), the reader of a deserialized message (for other encapsulations), and the
    answerer's hook that takes the values."""

    kind: type
    read_bytes: Callable[[bytes], Any]
    read_message: Callable[[Any], Any]
    answer: Callable[..., Any]


class NonFiniteAnswer(ValueError):
    """The controller answered no pressure (NaN, inf): its file or core is broken for this input.
    Raised out of the node's spin, so the node exits at once with one line (exit code 2) and the
    launcher stops the run, instead of the simulator waiting out every step's timeout."""


REANSWER_S = 0.05
"""[wall s] the shortest time between two publications of one answer: a quarter of the simulator's
republish period (0.2 s), so each republication of a waiting state still gets its answer."""


class ControllerNode(Node):
    def __init__(self, name: str, build: Callable[[Node], object]):
        super().__init__(name)
        self.follow = ri.follow_loop_time(self)  # its time: the states it answers, not /clock
        self.key = RunKey.of(self)  # keyed: only the run's signed states and references are read
        self.controller = build(self)
        ri.refuse_runtime_changes(self)  # kp, a weights file, a model: read once, by build
        self.memory = self.controller.initial_state()
        self.answerer = Answerer(self._decide, on_restart=self._on_restart)
        self.pub = self.create_publisher(FluidPressure, ri.PRESSURE_CMD, ri.CONTROL_WRITER_QOS)
        self.last_answer, self.last_answer_at = None, -math.inf
        self.create_service(Trigger, "~/reset", self._on_reset)
        # raw: a message's size is checked, and its stamp and angles read (finger_common.cdr), before
        # any work is spent turning it into Python objects
        self.readers = {"state": Reader(JointState, cdr.read_state, ri.read_state, self.answerer.on_state),
                        "reference": Reader(JointTrajectory, cdr.read_reference, ri.read_reference,
                                            self.answerer.on_reference)}
        loop = ri.LoopGroup()  # served by one reused wait set (ri.loop_spin): a flood's wake-ups cost a few us
        self.subs = {what: self.create_subscription(self.readers[what].kind, getattr(ri, what.upper()),
                                                    functools.partial(self._drain, what), ri.CONTROL_QOS, raw=True,
                                                    callback_group=loop)
                     for what in self.readers}
        self.ignored = ri.RareWarning(self.get_logger())
        self.restarts = ri.RareWarning(self.get_logger())
        self.pub_diag = self.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, ri.LATEST_QOS)
        self.reported: dict[str, int] = {}
        self.reported_at = -math.inf
        # a refusal is reported at once (`_drain`), later ones at most once a wall second, however
        # many arrive: this timer, on the steady clock, says what came since (the node's own clock,
        # sim time, fired it at every tick of a fake /clock jumping ahead and back: docs/ros-graph.md)
        self.create_timer(1.0, self._report_refusals, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.key.announce()

    def _on_reset(self, _request, response):
        """Clear the controller's memory (errors, integrator, hidden state), as at start."""
        self.memory = self.controller.initial_state()
        self.answerer.forget_pending()
        response.success, response.message = True, "controller memory cleared"
        return response

    def _on_restart(self, seconds_back: float):
        """The loop's time went back: a new simulator's first state (or a replayed clock). The
        memory of the stream answered before is not this loop's: it starts over, as at start."""
        self.memory = self.controller.initial_state()
        self.restarts(lambda n: f"a new simulator run (or a replayed clock; the loop's time went back "
                                f"{seconds_back:.0f} s): controller memory cleared ({n} so far)")

    def _drain(self, what: str, data: bytes):
        """This message, then every one already queued on its topic: a flood of inputs the
        answerer refuses must not outrun the node and evict the real state (ri.take_queued)."""
        self._take(what, data)
        for queued in ri.take_queued(self.subs[what]):
            self._take(what, queued)
        if time.monotonic() - self.reported_at >= 1.0:  # a new refusal at once, then at most once a second
            self._report_refusals()

    def _take(self, what: str, data: bytes):
        if len(data) > MESSAGE_BYTES_LIMIT:
            self.answerer.refuse(what, f"{len(data)} bytes (at most {MESSAGE_BYTES_LIMIT})")
            return
        if not self.key.accepts(self.subs[what].topic_name, data):
            self.answerer.refuse("unauthenticated", f"{what}: {self.key.last_refusal}")
            return
        reader = self.readers[what]
        kind, read_bytes, read_message, answer = reader.kind, reader.read_bytes, reader.read_message, reader.answer
        try:
            values = ri.read_serialized(data, read_bytes, kind, read_message)
        except ValueError as exc:
            problem = str(exc)
            self.ignored(lambda n: f"ignored {what}: {problem} ({n} ignored so far)")
            return
        if what == "state":  # the simulator run it names: a new one is a restart (lockstep.Answerer)
            values = (*values, auth.run_of(auth.read_frame(data)))
        self._publish(answer(*values))

    def _decide(self, theta: float, preview: list[float]) -> float:
        pressure, memory = self.controller.act(self.memory, theta, preview)
        if not (isinstance(pressure, (int, float)) and math.isfinite(pressure)):
            raise NonFiniteAnswer(f"the controller answered {pressure!r} Pa for theta {theta:.6g} rad, reference "
                                  f"{preview[0]:.6g} rad: not a pressure, the run is stopped (does its file give a "
                                  f"finite output for every error?)")
        self.memory = memory
        return pressure

    def _report_refusals(self):
        """Refused inputs on /diagnostics (WARN, the counts and the last reason) when they change."""
        refused = self.answerer.refused
        if refused == self.reported:
            return
        self.reported, self.reported_at = dict(refused), time.monotonic()
        message = self.answerer.last_refusal
        self.get_logger().warning(f"{message} ({', '.join(f'{k}: {v}' for k, v in refused.items())} refused so far)")
        stamp = self.answerer.answered[0] if self.answerer.answered else 0
        self.key.publish(self.pub_diag, ri.diagnostics_msg(stamp, self.get_fully_qualified_name(), ri.WARN, message,
                                                           {f"refused_{k}": v for k, v in refused.items()}))

    def _publish(self, answer: tuple[int, float] | None):
        """Publish a new answer at once; the same answer again (its state republished) at most once
        a REANSWER_S, so that a flood of copies of an answered state is not answered by a flood of
        commands (docs/ros-graph.md, "Under a flood")."""
        if answer is None:
            return
        now = time.monotonic()
        if answer == self.last_answer and now - self.last_answer_at < REANSWER_S:
            return
        if answer != self.last_answer:
            self.follow(answer[0])
        self.last_answer, self.last_answer_at = answer, now
        self.key.publish(self.pub, ri.pressure_msg(*answer))


def run(name: str, build: Callable[[Node], object], args=None) -> int:
    """main() of a controller node; ``build`` raises ValueError for a bad setting (one line, exit 2)."""
    return ri.run_node(name, lambda: ControllerNode(name, build), args)
