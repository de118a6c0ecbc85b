"""Agents in the twin against a baseline agent, episode by episode: main-job JSONs (eval.real_sim --json) of several
training seeds against one run of the baseline on the same episodes.

    python -m eval.twin_compare --base runs/finetune/eval_start.json:h2rl \\
        --seeds runs/finetune/eval_s1.json:ppo runs/finetune/eval_s2.json:ppo runs/finetune/eval_s3.json:ppo \\
        --label "fine-tuned in the twin" --out docs/results/twin_compare_finetune.json

Each FILE:POLICY names a policy's episodes in a main-job JSON. Reports, over the seeds' episodes, the executed SU,
the grid SU (the same agent on the grid alone) and the grid-to-execution loss, and the paired difference in
executed SU and in loss against the baseline with a 95 % two-level bootstrap interval across seeds
(agents.stats.seed_interval); every file must hold the same episodes, seed and cell settings.

--reference BASE_FILE:POLICY SEED_FILE:POLICY ... names the same agents' runs in another cell (e.g. without the
calibration error of the compared runs: `eval.real_sim --calibration-error tilt:1` against the plain main job); each
agent's loss from the reference to the compared cell (its reference executed SU minus its executed SU, on the
compared runs' episodes) is then reported, with the paired difference against the baseline's.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agents.jsonfile import JsonFileError, read_json

EPISODES = ("boxes", "rules", "seed", "max_boxes")  # what fixes the box sequences: shared with a --reference cell
SAME = ("boxes", "rules", "seed", "noise", "profile", "anchor_mm", "opening", "frames", "max_boxes", "lookahead", "buffer",
        "calibration", "calibration_error", "track_bin", "region_mm")
UNSET = {"region_mm": 0.0}  # what a key means in a JSON written before it existed


def _cell(doc: dict, k: str):
    return doc.get(k, UNSET.get(k))


class CompareError(ValueError):
    """Files that cannot be compared; the message names the file and the fix."""


def _load(spec: str) -> tuple[str, dict, str]:
    path, _, policy = spec.rpartition(":")
    if not path:
        raise CompareError(f"{spec!r}: give FILE:POLICY (a main-job JSON and one of its policies)")
    p = Path(path)
    if not p.is_file():
        raise CompareError(f"{path}: no such file; write it with `python -m eval.real_sim ... --json {path}`")
    try:
        doc = read_json(p)
    except JsonFileError as e:
        raise CompareError(f"{path}: {e}; write it with `python -m eval.real_sim ... --json {path}`") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes_detail"), dict):
        raise CompareError(f"{path}: not an eval.real_sim --json file; write it with `python -m eval.real_sim ... --json {path}`")
    if policy not in doc["episodes_detail"]:
        raise CompareError(f"{path}: no policy {policy!r}; it holds {', '.join(doc['episodes_detail']) or 'none'}")
    return path, doc, policy


def _episodes(doc: dict, policy: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episode indices, executed SU, grid SU) in [%], by episode."""
    eps = sorted(doc["episodes_detail"][policy], key=lambda e: e["episode"])
    grid = doc["policies"][policy].get("grid_su_episodes")
    return (np.array([e["episode"] for e in eps]), 100 * np.array([e["exec_su"] for e in eps]),
            np.array(grid if grid is not None else [np.nan] * len(eps), float))


def _reference(spec: str, doc: dict, eps: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The reference run's executed SU on episodes `eps` and the settings in which its cell differs from doc's."""
    path, ref, pol = _load(spec)
    bad = {k: (ref.get(k), doc.get(k)) for k in EPISODES if ref.get(k) != doc.get(k)}
    if bad:
        raise CompareError(f"{path} differs in {bad}: a --reference must play the same box sequences")
    r_ep, r_exec, _ = _episodes(ref, pol)
    at = {int(e): v for e, v in zip(r_ep, r_exec)}
    missing = [int(e) for e in eps if int(e) not in at]
    if missing:
        raise CompareError(f"{path} lacks episodes {missing}: run the reference on at least the compared episodes")
    return np.array([at[int(e)] for e in eps]), [k for k in SAME if _cell(ref, k) != _cell(doc, k)]


def compare(base: str, seeds: list[str], label: str = "", reference: list[str] | None = None) -> dict:
    from agents.stats import seed_interval

    bpath, bdoc, bpol = _load(base)
    b_ep, b_exec, b_grid = _episodes(bdoc, bpol)
    rows = []
    for spec in seeds:
        path, doc, pol = _load(spec)
        diff = {k: (_cell(doc, k), _cell(bdoc, k)) for k in SAME if _cell(doc, k) != _cell(bdoc, k)}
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
    doc = {
        "command": "python -m eval.twin_compare " + " ".join(sys.argv[1:]), "label": label,
        "cell": {k: _cell(bdoc, k) for k in SAME}, "episodes": len(b_ep),
        "base": {"file": bpath, "policy": bpol, **{k: bdoc.get("agents", {}).get(bpol, {}).get(k) for k in ("checkpoint", "step", "sha256")},
                 "exec_su": float(b_exec.mean()), "grid_su": float(b_grid.mean()), "loss": float((b_grid - b_exec).mean())},
        "seeds": [{"file": r["file"], "policy": r["policy"], "checkpoint": r["checkpoint"], "exec_su": float(r["exec_su"].mean()),
                   "grid_su": float(r["grid_su"].mean()), "loss": float((r["grid_su"] - r["exec_su"]).mean())} for r in rows],
        "exec_su": iv(ex), "grid_su": iv([r["grid_su"] for r in rows]), "loss": iv(loss),
        "exec_minus_base": iv([v - b_exec for v in ex]), "loss_minus_base": iv([v - (b_grid - b_exec) for v in loss]),
    }
    if reference:
        if len(reference) != 1 + len(seeds):
            raise CompareError(f"--reference: {len(reference)} given; name the baseline's run, then one per seed "
                               f"({1 + len(seeds)} in all), in the order of --base and --seeds")
        b_ref, differs = _reference(reference[0], bdoc, b_ep)
        refs = [_reference(spec, bdoc, b_ep)[0] for spec in reference[1:]]
        drop = [rf - r["exec_su"] for rf, r in zip(refs, rows)]
        doc["reference"] = {"files": list(reference), "differs_in": differs, "base_exec_su": float(b_ref.mean()),
                            "base_drop": float((b_ref - b_exec).mean()), "exec_su": iv(refs), "drop": iv(drop),
                            "drop_minus_base": iv([d - (b_ref - b_exec) for d in drop])}
    return doc


def markdown(doc: dict) -> str:
    from agents.stats import fmt_interval as f
    b = doc["base"]
    seeds = ", ".join(f"{s['exec_su']:.2f}" for s in doc["seeds"])
    off = doc["cell"].get("calibration_error")
    off = f", calibration off by {off}" if off not in (None, "none") else ""
    return "\n".join([
        f"{doc['episodes']} episodes of the main job (env {doc['cell']['boxes']}, profile {doc['cell']['profile']}, "
        f"anchor {doc['cell']['anchor_mm']} mm, opening {'on' if doc['cell']['opening'] else 'off'}{off}, seed {doc['cell']['seed']}); "
        f"{len(doc['seeds'])} seeds against `{b['checkpoint']}`{_agent(b)}; SU %, mean over seeds and episodes [95 % bootstrap CI across seeds]", "",
        "| agent | executed SU | grid SU | grid-to-execution loss (points) | executed SU per seed |", "|---|---:|---:|---:|---|",
        f"| baseline | {b['exec_su']:.2f} | {b['grid_su']:.2f} | {b['loss']:.2f} | |",
        f"| {doc['label'] or 'seeds'} | {f(doc['exec_su'])} | {f(doc['grid_su'])} | {f(doc['loss'])} | {seeds} |", "",
        f"Paired against the baseline: executed SU {f(doc['exec_minus_base'])} points, loss {f(doc['loss_minus_base'])} points.", ""]
        + _reference_lines(doc))


def _agent(base: dict) -> str:
    """Which weights the baseline's file held when it ran (files written before real_sim recorded them: nothing)."""
    if base.get("sha256") is None:
        return ""
    return f" ({base['step']} steps, sha256 {base['sha256']})"


def _reference_lines(doc: dict) -> list[str]:
    from agents.stats import fmt_interval as f

    r = doc.get("reference")
    if not r:
        return []
    return [f"Against the same agents in the reference cell (differing in {', '.join(r['differs_in']) or 'nothing'}), same "
            f"episodes: executed SU there {r['base_exec_su']:.2f} (baseline) and {f(r['exec_su'])} (seeds); drop to this cell "
            f"{r['base_drop']:.2f} (baseline) and {f(r['drop'])} points (seeds); paired drop against the baseline's "
            f"{f(r['drop_minus_base'])} points.", ""]


def main(argv=None) -> int:
    from agents.atomic import atomic_json
    from agents.cli import Parser, output_path

    p = Parser(prog="python -m eval.twin_compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, metavar="FILE:POLICY", help="the baseline agent's episodes")
    p.add_argument("--seeds", required=True, nargs="+", metavar="FILE:POLICY", help="one per training seed (at least 2)")
    p.add_argument("--label", default="", help="the seeds' row name")
    p.add_argument("--reference", nargs="+", default=None, metavar="FILE:POLICY",
                   help="the same agents in a reference cell: the baseline's run, then one per seed (same order)")
    p.add_argument("--out", type=output_path, default=None, help="write the JSON here (atomically)")
    a = p.parse_args(argv)
    if len(a.seeds) < 2:
        p.error(f"--seeds: {len(a.seeds)} given; an interval across seeds needs at least 2")
    try:
        doc = compare(a.base, a.seeds, a.label, a.reference)
    except CompareError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(markdown(doc))
    if a.out:
        atomic_json(doc, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
