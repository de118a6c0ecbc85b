"""Perception: a D435i depth image -> the integer heightmap of the bin the agent sees.

depth [m] -> camera-frame points (intrinsics) -> bin frame (``T_bin_cam`` from a ``boxtwin.calibration/1``
file, or from the camera mount in the model) -> sub-cell means -> per-cell quantile (the rule of
``twin.heightmap.CellRule``) -> holes filled (from the previous frame where given) -> integer levels.

Only the image crop that can see the bin volume is processed. The bin's inner edge is inset by
``inset_m`` = 2 mm: on clean depth 0.1 mm keeps the inner wall faces out of the border cells, but axial
noise moves wall-face points up to ~2 mm into the bin (sigma ~0.5 mm horizontally at the default noise),
and one sub-cell row of wall heights next to a shadowed floor would otherwise read as the wall.
Points higher than ``above_m`` over the rim (an arm over the bin) are dropped.

Cells with fewer than ``min_sub`` seen sub-cells (default 6 of 25: more than the one row a box's vertical
face can fill) are holes. Each connected hole region takes the lowest
seen cell on its border: holes in a downward stereo view are shadows of a nearer, taller surface
(perspective, or the right imager's view), so the hidden surface is taken as the low side of the step.
That is exact for a shadowed floor or a dropout on a flat top, and low for a terrace hidden behind a
taller stack, which no single view can see. Within an episode, pass the previous frame's result as
``prior``: a hole then keeps the height last seen there.

``python -m twin.perception --default-calibration`` writes ``assets/calibration/default.json`` from the
shipped cell's camera mount.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np
from scipy import ndimage

from agents.jsonfile import JsonFileError, read_json
from twin.camera import DEPTH_CAMERA, CameraError, Intrinsics, camera_pose, site_pose
from twin.heightmap import BIN_SITE, CellRule

SCHEMA = "boxtwin.calibration/1"
SUB_STATS = ("mean", "max")
DEFAULT_CALIBRATION = Path(__file__).resolve().parent.parent / "assets" / "calibration" / "default.json"


CELL_BIN_MM = (300.0, 300.0, 300.0)  # inner bin of the shipped cell, assets/cell/cell.xml


class CameraFailure(RuntimeError):
    """A depth frame perception cannot read: the camera sees too little of the bin, or its depth is not in metres.
    The message names what was measured."""


# share of the bin's sub-cells with a depth point below which a frame is refused (Perception); twin frames of env2r
# episodes see 0.67-0.71 with the default and the high noise preset
MIN_SEEN = 0.2
MAX_FRAMES = 10  # frames fused per decision at most: 10 at the D435i's 30 fps are a third of a second
MAX_DEPTH_M = 20.0  # [m] a median valid depth above this is not metres (a D435i reads at most ~10 m)
# The plan anchor's default reach, as a share of the catalogue's cell: just under half a cell, so a perceived height
# is never drawn to a neighbouring level (docs/main-job.md, "Plan anchor": 4.9 mm for env2r's 10 mm cells).
ANCHOR_SHARE = 0.49


def plan_anchor_mm(cell_mm: float, anchor_mm: float | None = None) -> float:
    """The plan anchor's reach [mm] for a catalogue of `cell_mm` cells: `anchor_mm`, or ANCHOR_SHARE of a cell when
    None. ValueError (the message completes "--anchor ...") where it is not in [0, half a cell)."""
    anchor = ANCHOR_SHARE * cell_mm if anchor_mm is None else float(anchor_mm)
    if not 0 <= anchor < cell_mm / 2:
        raise ValueError(f"must be in [0, {cell_mm / 2:g}) mm (under half a cell; 0 = off), got {anchor:g}")
    return anchor


# The region anchor's default band, as a share of the catalogue's cell (twin.perception.Perception region_m): a cell
# within a cell height of its region's median reads the region's level (docs/main-job.md, "Region anchor").
REGION_SHARE = 1.0


def plan_region_mm(cell_mm: float, region_mm: float | None = None, anchor_mm: float = 1.0,
                   anchor_flag: str = "--anchor") -> float:
    """The region anchor's band [mm]: `region_mm`, or REGION_SHARE of a cell when None (0 when the plan anchor is
    off). ValueError (the message completes "--region ...") where it is not in [0, two cells) or it is on without
    the plan anchor."""
    region = (REGION_SHARE * cell_mm if anchor_mm > 0 else 0.0) if region_mm is None else float(region_mm)
    if not 0 <= region < 2 * cell_mm:
        raise ValueError(f"must be in [0, {2 * cell_mm:g}) mm (under two cells; 0 = off), got {region:g}")
    if region > 0 and anchor_mm <= 0:
        raise ValueError(f"{region:g} needs the plan anchor on ({anchor_flag} > 0)")
    return region


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message names the problem and the fix."""


@dataclass(frozen=True)
class Calibration:
    """What perception needs from a calibration.

    intrinsics: the depth camera's; T_bin_cam: 4x4, OpenCV camera frame -> bin frame (metres);
    T_base_cam: 4x4 robot base <- camera, or None; noise: the fitted noise block (NoiseSpec keys) or None;
    source: "twin" | "real"; path: the file it came from, or None; bin_mm: inner size (W, L, H) [mm] of the
    bin T_bin_cam was measured for (files without it: the shipped cell's, CELL_BIN_MM).
    """

    intrinsics: Intrinsics
    T_bin_cam: np.ndarray
    T_base_cam: np.ndarray | None = None
    noise: dict | None = None
    source: str = "twin"
    method: str = ""
    path: str | None = None
    bin_mm: tuple[float, float, float] = CELL_BIN_MM

    def to_dict(self, created: str | None = None, residuals: dict | None = None, inputs: dict | None = None) -> dict:
        return {
            "schema": SCHEMA,
            "created": created or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "method": self.method, "source": self.source,
            "camera": self.intrinsics.to_dict(),
            "T_bin_cam": np.asarray(self.T_bin_cam).tolist(),
            "T_base_cam": None if self.T_base_cam is None else np.asarray(self.T_base_cam).tolist(),
            "bin_mm": [float(v) for v in self.bin_mm],
            "noise": self.noise, "residuals": residuals or {}, "inputs": inputs or {},
        }


def _rigid(src: str, key: str, v) -> np.ndarray:
    try:
        T = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        T = None
    if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CalibrationError(f"calibration {src}: '{key}' must be a 4x4 row-major matrix of numbers")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise CalibrationError(f"calibration {src}: '{key}' is not a rigid transform (rotation not orthonormal or last row != 0 0 0 1)")
    return T


def parse_calibration(doc, src: str = "<dict>", path: str | None = None) -> Calibration:
    """Validate a decoded calibration object; raises CalibrationError naming the bad entry."""
    if not isinstance(doc, dict):
        raise CalibrationError(f"calibration {src}: top level must be a JSON object")
    if doc.get("schema") != SCHEMA:
        raise CalibrationError(f"calibration {src}: schema is {doc.get('schema')!r}, expected {SCHEMA!r}")
    cam = doc.get("camera")
    need = ("width", "height", "fx", "fy", "cx", "cy")
    if not isinstance(cam, dict) or any(k not in cam for k in need):
        raise CalibrationError(f"calibration {src}: 'camera' needs {', '.join(need)} (and optional dist)")
    try:
        intr = Intrinsics.from_dict(cam)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"calibration {src}: bad 'camera' block ({e})") from None
    if intr.width <= 0 or intr.height <= 0 or not (intr.fx > 0 and intr.fy > 0):
        raise CalibrationError(f"calibration {src}: camera size and focal lengths must be positive")
    if "T_bin_cam" not in doc:
        raise CalibrationError(f"calibration {src}: missing 'T_bin_cam' (4x4, camera -> bin)")
    T_bin_cam = _rigid(src, "T_bin_cam", doc["T_bin_cam"])
    T_base_cam = None if doc.get("T_base_cam") is None else _rigid(src, "T_base_cam", doc["T_base_cam"])
    noise = doc.get("noise")
    if noise is not None and not isinstance(noise, dict):
        raise CalibrationError(f"calibration {src}: 'noise' must be an object of noise keys or null")
    bin_mm = doc.get("bin_mm", CELL_BIN_MM)
    try:
        bin_mm = tuple(float(v) for v in bin_mm)
    except (TypeError, ValueError):
        bin_mm = ()
    if len(bin_mm) != 3 or not all(np.isfinite(v) and v > 0 for v in bin_mm):
        raise CalibrationError(f"calibration {src}: 'bin_mm' must be the bin's inner [W, L, H] in mm, three positive numbers")
    return Calibration(intr, T_bin_cam, T_base_cam, noise, str(doc.get("source", "twin")), str(doc.get("method", "")), path,
                       bin_mm)


def bin_mismatch(calibration: Calibration, box_set) -> str | None:
    """Why `calibration` cannot read `box_set`'s bin (an agents.boxes.BoxSet), or None when the inner sizes agree;
    the caller adds the fix in its own terms (a flag, an option)."""
    cal_bin = tuple(float(v) for v in calibration.bin_mm)
    box_bin = tuple(float(n * box_set.cell_mm) for n in box_set.bin_size)
    if cal_bin == box_bin:
        return None
    mm = lambda b: " x ".join(f"{v:g}" for v in b)  # noqa: E731
    return (f"its bin is {mm(box_bin)} mm, the cell's calibration ({calibration.path or 'default'}) is for a "
            f"{mm(cal_bin)} mm bin")


def load_calibration(path: str | Path | None = None) -> Calibration:
    """Read a ``boxtwin.calibration/1`` JSON file (default: the shipped ``assets/calibration/default.json``)."""
    p = Path(path) if path is not None else DEFAULT_CALIBRATION
    if not p.is_file():
        raise CalibrationError(f"calibration file {p} not found; pass an existing file or write one with `python -m calibration.run --out FILE`")
    try:
        doc = read_json(p)
    except JsonFileError as e:
        raise CalibrationError(f"calibration file {p}: {e}; fix it or write one with `python -m calibration.run --out FILE`") from None
    return parse_calibration(doc, str(p), str(p))


def write_calibration(cal: Calibration, path: str | Path, **kw) -> Path:
    """Write ``cal`` atomically (tmp file + os.replace); kw go to ``Calibration.to_dict``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(cal.to_dict(**kw), indent=2) + "\n")
    os.replace(tmp, p)
    return p


def calibration_from_model(model: mujoco.MjModel, data: mujoco.MjData, camera: str = DEPTH_CAMERA,
                           bin_site: str = BIN_SITE, base_body: str | None = None) -> Calibration:
    """The exact calibration of a scene: intrinsics MuJoCo renders with and the camera's pose w.r.t. ``bin_site``.

    base_body: name of the robot base body for ``T_base_cam``, or None. Call after ``mj_forward``.
    """
    T_wc = camera_pose(model, data, camera)
    T_wb = site_pose(model, data, bin_site)
    T_base = None
    if base_body is not None:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_body)
        if bid < 0:
            raise CameraError(f"no body named {base_body!r} for T_base_cam")
        T = np.eye(4)
        T[:3, :3] = data.xmat[bid].reshape(3, 3)
        T[:3, 3] = data.xpos[bid]
        T_base = np.linalg.inv(T) @ T_wc
    return Calibration(Intrinsics.from_model(model, camera), np.linalg.inv(T_wb) @ T_wc, T_base,
                       method="known camera mount in the MJCF model (no estimation)", source="twin")


@dataclass(frozen=True)
class PerceivedHeightmap:
    """heightmap: int64 [W, L] levels; height_m: float [W, L] in [m] after filling;
    filled: bool [W, L] cells that were holes; seen_fraction: share of the cells' sub-cells that had points."""

    heightmap: np.ndarray
    height_m: np.ndarray
    filled: np.ndarray
    seen_fraction: float


class Perception:
    """Depth image -> heightmap for one camera calibration and one bin.

    calibration: intrinsics and T_bin_cam; rule: the cell rule shared with the true heightmap;
    inset_m: inset of the bin's inner edge in [m]; above_m: points higher than this over the rim are dropped [m];
    min_sub: seen sub-cells a cell needs not to be a hole: 6 of 25, more than one row, since a cell whose top
        is hidden can still show one row of a box's vertical face (measured: with 3, one such cell in 99
        clean packing frames read 46 mm low, ``eval.bench_perception --scene sequence --noise none``);
    sub_stat: "mean" (default) or "max" of the points in a sub-cell (see ``sub_heights``);
    min_seen: a frame in which fewer of the bin's sub-cells have a depth point raises ``CameraFailure`` (so does
        depth that is not in metres), instead of reading as an empty bin or returning the prior;
    anchor_m: [m] with an ``expected`` map (the levels the cell's own plan has built), a cell whose height is
        within this of its expected level reads that level; further off it reads by the rule. 0: off. A carton
        top a few mm over its nominal height then does not read a level up where the plan put it;
    region_m: [m] with the anchor on: each region of the ``expected`` map (4-connected cells of one expected level,
        the floor included) reads as one surface. Its median height gives the region's level (the expected level
        where the median is within ``anchor_m`` of it, else the rule's level of the median), and every cell of the
        region within ``region_m`` of that median reads it; a cell further off reads by itself (a displaced or
        toppled box). 0: off, each cell is anchored on its own. A carton top bulged a few mm over its nominal
        height then reads one level, not a patchwork of two where noise straddles the anchor's edge (see
        ``anchor_regions``);
    opening: remove isolated raised cells with a 2x2 grayscale opening of the levels (see ``open_levels``).
        Off by default here; the main job turns it on (eval.real_sim --opening): in the ideal cell it is within
        noise, in the real cell it removes the line a displaced carton's edge leaves (docs/main-job.md).
    """

    def __init__(self, calibration: Calibration, rule: CellRule, inset_m: float = 0.002, above_m: float = 0.05, min_sub: int = 6,
                 opening: bool = False, sub_stat: str = "mean", min_seen: float = MIN_SEEN, anchor_m: float = 0.0,
                 region_m: float = 0.0):
        if sub_stat not in SUB_STATS:
            raise CalibrationError(f"sub_stat {sub_stat!r}: choose one of {', '.join(SUB_STATS)}")
        self.sub_stat = sub_stat
        if not 0 <= anchor_m < rule.cell_m / 2:
            raise CalibrationError(f"anchor_m {anchor_m}: give 0 (off) up to under half a cell ({rule.cell_m / 2} m)")
        self.anchor_m = float(anchor_m)
        if not 0 <= region_m < rule.cell_m * 2:
            raise CalibrationError(f"region_m {region_m}: give 0 (off) up to under two cells ({rule.cell_m * 2} m)")
        self.region_m = float(region_m)
        self.cal = calibration
        self.opening = opening
        self.rule = rule
        self.inset_m = inset_m
        self.min_sub = min_sub
        self.min_seen = float(min_seen)
        intr = calibration.intrinsics
        W, L, H = rule.bin_cells
        c = rule.cell_m
        self._size = (W * c, L * c)
        self._zmax = H * c + above_m
        # image crop that sees the bin volume
        T_cb = np.linalg.inv(calibration.T_bin_cam)
        corners = np.array([[x, y, z] for x in (0, W * c) for y in (0, L * c) for z in (0, H * c + above_m)])
        pc = corners @ T_cb[:3, :3].T + T_cb[:3, 3]
        if np.any(pc[:, 2] <= 0.01):
            raise CalibrationError("the bin is not in front of the camera under this calibration's T_bin_cam; check the transform's direction (camera -> bin)")
        uv = intr.project(pc)
        pad = 4  # px, also covers a small fitted lens distortion
        u0 = int(np.clip(np.floor(uv[:, 0].min()) - pad, 0, intr.width))
        u1 = int(np.clip(np.ceil(uv[:, 0].max()) + pad, 0, intr.width))
        v0 = int(np.clip(np.floor(uv[:, 1].min()) - pad, 0, intr.height))
        v1 = int(np.clip(np.ceil(uv[:, 1].max()) + pad, 0, intr.height))
        if u1 - u0 < 2 or v1 - v0 < 2:
            raise CalibrationError("the bin does not project into the image under this calibration; check T_bin_cam and the intrinsics")
        self.crop = (v0, v1, u0, u1)
        v, u = np.mgrid[v0:v1, u0:u1]
        if any(intr.dist):  # a fitted lens model (calibration.run): undo it per pixel
            uv = np.stack([u.ravel(), v.ravel()], -1).astype(np.float64)[:, None, :]
            xy = cv2.undistortPoints(uv, intr.K, np.asarray(intr.dist, np.float64))[:, 0, :]
            rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        else:
            rays = intr.rays(u, v).reshape(-1, 3)
        R, t = calibration.T_bin_cam[:3, :3], calibration.T_bin_cam[:3, 3]
        self._rays_bin = (rays @ R.T).astype(np.float64)  # bin-frame direction per unit camera depth
        self._t = t.astype(np.float64)

    @classmethod
    def from_file(cls, path: str | Path | None, rule: CellRule, **kw) -> "Perception":
        return cls(load_calibration(path), rule, **kw)

    def points(self, depth: np.ndarray) -> np.ndarray:
        """Bin-frame points [N, 3] in [m] of the valid depth pixels in the crop."""
        intr = self.cal.intrinsics
        depth = np.asarray(depth)
        if depth.shape != (intr.height, intr.width):
            raise CalibrationError(f"depth image is {depth.shape}, the calibration is for {(intr.height, intr.width)}")
        v0, v1, u0, u1 = self.crop
        z = depth[v0:v1, u0:u1].reshape(-1).astype(np.float64)
        ok = np.isfinite(z) & (z > 0)  # 0, NaN and inf are holes
        if ok.any():
            med = float(np.median(z[ok]))
            if med > MAX_DEPTH_M:
                raise CameraFailure(f"depth frame: median depth {med:g} is not in metres (mm? divide by 1000)")
        return self._t + self._rays_bin[ok] * z[ok, None]

    def sub_heights(self, depth: np.ndarray) -> np.ndarray:
        """Mean (``sub_stat``) height of the points seen in each sub-cell [W*sub, L*sub] in [m], NaN where
        nothing was seen.

        The mean, not the highest point: with ~1-2 pixels per 2 mm sub-cell the maximum carried the axial
        noise upward (+0.3 to +0.8 mm per cell on flat tops), and on 176 frames of twin episodes 0.50 % of
        cells read a level too high against 0.10 % with the mean (``python -m eval.bench_cell_rule``). A
        level too high is the costly error: it blocks every footprint over it under the support rule. A cell
        that shows only a box's side face fills at most one row of sub-cells and is a hole (``min_sub``).
        """
        W, L, _ = self.rule.bin_cells
        s, sub_m, e = self.rule.sub, self.rule.sub_m, self.inset_m
        p = self.points(depth)
        keep = (p[:, 0] >= e) & (p[:, 0] < self._size[0] - e) & (p[:, 1] >= e) & (p[:, 1] < self._size[1] - e) & (p[:, 2] <= self._zmax)
        p = p[keep]
        ix = np.minimum((p[:, 0] / sub_m).astype(np.int64), W * s - 1)
        iy = np.minimum((p[:, 1] / sub_m).astype(np.int64), L * s - 1)
        idx = ix * (L * s) + iy
        if self.sub_stat == "max":
            out = np.full(W * s * L * s, -np.inf)
            np.maximum.at(out, idx, p[:, 2])
            out[np.isneginf(out)] = np.nan
            return out.reshape(W * s, L * s)
        n = np.bincount(idx, minlength=W * s * L * s)
        total = np.bincount(idx, weights=p[:, 2], minlength=W * s * L * s)
        out = np.full(W * s * L * s, np.nan)
        np.divide(total, n, out=out, where=n > 0)
        return out.reshape(W * s, L * s)

    def fused_sub_heights(self, depth: np.ndarray) -> np.ndarray:
        """``sub_heights`` of one depth image [H, W], or of a stack [K, H, W] of frames of the same scene fused by
        the per-sub-cell median across the frames that saw it (NaN where none did). The median removes noise that
        changes from frame to frame; a spatial pattern that stays the same in every frame it cannot remove
        (docs/main-job.md, "Noisy depth")."""
        depth = np.asarray(depth)
        if depth.ndim == 2:
            return self.sub_heights(depth)
        if depth.ndim != 3 or len(depth) < 1:
            raise CalibrationError(f"depth must be one frame [H, W] or a stack [K, H, W], got shape {depth.shape}")
        subs = np.stack([self.sub_heights(d) for d in depth])
        with warnings.catch_warnings():  # a sub-cell no frame saw is NaN, as it should be
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmedian(subs, axis=0)

    def __call__(self, depth: np.ndarray, prior: "PerceivedHeightmap | None" = None,
                 expected: np.ndarray | None = None) -> PerceivedHeightmap:
        """The heightmap seen in a depth image [H, W] in [m] (0 = hole), or in a stack [K, H, W] of frames of the
        same scene (``fused_sub_heights``).

        prior: the previous frame's result in the same episode, or None. Cells seen now always take what is
        seen. A hole takes the prior's height where there is one: in online packing a cell's height only
        grows, and a cell hidden behind a taller stack now was seen before that stack grew, so the last height
        seen there beats any guess from the neighbours (``python -m eval.bench_cell_rule``: wrong cells under
        level 20, where boxes go, 0.32 -> 0.06 %). Without a prior, holes are filled from their neighbours (``fill_holes``).

        expected: int levels [W, L] that the cell's own placements should have built (used with ``anchor_m``).
        """
        sub = self.fused_sub_heights(depth)
        W, L, _ = self.rule.bin_cells
        s = self.rule.sub
        seen = (~np.isnan(sub)).reshape(W, s, L, s).sum(axis=(1, 3))
        seen_fraction = float(seen.sum() / (W * L * s * s))
        if seen_fraction < self.min_seen:
            raise CameraFailure(f"depth frame: the camera sees {100 * seen_fraction:.1f} % of the bin's sub-cells, under "
                                f"the {100 * self.min_seen:.0f} % a frame needs (blind, covered or misaimed camera)")
        h = self.rule.cell_heights(sub)
        hole = seen < self.min_sub
        h = np.where(hole, np.nan, h)
        if prior is not None:
            if prior.height_m.shape != h.shape:
                raise CalibrationError(f"prior heightmap is {prior.height_m.shape}, this perception makes {h.shape}")
            h = np.where(hole, prior.height_m, h)
        h = fill_holes(h)  # what no prior covers
        lv = self.rule.levels(h)
        if expected is not None and self.anchor_m > 0:
            expected = np.asarray(expected)
            if expected.shape != lv.shape:
                raise CalibrationError(f"expected heightmap is {expected.shape}, this perception makes {lv.shape}")
            near = np.abs(h - expected * self.rule.cell_m) <= self.anchor_m
            lv = np.where(near, expected, lv).astype(np.int64)
            if self.region_m > 0:
                lv = anchor_regions(h, lv, expected, self.rule, self.anchor_m, self.region_m)
        if self.opening:
            lv = open_levels(lv)
        return PerceivedHeightmap(lv, h, hole, seen_fraction)


def anchor_regions(height_m: np.ndarray, levels: np.ndarray, expected: np.ndarray, rule: CellRule, anchor_m: float,
                   region_m: float) -> np.ndarray:
    """Levels int64 [W, L] with each region of ``expected`` read as one surface (``Perception``'s ``region_m``).

    height_m: cell heights [W, L] in [m] (holes filled); levels: the per-cell reading [W, L]; expected: the levels
    the plan built [W, L]. A region is a 4-connected set of cells of one expected level. Its median height m gives
    its level (the expected one where |m - expected| <= anchor_m [m], else ``rule.levels(m)``); the cells within
    region_m [m] of m take it, the others keep their own reading.
    """
    out = np.array(levels, np.int64, copy=True)
    c = rule.cell_m
    for e in np.unique(expected):
        lab, n = ndimage.label(expected == e)
        for i in range(1, n + 1):
            cells = lab == i
            m = float(np.median(height_m[cells]))
            level = int(e) if abs(m - e * c) <= anchor_m else int(rule.levels(np.array(m)))
            out[cells & (np.abs(height_m - m) <= region_m)] = level
    return out


def open_levels(levels: np.ndarray) -> np.ndarray:
    """Grayscale opening with a 2x2 window: each cell becomes the highest of the minima of the 2x2
    windows that contain it.

    A heightmap of boxes is left unchanged: every cell at level h lies in the top face of a box (at
    least 2x2 cells) whose cells are all >= h, so some window containing it has minimum h. Raised
    specks narrower than 2 cells, which only noise makes (a floor cell reading one level up blocks
    every footprint over it under the 90 % support rule), drop to their surroundings.
    """
    lv = np.asarray(levels)
    if lv.shape[0] < 2 or lv.shape[1] < 2:
        return lv.copy()
    ero = np.minimum(np.minimum(lv[:-1, :-1], lv[1:, :-1]), np.minimum(lv[:-1, 1:], lv[1:, 1:]))  # [W-1, L-1]
    pad = np.pad(ero, 1, constant_values=np.iinfo(np.int64).min)
    out = np.maximum(np.maximum(pad[:-1, :-1], pad[1:, :-1]), np.maximum(pad[:-1, 1:], pad[1:, 1:]))
    return out.astype(lv.dtype)


def fill_holes(h: np.ndarray) -> np.ndarray:
    """Fill each connected region of NaN cells (8-connected) with the lowest seen cell on its border.

    A hole region in a downward stereo view is the shadow of a nearer, taller surface (perspective, or the
    right imager's view); the region's lowest seen border is the far side of that step. No seen cell -> 0.
    """
    h = h.copy()
    hole = np.isnan(h)
    if not hole.any():
        return h
    if hole.all():
        return np.zeros_like(h)
    labels, n = ndimage.label(hole, structure=np.ones((3, 3), bool))
    seen = ~hole
    low = np.zeros(n + 1)
    for k in range(1, n + 1):
        border = ndimage.binary_dilation(labels == k, structure=np.ones((3, 3), bool)) & seen
        low[k] = h[border].min() if border.any() else 0.0
    h[hole] = low[labels[hole]]
    return h


def _main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m twin.perception", description=__doc__.splitlines()[0])
    ap.add_argument("--default-calibration", action="store_true",
                    help="write the calibration of the shipped cell (from its camera mount) to --out")
    ap.add_argument("--out", default=str(DEFAULT_CALIBRATION), help="output path (default: %(default)s)")
    args = ap.parse_args(argv)
    if not args.default_calibration:
        ap.error("nothing to do; pass --default-calibration")
    from twin.task import make_environment  # the shipped cell (twin/arena.py, twin/task.py)

    env = make_environment("env2r", seed=0)
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    mujoco.mj_forward(model, data)
    names = [model.body(i).name for i in range(model.nbody)]
    base = next((n for n in names if n == "base" or n.endswith("/base")), None)
    cal = calibration_from_model(model, data, camera=env.task.arena.camera.full_identifier, base_body=base)
    write_calibration(cal, args.out, inputs={
        "scene": "twin.task.make_environment('env2r', seed=0) after reset", "base_body": base,
        "command": "python -m twin.perception --default-calibration"})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
