"""eval.learners' claims and eval.report's page: verdicts from intervals, steps-to-target from curves."""
from pathlib import Path

import numpy as np
import pytest

from eval import learners, report


def _seed(mu, n=200, steps=100_000, curve=(), rng=np.random.default_rng(0)):
    su = rng.normal(mu, 0.05, n).clip(0, 1).tolist()
    return {"path": "x", "train_seed": 1, "steps": steps, "wall_s": 1.0, "device": "cpu", "curve": list(curve),
            "env": {"su": su, "compactness": su}, "predicted": {"su": su, "compactness": su}}


def _doc(h2rl_mu, ppo_mu, h2rl_curves, ppo_curves):
    return {"env": "env2", "rules": "paper", "episodes": 200, "seed": 0, "su_metric": "compactness",
            "learned": {"H2RL": [_seed(m, curve=c) for m, c in zip(h2rl_mu, h2rl_curves)],
                        "PPO": [_seed(m, curve=c) for m, c in zip(ppo_mu, ppo_curves)]},
            "classic": {"dblf": {"su": [0.6] * 200, "compactness": [0.65] * 200}}, "search": None}


def test_claim_a_verdicts_follow_the_interval():
    flat = [[(0, 0.5), (100_000, 0.6)]] * 3
    assert learners.summarise(_doc([0.62] * 3, [0.55] * 3, flat, flat))["claims"]["a/su"]["verdict"] == "holds"
    assert learners.summarise(_doc([0.50] * 3, [0.60] * 3, flat, flat))["claims"]["a/su"]["verdict"] == "fails"
    s = learners.summarise(_doc([0.55, 0.60, 0.65], [0.60, 0.55, 0.65], flat, flat))["claims"]["a/su"]
    assert s["verdict"].startswith("not shown") and s["ci95"][0] < 0 < s["ci95"][1]


def test_claim_b_reads_steps_to_95_percent_of_ppo_final():
    ppo = [[(20_000, 0.4), (100_000, 0.60)]] * 3  # final 0.60 -> target 0.57; half of PPO's steps: 50,000
    fast = [[(20_000, 0.50), (40_000, 0.58), (100_000, 0.6)]] * 3
    slow = [[(20_000, 0.50), (60_000, 0.58), (100_000, 0.6)]] * 3
    b = learners.summarise(_doc([0.6] * 3, [0.6] * 3, fast, ppo))["claims"]["b"]
    assert b["target_su"] == pytest.approx(0.57) and b["h2rl_steps_to_target"] == [40_000] * 3 and b["verdict"] == "holds"
    b = learners.summarise(_doc([0.6] * 3, [0.6] * 3, slow, ppo))["claims"]["b"]
    assert b["seeds_within_half"] == 0 and b["verdict"] == "fails"
    md = learners.markdown(_doc([0.6] * 3, [0.6] * 3, slow, ppo), learners.summarise(_doc([0.6] * 3, [0.6] * 3, slow, ppo)))
    assert "| H2RL | 3 |" in md and "(b): target 57.00 %" in md


def _pair(a_su, b_su, seeds=(1, 2)):
    """Two saved JSONs of the same episodes: per training seed, per-episode volume SU a_su / b_su."""
    row = lambda su, s: {"train_seed": s, "env": {"su": su, "compactness": su}, "predicted": {"su": su, "compactness": su}}  # noqa: E731
    doc = lambda su, label: {"env": "env2", "rules": "literal", "rotation": "on", "episodes": len(su), "seed": 0,  # noqa: E731
                             "su_metric": "volume", "label": label, "learned": {"H2RL": [row(su, s) for s in seeds]}}
    return doc(a_su, "recipe A"), doc(b_su, "recipe B")


def test_compare_pairs_two_saved_runs_per_seed_and_episode(capsys, tmp_path):
    import json

    a, b = _pair([0.6, 0.5, 0.7, 0.4], [0.5, 0.5, 0.6, 0.3])  # A - B per episode: 0.1, 0, 0.1, 0.1 on both seeds
    md = learners.compare(a, b)
    assert "A = recipe A; B = recipe B" in md
    assert "| H2RL | volume SU | 1, 2 | 55.00 | 47.50 | 7.50 [" in md and "| 6 / 0 |" in md
    lo, hi = (float(x) for x in md.split("| H2RL | volume SU | 1, 2 | 55.00 | 47.50 | 7.50 [")[1].split("]")[0].split(", "))
    assert 0 < lo <= 7.5 <= hi <= 10  # every difference is 0 or 10 points
    b["learned"]["H2RL"][1]["train_seed"] = 3
    with pytest.raises(ValueError, match=r"row H2RL: training seeds \[1, 2\] in A, \[1, 3\] in B"):
        learners.compare(a, b)
    c = dict(a, seed=5)
    with pytest.raises(ValueError, match="differ in seed"):
        learners.compare(a, c)
    for name, doc in (("a", a), ("c", c)):
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))
    assert learners.main(["--compare", str(tmp_path / "a.json"), str(tmp_path / "a.json")]) == 0
    assert "| 0.00 [0.00, 0.00] | 0 / 0 |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        learners.main(["--compare", str(tmp_path / "a.json"), str(tmp_path / "c.json")])
    assert e.value.code == 2 and capsys.readouterr().err.strip().endswith("differ in seed: compare runs evaluated on the same episodes")


def test_docs_results_page_is_what_the_json_gives():
    """The page renders each learners JSON's stored summary; that summary is what summarise computes (checked on
    one file: the bootstraps take seconds per file)."""
    import json

    assert report.main(["--check"]) == 0, "docs/learning-results.md is stale: run python -m eval.report"
    doc = json.loads(Path("docs/results/learners_env1-paper-placement.json").read_text())
    assert json.loads(json.dumps(learners.summarise(doc))) == doc["summary"]


def test_env2r_evaluates_the_env2_agents():
    """The physical catalogue packs Env-2 sizes in Env-2's bin: its learned rows load Env-2 checkpoints."""
    doc = learners.measure("env2r", "paper", {"H2RL": [Path("agents/checkpoints/env2-paper_student.pt")]},
                           episodes=3, seed=0, search_episodes=0, classic=())
    row = doc["learned"]["H2RL"][0]
    assert doc["env"] == "env2r" and len(row["env"]["su"]) == 3 and all(0.2 < v <= 1 for v in row["env"]["su"])


def test_trace_names_each_row_and_replays_its_su(tmp_path):
    import json

    tr = tmp_path / "t.jsonl"
    assert learners.main(["--env", "env2", "--rules", "paper", "--run", "H2RL=agents/checkpoints/env2-paper_student.pt",
                          "--episodes", "2", "--search-episodes", "0", "--classic", "dblf", "--trace", str(tr),
                          "--out", str(tmp_path / "l.json")]) == 0
    recs = [json.loads(line) for line in tr.read_text().splitlines()]
    doc = json.loads((tmp_path / "l.json").read_text())
    s = doc["learned"]["H2RL"][0]["train_seed"]
    rows = [(r["policy"], r.get("train_seed"), r.get("mask")) for r in recs]
    assert rows == [("H2RL", s, "env")] * 2 + [("H2RL", s, "predicted")] * 2 + [("dblf", None, None)] * 2
    assert [r["su"] for r in recs[:2]] == doc["learned"]["H2RL"][0]["env"]["su"]
    assert [r["su"] for r in recs[4:]] == doc["classic"]["dblf"]["su"]
    assert all(len(r["decisions"]) >= 1 and r["end"] in ("no_fit", "infeasible") for r in recs)
