import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fieldscout as fs
from fieldscout.errors import InputError
from fieldscout.mrf import (
    MRFParameters,
    ParameterPrior,
    bethe_log_evidence,
    fit,
    fit_full_map,
    fit_parameters,
    pairwise_beliefs,
    parametric,
    predictive_log_evidence,
)
from fieldscout.mrf.fitting import COUPLING_STEPS, REFINE


def brute_force_log_evidence(model, observed=None, likelihoods=None):
    """Exact ``log P(photos)`` by enumerating every field (tiny grids only)."""
    k, n = model.n_classes, model.grid.n_plots
    xs = np.array(list(itertools.product(range(k), repeat=n)), dtype=np.int64)
    s = model.log_score(xs.reshape(-1, *model.grid.shape))
    log_z = np.logaddexp.reduce(s)
    for p, c in (observed or {}).items():
        s = np.where(xs[:, p] == c, s, -np.inf)
    for p, v in (likelihoods or {}).items():
        s = s + np.log(np.asarray(v))[xs[:, p]]
    return float(np.logaddexp.reduce(s) - log_z)


def photos(field, count, seed):
    rng = np.random.default_rng(seed)
    plots = rng.choice(field.size, size=count, replace=False)
    return dict(zip(plots.tolist(), np.asarray(field).ravel()[plots].tolist(), strict=True))


# ------------------------------------------------------------------------------- parameters
def test_parameters_round_trip_through_json_exactly():
    p = MRFParameters((0.0, -0.1234567890123, 1 / 3, np.float64(2.5e-17)), 0.1 + 0.2, np.float32(1.7), "potts")
    q = MRFParameters.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q == p
    assert all(type(v) is float for v in (*q.log_unary, q.beta_t, q.beta_o))
    model = p.build(fs.FieldGrid(3, 4))
    assert model.name == "learned-potts" and model.params["beta_t"] == p.beta_t
    assert model.params["u1"] == p.log_unary[1] and "learned-potts" in repr(model)
    assert MRFParameters.from_model(model) == p


def test_family_contains_the_paper_models():
    g = fs.FieldGrid(3, 4)
    m = parametric(g, np.zeros(4), 4.0, 1.0)
    assert np.array_equal(m.log_along, fs.mrf.m2(g).log_along)
    assert np.array_equal(m.log_across, fs.mrf.m2(g).log_across)
    assert MRFParameters.from_model(fs.mrf.m1(g)) == MRFParameters.default(4, 2.0)
    assert MRFParameters.from_model(fs.mrf.m2(g)) == MRFParameters((0.0,) * 4, 4.0, 1.0)
    shifted = MRFParameters((1.0, 2.0, 0.5), 1.0, 1.0)  # stored relative to class 0
    assert shifted.log_unary == (0.0, 1.0, -0.5)
    with pytest.raises(InputError, match="parametric family"):
        MRFParameters.from_model(fs.mrf.from_potentials(g, np.arange(16.0).reshape(4, 4)))


@pytest.mark.parametrize(
    ("make", "needle"),
    [(lambda: MRFParameters((0.0,), 1.0, 1.0), "K >= 2"),
     (lambda: MRFParameters((0.0, float("nan")), 1.0, 1.0), "finite"),
     (lambda: MRFParameters((0.0, 0.0), -1.0, 1.0), "beta_t must be positive"),
     (lambda: MRFParameters((0.0, 0.0), 1.0, 1.0, "cubic"), "pair_form"),
     (lambda: MRFParameters.from_dict({"beta_t": 1.0}), "lack"),
     (lambda: ParameterPrior(coupling_sd=0.0), "coupling_sd"),
     (lambda: ParameterPrior(unequal_classes_prob=0.0), "unequal_classes_prob")],
)
def test_bad_parameters_are_rejected(make, needle):
    with pytest.raises(InputError, match=needle):
        make()


# ------------------------------------------------------------------------------ full maps
@pytest.mark.parametrize(
    ("truth", "tol_t", "tol_o", "tol_u"),
    [(MRFParameters.default(4, 2.0), 0.15, 0.15, 0.15),
     (MRFParameters((0.0,) * 4, 4.0, 1.0), 0.15, 0.15, 0.15),
     (MRFParameters(tuple(np.log([0.5, 0.3, 0.2])), 0.7, 0.4, "potts"), 0.15, 0.3, 0.2)],
    ids=["M1", "M2", "potts-unequal"],
)
def test_full_map_recovers_the_parameters(truth, tol_t, tol_o, tol_u):
    """Pseudo-likelihood, mean over four 30 x 30 Gibbs fields. Worst errors measured over ten
    such sets of four: M1 11 % / 11 % / 0.10, M2 5 % / 11 % / 0.10, Potts 9 % / 25 % / 0.16
    (beta_t, beta_o relative; class potentials absolute)."""
    grid = fs.FieldGrid(30, 30)
    fits = [MRFParameters.from_model(fit_full_map(grid, f, n_classes=truth.n_classes, pair_form=truth.pair_form))
            for f in truth.build(grid).sample(4, seed=0)]
    assert np.mean([p.beta_t for p in fits]) == pytest.approx(truth.beta_t, rel=tol_t)
    assert np.mean([p.beta_o for p in fits]) == pytest.approx(truth.beta_o, rel=tol_o)
    assert np.abs(np.mean([p.log_unary for p in fits], axis=0) - truth.log_unary).max() < tol_u


def test_full_map_by_bethe_and_masks():
    grid = fs.FieldGrid(12, 14)
    truth = MRFParameters((0.0,) * 3, 1.0, 0.5)
    field = truth.build(grid).sample(1, seed=4)[0]
    bethe = MRFParameters.from_model(fit_full_map(grid, field, n_classes=3, method="bethe"))
    pseudo = MRFParameters.from_model(fit_full_map(grid, field, n_classes=3))
    assert bethe.beta_t == pytest.approx(pseudo.beta_t, rel=0.25)
    mask = np.ones(grid.shape, dtype=bool)
    mask[:, -4:] = False  # the right part is not field: its classes must not matter
    scrambled = field.copy()
    scrambled[:, -4:] = np.random.default_rng(0).integers(0, 3, size=(12, 4))
    a = fit_full_map(grid, field, mask, n_classes=3)
    b = fit_full_map(grid, scrambled, mask, n_classes=3)
    small = fit_full_map(fs.FieldGrid(12, 10), field[:, :-4], n_classes=3)
    assert a.params == b.params
    assert a.params == pytest.approx(small.params, rel=1e-9)


# ------------------------------------------------------------------------- the objectives
def test_bethe_gradient_matches_finite_differences():
    grid = fs.FieldGrid(5, 6)
    params = MRFParameters((0.0, 0.3, -0.2), 1.3, 0.7)
    obs = {0: 1, 7: 2, 20: 0, 29: 1}
    lik = {13: [0.7, 0.2, 0.1], 16: [0.1, 0.3, 0.6]}
    value, grad = bethe_log_evidence(params.build(grid), obs, likelihoods=lik, gradient=True)
    theta = np.array([*params.log_unary[1:], params.beta_t, params.beta_o])
    fd = []
    for j in range(theta.size):
        e = np.zeros(theta.size)
        e[j] = 1e-5

        def at(t):
            return bethe_log_evidence(MRFParameters((0.0, *t[:2]), t[2], t[3]).build(grid), obs, likelihoods=lik)

        fd.append((at(theta + e) - at(theta - e)) / 2e-5)
    assert np.allclose(grad, fd, rtol=1e-5, atol=1e-6)
    assert value < 0


@pytest.mark.parametrize("k", [2, 3])
def test_evidences_are_close_to_the_exact_one_on_a_tiny_grid(k):
    """3 x 3, against enumeration. Measured worst errors: Bethe 0.02 nats (K=2) / 0.06 (K=3)
    at beta = 2, growing with the coupling; prequential BP 0.01 / 0.02."""
    grid = fs.FieldGrid(3, 3)
    obs = {0: 1, 4: 0, 8: k - 1}
    lik = {2: np.linspace(1.0, 0.2, k)}
    for beta in (0.5, 1.0, 2.0):
        model = MRFParameters((0.0,) * k, beta, 0.6 * beta).build(grid)
        exact = brute_force_log_evidence(model, obs, lik)
        assert bethe_log_evidence(model, obs, likelihoods=lik) == pytest.approx(exact, abs=0.1)
        assert predictive_log_evidence(model, obs, likelihoods=lik) == pytest.approx(exact, abs=0.05)


def test_pairwise_beliefs_are_consistent_with_the_marginals():
    grid = fs.FieldGrid(4, 5)
    post = fs.mrf.m2(grid, n_classes=3).posterior({3: 2, 12: 0}, tol=1e-12)
    along, across = pairwise_beliefs(post)
    m = post.marginals.reshape(4, 5, 3)
    assert along.shape == (4, 4, 3, 3) and across.shape == (3, 5, 3, 3)
    assert np.allclose(along.sum(axis=(-2, -1)), 1.0)
    assert np.allclose(along.sum(axis=-1), m[:, :-1], atol=1e-9)
    assert np.allclose(along.sum(axis=-2), m[:, 1:], atol=1e-9)
    assert np.allclose(across.sum(axis=-1), m[:-1], atol=1e-9)


# ------------------------------------------------------------------------ fits from photos
@pytest.fixture(scope="module")
def small_case():
    grid = fs.FieldGrid(10, 12)
    field = MRFParameters(tuple(np.log([0.7, 0.2, 0.1])), 0.8, 0.5).build(grid).sample(1, seed=6)[0]
    return grid, field, photos(field, 40, seed=1)


def test_fit_learns_unequal_classes_and_stays_uniform_otherwise(small_case):
    grid, _, obs = small_case
    start = MRFParameters.default(3).build(grid)
    res = fit_parameters(start, obs)
    assert res.model.name == "learned" and res.method == "predictive"
    assert res.unequal_classes_weight > 0.9
    assert res.model.posterior().marginals.mean(axis=0)[0] > 0.5
    uniform = MRFParameters.default(3, 2.0).build(grid).sample(1, seed=2)[0]
    flat = fit_parameters(start, photos(uniform, 40, seed=1))
    assert flat.unequal_classes_weight < 0.5
    assert np.abs(flat.parameters.log_unary).max() < 0.2
    assert np.isclose(res.coupling_weights.sum(), 1.0) and res.coupling_grid.shape == (36, 2)


def test_the_couplings_are_the_peak_of_their_posterior_not_its_mean():
    # a coupled field from few photos: the likelihood falls steeply above its peak and slowly
    # below, so the posterior mean of log beta sits below the peak and the mode nearer the truth
    grid = fs.FieldGrid(17, 25)
    truth = MRFParameters.default(4, 2.0).build(grid)
    start = MRFParameters.default(4).build(grid)
    modes, means = [], []
    for x in truth.sample(6, seed=2026):
        obs = photos(x, 60, seed=3)
        mode, mean = (fit_parameters(start, obs, coupling_estimate=e) for e in ("mode", "mean"))
        # the same posterior, two readings of it
        np.testing.assert_array_equal(mode.coupling_weights, mean.coupling_weights)
        assert mode.log_evidence == mean.log_evidence
        # the mode is a point of the refined grid (log-spaced, REFINE per grid step)
        step = np.log(COUPLING_STEPS[1] / COUPLING_STEPS[0]) / REFINE
        on_grid = np.log(mode.coupling_grid[0, 0]) + step * np.arange((len(COUPLING_STEPS) - 1) * REFINE + 1)
        for beta in (mode.parameters.beta_t, mode.parameters.beta_o):
            assert np.abs(np.log(beta) - on_grid).min() < 1e-9
        modes.append(np.log([mode.parameters.beta_t, mode.parameters.beta_o]))
        means.append(np.log([mean.parameters.beta_t, mean.parameters.beta_o]))
    assert np.median(modes) > np.median(means)
    assert abs(np.exp(np.median(modes)) / 2.0 - 1) <= 0.25


def test_a_coupling_where_the_bethe_excess_breaks_is_left_out():
    """Three classes, 13 photos down one side of a 20 x 20 field (9 of class 0, 4 of class 1):
    at beta 5.8 the free field is 99.8 % middle class, the learned classes' Bethe excess there
    gave the photos a log-likelihood of +219 nats (impossible: it cannot be positive), and the
    fit took it and painted the field with class 1. Left out, the fit maps the photos' class."""
    grid = fs.FieldGrid(20, 20)
    start = MRFParameters.default(3).build(grid)
    obs = {0: 1, 20: 1, 40: 1, 60: 0, 80: 0, 100: 0, 120: 1, 140: 0, 160: 0, 180: 0, 200: 0, 220: 0, 240: 0}
    # the bound alone (the middle-class slide left in the grid), and with it
    for prior in (ParameterPrior(exclude_ordered=False), ParameterPrior()):
        res = fit_parameters(start, obs, prior=prior)
        assert max(res.parameters.beta_t, res.parameters.beta_o) < COUPLING_STEPS[-1]
        assert res.log_evidence < 0
        mpm = res.model.posterior(obs).marginals.argmax(axis=1)
        assert np.mean(mpm == 0) > 0.6


def test_a_grid_left_out_whole_falls_back_to_every_coupling():
    """Under a prior centred on beta 8 every point of the 3-class grid slides into the middle
    class (all ordered): the fit keeps what there is instead of failing on an empty posterior."""
    grid = fs.FieldGrid(12, 12)
    obs = {0: 1, 20: 1, 40: 0, 60: 0, 80: 2, 100: 0, 120: 1}
    res = fit_parameters(MRFParameters.default(3).build(grid), obs, prior=ParameterPrior(beta=8.0))
    assert np.all(np.isfinite(res.parameters.log_unary)) and np.isfinite(res.log_evidence)
    assert res.parameters.beta_t == pytest.approx(8.0 * COUPLING_STEPS[0])


def test_ordered_couplings_include_the_middle_class_slide():
    """Split phases (the 4-class linear form from beta 3.2, Potts from ~1) and, with an odd
    number of classes, the linear form's slide into its middle class (K = 3: 93 % of the
    field at beta 3.24, no second fixed point) are ordered; weak couplings are not."""
    from fieldscout.mrf.fitting import _ordered_couplings

    assert _ordered_couplings(4, "linear", ((1.8, 3.24), (3.24, 3.24), (5.832, 1.0))) == (False, True, True)
    assert _ordered_couplings(3, "linear", ((1.0, 1.0), (1.8, 1.8), (3.24, 3.24), (5.832, 1.0))) == (
        False, False, True, True)
    assert _ordered_couplings(3, "potts", ((0.5556, 0.5556), (1.8, 1.8))) == (False, True)


def test_likelihoods_on_any_scale_give_the_same_fit(small_case):
    """A likelihood vector is known up to its scale: times 2-10, the photos' log-likelihood rises
    by the scale's log each at every coupling, the estimate stays (and no sound coupling is taken for a
    broken one, whose bound rises with the scale)."""
    grid, _, obs = small_case
    start = MRFParameters.default(3).build(grid)
    camera = np.full((3, 3), 0.1) + 0.7 * np.eye(3)  # P(report | true class), rows: true class
    soft = {p: camera[c] for p, c in obs.items()}
    one = fit_parameters(start, likelihoods=soft)
    for scale in (2.0, 2.5, 3.0, 10.0):
        scaled = fit_parameters(start, likelihoods={p: scale * v for p, v in soft.items()})
        np.testing.assert_allclose(scaled.parameters.log_unary, one.parameters.log_unary, atol=1e-6)
        np.testing.assert_allclose((scaled.parameters.beta_t, scaled.parameters.beta_o),
                                   (one.parameters.beta_t, one.parameters.beta_o), rtol=1e-9)
        assert scaled.log_evidence == pytest.approx(one.log_evidence + len(soft) * np.log(scale), abs=1e-6)


def test_fit_is_deterministic_including_warm_starts(small_case):
    grid, _, obs = small_case
    start = MRFParameters.default(3).build(grid)
    first = dict(list(obs.items())[:30])

    def chain():
        a = fit_parameters(start, first)
        b = fit_parameters(start, obs, warm_start=a)
        return a.parameters, b.parameters, fit_parameters(start, obs, warm_start=b.parameters).parameters

    one, two = chain(), chain()
    assert one == two  # dataclass equality of Python floats: bit for bit
    assert fit(start, obs).params == fit(start, obs).params
    bethe = [fit_parameters(start, obs, method="bethe").parameters for _ in range(2)]
    assert bethe[0] == bethe[1]


@pytest.mark.parametrize("pair_form", ["linear", "potts"])
def test_fit_is_the_same_on_one_thread_and_on_several(small_case, pair_form, monkeypatch):
    from fieldscout.mrf import fitting

    grid, _, obs = small_case
    start = MRFParameters.default(3, pair_form=pair_form).build(grid)
    first = dict(list(obs.items())[:30])
    conf = np.array([[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]])
    soft = {p: conf[:, c] for p, c in list(obs.items())[30:36]}

    def chain(threads):
        # the grid points and the Hessian's columns go to this many threads (numba's setting)
        monkeypatch.setattr(fitting.numba, "get_num_threads", lambda: threads)
        a = fit_parameters(start, first)  # cold: the grid's first pass
        b = fit_parameters(start, obs, likelihoods=soft, warm_start=a.exact_warm_start())
        c = fit_parameters(start, obs, likelihoods=soft, warm_start=b)  # the whole state kept
        d = fit_parameters(start, obs, method="bethe")  # Newton with difference Hessians
        return [(r.parameters, r.log_evidence, r.sweeps, r.steps, r.converged, r.coupling_weights.tolist())
                for r in (a, b, c, d)]

    serial = chain(1)
    assert chain(3) == serial
    assert chain(2) == serial


def test_warm_start_reuses_the_grid_and_agrees_with_a_cold_fit(small_case):
    grid, _, obs = small_case
    start = MRFParameters.default(3).build(grid)
    items = list(obs.items())
    warm = fit_parameters(start, dict(items[:35]))
    warm = fit_parameters(start, obs, warm_start=warm)
    cold = fit_parameters(start, obs)
    assert warm.sweeps < cold.sweeps
    assert warm.parameters.beta_t == pytest.approx(cold.parameters.beta_t, rel=0.05)
    assert np.allclose(warm.parameters.log_unary, cold.parameters.log_unary, atol=0.05)
    shuffled = fit_parameters(start, dict(items[::-1]), warm_start=warm)  # not an extension: cold grid
    assert shuffled.parameters.beta_t == pytest.approx(cold.parameters.beta_t, rel=0.2)


@pytest.mark.parametrize(("noisy", "pair_form"), [(False, "linear"), (True, "linear"), (False, "potts")])
def test_exact_warm_start_gives_the_same_bits_as_a_parameters_warm_start(small_case, noisy, pair_form):
    """A mission's chain of fits (8, 10, 13, ... photos): continuing the prequential pass changes
    the cost only, not one bit of the estimates."""
    grid, _, obs = small_case
    start = MRFParameters.default(3, pair_form=pair_form).build(grid)
    confusion = np.array([[0.8, 0.2, 0.0], [0.1, 0.8, 0.1], [0.0, 0.2, 0.8]])
    rng = np.random.default_rng(3)
    items = list(obs.items())
    soft = {p: confusion[:, rng.choice(3, p=confusion[c])] for p, c in items}

    def chain(exact: bool) -> tuple[list, int]:
        out, last, sweeps = [], None, 0
        for n in (8, 10, 13, 17, 22, 28, 35, 40):
            photos_now = dict(items[:n])
            evidence = {"likelihoods": {p: soft[p] for p in photos_now}} if noisy else {"observations": photos_now}
            warm = start if last is None else (last.exact_warm_start() if exact else last.parameters)
            last = fit_parameters(start, **evidence, warm_start=warm)
            out.append((last.parameters, last.log_evidence, last.unequal_classes_weight))
            sweeps += last.sweeps
        return out, sweeps

    plain, plain_sweeps = chain(False)
    exact, exact_sweeps = chain(True)
    assert exact == plain  # Python floats: bit for bit
    assert len({p for p, _, _ in plain}) > 1  # the chain did move
    assert exact_sweeps < plain_sweeps  # and the grid's free runs were not redone


def test_noisy_camera_likelihoods_are_accepted(small_case):
    grid, _, obs = small_case
    confusion = np.array([[0.8, 0.2, 0.0], [0.1, 0.8, 0.1], [0.0, 0.2, 0.8]])
    rng = np.random.default_rng(0)
    lik = {p: confusion[:, rng.choice(3, p=confusion[c])] for p, c in obs.items()}
    res = fit_parameters(MRFParameters.default(3).build(grid), likelihoods=lik)
    assert res.model.posterior(likelihoods=lik).marginals.shape == (grid.n_plots, 3)
    assert res.unequal_classes_weight > 0.5
    both = fit_parameters(MRFParameters.default(3).build(grid), dict(list(obs.items())[:5]), likelihoods=lik)
    assert np.isfinite(both.log_evidence)


def test_the_mask_is_respected():
    grid, small = fs.FieldGrid(6, 9), fs.FieldGrid(6, 7)
    mask = np.ones(grid.shape, dtype=bool)
    mask[:, 7:] = False
    field = MRFParameters.default(3, 1.0).build(small).sample(1, seed=9)[0]
    obs_small = photos(field, 15, seed=3)
    obs_big = {grid.index(*small.rowcol(p)): c for p, c in obs_small.items()}
    a = fit_parameters(MRFParameters.default(3).build(grid, mask.ravel()), obs_big, bp_tol=1e-9)
    b = fit_parameters(MRFParameters.default(3).build(small), obs_small, bp_tol=1e-9)
    assert a.model.is_masked
    assert a.parameters.beta_t == pytest.approx(b.parameters.beta_t, rel=1e-3)
    assert np.allclose(a.parameters.log_unary, b.parameters.log_unary, atol=1e-3)
    with pytest.raises(InputError, match="outside the field"):
        fit(a.model, {grid.index(0, 8): 1})


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"observations": {0: 3}}, "class 3 at plot 0 is outside 0..2"),
     ({"observations": {99: 0}}, "outside the 4 x 5 grid"),
     ({"observations": ([0, 1], [1])}, "differ in length"),
     ({"likelihoods": {2: [0.5, 0.5]}}, "must be 3 non-negative numbers"),
     ({"likelihoods": {2: [0.5, -0.1, 0.6]}}, "non-negative"),
     ({"observations": {4: 1}}, "outside the field"),
     ({"method": "grid"}, "method"),
     ({"coupling_estimate": "median"}, "coupling_estimate"),
     ({"max_steps": 0}, "max_steps"),
     ({"warm_start": "last"}, "warm_start"),
     ({"warm_start": MRFParameters.default(4)}, "4 classes")],
)
def test_bad_input_raises_input_error(kwargs, needle):
    grid = fs.FieldGrid(4, 5)
    mask = np.ones(20, dtype=bool)
    mask[4] = False
    model = MRFParameters.default(3).build(grid, mask)
    with pytest.raises(InputError, match=needle) as info:
        fit_parameters(model, **kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("field", "needle"),
    [(np.zeros((3, 3), dtype=int), "shape"),
     (np.full((4, 5), 3), "class 3 is outside 0..2"),
     (np.zeros((4, 5)), "integer")],
)
def test_bad_full_maps_raise_input_error(field, needle):
    with pytest.raises(InputError, match=needle):
        fit_full_map(fs.FieldGrid(4, 5), field, n_classes=3)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 30), min_size=2, max_size=6).filter(lambda c: sum(c) > 0))
def test_the_decreasing_rate_matches_the_counts_mean_class(counts):
    from fieldscout.mrf.fitting import _decreasing_rate

    c = np.asarray(counts, dtype=float)
    classes = np.arange(c.size)
    lam = _decreasing_rate(c)
    assert lam >= 0
    target = c @ classes / c.sum()
    if target >= (c.size - 1) / 2:
        assert lam == 0
    else:
        p = np.exp(-lam * classes)
        assert p @ classes / p.sum() == pytest.approx(target, abs=1e-9)


def test_the_class_potentials_shrink_toward_a_decreasing_profile_only_on_zero_heavy_photos():
    from fieldscout.mrf.fitting import _decreasing_centre

    for counts in ([1, 4, 4, 1], [4, 3, 3], [3, 4, 2, 1], [0, 0, 0, 0]):  # middle-heavy, even, not zero-led
        assert not _decreasing_centre(np.asarray(counts, dtype=float), 2.0).any(), counts
    for counts in ([8, 2, 0], [4, 4, 2, 0], [12, 3, 1, 0, 0]):
        centre = _decreasing_centre(np.asarray(counts, dtype=float), 2.0)
        assert centre[0] == 0 and np.all(np.diff(centre) < 0), (counts, centre)


def test_a_zero_heavy_strip_is_not_painted_with_the_middle_class():
    """Stop 24: 8 photos of class 0 along one row and 2 of class 1 in another. Shrunk toward equal
    potentials at the strong along-row coupling those photos suggest, the linear form's free field
    was 64 % class 1 and the map painted class 1 on 80 of 96 plots."""
    grid = fs.FieldGrid(12, 8)
    start = fs.mrf.m1(grid, n_classes=3)
    photos = {11 * 8 + c: 0 for c in range(8)} | {9 * 8: 1, 9 * 8 + 1: 1}
    painted = {}
    for decreasing in (True, False):
        res = fit_parameters(start, photos, prior=ParameterPrior(decreasing_classes=decreasing))
        painted[decreasing] = np.bincount(res.model.posterior(photos).map(), minlength=3)
    assert painted[True][0] >= 0.9 * grid.n_plots
    assert painted[False][1] > painted[False][0]  # what the equal-potential centre did


def test_a_warm_start_from_another_field_is_refused():
    small = fs.mrf.m1(fs.FieldGrid(5, 5))
    model = fs.mrf.m1(fs.FieldGrid(8, 10))
    truth = model.sample(1, seed=2)[0].ravel()
    other = fs.mrf.fit_parameters(small, {p: int(small.sample(1, seed=1)[0].ravel()[p]) for p in range(0, 25, 3)})
    photos = {p: int(truth[p]) for p in range(0, 80, 4)}
    with pytest.raises(InputError, match="the fit of another field"):
        fs.mrf.fit_parameters(model, photos, warm_start=other)
    fs.mrf.fit_parameters(model, photos, warm_start=other.parameters)  # its values are a fine start


@pytest.mark.parametrize("noisy", [False, True])
def test_the_averaged_posterior_is_the_weighted_mean_over_the_coupling_grid(small_case, noisy):
    """Each kept grid coupling's own BP beliefs, weighted by its posterior weight (renormalised
    over the kept points): recomputed here point by point, independently of the method."""
    grid, _, obs = small_case
    start = MRFParameters.default(3).build(grid)
    if noisy:
        lik = {p: np.where(np.arange(3) == c, 0.8, 0.1) for p, c in obs.items()}
        res = fit_parameters(start, likelihoods=lik)
        post = res.model.posterior(likelihoods=lik)
    else:
        res = fit_parameters(start, obs)
        post = res.model.posterior(obs)
    averaged = res.averaged_posterior(post)
    w = res.coupling_weights
    kept = w >= 1e-3
    assert 1 < kept.sum() <= w.size
    u, form = res.parameters.log_unary, res.parameters.pair_form
    want = sum(wi * MRFParameters(u, bt, bo, form).build(grid).posterior(post.observed, likelihoods=post.likelihoods)
               .marginals for (bt, bo), wi in zip(res.coupling_grid[kept], w[kept], strict=True)) / w[kept].sum()
    np.testing.assert_allclose(averaged.marginals, want, atol=1e-6)
    np.testing.assert_allclose(averaged.marginals.sum(axis=1), 1.0)
    assert averaged.observed == post.observed and averaged.model is post.model
    assert not averaged.marginals.flags.writeable and averaged.converged
    if not noisy:  # a photographed plot stays certain
        assert np.all(averaged.marginals[list(obs)].max(axis=1) == pytest.approx(1.0))
    assert not np.array_equal(averaged.marginals, post.marginals)
    one = res.averaged_posterior(post, min_weight=float(w.max()))  # the heaviest point alone
    top = np.unravel_index(np.argmax(w), w.shape)[0]
    np.testing.assert_allclose(one.marginals, MRFParameters(u, *res.coupling_grid[top], form).build(grid)
                               .posterior(post.observed, likelihoods=post.likelihoods).marginals, atol=1e-6)


def test_a_bethe_fit_has_no_grid_to_average_over(small_case):
    grid, _, obs = small_case
    res = fit_parameters(MRFParameters.default(3).build(grid), obs, method="bethe")
    post = res.model.posterior(obs)
    assert res.averaged_posterior(post) is post
