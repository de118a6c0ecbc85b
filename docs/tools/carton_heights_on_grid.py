"""Do carton heights alone explain the twin's loss under the `cartons` imperfection? A diagnostic on the grid.

    python docs/tools/carton_heights_on_grid.py [--policy heuristic h2rl ppo] [--episodes 30] [--rules literal]

Plays the main job's episodes (same box sequences, same policies as `python -m eval.real_sim`) on the grid twice:
with exact catalogue heights, and with each carton's height drawn as the cell profile `real` draws it (catalogue
height + size tolerance + bulge, twin.profile) and stacked to the millimetre; the map the policy sees is then the
level of each cell's top under the twin's perception rule (twin.heightmap.CellRule: a surface reads as its level up
to 7.5 mm under and 2.5 mm over it). Outer sizes in x and y, physics and perception noise are left out: what is left
is what the height spread does to the maps the packer plans on. Prints SU per policy under both and the difference.
"""
from __future__ import annotations

import sys

import numpy as np
import torch


def play(policy, batch, box_set, rules, episode: int, seed: int, max_boxes: int, profile=None, cell_rule=None) -> tuple[float, int]:
    """(SU %, boxes placed) of one episode; with `profile`, carton heights drawn from its `cartons` group."""
    from agents.grid import feasibility_mask

    W, L, H = box_set.bin_size
    rng = np.random.default_rng([seed, episode, 7])
    mm = np.zeros((W, L))  # top of each cell over the floor [mm] (profile runs)
    hm = torch.zeros(W, L, dtype=torch.long)
    volume = placed = 0
    for k in range(max_boxes):
        cells, sku = batch.stream.boxes(torch.tensor([episode]), torch.tensor([k]))
        mask = feasibility_mask(hm[None], cells, H, rules)
        if not bool(mask.any()):
            break
        batch.heightmap[0], batch.box[0], batch.mask = hm, cells[0], mask
        r, x, y = (int(v) for v in policy(batch)[0])
        if not bool(mask[0, r, x, y]):
            break
        w, l, d = (int(v) for v in cells[0])
        wp, lp = (l, w) if r == 1 else (w, l)
        z = int(hm[x:x + wp, y:y + lp].max())
        volume += w * l * d
        placed += 1
        if profile is None:
            hm[x:x + wp, y:y + lp] = z + d
        else:
            height = profile.draw_box(box_set.skus[int(sku[0])].size_mm, 100.0, rng)[0][2]
            mm[x:x + wp, y:y + lp] = mm[x:x + wp, y:y + lp].max() + height
            hm = torch.as_tensor(cell_rule.levels(mm / 1000.0))
    return 100.0 * volume / (W * L * H), placed


def main(argv=None) -> int:
    from agents.cli import Parser
    from agents.engine import PackingBatch
    from eval import real_sim
    from eval.episodes import RealSimError, build_policy, make_setup
    from twin.heightmap import CellRule
    from twin.profile import load_profile

    p = Parser(prog="python docs/tools/carton_heights_on_grid.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", nargs="+", default=["heuristic", "h2rl", "ppo"])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--rules", default="literal")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    try:
        args = real_sim.build_parser().parse_args(["--policy", *a.policy, "--episodes", str(a.episodes), "--rules", a.rules,
                                                   "--seed", str(a.seed), "--workers", "1"])
        setup = make_setup(args)
    except RealSimError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    box_set, rules = setup.grid_set, setup.ruleset.rules
    profile = load_profile("real").only("cartons")
    cell_rule = CellRule.from_box_set(box_set)
    batch = PackingBatch(box_set, 1, seed=setup.seed, rules=rules)
    cache: dict = {}
    print(f"{box_set.name}, rules {setup.ruleset.name}, {a.episodes} episodes of seed {setup.seed}, volume SU %; "
          f"cartons: {profile.cartons}")
    for name in a.policy:
        res = {}
        for drawn in (None, profile):
            su, n = zip(*(play(build_policy(name, setup, e, None, "cpu", cache), batch, box_set, rules, e, setup.seed,
                                setup.max_boxes, drawn, cell_rule) for e in range(a.episodes)))
            res[drawn is not None] = (float(np.mean(su)), float(np.mean(n)))
        (s0, n0), (s1, n1) = res[False], res[True]
        print(f"{name:<12} exact heights {s0:6.2f} ({n0:.1f} boxes)   drawn heights {s1:6.2f} ({n1:.1f} boxes)   "
              f"difference {s0 - s1:+.2f} points")
    return 0


if __name__ == "__main__":
    sys.exit(main())
