"""The twin as dm_env environments: one step per placement, or one step per servo tick.

``make_placement_env`` is the main job's episode loop as an environment. One step = the arm places
the held box at a grid action, physics settles, and the next box arrives, is picked and the camera
looks at the bin. Its observation is what the packer sees: the perceived heightmap, the box in
cells and the action mask computed on the perceived map. ``make_joint_env`` is the composer task
driven at the servo: six joint set-points and a suction command per step.

Placement env, episode e under seed s: agents.stream's boxes of episode e (the grid's sequence), a
twin seeded as eval.real_sim seeds it (twin.episode), so a policy that acts in this env does what it
does in ``python -m eval.real_sim`` on the same episode. Observations:

  heightmap     int64 [W, L]    perceived levels in cells (0 = bin floor), clipped to [0, H]
  box           int64 [3]       the held box (w, l, d) in cells
  action_mask   bool [2*W*L]    feasible actions on the perceived map (agents.grid rules); all False at the end
  su            float32 [1]     grid volume of the boxes placed so far that came to rest inside the bin / bin volume
  placement     int32 []        outcome of this step's placement, index into PLACEMENT_OUTCOMES (0 = none)
  end           int32 []        why the episode ended, index into ENDS (0 = running)
  depth         float32 [h, w]  the noisy depth frame [m] (include_depth=True)
  privileged_true_heightmap  int64 [W, L]  the exact map from the true box poses (include_true_heightmap=True):
                the truth a real cell does not have; named so a policy cannot read it by accident

Action: int64, the flat index a = r*W*L + x*L + y of agents.env.PackingEnv. Reward: the placed box's
grid volume in cells^3 (``normalize_reward=True``: / bin volume) when it comes to rest inside the
bin, else 0. The episode terminates (discount 0) when nothing fits the perceived map, on an
infeasible or out-of-range action (reward 0, as on the grid), on a physical failure (twin.episode.FATAL)
or when the camera fails; it is truncated (discount 1) after ``max_boxes`` boxes.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import dm_env
import numpy as np
import torch
from dm_env import specs

from agents.boxes import BoxSet, load_box_set
from agents.grid import GridRules, feasibility_mask, flat_to_rxy, rxy_to_flat
from twin.episode import FATAL, episode_seeds, episode_sequence, twin_catalogue
from twin.outcome import Outcome

PLACEMENT_OUTCOMES = ("none",) + tuple(o.value for o in Outcome) + ("infeasible_action",)
ENDS = ("running", "no_feasible", "infeasible_action", "camera_failed", "max_boxes") + FATAL


class TwinEnvError(ValueError):
    """A bad option of a twin environment; the message names the problem and the fix."""


@dataclass(frozen=True)
class PlacementOptions:
    """Options of the placement env (the main job's flags: eval.real_sim)."""

    rules: str | GridRules = "literal"     # agents.policy rule-set name, or GridRules
    rotation: bool | None = None           # override the rule set's rotation switch
    noise: str | None = "default"          # twin.noise preset or JSON path; None / "none": exact depth
    calibration: str | None = None         # boxtwin.calibration/1 file; None: assets/calibration/default.json
    max_boxes: int = 30                    # boxes per episode at most (the twin's slot pool)
    opening: bool = False                  # twin.perception 2x2 opening of the perceived levels
    anchor_mm: float = 0.0                 # plan anchor (twin.perception.Perception anchor_m) in mm; 0 = off
    region_mm: float = 0.0                 # region anchor (twin.perception.Perception region_m) in mm; 0 = off
    track_bin: bool = False                # twin.bin_pose.TrackingPerception: re-fit T_bin_cam from the rim every frame
    profile: str = "ideal"                 # twin.profile: ideal, real or a profile JSON file
    normalize_reward: bool = False
    include_depth: bool = False
    include_true_heightmap: bool = False
    first_episode: int = 0                 # the first reset plays this episode ...
    episode_stride: int = 1                # ... and each later reset the one `episode_stride` further on


@dataclass
class StepInfo:
    """What the last step did, for logging: the twin.outcome.PlacementResult (None when nothing was
    placed), the end reason and its detail, the episode and box index."""

    episode: int
    k: int
    result: object = None
    end: str = "running"
    detail: str = ""


def _options(cls, options: dict):
    """`cls(**options)` for an options dataclass; TwinEnvError naming the valid fields for an unknown one."""
    names = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(options) - names)
    if bad:
        raise TwinEnvError(f"unknown option {', '.join(bad)}; choose from {', '.join(sorted(names))}")
    return cls(**options)


def _rules(rules, rotation) -> GridRules:
    if isinstance(rules, GridRules):
        return rules if rotation is None else dataclasses.replace(rules, rotation=bool(rotation))
    from agents.policy import get_ruleset

    try:
        return get_ruleset(str(rules), rotation=rotation).rules
    except ValueError as e:
        raise TwinEnvError(f"rules: {e}") from None


class PlacementEnv(dm_env.Environment):
    """The placement-level twin (module docstring). box_set: agents.boxes name/path whose bin fits the
    calibration (env2r; env2 gets a derived physical catalogue); seed: the run seed."""

    def __init__(self, box_set: str | BoxSet = "env2r", seed: int = 0, options: PlacementOptions = PlacementOptions(),
                 cell=None):
        from twin.noise import NoiseError, load_noise
        from twin.perception import CalibrationError, bin_mismatch, load_calibration, plan_region_mm

        try:
            self.grid_set = load_box_set(box_set) if isinstance(box_set, str) else box_set
        except ValueError as e:
            raise TwinEnvError(f"box_set: {e}") from None
        o = options
        if o.max_boxes < 1:
            raise TwinEnvError(f"max_boxes must be >= 1, got {o.max_boxes}")
        if o.episode_stride < 1 or o.first_episode < 0:
            raise TwinEnvError(f"first_episode must be >= 0 and episode_stride >= 1, got {o.first_episode}, {o.episode_stride}")
        self.options = o
        self.rules = _rules(o.rules, o.rotation)
        self.twin_set, self.sku_of_cells = twin_catalogue(self.grid_set)
        try:
            self.noise = load_noise(o.noise)
            self.calibration = load_calibration(o.calibration)
        except (NoiseError, CalibrationError) as e:
            raise TwinEnvError(str(e)) from None
        from twin.profile import ProfileError, load_profile

        try:
            self.profile = load_profile(o.profile)
        except ProfileError as e:
            raise TwinEnvError(f"profile: {e}") from None
        if not 0 <= o.anchor_mm < self.grid_set.cell_mm / 2:
            raise TwinEnvError(f"anchor_mm must be in [0, {self.grid_set.cell_mm / 2:g}) (under half a cell; 0 = off), "
                               f"got {o.anchor_mm:g}")
        try:
            plan_region_mm(self.grid_set.cell_mm, o.region_mm, o.anchor_mm, "anchor_mm")
        except ValueError as e:
            raise TwinEnvError(f"region_mm {e}") from None
        W, L, H = self.grid_set.bin_size
        why = bin_mismatch(self.calibration, self.grid_set)
        if why:
            raise TwinEnvError(f"box_set {self.grid_set.name!r}: {why}; use a box set for that bin (env2r, env2) or a "
                               f"calibration option measured for this one")
        self.W, self.L, self.H = W, L, H
        self.n_actions = 2 * W * L
        self.bin_volume = W * L * H
        self.seed = int(seed)
        from twin.cell import TwinCell

        self.cell = cell if cell is not None else TwinCell(self.twin_set, self.calibration, self.noise, o.max_boxes,
                                                                     profile=self.profile)
        if o.include_true_heightmap and not isinstance(self.cell, TwinCell):
            raise TwinEnvError("include_true_heightmap needs the twin's cell (TwinCell): other cells do not know the truth")
        self.info: StepInfo | None = None
        self.observation: dict | None = None  # the last timestep's observation
        self._next_episode = o.first_episode
        self._reset_next = True
        self._frame_shape = (self.calibration.intrinsics.height, self.calibration.intrinsics.width)

    def seed_episodes(self, seed: int, first_episode: int | None = None) -> None:
        """Play the episodes of run seed `seed` from `first_episode` (default: the options') at the next reset."""
        self.seed = int(seed)
        self._next_episode = self.options.first_episode if first_episode is None else int(first_episode)
        self._reset_next = True

    # dm_env interface --------------------------------------------------------------------------
    def observation_spec(self):
        W, L, H = self.W, self.L, self.H
        mx = np.array(self.grid_set.max_cells(), np.int64)
        spec = {
            "heightmap": specs.BoundedArray((W, L), np.int64, 0, H, name="heightmap"),
            "box": specs.BoundedArray((3,), np.int64, np.ones(3, np.int64), mx, name="box"),
            "action_mask": specs.Array((self.n_actions,), bool, name="action_mask"),
            "su": specs.BoundedArray((1,), np.float32, 0.0, 1.0, name="su"),
            "placement": specs.DiscreteArray(len(PLACEMENT_OUTCOMES), np.int32, name="placement"),
            "end": specs.DiscreteArray(len(ENDS), np.int32, name="end"),
        }
        if self.options.include_depth:
            spec["depth"] = specs.Array(self._frame_shape, np.float32, name="depth")
        if self.options.include_true_heightmap:
            spec["privileged_true_heightmap"] = specs.BoundedArray((W, L), np.int64, 0, H, name="privileged_true_heightmap")
        return spec

    def action_spec(self):
        return specs.DiscreteArray(self.n_actions, np.int64, name="action")

    @property
    def twin(self):
        """The episode's twin.task.PackingTwin (None for a cell that is not the twin)."""
        return getattr(self.cell, "twin", None)

    def reset(self) -> dm_env.TimeStep:
        from twin.heightmap import CellRule
        from twin.perception import Perception

        e = self._next_episode
        self._next_episode += self.options.episode_stride
        self.episode = e
        seq = episode_sequence(self.grid_set, self.seed, self.options.max_boxes, self.sku_of_cells, e)
        self.cell.reset(e, seq, self.seed)
        rule = CellRule.from_box_set(self.grid_set)
        if self.options.track_bin:
            from twin.bin_pose import TrackingPerception

            self._perception = TrackingPerception(self.calibration, rule, opening=self.options.opening,
                                                  anchor_m=self.options.anchor_mm / 1000,
                                                  region_m=self.options.region_mm / 1000)
        else:
            self._perception = Perception(self.calibration, rule, opening=self.options.opening,
                                          anchor_m=self.options.anchor_mm / 1000, region_m=self.options.region_mm / 1000)
        self._expected = np.zeros((self.W, self.L), np.int64)  # levels the executed placements should have built
        self._prior = None
        self._k = 0
        self._placed_volume = 0
        self._depth = np.zeros(self._frame_shape, np.float32)
        self._hm = np.zeros((self.W, self.L), np.int64)
        self._box = np.ones(3, np.int64)
        self._mask = np.zeros(self.n_actions, bool)
        self._reset_next = False
        self.info = StepInfo(e, 0)
        end = self._next_box()
        self._pending = end  # an episode that cannot start (a failed first pick) ends at the first step
        return dm_env.restart(self._observation("none", "running"))

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        k = self._k
        self.info = StepInfo(self.episode, k)
        if self._pending is not None:
            return self._last(0.0, "none", *self._pending)
        a = np.asarray(action)
        if a.size != 1 or not np.isreal(a).all() or not float(a.reshape(-1)[0]).is_integer():
            return self._last(0.0, "infeasible_action", "infeasible_action", f"action {action!r} is not one integer index")
        a = int(a.reshape(-1)[0])
        if not 0 <= a < self.n_actions or not self._mask[a]:
            why = "outside the action space" if not 0 <= a < self.n_actions else "masked out on the perceived map"
            return self._last(0.0, "infeasible_action", "infeasible_action", f"action {a}: {why}")
        r, x, y = (int(v) for v in flat_to_rxy(torch.tensor([a]), self.W, self.L)[0])
        cells = tuple(int(v) for v in self._box)
        wp, lp = (cells[1], cells[0]) if r else (cells[0], cells[1])
        support = int(self._hm[x:x + wp, y:y + lp].max())
        placed = self.cell.execute((r, x, y), support)
        self._expected[x:x + wp, y:y + lp] = support + cells[2]
        res = self.info.result = placed.result
        reward = 0.0
        if placed.resting_inside:
            vol = int(np.prod(cells))
            self._placed_volume += vol
            reward = vol / self.bin_volume if self.options.normalize_reward else float(vol)
        outcome = res.outcome.value
        if outcome in FATAL:
            return self._last(reward, outcome, outcome, res.detail)
        self._k = k + 1
        if self._k >= self.options.max_boxes:
            self._mask[:] = False
            self.info.end = "max_boxes"
            self._reset_next = True
            return dm_env.truncation(reward, self._observation(outcome, "max_boxes"))
        end = self._next_box()
        if end is not None:
            return self._last(reward, outcome, *end)
        return dm_env.transition(reward, self._observation(outcome, "running"))

    def close(self) -> None:
        self.cell.close()

    # internals ---------------------------------------------------------------------------------
    def _next_box(self) -> tuple[str, str] | None:
        """Present, pick and perceive the next box; (end, detail) when the episode cannot go on."""
        from twin.perception import CameraFailure

        sku = self.cell.present()
        self._box = np.array(sku.cells, np.int64)
        fail = self.cell.pick()
        if fail is not None:
            self.info.result = fail
            return fail.outcome.value, fail.detail
        try:
            self._depth = self.cell.observe().depth
            expected = self._expected if self.options.anchor_mm > 0 else None
            self._prior = self._perception(self._depth, prior=self._prior, expected=expected)
        except CameraFailure as e:
            return "camera_failed", str(e)
        self._hm = np.clip(self._prior.heightmap, 0, self.H).astype(np.int64)
        hm = torch.from_numpy(self._hm)[None]
        self._mask = feasibility_mask(hm, torch.from_numpy(self._box)[None], self.H, self.rules).reshape(-1).numpy()
        if not self._mask.any():
            return "no_feasible", "no placement fits the perceived map"
        return None

    def _last(self, reward: float, placement: str, end: str, detail: str) -> dm_env.TimeStep:
        self._mask = np.zeros(self.n_actions, bool)
        self.info.end, self.info.detail = end, detail
        self._reset_next = True
        return dm_env.termination(reward, self._observation(placement, end))

    def _observation(self, placement: str, end: str) -> dict:
        self.observation = obs = {
            "heightmap": self._hm.copy(),
            "box": self._box.copy(),
            "action_mask": self._mask.copy(),
            "su": np.array([self._placed_volume / self.bin_volume], np.float32),
            "placement": np.int32(PLACEMENT_OUTCOMES.index(placement)),
            "end": np.int32(ENDS.index(end)),
        }
        if self.options.include_depth:
            obs["depth"] = np.asarray(self._depth, np.float32).copy()
        if self.options.include_true_heightmap:
            obs["privileged_true_heightmap"] = self.cell.true_heightmap()
        return obs


class GridPolicy:
    """An agents.policy policy (a callable on an agents.engine.PackingBatch, as eval.real_sim drives it)
    as a function of this env's observation: obs -> flat action. The batch it sees holds the perceived
    heightmap, the box and the perceived mask, as in the main job."""

    def __init__(self, policy, env: PlacementEnv):
        from agents.engine import PackingBatch

        self.policy, self.W, self.L = policy, env.W, env.L
        self.batch = PackingBatch(env.grid_set, 1, seed=env.seed, rules=env.rules)

    def __call__(self, obs: dict) -> int:
        b, W, L = self.batch, self.W, self.L
        b.heightmap[0] = torch.from_numpy(np.asarray(obs["heightmap"], np.int64))
        b.box[0] = torch.from_numpy(np.asarray(obs["box"], np.int64))
        b.mask = torch.from_numpy(np.asarray(obs["action_mask"], bool)).reshape(1, 2, W, L)
        return int(rxy_to_flat(self.policy(b)[0], W, L))


def make_placement_env(box_set: str | BoxSet = "env2r", seed: int = 0, cell=None, **options) -> PlacementEnv:
    """The placement-level twin as a dm_env.Environment; options: the fields of PlacementOptions; cell: a
    twin.cell.Cell to pack in instead of the twin (default: twin.cell.TwinCell)."""
    return PlacementEnv(box_set, seed, _options(PlacementOptions, options), cell=cell)


# ------------------------------------------------------------------------------------ joint level
JOINT_EVENTS = ("none", "placed", "dropped", "toppled", "sequence_done")


@dataclass(frozen=True)
class JointOptions:
    """Options of the joint-level task. time_limit [s] of simulated time per episode (truncation);
    camera_every: control steps (10 ms each) between depth frames (and heightmaps); noise, calibration:
    as PlacementOptions; first_episode / episode_stride: which grid episodes the resets play."""

    max_boxes: int = 24
    time_limit: float = 120.0
    camera_every: int = 10
    noise: str | None = "default"
    calibration: str | None = None
    normalize_reward: bool = False
    first_episode: int = 0
    episode_stride: int = 1


def _joint_task_class():
    """The composer task class (built on first use so that importing this module does not load composer)."""
    from dm_control.composer.observation import observable

    from twin.camera import CameraRenderer
    from twin.noise import apply_noise
    from twin.outcome import Tolerance
    from twin.perception import CameraFailure
    from twin.suction import Suction
    from twin.task import CONTROL_DT, PHYSICS_DT, PackingTask

    class _JointTask(PackingTask):
        """PackingTask driven at the servo: action = six joint set-points [rad] and the suction command
        (> 0.5: vacuum on; a seal forms only where twin.suction's rule allows). The box at the pick
        station counts once it rests released, upright and inside the bin: reward = its grid volume
        (cells^3, or / bin volume), and the next box arrives. The episode terminates (discount 0) when a
        released box lands outside the bin or falls off the station (dropped) or a box in the bin
        tips over (toppled); it terminates with discount 1 when the sequence is used up."""

        def __init__(self, grid_set, twin_set, sku_of_cells, seed, o: JointOptions, noise, calibration):
            super().__init__(twin_set, max_boxes=o.max_boxes, camera_observables=True)
            from twin.heightmap import CellRule
            from twin.perception import Perception

            self.grid_set, self.sku_of_cells, self.seed, self.o = grid_set, sku_of_cells, int(seed), o
            self.noise = noise
            self.tol = Tolerance()
            self.perception = Perception(calibration, CellRule.from_box_set(grid_set))
            self.episode = o.first_episode - o.episode_stride
            self._frame = (None, None)
            self._renderer = None
            # what the observables read before the first episode starts (composer evaluates them at compile)
            self._noise_rng, self.current, self.suction, self.event = np.random.default_rng(0), 0, None, "none"

            def noisy_depth(physics):
                """The D435i frame [m] with the depth noise, rendered once per physics time."""
                t = float(physics.data.time)
                if self._frame[0] != t:
                    r = self._renderer
                    if r is None or r.model is not physics.model.ptr:  # the model is rebuilt every episode
                        if r is not None:
                            r.close()
                        r = self._renderer = CameraRenderer(physics.model.ptr, self.handles.camera)
                    self._frame = (t, apply_noise(r.depth(physics.data.ptr), r.intrinsics, self.noise, self._noise_rng))
                return self._frame[1]

            def heightmap(physics):
                try:
                    return np.clip(self.perception(noisy_depth(physics)).heightmap, 0, grid_set.bin_size[2]).astype(np.int64)
                except CameraFailure:
                    return np.full(grid_set.bin_size[:2], -1, np.int64)  # -1: the camera saw too little

            # composer counts update intervals in physics steps
            every = o.camera_every * round(CONTROL_DT / PHYSICS_DT)
            self._task_observables["depth"] = observable.Generic(noisy_depth, update_interval=every)
            self._task_observables["heightmap"] = observable.Generic(heightmap, update_interval=every)
            g = lambda f: observable.Generic(f)  # noqa: E731
            self._task_observables["box_pos"] = g(lambda p: p.data.geom_xpos[self.handles.box_geom[self.current]].copy())
            self._task_observables["box_xmat"] = g(lambda p: p.data.geom_xmat[self.handles.box_geom[self.current]].copy())
            self._task_observables["box_half_size"] = g(lambda p: p.model.geom_size[self.handles.box_geom[self.current]].copy())
            self._task_observables["suction_held"] = g(lambda p: np.float64(self.suction is not None and self.suction.held is not None))
            self._task_observables["event"] = g(lambda p: np.int32(JOINT_EVENTS.index(self.event)))
            del self._task_observables["rgb"]
            for obs in self._task_observables.values():
                obs.enabled = True

        def initialize_episode_mjcf(self, random_state):
            self.episode += self.o.episode_stride
            self._fixed_sequence = episode_sequence(self.grid_set, self.seed, self.o.max_boxes, self.sku_of_cells, self.episode)
            super().initialize_episode_mjcf(random_state)

        def initialize_episode(self, physics, random_state):
            super().initialize_episode(physics, random_state)
            m, d = physics.model.ptr, physics.data.ptr
            h = self.handles
            twin_seed, noise_seed = episode_seeds(self.seed, self.episode)
            self._rng = np.random.default_rng(twin_seed)
            self._noise_rng = np.random.default_rng(noise_seed)
            self._frame = (None, None)
            self.suction = Suction(m, h.cup_body, h.cup_geom, h.tcp, h.box_body, h.box_geom, h.weld)
            self.placed, self.event, self._reward, self._end = [], "none", 0.0, None
            self.current = self.present_box(m, d, self._rng)
            self._station_z = float(d.geom_xpos[h.box_geom[self.current]][2])
            self._lifted = False

        def action_spec(self, physics):
            from dm_env import specs

            lo, hi = physics.bind(self._arm.actuators).ctrlrange.T
            return specs.BoundedArray((7,), np.float64, np.r_[lo, 0.0], np.r_[hi, 1.0], name="joint_targets_and_suction")

        def before_step(self, physics, action, random_state):
            a = np.asarray(action, np.float64)
            physics.bind(self._arm.actuators).ctrl = a[:6]
            d = physics.data.ptr
            if a[6] > 0.5 and self.suction.held is None:
                self.suction.try_grip(d)
            elif a[6] <= 0.5 and self.suction.held is not None:
                self.suction.release(d)
            self._reward, self.event = 0.0, "none"

        def after_substep(self, physics, random_state):
            if self.suction.held is not None:
                self.suction.update(physics.data.ptr)

        def after_step(self, physics, random_state):
            m, d, h = physics.model.ptr, physics.data.ptr, self.handles
            W, L, H = self.grid_set.bin_size
            c = self.grid_set.cell_mm / 1000.0
            o = d.site_xpos[h.bin_origin]

            def state(s):
                g = h.box_geom[s]
                R = d.geom_xmat[g].reshape(3, 3)
                rel = d.geom_xpos[g] - o
                tilt = float(np.arccos(np.clip(np.max(np.abs(R[2])), -1, 1)))
                v = float(np.linalg.norm(d.qvel[h.box_dadr[s]:h.box_dadr[s] + 3]))
                inside = bool(0 <= rel[0] <= W * c and 0 <= rel[1] <= L * c)
                return rel, tilt, v, inside

            for s in self.placed:
                _, tilt, v, _ = state(s)
                if tilt > self.tol.topple and self.suction.held != s:
                    self.event, self._end = "toppled", 0.0
                    return
            s = self.current
            rel, tilt, v, inside = state(s)
            if self.suction.held == s:
                self._lifted = True
                return
            z = float(d.geom_xpos[h.box_geom[s]][2])
            if (self._lifted and not inside and v < self.tol.resting_speed) or z < self._station_z - 0.05 and not inside:
                self.event, self._end = "dropped", 0.0
            elif inside and v < self.tol.resting_speed:
                if tilt > self.tol.topple:
                    self.event, self._end = "toppled", 0.0
                elif tilt < self.tol.tilt:
                    vol = int(np.prod(self.sequence[s].cells))
                    self._reward = vol / (W * L * H) if self.o.normalize_reward else float(vol)
                    self.event = "placed"
                    self.placed.append(s)
                    self._lifted = False
                    if self.next_index >= min(self.max_boxes, len(self.sequence)):
                        self.event, self._end = "sequence_done", 1.0
                    else:
                        self.current = self.present_box(m, d, self._rng)

        def get_reward(self, physics):
            return self._reward

        def should_terminate_episode(self, physics):
            return self._end is not None

        def get_discount(self, physics):
            return 1.0 if self._end is None else self._end

    return _JointTask


def make_joint_env(box_set: str | BoxSet = "env2r", seed: int = 0, **options):
    """The joint-level twin: a composer Environment (dm_env) over twin.task.PackingTask with a suction
    command in the action, the depth frame and perceived heightmap observables on, a reward for each
    box brought to rest inside the bin and termination on a drop or a topple. options: JointOptions'
    fields. Observations: the arm's joint positions and velocities, ``depth`` float32 [h, w] [m],
    ``heightmap`` int64 [W, L] (-1 everywhere when the camera fails), the current box's ``box_pos`` [m],
    ``box_xmat`` (3x3 flat) and ``box_half_size`` [m] (what a camera over the pick station measures),
    ``suction_held`` and ``event`` (index into JOINT_EVENTS)."""
    from dm_control import composer

    from twin.noise import NoiseError, load_noise
    from twin.perception import CalibrationError, load_calibration
    from twin.task import CONTROL_DT, PHYSICS_DT

    o = _options(JointOptions, options)
    if o.max_boxes < 1 or o.camera_every < 1 or not o.time_limit > 0:
        raise TwinEnvError(f"max_boxes and camera_every must be >= 1 and time_limit > 0, got {o.max_boxes}, "
                           f"{o.camera_every}, {o.time_limit}")
    try:
        grid_set = load_box_set(box_set) if isinstance(box_set, str) else box_set
        noise, cal = load_noise(o.noise), load_calibration(o.calibration)
    except (ValueError, NoiseError, CalibrationError) as e:
        raise TwinEnvError(str(e)) from None
    twin_set, index = twin_catalogue(grid_set)
    task = _joint_task_class()(grid_set, twin_set, index, seed, o, noise, cal)
    task.set_timesteps(control_timestep=CONTROL_DT, physics_timestep=PHYSICS_DT)
    return composer.Environment(task, time_limit=o.time_limit, random_state=np.random.RandomState(seed),
                                strip_singleton_obs_buffer_dim=True)
