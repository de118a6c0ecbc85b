"""python -m eval.plan: greedy and planning on the same episodes per seed, resumable, one-line errors."""
import json

import pytest

from eval import plan

CK = "agents/checkpoints/seeds/zhao-rs-off-1600k_ppo_s{}"


def test_plan_table_and_resume(tmp_path, capsys):
    out = tmp_path / "plan.json"
    args = ["--rotation", "off", "--episodes", "4", "--plan", "2", "--candidates", "2", "--horizon", "4", "--out", str(out)]
    assert plan.main(["--run", f"PPO={CK.format(1)}", *args]) == 0
    first = json.loads(out.read_text())["runs"]["PPO"]
    assert len(first) == 1 and all(len(v) == 4 for k, v in next(iter(first.values())).items() if k != "wall_s")
    # a second seed added later: the first is kept as it was, not recomputed
    assert plan.main(["--run", f"PPO={CK.format(1)},{CK.format(2)}", *args]) == 0
    doc = json.loads(out.read_text())
    assert doc["runs"]["PPO"][CK.format(1)] == next(iter(first.values())) and len(doc["runs"]["PPO"]) == 2
    md = (tmp_path / "plan.md").read_text()
    assert "| PPO | 2 |" in md and "planning - greedy" in md
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        plan.main(["--run", "PPO=no/such/run", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "no checkpoint at no/such/run" in err and len(err.splitlines()) == 1
