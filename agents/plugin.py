"""Packers from outside the project: ``--policy module.path:factory`` wherever ``--policy`` is taken.

The factory is called once per run as ``factory(box_set, rules, device)`` (an ``agents.boxes.BoxSet``, an
``agents.grid.GridRules``, a torch device string) and returns ``act``::

    act(heightmap, box, mask) -> actions
        heightmap  int64 [B, W, L]     top surface per cell, in cells (0 = bin floor)
        box        int64 [B, 3]        the arriving box (w, l, d) in cells
        mask       bool  [B, 2, W, L]  feasible placements (r, x, y) under the run's rules (on the perceived
                                       map in the twin)
        actions    int   [B, 3]        one row (r, x, y) per episode; r = 1 turns the box 90 deg about z

A placement outside the mask ends that episode, as on the grid. The module must be importable (on
``PYTHONPATH`` or in the working directory); it is checked, and ``act`` is probed once on an empty bin,
before any episode runs.
"""
from __future__ import annotations

import importlib

import torch

from agents.boxes import BoxSet
from agents.grid import GridRules


class PluginError(ValueError):
    """A ``module:factory`` that cannot be used; the message names it and what was expected."""


def is_plugin(name: str) -> bool:
    return ":" in str(name)


def load_plugin(spec: str, box_set: BoxSet, rules: GridRules = GridRules(), device: str = "cpu"):
    """A batch policy (``policy(batch: PackingBatch) -> actions [B, 3]``) from ``module.path:factory``."""
    from agents.engine import PackingBatch

    mod_name, _, attr = str(spec).partition(":")
    if not mod_name or not attr or ":" in attr:
        raise PluginError(f"--policy {spec}: expected module.path:factory (one colon), e.g. my_packer:make")
    try:
        mod = importlib.import_module(mod_name)
    except Exception as e:  # noqa: BLE001  (whatever the module raises on import is reported in one line)
        raise PluginError(f"--policy {spec}: cannot import {mod_name!r} ({type(e).__name__}: {e}); "
                          f"put its folder on PYTHONPATH or run from it") from None
    factory = getattr(mod, attr, None)
    if factory is None:
        raise PluginError(f"--policy {spec}: module {mod_name!r} ({getattr(mod, '__file__', '?')}) has no {attr!r}")
    if not callable(factory):
        raise PluginError(f"--policy {spec}: {attr!r} is a {type(factory).__name__}, not a callable factory(box_set, rules, device)")
    try:
        act = factory(box_set, rules, device)
    except Exception as e:  # noqa: BLE001
        raise PluginError(f"--policy {spec}: factory(box_set, rules, device) raised {type(e).__name__}: {e}") from None
    if not callable(act):
        raise PluginError(f"--policy {spec}: the factory returned a {type(act).__name__}; it must return "
                          f"act(heightmap, box, mask) -> actions [B, 3]")

    def policy(b) -> torch.Tensor:
        return torch.as_tensor(act(b.heightmap, b.box, b.mask), dtype=torch.long, device=b.heightmap.device)

    probe = PackingBatch(box_set, 2, seed=0, rules=rules, device=device)
    probe.reset()
    try:
        out = policy(probe)
    except Exception as e:  # noqa: BLE001
        raise PluginError(f"--policy {spec}: act(heightmap, box, mask) failed on an empty bin: {type(e).__name__}: {e}") from None
    if tuple(out.shape) != (2, 3):
        raise PluginError(f"--policy {spec}: act returned shape {tuple(out.shape)} for 2 episodes; expected [B, 3] rows (r, x, y)")
    return policy
