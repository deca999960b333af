"""What a node's per-message work costs, in one process: reading a message, waking for it, warning
about it, and one idle look at the node's other entities.

    .venv/bin/python benchmarks/bench_messages.py [--calls 20000] [--messages 1000]

- decode: the loop's three messages (a state, a two-point reference, a pressure command) read
  from their bytes by finger_common.cdr (the shortcut for the nodes' own layout, and the general
  reader) against rclpy's ``deserialize_message`` and the message helpers; timeit, ``--calls``.
- wake-up against take: ``--messages`` states queued on a raw subscription, then served one per
  ``SingleThreadedExecutor.spin_once`` (a wake-up each) or taken in one loop by
  ``spinning.take_queued`` (what every node's callback does after its own message).
- a repeated warning: rclpy's ``logger.warning(..., throttle_duration_sec=5)`` against
  ``spinning.RareWarning``, both after their first saying (so both say nothing).
- an idle look: ``spin_once(timeout_sec=0)`` of a SingleThreadedExecutor holding a node with
  nothing ready (its parameter services and events are in every wait set it builds): what
  ``spinning.HOUSEKEEPING_S`` pays each time.

Wall time per call, so run it on an idle machine; the figures are one core's.
"""
import _setup  # noqa: F401  (one thread, the checkout's packages)

import argparse
import json
import os
import time
import timeit

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from bench_loop import machine  # noqa: E402
from finger_common import cdr  # noqa: E402
from finger_common.ros import messages, spinning  # noqa: E402
from finger_common.ros import topics as tp  # noqa: E402


def per_call_us(fn, calls: int) -> float:
    """The best of three timeit rounds of ``calls`` calls, per call [us]."""
    return min(timeit.repeat(fn, number=calls, repeat=3)) / calls * 1e6


def decode(calls: int) -> dict:
    state = serialize_message(messages.state_msg(1_500_000_000, 0.5, 0.1, 4000.0))
    reference = serialize_message(messages.reference_msg(1_500_000_000, 0.05, [0.5, 0.51]))
    pressure = serialize_message(messages.pressure_msg(1_500_000_000, 4000.0))
    return {
        "state": {"cdr": per_call_us(lambda: cdr.read_state(state), calls),
                  "cdr_general": per_call_us(lambda: cdr.read_state_general(state), calls),
                  "rclpy": per_call_us(lambda: messages.read_state(deserialize_message(state, JointState)), calls)},
        "reference": {"cdr": per_call_us(lambda: cdr.read_reference(reference), calls),
                      "cdr_general": per_call_us(lambda: cdr.read_reference_general(reference), calls),
                      "rclpy": per_call_us(lambda: messages.read_reference(deserialize_message(reference, JointTrajectory)),
                                           calls)},
        "pressure": {"cdr": per_call_us(lambda: cdr.read_pressure(pressure), calls),
                     "rclpy": per_call_us(lambda: deserialize_message(pressure, FluidPressure).fluid_pressure, calls)},
    }


def queue(writer, sub, count: int) -> None:
    """Publish ``count`` states and wait until the subscription holds them (DDS delivers apart)."""
    for k in range(count):
        writer.publish(messages.state_msg(k, 0.5, 0.0, 0.0))
    time.sleep(1.0)


def wake_and_take(count: int) -> dict:
    node = rclpy.create_node("bench_messages")
    writer_node = rclpy.create_node("bench_messages_writer")
    served = []
    sub = node.create_subscription(JointState, "bench_state", served.append, tp.CONTROL_QOS, raw=True)
    writer = writer_node.create_publisher(JointState, "bench_state", tp.CONTROL_WRITER_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 10.0
    while writer.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    executor.spin_once(timeout_sec=0)  # the executor's first wait set, built once

    queue(writer, sub, count)
    start = time.perf_counter()
    while len(served) < count and time.perf_counter() - start < 30:
        executor.spin_once(timeout_sec=0.1)
    wake_s = (time.perf_counter() - start) / max(len(served), 1)
    woken = len(served)

    queue(writer, sub, count)
    start = time.perf_counter()
    taken = sum(1 for _ in spinning.take_queued(sub))
    take_s = (time.perf_counter() - start) / max(taken, 1)

    idle_calls = 2000
    start = time.perf_counter()
    for _ in range(idle_calls):
        executor.spin_once(timeout_sec=0)
    idle_s = (time.perf_counter() - start) / idle_calls

    logger = node.get_logger()

    def throttled():  # one call site: rclpy throttles per caller's file and line
        logger.warning("bench_messages: the one throttled warning said", throttle_duration_sec=5.0)

    throttled()
    throttled_us = per_call_us(throttled, 5000)
    rare = spinning.RareWarning(logger, period=5.0)
    rare(lambda n: f"bench_messages: the one rare warning said ({n})")
    rare_us = per_call_us(lambda: rare(lambda n: f"bench_messages: said again after {n}"), 5000)

    executor.shutdown(timeout_sec=0)
    node.destroy_node()
    writer_node.destroy_node()
    return {"wake_up_us": wake_s * 1e6, "woken": woken, "take_us": take_s * 1e6, "taken": taken,
            "idle_spin_once_us": idle_s * 1e6, "throttled_warning_us": throttled_us, "rare_warning_us": rare_us}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20000, help="timeit calls per decode figure")
    ap.add_argument("--messages", type=int, default=1000, help="states queued per wake-up / take figure (≤ 1000, "
                                                                "the loop's queue depth)")
    args = ap.parse_args()
    if not 1 <= args.messages <= tp.CONTROL_QOS.depth:
        ap.error(f"--messages must be 1 to {tp.CONTROL_QOS.depth} (the subscription's queue depth)")
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        figures = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                   "decode_us": decode(args.calls), **wake_and_take(args.messages)}
    finally:
        rclpy.try_shutdown()
    print(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
