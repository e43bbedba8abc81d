"""The paper's idealised observation: one pixel of each colour at every location."""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_wavelength_angstrom, positive_int
from ..detector import Detector
from ..lamps.photons import lamp_photons, source_photons
from ._common import make_rng

__all__ = ["PaperObservation", "simulate_paper_observation"]


@dataclasses.dataclass(frozen=True)
class PaperObservation:
    """One or many simulated observations in the paper's idealisation.

    Attributes
    ----------
    adu : numpy.ndarray, shape (K, ..., n)
        Summed ADU of each colour at each location.
    electrons_expected : numpy.ndarray, shape (K, ..., n)
        Expected photo-electrons (noise-free).
    wavelength : `~astropy.units.Quantity`, shape (..., n)
        True wavelength at each location.
    photons : numpy.ndarray, shape (..., n)
        Photons per location reaching the filters (summed over readings).
    n_readings : int
        Pixel readings summed per colour and location (exposures x pixels).
    colors : tuple of str
    """

    adu: np.ndarray
    electrons_expected: np.ndarray
    wavelength: u.Quantity
    photons: np.ndarray
    n_readings: int
    colors: tuple


def simulate_paper_observation(sensor, wavelength, detector: Detector | None = None, *,
                               temperature=6000 * u.K, exposures: int = 1,
                               pixels_per_colour: int = 1, fill_fraction: float = 0.9,
                               scale_wavelength=None, lamp_spectrum=None, rng=None,
                               seed=None, noise: bool = True) -> PaperObservation:
    """Simulate the paper's observation: one pixel of each colour per location.

    Each colour's pixel at location x receives S(x) photons at the true wavelength
    λ(x) and records ``round((QE_c S ± shot ± read) / g)`` ADU (Eqs. 3, 7).
    With several exposures or pixels per colour the readings are summed: the shot
    noise of the sum is drawn exactly (Poisson), read noise and rounding as the sum
    of that many independent readings (Gaussian, variance n RN² and n g²/12).

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    wavelength : `~astropy.units.Quantity`, shape (..., n)
        True wavelength of each location (e.g. from `distorted_solutions`).
    detector : `~specutils_colorcal.detector.Detector`, optional
    temperature : `~astropy.units.Quantity`
    exposures, pixels_per_colour : int
    fill_fraction : float
        Brightest single pixel of one exposure / full well.
    scale_wavelength : `~astropy.units.Quantity`, optional
        Solution used to set the flux scale (default: ``wavelength`` itself); pass
        the reference so that every run has the same lamp brightness.
    lamp_spectrum : callable, optional
        Relative photon spectrum instead of a blackbody.
    rng, seed :
        Randomness (give one).
    noise : bool
        False returns the expected ADU (no noise, no rounding).

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_paper_observation
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> obs = simulate_paper_observation(sensor, linear_reference(), seed=0)
    >>> obs.adu.shape
    (3, 4008)
    >>> bool(obs.electrons_expected.max() <= 0.9 * 60000 + 1e-6)
    True
    """
    gen = make_rng(rng, seed)
    detector = Detector() if detector is None else detector
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    ref = lam if scale_wavelength is None else as_wavelength_angstrom(scale_wavelength,
                                                                      "scale_wavelength")
    n_read = positive_int(exposures, "exposures") * positive_int(pixels_per_colour,
                                                                 "pixels_per_colour")
    spec = source_photons(lam, temperature, lamp_spectrum) * np.abs(np.gradient(lam, axis=-1))
    ref_photons = lamp_photons(ref * u.AA, sensor, detector, temperature=temperature,
                               fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum)
    ref_raw = source_photons(ref, temperature, lamp_spectrum) * np.abs(np.gradient(ref,
                                                                                   axis=-1))
    # One scale per run (lamp_photons scales each solution along the last axis).
    scale = (np.nanmax(ref_photons, axis=-1, keepdims=True)
             / np.nanmax(ref_raw, axis=-1, keepdims=True))
    photons = spec * scale * n_read
    qe, _ = sensor.evaluate_angstrom(lam)
    expected = qe * photons[None, ...]
    if not noise:
        adu = expected / detector.gain
    else:
        electrons = gen.poisson(expected).astype(float)
        sigma = np.sqrt(n_read * (detector.read_noise**2 + (detector.gain**2 / 12.0
                                                            if n_read > 1 else 0.0)))
        electrons += gen.normal(0.0, 1.0, size=electrons.shape) * sigma
        electrons = np.minimum(electrons, n_read * detector.well_depth)
        adu = electrons / detector.gain
        if n_read == 1:
            adu = np.rint(adu)
        adu = np.clip(adu, 0.0, n_read * detector.max_adu)
    return PaperObservation(adu=adu, electrons_expected=expected, wavelength=lam * u.AA,
                            photons=photons, n_readings=n_read, colors=sensor.colors)
