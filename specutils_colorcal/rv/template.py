"""RV templates: reading any 1-D spectrum, continuum normalisation, interpolation.

* `read_template` - a 1-D spectrum file through specutils' readers (a tabular FITS,
  a 1-D image with a spectral WCS, or any format specutils identifies); a FITS table
  whose flux column specutils cannot identify (e.g. a dimensionless, already
  normalised flux) is read again with the columns named;
* `normalize_continuum` - the spectrum divided by its upper continuum: a Chebyshev
  polynomial fitted with astropy's `~astropy.modeling.fitting.FittingWithOutlierRemoval`
  and an asymmetric sigma clip that rejects the absorption lines;
* `Template` - a normalised template as a cubic spline (scipy's
  `~scipy.interpolate.make_interp_spline`) with its derivative, optionally broadened
  to the spectrograph's resolution first (specutils'
  `~specutils.manipulation.gaussian_smooth` on a uniform wavelength grid).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_int

__all__ = ["read_template", "normalize_continuum", "continuum_fit", "Template",
           "spectrum_arrays"]


def spectrum_arrays(spectrum, name: str = "spectrum"):
    """(wavelength Å, flux, sigma or None, mask) of a 1-D specutils spectrum."""
    from astropy.nddata import StdDevUncertainty
    from specutils import Spectrum

    if not isinstance(spectrum, Spectrum):
        raise TypeError(f"{name} must be a specutils Spectrum, got {type(spectrum).__name__}")
    if spectrum.flux.ndim != 1:
        raise ValueError(f"{name} must be 1-D, its flux has shape {spectrum.flux.shape}")
    axis = spectrum.spectral_axis
    try:
        lam = np.asarray(u.Quantity(axis).to_value(u.AA, equivalencies=u.spectral()), float)
    except u.UnitConversionError:
        raise u.UnitsError(f"{name} has a spectral axis in {axis.unit}, which cannot be "
                           "converted to a wavelength; give it a wavelength solution "
                           "(ColorWavelengthSolution.apply_to_spectrum)") from None
    flux = np.asarray(spectrum.flux.value, dtype=float)
    sigma = None
    if spectrum.uncertainty is not None:
        unc = spectrum.uncertainty.represent_as(StdDevUncertainty)
        sigma = np.asarray(unc.array, dtype=float)
        if unc.unit is not None and unc.unit != spectrum.flux.unit:
            sigma = (sigma * unc.unit).to_value(spectrum.flux.unit)
    mask = np.zeros(flux.shape, dtype=bool) if spectrum.mask is None \
        else np.asarray(spectrum.mask, dtype=bool).copy()
    return lam, flux, sigma, mask


def _table_columns(path: Path):
    """(wavelength column and unit, flux column and unit) of the first FITS table."""
    from astropy.io import fits

    try:
        with fits.open(path) as hdul:
            tables = [h for h in hdul if isinstance(h, fits.BinTableHDU)]
            if not tables:
                return None
            cols = tables[0].columns
    except OSError:  # not FITS at all
        return None
    names = [c.name for c in cols]
    lower = [n.lower() for n in names]
    wave = next((names[i] for i, n in enumerate(lower)
                 if n in ("wavelength", "wave", "lambda", "spectral_axis", "wl")), None)
    flux = next((names[i] for i, n in enumerate(lower) if n.startswith("flux")), None)
    if wave is None or flux is None:
        return None
    return wave, cols[names.index(wave)].unit or "Angstrom", flux, cols[names.index(flux)].unit


def stated_unit(path: str | os.PathLike) -> str | None:
    """The wavelength unit a FITS template states: its wavelength column's ``TUNITn`` or
    a 1-D image's ``CUNIT1`` (None when it states none; ``""`` when this cannot tell: not
    a FITS file, or a format specutils reads with units of its own)."""
    from astropy.io import fits

    try:
        with fits.open(path, memmap=False) as hdul:
            for hdu in hdul:
                if isinstance(hdu, fits.BinTableHDU):
                    for k, name in enumerate(hdu.columns.names, start=1):
                        if name.lower().startswith(("wave", "lambda", "spectral")):
                            return hdu.header.get(f"TUNIT{k}") or None
                    return ""
                if hdu.header.get("NAXIS") == 1:
                    return hdu.header.get("CUNIT1") or None
    except (OSError, ValueError):
        return ""
    return ""


def _spectral_unit(unit) -> u.UnitBase:
    try:
        unit = u.Unit(unit)
    except (TypeError, ValueError):
        raise ValueError(f"unit={unit!r} is not a unit; give a wavelength unit, e.g. "
                         "unit='Angstrom' or u.nm") from None
    if not unit.is_equivalent(u.AA, equivalencies=u.spectral()):
        raise ValueError(f"unit={unit} is not a unit of wavelength (or frequency, energy); "
                         "give e.g. unit='Angstrom' or u.nm")
    return unit


def read_template(path: str | os.PathLike, *, unit: str | u.UnitBase | None = None):
    """Read an RV template: any 1-D spectrum specutils reads.

    Parameters
    ----------
    path : str or path-like
        A FITS table (columns ``wavelength`` with a unit, ``TUNITn``, and ``flux``), a
        1-D FITS image with a spectral WCS (``CTYPE1``, ``CRVAL1``, ``CDELT1``,
        ``CUNIT1``), or any file specutils' ``Spectrum.read`` identifies.
    unit : str or `~astropy.units.Unit`, optional
        The unit of the wavelengths of a file that states none (as ``colorcal rv
        --template-unit``). A FITS template without a stated unit and without ``unit``
        is refused (there is no safe guess: an image's WCS would say metres, a table
        was read as Å); a ``unit`` the file contradicts is refused too.

    Returns
    -------
    `~specutils.Spectrum`

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        specutils cannot read it as a 1-D spectrum (the message says what it found); its
        wavelengths state no unit and ``unit`` is not given; ``unit`` is not a spectral
        unit, or not the file's.

    Examples
    --------
    >>> import numpy as np, astropy.units as u
    >>> from astropy.table import QTable
    >>> from specutils_colorcal.rv import read_template
    >>> path = getfixture("tmp_path") / "template.fits"
    >>> QTable({"wavelength": np.linspace(5000, 5010, 11) * u.AA,
    ...         "flux": np.ones(11) * u.one}).write(path)
    >>> read_template(path).spectral_axis[:2]
    <SpectralAxis [5000., 5001.] Angstrom>
    >>> QTable({"wavelength": np.linspace(500, 501, 11),
    ...         "flux": np.ones(11) * u.one}).write(path, overwrite=True)
    >>> read_template(path, unit="nm").spectral_axis[:2]
    <SpectralAxis [500. , 500.1] nm>
    """
    from specutils import Spectrum

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"template {path} does not exist")
    unit = None if unit is None else _spectral_unit(unit)
    stated = stated_unit(path)
    if stated is None and unit is None:
        raise ValueError(f"template {path}: its wavelengths state no unit (no TUNITn of the "
                         "wavelength column, no CUNIT1 of the image); give "
                         "read_template(path, unit='Angstrom') (or nm, ...) or write the "
                         "unit into the file")
    if stated and unit is not None and u.Unit(stated) != unit:
        raise ValueError(f"template {path} states its wavelengths in {stated}; unit={unit} "
                         "contradicts it: leave out unit=")
    spectrum = _read_spectrum(path)
    if spectrum.flux.ndim != 1:
        raise ValueError(f"template {path} holds {spectrum.flux.ndim}-D data; an RV "
                         "template is one 1-D spectrum")
    if unit is not None and not stated:  # the file's numbers, in the unit given
        spectrum = Spectrum(flux=spectrum.flux, spectral_axis=u.Quantity(
            spectrum.spectral_axis).value * unit)
    return spectrum


def _read_spectrum(path: Path):
    """specutils' reading of ``path``; a FITS table again with its columns named."""
    from specutils import Spectrum

    try:
        return Spectrum.read(path)
    except Exception as first:  # noqa: BLE001 - specutils raises many types; try the table
        columns = _table_columns(path) if path.suffix.lower() in (".fits", ".fit", ".fts") \
            else None
        if columns is None:
            raise ValueError(f"template {path}: specutils cannot read it as a 1-D spectrum "
                             f"({' '.join(str(first).split())}); give a FITS table with "
                             "'wavelength' and 'flux' columns or a 1-D image with a "
                             "spectral WCS") from None
        wave, wave_unit, flux, flux_unit = columns
        try:
            return Spectrum.read(path, format="tabular-fits",
                                 column_mapping={wave: ("spectral_axis", wave_unit),
                                                 flux: ("flux", flux_unit or "")})
        except Exception as exc:  # noqa: BLE001 - as above
            raise ValueError(f"template {path}: its table columns {wave!r} and {flux!r} do "
                             f"not read as a spectrum ({' '.join(str(exc).split())}); write "
                             "plain wavelength and flux columns") from None


def continuum_fit(wavelength, flux, *, degree: int = 5, good=None, sigma_lower: float = 1.5,
                  sigma_upper: float = 4.0, max_iterations: int = 20) -> np.ndarray:
    """The upper continuum of an absorption-line spectrum at ``wavelength`` (Å arrays).

    A Chebyshev polynomial of ``degree`` fitted by astropy's linear least squares with
    outlier removal: points more than ``sigma_lower`` below the fit (the lines) and
    ``sigma_upper`` above it (cosmic rays) are clipped, iterated.
    """
    from astropy.modeling import fitting, models
    from astropy.stats import sigma_clip

    lam = np.asarray(wavelength, dtype=float)
    f = np.asarray(flux, dtype=float)
    use = np.isfinite(lam) & np.isfinite(f) & (True if good is None else np.asarray(good))
    if use.sum() < degree + 2:
        raise ValueError(f"{int(use.sum())} usable points cannot fix a continuum of degree "
                         f"{degree}")
    domain = (float(lam[use].min()), float(lam[use].max()))
    model = models.Chebyshev1D(degree, domain=domain)
    scale = float(np.median(f[use]))
    scale = scale if scale > 0 and np.isfinite(scale) else 1.0
    fitter = fitting.FittingWithOutlierRemoval(fitting.LinearLSQFitter(), sigma_clip,
                                               niter=max_iterations, sigma_lower=sigma_lower,
                                               sigma_upper=sigma_upper)
    fitted, _ = fitter(model, lam[use], f[use] / scale)
    return np.asarray(fitted(lam), dtype=float) * scale


def normalize_continuum(spectrum, *, degree: int = 5, exclude=None):
    """The spectrum divided by its upper continuum (see `continuum_fit`).

    Parameters
    ----------
    spectrum : `~specutils.Spectrum`
        A 1-D absorption-line spectrum.
    degree : int
        Degree of the Chebyshev continuum (default 5).
    exclude : `~astropy.units.Quantity`, shape (m, 2), optional
        Wavelength bands left out of the continuum fit (still normalised).

    Returns
    -------
    `~specutils.Spectrum`
        A new spectrum, dimensionless, on the same spectral axis; its uncertainty (if
        any) divided by the same continuum.

    Examples
    --------
    >>> import numpy as np, astropy.units as u
    >>> from specutils import Spectrum
    >>> from specutils_colorcal.rv import normalize_continuum
    >>> lam = np.linspace(5000, 6000, 2001)
    >>> line = 1 - 0.5 * np.exp(-0.5 * ((lam - 5500) / 0.4) ** 2)
    >>> spec = Spectrum(flux=(2 + lam / 1000) * line * u.Jy, spectral_axis=lam * u.AA)
    >>> norm = normalize_continuum(spec, degree=2)
    >>> round(float(np.median(norm.flux.value)), 6), round(float(norm.flux.value.min()), 3)
    (1.0, 0.5)
    """
    from astropy.nddata import StdDevUncertainty
    from specutils import Spectrum

    degree = positive_int(degree, "degree", minimum=0)
    lam, flux, sigma, mask = spectrum_arrays(spectrum)
    good = ~mask & (band_mask(lam, exclude) if exclude is not None else True)
    cont = continuum_fit(lam, flux, degree=degree, good=good)
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = flux / cont
        unc = None if sigma is None else StdDevUncertainty(sigma / np.abs(cont))
    return Spectrum(flux=norm * u.one, spectral_axis=spectrum.spectral_axis.copy(),
                    uncertainty=unc, mask=None if spectrum.mask is None else mask,
                    meta=dict(spectrum.meta))


def band_mask(wavelength, bands) -> np.ndarray:
    """True where ``wavelength`` (Å array) lies outside every band of ``bands``."""
    lam = np.asarray(wavelength, dtype=float)
    keep = np.ones(lam.shape, dtype=bool)
    if bands is None:
        return keep
    edges = np.atleast_2d(as_quantity(bands, u.AA, "bands").value)
    if edges.size and edges.shape[-1] != 2:
        raise ValueError(f"bands must have shape (m, 2) (start, end), got {edges.shape}")
    for lo, hi in edges.reshape(-1, 2):
        keep &= ~((lam >= min(lo, hi)) & (lam <= max(lo, hi)))
    return keep


@dataclasses.dataclass(frozen=True, eq=False)
class Template:
    """A continuum-normalised RV template as a cubic spline in wavelength.

    Build it with `Template.from_spectrum`; call it with rest-frame wavelengths (Å)
    to get the normalised flux and its derivative per Å.

    Attributes
    ----------
    wavelength : numpy.ndarray
        Increasing wavelengths (Å) of the template's samples.
    flux : numpy.ndarray
        Normalised flux there.
    name : str
    """

    wavelength: np.ndarray
    flux: np.ndarray
    name: str = ""

    @classmethod
    def from_spectrum(cls, spectrum, *, normalize: bool = True, degree: int = 5,
                      fwhm=None, name: str = "") -> Template:
        """The template of a 1-D spectrum (any spectral unit, increasing or not).

        Parameters
        ----------
        spectrum : `~specutils.Spectrum`
            The template spectrum, in its rest frame.
        normalize : bool
            Divide by the upper continuum (`continuum_fit`) first (default); False for
            a template that is already normalised.
        degree : int
            Degree of that continuum.
        fwhm : `~astropy.units.Quantity`, optional
            Broaden the template by a Gaussian of this FWHM (a wavelength) before use:
            a template of higher resolution than the spectrograph must be brought to
            its line-spread function.
        name : str
            Recorded in the results.

        Examples
        --------
        >>> import numpy as np, astropy.units as u
        >>> from specutils import Spectrum
        >>> from specutils_colorcal.rv import Template
        >>> lam = np.linspace(5000, 6000, 4001)
        >>> flux = 1 - 0.5 * np.exp(-0.5 * ((lam - 5500) / 0.5) ** 2)
        >>> t = Template.from_spectrum(Spectrum(flux=flux * u.one, spectral_axis=lam * u.AA))
        >>> value, slope = t([5500.0, 5500.5])
        >>> value.round(3).tolist()
        [0.5, 0.697]
        """
        from specutils import Spectrum
        from specutils.manipulation import gaussian_smooth

        lam, flux, _, mask = spectrum_arrays(spectrum, "template")
        good = np.isfinite(lam) & np.isfinite(flux) & ~mask
        if good.sum() < 10:
            raise ValueError(f"template has {int(good.sum())} usable samples; an RV "
                             "template needs a sampled spectrum")
        order = np.argsort(lam[good])
        lam, flux = lam[good][order], flux[good][order]
        if np.any(np.diff(lam) <= 0):
            raise ValueError("template wavelengths repeat; give a spectrum with distinct, "
                             "monotonic wavelengths")
        if fwhm is not None:
            width = as_quantity(fwhm, u.AA, "fwhm").value
            step = float(np.min(np.diff(lam)))
            grid = np.arange(lam[0], lam[-1] + 0.5 * step, step)
            uniform = Spectrum(flux=np.interp(grid, lam, flux) * u.one,
                               spectral_axis=grid * u.AA)
            lam = grid
            flux = np.asarray(gaussian_smooth(uniform, width / 2.3548 / step).flux.value)
        if normalize:
            flux = flux / continuum_fit(lam, flux, degree=degree)
        return cls(wavelength=lam, flux=flux, name=str(name))

    @property
    def range(self) -> tuple[float, float]:
        """(first, last) wavelength in Å."""
        return float(self.wavelength[0]), float(self.wavelength[-1])

    @property
    def _spline(self):
        from scipy.interpolate import make_interp_spline

        cache = self.__dict__.get("_cache")
        if cache is None:
            spline = make_interp_spline(self.wavelength, self.flux, k=3)
            cache = (spline, spline.derivative())
            object.__setattr__(self, "_cache", cache)
        return cache

    def __call__(self, wavelength):
        """(flux, d flux / d λ per Å) at rest-frame ``wavelength`` (Å array); NaN outside."""
        lam = np.asarray(wavelength, dtype=float)
        spline, deriv = self._spline
        lo, hi = self.range
        inside = (lam >= lo) & (lam <= hi)
        value = np.where(inside, spline(np.clip(lam, lo, hi)), np.nan)
        slope = np.where(inside, deriv(np.clip(lam, lo, hi)), np.nan)
        return value, slope

    def __getstate__(self):  # the spline cache is rebuilt where it is used
        return {"wavelength": self.wavelength, "flux": self.flux, "name": self.name}

    def __setstate__(self, state):
        for key, value in state.items():
            object.__setattr__(self, key, value)
