"""The 400-sample claim's model-based baseline: the ARX fit, its two simulations, the FMC tuned on
it, and `trainer arx` end to end (on the linear toy: the plant is not what is under test)."""
import math
import subprocess
import sys

import numpy as np
import pytest

from trainer.arx import ArxModel, ArxPlant, fit, model_cost, model_references, simulate, tune
from trainer.rl import Settings

DT = 0.05


def known_model() -> ArxModel:
    # poles 0.8 and 0.5, 10.3 deg/kPa static gain, at rest 0.01 rad: a finger-like second-order lag
    gain = math.radians(10.3) / 1e3
    a = (1.3, -0.4)
    b0 = gain * (1 - sum(a)) * np.array([0.7, 0.3])
    rest = 0.01
    return ArxModel(a, tuple(b0), (1 - sum(a)) * rest, DT, rest)


def history(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return np.clip(np.cumsum(rng.normal(0, 600.0, n)) + 4000.0, 0.0, 1e4)


def test_the_fit_recovers_a_known_model_from_its_own_samples():
    model = known_model()
    u = history()
    theta = simulate(model, u)
    found, figures = fit(theta, u, 2, 2, DT)
    assert np.allclose(found.a, model.a, atol=1e-8) and np.allclose(found.b, model.b, rtol=1e-6)
    assert found.c == pytest.approx(model.c, abs=1e-9) and figures["one_step_rms_deg"] < 1e-6
    assert sorted(figures["poles"]) == pytest.approx([0.5, 0.8])
    assert figures["static_gain_deg_per_kpa"] == pytest.approx(10.3)


def test_lfilter_and_the_stepped_plant_give_the_same_angles():
    """Two independent paths through the same model: scipy's filter with its initial conditions,
    and ArxPlant's recursion that the closed loop runs on."""
    rng = np.random.default_rng(3)
    model = ArxModel((1.1, -0.3, 0.05), (2e-5, 1e-5), 0.004, DT, 0.02)
    u = rng.uniform(0, 1e4, 300)
    plant = ArxPlant(model, 1e4)
    stepped = [plant.observe().tip_angle] + [plant.step(p).observation.tip_angle for p in u]
    assert np.max(np.abs(simulate(model, u) - np.array(stepped))) < 1e-12


def test_a_fit_with_too_few_samples_says_so():
    with pytest.raises(ValueError, match="10 samples cannot fit 9 parameters"):
        fit(np.zeros(11), np.zeros(10), 4, 4, DT)


def test_the_fmc_tuned_on_the_model_beats_the_pi_it_starts_from_there():
    settings = Settings(kind="fmc", algorithm="ddpg", plant="linear")
    model = known_model()
    found = tune(model, settings, evaluations=24, seed=0, p_max=1e4)
    c = found["controller"]
    assert c.activation == "tanh" and c.bias == 0.0 and len(c.weights) == settings.memory_units + 1
    assert found["model_cost_deg"] <= found["start_model_cost_deg"]
    again = model_cost(c, ArxPlant(model, 1e4), model_references(DT, 0))
    assert again == pytest.approx(found["model_cost_deg"])  # the cost it reports is the controller's


def test_trainer_arx_writes_a_loadable_fmc_of_the_class_and_scores_it_on_test(tmp_path):
    from fmc_controller import load_weights

    done = subprocess.run([sys.executable, "-m", "trainer.cli", "arx", "--plant", "linear", "--samples", "200",
                           "--evaluations", "8", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "ARX (na 2, nb 2) on 200 samples" in done.stdout and "on test (linear plant)" in done.stdout, done.stdout
    controller, _ = load_weights(tmp_path / "fmc_arx" / "fmc_arx.yaml")
    assert controller.activation == "tanh" and controller.bias == 0.0
    assert controller.provenance["training_samples"] == 200 and len(controller.provenance["arx_a"]) == 2
    assert (tmp_path / "fmc_arx" / "arx.json").is_file()
