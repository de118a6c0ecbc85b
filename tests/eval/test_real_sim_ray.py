"""eval.real_sim --ray-address: the flag's refusals. The episodes themselves run as Ray tasks on the two-node
loopback cluster of tests/agents/test_ray.py, which checks them against --workers 1."""
from eval import real_sim
from tests.raycluster import require_ray

ARGS = ["--policy", "heuristic", "--episodes", "2", "--max-boxes", "2", "--seed", "3", "--quiet", "--rrd", "none"]


def test_ray_address_and_workers_exclude_each_other(capsys):
    require_ray()
    assert real_sim.main([*ARGS, "--ray-address", "local", "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --workers and --ray-address exclude each other: the cluster's CPUs set how many episodes run at once"
