"""python -m mvm_lab.race_plan: one core (BLAS / OpenMP threads set before numpy loads)."""

import os
import sys

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

from .cli import main  # noqa: E402  (after the thread settings)

sys.exit(main())
