"""D435i depth-noise model applied to exact rendered depth.

The error is drawn where a stereo camera makes it, in disparity ``d = f B / z`` [px]:

1. holes from geometry: pixels the right imager (``+B`` along the image x axis) cannot see
   (stereo occlusion: a band left of near objects and at the image's left edge);
2. a disparity error of RMS ``subpixel`` [px] (optionally correlated over ``corr_px``), plus a
   frame-to-frame part of RMS ``temporal_subpixel`` drawn from its own generator; the axial RMS is then
   ``z^2 * subpixel / (f B)`` for small errors;
3. quantisation of disparity to ``disparity_step_px`` and of depth to ``depth_unit_m``;
4. dropout near depth discontinuities and random speckle dropout; out-of-range depth becomes a hole.

Holes are 0, as on the camera's 16-bit stream. Parameters and their sources live in
``assets/d435i/noise.json``; ``none`` returns the depth unchanged.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np

from agents.jsonfile import JsonFileError, read_json
from twin.camera import Intrinsics

NOISE_JSON = Path(__file__).resolve().parent.parent / "assets" / "d435i" / "noise.json"
SCHEMA = "boxtwin.d435i_noise/1"
PRESETS = ("none", "default", "high")


class NoiseError(ValueError):
    """A noise spec that cannot be used; the message names the problem and the fix."""


@dataclass(frozen=True)
class NoiseSpec:
    """D435i depth-noise parameters (see assets/d435i/noise.json for the sources).

    baseline_m: stereo baseline in [m]; subpixel: disparity error RMS in [px];
    corr_px: Gaussian correlation length of that error in [px] (0 = independent pixels);
    temporal_subpixel: extra frame-to-frame disparity RMS in [px];
    disparity_step_px: disparity quantum in [px] (0 = none); depth_unit_m: depth quantum in [m] (0 = none);
    min_z_m, max_z_m: valid depth range in [m]; stereo_occlusion: holes where the right imager is occluded;
    edge_jump_m: depth step in [m] that marks a discontinuity; edge_width_px: dilation of it in [px];
    edge_dropout: probability a discontinuity pixel is a hole; speckle_dropout: probability any pixel is.
    """

    baseline_m: float = 0.050
    subpixel: float = 0.08
    corr_px: float = 0.0
    temporal_subpixel: float = 0.0
    disparity_step_px: float = 1 / 32
    depth_unit_m: float = 0.001
    min_z_m: float = 0.17
    max_z_m: float = 10.0
    stereo_occlusion: bool = True
    edge_jump_m: float = 0.01
    edge_width_px: int = 1
    edge_dropout: float = 0.5
    speckle_dropout: float = 0.005
    name: str = "custom"

    def __post_init__(self):
        for k in ("baseline_m", "max_z_m", "edge_jump_m"):
            if not getattr(self, k) > 0:
                raise NoiseError(f"noise '{k}' must be > 0, got {getattr(self, k)!r}")
        for k in ("subpixel", "corr_px", "temporal_subpixel", "disparity_step_px", "depth_unit_m", "min_z_m", "edge_width_px"):
            if not getattr(self, k) >= 0:
                raise NoiseError(f"noise '{k}' must be >= 0, got {getattr(self, k)!r}")
        for k in ("edge_dropout", "speckle_dropout"):
            if not 0 <= getattr(self, k) <= 1:
                raise NoiseError(f"noise '{k}' is a probability in [0, 1], got {getattr(self, k)!r}")

    @classmethod
    def from_dict(cls, d: dict, name: str = "custom") -> "NoiseSpec":
        """From a preset or a calibration file's ``noise`` block; unknown keys are an error naming the valid ones."""
        if not isinstance(d, dict):
            raise NoiseError(f"noise spec must be a JSON object, got {type(d).__name__}")
        valid = {f.name: f for f in fields(cls)} 
        unknown = sorted(set(d) - set(valid))
        if unknown:
            raise NoiseError(f"unknown noise keys {unknown}; valid keys: {sorted(k for k in valid if k != 'name')}")
        kw = {}
        for k, v in d.items():
            if k == "name":
                kw[k] = str(v)
            elif k == "stereo_occlusion":
                if not isinstance(v, bool):
                    raise NoiseError(f"noise 'stereo_occlusion' must be true or false, got {v!r}")
                kw[k] = v
            else:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise NoiseError(f"noise '{k}' must be a finite number, got {v!r}")
                kw[k] = int(v) if k == "edge_width_px" else float(v)
        kw.setdefault("name", name)
        return cls(**kw)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("name")
        return d

    def axial_rms(self, z: np.ndarray | float, focal_px: float) -> np.ndarray | float:
        """Predicted RMS depth error in [m] at depth z [m]: z^2 * subpixel_total / (f B)."""
        sub = math.hypot(self.subpixel, self.temporal_subpixel)
        return np.asarray(z) ** 2 * sub / (focal_px * self.baseline_m)


def load_noise(name_or_path: str | Path | None) -> NoiseSpec | None:
    """A preset (``none``, ``default``, ``high``) or a JSON file; ``none``/None gives None (no noise).

    A file holds either one spec (the NoiseSpec keys at top level) or a ``presets`` object, of which
    ``default`` is used.
    """
    if name_or_path is None or str(name_or_path) == "none":
        return None
    s = str(name_or_path)
    if s in PRESETS:
        doc = read_json(NOISE_JSON)
        return NoiseSpec.from_dict(doc["presets"][s], name=s)
    p = Path(s)
    if not p.is_file():
        raise NoiseError(f"noise {s!r} is neither a preset {list(PRESETS)} nor an existing JSON file")
    try:
        doc = read_json(p)
    except JsonFileError as e:
        raise NoiseError(f"noise file {s}: {e}; fix the file or use a preset {list(PRESETS)}") from None
    if not isinstance(doc, dict):
        raise NoiseError(f"noise file {s}: top level must be a JSON object")
    if doc.get("schema", SCHEMA) != SCHEMA:
        raise NoiseError(f"noise file {s}: unknown schema {doc.get('schema')!r}, expected {SCHEMA!r}")
    body = doc["presets"].get("default") if isinstance(doc.get("presets"), dict) else {k: v for k, v in doc.items() if k not in ("schema", "description", "sources")}
    if body is None:
        raise NoiseError(f"noise file {s}: 'presets' has no 'default' entry")
    try:
        return NoiseSpec.from_dict(body, name=p.stem)
    except NoiseError as e:
        raise NoiseError(f"noise file {s}: {e}") from None


def stereo_occlusion_mask(depth: np.ndarray, focal_px: float, baseline_m: float) -> np.ndarray:
    """Pixels [H, W] bool the right imager cannot see (right imager at +baseline along image x).

    Left pixel u of disparity d(u) lands at r = u - d(u) in the right image; it is hidden when a pixel
    further right lands at or left of it (that pixel is nearer), or when r < 0 (outside the right image).
    Pixels with no depth (0) are ignored as occluders.
    """
    H, W = depth.shape
    valid = depth > 0
    u = np.arange(W, dtype=np.float32)[None, :]
    with np.errstate(divide="ignore"):
        r = np.where(valid, u - np.float32(focal_px * baseline_m) / depth.astype(np.float32), np.float32(np.inf))
    # min of r over pixels strictly to the right
    right_min = np.full_like(r, np.inf)
    right_min[:, :-1] = np.minimum.accumulate(r[:, :0:-1], axis=1)[:, ::-1]
    return valid & ((right_min < r - 1e-6) | (r < 0))


def discontinuity_mask(depth: np.ndarray, jump_m: float, width_px: int) -> np.ndarray:
    """Pixels [H, W] bool within ``width_px`` of a 4-neighbour depth step larger than ``jump_m`` [m]."""
    z = depth.astype(np.float32)
    e = np.zeros(z.shape, bool)
    dx = np.abs(np.diff(z, axis=1)) > jump_m
    dy = np.abs(np.diff(z, axis=0)) > jump_m
    e[:, :-1] |= dx
    e[:, 1:] |= dx
    e[:-1, :] |= dy
    e[1:, :] |= dy
    if width_px > 1:
        k = np.ones((2 * width_px - 1, 2 * width_px - 1), np.uint8)
        e = cv2.dilate(e.astype(np.uint8), k).astype(bool)
    return e


def _field(shape: tuple[int, int], corr_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS Gaussian noise field [H, W], Gaussian-correlated over ``corr_px`` [px]."""
    n = rng.standard_normal(shape, dtype=np.float32)
    if corr_px <= 0:
        return n
    ks = 2 * int(math.ceil(3 * corr_px)) + 1
    k1 = cv2.getGaussianKernel(ks, corr_px).astype(np.float64).ravel()
    f = cv2.GaussianBlur(n, (ks, ks), corr_px, borderType=cv2.BORDER_REFLECT)
    return f / np.float32(np.sum(k1**2))  # separable kernel: variance factor (sum k1^2)^2, RMS factor sum k1^2


def apply_noise(depth: np.ndarray, intrinsics: Intrinsics, spec: NoiseSpec | None, rng: np.random.Generator,
                temporal_rng: np.random.Generator | None = None) -> np.ndarray:
    """Noisy depth float32 [H, W] in [m] (0 = hole) from exact depth [H, W] in [m].

    rng: draws the per-frame spatial error and the dropouts; temporal_rng: draws the frame-to-frame
    part (defaults to rng). Reusing one seed for rng across frames freezes the spatial pattern, as on a
    static scene. spec None: the depth is returned unchanged (a copy).
    """
    depth = np.asarray(depth, np.float32)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise NoiseError(f"depth image is {depth.shape}, the intrinsics are for {(intrinsics.height, intrinsics.width)}")
    if spec is None:
        return depth.copy()
    if not isinstance(rng, np.random.Generator):
        raise NoiseError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}")
    f = float(intrinsics.fx)
    fb = f * spec.baseline_m
    valid = (depth >= spec.min_z_m) & (depth <= spec.max_z_m)
    if spec.stereo_occlusion:
        valid &= ~stereo_occlusion_mask(np.where(valid, depth, 0), f, spec.baseline_m)
    disp = fb / np.where(valid, depth, 1.0)
    if spec.subpixel > 0:
        disp = disp + np.float32(spec.subpixel) * _field(depth.shape, spec.corr_px, rng)
    if spec.temporal_subpixel > 0:
        trng = rng if temporal_rng is None else temporal_rng
        disp = disp + np.float32(spec.temporal_subpixel) * trng.standard_normal(depth.shape, dtype=np.float32)
    if spec.disparity_step_px > 0:
        disp = np.round(disp / spec.disparity_step_px) * np.float32(spec.disparity_step_px)
    valid &= disp > 0
    z = fb / np.where(valid, disp, 1.0)
    if spec.depth_unit_m > 0:
        z = np.round(z / spec.depth_unit_m) * np.float32(spec.depth_unit_m)
    valid &= (z >= spec.min_z_m) & (z <= spec.max_z_m)
    if spec.edge_dropout > 0:
        edges = discontinuity_mask(depth, spec.edge_jump_m, spec.edge_width_px)
        valid &= ~(edges & (rng.random(depth.shape, dtype=np.float32) < spec.edge_dropout))
    if spec.speckle_dropout > 0:
        valid &= rng.random(depth.shape, dtype=np.float32) >= spec.speckle_dropout
    return np.where(valid, z, 0.0).astype(np.float32)
