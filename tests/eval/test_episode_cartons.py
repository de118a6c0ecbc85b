"""docs/tools/episode_cartons.py: an episode's cartons as the cell profile draws them."""
import importlib.util
from pathlib import Path

spec = importlib.util.spec_from_file_location("episode_cartons", Path(__file__).resolve().parents[2] / "docs/tools/episode_cartons.py")
episode_cartons = importlib.util.module_from_spec(spec)
spec.loader.exec_module(episode_cartons)


def test_drawn_sizes_and_refusals(capsys):
    assert episode_cartons.main(["--profile", "real:cartons", "--boxes", "6"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    # episode 0 of seed 0, the main job's: its sixth carton is the one main-job.md traces (158.1 x 159.0 x 62.1 mm)
    assert lines[0] == "episode 0, seed 0, profile real:cartons: outer size [mm] catalogue -> drawn"
    assert lines[1] == "  0 R14-12-10  138.0 x 117.0 x 97.0  ->  139.6 x 117.8 x 96.4" and len(lines) == 7
    assert lines[6] == "  5 R16-16-06  158.0 x 158.0 x 59.0  ->  158.1 x 159.0 x 62.1"
    assert episode_cartons.main(["--profile", "ideal", "--boxes", "1"]) == 0  # ideal draws nothing
    assert capsys.readouterr().out.strip().splitlines()[1] == "  0 R14-12-10  138.0 x 117.0 x 97.0  ->  138.0 x 117.0 x 97.0"
    assert episode_cartons.main(["--episode", "-1"]) == 2
    assert episode_cartons.main(["--profile", "nosuch"]) == 2
    assert "unknown profile 'nosuch'" in capsys.readouterr().err
