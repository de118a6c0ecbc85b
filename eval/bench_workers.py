"""The main job with episodes in worker processes against one after another, in one run.

    python -m eval.bench_workers [--workers 2] [--episodes 10] [--repeats 1] [--out docs/results/bench_workers.json] [-- ARGS]

Runs `python -m eval.real_sim ARGS --workers 1`, then the same with `--workers N`, each with its recording and
--json, and reports both wall times, the speed-up and whether every per-episode number (wall times aside) is the
same. With `--repeats R` the pair runs R times, alternating, and the speed-up is the median of the R pairs' ratios
(a shared machine's speed drifts between minutes). `episode_slowdown` is the summed episode wall time with N
workers over that with one: how much slower an episode runs beside others (shared caches, hyperthreads), which
bounds the speed-up apart from the start-up and the last episodes. Take it with nothing else running on the
machine. Exit 1 if the numbers differ.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _strip(v):
    if isinstance(v, dict):
        return {k: _strip(x) for k, x in v.items() if "wall" not in k and k not in ("command", "workers", "rrd")}
    if isinstance(v, list):
        return [_strip(x) for x in v]
    return v


def main(argv=None) -> int:
    from agents.cli import Parser, output_path, positive_int
    from eval.parallel import default_workers

    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    p = Parser(prog="python -m eval.bench_workers", description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=positive_int, default=default_workers())
    p.add_argument("--episodes", type=positive_int, default=10)
    p.add_argument("--repeats", type=positive_int, default=1, help="run the pair this many times, alternating")
    p.add_argument("--out", type=output_path, default=None, help="write the result JSON here (atomically)")
    a = p.parse_args(own)
    load = os.getloadavg()[0]  # 1-min load average before the runs: ~0 when nothing else runs
    pairs = []
    with tempfile.TemporaryDirectory() as d:
        for rep in range(a.repeats):
            runs = {}
            for w in (1, a.workers):
                js, rrd = Path(d) / f"w{w}.json", Path(d) / f"w{w}.rrd"
                cmd = [sys.executable, "-m", "eval.real_sim", "--episodes", str(a.episodes), *extra, "--workers", str(w),
                       "--json", str(js), "--rrd", str(rrd), "--quiet"]
                t0 = time.perf_counter()
                r = subprocess.run(cmd, capture_output=True, text=True)
                wall = time.perf_counter() - t0
                if r.returncode != 0:
                    print(f"error: {' '.join(cmd[1:])} exited {r.returncode}: {r.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
                    return 2
                doc = json.loads(js.read_text())
                episode_s = sum(e["wall_s"] for eps in doc["episodes_detail"].values() for e in eps)
                runs[w] = {"wall_s": round(wall, 1), "doc": doc, "rrd_bytes": os.path.getsize(rrd), "episode_s": episode_s}
                print(f"repeat {rep + 1}/{a.repeats} --workers {w}: {wall:.1f} s (episodes {episode_s:.1f} s)", file=sys.stderr, flush=True)
            pairs.append(runs)
    one = pairs[0][1]
    same = all(_strip(r[1]["doc"]["episodes_detail"]) == _strip(r[a.workers]["doc"]["episodes_detail"])
               == _strip(one["doc"]["episodes_detail"]) for r in pairs)
    ratio = lambda r: r[1]["wall_s"] / r[a.workers]["wall_s"]  # noqa: E731
    placed = sum(s.get("placements", 0) for s in one["doc"]["policies"].values())
    out = {"command": "python -m eval.bench_workers " + " ".join(argv), "episodes": a.episodes, "workers": a.workers,
           "cpus": default_workers(), "args": extra, "repeats": a.repeats,
           "wall_s": {"1": [r[1]["wall_s"] for r in pairs], str(a.workers): [r[a.workers]["wall_s"] for r in pairs]},
           "speedups": [round(ratio(r), 3) for r in pairs],
           "speedup": round(float(statistics.median(ratio(r) for r in pairs)), 2), "same_numbers": same,
           "episode_slowdown": round(float(statistics.median(r[a.workers]["episode_s"] / r[1]["episode_s"] for r in pairs)), 3),
           "exec_su": {n: s.get("exec_su") for n, s in one["doc"]["policies"].items()},
           # the whole run's wall time over the boxes it placed (every policy, every episode): the main job's s/box
           "placements": placed,
           "wall_per_box_s": {str(w): round(statistics.median(r[w]["wall_s"] for r in pairs) / max(1, placed), 2)
                              for w in (1, a.workers)},
           "profile": one["doc"].get("profile"), "anchor_mm": one["doc"].get("anchor_mm"), "opening": one["doc"].get("opening"),
           "load_before": round(load, 2)}
    if a.out:
        from agents.atomic import atomic_json

        atomic_json(out, a.out)
    print(json.dumps(out))
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
