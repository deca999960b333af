"""A restart is a restart (issue 29): a controller that stays up follows each new simulator by the
run id in its states, whatever the length of the run before. Before, a new simulator after a run
shorter than 10 s (200 steps) waited at stamp 0 for ever: its states looked like late copies."""
from __future__ import annotations

import io

import pytest

from finger_common import auth
from finger_common.launcher import Launcher
from finger_common.paths import child_env, config_dir
from finger_common.run_spec import parse_run_spec
from finger_sim.config import LINEAR


def spec(name: str, nodes: list[dict], key) -> object:
    for n in nodes:
        n.setdefault("parameters", []).append({auth.KEY_PARAMETER: str(key)})
    return parse_run_spec(dict(run=dict(name=name, namespace="/restart", ends_with=nodes[0]["name"]), nodes=nodes),
                          config_dir())


@pytest.mark.slow
def test_a_controller_follows_new_simulators_after_runs_of_5_50_and_500_steps(tmp_path):
    key = auth.new_key_file(tmp_path)
    loop = spec("loop", [dict(name="pi_controller", package="fmc_controller", executable="pi_controller",
                              parameters=["pi_controller.yaml", {"simulator_dt": 0.05, "simulator_p_max": 25e3}]),
                         dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                              parameters=["reference_publisher.yaml"])], key)
    with Launcher(loop, env=child_env(), output=io.StringIO()).start() as controller:
        for steps in (5, 50, 500, 5):
            sim = spec(f"sim_{steps}", [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                                             parameters=["finger_sim.yaml", {**LINEAR, "max_steps": steps, "mesh_every": 0,
                                                                             "start_after_subscribers": 1,
                                                                             # a controller that does not follow
                                                                             # fails here, not in 60 s
                                                                             "startup_timeout": 20.0,
                                                                             "timeout_policy": "stop"}])], key)
            with Launcher(sim, env=child_env(), output=io.StringIO()) as launcher:
                assert launcher.run(timeout=120) == 0, f"the simulator of {steps} steps"
            assert all(code is None for code in controller.returncodes.values()), controller.returncodes
    said = [line for line in controller.tail("pi_controller") if "new simulator run" in line]
    assert said, controller.tail("pi_controller")
