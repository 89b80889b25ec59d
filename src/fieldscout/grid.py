"""The field as a regular grid of plots, square or rectangular.

A plot is identified everywhere inside fieldscout by its row-major flat index
``i = row * cols + col``; ``(row, col)`` pairs appear only at the edges (files, figures, messages).
Rows run along the tillage direction: two plots side by side in one row are "along rows"
neighbours, two plots one above the other are "across rows" neighbours.

Axes and plot sizes (the convention of :mod:`fieldscout.fields` and :mod:`fieldscout.geo`):
x runs along the rows (increasing column, the tillage direction), y across them (increasing row).
A plot's **length** is its extent along the rows, x: the spacing from one column to the next;
its **width** is its extent across the rows, y: the spacing from one row to the next. A field
trial's 15 m x 1.8 m drill plots laid side by side across the rows are
``FieldGrid(rows, cols, 1.8, plot_length_m=15.0)``: width 1.8 m, length 15 m. Square plots
(``plot_length_m=None``, the default) have both equal to ``plot_size_m``.

Everything metric (centres, distances, the disk of a radius in metres) uses the size along
each axis; the plot graph (neighbours, edges, windows in plots) does not depend on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = ["MAX_PLOT_SIDE_M", "FieldGrid", "Metric"]

Metric = Literal["manhattan", "euclidean"]


#: The largest plot side accepted, in metres: a plot is what one photo classifies (field trials
#: use 1-15 m), and sides far beyond it overflow the distances' squares.
MAX_PLOT_SIDE_M = 1000.0


def _size(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not np.isfinite(value) or not 0 < value <= MAX_PLOT_SIDE_M:
        raise InputError(f"FieldGrid {name} must be a positive number of metres, at most {MAX_PLOT_SIDE_M:g}; "
                         f"got {value!r}")
    return float(value)

if TYPE_CHECKING:

    class _LengthField:
        """How type checkers see :attr:`FieldGrid.plot_length_m` (nothing of it exists at run time):
        the constructor takes a number or ``None`` (square plots); reading it always gives a number."""

        @overload
        def __get__(self, obj: None, owner: type) -> _LengthField: ...
        @overload
        def __get__(self, obj: object, owner: type) -> float: ...
        def __get__(self, obj: object, owner: type) -> float | _LengthField: ...
        def __set__(self, obj: object, value: float | None) -> None: ...


@dataclass(frozen=True)
class FieldGrid:
    """A field of ``rows x cols`` plots, square (side ``plot_size_m``) or rectangular.

    Parameters
    ----------
    rows, cols : int
        Number of plot rows and columns, both >= 1.
    plot_size_m : float
        Side of one square plot in metres (the paper's 9 m^2 plots: 3.0); with ``plot_length_m``,
        the plot's width: its extent across the rows (y, from one row to the next).
    plot_length_m : float, optional
        The plot's extent along the rows (x, from one column to the next); default
        ``plot_size_m`` (square plots). After construction it is always a number.

    Examples
    --------
    >>> g = FieldGrid(2, 3)
    >>> g.n_plots, g.index(1, 2), g.rowcol(5)
    (6, 5, (1, 2))
    >>> trial = FieldGrid(67, 10, 1.8, plot_length_m=15.0)   # 15 m x 1.8 m drill plots
    >>> trial.plot_width_m, trial.plot_length_m, trial.centres_m([11]).tolist()
    (1.8, 15.0, [[22.5, 2.7]])
    """

    rows: int
    cols: int
    plot_size_m: float = 3.0
    if TYPE_CHECKING:
        plot_length_m: _LengthField = _LengthField()
    else:
        plot_length_m: float | None = None  # None: square, set to plot_size_m in __post_init__

    def __post_init__(self) -> None:
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise InputError(f"FieldGrid {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        size = _size(self.plot_size_m, "plot_size_m")
        object.__setattr__(self, "plot_size_m", size)
        length = size if self.plot_length_m is None else _size(self.plot_length_m, "plot_length_m")
        object.__setattr__(self, "plot_length_m", length)

    def __repr__(self) -> str:
        extra = "" if self.is_square else f", plot_length_m={self.plot_length_m!r}"
        return f"FieldGrid(rows={self.rows!r}, cols={self.cols!r}, plot_size_m={self.plot_size_m!r}{extra})"

    # ------------------------------------------------------------------ sizes
    @property
    def plot_width_m(self) -> float:
        """A plot's extent across the rows (y, from one row to the next): ``plot_size_m``."""
        return self.plot_size_m

    @property
    def is_square(self) -> bool:
        """Whether the plots are square (width == length)."""
        return self.plot_length_m == self.plot_size_m

    @property
    def spacing_m(self) -> tuple[float, float]:
        """``(x, y)`` spacing of the plot centres: ``(plot_length_m, plot_width_m)``."""
        return (self.plot_length_m, self.plot_size_m)

    @property
    def shortest_side_m(self) -> float:
        """The shorter of a plot's sides (its side when square)."""
        return min(self.plot_size_m, self.plot_length_m)

    # ----------------------------------------------------------------- identity
    @property
    def n_plots(self) -> int:
        """Number of plots N = rows * cols."""
        return self.rows * self.cols

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``, the shape of a map array."""
        return (self.rows, self.cols)

    def check_plots(self, plots: ArrayLike, what: str = "plot") -> NDArray[np.int64]:
        """Return ``plots`` as an int64 array, raising ``ValueError`` naming any out-of-range one."""
        if type(plots) is int and 0 <= plots < self.n_plots:
            # the common case, a single plot (thousands of calls a mission): skip the array checks
            return np.array(plots, dtype=np.int64)
        arr = np.asarray(plots)
        if arr.dtype.kind in "iu" and arr.size:
            arr = arr.astype(np.int64)  # a copy: callers may write to what they get
            if 0 <= arr.min() and arr.max() < self.n_plots:
                return arr
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            if not np.all(np.equal(np.mod(arr, 1), 0)):
                raise InputError(f"{what} indices must be integers, got {arr.ravel()[:5]!r}")
        arr = arr.astype(np.int64)
        bad = (arr < 0) | (arr >= self.n_plots)
        if np.any(bad):
            raise InputError(
                f"{what} {int(arr[bad].ravel()[0])} is outside the {self.rows} x {self.cols} grid "
                f"(valid indices 0..{self.n_plots - 1})"
            )
        return arr

    @overload
    def index(self, row: int, col: int) -> int: ...
    @overload
    def index(self, row: ArrayLike, col: ArrayLike) -> int | NDArray[np.int64]: ...
    def index(self, row: ArrayLike, col: ArrayLike) -> int | NDArray[np.int64]:
        """Flat index of the plot at ``(row, col)``; arrays give arrays."""
        r = np.asarray(row, dtype=np.int64)
        c = np.asarray(col, dtype=np.int64)
        if np.any((r < 0) | (r >= self.rows)):
            raise InputError(f"row {r!r} is outside 0..{self.rows - 1}")
        if np.any((c < 0) | (c >= self.cols)):
            raise InputError(f"col {c!r} is outside 0..{self.cols - 1}")
        out = r * self.cols + c
        return int(out) if out.ndim == 0 else out

    @overload
    def rowcol(self, plot: int) -> tuple[int, int]: ...
    @overload
    def rowcol(self, plot: ArrayLike) -> tuple[int, int] | tuple[NDArray, NDArray]: ...
    def rowcol(self, plot: ArrayLike) -> tuple[int, int] | tuple[NDArray, NDArray]:
        """``(row, col)`` of a flat index; arrays give a pair of arrays."""
        p = self.check_plots(plot)
        r, c = np.divmod(p, self.cols)
        if p.ndim == 0:
            return int(r), int(c)
        return r, c

    # -------------------------------------------------------------- neighbours
    def edges_along_rows(self) -> NDArray[np.int64]:
        """Horizontal neighbour pairs ``(left, right)``, shape ``(rows * (cols - 1), 2)``.

        These are the tillage-direction edges (M2's ``beta_t``).
        """
        idx = np.arange(self.n_plots).reshape(self.shape)
        return np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)

    def edges_across_rows(self) -> NDArray[np.int64]:
        """Vertical neighbour pairs ``(up, down)``, shape ``((rows - 1) * cols, 2)`` (M2's ``beta_o``)."""
        idx = np.arange(self.n_plots).reshape(self.shape)
        return np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1)

    def edges(self) -> NDArray[np.int64]:
        """All 4-neighbour pairs, along rows first, shape ``(E, 2)``."""
        return np.concatenate([self.edges_along_rows(), self.edges_across_rows()])

    def neighbours(self, plot: int) -> NDArray[np.int64]:
        """The (up to 4) plots sharing a side with ``plot``, in increasing index order."""
        r, c = self.rowcol(plot)
        cand = [(r - 1, c), (r, c - 1), (r, c + 1), (r + 1, c)]
        return np.array(
            [rr * self.cols + cc for rr, cc in cand if 0 <= rr < self.rows and 0 <= cc < self.cols],
            dtype=np.int64,
        )

    def neighbour_mask(self, plots: ArrayLike) -> NDArray[np.bool_]:
        """Boolean ``(N,)`` mask of ``plots`` and their 4-neighbours."""
        p = self.check_plots(np.atleast_1d(plots))
        m = np.zeros(self.shape, dtype=bool)
        r, c = np.divmod(p, self.cols)
        m[r, c] = True
        m[np.maximum(r - 1, 0), c] = True
        m[np.minimum(r + 1, self.rows - 1), c] = True
        m[r, np.maximum(c - 1, 0)] = True
        m[r, np.minimum(c + 1, self.cols - 1)] = True
        return m.ravel()

    # ---------------------------------------------------------------- geometry
    def centres_m(self, plots: ArrayLike | None = None) -> NDArray[np.float64]:
        """Plot centres ``(x, y)`` in metres, x along the rows (increasing column, ``plot_length_m``
        apart), y across them (increasing row, ``plot_width_m`` apart); shape ``(n, 2)``."""
        p = np.arange(self.n_plots) if plots is None else self.check_plots(np.atleast_1d(plots))
        r, c = np.divmod(p, self.cols)
        return np.stack([(c + 0.5) * self.plot_length_m, (r + 0.5) * self.plot_size_m], axis=1)

    def steps(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
        """Adjacent-plot moves between ``a`` and ``b`` (the Manhattan distance in plots, whatever
        their size; broadcasting): 1 for 4-neighbours."""
        ra, ca = np.divmod(self.check_plots(a), self.cols)
        rb, cb = np.divmod(self.check_plots(b), self.cols)
        return np.abs(ra - rb) + np.abs(ca - cb)

    def distance_m(self, a: ArrayLike, b: ArrayLike, metric: Metric = "manhattan") -> NDArray:
        """Distance in metres between plot centres (broadcasting ``a`` against ``b``)."""
        pa = self.check_plots(a)
        pb = self.check_plots(b)
        ra, ca = np.divmod(pa, self.cols)
        rb, cb = np.divmod(pb, self.cols)
        dr = np.abs(ra - rb).astype(float)
        dc = np.abs(ca - cb).astype(float)
        if metric not in ("manhattan", "euclidean"):
            raise InputError(f"unknown metric {metric!r}; expected 'manhattan' or 'euclidean'")
        if self.is_square:  # kept as it always was: the same floating-point results
            return (dr + dc if metric == "manhattan" else np.hypot(dr, dc)) * self.plot_size_m
        dy, dx = dr * self.plot_size_m, dc * self.plot_length_m
        return dx + dy if metric == "manhattan" else np.hypot(dx, dy)

    def offset_distances_m(self, metric: Metric = "manhattan") -> NDArray:
        """``table[dr, dc]``: the distance between two plots ``dr`` rows and ``dc`` columns apart,
        shape ``(rows, cols)``. A distance depends only on the offsets, so this holds every value
        :meth:`distance_m` returns, bit for bit (its distances from plot 0): look-ups in it
        replace many calls."""
        return self.distance_m(0, np.arange(self.n_plots), metric).reshape(self.shape)

    def distance_matrix_m(self, plots: ArrayLike, metric: Metric = "manhattan") -> NDArray:
        """Pairwise distances in metres among ``plots``, shape ``(n, n)``."""
        p = self.check_plots(np.atleast_1d(plots))
        return self.distance_m(p[:, None], p[None, :], metric)

    def within_radius(self, plot: int, radius_m: float) -> NDArray[np.int64]:
        """Plots whose centre lies within ``radius_m`` (Euclidean) of ``plot``'s centre, itself included."""
        if not np.isfinite(radius_m) or radius_m < 0:
            raise InputError(f"radius_m must be a non-negative number, got {radius_m!r}")
        d = self.distance_m(plot, np.arange(self.n_plots), "euclidean")
        return np.flatnonzero(d <= radius_m + 1e-9)

    def disk_offsets(self, radius_m: float) -> NDArray[np.int64]:
        """``(dr, dc)`` offsets of the plots whose centre lies within ``radius_m`` (Euclidean, in
        metres) of a plot's, shape ``(m, 2)``: a disk of plots when they are square, an ellipse
        of plots (longer across the rows when the plots are long) otherwise."""
        if not np.isfinite(radius_m) or radius_m < 0:
            raise InputError(f"radius_m must be a non-negative number, got {radius_m!r}")
        h_r = int(np.floor(radius_m / self.plot_size_m + 1e-9))
        h_c = int(np.floor(radius_m / self.plot_length_m + 1e-9))
        dr, dc = np.mgrid[-h_r : h_r + 1, -h_c : h_c + 1]
        if self.is_square:
            keep = np.hypot(dr, dc) * self.plot_size_m <= radius_m + 1e-9
        else:
            keep = np.hypot(dr * self.plot_size_m, dc * self.plot_length_m) <= radius_m + 1e-9
        return np.stack([dr[keep], dc[keep]], axis=1).astype(np.int64)

    def window(self, plot: int, half: int) -> tuple[int, int, int, int]:
        """Row and column bounds ``(r0, r1, c0, c1)`` (half-open) of the square window of
        half-width ``half`` plots centred on ``plot``, clipped to the field."""
        r, c = self.rowcol(plot)
        return (max(r - half, 0), min(r + half + 1, self.rows),
                max(c - half, 0), min(c + half + 1, self.cols))
