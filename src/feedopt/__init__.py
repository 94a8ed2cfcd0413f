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


def _keep_heap() -> None:
    """glibc: arrays up to 32 MB from the heap, the heap trimmed only past 32 MB free, and one
    arena for every thread.

    By default glibc maps every large array afresh and hands it back when freed, adjusting
    the threshold as it goes; the optimizer's and the simulation's temporaries of a few
    megabytes each were then page-faulted in anew at every window (the 8k-point path's four
    SLP parts in one process: 20.1 and 22.6 s, 1.8 and 2.1 s of it system time, against 16.5
    and 15.2 s with 0.1 and 0.2 s; the 60k-point run's peak RSS 951 against 934 MiB).
    Both thresholds together: either alone turns the adjustment off and is slower than neither.
    ``FEEDOPT_MALLOC=default`` leaves glibc as it is; elsewhere than glibc this does nothing.
    """
    if _os.environ.get("FEEDOPT_MALLOC") == "default":
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 << 20)   # M_MMAP_THRESHOLD
        libc.mallopt(-1, 32 << 20)   # M_TRIM_THRESHOLD
        # one arena: the threads that hand parts and chunks to --jobs workers (and pickle
        # them) would each get an arena of their own, and memory freed in one is not reused
        # by another (the 60k-point path with two jobs: 1,028 MiB at peak, 956 in one arena)
        libc.mallopt(-8, 1)          # M_ARENA_MAX
    except (OSError, AttributeError):
        pass


_keep_heap()
