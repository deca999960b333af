"""The plant's reach: its static tip angles at 0 Pa and p_max, and the reference publisher's warning
about a trajectory beyond them (issue 15: a reference the finger cannot hold is named, with the limit)."""
import json
import math
import os
import subprocess
import threading
import time

import pytest

from finger_bringup.runs import describe_run
from finger_common.launcher import find_executable
from finger_common.paths import child_env
from finger_sim import linear_finger
from finger_sim import reach as reach_mod
from finger_sim.model import FingerModel
from finger_sim.reach import static_reach
from finger_sim.reference import sine, trajectory_from_spec
from finger_sim.reference_node import check_plausible


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("reach_cache")


def test_the_reach_is_the_static_solution_at_0_pa_and_p_max(cache):
    config = linear_finger()
    reach = static_reach(config, cache_dir=cache)
    model = FingerModel(config)  # independent: Newton on the static equations, not time stepping
    static = model.observe(model.equilibrium(model.initial_state(), config.limits.p_max)).tip_angle
    assert reach.low == pytest.approx(0.0, abs=1e-9)
    assert reach.high == pytest.approx(static, abs=1e-5) and reach.p_max == config.limits.p_max
    assert math.degrees(reach.high) == pytest.approx(97.4, abs=0.1)


def test_the_reach_is_cached_per_configuration_and_a_damaged_cache_is_recomputed(cache, monkeypatch):
    config = linear_finger()
    first = static_reach(config, cache_dir=cache)

    def no_physics(*args):
        raise AssertionError("computed again")

    monkeypatch.setattr(reach_mod, "settle", no_physics)
    assert static_reach(config, cache_dir=cache) == first
    with pytest.raises(AssertionError):  # another plant is another entry
        static_reach(config.replace(**{"limits.p_max": 20e3}), cache_dir=cache)
    monkeypatch.undo()
    (cache / "reach.json").write_text("{not json")
    assert static_reach(config, cache_dir=cache) == first
    assert json.loads((cache / "reach.json").read_text())  # written whole again


def test_a_trajectory_beyond_the_reach_is_warned_about_with_the_limit_and_the_time():
    within = check_plausible(trajectory_from_spec("test"), 0.05, (0.0, 1.70))
    assert within == ""
    text = check_plausible(sine(amplitude=0.6, offset=1.4, frequency=0.2), 0.05, (0.0, 1.70))
    assert "beyond reachable_max = 1.7000 rad (97.4 deg, the plant's static tip angle at p_max)" in text
    # 1.4 + 0.6 sin(2 pi 0.2 t) passes 1.7 rad at t = 0.417 s (the first sample after it: 0.45 s), peaks at 1.25 s
    assert "to 2.0000 rad (114.6 deg) at 1.25 s" in text and "from 0.45 s" in text
    below = check_plausible(sine(amplitude=0.5, offset=0.2, frequency=0.2), 0.05, (0.0, 1.70))
    assert "beyond reachable_min = 0.0000 rad" in below and "at 0 Pa" in below


def test_a_run_tells_the_reference_publisher_what_the_simulator_can_reach(monkeypatch, cache):
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    spec = describe_run(controller="pi", plant="linear")
    values = {}
    for item in spec.node("reference_publisher").parameters:
        if isinstance(item, dict):
            values.update(item)
    expected = static_reach(linear_finger(), cache_dir=cache / "finger")
    assert values["reachable_min"] == expected.low and values["reachable_max"] == expected.high


def test_the_reference_publisher_warns_once_at_start_and_runs_on():
    cmd = [str(find_executable("finger_sim", "reference_publisher")), "--ros-args", "-r", "__ns:=/reach_warning",
           "-p", 'trajectory:="{kind: sine, amplitude: 0.6, offset: 1.4}"', "-p", "reachable_min:=0.0",
           "-p", "reachable_max:=1.7"]
    proc = subprocess.Popen(cmd, env={**os.environ, **child_env()}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while not any("reference 'sine" in line for line in list(lines)) and time.monotonic() < end:
            assert proc.poll() is None, "".join(lines)  # a warning, not a refusal
            time.sleep(0.1)
        assert proc.poll() is None, "".join(lines)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        reader.join(timeout=5)
    out = "".join(lines)
    warnings = [line for line in lines if "WARN" in line]
    assert len(warnings) == 1 and "beyond reachable_max = 1.7000 rad" in warnings[0], "".join(lines)
    assert proc.returncode == 0, out
