"""agents.feas_distill: the actor learns to keep off infeasible actions while its masked choices and the rest of
the checkpoint stay as they were."""
import torch

from agents import feas_distill
from agents.boxes import load_box_set
from agents.checkpoint import load_checkpoint
from agents.learned import LearnedAgent, training_rules

# the Env-1 literal-rule H2RL seed 3 as trained, without E_inf (the shipped agent is its distilled copy)
UNDISTILLED = "agents/checkpoints/seeds/env1-literal-placement-inf0-300k_student_s3/checkpoint.pt"


def _greedy_rates(actor, data):
    """(share of states whose unmasked argmax is infeasible, share whose masked argmax is the old actor's)."""
    with torch.no_grad():
        logits = actor(data["heightmap"].long(), data["box"].long())[0]
    m, old = data["mask"], data["old_logits"].float()
    has_inf = ~m.all(1)
    bad = (m.gather(1, logits.argmax(1, keepdim=True)).squeeze(1) == 0) & has_inf
    keep = logits.masked_fill(~m, float("-inf")).argmax(1) == old.masked_fill(~m, float("-inf")).argmax(1)
    return bad.float().mean().item(), keep.float().mean().item()


def test_distillation_moves_the_greedy_choice_off_infeasible_actions(tmp_path):
    src = UNDISTILLED  # its unmasked argmax is mostly infeasible
    a = feas_distill.Args(init=str(src), out=str(tmp_path / "d"), episodes=32, epochs=8, replay_episodes=4,
                          eval_episodes=0, lr=3e-3, margin_coef=3.0, minibatch=32)
    feas_distill.distill(a, progress=lambda s: None)
    ck, new = load_checkpoint(src), load_checkpoint(tmp_path / "d" / "checkpoint.pt")
    assert all(torch.equal(new["critic"][k], v) for k, v in ck["critic"].items())  # only the actor changes
    assert new["args"] == ck["args"] and new["distill"]["args"]["epochs"] == 8 and len(new["distill"]["history"]) == 8
    old_actor, new_actor = LearnedAgent(ck).actor, LearnedAgent(new).actor
    # held-out states: greedy episodes of another seed, labelled by the old actor
    held = feas_distill.collect(None, old_actor, load_box_set("env1"), training_rules(ck), 16, 777, 0, "greedy",
                                torch.Generator().manual_seed(0))
    bad0, _ = _greedy_rates(old_actor, held)
    bad1, keep1 = _greedy_rates(new_actor, held)
    assert bad0 > 0.9 and bad1 < bad0 - 0.4, (bad0, bad1)  # measured 1.00 -> 0.41
    assert keep1 > 0.7, keep1  # measured 0.81
