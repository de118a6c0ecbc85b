"""eval.ablate: a row trains every seed through agents.train and is evaluated under its own training settings."""
import json

import pytest

from eval import ablate

TINY = "--num-envs 16 --rollout-len 8 --minibatch 64 --epochs 1 --eval-every 0"


def test_a_rotation_off_row_is_evaluated_without_rotation(tmp_path):
    from agents.boxes import load_box_set
    from agents.learned import LearnedAgent
    from agents.policy import evaluate, get_ruleset
    from agents.train import load_checkpoint

    assert ablate.main(["--env", "zhao-rs", "--rules", "zhao2021", "--steps", "128", "--seeds", "1", "--eval-episodes", "16",
                        "--eval-seed", "10000", "--row", f"off=--rotation off {TINY}", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "ablation.json").read_text())
    run = doc["rows"]["off"]["runs"]["1"]
    assert run["step"] == 128
    agent = LearnedAgent(load_checkpoint(tmp_path / "off" / "s1" / "checkpoint.pt"))
    bs = load_box_set("zhao-rs")
    off = evaluate(agent, bs, 16, seed=10000, rules=get_ruleset("zhao2021", rotation=False).rules)
    on = evaluate(agent, bs, 16, seed=10000, rules=get_ruleset("zhao2021", rotation=True).rules)
    assert run["su"] == pytest.approx(list(off.su)) and list(on.su) != pytest.approx(list(off.su))
