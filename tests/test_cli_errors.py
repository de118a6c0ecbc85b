"""Bad input across the command lines: each gives exit status 2 (or 1 where stated), one line on stderr, no
traceback, before any work, and leaves an output file that already existed as it was."""
import contextlib
import importlib
import io
import json

import pytest

SENTINEL = "already here\n"

# (module, argv, what the one line must name); {out} is a file that already exists, {dir} an existing folder,
# {huge} a box set with a 100 m bin, {binary} a .json file that is not UTF-8 text
CASES = [
    # output paths: a folder, a missing folder, a read-only folder
    ("eval.grid", ["--trace", "{dir}"], "directory"),
    ("eval.grid", ["--trace", "/no/such/dir/t.jsonl"], "does not exist"),
    ("eval.real_sim", ["--json", "{dir}"], "directory"),
    ("eval.real_sim", ["--json", "/no/such/dir/x.json"], "does not exist"),
    ("eval.real_sim", ["--rrd", "/no/such/dir/x.rrd"], "does not exist"),
    ("eval.real_sim", ["--rrd", "/proc/boxtwin.rrd"], "not writable"),
    ("eval.tables", ["--out", "/no/such/dir/t.md"], "does not exist"),
    ("eval.tables", ["--out", "{dir}"], "directory"),
    ("eval.cap", ["--out", "{dir}"], "directory"),
    ("eval.learners", ["--run", "X=/no/such/run", "--out", "{dir}"], "directory"),
    ("calibration.run", ["--out", "/no/such/dir/cal.json"], "does not exist"),
    ("agents.train", ["ppo", "--run-dir", "{out}"], "not a folder"),
    ("agents.train", ["ppo", "--run-dir", "/proc/boxtwin-run"], "not writable"),
    ("eval.threshold", ["--run", "/no/such/run"], "no checkpoint"),
    ("eval.threshold", ["--run", "agents/checkpoints/seeds/env2-paper-placement_student_s1", "--thresholds", "1.5"], "(0, 1)"),
    ("eval.threshold", ["--run", "agents/checkpoints/seeds/env2-paper-placement_student_s1", "--seed", "10000"],
     "must differ"),
    ("eval.threshold", ["--run", "agents/checkpoints/seeds/env2-paper-placement_student_s1", "--out", "{dir}"], "directory"),
    ("eval.mask_errors", ["--run", "/no/such/run"], "no checkpoint"),
    ("eval.mask_errors", ["--run", "agents/checkpoints/env2-paper_student.pt", "--episodes", "0"], "--episodes"),
    ("eval.tables", ["--trace", "{dir}"], "directory"),
    ("eval.learners", ["--run", "X=/no/such/run", "--trace", "/no/such/dir/t.jsonl"], "does not exist"),
    ("calibration.run", ["--out", "{out}", "--captures", "/no/such/captures"], "no captures.json"),
    ("calibration.run", ["--out", "{out}", "--captures", "{dir}", "--save-captures", "{dir}"], "exclude each other"),
    ("agents.train", ["ppo", "--collector-cpus", "2"], "only for --backend ray"),
    ("agents.train", ["ppo", "--backend", "ray", "--collector-cpus", "-1"], "--collector-cpus"),
    ("eval.real_sim", ["--ray-address", "local", "--workers", "2"], "exclude each other"),
    ("eval.real_sim", ["--anchor", "5"], "--anchor must be in"),
    ("eval.real_sim", ["--anchor", "0", "--region", "10"], "--region 10 needs the plan anchor on (--anchor > 0)"),
    ("eval.real_sim", ["--region", "25"], "--region must be in [0, 20) mm"),
    ("eval.real_sim", ["--calibration-error", "shift_y:5"], "shift_x, shift_z, tilt, yaw"),
    ("eval.real_sim", ["--calibration-error", "tilt:x"], "KIND:AMOUNT"),
    ("eval.real_sim", ["--calibration-error", "tilt:1", "--sweep", "noise"], "drop one of them"),
    ("eval.real_sim", ["--mask", "predicted", "--policy", "heuristic"], "--mask predicted applies to learned policies"),
    ("eval.real_sim", ["--mask", "predicted", "--policy", "h2rl", "--lookahead", "4"], "use --mask env"),
    ("eval.real_sim", ["--mask", "nosuch"], "invalid choice"),
    ("eval.real_sim", ["--motion", "nosuch=1"], "no motion setting 'nosuch'; choose from tool_speed"),
    ("eval.real_sim", ["--motion", "tool_speed=0"], "--motion tool_speed=0: a finite value > 0 is needed"),
    ("eval.real_sim", ["--motion", "nudge"], "is not KEY=VALUE"),
    ("eval.tables", ["--mask", "nosuch"], "invalid choice"),
    ("agents.train", ["ppo", "--lr-schedule", "cosine"], "--lr-schedule cosine"),
    ("agents.train", ["ppo", "--lr-end", "1e-4"], "--lr-end is the end of a schedule"),
    ("agents.train", ["ppo", "--learners", "3"], "not divisible by --learners 3"),
    # seeds
    ("eval.grid", ["--seed", "-1"], "seed"),
    ("eval.grid", ["--seed", str(2 ** 64)], "seed"),
    ("eval.real_sim", ["--seed", "-1"], "seed"),
    ("eval.real_sim", ["--seed", str(2 ** 64)], "seed"),
    ("agents.train", ["ppo", "--seed", "-1"], "seed"),
    ("agents.train", ["ppo", "--seed", str(2 ** 64)], "seed"),
    ("eval.cap", ["--seed", "-3"], "seed"),
    ("eval.cap", ["--samples", "10", "--temperature", "0"], "temperature"),
    ("agents.feas_distill", ["--init", "/no/such.pt", "--out", "{dir}/d"], "not found"),
    ("agents.feas_distill", ["--init", "agents/checkpoints/env1_student.pt", "--out", "{dir}/d", "--lr", "0"], "--lr"),
    ("agents.feas_distill", ["--init", "agents/checkpoints/env1_teacher.pt", "--out", "{dir}/d"], "no actor"),
    # names
    ("eval.grid", ["--rules", "nosuch"], "literal, paper, zhao2021"),
    ("eval.grid", ["--rotation", "maybe"], "on or off"),
    ("eval.grid", ["--perturb", "nosuch"], "unknown perception error model 'nosuch'"),
    ("agents.train", ["ppo", "--perturb", "nosuch"], "unknown perception error model 'nosuch'"),
    ("agents.train", ["ppo", "--perturb", "high", "--actions", "contact"], "--actions all"),
    ("eval.perception_errors", ["--name", "x", "--sweep", "noise"], "eval.real_sim's"),
    ("eval.perception_errors", ["--name", "x", "--out", "{dir}"], "directory"),
    ("eval.perception_errors", ["--name", "x", "--episodes", "0"], "--episodes"),
    ("eval.grid", ["--env", "nosuch"], "env1"),
    ("eval.grid", ["--device", "nosuch"], "--device"),
    ("eval.real_sim", ["--device", "nosuch"], "--device"),
    ("eval.real_sim", ["--sweep", "nosuch"], "choose from"),
    ("eval.real_sim", ["--rules", "nosuch"], "literal, paper, zhao2021"),
    ("eval.report", ["--rotation", "off"], "unrecognized"),
    ("eval.real_sim", ["--boxes", "env1"], "cell"),
    ("agents.train", ["ppo", "--env", "nosuch"], "env1"),
    ("agents.train", ["ppo", "--rotation", "sideways"], "on or off"),
    ("agents.train", ["ppo", "--device", "nosuch"], "--device"),
    ("agents.train", ["student"], "--teacher"),
    ("eval.cap", ["--rules", "nosuch"], "literal, paper, zhao2021"),
    ("eval.tables", ["--rulesets", "nosuch"], "literal, paper, zhao2021"),
    ("eval.learners", ["--run", "X=/no/such/run"], "no checkpoint"),
    # what the grid or the cell cannot be
    ("eval.grid", ["--env", "{huge}", "--episodes", "10"], "GiB"),
    ("agents.train", ["ppo", "--env", "{huge}"], "GiB"),
    ("eval.real_sim", ["--boxes", "{huge}"], "calibration"),
    # input files that are not JSON text (agents.jsonfile.read_json behind every loader)
    ("eval.real_sim", ["--noise", "{binary}"], "not a UTF-8 text file"),
    ("eval.real_sim", ["--profile", "{binary}"], "not a UTF-8 text file"),
    ("eval.real_sim", ["--calibration", "{binary}"], "not a UTF-8 text file"),
    ("eval.real_sim", ["--boxes", "{binary}"], "not a UTF-8 text file"),
    ("eval.real_sim", ["--json", "{binary}", "--resume"], "--resume"),
    ("eval.grid", ["--env", "{binary}"], "not a UTF-8 text file"),
    ("eval.grid", ["--perturb", "{binary}"], "not a UTF-8 text file"),
    ("eval.arms", ["--arm", "a=agents/checkpoints/env2_student.pt@{binary}", "--out", "{dir}/a.json"], "not a UTF-8 text file"),
    ("eval.bench_train", ["--markdown", "{binary}"], "not a UTF-8 text file"),
    ("eval.learners", ["--markdown", "{binary}"], "not a UTF-8 text file"),
    ("eval.learners", ["--compare", "/no/such/a.json", "/no/such/b.json"], "--compare A /no/such/a.json: not found"),
    ("eval.learners", ["--compare", "{binary}", "{binary}"], "not a UTF-8 text file"),
    ("eval.twin_compare", ["--base", "{binary}:h2rl", "--seeds", "{binary}:h2rl", "{binary}:h2rl"], "not a UTF-8 text file"),
]

HUGE = {"name": "huge", "schema": "boxtwin.boxset/1", "description": "a 100 m bin", "source": "tests/test_cli_errors.py",
        "bin": {"W": 10000, "L": 10000, "H": 100, "cell_mm": 10}, "sides": {"w": [2, 3], "l": [2, 3], "d": [2, 3]}}


def _fill(argv, tmp_path):
    out = tmp_path / "existing.json"
    out.write_text(SENTINEL)
    huge = tmp_path / "huge.json"
    huge.write_text(json.dumps(HUGE))
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(128, 256)))
    return [a.format(out=out, dir=tmp_path, huge=huge, binary=binary) for a in argv], out


@pytest.mark.parametrize("module, argv, needle", CASES, ids=[f"{m} {' '.join(a)}" for m, a, _ in CASES])
def test_bad_input_one_line(module, argv, needle, tmp_path):
    argv, existing = _fill(argv, tmp_path)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = importlib.import_module(module).main(argv)
        except SystemExit as e:
            rc = e.code
    text = err.getvalue()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert rc not in (0, None), text
    assert "Traceback" not in text, text
    assert len(lines) == 1, text
    assert needle in lines[0], lines[0]
    assert existing.read_text() == SENTINEL
