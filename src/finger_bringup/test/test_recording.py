"""Recording, repair, replay and evaluation with the real recorder process over DDS."""
from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Point, PointStamped  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.bag import repair  # noqa: E402
from finger_common.paths import child_env  # noqa: E402
from finger_bringup.evaluate import EvaluationError, evaluate, read_run  # noqa: E402
from finger_common.launcher import find_executable  # noqa: E402

N = 30
REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def start_recorder(namespace, bag, remaps=(), **params):
    args = [str(find_executable("finger_bringup", "recorder")), "--ros-args", "-r", f"__ns:={namespace}",
            "-p", f"bag:={bag}"] + [x for k, v in params.items() for x in ("-p", f"{k}:={v}")] + [
            x for r in remaps for x in ("-r", r)]
    env = {**__import__("os").environ, **child_env()}
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def sample_messages():
    """N messages of each recorded type, with distinct, checkable contents."""
    out = []
    for k in range(N):
        ns = 1_000_000_000 + k * 50_000_000
        out.append((ri.CLOCK, Clock(clock=ri.time_msg(ns))))
        out.append((ri.STATE, ri.state_msg(ns, 0.01 * k, -0.5 * k, 100.0 * k)))
        tip = PointStamped()
        tip.header.stamp, tip.header.frame_id = ri.time_msg(ns), "finger_base"
        tip.point = Point(x=0.1 - 1e-4 * k, y=0.01, z=0.0)
        out.append((ri.TIP, tip))
        out.append((ri.REFERENCE, ri.reference_msg(ns, 0.05, [0.2 + 0.001 * k, 0.2 + 0.001 * (k + 1)])))
        out.append((ri.PRESSURE_CMD, ri.pressure_msg(ns, 1234.5 + k)))
        m = Marker()
        m.header.stamp, m.header.frame_id = ri.time_msg(ns), "finger_base"
        m.type, m.id = Marker.TRIANGLE_LIST, k
        m.points = [Point(x=float(i), y=float(k), z=0.0) for i in range(6)]
        out.append((ri.MESH, m))
        d = ri.diagnostics_msg(ns, "/rec/finger_sim", DiagnosticStatus.WARN, f"message {k}", {"step": k, "x": "ü"})
        out.append((ri.DIAGNOSTICS, d))
    return out


TYPES = {ri.CLOCK: Clock, ri.STATE: JointState, ri.TIP: PointStamped, ri.REFERENCE: JointTrajectory,
         ri.PRESSURE_CMD: FluidPressure, ri.MESH: Marker, ri.DIAGNOSTICS: DiagnosticArray}


def publish_all(namespace, recorder, messages, names=None):
    node = rclpy.create_node("publisher", namespace=namespace)
    pubs = {t: node.create_publisher(TYPES[t], (names or {}).get(t, t), ri.CONTROL_QOS) for t in TYPES}
    # wait until the recorder matched every topic (it subscribes state last)
    end = time.monotonic() + 20
    while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs.values()):
        rclpy.spin_once(node, timeout_sec=0.05)
    assert all(p.get_subscription_count() for p in pubs.values()), "recorder did not subscribe to every topic"
    for topic, msg in messages:
        pubs[topic].publish(msg)
    for p in pubs.values():
        p.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    node.destroy_node()


def fields(msg) -> dict:
    """Comparable plain data of an rclpy message or a decoded one (rosbags / mcap_ros2)."""
    import dataclasses

    if hasattr(msg, "get_fields_and_field_types"):  # rclpy
        names = list(msg.get_fields_and_field_types())
    elif dataclasses.is_dataclass(msg):  # rosbags (constants are ClassVars, not fields)
        names = [f.name for f in dataclasses.fields(msg)]
    else:  # mcap_ros2's decoded objects
        names = list(msg.__slots__)
    out = {}
    for n in (n for n in names if not n.startswith("_") and not n.isupper()):  # constants are UPPER_CASE
        v = getattr(msg, n)
        if isinstance(v, bytes):  # rclpy's `byte` fields; the readers give integers
            v = v[0] if len(v) == 1 else list(v)
        if isinstance(v, (list, tuple, np.ndarray)) or type(v).__name__ == "array":
            out[n] = [fields(x) if hasattr(x, "__slots__") or hasattr(x, "__dataclass_fields__") else float(x)
                      if isinstance(x, (float, np.floating)) else x for x in list(v)]
        elif hasattr(v, "__slots__") or hasattr(v, "__dataclass_fields__"):
            out[n] = fields(v)
        else:
            out[n] = float(v) if isinstance(v, (np.floating,)) else v
    return out


def first_difference(a, b, path=""):
    """Where two plain-data trees differ, for a readable failure."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = first_difference(a.get(k), b.get(k), f"{path}.{k}")
            if d:
                return d
        return ""
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return ""
    return "" if a == b else f"{path}: {a!r} != {b!r}"


@pytest.mark.slow
def test_recorded_bag_reads_back_field_by_field_with_two_independent_readers(tmp_path):
    bag = tmp_path / "bag"
    rec = start_recorder("/rec", bag, compression="zstd", chunk_size=4096)
    messages = sample_messages()
    try:
        publish_all("/rec", rec, messages)
        time.sleep(0.3)
    finally:
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=20)
    assert rec.returncode == 0, out
    expected = {}
    for topic, msg in messages:
        full = topic if topic.startswith("/") else f"/rec/{topic}"
        expected.setdefault(full, []).append(fields(msg))

    ts = get_typestore(Stores.ROS2_JAZZY)  # strict: refuses a message whose size does not match its CDR
    got = {}
    with Reader(bag) as reader:
        for conn, _t, raw in reader.messages():
            got.setdefault(conn.topic, []).append(fields(ts.deserialize_cdr(raw, conn.msgtype)))
    assert got.keys() == expected.keys()
    for topic in expected:
        assert got[topic] == expected[topic], (topic, first_difference(got[topic], expected[topic]))

    got2 = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == "ros2"
        for schema, channel, _m, msg in r.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert {"offered_qos_profiles", "topic_type_hash"} <= set(channel.metadata)
            got2.setdefault(channel.topic, []).append(fields(msg))
    for topic in expected:
        assert got2[topic] == expected[topic], (topic, first_difference(got2[topic], expected[topic]))


@pytest.mark.slow
def test_sigkilled_recorder_leaves_a_bag_that_repair_recovers(tmp_path):
    bag = tmp_path / "killed"
    rec = start_recorder("/kill", bag, chunk_size=2048)
    messages = sample_messages()
    try:
        publish_all("/kill", rec, messages)
        time.sleep(0.5)
    finally:
        rec.kill()
        rec.communicate(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(EvaluationError, match="finger bag repair"):
        read_run(bag)
    summary = repair(bag)
    assert (bag / "metadata.yaml").is_file()
    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        count = sum(1 for conn, _t, raw in reader.messages() if ts.deserialize_cdr(raw, conn.msgtype) is not None)
    assert count > N  # every complete chunk survived: 2 kB chunks hold a few messages each
    assert count <= len(messages) and summary


def test_evaluator_refuses_truncated_and_foreign_bags_clearly(tmp_path):
    with pytest.raises(EvaluationError, match="no such bag"):
        read_run(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(EvaluationError, match="no .mcap file"):
        read_run(tmp_path / "empty")
    # a foreign bag: valid, but no finger topics
    from finger_common.bag import BagWriter
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__String as String
    with BagWriter(tmp_path / "foreign") as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.write("/chatter", get_typestore(Stores.ROS2_JAZZY).serialize_cdr(String(data="hi"), "std_msgs/msg/String"), 1)
    with pytest.raises(EvaluationError, match="no state topic"):
        read_run(tmp_path / "foreign")
    # a truncated copy of the reference bag
    src = next(REFERENCE_BAG.glob("*.mcap"))
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "metadata.yaml").write_text((REFERENCE_BAG / "metadata.yaml").read_text())
    (cut / src.name).write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(EvaluationError, match="repair"):
        read_run(cut)


def test_evaluation_of_the_reference_bag(tmp_path):
    rows = evaluate([REFERENCE_BAG, REFERENCE_BAG], tmp_path)
    m = rows["pi_reference"]
    assert m["samples"] == 101 and 0 < m["mean_abs_deg"] < 5 and m["max_abs_deg"] >= m["mean_abs_deg"]
    assert rows["pi_reference (2)"] == m
    for name in ("evaluation.md", "evaluation.csv", "evaluation.png"):
        assert (tmp_path / name).stat().st_size > 0
    run = read_run(REFERENCE_BAG)
    assert run.config["run_name"] == "pi_reference"
    assert {n["name"] for n in run.config["nodes"]} >= {"finger_sim", "pi_controller", "reference_publisher"}


def test_player_republishes_with_timing_and_a_remap():
    from finger_bringup.player_node import play

    node = rclpy.create_node("listener")
    got = []
    node.create_subscription(JointState, "/replay/state", lambda m: got.append(ri.read_state(m)), ri.CONTROL_QOS)
    import threading
    done = threading.Event()

    def spin():
        while not done.is_set():
            rclpy.spin_once(node, timeout_sec=0.02)

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    t0 = time.monotonic()
    player = rclpy.create_node("player")
    n = play(REFERENCE_BAG, rate=4.0, topics=["/finger/state"], remaps={"/finger": "/replay"}, node=player)
    elapsed = time.monotonic() - t0
    time.sleep(0.3)
    done.set()
    th.join()
    player.destroy_node()
    node.destroy_node()
    expected = read_run(REFERENCE_BAG)
    assert n == 101 and len(got) == 101
    assert [g[1] for g in got] == list(expected.theta)
    with open(next(REFERENCE_BAG.glob("*.mcap")), "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(topics=["/finger/state"])]
    span = (times[-1] - times[0]) * 1e-9
    assert math.isfinite(span) and elapsed >= 0.9 * span / 4.0  # paced by the recorded times


@pytest.mark.slow
def test_sigterm_closes_the_bag_properly(tmp_path):
    bag = tmp_path / "term"
    rec = start_recorder("/term", bag)
    try:
        publish_all("/term", rec, sample_messages()[:70])
        time.sleep(0.3)
    finally:
        rec.send_signal(signal.SIGTERM)
        rec.communicate(timeout=20)
    assert rec.returncode == 0
    with Reader(bag) as reader:  # metadata.yaml and summary written: a complete bag
        assert reader.message_count == 70


@pytest.mark.slow
def test_a_remapped_topic_is_stored_under_the_name_it_really_has(tmp_path):
    """`-r pressure_cmd:=lstm/pressure_cmd` records /swap/lstm/pressure_cmd, not /swap/pressure_cmd."""
    bag = tmp_path / "swap"
    rec = start_recorder("/swap", bag, remaps=["pressure_cmd:=lstm/pressure_cmd"])
    try:
        publish_all("/swap", rec, sample_messages()[:14], names={ri.PRESSURE_CMD: "lstm/pressure_cmd"})
        time.sleep(0.3)
    finally:
        rec.send_signal(signal.SIGINT)
        rec.communicate(timeout=20)
    with Reader(bag) as reader:
        topics = {c.topic for c in reader.connections}
    assert "/swap/lstm/pressure_cmd" in topics and "/swap/pressure_cmd" not in topics


@pytest.mark.slow
def test_a_sigkilled_recorder_loses_at_most_its_flush_period(tmp_path):
    """Large chunks (1 MiB) would hold the whole run in memory; the 0.2 s flush bounds the loss."""
    bag = tmp_path / "flushed"
    rec = start_recorder("/flush", bag, flush_period=0.2)
    try:
        publish_all("/flush", rec, sample_messages())
        time.sleep(1.0)  # more than the flush period after the last message
    finally:
        rec.kill()
        rec.communicate(timeout=10)
    summary = repair(bag)
    assert summary["message_count"] == len(sample_messages()), summary


def test_a_recorder_that_hears_nothing_says_so_and_exits_1(tmp_path):
    rec = start_recorder("/nobody_here", tmp_path / "empty", idle_timeout=2.0)
    out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 1, out
    assert "recorder: heard nothing on /clock, /diagnostics" in out and "is the graph running in /nobody_here?" in out
    assert (tmp_path / "empty" / "metadata.yaml").is_file(), "the (empty) bag is still closed properly"


class WaitingSimulatorSide:
    """What a waiting simulator and the reference publisher send before the loop starts: /clock at
    t = 0 and the reference of dt, with (or without) the one of t = 0."""

    def __init__(self, namespace):
        self.node = rclpy.create_node("simulator_side", namespace=namespace)
        self.clock = self.node.create_publisher(Clock, ri.CLOCK, ri.CONTROL_QOS)
        self.reference = self.node.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
        self.state = self.node.create_publisher(JointState, ri.STATE, ri.CONTROL_QOS)

    def matched(self):
        end = time.monotonic() + 20
        while time.monotonic() < end and not self.reference.get_subscription_count():
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return self.reference.get_subscription_count() > 0

    def tick(self, seconds, with_first):
        """Tick until the state is subscribed or ``seconds`` pass; whether it was subscribed."""
        from finger_sim.reference_node import RESEND_S

        end = time.monotonic() + seconds
        while time.monotonic() < end and not self.state.get_subscription_count():
            self.clock.publish(Clock(clock=ri.time_msg(0)))
            if with_first:
                self.reference.publish(ri.reference_msg(0, 0.05, [0.1, 0.2]))
            self.reference.publish(ri.reference_msg(50_000_000, 0.05, [0.2, 0.3]))
            rclpy.spin_once(self.node, timeout_sec=max(RESEND_S, 0.1))
        return self.state.get_subscription_count() > 0

    def check(self, listener: str, seconds_without_first: float):
        """The listener subscribes state only once the reference of t = 0 came."""
        try:
            assert self.matched(), f"{listener} did not subscribe"
            assert not self.tick(seconds_without_first, with_first=False), \
                "state subscribed with only the reference of dt heard"
            assert self.tick(20.0, with_first=True), "state not subscribed once the reference of t = 0 came"
        finally:
            self.node.destroy_node()


def test_state_waits_for_the_reference_of_a_tick_the_recorder_heard(tmp_path):
    """A waiting simulator ticks t = 0; the reference publisher answers with the references of 0 and
    dt, the repeat of 0 only RESEND_S later. A recorder that heard only the one of dt must not let
    the loop start: its first sample would be missing from the bag."""
    rec = start_recorder("/tick", tmp_path / "tick", topics="['/clock', 'reference', 'state']", match_timeout=60.0)
    try:
        WaitingSimulatorSide("/tick").check("recorder", 3.0)
    finally:
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=20)
    assert rec.returncode == 0, out


def test_the_monitor_waits_for_the_reference_of_a_tick_too():
    """`finger run --no-record` measures from the monitor: the same race would drop t = 0 there."""
    from finger_bringup.monitor_node import Monitor

    monitor = Monitor("/tick_monitor").start()
    try:
        WaitingSimulatorSide("/tick_monitor").check("monitor", 2.0)
    finally:
        monitor.stop()
