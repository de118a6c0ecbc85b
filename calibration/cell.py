"""The twin's packing cell with calibration boards: in the bin, on the tool, or held by hand (mocap).

Built from the twin's own PackingTask (its arena, arm, tool and D435i), so calibration sees the same
camera, lights and geometry as perception does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mjcf

from calibration import frames
from calibration.board import BoardSpec, board_mjcf_model, get_spec
from twin.arena import RGB_CAMERA
from twin.camera import CameraRenderer, Intrinsics
from twin.task import PackingTask

# Bin board lies printed side up on the bin floor, its top-left printed corner 10 mm in from the bin's
# inner x = 0 wall and 10 mm from the y = L wall (a square corner stop in a real cell).
BIN_BOARD_INSET_M = 0.010
# Tool board on a bracket clamped to the tool tube: face towards the flange (up when the tool points down),
# centre 170 mm off the tool axis along the flange's -y (away from the arm at the home yaw, so the wrist does
# not hide it from the camera above), face 240 mm below the flange (20 mm above the cup lip).
TOOL_BOARD_CENTRE_M = (0.0, -0.17, 0.24)


def bin_board_pose(spec: BoardSpec, bin_L_m: float) -> np.ndarray:
    """``T_bin_board`` of the board lying in the bin: board y runs along -y bin, its face up (z = thickness)."""
    o = np.array([BIN_BOARD_INSET_M, bin_L_m - BIN_BOARD_INSET_M, spec.thickness_m])
    return frames.se3(np.diag([1.0, -1.0, -1.0]), o)


def tool_board_pose(spec: BoardSpec) -> np.ndarray:
    """``T_tool_board`` in the tool's root frame (the flange): board z along the tool axis, face to the flange."""
    c = np.array(TOOL_BOARD_CENTRE_M)
    return frames.se3(np.eye(3), c - np.array([spec.width_m / 2, spec.height_m / 2, 0.0]))


def _site(parent, name: str, T: np.ndarray):
    return parent.add("site", name=name, pos=T[:3, 3].tolist(), quat=frames.R_to_quat(T[:3, :3]).tolist(),
                      size=[0.002], group=5)


def _attach(site, spec: BoardSpec):
    """Attach the board model at a site; returns the board body."""
    model = board_mjcf_model(spec)
    site.attach(model)
    return model.worldbody.body[0]


@dataclass
class Cell:
    """A compiled calibration cell. Names are the compiled (prefixed) MuJoCo names."""

    task: PackingTask
    physics: mjcf.Physics
    depth_camera: str
    rgb_camera: str
    bin_site: str
    tcp_site: str
    flange_site: str
    boards: dict[str, str] = field(default_factory=dict)  # board name -> compiled body (the mocap body if held)
    T_bin_board: np.ndarray | None = None
    _renderers: dict = field(default_factory=dict)

    @property
    def model(self) -> mujoco.MjModel:
        return self.physics.model.ptr

    @property
    def data(self) -> mujoco.MjData:
        return self.physics.data.ptr

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def renderer(self, camera: str | None = None) -> CameraRenderer:
        cam = camera or self.depth_camera
        if cam not in self._renderers:
            self._renderers[cam] = CameraRenderer(self.model, cam)
        return self._renderers[cam]

    def intrinsics(self, camera: str | None = None) -> Intrinsics:
        """Ground truth the twin renders with."""
        return Intrinsics.from_model(self.model, camera or self.depth_camera)

    def T_world_bin(self) -> np.ndarray:
        return frames.T_world_site(self.model, self.data, self.bin_site)

    def T_world_cam(self, camera: str | None = None) -> np.ndarray:
        return frames.T_world_cam(self.model, self.data, camera or self.depth_camera)

    def T_bin_cam(self, camera: str | None = None) -> np.ndarray:
        """Ground-truth camera -> bin transform."""
        return frames.inv(self.T_world_bin()) @ self.T_world_cam(camera)

    def T_world_base(self) -> np.ndarray:
        """Robot base frame (the arm's root body)."""
        return frames.T_world_body(self.model, self.data, self.task.arm.mjcf_model.worldbody.body[0].full_identifier)

    def set_mocap(self, board: str, T_world_board: np.ndarray) -> None:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self.boards[board])
        mid = self.model.body_mocapid[bid]
        self.data.mocap_pos[mid] = T_world_board[:3, 3]
        self.data.mocap_quat[mid] = frames.R_to_quat(T_world_board[:3, :3])
        self.forward()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> "Cell":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_cell(*, bin_board: str | None = None, tool_board: str | None = None, handheld_board: str | None = None,
               box_skus: list[int] | None = None, box_set: str = "env2r") -> Cell:
    """The twin cell with the named boards (``calibration.board.PRESETS`` names, or None for none).

    bin_board lies in the bin at :func:`bin_board_pose`; tool_board rides on the tool at :func:`tool_board_pose`;
    handheld_board hangs on a mocap body (move it with :meth:`Cell.set_mocap`), parked out of view at start.
    box_skus: catalogue indices of the box slots (default one slot); boxes stay parked until placed
    (``calibration.capture.place_box``).
    """
    skus = [0] if box_skus is None else list(box_skus)
    task = PackingTask(box_set, max_boxes=len(skus), sequence=skus)
    task.initialize_episode_mjcf(np.random.RandomState(0))  # sizes the slots from the fixed sequence
    arena = task.arena
    boards: dict[str, str] = {}
    T_bin_board = None
    if bin_board is not None:
        spec = get_spec(bin_board)
        T_bin_board = bin_board_pose(spec, arena.geometry.inner[1])
        T_binbody_site = frames.se3(np.eye(3), arena.bin_origin.pos) @ T_bin_board
        boards[spec.name] = _attach(_site(arena.bin_origin.parent, "calib_bin_board", T_binbody_site), spec)
    if tool_board is not None:
        spec = get_spec(tool_board)
        root = task.gripper.mjcf_model.worldbody.body[0]
        boards[spec.name] = _attach(_site(root, "calib_tool_board", tool_board_pose(spec)), spec)
    if handheld_board is not None:
        spec = get_spec(handheld_board)
        body = arena.mjcf_model.worldbody.add("body", name=f"charuco_{spec.name}_mocap", mocap=True, pos=[0, 0, -2])
        _attach(_site(body, "calib_handheld_board", np.eye(4)), spec)
        boards[spec.name] = body
    physics = mjcf.Physics.from_mjcf_model(arena.mjcf_model)
    task.after_compile(physics, None)
    task.initialize_episode(physics, None)
    boards = {k: b.full_identifier for k, b in boards.items()}
    cell = Cell(task, physics, task.handles.camera, RGB_CAMERA,
                arena.bin_origin.full_identifier, task.gripper.tcp_site.full_identifier,
                task.arm.flange_site.full_identifier, boards, T_bin_board)
    mujoco.mj_forward(cell.model, cell.data)
    return cell
