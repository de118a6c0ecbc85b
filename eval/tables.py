"""Tables I and II of the H2RL paper, regenerated from the shipped checkpoints, beside the paper's numbers.

    python -m eval.tables                      # 1000 episodes per cell, seed 0, markdown on stdout
    python -m eval.tables --episodes 100 --envs env1 --out results.md

Table I: SU of the heuristic, the noisy heuristic (max shift 3), plain RL (PPO) and H2RL (student),
plus two classic baselines as references. Table II: H2RL with buffer control, k = 1..5 slots
(agents.buffer). Every cell runs episodes 0..N-1 of the same seeded box streams (agents.stream),
greedy actions under the env's feasibility mask (``--mask predicted`` / ``predicted-lid``: the learned agents'
feasibility head blocks their actions instead, agents.learned; the rule rows are the same). SU is mean +- standard error, in percent, for one agent; where the
shipped agent's card lists its training seeds (``seeds``), a learned cell evaluates every seed on the same episodes
and reports the mean across seeds with a 95 % bootstrap interval, stratified over seeds and episodes
(agents.stats.seed_interval).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import torch

from agents.learned import MASK_MODES
from agents.stats import mean_sem

PAPER_I = {
    "env1": {"heuristic": 48.60, "noisy-heuristic": 33.20, "ppo": 50.67, "h2rl": 54.46},
    "env2": {"heuristic": 61.97, "noisy-heuristic": 33.89, "ppo": 43.39, "h2rl": 65.35},
}
PAPER_II = {"env1": [57.58, 59.31, 61.77, 62.57, 63.69], "env2": [68.73, 70.94, 72.55, 73.37, 73.77]}
ROWS_I = [("heuristic", "Heuristic"), ("noisy-heuristic", "Heuristic (noisy)"), ("ppo", "RL (plain PPO)"),
          ("h2rl", "H2RL (ours)"), ("dblf", "DBLF (reference)"), ("hm-min", "Height-map min (reference)")]


def _fmt(cell) -> str:
    if cell is None:
        return "n/a"
    if isinstance(cell, dict):  # across training seeds
        return f"{100 * cell['mean']:.2f} [{100 * cell['low']:.2f}, {100 * cell['high']:.2f}] ({cell['seeds']} seeds)"
    m, s = cell
    return f"{100 * m:.2f} ± {100 * s:.2f}"


def _across_seeds(per_seed: list[list[float]]) -> dict:
    from agents.stats import seed_interval

    iv = seed_interval(per_seed)
    return {"mean": iv.value, "low": iv.low, "high": iv.high, "seeds": len(per_seed),
            "per_seed": [sum(v) / len(v) for v in per_seed]}


def _agents(env: str, key: str, path: Path, mask: str = "env"):
    """The agents of a learned cell: every training seed the shipped card lists (agents.learned.seed_checkpoints),
    else the shipped one; `mask`: what blocks their infeasible actions (agents.learned.MASK_MODES)."""
    from agents import learned

    paths = learned.seed_checkpoints(path) or [path]
    return [learned.load_agent(env, key, checkpoint=p, mask_mode=mask) for p in paths]


def _ckpt(env: str, key: str, ruleset: str, checkpoint_dir: Path | None):
    """The checkpoint for a cell: trained under `ruleset` if shipped, else the literal one (flagged)."""
    from agents import learned

    return learned.resolve_shipped(env, key, ruleset, checkpoint_dir)


def measure(envs, episodes: int, seed: int, buffers, checkpoint_dir: Path | None, rulesets=("literal",),
            progress: bool = True, trace=None, mask: str = "env") -> dict:
    """Run every cell under each rule set; learned agents come from `checkpoint_dir` (default: agents/checkpoints).
    trace: a callable given each Table I episode's record (agents.evaluate's trace) with ``rules`` and ``policy``.
    mask: env (the env's feasibility mask), predicted or predicted-lid (the learned agents' feasibility head)."""
    from agents.boxes import load_box_set
    from agents.buffer import evaluate_buffer
    from agents.evaluate import tagged
    from agents.policy import evaluate, get_ruleset, make_policy

    res = {"episodes": episodes, "seed": seed, "envs": list(envs), "mask": mask, "rulesets": {}, "missing": [], "cards": {}}
    for rsn in rulesets:
        rs = get_ruleset(rsn)
        out = res["rulesets"][rsn] = {"note": rs.note, "su_metric": rs.su_metric, "table1": {}, "table2": {}, "borrowed": []}
        for env in envs:
            bs = load_box_set(env)
            out["table1"][env], out["table2"][env] = {}, {}
            for key, _ in ROWS_I:
                t0 = time.perf_counter()
                if key in ("h2rl", "ppo"):
                    path, borrowed = _ckpt(env, key, rsn, checkpoint_dir)
                    if not path.is_file():
                        out["table1"][env][key] = None
                        if str(path) not in res["missing"]:
                            res["missing"].append(str(path))
                        continue
                    if borrowed:
                        out["borrowed"].append(f"{env}/{key}")
                    policies = _agents(env, key, path, mask)
                    card = path.with_suffix(".json")
                    if card.is_file():
                        res["cards"][path.name] = json.loads(card.read_text())
                else:
                    policies = [make_policy(key, bs, seed=seed, reading=rs.reading)]
                rs_ = [evaluate(pol, bs, episodes, seed=seed, rules=rs.rules,
                                trace=tagged(trace, rules=rsn, policy=key) if i == 0 else None) for i, pol in enumerate(policies)]
                if len(rs_) > 1:
                    out["table1"][env][key] = _across_seeds([r.su if rs.su_metric == "volume" else r.compactness for r in rs_])
                else:
                    out["table1"][env][key] = rs_[0].metric(rs.su_metric)
                if progress:
                    print(f"[tables] {rsn} {env} {key}: {_fmt(out['table1'][env][key])} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
            path, borrowed = _ckpt(env, "h2rl", rsn, checkpoint_dir)
            for k in buffers:
                if not path.is_file():
                    out["table2"][env][k] = None
                    continue
                t0 = time.perf_counter()
                per_seed = [evaluate_buffer(agent, bs, k, episodes, seed, rules=rs.rules, su_metric=rs.su_metric)
                            for agent in _agents(env, "h2rl", path, mask)]
                out["table2"][env][k] = _across_seeds(per_seed) if len(per_seed) > 1 else mean_sem(per_seed[0])
                if progress:
                    print(f"[tables] {rsn} {env} buffer-{k}: {_fmt(out['table2'][env][k])} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return res


def markdown(res: dict) -> str:
    names = {"env1": "Env-1", "env2": "Env-2", "env2r": "Env-2-r"}
    mask = res.get("mask", "env")
    how = ("" if mask == "env" else f"; learned rows decide with the `{mask}` mask (the feasibility head blocks their "
           "actions, not the env's mask)")
    out = []
    for rsn, r in res["rulesets"].items():
        envs = list(r["table1"])
        dag = " (†: agent trained under the literal rules, evaluated here)" if r["borrowed"] else ""
        out += [f"### Rule set `{rsn}`: {r['note']}", "",
                f"**Table I** — SU (%, {r['su_metric']}), {res['episodes']} episodes, seed {res['seed']}; one agent: "
                f"mean ± s.e.; several training seeds: mean across seeds [95 % bootstrap interval]; "
                f"paper: 100 episodes{how}{dag}.", ""]
        out += ["| Method | " + " | ".join(f"{names.get(e, e)} ours | {names.get(e, e)} paper" for e in envs) + " |",
                "|---" * (1 + 2 * len(envs)) + "|"]
        for key, label in ROWS_I:
            cells = []
            for e in envs:
                p = PAPER_I.get(e, {}).get(key)
                mark = " †" if f"{e}/{key}" in r["borrowed"] and r["table1"][e].get(key) else ""
                cells += [_fmt(r["table1"][e].get(key)) + mark, f"{p:.2f}" if p is not None else "—"]
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        ks = sorted({k for e in envs for k in r["table2"][e]})
        if ks:
            out += ["", f"**Table II** — H2RL with buffer control, SU (%, {r['su_metric']}), {res['episodes']} episodes, "
                    f"seed {res['seed']}; k waiting slots + the arriving box = k + 1 candidates{how}{dag}.", ""]
            out += ["| Env | " + " | ".join(f"Buffer-{k} ours | Buffer-{k} paper" for k in ks) + " |", "|---" * (1 + 2 * len(ks)) + "|"]
            for e in envs:
                cells = []
                for k in ks:
                    p = PAPER_II.get(e, [None] * 5)[k - 1]
                    cells += [_fmt(r["table2"][e].get(k)), f"{p:.2f}" if p is not None else "—"]
                out.append(f"| {names.get(e, e)} | " + " | ".join(cells) + " |")
        out.append("")
    if res["cards"]:
        out += ["Checkpoints: " + "; ".join(
            f"{k}: {c.get('steps')} steps, {c.get('wall_s')} s wall on {c.get('device')}" for k, c in sorted(res["cards"].items())), ""]
    if res["missing"]:
        out += ["Missing checkpoints (n/a cells): " + ", ".join(res["missing"]), ""]
    return "\n".join(out)


def main(argv=None):
    from agents.cli import Parser, output_path, seed

    p = Parser(prog="python -m eval.tables", description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=["env1", "env2"])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--buffers", type=int, nargs="*", default=[1, 2, 3, 4, 5])
    p.add_argument("--checkpoint-dir", default=None, help="folder with <env>_student.pt / <env>_ppo.pt (default: agents/checkpoints)")
    p.add_argument("--rulesets", nargs="+", default=["literal", "paper"], help="agents.policy.RULESETS names")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--mask", default="env", choices=MASK_MODES,
                   help="what blocks the learned agents' infeasible actions: the env's mask or their feasibility head "
                        "(predicted-lid: the head, and the bin's lid by arithmetic; agents.learned) (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the raw numbers as JSON instead of markdown")
    p.add_argument("--out", type=output_path, default=None, help="also write the markdown to this file (atomically)")
    p.add_argument("--trace", type=output_path, default=None, metavar="PATH",
                   help="write one JSON line per Table I episode: boxes and decisions (r, x, y, z) as executed")
    p.add_argument("--save", type=output_path, default=None,
                   help="also write the raw numbers as JSON (atomically; eval.report renders docs/results/tables.json)")
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    if a.episodes < 2:
        p.error(f"--episodes {a.episodes}: need at least 2 for a standard error (the tables use >= 100)")
    if any(not 1 <= k <= 5 for k in a.buffers):
        p.error(f"--buffers {a.buffers}: buffer sizes must be in 1..5")
    from agents.boxes import BoxSetError, load_box_set
    from agents.checkpoint import CheckpointError

    for e in a.envs:
        try:
            load_box_set(e)
        except BoxSetError as err:
            p.error(str(err))
    from agents.policy import RULESETS

    bad = [r for r in a.rulesets if r not in RULESETS]
    if bad:
        p.error(f"--rulesets {' '.join(bad)}: choose from {', '.join(RULESETS)}")
    torch.set_num_threads(a.threads)
    ckdir = Path(a.checkpoint_dir) if a.checkpoint_dir else None
    if ckdir is not None and not ckdir.is_dir():
        p.error(f"--checkpoint-dir {ckdir} is not a folder")
    import contextlib

    from agents.atomic import JsonLines

    try:
        with (JsonLines(a.trace) if a.trace else contextlib.nullcontext()) as tr:
            res = measure(a.envs, a.episodes, a.seed, a.buffers, ckdir, a.rulesets, trace=tr.write if tr else None,
                          mask=a.mask)
    except (CheckpointError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2)
    md = markdown(res)
    from agents.atomic import atomic_write_text

    if a.out:
        atomic_write_text(a.out, md)
    if a.save:
        res["command"] = "python -m eval.tables " + " ".join(sys.argv[1:] if argv is None else argv)
        atomic_write_text(a.save, json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1, default=str) if a.json else md, end="" if not a.json else "\n")


if __name__ == "__main__":
    main()
