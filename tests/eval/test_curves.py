"""eval.curves: the logged scalars it reads, the moving mean and the band over seeds."""
import pytest

from eval import curves


def _run(d, su, metric="train/su"):
    for name, rows in ((metric, su), ("time/wall_s", [(s, 10.0 * s) for s, _ in su])):
        f = d / "logs" / "scalars" / f"{name}.csv"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("".join(f"{s},{v}\n" for s, v in rows))
    return d


def test_moving_mean_and_seed_band(tmp_path):
    a = _run(tmp_path / "a", [(64, 0.4), (128, 0.6), (192, 0.2)])
    b = _run(tmp_path / "b", [(64, 0.2), (128, 0.2), (192, 0.2)])
    steps, wall, su = curves.curve(a, "train/su", window=2)
    assert steps == [64, 128, 192] and wall == [640.0, 1280.0, 1920.0] and su == pytest.approx([0.4, 0.5, 0.4])
    steps, _, mean, lo, hi = curves.seed_curves([a, b], "train/su")
    assert mean == pytest.approx([0.3, 0.4, 0.2]) and lo == pytest.approx([0.2, 0.2, 0.2]) and hi == pytest.approx([0.4, 0.6, 0.2])
    with pytest.raises(FileNotFoundError, match="eval/su.csv"):
        curves.curve(a)  # a fine-tuning run without greedy evaluations logged


def test_cli_plots_and_refuses_a_bad_window(tmp_path, capsys):
    a = _run(tmp_path / "a", [(64, 0.4), (128, 0.6)])
    out = tmp_path / "c.png"
    curves.main(["--run", f"ft={a}", "--metric", "train/su", "--window", "2", "--out", str(out)])
    assert out.stat().st_size > 1000
    with pytest.raises(SystemExit) as e:
        curves.main(["--run", f"ft={a}", "--window", "0", "--out", str(out)])
    assert e.value.code == 2 and "--window must be >= 1" in capsys.readouterr().err
