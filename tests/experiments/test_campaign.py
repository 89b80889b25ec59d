import csv
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.experiments import ResultStore, checkpoint_rows, run_campaign, write_report


@pytest.fixture(scope="module")
def tiny_fields():
    grid = fs.FieldGrid(6, 8)
    return {"m1": fs.mrf.m1(grid).sample(3, seed=1).astype(np.int64),
            "m2": fs.mrf.m2(grid).sample(2, seed=2).astype(np.int64)}


def test_in_process_campaign_and_report(tmp_path, tiny_fields):
    store = run_campaign(tiny_fields, ["replanning", "lattice"], tmp_path, budget=200.0, workers=1)
    records = store.records()
    assert len(records) == 2 * 5 and store.done() >= {("lattice", "m2", 1)}
    rows = checkpoint_rows(records)
    # every mission has its 0 % row and a final row; no row beyond what a mission observed
    for rec in records:
        key = (rec["strategy"], rec["model"], rec["field"])
        mine = [r for r in rows if (r["strategy"], r["model"], r["field"]) == key]
        assert mine[0]["sampled_fraction"] == "0.00" and mine[-1]["sampled_fraction"] == "final"
        assert all(r["observations"] <= rec["summary"]["observations"] for r in mine)
        assert mine[-1]["ces"] == pytest.approx(rec["summary"]["ces"])
    written = write_report(records, tmp_path, strategies=["replanning", "lattice"], budget=200.0,
                           cost_model="paper", fields=tiny_fields)
    names = {p.name for p in written}
    assert {"checkpoints.csv", "tables.md", "tables.csv", "quality_at_budget.csv", "quality_vs_distance.png",
            "path_example.png"} <= names
    with open(tmp_path / "checkpoints.csv") as fh:
        head = next(csv.reader(fh))
    assert head == ["strategy", "model", "field", "sampled_fraction", "observations", "distance_m", "energy_j",
                    "replans", "eps_per_plot", "ces"]
    md = (tmp_path / "tables.md").read_text()
    assert "### M1" in md and "### M2" in md
    # a second run skips everything
    again = run_campaign(tiny_fields, ["replanning", "lattice"], tmp_path, budget=200.0, workers=1)
    assert len(again.records()) == 10


def test_dask_gives_the_same_records_as_in_process(tmp_path, tiny_fields):
    a = run_campaign(tiny_fields, ["greedy-constrained"], tmp_path / "a", budget=150.0, workers=1).records()
    b = run_campaign(tiny_fields, ["greedy-constrained"], tmp_path / "b", budget=150.0, workers=2).records()
    strip = [(r["strategy"], r["model"], r["field"], r["path"], r["curve"]["ces"]) for r in a]
    assert strip == [(r["strategy"], r["model"], r["field"], r["path"], r["curve"]["ces"]) for r in b]


def test_changed_settings_are_refused(tmp_path, tiny_fields):
    run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path, budget=100.0, workers=1)
    with pytest.raises(ValueError, match="other settings"):
        run_campaign({"m1": tiny_fields["m1"][:1]}, ["lattice"], tmp_path, budget=300.0, workers=1)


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
                  ["--model", "m1,m2", "--truth", "x.npy"]):
        out = subprocess.run([sys.executable, "-m", "fieldscout.cli", "campaign", "--count", "1", *extra,
                              "--out", "c"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, (extra, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_a_noisy_camera_campaign(tmp_path, tiny_fields):
    fields = {"m1": tiny_fields["m1"][:2]}
    exact = run_campaign(fields, ["lattice"], tmp_path / "exact", budget=300.0, workers=1).records()
    noisy = run_campaign(fields, ["lattice"], tmp_path / "noisy", budget=300.0, noise=0.4, workers=1).records()
    assert all(r["noise"] == 0.4 for r in noisy)
    # the same plots are flown, but what the camera reports (and so the maps) differ
    assert [r["path"] for r in exact] == [r["path"] for r in noisy]
    assert [r["curve"]["ces"] for r in exact] != [r["curve"]["ces"] for r in noisy]
    with pytest.raises(ValueError, match="noise"):
        run_campaign(fields, ["lattice"], tmp_path / "bad", noise=1.5, workers=1)
