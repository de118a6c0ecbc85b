"""The seam between an episode loop and the world it packs in: a `Cell`.

An episode loop (twin.envs.PlacementEnv) talks to a cell only through this interface, so the same loop runs on
the twin (`TwinCell`), on the frames and outcomes of a finished run (`ReplayCell`), or on a real UR5e + D435i cell
that implements the same five calls (docs/twin-envs.md, "A real cell").

Units and frames (CONVENTIONS.md): depth in metres along the optical axis, 0 = no return; a placement (r, x, y) in
grid cells of the bin frame; `support_cells` the perceived height, in cells, that the box's bottom goes down to.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from agents.boxes import BoxSet, Sku
from twin.outcome import Outcome, PlacementResult


@dataclass(frozen=True)
class Frame:
    """One depth frame: float32 [h, w] in metres (0 = no return), the cell clock [s] when it was taken, and the
    calibration (twin.perception.Calibration) to read it with."""

    depth: np.ndarray
    time: float
    calibration: object


@dataclass(frozen=True)
class Placement:
    """What executing a placement did: the outcome record, and whether the box now rests inside the bin (what
    counts towards SU; a real cell judges it from its own sensing, the twin from the true pose)."""

    result: PlacementResult
    resting_inside: bool


@runtime_checkable
class Cell(Protocol):
    """A packing cell. `reset` starts an episode with a known box sequence; then per box: `present`, `pick`,
    `observe`, `execute`. `true_heightmap` is the exact map where the cell can know it (the twin), else None."""

    box_set: BoxSet  # the physical catalogue (SKU sizes in mm, masses)

    def reset(self, episode: int, sequence: list[int], seed: int) -> None: ...

    def present(self) -> Sku: ...

    def pick(self) -> PlacementResult | None: ...

    def observe(self) -> Frame: ...

    def execute(self, action: tuple[int, int, int], support_cells: int) -> Placement: ...

    def true_heightmap(self) -> np.ndarray | None: ...

    def close(self) -> None: ...


class TwinCell:
    """The twin (twin.task.PackingTwin) as a Cell: MuJoCo physics, the rendered D435i with its depth noise."""

    def __init__(self, box_set: BoxSet, calibration, noise, max_boxes: int):
        self.box_set, self.calibration, self.noise, self.max_boxes = box_set, calibration, noise, int(max_boxes)
        self.twin = None
        self._cam = None

    def reset(self, episode: int, sequence: list[int], seed: int) -> None:
        from twin.camera import CameraRenderer
        from twin.episode import episode_seeds
        from twin.task import PackingTwin

        self.close()
        twin_seed, noise_seed = episode_seeds(seed, episode)
        self.twin = PackingTwin(self.box_set, seed=twin_seed, max_boxes=self.max_boxes, sequence=sequence)
        self._noise_rng = np.random.default_rng(noise_seed)
        self._cam = CameraRenderer(self.twin.m, self.twin.h.camera)

    def present(self) -> Sku:
        return self.twin.sku(self.twin.present_next())

    def pick(self) -> PlacementResult | None:
        return self.twin.pick()

    def observe(self) -> Frame:
        from twin.noise import apply_noise

        d = self._cam.depth(self.twin.d)
        return Frame(apply_noise(d, self._cam.intrinsics, self.noise, self._noise_rng), float(self.twin.d.time), self.calibration)

    def execute(self, action, support_cells: int) -> Placement:
        from twin.episode import resting_inside

        res = self.twin.place(tuple(int(v) for v in action), support_cells=support_cells)
        return Placement(res, res.slot in resting_inside(self.twin, self.twin.tolerance))

    def true_heightmap(self) -> np.ndarray:
        return self.twin.true_heightmap()

    def close(self) -> None:
        if self._cam is not None:
            self._cam.close()
            self._cam = None


class ReplayError(ValueError):
    """A run's files that cannot be replayed; the message names the file and what was expected."""


class ReplayCell:
    """A finished main-job run replayed without physics: its recorded depth frames (the rerun file, 16-bit mm as the
    D435i streams them) and its outcomes (the --json file), for one policy. A loop that decides as the run did gets
    the run's frames and outcomes back; `execute` checks that the decision is the recorded one."""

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

    def _step(self) -> dict:
        steps = self.ep["steps"]
        if self.k >= len(steps):
            raise ReplayError(f"episode {self.ep['episode']}: the run placed {len(steps)} boxes; the loop asked for more")
        return steps[self.k]

    def present(self) -> Sku:
        sku = self._skus[self._step()["sku"]]
        if sku != self.box_set.skus[self.sequence[self.k]]:
            raise ReplayError(f"box {self.k}: the run had {sku.sku}, this sequence {self.box_set.skus[self.sequence[self.k]].sku}")
        return sku

    def pick(self) -> PlacementResult | None:
        st = self._step()
        if st["action"] is None and st["outcome"] in ("no_seal", "dropped", "ik_failed"):
            return PlacementResult(Outcome(st["outcome"]), self.k, (-1, -1, -1), detail=st.get("detail", ""))
        return None

    def observe(self) -> Frame:
        if self.k >= len(self.frames):  # the recorder keeps the frames that a placement followed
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
        return Placement(res, o in (Outcome.PLACED, Outcome.OFF_TARGET, Outcome.DISTURBED))

    def true_heightmap(self) -> None:
        return None

    def close(self) -> None:
        pass
