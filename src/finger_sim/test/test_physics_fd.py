"""Every force/tangent pair of the simulator against central finite differences."""
import numpy as np
import pytest

from finger_sim import FingerModel
from finger_sim.config import linear_finger
from finger_sim.pressure import cavity_area
from finger_sim.materials import COROTATIONAL, NEO_HOOKEAN, energy_density, stress_and_tangent

LAWS = [COROTATIONAL, NEO_HOOKEAN]


def _random_F(rng, spread=0.3):
    F = np.eye(2).ravel() + spread * rng.standard_normal(4)
    if F[0] * F[3] - F[1] * F[2] <= 0.1:
        F[[0, 3]] += 1.0
    return F


@pytest.mark.parametrize("law", LAWS)
def test_stress_is_energy_gradient(law):
    rng = np.random.default_rng(law)
    mu, lam = 1.9e5, 1.7e6
    for _ in range(20):
        F = _random_F(rng)
        P, C = np.zeros(4), np.zeros((4, 4))
        stress_and_tangent(law, F, mu, lam, P, C)
        h = 1e-6
        fd = [(energy_density(law, F + h * e, mu, lam) - energy_density(law, F - h * e, mu, lam)) / (2 * h)
              for e in np.eye(4)]
        np.testing.assert_allclose(P, fd, rtol=1e-6, atol=1e-6 * np.abs(P).max())


@pytest.mark.parametrize("law", LAWS)
def test_material_tangent_is_stress_derivative(law):
    rng = np.random.default_rng(10 + law)
    mu, lam = 1.9e5, 1.7e6
    for _ in range(20):
        F = _random_F(rng)
        P, C = np.zeros(4), np.zeros((4, 4))
        stress_and_tangent(law, F, mu, lam, P, C)
        fd = np.zeros((4, 4))
        for j, e in enumerate(np.eye(4)):
            Pp, Pm = np.zeros(4), np.zeros(4)
            stress_and_tangent(law, F + 1e-6 * e, mu, lam, Pp, np.zeros((4, 4)))
            stress_and_tangent(law, F - 1e-6 * e, mu, lam, Pm, np.zeros((4, 4)))
            fd[:, j] = (Pp - Pm) / 2e-6
        np.testing.assert_allclose(C, fd, rtol=1e-5, atol=1e-6 * np.abs(C).max())
        np.testing.assert_allclose(C, C.T, atol=1e-9 * np.abs(C).max())


def test_neo_hookean_refuses_inverted_gradient():
    F = np.array([1.0, 0.0, 0.0, -0.5])
    assert energy_density(NEO_HOOKEAN, F, 1.0, 1.0) == np.inf
    assert stress_and_tangent(NEO_HOOKEAN, F, 1.0, 1.0, np.zeros(4), np.zeros((4, 4))) <= 0


def _full(model, data):
    A = model.pattern.matrix(data).toarray()
    return A + A.T - np.diag(np.diag(A))


def _plus_minus(x, free, dx):
    """x moved by +dx and by -dx on the free dofs: the two points of a central difference."""
    xp, xm = x.copy(), x.copy()
    xp.ravel()[free] += dx
    xm.ravel()[free] -= dx
    return xp, xm


def _perturbed(model, rng, scale=2e-4):
    return model.mesh.nodes + scale * rng.standard_normal(model.mesh.nodes.shape)


@pytest.mark.parametrize("law", ["corotational", "neo_hookean"])
def test_internal_force_and_tangent(law):
    model = FingerModel(linear_finger().replace(**{"mesh_nodes": 100, "material.law": law}))
    rng = np.random.default_rng(3)
    x = _perturbed(model, rng)
    free = model.pattern.dof_of_free
    g, data, _ = model.internal_force(x)
    K = _full(model, data)
    h = 1e-8
    for _ in range(3):
        d = rng.standard_normal(model.pattern.n_free)
        xp, xm = _plus_minus(x, free, h * d)
        # the force is the gradient of the energy
        fd_energy = (model.strain_energy(xp) - model.strain_energy(xm)) / (2 * h)
        assert fd_energy == pytest.approx(g.ravel()[free] @ d, rel=1e-5)
        # the tangent is the derivative of the force
        fd_force = (model.internal_force(xp, False)[0] - model.internal_force(xm, False)[0]).ravel()[free] / (2 * h)
        np.testing.assert_allclose(K @ d, fd_force, rtol=0, atol=1e-5 * np.abs(fd_force).max())


def test_pressure_load_and_its_stiffness(coarse_model):
    model = coarse_model
    rng = np.random.default_rng(4)
    x = _perturbed(model, rng)
    p = 2e4
    depth = model.config.geometry.depth

    def work(y):  # of the pressure: p * depth * enclosed area
        return p * depth * sum(cavity_area(y, loop) for loop in model.mesh.chambers)

    assert_pressure_derivatives(model, x, p, work, rng)


def assert_pressure_derivatives(model, x, p, work, rng):
    """The load is the gradient of the pressure's ``work``, its stiffness the load's derivative (3 directions)."""
    free = model.pattern.dof_of_free
    f = model.pressure_force(x, p).ravel()[free]
    data = np.zeros(model.pattern.nnz)
    model.add_pressure_stiffness(data, p)
    Kp = _full(model, data)
    h = 1e-8
    for _ in range(3):
        d = rng.standard_normal(model.pattern.n_free)
        xp, xm = _plus_minus(x, free, h * d)
        assert (work(xp) - work(xm)) / (2 * h) == pytest.approx(f @ d, rel=1e-6)
        fd = -(model.pressure_force(xp, p) - model.pressure_force(xm, p)).ravel()[free] / (2 * h)
        np.testing.assert_allclose(Kp @ d, fd, rtol=0, atol=1e-6 * np.abs(fd).max())


def test_pressure_force_is_edge_normal_load(coarse_model):
    """Independent form of the follower load: p * depth * |edge| * normal, half to each end node."""
    model = coarse_model
    x = _perturbed(model, np.random.default_rng(5))
    p, depth = 1.5e4, model.config.geometry.depth
    expected = np.zeros_like(x)
    for loop in model.mesh.chambers:
        for a, b in zip(loop, np.roll(loop, -1)):
            t = x[b] - x[a]
            normal_times_length = np.array([t[1], -t[0]])  # outward from the cavity for a CCW loop
            expected[a] += 0.5 * p * depth * normal_times_length
            expected[b] += 0.5 * p * depth * normal_times_length
    np.testing.assert_allclose(model.pressure_force(x, p), expected, rtol=0, atol=1e-12)
