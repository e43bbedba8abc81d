"""The covariance of a fit whose sensor file does not match the sensor (the sandwich form):
its Hessian against the chi-square's own curvature, and its coverage of the scatter."""

from __future__ import annotations

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import SensorResponse
from specutils_colorcal.fit.forward import ForwardProblem, fit_forward
from specutils_colorcal.fit.misfit import misfit_covariance

from test_fit import N, SENSOR, _samples, _truth

X = np.arange(N, dtype=float)
#: d(mean λ over the columns)/d(parameters) of the quadratic truth model.
MEAN = np.vander(X, 3, increasing=True).mean(axis=0)


def _shifted(shift_aa: float) -> SensorResponse:
    """The sensor with its red curve moved by ``shift_aa`` (a file that does not match)."""
    lam = SENSOR.wavelength
    curves = {c: SENSOR.qe_table(c).copy() for c in SENSOR.colors}
    curves["R"] = np.nan_to_num(SENSOR.qe(lam - shift_aa * u.AA, "R"), nan=0.0)
    return SensorResponse(lam, curves, name=f"R moved {shift_aa} A")


def _fit(sensor, data):
    return fit_forward(data, sensor, _truth(), search_range=500.0, max_iterations=200)


def _solution_problem(sensor, data):
    """The problem at its solution, with the weights frozen there."""
    result = _fit(sensor, data)
    problem = ForwardProblem(data, sensor, _truth())
    params = np.concatenate([result.model.parameters, result.nuisance])
    shapes = problem.shapes(params)
    var = problem.variance(shapes, result.flux)
    r, d, jn = problem.project(shapes, var)[:3]
    jtj = problem.normal_equations(params, r, d, jn)[0]
    return result, problem, params, var, jtj


def test_hessian_is_the_curvature_of_the_chi_square():
    """The sandwich built from differences of the gradient equals the one built from the
    chi-square's own second differences (a wrong gradient or sign fails this)."""
    data = _samples(_truth())
    _, problem, params, var, jtj = _solution_problem(_shifted(60.0), data)
    sigma = np.sqrt(np.diag(np.linalg.inv(jtj)))
    n = params.size
    hessian = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            hi, hj = np.eye(n)[i] * 0.2 * sigma[i], np.eye(n)[j] * 0.2 * sigma[j]
            hessian[i, j] = 0.5 * (problem.chi2(params + hi + hj, var)
                                   - problem.chi2(params + hi - hj, var)
                                   - problem.chi2(params - hi + hj, var)
                                   + problem.chi2(params - hi - hj, var)) / (
                                       4 * 0.04 * sigma[i] * sigma[j])
    expected = np.linalg.inv(hessian) @ jtj @ np.linalg.inv(hessian)
    got = misfit_covariance(lambda q: problem.gradient(q, var), params, jtj)
    np.testing.assert_allclose(got, expected, rtol=1e-3)
    # and the misfit's curvature is not negligible here: F⁻¹ alone differs by > 10 %
    ratio = np.sqrt((MEAN @ got @ MEAN) / (MEAN @ np.linalg.inv(jtj) @ MEAN))
    assert ratio > 1.1


def test_matching_model_keeps_the_information_covariance():
    """A fit of data the model describes: no sandwich (reduced chi-square below its
    limit), and the sandwich would equal F⁻¹ to within a few per cent anyway."""
    data = _samples(_truth(), noise=np.random.default_rng(3))
    result, problem, params, var, jtj = _solution_problem(SENSOR, data)
    assert result.reduced_chi2 < 1.3
    np.testing.assert_allclose(result.covariance, np.linalg.inv(jtj)[:3, :3], rtol=1e-9)
    sandwich = misfit_covariance(lambda q: problem.gradient(q, var), params, jtj)
    np.testing.assert_allclose(np.diag(sandwich), np.diag(np.linalg.inv(jtj)), rtol=0.05)


@pytest.mark.parametrize("seed", [11])
def test_misfit_covariance_covers_the_scatter(seed):
    """400 noisy frames fitted with a sensor file whose red curve is 12 nm off: the
    reported σ of the mean wavelength covers its scatter. Measured with 2000 frames: the
    scatter is 0.96 of the sandwich σ and 1.09 of F⁻¹'s (the deterministic size of the
    correction is tested above; this is the coverage check, within the 3.5 % Monte Carlo
    error of 400 frames)."""
    wrong = _shifted(120.0)
    rng = np.random.default_rng(seed)
    means, sigmas = [], []
    for _ in range(400):
        result = _fit(wrong, _samples(_truth(), noise=rng))
        means.append(np.mean(result.model(X)))
        sigmas.append(np.sqrt(MEAN @ result.covariance @ MEAN))
    ratio = np.std(means, ddof=1) / np.mean(sigmas)
    assert result.reduced_chi2 > 5  # the sandwich is in use
    assert 0.85 <= ratio <= 1.1
