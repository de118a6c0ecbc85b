"""The seam between an episode loop and the world it packs in: a `Cell`.

The episode loops (eval.episodes.run_episode, the main job's; twin.envs.PlacementEnv, the dm_env task) talk to a
cell only through this interface, so the same loop runs on the twin (`TwinCell`), on the frames and outcomes of a
finished run (`ReplayCell`), or on a real UR5e + D435i cell that implements the same calls (docs/twin-envs.md,
"A real cell").

Units and frames (CONVENTIONS.md): depth in metres along the optical axis, 0 = no return; a placement (r, x, y) in
grid cells of the bin frame; `support_cells` the perceived height, in cells, that the box's bottom goes down to;
poses for a recording in metres in the world (robot base) frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple, Protocol, runtime_checkable

import numpy as np

from agents.boxes import BoxSet, Sku
from twin.outcome import Outcome, PlacementResult


@dataclass(frozen=True)
class Frame:
    """One depth frame: float32 [h, w] in metres (0 = no return), the cell clock [s] when it was taken, the
    calibration (twin.perception.Calibration) to read it with, and the colour frame (uint8 [h, w, 3]) where the
    cell was asked for one."""

    depth: np.ndarray
    time: float
    calibration: object
    rgb: np.ndarray | None = None


@dataclass(frozen=True)
class Placement:
    """What executing a placement did: the outcome record, and whether the box now rests inside the bin (what
    counts towards SU; a real cell judges it from its own sensing, the twin from the true pose)."""

    result: PlacementResult
    resting_inside: bool


class Packed(NamedTuple):
    """What rests inside the bin now: SU in grid cells and in physical mm^3 (fractions of the bin), and the count."""

    su: float
    su_mm3: float
    boxes: int


@dataclass(frozen=True)
class BoxPose:
    """A box for a recording: centre [m], half sizes [m], rotation (3x3 row-major, flat 9), label."""

    centre: np.ndarray
    half: np.ndarray
    rotation: np.ndarray
    label: str = ""


@dataclass(frozen=True)
class ArmState:
    """The arm for a recording: cell clock [s], joint centres from the base to the cup [n, 3] and the TCP [3] in
    metres, and the box the cup holds (None when it holds none)."""

    time: float
    joints: np.ndarray
    tcp: np.ndarray
    held: BoxPose | None


@runtime_checkable
class Cell(Protocol):
    """A packing cell. `reset` starts an episode with a known box sequence; then per box: `present` (the next
    arrival, or arrival `slot` under buffer control), `pick`, `observe`, `execute`. `clear_view` moves the arm out
    of the camera's view while the box still waits at the station (buffer control senses before the pick).
    `packed` is what rests in the bin now. `true_heightmap` is the exact map where the cell can know it (the twin),
    else None. For a recording: `arm`, `contents`, `bin_box` (None / [] where the cell cannot say), and
    `on_motion`, a callable the cell calls at its control rate while the arm moves (None: no calls)."""

    box_set: BoxSet  # the physical catalogue (SKU sizes in mm, masses)
    on_motion: Callable[[], None] | None

    def reset(self, episode: int, sequence: list[int], seed: int) -> None: ...

    def present(self, slot: int | None = None) -> Sku: ...

    def clear_view(self) -> Outcome | None: ...

    def pick(self) -> PlacementResult | None: ...

    def observe(self) -> Frame: ...

    def execute(self, action: tuple[int, int, int], support_cells: int) -> Placement: ...

    def packed(self) -> Packed: ...

    def true_heightmap(self) -> np.ndarray | None: ...

    def arm(self) -> ArmState | None: ...

    def contents(self) -> list[BoxPose]: ...

    def bin_box(self) -> tuple[np.ndarray, np.ndarray] | None: ...

    def close(self) -> None: ...


class TwinCell:
    """The twin (twin.task.PackingTwin) as a Cell: MuJoCo physics, the rendered D435i with its depth noise.
    rgb: also render the colour stream with every frame (for a recording); profile: twin.profile.CellProfile or
    its name (default ideal), how imperfect the cell is; motion: twin.motion.MotionSpec of the pick-and-place
    (default: its defaults)."""

    def __init__(self, box_set: BoxSet, calibration, noise, max_boxes: int, rgb: bool = False, profile=None,
                 motion=None):
        from twin.profile import load_profile

        self.box_set, self.calibration, self.noise, self.max_boxes = box_set, calibration, noise, int(max_boxes)
        self.profile = load_profile(profile)
        self.motion = motion
        self.rgb = bool(rgb)
        self.twin = None
        self._cam = self._rgb_cam = None
        self._on_motion = None

    @property
    def on_motion(self) -> Callable[[], None] | None:
        return self._on_motion

    @on_motion.setter
    def on_motion(self, fn: Callable[[], None] | None) -> None:
        self._on_motion = fn
        if self.twin is not None:
            self.twin.exec.on_step = None if fn is None else (lambda _d: fn())  # every physics step (2 ms)

    def reset(self, episode: int, sequence: list[int], seed: int) -> None:
        from twin.camera import CameraRenderer
        from twin.episode import episode_seeds
        from twin.task import PackingTwin

        self.close()
        twin_seed, noise_seed = episode_seeds(seed, episode)
        self.twin = tw = PackingTwin(self.box_set, seed=twin_seed, max_boxes=self.max_boxes, sequence=sequence,
                                     profile=self.profile, motion=self.motion)
        self._noise_rng = np.random.default_rng(noise_seed)
        self._cam = CameraRenderer(tw.m, tw.h.camera)
        self._exact = None  # (physics state, exact depth) of the last render: frames of a still scene share it
        self._rgb_cam = CameraRenderer(tw.m, tw.h.camera + "_rgb") if self.rgb else None
        b, chain = int(tw.h.cup_body), []  # body ids from the robot base to the suction cup
        while b:
            chain.append(b)
            b = int(tw.m.body_parentid[b])
        self._chain = chain[::-1]
        self.on_motion = self._on_motion

    def present(self, slot: int | None = None) -> Sku:
        tw = self.twin
        if slot is None:
            return tw.sku(tw.present_next())
        tw.current = tw.task.present_box(tw.m, tw.d, tw.rng, slot=slot)
        return tw.sku(tw.current)

    def clear_view(self) -> Outcome | None:
        tw = self.twin
        p_now, yaw_now = tw.exec.tcp_target_now()
        site = tw.d.site_xpos[tw.h.pick_site]  # over the pick station, at the current height
        if tw.exec.move((site[0], site[1], p_now[2]), yaw_now, tw.motion.tool_speed) == "ik_failed":
            return Outcome.IK_FAILED
        return None

    def pick(self) -> PlacementResult | None:
        return self.twin.pick()

    def observe(self) -> Frame:
        from twin.noise import apply_noise

        data = self.twin.d
        key = (float(data.time), data.qpos.tobytes())
        if self._exact is None or self._exact[0] != key:  # the scene moved since the last render
            self._exact = (key, self._cam.depth(data))
        depth = apply_noise(self._exact[1], self._cam.intrinsics, self.noise, self._noise_rng)
        rgb = self._rgb_cam.rgb(data) if self._rgb_cam is not None else None
        return Frame(depth, float(data.time), self.calibration, rgb)

    def execute(self, action, support_cells: int) -> Placement:
        from twin.episode import resting_inside

        res = self.twin.place(tuple(int(v) for v in action), support_cells=support_cells)
        return Placement(res, res.slot in resting_inside(self.twin, self.twin.tolerance))

    def packed(self) -> Packed:
        from twin.episode import executed_su

        return Packed(*executed_su(self.twin))

    def true_heightmap(self) -> np.ndarray:
        return self.twin.true_heightmap()

    def _box(self, slot: int, label: str = "") -> BoxPose:
        tw = self.twin
        g = tw.h.box_geom[slot]
        return BoxPose(tw.d.geom_xpos[g].copy(), tw.m.geom_size[g].copy(), tw.d.geom_xmat[g].copy(), label)

    def arm(self) -> ArmState:
        tw = self.twin
        held = tw.suction.held
        return ArmState(float(tw.d.time), np.array([tw.d.xpos[b] for b in self._chain]), tw.d.site_xpos[tw.h.tcp].copy(),
                        None if held is None else self._box(held))

    def contents(self) -> list[BoxPose]:
        return [self._box(s, self.twin.sku(s).sku) for s in self.twin.placed]

    def bin_box(self) -> tuple[np.ndarray, np.ndarray]:
        W, L, H = self.box_set.bin_size
        c = self.twin.c
        half = np.array([W * c / 2, L * c / 2, H * c / 2])
        return self.twin.bin_origin + half, half

    def close(self) -> None:
        for cam in (self._cam, self._rgb_cam):
            if cam is not None:
                cam.close()
        self._cam = self._rgb_cam = None


class ReplayError(ValueError):
    """A run's files that cannot be replayed; the message names the file and what was expected."""


class CellEnd(Exception):
    """The cell cannot go on with the episode (a recording that ends there, an operator's stop): `end` names why,
    as an episode end does (eval.episodes), and `detail` says more."""

    def __init__(self, end: str, detail: str = ""):
        super().__init__(f"{end}: {detail}" if detail else end)
        self.end, self.detail = end, detail


class ReplayCell:
    """A finished main-job run replayed without physics: its recorded depth frames (the rerun file, 16-bit mm as the
    D435i streams them) and its outcomes (the --json file), for one policy. A loop that decides as the run did gets
    the run's frames and outcomes back; `execute` checks that the decision is the recorded one. `packed` adds up
    the boxes whose recorded outcome left them resting inside (a later push that moved one out is not seen)."""

    def __init__(self, json_path: str, rrd_path: str, policy: str, box_set: BoxSet, calibration):
        import json

        import rerun as rr

        try:
            doc = json.loads(open(json_path).read())
            eps = doc["episodes_detail"][policy]
        except (OSError, ValueError, KeyError) as e:
            raise ReplayError(f"{json_path}: not an eval.real_sim --json file with policy {policy!r} ({type(e).__name__}: {e})") from None
        self.box_set, self.calibration, self.doc = box_set, calibration, doc
        self.episodes = {int(ep["episode"]): ep for ep in eps}
        try:
            reader = rr.chunk.RrdReader(str(rrd_path))
            store = reader.store(store=reader.recordings()[0])
        except Exception as e:  # noqa: BLE001  (rerun raises its own types for unreadable files)
            raise ReplayError(f"{rrd_path}: not a readable rerun recording ({type(e).__name__})") from None
        frames: dict[int, tuple[int, np.ndarray]] = {}
        for c in store.stream().to_chunks():
            if str(c.entity_path) != f"/{policy}/camera/depth":
                continue
            rb = c.to_record_batch()
            fmt = rb.column("DepthImage:format").to_pylist()
            buf = rb.column("DepthImage:buffer").to_pylist()
            for step, ep, f, b in zip(rb.column("step").to_pylist(), rb.column("episode").to_pylist(), fmt, buf):
                f = f[0]
                h, w = int(f["height"]), int(f["width"])
                mm = np.frombuffer(bytes(b[0]), dtype=np.uint16).reshape(h, w)
                frames[int(step)] = (int(ep), mm.astype(np.float32) / 1000.0)
        if not frames:
            raise ReplayError(f"{rrd_path}: no /{policy}/camera/depth frames; record the run with --rrd")
        self._by_episode: dict[int, list[np.ndarray]] = {}  # each episode's frames in step order
        for k in sorted(frames):
            ep, d = frames[k]
            self._by_episode.setdefault(ep, []).append(d)
        self._skus = {s.sku: s for s in box_set.skus}

    def reset(self, episode: int, sequence: list[int], seed: int) -> None:
        if episode not in self.episodes or episode not in self._by_episode:
            raise ReplayError(f"episode {episode} is not in the recorded run (episodes {sorted(self.episodes)})")
        if seed != self.doc.get("seed"):
            raise ReplayError(f"seed {seed}: the run was made with --seed {self.doc.get('seed')}")
        self.ep, self.k, self.sequence = self.episodes[episode], 0, sequence
        self.frames = self._by_episode[episode]
        self.clock = 0.0
        self._packed = Packed(0.0, 0.0, 0)

    on_motion = None  # no arm moves in a replay

    def _step(self) -> dict:
        steps = self.ep["steps"]
        if self.k >= len(steps):
            raise CellEnd(self.ep["end"], f"the recorded run ended after {len(steps)} boxes ({self.ep.get('end_detail', '')})")
        return steps[self.k]

    def present(self, slot: int | None = None) -> Sku:
        sku = self._skus[self._step()["sku"]]
        want = self.box_set.skus[self.sequence[self.k if slot is None else int(slot)]]
        if sku != want:
            raise ReplayError(f"box {self.k}: the run had {sku.sku}, this sequence {want.sku}")
        return sku

    def clear_view(self) -> Outcome | None:
        return None

    def pick(self) -> PlacementResult | None:
        st = self._step()
        if st["action"] is None and st["outcome"] in ("no_seal", "dropped", "ik_failed"):
            return PlacementResult(Outcome(st["outcome"]), self.k, (-1, -1, -1), detail=st.get("detail", ""))
        return None

    def observe(self) -> Frame:
        if self.k >= len(self.frames):  # the recorder keeps the frames that a placement followed
            if self.k >= len(self.ep["steps"]):
                self._step()  # the recording's end (CellEnd)
            raise ReplayError(f"episode {self.ep['episode']}: no recorded frame for box {self.k} (the run ended there: "
                              f"{self.ep['end']})")
        self.clock += 1.0
        return Frame(self.frames[self.k], self.clock, self.calibration)

    def execute(self, action, support_cells: int) -> Placement:
        st = self._step()
        if tuple(int(v) for v in action) != tuple(st["action"]):
            raise ReplayError(f"box {self.k}: the loop placed at {tuple(action)}, the run at {tuple(st['action'])}; a replay "
                              f"follows the recorded decisions only")
        self.k += 1
        o = Outcome(st["outcome"])
        res = PlacementResult(o, self.k - 1, tuple(st["action"]), st["pos_err_mm"], st["z_err_mm"], st["yaw_err_deg"],
                              st["tilt_deg"], detail=st.get("detail", ""))
        inside = o in (Outcome.PLACED, Outcome.OFF_TARGET, Outcome.DISTURBED)
        if inside:
            W, L, H = self.box_set.bin_size
            sku, p = self._skus[st["sku"]], self._packed
            self._packed = Packed(p.su + float(np.prod(sku.cells)) / (W * L * H),
                                  p.su_mm3 + float(np.prod(sku.size_mm)) / (W * L * H * self.box_set.cell_mm ** 3), p.boxes + 1)
        return Placement(res, inside)

    def packed(self) -> Packed:
        return self._packed

    def true_heightmap(self) -> None:
        return None

    def arm(self) -> None:
        return None

    def contents(self) -> list[BoxPose]:
        return []

    def bin_box(self) -> None:
        return None

    def close(self) -> None:
        pass
