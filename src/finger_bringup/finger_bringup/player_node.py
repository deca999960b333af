"""player: republish a bag's topics with their recorded timing.

    finger play bags/pi_test [--rate 2] [--loop] [--topics /finger/reference /clock] [--remap /finger:=/replay] [--clock]

The bytes go out as they were recorded (raw publishers). The pacing follows the messages'
log times scaled by 1/rate; ``--clock`` publishes /clock with the recorded log time when the
bag has no /clock of its own, so nodes with use_sim_time follow the replay.
"""
from __future__ import annotations

import time
from pathlib import Path

import rclpy
from rclpy.node import Node

from rosgraph_msgs.msg import Clock

from finger_common import ros_interface as ri
from .evaluate import EvaluationError, _mcap_file
from .recorder_node import message_class


def _remap(topic: str, remaps: dict[str, str]) -> str:
    for old, new in remaps.items():
        if topic == old or topic.startswith(old.rstrip("/") + "/"):
            return new + topic[len(old):]
    return topic


def play(bag: Path, rate: float = 1.0, loop: bool = False, topics: list[str] | None = None,
         remaps: dict[str, str] | None = None, clock: bool = False, node: Node | None = None) -> int:
    """Publish the bag's messages; returns how many were published."""
    from mcap.reader import make_reader

    if not rate > 0:
        raise EvaluationError(f"--rate must be > 0, got {rate}")
    path = _mcap_file(Path(bag))
    remaps = remaps or {}
    own = node is None
    node = node or rclpy.create_node("player")
    published = 0
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise EvaluationError(f"{bag}: truncated bag; repair it with `finger bag repair {bag}`")
            chosen = [c for c in summary.channels.values() if topics is None or c.topic in topics]
            if not chosen:
                raise EvaluationError(f"{bag}: none of the topics {topics} is in the bag "
                                      f"({', '.join(sorted(c.topic for c in summary.channels.values()))})")
            pubs = {c.id: node.create_publisher(message_class(summary.schemas[c.schema_id].name),
                                                _remap(c.topic, remaps), ri.CONTROL_QOS) for c in chosen}
            has_clock = any(c.topic == ri.CLOCK for c in chosen)
            clock_pub = node.create_publisher(Clock, ri.CLOCK, ri.CONTROL_QOS) if clock and not has_clock else None
            time.sleep(0.5)  # let subscribers match before the first message
            while True:
                start_wall, start_log = time.monotonic(), None
                for _schema, channel, message in reader.iter_messages(topics=[c.topic for c in chosen],
                                                                      log_time_order=True):
                    start_log = message.log_time if start_log is None else start_log
                    delay = (message.log_time - start_log) * 1e-9 / rate - (time.monotonic() - start_wall)
                    if delay > 0:
                        time.sleep(delay)
                    pubs[channel.id].publish(message.data)
                    if clock_pub is not None:
                        clock_pub.publish(Clock(clock=ri.time_msg(message.log_time)))
                    published += 1
                if not loop:
                    break
    finally:
        if own:
            node.destroy_node()
    return published
