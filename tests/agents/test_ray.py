"""agents.train --backend ray: a two-node Ray cluster on loopback only resumes a direct run's checkpoint, weights
verified after every push, a checkpoint, and a one-line refusal when the cluster has too few CPUs; then the same
cluster runs main-job episodes as Ray tasks (eval.real_sim --ray-address), which give the numbers of --workers 1.

The cluster runs inside its own network and PID namespaces (`unshare`): only loopback exists there, so no
traffic leaves the machine, and every Ray process ends with the namespace. CI sets BOXTWIN_REQUIRE_RAY=1,
so a missing Ray or `unshare` fails there instead of skipping.
"""
import json
import sys
import textwrap

import pytest
import torch

from tests.raycluster import finish, require_namespace, require_ray, start_in_namespace

SIM_ARGS = ["--policy", "heuristic", "--episodes", "2", "--max-boxes", "2", "--seed", "3", "--quiet", "--rrd", "none"]

# ------------------------------------------------------------------ the weight push against fake actors
class _Remote:
    def __init__(self, fn):
        self.fn = fn

    def remote(self, *a, **k):
        return self.fn(*a, **k)


class _Actor:
    """Stands in for a RayCollector actor: applies (or, stale, ignores) pushed weights; optionally fails."""

    def __init__(self, policy, stale=False, fail=None):
        self.policy, self.stale, self.fail = policy, stale, fail
        self.update_policy_weights_ = _Remote(self._update)
        self.get_distant_attr = _Remote(lambda attr: getattr(self, attr))

    def _update(self, policy_weights):
        if self.fail:
            raise self.fail
        if not self.stale:
            policy_weights.to_module(self.policy)


class _Collector:
    def __init__(self, actors):
        self.remote_collectors = actors


@pytest.fixture
def fake_ray(monkeypatch):
    ray = require_ray()
    monkeypatch.setattr(ray, "put", lambda x: x)
    monkeypatch.setattr(ray, "get", lambda xs: list(xs))
    return ray


def _net(seed):
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3).to(memory_format=torch.channels_last), torch.nn.Linear(4, 2))


def test_push_sends_channels_last_weights_and_checks_every_actor(fake_ray):
    from agents.ray_backend import WeightPush

    learner, a, b = _net(0), _net(1), _net(2)
    push = WeightPush(_Collector([_Actor(a), _Actor(b)]), learner)
    assert push() == 2 and push.pushes == 1
    for actor in (a, b):
        assert all(torch.equal(x, y) for x, y in zip(actor.state_dict().values(), learner.state_dict().values()))


def test_push_refuses_an_actor_that_kept_old_weights(fake_ray):
    from agents.ray_backend import RayBackendError, WeightPush

    push = WeightPush(_Collector([_Actor(_net(1)), _Actor(_net(2), stale=True)]), _net(0))
    with pytest.raises(RayBackendError, match=r"actor 1 holds other weights than the learner \(4 of 4 tensors differ"):
        push()


def test_push_surfaces_the_actors_own_error(fake_ray, monkeypatch):
    from agents.ray_backend import RayBackendError, WeightPush

    err = fake_ray.exceptions.RayError("Traceback (most recent call last):\n  ...\nValueError: bad shape [3, 4]")

    def get(xs):
        raise err

    push = WeightPush(_Collector([_Actor(_net(1))]), _net(0))
    monkeypatch.setattr(fake_ray, "get", get)
    with pytest.raises(RayBackendError, match=r"weight push 1: a collector actor failed: ValueError: bad shape \[3, 4\]$"):
        push()


def test_ray_flags_need_the_ray_backend(capsys):
    from agents import train

    with pytest.raises(SystemExit) as e:
        train.parse_args(["ppo", "--ray-address", "127.0.0.1:1"])
    assert e.value.code == 2 and "only for --backend ray" in capsys.readouterr().err
    require_ray()
    with pytest.raises(SystemExit) as e:
        train.parse_args(["ppo", "--backend", "ray", "--collector-cpus", "0"])
    assert e.value.code == 2 and "--collector-cpus 0" in capsys.readouterr().err


# ------------------------------------------------------------------ a real two-node cluster
@pytest.mark.waits
def test_two_node_cluster_trains_verifies_weights_resumes_refuses_too_many_actors_and_runs_episodes(tmp_path):
    from eval import real_sim

    require_ray()
    require_namespace()
    run = tmp_path / "run"
    common = (f"{sys.executable} -m agents.train ppo --env env1 --rollout-len 8 --minibatch 32 --epochs 1 --eval-every 0 "
              f"--ckpt-every 1 --threads 1 --no-progress")
    # 2 actors x 4 envs x 8 steps: the 64 frames per batch of the direct run the cluster resumes
    train = f"{common} --num-envs 4 --backend ray --ray-address 127.0.0.1:6390 --run-dir {run}"
    # the first run and the refusals run beside the cluster's start (they wait on imports and the cluster, not on
    # the CPUs): the first run, on the direct backend, writes the checkpoint the cluster resumes; nothing answers at
    # 6398 from the start; too many actors while the resumed run holds the cluster's 2 CPUs
    script = textwrap.dedent(f"""\
        set -u
        ( {common} --num-envs 8 --run-dir {run} --total-steps 128 > {tmp_path}/first.out 2> {tmp_path}/first.err; echo $? > {tmp_path}/first.rc ) &
        first=$!
        ( {train.replace("6390", "6398").replace(str(run), str(tmp_path / "none_run"))} --num-collectors 1 --total-steps 256 > /dev/null 2> {tmp_path}/none.err; echo $? > {tmp_path}/none.rc ) &
        ray start --head --num-cpus 1 --port 6390 --node-ip-address 127.0.0.1 --include-dashboard=false --disable-usage-stats > {tmp_path}/head.log 2>&1 || exit 90
        ray start --address 127.0.0.1:6390 --num-cpus 1 --node-ip-address 127.0.0.1 --disable-usage-stats > {tmp_path}/node.log 2>&1 || exit 91
        wait $first
        ( {train} --num-collectors 3 --total-steps 384 --resume > /dev/null 2> {tmp_path}/many.err; echo $? > {tmp_path}/many.rc ) &
        {train} --num-collectors 2 --total-steps 256 --resume > {tmp_path}/resume.out 2> {tmp_path}/resume.err; echo $? > {tmp_path}/resume.rc
        wait
        {sys.executable} -m eval.real_sim {' '.join(SIM_ARGS)} --ray-address 127.0.0.1:6390 --json {tmp_path}/sim.json > /dev/null 2> {tmp_path}/sim.err; echo $? > {tmp_path}/sim.rc
        """)
    proc = start_in_namespace(script)
    one = tmp_path / "one.json"  # the main job's reference in one process, run here while the cluster works
    assert real_sim.main([*SIM_ARGS, "--workers", "1", "--json", str(one)]) == 0
    r = finish(proc)
    assert r.returncode == 0, f"cluster start failed ({r.returncode}): {(tmp_path / 'head.log').read_text()[-800:]}"
    rc = {k: int((tmp_path / f"{k}.rc").read_text()) for k in ("first", "resume", "many", "none")}
    assert rc["first"] == 0, (tmp_path / "first.err").read_text()[-2000:]
    assert json.loads((tmp_path / "first.out").read_text().splitlines()[-1])["step"] == 128  # 2 iterations x 64 frames
    assert rc["resume"] == 0, (tmp_path / "resume.err").read_text()[-2000:]
    assert "2 node(s), 2 CPUs; 2 collector actor(s) x 1 CPU" in (tmp_path / "resume.err").read_text()
    assert json.loads((tmp_path / "resume.out").read_text().splitlines()[-1])["step"] == 256
    verified = [line.split(",") for line in (run / "logs" / "scalars" / "ray" / "actors_verified.csv").read_text().split()]
    assert [(int(float(s)), float(v)) for s, v in verified] == [(192, 2.0), (256, 2.0)]
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    assert ck["step"] == 256 and ck["args"]["backend"] == "ray"  # and the refused run (to 384) changed nothing
    err = (tmp_path / "many.err").read_text().strip().splitlines()
    assert rc["many"] == 2 and err[-1] == (
        "error: --num-collectors 3 x --collector-cpus 1 needs 3 CPUs; the cluster at 127.0.0.1:6390 has 2 on 2 node(s): "
        "lower them or add nodes")
    err = (tmp_path / "none.err").read_text().strip().splitlines()
    assert rc["none"] == 2 and err[-1].startswith("error: --ray-address 127.0.0.1:6398: nothing answers there")
    # main-job episodes as Ray tasks on the two nodes: the numbers of one process, step by step
    assert int((tmp_path / "sim.rc").read_text()) == 0, (tmp_path / "sim.err").read_text()[-2000:]
    a, b = json.loads((tmp_path / "sim.json").read_text()), json.loads(one.read_text())
    assert a["ray_address"] == "127.0.0.1:6390" and b["ray_address"] is None
    strip = lambda st: {k: v for k, v in st.items() if not k.endswith("wall_s")}  # noqa: E731
    ea, eb = a["episodes_detail"]["heuristic"], b["episodes_detail"]["heuristic"]
    assert [e["episode"] for e in ea] == [0, 1]
    for x, y in zip(ea, eb):
        assert (x["exec_su"], x["planned_su"], x["end"]) == (y["exec_su"], y["planned_su"], y["end"])
        assert [strip(s) for s in x["steps"]] == [strip(s) for s in y["steps"]]
