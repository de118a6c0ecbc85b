"""eval.tables: Table I/II markdown from checkpoints, beside the paper's numbers."""
import pytest

from eval import tables
from tests.agents.test_learned import fake_checkpoint


def test_tables_from_checkpoints(tmp_path):
    fake_checkpoint(tmp_path / "env1_student.pt", kind="student")
    fake_checkpoint(tmp_path / "env1_ppo.pt", kind="ppo")
    res = tables.measure(["env1"], 8, 0, [1, 2], tmp_path, rulesets=("literal", "paper"), progress=False)
    assert res["missing"] == []
    assert res["rulesets"]["paper"]["borrowed"] == ["env1/ppo", "env1/h2rl"]  # no paper-trained agents here
    for key, _ in tables.ROWS_I:
        m, s = res["rulesets"]["literal"]["table1"]["env1"][key]
        assert 0 <= m <= 1 and s >= 0
    # the heuristic cell equals agents.policy's evaluation of the same episodes
    from agents.boxes import load_box_set
    from agents.policy import evaluate, make_policy

    bs = load_box_set("env1")
    ref = evaluate(make_policy("heuristic", bs), bs, 8, seed=0).su
    assert abs(res["rulesets"]["literal"]["table1"]["env1"]["heuristic"][0] - sum(ref) / 8) < 1e-12
    md = tables.markdown(res)
    assert "48.60" in md and "54.46" in md and "59.31" in md and "8 episodes" in md
    assert md.count("Buffer-") == 8 and "Rule set `paper`" in md and "†" in md


def test_missing_checkpoints_are_reported(tmp_path):
    res = tables.measure(["env1"], 4, 0, [1], tmp_path, progress=False)
    assert res["rulesets"]["literal"]["table1"]["env1"]["h2rl"] is None and len(res["missing"]) == 2
    assert "n/a" in tables.markdown(res)


def test_cli_bad_input(capsys):
    for argv, needle in ((["--buffers", "7"], "1..5"), (["--envs", "nope"], "nope"), (["--episodes", "1"], "at least 2"), (["--rulesets", "x"], "choose from")):
        with pytest.raises(SystemExit) as e:
            tables.main(argv)
        assert e.value.code == 2
        assert needle in capsys.readouterr().err.strip().splitlines()[-1]


def test_trace_writes_every_table1_episode(tmp_path, capsys):
    import json

    from eval import tables

    tr = tmp_path / "t.jsonl"
    tables.main(["--envs", "env1", "--episodes", "2", "--rulesets", "literal", "--buffers", "--trace", str(tr)])  # volume SU
    recs = [json.loads(line) for line in tr.read_text().splitlines()]
    assert [(r["policy"], r["episode"]) for r in recs] == [(k, e) for k, _ in tables.ROWS_I for e in (0, 1)]
    assert all(r["rules"] == "literal" and r["support"] == 0.9 and r["decisions"] for r in recs)
    md = capsys.readouterr().out
    heur = md.split("| Heuristic | ")[1].split(" ± ")[0]
    assert float(heur) == pytest.approx(100 * sum(r["su"] for r in recs[:2]) / 2, abs=0.006)


def test_cells_across_the_seeds_a_card_lists(tmp_path):
    import json

    from agents.boxes import load_box_set
    from agents.evaluate import evaluate
    from agents import learned

    seeds = []
    for k in (1, 2, 3):
        fake_checkpoint(tmp_path / f"s{k}" / "checkpoint.pt", kind="student", seed=k)
        seeds.append(str(tmp_path / f"s{k}"))
    fake_checkpoint(tmp_path / "env1_student.pt", kind="student", seed=2)
    fake_checkpoint(tmp_path / "env1_ppo.pt", kind="ppo")
    (tmp_path / "env1_student.json").write_text(json.dumps({"seeds": seeds}))
    res = tables.measure(["env1"], 6, 0, [1], tmp_path, rulesets=("literal",), progress=False)
    cell = res["rulesets"]["literal"]["table1"]["env1"]["h2rl"]
    bs = load_box_set("env1")
    per = [sum(evaluate(learned.load_agent("env1", "h2rl", checkpoint=tmp_path / f"s{k}" / "checkpoint.pt"), bs, 6).su) / 6
           for k in (1, 2, 3)]
    assert cell["seeds"] == 3 and cell["per_seed"] == pytest.approx(per, abs=1e-12)
    assert cell["mean"] == pytest.approx(sum(per) / 3) and cell["low"] <= cell["mean"] <= cell["high"]
    assert len(set(round(v, 9) for v in per)) > 1  # three different agents, not one three times
    t2 = res["rulesets"]["literal"]["table2"]["env1"][1]
    assert t2["seeds"] == 3
    ppo = res["rulesets"]["literal"]["table1"]["env1"]["ppo"]
    assert isinstance(ppo, tuple) and len(ppo) == 2  # its card lists no seeds: one agent, mean and s.e.
    md = tables.markdown(res)
    assert "(3 seeds)" in md
    (tmp_path / "env1_student.json").write_text(json.dumps({"seeds": seeds + [str(tmp_path / "gone")]}))
    with pytest.raises(FileNotFoundError, match="gone"):
        tables.measure(["env1"], 2, 0, [], tmp_path, rulesets=("literal",), progress=False)


def test_mask_predicted_decides_the_learned_cells_with_the_feasibility_head(tmp_path):
    from agents import learned
    from agents.boxes import load_box_set
    from agents.evaluate import evaluate

    fake_checkpoint(tmp_path / "env1_student.pt", kind="student")
    fake_checkpoint(tmp_path / "env1_ppo.pt", kind="ppo")
    env = tables.measure(["env1"], 6, 0, [1], tmp_path, progress=False)
    pred = tables.measure(["env1"], 6, 0, [1], tmp_path, progress=False, mask="predicted")
    bs = load_box_set("env1")
    agent = learned.load_agent("env1", "h2rl", checkpoint=tmp_path / "env1_student.pt", mask_mode="predicted")
    ref = evaluate(agent, bs, 6).su
    assert pred["mask"] == "predicted" and env["mask"] == "env"
    assert pred["rulesets"]["literal"]["table1"]["env1"]["h2rl"][0] == pytest.approx(sum(ref) / 6, abs=1e-12)
    t_env, t_pred = env["rulesets"]["literal"]["table1"]["env1"], pred["rulesets"]["literal"]["table1"]["env1"]
    assert t_pred["heuristic"] == t_env["heuristic"] and t_pred["h2rl"] != t_env["h2rl"]  # rules alike, agents not
    assert "decide with the `predicted` mask" in tables.markdown(pred) and "mask" not in tables.markdown(env).split("Table I")[1].split("\n")[0]
