"""Where the predicted mask loses SU: episodes ended by an infeasible decision the feasibility head let through,
and whether re-ranking the allowed actions by the head's confidence helps.

    python -m eval.mask_errors --run agents/checkpoints/seeds/env2-paper-240k_student_s2 --episodes 300 --seed 10000

Per row: volume SU, how many episodes end on an infeasible decision, why those decisions were infeasible (the box
would stand above the bin's lid, or the footprint lacks the support the rules ask), and how much of the gap to the
env mask those episodes carry. ``rerank w`` picks, among the actions the head allows (P(feasible) > 0.5), the one
with the highest log pi(a) + w * log P(feasible | a); ``predicted mask + lid`` checks the lid by arithmetic
(``mask_mode="predicted-lid"``). Diagnostic: run it on a training eval seed, not the reporting seed.
"""
from __future__ import annotations

import sys

import torch


class Rerank:
    """Greedy over the actions the agent's feasibility head allows (LearnedAgent.predicted_allowed), by
    log pi + w log P(feasible)."""

    def __init__(self, agent, w: float):
        self.agent, self.w = agent, w

    @torch.no_grad()
    def __call__(self, batch):
        from agents.grid import flat_to_rxy

        W, L, _ = self.agent.bin_size
        logits, feas = self.agent.actor(batch.heightmap, batch.box)
        allowed = self.agent.predicted_allowed(batch.box, feas, batch.rules.rotation)
        p = torch.sigmoid(feas.float())
        score = torch.log_softmax(logits.float().masked_fill(~allowed, -1e9), 1) + self.w * torch.log(p.clamp_min(1e-6))
        return flat_to_rxy(score.masked_fill(~allowed, float("-inf")).argmax(1), W, L)


class Causes:
    """A policy wrapper that counts why its infeasible decisions are infeasible: ``lid`` (the footprint's highest cell
    plus the box's height is over the bin's height) or ``support`` (under the lid, the rules' support test fails).
    Slots with no feasible action (episodes already over) are not counted."""

    def __init__(self, policy, bin_height: int):
        self.policy, self.H = policy, bin_height
        self.counts = {"lid": 0, "support": 0}

    def __call__(self, batch):
        from agents.learned import under_lid

        a = self.policy(batch)
        r, x, y = a[:, 0], a[:, 1], a[:, 2]
        b = torch.arange(len(a))
        bad = ~batch.mask[b, r, x, y] & batch.mask.flatten(1).any(1)
        if bad.any():
            W, L = batch.heightmap.shape[1:]
            lid = ~under_lid(batch.heightmap, batch.box, self.H)[b, (r * W + x) * L + y]
            self.counts["lid"] += int((bad & lid).sum())
            self.counts["support"] += int((bad & ~lid).sum())
        return a


def measure(run: str, env: str, rules: str, episodes: int, seed: int, weights=(1.0, 3.0, 10.0)) -> list[dict]:
    from agents.boxes import load_box_set
    from agents.evaluate import evaluate
    from agents.learned import LearnedAgent, agent_env, run_checkpoint
    from agents.policy import get_ruleset
    from agents.checkpoint import load_checkpoint

    bs, rs = load_box_set(env), get_ruleset(rules)
    agent = LearnedAgent(load_checkpoint(run_checkpoint(run), agent_env(bs)))
    rows, base = [], None
    policies = [("env mask", "env", agent), ("predicted mask", "predicted", agent),
                ("predicted mask + lid", "predicted-lid", agent)] + \
               [(f"rerank w={w:g}", "predicted", Rerank(agent, w)) for w in weights]
    for name, mode, pol in policies:
        agent.mask_mode = mode
        recs = []
        causes = Causes(pol, agent.bin_size[2])
        r = evaluate(causes, bs, episodes, seed=seed, rules=rs.rules, trace=recs.append)
        row = {"row": name, "su": sum(r.su) / episodes, "infeasible_ends": sum(x["end"] == "infeasible" for x in recs),
               **{f"infeasible_{k}": v for k, v in causes.counts.items()}}
        if base is None:
            base = r.su
        else:
            gap = [b - v for b, v in zip(base, r.su)]
            row["gap"] = sum(gap) / episodes
            row["gap_in_infeasible_ends"] = sum(g for g, x in zip(gap, recs) if x["end"] == "infeasible") / episodes
        rows.append(row)
    agent.mask_mode = "env"
    return rows


def main(argv=None) -> int:
    from agents.cli import Parser, seed

    p = Parser(prog="python -m eval.mask_errors", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a run folder or checkpoint of a learned agent")
    p.add_argument("--env", default="env2")
    p.add_argument("--rules", default="paper")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--seed", type=seed, default=10_000, help="episodes' seed (default: the training runs' eval seed)")
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    if a.episodes < 1:
        p.error(f"--episodes {a.episodes}: give at least 1")
    from agents.learned import run_checkpoint

    if not run_checkpoint(a.run).is_file():
        p.error(f"--run {a.run}: no checkpoint file or run folder with checkpoint.pt there")
    from agents.checkpoint import CheckpointError

    try:
        rows = measure(a.run, a.env, a.rules, a.episodes, a.seed)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("| row | volume SU % | episodes ended infeasible | of them over the lid / short of support | gap to env mask, "
          "points | of it in those episodes |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        g = f"{100 * r['gap']:.2f} | {100 * r['gap_in_infeasible_ends']:.2f}" if "gap" in r else "— | —"
        print(f"| {r['row']} | {100 * r['su']:.2f} | {r['infeasible_ends']} | {r['infeasible_lid']} / "
              f"{r['infeasible_support']} | {g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
