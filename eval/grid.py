"""Evaluate a packing policy on the grid.

    python -m eval.grid --env env1 --policy heuristic --episodes 1000 --seed 0 [--json]

Prints SU mean +- standard error and boxes per episode. Episode e under seed s always gets the
same boxes, so policies run with the same seed are compared on the same sequences. ``--trace PATH``
writes one JSON line per episode (the box sequence and each decision ``[r, x, y, z]`` as executed), so
an episode can be replayed under another implementation of the rules.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from agents.atomic import JsonLines
from agents.boxes import BoxSetError, load_box_set
from agents.cli import Parser, device, on_off, output_path, seed
from agents.evaluate import tagged
from agents.heuristics import NOISE_MODES, SCANS
from agents.learned import MASK_MODES
from agents.lookahead import SCORES
from agents.policy import POLICIES, RULESETS, evaluate, get_ruleset, make_policy


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m eval.grid", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", "--boxes", dest="env", default="env1", help="env1, env2, env2r or a box-set JSON path")
    p.add_argument("--policy", default="heuristic",
                   help=f"one of {', '.join(POLICIES)}, or module.path:factory (your packer: agents.plugin)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--rules", default="literal", help=f"rule set: {', '.join(RULESETS)} (see docs/grid.md)")
    p.add_argument("--support", type=float, default=None, help="override the rule set's support ratio")
    p.add_argument("--rotation", type=on_off, default=None, metavar="{on,off}",
                   help="whether a box may turn 90 deg about z (default: the rule set's, on)")
    p.add_argument("--trace", type=output_path, default=None, metavar="PATH",
                   help="write one JSON line per episode: boxes and decisions (r, x, y, z) as executed")
    p.add_argument("--scan", default=None, help=f"override the heuristic's scan order: {', '.join(SCANS)}")
    p.add_argument("--noise-mode", default=None, help=f"override how the noisy heuristic treats a shift: {', '.join(NOISE_MODES)}")
    p.add_argument("--checkpoint", default=None, help="learned policies: a checkpoint file instead of the shipped one")
    p.add_argument("--lookahead", type=int, default=0, metavar="K",
                   help="learned policies: re-rank the actor's top K feasible placements by the critic's expected "
                        "after-state value (agents.lookahead); 0 = off")
    p.add_argument("--lookahead-score", default="critic", choices=SCORES,
                   help="what ranks the lookahead's candidates: the critic's expected value, or (control) the share of "
                        "next boxes that fit")
    p.add_argument("--plan", type=int, default=0, metavar="N",
                   help="learned policies: plan each decision with N sampled futures, completed by the agent's own greedy "
                        "decisions (agents.planner); 0 = off")
    p.add_argument("--plan-candidates", type=int, default=8, metavar="M", help="--plan: the agent's M preferred placements are compared")
    p.add_argument("--plan-horizon", type=int, default=20, metavar="K", help="--plan: boxes per sampled future")
    p.add_argument("--mask", default="env", choices=MASK_MODES,
                   help="learned policies: block actions by the env's exact mask, by the feasibility head's prediction, "
                        "or by the head with the bin's lid checked by arithmetic (predicted-lid; docs/learning.md)")
    p.add_argument("--feas-threshold", type=float, default=0.5,
                   help="--mask predicted: an action is allowed where P(feasible) > this (0 < t < 1)")
    p.add_argument("--perturb", default=None, metavar="MODEL",
                   help="decide on perceived maps drawn from this perception error model (agents.perturb: default, high "
                        "in assets/d435i/perception_errors.json, or a model file); the true map judges the decisions")
    p.add_argument("--perturb-redraw", default="change", choices=("change", "step"),
                   help="--perturb: keep a cell's drawn error while its true level and class stay (change) or draw every "
                        "cell afresh at every decision (step)")
    p.add_argument("--batch", type=int, default=256, help="episodes run in parallel")
    p.add_argument("--device", type=device, default="cpu")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    return p


def run(args) -> dict:
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.batch < 1:
        raise ValueError(f"--batch must be >= 1, got {args.batch}")
    if args.plan < 0 or args.plan_candidates < 1 or args.plan_horizon < 1:
        raise ValueError(f"--plan N needs N >= 0 (0 = off), --plan-candidates and --plan-horizon >= 1; got {args.plan}, "
                         f"{args.plan_candidates}, {args.plan_horizon}")
    if not 0.0 < args.feas_threshold < 1.0:
        raise ValueError(f"--feas-threshold must be in (0, 1), got {args.feas_threshold}")
    rs = get_ruleset(args.rules, rotation=args.rotation)
    box_set = load_box_set(args.env)
    if args.perturb:
        from agents.perturb import load_errors

        errors = load_errors(args.perturb)
    rules = dataclasses.replace(rs.rules, support=args.support) if args.support is not None else rs.rules
    reading = rs.reading
    if args.scan is not None:
        if args.scan not in SCANS:
            raise ValueError(f"--scan must be one of {', '.join(SCANS)}, got {args.scan!r}")
        reading = dataclasses.replace(reading, scan=args.scan)
    if args.noise_mode is not None:
        if args.noise_mode not in NOISE_MODES:
            raise ValueError(f"--noise-mode must be one of {', '.join(NOISE_MODES)}, got {args.noise_mode!r}")
        reading = dataclasses.replace(reading, noise_mode=args.noise_mode)
    policy = make_policy(args.policy, box_set, seed=args.seed, reading=reading, checkpoint=args.checkpoint, device=args.device,
                         rules=args.rules, mask_mode=args.mask, feas_threshold=args.feas_threshold, grid_rules=rules)
    if args.lookahead:
        from agents.lookahead import CriticLookahead
        from agents.policy import LEARNED_POLICIES

        if args.policy not in LEARNED_POLICIES or args.lookahead < 0:
            raise ValueError(f"--lookahead K (K >= 1) applies to learned policies ({', '.join(LEARNED_POLICIES)}), "
                             f"got K={args.lookahead} for {args.policy!r}")
        policy = CriticLookahead(policy, box_set, args.lookahead, rules, score=args.lookahead_score)
    if args.plan:
        from agents.planner import PlannerConfig, RolloutPlanner
        from agents.policy import LEARNED_POLICIES

        if args.policy not in LEARNED_POLICIES or args.lookahead or args.mask != "env":
            raise ValueError(f"--plan N applies to learned policies ({', '.join(LEARNED_POLICIES)}) with the env mask and "
                             f"without --lookahead; got {args.policy!r}")
        cfg = PlannerConfig(candidates=args.plan_candidates, samples=args.plan, horizon=args.plan_horizon, seed=args.seed)
        planner = RolloutPlanner(box_set, rules, cfg, agent=policy)
        policy = lambda b: planner(b.heightmap, b.box, b.mask)  # noqa: E731
    if args.perturb:
        from agents.perturb import PerceivedPolicy

        policy = PerceivedPolicy(policy, errors, rules, seed=args.seed, redraw=args.perturb_redraw)
    from tqdm import tqdm

    with tqdm(total=args.episodes, desc=f"{box_set.name} {args.policy}", unit="ep", file=sys.stderr,
              disable=None if args.episodes >= 200 else True, leave=False) as bar:
        if args.trace is not None:
            with JsonLines(args.trace) as out:
                res = evaluate(policy, box_set, args.episodes, seed=args.seed, rules=rules, batch_size=args.batch,
                               device=args.device, progress=bar, trace=tagged(out.write, policy=args.policy))
        else:
            res = evaluate(policy, box_set, args.episodes, seed=args.seed, rules=rules, batch_size=args.batch,
                           device=args.device, progress=bar)
    mean, sem = res.metric(rs.su_metric)
    return {
        "env": box_set.name,
        "policy": args.policy,
        "lookahead": args.lookahead,
        "plan": {"samples": args.plan, "candidates": args.plan_candidates, "horizon": args.plan_horizon} if args.plan else None,
        "mask": args.mask,
        "perturb": args.perturb,
        "perturb_redraw": args.perturb_redraw if args.perturb else None,
        "feas_threshold": args.feas_threshold if args.mask != "env" else None,
        "lookahead_score": args.lookahead_score if args.lookahead else None,
        "rules": rs.name,
        "support": rules.support,
        "feasibility": rules.feasibility,
        "rotation": "on" if rules.rotation else "off",
        "su_metric": rs.su_metric,
        "su_mean": mean,
        "su_sem": sem,
        "su_volume_mean": res.su_mean,
        "compactness_mean": res.compactness_mean,
        "boxes_mean": res.boxes_mean,
        "episodes": res.episodes,
        "seed": args.seed,
        "wall_s": round(res.wall_s, 3),
    }


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    try:
        out = run(args)
    except (BoxSetError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(out))
    else:
        look = f" + lookahead {out['lookahead']} ({out['lookahead_score']})" if out["lookahead"] else ""
        look += (f" + plan ({out['plan']['samples']} futures x {out['plan']['candidates']} candidates, "
                 f"horizon {out['plan']['horizon']})") if out["plan"] else ""
        look += (f", {out['mask'].replace('-', ' + ')} mask (threshold {out['feas_threshold']})" if out["mask"] != "env"
                 else "")
        look += f", perceived maps ({out['perturb']}, redrawn on {out['perturb_redraw']})" if out["perturb"] else ""
        print(f"{out['env']} {out['policy']}{look} [rules {out['rules']}, rotation {out['rotation']}]: "
              f"SU {100 * out['su_mean']:.2f} % +- {100 * out['su_sem']:.2f} ({out['su_metric']}) over "
              f"{out['episodes']} episodes, {out['boxes_mean']:.2f} boxes/episode, seed {out['seed']}, {out['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
