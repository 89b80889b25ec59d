"""Systematic designs planned for the whole budget: the honest ``lattice`` baseline.

Today's ``lattice`` flies the densest *whole* design of a short list that fits the budget; at a
tight budget that is a sparse grid which leaves much of the budget unused. This module finds
instead the best systematic design *for that budget*:

1. :func:`candidate_designs`: a catalogue of line designs. A design is ``n`` parallel lines
   (rows, i.e. along the tillage direction, or columns, across it) spread evenly over the
   field, with every ``s``-th plot of each line observed, optionally staggered by half a step
   on every other line. It holds every-k-th row / column (``s = 1``), square grids and
   quincunxes of any spacing, the checkerboard, and today's ten lattices under their names.
2. :func:`fit_to_budget`: a design's plots in flight order (serpentine from the start side,
   or out-and-back, which ends near the launch plot), flown the way the mission flies a plan
   (a plot whose leg, photo and return reserve no longer fit is skipped), then topped up with
   skipped plots until not one more fits. Budget accounting is the mission's, bit for bit.
3. :func:`best_design`: the fitted design whose MPM map has the highest expected CES under
   the prior, estimated on fields sampled from the model; cached per mission key.

Ranking rule
------------
Expected CES under the prior is the quantity the baseline is judged by, so designs are ranked
by it directly, estimated on ``samples`` fields drawn from the model (the same fields for
every design, so the comparison is paired). For each field the map is the MPM of
``model.posterior({plot: field[plot] for plot in plots})`` and its *expected* CES given those
observations is the paper's utility (Eq. 2) divided by N, the posterior probability that each
MPM class is right; its mean over the fields is a Rao-Blackwellised estimate of the expected
CES, with 2-3 times less spread than the realised CES of the same maps. On 12 budget / model
cases it picked designs that scored 0.0024 CES higher, on average, on 80 held-out fields
than ranking by realised CES (loopy BP is slightly overconfident with few photos: the
utility reads up to 0.014 high under 20 kJ, about equally for every design).

Before scoring, fitted designs that are duplicates (same plot set), subsets of another fitted
design (fewer observations of the same plots never raise the expected utility), or a whole
design with fewer lines than a whole-fitting sibling of the same family (orientation, step,
stagger, order) are dropped. The rest is screened on the first ``screen_samples`` fields
with a loose BP tolerance (0.1: two or three sweeps), and the ``keep`` best are scored on
all the fields at the default tolerance.

Cost
----
Each scored (design, field) pair is one BP run (~0.5 ms screening, ~1.5 ms scoring on 17 x 25).
Above :data:`COARSE_ABOVE_PLOTS` plots the catalogue is coarser (about 20 line counts per
orientation, a few steps beyond 6), fewer fields are sampled, the screen uses one field and
fewer designs are scored. Rankings, sampled fields and flight orders are cached in-process.

Large fields
------------
Above :data:`~fieldscout.strategies.coverage.LARGE_FIELD_PLOTS` plots (a 100 ha field of 3 m
plots has 111 000) sampling whole fields (200 Gibbs sweeps each) and running BP over the field
for every design would take minutes. There the expected CES is estimated without either
(:func:`drawn_scores`): for each of the ranking draws the design's plots are given classes one
after the other, each drawn from the prior's beliefs given the classes drawn before it (loopy
BP rerun from the plot: the cost is the design's photos, not the field), with the same uniforms
for every design, and the utility of the beliefs at the end divided by N is the draw's
expected CES. On 40 x 50 M1 / M2 fields its design means correlate at 0.9999 with the sampled-
field scores (32 draws, 12 designs; within 0.003). A draw of a large field averages over many
photos, so fewer draws and finalists do (at least :data:`MIN_DRAWS` and :data:`MIN_FINALISTS`).
The screen's coverage values are computed for the fitted designs' plots only, windows with the
same inputs sharing one run. The realised CES of the ranking (``ChosenDesign.realised_ces``) is
then NaN: no whole field is drawn.
"""

from __future__ import annotations

import hashlib
import logging
import math
import weakref
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from ..costs import CostModel
from ..errors import InputError
from ..grid import FieldGrid, Metric
from ..mrf.belief_propagation import Posterior
from ..mrf.clamped import drawn_utilities
from ..mrf.model import PairwiseMRF
from ..planning import NavigationTask
from .coverage import LARGE_FIELD_PLOTS, objective_values

__all__ = [
    "COARSE_ABOVE_PLOTS",
    "DRAWN_ABOVE_PLOTS",
    "MIN_DRAWS",
    "MIN_FINALISTS",
    "RANKING_SEED_SALT",
    "RULES",
    "TODAY_LATTICES",
    "ChosenDesign",
    "Design",
    "best_design",
    "best_designs",
    "candidate_designs",
    "clear_design_cache",
    "densest_whole",
    "design_cache_info",
    "design_ces",
    "design_maps",
    "design_scores",
    "fit_to_budget",
    "flight_order",
]

log = logging.getLogger(__name__)

Orientation = Literal["rows", "columns"]
Order = Literal["serpentine", "out-and-back"]
ORDERS: tuple[Order, ...] = ("serpentine", "out-and-back")

#: Ranking rules: ``"best"`` (highest expected CES among the fitted catalogue) and
#: ``"densest-whole"`` (today's ``Lattice``: the densest of :data:`TODAY_LATTICES` whose whole
#: serpentine fits, kept for the paper reproduction).
RULES = ("best", "densest-whole")

#: Today's ``Lattice`` designs, dense to sparse: (row step, column step, staggered), rows from
#: row 0 (a copy of ``strategies.systematic.LATTICES``, so that this module stands alone while
#: ``strategies/`` is restructured).
TODAY_LATTICES: dict[str, tuple[int, int, bool]] = {
    "checkerboard": (1, 2, True),
    "rows": (2, 1, False),
    "quincunx-2": (2, 2, True),
    "grid-2": (2, 2, False),
    "quincunx-3": (3, 3, True),
    "grid-3": (3, 3, False),
    "quincunx-4": (4, 4, True),
    "grid-4": (4, 4, False),
    "grid-5": (5, 5, False),
    "grid-6": (6, 6, False),
}

#: Above this many plots the catalogue is coarser (about 20 line counts and a few long steps
#: per orientation) and fewer fields are sampled: one BP run costs ~N, and a larger field
#: averages its CES over more plots, so fewer fields give the same precision.
COARSE_ABOVE_PLOTS = 2500
#: Above this many plots the ranking samples fewer fields (and keeps fewer finalists) in
#: proportion: the paper's 425-plot field gets the full 16.
SAMPLE_PLOTS = 500
#: Above this many plots designs are ranked by :func:`drawn_scores` (no whole fields sampled).
DRAWN_ABOVE_PLOTS = LARGE_FIELD_PLOTS
#: Draws (and finalists) of a ranking by :func:`drawn_scores` at the least: on a 333 x 333 field
#: the standard error of a design's expected CES over 4 draws is 2e-5 to 4e-5, and the best
#: 5 designs of the screen lie within 1e-4 of each other (60 / 180 kJ, 1500 m).
MIN_DRAWS = 2
#: BP tolerance of the drawn scores (each clamp's local re-run). Against 1e-3 on 333 x 333
#: the scores move by 2-4e-4, nearly alike for every design (the spread of four 1,450-photo
#: designs' means by < 6e-5), at 55-75 % of the time; 32 rankings (M1 / M2, paper 1500 /
#: 4500 m, energy 60 / 180 kJ, corner and centre launch, shares 1 and 0.7) chose the same
#: design as at 1e-3.
DRAWN_TOL = 3e-3
MIN_FINALISTS = 4
#: Along-line steps of the full catalogue (every plot .. every 6th plot of a line).
MAX_STEP = 6
#: Slack of every budget comparison, as in the mission (``MissionView.affordable_mask``).
_EPS = 1e-9


def _readonly(a: ArrayLike) -> NDArray[np.int64]:
    out = np.array(a, dtype=np.int64, copy=True)
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------------- catalogue
@dataclass(frozen=True, eq=False)
class Design:
    """A systematic design: parallel lines of observed plots.

    Attributes
    ----------
    name : str
        ``"rows-9-step2-staggered"``, or one of :data:`TODAY_LATTICES`.
    orientation : {"rows", "columns"}
        Lines along rows (the tillage direction) or along columns (across rows).
    lines : int
        Number of lines asked for (lines with no plot inside the field are dropped).
    step : int
        Every ``step``-th plot of a line is observed.
    staggered : bool
        Every other line shifted by ``step // 2`` plots (checkerboard, quincunx).
    plots : ndarray of int, shape (n,)
        The design's plots, line after line in increasing line position, each line in
        increasing position along it (left to right, or top to bottom).
    line_starts : ndarray of int, shape (n_lines + 1,)
        ``plots[line_starts[i]:line_starts[i + 1]]`` is line ``i``.
    """

    name: str
    orientation: Orientation
    lines: int
    step: int
    staggered: bool
    plots: NDArray[np.int64]
    line_starts: NDArray[np.int64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "plots", _readonly(self.plots))
        object.__setattr__(self, "line_starts", _readonly(self.line_starts))
        if self.line_starts.size < 1 or self.line_starts[0] != 0 or self.line_starts[-1] != self.plots.size:
            raise InputError(f"design {self.name}: line_starts must run from 0 to {self.plots.size}, "
                             f"got {self.line_starts.tolist()}")

    @property
    def n_photos(self) -> int:
        """Plots in the whole design."""
        return int(self.plots.size)

    @property
    def family(self) -> tuple[str, int, bool]:
        """(orientation, step, staggered): designs that differ only in their number of lines."""
        return (self.orientation, self.step, self.staggered)

    @property
    def params(self) -> dict[str, Any]:
        """orientation, lines, step, staggered (and today's lattices: their row step)."""
        out: dict[str, Any] = {"orientation": self.orientation, "lines": self.lines, "step": self.step,
                               "staggered": self.staggered}
        if self.name in TODAY_LATTICES:
            out["line_step"] = TODAY_LATTICES[self.name][0]
        return out

    def line_plots(self) -> list[NDArray[np.int64]]:
        """The lines, each an array of plots in increasing position along it."""
        s = self.line_starts
        return [self.plots[s[i]:s[i + 1]] for i in range(s.size - 1)]


def _build(grid: FieldGrid, inside: NDArray[np.bool_], name: str, orientation: Orientation,
           positions: NDArray[np.int64], step: int, staggered: bool, requested: int) -> Design:
    """A design of lines at ``positions``, every ``step``-th plot along each, centred."""
    extent = grid.cols if orientation == "rows" else grid.rows  # plots along one line
    first = ((extent - 1) % step) // 2  # centre the pattern: equal margins at both ends
    n = positions.size
    offs = (first + np.where(staggered & (np.arange(n) % 2 == 1), step // 2, 0)) % step
    counts = np.maximum(0, -(-(extent - offs) // step))  # len(range(off, extent, step)) per line
    line = np.repeat(np.arange(n), counts)
    along = offs[line] + step * (np.arange(line.size) - np.repeat(np.cumsum(counts) - counts, counts))
    pos = np.asarray(positions, dtype=np.int64)[line]
    plots = (pos * grid.cols + along if orientation == "rows" else along * grid.cols + pos).astype(np.int64)
    keep = inside[plots]
    plots, line = plots[keep], line[keep]
    per = np.bincount(line, minlength=n)
    starts = np.concatenate(([0], np.cumsum(per[per > 0])))
    return Design(name, orientation, requested, step, staggered, plots, starts)


def _today(grid: FieldGrid, inside: NDArray[np.bool_], name: str) -> Design:
    dr, dc, stagger = TODAY_LATTICES[name]
    rows = np.arange(0, grid.rows, dr, dtype=np.int64)
    lines, starts = [], [0]
    for r in rows.tolist():
        shift = dc // 2 if stagger and (r // dr) % 2 else 0
        plots = r * grid.cols + np.arange(shift, grid.cols, dc, dtype=np.int64)
        plots = plots[inside[plots]]
        if plots.size:
            lines.append(plots)
            starts.append(starts[-1] + plots.size)
    flat = np.concatenate(lines) if lines else np.zeros(0, dtype=np.int64)
    return Design(name, "rows", int(rows.size), dc, stagger, flat, np.asarray(starts))


def _line_counts(extent: int, coarse: bool) -> list[int]:
    if not coarse:
        return list(range(1, extent + 1))
    # about 20 counts, evenly spaced on a log scale: each line spacing ~25 % from the next
    return sorted({int(n) for n in np.round(np.geomspace(1, extent, 20))})


def _steps(extent: int, coarse: bool) -> list[int]:
    steps = set(range(1, min(MAX_STEP, extent) + 1))
    if coarse and extent // 3 > MAX_STEP:
        # long lines of a large field under the energy model need spacings beyond 6 plots
        steps |= {int(s) for s in np.round(np.geomspace(MAX_STEP, extent // 3, 5))}
    return sorted(steps)


def _check_mask(grid: FieldGrid, mask: ArrayLike | None) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(grid.n_plots, dtype=bool)
    m = np.asarray(mask, dtype=bool).ravel()
    if m.shape != (grid.n_plots,):
        raise InputError(f"mask must have {grid.n_plots} entries (one per plot), got {np.asarray(mask).shape}")
    return m


_CATALOGUES: OrderedDict[tuple, list[Design]] = OrderedDict()


def candidate_designs(grid: FieldGrid, mask: ArrayLike | None = None, *,
                      coarse: bool | None = None) -> list[Design]:
    """The catalogue of systematic designs on ``grid`` (plots outside ``mask`` left out).

    Today's ten lattices come first (under their names), then for each orientation (lines
    along rows, lines along columns), each number of lines ``n`` (evenly spread:
    line ``i`` at ``floor((i + 1/2) * extent / n)``), each step ``s`` in 1..6 along the line
    and, for ``s > 1``, plain or staggered. Designs with the same lines as an earlier one are
    left out (e.g. ``rows-17-step2-staggered`` is today's ``checkerboard`` on 17 rows).

    Parameters
    ----------
    grid : FieldGrid
    mask : array of bool (N,), optional
        Plots inside the field; default all.
    coarse : bool, optional
        A coarser catalogue (about 24 line counts per orientation, a few steps beyond 6);
        default: when the grid has more than :data:`COARSE_ABOVE_PLOTS` plots.

    Returns
    -------
    list of Design
        In a fixed order (the tie-break of the ranking).

    Examples
    --------
    >>> names = [d.name for d in candidate_designs(FieldGrid(3, 4))]
    >>> names[:2], "columns-2-step2-staggered" in names, len(names)
    (['checkerboard', 'rows'], True, 38)
    """
    inside = _check_mask(grid, mask)
    coarse = grid.n_plots > COARSE_ABOVE_PLOTS if coarse is None else bool(coarse)
    key = (grid.rows, grid.cols, grid.plot_size_m, grid.plot_length_m, inside.tobytes(), coarse)
    if key in _CATALOGUES:
        _CATALOGUES.move_to_end(key)
        return list(_CATALOGUES[key])
    designs = [_today(grid, inside, name) for name in TODAY_LATTICES]
    orientation: Orientation
    for orientation in ("rows", "columns"):
        across = grid.rows if orientation == "rows" else grid.cols  # number of possible lines
        along = grid.cols if orientation == "rows" else grid.rows
        for n in _line_counts(across, coarse):
            positions = ((2 * np.arange(n) + 1) * across) // (2 * n)
            for s in _steps(along, coarse):
                for stag in ((False, True) if s > 1 and n > 1 else (False,)):
                    name = f"{orientation}-{n}-step{s}" + ("-staggered" if stag else "")
                    designs.append(_build(grid, inside, name, orientation, positions, s, stag, n))
    seen: set[tuple[str, bytes, bytes]] = set()
    unique = []
    for d in designs:
        sig = (d.orientation, d.plots.tobytes(), d.line_starts.tobytes())
        if d.n_photos and sig not in seen:
            seen.add(sig)
            unique.append(d)
    _CATALOGUES[key] = unique
    if len(_CATALOGUES) > 16:
        _CATALOGUES.popitem(last=False)
    return list(unique)


# ------------------------------------------------------------------------------- flight order
def flight_order(design: Design, grid: FieldGrid, start: int, order: Order = "serpentine",
                 metric: Metric = "manhattan") -> NDArray[np.int64]:
    """The design's plots in flight order from ``start``.

    ``"serpentine"``: line after line from the line nearest ``start``, alternating direction,
    the first line from its end nearest ``start``. ``"out-and-back"``: every other line going
    away (lines 0, 2, 4, ...), the lines in between on the way back, so that the flight ends
    near where it began (under a return-to-launch reserve the way home is short) and a
    truncated flight still spans the field at half the density.

    Examples
    --------
    >>> g = FieldGrid(3, 3)
    >>> d = [d for d in candidate_designs(g) if d.name == "rows-3-step1"][0]
    >>> flight_order(d, g, start=6).tolist()
    [6, 7, 8, 5, 4, 3, 0, 1, 2]
    >>> flight_order(d, g, start=6, order="out-and-back").tolist()
    [6, 7, 8, 2, 1, 0, 3, 4, 5]
    """
    ls = design.line_starts
    n_lines = ls.size - 1
    if n_lines < 1:
        return np.zeros(0, dtype=np.int64)
    plots = design.plots
    # lines are parallel: fly from the side of the field nearest the start
    r, c = grid.rowcol(int(start))
    pos = r if design.orientation == "rows" else c

    def line_pos(i: int) -> int:
        lr, lc = divmod(int(plots[ls[i]]), grid.cols)
        return lr if design.orientation == "rows" else lc

    idx = np.arange(n_lines)
    if abs(pos - line_pos(n_lines - 1)) < abs(pos - line_pos(0)):
        idx = idx[::-1]
    if order == "out-and-back":
        idx = np.concatenate((idx[0::2], idx[1::2][::-1]))
    elif order != "serpentine":
        raise InputError(f"unknown flight order {order!r}; choose from {', '.join(ORDERS)}")
    # line after line, alternating direction, the first from its end nearest the start
    head = idx[0]
    ends = grid.distance_m(int(start), np.array([plots[ls[head]], plots[ls[head + 1] - 1]]), metric)
    first_forward = bool(ends[0] <= ends[1])
    lengths = ls[idx + 1] - ls[idx]
    forward = (np.arange(n_lines) % 2 == 0) == first_forward
    within = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    src = np.where(np.repeat(forward, lengths), np.repeat(ls[idx], lengths) + within,
                   np.repeat(ls[idx + 1] - 1, lengths) - within)
    return plots[src]


# ----------------------------------------------------------------------------- budget fitting
class _Legs:
    """``grid.distance_m(a, b, metric)`` for arrays of plots, without its input checks.

    The distance between two plots depends only on their row and column offsets
    (:meth:`FieldGrid.offset_distances_m`, every value the grid would return, bit for bit);
    fitting the catalogue then costs table look-ups (the checks were most of it).
    """

    def __init__(self, grid: FieldGrid, metric: str):
        self.cols = grid.cols
        self.table = grid.offset_distances_m(metric)  # type: ignore[arg-type]
        self._rows: dict[int, NDArray[np.float64]] = {}

    def __call__(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        ra, ca = np.divmod(a, self.cols)
        rb, cb = np.divmod(b, self.cols)
        return self.table[np.abs(ra - rb), np.abs(ca - cb)]

    def to_all(self, plot: int) -> NDArray[np.float64]:
        """The same values from ``plot`` to every plot, kept per plot (the start, the launch)."""
        if plot not in self._rows:
            self._rows[plot] = self(plot, np.arange(self.table.size))
        return self._rows[plot]


@dataclass(frozen=True)
class _Flight:
    """What flying a sequence the mission's way leaves: plots flown, metres, budget use."""

    plots: NDArray[np.int64]
    metres: float  # legs flown, without the return
    budget_used: float  # return leg included under return-to-launch


def _fly(seq: NDArray[np.int64], grid: FieldGrid, cm: CostModel, budget: float, start: int, launch: int,
         max_observations: int, *, fill: bool, legs_m: _Legs | None = None) -> _Flight:
    """Fly ``seq`` as the mission flies a plan, and with ``fill`` top it up.

    The mission skips a plot whose leg, photo (and return from it) no longer fit the remaining
    budget, and goes on with the rest of the plan; it stops at the sampling limit. A pass below
    does the same, plot after plot (compiled). With ``fill``, further passes over the skipped
    plots (in sequence order) follow until a pass adds none: then not one plot of the design
    fits any more. The arithmetic is the mission's (``remaining = budget - budget_use(distance,
    photos)``, distance accumulated leg by leg, ``need = per_m * leg + per_photo (+ per_m *
    return)``, 1e-9 slack), so a mission flying the result flies every plot of it.
    """
    seq = np.ascontiguousarray(seq, dtype=np.int64)
    return _fly_many(seq, np.array([0, seq.size], dtype=np.int64), grid, cm, budget, start, launch,
                     max_observations, fill=fill, legs_m=legs_m)[0]


def _fly_many(flat: NDArray[np.int64], starts: NDArray[np.int64], grid: FieldGrid, cm: CostModel, budget: float,
              start: int, launch: int, max_observations: int, *, fill: bool, legs_m: _Legs | None = None,
              chunks: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None) -> list[_Flight]:
    """:func:`_fly` for each sequence ``flat[starts[i]:starts[i + 1]]`` (in parallel);
    ``chunks``: :func:`_chunk_boxes` of the sequences, when kept."""
    dist_m = _Legs(grid, cm.metric) if legs_m is None else legs_m
    per_m, per_photo = float(cm.budget_per_m), float(cm.budget_per_observation)
    n_seq = starts.size - 1
    lengths = np.diff(starts)
    # photos a flight can hold: after the first, each needs a photo and a leg of at least the
    # shortest one (the output buffer of each sequence)
    min_leg = float(dist_m.table.ravel()[1:].min()) if dist_m.table.size > 1 else 0.0
    step = per_photo + per_m * min_leg
    cap = max_observations if step <= 0 else min(max_observations, int(budget / step) + 2)
    room = np.minimum(lengths, max(cap, 0))
    offsets = np.zeros(n_seq + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(room)
    order = np.empty(int(offsets[-1]), dtype=np.int64)
    n = np.zeros(n_seq, dtype=np.int64)
    pos = np.zeros(n_seq, dtype=np.int64)
    dist = np.zeros(n_seq)
    flat = np.ascontiguousarray(flat, dtype=np.int64)
    starts = np.ascontiguousarray(starts, dtype=np.int64)
    chunk_starts, boxes = _chunk_boxes(flat, starts, grid.cols) if chunks is None else chunks
    _fly_batch(flat, starts, chunk_starts, boxes, np.ascontiguousarray(dist_m.table), dist_m.cols,
               dist_m.to_all(start), dist_m.to_all(launch), int(launch), per_m, per_photo, bool(cm.return_to_launch),
               float(budget), int(start), int(max_observations), bool(fill), min_leg, offsets, order, n, pos, dist)
    out = []
    for i in range(n_seq):
        k, d = int(n[i]), float(dist[i])
        back = float(dist_m(int(pos[i]), launch)) if cm.return_to_launch and k else 0.0
        out.append(_Flight(order[offsets[i]:offsets[i] + k].copy(), d, float(cm.budget_use(d + back, k))))
    return out


#: Plots per run of a sequence that :func:`_fly_batch` may pass over at once.
_CHUNK = 32


@njit(cache=True, parallel=True)
def _chunk_boxes(flat, starts, cols):
    """Per sequence ``flat[starts[i]:starts[i + 1]]``, per run of :data:`_CHUNK` plots: the rows'
    and columns' bounds (r_lo, r_hi, c_lo, c_hi) of the run, at ``boxes[chunk_starts[i] + q]``."""
    n_seq = starts.shape[0] - 1
    chunk_starts = np.zeros(n_seq + 1, dtype=np.int64)
    for i in range(n_seq):
        chunk_starts[i + 1] = chunk_starts[i] + (starts[i + 1] - starts[i] + _CHUNK - 1) // _CHUNK
    boxes = np.empty((chunk_starts[n_seq], 4), dtype=np.int64)
    for i in prange(n_seq):
        for q in range(chunk_starts[i + 1] - chunk_starts[i]):
            lo = starts[i] + q * _CHUNK
            hi = min(starts[i + 1], lo + _CHUNK)
            r_lo, r_hi, c_lo, c_hi = 1 << 62, -1, 1 << 62, -1
            for m in range(lo, hi):
                r = flat[m] // cols
                c = flat[m] - r * cols
                r_lo, r_hi = min(r_lo, r), max(r_hi, r)
                c_lo, c_hi = min(c_lo, c), max(c_hi, c)
            boxes[chunk_starts[i] + q, 0] = r_lo
            boxes[chunk_starts[i] + q, 1] = r_hi
            boxes[chunk_starts[i] + q, 2] = c_lo
            boxes[chunk_starts[i] + q, 3] = c_hi
    return chunk_starts, boxes


@njit(cache=True)
def _box_offset(box, r, c):
    """Row and column offsets from (r, c) to the nearest cell of ``box`` (0 inside it)."""
    return max(0, max(box[0] - r, r - box[1])), max(0, max(box[2] - c, c - box[3]))


@njit(cache=True, parallel=True)
def _fly_batch(flat, starts, chunk_starts, boxes, table, cols, from_start, to_launch, launch, per_m, per_photo,
               has_home, budget, start, max_obs, fill, min_leg, offsets, order, n_out, pos_out, dist_out):
    """The passes of :func:`_fly` for every sequence; sequence i's plots flown go to
    ``order[offsets[i]:]``, their number, the last plot and the metres to the ``*_out`` arrays.

    A plot that even a flight straight from the start (and home) cannot afford is never flown
    (the triangle inequality); no plot is affordable once the budget left is below a photo, the
    shortest leg between two plots and the shortest way home of the plots left, or below a
    photo and the way home from where the UAV is: the passes stop there; and a run of
    :data:`_CHUNK` plots (``boxes``) that is farther from the UAV, with its way home, than the
    budget left is passed over at once (a leg is at least the distance to the run's box: the
    distance table grows with each offset, and so does every sum of products of it). All give
    the same flight, sooner."""
    slack = 1e-6 + 1e-12 * abs(budget)
    lr = launch // cols
    lc = launch - lr * cols
    for i in prange(starts.shape[0] - 1):
        seq = flat[starts[i]:starts[i + 1]]
        m = seq.shape[0]
        box = boxes[chunk_starts[i]:chunk_starts[i + 1]]
        n_chunks = box.shape[0]
        # the shortest way home of each run, at least (the table's, from the launch to its box)
        home_lo = np.zeros(n_chunks)
        least_home = np.inf
        if has_home:
            for q in range(n_chunks):
                dr, dc = _box_offset(box[q], lr, lc)
                home_lo[q] = table[dr, dc]
                least_home = min(least_home, home_lo[q])
        floor = per_photo + per_m * min_leg + (per_m * least_home if has_home and m > 0 else 0.0)
        taken = np.zeros(m, dtype=np.bool_)
        base = offsets[i]
        pos = start
        dist = 0.0
        n = 0
        while n < max_obs:
            added = 0
            t = -1
            while t + 1 < m:
                t += 1
                if n >= max_obs:
                    break
                remaining = budget - (per_m * dist + per_photo * n)
                if n > 0 and remaining + 1e-9 < floor * (1.0 - 1e-12):
                    break  # the UAV is over a photographed plot: nothing else fits any more
                if has_home and remaining + 1e-9 < (per_photo + per_m * to_launch[pos]) * (1.0 - 1e-12):
                    break  # a leg and the way home from there are no shorter than the way home from here
                if t % _CHUNK == 0:
                    q = t // _CHUNK
                    dr, dc = _box_offset(box[q], pos // cols, pos % cols)
                    least = per_m * table[dr, dc] + per_photo
                    if has_home:
                        least = least + per_m * home_lo[q]
                    if least > remaining + 1e-9:
                        t += _CHUNK - 1  # nothing of this run fits: nothing changes over it
                        continue
                if taken[t]:
                    continue
                p = seq[t]
                direct = per_m * from_start[p] + per_photo
                if has_home:
                    direct = direct + per_m * to_launch[p]
                if direct > budget + slack:
                    continue  # out of reach of any flight
                leg = table[abs(pos // cols - p // cols), abs(pos % cols - p % cols)]
                need = per_m * leg + per_photo
                if has_home:
                    need = need + per_m * to_launch[p]
                if need <= remaining + 1e-9:
                    taken[t] = True
                    order[base + n] = p
                    dist = dist + leg
                    pos = p
                    n += 1
                    added += 1
            if not fill or added == 0:
                break
        n_out[i] = n
        pos_out[i] = pos
        dist_out[i] = dist


def _check_mission(grid: FieldGrid, budget: float, start: int, launch: int, max_observations: int,
                   ) -> tuple[float, int, int, int]:
    if isinstance(budget, bool) or not isinstance(budget, int | float | np.number) or not budget >= 0:
        raise InputError(f"budget must be a non-negative number, got {budget!r}")
    if isinstance(max_observations, bool) or not isinstance(max_observations, int | np.integer):
        raise InputError(f"max_observations must be an integer, got {max_observations!r}")
    start = int(grid.check_plots(start, "start plot"))
    launch = int(grid.check_plots(launch, "launch plot"))
    return float(budget), start, launch, max(int(max_observations), 0)


def _fit(design: Design, cm: CostModel, budget: float, start: int, launch: int, max_observations: int,
         grid: FieldGrid, order: Order, legs_m: _Legs | None = None) -> _Flight:
    seq = flight_order(design, grid, start, order, cm.metric)
    return _fly(seq, grid, cm, budget, start, launch, max_observations, fill=True, legs_m=legs_m)


def fit_to_budget(design: Design, cost_model: CostModel, budget: float, start: int, launch: int,
                  max_observations: int, grid: FieldGrid, *, order: Order | Literal["auto"] = "auto",
                  ) -> list[int]:
    """The design's plots in flight order, as many as the budget and the sampling limit allow.

    The plots are ordered by :func:`flight_order` and flown the mission's way (a plot whose
    leg, photo and return reserve no longer fit is skipped, the rest goes on), then skipped
    plots are added while one still fits. So the result never exceeds the budget, the return
    to ``launch`` included when ``cost_model.return_to_launch``, nor ``max_observations``, and
    no unflown plot of the design would fit after its last plot. A mission flying it (with the
    same budget, from ``start``) flies all of it.

    Parameters
    ----------
    design : Design
        From :func:`candidate_designs` (its plots already lie inside the field mask).
    cost_model : CostModel
    budget : float
        In the cost model's unit (metres or joules), for the flight from ``start``.
    start, launch : int
        The plot the flight begins over, and the launch plot the return leg goes to.
    max_observations : int
        The sampling limit.
    grid : FieldGrid
    order : {"auto", "serpentine", "out-and-back"}
        ``"auto"``: serpentine; under a return-to-launch reserve the order (of the two) that
        flies more photos, then uses less budget.

    Returns
    -------
    list of int
        Plots in flight order.

    See Also
    --------
    best_design : the fitted design that maps best.
    """
    budget, start, launch, max_observations = _check_mission(grid, budget, start, launch, max_observations)
    if order == "auto":
        orders: tuple[Order, ...] = ORDERS if cost_model.return_to_launch else ("serpentine",)
        fits = [_fit(design, cost_model, budget, start, launch, max_observations, grid, o) for o in orders]
        best = min(fits, key=lambda f: (-f.plots.size, f.budget_used))
    else:
        best = _fit(design, cost_model, budget, start, launch, max_observations, grid, order)
    return best.plots.tolist()


def densest_whole(model: PairwiseMRF, cost_model: CostModel, budget: float, start: int, launch: int,
                  max_observations: int) -> tuple[str, list[int]]:
    """Today's ``Lattice`` rule: the densest of :data:`TODAY_LATTICES` whose whole serpentine
    (route measured by the navigation task, return included) fits, else the sparsest, flown
    until the budget stops it.

    Returns
    -------
    (name, plots)
        The design's name and the plots a mission flies, in order.
    """
    grid = model.grid
    budget, start, launch, max_observations = _check_mission(grid, budget, start, launch, max_observations)
    rows, cols = grid.shape
    start_row = grid.rowcol(start)[0]
    inside = model.mask
    task = NavigationTask(grid=grid, start=start, goals=(), metric=cost_model.metric,
                          return_to=launch if cost_model.return_to_launch else None)
    chosen, plan = "", np.zeros(0, dtype=np.int64)
    for name, (dr, dc, stagger) in TODAY_LATTICES.items():
        row_ids = list(range(0, rows, dr))
        if abs(start_row - row_ids[-1]) < abs(start_row - row_ids[0]):
            row_ids = row_ids[::-1]
        seq = []
        for k, r in enumerate(row_ids):
            shift = dc // 2 if stagger and (r // dr) % 2 else 0
            cs = np.arange(shift, cols, dc)
            seq.append(r * cols + (cs[::-1] if k % 2 else cs))
        plots = np.concatenate(seq)
        plots = plots[inside[plots]]
        chosen, plan = name, plots[:max_observations]
        # a design a little over the sampling limit is flown to the limit (as ``Lattice`` does)
        if plots.size <= 1.1 * max_observations:
            metres = task.route_length_m(plan.tolist())
            if cost_model.budget_use(metres, plan.size) <= budget + _EPS:
                break
    flight = _fly(plan, grid, cost_model, budget, start, launch, max_observations, fill=False)
    return chosen, flight.plots.tolist()


# ------------------------------------------------------------------------------------ scoring
def design_maps(model: PairwiseMRF, plots: Sequence[int], truths: ArrayLike, **bp_options: Any,
                ) -> NDArray[np.int64]:
    """The MPM map given the true classes of ``plots``, for each field of ``truths``.

    The map a mission that observed exactly ``plots`` (with a perfect camera) ends with:
    ``model.posterior({p: truth[p] for p in plots}).map()``.

    Parameters
    ----------
    model : PairwiseMRF
    plots : sequence of int
    truths : array, shape (F, rows, cols) or (F, N)
    **bp_options
        Passed to :meth:`PairwiseMRF.posterior` (``tol``...).

    Returns
    -------
    ndarray of int, shape (F, N)
    """
    t = np.asarray(truths)
    t = t.reshape(t.shape[0], -1) if t.ndim > 1 else t[None]
    if t.shape[1] != model.grid.n_plots:
        raise InputError(f"truth fields have {t.shape[1]} plots, the model's grid {model.grid.n_plots}")
    p = np.asarray(plots, dtype=np.int64)
    return np.stack([model.posterior((p, f[p].astype(np.int64)), **bp_options).map() for f in t])


def design_ces(model: PairwiseMRF, plots: Sequence[int], truths: ArrayLike, *,
               region: ArrayLike | None = None, **bp_options: Any) -> NDArray[np.float64]:
    """CES of the map of each field of ``truths`` given ``plots`` (see :func:`design_maps`),
    over the plots inside the field (and inside ``region``, a boolean (N,) mask, if given).

    Returns
    -------
    ndarray, shape (F,)
    """
    maps = design_maps(model, plots, truths, **bp_options)
    t = np.asarray(truths).reshape(maps.shape)
    keep = model.mask if region is None else model.mask & np.asarray(region, dtype=bool).ravel()
    return (maps[:, keep] == t[:, keep]).mean(axis=1)


def _design_posteriors(model: PairwiseMRF, plots: ArrayLike, truths: ArrayLike,
                       **bp_options: Any) -> Iterator[tuple[NDArray[np.int64], Posterior]]:
    """Each field of ``truths`` (flat) and the posterior given its true classes at ``plots``."""
    t = np.asarray(truths)
    t = t.reshape(t.shape[0], -1) if t.ndim > 1 else t[None]
    if t.shape[1] != model.grid.n_plots:
        raise InputError(f"truth fields have {t.shape[1]} plots, the model's grid {model.grid.n_plots}")
    p = np.asarray(plots, dtype=np.int64)
    for f in t:
        yield f, model.posterior((p, f[p].astype(np.int64)), **bp_options)


def design_scores(model: PairwiseMRF, plots: ArrayLike, truths: ArrayLike, **bp_options: Any,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per field of ``truths``: the expected CES of the MPM map given the true classes of
    ``plots``, and its CES.

    The expected CES given the observations is the paper's utility (Eq. 2) over the plots
    inside the field, ``U(A, x_A) / N = mean_i max_k P(x_i = k | x_A)``: the probability, under
    the posterior, that each plot's MPM class is right. Averaged over fields drawn from the
    prior it estimates the design's expected CES like the realised CES does, without the
    noise of the unobserved plots' draws (a Rao-Blackwellised estimate), from the same BP run.

    Returns
    -------
    expected, realised : ndarray, shape (F,)
    """
    inside = model.mask
    expected, realised = [], []
    for f, post in _design_posteriors(model, plots, truths, **bp_options):
        expected.append(post.utility() / inside.sum())
        realised.append(np.mean(post.map()[inside] == f[inside]))
    return np.array(expected, dtype=np.float64), np.array(realised, dtype=np.float64)


def expected_scores(model: PairwiseMRF, plots: ArrayLike, truths: ArrayLike, region: ArrayLike,
                    **bp_options: Any) -> NDArray[np.float64]:
    """Per field of ``truths``: the expected CES given the true classes of ``plots`` over the
    whole field (as :func:`design_scores`) and over ``region`` (a boolean mask of the plots, e.g.
    the field's margins; 1 when it is empty), shape (2, F)."""
    inside = model.mask
    part = np.asarray(region, dtype=bool)
    out = []
    for _, post in _design_posteriors(model, plots, truths, **bp_options):
        mm = post.max_marginals()
        out.append((mm[inside].sum() / inside.sum(), mm[part].mean() if part.any() else 1.0))
    return np.array(out, dtype=np.float64).reshape(-1, 2).T


@dataclass(frozen=True)
class ChosenDesign:
    """The design a ranking picked, fitted to the budget.

    Attributes
    ----------
    name : str
        Catalogue name (``"rows-9-step1"``, ``"checkerboard"``...).
    params : mapping (read-only)
        orientation, lines, step, staggered.
    order : str
        ``"serpentine"`` or ``"out-and-back"``.
    plots : tuple of int
        What to fly, in order.
    budget_used : float
        Flight and photos, the return leg included under return-to-launch, in budget units.
    expected_ces : float
        Its expected CES under the prior: the mean over the sampled fields of the expected CES
        of the MPM map given the field's observations (:func:`design_scores`).
    ces_se : float
        Standard error of that mean (over fields).
    realised_ces : float
        The mean CES of the MPM map on the same fields (the noisier estimate); NaN above
        :data:`DRAWN_ABOVE_PLOTS` plots (ranked without sampled fields).
    samples : int
        Fields it was scored on.
    rule : str
        The ranking rule (:data:`RULES`).
    fitted, scored : int
        Fitted designs after pruning, and designs scored on every field.
    runners_up : tuple of (str, str, float)
        The next best (name, order, expected CES), up to 4.
    """

    name: str
    params: Mapping[str, Any]
    order: str
    plots: tuple[int, ...]
    budget_used: float
    expected_ces: float
    ces_se: float
    realised_ces: float
    samples: int
    rule: str
    fitted: int = 0
    scored: int = 0
    runners_up: tuple[tuple[str, str, float], ...] = field(default=())

    def __post_init__(self) -> None:
        # a cached answer is shared by every caller: keep it read-only
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    @property
    def photos(self) -> int:
        """Plots to fly."""
        return len(self.plots)


# ------------------------------------------------------------------------------------ caching
_RANKINGS: OrderedDict[tuple, ChosenDesign] = OrderedDict()
_FIELDS: OrderedDict[tuple, NDArray[np.int8]] = OrderedDict()
_STATS = {"hits": 0, "misses": 0}
#: Rankings kept in process (a campaign flies hundreds of missions under a few keys).
CACHE_SIZE = 256


def _model_key(model: PairwiseMRF) -> bytes:
    """A digest of what the rankings depend on, remembered per model: the model is frozen and
    its arrays are read-only copies, and on 333 x 333 hashing them took ~10 ms a call (dozens
    of calls before take-off)."""
    known = _MODEL_KEYS.get(model)
    if known is not None:
        return known
    h = hashlib.blake2b(digest_size=16)
    g = model.grid
    h.update(np.array([g.rows, g.cols, model.n_classes], dtype=np.int64).tobytes())
    h.update(np.array([g.plot_size_m, g.plot_length_m], dtype=np.float64).tobytes())
    for a in (model.log_along, model.log_across, model.log_unary):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(np.packbits(model.mask).tobytes())
    _MODEL_KEYS[model] = h.digest()
    return _MODEL_KEYS[model]


_MODEL_KEYS: weakref.WeakKeyDictionary[PairwiseMRF, bytes] = weakref.WeakKeyDictionary()


#: Mixed into the ranking seed: the ranking fields never coincide with the fields a campaign or
#: a mission samples from the same plain seed (``model.sample(n, seed=0)``), which would let the
#: baseline be chosen on its own test fields.
RANKING_SEED_SALT = 0x5D351


def _sampled_fields(model: PairwiseMRF, mkey: bytes, samples: int, seed: int) -> NDArray[np.int8]:
    key = (mkey, samples, seed)
    if key not in _FIELDS:
        log.info("sampling %d fields of %r (seed %d) to rank designs", samples, model, seed)
        rng = np.random.default_rng([RANKING_SEED_SALT, seed])
        _FIELDS[key] = model.sample(samples, seed=rng).reshape(samples, -1)
        if len(_FIELDS) > 16:
            _FIELDS.popitem(last=False)
    _FIELDS.move_to_end(key)
    return _FIELDS[key]


_COVERAGE: OrderedDict[bytes, Any] = OrderedDict()
_PARTIAL: OrderedDict[bytes, Any] = OrderedDict()
_PRIORS: OrderedDict[bytes, Posterior] = OrderedDict()
_UNIFORMS: OrderedDict[tuple, NDArray[np.float64]] = OrderedDict()
_DRAWN: OrderedDict[tuple, NDArray[np.float64]] = OrderedDict()  # (model, draws, seed, set) -> utilities
_DRAWN_SIZE = 4096


def _prior_coverage(model: PairwiseMRF, mkey: bytes, plots: ArrayLike | None = None) -> Any:
    """The prior's coverage values (what one photo tells around it), cached per model; with
    ``plots``, values for at least those plots (a large field's screen): the rows computed so
    far for the model are kept and only the missing plots are computed (objective values count
    the rows of a set's plots only, so more rows change nothing)."""
    from ..quality import influence_extent
    from .coverage import CoverageValues

    if plots is not None:
        want = np.unique(np.asarray(plots, dtype=np.int64))
        have = _PARTIAL.get(mkey)
        missing = want if have is None else np.setdiff1d(want, have.candidates, assume_unique=True)
        if missing.size or have is None:
            fresh = CoverageValues.from_posterior(prior_posterior(model, mkey), influence_extent(model), missing)
            have = fresh if have is None else _merged(have, fresh)
            _PARTIAL[mkey] = have
            if len(_PARTIAL) > 2:
                _PARTIAL.popitem(last=False)
        _PARTIAL.move_to_end(mkey)
        return have
    if mkey not in _COVERAGE:
        _COVERAGE[mkey] = CoverageValues.from_posterior(model.posterior(), influence_extent(model))
        if len(_COVERAGE) > 8:
            _COVERAGE.popitem(last=False)
    _COVERAGE.move_to_end(mkey)
    return _COVERAGE[mkey]


def _merged(a: Any, b: Any) -> Any:
    """Coverage values of two disjoint candidate sets of the same beliefs, as one (sorted)."""
    from .coverage import CoverageValues

    order = np.argsort(np.concatenate([a.candidates, b.candidates]), kind="stable")

    def cat(x: NDArray, y: NDArray) -> NDArray:
        return np.ascontiguousarray(np.concatenate([x, y])[order])

    return CoverageValues(cat(a.candidates, b.candidates), cat(a.plots, b.plots), cat(a.value, b.value),
                          cat(a.valid, b.valid), cat(a.side, b.side), a.now, a.half)


def prior_posterior(model: PairwiseMRF, mkey: bytes | None = None, known: Posterior | None = None) -> Posterior:
    """``model.posterior()``, cached per model; ``known``: a posterior of ``model`` without
    evidence that the caller has already computed (it is remembered instead)."""
    mkey = _model_key(model) if mkey is None else mkey
    if mkey not in _PRIORS:
        if known is not None and known.model is model and not known.observed and not known.likelihoods:
            _PRIORS[mkey] = known
        else:
            _PRIORS[mkey] = model.posterior(on_nonconvergence="ignore")
        if len(_PRIORS) > 4:
            _PRIORS.popitem(last=False)
    _PRIORS.move_to_end(mkey)
    return _PRIORS[mkey]


def ranking_draws(n_plots: int, samples: int) -> int:
    """Fields (or draws) a ranking averages over: ``samples`` up to :data:`SAMPLE_PLOTS` plots,
    fewer in proportion above (at least 4; at least :data:`MIN_DRAWS` draws above
    :data:`DRAWN_ABOVE_PLOTS`): a larger field averages over more plots per field."""
    least = MIN_DRAWS if n_plots > DRAWN_ABOVE_PLOTS else 4
    n_fields = int(samples) if n_plots <= SAMPLE_PLOTS else max(least, math.ceil(samples * SAMPLE_PLOTS / n_plots))
    return min(n_fields, int(samples))


def _uniforms(n_plots: int, draws: int, seed: int) -> NDArray[np.float64]:
    key = (n_plots, draws, seed)
    if key not in _UNIFORMS:
        _UNIFORMS[key] = np.random.default_rng([RANKING_SEED_SALT, seed, 1]).random((draws, n_plots))
        if len(_UNIFORMS) > 4:
            _UNIFORMS.popitem(last=False)
    _UNIFORMS.move_to_end(key)
    return _UNIFORMS[key]


def drawn_scores(model: PairwiseMRF, plot_sets: Sequence[ArrayLike], draws: int, seed: int = 0,
                 ) -> NDArray[np.float64]:
    """Expected CES of each plot set, shape (sets, draws), without sampling whole fields.

    Per draw, the set's plots get classes one after the other, each drawn from the prior's
    beliefs given those drawn before it (:func:`fieldscout.mrf.clamped.drawn_utilities`; the
    same uniforms, seeded by ``[RANKING_SEED_SALT, seed]``, for every set), and the utility of
    the final beliefs over the plots inside the field, divided by their number, is the draw's
    expected CES: the estimate :func:`design_scores` makes on sampled fields, at the cost of the
    sets' photos. Used above :data:`DRAWN_ABOVE_PLOTS` plots."""
    mkey = _model_key(model)
    sets = [np.ascontiguousarray(p, dtype=np.int64) for p in plot_sets]
    keys = [(mkey, int(draws), int(seed), hashlib.blake2b(p.tobytes(), digest_size=16).digest()) for p in sets]
    # a set scored before (the survey's portfolio holds the design its ranking scored) is not
    # drawn again: each set's draws are independent of the others', so the rows are the same
    found = {key: _DRAWN[key] for key in keys if key in _DRAWN}
    todo = list({key: i for i, key in enumerate(keys) if key not in found}.items())
    if todo:
        u = _uniforms(model.grid.n_plots, int(draws), int(seed))
        util = drawn_utilities(prior_posterior(model, mkey), [sets[i] for _, i in todo], u, tol=DRAWN_TOL)
        for (key, _), row in zip(todo, util, strict=True):
            found[key] = row
    for key in keys:
        _DRAWN[key] = found[key]
        _DRAWN.move_to_end(key)
    while len(_DRAWN) > _DRAWN_SIZE:
        _DRAWN.popitem(last=False)
    rows = [found[key] for key in keys]
    return np.array(rows).reshape(len(sets), int(draws)) / float(model.mask.sum())


def design_cache_info() -> dict[str, int]:
    """Rankings answered from the cache (``hits``), computed (``misses``), and held (``size``)."""
    return {**_STATS, "size": len(_RANKINGS)}


def clear_design_cache() -> None:
    """Forget every cached ranking, sampled field and catalogue."""
    _RANKINGS.clear()
    _FIELDS.clear()
    _COVERAGE.clear()
    _PARTIAL.clear()
    _PRIORS.clear()
    _UNIFORMS.clear()
    _DRAWN.clear()
    _CATALOGUES.clear()
    _ORDERS_CACHE.clear()
    _STATS.update(hits=0, misses=0)


# ------------------------------------------------------------------------------------ ranking
def _prune(cands: list[tuple[Design, Order, _Flight]], n_plots: int) -> list[tuple[Design, Order, _Flight]]:
    """Drop duplicate plot sets, subsets of another candidate, and whole designs with fewer
    lines than a whole-fitting sibling (same family and order)."""
    # a duplicate keeps the first (catalogue order), or the cheaper flight of the same set
    by_set: dict[bytes, int] = {}
    kept: list[tuple[Design, Order, _Flight]] = []
    for c in cands:
        sig = np.sort(c[2].plots).tobytes()
        if sig in by_set:
            j = by_set[sig]
            if c[2].budget_used < kept[j][2].budget_used:
                kept[j] = c
            continue
        by_set[sig] = len(kept)
        kept.append(c)
    # within a family, a design whose whole plot set fits with room to spare loses to the
    # densest whole-fitting sibling: more lines over the same field, more evidence everywhere
    densest: dict[tuple, int] = {}
    for d, o, f in kept:
        if d.name not in TODAY_LATTICES and f.plots.size == d.n_photos:
            key = (*d.family, o)
            densest[key] = max(densest.get(key, 0), d.lines)
    kept = [(d, o, f) for d, o, f in kept
            if d.name in TODAY_LATTICES or f.plots.size < d.n_photos or d.lines >= densest[(*d.family, o)]]
    if len(kept) < 2:
        return kept
    # subsets: observing fewer of the same plots never raises the expected utility
    starts = np.zeros(len(kept) + 1, dtype=np.int64)
    starts[1:] = np.cumsum([f.plots.size for _, _, f in kept])
    flat = np.concatenate([f.plots for _, _, f in kept]).astype(np.int64)
    dominated = np.zeros(len(kept), dtype=np.bool_)
    _dominated(flat, starts, int(n_plots), dominated)
    return [c for c, d in zip(kept, dominated, strict=True) if not d]


@njit(cache=True)
def _dominated(flat, starts, n_plots, out):
    """``out[i]``: the plots of set i (``flat[starts[i]:starts[i + 1]]``, distinct) all lie in
    a larger set. Sets are bitsets of 64-bit words; a pair is given up at the first plot of i
    (checked from its last: a flight's far end tells designs apart) that the other lacks."""
    n_sets = starts.shape[0] - 1
    words = np.zeros((n_sets, (n_plots + 63) // 64), dtype=np.uint64)
    one = np.uint64(1)
    for s in range(n_sets):
        for m in range(starts[s], starts[s + 1]):
            p = flat[m]
            words[s, p >> 6] |= one << np.uint64(p & 63)
    for i in range(n_sets):
        size_i = starts[i + 1] - starts[i]
        for j in range(n_sets):
            if starts[j + 1] - starts[j] <= size_i:
                continue
            inside = True
            for m in range(starts[i + 1] - 1, starts[i] - 1, -1):
                p = flat[m]
                if (words[j, p >> 6] >> np.uint64(p & 63)) & one == 0:
                    inside = False
                    break
            if inside:
                out[i] = True
                break


def _scores(model: PairwiseMRF, plots: NDArray[np.int64], fields: NDArray[np.int8],
            **bp_options: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return design_scores(model, plots, fields, on_nonconvergence="ignore", **bp_options)


def best_design(
    model: PairwiseMRF,
    cost_model: CostModel,
    budget: float,
    start: int,
    launch: int,
    max_observations: int,
    *,
    samples: int = 16,
    seed: int = 0,
    rule: str = "best",
    screen_samples: int = 2,
    screen_tol: float = 0.1,
    keep: int = 16,
    screen_by: str = "coverage",
) -> ChosenDesign:
    """The systematic design that maps best within the budget and the sampling limit.

    Every design of :func:`candidate_designs` (on the model's mask) is fitted to the budget
    in both flight orders (:func:`fit_to_budget`); duplicates and dominated fits are pruned;
    the rest are ranked by their expected CES under the prior: the mean CES of the MPM map
    over ``samples`` fields drawn from ``model`` (``model.sample(samples, seed=rng)``, ``rng``
    seeded by ``[RANKING_SEED_SALT, seed]``), the same fields for every design. The
    ``screen_samples`` first fields (one above :data:`COARSE_ABOVE_PLOTS` plots), with BP
    tolerance ``screen_tol``, pick the ``keep`` designs (fewer on large fields) that are
    scored on all the fields at the default tolerance. Ties go to the smaller budget use,
    then the catalogue order. Same arguments, same design, bit for bit; the answer is cached
    in-process per (model potentials, grid, mask, cost model, budget, start, launch,
    sampling limit, options).

    Parameters
    ----------
    model : PairwiseMRF
        The prior (its mask: plots never photographed).
    cost_model : CostModel
    budget : float
        In the cost model's unit.
    start, launch : int
        The plot the flight begins over, and the launch plot (return leg).
    max_observations : int
        The sampling limit.
    samples : int
        Fields to score on; above :data:`COARSE_ABOVE_PLOTS` plots scaled down with the field
        size (at least 4), the catalogue being coarser too.
    seed : int
        Seed of the sampled fields (salted with :data:`RANKING_SEED_SALT`).
    rule : {"best", "densest-whole"}
        ``"densest-whole"``: today's ``Lattice`` choice (:func:`densest_whole`), scored on the
        same fields.
    screen_samples, screen_tol, keep
        The screening stage: ``keep`` designs go on to the full scoring.
    screen_by : {"coverage", "bp"}
        Screen by the coverage objective of :mod:`~fieldscout.strategies.coverage` under the
        prior (one clamped-window pass for the model, then no BP per design: about 20 times
        faster; measured on M1/M2 at 600-1000 m and 20-60 kJ, the design the full scoring of
        every candidate picks is always in its top 12), or by BP on ``screen_samples`` fields
        with tolerance ``screen_tol``.

    Returns
    -------
    ChosenDesign

    See Also
    --------
    fit_to_budget, candidate_designs, densest_whole
    """
    return best_designs(model, cost_model, [(budget, start, launch, max_observations)], samples=samples, seed=seed,
                        rule=rule, screen_samples=screen_samples, screen_tol=screen_tol, keep=keep,
                        screen_by=screen_by)[0]


def best_designs(
    model: PairwiseMRF,
    cost_model: CostModel,
    missions: Sequence[tuple[float, int, int, int]],
    **options: Any,
) -> list[ChosenDesign]:
    """:func:`best_design` (with its keyword ``options``) for each ``(budget, start, launch,
    max_observations)`` of ``missions``: the same designs, bit for bit, and cached alike. Every
    mission and option is checked before any work; the finalists of every ranking are scored
    together. On a large field their photos are then drawn in one pass of :func:`drawn_scores`,
    where a smaller budget's design that begins as a larger budget's (the same lattice, cut
    shorter) shares its draws: the survey ranks designs for its whole budget and for part of it
    before take-off."""
    opts = _ranking_options(**options)
    checked = [_check_mission(model.grid, *m) for m in missions]
    mkey = _model_key(model)
    keys = [(mkey, cost_model, *m, *opts.values()) for m in checked]
    found: dict[tuple, ChosenDesign | _Finalists] = {}
    for key, mission in zip(keys, checked, strict=True):
        if key in found:  # asked twice: as a second best_design call, a cache hit
            _STATS["hits"] += 1
            continue
        found[key] = _ranking(model, cost_model, mission, key, **opts)
    pending = [r for r in found.values() if isinstance(r, _Finalists)]
    if pending:
        first = pending[0]  # one model, one seed and one number of samples: the same fields
        scores = _score_sets(model, [f.plots for r in pending for _, _, f in r.finalists], first.fields,
                             first.n_fields, first.seed)
        for r in pending:
            found[r.key] = _chosen(r, scores[: len(r.finalists)], cost_model)
            scores = scores[len(r.finalists):]
    return [found[key] for key in keys]  # type: ignore[misc]


def _ranking_options(samples: int = 16, seed: int = 0, rule: str = "best", screen_samples: int = 2,
                     screen_tol: float = 0.1, keep: int = 16, screen_by: str = "coverage") -> dict[str, Any]:
    """:func:`best_design`'s options, checked, in the order of the rankings' cache key."""
    if rule not in RULES:
        raise InputError(f"unknown design rule {rule!r}; choose from {', '.join(RULES)}")
    for name, v in (("samples", samples), ("screen_samples", screen_samples), ("keep", keep)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise InputError(f"{name} must be a positive integer, got {v!r}")
    if screen_by not in ("coverage", "bp"):
        raise InputError(f"screen_by must be 'coverage' or 'bp', got {screen_by!r}")
    return {"samples": int(samples), "seed": int(seed), "rule": rule, "screen_samples": int(screen_samples),
            "screen_tol": float(screen_tol), "keep": int(keep), "screen_by": screen_by}


@dataclass(frozen=True, eq=False)
class _Finalists:
    """A ranking's designs left to score: its cache key, budget and what the scores need."""

    key: tuple
    budget: float
    finalists: list[tuple[Design, Order, _Flight]]
    n_pruned: int
    n_fields: int
    fields: NDArray[np.int8] | None  # None: drawn scores (a large field)
    seed: int
    rule: str


def _score_sets(model: PairwiseMRF, plot_sets: Sequence[NDArray[np.int64]], fields: NDArray[np.int8] | None,
                n_fields: int, seed: int) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Expected and realised CES per set on the sampled ``fields``, or drawn (``None``: a large
    field; realised CES nan)."""
    if fields is not None:
        return [_scores(model, p, fields) for p in plot_sets]
    exp = drawn_scores(model, plot_sets, n_fields, seed)
    return [(e, np.full(n_fields, np.nan)) for e in exp]


def _ranking(model: PairwiseMRF, cost_model: CostModel, mission: tuple[float, int, int, int], key: tuple, *,
             samples: int, seed: int, rule: str, screen_samples: int, screen_tol: float, keep: int,
             screen_by: str) -> ChosenDesign | _Finalists:
    """One ranking of :func:`best_design` (a checked mission and options) up to its finalists,
    or its answer when cached or when the rule leaves nothing to rank."""
    grid = model.grid
    budget, start, launch, max_observations = mission
    mkey = key[0]
    if key in _RANKINGS:
        _STATS["hits"] += 1
        _RANKINGS.move_to_end(key)
        return _RANKINGS[key]
    _STATS["misses"] += 1
    n = grid.n_plots
    # a larger field averages over more plots per sampled field: fewer fields give the same precision
    n_fields = ranking_draws(n, int(samples))
    drawn = n > DRAWN_ABOVE_PLOTS
    fields = None if drawn else _sampled_fields(model, mkey, n_fields, int(seed))

    if rule == "densest-whole":
        name, plots = densest_whole(model, cost_model, budget, start, launch, max_observations)
        arr = np.asarray(plots, dtype=np.int64)
        flight = _fly(arr, grid, cost_model, budget, start, launch, max_observations, fill=False)
        expected, realised = _score_sets(model, [arr], fields, n_fields, int(seed))[0]
        params = _today(grid, model.mask, name).params
        chosen = ChosenDesign(name, params, "serpentine", tuple(plots), flight.budget_used, float(expected.mean()),
                              _se(expected), float(realised.mean()), n_fields, rule, 1, 1)
        return _remember(key, chosen)

    designs, flat, seq_starts, chunks = _catalogue_orders(grid, model.mask, start, cost_model.metric)
    flights = _fly_many(flat, seq_starts, grid, cost_model, budget, start, launch, max_observations, fill=True,
                        chunks=chunks)
    cands = [(designs[i // len(ORDERS)], ORDERS[i % len(ORDERS)], f) for i, f in enumerate(flights)]
    pruned = _prune(cands, n)
    log.info("%d designs x %d orders fitted to %.6g %s; %d left after pruning", len(designs), len(ORDERS),
             budget, cost_model.budget_unit, len(pruned))
    finalists = pruned
    # one field of a large grid averages over as many plots as many small fields
    screen = min(int(screen_samples) if n <= COARSE_ABOVE_PLOTS else 1, n_fields)
    if n > SAMPLE_PLOTS:
        keep = max(MIN_FINALISTS if drawn else 6, math.ceil(keep * SAMPLE_PLOTS / n))
    if len(pruned) > keep:
        if screen_by == "coverage":
            # the coverage objective of each design under the prior (no BP per design): on the
            # paper's models it ranks the design the full scoring picks within its top 12
            # (on a large field for the fitted designs' plots only: the rest count for nothing)
            values = _prior_coverage(model, mkey, np.concatenate([f.plots for _, _, f in pruned])
                                     if drawn else None)
            rough = objective_values(values, [f.plots for _, _, f in pruned], "coverage")
        elif fields is not None:
            rough = np.array([_scores(model, f.plots, fields[:screen], tol=screen_tol)[0].mean()
                              for _, _, f in pruned])
        else:
            rough = drawn_scores(model, [f.plots for _, _, f in pruned], screen, int(seed)).mean(axis=1)
        # stable: ties keep the catalogue order
        best_first = np.argsort(-rough, kind="stable")[:keep]
        finalists = [pruned[i] for i in np.sort(best_first)]
        log.info("screened %d designs (%s); scoring the best %d on %d fields",
                 len(pruned), screen_by, len(finalists), n_fields)
    return _Finalists(key, budget, finalists, len(pruned), n_fields, fields, int(seed), rule)


def _chosen(r: _Finalists, scores: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
            cost_model: CostModel) -> ChosenDesign:
    """The finalist of best expected CES (then smaller budget use, then catalogue order)."""
    finalists = r.finalists
    means = np.array([e.mean() for e, _ in scores])
    used = np.array([f.budget_used for _, _, f in finalists])
    rank = np.lexsort((np.arange(len(finalists)), used, -means))  # CES, then budget, then catalogue
    d, o, f = finalists[rank[0]]
    runners = tuple((finalists[i][0].name, finalists[i][1], float(means[i])) for i in rank[1:5])
    expected, realised = scores[rank[0]]
    chosen = ChosenDesign(d.name, d.params, o, tuple(f.plots.tolist()), f.budget_used, float(expected.mean()),
                          _se(expected), float(realised.mean()), r.n_fields, r.rule, r.n_pruned, len(finalists),
                          runners)
    log.info("best design for %.6g %s: %s (%s), %d photos, expected CES %.3f +- %.3f", r.budget,
             cost_model.budget_unit, d.name, o, chosen.photos, chosen.expected_ces, chosen.ces_se)
    return _remember(r.key, chosen)


_Catalogue = tuple[list[Design], NDArray[np.int64], NDArray[np.int64], tuple[NDArray[np.int64], NDArray[np.int64]]]
_ORDERS_CACHE: OrderedDict[tuple, _Catalogue] = OrderedDict()


def _catalogue_orders(grid: FieldGrid, mask: NDArray[np.bool_], start: int, metric: Metric) -> _Catalogue:
    """The catalogue and each design's flight orders (``ORDERS`` per design, design-major: order
    i is ``flat[starts[i]:starts[i + 1]]``) with their :func:`_chunk_boxes`, cached: they depend
    on the start plot but not on the budget."""
    key = (grid.rows, grid.cols, grid.plot_size_m, grid.plot_length_m, mask.tobytes(), start, metric)
    if key not in _ORDERS_CACHE:
        designs = candidate_designs(grid, mask)
        # every design's flight_order in one compiled pass (the same plots: a large field's
        # ~1,350 orders cost 0.2 s of numpy calls one by one)
        sizes = np.array([d.n_photos for d in designs], dtype=np.int64)
        plots = np.concatenate([d.plots for d in designs]) if designs else np.zeros(0, dtype=np.int64)
        line_starts = [d.line_starts for d in designs]
        n_lines = np.array([ls.size - 1 for ls in line_starts], dtype=np.int64)
        lines = np.concatenate(line_starts) if designs else np.zeros(0, dtype=np.int64)
        rows_first = np.array([d.orientation == "rows" for d in designs], dtype=np.bool_)
        starts = np.zeros(len(designs) * len(ORDERS) + 1, dtype=np.int64)
        starts[1:] = np.cumsum(np.repeat(sizes, len(ORDERS)))
        flat = np.empty(int(starts[-1]), dtype=np.int64)
        _all_flight_orders(plots, np.concatenate(([0], np.cumsum(sizes))), lines,
                           np.concatenate(([0], np.cumsum(n_lines + 1))), rows_first, grid.cols, int(start),
                           grid.offset_distances_m(metric), starts, flat)
        _ORDERS_CACHE[key] = (designs, flat, starts, _chunk_boxes(flat, starts, grid.cols))
        if len(_ORDERS_CACHE) > 16:
            _ORDERS_CACHE.popitem(last=False)
    _ORDERS_CACHE.move_to_end(key)
    return _ORDERS_CACHE[key]


@njit(cache=True)
def _all_flight_orders(plots, plot_starts, lines, line_offsets, rows_first, cols, start, table, out_starts, out):
    """:func:`flight_order` of design ``i`` (its plots ``plots[plot_starts[i]:]``, its line starts
    ``lines[line_offsets[i]:line_offsets[i + 1]]``) in both orders, serpentine then out-and-back,
    written at ``out[out_starts[2 i]:]`` and ``out[out_starts[2 i + 1]:]``."""
    r0 = start // cols
    c0 = start - r0 * cols
    for i in range(plot_starts.size - 1):
        base = plot_starts[i]
        ls = lines[line_offsets[i]:line_offsets[i + 1]]
        n_lines = ls.size - 1
        if n_lines < 1:
            continue
        pos = r0 if rows_first[i] else c0
        first_p = plots[base + ls[0]]
        last_p = plots[base + ls[n_lines - 1]]
        first_pos = first_p // cols if rows_first[i] else first_p % cols
        last_pos = last_p // cols if rows_first[i] else last_p % cols
        flip = abs(pos - last_pos) < abs(pos - first_pos)
        idx = np.arange(n_lines)
        if flip:
            idx = idx[::-1].copy()
        for o in range(2):
            order = idx.copy()
            if o == 1:  # out-and-back: every other line going away, the rest on the way back
                m = 0
                for j in range(0, n_lines, 2):
                    order[m] = idx[j]
                    m += 1
                back = (n_lines - 1) if (n_lines - 1) % 2 == 1 else n_lines - 2
                for j in range(back, 0, -2):
                    order[m] = idx[j]
                    m += 1
            head = order[0]
            a = plots[base + ls[head]]
            b = plots[base + ls[head + 1] - 1]
            da = table[abs(a // cols - r0), abs(a % cols - c0)]
            db = table[abs(b // cols - r0), abs(b % cols - c0)]
            first_forward = da <= db
            w = out_starts[2 * i + o]
            for j in range(n_lines):
                ln = order[j]
                lo = ls[ln]
                hi = ls[ln + 1]
                if (j % 2 == 0) == first_forward:
                    for q in range(lo, hi):
                        out[w] = plots[base + q]
                        w += 1
                else:
                    for q in range(hi - 1, lo - 1, -1):
                        out[w] = plots[base + q]
                        w += 1


def _se(scores: NDArray[np.float64]) -> float:
    return float(scores.std(ddof=1) / np.sqrt(scores.size)) if scores.size > 1 else 0.0


def _remember(key: tuple, chosen: ChosenDesign) -> ChosenDesign:
    _RANKINGS[key] = chosen
    if len(_RANKINGS) > CACHE_SIZE:
        _RANKINGS.popitem(last=False)
    return chosen
