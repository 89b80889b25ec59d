import itertools
import re
import warnings

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.errors import ConvergenceError
from fieldscout.mrf import exact_marginals, from_potentials

from ..conftest import random_observations

# Loopy BP is approximate on grids: measured max-abs errors against exact inference are
# 0.013-0.021 on these grids for M1/M2; the bound leaves little slack on purpose.
LBP_BOUND = 0.025


def brute_force_marginals(model, observed):
    k, n = model.n_classes, model.grid.n_plots
    xs = np.array(list(itertools.product(range(k), repeat=n)), dtype=np.int64)
    keep = np.all([xs[:, p] == c for p, c in observed.items()], axis=0) if observed else slice(None)
    xs = xs[keep]
    s = model.log_score(xs.reshape(-1, *model.grid.shape))
    w = np.exp(s - s.max())
    w /= w.sum()
    return np.stack([(w[:, None] * (xs == c)).sum(axis=0) for c in range(k)], axis=1)


@pytest.mark.parametrize("make", [fs.mrf.m1, fs.mrf.m2])
def test_exact_oracle_matches_brute_force(make):
    m = make(fs.FieldGrid(2, 4), n_classes=3)
    obs = {1: 2, 6: 0}
    assert np.allclose(exact_marginals(m, obs), brute_force_marginals(m, obs), atol=1e-12)
    m3 = make(fs.FieldGrid(4, 2), n_classes=3)  # the transposed elimination order
    assert np.allclose(exact_marginals(m3, obs), brute_force_marginals(m3, obs), atol=1e-12)


def _models(grid, seed):
    rng = np.random.default_rng(seed)
    user = from_potentials(grid, 0.5 * rng.normal(size=(4, 4)), 0.5 * rng.normal(size=(4, 4)),
                           0.5 * rng.normal(size=(grid.n_plots, 4)))
    return [fs.mrf.m1(grid), fs.mrf.m2(grid), user]


@pytest.mark.parametrize("shape", [(3, 3), (4, 4), (3, 6)])
@pytest.mark.parametrize("with_evidence", [False, True])
def test_lbp_is_close_to_exact(shape, with_evidence):
    grid = fs.FieldGrid(*shape)
    for model in _models(grid, seed=sum(shape)):
        obs = {0: 1, grid.n_plots - 1: 3, grid.n_plots // 2: 2} if with_evidence else {}
        post = model.posterior(obs)
        exact = exact_marginals(model, obs)
        assert post.converged
        assert np.abs(post.marginals - exact).max() < LBP_BOUND, model.name


def test_soft_evidence_matches_exact():
    grid = fs.FieldGrid(4, 4)
    model = fs.mrf.m1(grid)
    lik = {5: [0.7, 0.1, 0.1, 0.1], 10: [0.05, 0.05, 0.1, 0.8]}
    post = model.posterior(likelihoods=lik)
    assert np.abs(post.marginals - exact_marginals(model, likelihoods=lik)).max() < LBP_BOUND


def test_posterior_basics(paper_grid, m1_fields):
    model = fs.mrf.m1(paper_grid)
    obs = random_observations(paper_grid, m1_fields[0], 20, seed=1)
    post = model.posterior(obs)
    m = post.marginals
    assert m.shape == (425, 4)
    assert np.allclose(m.sum(axis=1), 1.0) and np.all(np.isfinite(m))
    for p, c in obs.items():
        assert m[p, c] == 1.0
        assert post.map()[p] == c
    assert post.utility() == pytest.approx(m.max(axis=1).sum())
    assert post.converged and post.final_change < 1e-6 and post.iterations > 1
    assert post.observed_mask.sum() == 20


def test_same_answer_from_dict_and_arrays_and_schedules(paper_grid, m2_fields):
    model = fs.mrf.m2(paper_grid)
    obs = random_observations(paper_grid, m2_fields[1], 15, seed=2)
    a = model.posterior(obs, tol=1e-9)
    b = model.posterior((list(obs), list(obs.values())), schedule="flooding", damping=0.2, tol=1e-9)
    assert np.abs(a.marginals - b.marginals).max() < 1e-5


def test_warm_start_converges_faster_to_the_same_beliefs(paper_grid, m1_fields):
    model = fs.mrf.m1(paper_grid)
    obs = random_observations(paper_grid, m1_fields[2], 21, seed=3)
    first = dict(list(obs.items())[:20])
    last = dict(list(obs.items())[20:])
    base = model.posterior(first)
    cold = model.posterior(obs)
    warm = base.observe(last)
    assert warm.iterations < cold.iterations
    assert np.abs(warm.marginals - cold.marginals).max() < 1e-5


def test_local_update_is_close_to_global(paper_grid, m1_fields):
    model = fs.mrf.m1(paper_grid)
    obs = random_observations(paper_grid, m1_fields[3], 21, seed=4)
    items = list(obs.items())
    base = model.posterior(dict(items[:20]))
    local = base.observe(dict(items[20:]), local_half=8)
    full = base.observe(dict(items[20:]))
    assert np.abs(local.marginals - full.marginals).max() < 5e-3


def _local_update_rebuilding_the_field(prev, observed, likelihoods, plot, half):
    """A local update as the definition reads: every plot's evidence from scratch, BP in the
    window, every plot's belief from the messages."""
    from fieldscout.mrf import belief_propagation as bp

    model, grid = prev.model, prev.grid
    phi = bp._evidence(model, observed, likelihoods).reshape(*grid.shape, model.n_classes)
    msgs = np.array(prev.messages, copy=True)
    r0, r1, c0, c1 = grid.window(plot, half)
    win, n, res, ok, damping = bp._converge(np.ascontiguousarray(phi[r0:r1, c0:c1]),
                                            np.ascontiguousarray(msgs[:, r0:r1, c0:c1]), model, prev.options)
    msgs[:, r0:r1, c0:c1] = win
    return bp._finish(model, observed, likelihoods, prev.options, phi, msgs, n, res, ok, damping)


@pytest.mark.parametrize("case", range(8))
def test_a_local_update_touches_only_its_window_and_changes_no_bit(case):
    rng = np.random.default_rng(case)
    grid = fs.FieldGrid(*(int(v) for v in rng.integers(4, 16, 2)))
    model = (fs.mrf.m1 if case % 2 else fs.mrf.m2)(grid)
    if case % 4 == 0:  # a field boundary and unequal classes
        mask = rng.random(grid.n_plots) > 0.2
        model = from_potentials(grid, model.log_along, model.log_across, mask=mask,
                                log_unary=np.tile(np.log([0.6, 0.2, 0.12, 0.08]), (grid.n_plots, 1)))
    truth = model.sample(1, seed=case)[0].ravel()
    post = model.posterior()
    inside = np.flatnonzero(model.mask)
    for plot in rng.choice(inside, min(20, inside.size), replace=False).tolist():
        half = int(rng.integers(1, 5))
        observed, likelihoods = dict(post.observed), dict(post.likelihoods)
        if rng.random() < 0.5:
            observed[plot] = int(truth[plot])
            new = post.observe({plot: int(truth[plot])}, local_half=half)
        else:  # a noisy camera's photo, twice on some plots (the likelihoods multiply)
            seen = rng.random(4) + 0.05
            likelihoods[plot] = likelihoods[plot] * seen if plot in likelihoods else seen
            new = post.observe(likelihoods={plot: seen}, local_half=half)
        ref = _local_update_rebuilding_the_field(post, observed, likelihoods, plot, half)
        for name in ("marginals", "messages", "evidence"):
            np.testing.assert_array_equal(getattr(new, name), getattr(ref, name))
        assert new.iterations == ref.iterations
        post = new


def test_a_local_update_refuses_what_a_full_one_refuses():
    grid = fs.FieldGrid(5, 6)
    log_unary = np.zeros((grid.n_plots, 4))
    log_unary[7, 3] = -np.inf  # class 3 cannot occur at plot 7
    mask = np.ones(grid.n_plots, dtype=bool)
    mask[0] = False
    m1 = fs.mrf.m1(grid)
    post = from_potentials(grid, m1.log_along, m1.log_across, log_unary=log_unary, mask=mask).posterior()
    for kwargs, needle in (({"observed": {7: 3}}, "zero prior probability"),
                           ({"observed": {0: 1}}, "outside the field"),
                           ({"likelihoods": {8: [0.5, 0.5]}}, "must be 4 non-negative numbers"),
                           ({"likelihoods": {8: [0.0, 0.0, 0.0, 0.0]}}, "must be 4 non-negative numbers")):
        for half in (None, 2):
            with pytest.raises(fs.errors.InputError, match=needle):
                post.observe(**kwargs, local_half=half)


def test_nonconvergence_is_reported_not_silent():
    grid = fs.FieldGrid(6, 6)
    rng = np.random.default_rng(0)
    # two sweeps cannot reach 1e-12 on a grid with random unaries
    model = from_potentials(grid, np.array([[0.0, 3.0], [3.0, 0.0]]), log_unary=rng.normal(size=(36, 2)))
    with pytest.warns(RuntimeWarning, match="did not converge"):
        post = model.posterior(max_iters=3, schedule="flooding", tol=1e-12)
    assert not post.converged and np.all(np.isfinite(post.marginals))
    with pytest.raises(ConvergenceError):
        model.posterior(max_iters=3, tol=1e-12, on_nonconvergence="raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        post = model.posterior(max_iters=3, tol=1e-12, on_nonconvergence="ignore")
    assert post.damping_used == 0.5


@pytest.mark.parametrize(
    ("obs", "needle"),
    [({99: 0}, "outside"), ({0: 7}, "class 7"), (([0, 1], [1]), "differ"),
     (([0, 0], [1, 1]), "duplicates")],
)
def test_bad_observations(obs, needle):
    model = fs.mrf.m1(fs.FieldGrid(3, 3))
    with pytest.raises(ValueError, match=needle):
        model.posterior(obs)


def test_bad_options_and_contradictions():
    model = fs.mrf.m1(fs.FieldGrid(3, 3))
    with pytest.raises(ValueError, match="damping"):
        model.posterior(damping=1.0)
    with pytest.raises(ValueError, match="schedule"):
        model.posterior(schedule="random")
    post = model.posterior({0: 1})
    with pytest.raises(ValueError, match="already observed"):
        post.observe({0: 2})
    forbid = from_potentials(fs.FieldGrid(1, 2), np.array([[0.0, -np.inf], [-np.inf, 0.0]]))
    with pytest.raises(ValueError, match="zero probability"):
        forbid.posterior({0: 0, 1: 1})


@pytest.mark.parametrize("make", [fs.mrf.m1, fs.mrf.m2])
def test_masked_plots_are_absent(make):
    """A field whose last column is outside the boundary infers exactly like the smaller grid."""
    big, small = fs.FieldGrid(4, 5), fs.FieldGrid(4, 4)
    mask = np.ones((4, 5), dtype=bool)
    mask[:, 4] = False
    masked = make(big, mask=mask.ravel())
    obs_big = {big.index(0, 1): 2, big.index(3, 3): 0}
    obs_small = {small.index(0, 1): 2, small.index(3, 3): 0}
    a = masked.posterior(obs_big, tol=1e-10).marginals.reshape(4, 5, 4)[:, :4].reshape(-1, 4)
    b = make(small).posterior(obs_small, tol=1e-10).marginals
    assert np.abs(a - b).max() < 1e-9
    with pytest.raises(ValueError, match="outside the field"):
        masked.posterior({big.index(1, 4): 1})
    gains = fs.expected_gain(masked.posterior(obs_big))
    assert np.all(np.isnan(gains.reshape(4, 5)[:, 4]))
    fields = masked.sample(3, seed=1, sweeps=10)
    assert np.all(fields[:, :, 4] == 0)


@pytest.mark.parametrize(("observed", "says"), [
    ([(0, 1), (3, 2)], "got a list"),  # (plot, class) pairs: read as (plots, classes) it would be {0: 3, 1: 2}
    ({0: 1.5}, "observed classes must be integers, got"),
    ({1.5: 1}, "observed plots must be integers, got"),
    ((np.array([0.5]), [1]), "observed plots must be integers"),
    ({0: np.nan}, "observed classes must be integers"),
    ({"a": 1}, "observed plots must be integers"),
    ({(0, 1): 1}, "observed plots must be integers, one per photo"),
    ({0: True}, "observed classes must be integers"),
])
def test_observations_a_cast_would_change_are_refused(observed, says):
    model = fs.mrf.m1(fs.FieldGrid(4, 5))
    with pytest.raises(fs.InputError, match=re.escape(says)):
        model.posterior(observed)
    assert model.posterior({0: 1.0, 3: np.int64(2)}).observed == {0: 1, 3: 2}  # whole numbers are fine
