"""A stranger on the domain attacks a live, recorded lockstep run (issue 27), at seeded moments.

Keyed (the run's own key, as `finger run` makes it), the run ends with the calm run's figure to the
bit, the attack counted on /diagnostics; open, the bag is refused as contaminated or gives the calm
figure. Never a NaN figure, never a run refused as partial for a stranger's stamp. The plant is the
linear toy (physics is not under test) and one attacked graph takes every attack.

    ATTACK_SEED=s2 .venv/bin/python -m pytest -q -m "slow or not slow" src/finger_bringup/test/test_attacks.py
"""
from __future__ import annotations

import io
import json
import math
import os
import random
import threading
import time
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from finger_bringup.evaluate import EvaluationError, read_run  # noqa: E402
from finger_bringup.metrics import tracking_metrics  # noqa: E402
from finger_bringup.runs import describe_run, with_recorder, with_run_key  # noqa: E402
from finger_common import auth, cdr  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402
from finger_common.bag import BagReader  # noqa: E402
from finger_common.bag.marks import SIDE_PREFIX  # noqa: E402
from finger_common.launcher import Launcher, LaunchError  # noqa: E402
from finger_common.paths import child_env  # noqa: E402
from late_writers import ArmedListener  # noqa: E402

DT = 50_000_000
ATTACK_BY = 75
"""Every attack begins at a seeded step before this one."""
STEPS = 400
"""The run's steps: after the last attack begins, 325 steps (about a second here) for it to be
sent and heard whole. A loaded machine can starve the attacker's process: with 150 steps, the
300-command flood begun at step 70 outlasted the 80 steps left (docs/testing.md)."""
FAR = 50_000 * 1_000_000_000
SEED = os.environ.get("ATTACK_SEED", "s1")
ATTACKS = ("nan_state", "nan_reference", "seven_rad_reference", "huge_preview", "command_flood", "future_commands",
           "second_simulator", "stray_far_state", "bad_tags", "fake_diagnostics")


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def spec(namespace: str, bag: Path, key_folder: Path | None, **sim):
    s = describe_run(plant="linear", steps=STEPS, namespace=namespace).with_overrides(name=namespace.strip("/"))
    # the controller, the recorder and the attacker's listener; a loaded machine must not hold a pressure
    s = s.with_parameters("finger_sim", {"start_after_subscribers": 3, "lockstep_timeout": 60.0,
                                         "timeout_policy": "stop", "mesh_every": 0, **sim})
    s = with_recorder(s, bag, "")
    return with_run_key(s, key_folder) if key_folder is not None else s


class Attacker(ArmedListener):
    """Listens to the loop (its own thread) and, at seeded steps, sends each attack at the stamps
    where it would hurt most: the loop's next state's."""

    loop_nodes = ("finger_sim", "pi_controller", "reference_publisher", "recorder")

    def __init__(self, namespace: str, hostile: bool):
        super().__init__(namespace)
        rng = random.Random(f"{SEED}-{namespace}")
        self.moments = {name: rng.randrange(4, ATTACK_BY) for name in ATTACKS} if hostile else {}
        self.done: set[str] = set()
        self.latest, self.copied = -1, 0
        self.diagnostics: list = []
        self.listener.create_subscription(JointTrajectory, ri.REFERENCE, self._on_reference, ri.CONTROL_QOS, raw=True)
        self.listener.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: self.diagnostics.extend(m.status),
                                          ri.LATEST_QOS)
        self.hostile = hostile
        self.huge = ri.reference_msg(0, 0.05, [0.2] * 100_000) if hostile else None  # built ahead: it takes 0.5 s

    def make_writers(self, writers):
        q = ri.CONTROL_QOS
        self.state = writers.create(JointState, ri.STATE, q)
        self.ref = writers.create(JointTrajectory, ri.REFERENCE, q)
        self.cmd = writers.create(FluidPressure, ri.PRESSURE_CMD, q)
        self.clock = writers.create(Clock, ri.CLOCK, q)
        self.tick = writers.create(Header, auth.CLOCK_TAG, q)
        self.diag = writers.create(DiagnosticArray, ri.DIAGNOSTICS, ri.LATEST_QOS)

    def on_armed(self):
        """The state reader the simulator waits for: no attack before the loop's nodes and the
        recorder hear it."""
        self.listener.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS, raw=True)

    def _on_state(self, data: bytes):
        try:
            read = cdr.read_state(data)
        except ValueError:
            return
        if read is not None and read[0] < FAR and auth.run_of(auth.read_frame(data)) not in ("", "f" * 16):
            self.latest = max(self.latest, read[0])

    def _on_reference(self, data: bytes):
        """NaN copies of the run's first real references, at their stamps (the loop's first second)."""
        try:
            read = cdr.read_reference(data)
        except ValueError:
            return
        if self.hostile and self.armed and read is not None and self.copied < 20 and not math.isnan(read[1][0]):
            self.copied += 1
            self.ref.publish(ri.reference_msg(read[0], 0.05, [math.nan] * len(read[1])))

    def attack(self, stop):
        try:
            while not stop.is_set():
                time.sleep(0.002)
                k = self.latest // DT
                for name, at in self.moments.items():
                    if name not in self.done and k >= at:
                        getattr(self, name)((k + 1) * DT)
                        if self.latest // DT < STEPS:  # sent while the loop still ran
                            self.done.add(name)
        except Exception as exc:
            self.failure = repr(exc)

    # ---- the attacks (issue 27's list) -----------------------------------------------------
    def nan_state(self, t):
        self.state.publish(ri.state_msg(t, math.nan, 0.0, 0.0))

    def nan_reference(self, t):
        self.ref.publish(ri.reference_msg(t, 0.05, [math.nan, math.nan]))

    def seven_rad_reference(self, t):
        self.ref.publish(ri.reference_msg(t, 0.05, [7.0, 7.0]))

    def huge_preview(self, t):
        """3.2 MB: its publication holds a thread for about a second, so it has one of its own."""
        self.huge.header.stamp = ri.time_msg(t)
        threading.Thread(target=self.ref.publish, args=(self.huge,)).start()

    def command_flood(self, t):
        for i in range(300):  # valid-looking pressures at the stamps of the loop's last and next states
            self.cmd.publish(ri.pressure_msg(t - DT * (i % 2), 1e3 * (i % 20)))

    def future_commands(self, t):
        for j in range(1, 4):
            self.cmd.publish(ri.pressure_msg(t + j * DT, 2.2e4))

    def second_simulator(self, t):
        """Another simulator's start (another XDG_RUNTIME_DIR: no claim sees it): its t = 0 state,
        tick and signed-looking tick, under a run id of its own."""
        m = ri.state_msg(0, 0.1, 0.0, 0.0)
        m.header.frame_id = auth.run_frame("f" * 16)
        for _ in range(3):
            self.state.publish(m)
            self.clock.publish(Clock(clock=ri.time_msg(0)))
            self.tick.publish(Header(stamp=ri.time_msg(0), frame_id=auth.PLACEHOLDER))

    def stray_far_state(self, t):
        self.state.publish(ri.state_msg(t + FAR, 0.4, 0.0, 0.0))

    def bad_tags(self, t):
        """Tags that do not parse and tags that are forged, on a state, a reference and a command."""
        for frame in ("hmac1:zz", auth.PLACEHOLDER):
            m = ri.state_msg(t, 0.2, 0.0, 0.0)
            m.header.frame_id = frame
            self.state.publish(m)
            r = ri.reference_msg(t, 0.05, [0.25, 0.25])
            r.header.frame_id = frame
            self.ref.publish(r)
            c = ri.pressure_msg(t - DT, 1.9e4)
            c.header.frame_id = frame
            self.cmd.publish(c)

    def fake_diagnostics(self, t):
        """The simulator's name with a step count far past the run's end (a stray for the evaluation)."""
        ns = self.listener.get_namespace()
        self.diag.publish(ri.diagnostics_msg(t + FAR, f"{ns}/finger_sim", 0, "done after 1000000 steps",
                                             {"step": 1_000_000, "sim_time": "50000.000"}))


def run(tmp: Path, namespace: str, keyed: bool, hostile: bool):
    bag = tmp / namespace.strip("/")
    folder = tmp / f"key-{namespace.strip('/')}"
    folder.mkdir(mode=0o700)
    attacker, out = Attacker(namespace, hostile), io.StringIO()
    with attacker.serving(attacker.attack):
        with Launcher(spec(namespace, bag, folder if keyed else None), env=child_env(), output=out) as launcher:
            launcher.run(timeout=240)
        time.sleep(0.3)
    assert attacker.failure is None, attacker.failure
    assert "Traceback" not in out.getvalue(), out.getvalue()[-3000:]
    return bag, attacker, out.getvalue()


def figure(r) -> float:
    return tracking_metrics(r.t, r.theta, r.theta_ref, r.pressure)["mean_abs_deg"]


@pytest.fixture(scope="module")
def calm(tmp_path_factory):
    bag, _, _ = run(tmp_path_factory.mktemp("calm"), "/calm", keyed=True, hostile=False)
    r = read_run(bag)
    assert r.authenticated and r.coverage.complete and len(r.t) == STEPS + 1
    return r


@pytest.mark.slow
def test_a_keyed_run_under_every_attack_gives_the_calm_figure_to_the_bit_and_counts_the_attack(calm, tmp_path):
    bag, attacker, out = run(tmp_path, "/keyed", keyed=True, hostile=True)
    assert attacker.done == set(ATTACKS), f"attacks sent: {sorted(attacker.done)}"
    r = read_run(bag)
    assert r.authenticated and not r.contamination and r.coverage.complete
    assert (r.theta.tobytes(), r.theta_ref.tobytes(), r.pressure.tobytes()) == \
        (calm.theta.tobytes(), calm.theta_ref.tobytes(), calm.pressure.tobytes())
    assert figure(r) == figure(calm) and math.isfinite(figure(r))
    # the bag keeps the strangers' messages, on side channels a stock reader opens
    topics = BagReader(bag).topics()
    for topic in ("/keyed/state", "/keyed/reference", "/keyed/pressure_cmd", "/diagnostics"):
        assert SIDE_PREFIX + topic in topics, sorted(topics)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    moved = json.loads(meta["finger_authentication"])
    assert moved["mode"] == "authenticated" and moved["unauthenticated"][SIDE_PREFIX + "/keyed/pressure_cmd"] >= 300
    # counted on /diagnostics by the simulator (commands), the controller and the reference publisher
    last = {}
    for s in attacker.diagnostics:
        last.setdefault(s.name, {}).update({kv.key: kv.value for kv in s.values})
    sim, pi, refs = last["/keyed/finger_sim"], last["/keyed/pi_controller"], last["/keyed/reference_publisher"]
    assert int(sim.get("unauthenticated_unsigned", 0)) >= 300 and int(sim.get("unauthenticated_malformed", 0)) >= 1, sim
    assert int(sim.get("unauthenticated_forged", 0)) >= 1, sim
    assert int(pi["refused_unauthenticated"]) >= 8, pi
    assert int(refs.get("unauthenticated_forged", 0)) >= 1, refs
    assert int(sim["refused"]) == 0, "no stranger's command reached the lockstep rules"


@pytest.mark.slow
def test_an_open_run_under_every_attack_is_refused_as_contaminated_or_gives_the_calm_figure(calm, tmp_path):
    bag, attacker, _ = run(tmp_path, "/open", keyed=False, hostile=True)
    assert attacker.done == set(ATTACKS)
    try:
        r = read_run(bag)
    except EvaluationError as exc:
        message = str(exc)
        assert "contaminated" in message and "partial" not in message and "\n" not in message, message
        assert "/open/state" in message and "writers" in message, message
        r = read_run(bag, allow_contaminated=True)
        assert r.name.endswith("(CONTAMINATED)") and r.contamination
    else:
        assert figure(r) == figure(calm)
    assert r.coverage.complete, "a stranger's stray stamps never make a whole run partial"
    assert math.isfinite(figure(r)) and r.ignored.get("stray", 0) >= 1 and r.ignored.get("invalid", 0) >= 3


def test_a_key_file_that_cannot_be_used_stops_the_node_with_one_line(tmp_path):
    """Missing, or readable by others: the node says so in one line (exit 2); the launcher names it."""
    for problem in ("missing", "mode"):
        folder = tmp_path / f"key-{problem}"
        folder.mkdir(mode=0o700)
        s = with_run_key(describe_run(plant="linear", steps=5, namespace=f"/bad_{problem}"), folder)
        key = Path(s.node("finger_sim").parameters[-1][auth.KEY_PARAMETER])
        if problem == "missing":
            key.unlink()
        else:
            key.chmod(0o644)
        with pytest.raises(LaunchError) as caught, Launcher(s, env=child_env(), output=io.StringIO()) as launcher:
            launcher.run(timeout=120)
        tail = [line for line in launcher.tail(caught.value.node) if "run_key_file" in line]
        assert caught.value.returncode == 2 and "Traceback" not in "\n".join(launcher.tail(caught.value.node))
        assert tail and ("no such key file" if problem == "missing" else "lets others read it") in tail[-1], tail


@pytest.mark.slow
def test_a_run_with_half_its_nodes_open_stops_in_one_line_and_keeps_its_bag(tmp_path):
    """A controller started without the key (a user's own node): the simulator refuses its commands
    and, at its start-up timeout, says why; the recorder still closes the bag."""
    folder = tmp_path / "key"
    folder.mkdir(mode=0o700)
    bag = tmp_path / "half"
    s = spec("/half", bag, folder, startup_timeout=4.0, start_after_subscribers=2)
    s = s.with_parameters("pi_controller", {auth.KEY_PARAMETER: ""})
    with pytest.raises(LaunchError) as caught, Launcher(s, env=child_env(), output=io.StringIO()) as launcher:
        launcher.run(timeout=120)
    assert caught.value.node == "finger_sim" and caught.value.returncode == 1
    said = [line for line in launcher.tail("finger_sim") if "started open" in line]
    assert said and "without this run's tag" in said[-1], launcher.tail("finger_sim")
    assert (bag / "metadata.yaml").is_file(), "the bag is kept, closed"
