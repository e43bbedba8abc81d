"""The families of λ(x) models, linear in their parameters: one table for all of them.

The fit and the covariance propagation need ``λ(x) = B(x) θ`` with a design matrix
``B``. Supported astropy models: `~astropy.modeling.polynomial.Chebyshev1D`,
`~astropy.modeling.polynomial.Legendre1D`, `~astropy.modeling.polynomial.Polynomial1D`
(all with their ``domain``/``window`` mapping honoured) and
`~astropy.modeling.spline.Spline1D` (a cubic B-spline; its free parameters are the
first ``len(t) - degree - 1`` coefficients). astropy's own ``fit_deriv`` of the
polynomial models ignores ``domain``, which is why the matrices are built here; the
polynomial families' Vandermonde matrix, derivative and power-series conversion come
from one table (`_FAMILIES`), numpy's ``numpy.polynomial`` functions.

The accepted forms of a *reference* solution (two wavelengths, an astropy model, an
earlier solution) are turned into a model by `reference_model`, the one normaliser
every calibration path uses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Literal

import astropy.units as u
import numpy as np
from astropy.modeling import Model, models
from astropy.modeling.spline import Spline1D
from numpy.polynomial import Polynomial, chebyshev, legendre, polynomial

from .._utils.validation import as_quantity

__all__ = ["KINDS", "ModelKind", "initial_model", "design_matrix", "free_parameters",
           "with_parameters", "derivative_model", "power_series", "polynomial_family",
           "reference_model", "model_wavelengths", "project_onto"]

ModelKind = Literal["chebyshev", "legendre", "polynomial", "spline"]
KINDS: tuple[str, ...] = ("chebyshev", "legendre", "polynomial", "spline")


@dataclasses.dataclass(frozen=True)
class _Family:
    """numpy.polynomial functions of one polynomial family."""

    vander: Callable
    to_power: Callable
    derivative: Callable


_FAMILIES = {
    models.Chebyshev1D: _Family(chebyshev.chebvander, chebyshev.cheb2poly, chebyshev.chebder),
    models.Legendre1D: _Family(legendre.legvander, legendre.leg2poly, legendre.legder),
    models.Polynomial1D: _Family(polynomial.polyvander, np.asarray, polynomial.polyder),
}
_CLASS_OF_KIND = {"chebyshev": models.Chebyshev1D, "legendre": models.Legendre1D,
                  "polynomial": models.Polynomial1D}


def polynomial_family(model: Model) -> type | None:
    """The polynomial class of ``model`` (exact type), or None (a spline, or unsupported)."""
    for cls in _FAMILIES:
        if type(model) is cls:
            return cls
    return None


def _window_scale(model: Model) -> tuple[float, float, float]:
    """``(d0, w0, s)``: ``t = w0 + (x - d0) * s`` maps pixels to the window."""
    (d0, d1), (w0, w1) = model.domain, model.window
    return float(d0), float(w0), float((w1 - w0) / (d1 - d0))


def _mapped(model, x):
    d0, w0, s = _window_scale(model)
    return w0 + (np.asarray(x, dtype=float) - d0) * s


def initial_model(kind: ModelKind, degree: int, domain: tuple[float, float], *,
                  n_knots: int | None = None) -> Model:
    """A zero-valued model of ``kind`` over the pixel ``domain``.

    For ``kind="spline"``, ``degree`` is the spline degree (3) and ``n_knots`` the
    number of interior knots (spread uniformly).

    Examples
    --------
    >>> from specutils_colorcal.fit.models import initial_model
    >>> initial_model("chebyshev", 2, (0, 99)).domain
    (0.0, 99.0)
    """
    if kind not in KINDS:
        raise ValueError(f"model kind {kind!r} is not one of {KINDS}")
    lo, hi = float(domain[0]), float(domain[1])
    if kind == "spline":
        n_interior = 8 if n_knots is None else int(n_knots)
        if n_interior < 1:
            raise ValueError(f"a spline needs at least one interior knot, got {n_interior}")
        knots = np.linspace(lo, hi, n_interior + 2)[1:-1]
        return Spline1D(knots=knots, degree=degree, bounds=[lo, hi])
    return _CLASS_OF_KIND[kind](degree, domain=(lo, hi), window=(-1.0, 1.0))


def _spline_free(model) -> int:
    return len(model.t) - model.degree - 1


def design_matrix(model: Model, x) -> np.ndarray:
    """``B`` with ``model(x) == B @ free_parameters(model)``, shape (len(x), p).

    Examples
    --------
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.fit.models import design_matrix
    >>> design_matrix(models.Polynomial1D(2), [0.0, 2.0])
    array([[1., 0., 0.],
           [1., 2., 4.]])
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if isinstance(model, Spline1D):
        from scipy.interpolate import BSpline

        lo, hi = model.t[0], model.t[-1]
        mat = BSpline.design_matrix(np.clip(x, lo, hi), model.t, model.degree,
                                    extrapolate=False)
        return np.asarray(mat.todense())
    cls = polynomial_family(model)
    if cls is None:
        raise TypeError(f"unsupported wavelength model {type(model).__name__}; "
                        "use Chebyshev1D, Legendre1D, Polynomial1D or Spline1D")
    return _FAMILIES[cls].vander(_mapped(model, x), model.degree)


def free_parameters(model: Model) -> np.ndarray:
    """The parameters the fit varies, as a vector."""
    if isinstance(model, Spline1D):
        return np.array(model.c[: _spline_free(model)], dtype=float)
    return np.array(model.parameters, dtype=float)


def with_parameters(model: Model, theta) -> Model:
    """A copy of ``model`` with its free parameters set to ``theta``."""
    new = model.copy()
    theta = np.asarray(theta, dtype=float)
    if isinstance(new, Spline1D):
        coeffs = np.zeros(len(new.t))
        coeffs[: _spline_free(new)] = theta
        new.c = coeffs
    else:
        new.parameters = theta
    return new


def derivative_model(model: Model) -> Model:
    """An astropy model of dλ/dx for a supported wavelength model.

    Examples
    --------
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.fit.models import derivative_model
    >>> float(derivative_model(models.Polynomial1D(2, c0=1.0, c1=2.0, c2=3.0))(1.0))
    8.0
    """
    if isinstance(model, Spline1D):
        return model.derivative()
    cls = polynomial_family(model)
    if cls is None:
        raise TypeError(f"unsupported wavelength model {type(model).__name__}")
    _, _, s = _window_scale(model)
    coeffs = _FAMILIES[cls].derivative(np.asarray(model.parameters, dtype=float)) * s
    degree = max(model.degree - 1, 0)
    coeffs = np.resize(coeffs, degree + 1) if coeffs.size else np.zeros(1)
    return cls(degree, domain=tuple(model.domain), window=tuple(model.window),
               **{f"c{i}": float(c) for i, c in enumerate(coeffs)})


def power_series(model: Model, x_ref: float) -> np.ndarray:
    """Exact power-series coefficients of a polynomial-family model in ``u = x - x_ref``.

    Examples
    --------
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.fit.models import power_series
    >>> m = models.Chebyshev1D(1, c0=5000.0, c1=100.0, domain=(0, 100))
    >>> power_series(m, 50.0).tolist()
    [5000.0, 2.0]
    """
    cls = polynomial_family(model)
    if cls is None:
        raise TypeError(f"{type(model).__name__} is not a polynomial model")
    d0, w0, s = _window_scale(model)
    p_t = np.asarray(_FAMILIES[cls].to_power(np.asarray(model.parameters, dtype=float)),
                     dtype=float)
    t_ref = w0 + (x_ref - d0) * s
    return Polynomial(p_t)(Polynomial([t_ref, s])).coef


def model_wavelengths(model: Model, x) -> np.ndarray:
    """``model(x)`` as floats in Å (a model returning a Quantity is converted)."""
    values = model(x)
    if isinstance(values, u.Quantity):
        values = values.to_value(u.AA, equivalencies=u.spectral())
    return np.asarray(values, dtype=float)


def reference_model(reference, n_pixels: int) -> Model:
    """An astropy model pixel -> Å (floats) from the accepted reference forms.

    Parameters
    ----------
    reference : `~astropy.units.Quantity` pair, (tuple/list of two), astropy model, or \
an object with a ``model`` attribute (an earlier `~specutils_colorcal.ColorWavelengthSolution`)
        Wavelengths at the first and last pixel, a model pixel -> Å, or a solution.
    n_pixels : int
        Pixels along the dispersion (for the two-wavelength form).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.fit.models import reference_model
    >>> reference_model([4700, 7000] * u.AA, 3)(1.0)
    5850.0
    """
    if hasattr(reference, "model") and isinstance(getattr(reference, "model"), Model):
        return reference.model
    if isinstance(reference, Model):
        return reference
    if isinstance(reference, u.Quantity) and reference.shape == (2,):
        lo, hi = as_quantity(reference, u.AA, "reference").value
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi <= 0:
            raise ValueError(f"reference wavelengths must be finite and positive, got "
                             f"{lo:g}, {hi:g} Angstrom")
        if lo == hi:
            raise ValueError(f"reference wavelengths at the first and last pixel are equal "
                             f"({lo:g} Angstrom); give two different values")
        return models.Polynomial1D(1, c0=lo, c1=(hi - lo) / (n_pixels - 1))
    if isinstance(reference, (tuple, list)) and len(reference) == 2:
        return reference_model(u.Quantity(list(reference)), n_pixels)
    raise TypeError(
        "reference must be a pair of wavelengths (Quantity) at the first and last pixel, "
        f"an astropy model (pixel -> Angstrom) or a ColorWavelengthSolution; got {reference!r}"
    )


def project_onto(model0: Model, x, wavelength) -> Model:
    """``model0``'s family with the parameters that best fit ``wavelength`` at ``x``."""
    B = design_matrix(model0, x)
    theta, *_ = np.linalg.lstsq(B, np.asarray(wavelength, dtype=float), rcond=None)
    return with_parameters(model0, theta)
