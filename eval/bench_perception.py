"""Perception against the exact heightmap, and its speed: ``python -m eval.bench_perception``.

Builds bins of env2r boxes at grid placements (CONVENTIONS.md) with a seeded random packer (or the
shipped cell of twin.task with ``--scene cell``, boxes settled 0.5 s), renders the D435i depth, applies the noise preset, runs perception
and compares with the exact heightmap from the box poses. ``--scene sequence`` renders each packing box by
box, as an episode sees it, and hands perception the previous frame (holes keep the height last seen);
every frame of every sequence is scored. ``--fuse K`` hands perception K noisy frames of each scene
(Perception.fused_sub_heights); ``--spatial frozen`` gives all K the first frame's spatial error (a camera whose
error stays put on a still scene; the frame-to-frame part and the dropouts are drawn per frame) instead of a
fresh one per frame, as the twin does. The first frame is the one a run without ``--fuse`` draws, so every
setting scores the same scenes. Prints the share of
exact cells, of cells read too high and too low and of cells within +-1, and the milliseconds per frame of
rendering, noise and perception.

    python -m eval.bench_perception --frames 20 --noise default --seed 0
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from agents.boxes import load_box_set
from twin.camera import CameraRenderer, attach_d435i
from twin.heightmap import CellRule, true_heightmap_from_physics
from twin.noise import PRESETS, apply_noise, load_noise
from twin.perception import MAX_FRAMES, Perception, calibration_from_model

WALL_T = 0.01  # [m] wall and floor thickness of the test bin (as assets/cell/cell.xml)


@dataclass(frozen=True)
class Placed:
    """A box at a grid placement: size_mm (w, l, d) outer [mm]; cell (x, y) corner; r yaw flag; z_m bottom [m]."""

    size_mm: tuple[float, float, float]
    x: int
    y: int
    r: int
    z_m: float
    tilt_deg: float = 0.0


def bin_scene(placed: list[Placed], bin_cells=(30, 30, 30), cell_m: float = 0.010, camera_height: float = 1.0,
              camera_xy: tuple[float, float] | None = None, camera_rpy_deg=(0.0, 0.0, 0.0)) -> mujoco.MjModel:
    """A bin (inner floor corner = site ``bin_origin`` at the world origin), free-body boxes at grid placements,
    and the D435i ``camera_height`` [m] over the floor (default over the bin centre), looking down with image
    right along +x; ``camera_rpy_deg`` tilts it (extrinsic x, y, z rotations of the mount)."""
    W, L, H = bin_cells
    wx, ly, hz = W * cell_m, L * cell_m, H * cell_m
    t = WALL_T
    s = mujoco.MjSpec()
    s.compiler.degree = False
    wb = s.worldbody
    wb.add_light(pos=[wx / 2, ly / 2, 2.5], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    wb.add_site(name="bin_origin", pos=[0, 0, 0], size=[0.005] * 3)
    box = mujoco.mjtGeom.mjGEOM_BOX
    wb.add_geom(name="bin_floor", type=box, size=[wx / 2 + t, ly / 2 + t, t / 2], pos=[wx / 2, ly / 2, -t / 2])
    for name, size, pos in (
        ("wall_x0", [t / 2, ly / 2 + t, hz / 2], [-t / 2, ly / 2, hz / 2]),
        ("wall_x1", [t / 2, ly / 2 + t, hz / 2], [wx + t / 2, ly / 2, hz / 2]),
        ("wall_y0", [wx / 2, t / 2, hz / 2], [wx / 2, -t / 2, hz / 2]),
        ("wall_y1", [wx / 2, t / 2, hz / 2], [wx / 2, ly + t / 2, hz / 2])):
        wb.add_geom(name=name, type=box, size=size, pos=pos, rgba=[0.2, 0.45, 0.75, 1])
    for k, p in enumerate(placed):
        w, l, d = (v / 1000.0 for v in p.size_mm)
        wc, lc = (int(np.ceil(v / (cell_m * 1000) - 1e-9)) for v in p.size_mm[:2])
        fw, fl = (lc, wc) if p.r else (wc, lc)
        b = wb.add_body(name=f"box{k}", pos=[(p.x + fw / 2) * cell_m, (p.y + fl / 2) * cell_m, p.z_m + d / 2])
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, [np.deg2rad(p.tilt_deg), 0.0, np.pi / 2 if p.r else 0.0], "XYZ")
        b.quat = q
        b.add_freejoint()
        b.add_geom(name=f"box{k}", type=box, size=[w / 2, l / 2, d / 2], mass=0.3, rgba=[0.72, 0.55, 0.36, 1])
    cxy = (wx / 2, ly / 2) if camera_xy is None else camera_xy
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.deg2rad(camera_rpy_deg), "xyz")
    frame = wb.add_frame(pos=[cxy[0], cxy[1], camera_height], quat=q)
    attach_d435i(s, frame)
    return s.compile()


def random_packing(box_set, rng: np.random.Generator, n: int, tilt_deg: float = 0.0) -> list[Placed]:
    """Up to ``n`` random env2r boxes, each at a random one of the lowest feasible grid placements
    (>= 90 % support, fits under the rim); the box's bottom rests on the physical top of the boxes under it."""
    W, L, H = box_set.bin_size
    top_mm = np.zeros((W, L))  # physical top height per cell [mm]
    lev = np.zeros((W, L), np.int64)
    out: list[Placed] = []
    for _ in range(n):
        sku = box_set.skus[int(rng.integers(len(box_set.skus)))]
        w, l, d = sku.cells
        cands = []
        for r in (0, 1):
            fw, fl = (l, w) if r else (w, l)
            for x in range(W - fw + 1):
                for y in range(L - fl + 1):
                    foot = lev[x : x + fw, y : y + fl]
                    z = int(foot.max())
                    if z + d <= H and (foot == z).mean() >= 0.9:
                        cands.append((z, r, x, y))
        if not cands:
            break
        zmin = min(cnd[0] for cnd in cands)
        low = [cnd for cnd in cands if cnd[0] == zmin]
        z, r, x, y = low[int(rng.integers(len(low)))]
        fw, fl = (l, w) if r else (w, l)
        zb = top_mm[x : x + fw, y : y + fl].max()
        out.append(Placed(sku.size_mm, x, y, r, zb / 1000.0, tilt_deg))
        lev[x : x + fw, y : y + fl] = z + d
        top_mm[x : x + fw, y : y + fl] = zb + sku.size_mm[2]
    return out


def cell_scene(box_set, placed: list[Placed], seed: int = 0, settle_s: float = 0.0):
    """The shipped cell (twin.task) with ``placed`` boxes put at their grid poses, optionally settled by
    ``settle_s`` [s] of physics with the arm holding home. Returns (model, data, camera name)."""
    from twin.arm import HOME
    from twin.task import make_environment

    index = {s.size_mm: k for k, s in enumerate(box_set.skus)}
    env = make_environment(box_set.name, seed=seed, sequence=[index[p.size_mm] for p in placed], max_boxes=max(len(placed), 1))
    env.reset()
    task = env.task
    m, d = env.physics.model.ptr, env.physics.data.ptr
    origin = d.site_xpos[task.handles.bin_origin].copy()
    R = d.site_xmat[task.handles.bin_origin].reshape(3, 3)
    c = box_set.cell_mm / 1000.0
    for i, p in enumerate(placed):
        wc, lc = (int(np.ceil(v / box_set.cell_mm - 1e-9)) for v in p.size_mm[:2])
        fw, fl = (lc, wc) if p.r else (wc, lc)
        centre = np.array([(p.x + fw / 2) * c, (p.y + fl / 2) * c, p.z_m + p.size_mm[2] / 2000.0 + 1e-4])
        task.place_directly(m, d, i, origin + R @ centre, np.pi / 2 if p.r else 0.0)
    mujoco.mj_forward(m, d)
    d.ctrl[task.handles.act] = HOME
    for _ in range(int(round(settle_s / m.opt.timestep))):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    return m, d, task.handles.camera


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m eval.bench_perception", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20, help="scenes to render (default %(default)s)")
    ap.add_argument("--boxes", type=int, default=14, help="boxes per scene (default %(default)s)")
    ap.add_argument("--noise", default="default", help=f"preset {list(PRESETS)} or a noise JSON file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", choices=("bin", "cell", "sequence"), default="bin",
                    help="bin: a bare bin under the camera; cell: the shipped cell (twin.task), boxes settled 0.5 s; "
                         "sequence: the bare bin filled box by box, perception fed the previous frame")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    ap.add_argument("--fuse", type=int, default=1, metavar="K", help="noisy frames per scene fused by perception (default 1)")
    ap.add_argument("--spatial", choices=("fresh", "frozen"), default="fresh",
                    help="--fuse: a fresh spatial error per frame (the twin) or one pattern for the K frames")
    ap.add_argument("--opening", choices=("on", "off"), default=None,
                    help="2x2 opening of the levels (twin.perception.open_levels); default: Perception's default")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.boxes < 0 or not 1 <= args.fuse <= MAX_FRAMES:
        ap.error(f"--frames must be >= 1, --boxes >= 0 and --fuse in 1..{MAX_FRAMES}")
    try:
        spec = load_noise(args.noise)
    except ValueError as e:
        ap.error(str(e))
    bs = load_box_set("env2r")
    rule = CellRule.from_box_set(bs)
    rng = np.random.default_rng(args.seed)
    extra = np.random.default_rng([args.seed, 1])  # --fuse: the frames after the first
    exact = within1 = cells = high = low = 0
    seen_cells = seen_exact = filled_cells = filled_within1 = 0
    t_render, t_noise, t_perc, worst = [], [], [], 0
    filled_exact = frames_exact = n_frames = 0
    for f in range(args.frames):
        placed = random_packing(bs, rng, args.boxes)
        # (model, data, camera, start of a sequence) per frame scored
        if args.scene == "sequence":
            frames = []
            for k in range(len(placed) + 1):
                model = bin_scene(placed[:k], bs.bin_size, rule.cell_m)
                frames.append((model, None, "d435i", k == 0))
        elif args.scene == "cell":
            frames = [(*cell_scene(bs, placed, seed=args.seed + f, settle_s=0.5), True)]
        else:
            frames = [(bin_scene(placed, bs.bin_size, rule.cell_m), None, "d435i", True)]
        prior = None
        for model, data, camera, first in frames:
            if data is None:
                data = mujoco.MjData(model)
                mujoco.mj_forward(model, data)
            cal = calibration_from_model(model, data, camera=camera)
            perc = Perception(cal, rule) if args.opening is None else Perception(cal, rule, opening=args.opening == "on")
            truth = true_heightmap_from_physics(model, data, rule).heightmap
            with CameraRenderer(model, camera) as cam:
                t0 = time.perf_counter()
                depth = cam.depth(data)
                t1 = time.perf_counter()
            # the first frame draws from rng, as without --fuse, so every setting scores the same scenes; the other
            # frames draw from their own generator
            state = rng.bit_generator.state
            noisy = apply_noise(depth, cal.intrinsics, spec, rng)
            if args.fuse > 1:
                more = []
                for _ in range(args.fuse - 1):
                    if args.spatial == "fresh":
                        more.append(apply_noise(depth, cal.intrinsics, spec, extra))
                    else:  # the first frame's spatial error again; the frame-to-frame part and the dropouts drawn anew
                        same = np.random.Generator(type(rng.bit_generator)())
                        same.bit_generator.state = state
                        more.append(apply_noise(depth, cal.intrinsics, spec, same, temporal_rng=extra))
                noisy = np.stack([noisy, *more])
            t2 = time.perf_counter()
            out = perc(noisy, prior=None if first else prior)
            prior = out
            hm = out.heightmap
            t3 = time.perf_counter()
            t_render.append(t1 - t0)
            t_noise.append(t2 - t1)
            t_perc.append(t3 - t2)
            err = np.abs(hm - truth)
            exact += int((err == 0).sum())
            high += int((hm > truth).sum())
            low += int((hm < truth).sum())
            within1 += int((err <= 1).sum())
            cells += err.size
            seen_cells += int((~out.filled).sum())
            seen_exact += int((err[~out.filled] == 0).sum())
            filled_cells += int(out.filled.sum())
            filled_within1 += int((err[out.filled] <= 1).sum())
            filled_exact += int((err[out.filled] == 0).sum())
            frames_exact += int((err == 0).all())
            n_frames += 1
            worst = max(worst, int(err.max()))
    res = {
        "scene": args.scene, "noise": args.noise, "opening": args.opening, "frames": args.frames, "boxes": args.boxes, "seed": args.seed,
        "fuse": args.fuse, "spatial": args.spatial,
        "exact_pct": 100.0 * exact / cells, "high_pct": 100.0 * high / cells, "low_pct": 100.0 * low / cells, "within1_pct": 100.0 * within1 / cells, "max_err_cells": worst,
        "seen_cells_pct": 100.0 * seen_cells / cells, "seen_exact_pct": 100.0 * seen_exact / max(seen_cells, 1),
        "filled_within1_pct": 100.0 * filled_within1 / max(filled_cells, 1),
        "filled_exact_pct": 100.0 * filled_exact / max(filled_cells, 1),
        "frames_scored": n_frames, "frames_all_exact_pct": 100.0 * frames_exact / max(n_frames, 1),
        "ms_render": 1000 * float(np.median(t_render)), "ms_noise": 1000 * float(np.median(t_noise)),
        "ms_perception": 1000 * float(np.median(t_perc)), "threads": os.cpu_count(),
    }
    print(f"scene={args.scene} noise={args.noise} fuse={args.fuse} ({args.spatial}) frames={args.frames} boxes/scene={args.boxes} seed={args.seed} "
          f"({n_frames} frames scored)")
    print(f"cells exact {res['exact_pct']:.2f} %   too high {res['high_pct']:.2f} %   too low {res['low_pct']:.2f} %   "
          f"within +-1 {res['within1_pct']:.2f} %   max error {worst} cells")
    print(f"seen cells {res['seen_cells_pct']:.2f} % of all, exact {res['seen_exact_pct']:.2f} %;   "
          f"filled (hidden) cells exact {res['filled_exact_pct']:.2f} %, within +-1 {res['filled_within1_pct']:.2f} %")
    print(f"frames with every cell exact {res['frames_all_exact_pct']:.1f} %")
    print(f"median ms/frame: render {res['ms_render']:.1f}   noise {res['ms_noise']:.1f}   perception {res['ms_perception']:.1f}")
    if args.json:
        from agents.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
