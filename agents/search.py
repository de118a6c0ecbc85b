"""Offline search that sees the whole box sequence: the yardstick online packers are measured against.

Every policy in ``agents.policy`` is online: it sees the arriving box only. This search sees every future box of
an episode (the stream is a pure function of (seed, episode, k)), so on each episode it must do at least as well
as any online packer run on the same sequence. It is built so that it does, episode by episode:

- **Seeds.** The given online packers are run first; the heightmap after each of their placements joins the beam
  at that depth, and each one's final packing is a candidate answer.
- **Ranking by what a partial packing can still reach.** A partial packing is scored by completing it with fast
  greedy rollouts (DBLF and height-map minimisation, the best of the two) on the known remaining boxes: the
  placed volume plus what the rollout adds. Every rollout is a complete, legal packing, so its value is a packing
  the search has found, not an estimate.
- **Sampled rollouts** (``samples > 0``). Per episode, that many height-map-minimisation rollouts that draw each
  placement at random, weighted by ``exp(-extra / (temperature * box volume))`` where ``extra`` is how much more the
  placement adds to the heightmap's sum than the best one; the best of them is one more seed ("sampled").
- **Beam.** At each depth the beam's children (the best ``max_children`` placements by the height-map score, and
  the seeds' states) are deduplicated, completed by the rollouts, and the ``width`` best kept.

The answer per episode is the best complete packing seen: a seed's, a rollout's or a leaf's. It is a lower bound
on what the rules allow for that sequence (and an upper bound on nothing); ``SearchResult.seed_su`` keeps what each
seed packer reached, so the domination can be checked episode by episode.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from agents.boxes import BoxSet, load_box_set
from agents.engine import PackingBatch
from agents.grid import GridRules, footprint_stats_mask, footprints, place
from agents.heuristics import footprint_sums, dblf, heightmap_min, heightmap_score
from agents.stream import BoxStream

ROLLOUTS = {"dblf": dblf, "hm-min": heightmap_min}


@dataclass
class SearchResult:
    """su: best volume SU per episode; boxes: boxes that packing placed; width: beam width; seed_su: per seed packer,
    its own SU on each episode; source: per episode, what found the best packing (a seed's name, or 'search')."""

    su: list[float]
    boxes: list[int]
    width: int
    seed_su: dict[str, list[float]] = field(default_factory=dict)
    source: list[str] = field(default_factory=list)


def trajectories(policy, box_set: BoxSet, episodes: int, seed: int, rules: GridRules) -> list[list[torch.Tensor]]:
    """Heightmaps after each placement of `policy` (an agents.policy callable) on episodes 0..episodes-1."""
    b = PackingBatch(box_set, episodes, seed=seed, rules=rules)
    b.reset()
    out = [[] for _ in range(episodes)]
    alive = torch.ones(episodes, dtype=torch.bool)
    while alive.any():
        res = b.step(policy(b))
        for e in (alive & res.feasible).nonzero(as_tuple=True)[0].tolist():
            out[e].append(b.heightmap[e].clone())
        alive &= ~res.terminated
    return out


def rollout_volume(h: torch.Tensor, seq: torch.Tensor, H: int, rules: GridRules, choosers=None) -> torch.Tensor:
    """Volume the best of the greedy rollouts adds to each map h [n, W, L] placing boxes seq in order: [K, 3] for
    every map, or [n, K, 3] one sequence per map. Each rollout stops at its first box that fits nowhere.

    choosers: the rollout policies, each ``choose(heightmaps, boxes, H, rules, mask=mask) -> (actions [m, 3], ...)``
    (default: DBLF and height-map minimisation)."""
    n = h.shape[0]
    per_map = seq.dim() == 3
    best = torch.zeros(n, dtype=torch.long)
    for choose in (ROLLOUTS.values() if choosers is None else choosers):
        cur, idx = h, torch.arange(n)  # the maps still packing, and which input each one is
        vol = torch.zeros(n, dtype=torch.long)
        for k in range(seq.shape[-2]):
            bx = seq[idx, k] if per_map else seq[k].expand(cur.shape[0], 3).contiguous()
            _, mask = footprint_stats_mask(cur, bx, H, rules)
            fits = mask.flatten(1).any(1)
            if not bool(fits.all()):
                cur, bx, mask, idx = cur[fits], bx[fits], mask[fits], idx[fits]
            if idx.numel() == 0:
                break
            act, _ = choose(cur, bx, H, rules, mask=mask)
            cur = place(cur, bx, act)[0]
            vol[idx] += bx.prod(1)
        best = torch.maximum(best, vol)
    return best


def sampled_rollouts(seq: torch.Tensor, bin_size, rules: GridRules, samples: int, generator: torch.Generator,
                     temperature: float = 1.0) -> list[torch.Tensor]:
    """Heightmaps after each placement of the best of `samples` stochastic height-map-minimisation rollouts on the
    box sequence seq [K, 3] (see the module docstring; the first rollout is greedy hm-min's). Each rollout stops at
    its first box that fits nowhere; ties go to the lowest rollout index."""
    W, L, H = bin_size
    h = torch.zeros(samples, W, L, dtype=torch.long)
    vol = torch.zeros(samples, dtype=torch.long)
    acts = torch.zeros(samples, seq.shape[0], 3, dtype=torch.long)
    idx = torch.arange(samples)  # rollouts still packing
    for k in range(seq.shape[0]):
        bx = seq[k].expand(idx.numel(), 3).contiguous()
        score, mask = heightmap_score(h[idx], bx, H, rules)
        fits = mask.flatten(1).any(1)
        idx, score, mask, bx = idx[fits], score[fits].flatten(1), mask[fits].flatten(1), bx[fits]
        if idx.numel() == 0:
            break
        extra = score - score.masked_fill(~mask, float("inf")).amin(1, keepdim=True)
        logits = (-extra / (temperature * float(seq[k].prod()) * (H + 1))).masked_fill(~mask, float("-inf"))
        a = torch.multinomial(torch.softmax(logits, 1), 1, generator=generator).squeeze(1)
        r, xy = a // (W * L), a % (W * L)
        act = torch.stack([r, xy // L, xy % L], 1)
        if int(idx[0]) == 0:  # rollout 0 is agents.heuristics.heightmap_min's own packing
            act[0] = heightmap_min(h[:1], bx[:1], H, rules)[0][0]
        h[idx] = place(h[idx], bx, act)[0]
        acts[idx, k] = act
        vol[idx] += bx.prod(1)
    # replay the best rollout (its placed boxes are a prefix of seq: vol is monotone in the count)
    best = int(torch.argmax(vol))
    out, cur, placed = [], torch.zeros(1, W, L, dtype=torch.long), 0
    for k in range(seq.shape[0]):
        if placed + int(seq[k].prod()) > int(vol[best]):
            break
        cur = place(cur, seq[k][None], acts[best, k][None])[0]
        placed += int(seq[k].prod())
        out.append(cur[0].clone())
    return out


def _unique_rows(x: torch.Tensor):
    """Distinct [n, W, L] maps and the index of each one's first occurrence."""
    _, inv = torch.unique(x.flatten(1), dim=0, return_inverse=True)
    n = int(inv.max()) + 1
    first = torch.full((n,), x.shape[0], dtype=torch.long).scatter_reduce(0, inv, torch.arange(x.shape[0]), "amin")
    return x[first], first


def _episode(seq: torch.Tensor, vols: list[int], seeds: list[list[torch.Tensor]], bin_size, rules: GridRules,
             width: int, max_children: int) -> tuple[int, int, int]:
    """(best volume, boxes it placed, index of the seed that found it or -1 for the search) of one episode;
    vols[k]: the volume of the sequence's first k boxes."""
    W, L, H = bin_size
    best_k, src = 0, -1
    for i, t in enumerate(seeds):
        if len(t) > best_k:
            best_k, src = len(t), i
    h = torch.zeros(1, W, L, dtype=torch.long)
    for k in range(seq.shape[0]):
        box = seq[k]
        boxes = box.expand(h.shape[0], 3).contiguous()
        stats, mask = footprint_stats_mask(h, boxes, H, rules)
        children = []
        if mask.any():
            area = footprints(boxes).prod(-1)[:, :, None, None]
            added = area * (stats.z.long() + box[2]) - footprint_sums(h, boxes)
            score = (h.flatten(1).sum(1)[:, None, None, None] + added).masked_fill(~mask, torch.iinfo(torch.long).max)
            top = score.flatten().topk(min(int(mask.sum()), max_children), largest=False).indices
            s, a = top // (2 * W * L), top % (2 * W * L)
            r, xy = a // (W * L), a % (W * L)
            children.append(place(h[s], boxes[s], torch.stack([r, xy // L, xy % L], 1))[0])
        children += [t[k][None] for t in seeds if len(t) > k]  # the seeds' states after box k
        if not children:
            break
        child, _ = _unique_rows(torch.cat(children))
        # every child has placed boxes 0..k; complete it on the known rest of the sequence
        value = vols[k + 1] + rollout_volume(child, seq[k + 1:], H, rules)
        top_v = int(value.max())
        if top_v > vols[best_k]:
            best_k = next(j for j in range(len(vols)) if vols[j] == top_v)
            src = -1
        if k + 1 >= seq.shape[0]:
            break
        nxt = seq[k + 1].expand(child.shape[0], 3).contiguous()
        live = footprint_stats_mask(child, nxt, H, rules)[1].flatten(1).any(1)
        if not live.any():
            break
        order = torch.argsort(value.masked_fill(~live, -1), descending=True, stable=True)
        h = child[order[: min(width, int(live.sum()))]]
    return vols[best_k], best_k, src


def oracle_search(box_set: BoxSet | str, episodes: int, seed: int = 0, rules: GridRules = GridRules(), width: int = 16,
                  max_children: int = 512, seed_policies: dict | None = None, progress=None, samples: int = 0,
                  temperature: float = 1.0) -> SearchResult:
    """Best packing found for episodes 0..episodes-1 under `seed`; see the module docstring.

    seed_policies: name -> agents.policy callable, run first and seeded into the search (None: DBLF and hm-min).
    samples: stochastic hm-min rollouts per episode (0: none); their best packing is the seed "sampled", and
    ``seed_su["sampled"]`` its SU. temperature: their spread (module docstring), > 0."""
    if width < 1 or max_children < 1:
        raise ValueError(f"width and max_children must be >= 1, got {width} and {max_children}")
    if samples < 0 or not temperature > 0:
        raise ValueError(f"samples must be >= 0 and temperature > 0, got {samples} and {temperature}")
    bs = load_box_set(box_set) if isinstance(box_set, str) else box_set
    if seed_policies is None:
        from agents.policy import make_policy

        seed_policies = {n: make_policy(n, bs) for n in ("dblf", "hm-min")}
    names = list(seed_policies) + (["sampled"] if samples else [])
    W, L, H = bs.bin_size
    tr = {n: trajectories(p, bs, episodes, seed, rules) for n, p in seed_policies.items()}
    # no sequence is longer than the bin volume over the smallest box volume
    k_max = W * L * H // bs.min_volume() + 1
    stream = BoxStream(bs, seed, "cpu")
    res = SearchResult([], [], width, {n: [] for n in names}, [])
    for e in range(episodes):
        seq, _ = stream.boxes(torch.full((k_max,), e), torch.arange(k_max))
        seeds = [tr[n][e] for n in seed_policies]
        if samples:  # one generator per (seed, episode): an episode's rollouts do not depend on the others
            gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + e)
            seeds.append(sampled_rollouts(seq, bs.bin_size, rules, samples, gen, temperature))
        vols = [0] + seq.prod(1).cumsum(0).tolist()  # volume after k boxes
        v, k, src = _episode(seq, vols, seeds, bs.bin_size, rules, width, max(width, max_children))
        res.su.append(v / (W * L * H))
        res.boxes.append(k)
        res.source.append(names[src] if src >= 0 else "search")
        for n, t in zip(names, seeds):
            res.seed_su[n].append(vols[len(t)] / (W * L * H))
        if progress is not None:
            progress(1)
    return res
