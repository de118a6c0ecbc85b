"""docs/tools/paired_runs.py: two main-job JSONs of the same episodes, paired per episode."""
import importlib.util
import json
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("paired_runs", Path(__file__).resolve().parents[2] / "docs/tools/paired_runs.py")
paired_runs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(paired_runs)


def _doc(path, su, **over):
    doc = {"command": "x", "boxes": "env2r", "rules": "literal", "seed": 0, "max_boxes": 30, **over,
           "episodes_detail": {"h2rl": [{"episode": e, "exec_su": v / 100} for e, v in enumerate(su)]}}
    path.write_text(json.dumps(doc))
    return str(path)


def test_paired_difference_and_refusals(tmp_path, capsys):
    a = _doc(tmp_path / "a.json", [50, 40, 30, 60])
    b = _doc(tmp_path / "b.json", [48, 40, 31, 56])  # differences +2, 0, -1, +4: mean 1.25 points
    assert paired_runs.main([a, b]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1]
    assert row.startswith("| h2rl | 45.00 | 43.75 | 1.25 [") and row.endswith("| 2 / 1 |")
    other = _doc(tmp_path / "c.json", [50, 40, 30, 60], rules="paper")
    assert paired_runs.main([a, other]) == 2
    assert capsys.readouterr().err.strip() == "error: the files differ in rules: pass two runs of the same episodes"
    short = _doc(tmp_path / "d.json", [50, 40])
    assert paired_runs.main([a, short]) == 2 and "other episodes (4 and 2)" in capsys.readouterr().err


def _sweep(path, su_by_point, **over):
    doc = {"command": "x", "boxes": "env2r", "rules": "literal", "seed": 0, "max_boxes": 30, "sweep": "noise",
           "episodes": 3, **over,
           "rows": [{"point": p, "policy": "h2rl", "exec_su_episodes": su} for p, su in su_by_point.items()]}
    path.write_text(json.dumps(doc))
    return str(path)


def test_two_sweeps_pair_point_by_point(tmp_path, capsys):
    a = _sweep(tmp_path / "a.json", {"none": [50, 40, 30], "high": [45, 40, 20]})
    b = _sweep(tmp_path / "b.json", {"none": [50, 40, 30], "high": [39, 40, 23]})  # high: +6, 0, -3: 1.00 point
    assert paired_runs.main([a, b]) == 0
    rows = capsys.readouterr().out.strip().splitlines()[-2:]
    assert rows[0] == "| none / h2rl | 40.00 | 40.00 | 0.00 [0.00, 0.00] | 0 / 0 |"
    assert rows[1].startswith("| high / h2rl | 35.00 | 34.00 | 1.00 [") and rows[1].endswith("| 1 / 1 |")
    other = _sweep(tmp_path / "c.json", {"none": [50, 40, 30]}, sweep="calibration")
    assert paired_runs.main([a, other]) == 2
    assert capsys.readouterr().err.strip() == ("error: the sweeps differ in sweep: pass two sweeps of the same kind and "
                                               "episodes")
    run = _doc(tmp_path / "r.json", [50, 40, 30])
    with pytest.raises(SystemExit) as e:
        paired_runs.main([a, run])
    assert e.value.code == 2
    assert "one file is a sweep and the other a run" in capsys.readouterr().err
