"""Calibration accuracy against the twin's truth over seeds: the issue-4 targets, measured.

    python -m eval.bench_calibration [--seeds 5] [--noise none default] [--ir-noise 0] [--json PATH]

Runs ``calibration.run`` (all four steps, default capture counts) once per seed and noise level and prints,
per noise level, the median and worst error of each estimate beside its target.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

TARGETS = {  # noise level -> (focal %, T mm, T deg, noise rel)
    "none": (0.5, 1.0, 0.1, None),
    "default": (0.5, 3.0, 0.3, 0.2),
}


def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from agents.cli import Parser
    from calibration.errors import CalibrationError
    from calibration.run import run

    ap = Parser(prog="python -m eval.bench_calibration", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--noise", nargs="+", default=["none", "default"])
    ap.add_argument("--ir-noise", type=float, default=0.0, help="IR image read noise [grey levels]")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds < 1:
        print("bench_calibration: --seeds must be >= 1", file=sys.stderr)
        return 2
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for noise in a.noise:
            rows[noise] = []
            for seed in range(a.seeds):
                try:
                    doc = run(Path(tmp) / f"{noise}_{seed}.json", noise, seed, 20, 5, 12, log=lambda *_: None,
                              ir_noise_dn=a.ir_noise)
                except CalibrationError as e:
                    print(f"bench_calibration: noise {noise} seed {seed}: {e}", file=sys.stderr)
                    return 2
                t = doc["residuals"]["vs_twin_truth"]
                rows[noise].append({
                    "focal_pct": 100 * max(abs(t["fx_rel"]), abs(t["fy_rel"])),
                    "T_bin_cam_mm": t["T_bin_cam_mm"], "T_bin_cam_deg": t["T_bin_cam_deg"],
                    "T_base_cam_mm": t["T_base_cam_mm"], "T_base_cam_deg": t["T_base_cam_deg"],
                    "handeye_vs_bin_mm": doc["residuals"]["T_base_cam"]["vs_T_base_bin_T_bin_cam_mm"],
                    "noise_worst_rel_pct": (100 * max(abs(v) for v in t["noise_rel"].values() if v is not None)
                                            if t.get("noise_rel") else None),
                })
    print(f"{'noise':<8} {'quantity':<20} {'median':>8} {'worst':>8} {'target':>8}")
    for noise, rs in rows.items():
        tgt = TARGETS.get(noise, (None,) * 4)
        goal = {"focal_pct": tgt[0], "T_bin_cam_mm": tgt[1], "T_bin_cam_deg": tgt[2], "T_base_cam_mm": tgt[1],
                "T_base_cam_deg": tgt[2], "handeye_vs_bin_mm": None,
                "noise_worst_rel_pct": None if tgt[3] is None else 100 * tgt[3]}
        for k in rs[0]:
            v = [r[k] for r in rs if r[k] is not None]
            if not v:
                continue
            g = goal.get(k)
            print(f"{noise:<8} {k:<20} {np.median(v):8.3f} {np.max(v):8.3f} {'-' if g is None else format(g, '8g'):>8}")
    if a.json:
        p = Path(a.json)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps({"seeds": a.seeds, "rows": rows}, indent=2) + "\n")
        os.replace(tmp, p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
