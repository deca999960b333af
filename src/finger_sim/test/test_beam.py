"""A clamped plane-strain cantilever against Timoshenko beam theory, converging with refinement."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from finger_sim import FingerModel
from finger_sim.config import linear_finger
from finger_sim.geometry import build_rectangle_mesh

L, H = 0.1, 0.01


def tip_deflection_error(n_nodes, poisson, load=1e-3, order=1):
    """Relative error of the linear tip deflection under a parabolic end shear of `load` newtons."""
    cfg = linear_finger().replace(**{"material.poisson": poisson, "mesh_order": order})
    mesh = build_rectangle_mesh(L, H, n_nodes, order=order)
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
    s = 0.5 * (gp + 1)
    # edges of the tip face with the shape functions of their nodes along it
    if order == 1:
        edges, shapes = zip(tip[:-1], tip[1:]), (1 - s, s)
    else:  # corner, mid-side, corner
        edges, shapes = zip(tip[0:-1:2], tip[1::2], tip[2::2]), ((1 - s) * (1 - 2 * s), 4 * s * (1 - s), s * (2 * s - 1))
    for edge in edges:
        ya, yb = mesh.nodes[edge[0], 1], mesh.nodes[edge[-1], 1]
        w = 0.5 * gw * (yb - ya) * depth * tau(ya + s * (yb - ya))
        for node, shape in zip(edge, shapes):
            f[node, 1] -= np.sum(w * shape)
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


def test_quadratic_triangles_meet_beam_theory_at_under_1000_nodes():
    """6-node triangles do not lock: within 1 % of Timoshenko below 1 000 nodes at nu = 0.3 (-0.40 %).

    At nu = 0.45 they converge to -1.33 % (-1.35 % at 936 nodes, -1.33 % at 1 716): the clamped
    face, which holds its Poisson contraction, stiffens the short end of a nearly incompressible
    beam beyond what beam theory knows, so that much of the difference is the elasticity
    solution's, not the mesh's (linear triangles are -8.4 % at 517 nodes).
    """
    err, nodes = tip_deflection_error(900, 0.3, order=2)
    assert nodes <= 1000 and abs(err) < 0.01, f"{err:.2%} at {nodes} nodes"
    err_45, _ = tip_deflection_error(900, 0.45, order=2)
    fine_45, _ = tip_deflection_error(1700, 0.45, order=2)
    assert abs(err_45) < 0.015 and abs(err_45 - fine_45) < 0.003, (err_45, fine_45)
