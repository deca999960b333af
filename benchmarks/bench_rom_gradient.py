"""The tracking gradient on the default plant (its reduced model) against central differences of
the cost, with fixed and with error-controlled substeps, and what one gradient costs.

Error control differentiates with the accepted substep lengths held fixed; a difference of the
cost also sees them move with the command. This prints how far the two are apart, step by step.

    PYTHONPATH=src/finger_sim:src/finger_common python benchmarks/bench_rom_gradient.py
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


from finger_sim import FingerConfig, FingerSim  # noqa: E402
from finger_sim.sensitivity import tracking_cost_and_gradient  # noqa: E402

TIGHT = {"solver.newton_rtol": 1e-12, "solver.newton_atol": 1e-12, "solver.max_iterations": 60}
COMMANDS = 5e3 + 3e3 * np.sin(np.arange(6) * 0.9)  # [Pa], the commands of test_rom_sensitivity.py
STEP = 0.05  # [Pa] the command change of the differences
REFERENCE = np.radians(np.linspace(10.0, 40.0, 6))


def main():
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    for label, tolerance in (("fixed, SDIRK2 × 2", 0.0), ("error control, 1e-3 rad", 1e-3)):
        model = FingerSim(FingerConfig().replace(**TIGHT, **{"solver.tolerance": tolerance})).model
        t0 = time.perf_counter()
        _, grad = tracking_cost_and_gradient(model, model.initial_state(), COMMANDS, REFERENCE)
        seconds = time.perf_counter() - t0
        state, substeps = model.initial_state(), []
        for u in COMMANDS:
            r = model.step(state, u)
            substeps.append(f"{r.substeps}+{r.refinements}")
            state = r.state
        print(f"{label}: cost and gradient of {len(COMMANDS)} steps in {seconds:.2f} s; "
              f"substeps accepted+rejected per step: {' '.join(substeps)}")
        for k in range(len(COMMANDS)):
            e = np.zeros(len(COMMANDS))
            e[k] = STEP
            cp = tracking_cost_and_gradient(model, model.initial_state(), COMMANDS + e, REFERENCE)[0]
            cm = tracking_cost_and_gradient(model, model.initial_state(), COMMANDS - e, REFERENCE)[0]
            fd = (cp - cm) / (2 * STEP)
            print(f"  step {k}: gradient {grad[k]:+.6e}, difference of the cost {fd:+.6e}, "
                  f"apart {100 * (grad[k] / fd - 1):+.2f} %", flush=True)


if __name__ == "__main__":
    main()
