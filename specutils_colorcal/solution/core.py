"""The wavelength solution of a colour calibration: model, uncertainty, gwcs and files.

A `ColorWavelengthSolution` holds the fitted pixel-to-wavelength model λ(x), the
covariance of its free parameters and the per-column samples the fit used. From these
it derives everything a pipeline needs:

- ``wavelength(x)``, ``dispersion(x)`` and ``wavelength_uncertainty(x)`` (Quantities);
- ``rv_precision``: the 1-sigma error of the velocity zero point that the solution
  carries (the analogue of the paper's Eq. 14 for a fitted smooth solution);
- ``gwcs``: a 1-D `gwcs.wcs.WCS` (pixel frame ``"detector"`` -> `SpectralFrame`
  ``"world"`` in Å) with an explicit inverse and a bounding box, so that both
  ``pixel_to_world`` and ``world_to_pixel`` work;
- ``apply_to_spectrum(spectrum)``: a new specutils `~specutils.Spectrum` carrying that
  gwcs, and the old specreduce surface (``wcs``, ``fitted_model``, ``residuals``);
- ``to_specreduce()``: a `specreduce.wavesol1d.WavelengthSolution1D`;
- ``write``/``read`` (ASDF, tree keys of the design guide §3) and ``write_fits``
  (FITS ``-TAB``), both written atomically.

Pixel coordinates are 0-based indices along the dispersion axis of the raw frame, pixel
centres at integers; the solution covers pixels ``0 .. n_pixels - 1`` and its gwcs
bounding box is ``(-0.5, n_pixels - 0.5)``. Wavelength may increase or decrease with x.
"""

from __future__ import annotations

import copy
import numbers
import os
from collections.abc import Mapping
from functools import cached_property

import astropy.units as u
import numpy as np
from astropy.modeling import Model
from astropy.table import Table

from .._utils.deprecation import deprecated_keywords
from .._version import __version__
from ..fit.models import derivative_model, free_parameters
from ..fit.systematics import SensorSensitivity
from ..fit.zero_point import velocity_zero_point
from .budget import BudgetMixin, check_nuisances, check_sensitivity, check_systematic
from .adapters import apply_to_spectrum, build_gwcs, inverse_grid, to_specreduce
from .files import (FORMAT_NAME, FORMAT_VERSION, fits_hdulist, output_format, read_asdf,
                    write_asdf, write_fits)
from .spectrum import SpectrumMixin
from .values import (as_pixels, check_drift, check_meta, check_model, check_samples,
                     models_equal, plain, reference_wavelengths, tables_equal, values_equal)

__all__ = ["ColorWavelengthSolution", "FORMAT_NAME", "FORMAT_VERSION"]

#: The keywords of the constructor in 0.1 and their new spelling.
_SPELLINGS = {
    "spectrum_flux": "spectrum=(flux, uncertainty)",
    "spectrum_uncertainty": "spectrum=(flux, uncertainty)",
    "systematic_covariance": "covariance=(covariance, systematic_covariance)",
    "sensor_sensitivity": "covariance=(covariance, sensor_sensitivity)",
}


def _pair(value, name: str, what: str) -> tuple:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise TypeError(f"{name} must be a pair {what}, got {type(value).__name__}")
    return tuple(value)


def _covariance_parts(covariance) -> tuple:
    """(statistical, systematic or None) of ``covariance``: a matrix, or a tuple of a
    matrix and the systematic part (a matrix's rows are 1-D, the pair's first item 2-D)."""
    if isinstance(covariance, tuple) and len(covariance) == 2 and np.ndim(covariance[0]) == 2:
        return covariance
    return covariance, None


class ColorWavelengthSolution(BudgetMixin, SpectrumMixin):
    """A fitted wavelength solution λ(x) with its parameter covariance.

    Parameters
    ----------
    model : `~astropy.modeling.Model`
        Pixel index (float, 0-based, centres at integers) -> wavelength in Å, as plain
        floats: a `~astropy.modeling.polynomial.Chebyshev1D`,
        `~astropy.modeling.polynomial.Legendre1D`,
        `~astropy.modeling.polynomial.Polynomial1D` or `~astropy.modeling.spline.Spline1D`.
        It must be finite, positive and strictly monotonic over the pixels.
    covariance : array-like, shape (p, p), or a pair
        Covariance of the model's free parameters (all parameters of a polynomial, the
        ``len(t) - degree - 1`` free coefficients of a spline), in Å²: the statistical
        one. A pair ``(statistical, systematic)`` adds the covariance from the sensor
        file's error: a (p, p) array, or the
        `~specutils_colorcal.fit.systematics.SensorSensitivity` of the parameters to
        the file's error modes (whose ``covariance`` it is; it lets `relative_to`
        cancel the sensor error common to two solutions). Without it the sensor is
        uncharacterised - the systematic error unknown, `rv_accuracy` None.
    n_pixels : int
        Number of pixels along the dispersion axis (the solution covers 0..n_pixels-1).
    dispersion_axis : {0, 1}, optional
        Axis of the raw frame along which the spectrum is dispersed (1: columns).
    samples : `~astropy.table.Table`, optional
        Per-column QA rows with columns ``x``, ``colors``, ``wavelength_estimate`` and
        ``wavelength_estimate_err`` (spectral-length Quantities), ``fraction_observed``,
        ``fraction_model`` and ``normalized_residual``; optionally
        ``fractions_observed`` and ``fractions_model`` of shape (n, K), every sample's
        share of its column in the order of ``colors`` (the QA figure draws one curve
        per filter from them).
    quality : dict, optional
        Scalars describing the fit (``reduced_chi2``, ``dof``, ``masked_fraction``,
        ``misfit``, ``snr``, ``method``, ``iterations`` of a forward fit, ...).
    meta : dict, optional
        Provenance (sensor, reference, estimator, input file, ...), copied; see `meta`.
        ``package_version`` is added if missing.
    reference_model : `~astropy.modeling.Model`, optional
        The nominal solution (pixel -> Å), used by `zero_point` and the QA figure.
    drift : dict, optional
        Sequential-filter mode: filter name -> ``(factor, sigma)``.
    nuisances : dict, optional
        Fitted sensor nuisances: label -> ``(value, sigma)``.
    spectrum : pair of `~astropy.units.Quantity`, optional
        ``(flux, uncertainty)``: the source's flux per pixel and its 1-sigma error (NaN
        where unusable), as the forward fit profiles them; see `spectrum`.
    **deprecated
        The keywords of 0.1: ``spectrum_flux`` and ``spectrum_uncertainty`` (now
        ``spectrum=``), ``systematic_covariance`` and ``sensor_sensitivity`` (now the
        second of a ``covariance`` pair), with a `DeprecationWarning`. Any other keyword
        is a `TypeError`.

    Notes
    -----
    The inputs are copied. The solution itself does not change after construction and
    every other accessor returns a copy; `meta` is the exception, a dict of the
    solution's own that may be changed (as ``CCDData.meta``) and is written by `write`.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.solution import ColorWavelengthSolution
    >>> model = models.Chebyshev1D(2, c0=5850.0, c1=-1150.0, c2=0.3, domain=(0, 4007))
    >>> sol = ColorWavelengthSolution(model, np.diag([1e-6, 4e-6, 4e-6]), n_pixels=4008)
    >>> sol.wavelength([0, 4007])
    <Quantity [7000.3, 4700.3] Angstrom>
    >>> sol.wavelength_uncertainty(0)
    <Quantity 0.003 Angstrom>
    >>> print(f"{sol.rv_precision:.1f}")
    62.4 m / s
    """

    def __init__(self, model: Model, covariance, *, n_pixels: int, dispersion_axis: int = 1,
                 samples: Table | None = None, quality: dict | None = None,
                 meta: dict | None = None, reference_model: Model | None = None,
                 drift: dict | None = None, nuisances: dict | None = None,
                 spectrum=None, **deprecated) -> None:
        old = deprecated_keywords("ColorWavelengthSolution", deprecated, _SPELLINGS)
        covariance, systematic = _covariance_parts(covariance)
        sensor_sensitivity = old.get("sensor_sensitivity")
        systematic_covariance = old.get("systematic_covariance")
        if systematic is not None:
            if sensor_sensitivity is not None or systematic_covariance is not None:
                raise TypeError("give the systematic covariance once: as the second of a "
                                "covariance pair")
            if isinstance(systematic, (SensorSensitivity, dict)):
                sensor_sensitivity = systematic
            else:
                systematic_covariance = systematic
        if spectrum is not None and ("spectrum_flux" in old or "spectrum_uncertainty" in old):
            raise TypeError("give spectrum=(flux, uncertainty) or spectrum_flux=/"
                            "spectrum_uncertainty=, not both")
        spectrum_flux, spectrum_uncertainty = (
            (old.get("spectrum_flux"), old.get("spectrum_uncertainty")) if spectrum is None
            else _pair(spectrum, "spectrum", "(flux, uncertainty)"))
        self._model = check_model(model, "model")
        if isinstance(n_pixels, (bool, np.bool_)) or not isinstance(
                n_pixels, (numbers.Integral, np.integer)):
            raise TypeError(f"n_pixels must be an integer, got {type(n_pixels).__name__}")
        if n_pixels < 2:
            raise ValueError(f"n_pixels must be at least 2, got {n_pixels}")
        self._n_pixels = int(n_pixels)
        if dispersion_axis not in (0, 1) or isinstance(dispersion_axis, bool):
            raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
        self._dispersion_axis = int(dispersion_axis)

        n_free = free_parameters(self._model).size
        cov = np.array(covariance, dtype=float)
        if cov.shape != (n_free, n_free):
            raise ValueError(f"covariance must have shape ({n_free}, {n_free}) for the "
                             f"{n_free} free parameters of the model, got {cov.shape}")
        if not np.all(np.isfinite(cov)):
            raise ValueError("covariance contains non-finite values")
        if np.any(np.diag(cov) < 0):
            raise ValueError("covariance has negative variances on its diagonal")
        self._covariance = 0.5 * (cov + cov.T)
        self._sensitivity = check_sensitivity(sensor_sensitivity, n_free)
        if systematic_covariance is None and self._sensitivity is not None:
            systematic_covariance = self._sensitivity.covariance
        self._systematic = check_systematic(systematic_covariance, n_free)
        self._nuisances = check_nuisances(nuisances)

        self._check_monotonic()
        self._samples = check_samples(samples)
        if quality is not None and not isinstance(quality, dict):
            raise TypeError(f"quality must be a dict or None, got {type(quality).__name__}")
        self._quality = plain(dict(quality or {}), "quality")
        self.meta = meta
        self._reference_model = (None if reference_model is None
                                 else check_model(reference_model, "reference_model",
                                                  supported=False))
        self._drift = check_drift(drift)
        self._set_spectrum(spectrum_flux, spectrum_uncertainty)

    # ------------------------------------------------------------------ validation
    def _check_monotonic(self) -> None:
        grid = inverse_grid(self._n_pixels)
        lam = np.asarray(self._model(grid), dtype=float)
        if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
            raise ValueError("the wavelength model is not finite and positive over the "
                             f"pixels -0.5 .. {self._n_pixels - 0.5}")
        step = np.diff(lam)
        if not (np.all(step > 0) or np.all(step < 0)):
            raise ValueError("the wavelength model is not strictly monotonic over the pixels "
                             f"-0.5 .. {self._n_pixels - 0.5}; a wavelength solution must be")

    # ------------------------------------------------------------------ accessors
    @property
    def model(self) -> Model:
        """The wavelength model (a copy): pixel index -> wavelength in Å, plain floats."""
        return self._model.copy()

    @property
    def fitted_model(self) -> Model:
        """Alias of `model` (the old specreduce ``WavelengthCalibration1D`` name)."""
        return self.model

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of the model's free parameters (a copy), in Å²."""
        return self._covariance.copy()

    @property
    def n_pixels(self) -> int:
        """Number of pixels along the dispersion axis."""
        return self._n_pixels

    @property
    def dispersion_axis(self) -> int:
        """Axis of the raw frame along which the spectrum is dispersed."""
        return self._dispersion_axis

    @property
    def quality(self) -> dict:
        """Fit-quality numbers and the fit's ``warnings`` (a deep copy)."""
        return copy.deepcopy(self._quality)

    @property
    def meta(self) -> dict:
        """Provenance metadata: the solution's own dict, written by `write` and read back.

        Like ``CCDData.meta`` and ``Spectrum.meta`` it can be changed in place
        (``solution.meta["note"] = "..."``) or replaced by another mapping (copied);
        ``package_version`` is added when missing. Keys and values must be what ASDF
        writes (strings, numbers, booleans, None, lists and dicts of them, arrays,
        Quantities); ``format`` and ``format_version`` are the file's own and refused.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=100)
        >>> sol.meta["observer"] = "A. N. Other"
        >>> path = getfixture("tmp_path") / "solution.asdf"
        >>> sol.write(path)
        >>> ColorWavelengthSolution.read(path).meta["observer"]
        'A. N. Other'
        """
        return self._meta

    @meta.setter
    def meta(self, value) -> None:
        if value is not None and not isinstance(value, Mapping):
            raise TypeError(f"meta must be a mapping (dict) or None, got "
                            f"{type(value).__name__}")
        meta = dict(value or {})
        check_meta(meta)
        meta = plain(meta, "meta")
        meta.setdefault("package_version", __version__)
        self._meta = meta

    @property
    def samples(self) -> Table | None:
        """Per-column QA samples (a copy), or None."""
        return None if self._samples is None else self._samples.copy(copy_data=True)

    @property
    def reference_model(self) -> Model | None:
        """The nominal solution (a copy), or None."""
        return None if self._reference_model is None else self._reference_model.copy()

    @property
    def drift(self) -> dict | None:
        """Sequential-filter mode: filter name -> ``(factor, sigma)`` (a copy), or None."""
        return None if self._drift is None else dict(self._drift)

    # ------------------------------------------------------------------ evaluation
    def _pixels(self, x) -> tuple[np.ndarray, bool]:
        if x is None:
            return np.arange(self._n_pixels, dtype=float), False
        return as_pixels(x)

    def wavelength(self, x=None) -> u.Quantity:
        """The wavelength at pixel positions ``x``.

        Parameters
        ----------
        x : array-like or `~astropy.units.Quantity`, optional
            Pixel positions (plain numbers or Quantities in ``pix``); all pixel centres
            ``0 .. n_pixels - 1`` by default.

        Returns
        -------
        `~astropy.units.Quantity`
            Wavelengths in Å, scalar for a scalar ``x``.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=100)
        >>> sol.wavelength(10.5)
        <Quantity 4021. Angstrom>
        """
        xs, scalar = self._pixels(x)
        lam = np.asarray(self._model(xs), dtype=float)
        return (lam[0] if scalar else lam) * u.AA

    def dispersion(self, x=None) -> u.Quantity:
        """The local dispersion dλ/dx at pixel positions ``x``, in Å/pix.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=100)
        >>> sol.dispersion([0, 50])
        <Quantity [2., 2.] Angstrom / pix>
        """
        xs, scalar = self._pixels(x)
        d = np.asarray(self._derivative(xs), dtype=float) * np.ones_like(xs)
        return (d[0] if scalar else d) * (u.AA / u.pix)

    @cached_property
    def _derivative(self) -> Model:
        return derivative_model(self._model)

    def relative_to(self, reference: ColorWavelengthSolution):
        """The change of this solution from ``reference`` (differential mode).

        Returns a `~specutils_colorcal.solution.differential.RelativeSolution`: Δλ(x) with
        its covariance (``delta_wavelength``, ``delta_uncertainty``,
        ``delta_covariance``), the velocity zero-point change and the dispersion change
        with their errors. The two solutions' statistical errors add; the sensor file's
        error common to both (same file) is removed, leaving the part that differs.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> ref = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1.0),
        ...                               np.diag([1e-4, 1e-10]), n_pixels=1000)
        >>> later = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.3, c1=1.0),
        ...                                 np.diag([1e-4, 1e-10]), n_pixels=1000)
        >>> change = later.relative_to(ref)
        >>> change.delta_wavelength(0)
        <Quantity 0.3 Angstrom>
        >>> change.zero_point_error("total") is None  # uncharacterised sensor: unknown
        True
        """
        from .differential import relative_solution

        return relative_solution(self, reference)

    def zero_point(self, reference=None) -> u.Quantity:
        """Velocity offset of this solution from a reference: ``c mean((λ - λ_ref) / λ_ref)``.

        Parameters
        ----------
        reference : `~astropy.modeling.Model`, `~astropy.units.Quantity` or \
`ColorWavelengthSolution`, optional
            The reference solution: a model (pixel -> Å), per-pixel wavelengths (a
            spectral-length Quantity of length ``n_pixels``) or another solution.
            Defaults to `reference_model`.

        Returns
        -------
        `~astropy.units.Quantity`
            The mean velocity offset over all pixels, in m/s.

        Examples
        --------
        >>> import numpy as np
        >>> import astropy.units as u
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.1, c1=1e-3),
        ...                               np.diag([0.01, 1e-8]), n_pixels=10)
        >>> print(f"{sol.zero_point((5000.0 + 1e-3 * np.arange(10)) * u.AA):.1f}")
        5995.8 m / s
        """
        if reference is None:
            if self._reference_model is None:
                raise ValueError("no reference given and the solution has no reference_model")
            reference = self._reference_model
        x = np.arange(self._n_pixels, dtype=float)
        lam_ref = reference_wavelengths(reference, x)
        return velocity_zero_point(self.wavelength(x), lam_ref * u.AA)

    @property
    def residuals(self) -> u.Quantity:
        """Per-sample estimate minus fitted wavelength, ``wavelength_estimate - λ(x)``, in Å.

        Empty when the solution has no samples.
        """
        if self._samples is None:
            return np.array([], dtype=float) * u.AA
        est = u.Quantity(self._samples["wavelength_estimate"]).to(u.AA, u.spectral())
        return est - self.wavelength(np.asarray(self._samples["x"], dtype=float))

    # ------------------------------------------------------------------ gwcs
    @cached_property
    def gwcs(self):
        """The solution as a 1-D `gwcs.wcs.WCS`: pixel frame -> wavelength in Å.

        The input frame is a 1-D pixel `~gwcs.coordinate_frames.CoordinateFrame` named
        ``"detector"``, the output a `~gwcs.coordinate_frames.SpectralFrame` named
        ``"world"`` in Å. The forward transform is the model (a spline behind an
        ``Identity(1)``, so that copies keep the inverse); the inverse is a linear
        interpolation table on a half-pixel grid followed by two Newton steps with the
        model and its derivative, so ``world_to_pixel(pixel_to_world(x))`` recovers
        ``x`` to far better than 1e-6 pixel; it serialises to ASDF with standard models.
        The bounding box is ``(-0.5, n_pixels - 0.5)``; outside it both directions give
        NaN.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(2, c0=4000.0, c1=2.0, c2=1e-3),
        ...                               np.eye(3) * 1e-8, n_pixels=100)
        >>> world = sol.gwcs.pixel_to_world([0.0, 42.25])
        >>> world
        <SpectralCoord [4000.       , 4086.2850625] Angstrom>
        >>> sol.gwcs.world_to_pixel(world)
        array([ 0.  , 42.25])
        """
        return build_gwcs(self._model, self._derivative, self._n_pixels)

    @property
    def wcs(self):
        """Alias of `gwcs` (the old specreduce ``WavelengthCalibration1D`` name)."""
        return self.gwcs

    # ------------------------------------------------------------------ spectra
    def apply_to_spectrum(self, spectrum=None):
        """A new `~specutils.Spectrum` with this solution's gwcs as its spectral axis.

        Parameters
        ----------
        spectrum : `~specutils.Spectrum`
            A 1-D spectrum of ``n_pixels`` values along the dispersion (for example from
            specreduce's ``BoxcarExtract``); `~specutils.Spectrum1D` is accepted too.
            Unlike the old specreduce ``WavelengthCalibration1D``, the solution holds no
            input spectrum, so the argument is required (``None`` raises `TypeError`).

        Returns
        -------
        `~specutils.Spectrum`
            A new spectrum with copies of the flux, uncertainty, mask and meta of the input
            and ``wcs`` set to a copy of `gwcs`. The input is not modified.

        Raises
        ------
        TypeError
            If ``spectrum`` is None or not a specutils spectrum.
        ValueError
            If it is not 1-D or its length differs from ``n_pixels``.

        Examples
        --------
        >>> import numpy as np
        >>> import astropy.units as u
        >>> from astropy.modeling import models
        >>> from specutils import Spectrum
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=5)
        >>> spec = sol.apply_to_spectrum(Spectrum(np.arange(5.0) * u.electron))
        >>> spec.spectral_axis.to_value("Angstrom")
        array([4000., 4002., 4004., 4006., 4008.])
        """
        return apply_to_spectrum(self.gwcs, self._n_pixels, spectrum)

    def to_specreduce(self):
        """The solution as a `specreduce.wavesol1d.WavelengthSolution1D`.

        specreduce requires ``p2w = Shift(-x_ref) | Polynomial1D``. Polynomial models
        (Chebyshev, Legendre, power series with any domain mapping) are re-expressed
        exactly as a power series in ``x - x_ref`` (``x_ref`` the centre of the model's
        domain); a spline is approximated by least squares with the lowest polynomial
        degree (up to 25) that agrees to 1e-6 Å on a quarter-pixel grid, and a
        `ColorCalWarning` gives the agreement reached if none does. The covariance is not
        carried over (specreduce has no place for it), and specreduce's own gwcs has no
        inverse: use `gwcs` for ``world_to_pixel``.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> model = models.Chebyshev1D(2, c0=5850.0, c1=-1150.0, c2=0.3, domain=(0, 4007))
        >>> sol = ColorWavelengthSolution(model, np.eye(3) * 1e-6, n_pixels=4008)
        >>> ws = sol.to_specreduce()
        >>> ws.bounds_pix
        (0, 4008)
        >>> float(ws.pix_to_wav(0.0))
        7000.3
        """
        return to_specreduce(self._model, self._n_pixels)

    # ------------------------------------------------------------------ files
    def write(self, path: str | os.PathLike, *, overwrite: bool = False,
              format: str | None = None) -> None:
        """Write the solution to an ASDF file (or its FITS export), atomically.

        The tree holds ``wcs``, ``wavelength_uncertainty`` (Quantity per pixel),
        ``rv_precision`` (Quantity, m/s), ``covariance``, ``meta`` (with ``format``
        ``"specutils-colorcal solution"``, ``format_version`` and ``package_version``),
        and ``model``, ``n_pixels``, ``dispersion_axis``, ``quality``, ``samples`` (if
        any), ``reference_model``, ``drift`` and the spectrum (if any) for `read`, and
        ``digest``: the SHA-256 of the file's bytes, which `read` checks (a file changed
        after it was written is refused).

        Parameters
        ----------
        path : str or path-like
            Output file: ``.asdf`` for the solution; ``.fits`` (``.fit``, ``.fts``) writes
            the FITS ``-TAB`` export of `write_fits` instead (which `read` refuses: it
            holds the wavelengths, not the fit); any other suffix, the ASDF solution.
        overwrite : bool, optional
            Replace an existing file; otherwise `OutputExistsError` is raised and the
            file is left untouched.
        format : {'asdf', 'fits'}, optional
            The format, when not the suffix's; a format the suffix contradicts
            (``write("x.fits", format="asdf")``) is a `ValueError`.

        Examples
        --------
        >>> import tempfile, pathlib
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=100)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     path = pathlib.Path(tmp) / "solution.asdf"
        ...     sol.write(path)
        ...     ColorWavelengthSolution.read(path) == sol
        True
        """
        if output_format(path, format) == "fits":
            write_fits(self, path, overwrite=overwrite)
        else:
            write_asdf(self, path, overwrite=overwrite)

    @classmethod
    def read(cls, path: str | os.PathLike) -> ColorWavelengthSolution:
        """Read a solution written by `write`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        SolutionFileError
            If the file is not ASDF (the FITS export of `write_fits` included), not a
            specutils-colorcal solution, changed after it was written (its ``digest``),
            damaged, inconsistent (a file without a digest: model domain and wcs against
            ``n_pixels``, finite values, integer ``dof``), or of a newer format version
            than this package reads.
        """
        return read_asdf(cls, path)

    def to_fits(self, *, sampling: float = 1.0):
        """The solution as a FITS ``-TAB`` WCS, from gwcs's ``WCS.to_fits``.

        Parameters
        ----------
        sampling : float, optional
            Table step in pixels. With 1 (default) the table holds the exact wavelength
            of every pixel centre; between centres FITS readers interpolate linearly.

        Returns
        -------
        `~astropy.io.fits.HDUList`
            Primary HDU: the 1-sigma wavelength uncertainty per pixel (Å), with the
            ``WAVE-TAB`` WCS and ``RVPREC`` (m/s) in its header; then the ``WCS-TABLE``
            binary table of wavelengths.
        """
        return fits_hdulist(self, sampling=sampling)

    def write_fits(self, path: str | os.PathLike, *, overwrite: bool = False,
                   sampling: float = 1.0) -> None:
        """Write the FITS ``-TAB`` export of `to_fits` to ``path``, atomically.

        The model and covariance are kept only in the ASDF file (`write`); the FITS file
        is for readers of FITS WCS (astropy.wcs, DS9, IRAF-style tools), and `read`
        refuses it ("this is a FITS export; read the ASDF solution"). A ``path`` named
        ``.asdf`` is a `ValueError`.

        Examples
        --------
        >>> import tempfile, pathlib
        >>> import numpy as np
        >>> from astropy.io import fits
        >>> from astropy.wcs import WCS
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.eye(2) * 1e-6, n_pixels=100)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     path = pathlib.Path(tmp) / "solution.fits"
        ...     sol.write_fits(path)
        ...     with fits.open(path) as hdul:
        ...         w = WCS(hdul[0].header, hdul)
        ...         print(w.wcs.ctype[0], w.pixel_to_world_values([0.0, 99.0]))
        WAVE-TAB [4000. 4198.]
        """
        write_fits(self, path, overwrite=overwrite, sampling=sampling)

    # ------------------------------------------------------------------ QA and dunders
    def plot(self, *, figure=None):
        """The QA figure of `~specutils_colorcal.solution.qa_plot.plot_solution_qa`.

        Returns
        -------
        `matplotlib.figure.Figure`
        """
        from .qa_plot import plot_solution_qa

        return plot_solution_qa(self, figure=figure)

    def __repr__(self) -> str:
        lam = self.wavelength([0, self._n_pixels - 1]).to_value(u.AA)
        degree = getattr(self._model, "degree", None)
        kind = type(self._model).__name__ + ("" if degree is None else f"(degree={degree})")
        method = self._quality.get("method")
        extra = "" if method is None else f", method={method!r}"
        return (f"<ColorWavelengthSolution {kind}, n_pixels={self._n_pixels}, "
                f"{lam[0]:.2f}..{lam[1]:.2f} Angstrom, "
                f"rv_precision={self.rv_precision.to_value(u.m / u.s):.4g} m/s{extra}>")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ColorWavelengthSolution):
            return NotImplemented
        if (self._n_pixels, self._dispersion_axis) != (other._n_pixels,
                                                       other._dispersion_axis):
            return False
        if not (models_equal(self._model, other._model)
                and models_equal(self._reference_model, other._reference_model)):
            return False
        if not np.array_equal(self._covariance, other._covariance):
            return False
        if (self._systematic is None) != (other._systematic is None) or (
                self._systematic is not None
                and not np.array_equal(self._systematic, other._systematic)):
            return False
        if self._nuisances != other._nuisances:
            return False
        if (self._quality, self._drift) != (other._quality, other._drift):
            return False
        if not values_equal(self._meta, other._meta):
            return False
        return tables_equal(self._samples, other._samples) and self._spectrum_equal(other)

    __hash__ = None  # mutable-looking value object: equal objects need not share a hash
