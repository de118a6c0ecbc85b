"""calibration.run end to end (small capture counts): the file it writes, perception reading it, and bad input."""
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from calibration.run import main
from twin.perception import CalibrationError as FileError
from twin.perception import load_calibration



@pytest.fixture(scope="module")
def written(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    out = d / "cal.json"
    assert main(["--out", str(out), "--views", "12", "--poses", "10", "--frames", "2", "--seed", "1",
                 "--save-captures", str(d / "captures")]) == 0
    return out


def test_saved_captures_calibrate_to_the_same_file(written, tmp_path):
    """The twin's captures on disk (PNG, .npy, poses) give the estimates the in-process run gave, to the bit:
    the path a real cell's captures take."""
    from calibration import captures

    cap = captures.load(written.parent / "captures")
    assert (len(cap.intrinsic_images), len(cap.bin_images), len(cap.bin_depth), len(cap.handeye_images)) == (12, 2, 2, 10)
    again = tmp_path / "from_captures.json"
    assert main(["--captures", str(written.parent / "captures"), "--out", str(again)]) == 0
    a, b = json.loads(written.read_text()), json.loads(again.read_text())
    assert b["source"] == "captures (twin)" and b["noise"] is None
    for k in ("fx", "fy", "cx", "cy"):
        assert b["camera"][k] == a["camera"][k], k
    assert np.array_equal(b["T_bin_cam"], a["T_bin_cam"]) and np.array_equal(b["T_base_cam"], a["T_base_cam"])
    assert b["residuals"]["T_base_cam"]["vs_T_base_bin_T_bin_cam_mm"] == a["residuals"]["T_base_cam"]["vs_T_base_bin_T_bin_cam_mm"]


def test_bad_captures_give_one_line_errors(written, tmp_path, capsys):
    import shutil

    assert main(["--captures", str(tmp_path), "--out", str(tmp_path / "x.json")]) == 2
    assert "no captures.json there" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(written.parent / "captures", broken)
    (broken / "handeye_003.png").unlink()
    assert main(["--captures", str(broken), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("handeye_003.png is missing or not an image") and "\n" not in err
    assert not (tmp_path / "x.json").exists()


def test_file_is_complete_and_within_targets(written):
    doc = json.loads(written.read_text())
    assert doc["schema"] == "boxtwin.calibration/1" and doc["source"] == "twin" and doc["created"]
    t = doc["residuals"]["vs_twin_truth"]
    assert abs(t["fx_rel"]) < 0.005 and abs(t["fy_rel"]) < 0.005
    assert t["T_bin_cam_mm"] < 3.0 and t["T_bin_cam_deg"] < 0.3  # default noise
    assert t["T_base_cam_mm"] < 3.0 and t["T_base_cam_deg"] < 0.3
    assert all(abs(v) < 0.2 for v in t["noise_rel"].values() if v is not None)
    assert doc["inputs"]["intrinsics"]["views_used"] >= 10 and doc["inputs"]["T_base_cam"]["poses_used"] >= 10
    assert doc["residuals"]["T_base_cam"]["vs_T_base_bin_T_bin_cam_mm"] < 3.0
    assert set(doc["noise"]) >= {"subpixel", "disparity_step_px", "depth_unit_m", "speckle_dropout", "edge_dropout"}


def test_perception_reads_it(written):
    from twin.noise import NoiseSpec

    cal = load_calibration(written)
    assert cal.T_base_cam is not None and cal.intrinsics.width == 848
    assert all(d == 0.0 for d in cal.intrinsics.dist)  # rectified depth stream: perception needs zero distortion
    NoiseSpec.from_dict(cal.noise)  # the noise block uses the twin's noise keys


def test_perception_with_the_estimated_calibration_sees_the_exact_heightmap(written):
    # the rendering camera keeps its true intrinsics; perception deprojects with the estimated ones
    from calibration.sensitivity import scene
    from twin.noise import apply_noise, load_noise
    from twin.perception import Perception

    _, rule, true_hm, truth, exact = scene()
    per = Perception(load_calibration(written), rule)
    assert np.mean(per(exact).heightmap != true_hm) <= 0.02
    noisy = apply_noise(exact, truth.intrinsics, load_noise("default"), np.random.default_rng(0))
    assert np.mean(np.abs(per(noisy).heightmap - true_hm) <= 1) >= 0.98


def test_bad_arguments_give_one_line_and_exit_2(tmp_path, capsys):
    assert main(["--out", str(tmp_path / "x.json"), "--views", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("calibration.run:") and "--views >= 10" in err[0]
    assert not (tmp_path / "x.json").exists()


def test_unknown_noise_is_refused(tmp_path):
    assert main(["--out", str(tmp_path / "x.json"), "--noise", "loud"]) == 2


def test_missing_and_malformed_files_give_one_line_errors(tmp_path):
    with pytest.raises(FileError, match="not found.*calibration.run --out") as e:
        load_calibration(tmp_path / "none.json")
    assert "\n" not in str(e.value)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FileError, match="not valid JSON"):
        load_calibration(bad)
    doc = {"schema": "boxtwin.calibration/1", "camera": {"width": 848, "height": 480, "fx": 1, "fy": 1, "cx": 0, "cy": 0},
           "T_bin_cam": np.eye(3).tolist()}
    bad.write_text(json.dumps(doc))
    with pytest.raises(FileError, match="4x4"):
        load_calibration(bad)
