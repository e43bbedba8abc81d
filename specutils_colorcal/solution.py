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
import warnings
from functools import cached_property
from pathlib import Path
from typing import Any

import astropy.units as u
import numpy as np
from astropy.modeling import Model, models
from astropy.modeling.models import Identity, Mapping
from astropy.modeling.spline import Spline1D
from astropy.table import Table
from numpy.polynomial import Polynomial, chebyshev, legendre, polynomial

from ._fileio import atomic_output
from ._models import design_matrix, free_parameters
from .exceptions import ColorCalWarning, SolutionFileError
from .precision import C_M_S

__all__ = ["ColorWavelengthSolution", "FORMAT_NAME", "FORMAT_VERSION"]

#: Value of ``meta["format"]`` in every solution file this package writes.
FORMAT_NAME = "specutils-colorcal solution"
#: Version of the solution-file layout; readers refuse files with a larger number.
FORMAT_VERSION = 1

_SAMPLE_COLUMNS = ("x", "colors", "wavelength_estimate", "wavelength_estimate_err",
                   "fraction_observed", "fraction_model", "normalized_residual")
_FORMAT_KEYS = ("format", "format_version")
# Power-series conversion of the polynomial families: coefficients in the window
# variable t -> power-series coefficients in t.
_TO_POWER = {
    models.Chebyshev1D: chebyshev.cheb2poly,
    models.Legendre1D: legendre.leg2poly,
    models.Polynomial1D: np.asarray,
}
_DERIVATIVE = {
    models.Chebyshev1D: chebyshev.chebder,
    models.Legendre1D: legendre.legder,
    models.Polynomial1D: polynomial.polyder,
}
_SPECREDUCE_TOLERANCE = 1e-6  # Angstrom
_MAX_APPROX_DEGREE = 25


def _package_version() -> str:
    from . import __version__
    return __version__


def _plain(value: Any, what: str) -> Any:
    """``value`` with numpy scalars, paths and tuples made plain (ASDF-friendly)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (numbers.Integral, np.integer)):
        return int(value)
    if isinstance(value, (numbers.Real, np.floating)):
        return float(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, dict):
        return {str(k): _plain(v, f"{what}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v, what) for v in value)
    if isinstance(value, np.ndarray):
        return value.copy()
    return copy.deepcopy(value)


def _poly_family(model: Model) -> type | None:
    for cls in _TO_POWER:
        if type(model) is cls:
            return cls
    return None


def _window_scale(model: Model) -> tuple[float, float, float, float]:
    """``(d0, w0, s, t_mid)``: ``t = w0 + (x - d0) * s`` maps pixels to the window."""
    (d0, d1), (w0, w1) = model.domain, model.window
    s = (w1 - w0) / (d1 - d0)
    return float(d0), float(w0), float(s), 0.5 * (w0 + w1)


def _derivative_model(model: Model) -> Model:
    """An astropy model of dλ/dx for a supported wavelength model."""
    if isinstance(model, Spline1D):
        return model.derivative()
    cls = _poly_family(model)
    if cls is None:
        raise TypeError(f"unsupported wavelength model {type(model).__name__}")
    _, _, s, _ = _window_scale(model)
    coeffs = _DERIVATIVE[cls](np.asarray(model.parameters, dtype=float)) * s
    degree = max(model.degree - 1, 0)
    coeffs = np.resize(coeffs, degree + 1) if coeffs.size else np.zeros(1)
    return cls(degree, domain=tuple(model.domain), window=tuple(model.window),
               **{f"c{i}": float(c) for i, c in enumerate(coeffs)})


def _power_series_in_shifted_x(model: Model, x_ref: float) -> np.ndarray:
    """Exact power-series coefficients of a polynomial-family model in ``u = x - x_ref``."""
    cls = _poly_family(model)
    d0, w0, s, _ = _window_scale(model)
    p_t = np.asarray(_TO_POWER[cls](np.asarray(model.parameters, dtype=float)), dtype=float)
    t_ref = w0 + (x_ref - d0) * s
    return Polynomial(p_t)(Polynomial([t_ref, s])).coef


def _as_pixels(x) -> tuple[np.ndarray, bool]:
    if isinstance(x, u.Quantity):
        try:
            x = x.to_value(u.pix)
        except u.UnitConversionError as exc:
            raise u.UnitsError(f"pixel positions must be in pix or unitless, got {x.unit}") from exc
    arr = np.asarray(x, dtype=float)
    return np.atleast_1d(arr), arr.ndim == 0


class ColorWavelengthSolution:
    """A fitted wavelength solution λ(x) with its parameter covariance.

    Parameters
    ----------
    model : `~astropy.modeling.Model`
        Pixel index (float, 0-based, centres at integers) -> wavelength in Å, as plain
        floats: a `~astropy.modeling.polynomial.Chebyshev1D`,
        `~astropy.modeling.polynomial.Legendre1D`,
        `~astropy.modeling.polynomial.Polynomial1D` or `~astropy.modeling.spline.Spline1D`.
        It must be finite, positive and strictly monotonic over the pixels.
    covariance : array-like, shape (p, p)
        Covariance of the model's free parameters (all parameters of a polynomial, the
        ``len(t) - degree - 1`` free coefficients of a spline), in Å².
    n_pixels : int
        Number of pixels along the dispersion axis (the solution covers 0..n_pixels-1).
    dispersion_axis : {0, 1}, optional
        Axis of the raw frame along which the spectrum is dispersed (1: columns).
    samples : `~astropy.table.Table`, optional
        Per-column QA rows with columns ``x``, ``colors``, ``wavelength_estimate`` and
        ``wavelength_estimate_err`` (spectral-length Quantities), ``fraction_observed``,
        ``fraction_model`` and ``normalized_residual``.
    quality : dict, optional
        Scalars describing the fit (``converged``, ``iterations``, ``reduced_chi2``,
        ``masked_fraction``, ``misfit``, ``snr``, ``method``, ...).
    meta : dict, optional
        Provenance (sensor, reference, estimator, input file, ...). ``package_version``
        is added if missing.
    reference_model : `~astropy.modeling.Model`, optional
        The nominal solution (pixel -> Å), used by `zero_point` and the QA figure.
    drift : dict, optional
        Sequential-filter mode: filter name -> ``(factor, sigma)``.

    Notes
    -----
    The inputs are copied; the object does not change after construction, and every
    accessor returns a copy.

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
                 drift: dict | None = None) -> None:
        self._model = self._check_model(model, "model")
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

        self._check_monotonic()
        self._samples = self._check_samples(samples)
        if quality is not None and not isinstance(quality, dict):
            raise TypeError(f"quality must be a dict or None, got {type(quality).__name__}")
        self._quality = _plain(dict(quality or {}), "quality")
        if meta is not None and not isinstance(meta, dict):
            raise TypeError(f"meta must be a dict or None, got {type(meta).__name__}")
        self._meta = _plain(dict(meta or {}), "meta")
        self._meta.setdefault("package_version", _package_version())
        self._reference_model = (None if reference_model is None
                                 else self._check_model(reference_model, "reference_model",
                                                        supported=False))
        self._drift = self._check_drift(drift)

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_model(model, what: str, *, supported: bool = True) -> Model:
        if not isinstance(model, Model):
            raise TypeError(f"{what} must be an astropy model, got {type(model).__name__}")
        if model.n_inputs != 1 or model.n_outputs != 1:
            raise ValueError(f"{what} must map one pixel coordinate to one wavelength")
        if supported:
            design_matrix(model, [0.0])  # raises TypeError for unsupported model classes
        value = model(0.0)
        if isinstance(value, u.Quantity):
            raise TypeError(f"{what} must work in plain floats (pixel -> Angstrom), "
                            "without units inside")
        return model.copy()

    def _check_monotonic(self) -> None:
        grid = self._inverse_grid()
        lam = np.asarray(self._model(grid), dtype=float)
        if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
            raise ValueError("the wavelength model is not finite and positive over the "
                             f"pixels -0.5 .. {self._n_pixels - 0.5}")
        step = np.diff(lam)
        if not (np.all(step > 0) or np.all(step < 0)):
            raise ValueError("the wavelength model is not strictly monotonic over the pixels "
                             f"-0.5 .. {self._n_pixels - 0.5}; a wavelength solution must be")

    @staticmethod
    def _check_samples(samples) -> Table | None:
        if samples is None:
            return None
        if not isinstance(samples, Table):
            raise TypeError(f"samples must be an astropy Table or None, got "
                            f"{type(samples).__name__}")
        missing = [c for c in _SAMPLE_COLUMNS if c not in samples.colnames]
        if missing:
            raise ValueError(f"samples lacks the columns {missing}; it needs {_SAMPLE_COLUMNS}")
        for name in ("wavelength_estimate", "wavelength_estimate_err"):
            col = samples[name]
            unit = getattr(col, "unit", None)
            if unit is None or not u.Unit(unit).is_equivalent(u.AA, u.spectral()):
                raise u.UnitsError(f"samples column {name!r} must have a spectral length "
                                   f"unit (convertible to {u.AA}), got {unit}")
        return samples.copy(copy_data=True)

    @staticmethod
    def _check_drift(drift) -> dict | None:
        if drift is None:
            return None
        if not isinstance(drift, dict):
            raise TypeError(f"drift must be a dict or None, got {type(drift).__name__}")
        out = {}
        for name, value in drift.items():
            try:
                factor, sigma = value
                out[str(name)] = (float(factor), float(sigma))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"drift[{name!r}] must be a (factor, sigma) pair of numbers, "
                                 f"got {value!r}") from exc
        return out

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
        """Fit-quality scalars (a copy)."""
        return dict(self._quality)

    @property
    def meta(self) -> dict:
        """Provenance metadata (a deep copy)."""
        return copy.deepcopy(self._meta)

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
        return _as_pixels(x)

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
        return _derivative_model(self._model)

    def wavelength_uncertainty(self, x=None) -> u.Quantity:
        """1-sigma uncertainty of the wavelength at ``x`` from the parameter covariance.

        ``sqrt(diag(B C Bᵀ))`` with the design matrix ``B`` of the model, computed row
        by row (the N x N matrix is never formed).

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               np.diag([0.01, 1e-6]), n_pixels=100)
        >>> sol.wavelength_uncertainty([0, 100])
        <Quantity [0.1       , 0.14142136] Angstrom>
        """
        xs, scalar = self._pixels(x)
        out = np.empty(xs.size)
        chunk = 65536
        for start in range(0, xs.size, chunk):
            b = design_matrix(self._model, xs[start:start + chunk])
            out[start:start + chunk] = np.einsum("ij,jk,ik->i", b, self._covariance, b)
        sigma = np.sqrt(np.clip(out, 0.0, None))
        return (sigma[0] if scalar else sigma) * u.AA

    @property
    def rv_precision(self) -> u.Quantity:
        """1-sigma error of the velocity zero point carried by the solution, in m/s.

        This is the analogue of the paper's Eq. 14 for a fitted smooth solution: the
        velocity zero point is the uniform mean over all pixels of ``c δλ(x) / λ(x)``,
        linear in the parameter errors with gradient
        ``g = (c / N) Σ_x B(x) / λ(x)``, so its standard deviation is ``sqrt(gᵀ C g)``.
        Unlike Eq. 14, which combines per-pixel errors as if independent, it keeps the
        correlations between pixels that a smooth fitted solution has.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1e-3),
        ...                               np.diag([0.01, 0.0]), n_pixels=10)
        >>> print(f"{sol.rv_precision:.1f}")  # c * 0.1 Angstrom / 5000 Angstrom
        5995.8 m / s
        """
        x = np.arange(self._n_pixels, dtype=float)
        g = np.zeros(self._covariance.shape[0])
        chunk = 65536
        for start in range(0, x.size, chunk):
            xs = x[start:start + chunk]
            b = design_matrix(self._model, xs)
            g += (b / np.asarray(self._model(xs), dtype=float)[:, None]).sum(axis=0)
        g *= C_M_S / self._n_pixels
        return float(np.sqrt(max(g @ self._covariance @ g, 0.0))) * (u.m / u.s)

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
        if isinstance(reference, ColorWavelengthSolution):
            lam_ref = reference.wavelength(x).to_value(u.AA)
        elif isinstance(reference, Model):
            lam_ref = reference(x)
            if isinstance(lam_ref, u.Quantity):
                lam_ref = lam_ref.to_value(u.AA, equivalencies=u.spectral())
            lam_ref = np.asarray(lam_ref, dtype=float)
        elif isinstance(reference, u.Quantity):
            try:
                lam_ref = reference.to_value(u.AA, equivalencies=u.spectral())
            except u.UnitConversionError as exc:
                raise u.UnitsError(f"reference wavelengths must be a spectral length, got "
                                   f"{reference.unit} (not convertible to {u.AA})") from exc
            lam_ref = np.broadcast_to(np.asarray(lam_ref, dtype=float), x.shape) \
                if np.ndim(lam_ref) == 0 else np.asarray(lam_ref, dtype=float)
            if lam_ref.shape != x.shape:
                raise ValueError(f"reference has {lam_ref.size} wavelengths, the solution "
                                 f"{self._n_pixels} pixels")
        else:
            raise TypeError("reference must be an astropy model, a wavelength Quantity or a "
                            f"ColorWavelengthSolution, got {type(reference).__name__}")
        lam = np.asarray(self._model(x), dtype=float)
        return float(C_M_S * np.mean((lam - lam_ref) / lam_ref)) * (u.m / u.s)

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
    def _inverse_grid(self) -> np.ndarray:
        return np.linspace(-0.5, self._n_pixels - 0.5, 2 * self._n_pixels + 1)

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
        from gwcs import coordinate_frames as cf
        from gwcs import wcs as gwcs_wcs

        grid = self._inverse_grid()
        lam = np.asarray(self._model(grid), dtype=float)
        order = np.argsort(lam)
        table = models.Tabular1D(points=lam[order], lookup_table=grid[order],
                                 method="linear", bounds_error=False, fill_value=np.nan,
                                 name="wavelength_to_pixel_table")
        pick_x = Mapping((0,), n_inputs=2)
        pick_lam = Mapping((1,), n_inputs=2)
        newton = pick_x - ((pick_x | self._model.copy()) - pick_lam) \
            / (pick_x | self._derivative.copy())
        # two Newton steps: one leaves ~1e-6 pixel where the curvature per pixel is large
        # (few pixels, strong distortion); the second squares that error away
        keep_lam = Mapping((0, 1, 1)) | (newton & Identity(1))
        inverse = Mapping((0, 0)) | (table & Identity(1)) | keep_lam | newton.copy()
        inverse.name = "wavelength_to_pixel"
        forward = self._model.copy()
        if isinstance(forward, Spline1D):
            # astropy's Spline1D drops a user inverse when copied (and Spectrum copies
            # its wcs); a compound keeps it.
            forward = Identity(1) | forward
        forward.inverse = inverse
        forward.bounding_box = (-0.5, self._n_pixels - 0.5)
        detector = cf.CoordinateFrame(naxes=1, axes_type=("PIXEL",), axes_order=(0,),
                                      axes_names=("x",), unit=(u.pix,), name="detector")
        world = cf.SpectralFrame(unit=u.AA, axes_names=("wavelength",), name="world")
        return gwcs_wcs.WCS([(detector, forward), (world, None)])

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
        from specutils import Spectrum

        if spectrum is None:
            raise TypeError("apply_to_spectrum needs a spectrum: a ColorWavelengthSolution "
                            "holds no input spectrum; pass the extracted 1-D Spectrum")
        if not isinstance(spectrum, Spectrum):
            raise TypeError(f"spectrum must be a specutils Spectrum, got "
                            f"{type(spectrum).__name__}")
        if spectrum.flux.ndim != 1:
            raise ValueError(f"spectrum must be 1-D, its flux has shape {spectrum.flux.shape}")
        if spectrum.flux.shape[0] != self._n_pixels:
            raise ValueError(f"spectrum has {spectrum.flux.shape[0]} pixels but the solution "
                             f"covers {self._n_pixels}; extract it from the frame the solution "
                             "belongs to")
        axis_unit = spectrum.spectral_axis.unit
        if axis_unit != u.pix and axis_unit.physical_type != "dimensionless":
            warnings.warn(f"the spectrum already has a spectral axis in {axis_unit}; it is "
                          "replaced by this wavelength solution", ColorCalWarning,
                          stacklevel=2)
        return Spectrum(
            flux=spectrum.flux.copy(),
            wcs=copy.deepcopy(self.gwcs),
            uncertainty=_copy_uncertainty(spectrum.uncertainty),
            mask=None if spectrum.mask is None else np.array(spectrum.mask, copy=True),
            meta=copy.deepcopy(spectrum.meta),
        )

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
        from specreduce.wavesol1d import WavelengthSolution1D

        grid = np.linspace(-0.5, self._n_pixels - 0.5, 4 * self._n_pixels + 1)
        target = np.asarray(self._model(grid), dtype=float)
        if _poly_family(self._model) is not None:
            d0, d1 = (float(v) for v in self._model.domain)
            x_ref = 0.5 * (d0 + d1)
            candidates = [_power_series_in_shifted_x(self._model, x_ref)]
        else:
            x_ref = 0.5 * (self._n_pixels - 1)
            half = 0.5 * self._n_pixels
            t = (grid - x_ref) / half
            candidates = []
            for degree in range(1, _MAX_APPROX_DEGREE + 1):
                cheb = chebyshev.chebfit(t, target, degree)
                candidates.append(Polynomial(chebyshev.cheb2poly(cheb))(
                    Polynomial([0.0, 1.0 / half])).coef)
        best, best_err = None, np.inf
        for coef in candidates:
            p2w = models.Shift(-x_ref) | models.Polynomial1D(
                len(coef) - 1, **{f"c{i}": float(c) for i, c in enumerate(coef)})
            err = float(np.max(np.abs(p2w(grid) - target)))
            if err < best_err:
                best, best_err = p2w, err
            if err <= _SPECREDUCE_TOLERANCE:
                break
        if best_err > _SPECREDUCE_TOLERANCE:
            warnings.warn(f"the specreduce polynomial (degree {best[1].degree}) reproduces the "
                          f"{type(self._model).__name__} wavelength model only to "
                          f"{best_err:.3g} Angstrom, not {_SPECREDUCE_TOLERANCE} Angstrom; "
                          "keep using this solution's gwcs where that matters",
                          ColorCalWarning, stacklevel=2)
        return WavelengthSolution1D(best, (0, self._n_pixels), u.AA)

    # ------------------------------------------------------------------ files
    def _tree(self) -> dict:
        meta = copy.deepcopy(self._meta)
        meta["format"] = FORMAT_NAME
        meta["format_version"] = FORMAT_VERSION
        tree = {
            "wcs": self.gwcs,
            "wavelength_uncertainty": self.wavelength_uncertainty(),
            "rv_precision": self.rv_precision,
            "covariance": self._covariance.copy(),
            "meta": meta,
            "model": self._model.copy(),
            "n_pixels": self._n_pixels,
            "dispersion_axis": self._dispersion_axis,
            "quality": dict(self._quality),
            "reference_model": self.reference_model,
            "drift": None if self._drift is None
            else {k: list(v) for k, v in self._drift.items()},
        }
        if self._samples is not None:
            tree["samples"] = self.samples
        return tree

    def write(self, path: str | os.PathLike, *, overwrite: bool = False) -> None:
        """Write the solution to an ASDF file, atomically.

        The tree holds ``wcs``, ``wavelength_uncertainty`` (Quantity per pixel),
        ``rv_precision`` (Quantity, m/s), ``covariance``, ``meta`` (with ``format``
        ``"specutils-colorcal solution"``, ``format_version`` and ``package_version``),
        and ``model``, ``n_pixels``, ``dispersion_axis``, ``quality``, ``samples`` (if
        any), ``reference_model`` and ``drift`` for `read`.

        Parameters
        ----------
        path : str or path-like
            Output file (``.asdf``).
        overwrite : bool, optional
            Replace an existing file; otherwise `OutputExistsError` is raised and the
            file is left untouched.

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
        import asdf

        tree = self._tree()
        with atomic_output(path, overwrite=overwrite) as tmp:
            asdf.AsdfFile(tree).write_to(tmp)

    @classmethod
    def read(cls, path: str | os.PathLike) -> ColorWavelengthSolution:
        """Read a solution written by `write`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        SolutionFileError
            If the file is not ASDF, not a specutils-colorcal solution, damaged, or of a
            newer format version than this package reads.
        """
        import asdf

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"solution file {path} does not exist")
        try:
            handle = asdf.open(path, lazy_load=False, memmap=False)
        except Exception as exc:  # asdf raises several types for a non-ASDF file
            raise SolutionFileError(
                f"{path} is not an ASDF file ({exc}); a solution is written by "
                "ColorWavelengthSolution.write or 'colorcal calibrate --output'") from exc
        with handle as af:
            tree = af.tree
            meta = tree.get("meta")
            if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
                found = meta.get("format") if isinstance(meta, dict) else None
                raise SolutionFileError(
                    f"{path} is not a specutils-colorcal solution (meta.format is {found!r}, "
                    f"expected {FORMAT_NAME!r}); create one with ColorWavelengthSolution.write "
                    "or 'colorcal calibrate --output'")
            version = meta.get("format_version")
            if isinstance(version, bool) or not isinstance(version, numbers.Integral):
                raise SolutionFileError(f"{path} has no valid meta.format_version "
                                        f"(found {version!r}); the file is damaged, "
                                        "write it again")
            if version < 1:
                raise SolutionFileError(
                    f"{path} claims solution format version {version}, which no "
                    "specutils-colorcal release wrote (versions start at 1); the file is "
                    "damaged or not ours, write it again")
            if version > FORMAT_VERSION:
                raise SolutionFileError(
                    f"{path} uses solution format version {version}, newer than version "
                    f"{FORMAT_VERSION} read by specutils-colorcal {_package_version()} "
                    f"(file written by {meta.get('package_version', 'an unknown version')}); "
                    "upgrade specutils-colorcal to read it")
            missing = [k for k in ("model", "covariance", "n_pixels") if k not in tree]
            if missing:
                raise SolutionFileError(f"{path} lacks the solution keys {missing}; the file "
                                        "is damaged, write it again")
            meta = {k: v for k, v in meta.items() if k not in _FORMAT_KEYS}
            samples = tree.get("samples")
            try:
                return cls(
                    tree["model"], np.array(tree["covariance"], dtype=float),
                    n_pixels=int(tree["n_pixels"]),
                    dispersion_axis=int(tree.get("dispersion_axis", 1)),
                    samples=None if samples is None else Table(samples, copy=True),
                    quality=copy.deepcopy(dict(tree.get("quality") or {})),
                    meta=copy.deepcopy(meta),
                    reference_model=tree.get("reference_model"),
                    drift=tree.get("drift"),
                )
            except (TypeError, ValueError) as exc:
                raise SolutionFileError(f"{path} holds an invalid solution ({exc}); "
                                        "write it again") from exc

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
        from astropy.io import fits

        with warnings.catch_warnings():
            # gwcs names the unit with the VOUnit formatter, which deprecates 'Angstrom';
            # FITS itself accepts 'Angstrom'.
            warnings.filterwarnings("ignore", message=".*Angstrom.*deprecated.*",
                                    category=u.UnitsWarning)
            header, tables = self.gwcs.to_fits(bounding_box=(0, self._n_pixels - 1),
                                               sampling=sampling)
        primary = fits.PrimaryHDU(self.wavelength_uncertainty().to_value(u.AA), header=header)
        primary.header["BUNIT"] = ("Angstrom", "1-sigma wavelength uncertainty")
        primary.header["RVPREC"] = (self.rv_precision.to_value(u.m / u.s),
                                    "[m/s] velocity zero-point error of the solution")
        primary.header["CCFORMAT"] = (FORMAT_NAME, "file layout")
        primary.header["CCFMTVER"] = (FORMAT_VERSION, "file layout version")
        primary.header["CCVERS"] = (str(self._meta.get("package_version")),
                                    "specutils-colorcal version")
        for key, hdr_key in (("method", "CCMETHOD"), ("converged", "CCCONV")):
            value = self._quality.get(key)
            if isinstance(value, (str, bool, int, float)):
                primary.header[hdr_key] = value
        tables = tables if isinstance(tables, list) else [tables]
        return fits.HDUList([primary, *tables])

    def write_fits(self, path: str | os.PathLike, *, overwrite: bool = False,
                   sampling: float = 1.0) -> None:
        """Write the FITS ``-TAB`` export of `to_fits` to ``path``, atomically.

        The model and covariance are kept only in the ASDF file (`write`); the FITS file
        is for readers of FITS WCS (astropy.wcs, DS9, IRAF-style tools).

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
        hdul = self.to_fits(sampling=sampling)
        with atomic_output(path, overwrite=overwrite) as tmp:
            hdul.writeto(tmp)

    # ------------------------------------------------------------------ QA and dunders
    def plot(self, *, figure=None):
        """The QA figure of `~specutils_colorcal.plotting.plot_solution_qa`.

        Returns
        -------
        `matplotlib.figure.Figure`
        """
        from .plotting import plot_solution_qa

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
        if not (_models_equal(self._model, other._model)
                and _models_equal(self._reference_model, other._reference_model)):
            return False
        if not np.array_equal(self._covariance, other._covariance):
            return False
        if (self._quality, self._drift) != (other._quality, other._drift):
            return False
        if not _values_equal(self._meta, other._meta):
            return False
        return _tables_equal(self._samples, other._samples)

    __hash__ = None  # mutable-looking value object: equal objects need not share a hash


def _copy_uncertainty(uncertainty):
    """A copy of an NDUncertainty that is not tied to its parent spectrum."""
    if uncertainty is None:
        return None
    return type(uncertainty)(np.array(uncertainty.array, copy=True), unit=uncertainty.unit)


def _models_equal(a: Model | None, b: Model | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if type(a) is not type(b):
        return False
    if isinstance(a, Spline1D):
        return (a.degree == b.degree and np.array_equal(a.t, b.t)
                and np.array_equal(a.c, b.c))
    same = np.array_equal(a.parameters, b.parameters)
    for attr in ("domain", "window"):
        if hasattr(a, attr):
            same = same and tuple(getattr(a, attr) or ()) == tuple(getattr(b, attr) or ())
    return bool(same)


def _values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_values_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_values_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, (np.ndarray, u.Quantity)) or isinstance(b, (np.ndarray, u.Quantity)):
        try:
            return bool(np.all(a == b)) and np.shape(a) == np.shape(b)
        except (TypeError, ValueError, u.UnitsError):
            return False
    return bool(a == b)


def _tables_equal(a: Table | None, b: Table | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if a.colnames != b.colnames or len(a) != len(b):
        return False
    for name in a.colnames:
        ca, cb = a[name], b[name]
        if getattr(ca, "unit", None) != getattr(cb, "unit", None):
            return False
        if not np.array_equal(np.asarray(ca), np.asarray(cb)):
            return False
    return True
