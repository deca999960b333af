"""The LSTM's training (trainer.lstm): seeded data, a tiny fit that loads, the settings' refusals,
and the shipped default model tracking a slow sine on the simulator core (no ROS)."""
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from lstm_controller import LstmController, load_model, save_model
from trainer.lstm import LstmSettings, collect, fit, track

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "lstm_controller" / "models" / "default"

torch.set_num_threads(1)


# ----------------------------------------------------------------------------- training

def test_collect_is_seeded_and_in_range():
    a = collect(120, seed=3, episode_steps=50)
    b = collect(120, seed=3, episode_steps=50)
    assert [len(u) for u in a.u] == [50, 50, 20] and [len(t) for t in a.theta] == [51, 51, 21]
    assert all(np.array_equal(x, y) for x, y in zip(a.u, b.u)) and a.n_samples == 120
    assert all(np.all((u >= 0) & (u <= 25e3)) for u in a.u) and all(t[0] == 0.0 for t in a.theta)


@pytest.mark.slow
def test_a_tiny_training_run_gives_a_model_that_loads(tmp_path):
    data = collect(600, seed=1)
    model, hist = fit(data, LstmSettings(hidden=8, layers=1, epochs=2, seed=0), log=None)
    assert hist["epochs_run"] == 2 and len(hist["val"]) == 2 and math.isfinite(hist["best_val"])
    assert hist["train_episodes"] == 1 and hist["val_episodes"] == 1
    folder = save_model(model, tmp_path / "tiny", provenance={"validation_loss": hist["best_val"]})
    c = LstmController(load_model(folder), "closed_loop")
    u, _ = c.act(c.initial_state(), 0.2, [0.2, 0.25])
    assert 0.0 <= u <= 25e3



@pytest.fixture(scope="module")
def sim():
    from finger_sim import FingerConfig, FingerSim
    return FingerSim(FingerConfig())  # the plant the shipped model was trained on


@pytest.mark.slow
def test_shipped_model_tracks_a_slow_sine_closed_loop_better_than_open_loop(sim):
    """Measured with the shipped model (200 steps from rest, sine 0.6 ± 0.2 rad at 0.1 Hz; the model
    retrained on 2026-12-24's plant): closed loop 0.233 deg mean |e| over all steps, 0.020 deg
    after 1 s; open loop 0.474 and 0.058 deg (the model of 2026-12-18 on its own plant: 0.86 and
    0.009 closed, 1.42 and 0.086 open). The bounds leave a margin of about 6x and 2.5x."""
    from finger_sim.reference import sine
    ref = sine(amplitude=0.2, offset=0.6, frequency=0.1, duration=10.0)
    res = {mode: track(LstmController(load_model(DEFAULT_MODEL), mode), ref, 200, sim)
           for mode in ("open_loop", "closed_loop")}
    closed, open_ = res["closed_loop"], res["open_loop"]
    assert closed["mean_abs_deg"] < 1.5
    assert closed["mean_abs_after_1s_deg"] < 0.05
    assert np.all((closed["pressure"] >= 0) & (closed["pressure"] <= sim.model.config.limits.p_max))
    assert open_["mean_abs_deg"] > closed["mean_abs_deg"]
    assert open_["mean_abs_after_1s_deg"] > closed["mean_abs_after_1s_deg"]




@pytest.mark.parametrize("change, message", [
    (dict(samples=10), "samples must be in [800, 1e+08], got 10"),
    (dict(lr=0.0), "lr must be in [1e-08, 1], got 0.0"),
    (dict(plant="soft"), "plant must be one of physical, linear, got 'soft'"),
    (dict(history_noise=float("nan")), "history_noise must be in [0, 1] rad, got nan"),
])
def test_bad_lstm_settings_are_one_line_naming_the_field(change, message):
    with pytest.raises(ValueError) as info:
        LstmSettings(**change)
    assert str(info.value) == message
