"""eval.ablate: a row trains every seed through agents.train and is evaluated under its own training settings."""
import json

import pytest

from eval import ablate
from tests.shared import shared_dir

TINY = "--num-envs 16 --rollout-len 8 --minibatch 64 --epochs 1 --eval-every 0"
BASE = ["--env", "zhao-rs", "--rules", "zhao2021", "--seeds", "1", "--eval-seed", "10000"]


@pytest.fixture(scope="module")
def off_row(tmp_path_factory):
    """One rotation-off row, seed 1, 128 steps (trained once, shared by the tests and xdist workers)."""
    def build(d):
        assert ablate.main([*BASE, "--steps", "128", "--eval-episodes", "16", "--row", f"off=--rotation off {TINY}",
                            "--out", str(d)]) == 0

    return shared_dir(tmp_path_factory, "ablate-off", build)


def test_a_rotation_off_row_is_evaluated_without_rotation(off_row):
    from agents.boxes import load_box_set
    from agents.learned import LearnedAgent
    from agents.policy import evaluate, get_ruleset
    from agents.checkpoint import load_checkpoint

    doc = json.loads((off_row / "ablation.json").read_text())
    run = doc["rows"]["off"]["runs"]["1"]
    assert run["step"] == 128
    agent = LearnedAgent(load_checkpoint(off_row / "off" / "s1" / "checkpoint.pt"))
    bs = load_box_set("zhao-rs")
    off = evaluate(agent, bs, 16, seed=10000, rules=get_ruleset("zhao2021", rotation=False).rules)
    on = evaluate(agent, bs, 16, seed=10000, rules=get_ruleset("zhao2021", rotation=True).rules)
    assert run["su"] == pytest.approx(list(off.su)) and list(on.su) != pytest.approx(list(off.su))


def test_a_row_continues_each_seeds_own_checkpoint(off_row, tmp_path):
    """{seed} in a row's flags: the seed's run continues from that seed's checkpoint (--init-continue)."""
    from agents.checkpoint import load_checkpoint

    row = f"cont=--init {off_row}/off/s{{seed}}/checkpoint.pt --init-continue --rotation off {TINY}"
    assert ablate.main([*BASE, "--steps", "256", "--eval-episodes", "4", "--row", row, "--label", "continued",
                        "--out", str(tmp_path / "b")]) == 0
    doc = json.loads((tmp_path / "b" / "ablation.json").read_text())
    assert doc["label"] == "continued" and "(continued)" in ablate.table(doc)
    su = doc["rows"]["cont"]["runs"]["1"]["su"]
    iv = doc["summary"]["rows"]["cont"]["su"]  # stored with the rows, read by the report instead of resampling
    assert iv == ablate.summarise(doc)["rows"]["cont"]["su"] and iv["value"] == pytest.approx(sum(su) / len(su))
    assert ablate.table(doc) == ablate.table({k: v for k, v in doc.items() if k != "summary"})
    ck = load_checkpoint(tmp_path / "b" / "cont" / "s1" / "checkpoint.pt")
    assert ck["step"] == 256 and ck["lr_start_step"] == 128 and ck["args"]["init"].endswith("off/s1/checkpoint.pt")


def test_a_continuation_row_resumes_without_its_init_flags(tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")

    class A:
        algo, env, rules, steps, teacher = "ppo", "zhao-rs", "zhao2021", 256, ""

    cmd = ablate.train_command(A, "--init x/s{seed}/checkpoint.pt --init-continue --lr 1e-4", 2, run, 1)
    assert "--init" not in cmd and "--init-continue" not in cmd and cmd[-3:] == ["--lr", "1e-4", "--resume"]
    (run / "checkpoint.pt").unlink()
    cmd = ablate.train_command(A, "--init x/s{seed}/checkpoint.pt --init-continue", 2, run, 1)
    assert cmd[-3:] == ["--init", "x/s2/checkpoint.pt", "--init-continue"]
