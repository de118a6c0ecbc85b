"""The online rollout planner (agents.planner) and the rollouts it shares with the offline search."""
import pytest
import torch

from agents.boxes import load_box_set
from agents.engine import PackingBatch
from agents.evaluate import evaluate
from agents.grid import GridRules
from agents.planner import PlannerConfig, RolloutPlanner
from agents.search import rollout_volume

RULES = GridRules(feasibility="zhao2021", rotation=False)


def test_rollout_volume_per_map_sequences_equal_the_shared_sequence():
    g = torch.Generator().manual_seed(0)
    bs = load_box_set("zhao-rs")
    h = torch.randint(0, 3, (6, 5, 5), generator=g).repeat_interleave(2, 1).repeat_interleave(2, 2)  # 2 x 2 blocks
    seq = bs.sample(12, g)[0]
    shared = rollout_volume(h, seq, 10, RULES)
    per_map = rollout_volume(h, seq.expand(6, 12, 3).clone(), 10, RULES)
    assert torch.equal(shared, per_map) and (shared > 0).all()


def test_planner_acts_legally_and_reproducibly():
    bs = load_box_set("zhao-rs")
    cfg = PlannerConfig(candidates=4, samples=4, horizon=8)
    b = PackingBatch(bs, 6, seed=3, rules=RULES)
    b.reset()
    planner = RolloutPlanner(bs, RULES, cfg)
    alive = torch.ones(6, dtype=torch.bool)
    while alive.any():
        had_choice = b.mask.flatten(1).any(1)
        res = b.step(planner(b.heightmap, b.box, b.mask))
        assert (res.feasible | ~(alive & had_choice)).all()  # never an infeasible placement where one exists
        alive &= ~res.terminated
    # the same config and seed pack the same episodes to the same digits (pinned on zhao-rs, rules zhao2021)
    again = RolloutPlanner(bs, RULES, cfg)
    r = evaluate(lambda bb: again(bb.heightmap, bb.box, bb.mask), bs, 6, seed=3, rules=RULES)
    assert [round(x, 3) for x in r.su] == [0.345, 0.283, 0.404, 0.172, 0.389, 0.416]


def test_planner_as_a_plug_in_and_bad_config():
    from agents.policy import make_policy

    bs = load_box_set("zhao-rs")
    pol = make_policy("agents.planner:rollout", bs, grid_rules=RULES)
    b = PackingBatch(bs, 2, seed=0, rules=RULES)
    b.reset()
    assert b.step(pol(b)).feasible.all()
    with pytest.raises(ValueError, match="samples must be >= 1"):
        PlannerConfig(samples=0)
