"""Design matrices of the linear wavelength models, against astropy's own evaluation
and against the polynomial definitions written out by hand."""

import numpy as np
import pytest
from astropy.modeling import models
from astropy.modeling.spline import Spline1D
from numpy.testing import assert_allclose

from specutils_colorcal.fit.models import (
    KINDS,
    design_matrix,
    free_parameters,
    initial_model,
    with_parameters,
)

DOMAIN = (0.0, 4007.0)


@pytest.mark.parametrize("kind", ["chebyshev", "legendre", "polynomial"])
def test_polynomial_design_matrix_reproduces_the_model(kind, rng):
    model = initial_model(kind, 4, DOMAIN)
    assert np.all(free_parameters(model) == 0)
    theta = rng.normal(size=5) * np.array([5850.0, 1150.0, 1.0, 0.5, 0.1])
    fitted = with_parameters(model, theta)
    assert np.all(free_parameters(model) == 0)          # the original is untouched
    assert_allclose(free_parameters(fitted), theta)
    x = np.linspace(-10.0, 4017.0, 333)
    mat = design_matrix(fitted, x)
    assert mat.shape == (x.size, 5)
    assert_allclose(mat @ theta, fitted(x), rtol=1e-12, atol=1e-9)


def test_chebyshev_and_legendre_columns_by_hand():
    x = np.linspace(0.0, 4007.0, 101)
    t = 2 * x / 4007.0 - 1                                 # domain -> window (-1, 1)
    cheb = design_matrix(initial_model("chebyshev", 3, DOMAIN), x)
    assert_allclose(cheb, np.column_stack([np.ones_like(t), t, 2 * t**2 - 1,
                                           4 * t**3 - 3 * t]), atol=1e-12)
    leg = design_matrix(initial_model("legendre", 2, DOMAIN), x)
    assert_allclose(leg, np.column_stack([np.ones_like(t), t, 1.5 * t**2 - 0.5]), atol=1e-12)
    # Polynomial1D with a domain: powers of the mapped coordinate, not of x.
    poly = design_matrix(initial_model("polynomial", 2, DOMAIN), x)
    assert_allclose(poly, np.column_stack([np.ones_like(t), t, t**2]), atol=1e-12)


def test_astropy_default_domain_is_honoured():
    model = models.Chebyshev1D(2, c0=1.0, c1=2.0, c2=3.0, domain=(100.0, 300.0))
    x = np.array([100.0, 150.0, 300.0])
    assert_allclose(design_matrix(model, x) @ model.parameters, model(x), rtol=1e-12)


def test_spline_design_matrix(rng):
    model = initial_model("spline", 3, DOMAIN, n_knots=6)
    assert isinstance(model, Spline1D)
    n_free = len(model.t) - 4
    assert free_parameters(model).size == n_free
    theta = 5000.0 + rng.normal(size=n_free)
    fitted = with_parameters(model, theta)
    assert_allclose(free_parameters(fitted), theta)
    x = np.linspace(0.0, 4007.0, 257)
    mat = design_matrix(fitted, x)
    assert mat.shape == (x.size, n_free)
    assert_allclose(mat.sum(axis=1), 1.0, rtol=1e-12)      # B-splines partition unity
    assert_allclose(mat @ theta, fitted(x), rtol=1e-12)
    # Interior knots spread uniformly.
    interior = np.unique(model.t[(model.t > 0) & (model.t < 4007)])
    assert_allclose(interior, np.linspace(0, 4007, 8)[1:-1], rtol=1e-12)


def test_rejections():
    assert set(KINDS) == {"chebyshev", "legendre", "polynomial", "spline"}
    with pytest.raises(ValueError, match="'fourier'"):
        initial_model("fourier", 3, DOMAIN)
    with pytest.raises(ValueError, match="at least one interior knot"):
        initial_model("spline", 3, DOMAIN, n_knots=0)
    with pytest.raises(TypeError, match="Gaussian1D"):
        design_matrix(models.Gaussian1D(), [1.0, 2.0])
