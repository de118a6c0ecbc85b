"""The main job: a policy packs real boxes in the twin, measured against what the grid plans.

    python -m eval.real_sim --boxes env2r [--policy h2rl heuristic] [--episodes 10] [--seed 0]
        [--rules literal|paper] [--buffer k] [--noise default] [--calibration FILE] [--rrd PATH] [--json PATH]
    python -m eval.real_sim --sweep noise|calibration|profile   (eval.real_sweep: SU vs noise / calibration error /
                                                              each imperfection of the real profile)

Per box: it arrives at the pick station (twin.task), the arm picks it, the D435i depth is rendered
and noised (twin.noise), perception turns it into a heightmap with the calibration file
(twin.perception), the policy chooses (r, x, y) with feasibility judged on that perceived map, mink
places the box with its bottom on the perceived support, physics settles and the outcome is read
(twin.outcome). Episode e's boxes are agents.stream's boxes of episode e under --seed, so every
policy, and the grid, sees the same sequences.

An episode ends as on the grid (no feasible placement on the perceived map, or the policy chose an
infeasible one: the noisy heuristic), on a physical failure
(an outcome in FATAL, named), or at --max-boxes. Measured per episode:
  executed SU  : grid volume (cells) of the boxes resting inside the bin at the end, from their true
                 poses / bin volume (also in physical mm^3 as exec_su_mm3: real boxes are 1-3 mm under their cells)
  planned SU   : the grid engine replaying the same decisions on the true grid state (an action the
                 true grid rejects ends the replay, as in the MDP)
  grid SU      : the same policy on the grid alone (exact heightmaps, no physics), same episodes
Exit status: 0 on a completed run, 2 on bad arguments (one-line error).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose a backend

import argparse
import json
import sys
from dataclasses import asdict

from agents.atomic import atomic_json
from agents.ray_backend import RayBackendError
from agents.cli import Parser, device, on_off, output_dir, output_path, progress, seed
from agents.learned import MASK_MODES
from agents.policy import LEARNED_POLICIES, POLICIES, RULESETS
from agents.provenance import platform_info
from eval.episodes import (COLUMNS, DEFAULT_EPISODES, DEFAULT_MAX_BOXES, DEFAULT_POLICIES, DEFAULT_RRD, DIGITS, FATAL,
                           PAPER_ENV2R, RESUME_KEYS, EpisodeResult, RealSimError, Recorder, Setup, StepRecord, Tape,
                           add_grid_episode, blueprint, build_policy, check_policies, episode_from_dict, episode_job,
                           episode_sequence, format_table, get_ruleset, git_commit, grid_episode, grid_reference,
                           load_partial, main_job_episode, make_setup, resolve_policies, run_episode, summarise,
                           trace_line, twin_catalogue, worker_env)
from twin.perception import ANCHOR_SHARE

# the command line is this module's own; the rest is eval.episodes', named here for callers of eval.real_sim
__all__ = ["build_parser", "main", "run", "COLUMNS", "DEFAULT_EPISODES", "DEFAULT_MAX_BOXES", "DEFAULT_POLICIES", "DEFAULT_RRD",
           "DIGITS", "FATAL", "PAPER_ENV2R", "RESUME_KEYS", "EpisodeResult", "RealSimError", "Recorder", "Setup", "StepRecord",
           "Tape", "blueprint", "build_policy", "episode_from_dict", "episode_job", "episode_sequence", "format_table",
           "get_ruleset", "git_commit", "grid_episode", "grid_reference", "load_partial", "make_setup",
           "resolve_policies", "run_episode", "summarise", "trace_line", "twin_catalogue"]
def _rrd_path(value: str):
    return "none" if value.lower() == "none" else output_path(value)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m eval.real_sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--boxes", default="env2r", help="env2r (physical catalogue), env2 (a catalogue is derived) or a box-set JSON path")
    p.add_argument("--policy", nargs="+", default=None, help=f"one or more of {', '.join(POLICIES)}, or module.path:factory (agents.plugin) (default: h2rl heuristic)")
    p.add_argument("--episodes", type=int, default=None, help=f"episodes per policy (default: {DEFAULT_EPISODES}; --sweep: 2 per point)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--rules", default="literal", help=f"grid rule set: {', '.join(RULESETS)} (default: %(default)s)")
    p.add_argument("--rotation", type=on_off, default=None, metavar="{on,off}",
                   help="whether a box may turn 90 deg about z (default: the rule set's, on)")
    p.add_argument("--buffer", type=int, default=0, help="buffer control with k waiting boxes, 1..5 (learned policies)")
    p.add_argument("--lookahead", type=int, default=0, metavar="K",
                   help="learned policies: re-rank the actor's top K feasible placements by the critic's expected "
                        "after-state value over the next box (agents.lookahead); 0 = off")
    p.add_argument("--noise", default="default", help="D435i depth noise: none, default, high or a noise JSON file")
    p.add_argument("--opening", choices=("on", "off"), default="on",
                   help="2x2 opening of the perceived levels (twin.perception.open_levels; docs/main-job.md, 'Plan anchor') "
                        "(default: %(default)s)")
    p.add_argument("--anchor", type=float, default=None, metavar="MM",
                   help="plan anchor: a cell whose perceived height is within MM of the level the cell's own placements "
                        "should have built reads that level (twin.perception.Perception anchor_m; docs/main-job.md, 'Plan anchor'); "
                        f"0 = off (default: {ANCHOR_SHARE:g} of the catalogue's cell, 4.9 mm for env2r)")
    p.add_argument("--region", type=float, default=0.0, metavar="MM",
                   help="region anchor: each region of the plan's map (cells of one expected level) reads as one surface, "
                        "its median's level, for the cells within MM of that median (twin.perception.Perception region_m; "
                        "docs/main-job.md, 'Region anchor'); needs --anchor > 0; 0 = off (default: %(default)s)")
    p.add_argument("--frames", type=int, default=1, metavar="K",
                   help="depth frames per decision, fused by a per-sub-cell median (1 = one frame; docs/main-job.md, 'Noisy depth')")
    p.add_argument("--track-bin", choices=("on", "off"), default="off",
                   help="re-fit T_bin_cam from the bin's rim in every frame and re-aim perception when it has drifted "
                        "(twin.bin_pose; docs/main-job.md, 'Rim tracking')")
    p.add_argument("--profile", default="real",
                   help="how imperfect the cell is: ideal, real or a profile JSON file (twin.profile, "
                        "assets/cell/profiles.json; docs/main-job.md, 'Cell profiles') (default: %(default)s)")
    p.add_argument("--motion", nargs="+", default=None, metavar="KEY=VALUE",
                   help="the pick-and-place's speeds and clearances in place of twin.motion.MotionSpec's defaults, each in "
                        "its field's unit (e.g. nudge_margin=1: every nudge the full 1.5 mm; docs/main-job.md)")
    p.add_argument("--calibration", default=None, help="boxtwin.calibration/1 file for perception (default: assets/calibration/default.json)")
    p.add_argument("--calibration-error", default="none", metavar="KIND:AMOUNT",
                   help="perception's T_bin_cam off the camera's by a known amount, the camera staying where it is (as a "
                        "--sweep calibration point): shift_x:MM, shift_z:MM, tilt:DEG or yaw:DEG (default: none)")
    p.add_argument("--checkpoint", default=None, help="learned policies: a checkpoint instead of the shipped one")
    p.add_argument("--mask", default="env", choices=MASK_MODES,
                   help="learned policies: what blocks their infeasible actions on the perceived map, the env's mask or "
                        "their feasibility head (paper section III-C; predicted-lid adds the bin's lid; agents.learned) "
                        "(default: %(default)s)")
    p.add_argument("--max-boxes", type=int, default=DEFAULT_MAX_BOXES, help="boxes per episode at most (the twin's slot pool)")
    p.add_argument("--rrd", type=_rrd_path, default=None, help=f"rerun recording path; 'none' to skip (default: {DEFAULT_RRD})")
    p.add_argument("--spawn", action="store_true", help="also open the rerun viewer")
    p.add_argument("--json", type=output_path, default=None, help="write every number (summary and per episode/box) to this JSON file")
    p.add_argument("--trace", type=output_path, default=None, metavar="PATH",
                   help="write one JSON line per episode: boxes and decisions (r, x, y, z) as executed (as eval.grid --trace)")
    p.add_argument("--device", type=device, default="cpu", help="torch device of the learned agents (cpu, cuda)")
    p.add_argument("--sweep", default=None, choices=("noise", "calibration", "profile"),
                   help="robustness sweep instead: noise, calibration or profile (the ablation of --profile's imperfections; "
                        "eval.real_sweep)")
    p.add_argument("--out-dir", type=output_dir, default="runs/real_sweep", help="--sweep: where the table JSON and PNG go (default: %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue a killed run (or --sweep) from its partial --json (same settings)")
    p.add_argument("--workers", type=int, default=None,
                   help="episodes run at once in worker processes (default: one per core; 1: in this process); the "
                        "numbers, the recording and --json are the same for any count")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="run the episodes as Ray tasks instead: 'local' (a private Ray on this machine) or host:port "
                        "of a running cluster's head; the numbers are the same as with --workers 1")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def run(args) -> dict:
    """Run every policy; returns the JSON document (also written to --json)."""
    from eval.parallel import Workers

    setup = make_setup(args)
    if args.resume and not args.json:
        raise RealSimError("--resume needs --json PATH (the partial results to continue)")
    doc = _header(args, setup)
    done = load_partial(args.json, doc) if args.resume else {}  # a bad partial file fails before any process starts
    # the worker processes start now and import the episode code while this process loads the agents
    n_jobs = len(check_policies(args, setup)) * args.episodes
    early = min(args.workers, n_jobs) if not args.ray_address else 1
    pool = Workers(early, preload=("eval.episodes",)) if early > 1 else None
    try:
        return _run(args, setup, pool, doc, done)
    finally:
        if pool is not None:
            pool.close()


def _header(args, setup) -> dict:
    """The run's JSON document before any episode: its command and settings (RESUME_KEYS among them)."""
    rrd = DEFAULT_RRD if args.rrd is None else (None if str(args.rrd) == "none" else str(args.rrd))
    return {"command": "python -m eval.real_sim " + " ".join(getattr(args, "argv", []) or []), "git_commit": git_commit(),
            "platform": platform_info(), "boxes": setup.grid_set.name, "rules": setup.ruleset.name, "support": setup.ruleset.rules.support,
            "rotation": "on" if setup.ruleset.rules.rotation else "off",
            "seed": setup.seed, "episodes": args.episodes, "noise": setup.noise_name,
            "calibration": setup.calibration.path, "calibration_error": setup.calibration_error, "max_boxes": setup.max_boxes, "buffer": setup.buffer,
            "lookahead": setup.lookahead, "opening": setup.opening, "track_bin": setup.track_bin, "frames": setup.frames,
            "profile": setup.profile.name, "anchor_mm": setup.anchor_mm, "region_mm": setup.region_mm, "mask": setup.mask, "motion": dict(setup.motion), "rrd": rrd,
            "paper_env2r": PAPER_ENV2R, "policies": {}, "agents": {}, "episodes_detail": {}}


def _run(args, setup, pool, doc: dict, done: dict) -> dict:
    from tqdm import tqdm

    from eval.parallel import job_stream

    cache: dict = {}
    runnable = resolve_policies(args, setup, cache, doc)
    results = {n: [r for r in done.get(n, []) if r.episode < args.episodes] for n in runnable}
    todo = [(n, e) for n in runnable for e in range(len(results[n]), args.episodes)]
    workers = min(args.workers, len(todo)) if todo else 1
    doc["workers"] = workers
    doc["ray_address"] = args.ray_address
    recorder = Recorder(doc["rrd"], args.spawn)
    recorder.layout(runnable)

    def in_process(job):
        n, e = job
        ck = args.checkpoint if n in LEARNED_POLICIES else None
        pol = build_policy(n, setup, e, ck, args.device, cache)
        return add_grid_episode(run_episode(setup, n, pol, e, recorder, bar=box_bar), setup, ck, args.device, cache), None

    def finish(n):
        doc["policies"][n] = {**summarise(results[n]), **grid_reference(n, setup, args, cache, results[n])}
        doc["episodes_detail"][n] = [asdict(r) for r in results[n]]

    try:
        bars = progress(args.quiet)
        with tqdm(total=len(runnable) * args.episodes, desc="episodes", unit="ep", position=0, **bars) as ep_bar, \
                tqdm(desc="boxes", unit="box", position=1, leave=False,
                     **{**bars, "disable": bars["disable"] or not sys.stderr.isatty()}) as box_bar:
            ep_bar.update(sum(len(v) for v in results.values()))
            for n in runnable:
                if len(results[n]) == args.episodes:
                    finish(n)  # all resumed
            if workers > 1 or args.ray_address:
                ckpt = {n: args.checkpoint if n in LEARNED_POLICIES else None for n in runnable}
                stream = job_stream(main_job_episode, [(setup, n, e, ckpt[n], args.device, recorder.on) for n, e in todo], workers,
                                    args.ray_address, env=worker_env(), pool=pool)
            else:
                stream = map(in_process, todo)
            for (n, e), (res, tape) in zip(todo, stream):
                if tape is not None:
                    recorder.replay(tape)
                    box_bar.update(len(res.steps))
                results[n].append(res)
                ep_bar.set_postfix(policy=n, episode=e)
                ep_bar.update(1)
                doc["policies"][n] = summarise(results[n])
                doc["episodes_detail"][n] = [asdict(r) for r in results[n]]
                if len(results[n]) == args.episodes:
                    finish(n)
                if args.json:
                    atomic_json(doc, args.json)  # after every episode: a killed run keeps what it measured
    finally:
        recorder.close()
    doc["policies"] = {n: doc["policies"][n] for n in doc["policy_order"] if n in doc["policies"]}
    if args.json:
        atomic_json(doc, args.json)
    if args.trace:
        from agents.atomic import atomic_write_text

        atomic_write_text(args.trace, "".join(json.dumps(trace_line(n, setup, r), separators=(",", ":")) + "\n"
                                              for n in runnable for r in results[n]))
    return doc


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    args.argv = argv
    try:
        if args.sweep is not None:
            if args.calibration_error != "none":
                raise RealSimError("--calibration-error sets one run's calibration error; a --sweep sets its own "
                                   "(--sweep calibration sweeps it): drop one of them")
            args.episodes = 2 if args.episodes is None else args.episodes
            from eval import real_sweep

            return real_sweep.main_from_args(args)
        args.episodes = DEFAULT_EPISODES if args.episodes is None else args.episodes
        doc = run(args)
    except (RealSimError, RayBackendError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"eval.real_sim: {doc['boxes']}, rules {doc['rules']} (support {doc['support']}), noise {doc['noise']}, "
          f"seed {doc['seed']}, {doc['episodes']} episodes per policy"
          + (f", calibration off by {doc['calibration_error']}" if doc["calibration_error"] != "none" else "")
          + (f", buffer {doc['buffer']}" if doc["buffer"] else "")
          + (f", learned policies with lookahead {doc['lookahead']}" if doc["lookahead"] else "")
          + (f", learned policies decide with the {doc['mask']} mask" if doc.get("mask", "env") != "env" else ""))
    print(format_table(doc))
    if doc["rrd"]:
        print(f"wrote {doc['rrd']} (open with: rerun {doc['rrd']})")
    if args.json:
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
