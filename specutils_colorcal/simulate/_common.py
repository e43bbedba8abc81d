"""Helpers shared by the frame simulators (private to `specutils_colorcal.simulate`)."""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, as_wavelength_angstrom, positive_float, positive_int
from ..bayer.pattern import cfa_labels, validate_pattern

__all__ = ["make_rng", "mosaic_geometry", "trace_profile", "trace_slice", "mosaic", "record",
           "frame_meta"]


def make_rng(rng=None, seed=None) -> np.random.Generator:
    if rng is not None and seed is not None:
        raise TypeError("give rng or seed, not both")
    if rng is None:
        return np.random.default_rng(seed)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def mosaic_geometry(pattern, dispersion_axis, wavelength):
    """Validated CFA pattern and the true wavelength (Å) along the dispersion."""
    pattern = validate_pattern(pattern)
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lam = as_wavelength_angstrom(wavelength, "wavelength")
    if lam.ndim != 1 or lam.size < 4:
        raise ValueError("wavelength must be a 1-D Quantity of at least 4 pixels")
    return pattern, lam


def trace_centres(trace_center, n_rows: int, n: int):
    """The trace centre: a float (a straight trace) or one value per column.

    ``trace_center`` may be None (the middle row), a number, an array of ``n`` values
    or a callable ``f(x) -> centre`` of the column index (a tilted or curved trace).
    Returns a float or an array of shape (n,).
    """
    if trace_center is None:
        return (n_rows - 1) / 2.0
    if callable(trace_center):
        values = np.asarray(trace_center(np.arange(n, dtype=float)), dtype=float)
    elif np.ndim(trace_center) == 0:
        return float(trace_center)
    else:
        values = np.asarray(trace_center, dtype=float)
    values = np.broadcast_to(values, (n,)).astype(float)
    if not np.all(np.isfinite(values)):
        raise ValueError("trace_center must be finite at every column")
    return values


def trace_profile(n_rows, trace_center, trace_sigma, n: int = 1):
    """(n_rows, Gaussian profile with peak 1, centre, sigma) of a simulated trace.

    The profile has shape (n_rows,) for a straight trace, (n_rows, n) when the centre is
    given per column (see `trace_centres`).
    """
    n_rows = positive_int(n_rows, "n_rows", minimum=2)
    centre = trace_centres(trace_center, n_rows, n)
    sigma = (min(n_rows / 8.0, 8.0) if trace_sigma is None
             else positive_float(trace_sigma, "trace_sigma"))
    rows = np.arange(n_rows, dtype=float)
    if np.ndim(centre) == 0:
        return n_rows, np.exp(-0.5 * ((rows - centre) / sigma) ** 2), centre, sigma
    return n_rows, np.exp(-0.5 * ((rows[:, None] - centre[None, :]) / sigma) ** 2), centre, sigma


def trace_slice(centre, sigma, n_rows) -> slice:
    """Cross-dispersion indices within 4 sigma of the trace centre (at every column)."""
    half = int(np.ceil(4 * sigma))
    return slice(max(0, int(np.floor(np.min(centre))) - half),
                 min(n_rows, int(np.ceil(np.max(centre))) + half + 1))


def mosaic(along, profile, pattern, dispersion_axis):
    """Expected electrons of a CFA mosaic: ``along[label](x) * profile(r)`` per pixel."""
    n = next(iter(along.values())).size
    n_rows = profile.shape[0]
    shape = (n_rows, n) if dispersion_axis == 1 else (n, n_rows)
    labels = cfa_labels(pattern, shape)
    across = profile if profile.ndim == 2 else profile[:, None]  # (n_rows, n or 1)
    if dispersion_axis == 0:
        across = across.T
    expected = np.zeros(shape)
    for letter, values in along.items():
        field = values if dispersion_axis == 1 else values[:, None]
        expected = np.where(labels == letter, field * across, expected)
    return expected


def record(expected, detector, gen, pedestal, response=None):
    """ADU after the detector (noise when ``gen`` is a generator), pedestal removed.

    ``response`` maps collected electrons to the electrons read (a non-linear well).
    """
    if gen is None:
        return (expected if response is None else response(expected)) / detector.gain
    return detector.expose(expected, gen, pedestal=pedestal, response=response) - pedestal


def frame_meta(pattern, detector, pedestal, exptime, imagetyp, obj) -> dict:
    """The FITS keywords colour cameras write, for a simulated frame."""
    return {
        "BAYERPAT": pattern, "XBAYROFF": 0, "YBAYROFF": 0, "ROWORDER": "TOP-DOWN",
        "GAIN": detector.gain, "RDNOISE": detector.read_noise,
        "SATURATE": detector.saturation_after_bias(pedestal),
        "EXPTIME": as_quantity(exptime, u.s, "exptime").value, "BUNIT": "adu",
        "IMAGETYP": imagetyp, "OBJECT": obj,
    }
