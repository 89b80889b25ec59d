import csv
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import numba
import numpy as np
import pytest

import fieldscout as fs
from fieldscout._io import FolderLock
from fieldscout.experiments import (
    TIMING_KEYS,
    ResultStore,
    checkpoint_rows,
    launch_plots,
    quality_at_budget,
    run_campaign,
    write_report,
)
from fieldscout.fields import ClassRule, TruthFields


@pytest.fixture(scope="module")
def tiny_fields():
    grid = fs.FieldGrid(6, 8)
    return {"m1": fs.mrf.m1(grid).sample(3, seed=1).astype(np.int64),
            "m2": fs.mrf.m2(grid).sample(2, seed=2).astype(np.int64)}


def _strip(records):
    """Records without what measures the machine (timings)."""
    out = []
    for r in records:
        r = dict(r)
        r.pop("timing")
        assert not set(TIMING_KEYS) & set(r["summary"])
        out.append(r)
    return out


def _cli(args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", "campaign", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def test_in_process_campaign_and_report(tmp_path, tiny_fields):
    store = run_campaign(tiny_fields, ["replanning", "lattice"], tmp_path, budget=200.0, workers=1)
    records = store.records()
    assert len(records) == 2 * 5 and ("lattice", "m2", "m2", 1, 0, 200.0) in store.done()
    rows = checkpoint_rows(records)
    # every mission has its 0 % row and a final row; no row beyond what a mission observed
    for rec in records:
        key = (rec["strategy"], rec["model"], rec["field"])
        mine = [r for r in rows if (r["strategy"], r["model"], r["field"]) == key]
        assert mine[0]["sampled_fraction"] == "0.00" and mine[-1]["sampled_fraction"] == "final"
        assert all(r["observations"] <= rec["summary"]["observations"] for r in mine)
        assert mine[-1]["ces"] == pytest.approx(rec["summary"]["ces"])
        # the baselines come from the mission's own photos, one value per photo
        assert len(rec["curve"]["nn_ces"]) == len(rec["curve"]["ces"]) and rec["curve"]["nn_ces"][0] is None
    written = write_report(records, tmp_path, strategies=["replanning", "lattice"], budget=200.0,
                           cost_model="paper", fields=tiny_fields)
    names = {p.name for p in written}
    assert {"checkpoints.csv", "tables.md", "tables.csv", "quality_at_budget.csv", "fields.csv",
            "quality_vs_distance.png", "path_example.png"} <= names
    with open(tmp_path / "checkpoints.csv") as fh:
        head = next(csv.reader(fh))
    assert head == ["strategy", "model", "field_set", "field", "launch", "budget", "sampled_fraction", "observations",
                    "distance_m", "energy_j", "replans", "eps_per_plot", "ces", "commonest_ces", "nn_ces"]
    md = (tmp_path / "tables.md").read_text()
    assert "### M1: map quality at fixed budgets" in md and "### M2: by sampled fraction" in md
    assert "NN CES" in md and "true commonest class" in md
    assert (tmp_path / "fields-m1.npy").exists()
    # a second run skips everything
    again = run_campaign(tiny_fields, ["replanning", "lattice"], tmp_path, budget=200.0, workers=1)
    assert len(again.records()) == 10


def test_dask_gives_the_same_records_as_in_process(tmp_path, tiny_fields):
    a = run_campaign(tiny_fields, ["greedy-constrained", "random"], tmp_path / "a", budget=150.0, workers=1).records()
    b = run_campaign(tiny_fields, ["greedy-constrained", "random"], tmp_path / "b", budget=150.0, workers=2).records()
    assert _strip(a) == _strip(b)


def test_dask_workers_run_numba_on_one_thread(tmp_path):
    """The workers share the cores; each task must use one numba thread. Started from a script
    that imports fieldscout (the CLI), the workers re-import numba before their environment
    applies, so NUMBA_NUM_THREADS=1 there had given them numba's default (2 threads each)."""
    out = _cli(["--count", "1", "--rows", "5", "--cols", "6", "--strategies", "greedy,random",
                "--budget", "60", "--workers", "2", "--out", "c"], tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    records = ResultStore(tmp_path / "c" / "results.sqlite").records()
    assert records and {r["timing"]["numba_threads"] for r in records} == {1}
    in_process = _one_in_process_record(tmp_path)
    assert in_process["timing"]["numba_threads"] == numba.get_num_threads()


def _one_in_process_record(tmp_path):
    fields = {"m1": fs.mrf.m1(fs.FieldGrid(4, 5)).sample(1, seed=1).astype(np.int64)}
    return run_campaign(fields, ["random"], tmp_path / "solo", budget=40.0, workers=1).records()[0]


def test_identical_runs_give_identical_records(tmp_path, tiny_fields):
    """Same settings, same records: seeds per mission come from SeedSequence, not the clock."""
    fields = {"m1": tiny_fields["m1"][:2]}
    kw = {"budgets": [80.0, 160.0], "launches": "random:2", "workers": 1, "seed": 3}
    a = run_campaign(fields, ["random", "greedy", "replanning"], tmp_path / "a", **kw).records()
    b = run_campaign(fields, ["random", "greedy", "replanning"], tmp_path / "b", **kw).records()
    assert _strip(a) == _strip(b)
    c = run_campaign(fields, ["random"], tmp_path / "c", **{**kw, "seed": 4}).records()
    assert [r["path"] for r in c] != [r["path"] for r in a if r["strategy"] == "random"]


def test_changed_settings_are_refused(tmp_path, tiny_fields):
    run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path, budget=100.0, workers=1)
    with pytest.raises(ValueError, match=r"other settings.*budgets"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path, budget=300.0, workers=1)


def test_the_same_fields_in_another_order_are_another_campaign(tmp_path, tiny_fields):
    """Fields were fingerprinted by shape and class sum: a reordered set passed for the same one."""
    f = tiny_fields["m1"]
    run_campaign({"m1": f}, ["lattice"], tmp_path, budget=60.0, workers=1)
    with pytest.raises(ValueError, match="other fields"):
        run_campaign({"m1": f[::-1]}, ["lattice"], tmp_path, budget=60.0, workers=1)
    # and a mask is part of a field
    masked = f.copy()
    classes = masked[:1].astype(np.int8)
    mask = np.ones_like(classes, dtype=bool)
    mask[0, 0, 0] = False
    classes[0, 0, 0] = -1
    t = TruthFields(classes, mask, 4, ClassRule("unstated", (), 4))
    run_campaign({"m1": t}, ["lattice"], tmp_path / "x", models=["m1"], budget=60.0, workers=1)
    full = TruthFields(f[:1].astype(np.int8), np.ones_like(mask), 4, ClassRule("unstated", (), 4))
    with pytest.raises(ValueError, match="other fields"):
        run_campaign({"m1": full}, ["lattice"], tmp_path / "x", models=["m1"], budget=60.0, workers=1)


def test_a_refused_rerun_leaves_the_folder_as_it_was(tmp_path):
    """The CLI wrote fields-<model>.npy before the settings check: a refused rerun overwrote them."""
    base = ["--model", "m1", "--rows", "5", "--cols", "6", "--strategies", "lattice", "--budget", "50",
            "--workers", "1", "--out", "c"]
    assert _cli([*base, "--count", "2", "--seed", "1"], tmp_path).returncode == 0
    before = {p.name: p.read_bytes() for p in (tmp_path / "c").iterdir() if p.is_file()}
    for other, says in ((["--count", "2", "--seed", "2"], "the same counts, other plots"),
                        (["--count", "3", "--seed", "1"], "m1: 2 fields there, 3 now")):
        out = _cli([*base, *other], tmp_path)
        assert out.returncode == 2 and "other settings" in out.stderr and says in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
        after = {p.name: p.read_bytes() for p in (tmp_path / "c").iterdir() if p.is_file()}
        assert after["fields-m1.npy"] == before["fields-m1.npy"]
        assert after["tables.md"] == before["tables.md"]


def test_a_second_campaign_on_one_folder_is_refused(tmp_path):
    with FolderLock(tmp_path / "c", "campaign folder"):
        out = _cli(["--count", "1", "--rows", "4", "--cols", "4", "--strategies", "lattice", "--workers", "1",
                    "--out", "c"], tmp_path)
    assert out.returncode == 2 and "another fieldscout command" in out.stderr
    assert not (tmp_path / "c" / "results.sqlite").exists()


@pytest.mark.parametrize("name", ["tables.md", "results.sqlite", "fields-m1.npy"])
def test_a_planted_link_is_never_written_through(tmp_path, tiny_fields, name):
    (tmp_path / "c").mkdir()
    target = tmp_path / "elsewhere"
    target.write_text("precious")
    (tmp_path / "c" / name).symlink_to(target)
    with pytest.raises(ValueError, match="symbolic link"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path / "c", budget=60.0, workers=1)
    assert target.read_text() == "precious"


def test_real_fields_with_a_mask_launches_and_budgets(tmp_path):
    rng = np.random.default_rng(0)
    classes = fs.mrf.m1(fs.FieldGrid(7, 9), n_classes=3).sample(2, seed=5).astype(np.int8)
    mask = np.ones(classes.shape, dtype=bool)
    mask[0, -1, :2] = False           # the bottom-left corner of field 0 was not surveyed
    mask[1, rng.random((7, 9)) < 0.2] = False
    classes[~mask] = -1
    real = TruthFields(classes, mask, 3, ClassRule("unstated", (), 3))
    other = fs.mrf.m2(fs.FieldGrid(4, 11)).sample(1, seed=6).astype(np.int64)
    seen = []
    store = run_campaign({"plots": real, "strip": TruthFields(other.astype(np.int8), np.ones(other.shape, bool), 4,
                                                              ClassRule("unstated", (), 4))},
                         ["lattice", "random", "replanning(n_goals=3)"], tmp_path, models=["m1", "m2"],
                         budgets=[40.0, 90.0], launches="corners", workers=1,
                         progress=lambda d, t, e: seen.append((d, t)))
    records = store.records()
    # total = fields x launches x budgets x strategies x priors (field 0 of "plots" has 4 distinct corners)
    n_launch = {(r["field_set"], r["field"]): r["launch"] + 1 for r in records}
    assert seen[-1] == (len(records), len(records))
    assert len(records) == sum(n_launch.values()) * 2 * 3 * 2
    for r in records:
        inside = classes[r["field"]] >= 0 if r["field_set"] == "plots" else np.ones((4, 11), bool)
        assert r["n_plots"] == int(inside.sum()) and r["n_classes"] == (3 if r["field_set"] == "plots" else 4)
        assert all(inside.ravel()[p] for p in [r["launch_plot"], *r["path"]])  # never outside the mask
        assert r["summary"]["launch"] == r["launch_plot"]
        assert r["summary"]["learn"] is True  # real fields: the prior is learned by default
    # the corners, each moved to the nearest plot inside
    corners = launch_plots(mask[0], "corners")
    assert corners == [5 * 9, 6 * 9 + 8, 0, 8]  # bottom-left (6, 0) unsurveyed: (5, 0) is nearest
    assert launch_plots(np.ones((1, 4), bool), "corners") == [0, 3]  # duplicates dropped
    # a mission per budget: the bigger budget flies further (or as far), and is a mission of its own
    for r in records:
        if r["budget"] == 40.0:
            twin = next(q for q in records if q["budget"] == 90.0 and
                        (q["strategy"], q["model"], q["field_set"], q["field"], q["launch"]) ==
                        (r["strategy"], r["model"], r["field_set"], r["field"], r["launch"]))
            assert r["summary"]["distance_m"] <= 40.0 + 1e-9 and twin["summary"]["budget"] == 90.0
    written = write_report(records, tmp_path, strategies=["lattice", "random", "replanning(n_goals=3)"],
                           budgets=[40.0, 90.0], cost_model="paper", fields={"plots": real}, per_field=True,
                           launches="corners")
    md = (tmp_path / "tables.md").read_text()
    assert "## Per field" in md and "### plots[1]" in md and "M2 prior" in md
    assert "Each budget is flown as its own mission" in md
    q = quality_at_budget(records, by_field=True)
    over = [x for x in q if x["scope"] == "overall" and x["model"] == "m1" and x["budget"] == 90.0]
    assert {x["strategy"] for x in over} == {"lattice", "random", "replanning(n_goals=3)"}
    assert all(x["n"] == 3 for x in over)  # units: fields
    rnd = next(x for x in over if x["strategy"] == "random")
    assert rnd["reference"] == "lattice" and rnd["vs_reference"] is not None
    per = [x for x in q if x["scope"] == "plots[0]" and x["budget"] == 40.0]
    assert all(x["n"] == 4 for x in per)  # units: its launch points
    assert any(p.name == "path_example.png" for p in written)


def test_quality_rows_follow_the_budget(tmp_path, tiny_fields):
    """The quality-at-budget rows were fixed at 1000-4500 m whatever --budget said."""
    store = run_campaign({"m1": tiny_fields["m1"][:2]}, ["lattice"], tmp_path, budget=120.0, workers=1)
    q = quality_at_budget(store.records())
    assert sorted({x["budget"] for x in q}) == [30.0, 60.0, 90.0, 120.0] and all(x["read_off"] for x in q)


def test_strategy_specs_key_the_store(tmp_path, tiny_fields):
    store = run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice", "lattice( rule = 'densest-whole' )"], tmp_path,
                         budget=100.0, workers=1)
    assert {r["strategy"] for r in store.records()} == {"lattice", "lattice(rule=densest-whole)"}
    assert {k[0] for k in store.done()} == {"lattice", "lattice(rule=densest-whole)"}
    with pytest.raises(ValueError, match="unknown lattice rule"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice(rule=nope)"], tmp_path / "b", workers=1)


def _count(db):
    try:
        with sqlite3.connect(db, timeout=5) as con:
            return con.execute("SELECT COUNT(*) FROM missions").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_killed_campaign_resumes_and_loses_nothing(tmp_path):
    args = [sys.executable, "-m", "fieldscout.cli", "campaign", "--model", "m1", "--count", "12", "--rows", "8",
            "--cols", "10", "--strategies", "greedy,lattice", "--budget", "400", "--workers", "1", "--out", "c"]
    proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = tmp_path / "c" / "results.sqlite"
    deadline = time.time() + 240
    while time.time() < deadline and not (db.exists() and _count(db) >= 5):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = _count(db)
    assert 5 <= before < 24, "the campaign finished before it could be killed"
    done_before = ResultStore(db).done()
    out = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert f"{before} of 24 missions already" in out.stderr
    store = ResultStore(db)
    assert len(store.records()) == 24 and done_before <= store.done()
    assert (tmp_path / "c" / "tables.md").exists()


def test_campaign_cli_bad_input(tmp_path):
    for extra in (["--strategies", "greedy,zigzag"], ["--model", "m7"], ["--truth", "none.npy"],
                  ["--model", "m1,m2", "--truth", "x.npy"], ["--strategies", "lattice(rule=zz)"],
                  ["--strategies", "replanning(n_goals=0)"], ["--strategies", "replanning(x=1"],
                  ["--launches", "edges"], ["--launches", "random:0"], ["--budgets", "100,abc"],
                  ["--budgets", "100,-5"], ["--budget", "100", "--budgets", "200"], ["--truth", "builtin:nope"],
                  ["--truth", "builtin:larvae-untreated", "--rows", "10"],
                  ["--truth", "builtin:larvae-untreated", "--classes", "5"],  # it stores K = 4
                  ["--truth", "builtin:larvae-untreated", "--count", "2"],  # it flies its own fields
                  ["--truth", "builtin:weeds,builtin:weeds"]):  # twice, it would count twice
        sampled = [] if "--truth" in extra else ["--count", "1"]
        out = _cli([*sampled, *extra, "--out", "c"], tmp_path, timeout=120)
        assert out.returncode == 2, (extra, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr, (extra, out.stderr)
        assert not (tmp_path / "c").exists(), extra  # nothing written, not even the folder


def test_campaign_cli_real_fields(tmp_path):
    """--truth with a builtin and a .npz of another K: each keeps its grid and K; per-field tables."""
    k3 = fs.mrf.m1(fs.FieldGrid(5, 6), n_classes=3).sample(2, seed=9).astype(np.int8)
    fs.fields.save_truth(TruthFields(k3, np.ones(k3.shape, bool), 3, ClassRule("unstated", (), 3)),
                         tmp_path / "k3.npz")
    out = _cli(["--truth", "k3.npz,builtin:larvae-untreated", "--strategies", "lattice,random",
                "--budgets", "30,60", "--launches", "random:2", "--workers", "1", "--out", "c"], tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stdout and "24 missions" in out.stdout  # 3 fields x 2 launches x 2 budgets x 2 strategies
    md = (tmp_path / "c" / "tables.md").read_text()
    assert "### k3[1]: 5 x 6 plots, 30 inside, K = 3" in md and "### larvae-untreated[0]: 65 x 5 plots" in md
    assert "priors re-estimated from the photos in flight" in md  # --truth learns by default
    empty = re.compile(r"\| \d+% \|( - \| - \| - \| - \| - \| 0 \|)+")  # a row no mission reached
    assert not [line for line in md.splitlines() if empty.fullmatch(line)]
    assert "the rows beyond are left out" in md  # 60 m samples far less than half of the 65 x 5 field
    with open(tmp_path / "c" / "fields.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["n_classes"] for r in rows] == ["3", "3", "4"]


def test_a_noisy_camera_campaign(tmp_path, tiny_fields):
    fields = {"m1": tiny_fields["m1"][:2]}
    exact = run_campaign(fields, ["lattice"], tmp_path / "exact", budget=300.0, workers=1).records()
    noisy = run_campaign(fields, ["lattice"], tmp_path / "noisy", budget=300.0, noise=0.4, workers=1).records()
    assert all(r["noise"] == 0.4 for r in noisy)
    # the same plots are flown, but what the camera reports (and so the maps) differ
    assert [r["path"] for r in exact] == [r["path"] for r in noisy]
    assert [r["curve"]["ces"] for r in exact] != [r["curve"]["ces"] for r in noisy]
    # the baselines use the classes the camera reported, not the truth
    assert [r["curve"]["nn_ces"] for r in exact] != [r["curve"]["nn_ces"] for r in noisy]
    with pytest.raises(ValueError, match="noise"):
        run_campaign(fields, ["lattice"], tmp_path / "bad", noise=1.5, workers=1)


def test_a_random_design_of_many_stops_is_the_same_twice(tmp_path):
    fields = {"m1": fs.mrf.m1(fs.FieldGrid(12, 12)).sample(1, seed=3).astype(np.int64)}
    a = run_campaign(fields, ["random"], tmp_path / "a", budget=4500.0, workers=1).records()
    b = run_campaign(fields, ["random"], tmp_path / "b", budget=4500.0, workers=1).records()
    assert len(a[0]["path"]) > 60
    assert _strip(a) == _strip(b)


def test_learning_is_a_campaign_setting(tmp_path, tiny_fields):
    """Sampled fields fly the known prior unless asked; learn=True re-estimates it; a rerun with
    the other setting is another campaign."""
    fixed = run_campaign(tiny_fields, ["lattice"], tmp_path / "a", workers=1).records()
    assert all(r["summary"]["learn"] is False for r in fixed)
    learned = run_campaign(tiny_fields, ["lattice"], tmp_path / "b", workers=1, learn=True).records()
    assert all(r["summary"]["learn"] is True and "initial_prior" in r["summary"] for r in learned)
    with pytest.raises(fs.InputError, match="learn"):
        run_campaign(tiny_fields, ["lattice"], tmp_path / "a", workers=1, learn=True)
    with pytest.raises(fs.InputError, match="learn must be"):
        run_campaign(tiny_fields, ["lattice"], tmp_path / "c", workers=1, learn="yes")


def test_a_scheduler_that_does_not_answer_is_named(monkeypatch):
    import fieldscout.experiments.campaign as campaign

    monkeypatch.setattr(campaign, "SCHEDULER_CONNECT_S", 0.5)
    with pytest.raises(fs.InputError, match=r"no Dask scheduler answered at tcp://127\.0\.0\.1:1 within 0\.5 s"):
        campaign._client(1, "tcp://127.0.0.1:1")
    with pytest.raises(fs.InputError, match="not a Dask scheduler address"):
        campaign._client(1, "garbage")


@pytest.mark.parametrize("workers", [0, -1, 1.5])
def test_a_worker_count_below_one_is_refused(tmp_path, workers):
    fields = {"m1": fs.mrf.m1(fs.FieldGrid(4, 5)).sample(1, seed=0)}
    with pytest.raises(fs.InputError, match="workers"):
        run_campaign(fields, ["lattice"], tmp_path / "c", workers=workers)
    assert not (tmp_path / "c").exists()


def test_a_rerun_with_fewer_strategies_says_what_the_tables_leave_out(tmp_path):
    base = ["--model", "m1", "--rows", "4", "--cols", "5", "--count", "1", "--budget", "40", "--workers", "1",
            "--out", "c"]
    assert _cli([*base, "--strategies", "lattice,random"], tmp_path).returncode == 0
    out = _cli([*base, "--strategies", "lattice"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "also holds random, not in these tables" in out.stderr
    assert "| random |" not in (tmp_path / "c" / "tables.md").read_text()


def test_a_store_that_cannot_be_opened_and_too_many_workers_are_one_line(tmp_path, tiny_fields):
    (tmp_path / "c" / "results.sqlite").mkdir(parents=True)  # a folder where the store goes
    with pytest.raises(fs.InputError, match="cannot open the campaign store"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path / "c", budget=60.0, workers=1)
    with pytest.raises(fs.InputError, match=r"workers must be an integer in \[1, 256\]"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path / "d", budget=60.0, workers=100_000)
    out = _cli(["--rows", "4", "--cols", "5", "--count", "99999999999999", "--strategies", "lattice", "--out", "e"],
               tmp_path)
    assert out.returncode == 2 and "more than fieldscout samples at once" in out.stderr, out.stderr
