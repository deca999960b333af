"""Step sensitivities (implicit function theorem) against finite differences of full Newton steps."""
import numpy as np
import pytest

from finger_sim import FingerModel, FingerSim
from finger_sim.config import linear_finger
from finger_sim.sensitivity import SensitivityError, StepSensitivity, tip_angle_gradient, tracking_cost_and_gradient

TIGHT = {"solver.newton_rtol": 1e-11, "solver.newton_atol": 1e-10, "solver.max_iterations": 60}


@pytest.fixture(scope="module", params=[(False, "euler"), (True, "euler"), (False, "sdirk2"), (True, "sdirk2")],
                ids=["free walls, euler", "walls in contact, euler", "free walls, sdirk2", "walls in contact, sdirk2"])
def moving(request):
    """A model and a state in motion (mid-ramp), with contact active in the second case."""
    touching, scheme = request.param
    cfg = linear_finger().replace(**{"mesh_nodes": 200, "contact.enabled": touching, "limits.p_max": 40e3,
                                    "solver.scheme": scheme}, **TIGHT)
    model = FingerModel(cfg)
    sim = FingerSim(model=model)
    for k in range(12):
        sim.step(30e3 * min(1.0, (k + 1) / 8))
    if touching:
        assert sim.observe().contact_force > 0
    return model, sim.state.copy()


def _next(model, state, p, dx=None, dv=None, eps=0.0):
    s = state.copy()
    if dx is not None:
        s.x = s.x + eps * dx
    if dv is not None:
        s.v = s.v + eps * dv
    r = model.step(s, p)
    return r.state.x, r.state.v


def test_forward_sensitivities_match_finite_differences_of_full_steps(moving):
    model, state = moving
    p = 31e3
    sens = StepSensitivity(model, state, model.step(state, p))
    rng = np.random.default_rng(0)
    free = model.pattern.dof_of_free
    dx = np.zeros_like(state.x)
    dx.ravel()[free] = rng.standard_normal(len(free)) * 1e-3
    dv = np.zeros_like(state.x)
    dv.ravel()[free] = rng.standard_normal(len(free)) * 1e-2
    # positions: random nodal perturbations distort the elements, so the difference needs a small step
    for d_command, ddx, ddv, eps in ((1.0, None, None, 10.0), (0.0, dx, None, 1e-5), (0.0, None, dv, 1e-4)):
        jx, jv = sens.jvp(d_command, ddx, ddv)
        if d_command:
            (xp, vp), (xm, vm) = _next(model, state, p + eps), _next(model, state, p - eps)
        else:
            (xp, vp), (xm, vm) = _next(model, state, p, ddx, ddv, eps), _next(model, state, p, ddx, ddv, -eps)
        fx, fv = (xp - xm) / (2 * eps), (vp - vm) / (2 * eps)
        np.testing.assert_allclose(jx, fx, rtol=0, atol=2e-5 * np.abs(fx).max())
        np.testing.assert_allclose(jv, fv, rtol=0, atol=2e-5 * np.abs(fv).max())


def test_adjoint_is_the_transpose_of_the_forward(moving):
    model, state = moving
    sens = StepSensitivity(model, state, model.step(state, 29e3))
    rng = np.random.default_rng(1)
    free = model.pattern.dof_of_free
    def rand():
        a = np.zeros_like(state.x)
        a.ravel()[free] = rng.standard_normal(len(free))
        return a
    dx, dv, gx, gv = rand(), rand(), rand(), rand()
    jx, jv = sens.jvp(0.7, dx, dv)
    gp, gx0, gv0 = sens.vjp(gx, gv)
    lhs = np.sum(gx * jx) + np.sum(gv * jv)
    rhs = 0.7 * gp + np.sum(gx0 * dx) + np.sum(gv0 * dv)
    assert lhs == pytest.approx(rhs, rel=5e-7)  # the damping term T is a central difference along each direction


def test_tip_angle_gradient_matches_finite_differences(moving):
    model, state = moving
    g = tip_angle_gradient(model, state.x)
    d = np.random.default_rng(2).standard_normal(state.x.shape) * 1e-4
    s_p, s_m = state.copy(), state.copy()
    s_p.x, s_m.x = state.x + 1e-3 * d, state.x - 1e-3 * d
    fd = (model.observe(s_p).tip_angle - model.observe(s_m).tip_angle) / 2e-3
    assert np.sum(g * d) == pytest.approx(fd, rel=1e-6)


@pytest.mark.parametrize("scheme", ["euler", "sdirk2"])
def test_trajectory_gradient_matches_finite_differences(scheme):
    cfg = linear_finger().replace(**{"mesh_nodes": 200, "solver.substeps": 2, "solver.scheme": scheme}, **TIGHT)
    model = FingerModel(cfg)
    commands = 8e3 + 4e3 * np.sin(np.arange(10) * 0.6)
    reference = np.radians(np.linspace(5.0, 25.0, 10))
    cost, grad = tracking_cost_and_gradient(model, model.initial_state(), commands, reference)
    for k in (0, 4, 9):
        e = np.zeros(10)
        e[k] = 5.0
        cp = tracking_cost_and_gradient(model, model.initial_state(), commands + e, reference)[0]
        cm = tracking_cost_and_gradient(model, model.initial_state(), commands - e, reference)[0]
        assert grad[k] == pytest.approx((cp - cm) / 10.0, rel=1e-5, abs=1e-6 * np.abs(grad).max())


def test_a_clamped_command_has_no_sensitivity():
    model = FingerModel(linear_finger().replace(mesh_nodes=200))
    s = model.initial_state()
    r = model.step(s, 2 * model.config.limits.p_max)
    assert StepSensitivity(model, s, r).vjp(gx=np.ones_like(s.x))[0] == 0.0


@pytest.mark.parametrize("change, message", [({"solver.mode": "linearized"}, "solver.mode .newton")])
def test_unsupported_settings_are_one_line_errors(change, message):
    model = FingerModel(linear_finger().replace(mesh_nodes=200, **change))
    s = model.initial_state()
    with pytest.raises(SensitivityError, match=message):
        StepSensitivity(model, s, model.step(s, 1e4))


def test_a_result_of_another_state_is_refused():
    model = FingerModel(linear_finger().replace(mesh_nodes=200))
    s = model.initial_state()
    r = model.step(s, 1e4)
    with pytest.raises(SensitivityError, match="does not follow"):
        StepSensitivity(model, r.state, r)
