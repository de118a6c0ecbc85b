"""The twin episode: set-up, policies, one episode in the twin (sense, decide, execute, record), the
recording, the per-episode results and their summary. ``python -m eval.real_sim`` (the main job) and
``eval.real_sweep`` are command lines over it; see eval/real_sim.py for what an episode measures.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose a backend

import sys
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from agents.boxes import BoxSet, BoxSetError, load_box_set
from agents import provenance
from agents.checkpoint import checkpoint_digest
from agents.jsonfile import JsonFileError, read_json
from agents.plugin import PluginError, is_plugin
from agents.policy import LEARNED_POLICIES, POLICIES, get_ruleset, make_policy
from agents.stats import mean_sem
from twin.episode import FATAL, twin_catalogue
from twin.episode import episode_sequence as twin_episode_sequence
from twin.perception import plan_anchor_mm, plan_region_mm

DEFAULT_POLICIES = ("h2rl", "heuristic")
DEFAULT_EPISODES = 10
DEFAULT_RRD = "runs/real_sim.rrd"
DEFAULT_MAX_BOXES = 30  # slot pool of the twin; env2r episodes place ~5-15 boxes on the grid
# the paper's Env-2-r row (real robot, SU %)
PAPER_ENV2R = {"heuristic": 58.93, "noisy-heuristic": 47.58, "ppo": 27.75, "h2rl": 59.10}


class RealSimError(ValueError):
    """A bad argument or input; the message names the problem and the fix."""


# ---------------------------------------------------------------------------- set-up
@dataclass(frozen=True)
class Setup:
    """Everything an episode needs that does not change between episodes."""

    grid_set: BoxSet            # what the grid and the policies see
    twin_set: BoxSet            # the physical catalogue the twin builds (== grid_set for catalogue sets)
    sku_of_cells: dict | None   # cells -> SKU index in twin_set, for side-distribution sets; None for catalogues
    ruleset: object             # agents.policy.RuleSet
    seed: int
    noise: object               # twin.noise.NoiseSpec | None
    noise_name: str
    calibration: object         # twin.perception.Calibration
    max_boxes: int
    buffer: int = 0
    lookahead: int = 0          # learned policies: agents.lookahead.CriticLookahead over this many candidates; 0 = off
    opening: bool = False       # twin.perception.Perception(opening=...): 2x2 opening of the perceived levels
    track_bin: bool = False     # twin.bin_pose.TrackingPerception: re-fit T_bin_cam from the bin's rim in every frame
    frames: int = 1             # depth frames per decision, fused by a per-sub-cell median (Perception.fused_sub_heights)
    profile: object = None      # twin.profile.CellProfile: how imperfect the twin's cell is (None: ideal)
    anchor_mm: float = 0.0      # twin.perception.Perception(anchor_m=...): heights this near the plan's level read it; 0 = off
    calibration_error: str = "none"  # --calibration-error: how far perception's T_bin_cam is off the camera's, KIND:AMOUNT
    region_mm: float = 0.0      # twin.perception.Perception(region_m=...): each region of the plan reads as one surface; 0 = off
    mask: str = "env"           # learned policies: what blocks their infeasible actions (agents.learned.MASK_MODES)
    motion: tuple = ()          # --motion: (MotionSpec field, value) pairs in place of twin.motion.MotionSpec's defaults

    def motion_spec(self):
        """The twin's twin.motion.MotionSpec: its defaults with this setup's --motion values."""
        from twin.motion import motion_spec

        return motion_spec(dict(self.motion))


def make_perception(setup: Setup):
    """A fresh perception for one episode (it may carry state from frame to frame): the setup's calibration, its
    opening, and the rim tracker (twin.bin_pose.TrackingPerception) when setup.track_bin."""
    from twin.heightmap import CellRule
    from twin.perception import Perception

    rule = CellRule.from_box_set(setup.grid_set)
    if setup.track_bin:
        from twin.bin_pose import TrackingPerception

        return TrackingPerception(setup.calibration, rule, opening=setup.opening, anchor_m=setup.anchor_mm / 1000,
                                  region_m=setup.region_mm / 1000)
    return Perception(setup.calibration, rule, opening=setup.opening, anchor_m=setup.anchor_mm / 1000,
                      region_m=setup.region_mm / 1000)


def episode_sequence(setup: Setup, episode: int) -> list[int]:
    """Twin SKU indices of boxes 0..max_boxes-1 of `episode` (agents.stream, as the grid draws them)."""
    return twin_episode_sequence(setup.grid_set, setup.seed, setup.max_boxes, setup.sku_of_cells, episode)


def build_policy(name: str, setup: Setup, episode: int, checkpoint: str | None, device: str, cache: dict):
    """Policy callable(batch) for one episode; learned agents are loaded once (cache) and are greedy."""
    if name in LEARNED_POLICIES:
        if name not in cache:
            from agents import learned

            env = learned.agent_env(setup.grid_set)  # env2r packs Env-2 sizes in Env-2's bin
            rules_tag = "default" if setup.ruleset.name == "literal" else setup.ruleset.name
            if checkpoint is None and learned.resolve_shipped(env, name, rules_tag)[1]:
                rules_tag = "default"  # no agent trained under this rule set: the literal-rules agent acts
                print(f"note: no shipped {name} agent for rules {setup.ruleset.name!r}; the literal-rules agent acts "
                      f"(its mask is the {setup.ruleset.name!r} rules')", file=sys.stderr)
            agent = learned.load_agent(env, name, checkpoint=checkpoint, device=device, rules=rules_tag,
                                       mask_mode=setup.mask)
            path = checkpoint or str(learned.shipped_path(env, name, rules_tag))
            info = {"checkpoint": str(path), "sha256": checkpoint_digest(path), "step": agent.meta["step"],
                    "trained_rules": agent.rules, "env": agent.env, "mask": setup.mask,
                    "borrowed": rules_tag != ("default" if setup.ruleset.name == "literal" else setup.ruleset.name)}
            if setup.lookahead:
                from agents.lookahead import CriticLookahead

                agent = CriticLookahead(agent, setup.grid_set, setup.lookahead, setup.ruleset.rules)
                info["lookahead"] = setup.lookahead
            cache[name] = (agent, info)
        return cache[name][0]
    if is_plugin(name):  # imported and probed once per process
        if name not in cache:
            cache[name] = (make_policy(name, setup.grid_set, device=device, grid_rules=setup.ruleset.rules), {"plugin": name})
        return cache[name][0]
    # rule policies keep their own seeded randomness per episode (noisy-heuristic)
    return make_policy(name, setup.grid_set, seed=setup.seed * 100_003 + episode, reading=setup.ruleset.reading)


# ---------------------------------------------------------------------------- results
@dataclass
class StepRecord:
    """One box. action (r, x, y); outcome (twin.outcome.Outcome value); errors vs plan [mm, deg];
    hm_exact / hm_within1: share of cells perceived exactly / within one level (before this box);
    grid_ok: the true grid accepts the action; wall_s: the whole step [s] (render, perception,
    policy, pick-and-place, recording); motion_wall_s: twin.task's wall_time [s], pick start to retreat (it includes
    the sensing, the decision and the in-motion logging, which happen between pick and place)."""

    k: int
    sku: str
    action: tuple[int, int, int] | None
    outcome: str
    pos_err_mm: float = float("nan")
    yaw_err_deg: float = float("nan")
    tilt_deg: float = float("nan")
    z_err_mm: float = float("nan")
    hm_exact: float = float("nan")
    hm_within1: float = float("nan")
    grid_ok: bool | None = None
    wall_s: float = 0.0
    motion_wall_s: float = 0.0
    detail: str = ""
    support: int | None = None  # the perceived level (cells) under the footprint that the box was set down on


@dataclass
class EpisodeResult:
    """One episode of one policy. SU values are fractions; end: why it ended (see module doc)."""

    policy: str
    episode: int
    end: str
    exec_su: float
    exec_su_mm3: float
    planned_su: float
    boxes_resting: int
    placements: int
    exec_compactness: float = float("nan")
    planned_compactness: float = float("nan")
    steps: list[StepRecord] = field(default_factory=list)
    wall_s: float = 0.0
    end_detail: str = ""  # no_feasible: whether the true map still had room, and how the perceived map differed
    bin_corrections: int = 0  # --track-bin: frames in which the rim fit re-aimed perception
    bin_shift_mm: tuple | None = None  # --track-bin: the episode's last rim fit relative to the start calibration (x, y, z) [mm]
    grid_su: float = float("nan")  # the same policy and episode on the grid alone (grid_episode), where computed
    grid_compactness: float = float("nan")

    @property
    def gap(self) -> float:
        return self.planned_su - self.exec_su


# ---------------------------------------------------------------------------- recording
def _xyzw(xmat) -> np.ndarray:
    """Quaternion (x, y, z, w), rerun's order, of a MuJoCo 3x3 rotation (flat, 9)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(xmat, np.float64).reshape(9))
    return np.array([q[1], q[2], q[3], q[0]])


def _quat(xmat):
    """rerun quaternion of a MuJoCo 3x3 rotation (flat, 9)."""
    import rerun as rr

    return rr.Quaternion(xyzw=_xyzw(xmat))


LINK_RADIUS_M, JOINT_RADIUS_M = 0.03, 0.035  # drawn sizes of the arm's links and joints [m]
LINK_RGB, JOINT_RGB, HELD_RGB = (90, 140, 210), (60, 60, 70), (230, 180, 60)


def _link_geometry(pts) -> tuple[np.ndarray, np.ndarray]:
    """Capsules between consecutive joint centres, pts [..., J, 3] in [m] -> lengths [..., J-1] [m] and the
    quaternions (x, y, z, w) [..., J-1, 4] that turn a capsule's +z axis onto its link."""
    pts = np.asarray(pts, float)
    seg = pts[..., 1:, :] - pts[..., :-1, :]
    lengths = np.linalg.norm(seg, axis=-1)
    z = np.where(lengths[..., None] > 1e-9, seg / np.maximum(lengths, 1e-12)[..., None], [0.0, 0.0, 1.0])
    axis = np.stack([-z[..., 1], z[..., 0], np.zeros_like(z[..., 0])], -1)  # +z x z
    s, c = np.linalg.norm(axis, axis=-1), z[..., 2]
    half = np.arctan2(s, c) / 2
    q = np.concatenate([axis / np.maximum(s, 1e-12)[..., None] * np.sin(half)[..., None], np.cos(half)[..., None]], -1)
    parallel = np.where((c > 0)[..., None], [0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])  # link along +-z
    return lengths, np.where((s < 1e-9)[..., None], parallel, q)


def _links(rr, pts):
    """The arm's links as solid capsules between consecutive joint centres [m]."""
    pts = np.asarray(pts, float)
    lengths, quats = _link_geometry(pts)
    return rr.Capsules3D(lengths=lengths, radii=np.full(len(lengths), LINK_RADIUS_M), translations=pts[:-1],
                         quaternions=quats, colors=[LINK_RGB], fill_mode="solid")


def _colour_map(values, lo: float, hi: float, cmap: str, px: int = 8) -> np.ndarray:
    """uint8 RGB image [W*px, L*px, 3] of a [W, L] map (row = x index, column = y index), lo..hi colour-mapped."""
    from matplotlib import colormaps

    u = np.clip((np.asarray(values, float) - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = (colormaps[cmap](u)[..., :3] * 255).astype(np.uint8)
    return np.repeat(np.repeat(rgb, px, 0), px, 1)


def blueprint(policies: list[str]):
    """The viewer layout: per policy, a large 3D view of the cell beside the camera frames, the perceived / true /
    difference heightmaps, SU executed vs planned, the placement errors, and the decisions and episode ends; the
    time panel on the `step` timeline, at the newest box."""
    import rerun.blueprint as rrb

    tabs = []
    for p in policies:
        tabs.append(rrb.Horizontal(
            rrb.Spatial3DView(name=f"{p}: cell", origin="/", contents=["/world/**", f"/{p}/world/**"]),
            rrb.Vertical(
                rrb.Horizontal(rrb.Spatial2DView(name="depth", origin=f"/{p}/camera/depth"),
                               rrb.Spatial2DView(name="rgb", origin=f"/{p}/camera/rgb")),
                rrb.Horizontal(rrb.Spatial2DView(name="perceived", origin=f"/{p}/heightmap/perceived"),
                               rrb.Spatial2DView(name="true", origin=f"/{p}/heightmap/true"),
                               rrb.Spatial2DView(name="perceived - true (+-3 levels)", origin=f"/{p}/heightmap/difference")),
                rrb.TimeSeriesView(name="SU executed vs planned", origin=f"/{p}/su"),
                rrb.TimeSeriesView(name="placement errors", origin=f"/{p}/error"),
                rrb.TextLogView(name="decisions and episode ends", origin=f"/{p}", contents=[f"/{p}/action", f"/{p}/episode"]),
                row_shares=[2, 2, 1, 1, 2]),
            column_shares=[3, 2], name=p))
    # opens on the last box (following the newest data) of the per-box `step` timeline; scrub it box by box, or pick
    # `sim_time` in the time panel for the arm's motion
    return rrb.Blueprint(rrb.Tabs(*tabs) if len(tabs) > 1 else tabs[0],
                         rrb.TimePanel(state="collapsed", timeline="step", play_state="following"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


class Recorder:
    """rerun recording of the episodes (one stream, one file); entity paths under `<policy>/`.

    Each public method reads what it logs from the twin into plain arrays and hands them to ``_emit``; a
    ``Tape`` keeps those calls instead, so an episode run in a worker process is logged by the parent, in
    episode order, exactly as if it had run here."""

    def __init__(self, path: str | None, spawn: bool = False):
        self.rec = None
        self.path = path
        self._step = Counter()
        self._sim_offset = Counter()  # [s] simulated time of a policy's earlier episodes
        self._moves: dict[str, list] = {}  # policy -> arm samples (t, joints, held) not yet logged
        if not path and not spawn:
            return
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("boxtwin_real_sim")
        sinks = []
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(path))
        if spawn:
            try:
                self.rec.spawn(connect=False)  # start the viewer; it is fed by the gRPC sink below
                sinks.append(rr.GrpcSink())
            except Exception as e:  # no viewer binary or no display: keep the file
                print(f"note: --spawn could not open the viewer ({type(e).__name__}); open the file with `rerun {path}`", file=sys.stderr)
        if sinks:
            self.rec.set_sinks(*sinks)
        else:
            self.rec = None

    @property
    def on(self) -> bool:
        return self.rec is not None

    def _emit(self, kind: str, **data):
        getattr(self, f"_log_{kind}")(**data)

    def replay(self, tape: "Tape"):
        """Log the calls a Tape kept, in their order."""
        for kind, data in tape.calls:
            self._emit(kind, **data)

    # -- what is read from the cell (twin.cell.Cell: bin_box, arm, contents)
    def bin(self, cell):
        box = cell.bin_box() if self.on else None
        if box is not None:
            self._emit("bin", centre=box[0], half=box[1])

    def motion(self, policy: str, a):
        """The arm (a twin.cell.ArmState: it and the box it holds) during a move, on the `sim_time` timeline [s].
        Kept until the policy's next step or episode end, then logged as columns (one rerun call per entity)."""
        held = None if a.held is None else (np.asarray(a.held.centre, float), np.asarray(a.held.half, float),
                                            _xyzw(a.held.rotation))
        self._moves.setdefault(policy, []).append((float(a.time), np.asarray(a.joints, float), held))

    def _flush_motion(self, policy: str):
        samples = self._moves.pop(policy, None)
        if samples:
            t, pts, held = zip(*samples)
            self._emit("motion", policy=policy, t=np.array(t), pts=np.stack(pts), held=list(held))

    def end_episode(self, policy: str, sim_time: float, episode: int = -1, end: str = "", detail: str = "",
                    exec_su: float = float("nan"), planned_su: float = float("nan")):
        self._flush_motion(policy)
        self._emit("end_episode", policy=policy, sim_time=sim_time, episode=episode, end=end, detail=detail,
                   exec_su=exec_su, planned_su=planned_su)

    def layout(self, policies: list[str]) -> None:
        """Send the viewer layout (rerun.blueprint): one tab per policy."""
        if self.on:
            self.rec.send_blueprint(blueprint(policies))

    def step(self, policy: str, episode: int, cell, rgb, depth, perceived, true_hm, tcp_path, action, sku,
             plan_centre, plan_half, rec: StepRecord, su: float, planned: float):
        if not self.on:
            return
        self._flush_motion(policy)
        boxes = [(b.centre, b.half, _quat(b.rotation), b.label) for b in cell.contents()]
        a = cell.arm()
        # encoded here, where the episode runs (a worker process), so the recording process only writes them
        jpeg = None
        if rgb is not None:
            import cv2

            jpeg = cv2.imencode(".jpg", np.ascontiguousarray(np.asarray(rgb)[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
        perceived = np.asarray(perceived)
        top = max(int(np.max(perceived)) if true_hm is None else max(int(np.max(true_hm)), int(np.max(perceived))), 1)
        maps = {"perceived": _colour_map(perceived, 0, top, "viridis")}
        if true_hm is not None:  # a cell that knows the truth (the twin)
            maps["true"] = _colour_map(true_hm, 0, top, "viridis")
            maps["difference"] = _colour_map(perceived.astype(float) - true_hm, -3, 3, "RdBu_r")
        self._emit("step", policy=policy, episode=episode, jpeg=jpeg,
                   depth_mm=np.round(np.asarray(depth) * 1000.0).astype(np.uint16), maps=maps,
                   chain=None if a is None else a.joints, tcp_path=tcp_path, action=action, sku=sku,
                   plan_centre=plan_centre, plan_half=plan_half, rec=rec, su=su, planned=planned, boxes=boxes)

    # -- what is logged
    def _log_bin(self, centre, half):
        self.rec.log("world/bin", self.rr.Boxes3D(centers=[centre], half_sizes=[half], colors=[[160, 160, 160]]), static=True)

    def _log_motion(self, policy, t, pts, held):
        """Samples of one move: t [N] [s], joint centres pts [N, J, 3] [m], held: per sample None or (centre, half,
        xyzw). Sent as columns on `sim_time` alone."""
        rr, R = self.rr, self.rec
        n, j = pts.shape[:2]
        time = lambda ts: [rr.TimeColumn("sim_time", duration=self._sim_offset[policy] + np.asarray(ts))]  # noqa: E731
        lengths, quats = _link_geometry(pts)
        k = n * (j - 1)
        # per instance: partitioned by sample; radius, colour and fill: one per sample, which rerun applies to all
        R.send_columns(f"{policy}/world/robot/links", time(t), rr.Capsules3D.columns(
            lengths=lengths.reshape(k), translations=pts[:, :-1].reshape(k, 3),
            quaternions=quats.reshape(k, 4)).partition([j - 1] * n))
        R.send_columns(f"{policy}/world/robot/links", time(t), rr.Capsules3D.columns(
            radii=np.full(n, LINK_RADIUS_M), colors=np.tile(LINK_RGB, (n, 1)), fill_mode=[rr.components.FillMode.Solid] * n))
        R.send_columns(f"{policy}/world/robot/joints", time(t), rr.Points3D.columns(
            positions=pts.reshape(n * j, 3)).partition([j] * n))
        R.send_columns(f"{policy}/world/robot/joints", time(t), rr.Points3D.columns(
            radii=np.full(n, JOINT_RADIUS_M), colors=np.tile(JOINT_RGB, (n, 1))))
        on = [i for i, h in enumerate(held) if h is not None]
        off = [i for i, h in enumerate(held) if h is None]
        if on:
            c, half, q = (np.stack(v) for v in zip(*(held[i] for i in on)))
            R.send_columns(f"{policy}/world/held", time(t[on]), rr.Boxes3D.columns(
                centers=c, half_sizes=half, quaternions=q, colors=np.tile(HELD_RGB, (len(on), 1))).partition([1] * len(on)))
        if off:
            R.send_columns(f"{policy}/world/held", time(t[off]), rr.Clear.columns(is_recursive=[False] * len(off)))

    def _log_end_episode(self, policy, sim_time, episode=-1, end="", detail="", exec_su=float("nan"),
                         planned_su=float("nan")):
        self._sim_offset[policy] += sim_time
        if end:
            level = "INFO" if end == "max_boxes" or end == "no_feasible" and "true map: 0 " in detail else "WARN"
            self.rec.log(f"{policy}/episode", self.rr.TextLog(
                f"episode {episode} ended: {end}{' (' + detail + ')' if detail else ''}; executed SU {100 * exec_su:.2f} %, "
                f"planned {100 * planned_su:.2f} %", level=level))

    def _log_step(self, policy, episode, jpeg, depth_mm, maps, chain, tcp_path, action, sku, plan_centre,
                  plan_half, rec, su, planned, boxes):
        rr, R = self.rr, self.rec
        n = self._step[policy]
        self._step[policy] += 1
        R.set_time("step", sequence=n)
        R.set_time("episode", sequence=episode)
        p = policy
        if jpeg is not None:
            R.log(f"{p}/camera/rgb", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
        # 16-bit millimetres, as the D435i streams it (0 = hole)
        R.log(f"{p}/camera/depth", rr.DepthImage(depth_mm, meter=1000.0))
        for name, img in maps.items():  # perceived, and in a cell that knows the truth (the twin) true and difference
            R.log(f"{p}/heightmap/{name}", rr.Image(img))
        if boxes:
            centres, halves, quats, labels = (list(v) for v in zip(*boxes))
            R.log(f"{p}/world/boxes", rr.Boxes3D(centers=centres, half_sizes=halves, quaternions=quats, labels=labels,
                                                 fill_mode="solid"))
        else:
            R.log(f"{p}/world/boxes", rr.Clear(recursive=False))
        if chain is not None:
            R.log(f"{p}/world/robot/links", _links(rr, chain))
            R.log(f"{p}/world/robot/joints", rr.Points3D(chain, radii=JOINT_RADIUS_M, colors=[JOINT_RGB]))
        if len(tcp_path) > 1:
            R.log(f"{p}/world/tcp_path", rr.LineStrips3D([tcp_path], colors=[[230, 120, 20]], radii=0.002))
        if plan_centre is not None:
            R.log(f"{p}/world/plan", rr.Boxes3D(centers=[plan_centre], half_sizes=[plan_half], colors=[[40, 200, 60]],
                                                labels=[f"{sku} {action}"]))
        R.log(f"{p}/action", rr.TextLog(f"ep {episode} box {rec.k} {sku}: action {action} -> {rec.outcome} "
                                        f"(pos {rec.pos_err_mm:.2f} mm, yaw {rec.yaw_err_deg:.2f} deg)"))
        R.log(f"{p}/su/executed", rr.Scalars(su))
        R.log(f"{p}/su/planned", rr.Scalars(planned))
        if np.isfinite(rec.pos_err_mm):
            R.log(f"{p}/error/pos_mm", rr.Scalars(rec.pos_err_mm))
            R.log(f"{p}/error/yaw_deg", rr.Scalars(rec.yaw_err_deg))
        if np.isfinite(rec.hm_within1):
            R.log(f"{p}/error/heightmap_within1", rr.Scalars(rec.hm_within1))

    def close(self):
        if self.on:
            for policy in list(self._moves):
                self._flush_motion(policy)
            self.rec.flush()
            self.rec.disconnect()  # closes the file sink: the recording is complete on disk


class Tape(Recorder):
    """A Recorder that logs nothing and keeps every call (plain arrays: it pickles) for ``Recorder.replay``."""

    def __init__(self, on: bool):
        super().__init__(None)
        self._on = on
        self.calls: list[tuple[str, dict]] = []

    @property
    def on(self) -> bool:
        return self._on

    def _emit(self, kind: str, **data):
        self.calls.append((kind, data))


# ---------------------------------------------------------------------------- the episode
def run_episode(setup: Setup, policy_name: str, policy, episode: int, recorder: Recorder,
                perception=None, bar=None, observer=None, cell=None) -> EpisodeResult:
    """One episode of `policy` in `cell` (a twin.cell.Cell; default: a fresh twin, twin.cell.TwinCell): sense,
    decide, execute, record. perception defaults to make_perception(setup).

    observer: called as observer(depth, perceived, cell) after every frame perceived, or None.
    """
    from agents.engine import PackingBatch
    from agents.grid import feasibility_mask
    from twin.cell import CellEnd, TwinCell
    from twin.perception import CameraFailure

    t_ep = time.perf_counter()
    gs = setup.grid_set
    W, L, H = gs.bin_size
    rules = setup.ruleset.rules
    seq = episode_sequence(setup, episode)
    own_cell = cell is None
    if own_cell:
        cell = TwinCell(setup.twin_set, setup.calibration, setup.noise, setup.max_boxes, rgb=recorder.on,
                        profile=setup.profile, motion=setup.motion_spec())
    cell.reset(episode, seq, setup.seed)
    perception = perception or make_perception(setup)
    # the decision batch (perceived map) and the planned replay (true grid), both on episode `episode`
    buf = setup.buffer
    dec = PackingBatch(gs, 1, seed=setup.seed, rules=setup.ruleset.rules)
    plan = PackingBatch(gs, 1, seed=setup.seed, rules=setup.ruleset.rules, buffer=buf)
    for b in (dec, plan):
        b.next_episode = episode
        b.reset()
    plan_alive = True
    tcp_path: list[np.ndarray] = []
    every = [0]

    def on_motion():  # TCP path every 5 physics steps (10 ms), the arm every 50 (100 ms)
        every[0] += 1
        if every[0] % 5 == 0:
            arm = cell.arm()
            tcp_path.append(arm.tcp)
            if every[0] % 50 == 0:
                recorder.motion(policy_name, arm)

    cell.on_motion = on_motion if recorder.on and cell.arm() is not None else None
    recorder.bin(cell)
    sku_of = lambda slot: cell.box_set.skus[seq[slot]]  # noqa: E731  (arrival slot -> SKU)
    steps: list[StepRecord] = []
    end, end_detail = "max_boxes", ""

    def why_full(perceived, true_hm, cand_cells) -> str:
        """No candidate fits the perceived map: does one fit the true map (perception ended the episode)?"""
        if true_hm is None:
            return "the cell knows no true map"
        t = torch.from_numpy(true_hm)[None].expand(len(cand_cells), W, L)
        n = int(feasibility_mask(t, cand_cells, H, rules).sum())
        diff = perceived - true_hm
        return (f"true map: {n} feasible placements; perceived map: {int((diff > 0).sum())} cells above, "
                f"{int((diff < 0).sum())} below the true one")

    last = [None]  # the previous frame's perception: a hole keeps the height last seen there
    expected = np.zeros((W, L), np.int64)  # the levels the executed placements should have built (plan anchor)

    def sense():
        frame = cell.observe()
        depth = frame.depth
        if setup.frames > 1:  # more frames of the same still scene, fused by perception
            depth = np.stack([depth] + [cell.observe().depth for _ in range(setup.frames - 1)])
        last[0] = perception(depth, prior=last[0], expected=expected if setup.anchor_mm > 0 else None)
        if observer is not None:
            observer(frame.depth, last[0], cell)
        return frame.depth, last[0].heightmap, cell.true_heightmap(), frame.rgb

    # buffer (logical: waiting boxes are not simulated; the chosen one arrives at the pick station). Slot i of
    # the cell is arrival i; current / waiting slots mirror agents.engine.PackingBatch's buffer bookkeeping.
    cur, waiting, next_arrival = 0, list(range(1, buf + 1)), buf + 1
    try:
        for k in range(setup.max_boxes):
            t0 = time.perf_counter()
            tcp_path.clear()
            if buf:
                if max([cur] + waiting) >= setup.max_boxes:
                    break  # slot pool used up: end = max_boxes
                # the arm waits over the pick station, out of the camera's view; perceive, then the critic picks a candidate
                if cell.clear_view() is not None:
                    steps.append(StepRecord(k, sku_of(cur).sku, None, "ik_failed", wall_s=time.perf_counter() - t0,
                                            detail="move clear of the camera"))
                    end = "ik_failed"
                    break
                depth, perceived, true_hm, rgb = sense()
                cands = [cur] + waiting
                cand_cells = torch.tensor([sku_of(sl).cells for sl in cands], dtype=torch.long)
                hm = torch.from_numpy(np.clip(perceived, 0, H))[None]
                fits = feasibility_mask(hm.expand(len(cands), W, L), cand_cells, H, rules).flatten(1).any(1)
                if not bool(fits.any()):
                    end = "no_feasible"
                    end_detail = why_full(perceived, true_hm, cand_cells)
                    break
                from agents.buffer import choose

                j = int(choose(policy.value, hm, cand_cells[None], fits[None])[0])
                if j > 0:
                    cur, waiting[j - 1] = waiting[j - 1], cur
                if plan_alive:
                    plan.select(torch.tensor([j]))
                sku = cell.present(slot=cur)
            else:
                sku = cell.present()
            cells = torch.tensor([sku.cells], dtype=torch.long)
            if plan_alive and not torch.equal(plan.box[0], cells[0]):
                raise RuntimeError(f"cell box {sku.cells} differs from the grid's box {plan.box[0].tolist()} at step {k}")
            fail = cell.pick()
            if fail is not None:
                steps.append(StepRecord(k, sku.sku, None, fail.outcome.value, wall_s=time.perf_counter() - t0,
                                        motion_wall_s=fail.wall_time, detail=fail.detail))
                end = fail.outcome.value
                break
            if not buf:  # the arm has left the bin's view with the box
                depth, perceived, true_hm, rgb = sense()
            dec.heightmap[0] = torch.from_numpy(np.clip(perceived, 0, H))
            dec.box[0] = cells[0]
            dec.mask = feasibility_mask(dec.heightmap, dec.box, H, rules)
            if not bool(dec.mask.any()):
                end = "no_feasible"
                end_detail = why_full(perceived, true_hm, cells)
                break
            act = policy(dec)[0]
            r, x, y = (int(v) for v in act)
            if not (0 <= r <= 1 and 0 <= x < W and 0 <= y < L) or not bool(dec.mask[0, r, x, y]):
                end = "infeasible_action"  # as on the grid: an infeasible decision ends the episode (noisy heuristic)
                steps.append(StepRecord(k, sku.sku, (r, x, y), "infeasible_action", wall_s=time.perf_counter() - t0))
                break
            wp, lp = (sku.cells[1], sku.cells[0]) if r else (sku.cells[0], sku.cells[1])
            sup = int(perceived[x:x + wp, y:y + lp].max())
            res = cell.execute((r, x, y), support_cells=sup).result
            expected[x:x + wp, y:y + lp] = sup + sku.cells[2]
            if buf:
                cur, next_arrival = next_arrival, next_arrival + 1
            grid_ok = None
            if plan_alive:
                sr = plan.step(torch.tensor([[r, x, y]]))
                grid_ok = bool(sr.feasible[0])
                plan_alive = not bool(sr.terminated[0])
            exact, within1 = ((float("nan"), float("nan")) if true_hm is None else
                              (float(np.mean(perceived == true_hm)), float(np.mean(np.abs(perceived - true_hm) <= 1))))
            rec = StepRecord(k, sku.sku, (r, x, y), res.outcome.value, res.pos_err_mm, res.yaw_err_deg, res.tilt_deg,
                             res.z_err_mm, exact, within1, grid_ok, 0.0, res.wall_time, res.detail, support=sup)
            if recorder.on:
                c = gs.cell_mm / 1000.0
                box = cell.bin_box()
                o = np.zeros(3) if box is None else box[0] - box[1]  # the bin's inner floor corner [m]
                centre = o + np.array([(x + wp / 2) * c, (y + lp / 2) * c, (sup + sku.cells[2] / 2) * c])
                recorder.step(policy_name, episode, cell, rgb, depth, perceived, true_hm, np.array(tcp_path), (r, x, y),
                              sku.sku, centre, [wp * c / 2, lp * c / 2, sku.cells[2] * c / 2], rec, cell.packed().su,
                              float(plan.su[0]))
            rec.wall_s = time.perf_counter() - t0
            steps.append(rec)
            if bar is not None:
                bar.update(1)
            if res.outcome.value in FATAL:
                end = res.outcome.value
                break
    except CameraFailure as e:  # a frame perception cannot read: the cell stops rather than plan on a guess
        end, end_detail = "camera_failed", str(e)
    except CellEnd as e:  # the cell cannot go on (a recording's end, an operator's stop)
        end, end_detail = e.end, e.detail
    except BaseException:
        if own_cell:  # its renderers hold GL contexts
            cell.close()
        raise
    packed = cell.packed()
    su_c, su_mm, n_rest = packed.su, packed.su_mm3, packed.boxes
    true_end = cell.true_heightmap()
    arm = cell.arm()
    if own_cell:
        cell.close()
    if recorder.on:
        recorder.end_episode(policy_name, arm.time if arm is not None else 0.0, episode, end, end_detail, su_c, float(plan.su[0]))
    # the paper reading's SU: placed volume / (W * L * stack height), from the true map and the replayed grid map
    top_true = None if true_end is None else max(int(true_end.max()), 1)
    top_plan = max(int(plan.heightmap.max()), 1)
    comp_exec = float("nan") if top_true is None else su_c * H / top_true
    comp_plan = float(plan.su[0]) * H / top_plan
    placements = sum(1 for s in steps if s.outcome != "infeasible_action")  # physical attempts
    corrections, shift = getattr(perception, "corrections", 0), None
    if corrections:
        shift = tuple(round(float(v) * 1e3, 2) for v in _bin_shift(setup.calibration.T_bin_cam, perception.calibration.T_bin_cam, gs))
    return EpisodeResult(policy_name, episode, end, su_c, su_mm, float(plan.su[0]), n_rest, placements, comp_exec,
                         comp_plan, steps, time.perf_counter() - t_ep, end_detail, corrections, shift)


def _bin_shift(T_from: np.ndarray, T_to: np.ndarray, gs) -> np.ndarray:
    """How far [m] the bin's floor centre moved between two T_bin_cam (bin frame of T_from)."""
    c = gs.cell_mm / 1000.0
    mid = np.array([gs.bin_size[0] * c / 2, gs.bin_size[1] * c / 2, 0.0, 1.0])
    return (T_to @ np.linalg.inv(T_from) @ mid)[:3] - mid[:3]


# ---------------------------------------------------------------------------- summary
def summarise(results: list[EpisodeResult]) -> dict:
    """Per-policy means over episodes (SU in %, errors over the boxes that reached the bin)."""
    steps = [s for r in results for s in r.steps if s.outcome != "infeasible_action"]  # physical attempts
    placed = [s for s in steps if np.isfinite(s.pos_err_mm)]
    counts = Counter(s.outcome for s in steps)
    ex = [100 * r.exec_su for r in results]
    pl = [100 * r.planned_su for r in results]
    med = lambda v: float(np.median(v)) if len(v) else float("nan")
    p95 = lambda v: float(np.percentile(v, 95)) if len(v) else float("nan")
    return {
        "episodes": len(results),
        "exec_su": float(np.mean(ex)), "exec_su_sem": mean_sem(ex)[1],
        "exec_su_mm3": float(np.mean([100 * r.exec_su_mm3 for r in results])),
        "planned_su": float(np.mean(pl)), "planned_su_sem": mean_sem(pl)[1],
        "gap": float(np.mean(pl) - np.mean(ex)),
        "exec_compactness": float(np.mean([100 * r.exec_compactness for r in results])),
        "planned_compactness": float(np.mean([100 * r.planned_compactness for r in results])),
        "boxes": float(np.mean([r.placements for r in results])),
        "boxes_resting": float(np.mean([r.boxes_resting for r in results])),
        "placements": len(steps),
        "success_rate": 100.0 * counts.get("placed", 0) / max(len(steps), 1),
        "outcomes": dict(sorted(counts.items())),
        "ends": dict(sorted(Counter(r.end for r in results).items())),
        "grid_rejected": sum(1 for s in steps if s.grid_ok is False),
        "ended_by_perception": sum(1 for r in results if r.end == "no_feasible" and not r.end_detail.startswith("true map: 0 ")),
        "median_pos_err_mm": med([s.pos_err_mm for s in placed]), "p95_pos_err_mm": p95([s.pos_err_mm for s in placed]),
        "median_yaw_err_deg": med([s.yaw_err_deg for s in placed]), "p95_yaw_err_deg": p95([s.yaw_err_deg for s in placed]),
        "median_z_err_mm": med([s.z_err_mm for s in placed]),
        "hm_within1": float(np.mean([s.hm_within1 for s in placed])) * 100 if placed else float("nan"),
        "wall_per_box_s": float(np.mean([s.wall_s for s in steps])) if steps else float("nan"),
        "motion_wall_per_box_s": float(np.mean([s.motion_wall_s for s in steps])) if steps else float("nan"),
        "bin_corrected_episodes": sum(1 for r in results if r.bin_corrections),
    }


COLUMNS = (("policy", None, 16), ("ep", "episodes", 3), ("grid SU %", "grid_su", 9), ("exec SU %", "exec_su", 9), ("planned SU %", "planned_su", 12),
           ("gap pts", "gap", 7), ("boxes/ep", "boxes", 8), ("placed %", "success_rate", 8),
           ("pos mm", "median_pos_err_mm", 6), ("yaw deg", "median_yaw_err_deg", 7), ("wall/box s", "wall_per_box_s", 10),
           ("paper %", "paper", 7))
DIGITS = {"episodes": 0, "success_rate": 1}


def format_table(doc: dict) -> str:
    """The printed table: one row per policy, then outcomes by kind; values from doc['policies']."""
    head = " ".join(h.ljust(w) if k is None else h.rjust(w) for h, k, w in COLUMNS)
    lines = [head, "-" * len(head)]
    for name, s in doc["policies"].items():
        if "error" in s:
            lines.append(f"{name:<16} unavailable: {s['error']}")
            continue
        cells = []
        for h, k, w in COLUMNS:
            if k is None:
                cells.append(name.ljust(w))
            elif k == "paper":
                pv = PAPER_ENV2R.get(name)
                cells.append((f"{pv:.2f}" if pv is not None else "-").rjust(w))
            else:
                cells.append(f"{s[k]:.{DIGITS.get(k, 2)}f}".rjust(w))
        lines.append(" ".join(cells))
    for name, s in doc["policies"].items():
        if "error" not in s:
            oc = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items())
            en = ", ".join(f"{k} {v}" for k, v in s["ends"].items())
            lines.append(f"{name}: outcomes {oc}; episodes ended by {en}; exec SU by mm^3 {s['exec_su_mm3']:.2f} %; "
                         f"true grid rejected {s['grid_rejected']} decisions; {s['ended_by_perception']} episodes ended "
                         f"'no_feasible' while the true map had room; heightmap within +-1 {s['hm_within1']:.1f} %; "
                         f"compactness (paper reading) grid {s.get('grid_compactness', float('nan')):.2f} % exec {s['exec_compactness']:.2f} % "
                         f"planned {s['planned_compactness']:.2f} %; "
                         f"pick start to retreat (twin.task wall_time) {s['motion_wall_per_box_s']:.2f} s/box")
    for name, info in doc.get("agents", {}).items():
        if info.get("borrowed"):
            lines.append(f"{name}: no agent trained under rules {doc['rules']!r} is shipped; the one trained under the "
                         f"literal rules acted ({info['checkpoint']})")
    lines.append("paper %: the paper's Env-2-r row (real UR5e): Heuristic 58.93, Noisy 47.58, RL 27.75, H2RL 59.10")
    return "\n".join(lines)


RESUME_KEYS = ("boxes", "rules", "rotation", "seed", "noise", "calibration", "calibration_error", "max_boxes", "buffer",
               "lookahead", "opening", "track_bin", "frames", "profile", "anchor_mm", "region_mm", "mask", "motion")
RESUME_DEFAULTS = {"frames": 1, "profile": "ideal", "anchor_mm": 0.0, "calibration_error": "none", "region_mm": 0.0,
                   "mask": "env", "motion": {}}  # keys that files written before them lack


def trace_line(policy: str, setup: Setup, r: EpisodeResult) -> dict:
    """One episode for `--trace`: the box sequence in cells and each decision (r, x, y, z) as executed, z = the
    perceived level it was set down on (null where the decision was infeasible), with the end and the SU."""
    from agents.evaluate import trace_head

    cells = {s.sku: list(s.cells) for s in setup.twin_set.skus}
    head = trace_head(setup.grid_set, setup.seed, setup.ruleset.rules)
    return {"policy": policy, "episode": r.episode, **head, "su": r.exec_su, "planned_su": r.planned_su, "end": r.end,
            "boxes": [cells[s.sku] for s in r.steps],
            "decisions": [[*s.action, s.support if s.outcome != "infeasible_action" else None]
                          for s in r.steps if s.action is not None],
            "outcomes": [s.outcome for s in r.steps]}


def episode_from_dict(d: dict) -> EpisodeResult:
    steps = [StepRecord(**{**st, "action": None if st["action"] is None else tuple(st["action"])}) for st in d["steps"]]
    shift = d.get("bin_shift_mm")
    return EpisodeResult(**{**d, "steps": steps, "bin_shift_mm": None if shift is None else tuple(shift)})


def read_resume(path, doc: dict, keys, defaults: dict | None = None) -> dict | None:
    """The JSON a killed run left at path, checked to be written with doc's settings on keys (--resume); None when
    there is none. A key that an older file lacks counts as its value in defaults. RealSimError (one line) on an
    unreadable file or other settings."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        old = read_json(p)
    except JsonFileError as e:
        raise RealSimError(f"--resume: {path}: {e}; delete it or pass another --json") from None
    if not isinstance(old, dict):
        raise RealSimError(f"--resume: {path} is not a run's JSON object; delete it or pass another --json")
    defaults = defaults or {}
    diff = [k for k in keys if old.get(k, defaults.get(k)) != doc.get(k)]
    if diff:
        raise RealSimError(f"--resume: {path} was written with other settings ({', '.join(diff)}); rerun without --resume or use another --json")
    return old


def load_partial(path: str, doc: dict) -> dict[str, list[EpisodeResult]]:
    """Episodes already measured in a partial --json of the same configuration (a killed run)."""
    old = read_resume(path, doc, RESUME_KEYS, RESUME_DEFAULTS) or {}
    return {n: [episode_from_dict(e) for e in eps] for n, eps in (old.get("episodes_detail") or {}).items()}


def git_commit() -> str:
    """The checkout's abbreviated HEAD commit, as the twin's result JSONs record it."""
    return provenance.git_commit(short=True)


# ---------------------------------------------------------------------------- CLI
def worker_env() -> dict:
    """What a Ray worker must see before it imports MuJoCo: this process's rendering backend."""
    return {"MUJOCO_GL": os.environ["MUJOCO_GL"]}


def calibration_offset(T_bin_cam, error: str):
    """T_bin_cam off by `error`, "KIND:AMOUNT" (calibration.sensitivity.perturb: shift_x, shift_z in mm along the
    bin's axes; tilt, yaw in deg about the camera centre); RealSimError (one line) on a malformed one."""
    from calibration.sensitivity import KINDS, perturb

    kind, _, amount = error.partition(":")
    try:
        value = float(amount)
    except ValueError:
        value = float("nan")
    if kind not in KINDS or not np.isfinite(value):
        raise RealSimError(f"--calibration-error {error}: give KIND:AMOUNT with KIND one of {', '.join(KINDS)} "
                           f"(mm for shifts, deg for rotations), e.g. shift_x:5")
    return perturb(T_bin_cam, kind, value)


def make_setup(args) -> Setup:
    """Validate the arguments that every run shares; RealSimError (one line) on a bad one."""
    from twin.noise import NoiseError, load_noise
    from twin.perception import MAX_FRAMES, CalibrationError, bin_mismatch, load_calibration

    if args.episodes < 1:
        raise RealSimError(f"--episodes must be >= 1, got {args.episodes}")
    if getattr(args, "ray_address", None):
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise RealSimError("--ray-address needs Ray: pip install -e .[ray]")
        if args.workers is not None:
            raise RealSimError("--workers and --ray-address exclude each other: the cluster's CPUs set how many episodes run at once")
    if args.workers is None:
        from eval.parallel import default_workers

        args.workers = default_workers()
    if args.workers < 1:
        raise RealSimError(f"--workers must be >= 1 (1: in this process), got {args.workers}")
    if args.max_boxes < 1:
        raise RealSimError(f"--max-boxes must be >= 1, got {args.max_boxes}")
    if not 0 <= args.buffer <= 5:
        raise RealSimError(f"--buffer must be in 0..5 (0 = no buffer), got {args.buffer}")
    if args.buffer >= args.max_boxes:
        raise RealSimError(f"--buffer {args.buffer} needs --max-boxes > {args.buffer}")
    if args.lookahead < 0:
        raise RealSimError(f"--lookahead must be >= 0 (0 = off), got {args.lookahead}")
    frames = getattr(args, "frames", 1)
    if not 1 <= frames <= MAX_FRAMES:
        raise RealSimError(f"--frames must be in 1..{MAX_FRAMES} (depth frames fused per decision; 1 = no fusion), got {frames}")
    try:
        rs = get_ruleset(args.rules, rotation=args.rotation)
    except ValueError as e:
        raise RealSimError(f"--rules: {e}") from None
    try:
        grid_set = load_box_set(args.boxes)
    except BoxSetError as e:
        raise RealSimError(f"--boxes: {e}") from None
    twin_set, index = twin_catalogue(grid_set)
    try:
        anchor = plan_anchor_mm(grid_set.cell_mm, getattr(args, "anchor", 0.0))
    except ValueError as e:
        raise RealSimError(f"--anchor {e}") from None
    try:
        region = plan_region_mm(grid_set.cell_mm, getattr(args, "region", 0.0), anchor)
    except ValueError as e:
        raise RealSimError(f"--region {e}") from None
    try:
        noise = load_noise(args.noise)
    except NoiseError as e:
        raise RealSimError(f"--noise: {e}") from None
    try:
        cal = load_calibration(args.calibration)
    except CalibrationError as e:
        raise RealSimError(f"--calibration: {e}") from None
    from twin.profile import ProfileError, load_profile

    try:
        profile = load_profile(getattr(args, "profile", "ideal"))
    except ProfileError as e:
        raise RealSimError(f"--profile: {e}") from None
    error = getattr(args, "calibration_error", "none") or "none"
    if error != "none":
        cal = replace(cal, T_bin_cam=calibration_offset(cal.T_bin_cam, error))
    from twin.motion import motion_overrides

    try:
        motion = motion_overrides(getattr(args, "motion", None) or [])
    except ValueError as e:
        raise RealSimError(f"--motion {e}") from None
    why = bin_mismatch(cal, grid_set)
    if why:
        raise RealSimError(f"--boxes {args.boxes}: {why}; use a box set for that bin (env2r, env2) or a --calibration "
                           f"measured for this one")
    return Setup(grid_set, twin_set, index, rs, args.seed, noise, str(args.noise), cal, args.max_boxes, args.buffer,
                 args.lookahead, args.opening == "on", getattr(args, "track_bin", "off") == "on", frames, profile,
                 anchor, error, region, getattr(args, "mask", "env"), tuple(motion.items()))


def grid_episode(policy, setup: Setup, episode: int) -> tuple[float, float]:
    """(SU, compactness) of `policy` playing `episode` on the grid alone: exact heightmaps, no physics."""
    from agents.engine import PackingBatch

    b = PackingBatch(setup.grid_set, 1, seed=setup.seed, rules=setup.ruleset.rules, buffer=setup.buffer)
    b.next_episode = episode
    b.reset()
    for _ in range(setup.max_boxes - setup.buffer):  # truncated like the twin's episode (its slot pool)
        if setup.buffer:
            from agents.buffer import choose

            fits = b.candidate_masks().flatten(2).any(2)
            b.select(choose(policy.value, b.heightmap, torch.cat([b.box[:, None], b.waiting], 1), fits))
        if bool(b.step(policy(b)).terminated[0]):
            break
    top = max(int(b.heightmap.max()), 1)
    return float(b.su[0]), float(b.placed_volume[0]) / (b.W * b.L * top)


def grid_reference(name: str, setup: Setup, args, cache: dict, results: list[EpisodeResult] = ()) -> dict:
    """The same policy on the grid alone, same episodes (eval.grid's number for them); an episode in `results`
    whose grid numbers its job already computed (main_job_episode) is not played again."""
    done = {r.episode: (r.grid_su, r.grid_compactness) for r in results if np.isfinite(r.grid_su)}
    su, comp = [], []
    for e in range(args.episodes):
        if e in done:
            s, c = done[e]
        else:
            pol = build_policy(name, setup, e, args.checkpoint if name in LEARNED_POLICIES else None, args.device, cache)
            s, c = grid_episode(pol, setup, e)
        su.append(100 * s)
        comp.append(100 * c)
    return {"grid_su": float(np.mean(su)), "grid_su_sem": mean_sem(su)[1], "grid_compactness": float(np.mean(comp)),
            "grid_su_episodes": [round(v, 4) for v in su]}


def check_policies(args, setup: Setup) -> list[str]:
    """The policy names --policy asks for (default: DEFAULT_POLICIES), checked against the other flags; nothing is
    loaded. RealSimError names what is wrong."""
    names = list(args.policy) if args.policy is not None else list(DEFAULT_POLICIES)
    bad = [n for n in names if n not in POLICIES and not is_plugin(n)]
    if bad:
        raise RealSimError(f"--policy: unknown {', '.join(bad)}; choose from {', '.join(POLICIES)}, or module.path:factory")
    if len(set(names)) != len(names):
        raise RealSimError(f"--policy lists a policy twice: {' '.join(names)}")
    if setup.lookahead and any(n not in LEARNED_POLICIES for n in names):
        raise RealSimError(f"--lookahead {setup.lookahead}: it re-ranks a learned actor's placements; pass --policy with only "
                           f"{' / '.join(LEARNED_POLICIES)}")
    if setup.buffer and any(n not in LEARNED_POLICIES for n in names):
        raise RealSimError(f"--buffer {setup.buffer}: buffer control needs a learned critic; pass --policy with only "
                           f"{' / '.join(LEARNED_POLICIES)}")
    if setup.mask != "env" and not any(n in LEARNED_POLICIES for n in names):
        raise RealSimError(f"--mask {setup.mask} applies to learned policies ({', '.join(LEARNED_POLICIES)}); add one to --policy")
    if setup.mask != "env" and setup.lookahead:
        raise RealSimError(f"--lookahead ranks the env mask's feasible placements; drop it or use --mask env (got --mask {setup.mask})")
    if args.checkpoint is not None and not any(n in LEARNED_POLICIES for n in names):
        raise RealSimError(f"--checkpoint applies to learned policies ({', '.join(LEARNED_POLICIES)}); add one to --policy")
    if args.checkpoint is not None:  # a missing file is refused before any worker starts
        from agents.checkpoint import CheckpointError, require_file

        try:
            require_file(args.checkpoint)
        except CheckpointError as e:
            raise RealSimError(str(e)) from None
    return names


def resolve_policies(args, setup: Setup, cache: dict, doc: dict) -> list[str]:
    """Check --policy and load the learned agents; returns the runnable names. An unavailable agent in the
    default list is reported in doc['policies'] and skipped; one asked for explicitly is an error."""
    explicit = args.policy is not None
    names = check_policies(args, setup)
    if any(n in LEARNED_POLICIES for n in names):
        from agents.learned import CheckpointError  # torch nets: imported only when a learned agent is asked for
    else:
        CheckpointError = ()
    runnable = []
    for n in names:
        try:
            build_policy(n, setup, 0, args.checkpoint if n in LEARNED_POLICIES else None, args.device, cache)
        except PluginError as e:
            raise RealSimError(str(e)) from None
        except CheckpointError as e:
            if explicit:
                raise RealSimError(f"--policy {n}: {e}") from None
            doc["policies"][n] = {"error": str(e)}
            print(f"note: {n} unavailable: {e}", file=sys.stderr)
            continue
        runnable.append(n)
        if n in cache:
            doc.setdefault("agents", {})[n] = cache[n][1]
    doc["policy_order"] = names
    return runnable


_WORKER_CACHE: dict = {}  # learned agents, loaded once per worker process


def episode_job(job: tuple) -> tuple[EpisodeResult, Tape]:
    """One episode in a worker process: (setup, policy name, episode, checkpoint, device, record[, perception]) ->
    (result, the recorder calls it made)."""
    setup, name, episode, checkpoint, device, record, *perception = job
    pol = build_policy(name, setup, episode, checkpoint, device, _WORKER_CACHE)
    tape = Tape(record)
    return run_episode(setup, name, pol, episode, tape, perception=perception[0] if perception else None), tape


def add_grid_episode(res: EpisodeResult, setup: Setup, checkpoint: str | None, device: str, cache: dict) -> EpisodeResult:
    """`res` with the same policy's grid numbers for its episode (grid_episode, a fresh policy as grid_reference's)."""
    pol = build_policy(res.policy, setup, res.episode, checkpoint, device, cache)
    res.grid_su, res.grid_compactness = grid_episode(pol, setup, res.episode)
    return res


def main_job_episode(job: tuple) -> tuple[EpisodeResult, Tape]:
    """episode_job, then the same episode on the grid alone (the main job's grid column), in the same worker."""
    res, tape = episode_job(job)
    setup, _, _, checkpoint, device, *_ = job
    return add_grid_episode(res, setup, checkpoint, device, _WORKER_CACHE), tape
