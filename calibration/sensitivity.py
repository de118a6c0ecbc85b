"""How good must the calibration be? Perturb T_bin_cam and measure what perception and packing lose.

    python -m calibration.sensitivity [--out-dir runs/sensitivity] [--noise default] [--su] [--episodes 1]

The camera stays where it is; perception is handed a T_bin_cam that is off by a known amount:
shifts of the camera position in the bin frame (x: along the bin floor, z: height) of 0-10 mm, and
rotations of the camera about its own centre (tilt: about its x axis, yaw: about its optical axis) of 0-2 deg.
Reported per perturbation: the share of heightmap cells perceived more than one level off / at all off, and
the mean absolute cell error, on a fixed scene of boxes in the bin (noisy depth, several frames); with
``--su``, the executed space utilisation of the paper's heuristic packing an env2r sequence in the twin
(twin.task.PackingTwin, A's pick-and-place) from the perturbed perception, beside the unperturbed run.
Writes ``sensitivity.json`` and ``sensitivity.png`` in the output folder.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose a backend

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from calibration import frames
from calibration.errors import CalibrationError

SHIFTS_MM = (0.0, 2.0, 5.0, 10.0)
ROTATIONS_DEG = (0.0, 0.5, 1.0, 2.0)
KINDS = ("shift_x", "shift_z", "tilt", "yaw")
# Scene for the heightmap error: (SKU index, grid x, y) on the floor with r = 0, as a packer places them (edge to
# edge; real boxes are 1-3 mm under their cells): R12-12-05, R14-12-10, R12-14-08, R16-16-10 (assets/boxes/env2r.json).
SCENE = ((0, 0, 0), (7, 12, 0), (9, 0, 12), (4, 14, 14))


def perturb(T_bin_cam: np.ndarray, kind: str, amount: float) -> np.ndarray:
    """T_bin_cam off by ``amount`` (mm for shifts in the bin frame, deg for rotations about the camera centre)."""
    if kind == "shift_x":
        return frames.se3(np.eye(3), [amount / 1000.0, 0, 0]) @ T_bin_cam
    if kind == "shift_z":
        return frames.se3(np.eye(3), [0, 0, amount / 1000.0]) @ T_bin_cam
    axis = {"tilt": 0, "yaw": 2}.get(kind)
    if axis is None:
        raise CalibrationError(f"unknown perturbation {kind!r}; choose one of {list(KINDS)}")
    rv = np.zeros(3)
    rv[axis] = np.radians(amount)
    return T_bin_cam @ frames.from_rvec(rv, np.zeros(3))


def perturbations() -> list[tuple[str, float]]:
    out = [("none", 0.0)]
    out += [(k, a) for k in ("shift_x", "shift_z") for a in SHIFTS_MM if a > 0]
    out += [(k, a) for k in ("tilt", "yaw") for a in ROTATIONS_DEG if a > 0]
    return out


@dataclass(frozen=True)
class HeightmapRow:
    """Cells perceived vs exact: share more than one level off, share off at all, mean |error| (cells)."""

    kind: str
    amount: float
    frac_off_gt1: float
    frac_off: float
    mean_abs_cells: float


def scene(seed: int = 0):
    """The fixed ``SCENE`` in the twin: (twin, cell rule, exact heightmap, exact calibration, exact depth)."""
    from twin.camera import CameraRenderer
    from twin.heightmap import CellRule, true_heightmap_from_physics
    from twin.perception import calibration_from_model
    from twin.task import PackingTwin

    import mujoco

    tw = PackingTwin("env2r", seed=seed, max_boxes=len(SCENE), sequence=[s for s, *_ in SCENE])
    rule = CellRule.from_box_set(tw.box_set)
    o = tw.bin_origin
    c = tw.box_set.cell_mm / 1000.0
    for slot, (_, x, y) in enumerate(SCENE):
        w, l, _ = tw.sku(slot).cells
        half = tw.m.geom_size[tw.h.box_geom[slot]]
        tw.task.place_directly(tw.m, tw.d, slot, o + np.array([(x + w / 2) * c, (y + l / 2) * c, half[2]]), 0.0)
    mujoco.mj_forward(tw.m, tw.d)
    geoms = [int(tw.h.box_geom[s]) for s in range(len(SCENE))]
    true_hm = true_heightmap_from_physics(tw.m, tw.d, rule, geoms=geoms).heightmap
    truth = calibration_from_model(tw.m, tw.d, tw.h.camera)
    with CameraRenderer(tw.m, tw.h.camera) as cam:
        exact = cam.depth(tw.d)
    return tw, rule, true_hm, truth, exact


def heightmap_sweep(noise: str, frames_n: int, seed: int) -> list[HeightmapRow]:
    """Heightmap error of each perturbation on the fixed ``SCENE``."""
    from twin.noise import apply_noise, load_noise
    from twin.perception import Calibration, Perception

    _, rule, true_hm, truth, exact = scene(seed)
    rng = np.random.default_rng(seed)
    spec = load_noise(noise)
    depths = [apply_noise(exact, truth.intrinsics, spec, rng) for _ in range(frames_n)]
    rows = []
    for kind, amount in perturbations():
        T = truth.T_bin_cam if kind == "none" else perturb(truth.T_bin_cam, kind, amount)
        per = Perception(Calibration(truth.intrinsics, T), rule)
        errs = np.stack([per(d).heightmap - true_hm for d in depths])
        rows.append(HeightmapRow(kind, amount, float(np.mean(np.abs(errs) > 1)), float(np.mean(errs != 0)),
                                 float(np.mean(np.abs(errs)))))
    return rows


@dataclass(frozen=True)
class SuRow:
    """Executed SU (volume of boxes resting inside the bin / bin volume), boxes placed, failures, per episode mean."""

    kind: str
    amount: float
    executed_su: float
    boxes: float
    failures: float
    episodes: int


def _episode(T_bin_cam_fn, noise: str, seed: int, max_boxes: int) -> tuple[float, int, int]:
    """One heuristic episode in the twin with a perception calibration from ``T_bin_cam_fn(true T_bin_cam)``."""
    import torch

    from agents.heuristics import heuristic
    from twin.camera import CameraRenderer
    from twin.heightmap import CellRule
    from twin.noise import apply_noise, load_noise
    from twin.outcome import Outcome
    from twin.perception import Calibration, Perception, calibration_from_model
    from twin.task import PackingTwin

    import mujoco

    tw = PackingTwin("env2r", seed=seed, max_boxes=max_boxes)
    W, L, H = tw.box_set.bin_size
    rule = CellRule.from_box_set(tw.box_set)
    mujoco.mj_forward(tw.m, tw.d)
    truth = calibration_from_model(tw.m, tw.d, tw.h.camera)
    perception = Perception(Calibration(truth.intrinsics, T_bin_cam_fn(truth.T_bin_cam)), rule)
    spec = load_noise(noise)
    rng = np.random.default_rng(seed + 1)
    resting = {Outcome.PLACED, Outcome.OFF_TARGET}
    vol, placed, failed = 0.0, 0, 0
    seen = None  # the previous frame's perception (holes keep the height last seen)
    with CameraRenderer(tw.m, tw.h.camera) as cam:
        for _ in range(max_boxes):
            slot = tw.present_next()
            if tw.pick() is not None:
                failed += 1
                continue
            seen = perception(apply_noise(cam.depth(tw.d), cam.intrinsics, spec, rng), prior=seen)
            perceived = seen.heightmap
            sku = tw.sku(slot)
            act, found = heuristic(torch.from_numpy(perceived)[None], torch.tensor([sku.cells]), H)
            if not bool(found[0]):
                break
            r, x, y = (int(v) for v in act[0])
            wp, lp = (sku.cells[1], sku.cells[0]) if r else (sku.cells[0], sku.cells[1])
            res = tw.place((r, x, y), support_cells=int(perceived[x:x + wp, y:y + lp].max()))
            if res.outcome in resting:
                placed += 1
                vol += float(np.prod(sku.size_mm)) / 1e9
            else:
                failed += 1
    c = tw.box_set.cell_mm / 1000.0
    # boxes that rest inside the bin at the end (a later placement can knock one out)
    return vol / (W * L * H * c**3), placed, failed


def su_sweep(noise: str, episodes: int, seed: int, max_boxes: int, points: list[tuple[str, float]]) -> list[SuRow]:
    rows = []
    for kind, amount in points:
        fn = (lambda T: T) if kind == "none" else (lambda T, k=kind, a=amount: perturb(T, k, a))
        res = [_episode(fn, noise, seed + e, max_boxes) for e in range(episodes)]
        rows.append(SuRow(kind, amount, float(np.mean([r[0] for r in res])), float(np.mean([r[1] for r in res])),
                          float(np.mean([r[2] for r in res])), episodes))
    return rows


def plot(hm_rows: list[HeightmapRow], su_rows: list[SuRow] | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 2 if su_rows else 1
    fig, axes = plt.subplots(n, 2, figsize=(10, 3.6 * n), squeeze=False)
    base = next(r for r in hm_rows if r.kind == "none")
    for col, (kinds, unit) in enumerate(((("shift_x", "shift_z"), "mm"), (("tilt", "yaw"), "deg"))):
        ax = axes[0][col]
        for k in kinds:
            rs = [base] + [r for r in hm_rows if r.kind == k]
            ax.plot([r.amount for r in rs], [100 * r.frac_off for r in rs], "o-", label=f"{k}: cells off")
            ax.plot([r.amount for r in rs], [100 * r.frac_off_gt1 for r in rs], "s--", label=f"{k}: > 1 level off")
        ax.set_xlabel(f"T_bin_cam error [{unit}]")
        ax.set_ylabel("heightmap cells [%]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        if su_rows:
            ax = axes[1][col]
            sb = next((r for r in su_rows if r.kind == "none"), None)
            for k in kinds:
                rs = ([sb] if sb else []) + [r for r in su_rows if r.kind == k]
                if len(rs) > 1:
                    ax.plot([r.amount for r in rs], [100 * r.executed_su for r in rs], "o-", label=k)
            ax.set_xlabel(f"T_bin_cam error [{unit}]")
            ax.set_ylabel("executed SU, heuristic [%]")
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.suptitle("Calibration sensitivity (twin, env2r)")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m calibration.sensitivity", description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default="runs/sensitivity")
    ap.add_argument("--noise", default="default", help="twin depth noise: none, default, high or a file")
    ap.add_argument("--frames", type=int, default=3, help="noisy depth frames per perturbation (heightmap error)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--su", action="store_true", help="also run the heuristic in the twin per perturbation (minutes)")
    ap.add_argument("--episodes", type=int, default=1, help="episodes per perturbation for --su")
    ap.add_argument("--max-boxes", type=int, default=24, help="boxes per episode for --su")
    ap.add_argument("--su-points", default="none:0,shift_x:5,shift_x:10,shift_z:10,tilt:1,tilt:2",
                    help="perturbations for --su as kind:amount, comma separated")
    a = ap.parse_args(argv)
    try:
        if a.frames < 1 or a.episodes < 1 or a.max_boxes < 1:
            raise CalibrationError("--frames, --episodes and --max-boxes must be >= 1")
        points = []
        for item in a.su_points.split(","):
            k, _, v = item.partition(":")
            if k not in ("none",) + KINDS:
                raise CalibrationError(f"--su-points: unknown kind {k!r}; choose from {['none', *KINDS]}")
            points.append((k, float(v or 0)))
        from twin.noise import NoiseError, load_noise

        try:
            load_noise(a.noise)
        except NoiseError as e:
            raise CalibrationError(str(e)) from None
        out = Path(a.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        hm = heightmap_sweep(a.noise, a.frames, a.seed)
        print(f"{'perturbation':<14} {'cells off':>9} {'> 1 off':>8} {'mean |e|':>9}")
        for r in hm:
            print(f"{r.kind + ' ' + format(r.amount, 'g'):<14} {r.frac_off:9.1%} {r.frac_off_gt1:8.1%} {r.mean_abs_cells:9.3f}")
        su = None
        if a.su:
            su = su_sweep(a.noise, a.episodes, a.seed, a.max_boxes, points)
            print(f"{'perturbation':<14} {'exec SU':>8} {'boxes':>6} {'failed':>6}")
            for r in su:
                print(f"{r.kind + ' ' + format(r.amount, 'g'):<14} {r.executed_su:8.1%} {r.boxes:6.1f} {r.failures:6.1f}")
        doc = {"command": "python -m calibration.sensitivity " + " ".join(argv if argv is not None else sys.argv[1:]),
               "noise": a.noise, "seed": a.seed, "frames": a.frames,
               "heightmap": [asdict(r) for r in hm], "su": None if su is None else [asdict(r) for r in su],
               "wall_s": round(time.perf_counter() - t0, 1)}
        tmp = out / "sensitivity.json.tmp"
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        os.replace(tmp, out / "sensitivity.json")
        plot(hm, su, out / "sensitivity.png")
        print(f"wrote {out / 'sensitivity.json'} and {out / 'sensitivity.png'} ({doc['wall_s']} s)")
    except CalibrationError as e:
        print(f"calibration.sensitivity: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
