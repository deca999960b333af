"""The committed reproduction report (docs/reproduction/) says what its committed bags say: Table 5.1
of the first seed on both references, and that seed's values in the statistics over seeds."""
import csv
import hashlib
import json
from pathlib import Path

import pytest

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics

ROOT = Path(__file__).resolve().parents[3]
FOLDER = ROOT / "docs" / "reproduction"
TABLE = FOLDER / "table_5_1.csv"
ROWS = list(csv.DictReader(TABLE.open())) if TABLE.is_file() else []
STUDY = json.loads((FOLDER / "study.json").read_text()) if (FOLDER / "study.json").is_file() else {}


def test_the_report_has_the_floor_every_row_of_the_paper_the_ceiling_and_the_plain_rl_controllers():
    assert [r["key"] for r in ROWS] == ["oracle", "pi", "lstm_open", "lstm_closed", "fmc_sac", "fmc_dqn", "fmc_ddpg",
                                       "fmc_direct", "rl_ddpg", "rl_dqn", "rl_sac"]
    assert len(STUDY["seeds"]) >= 3 and not STUDY["missing"]


def _check(bag: Path, sha256: str, avg: str, maximum: str) -> dict:
    mcap = next(bag.glob("*.mcap"))
    assert hashlib.sha256(mcap.read_bytes()).hexdigest() == sha256
    run = read_run(bag)
    m = tracking_metrics(run.t, run.theta, run.theta_ref)
    assert len(run.t) == 401
    assert m["mean_abs_deg"] == pytest.approx(float(avg), abs=1e-9)
    assert m["max_abs_deg"] == pytest.approx(float(maximum), abs=1e-9)
    return m


@pytest.mark.parametrize("row", ROWS, ids=[r["key"] for r in ROWS])
def test_each_row_is_recomputed_from_its_bags_on_both_references(row):
    test = _check(ROOT / row["bag"], row["mcap_sha256"], row["avg_error_deg"], row["max_error_deg"])
    stress = _check(ROOT / row["stress_bag"], row["stress_mcap_sha256"], row["stress_avg_error_deg"],
                    row["stress_max_error_deg"])
    report = (FOLDER / "report.md").read_text()
    assert f"{test['mean_abs_deg']:.5f}" in report and f"{stress['mean_abs_deg']:.5f}" in report
    figures = STUDY["figures"][row["key"]]  # the first seed's values in the statistics are these bags'
    assert figures["seeds"][0] == STUDY["seeds"][0]
    assert figures["mean_abs_deg"][0] == pytest.approx(test["mean_abs_deg"], abs=1e-12)
    assert figures["stress_mean_abs_deg"][0] == pytest.approx(stress["mean_abs_deg"], abs=1e-12)
    if row["key"] == "oracle":
        assert test["max_abs_deg"] < 1e-4


def test_the_statistics_recompute_from_the_values_over_seeds():
    from finger_bringup.statistics import mean_ci

    for key, figures in STUDY["figures"].items():
        for name in ("mean_abs_deg", "mean_abs_after_1s_deg", "stress_mean_abs_deg"):
            stored = STUDY["estimates"][key][name]
            again = mean_ci(figures[name])
            assert again.n == stored["n"] == len(figures["seeds"])
            assert again.mean == pytest.approx(stored["mean"], abs=1e-12)
