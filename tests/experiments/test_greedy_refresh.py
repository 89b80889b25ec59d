"""Greedy's gain refresh (``strategies/greedy.py``): the lazy refresh is the exact greedy when its
bounds are loose enough, and it evaluates far fewer gains than recomputing every step."""

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.errors import InputError
from fieldscout.mission import run_mission
from fieldscout.strategies import Greedy


@pytest.fixture(scope="module")
def small():
    grid = fs.FieldGrid(7, 9)
    model = fs.mrf.m2(grid)
    return model, model.sample(3, seed=21)


@pytest.mark.parametrize("strategy", ["greedy", "greedy-constrained"])
def test_lazy_with_a_loose_bound_is_the_exact_greedy(small, strategy):
    model, truth = small
    for f in range(len(truth)):
        full = run_mission(truth[f], model, strategy, "paper", 250.0, f, strategy_options={"refresh": "full"})
        lazy = run_mission(truth[f], model, strategy, "paper", 250.0, f,
                           strategy_options={"refresh": "lazy", "slack_factor": 1000.0})
        assert lazy.path == full.path
        cheap = run_mission(truth[f], model, strategy, "paper", 250.0, f)
        assert cheap.summary["decided"]["refresh"] == "lazy"
        assert cheap.summary["decided"]["gain_evaluations"] < full.summary["decided"]["gain_evaluations"] / 2


def test_refresh_options_are_checked():
    with pytest.raises(InputError, match="unknown greedy refresh"):
        Greedy(refresh="sometimes")
    with pytest.raises(InputError, match="slack_factor"):
        Greedy(slack_factor=-1)
    with pytest.raises(InputError, match="unknown greedy window"):
        Greedy(window="square")
    with pytest.raises(InputError, match="tol"):
        Greedy(tol=0.0)


@pytest.mark.parametrize("window", ["disk", "influence"])
def test_the_lazy_loop_computes_the_gain_map_s_values(window):
    """``gains_at`` (greedy's inner loop, no checks) gives exactly what ``expected_gain`` gives."""
    from fieldscout.quality import disk_window_half, gain_window_half, gains_at

    grid = fs.FieldGrid(8, 12)
    model = fs.mrf.m2(grid)
    post = model.posterior({5: 1, 40: 3, 77: 0})
    half = disk_window_half(grid, 12.0) if window == "disk" else gain_window_half(post, 12.0)
    assert half == ((5, 5) if window == "disk" else (5, 8))  # M2 reaches further along the rows
    whole = fs.quality.expected_gain(post, 12.0, window_half=half, tol=1e-3)
    plots = np.array([0, 6, 41, 95])
    assert np.array_equal(gains_at(post, plots, 12.0, half, 1e-3), whole[plots])


def test_a_whole_gain_map_is_computed_once_per_prior(monkeypatch):
    """Every mission on one prior starts from the same map: the second is served from memory."""
    from fieldscout import quality

    calls = []
    kernel = quality._kernels.gain_kernel

    def counting(*args):
        calls.append(len(args[3]))
        return kernel(*args)

    monkeypatch.setattr(quality._kernels, "gain_kernel", counting)
    grid = fs.FieldGrid(5, 11)
    a = quality.expected_gain(fs.mrf.m1(grid, beta=1.7).posterior())
    b = quality.expected_gain(fs.mrf.m1(grid, beta=1.7).posterior())
    assert len(calls) == 1 and np.array_equal(a, b, equal_nan=True) and a is not b
    b[:] = 0.0  # a caller's copy: the memory is not touched
    assert np.array_equal(quality.expected_gain(fs.mrf.m1(grid, beta=1.7).posterior()), a, equal_nan=True)
    # other evidence, another map
    quality.expected_gain(fs.mrf.m1(grid, beta=1.7).posterior({3: 1}))
    assert len(calls) == 2


@pytest.mark.parametrize("over", ["disk", "window"])
def test_the_slack_sums_over_the_reach(over):
    from fieldscout.strategies.greedy import _disk_sum, _reach

    grid = fs.FieldGrid(9, 13)
    values = np.random.default_rng(0).random(grid.shape)
    offsets = _reach(fs.mrf.m2(grid).posterior(), 12.0, over)
    brute = np.zeros(grid.shape)
    for r in range(grid.rows):
        for c in range(grid.cols):
            for dr, dc in offsets:
                if 0 <= r + dr < grid.rows and 0 <= c + dc < grid.cols:
                    brute[r, c] += values[r + dr, c + dc]
    assert np.allclose(_disk_sum(values, offsets), brute.ravel())
