"""The zhao2021 rule set: Zhao et al. 2021's support test (envs/bpp0/space.py, Space.check_box), cell by cell
against a plain transcription, on both grid paths, with every branch of the test exercised."""
import json

import numpy as np
import pytest
import torch

from agents.boxes import load_box_set
from agents.grid import GridRules, feasibility_mask
from agents.policy import evaluate, get_ruleset, make_policy

ZHAO = GridRules(feasibility="zhao2021")


# every test here runs on both grid paths (tests/agents/conftest.py)
pytestmark = pytest.mark.usefixtures("both_grid_paths")


def check_box(plain, sx, sy, px, py, sz, W, L, H):
    """The rule as the peer's function reads: -1 (infeasible) or the resting height. Which branch accepted is
    returned second: 'area', 'corner3', 'corner4' or None."""
    if px + sx > W or py + sy > L:
        return -1, None
    rec = plain[px:px + sx, py:py + sy]
    r00, r10, r01, r11 = rec[0, 0], rec[sx - 1, 0], rec[0, sy - 1], rec[sx - 1, sy - 1]
    rm = max(r00, r10, r01, r11)
    sc = int(r00 == rm) + int(r10 == rm) + int(r01 == rm) + int(r11 == rm)
    if sc < 3:
        return -1, None
    max_h = np.max(rec)
    share = np.sum(rec == max_h) / (sx * sy)
    if max_h + sz > H:
        return -1, None
    if share > 0.95:
        return max_h, "area"
    if rm == max_h and sc == 3 and share > 0.85:
        return max_h, "corner3"
    if rm == max_h and sc == 4 and share > 0.50:
        return max_h, "corner4"
    return -1, None


def brute(h, box, H):
    W, L = h.shape
    out = np.zeros((2, W, L), bool)
    branches = []
    for r in range(2):
        sx, sy = (box[0], box[1]) if r == 0 else (box[1], box[0])
        for x in range(W):
            for y in range(L):
                z, why = check_box(h, sx, sy, x, y, box[2], W, L, H)
                out[r, x, y] = z >= 0
                branches.append(why)
    return out, branches


def random_maps(g, B, W, L):
    """Blocky maps with small steps, so flat patches, single raised cells and corner steps are all common."""
    base = torch.randint(0, 3, (B, W, L), generator=g)
    blocks = torch.randint(0, 3, (B, (W + 2) // 3, (L + 2) // 3), generator=g).repeat_interleave(3, 1).repeat_interleave(3, 2)
    keep = torch.rand(B, W, L, generator=g) < 0.85
    return torch.where(keep, blocks[:, :W, :L], base).contiguous()


def test_matches_transcription_cell_by_cell_with_every_branch():
    g = torch.Generator().manual_seed(3)
    seen = {"area": 0, "corner3": 0, "corner4": 0, None: 0}
    for W, L, H in [(10, 10, 10), (7, 12, 9)]:
        B = 40
        h = random_maps(g, B, W, L)
        boxes = torch.stack([torch.randint(1, 7, (B,), generator=g), torch.randint(1, 7, (B,), generator=g),
                             torch.randint(1, H + 2, (B,), generator=g)], 1)
        m = feasibility_mask(h, boxes, H, ZHAO)
        for b in range(B):
            want, why = brute(h[b].numpy(), boxes[b].tolist(), H)
            np.testing.assert_array_equal(m[b].numpy(), want, err_msg=f"map {b}, box {boxes[b].tolist()}")
            for w in why:
                seen[w] += 1
    # the 3-corner and 4-corner branches are what the area share alone would refuse
    assert seen["corner3"] >= 20 and seen["corner4"] >= 50 and seen["area"] >= 500, seen


def test_hand_built_branches():
    h = np.zeros((10, 10), np.int64)
    h[0:4, 0:4] = 2  # a 4x4 step: box 4x4 on it has share 1
    h[3, 3] = 1  # one corner low: 3 corners at max, share 15/16 = 0.9375 > 0.85 -> corner3 accepts
    m = feasibility_mask(torch.as_tensor(h)[None], torch.tensor([[4, 4, 2]]), 10, ZHAO)[0]
    assert m[0, 0, 0]
    h[3, 2] = 1  # share 14/16 = 0.875 > 0.85: still accepted
    assert feasibility_mask(torch.as_tensor(h)[None], torch.tensor([[4, 4, 2]]), 10, ZHAO)[0, 0, 0, 0]
    h[2, 3] = 1  # share 13/16 = 0.8125: refused
    assert not feasibility_mask(torch.as_tensor(h)[None], torch.tensor([[4, 4, 2]]), 10, ZHAO)[0, 0, 0, 0]
    # four corners at max over a hollow: share 12/16 > 0.5 accepted; the paper's 0.9 test refuses it
    h = np.zeros((10, 10), np.int64)
    h[0:4, 0:4] = 3
    h[1:3, 1:3] = 0
    hm, box = torch.as_tensor(h)[None], torch.tensor([[4, 4, 2]])
    assert feasibility_mask(hm, box, 10, ZHAO)[0, 0, 0, 0]
    assert not feasibility_mask(hm, box, 10, GridRules(0.9))[0, 0, 0, 0]
    # two corners at max: refused whatever the area
    h = np.zeros((10, 10), np.int64)
    h[0:4, 0:2] = 1
    assert not feasibility_mask(torch.as_tensor(h)[None], torch.tensor([[4, 4, 2]]), 10, ZHAO)[0, 0, 0, 0]


def test_bin_edges_height_and_rotation_switch():
    h = torch.zeros(1, 10, 10, dtype=torch.long)
    box = torch.tensor([[5, 3, 4]])
    m = feasibility_mask(h, box, 10, ZHAO)[0]
    assert m[0, 5, 7] and not m[0, 6, 7] and not m[0, 5, 8]  # x <= W - w, y <= L - l
    assert m[1, 7, 5] and not m[1, 8, 5]
    h[:] = 6
    assert feasibility_mask(h, box, 10, ZHAO)[0, 0, 0, 0]  # z + d == H allowed
    assert not feasibility_mask(h, torch.tensor([[5, 3, 5]]), 10, ZHAO).any()
    off = feasibility_mask(torch.zeros(1, 10, 10, dtype=torch.long), box, 10, GridRules(feasibility="zhao2021", rotation=False))
    assert off[0, 0].any() and not off[0, 1].any()


def test_trace_replays_under_the_transcription(tmp_path):
    """Every decision in a trace is feasible under the peer's function, rests where it says, and the episode
    ends where the next box fits nowhere."""
    bs = load_box_set("zhao-rs")
    rs = get_ruleset("zhao2021", rotation=False)
    recs = []
    res = evaluate(make_policy("dblf", bs), bs, 24, seed=5, rules=rs.rules, trace=recs.append)
    assert [r["episode"] for r in recs] == list(range(24))
    W, L, H = bs.bin_size
    for rec, su in zip(recs, res.su):
        plain = np.zeros((W, L), np.int64)
        vol = 0
        for (w, l, d), (r, x, y, z) in zip(rec["boxes"], rec["decisions"]):
            assert r == 0
            got, _ = check_box(plain, w, l, x, y, d, W, L, H)
            assert got == z
            plain[x:x + w, y:y + l] = z + d
            vol += w * l * d
        assert rec["end"] == "no_fit" and len(rec["boxes"]) == len(rec["decisions"]) + 1
        w, l, d = rec["boxes"][-1]
        assert all(check_box(plain, w, l, x, y, d, W, L, H)[0] < 0 for x in range(W) for y in range(L))
        assert vol / (W * L * H) == pytest.approx(su) == pytest.approx(rec["su"])
    json.dumps(recs)  # plain JSON types only
