"""The cartons of one main-job episode as the twin's cell profile makes them: catalogue size against drawn size.

    python docs/tools/episode_cartons.py [--episode 0] [--boxes 8] [main-job flags: --profile real:cartons --seed 0 ...]

Builds the twin cell of `python -m eval.real_sim` with the same flags, resets it to the episode (the same box
sequence and profile draws as the main job's episode) and prints, per arriving box, the SKU, its catalogue outer size
and the outer size drawn for it (twin.profile: size tolerance and bulge), in mm. Nothing is simulated.
"""
from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> int:
    from agents.cli import Parser

    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--episode", type=int, default=0, help="episode index under --seed (default 0)")
    ap.add_argument("--boxes", type=int, default=8, help="how many arrivals to print (default 8)")
    own, rest = ap.parse_known_args(argv)
    if own.episode < 0 or own.boxes < 1:
        print("episode_cartons: --episode must be >= 0 and --boxes >= 1", file=sys.stderr)
        return 2

    from eval import real_sim
    from eval.episodes import RealSimError, episode_sequence, make_setup
    from twin.cell import TwinCell

    try:
        setup = make_setup(real_sim.build_parser().parse_args([*rest, "--rrd", "none", "--episodes", str(own.episode + 1)]))
    except RealSimError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cell = TwinCell(setup.twin_set, setup.calibration, setup.noise, setup.max_boxes, profile=setup.profile)
    cell.reset(own.episode, episode_sequence(setup, own.episode), setup.seed)
    print(f"episode {own.episode}, seed {setup.seed}, profile {setup.profile.name}: outer size [mm] catalogue -> drawn")
    for k, box in enumerate(cell.twin.task.boxes[:own.boxes]):
        if box.sku is None:
            break
        drawn = [2000.0 * h for h in box.half_size]
        print(f"{k:3d} {box.sku.sku:<10} " + " x ".join(f"{v:.1f}" for v in box.sku.size_mm) + "  ->  "
              + " x ".join(f"{v:.1f}" for v in drawn))
    cell.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
