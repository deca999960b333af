"""The full model's static tip angle with wall contact against hard contact: each figure's mesh
error and contact stand-off apart, so that no agreement rests on two errors cancelling.

For each mesh the static angles at 2.5, 5 and 10 kPa with the barrier's activation distance d-hat
at 0.02, 0.01 and 0.005 mm; the barrier's stand-off (and the extra bending it causes) falls
linearly with d-hat, so two of them extrapolate to d-hat -> 0, hard contact on that mesh. Across
meshes, Richardson's extrapolation of those gives the converged hard-contact limit; both stand
beside the independent hard-contact figures of issue 25 (21.1, 46.5, 97.8 deg: corner-graded
meshes up to 22k nodes, their own energy, contact and Newton).

    python benchmarks/contact_limit.py [--meshes 4000 8000 16000] [--dhat-mm 0.02 0.01 0.005]

(one d-hat: the angles alone, e.g. ``--meshes 32000 --dhat-mm 0.02``, about 10 minutes.)
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first)

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from finger_sim.characterize import richardson, static_angles  # noqa: E402
from finger_sim.config import FingerConfig  # noqa: E402

PRESSURES = (2.5e3, 5e3, 10e3)
HARD_CONTACT = (21.1, 46.5, 97.8)
"""[deg] the independent hard-contact solve's static angles at PRESSURES (issue 25: +-0.05, 0.35, 0.15)."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=int, nargs="+", default=[4000, 8000, 16000], help="mesh_nodes targets")
    ap.add_argument("--dhat-mm", type=float, nargs="+", default=[0.02, 0.01, 0.005],
                    help="activation distances [mm], the default's first")
    args = ap.parse_args(argv)
    dhats = sorted(args.dhat_mm, reverse=True)
    print("| nodes | d-hat [mm] | " + " | ".join(f"θ({p / 1e3:g} kPa)" for p in PRESSURES)
          + " | smallest gap [mm] | time [s] |")
    print("|---:|---:|" + "---:|" * len(PRESSURES) + "---:|---:|")
    hard, sizes = [], []
    for n in args.meshes:
        rows = []
        for dh in dhats:
            cfg = FingerConfig().replace(**{"rom_file": "", "mesh_nodes": n, "contact.activation_distance": dh * 1e-3})
            nodes, angles, gap, seconds = static_angles(cfg, PRESSURES)
            rows.append(np.degrees(angles))
            print(f"| {nodes} | {dh:g} | " + " | ".join(f"{a:.3f}" for a in rows[-1])
                  + f" | {gap * 1e3:.4f} | {seconds:.0f} |", flush=True)
        if len(dhats) < 2:
            continue
        # linear in d-hat: the last two extrapolate to 0
        (d1, t1), (d2, t2) = (dhats[-2], rows[-2]), (dhats[-1], rows[-1])
        limit = t2 - (t1 - t2) * d2 / (d1 - d2)
        stand_off = rows[0] - limit
        hard.append(limit)
        sizes.append(1.0 / np.sqrt(nodes))
        print(f"| {nodes} | → 0 (hard) | " + " | ".join(f"{a:.3f}" for a in limit) + " | | |")
        print(f"| {nodes} | stand-off of {dhats[0]:g} | "
              + " | ".join(f"{s:+.3f}° ({100 * s / L:+.2f} %)" for s, L in zip(stand_off, limit)) + " | | |", flush=True)
    print()
    print("| | " + " | ".join(f"θ({p / 1e3:g} kPa)" for p in PRESSURES) + " |")
    print("|---|" + "---:|" * len(PRESSURES))
    print("| independent hard contact (issue 25) | " + " | ".join(f"{a:.1f}" for a in HARD_CONTACT) + " |")
    if len(hard) >= 3:
        lims = [richardson(sizes[-3:], [h[k] for h in hard[-3:]]) for k in range(len(PRESSURES))]
        print("| Richardson of the hard limits (3 finest meshes) | "
              + " | ".join(f"{L:.2f} ± {e:.2f} (q {q:.1f})" for L, q, e in lims) + " |")
    for n, h in zip(args.meshes, hard):
        print(f"| mesh {n}, hard limit, against the independent figure (mesh error) | "
              + " | ".join(f"{100 * (a / b - 1):+.2f} %" for a, b in zip(h, HARD_CONTACT)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
