"""Recording throughput: the finger's topics at 10x their realtime rate into the recorder.

    .venv/bin/python benchmarks/bench_record.py [--factor 10] [--seconds 20] [--compression zstd]

At the default realtime rate (dt = 0.05 s) the simulator publishes state, tip, /clock, the
reference and the command at 20 Hz each, the mesh (2 046 points) every 10 steps and
diagnostics every 20. This publishes all of them at `factor` times that rate from one
process, records them with the recorder node in another, and prints the messages published
and recorded per topic (lost = the difference) and the recorder's CPU share over the run.
"""
import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
import yaml  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point, PointStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.paths import child_env  # noqa: E402
from finger_common.launcher import find_executable  # noqa: E402


def cpu_seconds(pid):
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--factor", type=float, default=10.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--compression", default="zstd", choices=["", "zstd", "lz4"])
    args = ap.parse_args()
    bag = Path(tempfile.mkdtemp(prefix="bench_record_")) / "bag"
    rec = subprocess.Popen([str(find_executable("finger_bringup", "recorder")), "--ros-args", "-r", "__ns:=/finger",
                            "-p", f"bag:={bag}", "-p", f"compression:={args.compression}"],
                           env={**os.environ, **child_env()}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node("bench_publisher", namespace="/finger")
    types = {ri.CLOCK: Clock, ri.STATE: JointState, ri.TIP: PointStamped, ri.REFERENCE: JointTrajectory,
             ri.PRESSURE_CMD: FluidPressure, ri.MESH: Marker, ri.DIAGNOSTICS: DiagnosticArray}
    pubs = {t: node.create_publisher(cls, t, ri.LATEST_QOS if t in (ri.MESH, ri.DIAGNOSTICS) else ri.CONTROL_QOS)
            for t, cls in types.items()}
    end = time.monotonic() + 30
    while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs.values()):
        rclpy.spin_once(node, timeout_sec=0.05)
    mesh = Marker(type=Marker.TRIANGLE_LIST, points=[Point(x=1e-3 * i, y=0.0, z=0.0) for i in range(2046)])
    period = 0.05 / args.factor
    sent = {t: 0 for t in types}
    cpu0, t0 = cpu_seconds(rec.pid), time.monotonic()
    k = 0
    while time.monotonic() - t0 < args.seconds:
        ns = k * 50_000_000
        pubs[ri.CLOCK].publish(Clock(clock=ri.time_msg(ns)))
        pubs[ri.STATE].publish(ri.state_msg(ns, 0.5, 0.1, 1e4))
        tip = PointStamped()
        tip.header.stamp = ri.time_msg(ns)
        pubs[ri.TIP].publish(tip)
        pubs[ri.REFERENCE].publish(ri.reference_msg(ns, 0.05, [0.5, 0.51]))
        pubs[ri.PRESSURE_CMD].publish(ri.pressure_msg(ns, 1e4))
        for t in (ri.CLOCK, ri.STATE, ri.TIP, ri.REFERENCE, ri.PRESSURE_CMD):
            sent[t] += 1
        if k % 10 == 0:
            mesh.header.stamp = ri.time_msg(ns)
            pubs[ri.MESH].publish(mesh)
            sent[ri.MESH] += 1
        if k % 20 == 0:
            pubs[ri.DIAGNOSTICS].publish(ri.diagnostics_msg(ns, "/finger/finger_sim", ri.OK, "running", {"step": k}))
            sent[ri.DIAGNOSTICS] += 1
        k += 1
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    wall = time.monotonic() - t0
    for p in pubs.values():
        p.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    cpu = cpu_seconds(rec.pid) - cpu0
    rec.send_signal(2)
    rec.wait(timeout=30)
    node.destroy_node()
    rclpy.try_shutdown()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    got = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    size = sum(f.stat().st_size for f in bag.iterdir())
    print(f"{args.factor:g}x the realtime rate ({1 / period:.0f} Hz per control topic) for {wall:.1f} s, "
          f"compression {args.compression or 'none'}, bag {size / 1e6:.1f} MB\n")
    print("| topic | published | recorded | lost |\n|---|---:|---:|---:|")
    for t in types:
        full = t if t.startswith("/") else f"/finger/{t}"
        print(f"| {full} | {sent[t]} | {got.get(full, 0)} | {sent[t] - got.get(full, 0)} |")
    total = sum(sent.values())
    print(f"\n{total / wall:.0f} messages/s; recorder CPU {cpu:.2f} s over {wall:.1f} s wall = "
          f"{100 * cpu / wall:.0f} % of one core")


if __name__ == "__main__":
    main()
