"""How sharp each agent's policy is on the states its own greedy episodes visit: the masked policy's entropy (nats),
the greedy action's probability and the unmasked policy's mass on infeasible actions, per checkpoint.

    python docs/tools/policy_sharpness.py CKPT [CKPT ...] [--env env2] [--rules literal] [--episodes 64] [--seed 10000]

The default seed is the training runs' own evaluation seed (10,000), not the reporting seed 0.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import torch  # noqa: E402

from agents.cli import Parser, seed  # noqa: E402


@torch.no_grad()
def sharpness(path: str, env: str, rules: str, episodes: int, seed_: int) -> dict:
    """Means over every visited state of the episodes: entropy, greedy probability, infeasible mass."""
    from agents.boxes import load_box_set
    from agents.checkpoint import load_checkpoint
    from agents.learned import LearnedAgent, greedy_states, run_checkpoint
    from agents.policy import get_ruleset

    agent = LearnedAgent(load_checkpoint(run_checkpoint(path)))
    ent = top = inf = 0.0
    states = 0
    for hm, box, mask in greedy_states(agent, load_box_set(env), episodes, seed_, get_ruleset(rules).rules):
        logits, _ = agent.actor(hm, box)
        logp = torch.log_softmax(logits.masked_fill(~agent.allowed(hm, box, mask), float("-inf")), 1)
        p = logp.exp()
        ent += float(-(p * logp.nan_to_num(neginf=0.0)).sum(1).sum())
        top += float(p.max(1).values.sum())
        inf += float((torch.softmax(logits, 1) * (~mask.flatten(1)).float()).sum(1).sum())
        states += len(hm)
    return {"entropy": ent / states, "greedy_p": top / states, "infeasible_mass": inf / states, "states": states}


def main(argv=None) -> int:
    p = Parser(prog="python docs/tools/policy_sharpness.py", description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--env", default="env2")
    p.add_argument("--rules", default="literal")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=seed, default=10_000)
    a = p.parse_args(argv)
    print("| checkpoint | states | masked entropy (nats) | greedy action's probability | unmasked mass on infeasible |")
    print("|---|---:|---:|---:|---:|")
    for c in a.checkpoints:
        r = sharpness(c, a.env, a.rules, a.episodes, a.seed)
        print(f"| {c} | {r['states']} | {r['entropy']:.3f} | {r['greedy_p']:.3f} | {r['infeasible_mass']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
