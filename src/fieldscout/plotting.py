"""Figures: fields, estimated maps, uncertainty and flown paths, written as PNG files.

Figures are drawn on :class:`matplotlib.figure.Figure` objects directly, never through pyplot:
importing fieldscout does not switch the user's matplotlib backend, and no window opens.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import cast

import matplotlib
import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ._io import open_output
from .grid import FieldGrid

__all__ = ["new_figure", "plot_class_map", "plot_path", "plot_scalar_map", "save_figure"]


def new_figure(figsize: tuple[float, float] = (7, 5), ncols: int = 1):
    """A figure and its axes, with no pyplot state."""
    fig = Figure(figsize=figsize)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, (axes[0] if ncols == 1 else axes)


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Save as PNG without following a symlink at ``path``."""
    with open_output(path, "wb") as fh:
        fig.savefig(fh, dpi=dpi, format="png")
    return Path(path)

_CLASS_COLOURS = ["#f7fcb9", "#addd8e", "#41ab5d", "#005a32", "#00331c", "#001a0e"]


def _class_cmap(k: int) -> tuple[ListedColormap, BoundaryNorm]:
    colours = (_CLASS_COLOURS[:k] if k <= len(_CLASS_COLOURS)
               else cast(ListedColormap, matplotlib.colormaps["viridis"]).resampled(k).colors)
    return ListedColormap(colours), BoundaryNorm(np.arange(k + 1) - 0.5, k)


def _extent(grid: FieldGrid) -> list[float]:
    return [0, grid.cols * grid.plot_length_m, grid.rows * grid.plot_width_m, 0]  # true aspect on any plots


#: Beyond this ratio of the field's long side to its short side a map is stretched to fill the
#: axes (a 1 x 3000 strip at true scale is a hairline); the short axis says "not to scale".
MAX_TRUE_ASPECT = 8.0


def _label_axes(ax, grid: FieldGrid) -> None:
    x_m, y_m = grid.cols * grid.plot_length_m, grid.rows * grid.plot_width_m
    stretched = max(x_m, y_m) > MAX_TRUE_ASPECT * min(x_m, y_m)
    if stretched:
        ax.set_aspect("auto")
    ax.set_xlabel("x (m, along rows)" + (", not to scale" if stretched and x_m < y_m else ""))
    ax.set_ylabel("y (m" + (", not to scale)" if stretched and y_m <= x_m else ")"))


def _draw_classes(ax, grid: FieldGrid, classes: ArrayLike, n_classes: int, mask: ArrayLike | None = None):
    cmap, norm = _class_cmap(n_classes)
    data = np.asarray(classes).reshape(grid.shape)
    if mask is not None:  # plots outside the field stay blank
        data = np.ma.masked_where(~np.asarray(mask, dtype=bool).reshape(grid.shape), data)
    img = ax.imshow(data, cmap=cmap, norm=norm,
                    extent=_extent(grid), interpolation="nearest")
    cb = ax.figure.colorbar(img, ax=ax, ticks=range(n_classes), fraction=0.046, pad=0.04)
    cb.ax.set_yticklabels([f"class {k + 1}" for k in range(n_classes)])  # people count from 1
    _label_axes(ax, grid)
    return img


def plot_class_map(classes: ArrayLike, grid: FieldGrid, n_classes: int, path: str | Path,
                   title: str = "", mask: ArrayLike | None = None) -> Path:
    """Draw a map of abundance classes (0..K-1, shown as "class 1..K") to ``path``."""
    fig, ax = new_figure()
    _draw_classes(ax, grid, classes, n_classes, mask)
    ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_scalar_map(values: ArrayLike, grid: FieldGrid, path: str | Path, title: str = "",
                    label: str = "", vmin: float | None = None, vmax: float | None = None) -> Path:
    """Draw one number per plot (e.g. uncertainty 1 - max marginal) to ``path``."""
    fig, ax = new_figure()
    img = ax.imshow(np.asarray(values, dtype=float).reshape(grid.shape), cmap="magma",
                    extent=_extent(grid), interpolation="nearest", vmin=vmin, vmax=vmax)
    fig.colorbar(img, ax=ax, fraction=0.046, pad=0.04, label=label)
    ax.set_title(title)
    _label_axes(ax, grid)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_path(classes: ArrayLike, grid: FieldGrid, n_classes: int, start: int,
              observed: Sequence[int], path: str | Path, title: str = "",
              waypoints: Sequence[int] | None = None, mask: ArrayLike | None = None) -> Path:
    """The flown route over a class map, like the paper's Fig. 5: the square is the start,
    circles the observations, the stroke darkening as the mission advances."""
    fig, ax = new_figure()
    _draw_classes(ax, grid, classes, n_classes, mask)
    route = [start, *(waypoints if waypoints is not None else observed)]
    xy = grid.centres_m(route)
    n = len(xy) - 1
    for t in range(n):
        a = 0.15 + 0.85 * (t + 1) / max(n, 1)
        ax.plot(xy[t : t + 2, 0], xy[t : t + 2, 1], color="#c51b8a", alpha=a, lw=1.6)
    if observed:
        oxy = grid.centres_m(list(observed))
        ax.scatter(oxy[:, 0], oxy[:, 1], s=22, facecolors="none", edgecolors="#7a0177", lw=1.2,
                   label="observation")
    sxy = grid.centres_m([start])
    ax.scatter(sxy[:, 0], sxy[:, 1], marker="s", s=70, color="#e31a1c", label="start", zorder=5)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
