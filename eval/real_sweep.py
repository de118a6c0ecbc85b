"""Robustness sweep of eval.real_sim: executed SU against depth-noise level or calibration error, per policy.

    python -m eval.real_sim --sweep noise        [--episodes 2] [--policy h2rl heuristic] [--out-dir runs/real_sweep]
    python -m eval.real_sim --sweep calibration  [--noise default] ...

noise: the D435i presets none, default, high (twin.noise), perception with the --calibration file.
calibration: perception is handed the --calibration file's T_bin_cam off by a known amount
(calibration.sensitivity.perturb: camera shifted along the bin's x by 5 / 10 mm, tilted 1 / 2 deg), the
camera itself stays where it is. Every point runs the same seeded episodes for every policy.
Writes <out-dir>/real_sweep_<kind>.json (or --json) and real_sweep_<kind>.png; prints the table.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from eval.parallel import job_stream
from agents.atomic import atomic_json
from agents.policy import LEARNED_POLICIES
from eval.episodes import (RealSimError, episode_job, git_commit, grid_reference, make_setup, resolve_policies, worker_env,
                           summarise)

KINDS = ("noise", "calibration")
NOISE_POINTS = ("none", "default", "high")
CALIBRATION_POINTS = (("none", 0.0), ("shift_x", 5.0), ("shift_x", 10.0), ("tilt", 1.0), ("tilt", 2.0))
UNITS = {"none": "", "shift_x": "mm", "shift_z": "mm", "tilt": "deg", "yaw": "deg"}


def points(kind: str) -> list[tuple[str, float]]:
    """(label kind, amount) of each sweep point; noise points carry the preset name and amount 0."""
    if kind == "noise":
        return [(n, 0.0) for n in NOISE_POINTS]
    if kind == "calibration":
        return list(CALIBRATION_POINTS)
    raise RealSimError(f"--sweep: unknown sweep {kind!r}; choose one of {', '.join(KINDS)}")


def label(kind: str, p: tuple[str, float]) -> str:
    if kind == "noise":
        return p[0]
    return "exact" if p[0] == "none" else f"{p[0]} {p[1]:g} {UNITS[p[0]]}"


def sweep(args) -> dict:
    from tqdm import tqdm

    from calibration.sensitivity import perturb
    from twin.noise import load_noise

    kind = args.sweep
    pts = points(kind)
    setup = make_setup(args)
    cache: dict = {}
    doc = {"command": "python -m eval.real_sim " + " ".join(getattr(args, "argv", []) or []), "git_commit": git_commit(), "sweep": kind,
           "boxes": setup.grid_set.name, "rules": setup.ruleset.name, "seed": setup.seed, "episodes": args.episodes,
           "noise": setup.noise_name, "calibration": setup.calibration.path, "max_boxes": setup.max_boxes,
           "policies": {}, "rows": []}
    names = resolve_policies(args, setup, cache, doc)
    doc["workers"] = args.workers
    doc["track_bin"] = setup.track_bin
    doc["frames"], doc["opening"] = setup.frames, setup.opening
    t0 = time.perf_counter()
    jobs, cells = [], []
    for p in pts:
        if kind == "noise":
            s = replace(setup, noise=load_noise(p[0]), noise_name=p[0])
        else:  # perception (and the rim tracker, with --track-bin) starts from the perturbed T_bin_cam
            T = setup.calibration.T_bin_cam if p[0] == "none" else perturb(setup.calibration.T_bin_cam, p[0], p[1])
            s = replace(setup, calibration=replace(setup.calibration, T_bin_cam=T))
        for n in names:
            cells.append((p, n))
            ck = args.checkpoint if n in LEARNED_POLICIES else None
            jobs += [(s, n, e, ck, args.device, False) for e in range(args.episodes)]
    with tqdm(total=len(jobs), desc=f"sweep {kind}", unit="ep", file=sys.stderr, disable=args.quiet or None) as bar:
        stream = job_stream(episode_job, jobs, args.workers, getattr(args, "ray_address", None), env=worker_env())
        for p, n in cells:
            res = []
            for _ in range(args.episodes):
                res.append(next(stream)[0])
                bar.update(1)
            sm = summarise(res)
            doc["rows"].append({"point": label(kind, p), "kind": p[0], "amount": p[1], "policy": n,
                                **{k: sm[k] for k in ("exec_su", "planned_su", "gap", "success_rate", "boxes",
                                                      "hm_within1", "median_pos_err_mm", "outcomes", "ends",
                                                      "bin_corrected_episodes")}})
    # the same policies on the grid alone (exact heightmaps): what perception noise and calibration error cost
    doc["grid"] = {n: grid_reference(n, setup, args, cache) for n in names}
    doc["wall_s"] = round(time.perf_counter() - t0, 1)
    return doc


def format_table(doc: dict) -> str:
    head = (f"{'point':<16} {'policy':<16} {'exec SU %':>9} {'planned SU %':>12} {'gap pts':>7} {'placed %':>8} {'boxes':>6} "
            f"{'hm +-1 %':>8} {'bin fits':>8}")
    lines = [head, "-" * len(head)]
    for r in doc["rows"]:
        fits = r.get("bin_corrected_episodes")
        lines.append(f"{r['point']:<16} {r['policy']:<16} {r['exec_su']:9.2f} {r['planned_su']:12.2f} {r['gap']:7.2f} "
                     f"{r['success_rate']:8.1f} {r['boxes']:6.2f} {r['hm_within1']:8.1f} "
                     f"{'-' if fits is None or not doc.get('track_bin') else fits:>8}")
    for n, g in doc.get("grid", {}).items():
        lines.append(f"{n}: on the grid alone (exact heightmaps, same episodes) SU {g['grid_su']:.2f} %")
    for n, s in doc["policies"].items():
        if "error" in s:
            lines.append(f"{n}: unavailable: {s['error']}")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(r["point"] for r in doc["rows"]))
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    for n in dict.fromkeys(r["policy"] for r in doc["rows"]):
        rows = {r["point"]: r for r in doc["rows"] if r["policy"] == n}
        xs = np.arange(len(labels))
        line, = ax.plot(xs, [rows[l]["exec_su"] for l in labels], "o-", label=f"{n}: executed")
        ax.plot(xs, [rows[l]["planned_su"] for l in labels], "s--", color=line.get_color(), alpha=0.6, label=f"{n}: planned")
        if n in doc.get("grid", {}):
            ax.axhline(doc["grid"][n]["grid_su"], color=line.get_color(), ls=":", lw=1, label=f"{n}: grid alone")
    ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
    ax.set_xlabel("depth noise preset" if doc["sweep"] == "noise" else "error in T_bin_cam handed to perception")
    ax.set_ylabel("SU [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"eval.real_sim sweep {doc['sweep']} ({doc['boxes']}, rules {doc['rules']}, {doc['episodes']} ep/point)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


def main_from_args(args) -> int:
    """Entry from eval.real_sim.main (args parsed there); raises RealSimError on bad input."""
    points(args.sweep)  # validate before any work
    doc = sweep(args)
    out = Path(args.out_dir)
    js = Path(args.json) if args.json else out / f"real_sweep_{args.sweep}.json"
    png = out / f"real_sweep_{args.sweep}.png"
    atomic_json(doc, js)
    if doc["rows"]:
        plot(doc, png)
    print(f"eval.real_sim --sweep {args.sweep}: {doc['boxes']}, rules {doc['rules']}, seed {doc['seed']}, "
          f"{doc['episodes']} episode(s) per point and policy, {doc['wall_s']} s")
    print(format_table(doc))
    print(f"wrote {js}" + (f" and {png}" if doc["rows"] else ""))
    return 0
