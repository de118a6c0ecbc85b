"""Which cell rule reads twin episodes best? ``python -m eval.bench_cell_rule``.

Runs eval.real_sim episodes (shipped H2RL and the heuristic on env2r, default D435i noise, the shipped
perception deciding), keeps every depth frame perception saw with the true surface heights from the box
poses at that moment, then re-reads all frames under each candidate rule (twin.heightmap.CellRule's
below_m / floor_m, twin.perception.Perception's min_sub, with or without the previous frame for holes) and
scores the levels against the true map under the same rule.

    python -m eval.bench_cell_rule --episodes 10 --seed 0 [--json runs/bench_cell_rule.json]
"""
from __future__ import annotations

import sys
import time

import numpy as np

# (label, below_m [m], floor_m [m], min_sub, previous frame for holes, 2x2 opening, sub-cell statistic)
VARIANTS = (
    ("7 mm, max (earlier rule)", 0.007, 0.0, 3, False, False, "max"),
    ("7.5 mm, max", 0.0075, 0.0, 3, False, False, "max"),
    ("7.5 mm + floor 5 mm, max", 0.0075, 0.005, 3, False, False, "max"),
    ("7.5 mm + floor 5 mm + prior, max", 0.0075, 0.005, 3, True, False, "max"),
    ("7.5 mm + floor 5 mm + prior + min_sub 6, max", 0.0075, 0.005, 6, True, False, "max"),
    ("7.5 mm + floor 5 mm + prior + min_sub 6, max + opening", 0.0075, 0.005, 6, True, True, "max"),
    ("7.5 mm + floor 5 mm + prior + min_sub 6, mean", 0.0075, 0.005, 6, True, False, "mean"),
    ("7.5 mm + floor 5 mm + prior + min_sub 6, mean + opening", 0.0075, 0.005, 6, True, True, "mean"),
    ("8.5 mm + floor 5 mm + prior + min_sub 6, mean", 0.0085, 0.005, 6, True, False, "mean"),
)


def collect(episodes: int, seed: int, policies: list[str], quiet: bool) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """(policy, episode, depth [m], true surface height per cell [m]) for every frame perceived."""
    from eval import real_sim as rs
    from twin.heightmap import CellRule, true_heightmap_from_physics

    args = rs.build_parser().parse_args(["--boxes", "env2r", "--rrd", "none", "--quiet", "--episodes", str(episodes),
                                         "--seed", str(seed)])
    setup = rs.make_setup(args)
    rule = CellRule.from_box_set(setup.grid_set)
    frames: list = []
    cache: dict = {}
    recorder = rs.Recorder(None)
    for name in policies:
        for e in range(episodes):
            def observer(depth, _seen, cell, name=name, e=e):
                tw = cell.twin
                W, L, _ = setup.grid_set.bin_size
                geoms = [int(tw.h.box_geom[s]) for s in tw.placed]
                h = (true_heightmap_from_physics(tw.m, tw.d, rule, geoms=geoms).height_m if geoms
                     else np.zeros((W, L)))
                frames.append((name, e, depth.astype(np.float32), h))
            pol = rs.build_policy(name, setup, e, None, "cpu", cache)
            r = rs.run_episode(setup, name, pol, e, recorder, observer=observer)
            if not quiet:
                print(f"  {name} episode {e}: {len(r.steps)} boxes, exec SU {100 * r.exec_su:.1f} %", file=sys.stderr)
    return frames


def score(frames, calibration, bin_cells, cell_m, variant) -> dict:
    from twin.heightmap import CellRule
    from twin.perception import Perception

    label, below, floor, min_sub, use_prior, opening, stat = variant
    rule = CellRule(tuple(bin_cells), cell_m, below_m=below, floor_m=floor)
    per = Perception(calibration, rule, min_sub=min_sub, opening=opening, sub_stat=stat)
    wrong = low = n = n_low = above = 0
    prev, key = None, None
    for name, e, depth, h in frames:
        if (name, e) != key:
            prev, key = None, (name, e)
        out = per(depth, prior=prev if use_prior else None)
        prev = out
        truth = rule.levels(h)
        err = out.heightmap != truth
        wrong += int(err.sum())
        n += err.size
        low += int((err & (truth < 20)).sum())
        above += int((out.heightmap > truth).sum())
        n_low += int((truth < 20).sum())
    return {"rule": label, "below_mm": below * 1000, "floor_mm": floor * 1000, "min_sub": min_sub, "prior": use_prior,
            "opening": opening,
            "wrong_pct": 100.0 * wrong / n, "wrong_under_20_pct": 100.0 * low / max(n_low, 1),
            "above_pct": 100.0 * above / n}


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(prog="python -m eval.bench_cell_rule", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10, help="episodes per policy (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", nargs="+", default=["h2rl", "heuristic"])
    ap.add_argument("--json", default=None, help="write the table to this JSON file")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    from agents.boxes import load_box_set
    from twin.perception import load_calibration

    t0 = time.perf_counter()
    frames = collect(args.episodes, args.seed, args.policy, args.quiet)
    bs = load_box_set("env2r")
    cal = load_calibration()
    rows = [score(frames, cal, bs.bin_size, bs.cell_mm / 1000.0, v) for v in VARIANTS]
    doc = {"command": "python -m eval.bench_cell_rule " + " ".join(argv if argv is not None else sys.argv[1:]),
           "frames": len(frames), "episodes": args.episodes, "policies": args.policy, "seed": args.seed,
           "rows": rows, "wall_s": round(time.perf_counter() - t0, 1)}
    print(f"eval.bench_cell_rule: {len(frames)} frames of {args.episodes} env2r episodes x {', '.join(args.policy)}, "
          f"default noise, seed {args.seed}")
    print(f"{'rule':<58} {'wrong cells %':>13} {'wrong under level 20 %':>22} {'read too high %':>15}")
    for r in rows:
        print(f"{r['rule']:<58} {r['wrong_pct']:13.3f} {r['wrong_under_20_pct']:22.3f} {r['above_pct']:15.3f}")
    if args.json:
        from eval.real_sim import atomic_json

        atomic_json(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
