"""End-to-end PPO training throughput: env steps/s (collection + advantage + update) and the time share per stage.

    python -m eval.bench_train                          # shipped vs default configuration, Env-1 and Env-2
    python -m eval.bench_train --envs env2 --iterations 6 --config "wide=--width 64" --json runs/bench_train.json

Each configuration is a set of `python -m agents.train` flags. It trains plain PPO (the student's loop, which
costs the same per step) for `--iterations` batches in a subprocess of its own, nothing else running, and the
figures are read from the run's own per-iteration logs (`time/collect_s`, `time/advantage_s`, `time/update_s`),
the first iteration dropped as warm-up (allocator, kernel and thread-pool start-up). Greedy evaluation is off, so
the figure is the training loop alone. With `--learners N` the figures are rank 0's, whose batch holds the
same frames as one process's, split over the N processes. The speed-up column is each row against the first configuration of the
same env, measured in the same run.
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The configuration the shipped agents were trained with (their cards' commands): 1 thread, bf16 autocast,
# channels_last, 3 PPO epochs on Env-1 and 2 on Env-2.
SHIPPED = {"env1": "--threads 1 --bf16 --channels-last --epochs 3 --width 32",
           "env2": "--threads 1 --bf16 --channels-last --epochs 2 --width 32"}
STAGES = ("collect", "advantage", "update")


def _read(run_dir: Path, name: str) -> list[float]:
    f = run_dir / "logs" / "scalars" / "time" / f"{name}.csv"
    return [float(r.split(",")[1]) for r in f.read_text().splitlines() if r]


def measure(env: str, rules: str, flags: str, iterations: int, timeout: float, code: Path | None = None) -> dict:
    """Train `iterations` batches with `flags` (with the agents.train of the checkout at `code`, default this one);
    steps/s and stage seconds over all but the first batch."""
    from agents.train import parse_args

    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        base = ["ppo", "--env", env, "--rules", rules, *shlex.split(flags)]
        a = parse_args(base + ["--run-dir", tmp])  # frames per batch follow from the flags
        fpb = a.num_envs * a.rollout_len * a.num_collectors
        cmd = [sys.executable, "-m", "agents.train", *base, "--total-steps", str(fpb * iterations), "--eval-every", "0",
               "--ckpt-every", "1000000", "--no-progress", "--run-dir", tmp]
        t0 = time.perf_counter()
        env_vars = {**os.environ, "PYTHONPATH": str(code)} if code else None
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=code, env=env_vars)
        if res.returncode != 0:
            tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RuntimeError(f"{' '.join(cmd[3:])} failed: {tail}")
        run = Path(tmp)
        n = fpb * (iterations - 1)
        if (run / "logs" / "scalars" / "time" / "update_s.csv").is_file():
            per = {s: _read(run, f"{s}_s")[1:] for s in STAGES}
            total = sum(sum(v) for v in per.values())
            share = {s: sum(per[s]) / total for s in STAGES}
        else:  # code that predates the stage timers: its per-batch steps/s
            total = sum(fpb / v for v in _read(run, "steps_per_s")[1:])
            share = None
        return {"env": env, "rules": rules, "flags": flags, "code": str(code) if code else "this checkout",
                "frames_per_batch": fpb, "learners": a.learners, "threads": a.threads, "bf16": a.bf16, "epochs": a.epochs, "width": a.width,
                "features": a.features, "arch": a.arch, "iterations_timed": iterations - 1, "steps": n, "seconds": total,
                "steps_per_s": n / total, "share": share, "process_s": time.perf_counter() - t0}


def markdown(doc: dict) -> str:
    """The rows of a saved run as a table (speed-up: against the first row of the same env)."""
    lines = [f"PPO training, rules {doc['rows'][0]['rules']}, {doc['cores']} cores, {doc['iterations'] - 1} timed batches of "
             f"{doc['rows'][0]['frames_per_batch']:,} steps per row (first batch dropped); 1-minute load average before "
             f"the run {doc.get('load_before', float('nan')):.2f}.", "",
             "| env | configuration | learners x threads | bf16 | epochs | actor | features | env steps/s | speed-up | collect | advantage | update |",
             "|---|---|---:|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for r in doc["rows"]:
        sh = r["share"] or {}
        cells = " | ".join(f"{sh[k]:.0%}" if k in sh else "—" for k in STAGES)
        lines.append(f"| {r['env']} | {r['config']} | {r.get('learners', 1)} x {r['threads']} | {'on' if r['bf16'] else 'off'} | {r['epochs']} | "
                     f"{r.get('arch', '')} | {r['features']} | {r['steps_per_s']:,.0f} | {r['speedup']:.2f}x | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv=None, command: str | None = None) -> int:
    """command: what the JSON records as the command (default: this module's own command line)."""
    from agents.cli import Parser

    p = Parser(prog="python -m eval.bench_train", description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=["env1", "env2"])
    p.add_argument("--rules", default="paper", help="rule set the runs train under (default: paper)")
    p.add_argument("--iterations", type=int, default=4, help="batches per configuration; the first is warm-up (>= 2)")
    p.add_argument("--config", action="append", default=[], metavar="NAME=FLAGS",
                   help="extra configuration: a name and agents.train flags (repeatable)")
    p.add_argument("--no-shipped", action="store_true", help="skip the shipped configuration")
    p.add_argument("--baseline-commit", default="", metavar="REF",
                   help="run the shipped configuration with the code of this git commit too (a temporary worktree): "
                        "the figure before any code change")
    p.add_argument("--no-default", action="store_true", help="skip the default configuration")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per configuration before it is abandoned")
    p.add_argument("--json", default="", help="write the rows here (atomically)")
    p.add_argument("--markdown", default="", metavar="JSON", help="render a saved JSON as a table and exit")
    args = p.parse_args(argv)
    if args.markdown:
        from agents.jsonfile import JsonFileError, read_json

        try:
            doc = read_json(args.markdown)
        except JsonFileError as e:
            p.error(f"--markdown {args.markdown}: {e}; pass a JSON that --json wrote")
        print(markdown(doc), end="")
        return 0
    if args.iterations < 2:
        p.error("--iterations must be >= 2 (the first batch is warm-up)")
    if args.json and (Path(args.json).is_dir() or not Path(args.json).resolve().parent.is_dir()):
        p.error(f"--json {args.json}: give a file path in an existing folder")
    configs = []
    for c in args.config:
        name, sep, flags = c.partition("=")
        if not sep or not name:
            p.error(f"--config {c!r}: write NAME=FLAGS, e.g. \"wide=--width 64\"")
        configs.append((name, flags))
    from agents.atomic import atomic_json

    load_before = os.getloadavg()[0]  # the figures assume nothing else runs: record what did
    worktree = None
    if args.baseline_commit:
        worktree = Path(tempfile.mkdtemp(prefix="bench_train_base_")) / "code"
        r = subprocess.run(["git", "worktree", "add", "--detach", str(worktree), args.baseline_commit],
                           capture_output=True, text=True, cwd=Path(__file__).resolve().parent)
        if r.returncode != 0:
            p.error(f"--baseline-commit {args.baseline_commit}: {(r.stderr.strip().splitlines() or ['git failed'])[-1]}")
    rows = []
    print(f"{'env':6} {'config':12} {'steps/s':>9} {'x first':>8} {'collect':>8} {'advantage':>9} {'update':>7}  flags",
          flush=True)
    try:
        for env in args.envs:
            todo = ([("shipped@" + args.baseline_commit[:8], SHIPPED.get(env, SHIPPED["env2"]), worktree)] if worktree else []) + \
                   ([] if args.no_shipped else [("shipped", SHIPPED.get(env, SHIPPED["env2"]), None)]) + \
                   ([] if args.no_default else [("default", "", None)]) + [(n, f, None) for n, f in configs]
            base = None
            for name, flags, code in todo:
                r = measure(env, args.rules, flags, args.iterations, args.timeout, code)
                r["config"] = name
                base = base or r["steps_per_s"]
                r["speedup"] = r["steps_per_s"] / base
                rows.append(r)
                sh = r["share"] or {}
                cells = " ".join(f"{sh[k]:>8.0%}" if k in sh else f"{'—':>8}" for k in STAGES)
                print(f"{env:6} {name:12} {r['steps_per_s']:9.0f} {r['speedup']:7.2f}x {cells}  {flags}", flush=True)
    finally:
        if worktree:
            subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], capture_output=True,
                           cwd=Path(__file__).resolve().parent)
    if args.json:
        cmd = command or "python -m eval.bench_train " + shlex.join(sys.argv[1:] if argv is None else argv)
        atomic_json({"command": cmd, "cores": os.cpu_count(), "iterations": args.iterations, "load_before": load_before,
                     "rows": rows}, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
