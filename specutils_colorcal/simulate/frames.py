"""Raw Bayer frames with true pixel geometry: a broadband lamp, and an arc lamp.

* `simulate_bayer_frame` - a raw colour-filter-array mosaic with a Gaussian
  cross-dispersion profile, every pixel sampling the wavelength of its own column
  (or row), returned as `~astropy.nddata.CCDData` with the FITS keywords that colour
  cameras write;
* `simulate_arc_frame` - a raw mosaic of an emission-line lamp, each pixel integrating
  the lines' PSF at its own position (for sensor characterisation).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_wavelength_angstrom, positive_float
from ..detector import Detector
from ..lamps.photons import lamp_photons
from ._common import (frame_meta, make_rng, mosaic, mosaic_geometry, record, trace_profile,
                      trace_slice)
from ..lamps.photons import source_photons
from .effects import (Imperfections, apply_crosstalk, color_response_field, color_shifts,
                      compress, defect_field, scattered_light_field, second_order_light, sky_field,
                      zero_order_field)

__all__ = ["SimulatedFrame", "simulate_bayer_frame", "line_positions", "simulate_arc_frame"]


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
    trace_center: np.ndarray | None = None
    imperfections: Imperfections | None = None


def simulate_bayer_frame(sensor, wavelength, detector: Detector | None = None, *,
                         pattern: str = "RGGB", n_rows: int = 64, trace_center=None,
                         trace_sigma=None, temperature=6000 * u.K, fill_fraction: float = 0.9,
                         lamp_spectrum=None, dispersion_axis: int = 1, exptime=1.0 * u.s,
                         pixel_response=None, pedestal: float = 100.0,
                         imperfections: Imperfections | None = None, rng=None,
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
    trace_center : float, array or callable, optional
        Profile centre (default the middle row): one value, one per column, or a
        function of the column index (a tilted or curved trace).
    trace_sigma : float, optional
        Gaussian sigma of the profile in pixels (default ``n_rows / 8``, capped at 8).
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
        values where the signal is below the read noise). A low pedestal lets the ADC
        clip the noise at 0.
    imperfections : `~specutils_colorcal.simulate.Imperfections`, optional
        Residual offset, scattered light, hot pixels, cosmic rays, crosstalk, a
        non-linear well, colour curves shifted with the column, second-order light and
        a per-colour pixel response along the dispersion (see
        `specutils_colorcal.simulate.effects`). A sensor with a position term
        (`SensorResponse.position <specutils_colorcal.SensorResponse.position>`) shifts
        its curves column by column too.
    rng, seed :
        Randomness (give one).
    noise : bool
        False: expected ADU, no noise, no rounding (imperfections other than the
        residual offset, scattered light, crosstalk, non-linearity and the per-colour
        response, which is then one fixed draw, are noise and need it).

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

    gen = make_rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    pattern, lam = mosaic_geometry(pattern, dispersion_axis, wavelength)
    sensor.check_covers(lam.min() * u.AA, lam.max() * u.AA, what="simulated solution")
    n_rows, profile, centre, sigma = trace_profile(n_rows, trace_center, trace_sigma,
                                                   lam.size)
    # The brightest pixel sits at the profile's largest sampled value, which is below 1
    # when the centre falls between rows (e.g. an even number of rows).
    photons = lamp_photons(lam * u.AA, sensor, detector, temperature=temperature,
                           fill_fraction=fill_fraction, lamp_spectrum=lamp_spectrum,
                           peak_profile=float(np.min(profile.max(axis=0))))
    columns = sensor.bayer_qe_colors()
    effects = Imperfections() if imperfections is None else imperfections
    shifts = color_shifts(sensor, effects.color_shift, lam.size)
    # Expected electrons: photons(x) * profile(r) * QE_{label(r, x)}(λ(x) - shift(x)).
    along = {letter: _qe_at(sensor, lam - shifts.get(col, 0.0), col) * photons
             for letter, col in columns.items()}
    if effects.second_order:  # + the light of λ/2 of the grating's second order
        ratio = (source_photons(lam / 2.0, temperature, lamp_spectrum)
                 / source_photons(lam, temperature, lamp_spectrum))
        extra = second_order_light(sensor, lam, photons, effects.second_order, ratio,
                                   effects.order_filter)
        along = {letter: along[letter] + extra[letter] for letter in along}
    expected = mosaic(along, profile, pattern, dispersion_axis)
    shape = expected.shape
    if pixel_response is not None:
        response = np.asarray(pixel_response, dtype=float)
        if response.shape != shape:
            raise ValueError(f"pixel_response has shape {response.shape}, the frame {shape}")
        expected = expected * response
    expected, response = _imperfect(expected, effects, sensor, lam, photons, pattern,
                                    dispersion_axis, detector, gen, centre)
    data = record(expected, detector, gen, pedestal, response) + effects.offset
    meta = frame_meta(pattern, detector, pedestal, exptime, "LIGHT", "simulated broadband lamp")
    if effects.declare_linearity_limit:
        meta["LINLIMIT"] = effects.linear_fraction * detector.well_depth / detector.gain
    centres = np.broadcast_to(centre, (lam.size,)).astype(float)
    return SimulatedFrame(ccd=CCDData(data, unit="adu", meta=meta), wavelength=lam * u.AA,
                          profile=profile, photons=photons,
                          trace_rows=trace_slice(centre, sigma, n_rows), pattern=pattern,
                          dispersion_axis=dispersion_axis, trace_center=centres,
                          imperfections=imperfections)


def _qe_at(sensor, lam, column):
    """``column``'s QE at the wavelengths ``lam`` (Å), refusing any outside the table."""
    qe = sensor.evaluate_angstrom(lam, [column])[0][0]
    if not np.all(np.isfinite(qe)):
        lo, hi = sensor.wavelength_range.to_value(u.AA)
        raise ValueError(f"the colour shift moves the curve {column!r} off the sensor table "
                         f"({lo:g}-{hi:g} Angstrom) at some column; use a smaller shift or "
                         "a table reaching further")
    return qe


def _tint(expected, sensor, lam, photons, pattern, dispersion_axis):
    """Each pixel's colour weight for diffuse light: its colour's mean QE x photons over
    the lamp (peak 1)."""
    columns = sensor.bayer_qe_colors()
    weight = {letter: np.full(lam.size, float(np.mean(
        sensor.evaluate_angstrom(lam, [col])[0][0] * photons)))
        for letter, col in columns.items()}
    tint = mosaic(weight, np.ones(expected.shape[0 if dispersion_axis == 1 else 1]),
                  pattern, dispersion_axis)
    return tint / tint.max()


def _slitless(expected, effects, tint, dispersion_axis, centre):
    """The sky and the zero-order image of a slitless frame added (electrons)."""
    peak = float(expected.max())
    along = expected if dispersion_axis == 1 else expected.T
    weight = tint if dispersion_axis == 1 else tint.T
    extra = np.zeros(along.shape)
    if effects.sky:
        extra += sky_field(along.shape, effects.sky * peak, effects.sky_gradient, weight)
    zero = effects.zero_order
    if zero is not None:
        at = np.broadcast_to(centre, (along.shape[1],))
        row = float(np.interp(zero.column, np.arange(at.size), at)) + zero.offset
        extra += zero_order_field(along.shape, zero.peak * peak, zero.column, row,
                                  zero.sigma, weight)
    return expected + (extra if dispersion_axis == 1 else extra.T)


def _imperfect(expected, effects, sensor, lam, photons, pattern, dispersion_axis, detector,
               gen, centre):
    """Expected electrons with the imperfections added, and the well's response."""
    if not effects.any:
        return expected, None
    # One independent stream per effect, so switching one on leaves the others' draws
    # (the first three children of spawn(4) are those spawn(3) gave)
    children = gen.bit_generator.seed_seq.spawn(4) if gen is not None else [0, 1, 2, 3]
    scatter_rng, hot_rng, cosmic_rng, response_rng = (np.random.default_rng(c)
                                                      for c in children)
    if effects.crosstalk:
        expected = apply_crosstalk(expected, effects.crosstalk)
    slitless = bool(effects.sky) or effects.zero_order is not None
    if effects.scattered_light or slitless:
        tint = _tint(expected, sensor, lam, photons, pattern, dispersion_axis)
    if slitless:
        expected = _slitless(expected, effects, tint, dispersion_axis, centre)
    if effects.scattered_light:
        expected = expected + scattered_light_field(
            expected.shape, effects.scattered_light * float(expected.max()),
            tint, scatter_rng)
    if effects.color_response:  # an unflattened per-colour response: all the light
        n = lam.size
        factors = color_response_field(n, ("R", "G1", "G2", "B"), effects.color_response,
                                       effects.color_response_scale, response_rng)
        expected = expected * mosaic(factors, np.ones(expected.size // n), pattern,
                                     dispersion_axis)
    if effects.hot_pixels or effects.cosmic_rays:
        if gen is None:
            raise ValueError("hot pixels and cosmic rays are noise: simulate with noise=True")
        hot, _ = defect_field(expected.shape, effects.hot_pixels, 0, hot_rng)
        _, cosmic = defect_field(expected.shape, 0, effects.cosmic_rays, cosmic_rng)
        expected = expected + hot + cosmic
    if not effects.nonlinearity:
        return expected, None
    well, loss, knee = detector.well_depth, effects.nonlinearity, effects.linear_fraction
    return expected, lambda electrons: compress(electrons, well, loss, knee)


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

    gen = make_rng(rng, seed) if noise else None
    detector = Detector() if detector is None else detector
    pattern, lam = mosaic_geometry(pattern, dispersion_axis, wavelength)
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
    n_rows, profile, centre, sigma = trace_profile(n_rows, trace_center, trace_sigma)
    x = np.arange(lam.size, dtype=float)
    share = _pixel_integrated_psf(x[None, :], xl[:, None], sigma_psf)  # (n_lines, n)
    columns = sensor.bayer_qe_colors()
    # a line seen at x_l through curves shifted there by the sensor's position term
    shifts = color_shifts(sensor, None, lam.size)
    xs = np.arange(lam.size, dtype=float)
    qe_lines = {letter: _qe_at(sensor, wl - np.interp(xl, xs, shifts[col]) if col in shifts
                               else wl, col) for letter, col in columns.items()}
    per_colour = {letter: (inten * q) @ share for letter, q in qe_lines.items()}
    peak = max(float(np.max(v)) for v in per_colour.values()) * float(profile.max())
    scale = positive_float(fill_fraction, "fill_fraction") * detector.well_depth / peak
    expected = mosaic({letter: line * scale for letter, line in per_colour.items()}, profile,
                      pattern, dispersion_axis)
    data = record(expected, detector, gen, pedestal)
    meta = frame_meta(pattern, detector, pedestal, exptime, "ARC", "simulated arc lamp")
    return SimulatedFrame(ccd=CCDData(data, unit="adu", meta=meta), wavelength=lam * u.AA,
                          profile=profile, photons=(inten @ share) * scale,
                          trace_rows=trace_slice(centre, sigma, n_rows), pattern=pattern,
                          dispersion_axis=dispersion_axis)
