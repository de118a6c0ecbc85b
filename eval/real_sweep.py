"""Robustness sweep of eval.real_sim: executed SU against depth-noise level, calibration error or each imperfection
of a cell profile, per policy.

    python -m eval.real_sim --sweep noise        [--episodes 2] [--policy h2rl heuristic] [--out-dir runs/real_sweep]
    python -m eval.real_sim --sweep calibration  [--noise default] ...
    python -m eval.real_sim --sweep profile      [--profile real] ...   (the ablation: ideal, each group alone, all)

noise: the D435i presets none, default, high (twin.noise), perception with the --calibration file.
calibration: perception is handed the --calibration file's T_bin_cam off by a known amount
(calibration.sensitivity.perturb: camera shifted along the bin's x by 5 / 10 mm, tilted 1 / 2 deg), the
camera itself stays where it is. profile: the twin under `ideal`, under each group of --profile alone
(twin.profile.GROUPS; --profile ideal ablates `real`) and under all of them; each row also carries the grid-to-execution
loss (the same policy on the grid alone minus executed SU, per episode) with a 95 % bootstrap interval over episodes.
Every point runs the same seeded episodes for every policy.
Writes <out-dir>/real_sweep_<kind>.json (or --json) after every finished cell, and real_sweep_<kind>.png; prints the
table. --resume continues a killed sweep from that JSON (same settings), skipping the finished cells.
"""
from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from eval.parallel import job_stream
from agents.atomic import atomic_json
from agents.cli import progress
from agents.policy import LEARNED_POLICIES
from agents.provenance import platform_info
from eval.episodes import (RealSimError, episode_job, git_commit, grid_reference, make_setup, read_resume, resolve_policies,
                           summarise, worker_env)

KINDS = ("noise", "calibration", "profile")
NOISE_POINTS = ("none", "default", "high")
CALIBRATION_POINTS = (("none", 0.0), ("shift_x", 5.0), ("shift_x", 10.0), ("tilt", 1.0), ("tilt", 2.0))
UNITS = {"none": "", "shift_x": "mm", "shift_z": "mm", "tilt": "deg", "yaw": "deg"}


def points(kind: str) -> list[tuple[str, float]]:
    """(label kind, amount) of each sweep point; noise points carry the preset name and amount 0."""
    if kind == "noise":
        return [(n, 0.0) for n in NOISE_POINTS]
    if kind == "calibration":
        return list(CALIBRATION_POINTS)
    if kind == "profile":
        from twin.profile import GROUPS

        return [("ideal", 0.0), ("all", 0.0)] + [(g, 0.0) for g in GROUPS]
    raise RealSimError(f"--sweep: unknown sweep {kind!r}; choose one of {', '.join(KINDS)}")


def label(kind: str, p: tuple[str, float]) -> str:
    if kind in ("noise", "profile"):
        return p[0]
    return "exact" if p[0] == "none" else f"{p[0]} {p[1]:g} {UNITS[p[0]]}"


SWEEP_RESUME_KEYS = ("sweep", "boxes", "rules", "seed", "episodes", "noise", "calibration", "max_boxes", "track_bin", "frames",
                     "opening", "profile", "anchor_mm", "region_mm", "motion")


def point_setup(kind: str, p: tuple[str, float], setup):
    """The run's setup at sweep point p."""
    from calibration.sensitivity import perturb
    from twin.noise import load_noise
    from twin.profile import load_profile

    if kind == "noise":
        return replace(setup, noise=load_noise(p[0]), noise_name=p[0])
    if kind == "profile":  # the groups of --profile (or of `real` when --profile is ideal) one at a time, then all
        base = setup.profile if not setup.profile.is_ideal() else load_profile("real")
        prof = load_profile("ideal") if p[0] == "ideal" else base if p[0] == "all" else base.only(p[0])
        return replace(setup, profile=prof)
    # perception (and the rim tracker, with --track-bin) starts from the perturbed T_bin_cam
    T = setup.calibration.T_bin_cam if p[0] == "none" else perturb(setup.calibration.T_bin_cam, p[0], p[1])
    return replace(setup, calibration=replace(setup.calibration, T_bin_cam=T))


def finished(path: Path, doc: dict) -> tuple[list[dict], float]:
    """Rows of a killed sweep's JSON written with the same settings (--resume), and the wall time [s] they took."""
    old = read_resume(path, doc, SWEEP_RESUME_KEYS, {"anchor_mm": 0.0, "region_mm": 0.0, "motion": {}}) or {}
    return list(old.get("rows", [])), float(old.get("wall_s", 0.0))


def add_loss(doc: dict) -> None:
    """Each row's grid-to-execution loss: the policy's grid SU minus its executed SU, per episode, mean and 95 %
    bootstrap interval over the episodes (agents.stats.seed_interval over one list). Rows that carry a loss keep it."""
    from agents.stats import seed_interval

    for r in doc["rows"]:
        g = doc.get("grid", {}).get(r["policy"], {}).get("grid_su_episodes")
        ex = r.get("exec_su_episodes")
        if "loss" in r or not g or not ex or len(g) != len(ex):
            continue
        iv = seed_interval([np.asarray(g) - np.asarray(ex)])
        r["loss"], r["loss_ci"] = round(iv.value, 4), [round(iv.low, 4), round(iv.high, 4)]


def sweep(args, out_json: Path | None = None) -> dict:
    from tqdm import tqdm

    kind = args.sweep
    pts = points(kind)
    setup = make_setup(args)
    cache: dict = {}
    doc = {"command": "python -m eval.real_sim " + " ".join(getattr(args, "argv", []) or []), "git_commit": git_commit(),
           "platform": platform_info(), "sweep": kind,
           "boxes": setup.grid_set.name, "rules": setup.ruleset.name, "seed": setup.seed, "episodes": args.episodes,
           "noise": setup.noise_name, "calibration": setup.calibration.path, "max_boxes": setup.max_boxes,
           "profile": setup.profile.name, "policies": {}, "rows": []}
    names = resolve_policies(args, setup, cache, doc)
    doc["workers"] = args.workers
    doc["track_bin"] = setup.track_bin
    doc["frames"], doc["opening"], doc["anchor_mm"] = setup.frames, setup.opening, setup.anchor_mm
    doc["region_mm"] = setup.region_mm
    doc["motion"] = dict(setup.motion)
    rows, before_s = finished(out_json, doc) if args.resume and out_json else ([], 0.0)
    done = {(r["point"], r["policy"]): r for r in rows}
    t0 = time.perf_counter()
    wall_s = lambda: round(before_s + time.perf_counter() - t0, 1)  # noqa: E731  summed over the runs a resume joins
    # the same policies on the grid alone (exact heightmaps): what perception noise, calibration error and the
    # profile's imperfections cost; computed first, so a partial JSON carries each finished row's loss
    doc["grid"] = {n: grid_reference(n, setup, args, cache) for n in names}
    jobs, cells = [], []
    for p in pts:
        s = point_setup(kind, p, setup)
        for n in names:
            cells.append((p, n))
            if (label(kind, p), n) in done:
                continue
            ck = args.checkpoint if n in LEARNED_POLICIES else None
            jobs += [(s, n, e, ck, args.device, False) for e in range(args.episodes)]
    with tqdm(total=len(cells) * args.episodes, desc=f"sweep {kind}", unit="ep", **progress(args.quiet)) as bar:
        bar.update(len(done) * args.episodes)
        stream = job_stream(episode_job, jobs, args.workers, getattr(args, "ray_address", None), env=worker_env())
        for p, n in cells:
            if (label(kind, p), n) in done:
                doc["rows"].append(done[(label(kind, p), n)])
                continue
            res = []
            for _ in range(args.episodes):
                res.append(next(stream)[0])
                bar.update(1)
            sm = summarise(res)
            doc["rows"].append({"point": label(kind, p), "kind": p[0], "amount": p[1], "policy": n,
                                **{k: sm[k] for k in ("exec_su", "planned_su", "gap", "success_rate", "boxes",
                                                      "hm_within1", "median_pos_err_mm", "outcomes", "ends",
                                                      "bin_corrected_episodes")},
                                "exec_su_episodes": [round(100 * r.exec_su, 4) for r in res]})
            if out_json is not None:
                add_loss(doc)
                doc["wall_s"] = wall_s()
                atomic_json(doc, out_json)  # after every cell: a killed sweep keeps what it measured
    add_loss(doc)
    doc["wall_s"] = wall_s()
    return doc


def noise_shares(doc: dict) -> list[str]:
    """Per policy, each noise point's executed SU as a share of the same episodes' with default noise, with a 95 %
    paired bootstrap interval over the episodes (agents.stats.ratio_interval)."""
    from agents.stats import ratio_interval

    out = []
    for n in dict.fromkeys(r["policy"] for r in doc["rows"]):
        rows = {r["point"]: r for r in doc["rows"] if r["policy"] == n and r.get("exec_su_episodes")}
        if "default" not in rows or sum(rows["default"]["exec_su_episodes"]) <= 0:
            continue
        shares = [f"{p} {ratio_interval(r['exec_su_episodes'], rows['default']['exec_su_episodes']).fmt(digits=1)} %"
                  for p, r in rows.items() if p != "default" and len(r["exec_su_episodes"]) == len(rows["default"]["exec_su_episodes"])]
        if shares:
            out.append(f"{n}: executed SU as a share of default noise's on the same episodes [95 % CI]: " + ", ".join(shares))
    return out


def format_table(doc: dict) -> str:
    loss = any("loss" in r for r in doc["rows"])
    head = (f"{'point':<16} {'policy':<16} {'exec SU %':>9} {'planned SU %':>12} {'gap pts':>7} {'placed %':>8} {'boxes':>6} "
            f"{'hm +-1 %':>8} {'bin fits':>8}" + (f" {'loss pts [95 % CI]':>22}" if loss else ""))
    lines = [head, "-" * len(head)]
    for r in doc["rows"]:
        fits = r.get("bin_corrected_episodes")
        lines.append(f"{r['point']:<16} {r['policy']:<16} {r['exec_su']:9.2f} {r['planned_su']:12.2f} {r['gap']:7.2f} "
                     f"{r['success_rate']:8.1f} {r['boxes']:6.2f} {r['hm_within1']:8.1f} "
                     f"{'-' if fits is None or not doc.get('track_bin') else fits:>8}"
                     + (f" {r['loss']:6.2f} [{r['loss_ci'][0]:.2f}, {r['loss_ci'][1]:.2f}]" if "loss" in r else ""))
    for n, g in doc.get("grid", {}).items():
        lines.append(f"{n}: on the grid alone (exact heightmaps, same episodes) SU {g['grid_su']:.2f} %")
    if doc["sweep"] == "noise":
        lines += noise_shares(doc)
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
    ax.set_xlabel({"noise": "depth noise preset", "profile": f"imperfection of profile {doc.get('profile', 'real')} alone"}
                  .get(doc["sweep"], "error in T_bin_cam handed to perception"))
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
    out = Path(args.out_dir)
    js = Path(args.json) if args.json else out / f"real_sweep_{args.sweep}.json"
    doc = sweep(args, js)
    png = out / f"real_sweep_{args.sweep}.png"
    atomic_json(doc, js)
    if doc["rows"]:
        plot(doc, png)
    print(f"eval.real_sim --sweep {args.sweep}: {doc['boxes']}, rules {doc['rules']}, seed {doc['seed']}, "
          f"{doc['episodes']} episode(s) per point and policy, {doc['wall_s']} s")
    print(format_table(doc))
    print(f"wrote {js}" + (f" and {png}" if doc["rows"] else ""))
    return 0
