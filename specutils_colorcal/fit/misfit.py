"""The covariance of a fit whose model does not describe its data (the sandwich form).

When the model matches the data, the scatter of the least-squares estimate about its
expectation is the inverse of the Gauss-Newton normal matrix ``F = JᵀJ`` (whitened).
When it does not - a sensor file that differs from the sensor, crosstalk not in the
model: the reduced chi-square is then well above 1 - the residuals are no longer noise,
and the curvature they carry changes how the estimate responds to noise. The estimate
``θ̂`` solves ``g(θ̂; y) = Jᵀr = 0``; linearising that in the noise gives

    Cov(θ̂) = H⁻¹ F H⁻¹,    H = ∂g/∂θ = JᵀJ + Σ_k r_k ∂²r_k/∂θ²

(the "sandwich" of Huber 1967 and White 1982: ``H`` is the Hessian of ``χ²/2`` itself,
``F`` the covariance of ``g`` under the noise model). Measured on frames calibrated with
a sensor file off by ~1 nm (reduced chi-square 87), the zero point scattered 1.15 times
more than ``F⁻¹`` says, and the sandwich form covers it; when the model fits, ``H``
equals ``F`` to within noise and nothing changes.

``H`` is taken by central differences of the exact gradient ``Jᵀr`` (with the flux
profiled out this is Kaufman's form, exact because the dropped term is orthogonal to
``r``), the weights frozen at the solution, one step per parameter of a tenth of its
``F⁻¹`` standard deviation.

Written by hand: no library here differentiates a variable-projection gradient.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["misfit_covariance", "MISFIT_STEP", "CHI2_LIMIT", "chi2_limit"]

#: Reduced chi-square beyond which a fit is far from its data whatever its degrees of
#: freedom (the other CFA patterns are then tried; see `chi2_limit` for the warning).
CHI2_LIMIT = 4.0


def chi2_limit(dof: int) -> float:
    """Reduced chi-square above which a fit is reported as poor: ``1 + 5 sqrt(2 / dof)``.

    A correct model's reduced chi-square scatters by ``sqrt(2 / dof)`` about 1 (0.02
    for a 4000-column frame), so 5 of those flag a misfit of a few per cent in variance
    that a fixed limit would let through, while a fit of a clean frame with the right
    noise model almost never warns (probability 1e-5 at 100 degrees of freedom,
    5e-7 at 8000).

    Examples
    --------
    >>> from specutils_colorcal.fit.misfit import chi2_limit
    >>> round(chi2_limit(8000), 3)
    1.079
    """
    return 1.0 + 5.0 * float(np.sqrt(2.0 / max(int(dof), 1)))


#: Finite-difference step of each parameter, in units of its ``F⁻¹`` standard deviation.
MISFIT_STEP = 0.1


def misfit_covariance(gradient: Callable[[np.ndarray], np.ndarray], params, information,
                      step: float = MISFIT_STEP) -> np.ndarray | None:
    """``H⁻¹ F H⁻¹`` with ``H`` the numerical derivative of ``gradient`` at ``params``.

    Parameters
    ----------
    gradient : callable
        ``gradient(params) -> Jᵀr`` (the gradient of ``χ²/2``, priors included) with
        the weights frozen.
    params : numpy.ndarray
        The solution.
    information : numpy.ndarray
        ``F = JᵀJ`` at the solution (priors included).
    step : float
        Difference step per parameter, in units of ``sqrt(diag(F⁻¹))``.

    Returns
    -------
    numpy.ndarray or None
        The covariance; None when ``H`` is not positive definite (the solution is not
        a minimum of the differenced function: keep ``F⁻¹``).

    Examples
    --------
    A model linear in its parameters has no curvature: the sandwich is ``F⁻¹`` even
    when the model is wrong (a straight line fitted to a parabola):

    >>> import numpy as np
    >>> x = np.linspace(-1.0, 1.0, 50)
    >>> y = x**2
    >>> def gradient(p):  # r = y - p0 - p1 x, J = dr/dp = -(1, x)
    ...     r = y - p[0] - p[1] * x
    ...     return -np.array([r.sum(), (x * r).sum()])
    >>> F = np.array([[x.size, x.sum()], [x.sum(), (x * x).sum()]])
    >>> cov = misfit_covariance(gradient, np.array([np.mean(y), 0.0]), F)
    >>> bool(np.allclose(cov, np.linalg.inv(F)))
    True
    """
    params = np.asarray(params, dtype=float)
    information = np.asarray(information, dtype=float)
    try:
        sigma = np.sqrt(np.clip(np.diag(np.linalg.inv(information)), 0.0, None))
    except np.linalg.LinAlgError:
        return None
    n = params.size
    hessian = np.empty((n, n))
    for j in range(n):
        h = step * sigma[j] if sigma[j] > 0 else step
        delta = np.zeros(n)
        delta[j] = h
        hessian[:, j] = (gradient(params + delta) - gradient(params - delta)) / (2.0 * h)
    hessian = 0.5 * (hessian + hessian.T)
    try:
        np.linalg.cholesky(hessian)
    except np.linalg.LinAlgError:
        return None
    h_inv = np.linalg.inv(hessian)
    cov = h_inv @ information @ h_inv
    return 0.5 * (cov + cov.T)
