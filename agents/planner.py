"""An online Monte-Carlo rollout planner: what a packer that plans, but cannot see the sequence, reaches.

Every decision is taken as online packers take it, from the heightmap and the arriving box only. For each of the
``candidates`` best feasible placements by the height-map score (agents.heuristics.heightmap_score; with an agent,
by its logits), the planner
draws ``samples`` futures of ``horizon`` boxes from the box set's own distribution (not the episode's sequence),
completes the packing on each with the greedy rollouts of the offline search (DBLF and height-map minimisation,
the better of the two, ``agents.search.rollout_volume``; with an agent, its own greedy decisions), and takes the placement with the most volume placed on
average. The same futures are used for every candidate of a state (common random numbers). This is the rollout
algorithm of approximate dynamic programming with the greedy rules as base policies; it is not a bound, but it
is an online packer, so it says what online packing can reach under the rules where the offline search (which
sees the sequence) cannot.

As a policy anywhere ``--policy`` is taken: ``--policy agents.planner:rollout`` (agents.plugin), with the defaults
below; the planner's futures are seeded (``seed``), so a run is reproducible.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.boxes import BoxSet
from agents.grid import GridRules, place
from agents.heuristics import heightmap_score
from agents.search import rollout_volume

__all__ = ["PlannerConfig", "RolloutPlanner", "rollout"]


@dataclass(frozen=True)
class PlannerConfig:
    """candidates: placements evaluated per decision (the best by the height-map score); samples: futures drawn
    per decision; horizon: boxes per future (a rollout also stops at its first box that fits nowhere); seed: the
    futures' generator."""

    candidates: int = 8
    samples: int = 16
    horizon: int = 20
    seed: int = 0

    def __post_init__(self):
        for k in ("candidates", "samples", "horizon"):
            if getattr(self, k) < 1:
                raise ValueError(f"PlannerConfig.{k} must be >= 1, got {getattr(self, k)}")


class RolloutPlanner:
    """``act(heightmap [B, W, L], box [B, 3], mask [B, 2, W, L]) -> actions [B, 3]`` (the plug-in signature)."""

    def __init__(self, box_set: BoxSet, rules: GridRules = GridRules(), config: PlannerConfig = PlannerConfig(),
                 agent=None):
        self.box_set, self.rules, self.cfg, self.agent = box_set, rules, config, agent
        self.W, self.L, self.H = box_set.bin_size
        self.gen = torch.Generator().manual_seed(int(config.seed))

    def _candidates(self, h, box, mask):
        """[B, M] flat placements (r*W*L + x*L + y), the agent's highest logits (without an agent: the best height-map
        scores) first, and whether each is feasible."""
        M = min(self.cfg.candidates, 2 * self.W * self.L)
        if self.agent is not None:  # the agent's own preference: its masked logits, highest first
            allowed = self.agent.allowed(h, box, mask.flatten(1))
            score = -self.agent.actor(h, box)[0].float().masked_fill(~allowed, float("-inf"))
        else:
            score = heightmap_score(h, box, self.H, self.rules)[0].masked_fill(~mask, float("inf")).flatten(1)
        top = score.topk(M, largest=False)
        return top.indices, torch.isfinite(top.values)

    def _agent_choice(self, heightmaps, boxes, H, rules, mask):
        """The agent's greedy decision as a rollout policy (``agents.search.rollout_volume``'s chooser signature)."""
        return self.agent.act(heightmaps, boxes, mask, rotation=rules.rotation), None

    @torch.no_grad()
    def __call__(self, heightmap: torch.Tensor, box: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h, box, mask = heightmap.long().cpu(), box.long().cpu(), mask.bool().cpu()
        B, W, L = h.shape
        out = torch.zeros(B, 3, dtype=torch.long)  # (0, 0, 0) where nothing fits, as the rules answer there
        live = mask.flatten(1).any(1).nonzero(as_tuple=True)[0]
        if live.numel() == 0:
            return out
        h, box, mask = h[live], box[live], mask[live]
        n = live.numel()
        flat, ok = self._candidates(h, box, mask)  # [n, M]
        M, N, K = flat.shape[1], self.cfg.samples, self.cfg.horizon
        r, xy = flat // (W * L), flat % (W * L)
        act = torch.stack([r, xy // L, xy % L], -1)  # [n, M, 3]
        child = place(h.repeat_interleave(M, 0), box.repeat_interleave(M, 0), act.reshape(-1, 3))[0]
        futures = self.box_set.sample(n * N * K, self.gen)[0].reshape(n, N, K, 3)
        maps = child.reshape(n, M, 1, W, L).expand(n, M, N, W, L).reshape(-1, W, L)
        seqs = futures[:, None].expand(n, M, N, K, 3).reshape(-1, K, 3)
        added = rollout_volume(maps, seqs, self.H, self.rules, None if self.agent is None else [self._agent_choice])
        value = added.reshape(n, M, N).double().mean(2)
        value = value.masked_fill(~ok, -1.0)
        best = value.argmax(1)  # ties: the first, i.e. the candidate ranked higher
        out[live] = act[torch.arange(n), best]
        return out


def rollout(box_set: BoxSet, rules: GridRules = GridRules(), device: str = "cpu") -> RolloutPlanner:
    """The plug-in factory (``--policy agents.planner:rollout``): the planner with the defaults of PlannerConfig."""
    return RolloutPlanner(box_set, rules)
