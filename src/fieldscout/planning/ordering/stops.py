"""The ordering problem: a shortest path from node 0 through every node (an open-path TSP,
optionally with a fixed last node, or a closed tour back to node 0).

The distances come either as a matrix or as coordinates with a metric; the large-n engine works
from coordinates (a 5000-stop matrix would take 200 MB), the small-n engines from the matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from ...grid import Metric

__all__ = ["Stops", "path_length"]


@dataclass(frozen=True, eq=False)
class Stops:
    """Nodes ``0 .. m-1`` to visit, starting at node 0.

    Parameters
    ----------
    dist : ndarray (m, m), optional
        Symmetric distances. Give this or ``xy``.
    xy : ndarray (m, 2), optional
        Coordinates (metres); distances follow ``metric``.
    metric : {"manhattan", "euclidean"}
        How distances follow from ``xy``.
    end : int, optional
        The node the path must finish at (0 for a closed tour back to the start); by default the
        path ends wherever is shortest.

    Both arrays are stored read-only.
    """

    dist: NDArray[np.float64] | None = None
    xy: NDArray[np.float64] | None = None
    metric: Metric = "manhattan"
    end: int | None = None

    def __post_init__(self) -> None:
        if (self.dist is None) == (self.xy is None):
            raise InputError("Stops needs exactly one of a distance matrix (dist) or coordinates (xy)")
        if self.dist is not None:
            d = np.array(self.dist, dtype=np.float64)  # a private copy, made read-only below
            if d.ndim != 2 or d.shape[0] != d.shape[1]:
                raise InputError(f"dist must be a square matrix, got shape {d.shape}")
            d.flags.writeable = False
            object.__setattr__(self, "dist", d)
        else:
            xy = np.array(self.xy, dtype=np.float64)
            if xy.ndim != 2 or xy.shape[1] != 2:
                raise InputError(f"xy must have shape (m, 2), got {xy.shape}")
            xy.flags.writeable = False
            object.__setattr__(self, "xy", xy)
        if self.metric not in ("manhattan", "euclidean"):
            raise InputError(f"metric must be 'manhattan' or 'euclidean', got {self.metric!r}")
        if self.end is not None:
            end = int(self.end)
            if not 0 <= end < max(self.m, 1):
                raise InputError(f"end node {end} is not among the {self.m} stops")
            object.__setattr__(self, "end", end)

    @property
    def m(self) -> int:
        """Number of nodes, the start included."""
        arr = self.dist if self.dist is not None else self.xy
        assert arr is not None  # __post_init__ checked that one of the two is given
        return int(arr.shape[0])

    @property
    def middle(self) -> list[int]:
        """The nodes whose place in the path is free: all but the start and a fixed end."""
        return [v for v in range(1, self.m) if v != self.end]

    @cached_property
    def matrix(self) -> NDArray[np.float64]:
        """The distance matrix, computed from ``xy`` on first use when not given."""
        if self.dist is not None:
            return self.dist
        assert self.xy is not None  # one of the two is given
        dx = np.abs(self.xy[:, None, 0] - self.xy[None, :, 0])
        dy = np.abs(self.xy[:, None, 1] - self.xy[None, :, 1])
        d = np.hypot(dx, dy) if self.metric == "euclidean" else dx + dy
        d.flags.writeable = False
        return d

    def length(self, path: list[int] | NDArray[np.int64]) -> float:
        """Length of ``path`` (a closed tour, ``end == 0``, counts its way back to node 0)."""
        p = np.asarray(path, dtype=np.int64)
        if self.end == 0 and len(p) > 1:
            p = np.append(p, 0)
        if len(p) < 2:
            return 0.0
        if self.dist is not None:
            return float(self.dist[p[:-1], p[1:]].sum())
        assert self.xy is not None  # one of the two is given
        d = np.abs(self.xy[p[:-1]] - self.xy[p[1:]])
        return float((np.hypot(d[:, 0], d[:, 1]) if self.metric == "euclidean" else d.sum(axis=1)).sum())


def path_length(dist: NDArray[np.float64], path: NDArray[np.int64] | list[int]) -> float:
    """Sum of ``dist`` along consecutive nodes of ``path``."""
    p = np.asarray(path, dtype=np.int64)
    return float(dist[p[:-1], p[1:]].sum()) if len(p) > 1 else 0.0
