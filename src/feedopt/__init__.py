"""feedopt: feed-rate optimisation of 5-axis toolpaths under drive and contour-error limits.

Library first; the ``feedopt`` command is a thin layer over :mod:`feedopt.pipeline`.
"""
import os as _os

__version__ = "0.1.0"

# One BLAS thread unless the environment says otherwise (effective when feedopt is imported
# before numpy, as the command is): the optimizer's and the simulation's matrices are small, so
# more threads only spin (the same wall time at half the CPU, measured), and a threaded BLAS
# rounds differently from the one-thread BLAS of `--jobs` workers, which would move the last
# digits of the verified figures with the number of jobs.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
del _var
