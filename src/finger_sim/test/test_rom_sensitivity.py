"""Sensitivities of the reduced model's steps (the default plant): forward against finite
differences of whole steps, the adjoint as the forward's transpose, the tracking gradient."""
import numpy as np
import pytest

from finger_sim import FingerConfig, FingerSim, NewtonDivergenceError
from finger_sim.rom import ReducedFinger
from finger_sim.rom_kernels import tangent_change
from finger_sim.sensitivity import SensitivityError, StepSensitivity, step_and_sensitivity, tracking_cost_and_gradient

TIGHT = {"solver.newton_rtol": 1e-12, "solver.newton_atol": 1e-12, "solver.newton_share": 0.0, "solver.max_iterations": 60}


def _plant(**changes):
    sim = FingerSim(FingerConfig().replace(**{**TIGHT, **changes}))
    assert isinstance(sim.model, ReducedFinger)
    return sim


@pytest.fixture(scope="module")
def moving():
    """The default plant mid-motion with its walls in contact."""
    sim = _plant()
    for k in range(8):
        sim.step(8e3 * min(1.0, (k + 1) / 5))
    assert sim.observe().contact_force > 0
    return sim.model, sim.state


def _direction(model, seed):
    """A smooth change of the full state: a random combination of the basis (mass-scaled)."""
    q = np.random.default_rng(seed).standard_normal(model.modes)
    return model.to_v(q / np.linalg.norm(q))


def test_forward_sensitivities_match_finite_differences_of_whole_steps(moving):
    model, state = moving
    p = 8.5e3
    result = model.step(state, p)
    sens = StepSensitivity(model, state, result)
    # the barrier is stiff where the walls nearly touch (gaps of 10 um here): a difference quotient
    # is only accurate for state changes far below the gap, 1e-8 m here; and a pressure change of
    # 20 Pa already makes error control take 6 substeps instead of 5 (2026-12-24), so 0.2 Pa
    dx_dir, dv_dir = _direction(model, 1), _direction(model, 2)
    for dp, dx, dv, eps in ((1.0, None, None, 0.2), (0.0, dx_dir, None, 1e-9), (0.0, None, dv_dir, 1e-7)):
        jx, jv = sens.jvp(dp, dx, dv)
        outs = []
        for sign in (1.0, -1.0):
            s = state.copy()
            if dx is not None:
                s.x = s.x + sign * eps * dx
            if dv is not None:
                s.v = s.v + sign * eps * dv
            r = model.step(s, p + sign * eps * dp)
            outs.append((np.asarray(r.state.x), np.asarray(r.state.v)))
        fx = (outs[0][0] - outs[1][0]) / (2 * eps)
        fv = (outs[0][1] - outs[1][1]) / (2 * eps)
        assert np.abs(jx).max() > 0
        np.testing.assert_allclose(jx, fx, rtol=0, atol=1e-4 * np.abs(fx).max())
        np.testing.assert_allclose(jv, fv, rtol=0, atol=1e-4 * np.abs(fv).max())


def test_the_adjoint_is_the_transpose_of_the_forward(moving):
    model, state = moving
    sens = StepSensitivity(model, state, model.step(state, 8.5e3))
    dx, dv = _direction(model, 3), _direction(model, 4)
    gx, gv = np.random.default_rng(5).standard_normal((2,) + state.x.shape)
    jx, jv = sens.jvp(0.7, dx, dv)
    gp, ax, av = sens.vjp(gx, gv)
    forward = np.sum(gx * jx) + np.sum(gv * jv)
    adjoint = 0.7 * gp + np.sum(ax * dx) + np.sum(av * dv)
    assert adjoint == pytest.approx(forward, rel=1e-7)  # T, the damping's third derivative, is a difference quotient


@pytest.mark.parametrize("stepping", [pytest.param({"solver.tolerance": 0.0}, id="fixed substeps"),
                                      # 22-57 s in CI, one of the 20 slowest: the quick tier keeps the other
                                      pytest.param({"solver.tolerance": 1e-3}, id="error-controlled",
                                                   marks=pytest.mark.slow)])
def test_the_tracking_gradient_matches_finite_differences_on_the_default_plant(stepping):
    """Error control proposes substep lengths on a grid, so a change of 0.01 Pa leaves them as
    they were and the gradient (which holds them fixed) is the cost's derivative there too."""
    model = _plant(**stepping).model
    commands = 5e3 + 3e3 * np.sin(np.arange(6) * 0.9)
    reference = np.radians(np.linspace(10.0, 40.0, 6))
    cost, grad = tracking_cost_and_gradient(model, model.initial_state(), commands, reference)
    for k in (0, 2, 5):
        # 0.01 Pa: with fixed substeps the cost jumps by 1.4e-4 between 4 999.95 and 5 000.05 Pa in
        # the first period (d-hat 0.02 mm, 2026-12-24; at 0.005 Pa the difference is the gradient to
        # 1e-8): a difference across the jump is no derivative
        e = np.zeros(6)
        e[k] = 0.01
        cp = tracking_cost_and_gradient(model, model.initial_state(), commands + e, reference)[0]
        cm = tracking_cost_and_gradient(model, model.initial_state(), commands - e, reference)[0]
        assert grad[k] == pytest.approx((cp - cm) / 0.02, rel=1e-5, abs=1e-5 * np.abs(grad).max())


def test_a_failed_step_has_no_sensitivity():
    model = _plant(**{"solver.max_iterations": 1}).model
    state = model.initial_state()
    with pytest.raises(NewtonDivergenceError) as failed:
        model.step(state, model.config.limits.p_max)
    with pytest.raises(SensitivityError, match="no sensitivity of a failed step"):
        StepSensitivity(model, state, failed.value)


def test_the_step_s_own_record_gives_the_replay_s_sensitivities_without_stepping_again(moving):
    model, state = moving
    result, sens = step_and_sensitivity(model, state, 8.5e3)
    replayed = StepSensitivity(model, state, result)  # steps the period again to find its stages
    np.testing.assert_array_equal(result.state.q, model.step(state, 8.5e3).state.q)
    dx, dv = _direction(model, 6), _direction(model, 7)
    for a, b in zip(sens.jvp(0.3, dx, dv), replayed.jvp(0.3, dx, dv)):
        np.testing.assert_array_equal(a, b)
    gx = np.random.default_rng(8).standard_normal(state.x.shape)
    for a, b in zip(sens.vjp(gx=gx), replayed.vjp(gx=gx)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(SensitivityError, match="holds no substep"):
        StepSensitivity(model, state, result, record=[])


def test_the_tangent_s_change_point_by_point_is_the_difference_of_whole_tangents(moving):
    model, state = moving
    q = model._coordinates(state)[0]
    rng = np.random.default_rng(9)
    a, b, eps = 1e-4 * rng.standard_normal(model.modes), rng.standard_normal(model.modes), 1e-3
    whole = (model._internal(q + eps * a)[1] @ b - model._internal(q - eps * a)[1] @ b) / (2 * eps)
    by_points = tangent_change(model.law, q, a, b, eps, model.G, model._GT, model.w, model.mu, model.lam)
    np.testing.assert_allclose(by_points, whole, rtol=0, atol=1e-10 * np.abs(whole).max())
