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
