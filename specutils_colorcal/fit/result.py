"""`FitResult`: what a forward fit returns (both flux models)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .models import with_parameters
from .terms import GroupGains

__all__ = ["FitResult", "ForwardFit", "assemble_result"]


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Result of `~specutils_colorcal.fit.forward.fit_forward` and
    `~specutils_colorcal.fit.smooth_flux.fit_smooth_flux`.

    Attributes
    ----------
    model : astropy model
        Fitted λ(x) (pixel -> Å).
    covariance : numpy.ndarray
        Covariance of the model's free parameters (flux and nuisances marginalised).
    nuisance_labels : tuple of str
        One label per free nuisance parameter.
    nuisance : numpy.ndarray
        Their fitted values.
    nuisance_covariance : numpy.ndarray
        Their covariance (λ parameters and flux marginalised).
    log_gain : numpy.ndarray
        Log gain of every sample group (group 0 is 0; zeros without a group term).
    log_gain_sigma : numpy.ndarray
        Their 1-sigma uncertainties (0 for group 0 and for fixed gains).
    flux : numpy.ndarray, shape (n,)
        Flux per column (counts per unit response, the units of the samples).
    flux_sigma : numpy.ndarray, shape (n,)
        1-sigma photon-noise uncertainty of ``flux`` at the fitted λ(x).
    chi2, dof : float, int
        Chi-square (priors included) and degrees of freedom.
    iterations : int
    local_wavelength, local_sigma : numpy.ndarray, shape (n,)
        Per-column wavelength estimates from that column alone and their sigma (Å).
    model_counts : numpy.ndarray, shape (K, n)
        Expected counts of every sample at the solution (NaN where unused).
    normalized_residual : numpy.ndarray, shape (K, n)
        (counts - model) / sigma of every sample (NaN where unused).
    flux_model : str
        ``"per-position"`` or ``"smooth"``.
    """

    model: object
    covariance: np.ndarray
    nuisance_labels: tuple
    nuisance: np.ndarray
    nuisance_covariance: np.ndarray
    log_gain: np.ndarray
    log_gain_sigma: np.ndarray
    flux: np.ndarray
    flux_sigma: np.ndarray
    chi2: float
    dof: int
    iterations: int
    local_wavelength: np.ndarray
    local_sigma: np.ndarray
    model_counts: np.ndarray
    normalized_residual: np.ndarray
    flux_model: str = "per-position"

    @property
    def reduced_chi2(self) -> float:
        """chi2 / dof."""
        return float(self.chi2 / self.dof)

    @property
    def nuisance_sigma(self) -> np.ndarray:
        """1-sigma uncertainties of the nuisance parameters."""
        return np.sqrt(np.clip(np.diag(self.nuisance_covariance), 0.0, None))

    def column_residual(self) -> np.ndarray:
        """One normalised residual per column, N(0, 1) for a good fit.

        Per-position flux: a column's flux is profiled out, so its K residuals hold
        K - 1 numbers and ``Σ r²`` follows chi-square with K - 1 degrees of freedom; the
        number is the normal deviate of the same probability, ``sign(r₀)·Φ⁻¹((1 +
        F_{K-1}(Σ r²)) / 2)`` (for two samples exactly ``sign(r₀)·sqrt(Σ r²)``; taking
        ``sqrt(Σ r²)`` for more samples, as the sequential-filter mode has, would keep
        every column away from zero). Smooth flux: the K residuals are independent; their
        normalised sum.
        """
        from scipy.special import chdtr, ndtri

        res = self.normalized_residual
        with np.errstate(invalid="ignore", divide="ignore"):
            count = np.sum(np.isfinite(res), axis=0)
            if self.flux_model == "smooth":
                return np.nansum(res, axis=0) / np.sqrt(count)
            chi2 = np.nansum(res**2, axis=0)
            if np.all(count <= 2):
                return np.sign(res[0]) * np.sqrt(chi2)
            dof = np.maximum(count - 1, 1)
            p = np.clip(0.5 * (1.0 + chdtr(dof, chi2)), 0.5, 1.0 - 1e-16)
            z = np.where(count == 2, np.sqrt(chi2), ndtri(p))
            return np.where(count >= 2, np.sign(res[0]) * z, np.nan)


#: The name of `FitResult` in earlier releases.
ForwardFit = FitResult


def assemble_result(problem, params, cov_full, *, chi2, dof, iterations, flux, local, shapes,
                    residual, flux_model) -> FitResult:
    """A FitResult from a problem with λ parameters first and nuisances last.

    ``flux`` and ``local`` are ``(value, sigma)`` pairs: the flux at every column and the
    wavelength each column alone gives; ``residual`` the normalised residual of every
    sample.
    """
    flux, flux_sigma = flux
    local, local_sigma = local
    r = residual
    p = problem.p
    sm = problem.sample_model
    n_nu = sm.n_params
    nu = params[len(params) - n_nu:] if n_nu else np.zeros(0)
    nu_cov = cov_full[-n_nu:, -n_nu:] if n_nu else np.zeros((0, 0))
    log_gain = np.zeros(problem.samples.n_groups)
    log_gain_sigma = np.zeros(problem.samples.n_groups)
    for term in sm.terms:
        if isinstance(term, GroupGains):
            log_gain = term.full_log_gain(sm.term_params(nu, term))
            if term.free:
                log_gain_sigma[1:] = np.sqrt(np.diag(nu_cov)[sm.term_slice(term)])
    model_counts = np.where(problem.valid, flux[None, :] * shapes.m + shapes.offset, np.nan)
    return FitResult(model=with_parameters(problem.model0, params[:p]),
                     covariance=cov_full[:p, :p], nuisance_labels=sm.labels, nuisance=nu,
                     nuisance_covariance=nu_cov, log_gain=log_gain,
                     log_gain_sigma=log_gain_sigma, flux=flux, flux_sigma=flux_sigma,
                     chi2=chi2, dof=dof, iterations=iterations, local_wavelength=local,
                     local_sigma=local_sigma, model_counts=model_counts,
                     normalized_residual=np.where(problem.valid, r, np.nan),
                     flux_model=flux_model)
