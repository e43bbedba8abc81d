"""Error budget of colour calibration: the paper's Eqs. 10-14 and the Cramér-Rao bound.

The paper's chain (Section 2):

* Eq. 10, the colour-fraction error at one location from shot noise,
  ``σ_F = QE_c / (sqrt(S) ΣQE) * sqrt(1/QE_c + 1/ΣQE)``. It neglects the covariance of
  numerator and denominator (QE_c is in both), so it overestimates the error;
* Eq. 11, ``σ_λ = |dλ/dF| σ_F``; Eq. 13, ``σ_RV = c σ_λ / λ``;
* Eq. 14, the RV error of all pixels weighted by their precision,
  ``σ̄_RV = (Σ_p σ_RV,p^-2)^-1/2``, treating each colour pixel as independent.

Beside it, `crlb_wavelength_sigma` gives the exact Cramér-Rao bound for the same
configuration: at each location the counts of all colours are independent with
means ``S q_c(λ)`` and variances ``S q_c(λ) + n RN²``; with the unknown flux S a
nuisance, the information on λ is the Schur complement
``I_λλ - I_λS² / I_SS``. Summed the way Eq. 14 sums, it is the lowest RV error any
unbiased per-location estimator can reach; the ratio of the two shows how far Eq.
10's approximation is from the bound.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, as_wavelength_angstrom
from ..fit.zero_point import C_M_S

__all__ = [
    "color_fraction_sigma",
    "wavelength_sigma",
    "rv_sigma",
    "combined_rv_sigma",
    "crlb_wavelength_sigma",
]


def color_fraction_sigma(qe_color, qe_total, photons):
    """σ_F of one colour fraction at each location (Eq. 10).

    Parameters
    ----------
    qe_color, qe_total : array-like
        QE of the colour and the sum over all colours at the location's wavelength.
    photons : array-like
        Photons S reaching each pixel's filter (summed over the pixels and exposures
        combined at the location).

    Examples
    --------
    >>> from specutils_colorcal.paper.precision import color_fraction_sigma
    >>> round(float(color_fraction_sigma(0.3, 0.9, 1e5)), 6)   # 1/3 * sqrt((1/.3 + 1/.9)/1e5)
    0.002222
    """
    q = np.asarray(qe_color, dtype=float)
    total = np.asarray(qe_total, dtype=float)
    s = np.asarray(photons, dtype=float)
    return q / (np.sqrt(s) * total) * np.sqrt(1.0 / q + 1.0 / total)


def wavelength_sigma(sigma_f, dfraction_dlambda):
    """σ_λ = σ_F / ``|dF/dλ|`` (Eq. 11); ``dfraction_dlambda`` a Quantity (per length)."""
    slope = as_quantity(dfraction_dlambda, 1 / u.AA, "dfraction_dlambda")
    with np.errstate(divide="ignore"):
        return np.asarray(sigma_f, dtype=float) / np.abs(slope.value) * u.AA


def rv_sigma(sigma_lambda, wavelength):
    """σ_RV = c σ_λ / λ (Eq. 13), in m/s."""
    sig = as_wavelength_angstrom(sigma_lambda, "sigma_lambda")
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    return C_M_S * sig / lam * (u.m / u.s)


def combined_rv_sigma(sigma_rv):
    """Combined RV error of all pixels weighted by precision (Eq. 14), in m/s.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.paper.precision import combined_rv_sigma
    >>> combined_rv_sigma([2.0, 2.0, 2.0, 2.0] * u.km / u.s)
    <Quantity 1000. m / s>
    """
    sig = as_quantity(sigma_rv, u.m / u.s, "sigma_rv").value
    with np.errstate(divide="ignore"):
        return 1.0 / np.sqrt(np.sum(1.0 / sig**2)) * (u.m / u.s)


def crlb_wavelength_sigma(qe, dqe, photons, *, read_variance=0.0):
    """Cramér-Rao bound on λ at each location, with the flux as a nuisance.

    Parameters
    ----------
    qe, dqe : array-like, shape (K, ...)
        QE of each colour and its derivative (per Å) at the true wavelengths.
    photons : array-like
        Photons per pixel at each location (broadcast against ``qe[0]``).
    read_variance : float or array-like
        Variance in electrons² added to each colour's count (e.g. n RN²).

    Returns
    -------
    numpy.ndarray
        σ_λ in Å at each location.
    """
    q = np.asarray(qe, dtype=float)
    dq = np.asarray(dqe, dtype=float)
    s = np.asarray(photons, dtype=float)
    var = s * q + read_variance
    i_ll = np.sum((s * dq) ** 2 / var, axis=0)
    i_ls = np.sum(s * dq * q / var, axis=0)
    i_ss = np.sum(q**2 / var, axis=0)
    info = i_ll - i_ls**2 / i_ss
    with np.errstate(divide="ignore"):
        return 1.0 / np.sqrt(np.maximum(info, 0.0))
