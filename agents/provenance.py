"""Where a result was measured: the code's commit and the machine's CPU and numerical libraries.

Result JSONs record both, so that two runs of one command that end differently can be traced to the code or to the
machine (the twin's contact dynamics are chaotic: a last-bit difference in a library's floating point can move an
episode onto another packing)."""
from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("mujoco", "dm-control", "mink", "torch", "numpy", "scipy", "opencv-python-headless")


def git_commit(short: bool = False) -> str:
    """The checkout's HEAD commit (abbreviated with short=True), or "unknown" outside a git checkout."""
    cmd = ["git", "rev-parse", *(["--short"] if short else []), "HEAD"]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=5,
                              cwd=Path(__file__).resolve().parent).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _cpuinfo(key: str) -> str | None:
    """The value of the first `key` line of /proc/cpuinfo (Linux), or None where there is none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(key):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_model() -> str:
    """The CPU's model name as the OS reports it (Linux: /proc/cpuinfo), else platform.processor()."""
    return _cpuinfo("model name") or platform.processor() or platform.machine() or "unknown"


def cpu_flags() -> list[str]:
    """The CPU's feature flags as the OS lists them (Linux: /proc/cpuinfo); empty elsewhere."""
    return (_cpuinfo("flags") or "").split()


def cpu_simd() -> list[str]:
    """The CPU's vector-instruction flags (AVX family, FMA, SSE4), which decide the libraries' floating-point code
    paths; empty where the OS does not list flags (not Linux)."""
    return sorted(f for f in cpu_flags() if f.startswith(("avx", "fma", "sse4")))


def platform_info() -> dict:
    """The machine that ran the command: CPU model and count, OS, Python and the numerical packages' versions
    (a package not installed reads None). With Ray workers on other nodes this is the driver's machine."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"cpu": cpu_model(), "cpu_simd": cpu_simd(), "cpu_count": os.cpu_count(), "os": platform.platform(),
            "python": platform.python_version(), "packages": versions}
