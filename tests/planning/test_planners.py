import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fieldscout as fs
from fieldscout.errors import InfeasiblePlanError
from fieldscout.planning import NavigationTask, plan, siw_available
from fieldscout.planning.exact import cpsat_plan

needs_siw = pytest.mark.skipif(not siw_available(), reason="SIW needs the optional extra fieldscout[lapkt]")


def random_task(rows, cols, n, seed, **kwargs):
    grid = fs.FieldGrid(rows, cols)
    rng = np.random.default_rng(seed)
    plots = rng.choice(grid.n_plots, size=n + 1, replace=False)
    return NavigationTask(grid=grid, start=int(plots[0]), goals=plots[1:].tolist(), **kwargs)


def test_known_optimal_tour_on_a_line():
    grid = fs.FieldGrid(1, 10)
    task = NavigationTask(grid=grid, start=0, goals=[9, 3, 6])
    p = plan(task)
    assert p.observations == (3, 6, 9) and p.length_m == 27.0
    back = plan(NavigationTask(grid=grid, start=0, goals=[9, 3, 6], return_to=0))
    assert back.length_m == 54.0 and back.waypoints[-1] == 0


def test_start_equals_goal_and_no_goals():
    grid = fs.FieldGrid(3, 3)
    p = plan(NavigationTask(grid=grid, start=4, goals=[4]))
    assert p.observations == (4,) and p.length_m == 0.0
    empty = plan(NavigationTask(grid=grid, start=4, goals=[]))
    assert empty.is_empty and empty.length_m == 0.0


def test_one_observation_covers_two_goals_under_neighbour_coverage():
    grid = fs.FieldGrid(3, 5)
    task = NavigationTask(grid=grid, start=0, goals=[grid.index(1, 1), grid.index(1, 3)], coverage="neighbours")
    p = plan(task)
    p.check(task)
    assert p.observations == (grid.index(1, 2),)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize(("coverage", "size"), [("self", (8, 9, 9)), ("neighbours", (6, 7, 6)),
                                                ("neighbours", (7, 7, 7))])
def test_route_matches_cpsat_on_small_instances(seed, coverage, size):
    """CP-SAT proves the optimum of these in ~1-9 s; the route planner must match it."""
    task = random_task(*size, seed, coverage=coverage)
    ours = plan(task)
    oracle = cpsat_plan(task, time_limit_s=60)
    ours.check(task)
    oracle.check(task)
    assert oracle.info["optimal"]
    assert ours.cost <= oracle.cost * 1.01 + 1e-9


def test_return_leg_to_a_different_launch():
    task = random_task(10, 10, 8, 3, return_to=0)
    p = plan(task)
    p.check(task)
    oracle = cpsat_plan(task, time_limit_s=20)
    assert oracle.info["optimal"] and p.cost <= oracle.cost * 1.01 + 1e-9


def test_budget_drops_the_least_valuable_goals():
    grid = fs.FieldGrid(1, 20)
    # goal 19 is far and worth little; goal 2 is close and worth much
    task = NavigationTask(grid=grid, start=0, goals=[2, 19, 5], values=[5.0, 0.1, 1.0], budget=20.0)
    p = plan(task)
    p.check(task)
    assert p.dropped_goals == (19,) and set(p.observations) == {2, 5}


def test_no_goal_fits_gives_the_empty_plan_and_a_hopeless_return_raises():
    grid = fs.FieldGrid(1, 20)
    p = plan(NavigationTask(grid=grid, start=0, goals=[19], budget=10.0))
    assert p.is_empty and p.dropped_goals == (19,)
    with pytest.raises(InfeasiblePlanError, match="return leg"):
        plan(NavigationTask(grid=grid, start=19, goals=[10], budget=10.0, return_to=0))


def test_energy_budget_counts_observations():
    grid = fs.FieldGrid(1, 10)
    task = NavigationTask(grid=grid, start=0, goals=[1, 2, 3], budget_per_m=29.0,
                          budget_per_observation=700.0, budget=2 * 700 + 29 * 6.0 + 1)
    p = plan(task)
    p.check(task)
    assert len(p.observations) == 2


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.integers(1, 9), cols=st.integers(1, 9), data=st.data())
def test_every_plan_is_feasible(rows, cols, data):
    grid = fs.FieldGrid(rows, cols)
    n = grid.n_plots
    start = data.draw(st.integers(0, n - 1))
    goals = data.draw(st.lists(st.integers(0, n - 1), unique=True, max_size=min(n, 12)))
    coverage = data.draw(st.sampled_from(["self", "neighbours"]))
    metric = data.draw(st.sampled_from(["manhattan", "euclidean"]))
    ret = data.draw(st.one_of(st.none(), st.integers(0, n - 1)))
    budget = data.draw(st.one_of(st.just(float("inf")), st.floats(0, 200)))
    values = data.draw(st.lists(st.floats(0.01, 10), min_size=len(goals), max_size=len(goals)))
    task = NavigationTask(grid=grid, start=start, goals=goals, values=values, coverage=coverage,
                          metric=metric, return_to=ret, budget=budget)
    try:
        p = plan(task)
    except InfeasiblePlanError:
        assert task.budget_use(task.route_length_m([]), 0) > budget
        return
    p.check(task)
    assert p.budget_used <= budget + 1e-6
    assert set(p.covered_goals) | set(p.dropped_goals) == set(goals)
    assert task.covered_by(p.observations) >= set(p.covered_goals)
    if budget == float("inf"):
        assert p.dropped_goals == ()


@needs_siw
@pytest.mark.parametrize("coverage", ["self", "neighbours"])
def test_siw_plans_are_valid(coverage):
    task = random_task(10, 12, 10, 1, coverage=coverage)
    p = plan(task, "siw")
    p.check(task)
    assert p.planner == "siw" and p.dropped_goals == ()
    assert p.cost >= plan(task).cost - 1e-9


@needs_siw
def test_siw_respects_the_budget_by_cutting():
    task = random_task(10, 12, 10, 2, budget=60.0, return_to=None)
    p = plan(task, "siw")
    p.check(task)
    assert p.budget_used <= 60.0 and p.dropped_goals


def test_unknown_planner():
    with pytest.raises(ValueError, match="unknown planner"):
        plan(random_task(3, 3, 2, 0), "magic")


@pytest.mark.parametrize("coverage", ["self", "neighbours"])
def test_planning_is_deterministic(coverage):
    """Missions replay their decisions on resume: the default planner must not vary."""
    task = random_task(17, 25, 21, 7, coverage=coverage)
    first = plan(task)
    assert all(plan(task).observations == first.observations for _ in range(3))


@pytest.mark.parametrize("seed", range(5))
def test_paper_size_neighbour_plans_are_valid(seed):
    """Regression: two sites placed on one plot once made a plan observe a plot twice."""
    task = random_task(17, 25, 21, seed, coverage="neighbours")
    p = plan(task)
    p.check(task)
    assert len(set(p.observations)) == len(p.observations)
