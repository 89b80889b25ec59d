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
