"""Placement-level twin env throughput: per-box wall time against the main job, and parallel workers.

    python -m eval.bench_twin_env [--episodes 3] [--seed 0] [--max-boxes 30] [--workers 2] [--steps 12] [--out PATH.json]

A. The main job's episode loop (eval.real_sim.run_episode, no recording) plays the heuristic on
   episodes 0..E-1: wall time per box.
B. twin.envs.PlacementEnv plays the same episodes with the same heuristic (twin.envs.GridPolicy): wall
   time per box, the ratio B / A, and whether every decision and reward equals A's.
C. twin.torchrl_env.TwinPlacementEnv in TorchRL's ParallelEnv with 1 and --workers workers, the lowest
   feasible action each step, --steps steps per worker after a warm-up reset: placements per second
   and the speed-up. Worker start-up is timed apart.
D. The same workers under TorchRL's MultiAsyncCollector (each worker steps its own twin on its own episodes, no
   lockstep), 1 and --workers workers: placements per second from the first delivered batch to the last, and the
   speed-up.
Run it with nothing else on the machine: the figures are wall times. Prints a JSON summary (and writes
it atomically to --out); exit 1 when B's decisions differ from A's.
"""
from __future__ import annotations

import functools
import json
import os
import sys
import time


def main_job(episodes: int, seed: int, max_boxes: int) -> list:
    from eval import real_sim

    args = real_sim.build_parser().parse_args(["--policy", "heuristic", "--seed", str(seed), "--max-boxes", str(max_boxes),
                                               "--episodes", str(episodes), "--workers", "1", "--rrd", "none", "--quiet",
                                               # the placement env's cell and perception (twin.envs defaults)
                                               "--profile", "ideal", "--anchor", "0", "--opening", "off"])
    setup = real_sim.make_setup(args)
    out = []
    for e in range(episodes):
        pol = real_sim.build_policy("heuristic", setup, e, None, "cpu", {})
        t0 = time.perf_counter()
        res = real_sim.run_episode(setup, "heuristic", pol, e, real_sim.Recorder(None))
        out.append((time.perf_counter() - t0, res))
    return out


def env_episodes(episodes: int, seed: int, max_boxes: int) -> list:
    from agents.policy import get_ruleset, make_policy
    from twin.envs import GridPolicy, make_placement_env

    env = make_placement_env("env2r", seed=seed, max_boxes=max_boxes)
    reading = get_ruleset("literal").reading
    out = []
    for e in range(episodes):
        pol = GridPolicy(make_policy("heuristic", env.grid_set, seed=seed * 100_003 + e, reading=reading), env)
        t0 = time.perf_counter()
        ts = env.reset()
        acts, rewards = [], []
        while not ts.last():
            a = pol(ts.observation)
            ts = env.step(a)
            acts.append(a)
            rewards.append(ts.reward)
        out.append((time.perf_counter() - t0, acts, rewards))
    env.close()
    return out


def _first_feasible(td):
    td["action"] = td["action_mask"].float().argmax(-1)
    return td


def parallel(workers: int, steps: int, seed: int, max_boxes: int) -> dict:
    from torchrl.envs import ParallelEnv

    from twin.torchrl_env import TwinPlacementEnv

    t0 = time.perf_counter()
    env = ParallelEnv(workers, [functools.partial(TwinPlacementEnv, "env2r", seed=seed, max_boxes=max_boxes,
                                                  first_episode=i, episode_stride=workers) for i in range(workers)],
                      mp_start_method="spawn")
    td = env.reset()
    start = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.rollout(steps, _first_feasible, break_when_any_done=False, auto_reset=False, tensordict=td)
    wall = time.perf_counter() - t0
    env.close()
    return {"workers": workers, "steps": steps * workers, "wall_s": round(wall, 2), "start_s": round(start, 2),
            "placements_per_s": round(steps * workers / wall, 3)}


def collectors(workers: int, steps: int, seed: int, max_boxes: int) -> dict:
    from torchrl.collectors import MultiAsyncCollector

    from twin.torchrl_env import TwinPlacementEnv

    per = 4  # placements per delivered batch
    make = [functools.partial(TwinPlacementEnv, "env2r", seed=seed, max_boxes=max_boxes, first_episode=i,
                              episode_stride=workers) for i in range(workers)]
    t0 = time.perf_counter()
    c = MultiAsyncCollector(make, _first_feasible, frames_per_batch=per, total_frames=per * workers + steps * workers)
    frames, t_first = 0, None
    for batch in c:
        if t_first is None:
            t_first, start = time.perf_counter(), time.perf_counter() - t0
            continue
        frames += batch.numel()
    wall = time.perf_counter() - t_first
    c.shutdown()
    return {"workers": workers, "steps": frames, "wall_s": round(wall, 2), "start_s": round(start, 2),
            "placements_per_s": round(frames / wall, 3)}


def main(argv=None) -> int:
    from agents.cli import Parser, output_path, positive_int, seed

    p = Parser(prog="python -m eval.bench_twin_env", description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=positive_int, default=3)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--max-boxes", type=positive_int, default=30)
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument("--steps", type=positive_int, default=12, help="ParallelEnv steps per worker (C)")
    p.add_argument("--out", type=output_path, default=None)
    a = p.parse_args(argv)
    load = os.getloadavg()[0]
    A = main_job(a.episodes, a.seed, a.max_boxes)
    print("A done", file=sys.stderr, flush=True)
    B = env_episodes(a.episodes, a.seed, a.max_boxes)
    print("B done", file=sys.stderr, flush=True)
    boxes_a = sum(len(r.steps) for _, r in A)
    boxes_b = sum(len(acts) for _, acts, _ in B)
    import torch

    from agents.boxes import load_box_set
    from agents.grid import flat_to_rxy

    W, L, H = load_box_set("env2r").bin_size
    same = all([list(s.action) for s in r.steps if s.action is not None] == flat_to_rxy(torch.tensor(acts), W, L).tolist()
               and abs(sum(rw) / (W * L * H) - r.exec_su) < 1e-9 for (_, r), (_, acts, rw) in zip(A, B))
    per_a = sum(t for t, _ in A) / boxes_a
    per_b = sum(t for t, _, _ in B) / boxes_b
    C = [parallel(w, a.steps, a.seed, a.max_boxes) for w in sorted({1, a.workers})]
    D = [collectors(w, a.steps, a.seed, a.max_boxes) for w in sorted({1, a.workers})]
    out = {"command": "python -m eval.bench_twin_env " + " ".join(argv if argv is not None else sys.argv[1:]),
           "episodes": a.episodes, "seed": a.seed, "boxes": boxes_a, "load_before": round(load, 2),
           "main_job_s_per_box": round(per_a, 3), "env_s_per_box": round(per_b, 3), "env_over_main_job": round(per_b / per_a, 3),
           "same_decisions_and_rewards": same, "parallel": C,
           "parallel_speedup": round(C[-1]["placements_per_s"] / C[0]["placements_per_s"], 2),
           "async_collectors": D, "async_speedup": round(D[-1]["placements_per_s"] / D[0]["placements_per_s"], 2)}
    if a.out:
        from agents.atomic import atomic_json

        atomic_json(out, a.out)
    print(json.dumps(out))
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
