"""Calibrate the twin's D435i and UR5e from rendered images, with the estimators a real cell runs.

    python -m calibration.run --out FILE [--noise default] [--seed 0] [--views 20] [--frames 5] [--poses 12]

Steps (each from captures in the twin, never from its ground truth):
1. intrinsics of the depth camera from IR views of the handheld ChArUco board (cv2.calibrateCamera);
2. T_bin_cam from the bin board lying at its known place in the bin (solvePnP + board-face depth);
3. T_base_cam by hand-eye with the tool board moved through poses by mink IK (cv2.calibrateHandEye + refinement),
   checked against T_base_bin * T_bin_cam from the cell layout;
4. depth-noise parameters from depth frames of the empty bin floor, box tops and a held plate at several
   distances (calibration.depth_noise).
Writes one ``boxtwin.calibration/1`` file (twin.perception reads it) with every value, residual and input count,
and, because the source is the twin, each estimate's error against the twin's truth under residuals.vs_twin_truth.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose a backend

import datetime as dt
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from calibration import capture, frames
from calibration.board import get_spec
from calibration.cell import build_cell
from calibration.depth_noise import FlatRegion, fit_depth_noise
from calibration.detect import BoardDetector
from calibration.errors import CalibrationError
from calibration.extrinsics import camera_to_bin, solve_board_pose
from calibration.handeye import calibrate_hand_eye
from calibration.intrinsics import calibrate_intrinsics
from twin.camera import Intrinsics
from twin.noise import NoiseError, NoiseSpec, load_noise
from twin.perception import Calibration, write_calibration

# Box tops for the noise fit: catalogue SKUs 0 (118 x 118 x 48 mm) and 4 (158 x 158 x 98 mm) side by side.
NOISE_BOXES = ((0, (0.070, 0.070)), (4, (0.210, 0.210)))
PLATE_DISTANCES_M = (0.45, 0.55, 0.65)  # the handheld board's markers decode to ~0.7 m
FLOOR_INSET_M = 0.020
TOP_INSET_M = 0.010
EDGE_BAND_PX = 3  # margin of the step-search band beyond a box's inset top outline
# Keys the flat-region fit cannot observe: taken from the datasheet preset (assets/d435i/noise.json "default").
UNFITTED_KEYS = ("baseline_m", "min_z_m", "max_z_m", "stereo_occlusion", "edge_jump_m", "edge_width_px")


def _rel(est: float, true: float) -> float | None:
    return None if true == 0 else float(est / true - 1.0)


def step_intrinsics(views: int, rng: np.random.Generator, log, image_noise=None, keep=None) -> tuple[object, Intrinsics]:
    with build_cell(handheld_board="handheld") as cell:
        images = capture.intrinsic_views(cell, "handheld", views, rng, image_noise)
        if keep is not None:
            keep["intrinsic_images"] = images
        res = calibrate_intrinsics(images, get_spec("handheld"), distortion="none")
        truth = cell.intrinsics()
    i = res.intrinsics
    log(f"intrinsics  fx {i.fx:.2f} ({_rel(i.fx, truth.fx) * 100:+.3f} %)  fy {i.fy:.2f} ({_rel(i.fy, truth.fy) * 100:+.3f} %)"
        f"  cx {i.cx:.2f} ({i.cx - truth.cx:+.2f} px)  cy {i.cy:.2f} ({i.cy - truth.cy:+.2f} px)  "
        f"RMS {res.rms_px:.3f} px  {res.n_views}/{res.n_images} views")
    return res, truth


def step_extrinsics(intr: Intrinsics, noise: NoiseSpec | None, n_frames: int, rng: np.random.Generator, log,
                    image_noise=None, keep=None):
    spec = get_spec("bin")
    with build_cell(bin_board="bin") as cell:
        capture.park_arm(cell)
        ir = [capture.ir_image(cell, image_noise) for _ in range(n_frames)]
        depth = capture.depth_frames(cell, n_frames, noise, rng)
        if keep is not None:
            keep.update(bin_images=ir, bin_depth=depth, T_bin_board=cell.T_bin_board)
        res = camera_to_bin(ir, spec, intr, cell.T_bin_board, depth_frames=depth)
        truth = cell.T_bin_cam()
    e, e0 = frames.pose_error(res.T_bin_cam, truth), frames.pose_error(res.T_bin_cam_pnp, truth)
    log(f"T_bin_cam   {res.method}: {e.translation_mm:.3f} mm {e.rotation_deg:.4f} deg from truth "
        f"(corners only: {e0.translation_mm:.2f} mm {e0.rotation_deg:.3f} deg)  RMS {res.rms_px:.3f} px, "
        f"depth {res.depth_rms_m * 1000:.2f} mm on {res.n_depth_px} px")
    return res, truth, e, e0


def step_handeye(intr: Intrinsics, T_bin_cam: np.ndarray, poses: int, rng: np.random.Generator, log,
                 image_noise=None, keep=None):
    with build_cell(tool_board="tool") as cell:
        cap = capture.handeye_views(cell, poses, rng, image_noise=image_noise)
        res = calibrate_hand_eye(cap.images, cap.T_base_flange, get_spec("tool"), intr)
        T_base_bin = frames.inv(cell.T_world_base()) @ cell.T_world_bin()  # cell layout (robot -> bin)
        truth = frames.inv(cell.T_world_base()) @ cell.T_world_cam()
    if keep is not None:
        keep.update(handeye_images=cap.images, T_base_flange=cap.T_base_flange, T_base_bin=T_base_bin)
    e = frames.pose_error(res.T_base_cam, truth)
    cons = frames.pose_error(res.T_base_cam, T_base_bin @ T_bin_cam)
    log(f"T_base_cam  hand-eye: {e.translation_mm:.3f} mm {e.rotation_deg:.4f} deg from truth; vs layout*T_bin_cam "
        f"{cons.translation_mm:.3f} mm {cons.rotation_deg:.4f} deg; {res.n_used}/{res.n_poses} poses "
        f"({cap.ik_failures} IK failures, {cap.board_hidden} with the board hidden), RMS {res.refined_rms_px:.3f} px")
    return res, cap, e, cons, T_base_bin


def step_noise(intr: Intrinsics, T_bin_cam: np.ndarray, noise: NoiseSpec | None, n_frames: int,
               rng: np.random.Generator, log):
    if noise is None:
        log("noise       skipped (--noise none: the depth is exact, there is nothing to fit)")
        return None
    skus = [s for s, _ in NOISE_BOXES]
    regions = []
    T_cam_bin = frames.inv(T_bin_cam)
    shape = (intr.height, intr.width)

    def project(P_bin):
        P = (T_cam_bin[:3, :3] @ np.asarray(P_bin).T).T + T_cam_bin[:3, 3]
        return intr.project(P)

    with build_cell(handheld_board="handheld", box_skus=skus) as cell:
        capture.park_arm(cell)
        W, L, _ = cell.task.arena.geometry.inner
        a = FLOOR_INSET_M
        floor = capture.polygon_mask(shape, project([[a, a, 0], [W - a, a, 0], [W - a, L - a, 0], [a, L - a, 0]]))
        regions.append(FlatRegion("bin floor", np.stack(capture.depth_frames(cell, n_frames, noise, rng)), floor))
        # box tops (their placement is known, as the robot put them there)
        tops = []
        for slot, (sku, xy) in enumerate(NOISE_BOXES):
            half = capture.place_box(cell, slot, xy)
            b = TOP_INSET_M
            hx, hy, z = half[0] - b, half[1] - b, 2 * half[2]
            tops.append((f"box top {2 * half[2] * 1000:.0f} mm",
                         project([[xy[0] - hx, xy[1] - hy, z], [xy[0] + hx, xy[1] - hy, z],
                                  [xy[0] + hx, xy[1] + hy, z], [xy[0] - hx, xy[1] + hy, z]])))
        box_frames = np.stack(capture.depth_frames(cell, n_frames, noise, rng))
        # steps are looked for in a band around each box top's outline (the top faces minus their inset)
        outline = np.zeros(shape, np.uint8)
        for _, uv in tops:
            cv2.polylines(outline, [np.round(uv).astype(np.int32)], True, 1, thickness=1)
        band_px = int(np.ceil(TOP_INSET_M * intr.fx / 0.8)) + EDGE_BAND_PX  # inset seen from ~0.8-0.95 m, + margin
        edge_roi = cv2.dilate(outline, np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8)).astype(bool)
        for name, uv in tops:
            regions.append(FlatRegion(name, box_frames, capture.polygon_mask(shape, uv)))
        for i in range(len(NOISE_BOXES)):
            cell.task.park(cell.model, cell.data, i)
        # a flat plate held square to the camera at several distances; found by its ChArUco corners
        spec = get_spec("handheld")
        det = BoardDetector(spec)
        T_wc = cell.T_world_cam()
        for z in PLATE_DISTANCES_M:
            T_cb = frames.se3(np.eye(3), [-spec.width_m / 2, -spec.height_m / 2, z])
            cell.set_mocap("handheld", T_wc @ T_cb)
            d = det.detect(capture.ir_image(cell))
            if d is None:
                raise CalibrationError(f"the plate at {z} m is not detected; check the handheld board")
            pose = solve_board_pose([d], intr)
            m = 0.5 * spec.square_m
            uv = intr.project((pose.T_cam_board[:3, :3] @ np.array(
                [[m, m, 0], [spec.width_m - m, m, 0], [spec.width_m - m, spec.height_m - m, 0],
                 [m, spec.height_m - m, 0]]).T).T + pose.T_cam_board[:3, 3])
            regions.append(FlatRegion(f"plate {z:.2f} m", np.stack(capture.depth_frames(cell, n_frames, noise, rng)),
                                      capture.polygon_mask(shape, uv)))
        cell.set_mocap("handheld", capture.PARK)
    priors = {k: getattr(load_noise("default"), k) for k in UNFITTED_KEYS}
    fit = fit_depth_noise(regions, intr, baseline_m=priors["baseline_m"], priors=priors, edge_frames=box_frames,
                          edge_roi=edge_roi, edge_jump_m=priors["edge_jump_m"])
    truth = noise.to_dict()
    if fit.params["corr_px"] == 0:  # white noise: the fit's subpixel is the total of both parts
        truth["subpixel"] = float(np.hypot(noise.subpixel, noise.temporal_subpixel))
    errs = {k: _rel(fit.params[k], truth[k]) for k in fit.fitted_keys if isinstance(truth.get(k), (int, float))}
    log("noise       " + "  ".join(
        f"{k} {fit.params[k]:.4g} (truth {truth[k]:.4g}" + (f", {errs[k] * 100:+.1f} %)" if errs[k] is not None else ")")
        for k in fit.fitted_keys))
    return fit, truth, errs


def _residuals(intr_res, ext, he, T_base_bin: np.ndarray | None) -> dict:
    """The estimators' own residuals, as the calibration file stores them; with the layout's T_base_bin, the
    hand-eye result against T_base_bin * T_bin_cam too."""
    res_he = {"closed_form_rms_px": he.pnp_rms_px, "refined_rms_px": he.refined_rms_px,
              "pose_consistency_median_mm": he.residual_mm, "pose_consistency_median_deg": he.residual_deg}
    if T_base_bin is not None:
        cons = frames.pose_error(he.T_base_cam, T_base_bin @ ext.T_bin_cam)
        res_he.update(vs_T_base_bin_T_bin_cam_mm=cons.translation_mm, vs_T_base_bin_T_bin_cam_deg=cons.rotation_deg,
                      T_base_bin_layout=T_base_bin.tolist())
    res_he["T_flange_board"] = he.T_flange_board.tolist()
    return {
        "intrinsics": {"rms_px": intr_res.rms_px, "per_view_rms_px": intr_res.per_view_rms_px,
                       "std_fx_px": intr_res.std_fx_px, "std_fy_px": intr_res.std_fy_px},
        "T_bin_cam": {"rms_px": ext.rms_px, "depth_rms_m": ext.depth_rms_m,
                      "corners_only_vs_refined_mm_deg": list(frames.astuple(frames.pose_error(ext.T_bin_cam_pnp, ext.T_bin_cam)))},
        "T_base_cam": res_he,
    }


def run(out: Path, noise_name: str, seed: int, views: int, n_frames: int, poses: int, log=print,
        command: str | None = None, ir_noise_dn: float = 0.0, save_captures: Path | None = None) -> dict:
    """Run all steps and write the calibration file; returns the written document.

    ir_noise_dn: Gaussian read noise on the IR images [grey levels] (twin.noise models depth only).
    save_captures: also write the intrinsics, bin and hand-eye captures there (calibration.captures).
    """
    command = command or (f"python -m calibration.run --out {out} --noise {noise_name} --seed {seed} "
                          f"--views {views} --frames {n_frames} --poses {poses} --ir-noise {ir_noise_dn:g}")
    noise = load_noise(noise_name)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    img_noise = capture.ImageNoise(ir_noise_dn, np.random.default_rng(seed + 1000)) if ir_noise_dn > 0 else None
    keep = {} if save_captures is not None else None
    intr_res, intr_truth = step_intrinsics(views, rng, log, img_noise, keep)
    intr = intr_res.intrinsics
    ext, T_bin_cam_true, e_ext, e_pnp = step_extrinsics(intr, noise, n_frames, rng, log, img_noise, keep)
    he, cap, e_he, cons, T_base_bin = step_handeye(intr, ext.T_bin_cam, poses, rng, log, img_noise, keep)
    if keep is not None:
        from calibration import captures

        captures.save(save_captures, captures.Captures(**keep, source="twin"))
        log(f"captures    saved to {save_captures}")
    nf = step_noise(intr, ext.T_bin_cam, noise, n_frames, rng, log)
    noise_block = None
    if nf is not None:
        fit, noise_truth, noise_errs = nf
        noise_block = {k: (bool(v) if k == "stereo_occlusion" else int(v) if k == "edge_width_px" else float(v))
                       for k, v in fit.params.items()}
    method = ("intrinsics: cv2.calibrateCamera on ChArUco corners (distortion 'none', rectified depth stream); "
              f"T_bin_cam: {ext.method} (SQPnP + LM, then joint corner + board-face depth least squares); "
              f"T_base_cam: {he.method}; noise: calibration.depth_noise flat-region fit")
    residuals = {
        **_residuals(intr_res, ext, he, T_base_bin),
        "vs_twin_truth": {
            "fx_rel": _rel(intr.fx, intr_truth.fx), "fy_rel": _rel(intr.fy, intr_truth.fy),
            "cx_px": intr.cx - intr_truth.cx, "cy_px": intr.cy - intr_truth.cy,
            "T_bin_cam_mm": e_ext.translation_mm, "T_bin_cam_deg": e_ext.rotation_deg,
            "T_bin_cam_corners_only_mm": e_pnp.translation_mm, "T_bin_cam_corners_only_deg": e_pnp.rotation_deg,
            "T_base_cam_mm": e_he.translation_mm, "T_base_cam_deg": e_he.rotation_deg,
        },
    }
    inputs = {
        "command": command,
        "seed": seed, "noise": noise_name, "ir_noise_dn": ir_noise_dn,
        "intrinsics": {"board": "handheld", "images": intr_res.n_images, "views_used": intr_res.n_views,
                       "corners": intr_res.n_corners, "dropped": intr_res.dropped},
        "T_bin_cam": {"board": "bin", "images": ext.n_images, "views_used": ext.n_views, "corners": ext.n_corners,
                      "depth_frames": ext.n_depth_frames, "depth_px": ext.n_depth_px,
                      "T_bin_board": "calibration.cell.bin_board_pose: board corner 10 mm from the x = 0 and y = L walls"},
        "T_base_cam": {"board": "tool", "poses": he.n_poses, "poses_used": he.n_used, "ik_failures": cap.ik_failures,
                       "board_hidden": cap.board_hidden},
    }
    if nf is not None:
        residuals["noise"] = {"axial_model_rel_rms": fit.axial_fit_rel_rms, "rho1": fit.rho1, "edge_px": fit.edge_px,
                              "regions": [vars(r) for r in fit.regions], "notes": fit.notes}
        residuals["vs_twin_truth"]["noise_rel"] = noise_errs
        inputs["noise"] = {"frames": fit.n_frames, "regions": [r.name for r in fit.regions],
                           "fitted_keys": fit.fitted_keys, "prior_keys": list(UNFITTED_KEYS),
                           "prior_source": "assets/d435i/noise.json preset 'default' (datasheet values)"}
    cal = Calibration(intr, ext.T_bin_cam, he.T_base_cam, noise_block, source="twin", method=method)
    created = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    inputs["wall_s"] = round(time.perf_counter() - t0, 1)
    write_calibration(cal, out, created=created, residuals=residuals, inputs=inputs)
    log(f"wrote {out} ({inputs['wall_s']} s)")
    return cal.to_dict(created=created, residuals=residuals, inputs=inputs)


def run_captures(folder: Path, out: Path, log=print, command: str | None = None) -> dict:
    """Calibrate from a captures folder (calibration.captures): intrinsics, T_bin_cam and T_base_cam with the same
    estimators as the twin run. The depth-noise fit needs boxes placed at known spots, so it is not run: the file
    has no noise block and perception keeps its preset. Returns the written document."""
    from calibration import captures

    t0 = time.perf_counter()
    cap = captures.load(folder)
    intr_res = calibrate_intrinsics(cap.intrinsic_images, get_spec(cap.boards["intrinsics"]), distortion="none")
    intr = intr_res.intrinsics
    log(f"intrinsics  fx {intr.fx:.2f}  fy {intr.fy:.2f}  cx {intr.cx:.2f}  cy {intr.cy:.2f}  RMS {intr_res.rms_px:.3f} px  "
        f"{intr_res.n_views}/{intr_res.n_images} views")
    ext = camera_to_bin(cap.bin_images, get_spec(cap.boards["bin"]), intr, cap.T_bin_board, depth_frames=cap.bin_depth or None)
    log(f"T_bin_cam   {ext.method}: RMS {ext.rms_px:.3f} px, depth {ext.depth_rms_m * 1000:.2f} mm on {ext.n_depth_px} px")
    he = calibrate_hand_eye(cap.handeye_images, cap.T_base_flange, get_spec(cap.boards["handeye"]), intr)
    log(f"T_base_cam  hand-eye: {he.n_used}/{he.n_poses} poses, RMS {he.refined_rms_px:.3f} px")
    residuals = _residuals(intr_res, ext, he, cap.T_base_bin)
    inputs = {
        "command": command or f"python -m calibration.run --captures {folder} --out {out}", "captures": str(folder),
        "captures_source": cap.source,
        "intrinsics": {"board": cap.boards["intrinsics"], "images": intr_res.n_images, "views_used": intr_res.n_views,
                       "corners": intr_res.n_corners, "dropped": intr_res.dropped},
        "T_bin_cam": {"board": cap.boards["bin"], "images": ext.n_images, "views_used": ext.n_views, "corners": ext.n_corners,
                      "depth_frames": ext.n_depth_frames, "depth_px": ext.n_depth_px, "T_bin_board": cap.T_bin_board.tolist()},
        "T_base_cam": {"board": cap.boards["handeye"], "poses": he.n_poses, "poses_used": he.n_used},
        "noise": "not fitted from captures (needs boxes at known spots); perception uses its preset",
    }
    method = ("intrinsics: cv2.calibrateCamera on ChArUco corners (distortion 'none', rectified depth stream); "
              f"T_bin_cam: {ext.method}; T_base_cam: {he.method}; from saved captures")
    cal = Calibration(intr, ext.T_bin_cam, he.T_base_cam, None, source=f"captures ({cap.source})", method=method)
    created = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    inputs["wall_s"] = round(time.perf_counter() - t0, 1)
    write_calibration(cal, out, created=created, residuals=residuals, inputs=inputs)
    log(f"wrote {out} ({inputs['wall_s']} s)")
    return cal.to_dict(created=created, residuals=residuals, inputs=inputs)


def main(argv=None) -> int:
    from agents.cli import Parser, output_path, seed

    ap = Parser(prog="python -m calibration.run", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=output_path, required=True, help="calibration file to write (JSON, boxtwin.calibration/1)")
    ap.add_argument("--noise", default="default", help="twin depth noise: none, default, high or a noise JSON file")
    ap.add_argument("--seed", type=seed, default=0)
    ap.add_argument("--views", type=int, default=20, help="handheld-board views for the intrinsics (>= 10)")
    ap.add_argument("--frames", type=int, default=5, help="frames per static scene (extrinsics, noise)")
    ap.add_argument("--ir-noise", type=float, default=0.0,
                    help="Gaussian read noise on the IR images [grey levels, 0-255]; twin.noise models depth only")
    ap.add_argument("--poses", type=int, default=12, help="arm poses with the tool board in view for hand-eye (>= 10)")
    ap.add_argument("--captures", default=None, metavar="DIR",
                    help="calibrate from a captures folder (captures.json; a real cell's) instead of the twin")
    ap.add_argument("--save-captures", default=None, metavar="DIR", help="also save the twin's captures there")
    a = ap.parse_args(argv)
    cmd = "python -m calibration.run " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        if a.captures is not None:
            if a.save_captures is not None:
                raise CalibrationError("--captures and --save-captures exclude each other: the first reads a folder, "
                                       "the second writes the twin's")
            out = Path(a.out)
            if out.exists() and out.is_dir():
                raise CalibrationError(f"--out {out} is a directory; give a file path")
            run_captures(Path(a.captures), out, command=cmd)
            return 0
        if not a.ir_noise >= 0:
            raise CalibrationError(f"--ir-noise must be >= 0 grey levels, got {a.ir_noise}")
        if a.views < 10 or a.poses < 10 or a.frames < 1:
            raise CalibrationError(f"need --views >= 10, --poses >= 10 and --frames >= 1 (got {a.views}, {a.poses}, {a.frames})")
        out = Path(a.out)
        if out.exists() and out.is_dir():
            raise CalibrationError(f"--out {out} is a directory; give a file path")
        if a.save_captures is not None and Path(a.save_captures).is_file():
            raise CalibrationError(f"--save-captures {a.save_captures} is a file; give a folder")
        run(out, a.noise, a.seed, a.views, a.frames, a.poses, ir_noise_dn=a.ir_noise, command=cmd,
            save_captures=Path(a.save_captures) if a.save_captures else None)
    except (CalibrationError, NoiseError) as e:
        print(f"calibration.run: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
