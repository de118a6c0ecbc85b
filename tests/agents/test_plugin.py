"""--policy module.path:factory: a packer defined in its own file runs through eval.grid and eval.real_sim."""
import json
import textwrap

import pytest

PACKER = '''
"""A packer outside the project: the lowest feasible action index (r = 0 first, then x, then y)."""
import torch


def make(box_set, rules, device):
    W, L, _ = box_set.bin_size

    def act(heightmap, box, mask):
        flat = mask.reshape(mask.shape[0], -1).to(torch.int8)
        a = flat.argmax(1)
        return torch.stack([a // (W * L), a % (W * L) // L, a % L], 1)

    return act


not_callable = 3


def bad_shape(box_set, rules, device):
    return lambda heightmap, box, mask: torch.zeros(3, dtype=torch.long)
'''


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    (tmp_path / "corner_packer.py").write_text(textwrap.dedent(PACKER))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_a_plugin_runs_on_the_grid_and_matches_its_definition(plugin_dir, capsys):
    import torch

    from agents.boxes import load_box_set
    from agents.policy import evaluate, get_ruleset
    from eval import grid

    assert grid.main(["--env", "env2", "--rules", "paper", "--policy", "corner_packer:make", "--episodes", "40", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # the same packer written here, through the library's evaluator, gives the same number
    bs, rs = load_box_set("env2"), get_ruleset("paper")
    W, L, _ = bs.bin_size

    def corner(b):
        a = b.mask.reshape(b.mask.shape[0], -1).to(torch.int8).argmax(1)
        return torch.stack([a // (W * L), a % (W * L) // L, a % L], 1)

    ref = evaluate(corner, bs, 40, seed=0, rules=rs.rules)
    assert out["policy"] == "corner_packer:make"
    assert out["su_volume_mean"] == pytest.approx(ref.su_mean) and 0.2 < out["su_volume_mean"] < 0.8
    assert out["compactness_mean"] == pytest.approx(ref.compactness_mean)


def test_a_plugin_runs_in_the_twin(plugin_dir, tmp_path):
    from eval import real_sim

    js = tmp_path / "run.json"
    assert real_sim.main(["--policy", "corner_packer:make", "--episodes", "1", "--max-boxes", "2", "--seed", "1",
                          "--rrd", "none", "--json", str(js), "--workers", "1", "--quiet"]) == 0
    doc = json.loads(js.read_text())
    ep = doc["episodes_detail"]["corner_packer:make"][0]
    assert [tuple(s["action"]) for s in ep["steps"]][0] == (0, 0, 0) and ep["exec_su"] > 0


@pytest.mark.parametrize("spec, needle", [
    ("no_such_module_xyz:make", "cannot import 'no_such_module_xyz'"),
    ("corner_packer:missing", "has no 'missing'"),
    ("corner_packer:not_callable", "not a callable factory"),
    ("corner_packer:bad_shape", "expected [B, 3]"),
    ("corner_packer:", "expected module.path:factory"),
])
def test_a_bad_plugin_is_a_one_line_error_before_any_work(plugin_dir, spec, needle, capsys):
    from eval import grid, real_sim

    assert grid.main(["--env", "env2", "--policy", spec, "--episodes", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err, err
    assert real_sim.main(["--policy", spec, "--episodes", "1", "--rrd", "none", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err, err
