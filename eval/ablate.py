"""Ablation at a fixed step budget: each row is a set of `agents.train` flags, trained for every seed, then
evaluated greedily on the training runs' own evaluation seed and reported with a 95 % bootstrap interval across
seeds (`agents.stats.seed_interval`).

    python -m eval.ablate --env env2 --rules paper --steps 100000 --seeds 1 2 3 --jobs 2 \\
        --row "base=" --row "placement=--features placement" --out runs/ablation/env2-paper

Runs live in OUT/<row>/s<seed>/ (checkpoint, logs, args); a rerun skips finished runs and resumes unfinished
ones, so a killed sweep loses at most one checkpoint interval per run. `--jobs` runs that many trainings at once,
each with cores / jobs threads. The table goes to stdout and OUT/ablation.{json,md} (atomically); the JSON keeps
every episode's score, so intervals and tables can be recomputed. Choose a row by this table (evaluation seed
10,000 by default), never by the reporting seed 0.
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ALGOS = ("ppo", "student", "teacher")


def _ckpt_step(run: Path) -> int:
    import torch

    f = run / "checkpoint.pt"
    if not f.is_file():
        return -1
    return int(torch.load(f, map_location="cpu", weights_only=False)["step"])


def train_command(a, row_flags: str, seed: int, run: Path, threads: int) -> list[str]:
    cmd = [sys.executable, "-m", "agents.train", a.algo, "--env", a.env, "--rules", a.rules, "--seed", str(seed),
           "--total-steps", str(a.steps), "--threads", str(threads), "--run-dir", str(run), "--no-progress",
           *shlex.split(row_flags.replace("{seed}", str(seed)))]
    if a.algo == "student":
        cmd += ["--teacher", a.teacher.format(seed=seed)]
    if (run / "checkpoint.pt").is_file():  # resume; a row's --init [--init-continue] already started this run
        cmd = _without_init(cmd) + ["--resume"]
    return cmd


def _without_init(cmd: list[str]) -> list[str]:
    out, skip = [], False
    for tok in cmd:
        if skip:
            skip = False
        elif tok == "--init":
            skip = True
        elif not (tok.startswith("--init=") or tok in ("--init-continue", "--no-init-continue")):
            out.append(tok)
    return out


def run_all(jobs: list[tuple[str, list[str], Path]], parallel: int) -> None:
    """Run the training commands, `parallel` at a time; a failed run stops the sweep with its last stderr line."""
    pending, live = list(jobs), []
    while pending or live:
        while pending and len(live) < parallel:
            name, cmd, run = pending.pop(0)
            run.mkdir(parents=True, exist_ok=True)
            log = open(run / "train.log", "a")
            live.append((name, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log, time.perf_counter(), run))
            print(f"start {name}: {shlex.join(cmd[1:])}", flush=True)
        time.sleep(2.0)
        for item in list(live):
            name, proc, log, t0, run = item
            if proc.poll() is None:
                continue
            live.remove(item)
            log.close()
            if proc.returncode != 0:
                for _, p, lg, _, _ in live:
                    p.terminate()
                    p.wait()
                    lg.close()
                tail = (run / "train.log").read_text().strip().splitlines()[-1:] or ["(no output)"]
                raise RuntimeError(f"{name} exited {proc.returncode}: {tail[0]} (log: {run / 'train.log'})")
            print(f"done  {name} in {time.perf_counter() - t0:.0f} s", flush=True)


def evaluate_run(run: Path, env: str, rules: str, episodes: int, seed: int) -> dict:
    from agents.boxes import load_box_set
    from agents.learned import LearnedAgent
    from agents.policy import evaluate, get_ruleset
    from agents.checkpoint import load_checkpoint

    ck = load_checkpoint(run / "checkpoint.pt")
    agent = LearnedAgent(ck)
    rotation = ck["args"].get("rotation", "on") == "on"  # a row may train with --rotation off: evaluate it so
    r = evaluate(agent, load_box_set(env), episodes, seed=seed, rules=get_ruleset(rules, rotation=rotation).rules)
    return {"step": ck["step"], "wall_s": ck["wall_s"], "su": r.su, "compactness": r.compactness}


def summarise(doc: dict) -> dict:
    """Per row: the volume and compactness intervals across seeds (agents.stats.seed_interval), as stored in the JSON
    under ``summary`` so that the report reads them instead of resampling."""
    from agents.stats import seed_interval

    return {"rows": {name: {m: seed_interval([r[m] for r in row["runs"].values()]).as_dict() for m in ("su", "compactness")}
                     for name, row in doc["rows"].items()}}


def table(doc: dict) -> str:
    from agents.stats import fmt_interval

    summary = doc.get("summary") or summarise(doc)
    lines = [f"{doc['env']}, rules {doc['rules']}, {doc['algo']}, {doc['steps']:,} steps" +
             (f" ({doc['label']})" if doc.get("label") else "") + ", seeds "
             f"{', '.join(map(str, doc['seeds']))}; greedy, env mask, {doc['eval_episodes']} episodes of seed "
             f"{doc['eval_seed']}; mean over seeds and episodes [95 % bootstrap CI across seeds]", "",
             "| row | flags | SU % (volume) | SU % (compactness) | per seed (volume) | wall per run |",
             "|---|---|---:|---:|---|---:|"]
    for name, row in doc["rows"].items():
        runs = row["runs"]
        iv = summary["rows"][name]
        per = ", ".join(f"{100 * sum(r['su']) / len(r['su']):.2f}" + ("" if r["step"] >= doc["steps"] else f" ({r['step']:,} steps)")
                        for r in runs.values())
        wall = sum(r["wall_s"] for r in runs.values()) / len(runs)
        lines.append(f"| {name} | `{row['flags'] or '(defaults)'}` | {fmt_interval(iv['su'])} | {fmt_interval(iv['compactness'])} | {per} | {wall:.0f} s |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python -m eval.ablate", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="env2")
    p.add_argument("--rules", default="paper")
    p.add_argument("--algo", default="ppo", choices=ALGOS[:2])
    p.add_argument("--teacher", default="", help="student: teacher checkpoint path, {seed} is replaced by the seed")
    p.add_argument("--steps", type=int, default=100_000, help="env steps per run")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--row", action="append", default=[], metavar="NAME=FLAGS",
                   help="a row: name and agents.train flags; {seed} is replaced by the seed (e.g. in --init PATH)")
    p.add_argument("--label", default="", help="what the table is about, shown in its title (e.g. 'continued from 1.6M steps')")
    p.add_argument("--jobs", type=int, default=1, help="trainings at once (threads each: cores / jobs)")
    p.add_argument("--eval-episodes", type=int, default=500)
    p.add_argument("--eval-seed", type=int, default=10_000, help="the training runs' evaluation seed (not 0)")
    p.add_argument("--out", required=True)
    p.add_argument("--eval-only", action="store_true",
                   help="evaluate the runs' checkpoints as they are (the table shows each run's steps), train nothing")
    a = p.parse_args(argv)
    rows = []
    for r in a.row or ["defaults="]:
        name, sep, flags = r.partition("=")
        if not sep or not name or "/" in name:
            p.error(f"--row {r!r}: write NAME=FLAGS (NAME without '/'), e.g. \"wide=--width 64\"")
        rows.append((name, flags))
    if len(set(n for n, _ in rows)) != len(rows):
        p.error("--row names must differ")
    if a.algo == "student" and "{seed}" not in a.teacher:
        p.error("--algo student needs --teacher PATH with {seed}, e.g. runs/teacher/s{seed}/checkpoint.pt")
    if a.steps < 1 or a.jobs < 1 or a.eval_episodes < 1:
        p.error("--steps, --jobs and --eval-episodes must be >= 1")
    if a.eval_seed == 0:
        p.error("--eval-seed 0 is the reporting seed; choose rows on another (default 10000)")
    from agents.train import parse_args

    out = Path(a.out)
    threads = max(1, (os.cpu_count() or 1) // a.jobs)
    jobs = []
    for name, flags in rows:
        for s in a.seeds:
            run = out / name / f"s{s}"
            cmd = train_command(a, flags, s, run, threads)
            parse_args(cmd[3:])  # bad flags fail here, before any training
            have = _ckpt_step(run)
            if a.eval_only and have < 0:
                p.error(f"--eval-only: no checkpoint in {run}; train it first")
            if have < a.steps and not a.eval_only:
                jobs.append((f"{name}/s{s}", cmd, run))
    from agents.atomic import atomic_json, atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    try:
        run_all(jobs, a.jobs)
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    doc = {"env": a.env, "rules": a.rules, "algo": a.algo, "teacher": a.teacher or None, "steps": a.steps, "seeds": a.seeds,
           "eval_episodes": a.eval_episodes, "eval_seed": a.eval_seed, "label": a.label, "out": a.out, "rows": {}}
    for name, flags in rows:
        doc["rows"][name] = {"flags": flags, "runs": {
            str(s): evaluate_run(out / name / f"s{s}", a.env, a.rules, a.eval_episodes, a.eval_seed) for s in a.seeds}}
    doc["summary"] = summarise(doc)
    md = table(doc)
    atomic_json(doc, out / "ablation.json")
    atomic_write_text(out / "ablation.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
