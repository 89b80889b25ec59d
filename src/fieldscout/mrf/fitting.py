"""Learning the prior: the pairwise MRF as a parameter family, fitted from photos or a full map.

The family (:func:`fieldscout.mrf.model.parametric`, :class:`MRFParameters`) has one
log-potential per class (class 0 fixed at 0) and two couplings, ``beta_t`` along rows (tillage)
and ``beta_o`` across rows, on a pair feature ``F``: the paper's linear ``1 - |xi - xj| / K``
or Potts ``[xi == xj]``.

* :func:`fit` (core: :func:`fit_parameters`) estimates the parameters from **partial**
  observations, exact or soft, under a weak prior (:class:`ParameterPrior`).
  ``method="predictive"`` (default): couplings by their posterior mode on a fixed grid, from the
  prequential likelihood of the photos under loopy BP; class potentials by the Bethe evidence,
  kept only as far as the photos show unequal classes (a Bayes factor against uniform
  classes). ``method="bethe"``: maximum a posteriori Bethe evidence, ``log Z_Bethe(clamped) -
  log Z_Bethe(free)``, whose gradient is clamped minus free expected statistics.
* :func:`fit_full_map` estimates them from a full map (last season's survey) by
  pseudo-likelihood (exact Newton, the objective is concave in the natural parameters) or by
  the Bethe route.
* :func:`bethe_log_evidence` and :func:`predictive_log_evidence`: the two approximations of
  ``log P(photos | model)``.

See ``docs/learning.md`` for the estimator, the prior widths, what they cost and why the
Bethe evidence alone overestimates the coupling from few photos.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._threads import map_on_threads
from ..errors import InputError
from ..grid import FieldGrid
from ..validation import check_bool, check_integer, check_mask, check_number
from . import _fitting_kernels, _kernels
from .belief_propagation import FALLBACK_DAMPING, Posterior, infer, normalise_observations
from .model import PAIR_FORMS, PairForm, PairwiseMRF, pair_feature, parametric

__all__ = [
    "COUPLING_STEPS",
    "DEFAULT_PRIOR",
    "FULL_MAP_PRIOR",
    "FitResult",
    "MRFParameters",
    "ParameterPrior",
    "bethe_log_evidence",
    "fit",
    "fit_full_map",
    "fit_parameters",
    "predictive_log_evidence",
]

log = logging.getLogger(__name__)

Method = Literal["pseudo-likelihood", "bethe"]


# ------------------------------------------------------------------------------- parameters
def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class MRFParameters:
    """A point of the parametric family, JSON-able and exact under a JSON round trip.

    Attributes
    ----------
    log_unary : tuple of float, length K
        Class log-potentials; stored relative to class 0 (``log_unary[0] == 0``).
    beta_t, beta_o : float
        Couplings along rows (tillage direction) and across rows; positive.
    pair_form : {"linear", "potts"}
        The pair feature, see :func:`fieldscout.mrf.model.pair_feature`.

    Examples
    --------
    >>> p = MRFParameters((0.0, -1.0), 1.5, 0.5)
    >>> MRFParameters.from_dict(p.to_dict()) == p
    True
    """

    log_unary: tuple[float, ...]
    beta_t: float
    beta_o: float
    pair_form: PairForm = "linear"

    def __post_init__(self) -> None:
        try:
            raw = [_as_float("log_unary entry", v) for v in self.log_unary]
        except TypeError:
            raise InputError(f"log_unary must be a sequence of K >= 2 numbers, got {self.log_unary!r}") from None
        if len(raw) < 2:
            raise InputError(f"log_unary must hold K >= 2 numbers, got {len(raw)}")
        # Python floats (not numpy scalars) so that json writes them exactly (repr round-trips)
        object.__setattr__(self, "log_unary", tuple(float(v - raw[0]) for v in raw))
        for name in ("beta_t", "beta_o"):
            v = _as_float(name, getattr(self, name))
            if v <= 0:
                raise InputError(f"{name} must be positive (attractive coupling), got {v!r}")
            object.__setattr__(self, name, v)
        if self.pair_form not in PAIR_FORMS:
            raise InputError(f"pair_form must be one of {', '.join(PAIR_FORMS)}, got {self.pair_form!r}")

    @property
    def n_classes(self) -> int:
        """K, the number of classes."""
        return len(self.log_unary)

    @classmethod
    def default(cls, n_classes: int, beta: float = 1.0, pair_form: PairForm = "linear") -> MRFParameters:
        """Uniform class potentials and ``beta_t = beta_o = beta``: the uninformed start."""
        if isinstance(n_classes, bool) or not isinstance(n_classes, int | np.integer) or n_classes < 2:
            raise InputError(f"n_classes must be an integer >= 2, got {n_classes!r}")
        return cls((0.0,) * int(n_classes), beta, beta, pair_form)

    def build(self, grid: FieldGrid, mask: ArrayLike | None = None, name: str | None = None) -> PairwiseMRF:
        """The :class:`PairwiseMRF` of these parameters on ``grid`` (``params`` carry them)."""
        return parametric(grid, self.log_unary, self.beta_t, self.beta_o, self.pair_form, mask, name)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (plain Python floats and strings)."""
        return {"log_unary": list(self.log_unary), "beta_t": self.beta_t, "beta_o": self.beta_o,
                "pair_form": self.pair_form}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MRFParameters:
        """Inverse of :meth:`to_dict`."""
        missing = {"log_unary", "beta_t", "beta_o"} - set(data)
        if missing:
            raise InputError(f"MRF parameters lack {', '.join(sorted(missing))}")
        return cls(tuple(data["log_unary"]), data["beta_t"], data["beta_o"], data.get("pair_form", "linear"))

    @classmethod
    def from_model(cls, model: PairwiseMRF) -> MRFParameters:
        """The parameters of a model of the family (``m1``, ``m2``, a fitted model).

        Raises :class:`~fieldscout.errors.InputError` for a model outside the family (per-plot
        unaries, other pair potentials, a non-positive coupling).
        """
        k = model.n_classes
        u = model.log_unary
        if not np.all(np.isfinite(u)) or np.ptp(u, axis=0).max() > 0:
            raise InputError(f"model {model.name!r} has per-plot unaries: not of the parametric family")
        for form in PAIR_FORMS:
            f = pair_feature(k, form)
            bt, bo = float(model.log_along[0, 0]), float(model.log_across[0, 0])
            if bt > 0 and bo > 0 and np.allclose(model.log_along, bt * f, rtol=0, atol=1e-12) and np.allclose(
                    model.log_across, bo * f, rtol=0, atol=1e-12):
                bt = float(model.params.get("beta_t", model.params.get("beta", bt)))
                bo = float(model.params.get("beta_o", model.params.get("beta", bo)))
                return cls(tuple(float(v) for v in u[0]), bt, bo, form)
        raise InputError(f"model {model.name!r} is not of the parametric family (linear or Potts pairs)")

    # natural coordinates theta = (u_1..u_{K-1}, beta_t, beta_o), optimisation z = (u, log beta)
    def _z(self) -> NDArray[np.float64]:
        return np.array([*self.log_unary[1:], math.log(self.beta_t), math.log(self.beta_o)])

    @classmethod
    def _from_z(cls, z: NDArray[np.float64], pair_form: PairForm) -> MRFParameters:
        return cls((0.0, *(float(v) for v in z[:-2])), float(math.exp(z[-2])), float(math.exp(z[-1])), pair_form)


@dataclass(frozen=True)
class ParameterPrior:
    """A weak prior on the parameters, so that a few photos do not overfit.

    * Couplings: ``log beta_t`` and ``log beta_o`` Gaussian around ``log beta``, written as
      the mean coupling ``s = (log beta_t + log beta_o) / 2`` with sd ``coupling_sd`` and the
      anisotropy ``a = (log beta_t - log beta_o) / 2`` with sd ``anisotropy_sd``.
    * Class potentials: ``class_pseudo_counts`` pseudo-photos per class on the independent-plot
      class frequencies ``softmax(log_unary)`` (a symmetric Dirichlet), shrinking toward equal
      class potentials.
    * ``decreasing_classes`` (the linear form): the class potentials are shrunk toward equal
      potentials, which in the linear form favour the middle classes; where the photos' commonest
      class is the lowest and a decreasing profile of frequencies explains them better than
      equal ones (:func:`_decreasing_centre`), they are shrunk toward that profile instead (a
      zero-heavy field read from ~10 photos otherwise got painted with a middle class).
    * ``exclude_ordered``: couplings at which the free BP of the model orders (several fixed
      points, in each of which one class takes the whole field, or one in which a class takes
      more than three quarters of it: the linear form's middle class with an odd K) are
      excluded from the estimator's grid. No survey field is ordered, but from 10-30
      scattered photos the prequential likelihood otherwise sometimes lands there (measured on
      the larvae field: the map painted one class, CES 0.27 where the commonest class scores
      0.55). On the linear 4-class model BP orders beyond beta ~ 2.5 isotropic, or beta_t 5.8 with
      beta_o 1.

    See ``docs/learning.md`` for why these widths.
    """

    beta: float = 1.0
    coupling_sd: float = 1.0
    anisotropy_sd: float = 1.0
    class_pseudo_counts: float = 2.0
    unequal_classes_prob: float = 0.5
    exclude_ordered: bool = True
    decreasing_classes: bool = True

    def __post_init__(self) -> None:
        for name in ("beta", "coupling_sd", "anisotropy_sd"):
            v = _as_float(name, getattr(self, name))
            if v <= 0:
                raise InputError(f"prior {name} must be positive, got {v!r}")
            object.__setattr__(self, name, v)
        a = _as_float("class_pseudo_counts", self.class_pseudo_counts)
        if a < 0:
            raise InputError(f"prior class_pseudo_counts must be >= 0, got {a!r}")
        object.__setattr__(self, "class_pseudo_counts", a)
        q = _as_float("unequal_classes_prob", self.unequal_classes_prob)
        if not 0 < q <= 1:
            raise InputError(f"prior unequal_classes_prob must lie in (0, 1], got {q!r}")
        object.__setattr__(self, "unequal_classes_prob", q)
        object.__setattr__(self, "exclude_ordered", bool(self.exclude_ordered))
        object.__setattr__(self, "decreasing_classes", bool(self.decreasing_classes))

    def log_density(self, z: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        """Log prior (up to a constant), its gradient and Hessian in ``z = (u_1.., log bt, log bo)``."""
        d = z.size
        grad = np.zeros(d)
        hess = np.zeros((d, d))
        m = math.log(self.beta)
        s = 0.5 * (z[-2] + z[-1]) - m
        a = 0.5 * (z[-2] - z[-1])
        vs, va = self.coupling_sd**2, self.anisotropy_sd**2
        value = -0.5 * s * s / vs - 0.5 * a * a / va
        grad[-2] = -0.5 * s / vs - 0.5 * a / va
        grad[-1] = -0.5 * s / vs + 0.5 * a / va
        hess[-2, -2] = hess[-1, -1] = -0.25 / vs - 0.25 / va
        hess[-2, -1] = hess[-1, -2] = -0.25 / vs + 0.25 / va
        alpha = self.class_pseudo_counts
        if alpha > 0:
            u = np.concatenate([[0.0], z[:-2]])
            k = u.size
            p = np.exp(u - float(np.logaddexp.reduce(u)))
            value += _class_log_prior(alpha, u)
            grad[:-2] = alpha - alpha * k * p[1:]
            hess[:-2, :-2] = -alpha * k * (np.diag(p[1:]) - np.outer(p[1:], p[1:]))
        return float(value), grad, hess


def _class_log_prior(alpha: float, u: NDArray) -> float:
    """``alpha * sum_k log softmax(u)_k``: the symmetric Dirichlet on the class frequencies of
    independent plots, as an (unnormalised) density in ``u``."""
    return float(alpha * (u.sum() - u.size * np.logaddexp.reduce(u)))


#: The prior :func:`fit` uses unless told otherwise.
DEFAULT_PRIOR = ParameterPrior()
#: The prior :func:`fit_full_map` uses unless told otherwise: a full map carries many times
#: the information of a mission's photos, so only a trace of shrinkage is kept (it keeps the
#: Newton steps finite on a field of one class).
FULL_MAP_PRIOR = ParameterPrior(coupling_sd=5.0, anisotropy_sd=5.0, class_pseudo_counts=0.5)


# ------------------------------------------------------------------------------ the problem
@dataclass(frozen=True, eq=False)
class _Layout:
    """Where the model lives: grid shape, classes, field mask, edge masks, degrees."""

    shape: tuple[int, int]
    k: int
    feature: NDArray[np.float64]
    inside: NDArray[np.bool_]  # (rows, cols)
    along: NDArray[np.bool_]  # (rows, cols - 1): both ends inside
    across: NDArray[np.bool_]  # (rows - 1, cols)
    degree: NDArray[np.float64]  # (rows, cols): neighbours inside, for inside plots

    @classmethod
    def of(cls, grid: FieldGrid, k: int, mask: NDArray[np.bool_], pair_form: PairForm) -> _Layout:
        inside = np.asarray(mask, dtype=bool).reshape(grid.shape)
        along = inside[:, :-1] & inside[:, 1:]
        across = inside[:-1] & inside[1:]
        degree = np.zeros(grid.shape)
        degree[:, :-1] += along
        degree[:, 1:] += along
        degree[:-1] += across
        degree[1:] += across
        return cls(grid.shape, k, pair_feature(k, pair_form), inside, along, across, degree)


@dataclass(frozen=True, eq=False)
class _Evidence:
    """Evidence as BP factors ``factor`` (largest entry 1) and exact logs ``log_factor``."""

    factor: NDArray[np.float64]  # (rows, cols, K)
    log_factor: NDArray[np.float64]  # (rows, cols, K), -inf where the class is ruled out
    count: int

    @classmethod
    def none(cls, layout: _Layout) -> _Evidence:
        shape = (*layout.shape, layout.k)
        return cls(np.ones(shape), np.zeros(shape), 0)


def _check_evidence(grid: FieldGrid, k: int, mask: NDArray[np.bool_], observations: Any,
                    likelihoods: Mapping[int, ArrayLike] | None) -> tuple[dict[int, int], dict[int, NDArray]]:
    obs = normalise_observations(grid, k, observations)
    soft: dict[int, NDArray] = {}
    for p, v in (likelihoods or {}).items():
        plot = int(grid.check_plots(p, "likelihood plot"))
        vec = np.asarray(v, dtype=np.float64)
        if vec.shape != (k,) or not np.all(np.isfinite(vec)) or np.any(vec < 0) or vec.sum() <= 0:
            raise InputError(f"likelihood at plot {plot} must be {k} non-negative numbers with a positive sum, "
                             f"got {np.asarray(v)!r}")
        soft[plot] = vec
    outside = [p for p in (*obs, *soft) if not mask[p]]
    if outside:
        raise InputError(f"plot {outside[0]} lies outside the field and cannot be observed")
    return obs, soft


def _evidence(layout: _Layout, obs: Mapping[int, int], soft: Mapping[int, NDArray]) -> _Evidence:
    rows, cols = layout.shape
    k = layout.k
    factor = np.ones((rows * cols, k))
    log_factor = np.zeros((rows * cols, k))
    if soft:
        plots = np.fromiter(soft, dtype=np.int64, count=len(soft))
        lik = np.stack([soft[p] for p in plots.tolist()])
        with np.errstate(divide="ignore"):
            log_factor[plots] = np.log(lik)
        factor[plots] = lik / lik.max(axis=1, keepdims=True)
    if obs:
        plots = np.fromiter(obs, dtype=np.int64, count=len(obs))
        classes = np.fromiter(obs.values(), dtype=np.int64, count=len(obs))
        kept = log_factor[plots, classes]
        factor[plots] = 0.0
        factor[plots, classes] = 1.0
        log_factor[plots] = -np.inf
        log_factor[plots, classes] = kept
    return _Evidence(factor.reshape(rows, cols, k), log_factor.reshape(rows, cols, k), len(obs) + len(soft))


@dataclass
class _Side:
    """One side of the Bethe evidence ratio (free or clamped): its evidence and BP messages,
    kept between evaluations so that each BP run starts warm."""

    evidence: _Evidence
    msgs: NDArray[np.float64]  # (4, rows, cols, K)
    tol: float
    max_iters: int
    sweeps: int = 0
    converged: bool = True
    counts: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def evaluate(self, layout: _Layout, theta: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Bethe ``log Z`` at natural parameters ``theta = (u_1.., beta_t, beta_o)`` and its
        gradient, the expected sufficient statistics under the BP beliefs (exact at a fixed
        point); BP runs warm from the kept messages."""
        k = layout.k
        u = np.concatenate([[0.0], theta[:k - 1]])
        log_t = float(theta[k - 1]) * layout.feature
        log_o = float(theta[k]) * layout.feature
        phi = np.exp(u - u.max()) * self.evidence.factor
        phi[~layout.inside] = 0.0  # plots outside send uniform messages: absent
        _converge(phi, self.msgs, _send(log_t, log_o), self)
        self.counts = np.empty(k)
        value, stat_t, stat_o = _fitting_kernels.bethe_terms(
            phi, u + self.evidence.log_factor, self.msgs, layout.feature, log_t, log_o, layout.inside,
            layout.degree, self.counts)
        if np.isnan(value):
            raise InputError("the observations have zero probability under the model")
        return value, np.concatenate([self.counts[1:], [stat_t, stat_o]])


@dataclass
class _Sweeps:
    """What :func:`_converge` counts for a run: its settings, sweeps and convergence."""

    tol: float
    max_iters: int
    sweeps: int = 0
    converged: bool = True


def _add_sweeps(into: Any, run: _Sweeps) -> None:
    """Count ``run``'s sweeps and convergence in ``into`` (a :class:`_Side` or a :class:`_Sweeps`)."""
    into.sweeps += run.sweeps
    into.converged = into.converged and run.converged


def _send(log_t: NDArray, log_o: NDArray) -> NDArray:
    return _kernels.send_matrices(np.exp(log_t - log_t.max()), np.exp(log_o - log_o.max()))


def _converge(phi: NDArray, msgs: NDArray, sendm: NDArray, side: Any) -> None:
    """Loopy BP in place, retrying damped (as :func:`belief_propagation.infer` does) when the
    undamped run misses the tolerance; ``side`` counts the sweeps and notes non-convergence."""
    res = np.zeros(side.max_iters)
    start = msgs.copy()
    n = _kernels.run_loopy_bp(phi, msgs, sendm, side.tol, side.max_iters, 0.0, True, res)
    side.sweeps += n
    if res[n - 1] >= side.tol:
        msgs[...] = start
        n = _kernels.run_loopy_bp(phi, msgs, sendm, side.tol, side.max_iters, FALLBACK_DAMPING, True, res)
        side.sweeps += n
        side.converged = side.converged and bool(res[n - 1] < side.tol)


# ----------------------------------------------------------------------------- the optimiser
def _newton(fun: Callable[[NDArray], tuple[float, NDArray]], z0: NDArray,
            hess: Callable[[NDArray, NDArray], NDArray], max_steps: int, step_tol: float,
            max_move: float) -> tuple[NDArray, float, int, bool, NDArray]:
    """Maximise ``fun`` (value, gradient) from ``z0`` by damped Newton steps.

    ``hess(z, grad)`` gives the Hessian at ``z``; its eigenvalues are clipped below zero so each
    step goes uphill, the step is capped at ``max_move`` per coordinate (a trust region for an
    approximate objective) and halved up to 8 times while the value drops. A fixed step cap
    and no clock: the same start gives the same answer. Returns the optimum, its value, the
    steps taken, whether the last step was below ``step_tol``, and the last (clipped) Hessian.
    """
    z = np.array(z0, dtype=np.float64)
    value, grad = fun(z)
    h = -np.eye(z.size)
    for step in range(1, max_steps + 1):
        raw = hess(z, grad)
        w, v = np.linalg.eigh(0.5 * (raw + raw.T))
        w = np.minimum(w, -1e-6 * max(1.0, float(np.abs(w).max())))
        h = (v * w) @ v.T
        delta = -(v @ ((v.T @ grad) / w))
        biggest = float(np.abs(delta).max())
        if biggest > max_move:
            delta *= max_move / biggest
        for _ in range(9):
            t_value, t_grad = fun(z + delta)
            if t_value >= value - 1e-9 * max(1.0, abs(value)):
                break
            delta *= 0.5
        else:  # no uphill step left: at the optimum to the precision of BP
            return z, value, step, bool(np.abs(delta).max() < step_tol), h
        z, value, grad = z + delta, t_value, t_grad
        if float(np.abs(delta).max()) < step_tol:
            return z, value, step, True, h
    return z, value, max_steps, False, h


# --------------------------------------------------------------------- the Bethe objective
@dataclass
class _Bethe:
    """``log Z_Bethe(clamped) - log Z_Bethe(free) + log prior`` in ``z = (u_1.., log bt, log bo)``."""

    layout: _Layout
    free: _Side
    clamped: _Side
    prior: ParameterPrior
    #: start the free BP from the clamped fixed point at the first evaluation: where BP has
    #: several fixed points (strong coupling: one per dominant class) the free run then lands
    #: in the photos' phase, not on the symmetric saddle whose Bethe ``log Z`` is far too low
    align_free: bool = True

    def __call__(self, z: NDArray) -> tuple[float, NDArray]:
        theta = np.concatenate([z[:-2], np.exp(z[-2:])])
        zc, gc = self.clamped.evaluate(self.layout, theta)
        if self.align_free:
            self.free.msgs[...] = self.clamped.msgs
            self.align_free = False
        zf, gf = self.free.evaluate(self.layout, theta)
        lp, gp, _ = self.prior.log_density(z)
        g = gc - gf
        g[-2:] *= theta[-2:]  # d/d log beta = beta d/d beta
        return zc - zf + lp, g + gp

    def maximise(self, z0: NDArray, active: NDArray, max_steps: int, step_tol: float,
                 fd_step: float, hessian: NDArray | None = None) -> tuple[NDArray, float, int, bool, NDArray]:
        """Newton over the coordinates ``active`` (the others held), Hessian by forward
        differences of the exact gradient (``len(active)`` evaluations per step), or, when
        ``hessian`` is given (a warm start's), that one at every step (a chord method: no
        differences, linear convergence, enough near the optimum)."""
        base = np.array(z0, dtype=np.float64)

        def full(za: NDArray) -> NDArray:
            z = base.copy()
            z[active] = za
            return z

        def fun(za: NDArray) -> tuple[float, NDArray]:
            value, grad = self(full(za))
            return value, grad[active]

        def column(za: NDArray, grad: NDArray, j: int) -> tuple[NDArray, tuple[_Sweeps, _Sweeps]]:
            # from a copy of the messages at za: the columns do not depend on their order
            e = np.zeros(za.size)
            e[j] = fd_step
            f, c = self.free, self.clamped
            twin = _Bethe(self.layout, _Side(f.evidence, f.msgs.copy(), f.tol, f.max_iters),
                          _Side(c.evidence, c.msgs.copy(), c.tol, c.max_iters), self.prior, align_free=False)
            col = (twin(full(za + e))[1][active] - grad) / fd_step
            # only the counts are kept, not the copied messages
            free, clamped = (_Sweeps(s.tol, s.max_iters, s.sweeps, s.converged) for s in (twin.free, twin.clamped))
            return col, (free, clamped)

        def hess(za: NDArray, grad: NDArray) -> NDArray:
            if hessian is not None:
                return hessian
            # forward differences; the kernels release the GIL, so the columns share the threads
            # numba may use
            done = map_on_threads(lambda j: column(za, grad, j), range(za.size),
                                  min(numba.get_num_threads(), za.size))
            for _, (free, clamped) in done:
                _add_sweeps(self.free, free)
                _add_sweeps(self.clamped, clamped)
            return np.stack([col for col, _ in done], axis=1)

        za, value, steps, converged, h = _newton(fun, base[active], hess, max_steps, step_tol, max_move=1.0)
        return full(za), value, steps, converged, h


# ------------------------------------------------------------------- the predictive grid
#: Coupling grid of the predictive estimator, per axis, as multiples of the prior's ``beta``:
#: 6 log-spaced values from beta / 3.2 to 5.8 beta (ratio 1.8). The posterior mean in
#: ``log beta`` interpolates between them; the prior's beta is a grid value, the paper's
#: M1/M2 couplings (2; 4 and 1) are not.
COUPLING_STEPS: tuple[float, ...] = tuple(float(1.8**e) for e in range(-2, 4))
#: Tolerance of the local BP update after each photo of the predictive pass: the prequential
#: log-likelihood of 60 photos moves by < 0.04 nats against 1e-6, at a third of the cost.
PASS_TOL = 1e-3
#: Tolerance of the global BP runs on the grid: the Bethe ``log Z`` is stationary at a fixed
#: point, so its error is second order in the messages' and 1e-3 moves the evidence
#: differences by < 0.01 nats (1e-6 costs four times the sweeps).
GRID_TOL = 1e-3
#: The class potentials are refitted at the estimated couplings only when the posterior
#: weight of unequal classes exceeds this; else the stage-1 (or previous) ones are shrunk.
LEARN_REFIT = 0.05
#: A warm fit keeps the learned class potentials of the previous call's grid when the new
#: stage-1 potentials differ by less than this (the free runs of the grid then stand).
U1_REUSE = 0.05


@dataclass(frozen=True, eq=False)
class _GridState:
    """The predictive estimator's state, for warm starts. Per grid point: BP messages of the
    uniform-class model (``u = 0``) with every photo so far entered and with none (from the
    uniform start: the prequential pass's prior; and from the clamped fixed point), its
    prequential log-likelihood, and the BP messages (free, clamped) of the learned classes."""

    key: tuple  # layout and grid: a warm start must match it
    photos: tuple  # ((plot, likelihood tuple), ...) already entered, in order
    betas: NDArray[np.float64]  # (G, 2)
    u1: NDArray[np.float64]  # (K,) the learned class potentials the ``*1`` entries belong to
    loglik: NDArray[np.float64]  # (G,) prequential, u = 0
    free_log_z: NDArray[np.float64]  # (G,) Bethe log Z of the free model, u = 0 (from aligned0)
    free1_log_z: NDArray[np.float64]  # (G,) the same with u1 (from free1)
    free0: NDArray[np.float64]  # (G, 4, rows, cols, K)
    clamped0: NDArray[np.float64]
    aligned0: NDArray[np.float64]
    free1: NDArray[np.float64]
    clamped1: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class _FitState:
    """What a :class:`FitResult` keeps for the next fit: the predictive grid and the Bethe
    messages (free, clamped) at the estimate."""

    grid: _GridState
    bethe_free: NDArray[np.float64]
    bethe_clamped: NDArray[np.float64]
    ref_free: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # stage 1 (weakest coupling)
    ref_clamped: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    ref_unary: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    ref_hessian: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # stage 1, in u
    bethe_hessian: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # stage 3, in u
    fit_unary: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))  # stage 3, unshrunk


def _photo_sequence(k: int, obs: Mapping[int, int], soft: Mapping[int, NDArray]) -> tuple:
    """The photos in the order they enter the prequential likelihood: exact ones (as one-hot
    likelihoods), then soft ones, each in its mapping's order."""
    seq = [(p, tuple(float(c == x) for x in range(k))) for p, c in obs.items()]
    seq += [(p, tuple(float(v) for v in lik)) for p, lik in soft.items()]
    return tuple(seq)


def _grid_log_prior(prior: ParameterPrior, betas: NDArray) -> NDArray:
    z = np.log(betas) - math.log(prior.beta)
    s = 0.5 * (z[:, 0] + z[:, 1])
    a = 0.5 * (z[:, 0] - z[:, 1])
    return -0.5 * s * s / prior.coupling_sd**2 - 0.5 * a * a / prior.anisotropy_sd**2


#: Side of the square field on which the ordering of the free BP is probed.
ORDER_PROBE = 25
#: The free BP is ordered when it has several fixed points: started from messages tilted toward
#: different classes it ends on mean class marginals that differ by more than this.
ORDER_GAP = 0.05
#: ... or when it has one, in which a single class takes more than this share of the field: the
#: linear form with an odd number of classes slides into its middle class instead of splitting
#: into phases (K = 3: 79-100 % of the field from beta 3.2 isotropic or 5.8 with 1; K = 5: 82-95 %
#: from beta 3.2 with 5.8), and there the Bethe excess of learned classes misleads the fit as in a
#: split phase. With an even K or the Potts form no coupling is newly flagged (the 4-class grid's
#: unflagged points hold at most 43 % in one class, the 2-class one's 52 %).
ORDER_SHARE = 0.75


@functools.lru_cache(maxsize=32)
def _ordered_couplings(k: int, pair_form: str, betas: tuple[tuple[float, float], ...]) -> tuple[bool, ...]:
    """For each (beta_t, beta_o): whether the free BP of the family (uniform classes) is ordered:
    it has several fixed points, one per class that takes the field, so that messages tilted 5 %
    toward different classes (the extremes and the middle) end on different marginals; or one,
    in which a class takes more than :data:`ORDER_SHARE` of the field."""
    from .belief_propagation import infer, uniform_messages

    grid = FieldGrid(ORDER_PROBE, ORDER_PROBE)
    tilts = sorted({0, k - 1, (k - 1) // 2, k // 2})
    out = []
    for bt, bo in betas:
        model = parametric(grid, (0.0,) * k, bt, bo, pair_form)  # type: ignore[arg-type]
        ends = []
        for cls in tilts:
            tilted = uniform_messages(grid, k).copy()
            tilted[..., cls] *= 1.05
            tilted /= tilted.sum(axis=-1, keepdims=True)
            ends.append(infer(model, warm_start=tilted, on_nonconvergence="ignore", max_iters=2000)
                        .marginals.mean(axis=0))
        gap = max(float(np.abs(a - b).max()) for a in ends for b in ends)
        out.append(gap > ORDER_GAP or max(float(e.max()) for e in ends) > ORDER_SHARE)
    return tuple(out)


def _base(layout: _Layout, u: NDArray) -> NDArray:
    base = np.exp(u - u.max()) * np.ones((*layout.shape, layout.k))
    base[~layout.inside] = 0.0
    return base


def _bethe_side(layout: _Layout, u: NDArray, evidence: _Evidence, msgs: NDArray, log_t: NDArray, log_o: NDArray,
                side: Any, converge: bool = True, sendm: NDArray | None = None) -> tuple[float, NDArray]:
    """Bethe ``log Z`` and class counts at class potentials ``u`` (BP converged in place, unless
    the messages are known to be within the tolerance already); ``sendm``: ``_send(log_t, log_o)``
    if the caller has it."""
    phi = _base(layout, u) * evidence.factor
    if converge:
        _converge(phi, msgs, _send(log_t, log_o) if sendm is None else sendm, side)
    counts = np.empty(layout.k)
    value = _fitting_kernels.bethe_terms(phi, u + evidence.log_factor, msgs, layout.feature, log_t, log_o,
                                         layout.inside, layout.degree, counts)[0]
    if np.isnan(value):
        raise InputError("the observations have zero probability under the model")
    return float(value), counts


def _decreasing_rate(counts: NDArray) -> float:
    """The rate ``lam >= 0`` of the class frequencies ``p_k ~ exp(-lam k)`` whose mean class is
    that of ``counts`` (0 where their mean class is the middle one or above)."""
    k = counts.size
    classes = np.arange(k)
    target = float(counts @ classes / counts.sum())
    if target >= (k - 1) / 2:
        return 0.0
    lo, hi = 0.0, 50.0  # the mean class falls monotonically with lam: bisection
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p = np.exp(-mid * classes)
        if float(p @ classes / p.sum()) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _decreasing_centre(photos: NDArray, pseudo_counts: float) -> NDArray:
    """Where the class potentials shrink to: equal potentials (zeros), or ``u_k = -w lam k``.

    ``photos`` are the photos' class counts (soft ones as their normalised likelihoods). Only
    where the lowest class is (one of) the commonest among them: the decreasing profile ``p_k ~
    exp(-lam k)`` with their mean class (pseudo-counts added) is weighed against equal
    frequencies by the photos' likelihood as independent plots, less half a log of the photo
    count for its one rate (BIC); its weight ``w`` is that odds' probability, and below 1/2 the
    centre stays at 0. Independent plots: at the weakest grid coupling the class potentials are
    the frequencies (stage 1).
    """
    k = photos.size
    centre = np.zeros(k)
    n = float(photos.sum())
    if n <= 0 or photos[0] < photos.max() - 1e-9:
        return centre
    lam = _decreasing_rate(photos + pseudo_counts)
    p = np.exp(-lam * np.arange(k))
    p /= p.sum()
    odds = float(photos @ np.log(p * k)) - 0.5 * math.log(max(n, 1.0))
    w = 1.0 / (1.0 + math.exp(-odds))
    if w > 0.5:
        centre = -w * lam * np.arange(k, dtype=np.float64)
    return centre


def _predictive_grid(layout: _Layout, u1: NDArray, evidence: _Evidence, seq: tuple, previous: _GridState | None,
                     key: tuple, betas: NDArray, side: Any) -> tuple[NDArray, NDArray, _GridState]:
    """Log-likelihood of the photos at each grid coupling, for uniform classes and for ``u1``.

    Uniform classes (``u = 0``): the prequential BP log-likelihood ``sum_t log P_BP(photo_t |
    photos before t)``; photos entered by an earlier call (``previous``) keep their terms and
    only the new ones are entered. Learned classes ``u1``: that plus the difference of Bethe
    evidences between ``u1`` and ``u = 0`` at the same coupling, which tracks the prequential
    difference to 0.1 nats on 60 photos (the Bethe excess depends on the coupling, not on the
    class potentials). Both Bethe free runs start from the clamped fixed point, so that where
    BP has several fixed points both evidences come from the photos' phase (the linear form has
    two even where the order probe sees none: a middle-class phase from the uniform start, the
    photos' from the clamped one). Returns both log-likelihood arrays and the new state (arrays
    writable).
    """
    rows, cols = layout.shape
    k = layout.k
    g_count = betas.shape[0]
    known = 0
    # the Bethe runs start afresh unless a whole state is continued (FitResult.exact_warm_start
    # keeps the prequential pass only, and marks it with an empty u1)
    fresh_sides = True
    if previous is not None and previous.key == key and previous.photos == seq[:len(previous.photos)]:
        known = len(previous.photos)
        fresh_sides = previous.u1.size == 0
        loglik, free0, clamped0 = (np.array(a, copy=True) for a in (previous.loglik, previous.free0,
                                                                     previous.clamped0))
        if fresh_sides:
            free_log_z, free1_log_z = np.zeros(g_count), np.zeros(g_count)
            aligned0, free1, clamped1 = (np.empty_like(free0) for _ in range(3))
        else:
            free_log_z, free1_log_z, aligned0, free1, clamped1 = (
                np.array(a, copy=True) for a in (previous.free_log_z, previous.free1_log_z, previous.aligned0,
                                                 previous.free1, previous.clamped1))
    else:
        loglik, free_log_z, free1_log_z = np.zeros(g_count), np.zeros(g_count), np.zeros(g_count)
        free0 = np.full((g_count, 4, rows, cols, k), 1.0 / k)
        clamped0, aligned0, free1, clamped1 = free0.copy(), free0.copy(), free0.copy(), free0.copy()
    new = seq[known:]
    plot_r = np.array([p // cols for p, _ in new], dtype=np.int64)
    plot_c = np.array([p % cols for p, _ in new], dtype=np.int64)
    lik = np.array([v for _, v in new], dtype=np.float64).reshape(len(new), k)
    zero = np.zeros(k)
    uniform = _base(layout, zero)
    entered = uniform * _evidence_factor(layout, seq[:known])
    none = _Evidence.none(layout)
    learned = np.empty(g_count)
    sends = [_send(betas[g, 0] * layout.feature, betas[g, 1] * layout.feature) for g in range(g_count)]
    if known == 0:  # each point's free fixed point, from its neighbour's (a closer start than uniform)
        for g in range(g_count):
            if g > 0:
                free0[g] = free0[g - 1]
            _converge(uniform, free0[g], sends[g], side)
            clamped0[g] = free0[g]
    u1_changed = previous is not None and not np.array_equal(u1, previous.u1)

    def point(g: int) -> _Sweeps:
        """Grid point g: its own messages, log-likelihoods and sweep count (the points are
        independent, so they can run in any order, on any thread, to the same floats)."""
        count = _Sweeps(side.tol, side.max_iters)
        log_t, log_o = betas[g, 0] * layout.feature, betas[g, 1] * layout.feature
        phi = entered.copy()
        loglik[g] = _fitting_kernels.predictive_pass(phi, clamped0[g], sends[g], plot_r, plot_c, lik, PASS_TOL, 200,
                                                     float(loglik[g]))
        # the pass leaves every message within PASS_TOL of its fixed point, and the Bethe
        # log Z is stationary there: no global run needed
        c0 = _bethe_side(layout, zero, evidence, clamped0[g], log_t, log_o, count, converge=False)[0]
        if fresh_sides:
            aligned0[g], clamped1[g], free1[g] = clamped0[g], clamped0[g], clamped0[g]
            free_log_z[g] = _bethe_side(layout, zero, none, aligned0[g], log_t, log_o, count, sendm=sends[g])[0]
        # the free model with u1 is photo-free (known > 0: previous is set)
        if fresh_sides or u1_changed:
            free1_log_z[g] = _bethe_side(layout, u1, none, free1[g], log_t, log_o, count, sendm=sends[g])[0]
        excess = (_bethe_side(layout, u1, evidence, clamped1[g], log_t, log_o, count, sendm=sends[g])[0]
                  - free1_log_z[g]
                  - c0 + free_log_z[g])
        learned[g] = loglik[g] + excess
        return count

    # the kernels release the GIL: the points share the threads numba may use (one in a
    # campaign's workers, where this runs in order)
    counts = map_on_threads(point, range(g_count), min(numba.get_num_threads(), g_count))
    for count in counts:
        _add_sweeps(side, count)
    state = _GridState(key, seq, betas, u1.copy(), loglik, free_log_z, free1_log_z, free0, clamped0, aligned0, free1,
                       clamped1)
    return loglik, learned, state


def _evidence_factor(layout: _Layout, seq: tuple) -> NDArray:
    factor = np.ones((layout.shape[0] * layout.shape[1], layout.k))
    for p, lik in seq:
        v = np.asarray(lik)
        factor[p] *= v / v.max()
    return factor.reshape(*layout.shape, layout.k)


#: The posterior over couplings is read on a grid this many times finer per axis, the
#: log-likelihood interpolated between the computed grid points by monotone cubics: the
#: likelihood drops steeply above its peak and slowly below it, so a posterior mean on the
#: coarse points alone falls short of the peak (M1: 1.5 for a peak at 1.9).
REFINE = 6


def _pchip_weights(x: NDArray, y: NDArray) -> NDArray:
    """Slopes of the monotone (Fritsch-Carlson) cubic through ``(x, y)`` along the last axis."""
    h = np.diff(x)
    delta = np.diff(y, axis=-1) / h
    d = np.zeros_like(y)
    inner = (delta[..., :-1] * delta[..., 1:]) > 0
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        harmonic = (w1 + w2) / (w1 / delta[..., :-1] + w2 / delta[..., 1:])
    d[..., 1:-1] = np.where(inner, harmonic, 0.0)
    d[..., 0] = delta[..., 0]
    d[..., -1] = delta[..., -1]
    return d


def _pchip(x: NDArray, y: NDArray, xq: NDArray) -> NDArray:
    """Monotone cubic interpolation of ``y`` (nodes ``x`` on its last axis) at ``xq``."""
    d = _pchip_weights(x, y)
    i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
    h = x[i + 1] - x[i]
    t = (xq - x[i]) / h
    h00, h10 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t
    h01, h11 = -2 * t**3 + 3 * t**2, t**3 - t**2
    return h00 * y[..., i] + h10 * h * d[..., i] + h01 * y[..., i + 1] + h11 * h * d[..., i + 1]


def _refine(log_axis: NDArray, surface: NDArray) -> tuple[NDArray, NDArray]:
    """The ``(n, n)`` surface on the ``(m, m)`` finer grid, and that grid's log axis."""
    fine = np.linspace(log_axis[0], log_axis[-1], (log_axis.size - 1) * REFINE + 1)
    across = _pchip(log_axis, surface, fine)  # (n, m): along beta_o for each beta_t
    return fine, _pchip(log_axis, across.T, fine).T  # (m, m)


def _coarse_weights(fine: NDArray, n_axis: int) -> NDArray:
    """Posterior weights of the fine grid gathered to the nearest computed grid point."""
    nearest = np.rint(np.arange(fine.shape[0]) / REFINE).astype(int)
    out = np.zeros((n_axis, n_axis))
    np.add.at(out, (nearest[:, None], nearest[None, :]), fine)
    return out.ravel()


def _log_dirichlet_norm(k: int, alpha: float) -> float:
    """Log normaliser of the class prior ``prod_k softmax(u)_k ** alpha`` as a density in ``u``."""
    return math.lgamma(k * alpha) - k * math.lgamma(alpha)


# ------------------------------------------------------------------------------ the results
#: Grid couplings below this posterior weight are left out of :meth:`FitResult.averaged_posterior`.
AVERAGE_MIN_WEIGHT = 1e-3


@dataclass(frozen=True, eq=False)
class FitResult:
    """What :func:`fit_parameters` found, and the state to warm-start the next fit.

    Attributes
    ----------
    parameters : MRFParameters
    model : PairwiseMRF
        ``parameters`` built on the input model's grid and mask (name ``"learned"``).
    method : {"predictive", "bethe"}
    log_evidence : float
        ``"predictive"``: log of the photos' probability averaged over the coupling grid under
        the prior (prequential BP likelihoods); ``"bethe"``: the Bethe approximation of
        ``log P(photos | parameters)``.
    steps : int
        Newton steps taken (all stages).
    converged : bool
        Whether the last Newton stage ended on a step below ``step_tol`` and every BP run met
        its tolerance.
    sweeps : int
        BP sweeps of the global runs (the local updates of the predictive pass not counted).
    coupling_grid : ndarray, shape (G, 2)
        ``(beta_t, beta_o)`` of the grid (``"predictive"``; empty for ``"bethe"``).
    coupling_weights : ndarray, shape (G,)
        Their posterior weights.
    unequal_classes_weight : float
        ``"predictive"``: posterior probability that the class frequencies differ from the
        default (the learned class potentials are shrunk by this factor); 1 for ``"bethe"``.
    """

    parameters: MRFParameters
    model: PairwiseMRF
    method: str
    log_evidence: float
    steps: int
    converged: bool
    sweeps: int = 0
    coupling_grid: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    coupling_weights: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    unequal_classes_weight: float = 1.0
    state: Any = field(default=None, repr=False)

    def averaged_posterior(self, posterior: Posterior, *, min_weight: float = AVERAGE_MIN_WEIGHT) -> Posterior:
        """The beliefs given the photos of ``posterior`` averaged over the couplings' posterior
        instead of taken at its mode: each grid coupling of weight ``>= min_weight`` (weights
        renormalised), with the fitted class potentials, gets its own BP run on the photos, and
        the marginals are their weighted mean (the rest of ``posterior`` is kept, its messages
        those of the mode's run). From a few dozen photos the couplings' posterior is flat (the 8
        heaviest of the 36 grid points hold about half of it), and the mode alone is a noisy
        pick from it: on fixed designs' photos the averaged map lost less against the true prior's
        (``docs/learning.md``). A ``"bethe"`` fit has no grid: ``posterior`` comes back as given.

        Each run takes ``posterior``'s BP options; ``converged`` holds only if every run
        converged. The messages stay the mode's: a photo added with ``observe`` continues from
        the mode's beliefs, not from the average (average again after it)."""
        w = self.coupling_weights
        keep = np.flatnonzero(w >= float(min_weight)) if w.size else np.zeros(0, dtype=np.int64)
        if keep.size == 0:
            return posterior
        p = self.parameters
        model = self.model
        o = posterior.options
        total = np.zeros_like(posterior.marginals)
        converged = posterior.converged
        for i in keep:  # in grid order: the same sum, bit for bit, on every replay
            bt, bo = self.coupling_grid[i]
            point = MRFParameters(p.log_unary, float(bt), float(bo), p.pair_form).build(model.grid, model.mask)
            beliefs = infer(point, posterior.observed, likelihoods=posterior.likelihoods, tol=o.tol,
                            max_iters=o.max_iters, damping=o.damping, schedule=o.schedule,
                            on_nonconvergence="ignore", warm_start=posterior)
            total += w[i] * beliefs.marginals
            converged = converged and beliefs.converged
        total /= float(w[keep].sum())
        total.setflags(write=False)
        return dataclasses.replace(posterior, marginals=total, converged=converged)

    def exact_warm_start(self) -> FitResult:
        """This result with only the state a warm start reproduces exactly: the coupling grid's
        prequential pass (uniform classes), which the next fit (same options) continues over the
        new photos only. The next fit then gives the same estimates, bit for bit, as one
        warm-started from ``self.parameters`` alone (fewer BP sweeps); the Bethe runs, whose
        warm starts drift from a fresh fit's along a chain of fits, start afresh."""
        kept = self.state
        if not isinstance(kept, _FitState) or kept.grid.photos == ():
            return dataclasses.replace(self, state=None)
        empty = np.zeros(0)
        # an empty u1 marks a prequential-only state (see _predictive_grid)
        grid = dataclasses.replace(kept.grid, u1=empty, free_log_z=empty, free1_log_z=empty, aligned0=empty,
                                   free1=empty, clamped1=empty)
        return dataclasses.replace(self, state=_FitState(grid, empty, empty))


def _start(model: PairwiseMRF, warm_start: Any, pair_form: PairForm | None,
           prior: ParameterPrior) -> tuple[MRFParameters, FitResult | None]:
    previous = None
    if isinstance(warm_start, FitResult):
        other = warm_start.model
        if other.grid.shape != model.grid.shape or not np.array_equal(other.mask, model.mask):
            raise InputError(f"warm_start is the fit of another field ({other.grid.shape[0]} x "
                             f"{other.grid.shape[1]} plots, {int(other.mask.sum())} inside; this one "
                             f"{model.grid.shape[0]} x {model.grid.shape[1]}, {int(model.mask.sum())}): its state "
                             "does not carry over; pass its .parameters to start from its values")
        previous, start = warm_start, warm_start.parameters
    elif isinstance(warm_start, MRFParameters):
        start = warm_start
    elif isinstance(warm_start, PairwiseMRF):
        start = MRFParameters.from_model(warm_start)
    elif warm_start is None:
        try:
            start = MRFParameters.from_model(model)
        except InputError:
            start = MRFParameters.default(model.n_classes, prior.beta, pair_form or "linear")
    else:
        raise InputError(f"warm_start must be a FitResult, MRFParameters or PairwiseMRF, got {type(warm_start)!r}")
    if start.n_classes != model.n_classes:
        raise InputError(f"warm start has {start.n_classes} classes, the model {model.n_classes}")
    if pair_form is not None and pair_form != start.pair_form:
        if pair_form not in PAIR_FORMS:
            raise InputError(f"pair_form must be one of {', '.join(PAIR_FORMS)}, got {pair_form!r}")
        start = MRFParameters(start.log_unary, start.beta_t, start.beta_o, pair_form)
        previous = None  # messages of another family are no use
    return start, previous


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_positive(name: str, value: Any) -> float:
    v = _as_float(name, value)
    if v <= 0:
        raise InputError(f"{name} must be positive, got {value!r}")
    return v


def _kept(state: Any, name: str, shape: tuple) -> NDArray | None:
    a = getattr(state, name, None)
    return np.array(a, dtype=np.float64, copy=True) if a is not None and a.shape == shape else None


def fit_parameters(
    model: PairwiseMRF,
    observations: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    *,
    likelihoods: Mapping[int, ArrayLike] | None = None,
    method: Literal["predictive", "bethe"] = "predictive",
    prior: ParameterPrior | None = None,
    warm_start: FitResult | MRFParameters | PairwiseMRF | None = None,
    pair_form: PairForm | None = None,
    max_steps: int = 6,
    step_tol: float = 5e-3,
    bp_tol: float = 1e-6,
    bp_max_iters: int = 500,
    fd_step: float = 1e-2,
    coupling_estimate: Literal["mode", "mean"] = "mode",
) -> FitResult:
    """Fit the parametric family to partial observations (photos).

    ``method="predictive"`` (default), in three stages:

    1. *class potentials first*: maximise the Bethe evidence plus the class log prior over the
       class log-potentials ``u`` at the weakest grid coupling (nearly independent plots, where
       ``u`` carries the class frequencies), and the Laplace volume of the class prior there;
    2. *couplings by integration*: on a fixed grid of ``(beta_t, beta_o)``
       (:data:`COUPLING_STEPS` times the prior's beta), the prequential BP log-likelihood
       ``sum_t log P_BP(photo_t | photos before t)`` of the photos with uniform classes, and
       with the classes of stage 1 (plus their Bethe evidence difference and the Occam
       factor); the posterior over grid and hypothesis gives the couplings (its mode on a grid
       :data:`REFINE` times finer, or the posterior mean of ``log beta``) and the probability
       ``w`` that the classes are not uniform;
    3. the class potentials refitted at those couplings as in 1 and shrunk toward their centre by
       ``w`` (``centre + w (u - centre)``): equal potentials, or on zero-heavy photos a
       decreasing profile (``ParameterPrior.decreasing_classes``).

    BP marginals are accurate where Bethe free-energy differences are not: the Bethe
    evidence of photos grows with the coupling (by 2 nats for 12 photos at beta = 3 on a
    5 x 25 strip, against the exact one), which is why maximising it overestimates beta from
    few photos; and with free class potentials the class frequencies and the coupling of the
    linear form explain each other, which the Bayes factor of stage 2 settles. See
    ``docs/learning.md``. ``method="bethe"`` is the maximum a posteriori Bethe evidence over
    all parameters by damped Newton steps (the gradient is exact at BP fixed points: clamped
    minus free expected statistics; the Hessian a forward difference).

    Parameters
    ----------
    model : PairwiseMRF
        Gives the grid, the mask and K, and (when of the family, e.g. ``m1``) the start.
    observations : dict plot -> class or (plots, classes), optional
        Exact photos (plots inside the field), in the order taken.
    likelihoods : dict plot -> array (K,), optional
        Soft evidence ``P(seen | true class k)``, e.g. ``confusion[:, seen]`` of a noisy camera;
        they enter the prequential likelihood after ``observations``.
    method : {"predictive", "bethe"}
    prior : ParameterPrior, optional
        Default :data:`DEFAULT_PRIOR`. Keep it the same along a mission: a warm start moves
        only the start (and reuses BP state), the prior stays.
    warm_start : FitResult, MRFParameters or PairwiseMRF, optional
        Start from these parameters; a :class:`FitResult` of the same field also brings its
        BP messages and, when its photos are the first of these, the predictive grid (only the
        new photos are entered). The result is a deterministic function of the inputs and
        this warm start: replaying the same sequence of calls reproduces it bit for bit.
        :meth:`FitResult.exact_warm_start` keeps only the grid's prequential pass: the same
        estimates as a warm start from the parameters alone (with the same options), for less
        work (what a mission uses).
    pair_form : {"linear", "potts"}, optional
        Default: that of the start (linear for models outside the family).
    max_steps, step_tol
        Newton step cap (per stage) and the stopping size of a step (in ``u`` and ``log beta``).
    bp_tol, bp_max_iters
        Loopy BP tolerance and sweep cap of the global runs.
    fd_step : float
        Step of the forward differences of the Hessian.
    coupling_estimate : {"mode", "mean"}
        ``"predictive"``: the couplings' point estimate, the mode of their posterior (on the
        refined grid) or its mean in ``log beta``. The likelihood falls steeply above its peak
        and slowly below, so the mean sits below the peak (M1 at 60 photos: 1.2-1.5 for a true
        2; the mode 1.8); learning missions mapped better with the mode (``docs/learning.md``).

    Returns
    -------
    FitResult

    Raises
    ------
    InputError
        Observations of a wrong class, outside the grid or the field, malformed likelihoods,
        bad options.

    See Also
    --------
    fit : the same, returning the model.
    fit_full_map : from a complete map.
    """
    prior = DEFAULT_PRIOR if prior is None else prior
    if not isinstance(prior, ParameterPrior):
        raise InputError(f"prior must be a ParameterPrior, got {type(prior)!r}")
    if method not in ("predictive", "bethe"):
        raise InputError(f"method must be 'predictive' or 'bethe', got {method!r}")
    max_steps = _check_count("max_steps", max_steps)
    bp_max_iters = _check_count("bp_max_iters", bp_max_iters)
    if coupling_estimate not in ("mode", "mean"):
        raise InputError(f"coupling_estimate must be 'mode' or 'mean', got {coupling_estimate!r}")
    step_tol, bp_tol, fd_step = (_check_positive(n, v) for n, v in
                                 (("step_tol", step_tol), ("bp_tol", bp_tol), ("fd_step", fd_step)))
    grid, k = model.grid, model.n_classes
    obs, soft = _check_evidence(grid, k, model.mask, observations, likelihoods)
    start, previous = _start(model, warm_start, pair_form, prior)
    layout = _Layout.of(grid, k, model.mask, start.pair_form)
    shape = (4, *grid.shape, k)
    kept = previous.state if previous is not None else None

    evidence = _evidence(layout, obs, soft)

    def bethe_of(free_name: str, clamped_name: str) -> _Bethe:
        f, c = _kept(kept, free_name, shape), _kept(kept, clamped_name, shape)
        fresh = f is None or c is None
        if fresh:
            f, c = np.full(shape, 1.0 / k), np.full(shape, 1.0 / k)
        assert f is not None and c is not None
        return _Bethe(layout, _Side(_Evidence.none(layout), f, bp_tol, bp_max_iters),
                      _Side(evidence, c, bp_tol, bp_max_iters), prior, align_free=fresh)

    bethe = bethe_of("bethe_free", "bethe_clamped")
    ref = bethe_of("ref_free", "ref_clamped")
    z0 = start._z()
    u_axes = np.arange(k - 1)
    empty = np.zeros(0)
    grid_state = _GridState((), (), np.zeros((0, 2)), *(empty,) * 9)
    grid_side = _Sweeps(bp_tol, bp_max_iters)
    h_fit = _kept(kept, "bethe_hessian", (k - 1, k - 1))
    h_fit = empty if h_fit is None else h_fit
    fit_unary = _kept(kept, "fit_unary", (k,))
    fit_unary = empty if fit_unary is None else fit_unary
    if method == "bethe":
        z, _, steps, converged, _ = bethe.maximise(z0, np.arange(k + 1), max_steps, step_tol, fd_step)
        value = bethe(z)[0] - prior.log_density(z)[0]
        betas, weights, learn = np.zeros((0, 2)), np.zeros(0), 1.0
    else:
        betas = np.array([(bt, bo) for bt in np.asarray(COUPLING_STEPS) * prior.beta
                          for bo in np.asarray(COUPLING_STEPS) * prior.beta])
        # the grid's BP settings too: the kept messages are converged to them
        key = (layout.shape, k, start.pair_form, layout.inside.tobytes(), betas.tobytes(),
               max(bp_tol, GRID_TOL), bp_max_iters)
        seq = _photo_sequence(k, obs, soft)
        grid_prev = kept.grid if isinstance(kept, _FitState) and kept.grid.key == key else None
        # 1. class potentials at the weakest grid coupling, nearly independent plots (where
        # they carry the class frequencies; a strong coupling shares that work with them), and
        # the Laplace log-volume of the class prior there: the Occam factor of learning them
        weak = float(betas[0, 0])
        u_ref = _kept(kept, "ref_unary", (k,))
        z_ref = np.concatenate([z0[:k - 1] if u_ref is None else u_ref[1:], [math.log(weak)] * 2])
        z, _, steps, converged, h_u = ref.maximise(z_ref, u_axes, max_steps, step_tol, fd_step,
                                                   _kept(kept, "ref_hessian", (k - 1, k - 1)))
        u1 = np.concatenate([[0.0], z[:k - 1]])
        z_ref_fit = z[:k - 1].copy()
        if grid_prev is not None and grid_prev.u1.size and np.abs(u1 - grid_prev.u1).max() < U1_REUSE:
            u1 = np.array(grid_prev.u1)  # the grid's learned-class runs stay valid: no free reruns
        alpha = prior.class_pseudo_counts
        q = prior.unequal_classes_prob
        occam = (_class_log_prior(alpha, u1) + _log_dirichlet_norm(k, alpha) + 0.5 * (k - 1) * math.log(2 * math.pi)
                 - 0.5 * float(np.linalg.slogdet(-h_u)[1])) if alpha > 0 else 0.0
        # 2. couplings: likelihood on the grid for uniform and for learned classes
        grid_side = _Sweeps(max(bp_tol, GRID_TOL), bp_max_iters)
        loglik0, loglik1, grid_state = _predictive_grid(
            layout, u1, evidence, seq, grid_prev, key, betas, grid_side)
        n_axis = len(COUPLING_STEPS)
        log_axis = np.log(np.asarray(COUPLING_STEPS) * prior.beta)
        # the photos' log-likelihood cannot exceed the sum of their likelihoods' largest logs (0
        # for exact photos and camera confusion rows): where the Bethe excess puts the learned
        # classes' one more than a nat above, its free and clamped runs stand in different
        # phases and it says nothing at that coupling (3 classes from 13 photos: +219 nats at
        # beta 5.8, where the free field is 99.8 % middle class, against -7.4 at the best sound
        # point; the fit took it and painted the field with a class 10 % of it holds). It is
        # left out there; the uniform classes' likelihood stands in for it in the interpolation.
        ceiling = math.fsum(math.log(max(v)) for _, v in seq)
        broken = loglik1 > ceiling + 1.0
        broken &= not broken.all()  # nothing sound to fall back on: keep what there is
        loglik1 = np.where(broken, loglik0, loglik1)
        fine, lik0 = _refine(log_axis, loglik0.reshape(n_axis, n_axis))
        lik1 = _refine(log_axis, loglik1.reshape(n_axis, n_axis))[1]
        fine_betas = np.exp(np.stack(np.meshgrid(fine, fine, indexing="ij"), axis=-1).reshape(-1, 2))
        log_prior = _grid_log_prior(prior, fine_betas)
        nearest = np.rint((np.arange(fine.size)) / REFINE).astype(int)

        def on_fine(coarse: NDArray[np.bool_]) -> NDArray[np.bool_]:
            return coarse.reshape(n_axis, n_axis)[nearest[:, None], nearest[None, :]].ravel()

        every_lik1, every_prior = lik1, log_prior
        if broken.any():
            lik1 = np.where(on_fine(broken).reshape(lik1.shape), -np.inf, lik1)
        if prior.exclude_ordered:  # BP's ordered phase: see ParameterPrior
            ordered = np.asarray(_ordered_couplings(k, start.pair_form, tuple(map(tuple, betas.tolist()))))
            log_prior = np.where(on_fine(ordered), -np.inf, log_prior)

        def grid_posterior(lik1: NDArray, log_prior: NDArray) -> NDArray:
            if alpha == 0 or q == 1:  # improper class prior or no choice: always learn
                return np.stack([np.full(log_prior.shape, -np.inf), lik1.ravel() + log_prior], axis=1)
            return np.stack([lik0.ravel() + log_prior + math.log(1 - q),
                             lik1.ravel() + occam + log_prior + math.log(q)], axis=1)

        log_post = grid_posterior(lik1, log_prior)
        if not np.isfinite(log_post).any():
            # every coupling left out (e.g. 3 classes under a prior centred on beta 8, where the
            # whole grid slides into the middle class): keep what there is
            lik1, log_prior = every_lik1, every_prior
            log_post = grid_posterior(lik1, log_prior)
        top = float(log_post.max())
        fine_weights = np.exp(log_post - top)
        total = float(fine_weights.sum())
        fine_weights /= total
        value = top + math.log(total) - float(np.logaddexp.reduce(log_prior))
        learn = float(fine_weights[:, 1].sum())
        # 3. the couplings: the posterior mode (or mean) of log beta; the class potentials refitted there
        # and shrunk by the posterior odds that the classes differ from uniform
        on_couplings = fine_weights.sum(axis=1)
        if coupling_estimate == "mode":
            log_b = np.log(fine_betas[int(np.argmax(on_couplings))])
        else:
            log_b = on_couplings @ np.log(fine_betas)
        weights = _coarse_weights(on_couplings.reshape(fine.size, fine.size), n_axis)
        u_fit = _kept(kept, "fit_unary", (k,))  # the previous call's refit: a closer start
        z = np.concatenate([z[:k - 1] if u_fit is None else u_fit[1:], log_b])
        if learn > LEARN_REFIT:  # below, the shrunk potentials hardly depend on the refit
            z, _, more, converged, h_fit = bethe.maximise(z, u_axes, max_steps, step_tol, fd_step,
                                                          _kept(kept, "bethe_hessian", (k - 1, k - 1)))
            steps += more
            fit_unary = np.concatenate([[0.0], z[:k - 1]])
        centre = np.zeros(k)
        if prior.decreasing_classes and start.pair_form == "linear" and seq:
            centre = _decreasing_centre(np.sum([np.asarray(v) / sum(v) for _, v in seq], axis=0), alpha)
        z[:k - 1] = centre[1:] + learn * (z[:k - 1] - centre[1:])
    params = MRFParameters._from_z(z, start.pair_form)
    sides = (bethe.free, bethe.clamped, ref.free, ref.clamped, grid_side)
    converged = converged and all(side.converged for side in sides)
    sweeps = sum(side.sweeps for side in sides)
    ref_unary, ref_hessian = (np.concatenate([[0.0], z_ref_fit]), h_u) if method == "predictive" else (empty, empty)
    state = _FitState(grid_state, bethe.free.msgs, bethe.clamped.msgs, ref.free.msgs, ref.clamped.msgs,
                      ref_unary, ref_hessian, h_fit, fit_unary)
    for owner, start_at in ((grid_state, 2), (state, 1)):  # not astuple: it deep-copies every array
        for f in dataclasses.fields(owner)[start_at:]:
            getattr(owner, f.name).setflags(write=False)
    log.info("fit (%s): %d photos, %d Newton steps, %d BP sweeps -> beta_t %.3g beta_o %.3g", method,
             bethe.clamped.evidence.count, steps, sweeps, params.beta_t, params.beta_o)
    return FitResult(params, params.build(grid, model.mask), method, value, steps, converged, sweeps,
                     betas, weights, learn, state)


def fit(
    model: PairwiseMRF,
    observations: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    **options: Any,
) -> PairwiseMRF:
    """A new model of the parametric family fitted to ``observations`` (and ``likelihoods``).

    Keyword options go to :func:`fit_parameters`, which also returns the warm-start state.

    Examples
    --------
    >>> import fieldscout as fs
    >>> grid = fs.FieldGrid(6, 6)
    >>> truth = fs.mrf.m1(grid).sample(1, seed=1)[0]
    >>> learned = fit(fs.mrf.m1(grid, beta=1.0), {p: int(truth.flat[p]) for p in range(0, 36, 3)})
    >>> learned.name, sorted(learned.params)
    ('learned', ['beta_o', 'beta_t', 'u1', 'u2', 'u3'])
    """
    return fit_parameters(model, observations, **options).model


def bethe_log_evidence(
    model: PairwiseMRF,
    observations: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    *,
    likelihoods: Mapping[int, ArrayLike] | None = None,
    gradient: bool = False,
    bp_tol: float = 1e-9,
    bp_max_iters: int = 2000,
) -> float | tuple[float, NDArray[np.float64]]:
    """Bethe approximation of ``log P(observations | model)`` for a model of the family.

    ``log Z_Bethe`` with the evidence minus ``log Z_Bethe`` without, from loopy BP started
    uniform. With ``gradient=True`` also its gradient with respect to
    ``(u_1, .., u_{K-1}, beta_t, beta_o)``: clamped minus free expected statistics.
    """
    params = MRFParameters.from_model(model)
    obs, soft = _check_evidence(model.grid, model.n_classes, model.mask, observations, likelihoods)
    gradient = check_bool(gradient, "gradient")
    bp_tol = check_number(bp_tol, "bp_tol", minimum=0.0, include_minimum=False)
    bp_max_iters = check_integer(bp_max_iters, "bp_max_iters", minimum=1)
    layout = _Layout.of(model.grid, model.n_classes, model.mask, params.pair_form)
    theta = np.array([*params.log_unary[1:], params.beta_t, params.beta_o])
    shape = (4, *model.grid.shape, model.n_classes)
    zc, gc = _Side(_evidence(layout, obs, soft), np.full(shape, 1.0 / model.n_classes), bp_tol,
                   bp_max_iters).evaluate(layout, theta)
    zf, gf = _Side(_Evidence.none(layout), np.full(shape, 1.0 / model.n_classes), bp_tol,
                   bp_max_iters).evaluate(layout, theta)
    return (zc - zf, gc - gf) if gradient else zc - zf


def predictive_log_evidence(
    model: PairwiseMRF,
    observations: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    *,
    likelihoods: Mapping[int, ArrayLike] | None = None,
    bp_tol: float = 1e-6,
    pass_tol: float = PASS_TOL,
) -> float:
    """Prequential BP approximation of ``log P(observations | model)``.

    ``sum_t log P_BP(photo_t | photos before t)``, each term from the loopy-BP marginal of the
    photo's plot (exact photos in their mapping's order, then the soft ones). Exact for any
    order under exact inference; under BP it keeps the accuracy of the marginals.
    """
    obs, soft = _check_evidence(model.grid, model.n_classes, model.mask, observations, likelihoods)
    bp_tol = check_number(bp_tol, "bp_tol", minimum=0.0, include_minimum=False)
    pass_tol = check_number(pass_tol, "pass_tol", minimum=0.0, include_minimum=False)
    k = model.n_classes
    rows, cols = model.grid.shape
    phi = model.unary.reshape(rows, cols, k).copy()
    msgs = np.full((4, rows, cols, k), 1.0 / k)
    sendm = _kernels.send_matrices(model.psi_along, model.psi_across)

    class _Count:
        tol, max_iters, sweeps, converged = bp_tol, 1000, 0, True

    _converge(phi, msgs, sendm, _Count)
    seq = _photo_sequence(k, obs, soft)
    plot_r = np.array([p // cols for p, _ in seq], dtype=np.int64)
    plot_c = np.array([p % cols for p, _ in seq], dtype=np.int64)
    lik = np.array([v for _, v in seq], dtype=np.float64).reshape(len(seq), k)
    return float(_fitting_kernels.predictive_pass(phi, msgs, sendm, plot_r, plot_c, lik, pass_tol, 200, 0.0))


# ------------------------------------------------------------------------------ full maps
def _check_field(grid: FieldGrid, k: int, field_map: ArrayLike, mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    x = np.asarray(field_map)
    if x.shape != grid.shape:
        raise InputError(f"field must have shape {grid.shape}, got {x.shape}")
    if x.size and not np.issubdtype(x.dtype, np.integer):
        raise InputError(f"field must hold integer classes, got dtype {x.dtype}")
    inside = mask.reshape(grid.shape)
    vals = x[inside]
    if vals.min() < 0 or vals.max() >= k:
        bad = vals[(vals < 0) | (vals >= k)][0]
        raise InputError(f"field class {int(bad)} is outside 0..{k - 1}")
    return np.where(inside, x, 0).astype(np.int64)


def _pseudo_likelihood(layout: _Layout, x: NDArray[np.int64]) -> Callable[[NDArray], tuple[float, NDArray, NDArray]]:
    """Log pseudo-likelihood in natural coordinates: value, gradient, Hessian (vectorised)."""
    k, f, inside = layout.k, layout.feature, layout.inside
    rows, cols = layout.shape
    # per plot and candidate class k: sum over in-field neighbours of F(k, x_neighbour)
    a = np.zeros((rows, cols, k))
    o = np.zeros((rows, cols, k))
    a[:, 1:] += f[x[:, :-1]] * layout.along[..., None]
    a[:, :-1] += f[x[:, 1:]] * layout.along[..., None]
    o[1:] += f[x[:-1]] * layout.across[..., None]
    o[:-1] += f[x[1:]] * layout.across[..., None]
    g = np.concatenate([np.broadcast_to(np.eye(k)[1:].T, (rows, cols, k, k - 1)), a[..., None], o[..., None]],
                       axis=-1)[inside]  # (n, K, d)
    xi = x[inside]
    seen = g[np.arange(xi.size), xi]  # (n, d)
    seen_sum = seen.sum(axis=0)

    def evaluate(theta: NDArray) -> tuple[float, NDArray, NDArray]:
        logits = g @ theta  # (n, K)
        top = logits.max(axis=1, keepdims=True)
        p = np.exp(logits - top)
        z = p.sum(axis=1, keepdims=True)
        p /= z
        value = float(logits[np.arange(xi.size), xi].sum() - (top[:, 0] + np.log(z[:, 0])).sum())
        mean = np.einsum("nk,nkd->nd", p, g)
        grad = seen_sum - mean.sum(axis=0)
        hess = -(np.einsum("nk,nkd,nke->de", p, g, g) - mean.T @ mean)
        return value, grad, hess

    return evaluate


def fit_full_map(
    grid_or_model: FieldGrid | PairwiseMRF,
    field_map: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    n_classes: int | None = None,
    pair_form: PairForm = "linear",
    method: Method = "pseudo-likelihood",
    prior: ParameterPrior | None = None,
    max_steps: int = 20,
    step_tol: float = 1e-6,
) -> PairwiseMRF:
    """Fit the parametric family to a complete map (e.g. last season's survey).

    Parameters
    ----------
    grid_or_model : FieldGrid or PairwiseMRF
        The grid (a model also gives its mask and K).
    field_map : array (rows, cols) of int
        The class of every plot (plots outside the mask are ignored).
    mask : array of bool (N,) or (rows, cols), optional
        Plots inside the field; default the model's mask, else every plot.
    n_classes : int, optional
        K; default the model's, else ``max(field) + 1`` (at least 2).
    pair_form : {"linear", "potts"}
    method : {"pseudo-likelihood", "bethe"}
        Pseudo-likelihood (consistent, exact Newton, milliseconds) or the Bethe evidence of
        every plot clamped (:func:`fit_parameters`).
    prior : ParameterPrior, optional
        Default :data:`FULL_MAP_PRIOR`.

    Returns
    -------
    PairwiseMRF
    """
    prior = FULL_MAP_PRIOR if prior is None else prior
    if isinstance(grid_or_model, PairwiseMRF):
        grid = grid_or_model.grid
        k = grid_or_model.n_classes if n_classes is None else n_classes
        m = grid_or_model.mask if mask is None else check_mask(mask, grid_or_model.grid.shape)
    elif isinstance(grid_or_model, FieldGrid):
        grid = grid_or_model
        x = np.asarray(field_map)
        k = n_classes if n_classes is not None else max(2, int(x.max()) + 1 if x.size else 2)
        m = np.ones(grid.n_plots, dtype=bool) if mask is None else check_mask(mask, grid.shape)
    else:
        raise InputError(f"grid_or_model must be a FieldGrid or PairwiseMRF, got {type(grid_or_model)!r}")
    if m.shape != (grid.n_plots,):
        raise InputError(f"mask must have {grid.n_plots} entries (one per plot), got {m.shape}")
    if not m.any():
        raise InputError("mask leaves no plot inside the field")
    start = MRFParameters.default(k, prior.beta, pair_form)
    x = _check_field(grid, start.n_classes, field_map, m)
    if method == "bethe":
        base = start.build(grid, m)
        plots = np.flatnonzero(m)
        return fit_parameters(base, (plots, x.ravel()[plots]), method="bethe", prior=prior, max_steps=max_steps,
                              step_tol=max(step_tol, 1e-4)).model
    if method != "pseudo-likelihood":
        raise InputError(f"method must be 'pseudo-likelihood' or 'bethe', got {method!r}")
    layout = _Layout.of(grid, k, m, pair_form)
    pl = _pseudo_likelihood(layout, x)
    cache: dict[bytes, tuple[float, NDArray, NDArray]] = {}

    def in_z(z: NDArray) -> tuple[float, NDArray, NDArray]:
        key = z.tobytes()
        if key not in cache:
            theta = np.concatenate([z[:-2], np.exp(z[-2:])])
            value, grad, hess = pl(theta)
            beta = theta[-2:]
            # chain rule to log beta: H_zz = J H J + diag(beta * dL/dbeta) on the beta block
            jac = np.concatenate([np.ones(k - 1), beta])
            hz = hess * np.outer(jac, jac)
            hz[-2:, -2:] += np.diag(beta * grad[-2:])
            lp, gp, hp = prior.log_density(z)
            cache.clear()
            cache[key] = (value + lp, grad * jac + gp, hz + hp)
        return cache[key]

    z, _, steps, _, _ = _newton(lambda z: in_z(z)[:2], start._z(), lambda z, g: in_z(z)[2], max_steps, step_tol,
                             max_move=2.0)
    log.info("fit_full_map: pseudo-likelihood, %d Newton steps", steps)
    return MRFParameters._from_z(z, pair_form).build(grid, m)
