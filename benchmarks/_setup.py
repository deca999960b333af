"""What every in-process benchmark does first: one thread for numba and BLAS (the figures are one
core's), and the checkout's packages ahead of any installed copy. ``import _setup`` before numpy;
a benchmark run as ``python benchmarks/NAME.py`` finds this module beside it."""
import os
import sys
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

ROOT = Path(__file__).resolve().parents[1]
"""The checkout."""
for _pkg in sorted((ROOT / "src").iterdir(), reverse=True):
    if (_pkg / "package.xml").is_file():
        sys.path.insert(0, str(_pkg))
