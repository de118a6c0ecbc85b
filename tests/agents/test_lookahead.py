"""agents.lookahead: re-ranking the actor's top-k placements by the critic's expected after-state value."""
import pytest
import torch

from agents import learned
from agents.boxes import load_box_set
from agents.engine import PackingBatch
from agents.grid import GridRules, feasibility_mask
from agents.lookahead import CriticLookahead, next_boxes
from eval import grid as grid_cli

ENV2R = load_box_set("env2r")


@pytest.fixture(scope="module")
def agent():
    return learned.load_agent("env2", "h2rl", rules="paper")


def test_next_boxes_is_the_catalogue():
    assert next_boxes(ENV2R).tolist() == [list(s.cells) for s in ENV2R.skus]
    env2 = load_box_set("env2")
    nb = next_boxes(env2)
    assert nb.shape == (3 * 3 * 6, 3) and len({tuple(b) for b in nb.tolist()}) == nb.shape[0]


def test_agents_of_a_physical_catalogue_are_the_env_with_its_bin():
    assert learned.agent_env(ENV2R) == "env2" and learned.agent_env(load_box_set("env1")) == "env1"


def _states(n=24, steps=6, support=0.5):
    b = PackingBatch(ENV2R, n, seed=3, rules=GridRules(support))
    b.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):  # random feasible placements: varied, partly filled bins
        m = b.mask.flatten(1).float() + 1e-9
        a = torch.multinomial(m, 1, generator=gen)[:, 0]
        W, L = b.W, b.L
        b.step(torch.stack([a // (W * L), (a // L) % W, a % L], 1))
    return b


def test_k1_is_the_agents_greedy_choice_and_every_choice_is_feasible(agent):
    b = _states()
    assert torch.equal(CriticLookahead(agent, ENV2R, 1, 0.5)(b), agent(b))
    acts = CriticLookahead(agent, ENV2R, 16, 0.5)(b)
    alive = b.mask.flatten(1).any(1)
    ok = b.mask[torch.arange(len(acts)), acts[:, 0], acts[:, 1], acts[:, 2]]
    assert bool(ok[alive].all())


def test_it_picks_the_candidate_with_the_best_expected_value(agent):
    b = _states(n=8)
    look = CriticLookahead(agent, ENV2R, 8, 0.5)
    from agents.grid import flat_to_rxy, place

    logits, _ = agent.actor(b.heightmap, b.box)
    logits = logits.masked_fill(~b.mask.flatten(1), float("-inf"))
    top = logits.topk(8, 1)
    acts = look(b)
    for i in range(8):
        idx = top.indices[i][torch.isfinite(top.values[i])]
        if len(idx) == 0:
            continue  # this bin's episode has ended
        cand = flat_to_rxy(idx, b.W, b.L)
        after, _ = place(b.heightmap[i:i + 1].expand(len(cand), -1, -1).clone(), b.box[i:i + 1].expand(len(cand), -1), cand)
        v = look.expected_value(after)
        assert acts[i].tolist() == cand[int(v.argmax())].tolist()


def test_a_full_bin_is_worth_nothing(agent):
    look = CriticLookahead(agent, ENV2R, 4, 0.5)
    full = torch.full((2, 30, 30), 30, dtype=torch.long)
    assert not feasibility_mask(full, next_boxes(ENV2R)[:2], 30, 0.5).any()
    assert torch.all(look.expected_value(full) == 0)


def test_bad_lookahead_settings_are_one_line_errors(agent, capsys):
    with pytest.raises(ValueError, match="k must be >= 1"):
        CriticLookahead(agent, ENV2R, 0)
    assert grid_cli.main(["--env", "env2r", "--policy", "heuristic", "--lookahead", "4", "--episodes", "1"]) == 2
    assert "--lookahead K (K >= 1) applies to learned policies" in capsys.readouterr().err


def test_the_fits_control_counts_next_boxes_that_fit(agent):
    look = CriticLookahead(agent, ENV2R, 4, 0.5, score="fits")
    empty = torch.zeros(1, 30, 30, dtype=torch.long)
    nearly = torch.zeros(1, 30, 30, dtype=torch.long)
    nearly[:, :, 12:] = 30  # a 30 x 12 strip left: only boxes with a side of 12 cells fit
    s = next_boxes(ENV2R)
    share = float((s[:, :2] == 12).any(1).float().mean())
    assert float(look.expected_value(empty)) == 1.0
    assert float(look.expected_value(nearly)) == pytest.approx(share)
    with pytest.raises(ValueError, match="choose one of critic, fits"):
        CriticLookahead(agent, ENV2R, 4, 0.5, score="greedy")
