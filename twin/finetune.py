"""Fine-tune a learned packer with PPO inside the twin: agents.train's PPO, collecting from the placement-level twin
(twin.torchrl_env.TwinPlacementEnv in TorchRL's ParallelEnv) instead of the grid.

    python -m twin.finetune --init agents/checkpoints/env2_student.pt --workers 2 --total-steps 4096 \\
        --run-dir runs/finetune/s1 --seed 1 [--boxes env2r] [--noise default] [--profile real] [--anchor MM]
        [--opening on] [--rules literal] [agents.train flags]

The nets take the --init agent's shape (width, hidden, features, arch) unless those flags are given.

The policy sees the perceived heightmap and the mask on it, and is rewarded for the volume that comes to rest in
the bin (normalised by the bin volume, as on the grid). The cell is the main job's by default (eval.real_sim: the
`real` profile, the plan anchor at 0.49 of the catalogue's cell, the 2x2 opening). Worker i of n plays the twin
episodes i, i + n, ... of run seed `--twin-seed` (default 1000 + --seed, apart from the main job's seed 0). The run's greedy evaluations
(--eval-every) are on the grid; judge the result in the twin with
``python -m eval.real_sim --policy ppo --checkpoint RUN/checkpoint.pt``. Checkpoints, --resume and --max-wall-s
are agents.train's.
"""
from __future__ import annotations

import functools
import sys


def env_factory(seed: int, *, box_set: str, workers: int, twin_seed: int, rules: str, noise: str, max_boxes: int,
                profile: str = "ideal", anchor_mm: float = 0.0, opening: bool = False):
    """ParallelEnv of `workers` placement-level twins (batch [workers]; one worker: a SerialEnv in this process);
    `seed` (agents.train's env seed, which moves on with the step a resumed run starts from) offsets the episodes so
    a resumed run does not replay them."""
    from torchrl.envs import ParallelEnv, SerialEnv

    from twin.torchrl_env import TwinPlacementEnv

    first = int(seed) % 1_000_000 * workers
    make = [functools.partial(TwinPlacementEnv, box_set, seed=twin_seed, rules=rules, noise=noise, max_boxes=max_boxes,
                              profile=profile, anchor_mm=anchor_mm, opening=opening, normalize_reward=True,
                              first_episode=first + i, episode_stride=workers) for i in range(workers)]
    if workers == 1:
        return SerialEnv(1, make)
    return ParallelEnv(workers, make, mp_start_method="spawn")


def main(argv=None) -> int:
    from agents import train
    from twin.perception import ANCHOR_SHARE, plan_anchor_mm
    from agents.cli import Parser, positive_int

    argv = list(sys.argv[1:] if argv is None else argv)
    p = Parser(prog="python -m twin.finetune", description=__doc__.split("\n\n")[0])
    p.add_argument("--boxes", default="env2r", help="the twin's box set (the main job's --boxes); --env is the agent's grid")
    p.add_argument("--workers", type=positive_int, default=2, help="twin worker processes (the batch size; 1: in this process)")
    p.add_argument("--twin-seed", type=int, default=None, help="run seed of the twin episodes (default 1000 + --seed)")
    p.add_argument("--noise", default="default", help="D435i depth noise: none, default, high or a noise JSON file")
    p.add_argument("--max-boxes", type=positive_int, default=30)
    p.add_argument("--profile", default="real", help="how imperfect the twin's cell is: ideal, real or a profile JSON file "
                   "(twin.profile; default: %(default)s, the main job's)")
    p.add_argument("--anchor", type=float, default=None, help="plan anchor [mm]: perceived heights this near the plan's "
                   f"level read it; 0 = off (default: {ANCHOR_SHARE:g} of the catalogue's cell, the main job's)")
    p.add_argument("--opening", choices=("on", "off"), default="on", help="2x2 opening of the perceived levels (default: %(default)s)")
    ours, rest = p.parse_known_args(argv)
    defaults = [("--env", "env2"), ("--num-envs", str(ours.workers)), ("--rollout-len", "16"), ("--minibatch", "64"),
                ("--eval-episodes", "64"), ("--eval-every", "4"), ("--ckpt-every", "1")]
    given = {a.split("=")[0] for a in rest if a.startswith("--")}
    extra = [x for k, v in defaults if k not in given for x in (k, v)]
    args = train.parse_args(["ppo", *extra, *rest])
    if args.init and not args.resume:  # the nets take the starting agent's shape unless the flags say otherwise
        from agents.checkpoint import CheckpointError, load_checkpoint

        try:
            nets = load_checkpoint(args.init, args.env)["nets"]
        except CheckpointError as e:
            p.error(f"--init: {e}")
        extra += [x for k, v in train.net_settings(nets).items() if f"--{k}" not in given for x in (f"--{k}", str(v))]
        args = train.parse_args(["ppo", *extra, *rest])
    if args.num_envs != ours.workers:
        p.error(f"--num-envs {args.num_envs}: in the twin it is the number of workers; pass --workers {args.num_envs}")
    if not args.init and not args.resume:
        p.error("--init CHECKPOINT: fine-tuning starts from a trained agent (e.g. agents/checkpoints/env2_student.pt)")
    from twin.profile import ProfileError, load_profile

    try:
        load_profile(ours.profile)  # before any work
    except ProfileError as e:
        p.error(f"--profile: {e}")
    from agents.boxes import BoxSetError, load_box_set

    try:
        cell_mm = load_box_set(ours.boxes).cell_mm
    except BoxSetError as e:
        p.error(f"--boxes: {e}")
    try:
        anchor = plan_anchor_mm(cell_mm, ours.anchor)
    except ValueError as e:
        p.error(f"--anchor {e}")
    twin_seed = 1000 + args.seed if ours.twin_seed is None else ours.twin_seed
    factory = functools.partial(env_factory, box_set=ours.boxes, workers=ours.workers, twin_seed=twin_seed,
                                rules="literal" if args.rules == "default" else args.rules, noise=ours.noise,
                                max_boxes=ours.max_boxes, profile=ours.profile, anchor_mm=anchor,
                                opening=ours.opening == "on")
    train.run_main(args, env_factory=factory)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
