"""The placement-level twin (twin.envs.PlacementEnv) as a TorchRL environment.

Keys and specs are agents.env.PackingEnv's for one episode (batch size []): ``heightmap`` int64 [W, L]
(perceived), ``box`` int64 [3], ``action_mask`` bool [2*W*L] (on the perceived map), ``su`` float32 [1];
``action`` int64 [] (a = r*W*L + x*L + y); ``reward`` float32 [1]; ``done``, ``terminated``,
``truncated`` bool [1]. Two more observations name what happened: ``placement`` and ``end``, indices
into twin.envs.PLACEMENT_OUTCOMES and ENDS. Run several in worker processes with TorchRL's
``ParallelEnv``, each worker on its own episodes::

    from torchrl.envs import ParallelEnv
    n = 2
    env = ParallelEnv(n, [partial(TwinPlacementEnv, "env2r", first_episode=i, episode_stride=n) for i in range(n)])
"""
from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical
from torchrl.envs import EnvBase

from agents.env import grid_specs
from twin.envs import ENDS, PLACEMENT_OUTCOMES, make_placement_env


class TwinPlacementEnv(EnvBase):
    """One placement-level twin episode at a time; options: twin.envs.PlacementOptions' fields."""

    batch_locked = True

    def __init__(self, box_set="env2r", seed: int = 0, device: str = "cpu", **options):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.env = make_placement_env(box_set, seed, **options)
        sp = grid_specs(self.env.grid_set, (), self.device)
        obs = sp["observation"]
        obs["placement"] = Categorical(len(PLACEMENT_OUTCOMES), shape=(), dtype=torch.int64, device=self.device)
        obs["end"] = Categorical(len(ENDS), shape=(), dtype=torch.int64, device=self.device)
        self.observation_spec, self.action_spec = obs, sp["action"]
        self.reward_spec, self.done_spec = sp["reward"], sp["done"]

    def _obs(self, obs: dict) -> dict:
        t = lambda v, dt: torch.as_tensor(np.asarray(v), dtype=dt, device=self.device)  # noqa: E731
        return {"heightmap": t(obs["heightmap"], torch.int64), "box": t(obs["box"], torch.int64),
                "action_mask": t(obs["action_mask"], torch.bool), "su": t(obs["su"], torch.float32),
                "placement": t(obs["placement"], torch.int64), "end": t(obs["end"], torch.int64)}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        ts = self.env.reset()
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        return TensorDict({**self._obs(ts.observation), "done": false, "terminated": false.clone(),
                           "truncated": false.clone()}, batch_size=(), device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ts = self.env.step(int(tensordict.get("action")))
        last = ts.last()
        terminated = torch.tensor([last and ts.discount == 0.0], device=self.device)
        truncated = torch.tensor([last and ts.discount != 0.0], device=self.device)
        return TensorDict({**self._obs(ts.observation), "reward": torch.tensor([ts.reward], dtype=torch.float32, device=self.device),
                           "done": terminated | truncated, "terminated": terminated, "truncated": truncated},
                          batch_size=(), device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self.env.seed_episodes(0 if seed is None else int(seed))

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.env.close()
        super().close(raise_if_closed=raise_if_closed)
