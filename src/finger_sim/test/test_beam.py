"""A clamped plane-strain cantilever against Timoshenko beam theory, converging with refinement."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from finger_sim import FingerConfig, FingerModel
from finger_sim.geometry import build_rectangle_mesh

L, H = 0.1, 0.01


def tip_deflection_error(n_nodes, poisson, load=1e-3):
    """Relative error of the linear tip deflection under a parabolic end shear of `load` newtons."""
    cfg = FingerConfig().replace(**{"material.poisson": poisson})
    mesh = build_rectangle_mesh(L, H, n_nodes)
    model = FingerModel(cfg, mesh=mesh)
    depth, E = cfg.geometry.depth, cfg.material.young
    _, data, _ = model.internal_force(mesh.nodes)
    A = model.pattern.matrix(data)
    A = (A + A.T - sp.diags(A.diagonal())).tocsc()
    # consistent nodal forces of the parabolic shear traction, 3-point Gauss per tip-face edge
    tau = lambda y: 6 * load / (depth * H ** 3) * y * (H - y)
    f = np.zeros_like(mesh.nodes)
    gp, gw = np.polynomial.legendre.leggauss(3)
    tip = mesh.tip_face
    for a, b in zip(tip[:-1], tip[1:]):
        ya, yb = mesh.nodes[a, 1], mesh.nodes[b, 1]
        s = 0.5 * (gp + 1)
        y = ya + s * (yb - ya)
        w = 0.5 * gw * (yb - ya) * depth * tau(y)
        f[a, 1] -= np.sum(w * (1 - s))
        f[b, 1] -= np.sum(w * s)
    assert -f[:, 1].sum() == pytest.approx(load, rel=1e-12)
    u = np.zeros(mesh.nodes.size)
    u[model.pattern.dof_of_free] = sla.spsolve(A, f.ravel()[model.pattern.dof_of_free])
    delta = -u.reshape(-1, 2)[tip, 1].mean()
    E_ps = E / (1 - poisson ** 2)  # plane-strain modulus
    G = E / (2 * (1 + poisson))
    I = depth * H ** 3 / 12
    beam = load * L ** 3 / (3 * E_ps * I) + load * L / (5 / 6 * G * depth * H)
    return delta / beam - 1.0, mesh.n_nodes


def test_cantilever_converges_to_beam_theory():
    errors = [tip_deflection_error(n, 0.3) for n in (200, 500, 1700, 5000)]
    e = [abs(err) for err, _ in errors]
    assert all(a > b for a, b in zip(e, e[1:])), errors  # monotone convergence
    err_1700, nodes_1700 = errors[2]
    assert 1600 <= nodes_1700 <= 1800
    assert e[2] < 0.025, f"{err_1700:.2%} at {nodes_1700} nodes"
    assert e[3] < 0.015


def test_nearly_incompressible_cantilever_still_converges():
    """nu = 0.45 (the finger's silicone): linear triangles lock, stiffer but still converging."""
    errors = [abs(tip_deflection_error(n, 0.45)[0]) for n in (200, 1700, 5000)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.04
