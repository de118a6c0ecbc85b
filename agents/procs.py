"""Helpers for worker processes that this package starts."""
from __future__ import annotations

import os
import sys


def die_with_parent(parent: int) -> None:
    """Linux: the kernel kills this process when the process that started it (pid `parent`) dies, so a SIGTERM or
    kill -9 of a main process does not leave its workers running. Elsewhere: nothing."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent:  # the parent was already gone before the call
        os._exit(1)


# glibc mallopt parameters (malloc.h) and the values keep_freed_memory sets
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_KEEP = {_M_MMAP_THRESHOLD: 1 << 30, _M_TRIM_THRESHOLD: (1 << 31) - 1, _M_TOP_PAD: 256 << 20}


def keep_freed_memory() -> bool:
    """glibc: keep freed memory in this process's heap instead of handing it back to the kernel (mallopt: blocks up
    to 1 GiB from the heap, not mmap; trim the heap only past 2 GiB free; grow it 256 MiB at a time). A training
    iteration frees and allocates the same large tensors over and over; with glibc's defaults each of them is a
    fresh mmap whose pages fault in again (8,192 Env-2 PPO steps: 4.7M minor page faults and 14 s of system time,
    against 0.3M and 1.4 s with this; the peak resident memory is the same within 5 %); greedy evaluation the same
    (1000 Env-2 episodes: 2.75M faults, 12 s, against 0.1M, 7 s). agents.train, the evaluators' mains and
    eval.parallel's workers call it. Process-wide, for the rest of the process's life. Returns whether it applied
    (False off glibc)."""
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(None)
    if not hasattr(libc, "mallopt"):
        return False
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return all(libc.mallopt(k, v) == 1 for k, v in _KEEP.items())
