"""FMC-DQN's Q-network and action set, compared on the test trajectory as they train.

Trains SB3's DQN on the FMC's error memory (trainer.rl's settings, seed given) and, every
--every samples, runs the greedy policy in process on the test trajectory (never used to select
anything: this script only reports). How docs/training.md's FMC-DQN figures were measured:

    .venv/bin/python scripts/fmc_dqn_variants.py --hidden 0            # one linear score per increment
    .venv/bin/python scripts/fmc_dqn_variants.py --hidden 64           # a sigmoid hidden layer
    .venv/bin/python scripts/fmc_dqn_variants.py --hidden 64 --increments 8000 2000 500 100
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hidden", type=int, default=64, help="sigmoid hidden units (0: none)")
    ap.add_argument("--increments", type=float, nargs="+", default=[8000, 3000, 1000, 300, 100],
                    help="the positive increments [Pa]; F is them, their negatives and 0")
    ap.add_argument("--samples", type=int, default=24000)
    ap.add_argument("--every", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import torch

    from finger_sim import FingerSim
    from finger_sim.reference import test_trajectory
    from trainer.objective import errors_deg
    from trainer.rl import Settings, make_env, make_model

    torch.set_num_threads(1)
    positive = sorted(abs(f) for f in args.increments)
    increments = tuple([-f for f in reversed(positive)] + [0.0] + positive)
    settings = Settings(kind="fmc", algorithm="dqn", increments=increments, seed=args.seed, hyperparameters=dict(
        policy_kwargs=dict(net_arch=[args.hidden] if args.hidden else [], activation_fn="sigmoid")))
    env = make_env(settings)
    model = make_model(settings, env)

    class Greedy:  # the policy as a controller core: its memory is the error memory and the pressure
        def initial_state(self):
            return np.zeros(settings.memory_units + 1), 0.0

        def act(self, memory, theta, preview):
            errors, u = memory
            errors = np.roll(errors, 1)
            errors[0] = theta - preview[0]
            obs = (np.clip(errors, -math.pi, math.pi) / env.error_unit).astype(np.float32)
            action, _ = model.predict(obs, deterministic=True)
            u = min(max(u + increments[int(action)], 0.0), env.p_max)
            return u, (errors, u)

    config = env.backend.sim.model.config
    sim, test = FingerSim(config), test_trajectory()
    steps = int(round(test.duration / config.solver.dt)) + 1
    t0 = time.perf_counter()
    print(f"hidden {args.hidden}, F = {[f / 1e3 for f in increments]} kPa, seed {args.seed}")
    for done in range(args.every, args.samples + 1, args.every):
        model.learn(args.every, reset_num_timesteps=False)
        error = errors_deg(Greedy(), [test], config, sim, steps=steps)[0]
        print(f"{done} samples: test trajectory {error:.4f} deg ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
