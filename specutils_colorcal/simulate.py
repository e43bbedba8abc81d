"""Seeded simulators: the paper's Section 3 and raw Bayer frames with true geometry.

Everything here is deterministic given ``rng`` (a `numpy.random.Generator`) or ``seed``.

* `linear_reference` - the reference solution, linear from ``start`` to ``end``;
* `distorted_solutions` - the paper's random distortion: each end moved by up to
  ±1 Å, a crossover pixel in the middle 2000 keeping the reference wavelength, a
  quadratic through the three points;
* `lamp_photons` - photons per pixel from a blackbody lamp (astropy's
  `~astropy.modeling.physical_models.BlackBody`, converted from energy to photon
  counts), scaled so the brightest pixel of one exposure fills ``fill_fraction`` of
  the well;
* `simulate_paper_observation` - the paper's idealisation, one pixel of each colour
  at every location, all at that location's wavelength;
* `simulate_bayer_frame` - a raw colour-filter-array mosaic with a Gaussian
  cross-dispersion profile, every pixel sampling the wavelength of its own column
  (or row), returned as `~astropy.nddata.CCDData` with the FITS keywords that colour
  cameras write;
* `simulate_sequential_frames` - monochrome frames through filters inserted in turn
  (sequential-filter mode), with exposure times and lamp drift between exposures;
* `simulate_arc_frame` - a raw mosaic of an emission-line lamp, each pixel integrating
  the lines' PSF at its own position (for sensor characterisation).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np
from astropy.modeling.physical_models import BlackBody

from ._validation import as_quantity, as_wavelength_angstrom, positive_float, positive_int
from .detector import Detector

__all__ = [
    "linear_reference",
    "distorted_solutions",
    "lamp_photons",
    "PaperObservation",
    "simulate_paper_observation",
    "SimulatedFrame",
    "simulate_bayer_frame",
    "SimulatedSequence",
    "simulate_sequential_frames",
    "line_positions",
    "simulate_arc_frame",
]

_PHOTON_UNIT = u.photon / (u.s * u.cm**2 * u.AA * u.sr)


def _rng(rng=None, seed=None) -> np.random.Generator:
    if rng is not None and seed is not None:
        raise TypeError("give rng or seed, not both")
    if rng is None:
        return np.random.default_rng(seed)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def linear_reference(n_pixels: int = 4008, start=4700 * u.AA, end=7000 * u.AA) -> u.Quantity:
    """Wavelength of each pixel for a solution linear from ``start`` to ``end``.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.simulate import linear_reference
    >>> linear_reference(3, 4700 * u.AA, 7000 * u.AA)
    <Quantity [4700., 5850., 7000.] Angstrom>
    """
    n = positive_int(n_pixels, "n_pixels", minimum=2)
    lo = as_quantity(start, u.AA, "start").value
    hi = as_quantity(end, u.AA, "end").value
    return np.linspace(lo, hi, n) * u.AA


def distorted_solutions(n_runs: int = 1, n_pixels: int = 4008, start=4700 * u.AA,
                        end=7000 * u.AA, *, max_shift=1 * u.AA, crossover_width: int = 2000,
                        rng=None, seed=None) -> u.Quantity:
    """Random distortions of the linear reference, exactly as in the paper's Section 3.

    For each run, the wavelengths at the first and last pixel are moved independently
    by a uniform random amount of at most ``max_shift``; a crossover pixel drawn
    uniformly from the middle ``crossover_width`` pixels keeps the reference
    wavelength; the distorted solution is the quadratic through the three points.

    Returns
    -------
    `~astropy.units.Quantity`, shape (n_runs, n_pixels)
        Wavelength of every pixel in every run.

    Examples
    --------
    >>> from specutils_colorcal.simulate import distorted_solutions, linear_reference
    >>> lam = distorted_solutions(2, seed=1)
    >>> lam.shape
    (2, 4008)
    >>> bool(abs(lam - linear_reference()).max() <= 1 * u.AA)
    True
    """
    gen = _rng(rng, seed)
    n_runs = positive_int(n_runs, "n_runs")
    n = positive_int(n_pixels, "n_pixels", minimum=3)
    ref = linear_reference(n, start, end).value
    shift = as_quantity(max_shift, u.AA, "max_shift").value
    width = min(positive_int(crossover_width, "crossover_width"), n - 2)
    x = np.arange(n, dtype=float)
    d0 = gen.uniform(-shift, shift, n_runs)
    d1 = gen.uniform(-shift, shift, n_runs)
    first = (n - width) // 2
    xc = gen.integers(first, first + width, n_runs).astype(float)
    # Deviation from the reference: quadratic through (0, d0), (xc, 0), (n-1, d1).
    x1 = float(n - 1)
    # Lagrange form on the three nodes, evaluated on the grid.
    xx = x[None, :]
    l0 = (xx - xc[:, None]) * (xx - x1) / ((0.0 - xc[:, None]) * (0.0 - x1))
    l2 = (xx - 0.0) * (xx - xc[:, None]) / ((x1 - 0.0) * (x1 - xc[:, None]))
    dev = d0[:, None] * l0 + d1[:, None] * l2
    return (ref[None, :] + dev) * u.AA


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


def _source_photons(lam_aa, temperature, lamp_spectrum):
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
    spec = _source_photons(lam, temperature, lamp_spectrum)
    dispersion = np.abs(np.gradient(lam, axis=-1))
    raw = spec * dispersion
    qe, _ = sensor.evaluate_angstrom(lam)
    peak = np.nanmax(qe * raw[None, ...], axis=(0, -1), keepdims=False) * peak_profile
    scale = positive_float(fill_fraction, "fill_fraction") * detector.well_depth / peak
    return raw * np.expand_dims(scale, -1) if np.ndim(scale) else raw * scale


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
    gen = _rng(rng, seed)
    detector = Detector() if detector is None else detector
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    ref = lam if scale_wavelength is None else as_wavelength_angstrom(scale_wavelength,
                                                                        "scale_wavelength")
    n_read = positive_int(exposures, "exposures") * positive_int(pixels_per_colour,
                                                                 "pixels_per_colour")
    spec = _source_photons(lam, temperature, lamp_spectrum) * np.abs(np.gradient(lam, axis=-1))
    ref_photons = lamp_photons(ref * u.AA, sensor, detector, temperature=temperature,
                               fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum)
    ref_raw = _source_photons(ref, temperature, lamp_spectrum) * np.abs(np.gradient(ref,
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


@dataclasses.dataclass(frozen=True)
class SimulatedFrame:
    """A simulated raw colour-filter-array frame and its truth.

    Attributes
    ----------
    ccd : `~astropy.nddata.CCDData`
        The raw mosaic in ADU, with ``BAYERPAT``, ``XBAYROFF``, ``YBAYROFF``,
        ``ROWORDER``, ``GAIN``, ``RDNOISE``, ``SATURATE``, ``EXPTIME``, ``BUNIT`` in meta.
    wavelength : `~astropy.units.Quantity`
        True wavelength of every index along the dispersion axis.
    profile : numpy.ndarray
        Cross-dispersion profile (peak 1) over the cross-dispersion index.
    photons : numpy.ndarray
        Photons reaching the filter of a pixel at the profile's peak, per index along
        the dispersion.
    trace_rows : slice
        Cross-dispersion indices holding the trace (``center ± 4 sigma``).
    pattern : str
    dispersion_axis : int
    """

    ccd: object
    wavelength: u.Quantity
    profile: np.ndarray
    photons: np.ndarray
    trace_rows: slice
    pattern: str
    dispersion_axis: int


def simulate_bayer_frame(sensor, wavelength, detector: Detector | None = None, *,
                         pattern: str = "RGGB", n_rows: int = 64, trace_center=None,
                         trace_sigma=None, temperature=6000 * u.K, fill_fraction: float = 0.9,
                         lamp_spectrum=None, dispersion_axis: int = 1, exptime=1.0 * u.s,
                         pixel_response=None, pedestal: float = 100.0, rng=None,
                         seed=None, noise: bool = True) -> SimulatedFrame:
    """Simulate a raw Bayer frame of a broadband lamp with true pixel geometry.

    Every pixel samples the wavelength of its own position along the dispersion (a
    row of an RGGB mosaic alternates red and green at *different* wavelengths),
    scaled by a Gaussian cross-dispersion profile and its own colour's QE, then
    recorded with shot noise, read noise, full-well clipping and ADC rounding.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        Needs R, G (or G1/G2) and B columns.
    wavelength : `~astropy.units.Quantity`, shape (n,)
        True wavelength at each index along the dispersion (increasing or decreasing).
    detector : `~specutils_colorcal.detector.Detector`, optional
    pattern : str
        CFA pattern of ``data[0:2, 0:2]``.
    n_rows : int
        Size of the cross-dispersion axis.
    trace_center, trace_sigma : float, optional
        Profile centre (default the middle) and Gaussian sigma in pixels
        (default ``n_rows / 8``, capped at 8).
    temperature : `~astropy.units.Quantity`
        Blackbody lamp temperature (ignored with ``lamp_spectrum``).
    fill_fraction : float
        Brightest pixel / full well.
    lamp_spectrum : callable, optional
        Relative photon spectrum ``f(wavelength) -> array`` instead of a blackbody.
    dispersion_axis : int
        1: dispersion along columns (``data[row, x]``), 0: along rows.
    exptime : `~astropy.units.Quantity`
        Written as ``EXPTIME``.
    pixel_response : array-like, optional
        Pixel-to-pixel response (PRNU) multiplying the signal, of the frame's shape.
    pedestal : float
        Bias level (ADU) the camera adds before the ADC; the frame returned has it
        subtracted again (a perfectly bias-corrected frame, which may hold negative
        values where the signal is below the read noise).
    rng, seed :
        Randomness (give one).
    noise : bool
        False: expected ADU, no noise, no rounding.

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> sim = simulate_bayer_frame(sensor, linear_reference(400), pattern="GBRG", seed=3)
    >>> sim.ccd.shape, sim.ccd.meta["BAYERPAT"]
    ((64, 400), 'GBRG')
    """
    from astropy.nddata import CCDData

    gen = _rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    pattern, lam = _mosaic_geometry(pattern, dispersion_axis, wavelength)
    sensor.check_covers(lam.min() * u.AA, lam.max() * u.AA, what="simulated solution")
    n_rows, profile, centre, sigma = _trace_profile(n_rows, trace_center, trace_sigma)
    # The brightest pixel sits at the profile's largest sampled value, which is below 1
    # when the centre falls between rows (e.g. an even number of rows).
    photons = lamp_photons(lam * u.AA, sensor, detector, temperature=temperature,
                           fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum,
                           peak_profile=float(profile.max()))
    columns = sensor.bayer_qe_colors()
    # Expected electrons: photons(x) * profile(r) * QE_{label(r, x)}(λ(x)).
    expected = _mosaic({letter: sensor.evaluate_angstrom(lam, [col])[0][0] * photons
                        for letter, col in columns.items()}, profile, pattern, dispersion_axis)
    shape = expected.shape
    if pixel_response is not None:
        response = np.asarray(pixel_response, dtype=float)
        if response.shape != shape:
            raise ValueError(f"pixel_response has shape {response.shape}, the frame {shape}")
        expected = expected * response
    data = _record(expected, detector, gen, pedestal)
    meta = _frame_meta(pattern, detector, pedestal, exptime, "LIGHT", "simulated broadband lamp")
    return SimulatedFrame(ccd=CCDData(data, unit="adu", meta=meta), wavelength=lam * u.AA,
                          profile=profile, photons=photons,
                          trace_rows=_trace_slice(centre, sigma, n_rows), pattern=pattern,
                          dispersion_axis=dispersion_axis)


def _mosaic_geometry(pattern, dispersion_axis, wavelength):
    """Validated CFA pattern and the true wavelength (Å) along the dispersion."""
    from .bayer import validate_pattern

    pattern = validate_pattern(pattern)
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    if lam.ndim != 1 or lam.size < 4:
        raise ValueError("wavelength must be a 1-D Quantity of at least 4 pixels")
    return pattern, lam


def _trace_profile(n_rows, trace_center, trace_sigma):
    """(n_rows, Gaussian profile with peak 1, centre, sigma) of a simulated trace."""
    n_rows = positive_int(n_rows, "n_rows", minimum=2)
    centre = (n_rows - 1) / 2.0 if trace_center is None else float(trace_center)
    sigma = (min(n_rows / 8.0, 8.0) if trace_sigma is None
             else positive_float(trace_sigma, "trace_sigma"))
    rows = np.arange(n_rows, dtype=float)
    return n_rows, np.exp(-0.5 * ((rows - centre) / sigma) ** 2), centre, sigma


def _trace_slice(centre, sigma, n_rows) -> slice:
    """Cross-dispersion indices within 4 sigma of the trace centre."""
    half = int(np.ceil(4 * sigma))
    return slice(max(0, int(np.floor(centre)) - half),
                 min(n_rows, int(np.ceil(centre)) + half + 1))


def _mosaic(along, profile, pattern, dispersion_axis):
    """Expected electrons of a CFA mosaic: ``along[label](x) * profile(r)`` per pixel."""
    from .bayer import cfa_labels

    n = next(iter(along.values())).size
    shape = (profile.size, n) if dispersion_axis == 1 else (n, profile.size)
    labels = cfa_labels(pattern, shape)
    across = profile[:, None] if dispersion_axis == 1 else profile[None, :]
    expected = np.zeros(shape)
    for letter, values in along.items():
        field = values if dispersion_axis == 1 else values[:, None]
        expected = np.where(labels == letter, field * across, expected)
    return expected


def _record(expected, detector, gen, pedestal):
    """ADU after the detector (noise when ``gen`` is a generator), pedestal removed."""
    if gen is None:
        return expected / detector.gain
    return detector.expose(expected, gen, pedestal=pedestal) - pedestal


def _frame_meta(pattern, detector, pedestal, exptime, imagetyp, obj) -> dict:
    """The FITS keywords colour cameras write, for a simulated frame."""
    return {
        "BAYERPAT": pattern, "XBAYROFF": 0, "YBAYROFF": 0, "ROWORDER": "TOP-DOWN",
        "GAIN": detector.gain, "RDNOISE": detector.read_noise,
        "SATURATE": detector.saturation_after_bias(pedestal),
        "EXPTIME": as_quantity(exptime, u.s, "exptime").value, "BUNIT": "adu",
        "IMAGETYP": imagetyp, "OBJECT": obj,
    }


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
        from .sequential import SequentialFilterObservation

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

    from .sequential import _drift_factors

    gen = _rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    if lam.ndim != 1 or lam.size < 4:
        raise ValueError("wavelength must be a 1-D Quantity of at least 4 pixels")
    filters.check_covers(lam.min() * u.AA, lam.max() * u.AA, what="simulated solution")
    names = filters.colors
    factors = _drift_factors(drift, names)
    n_rows = positive_int(n_rows, "n_rows", minimum=2)
    centre = (n_rows - 1) / 2.0 if trace_center is None else float(trace_center)
    sigma = min(n_rows / 8.0, 8.0) if trace_sigma is None else positive_float(trace_sigma,
                                                                               "trace_sigma")
    rows = np.arange(n_rows, dtype=float)
    profile = np.exp(-0.5 * ((rows - centre) / sigma) ** 2)
    qe, _ = filters.evaluate_angstrom(lam)
    if photons is None:
        rate = lamp_photons(lam * u.AA, filters, detector, temperature=temperature,
                            fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum)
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


# ---------------------------------------------------------------------- arc frames
def _pixel_integrated_psf(x, centre, sigma):
    """Fraction of a Gaussian line (centre, sigma in pixels) falling in pixel ``x``
    (pixel centres at integers, each pixel spanning ``x ± 0.5``)."""
    from scipy.special import ndtr

    return ndtr((x + 0.5 - centre) / sigma) - ndtr((x - 0.5 - centre) / sigma)


def line_positions(lines, wavelength) -> np.ndarray:
    """Pixel position of each line on a solution sampled at every pixel.

    Parameters
    ----------
    lines : `~astropy.units.Quantity`
        Line wavelengths.
    wavelength : `~astropy.units.Quantity`, shape (n,)
        Wavelength at each pixel index (monotonic, increasing or decreasing).

    Returns
    -------
    numpy.ndarray
        Fractional pixel index of each line (NaN outside the solution's range).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.simulate import line_positions, linear_reference
    >>> line_positions([5000, 6000] * u.AA, linear_reference(11, 5000 * u.AA, 6000 * u.AA))
    array([ 0., 10.])
    """
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    wl = np.atleast_1d(as_wavelength_angstrom(lines, "lines"))
    x = np.arange(lam.size, dtype=float)
    if lam[-1] < lam[0]:
        lam, x = lam[::-1], x[::-1]
    return np.interp(wl, lam, x, left=np.nan, right=np.nan)


def simulate_arc_frame(sensor, wavelength, detector: Detector | None = None, *, lines,
                       intensities=None, psf_sigma: float = 1.5, pattern: str = "RGGB",
                       n_rows: int = 64, trace_center=None, trace_sigma=None,
                       fill_fraction: float = 0.9, dispersion_axis: int = 1,
                       exptime=1.0 * u.s, pedestal: float = 100.0, rng=None, seed=None,
                       noise: bool = True) -> SimulatedFrame:
    """Simulate a raw Bayer frame of an emission-line (arc) lamp with true pixel geometry.

    Each line of wavelength λ_l sits at the position x_l where the solution
    ``wavelength`` reaches λ_l and is spread along the dispersion by a Gaussian PSF of
    ``psf_sigma`` pixels; every pixel integrates that PSF over its own extent
    (``x ± 0.5``) at its own position. All photons of a line have the line's
    wavelength, so a pixel of colour c records ``I_l · QE_c(λ_l)`` times its share of
    the PSF and of the cross-dispersion profile. Noise as in `simulate_bayer_frame`.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        Needs R, G (or G1/G2) and B columns.
    wavelength : `~astropy.units.Quantity`, shape (n,)
        True wavelength at each index along the dispersion (increasing or decreasing).
    detector : `~specutils_colorcal.detector.Detector`, optional
    lines : `~astropy.units.Quantity`
        Line wavelengths; lines outside the solution's range are ignored.
    intensities : array-like, optional
        Relative photon intensity of each line (default: all equal).
    psf_sigma : float
        Gaussian sigma of the line profile along the dispersion, in pixels.
    pattern, n_rows, trace_center, trace_sigma, dispersion_axis, exptime, pedestal :
        As in `simulate_bayer_frame`.
    fill_fraction : float
        Brightest pixel / full well.
    rng, seed :
        Randomness (give one).
    noise : bool
        False: expected ADU, no noise, no rounding.

    Returns
    -------
    SimulatedFrame
        ``photons`` holds the photons per pixel (all lines, PSF-integrated, at the
        profile's peak) along the dispersion.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_arc_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> sim = simulate_arc_frame(sensor, linear_reference(400, 5000 * u.AA, 6000 * u.AA),
    ...                          lines=[5400, 5852.49] * u.AA, psf_sigma=1.2, seed=1)
    >>> sim.ccd.shape, int(sim.photons.argmax())
    ((64, 400), 340)
    """
    from astropy.nddata import CCDData

    gen = _rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    pattern, lam = _mosaic_geometry(pattern, dispersion_axis, wavelength)
    if not (np.all(np.diff(lam) > 0) or np.all(np.diff(lam) < 0)):
        raise ValueError("wavelength must be strictly monotonic along the dispersion")
    wl = np.atleast_1d(as_wavelength_angstrom(lines, "lines")).astype(float)
    if intensities is None:
        inten = np.ones_like(wl)
    else:
        inten = np.atleast_1d(np.asarray(intensities, dtype=float))
        if inten.shape != wl.shape or np.any(inten < 0) or not np.all(np.isfinite(inten)):
            raise ValueError(f"intensities must give one finite value >= 0 per line "
                             f"({wl.size}), got shape {inten.shape}")
    sigma_psf = positive_float(psf_sigma, "psf_sigma")
    xl = line_positions(wl * u.AA, lam * u.AA)
    keep = np.isfinite(xl)
    if not keep.any():
        raise ValueError(f"no line falls inside {lam.min():g}-{lam.max():g} Angstrom")
    wl, inten, xl = wl[keep], inten[keep], xl[keep]
    sensor.check_covers(wl.min() * u.AA, wl.max() * u.AA, what="line list")
    n_rows, profile, centre, sigma = _trace_profile(n_rows, trace_center, trace_sigma)
    x = np.arange(lam.size, dtype=float)
    share = _pixel_integrated_psf(x[None, :], xl[:, None], sigma_psf)  # (n_lines, n)
    columns = sensor.bayer_qe_colors()
    qe_lines = {letter: sensor.evaluate_angstrom(wl, [col])[0][0]
                for letter, col in columns.items()}
    per_colour = {letter: (inten * q) @ share for letter, q in qe_lines.items()}
    peak = max(float(np.max(v)) for v in per_colour.values()) * float(profile.max())
    scale = positive_float(fill_fraction, "fill_fraction") * detector.well_depth / peak
    expected = _mosaic({letter: line * scale for letter, line in per_colour.items()}, profile,
                       pattern, dispersion_axis)
    data = _record(expected, detector, gen, pedestal)
    meta = _frame_meta(pattern, detector, pedestal, exptime, "ARC", "simulated arc lamp")
    return SimulatedFrame(ccd=CCDData(data, unit="adu", meta=meta), wavelength=lam * u.AA,
                          profile=profile, photons=(inten @ share) * scale,
                          trace_rows=_trace_slice(centre, sigma, n_rows), pattern=pattern,
                          dispersion_axis=dispersion_axis)
