"""`finger reproduce --quick`: trains, evaluates every row on both references from bags, reports."""
import subprocess
import sys

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics


def test_reproduce_quick_trains_evaluates_from_bags_and_reports(tmp_path):
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "reproduce", "--quick", "--only", "oracle", "pi",
                           "fmc_dqn", "fmc_direct", "--name", "r", "--out", str(tmp_path / "runs"), "--bags",
                           str(tmp_path / "bags"), "--results", str(tmp_path / "results")],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = (tmp_path / "results" / "r" / "report.md").read_text()
    for key in ("oracle", "pi", "fmc_dqn", "fmc_direct"):
        for bag in (tmp_path / "bags" / "r" / key, tmp_path / "bags" / "r" / "stress" / key):
            run = read_run(bag)
            assert len(run.t) == 401  # the whole reference, every sample recorded
            m = tracking_metrics(run.t, run.theta, run.theta_ref)
            assert f"{m['mean_abs_deg']:.5f}" in report
            if key == "oracle" and bag.parent.name == "r":
                assert m["max_abs_deg"] < 1e-4  # the floor: the test reference is followable
    table = report.split("## Table 5.1", 1)[1].split("\n## ", 1)[0]
    assert table.index("Feasibility oracle") < table.index("PI controller") < table.index("FMC, direct")
    assert "--quick run" in report and (tmp_path / "results" / "r" / "animation_pi.gif").is_file()
    assert (tmp_path / "runs" / "r" / "fmc_dqn" / "fmc_dqn.yaml").is_file()
