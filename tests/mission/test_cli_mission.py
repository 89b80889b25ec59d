import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest


def cli(*args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, **kw)


def test_default_mission_writes_everything(tmp_path):
    out = cli(cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    d = tmp_path / "fieldscout-out"
    for name in ("summary.json", "trace.csv", "truth.png", "map.png", "uncertainty.png", "path.png",
                 "journal.jsonl"):
        assert (d / name).exists(), name
    s = json.loads((d / "summary.json").read_text())
    for key in ("strategy", "model", "cost_model", "budget", "observations", "distance_m", "energy_j",
                "replans", "ces", "eps_per_plot", "compute_s"):
        assert key in s
    assert s["strategy"] == "survey" and s["model"] == "m1" and s["budget"] == 4500.0
    assert s["noise"] == 0.0 and s["truth_source"] == "sampled from m1 with seed 0"
    assert s["launch_row_col"] == [16, 0] and s["launch"] == 16 * 25  # bottom-left, as the paper
    lines = (d / "trace.csv").read_text().strip().splitlines()
    assert len(lines) == s["observations"] + 1
    assert "observations" in out.stderr  # the progress line


def _kill_midway(args, d, cwd, min_lines):
    proc = subprocess.Popen([sys.executable, "-m", "fieldscout.cli", "mission", *args, "--out", str(d)],
                            cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = d / "journal.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if journal.exists() and journal.read_text().count("\n") >= min_lines:
            break
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (d / "summary.json").exists(), "the mission finished before it could be killed"


def test_ctrl_c_says_how_to_go_on(tmp_path):
    # a slow mission (it re-plans over 2500 plots), so that the interrupt comes before its end even on a
    # loaded machine
    proc = subprocess.Popen([sys.executable, "-m", "fieldscout.cli", "mission", "--strategy", "replanning", "--rows",
                             "50", "--cols", "50", "--budget", "1200", "--out", "run"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            # a run in the background inherits SIGINT ignored: Ctrl-C would never reach it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    journal = tmp_path / "run" / "journal.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (journal.exists() and journal.read_text().count("\n") >= 5):
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert not (tmp_path / "run" / "summary.json").exists(), "the mission finished before the interrupt"
    assert proc.returncode == 130 and "fieldscout mission --resume run" in err.splitlines()[-1], err


@pytest.mark.parametrize("args", [
    ["--strategy", "replanning", "--model", "m2"],
    ["--strategy", "greedy-constrained", "--model", "m2"],
    ["--strategy", "random"],  # > 60 stops: the deterministic ordering engine
    ["--strategy", "replanning", "--rows", "50", "--cols", "50", "--budget", "1200"],
    ["--strategy", "survey", "--learn", "--cost-model", "energy", "--budget", "30000"],  # priors relearned
], ids=["replanning", "greedy-constrained", "random", "replanning-50x50", "survey-learning"])
def test_resume_after_kill_gives_the_uninterrupted_map(tmp_path, args):
    args = [*args, "--seed", "3"]
    full = cli(*args, "--out", "full", cwd=tmp_path)
    assert full.returncode == 0, full.stderr
    d = tmp_path / "crashed"
    _kill_midway(args, d, tmp_path, min_lines=25)
    # a crash mid-write leaves half a line: it must be tolerated
    with open(d / "journal.jsonl", "a") as fh:
        fh.write('{"type":"observation","step":')
    refused = cli(*args, "--out", "crashed", cwd=tmp_path)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    changed = cli("--resume", "crashed", "--budget", "9999", cwd=tmp_path)  # not silently dropped
    assert changed.returncode == 2 and "--budget 9999.0: a resumed mission keeps the settings" in changed.stderr
    resumed = cli("--resume", "crashed", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    a = json.loads((tmp_path / "full" / "summary.json").read_text())
    b = json.loads((d / "summary.json").read_text())
    for key in ("observations", "distance_m", "replans", "ces", "eps_per_plot", "energy_j", "prior"):
        assert a[key] == b[key], key

    def plots(p):
        return [line.split(",")[1] for line in p.read_text().splitlines()[1:]]

    assert plots(tmp_path / "full" / "trace.csv") == plots(d / "trace.csv")


def test_bad_input_is_one_line_exit_2(tmp_path):
    np.save(tmp_path / "wrong.npy", np.full((1, 4, 4), -3, dtype=np.int8))
    np.save(tmp_path / "small.npy", np.zeros((1, 4, 5), dtype=np.int8))
    (tmp_path / "empty").mkdir()
    bad = tmp_path / "badjournal"
    bad.mkdir()
    (bad / "journal.jsonl").write_text("this is not json\n")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "map.png").write_text("mine")
    cases = [
        ("--strategy", "zigzag"),
        ("--truth", "wrong.npy"),
        ("--truth", "missing.npy"),
        ("--budget", "-5"),
        ("--resume", "empty"),
        ("--resume", "badjournal"),
        ("--sampling-limit", "2"),
        ("--rows", "1", "--cols", "1"),  # the sampling limit allows no photo of a 1-plot field
        ("--strategy", "survey", "--n-goals", "5"),  # a flag the strategy would ignore
        ("--planner", "siw"),
        ("--autopilot", "px4"),  # mission files need a real field
        ("--home-alt", "150"),
        ("--altitude", "30"),  # mission-file settings: without --field there are no mission files
        ("--fence", "none"),
        ("--out", ""),  # the current folder
        ("--out", "theirs"),  # files a mission would overwrite, with no journal: someone else's
        ("--strategy", "survey(replan_evry=2)"),
        ("--strategy", "survey(replan_every=0)"),
        ("--strategy", "survey(replan_every=2"),
        ("--truth", "small.npy", "--classes", "4", "--rows", "17"),  # the truth brings its 4 x 5 grid
    ]
    for args in cases:
        out = cli(*args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        lines = [x for x in out.stderr.strip().splitlines() if x.strip()]
        assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in out.stderr, (args, out.stderr)
    assert (tmp_path / "theirs" / "map.png").read_text() == "mine"


def test_a_mission_stopped_before_its_first_photo_is_started_over(tmp_path):
    """A journal with its header only (a refused pre-flight check) holds nothing to resume."""
    ok = cli("--strategy", "lattice", "--budget", "30", "--out", "run", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    journal = tmp_path / "run" / "journal.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    journal.write_text("".join(lines[:3]))  # the header, the first plan and its first photo
    (tmp_path / "run" / "summary.json").unlink()
    refused = cli("--strategy", "lattice", "--budget", "30", "--out", "run", cwd=tmp_path)
    assert refused.returncode == 2 and "1 photos" in refused.stderr and "--resume" in refused.stderr
    journal.write_text(lines[0])
    again = cli("--strategy", "lattice", "--budget", "30", "--out", "run", cwd=tmp_path)
    assert again.returncode == 0, again.stderr


def test_a_bad_setting_leaves_a_finished_mission_untouched(tmp_path):
    ok = cli("--strategy", "lattice", "--out", "done", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    before = {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()}
    for bad in (["--noise", "1.5"], ["--sampling-limit", "0"], ["--budget", "-1"],
                ["--budget", "300"]):  # valid, but another mission: it would replace this one
        out = cli("--strategy", "lattice", "--out", "done", *bad, cwd=tmp_path)
        assert out.returncode == 2, (bad, out.stderr)
    assert "other settings" in out.stderr and "--force" in out.stderr
    assert {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()} == before
    again = cli("--strategy", "lattice", "--out", "done", cwd=tmp_path)  # the same mission may fly again
    assert again.returncode == 0, again.stderr
    timing = ("_s", "_ms_median", "_ms_max")
    was, now = ({k: v for k, v in json.loads(b).items() if not k.endswith(timing)}
                for b in (before["summary.json"], (tmp_path / "done" / "summary.json").read_bytes()))
    assert now == was
    forced = cli("--strategy", "lattice", "--out", "done", "--budget", "300", "--force", cwd=tmp_path)
    assert forced.returncode == 0 and json.loads((tmp_path / "done" / "summary.json").read_text())["budget"] == 300
    # a summary.json that no mission journal explains is somebody else's
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "summary.json").write_text("precious")
    out = cli("--out", "theirs", cwd=tmp_path)
    assert out.returncode == 2 and (tmp_path / "theirs" / "summary.json").read_text() == "precious"


def test_a_cold_numba_cache_is_compile_time_not_decision_time(tmp_path):
    """With an empty numba cache the first mission compiles every kernel: that time is reported
    as compile_s, apart from the decisions (issue 12: decision_ms_max was 29 s). That nothing is
    left to compile once the mission's clock runs is checked exactly in test_warmup.py."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold-cache")}
    out = cli("--out", "cold", cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "cold" / "summary.json").read_text())
    assert s["compile_s"] > 1.0  # it really compiled, and said so
    assert s["decision_ms_max"] < 1000 * s["compile_s"]  # and that time is not a decision's


def test_resume_refuses_a_swapped_truth(tmp_path):
    args = ["--strategy", "replanning", "--seed", "3"]
    d = tmp_path / "swap"
    _kill_midway(args, d, tmp_path, min_lines=10)
    truth = np.load(d / "truth.npy")
    np.save(d / "truth.npy", np.roll(truth, 1, axis=1))
    out = cli("--resume", "swap", cwd=tmp_path)
    assert out.returncode == 2 and "not the journal of this mission" in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_one_mission_folder_at_a_time(tmp_path):
    from fieldscout._io import FolderLock

    with FolderLock(tmp_path / "busy"):
        out = cli("--out", "busy", cwd=tmp_path)
        assert out.returncode == 2 and "another fieldscout command" in out.stderr
        assert not (tmp_path / "busy" / "journal.jsonl").exists()
        (tmp_path / "busy" / "journal.jsonl").write_text("{half a header")  # the other command's journal
        out = cli("--out", "busy", cwd=tmp_path)  # not "an unfinished mission: resume it"
        assert out.returncode == 2 and "another fieldscout command" in out.stderr, out.stderr
    assert (tmp_path / "busy" / "journal.jsonl").read_text() == "{half a header"


def test_outputs_never_follow_a_planted_symlink(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    d = tmp_path / "linked"
    d.mkdir()
    (d / "trace.csv").symlink_to(target)
    out = cli("--out", "linked", cwd=tmp_path)
    assert out.returncode == 2 and "no fieldscout journal" in out.stderr
    out = cli("--out", "linked", "--force", cwd=tmp_path)  # not even when told to replace the folder's files
    assert out.returncode == 2 and "symbolic link" in out.stderr
    assert target.read_text() == "keep me"


def test_resume_of_a_field_mission_works_from_another_folder(tmp_path):
    import shutil

    ring = [[1.4500, 43.6000], [1.4506, 43.6002], [1.4504, 43.6006], [1.4498, 43.6004], [1.4500, 43.6000]]
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "f.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    args = ["--field", "f.geojson", "--strategy", "replanning", "--budget", "400"]
    full = cli(*args, "--out", "full", cwd=tmp_path / "here")
    assert full.returncode == 0, full.stderr
    d = tmp_path / "here" / "full"
    lines = (d / "journal.jsonl").read_text().splitlines()
    (d / "summary.json").unlink()
    (d / "journal.jsonl").write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    shutil.move(str(d), str(tmp_path / "moved"))
    resumed = cli("--resume", str(tmp_path / "moved"), cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr


def test_launch_flag(tmp_path):
    out = cli("--strategy", "lattice", "--launch", "0,24", "--out", "top-right", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "top-right" / "summary.json").read_text())
    assert s["launch"] == 24
    moved = cli("--resume", "top-right", "--launch", "0,0", cwd=tmp_path)  # would be silently dropped
    assert moved.returncode == 2 and "the resumed mission took off from 0,24" in moved.stderr, moved.stderr
    elsewhere = cli("--resume", "top-right", "--out", "copy", cwd=tmp_path)
    assert elsewhere.returncode == 2 and "--out with --resume" in elsewhere.stderr, elsewhere.stderr
    for bad, says in ((["--launch", "17,0"], "off the 17 x 25 grid"), (["--launch", "x"], "two integers")):
        out = cli("--strategy", "lattice", *bad, "--out", "bad", cwd=tmp_path)
        assert out.returncode == 2 and says in out.stderr and "Traceback" not in out.stderr, out.stderr
        assert not (tmp_path / "bad").exists()


def test_a_strategy_flies_with_the_settings_given_on_the_command_line(tmp_path):
    """``--strategy NAME(key=value)`` as in campaigns: the settings reach the strategy, and the
    summary and the journal record them (the journal's settings are what --resume flies)."""
    args = ["--rows", "8", "--cols", "10", "--cost-model", "energy", "--budget", "20000", "--seed", "1"]
    runs = {}
    for name, spec in (("default", "survey"), ("often", "survey(replan_every=1,max_replans=40)")):
        out = cli(*args, "--strategy", spec, "--out", name, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        runs[name] = json.loads((tmp_path / name / "summary.json").read_text())
    assert runs["default"]["strategy_options"] == {}
    assert runs["often"]["strategy"] == "survey"
    assert runs["often"]["strategy_options"] == {"replan_every": 1, "max_replans": 40}
    assert runs["often"]["replans"] > runs["default"]["replans"]
    header = json.loads((tmp_path / "often" / "journal.jsonl").read_text().splitlines()[0])
    assert header["mission"]["strategy_options"] == {"replan_every": 1, "max_replans": 40}
    # the replanning flags fill in what a spec leaves out; where both speak it is refused (the spec
    # used to win without a word)
    out = cli("--rows", "8", "--cols", "10", "--budget", "300", "--strategy", "replanning(n_goals=3)",
              "--threshold-per-goal", "0.5", "--out", "paper", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    options = json.loads((tmp_path / "paper" / "summary.json").read_text())["strategy_options"]
    assert options["n_goals"] == 3 and options["threshold_per_goal"] == 0.5
    out = cli("--rows", "8", "--cols", "10", "--budget", "300", "--strategy", "replanning(n_goals=3)",
              "--n-goals", "7", "--out", "both", cwd=tmp_path)
    assert out.returncode == 2 and "both set n_goals" in out.stderr and not (tmp_path / "both").exists()


def test_a_budget_that_buys_no_photo_is_warned_about(tmp_path):
    """100 J is a metre budget given to the energy model: a photo alone costs several hundred joules."""
    out = cli("--rows", "4", "--cols", "5", "--cost-model", "energy", "--budget", "100", "--out", "e", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "warning: a budget of 100 J buys no photo" in out.stderr and "default is 60000 J" in out.stderr
    assert json.loads((tmp_path / "e" / "summary.json").read_text())["observations"] == 0
