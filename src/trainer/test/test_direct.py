"""The directly optimised FMC: CMA-ES from the PI, on the validation objective, never worse than its start."""
import csv

import numpy as np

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

    assert shipped_pi_gains() == (2e3, 6.4e5)  # config/pi_controller.yaml, from the physical finger's PI grid


def test_the_closed_loop_gradient_is_the_finite_difference_of_its_cost():
    from finger_sim import FingerSim
    from finger_sim.reference import random_training
    from trainer.adjoint import loop_cost_and_gradient

    sim = FingerSim(SMALL.config())
    w = np.array([-(2e4 + 3.2e6 * 0.05), 2e4, 300.0, -200.0, 100.0]) / 8000.0  # a PI with memory taps
    reference = random_training(1003, duration=20.0)
    g = loop_cost_and_gradient(sim, w, 8000.0, reference, 40, settle=5, rho=1e-8)  # chatter charged too
    assert g.cost > 0 and g.error_deg > 0 and g.rms_step_kpa > 0
    for j in range(len(w)):
        h = 1e-5 * abs(w[j])
        up, down = w.copy(), w.copy()
        up[j] += h
        down[j] -= h
        fd = (loop_cost_and_gradient(sim, up, 8000.0, reference, 40, settle=5, rho=1e-8).cost
              - loop_cost_and_gradient(sim, down, 8000.0, reference, 40, settle=5, rho=1e-8).cost) / (2 * h)
        assert g.gradient[j] == pytest.approx(fd, rel=1e-3)


def _score_setup(floors):
    from finger_sim import FingerSim
    from trainer.objective import ValidationObjective

    objective = ValidationObjective(SMALL.config(), (1003, 1004), steps=60, floors=floors)
    w = np.array([-(2e4 + 3.2e6 * 0.05), 2e4, 300.0, -200.0, 100.0]) / 8000.0  # a PI with memory taps
    return objective, FingerSim(SMALL.config()), w


@pytest.mark.parametrize("floors", [(0.05, 0.1), (0.05, 1e3)], ids=["both in excess", "one at the floor"])
def test_the_score_gradient_is_the_validation_objective_and_its_finite_difference(floors):
    """The adjoint's score is the selection's own (the same loop, excess, chatter charge and geometric
    mean), and its gradient that score's central difference, also where one reference is floored."""
    from fmc_controller import FiniteMemoryController
    from trainer.adjoint import references_score_parts, score_and_gradient

    objective, sim, w = _score_setup(list(floors))

    def score(taps):
        return score_and_gradient(references_score_parts(sim, taps, 8000.0, objective.references, 60), objective.floors)

    s, g = score(w)
    fmc = FiniteMemoryController(tuple(w), 0.0, "tanh", 8000.0, SMALL.config().limits.p_max)
    evaluation = objective.evaluate(fmc)
    assert s == pytest.approx(evaluation.score, rel=1e-12)
    assert min(evaluation.chatter) > 0 and np.all(np.isfinite(g)) and np.any(g != 0)
    for j in range(len(w)):
        h = 1e-4 * abs(w[j])  # the plant's sensitivities agree with differences to about 2e-4 (the smooth cost's 5e-5)
        up, down = w.copy(), w.copy()
        up[j] += h
        down[j] -= h
        assert g[j] == pytest.approx((score(up)[0] - score(down)[0]) / (2 * h), rel=1e-3)


def test_an_unknown_gradient_cost_is_refused():
    from trainer.direct import DirectSettings, optimise_by_gradient

    with pytest.raises(ValueError, match="cost must be one of score, smooth"):
        optimise_by_gradient(1e4, 3.2e6, cost="mean")
    with pytest.raises(ValueError, match="cost"):
        DirectSettings(cost="mean")


@pytest.mark.slow  # 3 L-BFGS-B iterations over one reference of 400 steps on the linear toy, about 60 s
def test_the_gradient_search_improves_on_the_pi_and_writes_an_fmc_of_the_class(tmp_path):
    from trainer.direct import optimise_by_gradient

    result = optimise_by_gradient(1e4, 3.2e6, iterations=3, settings=SMALL)
    assert result["method"] == "adjoint" and result["cost_function"] == "score"
    assert result["cost"] < result["start_cost"]
    # the score it descended is the selection's: the start's is the start's validation excess
    assert result["start_cost"] == pytest.approx(result["start_validation_excess_deg"], rel=1e-9)
    assert result["validation_excess_deg"] <= result["start_validation_excess_deg"]
    files = write_direct(result, tmp_path)
    controller, meta = load_weights(files["weights"])
    assert controller.bias == 0.0 and len(controller.weights) == 5
    assert meta["provenance"]["algorithm"].startswith("L-BFGS-B")
    assert "the validation objective itself" in meta["provenance"]["algorithm"]
    assert (tmp_path / "curve.csv").read_text().startswith("evaluation,cost")
