"""One BLAS thread per process, set before numpy loads its BLAS (and scipy its own).

The filter's matrices are at most (3 + 2M)^2, where a second BLAS thread only spins against
the other processes (``--jobs``) for the same cores. Measured (numpy engine, single-goal,
N = 50, M = 5, CPU per episode, 2 cores shared with two busy processes): M-first 0.142 s with
the default threads and 0.044 s with one; evict-behind 0.993 s against 0.071 s. A user's own
setting of these variables wins. Imported first by :mod:`lmsel.cli`.
"""

import os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
