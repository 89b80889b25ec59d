import numpy as np
import pytest

import fieldscout as fs
from fieldscout.mrf import from_potentials


def test_m1_potentials_match_the_paper():
    m = fs.mrf.m1(fs.FieldGrid(3, 3), n_classes=4, beta=2.0)
    d = np.abs(np.subtract.outer(np.arange(4), np.arange(4)))
    assert np.allclose(m.log_along, 2.0 * (1 - d / 4))
    assert np.allclose(m.log_across, m.log_along)
    assert np.all(m.log_unary == 0)


def test_m2_is_anisotropic_along_rows():
    m = fs.mrf.m2(fs.FieldGrid(3, 3), beta_t=4.0, beta_o=1.0)
    assert m.log_along[0, 0] == 4.0 and m.log_across[0, 0] == 1.0
    assert m.log_along[0, 3] == pytest.approx(1.0) and m.log_across[0, 3] == pytest.approx(0.25)


def test_potentials_are_read_only():
    m = fs.mrf.m1(fs.FieldGrid(2, 2))
    with pytest.raises(ValueError):
        m.log_along[0, 0] = 9.0


def test_log_score_counts_each_edge_once():
    g = fs.FieldGrid(2, 2)
    m = fs.mrf.m2(g, n_classes=2, beta_t=1.0, beta_o=3.0)
    x = np.array([[0, 0], [0, 1]])
    # along: (0,0) -> 1.0, (0,1) -> 0.5 ; across: (0,0) -> 3.0, (0,1) -> 1.5
    assert m.log_score(x) == pytest.approx(1.0 + 0.5 + 3.0 + 1.5)


@pytest.mark.parametrize(
    ("call", "needle"),
    [(lambda g: from_potentials(g, np.zeros((3, 4))), "square"),
     (lambda g: from_potentials(g, np.zeros((3, 3)), np.zeros((2, 2))), "log_across"),
     (lambda g: from_potentials(g, np.zeros((2, 2)), log_unary=np.zeros((5, 2))), "log_unary"),
     (lambda g: fs.mrf.m1(g, n_classes=1), "n_classes"),
     (lambda g: fs.mrf.m1(g, beta=float("nan")), "beta")],
)
def test_bad_potentials_are_rejected(call, needle):
    with pytest.raises(ValueError, match=needle):
        call(fs.FieldGrid(2, 2))


def test_a_mask_of_another_shape_or_values_is_refused():
    grid = fs.FieldGrid(8, 10)
    inside = np.ones((8, 10), bool)
    inside[7, :3] = False
    assert np.array_equal(fs.mrf.m1(grid, mask=inside).mask, inside.ravel())  # as the grid, or flat
    assert np.array_equal(fs.mrf.m1(grid, mask=inside.ravel().astype(int)).mask, inside.ravel())
    for bad, says in ((np.ones((10, 8)), r"shape \(10, 8\); the grid is 8 x 10"), (np.full(80, 0.3), "booleans"),
                      (np.full(80, np.nan), "booleans"), (np.ones(81, bool), r"shape \(81,\)")):
        with pytest.raises(fs.InputError, match=says):
            fs.mrf.m1(grid, mask=bad)
    with pytest.raises(fs.InputError, match="the grid is 8 x 10"):
        fs.mrf.fit_full_map(grid, np.zeros((8, 10), int), np.ones((10, 8), bool))


@pytest.mark.parametrize(("kwargs", "says"), [({"n_classes": 2.5}, "n_classes"), ({"n_classes": "4"}, "n_classes"),
                                              ({"beta": "2"}, "beta"), ({"beta": -1.0}, "beta must be a number >= 0")])
def test_the_papers_models_name_a_bad_setting(kwargs, says):
    with pytest.raises(fs.InputError, match=says):
        fs.mrf.m1(fs.FieldGrid(3, 3), **kwargs)


def test_bad_arguments_name_themselves():
    from fieldscout.mrf import bethe_log_evidence, predictive_log_evidence

    with pytest.raises(fs.InputError, match="grid must be a FieldGrid"):
        fs.mrf.m1(None)
    model = fs.mrf.m1(fs.FieldGrid(4, 5))
    for call, says in ((lambda: bethe_log_evidence(model, {0: 1}, gradient="y"), "gradient must be True or False"),
                       (lambda: bethe_log_evidence(model, {0: 1}, bp_max_iters=0), "bp_max_iters"),
                       (lambda: predictive_log_evidence(model, {0: 1}, pass_tol=0), "pass_tol must be a number > 0"),
                       (lambda: model.posterior({0: 1}).observe({3: 1}, local_half=-2), "local_half must be")):
        with pytest.raises(fs.InputError, match=says):
            call()
