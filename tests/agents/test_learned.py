"""agents.learned: checkpoints -> policy and critic callables; one-line errors for bad checkpoints."""
import json
from pathlib import Path

import pytest
import torch

from agents import learned
from agents.engine import PackingBatch
from agents.nets import ActorNet, CriticNet, net_config
from agents.atomic import atomic_save
from agents.checkpoint import CKPT_FORMAT


def fake_checkpoint(path, env="env1", kind="student", bin_size=(20, 20, 20), actor=True, rules="default", support=0.9,
                    seed=0):
    torch.manual_seed(seed)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    a = ActorNet(bin_size) if actor else None
    c = CriticNet(bin_size)
    ck = {"format": CKPT_FORMAT, "kind": kind, "env": env, "rules": rules, "bin_size": list(bin_size),
          "nets": net_config(a, c), "actor": a.state_dict() if a else None, "critic": c.state_dict(),
          "optim": {}, "rng": {"torch": torch.get_rng_state()}, "args": {"seed": 1, "threads": 1, "support": support},
          "step": 0, "iteration": 0, "wall_s": 0.0, "git_commit": "x", "device": "cpu"}
    atomic_save(ck, path)
    return path


def test_policy_acts_feasibly_and_critic_gives_values(tmp_path):
    agent = learned.load_agent("env1", "h2rl", checkpoint=fake_checkpoint(tmp_path / "a.pt"))
    b = PackingBatch("env1", 8, seed=3)
    b.reset()
    for _ in range(3):
        act = agent(b)  # the agents.policy form
        assert act.shape == (8, 3) and act.dtype == torch.int64
        ok = b.mask[torch.arange(8), act[:, 0], act[:, 1], act[:, 2]]
        alive = b.mask.flatten(1).any(1)
        assert bool(ok[alive].all())  # greedy under the env mask never picks an infeasible action
        b.step(act)
    v = agent.value(b.heightmap, b.box)
    assert v.shape == (8,) and torch.isfinite(v).all()


def test_predicted_mask_mode_uses_the_feasibility_head(tmp_path):
    agent = learned.load_agent("env1", "ppo", checkpoint=fake_checkpoint(tmp_path / "a.pt", kind="ppo"), mask_mode="predicted")
    b = PackingBatch("env1", 4, seed=0)
    b.reset()
    from agents.grid import inside_bin

    inside = inside_bin(b.box, 20, 20).flatten(1)
    allowed = (agent.feasibility(b.heightmap, b.box) > 0.5) & inside
    act = agent.act(b.heightmap, b.box)  # no env mask needed
    flat = act[:, 0] * 400 + act[:, 1] * 20 + act[:, 2]
    has = allowed.any(1)
    assert bool(allowed[torch.arange(4), flat][has].all())
    assert bool(inside[torch.arange(4), flat].all())  # never a footprint outside the bin, predicted or not
    # inside_bin is the bin's geometry: for a 14 x 6 box, x + 14 <= 20 at r = 0 and x + 6 <= 20 at r = 1
    ins = inside_bin(torch.tensor([[14, 6, 8]]), 20, 20)[0]
    assert ins[0].sum(0)[0] == 7 and ins[0].sum(1)[0] == 15 and ins[1].sum(0)[0] == 15 and ins[1].sum(1)[0] == 7


def test_under_lid_is_the_bins_height_by_arithmetic():
    """A placement is under the lid where the footprint's highest cell plus the box's height is at most H; the
    same as the env mask's height test, and False past the walls."""
    from agents.grid import feasibility_mask

    hm = torch.zeros(1, 20, 20, dtype=torch.long)
    hm[0, 5, 5] = 15  # one tall cell: a 4-high box whose footprint covers it would reach 19 (fits), 6-high 21 (not)
    lid4 = learned.under_lid(hm, torch.tensor([[3, 2, 4]]), 20).reshape(2, 20, 20)
    lid6 = learned.under_lid(hm, torch.tensor([[3, 2, 6]]), 20).reshape(2, 20, 20)
    assert bool(lid4[0, 3:6, 4:6].all()) and not bool(lid6[0, 3:6, 4:6].any())  # r = 0 footprints 3 x 2 over (5, 5)
    assert int((~lid6[0, :18, :19]).sum()) == 3 * 2 and not bool(lid6[0, 18:].any())  # only those, and the walls
    full = feasibility_mask(hm, torch.tensor([[3, 2, 6]]), 20, 1e-6).reshape(2, 20, 20)  # ~no support test: height, walls
    assert torch.equal(full, lid6)


def test_predicted_lid_mode_never_picks_a_box_over_the_lid(tmp_path):
    """mask_mode predicted-lid: the head's allowed set cut by under_lid; on stacks near the top the pick stays under."""
    agent = learned.load_agent("env1", "ppo", checkpoint=fake_checkpoint(tmp_path / "a.pt", kind="ppo"),
                               mask_mode="predicted-lid")
    g = torch.Generator().manual_seed(0)
    hm = torch.randint(10, 19, (6, 20, 20), generator=g)
    box = torch.tensor([[4, 4, 3], [2, 6, 5], [6, 2, 2], [3, 3, 8], [5, 5, 1], [2, 2, 4]])
    lid = learned.under_lid(hm, box, 20)
    act = agent.act(hm, box)
    flat = act[:, 0] * 400 + act[:, 1] * 20 + act[:, 2]
    has = lid.any(1)
    assert bool(lid[torch.arange(6), flat][has].all())
    allowed = (agent.feasibility(hm, box) > 0.5) & lid
    assert bool(allowed[torch.arange(6), flat][allowed.any(1)].all())


def test_export_writes_small_checkpoint_and_card(tmp_path):
    src = fake_checkpoint(tmp_path / "run.pt")
    card = learned.export(str(src), str(tmp_path / "env1_student.pt"), "python -m agents.train ...", episodes=8, seed=1)
    assert (tmp_path / "env1_student.json").is_file() and card["episodes"] == 8 and 0 <= card["su_mean"] <= 1
    for key in ("command", "git_commit", "seed", "steps", "wall_s", "device", "su_mean"):
        assert key in card
    small = torch.load(tmp_path / "env1_student.pt", weights_only=False)
    assert "optim" not in small
    # the card's SU is reproducible from the exported file
    agent = learned.load_agent("env1", "h2rl", checkpoint=tmp_path / "env1_student.pt")
    su = learned.evaluate_su(agent, "env1", 8, seed=1)
    assert abs(sum(su) / 8 - card["su_mean"]) < 1e-9
    assert card["spot_check"]["episodes"] == 8 and card["spot_check"]["su"] == su  # every episode when under 32
    assert learned.evaluate_su(agent, "env1", 3, seed=1) == su[:3]  # an episode's SU does not depend on the batch


def test_export_copies_the_curve_logs(tmp_path):
    """--logs: the run's curve scalars (greedy and collected-episode SU, wall time) go beside the export; others not."""
    src = fake_checkpoint(tmp_path / "run" / "checkpoint.pt")
    logs = tmp_path / "run" / "logs" / "scalars"
    for rel in ("eval/su.csv", "train/su.csv", "time/wall_s.csv", "loss/critic.csv"):
        (logs / rel).parent.mkdir(parents=True, exist_ok=True)
        (logs / rel).write_text(f"64,{len(rel)}\n")
    learned.export(str(src), str(tmp_path / "out" / "checkpoint.pt"), "x", episodes=2, seed=1, logs=True)
    got = sorted(str(p.relative_to(tmp_path / "out" / "logs" / "scalars")) for p in (tmp_path / "out").rglob("*.csv"))
    assert got == ["eval/su.csv", "time/wall_s.csv", "train/su.csv"]
    assert (tmp_path / "out" / "logs" / "scalars" / "train/su.csv").read_text() == "64,12\n"


def test_export_measures_under_the_runs_rules(tmp_path):
    from agents.grid import GridRules

    src = fake_checkpoint(tmp_path / "run.pt", rules="paper", support=0.5)
    card = learned.export(str(src), str(tmp_path / "env1-paper_student.pt"), "x", episodes=8, seed=1)
    assert card["support"] == 0.5 and 0 < card["compactness_mean"] <= 1
    agent = learned.load_agent("env1", "h2rl", checkpoint=tmp_path / "env1-paper_student.pt")
    loose = learned.evaluate_su(agent, "env1", 8, seed=1, rules=GridRules(0.5))
    assert abs(sum(loose) / 8 - card["su_mean"]) < 1e-9


def test_checkpoint_errors(tmp_path):
    good = fake_checkpoint(tmp_path / "a.pt")
    with pytest.raises(learned.CheckpointError, match="trained on env 'env1', not 'env2'"):
        learned.load_agent("env2", "h2rl", checkpoint=good)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(good.read_bytes()[:100])
    with pytest.raises(learned.CheckpointError, match="corrupt"):
        learned.load_agent("env1", "h2rl", checkpoint=bad)
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(learned.CheckpointError, match="not a boxtwin.h2rl/1 file"):
        learned.load_agent("env1", "h2rl", checkpoint=tmp_path / "other.pt")
    with pytest.raises(learned.CheckpointError, match="not found"):
        learned.load_agent("env1", "h2rl", checkpoint=tmp_path / "missing.pt")
    teacher = learned.load_agent("env1", "teacher", checkpoint=fake_checkpoint(tmp_path / "t.pt", kind="teacher", actor=False))
    with pytest.raises(learned.CheckpointError, match="critic only"):
        teacher.act(torch.zeros(1, 20, 20, dtype=torch.long), torch.ones(1, 3, dtype=torch.long), torch.ones(1, 800, dtype=torch.bool))


def test_export_cli_error_is_one_line(tmp_path, capsys):
    (tmp_path / "bad.pt").write_bytes(b"garbage")
    with pytest.raises(SystemExit) as e:
        learned.main(["export", str(tmp_path / "bad.pt"), "--out", str(tmp_path / "o.pt"), "--command", "x"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "corrupt" in err[0]


def test_rules_pick_the_shipped_agent_trained_under_them(capsys):
    paper = learned.load_agent("env1", "h2rl", rules="paper")
    assert paper.rules == "paper"
    assert learned.load_agent("env1", "h2rl").rules in ("default", "literal")
    custom = learned.load_agent("env1", "h2rl", rules="nosuchrules")  # none shipped: the literal agent, with a note
    assert custom.rules in ("default", "literal") and "literal-rules agent acts" in capsys.readouterr().err


SHIPPED_CARDS = sorted((Path(__file__).resolve().parents[2] / "agents" / "checkpoints").glob("*.json"))


@pytest.mark.parametrize("card", SHIPPED_CARDS, ids=lambda p: p.stem)
def test_each_shipped_agent_reproduces_its_card(card):
    """The card's numbers from the shipped weights, on its eval seed under the rules the run trained on: a learner's
    per-episode SU and compactness on the card's spot-check episodes (all its episodes where it has none), a
    teacher's mean V(s0)."""
    from agents.boxes import load_box_set
    from agents.engine import PackingBatch
    from agents.evaluate import evaluate
    from agents.checkpoint import load_checkpoint

    c = json.loads(card.read_text())
    ck = load_checkpoint(card.with_suffix(".pt"))
    bs, rules = load_box_set(ck["env"]), learned.training_rules(ck)
    agent = learned.LearnedAgent(ck)
    if c["kind"] == "teacher":
        b = PackingBatch(bs, c["episodes"], seed=c["eval_seed"], rules=rules)
        b.reset()
        assert agent.value(b.heightmap, b.box).mean().item() == pytest.approx(c["value_s0_mean"], abs=1e-6)
        return
    spot = c.get("spot_check")
    if spot is not None:
        r = evaluate(agent, bs, spot["episodes"], seed=c["eval_seed"], rules=rules)
        assert list(r.su) == pytest.approx(spot["su"], abs=1e-9)
        assert list(r.compactness) == pytest.approx(spot["compactness"], abs=1e-9)
        assert len(set(spot["su"])) > spot["episodes"] // 2  # episodes that tell one agent from another
        return
    r = evaluate(agent, bs, c["episodes"], seed=c["eval_seed"], rules=rules)
    assert sum(r.su) / len(r.su) == pytest.approx(c["su_mean"], abs=1e-9)
    if "compactness_mean" in c:
        assert sum(r.compactness) / len(r.compactness) == pytest.approx(c["compactness_mean"], abs=1e-9)
