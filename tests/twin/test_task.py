"""The composer task: episode set-up, arrival jitter, parking, outcomes."""
import mujoco
import numpy as np
import pytest

from twin.arm import HOME
from twin.outcome import Outcome, PlacementResult, Tally, Tolerance, classify, yaw_error
from twin.props import Arrival
from twin.task import PackingTask, PackingTwin, make_environment


def test_environment_reset_gives_home_and_parked_boxes():
    env = make_environment("env2r", seed=0, max_boxes=4)
    ts = env.reset()
    np.testing.assert_allclose(ts.observation["ur5e/joint_positions"], HOME, atol=1e-6)
    task, m, d = env.task, env.physics.model.ptr, env.physics.data.ptr
    h = task.handles
    assert len(task.sequence) == 4 and all(s.sku for s in task.sequence)
    z = [d.qpos[h.box_qadr[i] + 2] for i in range(4)]
    for _ in range(250):
        mujoco.mj_step(m, d)
    assert np.allclose(z, [d.qpos[h.box_qadr[i] + 2] for i in range(4)])  # parked boxes float still
    assert (m.geom_contype[h.box_geom] == 0).all()


def test_box_sizes_and_masses_come_from_the_catalogue():
    env = make_environment("env2r", seed=1, max_boxes=3)
    env.reset()
    m, task = env.physics.model.ptr, env.task
    for i, sku in enumerate(task.sequence):
        g = task.handles.box_geom[i]
        np.testing.assert_allclose(2000 * m.geom_size[g], sku.size_mm)
        assert m.body_mass[task.handles.box_body[i]] == pytest.approx(sku.mass_g / 1000)
        assert m.geom_friction[g][0] == pytest.approx(task.box_set.friction)


def test_arrival_jitter_stays_in_its_ranges():
    arr = Arrival(xy_m=0.01, yaw_rad=np.deg2rad(5))
    tw = PackingTwin(seed=2, max_boxes=6, arrival=arr)
    site = tw.d.site_xpos[tw.h.pick_site].copy()
    yaws = []
    for _ in range(6):
        s = tw.present_next()
        p, R = tw.box_pose(s)
        assert np.all(np.abs(p[:2] - site[:2]) <= 0.01 + 1e-9)
        yaws.append(np.arctan2(R[1, 0], R[0, 0]))
        tw.task.park(tw.m, tw.d, s)
    assert np.max(np.abs(yaws)) <= np.deg2rad(5) + 1e-9 and np.std(yaws) > 0


def test_side_distribution_sets_are_refused():
    with pytest.raises(ValueError, match="env2r"):
        PackingTask("env2")


def test_place_rejects_actions_outside_the_bin():
    tw = PackingTwin(seed=0, max_boxes=1, sequence=[0])
    tw.present_next()
    assert tw.pick() is None
    with pytest.raises(ValueError, match="outside"):
        tw.place((0, 25, 0))


def test_classify_and_tally():
    tol = Tolerance()
    assert classify(0.001, 0.001, 0.0, 0.0, True, tol) is Outcome.PLACED
    assert classify(0.008, 0.0, 0.0, 0.0, True, tol) is Outcome.OFF_TARGET
    assert classify(0.0, 0.0, np.deg2rad(45), 0.0, True, tol) is Outcome.TOPPLED
    assert classify(0.0, 0.0, 0.0, 0.0, False, tol) is Outcome.OUTSIDE_BIN
    assert classify(0.0, 0.0, 0.0, 0.1, True, tol) is Outcome.NOT_RESTING
    assert classify(0.0, 0.0, 0.0, 0.0, True, tol, disturbance=0.01) is Outcome.DISTURBED
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # yaw 90 deg
    assert yaw_error(R, np.pi / 2, False) == pytest.approx(0)
    assert yaw_error(R, 0.0, True) == pytest.approx(0)        # square box: 90 deg is the same placement
    assert yaw_error(R, 0.0, False) == pytest.approx(np.pi / 2)
    t = Tally()
    t.add(PlacementResult(Outcome.PLACED, 0, (0, 0, 0), pos_err_mm=1.0, yaw_err_deg=0.1))
    t.add(PlacementResult(Outcome.DROPPED, 1, (0, 0, 0)))
    s = t.summary()
    assert s["n"] == 2 and s["success_rate"] == 0.5 and s["counts"]["dropped"] == 1 and s["median_pos_err_mm"] == 1.0


def test_camera_observables_render_depth_and_rgb():
    env = make_environment("env2r", seed=0, max_boxes=1, camera_observables=True)
    obs = env.reset().observation
    depth, rgb = obs["depth"], obs["rgb"]
    assert depth.shape == (480, 848) and rgb.shape == (480, 848, 3)
    # the bin floor 1 m under the camera fills the image centre
    assert abs(float(depth[240, 424]) - 1.0) < 0.01


def test_composer_step_drives_the_servos():
    env = make_environment("env2r", seed=0, max_boxes=1)
    env.reset()
    target = HOME + np.array([0.1, 0, 0, 0, 0, 0])
    for _ in range(100):  # 1 s at the 10 ms control step
        ts = env.step(target)
    np.testing.assert_allclose(ts.observation["ur5e/joint_positions"], target, atol=2e-3)


def test_a_box_released_over_an_edge_topples():
    """A 16 x 16 box whose footprint is 5 of its 16 cells over a 16 x 16 x 10 box tips off the edge: toppled."""
    tw = PackingTwin(seed=1, max_boxes=3, sequence=[4, 10, 0])
    c, o = tw.c, tw.bin_origin
    tw.task.place_directly(tw.m, tw.d, 0, o + np.array([8 * c, 8 * c, 0.049]), 0.0)
    mujoco.mj_forward(tw.m, tw.d)
    tw.placed.append(0)
    for _ in range(200):
        mujoco.mj_step(tw.m, tw.d)
    tw.current = tw.task.present_box(tw.m, tw.d, tw.rng)
    assert tw.pick() is None
    r = tw.place((0, 11, 0), support_cells=10)
    assert r.outcome is Outcome.TOPPLED and r.tilt_deg > 20.0


def test_a_box_out_of_reach_is_ik_failed():
    tw = PackingTwin(seed=1, max_boxes=2, sequence=[0, 0])
    s = tw.present_next()
    tw.task.place_directly(tw.m, tw.d, s, np.array([2.5, 0.0, 0.05]), 0.0)  # 2.5 m out: beyond the UR5e's 0.85 m
    mujoco.mj_forward(tw.m, tw.d)
    r = tw.pick()
    assert r is not None and r.outcome is Outcome.IK_FAILED and "approach" in r.detail


@pytest.mark.parametrize("overlap_mm", [0.3, 1.0])
def test_contact_escape_reports_direction_and_overlap_depth(overlap_mm):
    """A box pressed into the x = 0 wall by overlap_mm: the escape is +x, sideways, with the overlap depth
    (the guarded descent shifts by that + MotionSpec.nudge_margin, at most MotionSpec.nudge)."""
    tw = PackingTwin(seed=1, max_boxes=1, sequence=[4])
    c, o = tw.c, tw.bin_origin
    g = int(tw.h.box_geom[0])
    half = tw.m.geom_size[g]
    tw.task.place_directly(tw.m, tw.d, 0, o + np.array([half[0] - overlap_mm * 1e-3, 8 * c, half[2] + 0.01]), 0.0)
    mujoco.mj_forward(tw.m, tw.d)
    away, side, depth = tw._away_from_contacts(g)
    np.testing.assert_allclose(away, [1.0, 0.0], atol=1e-9)
    assert side and depth == pytest.approx(overlap_mm * 1e-3, abs=1e-5)
    tw.task.place_directly(tw.m, tw.d, 0, o + np.array([8 * c, 8 * c, half[2] + 0.01]), 0.0)
    mujoco.mj_forward(tw.m, tw.d)
    assert tw._away_from_contacts(g) == (None, False, 0.0)  # touching nothing
