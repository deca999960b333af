"""Content filters in real Fast DDS: what finger_common.content_filter sets, and that the loop's
writers (ri.CONTROL_WRITER_QOS) survive a stranger's reader changing its filter, which crashes a
writer with rclpy's default QoS in Fast DDS 2.14 (docs/ros-graph.md, "Content filters")."""
import math
import os
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.content_filter import set_content_filter  # noqa: E402
from finger_common.paths import child_env  # noqa: E402

ANGLES = "position[0] > -6.2832 AND position[0] < 6.2832"


def serve_until(executor, done, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end and not done():
        executor.spin_once(timeout_sec=0.02)


def test_a_filter_drops_nan_inf_and_out_of_range_and_lifts(context):
    node = rclpy.create_node("filtered", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got = []
    sub = node.create_subscription(JointState, "/filter_test", lambda m: got.append(repr(m.position[0])), ri.CONTROL_QOS)
    pub = node.create_publisher(JointState, "/filter_test", ri.CONTROL_WRITER_QOS)
    values = [0.3, math.nan, math.inf, -math.inf, 2 * math.pi, 6.2833, -1e300]

    def send():
        got.clear()
        time.sleep(0.2)  # the reader, made anew by each change, is matched
        for v in values:
            pub.publish(ri.state_msg(10**9, v, 0.0, 0.0))
        serve_until(executor, lambda: False, 1.0)
        return sorted(got)

    try:
        assert set_content_filter(sub, ANGLES)
        assert send() == sorted([repr(0.3), repr(2 * math.pi)])  # NaN fails a strict comparison
        assert not set_content_filter(sub, "")
        assert send() == sorted(map(repr, values))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


WRITER = """
import math, sys, time
import rclpy
from finger_common import ros_interface as ri
rclpy.init()
node = rclpy.create_node("steady_writer")
pub = node.create_publisher(ri.JointState, "/filter_churn", getattr(ri, sys.argv[2]))
end, k = time.monotonic() + float(sys.argv[1]), 0
while time.monotonic() < end:
    for _ in range(6):
        pub.publish(ri.state_msg(10**9, 0.3 if k % 50 == 0 else math.nan, 0.0, 0.0))
        k += 1
    time.sleep(0.001)
print("sent", k)
"""


def test_a_loop_writer_survives_a_strangers_reader_changing_its_filter(context):
    """150 filter changes while 6 000 states a second come. A writer with CONTROL_QOS (no lease)
    died by SIGSEGV in 2 of 3 runs of this test: Fast DDS filtered in it."""
    writer = subprocess.Popen([sys.executable, "-c", WRITER, "8", "CONTROL_WRITER_QOS"],
                              env={**os.environ, **child_env()}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    node = rclpy.create_node("churning", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got = []
    sub = node.create_subscription(JointState, "/filter_churn", lambda m: got.append(1), ri.CONTROL_QOS)
    try:
        serve_until(executor, lambda: bool(got), 20)
        assert got, "the writer was not heard"
        for k in range(150):
            set_content_filter(sub, ANGLES if k % 2 == 0 else "")
            serve_until(executor, lambda: False, 0.02)
        out, _ = writer.communicate(timeout=30)
    finally:
        if writer.poll() is None:
            writer.kill()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert writer.returncode == 0 and out.startswith("sent"), (writer.returncode, out[-2000:])
