"""Trained H2RL / PPO agents as plain callables, loaded from checkpoints written by ``agents.train``.

    agent = load_agent("env1", "h2rl")                 # the shipped agents/checkpoints/env1_student.pt
    actions = agent.act(heightmaps, boxes, mask)        # [B, 3] int64 (r, x, y), greedy
    values = agent.value(heightmaps, boxes)             # [B] critic V(s), used by buffer control

``mask`` is the grid's feasibility mask ([B, 2, W, L] or flat [B, 2*W*L]). With
``mask_mode="predicted"`` the actor's feasibility head blocks actions instead (paper section III-C);
the env's mask is then not used, only the bin's geometry (a footprint must lie inside the bin).
``mask_mode="predicted-lid"`` adds the bin's lid to that geometry: a placement whose box would stand above the bin
(the footprint's highest cell plus the box's height over H) is blocked by arithmetic, the head's prediction
decides the rest (the support rule). docs/learning.md, "The feasibility threshold", says why.

    python -m agents.learned export RUN/checkpoint.pt --out agents/checkpoints/env1_student.pt --command "..."
writes a small checkpoint (no optimiser state) and its JSON card with the SU it measures.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import torch

from agents.nets import ActorNet, CriticNet
from agents.atomic import atomic_save, atomic_write_text
from agents.checkpoint import CheckpointError, load_checkpoint

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
KINDS = {"h2rl": "student", "student": "student", "ppo": "ppo", "teacher": "teacher"}
MASK_MODES = ("env", "predicted", "predicted-lid")

__all__ = ["CheckpointError", "LearnedAgent", "load_agent", "make_learned_policy", "make_critic", "shipped_path",
           "resolve_shipped"]


def shipped_path(env: str, name: str, rules: str = "literal") -> Path:
    """Where the shipped checkpoint of agent `name` (h2rl | ppo | teacher) for `env` lives."""
    if name not in KINDS:
        raise CheckpointError(f"unknown learned agent {name!r}; use one of {sorted(KINDS)}")
    tag = Path(env).stem if rules in ("literal", "default") else f"{Path(env).stem}-{rules}"
    return CHECKPOINT_DIR / f"{tag}_{KINDS[name]}.pt"


def resolve_shipped(env: str, name: str, rules: str = "literal", directory: Path | None = None) -> tuple[Path, bool]:
    """The shipped checkpoint trained under `rules`, else the literal-rules one: (path, borrowed).

    directory: look there instead of agents/checkpoints. Where neither exists, the `rules` path (borrowed False)."""
    def at(r):
        p = shipped_path(env, name, r)
        return Path(directory) / p.name if directory is not None else p

    own = at(rules)
    if own.is_file() or rules in ("literal", "default"):
        return own, False
    literal = at("literal")
    return (literal, True) if literal.is_file() else (own, False)


def under_lid(heightmaps: torch.Tensor, boxes: torch.Tensor, bin_height: int) -> torch.Tensor:
    """Placements whose box stays under the bin's height: bool [B, 2*W*L], the footprint's highest cell plus the
    box's height <= bin_height (all in cells). Footprints past the bin's walls are False."""
    from agents.grid import footprint_stats, within_bin

    return within_bin(footprint_stats(heightmaps, boxes), boxes, bin_height).flatten(1)


def build_actor(ck: dict, device: str | torch.device = "cpu") -> ActorNet:
    """The checkpoint's actor, rebuilt from its net config and weights (eval mode). CheckpointError when the
    checkpoint has none (a teacher) or its weights do not match the config."""
    if ck.get("actor") is None:
        raise CheckpointError(f"{ck.get('kind')} checkpoint has no actor; pass a student or ppo checkpoint")
    try:
        actor = ActorNet(tuple(ck["bin_size"]), **ck["nets"]["actor"]).to(device).eval()
        actor.load_state_dict(ck["actor"])
    except (KeyError, RuntimeError) as e:
        raise CheckpointError(f"checkpoint weights do not match its net config ({type(e).__name__}); retrain or re-export it") from None
    return actor


class LearnedAgent:
    """Actor (may be None for a teacher) and critic rebuilt from a checkpoint dict; inference only."""

    def __init__(self, ck: dict, device: str = "cpu", mask_mode: str = "env", feas_threshold: float = 0.5):
        if mask_mode not in MASK_MODES:
            raise ValueError(f"mask_mode {mask_mode!r}: use one of {MASK_MODES}")
        self.kind, self.env, self.rules = ck["kind"], ck["env"], ck.get("rules", "default")
        self.bin_size = tuple(ck["bin_size"])
        self.mask_mode = mask_mode
        self.feas_threshold = feas_threshold  # predicted mode: actions with P(feasible) <= this are blocked
        self.device = torch.device(device)
        nets = ck["nets"]
        try:
            self.critic = CriticNet(self.bin_size, **nets["critic"]).to(self.device).eval()
            self.critic.load_state_dict(ck["critic"])
        except (KeyError, RuntimeError) as e:
            raise CheckpointError(f"checkpoint weights do not match its net config ({type(e).__name__}); retrain or re-export it") from None
        self.actor = build_actor(ck, self.device) if ck.get("actor") is not None else None
        self.meta = {k: ck.get(k) for k in ("step", "wall_s", "git_commit", "eval_su", "teacher", "args")}
        # The action representation the agent was trained with (agents.grid.ACTIONS): the env mask is narrowed the same way.
        self.actions = (ck.get("args") or {}).get("actions", "all")

    @torch.no_grad()
    def value(self, heightmaps: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        return self.critic(heightmaps.to(self.device), boxes.to(self.device)).squeeze(-1)

    @torch.no_grad()
    def feasibility(self, heightmaps: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """Predicted feasibility probability [B, 2*W*L]."""
        self._need_actor()
        return torch.sigmoid(self.actor(heightmaps.to(self.device), boxes.to(self.device))[1])

    @torch.no_grad()
    def act(self, heightmaps: torch.Tensor, boxes: torch.Tensor, mask: torch.Tensor | None = None,
            rotation: bool = True) -> torch.Tensor:
        """Greedy placement [B, 3] (r, x, y) among the allowed actions; rotation False: r = 0 only (predicted mask)."""
        from agents.grid import flat_to_rxy

        self._need_actor()
        W, L, _ = self.bin_size
        logits, feas = self.actor(heightmaps.to(self.device), boxes.to(self.device))
        if self.mask_mode in ("predicted", "predicted-lid"):
            lid = self.mask_mode == "predicted-lid"
            allowed = self.predicted_allowed(boxes, feas, rotation, heightmaps if lid else None)
        else:
            if mask is None:
                raise ValueError("act() needs the feasibility mask with mask_mode='env'")
            allowed = self.allowed(heightmaps, boxes, mask)
        a = logits.masked_fill(~allowed, float("-inf")).argmax(1)
        return flat_to_rxy(a, W, L)

    def allowed(self, heightmaps: torch.Tensor, boxes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The actions the agent chooses from with the env's mask, bool [B, 2*W*L]: the mask, narrowed as the agent's
        action representation says (``self.actions``, agents.grid.ACTIONS)."""
        W, L, _ = self.bin_size
        allowed = mask.to(self.device).reshape(mask.shape[0], -1)
        if self.actions == "all":
            return allowed
        from agents.grid import footprint_stats, restrict_actions

        hm, bx = heightmaps.to(self.device), boxes.to(self.device)
        return restrict_actions(allowed.reshape(-1, 2, W, L), hm, bx, footprint_stats(hm, bx).z, self.actions).flatten(1)

    def predicted_allowed(self, boxes: torch.Tensor, feas: torch.Tensor, rotation: bool = True,
                          heightmaps: torch.Tensor | None = None) -> torch.Tensor:
        """The actions the feasibility head allows, bool [B, 2*W*L]: P(feasible) > feas_threshold among the placements
        the bin's geometry admits (r = 0 only without rotation). The geometry is the walls (a footprint inside the
        bin), and with ``heightmaps`` the lid too (``under_lid``); the head blocks the rest. Where the head allows
        nothing, every placement the geometry admits (the plain policy)."""
        from agents.grid import inside_bin

        W, L, H = self.bin_size
        boxes = boxes.to(self.device)
        geometry = (inside_bin(boxes, W, L).flatten(1) if heightmaps is None
                    else under_lid(heightmaps.to(self.device), boxes, H))
        if not rotation:
            geometry[:, W * L:] = False
        allowed = (torch.sigmoid(feas) > self.feas_threshold) & geometry
        none = ~allowed.any(1)
        allowed[none] = geometry[none]
        return allowed

    def __call__(self, *a):
        """policy(batch: PackingBatch) as agents.policy expects, or policy(heightmaps, boxes, mask)."""
        if len(a) == 1:
            return self.act(a[0].heightmap, a[0].box, a[0].mask, rotation=a[0].rules.rotation)
        return self.act(*a)

    def _need_actor(self):
        if self.actor is None:
            raise CheckpointError(f"this is a {self.kind} checkpoint (critic only); load a student or ppo checkpoint to act")


def load_agent(env: str, name: str = "h2rl", checkpoint: str | os.PathLike | None = None, device: str = "cpu",
               mask_mode: str = "env", rules: str = "literal", feas_threshold: float = 0.5) -> LearnedAgent:
    """Load agent `name` for `env` from `checkpoint` (default: the one shipped for `rules`, else the literal-rules
    one, with a note); CheckpointError if unusable."""
    if checkpoint:
        path = Path(checkpoint)
    else:
        path, borrowed = resolve_shipped(env, name, rules)
        if borrowed:
            print(f"note: no {name} agent shipped for {env} under rules {rules!r}; the literal-rules agent acts",
                  file=sys.stderr)
    ck = load_checkpoint(path, env)
    want = KINDS.get(name)
    if checkpoint is None and want and ck["kind"] != want:
        raise CheckpointError(f"{path} holds a {ck['kind']} agent, expected {want}; re-export it")
    return LearnedAgent(ck, device, mask_mode, feas_threshold)


def agent_env(box_set) -> str:
    """The env whose agents pack this box set: env1 / env2 by name, else by bin size (env2r packs Env-2 sizes
    in Env-2's bin, so the Env-2 agents act on it), else the box set's own name."""
    name = getattr(box_set, "name", None) or str(box_set)
    if name in ("env1", "env2") or not hasattr(box_set, "bin_size"):
        return name
    return {(20, 20, 20): "env1", (30, 30, 30): "env2"}.get(tuple(box_set.bin_size), name)


def make_learned_policy(name: str, box_set, checkpoint=None, device: str = "cpu", mask_mode: str = "env", rules: str = "literal",
                        feas_threshold: float = 0.5):
    """Policy callable `(heightmaps, boxes, mask) -> actions [B, 3]` for the eval.grid registry."""
    return load_agent(agent_env(box_set), name, checkpoint, device, mask_mode, rules, feas_threshold)


def make_critic(name: str, box_set, checkpoint=None, device: str = "cpu", rules: str = "literal"):
    """Critic callable `(heightmaps, boxes) -> values [B]` (for buffer control)."""
    return load_agent(agent_env(box_set), name, checkpoint, device, "env", rules).value


# ---------------------------------------------------------------- greedy evaluation on the engine
def evaluate_su(agent, box_set, episodes: int, seed: int, rules=None) -> list[float]:
    """SU of episodes 0..episodes-1 under `seed` (agents.evaluate.evaluate, same boxes as every other policy)."""
    from agents.boxes import load_box_set
    from agents.grid import GridRules
    from agents.evaluate import evaluate

    bs = load_box_set(box_set) if isinstance(box_set, str) else box_set
    return evaluate(agent, bs, episodes, seed=seed, rules=rules or GridRules()).su


@torch.no_grad()
def greedy_states(agent: LearnedAgent, env, episodes: int, seed: int, rules=None):
    """Yield (heightmaps, boxes, env mask) of the live episodes at every step of the agent's greedy episodes
    0..episodes-1 of `seed` (env mask), each step before the agent acts."""
    from agents.engine import PackingBatch
    from agents.grid import GridRules

    eng = PackingBatch(env, episodes, seed=seed, rules=rules or GridRules())
    eng.reset()
    alive = torch.ones(episodes, dtype=torch.bool)
    while alive.any():
        idx = alive.nonzero(as_tuple=True)[0]
        yield eng.heightmap[idx], eng.box[idx], eng.mask[idx]
        alive &= ~eng.step(agent.act(eng.heightmap, eng.box, eng.mask)).terminated


@torch.no_grad()
def feasibility_quality(agent: LearnedAgent, env, episodes: int, seed: int, rules=None) -> dict:
    """Precision / recall of the feasibility head on infeasible actions, over states of greedy episodes."""
    tp = pred = true = 0
    for hm, box, mask in greedy_states(agent, env, episodes, seed, rules):
        p_inf = agent.feasibility(hm, box) <= 0.5
        t_inf = ~mask.flatten(1)
        tp += int((p_inf & t_inf).sum())
        pred += int(p_inf.sum())
        true += int(t_inf.sum())
    return {"precision_infeasible": tp / max(pred, 1), "recall_infeasible": tp / max(true, 1)}


def run_checkpoint(path: str | Path) -> Path:
    """The checkpoint a ``--run`` names: ``checkpoint.pt`` in a run folder (or an exported seed folder), else the file."""
    p = Path(path)
    return p / "checkpoint.pt" if p.is_dir() else p


def training_rules(ck: dict):
    """The grid rules a checkpoint's run trained under (its args), which its card's numbers are measured on."""
    from agents.grid import GridRules

    targs = ck.get("args", {})
    return GridRules(support=targs.get("support", 0.9), feasibility=targs.get("feasibility", "support"),
                     rotation=targs.get("rotation", "on") == "on")


# what eval.curves and eval.learners read from a run folder (train/su: the SU of the episodes the run collected)
CURVE_LOGS = ("eval/su.csv", "train/su.csv", "time/wall_s.csv")


def seed_checkpoints(path: str | Path) -> list[Path]:
    """The training seeds a shipped checkpoint was chosen from, as its card (<path>.json, key ``seeds``) lists them
    (paths relative to the repository root, each a checkpoint file or a run folder); [] when the card lists none.
    A listed seed that is missing is an error, not a smaller sample."""
    card = Path(path).with_suffix(".json")
    if not card.is_file():
        return []
    seeds = json.loads(card.read_text()).get("seeds") or []
    root = Path(__file__).resolve().parent.parent
    out = []
    for s in seeds:
        p = Path(s) if Path(s).is_absolute() else root / s
        p = p / "checkpoint.pt" if p.is_dir() else p
        if not p.is_file():
            raise FileNotFoundError(f"{card}: seed checkpoint {s} is missing; restore it or drop it from 'seeds'")
        out.append(p)
    return out


SPOT_EPISODES = 32  # the card's per-episode numbers kept for a quick re-check (tests/agents/test_learned.py)


def spot_check(res) -> dict:
    """The first SPOT_EPISODES episodes' SU and compactness of an evaluation (agents.evaluate.evaluate's result):
    an episode's numbers do not depend on how many episodes run beside it, so these re-check a card in 1/8 of its
    episodes."""
    n = min(SPOT_EPISODES, len(res.su))
    return {"episodes": n, "su": [float(x) for x in res.su[:n]], "compactness": [float(x) for x in res.compactness[:n]]}


def export(src: str, out: str, command: str, episodes: int = 256, seed: int = 20_000, note: str = "",
           logs: bool = False, seeds: list[str] | None = None) -> dict:
    """Strip a run checkpoint to weights + metadata, measure its SU, write <out> and <out>.json atomically.
    seeds: the training seeds' checkpoints this one was chosen from, recorded in the card (seed_checkpoints)."""
    ck = load_checkpoint(src)
    small = {k: v for k, v in ck.items() if k not in ("optim", "rng")}
    for net in ("actor", "critic"):  # fp16 weights halve the shipped size; the card's SU is measured on them
        if small.get(net) is not None:
            small[net] = {k: v.half() if v.is_floating_point() else v for k, v in small[net].items()}
    card = {
        "kind": ck["kind"], "env": ck["env"], "rules": ck.get("rules", "default"), "command": command,
        "git_commit": ck.get("git_commit"), "seed": ck["args"]["seed"], "steps": ck["step"],
        "wall_s": round(ck["wall_s"], 1), "device": ck.get("device", "cpu"), "threads": ck["args"].get("threads"),
        "teacher": ck.get("teacher"), "source": str(src), "note": note,
        "train_eval_su": ck.get("eval_su"), "best_train_eval_su": ck.get("best_eval_su"),
    }
    if seeds:
        card["seeds"] = [str(s) for s in seeds]
    agent = LearnedAgent(small)
    targs = ck.get("args", {})
    rules = training_rules(ck)
    card["support"] = rules.support
    card["grid_feasibility"], card["rotation"] = rules.feasibility, "on" if rules.rotation else "off"
    if agent.actor is not None:
        from agents.boxes import load_box_set
        from agents.evaluate import evaluate
        from agents.stats import mean_sem

        t0 = time.perf_counter()
        bs = load_box_set(ck["env"])
        res = evaluate(agent, bs, episodes, seed=seed, rules=rules)
        m, sem = mean_sem(res.su)
        agent.mask_mode = "predicted"
        su_p = evaluate_su(agent, ck["env"], episodes, seed, rules=rules)
        agent.mask_mode = "env"
        card.update({"su_mean": m, "su_sem": sem, "compactness_mean": sum(res.compactness) / len(res.compactness),
                     "su_predicted_mask": sum(su_p) / len(su_p), "episodes": episodes, "eval_seed": seed,
                     "spot_check": spot_check(res),
                     "feasibility": feasibility_quality(agent, ck["env"], min(episodes, 128), seed, rules=rules)})
        if targs.get("perturb"):  # trained on perceived maps: its SU there too, on the same episodes
            from agents.perturb import PerceivedPolicy, load_errors

            redraw = targs.get("perturb_redraw", "change")
            seen = evaluate(PerceivedPolicy(agent, load_errors(targs["perturb"]), rules, seed=seed, redraw=redraw), bs,
                            episodes, seed=seed, rules=rules)
            card.update({"perturb": targs["perturb"], "perturb_redraw": redraw, "su_mean_perceived": mean_sem(seen.su)[0]})
        card["eval_s"] = round(time.perf_counter() - t0, 1)
    else:  # teacher: its V(s0) against the noisy heuristic's SU on the same episodes
        from agents.boxes import load_box_set
        from agents.engine import PackingBatch
        from agents.evaluate import evaluate
        from agents.heuristics import rule_policy
        from agents.rulesets import HeuristicReading

        bs = load_box_set(ck["env"])
        b = PackingBatch(bs, episodes, seed=seed, rules=rules)
        b.reset()
        v0 = agent.value(b.heightmap, b.box)
        reading = HeuristicReading(max_shift=targs.get("max_shift", 3), shift_min=targs.get("shift_min", 0),
                                   noise_mode=targs.get("noise_mode", "literal"))
        su = evaluate(rule_policy("noisy-heuristic", seed=seed, reading=reading), bs, episodes, seed=seed, rules=rules).su
        card.update({"value_s0_mean": v0.mean().item(), "noisy_heuristic_su_mean": sum(su) / len(su),
                     "episodes": episodes, "eval_seed": seed})
    out = Path(out)
    if logs:  # the curve logs beside the export, so the folder reads as a run folder
        import shutil

        for rel in CURVE_LOGS:
            f = Path(src).parent / "logs" / "scalars" / rel
            if f.is_file():
                (out.parent / "logs" / "scalars" / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(f, out.parent / "logs" / "scalars" / rel)
    atomic_save(small, out)
    atomic_write_text(out.with_suffix(".json"), json.dumps(card, indent=1) + "\n")
    return card


def main(argv=None):
    from agents.cli import Parser

    p = Parser(prog="python -m agents.learned", description="Export a trained checkpoint for shipping.")
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export", help="strip a run checkpoint and write it with a JSON card")
    e.add_argument("src")
    e.add_argument("--out", required=True)
    e.add_argument("--command", required=True, help="the exact training command, recorded in the card")
    e.add_argument("--episodes", type=int, default=256)
    e.add_argument("--seed", type=int, default=20_000)
    e.add_argument("--note", default="", help="how the run actually went (stops, resumes), recorded in the card")
    e.add_argument("--logs", action="store_true", help="copy the run's curve logs (eval/su, train/su, time/wall_s) beside --out")
    e.add_argument("--seeds", nargs="+", default=None, metavar="PATH",
                   help="the training seeds' checkpoints (or run folders) this one was chosen from, recorded in the card; "
                        "eval.tables then reports the learned cells across them")
    a = p.parse_args(argv)
    from agents.procs import keep_freed_memory

    keep_freed_memory()  # nets evaluated batch after batch: keep their freed buffers (agents.procs)
    for sp in a.seeds or []:
        if not (Path(sp).is_file() or (Path(sp) / "checkpoint.pt").is_file()):
            p.error(f"--seeds {sp}: no checkpoint file or run folder with checkpoint.pt there")
    try:
        card = export(a.src, a.out, a.command, a.episodes, a.seed, a.note, a.logs, a.seeds)
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2)
    print(json.dumps(card, indent=1))


if __name__ == "__main__":
    main()
