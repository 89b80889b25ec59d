"""The field as a regular grid of square plots.

A plot is identified everywhere inside fieldscout by its row-major flat index
``i = row * cols + col``; ``(row, col)`` pairs appear only at the edges (files, figures, messages).
Rows run along the tillage direction: two plots side by side in one row are "along rows"
neighbours, two plots one above the other are "across rows" neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = ["FieldGrid", "Metric"]

Metric = Literal["manhattan", "euclidean"]


@dataclass(frozen=True)
class FieldGrid:
    """A field of ``rows x cols`` square plots of side ``plot_size_m`` metres.

    Parameters
    ----------
    rows, cols : int
        Number of plot rows and columns, both >= 1.
    plot_size_m : float
        Side of one square plot in metres (the paper's 9 m^2 plots: 3.0).

    Examples
    --------
    >>> g = FieldGrid(2, 3)
    >>> g.n_plots, g.index(1, 2), g.rowcol(5)
    (6, 5, (1, 2))
    """

    rows: int
    cols: int
    plot_size_m: float = 3.0

    def __post_init__(self) -> None:
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise InputError(f"FieldGrid {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        size = self.plot_size_m
        if isinstance(size, bool) or not np.isfinite(size) or size <= 0:
            raise InputError(f"FieldGrid plot_size_m must be a positive number, got {size!r}")
        object.__setattr__(self, "plot_size_m", float(size))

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
        arr = np.asarray(plots)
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
        """Plot centres ``(x, y)`` in metres, x along columns, y along rows; shape ``(n, 2)``."""
        p = np.arange(self.n_plots) if plots is None else self.check_plots(np.atleast_1d(plots))
        r, c = np.divmod(p, self.cols)
        return np.stack([(c + 0.5) * self.plot_size_m, (r + 0.5) * self.plot_size_m], axis=1)

    def distance_m(self, a: ArrayLike, b: ArrayLike, metric: Metric = "manhattan") -> NDArray:
        """Distance in metres between plot centres (broadcasting ``a`` against ``b``)."""
        pa = self.check_plots(a)
        pb = self.check_plots(b)
        ra, ca = np.divmod(pa, self.cols)
        rb, cb = np.divmod(pb, self.cols)
        dr = np.abs(ra - rb).astype(float)
        dc = np.abs(ca - cb).astype(float)
        if metric == "manhattan":
            d = dr + dc
        elif metric == "euclidean":
            d = np.hypot(dr, dc)
        else:
            raise InputError(f"unknown metric {metric!r}; expected 'manhattan' or 'euclidean'")
        return d * self.plot_size_m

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
        """``(dr, dc)`` offsets of the plots within ``radius_m`` of a plot, shape ``(m, 2)``."""
        if not np.isfinite(radius_m) or radius_m < 0:
            raise InputError(f"radius_m must be a non-negative number, got {radius_m!r}")
        h = int(np.floor(radius_m / self.plot_size_m + 1e-9))
        dr, dc = np.mgrid[-h : h + 1, -h : h + 1]
        keep = np.hypot(dr, dc) * self.plot_size_m <= radius_m + 1e-9
        return np.stack([dr[keep], dc[keep]], axis=1).astype(np.int64)

    def window(self, plot: int, half: int) -> tuple[int, int, int, int]:
        """Row and column bounds ``(r0, r1, c0, c1)`` (half-open) of the square window of
        half-width ``half`` plots centred on ``plot``, clipped to the field."""
        r, c = self.rowcol(plot)
        return (max(r - half, 0), min(r + half + 1, self.rows),
                max(c - half, 0), min(c + half + 1, self.cols))
