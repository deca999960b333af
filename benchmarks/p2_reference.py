"""Converged-reference study of the finger's static tip angle with quadratic triangles.

    .venv/bin/python benchmarks/p2_reference.py                      # corner study (default)
    .venv/bin/python benchmarks/p2_reference.py --study selfsimilar  # h0 and h_c refined together
    .venv/bin/python benchmarks/p2_reference.py --study nodes        # 4k, 8k, 16k, 32k nodes, power grading
    .venv/bin/python benchmarks/p2_reference.py --study nodes --family uniform
    .venv/bin/python benchmarks/p2_reference.py --study nodes --nodes 2000,4000,8000 --json /tmp/p2.json

Neo-Hookean law, project defaults (E = 0.55 MPa, nu = 0.45; limiting layer 30 x stiffer,
nu = 0.3; depth 0.02 m), clamped base, follower chamber pressure on the curved (quadratic)
chamber walls, NO contact. Each mesh: static equilibrium by load continuation to 25 kPa in
1.25 kPa steps (``SkfemP2Finger.static_angle``, Newton to ||r|| <= 1e-10 ||f_p|| or the
round-off floor), theta recorded at 5, 12.5 and 25 kPa on the way.

Run times on this project's 2-core machine, 2 processes, shared with other sessions (load 2-5):
corner 754 s wall (684 s CPU; its finest mesh, 41k nodes, takes most), selfsimilar 253 s,
nodes 320 s.

Studies
    corner (default): the far field fixed (uniform area bound a0 = 1e-6 m^2, element size
    h0 = 1.52 mm, 4.4k nodes) and the 44 corners refined geometrically (``grading="geometric"``:
    h = h0 d / R within R = 2 mm of the nearest corner) down to a corner element size h_c =
    100, 30 and 10 um. The error of theta on these meshes is dominated by the corners (the
    compressive slit-bottom corners above all), so it is extrapolated in h_c.
    selfsimilar: the geometric grading with h0 and h_c refined together (h_c = h0 / 15.2;
    h0 = 2.15, 1.52, 1.07 mm; 14k, 20k, 30k nodes), extrapolated in h0: checks that the far
    field and the corner zones' intermediate elements, fixed in the corner study, add little.
    nodes: a node-count sequence (~4k, 8k, 16k, 32k); ``--family graded`` (Babuska-type
    ``grading="power"``, h = h0 (d / R)^0.75) or ``--family uniform``; extrapolated in
    h = N^(-1/2).

Richardson extrapolation over the last three meshes with theta(s) = theta_inf + C s^q (s = h_c
or N^-1/2): the observed order q solves (theta1 - theta2) / (theta2 - theta3) =
(s1^q - s2^q) / (s2^q - s3^q) (unequal refinement ratios), then
theta_inf = theta3 - (theta2 - theta3) s3^q / (s2^q - s3^q). The error estimate printed with
theta_inf is |theta_inf - theta3|, the finest mesh's estimated error; no q in (0.05, 12) or
differences of opposite sign print "not asymptotic".
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np
from scipy.optimize import brentq

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from skfem_p2 import GRADINGS, SkfemP2Finger, p2_finger_mesh  # noqa: E402

PRESSURES = (5000.0, 12500.0, 25000.0)
CORNER_A0 = 1.0e-6
"""Far-field area bound of the corner study [m^2] (h0 = sqrt(4 a0 / sqrt 3) = 1.52 mm)."""
CORNER_SIZES = (None, 1.0e-4, 3.0e-5, 1.0e-5)
"""Corner element sizes h_c [m] of the corner study (None: the far-field mesh, not graded)."""
SELF_SIMILAR_A0 = (2.0e-6, 1.0e-6, 5.0e-7)
"""Far-field area bounds of the self-similar study (h0 = 2.15, 1.52, 1.07 mm)."""


def _h0(a0):
    """Element size [m] of an equilateral triangle of area a0."""
    return math.sqrt(4.0 * a0 / math.sqrt(3.0))


SELF_SIMILAR_FLOOR = 1.0e-4 / _h0(CORNER_A0)
"""h_c / h0 of the self-similar study (1/15.2: h_c = 100 um at h0 = 1.52 mm)."""


def richardson(s, th):
    """(q, theta_inf) from three (parameter, value) pairs, theta = theta_inf + C s^q; None when
    the differences change sign (not asymptotic) or no order in (0.05, 12) fits."""
    s = np.asarray(s, float)
    t1, t2, t3 = th
    d12, d23 = t1 - t2, t2 - t3
    if d12 == 0 or d23 == 0 or d12 * d23 < 0:
        return None

    def f(q):
        return (s[0] ** q - s[1] ** q) / (s[1] ** q - s[2] ** q) - d12 / d23

    lo, hi = 0.05, 12.0
    if f(lo) * f(hi) > 0:
        return None
    q = brentq(f, lo, hi, xtol=1e-12)
    return q, t3 - d23 * s[2] ** q / (s[1] ** q - s[2] ** q)


def solve_mesh(spec, dp, intorder):
    """Mesh (spec: dict of p2_finger_mesh arguments), solve to 25 kPa recording PRESSURES."""
    t0 = time.perf_counter()
    kwargs = dict(spec)
    label = kwargs.pop("label")
    mesh = p2_finger_mesh(**kwargs)
    finger = SkfemP2Finger.from_mesh(mesh, intorder=intorder)
    t_mesh = time.perf_counter() - t0
    finger.static_angle(max(PRESSURES), dp=dp, record=PRESSURES)
    hist = {q: (th, mj, its, rel) for q, th, mj, its, rel in finger.history}
    return dict(label=label, spec=spec, nodes=mesh.n_nodes, triangles=len(mesh.tri6), dofs=finger.n_dofs,
                h_min=mesh.info["h_min"], h_max=mesh.info["h_max"],
                theta_deg={f"{q / 1e3:g}": math.degrees(hist[q][0]) for q in PRESSURES},
                min_J={f"{q / 1e3:g}": hist[q][1] for q in PRESSURES},
                max_rel_residual=max(v[3] for v in hist.values()),
                newton=finger.iterations, seconds=time.perf_counter() - t0, mesh_seconds=t_mesh)


def _progress(row):
    print(f"#   {row['label']}: {row['nodes']} nodes, " + ", ".join(f"{k} kPa {v:.4f} deg" for k, v in row["theta_deg"].items())
          + f"; {row['newton']} Newton iterations, {row['seconds']:.1f} s", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", choices=("corner", "selfsimilar", "nodes"), default="corner")
    ap.add_argument("--family", choices=("graded", "uniform"), default="graded", help="nodes study: mesh family")
    ap.add_argument("--grading", choices=tuple(GRADINGS), default="power", help="nodes study: grading law")
    ap.add_argument("--nodes", default="4000,8000,16000,32000", help="nodes study: target node counts (all P2 nodes)")
    ap.add_argument("--dp", type=float, default=1250.0, help="continuation step [Pa]")
    ap.add_argument("--intorder", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2, help="meshes solved at once (processes)")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    args = ap.parse_args(argv)
    if args.study == "selfsimilar":
        specs = [dict(label=f"h0 = {_h0(a0) * 1e3:.2f} mm, h_c = {_h0(a0) * SELF_SIMILAR_FLOOR * 1e6:.1f} um",
                      target_nodes=0, a0=a0, graded=True, grading="geometric", floor=SELF_SIMILAR_FLOOR)
                 for a0 in SELF_SIMILAR_A0]
        params = [_h0(a0) for a0 in SELF_SIMILAR_A0]
        what = (f"self-similar study: geometric grading "
                f"{ {k: v for k, v in GRADINGS['geometric'].items() if k != 'floor'} } with floor h_c / h0 = "
                f"{SELF_SIMILAR_FLOOR:.4f}")
    elif args.study == "corner":
        h0 = _h0(CORNER_A0)
        specs = [dict(label="far field only" if hc is None else f"h_c = {hc * 1e6:g} um", target_nodes=0,
                      a0=CORNER_A0, graded=hc is not None,
                      **({} if hc is None else dict(grading="geometric", floor=hc / h0))) for hc in CORNER_SIZES]
        params = list(CORNER_SIZES)
        what = (f"corner study: far field a0 = {CORNER_A0:g} m^2 (h0 = {h0 * 1e3:.2f} mm), geometric grading "
                f"{ {k: v for k, v in GRADINGS['geometric'].items() if k != 'floor'} } to corner size h_c")
    else:
        targets = [int(s) for s in args.nodes.split(",")]
        graded = args.family == "graded"
        specs = [dict(label=f"target {n}", target_nodes=n, graded=graded,
                      **(dict(grading=args.grading) if graded else {})) for n in targets]
        params = None
        what = f"node study: {args.family} meshes" + (f" ({args.grading}: {GRADINGS[args.grading]})" if graded else "")
    print(f"# P2 (ElementVector(ElementTriP2()), intorder {args.intorder}) Neo-Hookean static tip angle, no contact, "
          f"{what}; continuation step {args.dp / 1e3:g} kPa; {args.jobs} process(es)", flush=True)

    t_all = time.perf_counter()
    rows = [None] * len(specs)
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            # the finest first, so that it does not start last
            futures = {pool.submit(solve_mesh, specs[i], args.dp, args.intorder): i for i in reversed(range(len(specs)))}
            for fut in as_completed(futures):
                rows[futures[fut]] = fut.result()
                _progress(rows[futures[fut]])
    else:
        for i, spec in enumerate(specs):
            rows[i] = solve_mesh(spec, args.dp, args.intorder)
            _progress(rows[i])
    total = time.perf_counter() - t_all

    keys = [f"{q / 1e3:g}" for q in PRESSURES]
    print()
    print("| mesh | nodes | triangles | h min [mm] | h max [mm] | " + " | ".join(f"θ {k} kPa [deg]" for k in keys)
          + " | min J 5 / 12.5 / 25 kPa | Newton its | time [s] |")
    print("|---|---:|---:|---:|---:|" + "---:|" * len(keys) + "---:|---:|---:|")
    for r in rows:
        print(f"| {r['label']} | {r['nodes']} | {r['triangles']} | {r['h_min'] * 1e3:.4f} | {r['h_max'] * 1e3:.3f} | "
              + " | ".join(f"{r['theta_deg'][k]:.4f}" for k in keys)
              + " | " + " / ".join(f"{r['min_J'][k]:.3f}" for k in keys)
              + f" | {r['newton']} | {r['seconds']:.1f} |")
    if len(rows) >= 3:
        if params is None:
            s = [r["nodes"] ** -0.5 for r in rows]
            pname = "h = N^-1/2 (q/2 per doubling of N)"
        else:
            s = params
            pname = "the corner element size h_c" if args.study == "corner" else "the far-field size h0"
        print()
        print(f"Richardson extrapolation over the last three meshes, order q in {pname}:")
        print()
        print("| p [kPa] | order q | θ∞ [deg] | ± = abs(θ∞ − θ finest) | θ∞ from the three before [deg] |")
        print("|---:|---:|---:|---:|---:|")
        for k in keys:
            th = [r["theta_deg"][k] for r in rows]
            ex = richardson(s[-3:], th[-3:])
            prev = None
            if len(rows) >= 4 and all(v is not None for v in s[-4:-1]):
                prev = richardson(s[-4:-1], th[-4:-1])
            prev_s = f"{prev[1]:.3f} (q = {prev[0]:.2f})" if prev else "–"
            if ex is None:
                print(f"| {k} | not asymptotic | – | – | {prev_s} |")
            else:
                q, lim = ex
                print(f"| {k} | {q:.2f} | {lim:.3f} | {abs(lim - th[-1]):.3f} | {prev_s} |")
    print()
    print(f"total {total:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(args=vars(args), rows=rows, seconds=total), fh, indent=1,
                      default=lambda o: o.item() if hasattr(o, "item") else str(o))


if __name__ == "__main__":
    main()
