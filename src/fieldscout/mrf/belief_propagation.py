"""Loopy belief propagation (sum-product) with clamped or soft evidence: the :class:`Posterior`.

Build the model, run BP, read the beliefs: ``model.posterior(observed)`` returns a
:class:`Posterior` holding the marginals, the messages (for warm starts) and how the run
converged. The schedule, damping, tolerance and iteration cap are explicit options.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConvergenceError, ConvergenceWarning, InputError
from ..grid import FieldGrid
from ..validation import check_integer, check_whole_numbers
from . import _kernels
from .model import PairwiseMRF

__all__ = ["BPOptions", "Posterior", "infer", "normalise_observations", "pair_beliefs", "pairwise_beliefs"]

log = logging.getLogger(__name__)

Schedule = Literal["sequential", "flooding"]
OnNonConvergence = Literal["warn", "raise", "ignore"]

#: damping used when a run does not converge undamped
FALLBACK_DAMPING = 0.5


@dataclass(frozen=True)
class BPOptions:
    """How loopy BP runs.

    Attributes
    ----------
    tol : float
        Stop when the largest change of any message entry in one sweep is below this.
    max_iters : int
        Sweeps at most (per attempt).
    damping : float
        In [0, 1): new message = (1 - damping) * update + damping * old.
    schedule : {"sequential", "flooding"}
        Gauss-Seidel sweeps (alternately forward and backward) or parallel updates.
    on_nonconvergence : {"warn", "raise", "ignore"}
        What to do when even the damped retry misses ``tol``.
    """

    tol: float = 1e-6
    max_iters: int = 500
    damping: float = 0.0
    schedule: Schedule = "sequential"
    on_nonconvergence: OnNonConvergence = "warn"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise InputError(f"tol must be a positive number, got {self.tol!r}")
        if isinstance(self.max_iters, bool) or not isinstance(self.max_iters, int) or self.max_iters < 1:
            raise InputError(f"max_iters must be a positive integer, got {self.max_iters!r}")
        if not (0.0 <= self.damping < 1.0):
            raise InputError(f"damping must lie in [0, 1), got {self.damping!r}")
        if self.schedule not in ("sequential", "flooding"):
            raise InputError(f"schedule must be 'sequential' or 'flooding', got {self.schedule!r}")
        if self.on_nonconvergence not in ("warn", "raise", "ignore"):
            raise InputError(
                f"on_nonconvergence must be 'warn', 'raise' or 'ignore', got {self.on_nonconvergence!r}"
            )


def _whole_numbers(values: Any, what: str) -> NDArray[np.int64]:
    """``values`` as a 1-D int64 array, one per photo."""
    a = np.atleast_1d(check_whole_numbers(values, what))
    if a.ndim != 1:
        raise InputError(f"{what} must be integers, one per photo; got {np.asarray(values).tolist()!r}"[:200])
    return a


def normalise_observations(
    grid: FieldGrid, n_classes: int, observed: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None
) -> dict[int, int]:
    """Check ``observed`` (dict plot -> class, or a tuple ``(plots, classes)``) and return a plain dict."""
    if observed is None:
        return {}
    if isinstance(observed, Mapping):
        plots = _whole_numbers(list(observed.keys()), "observed plots")
        classes = _whole_numbers(list(observed.values()), "observed classes")
    else:
        if not isinstance(observed, tuple):  # [(plot, class), ...] would unpack as (plots, classes) at two photos
            raise InputError(f"observed must be a dict {{plot: class}} or a tuple (plots, classes), got a "
                             f"{type(observed).__name__} (for (plot, class) pairs: dict(pairs))")
        try:
            plots_in, classes_in = observed
        except (TypeError, ValueError):
            raise InputError("observed must be a dict {plot: class} or a tuple (plots, classes)") from None
        plots = _whole_numbers(plots_in, "observed plots")
        classes = _whole_numbers(classes_in, "observed classes")
        if plots.shape != classes.shape:
            raise InputError(
                f"observed plots and classes differ in length: {plots.shape} vs {classes.shape}"
            )
        if len(np.unique(plots)) != len(plots):
            raise InputError("observed plots contain duplicates")
    grid.check_plots(plots, "observed plot")
    bad = (classes < 0) | (classes >= n_classes)
    if np.any(bad):
        raise InputError(
            f"observed class {int(classes[bad][0])} at plot {int(plots[bad][0])} is outside 0..{n_classes - 1}"
        )
    return dict(zip(plots.tolist(), classes.tolist(), strict=True))


def _evidence(model: PairwiseMRF, observed: Mapping[int, int],
              likelihoods: Mapping[int, ArrayLike]) -> NDArray[np.float64]:
    """Each plot's unary potential times its evidence, shape (N, K): one-hot where observed."""
    phi = model.unary.copy()
    plots = np.fromiter(dict.fromkeys([*observed, *likelihoods]), dtype=np.int64)
    if plots.size:
        phi[plots] = _with_evidence(model, phi[plots], plots, observed, likelihoods)
    return phi


def _evidence_rows(model: PairwiseMRF, plots: NDArray[np.int64], observed: Mapping[int, int],
                   likelihoods: Mapping[int, ArrayLike]) -> NDArray[np.float64]:
    """The rows of :func:`_evidence` at ``plots`` (the same floats and the same errors), without
    the whole field's (a local update changes a few plots of a large field)."""
    u = model.log_unary[plots]
    rows = np.exp(u - u.max(axis=1, keepdims=True))  # model.unary's rows
    rows[~model.mask[plots]] = 0.0
    return _with_evidence(model, rows, plots, observed, likelihoods)


def _with_evidence(model: PairwiseMRF, rows: NDArray[np.float64], plots: NDArray[np.int64],
                   observed: Mapping[int, int], likelihoods: Mapping[int, ArrayLike]) -> NDArray[np.float64]:
    """``rows`` (the unary potentials of ``plots``) times the evidence at those plots, checked."""
    k = model.n_classes
    outside = plots[~model.mask[plots]]
    if outside.size:
        raise InputError(f"plot {int(outside[0])} lies outside the field and cannot be observed")
    at = {int(p): i for i, p in enumerate(plots.tolist())}
    for plot, lik in _entries_at(likelihoods, at):
        v = np.asarray(lik, dtype=np.float64)
        if v.shape != (k,) or np.any(~np.isfinite(v)) or np.any(v < 0) or v.sum() <= 0:
            raise InputError(f"likelihood at plot {plot} must be {k} non-negative numbers, got {v!r}")
        rows[at[plot]] *= v / v.max()
    seen = _entries_at(observed, at)
    if seen:
        idx = np.array([at[p] for p, _ in seen], dtype=np.int64)
        classes = np.array([c for _, c in seen], dtype=np.int64)
        allowed = rows[idx, classes] > 0
        if not np.all(allowed):
            p, c = seen[int(np.flatnonzero(~allowed)[0])]
            raise InputError(f"observation of class {c} at plot {p} has zero prior probability")
        rows[idx] = 0.0
        rows[idx, classes] = 1.0
    return rows


def _entries_at(mapping: Mapping[int, Any], at: Mapping[int, int]) -> list[tuple[int, Any]]:
    """The entries of ``mapping`` at the plots of ``at``, in the mapping's order, found from the
    smaller side (a local update looks up one new photo among a mission's thousands; its entries
    come last in the mapping, in the order ``at`` lists them)."""
    if len(mapping) <= len(at):
        return [(p, v) for p, v in mapping.items() if p in at]
    return [(p, mapping[p]) for p in at if p in mapping]


@dataclass(frozen=True, eq=False)
class Posterior:
    """Beliefs of a :class:`PairwiseMRF` given observations, from loopy BP.

    Attributes
    ----------
    model : PairwiseMRF
    observed : dict[int, int]
        Clamped plots and their classes.
    likelihoods : dict[int, ndarray]
        Soft evidence per plot (a noisy camera's likelihood of each class), shape (K,) each.
    marginals : ndarray, shape (N, K)
        Approximate ``P(X_i = k | evidence)``; rows sum to 1; clamped plots are one-hot.
    messages : ndarray, shape (4, rows, cols, K)
        Converged messages, for warm starts.
    iterations : int
        Sweeps run (all attempts).
    residuals : ndarray
        Largest message change after each sweep of the last attempt.
    converged : bool
        Whether the last sweep's change was below ``options.tol``.
    damping_used : float
        Damping of the attempt that produced these beliefs.
    """

    model: PairwiseMRF
    observed: dict[int, int]
    likelihoods: dict[int, NDArray[np.float64]]
    marginals: NDArray[np.float64]
    messages: NDArray[np.float64]
    evidence: NDArray[np.float64]
    iterations: int
    residuals: NDArray[np.float64]
    converged: bool
    damping_used: float
    options: BPOptions = field(default_factory=BPOptions)

    @property
    def grid(self) -> FieldGrid:
        return self.model.grid

    @property
    def final_change(self) -> float:
        """Largest message change in the last sweep."""
        return float(self.residuals[-1]) if len(self.residuals) else 0.0

    @property
    def observed_mask(self) -> NDArray[np.bool_]:
        """``(N,)`` True where a plot was observed (clamped or soft evidence)."""
        m = np.zeros(self.grid.n_plots, dtype=bool)
        m[list(self.observed)] = True
        m[list(self.likelihoods)] = True
        return m

    def map(self) -> NDArray[np.int64]:
        """The MPM estimate: the most probable class of each plot, shape (N,)."""
        return np.argmax(self.marginals, axis=1)

    def max_marginals(self) -> NDArray[np.float64]:
        """``max_k P(X_i = k | evidence)`` per plot, shape (N,)."""
        return self.marginals.max(axis=1)

    def utility(self) -> float:
        """Eq. 2: the expected number of correctly classified plots, sum of max-marginals
        (over the plots inside the field)."""
        return float(self.max_marginals()[self.model.mask].sum())

    def observe(
        self,
        observed: Mapping[int, int] | None = None,
        likelihoods: Mapping[int, ArrayLike] | None = None,
        local_half: int | None = None,
        **options: object,
    ) -> Posterior:
        """A new posterior with more evidence, warm-started from these messages.

        ``local_half``: when given, BP reruns only in the square window of that half-width
        (plots) around each new plot, holding the messages entering it fixed; the rest of the
        field keeps its beliefs. On the paper's models a change of evidence moves the max-marginals
        by less than 1 % beyond about 4 plots (the paper's 12 m), so ``local_half=8`` is close to
        a global rerun at a small fraction of the cost on large fields.
        """
        if local_half is not None:
            local_half = check_integer(local_half, "local_half", minimum=0)
        merged = dict(self.observed)
        new_obs = normalise_observations(self.grid, self.model.n_classes, observed)
        clash = [p for p in new_obs if p in merged and merged[p] != new_obs[p]]
        if clash:
            raise InputError(f"plot {clash[0]} was already observed as class {merged[clash[0]]}")
        merged.update(new_obs)
        soft = dict(self.likelihoods)
        for p, v in (likelihoods or {}).items():
            p = int(self.grid.check_plots(p, "likelihood plot"))
            v = np.asarray(v, dtype=np.float64)
            soft[p] = soft[p] * v if p in soft else v
        opts = self.options if not options else BPOptions(**{**self.options.__dict__, **options})
        if local_half is None:
            return _run(self.model, merged, soft, opts, self.messages)
        changed = list(new_obs) + list((likelihoods or {}).keys())
        return _run_local(self, merged, soft, opts, changed, int(local_half))


def infer(
    model: PairwiseMRF,
    observed: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    *,
    likelihoods: Mapping[int, ArrayLike] | None = None,
    tol: float = 1e-6,
    max_iters: int = 500,
    damping: float = 0.0,
    schedule: Schedule = "sequential",
    on_nonconvergence: OnNonConvergence = "warn",
    warm_start: Posterior | NDArray[np.float64] | None = None,
) -> Posterior:
    """Run loopy BP on ``model`` given ``observed`` (clamped) and ``likelihoods`` (soft evidence).

    Parameters
    ----------
    observed : dict or (plots, classes), optional
        Plots whose class is known exactly.
    likelihoods : dict plot -> array (K,), optional
        Soft evidence, e.g. ``confusion[:, observed_class]`` of a noisy camera.
    tol, max_iters, damping, schedule, on_nonconvergence
        See :class:`BPOptions`. A run that misses ``tol`` undamped is retried with damping 0.5
        from the same start; if that misses too, ``on_nonconvergence`` decides.
    warm_start : Posterior or messages array, optional
        Start from these messages instead of uniform ones.

    Returns
    -------
    Posterior
    """
    opts = BPOptions(tol, max_iters, damping, schedule, on_nonconvergence)
    obs = normalise_observations(model.grid, model.n_classes, observed)
    soft = {int(model.grid.check_plots(p, "likelihood plot")): np.asarray(v, dtype=np.float64)
            for p, v in (likelihoods or {}).items()}
    start = warm_start.messages if isinstance(warm_start, Posterior) else warm_start
    if start is not None:
        expected = (4, *model.grid.shape, model.n_classes)
        if np.shape(start) != expected:
            raise InputError(f"warm_start messages must have shape {expected}, got {np.shape(start)}")
    return _run(model, obs, soft, opts, start)


def uniform_messages(grid: FieldGrid, n_classes: int) -> NDArray[np.float64]:
    return np.full((4, *grid.shape, n_classes), 1.0 / n_classes)


def _attempt(phi, msgs, model, opts, damping):
    res = np.zeros(opts.max_iters)
    sendm = _kernels.send_matrices(model.psi_along, model.psi_across)
    n = _kernels.run_loopy_bp(phi, msgs, sendm, opts.tol, opts.max_iters, damping,
                              opts.schedule == "sequential", res)
    return n, res[:n]


def _converge(phi, start, model, opts):
    """Run BP, retrying damped from ``start`` when the undamped run misses the tolerance."""
    msgs = start.copy()
    n, res = _attempt(phi, msgs, model, opts, opts.damping)
    total, damping = n, opts.damping
    if res[-1] >= opts.tol and opts.damping < FALLBACK_DAMPING:
        log.info("BP missed tol %.1e after %d sweeps (change %.2e); retrying with damping %.1f",
                 opts.tol, n, res[-1], FALLBACK_DAMPING)
        msgs = start.copy()
        n, res = _attempt(phi, msgs, model, opts, FALLBACK_DAMPING)
        total += n
        damping = FALLBACK_DAMPING
    converged = bool(res[-1] < opts.tol)
    if not converged:
        msg = (f"loopy BP did not converge: change {res[-1]:.2e} > tol {opts.tol:.1e} after "
               f"{total} sweeps (damping {damping})")
        if opts.on_nonconvergence == "raise":
            raise ConvergenceError(msg)
        if opts.on_nonconvergence == "warn":
            warnings.warn(msg, ConvergenceWarning, stacklevel=4)
    return msgs, total, res, converged, damping


def beliefs(phi: NDArray, msgs: NDArray, inside: NDArray | None = None) -> NDArray[np.float64]:
    """Normalised beliefs ``phi * prod(messages)``, shape (rows, cols, K); plots outside the
    field (``inside`` False) get uniform beliefs."""
    b = phi * msgs[0] * msgs[1] * msgs[2] * msgs[3]
    if inside is not None:
        b[~inside.reshape(b.shape[:2])] = 1.0
    s = b.sum(axis=-1, keepdims=True)
    if np.any(s <= 0) or not np.all(np.isfinite(s)):
        r, c = np.argwhere(~(s[..., 0] > 0))[0]
        raise InputError(f"the evidence has zero probability under the model (at plot row {r}, col {c})")
    return b / s


def _finish(model, obs, soft, opts, phi, msgs, total, res, converged, damping) -> Posterior:
    marg = beliefs(phi, msgs, model.mask).reshape(model.grid.n_plots, model.n_classes)
    for a in (marg, msgs, phi):
        a.setflags(write=False)
    return Posterior(model, dict(obs), dict(soft), marg, msgs, phi, total, res, converged, damping, opts)


def _run(model, obs, soft, opts, start) -> Posterior:
    phi = _evidence(model, obs, soft).reshape(*model.grid.shape, model.n_classes)
    if start is None:
        start = uniform_messages(model.grid, model.n_classes)
    msgs, total, res, converged, damping = _converge(phi, np.asarray(start, dtype=np.float64), model, opts)
    return _finish(model, obs, soft, opts, phi, msgs, total, res, converged, damping)


def _run_local(prev: Posterior, obs, soft, opts, changed, half) -> Posterior:
    model = prev.model
    grid = model.grid
    k = model.n_classes
    # only the changed plots' evidence and the windows' messages move: the rest of the field's
    # evidence and beliefs are the previous posterior's (on 333 x 333 rebuilding them all was
    # two thirds of a photo's update); the changed rows are built as _evidence builds them
    plots = np.asarray(changed, dtype=np.int64)
    flat_phi = np.array(prev.evidence, copy=True).reshape(grid.n_plots, k)
    flat_phi[plots] = _evidence_rows(model, plots, obs, soft)
    phi = flat_phi.reshape(*grid.shape, k)
    msgs = np.array(prev.messages, copy=True)
    total, res, converged, damping = 0, np.zeros(0), True, opts.damping
    windows = [grid.window(plot, half) for plot in changed]
    for r0, r1, c0, c1 in windows:
        win = np.ascontiguousarray(msgs[:, r0:r1, c0:c1])
        wphi = np.ascontiguousarray(phi[r0:r1, c0:c1])
        win, n, res, ok, damping = _converge(wphi, win, model, opts)
        msgs[:, r0:r1, c0:c1] = win
        total += n
        converged &= ok
    marg = np.array(prev.marginals, copy=True)
    block = marg.reshape(*grid.shape, k)
    inside = model.mask.reshape(grid.shape)
    for r0, r1, c0, c1 in windows:  # a plot's belief reads its own evidence and incoming messages
        block[r0:r1, c0:c1] = beliefs(phi[r0:r1, c0:c1], msgs[:, r0:r1, c0:c1], inside[r0:r1, c0:c1])
    for a in (marg, msgs, phi):
        a.setflags(write=False)
    return Posterior(model, dict(obs), dict(soft), marg, msgs, phi, total, res, converged, damping, opts)


def pair_beliefs(
    phi: NDArray[np.float64], msgs: NDArray[np.float64], psi_along: NDArray[np.float64],
    psi_across: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pairwise beliefs of every grid edge from BP messages.

    ``b_ij(xi, xj) ∝ cavity_i(xi) psi(xi, xj) cavity_j(xj)``, where the cavity of a plot is its
    evidence times the messages it receives from all neighbours but the other end of the edge.

    Parameters
    ----------
    phi : ndarray, shape (rows, cols, K)
        Evidence (``Posterior.evidence`` reshaped); zero rows for plots outside the field.
    msgs : ndarray, shape (4, rows, cols, K)
        Messages as in :class:`Posterior`.
    psi_along, psi_across : ndarray, shape (K, K)
        Pair potentials (any positive scale).

    Returns
    -------
    along : ndarray, shape (rows, cols - 1, K, K)
        ``along[r, c, x, y]``: belief that plot (r, c) is x and plot (r, c + 1) is y.
    across : ndarray, shape (rows - 1, cols, K, K)
        ``across[r, c, x, y]``: belief that (r, c) is x and (r + 1, c) is y. Edges with an end
        outside the field (zero evidence) get all-zero beliefs.
    """
    m_left, m_right, m_up, m_down = msgs
    vertical = phi * m_up * m_down  # cavity parts shared by both along-row ends
    left_end = (vertical * m_left)[:, :-1]  # all but the message from the right partner
    right_end = (vertical * m_right)[:, 1:]
    horizontal = phi * m_left * m_right
    up_end = (horizontal * m_up)[:-1]
    down_end = (horizontal * m_down)[1:]

    def joint(a: NDArray, psi: NDArray, b: NDArray) -> NDArray:
        j = a[..., :, None] * psi * b[..., None, :]
        s = j.sum(axis=(-2, -1), keepdims=True)
        return np.divide(j, s, out=np.zeros_like(j), where=s > 0)

    return joint(left_end, psi_along, right_end), joint(up_end, psi_across, down_end)


def pairwise_beliefs(post: Posterior) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pairwise beliefs ``(along, across)`` of a converged :class:`Posterior`; see
    :func:`pair_beliefs` for the shapes."""
    shape = (*post.grid.shape, post.model.n_classes)
    return pair_beliefs(post.evidence.reshape(shape), post.messages, post.model.psi_along,
                        post.model.psi_across)
