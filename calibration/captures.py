"""Calibration captures on disk: what a cell records, so the same estimators run on a real cell's frames.

A captures folder holds ``captures.json`` (schema ``boxtwin.captures/1``) and the files it names:

- ``intrinsics``: IR (or greyscale) PNGs of the handheld ChArUco board, uint8, at the depth stream's resolution;
- ``bin``: IR PNGs of the bin board lying at its known pose, and depth frames of the same scene as ``.npy``
  (float32, metres along the optical axis, 0 = no return), with ``T_bin_board`` (4x4, metres: the board frame in
  the bin frame, as measured when the board was laid in);
- ``handeye``: IR PNGs of the tool board on the flange, each with ``T_base_flange`` (4x4, metres) read from the
  robot controller at the moment of the image;
- ``boards``: the ``calibration.board`` spec each group shows (``handheld``, ``bin``, ``tool``);
- optional ``T_base_bin`` (4x4, metres): the cell layout, for the hand-eye consistency check.

``python -m calibration.run --save-captures DIR`` writes the twin's captures in this form; ``--captures DIR``
calibrates from a folder, a real cell's included.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from agents.jsonfile import JsonFileError, read_json
from calibration.errors import CalibrationError

SCHEMA = "boxtwin.captures/1"
MANIFEST = "captures.json"
BOARDS = {"intrinsics": "handheld", "bin": "bin", "handeye": "tool"}


@dataclass
class Captures:
    """Images (uint8 [H, W]), depth frames (float32 [H, W], metres) and poses (4x4, metres) for calibration.run."""

    intrinsic_images: list[np.ndarray]
    bin_images: list[np.ndarray]
    bin_depth: list[np.ndarray]
    T_bin_board: np.ndarray
    handeye_images: list[np.ndarray]
    T_base_flange: list[np.ndarray]
    boards: dict = field(default_factory=lambda: dict(BOARDS))
    T_base_bin: np.ndarray | None = None
    source: str = "cell"


def save(path: str | Path, cap: Captures) -> Path:
    """Write the files, then the manifest (atomically, last: a folder without it is not a capture set)."""
    d = Path(path)
    d.mkdir(parents=True, exist_ok=True)

    def png(name, img):
        if not cv2.imwrite(str(d / name), np.asarray(img, dtype=np.uint8)):
            raise CalibrationError(f"cannot write {d / name}")
        return name

    def npy(name, arr):
        np.save(d / name, np.asarray(arr, dtype=np.float32))
        return name

    doc = {
        "schema": SCHEMA, "source": cap.source, "boards": cap.boards,
        "intrinsics": [png(f"intrinsics_{i:03d}.png", im) for i, im in enumerate(cap.intrinsic_images)],
        "bin": {"images": [png(f"bin_{i:03d}.png", im) for i, im in enumerate(cap.bin_images)],
                "depth": [npy(f"bin_depth_{i:03d}.npy", z) for i, z in enumerate(cap.bin_depth)],
                "T_bin_board": np.asarray(cap.T_bin_board, dtype=float).tolist()},
        "handeye": [{"image": png(f"handeye_{i:03d}.png", im), "T_base_flange": np.asarray(T, dtype=float).tolist()}
                    for i, (im, T) in enumerate(zip(cap.handeye_images, cap.T_base_flange))],
    }
    if cap.T_base_bin is not None:
        doc["T_base_bin"] = np.asarray(cap.T_base_bin, dtype=float).tolist()
    tmp = d / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(d / MANIFEST)
    return d


def _pose(v, what: str) -> np.ndarray:
    T = np.asarray(v, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise CalibrationError(f"{what} is not a 4x4 rigid transform (rotation, translation in metres, last row 0 0 0 1)")
    return T


def load(path: str | Path, min_views: int = 10, min_poses: int = 10) -> Captures:
    """Read and check a captures folder; CalibrationError (one line, naming the file and the fix) where it is not one."""
    d = Path(path)
    m = d / MANIFEST
    if not m.is_file():
        raise CalibrationError(f"--captures {d}: no {MANIFEST} there; write one as docs/twin.md describes, or save the "
                               "twin's with calibration.run --save-captures DIR")
    try:
        doc = read_json(m)
    except JsonFileError as e:
        raise CalibrationError(f"{m}: {e}; fix it as docs/twin.md describes") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"{m}: not a JSON object; write one as docs/twin.md describes")
    if doc.get("schema") != SCHEMA:
        raise CalibrationError(f"{m}: schema {doc.get('schema')!r}, expected {SCHEMA!r}")
    for key in ("intrinsics", "bin", "handeye"):
        if key not in doc:
            raise CalibrationError(f"{m}: no {key!r} entry")
    boards = {**BOARDS, **doc.get("boards", {})}

    def img(name):
        f = d / name
        im = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) if f.is_file() else None
        if im is None:
            raise CalibrationError(f"{m}: {name} is missing or not an image")
        return im

    def depth(name):
        f = d / name
        if not f.is_file():
            raise CalibrationError(f"{m}: {name} is missing")
        z = np.load(f)
        if z.ndim != 2 or not np.issubdtype(z.dtype, np.floating):
            raise CalibrationError(f"{m}: {name} is {z.dtype} {z.shape}; depth frames are float [H, W] in metres")
        return z.astype(np.float32)

    intr = [img(n) for n in doc["intrinsics"]]
    bin_img = [img(n) for n in doc["bin"].get("images", [])]
    bin_z = [depth(n) for n in doc["bin"].get("depth", [])]
    he = doc["handeye"]
    he_img = [img(h["image"]) for h in he]
    he_T = [_pose(h["T_base_flange"], f"{m}: handeye {h['image']} T_base_flange") for h in he]
    if len(intr) < min_views or len(he) < min_poses or not bin_img:
        raise CalibrationError(f"{m}: {len(intr)} intrinsics views, {len(bin_img)} bin images, {len(he)} hand-eye poses; "
                               f"need >= {min_views}, >= 1 and >= {min_poses}")
    shapes = {im.shape for im in intr + bin_img + he_img} | {z.shape for z in bin_z}
    if len(shapes) != 1:
        raise CalibrationError(f"{m}: images and depth frames differ in size ({sorted(shapes)}); capture all at one resolution")
    T_bin_board = _pose(doc["bin"].get("T_bin_board"), f"{m}: bin T_bin_board")
    T_base_bin = _pose(doc["T_base_bin"], f"{m}: T_base_bin") if "T_base_bin" in doc else None
    return Captures(intr, bin_img, bin_z, T_bin_board, he_img, he_T, boards, T_base_bin, doc.get("source", "cell"))
