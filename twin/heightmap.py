"""The exact ("true") heightmap of the bin from box poses in physics, and the cell rule it shares with perception.

Cell rule (used by both this module and ``twin.perception``):

* Each cell ``(i, j)`` is split into ``sub x sub`` sub-cells. A sub-cell's height is the top surface over
  it (here: sampled at the sub-cell centre; in perception: the mean of the points seen in it).
* The cell's height is the ``quantile`` (default the median) of its sub-cell heights: the surface that covers
  most of the cell. Box side faces seen in perspective, wall faces and single outliers fill at most a row of
  sub-cells and do not move it.
* The height ``h`` in [m] becomes an integer level ``n = floor((h + below_m) / c)``, clipped to ``[0, H]``:
  a surface reads as level ``n`` when it lies in ``[n c - below_m, n c + c - below_m)``; a surface under
  ``floor_m`` reads as the floor (level 0).
  Physical env2r boxes are 1-3 mm under their grid size (whole mm), so a stack's top sits ``s`` whole mm
  under the sum of its cells: s = 1-3 for one box, 2-6 for two, 3-9 for three (7 for most three-box
  stacks). ``below_m = 7.5 mm`` puts every boundary half-way between whole-mm surfaces: stacks with
  s <= 7 read as the grid's sum of cells, the way the grid planned them, 0.5 mm clear of the boundary
  where the camera is nearest and its noise smallest; a single box (s <= 3) sits 4.5-6.5 mm under the next
  level, the margin the noisier far surfaces need. A stack short by 8 mm or more reads one level lower: that
  is where its top physically is. ``floor_m = 5 mm`` keeps the floor's own depth noise (cell sd 1.3 mm at
  1 m) at level 0; no box is under 48 mm, so nothing real lies between.
  Chosen by measurement on 176 frames of twin episodes (``python -m eval.bench_cell_rule``): the earlier rule
  (below_m = 7 mm, no floor band) put the boundary exactly on the s = 7 stacks, and noise flipped them.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.camera import CameraError, site_pose

BIN_SITE = "bin_origin"


class HeightmapError(ValueError):
    """A heightmap request that cannot be served; the message names the problem and the fix."""


@dataclass(frozen=True)
class CellRule:
    """How heights become integer cells.

    bin_cells: (W, L, H) in cells; cell_m: cell pitch in [m]; sub: sub-cells per cell side;
    quantile: of the sub-cell heights that gives the cell's height, in (0, 1);
    below_m: a surface up to this far under a level still reads as that level, in [m];
    floor_m: a surface lower than this over the floor reads as the floor, in [m].
    """

    bin_cells: tuple[int, int, int]
    cell_m: float = 0.010
    sub: int = 5
    quantile: float = 0.5
    below_m: float = 0.0075
    floor_m: float = 0.005

    def __post_init__(self):
        if len(self.bin_cells) != 3 or min(self.bin_cells) <= 0:
            raise HeightmapError(f"bin_cells must be three positive cell counts (W, L, H), got {self.bin_cells!r}")
        if not self.cell_m > 0 or self.sub < 1:
            raise HeightmapError(f"cell_m must be > 0 and sub >= 1, got cell_m={self.cell_m} sub={self.sub}")
        if not 0 < self.quantile < 1 or not 0 <= self.below_m < self.cell_m:
            raise HeightmapError(f"quantile must be in (0, 1) and below_m in [0, cell_m), got {self.quantile}, {self.below_m}")
        if not 0 <= self.floor_m < self.cell_m:
            raise HeightmapError(f"floor_m must be in [0, cell_m), got {self.floor_m}")

    @classmethod
    def from_box_set(cls, box_set, **kw) -> "CellRule":
        """Rule for an ``agents.boxes.BoxSet`` (its bin size and cell pitch)."""
        return cls(tuple(box_set.bin_size), box_set.cell_mm / 1000.0, **kw)

    @property
    def sub_m(self) -> float:
        return self.cell_m / self.sub

    def levels(self, height_m: np.ndarray) -> np.ndarray:
        """Integer levels int64 of heights in [m] (NaN -> 0)."""
        h = np.nan_to_num(np.asarray(height_m, np.float64), nan=0.0)
        n = np.floor((h + self.below_m) / self.cell_m + 1e-9)
        n = np.where(h < self.floor_m, 0, n)
        return np.clip(n, 0, self.bin_cells[2]).astype(np.int64)

    def cell_heights(self, sub_heights: np.ndarray) -> np.ndarray:
        """Cell heights [W, L] in [m] from sub-cell heights [W*sub, L*sub] (NaN = unseen, ignored; all NaN -> NaN)."""
        W, L, _ = self.bin_cells
        s = self.sub
        blocks = np.sort(sub_heights.reshape(W, s, L, s).transpose(0, 2, 1, 3).reshape(W, L, s * s), axis=-1)
        n = np.sum(~np.isnan(blocks), axis=-1)  # NaNs sort last
        pos = np.maximum(n - 1, 0) * self.quantile
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
        a = np.take_along_axis(blocks, lo[..., None], -1)[..., 0]
        b = np.take_along_axis(blocks, hi[..., None], -1)[..., 0]
        out = a + (pos - lo) * (b - a)
        return np.where(n > 0, out, np.nan)


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes in the bin frame: centres [N, 3] in [m], rotations [N, 3, 3] (box -> bin), half_sizes [N, 3] in [m]."""

    centres: np.ndarray
    rotations: np.ndarray
    half_sizes: np.ndarray

    def __len__(self) -> int:
        return len(self.centres)


def box_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms taken as packing boxes: box-type geoms on a body that has, or hangs rigidly from one
    that has, a free joint (composer puts the free joint on an attachment frame above the box's body)."""
    free_bodies = {int(model.jnt_bodyid[j]) for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
    return np.array([g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                     and int(model.body_weldid[model.geom_bodyid[g]]) in free_bodies], dtype=np.int64)


def boxes_from_physics(model: mujoco.MjModel, data: mujoco.MjData, geoms=None, bin_site: str = BIN_SITE) -> Boxes:
    """Box geoms' current poses in the bin frame (site ``bin_site``); geoms: ids or names, default ``box_geoms``."""
    if geoms is None:
        ids = box_geoms(model)
    else:
        ids = []
        for g in geoms:
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) if isinstance(g, str) else int(g)
            if gid < 0 or gid >= model.ngeom:
                raise HeightmapError(f"no geom {g!r} in the model; pass geom ids or names of the boxes")
            if model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_BOX:
                raise HeightmapError(f"geom {g!r} is not a box; the true heightmap only handles box geoms")
            ids.append(gid)
        ids = np.array(ids, dtype=np.int64)
    try:
        T_wb = site_pose(model, data, bin_site)
    except CameraError as e:
        raise HeightmapError(str(e) + "; the bin needs a site at its inner floor corner (CONVENTIONS.md)") from None
    R_bw = T_wb[:3, :3].T
    c = (data.geom_xpos[ids] - T_wb[:3, 3]) @ R_bw.T
    R = np.einsum("ij,njk->nik", R_bw, data.geom_xmat[ids].reshape(-1, 3, 3))
    return Boxes(c, R, model.geom_size[ids].copy())


def surface_heights(boxes: Boxes, rule: CellRule) -> np.ndarray:
    """Top-surface height [W*sub, L*sub] in [m] at each sub-cell centre (0 = floor) from oriented boxes.

    Exact vertical-line/box intersection (slab method) for any orientation; boxes wholly under the floor are ignored.
    """
    W, L, _ = rule.bin_cells
    s = rule.sub_m
    x = (np.arange(W * rule.sub) + 0.5) * s
    y = (np.arange(L * rule.sub) + 0.5) * s
    X, Y = np.meshgrid(x, y, indexing="ij")
    top = np.zeros(X.shape)
    for c, R, h in zip(boxes.centres, boxes.rotations, boxes.half_sizes):
        # line p(t) = (X, Y, t); in the box frame o + t d with d = R^T e_z
        d = R[2, :]
        ox = R[0, 0] * (X - c[0]) + R[1, 0] * (Y - c[1]) - R[2, 0] * c[2]
        oy = R[0, 1] * (X - c[0]) + R[1, 1] * (Y - c[1]) - R[2, 1] * c[2]
        oz = R[0, 2] * (X - c[0]) + R[1, 2] * (Y - c[1]) - R[2, 2] * c[2]
        tmin = np.full(X.shape, -np.inf)
        tmax = np.full(X.shape, np.inf)
        for o, dk, hk in ((ox, d[0], h[0]), (oy, d[1], h[1]), (oz, d[2], h[2])):
            if abs(dk) < 1e-12:
                inside = np.abs(o) <= hk
                tmin = np.where(inside, tmin, np.inf)
                continue
            t1 = (-hk - o) / dk
            t2 = (hk - o) / dk
            tmin = np.maximum(tmin, np.minimum(t1, t2))
            tmax = np.minimum(tmax, np.maximum(t1, t2))
        hit = tmin <= tmax
        top = np.where(hit, np.maximum(top, tmax), top)
    return top


@dataclass(frozen=True)
class TrueHeightmap:
    """heightmap: int64 [W, L] levels; height_m: float [W, L] cell heights in [m]; sub_m: [W*sub, L*sub] in [m]."""

    heightmap: np.ndarray
    height_m: np.ndarray
    sub_m: np.ndarray


def true_heightmap(boxes: Boxes, rule: CellRule) -> TrueHeightmap:
    """The exact heightmap of oriented boxes under ``rule``."""
    sub = surface_heights(boxes, rule)
    h = rule.cell_heights(sub)
    return TrueHeightmap(rule.levels(h), h, sub)


def true_heightmap_from_physics(model: mujoco.MjModel, data: mujoco.MjData, rule: CellRule, geoms=None,
                                bin_site: str = BIN_SITE) -> TrueHeightmap:
    """The exact heightmap of the box geoms in ``data`` (poses after ``mj_forward``/stepping)."""
    return true_heightmap(boxes_from_physics(model, data, geoms, bin_site), rule)
