"""Lamp spectra in photons: a blackbody (or any spectrum) seen along a wavelength solution.

Used by the simulators, the paper's error budget, sensor characterisation and the
instrument predictions. The blackbody is astropy's
`~astropy.modeling.physical_models.BlackBody`, converted from energy to photon counts
with astropy's spectral-density equivalency.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.modeling.physical_models import BlackBody

from .._utils.validation import as_quantity, as_wavelength_angstrom, positive_float
from ..detector import Detector

__all__ = ["blackbody_photons", "source_photons", "lamp_photons"]

_PHOTON_UNIT = u.photon / (u.s * u.cm**2 * u.AA * u.sr)


def blackbody_photons(wavelength, temperature) -> np.ndarray:
    """Relative photon spectral radiance of a blackbody at ``wavelength``.

    Astropy's `~astropy.modeling.physical_models.BlackBody` gives energy radiance;
    dividing by the photon energy hc/λ gives photons per second per Å.
    """
    temp = as_quantity(temperature, u.K, "temperature", equivalencies=u.temperature())
    if not np.all(temp.value > 0):
        raise ValueError(f"temperature must be > 0 K, got {temperature}")
    model = BlackBody(temperature=temp)
    lam = as_quantity(wavelength, u.AA, "wavelength")
    radiance = model(lam).to(_PHOTON_UNIT, u.spectral_density(lam) + u.spectral())
    # astropy's photon equivalency divides by the photon energy for us.
    return np.asarray(radiance.value, dtype=float)


def source_photons(lam_aa, temperature, lamp_spectrum):
    if lamp_spectrum is not None:
        return np.asarray(lamp_spectrum(lam_aa * u.AA), dtype=float)
    return blackbody_photons(lam_aa * u.AA, temperature)


def lamp_photons(wavelength, sensor, detector: Detector | None = None, *,
                 temperature=6000 * u.K, fill_fraction: float = 0.9,
                 lamp_spectrum=None, peak_profile: float = 1.0) -> np.ndarray:
    """Photons per pixel reaching the filters, for a lamp seen along a solution.

    The lamp's photon spectrum times the dispersion ``|dλ/dx|`` (photons per pixel),
    scaled so that the brightest pixel of any colour collects ``fill_fraction`` of
    the full well (the paper: "approximately 90 %").

    Parameters
    ----------
    wavelength : `~astropy.units.Quantity`, shape (..., n)
        Wavelength of each pixel along the dispersion (last axis).
    sensor : `~specutils_colorcal.SensorResponse`
    detector : `~specutils_colorcal.detector.Detector`, optional
    temperature : `~astropy.units.Quantity`
        Blackbody temperature (ignored when ``lamp_spectrum`` is given).
    fill_fraction : float
        Brightest pixel / full well.
    lamp_spectrum : callable, optional
        Relative photon spectrum ``f(wavelength Quantity) -> array``.
    peak_profile : float
        Largest value of the cross-dispersion profile (pixels receive
        ``photons * profile``; 1 for the paper's one-pixel case).
    """
    detector = Detector() if detector is None else detector
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    spec = source_photons(lam, temperature, lamp_spectrum)
    dispersion = np.abs(np.gradient(lam, axis=-1))
    raw = spec * dispersion
    qe, _ = sensor.evaluate_angstrom(lam)
    peak = np.nanmax(qe * raw[None, ...], axis=(0, -1), keepdims=False) * peak_profile
    scale = positive_float(fill_fraction, "fill_fraction") * detector.well_depth / peak
    return raw * np.expand_dims(scale, -1) if np.ndim(scale) else raw * scale
