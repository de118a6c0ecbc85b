"""mink IK and servo execution: reach of the bin's corner cells, wall clearance, tracking, speed."""
import mujoco
import numpy as np
import pytest

from agents.boxes import load_box_set
from twin.arm import HOME
from twin.motion import ArmIK, build_ik_model, min_jerk, tool_down

BS = load_box_set("env2r")
W, L, H = BS.bin_size
C = BS.cell_mm / 1000


@pytest.fixture(scope="module")
def ik():
    return ArmIK(build_ik_model(BS.bin_size, BS.cell_mm))


def corner_targets():
    """tcp on the top face of the largest box (16x16 cells) in each corner, on the floor and with its
    top at the bin's top level (H cells)."""
    w = max(s.cells[0] for s in BS.skus)
    d_min = min(s.cells[2] for s in BS.skus) * C
    out = []
    for cx in ((w / 2) * C, (W - w / 2) * C):
        for cy in ((w / 2) * C, (L - w / 2) * C):
            out += [(cx, cy, d_min), (cx, cy, H * C)]
    return out


def test_ik_reaches_corner_cells_floor_and_top(ik):
    m = ik.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    o = d.site_xpos[m.site("bin_origin").id].copy()
    arm = [m.geom(n).id for n in ("ur5e/forearm_collision", "ur5e/wrist_1_collision", "ur5e/wrist_2_collision",
                                  "ur5e/wrist_3_collision", "ur5e/suction_gripper/tube_collision")]
    walls = [m.geom(n).id for n in ("bin_wall_near", "bin_wall_far", "bin_wall_left", "bin_wall_right")]
    ik.solve_times.clear()
    for t in corner_targets():
        ik.set_q(HOME)
        above = o + [t[0], t[1], H * C + 0.15]
        assert ik.solve(above, tool_down(np.pi / 2), max_iters=400).converged
        r = ik.solve(o + np.asarray(t), tool_down(np.pi / 2), max_iters=400)
        assert r.converged, (t, r)
        assert r.pos_err < 1e-4 and r.rot_err < 1e-3
        d.qpos[:] = r.q
        mujoco.mj_forward(m, d)
        for a in arm:
            for w in walls:
                assert mujoco.mj_geomDistance(m, d, a, w, 0.05, None) > 0.0  # no arm part inside a wall
    assert np.mean(ik.solve_times) < 5e-3


def test_min_jerk_profile():
    assert min_jerk(0) == 0 and min_jerk(1) == 1 and min_jerk(0.5) == pytest.approx(0.5)
    s = np.linspace(0, 1, 101)
    assert np.all(np.diff([min_jerk(x) for x in s]) >= 0)


def test_servos_track_a_cartesian_move():
    from twin.task import PackingTwin
    tw = PackingTwin(seed=0, max_boxes=1, sequence=[0])
    ex = tw.exec
    p0, yaw = ex.tcp_target_now()
    target = p0 + [-0.25, 0.2, -0.1]
    path_err = []
    ex.on_step = lambda d: path_err.append(np.linalg.norm(np.cross(d.site_xpos[tw.h.tcp] - p0, (target - p0) / np.linalg.norm(target - p0))))
    assert ex.move(target, yaw + 0.3) == "done"
    ex.wait_servo()
    assert np.linalg.norm(tw.d.site_xpos[tw.h.tcp] - target) < 5e-4
    assert max(path_err) < 3e-3        # stays within 3 mm of the straight line at 0.8 m/s peak
    R = tw.d.site_xmat[tw.h.tcp].reshape(3, 3)
    assert R[:, 2] @ [0, 0, -1] > np.cos(np.deg2rad(0.2))


def test_speed_scale_is_validated():
    with pytest.raises(ValueError, match="speed_scale"):
        ArmIK(build_ik_model(), speed_scale=0)


def test_motion_overrides_parse_and_refuse():
    from twin.motion import MotionSpec, motion_overrides, motion_spec

    got = motion_overrides(["nudge_margin=1", "max_nudges=0", "press=0"])
    assert got == {"nudge_margin": 1.0, "max_nudges": 0, "press": 0.0} and isinstance(got["max_nudges"], int)
    assert motion_spec(got) == MotionSpec(nudge_margin=1.0, max_nudges=0, press=0.0) and motion_spec() == MotionSpec()
    for bad, msg in ((["max_nudges=1.5"], "max_nudges=1.5: a whole number >= 0 is needed"),
                     (["nudge=-0.001"], "nudge=-0.001: a finite value >= 0 is needed"),
                     (["settle=inf"], "settle=inf: a finite value >= 0 is needed"),
                     (["ik_dt=0"], "ik_dt=0: a finite value > 0 is needed"),
                     (["nudge=1", "nudge=2"], "nudge is given twice")):
        with pytest.raises(ValueError) as e:
            motion_overrides(bad)
        assert str(e.value) == msg
