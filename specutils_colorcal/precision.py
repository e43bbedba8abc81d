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

import dataclasses

import astropy.units as u
import numpy as np
from astropy.constants import c as _c

from ._validation import as_quantity, as_wavelength_angstrom, positive_float, positive_int
from .detector import Detector

__all__ = [
    "color_fraction_sigma",
    "wavelength_sigma",
    "rv_sigma",
    "combined_rv_sigma",
    "crlb_wavelength_sigma",
    "ErrorBudget",
    "error_budget",
    "sequential_cramer_rao_bound",
]

C_M_S = _c.to_value(u.m / u.s)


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
    >>> from specutils_colorcal.precision import color_fraction_sigma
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
    >>> from specutils_colorcal.precision import combined_rv_sigma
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


@dataclasses.dataclass(frozen=True)
class ErrorBudget:
    """Predicted calibration error of one configuration (see `error_budget`).

    Attributes
    ----------
    pixel : numpy.ndarray
        Pixel index of each location.
    wavelength : `~astropy.units.Quantity`
        Wavelength at each location (the reference solution).
    photons : numpy.ndarray
        Photons per pixel reaching the filters, combined over pixels and exposures.
    sigma_fraction : numpy.ndarray, shape (K, n)
        Eq. 10 per colour.
    sigma_wavelength : `~astropy.units.Quantity`, shape (K, n)
        Eq. 11 per colour.
    sigma_rv : `~astropy.units.Quantity`, shape (K, n)
        Eq. 13 per colour.
    rv_predicted : `~astropy.units.Quantity`
        Eq. 14 over all colour pixels.
    crlb_wavelength : `~astropy.units.Quantity`, shape (n,)
        Cramér-Rao bound on λ at each location (all colours jointly).
    rv_crlb : `~astropy.units.Quantity`
        The bound combined over locations as Eq. 14 combines.
    colors : tuple of str
    """

    pixel: np.ndarray
    wavelength: u.Quantity
    photons: np.ndarray
    sigma_fraction: np.ndarray
    sigma_wavelength: u.Quantity
    sigma_rv: u.Quantity
    rv_predicted: u.Quantity
    crlb_wavelength: u.Quantity
    rv_crlb: u.Quantity
    colors: tuple

    @property
    def ratio_crlb_to_predicted(self) -> float:
        """How far below Eq. 14 the exact bound lies (1 = Eq. 14 is exact)."""
        return float(self.rv_crlb / self.rv_predicted)


def error_budget(sensor, detector: Detector | None = None, *, start=4700 * u.AA,
                 end=7000 * u.AA, n_pixels: int = 4008, temperature=6000 * u.K,
                 exposures: int = 1, pixels_per_colour: int = 1,
                 fill_fraction: float = 0.9) -> ErrorBudget:
    """Predict the calibration error of an instrument (Eqs. 10-14 and the CRLB).

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
        The sensor (or a built-in name).
    detector : `~specutils_colorcal.detector.Detector`, optional
        Default: the paper's KAI-11002 (60,000 e-, 30 e-, 14 bit).
    start, end : `~astropy.units.Quantity`
        Reference wavelengths at the first and last pixel.
    n_pixels : int
        Pixels along the dispersion.
    temperature : `~astropy.units.Quantity`
        Blackbody temperature of the lamp.
    exposures, pixels_per_colour : int
        Exposures combined, and pixels of each colour per location.
    fill_fraction : float
        Brightest pixel of one exposure as a fraction of the full well.

    Examples
    --------
    >>> from specutils_colorcal.precision import error_budget
    >>> budget = error_budget("kai11002-like")
    >>> bool(500 < budget.rv_predicted.to_value("m/s") < 3000)
    True
    >>> bool(budget.rv_crlb < budget.rv_predicted)
    True
    """
    from .sensor import resolve_sensor
    from .simulate import lamp_photons, linear_reference

    sensor = resolve_sensor(sensor)
    detector = Detector() if detector is None else detector
    exposures = positive_int(exposures, "exposures")
    pixels_per_colour = positive_int(pixels_per_colour, "pixels_per_colour")
    fill_fraction = positive_float(fill_fraction, "fill_fraction")
    lam = linear_reference(n_pixels, start, end)
    sensor.check_covers(lam.min(), lam.max())
    lam_aa = lam.to_value(u.AA)
    qe, dqe = sensor.evaluate_angstrom(lam_aa)
    photons = lamp_photons(lam, sensor, detector, temperature=temperature,
                           fill_fraction=fill_fraction)
    n_read = exposures * pixels_per_colour
    s = photons * n_read
    total = qe.sum(axis=0)
    sig_f = color_fraction_sigma(qe, total, s)
    _, dfrac = sensor.color_fraction_angstrom(lam_aa)
    sig_l = wavelength_sigma(sig_f, dfrac / u.AA)
    sig_rv = rv_sigma(sig_l, lam)
    rv_pred = combined_rv_sigma(sig_rv)
    read_var = n_read * (detector.read_noise**2 + detector.gain**2 / 12.0)
    crlb = crlb_wavelength_sigma(qe, dqe, s, read_variance=read_var) * u.AA
    rv_crlb = combined_rv_sigma(rv_sigma(crlb, lam))
    return ErrorBudget(pixel=np.arange(n_pixels), wavelength=lam, photons=s,
                       sigma_fraction=sig_f, sigma_wavelength=sig_l, sigma_rv=sig_rv,
                       rv_predicted=rv_pred, crlb_wavelength=crlb, rv_crlb=rv_crlb,
                       colors=sensor.colors)


def sequential_cramer_rao_bound(calibrator, observation, true_wavelength, *, rows=None,
                                dispersion_axis: int = 1, fit_drift: bool = True,
                                drift=None) -> dict:
    """Cramér-Rao bound of sequential-filter calibration, lamp drift a nuisance.

    The Fisher information of the forward model (`~specutils_colorcal.forward_model.
    fisher_information`) for noise-free filter frames, with the flux at every
    position profiled out and - with ``fit_drift`` - one multiplicative factor per
    exposure (all but the first) marginalised, exactly as `ColorFractionCalibrator.fit`
    estimates them.

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its sensor is the filter set; its model family and degree define λ(x).
    observation : `~specutils_colorcal.sequential.SequentialFilterObservation`
        Frames holding the *expected* counts
        (``simulate_sequential_frames(..., noise=False)``).
    true_wavelength : `~astropy.units.Quantity`
        True λ at every pixel along the dispersion.
    rows, dispersion_axis :
        Cross-dispersion window and axis, as for the fit.
    fit_drift : bool
        Include the drift nuisances (default) or treat the factors as known.
    drift : mapping or sequence of float, optional
        The true drift factors of the expected frames (default 1).

    Returns
    -------
    dict
        ``rv_zero_point`` (m/s), ``wavelength`` (Å per pixel), ``covariance`` (of the
        model parameters), ``drift_sigma`` (filter -> bound on the relative factor).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator
    >>> from specutils_colorcal.sequential import FilterSet
    >>> from specutils_colorcal.simulate import linear_reference, simulate_sequential_frames
    >>> filters = FilterSet.broadband()
    >>> truth = linear_reference(500)
    >>> sim = simulate_sequential_frames(filters, truth, n_rows=16, noise=False)
    >>> cal = ColorFractionCalibrator(filters, [4700, 7000] * u.AA)
    >>> bound = sequential_cramer_rao_bound(cal, sim.observation(), truth)
    >>> bound["rv_zero_point"].unit, sorted(bound["drift_sigma"])
    (Unit("m / s"), ['B', 'G', 'I', 'R'])
    """
    from . import _models
    from .forward_model import fisher_information
    from .sequential import SequentialFilterObservation, _drift_factors

    if not isinstance(observation, SequentialFilterObservation):
        raise TypeError(f"observation must be a SequentialFilterObservation, got "
                        f"{type(observation).__name__}")
    fdata, info = observation._extract(rows, dispersion_axis, calibrator.detector)
    n = info["n_dispersion"]
    model0, _, _ = calibrator._initial_model(n)
    lam_true = as_quantity(true_wavelength, u.AA, "true_wavelength").value
    if lam_true.shape != (n,):
        raise ValueError(f"true_wavelength has shape {lam_true.shape}; the frames have {n} "
                         "pixels along the dispersion")
    x = np.arange(n, dtype=float)
    B = _models.design_matrix(model0, x)
    theta, *_ = np.linalg.lstsq(B, lam_true, rcond=None)
    truth = _models.with_parameters(model0, theta)
    factors = _drift_factors(drift, observation.filter_names)
    log_gain = np.log(factors / factors[0])
    info_matrix = fisher_information(fdata, calibrator.sensor, truth, fit_groups=fit_drift,
                                     log_gain=log_gain)
    full = np.linalg.inv(info_matrix)
    p = theta.size
    cov = full[:p, :p]
    lam = B @ theta
    g = C_M_S * np.mean(B / lam[:, None], axis=0)
    sigma_lam = np.sqrt(np.einsum("ij,jk,ik->i", B, cov, B))
    drift_sigma = {name: 0.0 for name in observation.filter_names}
    if fit_drift:
        for i, name in enumerate(observation.filter_names[1:]):
            drift_sigma[name] = float(np.sqrt(full[p + i, p + i]))
    return {"rv_zero_point": float(np.sqrt(g @ cov @ g)) * (u.m / u.s),
            "wavelength": sigma_lam * u.AA, "covariance": cov, "drift_sigma": drift_sigma}
