"""The spectrum that comes with a solution: the flux the forward fit profiled at every pixel.

The per-position forward fit (`specutils_colorcal.fit.forward`) estimates, beside
λ(x), the flux ``A(x)`` reaching every pixel along the dispersion: the counts of a
column's colour samples divided by their responses at the fitted λ(x). One fit thus
gives both the wavelength solution and the extracted, colour-corrected 1-D spectrum
of the source - a lamp, or the star of a science exposure (self-calibration).

Unit: **electrons per unit response**, per pixel along the dispersion: the fit's
``A(x)``, what a sample holding the whole profile (share 1) would collect at unit
response. For a Bayer frame a sample is one colour row of the trace window (the
pixels of one row parity, about half the trace's light); in sequential-filter mode,
one filter frame's trace window. With a response that is an absolute QE (pixel plus
filter, 0-1) this is the number of photons that reached the filters; with a relative
response it is on that response's scale. The 1-sigma
uncertainty is the photon and read noise of the column's samples at the fitted λ(x)
(the λ error is not in it: it is the solution's covariance). Pixels without two usable
colour samples (saturated, masked, outside the trace) are NaN and masked.

`SpectrumMixin` gives `~specutils_colorcal.ColorWavelengthSolution` its
``spectrum()`` and ``spectrum_flux``.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .adapters import apply_to_spectrum

__all__ = ["SpectrumMixin", "flux_per_pixel"]


def flux_per_pixel(x, flux, flux_sigma, n_pixels: int, gain: float):
    """Per-pixel flux and sigma (Quantities in electrons) from a fit's per-column flux.

    Parameters
    ----------
    x : array-like, shape (n,)
        Pixel index of every fitted column (each pixel at most once).
    flux, flux_sigma : array-like, shape (n,)
        `~specutils_colorcal.fit.result.FitResult.flux` and ``flux_sigma``, in counts
        per unit response.
    n_pixels : int
        Pixels along the dispersion.
    gain : float
        Electrons per count of the samples (`~specutils_colorcal.fit.samples.Samples.gain`).

    Returns
    -------
    (`~astropy.units.Quantity`, `~astropy.units.Quantity`)
        Flux and 1-sigma uncertainty at every pixel ``0 .. n_pixels - 1``, NaN where
        no column was fitted or its flux is not usable.

    Examples
    --------
    >>> from specutils_colorcal.solution.spectrum import flux_per_pixel
    >>> f, s = flux_per_pixel([0, 1, 3], [10.0, 12.0, 0.0], [1.0, 1.0, float("nan")], 4,
    ...                       gain=2.0)
    >>> f
    <Quantity [20., 24., nan, nan] electron>
    """
    xi = np.asarray(x, dtype=float)
    idx = np.rint(xi).astype(int)
    if np.any(np.abs(xi - idx) > 1e-9) or np.any((idx < 0) | (idx >= n_pixels)) \
            or np.unique(idx).size != idx.size:
        raise ValueError("flux_per_pixel needs each column at a distinct integer pixel "
                         f"0 .. {n_pixels - 1}")
    f = np.asarray(flux, dtype=float) * float(gain)
    s = np.asarray(flux_sigma, dtype=float) * float(gain)
    usable = np.isfinite(f) & np.isfinite(s) & (s > 0)
    out_f = np.full(n_pixels, np.nan)
    out_s = np.full(n_pixels, np.nan)
    out_f[idx[usable]] = f[usable]
    out_s[idx[usable]] = s[usable]
    return out_f * u.electron, out_s * u.electron


def _check_arrays(flux, sigma, n_pixels: int):
    if flux is None and sigma is None:
        return None
    if flux is None or sigma is None:
        raise TypeError("give the spectrum's flux and uncertainty together: "
                        "spectrum=(flux, uncertainty)")
    for name, value in (("the spectrum's flux", flux), ("its uncertainty", sigma)):
        if not isinstance(value, u.Quantity):
            raise TypeError(f"{name} must be a Quantity (e.g. in electron), got "
                            f"{type(value).__name__}")
        if value.shape != (n_pixels,):
            raise ValueError(f"{name} must have one value per pixel, shape ({n_pixels},), "
                             f"got {value.shape}")
    try:
        sig = sigma.to(flux.unit)
    except u.UnitConversionError:
        raise u.UnitsError(f"the spectrum's uncertainty has unit {sigma.unit}, which cannot "
                           f"be converted to the flux unit {flux.unit}") from None
    f = np.array(flux.value, dtype=float)
    s = np.array(sig.value, dtype=float)
    bad = ~(np.isfinite(f) & np.isfinite(s))
    if np.any(s[~bad] < 0):
        raise ValueError("the spectrum's uncertainty has negative values")
    f[bad], s[bad] = np.nan, np.nan
    return f * flux.unit, s * flux.unit


class SpectrumMixin:
    """The source spectrum of a `~specutils_colorcal.ColorWavelengthSolution`.

    The solution stores it with ``_set_spectrum`` (see the module documentation for
    its unit and uncertainty).
    """

    _spectrum_data = None

    def _set_spectrum(self, flux, sigma) -> None:
        self._spectrum_data = _check_arrays(flux, sigma, self.n_pixels)

    def _spectrum_equal(self, other) -> bool:
        mine, theirs = self._spectrum_data, other._spectrum_data
        if mine is None or theirs is None:
            return mine is None and theirs is None
        return all(a.unit == b.unit and np.array_equal(a.value, b.value, equal_nan=True)
                   for a, b in zip(mine, theirs))

    @property
    def has_spectrum(self) -> bool:
        """Whether the solution carries the source spectrum (forward fits do)."""
        return self._spectrum_data is not None

    @property
    def spectrum_flux(self):
        """``(flux, uncertainty)`` per pixel (Quantity copies), or None.

        NaN where the fit had no usable flux.
        """
        if self._spectrum_data is None:
            return None
        return tuple(q.copy() for q in self._spectrum_data)

    def spectrum(self, linear: bool = False, *, step=None):
        """The source's 1-D spectrum on this solution's gwcs (or on a linear grid).

        The flux the forward fit profiled at every pixel (electrons per unit response,
        see `specutils_colorcal.solution.spectrum`), with its photon and read noise as
        a `~astropy.nddata.StdDevUncertainty`; pixels without a usable flux are NaN
        and masked.

        Parameters
        ----------
        linear : bool
            Resample onto a linear wavelength grid, flux-conserving (a density, electrons
            per unit response per Å; `~specutils_colorcal.solution.linear.resample_linear`),
            for `~specutils_colorcal.solution.linear.write_linear_fits` and the amateur
            tools and databases (ISIS, BASS, VSpec, BeSS).
        step : `~astropy.units.Quantity`, optional
            The linear grid's step (default the mean dispersion).

        Returns
        -------
        `~specutils.Spectrum`
            A new spectrum; its spectral axis is `gwcs` (wavelength in Å), or the
            linear grid with ``meta["wavelength_uncertainty"]``.

        Raises
        ------
        ValueError
            If the solution holds no spectrum (the paper's estimator, a stack of
            frames, or a solution file written before format version 2).

        Examples
        --------
        >>> import numpy as np
        >>> import astropy.units as u
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(
        ...     models.Polynomial1D(1, c0=5000.0, c1=2.0), np.eye(2) * 1e-6, n_pixels=4,
        ...     spectrum=([100.0, 90.0, np.nan, 110.0] * u.electron,
        ...               [10.0, 9.5, np.nan, 10.5] * u.electron))
        >>> spec = sol.spectrum()
        >>> spec.spectral_axis.to_value(u.AA), spec.mask
        (array([5000., 5002., 5004., 5006.]), array([False, False,  True, False]))
        >>> spec.uncertainty.array
        array([10. ,  9.5,  nan, 10.5])
        >>> sol.spectrum(linear=True, step=3 * u.AA).flux
        <Quantity [48.33333333,         nan] electron / Angstrom>
        """
        from astropy.nddata import StdDevUncertainty
        from specutils import Spectrum

        if self._spectrum_data is None:
            raise ValueError(
                "this solution holds no spectrum: only forward fits of a single exposure "
                "carry one (not method='paper', not a stack of frames, not solution "
                "files of format version 1); fit the frame again")
        flux, sigma = self._spectrum_data
        if linear:
            from .linear import resample_linear

            return resample_linear(self, flux, sigma, step=step,
                                   meta={"source": str(self.meta.get("input", ""))})
        if step is not None:
            raise ValueError("step= is the step of the linear grid: give linear=True")
        pixels = Spectrum(flux=flux.copy(),
                          uncertainty=StdDevUncertainty(sigma.value.copy(), unit=flux.unit),
                          mask=~np.isfinite(flux.value),
                          meta={"flux_unit": "electrons per unit response per pixel, one "
                                             "colour row of the trace",
                                "source": str(self.meta.get("input", ""))})
        return apply_to_spectrum(self.gwcs, self.n_pixels, pixels)
