"""The pictures: true scale where a field is drawable so, stretched (and said) where it is not."""

import numpy as np

from fieldscout import FieldGrid
from fieldscout.plotting import _draw_classes, new_figure


def _axes_for(grid):
    _fig, ax = new_figure()
    _draw_classes(ax, grid, np.zeros(grid.n_plots, dtype=int), 4)
    return ax


def test_a_long_strip_fills_the_axes_and_says_not_to_scale():
    strip = _axes_for(FieldGrid(1, 3000))
    assert strip.get_aspect() == "auto" and "not to scale" in strip.get_ylabel()
    assert "not to scale" not in strip.get_xlabel()
    tall = _axes_for(FieldGrid(3000, 1))
    assert tall.get_aspect() == "auto" and "not to scale" in tall.get_xlabel()


def test_ordinary_and_rectangular_plot_fields_stay_at_true_scale():
    for grid in (FieldGrid(17, 25), FieldGrid(67, 10, 1.8, 15.0)):  # the weed trial: 150 m x 121 m
        ax = _axes_for(grid)
        assert ax.get_aspect() != "auto" and "not to scale" not in ax.get_xlabel() + ax.get_ylabel()
