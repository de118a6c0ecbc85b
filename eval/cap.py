"""What the rules allow on these box sequences: an offline search (agents.search) beside the online packers.

    python -m eval.cap --env env2 --rules paper --episodes 200 [--width 8 --max-children 128] [--json]

The search sees every future box of an episode and is seeded with every listed online packer's own packing of
it, so on each episode it is at least as good as each of them; the table says on how many episodes it is
strictly better, and the run fails if it is ever worse. It is a yardstick (what a packer that knew the sequence
reaches), not an upper bound.
"""
from __future__ import annotations

import json
import sys
import time

from agents.boxes import BoxSetError, load_box_set
from agents.cli import Parser, on_off, output_path, seed
from agents.policy import RULESETS, get_ruleset, make_policy
from agents.search import oracle_search
from agents.stats import mean_sem


def main(argv=None) -> int:
    p = Parser(prog="python -m eval.cap", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", "--boxes", dest="env", default="env1", help="env1, env2, env2r or a box-set JSON path")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--width", type=int, default=8, help="beam width (partial packings kept per box)")
    p.add_argument("--max-children", type=int, default=128, help="candidate placements built per box")
    p.add_argument("--rules", default="literal", help=f"rule set: {', '.join(RULESETS)}")
    p.add_argument("--rotation", type=on_off, default=None, metavar="{on,off}", help="default: the rule set's (on)")
    p.add_argument("--samples", type=int, default=0, metavar="N",
                   help="also seed the search with the best of N stochastic hm-min rollouts per episode (row 'sampled')")
    p.add_argument("--temperature", type=float, default=1.0,
                   help="spread of those rollouts: weight exp(-extra added volume / (T * box volume)); > 0")
    p.add_argument("--policies", nargs="*", default=["heuristic", "dblf", "hm-min", "h2rl", "ppo"],
                   help="online policies measured on the same episodes")
    p.add_argument("--trace", type=output_path, default=None, metavar="PATH",
                   help="write one JSON line per episode of every online packer: boxes and decisions (r, x, y, z)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", type=output_path, default=None, help="also write the JSON here (atomically; e.g. docs/results/cap_env2-paper.json)")
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    if a.episodes < 1 or a.width < 1 or a.max_children < 1:
        p.error("--episodes, --width and --max-children must be >= 1")
    if a.samples < 0 or not a.temperature > 0:
        p.error("--samples must be >= 0 and --temperature > 0")
    try:
        bs = load_box_set(a.env)
        rs = get_ruleset(a.rules, rotation=a.rotation)
    except (BoxSetError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    pols = {}
    for name in a.policies:
        try:
            pols[name] = make_policy(name, bs, seed=a.seed, reading=rs.reading, rules=a.rules)
        except (ValueError, OSError) as e:  # unknown name, or a learned agent not shipped for this env / rule set
            print(f"error: --policies {name}: {e}; drop it from --policies", file=sys.stderr)
            return 2
    from tqdm import tqdm

    t0 = time.perf_counter()
    with tqdm(total=a.episodes, desc="search", unit="ep", file=sys.stderr, disable=not sys.stderr.isatty()) as bar:
        res = oracle_search(bs, a.episodes, a.seed, rs.rules, a.width, a.max_children, seed_policies=pols,
                            progress=bar.update, samples=a.samples, temperature=a.temperature)
    search_s = time.perf_counter() - t0
    W, L, H = bs.bin_size
    worse = {n: sum(o > s + 1e-12 for o, s in zip(v, res.su)) for n, v in res.seed_su.items()}
    if any(worse.values()):
        print(f"error: the search fell below a seed packer on some episodes ({worse}); this is a bug", file=sys.stderr)
        return 1
    if a.trace:  # the online packers once more, on the same episodes, recording their decisions
        from agents.atomic import JsonLines
        from agents.evaluate import evaluate, tagged

        with JsonLines(a.trace) as tr:
            for n, pol in pols.items():
                r = evaluate(pol, bs, a.episodes, seed=a.seed, rules=rs.rules, trace=tagged(tr.write, policy=n))
                if any(abs(x - y) > 1e-12 for x, y in zip(r.su, res.seed_su[n])):
                    print(f"error: --trace: {n} packed differently when traced; this is a bug", file=sys.stderr)
                    return 1
    better = {n: sum(s > o + 1e-12 for o, s in zip(v, res.su)) for n, v in res.seed_su.items()}
    found = {k: res.source.count(k) for k in sorted(set(res.source))}
    m, se = mean_sem(res.su)

    def row(n):
        v = res.seed_su[n]
        return dict(zip(("mean", "sem"), mean_sem(v)), episodes_search_better=better[n], episodes_search_worse=worse[n],
                    per_episode=v)

    out = {"env": a.env, "rules": a.rules, "rotation": "on" if rs.rules.rotation else "off", "episodes": a.episodes, "seed": a.seed, "width": a.width,
           "max_children": a.max_children, "samples": a.samples, "temperature": a.temperature, "search_wall_s": round(search_s, 1), "best_found_by": found,
           "search": {"mean": m, "sem": se, "boxes_mean": sum(res.boxes) / len(res.boxes), "per_episode": res.su},
           "online": {n: row(n) for n in pols}}
    if a.samples:  # an offline seed (it sees the sequence), apart from the online packers
        out["sampled"] = row("sampled")
    if a.out:
        from agents.atomic import atomic_json

        atomic_json(out, a.out)
    if a.json:
        print(json.dumps(out))
        return 0
    print(f"{a.env}, rules {a.rules}, {a.episodes} episodes, seed {a.seed} (volume SU; search {search_s:.0f} s; "
          f"best packing found by: {found})")
    print("| packer | SU % | episodes where the search is better / worse |")
    print("|---|---:|---:|")
    print(f"| search (oracle, width {a.width}) | {100 * m:.2f} ± {100 * se:.2f} | |")
    rows = dict(out["online"], **({f"sampled (best of {a.samples} hm-min rollouts, offline)": out["sampled"]}
                                  if a.samples else {}))
    for n, r in rows.items():
        print(f"| {n} | {100 * r['mean']:.2f} ± {100 * r['sem']:.2f} | {r['episodes_search_better']} / {r['episodes_search_worse']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
