"""Error-controlled time stepping (finger_sim.stepping): the error it promises, what it reports,
its refusals, and that it keeps save and restore bit-exact."""
import math

import numpy as np
import pytest

from finger_sim import FingerConfig, FingerModel, FingerSim
from finger_sim.config import linear_finger
from finger_sim.errors import ConfigError
from finger_sim.model import FingerState


@pytest.fixture(scope="module")
def toy_configs():
    base = linear_finger(mesh_nodes=200)
    return base, base.replace(**{"solver.tolerance": 1e-4})


def run(model, pressures):
    state, out = model.initial_state(), []
    for p in pressures:
        r = model.step(state, p)
        state = r.state
        out.append(r)
    return out


@pytest.mark.parametrize("value", [-1e-3, 1e-9, 0.5, math.nan, math.inf])
def test_a_tolerance_out_of_range_is_refused_naming_the_setting_and_its_limits(value):
    with pytest.raises(ConfigError, match=r"solver\.tolerance.*0 \(fixed substeps\) or in \[1e-07, 0\.1\] rad"):
        FingerConfig().replace(**{"solver.tolerance": value})


@pytest.mark.parametrize("value", [-0.01, 0.6, math.nan])
def test_a_newton_share_out_of_range_is_refused_naming_the_setting_and_its_limits(value):
    with pytest.raises(ConfigError, match=r"solver\.newton_share.*in \[0, 0\.5\] \(0: by the residual alone\)"):
        FingerConfig().replace(**{"solver.newton_share": value})


def test_newton_stopped_at_a_share_of_the_tolerance_changes_the_default_plant_little_for_fewer_iterations():
    """The default plant's Newton stops once its estimated distance to the solution is 1 % of the
    error control's tolerance (and its residual is within 100 times the residual tolerance): along
    steps to p_max and back, θ moves by a small part of the plant's own time-stepping error (the
    distance to 64 fixed substeps), in fewer iterations. Measured 2026-12-24 on the plant with
    d-hat 0.02 mm: at most 0.14° (a period taken in 10 substeps instead of 11) against 2.76°, and
    217 against 249 iterations in the first period; 1.2e-4° on the plant with d-hat 0.1 mm."""
    p_max = FingerConfig().limits.p_max
    history = [p_max] * 6 + [0.3 * p_max] * 4 + [0.7 * p_max] * 4
    thetas, iterations = {}, {}
    for share in (0.0, FingerConfig().solver.newton_share):
        sim = FingerSim(FingerConfig().replace(**{"solver.newton_share": share}))
        results = [sim.step(p) for p in history]
        thetas[share] = np.degrees([r.observation.tip_angle for r in results])
        iterations[share] = sum(r.newton_iterations for r in results)
    converged = FingerSim(FingerConfig().replace(**{"solver.tolerance": 0.0, "solver.substeps": 64}))
    reference = np.degrees([converged.step(p).observation.tip_angle for p in history])
    share = FingerConfig().solver.newton_share
    assert share > 0.0
    moved = np.abs(thetas[share] - thetas[0.0]).max()
    assert moved < 0.2 and moved < 0.1 * np.abs(thetas[0.0] - reference).max()
    assert iterations[share] < 0.9 * iterations[0.0]
    assert np.ptp(thetas[0.0]) > 30.0  # the history really bends the finger


def test_newton_stopped_early_still_lets_the_oracle_put_theta_on_the_reference():
    """θ(p) of the default plant stays continuous where Newton stops early: the oracle meets the
    first 60 samples of `test` within 0.01° (0.002° measured). Stopped by its estimated distance
    alone, one stage came out 0.032° short at step 45 (10 Newton iterations against 13 a
    hundredth of a pascal higher), and the oracle missed by 0.029° there."""
    from finger_sim.oracle import follow
    from finger_sim.reference import trajectory_from_spec

    run = follow(FingerSim(FingerConfig()).model, trajectory_from_spec("test"), 60)
    assert np.abs(run.error_deg).max() < 0.01


def test_error_control_shortens_the_substeps_after_a_jump_and_lengthens_them_at_rest(toy_configs):
    _, adaptive = toy_configs
    results = run(FingerModel(adaptive), [20e3] * 100)  # the toy settles in about 3 s
    first, last = results[0], results[-1]
    assert first.substeps > 1, "a step from rest to 20 kPa in one substep is not within 1e-4 rad"
    assert last.substeps == 1, "a finger at rest under constant pressure needs no substeps"
    assert all(0.0 <= r.error <= 1e-4 for r in results)
    assert results[-1].state.substep == pytest.approx(adaptive.solver.dt)


def test_error_control_is_closer_to_the_converged_transient_than_one_fixed_substep(toy_configs):
    fixed, adaptive = toy_configs
    pressures = [20e3] * 6 + [5e3] * 6
    converged = [r.observation.tip_angle for r in run(FingerModel(fixed.replace(**{"solver.substeps": 64})), pressures)]
    coarse = [r.observation.tip_angle for r in run(FingerModel(fixed), pressures)]
    controlled = [r.observation.tip_angle for r in run(FingerModel(adaptive), pressures)]
    err_coarse = np.abs(np.subtract(coarse, converged)).max()
    err_controlled = np.abs(np.subtract(controlled, converged)).max()
    assert err_controlled < 0.25 * err_coarse
    assert np.degrees(err_controlled) < 1.0  # the local tolerance, 1e-4 rad a substep, summed over ~60 substeps


def test_the_default_plant_with_error_control_meets_the_transient_target():
    """θ 0.25 s after a step to p_max within 5 % of 64 fixed SDIRK2 substeps (it is 24 % short
    with the two fixed ones)."""
    config = FingerConfig()
    p = config.limits.p_max
    reference = FingerSim(config.replace(**{"solver.tolerance": 0.0, "solver.substeps": 64}))
    controlled = FingerSim(config.replace(**{"solver.tolerance": 1e-3}))
    for _ in range(5):
        want = reference.step(p).observation.tip_angle
        got = controlled.step(p)
    assert got.observation.tip_angle == pytest.approx(want, rel=0.05)
    assert got.substeps >= 1 and got.newton_iterations > 0


def test_a_restored_state_steps_exactly_as_the_saved_one_under_error_control(tmp_path, toy_configs):
    _, adaptive = toy_configs
    model = FingerModel(adaptive)
    state = model.initial_state()
    for p in (20e3, 20e3, 3e3):
        state = model.step(state, p).state
    assert 0.0 < state.substep <= adaptive.solver.dt
    path = tmp_path / "state.npz"
    state.save(path)
    restored = FingerState.load(path)
    assert restored.substep == state.substep
    a, b = model.step(state, 12e3), model.step(restored, 12e3)
    assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.v, b.state.v)
    assert a.substeps == b.substeps and a.state.substep == b.state.substep


def test_a_state_saved_before_error_control_existed_still_loads(tmp_path, toy_configs):
    fixed, _ = toy_configs
    state = FingerModel(fixed).initial_state()
    path = tmp_path / "old.npz"
    with open(path, "wb") as f:  # the earlier format: no 'substep'
        np.savez(f, x=state.x, v=state.v, pressure=0.0, time=0.0, step=0, model_id=state.model_id)
    assert FingerState.load(path).substep == 0.0


def test_fixed_substeps_report_their_count(toy_configs):
    fixed, _ = toy_configs
    r = run(FingerModel(fixed.replace(**{"solver.substeps": 3})), [10e3])[0]
    assert (r.substeps, r.refinements, r.error, r.state.substep) == (3, 0, 0.0, 0.0)


class _PlateauPlant:
    """A plant whose substep error is known: (h / dt)^2 times 0.08 of the tolerance where the
    substep ends in the period's first half, 1.5 times where it ends later. So a whole period
    comes out at 1.5 times the tolerance, and its halves at 0.02 and 0.375 of it: what a tuned
    PI's plateaus gave the default plant (1.06, 0.02 and 0.38, docs/simulator.md)."""

    def __init__(self, dt, tol):
        self.dt, self.tol, self.h, self.t0 = dt, tol, 0.0, 0.0

    def stage(self, state0, x, p, h, coef, candidate, fallback, backward_euler):
        self.h, self.t0 = h, x
        return x + h, 1, x

    def angle_error(self, x1, est):
        end = round((self.t0 + self.h) / self.dt * 1024) % 1024 or 1024  # in ticks of the period
        return self.tol * (self.h / self.dt) ** 2 * (0.08 if end <= 512 else 1.5)


def test_a_period_whose_second_half_is_near_the_tolerance_is_not_tried_whole_again_and_again():
    from types import SimpleNamespace

    from finger_sim.stepping import advance

    solver = SimpleNamespace(dt=0.05, scheme="euler", tolerance=1e-3, substeps=1)
    plant = _PlateauPlant(solver.dt, solver.tolerance)
    x, v, last, periods = 0.0, 1.0, 0.0, []
    for _ in range(10):
        period = advance(plant, solver, None, x, v, 0.0, last)
        x, v, last = period.x, period.v, period.last_substep
        periods.append((period.substeps, period.rejected))
    assert periods[0] == (2, 1)  # the first period is tried whole once
    assert periods[1:] == [(2, 0)] * 9  # then two halves, none rejected
    assert x == pytest.approx(10 * solver.dt)
