"""Quadratic triangles, self-contact and the second-order scheme, each against independent numbers."""
import math

import numpy as np
import pytest

from finger_sim import ConfigError, FingerModel, FingerSim
from finger_sim import model as model_module
from finger_sim.config import linear_finger
from finger_sim.errors import NewtonDivergenceError
from finger_sim.pressure import loop_area
from test_physics_fd import _full, _plus_minus, assert_pressure_derivatives


@pytest.fixture(scope="module")
def p2_model():
    return FingerModel(linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "contact.enabled": True}))


def test_quadratic_mesh_has_midside_nodes_on_the_geometry(p2_model):
    m = p2_model.mesh
    assert m.order == 2 and m.connectivity.shape[1] == 6
    X, c = m.nodes, m.connectivity
    for mid, (a, b) in ((3, (0, 1)), (4, (1, 2)), (5, (2, 0))):
        np.testing.assert_allclose(X[c[:, mid]], 0.5 * (X[c[:, a]] + X[c[:, b]]), atol=1e-15)
    g = p2_model.config.geometry
    for i, loop in enumerate(m.chambers):  # corner, mid-side, corner, ...: the cavity's rectangle
        x0, y0, x1, y1 = g.chamber_rect(i)
        assert loop_area(X, loop, 2) == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-12)
    assert p2_model.node_mass.sum() == pytest.approx(p2_model.elements.volume.sum() * p2_model.config.material.density)


def test_curved_wall_area_is_the_integral_along_the_quadratic_edges(p2_model):
    """The closed-form area against Gauss quadrature of (x dy - y dx)/2 on each curved edge."""
    x = p2_model.mesh.nodes + 3e-4 * np.random.default_rng(1).standard_normal(p2_model.mesh.nodes.shape)
    gp, gw = np.polynomial.legendre.leggauss(4)
    s = 0.5 * (gp + 1)
    N = np.stack([(1 - s) * (1 - 2 * s), 4 * s * (1 - s), s * (2 * s - 1)])
    dN = np.stack([4 * s - 3, 4 - 8 * s, 4 * s - 1])
    for loop in p2_model.mesh.chambers:
        total = 0.0
        for k in range(0, len(loop), 2):
            nodes = [loop[k], loop[k + 1], loop[(k + 2) % len(loop)]]
            pts, tan = N.T @ x[nodes], dN.T @ x[nodes]
            total += 0.5 * np.sum(0.5 * gw * (pts[:, 0] * tan[:, 1] - pts[:, 1] * tan[:, 0]))
        assert loop_area(x, loop, 2) == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("law", ["corotational", "neo_hookean"])
def test_quadratic_internal_force_and_tangent(law):
    model = FingerModel(linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100, "material.law": law}))
    rng = np.random.default_rng(3)
    x = model.mesh.nodes + 2e-5 * rng.standard_normal(model.mesh.nodes.shape)
    free = model.pattern.dof_of_free
    g, data, _ = model.internal_force(x)
    K = _full(model, data)
    h = 1e-8
    for _ in range(3):
        d = rng.standard_normal(model.pattern.n_free)
        xp, xm = _plus_minus(x, free, h * d)
        assert (model.strain_energy(xp) - model.strain_energy(xm)) / (2 * h) == pytest.approx(g.ravel()[free] @ d, rel=1e-5)
        fd = (model.internal_force(xp, False)[0] - model.internal_force(xm, False)[0]).ravel()[free] / (2 * h)
        np.testing.assert_allclose(K @ d, fd, rtol=0, atol=1e-5 * np.abs(fd).max())


def test_quadratic_pressure_load_and_its_stiffness(p2_model):
    model = p2_model
    rng = np.random.default_rng(4)
    x = model.mesh.nodes + 2e-5 * rng.standard_normal(model.mesh.nodes.shape)
    p, depth = 2e4, model.config.geometry.depth
    assert_pressure_derivatives(model, x, p, lambda y: p * depth * model.chamber_area(y), rng)


def _closed_slits(model, p=8e3):
    """A state whose slit walls sit inside the barrier's range: the equilibrium at p."""
    return model.equilibrium(model.initial_state(), p)


@pytest.mark.slow
def test_contact_force_and_hessian_in_the_model_are_exact(p2_model):
    """The assembled barrier gradient and Hessian (in the system's pattern) against finite differences."""
    model = p2_model
    s = _closed_slits(model)
    assert model.observe(s).contact_force > 0
    x = s.x
    free = model.pattern.dof_of_free
    g = np.zeros_like(x)
    data = np.zeros(model.pattern.nnz)
    model.add_contact(x, g, data)
    K = _full(model, data)
    rng = np.random.default_rng(7)
    h = 1e-10
    for _ in range(3):
        d = rng.standard_normal(model.pattern.n_free)
        xp, xm = _plus_minus(x, free, h * d)
        assert (model.contact_energy(xp) - model.contact_energy(xm)) / (2 * h) == pytest.approx(g.ravel()[free] @ d, rel=1e-5)
        gp, gm = np.zeros_like(x), np.zeros_like(x)
        model.add_contact(xp, gp, None)
        model.add_contact(xm, gm, None)
        fd = (gp - gm).ravel()[free] / (2 * h)
        np.testing.assert_allclose(K @ d, fd, rtol=0, atol=1e-5 * np.abs(fd).max())


@pytest.mark.slow
def test_walls_do_not_interpenetrate_up_to_p_max_and_contact_is_reported(p2_model):
    """Statically and dynamically to p_max (25 kPa, where the finger curls past 180 deg) the facing
    walls never cross and never come closer than the barrier lets them: the smallest gap is positive;
    the contact force and pressure are reported."""
    model = p2_model
    s = model.initial_state()
    gaps, forces = [], []
    for p in np.linspace(2.5e3, model.config.limits.p_max, 10):
        s = model.equilibrium(s, p)
        o = model.observe(s)
        gaps.append(o.min_gap)
        forces.append(o.contact_force)
        assert o.min_gap > 0 and model.contact_energy(s.x) < np.inf
    # the barrier keeps about a third of its range open (0.007 mm of 0.02 at 25 kPa on this mesh)
    assert min(gaps) > 0.25 * model.config.contact.activation_distance
    assert forces[0] == 0.0 and forces[-1] > 1.0 and np.all(np.diff(forces) >= -1e-9)
    sim = FingerSim(model=model)
    for _ in range(30):
        r = sim.step(model.config.limits.p_max)
        assert r.observation.min_gap > 0
    assert r.observation.contact_pressure > 0


@pytest.mark.slow
def test_contact_bends_the_finger_more_than_overlapping_walls():
    """The walls pushing on each other add to the bending moment (how a PneuNet bends)."""
    base = linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 1100})
    free = FingerModel(base)
    touching = FingerModel(base.replace(**{"contact.enabled": True}), mesh=free.mesh)
    a = free.observe(free.equilibrium(free.initial_state(), 10e3)).tip_angle
    b = touching.observe(touching.equilibrium(touching.initial_state(), 10e3)).tip_angle
    assert b > a * 1.2


def _theta_at(cfg, n_steps, p=12.5e3):
    sim = FingerSim(cfg)
    for _ in range(n_steps):
        r = sim.step(p)
    return r.observation.tip_angle


def test_sdirk2_is_second_order_and_euler_first():
    """In the small-strain range, halving the substep divides the error by 4 (SDIRK2) or 2 (Euler)."""
    base = linear_finger().replace(mesh_nodes=200)
    for scheme, expected in (("sdirk2", 4.0), ("euler", 2.0)):
        theta = {n: _theta_at(base.replace(**{"solver.scheme": scheme, "solver.substeps": n}), 5, p=100.0)
                 for n in (2, 4, 8, 64)}
        e = [theta[n] - theta[64] for n in (2, 4, 8)]
        ratios = [a / b for a, b in zip(e, e[1:])]
        assert all(0.7 * expected < q < 1.3 * expected for q in ratios), (scheme, ratios)


def test_sdirk2_restore_is_bit_exact(tmp_path):
    cfg = linear_finger().replace(**{"mesh_nodes": 200, "solver.scheme": "sdirk2", "contact.enabled": True})
    sim = FingerSim(cfg)
    commands = 2.5e4 * np.abs(np.sin(np.arange(40) * 0.1))
    for p in commands[:15]:
        sim.step(p)
    sim.save(tmp_path / "s.npz")
    first = [sim.step(p).state.x.copy() for p in commands[15:]]
    sim.restore(tmp_path / "s.npz")
    second = [sim.step(p).state.x.copy() for p in commands[15:]]
    assert all(np.array_equal(a, b) for a, b in zip(first, second))


@pytest.mark.parametrize("change, message", [
    ({"mesh_order": 3}, "mesh_order"),
    ({"solver.scheme": "rk4"}, "solver.scheme"),
    ({"contact.activation_distance": 1e-3}, "contact.activation_distance"),
    ({"contact.stiffness": -1.0}, "contact.stiffness"),
])
def test_bad_new_settings_name_the_setting_and_the_limit(change, message):
    with pytest.raises(ConfigError, match=message):
        linear_finger().replace(**change)


def test_a_mesh_the_mesher_cannot_build_is_refused_in_one_line():
    with pytest.raises(ConfigError, match="mesh_nodes"):
        FingerModel(linear_finger().replace(**{"mesh_order": 2, "mesh_nodes": 50}))


@pytest.mark.slow
def test_physical_model_reaches_60_degree_chord_without_inversion(p2_model):
    """Quadratic triangles with contact, statically and through SDIRK2 steps, to a 60 deg chord."""
    m = p2_model
    s, p = m.initial_state(), 0.0
    while m.observe(s).chord_angle < math.radians(60):
        p += 1.25e3
        assert p <= m.config.limits.p_max, "chord angle 60 deg not reached"
        s = m.equilibrium(s, p)
        assert m.min_J(s) > 0.5 and m.observe(s).min_gap > 0
    sim = FingerSim(m.config.replace(**{"solver.scheme": "sdirk2"}))
    for _ in range(40):
        r = sim.step(p)
    assert math.degrees(r.observation.chord_angle) > 59.5 and r.min_J > 0.5 and r.observation.min_gap > 0


def test_physical_static_curve_is_monotone_and_a_step_settles_on_it(p2_model):
    """The curve to the contact p_max (10 kPa) rises smoothly, and an SDIRK2 step response from rest
    settles on its static angle without overshoot (the walls in contact)."""
    m = FingerModel(p2_model.config.replace(**{"limits.p_max": 10e3, "solver.scheme": "sdirk2"}), mesh=p2_model.mesh)
    s, angles = m.initial_state(), [0.0]
    for p in np.linspace(1e3, 10e3, 10):
        s = m.equilibrium(s, p)
        angles.append(m.observe(s).tip_angle)
    d = np.diff(angles)
    assert np.all(d > 0) and np.all(np.abs(np.diff(d)) < 0.6 * d[1:]), np.degrees(angles)
    assert 80 < math.degrees(angles[-1]) < 120
    sim = FingerSim(model=m)
    theta = np.array([sim.step(10e3).observation.tip_angle for _ in range(60)])
    # a step's Newton tolerance (1e-6 of the load) leaves about 0.02 deg in the soft bending mode
    assert theta[-1] == pytest.approx(angles[-1], abs=1e-3)
    assert theta.max() <= angles[-1] * 1.01


def test_newton_ends_once_its_step_resolves_x_below_a_residual_tolerance_round_off_cannot_meet(p2_model, monkeypatch):
    """A residual tolerance below the stage's round-off (the stage matrix times a few ulps of x) is
    met by the step instead: a release to 0 Pa converges; without that rule it stalls at 3e-10 N."""
    tight = p2_model.config.replace(**{"solver.newton_atol": 1e-15, "solver.newton_rtol": 1e-14})
    model = FingerModel(tight, mesh=p2_model.mesh)
    s = model.initial_state()
    for p in (3e3, 6e3):
        s = model.equilibrium(s, p)
    r = model.step(s, 0.0)
    assert model.observe(r.state).tip_angle < model.observe(s).tip_angle
    monkeypatch.setattr(model_module, "RESOLVED_STEP", 0.0)
    with pytest.raises(NewtonDivergenceError, match="did not converge"):
        model.step(s, 0.0)
