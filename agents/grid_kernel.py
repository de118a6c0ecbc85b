"""The grid's compiled CPU kernel (``agents/grid_mask.cpp``): footprint statistics and the feasibility mask.

It gives the same result as the pure-torch path in ``agents.grid``, entry for entry, and is about 8x faster on
CPU (``python -m eval.bench_grid`` reports both). It is built with ``torch.utils.cpp_extension`` on first use
(about 20 s, once per machine; needs a C++ compiler and ninja) and cached in ``$BOXTWIN_CACHE`` (default
``~/.cache/boxtwin``). CUDA tensors always take the torch path.

Choose with the environment variable ``BOXTWIN_GRID_KERNEL``:
  auto  (default) the kernel on CPU; if it cannot be built, one warning and the torch path
  cpp   the kernel on CPU; a build failure is an error
  torch the pure-torch path everywhere
"""
from __future__ import annotations

import hashlib
import os
import platform
import sys
import time
import threading
from pathlib import Path

import torch

MODES = ("auto", "cpp", "torch")
SOURCE = Path(__file__).with_name("grid_mask.cpp")

_lock = threading.Lock()
_ext = None
_failed: str | None = None


class GridKernelError(RuntimeError):
    pass


def mode() -> str:
    m = os.environ.get("BOXTWIN_GRID_KERNEL", "auto").strip().lower() or "auto"
    if m not in MODES:
        raise GridKernelError(f"BOXTWIN_GRID_KERNEL={m!r} is not one of {', '.join(MODES)}")
    return m


def _cpu_tag() -> str:
    """Key of one build: the source (its bytes and where it lives: torch rebuilds when the path in its build file
    changes, so two checkouts sharing one folder would rebuild over each other), the CPU's feature flags (the build
    uses -march=native), and the Python environment, so a cache shared by machines, venvs or checkouts never
    loads, or rebuilds over, another's library."""
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = line
                break
    except OSError:
        pass
    key = "|".join([SOURCE.read_bytes().hex(), str(SOURCE.resolve()), flags, platform.machine(), torch.__version__, torch.__file__,
                    sys.version, sys.prefix])
    return hashlib.sha1(key.encode()).hexdigest()[:12]


STALE_LOCK_S = 600  # a build takes ~20 s; a lock this old belongs to a build that was killed


def build_dir() -> Path:
    root = Path(os.environ.get("BOXTWIN_CACHE", Path.home() / ".cache" / "boxtwin"))
    return root / "ext" / f"grid_mask_{_cpu_tag()}"


def _load():
    from torch.utils.cpp_extension import load

    d = build_dir()
    name = d.name
    if not (d / f"{name}.so").is_file():
        print(f"boxtwin: building the grid's CPU kernel once (~20 s) in {d}", file=sys.stderr, flush=True)
    d.mkdir(parents=True, exist_ok=True)
    lock = d / "lock"  # torch's build lock; a build killed midway leaves it, and every later load would wait forever
    try:
        if time.time() - lock.stat().st_mtime > STALE_LOCK_S:
            print(f"boxtwin: removing a stale build lock ({lock}, left by a killed build)", file=sys.stderr, flush=True)
            lock.unlink(missing_ok=True)
    except FileNotFoundError:
        pass
    return load(
        name, [str(SOURCE)], build_directory=str(d), verbose=False,
        extra_cflags=["-O3", "-march=native", "-fopenmp"], extra_ldflags=["-fopenmp"],
    )


def get():
    """The loaded extension, or None where the torch path is to be used."""
    global _ext, _failed
    m = mode()
    if m == "torch":
        return None
    if _ext is not None:
        return _ext
    with _lock:
        if _ext is None and _failed is None:
            try:
                _ext = _load()
            except Exception as e:  # no compiler, no ninja, unwritable cache ...
                _failed = f"{type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else ''}"
                if m == "auto":
                    print(f"boxtwin: grid kernel unavailable ({_failed}); using the torch path "
                          f"(set BOXTWIN_GRID_KERNEL=torch to silence)", file=sys.stderr, flush=True)
    if _ext is None and m == "cpp":
        raise GridKernelError(f"BOXTWIN_GRID_KERNEL=cpp but the kernel did not build ({_failed}); "
                              f"install a C++ compiler and ninja, or use BOXTWIN_GRID_KERNEL=torch")
    return _ext


def active(device: torch.device | str = "cpu") -> str:
    """Which path a grid call on `device` takes: 'cpp' or 'torch'."""
    return "cpp" if torch.device(device).type == "cpu" and get() is not None else "torch"


def _need():
    ext = get()
    if ext is None:
        raise GridKernelError("the grid kernel is not available here; use agents.grid, which falls back to torch")
    return ext


def footprint_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int, support: float):
    """Kernel pass, CPU tensors only: (z int8 [B, 2, W, L] with 127 outside the bin, count int16, mask bool,
    any bool [B])."""
    return _need().footprint_mask(heightmaps, boxes.to(torch.int64), int(bin_height), float(support))


def place_(heightmaps: torch.Tensor, boxes: torch.Tensor, actions: torch.Tensor, top: torch.Tensor,
           feasible: torch.Tensor) -> None:
    """In place: heightmaps[b] = top[b] over the footprint of boxes[b] at actions[b] = (r, x, y), where feasible[b].
    heightmaps: contiguous int64 CPU [B, W, L]."""
    _need().place_(heightmaps, boxes, actions, top, feasible)
