"""The BP sweeps against the per-plot loop they replaced: the same messages, bit for bit."""

import numpy as np
import pytest
from numba import njit

import fieldscout as fs
from fieldscout.mrf import _kernels as K


@njit
def _one_plot(r, c, phi, src, dst, sendm, damping, cav):
    # the small function each sweep used to call for every plot
    if phi.shape[2] == 4:
        return K._update_plot4(r, c, phi, src, dst, sendm, damping)
    return K._update_plot(r, c, phi, src, dst, sendm, damping, cav)


@njit
def _loopy_bp_plot_by_plot(phi, msgs, sendm, tol, max_iters, damping, sequential, residuals):
    rows, cols, k = phi.shape
    cav = np.empty(2 * k)
    src = msgs
    for it in range(max_iters):
        if not sequential:
            src = msgs.copy()
        worst = 0.0
        forward = (it % 2 == 0) or not sequential
        for t in range(rows * cols):
            p = t if forward else rows * cols - 1 - t
            r = p // cols
            c = p - r * cols
            w = _one_plot(r, c, phi, src, msgs, sendm, damping, cav)
            if w > worst:
                worst = w
        residuals[it] = worst
        if worst < tol:
            return it + 1
    return max_iters


@njit
def _wave_plot_by_plot(phi, msgs, sendm, r, c, tol, max_sweeps):
    rows, cols, k = phi.shape
    cav = np.empty(2 * k)
    b_r0, b_r1, b_c0, b_c1 = r, r + 1, c, c + 1
    for it in range(max_sweeps):
        n_r0, n_r1, n_c0, n_c1 = rows, -1, cols, -1
        h = b_c1 - b_c0
        count = (b_r1 - b_r0) * h
        for t in range(count):
            q = t if it % 2 == 0 else count - 1 - t
            pr = b_r0 + q // h
            pc = b_c0 + q % h
            w = _one_plot(pr, pc, phi, msgs, msgs, sendm, 0.0, cav)
            if w > tol:
                n_r0 = min(n_r0, pr - 1)
                n_r1 = max(n_r1, pr + 2)
                n_c0 = min(n_c0, pc - 1)
                n_c1 = max(n_c1, pc + 2)
        if n_r1 < 0:
            return it + 1
        b_r0, b_r1 = max(n_r0, 0), min(n_r1, rows)
        b_c0, b_c1 = max(n_c0, 0), min(n_c1, cols)
    return max_sweeps


@pytest.mark.parametrize("k", [4, 3, 5])
@pytest.mark.parametrize(("sequential", "damping"), [(True, 0.0), (False, 0.0), (True, 0.3), (False, 0.5)])
def test_sweeps_give_the_messages_of_the_plot_by_plot_loop(k, sequential, damping):
    grid = fs.FieldGrid(9, 13)
    model = fs.mrf.MRFParameters.default(k, 2.5).build(grid) if k != 4 else fs.mrf.m2(grid)
    rng = np.random.default_rng(k)
    phi = rng.random((9, 13, k)) + 0.05
    phi[2, 3] = 0.0
    phi[2, 3, 1] = 1.0  # a clamped plot
    sendm = K.send_matrices(model.psi_along, model.psi_across)
    start = rng.random((4, 9, 13, k))
    start /= start.sum(axis=-1, keepdims=True)
    ours, theirs = start.copy(), start.copy()
    res_a, res_b = np.zeros(60), np.zeros(60)
    n_a = K.run_loopy_bp(phi, ours, sendm, 1e-9, 60, damping, sequential, res_a)
    n_b = _loopy_bp_plot_by_plot(phi, theirs, sendm, 1e-9, 60, damping, sequential, res_b)
    assert n_a == n_b
    np.testing.assert_array_equal(res_a, res_b)
    np.testing.assert_array_equal(ours, theirs)
    # the wave from one changed plot, from converged messages
    phi[6, 8] = 0.0
    phi[6, 8, k - 1] = 1.0
    wave_a, wave_b = ours.copy(), ours.copy()
    s_a = K.run_from_plot(phi, wave_a, sendm, 6, 8, 1e-4, 50)
    s_b = _wave_plot_by_plot(phi, wave_b, sendm, 6, 8, 1e-4, 50)
    assert s_a == s_b > 1
    np.testing.assert_array_equal(wave_a, wave_b)
    assert not np.array_equal(wave_a, ours)
