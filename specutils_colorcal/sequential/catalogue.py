"""Catalogues of candidate filters for the filter-set designer.

A catalogue is a `~specutils_colorcal.sequential.FilterSet` with one column per
candidate filter: its transmission times the monochrome sensor's QE, as every filter
set here. Three parametric families, each with a floor of out-of-band transmission
(``floor``, default 1e-3 - optical density 3, typical of coloured-glass and interference
filters):

``gaussian_filters`` (``g<centre>w<fwhm>``)
    ``floor + (peak - floor) exp(-(λ - c)² / 2σ²)``, σ = FWHM / 2.355.
``tophat_filters`` (``t<centre>w<width>``)
    A band ``width`` wide with logistic edges of 10-90 % width ``edge`` (default 1 %
    of the centre wavelength, the steepness of common hard-coated interference
    filters).
``edge_filters`` (``lp<edge>w<width>`` long-pass, ``sp<edge>w<width>`` short-pass)
    A logistic edge at ``edge`` with a 10-90 % rise over ``width``.

Centres, widths and edges are in Å (Quantities). `default_catalogue` spans a
wavelength range with all three families; `combine_candidates` joins catalogues (and
user ECSV filter sets) on one wavelength grid.
"""

from __future__ import annotations

import itertools
import os

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_float
from ..exceptions import SensorFileError
from .filters import FilterSet, model_monochrome_qe, resolve_filters

__all__ = ["gaussian_filters", "tophat_filters", "edge_filters", "default_catalogue",
           "combine_candidates", "DEFAULT_GRID"]

#: Wavelength grid (Å) of the parametric families unless one is given.
DEFAULT_GRID = (3500.0, 9500.0, 5.0)
_RISE = 2.0 * np.log(9.0)  # a logistic rises from 10 % to 90 % over 4.39 scale lengths


def _grid(wavelength):
    if wavelength is None:
        lo, hi, step = DEFAULT_GRID
        return np.arange(lo, hi + 0.5 * step, step)
    lam = np.asarray(as_quantity(wavelength, u.AA, "wavelength").value, dtype=float)
    if lam.ndim != 1 or lam.size < 4 or np.any(np.diff(lam) <= 0):
        raise ValueError("wavelength must be an increasing 1-D grid of at least 4 values")
    return lam


def _qe(lam, qe):
    if qe is None:
        return model_monochrome_qe(lam)
    if callable(qe):
        return np.asarray(qe(lam * u.AA), dtype=float)
    values = np.asarray(qe, dtype=float)
    if values.shape != lam.shape:
        raise ValueError(f"qe must be a callable or one value per wavelength ({lam.size})")
    return values


def _logistic(z):
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def _values(quantity, name):
    return np.atleast_1d(as_quantity(quantity, u.AA, name).value).astype(float).ravel()


def _family(kind, curves, lam, qe, floor, peak, meta) -> FilterSet:
    floor = positive_float(floor, "floor", allow_zero=True)
    peak = positive_float(peak, "peak")
    if not floor < peak <= 1.0:
        raise ValueError(f"need 0 <= floor < peak <= 1, got floor={floor}, peak={peak}")
    response = _qe(lam, qe)
    table = {name: (floor + (peak - floor) * shape) * response for name, shape in curves}
    if len(table) < 2:
        raise ValueError(f"{len(table)} {kind} filter(s): a filter set holds at least two; "
                         "give more centres (edges) or widths")
    return FilterSet(lam * u.AA, table, name=f"{kind} filters",
                     meta={"family": kind, "floor": floor, "peak": peak, **meta})


def gaussian_filters(centres, fwhm, *, wavelength=None, qe=None, floor: float = 1e-3,
                     peak: float = 0.9) -> FilterSet:
    """Gaussian band-pass filters of every centre and FWHM (times the sensor's QE).

    Parameters
    ----------
    centres, fwhm : `~astropy.units.Quantity`
        Centre wavelengths and full widths at half maximum (every combination).
    wavelength : `~astropy.units.Quantity`, optional
        Grid (default 3500-9500 Å every 5 Å).
    qe : callable or array-like, optional
        QE of the monochrome sensor on the grid (default
        `~specutils_colorcal.sequential.filters.model_monochrome_qe`).
    floor, peak : float
        Out-of-band and peak transmission.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential.catalogue import gaussian_filters
    >>> gaussian_filters([5000, 6000] * u.AA, [400] * u.AA).colors
    ('g5000w400', 'g6000w400')
    """
    lam = _grid(wavelength)
    curves = [(f"g{c:.0f}w{w:.0f}", np.exp(-0.5 * ((lam - c) / (w / 2.3548)) ** 2))
              for c, w in itertools.product(_values(centres, "centres"), _values(fwhm, "fwhm"))]
    return _family("gaussian", curves, lam, qe, floor, peak, {})


def tophat_filters(centres, widths, *, edge=None, wavelength=None, qe=None,
                   floor: float = 1e-3, peak: float = 0.9) -> FilterSet:
    """Top-hat band-pass filters with soft edges, every centre and width.

    ``edge`` (a Quantity) is the 10-90 % width of each edge, default 1 % of the centre
    wavelength. Other parameters as `gaussian_filters`.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential.catalogue import tophat_filters
    >>> hat = tophat_filters([5500] * u.AA, [1000, 2000] * u.AA)
    >>> hat.colors
    ('t5500w1000', 't5500w2000')
    """
    lam = _grid(wavelength)
    curves = []
    for c, w in itertools.product(_values(centres, "centres"), _values(widths, "widths")):
        soft = 0.01 * c if edge is None else float(as_quantity(edge, u.AA, "edge").value)
        s = soft / _RISE
        shape = _logistic((lam - (c - w / 2)) / s) * _logistic(((c + w / 2) - lam) / s)
        curves.append((f"t{c:.0f}w{w:.0f}", shape))
    return _family("top-hat", curves, lam, qe, floor, peak, {})


def edge_filters(edges, widths, *, kind: str = "both", wavelength=None, qe=None,
                 floor: float = 1e-3, peak: float = 0.9) -> FilterSet:
    """Long-pass (``lp``) and/or short-pass (``sp``) edge filters.

    Parameters
    ----------
    edges, widths : `~astropy.units.Quantity`
        Edge wavelengths (50 % transmission) and 10-90 % rise widths.
    kind : {"both", "long", "short"}
    wavelength, qe, floor, peak :
        As `gaussian_filters`.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential.catalogue import edge_filters
    >>> edge_filters([6000] * u.AA, [200] * u.AA).colors
    ('lp6000w200', 'sp6000w200')
    """
    if kind not in ("both", "long", "short"):
        raise ValueError(f"kind must be 'both', 'long' or 'short', got {kind!r}")
    lam = _grid(wavelength)
    signs = {"long": [("lp", 1.0)], "short": [("sp", -1.0)],
             "both": [("lp", 1.0), ("sp", -1.0)]}[kind]
    curves = []
    for e, w in itertools.product(_values(edges, "edges"), _values(widths, "widths")):
        for prefix, sign in signs:
            curves.append((f"{prefix}{e:.0f}w{w:.0f}", _logistic(sign * (lam - e) * _RISE / w)))
    return _family("edge", curves, lam, qe, floor, peak, {})


def default_catalogue(wavelength_range, *, step=100 * u.AA, qe=None,
                      families=("gaussian", "tophat", "edge")) -> FilterSet:
    """Candidates spanning ``wavelength_range`` ± 200 Å every ``step``.

    Gaussians of FWHM 250, 500 and 1000 Å, top-hats 250, 500 and 1000 Å wide, and
    long- and short-pass edges rising over 100 and 400 Å.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential.catalogue import default_catalogue
    >>> len(default_catalogue([4700, 7000] * u.AA).colors)
    280
    """
    rng = np.sort(_values(wavelength_range, "wavelength_range"))
    if rng.size != 2:
        raise ValueError("wavelength_range must be two wavelengths")
    h = positive_float(float(as_quantity(step, u.AA, "step").value), "step")
    centres = np.arange(rng[0] - 200.0, rng[1] + 200.0 + 0.5 * h, h) * u.AA
    makers = {
        "gaussian": lambda: gaussian_filters(centres, [250, 500, 1000] * u.AA, qe=qe),
        "tophat": lambda: tophat_filters(centres, [250, 500, 1000] * u.AA, qe=qe),
        "edge": lambda: edge_filters(centres, [100, 400] * u.AA, qe=qe),
    }
    unknown = [f for f in families if f not in makers]
    if unknown or not families:
        raise ValueError(f"families must be among {tuple(makers)}, got {families!r}")
    return combine_candidates(*(makers[f]() for f in families))


def combine_candidates(*sets, wavelength=None) -> FilterSet:
    """One catalogue from several filter sets (or ECSV paths), on one wavelength grid.

    The grid is ``wavelength`` or the first set's, restricted to where every set is
    tabulated; each set's curves are interpolated onto it (PCHIP, as
    `~specutils_colorcal.SensorResponse` does). A filter name that appears twice gets a
    suffix (``-2``, ...).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential import FilterSet
    >>> from specutils_colorcal.sequential.catalogue import combine_candidates, gaussian_filters
    >>> both = combine_candidates(gaussian_filters([5000, 6000] * u.AA, [400] * u.AA),
    ...                           FilterSet.broadband())
    >>> both.colors, both.wavelength_range
    (('g5000w400', 'g6000w400', 'B', 'G', 'R', 'I'), <Quantity [3800., 8000.] Angstrom>)
    """
    if not sets:
        raise ValueError("give at least one filter set")
    sets = [resolve_filters(s) if isinstance(s, (str, os.PathLike)) else s for s in sets]
    for s in sets:
        if not hasattr(s, "evaluate_angstrom"):
            raise TypeError(f"candidates must be FilterSets (or sensor responses) or ECSV "
                            f"paths, got {type(s).__name__}")
    lam = (sets[0].wavelength.to_value(u.AA) if wavelength is None
           else _grid(wavelength))
    lo = max(s.wavelength_range[0].value for s in sets)
    hi = min(s.wavelength_range[1].value for s in sets)
    lam = lam[(lam >= lo) & (lam <= hi)]
    if lam.size < 4:
        raise SensorFileError(f"the filter sets share too little wavelength range "
                              f"({lo:g}-{hi:g} Angstrom) to be combined")
    table, meta = {}, {"combined from": ", ".join(str(s.name) for s in sets)}
    for s in sets:
        qe, _ = s.evaluate_angstrom(lam)
        for name, values in zip(s.colors, qe):
            key, i = name, 2
            while key in table:
                key, i = f"{name}-{i}", i + 1
            table[key] = np.maximum(values, 0.0)
    return FilterSet(lam * u.AA, table, name="filter catalogue", meta=meta)
