"""Rectangular plots (a field trial's 15 m x 1.8 m drill plots): every metre on the right axis.

Convention (fieldscout.grid): x along the rows (increasing column) spans a plot's *length*,
y across them (increasing row) its *width*; ``FieldGrid(rows, cols, width, plot_length_m=length)``.
"""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.baselines import baseline_curves, nearest_neighbour_map
from fieldscout.costs import get_cost_model
from fieldscout.errors import InputError, JournalMismatchError
from fieldscout.mission import read_journal, run_mission
from fieldscout.planning import NavigationTask, build_plan
from fieldscout.planning.pddl import to_pddl

SRC = str(Path(__file__).resolve().parents[1] / "src")
WIDTH, LENGTH = 1.8, 15.0


def trial_grid(rows=12, cols=6):
    return fs.FieldGrid(rows, cols, WIDTH, plot_length_m=LENGTH)


# ------------------------------------------------------------------------------ the grid
def test_square_grids_are_as_before():
    g = fs.FieldGrid(2, 3)
    assert g == fs.FieldGrid(2, 3, 3.0, plot_length_m=3.0) and hash(g) == hash(fs.FieldGrid(2, 3, 3.0, 3.0))
    assert g.is_square and (g.plot_width_m, g.plot_length_m, g.spacing_m) == (3.0, 3.0, (3.0, 3.0))
    assert repr(g) == "FieldGrid(rows=2, cols=3, plot_size_m=3.0)"
    assert "plot_length_m=15.0" in repr(trial_grid())


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "15"])
def test_bad_plot_length_is_named(bad):
    with pytest.raises(InputError, match="plot_length_m"):
        fs.FieldGrid(3, 3, 1.8, plot_length_m=bad)


def test_centres_and_distances_on_rectangular_plots():
    g = fs.FieldGrid(3, 4, WIDTH, plot_length_m=LENGTH)
    assert not g.is_square and g.spacing_m == (LENGTH, WIDTH) and g.shortest_side_m == WIDTH
    # plot 0 is (row 0, col 0); plot 11 is (row 2, col 3): x = 3.5 lengths, y = 2.5 widths
    assert np.allclose(g.centres_m([0, 11]), [[7.5, 0.9], [52.5, 4.5]])
    assert g.distance_m(0, 1) == pytest.approx(LENGTH)  # along the row: one length
    assert g.distance_m(0, 4) == pytest.approx(WIDTH)  # across the rows: one width
    assert g.distance_m(0, 11) == pytest.approx(3 * LENGTH + 2 * WIDTH)
    assert g.distance_m(0, 11, "euclidean") == pytest.approx(np.hypot(3 * LENGTH, 2 * WIDTH))
    c = g.centres_m()
    brute = np.abs(c[:, None] - c[None, :]).sum(axis=2)
    assert np.allclose(g.distance_matrix_m(np.arange(g.n_plots)), brute)
    assert np.allclose(g.distance_matrix_m(np.arange(g.n_plots), "euclidean"),
                       np.hypot(*(c[:, None] - c[None, :]).transpose(2, 0, 1)))
    assert g.steps(0, 11) == 5 and g.steps(0, 1) == g.steps(0, 4) == 1


@pytest.mark.parametrize("radius", [0.0, 1.8, 5.0, 12.0, 16.0, 40.0])
def test_disk_of_a_radius_in_metres_matches_brute_force(radius):
    g = fs.FieldGrid(61, 9, WIDTH, plot_length_m=LENGTH)
    plot = g.index(30, 4)
    c = g.centres_m()
    want = {i for i in range(g.n_plots) if np.hypot(*(c[i] - c[plot])) <= radius + 1e-9}
    assert set(g.within_radius(plot, radius).tolist()) == want
    offsets = {(int(dr), int(dc)) for dr, dc in g.disk_offsets(radius)}
    assert offsets == {(int(i // g.cols) - 30, int(i % g.cols) - 4) for i in want}
    if radius == 12.0:  # the paper's disk: 6 widths either side, no column beyond its own
        assert offsets == {(dr, 0) for dr in range(-6, 7)}


def test_gain_window_and_disk_follow_each_axis():
    from fieldscout.quality import expected_gain, gain_window_half

    g = trial_grid(30, 6)
    post = fs.mrf.m1(g).posterior({0: 1, 40: 2})
    half_r, half_c = gain_window_half(post, 12.0)
    assert half_r >= 7 and half_c >= 1  # the disk reaches 6 rows (plus one) but no other column
    gains = expected_gain(post, 12.0)
    assert np.isnan(gains[[0, 40]]).all() and np.isfinite(np.delete(gains, [0, 40])).all()


# ------------------------------------------------------------------------------ planning
def test_plans_measure_each_leg_on_its_axis():
    g = trial_grid(5, 4)
    task = NavigationTask(g, start=g.index(4, 0), goals=(g.index(0, 3), g.index(2, 1)), coverage="neighbours")
    assert task.cost_per_m == pytest.approx(1 / WIDTH)  # one unit per move across the shorter side
    # neighbour coverage is the plot graph's: a plot 15 m away along the row is a neighbour
    assert task.covers(g.index(0, 2)).tolist() == [g.index(0, 3)]
    plan = build_plan(task, [g.index(0, 2), g.index(2, 1)], "test")
    plan.check(task)
    steps = np.diff(np.asarray(plan.waypoints))
    want = sum(LENGTH if abs(s) == 1 else WIDTH for s in steps)
    assert plan.length_m == pytest.approx(want) == pytest.approx(task.route_length_m(plan.observations))
    for planner in ("route", "siw") if fs.planning.siw_available() else ("route",):
        p = fs.planning.plan(task, planner=planner)
        p.check(task)
        assert set(p.covered_goals) == set(task.goals)


def test_pddl_costs_each_move_by_its_side():
    domain, problem = to_pddl(NavigationTask(trial_grid(2, 2), 0, (3,)))
    assert "(increase (total-cost) 83)" in domain and "goto-across" in domain  # 15 / 1.8 units, 1 unit
    assert "(adjacent p0 p1)" in problem and "(adjacent-across p0 p2)" in problem
    square_domain, square_problem = to_pddl(NavigationTask(fs.FieldGrid(2, 2), 0, (3,)))
    assert "across" not in square_domain + square_problem


def test_nearest_neighbour_baseline_is_nearest_in_metres():
    g = fs.FieldGrid(5, 3, WIDTH, plot_length_m=LENGTH)
    # plot (0, 1) is one column (15 m) from the photo at (0, 0) and 4 rows (7.2 m) from (4, 1)
    nn = nearest_neighbour_map(g, {g.index(0, 0): 1, g.index(4, 1): 2})
    assert nn[0, 1] == 2 and nn[0, 0] == 1
    truth = fs.mrf.m1(g).sample(1, seed=3)[0]
    path = [3, 11, 7, 0, 14]
    seen = [int(truth.ravel()[p]) for p in path]
    curves = baseline_curves(g, path, seen, truth, 4)
    for k in range(1, len(path) + 1):
        est = nearest_neighbour_map(g, dict(zip(path[:k], seen[:k], strict=True)))
        assert curves["nn_ces"][k] == pytest.approx(float((est == truth).mean()))


# ------------------------------------------------------------------------------ missions
class _Plans:
    def __init__(self):
        self.plans, self.obs = [], []

    def on_plan(self, event):
        self.plans.append(event)

    def on_observation(self, event):
        self.obs.append(event)


@pytest.mark.parametrize(("cost_model", "budget", "strategy"),
                         [("paper", 600.0, "replanning"), ("energy", 20_000.0, "replanning"),
                          ("energy", 20_000.0, "lattice"), ("paper", 600.0, "greedy-constrained")])
def test_a_mission_on_drill_plots_flies_the_metric_path_within_budget(cost_model, budget, strategy):
    g = trial_grid(20, 8)
    model = fs.mrf.m1(g)
    truth = model.sample(1, seed=1)[0]
    watch = _Plans()
    res = run_mission(truth, model, strategy, cost_model, budget, observers=[watch])
    cm = get_cost_model(cost_model)
    s = res.summary
    assert (s["plot_width_m"], s["plot_length_m"]) == (WIDTH, LENGTH)
    stops = np.asarray([res.launch, *res.path])
    flown = float(g.distance_m(stops[:-1], stops[1:], cm.metric).sum())
    assert s["observations"] > 5 and s["distance_m"] == pytest.approx(flown, abs=1e-6)
    assert res.trace[-1]["distance_m"] == pytest.approx(flown, abs=1e-6)
    used = cm.budget_use(flown + s["return_leg_m"], s["observations"])
    assert used <= budget + 1e-6
    # every plan fits what was left when it was made, the way home included
    for p in watch.plans:
        here = res.launch if p.step == 0 else res.path[p.step - 1]
        left = budget if p.step == 0 else watch.obs[p.step - 1].budget_left
        legs = np.asarray([here, *p.plots])
        metres = float(g.distance_m(legs[:-1], legs[1:], cm.metric).sum())
        home = float(g.distance_m(legs[-1], res.launch, cm.metric)) if cm.return_to_launch else 0.0
        assert cm.budget_use(metres + home, len(p.plots)) <= left + 1e-6


def test_a_rectangular_journal_resumes_and_refuses_another_plot_size(tmp_path):
    g = trial_grid(14, 6)
    model = fs.mrf.m1(g)
    truth = model.sample(1, seed=5)[0]
    full = run_mission(truth, model, "replanning", "energy", 20_000.0, journal=tmp_path / "j.jsonl")
    contents = read_journal(tmp_path / "j.jsonl")
    assert contents.header["grid"] == {"rows": 14, "cols": 6, "plot_width_m": WIDTH, "plot_length_m": LENGTH}
    cut = len(contents.observations) // 2
    part = type(contents)(contents.header, contents.observations[:cut],
                          [p for p in contents.plans if p["step"] < cut])
    again = run_mission(truth, model, "replanning", "energy", 20_000.0, replay=part)
    assert again.path == full.path and again.summary["distance_m"] == full.summary["distance_m"]
    square = fs.mrf.m1(fs.FieldGrid(14, 6, WIDTH))
    with pytest.raises(JournalMismatchError, match=r"15 m x 1\.8 m"):
        run_mission(truth, square, "replanning", "energy", 20_000.0, replay=part)


# ------------------------------------------------------------------------------ GIS
def test_geojson_plots_are_15_by_1_8_metres(tmp_path):
    pytest.importorskip("rasterio")
    from fieldscout.geo import geodesic_m, load_field, write_geojson, write_map_rasters

    ring = [[1.4500, 43.6000], [1.4515, 43.6000], [1.4515, 43.6008], [1.4500, 43.6008], [1.4500, 43.6000]]
    (tmp_path / "f.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    f = load_field(tmp_path / "f.geojson", WIDTH, bearing_deg=90.0, plot_length_m=LENGTH)  # rows run east
    assert (f.grid.plot_width_m, f.grid.plot_length_m) == (WIDTH, LENGTH)
    # ~121 m east-west (9 lengths of 15 m), ~89 m north-south (50 widths of 1.8 m), in UTM
    assert f.grid.cols == 9 and f.grid.rows in (50, 51)
    post = fs.mrf.m1(f.grid, mask=f.mask).posterior()
    path = write_geojson(post, f, tmp_path / "map.geojson")
    feats = json.loads(path.read_text())["features"]
    assert len(feats) == int(f.mask.sum())
    for feat in feats[:: max(1, len(feats) // 20)]:
        (lon, lat) = np.asarray(feat["geometry"]["coordinates"][0]).T
        sides = sorted(geodesic_m(lat[:-1], lon[:-1], lat[1:], lon[1:]))
        assert sides == pytest.approx([WIDTH, WIDTH, LENGTH, LENGTH], abs=0.01)
    # a plot's centre lies in its own polygon, and neighbours along the row are a length apart
    c = f.centres_lonlat(np.array([0, 1, f.grid.cols]))
    assert geodesic_m(c[0, 1], c[0, 0], c[1, 1], c[1, 0]) == pytest.approx(LENGTH, abs=0.01)
    assert geodesic_m(c[0, 1], c[0, 0], c[2, 1], c[2, 0]) == pytest.approx(WIDTH, abs=0.01)
    import rasterio

    tif = write_map_rasters(post, f, tmp_path / "map.tif")[0]
    with rasterio.open(tif) as src:
        a = src.transform
        assert np.hypot(a.a, a.d) == pytest.approx(LENGTH) and np.hypot(a.b, a.e) == pytest.approx(WIDTH)
    with rasterio.open(tmp_path / "map_northup.tif") as src:
        assert src.transform.a == pytest.approx(WIDTH / 2)


# ------------------------------------------------------------------------------ the CLI
def cli(*args, cwd):
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300, env=env)


SMALL = ("--rows", "10", "--cols", "5", "--cost-model", "energy", "--budget", "15000", "--seed", "2")


def _summary(d):
    s = json.loads((d / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in ("compute_s", "compile_s", "wall_s", "decision_ms_median",
                                                      "decision_ms_max")}


def test_cli_mission_on_drill_plots_round_trips_and_resumes(tmp_path):
    args = ("mission", *SMALL, "--plot-width", "1.8", "--plot-length", "15")
    full = cli(*args, "--out", "full", cwd=tmp_path)
    assert full.returncode == 0, full.stderr
    d = tmp_path / "full"
    s = _summary(d)
    assert (s["plot_width_m"], s["plot_length_m"]) == (WIDTH, LENGTH)
    g = trial_grid(10, 5)
    rows = (d / "trace.csv").read_text().strip().splitlines()
    head = rows[0].split(",")
    plots = [int(r.split(",")[head.index("plot")]) for r in rows[1:]]
    stops = np.asarray([(10 - 1) * 5, *plots])
    assert s["distance_m"] == pytest.approx(float(g.distance_m(stops[:-1], stops[1:], "euclidean").sum()), abs=1e-5)
    header = read_journal(d / "journal.jsonl").header
    assert (header["cli"]["plot_size"], header["cli"]["plot_length"]) == (WIDTH, LENGTH)
    # an interrupted run resumes to the same mission
    lines = (d / "journal.jsonl").read_text().splitlines()
    (d / "summary.json").unlink()
    (d / "journal.jsonl").write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    resumed = cli("mission", "--resume", "full", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert _summary(d) == s
    # the same field on square plots is another mission
    square = cli("mission", *SMALL, "--plot-size", "1.8", "--out", "square", cwd=tmp_path)
    assert square.returncode == 0, square.stderr
    assert _summary(tmp_path / "square")["plot_length_m"] == WIDTH


def test_cli_mission_flies_the_plot_size_stored_with_the_truth(tmp_path):
    from fieldscout.fields import save_truth, truth_from_classes

    classes = fs.mrf.m1(fs.FieldGrid(10, 5)).sample(1, seed=4)
    save_truth(dataclasses.replace(truth_from_classes(classes, 4), plot_width_m=WIDTH, plot_length_m=LENGTH),
               tmp_path / "trial.npz")
    out = cli("mission", "--truth", "trial.npz", "--cost-model", "energy", "--budget", "15000", "--no-learn",
              "--out", "stored", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    s = _summary(tmp_path / "stored")
    assert (s["plot_width_m"], s["plot_length_m"]) == (WIDTH, LENGTH)
    same = cli("mission", "--truth", "trial.npz", "--cost-model", "energy", "--budget", "15000", "--no-learn",
               "--plot-length", "15", "--out", "same", cwd=tmp_path)
    assert same.returncode == 0, same.stderr
    assert _summary(tmp_path / "same") == s
    clash = cli("mission", "--truth", "trial.npz", "--plot-size", "3", "--out", "clash", cwd=tmp_path)
    assert clash.returncode == 2 and len(clash.stderr.strip().splitlines()) == 1, clash.stderr
    assert "contradicts the plot width of 1.8 m stored with trial.npz" in clash.stderr


@pytest.mark.parametrize("bad", ["0", "-2", "nan", "inf", "wide"])
def test_cli_bad_plot_length_is_one_line_exit_2(tmp_path, bad):
    for command in ("mission", "campaign"):
        out = cli(command, "--plot-length", bad, cwd=tmp_path)
        assert out.returncode == 2 and "--plot-length" in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_help_documents_the_convention(tmp_path):
    for command in ("mission", "campaign"):
        text = " ".join(cli(command, "--help", cwd=tmp_path).stdout.split())
        assert "--plot-length" in text and "--plot-width" in text
        assert "along the rows (x, from one column to the next)" in text


def test_campaign_flies_each_fields_stored_plot_size(tmp_path):
    from fieldscout.experiments import run_campaign
    from fieldscout.fields import truth_from_classes

    classes = fs.mrf.m1(fs.FieldGrid(8, 5)).sample(1, seed=6)
    trial = dataclasses.replace(truth_from_classes(classes, 4), plot_width_m=WIDTH, plot_length_m=LENGTH)
    store = run_campaign({"trial": trial, "m1": classes}, ["lattice"], tmp_path / "c", models=["m1"],
                         cost_model="energy", budget=10_000.0, workers=1, learn=False)
    sizes = {r["field_set"]: (r["summary"]["plot_width_m"], r["summary"]["plot_length_m"]) for r in store.records()}
    store.close()
    assert sizes == {"trial": (WIDTH, LENGTH), "m1": (3.0, 3.0)}
    with pytest.raises(InputError, match="contradicts the plot length 15 m stored with field trial"):
        run_campaign({"trial": trial}, ["lattice"], tmp_path / "d", models=["m1"], plot_length=12.0, workers=1)
    assert not (tmp_path / "d").exists()


def test_cli_campaign_with_plot_length(tmp_path):
    out = cli("campaign", "--rows", "8", "--cols", "5", "--count", "1", "--strategies", "lattice",
              "--cost-model", "energy", "--budget", "10000", "--workers", "1", "--plot-width", "1.8",
              "--plot-length", "15", "--out", "c", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    from fieldscout.experiments import ResultStore

    store = ResultStore(tmp_path / "c" / "results.sqlite")
    try:
        assert store.meta("config")["plot_length"] == LENGTH and store.meta("config")["plot_size"] == WIDTH
        (rec,) = store.records()
        assert (rec["summary"]["plot_width_m"], rec["summary"]["plot_length_m"]) == (WIDTH, LENGTH)
    finally:
        store.close()
