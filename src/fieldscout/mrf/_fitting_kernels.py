"""Compiled Bethe free-energy terms for parameter fitting (numba).

One pass over the plots and edges of a converged BP state gives the Bethe ``log Z`` and the
expected sufficient statistics of the parametric family (class counts, along-row and
across-row pair features) under the node and pairwise beliefs. NumPy would need some forty
small array operations for the same, which dominate the cost of a fit on a 17 x 25 field.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# numba's cache of a kernel here holds the code of the kernels it calls from _kernels.py, and is
# renewed only when this file changes: edit it (this comment will do) when those change
from ._kernels import run_from_plot


@njit(cache=True, nogil=True)
def bethe_terms(phi, log_phi, msgs, feat, log_t, log_o, inside, degree, counts):
    """Bethe ``log Z`` and the expected statistics of one BP state.

    Parameters
    ----------
    phi : (rows, cols, K)
        BP evidence times unary potential, any positive scale per plot; zero rows outside.
    log_phi : (rows, cols, K)
        The exact log of the same factor (``-inf`` for ruled-out classes).
    msgs : (4, rows, cols, K)
        Converged messages (FROM_LEFT, FROM_RIGHT, FROM_UP, FROM_DOWN).
    feat : (K, K)
        Pair feature ``F``.
    log_t, log_o : (K, K)
        Exact pair log-potentials along and across rows.
    inside : (rows, cols) bool
    degree : (rows, cols) float
        Number of in-field neighbours.
    counts : (K,) float, output
        Expected number of plots of each class.

    Returns
    -------
    log_z, stat_t, stat_o : float
        Bethe log partition function, and the expected sum of ``F`` over along-row and over
        across-row edges. ``log_z`` is ``nan`` when some in-field plot has zero belief mass.
    """
    rows, cols, k = phi.shape
    max_t, max_o = log_t.max(), log_o.max()
    psi_t = np.exp(log_t - max_t)
    psi_o = np.exp(log_o - max_o)
    # with every pair allowed, an edge's sum of v (log psi - log v) over its K^2 pair beliefs v is
    # max log psi + log s - sum of its two marginals times the log cavities: 2K + 1 logarithms
    # instead of K^2 (the logarithms were most of this kernel's time)
    no_zero_pair = np.isfinite(max_t) and np.isfinite(max_o) and np.all(psi_t > 0.0) and np.all(psi_o > 0.0)
    row_sum = np.empty(k)
    col_sum = np.empty(k)
    counts[:] = 0.0
    log_z = 0.0
    b = np.empty(k)
    cav_a = np.empty(k)
    cav_b = np.empty(k)
    joint = np.empty((k, k))
    for r in range(rows):
        for c in range(cols):
            if not inside[r, c]:
                continue
            s = 0.0
            for x in range(k):
                v = phi[r, c, x] * msgs[0, r, c, x] * msgs[1, r, c, x] * msgs[2, r, c, x] * msgs[3, r, c, x]
                b[x] = v
                s += v
            if not s > 0.0:
                return np.nan, 0.0, 0.0
            ent = 0.0
            for x in range(k):
                v = b[x] / s
                counts[x] += v
                if v > 0.0:
                    log_z += v * log_phi[r, c, x]
                    ent += v * np.log(v)
            log_z += (degree[r, c] - 1.0) * ent  # - (d - 1) H(b_i)
    stat_t = 0.0
    stat_o = 0.0
    for side in range(2):
        r_end = rows if side == 0 else rows - 1
        c_end = cols - 1 if side == 0 else cols
        for r in range(r_end):
            for c in range(c_end):
                r2 = r if side == 0 else r + 1
                c2 = c + 1 if side == 0 else c
                if not (inside[r, c] and inside[r2, c2]):
                    continue
                for x in range(k):
                    if side == 0:  # cavities: all messages but the partner's
                        cav_a[x] = phi[r, c, x] * msgs[0, r, c, x] * msgs[2, r, c, x] * msgs[3, r, c, x]
                        cav_b[x] = phi[r2, c2, x] * msgs[1, r2, c2, x] * msgs[2, r2, c2, x] * msgs[3, r2, c2, x]
                    else:
                        cav_a[x] = phi[r, c, x] * msgs[0, r, c, x] * msgs[1, r, c, x] * msgs[2, r, c, x]
                        cav_b[x] = phi[r2, c2, x] * msgs[0, r2, c2, x] * msgs[1, r2, c2, x] * msgs[3, r2, c2, x]
                s = 0.0
                for x in range(k):
                    for y in range(k):
                        v = cav_a[x] * (psi_t[x, y] if side == 0 else psi_o[x, y]) * cav_b[y]
                        joint[x, y] = v
                        s += v
                if not s > 0.0:
                    return np.nan, 0.0, 0.0
                acc = 0.0
                if no_zero_pair:
                    row_sum[:] = 0.0
                    col_sum[:] = 0.0
                    for x in range(k):
                        for y in range(k):
                            v = joint[x, y]
                            row_sum[x] += v
                            col_sum[y] += v
                            acc += v * feat[x, y]
                    term = np.log(s) + (max_t if side == 0 else max_o)
                    for x in range(k):
                        if row_sum[x] > 0.0:
                            term -= row_sum[x] / s * np.log(cav_a[x])
                        if col_sum[x] > 0.0:
                            term -= col_sum[x] / s * np.log(cav_b[x])
                    log_z += term
                    if side == 0:
                        stat_t += acc / s
                    else:
                        stat_o += acc / s
                    continue
                for x in range(k):
                    for y in range(k):
                        v = joint[x, y] / s
                        if v > 0.0:
                            lp = log_t[x, y] if side == 0 else log_o[x, y]
                            log_z += v * (lp - np.log(v))
                            acc += v * feat[x, y]
                if side == 0:
                    stat_t += acc
                else:
                    stat_o += acc
    return log_z, stat_t, stat_o


@njit(cache=True, nogil=True)
def predictive_pass(phi, msgs, sendm, plot_r, plot_c, lik, tol, max_sweeps, total):
    """Prequential log-likelihood of a sequence of photos under loopy BP, in place, added to
    ``total`` term by term (a pass continued over more photos sums them in the same order as
    one pass over all of them: the same bits).

    For each photo ``t`` in order: add ``log sum_k b_t(k) lik[t, k]``, where ``b_t`` is the BP
    marginal of plot ``(plot_r[t], plot_c[t])`` given the photos before it, then enter the
    photo into ``phi`` and update the messages from that plot outwards
    (:func:`fieldscout.mrf._kernels.run_from_plot`). ``lik`` holds ``P(seen | true class)``
    (one-hot for an exact camera). Returns the total; ``-inf`` if a photo is impossible.
    """
    k = phi.shape[2]
    for t in range(plot_r.shape[0]):
        r = plot_r[t]
        c = plot_c[t]
        s = 0.0
        acc = 0.0
        top = 0.0
        for x in range(k):
            b = phi[r, c, x] * msgs[0, r, c, x] * msgs[1, r, c, x] * msgs[2, r, c, x] * msgs[3, r, c, x]
            s += b
            acc += b * lik[t, x]
            if lik[t, x] > top:
                top = lik[t, x]
        if not (acc > 0.0 and s > 0.0):
            return -np.inf
        total += np.log(acc / s)
        for x in range(k):
            phi[r, c, x] *= lik[t, x] / top
        run_from_plot(phi, msgs, sendm, r, c, tol, max_sweeps)
    return total
