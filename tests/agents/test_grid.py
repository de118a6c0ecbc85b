"""Rules of the grid MDP (paper section III-A) on hand-built and random heightmaps."""
import numpy as np
import pytest
import torch

from agents.grid import feasibility_mask, flat_to_rxy, place, rxy_to_flat
from tests.brute import brute


# every test here runs on both grid paths (tests/agents/conftest.py)
pytestmark = pytest.mark.usefixtures("both_grid_paths")


def brute_mask(h, box, H, support=0.9):
    def ok(r, x, y, w, l, z):
        win = h[x:x + w, y:y + l]
        return z + box[2] <= H and (win == z).sum() >= np.ceil(support * w * l - 1e-9)

    return brute(h, box, ok)


def one(h, box, H, support=0.9):
    return feasibility_mask(torch.as_tensor(h)[None], torch.as_tensor(box)[None], H, support)[0]


def test_support_90_vs_89_percent():
    h = np.zeros((12, 12), np.int64)
    h[:10, :10] = 5
    h[:1, :10] = 3  # 10 of 100 cells lower: 90 % at z = 5
    assert one(h, [10, 10, 2], 20)[0, 0, 0]
    h[1, 0] = 3  # 11 lower: 89 %
    assert not one(h, [10, 10, 2], 20)[0, 0, 0]
    assert one(h, [10, 10, 2], 20, support=0.89)[0, 0, 0]


def test_bin_edges_and_height_limit():
    h = np.zeros((10, 8), np.int64)
    m = one(h, [3, 2, 4], 6)
    assert m[0, 7, 6] and not m[0, 8, 6] and not m[0, 7, 7]  # x <= W - w, y <= L - l
    assert m[1, 8, 5] and not m[1, 9, 5]  # rotated: (2, 3)
    h[:] = 2
    assert one(h, [3, 2, 4], 6)[0, 0, 0]  # z + d == H is allowed
    assert not one(h, [3, 2, 5], 6).any()  # z + d > H nowhere


def test_rotation_swaps_w_and_l():
    h = np.zeros((5, 8), np.int64)
    m = one(h, [4, 7, 1], 5)
    assert m[0].any()  # 4 along x, 7 along y fits 5 x 8
    assert not m[1].any()  # 7 along x does not fit W = 5


def test_matches_brute_force_on_random_blocky_maps():
    g = torch.Generator().manual_seed(1)
    for W, L, H in [(20, 20, 20), (30, 30, 30), (13, 17, 15)]:
        B = 12
        base = torch.randint(0, 4, (B, (W + 1) // 2, (L + 1) // 2), generator=g) * torch.randint(0, 5, (B, 1, 1), generator=g)
        h = base.repeat_interleave(2, 1).repeat_interleave(2, 2)[:, :W, :L].contiguous()
        boxes = torch.stack([torch.randint(1, W + 3, (B,), generator=g), torch.randint(1, L + 1, (B,), generator=g),
                             torch.randint(1, H + 1, (B,), generator=g)], 1)
        for sup in (0.9, 0.5):
            m = feasibility_mask(h, boxes, H, sup)
            for b in range(B):
                np.testing.assert_array_equal(m[b].numpy(), brute_mask(h[b].numpy(), boxes[b].numpy(), H, sup))


def test_place_rests_on_max_under_footprint():
    h = torch.zeros(1, 6, 6, dtype=torch.long)
    h[0, 2, 3] = 4
    new, z = place(h, torch.tensor([[2, 3, 2]]), torch.tensor([[1, 1, 2]]))  # rotated: 3 along x, 2 along y
    assert z.item() == 4
    assert (new[0, 1:4, 2:4] == 6).all() and new.sum() == 6 * 6


def test_flat_index_roundtrip():
    a = torch.arange(2 * 7 * 5)
    rxy = flat_to_rxy(a, 7, 5)
    assert (rxy_to_flat(rxy, 7, 5) == a).all()
    assert rxy[-1].tolist() == [1, 6, 4]
