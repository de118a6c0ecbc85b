"""One-step lookahead with the learned critic: a planner on top of a trained actor-critic.

At each step the actor proposes its ``k`` most probable feasible placements. Each is placed on a copy
of the heightmap, and the after-state is scored by the critic's expected value over the next box:
the mean of V(after-state, b') over the box set's catalogue (``next_boxes``: uniform over the SKUs,
or over every combination of side lengths, as ``agents.stream`` draws them). A next box with no
feasible placement in the after-state counts as value 0: the episode would end there. The placement
with the highest expected value is taken.

This is not in the paper. It uses only what the agent learned (actor for the candidates, critic for
the values) and what the online setting allows (the catalogue, not the sequence). ``k`` trades the
actor's prior against the critic's judgement; docs/training.md ("Lookahead") says how it was chosen.
"""
from __future__ import annotations

import itertools

import torch

from agents.grid import GridRules, as_rules, feasibility_mask, flat_to_rxy, place


SCORES = ("critic", "fits")


def next_boxes(box_set) -> torch.Tensor:
    """Every box the next arrival can be, int64 [S, 3] in cells, each as likely as the others."""
    if box_set.skus is not None:
        return torch.tensor([s.cells for s in box_set.skus], dtype=torch.long)
    return torch.tensor(list(itertools.product(*box_set.sides)), dtype=torch.long)


class CriticLookahead:
    """Policy that re-ranks an agent's top-``k`` feasible placements by the critic's expected after-state value.

    agent: an ``agents.learned.LearnedAgent`` with an actor; box_set: the catalogue the next box comes from;
    k: candidates per step (>= 1; 1 is the agent's own greedy choice); support: the grid's rules (``GridRules``, or a bare support ratio) used to
    judge whether a next box fits; score: "critic" (the expected critic value) or "fits" (the share of next boxes
    that fit, no critic: the control that shows what the critic adds); chunk: after-state maps scored per call.
    """

    def __init__(self, agent, box_set, k: int = 16, support: GridRules | float = 0.9, score: str = "critic", chunk: int = 4096):
        if k < 1:
            raise ValueError(f"lookahead k must be >= 1, got {k}")
        if score not in SCORES:
            raise ValueError(f"lookahead score {score!r}: choose one of {', '.join(SCORES)}")
        self.score = score
        if agent.actor is None:
            raise ValueError("lookahead needs an agent with an actor (a student or ppo checkpoint), not a teacher")
        self.agent, self.k, self.support, self.chunk = agent, int(k), as_rules(support), int(chunk)
        self.W, self.L, self.H = box_set.bin_size
        self.next = next_boxes(box_set).to(agent.device)

    def value(self, heightmaps: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """The agent's critic (buffer control uses it unchanged)."""
        return self.agent.value(heightmaps, boxes)

    def expected_value(self, heightmaps: torch.Tensor) -> torch.Tensor:
        """Mean over the next box of V(heightmap, b') (score "fits": of 1), 0 where b' does not fit; [N] for
        heightmaps [N, W, L]."""
        S = self.next.shape[0]
        if heightmaps.shape[0] == 0:
            return torch.zeros(0, device=heightmaps.device)
        out = []
        per = max(1, self.chunk // S)
        for i in range(0, heightmaps.shape[0], per):
            hm = heightmaps[i:i + per]
            n = hm.shape[0]
            hh = hm.repeat_interleave(S, 0)
            bb = self.next.repeat(n, 1)
            v = self.agent.value(hh, bb).float() if self.score == "critic" else torch.ones(hh.shape[0], device=hh.device)
            fits = feasibility_mask(hh, bb, self.H, self.support).flatten(1).any(1)
            out.append(torch.where(fits, v, torch.zeros_like(v)).reshape(n, S).mean(1))
        return torch.cat(out)

    @torch.no_grad()
    def act(self, heightmaps: torch.Tensor, boxes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Placement [B, 3] (r, x, y) among the feasible ones (``mask`` bool [B, 2, W, L])."""
        dev = self.agent.device
        hm, box = heightmaps.to(dev), boxes.to(dev)
        B = hm.shape[0]
        logits, _ = self.agent.actor(hm, box)
        logits = logits.masked_fill(~mask.to(dev).reshape(B, -1), float("-inf"))
        k = min(self.k, logits.shape[1])
        top = logits.topk(k, 1)
        ok = torch.isfinite(top.values)  # fewer than k feasible placements
        cand = flat_to_rxy(top.indices.reshape(-1), self.W, self.L).reshape(B, k, 3)
        if k == 1:
            return cand[:, 0]
        after, _ = place(hm.repeat_interleave(k, 0), box.repeat_interleave(k, 0), cand.reshape(-1, 3))
        v = self.expected_value(after).reshape(B, k).masked_fill(~ok, float("-inf"))
        return cand[torch.arange(B, device=dev), v.argmax(1)]

    def __call__(self, *a):
        """policy(batch: PackingBatch) as agents.policy expects, or policy(heightmaps, boxes, mask)."""
        if len(a) == 1:
            return self.act(a[0].heightmap, a[0].box, a[0].mask)
        return self.act(*a)
