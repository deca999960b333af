"""The feasibility oracle: exact where a pressure reaches the target, saturated where none does,
within the model's own limits, and the floor that says which parts of a reference are followable."""
import math

import numpy as np
import pytest

from finger_sim import FingerConfig, FingerModel
from finger_sim.config import linear_finger
from finger_sim.oracle import Oracle, OracleMemory, follow, followability
from finger_sim.reference import constant, stress_trajectory


@pytest.fixture(scope="module")
def model():
    return FingerModel(linear_finger())


def test_a_reachable_target_is_met_to_the_solver_tolerance(model):
    oracle = Oracle(model)
    state = model.initial_state()
    for target in (0.01, 0.03, 0.06):
        p, result, saturated = oracle.solve(state, target)
        assert saturated == "" and 0.0 < p < model.config.limits.p_max
        assert result.observation.tip_angle == pytest.approx(target, abs=1e-7)
        # the pressure it found, stepped again by the model, gives the same angle
        assert model.step(state, p).observation.tip_angle == result.observation.tip_angle


def test_targets_out_of_reach_saturate_at_the_nearer_limit(model):
    oracle = Oracle(model)
    rest = model.initial_state()
    p, result, saturated = oracle.solve(rest, 1.5)          # one step cannot bend the finger that far
    assert (p, saturated) == (model.config.limits.p_max, "max")
    assert result.observation.tip_angle < 1.0
    bent = model.step(rest, 20e3).state
    theta = model.observe(bent).tip_angle
    p, result, saturated = oracle.solve(bent, theta - 1.0)  # nor release it that far
    assert (p, saturated) == (0.0, "min") and result.observation.tip_angle > theta - 1.0


def test_the_rate_limit_narrows_the_range_the_oracle_searches():
    model = FingerModel(linear_finger().replace(**{"limits.max_rate": 20e3}))  # 1 kPa per 0.05 s step
    oracle = Oracle(model)
    state = model.step(model.initial_state(), 1e3).state
    assert oracle.range(state) == pytest.approx((0.0, 2e3))
    p, _, saturated = oracle.solve(state, 1.0)
    assert p == pytest.approx(2e3) and saturated == "max"


def test_act_reports_how_far_the_measured_angle_is_from_its_prediction(model):
    oracle = Oracle(model)
    memory = oracle.initial_state()
    p, memory = oracle.act(memory, 0.0, [0.0, 0.1])
    assert isinstance(memory, OracleMemory) and memory.mismatch == 0.0 and p > 0.0
    predicted = model.observe(memory.state).tip_angle
    _, later = oracle.act(memory, predicted + 0.01, [0.1, 0.1])
    assert later.mismatch == pytest.approx(0.01)
    held, after_nan = oracle.act(later, model.observe(later.state).tip_angle, [0.1, math.nan])
    assert held == later.state.pressure and after_nan.saturated == "hold"   # a NaN reference: hold
    assert after_nan.state.time == later.state.time + model.config.solver.dt


@pytest.mark.slow
def test_the_stress_trajectory_has_17_samples_no_pressure_can_follow(model):
    run = follow(model, stress_trajectory(), 401)
    f = followability(run)
    assert not f["followable"]
    assert f["saturated_spans_s"] == [(0.0, 0.05), (15.05, 15.3), (16.05, 16.55)]
    above = run.error_deg > 0.01
    assert above.sum() == 17
    assert run.error_deg[~above].max() < 1e-3                # everywhere else it is exact
    assert run.error_deg.max() > 15.0                        # the fast step up
    assert np.all((run.pressure >= 0.0) & (run.pressure <= model.config.limits.p_max))


def test_a_constant_reference_is_reached_at_full_pressure_then_held(model):
    run = follow(model, constant(0.4, 5.0), 40)
    # from rest, 0.4 rad takes the finger four steps at p_max and a fifth below it; then it is held
    assert run.saturated[:4].all() and not run.saturated[4:].any()
    assert (run.pressure[:4] == model.config.limits.p_max).all() and run.pressure[4] < model.config.limits.p_max
    assert run.error_deg[5:].max() < 1e-5 and run.error_deg[4] > 1.0


def test_bad_requests_are_one_line_errors(model):
    with pytest.raises(ValueError, match="steps must be >= 1"):
        follow(model, constant(0.4), 0)


def test_the_oracle_reads_its_plant_from_the_simulators_params_file(tmp_path):
    from pathlib import Path

    from finger_sim import ConfigError

    shipped = Path(__file__).resolve().parents[2] / "finger_bringup" / "config" / "finger_sim.yaml"
    assert FingerConfig.from_params_file(shipped) == FingerConfig()  # the shipped plant is the default one
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/finger_sim:\n  ros__parameters:\n    limits: {p_max: -3.0}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: .*limits.p_max"):
        FingerConfig.from_params_file(bad)
    bad.write_text("a: 1\n")
    with pytest.raises(ConfigError, match="bad.yaml: not a ROS params file"):
        FingerConfig.from_params_file(bad)
    with pytest.raises(ConfigError, match="missing.yaml: no such params file"):
        FingerConfig.from_params_file(tmp_path / "missing.yaml")


def test_a_reference_given_as_a_spec_is_read_and_a_bad_one_is_one_line():
    model = FingerModel(linear_finger().replace(mesh_nodes=150))
    run = follow(model, {"kind": "constant", "value": 0.3}, 3)
    assert run.theta_ref[0] == pytest.approx(0.3)
    for bad, needle in [("nonsense.csv", "file not found"), ({"kind": "sine", "frequency": -1}, "frequency"),
                        (42, "cannot read the reference 42")]:
        with pytest.raises(ValueError, match=needle) as err:
            follow(model, bad, 3)
        assert "\n" not in str(err.value) and "oracle: cannot read the reference" in str(err.value)
