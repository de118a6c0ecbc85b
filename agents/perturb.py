"""What perception gets wrong, as a model the grid can draw from: training a packer on perceived heightmaps.

A heightmap error model (``HeightmapErrors``) gives, for each class of cell, the probability that perception
reads it ``d`` levels off (d in -2..2). The class is read from the true map (``cell_classes``):

- ``foot``: a 4-neighbour stands higher (beside a box's side, where a carton a few mm over its slot covers part of
  the cell and stereo shadows hide some of it);
- ``edge``: not a foot, and a 4-neighbour stands lower (the rim of a box top: a box a few mm off its cell
  moves this line);
- ``wall``: neither, on the bin's border;
- ``flat``: the rest (level surfaces: floor and box tops).

The probabilities are measured in the twin by ``python -m eval.perception_errors`` (perceived against true maps of
main-job episodes) and stored with the command that measured them in ``assets/d435i/perception_errors.json``.
Errors are drawn independently per cell, and (``redraw="change"``, the default) kept while the cell's true level
and class stay the same; perception's errors are also correlated over about a cell (docs/main-job.md, 'Noisy
depth'), which this model does not carry.

``PerceivedMapTransform`` is the TorchRL transform that puts the model into the grid env: the policy sees a drawn
perceived map and the action mask computed on it (as in the twin, where the mask comes from the perceived map);
the env steps on the true map, so a decision the truth rejects ends the episode with no reward, and an episode
whose perceived map leaves no placement for the box ends there (the twin's ``no_feasible``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from agents.jsonfile import JsonFileError, read_json

CLASSES = ("flat", "edge", "foot", "wall")
LEVELS = (-2, -1, 0, 1, 2)  # perceived minus true, in grid levels; larger errors are counted at +-2
FORMAT = "boxtwin.perception_errors/1"
DEFAULT_FILE = Path(__file__).resolve().parents[1] / "assets" / "d435i" / "perception_errors.json"


class PerturbError(ValueError):
    """A perception error model that cannot be read: one line naming the key and the fix."""


def cell_classes(heightmaps: torch.Tensor) -> torch.Tensor:
    """int64 [..., W, L]: the index in CLASSES of every cell of the true heightmaps [..., W, L]."""
    h = heightmaps.long()
    up = torch.full_like(h, torch.iinfo(torch.int64).min)
    down = torch.full_like(h, torch.iinfo(torch.int64).max)
    border = torch.zeros(h.shape, dtype=torch.bool, device=h.device)
    for dim in (-2, -1):
        n = h.shape[dim]
        for lo, nlo in ((1, 0), (0, 1)):  # each cell against its neighbour at index - 1, then at index + 1
            nb = h.narrow(dim, nlo, n - 1)
            up.narrow(dim, lo, n - 1).copy_(torch.maximum(up.narrow(dim, lo, n - 1), nb))
            down.narrow(dim, lo, n - 1).copy_(torch.minimum(down.narrow(dim, lo, n - 1), nb))
        border.narrow(dim, 0, 1).fill_(True)
        border.narrow(dim, n - 1, 1).fill_(True)
    foot = up > h
    edge = ~foot & (down < h)
    wall = ~foot & ~edge & border
    cls = torch.zeros_like(h)
    cls[edge], cls[foot], cls[wall] = 1, 2, 3
    return cls


@dataclass(frozen=True)
class HeightmapErrors:
    """probs[c][i]: the probability that a cell of class CLASSES[c] reads LEVELS[i] levels off; each row sums to 1."""

    name: str
    probs: tuple[tuple[float, ...], ...]
    source: str = ""

    def __post_init__(self):
        if len(self.probs) != len(CLASSES) or any(len(r) != len(LEVELS) for r in self.probs):
            raise PerturbError(f"perception error model {self.name!r}: probs must be {len(CLASSES)} rows "
                               f"({', '.join(CLASSES)}) of {len(LEVELS)} values (levels {LEVELS})")
        for c, row in zip(CLASSES, self.probs):
            if any(not 0.0 <= p <= 1.0 for p in row) or abs(sum(row) - 1.0) > 1e-6:
                raise PerturbError(f"perception error model {self.name!r}: class {c!r} must hold probabilities in "
                                   f"[0, 1] that sum to 1, got {list(row)}")

    def wrong(self) -> tuple[float, ...]:
        """Per class, the probability that a cell reads any level off."""
        return tuple(1.0 - row[LEVELS.index(0)] for row in self.probs)

    def offsets(self, classes: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """int64 [..., W, L]: a drawn error (levels) for every cell of the class map `classes` (cell_classes)."""
        cdf = torch.tensor(self.probs, dtype=torch.float32, device=classes.device).cumsum(-1)
        cdf[:, -1] = 1.0
        u = torch.rand(classes.shape, generator=generator, device=classes.device)
        return (u.unsqueeze(-1) >= cdf[classes]).sum(-1).clamp(max=len(LEVELS) - 1) + LEVELS[0]

    def sample(self, heightmaps: torch.Tensor, bin_height: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """A perceived map for every true map [..., W, L] (int64), every cell drawn afresh, levels clipped to
        0..bin_height."""
        return (heightmaps.long() + self.offsets(cell_classes(heightmaps), generator)).clamp(0, bin_height)


REDRAW = ("change", "step")


class PerceivedMaps:
    """Perceived maps of a batch of episodes, call after call. redraw ``change``: a cell keeps its drawn error
    while its true level and class stay as they were (perception misreads the same still scene the same way) and
    is drawn afresh where they change or its episode starts anew; ``step``: every cell afresh at every call."""

    def __init__(self, errors: HeightmapErrors, bin_height: int, redraw: str = "change", seed: int = 0):
        if redraw not in REDRAW:
            raise PerturbError(f"redraw {redraw!r}: use one of {', '.join(REDRAW)}")
        self.errors, self.bin_height, self.redraw = errors, int(bin_height), redraw
        self.generator = torch.Generator().manual_seed(int(seed))
        self._state = None  # (true levels, classes, errors) of the last call

    def __call__(self, heightmaps: torch.Tensor, new_episode: torch.Tensor | None = None) -> torch.Tensor:
        """int64 [B, W, L] perceived maps of the true maps [B, W, L]; new_episode: bool [B], the episodes that
        started since the last call (None: none; every episode on the first call)."""
        h = heightmaps.long().cpu()
        cls = cell_classes(h)
        err = self.errors.offsets(cls, self.generator)
        if self.redraw == "change" and self._state is not None and self._state[0].shape == h.shape:
            last_h, last_cls, last_err = self._state
            keep = (h == last_h) & (cls == last_cls)
            if new_episode is not None:
                keep &= ~new_episode.cpu().reshape(-1, 1, 1)
            err = torch.where(keep, last_err, err)
        self._state = (h, cls, err)
        return (h + err).clamp(0, self.bin_height).to(heightmaps.device)

    def with_mask(self, heightmaps: torch.Tensor, boxes: torch.Tensor, rules,
                  new_episode: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(perceived maps [B, W, L], the feasibility mask [B, 2, W, L] of boxes [B, 3] on them under `rules`)."""
        from agents.grid import feasibility_mask

        seen = self(heightmaps, new_episode)
        return seen, feasibility_mask(seen, boxes, self.bin_height, rules)


def load_errors(name: str, path: str | Path | None = None) -> HeightmapErrors:
    """The model `name` of `path` (default: assets/d435i/perception_errors.json); a file path as `name` reads its
    only model."""
    p = Path(path) if path is not None else DEFAULT_FILE
    if path is None and Path(name).suffix == ".json":
        p, name = Path(name), ""
    try:
        doc = read_json(p)
    except JsonFileError as e:
        raise PerturbError(f"perception error file {p}: {e}; measure one with python -m eval.perception_errors") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise PerturbError(f"{p}: 'format' must be {FORMAT!r}")
    models = doc.get("models", {})
    if not name:
        if len(models) != 1:
            raise PerturbError(f"{p} holds models {', '.join(models) or 'none'}; name one of them")
        name = next(iter(models))
    if name not in models:
        raise PerturbError(f"unknown perception error model {name!r}; use one of {', '.join(models) or 'none'} "
                           f"(in {p})")
    m = models[name]
    try:
        probs = tuple(tuple(float(v) for v in m["classes"][c]["probs"]) for c in CLASSES)
    except KeyError as e:
        raise PerturbError(f"{p}: model {name!r} lacks {e.args[0]!r} (needs classes {', '.join(CLASSES)}, each with probs)") from None
    return HeightmapErrors(name, probs, m.get("source", {}).get("command", ""))


class PerceivedMapTransform(Transform):
    """The grid env's ``heightmap`` and ``action_mask`` as perception would hand them to the policy: a perceived
    map (PerceivedMaps) and the feasibility mask of the box on it. Episodes whose perceived map has no placement
    for the box are terminated. Only for the grid env's ``actions="all"``."""

    def __init__(self, errors: HeightmapErrors, bin_height: int, rules, seed: int = 0, redraw: str = "change"):
        super().__init__(in_keys=["heightmap", "box"], out_keys=["heightmap", "action_mask"])
        self.maps, self.rules = PerceivedMaps(errors, bin_height, redraw, seed), rules

    def _perceive(self, td: TensorDictBase, new_episode: torch.Tensor | None) -> TensorDictBase:
        hm, box = td.get("heightmap"), td.get("box")
        seen, mask = self.maps.with_mask(hm.reshape(-1, *hm.shape[-2:]), box.reshape(-1, 3), self.rules, new_episode)
        td.set("heightmap", seen.reshape(hm.shape))
        td.set("action_mask", mask.reshape(*hm.shape[:-2], -1))
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        true_mask = tensordict_reset.get("action_mask").clone()
        which = tensordict.get("_reset", None) if tensordict is not None else None
        new = torch.ones(true_mask.shape[:-1], dtype=torch.bool) if which is None else which.reshape(-1)
        self._perceive(tensordict_reset, new.reshape(-1))
        blind = ~tensordict_reset.get("action_mask").any(-1, keepdim=True)
        if bool(blind.any()):  # an episode cannot end before its first step: there the true mask stands in
            tensordict_reset.set("action_mask", torch.where(blind, true_mask, tensordict_reset.get("action_mask")))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        done_before = next_tensordict.get("done").clone()
        self._perceive(next_tensordict, None)
        blind = ~next_tensordict.get("action_mask").any(-1, keepdim=True) & ~done_before
        if bool(blind.any()):
            next_tensordict.set("terminated", next_tensordict.get("terminated") | blind)
            next_tensordict.set("done", next_tensordict.get("done") | blind)
        return next_tensordict


class _Seen:
    """A PackingBatch as perception shows it: the perceived heightmap and its mask; the rest is the batch's."""

    def __init__(self, batch, heightmap: torch.Tensor, mask: torch.Tensor):
        self._batch, self.heightmap, self.mask = batch, heightmap, mask

    def __getattr__(self, name):
        return getattr(self._batch, name)


class PerceivedPolicy:
    """``policy(batch)`` deciding on perceived maps (agents.policy's calling convention): every call hands the
    policy a perceived map of each episode (PerceivedMaps) and the mask of its box on it. An episode whose
    perceived map has no placement for the box gets an out-of-range decision, which ends it with no reward (the
    twin's ``no_feasible``); a decision the true map rejects ends it as any infeasible one does."""

    def __init__(self, policy, errors: HeightmapErrors, rules, seed: int = 0, redraw: str = "change"):
        self.policy, self.errors, self.rules, self.redraw, self.seed = policy, errors, rules, redraw, int(seed)
        self._maps, self._episode = None, None

    def __call__(self, batch) -> torch.Tensor:
        if self._maps is None:
            self._maps = PerceivedMaps(self.errors, batch.H, self.redraw, self.seed)
        ep = batch.episode.clone()
        new = None if self._episode is None else ep != self._episode
        self._episode = ep
        seen, mask = self._maps.with_mask(batch.heightmap, batch.box, self.rules, new)
        act = self.policy(_Seen(batch, seen, mask)).clone()
        blind = ~mask.flatten(1).any(1)
        act[blind, 1] = -1
        return act
