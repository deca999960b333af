"""Hostile messages into a live lockstep loop: the run ends as it would have without them, to the bit."""
from __future__ import annotations

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from finger_common import cdr  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402
from finger_common.launcher import Launcher  # noqa: E402
from finger_common.paths import child_env, config_dir  # noqa: E402
from finger_common.run_spec import parse_run_spec  # noqa: E402
from finger_sim.config import LINEAR  # noqa: E402
from late_writers import ArmedListener  # noqa: E402

DT = 50_000_000
STEPS = 80
FUTURE = 50_000 * 1_000_000_000


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def spec(namespace):
    nodes = [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                  parameters=["finger_sim.yaml", {**LINEAR, "mesh_every": 0, "max_steps": STEPS,
                                                  "start_after_subscribers": 2,
                                                  # a loaded machine must not turn into a held pressure
                                                  "lockstep_timeout": 60.0, "timeout_policy": "stop"}]),
             dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                  parameters=["reference_publisher.yaml"]),
             dict(name="pi_controller", package="fmc_controller", executable="pi_controller",
                  parameters=["pi_controller.yaml", {"simulator_dt": 0.05, "simulator_p_max": 25e3}])]
    return parse_run_spec(dict(run=dict(name="hostile", namespace=namespace, ends_with="finger_sim"), nodes=nodes),
                          config_dir())


class Attacker(ArmedListener):
    """Listens to the loop (states, commands, diagnostics; its own node and thread, so a slow
    publication cannot make it miss a command) and, if hostile, at each step from the 20th sends
    NaN, inf and absurd references and states, a 10^5-point preview, and a /clock and a state
    50 000 s ahead, at the stamp of the loop's next state, where they would hurt most."""

    loop_nodes = ("finger_sim", "pi_controller", "reference_publisher")

    def __init__(self, namespace, hostile):
        super().__init__(namespace)
        self.hostile, self.sent, self.latest = hostile, 0, -1
        self.writers = {}
        self.states, self.commands, self.diagnostics = {}, {}, []
        self.listener.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: self.diagnostics.extend(m.status),
                                          ri.LATEST_QOS)
        # raw, read as the nodes read them: the attacker's bytes that do not parse are skipped here too
        self.listener.create_subscription(FluidPressure, ri.PRESSURE_CMD, self._on_command, ri.CONTROL_QOS, raw=True)

    def make_writers(self, writers):
        self.ref = writers.create(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
        self.state = writers.create(JointState, ri.STATE, ri.CONTROL_QOS)
        self.clock = writers.create(Clock, ri.CLOCK, ri.CONTROL_QOS)
        self.cmd = writers.create(FluidPressure, ri.PRESSURE_CMD, ri.CONTROL_QOS)

    def on_armed(self):
        """The state reader the simulator waits for: no volley before the loop's readers hear it.
        This listener's own command reader may still match the controller's writer late: the
        first commands can be missed here, the states cannot (the simulator waits for it)."""
        self.listener.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS, raw=True)

    @staticmethod
    def _read(read, data):
        try:
            return read(data)
        except ValueError:
            return None

    def _on_state(self, data):
        read = self._read(cdr.read_state, data)
        if read is not None and read[0] < FUTURE:
            self.latest = max(self.latest, read[0])
            if math.isfinite(read[1]):  # the attacker's own are NaN, inf or 50 000 s ahead
                self.states.setdefault(*read)

    def _on_command(self, data):
        read = self._read(cdr.read_pressure, data)
        if read is not None:
            self.commands.setdefault(*read)

    def attack(self, stop):
        attacked = -1
        while not stop.is_set():
            time.sleep(0.002)
            k = self.latest // DT
            if k >= 20 and not self.writers:
                self.writers = self._loop_writers(ri.STATE, ri.PRESSURE_CMD, ri.REFERENCE, ri.CLOCK)
            if self.hostile and 20 <= k <= STEPS - 10 and k != attacked:  # one volley per step of the loop
                self._send((k + 1) * DT)
                attacked = k

    def _loop_writers(self, *topics: str) -> dict[str, list[tuple[str, float]]]:
        """{topic: [(writer's node, liveliness lease [s])]} of the loop's topics, the attacker's left out."""
        writers = {}
        for topic in topics:
            infos = self.listener.get_publishers_info_by_topic(self.listener.resolve_topic_name(topic))
            writers[topic] = [(i.node_name, i.qos_profile.liveliness_lease_duration.nanoseconds * 1e-9)
                              for i in infos if i.node_name != "attacker"]
        return writers

    def _send(self, now):
        for pub in (self.ref, self.state, self.cmd):  # bytes that do not parse: big-endian junk, cut short
            pub.publish(b"\x00\x00\x00\x00" + b"\xff" * 40)
            pub.publish(b"\x00\x01\x00\x00\x01")
        self.clock.publish(b"\x00\x01\x00\x00\x01")  # a Clock has a fixed size: DDS sends no more than 12 bytes
        self.ref.publish(ri.reference_msg(now, 0.05, [float("nan"), 0.3]))
        self.ref.publish(ri.reference_msg(now, 0.05, [1e300, 0.3]))
        if now // DT == STEPS - 9:  # 3.2 MB: its publication holds this node over a second, so last
            self.ref.publish(ri.reference_msg(now, 0.05, [0.2] * 100_000))
        self.ref.publish(ri.reference_msg(now + FUTURE, 0.05, [0.2, 0.2]))
        self.state.publish(ri.state_msg(now, float("nan"), 0.0, 0.0))
        self.state.publish(ri.state_msg(now, float("inf"), 0.0, 0.0))
        self.clock.publish(Clock(clock=ri.time_msg(now + FUTURE)))
        self.state.publish(ri.state_msg(now + FUTURE, 0.5, 0.0, 0.0))
        self.sent += 1


def run(namespace, hostile):
    attacker = Attacker(namespace, hostile)
    with attacker.serving(attacker.attack):
        with Launcher(spec(namespace), env=child_env()) as launcher:
            t0 = time.monotonic()
            launcher.run(timeout=120)
            wall = time.monotonic() - t0
        time.sleep(0.3)
    return attacker, wall


@pytest.mark.slow
def test_nan_absurd_future_and_oversized_messages_change_nothing():
    """The simulator is deterministic in lockstep: the same tip angle at every stamp, to the bit, is
    the same commands; and the commands heard are the same at every stamp heard in both runs."""
    calm, calm_wall = run("/calm", hostile=False)
    hostile, wall = run("/hostile", hostile=True)
    assert calm.failure is None and hostile.failure is None, (calm.failure, hostile.failure)
    # the loop's writers offer a lease: a stranger's content-filtered reader cannot crash them
    # (ri.CONTROL_WRITER_QOS; test_content_filter.py)
    lease = ri.WRITER_LEASE_S
    assert calm.writers == {ri.STATE: [("finger_sim", lease)], ri.PRESSURE_CMD: [("pi_controller", lease)],
                            ri.REFERENCE: [("reference_publisher", lease)], ri.CLOCK: [("finger_sim", lease)]}, calm.writers
    assert hostile.sent >= 10, f"the attack ran {hostile.sent} times"
    assert sorted(calm.states) == [k * DT for k in range(STEPS + 1)]
    assert hostile.states == calm.states, "the attack changed the run"
    for run_ in (calm, hostile):  # every command from the first heard, the last state's answer too
        heard = sorted(s for s in run_.commands if s < FUTURE)
        assert len(heard) > STEPS // 2 and heard == list(range(heard[0], (STEPS + 1) * DT, DT)), heard
    both = set(calm.commands) & set(hostile.commands)
    assert {s: calm.commands[s] for s in both} == {s: hostile.commands[s] for s in both}, "the answers changed"
    refusals = [s for s in hostile.diagnostics if any(kv.key.startswith("refused_") for kv in s.values)]
    assert refusals and refusals[-1].name.endswith("pi_controller")
    # the simulator counted the commands that did not parse (two a volley; none reached it in the calm run)
    sim = [{kv.key: kv.value for kv in s.values} for s in hostile.diagnostics if s.name.endswith("/finger_sim")]
    assert sim and int(sim[-1]["refused"]) >= 2 * hostile.sent, (sim[-1:], hostile.sent)
    assert wall < 3 * calm_wall + 5, (wall, calm_wall)


def play_clock(ns: str, ticks) -> tuple[list[int], str, int, list[float], list[float]]:
    """Publish /clock ``ticks`` (a list of (tick, copies, answered)) to a reference publisher of its
    own, each tick's copies at once, then wait 0.5 s: from the sending, or for an ``answered`` tick
    from when the reference of the next tick (sent ahead) came, so that the publisher itself sees
    its ticks at least 0.5 s apart however late a loaded machine delivers them (a wait of 10 s at
    most: a late answer is not what these tests check); returns the stamps of the
    references it published, when each came (monotonic s), its output, its exit code and how long
    each tick's copies took to send [s]."""
    import os
    import subprocess

    from finger_common.launcher import find_executable

    proc = subprocess.Popen([str(find_executable("finger_sim", "reference_publisher")), "--ros-args",
                             "-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock"], env={**os.environ, **child_env()},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
    node = rclpy.create_node("clock_faker", namespace=ns)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    stamps, heard_at = [], []

    def heard(m: JointTrajectory) -> None:
        stamps.append(ri.stamp_ns(m.header.stamp))
        heard_at.append(time.monotonic())

    node.create_subscription(JointTrajectory, ri.REFERENCE, heard, ri.CONTROL_QOS)
    clock = node.create_publisher(Clock, "clock", ri.CONTROL_QOS)
    try:
        end = time.monotonic() + 30
        while clock.get_subscription_count() == 0 or node.count_publishers(ri.REFERENCE) == 0:
            assert time.monotonic() < end and proc.poll() is None, "the reference publisher did not come up"
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)  # its subscription matched ours too
        sending = []
        for tick, copies, answered in ticks:
            began, heard = time.monotonic(), len(stamps)
            for _ in range(copies):
                clock.publish(Clock(clock=ri.time_msg(tick)))
            sending.append(time.monotonic() - began)
            settled, end = (None if answered else began + 0.5), began + 10
            while time.monotonic() < end and (settled is None or time.monotonic() < settled):
                executor.spin_once(timeout_sec=0.02)
                if settled is None and tick + DT in stamps[heard:]:
                    settled = time.monotonic() + 0.5
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    return stamps, heard_at, out, proc.returncode, sending


def test_the_reference_publisher_ignores_a_clock_from_the_future_and_follows_a_restart():
    """A /clock tick 50 000 s ahead is no simulator's (it steps by dt): no reference for it; a tick
    back at 0 is a restarted simulator or a replayed clock: followed, and the loop's next tick, 20 s
    after it, still is."""
    # the loop at 20 s, a fake tick, the loop, an old tick (a restart, or a replayed bag's clock), the loop
    stamps, _, out, code, _ = play_clock("/future_clock", [(t, 1, t < FUTURE) for t in (400 * DT, 400 * DT + FUTURE, 401 * DT, 0, 402 * DT)])
    assert sorted(set(stamps)) == [0, DT, 400 * DT, 401 * DT, 402 * DT, 403 * DT], (stamps, out)
    assert "ignored a /clock tick 50000 s ahead of the last (1 so far)" in out and code == 0, out


def test_a_flood_of_one_repeated_tick_gets_each_reference_once_and_a_waiting_simulator_its_again():
    """The first tick a fake one, then 2 000 copies of it at once: its two references go out once,
    not 4 000 times for every controller to read. The loop's ticks are served, and its tick seen
    again 0.5 s later (a simulator republishing while it waits) gets its reference again."""
    from finger_sim.reference_node import RESEND_S

    ticks = [(FUTURE, 1, True), (FUTURE, 2000, False), (400 * DT, 1, True), (401 * DT, 1, True), (401 * DT, 1, True)]
    stamps, heard_at, out, code, sending = play_clock("/repeated_clock", ticks)
    fake = [s for s in stamps if s >= FUTURE]
    assert set(fake) == {FUTURE, FUTURE + DT}
    # at most once a RESEND_S while the copies came or were read, whatever their number (it was
    # once each); a loaded reader reads them for longer than they took to send
    came = [t for s, t in zip(stamps, heard_at) if s >= FUTURE]
    most = 2 + int(max(sending[1], came[-1] - came[0]) / RESEND_S) + 1
    assert fake.count(FUTURE) <= most and fake.count(FUTURE + DT) <= most, (len(fake), sending[1], came[-1] - came[0])
    real = [s for s in stamps if s < FUTURE]
    # the publisher sees its ticks 0.5 s apart (play_clock), so the one sent ahead (401) goes again
    # at its own tick
    assert real == [400 * DT, 401 * DT, 401 * DT, 402 * DT, 401 * DT, 402 * DT], (real, out)
    assert code == 0, out


class LoneController:
    """A PI controller in its own process, alone in ``ns`` with a node of the test's: ``node``,
    ``spin(seconds)``, and its output in ``out`` once the ``with`` block is left."""

    def __init__(self, ns: str, *ros_args: str):
        import os
        import subprocess

        from finger_common.launcher import find_executable

        self.proc = subprocess.Popen(
            [str(find_executable("fmc_controller", "pi_controller")), "--ros-args", "-r", f"__ns:={ns}",
             "--params-file", str(config_dir() / "pi_controller.yaml"),
             "-p", "simulator_dt:=0.05", "-p", "simulator_p_max:=25000.0", *ros_args],
            env={**os.environ, **child_env()}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, text=True)
        self.node = rclpy.create_node("test_peer", namespace=ns)
        self.executor = SingleThreadedExecutor(context=self.node.context)
        self.executor.add_node(self.node)
        self.out = ""

    def __enter__(self):
        end = time.monotonic() + 30
        while not (self.node.count_subscribers(ri.STATE) and self.node.count_subscribers(ri.REFERENCE)
                   and self.node.count_publishers(ri.PRESSURE_CMD)):
            assert time.monotonic() < end and self.proc.poll() is None, "the controller did not come up"
            self.spin(0.05)
        self.spin(0.5)  # its subscriptions matched the test's publishers too
        return self

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def __exit__(self, *exc):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.proc.terminate()
        self.out, _ = self.proc.communicate(timeout=20)


def test_a_clock_jumping_ahead_and_back_does_not_make_a_controller_report_at_every_tick():
    """Its refusals are reported at most once a wall second: the report's timer on the node's own
    (sim) clock fired at every fake tick 50 000 s ahead and every real one after it. And the
    controller does not listen to /clock at all (its time is the states it answers)."""
    import math

    ns = "/jumping_clock"
    reports = []
    with LoneController(ns, "-r", f"/clock:={ns}/clock") as pi:
        pi.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: reports.extend(m.status), ri.LATEST_QOS)
        clock = pi.node.create_publisher(Clock, "clock", ri.CONTROL_QOS)
        ref = pi.node.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
        pi.spin(0.5)
        assert clock.get_subscription_count() == 0, "the controller subscribes to /clock"
        began, k = time.monotonic(), 0
        while time.monotonic() - began < 3.0:
            k += 1
            clock.publish(Clock(clock=ri.time_msg(k * DT)))
            clock.publish(Clock(clock=ri.time_msg(k * DT + FUTURE)))
            ref.publish(ri.reference_msg(k * DT, 0.05, [math.nan, 0.1]))  # a refusal: something to report
            pi.executor.spin_once(timeout_sec=0.001)
        lasted = time.monotonic() - began
        pi.spin(1.5)
    assert k > 100, k
    assert 1 <= len(reports) <= lasted + 2.5, (len(reports), k, pi.out[-2000:])
    assert all(s.name == f"{ns}/pi_controller" for s in reports)


def test_copies_of_an_answered_state_get_its_answer_at_most_every_reanswer_period():
    """A stranger's state and reference stamped 50 000 s ahead, before any real one, are answered
    (no node can tell them from a simulator's that far into a run); 2 000 copies of that state then
    get the answer again at most once a REANSWER_S, not 2 000 times."""
    from finger_common.controller_node import REANSWER_S

    answers = []
    with LoneController("/copied_state", "-p", "use_sim_time:=false") as pi:
        pi.node.create_subscription(FluidPressure, ri.PRESSURE_CMD,
                                    lambda m: answers.append(ri.stamp_ns(m.header.stamp)), ri.CONTROL_QOS)
        state = pi.node.create_publisher(JointState, ri.STATE, ri.CONTROL_QOS)
        ref = pi.node.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
        pi.spin(0.5)
        ref.publish(ri.reference_msg(FUTURE, 0.05, [0.2, 0.2]))
        state.publish(ri.state_msg(FUTURE, 0.1, 0.0, 0.0))
        end = time.monotonic() + 5
        while not answers and time.monotonic() < end:
            pi.executor.spin_once(timeout_sec=0.02)
        began = time.monotonic()
        for _ in range(2000):
            state.publish(ri.state_msg(FUTURE, 0.1, 0.0, 0.0))
        lasted = time.monotonic() - began
        pi.spin(1.0)
    assert answers and set(answers) == {FUTURE}, (answers[:5], pi.out[-2000:])
    assert len(answers) <= 2 + (lasted + 1.0) / REANSWER_S, (len(answers), lasted)


def answers_to(pi: LoneController, stream) -> list[tuple[int, float]]:
    """Send ``stream`` ((stamp, reference, tip angle) each) to ``pi``, each step once the last was
    answered; its answers (stamp, pressure), in order."""
    answers = []
    pi.node.create_subscription(FluidPressure, ri.PRESSURE_CMD,
                                lambda m: answers.append((ri.stamp_ns(m.header.stamp), m.fluid_pressure)), ri.CONTROL_QOS)
    state = pi.node.create_publisher(JointState, ri.STATE, ri.CONTROL_QOS)
    ref = pi.node.create_publisher(JointTrajectory, ri.REFERENCE, ri.CONTROL_QOS)
    pi.spin(0.5)
    for stamp, reference, angle in stream:  # as in the loop: the state, then the reference its tick brings
        end, sent = time.monotonic() + 10, -math.inf
        while not any(s == stamp for s, _ in answers) and time.monotonic() < end:
            # sent again while unanswered, as the loop does (the simulator republishes its state, the
            # reference publisher then resends): the two topics' messages may arrive in either order,
            # and a new loop's reference that comes before its state is refused as far from the loop
            if time.monotonic() - sent > 0.2:
                state.publish(ri.state_msg(stamp, angle, 0.0, 0.0))
                ref.publish(ri.reference_msg(stamp, 0.05, [reference, reference]))
                sent = time.monotonic()
            pi.executor.spin_once(timeout_sec=0.01)
    return answers


def test_a_coherent_fake_stream_before_the_loop_leaves_nothing_in_the_controllers_memory():
    """A stranger's state and reference stamped 50 000 s ahead, before the loop's first state, are
    answered (nothing tells them from a simulator's): the PI integrates their error. The loop's
    first state, 50 000 s back, is a new simulator's: the memory starts over, and the loop gets the
    answers a fresh PI gives it, to the bit (before, the fake step's error stayed in the integral)."""
    real = [(k * DT, 0.3, 0.01 * k) for k in range(6)]
    with LoneController("/coherent_fake", "-p", "use_sim_time:=false") as faked:
        attacked = answers_to(faked, [(FUTURE, 1.0, 0.1)] + real)
    with LoneController("/coherent_calm", "-p", "use_sim_time:=false") as fresh:
        calm = answers_to(fresh, real)
    assert [s for s, _ in calm] == [s for s, _, _ in real], calm
    assert attacked[0][0] == FUTURE and attacked[1:] == calm, (attacked, calm)
    assert ("a new simulator run (or a replayed clock; the loop's time went back 50000 s): controller memory "
            "cleared (1 so far)") in faked.out, faked.out


def test_a_sim_time_node_follows_the_stamps_it_accepts_and_not_clock():
    from rclpy.parameter import Parameter

    node = rclpy.create_node("follower", namespace="/follow",
                             parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
    try:
        assert any(s.topic_name == "/clock" for s in node.subscriptions)  # rclpy's TimeSource
        follow = ri.follow_loop_time(node)
        assert not any(s.topic_name == "/clock" for s in node.subscriptions)
        follow(123 * DT)
        assert node.get_clock().now().nanoseconds == 123 * DT
        assert node.get_parameter("use_sim_time").value is True
    finally:
        node.destroy_node()
    wall = rclpy.create_node("wall", namespace="/follow")
    try:
        before = wall.get_clock().now().nanoseconds
        ri.follow_loop_time(wall)(5)
        assert wall.get_clock().now().nanoseconds >= before  # the system clock, untouched
    finally:
        wall.destroy_node()
