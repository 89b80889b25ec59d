import numpy as np
import pytest

import fieldscout as fs
from fieldscout.mrf import exact_marginals
from fieldscout.mrf.gibbs import conditional_logits


def test_sample_shape_dtype_and_seed(paper_grid):
    m = fs.mrf.m1(paper_grid)
    a = m.sample(3, seed=5, sweeps=20)
    b = m.sample(3, seed=5, sweeps=20)
    c = m.sample(3, seed=6, sweeps=20)
    assert a.shape == (3, 17, 25) and a.dtype == np.int8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= 0 and a.max() <= 3
    seen = []
    watched = fs.mrf.gibbs.gibbs_sample(m, 3, seed=5, sweeps=20, progress=lambda done, total: seen.append(done))
    assert np.array_equal(watched, a) and seen == list(range(1, 21))


@pytest.mark.parametrize("fixture", ["m1_fields", "m2_fields"])
def test_class_frequencies_are_those_of_the_paper_models(fixture, request):
    fields = request.getfixturevalue(fixture)
    freq = np.bincount(fields.ravel(), minlength=4) / fields.size
    assert np.allclose(freq, [0.13, 0.37, 0.37, 0.13], atol=0.03), freq


def test_m2_fields_are_smoother_along_rows(m2_fields):
    along = np.mean(m2_fields[:, :, 1:] == m2_fields[:, :, :-1])
    across = np.mean(m2_fields[:, 1:, :] == m2_fields[:, :-1, :])
    assert along > across + 0.15


def test_conditionals_match_brute_force():
    g = fs.FieldGrid(2, 3)
    rng = np.random.default_rng(0)
    m = fs.mrf.from_potentials(g, rng.normal(size=(3, 3)), rng.normal(size=(3, 3)),
                               rng.normal(size=(6, 3)))
    x = rng.integers(0, 3, size=(1, 2, 3))
    logits = conditional_logits(m, x)[0]
    for plot in range(6):
        r, c = g.rowcol(plot)
        scores = []
        for k in range(3):
            y = x.copy()
            y[0, r, c] = k
            scores.append(m.log_score(y)[0])
        want = np.array(scores) - scores[0]
        assert np.allclose(logits[r, c] - logits[r, c, 0], want)


def _reference_sample(model, count, seed, sweeps):
    """The sampler as first written, in NumPy: whole-field conditionals, then one colour's
    Gumbel-max draws."""
    rng = np.random.default_rng(seed)
    rows, cols = model.grid.shape
    x = rng.integers(0, model.n_classes, size=(count, rows, cols))
    colour = (np.add.outer(np.arange(rows), np.arange(cols)) % 2).astype(bool)
    for _ in range(sweeps):
        for mask in (colour, ~colour):
            logits = conditional_logits(model, x)[:, mask]
            x[:, mask] = np.argmax(logits + rng.gumbel(size=logits.shape), axis=-1)
    x[:, ~model.mask.reshape(rows, cols)] = 0
    return x.astype(np.int8)


@pytest.mark.parametrize("case", ["m1", "m2-k3", "potts-k5-masked", "user-potentials"])
def test_the_compiled_sampler_draws_the_reference_fields(case):
    """Same seed, same fields as the NumPy reference, bit for bit (the logits are summed in
    the same order, ties broken alike), masked or not, for any K and potentials."""
    g = fs.FieldGrid(7, 9)
    rng = np.random.default_rng(4)
    if case == "m1":
        model = fs.mrf.m1(g)
    elif case == "m2-k3":
        model = fs.mrf.m2(g, n_classes=3)
    elif case == "potts-k5-masked":
        mask = np.add.outer(np.arange(7), np.arange(9)) < 11
        model = fs.mrf.parametric(g, (0.1, -0.2, 0.3, 0.0, 0.5), 0.8, 0.4, "potts", mask=mask)
    else:
        model = fs.mrf.from_potentials(g, rng.normal(size=(4, 4)), rng.normal(size=(4, 4)), rng.normal(size=(63, 4)))
    for seed, count, sweeps in ((0, 1, 5), (3, 6, 20)):
        assert np.array_equal(model.sample(count, seed=seed, sweeps=sweeps),
                              _reference_sample(model, count, seed, sweeps))


def test_read_only_potentials_compile_nothing_new():
    """A model's arrays may be read-only (user potentials): the sampler copies them, so numba
    does not compile the kernel again in flight for their signature."""
    from fieldscout.mrf.gibbs import _redraw

    g = fs.FieldGrid(4, 5)
    fs.mrf.m1(g).sample(1, sweeps=1)
    known = len(_redraw.signatures)
    rng = np.random.default_rng(1)
    unary = rng.normal(size=(20, 4))
    model = fs.mrf.from_potentials(g, rng.normal(size=(4, 4)), rng.normal(size=(4, 4)), unary)
    model.sample(1, sweeps=1)
    assert len(_redraw.signatures) == known


def test_gibbs_marginals_match_exact_on_a_tiny_grid():
    g = fs.FieldGrid(3, 3)
    m = fs.mrf.m2(g, n_classes=3, beta_t=2.0, beta_o=0.5)
    fields = m.sample(4000, seed=2, sweeps=30)
    emp = np.stack([(fields.reshape(4000, -1) == k).mean(axis=0) for k in range(3)], axis=1)
    assert np.abs(emp - exact_marginals(m)).max() < 0.03


def test_bad_arguments():
    m = fs.mrf.m1(fs.FieldGrid(2, 2))
    with pytest.raises(ValueError, match="count"):
        m.sample(0)
    with pytest.raises(ValueError, match="sweeps"):
        m.sample(1, sweeps=-3)


def test_the_chain_has_settled_long_before_the_default_sweeps(paper_grid):
    """Statistics after 50 sweeps already match those after 300 (DEFAULT_SWEEPS is 200)."""
    m = fs.mrf.m2(paper_grid)
    early, late = m.sample(40, seed=8, sweeps=50), m.sample(40, seed=9, sweeps=300)
    for stat in (lambda x: np.mean(x[:, :, 1:] == x[:, :, :-1]), lambda x: np.mean(x[:, 1:] == x[:, :-1]),
                 lambda x: np.mean(x == 0)):
        assert abs(stat(early) - stat(late)) < 0.02
