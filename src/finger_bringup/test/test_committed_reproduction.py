"""The committed reproduction reports say what their committed bags say: Table 5.1 of the first seed
on both references, and that seed's values in the statistics over seeds. Three are committed: the
linear plant's three-seed study (docs/reproduction/), the physical finger's (docs/reproduction/physical/),
and FMC-DDPG's five seeds at its later set-up beside the PI (docs/reproduction/physical_ddpg/)."""
import csv
import hashlib
import json
from pathlib import Path

import pytest

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics

ROOT = Path(__file__).resolve().parents[3]
PAPER_ROWS = ["oracle", "pi", "lstm_open", "lstm_closed", "fmc_sac", "fmc_dqn", "fmc_ddpg", "fmc_direct"]
PLAIN_RL = ["rl_ddpg", "rl_dqn", "rl_sac"]
STUDIES = {  # folder: (its rows, the fewest seeds it has)
    "reproduction": (PAPER_ROWS + PLAIN_RL, 3),
    "reproduction/physical": (PAPER_ROWS + PLAIN_RL, 5),  # the five seeds issue 26 asks for (docs/reproduction.md)
    "reproduction/physical_ddpg": (["pi", "fmc_ddpg"], 5),  # FMC-DDPG at its set-up since 2026-12-25, beside the PI
}


def _study(folder: str) -> tuple[Path, list[dict], dict]:
    path = ROOT / "docs" / folder
    table = path / "table_5_1.csv"
    rows = list(csv.DictReader(table.open())) if table.is_file() else []
    study = json.loads((path / "study.json").read_text()) if (path / "study.json").is_file() else {}
    return path, rows, study


ROW_CASES = [(folder, row) for folder in STUDIES for row in _study(folder)[1]]


@pytest.mark.parametrize("folder", list(STUDIES))
def test_the_report_has_the_floor_every_row_of_the_paper_the_ceiling_and_the_plain_rl_controllers(folder):
    _, rows, study = _study(folder)
    keys, fewest = STUDIES[folder]
    assert [r["key"] for r in rows] == keys
    assert len(study["seeds"]) >= fewest and not study["missing"]


def _check(bag: Path, sha256: str, avg: str, maximum: str) -> dict:
    mcap = next(bag.glob("*.mcap"))
    assert hashlib.sha256(mcap.read_bytes()).hexdigest() == sha256
    run = read_run(bag)
    m = tracking_metrics(run.t, run.theta, run.theta_ref)
    assert len(run.t) == 401
    assert m["mean_abs_deg"] == pytest.approx(float(avg), abs=1e-9)
    assert m["max_abs_deg"] == pytest.approx(float(maximum), abs=1e-9)
    return m


@pytest.mark.parametrize("folder,row", ROW_CASES, ids=[f"{f}:{r['key']}" for f, r in ROW_CASES])
def test_each_row_is_recomputed_from_its_bags_on_both_references(folder, row):
    path, _, study = _study(folder)
    test = _check(ROOT / row["bag"], row["mcap_sha256"], row["avg_error_deg"], row["max_error_deg"])
    stress = _check(ROOT / row["stress_bag"], row["stress_mcap_sha256"], row["stress_avg_error_deg"],
                    row["stress_max_error_deg"])
    report = (path / "report.md").read_text()
    assert f"{test['mean_abs_deg']:.5f}" in report and f"{stress['mean_abs_deg']:.5f}" in report
    figures = study["figures"][row["key"]]  # the first seed's values in the statistics are these bags'
    assert figures["seeds"][0] == study["seeds"][0]
    assert figures["mean_abs_deg"][0] == pytest.approx(test["mean_abs_deg"], abs=1e-12)
    assert figures["stress_mean_abs_deg"][0] == pytest.approx(stress["mean_abs_deg"], abs=1e-12)
    if row["key"] == "oracle":
        assert test["max_abs_deg"] < 1e-4


@pytest.mark.parametrize("folder", list(STUDIES))
def test_the_statistics_recompute_from_the_values_over_seeds(folder):
    from finger_bringup.statistics import mean_ci

    _, _, study = _study(folder)
    for key, figures in study["figures"].items():
        for name in ("mean_abs_deg", "mean_abs_after_1s_deg", "stress_mean_abs_deg"):
            stored = study["estimates"][key][name]
            again = mean_ci(figures[name])
            assert again.n == stored["n"] == len(figures["seeds"])
            assert again.mean == pytest.approx(stored["mean"], abs=1e-12)
