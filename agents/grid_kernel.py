"""The grid's compiled CPU kernel (``agents/grid_mask.cpp``): footprint statistics and the feasibility mask.

It gives the same result as the pure-torch path in ``agents.grid``, entry for entry, and is about 8x faster on
CPU (``python -m eval.bench_grid`` reports both). It is a plain C-ABI library, compiled on first use with the
system's C++ compiler (``$CXX``, default ``c++``; about 2 s, once per machine and source) into ``$BOXTWIN_CACHE``
(default ``~/.cache/boxtwin``) and loaded with ctypes; it needs no torch headers and no build tool. CUDA tensors
always take the torch path. Work is split over ``torch.get_num_threads()`` OpenMP threads.

Choose with the environment variable ``BOXTWIN_GRID_KERNEL``:
  auto  (default) the kernel on CPU; if it cannot be built, one warning and the torch path
  cpp   the kernel on CPU; a build failure is an error
  torch the pure-torch path everywhere
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import subprocess
import sys
import threading
from pathlib import Path

import torch

from agents.provenance import cpu_flags

MODES = ("auto", "cpp", "torch")
SOURCE = Path(__file__).with_name("grid_mask.cpp")
FLAGS = ("-O3", "-march=native", "-fopenmp", "-shared", "-fPIC", "-std=c++17")
DTYPES = {torch.uint8: 0, torch.int8: 1, torch.int16: 2, torch.int32: 3, torch.int64: 4}  # grid_mask.cpp's codes
BUILD_TIMEOUT_S = 300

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


def compiler() -> list[str]:
    return shlex.split(os.environ.get("CXX", "").strip() or "c++")


def _build_key() -> str:
    """Key of one build: the source, the compiler and flags, and the CPU's feature flags (the build uses
    -march=native), so a cache shared by machines never loads another's library."""
    key = "|".join([SOURCE.read_bytes().hex(), " ".join(compiler()), " ".join(FLAGS), " ".join(cpu_flags()),
                    platform.machine()])
    return hashlib.sha1(key.encode()).hexdigest()[:12]


def library_path() -> Path:
    root = Path(os.environ.get("BOXTWIN_CACHE", Path.home() / ".cache" / "boxtwin"))
    return root / "ext" / f"grid_mask_{_build_key()}.so"


def _compile(so: Path) -> None:
    """Compile to a temporary file beside `so` and rename it into place (agents.atomic.atomic_write), so concurrent
    builders never load half a library and a failed build leaves nothing that a later load would trust."""
    from agents.atomic import atomic_write

    print(f"boxtwin: compiling the grid's CPU kernel once (~2 s) into {so}", file=sys.stderr, flush=True)

    def build(tmp: Path) -> None:
        try:
            r = subprocess.run([*compiler(), *FLAGS, str(SOURCE), "-o", str(tmp)], capture_output=True, text=True,
                               timeout=BUILD_TIMEOUT_S)
        except FileNotFoundError:
            raise GridKernelError(f"no C++ compiler {compiler()[0]!r} on PATH (set CXX)") from None
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["no message"])[-1]
            raise GridKernelError(f"{' '.join(compiler())} exited {r.returncode}: {last}")

    atomic_write(so, build)


def _load():
    so = library_path()
    if not so.is_file():
        _compile(so)
    lib = ctypes.CDLL(str(so))
    i64, vp = ctypes.c_int64, ctypes.c_void_p
    lib.boxtwin_footprint_mask.argtypes = [ctypes.c_int, vp, vp, i64, i64, i64, i64, ctypes.c_double, vp, vp, vp, vp,
                                           ctypes.c_int]
    lib.boxtwin_footprint_mask.restype = ctypes.c_int
    lib.boxtwin_place.argtypes = [vp, vp, vp, vp, vp, i64, i64, i64, ctypes.c_int]
    lib.boxtwin_place.restype = None
    return lib


def get():
    """The loaded library, or None where the torch path is to be used."""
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
            except Exception as e:  # no compiler, unwritable cache, a library that does not load ...
                _failed = f"{type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else ''}"
                if m == "auto":
                    print(f"boxtwin: grid kernel unavailable ({_failed}); using the torch path "
                          f"(set BOXTWIN_GRID_KERNEL=torch to silence)", file=sys.stderr, flush=True)
    if _ext is None and m == "cpp":
        raise GridKernelError(f"BOXTWIN_GRID_KERNEL=cpp but the kernel did not build ({_failed}); "
                              f"install a C++ compiler (or set CXX), or use BOXTWIN_GRID_KERNEL=torch")
    return _ext


def active(device: torch.device | str = "cpu") -> str:
    """Which path a grid call on `device` takes: 'cpp' or 'torch'."""
    return "cpp" if torch.device(device).type == "cpu" and get() is not None else "torch"


def _need():
    ext = get()
    if ext is None:
        raise GridKernelError("the grid kernel is not available here; use agents.grid, which falls back to torch")
    return ext


def _threads(n: int, grain: int) -> int:
    return max(1, min(torch.get_num_threads(), -(-n // grain)))


def _cpu(t: torch.Tensor, what: str) -> None:
    if t.device.type != "cpu":
        raise GridKernelError(f"{what}: the kernel takes CPU tensors, got {t.device}")


def footprint_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int, support: float):
    """Kernel pass, CPU tensors only: (z int8 [B, 2, W, L] with 127 outside the bin, count int16, mask bool,
    any bool [B]). heightmaps: integer [B, W, L] in [0, 126]; boxes: int [B, 3] (w, l, d)."""
    lib = _need()
    _cpu(heightmaps, "heightmaps")
    if heightmaps.dim() != 3 or heightmaps.dtype not in DTYPES:
        raise GridKernelError(f"heightmaps: integer tensor [B, W, L], got {heightmaps.dtype} {tuple(heightmaps.shape)}")
    B, W, L = heightmaps.shape
    bx = boxes.to(torch.int64).contiguous()
    if bx.shape != (B, 3):
        raise GridKernelError(f"boxes: [B, 3] with B = {B}, got {tuple(boxes.shape)}")
    hm = heightmaps.contiguous()
    z = torch.empty((B, 2, W, L), dtype=torch.int8)
    count = torch.empty((B, 2, W, L), dtype=torch.int16)
    mask = torch.empty((B, 2, W, L), dtype=torch.bool)
    anyf = torch.empty((B,), dtype=torch.bool)
    rc = lib.boxtwin_footprint_mask(DTYPES[hm.dtype], hm.data_ptr(), bx.data_ptr(), B, W, L, int(bin_height),
                                    float(support), z.data_ptr(), count.data_ptr(), mask.data_ptr(), anyf.data_ptr(),
                                    _threads(B, 16))
    if rc != 0:
        raise GridKernelError(f"heightmaps: dtype {hm.dtype} unknown to the kernel")
    return z, count, mask, anyf


def place_(heightmaps: torch.Tensor, boxes: torch.Tensor, actions: torch.Tensor, top: torch.Tensor,
           feasible: torch.Tensor) -> None:
    """In place: heightmaps[b] = top[b] over the footprint of boxes[b] at actions[b] = (r, x, y), where feasible[b].
    heightmaps: contiguous int64 CPU [B, W, L]."""
    lib = _need()
    _cpu(heightmaps, "heightmaps")
    if heightmaps.dtype != torch.int64 or heightmaps.dim() != 3 or not heightmaps.is_contiguous():
        raise GridKernelError("heightmaps: contiguous int64 CPU tensor [B, W, L]")
    B, W, L = heightmaps.shape
    bx, ac = boxes.to(torch.int64).contiguous(), actions.to(torch.int64).contiguous()
    tp, fe = top.to(torch.int64).contiguous(), feasible.to(torch.bool).contiguous()
    if bx.shape != (B, 3) or ac.shape != (B, 3) or tp.numel() != B or fe.numel() != B:
        raise GridKernelError("place_: one box, action, top and flag per env")
    lib.boxtwin_place(heightmaps.data_ptr(), bx.data_ptr(), ac.data_ptr(), tp.data_ptr(), fe.data_ptr(), B, W, L,
                      _threads(B, 256))
