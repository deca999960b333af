"""How long DDS takes to match a writer and a reader in two processes, by which one started first.

    .venv/bin/python benchmarks/bench_discovery.py [--trials 8] [--gap 1.0]

For each trial and each order, process A starts (a node with a writer, or with a reader, on a
topic of the trial's own), then `--gap` seconds later process B with the other end. From B's
node being up, it times: the writer's first matched reader (the writer's side), the reader's first
matched writer (the reader's side) and the first message the reader gets (the writer publishes
every 10 ms from its start). The two ends of a pair are matched apart, each by its own
participant; a graph whose endpoints match late drops the first messages of a writer whose reader
has not matched it yet (volatile durability), which is why the tests' attackers wait
(src/finger_bringup/test/late_writers.py).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

LIMIT_S = 15.0


def end(role: str, topic: str) -> None:
    """One end in a process of its own: say 'up' with the time, then the times of its events."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from finger_common import ros_interface as ri

    rclpy.init()
    node = rclpy.create_node(f"discovery_{role}")
    up = time.time()
    events = {}
    if role == "writer":
        pub = node.create_publisher(String, topic, ri.CONTROL_QOS)
    else:
        def heard(_msg):
            events.setdefault("first_message", time.time())
        node.create_subscription(String, topic, heard, ri.CONTROL_QOS)
    print(json.dumps({"up": up}), flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while time.time() - up < LIMIT_S and len(events) < (1 if role == "writer" else 2):
        if role == "writer":
            pub.publish(String(data="x"))
            if pub.get_subscription_count() > 0:
                events.setdefault("matched", time.time())
        elif node.count_publishers(topic) > 0:
            events.setdefault("matched", time.time())
        executor.spin_once(timeout_sec=0.01)
    if role == "writer":  # keep publishing until the reader has had its first message
        stop = time.time() + 3.0
        while time.time() < stop:
            pub.publish(String(data="x"))
            time.sleep(0.01)
    print(json.dumps(events), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def start(role: str, topic: str):
    proc = subprocess.Popen([sys.executable, __file__, "--end", role, "--topic", topic],
                            stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    return proc, json.loads(proc.stdout.readline())["up"]


def trial(first: str, topic: str, gap: float) -> dict[str, float]:
    """Seconds from the later process's node to each event (inf: not within LIMIT_S)."""
    second = "reader" if first == "writer" else "writer"
    a, _ = start(first, topic)
    time.sleep(gap)
    b, later_up = start(second, topic)
    events = {}
    for role, proc in ((first, a), (second, b)):
        out, _ = proc.communicate(timeout=LIMIT_S + 10)
        events[role] = json.loads(out.strip().splitlines()[-1])

    def since(role, key):
        return events[role][key] - later_up if key in events[role] else float("inf")
    return {"writer matched": since("writer", "matched"), "reader matched": since("reader", "matched"),
            "first message": since("reader", "first_message")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--gap", type=float, default=1.0, help="seconds between the two processes' starts")
    ap.add_argument("--end", choices=("writer", "reader"), help=argparse.SUPPRESS)
    ap.add_argument("--topic", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.end:
        return end(args.end, args.topic)
    print(f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}, {args.trials} trials an order, {args.gap} s apart; "
          "seconds from the later process's node up")
    keys = ("writer matched", "reader matched", "first message")
    for first in ("writer", "reader"):
        rows = [trial(first, f"discovery_{first}_first_{os.getpid()}_{i}", args.gap) for i in range(args.trials)]
        print(f"\n{first} started first:")
        print("  " + " | ".join(f"{k:>15}" for k in keys))
        for row in rows:
            print("  " + " | ".join(f"{row[k]:15.3f}" for k in keys))
        for k in keys:
            values = sorted(row[k] for row in rows)
            print(f"  {k}: median {statistics.median(values):.3f} s, max {values[-1]:.3f} s, "
                  f"{sum(v > 1.0 for v in values)} of {len(values)} over 1 s")


if __name__ == "__main__":
    main()
