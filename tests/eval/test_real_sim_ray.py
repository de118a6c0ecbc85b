"""eval.real_sim --ray-address: episodes as Ray tasks give the numbers of --workers 1 (a private Ray inside a
loopback-only network namespace; CI requires it with BOXTWIN_REQUIRE_RAY=1)."""
import json
import sys

import pytest

from eval import real_sim
from tests.raycluster import finish, require_namespace, require_ray, start_in_namespace

ARGS = ["--policy", "heuristic", "--episodes", "2", "--max-boxes", "2", "--seed", "3", "--quiet", "--rrd", "none"]


@pytest.mark.waits
def test_episodes_as_ray_tasks_match_one_process(tmp_path):
    require_ray()
    require_namespace()
    js = tmp_path / "ray.json"
    proc = start_in_namespace(f"{sys.executable} -m eval.real_sim {' '.join(ARGS)} --ray-address local --json {js}")
    one = tmp_path / "one.json"  # the reference runs here while Ray starts
    assert real_sim.main([*ARGS, "--workers", "1", "--json", str(one)]) == 0
    r = finish(proc)
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = json.loads(js.read_text()), json.loads(one.read_text())
    assert a["ray_address"] == "local" and b["ray_address"] is None
    strip = lambda st: {k: v for k, v in st.items() if not k.endswith("wall_s")}  # noqa: E731
    ea, eb = a["episodes_detail"]["heuristic"], b["episodes_detail"]["heuristic"]
    assert [e["episode"] for e in ea] == [0, 1]
    for x, y in zip(ea, eb):
        assert (x["exec_su"], x["planned_su"], x["end"]) == (y["exec_su"], y["planned_su"], y["end"])
        assert [strip(s) for s in x["steps"]] == [strip(s) for s in y["steps"]]


def test_ray_address_and_workers_exclude_each_other(capsys):
    require_ray()
    assert real_sim.main([*ARGS, "--ray-address", "local", "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --workers and --ray-address exclude each other: the cluster's CPUs set how many episodes run at once"
