"""Parametric PneuNet-style finger in side view, meshed with Shewchuk's Triangle.

Coordinates: x along the finger from the clamped base (x = 0) to the tip (x = length),
y across it, the strain-limiting layer at the bottom (y = 0). The chambers are holes in
the plane-strain section; in the real part they are joined by a channel out of the
plane, so they all carry one pressure. The slits between chamber boxes open from the
top down to the spine.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import triangle

SOFT, LIMITING = 0, 1  # region ids of the two materials


@dataclass(frozen=True)
class FingerGeometry:
    """Dimensions in metres. Defaults: about the SoftRobots PneuNet tutorial finger."""

    length: float = 0.100
    """Base to tip, along x."""
    height: float = 0.020
    """Outer height of the chamber boxes, across y."""
    depth: float = 0.020
    """Out-of-plane thickness used for the plane-strain forces and the mass."""
    base_length: float = 0.010
    """Solid segment at the clamp before the first chamber box."""
    n_chambers: int = 7
    """Number of chamber boxes."""
    pitch: float = 0.012
    """Distance between the starts of neighbouring chamber boxes."""
    slit_width: float = 0.002
    """Gap between neighbouring boxes."""
    wall: float = 0.002
    """Side-wall thickness of a chamber box."""
    top_wall: float = 0.002
    """Wall between a chamber and the top of the finger."""
    spine: float = 0.004
    """Height of the continuous strip under the chambers and slits (limiting layer included)."""
    limiting_layer: float = 0.001
    """Thickness of the stiff strain-limiting layer at the bottom of the spine."""

    def __post_init__(self):
        positive = ("length", "height", "depth", "base_length", "pitch", "slit_width",
                    "wall", "top_wall", "spine", "limiting_layer")
        for name in positive:
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise ValueError(f"geometry.{name} must be a positive finite length, got {getattr(self, name)!r}")
        if self.n_chambers < 1:
            raise ValueError(f"geometry.n_chambers must be >= 1, got {self.n_chambers}")
        if 2 * self.wall >= self.box_width:
            raise ValueError(f"geometry.wall={self.wall} leaves no chamber in a box {self.box_width:.4g} m wide")
        if self.spine + self.top_wall >= self.height:
            raise ValueError("geometry.spine + geometry.top_wall must be below geometry.height")
        if self.limiting_layer >= self.spine:
            raise ValueError("geometry.limiting_layer must be thinner than geometry.spine")
        if self.chambers_end >= self.length:
            raise ValueError(
                f"{self.n_chambers} chambers at pitch {self.pitch} from x={self.base_length} end at "
                f"x={self.chambers_end:.4g} m, beyond geometry.length={self.length}")

    @property
    def box_width(self) -> float:
        return self.pitch - self.slit_width

    @property
    def chambers_end(self) -> float:
        return self.base_length + (self.n_chambers - 1) * self.pitch + self.box_width

    def chamber_rect(self, i: int) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of chamber i's cavity."""
        x0 = self.base_length + i * self.pitch + self.wall
        return (x0, self.spine, x0 + self.box_width - 2 * self.wall, self.height - self.top_wall)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Mesh:
    """A triangulation with everything the model needs to know about its boundary."""

    nodes: np.ndarray
    """(n, 2) rest positions [m]."""
    triangles: np.ndarray
    """(m, 3) corner node indices, counter-clockwise (the linear view of the mesh, for plots)."""
    region: np.ndarray
    """(m,) SOFT or LIMITING."""
    chambers: tuple[np.ndarray, ...]
    """Per chamber, its wall nodes in order, counter-clockwise around the cavity (for order 2:
    vertex, mid-side, vertex, mid-side, ...)."""
    clamped: np.ndarray
    """Nodes on the base face x = 0."""
    tip_face: np.ndarray
    """Nodes on the tip face x = length, sorted by y."""
    info: dict = field(default_factory=dict)
    elements: np.ndarray | None = None
    """(m, 3) for linear triangles, (m, 6) for quadratic ones: [v0, v1, v2, m01, m12, m20], the
    corners counter-clockwise then the mid-side nodes of edges 0-1, 1-2, 2-0. None means ``triangles``."""
    boundary: np.ndarray | None = None
    """(s, 2) outer-boundary segments (a, b) with the solid on the left of a -> b; for order 2
    each curved edge is given as its two halves through the mid-side node (the contact polyline)."""

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def order(self) -> int:
        return 2 if self.connectivity.shape[1] == 6 else 1

    @property
    def connectivity(self) -> np.ndarray:
        """The element connectivity the finite elements use (``elements``, else ``triangles``)."""
        return self.triangles if self.elements is None else self.elements


_CLAMP, _TIP, _OUTER, _INTERFACE = 2, 3, 4, 5
_CHAMBER0 = 10


def _outline(g: FingerGeometry) -> list[tuple[float, float]]:
    """Outer boundary, counter-clockwise, with the slits cut from the top."""
    pts = [(0.0, 0.0), (g.length, 0.0), (g.length, g.height)]
    # walk back along the top from the tip to the base, dipping into each slit
    for i in range(g.n_chambers - 1, 0, -1):
        x_box = g.base_length + i * g.pitch  # start of box i
        pts += [(x_box, g.height), (x_box, g.spine), (x_box - g.slit_width, g.spine), (x_box - g.slit_width, g.height)]
    pts.append((0.0, g.height))
    return pts


def build_mesh(geometry: FingerGeometry, target_nodes: int = 500, min_angle: float = 30.0, order: int = 1) -> Mesh:
    """Mesh the section with a quality constraint; the element size is chosen for about target_nodes.

    ``order`` 2 asks Triangle for 6-node triangles ('o2'): every boundary of the section is
    straight, so the mid-side nodes Triangle puts at the edge midpoints lie on the geometry.
    target_nodes counts every node, mid-side ones included.
    """
    g = geometry
    if target_nodes < 50:
        raise ValueError(f"mesh_nodes must be >= 50, got {target_nodes}")
    if order not in (1, 2):
        raise ValueError(f"mesh_order must be 1 or 2, got {order!r}")
    outline = _outline(g)
    vertices: list[tuple[float, float]] = []
    segments: list[tuple[int, int]] = []
    markers: list[int] = []

    def add_loop(points, marker_of_edge):
        start = len(vertices)
        vertices.extend(points)
        for k in range(len(points)):
            segments.append((start + k, start + (k + 1) % len(points)))
            markers.append(marker_of_edge(k))

    def outer_marker(k):
        a, b = outline[k], outline[(k + 1) % len(outline)]
        if a[0] == 0.0 and b[0] == 0.0:
            return _CLAMP
        if a[0] == g.length and b[0] == g.length:
            return _TIP
        return _OUTER

    # the limiting-layer interface splits the two side edges: insert its end points
    yl = g.limiting_layer
    outline = [outline[0], outline[1], (g.length, yl)] + outline[2:] + [(0.0, yl)]
    add_loop(outline, outer_marker)
    i_tip_l, i_base_l = 2, len(outline) - 1
    segments.append((i_base_l, i_tip_l))
    markers.append(_INTERFACE)
    holes = []
    for i in range(g.n_chambers):
        x0, y0, x1, y1 = g.chamber_rect(i)
        # clockwise as a hole of the solid, i.e. counter-clockwise around the cavity seen from inside it
        add_loop([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], lambda k, i=i: _CHAMBER0 + i)
        holes.append(((x0 + x1) / 2, (y0 + y1) / 2))

    solid_area = _polygon_area(np.array(_outline(g))) - sum(
        (r[2] - r[0]) * (r[3] - r[1]) for r in map(g.chamber_rect, range(g.n_chambers)))
    pslg = dict(vertices=np.array(vertices), segments=np.array(segments),
                segment_markers=np.array(markers, dtype=np.int32)[:, None],
                holes=np.array(holes),
                regions=np.array([[g.length / 2, yl / 2, LIMITING, 0.0],
                                  [g.length / 2, (yl + g.spine) / 2, SOFT, 0.0]]))
    # A quality mesh has about two triangles per node, but the thin walls add nodes of their
    # own: correct the area bound a few times until the node count is within 5 % of the target.
    switches = f"pq{min_angle:g}AQ" + ("o2" if order == 2 else "")
    # a 6-node mesh has about four times the nodes of the 3-node one on the same triangles
    out = _triangulate_to_target(pslg, switches, solid_area * order ** 2 / (2.0 * target_nodes), target_nodes, 1.5)
    nodes = np.asarray(out["vertices"], dtype=float)
    conn = np.asarray(out["triangles"], dtype=np.int64)
    if order == 2:
        conn = conn[:, [0, 1, 2, 5, 3, 4]]  # Triangle lists the mid-sides opposite corners 0, 1, 2
    region = np.asarray(out["triangle_attributes"][:, 0]).round().astype(np.int64)
    seg = np.asarray(out["segments"], dtype=np.int64)
    seg_mark = np.asarray(out["segment_markers"]).ravel()

    nodes, conn, seg = _renumber(nodes, conn, seg)
    conn = _counter_clockwise(nodes, conn)
    clamped, tip = _end_faces(nodes, g.length)
    mid = _midside_map(conn)
    chambers = tuple(_with_midsides(_loop(seg[seg_mark == _CHAMBER0 + i], nodes), mid)
                     for i in range(g.n_chambers))
    outer = np.isin(seg_mark, (_CLAMP, _TIP, _OUTER))
    info = dict(target_nodes=target_nodes, min_angle=min_angle, order=order,
                n_nodes=len(nodes), n_triangles=len(conn))
    return Mesh(nodes, conn[:, :3].copy(), region, chambers, clamped, tip, info,
                elements=conn if order == 2 else None, boundary=_boundary_polyline(conn, seg[outer], mid))


MESH_TOLERANCE = 4.0  # a mesh more than 4 times off its target is refused, not silently given


def _triangulate_to_target(pslg, switches, max_area, target_nodes, exponent):
    """Triangulate, correcting the area bound until the node count is within 5 % of the target.

    The thin walls and the angle bound set a smallest mesh: a target far below it cannot be
    honoured and is refused (ValueError) rather than silently met with a mesh many times larger.
    """
    for _ in range(12):
        out = triangle.triangulate(pslg, f"{switches}a{max_area:.15f}")
        n = len(out["vertices"])
        if abs(n - target_nodes) <= 0.05 * target_nodes:
            break
        max_area *= (n / target_nodes) ** exponent
    if not target_nodes / MESH_TOLERANCE <= n <= target_nodes * MESH_TOLERANCE:
        raise ValueError(f"the closest mesh the angle bound allows has {n} nodes against the {target_nodes} asked "
                         f"(more than {MESH_TOLERANCE:g} times off)")
    return out


def _end_faces(nodes, length):
    """Nodes on the clamped base x = 0, and on the tip face x = length sorted by y."""
    tol = 1e-9 * length
    clamped = np.flatnonzero(np.abs(nodes[:, 0]) < tol)
    tip = np.flatnonzero(np.abs(nodes[:, 0] - length) < tol)
    return clamped, tip[np.argsort(nodes[tip, 1])]


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _renumber(nodes, tris, seg):
    """Reverse Cuthill-McKee order: neighbouring nodes get neighbouring numbers (cache locality)."""
    import scipy.sparse as sp

    n = len(nodes)
    k = tris.shape[1]
    pairs = [(a, b) for a in range(k) for b in range(k) if a != b]
    i = tris[:, [a for a, _ in pairs]].ravel()
    j = tris[:, [b for _, b in pairs]].ravel()
    graph = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    order = reverse_cuthill_mckee(graph)
    new_of_old = np.empty(n, dtype=np.int64)
    new_of_old[order] = np.arange(n)
    return nodes[order], new_of_old[tris], new_of_old[seg]


def reverse_cuthill_mckee(graph) -> np.ndarray:
    """The reverse Cuthill-McKee permutation of a symmetric sparse graph, ties broken by node number.

    scipy's own breaks ties in degree with numpy's unstable argsort, whose order depends on the
    CPU's SIMD level (AVX2 and AVX-512 give different 6-node meshes), and a mesh, hence a model id
    and every file built on it, must be the same on every machine. Same algorithm: each component
    from its lowest-degree node, breadth first, the new neighbours of a node by increasing degree.
    """
    graph = graph.tocsr()
    graph.sum_duplicates()
    graph.sort_indices()
    ptr, ind = graph.indptr, graph.indices
    degree = np.diff(ptr)
    visited = np.zeros(graph.shape[0], dtype=bool)
    order: list[int] = []
    for start in np.argsort(degree, kind="stable"):
        if visited[start]:
            continue
        visited[start] = True
        head = len(order)
        order.append(int(start))
        while head < len(order):
            v = order[head]
            head += 1
            new = ind[ptr[v]:ptr[v + 1]]
            new = new[~visited[new]]
            new = new[np.argsort(degree[new], kind="stable")]
            visited[new] = True
            order.extend(new.tolist())
    return np.array(order[::-1], dtype=np.int64)


def _counter_clockwise(nodes, tris):
    a, b, c = nodes[tris[:, 0]], nodes[tris[:, 1]], nodes[tris[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tris = tris.copy()
    flip = cross < 0
    # swapping corners 1 and 2 turns [m01, m12, m20] into [m02, m21, m10] = [m20, m12, m01]
    tris[flip] = tris[flip][:, [0, 2, 1] if tris.shape[1] == 3 else [0, 2, 1, 5, 4, 3]]
    return tris


def _midside_map(conn) -> dict[tuple[int, int], int]:
    """(smaller corner, larger corner) -> mid-side node, for 6-node triangles; empty for 3-node ones."""
    if conn.shape[1] != 6:
        return {}
    mid = {}
    for (a, b), m in (((0, 1), 3), ((1, 2), 4), ((2, 0), 5)):
        for u, v, w in zip(conn[:, a], conn[:, b], conn[:, m]):
            mid[(min(u, v), max(u, v))] = int(w)
    return mid


def _with_midsides(loop, mid):
    """A corner loop with each edge's mid-side node inserted after its first corner (order 2)."""
    if not mid:
        return loop
    out = []
    for a, b in zip(loop, np.roll(loop, -1)):
        out += [int(a), mid[(min(a, b), max(a, b))]]
    return np.array(out, dtype=np.int64)


def _boundary_polyline(conn, seg, mid):
    """Directed outer-boundary segments with the solid on their left, split at mid-side nodes.

    A boundary edge belongs to one triangle, whose counter-clockwise order gives the direction.
    """
    owner = {}
    for t in conn[:, :3]:
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            owner[(int(a), int(b))] = True
    out = []
    for a, b in seg:
        a, b = int(a), int(b)
        if (a, b) not in owner:
            a, b = b, a
        if mid:
            m = mid[(min(a, b), max(a, b))]
            out += [(a, m), (m, b)]
        else:
            out.append((a, b))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _loop(edges: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Order a closed chain of edges; orient it counter-clockwise (positive cavity area)."""
    nxt: dict[int, list[int]] = {}
    for a, b in edges:
        nxt.setdefault(int(a), []).append(int(b))
        nxt.setdefault(int(b), []).append(int(a))
    start = min(nxt)
    loop, prev, cur = [start], None, start
    while True:
        cand = [k for k in nxt[cur] if k != prev]
        step = cand[0] if prev is not None else min(cand)
        if step == start:
            break
        loop.append(step)
        prev, cur = cur, step
        if len(loop) > len(edges):
            raise RuntimeError("chamber boundary is not a simple closed loop")
    loop = np.array(loop, dtype=np.int64)
    if _polygon_area(nodes[loop]) < 0:
        loop = loop[::-1]
    return loop


def build_rectangle_mesh(length: float, height: float, target_nodes: int, min_angle: float = 30.0,
                         order: int = 1) -> Mesh:
    """A plain clamped strip, for verification against beam theory: no chambers, one material."""
    corners = np.array([(0.0, 0.0), (length, 0.0), (length, height), (0.0, height)])
    pslg = dict(vertices=corners, segments=np.array([(0, 1), (1, 2), (2, 3), (3, 0)]))
    switches = f"pq{min_angle:g}Q" + ("o2" if order == 2 else "")
    out = _triangulate_to_target(pslg, switches, length * height * order ** 2 / (2.0 * target_nodes), target_nodes, 1.2)
    nodes = np.asarray(out["vertices"], dtype=float)
    conn = np.asarray(out["triangles"], dtype=np.int64)
    if order == 2:
        conn = conn[:, [0, 1, 2, 5, 3, 4]]
    nodes, conn, _ = _renumber(nodes, conn, np.zeros((0, 2), np.int64))
    conn = _counter_clockwise(nodes, conn)
    clamped, tip = _end_faces(nodes, length)
    return Mesh(nodes, conn[:, :3].copy(), np.full(len(conn), SOFT), (), clamped, tip,
                dict(target_nodes=target_nodes, n_nodes=len(nodes), n_triangles=len(conn), order=order),
                elements=conn if order == 2 else None, boundary=np.zeros((0, 2), np.int64))
