"""eval.real_sim end to end on a short run: heuristic and a (tiny, untrained) learned agent pack boxes in the twin."""
import json

import pytest
import torch

from agents.boxes import load_box_set
from eval import real_sim
from tests.shared import shared_dir

SHORT = ["--episodes", "1", "--max-boxes", "3", "--seed", "3", "--quiet"]


@pytest.fixture(scope="module")
def ppo_checkpoint(tmp_path_factory):
    """A learned agent for the env2 bin, zero training steps: exercises the learned path, not its skill."""
    from agents import train

    def build(d):
        train.train(train.parse_args(["ppo", "--env", "env2", "--num-envs", "16", "--rollout-len", "8", "--minibatch", "64",
                                      "--epochs", "1", "--eval-episodes", "4", "--no-progress", "--run-dir", str(d),
                                      "--total-steps", "0"]))

    return str(shared_dir(tmp_path_factory, "ppo", build) / "checkpoint.pt")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, ppo_checkpoint):
    import contextlib
    import io

    def build(d):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = real_sim.main(["--policy", "heuristic", "ppo", "--checkpoint", ppo_checkpoint, *SHORT,
                                "--rrd", str(d / "run.rrd"), "--json", str(d / "run.json"), "--workers", "2"])
        assert rc == 0, out.getvalue()
        (d / "stdout.txt").write_text(out.getvalue())

    d = shared_dir(tmp_path_factory, "real_sim", build)
    return {"stdout": (d / "stdout.txt").read_text(), "rrd": d / "run.rrd", "doc": json.loads((d / "run.json").read_text())}


def test_whole_path_end_to_end(short_run, ppo_checkpoint):
    from agents.checkpoint import checkpoint_digest

    doc = short_run["doc"]
    assert list(doc["policies"]) == ["heuristic", "ppo"]
    agent = doc["agents"]["ppo"]  # the exact weights: a shipped path holds other agents over time
    assert agent["sha256"] == checkpoint_digest(ppo_checkpoint) and len(agent["sha256"]) == 16 and agent["step"] == 0
    for name, s in doc["policies"].items():
        eps = doc["episodes_detail"][name]
        assert s["episodes"] == len(eps) == 1
        ep = eps[0]
        assert 1 <= ep["placements"] <= 3 and ep["end"] in real_sim.FATAL + ("max_boxes", "no_feasible")
        assert sum(s["outcomes"].values()) == s["placements"] == ep["placements"]
        # boxes of the twin are the grid's boxes: the planned replay accepted every decision here
        assert all(st["grid_ok"] for st in ep["steps"] if st["outcome"] == "placed")
        assert 0 < ep["exec_su"] <= ep["planned_su"] + 1e-9 <= 1
        assert ep["exec_su_mm3"] < ep["exec_su"]  # real boxes are 1-3 mm under their cells
        placed = [st for st in ep["steps"] if st["outcome"] == "placed"]
        assert ep["boxes_resting"] >= len(placed) > 0
        if ep["boxes_resting"] == len(ep["steps"]):  # every box rests in the bin: exec SU is their grid volume
            cells = {k.sku: k.cells for k in load_box_set("env2r").skus}
            vol = sum(cells[st["sku"]][0] * cells[st["sku"]][1] * cells[st["sku"]][2] for st in ep["steps"])
            assert ep["exec_su"] == pytest.approx(vol / 30 ** 3)
        assert all(st["pos_err_mm"] < 5.0 and st["hm_within1"] > 0.9 for st in placed)
        assert s["wall_per_box_s"] > 0
    assert doc["agents"]["ppo"]["checkpoint"].endswith("checkpoint.pt")
    import mujoco  # the machine is recorded: runs of one command that differ can be traced to it
    assert doc["platform"]["packages"]["mujoco"] == mujoco.__version__ and doc["platform"]["cpu_count"] >= 1


def test_rrd_holds_expected_entities(short_run):
    import rerun as rr

    reader = rr.chunk.RrdReader(str(short_run["rrd"]))
    paths = set(reader.store(store=reader.recordings()[0]).schema().entity_paths())
    want = {"/world/bin"}
    for p in ("heuristic", "ppo"):
        want |= {f"/{p}/{e}" for e in ("camera/rgb", "camera/depth", "heightmap/perceived", "heightmap/true",
                                       "heightmap/difference", "world/boxes", "world/robot/links", "world/held",
                                       "world/tcp_path", "world/plan", "action", "episode", "su/executed", "su/planned",
                                       "error/pos_mm")}
    assert want <= paths, want - paths
    # the layout travels with the recording: one blueprint, a tab per policy
    bps = reader.blueprints()
    assert len(bps) == 1
    bp_paths = {str(e) for e in reader.store(store=bps[0]).schema().entity_paths()}
    views = [e for e in bp_paths if e.startswith("/view/") and e.count("/") == 2]
    assert len(views) == 2 * 9  # per policy: 3D cell, depth, rgb, 3 heightmaps, 2 time series, the text log
    panel = {}
    for c in reader.store(store=bps[0]).stream().to_chunks():
        if str(c.entity_path) == "/time_panel":
            rb = c.to_record_batch()
            panel.update({n: rb.column(n).to_pylist()[0][0] for n in rb.schema.names if n.startswith("TimePanelBlueprint")})
    assert panel.get("TimePanelBlueprint:timeline") == "step"  # the viewer opens on the per-box timeline


def _values(rrd, path: str, column: str) -> list:
    import rerun as rr

    reader = rr.chunk.RrdReader(str(rrd))
    out = []
    for c in reader.store(store=reader.recordings()[0]).stream().to_chunks():
        if str(c.entity_path) == path:
            rb = c.to_record_batch()
            out += list(zip(rb.column("step").to_pylist(), rb.column(column).to_pylist()))
    return [v for _, v in sorted(out)]


def test_recorded_values_are_the_measured_ones(short_run):
    """What the recording shows is what the JSON holds: the SU after the last box, each decision, the episode's end."""
    for p, eps in short_run["doc"]["episodes_detail"].items():
        ep = eps[0]
        executed = _values(short_run["rrd"], f"/{p}/su/executed", "Scalars:scalars")
        planned = _values(short_run["rrd"], f"/{p}/su/planned", "Scalars:scalars")
        assert len(executed) == len([st for st in ep["steps"] if st["outcome"] != "infeasible_action"])
        assert executed[-1][0] == pytest.approx(ep["exec_su"]) and planned[-1][0] == pytest.approx(ep["planned_su"])
        actions = _values(short_run["rrd"], f"/{p}/action", "TextLog:text")
        assert [f"-> {st['outcome']}" in a[0] for st, a in zip(ep["steps"], actions)] == [True] * len(actions)
        (end,) = _values(short_run["rrd"], f"/{p}/episode", "TextLog:text")
        assert f"ended: {ep['end']}" in end[0] and f"executed SU {100 * ep['exec_su']:.2f} %" in end[0]


def test_json_matches_printed_table(short_run):
    doc, text = short_run["doc"], short_run["stdout"]
    rows = {ln.split()[0]: ln.split() for ln in text.splitlines() if ln.split() and ln.split()[0] in doc["policies"]}
    keys = [k for _, k, _ in real_sim.COLUMNS[1:]]
    for name, s in doc["policies"].items():
        cells = rows[name][1:]
        for k, cell in zip(keys, cells):
            if k == "paper":
                assert cell == f"{real_sim.PAPER_ENV2R[name]:.2f}"
            else:
                assert cell == f"{s[k]:.{real_sim.DIGITS.get(k, 2)}f}", (name, k)
        assert f"{name}: outcomes " + ", ".join(f"{k} {v}" for k, v in s["outcomes"].items()) in text


def _rows(rrd) -> dict:
    """Rows per entity path of a recording."""
    import collections

    import rerun as rr

    reader = rr.chunk.RrdReader(str(rrd))
    rows = collections.Counter()
    for ln in str(reader.store(store=reader.recordings()[0]).summary()).splitlines():
        rows[ln.split()[0]] += int(ln.split("rows=")[1].split()[0])
    return rows


def test_same_seed_same_numbers_in_process_and_in_workers(short_run, tmp_path):
    """short_run ran its episodes in 2 worker processes; in this process the numbers and the recording's rows
    are the same."""
    js, rrd = tmp_path / "again.json", tmp_path / "again.rrd"
    assert short_run["doc"]["workers"] == 2
    assert real_sim.main(["--policy", "heuristic", *SHORT, "--rrd", str(rrd), "--json", str(js), "--workers", "1"]) == 0
    assert json.loads(js.read_text())["workers"] == 1
    a = short_run["doc"]["episodes_detail"]["heuristic"][0]
    b = json.loads(js.read_text())["episodes_detail"]["heuristic"][0]
    for k in ("exec_su", "planned_su", "placements", "end", "boxes_resting"):
        assert a[k] == b[k], k
    strip = lambda st: {k: v for k, v in st.items() if not k.endswith("wall_s")}
    assert [strip(s) for s in a["steps"]] == [strip(s) for s in b["steps"]]
    ours, theirs = _rows(rrd), _rows(short_run["rrd"])
    heur = {k: v for k, v in theirs.items() if k.startswith("/heuristic/")}
    assert heur and heur == {k: v for k, v in ours.items() if k.startswith("/heuristic/")}
    assert heur["/heuristic/world/robot/links"] > 100  # the arm's motion, every 100 ms of simulated time


@pytest.mark.parametrize("argv, needle", [
    (["--episodes", "0"], "--episodes"),
    (["--boxes", "nope"], "--boxes"),
    (["--noise", "loud"], "--noise"),
    (["--calibration", "/nonexistent/cal.json"], "--calibration"),
    (["--rules", "lax"], "--rules"),
    (["--policy", "magic"], "--policy"),
    (["--policy", "heuristic", "heuristic"], "twice"),
    (["--policy", "ppo", "--checkpoint", "/nonexistent/x.pt"], "not found"),
    (["--policy", "heuristic", "--checkpoint", "x.pt"], "--checkpoint"),
    (["--max-boxes", "0"], "--max-boxes"),
    (["--buffer", "9"], "--buffer"),
    (["--policy", "heuristic", "--buffer", "2"], "learned critic"),
    (["--lookahead", "-2"], "--lookahead"),
    (["--workers", "0"], "--workers"),
    (["--frames", "0"], "--frames"),
    (["--frames", "11"], "--frames"),
    (["--profile", "lab"], "--profile: unknown profile 'lab'"),
    (["--policy", "heuristic", "--lookahead", "4"], "learned actor"),
])
def test_bad_inputs_one_line_error(argv, needle, capsys):
    assert real_sim.main([*argv, "--rrd", "none", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and needle in err and "\n" not in err, err


def test_env2_gets_a_derived_catalogue_with_the_grids_boxes():
    from agents.boxes import load_box_set
    from agents.stream import BoxStream

    bs = load_box_set("env2")
    phys, index = real_sim.twin_catalogue(bs)
    assert len(phys.skus) == 3 * 3 * 6 and phys.friction is not None
    assert all(all(s.cells[i] * 10 - 3 <= s.size_mm[i] < s.cells[i] * 10 for i in range(3)) for s in phys.skus)
    setup = real_sim.Setup(bs, phys, index, real_sim.get_ruleset("literal"), 5, None, "none", None, 12)
    seq = real_sim.episode_sequence(setup, 4)
    cells, _ = BoxStream(bs, 5).boxes(torch.full((12,), 4), torch.arange(12))
    assert [phys.skus[i].cells for i in seq] == [tuple(c) for c in cells.tolist()]


def test_exact_perception_plans_what_the_grid_plays(tmp_path):
    """With clean depth in the ideal cell the perceived map is the true one: the twin's decisions are the grid's
    decisions. (The real cell's carton and pick errors can leave a box off target, which no map then matches.)"""
    js, tr = tmp_path / "clean.json", tmp_path / "trace.jsonl"
    assert real_sim.main(["--policy", "heuristic", *SHORT, "--noise", "none", "--profile", "ideal", "--rrd", "none", "--json", str(js),
                          "--trace", str(tr)]) == 0
    s = json.loads(js.read_text())["policies"]["heuristic"]
    assert s["grid_su"] == pytest.approx(s["planned_su"]) and s["hm_within1"] == 100.0
    # the trace replays on the grid: each decision's z is where the grid puts that box
    from agents.grid import place

    (line,) = tr.read_text().splitlines()
    t = json.loads(line)
    assert t["policy"] == "heuristic" and t["episode"] == 0 and t["bin"] == [30, 30, 30] and len(t["decisions"]) == 3
    hm = torch.zeros(1, 30, 30, dtype=torch.long)
    for box, (r, x, y, z) in zip(t["boxes"], t["decisions"]):
        hm, z_grid = place(hm, torch.tensor([box]), torch.tensor([[r, x, y]]))
        assert int(z_grid[0]) == z


def test_buffer_control_in_the_twin(ppo_checkpoint, tmp_path):
    """--buffer 1: the critic chooses between two candidates; the grid replay follows the same choices."""
    js = tmp_path / "buf.json"
    assert real_sim.main(["--policy", "ppo", "--checkpoint", ppo_checkpoint, "--buffer", "1", *SHORT, "--max-boxes", "4",
                          "--noise", "none", "--rrd", "none", "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    s, ep = doc["policies"]["ppo"], doc["episodes_detail"]["ppo"][0]
    assert ep["placements"] == 3 and ep["end"] == "max_boxes"  # 4 slots, one always waiting
    assert s["grid_su"] == pytest.approx(s["planned_su"]) and s["grid_rejected"] == 0


def test_lookahead_in_the_twin(ppo_checkpoint, tmp_path):
    """--lookahead 4 wraps the learned agent (agents.lookahead); with clean depth the grid plays the same decisions."""
    js = tmp_path / "look.json"
    assert real_sim.main(["--policy", "ppo", "--checkpoint", ppo_checkpoint, "--lookahead", "4", *SHORT, "--noise", "none",
                          "--rrd", "none", "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    s = doc["policies"]["ppo"]
    assert doc["lookahead"] == 4 and doc["agents"]["ppo"]["lookahead"] == 4
    assert s["placements"] == 3 and s["grid_su"] == pytest.approx(s["planned_su"])


def test_opening_flag_reaches_perception(tmp_path, monkeypatch):
    """--opening on builds the episode's perception with the 2x2 opening and records it."""
    from twin import perception as tp

    seen = []
    init = tp.Perception.__init__
    monkeypatch.setattr(tp.Perception, "__init__", lambda self, *a, **k: (seen.append(k.get("opening")), init(self, *a, **k))[1])
    js = tmp_path / "open.json"
    assert real_sim.main(["--policy", "heuristic", *SHORT, "--max-boxes", "1", "--opening", "on", "--rrd", "none",
                          "--json", str(js)]) == 0
    assert json.loads(js.read_text())["opening"] is True and True in seen


def test_motion_values_reach_the_twin_and_the_json(tmp_path, monkeypatch):
    """--motion nudge_margin=1 max_nudges=2 builds the episode's twin with those MotionSpec values (the rest its
    defaults), records them, and a resume with other values is refused."""
    from twin import task as tt
    from twin.motion import MotionSpec

    seen = []
    init = tt.PackingTwin.__init__
    monkeypatch.setattr(tt.PackingTwin, "__init__", lambda self, *a, **k: (seen.append(k.get("motion")), init(self, *a, **k))[1])
    js = tmp_path / "motion.json"
    argv = ["--policy", "heuristic", *SHORT, "--max-boxes", "1", "--rrd", "none", "--json", str(js),
            "--motion", "nudge_margin=1", "max_nudges=2"]
    assert real_sim.main(argv) == 0
    assert seen == [MotionSpec(nudge_margin=1.0, max_nudges=2)]
    assert json.loads(js.read_text())["motion"] == {"nudge_margin": 1.0, "max_nudges": 2}
    assert real_sim.main([*argv[:-1], "--resume"]) == 2  # the file holds max_nudges=2 as well


def test_calibration_error_reaches_perception_not_the_camera(tmp_path, monkeypatch):
    """--calibration-error shift_x:5 hands perception a T_bin_cam 5 mm off along the bin's x (a --sweep calibration
    point); the calibration file's pose stays, and the JSON records the error."""
    import numpy as np

    from twin import perception as tp

    seen = []
    init = tp.Perception.__init__
    monkeypatch.setattr(tp.Perception, "__init__", lambda self, cal, *a, **k: (seen.append(cal.T_bin_cam), init(self, cal, *a, **k))[1])
    js = tmp_path / "off.json"
    assert real_sim.main(["--policy", "heuristic", *SHORT, "--max-boxes", "1", "--calibration-error", "shift_x:5",
                          "--rrd", "none", "--json", str(js)]) == 0
    T = tp.load_calibration(None).T_bin_cam
    assert seen and np.allclose(seen[0][:3, :3], T[:3, :3]) and np.allclose(seen[0][:3, 3] - T[:3, 3], [0.005, 0, 0])
    assert json.loads(js.read_text())["calibration_error"] == "shift_x:5"


def test_resume_continues_a_partial_json(short_run, ppo_checkpoint, tmp_path):
    """A run killed after the heuristic's episode resumes with the ppo episode; the numbers equal the full run."""
    doc = json.loads(json.dumps(short_run["doc"]))
    del doc["episodes_detail"]["ppo"], doc["policies"]["ppo"]
    js = tmp_path / "partial.json"
    js.write_text(json.dumps(doc))
    argv = ["--policy", "heuristic", "ppo", "--checkpoint", ppo_checkpoint, *SHORT, "--workers", "1", "--rrd", "none",
            "--json", str(js), "--resume"]
    assert real_sim.main(argv) == 0
    again = json.loads(js.read_text())
    strip = lambda p: {k: v for k, v in p.items() if "wall" not in k}
    for n in ("heuristic", "ppo"):
        assert strip(again["policies"][n]) == strip(short_run["doc"]["policies"][n]), n
    assert real_sim.main([*argv[:-3], "--seed", "4", "--json", str(js), "--resume"]) == 2  # other settings: refused


def test_noise_sweep_writes_table_and_png(tmp_path, capsys):
    argv = ["--sweep", "noise", "--policy", "heuristic", "--episodes", "1", "--max-boxes", "2", "--seed", "3", "--quiet",
            "--workers", "1", "--out-dir", str(tmp_path)]
    assert real_sim.main(argv) == 0
    doc = json.loads((tmp_path / "real_sweep_noise.json").read_text())
    assert [r["point"] for r in doc["rows"]] == ["none", "default", "high"]
    assert doc["platform"]["packages"]["torch"] == torch.__version__
    assert (tmp_path / "real_sweep_noise.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    for r in doc["rows"]:
        assert f"{r['point']:<16} heuristic        {r['exec_su']:9.2f}" in out
    if doc["rows"][1]["exec_su"] > 0:  # the shares of default noise's SU, episode by episode
        share = 100 * doc["rows"][2]["exec_su"] / doc["rows"][1]["exec_su"]
        assert "heuristic: executed SU as a share of default noise's on the same episodes [95 % CI]: none " in out
        assert f"high {share:.1f} [{share:.1f}, {share:.1f}] %" in out
    # a sweep killed after its first two cells resumes with the third; the rows equal the full run's
    js = tmp_path / "real_sweep_noise.json"
    js.write_text(json.dumps({**doc, "rows": doc["rows"][:2], "wall_s": 1000.0}))
    assert real_sim.main([*argv, "--resume"]) == 0
    resumed = json.loads(js.read_text())
    assert resumed["rows"] == doc["rows"]
    assert 1000.0 < resumed["wall_s"] < 1000.0 + doc["wall_s"] + 60  # the killed run's time and this one's
    assert real_sim.main([*argv, "--seed", "4", "--resume"]) == 2  # other settings: refused


def test_the_main_jobs_runner_on_a_replayed_cell(tmp_path):
    """run_episode against something other than the twin: a finished run's frames and outcomes (twin.cell.ReplayCell)
    give back the run's decisions, outcomes and SU; the recording copes with a cell that knows no truth and no arm."""
    from twin.cell import ReplayCell
    from twin.perception import load_calibration

    js, rrd = tmp_path / "run.json", tmp_path / "run.rrd"
    assert real_sim.main(["--policy", "heuristic", "--episodes", "1", "--max-boxes", "3", "--seed", "6", "--noise", "none",
                          "--rrd", str(rrd), "--json", str(js), "--workers", "1", "--quiet"]) == 0
    ep = json.loads(js.read_text())["episodes_detail"]["heuristic"][0]
    # one more box than the run had: the replay ends where the recording does, with the run's own end
    args = real_sim.build_parser().parse_args(["--policy", "heuristic", "--max-boxes", "4", "--seed", "6", "--workers", "1",
                                               "--noise", "none"])
    args.episodes = 1
    setup = real_sim.make_setup(args)
    cell = ReplayCell(str(js), str(rrd), "heuristic", setup.twin_set, load_calibration(None))
    pol = real_sim.build_policy("heuristic", setup, 0, None, "cpu", {})
    rec_path = tmp_path / "replay.rrd"
    recorder = real_sim.Recorder(str(rec_path))
    res = real_sim.run_episode(setup, "heuristic", pol, 0, recorder, cell=cell)
    recorder.close()
    assert [s.action for s in res.steps] == [tuple(s["action"]) for s in ep["steps"]]
    assert [s.outcome for s in res.steps] == [s["outcome"] for s in ep["steps"]]
    assert res.end == ep["end"] == "max_boxes" and "ended after 3 boxes" in res.end_detail
    assert res.exec_su == pytest.approx(ep["exec_su"]) and res.boxes_resting == ep["boxes_resting"] == 3
    assert res.planned_su == pytest.approx(ep["planned_su"])
    assert all(s.hm_exact != s.hm_exact for s in res.steps)  # nan: a replay knows no true map
    assert rec_path.stat().st_size > 0


def test_mask_predicted_reaches_the_learned_agents_and_the_grid_reference():
    """--mask predicted: the twin's learned agents (and the grid reference beside them) block actions with their
    feasibility head; the grid reference equals eval.grid's --mask predicted on the same episode."""
    from agents import learned
    from agents.policy import evaluate
    from eval.episodes import build_policy, grid_reference

    args = real_sim.build_parser().parse_args(["--policy", "h2rl", "--mask", "predicted", "--max-boxes", "30",
                                               "--episodes", "1", "--seed", "0", "--workers", "1"])
    setup = real_sim.make_setup(args)
    cache: dict = {}
    agent = build_policy("h2rl", setup, 0, None, "cpu", cache)
    assert agent.mask_mode == "predicted" and cache["h2rl"][1]["mask"] == "predicted"
    ref = grid_reference("h2rl", setup, args, cache)
    bs = load_box_set("env2r")
    own = evaluate(learned.load_agent("env2", "h2rl", mask_mode="predicted"), bs, 1, seed=0).su[0]
    assert ref["grid_su"] == pytest.approx(100 * own, abs=1e-9)
