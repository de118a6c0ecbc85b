"""End-to-end PPO training throughput: env steps/s (collection + advantage + update) and the time share per stage.

    python -m eval.bench_train                          # shipped vs default configuration, Env-1 and Env-2
    python -m eval.bench_train --envs env2 --iterations 6 --config "wide=--width 64" --json runs/bench_train.json

Each configuration is a set of `python -m agents.train` flags. It trains plain PPO (the student's loop, which
costs the same per step) for `--iterations` batches in a subprocess of its own, nothing else running, and the
figures are read from the run's own per-iteration logs (`time/collect_s`, `time/advantage_s`, `time/update_s`),
the first iteration dropped as warm-up (allocator, kernel and thread-pool start-up). Greedy evaluation is off, so
the figure is the training loop alone. The speed-up column is each row against the first configuration of the
same env, measured in the same run.
"""
from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The configuration the shipped agents were trained with (their cards' commands): 1 thread, bf16 autocast,
# channels_last, 3 PPO epochs on Env-1 and 2 on Env-2.
SHIPPED = {"env1": "--threads 1 --bf16 --channels-last --epochs 3 --width 32 --features base --arch unet",
           "env2": "--threads 1 --bf16 --channels-last --epochs 2 --width 32 --features base --arch unet"}
STAGES = ("collect", "advantage", "update")


def _read(run_dir: Path, name: str) -> list[float]:
    f = run_dir / "logs" / "scalars" / "time" / f"{name}.csv"
    return [float(r.split(",")[1]) for r in f.read_text().splitlines() if r]


def measure(env: str, rules: str, flags: str, iterations: int, timeout: float) -> dict:
    """Train `iterations` batches with `flags`; steps/s and stage seconds over all but the first."""
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        probe = [sys.executable, "-m", "agents.train", "ppo", "--env", env, "--rules", rules, *shlex.split(flags)]
        # frames per batch depends on the flags: ask the parser, then train that many batches
        from agents.train import parse_args

        a = parse_args(probe[3:] + ["--run-dir", tmp])
        fpb = a.num_envs * a.rollout_len * a.num_collectors
        cmd = probe + ["--total-steps", str(fpb * iterations), "--eval-every", "0", "--ckpt-every", "1000000",
                       "--no-progress", "--run-dir", tmp]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if res.returncode != 0:
            tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise RuntimeError(f"{' '.join(cmd[3:])} failed: {tail}")
        run = Path(tmp)
        per = {s: _read(run, f"{s}_s")[1:] for s in STAGES}
        total = sum(sum(v) for v in per.values())
        n = fpb * (iterations - 1)
        return {"env": env, "rules": rules, "flags": flags, "frames_per_batch": fpb, "threads": a.threads,
                "bf16": a.bf16, "epochs": a.epochs, "width": a.width, "features": a.features,
                "iterations_timed": iterations - 1, "steps": n, "seconds": total, "steps_per_s": n / total,
                "share": {s: sum(per[s]) / total for s in STAGES}, "process_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.bench_train", description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=["env1", "env2"])
    p.add_argument("--rules", default="paper", help="rule set the runs train under (default: paper)")
    p.add_argument("--iterations", type=int, default=4, help="batches per configuration; the first is warm-up (>= 2)")
    p.add_argument("--config", action="append", default=[], metavar="NAME=FLAGS",
                   help="extra configuration: a name and agents.train flags (repeatable)")
    p.add_argument("--no-shipped", action="store_true", help="skip the shipped configuration")
    p.add_argument("--no-default", action="store_true", help="skip the default configuration")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per configuration before it is abandoned")
    p.add_argument("--json", default="", help="write the rows here (atomically)")
    args = p.parse_args(argv)
    if args.iterations < 2:
        p.error("--iterations must be >= 2 (the first batch is warm-up)")
    configs = []
    for c in args.config:
        name, sep, flags = c.partition("=")
        if not sep or not name:
            p.error(f"--config {c!r}: write NAME=FLAGS, e.g. \"wide=--width 64\"")
        configs.append((name, flags))
    from eval.real_sim import atomic_json

    rows = []
    print(f"{'env':6} {'config':12} {'steps/s':>9} {'x first':>8} {'collect':>8} {'advantage':>9} {'update':>7}  flags",
          flush=True)
    for env in args.envs:
        todo = ([] if args.no_shipped else [("shipped", SHIPPED.get(env, SHIPPED["env2"]))]) + \
               ([] if args.no_default else [("default", "")]) + configs
        base = None
        for name, flags in todo:
            r = measure(env, args.rules, flags, args.iterations, args.timeout)
            r["config"] = name
            base = base or r["steps_per_s"]
            r["speedup"] = r["steps_per_s"] / base
            rows.append(r)
            sh = r["share"]
            print(f"{env:6} {name:12} {r['steps_per_s']:9.0f} {r['speedup']:7.2f}x {sh['collect']:8.0%} "
                  f"{sh['advantage']:9.0%} {sh['update']:7.0%}  {flags}", flush=True)
    if args.json:
        atomic_json({"cores": os.cpu_count(), "iterations": args.iterations, "rows": rows}, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
