"""What one more photo would tell: clamped-window inference around candidate plots.

Observing plot i (with outcome y, drawn from its predictive distribution) moves the beliefs of the
plots around it. :func:`photo_value_windows` runs that inference for many candidates at once, in a
compiled parallel kernel: each outcome is applied as evidence inside a window around i, loopy BP
reruns there from the current messages with the window's edges held fixed, and the expected
max-marginal of every plot of a (smaller) record window is returned. This is the quantity behind
the paper's Eq. 4 (its disk sum) and behind the survey strategy's coverage objective
``a(i, j) = E_y[max_k P(x_j = k | photos, y at i)]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from . import _clamped_kernels, _kernels
from .belief_propagation import Posterior

__all__ = ["MIN_REUSE_TOL", "PhotoValueRuns", "PhotoValueWindows", "drawn_utilities", "photo_value_runs",
           "photo_value_windows"]


@dataclass(frozen=True, eq=False)
class PhotoValueWindows:
    """Per candidate plot, the expected max-marginals of the plots around it after its photo.

    Attributes
    ----------
    candidates : ndarray (n,)
        Plot indices.
    half : (int, int)
        Record window half-widths (rows, cols); windows are ``(2 * half_r + 1, 2 * half_c + 1)``.
    expected : ndarray (n, 2 * half_r + 1, 2 * half_c + 1)
        ``E_y[max_k P(x_j = k | photos, y at candidate)]`` for the plot j at each offset; NaN
        off the grid.
    now : ndarray, same shape
        The current max-marginal of those plots.
    """

    candidates: NDArray[np.int64]
    half: tuple[int, int]
    expected: NDArray[np.float64]
    now: NDArray[np.float64]

    def offsets(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Row and column offsets of the window cells, each of the window's shape."""
        hr, hc = self.half
        dr, dc = np.mgrid[-hr: hr + 1, -hc: hc + 1]
        return dr, dc


def photo_value_windows(posterior: Posterior, candidates: ArrayLike, half: tuple[int, int],
                        **options: Any) -> PhotoValueWindows:
    """Expected max-marginals around each candidate after photographing it: the windows of
    :func:`photo_value_runs` (same arguments), one per candidate."""
    return photo_value_runs(posterior, candidates, half, **options).windows()


#: The finest ``reuse_tol``: inputs are rounded to multiples of it as 64-bit integers, and BP's
#: inputs (at most 1) stay far inside their range above it.
MIN_REUSE_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class PhotoValueRuns:
    """:class:`PhotoValueWindows` before the shared runs are copied out to their candidates:
    candidate ``t``'s windows are ``expected[source[t]]`` and ``now[source[t]]``. On a large
    field most candidates share a few thousand runs, and the copies would cost more than the
    runs (what :meth:`fieldscout.strategies.coverage.CoverageValues.from_posterior` reads)."""

    candidates: NDArray[np.int64]
    half: tuple[int, int]
    expected: NDArray[np.float64]  # (runs, 2 * half_r + 1, 2 * half_c + 1)
    now: NDArray[np.float64]
    source: NDArray[np.int64]  # (candidates,)

    def windows(self) -> PhotoValueWindows:
        """Each candidate's own windows (the runs themselves when none is shared)."""
        if self.expected.shape[0] == self.candidates.size:
            return PhotoValueWindows(self.candidates, self.half, self.expected, self.now)
        return PhotoValueWindows(self.candidates, self.half, self.expected[self.source], self.now[self.source])


def photo_value_runs(
    posterior: Posterior,
    candidates: ArrayLike,
    half: tuple[int, int],
    *,
    bp_margin: int = 1,
    outcome_likelihoods: ArrayLike | None = None,
    tol: float = 3e-4,
    max_sweeps: int = 50,
    reuse_tol: float = 0.0,
) -> PhotoValueRuns:
    """Expected max-marginals around each candidate after photographing it, each shared run
    once (:meth:`PhotoValueRuns.windows` gives them per candidate).

    Parameters
    ----------
    posterior : Posterior
        The beliefs now (its messages are the warm start).
    candidates : array of int
        Plots to evaluate (inside the field, not yet observed).
    half : (int, int)
        Record window half-widths (rows, cols), e.g. the model's influence extent.
    bp_margin : int
        BP runs in the record window grown by this many plots on each side (its edges held).
    outcome_likelihoods : array (n_outcomes, K), optional
        ``P(outcome | true class)`` of the camera, e.g. a confusion matrix transposed
        (``confusion.T``); default the exact camera (the identity).
    tol, max_sweeps
        Convergence of each windowed BP run.
    reuse_tol : float
        When positive, candidates whose BP windows read the same inputs (the window's clipping
        by the grid's sides, each plot's evidence up to its scale, the messages) within
        ``reuse_tol`` everywhere share one run: far from the photos and the field's sides a
        stationary prior's windows are all alike, so a large field costs its distinct windows
        only. Each shared answer is within about ``reuse_tol`` of its own run (BP is smooth in
        its inputs; the runs themselves converge to ``tol``). 0: every candidate is run.
    """
    grid = posterior.grid
    k = posterior.model.n_classes
    cand = grid.check_plots(np.atleast_1d(np.asarray(candidates, dtype=np.int64)), "candidate plot")
    hr, hc = (int(half[0]), int(half[1]))
    if hr < 0 or hc < 0 or bp_margin < 0:
        raise InputError(f"window half-widths must be >= 0, got {half!r} and bp_margin {bp_margin!r}")
    lik = np.eye(k) if outcome_likelihoods is None else np.asarray(outcome_likelihoods, dtype=np.float64)
    if lik.ndim != 2 or lik.shape[1] != k or np.any(lik < 0) or not np.all(np.isfinite(lik)):
        raise InputError(f"outcome_likelihoods must be an (outcomes, {k}) array of probabilities")
    if not (reuse_tol == 0 or reuse_tol >= MIN_REUSE_TOL):
        raise InputError(f"reuse_tol must be 0 or at least {MIN_REUSE_TOL:g}, got {reuse_tol!r}")
    window = (2 * hr + 1, 2 * hc + 1)
    source = np.arange(cand.size)
    if not cand.size:
        return PhotoValueRuns(cand, (hr, hc), np.empty((0, *window)), np.empty((0, *window)), source)
    r, c = np.divmod(cand, grid.cols)
    r, c = r.astype(np.int64), c.astype(np.int64)
    phi = np.ascontiguousarray(posterior.evidence)
    msgs = np.ascontiguousarray(posterior.messages)
    bp_r, bp_c = hr + bp_margin, hc + bp_margin
    run = source
    if reuse_tol > 0 and cand.size > 1:
        # each plot hashed once, each window from its plots' hashes
        plot_sig = np.zeros(grid.shape, dtype=np.uint64)
        box = (max(int(r.min()) - bp_r, 0), min(int(r.max()) + bp_r + 1, grid.rows),
               max(int(c.min()) - bp_c, 0), min(int(c.max()) + bp_c + 1, grid.cols))
        _clamped_kernels.plot_signatures(phi, msgs, *box, float(reuse_tol), plot_sig)
        sig = np.empty(cand.size, dtype=np.uint64)
        _clamped_kernels.window_signatures(plot_sig, r, c, bp_r, bp_c, sig)
        _, first, inverse = np.unique(sig, return_index=True, return_inverse=True)
        rep = first[inverse.ravel()]
        agree = np.empty(cand.size, dtype=np.bool_)
        _clamped_kernels.windows_agree(plot_sig, r, c, rep, bp_r, bp_c, agree)
        shared = np.where(agree, rep, source)  # a (vanishingly rare) hash collision runs its own
        run = np.flatnonzero(shared == source)
        slot = np.empty(cand.size, dtype=np.int64)
        slot[run] = np.arange(run.size)
        source = slot[shared]
    expected = np.empty((run.size, *window))
    now = np.empty((run.size, *window))
    _clamped_kernels.photo_value_kernel(
        phi, msgs, _kernels.send_matrices(posterior.model.psi_along, posterior.model.psi_across),
        np.ascontiguousarray(lik), r[run], c[run], bp_r, bp_c, hr, hc, float(tol), int(max_sweeps),
        expected, now)
    return PhotoValueRuns(cand, (hr, hc), expected, now, source)


def drawn_utilities(
    posterior: Posterior,
    plot_sets: Sequence[ArrayLike],
    uniforms: ArrayLike,
    *,
    tol: float = 1e-3,
    max_sweeps: int = 200,
) -> NDArray[np.float64]:
    """The utility (Eq. 2) after observing each plot set, its classes drawn from the beliefs.

    For each set and each row ``f`` of ``uniforms``, the plots of the set are clamped one after
    the other, in the set's order, each to the class that its beliefs given the plots clamped
    before it (loopy BP, rerun from the plot to ``tol`` after each clamp) draw with the uniform
    ``uniforms[f, plot]``, by inverse CDF. So the classes are a draw from the model's predictive
    joint (up to BP's approximation), the same uniforms for every set (common random numbers:
    sets that share plots are compared on nearly the same draws), and the utility is that of the
    beliefs at the end: ``E[sum_j max_k P(x_j = k | draw)]`` over rows of ``uniforms`` estimates
    the set's expected utility without sampling whole fields. Costs the sets' plots, not the
    field (apart from one copy of the messages per set and row).

    Parameters
    ----------
    posterior : Posterior
        The beliefs the draws start from (the prior, for a design's ranking).
    plot_sets : sequence of arrays of int
        Plots inside the field, not yet observed.
    uniforms : array (F, N)
        Uniforms in [0, 1), one per draw and plot.

    Returns
    -------
    ndarray (len(plot_sets), F)
    """
    grid = posterior.grid
    u = np.ascontiguousarray(uniforms, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != grid.n_plots:
        raise InputError(f"uniforms must have shape (draws, {grid.n_plots}), got {u.shape}")
    sets = [grid.check_plots(np.atleast_1d(np.asarray(p, dtype=np.int64)), "plot") for p in plot_sets]
    starts = np.zeros(len(sets) + 1, dtype=np.int64)
    starts[1:] = np.cumsum([p.size for p in sets])
    flat = np.concatenate(sets) if sets else np.zeros(0, dtype=np.int64)
    r, c = np.divmod(flat, grid.cols)
    out = np.zeros((len(sets), u.shape[0]))
    if len(sets) and u.shape[0]:
        groups, group_starts, shared = _shared_prefixes(sets)
        if (group_starts.size - 1) * u.shape[0] < numba.get_num_threads():
            # a group's sets run one after the other in one task: with fewer tasks than threads
            # that would leave threads idle, so each set runs alone (the same floats either way)
            groups, group_starts, shared = _shared_prefixes(sets, min_shared=None)
        _clamped_kernels.drawn_utilities(
            np.ascontiguousarray(posterior.evidence), np.ascontiguousarray(posterior.messages),
            _kernels.send_matrices(posterior.model.psi_along, posterior.model.psi_across),
            np.ascontiguousarray(posterior.model.mask.reshape(grid.shape)), r.astype(np.int64), c.astype(np.int64),
            starts, groups, group_starts, shared, u, float(tol), int(max_sweeps), out)
    return out


#: Sets that begin with at least this many of the same plots, in the same order, share those
#: clamps in :func:`drawn_utilities`: the plots a group shares are clamped once per draw, but its
#: sets then run one after the other, so a short shared beginning is not worth the parallelism.
MIN_SHARED_PREFIX = 64


def _common_start(a: NDArray[np.int64], b: NDArray[np.int64], limit: int) -> int:
    """How many of the first ``limit`` plots of ``a`` and ``b`` agree, position by position."""
    m = min(limit, a.size, b.size)
    differ = a[:m] != b[:m]
    return int(differ.argmax()) if differ.any() else m


def _shared_prefixes(sets: Sequence[NDArray[np.int64]], min_shared: int | None = MIN_SHARED_PREFIX,
                     ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Groups of sets that begin alike. Each set joins the group it shares the longest beginning
    with, if that is at least ``min_shared`` plots and does not shorten what the group's sets
    share already (a lone set's whole length does not count); else it starts a group of its own
    (``min_shared=None``: every set alone). Returns the sets by group
    (``groups[group_starts[g]:group_starts[g + 1]]``) and each group's shared length."""
    members: list[list[int]] = []
    shared: list[int] = []
    for i, p in enumerate(sets):
        best, best_len = -1, -1
        if min_shared is not None:
            for g, group in enumerate(members):
                same = _common_start(sets[group[0]], p, shared[g])
                if same >= min_shared and (len(group) == 1 or same >= shared[g]) and same > best_len:
                    best, best_len = g, same
        if best >= 0:
            members[best].append(i)
            shared[best] = best_len
        else:
            members.append([i])
            shared.append(p.size)
    group_starts = np.zeros(len(members) + 1, dtype=np.int64)
    group_starts[1:] = np.cumsum([len(g) for g in members])
    return (np.array([i for g in members for i in g], dtype=np.int64), group_starts,
            np.array(shared, dtype=np.int64))
