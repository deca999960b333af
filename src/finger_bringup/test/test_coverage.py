"""Evaluation is never silently partial: a bag that misses samples of its run is refused or marked."""
import subprocess
import sys
from pathlib import Path

import pytest

from finger_bringup.evaluate import EvaluationError, coverage, read_run
from finger_common.bag import BagReader, BagWriter

REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"  # 100 steps, 101 states
DT = 50_000_000


def copy_without(tmp_path, keep) -> Path:
    """bags/pi_reference rewritten without the messages ``keep(message)`` rejects."""
    out = tmp_path / "cut"
    reader = BagReader(REFERENCE_BAG)
    with BagWriter(out) as writer:
        for topic, type_name in reader.topics().items():
            writer.add_topic(topic, type_name)
        for m in reader.messages(decode=True):
            if keep(m):
                writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    return out


def stamp_of(m) -> int:
    return m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec


def test_the_reference_bag_is_whole():
    run = read_run(REFERENCE_BAG)
    assert run.coverage.complete and run.coverage.end_known and run.coverage.expected == 101


def test_missing_states_are_counted_and_located():
    stamps = [k * DT for k in range(101) if not 10 <= k < 20]
    c = coverage(stamps, stamps, 100)
    assert (c.paired, c.expected, c.complete) == (91, 101, False)
    assert c.describe() == "91 of 101 samples (0.00-5.00 s; missing 0.50-0.95 s)"


def test_a_bag_that_missed_the_start_is_refused_with_its_coverage(tmp_path):
    """The failure `ros2 launch` once had: a recorder that came up after the first 40 states."""
    bag = copy_without(tmp_path, lambda m: not (m.topic.endswith("/state") and stamp_of(m) < 40 * DT))
    with pytest.raises(EvaluationError, match=r"a partial run: 61 of 101 samples \(2.00-5.00 s; missing 0.00-1.95 s\)"):
        read_run(bag)
    run = read_run(bag, allow_partial=True)
    assert run.name == "cut (PARTIAL: 61/101 samples)" and len(run.t) == 61


def test_a_bag_cut_at_its_end_is_caught_by_the_simulators_own_step_count(tmp_path):
    """Without the simulator's diagnostics a bag cut at its end would look whole."""
    bag = copy_without(tmp_path, lambda m: not (m.topic.endswith("/state") and stamp_of(m) > 90 * DT))
    with pytest.raises(EvaluationError, match="a partial run: 91 of 101 samples"):
        read_run(bag)


def test_finger_evaluate_refuses_a_partial_bag_in_one_line_unless_allowed(tmp_path):
    bag = copy_without(tmp_path, lambda m: not (m.topic.endswith("/state") and 30 * DT <= stamp_of(m) < 35 * DT))
    cmd = [sys.executable, "-m", "finger_bringup.cli", "evaluate", str(bag)]
    refused = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        f"finger evaluate: {bag}: a partial run: 96 of 101 samples (0.00-5.00 s; missing 1.50-1.70 s); its Table 5.1 "
        "figure would not be the run's (--allow-partial evaluates it anyway, marked PARTIAL)"]
    allowed = subprocess.run(cmd + ["--allow-partial", "--out", str(tmp_path / "out")], capture_output=True,
                             text=True, timeout=120)
    assert allowed.returncode == 0, allowed.stderr
    assert "| cut (PARTIAL: 96/101 samples) |" in allowed.stdout
    assert "PARTIAL" in (tmp_path / "out" / "evaluation.csv").read_text()


@pytest.mark.slow
def test_a_run_stopped_by_sigterm_keeps_its_last_state_in_the_bag(tmp_path):
    """The launcher stops the simulator first and the recorder last; the simulator says where it
    stopped, so the bag's coverage is checked against that, not only against itself."""
    import signal
    import time

    run = subprocess.Popen([sys.executable, "-m", "finger_bringup.cli", "run", "--plant", "linear", "--steps", "100000",
                            "--trajectory", "{kind: sine, duration: 6000}", "--bags", str(tmp_path / "bags"),
                            "--out", str(tmp_path / "out"), "--name", "stopped", "--timeout", "300"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    bag = tmp_path / "bags" / "stopped"
    while time.monotonic() < deadline and sum(p.stat().st_size for p in bag.glob("*.mcap")) < 200_000:
        time.sleep(0.2)  # until the loop has run a while (the recorder flushes every second)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130, err[-2000:]
    stopped = read_run(bag)  # refused if the recorder missed a state the simulator made
    assert stopped.coverage.complete and stopped.coverage.end_known and len(stopped.t) > 20


def test_a_run_whose_simulator_timed_out_says_how_often(tmp_path):
    """The simulator counts the steps it gave up waiting for a command (holding the last pressure):
    the bag's figure is then not the controller's alone, and the evaluation carries the count."""
    from bag_helpers import with_timeouts

    assert read_run(REFERENCE_BAG).timeouts == 0
    run = read_run(with_timeouts(REFERENCE_BAG, tmp_path / "held", 3))
    assert run.timeouts == 3 and run.coverage.complete


def test_finger_runs_report_says_when_its_simulator_timed_out(tmp_path, capsys):
    from types import SimpleNamespace

    from finger_bringup.run_report import write_run_report

    run = read_run(REFERENCE_BAG)
    spec = SimpleNamespace(name="held", node_names=["finger_sim", "pi_controller"])
    write_run_report(spec, run.t, run.theta, run.theta_ref, run.pressure, tmp_path, 1.0, "a bag", timeouts=3)
    assert "TIMEOUTS: the simulator waited in vain for 3 commands" in (tmp_path / "tracking.md").read_text()
    assert "TIMEOUTS" in capsys.readouterr().out
    write_run_report(spec, run.t, run.theta, run.theta_ref, run.pressure, tmp_path, 1.0, "a bag")
    assert "TIMEOUTS" not in (tmp_path / "tracking.md").read_text()
