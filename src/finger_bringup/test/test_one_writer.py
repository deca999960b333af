"""One writer per topic in a run's namespace: a second run or a replay into a live one is refused."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"  # recorded in /finger


def finger(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "finger_bringup.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def wait_for_publisher(topic, timeout=60.0) -> bool:
    import rclpy

    rclpy.init()
    node = rclpy.create_node("probe")
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if node.get_publishers_info_by_topic(topic):
                return True
            time.sleep(0.2)
        return False
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.slow
def test_a_second_run_and_a_replay_into_a_live_namespace_are_refused(tmp_path):
    live = finger("run", "--plant", "linear", "--steps", "100000", "--no-record", "--name", "live",
                  "--out", tmp_path / "out", "--timeout", "120", "--trajectory", "{kind: sine, duration: 6000}")
    try:
        assert wait_for_publisher("/finger/state"), "the live run never came up"
        second = finger("run", "--plant", "linear", "--steps", "2000", "--no-record", "--name", "second",
                        "--out", tmp_path / "out2")
        _, err = second.communicate(timeout=120)
        # refused at once by the first simulator's claim on this machine, however short the second
        # run (a 5-step second run had finished, rc 0, before discovery showed it the first)
        assert second.returncode == 2, err[-3000:]
        assert err.strip().splitlines()[-1].startswith("finger run: /finger is in use: /finger/state is already "
                                                       "published by /finger/finger_sim on this machine (pid "), err
        play = finger("play", REFERENCE_BAG, "--rate", "20")
        _, err = play.communicate(timeout=60)
        assert live.poll() is None, "the live run ended: " + live.communicate(timeout=60)[1][-3000:]
        assert play.returncode == 2 and "/finger/state is already published by /finger/finger_sim on this machine" in err
        assert "--remap /finger:=/replay" in err, err
        moved = finger("play", REFERENCE_BAG, "--rate", "20", "--remap", "/finger:=/replay")
        out, err = moved.communicate(timeout=60)
        assert moved.returncode == 0, err
        assert live.poll() is None, "the live run went on"
    finally:
        live.terminate()
        live.communicate(timeout=60)


def test_the_simulator_reports_a_second_writer_of_its_commands():
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from finger_common import ros_interface as ri
    from finger_common.launcher import Launcher
    from finger_common.paths import child_env, config_dir
    from finger_common.run_spec import parse_run_spec
    from finger_sim.config import LINEAR

    nodes = [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                  parameters=["finger_sim.yaml", {**LINEAR, "max_steps": 0}]),
             dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                  parameters=["reference_publisher.yaml"])] + [
             dict(name=n, package="fmc_controller", executable="pi_controller", parameters=["pi_controller.yaml"])
             for n in ("pi_a", "pi_b")]
    spec = parse_run_spec(dict(run=dict(name="two", namespace="/two", ends_with="finger_sim"), nodes=nodes), config_dir())
    rclpy.init()
    node = rclpy.create_node("watch", namespace="/two")
    seen = []
    node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, lambda m: seen.extend(s.message for s in m.status),
                             ri.LATEST_QOS)
    try:
        with Launcher(spec, env=child_env()).start():
            end = time.monotonic() + 60
            want = "2 nodes publish pressure_cmd (/two/pi_a, /two/pi_b): one writer per run"
            while time.monotonic() < end and not any(want in m for m in seen):
                rclpy.spin_once(node, timeout_sec=0.1)
        assert any("2 nodes publish pressure_cmd (/two/pi_a, /two/pi_b): one writer per run" in m for m in seen), seen[-5:]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.slow
@pytest.mark.parametrize("where", ["this machine", "another host"])
def test_a_second_simulator_in_a_namespace_refuses_to_start(tmp_path, where):
    """The simulator's own checks, for what the command line's look can miss: on this machine the
    first one's claim stops the second at once; from another host (here: a claims folder of its
    own) the younger of the two stops once discovery shows them to each other. The older runs on."""
    from finger_common.launcher import find_executable
    from finger_common.paths import child_env
    import os

    import yaml

    from finger_sim.config import LINEAR

    params = tmp_path / "linear.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**LINEAR, "startup_timeout": 60.0}}}))
    sim = [str(find_executable("finger_sim", "finger_sim")), "--ros-args", "-r", "__ns:=/twice",
           "--params-file", str(params)]
    env = {**os.environ, **child_env()}
    first = subprocess.Popen(sim, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for_publisher("/twice/state"), "the first simulator never came up"
        if where == "another host":
            env["XDG_RUNTIME_DIR"] = str(tmp_path / "elsewhere")
            (tmp_path / "elsewhere").mkdir()
        second = subprocess.run(sim, env=env, capture_output=True, text=True, timeout=120)
        assert second.returncode == 1
        said = second.stderr if where == "this machine" else second.stdout + second.stderr
        mark = ("/twice/state is already published by /twice/finger_sim on this machine (pid " if where == "this machine"
                else "/twice/state is already published by another /twice/finger_sim (")
        assert mark in said and "one run per namespace" in said, said[-2000:]
        assert first.poll() is None
    finally:
        first.terminate()
        first.communicate(timeout=30)
