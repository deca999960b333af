"""Starting, spinning and stopping a node: signals, executors, the loop's wait set, and run_node."""
from __future__ import annotations

import math
import time
from contextlib import ExitStack
from typing import Callable

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.subscription import Subscription

from .topics import CLOCK

__all__ = ['StopSignal', 'init_ros', '_program', 'EXECUTOR_VARIABLE', 'EXECUTOR_CHOICES', 'executor_choice',
           'make_executor', 'spin', 'RareWarning', 'DRAIN_LIMIT', 'take_queued', 'follow_loop_time',
           'refuse_runtime_changes', 'parameter_problem', 'run_node', 'LoopGroup', 'HOUSEKEEPING_S', '_LoopWaitSet',
           'has_loop_subscriptions', '_serve_the_rest', 'loop_spin']

class StopSignal:
    """SIGINT and SIGTERM, once or many times, only set this flag: raised as KeyboardInterrupt, a
    signal landing inside a numba kernel or rclpy's take_message can surface as a SystemError or a
    RuntimeError instead (docs/ros-graph.md, "Signals"); the node stops between callbacks."""

    def __init__(self):
        import signal

        self.received: int | None = None
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum, _frame):
        self.received = signum

    def __bool__(self) -> bool:
        return self.received is not None

    @staticmethod
    def finished() -> None:
        """The node has cleaned up (bag closed, node destroyed, rclpy shut down): from now on
        SIGINT and SIGTERM are ignored. Python's finalization gives every signal it handles its
        default disposition back while Fast DDS still tears down, so a late Ctrl-C would kill a
        finished node by the signal (docs/ros-graph.md, "Signals"). An ignored disposition is the
        one Python leaves alone. SIGKILL still ends it."""
        import signal

        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)


def init_ros(args=None) -> StopSignal:
    """rclpy.init without its signal handlers (they interrupt C calls), and ours instead."""
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.signals import SignalHandlerOptions

    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # e.g. a -p value that is not YAML: the user's command line
        text = " ".join(str(exc).split())
        text = text.split("Error: ", 1)[0].replace("failed to initialize rcl: ", "").rstrip(". ")
        import sys

        print(f"{_program()}: bad --ros-args: {text}", file=sys.stderr)
        raise SystemExit(2) from None
    return StopSignal()


def _program() -> str:
    import os
    import sys

    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "node"


EXECUTOR_VARIABLE = "FINGER_EXECUTOR"
"""``single`` (the default), ``plain`` or ``events``: how the loop's nodes are served."""
EXECUTOR_CHOICES = ("single", "plain", "events")


def executor_choice(events: bool = True) -> str:
    """FINGER_EXECUTOR's choice; ``events`` False turns ``events`` into ``single``."""
    import os

    choice = os.environ.get(EXECUTOR_VARIABLE, "single")
    if choice not in EXECUTOR_CHOICES:
        raise ValueError(f"{EXECUTOR_VARIABLE}={choice!r}: must be one of {', '.join(map(repr, EXECUTOR_CHOICES))}")
    return "single" if choice == "events" and not events else choice


def make_executor(context, events: bool = True):
    """The SingleThreadedExecutor (``single``: with the loop's subscriptions served apart by
    `loop_spin`, in `spin`; ``plain``: alone, as rclpy ships it), or, with
    ``FINGER_EXECUTOR=events`` (and ``events``), rclpy's EventsExecutor (rclpy.experimental,
    Jazzy 7.1 and later), whose wait loop is C++. What a message costs by each, and why
    ``events`` is not the default (a signal landing inside its wait can be lost, and every node
    must stop cleanly on every signal): docs/ros-graph.md. An rclpy without it gets the
    SingleThreadedExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    if executor_choice(events) == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin(node, stop: StopSignal, done=lambda: False, period: float = 0.05, events: bool = True) -> None:
    """Serve ``node`` until a signal, ``done()`` or shutdown; one executor for the node's whole life
    (rclpy.spin_once(node) builds and tears one down at every call); with ``single`` the
    subscriptions of a `LoopGroup` are served by `loop_spin`'s one wait set. ``events=False``
    (the recorder, which must close its bag on every signal and does not set the loop's speed)
    keeps the SingleThreadedExecutor whatever FINGER_EXECUTOR says."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    executor = make_executor(node.context, events)
    executor.add_node(node)
    keep_going = lambda: rclpy.ok(context=node.context) and not stop and not done()  # noqa: E731
    try:
        if (type(executor) is SingleThreadedExecutor and executor_choice(events) == "single"
                and has_loop_subscriptions(node)):
            loop_spin(node, executor, keep_going, period)  # the loop's messages at a few us each
        while keep_going():
            executor.spin_once(timeout_sec=period)
    except ExternalShutdownException:
        pass
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)


class RareWarning:
    """A warning said at most once a `period` of wall time, counting what it did not say. rclpy's own
    ``throttle_duration_sec`` still looks up the caller's frame and file on every call, which under
    a flood of fake /clock ticks was the reference publisher's whole time (the costs of both:
    docs/ros-graph.md, "Under a flood")."""

    def __init__(self, logger, period: float = 5.0):
        self.logger, self.period = logger, period
        self.count, self.said_at = 0, -math.inf

    def __call__(self, message: Callable[[int], str]) -> None:
        """Count one; say ``message(count so far)`` if the last saying is `period` s old."""
        self.count += 1
        now = time.monotonic()
        if now - self.said_at >= self.period:
            self.said_at = now
            self.logger.warning(message(self.count))


DRAIN_LIMIT = 10_000
"""Queued messages one callback takes at most after its own (see `take_queued`)."""


def take_queued(sub, limit: int = DRAIN_LIMIT):
    """The messages already queued on `sub` (at most `limit`), taken in this callback: a take costs
    a small part of an executor wake-up (docs/ros-graph.md, "Under a flood"), so a flood of
    messages the node refuses would otherwise outrun the node, evict the real ones from the queue
    and stall the loop. Raw subscriptions give bytes."""
    for _ in range(limit):
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return
        yield taken[0]


def follow_loop_time(node):
    """For a ``use_sim_time`` node whose inputs carry the loop's time: drop rclpy's own /clock
    subscription (its TimeSource wakes the node at every /clock message, a flood's fake ticks too:
    docs/ros-graph.md, "Under a flood") and return ``follow(stamp_ns)``, which sets the node's ROS
    clock to a stamp the node has accepted. So the node's clock still reads the simulator's time,
    as docs/design.md's ``use_sim_time`` asks, and no fake tick can move it. Without
    ``use_sim_time``: the system clock, untouched, and ``follow`` does nothing."""
    from rclpy.time import Time

    if not node.get_parameter("use_sim_time").value:
        return lambda stamp_ns: None
    clock_topic = node.resolve_topic_name(CLOCK)  # remapped, if it is
    for sub in list(node.subscriptions):
        if sub.topic_name == clock_topic:
            node.destroy_subscription(sub)
    clock = node.get_clock()

    def follow(stamp_ns: int) -> None:
        clock.set_ros_time_override(Time(nanoseconds=stamp_ns, clock_type=clock.clock_type))

    return follow


def refuse_runtime_changes(node) -> None:
    """A node whose parameters are read once at start-up refuses to have them set while it runs
    (rclpy would report the set as successful and the node go on with the old value)."""
    from rcl_interfaces.msg import SetParametersResult

    def refuse(params):
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False,
                                   reason=f"{names}: read at start-up; restart {node.get_name()} to change it")

    node.add_on_set_parameters_callback(refuse)


def parameter_problem(exc: Exception) -> str:
    """rclpy's refusal of a parameter (a wrong type, out of its range) as one line for the user."""
    text = " ".join(str(exc).split())
    if "of type 'INTEGER', expecting type 'DOUBLE'" in text:
        text += " (write it with a decimal point, e.g. 5.0)"
    return f"bad parameter: {text}"


def run_node(name: str, make_node, args=None) -> int:
    """The Jazzy main(): init, build the node, serve it until a signal or shutdown, clean up.

    A ValueError while building is a user's bad setting or file: one line, exit code 2.
    """
    import sys

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException

    from ..memory import fix_mmap_threshold

    fix_mmap_threshold()  # long-lived: keep its memory flat
    stop = init_ros(args)
    node = None
    try:
        node = make_node()
        spin(node, stop)
    except ValueError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    except ParameterException as exc:
        print(f"{name}: {parameter_problem(exc)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.finished()
    return 0


# ---- the loop's subscriptions on one reused wait set (loop_spin) ---------------------------
# The loop's own subscriptions served by one reused wait set; everything else by the executor.
#
# The SingleThreadedExecutor rebuilds its wait set in Python at every wake-up: a new wait set, every
# entity of the node entered and added (a Jazzy node has seven services of its own), a generator, a
# task per callback: under a flood of the loop's topics that is much of what each message costs a
# controller (docs/ros-graph.md, "What one message costs a controller"). The loop's subscriptions (a
# controller's state and reference, the simulator's commands, the reference publisher's /clock) are
# put in a `LoopGroup`; `loop_spin` waits on them and on the node's timers in one wait set kept from wake-up to wake-up, takes a ready loop message and
# calls its callback itself, and leaves every other entity (timers when due; services, parameter
# and QoS events, other subscriptions every HOUSEKEEPING_S) to the executor, from which the
# LoopGroup keeps the loop's subscriptions away. One thread: callbacks never run at
# the same time, as with the executor alone.
class LoopGroup(MutuallyExclusiveCallbackGroup):
    """The group of a loop subscription. Outside `loop_spin` it is an ordinary group (a test that
    spins the node with any executor gets its callbacks); inside, the executor is told it cannot
    run them, as `loop_spin` does."""

    def __init__(self):
        super().__init__()
        self.served_apart = False

    def can_execute(self, entity) -> bool:
        return not self.served_apart and super().can_execute(entity)


HOUSEKEEPING_S = 0.02
"""[wall s] how often the node's other entities (services, parameter and QoS events, other
subscriptions) are looked at, by the executor: the most a service call waits for its answer.
Each costs one idle look of the executor at all of them (docs/ros-graph.md, "Under a flood")."""


class _LoopWaitSet:
    """The loop's subscriptions, the node's timers and guard conditions, entered (kept alive) and
    counted once, rebuilt when they change. Services and events stay out: in rmw_fastrtps every
    entity of a wait set is attached and detached at every wait, and a Jazzy node has seven services."""

    def __init__(self, node):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.node, self._rclpy = node, _rclpy
        self.stack = ExitStack()
        self.members: tuple = ()
        self.wait_set = None

    def _members(self) -> tuple:
        n = self.node
        return tuple(n.subscriptions), tuple(n.timers), tuple(n.guards)

    def _rebuild(self, members) -> None:
        self.stack.close()
        self.stack = ExitStack()
        subscriptions, self.timers, self.guards = members
        self.loop = [s for s in subscriptions if isinstance(s.callback_group, LoopGroup)]
        for entity in (*self.loop, *self.timers, *self.guards):
            self.stack.enter_context(entity.handle)
        self.stack.enter_context(self.node.context.handle)
        self.wait_set = self._rclpy.WaitSet(len(self.loop), len(self.guards), len(self.timers), 0, 0, 0,
                                            self.node.context.handle)
        self.members = members

    def wait(self, timeout_ns: int) -> tuple[list, bool]:
        """(the loop subscriptions with a message, whether a timer or guard condition is ready)."""
        members = self._members()
        if members != self.members:
            self._rebuild(members)
        ws = self.wait_set
        ws.clear_entities()
        for s in self.loop:
            ws.add_subscription(s.handle)
        for t in self.timers:
            ws.add_timer(t.handle)
        for g in self.guards:
            ws.add_guard_condition(g.handle)
        ws.wait(timeout_ns)
        ready = ws.get_ready_entities("subscription")
        loop = [s for s in self.loop if s.handle.pointer in ready] if ready else []
        others = False
        if self.timers:
            timers = ws.get_ready_entities("timer")
            others = any(t.handle.pointer in timers and t.handle.is_timer_ready() for t in self.timers)
        if self.guards:
            guards = ws.get_ready_entities("guard_condition")
            for g in self.guards:  # a wait takes a guard condition: the executor's next one must see it
                if g.handle.pointer in guards:
                    g._executor_triggered = True
                    others = True
        return loop, others

    def close(self) -> None:
        self.stack.close()


def has_loop_subscriptions(node) -> bool:
    return any(isinstance(s.callback_group, LoopGroup) for s in node.subscriptions)


def _serve_the_rest(executor, limit: int = 1000) -> None:
    """Every callback the executor finds ready now (the loop's subscriptions are not among them),
    as its spin_once(0) would run one."""
    from rclpy.executors import ConditionReachedException, ShutdownException, TimeoutException

    for _ in range(limit):
        try:
            handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()


def loop_spin(node, executor, keep_going: Callable[[], bool], period: float) -> None:
    """Serve ``node`` while ``keep_going()``: its LoopGroup subscriptions here, the rest by
    ``executor`` (a SingleThreadedExecutor holding the node): at once for a timer, every
    HOUSEKEEPING_S for the others. A wait lasts at most ``period`` s, so a stop is seen that soon."""
    import time

    groups = {s.callback_group for s in node.subscriptions if isinstance(s.callback_group, LoopGroup)}
    for group in groups:
        group.served_apart = True
    waiter = _LoopWaitSet(node)
    next_housekeeping = 0.0
    try:
        while keep_going():
            now = time.monotonic()
            if now >= next_housekeeping:
                _serve_the_rest(executor)
                next_housekeeping = time.monotonic() + HOUSEKEEPING_S
            wait_s = min(period, max(0.0, next_housekeeping - time.monotonic()))
            loop, others = waiter.wait(int(wait_s * 1e9))
            for sub in loop:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is not None:
                    if sub._callback_type is Subscription.CallbackType.MessageOnly:  # as the executor asks
                        sub.callback(taken[0])
                    else:
                        sub.callback(*taken)
            if others:
                _serve_the_rest(executor)
    finally:
        waiter.close()
        for group in groups:
            group.served_apart = False
