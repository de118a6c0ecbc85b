"""The online 3D-BPP grid of the H2RL paper (section III-A), batched in torch.

State: an integer heightmap [B, W, L] (0 = bin floor) and the arriving box (w, l, d) in cells.
Action (r, x, y): r = 1 swaps w and l (90 deg about z); (x, y) is the footprint's corner cell.
The box rests at z = max height under its footprint. A placement is feasible iff the footprint
is inside the bin, z + d <= H, and at least ``support`` (default 0.9) of the footprint cells
are at height z.

Everything here is vectorised over the batch and runs on CPU or CUDA. Footprint statistics
(max height and how many cells reach it) come from separable sliding windows with doubling
tables. On CPU a compiled kernel does this per env (``agents.grid_kernel``, ~8x faster); the
pure-torch path (one pass per distinct footprint shape in the batch) runs on CUDA, or
everywhere with ``BOXTWIN_GRID_KERNEL=torch``. Both give the same numbers, entry for entry.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from agents import grid_kernel

__all__ = [
    "GridRules",
    "FootprintStats",
    "footprints",
    "footprint_stats",
    "footprint_stats_mask",
    "feasibility_mask",
    "mask_from_stats",
    "footprint_region",
    "place",
    "flat_to_rxy",
    "rxy_to_flat",
]


@dataclass(frozen=True)
class GridRules:
    """The rule set of the grid.

    support: minimum fraction of footprint cells at the resting height z (paper: 0.9).
    """

    support: float = 0.9

    def __post_init__(self):
        if not 0.0 < self.support <= 1.0:
            raise ValueError(f"support must be in (0, 1], got {self.support}")


@dataclass
class FootprintStats:
    """Per-placement statistics, each [B, 2, W, L].

    z: resting height (max under the footprint); count: footprint cells at z;
    inside: the footprint lies inside the bin (computed from z when not given).
    Entries with inside False are undefined.
    """

    z: torch.Tensor
    count: torch.Tensor
    _inside: torch.Tensor | None = None

    @property
    def inside(self) -> torch.Tensor:
        if self._inside is None:
            self._inside = self.z != PAD
        return self._inside


def footprints(boxes: torch.Tensor) -> torch.Tensor:
    """Footprint sizes per rotation: [B, 2, 2] with [:, r] = (w', l')."""
    w, l = boxes[:, 0], boxes[:, 1]
    return torch.stack([torch.stack([w, l], -1), torch.stack([l, w], -1)], 1)


PAD = 127  # marks windows that leave the bin; heights are stored as int8


def _combine(m1, c1, m2, c2):
    """Merge (max, count of max) of two disjoint cell sets."""
    m = torch.maximum(m1, m2)
    return m, c1 * (m1 >= m2) + c2 * (m2 >= m1)


def _doubling_tables(m: torch.Tensor, c: torch.Tensor, s_max: int, dim: int):
    """Tables[k] = (max, count) over windows of length 2**k along dim, for 2**k <= s_max."""
    tables = [(m, c)]
    k = 1
    while 2 * k <= s_max:
        pm, pc = tables[-1]
        ln = pm.shape[dim] - k
        tables.append(_combine(pm.narrow(dim, 0, ln), pc.narrow(dim, 0, ln), pm.narrow(dim, k, ln), pc.narrow(dim, k, ln)))
        k *= 2
    return tables


def _sliding(tables, rows: torch.Tensor, s: int, dim: int, size: int):
    """(max, count) over windows of length s along dim for the given rows, padded to length size."""
    n_out = tables[0][0].shape[dim] - s + 1
    acc, off = None, 0
    for level in range(len(tables) - 1, -1, -1):
        step = 1 << level
        if s & step:
            tm, tc = tables[level]
            seg = (tm.index_select(0, rows).narrow(dim, off, n_out), tc.index_select(0, rows).narrow(dim, off, n_out))
            acc = seg if acc is None else _combine(*acc, *seg)
            off += step
    m, c = acc
    pad = [0, 0] * (m.dim() - 1 - dim) + [0, size - n_out]
    return torch.nn.functional.pad(m, pad, value=PAD), torch.nn.functional.pad(c, pad, value=0)


def _pass(m, c, rows_of, sizes, dim, n_virtual):
    """One separable pass: virtual env v reads row rows_of[v] of (m, c) with window sizes[v].

    The output keeps only the window starts any size can use: length size - min(sizes) + 1 along dim."""
    uniq = torch.unique(sizes).tolist()
    tables = _doubling_tables(m, c, int(uniq[-1]), dim)
    shape = list(m.shape)
    shape[0], shape[dim] = n_virtual, m.shape[dim] - int(uniq[0]) + 1
    out_m = torch.empty(shape, dtype=m.dtype, device=m.device)
    out_c = torch.empty(shape, dtype=c.dtype, device=c.device)
    for s in uniq:
        v = (sizes == s).nonzero(as_tuple=True)[0]
        gm, gc = _sliding(tables, rows_of.index_select(0, v), int(s), dim, shape[dim])
        out_m.index_copy_(0, v, gm)
        out_c.index_copy_(0, v, gc)
    return out_m, out_c


def _check(heightmaps: torch.Tensor, boxes: torch.Tensor) -> None:
    if heightmaps.dim() != 3 or boxes.dim() != 2 or boxes.shape != (heightmaps.shape[0], 3):
        raise ValueError(f"expected heightmaps [B, W, L] and boxes [B, 3], got {tuple(heightmaps.shape)} and {tuple(boxes.shape)}")


def _kernel_stats(heightmaps, boxes, bin_height, support):
    z, count, mask, _ = grid_kernel.footprint_mask(heightmaps, boxes, bin_height, support)
    return FootprintStats(z, count), mask


def footprint_stats(heightmaps: torch.Tensor, boxes: torch.Tensor) -> FootprintStats:
    """Resting height and support count of every placement of every box.

    heightmaps: int [B, W, L], values in [0, 126]; boxes: int [B, 3] (w, l, d) in cells.
    """
    _check(heightmaps, boxes)
    if grid_kernel.active(heightmaps.device) == "cpp":
        return _kernel_stats(heightmaps, boxes, PAD, 1.0)[0]
    return _footprint_stats_torch(heightmaps, boxes)


def footprint_stats_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int, support: float = 0.9):
    """``(footprint_stats(...), feasibility_mask(...))`` in one pass."""
    _check(heightmaps, boxes)
    if grid_kernel.active(heightmaps.device) == "cpp":
        return _kernel_stats(heightmaps, boxes, bin_height, support)
    stats = _footprint_stats_torch(heightmaps, boxes)
    return stats, mask_from_stats(stats, boxes, bin_height, support)


def _footprint_stats_torch(heightmaps: torch.Tensor, boxes: torch.Tensor) -> FootprintStats:
    B, W, L = heightmaps.shape
    fp = footprints(boxes).transpose(0, 1).reshape(2 * B, 2).clamp(min=1)  # virtual env v = r * B + b
    sx, sy = fp[:, 0], fp[:, 1]
    fits = (sx <= W) & (sy <= L)
    sx, sy = torch.where(fits, sx, torch.ones_like(sx)), torch.where(fits, sy, torch.ones_like(sy))
    h = heightmaps.to(torch.int8)
    ar = torch.arange(2 * B, device=h.device)
    # along y (dim 2): the two rotations read the same heightmap row b with windows l and w
    m, c = _pass(h, torch.ones_like(h), ar % B, sy, 2, 2 * B)
    # along x (dim 1): counts reach the footprint area
    cdt = torch.uint8 if int((sx * sy).max()) <= 255 else torch.int16
    m, c = _pass(m, c.to(cdt), ar, sx, 1, 2 * B)
    pad = [0, L - m.shape[2], 0, W - m.shape[1]]
    m = torch.nn.functional.pad(m, pad, value=PAD)
    c = torch.nn.functional.pad(c, pad, value=0)
    inside = (m != PAD) & fits[:, None, None]
    shape = (2, B, W, L)
    return FootprintStats(
        m.reshape(shape).transpose(0, 1),
        c.reshape(shape).transpose(0, 1),
        inside.reshape(shape).transpose(0, 1),
    )


def mask_from_stats(stats: FootprintStats, boxes: torch.Tensor, bin_height: int, support: float) -> torch.Tensor:
    fp = footprints(boxes)
    area = (fp[..., 0] * fp[..., 1]).to(torch.float64)  # [B, 2]
    need = torch.ceil(area * support - 1e-9).to(torch.int16)[..., None, None]  # count may be uint8: compare in int16
    d = boxes[:, 2].to(torch.int16)[:, None, None, None]
    return stats.inside & (stats.z.to(torch.int16) + d <= bin_height) & (stats.count.to(torch.int16) >= need)


def feasibility_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int, support: float = 0.9) -> torch.Tensor:
    """Feasible placements: bool [B, 2, W, L]; entry [b, r, x, y] is box b at rotation r, corner (x, y).

    heightmaps: int [B, W, L] in cells; boxes: int [B, 3] (w, l, d); bin_height: H in cells;
    support: minimum fraction of footprint cells at the resting height.
    """
    return footprint_stats_mask(heightmaps, boxes, bin_height, support)[1]


def inside_bin(boxes: torch.Tensor, W: int, L: int) -> torch.Tensor:
    """Placements whose footprint lies inside the bin: bool [B, 2, W, L] (the bin's geometry alone, no heights)."""
    fp = footprints(boxes)  # [B, 2, 2]: (w', l') per orientation
    xs = torch.arange(W, device=boxes.device).view(1, 1, W, 1)
    ys = torch.arange(L, device=boxes.device).view(1, 1, 1, L)
    return (xs + fp[:, :, 0, None, None] <= W) & (ys + fp[:, :, 1, None, None] <= L)


def flat_to_rxy(action: torch.Tensor, W: int, L: int) -> torch.Tensor:
    """Flat index a = r*W*L + x*L + y -> [.., 3] (r, x, y)."""
    r = torch.div(action, W * L, rounding_mode="floor")
    rem = action - r * W * L
    x = torch.div(rem, L, rounding_mode="floor")
    return torch.stack([r, x, rem - x * L], -1)


def rxy_to_flat(rxy: torch.Tensor, W: int, L: int) -> torch.Tensor:
    return rxy[..., 0] * W * L + rxy[..., 1] * L + rxy[..., 2]


def footprint_region(boxes: torch.Tensor, actions: torch.Tensor, W: int, L: int) -> torch.Tensor:
    """bool [B, W, L]: the cells covered by each box placed at (r, x, y)."""
    fp = footprints(boxes)
    b = torch.arange(boxes.shape[0], device=boxes.device)
    sx, sy = fp[b, actions[:, 0], 0], fp[b, actions[:, 0], 1]
    xs = torch.arange(W, device=boxes.device)[None, :]
    ys = torch.arange(L, device=boxes.device)[None, :]
    x, y = actions[:, 1:2], actions[:, 2:3]
    inx = (xs >= x) & (xs < x + sx[:, None])
    iny = (ys >= y) & (ys < y + sy[:, None])
    return inx[:, :, None] & iny[:, None, :]


def place(heightmaps: torch.Tensor, boxes: torch.Tensor, actions: torch.Tensor):
    """Drop each box at (r, x, y): returns (new heightmaps [B, W, L], resting z [B]).

    No feasibility check: callers mask first.
    """
    B, W, L = heightmaps.shape
    region = footprint_region(boxes, actions, W, L)
    z = torch.where(region, heightmaps, torch.zeros_like(heightmaps)).flatten(1).amax(1)
    top = (z + boxes[:, 2]).to(heightmaps.dtype)
    return torch.where(region, top[:, None, None], heightmaps), z
