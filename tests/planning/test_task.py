import numpy as np
import pytest

import fieldscout as fs
from fieldscout.errors import PlanCheckError
from fieldscout.planning import NavigationTask, build_plan, staircase


@pytest.fixture
def grid():
    return fs.FieldGrid(5, 6, plot_size_m=3.0)


def test_staircase_is_adjacent_steps(grid):
    path = staircase(grid, grid.index(0, 0), grid.index(2, 3))
    assert len(path) == 5 and path[-1] == grid.index(2, 3)
    assert staircase(grid, 7, 7) == []


def test_plan_derives_length_cost_and_budget(grid):
    task = NavigationTask(grid=grid, start=0, goals=[5, 29], observe_cost=1.1, return_to=0)
    p = build_plan(task, [5, 29], "manual")
    # 0 -> 5: 5 moves; 5 -> 29 (row 4, col 5): 4 moves; 29 -> 0: 9 moves; 3 m each
    assert p.length_m == 3.0 * 18 and p.return_leg_m == 27.0
    assert p.cost == pytest.approx(18 + 2 * 1.1)
    assert p.budget_used == p.length_m
    assert p.waypoints[0] == 0 and p.waypoints[-1] == 0
    p.check(task)


def test_neighbour_coverage(grid):
    task = NavigationTask(grid=grid, start=0, goals=[7, 9], coverage="neighbours")
    assert task.covered_by([8]) == {7, 9}
    p = build_plan(task, [8], "manual")
    assert p.covered_goals == (7, 9) and p.dropped_goals == ()
    p.check(task)
    own = NavigationTask(grid=grid, start=0, goals=[7, 9], coverage="self")
    with pytest.raises(PlanCheckError, match="neither covered nor dropped"):
        type(p)(**{**p.__dict__, "dropped_goals": ()}).check(own)


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [("length_m", 1.0, "length_m"), ("cost", 0.5, "cost"), ("budget_used", 0.0, "budget_used"),
     ("waypoints", (0, 2), "waypoints"), ("start", 1, "starts at")],
)
def test_check_names_the_violation(grid, field, value, needle):
    task = NavigationTask(grid=grid, start=0, goals=[2])
    good = build_plan(task, [2], "manual")
    bad = type(good)(**{**good.__dict__, field: value})
    with pytest.raises(PlanCheckError, match=needle):
        bad.check(task)


def test_check_enforces_the_budget(grid):
    task = NavigationTask(grid=grid, start=0, goals=[29], budget=10.0)
    with pytest.raises(PlanCheckError, match="budget"):
        build_plan(task, [29], "manual").check(task)


def test_euclidean_metric(grid):
    task = NavigationTask(grid=grid, start=0, goals=[grid.index(3, 4)], metric="euclidean")
    p = build_plan(task, task.goals, "manual")
    assert p.length_m == pytest.approx(3.0 * 5.0)
    assert p.waypoints == (0, grid.index(3, 4))
    p.check(task)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"goals": [99]}, "outside"), ({"goals": [1, 1]}, "more than once"), ({"start": -1}, "start"),
     ({"observe_cost": -1.0}, "observe_cost"), ({"budget": -5.0}, "budget"),
     ({"cost_per_m": -0.1}, "cost_per_m"), ({"coverage": "all"}, "coverage"),
     ({"metric": "chebyshev"}, "metric"), ({"values": [1.0, 2.0]}, "values"),
     ({"values": [-1.0]}, "goal value"), ({"budget_per_m": float("nan")}, "budget_per_m")],
)
def test_bad_tasks_raise_value_error(grid, kwargs, needle):
    base = {"grid": grid, "start": 0, "goals": [3]}
    with pytest.raises(ValueError, match=needle):
        NavigationTask(**{**base, **kwargs})


def test_values_default_to_one(grid):
    task = NavigationTask(grid=grid, start=0, goals=np.array([3, 4]))
    assert task.values == (1.0, 1.0) and task.goals == (3, 4)
