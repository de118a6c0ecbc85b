"""Grid throughput: env steps/s with the full feasibility mask, batched torch vs a per-env numpy loop.

    python -m eval.bench_grid [--seconds 3] [--threads N] [--kernel both|cpp|torch]

Each step places every slot's box at its first feasible corner (a one-op policy, so the number
measures the env), recomputes the mask for the next box and restarts finished episodes.
The numpy baseline does the same work one env at a time (sliding_window_view max/count).
The batched env runs on both grid paths (``agents.grid_kernel``): the compiled CPU kernel and pure torch.
"""
from __future__ import annotations

import json
import sys
import time

import os

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from agents import grid_kernel

from agents.boxes import load_box_set
from agents.engine import PackingBatch
from agents.grid import flat_to_rxy


def bench_torch(env: str, B: int, seconds: float) -> float:
    batch = PackingBatch(env, B, seed=0)
    batch.reset()
    W, L = batch.W, batch.L

    def one():
        a = flat_to_rxy(batch.mask.flatten(1).to(torch.uint8).argmax(1), W, L)
        res = batch.step(a)
        batch.reset(res.terminated)

    one()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        one()
        n += 1
    return n * B / (time.perf_counter() - t0)


class NumpyEnv:
    """One episode at a time, numpy, same rules (support 0.9)."""

    def __init__(self, env: str, seed: int):
        bs = load_box_set(env)
        self.W, self.L, self.H = bs.bin_size
        self.rng = np.random.default_rng(seed)
        self.sides = [np.array(c) for c in bs.sides] if bs.sides else None
        self.skus = np.array([s.cells for s in bs.skus]) if bs.skus else None
        self.reset()

    def draw(self):
        if self.skus is not None:
            return self.skus[self.rng.integers(len(self.skus))]
        return np.array([c[self.rng.integers(len(c))] for c in self.sides])

    def reset(self):
        self.h = np.zeros((self.W, self.L), np.int64)
        self.box = self.draw()
        self.mask = self.compute_mask()

    def compute_mask(self):
        m = np.zeros((2, self.W, self.L), bool)
        w, l, d = self.box
        for r, (sx, sy) in enumerate(((w, l), (l, w))):
            if sx > self.W or sy > self.L:
                continue
            win = sliding_window_view(self.h, (sx, sy))
            z = win.max(axis=(2, 3))
            cnt = (win == z[:, :, None, None]).sum(axis=(2, 3))
            m[r, : z.shape[0], : z.shape[1]] = (z + d <= self.H) & (cnt >= np.ceil(0.9 * sx * sy - 1e-9))
        return m

    def step(self):
        flat = np.flatnonzero(self.mask)
        if flat.size == 0:
            self.reset()
            return
        r, x, y = np.unravel_index(flat[0], self.mask.shape)
        w, l, d = self.box
        sx, sy = (w, l) if r == 0 else (l, w)
        z = self.h[x : x + sx, y : y + sy].max()
        self.h[x : x + sx, y : y + sy] = z + d
        self.box = self.draw()
        self.mask = self.compute_mask()
        if not self.mask.any():
            self.reset()


def bench_numpy(env: str, B: int, seconds: float) -> float:
    envs = [NumpyEnv(env, i) for i in range(B)]
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for e in envs:
            e.step()
            n += 1
            if n % 64 == 0 and time.perf_counter() - t0 >= seconds:
                break
    return n / (time.perf_counter() - t0)


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python -m eval.bench_grid", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=3.0, help="time per measurement in [s]")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--sizes", default="1,256,4096")
    p.add_argument("--kernel", choices=("both", "cpp", "torch"), default="both", help="grid path(s) to time")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    sizes = [int(s) for s in a.sizes.split(",")]
    paths = ["cpp", "torch"] if a.kernel == "both" else [a.kernel]
    if "cpp" in paths and grid_kernel.get() is None:
        if a.kernel == "cpp":
            print("error: the grid kernel did not build; run with --kernel torch", file=sys.stderr)
            return 2
        paths.remove("cpp")
    rows = []
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, grid paths: {', '.join(paths)}", file=sys.stderr)
    old = os.environ.get("BOXTWIN_GRID_KERNEL")
    try:
        for env in ("env1", "env2"):
            npy = bench_numpy(env, 256, a.seconds)
            for B in sizes:
                row = {"env": env, "B": B, "numpy_loop_steps_per_s": round(npy)}
                for path in paths:
                    os.environ["BOXTWIN_GRID_KERNEL"] = path
                    t = bench_torch(env, B, a.seconds)
                    row[f"{path}_steps_per_s"] = round(t)
                    row[f"{path}_speedup"] = round(t / npy, 1)
                rows.append(row)
    finally:
        if old is None:
            os.environ.pop("BOXTWIN_GRID_KERNEL", None)
        else:
            os.environ["BOXTWIN_GRID_KERNEL"] = old
    if a.json:
        print(json.dumps(rows))
    else:
        names = {"cpp": "batched, CPU kernel", "torch": "batched, pure torch"}
        print("| env | B | " + " | ".join(f"{names[q]} steps/s" for q in paths) + " | per-env numpy loop steps/s | "
              + " | ".join(f"speed-up ({q})" for q in paths) + " |")
        print("|---|---:|" + "---:|" * (2 * len(paths) + 1))
        for r in rows:
            print(f"| {r['env']} | {r['B']} | " + " | ".join(f"{r[f'{q}_steps_per_s']:,}" for q in paths)
                  + f" | {r['numpy_loop_steps_per_s']:,} | " + " | ".join(f"{r[f'{q}_speedup']}x" for q in paths) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
