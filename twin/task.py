"""The packing task: composer entities (arena, UR5e, suction tool, box slots, camera) and an episode
that presents boxes from a sequence at the pick station.

Boxes live in a fixed pool of slots (one free body each, sized to the episode's SKUs before
compilation). A slot not yet in play is parked: no collisions and gravity-compensated, below the
table and out of the camera's view. `present_box` brings the next slot to the pick station with the
arrival jitter; the suction weld for each slot is a model equality, off until a seal forms.

`PackingTwin` drives an episode: pick (approach, seal, lift), place (transfer over the walls, descend,
touch down at constant speed until the box meets its support, vent, retreat), and reads each
placement's outcome from the settled physics (twin.outcome).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable

from agents.boxes import BoxSet, Sku, load_box_set
from twin.arena import PackingArena
from twin.arm import HOME, UR5e
from twin.gripper import SuctionGripper
from twin.heightmap import CellRule, true_heightmap_from_physics
from twin.motion import HOME_YAW, ArmIK, Executor, MotionSpec, MoveStatus, build_ik_model, wrap
from twin.outcome import Outcome, PlacementResult, Tolerance, classify, yaw_error
from twin.profile import CellProfile, load_profile
from twin.props import BOX_CONAFFINITY, BOX_CONTYPE, Arrival, CardboardBox
from twin.suction import Suction, VacuumSpec

CONTROL_DT = 0.01  # [s] servo set-point period (UR e-series controllers run at 500 Hz; 100 Hz set-points here)
PHYSICS_DT = 0.002  # [s] MuJoCo step, as assets/cell/cell.xml sets it (composer overrides the MJCF option with this)
PARK_XY = (0.6, -0.6)  # [m] parking row origin, under the table's free end
PARK_Z = -0.5  # [m]


def quat_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@dataclass
class Handles:
    """Compiled-model indices the controller needs (filled after compilation)."""

    qadr: np.ndarray            # arm joint qpos addresses (6,)
    dadr: np.ndarray            # arm joint dof addresses (6,)
    act: np.ndarray             # arm actuator ids (6,)
    tcp: int                    # site id
    cup_body: int
    cup_geom: int
    tool_geoms: np.ndarray
    box_body: np.ndarray        # per slot
    box_geom: np.ndarray
    box_qadr: np.ndarray        # free-joint qpos address per slot
    box_dadr: np.ndarray
    weld: np.ndarray            # equality id per slot
    bin_origin: int             # site id
    pick_site: int
    camera: str                 # compiled camera name
    static_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, int))


class PackingTask(composer.Task):
    """Online packing episode on the twin.

    box_set: name or path (agents.boxes); max_boxes: slot pool size; arrival: pick-station jitter;
    sequence: optional fixed list of SKU indices (else drawn uniformly per episode from random_state);
    profile: twin.profile.CellProfile (cartons and friction drawn per box from `profile_rng`, the cup's compliance)."""

    def __init__(self, box_set: str | BoxSet = "env2r", max_boxes: int = 24, arrival: Arrival = Arrival(),
                 sequence: list[int] | None = None, camera_observables: bool = False,
                 profile: CellProfile | str | None = None, profile_rng: np.random.Generator | None = None):
        self.box_set = load_box_set(box_set) if not isinstance(box_set, BoxSet) else box_set
        if self.box_set.skus is None:
            raise ValueError(f"box set {self.box_set.name!r} has no SKU catalogue; the twin needs physical boxes (use 'env2r')")
        if self.box_set.friction is None:
            raise ValueError(f"box set {self.box_set.name!r} lacks material.friction_cardboard_cardboard")
        if max_boxes < 1:
            raise ValueError(f"max_boxes must be >= 1, got {max_boxes}")
        self.arrival = arrival
        self.max_boxes = int(max_boxes)
        self.profile = load_profile(profile)
        self.profile_rng = profile_rng if profile_rng is not None else np.random.default_rng(0)
        self._fixed_sequence = None if sequence is None else [int(s) for s in sequence]
        if self._fixed_sequence is not None:
            bad = [s for s in self._fixed_sequence if not 0 <= s < len(self.box_set.skus)]
            if bad or len(self._fixed_sequence) > self.max_boxes:
                raise ValueError(f"sequence needs <= {self.max_boxes} SKU indices in 0..{len(self.box_set.skus) - 1}, got {sequence}")
        self._arena = PackingArena(bin_size=self.box_set.bin_size, cell_mm=self.box_set.cell_mm)
        self._arm = UR5e()
        self._gripper = SuctionGripper()
        self._arm.attach_tool(self._gripper)
        if self.profile.cup.compliant:
            self._gripper.make_compliant(self.profile.cup)
        self._arena.attach(self._arm, attach_site=self._arena.robot_mount)
        self._boxes = []
        self._box_joints = []
        self._welds = []
        for i in range(self.max_boxes):
            box = CardboardBox(name=f"box{i:02d}", friction=self.box_set.friction)
            frame = self._arena.add_free_entity(box)
            self._boxes.append(box)
            self._box_joints.append(frame.freejoint)
            # Suction = weld cup<-box; relpose written at seal time (twin/suction.py). solref 5 ms:
            # stiff enough that a held box follows the cup to ~0.1 mm at rest.
            self._welds.append(self._arena.mjcf_model.equality.add(
                "weld", name=f"suction_{i:02d}", body1=self._gripper.cup_body, body2=box.body,
                active=False, solref=[0.005, 1.0]))
        self.sequence: list[Sku] = []
        self.next_index = 0
        self.handles: Handles | None = None
        self._arm.observables.joint_positions.enabled = True
        self._arm.observables.joint_velocities.enabled = True
        self._renderers = {}
        self._task_observables = {}
        if camera_observables:
            # twin.camera's renderer (mujoco.Renderer: metric depth along the optical axis), one per camera and model
            from twin.camera import CameraRenderer

            def render(kind: str, camera: str):
                def fn(physics):
                    r = self._renderers.get(kind)
                    if r is None or r.model is not physics.model.ptr:
                        r = self._renderers[kind] = CameraRenderer(physics.model.ptr, camera)
                    return r.depth(physics.data.ptr) if kind == "depth" else r.rgb(physics.data.ptr)
                return fn

            cam = self._arena.camera.full_identifier
            for kind, name in (("depth", cam), ("rgb", cam + "_rgb")):
                obs = observable.Generic(render(kind, name))
                obs.enabled = True
                self._task_observables[kind] = obs

    # composer.Task interface -------------------------------------------------------------------
    @property
    def root_entity(self):
        return self._arena

    @property
    def task_observables(self):
        return self._task_observables

    @property
    def arena(self) -> PackingArena:
        return self._arena

    @property
    def arm(self) -> UR5e:
        return self._arm

    @property
    def gripper(self) -> SuctionGripper:
        return self._gripper

    @property
    def boxes(self) -> list[CardboardBox]:
        return self._boxes

    def initialize_episode_mjcf(self, random_state):
        skus = self.box_set.skus
        if self._fixed_sequence is not None:
            idx = self._fixed_sequence
        else:
            idx = [int(i) for i in random_state.randint(len(skus), size=self.max_boxes)]
        self.sequence = [skus[i] for i in idx]
        for i, box in enumerate(self._boxes):
            sku = self.sequence[i] if i < len(self.sequence) else None
            if sku is None:
                box.set_sku(None)
            else:  # the carton as made: size, mass and friction drawn about the catalogue (nothing drawn when ideal)
                size, mass, friction = self.profile.draw_box(sku.size_mm, sku.mass_g, self.profile_rng)
                box.set_sku(sku, size_mm=size, mass_g=mass, friction=friction)

    def after_compile(self, physics, random_state):
        self.handles = self._make_handles(physics)

    def initialize_episode(self, physics, random_state):
        self._arm.set_joint_positions(physics, HOME)
        m, d = physics.model.ptr, physics.data.ptr
        for i in range(self.max_boxes):
            self.park(m, d, i)
        self.next_index = 0
        mujoco.mj_forward(m, d)

    def before_step(self, physics, action, random_state):
        physics.bind(self._arm.actuators).ctrl = action

    def action_spec(self, physics):
        from dm_env import specs
        lo, hi = physics.bind(self._arm.actuators).ctrlrange.T
        return specs.BoundedArray((6,), np.float64, lo, hi, name="joint_targets")

    def get_reward(self, physics):
        return 0.0

    # slots ------------------------------------------------------------------------------------
    def _make_handles(self, physics) -> Handles:
        b = physics.bind
        joints = self._arm.joints
        qadr = b(self._box_joints).qposadr
        dadr = b(self._box_joints).dofadr
        tool_geoms = [b(g).element_id for g in self._gripper.mjcf_model.find_all("geom") if g.contype]
        static = [b(g).element_id for g in self._arena.wall_geoms + [self._arena.floor_geom]]
        return Handles(
            qadr=np.array(b(joints).qposadr), dadr=np.array(b(joints).dofadr), act=np.array(b(self._arm.actuators).element_id),
            tcp=b(self._gripper.tcp_site).element_id, cup_body=b(self._gripper.cup_body).element_id,
            cup_geom=b(self._gripper.cup_geom).element_id, tool_geoms=np.array(tool_geoms),
            box_body=np.array([b(x.body).element_id for x in self._boxes]),
            box_geom=np.array([b(x.geom).element_id for x in self._boxes]),
            box_qadr=np.array(qadr), box_dadr=np.array(dadr),
            weld=np.array([b(w).element_id for w in self._welds]),
            bin_origin=b(self._arena.bin_origin).element_id, pick_site=b(self._arena.pick_site).element_id,
            camera=self._arena.camera.full_identifier, static_geoms=np.array(static))

    def park(self, m: mujoco.MjModel, d: mujoco.MjData, i: int):
        """Take slot i out of play: no contacts, gravity-compensated, still, below the table."""
        h = self.handles
        g, body = h.box_geom[i], h.box_body[i]
        m.geom_contype[g] = 0
        m.geom_conaffinity[g] = 0
        m.body_gravcomp[body] = 1.0
        d.eq_active[h.weld[i]] = 0
        q = h.box_qadr[i]
        d.qpos[q:q + 3] = (PARK_XY[0] + 0.2 * (i % 6), PARK_XY[1] + 0.2 * (i // 6), PARK_Z)
        d.qpos[q + 3:q + 7] = (1, 0, 0, 0)
        d.qvel[h.box_dadr[i]:h.box_dadr[i] + 6] = 0

    def activate(self, m: mujoco.MjModel, i: int):
        h = self.handles
        m.geom_contype[h.box_geom[i]] = BOX_CONTYPE
        m.geom_conaffinity[h.box_geom[i]] = BOX_CONAFFINITY
        m.body_gravcomp[h.box_body[i]] = 0.0

    def present_box(self, m: mujoco.MjModel, d: mujoco.MjData, rng: np.random.Generator, slot: int | None = None) -> int:
        """Bring the next box (or `slot`) onto the pick station with the arrival jitter; returns the slot."""
        i = self.next_index if slot is None else int(slot)
        if i >= len(self.sequence) or i >= self.max_boxes:
            raise IndexError(f"no box left: the episode has {min(len(self.sequence), self.max_boxes)} boxes; raise max_boxes")
        h = self.handles
        self.activate(m, i)
        dxy, dyaw = self.arrival.sample(rng)
        site = d.site_xpos[h.pick_site]
        half = np.asarray(m.geom_size[h.box_geom[i]])
        q = h.box_qadr[i]
        d.qpos[q:q + 3] = (site[0] + dxy[0], site[1] + dxy[1], site[2] + half[2] + 1e-4)
        d.qpos[q + 3:q + 7] = quat_yaw(dyaw)
        d.qvel[h.box_dadr[i]:h.box_dadr[i] + 6] = 0
        mujoco.mj_forward(m, d)
        if slot is None:
            self.next_index += 1
        return i

    def place_directly(self, m: mujoco.MjModel, d: mujoco.MjData, i: int, pos, yaw: float):
        """Put slot i at a world pose (box centre) at rest: scene set-up for tests and benchmarks.
        The slot counts as used: present_box continues after it."""
        self.activate(m, i)
        self.next_index = max(self.next_index, i + 1)
        h = self.handles
        q = h.box_qadr[i]
        d.qpos[q:q + 3] = pos
        d.qpos[q + 3:q + 7] = quat_yaw(yaw)
        d.qvel[h.box_dadr[i]:h.box_dadr[i] + 6] = 0


@dataclass(frozen=True)
class GraspSensing:
    """How well the cell knows the held box's pose relative to the cup (what the placement is planned
    from): Gaussian error per world axis xy_sigma [m] and in yaw yaw_sigma [rad], drawn per pick.
    Default 0.5 mm / 0.2 deg, assumed for a 2D camera over the pick station (~0.3 mm/px, box edges
    fitted with sub-pixel lines); zeros = the exact pose from physics."""

    xy_sigma: float = 0.0005
    yaw_sigma: float = float(np.deg2rad(0.2))


PROFILE_STREAM = 0x50524F46  # second word of the profile generator's seed ([seed, PROFILE_STREAM]): apart from the twin's


def move_camera(m: mujoco.MjModel, camera: str, dpos: np.ndarray, drot: np.ndarray) -> None:
    """Move a model camera by a rigid error in its own frame: translation dpos [m] (3,), rotation vector drot [rad]."""
    cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        raise ValueError(f"no camera {camera!r} in the model")
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.cam_quat[cid])
    m.cam_pos[cid] += R.reshape(3, 3) @ np.asarray(dpos, float)
    dq = np.zeros(4)
    mujoco.mju_axisAngle2Quat(dq, np.asarray(drot, float) / max(np.linalg.norm(drot), 1e-12), float(np.linalg.norm(drot)))
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, m.cam_quat[cid].copy(), dq)
    m.cam_quat[cid] = q


def make_environment(box_set: str = "env2r", seed: int = 0, **task_kwargs) -> composer.Environment:
    """A composer Environment over PackingTask (action = the six joint set-points, [rad])."""
    task = PackingTask(box_set, **task_kwargs)
    task.set_timesteps(control_timestep=CONTROL_DT, physics_timestep=PHYSICS_DT)
    return composer.Environment(task, random_state=np.random.RandomState(seed), strip_singleton_obs_buffer_dim=True)


class PackingTwin:
    """The digital twin driven step by step: present a box, pick it, place it at a grid action,
    read the outcome from physics. Boxes are placed with the convention of CONVENTIONS.md.

    box_set: agents.boxes name/path; seed: one seed for the composer random state and the twin's rng;
    sequence: fixed SKU indices (else random per episode); motion/vacuum/tolerance: the specs of
    twin.motion, twin.suction, twin.outcome; profile: twin.profile.CellProfile or its name (default ideal):
    its draws come from their own generator, seeded from `seed`, and its pick sensing replaces `sensing`
    unless the profile is ideal."""

    def __init__(self, box_set: str | BoxSet = "env2r", seed: int = 0, max_boxes: int = 24,
                 sequence: list[int] | None = None, arrival: Arrival = Arrival(), motion=None, vacuum=None, tolerance=None,
                 sensing: GraspSensing = GraspSensing(), profile: CellProfile | str | None = None):
        self.profile = load_profile(profile)
        self.profile_rng = np.random.default_rng([int(seed), PROFILE_STREAM])
        self.env = make_environment(box_set, seed=seed, max_boxes=max_boxes, sequence=sequence, arrival=arrival,
                                    profile=self.profile, profile_rng=self.profile_rng)
        self.task: PackingTask = self.env.task
        self.box_set = self.task.box_set
        self.rng = np.random.default_rng(seed)
        if not self.profile.is_ideal():
            pk = self.profile.pick
            sensing = GraspSensing(pk.xy_sigma_mm * 1e-3, float(np.deg2rad(pk.yaw_sigma_deg)))
        self.motion = motion or MotionSpec()
        self.vacuum = vacuum or VacuumSpec()
        self.tolerance = tolerance or Tolerance()
        self.sensing = sensing
        W, L, H = self.box_set.bin_size
        self.c = self.box_set.cell_mm / 1000.0
        self.ik = ArmIK(build_ik_model(self.box_set.bin_size, self.box_set.cell_mm), dt=self.motion.ik_dt)
        self.reset()

    # episode ---------------------------------------------------------------------------------
    def reset(self):
        self.env.reset()
        p = self.env.physics
        self.m, self.d = p.model.ptr, p.data.ptr
        h = self.task.handles
        self.h = h
        self.suction = Suction(self.m, h.cup_body, h.cup_geom, h.tcp, h.box_body, h.box_geom, h.weld, self.vacuum)
        prof, prng = self.profile, self.profile_rng
        cam_err = prof.draw_camera_error(prng)
        if cam_err is not None:  # the camera is not quite where the calibration file says
            move_camera(self.m, h.camera, *cam_err)
        self.bin_error = prof.draw_bin_error(prng)  # where the arm aims the bin frame, against where it is
        offset = prof.draw_joint_offset(prng, len(h.qadr))
        if offset is not None:  # the servos hold HOME + offset; the encoders report HOME
            self.d.qpos[h.qadr] += offset
            self.d.ctrl[h.act] = self.d.qpos[h.qadr]
            mujoco.mj_forward(self.m, self.d)
        self.ik.set_q(HOME)
        delay = int(round(prof.servo.delay_ms * 1e-3 / self.m.opt.timestep))
        self.exec = Executor(self.m, self.d, self.ik, self.suction, h.qadr, h.act, self.motion, delay_steps=delay,
                             joint_offset=offset)
        self.placed: list[int] = []
        self.dropped_slots: list[int] = []
        self.current: int | None = None
        self._grasp = None
        return self

    @property
    def bin_origin(self) -> np.ndarray:
        return self.d.site_xpos[self.h.bin_origin].copy()

    def sku(self, slot: int) -> Sku:
        return self.task.sequence[slot]

    def box_pose(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """(centre [m] world, rotation 3x3) of slot's box."""
        g = self.h.box_geom[slot]
        return self.d.geom_xpos[g].copy(), self.d.geom_xmat[g].reshape(3, 3).copy()

    def box_cells(self, slot: int) -> tuple[int, int, int]:
        return self.sku(slot).cells

    def present_next(self) -> int:
        """Next box of the sequence onto the pick station; returns its slot."""
        self.current = self.task.present_box(self.m, self.d, self.rng)
        return self.current

    def wall_top(self) -> float:
        return self.bin_origin[2] + self.task.arena.geometry.wall_height

    def stack_top(self) -> float:
        """Highest top face of the boxes in the bin [m, world z]."""
        top = self.bin_origin[2]
        for s in self.placed:
            g = self.h.box_geom[s]
            top = max(top, self.d.geom_xpos[g][2] + float(np.abs(self.d.geom_xmat[g].reshape(3, 3)[2]) @ self.m.geom_size[g]))
        return top

    # pick and place ----------------------------------------------------------------------------
    def pick(self, grasp_offset=(0.0, 0.0)):
        """Pick the box at the station and lift it to transfer height. grasp_offset: cup centre from the
        top-face centre along the box's x and y axes [m] (a perception error or a deliberate bad grasp).
        Returns None on success, else a PlacementResult with NO_SEAL / DROPPED / IK_FAILED."""
        if self.current is None:
            raise RuntimeError("no box at the pick station; call present_next() first")
        t_wall, t_sim = time.perf_counter(), self.d.time
        slot, ex, s = self.current, self.exec, self.motion
        self.exec.dropped = False
        pos, R = self.box_pose(slot)
        half_z = float(self.m.geom_size[self.h.box_geom[slot]][2])
        top = pos[2] + half_z
        pos = pos + R[:, :2] @ np.asarray(grasp_offset, float)
        box_yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        _, yaw_now = ex.tcp_target_now()
        k = np.round(wrap(HOME_YAW - box_yaw) / (np.pi / 2))
        tool_yaw = box_yaw + k * np.pi / 2
        safe = max(self.wall_top(), self.stack_top(), top) + 2 * half_z + s.clearance
        fail = lambda o, msg: PlacementResult(o, slot, (-1, -1, -1), sim_time=self.d.time - t_sim,
                                              wall_time=time.perf_counter() - t_wall, detail=msg)
        p_now, _ = ex.tcp_target_now()
        steps = [((p_now[0], p_now[1], max(p_now[2], safe)), yaw_now, s.vertical_speed),
                 ((pos[0], pos[1], max(p_now[2], safe)), tool_yaw, s.tool_speed),
                 ((pos[0], pos[1], top + s.pregrasp), tool_yaw, s.vertical_speed)]
        for p1, y1, v in steps:
            st = ex.move(p1, y1, v)
            if st == MoveStatus.IK_FAILED:
                return fail(Outcome.IK_FAILED, f"approach to {np.round(p1, 3)}")
        st = ex.move((pos[0], pos[1], top - s.press), tool_yaw, s.vertical_speed / 2)
        if st == MoveStatus.IK_FAILED:
            return fail(Outcome.IK_FAILED, "grasp")
        ex.wait_servo(0.2)
        got, chk = self.suction.try_grip(self.d)
        if got is None or got != slot:
            ex.move((pos[0], pos[1], safe), tool_yaw, s.vertical_speed)
            self._after_drop(slot)
            return fail(Outcome.NO_SEAL, chk.reason)
        st = ex.move((pos[0], pos[1], safe), tool_yaw, s.vertical_speed)
        if st == MoveStatus.IK_FAILED:
            return fail(Outcome.IK_FAILED, "lift")
        if self.suction.held is None:
            self._after_drop(slot)
            return fail(Outcome.DROPPED, "vacuum let go during the lift")
        self._grasp = (t_wall, t_sim)
        return None

    def place(self, action, support_cells: int | None = None, heightmap=None):
        """Carry the held box to grid action (r, x, y) with its bottom at `support_cells` (cells; default
        the true support under the footprint), release, retreat, settle; returns a PlacementResult.
        heightmap: int [W, L] the plan was made on (default the true one), for the obstacles next to
        the footprint."""
        r, x, y = (int(v) for v in action)
        slot, ex, s = self.current, self.exec, self.motion
        if slot is None or self.suction.held != slot:
            raise RuntimeError("no box held; call pick() first and check its result")
        W, L, H = self.box_set.bin_size
        w, l, dcells = self.box_cells(slot)
        wp, lp = (l, w) if r == 1 else (w, l)
        if r not in (0, 1) or not (0 <= x <= W - wp and 0 <= y <= L - lp):
            raise ValueError(f"action (r={r}, x={x}, y={y}) puts a {wp}x{lp}-cell footprint outside the {W}x{L} bin; "
                             f"need r in {{0,1}}, 0<=x<={W - wp}, 0<=y<={L - lp}")
        t_wall, t_sim = self._grasp if self._grasp else (time.perf_counter(), self.d.time)
        if support_cells is None:
            support_cells = int(self.true_heightmap()[x:x + wp, y:y + lp].max())
        o_true = self.bin_origin
        c = self.c
        yaw_plan = r * np.pi / 2
        local = np.array([(x + wp / 2) * c, (y + lp / 2) * c, 0.0])
        centre_plan = o_true + local  # where the plan wants the box (the outcome is judged against it)
        o, yaw_aim = o_true, 0.0
        if self.bin_error is not None:  # the arm's idea of the bin frame (calibration residual)
            o, yaw_aim = o_true + self.bin_error[0], self.bin_error[1]
        ca, sa = np.cos(yaw_aim), np.sin(yaw_aim)
        centre_aim = o + np.array([ca * local[0] - sa * local[1], sa * local[0] + ca * local[1], 0.0])
        z_bottom = o[2] + support_cells * c
        before = {sl: self.box_pose(sl)[0] for sl in self.placed}
        res = lambda o_, msg="", **kw: PlacementResult(o_, slot, (r, x, y), sim_time=self.d.time - t_sim,
                                                        wall_time=time.perf_counter() - t_wall, detail=msg, **kw)
        pos_b, R_b = self.box_pose(slot)
        half = self.m.geom_size[self.h.box_geom[slot]]
        half_z = float(np.abs(R_b[2]) @ half)
        # the cell plans with the catalogue height (what it knows of the carton), measured down from the top face
        half_z_plan = float(np.abs(R_b[2]) @ (np.asarray(self.sku(slot).size_mm, float) / 2000.0))
        hz_err = half_z - half_z_plan
        if abs(hz_err) < 1e-9:  # a catalogue-exact carton (the MJCF round trip may leave ~1e-17)
            hz_err, half_z_plan = 0.0, half_z
        p_tcp, yaw_tcp = ex.tcp_target_now()
        d_tcp = self.d.site_xpos[self.h.tcp].copy()
        box_yaw = float(np.arctan2(R_b[1, 0], R_b[0, 0]))
        # the pose as sensed, not as it is
        pos_b = pos_b + np.r_[self.rng.normal(0.0, self.sensing.xy_sigma, 2), hz_err]
        box_yaw += float(self.rng.normal(0.0, self.sensing.yaw_sigma))
        delta = wrap(yaw_plan + yaw_aim - box_yaw, np.pi)
        cz, sz = np.cos(delta), np.sin(delta)
        Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        off = Rz @ (pos_b - d_tcp)                      # box centre from tcp after the tool turns by delta
        yaw_place = yaw_tcp + delta
        aim = centre_aim.copy()
        box_target = np.array([aim[0], aim[1], z_bottom + half_z_plan])
        tcp_place = box_target - off
        safe = max(self.wall_top(), self.stack_top()) + 2 * half_z + s.clearance
        safe = max(safe, p_tcp[2])
        st = ex.move((tcp_place[0], tcp_place[1], safe), yaw_place, s.tool_speed)
        if st == MoveStatus.IK_FAILED:
            return res(Outcome.IK_FAILED, f"transfer to {np.round(tcp_place[:2], 3)}")
        if st == MoveStatus.DROPPED or self.suction.held is None:
            self._after_drop(slot)
            return res(Outcome.DROPPED, "vacuum let go in transit")
        g = self.h.box_geom[slot]
        # guarded descent (the cell's stand-in for the arm's force sensing): a contact of the held box
        # stops it; above the expected support it is an obstacle (a wall rim, a neighbour's edge), so the
        # box backs up and shifts away from the contacts; near the support it ends the descent there
        # fast (unguarded) down to just above the highest thing next to the footprint: the bin wall if
        # the footprint touches one, else the heightmap one cell around it; guarded and slow below
        hm = self.true_heightmap() if heightmap is None else np.asarray(heightmap)
        ring = hm[max(x - 1, 0):x + wp + 1, max(y - 1, 0):y + lp + 1]
        obstacle = o[2] + max(int(ring.max()), support_cells) * c
        at_wall = x == 0 or y == 0 or x + wp == W or y + lp == L
        if at_wall:
            obstacle = max(obstacle, self.wall_top())
        guard_speed = s.wall_guard_speed if at_wall else s.guard_speed
        z_guard = tcp_place[2] + max(obstacle - z_bottom, 0.0) + s.touch_above
        st = ex.move((tcp_place[0], tcp_place[1], min(z_guard, safe)), yaw_place, s.vertical_speed)
        if st == MoveStatus.IK_FAILED:
            return res(Outcome.IK_FAILED, "descent")
        nudges = 0
        for phase in ("guarded", "touch"):
            z_end = tcp_place[2] + (s.touch_above if phase == "guarded" else -s.touch_below)
            while True:
                if phase == "guarded":
                    st = ex.move((tcp_place[0], tcp_place[1], z_end), yaw_place, guard_speed, until=self._box_touches)
                else:
                    st = ex.move((tcp_place[0], tcp_place[1], z_end), yaw_place, until=self._box_touches,
                                 const_speed=s.touch_speed)
                if st == MoveStatus.IK_FAILED:
                    return res(Outcome.IK_FAILED, f"{phase} descent")
                if self.suction.held is None:
                    self._after_drop(slot)
                    return res(Outcome.DROPPED, f"vacuum let go in the {phase} descent")
                if st != MoveStatus.STOPPED:
                    break
                away, side, depth = self._away_from_contacts(g)
                self._freeze()
                pos_now, R_now = self.box_pose(slot)
                bottom_now = pos_now[2] - float(np.abs(R_now[2]) @ half) + 2 * hz_err  # top face - catalogue height
                on_support = not side and bottom_now < z_bottom + s.support_tol
                if on_support or nudges >= s.max_nudges or away is None:
                    break  # on its support (or out of retries): release here
                nudges += 1
                shift = away * min(depth + s.nudge_margin, s.nudge)  # just clear the overlap, at most nudge
                tcp_place[:2] += shift
                aim[:2] += shift
                p_now, _ = ex.tcp_target_now()
                ex.move((tcp_place[0], tcp_place[1], p_now[2] + s.backoff), yaw_place, s.vertical_speed / 4)
            if st == MoveStatus.STOPPED:
                break
        # stop the set-point where the arm is, let the contact load, then vent the cup
        self._freeze()
        ex.hold(0.04)
        self.suction.release(self.d)
        ex.hold(0.04)
        p_now, _ = ex.tcp_target_now()
        st = ex.move((p_now[0], p_now[1], safe), yaw_place, s.tool_speed)
        ex.hold(s.settle)
        self.placed.append(slot)
        self.current = None
        self._grasp = None
        # outcome from the real pose
        pos, R = self.box_pose(slot)
        v = np.linalg.norm(self.d.qvel[self.h.box_dadr[slot]:self.h.box_dadr[slot] + 3])
        rel = pos - o_true
        inside = bool(0 <= rel[0] <= W * c and 0 <= rel[1] <= L * c and rel[2] > -0.005)
        pos_err = float(np.linalg.norm(pos[:2] - centre_plan[:2]))
        square = abs(half[0] - half[1]) < 1e-4
        yerr = yaw_error(R, yaw_plan, square)
        tilt = float(np.arccos(np.clip(np.max(np.abs(R[2])), -1, 1)))
        bottom = pos[2] - float(np.abs(R[2]) @ half)
        dist = max([float(np.linalg.norm(self.box_pose(sl)[0] - p0)) for sl, p0 in before.items()] or [0.0])
        out = classify(pos_err, yerr, tilt, float(v), inside, self.tolerance, dist)
        return res(out, "retreat IK failed" if st == MoveStatus.IK_FAILED else "", pos_err_mm=pos_err * 1e3,
                   aim_err_mm=float(np.linalg.norm(pos[:2] - aim[:2])) * 1e3, z_err_mm=(bottom - (o_true[2] + support_cells * c)) * 1e3,
                   yaw_err_deg=float(np.rad2deg(yerr)), tilt_deg=float(np.rad2deg(tilt)), disturbance_mm=dist * 1e3)

    def _box_touches(self) -> bool:
        """The held box touches anything but the cup."""
        n = self.d.ncon
        if n == 0:
            return False
        g, cup = int(self.h.box_geom[self.current]), int(self.h.cup_geom)
        for a, b in self.d.contact.geom[:n].tolist():  # a plain loop: ncon is small, numpy calls cost more
            if (a == g and b != g and b != cup) or (b == g and a != g and a != cup):
                return True
        return False

    def _away_from_contacts(self, g: int) -> tuple[np.ndarray | None, bool, float]:
        """(unit xy direction that moves box geom g off what it touches, or None; whether any contact
        pushes mostly sideways: a wall or a neighbour's face; [m] the largest footprint overlap along
        the axes moved on, 0 when only faces touch). For each touched box geom (walls are box geoms
        too) the two world-aligned footprints overlap least along the axis to move on, away from the
        other's centre."""
        n = self.d.ncon
        cg = self.d.contact.geom[:n]
        sel = ((cg[:, 0] == g) | (cg[:, 1] == g)) & (cg[:, 0] != self.h.cup_geom) & (cg[:, 1] != self.h.cup_geom)
        if not sel.any():
            return None, False, 0.0
        side = bool(np.any(np.abs(self.d.contact.frame[:n][sel][:, 2]) < 0.7))

        def aabb(geom):
            ext = np.abs(self.d.geom_xmat[geom].reshape(3, 3)) @ self.m.geom_size[geom]
            return self.d.geom_xpos[geom][:2], ext[:2]

        ca, ea = aabb(g)
        v = np.zeros(2)
        depth = 0.0
        for other in {int(b) if a == g else int(a) for a, b in cg[sel]}:
            if self.m.geom_type[other] != mujoco.mjtGeom.mjGEOM_BOX:
                continue
            cb, eb = aabb(other)
            overlap = ea + eb - np.abs(ca - cb)
            k = int(np.argmin(overlap))
            v[k] += np.sign(ca[k] - cb[k]) or 1.0
            depth = max(depth, float(overlap[k]))
        norm = float(np.linalg.norm(v))
        return (v / norm if norm > 1e-6 else None), side, depth

    def _freeze(self) -> None:
        """Hold the arm where it is: IK and servo set-point to the measured joints."""
        q = self.exec.measured_q()
        self.ik.set_q(q)
        self.exec.command(q)
        self.exec.q_ref = q
        self.exec._qdot_prev[:] = 0.0

    def _after_drop(self, slot: int):
        """A lost box is cleared from the cell (an operator would remove it) so the episode can go on."""
        self.exec.hold(0.3)
        self.task.park(self.m, self.d, slot)
        self.current = None
        self._grasp = None
        self.dropped_slots.append(slot)

    def pick_and_place(self, action, support_cells: int | None = None):
        """present_next + pick + place."""
        self.present_next()
        fail = self.pick()
        return fail if fail is not None else self.place(action, support_cells)

    # heightmaps ---------------------------------------------------------------------------------
    def true_heightmap(self) -> np.ndarray:
        """Exact heightmap int64 [W, L] in cells of the boxes in the bin, from their real poses, under
        the cell rule perception uses (twin.heightmap.CellRule)."""
        if not self.placed:
            W, L, _ = self.box_set.bin_size
            return np.zeros((W, L), np.int64)
        rule = CellRule.from_box_set(self.box_set)
        return true_heightmap_from_physics(self.m, self.d, rule, geoms=[int(self.h.box_geom[s]) for s in self.placed]).heightmap
