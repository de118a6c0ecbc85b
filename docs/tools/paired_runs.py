"""Two main-job JSONs of the same episodes under two cells (e.g. with and without the plan anchor): each policy's
executed SU in both, and the paired difference A - B per episode with its 95 % bootstrap interval. Two sweep JSONs
(`--sweep ... --json`, e.g. with and without `--region`) are paired point by point.

    python docs/tools/paired_runs.py A.json B.json [--policy h2rl ppo heuristic]

Refuses files whose box set, rules, seed or episode lists differ (a paired difference needs the same episodes).
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from agents.jsonfile import JsonFileError, read_json  # noqa: E402
from agents.stats import paired_difference_interval  # noqa: E402

SAME = ("boxes", "rules", "seed", "max_boxes")


def per_episode(doc: dict, policy: str) -> dict[int, float]:
    return {e["episode"]: e["exec_su"] for e in doc["episodes_detail"][policy]}


def _row(label: str, xa: list[float], xb: list[float]) -> str:
    """One table row; xa, xb: executed SU per episode [0-1], the same episodes in the same order."""
    d = paired_difference_interval([xa], [xb])
    better = sum(x > y for x, y in zip(xa, xb))
    worse = sum(x < y for x, y in zip(xa, xb))
    return (f"| {label} | {100 * sum(xa) / len(xa):.2f} | {100 * sum(xb) / len(xb):.2f} | "
            f"{d.fmt()} | {better} / {worse} |")


def compare_sweeps(a: dict, b: dict, policies: list[str] | None) -> list[str]:
    """Two sweeps of the same kind and episodes, paired per point and policy (the points both hold)."""
    differ = [k for k in (*SAME, "sweep", "episodes") if a.get(k) != b.get(k)]
    if differ:
        raise ValueError(f"the sweeps differ in {', '.join(differ)}: pass two sweeps of the same kind and episodes")
    rows_b = {(r["point"], r["policy"]): r for r in b["rows"]}
    lines = ["| point / policy | A exec SU % | B exec SU % | A - B, points [95 % CI] | episodes A better / worse |",
             "|---|---:|---:|---:|---:|"]
    for r in a["rows"]:
        if policies is not None and r["policy"] not in policies:
            continue
        other = rows_b.get((r["point"], r["policy"]))
        if other is None:
            continue
        xa, xb = r["exec_su_episodes"], other["exec_su_episodes"]
        if len(xa) != len(xb):
            raise ValueError(f"{r['point']} / {r['policy']}: {len(xa)} and {len(xb)} episodes; finish both sweeps first")
        lines.append(_row(f"{r['point']} / {r['policy']}", [x / 100 for x in xa], [x / 100 for x in xb]))
    if len(lines) == 2:
        raise ValueError("the sweeps share no point and policy: pass two sweeps of the same points")
    return lines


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
        lines.append(_row(p, [ea[e] for e in eps], [eb[e] for e in eps]))
    return lines


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python docs/tools/paired_runs.py", description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--policy", nargs="+", default=None, help="default: the policies of A")
    args = p.parse_args(argv)
    docs = []
    for f in (args.a, args.b):
        try:
            docs.append(read_json(f))
        except JsonFileError as e:
            p.error(f"{f}: {e}; pass the --json files of two eval.real_sim runs")
    a, b = docs
    sweeps = ["rows" in d for d in (a, b)]
    if sweeps[0] != sweeps[1]:
        p.error("one file is a sweep and the other a run: pass two runs or two sweeps")
    try:
        if sweeps[0]:
            lines = compare_sweeps(a, b, args.policy)
        else:
            lines = compare(a, b, args.policy or list(a["episodes_detail"]))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"A: {args.a} ({a['command']})\nB: {args.b} ({b['command']})")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
