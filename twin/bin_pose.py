"""The bin's pose seen in a depth frame: correct a drifted ``T_bin_cam`` online from the bin's rim.

A bumped camera bracket or a bin pushed a few millimetres moves the bin in the camera's view, and perception
(twin.perception) then reads every box a cell off or tilted. The bin carries its own fiducial: the top of its
four walls is a flat rectangular ring of known size (inner W x L, wall thickness ``wall_m``, top at the inner
height H), and the camera sees it in every frame that the arm does not cover. ``fit_bin_pose``

1. back-projects the pixels around the rim with the current ``T_bin_cam``;
2. fits a plane to the points at rim height (least squares, trimmed to 3 mm), and levels it to z = H;
3. rasterises the levelled rim points into a 1 mm top view and takes the ring's outer rectangle
   (OpenCV ``findContours`` + ``minAreaRect``): its centre and angle against the nominal ring give x, y, yaw;

and returns the rigid correction ``C`` (bin frame), with ``C @ T_bin_cam`` the corrected transform. Boxes
stacked to the rim sit inside the ring, so they change neither the outer rectangle nor, below 3 mm off the
plane, the fit. ``TrackingPerception`` runs this on every frame and re-aims its ``Perception`` with the parts of the
correction that exceed a dead band (so an exact calibration is left exactly as it is).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from twin.arena import WALL_T

RASTER_M = 0.001  # [m] top-view raster of the rim points
SEARCH_M = 0.04  # [m] how far off the nominal rim points are looked for (a 2 deg tilt moves the rim ~25 mm)
PLANE_TRIM_M = 0.003  # [m] rim points further off the fitted plane are outliers (box tops, edge pixels)
SIZE_TOL_M = 0.004  # [m] a fitted ring whose outer size is further off the nominal one is refused
DEADBAND_MM = 1.5  # [mm] corrections smaller than this (shift) ...
DEADBAND_DEG = 0.1  # [deg] ... and this (rotation) leave the calibration as it is: within the fit's own noise
MIN_PIECE_MM2 = 100.0  # [mm^2] pieces of the rim's top view smaller than this are noise
MIN_RIM_POINTS = 1000  # a fit from fewer rim points is refused (the 300 mm bin's rim top shows ~4700 pixels)


@dataclass(frozen=True)
class BinPoseFit:
    """One frame's fit. correction: 4x4 rigid, bin frame (as the calibration reads it) -> bin frame; None when
    refused. shift_mm: (x, y, z) of the correction [mm]; tilt_deg: angle between the rim plane's normal and the
    bin's z; yaw_deg: the ring's angle about z; rim_points: points used; plane_rms_mm: their distance to the
    plane; size_mm: the ring's fitted outer size; reason: why the fit was refused ("" when it was not)."""

    correction: np.ndarray | None
    shift_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilt_deg: float = 0.0
    yaw_deg: float = 0.0
    rim_points: int = 0
    plane_rms_mm: float = float("nan")
    size_mm: tuple[float, float] = (float("nan"), float("nan"))
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.correction is not None

    centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the rim's centre (W/2, L/2, H) [m] the shift is taken at

    def significant(self, deadband_mm: float = DEADBAND_MM, deadband_deg: float = DEADBAND_DEG) -> bool:
        """Whether any part of the correction is larger than the fit's own noise."""
        return self.banded(deadband_mm, deadband_deg) is not None

    def banded(self, deadband_mm: float = DEADBAND_MM, deadband_deg: float = DEADBAND_DEG) -> np.ndarray | None:
        """The correction with each part inside its dead band dropped: the shift of the rim's centre per axis
        (|v| <= deadband_mm), the tilt and the yaw (<= deadband_deg); None when nothing is left or the fit was
        refused. So the fit's own bias (the rim reads ~0.25 mm low at the default noise) never moves an exact
        calibration, and a pure shift does not bring along the fit's 0.03 deg of tilt noise."""
        if not self.ok:
            return None
        C, m = self.correction, np.asarray(self.centre_m)
        ez = np.array([0.0, 0.0, 1.0])
        Rt = _rot_between(C[:3, :3].T @ ez, ez)  # the tilt part: levels the measured plane
        Rz = C[:3, :3] @ Rt.T  # the rest, a turn about z
        keep_t, keep_y = self.tilt_deg > deadband_deg, abs(self.yaw_deg) > deadband_deg
        s = np.array([v / 1e3 if abs(v) > deadband_mm else 0.0 for v in self.shift_mm])
        if not (keep_t or keep_y or s.any()):
            return None
        R = (Rz if keep_y else np.eye(3)) @ (Rt if keep_t else np.eye(3))
        return _se3(R, m + s - R @ m)


def _rot_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector a to unit vector b (Rodrigues; a, b not opposite)."""
    v = np.cross(a, b)
    c = float(a @ b)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _se3(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rim_points(depth: np.ndarray, calibration, inner_m: tuple[float, float, float], wall_m: float = WALL_T,
               search_m: float = SEARCH_M) -> np.ndarray:
    """Bin-frame points [N, 3] in [m] (under ``calibration``) within ``search_m`` of the rim's top: inside the ring
    grown by search_m, outside the inner opening shrunk by search_m, and within search_m of its height."""
    intr = calibration.intrinsics
    W, L, H = inner_m
    T = np.asarray(calibration.T_bin_cam, np.float64)
    T_cb = np.linalg.inv(T)
    lo, hi = -wall_m - search_m, search_m + wall_m
    corners = np.array([[x, y, z] for x in (lo, W + hi) for y in (lo, L + hi) for z in (H - search_m, H + search_m)])
    pc = corners @ T_cb[:3, :3].T + T_cb[:3, 3]
    if np.any(pc[:, 2] <= 0.01):
        return np.zeros((0, 3))
    uv = intr.project(pc)
    u0, u1 = (int(np.clip(f(uv[:, 0]), 0, intr.width)) for f in (lambda a: np.floor(a.min()) - 2, lambda a: np.ceil(a.max()) + 2))
    v0, v1 = (int(np.clip(f(uv[:, 1]), 0, intr.height)) for f in (lambda a: np.floor(a.min()) - 2, lambda a: np.ceil(a.max()) + 2))
    if u1 - u0 < 2 or v1 - v0 < 2:
        return np.zeros((0, 3))
    v, u = np.mgrid[v0:v1, u0:u1]
    z = np.asarray(depth, np.float64)[v0:v1, u0:u1]
    ok = np.isfinite(z) & (z > 0)
    rays = intr.rays(u[ok], v[ok]).reshape(-1, 3)
    p = (rays * z[ok].reshape(-1, 1)) @ T[:3, :3].T + T[:3, 3]
    x, y = p[:, 0], p[:, 1]
    ring = (x > lo) & (x < W + hi) & (y > lo) & (y < L + hi)
    opening = (x > search_m) & (x < W - search_m) & (y > search_m) & (y < L - search_m)
    return p[ring & ~opening & (np.abs(p[:, 2] - H) < search_m)]


def fit_bin_pose(depth: np.ndarray, calibration, inner_m: tuple[float, float, float] | None = None,
                 wall_m: float = WALL_T, search_m: float = SEARCH_M, iterations: int = 2) -> BinPoseFit:
    """The rigid correction of ``calibration``'s T_bin_cam that puts the rim seen in ``depth`` [m] where the bin
    is: inner size inner_m (W, L, H) [m] (default: the calibration's bin_mm), walls wall_m [m] thick with their
    top at H. Each iteration re-selects the rim points under the corrected calibration."""
    from twin.perception import Calibration

    inner = tuple(v / 1000.0 for v in calibration.bin_mm) if inner_m is None else tuple(inner_m)
    W, L, H = inner
    C = np.eye(4)
    cal = calibration
    fit = None
    for it in range(max(1, int(iterations))):
        p = rim_points(depth, cal, inner, wall_m, search_m if it == 0 else min(search_m, 0.015))
        if len(p) < MIN_RIM_POINTS:
            return BinPoseFit(None, rim_points=len(p), reason=f"{len(p)} rim points seen, under the {MIN_RIM_POINTS} a fit needs")
        # plane z = a x + b y + c: from the most common height (the rim's top; the inner wall faces below it
        # spread over search_m), by least squares on the points near the last fit, trimmed down to PLANE_TRIM_M
        hist, edges = np.histogram(p[:, 2], bins=np.arange(H - search_m, H + search_m + RASTER_M, RASTER_M))
        coef = np.array([0.0, 0.0, edges[int(np.argmax(hist))] + RASTER_M / 2])
        A_all = np.c_[p[:, 0], p[:, 1], np.ones(len(p))]
        for trim in (3 * PLANE_TRIM_M, 2 * PLANE_TRIM_M, PLANE_TRIM_M, PLANE_TRIM_M):
            keep = np.abs(p[:, 2] - A_all @ coef) < trim
            if keep.sum() < 3:
                break
            coef, *_ = np.linalg.lstsq(A_all[keep], p[keep, 2], rcond=None)
        res = p[:, 2] - A_all @ coef
        keep = np.abs(res) < PLANE_TRIM_M
        if keep.sum() < MIN_RIM_POINTS:
            return BinPoseFit(None, rim_points=int(keep.sum()), reason=f"{int(keep.sum())} rim points on one plane, under {MIN_RIM_POINTS}")
        q = p[keep]
        n = np.array([-coef[0], -coef[1], 1.0])
        n /= np.linalg.norm(n)
        centre = np.array([W / 2, L / 2, coef[0] * W / 2 + coef[1] * L / 2 + coef[2]])
        R1 = _rot_between(n, np.array([0.0, 0.0, 1.0]))
        C1 = _se3(R1, np.array([W / 2, L / 2, H]) - R1 @ centre)  # plane levelled, through (W/2, L/2, H)
        q = q @ C1[:3, :3].T + C1[:3, 3]
        # ring outline in a 1 mm top view
        lo = -wall_m - search_m
        nx, ny = int(np.ceil((W - 2 * lo) / RASTER_M)), int(np.ceil((L - 2 * lo) / RASTER_M))
        ix = np.clip(((q[:, 0] - lo) / RASTER_M).astype(np.int64), 0, nx - 1)
        iy = np.clip(((q[:, 1] - lo) / RASTER_M).astype(np.int64), 0, ny - 1)
        img = np.zeros((ny, nx), np.uint8)
        img[iy, ix] = 255
        img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
        contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        # the ring's pieces (a noisy sensor breaks it where it drops out); specks of noise at rim height are not
        pieces = [c for c in contours if cv2.contourArea(c) >= MIN_PIECE_MM2 * (1e-3 / RASTER_M) ** 2]
        if not pieces:
            return BinPoseFit(None, rim_points=len(q), reason="no rim outline in the top view")
        (cu, cv), (sw, sh), ang = cv2.minAreaRect(np.concatenate(pieces))
        # minAreaRect's angle convention differs between OpenCV versions: bring it to [-45, 45), sides to match
        turns = int(np.floor((ang + 45.0) / 90.0))
        ang -= 90.0 * turns
        if turns % 2:
            sw, sh = sh, sw
        size = ((sw + 1) * RASTER_M, (sh + 1) * RASTER_M)
        want = (W + 2 * wall_m, L + 2 * wall_m)
        if max(abs(size[0] - want[0]), abs(size[1] - want[1])) > SIZE_TOL_M:
            return BinPoseFit(None, rim_points=len(q), size_mm=(size[0] * 1e3, size[1] * 1e3),
                              reason=f"rim outline {size[0] * 1e3:.1f} x {size[1] * 1e3:.1f} mm, the bin's is "
                                     f"{want[0] * 1e3:.1f} x {want[1] * 1e3:.1f} mm (rim covered or not in view)")
        c_obs = np.array([lo + (cu + 0.5) * RASTER_M, lo + (cv + 0.5) * RASTER_M])
        th = -np.radians(ang)
        Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        mid = np.array([W / 2, L / 2, H])
        C2 = _se3(Rz, mid - Rz @ np.r_[c_obs, H])  # ring centre to the bin's, its sides to the axes
        step = C2 @ C1
        C = step @ C
        cal = Calibration(calibration.intrinsics, C @ np.asarray(calibration.T_bin_cam), calibration.T_base_cam,
                          calibration.noise, calibration.source, calibration.method, calibration.path, calibration.bin_mm)
        rms = float(np.sqrt(np.mean(res[keep] ** 2)))
        fit = (len(q), rms, size)
    # report the whole correction as a motion of the bin-frame point at the rim's centre, and its angles
    mid = np.array([W / 2, L / 2, H])
    shift = C[:3, :3] @ mid + C[:3, 3] - mid
    tilt = float(np.degrees(np.arccos(np.clip(C[2, 2], -1, 1))))
    yaw = float(np.degrees(np.arctan2(C[1, 0], C[0, 0])))
    return BinPoseFit(C, tuple(float(v * 1e3) for v in shift), tilt, yaw, fit[0], fit[1] * 1e3,
                      (fit[2][0] * 1e3, fit[2][1] * 1e3), centre_m=tuple(float(v) for v in mid))


class TrackingPerception:
    """twin.perception.Perception that re-estimates the bin's pose in every frame (``fit_bin_pose``) and
    re-aims itself when the fit says T_bin_cam is off by more than the dead band. Called like Perception;
    ``calibration`` is the current estimate, ``fits`` every frame's fit, ``corrections`` how often it re-aimed.

    every: fit on every n-th frame (1: all); the other frames use the last estimate.
    """

    def __init__(self, calibration, rule, every: int = 1, deadband_mm: float = DEADBAND_MM,
                 deadband_deg: float = DEADBAND_DEG, wall_m: float = WALL_T, **perception_kw):
        from twin.perception import Perception

        if int(every) < 1:
            raise ValueError(f"every={every}: fit on every n-th frame, n >= 1")
        self.every, self.deadband_mm, self.deadband_deg, self.wall_m = int(every), deadband_mm, deadband_deg, wall_m
        self.rule, self._kw = rule, perception_kw
        self.calibration = calibration
        self._perception = Perception(calibration, rule, **perception_kw)
        self.fits: list[BinPoseFit] = []
        self.corrections = 0
        self._n = 0

    @property
    def cal(self):
        return self.calibration

    def update(self, depth: np.ndarray) -> BinPoseFit:
        """Fit the bin's pose in ``depth`` and re-aim when the correction is significant; returns the fit."""
        from twin.perception import Perception

        fit = fit_bin_pose(depth, self.calibration, wall_m=self.wall_m)
        self.fits.append(fit)
        C = fit.banded(self.deadband_mm, self.deadband_deg)
        if C is not None:
            self.calibration = replace(self.calibration, T_bin_cam=C @ np.asarray(self.calibration.T_bin_cam),
                                       method=(self.calibration.method + "; rim-tracked").lstrip("; "))
            self._perception = Perception(self.calibration, self.rule, **self._kw)
            self.corrections += 1
        return fit

    def __call__(self, depth: np.ndarray, prior=None, expected=None):
        """Perceive one frame [H, W] or a stack [K, H, W] of the same scene; the rim is fitted on the first frame."""
        if self._n % self.every == 0:
            d = np.asarray(depth)
            self.update(d if d.ndim == 2 else d[0])
        self._n += 1
        return self._perception(depth, prior=prior, expected=expected)
