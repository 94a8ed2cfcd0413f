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

#: ``--jobs auto``: this many processes at most (a long segment runs in four parts at most,
#: and each worker holds a copy of the problem it works on) ...
AUTO_MAX_JOBS = 4
#: ... and one process for a program of one segment with fewer CL points than this: nothing
#: of it runs in parallel (its SLP sweep is too short for parts; the wound 1k path took 3.6 s
#: with one job and 3.75 s with two)
AUTO_MIN_POINTS = 2000


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_jobs(jobs, n_points: int, n_segments: int) -> int:
    """The number of processes for ``--jobs``: an integer as given; ``"auto"`` the usable
    cores, at most AUTO_MAX_JOBS, for a program of several cutting segments or of at least
    AUTO_MIN_POINTS points, and one process otherwise."""
    if jobs != "auto":
        return max(1, int(jobs))
    if n_segments < 2 and n_points < AUTO_MIN_POINTS:
        return 1
    return min(usable_cores(), AUTO_MAX_JOBS)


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
    (:func:`share`), and chunks of its simulation to measure (simulate.py, a few at most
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


#: where :class:`SharedSlots` keep their files: a memory file system (Linux)
SHARED_DIR = "/dev/shm"


class SharedSlots:
    """Files in a memory file system that hand a lent worker a task's large arrays by memory
    instead of through its pipe: a pipe moves a simulation chunk's 9 MB at a few hundred MB/s
    while both processes compute, and the worker waits for it (tens of ms a chunk). ``n``
    slots of ``nbytes`` each, reserved up front (posix_fallocate: a full file system fails
    here, not with a bus error later); none where there is no such file system or no room
    (:attr:`ready` False: the pipe then). A slot is written by this process, read by one task,
    and taken again once that task's result is back; the files go when the slots close."""

    def __init__(self, n: int, nbytes: int):
        import os
        import tempfile

        import numpy as np

        self.paths, self.maps, self.free = [], [], []
        self.nbytes = int(nbytes)
        self.usable = False  # (put_object's files too; none with n = 0 slots)
        try:
            st = os.statvfs(SHARED_DIR)
            if st.f_bavail * st.f_frsize < 4 * n * self.nbytes:
                return
            self.usable = True
            for _ in range(n):
                fd, path = tempfile.mkstemp(prefix="feedopt-", dir=SHARED_DIR)
                self.paths.append(path)
                try:
                    os.posix_fallocate(fd, 0, self.nbytes)
                finally:
                    os.close(fd)
                self.maps.append(np.memmap(path, dtype=np.uint8, mode="r+", shape=(self.nbytes,)))
                self.free.append(len(self.maps) - 1)
        except (OSError, ValueError, AttributeError):
            self.close()

    @property
    def ready(self) -> bool:
        return bool(self.maps)

    def put(self, arrays: tuple):
        """Copy the arrays into a free slot: (slot, descriptor for :func:`shared_arrays`), or
        None when every slot is taken or they do not fit."""
        import numpy as np

        sizes = [a.nbytes for a in arrays]
        if not self.free or sum(sizes) > self.nbytes:
            return None
        k = self.free.pop()
        layout, off = [], 0
        for a in arrays:
            view = np.ndarray(a.shape, dtype=a.dtype, buffer=self.maps[k], offset=off)
            np.copyto(view, a)
            layout.append((off, a.shape, a.dtype.str))
            off += a.nbytes
        return k, (self.paths[k], tuple(layout))

    def release(self, k: int) -> None:
        self.free.append(k)

    def put_object(self, obj):
        """``obj`` pickled into a file of its own, once, for every task that needs it (a
        segment's path: a pickle of 17 MB at 60k CL points, 29 ms to make for every chunk):
        a descriptor for :func:`shared_object`, or None."""
        import os
        import pickle
        import tempfile
        import uuid

        if not self.usable:
            return None
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            fd, path = tempfile.mkstemp(prefix="feedopt-", dir=SHARED_DIR)
        except OSError:
            return None
        self.paths.append(path)
        try:
            os.posix_fallocate(fd, 0, len(data))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
        except OSError:
            return None
        # (a token of its own: a later file may get the same name once this one is gone)
        return path, len(data), uuid.uuid4().hex

    def close(self) -> None:
        import os

        self.maps, self.free, self.usable = [], [], False
        for path in self.paths:
            try:
                os.unlink(path)
            except OSError:
                pass
        self.paths = []


class Shared:
    """An object that :func:`share`'s tasks all take: in this process the object itself; sent
    to a worker, only the descriptor of the file :meth:`SharedSlots.put_object` wrote it to
    (None: the object, pickled with each task), read there once (:func:`shared_object`)."""

    def __init__(self, obj, desc=None):
        self.obj, self.desc = obj, desc

    def __reduce__(self):
        return (Shared, (self.obj,)) if self.desc is None else (_shared_from, (self.desc,))


def _shared_from(desc) -> Shared:
    return Shared(shared_object(desc))


class sharing:
    """``with sharing(obj) as ref:`` a :class:`Shared` of ``obj`` for the tasks of the workers
    lent to this process: written to a file in /dev/shm (``ref.desc``) where there are lent
    workers and such a file system, else the object alone (``ref.desc`` None); with ``wanted``
    False never a file. The file goes at exit."""

    def __init__(self, obj, wanted: bool = True):
        self.obj, self.wanted, self.slots = obj, wanted, None

    def __enter__(self) -> Shared:
        obj, self.obj = self.obj, None
        if self.wanted and (lent() or (None, 0))[1] > 0:
            self.slots = SharedSlots(0, 0)
        return Shared(obj, self.slots.put_object(obj) if self.slots is not None else None)

    def __exit__(self, *exc):
        if self.slots is not None:
            self.slots.close()
        return False


#: the object :func:`shared_object` read last (a worker's tasks of one segment share it)
_SHARED_OBJECT: tuple = (None, None)


def shared_object(desc):
    """The object :meth:`SharedSlots.put_object` wrote, read once per worker and kept."""
    global _SHARED_OBJECT
    import pickle

    if _SHARED_OBJECT[0] != desc:
        with open(desc[0], "rb") as fh:
            _SHARED_OBJECT = (desc, pickle.loads(fh.read()))
    return _SHARED_OBJECT[1]


def shared_arrays(desc) -> tuple:
    """The arrays :meth:`SharedSlots.put` wrote, as read-only views of its file (in a worker)."""
    import numpy as np

    path, layout = desc
    mm = np.memmap(path, dtype=np.uint8, mode="r")
    return tuple(np.ndarray(shape, dtype=np.dtype(dt), buffer=mm, offset=off) for off, shape, dt in layout)
