"""The online 3D-BPP grid of the H2RL paper (section III-A), batched in torch.

State: an integer heightmap [B, W, L] (0 = bin floor) and the arriving box (w, l, d) in cells.
Action (r, x, y): r = 1 swaps w and l (90 deg about z); (x, y) is the footprint's corner cell.
The box rests at z = max height under its footprint. A placement is feasible iff the footprint
is inside the bin, z + d <= H, and the rule set's support test passes (``GridRules``): the
paper's test asks that at least ``support`` (default 0.9) of the footprint cells are at height z;
``feasibility="zhao2021"`` is the corner-and-area test of Zhao et al. 2021 (``zhao2021_ok``).
``rotation=False`` blocks r = 1.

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
    "FEASIBILITY",
    "GridRules",
    "as_rules",
    "zhao2021_ok",
    "corner_heights",
    "FootprintStats",
    "footprints",
    "footprint_stats",
    "footprint_stats_mask",
    "feasibility_mask",
    "mask_from_stats",
    "footprint_region",
    "ACTIONS",
    "contact_placements",
    "restrict_actions",
    "place",
    "flat_to_rxy",
    "rxy_to_flat",
]


FEASIBILITY = ("support", "zhao2021")


@dataclass(frozen=True)
class GridRules:
    """The rule set of the grid.

    support: minimum fraction of footprint cells at the resting height z (paper: 0.9); used by
    ``feasibility="support"``. feasibility: ``support`` (the H2RL paper's test) or ``zhao2021``
    (Zhao et al. 2021, ``zhao2021_ok``; ``support`` is then unused). rotation: whether r = 1 is allowed.
    """

    support: float = 0.9
    feasibility: str = "support"
    rotation: bool = True

    def __post_init__(self):
        if not 0.0 < self.support <= 1.0:
            raise ValueError(f"support must be in (0, 1], got {self.support}")
        if self.feasibility not in FEASIBILITY:
            raise ValueError(f"feasibility must be one of {', '.join(FEASIBILITY)}, got {self.feasibility!r}")

    @property
    def plain(self) -> bool:
        """The paper's support test with rotation: the case the compiled kernel decides alone."""
        return self.feasibility == "support" and self.rotation


def as_rules(rules: "GridRules | float") -> GridRules:
    """A GridRules from a GridRules or a bare support ratio (the paper's test with that ratio)."""
    return rules if isinstance(rules, GridRules) else GridRules(support=float(rules))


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


def footprint_stats_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int,
                         support: "GridRules | float" = 0.9):
    """``(footprint_stats(...), feasibility_mask(...))`` in one pass. support: the rules or a support ratio."""
    _check(heightmaps, boxes)
    rules = as_rules(support)
    if grid_kernel.active(heightmaps.device) == "cpp":
        stats, mask = _kernel_stats(heightmaps, boxes, bin_height, rules.support)
        if rules.plain:
            return stats, mask
    else:
        stats = _footprint_stats_torch(heightmaps, boxes)
    return stats, mask_from_stats(stats, boxes, bin_height, rules, heightmaps)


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


def corner_heights(heightmaps: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Heights under the footprint's four corner cells: int16 [B, 2, 4, W, L] in the order (x, y), (x+w'-1, y),
    (x, y+l'-1), (x+w'-1, y+l'-1). Corners that leave the bin are clamped to its edge (those entries are
    outside the bin anyway); a footprint one cell wide has coinciding corners, each counted."""
    B, W, L = heightmaps.shape
    fp = footprints(boxes)  # [B, 2, 2]
    dev = heightmaps.device
    h = heightmaps.to(torch.int16)
    xs = torch.arange(W, device=dev).view(1, 1, W)
    ys = torch.arange(L, device=dev).view(1, 1, L)
    x2 = (xs + fp[:, :, 0, None] - 1).clamp(max=W - 1)  # [B, 2, W]
    y2 = (ys + fp[:, :, 1, None] - 1).clamp(max=L - 1)  # [B, 2, L]
    bi = torch.arange(B, device=dev).view(B, 1, 1, 1)
    x0, y0 = xs.expand(B, 2, W), ys.expand(B, 2, L)
    out = [h[bi, xa[:, :, :, None], ya[:, :, None, :]] for xa, ya in ((x0, y0), (x2, y0), (x0, y2), (x2, y2))]
    return torch.stack(out, 2)


def zhao2021_ok(z: torch.Tensor, count: torch.Tensor, area: torch.Tensor, corners: torch.Tensor) -> torch.Tensor:
    """The support test of Zhao et al. 2021 (alexfrom0815/Online-3D-BPP-DRL, ``envs/bpp0/space.py``,
    ``Space.check_box``), entry for entry; all int tensors broadcast to one shape.

    z: the footprint's maximum height; count: its cells at z; area: footprint cells; corners: [..., 4, ...]
    stacked on dim -3 (``corner_heights``). With rm the highest corner and sc the corners at rm: sc >= 3, and
    count / area > 0.95, or rm == z with sc == 3 and count / area > 0.85, or rm == z with sc == 4 and
    count / area > 0.50. The shares are compared exactly in integers (count * 100 > 95 * area, ...), which
    equals the code's float division for every footprint up to 2**20 cells."""
    rm = corners.amax(-3)
    sc = (corners == rm.unsqueeze(-3)).sum(-3)
    z, count, area = z.to(torch.int32), count.to(torch.int32), area.to(torch.int32)
    top = rm.to(torch.int32) == z
    return (sc >= 3) & ((count * 100 > area * 95) | (top & (sc == 3) & (count * 100 > area * 85))
                        | (top & (sc == 4) & (count * 2 > area)))


def within_bin(stats: FootprintStats, boxes: torch.Tensor, bin_height: int) -> torch.Tensor:
    """Placements inside the bin's walls whose box stays under its lid: bool [B, 2, W, L], the footprint's resting
    height plus the box's height <= bin_height (cells). The geometric part of every rule set's mask."""
    d = boxes[:, 2].to(torch.int16)[:, None, None, None]
    return stats.inside & (stats.z.to(torch.int16) + d <= bin_height)


def mask_from_stats(stats: FootprintStats, boxes: torch.Tensor, bin_height: int, support: "GridRules | float",
                    heightmaps: torch.Tensor | None = None) -> torch.Tensor:
    """Feasible placements from footprint statistics. heightmaps: needed by ``feasibility="zhao2021"``."""
    rules = as_rules(support)
    fp = footprints(boxes)
    ok = within_bin(stats, boxes, bin_height)
    if rules.feasibility == "support":
        area = (fp[..., 0] * fp[..., 1]).to(torch.float64)  # [B, 2]
        need = torch.ceil(area * rules.support - 1e-9).to(torch.int16)[..., None, None]  # count may be uint8: int16
        ok = ok & (stats.count.to(torch.int16) >= need)
    else:
        if heightmaps is None:
            raise ValueError("feasibility zhao2021 reads the corner heights: pass heightmaps to mask_from_stats")
        area = (fp[..., 0] * fp[..., 1])[..., None, None]
        ok = ok & zhao2021_ok(stats.z, stats.count, area, corner_heights(heightmaps, boxes))
    if not rules.rotation:
        ok[:, 1] = False
    return ok


def feasibility_mask(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int,
                     support: "GridRules | float" = 0.9) -> torch.Tensor:
    """Feasible placements: bool [B, 2, W, L]; entry [b, r, x, y] is box b at rotation r, corner (x, y).

    heightmaps: int [B, W, L] in cells; boxes: int [B, 3] (w, l, d); bin_height: H in cells;
    support: the rules (``GridRules``), or a bare ratio: the minimum fraction of footprint cells at the
    resting height.
    """
    return footprint_stats_mask(heightmaps, boxes, bin_height, support)[1]


def inside_bin(boxes: torch.Tensor, W: int, L: int) -> torch.Tensor:
    """Placements whose footprint lies inside the bin: bool [B, 2, W, L] (the bin's geometry alone, no heights)."""
    fp = footprints(boxes)  # [B, 2, 2]: (w', l') per orientation
    xs = torch.arange(W, device=boxes.device).view(1, 1, W, 1)
    ys = torch.arange(L, device=boxes.device).view(1, 1, 1, L)
    return (xs + fp[:, :, 0, None, None] <= W) & (ys + fp[:, :, 1, None, None] <= L)


ACTIONS = ("all", "contact")


def _window_max(h: torch.Tensor, s_max: int, dim: int) -> torch.Tensor:
    """[s_max, B, W, L]: entry s-1 is the max of h over cells i .. i+s-1 along dim (1 or 2); -1 where the window
    leaves the bin."""
    n = h.shape[dim]
    cur, out = h, [h]
    for s in range(2, s_max + 1):
        shifted = torch.full_like(h, -1)
        if s - 1 < n:
            shifted.narrow(dim, 0, n - s + 1).copy_(h.narrow(dim, s - 1, n - s + 1))
        cur = torch.maximum(cur, shifted)
        out.append(cur)
    return torch.stack(out)


def contact_placements(heightmaps: torch.Tensor, boxes: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Placements whose box, resting at z, touches a wall or a taller neighbour along x and along y:
    bool [B, 2, W, L].

    Along x: the footprint's first column is the bin's wall (x = 0) or a cell of the column before it, over the
    footprint's rows, is higher than z; or the same on the far side (x + w' = W, or the column after it). Along y
    the same with rows. These are the corner placements that candidate-based packers act on (corner points,
    empty-maximal-space corners); a box pushed into a corner, against a wall or against a box, never floats in
    the middle of free space. heightmaps: int [B, W, L]; boxes: int [B, 3]; z: resting heights [B, 2, W, L]
    (``FootprintStats.z``; entries outside the bin are ignored)."""
    B, W, L = heightmaps.shape
    dev = heightmaps.device
    h = heightmaps.long()
    fp = footprints(boxes).long()  # [B, 2, 2]
    s_max = int(fp.max()) if B else 1
    along_y = _window_max(h, min(s_max, L), 2).transpose(0, 1)  # [B, S, W, L]: max over y .. y+s-1 at column x
    along_x = _window_max(h, min(s_max, W), 1).transpose(0, 1)  # max over x .. x+s-1 at row y
    b = torch.arange(B, device=dev)
    xs = torch.arange(W, device=dev).view(1, W, 1).expand(B, W, L)
    ys = torch.arange(L, device=dev).view(1, 1, L).expand(B, W, L)
    out = []
    for r in range(2):
        wp, lp = fp[:, r, 0], fp[:, r, 1]
        zr = z[:, r].long()
        col = along_y[b, (lp - 1).clamp(max=L - 1)]  # [B, W, L]: max over the footprint's rows, column x
        row = along_x[b, (wp - 1).clamp(max=W - 1)]  # max over the footprint's columns, row y
        x_far = xs + wp.view(B, 1, 1)  # the column after the footprint
        y_far = ys + lp.view(B, 1, 1)
        left = (xs == 0) | (col.gather(1, (xs - 1).clamp(min=0)) > zr)
        right = (x_far >= W) | (col.gather(1, x_far.clamp(max=W - 1)) > zr)
        back = (ys == 0) | (row.gather(2, (ys - 1).clamp(min=0)) > zr)
        front = (y_far >= L) | (row.gather(2, y_far.clamp(max=L - 1)) > zr)
        out.append((left | right) & (back | front))
    return torch.stack(out, 1)


def restrict_actions(mask: torch.Tensor, heightmaps: torch.Tensor, boxes: torch.Tensor, z: torch.Tensor,
                     actions: str = "all") -> torch.Tensor:
    """The placements a policy chooses from, bool [B, 2, W, L]: ``all`` the feasible ones (mask), ``contact`` the
    feasible ones that ``contact_placements`` allows, or all the feasible ones where none of them does (so a
    state with a feasible placement always keeps one)."""
    if actions == "all":
        return mask
    if actions != "contact":
        raise ValueError(f"actions {actions!r}: use one of {', '.join(ACTIONS)}")
    c = mask & contact_placements(heightmaps, boxes, z)
    none = ~c.flatten(1).any(1)
    if bool(none.any()):
        c[none] = mask[none]
    return c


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
