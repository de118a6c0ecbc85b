"""B packing episodes in one tensor state: the MDP of paper section III-A, without TorchRL.

``PackingBatch`` is the engine under the TorchRL env (``agents.env.PackingEnv``), the evaluators
and the benchmarks. Each slot b holds one episode; ``reset(which)`` starts new episodes in some
slots (partial reset), ``step(actions)`` places the current box of every slot.

Episode ids are handed out in order (0, 1, 2, ...) and box k of episode e is a pure function of
(seed, e, k) (``agents.stream``), so two policies evaluated with the same seed see the same boxes.

Buffer (paper section III-D): with ``buffer=k`` every slot also holds k waiting boxes;
``select(j)`` swaps waiting box j-1 in as the current box (j = 0 keeps it). The placed box is
replaced by the next arrival. An episode ends when an infeasible action is taken, or when no
candidate (current or waiting) has a feasible placement.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from agents.boxes import BoxSet, load_box_set
from agents import grid_kernel
from agents.grid import GridRules, feasibility_mask, footprint_region, footprint_stats_mask
from agents.stream import BoxStream


@dataclass
class StepResult:
    """reward: placed volume in [cells^3] per slot (0 when infeasible); feasible: the action was legal;
    terminated: the episode ended (infeasible action, or nothing fits any more)."""

    reward: torch.Tensor
    feasible: torch.Tensor
    terminated: torch.Tensor
    z: torch.Tensor | None = None  # resting height of each placed box in cells (undefined where not feasible)


# Memory of one step's placement statistics per (rotation, corner): the int8 resting height, the count, the mask and
# the temporaries of the footprint passes (agents.grid), about 16 bytes; over MAX_MASK_BYTES a batch is refused.
BYTES_PER_PLACEMENT = 16
MAX_MASK_BYTES = 4 * 2 ** 30


def check_mask_budget(W: int, L: int, batch_size: int, buffer: int = 0) -> None:
    """ValueError (one line, with the fix) when a batch's placement masks would exceed MAX_MASK_BYTES."""
    need = int(batch_size) * (buffer + 1) * 2 * W * L * BYTES_PER_PLACEMENT
    if need > MAX_MASK_BYTES:
        raise ValueError(f"a {W} x {L}-cell bin with {int(batch_size)} episodes at once needs about "
                         f"{need / 2 ** 30:.1f} GiB for its placement masks, over the {MAX_MASK_BYTES / 2 ** 30:.0f} GiB "
                         f"limit; run fewer episodes at once (--batch, --num-envs) or use a coarser cell")


class PackingBatch:
    def __init__(
        self,
        box_set: BoxSet | str,
        batch_size: int,
        seed: int = 0,
        rules: GridRules = GridRules(),
        device: torch.device | str = "cpu",
        buffer: int = 0,
    ):
        self.box_set = load_box_set(box_set) if isinstance(box_set, str) else box_set
        self.W, self.L, self.H = self.box_set.bin_size
        if self.H > 126:
            raise ValueError(f"bin height {self.H} cells exceeds the grid's limit of 126")
        if buffer < 0:
            raise ValueError(f"buffer must be >= 0, got {buffer}")
        check_mask_budget(self.W, self.L, batch_size, buffer)
        self.B, self.rules, self.k_buffer = int(batch_size), rules, int(buffer)
        self.device = torch.device(device)
        self.stream = BoxStream(self.box_set, seed, self.device)
        B, dev = self.B, self.device
        self.heightmap = torch.zeros(B, self.W, self.L, dtype=torch.long, device=dev)
        self.box = torch.zeros(B, 3, dtype=torch.long, device=dev)
        self.sku = torch.full((B,), -1, dtype=torch.long, device=dev)
        self.waiting = torch.zeros(B, self.k_buffer, 3, dtype=torch.long, device=dev)
        self.waiting_sku = torch.full((B, self.k_buffer), -1, dtype=torch.long, device=dev)
        self.episode = torch.full((B,), -1, dtype=torch.long, device=dev)
        self.arrivals = torch.zeros(B, dtype=torch.long, device=dev)  # boxes drawn so far this episode
        self.placed_volume = torch.zeros(B, dtype=torch.long, device=dev)
        self.n_placed = torch.zeros(B, dtype=torch.long, device=dev)
        self.mask = torch.zeros(B, 2, self.W, self.L, dtype=torch.bool, device=dev)
        self._z = torch.zeros(B, 2, self.W, self.L, dtype=torch.int8, device=dev)  # resting height per placement
        self.next_episode = 0

    # -- helpers -------------------------------------------------------------------------------
    @property
    def bin_volume(self) -> int:
        return self.W * self.L * self.H

    @property
    def resting_z(self) -> torch.Tensor:
        """Resting height of the current box at every placement, int8 [B, 2, W, L] in cells (from the mask pass;
        entries outside the bin are undefined)."""
        return self._z

    @property
    def su(self) -> torch.Tensor:
        """Space utilisation per slot: placed volume / bin volume."""
        return self.placed_volume.double() / self.bin_volume

    def _draw(self, idx: torch.Tensor):
        cells, sku = self.stream.boxes(self.episode[idx], self.arrivals[idx])
        self.arrivals[idx] += 1
        return cells, sku

    def _refresh_mask(self, idx: torch.Tensor) -> torch.Tensor:
        """Recompute the mask (and resting heights) of the current box in slots idx.

        Returns whether each of those slots has a feasible placement for its current box."""
        if idx.numel() == 0:
            return torch.zeros(0, dtype=torch.bool, device=self.device)
        # Most slots (a step's survivors): recompute all of them, which skips the gather/scatter;
        # the others are ended episodes whose mask is cleared or reset right after.
        full = 2 * idx.numel() >= self.B
        h, box = (self.heightmap, self.box) if full else (self.heightmap[idx], self.box[idx])
        if grid_kernel.active(self.device) == "cpp" and self.rules.plain:
            z, _, mask, anyf = grid_kernel.footprint_mask(h, box, self.H, self.rules.support)
        else:
            stats, mask = footprint_stats_mask(h, box, self.H, self.rules)
            z, anyf = stats.z, mask.flatten(1).any(1)
        if full:
            self.mask, self._z = mask, z
            return anyf[idx]
        self.mask[idx], self._z[idx] = mask, z
        return anyf

    def candidate_masks(self, idx: torch.Tensor | None = None) -> torch.Tensor:
        """Masks of every candidate (current + waiting): bool [n, k+1, 2, W, L]."""
        idx = torch.arange(self.B, device=self.device) if idx is None else idx
        n = idx.numel()
        cands = torch.cat([self.box[idx, None], self.waiting[idx]], 1).reshape(-1, 3)
        maps = self.heightmap[idx].repeat_interleave(self.k_buffer + 1, 0)
        return feasibility_mask(maps, cands, self.H, self.rules).reshape(n, self.k_buffer + 1, 2, self.W, self.L)

    def _any_feasible(self, idx: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """Whether slots idx have a feasible placement for any candidate; `current`: for the current box."""
        if self.k_buffer == 0:
            return current
        return self.candidate_masks(idx).flatten(1).any(1)

    # -- MDP -----------------------------------------------------------------------------------
    def reset(self, which: torch.Tensor | None = None) -> torch.Tensor:
        """Start new episodes in the slots where ``which`` (bool [B]) is True (all if None).

        Returns the slot indices that were reset. (Every box of a valid box set fits an empty bin.)"""
        idx = torch.arange(self.B, device=self.device) if which is None else which.nonzero(as_tuple=True)[0]
        n = idx.numel()
        if n == 0:
            return idx
        self.episode[idx] = torch.arange(self.next_episode, self.next_episode + n, device=self.device)
        self.next_episode += n
        self.heightmap[idx] = 0
        self.arrivals[idx] = 0
        self.placed_volume[idx] = 0
        self.n_placed[idx] = 0
        self.box[idx], self.sku[idx] = self._draw(idx)
        for j in range(self.k_buffer):
            self.waiting[idx, j], self.waiting_sku[idx, j] = self._draw(idx)
        self._refresh_mask(idx)
        return idx

    def select(self, slot: torch.Tensor) -> None:
        """Buffer control: make candidate ``slot[b]`` (0 = current, j = waiting j-1) the current box."""
        if self.k_buffer == 0:
            if bool((slot != 0).any()):
                raise ValueError("select() needs a buffer: construct with buffer >= 1")
            return
        swap = (slot > 0).nonzero(as_tuple=True)[0]
        if swap.numel() == 0:
            return
        j = slot[swap] - 1
        cur, cur_sku = self.box[swap].clone(), self.sku[swap].clone()
        self.box[swap], self.sku[swap] = self.waiting[swap, j], self.waiting_sku[swap, j]
        self.waiting[swap, j], self.waiting_sku[swap, j] = cur, cur_sku
        self._refresh_mask(swap)

    def step(self, actions: torch.Tensor) -> StepResult:
        """Place the current box of every slot at actions[b] = (r, x, y).

        Slots whose episode already ended must be reset first; their actions are ignored."""
        B = self.B
        ar = torch.arange(B, device=self.device)
        r, x, y = actions[:, 0].long(), actions[:, 1].long(), actions[:, 2].long()
        inrange = (r >= 0) & (r <= 1) & (x >= 0) & (x < self.W) & (y >= 0) & (y < self.L)
        rc, xc, yc = r.clamp(0, 1), x.clamp(0, self.W - 1), y.clamp(0, self.L - 1)
        feasible = inrange & self.mask[ar, rc, xc, yc]
        z = self._z[ar, rc, xc, yc].long()  # resting z from the mask pass
        top = z + self.box[:, 2]
        rxy = torch.stack([rc, xc, yc], 1)
        if grid_kernel.active(self.device) == "cpp" and self.heightmap.is_contiguous():
            grid_kernel.place_(self.heightmap, self.box, rxy, top, feasible)
        else:
            region = footprint_region(self.box, rxy, self.W, self.L) & feasible[:, None, None]
            self.heightmap = torch.where(region, top[:, None, None], self.heightmap)
        vol = self.box.prod(1)
        reward = torch.where(feasible, vol, torch.zeros_like(vol))
        self.placed_volume += reward
        self.n_placed += feasible.long()
        ok = feasible.nonzero(as_tuple=True)[0]
        terminated = ~feasible
        if ok.numel():
            self.box[ok], self.sku[ok] = self._draw(ok)
            terminated[ok] = ~self._any_feasible(ok, self._refresh_mask(ok))
        ended = terminated.nonzero(as_tuple=True)[0]
        if ended.numel():
            self.mask[ended] = False
        return StepResult(reward, feasible, terminated, z)
