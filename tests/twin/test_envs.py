"""twin.envs: the placement-level twin as a dm_env environment, against the main job and dm_env's contract."""
import json

import dm_env
import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

from twin.envs import ENDS, PLACEMENT_OUTCOMES, GridPolicy, TwinEnvError, make_placement_env


def play(env, act):
    """One episode: (timesteps after the first, the first)."""
    first = env.reset()
    out = []
    ts = first
    while not ts.last():
        ts = env.step(act(ts.observation))
        out.append(ts)
    return out, first


def test_the_env_plays_what_the_main_job_plays(tmp_path):
    """Same seed, same episode, same policy: the env's decisions, outcomes, rewards and end are the main job's."""
    from agents.policy import get_ruleset, make_policy
    from eval import real_sim

    js = tmp_path / "run.json"
    assert real_sim.main(["--policy", "heuristic", "--episodes", "1", "--max-boxes", "3", "--seed", "3", "--rrd", "none",
                          "--json", str(js), "--workers", "1", "--quiet"]) == 0
    ep = json.loads(js.read_text())["episodes_detail"]["heuristic"][0]

    env = make_placement_env("env2r", seed=3, max_boxes=3)
    pol = GridPolicy(make_policy("heuristic", env.grid_set, seed=3 * 100_003 + 0,
                                 reading=get_ruleset("literal").reading), env)
    W, L = env.W, env.L
    chosen = []
    steps, first = play(env, lambda obs: chosen.append(pol(obs)) or chosen[-1])
    assert first.step_type == dm_env.StepType.FIRST and first.observation["action_mask"].any()
    actions = [tuple(st["action"]) for st in ep["steps"]]
    assert len(steps) == len(actions) == 3
    assert [(a // (W * L), a % (W * L) // L, a % L) for a in chosen] == actions
    assert [PLACEMENT_OUTCOMES[int(t.observation["placement"])] for t in steps] == [st["outcome"] for st in ep["steps"]]
    assert ENDS[int(steps[-1].observation["end"])] == ep["end"] == "max_boxes"
    assert steps[-1].discount == 1.0  # truncated, not terminated
    su = sum(t.reward for t in steps) / env.bin_volume
    assert su == pytest.approx(ep["exec_su"]) and su > 0.05
    assert float(steps[-1].observation["su"][0]) == pytest.approx(ep["exec_su"], abs=1e-6)
    env.close()


@pytest.mark.parametrize("action", [-1, 10 ** 9, 1.5, "masked"])
def test_a_bad_action_ends_the_episode_with_a_named_outcome(action):
    env = make_placement_env("env2r", seed=1, max_boxes=2, noise="none")
    ts = env.reset()
    if action == "masked":
        action = int(np.flatnonzero(~ts.observation["action_mask"])[0])
    ts = env.step(action)
    assert ts.last() and ts.discount == 0.0 and ts.reward == 0.0
    assert ENDS[int(ts.observation["end"])] == "infeasible_action" == env.info.end
    assert PLACEMENT_OUTCOMES[int(ts.observation["placement"])] == "infeasible_action"
    assert not ts.observation["action_mask"].any()
    assert env.step(0).first() and env.episode == 1  # the next step starts the next episode
    env.close()


@pytest.mark.parametrize("kwargs, needle", [
    ({"profile": "real"}, "unknown option profile"),
    ({"rules": "nosuch"}, "unknown rule set"),
    ({"max_boxes": 0}, "max_boxes must be >= 1"),
    ({"noise": "nosuch"}, "nosuch"),
])
def test_bad_options_are_one_line_errors(kwargs, needle):
    with pytest.raises(TwinEnvError) as e:
        make_placement_env("env2r", **kwargs)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_box_set_for_another_bin_is_refused():
    with pytest.raises(TwinEnvError, match="calibration is for a"):
        make_placement_env("env1")


class PlacementEnvConformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's contract, with an action sequence through a truncation, an infeasible action and resets."""

    def make_object_under_test(self):
        return make_placement_env("env2r", seed=5, max_boxes=2, noise="none", include_depth=True,
                                  include_true_heightmap=True)

    def make_action_sequence(self):
        env = self.environment

        def feasible():
            m = env.observation["action_mask"]
            return int(np.flatnonzero(m)[0]) if m.any() else 0

        # box 1, box 2 (truncation at max_boxes), reset, an infeasible action (termination), reset, box 1
        for kind in ("ok", "ok", "any", "bad", "any", "ok"):
            yield np.int64(feasible() if kind == "ok" else (-1 if kind == "bad" else 0))


if __name__ == "__main__":
    absltest.main()
