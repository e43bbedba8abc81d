"""Reference and distorted wavelength solutions (the paper's Section 3)."""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_int
from ._common import make_rng

__all__ = ["linear_reference", "distorted_solutions"]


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
    gen = make_rng(rng, seed)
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
