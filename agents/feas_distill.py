"""Teach a trained actor to keep off infeasible actions without changing its choices: self-distillation with E_inf.

    python -m agents.feas_distill --init agents/checkpoints/env2-paper_student.pt --out runs/distill/env2-paper_s1

The paper blocks infeasible actions by the feasibility head's prediction (section III-C). An actor trained with the
env's mask only (``agents.train --inf-coef 0``) puts probability on infeasible actions freely, since the mask hid
them; with the head deciding instead of the mask, every head error on an action the policy likes ends the episode.
Zhao et al. 2021's E_inf term keeps the unmasked policy off infeasible actions, but as an RL loss from the start it
also changes what the agent learns. This trains the finished actor, supervised, on states of its own episodes:

- **Keep the choices**: KL(old masked policy || new masked policy). The masked policy depends only on the logits
  of feasible actions, so it can stay as it was while ...
- **... the infeasible actions are pushed down**: ``-log`` of the unmasked policy's mass on feasible actions (E_inf
  as a log barrier), plus a hinge that puts the best feasible logit ``margin`` over every infeasible one, so the
  greedy unmasked choice is a feasible one.
- **The head learns where the policy acts**: the feasibility BCE weighted by ``1 + focus * A * pi(a)`` (as
  ``agents.train --feas-focus``).

States come from episodes of a collection seed apart from the evaluation seeds (half greedy, half sampled from the
masked policy); each epoch adds episodes played by the new actor with the head deciding (``predicted-lid``), so the
states its own mistakes lead to are in the data. The output is a checkpoint of the same format (the critic and
the training record unchanged, ``distill`` added), for ``agents.learned export`` and every evaluator.
Progress is one line per epoch; a run (about 15 minutes for an Env-2 agent on one core) is not resumable: rerun it.
"""
from __future__ import annotations

import copy
import sys
import time
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from agents.checkpoint import CheckpointError, load_checkpoint


@dataclass
class Args:
    init: str = ""  # the trained agent (student or ppo checkpoint)
    out: str = ""  # run folder: checkpoint.pt and log.jsonl are written there
    seed: int = 1  # torch seed (minibatch order)
    collect_seed: int = 30_000  # box-stream seed of the collected episodes (evaluation uses 0, 10000, 20000)
    episodes: int = 256  # episodes collected before training (half greedy, half sampled)
    epochs: int = 4  # passes over the data; each adds `replay_episodes` predicted-mask episodes first
    replay_episodes: int = 128
    minibatch: int = 256
    lr: float = 1e-4
    inf_coef: float = 1.0  # weight of -log(unmasked mass on feasible actions)
    margin: float = 2.0  # the best feasible logit over every infeasible one by this much (logits)
    margin_coef: float = 1.0
    feas_coef: float = 0.5
    focus: float = 10.0
    kl_coef: float = 10.0
    threads: int = 1
    eval_episodes: int = 128  # progress check on the collection seed after each epoch (0: none)
    max_states: int = 200_000


@torch.no_grad()
def collect(agent, old_actor, box_set, rules, episodes: int, seed: int, first_episode: int, mode: str,
            generator: torch.Generator) -> dict:
    """States of `episodes` episodes (ids first_episode.. of `seed`): heightmap, box, env mask [n, A] and the old
    actor's logits. mode: greedy | sample (from the old masked policy) | predicted-lid (agent, head deciding)."""
    from agents.engine import PackingBatch
    from agents.grid import flat_to_rxy

    eng = PackingBatch(box_set, episodes, seed=seed, rules=rules)
    eng.next_episode = first_episode
    eng.reset()
    W, L = eng.W, eng.L
    alive = torch.ones(episodes, dtype=torch.bool)
    hm, bx, mk, lg = [], [], [], []
    while alive.any():
        idx = alive.nonzero(as_tuple=True)[0]
        h, b, m = eng.heightmap[idx], eng.box[idx], eng.mask[idx].flatten(1)
        logits = old_actor(h, b)[0]
        hm.append(h.to(torch.uint8)), bx.append(b.to(torch.uint8)), mk.append(m), lg.append(logits.half())
        act = torch.zeros(episodes, 3, dtype=torch.long)
        if mode == "predicted-lid":
            act[idx] = agent.act(h, b, rotation=rules.rotation)
        elif mode == "sample":
            p = torch.softmax(logits.masked_fill(~m, float("-inf")), 1)
            act[idx] = flat_to_rxy(torch.multinomial(p, 1, generator=generator).squeeze(1), W, L)
        else:
            act[idx] = flat_to_rxy(logits.masked_fill(~m, float("-inf")).argmax(1), W, L)
        alive &= ~eng.step(act).terminated
    return {"heightmap": torch.cat(hm), "box": torch.cat(bx), "mask": torch.cat(mk), "old_logits": torch.cat(lg)}


def losses(actor, batch: dict, a: Args) -> dict:
    """The distillation loss terms of one minibatch (module docstring) and two diagnostics."""
    h, b, m = batch["heightmap"].long(), batch["box"].long(), batch["mask"]
    logits, feas = actor(h, b)
    old = batch["old_logits"].float()
    neg = float("-inf")
    lp_old = torch.log_softmax(old.masked_fill(~m, neg), 1)
    lp_new = torch.log_softmax(logits.masked_fill(~m, neg), 1)
    p_old = lp_old.exp()
    kl = (p_old * (lp_old - lp_new)).masked_fill(~m, 0.0).sum(1).mean()
    inf = (torch.logsumexp(logits, 1) - torch.logsumexp(logits.masked_fill(~m, neg), 1)).mean()
    best_feas = logits.masked_fill(~m, neg).amax(1)
    worst_inf = logits.masked_fill(m, neg).amax(1)
    has_inf = ~m.all(1)
    hinge = F.relu(worst_inf - best_feas + a.margin).masked_fill(~has_inf, 0.0).mean()
    w = 1.0 + a.focus * m.sum(1, keepdim=True) * p_old
    bce = (w * F.binary_cross_entropy_with_logits(feas, m.float(), reduction="none")).sum() / w.sum()
    loss = a.kl_coef * kl + a.inf_coef * inf + a.margin_coef * hinge + a.feas_coef * bce
    return {"loss": loss, "kl": kl.detach(), "inf_nll": inf.detach(), "hinge": hinge.detach(), "bce": bce.detach(),
            "greedy_infeasible": ((worst_inf > best_feas) & has_inf).float().mean().detach(),
            "choice_kept": (logits.masked_fill(~m, neg).argmax(1) == old.masked_fill(~m, neg).argmax(1)).float().mean().detach()}


def distill(a: Args, progress=print) -> dict:
    from agents.atomic import JsonLines, atomic_save
    from agents.boxes import load_box_set
    from agents.learned import LearnedAgent, build_actor, evaluate_su, training_rules
    from pathlib import Path

    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    gen = torch.Generator().manual_seed(a.seed + 17)
    ck = load_checkpoint(a.init)
    rules = training_rules(ck)
    bs = load_box_set(ck["env"])
    old_actor = build_actor(ck)
    actor = copy.deepcopy(old_actor).train()
    agent = LearnedAgent({**ck, "actor": actor.state_dict()}, mask_mode="predicted-lid")
    opt = torch.optim.Adam(actor.parameters(), lr=a.lr)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    half = a.episodes // 2
    parts = [collect(agent, old_actor, bs, rules, half, a.collect_seed, 0, "greedy", gen),
             collect(agent, old_actor, bs, rules, a.episodes - half, a.collect_seed, half, "sample", gen)]
    next_ep = a.episodes
    history = []
    with JsonLines(out / "log.jsonl") as log:
        for epoch in range(a.epochs):
            agent.actor.load_state_dict(actor.state_dict())
            agent.actor.eval()
            if a.replay_episodes:  # where the head-deciding actor goes now
                parts.append(collect(agent, old_actor, bs, rules, a.replay_episodes, a.collect_seed, next_ep,
                                     "predicted-lid", gen))
                next_ep += a.replay_episodes
            data = {k: torch.cat([p[k] for p in parts])[-a.max_states:] for k in parts[0]}
            n = data["mask"].shape[0]
            perm = torch.randperm(n)
            sums: dict[str, float] = {}
            steps = 0
            actor.train()
            for i in range(0, n, a.minibatch):
                j = perm[i:i + a.minibatch]
                terms = losses(actor, {k: v[j] for k, v in data.items()}, a)
                opt.zero_grad(set_to_none=True)
                terms["loss"].backward()
                opt.step()
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + v.item()
                steps += 1
            row = {"epoch": epoch + 1, "states": n, **{k: v / steps for k, v in sums.items()},
                   "wall_s": round(time.perf_counter() - t0, 1)}
            if a.eval_episodes:
                agent.actor.load_state_dict(actor.state_dict())
                agent.actor.eval()
                for mode in ("env", "predicted-lid"):
                    agent.mask_mode = mode
                    su = evaluate_su(agent, bs, a.eval_episodes, a.collect_seed + 1, rules=rules)
                    row[f"su_{mode}"] = sum(su) / len(su)
                agent.mask_mode = "predicted-lid"
            log.write(row)
            history.append(row)
            progress(" ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    new = {k: v for k, v in ck.items() if k not in ("optim", "rng")}
    new["actor"] = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    new["distill"] = {"args": asdict(a), "history": history, "source": str(a.init)}
    new["wall_s"] = float(ck.get("wall_s") or 0.0) + time.perf_counter() - t0
    atomic_save(new, out / "checkpoint.pt")
    return history[-1] if history else {}


def parse_args(argv=None) -> Args:
    from agents.cli import Parser, output_dir, positive_int, seed

    d = Args()
    p = Parser(prog="python -m agents.feas_distill", description=__doc__.split("\n\n")[0])
    p.add_argument("--init", required=True, help="the trained agent's checkpoint (student or ppo)")
    p.add_argument("--out", type=output_dir, required=True, help="run folder (checkpoint.pt, log.jsonl)")
    p.add_argument("--seed", type=seed, default=d.seed)
    p.add_argument("--collect-seed", type=seed, default=d.collect_seed)
    for name in ("episodes", "epochs", "replay_episodes", "minibatch", "threads", "eval_episodes", "max_states"):
        p.add_argument("--" + name.replace("_", "-"), type=positive_int if name not in ("replay_episodes", "eval_episodes")
                       else int, default=getattr(d, name))
    for name in ("lr", "inf_coef", "margin", "margin_coef", "feas_coef", "focus", "kl_coef"):
        p.add_argument("--" + name.replace("_", "-"), type=float, default=getattr(d, name))
    ns = p.parse_args(argv)
    if ns.replay_episodes < 0 or ns.eval_episodes < 0:
        p.error("--replay-episodes and --eval-episodes must be >= 0")
    if ns.lr <= 0 or min(ns.inf_coef, ns.margin, ns.margin_coef, ns.feas_coef, ns.focus, ns.kl_coef) < 0:
        p.error("--lr must be > 0 and the loss weights and --margin >= 0")
    try:
        ck = load_checkpoint(ns.init)
    except CheckpointError as e:
        p.error(str(e))
    if ck.get("actor") is None:
        p.error(f"--init {ns.init}: a {ck.get('kind')} checkpoint has no actor; pass a student or ppo checkpoint")
    return Args(**{k: v for k, v in vars(ns).items()})


def main(argv=None) -> int:
    a = parse_args(argv)
    try:
        distill(a, progress=lambda s: print(s, file=sys.stderr, flush=True))
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.out}/checkpoint.pt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
