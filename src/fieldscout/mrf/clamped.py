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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from . import _clamped_kernels, _kernels
from .belief_propagation import Posterior

__all__ = ["PhotoValueWindows", "photo_value_windows"]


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


def photo_value_windows(
    posterior: Posterior,
    candidates: ArrayLike,
    half: tuple[int, int],
    *,
    bp_margin: int = 1,
    outcome_likelihoods: ArrayLike | None = None,
    tol: float = 3e-4,
    max_sweeps: int = 50,
) -> PhotoValueWindows:
    """Expected max-marginals around each candidate after photographing it.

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
    shape = (cand.size, 2 * hr + 1, 2 * hc + 1)
    expected = np.empty(shape)
    now = np.empty(shape)
    if cand.size:
        r, c = np.divmod(cand, grid.cols)
        _clamped_kernels.photo_value_kernel(
            np.ascontiguousarray(posterior.evidence), np.ascontiguousarray(posterior.messages),
            _kernels.send_matrices(posterior.model.psi_along, posterior.model.psi_across),
            np.ascontiguousarray(lik), r.astype(np.int64), c.astype(np.int64), hr + bp_margin, hc + bp_margin,
            hr, hc, float(tol), int(max_sweeps), expected, now)
    return PhotoValueWindows(cand, (hr, hc), expected, now)
