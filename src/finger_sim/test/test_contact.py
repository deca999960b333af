"""Self-contact barrier: distance derivatives, barrier energy, CCD, candidate search, a solved contact.

Everything here is independent of the finger model: the meshes are built with ``triangle``
and the elasticity used by the solved case is a small P1 assembly written below.
"""
import numpy as np
import pytest
import scipy.linalg as sla
import triangle

from finger_sim.contact import (BARRIER_CURVATURE_AT_HALF, ContactPairs, add_gradient_and_hessian, barrier,
                                barrier_derivatives, boundary_arc_lengths, energy, find_candidates, max_step,
                                min_distance, node_stiffness, pair_distances, pair_forces,
                                per_length_stiffness, point_segment_distance, point_segment_distance_derivatives)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def _place(rng, region, dist):
    """A random segment a-b and a point p at distance `dist` whose closest point is a, b or interior."""
    a = rng.uniform(-1, 1, 2)
    ang = rng.uniform(0, 2 * np.pi)
    L = rng.uniform(0.5, 2.0)
    e = L * np.array([np.cos(ang), np.sin(ang)])
    b = a + e
    u = e / L
    n = np.array([-u[1], u[0]]) * rng.choice([-1.0, 1.0])
    if region == "interior":
        p = a + rng.uniform(0.1, 0.9) * e + dist * n
    else:
        # a direction pointing away from the segment by at least ~17 degrees off the normal
        phi = rng.uniform(0.3, np.pi / 2 - 0.1)
        away = -u if region == "a" else u
        p = (a if region == "a" else b) + dist * (np.cos(phi) * away + np.sin(phi) * n)
    return p, a, b


def _region(p, a, b):
    e = b - a
    t = np.dot(p - a, e) / np.dot(e, e)
    return "a" if t <= 0 else ("b" if t >= 1 else "interior")


def _fd_grad(f, z, h):
    g = np.zeros_like(z)
    for i in range(len(z)):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        g[i] = (f(zp) - f(zm)) / (2 * h)
    return g


def _fd_jac(f, z, h):
    cols = []
    for i in range(len(z)):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        cols.append((f(zp) - f(zm)) / (2 * h))
    return np.array(cols).T


def _dist6(z):
    return point_segment_distance(z[0:2], z[2:4], z[4:6])


def _grad6(z):
    return point_segment_distance_derivatives(z[0:2], z[2:4], z[4:6])[1]


def _assemble(pairs, hess, n):
    H = np.zeros((2 * n, 2 * n))
    for dof, h in zip(pairs.dofs(), hess):
        H[np.ix_(dof, dof)] += h
    return H


def _energy_grad(x, pairs, dhat, kappa):
    g = np.zeros_like(x)
    hess = np.zeros((len(pairs), 6, 6))
    add_gradient_and_hessian(x, pairs.node, pairs.seg, dhat, kappa, g, hess)
    return g, hess


def _boundary_segments(tris):
    """Edges used by exactly one triangle, oriented as in their counter-clockwise triangle (solid on the left)."""
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return directed[cnt[inv.ravel()] == 1]


def _ccw(nodes, tris):
    X = nodes[tris]
    det = ((X[:, 1, 0] - X[:, 0, 0]) * (X[:, 2, 1] - X[:, 0, 1])
           - (X[:, 1, 1] - X[:, 0, 1]) * (X[:, 2, 0] - X[:, 0, 0]))
    tris = tris.copy()
    tris[det < 0] = tris[det < 0][:, [0, 2, 1]]
    return tris


# ---------------------------------------------------------------------------------------------
# distance
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("region", ["interior", "a", "b"])
def test_distance_derivatives_match_finite_differences(region):
    rng = np.random.default_rng({"interior": 1, "a": 2, "b": 3}[region])
    for _ in range(25):
        dist = rng.uniform(0.05, 1.0)
        p, a, b = _place(rng, region, dist)
        assert _region(p, a, b) == region
        z = np.concatenate([p, a, b])
        d, g, H = point_segment_distance_derivatives(p, a, b)
        assert d == pytest.approx(dist, rel=1e-12)
        assert _dist6(z) == pytest.approx(d, rel=1e-14)
        np.testing.assert_allclose(g, _fd_grad(_dist6, z, 1e-7), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(H, H.T, atol=1e-12 * np.abs(H).max())
        scale = np.abs(H).max()
        np.testing.assert_allclose(H, _fd_jac(_grad6, z, 1e-6), rtol=1e-5, atol=1e-6 * scale)
        # second differences of d itself, along random directions
        for _ in range(3):
            v = rng.normal(size=6)
            h = 1e-4
            d2 = (_dist6(z + h * v) - 2 * d + _dist6(z - h * v)) / h ** 2
            assert d2 == pytest.approx(v @ H @ v, rel=1e-5, abs=1e-6 * scale * (v @ v))
        # translation invariance: gradient sums to zero, rows of H too
        np.testing.assert_allclose(g[0::2].sum(), 0, atol=1e-12)
        np.testing.assert_allclose(H[:, 0::2].sum(axis=1), 0, atol=1e-9 * scale)


def test_distance_is_continuous_across_region_boundaries():
    rng = np.random.default_rng(4)
    for _ in range(20):
        p, a, b = _place(rng, "interior", rng.uniform(0.1, 1))
        e = b - a
        n = p - (a + np.dot(p - a, e) / np.dot(e, e) * e)
        for end, sign in ((a, -1.0), (b, 1.0)):
            q0 = end + n  # projects exactly onto the end
            for eps in (1e-6, 1e-9):
                q_in = q0 - sign * eps * e
                q_out = q0 + sign * eps * e
                assert _region(q_in, a, b) == "interior"
                assert _region(q_out, a, b) != "interior"
                d_in, g_in, _ = point_segment_distance_derivatives(q_in, a, b)
                d_out, g_out, _ = point_segment_distance_derivatives(q_out, a, b)
                assert abs(d_in - d_out) <= 3 * eps * np.linalg.norm(e) ** 2 + 1e-15
                tol = 20 * eps * np.linalg.norm(e) ** 2 / np.linalg.norm(n) + 1e-12
                np.testing.assert_allclose(g_in, g_out, atol=tol)


# ---------------------------------------------------------------------------------------------
# barrier energy
# ---------------------------------------------------------------------------------------------

def test_barrier_scalar_function():
    dhat = 0.3
    for d in np.linspace(0.01, 0.29, 15):
        b, b1, b2 = barrier_derivatives(d, dhat)
        assert b == pytest.approx(-(d - dhat) ** 2 * np.log(d / dhat), rel=1e-13)
        assert barrier(d, dhat) == b
        h = 1e-7
        assert b1 == pytest.approx((barrier(d + h, dhat) - barrier(d - h, dhat)) / (2 * h), rel=1e-6)
        b1p, b1m = barrier_derivatives(d + h, dhat)[1], barrier_derivatives(d - h, dhat)[1]
        assert b2 == pytest.approx((b1p - b1m) / (2 * h), rel=1e-6)
        assert b > 0 and b1 < 0 and b2 > 0
    assert barrier_derivatives(dhat, dhat) == (0.0, 0.0, 0.0)
    assert barrier_derivatives(2 * dhat, dhat) == (0.0, 0.0, 0.0)
    # C2 at dhat: all three vanish from below
    assert np.allclose(barrier_derivatives(dhat * (1 - 1e-8), dhat), 0.0, atol=1e-7)
    assert barrier(0.0, dhat) == np.inf and barrier(-1e-3, dhat) == np.inf
    assert barrier_derivatives(dhat / 2, dhat)[2] == pytest.approx(BARRIER_CURVATURE_AT_HALF, rel=1e-14)


def _random_active_config(rng, dhat):
    """Six nodes in the unit square, eleven pairs sharing nodes, all active and away from region edges."""
    node = np.array([2, 3, 4, 5, 0, 5, 3, 0, 1, 5, 2])
    seg = np.array([[0, 1]] * 4 + [[1, 2]] * 3 + [[3, 4]] * 4)
    pairs = ContactPairs(node, seg)
    while True:
        x = rng.uniform(0, 1, (6, 2))
        ok = True
        for i, (a, b) in zip(node, seg):
            e = x[b] - x[a]
            t = np.dot(x[i] - x[a], e) / np.dot(e, e)
            d = point_segment_distance(x[i], x[a], x[b])
            if not (0.1 < d < 0.95 * dhat) or min(abs(t), abs(t - 1)) < 0.03 or np.dot(e, e) < 0.05:
                ok = False
        if ok:
            return x, pairs


def test_energy_gradient_and_hessian_match_finite_differences_of_energy():
    rng = np.random.default_rng(5)
    dhat = 1.5
    kappa = 2.0 * (1.0 + np.arange(6) / 6)  # per node, unequal: each node's own weight is used
    regions_seen = set()
    for _ in range(6):
        x, pairs = _random_active_config(rng, dhat)
        for i, (a, b) in zip(pairs.node, pairs.seg):
            regions_seen.add(_region(x[i], x[a], x[b]))
        n = len(x)
        f = lambda z: energy(z.reshape(n, 2), pairs.node, pairs.seg, dhat, kappa)
        gfun = lambda z: _energy_grad(z.reshape(n, 2), pairs, dhat, kappa)[0].ravel()
        z = x.ravel()
        g, hess = _energy_grad(x, pairs, dhat, kappa)
        g = g.ravel()
        np.testing.assert_allclose(g, _fd_grad(f, z, 1e-6), rtol=1e-6, atol=1e-8 * np.abs(g).max())
        H = _assemble(pairs, hess, n)
        scale = np.abs(H).max()
        np.testing.assert_allclose(H, H.T, atol=1e-12 * scale)
        np.testing.assert_allclose(H, _fd_jac(gfun, z, 1e-6), rtol=1e-5, atol=1e-6 * scale)
        E0 = f(z)
        for _ in range(4):
            v = rng.normal(size=2 * n)
            h = 2e-5
            d2 = (f(z + h * v) - 2 * E0 + f(z - h * v)) / h ** 2
            assert d2 == pytest.approx(v @ H @ v, rel=1e-5, abs=1e-6 * scale * (v @ v))
    assert regions_seen == {"a", "b", "interior"}


def test_exact_hessian_is_indefinite_and_projection_is_psd():
    rng = np.random.default_rng(6)
    dhat, kappa = 1.5, np.ones(6)
    saw_negative = False
    for _ in range(5):
        x, pairs = _random_active_config(rng, dhat)
        _, exact = _energy_grad(x, pairs, dhat, kappa)
        proj = np.zeros_like(exact)
        g2 = np.zeros_like(x)
        add_gradient_and_hessian(x, pairs.node, pairs.seg, dhat, kappa, g2, proj, True)
        for he, hp in zip(exact, proj):
            we = np.linalg.eigvalsh(he)
            wp = np.linalg.eigvalsh(hp)
            tol = 1e-10 * np.abs(we).max()
            saw_negative |= we[0] < -tol
            assert wp[0] >= -tol
            np.testing.assert_allclose(hp, hp.T, atol=tol)
            if we[0] >= 0:
                np.testing.assert_allclose(hp, he, atol=tol)
            else:  # same positive part
                np.testing.assert_allclose(wp[we > tol], we[we > tol], rtol=1e-8, atol=tol)
    assert saw_negative


def test_inactive_pairs_forces_and_touching():
    dhat, kappa = 0.1, np.array([1.0, 1.0, 3.0, 3.0, 2.0, 1.0])
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.4, 0.05], [0.5, 0.2], [1.03, 0.04], [0.7, 0.0]])
    pairs = ContactPairs(np.array([2, 3, 4]), np.array([[0, 1], [0, 1], [0, 1]]))
    d = pair_distances(x, pairs.node, pairs.seg)
    np.testing.assert_allclose(d, [0.05, 0.2, 0.05], rtol=1e-12)
    assert min_distance(x, pairs.node, pairs.seg) == pytest.approx(0.05)
    f = pair_forces(x, pairs.node, pairs.seg, dhat, kappa)
    expect = [-kappa[i] * barrier_derivatives(di, dhat)[1] for i, di in zip(pairs.node, d)]
    np.testing.assert_allclose(f, expect, rtol=1e-14)
    assert f[1] == 0.0 and f[0] > 0 and f[2] > 0
    g, hess = _energy_grad(x, pairs, dhat, kappa)
    assert np.all(hess[1] == 0.0)
    # the force on the node is the pair force along the normal (|grad_p d| = 1)
    np.testing.assert_allclose(np.linalg.norm(g[2]), f[0], rtol=1e-12)
    np.testing.assert_allclose(g[2], [0.0, -f[0]], atol=1e-12)
    np.testing.assert_allclose(g[4], -f[2] * np.array([0.6, 0.8]), rtol=1e-12)
    # the inactive pair contributes nothing at all
    only = ContactPairs(pairs.node[[1]], pairs.seg[[1]])
    assert energy(x, only.node, only.seg, dhat, kappa) == 0.0
    g1, _ = _energy_grad(x, only, dhat, kappa)
    assert np.all(g1 == 0.0)
    # equal and opposite: the total force vanishes
    np.testing.assert_allclose(g.sum(axis=0), 0.0, atol=1e-12)
    # touching
    x[2] = [0.4, 0.0]
    assert energy(x, pairs.node, pairs.seg, dhat, kappa) == np.inf
    with pytest.raises(ValueError):
        _energy_grad(x, pairs, dhat, kappa)
    assert min_distance(x, pairs.node, pairs.seg) == 0.0
    assert min_distance(x, np.zeros(0, np.int64), np.zeros((0, 2), np.int64)) == np.inf


def test_a_node_over_a_vertex_of_the_other_wall_counts_both_segments():
    """The sum over pairs (contact.py's docstring says why not the nearest only): over a vertex both
    pairs act, a d-hat beyond it one."""
    dhat, kappa = 0.1, np.full(4, 2.0)
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.05]])  # node 3 above the shared vertex 1
    pairs = ContactPairs(np.array([3, 3]), np.array([[0, 1], [1, 2]]))
    assert energy(x, pairs.node, pairs.seg, dhat, kappa) == pytest.approx(2 * 2.0 * barrier(0.05, dhat), rel=1e-14)
    x[3] = [1.0 + dhat, 0.05]
    assert energy(x, pairs.node, pairs.seg, dhat, kappa) == pytest.approx(2.0 * barrier(0.05, dhat), rel=1e-14)


@pytest.mark.parametrize("nodes_on_wall", [5, 17, 64])
def test_the_barrier_is_an_integral_along_the_wall_whatever_the_mesh(nodes_on_wall):
    """Two flat walls of length L a gap g < dhat apart: the energy is kappa_L L b(g) and the force
    kappa_L L |b'(g)| for any node spacing (the per-pair barrier grew with the node count)."""
    L, gap, dhat = 4e-3, 1.2e-5, 2e-5
    kL = per_length_stiffness(0.55e6, 0.02, dhat, 0.1)
    top = np.column_stack([np.linspace(0.0, L, nodes_on_wall), np.full(nodes_on_wall, gap)])
    floor = np.array([[-1e-3, 0.0], [L + 1e-3, 0.0]])  # one segment: no vertex to count twice
    x = np.concatenate([top, floor])
    n = len(top)
    wall = np.column_stack([np.arange(n - 1, 0, -1), np.arange(n - 2, -1, -1)])  # solid above: right to left
    segs = np.concatenate([wall, n + np.array([[0, 1]])])
    pairs = ContactPairs(np.arange(n), np.tile(n + np.array([[0, 1]]), (n, 1)))
    kappa = node_stiffness(x, segs, pairs.node, kL)
    assert kappa[:n].sum() == pytest.approx(kL * L, rel=1e-12) and np.all(kappa[n:] == 0.0)
    assert energy(x, pairs.node, pairs.seg, dhat, kappa) == pytest.approx(kL * L * barrier(gap, dhat), rel=1e-12)
    force = pair_forces(x, pairs.node, pairs.seg, dhat, kappa).sum()
    assert force == pytest.approx(-kL * L * barrier_derivatives(gap, dhat)[1], rel=1e-12)


def test_per_length_stiffness_is_a_layer_of_the_material_dhat_thick():
    E, depth, dhat = 0.55e6, 0.02, 2e-5
    kL = per_length_stiffness(E, depth, dhat)
    assert kL * barrier_derivatives(0.5 * dhat, dhat)[2] == pytest.approx(E * depth / dhat, rel=1e-13)
    assert per_length_stiffness(E, depth, dhat, scale=0.1) == pytest.approx(0.1 * kL)
    # the walls stop at the same fraction of dhat whatever dhat: the pressure at s dhat is scale E |b'(s)| / b''(1/2)
    for dh in (1e-4, 2e-5):
        k = per_length_stiffness(E, depth, dh, 0.1)
        s = 0.4
        assert -k * barrier_derivatives(s * dh, dh)[1] / depth == pytest.approx(
            0.1 * E * -barrier_derivatives(s, 1.0)[1] / BARRIER_CURVATURE_AT_HALF, rel=1e-12)
    for bad in ((-1.0, depth, dhat), (E, 0.0, dhat), (E, depth, 0.0)):
        with pytest.raises(ValueError):
            per_length_stiffness(*bad)


# ---------------------------------------------------------------------------------------------
# continuous collision detection
# ---------------------------------------------------------------------------------------------

def _step1(p, a, b, dp, da=(0, 0), db=(0, 0), fraction=0.8):
    x = np.array([p, a, b], dtype=float)
    dx = np.array([dp, da, db], dtype=float)
    return max_step(x, dx, np.array([0]), np.array([[1, 2]]), fraction)


def test_ccd_point_through_static_segment():
    t = _step1((0.3, 1.0), (0, 0), (1, 0), (0.1, -2.0))
    assert t == pytest.approx(0.8 * 0.5, rel=1e-12) and t < 0.5
    assert point_segment_distance(np.array([0.3 + 0.1 * t, 1 - 2 * t]), np.zeros(2), np.array([1.0, 0])) > 0
    assert _step1((0.3, 1.0), (0, 0), (1, 0), (0.1, -2.0), fraction=0.5) == pytest.approx(0.25)
    # parallel, away, stopping short, passing beside the end
    assert _step1((0.3, 1.0), (0, 0), (1, 0), (1.0, 0.0)) == 1.0
    assert _step1((0.3, 1.0), (0, 0), (1, 0), (0.0, 3.0)) == 1.0
    assert _step1((0.3, 1.0), (0, 0), (1, 0), (0.0, -0.999)) == 1.0
    assert _step1((1.01, 1.0), (0, 0), (1, 0), (0.0, -3.0)) == 1.0
    # just inside the end, and exactly through the end point
    assert _step1((0.999, 1.0), (0, 0), (1, 0), (0.0, -2.0)) == pytest.approx(0.4)
    assert _step1((1.0, 1.0), (0, 0), (1, 0), (0.0, -2.0)) == pytest.approx(0.4)
    assert _step1((0.0, 1.0), (0, 0), (1, 0), (0.0, -4.0)) == pytest.approx(0.2)


def test_ccd_moving_segments():
    # segment translating down onto a static point
    assert _step1((0.5, -1.0), (0, 0), (1, 0), (0, 0), (0, -4.0), (0, -4.0)) == pytest.approx(0.2)
    # rotating about a: b(t) = (1 - t, t) sweeps over (0.3, 0.3) at t = 0.5
    assert _step1((0.3, 0.3), (0, 0), (1, 0), (0, 0), (0, 0), (-1.0, 1.0)) == pytest.approx(0.4)
    # the same sweep misses a point beyond the segment's reach at that time
    assert _step1((0.6, 0.6), (0, 0), (1, 0), (0, 0), (0, 0), (-1.0, 1.0)) == 1.0
    # both moving: point and segment approach each other, meet at t = 0.25
    assert _step1((0.5, 1.0), (0, 0), (1, 0), (0, -2.0), (0, 2.0), (0, 2.0)) == pytest.approx(0.2)
    # segment rising and shrinking to a point that lands on the node at t = 1 (a double root)
    assert _step1((0.5, 0.7), (0, 0), (1, 0), (0, 0), (0.5, 0.7), (-0.5, 0.7)) == pytest.approx(0.8)
    # collinear throughout: sliding along the line into the end a at t = 0.5, or away
    assert _step1((-1.0, 0.0), (0, 0), (1, 0), (2.0, 0.0)) == pytest.approx(0.4)
    assert _step1((-1.0, 0.0), (0, 0), (1, 0), (-2.0, 0.0)) == 1.0
    assert _step1((3.0, 0.0), (0, 0), (1, 0), (-4.0, 0.0)) == pytest.approx(0.8 * 0.5)
    # no motion at all
    assert _step1((0.3, 0.3), (0, 0), (1, 0), (0, 0)) == 1.0


def _np_dist(p, a, b):
    """Vectorised point-segment distance, independent of the module (arrays (..., 2))."""
    e = b - a
    L2 = np.sum(e * e, axis=-1)
    t = np.clip(np.sum((p - a) * e, axis=-1) / np.where(L2 > 0, L2, 1), 0, 1)
    return np.linalg.norm(p - a - t[..., None] * e, axis=-1)


def test_ccd_random_fuzz_is_conservative_and_not_blind():
    rng = np.random.default_rng(7)
    N, S = 3000, 1001
    p0, a0, b0 = (rng.uniform(-1, 1, (N, 2)) for _ in range(3))
    dp = rng.uniform(-2, 2, (N, 2))
    da = rng.uniform(-0.7, 0.7, (N, 2))
    db = rng.uniform(-0.7, 0.7, (N, 2))
    static = rng.random(N) < 0.3
    da[static] = 0
    db[static] = 0
    t_ret = np.empty(N)
    for k in range(N):
        x = np.array([p0[k], a0[k], b0[k]])
        dx = np.array([dp[k], da[k], db[k]])
        t_ret[k] = max_step(x, dx, np.array([0]), np.array([[1, 2]]), 0.8)
    assert np.all((t_ret > 0) & (t_ret <= 1))

    # all pairs at once give the smallest bound
    X = np.concatenate([p0, a0, b0])
    DX = np.concatenate([dp, da, db])
    idx = np.arange(N)
    assert max_step(X, DX, idx, np.column_stack([N + idx, 2 * N + idx]), 0.8) == t_ret.min()

    def state(k, t):
        p = p0[k] + t[..., None] * dp[k]
        a = a0[k] + t[..., None] * da[k]
        b = b0[k] + t[..., None] * db[k]
        e, q = b - a, p - a
        return p, a, b, e[..., 0] * q[..., 1] - e[..., 1] * q[..., 0], np.sum(q * e, -1) / np.sum(e * e, -1)

    def line_crossings(t_end):
        """Every time in [0, t_end] where p crosses the segment's line (sign change on a fine grid,
        then bisection), with the contact parameter there: (pair, time, parameter); and the sampled distances."""
        s = np.linspace(0, 1, S)[None, :] * t_end[:, None]
        k = np.broadcast_to(np.arange(N)[:, None], s.shape)
        p, a, b, c, _ = state(k, s)
        kk, jj = np.nonzero(c[:, :-1] * c[:, 1:] <= 0)
        lo, hi = s[kk, jj], s[kk, jj + 1]
        c_lo = c[kk, jj]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            c_mid = state(kk, mid)[3]
            left = c_lo * c_mid <= 0
            hi = np.where(left, mid, hi)
            lo = np.where(left, lo, mid)
            c_lo = np.where(left, c_lo, c_mid)
        t = 0.5 * (lo + hi)
        return kk, t, state(kk, t)[4], _np_dist(p, a, b)

    # the truth on [0, 1]: first time the point crosses the line within the segment
    kk, t, proj, _ = line_crossings(np.ones(N))
    inside = (proj >= 0) & (proj <= 1)
    t_true = np.full(N, np.inf)
    np.minimum.at(t_true, kk[inside], t[inside])
    hits = np.isfinite(t_true)
    assert hits.mean() > 0.15  # the fuzz does exercise crossings
    # caught, at fraction of the first touch (up to the bisection's precision)
    np.testing.assert_allclose(t_ret[hits], 0.8 * t_true[hits], rtol=1e-9, atol=1e-12)
    # not over-cautious: every miss gets the full step (the near misses included)
    near = np.zeros(N, bool)
    near[kk[(proj > -1e-6) & (proj < 1 + 1e-6)]] = True
    assert np.all(t_ret[~near] == 1.0)
    # conservative: on [0, t] no line crossing falls within the segment, and the distance stays positive
    kk, t, proj, dist = line_crossings(t_ret)
    assert not np.any((proj >= -1e-9) & (proj <= 1 + 1e-9))
    assert np.all(dist > 0)


# ---------------------------------------------------------------------------------------------
# candidates on a comb
# ---------------------------------------------------------------------------------------------

MM = 1e-3


def _comb():
    """A strip with two boxes separated by a 2 mm slit open at the top, each box with a cavity."""
    outline = [(0, 0), (20, 0), (20, 8), (11, 8), (11, 2), (9, 2), (9, 8), (0, 8)]
    cav1 = [(1.5, 3), (7.5, 3), (7.5, 7), (1.5, 7)]
    cav2 = [(12.5, 3), (18.5, 3), (18.5, 7), (12.5, 7)]
    verts, segs = [], []
    for loop in (outline, cav1, cav2):
        base = len(verts)
        verts += loop
        segs += [(base + i, base + (i + 1) % len(loop)) for i in range(len(loop))]
    mesh = triangle.triangulate(dict(vertices=np.array(verts, float), segments=np.array(segs),
                                     holes=np.array([(4.5, 5.0), (15.5, 5.0)])), "pq30a0.3")
    nodes = mesh["vertices"] * MM
    tris = _ccw(nodes, mesh["triangles"].astype(np.int64))
    return nodes, tris, _boundary_segments(tris)


def test_boundary_loops_of_the_comb():
    nodes, tris, segs = _comb()
    s, loop, perim = boundary_arc_lengths(nodes, segs)
    assert len(perim) == 3
    np.testing.assert_allclose(sorted(perim), [20 * MM, 20 * MM, 68 * MM], rtol=1e-12)
    # orientation: solid on the left means the outer loop is counter-clockwise, holes clockwise
    for lid in range(3):
        m = loop[segs[:, 0]] == lid
        a, b = nodes[segs[m, 0]], nodes[segs[m, 1]]
        area = 0.5 * np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
        assert (area > 0) == np.isclose(perim[lid], 68 * MM)
    with pytest.raises(ValueError):
        boundary_arc_lengths(nodes, segs[1:])


def test_find_candidates_on_a_comb():
    nodes, tris, segs = _comb()
    dhat = 1e-4
    pairs = find_candidates(nodes, segs, radius=2.5 * MM)
    assert pairs.node.dtype == np.int64 and pairs.seg.shape == (len(pairs), 2)
    dofs = pairs.dofs()
    assert dofs.shape == (len(pairs), 6)
    np.testing.assert_array_equal(dofs[:, 0], 2 * pairs.node)
    np.testing.assert_array_equal(dofs[:, 5], 2 * pairs.seg[:, 1] + 1)

    x, y = nodes[:, 0] / MM, nodes[:, 1] / MM
    on_left = np.isclose(x, 9) & (y >= 2 - 1e-9)
    on_right = np.isclose(x, 11) & (y >= 2 - 1e-9)
    bottom = np.isclose(y, 2) & (x >= 9 - 1e-9) & (x <= 11 + 1e-9)
    seg_left = on_left[pairs.seg].all(axis=1)
    seg_right = on_right[pairs.seg].all(axis=1)

    # across the slit in both directions: every wall node 2 mm or more above the bottom sees the other wall
    for wall, other in ((on_left, seg_right), (on_right, seg_left)):
        for i in np.flatnonzero(wall & (y >= 4)):
            assert np.any((pairs.node == i) & other), f"node at y = {y[i]} mm has no pair across the slit"
    # nothing at the slit's bottom, which is joined to the walls through the solid
    assert not np.any(bottom[pairs.node])
    assert not np.any(bottom[pairs.seg].all(axis=1))
    # every pair faces across the slit (the cavity walls 1.5 mm from the slit are behind the solid)
    node_side = np.sign(x[pairs.node] - 10)
    seg_side = np.sign(x[pairs.seg].mean(axis=1) - 10)
    assert np.all(node_side * seg_side < 0)
    # none active at rest
    d = pair_distances(nodes, pairs.node, pairs.seg)
    assert d.min() >= 2 * MM - 1e-12 > 10 * dhat
    assert energy(nodes, pairs.node, pairs.seg, dhat, np.ones(len(nodes))) == 0.0
    # without the line-of-sight test the cavity corners pair with the slit bottom behind the wall
    blind = find_candidates(nodes, segs, radius=2.5 * MM, line_of_sight=False)
    assert len(blind) > len(pairs) and np.any(bottom[blind.seg].all(axis=1))
    kept = set(zip(pairs.node, map(tuple, pairs.seg)))
    assert kept <= set(zip(blind.node, map(tuple, blind.seg)))
    # the geodesic filter is what removes the corner pairs
    loose = find_candidates(nodes, segs, radius=2.5 * MM, geodesic_ratio=0.0)
    assert np.any(bottom[loose.node])
    assert pair_distances(nodes, loose.node, loose.seg).min() < 10 * dhat


# ---------------------------------------------------------------------------------------------
# a solved contact: an elastic block pressed onto a rigid floor by a known force
# ---------------------------------------------------------------------------------------------

def _p1_stiffness(nodes, tris, E, nu, depth):
    """Plane-strain linear elasticity, P1 triangles, dense."""
    D = E / ((1 + nu) * (1 - 2 * nu)) * np.array([[1 - nu, nu, 0], [nu, 1 - nu, 0], [0, 0, 0.5 - nu]])
    K = np.zeros((2 * len(nodes), 2 * len(nodes)))
    for t in tris:
        X = nodes[t]
        M = np.column_stack([np.ones(3), X])
        C = np.linalg.inv(M)  # rows 1, 2: gradients of the shape functions
        area = 0.5 * np.linalg.det(M)
        assert area > 0
        Bm = np.zeros((3, 6))
        Bm[0, 0::2] = C[1]
        Bm[1, 1::2] = C[2]
        Bm[2, 0::2] = C[2]
        Bm[2, 1::2] = C[1]
        dof = np.ravel(np.column_stack([2 * t, 2 * t + 1]))
        K[np.ix_(dof, dof)] += depth * area * Bm.T @ D @ Bm
    return K


def test_block_pressed_on_rigid_floor_balances_the_force():
    E, nu, depth, dhat = 0.55e6, 0.45, 0.02, 1e-4
    F = 5.0  # N, downwards on the top face
    W, Hb, nx, ny = 10 * MM, 4 * MM, 10, 4
    gx, gy = np.meshgrid(np.linspace(0, W, nx + 1), np.linspace(0, Hb, ny + 1))
    block = np.column_stack([gx.ravel(), gy.ravel() + 1.5 * dhat])  # starts out of range: floating
    vid = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    tris = []
    for j in range(ny):
        for i in range(nx):
            v00, v10, v01, v11 = vid[j, i], vid[j, i + 1], vid[j + 1, i], vid[j + 1, i + 1]
            tris += [(v00, v10, v11), (v00, v11, v01)]
    tris = np.array(tris)
    nb_ = len(block)
    floor = np.array([(-5, -2), (15, -2), (15, 0), (-5, 0)]) * MM
    nodes = np.concatenate([block, floor])
    segs = np.concatenate([_boundary_segments(tris),
                           nb_ + np.array([(0, 1), (1, 2), (2, 3), (3, 0)])])
    pairs = find_candidates(nodes, segs, radius=1 * MM)
    top_floor = (nb_ + 2, nb_ + 3)
    assert len(pairs) == nx + 1 and np.all(pairs.seg == top_floor)  # the block's bottom nodes on the floor
    n = len(nodes)

    K = np.zeros((2 * n, 2 * n))
    K[:2 * nb_, :2 * nb_] = _p1_stiffness(block, tris, E, nu, depth)
    f = np.zeros(2 * n)
    top = vid[ny]
    for i0, i1 in zip(top[:-1], top[1:]):
        f[2 * i0 + 1] -= 0.5 * F / nx
        f[2 * i1 + 1] -= 0.5 * F / nx
    assert f.sum() == pytest.approx(-F)
    free = np.ones(2 * n, bool)
    free[2 * nb_:] = False  # the floor is rigid
    free[2 * top[nx // 2]] = False  # no sliding: x of the top middle node
    kappa = node_stiffness(nodes, segs, pairs.node, per_length_stiffness(E, depth, dhat, 0.1))
    X0 = nodes.copy()

    def total(x):
        u = (x - X0).ravel()
        return 0.5 * u @ K @ u - f @ u + energy(x, pairs.node, pairs.seg, dhat, kappa)

    x = X0.copy()
    limited = 0
    for it in range(100):
        gb, hess = _energy_grad(x, pairs, dhat, kappa)
        u = (x - X0).ravel()
        g = K @ u - f + gb.ravel()
        if np.linalg.norm(g[free]) <= 1e-10 * F:
            break
        Hf = (K + _assemble(pairs, hess, n))[np.ix_(free, free)]
        shift = 0.0
        while True:
            try:
                cho = sla.cho_factor(Hf + shift * np.eye(len(Hf)))
                break
            except np.linalg.LinAlgError:
                shift = max(10 * shift, 1e-8 * np.trace(Hf) / len(Hf))
        dz = np.zeros(2 * n)
        dz[free] = -sla.cho_solve(cho, g[free])
        dx = dz.reshape(n, 2)
        alpha = max_step(x, dx, pairs.node, pairs.seg, 0.8)
        limited += alpha < 1
        E0, slope = total(x), g @ dz
        assert slope < 0
        while not total(x + alpha * dx) <= E0 + 1e-4 * alpha * slope + 1e-14 * abs(E0):
            alpha *= 0.5
            assert alpha > 1e-12
        x = x + alpha * dx
        assert min_distance(x, pairs.node, pairs.seg) > 0
    else:
        pytest.fail("Newton did not converge")
    assert limited >= 1  # the CCD bound did cut a step
    forces = pair_forces(x, pairs.node, pairs.seg, dhat, kappa)
    assert forces.sum() == pytest.approx(F, rel=1e-6)
    gap = min_distance(x, pairs.node, pairs.seg)
    assert 0 < gap < dhat
    assert np.all(x[:nb_, 1] > 0)  # nothing went through the floor
    np.testing.assert_array_equal(x[nb_:], X0[nb_:])
    # the contact pressure is about uniform under a uniform load: each node carries its share of the
    # bottom face (the corners half, not a share of the free sides)
    share = np.full(nx + 1, F / nx)
    share[[0, -1]] *= 0.5
    np.testing.assert_allclose(kappa[pairs.node] / kappa[pairs.node].sum(), share / F, rtol=1e-12)
    np.testing.assert_allclose(forces, share, rtol=0.5)
