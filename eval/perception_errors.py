"""Measure what perception gets wrong in the twin, as a model the grid can train on (agents.perturb).

    python -m eval.perception_errors --name high --noise high --frames 5 --episodes 10 [--policy h2rl heuristic]
        [any cell flag of eval.real_sim] [--out assets/d435i/perception_errors.json]

Plays main-job episodes (eval.episodes.run_episode, the same cell, perception and seeds as eval.real_sim with the
same flags) and compares every perceived heightmap with the true one of the same moment. Cells are classed on the
true map (agents.perturb.cell_classes: flat, edge, foot, wall) and each class's share of cells read d levels off
(d = -2..2, larger errors counted at +-2) is the model stored under --name in --out (other models in the file are
kept), with the command, the cell settings and the cell counts as its source. Prints the table.
Exit status: 0 on success, 2 on bad arguments (one-line error).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose a backend

import sys

import numpy as np

from agents.jsonfile import JsonFileError, read_json
from agents.perturb import CLASSES, DEFAULT_FILE, FORMAT, LEVELS, HeightmapErrors, cell_classes

_CACHE: dict = {}


def _counts(perceived: np.ndarray, true_hm: np.ndarray) -> np.ndarray:
    """int64 [classes, levels]: cells of each class of `true_hm` read each level off in `perceived`."""
    import torch

    cls = cell_classes(torch.from_numpy(np.asarray(true_hm, np.int64))).numpy()
    d = np.clip(np.asarray(perceived, np.int64) - true_hm, LEVELS[0], LEVELS[-1]) - LEVELS[0]
    out = np.zeros((len(CLASSES), len(LEVELS)), np.int64)
    np.add.at(out, (cls.ravel(), d.ravel()), 1)
    return out


def error_job(job: tuple) -> tuple[np.ndarray, int]:
    """One episode in a worker: (setup, policy, episode, checkpoint, device) -> (counts [classes, levels], frames)."""
    from eval.episodes import Recorder, build_policy, run_episode

    setup, name, episode, checkpoint, device = job
    pol = build_policy(name, setup, episode, checkpoint, device, _CACHE)
    total = np.zeros((len(CLASSES), len(LEVELS)), np.int64)
    frames = [0]

    def observer(depth, seen, cell):
        true_hm = cell.true_heightmap()
        if true_hm is not None:
            total[...] += _counts(seen.heightmap, true_hm)
            frames[0] += 1

    run_episode(setup, name, pol, episode, Recorder(None), observer=observer)
    return total, frames[0]


def fit(counts: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """Per class, the measured share of each error level (a class never seen reads exactly)."""
    rows = []
    for row in counts:
        n = row.sum()
        if n == 0:
            rows.append(tuple(1.0 if lv == 0 else 0.0 for lv in LEVELS))
        else:
            rows.append(tuple(float(v) / float(n) for v in row))
    return tuple(rows)


def build_parser():
    from agents.cli import output_path
    from eval.real_sim import build_parser as real_sim_parser

    p = real_sim_parser()
    p.prog = "python -m eval.perception_errors"
    p.description = __doc__.split("\n\n")[0]
    p.add_argument("--name", required=True, help="the model's name in --out (e.g. default, high)")
    p.add_argument("--out", type=output_path, default=DEFAULT_FILE, help="model file to add the model to (default: %(default)s)")
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = build_parser()
    args = p.parse_args(argv)
    for flag, val, default in (("--sweep", args.sweep, None), ("--json", args.json, None), ("--trace", args.trace, None),
                               ("--rrd", args.rrd, None), ("--resume", args.resume, False), ("--spawn", args.spawn, False),
                               ("--ray-address", args.ray_address, None)):
        if val != default:
            p.error(f"{flag} is eval.real_sim's, not this tool's: leave it out")
    args.episodes = 10 if args.episodes is None else args.episodes
    from agents.atomic import atomic_json
    from agents.policy import LEARNED_POLICIES
    from eval.episodes import DEFAULT_POLICIES, RealSimError, check_policies, git_commit, make_setup
    from eval.parallel import ordered_map

    args.policy = args.policy or list(DEFAULT_POLICIES)
    try:
        setup = make_setup(args)
        names = check_policies(args, setup)
    except RealSimError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    doc = {"format": FORMAT, "models": {}}
    if args.out.exists():
        try:
            doc = read_json(args.out)
        except JsonFileError as e:
            print(f"error: --out {args.out}: {e}; give a new file or a model file", file=sys.stderr)
            return 2
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            print(f"error: --out {args.out} is not a {FORMAT} file; give a new file or a model file", file=sys.stderr)
            return 2
    jobs = [(setup, n, e, args.checkpoint if n in LEARNED_POLICIES else None, args.device)
            for n in names for e in range(args.episodes)]
    counts = np.zeros((len(CLASSES), len(LEVELS)), np.int64)
    frames = 0
    for i, (c, f) in enumerate(ordered_map(error_job, jobs, min(args.workers, len(jobs)))):
        counts += c
        frames += f
        if not args.quiet:
            print(f"\r{i + 1}/{len(jobs)} episodes, {frames} frames", end="", file=sys.stderr, flush=True)
    if not args.quiet:
        print(file=sys.stderr)
    model = HeightmapErrors(args.name, fit(counts))
    doc.setdefault("models", {})[args.name] = {
        "source": {"command": "python -m eval.perception_errors " + " ".join(argv), "git_commit": git_commit(),
                   "boxes": setup.grid_set.name, "noise": setup.noise_name, "frames": setup.frames,
                   "profile": setup.profile.name, "anchor_mm": setup.anchor_mm, "region_mm": setup.region_mm,
                   "opening": setup.opening,
                   "policies": names, "episodes": args.episodes, "frames_seen": frames},
        "levels": list(LEVELS),
        "classes": {c: {"cells": int(counts[i].sum()), "counts": counts[i].tolist(), "probs": list(model.probs[i])}
                    for i, c in enumerate(CLASSES)},
    }
    atomic_json(doc, args.out)
    print(f"perception errors {args.name!r}: {frames} frames, noise {setup.noise_name}, {setup.frames} frame(s) fused")
    print(f"{'class':6} {'cells':>8} " + " ".join(f"{lv:+d}".rjust(7) for lv in LEVELS) + "  wrong %")
    for i, c in enumerate(CLASSES):
        print(f"{c:6} {int(counts[i].sum()):8d} " + " ".join(f"{100 * v:7.3f}" for v in model.probs[i])
              + f"  {100 * model.wrong()[i]:6.3f}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
