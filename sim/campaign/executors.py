"""Where a campaign's tasks run: a process pool of one lane per worker, or a Dask cluster.

Both give the `concurrent.futures` interface; `map_chunks` hands a worker its
next task when it has room, keeping the runs of one instance on the worker
that holds its shared parts (`sim/campaign/reuse.py`). Pool workers pin
their threads to 1, ignore SIGINT, load the numba kernels before their first
task and end with the campaign process however it ends (docs/campaigns.md).
"""
from __future__ import annotations

import os
import signal
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterator

from sim.campaign.errors import CampaignError, ChunkStopped, ExecutorLost

# Threads each worker may use: one run per core is the parallelism.
PINNED_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                      "NUMBA_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")
MAX_POOL_RESTARTS = 3
# A pool worker notices its parent's death within PARENT_POLL_S (at once on Linux, by PR_SET_PDEATHSIG), then
# has ORPHAN_GRACE_S to close a run folder it records before it exits.
PARENT_POLL_S = 0.5
ORPHAN_GRACE_S = 2.0
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
# distributed's loggers that print a traceback when the scheduler goes away; the campaign says it in one line.
DASK_NOISY_LOGGERS = ("distributed.client", "distributed.utils", "distributed.comm", "distributed.core",
                      "distributed.batched")


def _pin_threads() -> None:
    # The environment variables reach only libraries loaded after them (the pool sets them
    # before spawning); threadpoolctl, when present, also reins in an already loaded BLAS.
    for var in PINNED_THREAD_VARS:
        os.environ.setdefault(var, "1")
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(1)


def _worker_init(parent_pid: int | None = None) -> None:
    # Ctrl-C reaches the whole process group: the parent decides what an interrupt means,
    # and a worker's mission must not turn it into an "aborted" result.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        die_with_parent(parent_pid)
    _pin_threads()
    # Load the numba kernels before the first task, so the pool's start-up is measured as
    # such and the first run's wall time is a run's.
    try:
        from sim.mission.warmup import warm_up_kernels
    except ImportError:
        return
    warm_up_kernels()


def die_with_parent(parent_pid: int) -> None:
    """End this process when `parent_pid` (its parent) dies: a pool worker whose campaign was SIGKILLed
    would otherwise wait on the task queue forever, orphaned. On Linux the kernel sends SIGTERM at the
    parent's death (prctl PR_SET_PDEATHSIG); everywhere a daemon thread polls the parent pid."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl in this libc: the watchdog alone
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    import threading

    threading.Thread(target=_watch_parent, args=(parent_pid,), name="parent-watchdog", daemon=True).start()


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    # SIGTERM first, as the kernel's death signal: a mission recording a --keep-runs folder closes it
    # (its recorder turns SIGTERM into an interrupt); then end whatever the worker is blocked on.
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(ORPHAN_GRACE_S)
    os._exit(1)


class LocalPool:
    """A process pool of `workers` spawned processes with threads pinned to 1, one lane each: a task can be
    sent to a given worker (`submit(..., lane=i)`), so the runs of one instance stay where their shared parts
    are (`map_chunks`, `sim/campaign/reuse.py`)."""

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        saved = {v: os.environ.get(v) for v in PINNED_THREAD_VARS}
        os.environ.update({v: "1" for v in PINNED_THREAD_VARS})
        try:
            # spawn, not fork: MuJoCo, EGL and numba's threads do not survive a fork reliably.
            context = multiprocessing.get_context("spawn")
            self._lanes = [ProcessPoolExecutor(max_workers=1, mp_context=context, initializer=_worker_init,
                                               initargs=(os.getpid(),)) for _ in range(workers)]
            # Start every worker now, with the pinned environment (they start lazily otherwise).
            for f in [lane.submit(os.getpid) for lane in self._lanes]:
                f.result()
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old
        self.lanes = {i: 1 for i in range(workers)}  # lane -> tasks it runs at once
        self._next = 0
        self.description = f"process pool of {workers} workers"

    def submit(self, fn, *args, lane: int | None = None) -> Future:
        if lane is None:
            lane, self._next = self._next, (self._next + 1) % self.workers
        return self._lanes[lane].submit(fn, *args)

    def close(self, kill: bool = False) -> None:
        if kill:
            # Runs in flight are lost anyway: do not wait minutes for them.
            for pool in self._lanes:
                for p in list(getattr(pool, "_processes", {}).values()):
                    p.terminate()
        for pool in self._lanes:
            pool.shutdown(wait=not kill, cancel_futures=True)


class DaskPool:
    """`Client.get_executor()` on an existing scheduler (tcp://HOST:PORT) or a LocalCluster (`local`)."""

    def __init__(self, address: str, workers: int):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise CampaignError("--dask: the distributed package is not installed (pip install 'dask[distributed]')") \
                from None
        import logging

        self.address = address
        self._cluster = None
        # A lost scheduler is reported once, as a CampaignStopped line; distributed would log a traceback
        # from its reconnecting thread on top of it.
        self._log_levels = {name: logging.getLogger(name).level for name in DASK_NOISY_LOGGERS}
        for name in DASK_NOISY_LOGGERS:
            logging.getLogger(name).setLevel(logging.CRITICAL)
        if address == "local":
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=40)
            # Its workers are this process's children and end with it however it ends, SIGKILL included:
            # distributed's own process wrapper exits a worker at once when the pipe from its parent
            # closes (tests/integration/test_campaign_faults.py kills a campaign to check it).
            self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(address, timeout=20)
            except (OSError, TimeoutError, ValueError) as exc:
                self._restore_logs()
                raise CampaignError(f"--dask {address}: cannot connect to the scheduler ({exc})") from None
        self._executor = self._client.get_executor(pure=False)
        nthreads = self._client.nthreads()
        self.workers = max(1, sum(nthreads.values()))
        # A lane per worker: its tasks are asked of that worker, and go to another if it is gone
        # (allow_other_workers), so a lost worker's runs still finish elsewhere.
        self.lanes = {address: max(1, n) for address, n in nthreads.items()} or None
        self._lane_executors: dict[str, Any] = {}
        self.description = (f"Dask {'LocalCluster' if self._cluster else address}, "
                            f"{len(nthreads)} workers, {self.workers} threads")

    def submit(self, fn, *args, lane: str | None = None) -> Future:
        if lane is None:
            return self._executor.submit(fn, *args)
        if lane not in self._lane_executors:
            self._lane_executors[lane] = self._client.get_executor(pure=False, workers=[lane],
                                                                   allow_other_workers=True)
        return self._lane_executors[lane].submit(fn, *args)

    def lost(self, exc: BaseException) -> ExecutorLost:
        """What a task's exception says about the cluster, as one line."""
        from concurrent.futures import CancelledError

        where = f"Dask scheduler {self.address}" if self._cluster is None else "the Dask LocalCluster"
        if isinstance(exc, CancelledError) or self._client.status != "running":
            return ExecutorLost(f"lost the {where} (its runs in flight were cancelled)")
        if type(exc).__name__ == "KilledWorker":
            return ExecutorLost(f"{where}: a task ended every worker it was sent to ({exc})")
        return ExecutorLost(f"{where}: a task failed in the cluster ({type(exc).__name__}: {exc})")

    def _restore_logs(self) -> None:
        import logging

        for name, level in self._log_levels.items():
            logging.getLogger(name).setLevel(level)

    def close(self, kill: bool = False) -> None:
        try:
            for executor in [self._executor, *self._lane_executors.values()]:
                executor.shutdown(wait=False)
        finally:
            try:
                self._client.close()
                if self._cluster is not None:
                    self._cluster.close()
            finally:
                self._restore_logs()


def make_pool(workers: int | None, dask: str | None):
    if workers is not None and workers < 1:
        raise CampaignError(f"--workers: must be at least 1, got {workers}")
    n = workers or os.cpu_count() or 1
    return DaskPool(dask, n) if dask else LocalPool(n)


def map_chunks(fn: Callable[[list], list], chunks: list[list], pool, window: int | None = None,
               key: Callable[[list], Any] | None = None) -> Iterator[list]:
    """fn(chunk) for every chunk on `pool`, yielded as each finishes. On a pool with lanes (one per worker)
    a worker is given its next chunk when it has room, and the chunk is one of the instance (`key(chunk)`)
    it is working on while any is left, else the first of an instance no worker is on, else (the end of the
    campaign) the last of the instance with the most left: each instance's shared parts are made by one
    worker, once (`sim/campaign/reuse.py`). Without lanes, at most `window` tasks in flight (never
    100k futures at once). A process pool that breaks (a worker killed) is started again and the chunks it
    held are resubmitted."""
    lanes = getattr(pool, "lanes", None)
    if lanes:
        yield from _map_on_lanes(fn, chunks, pool, key or id)
        return
    window = window or 2 * pool.workers
    todo = list(reversed(chunks))
    restarts = 0
    while todo:
        in_flight: dict[Future, list] = {}
        try:
            while todo or in_flight:
                while todo and len(in_flight) < window:
                    chunk = todo.pop()
                    in_flight[pool.submit(fn, chunk)] = chunk
                done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
                for f in done:
                    yield _result(f, in_flight.pop(f), todo, pool)
        except BrokenProcessPool:
            todo.extend(in_flight.values())
            restarts += 1
            if restarts > MAX_POOL_RESTARTS or not isinstance(pool, LocalPool):
                raise
            pool.close(kill=True)
            pool.__init__(pool.workers)


def _result(f: Future, chunk: list, todo: list, pool):
    try:
        return f.result()
    except BrokenProcessPool:
        todo.append(chunk)
        raise
    except ChunkStopped:
        raise
    except Exception as exc:
        # From Dask, a task's own errors are caught inside it (run_chunk, fly_scenarios): what
        # reaches here is the cluster failing (scheduler gone, KilledWorker).
        if isinstance(pool, DaskPool):
            raise pool.lost(exc) from None
        raise


def _map_on_lanes(fn, chunks: list[list], pool, key: Callable[[list], Any]) -> Iterator[list]:
    todo = list(enumerate(chunks))  # (order, chunk), kept in order
    working: dict[Any, Any] = {}  # lane -> the instance key it works on
    restarts = 0

    def pick(lane) -> tuple[int, list]:
        keys = [key(c) for _, c in todo]
        mine = working.get(lane)
        if mine is not None and mine in keys:
            return todo.pop(keys.index(mine))
        others = set(working.values())
        fresh = next((i for i, k in enumerate(keys) if k not in others), None)
        if fresh is None:  # every instance left is another lane's: help the one with the most chunks left
            most = max(set(keys), key=keys.count)
            fresh = len(keys) - 1 - keys[::-1].index(most)
        working[lane] = keys[fresh]
        return todo.pop(fresh)

    while todo:
        in_flight: dict[Future, tuple[Any, int, list]] = {}
        load = dict.fromkeys(pool.lanes, 0)
        try:
            while todo or in_flight:
                for lane, room in pool.lanes.items():
                    while todo and load[lane] < room:
                        order, chunk = pick(lane)
                        in_flight[pool.submit(fn, chunk, lane=lane)] = (lane, order, chunk)
                        load[lane] += 1
                done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
                for f in done:
                    lane, order, chunk = in_flight.pop(f)
                    load[lane] -= 1
                    back: list = []
                    try:
                        result = _result(f, chunk, back, pool)
                    finally:
                        todo.extend((order, c) for c in back)
                    yield result
        except BrokenProcessPool:
            todo.extend((order, chunk) for _, order, chunk in in_flight.values())
            todo.sort(key=lambda item: item[0])
            working.clear()
            restarts += 1
            if restarts > MAX_POOL_RESTARTS or not isinstance(pool, LocalPool):
                raise
            pool.close(kill=True)
            pool.__init__(pool.workers)
