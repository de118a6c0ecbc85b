"""H2RL training on the packing grid (paper section III-B, III-C), with TorchRL.

    python -m agents.train teacher --env env1 --total-steps 300000
    python -m agents.train student --env env1 --teacher runs/teacher_env1_s1/checkpoint.pt
    python -m agents.train ppo --env env1            # plain RL: the same PPO, critic from scratch

teacher: a critic V(s) learned by TD(lambda) from rollouts of the noisy heuristic (max shift 3).
student: PPO whose critic starts from the teacher's critic and keeps training (not frozen).
ppo:     the same PPO with a fresh critic.

The actor is ActorNet (policy + feasibility heads); the env's action mask masks the policy during
training, and the feasibility head learns that mask as an auxiliary task (BCE). Reward is the
normalised volume, so an episode's return is its space utilisation (SU).

--learners N trains the same nets in N data-parallel processes (agents.learners: each plays num_envs / N envs,
gradients averaged every minibatch), --threads 1 each.

Outputs under --run-dir: checkpoint.pt (atomic, every --ckpt-every iterations, at the end and on
SIGTERM/SIGINT), logs/<exp>/scalars/*.csv (TorchRL CSVLogger). --resume continues from checkpoint.pt.
Exit status: 0 when the run reached --total-steps or --max-wall-s; 128 + the signal number (143 for SIGTERM,
130 for SIGINT) when a signal stopped it (after the checkpoint is written); 2 on bad input.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import shutil
import signal
import sys
import time
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MaskedCategorical

from agents.atomic import atomic_save
from agents.checkpoint import CKPT_FORMAT, CheckpointError, load_checkpoint
from agents.nets import ActorNet, CriticNet, net_config
from agents.provenance import cpu_flags, git_commit

ALGOS = ("teacher", "student", "ppo")
LR_SCHEDULES = ("constant", "linear")


def scheduled_lr(args: "Args", step: int, start_step: int) -> float:
    """The learning rate for the update after `step` env steps: constant, or linear from args.lr at
    start_step (where this run or --init-continue leg began) to args.lr_end at args.total_steps."""
    if args.lr_schedule == "constant" or args.total_steps <= start_step:
        return args.lr
    left = min(max(1.0 - (step - start_step) / (args.total_steps - start_step), 0.0), 1.0)
    return args.lr_end + (args.lr - args.lr_end) * left


@dataclass
class Args:
    algo: str = "ppo"  # teacher | student | ppo
    env: str = "env1"  # box set: env1 | env2 | env2r | PATH
    rules: str = "default"  # rule set: default (= literal), paper or zhao2021 set the grid and noise; other names are labels
    support: float = 0.9  # minimum support ratio of a placement (paper: 0.9); --rules paper: 0.5
    feasibility: str = "support"  # support test (agents.grid.FEASIBILITY): support | zhao2021; --rules zhao2021 sets it
    rotation: str = "on"  # on | off: whether a box may turn 90 deg about z
    seed: int = 1
    total_steps: int = 2_000_000  # env steps (frames) to train for
    num_envs: int = 128  # batched envs per collector
    rollout_len: int = 16  # steps per env per batch: frames_per_batch = num_envs * rollout_len * num_collectors
    epochs: int = 2  # PPO / TD epochs per batch
    minibatch: int = 512
    lr: float = 1e-3
    lr_schedule: str = "constant"  # constant | linear: from --lr at the run's first step (an --init-continue leg's included) to --lr-end at --total-steps
    lr_end: float = 0.0  # --lr-schedule linear: the learning rate at --total-steps
    gamma: float = 1.0
    lmbda: float = 0.95  # GAE lambda (PPO) and TD(lambda) (teacher)
    clip: float = 0.2
    ent_coef: float = 0.02
    vf_coef: float = 0.5
    feas_coef: float = 0.5
    inf_coef: float = 1.0  # weight of the policy's probability on infeasible actions (Zhao et al. 2021's E_inf)
    feas_focus: float = 0.0  # feasibility BCE weighted by 1 + F * A * pi(a): exact where the policy acts (0: plain BCE)
    max_grad_norm: float = 1.0
    max_shift: int = 3  # teacher: the noisy heuristic's maximum shift in cells
    shift_min: int = 0  # teacher: its minimum shift (--rules paper: 1)
    noise_mode: str = "literal"  # teacher: how a shifted decision is executed (agents.heuristics.NOISE_MODES; paper: inside)
    teacher: str = ""  # student: path to a teacher (or student) checkpoint whose critic initialises ours
    init: str = ""  # ppo / student: a checkpoint whose actor and critic start this run (fine-tuning); fresh optimiser, step 0
    init_continue: bool = False  # with --init: carry on from its step count and the logs/ beside it (same algo, env, rules); the optimiser still starts fresh
    width: int = 32  # conv channels of both nets
    hidden: int = 128  # critic MLP width
    arch: str = "unet"  # actor layout (agents.nets.ARCHS): unet | lite (faster, learns worse: docs/learning.md)
    actions: str = "all"  # action representation (agents.grid.ACTIONS): all feasible placements | contact: those touching a wall or a taller neighbour along x and y
    features: str = "base"  # input planes of both nets (agents.nets.FEATURES): base | placement
    perturb: str = ""  # train (and evaluate) on perceived heightmaps drawn from this perception error model (agents.perturb: a name in assets/d435i/perception_errors.json or a model file); "": the exact maps
    perturb_redraw: str = "change"  # --perturb: change (a cell keeps its drawn error while its true level and class stay) | step (every cell afresh at every step)
    bf16: bool | None = None  # bf16 autocast for the conv trunks (heads stay fp32); default: where the hardware has bf16
    channels_last: bool = True
    threads: int = 0  # torch intra-op threads; 0: one per core
    device: str = "cpu"  # cpu | cuda
    backend: str = "direct"  # TorchRL Collector backend: direct | process | ray
    num_collectors: int = 1  # worker processes (process) or Ray actors (ray)
    learners: int = 1  # data-parallel learner processes (agents.learners): each collects num_envs / N envs and steps on minibatch / N samples, gradients averaged over them
    ray_address: str = "local"  # ray: "local" (a private instance on this machine) or host:port of a running cluster's head
    collector_cpus: float = 1.0  # ray: CPUs each collector actor asks for (fractions allowed), checked before the run
    eval_every: int = 10  # iterations between greedy evaluations (0: never)
    eval_episodes: int = 128
    eval_seed: int = 10_000
    ckpt_every: int = 10  # iterations between checkpoints
    max_wall_s: float = 0.0  # stop (with a checkpoint) once the run has this much training wall time, counting what --resume / --init-continue carry; 0: no limit
    run_dir: str = ""  # default runs/<algo>_<env>_s<seed>
    resume: bool = False
    progress: bool = True


def parse_args(argv=None) -> Args:
    from agents import cli

    p = cli.Parser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    p.add_argument("algo", choices=ALGOS)
    checks = {"seed": cli.seed, "eval_seed": cli.seed, "device": cli.device, "run_dir": _run_dir}
    for f in dataclasses.fields(Args):
        if f.name == "algo":
            continue
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool, "bool | None"):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
        else:
            typ = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            p.add_argument(flag, type=checks.get(f.name, typ), default=f.default)
    ns = p.parse_args(argv)
    args = Args(**vars(ns))
    given = {a.split("=")[0] for a in (sys.argv[1:] if argv is None else argv) if a.startswith("--")}
    from agents.rulesets import RULESETS

    if args.rules in RULESETS:  # a named rule set fixes the grid and the noise
        rs = RULESETS[args.rules]
        want = {"support": rs.rules.support, "feasibility": rs.rules.feasibility, "noise_mode": rs.reading.noise_mode,
                "shift_min": rs.reading.shift_min}
        for k, v in want.items():
            if "--" + k.replace("_", "-") in given and getattr(args, k) != v:
                p.error(f"--rules {args.rules} fixes --{k.replace('_', '-')} {v}; drop the flag or use another --rules label")
            setattr(args, k, v)
    from agents.grid import FEASIBILITY
    from agents.heuristics import NOISE_MODES

    if args.feasibility not in FEASIBILITY:
        p.error(f"--feasibility {args.feasibility}: choose one of {', '.join(FEASIBILITY)}")
    if args.rotation not in ("on", "off"):
        p.error(f"--rotation {args.rotation}: choose on or off")
    if args.noise_mode not in NOISE_MODES:
        p.error(f"--noise-mode {args.noise_mode}: choose one of {', '.join(NOISE_MODES)}")
    if args.algo == "student" and not args.teacher:
        p.error("student needs --teacher PATH (a checkpoint written by `python -m agents.train teacher`)")
    if args.algo != "student" and args.teacher:
        p.error(f"--teacher is only for the student, not {args.algo}")
    if args.init and args.algo == "teacher":
        p.error("--init starts a learner (ppo, student) from a checkpoint's actor and critic; a teacher has no actor")
    if args.init and not Path(args.init).is_file():
        p.error(f"--init {args.init}: no such checkpoint file")
    if args.init and args.resume:
        p.error("--init and --resume exclude each other: --resume continues a run, --init starts one")
    if args.init_continue and not args.init:
        p.error("--init-continue carries on from an --init checkpoint's steps; add --init PATH or drop the flag")
    if args.backend not in ("direct", "process", "ray"):
        p.error(f"--backend {args.backend}: use direct, process or ray")
    if args.perturb:
        from agents.perturb import PerturbError, load_errors

        try:
            load_errors(args.perturb)
        except PerturbError as e:
            p.error(f"--perturb: {e}")
        if args.actions != "all":
            p.error(f"--perturb draws perceived maps for --actions all; --actions {args.actions} reads the true map's resting heights")
    from agents.perturb import REDRAW

    if args.perturb_redraw not in REDRAW:
        p.error(f"--perturb-redraw {args.perturb_redraw}: choose one of {', '.join(REDRAW)}")
    if args.backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            p.error("--backend ray needs Ray: pip install -e .[ray]")
        if args.device.startswith("cuda"):
            p.error("--backend ray collects on CPU actors here; train with --device cuda on --backend direct")
    if not args.collector_cpus > 0:
        p.error(f"--collector-cpus {args.collector_cpus}: give a positive number of CPUs per actor (fractions allowed)")
    if args.num_collectors < 1:
        p.error(f"--num-collectors {args.num_collectors}: give at least 1")
    stray = sorted(f for f in ("--ray-address", "--collector-cpus") if f in given)
    if args.backend != "ray" and stray:
        p.error(f"{' '.join(stray)}: only for --backend ray; add --backend ray or drop the flag")
    from agents.nets import ARCHS, FEATURES

    if args.features not in FEATURES:
        p.error(f"--features {args.features}: choose one of {', '.join(FEATURES)}")
    from agents.grid import ACTIONS

    if args.actions not in ACTIONS:
        p.error(f"--actions {args.actions}: choose one of {', '.join(ACTIONS)}")
    if args.algo == "teacher" and args.actions != "all":
        p.error("--actions narrows a learner's choices; a teacher learns the heuristic's values: drop the flag")
    if args.arch not in ARCHS:
        p.error(f"--arch {args.arch}: choose one of {', '.join(ARCHS)}")
    if args.lr_schedule not in LR_SCHEDULES:
        p.error(f"--lr-schedule {args.lr_schedule}: choose one of {', '.join(LR_SCHEDULES)}")
    if not (args.lr > 0 and 0 <= args.lr_end <= args.lr):
        p.error(f"--lr {args.lr:g} --lr-end {args.lr_end:g}: give 0 < --lr and 0 <= --lr-end <= --lr")
    if "--lr-end" in given and args.lr_schedule == "constant":
        p.error("--lr-end is the end of a schedule; add --lr-schedule linear or drop the flag")
    if args.threads < 0:
        p.error(f"--threads {args.threads}: give a count >= 1, or 0 for one per core")
    if args.learners < 1:
        p.error(f"--learners {args.learners}: give at least 1")
    if args.learners > 1:
        if args.backend != "direct" or args.device != "cpu":
            p.error(f"--learners {args.learners} runs data-parallel processes on the CPU with --backend direct; "
                    f"drop --learners or use --backend direct --device cpu")
        odd = [f"--{k.replace('_', '-')} {getattr(args, k)}" for k in ("num_envs", "minibatch")
               if getattr(args, k) % args.learners]
        if odd:
            p.error(f"{' and '.join(odd)}: not divisible by --learners {args.learners}, which split them evenly")
    args.threads = args.threads or max(1, (os.cpu_count() or 1) // args.learners)
    if args.bf16 is None:
        args.bf16 = args.device.startswith("cuda") or cpu_has_bf16()
    if args.feas_focus < 0:
        p.error(f"--feas-focus {args.feas_focus}: give a weight >= 0 (0: plain BCE)")
    if args.minibatch < 1 or args.num_envs < 1 or args.rollout_len < 1:
        p.error("--minibatch, --num-envs and --rollout-len must be >= 1")
    from agents.boxes import BoxSetError, load_box_set

    try:
        bs = load_box_set(args.env)
    except BoxSetError as e:
        p.error(f"--env: {e}")
    from agents.engine import check_mask_budget

    try:
        check_mask_budget(bs.bin_size[0], bs.bin_size[1], args.num_envs)
    except ValueError as e:
        p.error(f"--env {args.env}: {e}")
    if not args.run_dir:
        args.run_dir = f"runs/{args.algo}_{Path(args.env).stem}_s{args.seed}"
        try:
            _run_dir(args.run_dir)
        except argparse.ArgumentTypeError as e:
            p.error(f"--run-dir: {e}")
    return args


def _run_dir(value: str) -> str:
    """--run-dir: a folder that is or can be made writable; '' = the default under runs/."""
    from agents.cli import output_dir

    return str(output_dir(value)) if value else value


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bf16 in hardware (AVX512-BF16 or AMX); elsewhere bf16 autocast is emulated and slower
    than fp32 (eval.bench_train: `--bf16` against `--no-bf16`)."""
    flags = cpu_flags()
    return any(f in flags for f in ("avx512_bf16", "amx_bf16"))


# ---------------------------------------------------------------- env and policies
def grid_rules(args: Args):
    """The grid rules a run trains under (agents.grid.GridRules)."""
    from agents.grid import GridRules

    return GridRules(support=args.support, feasibility=args.feasibility, rotation=args.rotation == "on")


def make_env(env: str, rules, num_envs: int, seed: int, device: str = "cpu", actions: str = "all", perturb: str = "",
             redraw: str = "change"):
    """The batched grid env with the normalised reward (an episode's return = its SU); rules: agents.grid.GridRules;
    actions: the placements the policy chooses from (agents.grid.ACTIONS); perturb: a perception error model
    (agents.perturb.load_errors) whose perceived maps the policy sees instead of the exact ones ("": none), redrawn
    as `redraw` says (agents.perturb.PerceivedMaps)."""
    from agents.env import PackingEnv

    base = PackingEnv(env, batch_size=num_envs, rules=rules, normalize_reward=True, seed=seed, device=device,
                      actions=actions)
    if not perturb:
        return base
    from torchrl.envs import TransformedEnv

    from agents.perturb import PerceivedMapTransform, load_errors

    return TransformedEnv(base, PerceivedMapTransform(load_errors(perturb), base.H, rules, seed=seed, redraw=redraw))


class HeuristicPolicy(nn.Module):
    """The noisy heuristic as a policy module: (heightmap, box, action_mask) -> flat action."""

    def __init__(self, bin_size, max_shift: int, support, seed: int, shift_min: int = 0, noise_mode: str = "literal"):
        super().__init__()
        self.bin_size, self.max_shift, self.support = tuple(bin_size), max_shift, support
        self.shift_min, self.noise_mode = shift_min, noise_mode
        self.gen = torch.Generator().manual_seed(seed)

    def forward(self, heightmap, box, action_mask):
        from agents.grid import rxy_to_flat
        from agents.heuristics import noisy_heuristic

        W, L, H = self.bin_size
        lead = heightmap.shape[:-2]
        hm, bx = heightmap.reshape(-1, W, L), box.reshape(-1, 3)
        mask = action_mask.reshape(-1, 2, W, L)
        rxy, _ = noisy_heuristic(hm, bx, H, self.gen, self.support, mask=mask, max_shift=self.max_shift,
                                 shift_min=self.shift_min, noise_mode=self.noise_mode)
        return rxy_to_flat(rxy, W, L).reshape(lead)


class PlacementCategorical(MaskedCategorical):
    """MaskedCategorical whose entropy is computed from the softmax probabilities.

    TorchRL's entropy fills masked logits with the dtype's minimum and calls exp() on them; on x86 CPUs exp() of
    arguments under about -87 (where float32 underflows) takes a slow path, an order of magnitude slower than
    softmax on a [512, 1800] batch. Same value and gradient (to 1e-5, tests/agents/test_train.py)."""

    def entropy(self):
        p = self.probs
        return -(p * torch.where(p > 0, self.logits, 0.0)).sum(-1)


def build_actor(actor_net: ActorNet, action_spec):
    from torchrl.modules import ProbabilisticActor

    module = TensorDictModule(actor_net, in_keys=["heightmap", "box"], out_keys=["logits", "feas_logits"])
    return ProbabilisticActor(
        module,
        in_keys={"logits": "logits", "mask": "action_mask"},
        out_keys=["action"],
        distribution_class=PlacementCategorical,
        return_log_prob=True,
        spec=action_spec,
    )


def build_critic(critic_net: CriticNet):
    from torchrl.modules import ValueOperator

    return ValueOperator(critic_net, in_keys=["heightmap", "box"])


def make_nets(args: Args, bin_size):
    actor = ActorNet(bin_size, width=args.width, channels_last=args.channels_last, bf16=args.bf16, features=args.features,
                     arch=args.arch)
    critic = CriticNet(bin_size, width=args.width, hidden=args.hidden, channels_last=args.channels_last, bf16=args.bf16,
                       features=args.features)
    return actor.to(args.device), critic.to(args.device)


# ---------------------------------------------------------------- checkpoints
def _continue_from(init: dict, path: Path, args: Args, run_dir: Path) -> Path | None:
    """Check that an --init-continue checkpoint is the same training (algo, env, rules) and not the run folder itself;
    return the logs/ folder beside it, if there is one."""
    same = {"kind": args.algo, "rules": args.rules}
    diff = {k: init.get(k) for k, v in same.items() if init.get(k) != v}
    if diff:
        raise CheckpointError(f"--init-continue {path} is {diff}, this run {same}: continue only the same training, "
                              f"or drop --init-continue to fine-tune from step 0")
    if path.resolve().parent == run_dir.resolve():
        raise CheckpointError(f"--init-continue {path} is inside --run-dir {run_dir}; use --resume there, or pick another --run-dir")
    logs = path.parent / "logs"
    return logs if logs.is_dir() else None


def truncate_logs(log_dir: Path, step: int):
    """Drop CSV rows logged after `step` (written after the checkpoint a resume starts from).

    Metric names with a slash (``loss/objective``) live in sub-folders of ``scalars/``, so search it recursively.
    """
    for f in Path(log_dir).glob("scalars/**/*.csv"):
        rows = [r for r in f.read_text().splitlines() if r and int(float(r.split(",")[0])) <= step]
        tmp = f.with_name(f.name + ".tmp")
        tmp.write_text("".join(r + "\n" for r in rows))
        os.replace(tmp, f)


# ---------------------------------------------------------------- metrics
class EpisodeTracker:
    """Accumulates returns across batches; a finished episode's return is its SU."""

    def __init__(self):
        self.acc = None

    def __call__(self, data) -> list[float]:
        r = data["next", "reward"].reshape(-1, data.shape[-1])  # [N, T]
        d = data["next", "done"].reshape(-1, data.shape[-1])
        if self.acc is None or self.acc.shape[0] != r.shape[0]:
            self.acc = torch.zeros(r.shape[0])
        out = []
        for t in range(r.shape[1]):
            self.acc += r[:, t].float().cpu()
            fin = d[:, t].cpu()
            out.extend(self.acc[fin].tolist())
            self.acc[fin] = 0.0
        return out


@torch.no_grad()
def evaluate(actor, args: Args, episodes: int, seed: int) -> float:
    """Greedy SU over `episodes` fixed-seed episodes (one per env of a batch), env action mask (with --perturb: the
    perceived maps and their mask, as in training)."""
    from tensordict.nn import InteractionType, set_interaction_type

    env = make_env(args.env, grid_rules(args), episodes, seed, args.device, args.actions, args.perturb, args.perturb_redraw)
    td = env.reset()
    ret = torch.zeros(episodes)
    finished = torch.zeros(episodes, dtype=torch.bool)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        while not finished.all():
            td = actor(td)
            td, td_next = env.step_and_maybe_reset(td)
            r = td["next", "reward"].reshape(-1).float().cpu()
            ret += torch.where(finished, 0.0, r)
            finished |= td["next", "done"].reshape(-1).cpu()
            td = td_next
    env.close()
    return ret.mean().item()


# ---------------------------------------------------------------- the PPO loss with the feasibility head
def make_loss(actor, critic, args: Args):
    from torchrl.objectives import ClipPPOLoss

    class FeasibilityPPOLoss(ClipPPOLoss):
        """ClipPPOLoss + BCE of the actor's feasibility head against the env mask + the policy's probability on
        infeasible actions, from the same forward pass (read with a torch forward hook on the ActorNet, so no
        TorchRL internals are overridden).

        feas_focus F weighs each action's BCE term by 1 + F * A * pi(a) (pi: the policy's softmax, detached; A:
        the action count), so the head is most exact where the policy puts its mass: a wrong "feasible" there
        is what ends an episode under the predicted mask."""

        def __init__(self, *a, feas_focus: float = 0.0, **kw):
            super().__init__(*a, **kw)
            self.feas_focus = float(feas_focus)
            self._out = None
            nets = [m for m in self.actor_network.modules() if isinstance(m, ActorNet)]
            if len(nets) != 1:
                raise RuntimeError(f"the actor holds {len(nets)} ActorNet modules, expected one")
            nets[0].register_forward_hook(self._keep)

        def _keep(self, module, inputs, output):
            self._out = output  # (logits, feas_logits) of the latest actor pass

        def forward(self, tensordict):
            self._out = None
            td_out = super().forward(tensordict)
            if self._out is None:
                raise RuntimeError("the PPO loss did not run the actor; cannot read the feasibility head")
            logits_pi, logits = self._out
            target = tensordict.get("action_mask").to(logits.dtype)
            p = torch.softmax(logits_pi.float(), -1)
            if self.feas_focus > 0:
                w = 1.0 + self.feas_focus * p.shape[-1] * p.detach()
                bce = nn.functional.binary_cross_entropy_with_logits(logits, target, reduction="none")
                td_out.set("loss_feasibility", (w * bce).sum() / w.sum())
            else:
                td_out.set("loss_feasibility", nn.functional.binary_cross_entropy_with_logits(logits, target))
            # E_inf: the unmasked policy's probability on infeasible actions. Driving it to ~0 is what lets the
            # feasibility head's prediction, not the env, block actions at decision time.
            td_out.set("loss_infeasible", (p * (1.0 - target.float())).sum(-1).mean())
            with torch.no_grad():
                pred_inf, true_inf = logits < 0, target < 0.5
                tp = (pred_inf & true_inf).sum()
                td_out.set("feas_precision", tp / pred_inf.sum().clamp_min(1))
                td_out.set("feas_recall", tp / true_inf.sum().clamp_min(1))
            self._out = None
            return td_out

    return FeasibilityPPOLoss(
        actor, critic, clip_epsilon=args.clip, entropy_coeff=args.ent_coef, critic_coeff=args.vf_coef,
        loss_critic_type="smooth_l1", normalize_advantage=True, feas_focus=args.feas_focus,
    )


# the nets of checkpoints written before these fields were stored
NET_DEFAULTS = {"width": 32, "hidden": 128, "features": "base", "arch": "unet"}


def net_settings(nets: dict) -> dict:
    """A checkpoint's net settings (width, hidden, features, arch) from its `nets` record (agents.nets.net_config)."""
    cfg = {**NET_DEFAULTS, **nets["critic"], **nets.get("actor", {})}
    return {k: cfg[k] for k in NET_DEFAULTS}


def _net_flags(nets: dict, args: Args, keys: tuple) -> tuple[dict, str]:
    """A checkpoint's net settings `keys` and the flags that would make this run's nets the same ('' when they are)."""
    cfg = {k: v for k, v in net_settings(nets).items() if k in keys}
    return cfg, ", ".join(f"--{k} {v}" for k, v in cfg.items() if v != getattr(args, k))


# ---------------------------------------------------------------- main loop
def train(args: Args, env_factory=None, group=None) -> dict:
    """Train as `args` says. env_factory: `env_factory(seed) -> EnvBase` with the grid env's keys and specs, batch
    [num_envs], to collect in instead of the grid (twin.finetune passes the placement-level twin); None: the grid.
    group: this process's agents.learners.Learners (--learners > 1); None: one process."""
    from agents.learners import Learners
    from agents.procs import keep_freed_memory

    group = group or Learners.solo()
    keep_freed_memory()  # the loop's tensors reuse the heap instead of faulting in fresh pages (agents.procs)
    torch.set_num_threads(args.threads)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)

    from torchrl.collectors import Collector
    from torchrl.objectives.value import GAE, TDLambdaEstimator
    from torchrl.record.loggers.csv import CSVLogger
    from agents.boxes import load_box_set

    box_set = load_box_set(args.env)
    bin_size = box_set.bin_size
    run_dir = Path(args.run_dir)
    ckpt_path = run_dir / "checkpoint.pt"
    actor_net, critic_net = make_nets(args, bin_size)
    critic = build_critic(critic_net)

    state = {"step": 0, "iteration": 0, "wall_s": 0.0, "eval_su": None, "best_eval_su": None, "stage_s": {},
             "lr_start_step": None}
    resumed = None
    init_logs = None
    if args.resume:
        if not ckpt_path.is_file():
            raise CheckpointError(f"--resume: no checkpoint at {ckpt_path}; start without --resume")
        resumed = load_checkpoint(ckpt_path, args.env)
        if resumed["kind"] != args.algo:
            raise CheckpointError(f"--resume: {ckpt_path} is a {resumed['kind']} run, not {args.algo}; pick another --run-dir")
        critic_net.load_state_dict(resumed["critic"])
        if resumed.get("actor") is not None:
            actor_net.load_state_dict(resumed["actor"])
        state.update({k: resumed[k] for k in state if k in resumed})
    elif args.init:
        init = load_checkpoint(args.init, args.env)
        if init.get("actor") is None:
            raise CheckpointError(f"--init {args.init} is a {init['kind']} checkpoint without an actor; pass a ppo or student one")
        cfg, flags = _net_flags(init["nets"], args, ("width", "hidden", "features", "arch"))
        if flags:
            raise CheckpointError(f"--init {args.init} has nets {cfg}; pass {flags}")
        actor_net.load_state_dict(init["actor"])
        critic_net.load_state_dict(init["critic"])
        if args.init_continue:
            init_logs = _continue_from(init, Path(args.init), args, run_dir)
            state.update({k: init[k] for k in state if k in init})
    elif args.algo == "student":
        teacher = load_checkpoint(args.teacher, args.env)
        t_rules = {"default": "literal"}.get(teacher.get("rules", "default"), teacher.get("rules", "default"))
        if t_rules != {"default": "literal"}.get(args.rules, args.rules):
            raise CheckpointError(f"--teacher {args.teacher} was trained under --rules {t_rules}, this student under "
                                  f"--rules {args.rules}; train a teacher with the same --rules")
        t_rot = teacher.get("args", {}).get("rotation", "on")
        if t_rot != args.rotation:
            raise CheckpointError(f"--teacher {args.teacher} was trained with --rotation {t_rot}, this student with "
                                  f"--rotation {args.rotation}; train a teacher with the same --rotation")
        t_cfg, flags = _net_flags(teacher["nets"], args, ("width", "hidden", "features"))
        if flags:
            ours = {k: getattr(args, k) for k in t_cfg}
            raise CheckpointError(f"--teacher {args.teacher} has a critic with {t_cfg}, this student {ours}; pass {flags}")
        critic_net.load_state_dict(teacher["critic"])  # the student's critic starts as the teacher's; it keeps training
    if resumed is None or state["lr_start_step"] is None:
        state["lr_start_step"] = state["step"]  # a schedule runs over this run (or this --init-continue leg)
    if args.max_wall_s and state["wall_s"] >= args.max_wall_s and state["step"] < args.total_steps:
        came = "--resume" if resumed is not None else "--init-continue"
        raise CheckpointError(f"--max-wall-s {args.max_wall_s:g} is already spent: the run carries {state['wall_s']:.0f} s of "
                              f"training wall time from {came} (the budget counts the whole run); raise --max-wall-s")

    probe_env = make_env(args.env, grid_rules(args), 1, args.seed, "cpu", args.actions)
    action_spec = probe_env.action_spec
    probe_env.close()
    if args.algo == "teacher":
        policy = TensorDictModule(HeuristicPolicy(bin_size, args.max_shift, grid_rules(args),
                                                  args.seed + state["step"] + group.seed_offset(),
                                                  args.shift_min, args.noise_mode),
                                  in_keys=["heightmap", "box", "action_mask"], out_keys=["action"])
        params = list(critic_net.parameters())
        actor = None
    else:
        actor = build_actor(actor_net, action_spec)
        policy = actor
        params = list(actor_net.parameters()) + list(critic_net.parameters())
        loss_module = make_loss(actor, critic, args)
        adv = GAE(gamma=args.gamma, lmbda=args.lmbda, value_network=critic, average_gae=False, deactivate_vmap=True)
    if args.algo == "teacher":
        td_target = TDLambdaEstimator(gamma=args.gamma, lmbda=args.lmbda, value_network=critic, deactivate_vmap=True)
    optim = torch.optim.Adam(params, lr=args.lr, eps=1e-5)
    group.broadcast_(params)  # every learner starts from rank 0's nets
    if resumed is not None:
        optim.load_state_dict(resumed["optim"])
        ranks = [resumed["rng"]["torch"], *resumed["rng"].get("learners", [])]
        if group.rank < len(ranks):
            torch.set_rng_state(ranks[group.rank])
        else:  # resumed with more learners than the run had
            torch.manual_seed(args.seed + group.seed_offset() + state["step"])
    elif not group.main:
        torch.manual_seed(args.seed + group.seed_offset())

    # A resumed run re-seeds its envs past the step it reached, so it does not replay episodes.
    # Each learner plays its share of the envs with seeds of its own.
    env_seed = args.seed + 7919 * state["step"] + group.seed_offset()
    num_envs = args.num_envs // group.world
    minibatch = args.minibatch // group.world
    env_fn = (partial(make_env, args.env, grid_rules(args), num_envs, env_seed, args.device, args.actions, args.perturb,
                      args.perturb_redraw)
              if env_factory is None
              else partial(env_factory, env_seed))
    frames_per_batch = num_envs * args.rollout_len * args.num_collectors
    ckw = dict(frames_per_batch=frames_per_batch, total_frames=-1, device=args.device,
               auto_register_policy_transforms=False)
    if args.algo == "teacher":
        ckw["trust_policy"] = True  # the heuristic has no parameters
    if args.backend == "direct":
        collector = Collector(env_fn(), policy, **ckw)
    else:
        if args.backend == "ray":  # RayCollector forwards per-worker options through collector_kwargs
            from agents import ray_backend

            cluster = ray_backend.connect(args.ray_address, args.num_collectors, args.collector_cpus)
            print(f"agents.train: Ray at {cluster['address']}: {cluster['nodes']} node(s), {cluster['cpus']:g} CPUs; "
                  f"{args.num_collectors} collector actor(s) x {args.collector_cpus:g} CPU", file=sys.stderr)
            inner = {k: ckw.pop(k) for k in ("auto_register_policy_transforms", "trust_policy") if k in ckw}
            ckw["collector_kwargs"] = inner
            ckw["remote_configs"] = ray_backend.remote_options(args.collector_cpus)
            # RayCollector (torchrl 0.14.1) reads total_frames=-1 literally and yields nothing: give it the rest
            ckw["total_frames"] = max(args.total_steps - state["step"], frames_per_batch)
        collector = Collector(env_fn, policy, backend=args.backend, num_collectors=args.num_collectors, sync=True, **ckw)
        collector.set_seed(env_seed)
    if args.backend == "ray" and actor is not None:
        warnings.filterwarnings("ignore", message="RayCollector iteration started before weight synchronization")
        push = ray_backend.WeightPush(collector, policy)  # verified on every actor, instead of the Gloo sync
        push()  # the actors start from the learner's weights (a resumed or --init run's included)
    else:
        push = collector.update_policy_weights_

    exp = "logs"
    logger = None
    if group.main:  # rank 0 keeps the run folder
        if args.init_continue and init_logs is not None and not (run_dir / exp).exists():
            shutil.copytree(init_logs, run_dir / exp)  # the curve goes on from the checkpoint's own logs
        if resumed is not None or args.init_continue:
            truncate_logs(run_dir / exp, state["step"])
        logger = CSVLogger(exp_name=exp, log_dir=str(run_dir))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=1))
    tracker = EpisodeTracker()
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}

    def save():
        """Every learner calls it at the same iteration: the nets are compared across ranks, rank 0 writes."""
        group.check_in_sync(params)
        rngs = group.gather(torch.get_rng_state())
        if not group.main:
            return
        ck = {
            "format": CKPT_FORMAT, "kind": args.algo, "env": Path(args.env).stem if args.env in ("env1", "env2", "env2r") else args.env,
            "rules": args.rules, "bin_size": list(bin_size), "nets": net_config(actor_net if actor else None, critic_net),
            "critic": critic_net.state_dict(), "actor": actor_net.state_dict() if actor is not None else None,
            "optim": optim.state_dict(), "rng": {"torch": rngs[0], **({"learners": rngs[1:]} if len(rngs) > 1 else {})},
            "args": dataclasses.asdict(args),
            "git_commit": git_commit(), "device": args.device, "teacher": args.teacher or None, **state,
        }
        atomic_save(ck, ckpt_path)

    bar = None
    if args.progress and group.main:
        from tqdm import tqdm

        bar = tqdm(total=args.total_steps, initial=state["step"], unit="step", dynamic_ncols=True, desc=args.algo)
    t_last = time.perf_counter()
    it_ckpt = 0
    try:
        if state["step"] >= args.total_steps:
            save()  # nothing left to train (e.g. --total-steps 0 writes the initial nets)
        batches = iter(collector if state["step"] < args.total_steps else ())
        while True:
            t0 = time.perf_counter()
            data = _next_batch(batches, args.backend, save)
            if data is None:
                break
            data = data.to(args.device)
            stage = {"collect": time.perf_counter() - t0}
            n = data.numel() * group.world
            sus = tracker(data)
            metrics = {}
            lr = scheduled_lr(args, state["step"], state["lr_start_step"])
            for pg in optim.param_groups:
                pg["lr"] = lr
            metrics["train/lr"] = lr
            t0 = time.perf_counter()
            if args.algo == "teacher":
                with torch.no_grad():
                    td_target(data)
                stage["advantage"] = time.perf_counter() - t0
                flat = data.reshape(-1)
                for _ in range(args.epochs):
                    for idx in torch.randperm(flat.numel(), device=args.device).split(minibatch):
                        mb = flat[idx]
                        v = critic_net(mb["heightmap"], mb["box"])
                        loss = nn.functional.mse_loss(v, mb["value_target"])
                        optim.zero_grad(set_to_none=True)
                        loss.backward()
                        group.average_grads_(params)
                        nn.utils.clip_grad_norm_(params, args.max_grad_norm)
                        optim.step()
                with torch.no_grad():
                    v = critic_net(flat["heightmap"], flat["box"])
                    tgt = flat["value_target"]
                    metrics["loss/critic"] = nn.functional.mse_loss(v, tgt).item()
                    metrics["critic/explained_variance"] = (1 - (tgt - v).var() / tgt.var().clamp_min(1e-8)).item()
            else:
                with torch.no_grad():
                    adv(data)
                stage["advantage"] = time.perf_counter() - t0
                flat = data.reshape(-1)
                sums = {}
                k = 0
                for _ in range(args.epochs):
                    for idx in torch.randperm(flat.numel(), device=args.device).split(minibatch):
                        out = loss_module(flat[idx])
                        loss = (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                                + args.feas_coef * out["loss_feasibility"] + args.inf_coef * out["loss_infeasible"])
                        optim.zero_grad(set_to_none=True)
                        loss.backward()
                        group.average_grads_(params)
                        nn.utils.clip_grad_norm_(params, args.max_grad_norm)
                        optim.step()
                        for key in ("loss_objective", "loss_critic", "loss_feasibility", "loss_infeasible", "entropy", "kl_approx",
                                    "clip_fraction", "feas_precision", "feas_recall", "explained_variance"):
                            if key in out.keys():
                                sums[key] = sums.get(key, 0.0) + out[key].detach().float().item()
                        k += 1
                names = {"loss_objective": "loss/objective", "loss_critic": "loss/critic", "loss_feasibility": "loss/feasibility",
                         "loss_infeasible": "policy/infeasible_mass",
                         "entropy": "policy/entropy", "kl_approx": "policy/kl", "clip_fraction": "policy/clip_fraction",
                         "feas_precision": "feasibility/precision_infeasible", "feas_recall": "feasibility/recall_infeasible",
                         "explained_variance": "critic/explained_variance"}
                metrics.update({names[key]: val / k for key, val in sums.items()})
                checked = push()
                if args.backend == "ray":
                    metrics["ray/actors_verified"] = checked
            stage["update"] = time.perf_counter() - t0 - stage["advantage"]
            su_sum, su_n = float(sum(sus)), len(sus)
            if group.world > 1:  # the learners' mean of each loss metric, and every learner's finished episodes
                keys = sorted(k for k in metrics if k.startswith(("loss/", "policy/", "feasibility/", "critic/")))
                tot = group.sum([metrics[k] for k in keys] + [su_sum, su_n])
                metrics.update({k: v / group.world for k, v in zip(keys, tot)})
                su_sum, su_n = tot[-2], int(tot[-1])

            now = time.perf_counter()
            dt = now - t_last
            t_last = now
            state["step"] += n
            state["iteration"] += 1
            state["wall_s"] += dt
            it_ckpt += 1
            if su_n:
                metrics["train/su"] = su_sum / su_n
                metrics["train/episodes"] = su_n
            metrics["time/wall_s"] = state["wall_s"]
            metrics["time/steps_per_s"] = n / max(dt, 1e-9)
            for key, val in stage.items():
                state["stage_s"][key] = state["stage_s"].get(key, 0.0) + val
                metrics[f"time/{key}_s"] = val
            if group.main and actor is not None and args.eval_every and state["iteration"] % args.eval_every == 0:
                su = evaluate(actor, args, args.eval_episodes, args.eval_seed)
                state["eval_su"] = su
                state["best_eval_su"] = su if state["best_eval_su"] is None else max(su, state["best_eval_su"])
                metrics["eval/su"] = su
            if logger is not None:
                for key, val in metrics.items():
                    logger.log_scalar(key, val, step=state["step"])
            if bar is not None:
                bar.update(n)
                bar.set_postfix({k.split("/")[-1]: f"{v:.3f}" for k, v in metrics.items() if k in ("train/su", "eval/su", "loss/critic")})
            done = state["step"] >= args.total_steps or (args.max_wall_s and state["wall_s"] >= args.max_wall_s) or stop["flag"]
            if group.world > 1:  # one learner's signal or rank 0's wall budget stops them all at this iteration
                sig, done = group.max([stop.get("signal", 0), float(done)])
                if sig:
                    stop.update(flag=True, signal=int(sig))
            if it_ckpt >= args.ckpt_every or done:
                save()
                if group.world > 1 and logger is not None:
                    logger.log_scalar("learners/verified", group.world, step=state["step"])
                it_ckpt = 0
            if done:
                break
    finally:
        collector.shutdown()
        if args.backend == "ray":
            import ray

            ray.shutdown()  # the driver leaves the cluster; a private local instance ends
        if bar is not None:
            bar.close()
        for s, h in old.items():
            signal.signal(s, h)
    if stop["flag"]:
        state["interrupted_by"] = int(stop["signal"])
    return state


def main(argv=None, env_factory=None):
    """The command line; env_factory: as train()'s (twin.finetune passes the twin)."""
    args = parse_args(argv)
    return run_main(args, env_factory)


def _next_batch(batches, backend: str, save):
    """The next collected batch; with Ray, an actor's failure becomes RayBackendError with its own message,
    after a checkpoint of the iterations done."""
    if backend != "ray":
        return next(batches, None)
    import ray

    from agents.ray_backend import RayBackendError, actor_message

    try:
        return next(batches, None)
    except ray.exceptions.RayError as err:
        save()
        raise RayBackendError(f"collection: a collector actor failed: {actor_message(err)}; "
                              "the checkpoint holds the iterations done, continue with --resume") from None


def run_main(args: Args, env_factory=None):
    from agents.learners import Learners, LearnersError, run_rank
    from agents.ray_backend import RayBackendError

    if args.learners > 1 and env_factory is not None:
        print("error: --learners splits the grid env across processes; train in the twin with --learners 1", file=sys.stderr)
        raise SystemExit(2)
    group = Learners.start(args.learners, run_rank, train, args, env_factory) if args.learners > 1 else None
    failed = True
    try:
        state = train(args, env_factory=env_factory, group=group)
        failed = False
    except (CheckpointError, RayBackendError, LearnersError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    except RuntimeError as e:
        gone = group.failed_ranks() if group is not None else []
        if not gone:
            raise
        print(f"error: learner rank(s) {', '.join(map(str, gone))} failed ({e.__class__.__name__} in rank 0: "
              f"{str(e).splitlines()[0][:200]}); the last checkpoint holds the iterations done, continue with --resume",
              file=sys.stderr)
        raise SystemExit(2)
    finally:
        if group is not None:
            group.close(kill=failed)
    print(json.dumps({"run_dir": args.run_dir, **state}))
    if args.max_wall_s and state["step"] < args.total_steps and "interrupted_by" not in state:
        print(f"agents.train: stopped by --max-wall-s {args.max_wall_s:g} at step {state['step']} of {args.total_steps} "
              f"({state['wall_s']:.0f} s of training wall time in the run); continue with --resume and a larger --max-wall-s",
              file=sys.stderr)
    if "interrupted_by" in state:
        sig = state["interrupted_by"]
        print(f"agents.train: stopped by {signal.Signals(sig).name} at step {state['step']} of {args.total_steps}; "
              f"checkpoint written, continue with --resume", file=sys.stderr)
        raise SystemExit(128 + sig)


if __name__ == "__main__":
    main()
