"""The loop's own subscriptions served by one reused wait set; everything else by the executor.

The SingleThreadedExecutor rebuilds its wait set in Python at every wake-up: a new wait set, every
entity of the node entered and added (a Jazzy node has seven services of its own), a generator, a
task per callback. A stranger flooding a controller's state topic at 6 000 messages a second
took 57 % of a core from the loop that way (94 us a message; with this module 46 us, 27 %:
benchmarks/bench_wake.py; issue 15). The loop's subscriptions (a controller's state and reference, the simulator's
commands, the reference publisher's /clock) are put in a `LoopGroup`; `spin` waits on them and on
the node's timers in one wait set kept from wake-up to wake-up, takes a ready loop message and
calls its callback itself, and leaves every other entity (timers when due; services, parameter
and QoS events, other subscriptions every HOUSEKEEPING_S) to the executor, from which the
LoopGroup keeps the loop's subscriptions away. One thread: callbacks never run at
the same time, as with the executor alone.
"""
from __future__ import annotations

from contextlib import ExitStack
from typing import Callable

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.subscription import Subscription


class LoopGroup(MutuallyExclusiveCallbackGroup):
    """The group of a loop subscription. Outside `spin` it is an ordinary group (a test that spins
    the node with any executor gets its callbacks); inside, the executor is told it cannot run
    them, as `spin` does."""

    def __init__(self):
        super().__init__()
        self.served_apart = False

    def can_execute(self, entity) -> bool:
        return not self.served_apart and super().can_execute(entity)


HOUSEKEEPING_S = 0.02
"""[wall s] how often the node's other entities (services, parameter and QoS events, other
subscriptions) are looked at, by the executor: the most a service call waits for its answer.
Each costs the executor's full wait (about 0.15 ms): 0.75 % of a core."""


class _WaitSet:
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


def spin(node, executor, keep_going: Callable[[], bool], period: float) -> None:
    """Serve ``node`` while ``keep_going()``: its LoopGroup subscriptions here, the rest by
    ``executor`` (a SingleThreadedExecutor holding the node): at once for a timer, every
    HOUSEKEEPING_S for the others. A wait lasts at most ``period`` s, so a stop is seen that soon."""
    import time

    groups = {s.callback_group for s in node.subscriptions if isinstance(s.callback_group, LoopGroup)}
    for group in groups:
        group.served_apart = True
    waiter = _WaitSet(node)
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
