"""Regenerate the docs' results pages from the runs' JSON: nothing in them is typed by hand.

    python -m eval.report                # docs/results/*.json -> docs/learning-results.md
    python -m eval.report --check        # exit 1 if the page is not what the JSON gives (CI-friendly)

Sources (each written by the command named in the page): docs/results/bench_train.json (eval.bench_train),
bench_twin_env.json (eval.bench_twin_env), threshold_<env>-<rules>.json (eval.threshold),
ablation_<env>-<rules>.json (eval.ablate), learners_<env>-<rules>[-<rotation>].json (eval.learners),
cap_<env>-<rules>.json (eval.cap --json), plan_<env>-<rules>-<rotation>.json (eval.plan),
twin_compare_<name>.json (eval.twin_compare), bench_perception_<name>.json (eval.bench_perception --json),
real_sim_*.json and real_sweep_*.json (eval.real_sim --json); published_<rules>.json holds a peer's published numbers (with their source),
set beside ours on the same rule set.
"""
from __future__ import annotations

import functools
import sys
from pathlib import Path

from agents.jsonfile import JsonFileError, read_json
from agents.stats import fmt_interval

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "learning-results.md"



def profile_loss_table(doc: dict) -> list[str]:
    """Markdown: each imperfection's grid-to-execution loss per policy (mean over episodes [95 % bootstrap CI]),
    beside the paper's real-robot loss (Table I Env-2 minus its Env-2-r row)."""
    from eval.episodes import PAPER_ENV2R
    from eval.tables import PAPER_I

    pols = list(dict.fromkeys(r["policy"] for r in doc["rows"]))
    from eval.real_sweep import label, points as sweep_points

    points = list(dict.fromkeys([r["point"] for r in doc["rows"]] + [label("profile", p) for p in sweep_points("profile")]))
    cell = {(r["point"], r["policy"]): r for r in doc["rows"]}
    def fmt(r):
        if r is None:
            return "not run yet"
        if "loss" not in r:
            return f"- ({r['exec_su']:.2f})"
        return f"{r['loss']:.2f} [{r['loss_ci'][0]:.2f}, {r['loss_ci'][1]:.2f}] ({r['exec_su']:.2f})"

    out = [f"Grid-to-execution loss, points of SU: the policy on the grid alone minus executed in the twin, same "
           f"{doc['episodes']} episodes, mean [95 % bootstrap interval over episodes] (executed SU); `all` = profile "
           f"{doc.get('profile') if doc.get('profile') != 'ideal' else 'real'}, each other row one of its groups alone "
           f"(twin.profile).", "", "| cell | " + " | ".join(pols) + " |", "|---|" + "---:|" * len(pols)]
    for pt in points:
        out.append(f"| {pt} | " + " | ".join(fmt(cell.get((pt, n))) for n in pols) + " |")
    paper = {n: PAPER_I["env2"][n] - PAPER_ENV2R[n] for n in pols if n in PAPER_ENV2R}
    out.append("| paper, real UR5e (Env-2 grid - Env-2-r) | " + " | ".join(
        f"{paper[n]:.2f} ({PAPER_ENV2R[n]:.2f})" if n in paper else "-" for n in pols) + " |")
    grid = doc.get("grid", {})
    out += ["", "On the grid alone (same episodes): " + ", ".join(f"{n} {grid[n]['grid_su']:.2f} %" for n in pols if n in grid)
            + ".", ""]
    return out


def _motion(doc: dict) -> str:
    """The heading's words for a run's --motion values (none: the empty string)."""
    m = doc.get("motion") or {}
    return (", motion " + " ".join(f"{k}={v:g}" for k, v in m.items())) if m else ""


@functools.cache
def _digest(path: Path) -> str:
    from agents.checkpoint import checkpoint_digest

    return checkpoint_digest(path)


def _repo_path(recorded: str) -> str:
    """A checkpoint path as a result JSON records it (absolute on the machine that ran it), relative to the repository:
    relative to this checkout where it lies inside it, else from its last `agents` directory on (a clone elsewhere);
    a path outside any `agents` directory (a run's own checkpoint) stays as recorded."""
    p = Path(recorded)
    if not p.is_absolute():
        return recorded
    try:
        return p.relative_to(ROOT).as_posix()
    except ValueError:
        pass
    hits = [i for i, part in enumerate(p.parts) if part == "agents"]
    return Path(*p.parts[hits[-1]:]).as_posix() if hits else recorded


def _agents_line(doc: dict) -> list[str]:
    """A twin result's learned agents: checkpoint, steps and recorded digest, and whether the file at that path now
    holds other weights (a shipped path is replaced when new agents ship)."""
    parts = []
    for name, a in (doc.get("agents") or {}).items():
        ck = a.get("checkpoint")
        if not ck:
            continue
        rel = _repo_path(ck)
        words = [f"{a['step']} steps" if a.get("step") is not None else None]
        if a.get("sha256"):
            now = ROOT / rel
            same = now.is_file() and _digest(now) == a["sha256"]
            words.append(f"sha256 {a['sha256']}" + ("" if same else ", not the file at that path now"))
        else:
            words.append("weights not recorded")
        parts.append(f"{name} `{rel}` ({', '.join(w for w in words if w)})")
    return [f"Learned agents: {'; '.join(parts)}.", ""] if parts else []


def _load(path: Path) -> dict:
    try:
        return read_json(path)
    except JsonFileError as e:
        raise SystemExit(f"error: {path}: {e}; rerun the command that writes it")


def _cap_table(doc: dict) -> str:
    lines = [f"{doc['env']}, rules {doc['rules']}, {doc['episodes']} episodes of seed {doc['seed']}, volume SU; search width "
             f"{doc['width']}, {doc['max_children']} children per box, {doc['search_wall_s']:.0f} s. Best packing found "
             f"by: {', '.join(f'{k} {v}' for k, v in doc['best_found_by'].items())}.", "",
             "| packer | SU % | episodes where the search is better / worse |", "|---|---:|---:|",
             f"| search (offline) | {100 * doc['search']['mean']:.2f} ± {100 * doc['search']['sem']:.2f} | |"]
    rows = dict(doc["online"])
    if doc.get("samples"):
        rows[f"sampled (best of {doc['samples']} hm-min rollouts, temperature {doc['temperature']:g}; offline)"] = doc["sampled"]
    for n, r in rows.items():
        lines.append(f"| {n} | {100 * r['mean']:.2f} ± {100 * r['sem']:.2f} | {r['episodes_search_better']} / "
                     f"{r['episodes_search_worse']} |")
    return "\n".join(lines) + "\n"


def _peer_table(pub: dict, docs: dict) -> str:
    """Our rows under a peer's rule set, one column per rotation setting, beside the peer's published numbers."""
    from eval import learners

    rots = [r for r in ("off", "on") if r in docs]
    sums = {r: learners.stored_summary(docs[r]) for r in rots}
    first = docs[rots[0]]
    pct = lambda v: f"{100 * v:.2f}"  # noqa: E731

    def cell(r, key):
        row = sums[r]["rows"].get(key, {}).get("env/su")
        if row is None:
            return "—"
        if "ci95" in row:
            return fmt_interval(row)
        return f"{pct(row['value'])} ± {pct(row['sem'])}"

    lines = [f"{pub['paper']}; their numbers: {pub['source']}. Ours: {first['env']} under `--rules {first['rules']}`, "
             f"greedy, {first['episodes']} episodes of seed {first['seed']}, volume SU %; learned rows: mean over training "
             "seeds and episodes [95 % bootstrap CI across seeds]; rule rows: mean ± s.e.", "",
             "| packer | " + " | ".join(f"ours, rotation {r}" for r in rots) + " | published, rotation off |",
             "|---|" + "---:|" * (len(rots) + 1)]
    keys = list(dict.fromkeys(k for r in rots for k in sums[r]["rows"]))
    for k in keys:
        name = f"H2RL + {k} (chooses among {int(k.split('-')[1]) + 1} boxes: not BPP-1)" if k.startswith("buffer-") else k
        lines.append(f"| {name} | " + " | ".join(cell(r, k) for r in rots) + " | |")
    if all(docs[r].get("search") for r in rots):
        lines.append("| search (offline yardstick, first " + "/".join(str(docs[r]["search"]["episodes"]) for r in rots)
                     + " episodes) | " + " | ".join(pct(sum(docs[r]["search"]["su"]) / len(docs[r]["search"]["su"]))
                                                    for r in rots) + " | |")
    for name, v in pub["rows"].get("off", {}).items():
        lines.append(f"| {name} | " + " | ".join("" for _ in rots) + f" | {v:.1f} |")
    return "\n".join(lines) + "\n"


def cards_table(directory: Path) -> str:
    """The shipped agents' cards (agents/checkpoints/*.json, written by agents.learned export) as one table."""
    rows = ["| file | rules | steps | wall s (device, threads) | SU % env mask (volume ± s.e.) | compactness % | "
            "SU % predicted mask | feasibility head: precision / recall on infeasible |",
            "|---|---|---:|---:|---:|---:|---:|---|"]
    for f in sorted(directory.glob("*.json")):
        c = _load(f)
        head = (f"| {f.with_suffix('.pt').name} | {c.get('rules', 'default')} | {c['steps']:,} | "
                f"{c['wall_s']:,.0f} ({c.get('device', 'cpu')}, {c.get('threads')}) | ")
        if c["kind"] == "teacher":
            rows.append(head + f"V(s0) {100 * c['value_s0_mean']:.1f} against the noisy heuristic's "
                               f"{100 * c['noisy_heuristic_su_mean']:.1f} | | | |")
            continue
        fq = c.get("feasibility") or {}
        comp = f"{100 * c['compactness_mean']:.2f}" if "compactness_mean" in c else ""
        rows.append(head + f"{100 * c['su_mean']:.2f} ± {100 * c['su_sem']:.2f} | {comp} | "
                           f"{100 * c['su_predicted_mask']:.1f} | "
                           f"{fq.get('precision_infeasible', float('nan')):.3f} / {fq.get('recall_infeasible', float('nan')):.3f} |")
    return "\n".join(rows)


def render(results: Path = RESULTS) -> str:
    from eval import ablate, bench_train, learners, tables

    out = ["# Learning results", "",
           "Generated by `python -m eval.report` from the JSON files in `docs/results/`; each section names the command",
           "that wrote its file. Method notes: [learning.md](learning.md).", ""]
    f = results / "bench_train.json"
    if f.is_file():
        doc = _load(f)
        out += ["## Training throughput", "", f"`{doc.get('command', 'python -m eval.bench_train')}`", "",
                bench_train.markdown(doc)]
    f = results / "bench_ray.json"
    if f.is_file():
        doc = _load(f)
        out += ["## Training on a Ray cluster", "", f"`{doc['command']}`", "",
                "Two Ray nodes on this machine (half of its cores each, loopback only) against one process; "
                "speed-up: Ray against direct.", "", bench_train.markdown(doc)]
    for f in sorted(results.glob("bench_workers*.json")):
        doc = _load(f)
        w = doc["workers"]
        walls = {k: v if isinstance(v, list) else [v] for k, v in doc["wall_s"].items()}  # one run: a number
        speedups = doc.get("speedups", [doc["speedup"]])
        rows = "\n".join(f"| {i + 1} | {a} | {b} | {r:.2f} |" for i, (a, b, r) in enumerate(zip(walls["1"], walls[str(w)], speedups)))
        slow = doc.get("episode_slowdown")
        out += [f"## Main job in worker processes: {doc['episodes']} episodes per policy", "", f"`{doc['command']}`", "",
                f"`python -m eval.real_sim {' '.join(doc['args'])}` with {doc['episodes']} episodes per policy on "
                f"{doc['cpus']} cores (1-min load average before the runs: {doc['load_before']}), `--workers 1` and "
                f"`--workers {w}` alternating:", "",
                f"| pair | 1 worker, wall s | {w} workers, wall s | speed-up |", "|---:|---:|---:|---:|", rows, "",
                f"Speed-up (median over pairs): **{doc['speedup']:.2f}x**; per-episode numbers "
                f"{'the same as with 1 worker' if doc['same_numbers'] else 'DIFFERENT from 1 worker'}"
                + (f"; an episode runs {slow:.2f}x as long beside another as alone (summed episode wall times)" if slow else "")
                + f"; {doc['wall_per_box_s'][str(w)]} s of wall time per placed box with {w} workers ({doc['placements']} boxes).", ""]
    f = results / "bench_twin_env.json"
    if f.is_file():
        doc = _load(f)
        rows = "\n".join(f"| {c['workers']} | {c['steps']} | {c['wall_s']} | {c['placements_per_s']:.3f} | {c['start_s']} |"
                         for c in doc["parallel"])
        out += ["## The placement-level twin env", "", f"`{doc['command']}`", "",
                f"The heuristic on {doc['episodes']} env2r episodes (seed {doc['seed']}, {doc['boxes']} boxes; 1-min load "
                f"average before: {doc['load_before']}): the main job's loop takes {doc['main_job_s_per_box']:.3f} s per box, "
                f"`twin.envs.PlacementEnv` {doc['env_s_per_box']:.3f} s ({doc['env_over_main_job']:.2f} x), with "
                f"{'the same' if doc['same_decisions_and_rewards'] else 'DIFFERENT'} decisions and rewards.", "",
                "`twin.torchrl_env.TwinPlacementEnv` in TorchRL's `ParallelEnv` (lowest feasible action each step):", "",
                "| workers | placements | wall s | placements / s | start s |", "|---:|---:|---:|---:|---:|", rows, "",
                f"Speed-up: {doc['parallel_speedup']:.2f} x.", ""]
        if doc.get("async_collectors"):
            rows = "\n".join(f"| {c['workers']} | {c['steps']} | {c['wall_s']} | {c['placements_per_s']:.3f} | {c['start_s']} |"
                             for c in doc["async_collectors"])
            out += ["The same workers under TorchRL's `MultiAsyncCollector` (each steps its own twin on its own episodes, "
                    "resets included; timed from the first delivered batch):", "",
                    "| workers | placements | wall s | placements / s | start s |", "|---:|---:|---:|---:|---:|", rows, "",
                    f"Speed-up: {doc['async_speedup']:.2f} x.", ""]
    for f in [results / "tables.json", *sorted(results.glob("tables_*.json"))]:
        if not f.is_file():
            continue
        doc = _load(f)
        for r in doc["rulesets"].values():  # JSON keys are strings; the buffer sizes are ints
            r["table2"] = {e: {int(k): v for k, v in t.items()} for e, t in r["table2"].items()}
        mask = doc.get("mask", "env")
        out += [f"## Tables I and II: the shipped agents{'' if mask == 'env' else f', {mask} mask'}", "", f"`{doc['command']}`", "",
                "Rule rows: one run of the rule. Learned rows: the three training seeds the shipped agent was chosen from "
                "(its card's `seeds`), mean across seeds with a 95 % bootstrap interval; a learned cell with mean ± s.e. "
                "is one agent (no seeds listed). The main job loads the shipped agent (`agents/checkpoints/`).", "",
                tables.markdown(doc)]
    from agents.learned import CHECKPOINT_DIR

    if any(CHECKPOINT_DIR.glob("*.json")):
        out += ["## The shipped agents' cards", "",
                "`agents/checkpoints/*.json`, written by `python -m agents.learned export` with each checkpoint: greedy, "
                "256 episodes of seed 20000 under the rules the agent trained on (the command, seeds and notes are in "
                "each card).", "", cards_table(CHECKPOINT_DIR), ""]
    for f in sorted(results.glob("real_sim_*.json")):
        from eval.episodes import format_table

        doc = _load(f)
        extra = "".join(f", {k.replace('_', ' ')} {doc[k]}" for k, default in (("lookahead", 0), ("buffer", 0), ("frames", 1),
                                                                                ("profile", "ideal"), ("noise", "default"),
                                                                                ("mask", "env"))
                        if doc.get(k, default) != default)
        own = sorted({Path(a.get("checkpoint", "")).parent.name for a in doc.get("agents", {}).values()} - {"checkpoints", ""})
        extra += "".join(f", agent {n}" for n in own)  # a checkpoint other than a shipped one
        extra += ", opening on" if doc.get("opening") else ""
        extra += f", plan anchor {doc['anchor_mm']:g} mm" if doc.get("anchor_mm") else ""
        extra += f", region anchor {doc['region_mm']:g} mm" if doc.get("region_mm") else ""
        extra += _motion(doc)
        out += [f"## The main job in the twin: {doc['boxes']}, rules {doc['rules']}{extra}", "", f"`{doc['command']}`", "",
                *_agents_line(doc), "```", format_table(doc), "```", ""]
    bench = [_load(f) for f in sorted(results.glob("bench_perception_*.json"))]
    if bench:
        out += ["## Perception on noisy depth: one frame or several fused", "",
                "`python -m eval.bench_perception --scene S --frames N --seed X --noise P [--fuse K --spatial fresh|frozen] "
                "[--opening on]`: bins filled box by box and read frame by frame against the exact heightmap; share of all "
                "cells. `fresh`: each fused frame draws its own spatial error (the twin's camera); `frozen`: the K frames "
                "share one pattern and differ only by the frame-to-frame part.", "",
                "| noise | frames fused | spatial error | opening | frames scored | exact % | too high % | too low % | within +-1 % |",
                "|---|---:|---|---|---:|---:|---:|---:|---:|"]
        for d in sorted(bench, key=lambda d: (d["noise"] != "default", d.get("fuse", 1), d.get("spatial", "fresh"), str(d["opening"]))):
            fuse = d.get("fuse", 1)
            out.append(f"| {d['noise']} | {fuse} | {d.get('spatial', 'fresh') if fuse > 1 else '-'} | "
                       f"{'on' if d['opening'] == 'on' else 'off'} | {d['frames_scored']} | {d['exact_pct']:.2f} | "
                       f"{d['high_pct']:.2f} | {d['low_pct']:.2f} | {d['within1_pct']:.2f} |")
        seeds = sorted({(d["scene"], d["frames"], d["boxes"], d["seed"]) for d in bench})
        out += ["", "Scenes: " + "; ".join(f"--scene {a} --frames {b} (boxes {c}) --seed {e}" for a, b, c, e in seeds) + ".", ""]
    for f in sorted(results.glob("real_sweep_*.json")):
        from eval.real_sweep import format_table as sweep_table

        doc = _load(f)
        fused = f", {doc['frames']} frames fused" if doc.get("frames", 1) > 1 else ""
        opened = ", opening on" if doc.get("opening") else ""
        opened += f", plan anchor {doc['anchor_mm']:g} mm" if doc.get("anchor_mm") else ""
        opened += f", region anchor {doc['region_mm']:g} mm" if doc.get("region_mm") else ""
        opened += _motion(doc)
        out += [f"## Robustness sweep of the main job: {doc['sweep']}, rim tracking {'on' if doc.get('track_bin') else 'off'}{fused}{opened}"
                + (f", profile {doc['profile']}" if doc["sweep"] != "profile" and doc.get("profile", "ideal") != "ideal" else "")
                + (f", {doc['episodes']} episodes" if doc["episodes"] != 10 else "")
                + (f", rules {doc['rules']}" if doc.get("rules", "literal") != "literal" else ""),
                "", f"`{doc['command']}`", "", f"{doc['boxes']}, rules {doc['rules']}, noise {doc['noise']}, seed {doc['seed']}, "
                f"{doc['episodes']} episodes per point and policy; `bin fits` = episodes in which the rim tracker re-aimed "
                "perception.", "", *_agents_line(doc), "```", sweep_table(doc), "```", ""]
        if doc["sweep"] == "profile":
            out += profile_loss_table(doc)
    from agents.perturb import CLASSES, DEFAULT_FILE, LEVELS

    if DEFAULT_FILE.is_file():
        models = read_json(DEFAULT_FILE)["models"]
        out += ["## What perception gets wrong, by class of cell", "",
                f"`{DEFAULT_FILE.relative_to(DEFAULT_FILE.parents[2])}`, written by `python -m eval.perception_errors` "
                "(the commands below): every perceived heightmap of main-job episodes against the true one, cells classed "
                "on the true map (agents.perturb.cell_classes: flat; edge = the rim of a box top; foot = beside a taller "
                "neighbour; wall = the bin's border row). Share of the class's cells read d levels off, in %.", "",
                "| model | class | cells | " + " | ".join(f"{lv:+d}" for lv in LEVELS) + " | wrong |",
                "|---|---|---:|" + "---:|" * (len(LEVELS) + 1)]
        for name, m in models.items():
            for c in CLASSES:
                row = m["classes"][c]
                out.append(f"| {name} | {c} | {row['cells']} | " + " | ".join(f"{100 * v:.2f}" for v in row["probs"])
                           + f" | {100 * (1 - row['probs'][LEVELS.index(0)]):.2f} |")
        out += [""] + [f"- {name}: `{m['source']['command']}` ({m['source']['frames_seen']} frames)" for name, m in models.items()] + [""]
    for f in sorted(results.glob("arms_*.json")):
        from eval import arms

        doc = _load(f)
        sw = doc["sweep"]
        out += [f"## Arms: {f.stem[len('arms_'):]}", "", f"`{doc['command']}`", "",
                f"Grid: {doc['episodes']} episodes of seed {doc['seed']} on {doc['boxes']}, with the exact maps and with "
                "perceived maps drawn from each perception error model (agents.perturb). Twin: the h2rl rows of each "
                f"member's noise sweep (`{sw['command']}` with its --checkpoint; {sw['episodes']} episodes per point, "
                f"{sw['frames']} frames fused, profile {sw['profile']}). Executed or grid SU %, mean over seeds and "
                "episodes [95 % bootstrap interval across seeds]; the `minus` rows are the difference from the first arm.", "",
                arms.format_table(doc), ""]
    for f in sorted(results.glob("ablation_*.json")):
        doc = _load(f)
        rows = " ".join(f'--row "{k}={v["flags"]}"' for k, v in doc["rows"].items())
        label = f" --label '{doc['label']}'" if doc.get("label") else ""
        out += [f"## Ablation: {doc['env']}, rules {doc['rules']}" + (f", {doc['label']}" if doc.get("label") else ""), "",
                f"`python -m eval.ablate --env {doc['env']} --rules {doc['rules']} --algo {doc['algo']}"
                + (f" --teacher '{doc['teacher']}'" if doc.get("teacher") else "") + f" --steps {doc['steps']} "
                f"--seeds {' '.join(map(str, doc['seeds']))} {rows}{label} "
                f"--out {doc.get('out') or 'runs/ablation/' + doc['env'] + '-' + doc['rules']}`", "",
                ablate.table(doc)]
    for f in sorted(results.glob("plan_*.json")):
        from eval import plan

        doc = _load(f)
        out += [f"## Planning with the learned agent: {doc['env']}, rules {doc['rules']}, rotation {doc['rotation']}", "",
                f"`{doc['command']}`", "", plan.markdown(doc)]
    for f in sorted(results.glob("twin_compare_*.json")):
        from eval import twin_compare

        doc = _load(f)
        out += [f"## In the twin against the start agent: {doc['label'] or f.stem}", "", f"`{doc['command']}`", "",
                twin_compare.markdown(doc)]
    for f in sorted(results.glob("learners_*.json")):
        doc = _load(f)
        rot = f", rotation {doc['rotation']}" if "rotation" in doc else ""
        flags = f" --rotation {doc['rotation']}" if "rotation" in doc else ""
        if set(doc["classic"]) != set(learners.CLASSIC):
            flags += " --classic " + " ".join(doc["classic"])
        if doc.get("buffer"):
            flags += " --buffer " + " ".join(doc["buffer"])
        if doc.get("search"):
            flags += f" --search-episodes {doc['search']['episodes']}"
            if "width" in doc["search"]:
                flags += f" --search-width {doc['search']['width']} --search-children {doc['search']['max_children']}"
        else:  # run without the search yardstick
            flags += " --search-episodes 0"
        if doc.get("label"):
            flags += f" --label {doc['label']!r}"
            rot += f" ({doc['label']})"
        out += [f"## Learned packers: {doc['env']}, rules {doc['rules']}{rot}", "",
                f"`python -m eval.learners --env {doc['env']} --rules {doc['rules']}{flags} "
                + " ".join(f"--run {k}={','.join(s['path'] for s in v)}" for k, v in doc["learned"].items())
                + f" --episodes {doc['episodes']} --seed {doc['seed']} --out {f.relative_to(ROOT)}`", "",
                learners.markdown(doc, learners.stored_summary(doc))]
        png = f.with_name(f.name.replace("learners_", "curves_").replace(".json", ".png"))
        if png.is_file():
            out += [f"Training curves (`python -m eval.curves`, mean over seeds, band: range of the seeds): "
                    f"![curves](results/{png.name})", ""]
    for f in sorted(results.glob("threshold_*.json")):
        doc = _load(f)
        sel = ", ".join(f"{t}: {100 * v:.2f}" for t, v in doc["select_mean_su"].items())
        rows = "\n".join(f"| {k} | {fmt_interval(v)} |" for k, v in doc["report"].items())
        d = doc["chosen_minus_env"]
        tag = f.stem.removeprefix(f"threshold_{doc['env']}-{doc['rules']}").strip("-")  # e.g. 240k, focus-F10
        out += [f"## Feasibility blocking: {doc['env']}, rules {doc['rules']}" + (f" ({tag})" if tag else ""), "",
                f"`{doc['command']}`", "",
                f"Chosen on seed {doc['select_seed']} ({doc['select_episodes']} episodes; mean volume SU % per threshold: {sel}): "
                f"**{doc['chosen']}**. Reported on seed {doc['seed']}, {doc['episodes']} episodes, volume SU % [95 % CI "
                f"across {len(doc['runs'])} training seeds]:", "",
                "| mask | SU % |", "|---|---:|", rows, "",
                f"Chosen threshold minus the env mask: {fmt_interval(d, unit=' points')}"
                + (f"; with the lid checked by arithmetic (`predicted-lid`): "
                   f"{fmt_interval(doc['chosen_lid_minus_env'], unit=' points')}" if "chosen_lid_minus_env" in doc else "")
                + (f". Paired over the episodes (the same boxes under both masks): "
                   f"{fmt_interval(doc['chosen_minus_env_paired'], unit=' points')}, with the lid "
                   f"{fmt_interval(doc['chosen_lid_minus_env_paired'], unit=' points')}"
                   if "chosen_lid_minus_env_paired" in doc else "")
                + ".", ""]
    for f in sorted(results.glob("published_*.json")):
        pub = _load(f)
        docs = {}
        for rot in ("off", "on"):
            g = results / f"learners_{pub['env']}-{pub['rules']}-{rot}.json"
            if g.is_file():
                docs[rot] = _load(g)
        if docs:
            out += [f"## Peer benchmark: {pub['env']}, rules {pub['rules']}", "", _peer_table(pub, docs)]
    for f in sorted(results.glob("cap_*.json")):
        doc = _load(f)
        out += [f"## Offline search yardstick: {doc['env']}, rules {doc['rules']}", "",
                f"`python -m eval.cap --env {doc['env']} --rules {doc['rules']} --episodes {doc['episodes']} --seed {doc['seed']} "
                f"--width {doc['width']} --max-children {doc['max_children']} "
                + (f"--samples {doc['samples']} --temperature {doc['temperature']:g} " if doc.get("samples") else "")
                + f"--policies {' '.join(doc['online'])} "
                f"--out {f.relative_to(ROOT)}`", "",
                _cap_table(doc)]
    return "\n".join(out).rstrip() + "\n"


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python -m eval.report", description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="compare instead of write; exit 1 where the page is stale")
    a = p.parse_args(argv)
    text = render()
    if a.check:
        if not PAGE.is_file() or PAGE.read_text() != text:
            print(f"error: {PAGE.relative_to(ROOT)} is stale; run `python -m eval.report`", file=sys.stderr)
            return 1
        return 0
    from agents.atomic import atomic_write_text

    atomic_write_text(PAGE, text)
    print(PAGE.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
