"""Shutdown is never a traceback: SIGINT or SIGTERM, once or twice, at any moment, to any node."""
from __future__ import annotations

import io
import os
import random
import signal
import time

import pytest

pytest.importorskip("rclpy")

from finger_common.bag import BagReader  # noqa: E402
from finger_common.launcher import Launcher  # noqa: E402
from finger_common.paths import child_env, config_dir  # noqa: E402
from finger_common.run_spec import parse_run_spec  # noqa: E402
from finger_sim.config import LINEAR  # noqa: E402

NODES = ("finger_sim", "pi_controller", "reference_publisher", "recorder")
SIGNALS = {"SIGINT": (signal.SIGINT,), "SIGTERM": (signal.SIGTERM,), "two SIGINTs 10 ms apart": (signal.SIGINT,) * 2}


def spec(namespace, bag):
    nodes = [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                  parameters=["finger_sim.yaml", {**LINEAR, "max_steps": 0, "start_after_subscribers": 2}]),
             dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                  parameters=["reference_publisher.yaml"]),
             dict(name="pi_controller", package="fmc_controller", executable="pi_controller",
                  parameters=["pi_controller.yaml"]),
             dict(name="recorder", package="finger_bringup", executable="recorder", parameters=[{"bag": str(bag)}])]
    return parse_run_spec(dict(run=dict(name="signals", namespace=namespace, ends_with="finger_sim"), nodes=nodes),
                          config_dir())


@pytest.mark.parametrize("how", SIGNALS)
@pytest.mark.parametrize("target", NODES)
def test_a_signal_at_a_random_moment_ends_the_node_cleanly(tmp_path, target, how):
    rng = random.Random(os.environ.get("SIGNAL_TEST_SEED", "") + f"{target} {how}")  # a new seed tries other moments
    bag = tmp_path / "bag"
    output = io.StringIO()
    launcher = Launcher(spec(f"/sig_{NODES.index(target)}_{list(SIGNALS).index(how)}", bag), env=child_env(),
                        output=output)
    with launcher.start():
        time.sleep(rng.uniform(0.0, 4.0))  # from discovery to the running loop
        process = launcher.processes[target]
        for k, signum in enumerate(SIGNALS[how]):
            if k:
                time.sleep(0.01)
            if process.poll() is None:
                process.send_signal(signum)
        try:
            code = process.wait(timeout=20)
        except Exception:
            pytest.fail(f"{target} did not end within 20 s of {how}")
    lines = [line for line in output.getvalue().splitlines() if line.startswith(f"[{target}]")]
    # a signal in the few ms before Python starts kills the process as the signal does (the shell's
    # 130): it had printed nothing, opened nothing, and so lost nothing
    assert code == 0 or (code == -SIGNALS[how][0] and not lines), f"exit code {code}:\n" + "\n".join(lines[-20:])
    assert not [line for line in lines if "Traceback" in line or "Error:" in line], "\n".join(lines[-20:])
    if target == "recorder" and bag.exists():  # (a signal before it opened the bag leaves none)
        assert (bag / "metadata.yaml").is_file(), f"the bag was not closed: {sorted(p.name for p in bag.iterdir())}"
        assert sum(1 for _ in BagReader(bag).messages()) >= 0  # every file reads to its end
