"""Systematic designs fitted to the whole budget (strategies/designs.py)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fieldscout as fs
from fieldscout.costs import energy_cost_model, paper_cost_model
from fieldscout.errors import InputError
from fieldscout.mission import default_launch, run_mission
from fieldscout.strategies import StrategyBase
from fieldscout.strategies import designs as D


class FixedPlan(StrategyBase):
    """A strategy that flies one given list of plots."""

    name = "fixed"

    def __init__(self, plots):
        self.plots = list(plots)

    def start(self, view):
        self._done = False

    def next_plots(self, view):
        if self._done:
            return []
        self._done = True
        return self.plots


def by_name(designs):
    return {d.name: d for d in designs}


def replay(grid, cm, budget, start, launch, plots):
    """Mission accounting, leg by leg with scalar calls: (distance, remaining, every step fitted)."""
    pos, dist, ok = start, 0.0, True
    for n, p in enumerate(plots):
        leg = float(grid.distance_m(pos, p, cm.metric))
        need = cm.budget_per_m * leg + cm.budget_per_observation
        if cm.return_to_launch:
            need += cm.budget_per_m * float(grid.distance_m(p, launch, cm.metric))
        ok &= need <= budget - cm.budget_use(dist, n) + 1e-9
        pos, dist = p, dist + leg
    return pos, dist, ok


# ------------------------------------------------------------------------------- catalogue
def test_catalogue_on_a_small_grid():
    g = fs.FieldGrid(3, 4)
    cat = D.candidate_designs(g)
    names = by_name(cat)
    assert len(names) == len(cat)  # names are unique
    assert list(names)[:2] == ["checkerboard", "rows"]
    assert names["checkerboard"].plots.tolist() == [0, 2, 5, 7, 8, 10]
    # every plot of every other row, rows centred; all plots; one centred column
    assert sorted(names["rows-1-step1"].plots.tolist()) == [4, 5, 6, 7]
    assert sorted(names["rows-3-step1"].plots.tolist()) == list(range(12))
    assert sorted(names["columns-1-step1"].plots.tolist()) == [2, 6, 10]
    # staggered: every other line shifted by half a step
    assert names["columns-4-step2-staggered"].plots.tolist() == [0, 8, 5, 2, 10, 7]
    for d in cat:
        assert len(set(d.plots.tolist())) == d.n_photos and d.plots.min() >= 0 and d.plots.max() < g.n_plots
        assert d.line_starts[-1] == d.n_photos
    # every (orientation, lines, step, stagger) present unless it duplicates an earlier design
    assert {d.orientation for d in cat} == {"rows", "columns"}
    assert {d.step for d in cat if d.name not in D.TODAY_LATTICES} == {1, 2, 3, 4}


def test_catalogue_holds_todays_lattices_and_respects_the_mask():
    from fieldscout.strategies.systematic import LATTICES, lattice_plots

    g = fs.FieldGrid(17, 25)
    names = by_name(D.candidate_designs(g))
    assert set(D.TODAY_LATTICES) == set(LATTICES)
    for name in LATTICES:
        assert sorted(names[name].plots.tolist()) == sorted(lattice_plots(17, 25, name))
    mask = np.ones(g.n_plots, bool)
    mask[: 5 * 25] = False  # the top five rows lie outside the field
    for d in D.candidate_designs(g, mask):
        assert mask[d.plots].all()


def test_flight_order_is_serpentine_from_the_start_side():
    g = fs.FieldGrid(4, 5)
    d = by_name(D.candidate_designs(g))["columns-5-step1"]
    order = D.flight_order(d, g, start=g.index(3, 0)).tolist()
    assert order[:8] == [15, 10, 5, 0, 1, 6, 11, 16]  # up the first column, down the second
    back = D.flight_order(d, g, start=g.index(3, 0), order="out-and-back").tolist()
    assert back[:8] == [15, 10, 5, 0, 2, 7, 12, 17]  # column 0 up, column 2 down ...
    # ... and column 1 on the way back, next to the start (at its far end: 5 lines, an odd count)
    assert back[-8:] == [3, 8, 13, 18, 16, 11, 6, 1]



@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(1, 30), st.integers(1, 30), st.sampled_from([1.0, 3.0]), st.integers(0, 2), st.integers(0, 10**6),
       st.sampled_from(["manhattan", "euclidean"]))
def test_catalogue_orders_are_each_designs_flight_order(rows, cols, size, holes, seed, metric):
    # the compiled pass over the whole catalogue gives flight_order's plots, design by design
    grid = fs.FieldGrid(rows, cols, size)
    rng = np.random.default_rng(seed)
    mask = rng.random(grid.n_plots) >= 0.3 * holes
    mask[int(rng.integers(grid.n_plots))] = True
    start = int(rng.choice(np.flatnonzero(mask)))
    D.clear_design_cache()
    designs, flat, starts, _ = D._catalogue_orders(grid, mask, start, metric)
    assert starts.size == len(designs) * len(D.ORDERS) + 1
    for i, (d, o) in enumerate((d, o) for d in designs for o in D.ORDERS):
        np.testing.assert_array_equal(flat[starts[i]:starts[i + 1]], D.flight_order(d, grid, start, o, metric))


def _fly_by_the_rule(seq, grid, cm, budget, start, launch, max_obs, fill):
    """The mission's rule, plot after plot, without the compiled flight's shortcuts."""
    table = grid.offset_distances_m(cm.metric)

    def d(a, b):
        return table[abs(a // grid.cols - b // grid.cols), abs(a % grid.cols - b % grid.cols)]

    per_m, per_photo = cm.budget_per_m, cm.budget_per_observation
    taken, order, pos, dist = set(), [], start, 0.0
    while len(order) < max_obs:
        added = 0
        for p in seq:
            if len(order) >= max_obs:
                break
            if p in taken:
                continue
            remaining = budget - (per_m * dist + per_photo * len(order))
            need = per_m * d(pos, p) + per_photo
            if cm.return_to_launch:
                need = need + per_m * d(p, launch)
            if need <= remaining + 1e-9:
                taken.add(p)
                order.append(p)
                dist, pos = dist + d(pos, p), p
                added += 1
        if not fill or added == 0:
            break
    return order, dist


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 10**6), st.booleans(),
       st.sampled_from(["paper", "paper-home", "energy"]))
def test_the_compiled_flight_is_the_missions_rule(rows, cols, seed, fill, cost):
    # its shortcuts (unreachable plots, the floor, runs of plots too far to fit) change nothing
    grid = fs.FieldGrid(rows, cols, 3.0)
    cm = {"paper": paper_cost_model(), "paper-home": paper_cost_model(return_to_launch=True),
          "energy": energy_cost_model()}[cost]
    rng = np.random.default_rng(seed)
    seqs = [rng.permutation(grid.n_plots)[: int(rng.integers(0, grid.n_plots + 1))] for _ in range(3)]
    seqs.append(np.sort(rng.choice(grid.n_plots, min(grid.n_plots, 70), replace=False)))  # runs that cluster
    flat = np.concatenate(seqs).astype(np.int64)
    starts = np.concatenate(([0], np.cumsum([q.size for q in seqs]))).astype(np.int64)
    start, launch = int(rng.integers(grid.n_plots)), int(rng.integers(grid.n_plots))
    scale = (rows + cols) * 3.0 * (1 if cm.name == "paper" else 40)
    budget = float(rng.uniform(0, 4) * scale)
    max_obs = int(rng.integers(0, grid.n_plots + 1))
    flights = D._fly_many(flat, starts, grid, cm, budget, start, launch, max_obs, fill=fill)
    for q, f in zip(seqs, flights, strict=True):
        order, dist = _fly_by_the_rule(q.tolist(), grid, cm, budget, start, launch, max_obs, fill)
        assert f.plots.tolist() == order
        assert f.metres == dist

# --------------------------------------------------------------------------- fit_to_budget
@st.composite
def missions(draw):
    rows, cols = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    grid = fs.FieldGrid(rows, cols, draw(st.sampled_from([1.0, 3.0])))
    mask = np.array(draw(st.lists(st.booleans(), min_size=grid.n_plots, max_size=grid.n_plots)))
    if draw(st.booleans()) or not mask.any():
        mask[:] = True
    inside = np.flatnonzero(mask)
    start = int(draw(st.sampled_from(inside.tolist())))
    launch = start if draw(st.booleans()) else int(draw(st.sampled_from(inside.tolist())))
    cm = draw(st.sampled_from([paper_cost_model(), paper_cost_model(return_to_launch=True), energy_cost_model()]))
    scale = 30 * grid.plot_size_m * (1 if cm.name == "paper" else 120)
    budget = draw(st.floats(0, scale * grid.n_plots ** 0.5, allow_nan=False))
    max_obs = draw(st.integers(0, grid.n_plots))
    designs = D.candidate_designs(grid, mask)
    design = designs[draw(st.integers(0, len(designs) - 1))]
    order = draw(st.sampled_from(["auto", "serpentine", "out-and-back"]))
    return grid, mask, start, launch, cm, budget, max_obs, design, order


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(missions())
def test_fit_to_budget_fits_uses_the_budget_and_respects_limit_and_mask(case):
    grid, mask, start, launch, cm, budget, max_obs, design, order = case
    plots = D.fit_to_budget(design, cm, budget, start, launch, max_obs, grid, order=order)
    assert len(plots) == len(set(plots)) <= max_obs
    assert set(plots) <= set(design.plots.tolist())
    assert all(mask[p] for p in plots)
    pos, dist, every_step = replay(grid, cm, budget, start, launch, plots)
    assert every_step
    back = float(grid.distance_m(pos, launch, cm.metric)) if cm.return_to_launch and plots else 0.0
    assert cm.budget_use(dist + back, len(plots)) <= budget + 1e-9
    if len(plots) < max_obs:  # not one more plot of the design would fit
        for q in set(design.plots.tolist()) - set(plots):
            *_, fits = replay(grid, cm, budget, start, launch, [*plots, q])
            assert not fits, f"plot {q} would still fit after {plots}"


@pytest.mark.parametrize("cm", [paper_cost_model(), energy_cost_model()], ids=["paper", "energy"])
def test_a_mission_flies_exactly_the_fitted_plots(cm):
    g = fs.FieldGrid(9, 11)
    model = fs.mrf.m2(g)
    truth = model.sample(1, seed=5)[0]
    launch = default_launch(*g.shape)
    budget = 250.0 if cm.name == "paper" else 20_000.0
    max_obs = g.n_plots // 2
    for name in ("rows", "rows-4-step1", "columns-4-step2-staggered", "grid-3"):
        design = by_name(D.candidate_designs(g))[name]
        plots = D.fit_to_budget(design, cm, budget, launch, launch, max_obs, g)
        result = run_mission(truth, model, FixedPlan(plots), cm, budget)
        assert result.path == plots
        assert result.summary["stop_reason"] != "the strategy has nothing left worth observing" \
            or len(plots) == design.n_photos


def test_fit_to_budget_checks_its_inputs():
    g = fs.FieldGrid(3, 3)
    d = D.candidate_designs(g)[0]
    with pytest.raises(InputError):
        D.fit_to_budget(d, paper_cost_model(), -1.0, 0, 0, 4, g)
    with pytest.raises(InputError):
        D.fit_to_budget(d, paper_cost_model(), 10.0, 99, 0, 4, g)
    with pytest.raises(InputError):
        D.fit_to_budget(d, paper_cost_model(), 10.0, 0, 0, 4, g, order="spiral")
    assert D.fit_to_budget(d, paper_cost_model(), 10.0, 0, 0, 0, g) == []


# ------------------------------------------------------------------------------ best_design
def test_densest_whole_is_todays_lattice():
    g = fs.FieldGrid(17, 25)
    model = fs.mrf.m1(g)
    truth = model.sample(1, seed=3)[0]
    launch = default_launch(*g.shape)
    for cm, budget in ((paper_cost_model(), 600.0), (paper_cost_model(), 4500.0), (energy_cost_model(), 20_000.0)):
        name, plots = D.densest_whole(model, cm, budget, launch, launch, 212)
        strategy = fs.strategies.Lattice(rule="densest-whole")
        result = run_mission(truth, model, strategy, cm, budget)
        assert (name, plots) == (strategy.design_, result.path)


def test_best_design_is_deterministic_and_cached():
    g = fs.FieldGrid(6, 8)
    model = fs.mrf.m1(g)
    cm, launch = energy_cost_model(), default_launch(*g.shape)
    D.clear_design_cache()
    first = D.best_design(model, cm, 15_000.0, launch, launch, 24, samples=4, seed=1)
    assert D.design_cache_info() == {"hits": 0, "misses": 1, "size": 1}
    assert D.best_design(model, cm, 15_000.0, launch, launch, 24, samples=4, seed=1) is first
    same_model = fs.mrf.m1(fs.FieldGrid(6, 8))  # an equal model, another object: same key
    assert D.best_design(same_model, cm, 15_000.0, launch, launch, 24, samples=4, seed=1) is first
    assert D.design_cache_info()["hits"] == 2
    D.clear_design_cache()
    again = D.best_design(model, cm, 15_000.0, launch, launch, 24, samples=4, seed=1)
    assert again == first and again is not first
    assert first.photos > 0 and first.budget_used <= 15_000.0 + 1e-9
    assert first.plots == tuple(D.fit_to_budget(
        next(d for d in D.candidate_designs(g) if d.name == first.name), cm, 15_000.0, launch, launch, 24, g,
        order=first.order))
    with pytest.raises(InputError):
        D.best_design(model, cm, 15_000.0, launch, launch, 24, rule="densest")


def test_best_design_respects_the_mask():
    g = fs.FieldGrid(8, 8)
    mask = np.ones(g.n_plots, bool)
    mask[[0, 1, 8, 9, 62, 63]] = False
    model = fs.mrf.m2(g, mask=mask)
    launch = default_launch(*g.shape)
    chosen = D.best_design(model, paper_cost_model(), 120.0, launch, launch, 29, samples=4)
    assert chosen.plots and all(mask[p] for p in chosen.plots) and chosen.photos <= 29


def test_at_600_m_the_best_design_beats_todays_rule():
    """The issue's case: 17 x 25, M1, paper cost model, 600 m, launch bottom-left."""
    g = fs.FieldGrid(17, 25)
    model = fs.mrf.m1(g)
    launch = default_launch(*g.shape)
    best = D.best_design(model, paper_cost_model(), 600.0, launch, launch, 212)
    today = D.best_design(model, paper_cost_model(), 600.0, launch, launch, 212, rule="densest-whole")
    assert today.photos == 51 and today.budget_used == 480.0
    assert best.photos >= 3 * today.photos
    assert best.budget_used > 590.0
    assert best.expected_ces > today.expected_ces + 0.1
    assert best.expected_ces > 0.7


def test_design_scores_expected_and_realised_ces():
    g = fs.FieldGrid(5, 6)
    model = fs.mrf.m1(g)
    truths = model.sample(6, seed=2)
    expected, realised = D.design_scores(model, range(g.n_plots), truths)
    assert np.allclose(expected, 1.0) and np.allclose(realised, 1.0)  # everything seen
    plots = by_name(D.candidate_designs(g))["checkerboard"].plots
    expected, realised = D.design_scores(model, plots, truths)
    assert np.allclose(realised, D.design_ces(model, plots, truths))
    assert np.all((expected > 0.5) & (expected <= 1.0))
    assert abs(expected.mean() - realised.mean()) < 0.1
