"""Independent jobs in worker processes or as Ray tasks on a cluster, results in submission order.

Each job runs in a fresh ``spawn`` process (no state forked from the parent: torch's thread pools, MuJoCo's GL
contexts), or in a Ray worker, with one torch thread, so a job's numbers do not depend on how many run beside it.
"""
from __future__ import annotations

import importlib
import multiprocessing
import os
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, Iterator


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _init_worker(parent: int, preload: tuple[str, ...] = ()):
    from agents.procs import die_with_parent, keep_freed_memory

    die_with_parent(parent)
    keep_freed_memory()
    import torch

    torch.set_num_threads(1)
    for name in preload:  # the jobs' modules, imported while the parent is still preparing them
        importlib.import_module(name)


def _ready() -> None:
    """A no-op job: submitting one per worker makes the pool start every process now."""


class Workers:
    """``n`` worker processes (``spawn``, one torch thread each), started at construction: each imports ``preload``
    (module names) while the caller goes on preparing the jobs. Use as a context manager, or call ``close``."""

    def __init__(self, n: int, preload: Iterable[str] = ()):
        self.n = n
        self.ex = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                                      initargs=(os.getpid(), tuple(preload)))
        for _ in range(n):
            self.ex.submit(_ready)

    def map(self, fn: Callable, jobs: Iterable) -> Iterator:
        """``fn(job)`` for every job, yielded in the jobs' order; at most 2 * n jobs in flight. A job's exception is
        raised here, with the worker's traceback, when its turn comes, and the jobs not yet started are cancelled."""
        it = iter(jobs)
        pending = deque(self.ex.submit(fn, j) for _, j in zip(range(2 * self.n), it))
        try:
            while pending:
                result = pending.popleft().result()
                j = next(it, _END)
                if j is not _END:
                    pending.append(self.ex.submit(fn, j))
                yield result
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        self.ex.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def ordered_map(fn: Callable, jobs: Iterable, workers: int, pool: Workers | None = None) -> Iterator:
    """``fn(job)`` for every job, yielded in the jobs' order. workers <= 1: in this process, one after another;
    else in ``pool`` (left open) or in a pool of ``workers`` processes made for these jobs (Workers.map)."""
    if pool is None and workers <= 1:
        for j in jobs:
            yield fn(j)
        return
    own = pool is None
    pool = Workers(workers) if own else pool
    try:
        yield from pool.map(fn, jobs)
    finally:
        if own:
            pool.close()


_END = object()


def _task(target: str, env: dict, job):
    """A Ray task: the environment first (MUJOCO_GL before MuJoCo loads), one torch thread, then module:function."""
    os.environ.update(env)
    import torch

    torch.set_num_threads(1)
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)(job)


def ray_map(fn: Callable, jobs: Iterable, address: str, cpus_per_job: float = 1.0, env: dict | None = None) -> Iterator:
    """``fn(job)`` for every job as a Ray task on the cluster at ``address`` (agents.ray_backend.connect: "local" is a
    private instance), yielded in the jobs' order.

    fn must be a module-level function (it is imported by name in the worker); env: environment variables set in
    the worker before that import. At most twice as many tasks as the cluster has slots are in flight; a task's
    exception is raised here as RayBackendError with its own message, and the tasks not yet done are cancelled."""
    import ray

    from agents.ray_backend import RayBackendError, actor_message, connect

    info = connect(address, 1, cpus_per_job)
    slots = max(1, int(info["cpus"] // cpus_per_job))
    task = ray.remote(_task).options(num_cpus=cpus_per_job, max_retries=0)
    target = f"{fn.__module__}:{fn.__qualname__}"
    it = iter(jobs)
    pending = deque()
    try:
        pending.extend(task.remote(target, env or {}, j) for _, j in zip(range(2 * slots), it))
        while pending:
            try:
                result = ray.get(pending.popleft())
            except ray.exceptions.RayError as err:
                raise RayBackendError(f"a Ray task failed: {actor_message(err)}") from None
            j = next(it, _END)
            if j is not _END:
                pending.append(task.remote(target, env or {}, j))
            yield result
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()


def job_stream(fn: Callable, jobs: Iterable, workers: int, ray_address: str | None = None, env: dict | None = None,
               pool: Workers | None = None) -> Iterator:
    """``fn(job)`` in job order: as Ray tasks where ``ray_address`` is given, else in ``pool`` or ``workers``
    processes."""
    if ray_address:
        return ray_map(fn, jobs, ray_address, env=env)
    return ordered_map(fn, jobs, workers, pool)
