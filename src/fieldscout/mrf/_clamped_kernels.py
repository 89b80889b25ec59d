"""Compiled kernel: what one more photo would tell about the plots around it.

For each candidate plot, each possible camera outcome is applied as evidence inside a window
around the candidate, loopy BP reruns there from the current messages (the window's edges held),
and the max-marginal of every plot in the window is recorded, averaged over the outcomes with
their predictive probabilities. See :func:`fieldscout.mrf.clamped.photo_value_windows`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# numba's cache of a kernel here holds the code of the kernels it calls from _kernels.py, and is
# renewed only when this file changes: edit it (this comment will do) when those change
from ._kernels import max_marginal, run_from_plot


@njit(cache=True, nogil=True)
def _window_max_marginals(phi, msgs, out, weight):
    """``out += weight * max_k b(r, c, k)`` for every plot of the window arrays (not through
    :func:`max_marginal`: ``weight * m / s`` and ``weight * (m / s)`` are not the same float)."""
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



@njit(cache=True, nogil=True)
def _window_bounds(r, c, rows, cols, half_r, half_c):
    return max(r - half_r, 0), min(r + half_r + 1, rows), max(c - half_c, 0), min(c + half_c + 1, cols)


_MULT = np.uint64(0x517CC1B727220A95)


@njit(cache=True, nogil=True, inline="always")
def _mix(h, v):
    return (((h << np.uint64(5)) | (h >> np.uint64(59))) ^ v) * _MULT


@njit(cache=True, parallel=True)
def plot_signatures(phi, msgs, r0, r1, c0, c1, quantum, out):
    """``out[r, c]`` for the plots of rows ``r0:r1`` and columns ``c0:c1``: a 64-bit hash of
    what BP reads at the plot, its evidence divided by its largest value (BP does not see a
    plot's scale) and its four incoming messages, each rounded to a multiple of ``quantum``."""
    k = phi.shape[2]
    inv_q = 1.0 / quantum
    for rr in prange(r0, r1):
        for cc in range(c0, c1):
            h = np.uint64(0)
            m = 0.0
            for x in range(k):
                if phi[rr, cc, x] > m:
                    m = phi[rr, cc, x]
            scale = inv_q / m if m > 0.0 else 0.0
            for x in range(k):
                h = _mix(h, np.uint64(np.int64(np.floor(phi[rr, cc, x] * scale + 0.5))))
            for d in range(4):
                for x in range(k):
                    h = _mix(h, np.uint64(np.int64(np.floor(msgs[d, rr, cc, x] * inv_q + 0.5))))
            out[rr, cc] = h


@njit(cache=True, parallel=True)
def window_signatures(plot_sig, cand_r, cand_c, half_r, half_c, out):
    """A 64-bit signature of what the clamped-window inference of each candidate reads.

    The inference for candidate t reads the evidence and the messages of its BP window (and the
    window's place on the grid, which decides where it is clipped); two candidates with the same
    inputs get the same answer. ``out[t]`` hashes the window's clipping (the candidate's offsets
    from the window's sides) and the :func:`plot_signatures` of its plots, row by row. Equal
    inputs give equal signatures; equal signatures are checked by :func:`windows_agree`.
    """
    rows, cols = plot_sig.shape
    for t in prange(cand_r.shape[0]):
        r = cand_r[t]
        c = cand_c[t]
        r0, r1, c0, c1 = _window_bounds(r, c, rows, cols, half_r, half_c)
        h = np.uint64(0)
        for v in (r - r0, r1 - r, c - c0, c1 - c):
            h = _mix(h, np.uint64(v))
        for rr in range(r0, r1):
            for cc in range(c0, c1):
                h = _mix(h, plot_sig[rr, cc])
        out[t] = h


@njit(cache=True, parallel=True)
def windows_agree(plot_sig, cand_r, cand_c, rep, half_r, half_c, out):
    """``out[t]``: candidate t's BP window has the clipping of candidate ``rep[t]``'s and the
    same plot signatures cell by cell. This catches a collision of two windows' signatures; one
    of two plots' 64-bit signatures (about 2^-64 a pair) would pass."""
    rows, cols = plot_sig.shape
    for t in prange(cand_r.shape[0]):
        a_r0, a_r1, a_c0, a_c1 = _window_bounds(cand_r[t], cand_c[t], rows, cols, half_r, half_c)
        s = rep[t]
        b_r0, b_r1, b_c0, b_c1 = _window_bounds(cand_r[s], cand_c[s], rows, cols, half_r, half_c)
        ok = (cand_r[t] - a_r0 == cand_r[s] - b_r0 and a_r1 - cand_r[t] == b_r1 - cand_r[s]
              and cand_c[t] - a_c0 == cand_c[s] - b_c0 and a_c1 - cand_c[t] == b_c1 - cand_c[s])
        i = 0
        while ok and i < a_r1 - a_r0:
            for j in range(a_c1 - a_c0):
                if plot_sig[a_r0 + i, a_c0 + j] != plot_sig[b_r0 + i, b_c0 + j]:
                    ok = False
                    break
            i += 1
        out[t] = ok


@njit(cache=True, nogil=True)
def _draw_clamps(lphi, lm, sendm, set_r, set_c, lo, hi, uniforms, f, tol, max_sweeps, belief):
    """Clamp the plots ``lo:hi`` of the flat set arrays one after the other, each to the class
    its current beliefs draw with ``uniforms[f, plot]`` (inverse CDF), rerunning BP from it."""
    cols = lphi.shape[1]
    k = lphi.shape[2]
    for m in range(lo, hi):
        r = set_r[m]
        c = set_c[m]
        tot = 0.0
        for x in range(k):
            b = lphi[r, c, x] * lm[0, r, c, x] * lm[1, r, c, x] * lm[2, r, c, x] * lm[3, r, c, x]
            belief[x] = b
            tot += b
        if tot <= 0.0:
            continue
        u = uniforms[f, r * cols + c] * tot
        pick = k - 1
        acc = 0.0
        for x in range(k):
            acc += belief[x]
            if u < acc and belief[x] > 0.0:
                pick = x
                break
        while belief[pick] <= 0.0:  # rounding at the top end: the last allowed class
            pick -= 1
        for x in range(k):
            lphi[r, c, x] = 0.0
        lphi[r, c, pick] = 1.0
        run_from_plot(lphi, lm, sendm, r, c, tol, max_sweeps)


@njit(cache=True, nogil=True)
def _utility(lphi, lm, inside):
    rows, cols, _ = lphi.shape
    total = 0.0
    for r in range(rows):
        for c in range(cols):
            if inside[r, c]:
                total += max_marginal(lphi, lm, r, c)
    return total


@njit(cache=True, parallel=True)
def drawn_utilities(phi, msgs, sendm, inside, set_r, set_c, starts, groups, group_starts, shared, uniforms, tol,
                    max_sweeps, out):
    """``out[s, f]``: the utility (sum over ``inside`` of the max-marginal) after clamping the
    plots of set ``s`` (``set_r/set_c[starts[s]:starts[s + 1]]``) one after the other, each to
    the class its current beliefs draw with the uniform ``uniforms[f, plot]`` (inverse CDF), BP
    rerun from the plot after each clamp (:func:`run_from_plot`, to ``tol``). Every (set, draw)
    pair starts from ``phi`` and ``msgs``, which are left as they are.

    The sets ``groups[group_starts[g]:group_starts[g + 1]]`` begin with the same ``shared[g]``
    plots: a group's draw clamps them once and each set goes on from a copy of that state,
    which is the state its own clamps would reach (the same plots, uniforms and order): the
    same floats as drawing each set alone."""
    k = phi.shape[2]
    n_groups = group_starts.shape[0] - 1
    n_draws = uniforms.shape[0]
    for task in prange(n_groups * n_draws):
        g = task // n_draws
        f = task - g * n_draws
        belief = np.empty(k)
        first = groups[group_starts[g]]
        pphi = phi.copy()
        pm = msgs.copy()
        _draw_clamps(pphi, pm, sendm, set_r, set_c, starts[first], starts[first] + shared[g], uniforms, f, tol,
                     max_sweeps, belief)
        last = group_starts[g + 1] - 1
        for i in range(group_starts[g], last + 1):
            s = groups[i]
            if i < last:
                lphi = pphi.copy()
                lm = pm.copy()
            else:  # the last set goes on from the shared state itself
                lphi = pphi
                lm = pm
            _draw_clamps(lphi, lm, sendm, set_r, set_c, starts[s] + shared[g], starts[s + 1], uniforms, f, tol,
                         max_sweeps, belief)
            out[s, f] = _utility(lphi, lm, inside)
