"""What one twin episode shares with the grid: its box sequence, its seeds, and how its result is read.

Episode e of a run under seed s packs agents.stream's boxes of episode e (the grid's sequence), in a
twin seeded from (s, e), so an episode can run in any process, in any order, and give the same numbers.
"""
from __future__ import annotations

import numpy as np
import torch

from agents.boxes import BoxSet, Sku, load_box_set

# outcomes after which the cell cannot go on packing as planned: the episode ends, named by the outcome
FATAL = ("toppled", "not_resting", "outside_bin", "dropped", "no_seal", "ik_failed")


def twin_catalogue(bs: BoxSet, clearance_mm: float = 2.0, grammage_kg_m2: float = 0.45,
                   fill_kg_m3: float = 180.0) -> tuple[BoxSet, dict | None]:
    """A physical catalogue for the twin. A catalogue set is returned as is; a side-distribution set
    (env2) gets one SKU per side combination, each side `clearance_mm` [mm] under its cells, with the
    mass model of assets/boxes/env2r.json (board [kg/m^2], fill [kg/m^3]) and env2r's friction.
    Returns (twin box set, {cells: SKU index} or None for a catalogue set)."""
    if bs.skus is not None:
        return bs, None
    skus, index = [], {}
    for w in bs.sides[0]:
        for l in bs.sides[1]:
            for d in bs.sides[2]:
                size = tuple(float(s * bs.cell_mm - clearance_mm) for s in (w, l, d))
                a, b, c = (s / 1000.0 for s in size)
                mass = ((2 * (a * b + a * c + b * c) + a * b) * grammage_kg_m2 + a * b * c * fill_kg_m3) * 1000.0
                index[(w, l, d)] = len(skus)
                skus.append(Sku(f"S{w:02d}-{l:02d}-{d:02d}", size, round(mass), (w, l, d)))
    friction = bs.friction if bs.friction is not None else load_box_set("env2r").friction
    return BoxSet(bs.name + "-phys", bs.bin_size, bs.cell_mm, skus=tuple(skus), friction=friction), index


def episode_sequence(grid_set: BoxSet, seed: int, n: int, sku_of_cells: dict | None, episode: int) -> list[int]:
    """Twin SKU indices of boxes 0..n-1 of `episode` under `seed` (agents.stream, as the grid draws them).
    sku_of_cells: twin_catalogue's index for a side-distribution set, None for a catalogue set."""
    from agents.stream import BoxStream

    cells, sku = BoxStream(grid_set, seed).boxes(torch.full((n,), episode), torch.arange(n))
    if sku_of_cells is None:
        return [int(s) for s in sku]
    return [sku_of_cells[tuple(int(v) for v in c)] for c in cells]


def episode_seeds(seed: int, episode: int) -> tuple[int, int]:
    """(twin seed, depth-noise seed) of `episode` under run seed `seed`."""
    twin_seed, noise_seed = (int(v) for v in np.random.SeedSequence([seed, episode]).generate_state(2))
    return twin_seed % (2 ** 31), noise_seed


def resting_inside(tw, tol) -> list[int]:
    """Placed slots of twin `tw` (twin.task.PackingTwin) whose box rests inside the bin now: centre over the
    bin floor, bottom not under it, tilt under the topple limit, still (twin.outcome.Tolerance)."""
    W, L, _ = tw.box_set.bin_size
    c, o = tw.c, tw.bin_origin
    out = []
    for s in tw.placed:
        pos, R = tw.box_pose(s)
        half = tw.m.geom_size[tw.h.box_geom[s]]
        rel = pos - o
        bottom = rel[2] - float(np.abs(R[2]) @ half)
        tilt = float(np.arccos(np.clip(np.max(np.abs(R[2])), -1, 1)))
        v = float(np.linalg.norm(tw.d.qvel[tw.h.box_dadr[s]:tw.h.box_dadr[s] + 3]))
        if 0 <= rel[0] <= W * c and 0 <= rel[1] <= L * c and bottom > -0.005 and tilt < tol.topple and v < tol.resting_speed:
            out.append(s)
    return out


def executed_su(tw) -> tuple[float, float, int]:
    """(SU in grid cells, SU in physical mm^3, count) of the boxes resting inside the bin."""
    W, L, H = tw.box_set.bin_size
    slots = resting_inside(tw, tw.tolerance)
    cells = sum(int(np.prod(tw.sku(s).cells)) for s in slots)
    mm3 = sum(float(np.prod(tw.sku(s).size_mm)) for s in slots)
    return cells / (W * L * H), mm3 / (W * L * H * tw.box_set.cell_mm ** 3), len(slots)
