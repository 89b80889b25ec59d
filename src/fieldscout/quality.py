"""Map quality: the MPM map, the utility U (Eq. 2), the expected quality gain (Eq. 4), metrics.

Pure functions over arrays and posteriors, named after the paper's quantities.
"""

from __future__ import annotations

import functools
import hashlib
import weakref
from collections import OrderedDict
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .grid import FieldGrid
from .mrf import _kernels
from .mrf.belief_propagation import Posterior
from .mrf.model import PairwiseMRF
from .validation import check_integer, check_mask, check_number, check_whole_numbers

__all__ = [
    "DEFAULT_GAIN_RADIUS_M",
    "ces",
    "eps_per_plot",
    "expected_gain",
    "gain_window_half",
    "influence_extent",
    "mpm_map",
    "update_expected_gain",
    "utility",
]

#: The paper's radius of influence of one observation (12 m, i.e. 4 plots of 3 m).
DEFAULT_GAIN_RADIUS_M = 12.0
#: The windowed inference of Eq. 4 extends, along each axis, as far as a clamped plot still
#: moves the prior marginals by this much (and at least one plot beyond the disk). Measured on
#: 17 x 25 fields with 20 observations, this keeps the gain within 0.025 of the full-grid
#: computation on M1 and M2 (tests/test_quality.py, benchmarks/bench_inference.py).
INFLUENCE_THRESHOLD = 0.02
#: How far the influence probe looks, in plots.
MAX_INFLUENCE_EXTENT = 12


def mpm_map(marginals: ArrayLike) -> NDArray[np.int64]:
    """Maximum posterior marginals estimate: ``argmax_k P(x_i = k | x_A)`` per plot.

    >>> mpm_map([[0.2, 0.8], [0.6, 0.4]]).tolist()
    [1, 0]
    """
    return np.argmax(np.asarray(marginals), axis=-1)


def utility(marginals: ArrayLike) -> float:
    """Eq. 2: ``U(A, x_A) = sum_i max_k P(x_i = k | x_A)``, the expected number of plots
    whose MPM class is right.

    >>> utility([[0.2, 0.8], [0.6, 0.4]])
    1.4
    """
    return float(np.round(np.asarray(marginals).max(axis=-1).sum(), 12))


def _class_map(values: ArrayLike, name: str) -> NDArray[np.int64]:
    return check_whole_numbers(values, name, "a map of classes (integers)")


def _check_maps(estimate: ArrayLike, truth: ArrayLike, mask: ArrayLike | None):
    e, t = _class_map(estimate, "estimate"), _class_map(truth, "truth")
    if e.size != t.size or (e.ndim > 1 and t.ndim > 1 and e.shape != t.shape):  # a transposed map is not the map
        raise InputError(f"estimate and truth differ in shape: {e.shape} vs {t.shape}")
    shape = next((a.shape for a in (e, t, np.asarray(mask)) if a.ndim == 2), (1, e.size))
    e, t = e.ravel(), t.ravel()
    if mask is not None:  # a transposed or 0.5-valued mask would score the wrong plots without a word
        m = check_mask(mask, shape)
        e, t = e[m], t[m]
    if e.size == 0:
        raise InputError("the maps hold no plot (inside the mask) to score")
    for name, a in (("estimate", e), ("truth", t)):
        if (a < 0).any():  # outside a mask, -1 marks a plot not in the field
            raise InputError(f"{name} holds a negative class ({int(a.min())}) inside the field; classes are 0..K-1")
    return e, t


def eps_per_plot(estimate: ArrayLike, truth: ArrayLike, mask: ArrayLike | None = None) -> float:
    """The paper's ``eps_A / N``: mean absolute class difference between estimate and truth.

    >>> eps_per_plot([[0, 1], [2, 3]], [[0, 1], [3, 1]])
    0.75
    """
    e, t = _check_maps(estimate, truth, mask)
    return float(np.mean(np.abs(e.astype(np.int64) - t.astype(np.int64))))


def ces(estimate: ArrayLike, truth: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Correctly Estimated Sites: the fraction of plots whose estimated class is the true one.

    >>> ces([[0, 1], [2, 3]], [[0, 1], [3, 1]])
    0.5
    """
    e, t = _check_maps(estimate, truth, mask)
    return float(np.mean(e == t))


@functools.lru_cache(maxsize=64)
def _influence_extent(key: bytes, k: int, threshold: float) -> tuple[int, int]:
    along, across, unary = np.frombuffer(key).reshape(3, k, k)
    size = 2 * MAX_INFLUENCE_EXTENT + 1
    probe = PairwiseMRF(FieldGrid(size, size), k, along, across, unary[0])
    centre = probe.grid.index(MAX_INFLUENCE_EXTENT, MAX_INFLUENCE_EXTENT)
    prior = probe.posterior(tol=1e-7, on_nonconvergence="ignore").marginals
    moved = np.zeros((size, size))
    for x in range(k):
        post = probe.posterior({centre: x}, tol=1e-7, on_nonconvergence="ignore").marginals
        moved = np.maximum(moved, np.abs(post - prior).max(axis=1).reshape(size, size))
    c = MAX_INFLUENCE_EXTENT

    def first_below(profile: NDArray) -> int:
        below = np.flatnonzero(profile < threshold)
        return int(below[0]) if below.size else MAX_INFLUENCE_EXTENT

    return first_below(moved[c:, c]), first_below(moved[c, c:])


def influence_extent(model: PairwiseMRF, threshold: float = INFLUENCE_THRESHOLD) -> tuple[int, int]:
    """How many plots (across rows, along rows) a clamped plot moves the prior marginals by at
    least ``threshold``, probed on a 25 x 25 field with the model's potentials (cached)."""
    return _for_object(model, ("influence_extent", float(threshold)), lambda: _influence_extent(
        np.stack([model.log_along, model.log_across, np.broadcast_to(model.log_unary.mean(axis=0), (
            model.n_classes, model.n_classes))]).tobytes(), model.n_classes, float(threshold)))


#: Derived values of live (frozen) models and posteriors: id -> (weak reference, {name: value}).
#: A greedy step calls :func:`expected_gain` a few times on one posterior; what depends only on
#: it (contiguous arrays, send matrices, window) is prepared once.
_DERIVED: dict[int, tuple[weakref.ref, dict[Any, Any]]] = {}


def _for_object(obj: object, name: Any, compute: Any) -> Any:
    entry = _DERIVED.get(id(obj))
    if entry is None or entry[0]() is not obj:
        key = id(obj)

        def forget(_ref: weakref.ref[object], key: int = key) -> None:
            _DERIVED.pop(key, None)

        entry = (weakref.ref(obj, forget), {})
        _DERIVED[key] = entry
    values = entry[1]
    if name not in values:
        values[name] = compute()
    return values[name]


def disk_window_half(grid: FieldGrid, radius_m: float) -> tuple[int, int]:
    """Half-widths (rows, cols) of the smallest window of Eq. 4's clamped inference: one plot
    beyond the disk of ``radius_m`` (in plots of the size along each axis)."""
    return (int(np.floor(radius_m / grid.plot_width_m + 1e-9)) + 1,
            int(np.floor(radius_m / grid.plot_length_m + 1e-9)) + 1)


def gain_window_half(posterior: Posterior, radius_m: float) -> tuple[int, int]:
    """Half-widths (rows, cols) of the window in which one clamped inference of Eq. 4 runs:
    the model's influence extent, and at least :func:`disk_window_half`."""
    disk_r, disk_c = disk_window_half(posterior.grid, radius_m)
    ext_r, ext_c = influence_extent(posterior.model)
    return max(disk_r, ext_r), max(disk_c, ext_c)


def expected_gain(
    posterior: Posterior,
    radius_m: float = DEFAULT_GAIN_RADIUS_M,
    *,
    candidates: ArrayLike | None = None,
    window_half: int | tuple[int, int] | None = None,
    tol: float = 3e-4,
    max_sweeps: int = 50,
) -> NDArray[np.float64]:
    """Eq. 4, the expected quality gain of observing each plot.

    For an unobserved plot i::

        q(i) = max_k sum_{dist(i,j) <= r} max_xj P(xj | Xi = k, x_A)
                   - sum_{dist(i,j) <= r} max_xj P(xj | x_A)

    Each clamped inference ``Xi = k`` runs loopy BP only in the square window of half-width
    ``window_half`` plots around i (default :func:`gain_window_half`), warm-started from
    the posterior's messages, with the messages entering the window held fixed. All plots and
    classes are computed in one compiled, parallel kernel.

    Parameters
    ----------
    posterior : Posterior
    radius_m : float
        The disk radius r (Euclidean, between plot centres); the paper's 12 m by default.
    candidates : array of int, optional
        Plots to evaluate (default: all); others get ``nan`` like observed plots.
    window_half : int or (int, int), optional
        Window half-widths (rows, cols) in plots; ``max(rows, cols)`` gives the full-grid
        computation.
    tol, max_sweeps
        Convergence of each windowed BP run.

    Returns
    -------
    ndarray, shape (N,)
        The gain of each plot; ``nan`` for observed plots (and non-candidates).
    """
    if not isinstance(posterior, Posterior):
        raise InputError(f"posterior must be a Posterior (model.posterior(...)), got {type(posterior).__name__}")
    grid = posterior.grid
    if not np.isfinite(radius_m) or radius_m < 0:
        raise InputError(f"radius_m must be a non-negative number, got {radius_m!r}")
    tol = check_number(tol, "tol", minimum=0.0, include_minimum=False)
    max_sweeps = check_integer(max_sweeps, "max_sweeps", minimum=1)
    if window_half is not None and np.ndim(window_half) == 1 and np.size(window_half) != 2:
        raise InputError(f"window_half must be an int or (rows, cols), got {window_half!r}")
    half = _for_object(posterior, ("half", float(radius_m)), lambda: gain_window_half(posterior, radius_m)) \
        if window_half is None else window_half
    half_r, half_c = cast("tuple[int, int]", (half, half) if np.ndim(half) == 0 else half)
    half_r, half_c = int(half_r), int(half_c)
    if half_r < 0 or half_c < 0:
        raise InputError(f"window_half must be >= 0, got {window_half!r}")
    free = _for_object(posterior, "free", lambda: ~posterior.observed_mask & posterior.model.mask)
    if candidates is not None:
        todo = np.zeros(grid.n_plots, dtype=bool)
        todo[grid.check_plots(np.atleast_1d(candidates), "candidate plot")] = True
        todo &= free
    else:
        todo = free.copy()
    plots = np.flatnonzero(todo)
    gains = np.full(grid.n_plots, np.nan)
    if plots.size == 0:
        return gains
    key = None
    if candidates is None:
        # a whole map is a pure function of these arrays; every mission of a campaign on one prior
        # and grid starts from the same one (the prior's), so it is computed once per process
        evidence, messages, sendm = _kernel_arrays(posterior)
        disk = _disk_offsets(grid.plot_width_m, grid.plot_length_m, float(radius_m))
        h = hashlib.sha256(repr((evidence.shape, half_r, half_c, float(tol), int(max_sweeps))).encode())
        for a in (evidence, messages, sendm, *disk, todo):
            h.update(np.ascontiguousarray(a).tobytes())
        key = h.digest()
        hit = _WHOLE_MAPS.get(key)
        if hit is not None:
            _WHOLE_MAPS.move_to_end(key)
            return hit.copy()
    gains[plots] = gains_at(posterior, plots, radius_m, (half_r, half_c), tol, max_sweeps)
    if key is not None:
        _WHOLE_MAPS[key] = gains.copy()
        while len(_WHOLE_MAPS) > _WHOLE_MAPS_KEPT:
            _WHOLE_MAPS.popitem(last=False)
    return gains


def _kernel_arrays(posterior: Posterior) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The gain kernel's inputs for ``posterior`` (evidence, messages, send matrices), prepared
    once per posterior: a greedy step asks for them with every batch of candidates."""
    return _for_object(posterior, "arrays", lambda: (
        np.ascontiguousarray(posterior.evidence), np.ascontiguousarray(posterior.messages),
        _kernels.send_matrices(posterior.model.psi_along, posterior.model.psi_across)))


def gains_at(posterior: Posterior, plots: NDArray[np.int64], radius_m: float, window_half: tuple[int, int],
             tol: float = 3e-4, max_sweeps: int = 50) -> NDArray[np.float64]:
    """Eq. 4 at ``plots`` (free plots of the field, trusted), as :func:`expected_gain` computes it,
    without its checks and its field-sized arrays: the inner loop of greedy's lazy refresh,
    which asks for a few plots thousands of times a mission."""
    evidence, messages, sendm = _kernel_arrays(posterior)
    grid = posterior.grid
    disk = _disk_offsets(grid.plot_width_m, grid.plot_length_m, float(radius_m))
    r, c = np.divmod(plots, grid.cols)
    out = np.empty(plots.size)
    sweeps = np.empty(plots.size, dtype=np.int64)
    _kernels.gain_kernel(
        evidence, messages, sendm, r.astype(np.int64), c.astype(np.int64), disk[0], disk[1],
        int(window_half[0]), int(window_half[1]), float(tol), int(max_sweeps), out, sweeps,
    )
    # the max over k includes the current mode's own disk, so the gain is >= 0 up to BP noise
    return np.maximum(out, 0.0)


#: Whole gain maps kept (least recently used dropped): see :func:`expected_gain`.
_WHOLE_MAPS_KEPT = 8
_WHOLE_MAPS: OrderedDict[bytes, NDArray[np.float64]] = OrderedDict()


@functools.lru_cache(maxsize=32)
def _disk_offsets(width_m: float, length_m: float, radius_m: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The disk's row and column offsets, each contiguous (what the kernel takes; writable, as
    the compiled signature expects: callers never modify them)."""
    disk = FieldGrid(1, 1, width_m, length_m).disk_offsets(radius_m)
    return np.ascontiguousarray(disk[:, 0]), np.ascontiguousarray(disk[:, 1])


def update_expected_gain(
    gains: ArrayLike,
    before: Posterior,
    after: Posterior,
    radius_m: float = DEFAULT_GAIN_RADIUS_M,
    *,
    change_tol: float = 0.01,
    **options: Any,
) -> NDArray[np.float64]:
    """Refresh a gain map after new evidence, recomputing only the plots it can have moved.

    A plot's gain is a difference of max-marginal sums over its disk, so it is recomputed
    when a plot whose max-marginal moved by more than ``change_tol`` (the paper's 1 %) lies
    within its reach: the disk of ``radius_m``, stretched along an axis where the model's
    influence extends further (M2 along rows); newly observed plots become ``nan``.
    """
    grid = after.grid
    old = np.array(gains, dtype=np.float64, copy=True)
    if old.shape != (grid.n_plots,):
        raise InputError(f"gains must have shape ({grid.n_plots},), got {old.shape}")
    moved = np.abs(after.max_marginals() - before.max_marginals()) > change_tol
    moved |= after.observed_mask != before.observed_mask
    moved = moved.reshape(grid.shape)
    if moved.any():
        ext_r, ext_c = influence_extent(after.model)
        a_r = max(radius_m / grid.plot_width_m + 1, ext_r)
        a_c = max(radius_m / grid.plot_length_m + 1, ext_c)
        h_r, h_c = int(np.floor(a_r + 1e-9)), int(np.floor(a_c + 1e-9))
        dr, dc = np.mgrid[-h_r : h_r + 1, -h_c : h_c + 1]
        inside = (dr / max(a_r, 1e-9)) ** 2 + (dc / max(a_c, 1e-9)) ** 2 <= 1 + 1e-9
        cand = _dilate_by_offsets(moved, np.stack([dr[inside], dc[inside]], axis=1))
        fresh = expected_gain(after, radius_m, candidates=cand, **options)
        old[cand] = fresh[cand]
    old[after.observed_mask] = np.nan
    return old


def _dilate_by_offsets(mask: NDArray[np.bool_], offsets: NDArray[np.int64]) -> NDArray[np.int64]:
    """Flat indices of the cells within ``offsets`` of a True cell of ``mask``."""
    rows, cols = mask.shape
    reach = int(np.abs(offsets).max())
    rr, cc = np.nonzero(mask)
    r0, r1 = max(rr.min() - reach, 0), min(rr.max() + reach + 1, rows)
    c0, c1 = max(cc.min() - reach, 0), min(cc.max() + reach + 1, cols)
    src = np.zeros((r1 - r0 + 2 * reach, c1 - c0 + 2 * reach), dtype=bool)
    src[reach + rr - r0 + 0, reach + cc - c0] = True  # padded crop around the moved region
    hit = np.zeros((r1 - r0, c1 - c0), dtype=bool)
    for dr, dc in offsets:  # ~50-100 offsets: a short loop of whole-array ORs
        hit |= src[reach - dr : reach - dr + r1 - r0, reach - dc : reach - dc + c1 - c0]
    hr, hc = np.nonzero(hit)
    return (hr + r0) * cols + (hc + c0)
