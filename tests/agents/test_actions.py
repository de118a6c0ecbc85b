"""The contact action representation (agents.grid.contact_placements, restrict_actions) and its plumbing
through the TorchRL env and the learned agent."""
import numpy as np
import pytest
import torch

from agents.grid import GridRules, contact_placements, footprint_stats, footprint_stats_mask, restrict_actions
from tests.brute import brute


def brute_contact(h, box):
    """Transcription: the box at (r, x, y), resting at z, touches a wall or a cell higher than z along x and along y."""
    W, L = h.shape

    def touches(r, x, y, w, l, z):
        left = x == 0 or h[x - 1, y:y + l].max() > z
        right = x + w == W or h[x + w, y:y + l].max() > z
        back = y == 0 or h[x:x + w, y - 1].max() > z
        front = y + l == L or h[x:x + w, y + l].max() > z
        return (left or right) and (back or front)

    return brute(h, box, touches)


def test_contact_hand_built():
    h = torch.zeros(1, 10, 10, dtype=torch.long)
    h[0, 0:3, 0:4] = 3  # a block in the corner
    box = torch.tensor([[2, 3, 2]])
    c = contact_placements(h, box, footprint_stats(h, box).z)[0, 0]
    assert c[0, 0]  # on the block, in the bin's corner
    assert c[0, 4] and c[3, 0]  # on the floor against the block's two faces
    assert c[8, 7] and c[0, 7] and c[8, 0]  # the other corners
    assert not c[0, 1] and not c[1, 0]  # on the block, against nothing on one axis
    assert not c[3, 4]  # diagonal to the block: no face touches
    assert not c[5, 5]  # the middle of the floor


def test_contact_matches_transcription_on_random_maps():
    g = torch.Generator().manual_seed(3)
    for W, L in [(10, 10), (7, 12)]:
        B = 16
        h = torch.randint(0, 4, (B, W, L), generator=g) * torch.randint(0, 3, (B, 1, 1), generator=g)
        boxes = torch.stack([torch.randint(1, W + 1, (B,), generator=g), torch.randint(1, L + 1, (B,), generator=g),
                             torch.randint(1, 5, (B,), generator=g)], 1)
        st = footprint_stats(h, boxes)
        c = contact_placements(h, boxes, st.z) & st.inside
        for b in range(B):
            np.testing.assert_array_equal(c[b].numpy(), brute_contact(h[b].numpy(), boxes[b].numpy()))


def test_restrict_keeps_a_feasible_placement_and_rejects_unknown_names():
    h = torch.zeros(2, 10, 10, dtype=torch.long)
    box = torch.tensor([[2, 3, 2], [2, 3, 2]])
    st, mask = footprint_stats_mask(h, box, 10, GridRules(feasibility="zhao2021"))
    only_middle = torch.zeros_like(mask)
    only_middle[1, 0, 4, 4] = True  # a feasible placement that touches nothing
    m = torch.stack([mask[0], only_middle[1]])
    out = restrict_actions(m, h, box, st.z, "contact")
    assert out[0].sum() == 8  # the four corners of the empty floor, both orientations
    assert out[1].sum() == 1 and out[1, 0, 4, 4]  # nothing in contact: the feasible set stands
    assert torch.equal(restrict_actions(m, h, box, st.z, "all"), m)
    with pytest.raises(ValueError, match="all, contact"):
        restrict_actions(m, h, box, st.z, "corners")


def test_env_and_agent_narrow_the_mask_the_same_way(tmp_path):
    from agents.env import PackingEnv
    from agents.learned import LearnedAgent
    from agents.nets import ActorNet, CriticNet, net_config

    rules = GridRules(feasibility="zhao2021", rotation=False)
    full = PackingEnv("zhao-rs", batch_size=8, rules=rules, seed=5)
    narrow = PackingEnv("zhao-rs", batch_size=8, rules=rules, seed=5, actions="contact")
    a, b = full.reset(), narrow.reset()
    assert torch.equal(a["heightmap"], b["heightmap"])
    assert (b["action_mask"] <= a["action_mask"]).all() and b["action_mask"].sum() < a["action_mask"].sum()
    assert b["action_mask"].any(1).all()  # every episode keeps a choice

    torch.manual_seed(0)
    bs = (10, 10, 10)
    actor, critic = ActorNet(bs, features="base"), CriticNet(bs, features="base")
    ck = {"kind": "ppo", "env": "zhao-rs", "bin_size": list(bs), "nets": net_config(actor, critic),
          "actor": actor.state_dict(), "critic": critic.state_dict(), "args": {"actions": "contact"}}
    agent = LearnedAgent(ck)
    assert agent.actions == "contact"
    eng = narrow.engine
    act = agent.act(eng.heightmap, eng.box, eng.mask)
    flat = act[:, 0] * 100 + act[:, 1] * 10 + act[:, 2]
    assert b["action_mask"][torch.arange(8), flat].all()  # the agent acts inside the env's narrowed set
    with pytest.raises(ValueError, match="all, contact"):
        PackingEnv("zhao-rs", batch_size=1, rules=rules, actions="corners")
