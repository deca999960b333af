import math
from pathlib import Path

import pytest
import yaml

from fmc_controller import FiniteMemoryController, WeightsFileError, load_weights, pid_controller, save_weights
from fmc_controller.weights import write_weights_data

DEFAULT = Path(__file__).resolve().parents[1] / "weights" / "default.yaml"


def good(**changes):
    data = dict(schema="fmc_weights/1", memory_units=2, weights=[1.0, -2.0, 0.5], bias=0.0, activation="sigmoid",
                scale=400.0, offset=-200.0, dt=0.05, p_max=25e3, provenance={"algorithm": "test"})
    data.update(changes)
    return data


def write(tmp_path, data, name="w.yaml"):
    """A weights file of ``data`` (signed, as the trainer writes it), or of the text ``data`` as it is."""
    p = tmp_path / name
    if isinstance(data, str):
        p.write_text(data)
        return p
    return write_weights_data(p, data)


def test_round_trip_and_arithmetic(tmp_path):
    c, data = load_weights(write(tmp_path, good()))
    assert c.memory_units == 2 and c.offset == -200.0
    u, s = c.step(c.initial_state(1000.0), 0.3, 0.2)  # e = 0.1
    z = 1.0 * 0.1
    assert u == pytest.approx(1000.0 + 400.0 / (1 + math.exp(-z)) - 200.0)
    saved = save_weights(tmp_path / "again.json", c, 0.05, data["provenance"])
    c2, _ = load_weights(saved)
    assert c2 == c


@pytest.mark.parametrize("name", ["default.yaml", "fmc_dqn.yaml", "fmc_sac.yaml"])
def test_the_shipped_fmcs_load_and_carry_their_provenance(name):
    path = DEFAULT.parent / name
    c, data = load_weights(path)
    prov = data["provenance"]
    assert c.memory_units == 4 and prov["algorithm"].startswith(("FMC-DDPG", "FMC-DQN", "FMC-SAC"))
    assert prov["complete"] and "seed" in prov
    if prov["episodes"] == 0:  # the training never beat its start, the PI it was initialised from: it says so
        assert prov["training_samples"] == 0 and prov["config"]["actor_init"] == "pi"
        assert prov["config"]["initial_gains"] == [2000.0, 640000.0] and prov["episodes_run"] >= 1
    else:
        assert prov["training_samples"] > 0


def test_the_shipped_fmc_dqn_is_its_start_the_pi_rounded_to_the_increments():
    """FMC-DQN's learning never beat its start on the physical finger (docs/training.md): the file is that start."""
    import numpy as np

    c, data = load_weights(DEFAULT.parent / "fmc_dqn.yaml")
    assert data["provenance"]["episodes"] == 0 and data["provenance"]["episodes_run"] == 60
    kp, ki, dt = 2000.0, 640000.0, 0.05
    increments = np.asarray(c.increments)
    rng = np.random.default_rng(0)
    for _ in range(100):
        e = rng.normal(0.0, 0.01, c.memory_units + 1)  # [rad]
        pi = -(kp + ki * dt) * e[0] + kp * e[1]
        assert increments[int(np.argmax(c.scores(e)))] == increments[np.argmin(np.abs(increments - pi))]


def test_the_shipped_direct_fmc_is_of_the_ddpg_class_and_says_how_it_was_found():
    c, data = load_weights(DEFAULT.parent / "fmc_direct.yaml")
    prov = data["provenance"]
    assert c.memory_units == 4 and c.activation == "tanh" and c.scale == 8000.0  # 0.8 p_max, the DDPG's bound
    # found by L-BFGS-B on the exact gradient from the PI (finger reproduce, 2026-12-24): each of its
    # evaluations runs the six validation references, and the start and the result are scored once more
    assert prov["algorithm"].startswith("L-BFGS-B") and prov["validation_excess_deg"] < prov["start_validation_excess_deg"]
    assert prov["validation_seeds"] == [1000, 1001, 1002, 1003, 1004, 1005]
    assert prov["training_samples"] == (prov["evaluations"] + 2) * 6 * 400


@pytest.mark.parametrize("data, message", [
    (None, "no such weights file"),
    ("schema: fmc_weights/1\nweights: [1.0, 2", "not valid YAML"),
    (good(schema="fmc_weights/0"), "schema is 'fmc_weights/0'"),
    ({k: v for k, v in good().items() if k != "provenance"}, "missing provenance"),
    (good(weights=[1.0, 2.0]), "memory_units \\+ 1 = 3"),
    (good(weights=[1.0, float("nan"), 0.0]), "weights\\[1\\] must be a finite number"),
    (good(activation="relu"), "activation must be one of"),
    (good(extra=1), "unknown keys extra"),
    ("[1, 2, 3]", "expected a mapping"),
])
def test_bad_files_fail_with_one_line_naming_the_file(tmp_path, data, message):
    path = tmp_path / "missing.yaml" if data is None else write(tmp_path, data)
    with pytest.raises(WeightsFileError, match=message) as info:
        load_weights(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_pid_equals_a_textbook_incremental_pid():
    kp, ki, kd, dt = 2e4, 1e5, 300.0, 0.05
    c = pid_controller(kp, ki, kd, dt, p_max=1e9)
    s = c.initial_state(pressure=1e4)
    u_ref, e1, e2 = 1e4, 0.0, 0.0
    for theta, ref in [(0.0, 0.2), (0.05, 0.2), (0.12, 0.25), (0.3, 0.25), (0.26, 0.25)]:
        e = ref - theta
        u_ref += kp * (e - e1) + ki * dt * e + kd / dt * (e - 2 * e1 + e2)
        e2, e1 = e1, e
        u, s = c.step(s, theta, ref)
        assert u == pytest.approx(u_ref)
    assert isinstance(c, FiniteMemoryController) and c.memory_units == 2


def _discrete(**over):
    data = dict(schema="fmc_weights/1", memory_units=1, weights=[[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]],
                bias=[0.0, 0.0, 0.1], activation="argmax", increments=[100.0, -100.0, 0.0], dt=0.05, p_max=25e3,
                provenance={"algorithm": "test"})
    data.update(over)
    return data


def test_a_dqn_fmc_round_trips_and_picks_the_best_scored_increment(tmp_path):
    from fmc_controller import DiscreteFiniteMemoryController

    c, _ = load_weights(write(tmp_path, _discrete(), "dqn.yaml"))
    assert isinstance(c, DiscreteFiniteMemoryController) and c.memory_units == 1
    state = c.initial_state(1000.0)
    u, state = c.step(state, 0.5, 0.0)  # e = +0.5: scores [0.5, -0.5, 0.1] -> +100 Pa
    assert u == 1100.0 and state.errors == (0.5, 0.0)
    u, state = c.step(state, 0.0, 0.5)  # e = -0.5: scores [-0.5, 0.5, 0.1] -> -100 Pa
    assert u == 1000.0
    u, _ = c.step(state, 0.0, 0.0)  # e = 0: the bias picks 0 Pa
    assert u == 1000.0
    again, _ = load_weights(save_weights(tmp_path / "again.json", c, 0.05, {"algorithm": "test"}))
    assert again == c


def _hidden(**over):
    """Two sigmoid units over [e_t, e_t-1]: unit 0 fires for e_t > 0, unit 1 for e_t < 0."""
    layer = dict(hidden_weights=[[50.0, 0.0], [-50.0, 0.0]], hidden_bias=[0.0, 0.0],
                 weights=[[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], bias=[0.0, 0.0, 0.01])
    data = _discrete(**dict(layer, **over))
    return {k: v for k, v in data.items() if v is not None}


def test_a_dqn_fmc_with_a_sigmoid_hidden_layer_round_trips_and_scores_through_it(tmp_path):
    import math

    c, _ = load_weights(write(tmp_path, _hidden(), "dqn.yaml"))
    assert c.memory_units == 1 and len(c.hidden_weights) == 2
    h = [1 / (1 + math.exp(-50 * 0.5)), 1 / (1 + math.exp(50 * 0.5))]
    assert c.scores((0.5, 0.0)) == pytest.approx([h[0], h[1], 0.5 * (h[0] + h[1]) + 0.01])
    u, _ = c.step(c.initial_state(1000.0), 0.5, 0.0)  # e > 0: unit 0 -> +100 Pa
    assert u == 1100.0
    u, _ = c.step(c.initial_state(1000.0), 0.0, 0.5)  # e < 0: unit 1 -> -100 Pa
    assert u == 900.0
    u, _ = c.step(c.initial_state(1000.0), 0.0, 1e6)  # a huge error: the sigmoid saturates, no overflow
    assert u == 900.0
    again, _ = load_weights(save_weights(tmp_path / "again.yaml", c, 0.05, {"algorithm": "test"}))
    assert again == c


@pytest.mark.parametrize("over, needle", [
    (dict(hidden_bias=[0.0]), "hidden_bias must be a list of one number per hidden unit (2)"),
    (dict(hidden_weights=[[1.0], [1.0]]), "hidden_weights[0] must be a list of memory_units + 1 = 2"),
    (dict(hidden_weights=[]), "hidden_weights must be a list of rows"),
    (dict(weights=[[1.0, 0.0, 0.0]] * 3), "weights[0] must be a list of 2 numbers (one per hidden unit)"),
    (dict(hidden_bias=[0.0, float("inf")]), "hidden_bias[1] must be a finite number"),
])
def test_bad_hidden_layers_name_the_field(tmp_path, over, needle):
    path = tmp_path / "dqn.yaml"
    path.write_text(yaml.safe_dump(_hidden(**over)))
    with pytest.raises(WeightsFileError) as err:
        load_weights(path)
    assert str(path) in str(err.value) and needle in str(err.value)


@pytest.mark.parametrize("over, needle", [
    (dict(increments=[1.0]), "at least 2"),
    (dict(weights=[[1.0, 0.0], [1.0, 0.0]]), "one row per increment"),
    (dict(weights=[[1.0], [1.0], [1.0]]), "weights[0] must be a list of memory_units + 1 = 2"),
    (dict(bias=0.0), "bias must be a list"),
    (dict(increments=[1.0, float("nan"), 0.0]), "increments[1] must be a finite number"),
    (dict(scale=3.0), "scale do not apply"),
])
def test_bad_dqn_fmc_files_name_the_field(tmp_path, over, needle):
    path = tmp_path / "dqn.yaml"
    path.write_text(yaml.safe_dump(_discrete(**over)))
    with pytest.raises(WeightsFileError) as err:
        load_weights(path)
    assert str(path) in str(err.value) and needle in str(err.value)


def test_increments_only_with_argmax(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_discrete(activation="tanh", weights=[1.0, 0.0], bias=0.0)))
    with pytest.raises(WeightsFileError, match="increments belong to activation argmax"):
        load_weights(path)
    path.write_text(yaml.safe_dump(_hidden(activation="tanh", weights=[1.0, 0.0], bias=0.0, increments=None)))
    with pytest.raises(WeightsFileError, match="hidden_weights, hidden_bias belong to activation argmax"):
        load_weights(path)


@pytest.mark.parametrize("changes, needle", [
    (dict(activation="tanh", scale=2e5, offset=0.0), "increments up to 200000 Pa a step (scale 200000, offset 0) "
                                                       "exceed p_max 25000 Pa"),
    (dict(activation="linear", scale=1.0, offset=0.0, weights=[-2e6, 0.0, 0.0]), "a steady 1 deg error moves the pressure by "
                                                                     "34906.6 Pa a step, more than p_max 25000 Pa"),
    (dict(weights=[0.0, 0.0, 0.0]), "every weight (or the scale) is 0"),
    (dict(increments=[0.0, 100.0, 300.0]), "every increment is >= 0: the pressure can only go up"),
    (dict(increments=[-3e4, 0.0, 100.0]), "increments up to 30000 Pa a step exceed p_max 25000 Pa"),
])
def test_implausible_weights_are_warned_about_with_the_limit_named(tmp_path, changes, needle):
    from fmc_controller.weights import implausible

    data = _discrete(**changes) if "increments" in changes else good(**changes)
    warnings = implausible(load_weights(write(tmp_path, data))[0])
    assert len(warnings) == 1 and needle in warnings[0], warnings


def test_the_shipped_and_the_test_weights_are_plausible(tmp_path):
    from fmc_controller.weights import implausible

    for path in sorted(DEFAULT.parent.glob("*.yaml")):
        assert implausible(load_weights(path)[0]) == [], path
    assert implausible(load_weights(write(tmp_path, good()))[0]) == []
    assert implausible(load_weights(write(tmp_path, _discrete(), "d.yaml"))[0]) == []
