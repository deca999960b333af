"""The plant's speed where a study spends it: a PI's closed loop on the six validation references
of the training family (ramped in from rest, 400 steps each), as the PI's grid, the direct FMC and
every RL validation run them; one core. Each reference's steps/s, Newton iterations, accepted and
rejected substeps a step, beside the same PI on `test`.

    PYTHONPATH=src/finger_sim:src/finger_common:src/fmc_controller:src/trainer python benchmarks/bench_family.py \
        [--gains 2000 640000] [--plant physical]
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

from finger_sim import FingerSim  # noqa: E402
from finger_sim.config import plant_config  # noqa: E402
from finger_sim.reference import random_training, trajectory_from_spec  # noqa: E402
from fmc_controller.fmc import pi_controller  # noqa: E402
from trainer.envs import blend_in  # noqa: E402
from trainer.objective import STEPS, VALIDATION_SEEDS  # noqa: E402


def run(sim, controller, reference, steps):
    """(steps/s, iterations/step, substeps/step, rejected/step) of one closed loop from rest."""
    dt = sim.model.config.solver.dt
    sim.reset()
    memory, theta = controller.initial_state(), sim.observe().tip_angle
    iterations = substeps = rejected = 0
    t0 = time.perf_counter()
    for k in range(steps):
        u, memory = controller.act(memory, theta, [float(reference(k * dt)), float(reference((k + 1) * dt))])
        r = sim.step(u)
        theta = r.observation.tip_angle
        iterations += r.newton_iterations
        substeps += r.substeps
        rejected += r.refinements
    seconds = time.perf_counter() - t0
    return steps / seconds, iterations / steps, substeps / steps, rejected / steps, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=float, nargs=2, default=(2000.0, 640000.0), metavar=("KP", "KI"),
                    help="the PI's kp [Pa/rad] and ki [Pa/(rad s)] (default: the shipped pi_controller.yaml's)")
    ap.add_argument("--plant", choices=("physical", "linear"), default="physical")
    a = ap.parse_args()
    sim = FingerSim(plant_config(a.plant))
    c = sim.model.config
    controller = pi_controller(*a.gains, c.solver.dt, c.limits.p_max)
    print(f"machine: {platform.processor() or platform.machine()}, 1 thread; {sim.model.description}; "
          f"PI kp {a.gains[0]:g}, ki {a.gains[1]:g}")
    sim.step(0.0)  # compile and warm up
    rest = sim.observe().tip_angle
    print("\n| reference | steps/s | Newton it./step | substeps/step | rejected/step |")
    print("|---|---:|---:|---:|---:|")
    total_steps = total_seconds = 0.0
    for seed in VALIDATION_SEEDS:
        reference = blend_in(random_training(seed, duration=STEPS * c.solver.dt), rest)
        rate, its, subs, rej, seconds = run(sim, controller, reference, STEPS)
        total_steps, total_seconds = total_steps + STEPS, total_seconds + seconds
        print(f"| validation {seed} | {rate:.0f} | {its:.1f} | {subs:.2f} | {rej:.2f} |", flush=True)
    print(f"| the six together | {total_steps / total_seconds:.0f} | | | |")
    test = trajectory_from_spec("test")
    rate, its, subs, rej, _ = run(sim, controller, test, int(round(test.duration / c.solver.dt)) + 1)
    print(f"| `test` | {rate:.0f} | {its:.1f} | {subs:.2f} | {rej:.2f} |")


if __name__ == "__main__":
    main()
