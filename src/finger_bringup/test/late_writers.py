"""A stranger's writers that every reader of a live run has matched before its loop starts.

DDS matches the two ends of a writer-reader pair apart, and a participant learns of the endpoints
of one started before it late: 0.3 to 10 s here, against at once the other way round (a writer in
one process, a reader in the next, eight tries each way, 2026-12-24). A test's participant, made
before the run's nodes, is the early one: the nodes' readers dropped its first messages, and the
test counted attacks that nobody heard (CI, 2026-12-24). These writers live in a participant made
after the run's nodes, so that their own matched counts are the slow end: once each has matched
every reader that an earlier participant sees on its topic, both ends have.
"""
from __future__ import annotations

import rclpy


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
        """Whether each writer has matched every reader that `observer`, an earlier participant
        that has seen the run's nodes, sees on its topic (a topic nobody reads has nothing to match)."""
        for publisher in self.publishers:
            readers = observer.get_subscriptions_info_by_topic(publisher.topic_name)
            if publisher.get_subscription_count() < len(readers):
                return False
        return True

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
