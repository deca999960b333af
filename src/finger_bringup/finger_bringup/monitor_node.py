"""A listener that keeps every state and reference of a running graph, keyed by stamp.

It reads as the evaluation does: with the run's key only signed messages, and always only what a
controller would take (finite, within a finger's angles); two different messages for one stamp make
the series contaminated (`contamination`), which ``finger run`` refuses to report as the run's figure.
"""
from __future__ import annotations

import threading

import numpy as np
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from finger_common import ros_interface as ri
from finger_common.lockstep import reference_problem, state_problem
from finger_common.ros.run_key import RunKey


class Monitor(Node):
    def __init__(self, namespace: str, key: bytes | None = None):
        super().__init__("finger_monitor", namespace=namespace)
        self.key = RunKey(self, key)
        self.states: dict[int, tuple[float, float]] = {}  # stamp -> (theta, applied pressure)
        self.references: dict[int, float] = {}
        self.clashes: dict[str, set[int]] = {"state": set(), "reference": set()}
        self.invalid = 0
        # The simulator starts the loop once `state` has its subscribers (start_after_subscribers),
        # ticking /clock meanwhile; subscribing to the state only once the reference of a tick heard
        # on /clock has arrived proves the reference publisher matched before that tick's
        # references went out (those of t and t + dt go together; one of t + dt alone is not enough).
        self._ref_sub = self.create_subscription(JointTrajectory, ri.REFERENCE, self._on_reference, ri.CONTROL_QOS,
                                                 raw=True)
        self._ticks: set[int] = set()
        self._clock_sub = self.create_subscription(Clock, ri.CLOCK, self._on_clock, ri.CONTROL_QOS)
        self._state_sub = None
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self)
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self):
        try:
            self._executor.spin()
        except ExternalShutdownException:  # the context shut down under it (Ctrl-C, a timeout): the run says why
            pass

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        self.destroy_node()

    def _read(self, sub, data: bytes, kind, read_message):
        if not self.key.accepts(sub.topic_name, data):
            return None
        try:
            return ri.read_serialized(data, lambda _: None, kind, read_message)
        except ValueError:
            self.invalid += 1
            return None

    def _on_state(self, data: bytes):
        read = self._read(self._state_sub, data, JointState,
                          lambda m: (*ri.read_state(m), float(m.effort[0]) if m.effort else float("nan")))
        if read is None or state_problem(read[0], read[1]):
            self.invalid += read is not None
            return
        ns, theta, effort = read
        if self.states.setdefault(ns, (theta, effort)) != (theta, effort):
            self.clashes["state"].add(ns)

    def _on_reference(self, data: bytes):
        read = self._read(self._ref_sub, data, JointTrajectory, ri.read_reference)
        if read is None or reference_problem(*read):
            self.invalid += read is not None
            return
        ns, points = read
        if self.references.setdefault(ns, points[0]) != points[0]:
            self.clashes["reference"].add(ns)
        self._subscribe_state()

    @property
    def contamination(self) -> str:
        """Why the series is not the run's own (two different messages for a stamp), or ''."""
        return "; ".join(f"{self.get_namespace().rstrip('/')}/{what}: {len(stamps)} stamps with different messages "
                         f"({', '.join(f'{s * 1e-9:.3f}' for s in sorted(stamps)[:3])} s)"
                         for what, stamps in self.clashes.items() if stamps)

    def _on_clock(self, msg):
        if self._state_sub is None and len(self._ticks) < 1000:
            self._ticks.add(ri.stamp_ns(msg.clock))
        self._subscribe_state()

    def _subscribe_state(self):
        if self._state_sub is None and not self._ticks.isdisjoint(self.references):
            self._state_sub = self.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS, raw=True)
            self.destroy_subscription(self._clock_sub)

    def series(self):
        """(t [s], theta [rad], theta_ref [rad], pressure [Pa]) at the stamps that have both.

        The pressure of a state is the one applied during the step that led to it, so it is
        shifted back one sample: u_t is the command that answered the state at t.
        """
        stamps = sorted(s for s in self.states if s in self.references)
        t = np.array(stamps, float) * 1e-9
        theta = np.array([self.states[s][0] for s in stamps])
        ref = np.array([self.references[s] for s in stamps])
        applied = np.array([self.states[s][1] for s in stamps])
        u = np.append(applied[1:], applied[-1]) if len(applied) else applied
        return t, theta, ref, u
