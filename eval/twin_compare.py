"""Agents in the twin against a baseline agent, episode by episode: main-job JSONs (eval.real_sim --json) of several
training seeds against one run of the baseline on the same episodes.

    python -m eval.twin_compare --base runs/finetune/eval_start.json:h2rl \\
        --seeds runs/finetune/eval_s1.json:ppo runs/finetune/eval_s2.json:ppo runs/finetune/eval_s3.json:ppo \\
        --label "fine-tuned in the twin" --out docs/results/twin_compare_finetune.json

Each FILE:POLICY names a policy's episodes in a main-job JSON. Reports, over the seeds' episodes, the executed SU,
the grid SU (the same agent on the grid alone) and the grid-to-execution loss, and the paired difference in
executed SU and in loss against the baseline with a 95 % two-level bootstrap interval across seeds
(agents.stats.seed_interval); every file must hold the same episodes, seed and cell settings.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

SAME = ("boxes", "rules", "seed", "noise", "profile", "anchor_mm", "opening", "frames", "max_boxes", "lookahead", "buffer",
        "calibration", "calibration_error", "track_bin")


class CompareError(ValueError):
    """Files that cannot be compared; the message names the file and the fix."""


def _load(spec: str) -> tuple[str, dict, str]:
    path, _, policy = spec.rpartition(":")
    if not path:
        raise CompareError(f"{spec!r}: give FILE:POLICY (a main-job JSON and one of its policies)")
    p = Path(path)
    if not p.is_file():
        raise CompareError(f"{path}: no such file; write it with `python -m eval.real_sim ... --json {path}`")
    doc = json.loads(p.read_text())
    if policy not in doc.get("episodes_detail", {}):
        raise CompareError(f"{path}: no policy {policy!r}; it holds {', '.join(doc.get('episodes_detail', {})) or 'none'}")
    return path, doc, policy


def _episodes(doc: dict, policy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episode indices, executed SU, grid SU) in [%], by episode."""
    eps = sorted(doc["episodes_detail"][policy], key=lambda e: e["episode"])
    grid = doc["policies"][policy].get("grid_su_episodes")
    return (np.array([e["episode"] for e in eps]), 100 * np.array([e["exec_su"] for e in eps]),
            np.array(grid if grid is not None else [np.nan] * len(eps), float))


def compare(base: str, seeds: list[str], label: str = "") -> dict:
    from agents.stats import seed_interval

    bpath, bdoc, bpol = _load(base)
    b_ep, b_exec, b_grid = _episodes(bdoc, bpol)
    rows = []
    for spec in seeds:
        path, doc, pol = _load(spec)
        diff = {k: (doc.get(k), bdoc.get(k)) for k in SAME if doc.get(k) != bdoc.get(k)}
        if diff:
            raise CompareError(f"{path} differs from {bpath} in {diff}: compare runs of the same cell and episodes")
        ep, ex, gr = _episodes(doc, pol)
        if not np.array_equal(ep, b_ep):
            raise CompareError(f"{path}: episodes {ep.tolist()} are not the baseline's {b_ep.tolist()}")
        rows.append({"file": path, "policy": pol, "checkpoint": doc.get("agents", {}).get(pol, {}).get("checkpoint"),
                     "exec_su": ex, "grid_su": gr})
    ex = [r["exec_su"] for r in rows]
    loss = [r["grid_su"] - r["exec_su"] for r in rows]
    iv = lambda per_seed: seed_interval([np.asarray(v) / 100 for v in per_seed]).as_dict()  # noqa: E731
    return {
        "command": "python -m eval.twin_compare " + " ".join(sys.argv[1:]), "label": label,
        "cell": {k: bdoc.get(k) for k in SAME}, "episodes": len(b_ep),
        "base": {"file": bpath, "policy": bpol, "checkpoint": bdoc.get("agents", {}).get(bpol, {}).get("checkpoint"),
                 "exec_su": float(b_exec.mean()), "grid_su": float(b_grid.mean()), "loss": float((b_grid - b_exec).mean())},
        "seeds": [{"file": r["file"], "policy": r["policy"], "checkpoint": r["checkpoint"], "exec_su": float(r["exec_su"].mean()),
                   "grid_su": float(r["grid_su"].mean()), "loss": float((r["grid_su"] - r["exec_su"]).mean())} for r in rows],
        "exec_su": iv(ex), "grid_su": iv([r["grid_su"] for r in rows]), "loss": iv(loss),
        "exec_minus_base": iv([v - b_exec for v in ex]), "loss_minus_base": iv([v - (b_grid - b_exec) for v in loss]),
    }


def markdown(doc: dict) -> str:
    from agents.stats import fmt_interval as f
    b = doc["base"]
    seeds = ", ".join(f"{s['exec_su']:.2f}" for s in doc["seeds"])
    off = doc["cell"].get("calibration_error")
    off = f", calibration off by {off}" if off not in (None, "none") else ""
    return "\n".join([
        f"{doc['episodes']} episodes of the main job (env {doc['cell']['boxes']}, profile {doc['cell']['profile']}, "
        f"anchor {doc['cell']['anchor_mm']} mm, opening {'on' if doc['cell']['opening'] else 'off'}{off}, seed {doc['cell']['seed']}); "
        f"{len(doc['seeds'])} seeds against `{b['checkpoint']}`; SU %, mean over seeds and episodes [95 % bootstrap CI across seeds]", "",
        "| agent | executed SU | grid SU | grid-to-execution loss (points) | executed SU per seed |", "|---|---:|---:|---:|---|",
        f"| baseline | {b['exec_su']:.2f} | {b['grid_su']:.2f} | {b['loss']:.2f} | |",
        f"| {doc['label'] or 'seeds'} | {f(doc['exec_su'])} | {f(doc['grid_su'])} | {f(doc['loss'])} | {seeds} |", "",
        f"Paired against the baseline: executed SU {f(doc['exec_minus_base'])} points, loss {f(doc['loss_minus_base'])} points.", ""])


def main(argv=None) -> int:
    from agents.atomic import atomic_json
    from agents.cli import Parser, output_path

    p = Parser(prog="python -m eval.twin_compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, metavar="FILE:POLICY", help="the baseline agent's episodes")
    p.add_argument("--seeds", required=True, nargs="+", metavar="FILE:POLICY", help="one per training seed (at least 2)")
    p.add_argument("--label", default="", help="the seeds' row name")
    p.add_argument("--out", type=output_path, default=None, help="write the JSON here (atomically)")
    a = p.parse_args(argv)
    if len(a.seeds) < 2:
        p.error(f"--seeds: {len(a.seeds)} given; an interval across seeds needs at least 2")
    try:
        doc = compare(a.base, a.seeds, a.label)
    except CompareError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(markdown(doc))
    if a.out:
        atomic_json(doc, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
