"""Monochrome frames through filters inserted in turn (sequential-filter mode)."""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, as_wavelength_angstrom, positive_float, positive_int
from ..detector import Detector
from ..lamps.photons import lamp_photons
from ..sequential.observation import SequentialFilterObservation, drift_factors
from ._common import make_rng

__all__ = ["SimulatedSequence", "simulate_sequential_frames"]


@dataclasses.dataclass(frozen=True)
class SimulatedSequence:
    """Simulated monochrome frames through filters inserted in turn, and their truth.

    Attributes
    ----------
    frames : list of `~astropy.nddata.CCDData`
        One frame per filter (ADU, bias subtracted) with ``FILTER``, ``EXPTIME``,
        ``GAIN``, ``RDNOISE``, ``SATURATE``, ``BUNIT`` in meta.
    filters : `~specutils_colorcal.sequential.FilterSet`
    wavelength : `~astropy.units.Quantity`
        True wavelength of every index along the dispersion.
    drift : dict
        True lamp factor of each filter's exposure (filter name -> factor).
    exptimes : `~astropy.units.Quantity`
        Exposure time of each frame.
    profile : numpy.ndarray
        Cross-dispersion profile (peak 1).
    photons : numpy.ndarray
        Photons per second reaching a pixel at the profile's peak, per index along
        the dispersion (before drift).
    trace_rows : slice
        Cross-dispersion indices holding the trace (``center ± 4 sigma``).
    dispersion_axis : int
    """

    frames: list
    filters: object
    wavelength: u.Quantity
    drift: dict
    exptimes: u.Quantity
    profile: np.ndarray
    photons: np.ndarray
    trace_rows: slice
    dispersion_axis: int

    def observation(self):
        """The frames as a `~specutils_colorcal.sequential.SequentialFilterObservation`."""
        return SequentialFilterObservation(self.frames, filters=self.filters)


def simulate_sequential_frames(filters, wavelength, detector: Detector | None = None, *,
                               n_rows: int = 64, drift=None, exptimes=None,
                               trace_center=None, trace_sigma=None, temperature=6000 * u.K,
                               fill_fraction: float = 0.9, lamp_spectrum=None, photons=None,
                               dispersion_axis: int = 1, pedestal: float = 100.0, rng=None,
                               seed=None, noise: bool = True) -> SimulatedSequence:
    """Simulate monochrome frames of a broadband lamp through each filter in turn.

    Frame k holds ``photons(x) · t_k · drift_k · T_k(λ(x)) · profile(r)`` expected
    electrons (``T_k`` the filter-set column: filter transmission times sensor QE),
    recorded like `simulate_bayer_frame` (shot and read noise, full-well clipping, ADC
    rounding, pedestal subtracted again).

    Parameters
    ----------
    filters : `~specutils_colorcal.sequential.FilterSet`
        One frame per column, in column order.
    wavelength : `~astropy.units.Quantity`, shape (n,)
        True wavelength at each index along the dispersion.
    detector : `~specutils_colorcal.detector.Detector`, optional
    n_rows : int
        Size of the cross-dispersion axis.
    drift : mapping or sequence of float, optional
        Lamp factor of each exposure (filter name -> factor, or one per filter);
        default 1 for all.
    exptimes : `~astropy.units.Quantity`, optional
        Exposure time per filter. Default: each filter exposed so that its brightest
        pixel collects ``fill_fraction`` of the well (before drift).
    trace_center, trace_sigma : float, optional
        Gaussian profile across the dispersion (default: middle, ``n_rows / 8`` capped
        at 8).
    temperature, lamp_spectrum :
        The lamp (blackbody by default), as in `lamp_photons`.
    fill_fraction : float
        Brightest pixel of a 1 s exposure through the brightest filter / full well
        (ignored when ``photons`` is given).
    photons : array-like, optional
        Photons per second at the profile's peak along the dispersion (shape (n,)),
        instead of the lamp scaled by ``fill_fraction``; ``exptimes`` then defaults to
        1 s for every filter.
    dispersion_axis : int
        1: dispersion along columns, 0: along rows.
    pedestal : float
        Bias level added before the ADC and subtracted again.
    rng, seed :
        Randomness (give one).
    noise : bool
        False: expected ADU, no noise, no rounding.

    Examples
    --------
    >>> from specutils_colorcal.sequential import FilterSet
    >>> from specutils_colorcal.simulate import linear_reference, simulate_sequential_frames
    >>> sim = simulate_sequential_frames(FilterSet.broadband(), linear_reference(200),
    ...                                  drift=[1.0, 1.01, 0.99, 1.02], seed=4)
    >>> [f.meta["FILTER"] for f in sim.frames], sim.frames[0].shape
    (['B', 'G', 'R', 'I'], (64, 200))
    """
    from astropy.nddata import CCDData

    gen = make_rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    if lam.ndim != 1 or lam.size < 4:
        raise ValueError("wavelength must be a 1-D Quantity of at least 4 pixels")
    filters.check_covers(lam.min() * u.AA, lam.max() * u.AA, what="simulated solution")
    names = filters.colors
    factors = drift_factors(drift, names)
    n_rows = positive_int(n_rows, "n_rows", minimum=2)
    centre = (n_rows - 1) / 2.0 if trace_center is None else float(trace_center)
    sigma = min(n_rows / 8.0, 8.0) if trace_sigma is None else positive_float(trace_sigma,
                                                                              "trace_sigma")
    rows = np.arange(n_rows, dtype=float)
    profile = np.exp(-0.5 * ((rows - centre) / sigma) ** 2)
    qe, _ = filters.evaluate_angstrom(lam)
    if photons is None:
        # The brightest pixel sits at the profile's largest sampled value, below 1 when
        # the centre falls between rows (as in simulate_bayer_frame).
        rate = lamp_photons(lam * u.AA, filters, detector, temperature=temperature,
                            fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum,
                            peak_profile=float(profile.max()))
    else:
        rate = np.asarray(photons, dtype=float)
        if rate.shape != lam.shape:
            raise ValueError(f"photons has shape {rate.shape}, the wavelength {lam.shape}")
    if exptimes is None:
        if photons is None:
            peaks = np.max(qe * rate[None, :], axis=1)
            t = peaks.max() / peaks
        else:
            t = np.ones(len(names))
    else:
        t = np.atleast_1d(as_quantity(exptimes, u.s, "exptimes").value).astype(float)
        if t.shape != (len(names),) or not np.all(t > 0):
            raise ValueError(f"exptimes must give one positive time per filter ({len(names)})")
    frames = []
    for k, name in enumerate(names):
        line = rate * t[k] * factors[k] * qe[k]
        expected = line[None, :] * profile[:, None]
        if dispersion_axis == 0:
            expected = expected.T
        if noise:
            data = detector.expose(expected, gen, pedestal=pedestal) - pedestal
        else:
            data = expected / detector.gain
        meta = {"FILTER": name, "EXPTIME": float(t[k]), "GAIN": detector.gain,
                "RDNOISE": detector.read_noise,
                "SATURATE": detector.saturation_after_bias(pedestal), "BUNIT": "adu",
                "IMAGETYP": "LIGHT", "OBJECT": "simulated broadband lamp"}
        frames.append(CCDData(data, unit="adu", meta=meta))
    half = int(np.ceil(4 * sigma))
    trace = slice(max(0, int(np.floor(centre)) - half),
                  min(n_rows, int(np.ceil(centre)) + half + 1))
    return SimulatedSequence(frames=frames, filters=filters, wavelength=lam * u.AA,
                             drift={n: float(f) for n, f in zip(names, factors)},
                             exptimes=t * u.s, profile=profile, photons=rate,
                             trace_rows=trace, dispersion_axis=dispersion_axis)
