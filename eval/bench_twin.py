"""Twin benchmark: physical success and accuracy of scripted placements, real-time factor, timings.

    python -m eval.bench_twin [--placements 100] [--seed 0] [--noise default] [--out PATH.json]

A. Episodes of env2r boxes packed by the paper's heuristic on the perceived (noisy D435i) heightmap,
   executed by the twin (pick, transfer, touch-down, release, settle), until --placements placements;
   a new episode starts when the heuristic finds no place. Each outcome is counted by name.
B. 20 boxes (R12-12-05, 2 x 2 per layer, 5 layers) set in the bin: raw mj_step real-time factor,
   then one full pick-and-place of a 21st box onto the stack (real-time factor and wall time).
C. IK time per mink QP solve over all of A (the streamed set-points), and ArmIK.solve iterated to
   0.1 mm from above the bin to the bin's corner cells, floor and top level.
Prints a JSON summary (and writes it atomically to --out); exit 1 when a target is missed.
"""
from __future__ import annotations

import json
import os
import sys
import time

import mujoco
import numpy as np
import torch

TARGETS = {"median_pos_err_mm": 3.0, "median_yaw_err_deg": 1.0, "success_rate": 0.99, "rtf_20_boxes": 5.0,
           "pick_place_wall_s": 2.0, "ik_ms_per_solve": 5.0}


def placements(n: int, seed: int, noise: str, log=print):
    from agents.heuristics import heuristic
    from twin.camera import CameraRenderer
    from twin.heightmap import CellRule
    from twin.noise import apply_noise, load_noise
    from twin.outcome import Tally
    from twin.perception import Perception, calibration_from_model
    from twin.task import PackingTwin

    tally, walls, solves, rows = Tally(), [], [], []
    spec = load_noise(noise)
    ep = 0
    while tally.n < n:
        tw = PackingTwin("env2r", seed=seed + ep, max_boxes=24)
        mujoco.mj_forward(tw.m, tw.d)
        H = tw.box_set.bin_size[2]
        cam = CameraRenderer(tw.m, tw.h.camera)
        perception = Perception(calibration_from_model(tw.m, tw.d, tw.h.camera), CellRule.from_box_set(tw.box_set))
        rng = np.random.default_rng(10_000 + seed + ep)
        seen = None  # the previous frame's perception
        for _ in range(24):
            if tally.n >= n:
                break
            slot = tw.present_next()
            sku = tw.sku(slot)
            t0 = time.perf_counter()
            fail = tw.pick()
            t_pick = time.perf_counter() - t0
            if fail is not None:
                tally.add(fail)
                rows.append({"episode": ep, "sku": sku.sku, "outcome": fail.outcome.value, "detail": fail.detail})
                continue
            seen = perception(apply_noise(cam.depth(tw.d), cam.intrinsics, spec, rng), prior=seen)
            hm = seen.heightmap
            act, found = heuristic(torch.from_numpy(hm)[None], torch.tensor([sku.cells]), H)
            if not bool(found[0]):
                break
            r, x, y = (int(v) for v in act[0])
            wp, lp = (sku.cells[1], sku.cells[0]) if r else sku.cells[:2]
            t1 = time.perf_counter()
            res = tw.place((r, x, y), support_cells=int(hm[x:x + wp, y:y + lp].max()), heightmap=hm)
            walls.append(t_pick + time.perf_counter() - t1)
            tally.add(res)
            rows.append({"episode": ep, "sku": sku.sku, "action": [r, x, y], "outcome": res.outcome.value,
                         "pos_err_mm": res.pos_err_mm, "aim_err_mm": res.aim_err_mm, "yaw_err_deg": res.yaw_err_deg, "tilt_deg": res.tilt_deg,
                         "z_err_mm": res.z_err_mm, "disturbance_mm": res.disturbance_mm, "sim_s": res.sim_time,
                         "detail": res.detail})
            if not res.success:
                log(f"  episode {ep}: {sku.sku} at {(r, x, y)} -> {res.outcome.value} "
                    f"(pos {res.pos_err_mm:.1f} mm, yaw {res.yaw_err_deg:.2f} deg, tilt {res.tilt_deg:.1f} deg) {res.detail}")
        solves += tw.ik.solve_times
        cam.close()
        log(f"  episode {ep}: {len(tw.placed)} boxes placed, {tally.n} placements so far")
        ep += 1
    return tally, walls, solves, rows, ep


def rtf_20_boxes(seed: int):
    from twin.task import PackingTwin
    tw = PackingTwin("env2r", seed=seed, max_boxes=21, sequence=[0] * 21)
    o, c = tw.bin_origin, tw.c
    k = 0
    hz = tw.m.geom_size[tw.h.box_geom[0]][2]
    for layer in range(5):
        for x, y in ((0, 0), (12, 0), (0, 12), (12, 12)):
            tw.task.place_directly(tw.m, tw.d, k, o + [(x + 6) * c, (y + 6) * c, layer * (2 * hz + 1e-4) + hz + 1e-4], 0.0)
            tw.placed.append(k)
            k += 1
    mujoco.mj_forward(tw.m, tw.d)
    for _ in range(500):
        mujoco.mj_step(tw.m, tw.d)
    n = 2500
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(tw.m, tw.d)
    raw = n * tw.m.opt.timestep / (time.perf_counter() - t)
    ncon = int(tw.d.ncon)
    tw.present_next()
    t_sim, t = tw.d.time, time.perf_counter()
    fail = tw.pick()
    res = fail if fail is not None else tw.place((0, 0, 0))
    wall = time.perf_counter() - t
    o = tw.bin_origin
    size = np.array(tw.box_set.bin_size[:2]) * c
    inside = sum(1 for sl in range(21) if np.all((tw.box_pose(sl)[0][:2] - o[:2] >= 0) & (tw.box_pose(sl)[0][:2] - o[:2] <= size)))
    return {"raw_mj_step_rtf": raw, "contacts": ncon, "boxes_in_bin_after": inside, "pick_place_rtf": (tw.d.time - t_sim) / wall,
            "pick_place_wall_s": wall, "pick_place_sim_s": tw.d.time - t_sim, "outcome": res.outcome.value,
            "pos_err_mm": res.pos_err_mm}


def ik_convergence():
    """Time for ArmIK.solve (iterated to 0.1 mm / 1 mrad) from above the bin to each corner cell at the
    floor and at the top level, for the largest box; returns (median ms, max ms, all converged)."""
    from agents.boxes import load_box_set
    from twin.arm import HOME
    from twin.motion import ArmIK, build_ik_model, tool_down
    bs = load_box_set("env2r")
    W, L, H = bs.bin_size
    c = bs.cell_mm / 1000
    ik = ArmIK(build_ik_model(bs.bin_size, bs.cell_mm))
    m = ik.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    o = d.site_xpos[m.site("bin_origin").id].copy()
    w = max(s.cells[0] for s in bs.skus)
    times, ok = [], True
    for cx in (w / 2 * c, (W - w / 2) * c):
        for cy in (w / 2 * c, (L - w / 2) * c):
            for z in (min(s.cells[2] for s in bs.skus) * c, H * c):
                ik.set_q(HOME)
                ik.solve(o + [cx, cy, H * c + 0.15], tool_down(np.pi / 2), max_iters=400)
                t = time.perf_counter()
                r = ik.solve(o + [cx, cy, z], tool_down(np.pi / 2), max_iters=400)
                times.append(time.perf_counter() - t)
                ok &= r.converged
    return 1e3 * float(np.median(times)), 1e3 * float(np.max(times)), bool(ok)


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m eval.bench_twin", description=__doc__.splitlines()[0])
    ap.add_argument("--placements", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", default="default", help="D435i noise preset: none, default, high")
    ap.add_argument("--out", default=None, help="write the JSON summary (and per-placement rows) here")
    args = ap.parse_args(argv)
    if args.placements < 1:
        ap.error(f"--placements must be >= 1, got {args.placements}")
    log = lambda s: print(s, file=sys.stderr)
    t0 = time.perf_counter()
    tally, walls, solves, rows, episodes = placements(args.placements, args.seed, args.noise, log)
    b = rtf_20_boxes(args.seed)
    ik_med, ik_max, ik_ok = ik_convergence()
    s = tally.summary()
    summary = {
        "command": "python -m eval.bench_twin " + " ".join(argv if argv is not None else sys.argv[1:]),
        "episodes": episodes, **s,
        "median_aim_err_mm": float(np.nanmedian([r.get("aim_err_mm", np.nan) for r in rows] or [np.nan])),
        "pick_place_wall_s": {"median": float(np.median(walls)), "p95": float(np.percentile(walls, 95)), "max": float(np.max(walls))},
        "ik_ms_per_solve": {"mean": 1e3 * float(np.mean(solves)), "p50": 1e3 * float(np.median(solves)),
                            "p99": 1e3 * float(np.percentile(solves, 99)), "n": len(solves)},
        "ik_corner_solve_ms": {"median": ik_med, "max": ik_max, "all_converged": ik_ok},
        "twenty_boxes": b, "bench_wall_s": time.perf_counter() - t0,
    }
    checks = {"median_pos_err_mm": s["median_pos_err_mm"] <= TARGETS["median_pos_err_mm"],
              "median_yaw_err_deg": s["median_yaw_err_deg"] <= TARGETS["median_yaw_err_deg"],
              "success_rate": s["success_rate"] >= TARGETS["success_rate"] and s["n"] >= 100,
              "rtf_20_boxes": b["pick_place_rtf"] >= TARGETS["rtf_20_boxes"],
              "pick_place_wall_s": summary["pick_place_wall_s"]["max"] <= TARGETS["pick_place_wall_s"],
              "ik_ms_per_solve": summary["ik_ms_per_solve"]["mean"] <= TARGETS["ik_ms_per_solve"]}
    summary["targets"] = TARGETS
    summary["met"] = checks
    print(json.dumps(summary, indent=1))
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump({**summary, "rows": rows}, f, indent=1)
        os.replace(tmp, args.out)
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
