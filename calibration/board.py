"""ChArUco calibration boards: the OpenCV board, its texture, and a MuJoCo body that carries it.

Board frame (OpenCV's ChArUco convention): origin at the board's top-left corner as printed, x to the right,
y down the printed image, z into the board; the printed face lies in z = 0 and faces -z.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from calibration.errors import CalibrationError


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    squares_x, squares_y: chessboard squares along the board's x (width) and y (height).
    square_m, marker_m: square and marker side lengths, metres.
    dictionary: name of an OpenCV predefined ArUco dictionary (``cv2.aruco.DICT_*``).
    first_id: marker ids run from first_id, so boards seen together never share an id.
    px_per_square: texture resolution.
    thickness_m: plate thickness behind the printed face, metres.
    mass_kg: plate mass (matters only when it rides on the gripper).
    """

    name: str
    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_100"
    first_id: int = 0
    px_per_square: int = 32
    thickness_m: float = 0.003
    mass_kg: float = 0.15

    @property
    def width_m(self) -> float:
        return self.squares_x * self.square_m

    @property
    def height_m(self) -> float:
        return self.squares_y * self.square_m

    @property
    def n_markers(self) -> int:
        return (self.squares_x * self.squares_y) // 2

    @property
    def n_corners(self) -> int:
        """Inner chessboard corners, the points ChArUco detection returns."""
        return (self.squares_x - 1) * (self.squares_y - 1)


# Texture: the marker must span a whole number of texels per bit (OpenCV draws it with nearest-neighbour
# resizing otherwise, and uneven bits failed to decode in renders), and about as many texels per square as
# the render has pixels (mipmap blur of a finer texture pulled corners towards the markers: 0.14 vs 0.05 px
# RMS for the handheld board at 100 vs 30 texels, with 0.75 vs 0.6 markers, 3 seeds x 12 views).
# The bin is 300 x 300 mm (Env-2 at 10 mm per cell): the bin board is 276 x 276 mm, 6 x 6 squares of 46 mm with
# 0.7 markers, so the depth camera at 1 m (fx 427 px) sees 20 px squares with ~2.3 px per marker bit.
# The tool board is a 200 x 200 mm plate on the suction tool. The handheld board (315 x 245 mm, 48 corners) is
# for intrinsics, held in front of the camera. Masses: 3 mm aluminium, 2.7 g/cm^3.
PRESETS: dict[str, BoardSpec] = {
    "bin": BoardSpec("bin", 6, 6, 0.046, 0.0322, px_per_square=60, mass_kg=0.62),
    "tool": BoardSpec("tool", 5, 5, 0.040, 0.024, px_per_square=30, first_id=30, mass_kg=0.32),
    "handheld": BoardSpec("handheld", 9, 7, 0.035, 0.021, px_per_square=30, first_id=50, mass_kg=0.5),
}


def get_spec(name: str) -> BoardSpec:
    """Preset board by name."""
    if name not in PRESETS:
        raise CalibrationError(f"unknown board {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]


def charuco_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object for a spec."""
    if not hasattr(cv2.aruco, spec.dictionary):
        raise CalibrationError(f"unknown ArUco dictionary {spec.dictionary!r}; use a cv2.aruco.DICT_* name")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    texels = spec.marker_m / spec.square_m * spec.px_per_square / (dictionary.markerSize + 2)
    if abs(texels - round(texels)) > 1e-6 or round(texels) < 1:
        raise CalibrationError(
            f"board {spec.name!r}: a marker bit spans {texels:.3f} texels; choose px_per_square so that "
            f"marker/square * px_per_square is a multiple of {dictionary.markerSize + 2}")
    ids = np.arange(spec.first_id, spec.first_id + spec.n_markers, dtype=np.int32)
    if ids[-1] >= dictionary.bytesList.shape[0]:
        raise CalibrationError(f"board {spec.name!r} needs marker ids up to {ids[-1]}, more than {spec.dictionary} "
                               "holds; lower first_id or use a larger dictionary")
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m, dictionary, ids)


def board_image(spec: BoardSpec) -> np.ndarray:
    """Printed board as a uint8 grey image, one pixel row per texture row, no margin."""
    size = (spec.squares_x * spec.px_per_square, spec.squares_y * spec.px_per_square)
    return charuco_board(spec).generateImage(size, marginSize=0, borderBits=1)


def _plate_mesh(spec: BoardSpec) -> tuple[list[float], list[float], list[int]]:
    """Vertices, texture coordinates and faces of the plate; the printed face (z = 0) faces -z."""
    W, H, t = spec.width_m, spec.height_m, spec.thickness_m
    vert = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0], [0, 0, t], [W, 0, t], [W, H, t], [0, H, t]], float)
    # Texture (u, v) = (x / W, y / H): texture row 0 (the image's top row) sits at board y = 0.
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]] * 2, float)
    # Counter-clockwise seen from outside: front face first, then back and the four sides.
    faces = [0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4, 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7]
    return vert.ravel().tolist(), uv.ravel().tolist(), faces


def add_board(
    mjspec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    spec: BoardSpec,
    *,
    pos=(0.0, 0.0, 0.0),
    quat=(1.0, 0.0, 0.0, 0.0),
    mocap: bool = False,
    texture_file: str | None = None,
) -> mujoco.MjsBody:
    """Add a body named ``charuco_<name>`` carrying the board to ``parent``; returns the body.

    pos, quat: the board frame in the parent frame (metres, MuJoCo w-x-y-z quaternion).
    mocap: make it a mocap body (only valid with the world body as parent) to move it freely.
    texture_file: PNG to reference instead of embedding the generated texture in memory.
    The body frame is the board frame; a site ``charuco_<name>_origin`` marks it. The plate does not collide.
    """
    prefix = f"charuco_{spec.name}"
    if texture_file is None:
        img = board_image(spec)
        tex = mjspec.add_texture(name=prefix, type=mujoco.mjtTexture.mjTEXTURE_2D,
                                 width=img.shape[1], height=img.shape[0], nchannel=3)
        tex.data = np.repeat(img[:, :, None], 3, axis=2).tobytes()
    else:
        mjspec.add_texture(name=prefix, type=mujoco.mjtTexture.mjTEXTURE_2D, file=texture_file)
    mat = mjspec.add_material(name=prefix, specular=0.0, shininess=0.0, reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = prefix
    vert, uv, faces = _plate_mesh(spec)
    mjspec.add_mesh(name=prefix, uservert=vert, usertexcoord=uv, userface=faces)
    body = parent.add_body(name=prefix, pos=list(pos), quat=list(quat), mocap=mocap)
    body.add_geom(name=prefix, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=prefix, material=prefix,
                  contype=0, conaffinity=0, mass=spec.mass_kg, group=1)
    body.add_site(name=f"{prefix}_origin", size=[0.002, 0.002, 0.002], group=5)
    return body


def board_png(spec: BoardSpec) -> bytes:
    """The board texture as PNG bytes."""
    ok, buf = cv2.imencode(".png", board_image(spec))
    if not ok:
        raise CalibrationError(f"could not encode the {spec.name} board image")
    return buf.tobytes()


def board_mjcf_model(spec: BoardSpec):
    """The board as a dm-control ``mjcf`` model (texture in memory), to ``site.attach`` into a composer scene."""
    from dm_control import mjcf

    png = f"charuco_{spec.name}.png"
    return mjcf.from_xml_string(board_mjcf(spec, png), assets={png: board_png(spec)})


def write_assets(spec: BoardSpec, directory: str | Path) -> tuple[Path, Path]:
    """Write ``charuco_<name>.png`` and a standalone ``charuco_<name>.xml`` (the board on the world body).

    Returns (png_path, xml_path). Both written atomically.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    png = directory / f"charuco_{spec.name}.png"
    xml = directory / f"charuco_{spec.name}.xml"
    _atomic_write(png, board_png(spec))
    _atomic_write(xml, board_mjcf(spec, png.name).encode())
    return png, xml


def board_mjcf(spec: BoardSpec, texture_file: str) -> str:
    """Standalone MJCF of the board on the world body; the same geometry as :func:`add_board`."""
    p = f"charuco_{spec.name}"
    vert, uv, faces = _plate_mesh(spec)
    fmt = lambda xs: " ".join(f"{x:.6g}" for x in xs)  # noqa: E731
    return f"""<mujoco model="{p}">
  <!-- gravcomp: on the arm the plate is a declared payload, as on a UR controller.
       Generated by `python -m calibration.board`: {spec.squares_x}x{spec.squares_y} ChArUco, {spec.dictionary},
       squares {spec.square_m * 1000:g} mm, markers {spec.marker_m * 1000:g} mm. Body frame = OpenCV board frame. -->
  <asset>
    <texture name="{p}" type="2d" file="{texture_file}"/>
    <material name="{p}" texture="{p}" specular="0" shininess="0" reflectance="0"/>
    <mesh name="{p}" vertex="{fmt(vert)}" texcoord="{fmt(uv)}" face="{fmt(faces)}"/>
  </asset>
  <worldbody>
    <body name="{p}" gravcomp="1">
      <geom name="{p}" type="mesh" mesh="{p}" material="{p}" contype="0" conaffinity="0" mass="{spec.mass_kg:g}" group="1"/>
      <site name="{p}_origin" size="0.002" group="5"/>
    </body>
  </worldbody>
</mujoco>
"""


def _atomic_write(path: Path, payload: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(payload)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


if __name__ == "__main__":
    from agents.cli import Parser

    p = Parser(description="Write the ChArUco board textures and MJCF files.")
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "assets" / "calibration"))
    args = p.parse_args()
    for s in PRESETS.values():
        print(*write_assets(s, args.out))
