"""The worker processes of ``run --jobs`` and ``batch``, with nothing but the standard library:
``run`` starts them before it imports numpy and scipy, so the workers import feedopt meanwhile.
"""
from __future__ import annotations


def worker_env(jobs: int) -> None:
    """One BLAS thread per worker process when there are several: the workers already fill the
    cores, and BLAS threads on top of them only contend (a worker reads this when it starts)."""
    import os

    if jobs > 1:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")


#: what the workers of ``run --jobs`` import while they wait for their first segment
SCHEDULING = ("feedopt.scheduling",)


def start_workers(jobs: int, preload: tuple[str, ...] = SCHEDULING):
    """The worker processes of ``--jobs`` (``jobs - 1`` of them; None for one job), started now:
    each imports the modules ``preload`` names while this process goes on (reads and fits the
    toolpath, or, from the command line, imports feedopt itself first)."""
    if jobs <= 1:
        return None
    import concurrent.futures as cf
    import multiprocessing

    worker_env(jobs)
    pool = cf.ProcessPoolExecutor(max_workers=jobs - 1, mp_context=multiprocessing.get_context("spawn"))
    for _ in range(jobs - 1):
        pool.submit(_ready, preload)  # (a pool starts its processes at its first task)
    return pool


def stop_workers(pool, now: bool = False) -> None:
    """Shut the workers down; ``now`` (a run that failed or was interrupted) also ends those
    still importing or working, instead of letting the exit wait for them."""
    if pool is None:
        return
    if now:
        terminate = getattr(pool, "terminate_workers", None)  # (Python 3.14)
        if terminate is not None:
            terminate()
        else:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _ready(modules: tuple[str, ...]) -> None:
    """A worker's first task: importing what its tasks will need."""
    import importlib

    for name in modules:
        importlib.import_module(name)


#: the idle workers this process lends to the segment it runs itself (:func:`lend`)
_LENT = None


class lend:
    """``with lend(pool, workers):`` the segment this process runs may hand work to
    ``workers`` of ``pool``'s processes, which are idle: parts of its SLP sweep (slp.py) and
    pieces of its check between grid points (refine.py), one at a time to each
    (:func:`share`), and chunks of its simulation to measure (simulate.py, two at most
    waiting); no lending with 0 or no pool."""

    def __init__(self, pool, workers: int):
        self.lent = (pool, int(workers)) if pool is not None and workers > 0 else None

    def __enter__(self):
        global _LENT
        self._before, _LENT = _LENT, self.lent
        return self.lent

    def __exit__(self, *exc):
        global _LENT
        _LENT = self._before
        return False


def lent():
    """``(pool, workers)`` lent to this process's segment, or None."""
    return _LENT


def share(fn, n_tasks: int, args) -> list:
    """``fn(*args(k))`` for k = 0..n_tasks-1, in order, the idle workers lent to this process
    (:func:`lent`) taking some: this process runs them from the first on, and a thread per
    worker hands its worker one at a time from the last on (``args(k)`` is made when task k
    is taken). What a task returns does not depend on which process ran it."""
    import threading

    pool, n_workers = lent() or (None, 0)
    if n_workers < 1 or n_tasks < 2:
        return [fn(*args(k)) for k in range(n_tasks)]
    out: list = [None] * n_tasks
    todo = list(range(n_tasks))
    lock = threading.Lock()
    failed: list = []

    def take(first: bool):
        with lock:
            return (todo.pop(0) if first else todo.pop()) if todo else None

    def feed():
        try:
            while (k := take(False)) is not None:
                out[k] = pool.submit(fn, *args(k)).result()
        except BaseException as exc:  # (raised again by this process)
            failed.append(exc)

    feeders = [threading.Thread(target=feed, daemon=True) for _ in range(min(n_workers, n_tasks - 1))]
    for th in feeders:
        th.start()
    try:
        while (k := take(True)) is not None:
            out[k] = fn(*args(k))
        for th in feeders:
            th.join()
    finally:
        with lock:
            todo.clear()  # (an interrupt: the feeders hand out no more)
    if failed:
        raise failed[0]
    return out
