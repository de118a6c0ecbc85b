"""eval.twin_compare: seeds against a baseline, episode by episode, on main-job JSONs."""
import json

import pytest

from eval import twin_compare

CELL = {"boxes": "env2r", "rules": "literal", "seed": 0, "noise": "default", "profile": "real", "anchor_mm": 4.9,
        "opening": True, "frames": 1, "max_boxes": 30, "lookahead": 0, "buffer": 0}


def _doc(path, policy, exec_su, grid_su, **over):
    doc = {**CELL, **over, "policies": {policy: {"grid_su_episodes": grid_su}}, "agents": {policy: {"checkpoint": f"{policy}.pt"}},
           "episodes_detail": {policy: [{"episode": e, "exec_su": v / 100} for e, v in enumerate(exec_su)]}}
    path.write_text(json.dumps(doc))
    return f"{path}:{policy}"


def test_paired_differences_and_losses(tmp_path):
    base = _doc(tmp_path / "b.json", "h2rl", [40, 50, 60], [45, 50, 70])  # loss 5, 0, 10
    seeds = [_doc(tmp_path / f"s{i}.json", "ppo", [40 + i, 50 + i, 60 + i], [45, 50, 70]) for i in (1, 2, 3)]
    doc = twin_compare.compare(base, seeds, "ft")
    assert doc["base"]["exec_su"] == pytest.approx(50) and doc["base"]["loss"] == pytest.approx(5)
    assert [s["exec_su"] for s in doc["seeds"]] == pytest.approx([51, 52, 53])
    d = doc["exec_minus_base"]
    assert d["value"] == pytest.approx(0.02) and d["ci95"] == pytest.approx([0.01, 0.03])  # seeds +1, +2, +3 points
    assert doc["loss_minus_base"]["value"] == pytest.approx(-0.02)
    md = twin_compare.markdown(doc)
    assert "| baseline | 50.00 | 55.00 | 5.00 |" in md and "51.00, 52.00, 53.00" in md and "calibration off" not in md
    assert "seeds against `h2rl.pt`; SU %" in md  # a file from before real_sim recorded the weights names the path only
    named = json.loads((tmp_path / "b.json").read_text())
    named["agents"]["h2rl"].update(step=585000, sha256="6d470b716d9120fb")
    (tmp_path / "b.json").write_text(json.dumps(named))
    assert "seeds against `h2rl.pt` (585000 steps, sha256 6d470b716d9120fb); SU %" in twin_compare.markdown(
        twin_compare.compare(base, seeds, "ft"))
    drift = [_doc(tmp_path / f"d{i}.json", "ppo", [40, 50, 60], [45, 50, 70], calibration_error="tilt:1") for i in range(3)]
    assert "opening on, calibration off by tilt:1, seed 0" in twin_compare.markdown(twin_compare.compare(drift[0], drift[1:]))


def test_refuses_other_cells_and_episodes(tmp_path, capsys):
    base = _doc(tmp_path / "b.json", "h2rl", [40, 50], [45, 50])
    other = _doc(tmp_path / "o.json", "ppo", [40, 50], [45, 50], profile="ideal")
    short = _doc(tmp_path / "s.json", "ppo", [40], [45])
    with pytest.raises(twin_compare.CompareError, match="profile"):
        twin_compare.compare(base, [other, other])
    drift = _doc(tmp_path / "d.json", "ppo", [40, 50], [45, 50], calibration_error="tilt:1")
    with pytest.raises(twin_compare.CompareError, match="calibration_error"):
        twin_compare.compare(base, [drift, drift])
    with pytest.raises(twin_compare.CompareError, match="episodes"):
        twin_compare.compare(base, [short, short])
    region = _doc(tmp_path / "r.json", "ppo", [40, 50], [45, 50], region_mm=10.0)
    with pytest.raises(twin_compare.CompareError, match="region_mm"):
        twin_compare.compare(base, [region, region])
    unset = _doc(tmp_path / "u.json", "ppo", [40, 50], [45, 50], region_mm=0.0)  # a file from before the key: off
    assert twin_compare.compare(base, [unset, unset])["cell"]["region_mm"] == 0.0
    assert twin_compare.main(["--base", base, "--seeds", f"{tmp_path}/b.json:nope", base]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "no policy 'nope'" in err and "\n" not in err


def test_reference_cell_gives_each_agents_drop(tmp_path):
    """--reference: the same agents in another cell (30 episodes without a calibration error) against the compared
    runs (their first 2 episodes with it): each agent's drop, and the seeds' drop paired against the baseline's."""
    base = _doc(tmp_path / "b.json", "h2rl", [20, 30], [45, 50], calibration_error="tilt:1")
    seeds = [_doc(tmp_path / f"s{i}.json", "ppo", [20 + i, 30 + i], [45, 50], calibration_error="tilt:1") for i in (1, 2, 3)]
    ref = [_doc(tmp_path / "rb.json", "h2rl", [40, 50, 99], [45, 50, 99])]
    ref += [_doc(tmp_path / f"r{i}.json", "ppo", [40, 50, 99], [45, 50, 99]) for i in (1, 2, 3)]
    r = twin_compare.compare(base, seeds, "ft", ref)["reference"]
    assert r["differs_in"] == ["calibration_error"] and r["base_exec_su"] == pytest.approx(45) and r["base_drop"] == pytest.approx(20)
    assert r["drop"]["value"] == pytest.approx(0.18) and r["drop_minus_base"]["ci95"] == pytest.approx([-0.03, -0.01])
    md = twin_compare.markdown(twin_compare.compare(base, seeds, "ft", ref))
    assert "differing in calibration_error" in md and "drop to this cell 20.00 (baseline)" in md
    with pytest.raises(twin_compare.CompareError, match="one per seed"):
        twin_compare.compare(base, seeds, "ft", ref[:2])
    other = _doc(tmp_path / "o.json", "ppo", [40, 50], [45, 50], seed=1)
    with pytest.raises(twin_compare.CompareError, match="same box sequences"):
        twin_compare.compare(base, seeds, "ft", [*ref[:3], other])
    short = _doc(tmp_path / "sh.json", "ppo", [40], [45])
    with pytest.raises(twin_compare.CompareError, match=r"lacks episodes \[1\]"):
        twin_compare.compare(base, seeds, "ft", [*ref[:3], short])
