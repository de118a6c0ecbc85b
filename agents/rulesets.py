"""Rule sets: complete readings of the paper (grid rules, the heuristic's reading, the reported SU), by name."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from agents.grid import GridRules


@dataclass(frozen=True)
class HeuristicReading:
    """How the paper's heuristic is read where the text is silent (see agents/heuristics.py)."""

    scan: str = "row"
    noise_mode: str = "literal"
    shift_min: int = 0
    max_shift: int = 3


@dataclass(frozen=True)
class RuleSet:
    """A complete reading of the paper: grid rules, heuristic reading, and which SU is reported.

    su_metric: ``volume`` = placed volume / bin volume (the literal SU); ``compactness`` =
    placed volume / (W * L * final stack height).
    """

    name: str
    rules: GridRules
    reading: HeuristicReading
    su_metric: str = "volume"
    note: str = ""


# "literal" is the paper's text; "paper" is the reading whose heuristic numbers come closest to the
# paper's Table I (python -m eval.readings measures every candidate; see docs/grid.md).
RULESETS = {
    "literal": RuleSet("literal", GridRules(0.9), HeuristicReading(), "volume",
                       "support 0.9, row scan, shift 0-3 executed as is, SU = volume / bin volume"),
    "paper": RuleSet("paper", GridRules(0.5), HeuristicReading(noise_mode="inside", shift_min=1), "compactness",
                     "support 0.5, row scan, shift 1-3 clamped inside the bin, SU = volume / (W*L*stack height)"),
    # Zhao et al. 2021's own test (agents.grid.zhao2021_ok); its corner test rejects most shifted decisions, so the
    # noisy heuristic keeps the unshifted one where the shift is infeasible
    "zhao2021": RuleSet("zhao2021", GridRules(feasibility="zhao2021"), HeuristicReading(noise_mode="fallback", shift_min=1),
                        "volume", "Zhao et al. 2021 corner-and-area support test (envs/bpp0/space.py, Space.check_box), "
                        "SU = volume / bin volume"),
}


def get_ruleset(name: str, rotation: bool | None = None) -> RuleSet:
    """Rule set `name` (one of RULESETS); rotation: override whether r = 1 is allowed (None: the set's own)."""
    if name not in RULESETS:
        raise ValueError(f"unknown rule set {name!r}: choose one of {', '.join(RULESETS)}")
    rs = RULESETS[name]
    if rotation is not None and rotation != rs.rules.rotation:
        rs = dataclasses.replace(rs, rules=dataclasses.replace(rs.rules, rotation=rotation))
    return rs
