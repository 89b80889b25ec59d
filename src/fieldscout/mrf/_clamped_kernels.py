"""Compiled kernel: what one more photo would tell about the plots around it.

For each candidate plot, each possible camera outcome is applied as evidence inside a window
around the candidate, loopy BP reruns there from the current messages (the window's edges held),
and the max-marginal of every plot in the window is recorded, averaged over the outcomes with
their predictive probabilities. See :func:`fieldscout.mrf.clamped.photo_value_windows`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._kernels import run_from_plot


@njit(cache=True, nogil=True)
def _window_max_marginals(phi, msgs, out, weight):
    """``out += weight * max_k b(r, c, k)`` for every plot of the window arrays."""
    rows, cols, k = phi.shape
    for r in range(rows):
        for c in range(cols):
            s = 0.0
            m = 0.0
            for x in range(k):
                b = phi[r, c, x] * msgs[0, r, c, x] * msgs[1, r, c, x] * msgs[2, r, c, x] * msgs[3, r, c, x]
                s += b
                if b > m:
                    m = b
            if s > 0.0:
                out[r, c] += weight * m / s


@njit(cache=True, parallel=True)
def photo_value_kernel(phi, msgs, sendm, outcome_lik, cand_r, cand_c, bp_half_r, bp_half_c, rec_half_r,
                       rec_half_c, tol, max_sweeps, out, out_now):
    """For candidate t at (cand_r[t], cand_c[t]):

    ``out[t, dr + rec_half_r, dc + rec_half_c]`` = E_y[ max_k P(x_j = k | photos, y at t) ] for the
    plot j at offset (dr, dc), where y runs over the camera outcomes with likelihood rows
    ``outcome_lik[y, :] = P(y | true class)``; ``out_now[t, ...]`` = the current max-marginal of j.
    Offsets outside the grid are NaN. BP runs in a window of half-widths (bp_half_r, bp_half_c).
    """
    rows, cols, k = phi.shape
    n_out = outcome_lik.shape[0]
    n = cand_r.shape[0]
    h = 2 * rec_half_r + 1
    w = 2 * rec_half_c + 1
    for t in prange(n):
        r = cand_r[t]
        c = cand_c[t]
        r0 = max(r - bp_half_r, 0)
        r1 = min(r + bp_half_r + 1, rows)
        c0 = max(c - bp_half_c, 0)
        c1 = min(c + bp_half_c + 1, cols)
        base_phi = phi[r0:r1, c0:c1, :].copy()
        base_msgs = msgs[:, r0:r1, c0:c1, :].copy()
        lr = r - r0
        lc = c - c0
        # predictive distribution of the outcomes: P(y) = sum_x b(x) P(y | x)
        belief = np.empty(k)
        tot = 0.0
        for x in range(k):
            b = base_phi[lr, lc, x] * base_msgs[0, lr, lc, x] * base_msgs[1, lr, lc, x] \
                * base_msgs[2, lr, lc, x] * base_msgs[3, lr, lc, x]
            belief[x] = b
            tot += b
        for x in range(k):
            belief[x] = belief[x] / tot if tot > 0.0 else 1.0 / k
        acc = np.zeros((r1 - r0, c1 - c0))
        now = np.zeros((r1 - r0, c1 - c0))
        _window_max_marginals(base_phi, base_msgs, now, 1.0)
        lphi = base_phi.copy()
        for y in range(n_out):
            py = 0.0
            for x in range(k):
                py += belief[x] * outcome_lik[y, x]
            if py <= 1e-12:
                continue
            for x in range(k):
                lphi[lr, lc, x] = base_phi[lr, lc, x] * outcome_lik[y, x]
            lm = base_msgs.copy()
            run_from_plot(lphi, lm, sendm, lr, lc, tol, max_sweeps)
            _window_max_marginals(lphi, lm, acc, py)
        for i in range(h):
            for j in range(w):
                rr = r + i - rec_half_r
                cc = c + j - rec_half_c
                if rr < 0 or rr >= rows or cc < 0 or cc >= cols or rr < r0 or rr >= r1 or cc < c0 or cc >= c1:
                    out[t, i, j] = np.nan
                    out_now[t, i, j] = np.nan
                else:
                    out[t, i, j] = acc[rr - r0, cc - c0]
                    out_now[t, i, j] = now[rr - r0, cc - c0]
