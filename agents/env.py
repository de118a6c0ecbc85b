"""The grid MDP as a batched TorchRL environment.

Observation: ``heightmap`` int64 [B, W, L], ``box`` int64 [B, 3], ``action_mask`` bool [B, 2*W*L],
plus ``su`` float32 [B, 1] (space utilisation so far). Action: ``action`` int64 [B], the flat index
a = r*W*L + x*L + y. Reward float32 [B, 1]: placed volume in cells^3, or volume / bin volume with
``normalize_reward=True``. ``terminated`` marks the MDP's end (infeasible action, or nothing fits);
``truncated`` marks ``max_steps`` (None: never); ``done`` = either.
Resets may be partial (``_reset`` in the input tensordict). Seeding: ``set_seed(s)`` fixes every
episode's box sequence (see ``agents.stream``).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from agents.boxes import BoxSet, load_box_set
from agents.engine import PackingBatch
from agents.grid import ACTIONS, GridRules, flat_to_rxy, restrict_actions


def grid_specs(box_set: BoxSet, batch_shape: tuple = (), device: torch.device | str = "cpu") -> dict:
    """The grid env's specs for a batch shape (``()``: one episode), keyed observation, action, reward, done:
    every env with this env's keys (the twin's TorchRL env too) declares them from here."""
    b, dev = tuple(batch_shape), device
    W, L, H = box_set.bin_size
    mx = torch.tensor(box_set.max_cells(), dtype=torch.long)
    flag = lambda: Categorical(2, shape=b + (1,), dtype=torch.bool, device=dev)  # noqa: E731
    return {
        "observation": Composite(
            heightmap=Bounded(0, H, shape=b + (W, L), dtype=torch.int64, device=dev),
            box=Bounded(torch.ones(b + (3,), dtype=torch.long), mx.expand(b + (3,)).clone(), shape=b + (3,),
                        dtype=torch.int64, device=dev),
            action_mask=Categorical(2, shape=b + (2 * W * L,), dtype=torch.bool, device=dev),
            su=Bounded(0.0, 1.0, shape=b + (1,), dtype=torch.float32, device=dev),
            shape=b,
        ),
        "action": Categorical(2 * W * L, shape=b, dtype=torch.int64, device=dev),
        "reward": Unbounded(shape=b + (1,), dtype=torch.float32, device=dev),
        "done": Composite(done=flag(), terminated=flag(), truncated=flag(), shape=b),
    }


class PackingEnv(EnvBase):
    """B online 3D-BPP episodes in one tensor state (paper section III-A)."""

    batch_locked = True

    def __init__(self, box_set: BoxSet | str = "env1", batch_size: int = 1, rules: GridRules = GridRules(),
                 normalize_reward: bool = False, max_steps: int | None = None, seed: int = 0,
                 device: torch.device | str = "cpu", actions: str = "all"):
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        if actions not in ACTIONS:
            raise ValueError(f"actions {actions!r}: use one of {', '.join(ACTIONS)}")
        self.actions = actions
        self.box_set = load_box_set(box_set) if isinstance(box_set, str) else box_set
        self.rules, self.normalize_reward, self.max_steps = rules, normalize_reward, max_steps
        self.W, self.L, self.H = self.box_set.bin_size
        self.n_actions = 2 * self.W * self.L
        self._seed = int(seed)
        self.engine = PackingBatch(self.box_set, batch_size, seed=self._seed, rules=rules, device=self.device)
        self._steps = torch.zeros(batch_size, dtype=torch.long, device=self.device)
        self._make_specs()

    def _make_specs(self) -> None:
        sp = grid_specs(self.box_set, tuple(self.batch_size), self.device)
        self.observation_spec, self.action_spec = sp["observation"], sp["action"]
        self.reward_spec, self.done_spec = sp["reward"], sp["done"]

    def _obs(self) -> dict:
        e = self.engine
        return {
            "heightmap": e.heightmap.clone(),
            "box": e.box.clone(),
            "action_mask": restrict_actions(e.mask, e.heightmap, e.box, e.resting_z, self.actions).reshape(self.batch_size[0], -1).clone(),
            "su": e.su.float().unsqueeze(-1),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        which = None
        if tensordict is not None and "_reset" in tensordict.keys():
            which = tensordict.get("_reset").reshape(-1).to(self.device)
        idx = self.engine.reset(which)
        self._steps[idx] = 0
        B = self.batch_size[0]
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        return TensorDict({**self._obs(), "done": false, "terminated": false.clone(), "truncated": false.clone()},
                          batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get("action").reshape(-1).to(self.device)
        res = self.engine.step(flat_to_rxy(a, self.W, self.L))
        self._steps += 1
        reward = res.reward.float()
        if self.normalize_reward:
            reward = reward / self.engine.bin_volume
        terminated = res.terminated.unsqueeze(-1)
        if self.max_steps is None:
            truncated = torch.zeros_like(terminated)
        else:
            truncated = (self._steps >= self.max_steps).unsqueeze(-1) & ~terminated
        return TensorDict({**self._obs(), "reward": reward.unsqueeze(-1), "done": terminated | truncated,
                           "terminated": terminated, "truncated": truncated},
                          batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = 0 if seed is None else int(seed)
        self.engine = PackingBatch(self.box_set, self.batch_size[0], seed=self._seed, rules=self.rules, device=self.device)
