"""The rim tracker (twin.bin_pose): it finds a drifted T_bin_cam from the bin's rim and leaves an exact one alone."""
import numpy as np
import pytest

from calibration.sensitivity import perturb, scene
from twin.bin_pose import TrackingPerception, fit_bin_pose
from twin.noise import apply_noise, load_noise
from twin.perception import Perception


@pytest.fixture(scope="module")
def cell():
    _, rule, true_hm, truth, exact = scene(0)
    depth = apply_noise(exact, truth.intrinsics, load_noise("default"), np.random.default_rng(0))
    return rule, true_hm, truth, depth


def _pose_error(T_est, T_true, mid=(0.15, 0.15, 0.0)):
    """(mm the bin floor's centre is off, deg of rotation) between two T_bin_cam."""
    E = T_est @ np.linalg.inv(T_true)
    m = np.asarray(mid)
    mm = 1e3 * np.linalg.norm(E[:3, :3] @ m + E[:3, 3] - m)
    deg = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
    return mm, deg


@pytest.mark.parametrize("kind,amount", [("shift_x", 5.0), ("shift_x", 10.0), ("shift_z", 5.0), ("tilt", 1.0),
                                         ("tilt", 2.0), ("yaw", 1.0)])
def test_fit_recovers_the_perturbation(cell, kind, amount):
    rule, true_hm, truth, depth = cell
    T = perturb(truth.T_bin_cam, kind, amount)
    cal = _with_T(truth, T)
    before = _pose_error(T, truth.T_bin_cam)
    fit = fit_bin_pose(depth, cal)
    assert fit.ok, fit.reason
    assert fit.significant()
    mm, deg = _pose_error(fit.correction @ T, truth.T_bin_cam)
    assert mm < 0.8 and deg < 0.06, (before, (mm, deg), fit)
    # perception through the corrected calibration reads the scene as the exact one does
    tp = TrackingPerception(cal, rule)
    if kind != "yaw":  # 1 deg about the optical axis moves the bin's corners ~2.6 mm: no cell changes
        assert np.mean(Perception(cal, rule)(depth).heightmap != true_hm) > 0.05
    assert np.mean(tp(depth).heightmap != true_hm) < 0.002
    assert tp.corrections == 1


def test_exact_calibration_is_left_alone(cell):
    rule, true_hm, truth, depth = cell
    fit = fit_bin_pose(depth, truth)
    assert fit.ok and not fit.significant(), fit
    assert max(abs(v) for v in fit.shift_mm) < 0.5 and fit.tilt_deg < 0.05 and abs(fit.yaw_deg) < 0.05
    assert abs(fit.size_mm[0] - 320) < 3 and abs(fit.size_mm[1] - 320) < 3
    tp = TrackingPerception(truth, rule)
    out, ref = tp(depth), Perception(truth, rule)(depth)
    assert tp.corrections == 0 and tp.calibration is truth
    assert np.array_equal(out.heightmap, ref.heightmap) and np.array_equal(out.height_m, ref.height_m)


def test_a_covered_rim_refuses_the_fit_and_keeps_the_calibration(cell):
    rule, _, truth, depth = cell
    blind = depth.copy()
    blind[:, : blind.shape[1] // 2] = 0  # half the image (two walls' worth of rim) gives no return
    T = perturb(truth.T_bin_cam, "shift_x", 5.0)
    cal = _with_T(truth, T)
    fit = fit_bin_pose(blind, cal)
    assert not fit.ok and "rim" in fit.reason
    tp = TrackingPerception(cal, rule, min_seen=0.05)
    tp(blind)
    assert tp.corrections == 0 and np.array_equal(tp.calibration.T_bin_cam, T)


def _with_T(cal, T):
    from dataclasses import replace

    return replace(cal, T_bin_cam=T)
