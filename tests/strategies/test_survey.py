"""The survey strategy and its coverage objective: budgets kept, plans sound, missions reproducible."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fieldscout as fs
from fieldscout.costs import energy_cost_model, paper_cost_model
from fieldscout.mission import read_journal, run_mission
from fieldscout.mrf.clamped import photo_value_windows
from fieldscout.quality import influence_extent
from fieldscout.strategies.coverage import (
    CoverageValues,
    _committed_that_fit,
    _stop_distances,
    plan_coverage,
    route_budget,
)
from fieldscout.strategies.survey import PHOTO_VALUE_TOL, photo_value_window


@pytest.fixture(scope="module")
def field():
    model = fs.mrf.m1(fs.FieldGrid(9, 12))
    return model, model.sample(1, seed=8)[0]


def _full_grid_photo_value(post, pv, i):
    """The window cells of candidate ``i`` that lie on the grid, their plots, and the expected
    max-marginal of every plot after photographing ``i``, by full-grid BP for each outcome."""
    g = post.grid
    dr, dc = pv.offsets()
    p = post.marginals[i]
    full = sum(p[y] * post.observe({i: y}).max_marginals() for y in range(post.model.n_classes) if p[y] > 0)
    r, c = divmod(i, g.cols)
    on = (r + dr >= 0) & (r + dr < g.rows) & (c + dc >= 0) & (c + dc < g.cols)
    return on, ((r + dr) * g.cols + (c + dc))[on], full


def test_photo_values_match_full_grid_inference(field):
    model, truth = field
    obs = {5: int(truth.ravel()[5]), 60: int(truth.ravel()[60])}
    post = model.posterior(obs)
    cand = np.array([0, 30, 61, 107])
    pv = photo_value_windows(post, cand, (4, 4), bp_margin=2)
    for t, i in enumerate(cand):
        on, j, full = _full_grid_photo_value(post, pv, int(i))
        assert np.max(np.abs(pv.expected[t][on] - full[j])) < 3e-3
        assert pv.expected[t][4, 4] == pytest.approx(1.0)  # the photographed plot is then known
        assert np.all(np.isnan(pv.expected[t][~on]))
        np.testing.assert_allclose(pv.now[t][on], post.max_marginals()[j], atol=1e-9)


@pytest.mark.parametrize("name", ["m1", "m2"])
def test_the_survey_photo_values_stay_close_to_full_grid_inference(name):
    """The survey's smaller windows (0.75 of the influence extent; M2's 4 x 8 half-widths give
    3 x 6) and looser BP (3e-3) keep every a(i, j) they record within 0.01 of the full-grid
    answer."""
    model = fs.mrf.MODELS[name](fs.FieldGrid(13, 21))
    truth = model.sample(1, seed=4)[0].ravel()
    obs = {p: int(truth[p]) for p in (14, 100, 150, 230)}
    post = model.posterior(obs)
    half = photo_value_window(model)
    full_half = influence_extent(model)
    assert all(0 < h <= f for h, f in zip(half, full_half, strict=True))
    if name == "m2":
        assert half == (3, 6)
    cand = np.array([0, 52, 136, 170, 272])
    pv = photo_value_windows(post, cand, half, bp_margin=0, tol=PHOTO_VALUE_TOL)
    worst = 0.0
    for t, i in enumerate(cand):
        on, j, full = _full_grid_photo_value(post, pv, int(i))
        worst = max(worst, float(np.max(np.abs(pv.expected[t][on] - full[j]))))
    assert worst < 0.01


def test_a_noisy_camera_tells_less(field):
    model, _ = field
    post = model.posterior()
    conf = fs.mission.symmetric_confusion(4, 0.3)
    exact = photo_value_windows(post, [50], (3, 3))
    noisy = photo_value_windows(post, [50], (3, 3), outcome_likelihoods=conf.T)
    assert noisy.expected[0][3, 3] < exact.expected[0][3, 3] == pytest.approx(1.0)
    assert np.nansum(noisy.expected) < np.nansum(exact.expected)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.integers(3, 8), cols=st.integers(3, 9), energy=st.booleans(), budget_frac=st.floats(0.0, 1.0),
       start_seed=st.integers(0, 10_000), slots=st.integers(0, 30), objective=st.sampled_from(["coverage", "sectors"]),
       n_committed=st.integers(0, 5))
def test_coverage_plans_fit_the_budget_and_the_photo_limit(rows, cols, energy, budget_frac, start_seed, slots,
                                                           objective, n_committed):
    grid = fs.FieldGrid(rows, cols)
    model = fs.mrf.m1(grid)
    rng = np.random.default_rng(start_seed)
    start, launch = (int(x) for x in rng.integers(0, grid.n_plots, 2))
    cm = energy_cost_model() if energy else paper_cost_model()
    scale = 20_000.0 if energy else 150.0
    budget = budget_frac * scale + route_budget(grid, cm, start, [], launch)
    values = CoverageValues.from_posterior(model.posterior(), (2, 2))
    committed = [int(p) for p in rng.permutation(grid.n_plots)[:n_committed]]
    plan = plan_coverage(values, grid, cm, budget=budget, start=start, launch=launch, slots=slots,
                         objective=objective, committed=committed)
    assert len(plan.plots) <= slots and len(set(plan.plots)) == len(plan.plots)
    assert plan.budget_used == pytest.approx(route_budget(grid, cm, start, plan.plots, launch))
    assert plan.budget_used <= budget + 1e-6
    again = plan_coverage(values, grid, cm, budget=budget, start=start, launch=launch, slots=slots,
                          objective=objective, committed=committed)
    assert again == plan


def _committed_that_fit_one_route_at_a_time(grid, cm, start, plots, launch, slots, budget):
    """The rule `plan_coverage` keeps the committed photos by, one route_budget per photo."""
    keep = []
    for p in plots:
        if len(keep) >= slots:
            break
        if route_budget(grid, cm, start, [*keep, p], launch) <= budget + 1e-9:
            keep.append(p)
    return keep


@settings(max_examples=150, deadline=None)
@given(rows=st.integers(1, 12), cols=st.integers(1, 12), length=st.sampled_from([None, 2.5, 15.0]),
       cost=st.sampled_from(["paper", "energy", "energy-no-reserve"]), seed=st.integers(0, 10_000),
       budget_frac=st.floats(0.0, 1.2), on_a_prefix=st.booleans(), slots=st.integers(0, 40))
def test_the_committed_photos_kept_are_those_their_routes_fit(rows, cols, length, cost, seed, budget_frac,
                                                               on_a_prefix, slots):
    grid = fs.FieldGrid(rows, cols, 2.0, plot_length_m=length) if length else fs.FieldGrid(rows, cols, 2.0)
    cm = paper_cost_model() if cost == "paper" else energy_cost_model()
    if cost == "energy-no-reserve":
        cm = cm.with_return_reserve(False)
    rng = np.random.default_rng(seed)
    start, launch = (int(x) for x in rng.integers(0, grid.n_plots, 2))
    plots = [int(p) for p in rng.permutation(grid.n_plots)[: rng.integers(0, grid.n_plots + 1)]]
    budget = budget_frac * route_budget(grid, cm, start, plots, launch)
    if on_a_prefix:  # exactly a prefix's budget: the boundary, where sums in another order differ
        budget = route_budget(grid, cm, start, plots[: int(rng.integers(0, len(plots) + 1))], launch)
    assert (_committed_that_fit(grid, cm, start, plots, launch, slots, budget)
            == _committed_that_fit_one_route_at_a_time(grid, cm, start, plots, launch, slots, budget))


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 15), cols=st.integers(1, 15), length=st.sampled_from([None, 1.8, 15.0]),
       metric=st.sampled_from(["manhattan", "euclidean"]), seed=st.integers(0, 10_000))
def test_the_route_distances_are_the_grids_to_the_bit(rows, cols, length, metric, seed):
    grid = fs.FieldGrid(rows, cols, 3.0, plot_length_m=length) if length else fs.FieldGrid(rows, cols, 3.0)
    stops = np.random.default_rng(seed).integers(0, grid.n_plots, 30)
    np.testing.assert_array_equal(_stop_distances(grid, stops, metric),
                                  grid.distance_m(stops[:, None], stops[None, :], metric))


def _energy_plan(model, **options):
    """A 15 kJ coverage plan from plot 0 on the prior's values."""
    values = CoverageValues.from_posterior(model.posterior(), influence_extent(model))
    return plan_coverage(values, model.grid, energy_cost_model(), budget=15_000.0, start=0, launch=0, slots=50,
                         **options)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_a_photos_gain_is_its_plots_values_after_minus_before(seed, sectors):
    # the plans' gain computes each plot's value in place: the same floats as _plot_value of
    # the informants before and after the photo, summed in the same order
    from fieldscout.strategies import coverage as C

    rng = np.random.default_rng(seed)
    n, q = 12, 9
    plots = rng.integers(0, n, (1, q))
    side = rng.integers(0, 5, (1, q))
    value = np.where(rng.random((1, q)) < 0.15, 1.0, rng.random((1, q)))
    valid = rng.random((1, q)) < 0.9
    now = np.where(rng.random(n) < 0.1, 1.0, rng.random(n))
    best = np.where(rng.random((n, 5)) < 0.5, 0.0, rng.random((n, 5)))
    best[rng.random(n) < 0.1, 4] = 1.0  # plots seen themselves
    weight = rng.random(n) * 2
    expected = 0.0
    for k in range(q):
        j, sd, a = plots[0, k], side[0, k], value[0, k]
        if not valid[0, k] or a <= best[j, sd]:
            continue
        before = C._plot_value(now[j], best[j].copy(), sectors)
        after_best = best[j].copy()
        after_best[sd] = a
        expected += weight[j] * (C._plot_value(now[j], after_best, sectors) - before)
    assert C._gain(0, plots, value, valid, side, now, best, sectors, weight) == expected


def test_the_plan_uses_the_budget(field):
    model, _ = field
    g = model.grid
    cm = energy_cost_model()
    plan = _energy_plan(model)
    # no further photo would fit: the cheapest addition costs at least one photo and a hop
    assert 15_000.0 - plan.budget_used < cm.budget_per_observation + 2 * cm.budget_per_m * g.plot_size_m * 2
    assert len(plan.plots) > 5


def test_edge_weights_mark_the_outer_two_plots_of_the_field():
    from fieldscout.strategies.coverage import edge_weights

    grid = fs.FieldGrid(6, 7)
    w = edge_weights(grid, weight=2.0).reshape(6, 7)
    assert (w[2:4, 2:5] == 1.0).all() and w[[0, 1, 4, 5]].min() == 2.0 and w[:, [0, 1, 5, 6]].min() == 2.0
    mask = np.ones((6, 7), dtype=bool)
    mask[:, :3] = False  # the field starts at column 3: its own edge is there
    w = edge_weights(grid, mask, weight=2.0).reshape(6, 7)
    assert (w[2:4, 3:5] == 2.0).all() and (w[:, :3] == 1.0).all()


def test_edge_weight_draws_photos_to_the_margins(field):
    from fieldscout.strategies.coverage import edge_weights

    model, _ = field
    g = model.grid
    plain = _energy_plan(model)
    # weight 1 everywhere is the unweighted objective, exactly
    assert _energy_plan(model, weights=np.ones(g.n_plots)) == plain
    edged = _energy_plan(model, weights=edge_weights(g, weight=3.0))
    on_edge = edge_weights(g, weight=3.0) > 1
    assert on_edge[list(edged.plots)].sum() > on_edge[list(plain.plots)].sum()
    with pytest.raises(fs.InputError, match="weights"):
        _energy_plan(model, weights=np.ones(3))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(energy=st.booleans(), budget_frac=st.floats(0.05, 1.0), seed=st.integers(0, 1000),
       noise=st.sampled_from([0.0, 0.2]))
def test_survey_missions_never_exceed_budget_or_reserve(energy, budget_frac, seed, noise):
    grid = fs.FieldGrid(7, 9)
    model = fs.mrf.m2(grid)
    truth = model.sample(1, seed=seed)[0]
    cm = energy_cost_model() if energy else paper_cost_model()
    budget = budget_frac * (25_000.0 if energy else 200.0)
    sensor = fs.mission.NoisySensor.symmetric(truth, 4, noise, seed=seed) if noise else None
    res = run_mission(truth, model, "survey", cm, budget, seed=seed, sensor=sensor)
    launch = res.launch
    spent = cm.budget_use(res.summary["distance_m"], res.summary["observations"])
    assert spent <= budget + 1e-6
    for row in res.trace:
        back = cm.budget_per_m * grid.distance_m(row["plot"], launch, cm.metric) if cm.return_to_launch else 0.0
        assert row["budget_left"] >= back - 1e-6
    assert res.summary["observations"] <= int(0.5 * grid.n_plots)


def test_survey_is_reproducible_and_resumes_identically(field, tmp_path):
    model, truth = field
    first = run_mission(truth, model, "survey", "energy", 25_000.0, journal=tmp_path / "j.jsonl")
    again = run_mission(truth, model, "survey", "energy", 25_000.0)
    assert first.path == again.path and first.summary["replans"] == again.summary["replans"] >= 1
    contents = read_journal(tmp_path / "j.jsonl")
    cut = len(contents.observations) // 2
    part = type(contents)(contents.header, contents.observations[:cut], [p for p in contents.plans if p["step"] < cut])
    resumed = run_mission(truth, model, "survey", "energy", 25_000.0, replay=part)
    assert resumed.path == first.path and resumed.summary["energy_j"] == first.summary["energy_j"]


def test_survey_reports_its_choice(field):
    model, truth = field
    res = run_mission(truth, model, "survey", "paper", 150.0)
    decided = res.summary["decided"]
    assert set(decided) == {"design_share", "design", "objective", "expected_ces", "edge_weight"}
    assert 0.0 <= decided["design_share"] <= 1.0 and 0 < decided["expected_ces"] <= 1


def test_clear_of_design_needs_an_advantage_beyond_its_standard_error():
    from fieldscout.strategies.survey import _clear_of_design

    design = np.array([0.70, 0.72, 0.74, 0.76])
    steady = design + 0.01  # better on every field: clear at any margin
    shaky = design + np.array([0.05, -0.04, 0.05, -0.04])  # better on average, by less than its SE
    scores = np.stack([design, steady, shaky])
    assert _clear_of_design(scores, [1.0, 0.7, 0.0], 1.0) == [True, True, False]
    assert _clear_of_design(scores, [1.0, 0.7, 0.0], 0.0) == [True, True, True]
    # no design alone in the portfolio: nothing to stay with
    assert _clear_of_design(scores, [0.7, 0.5, 0.0], 1.0) == [True, True, True]


def test_survey_margin_keeps_the_design_unless_a_plan_is_clearly_better(field):
    from fieldscout.strategies import Survey

    model, truth = field
    plain = Survey(beat_design_by=0.0)
    run_mission(truth, model, plain, "energy", 25_000.0)
    strict = Survey(beat_design_by=1e6)
    run_mission(truth, model, strict, "energy", 25_000.0)
    assert strict.choice_.share == 1.0 and strict.choice_.objective is None
    # the same portfolio was scored; only the rule between them differs
    assert sorted(strict.choice_.candidates) == sorted(plain.choice_.candidates)
    assert plain.choice_.expected_ces == pytest.approx(max(c[3] for c in plain.choice_.candidates), abs=1e-6)


@pytest.mark.parametrize("budget", [15_000.0, 25_000.0])
def test_survey_never_expects_to_map_the_margins_worse_than_the_design(field, budget):
    from fieldscout.strategies import Survey
    from fieldscout.strategies.coverage import edge_mask
    from fieldscout.strategies.designs import _model_key, _sampled_fields, best_design, expected_scores

    model, truth = field
    strict, loose = Survey(), Survey(keep_edges=False)
    res = run_mission(truth, model, strict, "energy", budget)
    run_mission(truth, model, loose, "energy", budget)
    fields = _sampled_fields(model, _model_key(model), strict.samples, 0)
    edge = edge_mask(model.grid, model.mask)
    design = best_design(model, energy_cost_model(), budget, res.launch, res.launch, int(0.5 * model.grid.n_plots),
                         samples=strict.samples)
    # the chosen plan's margins are expected to be mapped no worse than the design's
    chosen = expected_scores(model, strict.choice_.plots, fields, edge, on_nonconvergence="ignore")[1].mean()
    assert chosen >= expected_scores(model, design.plots, fields, edge, on_nonconvergence="ignore")[1].mean() - 1e-9
    # the rule only removes options: the loose choice is expected at least as good overall
    assert loose.choice_.expected_ces >= strict.choice_.expected_ces - 1e-12


def test_a_learning_survey_flies_a_dense_design_whole(field):
    from fieldscout.strategies import Survey

    model, truth = field
    fixed, learning = Survey(shares=(1.0,)), Survey(shares=(1.0,))
    plain = run_mission(truth, model, fixed, "paper", 300.0)
    assert plain.summary["observations"] == model.grid.n_plots // 2  # the design reaches the photo limit
    learned = run_mission(truth, model, learning, "paper", 300.0, learn=True)
    # the design alone, whole, in both: learning changes the map, not the photos
    assert learning.choice_.share == 1.0 and learning.choice_.objective is None
    assert learned.path == plain.path and learned.summary["replans"] == 0
    # where the budget binds before the photo limit, or the portfolio prefers a plan of its
    # own, a learning mission first flies part of a design to learn the prior from
    for survey, cost_model, budget in ((Survey(shares=(1.0,)), "energy", 15_000.0), (Survey(), "paper", 300.0)):
        run_mission(truth, model, survey, cost_model, budget, learn=True)
        assert survey.choice_.share == survey.learning_share


def test_a_learning_survey_weighs_its_portfolio_only_where_a_dense_design_may_win(field, monkeypatch):
    """Where the whole budget's design stops short of the photo limit, the portfolio could not
    keep a dense design, so a learning mission's take-off skips it: the same flight as a take-off
    that weighs it first."""
    from fieldscout.strategies import Survey
    from fieldscout.strategies import survey as survey_module

    model, truth = field

    class WeighsAlways(Survey):
        def _learning_designs(self, view):
            return super()._learning_designs(view)[0], True

    weighed = []
    choose = survey_module._choose
    monkeypatch.setattr(survey_module, "_choose", lambda *a, **k: weighed.append(1) or choose(*a, **k))
    for cost_model, budget, dense in (("energy", 15_000.0, False), ("paper", 300.0, True)):
        weighed.clear()
        fast = run_mission(truth, model, Survey(), cost_model, budget, learn=True)
        assert len(weighed) == int(dense)
        always = run_mission(truth, model, WeighsAlways(), cost_model, budget, learn=True)
        assert len(weighed) == int(dense) + 1
        assert fast.path == always.path and fast.summary["ces"] == always.summary["ces"]


def test_a_learning_surveys_replans_take_the_learned_couplings_with_the_take_off_classes(field, monkeypatch):
    """The re-plans of a learning mission see the re-estimated couplings and the take-off prior's
    class potentials until ``learned_classes_after`` photos per class are in, then the learned
    model; the map takes every learned parameter."""
    from fieldscout.mission.knowledge import PriorLearner
    from fieldscout.mrf.fitting import MRFParameters
    from fieldscout.strategies import Survey
    from fieldscout.strategies import survey as survey_module

    model, truth = field
    planned_on = []
    thinned = survey_module.thinned_candidates
    monkeypatch.setattr(survey_module, "thinned_candidates", lambda post, *a, **k: planned_on.append(
        (post.model, len(post.observed))) or thinned(post, *a, **k))

    class Recording(PriorLearner):
        def __call__(self, *args, **kwargs):
            learned.append(super().__call__(*args, **kwargs))
            return learned[-1]

    for after in (float("inf"), 0.0, 3.0):
        planned_on.clear()
        learned: list = []
        res = run_mission(truth, model, Survey(learned_classes_after=after), "energy", 20_000.0,
                          learn=True, learner=Recording())
        assert planned_on and learned
        fitted = [MRFParameters.from_model(m) for m in learned]
        assert any(max(map(abs, p.log_unary)) > 0.01 for p in fitted)  # the classes were learned
        assert any(m.name != model.name for m, _ in planned_on)  # some re-plans came after a fit
        if after == 3.0:  # both kinds of re-plan after a fit in this mission (12 photos: 3 per class)
            assert min(n for m, n in planned_on if m.name != model.name) < 12 <= max(n for _, n in planned_on)
        for m, photos in planned_on:
            if m.name == model.name:  # a re-plan before the first fit: the take-off prior
                assert m.params == model.params
                continue
            if photos >= after * model.n_classes:
                assert any(m is other for other in learned)
                continue
            p = MRFParameters.from_model(m)
            assert m.name == "planning" and p.log_unary == (0.0,) * model.n_classes  # the take-off prior's (m1: equal)
            assert any((p.beta_t, p.beta_o) == (q.beta_t, q.beta_o) for q in fitted)
        assert res.summary["prior"]["name"] == "learned"


def test_bad_survey_settings():
    from fieldscout.strategies import Survey

    with pytest.raises(fs.InputError, match="objective"):
        Survey(objectives=("magic",))
    with pytest.raises(fs.InputError, match="replan_every"):
        Survey(replan_every=0)
    with pytest.raises(fs.InputError, match="share"):
        Survey(shares=(1.5,))
    with pytest.raises(fs.InputError, match="beat_design_by"):
        Survey(beat_design_by=-1.0)
    with pytest.raises(fs.InputError, match="keep_edges must be True or False"):
        Survey(keep_edges="maybe")
    with pytest.raises(fs.InputError, match="edge_weight"):
        Survey(edge_weights=(-1.0,))
    with pytest.raises(fs.InputError, match="learned_classes_after must be a number >= 0"):
        Survey(learned_classes_after=-1)


def test_updated_coverage_values_match_a_fresh_computation(field):
    model, truth = field
    before = model.posterior({3: int(truth.ravel()[3])})
    half = influence_extent(model)
    values = CoverageValues.from_posterior(before, half)
    after = before.observe({70: int(truth.ravel()[70]), 100: int(truth.ravel()[100])})
    upd = values.updated(before, after, half)
    fresh = CoverageValues.from_posterior(after, half)
    np.testing.assert_array_equal(upd.candidates, fresh.candidates)
    np.testing.assert_array_equal(upd.plots, fresh.plots)
    assert np.max(np.abs(upd.value - fresh.value)) < 0.01
    assert 70 not in upd.candidates.tolist() and 100 not in upd.candidates.tolist()


def test_coverage_values_of_no_candidates():
    """An update where no window moved asks for no fresh candidates (it crashed on drill plots)."""
    from fieldscout.strategies.coverage import CoverageValues

    post = fs.mrf.m1(fs.FieldGrid(6, 5, 1.8, plot_length_m=15.0)).posterior({0: 1})
    values = CoverageValues.from_posterior(post, (3, 1), [])
    assert values.candidates.size == 0 and values.plots.shape[0] == 0


def test_learning_survey_on_drill_plots():
    """The weed trial's geometry: 15 m x 1.8 m plots, a learned prior, the energy cost model."""
    grid = fs.FieldGrid(30, 6, 1.8, plot_length_m=15.0)
    model = fs.mrf.m1(grid)
    truth = model.sample(1, seed=4)[0]
    res = fs.run_mission(truth, model, "survey", "energy", 20_000.0, seed=1, learn=True)
    s = res.summary
    assert s["observations"] >= 10 and s["energy_j"] <= 20_000.0 + 1e-6 and s["learn"] is True
    assert len(set(res.path)) == len(res.path)
