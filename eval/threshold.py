"""The feasibility head's threshold for the paper's blocking (--mask predicted), chosen on the training runs'
eval seed and reported on the reporting seed, across training seeds.

    python -m eval.threshold --env env2 --rules paper --run D1,D2,D3 [--thresholds 0.1 0.2 0.3 0.5 0.7 0.9]
        [--select-seed 10000 --select-episodes 256] [--seed 0 --episodes 1000] [--out PATH.json]

With --mask predicted a learned agent blocks the actions its feasibility head scores at or under the threshold
(agents.learned), instead of the env's exact mask; an action the head lets through that the env rejects ends the
episode. For each threshold, greedy volume SU of every run on --select-episodes episodes of --select-seed (the
training runs' own eval seed): the threshold with the highest mean across runs is chosen there. Then, on --seed,
the env mask, the predicted mask at the default 0.5 and at the chosen threshold, and the chosen threshold with the
bin's lid checked by arithmetic (``predicted-lid``), each with its 95 % bootstrap interval across runs, and the
differences of the chosen-threshold rows to the env mask.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def _su(agent, bs, rules, mode: str, threshold: float, episodes: int, seed: int) -> list[float]:
    """Per-episode volume SU of a loaded agent (agents.learned.LearnedAgent) blocking by `mode` at `threshold`."""
    from agents.evaluate import evaluate

    agent.mask_mode, agent.feas_threshold = mode, threshold
    return evaluate(agent, bs, episodes, seed=seed, rules=rules).su


def main(argv=None) -> int:
    from agents.cli import Parser, output_path, positive_int, seed
    from agents.policy import get_ruleset
    from agents.stats import difference_interval, paired_difference_interval, seed_interval

    p = Parser(prog="python -m eval.threshold", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="env2")
    p.add_argument("--rules", default="paper")
    p.add_argument("--run", required=True, help="one run folder or checkpoint per training seed, comma-separated")
    p.add_argument("--thresholds", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.5, 0.7, 0.9])
    p.add_argument("--select-seed", type=seed, default=10_000, help="the training runs' eval seed (agents.train --eval-seed)")
    p.add_argument("--select-episodes", type=positive_int, default=256)
    p.add_argument("--seed", type=seed, default=0, help="the reporting seed")
    p.add_argument("--episodes", type=positive_int, default=1000)
    p.add_argument("--out", type=output_path, default=None)
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    bad = [t for t in a.thresholds if not 0.0 < t < 1.0]
    if bad:
        p.error(f"--thresholds must be in (0, 1), got {bad}")
    from agents.learned import run_checkpoint

    runs = [str(run_checkpoint(r)) for r in a.run.split(",")]
    missing = [r for r in runs if not Path(r).is_file()]
    if missing:
        p.error(f"--run: no checkpoint at {', '.join(missing)}")
    if a.select_seed == a.seed:
        p.error("--select-seed and --seed must differ: nothing is chosen on the reporting seed")
    from agents.boxes import load_box_set
    from agents.policy import make_policy

    rs = get_ruleset(a.rules)
    bs = load_box_set(a.env)
    t0 = time.perf_counter()
    agents = [make_policy("h2rl", bs, checkpoint=r, rules=a.rules) for r in runs]  # loaded once, re-read per mask
    select = {}
    for t in a.thresholds:
        per = [_su(ag, bs, rs.rules, "predicted", t, a.select_episodes, a.select_seed) for ag in agents]
        select[t] = [sum(s) / len(s) for s in per]
        print(f"threshold {t}: {', '.join(f'{100 * v:.2f}' for v in select[t])} % (select seed)", file=sys.stderr, flush=True)
    chosen = max(a.thresholds, key=lambda t: (sum(select[t]) / len(runs), -t))
    rows = {"env": ("env", 0.5), "predicted@0.5": ("predicted", 0.5), f"predicted@{chosen}": ("predicted", chosen),
            f"predicted-lid@{chosen}": ("predicted-lid", chosen)}
    per_seed = {k: [_su(ag, bs, rs.rules, m, t, a.episodes, a.seed) for ag in agents] for k, (m, t) in rows.items()}
    report = {k: seed_interval(v).as_dict() for k, v in per_seed.items()}
    diff = difference_interval(per_seed[f"predicted@{chosen}"], per_seed["env"]).as_dict()
    diff_lid = difference_interval(per_seed[f"predicted-lid@{chosen}"], per_seed["env"]).as_dict()

    def paired(row):  # per episode, the same boxes under both masks
        return paired_difference_interval(per_seed[row], per_seed["env"]).as_dict()

    out = {"command": "python -m eval.threshold " + " ".join(argv if argv is not None else sys.argv[1:]),
           "env": a.env, "rules": a.rules, "runs": runs, "select_seed": a.select_seed, "select_episodes": a.select_episodes,
           "select_mean_su": {str(t): sum(v) / len(v) for t, v in select.items()}, "chosen": chosen,
           "seed": a.seed, "episodes": a.episodes, "report": report, "chosen_minus_env": diff,
           "chosen_lid_minus_env": diff_lid, "chosen_minus_env_paired": paired(f"predicted@{chosen}"),
           "chosen_lid_minus_env_paired": paired(f"predicted-lid@{chosen}"),
           "wall_s": round(time.perf_counter() - t0, 1)}
    if a.out:
        from agents.atomic import atomic_json

        atomic_json(out, a.out)
    print(json.dumps({k: out[k] for k in ("chosen", "report", "chosen_minus_env", "chosen_lid_minus_env")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
