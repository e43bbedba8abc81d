"""The fit itself: Jacobians against finite differences, the Fisher information against an
independent computation, and the per-column fit on problems with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
from astropy.modeling import models

from specutils_colorcal import SensorResponse
from specutils_colorcal.exceptions import ConvergenceError
from specutils_colorcal.fit.forward import ForwardProblem, fisher_information, fit_forward
from specutils_colorcal.fit.lm import minimise
from specutils_colorcal.fit.samples import Samples
from specutils_colorcal.fit.smooth_flux import SmoothFluxProblem, fit_smooth_flux
from specutils_colorcal.fit.terms import GroupGains, NuisanceTerm

N = 120
SENSOR = SensorResponse.builtin("kai11002-like")


def _truth():
    return models.Polynomial1D(2, c0=5000.0, c1=4.0, c2=-2e-3)


def _samples(model, *, gains=(1.0, 1.0, 1.0), flux=None, noise=None, read_var=25.0):
    """Three samples (R, G, B) per column, groups 0, 1, 2, counts in electrons."""
    x = np.arange(N, dtype=float)
    lam = model(x)
    qe, _ = SENSOR.evaluate_angstrom(lam, ["R", "G", "B"])
    a = 2e5 * (1.0 + 0.3 * np.sin(x / 9.0)) if flux is None else flux
    expected = a[None, :] * qe * np.asarray(gains)[:, None]
    counts = expected if noise is None else noise.normal(expected, np.sqrt(expected + read_var))
    index = np.arange(3)[:, None] * np.ones((1, N), dtype=int)
    return Samples(x=x, counts=counts, read_var=np.full((3, N), read_var),
                   weight=np.ones((3, N)), color_index=index, group=index.copy(), gain=1.0,
                   colors=("R", "G", "B"), n_groups=3)


class _Offset(NuisanceTerm):
    """A test nuisance acting on every hook: a shift of channel 0, a gain of channel 1
    and an additive offset (counts) on all samples."""

    name = "test"

    def __init__(self):
        super().__init__(["shift R", "log gain G", "offset"], [0.3, 0.02, 50.0])

    def bind(self, samples):
        self._shape = samples.counts.shape

    def channel_shift(self, params):
        return np.array([params[0], 0.0, 0.0]), np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0]])

    def transform(self, params, response):
        factor = np.array([1.0, np.exp(params[1]), 1.0])[:, None]

        def linear(array):
            return array * factor

        d = np.zeros((3,) + response.shape)
        d[1, 1] = response[1] * factor[1]
        return response * factor, d, linear

    def offset(self, params):
        return (np.full(self._shape, params[2]),
                np.stack([np.zeros(self._shape), np.zeros(self._shape), np.ones(self._shape)]))


def _fd(func, params, step):
    cols = []
    for i in range(params.size):
        h = np.zeros_like(params)
        h[i] = step[i]
        cols.append((func(params + h) - func(params - h)) / (2 * step[i]))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("terms", ["gains", "all hooks"])
def test_per_column_jacobian_matches_finite_differences(terms):
    """At noise-free data Kaufman's Jacobian of the projected residual is exact."""
    truth = _truth()
    if terms == "gains":
        term_list = (GroupGains(3, log_gain=np.log([1.0, 1.1, 0.9])),)
        data = _samples(truth, gains=(1.0, 1.1, 0.9))
    else:
        term = _Offset()
        term_list = (term,)
        data = _samples(truth)
        # the data made by the model itself at the term's starting values
        problem0 = ForwardProblem(data, SENSOR, truth, term_list)
        shapes = problem0.shapes(problem0.initial_parameters())
        flux = 2e5 * (1.0 + 0.3 * np.sin(data.x / 9.0))
        counts = flux[None, :] * shapes.m + shapes.offset
        data = Samples(**{**data.__dict__, "counts": counts})
    problem = ForwardProblem(data, SENSOR, truth, term_list)
    params = problem.initial_parameters()
    shapes = problem.shapes(params)
    var = problem.variance(shapes, np.full(N, 2e5))
    r, d, jn, *_ = problem.project(shapes, var)
    assert np.max(np.abs(r)) < 1e-6  # noise-free: the model fits exactly
    analytic = np.concatenate([d[..., None] * problem.B[None], np.moveaxis(jn, 0, -1)], -1)
    step = np.concatenate([np.abs(truth.parameters) * 1e-7 + 1e-9, np.full(jn.shape[0], 1e-6)])
    numeric = _fd(lambda p: problem.project(problem.shapes(p), var)[0], params, step)
    scale = np.max(np.abs(numeric), axis=(0, 1))
    assert np.max(np.abs(analytic - numeric), axis=(0, 1)) == pytest.approx(
        np.zeros(params.size), abs=1e-5 * scale.max())
    np.testing.assert_allclose(analytic, numeric, rtol=2e-4, atol=1e-6 * scale.max())


def test_smooth_flux_jacobian_matches_finite_differences():
    truth = _truth()
    data = _samples(truth, noise=np.random.default_rng(3))
    problem = SmoothFluxProblem(data, SENSOR, truth, (GroupGains(3),), knot_spacing=16.0)
    params = problem.initial_parameters()
    params[:3] += [0.4, 0.01, 1e-5]  # away from the minimum: the Jacobian is still exact
    flux, shapes = problem.expected(params)
    var = problem.variance(flux, shapes)
    r, s = problem.residuals(flux, shapes, var)
    dense, cross, banded, g_dense, g_flux, _ = problem.normal_equations(params, flux, shapes,
                                                                        r, s)

    def residual(p):
        fl, sh = problem.expected(p)
        return problem.residuals(fl, sh, var)[0]

    step = np.concatenate([[1e-4, 1e-6, 1e-9], np.full(problem.nb, 1e-6), [1e-6, 1e-6]])
    J = -_fd(residual, params, step).reshape(-1, params.size)  # dμ/dp, whitened
    p, nb = problem.p, problem.nb
    order = list(range(p)) + list(range(p + nb, params.size))
    np.testing.assert_allclose(J[:, order].T @ J[:, order], dense, rtol=1e-4)
    np.testing.assert_allclose(J[:, order].T @ J[:, p:p + nb], cross, rtol=1e-4,
                               atol=1e-6 * np.abs(cross).max())
    np.testing.assert_allclose(J[:, order].T @ r.ravel(), g_dense, rtol=1e-4,
                               atol=1e-6 * np.abs(g_dense).max())
    bb = J[:, p:p + nb].T @ J[:, p:p + nb]
    np.testing.assert_allclose(np.diag(bb), banded[3], rtol=1e-4)
    np.testing.assert_allclose(np.diag(bb, 1), banded[2, 1:], rtol=1e-4,
                               atol=1e-6 * banded[3].max())


def test_fisher_information_is_the_schur_complement_of_the_full_information():
    """Independent computation: the Gaussian information of (θ, gains, every column's
    flux) from finite differences of the expected counts, the fluxes then marginalised."""
    truth = _truth()
    gains = (1.0, 1.2, 0.8)
    data = _samples(truth, gains=gains)
    info = fisher_information(data, SENSOR, truth, fit_groups=True,
                              log_gain=np.log(gains))
    x = data.x
    flux = 2e5 * (1.0 + 0.3 * np.sin(x / 9.0))

    def expected(p):
        theta, lg, a = p[:3], np.concatenate([[0.0], p[3:5]]), p[5:]
        lam = np.polynomial.polynomial.polyval(x, theta)
        qe, _ = SENSOR.evaluate_angstrom(lam, ["R", "G", "B"])
        return (a[None, :] * qe * np.exp(lg)[:, None]).ravel()

    params = np.concatenate([truth.parameters, np.log(gains[1:]), flux])
    step = np.concatenate([[1e-4, 1e-7, 1e-10], [1e-6, 1e-6], flux * 1e-6])
    J = _fd(expected, params, step)
    w = 1.0 / (expected(params) + 25.0)
    full = J.T @ (J * w[:, None])
    k = 5
    schur = full[:k, :k] - full[:k, k:] @ np.linalg.solve(full[k:, k:], full[k:, :k])
    np.testing.assert_allclose(info, schur, rtol=1e-5)


def test_fit_forward_recovers_a_known_solution_and_gains():
    truth = _truth()
    data = _samples(truth, gains=(1.0, 1.07, 0.95))
    start = models.Polynomial1D(2, c0=5004.0, c1=3.98, c2=-1.9e-3)
    fit = fit_forward(data, SENSOR, start, fit_groups=True)
    np.testing.assert_allclose(fit.model.parameters, truth.parameters, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(np.exp(fit.log_gain), [1.0, 1.07, 0.95], rtol=1e-9)
    np.testing.assert_allclose(fit.flux, 2e5 * (1.0 + 0.3 * np.sin(data.x / 9.0)), rtol=1e-8)
    assert fit.chi2 < 1e-10 and fit.nuisance_labels == ("log gain group 1", "log gain group 2")


def test_fit_forward_errors_follow_its_covariance():
    """Pulls of the fitted parameters over noisy repeats are N(0, 1) and chi2/dof ~ 1."""
    truth = _truth()
    rng = np.random.default_rng(11)
    pulls, red = [], []
    for _ in range(60):
        fit = fit_forward(_samples(truth, noise=rng), SENSOR, truth)
        pulls.append((fit.model.parameters - truth.parameters)
                     / np.sqrt(np.diag(fit.covariance)))
        red.append(fit.reduced_chi2)
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls.mean(axis=0)) < 4 / np.sqrt(60))
    assert np.all((pulls.std(axis=0) > 0.7) & (pulls.std(axis=0) < 1.3))
    assert abs(np.mean(red) - 1.0) < 0.05


def test_smooth_flux_fit_recovers_a_known_solution():
    truth = _truth()
    data = _samples(truth, flux=2e5 * np.exp(0.003 * np.arange(N)))  # smooth: exp(linear)
    start = models.Polynomial1D(2, c0=5003.0, c1=3.99, c2=-2e-3)
    fit = fit_smooth_flux(data, SENSOR, start, knot_spacing=10.0)
    np.testing.assert_allclose(fit.model(data.x), truth(data.x), atol=1e-6)
    assert fit.flux_model == "smooth" and np.all(np.isfinite(fit.flux_sigma))


def test_non_convergence_carries_the_best_model_and_iterations():
    truth = _truth()
    data = _samples(truth, noise=np.random.default_rng(5))
    start = models.Polynomial1D(2, c0=5010.0, c1=4.0, c2=-2e-3)
    with pytest.raises(ConvergenceError, match="did not converge after 1 iterations") as info:
        fit_forward(data, SENSOR, start, max_iterations=1)
    assert info.value.iterations == 1
    assert isinstance(info.value.model, models.Polynomial1D)
    assert abs(info.value.model.c0.value - 5000.0) < abs(5010.0 - 5000.0)


def test_search_range_edge_is_refused():
    truth = _truth()
    data = _samples(truth)
    start = models.Polynomial1D(2, c0=5006.0, c1=4.0, c2=-2e-3)
    with pytest.raises(ConvergenceError, match="edge of the search range"):
        fit_forward(data, SENSOR, start, reference_wavelength=start(data.x), search_range=6.2)


def test_driver_on_a_quadratic():
    """The driver alone: a linear least-squares problem converges in a couple of steps."""

    class Quadratic:
        def __init__(self):
            self.A = np.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.1]])
            self.b = np.array([1.0, 2.0, 3.0])

        def wavelength(self, params):
            return params.copy()

        def linearise(self, params):
            problem = self

            class Lin:
                chi2 = float(np.sum((problem.A @ params - problem.b) ** 2))

                def step(self, damping):
                    jtj = problem.A.T @ problem.A
                    return -np.linalg.solve(jtj + damping * np.diag(np.diag(jtj)),
                                            problem.A.T @ (problem.A @ params - problem.b))

                def trial_chi2(self, p):
                    return float(np.sum((problem.A @ p - problem.b) ** 2))

            return Lin()

        def advance(self, lin):
            pass

    problem = Quadratic()
    result = minimise(problem, [0.0, 0.0], tolerance=1e-12)
    expected = np.linalg.lstsq(problem.A, problem.b, rcond=None)[0]
    np.testing.assert_allclose(result.params, expected, rtol=1e-10)
    assert result.iterations <= 6
