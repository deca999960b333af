"""A stranger's writers that every reader of a live run has matched before its loop starts.

DDS matches the two ends of a writer-reader pair apart, each in its own participant, and here
often late: in half the pairs only after about 2 s, in either order of start
(`benchmarks/bench_discovery.py`, docs/testing.md). A writer sends nothing to a reader it has not
matched: a test's attacker that sent before its writers had matched the nodes' readers counted
attacks that nobody heard (docs/testing.md, DDS discovery). So the attacker's writers, in a
participant of their own made once the run's nodes are up (as a stranger's process would be),
are waited for until each has matched every reader that the test's listener sees on its topic;
the tests then send many times over a run, so a reader that matches a writer back a little
later still hears the attack.
"""
from __future__ import annotations

import contextlib
import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor


def nodes_up(observer, names) -> bool:
    """Whether `observer` sees a node of each name (in its namespace) on the graph."""
    seen = {name for name, namespace in observer.get_node_names_and_namespaces()
            if namespace == observer.get_namespace()}
    return set(names) <= seen


class LateWriters:
    """Publishers in a participant of their own, made now (after the run's nodes are up)."""

    def __init__(self, name: str, namespace: str):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.context)
        self.publishers = []

    def create(self, msg_type, topic: str, qos):
        publisher = self.node.create_publisher(msg_type, topic, qos)
        self.publishers.append(publisher)
        return publisher

    def matched(self, observer) -> bool:
        """Whether each writer has matched every reader that `observer`, which has seen the run's
        nodes, sees on its topic (a topic nobody reads has nothing to match)."""
        for publisher in self.publishers:
            readers = observer.get_subscriptions_info_by_topic(publisher.topic_name)
            if publisher.get_subscription_count() < len(readers):
                return False
        return True

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class ArmedListener:
    """A test's listener on a live run (its own node in the test's participant, its own executor,
    served by `listen` in a thread) and an attacker's LateWriters, made once the run's nodes
    (`loop_nodes`) are up. A subclass makes its writers in `make_writers` and, in `on_armed`, the
    reader the simulator waits for: the loop starts only once every reader hears the attacker."""

    loop_nodes: tuple[str, ...] = ()

    def __init__(self, namespace: str):
        self.listener = rclpy.create_node("listener", namespace=namespace)
        # its own executor: rclpy.spin_once's global one, left behind by earlier tests of the suite
        # in a context since shut down, served nothing (a calm run's listener heard no command)
        self.executor = SingleThreadedExecutor(context=self.listener.context)
        self.executor.add_node(self.listener)
        self.attacker: LateWriters | None = None
        self.armed = False
        self.failure: str | None = None

    def make_writers(self, writers: LateWriters) -> None:
        raise NotImplementedError

    def on_armed(self) -> None:
        raise NotImplementedError

    def arm(self) -> None:
        if self.attacker is None and nodes_up(self.listener, self.loop_nodes):
            self.attacker = LateWriters("attacker", self.listener.get_namespace())
            self.make_writers(self.attacker)
        elif self.attacker is not None and not self.armed and self.attacker.matched(self.listener):
            self.armed = True
            self.on_armed()

    def listen(self, stop) -> None:
        try:
            while not stop.is_set():
                self.arm()
                self.executor.spin_once(timeout_sec=0.005)
        except Exception as exc:  # said by the test, not lost in a thread
            self.failure = repr(exc)

    @contextlib.contextmanager
    def serving(self, *loops):
        """`listen` and each of ``loops`` (a method taking the stop event, as `listen`) in a thread of
        its own for as long as the body runs; then they are stopped and joined, and all closed."""
        stop = threading.Event()
        threads = [threading.Thread(target=loop, args=(stop,)) for loop in (self.listen, *loops)]
        for t in threads:
            t.start()
        try:
            yield self
        finally:
            stop.set()
            for t in threads:
                t.join()
            self.close()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        if self.attacker is not None:
            self.attacker.close()
        self.listener.destroy_node()
