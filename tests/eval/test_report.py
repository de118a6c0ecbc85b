"""eval.report's headings: a run or sweep with --motion values gets a section that names them."""
import json
from pathlib import Path

from eval import report

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"


def test_motion_values_name_their_sections(tmp_path):
    run = json.loads((RESULTS / "real_sim_env2r-ideal-plain.json").read_text())
    sweep = json.loads((RESULTS / "real_sweep_noise_real-cell.json").read_text())
    (tmp_path / "real_sim_a.json").write_text(json.dumps(run))
    (tmp_path / "real_sim_b.json").write_text(json.dumps({**run, "motion": {"nudge_margin": 1.0, "max_nudges": 2}}))
    (tmp_path / "real_sweep_c.json").write_text(json.dumps({**sweep, "motion": {"wall_guard_speed": 0.15}}))
    heads = [line for line in report.render(tmp_path).splitlines() if line.startswith("## The main job") or
             line.startswith("## Robustness")]
    assert heads == ["## The main job in the twin: env2r, rules literal",
                     "## The main job in the twin: env2r, rules literal, motion nudge_margin=1 max_nudges=2",
                     "## Robustness sweep of the main job: noise, rim tracking off, 5 frames fused, opening on, plan anchor "
                     "4.9 mm, motion wall_guard_speed=0.15, profile real"]
