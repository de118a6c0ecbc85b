"""The offline search: at least every seed packer on every episode, whole-box volumes, deterministic."""
import pytest
import torch

from agents.boxes import load_box_set
from agents.policy import evaluate, get_ruleset, make_policy
from agents.search import oracle_search
from agents.stream import BoxStream


@pytest.mark.parametrize("env,rules", [("env1", "literal"), ("env2", "paper")])
def test_search_dominates_each_seed_packer_episode_by_episode(env, rules):
    bs, rs = load_box_set(env), get_ruleset(rules).rules
    pols = {n: make_policy(n, bs) for n in ("heuristic", "dblf", "hm-min")}
    res = oracle_search(bs, 6, seed=5, rules=rs, width=2, max_children=16, seed_policies=pols)
    W, L, H = bs.bin_size
    for name, pol in pols.items():
        online = evaluate(pol, bs, 6, seed=5, rules=rs).su
        assert res.seed_su[name] == pytest.approx(online, abs=1e-12)  # the seeds are the packers' own episodes
        assert all(s >= o - 1e-12 for s, o in zip(res.su, online)), name
    # the search finds packings beyond its seeds (the old beam fell 28 points under DBLF under the paper rules)
    best_seed = [max(v[e] for v in res.seed_su.values()) for e in range(6)]
    assert sum(res.su) > sum(best_seed) and "search" in res.source
    # SU is the volume of the first `boxes` boxes of the sequence
    st = BoxStream(bs, 5, "cpu")
    for e, (su, k) in enumerate(zip(res.su, res.boxes)):
        cells, _ = st.boxes(torch.full((k,), e), torch.arange(k))
        assert su == pytest.approx(int(cells.prod(1).sum()) / (W * L * H), abs=1e-12)


def test_deterministic_and_bad_width():
    a = oracle_search("env2", 2, seed=2, width=2, max_children=32)
    b = oracle_search("env2", 2, seed=2, width=2, max_children=32)
    assert a.su == b.su and a.boxes == b.boxes and a.source == b.source
    with pytest.raises(ValueError, match="width"):
        oracle_search("env1", 1, width=0)


def test_sampled_rollouts_seed_the_search_and_beat_greedy_hm_min():
    bs, rs = load_box_set("env1"), get_ruleset("literal").rules
    pols = {"hm-min": make_policy("hm-min", bs)}
    res = oracle_search(bs, 6, seed=5, rules=rs, width=2, max_children=16, seed_policies=pols, samples=64)
    again = oracle_search(bs, 6, seed=5, rules=rs, width=2, max_children=16, seed_policies=pols, samples=64)
    assert res.seed_su == again.seed_su and res.su == again.su  # seeded per (seed, episode)
    s, g = res.seed_su["sampled"], res.seed_su["hm-min"]
    assert all(x >= y - 1e-12 for x, y in zip(s, g))  # rollout 0 is hm-min's own packing
    assert sum(s) > sum(g) + 0.05  # the draws find better packings than the greedy rule (6 episodes: +0.05 in sum)
    assert all(x >= y - 1e-12 for x, y in zip(res.su, s))
    with pytest.raises(ValueError, match="temperature"):
        oracle_search(bs, 1, samples=4, temperature=0)
