"""The floor under the lockstep loop's overhead: one rclpy round trip between two processes.

    .venv/bin/python benchmarks/bench_pingpong.py [--rounds 5000]

Process A publishes a FluidPressure stamped k on ``ping``; process B answers it on ``pong``; A
sends k+1 when the answer arrives. Nothing else runs: no simulation, no controller, no other
topic. The median round trip is what any two-hop lockstep loop of rclpy nodes pays on this
machine with this executor (``FINGER_EXECUTOR=single``, ``plain`` or ``events``, served as the
nodes serve their loop subscriptions), the floor under bench_loop.py's "loop overhead".
"""
import argparse
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402


def echo() -> None:
    """Process B: answer every ping with a pong of its stamp."""
    rclpy.init()
    node = rclpy.create_node("pong")
    pub = node.create_publisher(FluidPressure, "pong", ri.CONTROL_QOS)
    node.create_subscription(FluidPressure, "ping", pub.publish, ri.CONTROL_QOS, callback_group=ri.LoopGroup())
    serve(node, lambda: rclpy.ok())


def serve(node, keep_going) -> None:
    """Spin ``node`` while ``keep_going()`` as ri.spin would (ri.loop_spin with ``single``)."""
    executor = ri.make_executor(node.context)
    executor.add_node(node)
    try:
        if ri.executor_choice() == "single":
            ri.loop_spin(node, executor, keep_going, 0.1)
        while keep_going():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5000)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        return echo()
    peer = subprocess.Popen([sys.executable, __file__, "--echo"], env=dict(os.environ))
    rclpy.init()
    node = rclpy.create_node("ping")
    pub = node.create_publisher(FluidPressure, "ping", ri.CONTROL_QOS)
    sent, trips = {}, []

    def send(k):
        sent[k] = time.perf_counter()
        pub.publish(ri.pressure_msg(k, 0.0))

    def on_pong(msg):
        k = ri.stamp_ns(msg.header.stamp)
        if k in sent:
            trips.append(time.perf_counter() - sent.pop(k))
            if len(trips) < args.rounds:
                send(k + 1)

    node.create_subscription(FluidPressure, "pong", on_pong, ri.CONTROL_QOS, callback_group=ri.LoopGroup())
    try:
        end = time.monotonic() + 30
        while pub.get_subscription_count() < 1 or node.count_publishers("pong") < 1:
            time.sleep(0.05)
            if time.monotonic() > end:
                raise SystemExit("the echo process never matched")
        time.sleep(0.5)
        t0 = time.perf_counter()
        send(0)
        serve(node, lambda: len(trips) < args.rounds and time.perf_counter() - t0 < 120)
        wall = time.perf_counter() - t0
    finally:
        peer.send_signal(2)
        peer.wait(timeout=10)
    trips.sort()
    print(f"rclpy round trip, two processes, {ri.executor_choice()} executor, "
          f"rmw_fastrtps_cpp, {len(trips)} rounds\n")
    print("| round trips / s | median [ms] | p99 [ms] |")
    print("|---:|---:|---:|")
    print(f"| {len(trips) / wall:.0f} | {1e3 * statistics.median(trips):.3f} | "
          f"{1e3 * trips[int(0.99 * (len(trips) - 1))]:.3f} |")


if __name__ == "__main__":
    sys.exit(main())
