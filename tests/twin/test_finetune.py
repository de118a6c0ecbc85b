"""twin.finetune: PPO collects in the placement-level twin, starting from a trained agent, and its checkpoint loads."""
import torch

from twin import finetune


def test_a_short_finetune_updates_the_agent_and_saves_a_loadable_checkpoint(tmp_path):
    init = "agents/checkpoints/env2_student.pt"
    run = tmp_path / "ft"
    assert finetune.main(["--init", init, "--workers", "1", "--threads", "1", "--total-steps", "4", "--rollout-len", "4", "--minibatch", "4",
                          "--max-boxes", "3", "--noise", "none", "--eval-every", "0", "--run-dir", str(run), "--seed", "1",
                          "--no-progress"]) == 0
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    before = torch.load(init, weights_only=False)
    assert ck["kind"] == "ppo" and ck["step"] == 4 and ck["args"]["init"] == init
    assert ck["nets"] == before["nets"]  # the nets took the starting agent's shape without net flags
    changed = [k for k in before["actor"] if not torch.equal(before["actor"][k], ck["actor"][k])]
    assert changed  # one PPO update on twin transitions moved the actor
    from agents.learned import load_agent

    agent = load_agent("env2", "ppo", checkpoint=str(run / "checkpoint.pt"))
    assert agent.actor is not None


def test_net_flags_that_contradict_the_starting_agent_are_refused(tmp_path, capsys):
    import pytest

    from agents.train import net_settings

    init = "agents/checkpoints/env2_student.pt"
    own = net_settings(torch.load(init, weights_only=False)["nets"])["features"]
    other = "base" if own != "base" else "placement"
    with pytest.raises(SystemExit) as e:
        finetune.main(["--init", init, "--features", other, "--workers", "1",
                       "--total-steps", "4", "--run-dir", str(tmp_path / "ft"), "--no-progress"])
    assert e.value.code == 2 and f"pass --features {own}" in capsys.readouterr().err
    assert not (tmp_path / "ft" / "checkpoint.pt").exists()


def test_finetune_needs_a_starting_agent(capsys):
    import pytest

    with pytest.raises(SystemExit) as e:
        finetune.main(["--total-steps", "4"])
    assert e.value.code == 2 and "--init CHECKPOINT" in capsys.readouterr().err
