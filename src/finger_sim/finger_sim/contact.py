"""Frictionless self-contact as an energy: an IPC-style log barrier on node-to-segment distances.

Why an energy: each implicit step stays the minimisation of one incremental potential,
so Newton with the exact Hessian and a line search still applies, and the contact force
is simply minus the gradient of the barrier. Why a barrier plus continuous collision
detection (CCD): the barrier is +inf at zero distance, and the CCD bound keeps every
line-search step short of the first touch, so no iterate ever has a node through a wall.

Conventions
-----------
- ``x`` are node positions, float64 (n, 2), SI units. Dof 2j is x of node j, 2j+1 is y.
- The boundary is a set of directed straight segments (a, b) with the SOLID on the LEFT
  of a->b (outer boundary counter-clockwise, holes clockwise). Quadratic meshes pass the
  polyline through their mid-side nodes.
- A contact pair is (node i, segment (a, b)), fixed once at rest by :func:`find_candidates`.
- The barrier is b(d) = -(d - dhat)^2 ln(d / dhat) for 0 < d < dhat, 0 beyond, +inf at
  d <= 0, on the unsquared point-segment distance d.
- The energy is a quadrature of the barrier along the walls: kappa_i b(d) summed over the
  pairs, kappa_i = kappa_per_length * (node i's share of the contact surface) [N/m],
  carrying the section depth. So the energy, and the stand-off it allows, tend to one
  integral over the wall as the mesh is refined, whatever the node spacing.
- Near a shared vertex of two candidate segments both pairs are active and both count (the
  usual 2D IPC duplication): over about d-hat on either side of each vertex of the other wall
  a node counts twice. Counting only a node's nearest segment removes that, but its distance
  has a kink where the nearest segment changes across a concave vertex, and Newton stalled
  there (a step to 25 kPa on a 1 100-node mesh, 2026-12-24); the sum is one smooth energy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "ContactPairs", "find_candidates", "boundary_arc_lengths",
    "point_segment_distance", "point_segment_distance_derivatives",
    "barrier", "barrier_derivatives",
    "energy", "add_gradient_and_hessian", "pair_forces", "pair_distances", "min_distance",
    "max_step", "per_length_stiffness", "node_stiffness", "BARRIER_CURVATURE_AT_HALF",
]


# ---------------------------------------------------------------------------------------------
# candidate pairs (runs once, at rest)
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ContactPairs:
    """The fixed (node, segment) pairs that may come into contact."""

    node: np.ndarray  # (k,) int64
    seg: np.ndarray  # (k, 2) int64, the segment's (a, b), solid on the left of a->b

    def __post_init__(self):
        # one dtype and layout for the kernels (another one would compile them again)
        object.__setattr__(self, "node", np.ascontiguousarray(self.node, dtype=np.int64).reshape(-1))
        object.__setattr__(self, "seg", np.ascontiguousarray(self.seg, dtype=np.int64).reshape(-1, 2))
        if len(self.node) != len(self.seg):
            raise ValueError("node and seg must have the same length")

    def __len__(self) -> int:
        return len(self.node)

    def dofs(self) -> np.ndarray:
        """(k, 6) dof indices [2i, 2i+1, 2a, 2a+1, 2b, 2b+1], the row/column order of each pair's Hessian."""
        nodes = np.column_stack([self.node, self.seg[:, 0], self.seg[:, 1]]).astype(np.int64)
        out = np.empty((len(self.node), 6), dtype=np.int64)
        out[:, 0::2] = 2 * nodes
        out[:, 1::2] = 2 * nodes + 1
        return out


def boundary_arc_lengths(nodes: np.ndarray, segments: np.ndarray):
    """Arc-length position of each boundary node along its closed loop.

    Returns (s, loop, perimeter): s (n,) the arc length from the loop's first node
    (nan off the boundary), loop (n,) the loop id (-1 off the boundary), perimeter (n_loops,).
    The along-boundary distance of nodes i, j on the same loop is
    min(|s_i - s_j|, P - |s_i - s_j|); on different loops it is infinite.
    Raises ValueError unless each boundary node has exactly one outgoing and one incoming segment.
    """
    nodes = np.asarray(nodes, dtype=float)
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    n = len(nodes)
    out_deg = np.bincount(segments[:, 0], minlength=n)
    in_deg = np.bincount(segments[:, 1], minlength=n)
    on = (out_deg > 0) | (in_deg > 0)
    if np.any(out_deg[on] != 1) or np.any(in_deg[on] != 1):
        raise ValueError("boundary segments must form closed loops: each boundary node needs exactly "
                         "one outgoing and one incoming segment")
    nxt = np.full(n, -1, dtype=np.int64)
    nxt[segments[:, 0]] = segments[:, 1]
    s = np.full(n, np.nan)
    loop = np.full(n, -1, dtype=np.int64)
    perimeters = []
    for start in np.flatnonzero(on):
        if loop[start] >= 0:
            continue
        lid = len(perimeters)
        acc, j = 0.0, start
        while True:
            loop[j] = lid
            s[j] = acc
            k = nxt[j]
            acc += float(np.hypot(*(nodes[k] - nodes[j])))
            j = k
            if j == start:
                break
        perimeters.append(acc)
    return s, loop, np.array(perimeters)


def find_candidates(nodes, segments, radius, geodesic_ratio=2.0, line_of_sight=True) -> ContactPairs:
    """The fixed list of (node, segment) pairs that may come into contact.

    A pair (i, (a, b)) is kept when, at rest:
      - i is a boundary node other than a and b;
      - the distance from i to the segment is <= radius;
      - i lies on the exterior (right-hand, non-solid) side of the line a->b or on it,
        so it faces the segment across free space;
      - the along-boundary distance from i to the segment end nearer to it (Euclidean)
        is >= geodesic_ratio times their Euclidean distance. This drops pairs that are
        close only because they are joined through the solid: re-entrant corners (a
        node at a slit's bottom against the wall next to it), collinear neighbours.
        With ratio 2, pairs within half a slit width of the slit's bottom are dropped too.
        Nodes on different loops are infinitely far apart along the boundary;
      - with line_of_sight (default), also: the straight line from i to its closest point
        on the segment leaves i into free space (not into the solid at i's own corner)
        and properly crosses no other boundary segment. The half-plane test above alone
        keeps e.g. a cavity's corner node against the slit bottom beyond the wall that
        separates them; such a pair could only touch after the node went through the
        solid, so it is dead weight. line_of_sight=False gives exactly the four tests above.
    """
    X = np.asarray(nodes, dtype=float)
    segs = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    if len(segs) == 0:
        return ContactPairs(np.zeros(0, np.int64), np.zeros((0, 2), np.int64))
    s_arc, loop, perim = boundary_arc_lengths(X, segs)
    bnodes = np.flatnonzero(loop >= 0)
    tree = cKDTree(X[bnodes])
    A, B = X[segs[:, 0]], X[segs[:, 1]]
    half = 0.5 * np.hypot(*(B - A).T)
    mids = 0.5 * (A + B)
    cand_node, cand_seg = [], []
    for k, hits in enumerate(tree.query_ball_point(mids, radius + half + 1e-12 * (radius + half))):
        if hits:
            i = bnodes[np.asarray(hits, dtype=np.int64)]
            cand_node.append(i)
            cand_seg.append(np.full(len(i), k, dtype=np.int64))
    if not cand_node:
        return ContactPairs(np.zeros(0, np.int64), np.zeros((0, 2), np.int64))
    i = np.concatenate(cand_node)
    k = np.concatenate(cand_seg)
    a, b = segs[k, 0], segs[k, 1]
    keep = (i != a) & (i != b)
    i, k, a, b = i[keep], k[keep], a[keep], b[keep]

    P, Pa, Pb = X[i], X[a], X[b]
    e = Pb - Pa
    q = P - Pa
    L2 = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.einsum("ij,ij->i", q, e) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    dist = np.hypot(*(q - t[:, None] * e).T)
    cross = e[:, 0] * q[:, 1] - e[:, 1] * q[:, 0]  # > 0: solid (left) side
    exterior = cross <= 1e-9 * L2

    da = np.hypot(*(P - Pa).T)
    db = np.hypot(*(P - Pb).T)
    end = np.where(da <= db, a, b)
    d_end = np.minimum(da, db)
    same = loop[i] == loop[end]
    ds = np.abs(s_arc[i] - s_arc[end])
    per = perim[np.maximum(loop[i], 0)]
    geo = np.where(same, np.minimum(ds, per - ds), np.inf)
    far_along = geo >= geodesic_ratio * d_end

    keep = (dist <= radius) & exterior & far_along
    i, a, b = i[keep], a[keep], b[keep]
    if line_of_sight and len(i):
        closest = (Pa + t[:, None] * e)[keep]
        prv = np.empty(len(X), dtype=np.int64)
        nxt = np.empty(len(X), dtype=np.int64)
        prv[segs[:, 1]] = segs[:, 0]
        nxt[segs[:, 0]] = segs[:, 1]
        seen = _line_of_sight(X, segs, i, closest, prv, nxt)
        i, a, b = i[seen], a[seen], b[seen]
    order = np.lexsort((b, a, i))
    return ContactPairs(i[order].astype(np.int64), np.column_stack([a[order], b[order]]).astype(np.int64))


@nb.njit(cache=True)
def _line_of_sight(X, segs, node, closest, prv, nxt):
    """(k,) bool: the line node -> closest point starts into free space and crosses no boundary segment.

    Free space at a boundary node is right of the incoming (prv -> i) and/or the outgoing
    (i -> nxt) edge: right of either at a convex corner of the solid, right of both at a
    re-entrant one; tangent directions count as free. A crossing is a proper one (strictly
    opposite orientations on both lines), so touching the target segment, the node's own
    edges or a shared vertex does not count. O(k s), run once at rest.
    """
    k = len(node)
    out = np.ones(k, dtype=np.bool_)
    for m in range(k):
        i = node[m]
        px, py = X[i, 0], X[i, 1]
        cx, cy = closest[m, 0], closest[m, 1]
        vx, vy = cx - px, cy - py
        lv = math.sqrt(vx * vx + vy * vy)
        if lv == 0.0:
            continue
        ux, uy = px - X[prv[i], 0], py - X[prv[i], 1]  # incoming edge
        wx, wy = X[nxt[i], 0] - px, X[nxt[i], 1] - py  # outgoing edge
        lu = math.sqrt(ux * ux + uy * uy)
        lw = math.sqrt(wx * wx + wy * wy)
        tol = 1e-9
        right_in = ux * vy - uy * vx <= tol * lu * lv
        right_out = wx * vy - wy * vx <= tol * lw * lv
        if ux * wy - uy * wx > 0.0:  # left turn: convex corner of the solid
            free = right_in or right_out
        else:
            free = right_in and right_out
        if not free:
            out[m] = False
            continue
        for s in range(len(segs)):
            a, b = segs[s, 0], segs[s, 1]
            ax, ay, bx, by = X[a, 0], X[a, 1], X[b, 0], X[b, 1]
            ex, ey = bx - ax, by - ay
            le = math.sqrt(ex * ex + ey * ey)
            eps = 1e-9 * lv * le
            o1 = vx * (ay - py) - vy * (ax - px)
            o2 = vx * (by - py) - vy * (bx - px)
            if not ((o1 > eps and o2 < -eps) or (o1 < -eps and o2 > eps)):
                continue
            o3 = ex * (py - ay) - ey * (px - ax)
            o4 = ex * (cy - ay) - ey * (cx - ax)
            if (o3 > eps and o4 < -eps) or (o3 < -eps and o4 > eps):
                out[m] = False
                break
    return out


# ---------------------------------------------------------------------------------------------
# point-segment distance with exact derivatives
# ---------------------------------------------------------------------------------------------

@nb.njit(cache=True)
def _distance(px, py, ax, ay, bx, by):
    """Point-segment distance; the three regions (closest point a, b, or interior)."""
    ex, ey = bx - ax, by - ay
    qx, qy = px - ax, py - ay
    L2 = ex * ex + ey * ey
    if L2 <= 0.0:
        return math.sqrt(qx * qx + qy * qy)
    t = (qx * ex + qy * ey) / L2
    if t <= 0.0:
        return math.sqrt(qx * qx + qy * qy)
    if t >= 1.0:
        rx, ry = px - bx, py - by
        return math.sqrt(rx * rx + ry * ry)
    return abs(ex * qy - ey * qx) / math.sqrt(L2)


@nb.njit(cache=True)
def _point_point_derivs(rx, ry, c, g, H):
    """d = |p - c| for the end c (1: a, 2: b): g = +-u, H = +-(I - u u^T) / d in the p/c blocks."""
    d = math.sqrt(rx * rx + ry * ry)
    if d <= 0.0:
        return 0.0
    ux, uy = rx / d, ry / d
    u = (ux, uy)
    g[0] = ux
    g[1] = uy
    g[2 * c] = -ux
    g[2 * c + 1] = -uy
    for i in range(2):
        for j in range(2):
            h = ((1.0 if i == j else 0.0) - u[i] * u[j]) / d
            H[i, j] = h
            H[2 * c + i, 2 * c + j] = h
            H[i, 2 * c + j] = -h
            H[2 * c + i, j] = -h
    return d


@nb.njit(cache=True)
def _distance_derivs(px, py, ax, ay, bx, by, g, H):
    """Distance d with its gradient g (6,) and Hessian H (6, 6) in the order [p, a, b].

    Interior region: with q = p - a, e = b - a, L = |e|, c = e x q, the signed distance
    s = c / L has ds/dq = R e / L, ds/de = -R q / L - c e / L^3 (R the +90 deg rotation),
    d2s/dq2 = 0, d2s/dqde = R / L - (R e) e^T / L^3,
    d2s/de2 = ((R q) e^T + e (R q)^T) / L^3 - c I / L^3 + 3 c e e^T / L^5;
    d = |s|, and (q, e) -> (p, a, b) is linear. End regions: d = |p - a| or |p - b|.
    d is C1 across the region boundaries (the Hessian jumps there).
    """
    for i in range(6):
        g[i] = 0.0
        for j in range(6):
            H[i, j] = 0.0
    ex, ey = bx - ax, by - ay
    qx, qy = px - ax, py - ay
    L2 = ex * ex + ey * ey
    if L2 <= 0.0:
        return _point_point_derivs(qx, qy, 1, g, H)
    t = (qx * ex + qy * ey) / L2
    if t <= 0.0:
        return _point_point_derivs(qx, qy, 1, g, H)
    if t >= 1.0:
        return _point_point_derivs(px - bx, py - by, 2, g, H)
    L = math.sqrt(L2)
    L3 = L2 * L
    L5 = L3 * L2
    c = ex * qy - ey * qx
    sg = 1.0 if c >= 0.0 else -1.0
    e = (ex, ey)
    Re = (-ey, ex)
    Rq = (-qy, qx)
    Rm = ((0.0, -1.0), (1.0, 0.0))
    # ds/dq = gq, ds/de = ge; q = p - a and e = b - a give grad_p = gq, grad_a = -gq - ge, grad_b = ge
    gq0, gq1 = Re[0] / L, Re[1] / L
    ge0, ge1 = -Rq[0] / L - c * ex / L3, -Rq[1] / L - c * ey / L3
    g[0], g[1] = sg * gq0, sg * gq1
    g[2], g[3] = -sg * (gq0 + ge0), -sg * (gq1 + ge1)
    g[4], g[5] = sg * ge0, sg * ge1
    # M = d2s/dqde, N = d2s/de2 (d2s/dq2 = 0); blocks: pp 0, pa -M, pb M, aa M + M^T + N, ab -M - N, bb N
    for i in range(2):
        for j in range(2):
            Mij = Rm[i][j] / L - Re[i] * e[j] / L3
            Mji = Rm[j][i] / L - Re[j] * e[i] / L3
            Nij = ((Rq[i] * e[j] + e[i] * Rq[j]) / L3 - (c / L3 if i == j else 0.0)
                   + 3.0 * c * e[i] * e[j] / L5)
            H[i, 2 + j] = -sg * Mij
            H[2 + j, i] = -sg * Mij
            H[i, 4 + j] = sg * Mij
            H[4 + j, i] = sg * Mij
            H[2 + i, 2 + j] = sg * (Mij + Mji + Nij)
            H[2 + i, 4 + j] = -sg * (Mij + Nij)
            H[4 + j, 2 + i] = -sg * (Mij + Nij)
            H[4 + i, 4 + j] = sg * Nij
    return abs(c) / L


@nb.njit(cache=True)
def point_segment_distance(p, a, b):
    """Distance [m] from point p (2,) to segment a-b."""
    return _distance(p[0], p[1], a[0], a[1], b[0], b[1])


@nb.njit(cache=True)
def point_segment_distance_derivatives(p, a, b):
    """(d, grad (6,), hess (6, 6)) of the point-segment distance, variables ordered [p, a, b]."""
    g = np.zeros(6)
    H = np.zeros((6, 6))
    d = _distance_derivs(p[0], p[1], a[0], a[1], b[0], b[1], g, H)
    return d, g, H


# ---------------------------------------------------------------------------------------------
# barrier
# ---------------------------------------------------------------------------------------------

@nb.njit(cache=True)
def barrier(d, dhat):
    """b(d) = -(d - dhat)^2 ln(d / dhat) on (0, dhat); 0 beyond; +inf at d <= 0. Units m^2."""
    if d >= dhat:
        return 0.0
    if d <= 0.0:
        return np.inf
    r = d - dhat
    return -r * r * math.log(d / dhat)


@nb.njit(cache=True)
def barrier_derivatives(d, dhat):
    """(b, b', b'') with b' = -2 (d - dhat) ln(d/dhat) - (d - dhat)^2 / d <= 0,
    b'' = -2 ln(d/dhat) - 4 (d - dhat) / d + (d - dhat)^2 / d^2 >= 0; C2 at d = dhat."""
    if d >= dhat:
        return 0.0, 0.0, 0.0
    if d <= 0.0:
        return np.inf, -np.inf, np.inf
    r = d - dhat
    lg = math.log(d / dhat)
    return -r * r * lg, -2.0 * r * lg - r * r / d, -2.0 * lg - 4.0 * r / d + r * r / (d * d)


# b''(dhat / 2) = 2 ln 2 + 5: the barrier's dimensionless curvature half way into its range
BARRIER_CURVATURE_AT_HALF = 2.0 * math.log(2.0) + 5.0


@nb.njit(cache=True)
def pair_distances(x, node, seg):
    """(k,) current node-segment distance of every pair."""
    k = len(node)
    out = np.empty(k)
    for m in range(k):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        out[m] = _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1])
    return out


@nb.njit(cache=True)
def min_distance(x, node, seg):
    """The gap: smallest node-segment distance over all candidate pairs (inf when there are none)."""
    best = np.inf
    for m in range(len(node)):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        d = _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1])
        if d < best:
            best = d
    return best


@nb.njit(cache=True)
def energy(x, node, seg, dhat, kappa):
    """sum over pairs of kappa[node] b(d) [J]; inf as soon as one pair touches (d <= 0), so a line
    search rejects it. kappa (n_nodes,) [N/m]: node_stiffness."""
    total = 0.0
    for m in range(len(node)):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        d = _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1])
        if d >= dhat:
            continue
        if d <= 0.0:
            return np.inf
        r = d - dhat
        total -= kappa[node[m]] * r * r * math.log(d / dhat)
    return total


@nb.njit(cache=True)
def _project_psd_6(H):
    """Clamp the negative eigenvalues of a symmetric 6x6 block to zero, in place."""
    w, V = np.linalg.eigh(H)
    if w[0] >= 0.0:
        return
    for m in range(6):
        for n in range(6):
            acc = 0.0
            for r in range(6):
                if w[r] > 0.0:
                    acc += V[m, r] * w[r] * V[n, r]
            H[m, n] = acc


@nb.njit(cache=True)
def add_gradient_and_hessian(x, node, seg, dhat, kappa, grad, hess, project_psd=False):
    """grad (n, 2) += dE/dx; hess (k, 6, 6) is overwritten with each pair's Hessian (zeros when
    inactive). kappa (n_nodes,) [N/m] as in energy.

    The Hessian is exact, kappa (b'' g g^T + b' H_d), and therefore indefinite in general
    (b' < 0 times the distance's curvature); Newton and sensitivities want it that way.
    With project_psd=True each 6x6 block has its negative eigenvalues clamped to zero instead.
    Rows/columns follow ContactPairs.dofs(): [2i, 2i+1, 2a, 2a+1, 2b, 2b+1].
    Raises ValueError if a pair touches (d <= 0): the energy is +inf there.
    """
    if hess.shape[0] != len(node) or hess.shape[1] != 6 or hess.shape[2] != 6:
        raise ValueError("hess must have shape (k, 6, 6)")
    g = np.zeros(6)
    H = np.zeros((6, 6))
    for m in range(len(node)):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        hm = hess[m]
        for r in range(6):
            for s in range(6):
                hm[r, s] = 0.0
        d = _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1])
        if d >= dhat:
            continue
        if d <= 0.0:
            raise ValueError("contact pair at zero distance: the barrier is infinite")
        d = _distance_derivs(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1], g, H)
        _, b1, b2 = barrier_derivatives(d, dhat)
        k1 = kappa[i] * b1
        k2 = kappa[i] * b2
        grad[i, 0] += k1 * g[0]
        grad[i, 1] += k1 * g[1]
        grad[a, 0] += k1 * g[2]
        grad[a, 1] += k1 * g[3]
        grad[b, 0] += k1 * g[4]
        grad[b, 1] += k1 * g[5]
        for r in range(6):
            for s in range(6):
                hm[r, s] = k2 * g[r] * g[s] + k1 * H[r, s]
        if project_psd:
            _project_psd_6(hm)


@nb.njit(cache=True)
def pair_forces(x, node, seg, dhat, kappa):
    """(k,) normal force magnitude -kappa[node] b'(d) >= 0 [N] of each pair (0 when inactive, inf
    when touching)."""
    k = len(node)
    out = np.zeros(k)
    for m in range(k):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        d = _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1])
        _, b1, _ = barrier_derivatives(d, dhat)
        out[m] = -kappa[i] * b1
    return out


# ---------------------------------------------------------------------------------------------
# continuous collision detection
# ---------------------------------------------------------------------------------------------

_T_TOL = 1e-9  # accept roots up to this far outside [0, 1]
_S_TOL = 1e-9  # accept contact points up to this far (relative) outside the segment
_ROOT_ZERO = 1e-13  # coefficients below this times their scale count as zero


@nb.njit(cache=True)
def _quadratic_roots(A, B, C, scale):
    """Real roots of A t^2 + B t + C (stable form), sorted; n = -1 when it is identically zero.

    A slightly negative discriminant (rounding at a grazing touch) counts as a double root,
    which can only make the step bound more conservative.
    """
    tiny = _ROOT_ZERO * scale
    if abs(A) <= tiny:
        if abs(B) <= tiny:
            if abs(C) <= tiny:
                return -1, 0.0, 0.0
            return 0, 0.0, 0.0
        if A == 0.0:
            return 1, -C / B, 0.0
    disc = B * B - 4.0 * A * C
    if disc < 0.0:
        if disc < -1e-10 * (B * B + 4.0 * abs(A * C)):
            return 0, 0.0, 0.0
        disc = 0.0
    sq = math.sqrt(disc)
    qq = -0.5 * (B + (sq if B >= 0.0 else -sq))
    if qq == 0.0:  # B = 0 and disc = 0: then C = 0 too
        return 1, 0.0, 0.0
    r1 = qq / A if A != 0.0 else np.inf
    r2 = C / qq
    if r1 > r2:
        r1, r2 = r2, r1
    return 2, r1, r2


@nb.njit(cache=True)
def _first_touch(px, py, ax, ay, bx, by, dpx, dpy, dax, day, dbx, dby):
    """First t in [0, 1] at which the moving point lies on the moving segment (inf if never).

    Collinearity: c(t) = e(t) x q(t) = A t^2 + B t + C with q = p - a, e = b - a, each
    linear in t; at a root the contact point parameter s = q.e / |e|^2 must lie in [0, 1]
    (a segment shrunk to a point counts as a touch). If the three points stay collinear
    (c identically zero, up to rounding) the point can only enter the segment through an
    end: the first root of q.e = 0 or e.(e - q) = 0 (or t = 0 if it is already within it).
    """
    qx, qy = px - ax, py - ay
    ex, ey = bx - ax, by - ay
    dqx, dqy = dpx - dax, dpy - day
    dex, dey = dbx - dax, dby - day
    C = ex * qy - ey * qx
    B = ex * dqy - ey * dqx + dex * qy - dey * qx
    A = dex * dqy - dey * dqx
    ne = math.sqrt(ex * ex + ey * ey) + math.sqrt(dex * dex + dey * dey)
    nq = math.sqrt(qx * qx + qy * qy) + math.sqrt(dqx * dqx + dqy * dqy)
    scale = ne * nq
    if scale == 0.0:
        return np.inf
    best = np.inf
    n, r1, r2 = _quadratic_roots(A, B, C, scale)
    collinear = n == -1 or max(abs(A), max(abs(B), abs(C))) <= 1e3 * _ROOT_ZERO * scale
    for k in range(max(n, 0)):
        t = r1 if k == 0 else r2
        if t < -_T_TOL or t > 1.0 + _T_TOL or t >= best:
            continue
        tc = min(max(t, 0.0), 1.0)
        qtx, qty = qx + tc * dqx, qy + tc * dqy
        etx, ety = ex + tc * dex, ey + tc * dey
        L2 = etx * etx + ety * ety
        if L2 <= (1e-12 * ne) ** 2:
            best = tc
            continue
        s = (qtx * etx + qty * ety) / L2
        if -_S_TOL <= s <= 1.0 + _S_TOL:
            best = tc
    if collinear:
        # already (numerically) on the segment: no safe step at all
        L2 = ex * ex + ey * ey
        if L2 > 0.0 and 0.0 <= (qx * ex + qy * ey) / L2 <= 1.0:
            return 0.0
        # f1 = q.e (p passes a), f2 = e.e - q.e (p passes b); both quadratic in t
        for which in range(2):
            if which == 0:
                A2 = dqx * dex + dqy * dey
                B2 = qx * dex + qy * dey + dqx * ex + dqy * ey
                C2 = qx * ex + qy * ey
            else:
                A2 = dex * dex + dey * dey - (dqx * dex + dqy * dey)
                B2 = 2.0 * (ex * dex + ey * dey) - (qx * dex + qy * dey + dqx * ex + dqy * ey)
                C2 = ex * ex + ey * ey - (qx * ex + qy * ey)
            n2, s1, s2 = _quadratic_roots(A2, B2, C2, ne * (ne + nq))
            for k in range(max(n2, 0)):
                t = s1 if k == 0 else s2
                if -_T_TOL <= t <= 1.0 + _T_TOL:
                    best = min(best, min(max(t, 0.0), 1.0))
    return best


@nb.njit(cache=True)
def max_step(x, dx, node, seg, fraction=0.8):
    """Largest safe line-search step in (0, 1] for the linear motion x + t dx, t in [0, 1].

    It is fraction times the first time any candidate node touches its segment (found in
    closed form by _first_touch), or 1.0 if nothing is hit. Since the distance of every
    pair is continuous in t and positive at t = 0, it stays > 0 on [0, returned t].
    It is 0 only where a pair already touches (d = 0 up to rounding), where no step is safe.
    """
    t_hit = np.inf
    for m in range(len(node)):
        i, a, b = node[m], seg[m, 0], seg[m, 1]
        # no point of the segment moves farther than its faster end: a pair whose gap exceeds what
        # the node and the segment can close together over t in [0, 1] cannot touch (most pairs)
        reach = math.hypot(dx[i, 0], dx[i, 1]) + max(math.hypot(dx[a, 0], dx[a, 1]), math.hypot(dx[b, 0], dx[b, 1]))
        if _distance(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1]) > 1.000001 * reach:
            continue
        t = _first_touch(x[i, 0], x[i, 1], x[a, 0], x[a, 1], x[b, 0], x[b, 1],
                         dx[i, 0], dx[i, 1], dx[a, 0], dx[a, 1], dx[b, 0], dx[b, 1])
        if t < t_hit:
            t_hit = t
    if t_hit > 1.0:
        return 1.0
    return fraction * t_hit


# ---------------------------------------------------------------------------------------------
# stiffness
# ---------------------------------------------------------------------------------------------

def per_length_stiffness(youngs_modulus: float, depth: float, dhat: float, scale: float = 1.0) -> float:
    """The barrier's stiffness per unit wall length kappa_L [N/m^2] (node_stiffness spreads it).

    At half its range the barrier per unit wall length, kappa_L b''(dhat/2) (b'' is
    dimensionless, b''(dhat/2) = 2 ln 2 + 5 ~ 6.39), is ``scale`` times as stiff as a layer of
    the material dhat thick, E * depth / dhat:

        kappa_L = scale * E * depth / (dhat (2 ln 2 + 5)).

    Neither depends on the mesh. The contact pressure at a gap d = s dhat is then
    scale * E * |b'(s)| / (2 ln 2 + 5) with b(s) = -(s - 1)^2 ln s, so the walls stop at a
    fraction s of dhat set by scale and the pressure alone: the stand-off scales with dhat.
    """
    if not youngs_modulus > 0 or not depth > 0:
        raise ValueError("youngs_modulus and depth must be > 0")
    if not dhat > 0:
        raise ValueError("dhat must be > 0")
    return float(scale * youngs_modulus * depth / (dhat * BARRIER_CURVATURE_AT_HALF))


def node_stiffness(nodes: np.ndarray, segments: np.ndarray, contact_nodes: np.ndarray,
                   kappa_per_length: float) -> np.ndarray:
    """(n_nodes,) kappa_i [N/m]: kappa_per_length times each contact node's share of the contact
    surface, the trapezoidal weights of the barrier's integral along it. The contact surface is
    the boundary segments both of whose ends are contact nodes (ContactPairs.node); a node's
    share is half of each such segment it ends (0 for any other node), so a wall's last contact
    node does not take a share of the free surface round the corner."""
    nodes = np.asarray(nodes, dtype=float)
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    share = np.zeros(len(nodes))
    on = np.zeros(len(nodes), bool)
    on[np.asarray(contact_nodes, dtype=np.int64)] = True
    segments = segments[on[segments[:, 0]] & on[segments[:, 1]]] if len(segments) else segments
    if len(segments):
        length = np.linalg.norm(nodes[segments[:, 1]] - nodes[segments[:, 0]], axis=1)
        np.add.at(share, segments.ravel(), np.repeat(0.5 * length, 2))
    return kappa_per_length * share
