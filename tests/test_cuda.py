"""The GPU path: training, grid evaluation and the main job's agent with --device cuda. Runs where CUDA is
present (skipped elsewhere); the grid's numbers on CUDA equal the CPU's where no network decides."""
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
import torch

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def test_training_runs_on_cuda_and_resumes(tmp_path):
    from agents import train

    argv = ["ppo", "--env", "env1", "--device", "cuda", "--num-envs", "8", "--rollout-len", "8", "--minibatch", "32",
            "--eval-every", "1", "--eval-episodes", "4", "--ckpt-every", "1", "--no-progress", "--run-dir", str(tmp_path)]
    train.run_main(train.parse_args([*argv, "--total-steps", "128"]))
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ck["step"] == 128 and ck["device"] == "cuda" and ck["eval_su"] is not None
    train.run_main(train.parse_args([*argv, "--total-steps", "192", "--resume"]))
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["step"] == 192


def test_grid_on_cuda_equals_cpu_for_a_rule_and_runs_the_agent(capsys):
    from eval import grid

    out = {}
    for dev in ("cpu", "cuda"):
        assert grid.main(["--env", "env2", "--rules", "paper", "--policy", "dblf", "--episodes", "16", "--device", dev,
                          "--json"]) == 0
        out[dev] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["cuda"]["su_mean"] == pytest.approx(out["cpu"]["su_mean"], abs=1e-9)
    assert grid.main(["--env", "env2", "--rules", "paper", "--policy", "h2rl", "--episodes", "16", "--device", "cuda",
                      "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["su_mean"] > 0.5


def test_main_job_agent_on_cuda(tmp_path):
    from eval import real_sim

    js = tmp_path / "r.json"
    assert real_sim.main(["--policy", "h2rl", "--episodes", "1", "--max-boxes", "3", "--device", "cuda", "--workers", "1",
                          "--rrd", "none", "--quiet", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["episodes_detail"]["h2rl"][0]["placements"] >= 1
