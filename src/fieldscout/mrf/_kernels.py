"""Compiled loopy-BP kernels on a 4-connected grid (numba).

Messages live in one array ``msgs[d, r, c, :]``: the message *arriving* at plot ``(r, c)`` from its
neighbour on side ``d`` (FROM_LEFT, FROM_RIGHT, FROM_UP, FROM_DOWN), normalised to sum 1. Messages
from outside the grid are uniform and never updated. A sweep only updates messages whose sender
and receiver both lie in the given array, so running the same kernel on a copied window holds the
messages that enter the window from outside fixed: that is how the expected-gain map and local
updates are computed without touching the whole field.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

FROM_LEFT, FROM_RIGHT, FROM_UP, FROM_DOWN = 0, 1, 2, 3


# For each side a plot sends to: row and column step to the receiver, the incoming message the
# cavity leaves out (the receiver's own), and the slot the message arrives in at the receiver.
_SIDE_DR = (0, 0, 1, -1)
_SIDE_DC = (1, -1, 0, 0)
_SIDE_EXCL = (FROM_RIGHT, FROM_LEFT, FROM_DOWN, FROM_UP)
_SIDE_ARRIVE = (FROM_LEFT, FROM_RIGHT, FROM_UP, FROM_DOWN)


def send_matrices(psi_along: np.ndarray, psi_across: np.ndarray) -> np.ndarray:
    """``P[side]`` with ``message[y] = sum_x cavity[x] * P[side][x, y]``, shape (4, K, K)."""
    return np.ascontiguousarray(np.stack([psi_along, psi_along.T, psi_across, psi_across.T]))


@njit(cache=True, nogil=True)
def _update_plot(r, c, phi, src, dst, sendm, damping, cav):
    """Recompute the (up to 4) messages that plot (r, c) sends; return the largest change."""
    rows, cols, k = phi.shape
    worst = 0.0
    for side in range(4):
        rr = r + _SIDE_DR[side]
        cc = c + _SIDE_DC[side]
        if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
            continue
        excl = _SIDE_EXCL[side]
        arrive = _SIDE_ARRIVE[side]
        m = 0.0
        for x in range(k):
            v = phi[r, c, x]
            for d in range(4):
                if d != excl:
                    v *= src[d, r, c, x]
            cav[x] = v
            if v > m:
                m = v
        if m > 0.0:  # rescale the cavity so long products stay in range
            for x in range(k):
                cav[x] /= m
        s = 0.0
        for y in range(k):
            acc = 0.0
            for x in range(k):
                acc += cav[x] * sendm[side, x, y]
            s += acc
            cav[k + y] = acc
        # an all-zero message (contradictory evidence under forbidden pairs) becomes uniform;
        # the beliefs then expose the contradiction instead of propagating NaN
        inv = 1.0 / s if s > 0.0 else 0.0
        for y in range(k):
            v = cav[k + y] * inv if s > 0.0 else 1.0 / k
            v = (1.0 - damping) * v + damping * dst[arrive, rr, cc, y]
            diff = abs(v - dst[arrive, rr, cc, y])
            if diff > worst:
                worst = diff
            dst[arrive, rr, cc, y] = v
    return worst


@njit(cache=True, nogil=True, fastmath=True)
def _update_plot4(r, c, phi, src, dst, sendm, damping):
    """:func:`_update_plot` unrolled for K = 4 (the paper's classes): same arithmetic, in
    registers; the gain map runs about 20 % faster with it."""
    rows, cols, _ = phi.shape
    p0 = phi[r, c, 0]
    p1 = phi[r, c, 1]
    p2 = phi[r, c, 2]
    p3 = phi[r, c, 3]
    # products of the incoming messages leaving one side out, by pairs
    a0, a1, a2, a3 = src[0, r, c, 0], src[0, r, c, 1], src[0, r, c, 2], src[0, r, c, 3]
    b0, b1, b2, b3 = src[1, r, c, 0], src[1, r, c, 1], src[1, r, c, 2], src[1, r, c, 3]
    u0, u1, u2, u3 = src[2, r, c, 0], src[2, r, c, 1], src[2, r, c, 2], src[2, r, c, 3]
    d0, d1, d2, d3 = src[3, r, c, 0], src[3, r, c, 1], src[3, r, c, 2], src[3, r, c, 3]
    h0, h1, h2, h3 = p0 * a0 * b0, p1 * a1 * b1, p2 * a2 * b2, p3 * a3 * b3  # phi * left * right
    v0, v1, v2, v3 = p0 * u0 * d0, p1 * u1 * d1, p2 * u2 * d2, p3 * u3 * d3  # phi * up * down
    worst = 0.0
    for side in range(4):
        rr = r + _SIDE_DR[side]
        cc = c + _SIDE_DC[side]
        if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
            continue
        if side == 0:  # to the right: all but the right message
            x0, x1, x2, x3 = v0 * a0, v1 * a1, v2 * a2, v3 * a3
        elif side == 1:
            x0, x1, x2, x3 = v0 * b0, v1 * b1, v2 * b2, v3 * b3
        elif side == 2:  # downwards: all but the one from below
            x0, x1, x2, x3 = h0 * u0, h1 * u1, h2 * u2, h3 * u3
        else:
            x0, x1, x2, x3 = h0 * d0, h1 * d1, h2 * d2, h3 * d3
        m = max(max(x0, x1), max(x2, x3))
        if m > 0.0:
            inv = 1.0 / m
            x0 *= inv
            x1 *= inv
            x2 *= inv
            x3 *= inv
        y0 = x0 * sendm[side, 0, 0] + x1 * sendm[side, 1, 0] + x2 * sendm[side, 2, 0] + x3 * sendm[side, 3, 0]
        y1 = x0 * sendm[side, 0, 1] + x1 * sendm[side, 1, 1] + x2 * sendm[side, 2, 1] + x3 * sendm[side, 3, 1]
        y2 = x0 * sendm[side, 0, 2] + x1 * sendm[side, 1, 2] + x2 * sendm[side, 2, 2] + x3 * sendm[side, 3, 2]
        y3 = x0 * sendm[side, 0, 3] + x1 * sendm[side, 1, 3] + x2 * sendm[side, 2, 3] + x3 * sendm[side, 3, 3]
        t = y0 + y1 + y2 + y3
        if t > 0.0:
            inv = 1.0 / t
            y0 *= inv
            y1 *= inv
            y2 *= inv
            y3 *= inv
        else:
            y0 = y1 = y2 = y3 = 0.25
        arrive = _SIDE_ARRIVE[side]
        o0, o1, o2, o3 = dst[arrive, rr, cc, 0], dst[arrive, rr, cc, 1], dst[arrive, rr, cc, 2], dst[arrive, rr, cc, 3]
        if damping > 0.0:
            y0 = (1.0 - damping) * y0 + damping * o0
            y1 = (1.0 - damping) * y1 + damping * o1
            y2 = (1.0 - damping) * y2 + damping * o2
            y3 = (1.0 - damping) * y3 + damping * o3
        diff = max(max(abs(y0 - o0), abs(y1 - o1)), max(abs(y2 - o2), abs(y3 - o3)))
        if diff > worst:
            worst = diff
        dst[arrive, rr, cc, 0] = y0
        dst[arrive, rr, cc, 1] = y1
        dst[arrive, rr, cc, 2] = y2
        dst[arrive, rr, cc, 3] = y3
    return worst


@njit(cache=True, nogil=True)
def _sweep_box(phi, src, dst, sendm, damping, r0, r1, c0, c1, forward, tol, cav, moved):
    """Update every plot of rows ``r0:r1`` x columns ``c0:c1`` once, in row-major order
    (reversed unless ``forward``); return the largest message change. ``moved`` receives the
    box (r0, r1, c0, c1) of the plots whose messages changed by more than ``tol``, grown by one
    plot and not clipped (``moved[1] < 0``: none did).

    Both sweeps of BP (the whole grid, and the wave from a changed plot) run through here. The
    K = 4 kernel and the general one are called directly from the loop: through a small function
    that chose between them, an update cost 1.8 times as much, as the kernel was then no longer
    compiled into the loop."""
    k4 = phi.shape[2] == 4
    worst = 0.0
    n_r0, n_r1, n_c0, n_c1 = r1, -1, c1, -1
    for i in range(r1 - r0):
        pr = r0 + i if forward else r1 - 1 - i
        for j in range(c1 - c0):
            pc = c0 + j if forward else c1 - 1 - j
            if k4:
                w = _update_plot4(pr, pc, phi, src, dst, sendm, damping)
            else:
                w = _update_plot(pr, pc, phi, src, dst, sendm, damping, cav)
            if w > worst:
                worst = w
            if w > tol:  # some neighbour's incoming message moved: it must resend
                n_r0 = min(n_r0, pr - 1)
                n_r1 = max(n_r1, pr + 2)
                n_c0 = min(n_c0, pc - 1)
                n_c1 = max(n_c1, pc + 2)
    moved[0], moved[1], moved[2], moved[3] = n_r0, n_r1, n_c0, n_c1
    return worst


@njit(cache=True, nogil=True)
def run_loopy_bp(phi, msgs, sendm, tol, max_iters, damping, sequential, residuals):
    """Iterate until the largest message change is below ``tol`` or ``max_iters`` sweeps.

    ``msgs`` is updated in place. ``sequential``: Gauss-Seidel sweeps, alternately forward and
    backward in row-major order (converges in about half the sweeps of flooding); otherwise
    flooding, every message from the previous sweep's messages. ``residuals[t]`` receives the
    largest change of sweep t. Returns the number of sweeps run.
    """
    rows, cols, k = phi.shape
    cav = np.empty(2 * k)
    moved = np.empty(4, dtype=np.int64)
    src = msgs
    for it in range(max_iters):
        if not sequential:
            src = msgs.copy()
        forward = (it % 2 == 0) or not sequential
        worst = _sweep_box(phi, src, msgs, sendm, damping, 0, rows, 0, cols, forward, tol, cav, moved)
        residuals[it] = worst
        if worst < tol:
            return it + 1
    return max_iters


@njit(cache=True, nogil=True)
def _disk_utility(phi, msgs, r0, c0, disk_dr, disk_dc):
    """Sum over the disk around (r0, c0) of the max-marginal; plots off the array are skipped."""
    rows, cols, _ = phi.shape
    total = 0.0
    for t in range(disk_dr.shape[0]):
        r = r0 + disk_dr[t]
        c = c0 + disk_dc[t]
        if r < 0 or r >= rows or c < 0 or c >= cols:
            continue
        total += max_marginal(phi, msgs, r, c)
    return total


@njit(cache=True, nogil=True)
def max_marginal(phi, msgs, r, c):
    """Plot (r, c)'s largest belief, normalised (0 where every class has lost all weight)."""
    s = 0.0
    m = 0.0
    for x in range(phi.shape[2]):
        b = phi[r, c, x] * msgs[0, r, c, x] * msgs[1, r, c, x] * msgs[2, r, c, x] * msgs[3, r, c, x]
        s += b
        if b > m:
            m = b
    return m / s if s > 0.0 else 0.0


@njit(cache=True, nogil=True)
def run_from_plot(phi, msgs, sendm, r, c, tol, max_sweeps):
    """Gauss-Seidel BP after the evidence of plot (r, c) changed, touching only what moves.

    The sweeps cover the bounding box of the plots whose outgoing messages changed by more
    than ``tol`` in the previous sweep, grown by one plot (at first: the plot itself), so the
    work spreads out from the change like a wave and stops where the messages settle.
    Returns the sweeps run.
    """
    rows, cols, k = phi.shape
    cav = np.empty(2 * k)
    moved = np.empty(4, dtype=np.int64)
    b_r0, b_r1, b_c0, b_c1 = r, r + 1, c, c + 1
    for it in range(max_sweeps):
        _sweep_box(phi, msgs, msgs, sendm, 0.0, b_r0, b_r1, b_c0, b_c1, it % 2 == 0, tol, cav, moved)
        if moved[1] < 0:
            return it + 1
        b_r0, b_r1 = max(moved[0], 0), min(moved[1], rows)
        b_c0, b_c1 = max(moved[2], 0), min(moved[3], cols)
    return max_sweeps


@njit(cache=True, parallel=True)
def gain_kernel(phi, msgs, sendm, cand_r, cand_c, disk_dr, disk_dc, half_r, half_c, tol,
                max_sweeps, out_gain, out_sweeps):
    """Eq. 4 for each candidate plot: clamp it to each class in turn inside its window, rerun BP
    there from the current messages (window edges fixed), and compare disk utilities."""
    rows, cols, k = phi.shape
    n = cand_r.shape[0]
    for t in prange(n):
        r = cand_r[t]
        c = cand_c[t]
        r0 = max(r - half_r, 0)
        r1 = min(r + half_r + 1, rows)
        c0 = max(c - half_c, 0)
        c1 = min(c + half_c + 1, cols)
        base_phi = phi[r0:r1, c0:c1, :].copy()
        base_msgs = msgs[:, r0:r1, c0:c1, :].copy()
        lr = r - r0
        lc = c - c0
        before = _disk_utility(base_phi, base_msgs, lr, lc, disk_dr, disk_dc)
        best = -1.0
        used = 0
        lphi = base_phi.copy()
        for x in range(k):
            if base_phi[lr, lc, x] <= 0.0:
                continue  # a class the model forbids here cannot be observed
            for y in range(k):
                lphi[lr, lc, y] = 0.0
            lphi[lr, lc, x] = 1.0
            lm = base_msgs.copy()
            used += run_from_plot(lphi, lm, sendm, lr, lc, tol, max_sweeps)
            u = _disk_utility(lphi, lm, lr, lc, disk_dr, disk_dc)
            if u > best:
                best = u
        out_gain[t] = best - before
        out_sweeps[t] = used
