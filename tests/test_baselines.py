
import numpy as np
import pytest

import fieldscout as fs
from fieldscout.baselines import baseline_curves, commonest_class_map, nearest_neighbour_map, true_commonest_share
from fieldscout.errors import InputError


def brute_nearest(grid, observed, mask=None):
    """The definition, plot by plot: nearest centre in metres, ties to the lowest plot index."""
    inside = np.ones(grid.n_plots, bool) if mask is None else np.asarray(mask, bool).ravel()
    plots = np.array(sorted(observed))
    centres = grid.centres_m()
    out = np.full(grid.n_plots, -1)
    for i in range(grid.n_plots):
        if inside[i]:
            d = np.hypot(*(centres[plots] - centres[i]).T)
            out[i] = observed[int(plots[np.flatnonzero(d <= d.min() + 1e-9)[0]])]
    return out.reshape(grid.shape)


@pytest.mark.parametrize("seed", range(12))
def test_nearest_neighbour_matches_the_definition(seed):
    rng = np.random.default_rng(seed)
    grid = fs.FieldGrid(int(rng.integers(1, 12)), int(rng.integers(1, 12)), float(rng.choice([1.0, 3.0])))
    mask = rng.random(grid.n_plots) < 0.8 if seed % 3 else None
    inside = np.flatnonzero(np.ones(grid.n_plots, bool) if mask is None else mask)
    if inside.size == 0:
        return
    chosen = rng.choice(inside, size=int(rng.integers(1, min(inside.size, 9) + 1)), replace=False)
    observed = {int(p): int(rng.integers(0, 4)) for p in chosen}
    assert nearest_neighbour_map(grid, observed, mask).tolist() == brute_nearest(grid, observed, mask).tolist()


def test_nearest_neighbour_ties_go_to_the_lowest_index():
    grid = fs.FieldGrid(3, 3)
    # the centre is equidistant from all four corners; the lowest index (0) wins
    got = nearest_neighbour_map(grid, {8: 3, 2: 2, 6: 1, 0: 0})
    assert got[1, 1] == 0 and got[0, 1] == 0 and got[1, 2] == 2 and got[2, 1] == 1


def test_commonest_class_map():
    grid = fs.FieldGrid(2, 3)
    mask = np.array([[True, True, False], [True, True, True]])
    got = commonest_class_map(grid, {0: 2, 1: 1, 4: 2, 5: 1}, 3, mask)
    assert got.tolist() == [[1, 1, -1], [1, 1, 1]]  # a 2-2 tie: the lower class
    with pytest.raises(InputError, match=r"outside 0\.\.2"):
        commonest_class_map(grid, {0: 3}, 3)
    with pytest.raises(InputError, match="outside the mask"):
        commonest_class_map(grid, {2: 1}, 3, mask)
    with pytest.raises(InputError, match="no photos"):
        nearest_neighbour_map(grid, {})
    with pytest.raises(InputError, match="outside the 2 x 3 grid"):
        nearest_neighbour_map(grid, {6: 0})


def test_true_commonest_share():
    truth = np.array([[0, 1, 1], [2, -1, -1]])
    assert true_commonest_share(truth, truth >= 0) == pytest.approx(0.5)


def test_baseline_curves_equal_the_pure_maps_at_every_step():
    grid = fs.FieldGrid(9, 11)
    truth = fs.mrf.m2(grid).sample(1, seed=4)[0]
    rng = np.random.default_rng(1)
    mask = rng.random(grid.n_plots) < 0.9
    path = [int(p) for p in rng.choice(np.flatnonzero(mask), 30, replace=False)]
    seen = [int(x) for x in (truth.ravel()[path] + rng.integers(0, 2, 30)) % 4]  # a camera that errs
    curves = baseline_curves(grid, path, seen, truth, 4, mask)
    assert curves["nn_ces"][0] is None and len(curves["nn_ces"]) == 31
    for k in range(1, 31):
        obs = dict(zip(path[:k], seen[:k], strict=True))
        assert curves["nn_ces"][k] == pytest.approx(fs.quality.ces(nearest_neighbour_map(grid, obs, mask), truth,
                                                                   mask), abs=1e-6)
        assert curves["commonest_ces"][k] == pytest.approx(
            fs.quality.ces(commonest_class_map(grid, obs, 4, mask), truth, mask), abs=1e-6)


def test_nearest_neighbour_on_a_large_field():
    grid = fs.FieldGrid(333, 333)
    rng = np.random.default_rng(0)
    plots = rng.choice(grid.n_plots, 5000, replace=False)
    observed = dict(zip(plots.tolist(), rng.integers(0, 4, 5000).tolist(), strict=True))
    got = nearest_neighbour_map(grid, observed)  # its speed is a benchmark's business, not a test's
    # spot-check against the definition on a sample of plots
    centres = grid.centres_m()
    obs_plots = np.array(sorted(observed))
    for i in rng.choice(grid.n_plots, 40, replace=False):
        d = np.hypot(*(centres[obs_plots] - centres[i]).T)
        assert got.ravel()[i] == observed[int(obs_plots[np.flatnonzero(d <= d.min() + 1e-9)[0]])]
