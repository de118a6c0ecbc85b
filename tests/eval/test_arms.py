"""eval.arms: arms of agents on the grid (exact and perceived maps) and in stored noise sweeps, with intervals."""
import json

import pytest

from eval import arms

CKPT = "agents/checkpoints/env2_student.pt"


def _sweep(path, checkpoint, su_high, su_default, **settings):
    doc = {"agents": {"h2rl": {"checkpoint": checkpoint}}, "boxes": "env2r", "rules": "literal", "seed": 0,
           "episodes": len(su_high), "frames": 5, "profile": "real", "anchor_mm": 4.9, "opening": True,
           "command": "python -m eval.real_sim --sweep noise", **settings,
           "rows": [{"point": "default", "policy": "h2rl", "exec_su_episodes": su_default},
                    {"point": "high", "policy": "h2rl", "exec_su_episodes": su_high},
                    {"point": "default", "policy": "heuristic", "exec_su_episodes": [0.0] * len(su_high)}]}
    path.write_text(json.dumps(doc))
    return path


def test_arms_table_and_differences(tmp_path):
    a = _sweep(tmp_path / "a.json", CKPT, [30.0, 40.0], [50.0, 50.0])
    b1 = _sweep(tmp_path / "b1.json", CKPT, [40.0, 50.0], [50.0, 50.0])
    b2 = _sweep(tmp_path / "b2.json", CKPT, [40.0, 50.0], [52.0, 48.0])
    out = tmp_path / "arms.json"
    rc = arms.main(["--arm", f"A={CKPT}@{a}", "--arm", f"B={CKPT}@{b1},{CKPT}@{b2}", "--episodes", "4",
                    "--perturb", "high", "--out", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    A, B = doc["arms"]["A"], doc["arms"]["B"]
    assert len(B["grid"]["exact"]) == 2 and B["grid"]["exact"][0] == A["grid"]["exact"][0]  # the same agent
    assert B["minus_first"]["grid"]["exact"]["value"] == 0.0
    assert B["minus_first"]["twin"]["high"]["value"] == pytest.approx(0.10)
    assert A["twin_ci"]["default"]["value"] == pytest.approx(0.50)
    assert sum(A["grid"]["high"][0]) < sum(A["grid"]["exact"][0])  # perceived maps cost the agent
    table = arms.format_table(doc)
    assert "| B minus A |" in table and "twin, noise high" in table


def test_arms_refuse_a_sweep_of_another_agent(tmp_path, capsys):
    other = _sweep(tmp_path / "o.json", "agents/checkpoints/env2_ppo.pt", [1.0], [1.0])
    assert arms.main(["--arm", f"A={CKPT}@{other}", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "pair each checkpoint with its own sweep" in err and "\n" not in err
    assert not (tmp_path / "x.json").exists()
