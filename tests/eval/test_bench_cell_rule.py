"""eval.bench_cell_rule scores a cell rule against the true map; checked on rendered frames with a known answer."""
import mujoco
import numpy as np
import pytest

from agents.boxes import load_box_set
from eval.bench_cell_rule import VARIANTS, score
from eval.bench_perception import Placed, bin_scene
from twin.camera import CameraRenderer
from twin.heightmap import CellRule, true_heightmap_from_physics
from twin.perception import calibration_from_model

BS = load_box_set("env2r")
SKU = {s.sku: s for s in BS.skus}


@pytest.fixture(scope="module")
def frames():
    rule = CellRule.from_box_set(BS)
    placed = [Placed(SKU["R14-14-07"].size_mm, 0, 0, 0, 0.0), Placed(SKU["R16-14-05"].size_mm, 0, 16, 0, 0.0)]
    out = []
    for k in range(len(placed) + 1):  # one episode, box by box
        model = bin_scene(placed[:k], BS.bin_size, rule.cell_m)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with CameraRenderer(model) as cam:
            depth = cam.depth(data)
        out.append(("p", 0, depth.astype(np.float32), true_heightmap_from_physics(model, data, rule).height_m))
    return out, calibration_from_model(model, data)


def test_every_variant_reads_clean_frames_exactly(frames):
    fr, cal = frames
    for v in VARIANTS:
        r = score(fr, cal, BS.bin_size, BS.cell_mm / 1000.0, v)
        assert r["wrong_pct"] == 0.0 and r["above_pct"] == 0.0, r


def test_a_blind_frame_is_refused(frames):
    """A blind frame would read the boxes' cells as the floor; perception refuses it instead."""
    from twin.perception import CameraFailure

    fr, cal = frames
    blind = [(n, e, np.zeros_like(d), h) for n, e, d, h in fr]
    shipped = next(v for v in VARIANTS if v[0].endswith("min_sub 6, mean"))
    with pytest.raises(CameraFailure, match="sees 0.0 %"):
        score(blind, cal, BS.bin_size, BS.cell_mm / 1000.0, shipped)
