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


def test_a_result_says_when_its_agent_is_not_the_file_shipped_now(tmp_path):
    run = json.loads((RESULTS / "real_sim_env2r-ideal-plain.json").read_text())
    shipped = "agents/checkpoints/env2_student.pt"
    now = report._digest(Path(__file__).resolve().parents[2] / shipped)
    for name, digest in (("real_sim_now.json", now), ("real_sim_before.json", "0123456789abcdef")):
        agents = {"h2rl": {"checkpoint": f"/home/agents/clone/{shipped}", "sha256": digest, "step": 5}}
        (tmp_path / name).write_text(json.dumps({**run, "agents": agents}))
    lines = [line for line in report.render(tmp_path).splitlines() if line.startswith("Learned agents:")]
    assert lines == [f"Learned agents: h2rl `{shipped}` (5 steps, sha256 0123456789abcdef, not the file at that path now).",
                     f"Learned agents: h2rl `{shipped}` (5 steps, sha256 {now})."]


def test_a_recorded_checkpoint_path_maps_into_the_repository():
    assert report._repo_path(str(report.ROOT / "agents/checkpoints/env2_ppo.pt")) == "agents/checkpoints/env2_ppo.pt"
    assert report._repo_path("/srv/agents/x/agents/checkpoints/seeds/a/checkpoint.pt") == "agents/checkpoints/seeds/a/checkpoint.pt"
    assert report._repo_path("/tmp/runs/p_s1/checkpoint.pt") == "/tmp/runs/p_s1/checkpoint.pt"
    assert report._repo_path("agents/checkpoints/env2_student.pt") == "agents/checkpoints/env2_student.pt"
