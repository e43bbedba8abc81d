"""`design_filter_set`: the filters a sequential-filter instrument should carry.

The paper leaves "optimized filter construction" to future work; here it is an
experimental design problem. From a catalogue of candidate filters
(`specutils_colorcal.sequential.catalogue`: Gaussian, top-hat and edge families, or
measured curves from ECSV files), choose ``n`` whose sequential-filter calibration has
the lowest Cramér-Rao bound on the velocity zero point - the calibrator's own bound
(`specutils_colorcal.planner`), with one lamp-drift factor per exposure marginalised
(``fit_drift``), the flux free at every position, every filter exposed so that its
brightest pixel fills ``fill_fraction`` of the well.

Search
    ``exhaustive`` tries every subset; ``exchange`` starts from ``n`` candidates spread
    evenly over the range and exchanges members with candidates, one at a time, as long
    as an exchange lowers the bound (Fedorov's exchange algorithm, which finds a local
    optimum). ``auto`` is exhaustive for up to 2000
    subsets. The search evaluates the bound on a coarser grid of ``design_pixels``
    positions (the bound scales with the number of positions, not the ranking); the
    design found is then evaluated on the full set-up.

Fair comparisons
    A set of K filters takes K exposures. `compare_filter_sets` and the design's
    ``comparison`` give every set the same *total* exposure budget (the designed
    set's ``n x exposures``, shared equally by each set's filters), the same detector,
    lamp, range and trace, and each exposure filled to the same fraction of the well,
    so absolute throughput (a filter's peak transmission) does not favour a set: only
    the shapes of the curves and their number do.

Written by hand: the greedy and exchange search (a few dozen lines); the bound is the
calibrator's Fisher information.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from typing import Literal

import astropy.units as u
import numpy as np

from .._utils.validation import positive_int
from ..planner.information import Bound, zero_point_bound
from ..planner.predict import predict_setup
from ..fit.options import FitOptions
from ..planner.instrument import Setup, make_setup, setup_keywords
from .catalogue import combine_candidates
from .filters import FilterSet

__all__ = ["FilterDesign", "design_filter_set", "compare_filter_sets", "filter_set_bound",
           "foveon_filters"]

Method = Literal["auto", "exhaustive", "exchange"]
_EXHAUSTIVE_LIMIT = 2000


@dataclasses.dataclass(frozen=True)
class FilterDesign:
    """The result of `design_filter_set`.

    Attributes
    ----------
    filters : FilterSet
        The chosen filters (transmission x sensor QE), ordered by mean wavelength.
    bound : `~specutils_colorcal.planner.information.Bound`
        Their bound on the full set-up.
    setup : `~specutils_colorcal.planner.instrument.Setup`
    comparison : dict
        Label -> bound (m/s) of each compared set at the same total exposure budget
        (the design itself under ``"designed"``).
    evaluations : int
        Bounds computed by the search.
    method : str
        The search used.
    usable_fraction : float
        Share of the range where the chosen filters carry information on λ (as
        `~specutils_colorcal.planner.predict_precision` reads it). Sets with sharp
        edges concentrate the information at the edges; λ(x) between them then comes
        from the model alone.
    """

    filters: FilterSet
    bound: Bound
    setup: Setup
    comparison: dict
    evaluations: int
    method: str
    usable_fraction: float

    @property
    def zero_point(self) -> u.Quantity:
        """The designed set's bound on the velocity zero point."""
        return self.bound.zero_point * (u.m / u.s)

    def gain(self, label: str) -> float:
        """How many times lower the designed set's bound is than ``label``'s."""
        return float(self.comparison[label] / self.comparison["designed"])

    def to_dict(self) -> dict:
        s = self.setup
        return {"filters": list(self.filters.colors), "zero_point_m_s": self.bound.zero_point,
                "drift_sigma": None if self.bound.drift_sigma is None
                else [float(v) for v in self.bound.drift_sigma],
                "range_angstrom": [s.start, s.end], "lamp": s.lamp_label,
                "well_depth_e": s.detector.well_depth, "read_noise_e": s.detector.read_noise,
                "rows": s.rows, "exposures_per_filter": s.exposures,
                "total_exposures": s.exposures * len(self.filters.colors),
                "fit_drift": s.fit_drift, "comparison_m_s": dict(self.comparison),
                "gain": {k: self.gain(k) for k in self.comparison if k != "designed"},
                "usable_fraction": self.usable_fraction,
                "evaluations": self.evaluations, "method": self.method}

    def plot(self):
        """The chosen filters' curves and colour fractions over the range."""
        from .._utils.optional import figure_class

        Figure = figure_class("the filter-design figure")
        s = self.setup
        lo, hi = sorted((s.start, s.end))
        lam = np.linspace(lo - 300, hi + 300, 1500)
        lam = lam[(lam >= self.filters.wavelength_range[0].value)
                  & (lam <= self.filters.wavelength_range[1].value)]
        qe = self.filters.qe(lam * u.AA)
        frac = self.filters.color_fraction(lam * u.AA)
        fig = Figure(figsize=(7, 6), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        for i, name in enumerate(self.filters.colors):
            top.plot(lam, qe[i], label=name)
            bottom.plot(lam, frac[i], label=name)
        for ax in (top, bottom):
            ax.axvspan(lo, hi, color="0.92", zorder=0)
            ax.grid(alpha=0.3)
        others = ", ".join(f"{k} {v:.0f} m/s" for k, v in self.comparison.items()
                           if k != "designed")
        top.set_title(f"{len(self.filters.colors)} filters: bound {self.bound.zero_point:.0f}"
                      f" m/s ({s.lamp_label}, drift {'fitted' if s.fit_drift else 'known'})"
                      + (f"\nsame exposure budget: {others}" if others else ""), fontsize=9)
        top.set_ylabel("transmission x QE")
        bottom.set_ylabel("filter fraction")
        bottom.set_xlabel("Wavelength [Å]")
        top.legend(fontsize=8)
        return fig

    def write(self, path: str | os.PathLike, *, overwrite: bool = False) -> None:
        """Write the chosen filter set as ECSV (the layout `FilterSet.read` reads)."""
        self.filters.write(path, overwrite=overwrite)


def foveon_filters() -> FilterSet:
    """The three layers of the built-in ``sigma-sd-merrill`` (Foveon) as three filters.

    For comparing designed sets with a three-layer sensor's curves used as filters on a
    monochrome sensor (measured 4000-6800 Å only).
    """
    from ..sensor import SensorResponse

    sigma = SensorResponse.builtin("sigma-sd-merrill")
    return FilterSet(sigma.wavelength, {c: sigma.qe_table(c) for c in ("B", "G", "R")},
                     name="sigma-sd-merrill layers as filters", meta=dict(sigma.meta))


def filter_set_bound(filters, setup: Setup, names=None) -> Bound:
    """The sequential-filter bound of ``filters`` (or its columns ``names``) for ``setup``."""
    if setup.geometry != "sequential":
        setup = setup.replace(geometry="sequential")
    samples, terms = setup.samples(filters, names)
    return zero_point_bound(samples, terms, filters, setup)


def _subset(catalogue, names) -> FilterSet:
    order = sorted(names, key=lambda n: _mean_wavelength(catalogue, n))
    return FilterSet(catalogue.wavelength, {n: catalogue.qe_table(n) for n in order},
                     name=f"designed {len(order)}-filter set",
                     meta={"designed from": str(catalogue.name), "filters": ", ".join(order)})


def _mean_wavelength(catalogue, name) -> float:
    lam = catalogue.wavelength.to_value(u.AA)
    q = catalogue.qe_table(name)
    return float(np.sum(lam * q) / np.sum(q))


class _Search:
    """The objective on the coarse set-up, with a cache and a counter."""

    def __init__(self, catalogue, setup, progress):
        self.catalogue, self.setup, self.progress = catalogue, setup, progress
        self.cache: dict = {}
        self.evaluations = 0
        lo, hi = sorted((setup.start, setup.end))
        lam = catalogue.wavelength.to_value(u.AA)
        keep = (lam >= lo - 100.0) & (lam <= hi + 100.0)
        self._lam = lam[keep] * u.AA
        self._tables = {c: catalogue.qe_table(c)[keep] for c in catalogue.colors}

    def value(self, names) -> float:
        key = frozenset(names)
        if key not in self.cache:
            # A small filter set of just these columns: its curves are evaluated far
            # faster than the catalogue's hundreds.
            subset = FilterSet(self._lam, {c: self._tables[c] for c in names})
            self.cache[key] = filter_set_bound(subset, self.setup).zero_point
            self.evaluations += 1
            if self.progress is not None:
                self.progress(self.evaluations)
        return self.cache[key]

    def exhaustive(self, n):
        best = min(itertools.combinations(self.catalogue.colors, n),
                   key=lambda c: (self.value(c), c))
        return list(best)

    def start(self, n):
        """n candidates whose mean wavelengths lie closest to n even steps over the range."""
        lo, hi = sorted((self.setup.start, self.setup.end))
        means = {c: _mean_wavelength(self.catalogue, c) for c in self.catalogue.colors}
        chosen: list[str] = []
        for target in np.linspace(lo, hi, n + 2)[1:-1]:
            rest = [c for c in means if c not in chosen]
            chosen.append(min(rest, key=lambda c: (abs(means[c] - target), c)))
        return chosen

    def exchange(self, n):
        """Exchange members with candidates while the bound falls (from `start`)."""
        names = list(self.catalogue.colors)
        chosen = self.start(n)
        best = self.value(chosen)
        improved = True
        while improved:
            improved = False
            for i in range(n):
                for c in names:
                    if c in chosen:
                        continue
                    trial = chosen[:i] + [c] + chosen[i + 1:]
                    v = self.value(trial)
                    if v < best * (1 - 1e-9):
                        chosen, best, improved = trial, v, True
        return chosen


def design_filter_set(candidates, n_filters: int, wavelength_range, lamp=3200 * u.K,
                      detector=None, *, fit_drift: bool = True, exposures: float = 1,
                      method: Method = "auto", design_pixels: int = 500, compare=None,
                      progress=None, **options) -> FilterDesign:
    """Choose ``n_filters`` of the candidates with the lowest zero-point bound.

    Parameters
    ----------
    candidates : FilterSet, path, or sequence of them
        The catalogue (`specutils_colorcal.sequential.catalogue`), ECSV filter sets, or
        several of them (combined on one grid).
    n_filters : int
        Filters in the set (at least 2).
    wavelength_range : `~astropy.units.Quantity`
        λ at the first and last pixel (as `~specutils_colorcal.planner.predict_precision`).
    lamp : `~astropy.units.Quantity` or callable
        Lamp temperature (default 3200 K) or photon spectrum.
    detector : `~specutils_colorcal.detector.Detector`, optional
        Default the KAI-11002 electronics.
    fit_drift : bool
        Include the lamp drift between exposures as a nuisance (the calibrator's
        default); False designs for a perfectly stable lamp.
    exposures : float
        Exposures per filter (the budget of the comparisons is ``n_filters`` times it).
    method : {"auto", "exhaustive", "exchange"}
        The search (module notes).
    design_pixels : int
        Positions along the dispersion used during the search.
    compare : mapping of str to FilterSet, optional
        Sets to compare at the same total exposure budget (e.g. ``{"broadband":
        FilterSet.broadband()}``); sets that do not cover the range are skipped.
    progress : callable, optional
        Called with the number of bounds computed so far.
    **options
        More of the set-up: ``rows``, ``n_pixels``, ``fill_fraction``, ``fit`` (the
        calibrator's `~specutils_colorcal.fit.FitOptions`; its ``fit_drift`` is the one
        above), ... (see `~specutils_colorcal.planner.predict_precision`).

    Returns
    -------
    FilterDesign

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential import FilterSet
    >>> from specutils_colorcal.sequential.catalogue import gaussian_filters
    >>> from specutils_colorcal.sequential.design import design_filter_set
    >>> cands = gaussian_filters([4900, 5500, 6100, 6700] * u.AA, [300, 600] * u.AA)
    >>> design = design_filter_set(cands, 4, [4700, 7000] * u.AA, n_pixels=1000,
    ...                            compare={"broadband": FilterSet.broadband()})
    >>> design.filters.colors, design.method, design.evaluations
    (('g4900w300', 'g4900w600', 'g6700w600', 'g6700w300'), 'exhaustive', 70)
    >>> print(f"{design.zero_point:.0f}, {design.gain('broadband'):.2f} x lower than broadband")
    1207 m / s, 1.23 x lower than broadband
    """
    n = positive_int(n_filters, "n_filters", minimum=2)
    if isinstance(candidates, (list, tuple)):
        catalogue = combine_candidates(*candidates)
    else:
        catalogue = combine_candidates(candidates)
    if n > len(catalogue.colors):
        raise ValueError(f"n_filters={n} but the catalogue holds only "
                         f"{len(catalogue.colors)} candidates")
    if method not in ("auto", "exhaustive", "exchange"):
        raise ValueError(f"method must be 'auto', 'exhaustive' or 'exchange', got {method!r}")
    options = setup_keywords("design_filter_set", options)
    fit = options.pop("fit", None) or FitOptions()
    setup = make_setup(wavelength_range, lamp=lamp, detector=detector, geometry="sequential",
                       fit=fit.replace(fit_drift=bool(fit_drift)), exposures=exposures,
                       **options)
    setup.check_sensor(catalogue)
    coarse = setup.replace(n_pixels=min(positive_int(design_pixels, "design_pixels",
                                                     minimum=50), setup.n_pixels))
    search = _Search(catalogue, coarse, progress)
    if method == "auto":
        method = ("exhaustive" if math.comb(len(catalogue.colors), n) <= _EXHAUSTIVE_LIMIT
                  else "exchange")
    names = search.exhaustive(n) if method == "exhaustive" else search.exchange(n)
    chosen = _subset(catalogue, names)
    bound = filter_set_bound(chosen, setup)
    comparison = {"designed": bound.zero_point}
    comparison.update(compare_filter_sets(compare or {}, setup,
                                          total_exposures=n * setup.exposures))
    usable = predict_setup(chosen, setup, flux="per-position").usable_fraction
    return FilterDesign(filters=chosen, bound=bound, setup=setup, comparison=comparison,
                        evaluations=search.evaluations, method=method,
                        usable_fraction=usable)


def compare_filter_sets(sets, setup: Setup, *, total_exposures: float) -> dict:
    """Bound (m/s) of each filter set at the same total exposure budget.

    Each set of K filters gets ``total_exposures / K`` exposures per filter, every one
    filled to the set-up's ``fill_fraction``. Sets that do not cover the set-up's range
    are left out.
    """
    out = {}
    for label, filters in dict(sets).items():
        try:
            setup.replace(geometry="sequential").check_sensor(filters)
        except ValueError:
            continue
        k = len(filters.colors)
        out[str(label)] = filter_set_bound(filters, setup.replace(
            exposures=total_exposures / k)).zero_point
    return out
