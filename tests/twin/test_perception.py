"""twin.perception and twin.heightmap: exact on clean depth, within bounds on noisy depth, the cell rule,
the calibration file and its errors, and the shipped cell."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

import mujoco
import numpy as np
import pytest

from agents.boxes import load_box_set
from eval.bench_perception import Placed, bin_scene
from twin.camera import CameraRenderer
from twin.heightmap import Boxes, CellRule, HeightmapError, true_heightmap, true_heightmap_from_physics
from twin.noise import apply_noise, load_noise
from twin.perception import (DEFAULT_CALIBRATION, CalibrationError, Perception, anchor_regions, calibration_from_model,
                             fill_holes, load_calibration, plan_region_mm, write_calibration)

BS = load_box_set("env2r")
RULE = CellRule.from_box_set(BS)
SKU = {s.sku: s for s in BS.skus}

# a corner stack (R14-14-07 under R12-12-05, flush towards the bin centre so no terrace hides),
# a rotated R12-16-09 beside it and a flat R16-14-05; every surface is visible from the camera
LAYOUT = [("R14-14-07", 0, 0, 0, 0.0), ("R12-12-05", 0, 0, 0, 0.069), ("R12-16-09", 14, 0, 1, 0.0), ("R16-14-05", 0, 16, 0, 0.0)]


def _expected_grid():
    """The grid's heightmap for LAYOUT: each footprint raised to max-under + d cells."""
    hm = np.zeros((30, 30), np.int64)
    for sku, x, y, r, _ in LAYOUT:
        w, l, d = SKU[sku].cells
        fw, fl = (l, w) if r else (w, l)
        hm[x : x + fw, y : y + fl] = hm[x : x + fw, y : y + fl].max() + d
    return hm


def _render(placed):
    """(model, data, clean depth, calibration) of a bin scene of Placed boxes."""
    model = bin_scene(placed, BS.bin_size, RULE.cell_m)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with CameraRenderer(model) as cam:
        depth = cam.depth(data)
    return model, data, depth, calibration_from_model(model, data)


@pytest.fixture(scope="module")
def scene():
    return _render([Placed(SKU[s].size_mm, x, y, r, z) for s, x, y, r, z in LAYOUT])


def test_true_heightmap_is_the_grids_on_grid_placements(scene):
    model, data, _, _ = scene
    truth = true_heightmap_from_physics(model, data, RULE)
    np.testing.assert_array_equal(truth.heightmap, _expected_grid())
    # the stack's top is 117 mm (69 + 48): 3 mm under its 12 cells and still reads 12
    assert truth.height_m[5, 5] == pytest.approx(0.117, abs=1e-9) and truth.heightmap[5, 5] == 12


def test_perception_exact_on_clean_depth(scene):
    model, data, depth, cal = scene
    perceived = Perception(cal, RULE)(depth)
    np.testing.assert_array_equal(perceived.heightmap, true_heightmap_from_physics(model, data, RULE).heightmap)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_perception_within_one_cell_on_default_noise(scene, seed):
    model, data, depth, cal = scene
    truth = true_heightmap_from_physics(model, data, RULE).heightmap
    noisy = apply_noise(depth, cal.intrinsics, load_noise("default"), np.random.default_rng(seed))
    assert (noisy == 0).mean() > 0.01  # holes did happen
    err = np.abs(Perception(cal, RULE)(noisy).heightmap - truth)
    assert (err <= 1).mean() >= 0.98
    assert (err == 0).mean() >= 0.95


def test_high_noise_is_worse_but_bounded(scene):
    model, data, depth, cal = scene
    truth = true_heightmap_from_physics(model, data, RULE).heightmap
    noisy = apply_noise(depth, cal.intrinsics, load_noise("high"), np.random.default_rng(0))
    err = np.abs(Perception(cal, RULE)(noisy).heightmap - truth)
    assert (err <= 1).mean() >= 0.9


def test_cell_rule_levels():
    lv = RULE.levels
    # 7.5 mm under a level still reads it, 2.5 mm over reads the next; under 5 mm is the floor
    np.testing.assert_array_equal(lv(np.array([0.0, 0.0049, 0.0051, -0.004, 0.048, 0.0426, 0.0424, 0.106, 0.301])),
                                  [0, 0, 1, 0, 5, 5, 4, 11, 30])
    # three-box stacks 7 mm short (the common ones) read the grid's sum; 8 or 9 mm short read one lower
    np.testing.assert_array_equal(lv(np.array([0.263, 0.282, 2 * 0.097, 3 * 0.097])), [27, 28, 20, 29])
    with pytest.raises(HeightmapError, match="below_m"):
        CellRule((30, 30, 30), below_m=0.01)
    with pytest.raises(HeightmapError, match="floor_m"):
        CellRule((30, 30, 30), floor_m=-0.001)


def test_true_heightmap_of_a_tilted_box():
    # a 100 x 100 x 50 mm box rolled 30 deg about x: its top face is z = c_z + h_z / cos(a) + tan(a) (y - c_y)
    a = np.radians(30)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    c, h = np.array([0.15, 0.15, 0.06]), np.array([0.05, 0.05, 0.025])
    t = true_heightmap(Boxes(c[None], R[None], h[None]), RULE)
    sub = RULE.sub_m
    for i, j in [(75, 75), (60, 85), (90, 65), (75, 80)]:
        y = (j + 0.5) * sub
        assert t.sub_m[i, j] == pytest.approx(c[2] + h[2] / np.cos(a) + np.tan(a) * (y - c[1]), abs=1e-9)
    assert t.sub_m[5, 5] == 0.0 and t.sub_m[75, 20] == 0.0  # floor beside it
    # the cell height is the median over the cell: level of the surface at the cell centre (y = 0.155 m)
    assert t.heightmap[15, 15] == RULE.levels(np.array([c[2] + h[2] / np.cos(a) + np.tan(a) * 0.005]))[0]


def test_fill_holes_takes_the_low_side():
    h = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, np.nan, np.nan, 0.1], [0.05, np.nan, np.nan, 0.1], [0.05, 0.05, 0.1, 0.1]])
    f = fill_holes(h)
    assert not np.isnan(f).any() and np.all(f[1:3, 1:3] == 0.0)
    assert np.all(fill_holes(np.full((2, 2), np.nan)) == 0)


def test_holes_keep_the_height_last_seen(scene):
    """With the previous frame as prior, a hole takes the prior's height; every seen cell ignores the prior."""
    model, data, depth, cal = scene
    per = Perception(cal, RULE)
    first = per(depth)
    blind = depth.copy()
    v0, v1, u0, u1 = per.crop
    blind[v0 + 40 : v0 + 90, u0 + 60 : u0 + 130] = 0.0  # a dropout over part of the bin
    alone = per(blind)
    assert alone.filled.sum() >= 20
    prior = type(first)(first.heightmap, first.height_m + 0.02 * alone.filled, first.filled, first.seen_fraction)
    fused = per(blind, prior=prior)
    hole = alone.filled
    np.testing.assert_array_equal(fused.heightmap[hole], RULE.levels(prior.height_m)[hole])
    np.testing.assert_array_equal(fused.heightmap[~hole], alone.heightmap[~hole])
    with pytest.raises(CalibrationError, match="prior heightmap"):
        per(blind, prior=type(first)(first.heightmap[:5], first.height_m[:5], first.filled[:5], 1.0))


def test_sub_cell_statistic_choices(scene):
    model, data, depth, cal = scene
    truth = true_heightmap_from_physics(model, data, RULE).heightmap
    for stat in ("mean", "max"):  # both exact on clean depth
        np.testing.assert_array_equal(Perception(cal, RULE, sub_stat=stat)(depth).heightmap, truth)
    with pytest.raises(CalibrationError, match="choose one of mean, max"):
        Perception(cal, RULE, sub_stat="median")


def test_calibration_round_trip_and_file_perception(scene, tmp_path):
    model, data, depth, cal = scene
    np.testing.assert_allclose(cal.T_bin_cam[:3, 3], [0.15, 0.15, 1.0], atol=1e-9)
    np.testing.assert_allclose(cal.T_bin_cam[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-9)
    p = write_calibration(cal, tmp_path / "cal.json")
    back = load_calibration(p)
    np.testing.assert_allclose(back.T_bin_cam, cal.T_bin_cam)
    assert back.intrinsics == cal.intrinsics
    np.testing.assert_array_equal(Perception.from_file(p, RULE)(depth).heightmap, Perception(cal, RULE)(depth).heightmap)
    # a calibration 10 mm off in x shifts the box edges by a cell
    bad = json.loads(p.read_text())
    bad["T_bin_cam"][0][3] += 0.010
    p.write_text(json.dumps(bad))
    shifted = Perception.from_file(p, RULE)(depth).heightmap
    assert (shifted != Perception(cal, RULE)(depth).heightmap).sum() > 20


def test_a_fitted_lens_model_is_undone(scene):
    import dataclasses

    _, _, depth, cal = scene
    clean = Perception(cal, RULE)(depth).heightmap
    # a near-zero fitted distortion changes nothing; a strong one (8 % at the bin corners) moves box edges
    tiny = dataclasses.replace(cal, intrinsics=dataclasses.replace(cal.intrinsics, dist=(1e-5, 0.0, 0.0, 0.0, 0.0)))
    np.testing.assert_array_equal(Perception(tiny, RULE)(depth).heightmap, clean)
    strong = dataclasses.replace(cal, intrinsics=dataclasses.replace(cal.intrinsics, dist=(2.0, 0.0, 0.0, 0.0, 0.0)))
    assert (Perception(strong, RULE)(depth).heightmap != clean).sum() > 10


@pytest.mark.parametrize("mutate, match", [
    (None, "not found"),
    ("{oops", "not valid JSON"),
    ({"schema": "boxtwin.calibration/0"}, "expected 'boxtwin.calibration/1'"),
    ({"camera": {"width": 848}}, "'camera' needs"),
    ({"T_bin_cam": [[1, 0, 0], [0, 1, 0]]}, "4x4"),
    ({"T_bin_cam": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "not a rigid transform"),
    ({"T_bin_cam": [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, -1.0], [0, 0, 0, 1]]}, "not in front of the camera"),
])
def test_bad_calibration_files_give_one_line_errors(tmp_path, mutate, match):
    p = tmp_path / "cal.json"
    if isinstance(mutate, str):
        p.write_text(mutate)
    elif isinstance(mutate, dict):
        doc = json.loads(DEFAULT_CALIBRATION.read_text())
        doc.update(mutate)
        p.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match=match) as e:
        Perception.from_file(p, RULE)
    assert "\n" not in str(e.value)


def test_shipped_default_calibration_and_perception_in_the_cell():
    pytest.importorskip("twin.task")
    from eval.bench_perception import cell_scene

    # the LAYOUT put into the twin's cell and settled 0.3 s under gravity with the arm at home
    m, d, camera = cell_scene(BS, [Placed(SKU[s].size_mm, x, y, r, z) for s, x, y, r, z in LAYOUT], settle_s=0.3)
    live = calibration_from_model(m, d, camera=camera)
    shipped = load_calibration()
    np.testing.assert_allclose(shipped.T_bin_cam, live.T_bin_cam, atol=1e-6)
    assert shipped.intrinsics == live.intrinsics
    with CameraRenderer(m, camera) as cam:
        depth = cam.depth(d)
    truth = true_heightmap_from_physics(m, d, RULE).heightmap
    np.testing.assert_array_equal(truth, _expected_grid())
    np.testing.assert_array_equal(Perception(shipped, RULE)(depth).heightmap, truth)
    noisy = apply_noise(depth, shipped.intrinsics, load_noise("default"), np.random.default_rng(0))
    assert (np.abs(Perception(shipped, RULE)(noisy).heightmap - truth) <= 1).mean() >= 0.98


def test_opening_removes_specks_and_keeps_box_heightmaps():
    from twin.perception import open_levels

    h = np.zeros((12, 12), np.int64)
    h[1:7, 1:8] = 3  # a box top
    h[3:10, 5:12] = 5  # a higher box over part of it: a 1-cell-wide visible strip of the lower one remains
    h[0, 0] = 0
    assert np.array_equal(open_levels(h), h)
    noisy = h.copy()
    noisy[10, 1] = 1  # an isolated floor cell one level up
    noisy[11, 3:5] = 1  # a 1x2 speck
    assert np.array_equal(open_levels(noisy), h)


@pytest.mark.parametrize("frame, needle", [
    (lambda d: np.zeros_like(d), "sees 0.0 %"),
    (lambda d: np.full_like(d, np.nan), "sees 0.0 %"),
    (lambda d: np.full_like(d, np.inf), "sees 0.0 %"),
    (lambda d: d * 1000.0, "not in metres"),
])
def test_blind_or_wrong_unit_frame_raises_instead_of_an_empty_bin(scene, frame, needle):
    """A dead camera, a frame of NaN / inf, or depth in mm: CameraFailure, with or without a prior (never the
    prior handed back, never an empty bin)."""
    from twin.perception import CameraFailure

    _, _, depth, cal = scene
    per = Perception(cal, RULE)
    good = per(depth)
    assert good.seen_fraction > 0.5 and good.heightmap.max() > 0
    for prior in (None, good):
        with pytest.raises(CameraFailure, match=needle):
            per(frame(depth), prior=prior)


def test_camera_failure_ends_the_episode_as_camera_failed(monkeypatch):
    """In the twin, a camera that goes blind mid-episode ends it as `camera_failed`, with the measured share."""
    from eval import real_sim
    from twin import camera

    args = real_sim.build_parser().parse_args(["--policy", "heuristic", "--max-boxes", "4", "--workers", "1", "--noise", "none"])
    args.episodes = 1
    setup = real_sim.make_setup(args)
    calls = {"n": 0}
    real = camera.CameraRenderer.depth

    def failing(self, data):
        calls["n"] += 1
        d = real(self, data)
        return d if calls["n"] < 2 else np.zeros_like(d)

    monkeypatch.setattr(camera.CameraRenderer, "depth", failing)
    pol = real_sim.build_policy("heuristic", setup, 0, None, "cpu", {})
    res = real_sim.run_episode(setup, "heuristic", pol, 0, real_sim.Recorder(None))
    assert res.end == "camera_failed" and "sees 0.0 %" in res.end_detail
    assert len(res.steps) == 1 and res.steps[0].outcome == "placed"
    assert real_sim.summarise([res])["ends"] == {"camera_failed": 1}


def test_fusing_frames_of_a_still_scene(scene):
    """A stack of frames is fused by the per-sub-cell median: copies of one frame read as that frame; five frames
    of high noise drawn afresh read far better than any one of them (measured: 67-69 % of cells exact alone, 94 %
    fused; with the opening 74-79 % and 98 %, cells read too high 6-9 % and 0.7 %)."""
    model, data, depth, cal = scene
    truth = true_heightmap_from_physics(model, data, RULE).heightmap
    rng = np.random.default_rng(0)
    frames = np.stack([apply_noise(depth, cal.intrinsics, load_noise("high"), rng) for _ in range(5)])
    p = Perception(cal, RULE)
    np.testing.assert_array_equal(p(np.stack([frames[0]] * 3)).height_m, p(frames[0]).height_m)
    alone = max((p(f).heightmap == truth).mean() for f in frames)
    assert alone < 0.72 and (p(frames).heightmap == truth).mean() > 0.92
    po = Perception(cal, RULE, opening=True)
    assert (po(frames).heightmap == truth).mean() > 0.97 and (po(frames).heightmap > truth).mean() < 0.015
    with pytest.raises(CalibrationError, match="stack"):
        p(frames[None])


def test_plan_anchor_reads_a_bulged_top_at_its_planned_level():
    """A 50 mm carton bulged to 53.5 mm reads a level up by the rule; with the plan's expected map and a 4 mm
    anchor it reads its planned 5 levels. A box the plan does not know (expected 0) still reads as seen, and an
    anchor of half a cell is refused."""
    w, l, _ = SKU["R16-14-05"].size_mm
    _, _, depth, cal = _render([Placed((w, l, 53.5), 0, 0, 0, 0.0), Placed(SKU["R12-12-05"].size_mm, 16, 16, 0, 0.0)])
    expected = np.zeros((30, 30), np.int64)
    expected[0:16, 0:14] = 5
    plain = Perception(cal, RULE)(depth).heightmap
    assert (plain[1:15, 1:13] == 6).all()  # the bulged top reads a level up
    anchored = Perception(cal, RULE, anchor_m=0.004)(depth, expected=expected).heightmap
    assert (anchored[0:16, 0:14] == 5).all()
    np.testing.assert_array_equal(anchored[16:28, 16:28], plain[16:28, 16:28])
    assert (anchored[17:27, 17:27] == 5).all()
    np.testing.assert_array_equal(Perception(cal, RULE, anchor_m=0.004)(depth).heightmap, plain)  # no plan: the rule
    with pytest.raises(CalibrationError, match="anchor_m"):
        Perception(cal, RULE, anchor_m=0.005)


def test_anchor_regions_read_each_region_as_one_surface():
    """A region of the plan's map reads one level: its median's (the expected level where the median is within the
    anchor, else the rule's), for the cells within the band of the median; a cell further off keeps its reading."""
    c = RULE.cell_m
    expected = np.zeros((30, 30), np.int64)
    expected[0:16, 0:14] = 6  # a carton planned 6 levels high
    expected[20:30, 0:10] = 5  # another, 5 levels
    h = np.zeros((30, 30))
    rng = np.random.default_rng(0)
    h[0:16, 0:14] = 0.0640 + rng.normal(0, 0.002, (16, 14))  # 4 mm over its plan, noise straddles the 4.9 mm edge
    h[20:30, 0:10] = 0.0560 + rng.normal(0, 0.001, (10, 10))  # 6 mm over: past the anchor, the rule reads 6
    h[20, 9] = 0.110  # a box on top that the plan does not know
    h[16, 4:8] = 0.0075  # floor cells beside the carton: edge noise, level 1 by the rule
    per_cell = RULE.levels(h)
    near = np.abs(h - expected * c) <= 0.0049
    per_cell = np.where(near, expected, per_cell)
    assert (per_cell[0:16, 0:14] == 7).any() and (per_cell[0:16, 0:14] == 6).any()  # the patchwork
    out = anchor_regions(h, per_cell, expected, RULE, 0.0049, 0.010)
    assert (out[0:16, 0:14] == 6).all()
    assert (out[20:30, 0:10][h[20:30, 0:10] < 0.1] == 6).all() and out[20, 9] == RULE.levels(np.array(0.110))
    assert (out[16:20] == 0).all() and (out[:, 14:] == 0).all()
    np.testing.assert_array_equal(anchor_regions(h, per_cell, expected, RULE, 0.0049, 0.0005)[0:16, 0:14] == 6,
                                  (np.abs(h - np.median(h[0:16, 0:14])) <= 0.0005)[0:16, 0:14] | (per_cell[0:16, 0:14] == 6))


def test_region_anchor_reads_a_noisy_bulged_top_as_one_level():
    """Rendered: a carton bulged 4.6 mm over its 5 planned levels under high noise, 5 frames fused. The per-cell
    anchor leaves cells of its top a level up; the region anchor reads the whole top at 5, and the unplanned
    box beside it as the plain reading does. The band needs the anchor, and stays under two cells."""
    w, l, _ = SKU["R16-14-05"].size_mm
    _, _, depth, cal = _render([Placed((w, l, 54.6), 0, 0, 0, 0.0), Placed(SKU["R12-12-05"].size_mm, 16, 16, 0, 0.0)])
    rng = np.random.default_rng(3)
    frames = np.stack([apply_noise(depth, cal.intrinsics, load_noise("high"), rng) for _ in range(5)])
    expected = np.zeros((30, 30), np.int64)
    expected[0:16, 0:14] = 5
    cell = Perception(cal, RULE, anchor_m=0.0049)(frames, expected=expected).heightmap
    region = Perception(cal, RULE, anchor_m=0.0049, region_m=0.010)(frames, expected=expected).heightmap
    assert (cell[1:15, 1:13] == 6).sum() >= 3
    assert (region[1:15, 1:13] == 5).all()
    np.testing.assert_array_equal(region[17:27, 17:27], cell[17:27, 17:27])  # no plan there: its own reading
    assert (region[17:27, 17:27] == 5).mean() > 0.9
    with pytest.raises(CalibrationError, match="region_m"):
        Perception(cal, RULE, anchor_m=0.0049, region_m=0.020)
    assert plan_region_mm(10.0, None, 4.9) == 10.0 and plan_region_mm(10.0, None, 0.0) == 0.0
    with pytest.raises(ValueError, match="needs the plan anchor"):
        plan_region_mm(10.0, 5.0, 0.0)
