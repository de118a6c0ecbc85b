"""The packing cell as a composer arena: table, bin sized from the box set, pick station, camera.

Geometry and its sources are in assets/cell/cell.xml; this module only resizes the bin for a box
set and mounts the D435i (assets/d435i/d435i.xml when present)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING
from pathlib import Path

from dm_control import composer, mjcf

if TYPE_CHECKING:
    import mujoco

CELL_XML = Path(__file__).resolve().parent.parent / "assets" / "cell" / "cell.xml"
D435I_XML = Path(__file__).resolve().parent.parent / "assets" / "d435i" / "d435i.xml"
WALL_T = 0.01   # [m] bin wall and floor thickness (cell.xml)
BIN_CENTRE_XY = (-0.43, 0.0)  # [m] (cell.xml)
CAMERA_HEIGHT = 1.0  # [m] camera mount above the bin floor (cell.xml)
# Compiled names in the composed cell (composer prefixes an attached model's names with its model name).
DEPTH_CAMERA = "d435i/d435i"
RGB_CAMERA = "d435i/d435i_rgb"
ROBOT_BASE = "ur5e/base"
TCP_SITE = "ur5e/suction_gripper/tcp"


@dataclass(frozen=True)
class BinGeometry:
    """Inner bin size in [m] and the grid it carries: W x L x H cells of `cell` [m]."""

    W: int
    L: int
    H: int
    cell: float
    wall_height: float

    @property
    def inner(self) -> tuple[float, float, float]:
        return self.W * self.cell, self.L * self.cell, self.wall_height


class PackingArena(composer.Arena):
    """Table + bin + pick station + camera bracket. `bin_size` (W, L, H) cells, `cell_mm` pitch."""

    def _build(self, bin_size=(30, 30, 30), cell_mm: float = 10.0, wall_height: float | None = None,
               camera_xml: str | Path | None = None, name: str = "packing_cell"):
        W, L, H = (int(v) for v in bin_size)
        if min(W, L, H) <= 0 or cell_mm <= 0:
            raise ValueError(f"bin_size and cell_mm must be positive, got {bin_size} cells at {cell_mm} mm")
        c = cell_mm / 1000.0
        self._geometry = BinGeometry(W, L, H, c, H * c if wall_height is None else float(wall_height))
        self._mjcf_root = mjcf.from_path(str(CELL_XML))
        self._mjcf_root.model = name
        self._resize_bin()
        self._mount = self._mjcf_root.find("site", "camera_mount")
        self._mount.pos = [0.0, 0.0, WALL_T + CAMERA_HEIGHT]
        cam_path = Path(camera_xml) if camera_xml is not None else D435I_XML
        if not cam_path.is_file():
            raise FileNotFoundError(f"camera MJCF {cam_path} does not exist; pass camera_xml=None for assets/d435i/d435i.xml")
        cam_model = mjcf.from_path(str(cam_path))
        if cam_model.find("camera", "d435i") is None:
            raise ValueError(f"{cam_path}: needs a camera named 'd435i', found {[c.name for c in cam_model.find_all('camera')]}")
        self._camera_entity = composer.ModelWrapperEntity(cam_model)
        self.attach(self._camera_entity, attach_site=self._mount)
        self._camera = cam_model.find("camera", "d435i")
        self._bin_origin = self._mjcf_root.find("site", "bin_origin")
        self._pick_site = self._mjcf_root.find("site", "pick_site")
        self._robot_mount = self._mjcf_root.find("site", "robot_mount")

    def _resize_bin(self):
        g = self._geometry
        wx, ly, hz = g.inner
        t = WALL_T
        f = self._mjcf_root.find
        f("body", "bin").pos = [BIN_CENTRE_XY[0], BIN_CENTRE_XY[1], 0.0]
        f("geom", "bin_floor").size = [wx / 2 + t, ly / 2 + t, t / 2]
        f("geom", "bin_floor").pos = [0, 0, t / 2]
        zc = t + hz / 2
        f("geom", "bin_wall_near").size = [t / 2, ly / 2 + t, hz / 2]
        f("geom", "bin_wall_near").pos = [wx / 2 + t / 2, 0, zc]
        f("geom", "bin_wall_far").size = [t / 2, ly / 2 + t, hz / 2]
        f("geom", "bin_wall_far").pos = [-wx / 2 - t / 2, 0, zc]
        f("geom", "bin_wall_left").size = [wx / 2, t / 2, hz / 2]
        f("geom", "bin_wall_left").pos = [0, -ly / 2 - t / 2, zc]
        f("geom", "bin_wall_right").size = [wx / 2, t / 2, hz / 2]
        f("geom", "bin_wall_right").pos = [0, ly / 2 + t / 2, zc]
        f("site", "bin_origin").pos = [-wx / 2, -ly / 2, t]
        br = f("body", "camera_bracket")
        br.pos = [BIN_CENTRE_XY[0], BIN_CENTRE_XY[1], 0.0]
        f("geom", "bracket_post").pos = [-wx / 2 - 0.11, 0, (t + CAMERA_HEIGHT + 0.05) / 2]
        f("geom", "bracket_post").size = [0.02, 0.02, (t + CAMERA_HEIGHT + 0.05) / 2]
        f("geom", "bracket_boom").size = [(wx / 2 + 0.11) / 2, 0.02, 0.02]
        f("geom", "bracket_boom").pos = [-(wx / 2 + 0.11) / 2, 0, t + CAMERA_HEIGHT + 0.03]

    @property
    def geometry(self) -> BinGeometry:
        return self._geometry

    @property
    def bin_origin(self):
        return self._bin_origin

    @property
    def pick_site(self):
        return self._pick_site

    @property
    def robot_mount(self):
        return self._robot_mount

    @property
    def camera(self):
        """The `d435i` MJCF camera element (its compiled name may carry the camera entity's prefix)."""
        return self._camera

    @property
    def wall_geoms(self):
        return [self._mjcf_root.find("geom", n) for n in ("bin_wall_near", "bin_wall_far", "bin_wall_left", "bin_wall_right")]

    @property
    def floor_geom(self):
        return self._mjcf_root.find("geom", "bin_floor")


def build_model(bin_size=(30, 30, 30), cell_mm: float = 10.0) -> "mujoco.MjModel":
    """The shipped cell compiled with the arm (at its `home` keyframe pose when `qpos0` is used via
    mj_resetDataKeyframe) and tool, no boxes. Camera: DEPTH_CAMERA; robot base body: ROBOT_BASE."""
    from twin.arm import UR5e
    from twin.gripper import SuctionGripper
    arena = PackingArena(bin_size=bin_size, cell_mm=cell_mm)
    arm, tool = UR5e(), SuctionGripper()
    arm.attach_tool(tool)
    arena.attach(arm, attach_site=arena.robot_mount)
    return mjcf.Physics.from_mjcf_model(arena.mjcf_model).model.ptr
