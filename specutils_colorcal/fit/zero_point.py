"""The velocity zero point of a wavelength solution and its error.

A solution ``λ(x) = B(x) θ`` with parameter covariance ``C`` has the velocity zero point
``c · mean(δλ / λ)``, linear in the parameter errors with the gradient
``g = (c / N) Σ_x B(x) / λ(x)``; its 1-σ error is ``sqrt(gᵀ C g)``. These few lines are
the one formula behind `ColorWavelengthSolution.rv_precision
<specutils_colorcal.solution.ColorWavelengthSolution.rv_precision>`, the calibrator's
Cramér-Rao bound, the planner's predictions and the RV error budget.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.constants import c as _c

from .._utils.validation import as_quantity
from ..exceptions import FrameError

__all__ = ["velocity_gradient", "zero_point_sigma", "gradient_sigma",
           "velocity_zero_point", "C_M_S"]

C_M_S = _c.to_value(u.m / u.s)
"""The speed of light in m/s."""


def velocity_gradient(design, wavelength, *, weights=None) -> np.ndarray:
    """Gradient ``g = (c / N) Σ_x B(x) / λ(x)`` of the velocity zero point.

    The zero point ``c · mean(δλ(x) / λ(x))`` of a solution ``λ = B θ`` is linear in the
    parameter errors δθ with this gradient (m/s per unit parameter).

    Parameters
    ----------
    design : numpy.ndarray, shape (N, p)
        Design matrix ``B`` at the N pixels.
    wavelength : numpy.ndarray, shape (N,)
        λ at the pixels (Å).
    weights : numpy.ndarray, shape (N,), optional
        Weights of the pixels in the mean (default uniform): with the velocity
        information of a star's lines per pixel (Bouchy et al. 2001), the zero point
        that star's radial velocity inherits, ``g = c Σ w B / λ / Σ w``.
    """
    design = np.asarray(design, dtype=float)
    lam = np.asarray(wavelength, dtype=float)
    return C_M_S * np.average(design / lam[:, None], axis=0, weights=weights)


def zero_point_sigma(design, wavelength, covariance) -> u.Quantity:
    """1-sigma error of the velocity zero point, ``sqrt(gᵀ C g)`` (m/s).

    The one formula behind `ColorWavelengthSolution.rv_precision
    <specutils_colorcal.solution.ColorWavelengthSolution.rv_precision>`, the
    calibrator's Cramér-Rao bound and the instrument predictions.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.fit.zero_point import zero_point_sigma
    >>> B = np.ones((10, 1))                      # a constant offset model
    >>> print(f"{zero_point_sigma(B, np.full(10, 5000.0), [[0.01]]):.1f}")
    5995.8 m / s
    """
    return gradient_sigma(velocity_gradient(design, wavelength), covariance)


def gradient_sigma(gradient, covariance) -> u.Quantity:
    """``sqrt(gᵀ C g)`` in m/s for a velocity gradient ``g`` (m/s per parameter)."""
    g = np.asarray(gradient, dtype=float)
    cov = np.asarray(covariance, dtype=float)
    return float(np.sqrt(max(g @ cov @ g, 0.0))) * (u.m / u.s)


def velocity_zero_point(wavelength, true_wavelength) -> u.Quantity:
    """c · mean((λ - λ_true)/λ_true): the velocity zero-point error of a solution.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.fit.zero_point import velocity_zero_point
    >>> print(f"{velocity_zero_point([5000.1] * u.AA, [5000.0] * u.AA):.1f}")
    5995.8 m / s
    """
    lam = as_quantity(wavelength, u.AA, "wavelength").value
    true = as_quantity(true_wavelength, u.AA, "true_wavelength").value
    if lam.shape != true.shape:
        raise FrameError(f"shapes differ: {lam.shape} and {true.shape}")
    return C_M_S * np.mean((lam - true) / true) * (u.m / u.s)
