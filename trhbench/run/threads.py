"""One case, one core: imported first in every worker process (and in the fork server), before
NumPy, so that its BLAS starts single-threaded. Threaded BLAS made 40-80-link chains 5-10x slower
on a 2-core machine, and parallel runs put cases side by side instead. A value already set wins."""
import os

ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

for _var in ONE_THREAD:
    os.environ.setdefault(_var, "1")
