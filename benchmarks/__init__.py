"""Solver and closed-loop benchmarks, run on demand (``python -m benchmarks.<name>``).

The references run single-threaded (Gurobi ``Threads = 1``, CPLEX ``threads = 1``, SCIP):
for the same footing our solver's BLAS is limited to one thread here, before numpy loads
(multi-threaded BLAS on a loaded two-core machine also makes small dense solves erratic).
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
