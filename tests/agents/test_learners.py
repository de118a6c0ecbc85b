"""agents.learners and agents.train --learners: data-parallel learner processes."""
import csv
import json

import pytest
import torch

from agents import train
from agents.learners import Learners, run_rank

from tests.agents.learners_ranks import grads_and_sync


def test_two_ranks_average_to_the_whole_batch_gradient_and_catch_diverged_nets(tmp_path):
    group = Learners.start(2, run_rank, grads_and_sync, str(tmp_path))
    try:
        grads_and_sync(str(tmp_path), group)
    finally:
        group.close()
    assert group.failed_ranks() == []
    r = [json.loads((tmp_path / f"rank{k}.json").read_text()) for k in (0, 1)]
    assert r[0]["first"] == r[1]["first"]  # rank 1 took rank 0's nets
    for k in r:
        assert k["err"] < 1e-6 and k["same"] == 2  # mean of the halves' gradients = the whole batch's
        assert k["caught"] == "the 2 learner ranks hold different nets (1 of 10 tensors differ)"


TINY = ["--env", "env1", "--num-envs", "8", "--rollout-len", "8", "--minibatch", "32", "--epochs", "1", "--eval-every", "0",
        "--ckpt-every", "1", "--no-progress", "--threads", "1", "--learners", "2"]


def test_two_learners_train_as_one_run_and_a_single_process_resumes_it(tmp_path, capsys):
    rd = tmp_path / "r"
    train.main(["ppo", *TINY, "--run-dir", str(rd), "--total-steps", "128"])
    first = train.load_checkpoint(rd / "checkpoint.pt")
    assert first["step"] == 128 and first["args"]["learners"] == 2 and len(first["rng"]["learners"]) == 1
    rows = [(int(float(s)), float(v)) for s, v in csv.reader(open(rd / "logs/scalars/learners/verified.csv"))]
    assert rows == [(64, 2.0), (128, 2.0)]  # both ranks held the same nets at every checkpoint
    episodes = sum(float(v) for _, v in csv.reader(open(rd / "logs/scalars/train/episodes.csv")))
    assert episodes >= 8  # both ranks' finished episodes are counted (env1 episodes are ~10-20 steps)
    one = TINY[:-2] + ["--learners", "1"]  # the run goes on in this process alone
    train.main(["ppo", *one, "--run-dir", str(rd), "--total-steps", "192", "--resume"])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["step"] == 192 and last["iteration"] == 3  # 64 frames per iteration, split or not
    ck = train.load_checkpoint(rd / "checkpoint.pt")
    assert not all(torch.equal(first["actor"][k], ck["actor"][k]) for k in ck["actor"])


@pytest.mark.parametrize("flags, needle", [
    (["--learners", "0"], "--learners 0: give at least 1"),
    (["--learners", "3"], "--num-envs 128 and --minibatch 512: not divisible by --learners 3"),
    (["--learners", "2", "--backend", "process"], "--backend direct --device cpu"),
])
def test_learners_flag_errors(flags, needle, capsys):
    with pytest.raises(SystemExit) as e:
        train.parse_args(["ppo", *flags])
    assert e.value.code == 2 and needle in capsys.readouterr().err
