"""Which reading of the paper reproduces its heuristic numbers (Table I, Heuristic and Noisy columns)?

    python -m eval.readings [--episodes 1000] [--seed 0] [--top 12]

Sweeps the details the paper leaves open: support ratio, scan order, how the noisy heuristic's
shift is drawn and treated when it lands on an infeasible cell, and the SU definition. Prints the
literal reading first, then the readings ranked by RMS distance to the paper's four numbers.
"""
from __future__ import annotations

import itertools
import math
import sys

from agents.boxes import load_box_set
from agents.grid import GridRules
from agents.policy import HeuristicReading, evaluate, make_policy

PAPER = {"env1": (48.60, 33.20), "env2": (61.97, 33.89)}
SUPPORTS = (0.9, 0.8, 0.75, 0.6, 0.5)
SCANS = ("row", "col")
NOISE = (("literal", 0), ("literal", 1), ("inside", 0), ("inside", 1), ("fallback", 0))
METRICS = ("volume", "compactness")


def sweep(episodes: int, seed: int):
    heur, noisy = {}, {}
    for env in PAPER:
        bs = load_box_set(env)
        for sup, scan in itertools.product(SUPPORTS, SCANS):
            r = evaluate(make_policy("heuristic", bs, reading=HeuristicReading(scan=scan)), bs, episodes, seed, GridRules(sup))
            heur[env, sup, scan] = r
            for mode, smin in NOISE:
                rd = HeuristicReading(scan=scan, noise_mode=mode, shift_min=smin)
                noisy[env, sup, scan, mode, smin] = evaluate(make_policy("noisy-heuristic", bs, seed=seed, reading=rd), bs,
                                                             episodes, seed, GridRules(sup))
    rows = []
    for sup, scan, (mode, smin), metric in itertools.product(SUPPORTS, SCANS, NOISE, METRICS):
        vals, err = [], 0.0
        for env, (ph, pn) in PAPER.items():
            h = 100 * heur[env, sup, scan].metric(metric)[0]
            n = 100 * noisy[env, sup, scan, mode, smin].metric(metric)[0]
            vals += [h, n]
            err += (h - ph) ** 2 + (n - pn) ** 2
        rows.append({"support": sup, "scan": scan, "noise": f"{mode}, shift {smin}-3", "su": metric,
                     "vals": vals, "rms": math.sqrt(err / 4)})
    return rows


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python -m eval.readings", description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--top", type=int, default=12)
    a = p.parse_args(argv)
    if a.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    rows = sweep(a.episodes, a.seed)
    lit = next(r for r in rows if r["support"] == 0.9 and r["scan"] == "row" and r["noise"] == "literal, shift 0-3" and r["su"] == "volume")
    ranked = sorted(rows, key=lambda r: r["rms"])
    print(f"{a.episodes} episodes per cell, seed {a.seed}. Paper: Env-1 48.60 / 33.20, Env-2 61.97 / 33.89 (heuristic / noisy).\n")
    print("| reading | support | scan | noise | SU | Env-1 heur | Env-1 noisy | Env-2 heur | Env-2 noisy | RMS to paper |")
    print("|---|---:|---|---|---|---:|---:|---:|---:|---:|")
    print("| paper | | | | | 48.60 | 33.20 | 61.97 | 33.89 | |")
    for tag, r in [("literal", lit)] + [(f"#{i + 1}", r) for i, r in enumerate(ranked[: a.top])]:
        v = r["vals"]
        print(f"| {tag} | {r['support']} | {r['scan']} | {r['noise']} | {r['su']} | {v[0]:.2f} | {v[1]:.2f} | {v[2]:.2f} | {v[3]:.2f} | {r['rms']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
