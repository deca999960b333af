"""The committed reproduction report (docs/reproduction/) says what its committed bags say."""
import csv
import hashlib
from pathlib import Path

import pytest

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics

ROOT = Path(__file__).resolve().parents[3]
TABLE = ROOT / "docs" / "reproduction" / "table_5_1.csv"
ROWS = list(csv.DictReader(TABLE.open())) if TABLE.is_file() else []


def test_the_report_has_every_row_of_the_paper_and_the_plain_rl_controllers():
    assert [r["key"] for r in ROWS] == ["pi", "lstm_open", "lstm_closed", "fmc_sac", "fmc_dqn", "fmc_ddpg",
                                       "rl_ddpg", "rl_dqn", "rl_sac"]


@pytest.mark.parametrize("row", ROWS, ids=[r["key"] for r in ROWS])
def test_each_row_is_recomputed_from_its_bag(row):
    bag = ROOT / row["bag"]
    mcap = next(bag.glob("*.mcap"))
    assert hashlib.sha256(mcap.read_bytes()).hexdigest() == row["mcap_sha256"]
    run = read_run(bag)
    m = tracking_metrics(run.t, run.theta, run.theta_ref)
    assert len(run.t) == int(row["samples_n_plus_1"]) == 401
    assert m["mean_abs_deg"] == pytest.approx(float(row["avg_error_deg"]), abs=1e-9)
    assert m["max_abs_deg"] == pytest.approx(float(row["max_error_deg"]), abs=1e-9)
    report = (ROOT / "docs" / "reproduction" / "report.md").read_text()
    assert f"{m['mean_abs_deg']:.5f}" in report
