"""The ordering engines on tiny hand-made stops with known answers, against brute force, and
against each other (a matrix and coordinates must give the same path)."""

import itertools
import logging

import numpy as np
import pytest

from fieldscout.errors import InputError
from fieldscout.planning.ordering import ORDERINGS, Stops, order, order_points, order_stops, polish_path
from fieldscout.planning.ordering.brute_force import brute_force_order
from fieldscout.planning.ordering.candidates import nearest_neighbours
from fieldscout.planning.ordering.knn_ils import knn_ils, knn_ils_order
from fieldscout.planning.placement import placed_search

ENGINES = ["brute-force", "ils", "knn-ils"]


def _line(order_of_points, end=None):
    """Points on a line at x = 3 * i, node 0 at x = 0."""
    xy = np.array([[3.0 * i, 0.0] for i in order_of_points])
    return Stops(xy=xy, end=end)


def _random_stops(rng, m, *, metric="manhattan", end=None, side=20):
    xy = rng.integers(0, side, size=(m, 2)).astype(float) * 3 + 1.5
    return Stops(xy=xy, metric=metric, end=end)


def _valid(path, stops):
    assert sorted(path) == list(range(stops.m)) and path[0] == 0
    if stops.end not in (None, 0):
        assert path[-1] == stops.end


@pytest.mark.parametrize("engine", ENGINES)
def test_points_on_a_line_are_visited_in_order(engine):
    perm = [0, 5, 2, 7, 1, 3, 6, 4]
    stops = _line(perm)
    path = ORDERINGS[engine](stops)
    assert [perm[v] for v in path] == sorted(perm)
    # a tour back to the start, and a path to a fixed end, on the same line
    tour = ORDERINGS[engine](_line(perm, end=0))
    assert stops.length([*tour, 0]) == pytest.approx(2 * 3.0 * 7)
    to_end = ORDERINGS[engine](_line(perm, end=3))  # node 3 sits at x = 21, the far end
    assert to_end[-1] == 3 and stops.length(to_end) == pytest.approx(3.0 * 7)


@pytest.mark.parametrize("engine", ENGINES)
def test_start_only_and_two_stops(engine):
    assert order(Stops(xy=[[0.0, 0.0]]), solver=engine) == [0]
    assert order(Stops(xy=[[0.0, 0.0], [3.0, 0.0]]), solver=engine) == [0, 1]
    assert order(Stops(xy=[[0.0, 0.0], [3.0, 0.0]], end=0), solver=engine) == [0, 1]


def test_unknown_solver_raises_input_error():
    with pytest.raises(InputError, match="unknown ordering solver 'magic'"):
        ORDERINGS["magic"]
    with pytest.raises(InputError, match="choose from auto, brute-force, fast-tsp, ils, knn-ils"):
        order_stops(np.zeros((3, 3)), solver="magic")
    with pytest.raises(InputError, match="at most 8"):
        order(Stops(xy=np.arange(24.0).reshape(12, 2)), solver="brute-force")


def test_stops_check_their_input():
    with pytest.raises(InputError, match="exactly one"):
        Stops()
    with pytest.raises(InputError, match="square"):
        Stops(dist=np.zeros((2, 3)))
    with pytest.raises(InputError, match="end node 5"):
        Stops(xy=np.zeros((3, 2)), end=5)
    s = Stops(xy=np.zeros((3, 2)))
    assert not s.xy.flags.writeable and not s.matrix.flags.writeable


@pytest.mark.parametrize("engine", ["ils", "knn-ils"])
def test_engines_find_the_brute_force_optimum_on_small_stops(engine):
    rng = np.random.default_rng(0)
    hits = 0
    for t in range(40):
        m = int(rng.integers(4, 10))
        end = [None, 0, m - 1][t % 3]
        stops = _random_stops(rng, m, metric=["manhattan", "euclidean"][t % 2], end=end, side=8)
        path = ORDERINGS[engine](stops, seed=t)
        _valid(path, stops)
        best = stops.length(brute_force_order(stops))
        assert stops.length(path) >= best - 1e-9
        hits += stops.length(path) <= best + 1e-9
    assert hits >= 38


@pytest.mark.parametrize("end", [None, 0, 17])
def test_knn_ils_is_the_same_from_a_matrix_and_from_coordinates(end):
    rng = np.random.default_rng(1)
    by_xy = _random_stops(rng, 150, end=end, side=40)
    by_matrix = Stops(dist=by_xy.matrix, end=end)
    path = knn_ils_order(by_xy)
    _valid(path, by_xy)
    assert knn_ils_order(by_matrix) == path


@pytest.mark.parametrize(("k", "shape"), [(10, (300, 2)), (5, (40, 2)), (3, (4, 2))])
def test_candidate_lists_are_the_nearest_neighbours(k, shape):
    rng = np.random.default_rng(2)
    xy = rng.integers(0, 12, size=shape).astype(float)  # many ties and duplicates
    for pts in (xy, np.c_[xy[:, 0], np.zeros(len(xy))]):  # and all on one line
        m = len(pts)
        geo = (np.zeros((0, 0)), pts.copy(), False, -1, -1, 1.0, np.zeros((0, 0)), np.zeros((0, 0)),
               np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        knn = nearest_neighbours(m, k, geo)
        d = np.abs(pts[:, None] - pts[None, :]).sum(axis=2)
        for i in range(m):
            others = [j for j in range(m) if j != i]
            want = sorted(others, key=lambda j: (d[i, j], j))[: min(k, m - 1)]
            assert knn[i].tolist() == want


def test_knn_ils_improves_on_its_local_search_and_never_leaves_a_kick_worse():
    rng = np.random.default_rng(3)
    for t in range(12):
        stops = _random_stops(rng, int(rng.integers(20, 200)), metric=["manhattan", "euclidean"][t % 2],
                              end=[None, 0, 5][t % 3], side=30)
        local = knn_ils_order(stops, kicks=0)
        kicked = knn_ils_order(stops, kicks=300, seed=t)
        _valid(local, stops)
        _valid(kicked, stops)
        assert stops.length(kicked) <= stops.length(local) + 1e-6


def test_knn_ils_moves_stops_to_their_best_options():
    # stops at x = 3, 6, 9 on a line, the middle one standing 30 m off it; each may stand
    # on the line or off it
    xy = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 30.0], [9.0, 0.0]])
    options = [xy[:1]] + [np.array([[x, 30.0], [x, 0.0]]) for x in (3.0, 6.0, 9.0)]
    path, choice = knn_ils(Stops(xy=xy), options=options, choice=[0, 1, 0, 1], kicks=0)
    assert path == [0, 1, 2, 3] and choice == [0, 1, 1, 1]
    with pytest.raises(InputError, match="chosen option"):
        knn_ils(Stops(xy=xy), options=options, choice=[0, 1, 1, 1])


def test_polish_path_undoes_a_crossing():
    xy = np.array([[0, 0], [0, 3], [3, 3], [3, 0]], dtype=float)
    d = Stops(xy=xy).matrix
    assert polish_path(d, [0, 2, 1, 3], fixed_end=False) == [0, 1, 2, 3]


def test_placed_search_matches_enumeration():
    rng = np.random.default_rng(4)
    for _ in range(5):
        options = [rng.integers(0, 10, size=(int(rng.integers(1, 4)), 2)).astype(float) for _ in range(5)]
        start, end = np.array([0.0, 0.0]), np.array([9.0, 9.0])
        order_, choice, length = placed_search(options, start, end, False, list(range(5)))
        pts = [options[i][c] for i, c in zip(order_, choice, strict=True)]
        walk = [start, *pts, end]
        assert length == pytest.approx(sum(np.abs(a - b).sum() for a, b in itertools.pairwise(walk)))
        def walk_length(perm, options=options, start=start, end=end):
            return min(sum(np.abs(a - b).sum() for a, b in itertools.pairwise([start, *pick, end]))
                       for pick in itertools.product(*[options[i] for i in perm]))

        assert length == pytest.approx(walk_length(order_))  # the DP places the order exactly
        best = min(walk_length(perm) for perm in itertools.permutations(range(5)))
        assert length <= best * 1.1 + 1e-9  # and the local search orders it nearly so


def test_large_orders_are_logged(caplog):
    xy = np.random.default_rng(5).integers(0, 60, size=(600, 2)).astype(float)
    with caplog.at_level(logging.INFO, logger="fieldscout.planning.ordering"):
        path = order_points(xy)
    assert sorted(path) == list(range(600))
    assert "ordered 600 stops with knn-ils" in caplog.text


def test_fast_tsp_is_an_opt_in():
    pytest.importorskip("fast_tsp")
    stops = _random_stops(np.random.default_rng(6), 30, end=4)
    path = order(stops, solver="fast-tsp", time_limit_s=0.05)
    _valid(path, stops)
