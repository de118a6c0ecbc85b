"""agents.perturb: cell classes, drawn perceived maps, and the TorchRL transform that trains on them."""
import json

import pytest
import torch

from agents.grid import GridRules, feasibility_mask
from agents.perturb import (CLASSES, DEFAULT_FILE, LEVELS, HeightmapErrors, PerceivedMaps, PerceivedMapTransform,
                            PerturbError, cell_classes, load_errors)

EXACT = tuple(tuple(1.0 if lv == 0 else 0.0 for lv in LEVELS) for _ in CLASSES)


def test_cell_classes_by_hand():
    h = torch.zeros(5, 6, dtype=torch.long)
    h[1:3, 1:4] = 3  # a box top in the middle
    want = torch.tensor([[3, 2, 2, 2, 3, 3],
                         [2, 1, 1, 1, 2, 3],
                         [2, 1, 1, 1, 2, 3],
                         [3, 2, 2, 2, 0, 3],
                         [3, 3, 3, 3, 3, 3]])
    assert torch.equal(cell_classes(h), want)
    assert torch.equal(cell_classes(h[None].expand(4, 5, 6)), want.expand(4, 5, 6))  # batched the same


def test_sample_matches_the_class_probabilities():
    probs = ((0.0, 0.1, 0.8, 0.1, 0.0), (0.0, 0.0, 1.0, 0.0, 0.0), (0.05, 0.0, 0.5, 0.0, 0.45), EXACT[3])
    m = HeightmapErrors("t", probs)
    h = torch.full((4000, 6, 6), 5, dtype=torch.long)
    h[:, 2:4, 2:4] = 8  # edge cells (lower neighbours) around foot cells (higher neighbours) around flat
    cls = cell_classes(h)
    seen = m.sample(h, 20, torch.Generator().manual_seed(0))
    d = seen - h
    for c, row in enumerate(probs):
        dc = d[cls == c]
        if dc.numel() == 0:
            continue
        for lv, p in zip(LEVELS, row):
            assert float((dc == lv).float().mean()) == pytest.approx(p, abs=0.01), (CLASSES[c], lv)
    assert int(seen.min()) >= 0 and int(seen.max()) <= 20
    again = m.sample(h, 20, torch.Generator().manual_seed(0))
    assert torch.equal(seen, again)  # seeded


def test_levels_are_clipped_to_the_bin():
    m = HeightmapErrors("down", tuple((1.0, 0.0, 0.0, 0.0, 0.0) for _ in CLASSES))
    h = torch.tensor([[[0, 1], [5, 4]]])
    assert torch.equal(m.sample(h, 5), torch.tensor([[[0, 0], [3, 2]]]))
    up = HeightmapErrors("up", tuple((0.0, 0.0, 0.0, 0.0, 1.0) for _ in CLASSES))
    assert torch.equal(up.sample(h, 5), torch.tensor([[[2, 3], [5, 5]]]))


def test_errors_stay_put_on_a_still_scene_unless_told_to_redraw():
    m = HeightmapErrors("n", tuple((0.0, 0.2, 0.6, 0.2, 0.0) for _ in CLASSES))
    h = torch.full((6, 10, 10), 4, dtype=torch.long)
    keep = PerceivedMaps(m, 20, "change", seed=0)
    a, b = keep(h), keep(h)
    assert torch.equal(a, b) and not torch.equal(a, h)  # the same misreadings of the same scene
    h2 = h.clone()
    h2[0, :3, :3] = 9  # a box placed in episode 0: its cells and their neighbours' classes change
    c = keep(h2)
    changed = (h2 != h) | (cell_classes(h2) != cell_classes(h))
    assert torch.equal(c[~changed], a[~changed]) and torch.equal(c[1:], a[1:])
    d = keep(h2, new_episode=torch.tensor([False, True, False, False, False, False]))
    assert not torch.equal(d[1], c[1]) and torch.equal(d[2:], c[2:])  # a new episode is misread afresh
    step = PerceivedMaps(m, 20, "step", seed=0)
    assert not torch.equal(step(h), step(h))
    with pytest.raises(PerturbError, match="change, step"):
        PerceivedMaps(m, 20, "sometimes")


def test_bad_models_name_the_problem(tmp_path):
    with pytest.raises(PerturbError, match="sum to 1"):
        HeightmapErrors("x", ((0.5, 0.0, 0.0, 0.0, 0.0),) * 4)
    with pytest.raises(PerturbError, match="4 rows"):
        HeightmapErrors("x", EXACT[:3])
    with pytest.raises(PerturbError, match="unknown perception error model 'nosuch'"):
        load_errors("nosuch")
    bad = tmp_path / "m.json"
    bad.write_text(json.dumps({"format": "boxtwin.perception_errors/1", "models": {"a": {"classes": {"flat": {"probs": [0, 0, 1, 0, 0]}}}}}))
    with pytest.raises(PerturbError, match="lacks 'edge'"):
        load_errors(str(bad))
    with pytest.raises(PerturbError, match="not found"):
        load_errors(str(tmp_path / "none.json"))


def test_shipped_models_load_and_were_measured():
    doc = json.loads(DEFAULT_FILE.read_text())
    for name, m in doc["models"].items():
        e = load_errors(name)
        assert m["source"]["command"].startswith("python -m eval.perception_errors")
        assert all(m["classes"][c]["cells"] > 1000 for c in CLASSES)
        assert max(e.wrong()) < 0.5  # perception reads most cells right


def test_transform_hands_the_policy_the_perceived_map_and_its_mask():
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import check_env_specs

    from agents.env import PackingEnv

    rules = GridRules()
    # cells read a level low (on the empty floor: clipped to 0), so no episode starts blind
    noisy = HeightmapErrors("n", tuple((0.0, 0.05, 0.95, 0.0, 0.0) for _ in CLASSES))
    base = PackingEnv("env2", batch_size=8, rules=rules, seed=3)
    env = TransformedEnv(base, PerceivedMapTransform(noisy, base.H, rules, seed=1))
    check_env_specs(env)
    td = env.reset()
    for k in range(10):
        hm, box, mask = td["heightmap"], td["box"], td["action_mask"]
        assert torch.equal(mask, feasibility_mask(hm, box, base.H, rules).reshape(8, -1))
        assert bool(mask.any(-1).all())
        if k:
            assert not torch.equal(hm, base.engine.heightmap)  # the policy does not see the truth
        td["action"] = mask.long().argmax(-1)  # the first placement the perceived map allows
        _, td = env.step_and_maybe_reset(td)
    exact = TransformedEnv(PackingEnv("env2", batch_size=8, rules=rules, seed=3),
                           PerceivedMapTransform(HeightmapErrors("e", EXACT), base.H, rules))
    plain = PackingEnv("env2", batch_size=8, rules=rules, seed=3)
    a, b = exact.reset(), plain.reset()
    assert torch.equal(a["heightmap"], b["heightmap"]) and torch.equal(a["action_mask"], b["action_mask"])


class _FullBin:
    """A camera that reads every cell at the bin's top (offsets past any bin, clipped there)."""

    def offsets(self, classes, generator=None):
        return torch.full_like(classes, 10_000)


def test_blind_perceived_map_ends_the_episode():
    from torchrl.envs import TransformedEnv

    from agents.env import PackingEnv

    rules = GridRules()
    base = PackingEnv("env2", batch_size=4, rules=rules, seed=0)
    t = PerceivedMapTransform(HeightmapErrors("e", EXACT), base.H, rules, redraw="step")
    env = TransformedEnv(base, t)
    td = env.reset()
    td["action"] = td["action_mask"].long().argmax(-1)  # the corner placement: the bin keeps room for the next box
    t.maps.errors = _FullBin()  # from now on nothing fits the perceived map, though the true map has room
    out = env.step(td)["next"]
    assert not bool(base.engine.mask.flatten(1).any(1).logical_not().any())  # the truth has room in every episode
    assert bool(out["terminated"].all()) and bool(out["done"].all())
    assert not bool(out["action_mask"].any())
    assert torch.all(out["reward"] > 0)  # the placement itself counted (the truth accepted it)
    first = TransformedEnv(PackingEnv("env2", batch_size=4, rules=rules, seed=0),
                           PerceivedMapTransform(_FullBin(), base.H, rules))
    td = first.reset()  # before the first step the true mask stands in: an episode cannot end before it starts
    assert bool(td["action_mask"].any(-1).all())


def test_perceived_policy_on_the_grid():
    from agents.boxes import load_box_set
    from agents.perturb import PerceivedPolicy
    from agents.policy import evaluate, make_policy

    bs = load_box_set("env2")
    rules = GridRules()
    plain = evaluate(make_policy("heuristic", bs), bs, 32, seed=5, rules=rules)
    exact = evaluate(PerceivedPolicy(make_policy("heuristic", bs), HeightmapErrors("e", EXACT), rules), bs, 32, seed=5, rules=rules)
    assert exact.su == plain.su  # an exact camera changes nothing
    high = evaluate(PerceivedPolicy(make_policy("heuristic", bs), load_errors("high"), rules, seed=1), bs, 32, seed=5, rules=rules)
    assert sum(high.su) < 0.8 * sum(plain.su)  # the measured high-noise errors cost the heuristic
    blind = evaluate(PerceivedPolicy(make_policy("heuristic", bs), _FullBin(), rules), bs, 8, seed=5, rules=rules)
    assert blind.su == [0.0] * 8 and blind.boxes == [0] * 8  # nothing fits the perceived map: the episode ends at once


def test_measured_counts_by_class():
    import numpy as np

    from eval.perception_errors import _counts, fit

    true_hm = np.zeros((5, 6), np.int64)
    true_hm[1:3, 1:4] = 3
    seen = true_hm.copy()
    seen[0, 1] = 5  # a foot cell read 5 levels up: counted at +2
    seen[1, 1] = 2  # an edge cell read a level low
    c = _counts(seen, true_hm)
    assert c.sum() == 30
    assert c[CLASSES.index("foot"), LEVELS.index(2)] == 1 and c[CLASSES.index("edge"), LEVELS.index(-1)] == 1
    assert c[CLASSES.index("flat")].tolist() == [0, 0, 1, 0, 0]
    probs = fit(np.vstack([c[:3], np.zeros((1, 5), np.int64)]))
    assert probs[3] == (0.0, 0.0, 1.0, 0.0, 0.0)  # a class never seen reads exactly
    assert probs[CLASSES.index("edge")][LEVELS.index(-1)] == pytest.approx(1 / 6)
