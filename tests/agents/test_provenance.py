import os
import platform
import subprocess
from pathlib import Path

import numpy as np
import torch

from agents import provenance


def test_platform_info_names_the_machine_and_the_installed_versions():
    info = provenance.platform_info()
    assert info["cpu_count"] == os.cpu_count() and info["cpu"] not in ("", None)
    assert info["packages"]["torch"] == torch.__version__ and info["packages"]["numpy"] == np.__version__
    assert set(info["packages"]) == set(provenance.PACKAGES)
    assert all(f.startswith(("avx", "fma", "sse4")) for f in info["cpu_simd"])
    if Path("/proc/cpuinfo").is_file() and platform.machine() == "x86_64":  # every x86-64 CPU since 2008 has SSE4.2
        assert "sse4_2" in info["cpu_simd"]


def test_git_commit_is_the_checkouts_head():
    root = Path(provenance.__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=root).stdout.strip()
    if not head:  # not a git checkout (an sdist): nothing to compare
        assert provenance.git_commit() == "unknown"
        return
    assert provenance.git_commit() == head and head.startswith(provenance.git_commit(short=True))
