"""Rule-based packers: the paper's heuristic and its noisy variant (section III-B), and two classic baselines.

All take int64 heightmaps [B, W, L] and boxes [B, 3] and return (actions [B, 3] = (r, x, y), found [B]).
``found`` is False where the box has no feasible placement (the action is then (0, 0, 0)).

Readings the paper leaves open, and what we chose (see docs/grid.md, "Reproducing the paper's heuristic numbers"):
- scan order: ``row`` (default) visits corners (0,0), (0,1), ..., (0,L-1), (1,0), ... (x outer, y inner);
  ``col`` visits y outer, x inner.
- tie between the two orientations' variances: rotation 0 wins.
- variance: population variance of all W*L cells of the heightmap after placement.
- noise: direction uniform over {+x, -x, +y, -y}, shift uniform over {0, 1, 2, 3} cells (``shift_min=0``),
  the shifted corner clamped to the action grid; ``noise_mode="literal"`` executes it as is (an
  infeasible result ends the episode, as any infeasible action does); ``"inside"`` clamps the shift
  so the footprint stays inside the bin, then executes it; ``"fallback"`` keeps the unshifted
  decision when the shifted one is infeasible.
"""
from __future__ import annotations

import torch

from agents.grid import feasibility_mask, footprint_stats_mask, footprints, place

SCANS = ("row", "col")
NOISE_MODES = ("literal", "inside", "fallback")


def _check(name, value, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


def first_feasible(mask: torch.Tensor, scan: str = "row"):
    """First True corner per rotation in scan order: (x [B, 2], y [B, 2], has [B, 2])."""
    _check("scan", scan, SCANS)
    B, _, W, L = mask.shape
    m = mask if scan == "row" else mask.transpose(2, 3)
    flat = m.flatten(2)
    has = flat.any(2)
    first = flat.to(torch.uint8).argmax(2)
    if scan == "row":
        return torch.div(first, L, rounding_mode="floor"), first % L, has
    return first % W, torch.div(first, W, rounding_mode="floor"), has


def heuristic(heightmaps, boxes, bin_height, support=0.9, mask=None, scan="row"):
    """Paper heuristic: per orientation the first feasible corner in scan order; keep the
    orientation whose resulting heightmap has the lower variance."""
    if mask is None:
        mask = feasibility_mask(heightmaps, boxes, bin_height, support)
    B = boxes.shape[0]
    x, y, has = first_feasible(mask, scan)
    var = []
    for r in (0, 1):
        a = torch.stack([torch.full_like(x[:, r], r), x[:, r], y[:, r]], 1)
        new, _ = place(heightmaps, boxes, a)
        v = new.double().flatten(1).var(1, unbiased=False)
        var.append(torch.where(has[:, r], v, torch.full_like(v, float("inf"))))
    r = (var[1] < var[0]).long()
    ar = torch.arange(B, device=boxes.device)
    actions = torch.stack([r, x[ar, r], y[ar, r]], 1)
    found = has.any(1)
    return torch.where(found[:, None], actions, torch.zeros_like(actions)), found


def noisy_heuristic(heightmaps, boxes, bin_height, generator: torch.Generator, support=0.9, mask=None,
                    max_shift=3, shift_min=0, noise_mode="literal", scan="row"):
    """The heuristic's decision shifted in one of four directions by shift_min..max_shift cells."""
    _check("noise_mode", noise_mode, NOISE_MODES)
    if mask is None:
        mask = feasibility_mask(heightmaps, boxes, bin_height, support)
    actions, found = heuristic(heightmaps, boxes, bin_height, support, mask=mask, scan=scan)
    B, _, W, L = mask.shape
    dev = boxes.device
    direction = torch.randint(4, (B,), generator=generator, device=generator.device).to(dev)
    amount = torch.randint(shift_min, max_shift + 1, (B,), generator=generator, device=generator.device).to(dev)
    dx = torch.tensor([1, -1, 0, 0], device=dev)[direction] * amount
    dy = torch.tensor([0, 0, 1, -1], device=dev)[direction] * amount
    if noise_mode == "inside":  # keep the whole footprint inside the bin
        fp = footprints(boxes)[torch.arange(B, device=dev), actions[:, 0]]
        xmax, ymax = W - fp[:, 0], L - fp[:, 1]
    else:
        xmax, ymax = torch.full((B,), W - 1, device=dev), torch.full((B,), L - 1, device=dev)
    nx = torch.minimum((actions[:, 1] + dx).clamp(min=0), xmax)
    ny = torch.minimum((actions[:, 2] + dy).clamp(min=0), ymax)
    shifted = torch.stack([actions[:, 0], nx, ny], 1)
    if noise_mode == "fallback":
        ar = torch.arange(B, device=dev)
        ok = mask[ar, shifted[:, 0], shifted[:, 1], shifted[:, 2]]
        shifted = torch.where(ok[:, None], shifted, actions)
    return torch.where(found[:, None], shifted, actions), found


def _lexi_argmin(score: torch.Tensor, mask: torch.Tensor):
    """argmin over feasible placements of score [B, 2, W, L] (ties: lower z handled by caller's score,
    then the flat order (r, x, y)). Returns (actions [B, 3], found [B])."""
    B, _, W, L = mask.shape
    big = torch.finfo(torch.float64).max
    s = torch.where(mask, score.double(), torch.full_like(score, big, dtype=torch.float64))
    # order r, x, y lexicographically after the score: move r last so bottom-left wins before rotation
    s = s.permute(0, 2, 3, 1).reshape(B, -1)
    flat = s.argmin(1)
    r = flat % 2
    xy = torch.div(flat, 2, rounding_mode="floor")
    found = mask.flatten(1).any(1)
    actions = torch.stack([r, torch.div(xy, L, rounding_mode="floor"), xy % L], 1)
    return torch.where(found[:, None], actions, torch.zeros_like(actions)), found


def dblf(heightmaps, boxes, bin_height, support=0.9, mask=None):
    """Deepest-bottom-left-first (Karabulut & Inceoglu 2004): lowest resting z, then lowest x, then lowest y."""
    stats, own = footprint_stats_mask(heightmaps, boxes, bin_height, support)
    mask = own if mask is None else mask
    return _lexi_argmin(stats.z.long(), mask)


def footprint_sums(heightmaps: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Sum of heights under every footprint: [B, 2, W, L] (0 where the footprint leaves the bin)."""
    B, W, L = heightmaps.shape
    sat = torch.zeros(B, W + 1, L + 1, dtype=torch.long, device=heightmaps.device)
    sat[:, 1:, 1:] = heightmaps.long().cumsum(1).cumsum(2)
    fp = footprints(boxes)
    xs = torch.arange(W, device=heightmaps.device)
    ys = torch.arange(L, device=heightmaps.device)
    out = []
    if B > 1 and bool((boxes == boxes[:1]).all()):  # one box for all maps (search rollouts): 1-D gathers only
        for r in (0, 1):
            x1 = (xs + fp[0, r, 0]).clamp(max=W)
            y1 = (ys + fp[0, r, 1]).clamp(max=L)
            a, b = sat.index_select(1, x1), sat.index_select(1, xs)
            out.append(a.index_select(2, y1) - b.index_select(2, y1) - a.index_select(2, ys) + b.index_select(2, ys))
        return torch.stack(out, 1)
    for r in (0, 1):
        sx, sy = fp[:, r, 0], fp[:, r, 1]
        x1 = (xs[None, :] + sx[:, None]).clamp(max=W)  # [B, W]
        y1 = (ys[None, :] + sy[:, None]).clamp(max=L)
        bi = torch.arange(B, device=heightmaps.device)[:, None, None]
        s = sat[bi, x1[:, :, None], y1[:, None, :]] - sat[bi, xs[None, :, None], y1[:, None, :]] \
            - sat[bi, x1[:, :, None], ys[None, None, :]] + sat[bi, xs[None, :, None], ys[None, None, :]]
        out.append(s)
    return torch.stack(out, 1)


def heightmap_min(heightmaps, boxes, bin_height, support=0.9, mask=None):
    """Height-map minimisation (Wang & Hauser 2019): the placement that adds the least to the sum of the
    heightmap, i.e. minimal box volume plus the void it shadows; ties by deepest-bottom-left."""
    score, own = heightmap_score(heightmaps, boxes, bin_height, support)
    return _lexi_argmin(score, own if mask is None else mask)


def heightmap_score(heightmaps, boxes, bin_height, support=0.9):
    """Height-map minimisation's score of every placement, float64 [B, 2, W, L] (lower is better), and the rules'
    mask: what the placement adds to the heightmap's sum (box volume plus the void it shadows), then its z."""
    stats, mask = footprint_stats_mask(heightmaps, boxes, bin_height, support)
    fp = footprints(boxes)
    area = (fp[..., 0] * fp[..., 1])[:, :, None, None]
    d = boxes[:, 2][:, None, None, None]
    added = area * (stats.z.long() + d) - footprint_sums(heightmaps, boxes)
    # primary: added volume; secondary: z (ranges below W*L*H*... scale keeps it exact in float64)
    return added.double() * (bin_height + 1) + stats.z.double(), mask


RULES = ("heuristic", "noisy-heuristic", "dblf", "hm-min")  # the names rule_policy builds


def rule_policy(name: str, seed: int = 0, reading=None):
    """Batch policy ``policy(batch: agents.engine.PackingBatch) -> actions [B, 3]`` of rule ``name`` (heuristic,
    noisy-heuristic, dblf, hm-min) under ``reading`` (agents.rulesets.HeuristicReading); ``seed`` seeds the noise."""
    from agents.rulesets import HeuristicReading

    reading = reading if reading is not None else HeuristicReading()
    if name not in RULES:
        raise ValueError(f"unknown rule {name!r}: choose one of {', '.join(RULES)}")
    gen = torch.Generator(device="cpu").manual_seed(int(seed) + 7919)

    def run(b) -> torch.Tensor:
        s = b.rules
        if name == "heuristic":
            return heuristic(b.heightmap, b.box, b.H, s, mask=b.mask, scan=reading.scan)[0]
        if name == "noisy-heuristic":
            return noisy_heuristic(b.heightmap, b.box, b.H, gen, s, mask=b.mask, max_shift=reading.max_shift,
                                   shift_min=reading.shift_min, noise_mode=reading.noise_mode, scan=reading.scan)[0]
        if name == "dblf":
            return dblf(b.heightmap, b.box, b.H, s, mask=b.mask)[0]
        return heightmap_min(b.heightmap, b.box, b.H, s, mask=b.mask)[0]

    return run
