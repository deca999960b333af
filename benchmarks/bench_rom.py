"""The reduced-order finger against its full model: accuracy and steps per second, one core.

    PYTHONPATH=src/finger_sim python benchmarks/bench_rom.py ROM.npz --set mesh_order=2 --set mesh_nodes=8000 ...

The --set values must be those the file was built with (finger_rom refuses any other model).
Prints the tip-angle difference on a validation history unlike the training ones (and, with
--pi-history, on the shipped PI's commands tracking `test` on the default plant), the static
angles at p_max/4, p_max/2 and p_max (the reduced model run to rest, the full model's
equilibrium), and the steps per second of both.
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
from pathlib import Path  # noqa: E402

import yaml  # noqa: E402


from finger_sim import FingerConfig, FingerModel, FingerSim  # noqa: E402
from finger_sim.rom import compare, load_rom, validation_history  # noqa: E402


def settle(model, p, steps=60):
    """The tip angle after stepping at p until the step changes it by under 1e-7 rad."""
    sim = FingerSim(model=model)
    last = None
    for _ in range(steps * 10):
        theta = sim.step(p).observation.tip_angle
        if last is not None and abs(theta - last) < 1e-7:
            break
        last = theta
    return theta


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rom", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--pi-history", action="store_true",
                    help="also the shipped PI's commands on `test`, run on the default plant (the shipped model)")
    a = ap.parse_args()
    changes = {}
    for item in a.set:
        key, _, value = item.partition("=")
        changes[key] = yaml.safe_load(value)
    cfg = FingerConfig().replace(**changes)
    full = FingerModel(cfg)
    rom = load_rom(a.rom, full)
    p_max = cfg.limits.p_max
    print(f"machine: {platform.processor() or platform.machine()}, 1 thread; full model {full.mesh.n_nodes} nodes, "
          f"order {cfg.mesh_order}, contact {'on' if cfg.contact.enabled else 'off'}, {cfg.solver.scheme} x "
          f"{cfg.solver.substeps}; reduced: {rom.modes} modes, {len(rom.w)} cubature points")
    check = compare(full, rom, validation_history(p_max, cfg.solver.dt, a.steps))
    print(f"\nvalidation history ({a.steps} steps): mean |dtheta| {check['mean_deg']:.3f} deg, max {check['max_deg']:.3f} "
          f"deg (range {check['range_deg']:.1f} deg)")
    print(f"steps/s: reduced {check['rom_steps_per_s']:.0f}, full {check['full_steps_per_s']:.1f}")
    if a.pi_history:
        from bench_default import pi_on_test  # the shipped PI's commands on `test` (the default plant's)

        commands, _ = pi_on_test(a.steps)
        held = compare(full, rom, commands)
        print(f"the PI's commands on `test` ({a.steps} steps, a closed-loop history the model was not built on): "
              f"mean |dtheta| {held['mean_deg']:.3f} deg, max {held['max_deg']:.3f} deg (range {held['range_deg']:.1f} deg)")
    print("\n| p [kPa] | θ full, static [deg] | θ reduced, at rest [deg] | difference |\n|---:|---:|---:|---:|")
    s = full.initial_state()
    for p in (p_max / 4, p_max / 2, p_max):
        s = full.equilibrium(s, p)
        t_full = full.observe(s).tip_angle
        t_rom = settle(rom, p)
        print(f"| {p / 1e3:g} | {math.degrees(t_full):.3f} | {math.degrees(t_rom):.3f} | {(t_rom / t_full - 1) * 100:+.2f} % |")


if __name__ == "__main__":
    main()
