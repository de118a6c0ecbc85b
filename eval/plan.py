"""Planning with a learned agent: its greedy decisions against the same agent planning over sampled futures.

    python -m eval.plan --env zhao-rs --rules zhao2021 --rotation off --run PPO=D1,D2,D3 --episodes 200 --seed 0 \\
        --plan 16 --candidates 8 --horizon 20 --out docs/results/plan_zhao-rs-zhao2021-off.json

For every training seed of every run, both packers play the same episodes (agents.planner.RolloutPlanner with the
agent as its completion; eval.grid --plan is the same planner). The JSON keeps every episode's SU; the report gives
the mean over seeds and episodes with a 95 % bootstrap interval across seeds (agents.stats) and the paired
difference (the same episodes under both).
Progress goes to stderr per seed; finished seeds are kept in --out, so a killed run resumes where it stopped.
"""
from __future__ import annotations

import sys
import time

from agents.jsonfile import JsonFileError, read_json


def _su(policy, bs, episodes, seed, rules) -> list[float]:
    from agents.evaluate import evaluate

    return [round(x, 6) for x in evaluate(policy, bs, episodes, seed=seed, rules=rules).su]


def summarise(doc: dict) -> dict:
    from agents.stats import paired_difference_interval, seed_interval

    out = {}
    for label, seeds in doc["runs"].items():
        greedy = [s["greedy"] for s in seeds.values()]
        plan = [s["plan"] for s in seeds.values()]
        out[label] = {"greedy": seed_interval(greedy).as_dict(), "plan": seed_interval(plan).as_dict(),
                      # paired: the same episodes under both packers, resampled together
                      "plan_minus_greedy": paired_difference_interval(plan, greedy).as_dict()}
    return out


def markdown(doc: dict) -> str:
    s = summarise(doc)
    c = doc["planner"]
    from agents.stats import fmt_interval as pct
    rows = []
    for label, v in s.items():
        n = len(doc["runs"][label])
        rows.append(f"| {label} | {n} | {pct(v['greedy'])} | {pct(v['plan'])} | {pct(v['plan_minus_greedy'])} |")
    return "\n".join([
        f"**{doc['env']}, rules {doc['rules']}, rotation {doc['rotation']}**: {doc['episodes']} episodes of seed "
        f"{doc['seed']}; planner: the agent's {c['candidates']} preferred placements, {c['samples']} sampled futures of "
        f"{c['horizon']} boxes each, completed by the agent; volume SU %, mean over seeds and episodes [95 % bootstrap "
        f"CI across seeds]",
        "",
        "| agent | seeds | greedy | planning | planning - greedy (points) |",
        "|---|---:|---:|---:|---:|",
        *rows,
        "",
    ])


def main(argv=None) -> int:
    from agents.cli import Parser, on_off, output_path, positive_int, seed

    p = Parser(prog="python -m eval.plan", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="zhao-rs")
    p.add_argument("--rules", default="zhao2021")
    p.add_argument("--rotation", type=on_off, default=None, metavar="{on,off}", help="default: the rule set's")
    p.add_argument("--run", action="append", default=[], metavar="LABEL=DIR[,DIR...]",
                   help="one run folder or checkpoint per training seed (repeatable); label H2RL or PPO")
    p.add_argument("--episodes", type=positive_int, default=200)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--plan", type=positive_int, default=16, metavar="N", help="sampled futures per decision")
    p.add_argument("--candidates", type=positive_int, default=8, help="the agent's preferred placements compared")
    p.add_argument("--horizon", type=positive_int, default=20, help="boxes per sampled future")
    p.add_argument("--out", type=output_path, required=True, help="JSON path (written atomically; resumed); a .md beside it")
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    from agents.boxes import BoxSetError, load_box_set
    from agents.learned import CheckpointError, load_agent, run_checkpoint
    from agents.policy import get_ruleset

    from eval.learners import parse_runs

    runs = parse_runs(p, a.run, labels=("H2RL", "PPO"))
    if not runs:
        p.error("give at least one --run LABEL=DIR[,DIR...]")
    try:
        bs = load_box_set(a.env)
        rs = get_ruleset(a.rules, rotation=a.rotation)
    except (BoxSetError, ValueError) as e:
        p.error(str(e))
    from agents.atomic import atomic_json, atomic_write_text
    from agents.planner import PlannerConfig, RolloutPlanner

    cfg = PlannerConfig(candidates=a.candidates, samples=a.plan, horizon=a.horizon, seed=a.seed)
    head = {"command": "python -m eval.plan " + " ".join(sys.argv[1:] if argv is None else argv), "env": bs.name,
            "rules": rs.name, "rotation": "on" if rs.rules.rotation else "off", "episodes": a.episodes, "seed": a.seed,
            "su_metric": "volume", "planner": {"candidates": a.candidates, "samples": a.plan, "horizon": a.horizon}}
    doc = {**head, "runs": {}}
    if a.out.is_file():  # resume: keep finished seeds of the same settings
        try:
            old = read_json(a.out)
        except JsonFileError as e:
            p.error(f"--out {a.out}: {e}; delete it or pass another --out")
        if all(old.get(k) == head[k] for k in head if k != "command"):
            doc["runs"] = old.get("runs", {})
    for label, paths in runs.items():
        kind = "h2rl" if label == "H2RL" else "ppo"
        done = doc["runs"].setdefault(label, {})
        for path in paths:
            if str(path) in done:
                continue
            try:
                agent = load_agent(bs.name, kind, run_checkpoint(path))
            except CheckpointError as e:
                print(f"error: --run {label}: {e}", file=sys.stderr)
                return 2
            t0 = time.time()
            greedy = _su(agent, bs, a.episodes, a.seed, rs.rules)
            planner = RolloutPlanner(bs, rs.rules, cfg, agent=agent)
            plan = _su(lambda b: planner(b.heightmap, b.box, b.mask), bs, a.episodes, a.seed, rs.rules)
            done[str(path)] = {"greedy": greedy, "plan": plan, "wall_s": round(time.time() - t0, 1)}
            atomic_json(doc, a.out)
            print(f"{label} {path}: greedy {100 * sum(greedy) / len(greedy):.2f} %, planning "
                  f"{100 * sum(plan) / len(plan):.2f} % ({time.time() - t0:.0f} s)", file=sys.stderr, flush=True)
    md = markdown(doc)
    atomic_write_text(a.out.with_suffix(".md"), md)
    print(md, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
