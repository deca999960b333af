"""The feasibility oracle as a node in the real graph: `finger run --controller oracle`."""
import subprocess
import sys

import pytest
import yaml

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics


def finger_run(tmp_path, *args, timeout=180):
    return subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--controller", "oracle",
                           "--bags", str(tmp_path / "bags"), "--out", str(tmp_path / "out"), "--timeout", "120",
                           *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_the_oracle_node_follows_the_test_trajectory_exactly_over_dds(tmp_path):
    done = finger_run(tmp_path, "--steps", "60", "--name", "oracle")
    assert done.returncode == 0, done.stderr[-3000:]
    run = read_run(tmp_path / "bags" / "oracle")
    assert len(run.t) == 61
    # error control (the default plant) makes theta(p) step where a period's substep lengths change,
    # so no pressure puts theta exactly on the reference there: 0.0056 deg at worst here (2026-12-23)
    assert tracking_metrics(run.t, run.theta, run.theta_ref)["max_abs_deg"] < 0.01
    assert "differs from the oracle's model" not in done.stderr


@pytest.mark.slow
def test_an_oracle_on_another_plant_says_so_and_a_bad_plant_file_is_one_line(tmp_path):
    from finger_sim.config import LINEAR

    # a stiffer linear model: another plant, and one the oracle can step fast enough for lockstep
    plant = {}
    for key, value in {**LINEAR, "material.young": 7e5}.items():
        *parents, leaf = key.split(".")
        node = plant
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
    stiffer = tmp_path / "stiffer.yaml"
    stiffer.write_text(yaml.safe_dump({"/**/finger_sim": {"ros__parameters": plant}}))
    done = finger_run(tmp_path, "--steps", "20", "--no-record", "--name", "other", "--controller-file", str(stiffer))
    assert done.returncode == 0, done.stderr[-3000:]
    assert "differs from the oracle's model" in done.stderr
    junk = tmp_path / "junk.yaml"
    junk.write_text("just: [text\n")
    done = finger_run(tmp_path, "--steps", "20", "--no-record", "--name", "junk", "--controller-file", str(junk))
    assert done.returncode != 0
    line = next(li for li in done.stderr.splitlines() if "parameter 'plant'" in li)
    assert "junk.yaml: cannot read a params file" in line
