"""player: republish a bag's topics with their recorded timing.

    finger play bags/pi_test [--rate 2] [--loop] [--topics /finger/reference /clock] [--remap /finger:=/replay] [--clock]

The bytes go out as they were recorded (raw publishers). The pacing follows the messages'
log times scaled by 1/rate; ``--clock`` publishes /clock with the recorded log time when the
bag has no /clock of its own, so nodes with use_sim_time follow the replay.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy
from rclpy.node import Node

from rosgraph_msgs.msg import Clock

from finger_common import claims
from finger_common import ros_interface as ri
from finger_common.bag import BagError

from .evaluate import EvaluationError, open_bag
from .recorder_node import message_class


def _remap(topic: str, remaps: dict[str, str]) -> str:
    for old, new in remaps.items():
        if topic == old or topic.startswith(old.rstrip("/") + "/"):
            return new + topic[len(old):]
    return topic


def play(bag: Path, rate: float = 1.0, loop: bool = False, topics: list[str] | None = None,
         remaps: dict[str, str] | None = None, clock: bool = False, node: Node | None = None,
         force: bool = False, allow_partial: bool = False) -> int:
    """Publish the bag's messages; returns how many were published. Refuses (unless ``force``) to
    publish a loop topic that a live node already publishes: replayed into a running graph, a
    bag's states and commands become that run's. A bag that a repair recorded as partial is
    refused unless ``allow_partial``: its replay is not the run's."""
    if not rate > 0:
        raise EvaluationError(f"--rate must be > 0, got {rate}")
    reader = open_bag(Path(bag))
    try:
        available = reader.topics()
    except BagError as exc:
        raise EvaluationError(f"{bag}: truncated bag; repair it with `finger bag repair {bag}` ({exc})") from None
    kept = reader.kept()
    if kept is not None and kept.partial:
        if not allow_partial:
            raise EvaluationError(f"{bag}: a partial run ({kept.describe()}); replay what is left with --allow-partial")
        print(f"finger play: {bag}: {kept.describe()}: replaying what is left", file=sys.stderr)
    chosen = {t: type_name for t, type_name in available.items() if topics is None or t in topics}
    if not chosen:
        raise EvaluationError(f"{bag}: none of the topics {topics} is in the bag ({', '.join(sorted(available))})")
    remaps = remaps or {}
    own = node is None
    node = node or rclpy.create_node("player")
    published = 0
    try:
        pubs = {}
        for t, type_name in chosen.items():
            try:
                kind = message_class(type_name)
            except ValueError as exc:
                raise EvaluationError(f"{bag}: cannot replay {t}: {exc}; choose the others with --topics") from None
            pubs[t] = node.create_publisher(kind, _remap(t, remaps), ri.CONTROL_WRITER_QOS)
        clock_pub = node.create_publisher(Clock, ri.CLOCK, ri.CONTROL_WRITER_QOS) if clock and ri.CLOCK not in chosen else None
        owned = [_remap(t, remaps) for t in chosen if t.rsplit("/", 1)[-1] in ri.OWNED]
        # also lets subscribers match; 5 s, not finger run's 2: on a loaded machine a new participant
        # can see a live run's writers later than 2 s (docs/ros-graph.md, "One writer per topic")
        for prefix in [] if force else sorted({t.rsplit("/", 1)[0] for t in owned}):
            held = claims.holder(node.context.get_domain_id(), f"{prefix}/{ri.STATE}")  # this machine: certain
            if held:
                raise EvaluationError(f"{held}: a live run; replay beside it with --remap {prefix or '/'}:=/replay "
                                      f"(or --force)")
        taken = {} if force else ri.live_writers(node, owned, wait=5.0)
        if taken:
            topic, names = next(iter(taken.items()))
            raise EvaluationError(f"{topic} is already published by {', '.join(names)}: a live run; replay beside it "
                                  f"with --remap {topic.rsplit('/', 1)[0] or '/'}:=/replay (or --force)")
        time.sleep(0.5 if force or not owned else 0.0)  # let subscribers match before the first message
        while True:
            start_wall, start_log = time.monotonic(), None
            for item in reader.messages(chosen):
                start_log = item.log_time_ns if start_log is None else start_log
                delay = (item.log_time_ns - start_log) * 1e-9 / rate - (time.monotonic() - start_wall)
                if delay > 0:
                    time.sleep(delay)
                pubs[item.topic].publish(item.data)
                if clock_pub is not None:
                    clock_pub.publish(Clock(clock=ri.time_msg(item.log_time_ns)))
                published += 1
            if not loop:
                break
    except BagError as exc:
        raise EvaluationError(f"{bag}: {exc}") from None
    finally:
        if own:
            node.destroy_node()
    return published
