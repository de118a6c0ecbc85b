"""The compiled CPU kernel and the pure-torch path give the same footprint statistics and masks."""
import shutil

import pytest
import torch

from agents import grid_kernel
from agents.engine import PackingBatch
from agents.grid import flat_to_rxy, footprint_stats_mask


def both(h, boxes, H, support, monkeypatch):
    out = {}
    for m in ("cpp", "torch"):
        monkeypatch.setenv("BOXTWIN_GRID_KERNEL", m)
        assert grid_kernel.active() == m
        out[m] = footprint_stats_mask(h, boxes, H, support)
    return out["cpp"], out["torch"]


def assert_same(a, b):
    (sa, ma), (sb, mb) = a, b
    assert torch.equal(ma, mb)
    assert torch.equal(sa.inside, sb.inside)
    ins = sa.inside
    assert torch.equal(sa.z[ins].long(), sb.z[ins].long())
    assert torch.equal(sa.count[ins].long(), sb.count[ins].long())


@pytest.fixture(autouse=True)
def need_kernel(monkeypatch):
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "auto")
    if shutil.which(grid_kernel.compiler()[0]) is None:
        pytest.skip("no C++ compiler here")
    assert grid_kernel.get() is not None, "a compiler is on PATH but the grid kernel did not build"


@pytest.mark.parametrize("env", ["env1", "env2", "env2r"])
def test_same_as_torch_on_packed_bins(env, monkeypatch):
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "torch")
    b = PackingBatch(env, 256, seed=3)
    b.reset()
    for _ in range(12):  # first-feasible packing: stacked, uneven bins
        a = flat_to_rxy(b.mask.flatten(1).to(torch.uint8).argmax(1), b.W, b.L)
        b.reset(b.step(a).terminated)
    for support in (0.9, 0.5, 1.0):
        assert_same(*both(b.heightmap, b.box, b.H, support, monkeypatch))


def test_same_as_torch_on_edge_cases(monkeypatch):
    g = torch.Generator().manual_seed(0)
    W, L, H = 16, 21, 40
    h = torch.randint(0, 3, (64, W, L), generator=g) * torch.randint(0, 20, (64, 1, 1), generator=g)
    h[0] = h[2] = 0  # flat: a 16 x 16 footprint counts 256 cells, past uint8
    boxes = torch.stack([torch.randint(1, W + 3, (64,), generator=g), torch.randint(1, L + 3, (64,), generator=g),
                         torch.randint(1, H + 2, (64,), generator=g)], 1)
    boxes[0] = torch.tensor([16, 16, 3])
    boxes[1] = torch.tensor([1, 1, 1])
    boxes[2] = torch.tensor([W + 1, 2, 2])  # too wide at r = 0, fits rotated
    boxes[3] = torch.tensor([L + 1, L + 1, 1])  # fits nowhere
    cpp, ref = both(h, boxes, H, 0.9, monkeypatch)
    assert_same(cpp, ref)
    assert int(cpp[0].count[0, 0, 0, 0]) == 256 and cpp[1][0, 0, 0, 0]
    assert not cpp[1][3].any() and not cpp[1][2, 0].any() and cpp[1][2, 1].any()


def test_unknown_mode_names_the_choices(monkeypatch):
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "fast")
    with pytest.raises(grid_kernel.GridKernelError, match="auto, cpp, torch"):
        grid_kernel.mode()


def test_build_in_a_fresh_cache_and_a_missing_compiler(tmp_path, monkeypatch, capsys):
    def fresh():  # forget the loaded library, as a new process would
        monkeypatch.setattr(grid_kernel, "_ext", None)
        monkeypatch.setattr(grid_kernel, "_failed", None)

    monkeypatch.setenv("BOXTWIN_CACHE", str(tmp_path))
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "cpp")
    fresh()
    assert grid_kernel.get() is not None
    so = grid_kernel.library_path()
    assert so.is_file() and so.parent == tmp_path / "ext"
    assert "compiling the grid's CPU kernel" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "ext").iterdir()] == [so.name]  # built beside, renamed into place
    fresh()
    assert grid_kernel.get() is not None and "compiling" not in capsys.readouterr().err  # cached
    monkeypatch.setenv("CXX", "no-such-compiler-xyz")
    fresh()
    with pytest.raises(grid_kernel.GridKernelError, match="no C\\+\\+ compiler 'no-such-compiler-xyz'"):
        grid_kernel.get()
    assert [p.name for p in (tmp_path / "ext").iterdir()] == [so.name]  # the failed build left no temporary file
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "auto")
    fresh()
    assert grid_kernel.get() is None and "using the torch path" in capsys.readouterr().err  # one warning
    assert grid_kernel.active() == "torch"


def test_rejects_what_it_cannot_take():
    h = torch.zeros(2, 4, 5, dtype=torch.int64)
    with pytest.raises(grid_kernel.GridKernelError, match="integer tensor"):
        grid_kernel.footprint_mask(h.float(), torch.ones(2, 3, dtype=torch.int64), 10, 0.9)
    with pytest.raises(grid_kernel.GridKernelError, match=r"boxes: \[B, 3\] with B = 2"):
        grid_kernel.footprint_mask(h, torch.ones(3, 3, dtype=torch.int64), 10, 0.9)
    for dt in (torch.uint8, torch.int8, torch.int16, torch.int32):  # every integer type gives the int64 answer
        ref = grid_kernel.footprint_mask(h + 3, torch.tensor([[2, 3, 1], [5, 4, 2]]), 10, 0.9)
        got = grid_kernel.footprint_mask((h + 3).to(dt), torch.tensor([[2, 3, 1], [5, 4, 2]]), 10, 0.9)
        assert all(torch.equal(a, b) for a, b in zip(ref, got))
