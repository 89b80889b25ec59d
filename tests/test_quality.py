import numpy as np
import pytest

import fieldscout as fs
from fieldscout.mrf import exact_marginals
from fieldscout.quality import gain_window_half, update_expected_gain

from .conftest import random_observations


def exact_gain(model, observed, radius_m):
    """Eq. 4 by exact inference, for tiny grids."""
    grid = model.grid
    base = exact_marginals(model, observed).max(axis=1)
    out = np.full(grid.n_plots, np.nan)
    for i in range(grid.n_plots):
        if i in observed:
            continue
        disk = grid.within_radius(i, radius_m)
        best = max(exact_marginals(model, {**observed, i: k}).max(axis=1)[disk].sum()
                   for k in range(model.n_classes))
        out[i] = best - base[disk].sum()
    return out


def test_gain_matches_exact_eq4_on_a_tiny_grid():
    grid = fs.FieldGrid(4, 4, 3.0)
    model = fs.mrf.m1(grid)
    obs = {0: 1, 10: 2}
    post = model.posterior(obs)
    got = fs.expected_gain(post, radius_m=3.0, window_half=4, tol=1e-8)
    want = exact_gain(model, obs, 3.0)
    assert np.isnan(got[0]) and np.isnan(got[10])
    assert np.nanmax(np.abs(got - want)) < 0.05
    # the best plot by exact Eq. 4 is also best here (symmetric grids have ties)
    assert got[np.nanargmax(want)] >= np.nanmax(got) - 1e-9


@pytest.mark.parametrize("make", [fs.mrf.m1, fs.mrf.m2])
def test_windowed_gain_is_close_to_full_grid(make, paper_grid, m1_fields):
    """The default window (M1: 5 x 5 half-widths, M2: 5 x 8) stays within 0.03 of the
    full-grid computation and picks the same best plot."""
    model = make(paper_grid)
    for seed in range(2):
        obs = random_observations(paper_grid, m1_fields[seed], 20, seed=seed)
        post = model.posterior(obs)
        windowed = fs.expected_gain(post)
        full = fs.expected_gain(post, window_half=max(paper_grid.shape), tol=1e-7, max_sweeps=400)
        assert np.nanmax(np.abs(windowed - full)) < 0.03
        assert np.nanargmax(windowed) == np.nanargmax(full)
        assert np.all(np.isnan(windowed[list(obs)]))
        assert np.nanmin(windowed) >= 0.0


def test_window_follows_the_model(paper_grid):
    assert gain_window_half(fs.mrf.m1(paper_grid).posterior(), 12.0) == (5, 5)
    assert gain_window_half(fs.mrf.m2(paper_grid).posterior(), 12.0) == (5, 8)


def test_incremental_update_equals_recompute(paper_grid, m2_fields):
    model = fs.mrf.m2(paper_grid)
    obs = random_observations(paper_grid, m2_fields[0], 21, seed=5)
    items = list(obs.items())
    before = model.posterior(dict(items[:20]))
    after = before.observe(dict(items[20:]), local_half=10)
    gains = fs.expected_gain(before)
    updated = update_expected_gain(gains, before, after)
    fresh = fs.expected_gain(after)
    assert np.isnan(updated[items[20][0]])
    # plots whose disks moved by < 1 % keep their old gain: measured max error 0.002-0.019
    assert np.nanmax(np.abs(updated - fresh)) < 0.025
    assert not np.array_equal(np.isnan(updated), np.isnan(gains))


def test_metrics_and_eq2():
    truth = np.array([0, 1, 2, 3])
    assert fs.ces([0, 1, 2, 2], truth) == 0.75
    assert fs.eps_per_plot([0, 1, 2, 0], truth) == 0.75
    assert fs.utility(np.eye(4)) == 4.0
    assert fs.mpm_map(np.eye(3)[[2, 0]]).tolist() == [2, 0]
    with pytest.raises(ValueError, match="differ in shape"):
        fs.ces([0, 1], truth)
    square = np.arange(6).reshape(2, 3) % 4
    for estimate, says in ((square.T, "differ in shape"), (np.full(6, np.nan), r"classes \(integers\), got nan"),
                           (square + 0.4, "got 0.4"), (-square - 1, "negative class"), ("abc", "integers")):
        with pytest.raises(fs.InputError, match=says):
            fs.ces(estimate, square)
    with pytest.raises(fs.InputError, match="no plot"):
        fs.ces(square, square, mask=np.zeros(6, bool))
    assert fs.ces(np.where(square > 0, square, -1), square, mask=square > 0) == 1.0  # -1 outside the field
    for mask, says in (((square > 0).T, r"mask has shape \(3, 2\)"), (np.full(6, 0.5), "booleans"),
                       (np.ones(5, bool), "mask has shape")):
        with pytest.raises(fs.InputError, match=says):
            fs.ces(square, square, mask=mask)
    assert fs.ces(square.ravel(), square.ravel(), mask=square > 0) == 1.0  # flat maps, the mask as the grid


def test_expected_gain_and_the_confusion_name_a_bad_setting():
    from fieldscout.mission import symmetric_confusion

    post = fs.mrf.m1(fs.FieldGrid(4, 5)).posterior({0: 1})
    for kwargs, says in (({"tol": -1.0}, "tol"), ({"max_sweeps": 0}, "max_sweeps"),
                         ({"window_half": (1, 2, 3)}, "window_half")):
        with pytest.raises(fs.InputError, match=says):
            fs.expected_gain(post, **kwargs)
    with pytest.raises(fs.InputError, match="posterior must be a Posterior"):
        fs.expected_gain(post.marginals)
    with pytest.raises(fs.InputError, match="n_classes"):
        symmetric_confusion(1, 0.1)
    assert np.allclose(symmetric_confusion(2, 0.1).sum(axis=1), 1.0)
