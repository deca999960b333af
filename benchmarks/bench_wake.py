"""What one message costs a controller: the CPU a real pi_controller process spends per state it
is sent, by executor.

    .venv/bin/python benchmarks/bench_wake.py [--rate 6000] [--seconds 4] [--executors plain,single,events]

For each ``FINGER_EXECUTOR`` (``plain``: rclpy's SingleThreadedExecutor alone; ``single``, the
default: the loop's subscriptions served by ros_interface.loop_spin's one reused wait set;
``events``: rclpy's EventsExecutor) a pi_controller is started in its own namespace, this process
sends it ``--rate`` NaN states a second (refused, as a flood's are) for ``--seconds``, and the
controller's CPU time (user + system, from /proc) is read before and after, less what it spends
idle over as long. CPU time, not wall time: the figure does not depend on what else the machine
runs, only on the work per message.
"""
import argparse
import math
import os
import subprocess
import sys
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from bench_loop import cpu_seconds, machine  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402
from finger_common.launcher import find_executable  # noqa: E402
from finger_common.paths import child_env  # noqa: E402


def measure(executor: str, rate: float, seconds: float, node) -> dict:
    namespace = f"/wake_{executor}"
    env = {**os.environ, **child_env(), ri.EXECUTOR_VARIABLE: executor}
    proc = subprocess.Popen([str(find_executable("fmc_controller", "pi_controller")), "--ros-args",
                             "-r", f"__ns:={namespace}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pub = node.create_publisher(ri.JointState, f"{namespace}/{ri.STATE}", ri.CONTROL_QOS)
    try:
        end = time.monotonic() + 30
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        if pub.get_subscription_count() == 0:
            raise SystemExit(f"pi_controller ({executor}) did not subscribe within 30 s")
        time.sleep(1.0)  # start-up work done
        idle0 = cpu_seconds(proc.pid)
        time.sleep(seconds)
        idle = cpu_seconds(proc.pid) - idle0
        data = serialize_message(ri.state_msg(10**9, math.nan, 0.0, 0.0))
        sent, start = 0, time.monotonic()
        cpu0 = cpu_seconds(proc.pid)
        while (now := time.monotonic()) - start < seconds:
            while sent < (now - start) * rate:
                pub.publish(data)
                sent += 1
            time.sleep(0.001)
        time.sleep(0.5)  # what is queued is taken
        busy = cpu_seconds(proc.pid) - cpu0 - idle * (seconds + 0.5) / seconds
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        node.destroy_publisher(pub)
    return dict(sent=sent, busy=busy, idle=idle, per_message_us=busy / sent * 1e6, share=busy / seconds)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=6000.0, help="states a second")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--executors", default="plain,single,events")
    args = ap.parse_args()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_wake")
    print(f"pi_controller under {args.rate:g} NaN states/s for {args.seconds:g} s, {machine()}\n")
    print("| FINGER_EXECUTOR | states sent | controller CPU [s] | CPU per state [us] | share of a core |")
    print("|---|---:|---:|---:|---:|")
    try:
        for executor in args.executors.split(","):
            r = measure(executor, args.rate, args.seconds, node)
            print(f"| {executor} | {r['sent']} | {r['busy']:.2f} | {r['per_message_us']:.1f} | {r['share']:.0%} |")
            sys.stdout.flush()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
