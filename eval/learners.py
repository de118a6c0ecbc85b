"""Learned packers across training seeds, on the reporting seed, beside the classic rules and the search yardstick,
and the paper's two claims tested with bootstrap intervals.

    python -m eval.learners --env env2 --rules paper --run H2RL=runs/h2rl/s1,runs/h2rl/s2,runs/h2rl/s3 \\
        --run PPO=runs/ppo/s1,runs/ppo/s2,runs/ppo/s3 --episodes 1000 --seed 0 --out docs/results/learners_env2-paper.json

Every run folder (or checkpoint file) is one training seed. Each is evaluated greedily on episodes 0..N-1 of
`--seed` under the env's exact mask and under the feasibility head's prediction (the paper's blocking). Rows:
mean over seeds and episodes with a 95 % two-level bootstrap interval (`agents.stats`). Claims, per env and rule set:
(a) H2RL's final SU is not below PPO's: the interval of H2RL - PPO has its low end >= 0 (or straddles 0: "not
    shown either way"); (b) H2RL reaches 95 % of PPO's final SU in at most half of PPO's steps, read from the
    training curves (greedy SU on the training eval seed): per seed, the first logged step at or above the target.
`--buffer K ...` adds H2RL with buffer control (agents.buffer) per seed; `--classic` picks the rule rows; the search
is seeded with every row's own packing of each episode (every learned seed included), so it dominates them episode
by episode, and the run fails if it ever does not. The JSON keeps every episode's score; `--markdown` re-renders a
saved JSON without evaluating; `--compare A.json B.json` sets two saved JSONs of the same episodes side by side
(A - B per row label, paired over training seeds and episodes: e.g. two training recipes from the same seeds).
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

from agents.jsonfile import JsonFileError, read_json

CLASSIC = ("heuristic", "dblf", "hm-min")


def _curve(run: Path) -> list[tuple[int, float]]:
    f = run / "logs" / "scalars" / "eval" / "su.csv"
    return [(int(float(r[0])), float(r[1])) for r in csv.reader(open(f)) if r] if f.is_file() else []


def measure(env: str, rules: str, runs: dict[str, list[Path]], episodes: int, seed: int, search_episodes: int,
            rotation: bool | None = None, classic=CLASSIC, buffers=(), buffer_label: str = "H2RL",
            search_width: int = 16, search_children: int = 512, trace=None) -> dict:
    """trace: a callable given each traced episode's record (agents.evaluate's trace) with its row named: ``policy``
    and, for learned rows, ``train_seed`` and ``mask``; buffer and search rows are not traced."""
    from agents.boxes import load_box_set
    from agents.buffer import evaluate_buffer
    from agents.evaluate import tagged
    from agents.learned import LearnedAgent, agent_env, run_checkpoint
    from agents.policy import evaluate, get_ruleset, make_policy
    from agents.checkpoint import load_checkpoint

    bs, rs = load_box_set(env), get_ruleset(rules, rotation=rotation)
    doc = {"env": env, "rules": rules, "rotation": "on" if rs.rules.rotation else "off", "episodes": episodes,
           "seed": seed, "su_metric": rs.su_metric, "learned": {}, "classic": {}, "buffer": {}, "search": None}
    agents = {}
    for label, paths in runs.items():
        seeds = []
        for p in paths:
            ck = load_checkpoint(run_checkpoint(p), agent_env(bs))  # env2r: the Env-2 agents
            trained = ck["args"].get("rotation", "on")
            if trained != doc["rotation"]:
                raise ValueError(f"--run {label}: {p} was trained with --rotation {trained}; evaluate it with "
                                 f"--rotation {trained} or pass runs trained with --rotation {doc['rotation']}")
            row = {"path": str(p), "train_seed": ck["args"]["seed"], "steps": ck["step"], "wall_s": ck["wall_s"],
                   "device": ck.get("device", "cpu"), "curve": _curve(p) if p.is_dir() else []}
            for mode in ("env", "predicted"):
                r = evaluate(LearnedAgent(ck, mask_mode=mode), bs, episodes, seed=seed, rules=rs.rules,
                             trace=tagged(trace, policy=label, train_seed=ck["args"]["seed"], mask=mode))
                row[mode] = {"su": r.su, "compactness": r.compactness}
            seeds.append(row)
            agents[f"{label}/s{row['train_seed']}"] = LearnedAgent(ck)
            print(f"{label} {p}: SU {100 * sum(row['env']['su']) / episodes:.2f} % (env mask), "
                  f"{100 * sum(row['predicted']['su']) / episodes:.2f} % (predicted)", file=sys.stderr, flush=True)
        doc["learned"][label] = seeds
        if label == buffer_label:
            for k in buffers:
                doc["buffer"][str(k)] = [evaluate_buffer(agents[f"{label}/s{row['train_seed']}"], bs, k, episodes, seed,
                                                         rules=rs.rules, su_metric="volume") for row in seeds]
    rule_policies = {}
    for name in classic:
        rule_policies[name] = make_policy(name, bs, seed=seed, reading=rs.reading)
        r = evaluate(rule_policies[name], bs, episodes, seed=seed, rules=rs.rules,
                     trace=tagged(trace, policy=name))
        doc["classic"][name] = {"su": r.su, "compactness": r.compactness}
    if search_episodes:
        from agents.search import oracle_search

        seeds = {**{n: make_policy(n, bs, seed=seed, reading=rs.reading) for n in rule_policies}, **agents}
        res = oracle_search(bs, search_episodes, seed, rs.rules, search_width, search_children, seed_policies=seeds)
        worse = {n: sum(o > v + 1e-12 for o, v in zip(su, res.su)) for n, su in res.seed_su.items()}
        if any(worse.values()):
            raise RuntimeError(f"the search fell below a seed packer on some episodes ({worse}); this is a bug")
        doc["search"] = {"episodes": search_episodes, "width": search_width, "max_children": search_children,
                         "su": res.su, "seed_su": res.seed_su,
                         "better": {n: sum(v > o + 1e-12 for o, v in zip(su, res.su)) for n, su in res.seed_su.items()}}
    return doc


def _steps_to(curve: list[tuple[int, float]], target: float):
    return next((s for s, v in curve if v >= target), None)


def stored_summary(doc: dict) -> dict:
    """The intervals and claims that eval.learners stored with the rows (resampled here for older files)."""
    return doc.get("summary") or summarise(doc)


def summarise(doc: dict, h2rl: str = "H2RL", ppo: str = "PPO") -> dict:
    """Intervals per row and the two claims (where both labels are present)."""
    from agents.stats import difference_interval, mean_sem, seed_interval

    out = {"rows": {}, "claims": {}}
    for label, seeds in doc["learned"].items():
        out["rows"][label] = {
            f"{mode}/{metric}": seed_interval([s[mode][metric] for s in seeds]).as_dict()
            for mode in ("env", "predicted") for metric in ("su", "compactness")}
    for name, r in doc["classic"].items():
        out["rows"][name] = {f"env/{m}": dict(zip(("value", "sem"), mean_sem(r[m]))) for m in ("su", "compactness")}
    for k, per_seed in doc.get("buffer", {}).items():
        out["rows"][f"buffer-{k}"] = {"env/su": seed_interval(per_seed).as_dict()}
    if h2rl in doc["learned"] and ppo in doc["learned"]:
        a, b = doc["learned"][h2rl], doc["learned"][ppo]
        for metric in ("su", "compactness"):
            d = difference_interval([s["env"][metric] for s in a], [s["env"][metric] for s in b])
            verdict = "holds" if d.low >= 0 else ("fails" if d.high < 0 else "not shown either way (interval straddles 0)")
            out["claims"][f"a/{metric}"] = {**d.as_dict(), "verdict": verdict}
        # (b) from the training curves: PPO's final = mean over its seeds of the last logged eval
        finals = [s["curve"][-1][1] for s in b if s["curve"]]
        if finals and all(s["curve"] for s in a):
            target = 0.95 * sum(finals) / len(finals)
            half = 0.5 * sum(s["steps"] for s in b) / len(b)
            reach = [_steps_to(s["curve"], target) for s in a]
            ok = [r is not None and r <= half for r in reach]
            out["claims"]["b"] = {"target_su": target, "half_ppo_steps": half, "h2rl_steps_to_target": reach,
                                  "seeds_within_half": sum(ok), "seeds": len(ok),
                                  "verdict": "holds" if all(ok) else ("fails" if not any(ok) else "mixed across seeds")}
    return out


def markdown(doc: dict, summary: dict) -> str:
    from agents.stats import fmt_interval

    pct = lambda v: f"{100 * v:.2f}"  # noqa: E731
    n_seeds = {k: len(v) for k, v in doc["learned"].items()}
    rot = f", rotation {doc['rotation']}" if "rotation" in doc else ""
    lines = [f"**{doc['env']}, rules {doc['rules']}{rot}**: greedy, {doc['episodes']} episodes of seed {doc['seed']}; learned rows: "
             "mean over seeds and episodes [95 % bootstrap CI across seeds]; classic rows: mean ± s.e.", "",
             "| packer | seeds | SU % (volume) | SU % (compactness) | volume SU, predicted mask | steps per seed |",
             "|---|---:|---:|---:|---:|---:|"]
    for label, seeds in doc["learned"].items():
        r = summary["rows"][label]
        f = lambda k: fmt_interval(r[k])  # noqa: E731
        steps = sorted({s["steps"] for s in seeds})
        lines.append(f"| {label} | {n_seeds[label]} | {f('env/su')} | {f('env/compactness')} | {f('predicted/su')} | "
                     f"{', '.join(f'{x:,}' for x in steps)} |")
    for k in doc.get("buffer", {}):
        r = summary["rows"][f"buffer-{k}"]["env/su"]
        lines.append(f"| H2RL + buffer-{k} | {len(doc['buffer'][k])} | {fmt_interval(r)} | | | |")
    for name in doc["classic"]:
        r = summary["rows"][name]
        lines.append(f"| {name} | | {pct(r['env/su']['value'])} ± {pct(r['env/su']['sem'])} | "
                     f"{pct(r['env/compactness']['value'])} ± {pct(r['env/compactness']['sem'])} | | |")
    if doc.get("search"):
        s = doc["search"]
        lines.append(f"| search (offline yardstick, first {s['episodes']} episodes) | | {pct(sum(s['su']) / len(s['su']))} | | | |")
    c = summary["claims"]
    if c:
        lines += ["", "Claims (paper): (a) H2RL's final SU is not below PPO's; (b) H2RL reaches 95 % of PPO's final SU in "
                  "at most half of PPO's steps.", ""]
        for metric in ("su", "compactness"):
            a = c[f"a/{metric}"]
            lines.append(f"- (a), {metric}: H2RL - PPO = {fmt_interval(a, unit=' points')}: {a['verdict']}.")
        if "b" in c:
            b = c["b"]
            reach = ", ".join("never" if r is None else f"{r:,}" for r in b["h2rl_steps_to_target"])
            lines.append(f"- (b): target {pct(b['target_su'])} % (training eval seed); H2RL's steps to it per seed: {reach}; "
                         f"half of PPO's steps: {b['half_ppo_steps']:,.0f}; {b['seeds_within_half']} of {b['seeds']} "
                         f"seeds within: {b['verdict']}.")
    return "\n".join(lines) + "\n"


COMPARED = (("env", "su", "volume SU"), ("env", "compactness", "compactness SU"),
            ("predicted", "su", "volume SU, predicted mask"))


def compare(a: dict, b: dict) -> str:
    """Markdown table of A - B for every learned row label that both saved eval.learners JSONs hold, the seeds paired
    by training seed and the episodes by index (`agents.stats.paired_difference_interval`). ValueError (one line)
    when the two were not evaluated on the same episodes or a shared label has other training seeds."""
    from agents.stats import paired_difference_interval

    differ = [k for k in ("env", "rules", "rotation", "episodes", "seed", "su_metric") if a.get(k) != b.get(k)]
    if differ:
        raise ValueError(f"the two JSONs differ in {', '.join(differ)}: compare runs evaluated on the same episodes")
    labels = [k for k in a["learned"] if k in b["learned"]]
    if not labels:
        raise ValueError(f"no learned row in both (A: {', '.join(a['learned']) or 'none'}; B: "
                         f"{', '.join(b['learned']) or 'none'}): compare JSONs with the same --run labels")
    lines = [f"**{a['env']}, rules {a['rules']}**: A = {a.get('label') or 'A'}; B = {b.get('label') or 'B'}; "
             f"greedy, {a['episodes']} episodes of seed {a['seed']}; A - B paired over training seeds and episodes "
             f"[95 % bootstrap CI]", "",
             "| row | metric | training seeds | A % | B % | A - B (points) | seed-episodes A > B / A < B |",
             "|---|---|---|---:|---:|---:|---:|"]

    def mean(per_seed) -> float:  # over seeds and episodes, in %
        return 100 * sum(sum(x) for x in per_seed) / sum(len(x) for x in per_seed)

    for label in labels:
        sa, sb = a["learned"][label], b["learned"][label]
        seeds_a, seeds_b = [s["train_seed"] for s in sa], [s["train_seed"] for s in sb]
        if seeds_a != seeds_b:
            raise ValueError(f"row {label}: training seeds {seeds_a} in A, {seeds_b} in B; pairing needs the same seeds "
                             f"in the same order")
        for mode, metric, name in COMPARED:
            xa, xb = [s[mode][metric] for s in sa], [s[mode][metric] for s in sb]
            d = paired_difference_interval(xa, xb)
            flat = [(x, y) for pa, pb in zip(xa, xb) for x, y in zip(pa, pb)]
            lines.append(f"| {label} | {name} | {', '.join(map(str, seeds_a))} | {mean(xa):.2f} | {mean(xb):.2f} | "
                         f"{d.fmt()} | {sum(x > y for x, y in flat)} / {sum(x < y for x, y in flat)} |")
    return "\n".join(lines) + "\n"


def parse_runs(p, values: list[str], labels: tuple[str, ...] | None = None) -> dict[str, list[Path]]:
    """`--run LABEL=DIR[,DIR...]` values -> {label: one path per training seed}; p.error (one line, exit 2) on a
    malformed value, a label outside `labels` (when given) or a path without a checkpoint."""
    from agents.learned import run_checkpoint

    runs = {}
    for r in values:
        label, sep, dirs = r.partition("=")
        paths = [Path(x) for x in dirs.split(",") if x]
        if labels is not None and (not sep or label not in labels or not paths):
            p.error(f"--run {r!r}: write " + " or ".join(f"{x}=DIR[,DIR...]" for x in labels))
        if not sep or not label or not paths:
            p.error(f"--run {r!r}: write LABEL=DIR[,DIR...], e.g. H2RL=runs/h2rl/s1,runs/h2rl/s2")
        missing = [str(x) for x in paths if not run_checkpoint(x).is_file()]
        if missing:
            p.error(f"--run {label}: no checkpoint at {', '.join(missing)}; train it with `python -m agents.train`")
        runs[label] = paths
    return runs


def main(argv=None) -> int:
    from agents.cli import Parser, on_off, output_path, seed
    from agents.heuristics import RULES

    p = Parser(prog="python -m eval.learners", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="env2")
    p.add_argument("--rules", default="paper")
    p.add_argument("--rotation", type=on_off, default=None, metavar="{on,off}", help="default: the rule set's (on)")
    p.add_argument("--classic", nargs="*", default=list(CLASSIC), choices=RULES, help="rule-based rows")
    p.add_argument("--buffer", nargs="*", type=int, default=[], metavar="K", choices=range(1, 6),
                   help="H2RL with buffer control, K waiting slots (1..5), per seed of the H2RL run")
    p.add_argument("--run", action="append", default=[], metavar="LABEL=DIR[,DIR...]",
                   help="one run folder or checkpoint per training seed (repeatable); H2RL and PPO labels get the claims")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--search-episodes", type=int, default=100, help="episodes the offline search runs on (0: none)")
    p.add_argument("--label", default="", help="what distinguishes these runs (network, features), shown in the report")
    p.add_argument("--search-width", type=int, default=16, help="the search's beam width")
    p.add_argument("--search-children", type=int, default=512, help="candidate placements the search builds per box")
    p.add_argument("--out", type=output_path, default=None, help="JSON path (written atomically); a .md beside it")
    p.add_argument("--trace", type=output_path, default=None, metavar="PATH",
                   help="write one JSON line per episode of every learned and classic row: boxes and decisions (r, x, y, z)")
    p.add_argument("--markdown", default="", metavar="JSON", help="render a saved JSON and exit")
    p.add_argument("--compare", nargs=2, default=None, metavar=("A", "B"),
                   help="two saved JSONs of the same episodes: A - B per row label, paired over seeds, and exit")
    a = p.parse_args(argv)
    if a.compare:
        docs = []
        for name, path in zip("AB", a.compare):
            try:
                doc = read_json(path)
            except JsonFileError as e:
                p.error(f"--compare {name} {path}: {e}; pass a JSON that --out wrote")
            if not isinstance(doc, dict) or not isinstance(doc.get("learned"), dict):
                p.error(f"--compare {name} {path}: not an eval.learners JSON (no learned rows); pass one that --out wrote")
            docs.append(doc)
        try:
            print(compare(*docs), end="")
        except ValueError as e:
            p.error(f"--compare: {e}")
        except KeyError as e:
            p.error(f"--compare: a learned row lacks {e}; pass JSONs that --out wrote")
        return 0
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    if a.markdown:
        try:
            doc = read_json(a.markdown)
        except JsonFileError as e:
            p.error(f"--markdown {a.markdown}: {e}; pass a JSON that --out wrote")
        print(markdown(doc, summarise(doc)), end="")
        return 0
    runs = parse_runs(p, a.run)
    if not runs or a.episodes < 1 or a.search_episodes < 0 or a.search_width < 1 or a.search_children < 1:
        p.error("give at least one --run, --episodes >= 1, --search-episodes >= 0, --search-width and "
                "--search-children >= 1")
    from agents.boxes import BoxSetError, load_box_set
    from agents.policy import get_ruleset

    try:
        load_box_set(a.env)
        get_ruleset(a.rules)
    except (BoxSetError, ValueError) as e:
        p.error(str(e))
    if a.buffer and "H2RL" not in runs:
        p.error("--buffer needs an --run H2RL=... (the agent whose critic controls the buffer)")
    import contextlib

    from agents.atomic import JsonLines

    try:
        with (JsonLines(a.trace) if a.trace else contextlib.nullcontext()) as out:
            doc = measure(a.env, a.rules, runs, a.episodes, a.seed, a.search_episodes, a.rotation, a.classic, a.buffer,
                          search_width=a.search_width, search_children=a.search_children,
                          trace=out.write if out is not None else None)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    summary = summarise(doc)
    doc["summary"] = summary
    if a.label:
        doc["label"] = a.label
    md = markdown(doc, summary)
    if a.out:
        from agents.atomic import atomic_json, atomic_write_text

        atomic_json(doc, a.out)
        atomic_write_text(a.out.with_suffix(".md"), md)
    print(md, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
