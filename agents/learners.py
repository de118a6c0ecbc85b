"""Data-parallel learners for agents.train (`--learners N`): N processes train one set of nets.

Each process (rank) collects its own share of the envs (num_envs / N, its own env seeds), computes advantages on
them, and steps on minibatch / N of its samples; before every optimiser step the gradients are averaged over the
ranks (one all-reduce of the flattened gradients, torch.distributed with the gloo backend over loopback), so every
rank applies the same update and the nets stay identical: the parameters are broadcast from rank 0 at the start
and compared across ranks at every checkpoint. Rank 0 is the command's own process: it evaluates, logs and writes
the checkpoint (with every rank's RNG state); ranks 1..N-1 are spawned processes that die with it. A frame count,
a minibatch and an update are those of one process with the same flags; what differs is that PPO's advantage
normalisation runs over each rank's minibatch share.

    group = Learners.solo()                          # one process: every method is a no-op or the identity
    group = Learners.start(n, run_rank, fn, *args)   # rank 0: spawns ranks 1..n-1, each running fn(*args, group=...)
"""
from __future__ import annotations

import multiprocessing
import os
import sys
import tempfile
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from typing import Callable

import torch

# env and policy seeds of rank r are offset by r * RANK_SEED_STRIDE (a prime), so the ranks play other episodes
RANK_SEED_STRIDE = 1_000_003
# how long a rank waits on the others (rank 0's evaluations and checkpoints included) before it gives up, s
TIMEOUT_S = 1800


class LearnersError(RuntimeError):
    """The learner ranks disagree (diverged nets) or one of them failed."""


@dataclass
class Learners:
    """This process's place in the group of data-parallel learners: rank (0 = the one that logs and saves) of world."""
    rank: int = 0
    world: int = 1
    procs: list = field(default_factory=list)  # rank 0: the spawned ranks
    tmp: str | None = None  # rank 0: folder of the file store the ranks meet through

    @classmethod
    def solo(cls) -> "Learners":
        return cls()

    @property
    def main(self) -> bool:
        return self.rank == 0

    # ------------------------------------------------------------------ start and stop
    @classmethod
    def start(cls, world: int, target: Callable, *target_args) -> "Learners":
        """Rank 0 of `world` learners: spawn ranks 1..world-1, each running target(rank, world, store, parent pid,
        *target_args) (run_rank's signature), then join the group here."""
        tmp = tempfile.mkdtemp(prefix="boxtwin_learners_")
        store = str(Path(tmp) / "store")
        if sys.platform.startswith("linux"):
            os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")  # gloo's traffic stays on loopback
        ctx = multiprocessing.get_context("spawn")
        procs = []
        for r in range(1, world):
            p = ctx.Process(target=target, args=(r, world, store, os.getpid(), *target_args), name=f"learner-{r}")
            p.start()
            procs.append(p)
        group = cls(0, world, procs, tmp)
        group._join(store)
        return group

    def _join(self, store: str) -> None:
        import torch.distributed as dist

        dist.init_process_group("gloo", init_method=f"file://{store}", rank=self.rank, world_size=self.world,
                                timeout=timedelta(seconds=TIMEOUT_S))

    def close(self, kill: bool = False) -> None:
        """Leave the group; rank 0 also waits for the ranks it started (kill: ends them now, as after an error; a
        rank still alive 60 s after a normal end is killed too)."""
        if self.world == 1:
            return
        import torch.distributed as dist

        if kill:
            for p in self.procs:
                p.kill()
        if dist.is_initialized():
            dist.destroy_process_group()
        for p in self.procs:
            p.join(60)
            if p.is_alive():
                p.kill()
                p.join()
        if self.tmp:
            import shutil

            shutil.rmtree(self.tmp, ignore_errors=True)

    def failed_ranks(self) -> list[int]:
        """Rank 0: the spawned ranks that have exited with a non-zero status."""
        return [r for r, p in enumerate(self.procs, 1) if p.exitcode not in (None, 0)]

    # ------------------------------------------------------------------ collective steps
    def seed_offset(self) -> int:
        return self.rank * RANK_SEED_STRIDE

    def broadcast_(self, params) -> None:
        """Every rank takes rank 0's values of `params` (in place)."""
        if self.world == 1:
            return
        import torch.distributed as dist

        with torch.no_grad():
            for p in params:
                buf = p.detach().contiguous()
                dist.broadcast(buf, 0)
                if buf.data_ptr() != p.data_ptr():
                    p.copy_(buf)

    def average_grads_(self, params) -> None:
        """Replace each parameter's gradient by its mean over the ranks: one all-reduce of the flattened gradients.
        A parameter without a gradient counts as zero, so every rank sends a buffer of the same size."""
        if self.world == 1:
            return
        import torch.distributed as dist

        params = list(params)
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params])
        dist.all_reduce(flat)
        flat /= self.world
        off = 0
        for p in params:
            k = p.numel()
            chunk = flat[off:off + k].view(p.shape)
            if p.grad is None:
                p.grad = torch.empty_like(p)  # the parameter's own memory format (channels_last included)
            p.grad.copy_(chunk)
            off += k

    def sum(self, values: list[float]) -> list[float]:
        """Elementwise sum of `values` over the ranks (float64)."""
        return self._all_reduce(values, "SUM")

    def max(self, values: list[float]) -> list[float]:
        """Elementwise maximum of `values` over the ranks (every rank gets the same answer)."""
        return self._all_reduce(values, "MAX")

    def _all_reduce(self, values: list[float], op: str) -> list[float]:
        if self.world == 1:
            return [float(v) for v in values]
        import torch.distributed as dist

        t = torch.tensor(values, dtype=torch.float64)
        dist.all_reduce(t, op=getattr(dist.ReduceOp, op))
        return t.tolist()

    def gather(self, obj) -> list | None:
        """Rank 0: [every rank's obj] in rank order; the other ranks: None."""
        if self.world == 1:
            return [obj]
        import torch.distributed as dist

        out = [None] * self.world if self.main else None
        dist.gather_object(obj, out, dst=0)
        return out

    def check_in_sync(self, params) -> int:
        """Raise LearnersError unless every rank holds rank 0's parameters (a per-tensor float64 sum, compared exactly
        across ranks); the number of ranks checked."""
        if self.world == 1:
            return 1
        import torch.distributed as dist

        with torch.no_grad():
            sums = torch.stack([p.detach().double().sum() for p in params])
        lo, hi = sums.clone(), sums.clone()
        dist.all_reduce(lo, op=dist.ReduceOp.MIN)
        dist.all_reduce(hi, op=dist.ReduceOp.MAX)
        bad = int((lo != hi).sum())
        if bad:
            raise LearnersError(f"the {self.world} learner ranks hold different nets ({bad} of {len(sums)} tensors differ)")
        return self.world


def run_rank(rank: int, world: int, store: str, parent: int, fn: Callable, *fn_args) -> None:
    """The body of a spawned rank: die with rank 0, join the group, fn(*fn_args, group=group), leave. An error that rank 0
    reports too (a bad checkpoint) ends this rank quietly with status 2; anything else is printed with the rank."""
    from agents.checkpoint import CheckpointError
    from agents.procs import die_with_parent

    die_with_parent(parent)
    group = Learners(rank, world)
    group._join(store)
    try:
        fn(*fn_args, group=group)
    except CheckpointError:  # rank 0 meets the same checkpoint and says so
        os._exit(2)
    except Exception as e:  # noqa: BLE001 - the rank ends; rank 0 sees it go
        print(f"agents.train: learner rank {rank} failed: {type(e).__name__}: {e}", file=sys.stderr)
        os._exit(2)
    finally:
        group.close()
