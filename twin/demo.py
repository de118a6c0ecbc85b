"""Scripted demo: the paper's heuristic packs env2r boxes with the twin, from the camera's heightmap.

    python -m twin.demo --boxes env2r --n 5 [--seed 0] [--noise default] [--rrd out.rrd]

Per box: it arrives at the pick station, the arm picks it (leaving the bin in view), the D435i depth is
rendered, noised (twin.noise) and turned into a heightmap (twin.perception); agents.heuristics picks
(r, x, y) on it; the arm places the box there with its bottom at the perceived support, and the
outcome is read from physics. Prints one line per placement (errors vs the plan; z: box bottom vs the
perceived support; hm +-1: share of heightmap cells perceived within one level of the exact one;
wall: pick-and-place seconds) and a summary; exit status 1 if a
placement failed, 2 on bad arguments.
"""
from __future__ import annotations

import sys

import numpy as np
import torch


def _rr_log(rec, k, tw, depth, perceived, true_hm):
    import mujoco
    import rerun as rr
    rec.set_time("placement", sequence=k)
    rec.log("camera/depth", rr.DepthImage(depth, meter=1.0))
    rec.log("heightmap/perceived", rr.Tensor(perceived.astype(np.int64)))
    rec.log("heightmap/true", rr.Tensor(true_hm.astype(np.int64)))
    centres, halves, quats = [], [], []
    for s in tw.placed:
        g = tw.h.box_geom[s]
        centres.append(tw.d.geom_xpos[g].copy())
        halves.append(tw.m.geom_size[g].copy())
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, tw.d.geom_xmat[g])
        quats.append(rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]]))
    if centres:
        rec.log("world/boxes", rr.Boxes3D(centers=centres, half_sizes=halves, quaternions=quats))


def run(box_set: str = "env2r", n: int = 5, seed: int = 0, noise: str = "default", rrd: str | None = None,
        out=sys.stdout) -> list:
    """Place up to n boxes; returns the PlacementResults (stops early when the heuristic finds no place)."""
    from agents.heuristics import heuristic
    from twin.camera import CameraRenderer
    from twin.heightmap import CellRule
    from twin.noise import apply_noise, load_noise
    from twin.perception import Perception, calibration_from_model
    from twin.task import PackingTwin

    tw = PackingTwin(box_set, seed=seed, max_boxes=max(n, 1))
    W, L, H = tw.box_set.bin_size
    rule = CellRule.from_box_set(tw.box_set)
    import mujoco
    mujoco.mj_forward(tw.m, tw.d)
    cam = CameraRenderer(tw.m, tw.h.camera)
    perception = Perception(calibration_from_model(tw.m, tw.d, tw.h.camera), rule)
    spec = load_noise(noise)
    rng = np.random.default_rng(seed + 1)
    seen = None  # the previous frame's perception (holes keep the height last seen)
    rec = None
    if rrd:
        import rerun
        rec = rerun.RecordingStream("boxtwin_demo")
        rec.save(rrd)
    results = []
    print(f"{'#':>2} {'sku':<10} {'action':<12} {'outcome':<11} {'pos mm':>7} {'yaw deg':>7} {'tilt deg':>8} "
          f"{'z mm':>6} {'hm +-1':>6} {'wall s':>6}", file=out)
    for k in range(n):
        slot = tw.present_next()
        fail = tw.pick()
        sku = tw.sku(slot)
        if fail is not None:
            results.append(fail)
            print(f"{k:>2} {sku.sku:<10} {'-':<12} {fail.outcome.value:<11} {fail.detail}", file=out)
            continue
        depth = apply_noise(cam.depth(tw.d), cam.intrinsics, spec, rng)
        seen = perception(depth, prior=seen)
        perceived = seen.heightmap
        true_hm = tw.true_heightmap()
        box = torch.tensor([sku.cells], dtype=torch.long)
        act, found = heuristic(torch.from_numpy(perceived)[None], box, H)
        if not bool(found[0]):
            print(f"{k:>2} {sku.sku:<10} heuristic found no feasible placement: bin full, stopping", file=out)
            break
        r, x, y = (int(v) for v in act[0])
        wp, lp = (sku.cells[1], sku.cells[0]) if r else (sku.cells[0], sku.cells[1])
        support = int(perceived[x:x + wp, y:y + lp].max())
        res = tw.place((r, x, y), support_cells=support, heightmap=perceived)
        results.append(res)
        hm_ok = float(np.mean(np.abs(perceived - true_hm) <= 1))  # perceived vs exact, before this box
        print(f"{k:>2} {sku.sku:<10} {str((r, x, y)):<12} {res.outcome.value:<11} {res.pos_err_mm:7.2f} "
              f"{res.yaw_err_deg:7.2f} {res.tilt_deg:8.2f} {res.z_err_mm:6.1f} {hm_ok:6.1%} {res.wall_time:6.2f}", file=out)
        if rec is not None:
            _rr_log(rec, k, tw, depth, perceived, tw.true_heightmap())
    ok = [r for r in results if r.success]
    pos = [r.pos_err_mm for r in results if np.isfinite(r.pos_err_mm)]
    yaw = [r.yaw_err_deg for r in results if np.isfinite(r.yaw_err_deg)]
    if results:
        print(f"placed {len(ok)}/{len(results)}; median error {np.median(pos) if pos else float('nan'):.2f} mm, "
              f"{np.median(yaw) if yaw else float('nan'):.2f} deg", file=out)
    if rec is not None:
        rec.flush()
        rec.disconnect()  # closes the file sink: the recording is complete on disk
        print(f"wrote {rrd}", file=out)
    cam.close()
    return results


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m twin.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", default="env2r", help="box set with a SKU catalogue (default: %(default)s)")
    ap.add_argument("--n", type=int, default=5, help="boxes to place (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", default="default", help="D435i noise preset or file: none, default, high (default: %(default)s)")
    ap.add_argument("--rrd", default=None, help="write a rerun recording here")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"--n must be >= 1, got {args.n}")
    try:
        results = run(args.boxes, args.n, args.seed, args.noise, args.rrd)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0 if results and all(r.success for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
