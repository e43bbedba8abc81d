"""λ(x) from the continuum's colours through a prior sensor curve: where the lines are.

With a prior curve (a built-in camera model, or another unit's file), the continuum
frame says roughly which wavelength falls on each column - the method itself, with a
curve that is not this unit's. `colour_solution` does it in two steps:

1. **a first guess without any reference**: each colour's counts are interpolated to
   every column and smoothed, their fractions compared with the prior's fractions on
   a 2 Å grid, the nearest wavelength taken at every 8th column (where the lamp is
   bright enough), and a quadratic fitted robustly to these (soft-L1 loss);
2. **the package's calibrator** (`~specutils_colorcal.ColorFractionCalibrator`, the
   forward model, a cubic λ(x)) from that guess, with the prior as the sensor.

A prior curve of the camera model, not of this unit, gives λ(x) to ~10-20 Å (tens of
Å at the ends where the response is weak): far too coarse for a calibration, enough
to tell which line is which. Should the calibrator not converge, the first guess is
used (the identification's tolerance is widened to match).
"""

from __future__ import annotations

import copy

import astropy.units as u
import numpy as np
from scipy.optimize import least_squares

from .._utils.warn import collect_warnings
from ..exceptions import CalibrationError
from .arc import flat_samples

__all__ = ["colour_lookup", "colour_solution"]


def colour_lookup(ex, prior, *, step: int = 8):
    """(columns, wavelength, weight) matching the continuum's colours to ``prior``'s."""
    from scipy.ndimage import uniform_filter1d

    x, colour, counts, npix, full = (a.ravel() for a in flat_samples(ex))
    ok = np.isfinite(counts) & (npix == full) & (npix > 0)
    n = ex.n_dispersion
    cols = np.arange(n, dtype=float)
    planes = []
    for c in range(3):
        sel = ok & (colour == c)
        if np.count_nonzero(sel) < 10:
            raise CalibrationError("the continuum lacks samples of one colour; cannot "
                                   "bootstrap from the prior curve")
        xs, ys = x[sel].astype(float), counts[sel]
        order = np.argsort(xs)
        plane = np.interp(cols, xs[order], ys[order])
        planes.append(uniform_filter1d(plane, 15, mode="nearest"))
    planes = np.clip(np.array(planes), 0.0, None)
    total = planes.sum(axis=0)
    bright = total > 0.02 * np.max(total)
    frac = planes / np.where(total > 0, total, 1.0)
    lo, hi = (float(v) for v in prior.wavelength_range.to_value(u.AA))
    grid = np.arange(lo, hi, 2.0)
    qe, _ = prior.evaluate_angstrom(grid, ["R", "G", "B"])
    qe = np.nan_to_num(qe)
    qsum = qe.sum(axis=0)
    usable = qsum > 1e-3 * np.max(qsum)
    ref = qe[:, usable] / qsum[usable]
    grid = grid[usable]
    pick = np.arange(0, n, step)
    pick = pick[bright[pick]]
    d = np.sum((frac[:, pick, None] - ref[:, None, :]) ** 2, axis=0)
    lam = grid[np.argmin(d, axis=1)]
    return pick.astype(float), lam, total[pick]


def _first_guess(ex, prior):
    x, lam, weight = colour_lookup(ex, prior)
    if x.size < 10:
        raise CalibrationError("the continuum is too faint or too short to bootstrap λ(x) "
                               "from the prior curve; give reference=")
    n = ex.n_dispersion
    t = (x - 0.5 * (n - 1)) / (0.5 * n)
    V = np.vander(t, 3, increasing=True)
    w = np.sqrt(weight / np.max(weight))
    coef0 = np.linalg.lstsq(V * w[:, None], lam * w, rcond=None)[0]
    fit = least_squares(lambda c: (V @ c - lam) * w, coef0, loss="soft_l1", f_scale=20.0)
    resid = lam - V @ fit.x
    scatter = 1.4826 * float(np.median(np.abs(resid)))
    coef = np.polynomial.polynomial.Polynomial(fit.x)

    def model(px):
        return coef((np.asarray(px, float) - 0.5 * (n - 1)) / (0.5 * n))

    return model, scatter


def colour_solution(frame, ex, prior, *, extraction):
    """λ(x) of the continuum through ``prior``: (callable px -> Å, how, scatter Å).

    ``extraction`` is the characterisation's (`ExtractionOptions
    <specutils_colorcal.extract.ExtractionOptions>`, its ``pattern`` set).
    """
    from astropy.modeling import models

    from ..calibrate.calibrator import ColorFractionCalibrator
    from ..extract import ExtractionOptions
    from ..fit.options import FitOptions

    guess, scatter = _first_guess(ex, prior)
    n = ex.n_dispersion
    xg = np.arange(n, dtype=float)
    coef = np.polynomial.polynomial.polyfit(xg, guess(xg), 2)
    reference = models.Polynomial1D(2, c0=coef[0], c1=coef[1], c2=coef[2])
    # The prior is not the sensor calibrated with: a copy under another name, so that
    # the once-per-process warning about a built-in curve is kept for the user's own
    # calibrations (this fit's warnings are not theirs either: collected, dropped).
    sensor = copy.copy(prior)
    sensor.name = f"prior {prior.label}"
    window = extraction.replace(background="none", reject=False,
                                window_drift_limit=ExtractionOptions().window_drift_limit)
    cal = ColorFractionCalibrator(sensor, reference, min_snr=0.0, extraction=window,
                                  fit=FitOptions(search_range=max(100.0, 5 * scatter) * u.AA))
    try:
        with collect_warnings():
            sol = cal.fit(frame)
    except CalibrationError:
        return guess, "colour lookup through the prior", max(scatter, 20.0)
    lam = np.asarray(sol.wavelength().to_value(u.AA), dtype=float)
    return (lambda px: np.interp(px, xg, lam)), "calibrator with the prior", 20.0
