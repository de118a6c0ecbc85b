"""Independent jobs in worker processes, results in submission order.

Each job runs in a fresh ``spawn`` process (no state forked from the parent: torch's thread pools, MuJoCo's GL
contexts), with one torch thread, so a worker's numbers do not depend on how many run beside it.
"""
from __future__ import annotations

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


def _init_worker():
    import torch

    torch.set_num_threads(1)


def ordered_map(fn: Callable, jobs: Iterable, workers: int) -> Iterator:
    """``fn(job)`` for every job, yielded in the jobs' order. workers <= 1: in this process, one after another.

    At most 2 * workers jobs are in flight; a job's exception is raised here, with the worker's traceback, when its
    turn comes, and the jobs not yet started are cancelled."""
    if workers <= 1:
        for j in jobs:
            yield fn(j)
        return
    it = iter(jobs)
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)
    try:
        pending = deque(ex.submit(fn, j) for _, j in zip(range(2 * workers), it))
        while pending:
            result = pending.popleft().result()
            for j in (next(it, _END),):
                if j is not _END:
                    pending.append(ex.submit(fn, j))
            yield result
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


_END = object()
