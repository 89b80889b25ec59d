"""Maps a user would draw from the same photos without any model: the yardsticks of a campaign.

Two pure functions of the photos taken so far (plot -> class seen):

* :func:`commonest_class_map`: the commonest class among the photos, painted everywhere;
* :func:`nearest_neighbour_map`: each plot takes the class of the nearest photographed plot
  (Euclidean distance between plot centres, in metres), ties going to the lowest plot index.

:func:`baseline_curves` scores both after every photo of a mission, incrementally (one
vectorised pass over the plots per photo, never a loop over plots), and
:func:`true_commonest_share` is the reference a map must beat to say anything at all: the share
of the field's plots that painting it whole with its *true* commonest class gets right.

Plots outside the mask (not surveyed, outside the boundary) hold -1 in every map and are never
scored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .grid import FieldGrid

__all__ = ["baseline_curves", "commonest_class_map", "nearest_neighbour_map", "true_commonest_share"]

#: What a map holds outside the mask.
OUTSIDE = -1
#: Entries of the (rows, cols, observed columns) distance block of :func:`nearest_neighbour_map`
#: computed at once: 4 Mi int64 entries (32 MiB) bound its memory on any field size.
_BLOCK = 4 * 2**20


def _mask(grid: FieldGrid, mask: ArrayLike | None) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(grid.n_plots, dtype=bool)
    m = np.asarray(mask)
    if m.size != grid.n_plots:
        raise InputError(f"mask has {m.size} plots, the {grid.rows} x {grid.cols} grid {grid.n_plots}")
    return m.astype(bool).ravel()


def _photos(grid: FieldGrid, observed: Mapping[int, int], inside: NDArray[np.bool_],
            n_classes: int | None) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    if not isinstance(observed, Mapping):
        raise InputError(f"observed must map plot -> class seen, got {type(observed).__name__}")
    if not observed:
        raise InputError("no photos yet: a baseline map needs at least one observed plot")
    plots = grid.check_plots(np.fromiter(observed.keys(), dtype=np.float64, count=len(observed)), "observed plot")
    seen = np.fromiter(observed.values(), dtype=np.float64, count=len(observed))
    if not np.all(np.equal(np.mod(seen, 1), 0)) or seen.min() < 0:
        raise InputError(f"observed classes must be integers >= 0, got {seen[:5].tolist()}")
    classes = seen.astype(np.int64)
    if n_classes is not None and classes.max() >= n_classes:
        raise InputError(f"observed class {int(classes.max())} is outside 0..{n_classes - 1}")
    if not inside[plots].all():
        raise InputError(f"observed plot {int(plots[~inside[plots]][0])} lies outside the mask")
    return plots, classes


def commonest_class_map(grid: FieldGrid, observed: Mapping[int, int], n_classes: int,
                        mask: ArrayLike | None = None) -> NDArray[np.int64]:
    """The commonest class among the photos (ties: the lowest class), painted on every plot.

    Parameters
    ----------
    grid : FieldGrid
    observed : mapping plot -> class seen
        The photos so far (flat plot indices; with a noisy camera, the classes it reported).
    n_classes : int
        K; the classes seen must lie in 0..K-1.
    mask : array of bool, (N,) or (rows, cols), optional
        Plots inside the field; the others hold -1.

    Returns
    -------
    ndarray of int64, shape (rows, cols)

    Raises
    ------
    InputError
        No photo, a plot outside the grid or the mask, a class outside 0..K-1.

    See Also
    --------
    nearest_neighbour_map, true_commonest_share

    Examples
    --------
    >>> commonest_class_map(FieldGrid(2, 2), {0: 1, 3: 2, 1: 2}, 3).tolist()
    [[2, 2], [2, 2]]
    """
    if isinstance(n_classes, bool) or not isinstance(n_classes, int | np.integer) or n_classes < 1:
        raise InputError(f"n_classes must be a positive integer, got {n_classes!r}")
    inside = _mask(grid, mask)
    _, classes = _photos(grid, observed, inside, int(n_classes))
    mode = int(np.argmax(np.bincount(classes, minlength=int(n_classes))))  # argmax: lowest class on ties
    out = np.where(inside, mode, OUTSIDE).astype(np.int64)
    return out.reshape(grid.shape)


def nearest_neighbour_map(grid: FieldGrid, observed: Mapping[int, int],
                          mask: ArrayLike | None = None) -> NDArray[np.int64]:
    """Nearest-neighbour interpolation of the photos: every plot inside the mask takes the class
    of the photographed plot whose centre is nearest (Euclidean, metres); ties go to the lowest
    plot index.

    An exact separable distance transform in integer plot units (the grid's plots are square,
    so metres order the same way): first, per column, the nearest photographed row above or
    below each plot (running max / min of row indices); then, per plot, the minimum over the
    photographed columns of ``dc**2 + dr**2``, with the plot index folded into the key so that
    ties resolve to the lowest index. ``O(rows * cols * photographed columns)`` vectorised,
    in blocks of bounded memory.

    Parameters
    ----------
    grid : FieldGrid
    observed : mapping plot -> class seen
    mask : array of bool, (N,) or (rows, cols), optional
        Plots inside the field; the others hold -1 (photos must lie inside).

    Returns
    -------
    ndarray of int64, shape (rows, cols)

    Raises
    ------
    InputError
        No photo, a plot outside the grid or the mask, a negative class.

    See Also
    --------
    commonest_class_map

    Examples
    --------
    >>> nearest_neighbour_map(FieldGrid(1, 5), {0: 1, 4: 3}).tolist()  # plot 2 is a tie: plot 0 wins
    [[1, 1, 1, 3, 3]]
    """
    inside = _mask(grid, mask)
    plots, classes = _photos(grid, observed, inside, None)
    rows, cols = grid.shape
    seen: NDArray[np.int64] = np.full(grid.n_plots, -1, dtype=np.int64)
    seen[plots] = classes
    seen = seen.reshape(rows, cols)
    taken = seen >= 0
    # pass 1, along each column: the nearest photographed row at or above, and at or below
    r_idx = np.broadcast_to(np.arange(rows)[:, None], (rows, cols))
    up = np.maximum.accumulate(np.where(taken, r_idx, -rows - 1), axis=0)
    down = np.minimum.accumulate(np.where(taken, r_idx, 3 * rows + 1)[::-1], axis=0)[::-1]
    d_up, d_down = r_idx - up, down - r_idx
    pick_row = np.where(d_up <= d_down, up, down)  # a tie: the row above has the lower index
    col_ok = taken.any(axis=0)
    cc = np.flatnonzero(col_ok)                                    # photographed columns
    g2 = (np.minimum(d_up, d_down)[:, cc] ** 2).astype(np.int64)   # (rows, n_cc)
    src = pick_row[:, cc] * cols + cc[None, :]                     # flat index of that photo
    dc2 = ((np.arange(cols)[:, None] - cc[None, :]) ** 2).astype(np.int64)  # (cols, n_cc)
    n = grid.n_plots
    best = np.empty((rows, cols), dtype=np.int64)
    step = max(1, _BLOCK // max(1, cols * cc.size))
    if not grid.is_square:  # squared metres: a plot's length along the rows, its width across them
        g2m, dc2m = g2 * grid.plot_width_m ** 2, dc2 * grid.plot_length_m ** 2
    for r0 in range(0, rows, step):  # blocks of rows: memory stays bounded on any field
        r1 = min(rows, r0 + step)
        if grid.is_square:
            # key = squared distance * N + photo index: its minimum is the nearest, lowest index on ties
            key = (dc2[None, :, :] + g2[r0:r1, None, :]) * n + src[r0:r1, None, :]
            best[r0:r1] = key.min(axis=2) % n
        else:
            d2 = dc2m[None, :, :] + g2m[r0:r1, None, :]
            near = d2 == d2.min(axis=2, keepdims=True)
            best[r0:r1] = np.where(near, src[r0:r1, None, :], n).min(axis=2)
    out = seen.ravel()[best.ravel()]
    return np.where(inside, out, OUTSIDE).reshape(grid.shape)


def true_commonest_share(truth: ArrayLike, mask: ArrayLike | None = None) -> float:
    """The share of plots inside ``mask`` that painting the field with its true commonest class
    gets right (the CES of the best constant map: a reference line, not a strategy).

    >>> true_commonest_share([[0, 1], [1, 2]])
    0.5
    """
    t = np.asarray(truth).ravel()
    m = np.ones(t.size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).ravel()
    if m.size != t.size:
        raise InputError(f"mask has {m.size} plots, the truth {t.size}")
    known = t[m]
    if known.size == 0:
        raise InputError("the mask leaves no plot to score")
    if known.min() < 0:
        raise InputError("truth classes inside the mask must be >= 0")
    return float(np.bincount(known.astype(np.int64)).max() / known.size)


def baseline_curves(grid: FieldGrid, path: Sequence[int], seen: Sequence[int], truth: ArrayLike,
                    n_classes: int, mask: ArrayLike | None = None) -> dict[str, list[float | None]]:
    """CES of both baselines after each photo of a mission, index 0 = before the first photo.

    The same maps as :func:`commonest_class_map` and :func:`nearest_neighbour_map` on the first
    ``k`` photos (tests check it at every step), kept up to date photo by photo: a photo
    changes the nearest-neighbour class of the plots it is nearer to (or as near, with a lower
    index), one vectorised comparison over the plots.

    Parameters
    ----------
    grid : FieldGrid
    path : sequence of int
        Plots photographed, in order.
    seen : sequence of int
        The class the camera reported for each (the truth with an exact camera).
    truth : array (rows, cols)
        The field the maps are scored against (inside ``mask``).
    n_classes : int
    mask : array of bool, optional

    Returns
    -------
    dict
        ``"commonest_ces"`` and ``"nn_ces"``: lists of ``len(path) + 1`` entries, the first
        ``None`` (no photo, no baseline map).
    """
    inside = _mask(grid, mask)
    t = np.asarray(truth).ravel().astype(np.int64)
    if t.size != grid.n_plots:
        raise InputError(f"truth has {t.size} plots, the grid {grid.n_plots}")
    p_arr = grid.check_plots(np.asarray(list(path), dtype=np.int64).reshape(-1), "photographed plot")
    s_arr = np.asarray(list(seen), dtype=np.int64).reshape(-1)
    if p_arr.shape != s_arr.shape:
        raise InputError(f"path has {p_arr.size} plots but {s_arr.size} classes seen")
    if s_arr.size and (s_arr.min() < 0 or s_arr.max() >= n_classes):
        raise InputError(f"classes seen must lie in 0..{n_classes - 1}")
    n_in = int(inside.sum())
    if n_in == 0:
        raise InputError("the mask leaves no plot to score")
    shares = np.bincount(t[inside], minlength=n_classes)[:n_classes] / n_in
    r, c = np.divmod(np.arange(grid.n_plots), grid.cols)
    square = grid.is_square
    w2, l2 = grid.plot_width_m ** 2, grid.plot_length_m ** 2
    best_d2 = (np.full(grid.n_plots, np.iinfo(np.int64).max, dtype=np.int64) if square
               else np.full(grid.n_plots, np.inf))
    best_src = np.full(grid.n_plots, grid.n_plots, dtype=np.int64)
    best_cls = np.full(grid.n_plots, -1, dtype=np.int64)
    counts = np.zeros(n_classes, dtype=np.int64)
    right = (t == best_cls) & inside
    commonest: list[float | None] = [None]
    nn: list[float | None] = [None]
    for p, k in zip(p_arr.tolist(), s_arr.tolist(), strict=True):  # a loop over photos, not plots
        counts[k] += 1
        commonest.append(round(float(shares[int(np.argmax(counts))]), 6))
        pr, pc = divmod(p, grid.cols)
        # squared plot offsets on square plots, squared metres (as nearest_neighbour_map) otherwise
        d2 = (r - pr) ** 2 + (c - pc) ** 2 if square else (c - pc) ** 2 * l2 + (r - pr) ** 2 * w2
        nearer = (d2 < best_d2) | ((d2 == best_d2) & (p < best_src))
        best_d2[nearer] = d2[nearer]
        best_src[nearer] = p
        best_cls[nearer] = k
        right[nearer] = (t[nearer] == k) & inside[nearer]
        nn.append(round(float(right.sum() / n_in), 6))
    return {"commonest_ces": commonest, "nn_ces": nn}
