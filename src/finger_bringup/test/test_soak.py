"""The soak's rules on made-up data, and a short soak of the real graph (scripts/soak.py, about 65 s).

The short soak runs 2 fingers for 33 s of lockstep with a fault every 3 s between its 8 s warm-up and
its 10 s quiet end, so each kind comes at least once: a controller SIGKILLed and restarted, a recorder
SIGKILLed (its bag repaired at the end) and restarted into a new bag, a reference publisher restarted,
and bad commands. Its memory limit is loose (300 % per 10 min): a 20 s fit after start-up cannot tell a
leak from warm-up, so here it only proves that every long-lived process is sampled and fitted; the
10-minute run (`scripts/soak.py` with defaults) judges memory at 1 %.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from finger_bringup.soak_checks import StampTracker, coverage, memory_trend, window_rates

DT = 50_000_000
SOAK = Path(__file__).resolve().parents[3] / "scripts" / "soak.py"


def track(steps, contents=None):
    """A tracker fed with states at `steps`, each message's bytes from `contents` (default: its step)."""
    tr = StampTracker(DT)
    for i, k in enumerate(steps):
        tr.add(k * DT, (contents[i] if contents else f"state {k}").encode())
    return tr


def test_a_republished_state_is_not_a_duplicate_but_a_changed_repeat_or_a_jump_is_a_fault():
    ok = track([0, 1, 1, 1, 2, 3])
    assert ok.continuous and ok.distinct == 4 and ok.republished == 2
    gap = track([0, 1, 4, 5])
    assert not gap.continuous and gap.lost_steps == 2 and gap.gaps == [(DT, 4 * DT)]
    twice = track([0, 1, 1], contents=["a", "b", "b2"])
    assert not twice.continuous and twice.n_duplicates == 1
    back = track([0, 1, 2, 1])
    assert not back.continuous and back.n_backwards == 1
    assert not StampTracker(DT).continuous  # no state at all


def test_consecutive_bags_must_be_disjoint_start_at_0_end_at_k_and_leave_gaps_only_after_a_kill():
    first, second = track(range(0, 10)), track(range(15, 30))
    good = coverage([(first, True), (second, False)], final_step=29, dt_ns=DT)
    assert good.problems == [] and good.unrecorded == [(10, 14)] and good.unrecorded_steps == 5
    assert "closed cleanly" in coverage([(first, False), (second, False)], 29, DT).problems[0]
    assert "in bag 1 and in bag 2" in coverage([(track(range(0, 16)), True), (second, False)], 29, DT).problems[0]
    assert "not 0" in coverage([(track(range(3, 10)), True), (second, False)], 29, DT).problems[0]
    assert "made 31" in coverage([(first, True), (second, False)], 31, DT).problems[0]
    assert "unknown" in coverage([(first, True), (second, False)], None, DT).problems[0]


def test_memory_trend_is_the_fitted_growth_per_10_minutes_after_the_warm_up():
    t = np.arange(0, 600, 5.0)
    rss = np.where(t < 60, 50_000 + 500 * t, 100_000 + 10 * t / 60)  # fast warm-up, then 10 kB/min
    trend = memory_trend(t, rss, since_s=60)
    assert trend["slope_kb_per_min"] == pytest.approx(10.0)
    assert trend["growth_pct_per_10min"] == pytest.approx(100 * 100 / trend["start_kb"])
    assert memory_trend(t[:2], rss[:2], 0) is None


def test_the_net_rate_leaves_out_the_outages():
    t = np.arange(0, 40.01, 0.1)
    steps = np.cumsum(np.where((t >= 12) & (t < 16), 0.1, 10.0)) - 10.0  # 100 steps/s, 1 step/s in the outage
    rows = window_rates(t, steps, start=0, end=40, window=10, outages=[(12, 16)])
    assert len(rows) == 4
    assert rows[0]["gross"] == pytest.approx(100, rel=0.02) and rows[0]["outage_s"] == 0
    assert rows[1]["gross"] == pytest.approx(60.4, rel=0.03) and rows[1]["net"] == pytest.approx(100, rel=0.03)


def test_has_recorded_sees_only_messages_in_complete_records(tmp_path):
    from finger_bringup.soak_checks import has_recorded
    from finger_common.bag import BagWriter

    w = BagWriter(tmp_path / "live", chunk_size=1 << 20)
    w.add_topic("/f/state", "rosgraph_msgs/msg/Clock")
    w.add_topic("/f/other", "rosgraph_msgs/msg/Clock")
    mcap = tmp_path / "live" / "live_0.mcap"
    w.write("/f/state", bytes(12), 1)
    assert not has_recorded(mcap, "/f/state")  # still in the chunk being written
    w.flush()
    assert has_recorded(mcap, "/f/state") and not has_recorded(mcap, "/f/other")
    w.abort()
    assert not has_recorded(tmp_path / "nothing_0.mcap", "/f/state")


@pytest.mark.slow  # 67 s: a soak is long by nature; this is its shortest campaign with every kind of fault
@pytest.mark.skipif(not SOAK.is_file(), reason="scripts/soak.py is not in this checkout")
def test_a_short_soak_with_faults_passes_every_check(tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("rosbags")
    out, bags = tmp_path / "results", tmp_path / "bags"
    cmd = [sys.executable, str(SOAK), "--minutes", "0.7", "--fingers", "2", "--warmup", "8", "--quiet", "10",
           "--fault-every", "3", "--restart-pause", "0.3", "1.0", "--rss-every", "1", "--rss-limit-pct", "300",
           "--rate-min-fraction", "0", "--bags", str(bags), "--out", str(out), "--seed", "7",
           "--nice", os.environ.get("SOAK_TEST_NICE", "0")]
    # the rate's size is a long soak's judgement on a quiet machine (soak.md); beside the suite it fell
    # to 0.27 of its first window once, so here the windows are measured and outages left out, not judged
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=150)
    said = done.stdout[-4000:] + done.stderr[-2000:]
    assert done.returncode == 0, said
    summary = json.loads((out / "soak.json").read_text())
    checks = {c["name"]: c["ok"] for c in summary["checks"]}
    assert all(checks.values()) and len(checks) == 9, checks
    kinds = {f["kind"] for f in summary["faults"]}
    assert kinds == {"controller", "recorder", "reference", "bad_commands", "bad_inputs", "flood", "replay"}, \
        summary["faults"]
    killed = [b for b in summary["bags"] if b["killed"]]
    assert killed and all(b["readable"] for b in summary["bags"])
    for b in killed:  # repaired in place, the damaged original kept beside it
        assert (Path(b["path"]) / "metadata.yaml").is_file() and list(Path(b["path"]).glob("*.mcap.damaged"))
    assert len(summary["bags"]) == 2 + len(killed)  # each restarted recorder wrote a new bag folder
    assert all(v["final_step"] and v["final_step"] > 100 for v in summary["fingers"].values())
    report = (out / "soak.md").read_text()
    assert report.startswith("# Soak") and "PASS" in report.splitlines()[0] and "## Memory" in report
