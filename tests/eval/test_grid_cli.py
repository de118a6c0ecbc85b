"""python -m eval.grid: output, JSON, and one-line errors with a non-zero exit."""
import json
import subprocess
import sys

import pytest

from eval import grid


def test_json_output(capsys):
    assert grid.main(["--env", "env1", "--policy", "heuristic", "--episodes", "20", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 20 and 0 < out["su_mean"] < 1 and out["su_sem"] > 0 and out["boxes_mean"] > 1


def test_text_output_and_same_seed_same_numbers(capsys):
    for _ in range(2):
        assert grid.main(["--env", "env2r", "--policy", "dblf", "--episodes", "10"]) == 0
    a, b = capsys.readouterr().out.strip().splitlines()
    assert a.rsplit(", ", 1)[0] == b.rsplit(", ", 1)[0] and "SU" in a  # all but the wall time


@pytest.mark.parametrize(
    "args, words",
    [
        (["--env", "env9"], "unknown box set 'env9'"),
        (["--policy", "magic"], "unknown policy 'magic'"),
        (["--episodes", "0"], "--episodes must be >= 1"),
        (["--rules", "loose"], "unknown rule set 'loose'"),
        (["--scan", "zigzag"], "--scan must be one of"),
        (["--policy", "heuristic", "--checkpoint", "x.pt"], "--checkpoint applies to learned policies"),
        (["--policy", "dblf", "--plan", "4"], "--plan N applies to learned policies"),
        (["--policy", "ppo", "--plan", "-1"], "--plan N needs N >= 0"),
    ],
)
def test_bad_input_one_line_error(capsys, args, words):
    assert grid.main(args + ["--episodes", "5"] if "--episodes" not in args else args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1


def test_box_larger_than_bin_via_cli(tmp_path):
    p = tmp_path / "big.json"
    p.write_text(json.dumps({"bin": {"W": 10, "L": 10, "H": 10}, "boxes": [{"sku": "huge", "size_mm": [50, 50, 200], "mass_g": 1}]}))
    r = subprocess.run([sys.executable, "-m", "eval.grid", "--env", str(p), "--episodes", "3"], capture_output=True, text=True)
    assert r.returncode == 2 and "boxes[0] (huge)" in r.stderr and "larger than the bin" in r.stderr


def test_cap_trace_replays_each_online_packers_su(tmp_path, capsys):
    import json

    from eval import cap

    tr, out = tmp_path / "t.jsonl", tmp_path / "cap.json"
    assert cap.main(["--env", "env1", "--episodes", "3", "--width", "2", "--max-children", "16",
                     "--policies", "dblf", "hm-min", "--trace", str(tr), "--out", str(out)]) == 0
    recs = [json.loads(line) for line in tr.read_text().splitlines()]
    doc = json.loads(out.read_text())
    assert [(r["policy"], r["episode"]) for r in recs] == [(n, e) for n in ("dblf", "hm-min") for e in range(3)]
    for n in ("dblf", "hm-min"):
        assert [r["su"] for r in recs if r["policy"] == n] == doc["online"][n]["per_episode"]


def test_plan_with_a_learned_agent(capsys):
    """--plan: the agent's decisions planned over sampled futures; reproducible, and reported with its settings."""
    ck = "agents/checkpoints/seeds/zhao-rs-off-1600k_ppo_s2/checkpoint.pt"
    base = ["--env", "zhao-rs", "--rules", "zhao2021", "--rotation", "off", "--policy", "ppo", "--checkpoint", ck,
            "--episodes", "4", "--seed", "7", "--json"]
    outs = []
    for _ in range(2):
        assert grid.main(base + ["--plan", "4", "--plan-candidates", "3", "--plan-horizon", "6"]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]["plan"] == {"samples": 4, "candidates": 3, "horizon": 6}
    assert outs[0]["su_mean"] == outs[1]["su_mean"] > 0.3  # same seed, same futures, same packing
