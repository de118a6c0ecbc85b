"""agents.train: tiny-budget runs of each command, teacher -> student critic, resume after kill, bad input."""
import csv
import json
import signal
import subprocess
import sys
import time

import pytest
import torch

from agents import train
from agents.nets import CriticNet

TINY = ["--env", "env1", "--num-envs", "16", "--rollout-len", "8", "--minibatch", "64", "--epochs", "1",
        "--eval-episodes", "8", "--no-progress", "--threads", "1"]


def run(algo, tmp, *extra):
    args = train.parse_args([algo, *TINY, "--run-dir", str(tmp), *extra])
    return train.train(args)


def states(n=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 20, (n, 20, 20), generator=g), torch.randint(6, 15, (n, 3), generator=g)


def test_each_command_trains_and_logs(tmp_path):
    t = run("teacher", tmp_path / "t", "--total-steps", "256")
    assert t["step"] >= 256 and (tmp_path / "t" / "checkpoint.pt").is_file()
    assert (tmp_path / "t/logs/scalars/critic/explained_variance.csv").is_file()
    for algo, extra in (("ppo", ()), ("student", ("--teacher", str(tmp_path / "t" / "checkpoint.pt")))):
        s = run(algo, tmp_path / algo, "--total-steps", "256", "--eval-every", "2", *extra)
        assert s["step"] >= 256 and s["eval_su"] is not None and 0.0 <= s["eval_su"] <= 1.0
        for name in ("loss/objective", "loss/critic", "loss/feasibility", "policy/infeasible_mass", "train/su", "eval/su",
                     "time/wall_s"):
            rows = list(csv.reader(open(tmp_path / algo / "logs/scalars" / f"{name}.csv")))
            assert rows and all(float(r[1]) == float(r[1]) for r in rows), name  # present and not NaN


def test_student_critic_starts_as_teacher_and_keeps_training(tmp_path):
    run("teacher", tmp_path / "t", "--total-steps", "256")
    tck = train.load_checkpoint(tmp_path / "t" / "checkpoint.pt")
    run("student", tmp_path / "s0", "--total-steps", "0", "--teacher", str(tmp_path / "t" / "checkpoint.pt"))
    sck = train.load_checkpoint(tmp_path / "s0" / "checkpoint.pt")
    teacher, student = CriticNet((20, 20, 20)), CriticNet((20, 20, 20))
    teacher.load_state_dict(tck["critic"])
    student.load_state_dict(sck["critic"])
    h, b = states()
    with torch.no_grad():
        assert torch.equal(teacher(h, b), student(h, b))
    # a plain PPO run does not start from the teacher
    run("ppo", tmp_path / "p0", "--total-steps", "0")
    fresh = CriticNet((20, 20, 20))
    fresh.load_state_dict(train.load_checkpoint(tmp_path / "p0" / "checkpoint.pt")["critic"])
    with torch.no_grad():
        assert not torch.allclose(fresh(h, b), teacher(h, b))
    # not frozen: after training the student's critic differs from the teacher's
    run("student", tmp_path / "s1", "--total-steps", "256", "--teacher", str(tmp_path / "t" / "checkpoint.pt"))
    student.load_state_dict(train.load_checkpoint(tmp_path / "s1" / "checkpoint.pt")["critic"])
    with torch.no_grad():
        assert not torch.allclose(teacher(h, b), student(h, b))


def test_resume_after_kill_loses_at_most_one_interval(tmp_path):
    rd = tmp_path / "r"
    cmd = [sys.executable, "-m", "agents.train", "ppo", *TINY, "--run-dir", str(rd), "--total-steps", "100000000",
           "--ckpt-every", "1", "--eval-every", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = rd / "checkpoint.pt"
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            if ck.is_file() and train.load_checkpoint(ck)["step"] >= 256:
                break
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    step = train.load_checkpoint(ck)["step"]
    assert step >= 256
    s = run("ppo", rd, "--total-steps", str(step + 128), "--resume", "--eval-every", "0")
    assert s["step"] == step + 128  # continued from the checkpoint, one more batch
    steps = [int(r[0]) for r in csv.reader(open(rd / "logs/scalars/loss/objective.csv"))]
    assert steps == sorted(set(steps))  # rows after the checkpoint were dropped, none duplicated
    assert steps[-1] == step + 128


def test_sigterm_checkpoints_and_exits_143(tmp_path):
    """A scheduler's SIGTERM: the run writes its checkpoint, says so in one line, and exits 128 + 15."""
    rd = tmp_path / "r"
    cmd = [sys.executable, "-m", "agents.train", "ppo", *TINY, "--run-dir", str(rd), "--total-steps", "100000000",
           "--ckpt-every", "1000", "--eval-every", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    logs = rd / "logs"
    deadline = time.time() + 60
    while time.time() < deadline and not any(logs.rglob("objective.csv")):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("agents.train: stopped by SIGTERM at step ")
    step = train.load_checkpoint(rd / "checkpoint.pt")["step"]
    assert step > 0 and json.loads(out.strip().splitlines()[-1])["step"] == step


def test_truncate_logs_reaches_nested_metric_folders(tmp_path):
    # A kill between logging step N and checkpointing it leaves rows past the checkpoint, top-level and nested.
    for rel in ("scalars/top.csv", "scalars/loss/objective.csv"):
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("128,0.5\n256,0.4\n384,0.3\n")
    train.truncate_logs(tmp_path, 256)
    for rel in ("scalars/top.csv", "scalars/loss/objective.csv"):
        assert [r.split(",")[0] for r in (tmp_path / rel).read_text().split()] == ["128", "256"]


def test_bad_input_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    for argv, needle in (
        (["student", "--env", "env1"], "--teacher"),
        (["student", "--env", "env1", "--teacher", str(bad), "--run-dir", str(tmp_path / "s")], "corrupt"),
        (["ppo", "--env", "env1", "--resume", "--run-dir", str(tmp_path / "none")], "no checkpoint"),
        (["ppo", "--env", "env1", "--device", "cuda:7"] if not torch.cuda.is_available() else ["ppo", "--minibatch", "0"], "--"),
    ):
        with pytest.raises(SystemExit) as e:
            train.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert needle in err[-1] and not any("Traceback" in ln for ln in err), err


def test_wrong_env_checkpoint_rejected(tmp_path):
    run("teacher", tmp_path / "t", "--total-steps", "128")
    with pytest.raises(train.CheckpointError, match="env2"):
        train.load_checkpoint(tmp_path / "t" / "checkpoint.pt", "env2")


def test_rules_paper_sets_grid_and_noise_and_rejects_conflicts(tmp_path, capsys):
    a = train.parse_args(["teacher", "--rules", "paper"])
    assert (a.support, a.noise_mode, a.shift_min) == (0.5, "inside", 1)
    with pytest.raises(SystemExit):
        train.parse_args(["teacher", "--rules", "paper", "--support", "0.9"])
    assert "--rules paper fixes --support 0.5" in capsys.readouterr().err
    run("teacher", tmp_path / "t", "--total-steps", "256")  # literal teacher
    with pytest.raises(SystemExit):
        train.main(["student", "--rules", "paper", "--teacher", str(tmp_path / "t" / "checkpoint.pt"), "--total-steps", "256",
                    "--run-dir", str(tmp_path / "s"), "--no-progress"])
    assert "trained under --rules literal" in capsys.readouterr().err


def test_resume_restores_nets_and_optimiser_bitwise(tmp_path):
    run("ppo", tmp_path / "r", "--total-steps", "256", "--eval-every", "0")
    before = train.load_checkpoint(tmp_path / "r" / "checkpoint.pt")
    after_state = run("ppo", tmp_path / "r", "--total-steps", "256", "--resume", "--eval-every", "0")
    after = train.load_checkpoint(tmp_path / "r" / "checkpoint.pt")
    assert after_state["step"] == before["step"]
    for key in ("actor", "critic"):
        assert before[key].keys() == after[key].keys()
        assert all(torch.equal(before[key][k], after[key][k]) for k in before[key]), key
    fresh = train.load_checkpoint(tmp_path / "r" / "checkpoint.pt")  # and not a re-initialised net
    run("ppo", tmp_path / "other", "--total-steps", "0", "--seed", "9")
    other = train.load_checkpoint(tmp_path / "other" / "checkpoint.pt")
    assert not torch.equal(fresh["actor"]["stem.weight"], other["actor"]["stem.weight"])
    ob, oa = before["optim"], after["optim"]
    assert ob["param_groups"] == oa["param_groups"]
    for i, st in ob["state"].items():
        assert all(torch.equal(st[k], oa["state"][i][k]) for k in st), i
    assert torch.equal(before["rng"]["torch"], after["rng"]["torch"])


def test_entropy_matches_torchrl_masked_categorical():
    from torchrl.modules import MaskedCategorical

    g = torch.Generator().manual_seed(0)
    logits = (torch.randn(64, 800, generator=g) * 40).requires_grad_()
    mask = torch.rand(64, 800, generator=g) < 0.3
    mask[0] = False
    mask[0, 5] = True  # one legal action: entropy 0
    ours, ref = train.PlacementCategorical(logits=logits, mask=mask), MaskedCategorical(logits=logits, mask=mask)
    e1, e2 = ours.entropy(), ref.entropy()
    assert torch.allclose(e1, e2, atol=1e-5) and e1[0].abs() < 1e-6
    g1 = torch.autograd.grad(e1.sum(), logits)[0]
    g2 = torch.autograd.grad(e2.sum(), logits)[0]
    assert torch.isfinite(g1).all() and torch.allclose(g1, g2, atol=1e-5)


def test_student_needs_a_teacher_with_the_same_critic(tmp_path, capsys):
    run("teacher", tmp_path / "t", "--total-steps", "128")
    with pytest.raises(SystemExit) as e:
        train.main(["student", *TINY, "--teacher", str(tmp_path / "t" / "checkpoint.pt"), "--features", "placement",
                    "--total-steps", "128", "--run-dir", str(tmp_path / "s")])
    assert e.value.code == 2
    assert "pass --features base" in capsys.readouterr().err


def test_a_short_run_learns_beyond_random(tmp_path):
    """PPO on the 10^3 zhao-rs bin for 8k steps, seed 1: greedy SU on 128 eval episodes (seed 10000) at least
    5 points above a uniform-random packer's (measured: 38.0 % vs 29.4 %)."""
    from agents.boxes import load_box_set
    from agents.grid import flat_to_rxy
    from agents.policy import evaluate

    zhao = "assets/boxes/zhao-rs.json"
    args = train.parse_args(["ppo", "--env", zhao, "--num-envs", "64", "--rollout-len", "16", "--minibatch", "256",
                             "--total-steps", "8192", "--eval-every", "8", "--eval-episodes", "128", "--no-progress", "--threads", "1",
                             "--run-dir", str(tmp_path / "p")])
    s = train.train(args)
    gen = torch.Generator().manual_seed(0)

    def uniform(b):
        w = b.mask.flatten(1).float() + 1e-12
        return flat_to_rxy(torch.multinomial(w, 1, generator=gen).squeeze(1), b.W, b.L)

    rand = evaluate(uniform, load_box_set(zhao), 128, seed=10_000).su_mean
    assert rand == pytest.approx(0.294, abs=0.03)
    assert s["eval_su"] > rand + 0.05, (s["eval_su"], rand)


def test_init_continue_carries_on_the_step_count_and_the_curve(tmp_path, capsys):
    a = run("ppo", tmp_path / "a", "--total-steps", "256", "--eval-every", "1")
    curve = (tmp_path / "a/logs/scalars/eval/su.csv").read_text().splitlines()
    init = str(tmp_path / "a" / "checkpoint.pt")
    b = run("ppo", tmp_path / "b", "--total-steps", "512", "--eval-every", "1", "--init", init, "--init-continue")
    assert b["step"] >= 512 and b["step"] - a["step"] <= 384  # only what was left was trained
    got = (tmp_path / "b/logs/scalars/eval/su.csv").read_text().splitlines()
    assert got[: len(curve)] == curve and len(got) > len(curve)  # the curve goes on from the source's logs
    assert [int(r.split(",")[0]) for r in got] == sorted(int(r.split(",")[0]) for r in got)
    ck = train.load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert ck["step"] == b["step"] and ck["wall_s"] >= a["wall_s"]
    for argv, needle in ((["ppo", *TINY, "--init-continue", "--run-dir", str(tmp_path / "c")], "--init PATH"),):
        with pytest.raises(SystemExit):
            train.main(argv)
        assert needle in capsys.readouterr().err.strip().splitlines()[-1]
    run("teacher", tmp_path / "t", "--total-steps", "0")
    run("student", tmp_path / "s", "--total-steps", "0", "--teacher", str(tmp_path / "t" / "checkpoint.pt"))
    with pytest.raises(train.CheckpointError, match="same training"):  # a ppo run cannot continue a student's steps
        run("ppo", tmp_path / "d", "--total-steps", "512", "--init", str(tmp_path / "s" / "checkpoint.pt"), "--init-continue")


def test_feas_focus_reweights_only_the_feasibility_loss(tmp_path, capsys):
    """F > 0 changes the feasibility term and so the update; the loss stays finite and positive."""
    plain = run("ppo", tmp_path / "a", "--total-steps", "128", "--eval-every", "0")
    focus = run("ppo", tmp_path / "b", "--total-steps", "128", "--eval-every", "0", "--feas-focus", "10")
    assert plain["step"] == focus["step"]
    rd = lambda d, n: [float(r[1]) for r in csv.reader(open(tmp_path / d / "logs/scalars" / f"{n}.csv"))]  # noqa: E731
    assert rd("a", "loss/feasibility") != rd("b", "loss/feasibility")
    assert all(v == v and v > 0 for v in rd("b", "loss/feasibility"))
    a, b = (train.load_checkpoint(tmp_path / d / "checkpoint.pt") for d in "ab")
    assert not torch.equal(a["actor"]["head.weight"], b["actor"]["head.weight"])
    with pytest.raises(SystemExit):
        train.main(["ppo", *TINY, "--feas-focus", "-1", "--run-dir", str(tmp_path / "c")])
    assert ">= 0" in capsys.readouterr().err.strip().splitlines()[-1]


def test_max_wall_s_counts_the_whole_run_and_a_spent_budget_is_refused(tmp_path, capsys):
    """A run stopped by its wall budget says so (exit 0, the step it reached); resuming it with the budget already
    spent is a one-line error before any training, and the checkpoint is left as it was."""
    argv = ["ppo", *TINY, "--total-steps", "4096", "--max-wall-s", "0.001", "--run-dir", str(tmp_path / "w")]
    train.main(argv)
    err = capsys.readouterr().err
    assert "stopped by --max-wall-s 0.001 at step 128 of 4096" in err and "continue with --resume" in err
    before = (tmp_path / "w" / "checkpoint.pt").read_bytes()
    with pytest.raises(SystemExit) as e:
        train.main([*argv, "--resume"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and err[-1].startswith("error: --max-wall-s 0.001 is already spent") and "Traceback" not in "".join(err)
    assert (tmp_path / "w" / "checkpoint.pt").read_bytes() == before


def test_linear_lr_schedule_runs_over_each_leg(tmp_path):
    """--lr-schedule linear: the last of 3 updates (128 frames each) of a 384-step run uses lr / 3; an
    --init-continue leg to 768 steps restarts the schedule at its own first step; --resume keeps it."""
    lin = ["--lr-schedule", "linear", "--lr", "3e-3", "--eval-every", "0"]
    run("ppo", tmp_path / "a", "--total-steps", "384", *lin)
    ck = train.load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    assert ck["step"] == 384 and ck["lr_start_step"] == 0
    assert ck["optim"]["param_groups"][0]["lr"] == pytest.approx(1e-3)
    run("ppo", tmp_path / "b", "--total-steps", "512", "--init", str(tmp_path / "a" / "checkpoint.pt"), "--init-continue", *lin)
    ck = train.load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert ck["step"] == 512 and ck["lr_start_step"] == 384
    assert ck["optim"]["param_groups"][0]["lr"] == pytest.approx(3e-3)  # the leg's one update starts at --lr
    run("ppo", tmp_path / "b", "--total-steps", "640", "--resume", *lin)
    ck = train.load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert ck["lr_start_step"] == 384
    assert ck["optim"]["param_groups"][0]["lr"] == pytest.approx(3e-3 * (1 - 128 / 256))
    with open(tmp_path / "b" / "logs" / "scalars" / "train" / "lr.csv") as f:
        assert [float(r[1]) for r in csv.reader(f)][-2:] == pytest.approx([3e-3, 1.5e-3])
    assert train.scheduled_lr(train.parse_args(["ppo", *lin, "--total-steps", "100"]), 100, 0) == 0.0
    with pytest.raises(SystemExit):
        train.parse_args(["ppo", "--lr-end", "1e-4"])
