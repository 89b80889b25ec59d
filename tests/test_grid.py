import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldscout import FieldGrid


def test_index_roundtrip_is_row_major():
    g = FieldGrid(3, 4)
    assert g.n_plots == 12
    assert g.index(0, 0) == 0 and g.index(1, 0) == 4 and g.index(2, 3) == 11
    assert g.rowcol(7) == (1, 3)
    r, c = g.rowcol(np.arange(12))
    assert np.array_equal(g.index(r, c), np.arange(12))


@given(st.integers(1, 30), st.integers(1, 30), st.data())
def test_rowcol_inverse_property(rows, cols, data):
    g = FieldGrid(rows, cols)
    p = data.draw(st.integers(0, g.n_plots - 1))
    assert g.index(*g.rowcol(p)) == p


def test_edges_split_by_direction():
    g = FieldGrid(2, 3)
    assert g.edges_along_rows().tolist() == [[0, 1], [1, 2], [3, 4], [4, 5]]
    assert g.edges_across_rows().tolist() == [[0, 3], [1, 4], [2, 5]]
    assert len(g.edges()) == 7


def test_neighbours_and_mask():
    g = FieldGrid(3, 3)
    assert g.neighbours(4).tolist() == [1, 3, 5, 7]
    assert g.neighbours(0).tolist() == [1, 3]
    assert np.flatnonzero(g.neighbour_mask([0])).tolist() == [0, 1, 3]


def test_distances_and_centres():
    g = FieldGrid(3, 4, plot_size_m=3.0)
    assert g.centres_m([0, 5]).tolist() == [[1.5, 1.5], [4.5, 4.5]]
    assert g.distance_m(0, 11) == pytest.approx(3 * (2 + 3))
    assert g.distance_m(0, 11, "euclidean") == pytest.approx(3 * np.hypot(2, 3))
    d = g.distance_matrix_m([0, 1, 5])
    assert d.shape == (3, 3) and np.allclose(d, d.T) and d[0, 2] == 6.0


def test_within_radius_matches_brute_force():
    g = FieldGrid(17, 25)
    plot = g.index(8, 12)
    got = set(g.within_radius(plot, 12.0).tolist())
    centres = g.centres_m()
    want = {i for i in range(g.n_plots) if np.hypot(*(centres[i] - centres[plot])) <= 12.0}
    assert got == want and len(got) == 49
    assert len(g.disk_offsets(12.0)) == 49


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"rows": 0, "cols": 3}, "rows"), ({"rows": 3, "cols": -2}, "cols"),
     ({"rows": 3, "cols": 3, "plot_size_m": 0.0}, "plot_size_m"),
     ({"rows": 3, "cols": 3, "plot_size_m": 1e308}, "at most 1000"),
     ({"rows": 2.5, "cols": 3}, "rows")],
)
def test_bad_sizes_name_the_value(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        FieldGrid(**kwargs)


def test_out_of_range_plot_is_named():
    g = FieldGrid(2, 2)
    with pytest.raises(ValueError, match="plot 4 is outside"):
        g.rowcol(4)
    with pytest.raises(ValueError, match="-1"):
        g.neighbours(-1)
    with pytest.raises(ValueError, match="radius"):
        g.within_radius(0, -1.0)
