"""The batched episode runner every evaluator uses: a policy on the grid, episodes 0..N-1 of a seed.

A policy is a callable ``policy(batch: PackingBatch) -> actions [B, 3]`` that reads the batch's
heightmaps, boxes and masks.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch

from agents.boxes import BoxSet
from agents.engine import PackingBatch
from agents.grid import GridRules
from agents.stats import mean_sem

Policy = Callable[[PackingBatch], torch.Tensor]


@dataclass
class EvalResult:
    """Per-episode results, in episode-id order."""

    su: list[float]
    boxes: list[int]
    compactness: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    steps: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return len(self.su)

    @property
    def su_mean(self) -> float:
        return mean_sem(self.su)[0]

    @property
    def su_sem(self) -> float:
        return mean_sem(self.su)[1]

    def metric(self, su_metric: str = "volume") -> tuple[float, float]:
        """(mean, standard error) of the chosen SU reading."""
        v = self.su if su_metric == "volume" else self.compactness
        return mean_sem(v)

    @property
    def compactness_mean(self) -> float:
        """Placed volume / (W * L * final stack height): the SU reading relative to the used height."""
        return mean_sem(self.compactness)[0]

    @property
    def boxes_mean(self) -> float:
        return sum(self.boxes) / len(self.boxes)


def tagged(trace, **tag):
    """``trace`` (a callable for evaluate's per-episode records) given each record with ``tag``'s fields first, e.g.
    the row that played it; None where ``trace`` is None."""
    return None if trace is None else (lambda rec: trace({**tag, **rec}))


def evaluate(policy: Policy, box_set: BoxSet, episodes: int, seed: int = 0, rules: GridRules = GridRules(),
             batch_size: int = 256, device: str = "cpu", progress=None, trace=None) -> EvalResult:
    """Run ``episodes`` episodes (ids 0..episodes-1 under ``seed``) and collect SU and box counts.

    trace: a callable given one dict per episode, in episode order: the arriving boxes ``[w, l, d]`` in cells
    (the last one is the box that ended the episode where nothing fits it), each decision ``[r, x, y, z]`` as
    executed (z = the resting height; ``null`` where the decision was infeasible, which ends the episode),
    ``end`` (``no_fit`` | ``infeasible``), and the episode's SU."""
    import time

    B = max(1, min(batch_size, episodes))
    batch = PackingBatch(box_set, B, seed=seed, rules=rules, device=device)
    batch.reset()
    su = [0.0] * episodes
    nbox = [0] * episodes
    comp = [0.0] * episodes
    active = batch.episode < episodes
    done = 0
    steps = 0
    t0 = time.perf_counter()
    tracer = _Tracer(trace, batch, seed, rules) if trace is not None else None
    while done < episodes:
        actions = policy(batch)
        if tracer is not None:
            tracer.before(actions)
        res = batch.step(actions)
        steps += int(active.sum())
        ended = res.terminated & active
        if tracer is not None:
            tracer.after(res, active, ended)
        if ended.any():
            idx = ended.nonzero(as_tuple=True)[0]
            top = batch.heightmap[idx].flatten(1).amax(1).clamp(min=1).double()
            cpt = (batch.placed_volume[idx].double() / (batch.W * batch.L * top)).tolist()
            for e, s, n, c in zip(batch.episode[idx].tolist(), batch.su[idx].tolist(), batch.n_placed[idx].tolist(), cpt):
                su[e], nbox[e], comp[e] = s, n, c
                if tracer is not None:
                    tracer.finish(e, s)
            done += idx.numel()
            if progress is not None:
                progress.update(idx.numel())
            # restart only as many slots as episodes remain unassigned
            remaining = episodes - batch.next_episode
            restart = idx[: max(0, remaining)]
            stop = idx[max(0, remaining):]
            if restart.numel():
                w = torch.zeros(B, dtype=torch.bool, device=batch.device)
                w[restart] = True
                batch.reset(w)
            active[stop] = False
    return EvalResult(su, nbox, comp, time.perf_counter() - t0, steps)


def trace_head(box_set: BoxSet, seed: int, rules: GridRules) -> dict:
    """What every trace line (``--trace``) states of its run: box set, bin, seed and the feasibility rule."""
    head = {"box_set": box_set.name, "bin": list(box_set.bin_size), "seed": int(seed),
            "feasibility": rules.feasibility, "rotation": "on" if rules.rotation else "off"}
    if rules.feasibility == "support":
        head["support"] = rules.support
    return head


class _Tracer:
    """Collects each episode's boxes and decisions for ``evaluate(trace=...)`` and hands them on in episode order."""

    def __init__(self, sink, batch: PackingBatch, seed: int, rules: GridRules):
        self.sink, self.batch = sink, batch
        self.head = trace_head(batch.box_set, seed, rules)
        self.open: dict[int, dict] = {}
        self.ready: dict[int, dict] = {}
        self.next = 0

    def _rec(self, e: int) -> dict:
        return self.open.setdefault(e, {"boxes": [], "decisions": []})

    def before(self, actions):
        self.boxes = self.batch.box.tolist()
        self.actions = actions.tolist()
        self.episodes = self.batch.episode.tolist()

    def after(self, res, active, ended):
        z = res.z.tolist()
        feas = res.feasible.tolist()
        for b in active.nonzero(as_tuple=True)[0].tolist():
            rec = self._rec(self.episodes[b])
            rec["boxes"].append(self.boxes[b])
            r, x, y = (int(v) for v in self.actions[b])
            rec["decisions"].append([r, x, y, z[b] if feas[b] else None])
            if bool(ended[b]):
                rec["end"] = "infeasible" if not feas[b] else "no_fit"
                if feas[b]:
                    rec["boxes"].append(self.batch.box[b].tolist())

    def finish(self, e: int, su: float):
        rec = self.open.pop(e)
        self.ready[e] = {"episode": e, **self.head, "su": su, "end": rec["end"], "boxes": rec["boxes"],
                         "decisions": rec["decisions"]}
        while self.next in self.ready:
            self.sink(self.ready.pop(self.next))
            self.next += 1
