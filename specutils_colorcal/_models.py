"""Wavelength-solution models that are linear in their parameters (private).

The fit and the covariance propagation need ``λ(x) = B(x) θ`` with a design matrix
``B``. Supported astropy models: `~astropy.modeling.polynomial.Chebyshev1D`,
`~astropy.modeling.polynomial.Legendre1D`, `~astropy.modeling.polynomial.Polynomial1D`
(all with their ``domain``/``window`` mapping honoured) and
`~astropy.modeling.spline.Spline1D` (a cubic B-spline; its free parameters are the
first ``len(t) - degree - 1`` coefficients). astropy's own ``fit_deriv`` of the
polynomial models ignores ``domain``, which is why the matrices are built here.
"""

from __future__ import annotations

import numpy as np
from astropy.modeling import models
from astropy.modeling.spline import Spline1D
from numpy.polynomial import chebyshev, legendre, polynomial
from scipy.interpolate import BSpline

__all__ = ["initial_model", "design_matrix", "free_parameters", "with_parameters"]

_VANDER = {
    models.Chebyshev1D: chebyshev.chebvander,
    models.Legendre1D: legendre.legvander,
    models.Polynomial1D: polynomial.polyvander,
}
KINDS = ("chebyshev", "legendre", "polynomial", "spline")


def _mapped(model, x):
    (d0, d1), (w0, w1) = model.domain, model.window
    return w0 + (np.asarray(x, dtype=float) - d0) * (w1 - w0) / (d1 - d0)


def initial_model(kind: str, degree: int, domain: tuple[float, float], *,
                  n_knots: int | None = None):
    """A zero-valued model of ``kind`` over the pixel ``domain``.

    For ``kind="spline"``, ``degree`` is the spline degree (3) and ``n_knots`` the
    number of interior knots (spread uniformly).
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
    cls = {"chebyshev": models.Chebyshev1D, "legendre": models.Legendre1D,
           "polynomial": models.Polynomial1D}[kind]
    return cls(degree, domain=(lo, hi), window=(-1.0, 1.0))


def _spline_free(model) -> int:
    return len(model.t) - model.degree - 1


def design_matrix(model, x) -> np.ndarray:
    """``B`` with ``model(x) == B @ free_parameters(model)``, shape (len(x), p)."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if isinstance(model, Spline1D):
        lo, hi = model.t[0], model.t[-1]
        xc = np.clip(x, lo, hi)
        mat = BSpline.design_matrix(xc, model.t, model.degree, extrapolate=False)
        return np.asarray(mat.todense())
    for cls, vander in _VANDER.items():
        if type(model) is cls:
            return vander(_mapped(model, x), model.degree)
    raise TypeError(f"unsupported wavelength model {type(model).__name__}; "
                    "use Chebyshev1D, Legendre1D, Polynomial1D or Spline1D")


def free_parameters(model) -> np.ndarray:
    """The parameters the fit varies, as a vector."""
    if isinstance(model, Spline1D):
        return np.array(model.c[: _spline_free(model)], dtype=float)
    return np.array(model.parameters, dtype=float)


def with_parameters(model, theta):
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
