"""The LSTM inverse-model controller: state carrying, the two modes' inputs, model files, the
shipped default model, the node's settings (its training and tracking: trainer/test/test_lstm_training.py)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from lstm_controller import InverseModel, LstmController, ModelFileError, load_model, save_model
from lstm_controller.io import SCHEMA

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "default"

torch.set_num_threads(1)


def random_model(hidden=8, layers=2, seed=0):
    torch.manual_seed(seed)
    m = InverseModel(hidden, layers, 2, (0.7, 0.72), (0.4, 0.41), 12000.0, 7000.0)
    m.metadata = {"dt": 0.05, "p_max": 25e3, "provenance": {"algorithm": "random init, test"}}
    return m


def gate_model(w_first, w_second):
    """One LSTM unit whose input, forget and output gates are saturated open/closed/open:
    h_t = tanh(tanh(w_first * x0 + w_second * x1)), no memory; u = 1e4 + 1e4 h_t."""
    m = InverseModel(1, 1, 2, (0.0, 0.0), (1.0, 1.0), 1e4, 1e4)
    with torch.no_grad():
        for p in m.parameters():
            p.zero_()
        m.lstm.weight_ih_l0[2] = torch.tensor([w_first, w_second])  # the cell input g
        m.lstm.bias_ih_l0[:] = torch.tensor([50.0, -50.0, 0.0, 50.0])  # i open, f closed, o open
        m.head.weight[0, 0] = 1.0
    m.metadata = {"dt": 0.05, "p_max": 25e3}  # u spans 0..20 kPa: no clipping at this p_max
    return m


def expected_gate_u(z):
    return 1e4 + 1e4 * math.tanh(math.tanh(z))


# ----------------------------------------------------------------------------- controller

@pytest.mark.parametrize("mode", ["open_loop", "closed_loop"])
def test_carried_state_step_by_step_equals_the_whole_sequence(mode):
    model = random_model()
    c = LstmController(model, mode, p_max=1e9)  # no clipping: compare the raw outputs
    rng = np.random.default_rng(1)
    theta = rng.uniform(0.0, 1.5, 40)
    ref = rng.uniform(0.0, 1.5, 41)
    state = c.initial_state()
    got, pairs = [], []
    for k in range(40):
        u, state = c.act(state, theta[k], [ref[k], ref[k + 1]])
        got.append(u)
        pairs.append((theta[k] if mode == "closed_loop" else ref[k], ref[k + 1]))
    with torch.no_grad():
        whole, (h, cell) = model.predict(torch.tensor([pairs], dtype=torch.float32))
    assert np.allclose(got, whole[0].numpy(), rtol=1e-5, atol=0.05)
    assert torch.allclose(state.h, h, atol=1e-6) and torch.allclose(state.c, cell, atol=1e-6)


def test_act_does_not_modify_the_state_it_is_given():
    c = LstmController(random_model(), "closed_loop")
    s0 = c.initial_state()
    u1, s1 = c.act(s0, 0.3, [0.3, 0.35])
    h1 = s1.h.clone()
    u2, s2 = c.act(s1, 0.32, [0.35, 0.4])
    u2_again, _ = c.act(s1, 0.32, [0.35, 0.4])  # a replayed state gives the same answer
    assert u2 == u2_again and torch.equal(s1.h, h1) and not torch.equal(s2.h, s1.h)
    assert torch.count_nonzero(s0.h) == 0 and c.act(s0, 0.3, [0.3, 0.35])[0] == u1


def test_open_loop_feeds_the_reference_pair_and_closed_loop_the_measurement():
    # a model that sees only its first input: open loop reads theta_r(t), closed loop theta(t)
    first = gate_model(1.0, 0.0)
    u, _ = LstmController(first, "open_loop").act(LstmController(first).initial_state(), 0.9, [0.2, 0.5])
    assert u == pytest.approx(expected_gate_u(0.2), rel=1e-5)
    u, _ = LstmController(first, "closed_loop").act(LstmController(first).initial_state(), 0.9, [0.2, 0.5])
    assert u == pytest.approx(expected_gate_u(0.9), rel=1e-5)
    # a model that sees only its second input: both modes read theta_r(t + dt), never later points
    second = gate_model(0.0, 1.0)
    for mode in ("open_loop", "closed_loop"):
        c = LstmController(second, mode)
        u, _ = c.act(c.initial_state(), 0.9, [0.2, -0.5, 3.0])
        assert u == pytest.approx(expected_gate_u(-0.5), rel=1e-5)
        assert c.inputs(0.9, [0.2, -0.5]) == ((0.9 if mode == "closed_loop" else 0.2), -0.5)


def test_output_is_clipped_to_the_pressure_range():
    m = gate_model(1.0, 0.0)
    c = LstmController(m, "closed_loop", p_max=15e3)
    assert c.act(c.initial_state(), 5.0, [0.0, 0.0])[0] == 15e3   # 1e4 + 1e4 tanh(tanh 5) > 15e3
    m.set_normalisation((0.0, 0.0), (1.0, 1.0), -1e5, 1e4)
    c = LstmController(m, "closed_loop", p_max=15e3)
    assert c.act(c.initial_state(), 0.0, [0.0, 0.0])[0] == 0.0


def test_bad_calls_and_settings_are_refused():
    c = LstmController(random_model(), "closed_loop")
    with pytest.raises(ValueError, match="at least 2 points"):
        c.act(c.initial_state(), 0.3, [0.3])
    with pytest.raises(ValueError, match="at least 2 points"):
        c.act(c.initial_state(), 0.3, np.array([]))
    with pytest.raises(ValueError, match="non-finite"):
        c.act(c.initial_state(), float("nan"), [0.3, 0.3])
    with pytest.raises(ValueError, match="mode"):
        LstmController(random_model(), "feedforward")
    with pytest.raises(ValueError, match="p_max"):
        LstmController(random_model(), "open_loop", p_max=0.0)


# ----------------------------------------------------------------------------- files

def test_save_load_round_trip(tmp_path):
    m = random_model(hidden=6, layers=3, seed=4)
    folder = save_model(m, tmp_path / "m", provenance={"algorithm": "test", "seed": 4})
    assert sorted(p.name for p in folder.iterdir()) == ["model.json", "model.pt"]
    meta = json.loads((folder / "model.json").read_text())
    assert meta["schema"] == SCHEMA and meta["hidden_size"] == 6 and meta["num_layers"] == 3
    for path in (folder, folder / "model.json", folder / "model.pt"):
        back = load_model(path)
        assert back.normalisation() == m.normalisation()
        assert back.metadata["provenance"] == {"algorithm": "test", "seed": 4} and back.metadata["p_max"] == 25e3
        for k, v in m.state_dict().items():
            assert torch.equal(v, back.state_dict()[k])
    x = torch.rand(1, 20, 2)
    with torch.no_grad():
        assert torch.equal(m.predict(x)[0], back.predict(x)[0])


def _saved(tmp_path):
    return save_model(random_model(), tmp_path / "m", provenance={"algorithm": "test"})


def _edit_json(folder, edit):
    p = folder / "model.json"
    meta = json.loads(p.read_text())
    edit(meta)
    p.write_text(json.dumps(meta))  # allow_nan: NaN is written as the bare token NaN
    return p


def _truncate_pt(folder):
    p = folder / "model.pt"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return p


def _pt(folder, state):
    torch.save(state, folder / "model.pt")
    return folder / "model.pt"


def _nan_tensor(folder):
    state = torch.load(folder / "model.pt", weights_only=True)
    state["lstm.weight_hh_l1"][3, 2] = float("nan")
    return _pt(folder, state)


def _signed(make):
    """The damage, then the folder signed anew (`finger sign`, a hand edit accepted on purpose): the
    checks of the tensors themselves must still catch it."""
    from finger_common.checksum import sign

    return lambda f: (make(f), sign(f))[0]


BAD_FILES = {
    "missing folder": (lambda f: f / "nowhere", "nowhere", "file not found"),
    "missing json": (lambda f: ((f / "model.json").unlink(), f)[1], "model.json", "file not found"),
    "missing pt": (lambda f: ((f / "model.pt").unlink(), f)[1], "model.pt", "file not found"),
    "truncated pt": (_signed(_truncate_pt), "model.pt", "not a readable torch state dict"),
    "garbage pt": (_signed(lambda f: ((f / "model.pt").write_bytes(b"\x00garbage" * 50), f)[1]), "model.pt",
                   "not a readable torch state dict"),
    "pt of no tensors": (_signed(lambda f: _pt(f, {"lstm.weight_ih_l0": 3})), "model.pt", "state dict of named tensors"),
    "pt changed": (lambda f: ((f / "model.pt").write_bytes((f / "model.pt").read_bytes()[:-8] + bytes(8)), f)[1],
                   "model.pt", "that model.json records: the file was damaged or replaced"),
    "invalid json": (lambda f: ((f / "model.json").write_text('{"schema": "lstm_inverse_model/1",'), f)[1],
                     "model.json", "invalid JSON"),
    "json not an object": (lambda f: ((f / "model.json").write_text("[1, 2]"), f)[1], "model.json", "JSON object"),
    "wrong schema": (lambda f: _edit_json(f, lambda m: m.update(schema="fmc_weights/1")), "model.json",
                     "schema 'fmc_weights/1' is not 'lstm_inverse_model/1'"),
    "no schema": (lambda f: _edit_json(f, lambda m: m.pop("schema")), "model.json", "no 'schema' key"),
    "missing key": (lambda f: _edit_json(f, lambda m: m.pop("hidden_size")), "model.json", "missing key(s) hidden_size"),
    "missing normalisation key": (lambda f: _edit_json(f, lambda m: m["normalisation"].pop("output_std")),
                                  "model.json", "normalisation.output_std"),
    "hidden size mismatch": (_signed(lambda f: _edit_json(f, lambda m: m.update(hidden_size=16))), "model.pt",
                             "has shape"),
    "layer count mismatch": (_signed(lambda f: _edit_json(f, lambda m: m.update(num_layers=3))), "model.pt",
                             "tensors do not match the metadata"),
    "model.json edited": (lambda f: _edit_json(f, lambda m: m["normalisation"].update(output_mean=4000.0)),
                          "model.json", "its content differs from the sha256 its manifest records: edited by hand"),
    "NaN in a tensor": (_signed(_nan_tensor), "model.pt", "NaN or infinite"),
    "NaN in normalisation": (lambda f: _edit_json(f, lambda m: m["normalisation"].update(output_mean=float("nan"))),
                             "model.json", "must be a finite number"),
    "inf in normalisation": (lambda f: _edit_json(f, lambda m: m["normalisation"]["input_std"].__setitem__(
        1, float("inf"))), "model.json", "finite numbers"),
    "zero std": (lambda f: _edit_json(f, lambda m: m["normalisation"].update(output_std=0.0)), "model.json", "> 0"),
    "bad dt": (lambda f: _edit_json(f, lambda m: m.update(dt=-1)), "model.json", "'dt' must be"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_every_bad_file_fails_with_one_line_naming_it(tmp_path, case):
    make, name, problem = BAD_FILES[case]
    folder = _saved(tmp_path)
    target = make(folder)
    arg = folder if case not in ("missing folder",) else target
    with pytest.raises(ModelFileError) as info:
        load_model(arg)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in msg and name in msg and problem in msg, msg


# ----------------------------------------------------------------------------- the shipped model

def test_shipped_default_model_is_documented():
    model = load_model(DEFAULT_MODEL)
    prov = model.metadata["provenance"]
    for key in ("command", "samples", "epochs", "seed", "validation_loss", "date", "wall_time_s", "data", "config"):
        assert key in prov, key
    assert prov["samples"] == 20000 and math.isfinite(prov["validation_loss"])
    assert (DEFAULT_MODEL / "model.pt").stat().st_size < 200_000


# ----------------------------------------------------------------------------- the node's build()

class FakeNode:
    """What build() uses of an rclpy Node: parameters and a logger."""

    def __init__(self, **overrides):
        self.overrides, self.values, self.logged = overrides, {}, []

    def declare_parameter(self, name, default, descriptor=None):
        self.values[name] = self.overrides.get(name, default)

    def has_parameter(self, name):
        return name in self.values

    def get_parameter(self, name):
        return type("P", (), {"value": self.values[name]})()

    def get_logger(self):
        return type("L", (), {"info": lambda _s, msg: self.logged.append(msg)})()


def test_node_build_loads_the_default_and_refuses_bad_settings(tmp_path):
    pytest.importorskip("rcl_interfaces")
    pytest.importorskip("finger_common.controller_node")
    from lstm_controller.node import build, default_model_path
    assert (default_model_path() / "model.json").is_file()
    c = build(FakeNode())
    assert isinstance(c, LstmController) and c.mode == "closed_loop" and c.p_max == 10000.0
    assert build(FakeNode(mode="open_loop", p_max=20000.0)).p_max == 20000.0
    with pytest.raises(ValueError, match="parameter 'mode'"):
        build(FakeNode(mode="closedloop"))
    with pytest.raises(ModelFileError, match="file not found") as info:
        build(FakeNode(model=str(tmp_path / "none")))
    assert "\n" not in str(info.value)
    assert build(FakeNode(simulator_dt=0.05, simulator_p_max=10e3)).p_max == 10e3, "the simulator's p_max"
    with pytest.raises(ValueError, match=r"default: dt 0.05 s differs from the simulator's solver.dt 0.02 s"):
        build(FakeNode(simulator_dt=0.02, simulator_p_max=10e3))
