"""twin.torchrl_env: the placement-level twin under TorchRL, alone and in parallel worker processes."""
import functools

import torch
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs

from agents.stream import BoxStream
from twin.torchrl_env import TwinPlacementEnv


def first_feasible(td):
    """The lowest feasible action index (r = 0, nearest the x = 0, y = 0 corner) on the perceived map."""
    td["action"] = td["action_mask"].float().argmax(-1)
    return td


def make(i=0, n=1):
    return TwinPlacementEnv("env2r", seed=4, max_boxes=2, noise="none", first_episode=i, episode_stride=n)


def test_specs_hold():
    env = make()
    check_env_specs(env, seed=4)
    env.close()


def test_parallel_workers_play_their_own_episodes():
    n = 2
    env = ParallelEnv(n, [functools.partial(make, i, n) for i in range(n)], mp_start_method="spawn")
    try:
        r = env.rollout(2, first_feasible, break_when_any_done=False)
    finally:
        env.close()
    assert r.batch_size == torch.Size([n, 2])
    # worker i packs episode i's boxes, in order, under the grid's sequence
    cells, _ = BoxStream(make().env.grid_set, 4).boxes(torch.tensor([0, 0, 1, 1]), torch.tensor([0, 1, 0, 1]))
    assert torch.equal(r["box"], cells.reshape(n, 2, 3))
    assert bool((r["next", "reward"] > 0).all())  # a feasible placement of an empty-ish bin comes to rest
    assert r["next", "truncated"][:, 1].all() and not r["next", "terminated"].any()  # max_boxes = 2
