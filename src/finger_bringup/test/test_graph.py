"""Integration tests: the real nodes as separate processes over DDS, in their own domain."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.paths import child_env, config_dir  # noqa: E402
from finger_common.launcher import Launcher, LaunchError  # noqa: E402
from finger_bringup.metrics import tracking_metrics  # noqa: E402
from finger_bringup.monitor_node import Monitor  # noqa: E402
from finger_common.run_spec import parse_run_spec  # noqa: E402

SLOW_SINE = "{kind: sine, amplitude: 0.2, offset: 0.6, frequency: 0.1, duration: 60}"


def shipped_p_max() -> float:
    """The shipped simulator params file's pressure limit [Pa]."""
    from finger_sim import FingerConfig

    return FingerConfig.from_params_file(config_dir() / "finger_sim.yaml").limits.p_max


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def spec(namespace, sim=None, controllers=("pi_controller",), reference=True, name="test"):
    """A run description: the simulator, the reference publisher and PI controllers by name."""
    nodes = [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                  parameters=["finger_sim.yaml", {"mesh_every": 0, **(sim or {})}])]
    if reference:
        nodes.append(dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                          parameters=["reference_publisher.yaml", {"trajectory": SLOW_SINE}]))
    for c in controllers:
        nodes.append(dict(name=c, package="fmc_controller", executable="pi_controller",
                          parameters=["pi_controller.yaml"]))
    return parse_run_spec(dict(run=dict(name=name, namespace=namespace, ends_with="finger_sim"), nodes=nodes),
                          config_dir())


class Probe:
    """A test-side node: collects diagnostics and states, publishes commands like a stranger."""

    def __init__(self, namespace):
        self.node = rclpy.create_node("probe", namespace=namespace)
        self.diagnostics, self.states, self.commands = [], {}, {}
        self.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: self.diagnostics.extend(m.status),
                                      ri.LATEST_QOS)
        self.node.create_subscription(JointState, ri.STATE, self._on_state, ri.CONTROL_QOS)
        self.pub = self.node.create_publisher(FluidPressure, ri.PRESSURE_CMD, ri.CONTROL_QOS)

    def _on_state(self, m):
        ns, theta = ri.read_state(m)
        self.states[ns] = (theta, m.effort[0])

    def listen(self, topic, key):
        self.commands[key] = {}
        self.node.create_subscription(FluidPressure, topic, lambda m: self.commands[key].__setitem__(
            ri.stamp_ns(m.header.stamp), m.fluid_pressure), ri.CONTROL_QOS)

    def spin_until(self, condition, timeout=20.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if condition():
                return True
        return False

    def messages(self, level=None):
        return [s.message for s in self.diagnostics if level is None or s.level == level]

    def close(self):
        self.node.destroy_node()


def run_and_monitor(run_spec, timeout=60.0):
    monitor = Monitor(run_spec.namespace).start()
    try:
        run_spec = run_spec.with_parameters("finger_sim", {"start_after_subscribers": 2})
        with Launcher(run_spec, env=child_env()) as launcher:
            launcher.run(timeout=timeout)
        time.sleep(0.1)
        return monitor.series()
    finally:
        monitor.stop()


@pytest.mark.slow
def test_lockstep_is_repeatable_to_the_bit_and_the_pi_tracks_a_slow_reference():
    s = spec("/repeat", sim={"max_steps": 120})
    first, second = run_and_monitor(s), run_and_monitor(s)
    assert len(first[0]) == 121
    for a, b in zip(first, second):
        assert np.array_equal(a, b)
    t, theta, ref, u = first
    m = tracking_metrics(t[t >= 2.0], theta[t >= 2.0], ref[t >= 2.0], u[t >= 2.0])
    # the shipped PI on the physical finger, 2-6 s of the test reference: measured 0.579 deg mean, 1.25 max
    assert m["mean_abs_deg"] < 1.0 and m["max_abs_deg"] < 2.5, m


@pytest.mark.slow
def test_the_physical_model_runs_as_a_node_and_reports_contact_on_diagnostics():
    """Quadratic triangles, wall contact and SDIRK2 set as ROS parameters; the walls touch at
    10 kPa and the simulator reports its contact force, pressure and gap on /diagnostics."""
    s = spec("/physical", sim={"startup_timeout": 60.0, "mesh_order": 2, "mesh_nodes": 1100, "contact.enabled": True,
                               "solver.scheme": "sdirk2", "limits.p_max": 10000.0, "diagnostics_every": 1},
             controllers=(), reference=False)
    probe = Probe("/physical")
    try:
        with Launcher(s, env=child_env()).start():
            assert probe.spin_until(lambda: 0 in probe.states, timeout=60.0), "no first state"
            dt_ns = 50_000_000
            for k in range(12):
                probe.pub.publish(ri.pressure_msg(k * dt_ns, 10000.0))
                assert probe.spin_until(lambda: (k + 1) * dt_ns in probe.states), f"no state after step {k}"
            assert probe.spin_until(lambda: any(
                kv.key == "contact_force_N" and float(kv.value) > 0 for st in probe.diagnostics for kv in st.values))
            keys = {kv.key for st in probe.diagnostics for kv in st.values}
            assert {"contact_force_N", "contact_pressure_Pa", "min_gap_m", "newton_iterations", "substeps",
                    "rejected_substeps", "step_error_rad"} <= keys
            gaps = [float(kv.value) for st in probe.diagnostics for kv in st.values if kv.key == "min_gap_m"]
            assert min(gaps) > 0
    finally:
        probe.close()


def test_bad_commands_from_a_stranger_are_refused_and_the_node_keeps_serving():
    s = spec("/stranger", sim={"startup_timeout": 60.0}, controllers=(), reference=False)
    probe = Probe("/stranger")
    try:
        with Launcher(s, env=child_env()).start():
            assert probe.spin_until(lambda: 0 in probe.states), "no first state"
            for bad in (float("nan"), -5.0, float("inf")):
                probe.pub.publish(ri.pressure_msg(0, bad))
            # counted, and reported at most once a second (a flood must cost the loop little)
            assert probe.spin_until(lambda: any(kv.key == "refused" and kv.value == "3" for st in probe.diagnostics
                                                if st.level == ri.WARN and "refused pressure command" in st.message
                                                for kv in st.values))
            assert set(probe.states) == {0}  # nothing stepped
            probe.pub.publish(ri.pressure_msg(0, 5000.0))
            dt_ns = 50_000_000
            assert probe.spin_until(lambda: dt_ns in probe.states), "the node stopped serving"
            assert probe.states[dt_ns][1] == 5000.0
    finally:
        probe.close()


@pytest.mark.slow
def test_killing_the_controller_triggers_the_timeout_policy():
    s = spec("/timeout", sim={"lockstep_timeout": 1.0, "timeout_policy": "hold"})
    probe = Probe("/timeout")
    try:
        with Launcher(s, env=child_env()).start() as launcher:
            assert probe.spin_until(lambda: len(probe.states) > 20), "the loop did not run"
            launcher.processes["pi_controller"].kill()
            assert probe.spin_until(lambda: any("lockstep timeout" in m for m in probe.messages(ri.WARN)))
            n = len(probe.states)  # from here on every step is a timeout
            assert probe.spin_until(lambda: len(probe.states) > n + 3), "hold policy did not keep stepping"
            assert launcher.processes["finger_sim"].poll() is None
            held = [probe.states[k][1] for k in sorted(probe.states)[n:]]
            assert len(set(held)) == 1, held  # the last command is held
    finally:
        probe.close()


def test_stop_policy_ends_the_simulator_with_an_error():
    s = spec("/stop", sim={"lockstep_timeout": 1.0, "timeout_policy": "stop"})
    with Launcher(s, env=child_env()).start() as launcher:
        probe = Probe("/stop")
        try:
            assert probe.spin_until(lambda: len(probe.states) > 5)
            launcher.processes["pi_controller"].kill()
            assert launcher.processes["finger_sim"].wait(timeout=20) == 1
            time.sleep(0.2)  # the output reader gets the last lines
            assert any("lockstep timeout" in line for line in launcher.tail("finger_sim"))
        finally:
            probe.close()


@pytest.mark.parametrize("bad, name", [({"solver.dt": -1.0}, "solver.dt"), ({"mesh_nodes": "many"}, "mesh_nodes"),
                                       ({"timeout_policy": "retry"}, "timeout_policy")])
def test_a_bad_parameter_stops_the_launcher_naming_it(tmp_path, bad, name):
    s = spec("/badparam", sim=bad)
    with pytest.raises(LaunchError, match="finger_sim") as info:
        Launcher(s, env=child_env()).run(timeout=30)
    assert name in str(info.value)


@pytest.mark.slow
def test_the_simulator_follows_whichever_controller_pressure_cmd_is_remapped_to():
    s = spec("/swap", sim={"max_steps": 80}, controllers=("pi_a", "pi_b"))
    s = s.with_parameters("pi_a", {"kp": 2000.0, "ki": 5e5})
    s = s.with_remappings("pi_a", {"pressure_cmd": "a/pressure_cmd"})
    s = s.with_remappings("pi_b", {"pressure_cmd": "b/pressure_cmd"})
    s = s.with_remappings("finger_sim", {"pressure_cmd": "b/pressure_cmd"})
    probe = Probe("/swap")
    probe.listen("a/pressure_cmd", "a")
    probe.listen("b/pressure_cmd", "b")
    try:
        with Launcher(s.with_parameters("finger_sim", {"start_after_subscribers": 3}), env=child_env()) as launcher:
            launcher.start()
            assert probe.spin_until(lambda: len(probe.states) >= 81, timeout=40), (
                len(probe.states), probe.messages(), {k: launcher.tail(k)[-3:] for k in launcher.processes})
        stamps = sorted(probe.states)
        applied = {s0: probe.states[s1][1] for s0, s1 in zip(stamps, stamps[1:])}  # pressure that led to s1
        b, a = probe.commands["b"], probe.commands["a"]
        assert all(applied[k] == pytest.approx(min(b[k], shipped_p_max())) for k in applied if k in b)
        assert sum(1 for k in applied if k in a and not math.isclose(a[k], applied[k])) > 10
    finally:
        probe.close()


def test_solver_trouble_is_reported_and_the_node_keeps_serving():
    s = spec("/trouble", sim={"solver.max_iterations": 1, "solver.newton_rtol": 1e-14, "solver.newton_share": 0.0,
                                "startup_timeout": 60.0},
             controllers=(), reference=False)
    probe = Probe("/trouble")
    try:
        with Launcher(s, env=child_env()).start() as launcher:
            assert probe.spin_until(lambda: 0 in probe.states)
            probe.pub.publish(ri.pressure_msg(0, 20000.0))
            assert probe.spin_until(lambda: any("step failed, state kept" in m for m in probe.messages(ri.ERROR)))
            probe.states.clear()
            assert probe.spin_until(lambda: 0 in probe.states), "the state is no longer served"
            assert launcher.processes["finger_sim"].poll() is None
    finally:
        probe.close()


def test_realtime_mode_steps_on_its_own_timer():
    s = spec("/realtime", sim={"mode": "realtime"}, controllers=(), reference=False)
    probe = Probe("/realtime")
    try:
        with Launcher(s, env=child_env()).start():
            assert probe.spin_until(lambda: len(probe.states) >= 5, timeout=30), "no steps without commands"
            probe.pub.publish(ri.pressure_msg(0, 8000.0))  # realtime: the latest command applies, any stamp
            assert probe.spin_until(lambda: any(v[1] == 8000.0 for v in probe.states.values()), timeout=30)
    finally:
        probe.close()


def test_reset_service_puts_the_finger_at_rest_without_turning_time_back():
    from std_srvs.srv import Trigger

    s = spec("/reset", sim={"startup_timeout": 60.0}, controllers=(), reference=False)
    probe = Probe("/reset")
    client = probe.node.create_client(Trigger, ri.RESET)
    try:
        with Launcher(s, env=child_env()).start():
            assert probe.spin_until(lambda: 0 in probe.states)
            probe.pub.publish(ri.pressure_msg(0, 20000.0))
            assert probe.spin_until(lambda: 50_000_000 in probe.states)
            assert probe.states[50_000_000][0] > 0.01  # it bent
            assert client.wait_for_service(timeout_sec=10)
            future = client.call_async(Trigger.Request())
            assert probe.spin_until(future.done)
            assert future.result().success
            assert probe.spin_until(lambda: 100_000_000 in probe.states)
            assert probe.states[100_000_000] == (0.0, 0.0)  # at rest, at the next stamp
    finally:
        probe.close()


@pytest.mark.slow
def test_live_evaluation_listens_to_a_running_graph():
    import os
    import subprocess

    from finger_common.launcher import find_executable

    s = spec("/live", sim={"max_steps": 0, "mode": "realtime"})
    with Launcher(s, env=child_env()).start():
        out = subprocess.run([str(find_executable("finger_bringup", "finger")), "evaluate", "--live", "--namespace",
                              "/live", "--duration", "6", "--every", "2"], capture_output=True, text=True, timeout=60,
                             env={**os.environ, **child_env()})
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if line.startswith("| live |")]
    assert rows, out.stdout
    assert float(rows[-1].split("|")[2]) >= 0.0  # the average error column


@pytest.mark.slow
def test_an_fmc_file_encoding_the_pi_runs_the_pi_s_loop_to_the_bit(tmp_path):
    """The tuned PI written as a linear FMC with four memory units: same loop, same bits."""
    import yaml

    from finger_common.run_spec import NodeSpec
    from fmc_controller import FiniteMemoryController, pi_controller, save_weights

    gains = yaml.safe_load((config_dir() / "pi_controller.yaml").read_text())["/**"]["ros__parameters"]
    pi_fmc = pi_controller(gains["kp"], gains["ki"], gains["dt"], gains["p_max"])
    four = FiniteMemoryController(pi_fmc.weights + (0.0, 0.0, 0.0), 0.0, "linear", 1.0, pi_fmc.p_max)
    weights = save_weights(tmp_path / "pi_as_fmc.yaml", four, gains["dt"], {"algorithm": "the PI, for the test"})
    pi = run_and_monitor(spec("/eq_pi", sim={"max_steps": 60}))
    s = spec("/eq_fmc", sim={"max_steps": 60}, controllers=())
    s = s.with_node(NodeSpec(name="fmc_controller", package="fmc_controller", executable="fmc_controller",
                             parameters=(config_dir() / "fmc_controller.yaml", {"weights_file": str(weights)})))
    fmc = run_and_monitor(s)
    assert len(pi[0]) == 61 and np.array_equal(pi[1], fmc[1])


def test_a_bad_weights_file_stops_the_controller_with_one_line(tmp_path):
    from finger_common.run_spec import NodeSpec

    bad = tmp_path / "w.yaml"
    bad.write_text("schema: fmc_weights/1\nmemory_units: 4\nweights: [1.0, .nan, 0, 0, 0]\n")
    s = spec("/badw", controllers=()).with_node(NodeSpec(
        name="fmc_controller", package="fmc_controller", executable="fmc_controller",
        parameters=({"weights_file": str(bad)},)))
    with pytest.raises(LaunchError, match="fmc_controller") as info:
        Launcher(s, env=child_env()).run(timeout=30)
    assert str(bad) in str(info.value) and info.value.returncode == 2


@pytest.mark.slow
def test_restarting_the_controller_mid_run_recovers_the_loop():
    """Progress is read from the simulator's diagnostics (every 20 steps), not from every state."""
    import os
    import subprocess
    import tempfile

    from finger_common.launcher import node_command, params_files_for

    # a new DDS participant can take seconds to be discovered after another one was killed
    s = spec("/restart", sim={"lockstep_timeout": 20.0, "timeout_policy": "stop", "diagnostics_every": 20})
    node = rclpy.create_node("restart_probe", namespace="/restart")
    steps = []
    node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: steps.extend(
        int(dict((kv.key, kv.value) for kv in st.values).get("step", 0)) for st in m.status), ri.LATEST_QOS)

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            rclpy.spin_once(node, timeout_sec=0.02)
        return cond()

    try:
        with Launcher(s, env=child_env()).start() as launcher:
            assert spin_until(lambda: steps and max(steps) >= 40, 30), "the loop did not run"
            launcher.processes["pi_controller"].kill()
            launcher.processes["pi_controller"].wait()
            before = max(steps)
            pi = s.node("pi_controller")
            cmd = node_command(pi, s.namespace, params_files_for(pi, s.namespace, tempfile.mkdtemp()))
            again = subprocess.Popen(cmd, env={**os.environ, **child_env()}, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
            try:
                resumed = spin_until(lambda: max(steps) >= before + 100, 40)
                alive = launcher.processes["finger_sim"].poll() is None
            finally:
                again.terminate()
                said = again.communicate(timeout=10)[0]
            assert resumed and alive, (f"the loop did not resume: steps {before} -> {max(steps)}; restarted "
                                       f"controller said {said!r}; sim: {launcher.tail('finger_sim')[-2:]}")
    finally:
        node.destroy_node()


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["open_loop", "closed_loop"])
def test_the_lstm_controller_closes_the_loop(mode):
    pytest.importorskip("torch")
    from finger_common.run_spec import NodeSpec

    s = spec(f"/lstm_{mode}", sim={"max_steps": 100}, controllers=())
    s = s.with_node(NodeSpec(name="lstm_controller", package="lstm_controller", executable="lstm_controller",
                             parameters=(config_dir() / "lstm_controller.yaml", {"mode": mode})))
    t, theta, ref, u = run_and_monitor(s)
    assert len(t) == 101 and np.all((u >= 0) & (u <= shipped_p_max()))
    m = tracking_metrics(t[t >= 2.0], theta[t >= 2.0], ref[t >= 2.0])
    assert m["mean_abs_deg"] < (10.0 if mode == "open_loop" else 3.0), m
