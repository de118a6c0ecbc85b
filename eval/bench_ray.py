"""Ray training against direct training on the same cores: PPO env steps/s with the collectors on a two-node
Ray cluster, and in one process.

    python -m eval.bench_ray --json docs/results/bench_ray.json          # Env-1 and Env-2, paper rules

The cluster is two `ray start` nodes on this machine, each with half of its cores, inside a network and PID
namespace that has only loopback (`unshare`; the nodes end with it). Both rows train with the same frames per
batch (`--num-envs` x `--rollout-len` x `--num-collectors`) and the same learner threads (all cores);
`eval.bench_train` times them from the runs' own per-iteration logs, the first batch dropped. The speed-up
column is Ray against direct, measured in the same run.
"""
from __future__ import annotations

import os
import secrets
import shlex
import subprocess
import sys

PORT = 6391
INSIDE = "BOXTWIN_BENCH_RAY_NS"


def main(argv=None) -> int:
    from agents.cli import Parser

    p = Parser(prog="python -m eval.bench_ray", description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="+", default=["env1", "env2"])
    p.add_argument("--iterations", type=int, default=4, help="batches per row; the first is warm-up (>= 2)")
    p.add_argument("--num-envs", type=int, default=128, help="envs per collector actor (direct: twice as many)")
    p.add_argument("--json", default="", help="write the rows here (atomically)")
    args = p.parse_args(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    if args.iterations < 2:
        p.error("--iterations must be >= 2 (the first batch is warm-up)")
    if args.num_envs < 1:
        p.error(f"--num-envs {args.num_envs}: give at least 1")
    if os.environ.get(INSIDE) != "1":
        import importlib.util
        import shutil

        if importlib.util.find_spec("ray") is None:
            p.error("Ray is not installed: pip install -e .[ray]")
        if shutil.which("unshare") is None:
            p.error("needs `unshare` (util-linux) for a loopback-only network namespace")
        inner = f"ip link set lo up && {INSIDE}=1 exec {shlex.quote(sys.executable)} -m eval.bench_ray " + shlex.join(argv)
        return subprocess.run(["unshare", "--net", "--pid", "--fork", "--mount-proc", "bash", "-c", inner]).returncode
    cores = os.cpu_count() or 2
    per_node = max(1, cores // 2)
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", str(per_node), "--disable-usage-stats"]
    # Ray >= 2.61 starts clusters with token authentication: the nodes and the training drivers share one token
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(16))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    for cmd in (["ray", "start", "--head", "--port", str(PORT), "--include-dashboard=false", *common],
                ["ray", "start", "--address", f"127.0.0.1:{PORT}", *common]):
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if r.returncode != 0:
            print(f"error: {' '.join(cmd[:3])} failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}", file=sys.stderr)
            return 1
    from eval import bench_train

    direct = f"--threads {cores} --num-envs {2 * args.num_envs}"
    ray = (f"--threads {cores} --num-envs {args.num_envs} --backend ray --ray-address 127.0.0.1:{PORT} "
           f"--num-collectors 2 --collector-cpus {per_node}")
    return bench_train.main(["--envs", *args.envs, "--iterations", str(args.iterations), "--no-shipped", "--no-default",
                             "--config", f"direct={direct}", "--config", f"ray-2-nodes={ray}",
                             *(["--json", args.json] if args.json else [])],
                           command="python -m eval.bench_ray " + shlex.join(argv))


if __name__ == "__main__":
    raise SystemExit(main())
