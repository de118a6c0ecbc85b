"""Arm motion with mink: differential IK on the tcp (pointing down), streamed along Cartesian paths.

The IK runs on a kinematic copy of the cell (arena + arm + tool, no boxes) so its configuration is
just the six arm joints. Tasks: FrameTask on `tcp`, PostureTask towards home. Limits: joint range
(ConfigurationLimit), joint speed (VelocityLimit, 180 deg/s = the UR5e rating, scaled by
`speed_scale`), and CollisionAvoidanceLimit between the forearm/wrists/tool and the bin walls and
camera bracket. The output is a joint set-point stream for the position servos (twin.arm).
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, fields, replace

import mink
import mujoco
import numpy as np

from twin.arena import build_model
from twin.arm import HOME, JOINTS

MAX_JOINT_SPEED = np.pi  # [rad/s] UR5e rating, all joints (UR5e technical specification)
R_DOWN = np.diag([1.0, -1.0, -1.0])  # tcp z along world -z, tcp x along world x
HOME_YAW = np.pi / 2  # [rad] tcp x heading at the home keyframe (FK of HOME)


def tool_down(yaw: float) -> np.ndarray:
    """Rotation of a tcp pointing straight down whose x axis has heading `yaw` [rad] in the world xy plane."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_DOWN


def build_ik_model(bin_size=(30, 30, 30), cell_mm: float = 10.0) -> mujoco.MjModel:
    """Kinematic model for the IK: the cell with the arm and tool, no boxes."""
    return build_model(bin_size, cell_mm)


@dataclass(frozen=True)
class IKResult:
    """q: joint angles [rad] (6,); pos_err: [m]; rot_err: [rad]; iterations; converged."""

    q: np.ndarray
    pos_err: float
    rot_err: float
    iterations: int
    converged: bool


class ArmIK:
    """mink IK for the cell. `speed_scale` in (0, 1] scales the joint speed limit."""

    ARM_COLLIDERS = ("forearm_collision", "wrist_1_housing_collision", "wrist_1_collision", "wrist_2_collision",
                     "wrist_3_collision", "ejector_collision", "tube_collision")
    CELL_COLLIDERS = ("bin_wall_near", "bin_wall_far", "bin_wall_left", "bin_wall_right", "bracket_boom", "bracket_post")

    def __init__(self, model: mujoco.MjModel, dt: float = 0.02, speed_scale: float = 1.0,
                 min_clearance: float = 0.01, prefix: str = "ur5e/"):
        if not 0 < speed_scale <= 1:
            raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale}")
        self.model = model
        self.dt = float(dt)
        names = [prefix + j for j in JOINTS]
        self.qadr = np.array([model.joint(n).qposadr[0] for n in names])
        if model.nq != 6:
            raise ValueError(f"IK model must hold only the arm's 6 joints, has nq={model.nq}; use build_ik_model()")
        self.tcp = prefix + "suction_gripper/tcp"
        self.config = mink.Configuration(model)
        self.frame_task = mink.FrameTask(self.tcp, "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-3)
        self.posture = mink.PostureTask(model, cost=1e-3)
        q_home = np.zeros(model.nq)
        q_home[self.qadr] = HOME
        self.posture.set_target(q_home)
        gids = lambda ns: [model.geom(n).id for n in ns]
        arm_geoms = gids([prefix + n for n in self.ARM_COLLIDERS[:5]] + [prefix + "suction_gripper/" + n for n in self.ARM_COLLIDERS[5:]])
        self.limits = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, {n: MAX_JOINT_SPEED * speed_scale for n in names}),
            mink.CollisionAvoidanceLimit(model, [(arm_geoms, gids(self.CELL_COLLIDERS))],
                                         minimum_distance_from_collisions=min_clearance, collision_detection_distance=0.05),
        ]
        self.solve_times: list[float] = []
        self.set_q(HOME)

    @property
    def q(self) -> np.ndarray:
        return self.config.q[self.qadr].copy()

    def set_q(self, q) -> None:
        full = self.config.q.copy()
        full[self.qadr] = q
        self.config.update(full)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position [m], rotation 3x3) of the tcp at the current IK configuration."""
        T = self.config.get_transform_frame_to_world(self.tcp, "site")
        return T.translation(), T.rotation().as_matrix()

    def error(self, pos, rot) -> tuple[float, float]:
        p, R = self.tcp_pose()
        dR = R.T @ rot
        ang = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        return float(np.linalg.norm(p - pos)), ang

    def step(self, pos, rot) -> np.ndarray:
        """One differential-IK step towards the tcp pose; returns q (6,). Raises mink.NoSolutionFound."""
        self.frame_task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(np.asarray(rot)), np.asarray(pos)))
        t0 = time.perf_counter()
        v = mink.solve_ik(self.config, [self.frame_task, self.posture], self.dt, solver="daqp", damping=1e-6, limits=self.limits)
        self.solve_times.append(time.perf_counter() - t0)
        self.config.integrate_inplace(v, self.dt)
        return self.q

    def solve(self, pos, rot, max_iters: int = 300, pos_tol: float = 1e-4, rot_tol: float = 1e-3) -> IKResult:
        """Iterate steps from the current configuration until within tolerance ([m], [rad])."""
        e_p, e_r = self.error(pos, rot)
        it = 0
        while (e_p > pos_tol or e_r > rot_tol) and it < max_iters:
            try:
                self.step(pos, rot)
            except mink.NoSolutionFound:
                break
            it += 1
            e_p, e_r = self.error(pos, rot)
        return IKResult(self.q, e_p, e_r, it, bool(e_p <= pos_tol and e_r <= rot_tol))


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1]; peak rate 1.875."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def wrap(a: float, period: float = 2 * np.pi) -> float:
    return (a + period / 2) % period - period / 2


@dataclass(frozen=True)
class MotionSpec:
    """Speeds and clearances of the pick-and-place.

    tool_speed: [m/s] peak tcp speed of free moves (the UR5e allows 1 m/s; 0.8 keeps the 0.5 kg box
    well inside the vacuum's shear limit); vertical_speed: [m/s] peak of approach/lift;
    touch_speed: [m/s] constant speed of the last descent until the box touches its support;
    wrist_speed: [rad/s] peak yaw rate; clearance: [m] box bottom above walls and the stack in
    transfer; pregrasp: [m] start height of the approach above the box top; touch_above / touch_below:
    [m] where the touch descent starts / gives up around the planned support; press: [m] the cup is
    driven this far into the top face to seal; ramp_time: [s] speed ramp at the start of the touch
    descent; guard_speed: [m/s] peak speed of the guarded descent past walls and neighbours (from just
    above them to just above the support); wall_guard_speed: [m/s] the same when the footprint touches a bin
    wall (the box then slides down the wall face, and at 0.15 m/s the friction peeled the cup off R16-16-10 in
    2 of 24 empty-bin placements against the x = W wall, 0 of 24 at 0.05 m/s); support_tol: [m] a contact from below counts as the support
    up to this far above the planned support (a surface reads as its level up to 2.5 mm above it,
    twin.heightmap.CellRule), higher it is an obstacle's edge; nudge / backoff: [m] the largest sideways shift away from an obstacle met in the descent (env2r
    boxes have 1-3 mm of slack per side in their cells), and the lift before retrying; nudge_margin: [m] a
    shift clears the footprint overlap with the obstacle by this much (so a box resting against a wall
    moves 0.5 mm, not the full nudge: three full nudges pushed a carton 4.8 mm off its slot); max_nudges: retries per placement; settle: [s] after release before
    the outcome is read;
    ik_dt: [s] IK and set-point period (set-points are interpolated linearly between IK ticks).
    """

    tool_speed: float = 0.8
    vertical_speed: float = 0.5
    touch_speed: float = 0.08
    wrist_speed: float = 2.0
    clearance: float = 0.03
    pregrasp: float = 0.03
    touch_above: float = 0.015
    touch_below: float = 0.015
    press: float = 0.0005
    ramp_time: float = 0.1
    guard_speed: float = 0.15
    wall_guard_speed: float = 0.05
    support_tol: float = 0.004
    nudge: float = 0.0015
    nudge_margin: float = 0.0005
    backoff: float = 0.003
    max_nudges: int = 3
    settle: float = 0.3
    ik_dt: float = 0.02
    servo_tol: float = 5e-4
    ik_tol: float = 1e-3


POSITIVE_MOTION = ("tool_speed", "vertical_speed", "touch_speed", "wrist_speed", "guard_speed", "wall_guard_speed", "ik_dt",
                   "servo_tol", "ik_tol")  # MotionSpec fields that must be > 0 (a speed or period of 0 never arrives)


def motion_overrides(items: list[str] | tuple[str, ...]) -> dict[str, float | int]:
    """`KEY=VALUE` strings (e.g. `nudge_margin=1`) as {MotionSpec field: value}, each value in the field's unit
    (docstring of MotionSpec). ValueError (one line) names an unknown field with the valid ones, or a value that is
    not a finite number >= 0 (> 0 for POSITIVE_MOTION; a whole number for max_nudges)."""
    kinds = {f.name: f.type for f in fields(MotionSpec)}
    out: dict[str, float | int] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{item!r} is not KEY=VALUE (e.g. nudge_margin=1)")
        if key not in kinds:
            raise ValueError(f"no motion setting {key!r}; choose from {', '.join(kinds)}")
        whole = kinds[key] in (int, "int")  # the annotation, a string under postponed evaluation
        try:
            v = int(value) if whole else float(value)
        except ValueError:
            raise ValueError(f"{key}={value}: {'a whole number' if whole else 'a number'} >= 0 is needed") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and key in POSITIVE_MOTION):
            raise ValueError(f"{key}={value}: a finite value {'> 0' if key in POSITIVE_MOTION else '>= 0'} is needed")
        if key in out:
            raise ValueError(f"{key} is given twice")
        out[key] = v
    return out


def motion_spec(overrides: dict[str, float | int] | None = None) -> MotionSpec:
    """The default MotionSpec with `overrides` (motion_overrides' result) in place."""
    return replace(MotionSpec(), **(overrides or {}))


class MoveStatus:
    DONE, STOPPED, DROPPED, IK_FAILED = "done", "stopped", "dropped", "ik_failed"


class Executor:
    """Streams IK set-points to the arm's position servos on the live physics, with suction monitoring.

    m, d: the task's compiled model/data; ik: ArmIK on the kinematic model; suction: twin.suction.Suction;
    qadr / act: arm qpos addresses and actuator ids in m; delay_steps: physics steps between writing a set-point
    and the servos acting on it (latency); joint_offset: [rad] (6,) where the servos really hold a joint against
    the set-point the encoders report (a kinematic residual), or None."""

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, ik: ArmIK, suction, qadr, act, spec: MotionSpec = MotionSpec(),
                 delay_steps: int = 0, joint_offset: np.ndarray | None = None):
        self.m, self.d, self.ik, self.suction, self.spec = m, d, ik, suction, spec
        self.qadr, self.act = np.asarray(qadr), np.asarray(act)
        self.joint_offset = None if joint_offset is None else np.asarray(joint_offset, float)
        # the servos hold where the joints are until the first set-point arrives
        self._pending = deque([d.qpos[self.qadr].copy() for _ in range(int(delay_steps))]) if delay_steps > 0 else None
        self.substeps = max(1, int(round(spec.ik_dt / m.opt.timestep)))
        self._ramp = (np.arange(1, self.substeps + 1) / self.substeps)[:, None]  # substep fractions u = k / substeps
        # velocity feed-forward through the position servo: ctrl = q_ref + (kv/kp) qdot_ref makes
        # kp (ctrl - q) - kv qdot = kp (q_ref - q) + kv (qdot_ref - qdot)
        self.ff = -m.actuator_biasprm[self.act, 2] / m.actuator_gainprm[self.act, 0]
        self.dropped = False
        self.q_ref = self.measured_q()  # current servo set-point [rad]
        self._qdot_prev = np.zeros(len(self.qadr))
        self.on_step = None  # optional callback(d) after every physics step (logging)

    def measured_q(self) -> np.ndarray:
        """[rad] (6,) the arm's joints as its encoders report them."""
        q = self.d.qpos[self.qadr].copy()
        return q if self.joint_offset is None else q - self.joint_offset

    def command(self, ctrl: np.ndarray) -> None:
        """Send a set-point [rad] (6,) to the servos: they act on it after the latency, offset by the residual."""
        if self.joint_offset is not None:
            ctrl = ctrl + self.joint_offset
        if self._pending is not None:
            self._pending.append(np.array(ctrl, float))
            ctrl = self._pending.popleft()
        self.d.ctrl[self.act] = ctrl

    def tcp_target_now(self) -> tuple[np.ndarray, float]:
        p, R = self.ik.tcp_pose()
        return p, float(np.arctan2(R[1, 0], R[0, 0]))

    def step_physics(self, q_from: np.ndarray, q_to: np.ndarray, until=None) -> bool:
        """One IK tick of physics with the set-point ramped q_from -> q_to; True if `until` fired."""
        qdot = (q_to - q_from) / self.spec.ik_dt
        qdot_prev = self._qdot_prev
        self._qdot_prev = qdot
        u = self._ramp
        # every substep's set-point at once: the same element-wise arithmetic as one substep at a time
        q_ref = q_from + (q_to - q_from) * u
        # feed-forward velocity blended across the tick: a step in it would jolt the arm every tick
        ctrl = q_ref + self.ff * (qdot_prev + (qdot - qdot_prev) * u)
        m, d, suction, on_step = self.m, self.d, self.suction, self.on_step
        for k in range(self.substeps):
            self.q_ref = q_ref[k]
            self.command(ctrl[k])
            mujoco.mj_step(m, d)
            if suction.held is not None and suction.update(d):
                self.dropped = True
            if on_step is not None:
                on_step(d)
            if until is not None and until():
                return True
        return False

    def move(self, p1, yaw1: float, peak_speed: float | None = None, until=None, const_speed: float | None = None) -> str:
        """Straight tcp line (tool down) from the current IK target to (p1, yaw1), min-jerk timed
        (or at `const_speed` [m/s]); stops early when `until()` is true."""
        s = self.spec
        p0, yaw0 = self.tcp_target_now()
        p1 = np.asarray(p1, float)
        dyaw = wrap(yaw1 - yaw0)
        dist = float(np.linalg.norm(p1 - p0))
        if const_speed is not None:
            # constant speed after a smooth start (sine ramp over ramp_time: no velocity step into the servos)
            ta = s.ramp_time
            T = max(dist / const_speed + ta / 2, ta)
            def prof(u, T=T, ta=ta):
                t = u * T
                if t < ta:
                    return const_speed * (t / 2 - ta / (2 * np.pi) * np.sin(np.pi * t / ta)) / max(dist, 1e-9)
                return const_speed * (t - ta / 2) / max(dist, 1e-9)
        else:
            v = peak_speed or s.tool_speed
            T = max(1.875 * dist / v, 1.875 * abs(dyaw) / s.wrist_speed, 2 * s.ik_dt)
            prof = min_jerk
        n = int(np.ceil(T / s.ik_dt))
        q_prev = self.q_ref.copy()
        for k in range(1, n + 1):
            a = prof(k / n)
            try:
                q = self.ik.step(p0 + a * (p1 - p0), tool_down(yaw0 + a * dyaw))
            except mink.NoSolutionFound:
                return MoveStatus.IK_FAILED
            if self.step_physics(q_prev, q, until):
                return MoveStatus.STOPPED
            q_prev = q
        # converge the IK on the end pose (the velocity limit may have held it back)
        R1 = tool_down(yaw0 + dyaw)
        for _ in range(100):
            e_p, e_r = self.ik.error(p1, R1)
            if e_p < 2e-5 and e_r < 2e-4:
                break
            try:
                q = self.ik.step(p1, R1)
            except mink.NoSolutionFound:
                return MoveStatus.IK_FAILED
            if self.step_physics(q_prev, q, until):
                return MoveStatus.STOPPED
            q_prev = q
        e_p, _ = self.ik.error(p1, R1)
        if e_p > s.ik_tol:
            return MoveStatus.IK_FAILED
        return MoveStatus.DROPPED if self.dropped else MoveStatus.DONE

    def hold(self, duration: float, until=None) -> bool:
        q = self.q_ref.copy()
        for _ in range(int(np.ceil(duration / self.spec.ik_dt))):
            if self.step_physics(q, q, until):
                return True
        return False

    def wait_servo(self, max_time: float = 0.3) -> float:
        """Hold the set-point until the joints are within servo_tol [rad]; returns the residual."""
        q = self.q_ref.copy()
        t = 0.0
        while t < max_time:
            err = float(np.max(np.abs(self.measured_q() - q)))
            if err < self.spec.servo_tol:
                return err
            self.step_physics(q, q)
            t += self.spec.ik_dt
        return float(np.max(np.abs(self.measured_q() - q)))
