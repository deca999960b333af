"""The directly optimised FMC: CMA-ES from the PI, on the validation objective, never worse than its start."""
import csv

import pytest

from fmc_controller import load_weights
from trainer.direct import optimise, start_point, write_direct
from trainer.rl import Settings

SMALL = Settings(kind="fmc", algorithm="ddpg", mesh_nodes=150, plant="linear", validation_seeds=(1000,))


def test_the_pi_is_the_start_point_of_the_search():
    x0, scale = start_point(1e4, 3.2e6, SMALL, 0.05)
    assert len(x0) == SMALL.memory_units + 1  # the taps only: the class has no bias
    assert x0[0] * scale == pytest.approx(-(1e4 + 3.2e6 * 0.05)) and x0[1] * scale == pytest.approx(1e4)


@pytest.mark.slow
def test_cma_es_keeps_the_best_candidate_and_writes_an_fmc_of_the_ddpg_class(tmp_path):
    result = optimise(1e4, 3.2e6, evaluations=9, workers=1, seed=3, settings=SMALL)
    assert result["validation_excess_deg"] <= result["start_validation_excess_deg"]
    assert result["evaluations"] == 9 and result["samples"] == 9 * 400
    files = write_direct(result, tmp_path)
    controller, meta = load_weights(files["weights"])
    assert controller.activation == "tanh" and controller.scale == SMALL.action_bound
    assert controller.memory_units == SMALL.memory_units
    assert meta["provenance"]["validation_excess_deg"] == result["validation_excess_deg"]
    with files["curve"].open() as f:
        rows = list(csv.DictReader(f))
    assert rows and int(rows[-1]["evaluations"]) == 9
    assert [float(r["best_deg"]) for r in rows] == sorted((float(r["best_deg"]) for r in rows), reverse=True)


def test_bad_budgets_are_refused():
    with pytest.raises(ValueError, match="evaluations must be >= 2"):
        optimise(1e4, 3.2e6, evaluations=1)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        optimise(1e4, 3.2e6, workers=0)


def test_the_shipped_pi_is_the_default_start():
    from trainer.direct import shipped_pi_gains

    assert shipped_pi_gains() == (4e3, 6.4e5)  # config/pi_controller.yaml, from the physical finger's PI grid
