"""The graph's names and QoS: topic names, the loop's QoS profiles, and who writes the loop's topics.

Names are relative, so a namespace (default /finger) gives N fingers. Every publisher offers
RELIABLE so bags and any subscriber connect; a best-effort subscriber still receives.
"""
from __future__ import annotations

import copy

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['CLOCK', 'STATE', 'TIP', 'MESH', 'REFERENCE', 'PRESSURE_CMD', 'DIAGNOSTICS', 'RESET', 'JOINT',
           'CONTROL_QOS', 'WRITER_LEASE_S', 'CONTROL_WRITER_QOS', 'LATEST_QOS', 'OWNED', 'endpoint_node',
           'live_writers']

CLOCK = "/clock"
STATE = "state"
TIP = "tip"
MESH = "mesh"
REFERENCE = "reference"
PRESSURE_CMD = "pressure_cmd"
DIAGNOSTICS = "/diagnostics"
RESET = "reset"
JOINT = "tip_angle"

#: state, commands and references: every sample matters in lockstep, and a listener that falls
#: behind a fast loop (a monitor, a recorder) must not lose any: a deep history on both sides
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
WRITER_LEASE_S = 10.0
#: what the loop's own writers offer: CONTROL_QOS with a finite liveliness lease (asserted by the
#: participant). Fast DDS 2.14 filters for a content-filtered reader only in a writer whose lease is
#: infinite, and such a writer crashes when the reader's filter changes (content_filter.py): with a
#: lease, a stranger's filtered reader cannot crash the loop. Readers keep CONTROL_QOS: one asking
#: for a lease would not hear a writer that offers none (a user's node with default QoS).
CONTROL_WRITER_QOS = copy.copy(CONTROL_QOS)
CONTROL_WRITER_QOS.liveliness_lease_duration = Duration(seconds=WRITER_LEASE_S)
#: visualisation and diagnostics: the latest is what counts
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


OWNED = (STATE, PRESSURE_CMD, REFERENCE)
"""The loop's topics: each has one writer in a run's namespace (the simulator, the controller, the
reference publisher); a second one silently changes the run."""


def endpoint_node(info) -> str:
    """The fully qualified name of the node behind a TopicEndpointInfo."""
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def live_writers(node, topics, wait: float = 2.0) -> dict[str, list[str]]:
    """topic -> the other nodes publishing it, as soon as discovery shows one, or {} after ``wait`` s
    (discovery of a busy graph on a loaded machine took over a second). ``node``'s own publishers
    of these topics are not counted."""
    import time

    me = node.get_fully_qualified_name()
    own = {topic: sum(1 for i in node.get_publishers_info_by_topic(topic)
                      if endpoint_node(i) == me) for topic in topics}
    end = time.monotonic() + wait
    while True:
        found = {}
        for topic in topics:
            infos = node.get_publishers_info_by_topic(topic)
            if len(infos) > own[topic]:
                names = {endpoint_node(i) for i in infos if "_UNKNOWN_" not in i.node_name}
                names.discard(me)
                found[topic] = sorted(names) or ["a node not yet discovered"]
        if found or time.monotonic() >= end:
            return found
        time.sleep(0.05)
