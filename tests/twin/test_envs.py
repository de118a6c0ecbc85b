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


# the placement env's default cell and perception, as main-job flags
ENV_CELL = ("--profile", "ideal", "--anchor", "0", "--opening", "off")


def test_the_env_plays_what_the_main_job_plays(tmp_path):
    """Same seed, same episode, same policy, the main job's default cell and perception (real profile, plan anchor,
    opening): the env's decisions, outcomes, rewards and end are the main job's."""
    from agents.policy import get_ruleset, make_policy
    from eval import real_sim

    js = tmp_path / "run.json"
    assert real_sim.main(["--policy", "heuristic", "--episodes", "1", "--max-boxes", "3", "--seed", "3", "--rrd", "none",
                          "--json", str(js), "--workers", "1", "--quiet"]) == 0
    doc = json.loads(js.read_text())
    assert (doc["profile"], doc["anchor_mm"], doc["opening"]) == ("real", 4.9, True)  # the main job's defaults
    ep = doc["episodes_detail"]["heuristic"][0]

    env = make_placement_env("env2r", seed=3, max_boxes=3, profile="real", anchor_mm=4.9, opening=True)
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
    ({"gravity": 1.0}, "unknown option gravity"),
    ({"profile": "lab"}, "profile: unknown profile 'lab'"),
    ({"rules": "nosuch"}, "unknown rule set"),
    ({"max_boxes": 0}, "max_boxes must be >= 1"),
    ({"noise": "nosuch"}, "nosuch"),
    ({"anchor_mm": 5.0}, "anchor_mm must be in [0, 5)"),
    ({"region_mm": 10.0}, "region_mm 10 needs the plan anchor on (anchor_mm > 0)"),
    ({"anchor_mm": 4.9, "region_mm": 20.0}, "region_mm must be in [0, 20) mm"),
])
def test_bad_options_are_one_line_errors(kwargs, needle):
    with pytest.raises(TwinEnvError) as e:
        make_placement_env("env2r", **kwargs)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_box_set_for_another_bin_is_refused():
    with pytest.raises(TwinEnvError, match="calibration .* is for a"):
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


# ------------------------------------------------------------------------------------ joint level
def scripted_pick(env, release_over_bin: bool, drop_height: float = 0.01):
    """Joint set-points and suction commands that pick the box at the station (mink IK, joint-space
    interpolation at <= 1 rad/s), lift it and release it either over the bin centre just above the floor
    or where it was lifted (outside the bin). A generator: it reads the state when it starts."""
    from twin.motion import HOME_YAW, ArmIK, build_ik_model, tool_down

    task, p = env.task, env.physics
    h = task.handles
    W, L, H = task.grid_set.bin_size
    c = task.grid_set.cell_mm / 1000.0
    ik = ArmIK(build_ik_model(task.grid_set.bin_size, task.grid_set.cell_mm))
    q = p.data.qpos[h.qadr].copy()
    ik.set_q(q)
    g = h.box_geom[task.current]
    box, half = p.data.geom_xpos[g].copy(), p.model.geom_size[g].copy()
    top = box[2] + half[2]
    rot = tool_down(HOME_YAW)
    o = p.data.site_xpos[h.bin_origin].copy()
    high = o[2] + H * c + 2 * half[2] + 0.08
    centre = o + np.array([W * c / 2, L * c / 2, 0.0])
    plan = [((box[0], box[1], top + 0.03), 0.0, 0), ((box[0], box[1], top - 0.0005), 0.0, 20), ((box[0], box[1], top - 0.0005), 1.0, 20),
            ((box[0], box[1], high), 1.0, 0)]
    if release_over_bin:
        plan += [((centre[0], centre[1], high), 1.0, 0), ((centre[0], centre[1], o[2] + 2 * half[2] + drop_height), 1.0, 20)]
    plan += [(None, 0.0, 150)]
    if release_over_bin:  # clear the camera's view of the bin
        plan += [((centre[0], centre[1], high), 0.0, 0), ((box[0], box[1], high), 0.0, 15)]
    for target, suction, hold in plan:
        if target is not None:
            res = ik.solve(np.array(target), rot)
            assert res.converged, target
            n = max(1, int(np.ceil(np.max(np.abs(res.q - q)) / 0.01)))
            for u in np.linspace(0, 1, n + 1)[1:]:
                yield np.r_[q + (res.q - q) * u, suction]
            q = res.q
        for _ in range(hold):
            yield np.r_[q, suction]


def test_joint_env_places_a_box_for_its_volume():
    from twin.envs import JOINT_EVENTS, make_joint_env

    env = make_joint_env("env2r", seed=2, max_boxes=2, noise="none")
    ts = env.reset()
    first = env.task.sequence[env.task.current].cells
    held, events, rewards = [], [], []
    for a in scripted_pick(env, release_over_bin=True):
        ts = env.step(a)
        held.append(float(ts.observation["suction_held"]))
        events.append(JOINT_EVENTS[int(ts.observation["event"])])
        rewards.append(ts.reward)
        assert not ts.last()
    assert max(held) == 1.0 and held[-1] == 0.0  # the cup sealed, carried and let go
    assert [e for e in events if e != "none"] == ["placed"]
    assert sum(rewards) == rewards[events.index("placed")] == float(np.prod(first))
    assert env.task.current == 1 and env.task.placed == [0]  # the next box waits at the station
    hm = ts.observation["heightmap"]
    assert hm.max() == first[2]  # the camera sees the box on the floor, at its height
    env.close()


class JointEnvConformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's contract on the joint-level task, through a seal, a lift and a drop outside the bin."""

    def make_object_under_test(self):
        from twin.envs import make_joint_env

        return make_joint_env("env2r", seed=3, max_boxes=2, noise="none", camera_every=50)

    def make_action_sequence(self):
        yield from scripted_pick(self.environment, release_over_bin=False)

    def test_a_box_let_go_outside_the_bin_ends_the_episode(self):
        from twin.envs import JOINT_EVENTS

        env = self.environment
        env.reset()
        for a in scripted_pick(env, release_over_bin=False):
            ts = env.step(a)
            if ts.last():
                break
        assert ts.last() and ts.discount == 0.0 and ts.reward == 0.0
        assert JOINT_EVENTS[int(ts.observation["event"])] == "dropped"


if __name__ == "__main__":
    absltest.main()


def test_the_loop_runs_on_a_replayed_cell(tmp_path):
    """The env's loop against something other than the twin: a finished run's frames and outcomes (twin.cell.ReplayCell)."""
    from agents.policy import get_ruleset, make_policy
    from eval import real_sim
    from twin.cell import Cell, ReplayCell, ReplayError
    from twin.perception import load_calibration

    js, rrd = tmp_path / "run.json", tmp_path / "run.rrd"
    assert real_sim.main(["--policy", "heuristic", "--episodes", "1", "--max-boxes", "3", "--seed", "6", "--noise", "none",
                          "--rrd", str(rrd), "--json", str(js), "--workers", "1", "--quiet", *ENV_CELL]) == 0
    ep = json.loads(js.read_text())["episodes_detail"]["heuristic"][0]
    from agents.boxes import load_box_set

    cell = ReplayCell(str(js), str(rrd), "heuristic", load_box_set("env2r"), load_calibration(None))
    assert isinstance(cell, Cell)
    env = make_placement_env("env2r", seed=6, max_boxes=3, noise="none", cell=cell)
    assert env.twin is None
    pol = GridPolicy(make_policy("heuristic", env.grid_set, seed=6 * 100_003, reading=get_ruleset("literal").reading), env)
    chosen = []
    steps, _ = play(env, lambda obs: chosen.append(pol(obs)) or chosen[-1])
    W, L = env.W, env.L
    assert [(a // (W * L), a % (W * L) // L, a % L) for a in chosen] == [tuple(s["action"]) for s in ep["steps"]]
    assert [PLACEMENT_OUTCOMES[int(t.observation["placement"])] for t in steps] == [s["outcome"] for s in ep["steps"]]
    assert ENDS[int(steps[-1].observation["end"])] == ep["end"]
    # a decision the run did not make cannot be replayed
    env2 = make_placement_env("env2r", seed=6, max_boxes=3, noise="none", cell=cell)
    ts = env2.reset()
    other = int(np.flatnonzero(ts.observation["action_mask"])[-1])
    assert other != chosen[0]
    with pytest.raises(ReplayError, match="follows the recorded decisions"):
        env2.step(other)
    with pytest.raises(ReplayError, match="seed 7"):
        make_placement_env("env2r", seed=7, max_boxes=3, noise="none", cell=cell).reset()
