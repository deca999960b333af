"""What a DDS content filter would save a flooded node, and why the loop's nodes use none.

    .venv/bin/python benchmarks/bench_content_filter.py [--rate 6000] [--seconds 8] [--churn-seconds 16]

A writer process sends ``--rate`` states a second (1 in 100 a tip angle, the rest NaN, as a flood
a controller refuses) to a reader process for ``--seconds``:

1. **CPU.** The reader's CPU time (from /proc, as bench_wake) with no filter, and with the filter
   ``position[0] > -6.2832 AND position[0] < 6.2832`` (what a controller refuses) set once before
   the flood, the writer offering a liveliness lease (``ri.CONTROL_WRITER_QOS``: Fast DDS filters
   in the reader's receive thread) or none (rclpy's default: it filters in the writer).
2. **Filter changes.** For ``--churn-seconds`` the reader turns its filter on and off, or changes
   its parameters, every 50 ms: each process's exit code (-11: SIGSEGV), with a writer that offers
   a lease and one that does not. A node that filtered only during a flood would make such changes.

Figures in docs/ros-graph.md ("Content filters: measured, not used").
"""
import argparse
import math
import os
import subprocess
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from bench_loop import cpu_seconds, machine  # noqa: E402

TOPIC = "/bench_content_filter/state"
FILTER = "position[0] > -6.2832 AND position[0] < 6.2832"


def writer(rate: float, seconds: float, lease: bool) -> None:
    import rclpy
    from rclpy.serialization import serialize_message

    from finger_common import ros_interface as ri

    rclpy.init()
    node = rclpy.create_node("flood_writer")
    pub = node.create_publisher(ri.JointState, TOPIC, ri.CONTROL_WRITER_QOS if lease else ri.CONTROL_QOS)
    bad, good = (serialize_message(ri.state_msg(10**9, v, 0.0, 0.0)) for v in (math.nan, 0.3))
    end = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.01)
    sent, t0 = 0, time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        while sent < (now - t0) * rate:
            pub.publish(good if sent % 100 == 0 else bad)
            sent += 1
        time.sleep(0.001)
    print(sent, flush=True)


def reader(mode: str, seconds: float) -> None:
    """``none``/``once``: take for ``seconds`` and print (received, CPU s); ``onoff``/``params``: churn."""
    import rclpy

    from finger_common import ros_interface as ri
    from finger_common.content_filter import set_content_filter

    rclpy.init()
    node = rclpy.create_node("flood_reader")
    received = [0]
    sub = node.create_subscription(ri.JointState, TOPIC, lambda _: received.__setitem__(0, received[0] + 1),
                                   ri.CONTROL_QOS, raw=True)
    if mode == "once" and not set_content_filter(sub, FILTER):
        raise SystemExit("this RMW took no content filter")
    end = time.monotonic() + 30
    while node.count_publishers(TOPIC) == 0 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    cpu0, k = cpu_seconds(os.getpid()), 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if mode == "onoff":
            set_content_filter(sub, FILTER if k % 2 == 0 else "")
        elif mode == "params":
            set_content_filter(sub, FILTER + " AND header.stamp.sec < %0", (str(100 + k % 7),))
        k += 1
        until = time.monotonic() + (0.05 if mode in ("onoff", "params") else seconds)
        while time.monotonic() < min(until, end):
            rclpy.spin_once(node, timeout_sec=0.01)
    print(received[0], f"{cpu_seconds(os.getpid()) - cpu0:.2f}", k, flush=True)


def pair(rate: float, seconds: float, lease: bool, mode: str) -> tuple[tuple[int, list[str]], tuple[int, list[str]]]:
    """((writer's exit code, its printed words), (reader's exit code, its printed words))."""
    me = [sys.executable, __file__]
    w = subprocess.Popen(me + ["--role", "writer", "--rate", str(rate), "--seconds", str(seconds + 1),
                               *(["--lease"] if lease else [])], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    r = subprocess.Popen(me + ["--role", "reader", "--mode", mode, "--seconds", str(seconds)],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    r_out, w_out = r.communicate(timeout=seconds + 60)[0], w.communicate(timeout=seconds + 60)[0]
    return (w.returncode, w_out.split()), (r.returncode, r_out.split())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=6000.0, help="states a second")
    ap.add_argument("--seconds", type=float, default=8.0, help="of each CPU measurement")
    ap.add_argument("--churn-seconds", type=float, default=16.0, help="of each run of filter changes")
    ap.add_argument("--role", choices=("writer", "reader"), help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="none", help=argparse.SUPPRESS)
    ap.add_argument("--lease", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "writer":
        return writer(args.rate, args.seconds, args.lease)
    if args.role == "reader":
        return reader(args.mode, args.seconds)

    print(f"{args.rate:g} states/s (99 % NaN) to one reader, rmw_fastrtps_cpp, {machine()}\n")
    print(f"| reader's filter | writer's liveliness lease | states received in {args.seconds:g} s | reader CPU [s] "
          "| per state sent [us] |")
    print("|---|---|---:|---:|---:|")
    for mode, lease in (("none", True), ("once", True), ("once", False)):
        (_, w_out), (code, r_out) = pair(args.rate, args.seconds, lease, mode)
        if code != 0 or len(r_out) < 2 or not w_out:
            print(f"| {mode} | {'10 s' if lease else 'infinite'} | reader exit code {code} | | |")
            continue
        sent, received, cpu = args.rate * args.seconds, int(r_out[0]), float(r_out[1])  # over the reader's window
        where = "none" if mode == "none" else "set once, before the flood"
        print(f"| {where} | {'10 s' if lease else 'infinite'} | {received} of {sent:.0f} | {cpu:.2f} | {cpu / sent * 1e6:.1f} |")
        sys.stdout.flush()
    print(f"\n| filter changes every 50 ms for {args.churn_seconds:g} s | writer's liveliness lease | writer exit code "
          "| reader exit code | changes made |")
    print("|---|---|---:|---:|---:|")
    for mode in ("onoff", "params"):
        for lease in (False, True):
            (w_code, _), (r_code, r_out) = pair(args.rate, args.churn_seconds, lease, mode)
            what = "on and off" if mode == "onoff" else "parameters, filter on"
            changes = r_out[2] if len(r_out) > 2 else "-"
            print(f"| {what} | {'10 s' if lease else 'infinite'} | {w_code} | {r_code} | {changes} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
