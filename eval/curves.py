"""SU against env steps and against wall time, for H2RL (student) and plain PPO, from the CSV logs.

    python -m eval.curves --run H2RL=runs/student_env1_s1 --run RL=runs/ppo_env1_s1 --out curves_env1.png
    python -m eval.curves --run H2RL=runs/h2rl/s1,runs/h2rl/s2,runs/h2rl/s3 --run RL=... --out curves.png

Reads <run>/logs/scalars/eval/su.csv (greedy SU on fixed episodes; --metric train/su: the SU of the episodes the
run collected, e.g. twin.finetune's episodes in the twin, --window N: a moving mean over N logged points) and
time/wall_s.csv. A label with several
run folders (one per training seed, comma-separated) is drawn as the mean over seeds with a shaded band from
the lowest to the highest seed at each evaluation step (the steps all seeds logged). For a student run whose
teacher checkpoint is found, a dashed twin of its curve is shifted by the teacher's steps and wall time, so
the comparison can include what the teacher cost.
"""
from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path


def read_scalar(run: Path, name: str) -> list[tuple[int, float]]:
    f = Path(run) / "logs" / "scalars" / f"{name}.csv"
    if not f.is_file():
        raise FileNotFoundError(f"{f} not found: is {run} a run folder written by `python -m agents.train`?")
    return [(int(float(r[0])), float(r[1])) for r in csv.reader(open(f)) if r]


METRICS = {"eval/su": "greedy SU [%]", "train/su": "SU of the collected episodes [%]"}


def curve(run: Path, metric: str = "eval/su", window: int = 1):
    """(steps, wall seconds, SU) at every logged point of `metric`, as a moving mean over `window` points."""
    su = read_scalar(run, metric)
    wall = dict(read_scalar(run, "time/wall_s"))
    pts = [(s, wall[s], v) for s, v in su if s in wall]
    vals = [p[2] for p in pts]
    last = [vals[max(0, i - window + 1):i + 1] for i in range(len(vals))]  # the up to `window` points ending at i
    return [p[0] for p in pts], [p[1] for p in pts], [sum(w) / len(w) for w in last]


def teacher_cost(run: Path):
    """(steps, wall_s) of the teacher a student run started from, or None."""
    a = Path(run) / "args.json"
    if not a.is_file():
        return None
    t = json.loads(a.read_text()).get("teacher")
    if not t or not Path(t).is_file():
        return None
    import torch

    ck = torch.load(t, map_location="cpu", weights_only=False)
    return ck.get("step", 0), ck.get("wall_s", 0.0)


def seed_curves(runs: list[Path], metric: str = "eval/su", window: int = 1):
    """(steps, mean wall s, mean SU, lowest SU, highest SU) over the evaluation steps every run logged."""
    curves = [curve(r, metric, window) for r in runs]
    common = sorted(set.intersection(*(set(c[0]) for c in curves)))
    if not common:
        raise FileNotFoundError(f"runs {', '.join(map(str, runs))} share no evaluation step")
    at = [{s: (w, v) for s, w, v in zip(*c)} for c in curves]
    wall = [sum(a[s][0] for a in at) / len(at) for s in common]
    su = [[a[s][1] for a in at] for s in common]
    return common, wall, [sum(v) / len(v) for v in su], [min(v) for v in su], [max(v) for v in su]


def plot(runs: list[tuple[str, list[Path]]], out: Path, hlines: list[tuple[str, float]], title: str = "",
         metric: str = "eval/su", window: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for i, (label, dirs) in enumerate(runs):
        steps, wall, su, lo, hi = seed_curves(dirs, metric, window)
        color = f"C{i}"
        name = label if len(dirs) == 1 else f"{label} (mean of {len(dirs)} seeds, band: range)"
        axes[0].plot(steps, [100 * v for v in su], color=color, label=name)
        axes[1].plot([w / 60 for w in wall], [100 * v for v in su], color=color, label=name)
        if len(dirs) > 1:
            axes[0].fill_between(steps, [100 * v for v in lo], [100 * v for v in hi], color=color, alpha=0.2, lw=0)
            axes[1].fill_between([w / 60 for w in wall], [100 * v for v in lo], [100 * v for v in hi], color=color,
                                 alpha=0.2, lw=0)
        tc = teacher_cost(dirs[0])
        if tc:
            axes[0].plot([s + tc[0] for s in steps], [100 * v for v in su], color=color, ls="--", alpha=0.6,
                         label=f"{label} incl. teacher ({tc[0]} steps)")
            axes[1].plot([(w + tc[1]) / 60 for w in wall], [100 * v for v in su], color=color, ls="--", alpha=0.6,
                         label=f"{label} incl. teacher ({tc[1] / 60:.0f} min)")
    for j, (label, v) in enumerate(hlines):
        for ax in axes:
            ax.axhline(100 * v, color=f"C{len(runs) + j}", ls=":", label=label)
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("wall time [min]")
    axes[0].set_ylabel(METRICS[metric] + (f", mean of {window} points" if window > 1 else ""))
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, out)


def main(argv=None):
    from agents.cli import Parser

    p = Parser(prog="python -m eval.curves", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR[,DIR...]",
                   help="a run folder to plot, or one per seed separated by commas (repeatable)")
    p.add_argument("--hline", action="append", default=[], metavar="LABEL=SU", help="a reference SU in [0, 1], e.g. heuristic=0.375")
    p.add_argument("--metric", choices=tuple(METRICS), default="eval/su",
                   help="eval/su: the run's greedy evaluations; train/su: the episodes it collected (default: %(default)s)")
    p.add_argument("--window", type=int, default=1, help="moving mean over this many logged points (default: 1, none)")
    p.add_argument("--title", default="")
    p.add_argument("--out", required=True, help="PNG path")
    a = p.parse_args(argv)
    if a.window < 1:
        p.error(f"--window must be >= 1 (1 = no smoothing), got {a.window}")
    runs, hl = [], []
    for r in a.run:
        if "=" not in r:
            p.error(f"--run {r!r}: write LABEL=DIR, e.g. H2RL=runs/student_env1_s1")
        label, d = r.split("=", 1)
        runs.append((label, [Path(x) for x in d.split(",") if x]))
    for h in a.hline:
        try:
            label, v = h.split("=", 1)
            hl.append((label, float(v)))
        except ValueError:
            p.error(f"--hline {h!r}: write LABEL=SU with SU a number in [0, 1], e.g. heuristic=0.375")
    try:
        plot(runs, Path(a.out), hl, a.title, a.metric, a.window)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    print(a.out)


if __name__ == "__main__":
    main()
