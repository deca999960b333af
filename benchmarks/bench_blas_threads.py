"""Why a reduced step runs BLAS on one thread: the default plant's step with OpenBLAS's two
threads against one, on this 2-core machine (a step from rest to 10 kPa, and a steady step at 9 kPa).

    .venv/bin/python benchmarks/bench_blas_threads.py
"""
import argparse
import sys
import time
from pathlib import Path

for _pkg in ("finger_sim", "finger_common"):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / _pkg))

from threadpoolctl import threadpool_limits  # noqa: E402

from finger_sim import FingerConfig, FingerSim  # noqa: E402


def measure(model):
    """(seconds of a step from rest to 10 kPa, mean seconds of a steady step at 9 kPa)."""
    t0 = time.perf_counter()
    state = model._step(model.initial_state(), 10e3).state  # _step: without step()'s one-thread limit
    jump = time.perf_counter() - t0
    for _ in range(20):
        state = model._step(state, 9e3).state
    t0 = time.perf_counter()
    for _ in range(20):
        state = model._step(state, 9e3).state
    return jump, (time.perf_counter() - t0) / 20


def main():
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()  # --help, not the 100 s benchmark
    model = FingerSim(FingerConfig()).model
    measure(model)  # compile
    for threads in (2, 1):
        with threadpool_limits(limits=threads, user_api="blas"):
            measure(model)
            jump, steady = measure(model)
        print(f"BLAS threads {threads}: step from rest to 10 kPa {jump * 1e3:.0f} ms, "
              f"steady step at 9 kPa {steady * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
