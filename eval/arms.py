"""Compare groups of trained agents ("arms", one agent per training seed) on the grid, with exact and perceived
maps, and in the twin's noise sweep: the across-seed mean with a 95 % bootstrap interval, and each arm's
difference from the first.

    python -m eval.arms --arm "exact maps=RUN1@SWEEP1.json,RUN2@SWEEP2.json,..." --arm "perceived maps=..." \\
        [--boxes env2r] [--episodes 500] [--seed 0] [--perturb default high] --out docs/results/arms_<name>.json

Each member is a checkpoint (a run folder's checkpoint.pt or an exported .pt) and, after ``@``, the JSON of
``python -m eval.real_sim --sweep noise --policy h2rl --checkpoint THAT --json ...`` for it (the checkpoint it
names must be that one). On the grid every agent plays the same --episodes episodes of --seed on --boxes with the
exact maps and with perceived maps of each --perturb model (agents.perturb, errors kept while a cell's level and
class stay). Per-episode SU of every seed goes into the JSON, so the intervals can be recomputed.
Exit status: 0 on success, 2 on bad arguments (one-line error).
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from agents.cli import Parser, output_path, seed
from agents.jsonfile import JsonFileError, read_json


class ArmsError(ValueError):
    """Bad arms: the message names the member and the fix."""


def parse_arm(text: str) -> tuple[str, list[tuple[Path, Path]]]:
    name, sep, members = text.partition("=")
    if not sep or not name or not members:
        raise ArmsError(f"--arm {text!r}: write NAME=CHECKPOINT@SWEEP_JSON[,CHECKPOINT@SWEEP_JSON...]")
    out = []
    for m in members.split(","):
        ck, at, sw = m.partition("@")
        ck = Path(ck)
        ck = ck / "checkpoint.pt" if ck.is_dir() else ck
        if not at:
            raise ArmsError(f"--arm {name}: member {m!r} has no sweep JSON; write CHECKPOINT@SWEEP_JSON")
        if not ck.is_file():
            raise ArmsError(f"--arm {name}: checkpoint {ck} not found")
        if not Path(sw).is_file():
            raise ArmsError(f"--arm {name}: sweep JSON {sw} not found; run python -m eval.real_sim --sweep noise "
                            f"--policy h2rl --checkpoint {ck} --json {sw}")
        out.append((ck, Path(sw)))
    return name, out


def sweep_episodes(path: Path, checkpoint: Path) -> tuple[dict[str, list[float]], dict]:
    """(per noise point the h2rl episodes' executed SU [%], the document) of a sweep JSON that ran `checkpoint`."""
    try:
        doc = read_json(path)
    except JsonFileError as e:
        raise ArmsError(f"sweep JSON {path}: {e}; rerun python -m eval.real_sim --sweep noise --json {path}") from None
    if not isinstance(doc, dict) or "rows" not in doc:
        raise ArmsError(f"sweep JSON {path}: not an eval.real_sim --sweep JSON; pair each checkpoint with its own sweep")
    ran = doc.get("agents", {}).get("h2rl", {}).get("checkpoint")
    if ran is None or Path(ran).resolve() != checkpoint.resolve():
        raise ArmsError(f"{path} ran h2rl from {ran}, not {checkpoint}; pair each checkpoint with its own sweep")
    return {r["point"]: list(r["exec_su_episodes"]) for r in doc["rows"] if r["policy"] == "h2rl"}, doc


def _fractions(runs) -> list[list[float]]:
    """Per-episode SU lists in % as the fractions agents.stats' intervals take."""
    return [[v / 100 for v in s] for s in runs]


def grid_episodes(checkpoint: Path, boxes: str, rules_name: str, episodes: int, seed_: int, perturb: str | None) -> list[float]:
    """Per-episode SU [%] of the h2rl agent in `checkpoint` on the grid under rule set `rules_name` (the sweeps')."""
    from agents.boxes import load_box_set
    from agents.learned import agent_env, load_agent
    from agents.policy import evaluate
    from agents.rulesets import get_ruleset

    bs = load_box_set(boxes)
    agent = load_agent(agent_env(bs), "h2rl", checkpoint=str(checkpoint))
    rules = get_ruleset(rules_name).rules
    policy = agent
    if perturb:
        from agents.perturb import PerceivedPolicy, load_errors

        policy = PerceivedPolicy(agent, load_errors(perturb), rules, seed=seed_)
    return [100.0 * s for s in evaluate(policy, bs, episodes, seed=seed_, rules=rules).su]


def run(args) -> dict:
    from agents.stats import difference_interval, seed_interval

    arms = [parse_arm(a) for a in args.arm]
    if len({n for n, _ in arms}) != len(arms):
        raise ArmsError("--arm names must differ")
    if args.perturb:
        from agents.perturb import load_errors

        for p in args.perturb:
            load_errors(p)
    conditions = ["exact"] + list(args.perturb)
    doc = {"command": "python -m eval.arms " + shlex.join(getattr(args, "argv", [])), "boxes": args.boxes,
           "episodes": args.episodes, "seed": args.seed, "grid_conditions": conditions, "arms": {}}
    sweep_meta = None
    for name, members in arms:
        arm = {"members": [], "grid": {c: [] for c in conditions}, "twin": {}}
        for ck, sw in members:
            per_point, sdoc = sweep_episodes(sw, ck)
            meta = {k: sdoc.get(k) for k in ("boxes", "rules", "seed", "episodes", "frames", "profile", "anchor_mm", "opening")}
            meta["region_mm"] = sdoc.get("region_mm", 0.0)  # sweeps written before the key ran without it
            if sweep_meta is None:
                sweep_meta = {**meta, "command": sdoc.get("command")}
            elif meta != {k: sweep_meta[k] for k in meta}:
                raise ArmsError(f"{sw} ran other settings ({meta}) than the first sweep ({sweep_meta}); rerun it alike")
            arm["members"].append({"checkpoint": str(ck), "sweep": str(sw)})
            for c in conditions:
                arm["grid"][c].append(grid_episodes(ck, args.boxes, meta["rules"], args.episodes, args.seed,
                                                    None if c == "exact" else c))
            for point, su in per_point.items():
                arm["twin"].setdefault(point, []).append(su)
            print(f"{name}: {ck} done", file=sys.stderr)
        arm["grid_ci"] = {c: seed_interval(_fractions(arm["grid"][c])).as_dict() for c in conditions}
        arm["twin_ci"] = {p: seed_interval(_fractions(runs)).as_dict() for p, runs in arm["twin"].items()}
        doc["arms"][name] = arm
    doc["sweep"] = sweep_meta
    first = arms[0][0]
    for name, _ in arms[1:]:
        a, b = doc["arms"][name], doc["arms"][first]
        a["minus_first"] = {
            "grid": {c: difference_interval(_fractions(a["grid"][c]), _fractions(b["grid"][c])).as_dict() for c in conditions},
            "twin": {p: difference_interval(_fractions(a["twin"][p]), _fractions(b["twin"][p])).as_dict()
                     for p in a["twin"] if p in b["twin"]},
        }
    return doc


def format_table(doc: dict) -> str:
    from agents.stats import fmt_interval

    arms = list(doc["arms"])
    first = arms[0]
    points = list(next(iter(doc["arms"].values()))["twin"])
    cols = [f"grid, {c} maps" if c == "exact" else f"grid, perceived ({c})" for c in doc["grid_conditions"]]
    cols += [f"twin, noise {p}" for p in points]
    lines = ["| arm | seeds | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for n in arms:
        a = doc["arms"][n]
        cells = [fmt_interval(a["grid_ci"][c]) for c in doc["grid_conditions"]] + [fmt_interval(a["twin_ci"][p]) for p in points]
        lines.append(f"| {n} | {len(a['members'])} | " + " | ".join(cells) + " |")
        if "minus_first" in a:
            d = a["minus_first"]
            cells = [fmt_interval(d["grid"][c]) for c in doc["grid_conditions"]] + [fmt_interval(d["twin"][p]) for p in points]
            lines.append(f"| {n} minus {first} | | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m eval.arms", description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", action="append", required=True, help="NAME=CHECKPOINT@SWEEP_JSON[,...]; the first is the reference")
    p.add_argument("--boxes", default="env2r", help="box set of the grid episodes (default: %(default)s, the twin's)")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--perturb", nargs="*", default=["default", "high"], help="perception error models for the grid (agents.perturb)")
    p.add_argument("--out", type=output_path, required=True)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from agents.atomic import atomic_json
    from agents.perturb import PerturbError

    try:
        if args.episodes < 1:
            raise ArmsError(f"--episodes must be >= 1, got {args.episodes}")
        for a in args.arm:
            parse_arm(a)
        doc = run(args)
    except (ArmsError, PerturbError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_json(doc, args.out)
    print(format_table(doc))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
