"""Policies by name.

A policy is a callable ``policy(batch: PackingBatch) -> actions [B, 3]`` that reads the batch's
heightmaps, boxes and masks. ``make_policy`` builds one by name: the rules of agents.heuristics, the
learned agents of agents.learned (``h2rl``, ``ppo``), or a plug-in (agents.plugin). Rule sets live in
agents.rulesets and the episode runner in agents.evaluate; both are re-exported here.
"""
from __future__ import annotations

from agents import heuristics as H
from agents.boxes import BoxSet
from agents.evaluate import EvalResult, Policy, evaluate
from agents.grid import GridRules
from agents.rulesets import RULESETS, HeuristicReading, RuleSet, get_ruleset

RULE_POLICIES = H.RULES
LEARNED_POLICIES = ("h2rl", "ppo")
POLICIES = RULE_POLICIES + LEARNED_POLICIES
__all__ = ["RULE_POLICIES", "LEARNED_POLICIES", "POLICIES", "make_policy", "EvalResult", "Policy", "evaluate",
           "RULESETS", "HeuristicReading", "RuleSet", "get_ruleset"]


def make_policy(name: str, box_set: BoxSet, seed: int = 0, reading: HeuristicReading = HeuristicReading(),
                checkpoint: str | None = None, device: str = "cpu", rules: str = "literal", mask_mode: str = "env",
                feas_threshold: float = 0.5, grid_rules: GridRules | None = None) -> Policy:
    """Build policy ``name`` (one of POLICIES, or ``module.path:factory``: agents.plugin). ``seed`` seeds the
    policy's own randomness; ``grid_rules``: the run's rules, handed to a plug-in's factory."""
    from agents.plugin import is_plugin, load_plugin

    if is_plugin(name):
        if checkpoint is not None or mask_mode != "env":
            raise ValueError(f"--checkpoint and --mask apply to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
        return load_plugin(name, box_set, grid_rules if grid_rules is not None else GridRules(), device)
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}: choose one of {', '.join(POLICIES)}, or module.path:factory")
    if name in LEARNED_POLICIES:
        from agents import learned  # torch nets; imported only when asked for

        return learned.make_learned_policy(name, box_set, checkpoint=checkpoint, device=device, mask_mode=mask_mode,
                                           rules=rules, feas_threshold=feas_threshold)
    if mask_mode != "env":
        raise ValueError(f"--mask {mask_mode} applies to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
    if checkpoint is not None:
        raise ValueError(f"--checkpoint applies to learned policies ({', '.join(LEARNED_POLICIES)}), not {name!r}")
    return H.rule_policy(name, seed, reading)
