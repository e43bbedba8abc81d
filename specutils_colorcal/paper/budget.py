"""The paper's error budget of a configuration: Eqs. 10-14 and the Cramér-Rao bound.

`error_budget` evaluates the paper's chain (`specutils_colorcal.paper.precision`) for a
sensor, a detector and a blackbody lamp seen along a linear reference solution, the
paper's Section 3 set-up, and beside it the exact per-location Cramér-Rao bound.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import positive_float, positive_int
from ..detector import Detector
from ..lamps.photons import lamp_photons
from .precision import (color_fraction_sigma, combined_rv_sigma, crlb_wavelength_sigma,
                        rv_sigma, wavelength_sigma)
from ..sensor import resolve_sensor
from ..simulate.solutions import linear_reference

__all__ = ["ErrorBudget", "error_budget"]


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
    >>> from specutils_colorcal.paper.budget import error_budget
    >>> budget = error_budget("kai11002-like")
    >>> bool(500 < budget.rv_predicted.to_value("m/s") < 3000)
    True
    >>> bool(budget.rv_crlb < budget.rv_predicted)
    True
    """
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
