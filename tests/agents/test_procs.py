"""agents.procs: freed memory stays in the heap (keep_freed_memory)."""
import platform
import resource
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# ten 64 MiB buffers, each written once and freed: the page faults they cost
SCRIPT = """
import ctypes, resource, sys
if sys.argv[1] == "keep":
    from agents.procs import keep_freed_memory
    assert keep_freed_memory()
n = 64 << 20
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    b = bytearray(n)
    ctypes.memset((ctypes.c_char * n).from_buffer(b), 1, n)
    del b
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_a_freed_buffer_is_reused_instead_of_faulted_in_again():
    def faults(mode):
        return int(subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True, check=True,
                                  cwd=ROOT).stdout)

    pages = 10 * (64 << 20) // resource.getpagesize()
    assert faults("default") > 0.9 * pages  # glibc's default: every buffer over 32 MiB is a fresh mmap
    assert faults("keep") < 0.2 * pages  # the first buffer's pages, then the same heap memory again
