"""A listener that keeps every state and reference of a running graph, keyed by stamp."""
from __future__ import annotations

import threading

import numpy as np
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from finger_common import ros_interface as ri


class Monitor(Node):
    def __init__(self, namespace: str):
        super().__init__("finger_monitor", namespace=namespace)
        self.states: dict[int, tuple[float, float]] = {}  # stamp -> (theta, applied pressure)
        self.references: dict[int, float] = {}
        # The simulator starts the loop once `state` has its subscribers (start_after_subscribers),
        # ticking /clock meanwhile; subscribing to the state only once the reference of a tick heard
        # on /clock has arrived proves the reference publisher matched before that tick's
        # references went out (those of t and t + dt go together; one of t + dt alone is not enough).
        self.create_subscription(JointTrajectory, ri.REFERENCE, self._on_reference, ri.CONTROL_QOS)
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

    def _on_state(self, msg):
        ns, theta = ri.read_state(msg)
        self.states[ns] = (theta, float(msg.effort[0]) if msg.effort else float("nan"))

    def _on_reference(self, msg):
        ns, points = ri.read_reference(msg)
        self.references[ns] = points[0]
        self._subscribe_state()

    def _on_clock(self, msg):
        if self._state_sub is None and len(self._ticks) < 1000:
            self._ticks.add(ri.stamp_ns(msg.clock))
        self._subscribe_state()

    def _subscribe_state(self):
        if self._state_sub is None and not self._ticks.isdisjoint(self.references):
            self._state_sub = self.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS)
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
