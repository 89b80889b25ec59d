"""The survey on a large field: windows shared, candidates thinned, designs ranked without sampled
fields, and a whole mission within its budget (no timing here: see benchmarks/bench_large_field.py)."""

import dataclasses

import numba
import numpy as np
import pytest

import fieldscout as fs
from fieldscout.costs import energy_cost_model, paper_cost_model
from fieldscout.mission import run_mission
from fieldscout.mrf.clamped import drawn_utilities, photo_value_windows
from fieldscout.strategies import designs as D
from fieldscout.strategies import survey
from fieldscout.strategies.coverage import (
    LARGE_FIELD_PLOTS,
    CoverageValues,
    plan_coverage,
    route_budget,
    thinned_candidates,
)

from ..conftest import compiled_after_warm_up


@pytest.fixture(scope="module")
def big():
    grid = fs.FieldGrid(120, 120)
    return fs.mrf.m1(grid)


def test_shared_windows_match_their_own_runs():
    model = fs.mrf.m2(fs.FieldGrid(40, 45))
    truth = model.sample(1, seed=4)[0].ravel()
    post = model.posterior({p: int(truth[p]) for p in (3, 700, 1500)})
    cand = np.flatnonzero(~post.observed_mask)[::3]
    own = photo_value_windows(post, cand, (4, 4), bp_margin=0, tol=1e-3)
    shared = photo_value_windows(post, cand, (4, 4), bp_margin=0, tol=1e-3, reuse_tol=1e-4)
    np.testing.assert_array_equal(np.isnan(own.expected), np.isnan(shared.expected))
    assert np.nanmax(np.abs(own.expected - shared.expected)) < 1e-3
    assert np.nanmax(np.abs(own.now - shared.now)) < 1e-3
    exact = photo_value_windows(post, cand, (4, 4), bp_margin=0, tol=1e-3, reuse_tol=1e-12)
    np.testing.assert_allclose(exact.expected, own.expected, atol=1e-9)


def _coverage_values_restated(post, half, cand, **options):
    """``CoverageValues.from_posterior`` as NumPy array operations on the windows of every
    candidate (the compiled row builder and the shared runs must give the same arrays)."""
    grid, inside = post.grid, post.model.mask
    pv = photo_value_windows(post, cand, half, bp_margin=0, **options)
    dr, dc = pv.offsets()
    r, c = np.divmod(cand, grid.cols)
    rr, cc = r[:, None, None] + dr[None], c[:, None, None] + dc[None]
    on = (rr >= 0) & (rr < grid.rows) & (cc >= 0) & (cc < grid.cols)
    plots = np.where(on, rr * grid.cols + cc, 0).reshape(cand.size, dr.size)
    valid = on.reshape(cand.size, dr.size) & inside[plots]
    value = np.where(valid, np.nan_to_num(pv.expected.reshape(cand.size, dr.size)), 0.0)
    return plots, valid, value


def _shared_groups(post, cand, half, quantum):
    """For each candidate, the first candidate whose BP window reads the same inputs rounded to
    multiples of ``quantum`` (its clipping, each plot's evidence over its largest, the messages):
    the old rule, restated with NumPy, that the shared runs must follow."""
    grid = post.grid
    phi = np.asarray(post.evidence)
    top = phi.max(axis=-1, keepdims=True)
    scaled = np.where(top > 0, phi / np.where(top > 0, top, 1.0), 0.0)
    msgs = np.moveaxis(np.asarray(post.messages), 0, 2).reshape(*grid.shape, -1)
    rounded = np.floor(np.concatenate([scaled, msgs], axis=-1) / quantum + 0.5).astype(np.int64)
    first, out = {}, []
    for t, p in enumerate(cand.tolist()):
        r, c = divmod(p, grid.cols)
        r0, r1 = max(r - half[0], 0), min(r + half[0] + 1, grid.rows)
        c0, c1 = max(c - half[1], 0), min(c + half[1] + 1, grid.cols)
        key = (r - r0, r1 - r, c - c0, c1 - c, rounded[r0:r1, c0:c1].tobytes())
        out.append(first.setdefault(key, t))
    return np.array(out)


@pytest.mark.parametrize("model_name, with_photos, with_mask, most_runs", [("m1", False, False, 0.25),
                                                                        ("m2", True, True, 0.99)])
def test_coverage_values_are_their_windows(model_name, with_photos, with_mask, most_runs):
    from fieldscout.mrf.clamped import photo_value_runs

    grid = fs.FieldGrid(60, 64)
    mask = None
    if with_mask:
        rr, cc = np.mgrid[: grid.rows, : grid.cols]
        mask = (((rr - 30) / 28.0) ** 2 + ((cc - 32) / 30.0) ** 2 <= 1).ravel()
    model = fs.mrf.MODELS[model_name](grid, mask=mask) if mask is not None else fs.mrf.MODELS[model_name](grid)
    post = model.posterior()
    if with_photos:
        truth = model.sample(1, seed=2)[0].ravel()
        post = model.posterior({int(p): int(truth[p]) for p in np.flatnonzero(model.mask)[::397]})
    cand = np.flatnonzero(model.mask & ~post.observed_mask)
    conf = np.full((4, 4), 0.05)
    np.fill_diagonal(conf, 0.85)
    assert grid.n_plots > LARGE_FIELD_PLOTS
    half = (2, 3)
    runs = photo_value_runs(post, cand, half, bp_margin=0, tol=1e-3, reuse_tol=survey.REUSE_TOL)
    assert runs.expected.shape[0] < most_runs * cand.size  # windows share runs
    groups = _shared_groups(post, cand, half, survey.REUSE_TOL)
    # candidate t reads the run of the first candidate with its inputs, and only those share one
    firsts = np.unique(groups)
    np.testing.assert_array_equal(runs.source, np.searchsorted(firsts, groups))
    for camera in (None, conf.T):
        values = CoverageValues.from_posterior(post, half, cand, outcome_likelihoods=camera, tol=1e-3)
        plots, valid, value = _coverage_values_restated(post, half, cand, outcome_likelihoods=camera, tol=1e-3,
                                                        reuse_tol=survey.REUSE_TOL)
        np.testing.assert_array_equal(values.candidates, cand)
        np.testing.assert_array_equal(values.plots, plots)
        np.testing.assert_array_equal(values.valid, valid)
        np.testing.assert_array_equal(values.value, value)
        assert values.side.shape == plots.shape


def test_reuse_tolerance_is_checked():
    post = fs.mrf.m1(fs.FieldGrid(6, 9)).posterior()
    with pytest.raises(fs.InputError, match="reuse_tol"):
        photo_value_windows(post, [10, 11], (2, 2), reuse_tol=1e-20)
    with pytest.raises(fs.InputError, match="reuse_tol"):
        photo_value_windows(post, [10, 11], (2, 2), reuse_tol=-1.0)


def test_objective_values_do_not_depend_on_the_threads():
    from fieldscout.strategies import coverage as C

    model = fs.mrf.m1(fs.FieldGrid(60, 60))
    values = CoverageValues.from_posterior(model.posterior(), (3, 3))
    rng = np.random.default_rng(3)
    sets = [rng.choice(3600, int(rng.integers(1, 400)), replace=False) for _ in range(150)]
    row = np.full(3600, -1)
    row[values.candidates] = np.arange(values.candidates.size)
    starts = np.concatenate([[0], np.cumsum([len(p) for p in sets])]).astype(np.int64)
    flat = row[np.concatenate(sets)].astype(np.int64)
    for sectors in (False, True):
        one = C._set_values(starts, flat, values.plots, values.value, values.valid, values.side, values.now, sectors, 1)
        for blocks in (2, 3, 7):
            many = C._set_values(starts, flat, values.plots, values.value, values.valid, values.side, values.now,
                                 sectors, blocks)
            np.testing.assert_array_equal(many, one)
        # each set's value is its own: a set scored alone scores the same
        alone = C.objective_values(values, sets[40:41], "sectors" if sectors else "coverage")
        assert alone[0] == one[40]


def test_drawn_utilities_average_the_predictive():
    model = fs.mrf.m1(fs.FieldGrid(12, 14))
    prior = model.posterior()
    plot = 80
    u = np.random.default_rng(0).random((400, model.grid.n_plots))
    drawn = drawn_utilities(prior, [[plot]], u, tol=1e-6)[0]
    assert len(np.unique(np.round(drawn, 6))) > 1
    each = np.array([model.posterior({plot: x}).utility() for x in range(4)])
    # each draw is the utility given one class of the plot (rerun from it, to 1e-6)
    assert np.min(np.abs(drawn[:, None] - each[None, :]), axis=1).max() < 1e-3
    assert drawn.mean() == pytest.approx(float(prior.marginals[plot] @ each), abs=0.05)
    # common random numbers: the same uniforms, the same draws; an empty set is the prior
    again = drawn_utilities(prior, [[plot], []], u[:3], tol=1e-6)
    np.testing.assert_array_equal(again[0], drawn[:3])
    np.testing.assert_allclose(again[1], prior.utility(), rtol=1e-9)


def test_sets_that_begin_alike_share_their_draws_and_keep_their_floats():
    from fieldscout.mrf.clamped import MIN_SHARED_PREFIX, _shared_prefixes

    model = fs.mrf.m2(fs.FieldGrid(30, 36))
    prior = model.posterior()
    rng = np.random.default_rng(4)
    order = rng.permutation(model.grid.n_plots)
    head, rest = order[:150], order[150:]
    sets = [head[:120], np.concatenate([head[:90], rest[:30]]), rest[40:140], head, head[:MIN_SHARED_PREFIX - 1],
            np.concatenate([rest[40:110], head[:10]]), np.array([], dtype=np.int64)]
    groups, starts, shared = _shared_prefixes(sets)
    # sets 0, 1 and 3 begin with the same 90 plots, 2 and 5 with the same 70; 4 is too short to share
    as_lists = [sorted(groups[starts[g]:starts[g + 1]].tolist()) for g in range(len(starts) - 1)]
    assert as_lists == [[0, 1, 3], [2, 5], [4], [6]]
    assert shared.tolist() == [90, 70, MIN_SHARED_PREFIX - 1, 0]
    u = rng.random((3, model.grid.n_plots))
    together = drawn_utilities(prior, sets, u)
    alone = np.array([drawn_utilities(prior, [s], u)[0] for s in sets])
    np.testing.assert_array_equal(together, alone)  # the same floats as each set drawn alone
    assert len(np.unique(together[:, 0])) == len(sets)


def test_cheapest_insertion_is_the_first_cheapest_edge():
    from fieldscout.strategies.coverage import _cheapest_insertion, _edge_cost

    rng = np.random.default_rng(2)
    for trial in range(60):
        length = int(rng.integers(1, 30))
        # stops on a coarse lattice (equal costs happen) or anywhere
        xy = rng.integers(0, 6, (length, 2)) * 3.0 if trial % 2 else rng.random((length, 2)) * 50
        x, y = (rng.integers(0, 6, 2) * 3.0) if trial % 2 else rng.random(2) * 50
        for euclid in (True, False):
            for has_end in (True, False):
                if has_end and length < 2:
                    continue
                rx, ry = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
                costs = [_edge_cost(rx, ry, length, p, x, y, euclid) for p in range(length - 1 if has_end else length)]
                best, pos = _cheapest_insertion(rx, ry, length, has_end, x, y, euclid)
                assert pos == int(np.argmin(costs)) and best == min(costs)


def test_designs_ranked_together_are_those_ranked_alone(big, monkeypatch):
    from fieldscout.mrf import clamped

    cm = paper_cost_model()
    missions = [(1500.0, 0, 0, 4000), (1050.0, 0, 0, 4000), (1500.0, 7260, 7260, 4000)]
    D.clear_design_cache()
    alone = [D.best_design(big, cm, *m, samples=4) for m in missions]
    D.clear_design_cache()
    groups = []
    real = clamped._shared_prefixes
    monkeypatch.setattr(clamped, "_shared_prefixes", lambda sets, **kw: groups.append(real(sets, **kw)) or groups[-1])
    together = D.best_designs(big, cm, missions, samples=4)
    # the same designs and scores, to the bit (realised CES: nan on a large field, never equal to itself)
    assert [dataclasses.replace(c, realised_ces=0.0) for c in together] == [
        dataclasses.replace(c, realised_ces=0.0) for c in alone]
    assert all(np.isnan(c.realised_ces) for c in together)
    assert len(groups) == 1  # every finalist drawn in one pass
    # the 1050 m designs begin as the 1500 m ones from the same start: they share those draws
    members, starts = groups[0][0], groups[0][1]
    first = alone[0].scored  # the 1500 m ranking's finalists come first, then the 1050 m ones
    mixed = [g for g in range(len(starts) - 1) if {i < first for i in members[starts[g]:starts[g + 1]]} == {
        True, False}]
    assert mixed
    D.clear_design_cache()


def test_drawn_scores_draw_a_set_once(monkeypatch):
    model = fs.mrf.m1(fs.FieldGrid(12, 14))
    D.clear_design_cache()
    sets = [np.arange(0, 168, 7), np.arange(3, 168, 11), np.arange(1, 168, 5)]
    fresh = D.drawn_scores(model, sets, 3, seed=5)
    D.clear_design_cache()
    calls = []
    real = D.drawn_utilities
    monkeypatch.setattr(D, "drawn_utilities", lambda post, plot_sets, u, **kw: calls.append(len(plot_sets)) or real(
        post, plot_sets, u, **kw))
    # one set first, then all three (and a repeat): the same rows as in one call, each set drawn once
    first = D.drawn_scores(model, sets[1:2], 3, seed=5)
    both = D.drawn_scores(model, [sets[0], sets[1], sets[2], sets[0]], 3, seed=5)
    np.testing.assert_array_equal(first[0], fresh[1])
    np.testing.assert_array_equal(both[:3], fresh)
    np.testing.assert_array_equal(both[3], fresh[0])
    assert calls == [1, 2]
    # another seed, other draws
    assert not np.array_equal(D.drawn_scores(model, sets[:1], 3, seed=6), fresh[:1])
    assert calls == [1, 2, 1]


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_the_survey_plans_the_same_on_one_thread_or_two(monkeypatch):
    model = fs.mrf.m1(fs.FieldGrid(60, 60))
    truth = model.sample(1, seed=2, sweeps=20)[0]
    pools = []
    real_map = survey.map_on_threads
    monkeypatch.setattr(survey, "map_on_threads", lambda fn, items, threads: pools.append(threads) or real_map(
        fn, items, threads))
    threads = numba.get_num_threads()
    flights = []
    try:
        for n in (1, 2):
            numba.set_num_threads(n)
            survey._CHOICES.clear()  # the take-off portfolio planned afresh
            res = run_mission(truth, model, "survey", "paper", 260.0, seed=1)
            take_off = list(survey._CHOICES.values())[-1]  # (the warm-up's come before it)
            flights.append((res.path, res.summary["ces"], take_off))
    finally:
        numba.set_num_threads(threads)
    assert pools[-2:] == [1, 2]  # one thread: the plans in order; two: the portfolio's plans on two
    assert flights[0] == flights[1]
    assert len(flights[0][2].candidates) == 9  # the design alone, and 8 plans



@pytest.mark.parametrize(("cost_model", "budget"), [("energy", 8000.0), ("paper", 500.0)])
def test_the_portfolio_draws_again_only_what_can_beat_the_design(monkeypatch, cost_model, budget):
    # 64 x 64: two draws per option; options that lose to the design on the first are not drawn
    # again, and the choice is the one of drawing every option twice (here a coverage plan)
    model = fs.mrf.m1(fs.FieldGrid(64, 64))
    truth = model.sample(1, seed=2, sweeps=20)[0]
    assert D.ranking_draws(model.grid.n_plots, 16) == 2
    choices, drawn = [], []
    real_scores = survey.drawn_scores
    monkeypatch.setattr(survey, "drawn_scores", lambda m, sets, draws: drawn.append((len(sets), draws)) or real_scores(
        m, sets, draws))
    for screened in (True, False):
        if not screened:
            monkeypatch.setattr(survey, "_drawn_portfolio", lambda m, sets, shares, draws, margin: real_scores(
                m, sets, draws))
        survey._CHOICES.clear()
        D.clear_design_cache()
        run_mission(truth, model, "survey", cost_model, budget, seed=1)
        choices.append(list(survey._CHOICES.values())[-1])
    a, b = choices
    assert (a.share, a.design, a.objective, a.plots, a.expected_ces) == (b.share, b.design, b.objective, b.plots,
                                                                         b.expected_ces)
    assert a.objective is not None  # a plan that beat the design on both draws
    # the screened portfolio drew the design's row from its ranking, the 8 plans once, then again
    # those that beat the design on that draw (the unscreened run drew through its own path)
    assert drawn[0] == (1, 2) and drawn[1] == (8, 1) and all(d == 2 for _, d in drawn[2:])

def test_thinned_candidates(big):
    small = fs.mrf.m1(fs.FieldGrid(17, 25))
    assert thinned_candidates(small.posterior(), energy_cost_model(), 60_000.0, 0, 0) is None
    post = big.posterior()
    cm = energy_cost_model()
    launch = (big.grid.rows - 1) * big.grid.cols
    keep = [5, 6, 7]
    cand = thinned_candidates(post, cm, 30_000.0, launch, launch, keep=keep, target=500)
    assert big.grid.n_plots > LARGE_FIELD_PLOTS and cand is not None
    assert set(keep) <= set(cand.tolist()) and np.all(np.diff(cand) > 0)
    reach = cm.budget_per_observation + 2 * cm.budget_per_m * big.grid.distance_m(launch, cand, cm.metric)
    lattice = np.setdiff1d(cand, keep)
    assert np.all(reach[np.isin(cand, lattice)] <= 30_000.0 + 1e-9)
    assert 100 < lattice.size <= 700


def test_large_field_plans_fit(big):
    post = big.posterior()
    grid = big.grid
    launch = (grid.rows - 1) * grid.cols
    for cm, budget in ((energy_cost_model(), 25_000.0), (paper_cost_model(), 300.0)):
        cand = thinned_candidates(post, cm, budget, launch, launch)
        values = CoverageValues.from_posterior(post, (4, 4), cand)
        for objective in ("coverage", "sectors"):
            plan = plan_coverage(values, grid, cm, budget=budget, start=launch, launch=launch, slots=400,
                                 objective=objective)
            assert len(plan.plots) > 5 and len(set(plan.plots)) == len(plan.plots)
            assert plan.budget_used == pytest.approx(route_budget(grid, cm, launch, plan.plots, launch))
            assert plan.budget_used <= budget + 1e-6


def test_best_design_on_a_large_field(big):
    launch = (big.grid.rows - 1) * big.grid.cols
    chosen = D.best_design(big, energy_cost_model(), 20_000.0, launch, launch, 7200)
    assert chosen.photos > 0 and chosen.budget_used <= 20_000.0 + 1e-6
    assert 0 < chosen.expected_ces < 1 and np.isnan(chosen.realised_ces)


@pytest.mark.parametrize("cost_model, budget", [("energy", 25_000.0), ("paper", 400.0)])
def test_survey_mission_on_a_large_field(big, cost_model, budget):
    truth = big.sample(1, seed=3, sweeps=30)[0]
    res = run_mission(truth, big, "survey", cost_model, budget, seed=1)
    cm = fs.costs.get_cost_model(cost_model)
    grid = big.grid
    assert res.summary["observations"] > 5
    assert cm.budget_use(res.summary["distance_m"], res.summary["observations"]) <= budget + 1e-6
    for row in res.trace:
        back = cm.budget_per_m * grid.distance_m(row["plot"], res.launch, cm.metric) if cm.return_to_launch else 0.0
        assert row["budget_left"] >= back - 1e-6
    assert len(set(res.path)) == len(res.path)
    decided = res.summary["decided"]
    assert 0 < decided["expected_ces"] < 1 and 0.0 <= decided["design_share"] <= 1.0


LARGE_FLIGHTS = """
model = fs.mrf.m2(fs.FieldGrid(55, 50))
truth = model.sample(1, seed=1, sweeps=20)[0]
for cost_model, budget in (("paper", 150.0), ("energy", 12000.0)):
    Mission("survey", {}, cost_model, budget, seed=2).fly(model, truth)
Mission("survey", {}, "energy", 12000.0, seed=2).fly(model, truth, sensor=NoisySensor.symmetric(truth, 4, 0.1, seed=3))
"""


def test_a_large_field_compiles_nothing_after_the_warm_up():
    new = compiled_after_warm_up(LARGE_FLIGHTS)
    assert new == {}, f"compiled during a large-field mission, not by compile_kernels: {new}"
