"""1-D spectra on a linear wavelength grid, as ISIS, BASS, VSpec, specinti and the
BeSS / ARAS databases read them.

A colour solution gives every pixel its own wavelength, on a grid that is not linear.
`resample_linear` puts a per-pixel spectrum on a linear grid (``step`` Å, by default
the mean dispersion), flux-conserving: the pixel's counts are spread as a density over
its wavelength interval (edges half-way between pixel centres) and
`specutils.manipulation.FluxConservingResampler` averages that density over every output
bin, so the integral of the flux over any interval is kept (to the share of an output
bin cut at its ends). The resampler propagates the 1-sigma uncertainty of independent
pixels (output variance ``sum(p_i² σ_i²) / (sum p_i)²`` with ``p_i`` the overlaps;
neighbouring output bins that share a pixel are correlated, which it does not record).
The flux is then a **density** (the input's unit per Å). The wavelength's own 1-sigma
uncertainty at every output bin is the solution's at the pixel position of the bin's
wavelength (the total uncertainty when the sensor file is characterised, else the
statistical one).

`write_linear_fits` writes the 1-D FITS image those tools take: the flux in the primary
HDU with ``CRVAL1``, ``CDELT1``, ``CRPIX1 = 1``, ``CTYPE1 = 'Wavelength'``, ``CUNIT1 =
'Angstrom'`` (the BeSS convention; `astropy.wcs` reads it as a linear axis in Å), the
flux uncertainty in an image extension ``STD`` (the name specutils' ``wcs1d-fits`` reader
takes as a standard deviation) and the wavelength uncertainty in ``WAVEUNC`` (Å).
`bess_keywords` fills the observation keywords of the BeSS format (specification 1.3,
annex B):

========  ===============================================  ============================
keyword   from                                             option of ``colorcal apply``
========  ===============================================  ============================
OBJNAME   ``objname``, else the header's OBJNAME, OBJECT   ``--object``
DATE-OBS  the header (start of the first exposure)
MJD-OBS   its MJD (the header's, or computed)
DATE-END  the header (a stack: its last exposure's time)
MJD-END   its MJD
EXPTIME   ``exptime``, else the header (a stack: the sum)  ``--exptime``
OBSERVER  ``observer``, else the header                    ``--observer``
BSS_INST  ``instrument``, else the header's BSS_INST, or   ``--instrument``
          TELESCOP + INSTRUME + DETNAM
BSS_SITE  ``site``, else the header's BSS_SITE, SITENAME   ``--site-name``
          or OBSERVAT
BSS_LAT   the header's SITELAT
BSS_LONG  the header's SITELONG, in 0-360 (east)
BSS_ELEV  the header's SITEELEV
BSS_VHEL  0: the wavelengths are topocentric, no
          heliocentric correction applied (the database
          computes the one still to apply, BSS_RQVH)
RA, DEC,  the header, when present
EQUINOX
========  ===============================================  ============================

BeSS refuses a spectrum without an object, a date and exposure, an observer, an
instrument, a site; a `~specutils_colorcal.exceptions.ColorCalWarning` names the
keywords still missing and the option that sets each. Texts are ASCII, at most 40
characters.
"""

from __future__ import annotations

import os
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.io import fits
from astropy.nddata import StdDevUncertainty
from astropy.time import Time

from .._utils.files import atomic_output
from .._utils.warn import warn
from .adapters import inverse_grid

__all__ = ["LINEAR_CTYPE", "linear_grid", "resample_linear", "write_linear_fits",
           "bess_keywords", "BESS_REQUIRED"]

#: CTYPE1 of the BeSS format (astropy.wcs: a linear axis in CUNIT1).
LINEAR_CTYPE = "Wavelength"

#: The BeSS keywords whose absence gets a spectrum refused, and the option setting each.
BESS_REQUIRED = {"OBJNAME": "--object", "DATE-OBS": "the frame's DATE-OBS",
                 "EXPTIME": "--exptime", "OBSERVER": "--observer",
                 "BSS_INST": "--instrument", "BSS_SITE": "--site-name"}
_TEXT_LIMIT = 40


def _edges(centres: np.ndarray) -> np.ndarray:
    """Bin edges half-way between increasing ``centres`` (the ends mirrored), as
    `specutils.SpectralAxis.bin_edges` has them."""
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def linear_grid(centres, *, step=None) -> u.Quantity:
    """The centres of a linear grid inside the bins of increasing pixel wavelengths
    ``centres`` (Å): ``step`` apart (a Quantity; default the mean dispersion), the first
    and last bins wholly inside.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.solution.linear import linear_grid
    >>> linear_grid([5000.0, 5002.0, 5004.5, 5007.0] * u.AA, step=2.5 * u.AA)
    <Quantity [5000.25, 5002.75, 5005.25] Angstrom>
    """
    lam = u.Quantity(centres, u.AA).value
    edges = _edges(lam)
    if step is None:
        width = (lam[-1] - lam[0]) / (lam.size - 1)
    else:
        if not isinstance(step, u.Quantity):
            raise TypeError(f"step must be a Quantity (e.g. 2.5 * u.AA), got {step!r}")
        try:
            width = float(step.to_value(u.AA))
        except u.UnitConversionError:
            raise u.UnitsError(f"step has unit {step.unit}, which cannot be converted to "
                               "Angstrom") from None
        if not np.isfinite(width) or width <= 0:
            raise ValueError(f"step must be a positive wavelength, got {step}")
    n = int(np.floor((edges[-1] - edges[0]) / width * (1 + 1e-12)))
    if n < 2:
        raise ValueError(f"a step of {width:g} Angstrom leaves fewer than 2 bins in "
                         f"{edges[0]:.3f} .. {edges[-1]:.3f} Angstrom; give a smaller step")
    return (edges[0] + width * (np.arange(n) + 0.5)) * u.AA


def _wavelength_sigma(solution, grid: np.ndarray):
    """(the solution's wavelength uncertainty at each grid wavelength's pixel, its kind)."""
    x = inverse_grid(solution.n_pixels)
    lam = np.asarray(solution.wavelength(x).to_value(u.AA))
    order = np.argsort(lam)
    where = np.interp(grid, lam[order], x[order])
    try:
        return solution.wavelength_uncertainty(where, kind="total"), "total"
    except ValueError:  # the sensor is uncharacterised: no systematic part is known
        return solution.wavelength_uncertainty(where), "statistical"


def resample_linear(solution, flux, uncertainty=None, *, step=None, meta=None):
    """A per-pixel spectrum on a linear wavelength grid, flux-conserving.

    Parameters
    ----------
    solution : `~specutils_colorcal.ColorWavelengthSolution`
        The wavelength of every pixel.
    flux : `~astropy.units.Quantity`, shape (n_pixels,)
        Counts (or any flux) per pixel; NaN where unusable.
    uncertainty : `~astropy.units.Quantity` or array, optional
        Its 1-sigma uncertainty (in the flux unit).
    step : `~astropy.units.Quantity`, optional
        The grid's step; default the mean dispersion.
    meta : dict, optional
        Copied into the result's meta.

    Returns
    -------
    `~specutils.Spectrum`
        Flux density (the flux unit per Å) on the grid, a
        `~astropy.nddata.StdDevUncertainty`, NaN and masked where an output bin
        overlaps an unusable pixel; ``meta["wavelength_uncertainty"]`` (Å, per bin) and
        ``meta["wavelength_uncertainty_kind"]``.

    Examples
    --------
    >>> import numpy as np
    >>> import astropy.units as u
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.solution import ColorWavelengthSolution
    >>> from specutils_colorcal.solution.linear import resample_linear
    >>> sol = ColorWavelengthSolution(models.Polynomial1D(2, c0=5000.0, c1=2.0, c2=0.01),
    ...                               np.eye(3) * 1e-8, n_pixels=50)
    >>> spec = resample_linear(sol, np.full(50, 100.0) * u.electron, step=2.5 * u.AA)
    >>> spec.spectral_axis[:2], spec.flux.unit
    (<SpectralAxis [5000.245, 5002.745] Angstrom>, Unit("electron / Angstrom"))
    >>> total = np.nansum(spec.flux.value) * 2.5   # the counts of the pixels covered
    >>> bool(abs(total - 100.0 * (spec.spectral_axis.size * 2.5)
    ...      / np.mean(sol.dispersion().value)) < 0.05 * total)
    True
    """
    from astropy.nddata import VarianceUncertainty
    from specutils import Spectrum
    from specutils.manipulation import FluxConservingResampler

    if not isinstance(flux, u.Quantity):
        raise TypeError(f"flux must be a Quantity (e.g. in electron), got "
                        f"{type(flux).__name__}")
    n = solution.n_pixels
    if flux.shape != (n,):
        raise ValueError(f"flux must have one value per pixel of the solution, shape "
                         f"({n},), got {flux.shape}")
    lam = np.asarray(solution.wavelength().to_value(u.AA))
    order = np.argsort(lam)
    lam = lam[order]
    width = np.diff(_edges(lam))
    density = np.asarray(flux.value, float)[order] / width
    sigma = None
    if uncertainty is not None:
        sigma = np.asarray(u.Quantity(uncertainty, flux.unit).value
                           if isinstance(uncertainty, u.Quantity) else uncertainty, float)
        if sigma.shape != (n,):
            raise ValueError(f"uncertainty must have shape ({n},), got {sigma.shape}")
        sigma = sigma[order] / width
        bad = ~np.isfinite(sigma) | (sigma <= 0)
        density = np.where(bad, np.nan, density)
        sigma = np.where(bad, np.nan, sigma)
    unit = flux.unit / u.AA
    grid = linear_grid(lam * u.AA, step=step)
    pixels = Spectrum(flux=density * unit, spectral_axis=lam * u.AA,
                      uncertainty=None if sigma is None
                      else VarianceUncertainty(sigma**2 * unit**2))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = FluxConservingResampler(extrapolation_treatment="nan_fill")(pixels, grid)
        values = np.asarray(out.flux.value, float)
        err = None if out.uncertainty is None else np.sqrt(
            1.0 / np.asarray(out.uncertainty.array, float))
    bad = ~np.isfinite(values) | (err is not None and ~np.isfinite(err))
    values[bad] = np.nan
    lam_sigma, kind = _wavelength_sigma(solution, grid.value)
    info = dict(meta or {})
    info["wavelength_uncertainty"] = lam_sigma
    info["wavelength_uncertainty_kind"] = kind
    return Spectrum(flux=values * unit, spectral_axis=grid,
                    uncertainty=None if err is None else StdDevUncertainty(
                        np.where(bad, np.nan, err) * unit),
                    mask=bad, meta=info)


def _text(value, key: str, *, strict: bool) -> str:
    text = " ".join(str(value).split())
    if not text.isascii():
        if strict:
            raise ValueError(f"{key} {value!r} has non-ASCII characters; BeSS takes ASCII")
        text = text.encode("ascii", "replace").decode("ascii")
    if len(text) > _TEXT_LIMIT:
        if strict:
            raise ValueError(f"{key} {value!r} is longer than {_TEXT_LIMIT} characters, "
                             "the BeSS limit; shorten it")
        text = text[:_TEXT_LIMIT]
    return text


def bess_keywords(header=None, *, objname: str | None = None, observer: str | None = None,
                  site: str | None = None, instrument: str | None = None,
                  exptime: float | None = None) -> fits.Header:
    """The BeSS observation keywords of a spectrum from its frame's ``header`` and the
    values given (see the module's table); a warning names the required ones missing.

    Examples
    --------
    >>> from specutils_colorcal.solution.linear import bess_keywords
    >>> h = bess_keywords({"OBJECT": "gam Cas", "DATE-OBS": "2024-10-01T21:00:00",
    ...                    "EXPTIME": 120.0, "TELESCOP": "C8", "INSTRUME": "Alpy 600"},
    ...                   observer="A. Observer", site="Home observatory")
    >>> h["OBJNAME"], h["BSS_INST"], h["BSS_VHEL"]
    ('gam Cas', 'C8 Alpy 600', 0.0)
    """
    src = fits.Header() if header is None else header
    get = src.get
    out = fits.Header()
    name = objname if objname is not None else get("OBJNAME", get("OBJECT"))
    if name is not None:
        out["OBJNAME"] = (_text(name, "OBJNAME", strict=objname is not None),
                          "object observed")
    for key, mjd_key in (("DATE-OBS", "MJD-OBS"), ("DATE-END", "MJD-END")):
        if get(key) is None:
            continue
        out[key] = (str(get(key)), "UTC, start of the first exposure"
                    if key == "DATE-OBS" else "UTC, the last exposure")
        mjd = get(mjd_key)
        if not isinstance(mjd, (int, float)) or isinstance(mjd, bool):
            try:  # written, so that a FITS WCS reader need not fix the header
                mjd = Time(str(get(key)), scale="utc").mjd
            except ValueError:
                mjd = None
        if mjd is not None:
            out[mjd_key] = (float(mjd), f"[d] MJD of {key}")
    total = exptime if exptime is not None else get("EXPTIME")
    if total is not None:
        out["EXPTIME"] = (float(total), "[s] total exposure")
    who = observer if observer is not None else get("OBSERVER")
    if who is not None:
        out["OBSERVER"] = (_text(who, "OBSERVER", strict=observer is not None), "observer")
    kit = instrument if instrument is not None else get("BSS_INST")
    if kit is None:
        parts = [str(get(k)).strip() for k in ("TELESCOP", "INSTRUME", "DETNAM") if get(k)]
        kit = " ".join(parts) or None
    if kit is not None:
        out["BSS_INST"] = (_text(kit, "BSS_INST", strict=instrument is not None),
                           "instrument")
    where = site if site is not None else next(
        (get(k) for k in ("BSS_SITE", "SITENAME", "OBSERVAT") if get(k)), None)
    if where is not None:
        out["BSS_SITE"] = (_text(where, "BSS_SITE", strict=site is not None),
                           "observation site")
    for key, target, comment in (("SITELAT", "BSS_LAT", "[deg] site latitude"),
                                 ("SITELONG", "BSS_LONG", "[deg] site longitude, east"),
                                 ("SITEELEV", "BSS_ELEV", "[m] site elevation")):
        value = get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[target] = (float(value) % 360.0 if key == "SITELONG" else float(value),
                           comment)
    out["BSS_VHEL"] = (0.0, "[km/s] heliocentric correction applied: none")
    for key in ("RA", "DEC", "EQUINOX"):
        if isinstance(get(key), (int, float)) and not isinstance(get(key), bool):
            out[key] = float(get(key))
    missing = [k for k in BESS_REQUIRED if k not in out]
    if missing:
        warn("the spectrum lacks the BeSS keyword(s) " + ", ".join(
            f"{k} ({BESS_REQUIRED[k]})" for k in missing) + "; BeSS refuses it without them")
    return out


def write_linear_fits(spectrum, path: str | os.PathLike, *, header=None,
                      overwrite: bool = False) -> Path:
    """Write a spectrum on a linear grid (`resample_linear`) as a 1-D FITS image.

    Parameters
    ----------
    spectrum : `~specutils.Spectrum`
        On a linear grid in a wavelength unit (the grid is checked).
    path : str or os.PathLike
        Written atomically.
    header : `~astropy.io.fits.Header`, optional
        Keywords added to the primary header (e.g. `bess_keywords`).
    overwrite : bool

    Returns
    -------
    pathlib.Path
        Primary HDU: the flux with ``CRVAL1``, ``CDELT1``, ``CRPIX1``, ``CTYPE1``,
        ``CUNIT1``, ``BUNIT``; ``STD``: its 1-sigma uncertainty; ``WAVEUNC``: the
        wavelength's 1-sigma uncertainty in Å (when the spectrum's meta has it).
    """
    lam = spectrum.spectral_axis.to_value(u.AA)
    step = (lam[-1] - lam[0]) / (lam.size - 1)
    if lam.size < 2 or not np.allclose(np.diff(lam), step, rtol=0, atol=1e-9 * abs(lam[-1])):
        raise ValueError("the spectrum is not on a linear wavelength grid; resample it "
                         "with resample_linear (solution.spectrum(linear=True))")
    primary = fits.Header()
    primary["CRVAL1"] = (float(lam[0]), "[Angstrom] wavelength at CRPIX1")
    primary["CDELT1"] = (float(step), "[Angstrom] step of the linear grid")
    primary["CRPIX1"] = (1.0, "reference pixel (1-based)")
    primary["CTYPE1"] = (LINEAR_CTYPE, "axis type")
    primary["CUNIT1"] = ("Angstrom", "wavelength unit")
    primary["BUNIT"] = (spectrum.flux.unit.to_string(), "flux density unit")
    if header is not None:
        structural = ("", "SIMPLE", "BITPIX", "NAXIS", "NAXIS1", "EXTEND")
        for card in header.cards:
            if card.keyword not in primary and card.keyword not in structural:
                primary.append(card)
    hdus = [fits.PrimaryHDU(np.asarray(spectrum.flux.value, np.float64), primary)]
    if spectrum.uncertainty is not None:
        std = spectrum.uncertainty.represent_as(StdDevUncertainty)
        hdus.append(fits.ImageHDU(np.asarray(std.array, np.float64), name="STD"))
        hdus[-1].header["BUNIT"] = primary["BUNIT"]
    lam_sigma = (spectrum.meta or {}).get("wavelength_uncertainty")
    if lam_sigma is not None:
        hdus.append(fits.ImageHDU(np.asarray(u.Quantity(lam_sigma, u.AA).value, np.float64),
                                  name="WAVEUNC"))
        hdus[-1].header["BUNIT"] = ("Angstrom", "1-sigma wavelength uncertainty")
        hdus[-1].header["UNCKIND"] = (str(spectrum.meta.get(
            "wavelength_uncertainty_kind", "statistical")), "statistical or total")
    with atomic_output(path, overwrite=overwrite) as tmp:
        fits.HDUList(hdus).writeto(tmp, checksum=True)
    return Path(path)
