"""ri.loop_spin: the loop's subscriptions served by one reused wait set, the rest by the executor.

Under a flood of loop messages the node's timers, services and other subscriptions must still be
served; entities made while it spins must be served too; outside it a LoopGroup is an ordinary group.
"""
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.ros_interface import LoopGroup  # noqa: E402


class Flood:
    """A thread publishing ``String`` on ``topic`` as fast as it can until stopped."""

    def __init__(self, context, topic):
        self.node = rclpy.create_node("flooder", context=context)
        self.pub = self.node.create_publisher(String, topic, 100)
        self.sent, self.running = 0, True
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while self.running:
            self.pub.publish(String(data="x" * 8))
            self.sent += 1
            if self.sent % 50 == 0:
                time.sleep(0.001)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *_):
        self.running = False
        self.thread.join()
        self.node.destroy_node()


def serve(node, seconds):
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        ri.loop_spin(node, executor, lambda: time.monotonic() < end, 0.05)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)


def test_a_flood_of_loop_messages_starves_no_timer_service_or_other_subscription(context):
    node = rclpy.create_node("served", context=context)
    got = {"loop": 0, "other": 0, "timer": 0, "service": 0}
    node.create_subscription(String, "loop", lambda data: got.__setitem__("loop", got["loop"] + 1), 100,
                             raw=True, callback_group=LoopGroup())
    node.create_subscription(String, "other", lambda msg: got.__setitem__("other", got["other"] + 1), 100)
    node.create_timer(0.02, lambda: got.__setitem__("timer", got["timer"] + 1),
                      clock=Clock(clock_type=ClockType.STEADY_TIME))

    def answer(_request, response):
        got["service"] += 1
        response.success = True
        return response

    node.create_service(Trigger, "ask", answer)
    helper = rclpy.create_node("helper", context=context)
    other = helper.create_publisher(String, "other", 10)
    client = helper.create_client(Trigger, "ask")
    replies = []

    def ask():  # from another thread: a service call and other messages during the flood
        assert client.wait_for_service(timeout_sec=10)
        for _ in range(5):
            future = client.call_async(Trigger.Request())
            helper_executor.spin_until_future_complete(future, timeout_sec=10)
            replies.append(future.result())
            other.publish(String(data="o"))
            time.sleep(0.1)

    helper_executor = SingleThreadedExecutor(context=context)
    helper_executor.add_node(helper)
    asker = threading.Thread(target=ask, daemon=True)
    with Flood(context, "loop") as flood:
        asker.start()
        serve(node, 2.0)
    asker.join(timeout=10)
    assert flood.sent > 1000 and got["loop"] > 0.5 * flood.sent, (flood.sent, got)
    assert got["timer"] >= 40, got  # 100 due in 2 s: not starved by the flood
    assert got["service"] == 5 and all(r is not None and r.success for r in replies), got
    assert got["other"] == 5, got
    helper.destroy_node()
    node.destroy_node()


def test_entities_made_while_it_spins_are_served_with_the_message_info_they_ask_for(context):
    node = rclpy.create_node("growing", context=context)
    got = {"late": 0}
    clock = Clock(clock_type=ClockType.STEADY_TIME)

    def on_late(data, info):  # a callback that asks for the message info, as the recorder's
        assert isinstance(data, bytes) and info["source_timestamp"] > 0
        got["late"] += 1

    def make_late_subscription():
        if not any(s.topic_name == "/late" for s in node.subscriptions):
            node.create_subscription(String, "/late", on_late, 10, raw=True, callback_group=LoopGroup())

    node.create_timer(0.05, make_late_subscription, clock=clock)
    publisher = rclpy.create_node("late_publisher", context=context)
    pub = publisher.create_publisher(String, "/late", 10)
    ticker = threading.Thread(target=lambda: [time.sleep(0.05) or pub.publish(String()) for _ in range(30)],
                              daemon=True)
    ticker.start()
    serve(node, 2.0)
    ticker.join()
    assert got["late"] > 5, got
    publisher.destroy_node()
    node.destroy_node()


def test_outside_spin_a_loop_group_is_an_ordinary_group(context):
    node = rclpy.create_node("ordinary", context=context)
    got = []
    node.create_subscription(String, "plain", got.append, 10, callback_group=LoopGroup())
    pub = node.create_publisher(String, "plain", 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    end = time.monotonic() + 5
    while time.monotonic() < end and not got:
        pub.publish(String(data="hello"))
        executor.spin_once(timeout_sec=0.05)
    assert got and got[0].data == "hello"
    executor.shutdown(timeout_sec=0)
    node.destroy_node()
