"""Policies by name, and the batched episode runner every evaluator uses.

A policy is a callable ``policy(batch: PackingBatch) -> actions [B, 3]`` that reads the batch's
heightmaps, boxes and masks. ``make_policy`` builds one by name; learned policies (``h2rl``, ``ppo``)
come from ``agents.learned``.
"""
from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field
from typing import Callable

import torch

from agents import heuristics as H
from agents.boxes import BoxSet
from agents.engine import PackingBatch
from agents.grid import GridRules
from agents.stats import mean_sem

RULE_POLICIES = ("heuristic", "noisy-heuristic", "dblf", "hm-min")
LEARNED_POLICIES = ("h2rl", "ppo")
POLICIES = RULE_POLICIES + LEARNED_POLICIES

Policy = Callable[[PackingBatch], torch.Tensor]


@dataclass(frozen=True)
class HeuristicReading:
    """How the paper's heuristic is read where the text is silent (see agents/heuristics.py)."""

    scan: str = "row"
    noise_mode: str = "literal"
    shift_min: int = 0
    max_shift: int = 3


@dataclass(frozen=True)
class RuleSet:
    """A complete reading of the paper: grid rules, heuristic reading, and which SU is reported.

    su_metric: ``volume`` = placed volume / bin volume (the literal SU); ``compactness`` =
    placed volume / (W * L * final stack height).
    """

    name: str
    rules: GridRules
    reading: HeuristicReading
    su_metric: str = "volume"
    note: str = ""


# "literal" is the paper's text; "paper" is the reading whose heuristic numbers come closest to the
# paper's Table I (python -m eval.readings measures every candidate; see docs/grid.md).
RULESETS = {
    "literal": RuleSet("literal", GridRules(0.9), HeuristicReading(), "volume",
                       "support 0.9, row scan, shift 0-3 executed as is, SU = volume / bin volume"),
    "paper": RuleSet("paper", GridRules(0.5), HeuristicReading(noise_mode="inside", shift_min=1), "compactness",
                     "support 0.5, row scan, shift 1-3 clamped inside the bin, SU = volume / (W*L*stack height)"),
    # Zhao et al. 2021's own test (agents.grid.zhao2021_ok); its corner test rejects most shifted decisions, so the
    # noisy heuristic keeps the unshifted one where the shift is infeasible
    "zhao2021": RuleSet("zhao2021", GridRules(feasibility="zhao2021"), HeuristicReading(noise_mode="fallback", shift_min=1),
                        "volume", "Zhao et al. 2021 corner-and-area support test (envs/bpp0/space.py, Space.check_box), "
                        "SU = volume / bin volume"),
}


def get_ruleset(name: str, rotation: bool | None = None) -> RuleSet:
    """Rule set `name` (one of RULESETS); rotation: override whether r = 1 is allowed (None: the set's own)."""
    if name not in RULESETS:
        raise ValueError(f"unknown rule set {name!r}: choose one of {', '.join(RULESETS)}")
    rs = RULESETS[name]
    if rotation is not None and rotation != rs.rules.rotation:
        rs = dataclasses.replace(rs, rules=dataclasses.replace(rs.rules, rotation=rotation))
    return rs


def make_policy(name: str, box_set: BoxSet, seed: int = 0, reading: HeuristicReading = HeuristicReading(),
                checkpoint: str | None = None, device: str = "cpu", rules: str = "literal", mask_mode: str = "env",
                feas_threshold: float = 0.5, grid_rules: GridRules | None = None) -> Policy:
    """Build policy ``name`` (one of POLICIES, or ``module.path:factory``: agents.plugin). ``seed`` seeds the
    policy's own randomness; ``grid_rules``: the run's rules, handed to a plug-in's factory."""
    from agents.plugin import is_plugin, load_plugin

    if is_plugin(name):
        if checkpoint is not None or mask_mode != "env":
            raise ValueError(f"--checkpoint and --mask apply to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
        return load_plugin(name, box_set, grid_rules if grid_rules is not None else GridRules(), device)
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}: choose one of {', '.join(POLICIES)}, or module.path:factory")
    if name in LEARNED_POLICIES:
        from agents import learned  # torch nets; imported only when asked for

        return learned.make_learned_policy(name, box_set, checkpoint=checkpoint, device=device, mask_mode=mask_mode,
                                           rules=rules, feas_threshold=feas_threshold)
    if mask_mode != "env":
        raise ValueError(f"--mask {mask_mode} applies to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
    if checkpoint is not None:
        raise ValueError(f"--checkpoint applies to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
    gen = torch.Generator(device="cpu").manual_seed(int(seed) + 7919)

    def run(b: PackingBatch) -> torch.Tensor:
        s = b.rules
        if name == "heuristic":
            return H.heuristic(b.heightmap, b.box, b.H, s, mask=b.mask, scan=reading.scan)[0]
        if name == "noisy-heuristic":
            return H.noisy_heuristic(b.heightmap, b.box, b.H, gen, s, mask=b.mask, max_shift=reading.max_shift,
                                     shift_min=reading.shift_min, noise_mode=reading.noise_mode, scan=reading.scan)[0]
        if name == "dblf":
            return H.dblf(b.heightmap, b.box, b.H, s, mask=b.mask)[0]
        return H.heightmap_min(b.heightmap, b.box, b.H, s, mask=b.mask)[0]

    return run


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


class _Tracer:
    """Collects each episode's boxes and decisions for ``evaluate(trace=...)`` and hands them on in episode order."""

    def __init__(self, sink, batch: PackingBatch, seed: int, rules: GridRules):
        self.sink, self.batch = sink, batch
        self.head = {"box_set": batch.box_set.name, "bin": list(batch.box_set.bin_size), "seed": int(seed),
                     "feasibility": rules.feasibility, "rotation": "on" if rules.rotation else "off"}
        if rules.feasibility == "support":
            self.head["support"] = rules.support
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
