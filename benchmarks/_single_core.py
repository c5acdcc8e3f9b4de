"""Pin BLAS and OpenMP to one thread before numpy loads: the benchmarks are per core."""

import os

for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(variable, "1")
