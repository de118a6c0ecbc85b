"""Two main-job JSONs of the same episodes under two cells (e.g. with and without the plan anchor): each policy's
executed SU in both, and the paired difference A - B per episode with its 95 % bootstrap interval.

    python docs/tools/paired_runs.py A.json B.json [--policy h2rl ppo heuristic]

Refuses files whose box set, rules, seed or episode lists differ (a paired difference needs the same episodes).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from agents.stats import paired_difference_interval  # noqa: E402

SAME = ("boxes", "rules", "seed", "max_boxes")


def per_episode(doc: dict, policy: str) -> dict[int, float]:
    return {e["episode"]: e["exec_su"] for e in doc["episodes_detail"][policy]}


def compare(a: dict, b: dict, policies: list[str]) -> list[str]:
    differ = [k for k in SAME if a.get(k) != b.get(k)]
    if differ:
        raise ValueError(f"the files differ in {', '.join(differ)}: pass two runs of the same episodes")
    lines = ["| policy | A exec SU % | B exec SU % | A - B, points [95 % CI] | episodes A better / worse |",
             "|---|---:|---:|---:|---:|"]
    for p in policies:
        if p not in a["episodes_detail"] or p not in b["episodes_detail"]:
            raise ValueError(f"policy {p!r} is not in both files (A: {sorted(a['episodes_detail'])}, "
                             f"B: {sorted(b['episodes_detail'])})")
        ea, eb = per_episode(a, p), per_episode(b, p)
        if sorted(ea) != sorted(eb):
            raise ValueError(f"{p}: the files hold other episodes ({len(ea)} and {len(eb)}); rerun with the same --episodes")
        eps = sorted(ea)
        xa, xb = [ea[e] for e in eps], [eb[e] for e in eps]
        d = paired_difference_interval([xa], [xb])
        better = sum(x > y for x, y in zip(xa, xb))
        worse = sum(x < y for x, y in zip(xa, xb))
        lines.append(f"| {p} | {100 * sum(xa) / len(xa):.2f} | {100 * sum(xb) / len(xb):.2f} | "
                     f"{d.fmt()} | {better} / {worse} |")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python docs/tools/paired_runs.py", description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--policy", nargs="+", default=None, help="default: the policies of A")
    args = p.parse_args(argv)
    for f in (args.a, args.b):
        if not f.is_file():
            p.error(f"{f} not found: pass the --json files of two eval.real_sim runs")
    a, b = (json.loads(f.read_text()) for f in (args.a, args.b))
    try:
        lines = compare(a, b, args.policy or list(a["episodes_detail"]))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"A: {args.a} ({a['command']})\nB: {args.b} ({b['command']})")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
