"""A solution seen by the ecosystem: gwcs, specutils spectra, specreduce.

* `build_gwcs` - a 1-D gwcs with an explicit inverse and a bounding box (gwcs' own
  numerical inverse is 2-D only);
* `apply_to_spectrum` - a new specutils `~specutils.Spectrum` on that gwcs;
* `to_specreduce` - a `specreduce.wavesol1d.WavelengthSolution1D`, whose ``p2w`` must
  be ``Shift | Polynomial1D``.
"""

from __future__ import annotations

import copy

import astropy.units as u
import numpy as np
from astropy.modeling import Model, models
from astropy.modeling.models import Identity, Mapping
from astropy.modeling.spline import Spline1D
from numpy.polynomial import Polynomial, chebyshev

from .._utils.warn import warn
from ..fit.models import polynomial_family, power_series

__all__ = ["inverse_grid", "build_gwcs", "apply_to_spectrum", "to_specreduce",
           "copy_uncertainty"]

_SPECREDUCE_TOLERANCE = 1e-6  # Angstrom
_MAX_APPROX_DEGREE = 25


def inverse_grid(n_pixels: int) -> np.ndarray:
    """The half-pixel grid over ``-0.5 .. n_pixels - 0.5`` of the inverse table."""
    return np.linspace(-0.5, n_pixels - 0.5, 2 * n_pixels + 1)


def build_gwcs(model: Model, derivative: Model, n_pixels: int):
    """The 1-D `gwcs.wcs.WCS` of a wavelength model (see ``ColorWavelengthSolution.gwcs``)."""
    from gwcs import coordinate_frames as cf
    from gwcs import wcs as gwcs_wcs

    grid = inverse_grid(n_pixels)
    lam = np.asarray(model(grid), dtype=float)
    order = np.argsort(lam)
    table = models.Tabular1D(points=lam[order], lookup_table=grid[order],
                             method="linear", bounds_error=False, fill_value=np.nan,
                             name="wavelength_to_pixel_table")
    pick_x = Mapping((0,), n_inputs=2)
    pick_lam = Mapping((1,), n_inputs=2)
    newton = pick_x - ((pick_x | model.copy()) - pick_lam) / (pick_x | derivative.copy())
    # two Newton steps: one leaves ~1e-6 pixel where the curvature per pixel is large
    # (few pixels, strong distortion); the second squares that error away
    keep_lam = Mapping((0, 1, 1)) | (newton & Identity(1))
    inverse = Mapping((0, 0)) | (table & Identity(1)) | keep_lam | newton.copy()
    inverse.name = "wavelength_to_pixel"
    forward = model.copy()
    if isinstance(forward, Spline1D):
        # astropy's Spline1D drops a user inverse when copied (and Spectrum copies
        # its wcs); a compound keeps it.
        forward = Identity(1) | forward
    forward.inverse = inverse
    forward.bounding_box = (-0.5, n_pixels - 0.5)
    detector = cf.CoordinateFrame(naxes=1, axes_type=("PIXEL",), axes_order=(0,),
                                  axes_names=("x",), unit=(u.pix,), name="detector")
    world = cf.SpectralFrame(unit=u.AA, axes_names=("wavelength",), name="world")
    return gwcs_wcs.WCS([(detector, forward), (world, None)])


def copy_uncertainty(uncertainty):
    """A copy of an NDUncertainty that is not tied to its parent spectrum."""
    if uncertainty is None:
        return None
    return type(uncertainty)(np.array(uncertainty.array, copy=True), unit=uncertainty.unit)


def apply_to_spectrum(gwcs, n_pixels: int, spectrum):
    """A new `~specutils.Spectrum` with copies of ``spectrum``'s data on ``gwcs``."""
    from specutils import Spectrum

    if spectrum is None:
        raise TypeError("apply_to_spectrum needs a spectrum: a ColorWavelengthSolution "
                        "holds no input spectrum; pass the extracted 1-D Spectrum")
    if not isinstance(spectrum, Spectrum):
        raise TypeError(f"spectrum must be a specutils Spectrum, got "
                        f"{type(spectrum).__name__}")
    if spectrum.flux.ndim != 1:
        raise ValueError(f"spectrum must be 1-D, its flux has shape {spectrum.flux.shape}")
    if spectrum.flux.shape[0] != n_pixels:
        raise ValueError(f"spectrum has {spectrum.flux.shape[0]} pixels but the solution "
                         f"covers {n_pixels}; extract it from the frame the solution "
                         "belongs to")
    axis_unit = spectrum.spectral_axis.unit
    if axis_unit != u.pix and axis_unit.physical_type != "dimensionless":
        warn(f"the spectrum already has a spectral axis in {axis_unit}; it is "
             "replaced by this wavelength solution")
    return Spectrum(
        flux=spectrum.flux.copy(),
        wcs=copy.deepcopy(gwcs),
        uncertainty=copy_uncertainty(spectrum.uncertainty),
        mask=None if spectrum.mask is None else np.array(spectrum.mask, copy=True),
        meta=copy.deepcopy(spectrum.meta),
    )


def to_specreduce(model: Model, n_pixels: int):
    """A `specreduce.wavesol1d.WavelengthSolution1D` of a wavelength model.

    Polynomial families are re-expressed exactly as a power series in ``x - x_ref``;
    a spline by the lowest polynomial degree (up to 25) that agrees to 1e-6 Å.
    """
    from specreduce.wavesol1d import WavelengthSolution1D

    grid = np.linspace(-0.5, n_pixels - 0.5, 4 * n_pixels + 1)
    target = np.asarray(model(grid), dtype=float)
    if polynomial_family(model) is not None:
        d0, d1 = (float(v) for v in model.domain)
        x_ref = 0.5 * (d0 + d1)
        candidates = [power_series(model, x_ref)]
    else:
        x_ref = 0.5 * (n_pixels - 1)
        half = 0.5 * n_pixels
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
        warn(f"the specreduce polynomial (degree {best[1].degree}) reproduces the "
             f"{type(model).__name__} wavelength model only to {best_err:.3g} Angstrom, "
             f"not {_SPECREDUCE_TOLERANCE} Angstrom; keep using this solution's gwcs "
             "where that matters")
    return WavelengthSolution1D(best, (0, n_pixels), u.AA)
