"""`predict_precision`: how well will a sensor calibrate a given set-up?

For a sensor and a `~specutils_colorcal.planner.instrument.Setup` (range, lamp, detector,
trace, exposures, geometry) the prediction holds

* the Cramér-Rao bound on the velocity zero point and on λ at every pixel for the
  calibrator's two flux models (free at every position; smooth), from the calibrator's
  own Fisher information (`specutils_colorcal.planner.information`);
* the information on λ per Å of spectrum at every wavelength (each position alone,
  its flux free, averaged over 10 Å) and the *usable sub-ranges*, where it is at least
  ``threshold`` times its median over the range;
* the stationary points of every colour fraction (``dF_c/dλ = 0``: maxima, minima and
  flat stretches), named in each unusable sub-range: where every colour's fraction is
  stationary at once (the measured curves' red leaks above ~630 nm; constant tails),
  the colours carry no information on λ and no estimator can calibrate there;
* the paper's per-colour error (its Eqs. 10 and 11) for comparison, as in its Fig. 7.

A range with no information at all (every fraction flat) is not an error: the bound is
infinite and ``notes`` says why (the calibrator itself would refuse such a frame).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from scipy.ndimage import uniform_filter1d

from ..paper.precision import color_fraction_sigma, wavelength_sigma
from ..sensor import resolve_sensor
from .information import Bound, local_information, zero_point_bound
from .instrument import Setup, make_setup, setup_keywords

__all__ = ["Prediction", "StationaryPoint", "predict_precision", "predict_setup",
           "stationary_points", "FLUX_MODELS"]

FLUX_MODELS = ("per-position", "smooth")
#: Width (Å) over which the information per Å is averaged before the threshold.
SMOOTHING = 10.0


@dataclasses.dataclass(frozen=True)
class StationaryPoint:
    """A wavelength where one colour fraction stops changing.

    ``kind`` is ``maximum``, ``minimum`` or ``flat`` (then ``end`` closes the stretch).
    """

    color: str
    wavelength: float
    kind: str
    end: float | None = None

    def __str__(self) -> str:
        if self.kind == "flat":
            return f"F_{self.color} flat {self.wavelength:.0f}-{self.end:.0f} Å"
        return f"F_{self.color} {self.kind} at {self.wavelength:.0f} Å"


def stationary_points(sensor, start: float, end: float, *, step: float = 1.0,
                      flat_slope: float = 1e-9) -> list[StationaryPoint]:
    """Stationary points of every colour fraction of ``sensor`` between ``start`` and
    ``end`` (Å), sorted by wavelength.

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.planner import stationary_points
    >>> kai = SensorResponse.builtin("kai11002-like")
    >>> [str(p) for p in stationary_points(kai, 5300, 6100)]
    ['F_G maximum at 5464 Å', 'F_B minimum at 5993 Å']
    """
    lo, hi = sorted((float(start), float(end)))
    grid = np.arange(lo, hi + 0.5 * step, step)
    grid = grid[grid <= hi]
    _, slope = sensor.color_fraction_angstrom(grid)
    points = []
    for c, color in enumerate(sensor.colors):
        d = slope[c]
        flat = np.abs(d) <= flat_slope
        sign = np.where(flat, 0, np.sign(d))
        for a, b in _runs(flat):
            if b - a >= 2:
                points.append(StationaryPoint(color, float(grid[a]), "flat", float(grid[b - 1])))
        nz = np.flatnonzero(sign != 0)
        for i, j in zip(nz[:-1], nz[1:]):
            if sign[i] != sign[j] and j == i + 1:
                w = grid[i] + (grid[j] - grid[i]) * d[i] / (d[i] - d[j])
                kind = "maximum" if sign[i] > 0 else "minimum"
                points.append(StationaryPoint(color, float(w), kind))
    return sorted(points, key=lambda p: p.wavelength)


def _runs(mask):
    """(start, stop) index pairs of the True runs of a boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


@dataclasses.dataclass(frozen=True)
class Prediction:
    """The predicted calibration precision of one sensor in one set-up.

    Attributes
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    setup : `~specutils_colorcal.planner.instrument.Setup`
    geometry : str
        The geometry used (``bayer``, ``stacked``, ``sequential``).
    bounds : dict
        Flux model -> `~specutils_colorcal.planner.information.Bound`.
    local_sigma : `~astropy.units.Quantity`
        Bound on λ at every pixel from that position alone (flux free), Å.
    information_per_angstrom : numpy.ndarray
        Information on λ per Å of spectrum at every pixel (Å⁻³; for the Bayer geometry
        averaged over the two columns of a cell).
    threshold : float
        Usable where the information per Å is at least this times its median.
    usable : list of `~astropy.units.Quantity`
        ``[low, high]`` of each usable sub-range (Å).
    unusable : list of tuple
        ``(range Quantity, [StationaryPoint, ...])`` of each unusable sub-range, with
        the stationary points inside it.
    stationary : list of StationaryPoint
        All stationary points of the colour fractions inside the range.
    paper_sigma : `~astropy.units.Quantity` or None
        The paper's per-colour error (Eqs. 10-11) at every pixel, shape (K, n), for
        the Bayer and stacked geometries.
    notes : list of str
    """

    sensor: object
    setup: Setup
    geometry: str
    bounds: dict
    local_sigma: u.Quantity
    information_per_angstrom: np.ndarray
    threshold: float
    usable: list
    unusable: list
    stationary: list
    paper_sigma: u.Quantity | None
    notes: list

    @property
    def wavelength(self) -> u.Quantity:
        """λ at every pixel (the set-up's linear solution)."""
        return self.setup.wavelength * u.AA

    def zero_point(self, flux: str = "per-position") -> u.Quantity:
        """Bound on the velocity zero point (m/s; inf where λ(x) is not determined)."""
        return self._bound(flux).zero_point * (u.m / u.s)

    def wavelength_sigma(self, flux: str = "per-position") -> u.Quantity | None:
        """Bound on λ of the fitted solution at every pixel (Å), or None."""
        sigma = self._bound(flux).wavelength_sigma
        return None if sigma is None else sigma * u.AA

    def _bound(self, flux) -> Bound:
        if flux not in self.bounds:
            raise KeyError(f"no bound for flux={flux!r}; this prediction has "
                           f"{sorted(self.bounds)}")
        return self.bounds[flux]

    @property
    def usable_fraction(self) -> float:
        """Share of the range (in Å) inside the usable sub-ranges."""
        span = abs(self.setup.end - self.setup.start)
        return float(sum(float(np.diff(r.value)[0]) for r in self.usable) / span)

    def to_dict(self) -> dict:
        """A JSON-ready summary (what ``colorcal sensors predict --json`` prints)."""
        s = self.setup
        out = {
            "sensor": self.sensor.name, "geometry": self.geometry,
            "range_angstrom": [s.start, s.end], "n_pixels": s.n_pixels,
            "dispersion_angstrom_per_pixel": s.dispersion, "lamp": s.lamp_label,
            "well_depth_e": s.detector.well_depth, "read_noise_e": s.detector.read_noise,
            "bits": s.detector.bits, "rows": s.rows, "exposures": s.exposures,
            "fill_fraction": s.fill_fraction, "model": s.model, "degree": s.degree,
        }
        for flux, bound in self.bounds.items():
            key = flux.replace("-", "_")
            out[f"zero_point_{key}_m_s"] = bound.zero_point
            sigma = bound.wavelength_sigma
            out[f"rms_wavelength_sigma_{key}_angstrom"] = (
                float(np.sqrt(np.mean(sigma**2))) if sigma is not None else float("inf"))
            if bound.reason:
                out[f"reason_{key}"] = bound.reason
        out["threshold"] = self.threshold
        out["usable_angstrom"] = [r.value.tolist() for r in self.usable]
        out["usable_fraction"] = self.usable_fraction
        out["unusable"] = [{"range_angstrom": r.value.tolist(),
                            "stationary": [str(p) for p in points]}
                           for r, points in self.unusable]
        out["stationary"] = [str(p) for p in self.stationary]
        out["notes"] = list(self.notes)
        return out

    def plot(self):
        """A figure like the paper's Fig. 7 (see
        `~specutils_colorcal.planner.figures.figure_prediction`)."""
        from .figures import figure_prediction

        return figure_prediction(self)


def predict_precision(sensor, wavelength_range, *, threshold: float = 0.1, flux=FLUX_MODELS,
                      **setup) -> Prediction:
    """Predict the calibration precision of a sensor in a set-up, before buying or building.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
        The sensor (a built-in name, e.g. ``"sony-ilce-7m3"``, or an ECSV path); a
        `~specutils_colorcal.sequential.FilterSet` with ``geometry="sequential"``.
    wavelength_range : `~astropy.units.Quantity`
        Wavelength at the first and at the last pixel along the dispersion (the
        solution is taken linear between them).
    threshold : float
        A wavelength is usable where the information per Å is at least this fraction
        of its median over the range, averaged over 10 Å (default 0.1: the local
        error at most ~3 x its median).
    flux : str or sequence of str
        Flux models to bound (``per-position``, ``smooth``). The calibrator fits
        sequential and stacked inputs with the per-position model only, so ``smooth``
        is skipped there.
    **setup
        The set-up, as `~specutils_colorcal.planner.instrument.make_setup` takes it:
        ``lamp`` (default a 3200 K blackbody), ``detector`` (default the paper's
        KAI-11002), ``rows`` or ``profile`` (the trace), ``exposures``, ``n_pixels``
        or ``dispersion``, ``fill_fraction``, ``geometry`` (``auto``, ``bayer``,
        ``stacked``, ``sequential``) and ``fit``, the calibrator's
        `~specutils_colorcal.fit.FitOptions` (its ``model``, ``degree``,
        ``row_balance``, ``flux_knot_spacing``, ``fit_drift``). The keywords of 0.1
        (``well``, ``read_noise``, ``pixel_pitch``, ``linear_dispersion``, ``degree``,
        ``model``, ``row_balance``, ``flux_knot_spacing``, ``fit_drift``) still work,
        with a `DeprecationWarning`; any other is a `TypeError`.

    Returns
    -------
    Prediction

    Raises
    ------
    SensorFileError
        The sensor does not cover the range, or lacks the colours of the geometry.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.planner import predict_precision
    >>> p = predict_precision("canon-eos-5d-mark-iii", [4700, 7000] * u.AA, lamp=3200 * u.K)
    >>> print(f"{p.zero_point('per-position'):.0f}, {p.zero_point('smooth'):.0f}")
    2768 m / s, 2177 m / s
    >>> [f"{lo:.0f}-{hi:.0f}" for lo, hi in (r.value for r in p.usable)]
    ['4700-6221', '6244-6341', '6766-6786']
    >>> rng, points = p.unusable[1]
    >>> print(f"{rng[0]:.0f} - {rng[1]:.0f}:", ", ".join(str(s) for s in points[:2]))
    6342 Angstrom - 6766 Angstrom: F_R maximum at 6421 Å, F_R minimum at 6446 Å

    The calibrator's fit options are the same object:

    >>> from specutils_colorcal.fit import FitOptions
    >>> quintic = predict_precision("canon-eos-5d-mark-iii", [4700, 7000] * u.AA,
    ...                             fit=FitOptions(degree=5), flux="per-position")
    >>> bool(quintic.zero_point() > p.zero_point())  # more freedom, a looser bound
    True
    """
    setup = make_setup(wavelength_range, **setup_keywords("predict_precision", setup))
    return predict_setup(sensor, setup, threshold=threshold, flux=flux)


def _flux_models(flux) -> tuple[str, ...]:
    models = (flux,) if isinstance(flux, str) else tuple(flux)
    for f in models:
        if f not in FLUX_MODELS:
            raise ValueError(f"flux must be among {FLUX_MODELS}, got {f!r}")
    return models


def predict_setup(sensor, setup: Setup, *, threshold: float = 0.1,
                  flux=FLUX_MODELS) -> Prediction:
    """`predict_precision` for a ready `Setup` (what the ranking and the designer use)."""
    sensor = resolve_sensor(sensor)
    if not (isinstance(threshold, (int, float)) and 0 <= threshold < 1):
        raise ValueError(f"threshold must be a fraction in [0, 1), got {threshold!r}")
    models = _flux_models(flux)
    samples, terms = setup.samples(sensor)
    geometry = samples.meta["geometry"]
    notes = []
    if geometry != "bayer" and "smooth" in models:
        models = tuple(m for m in models if m != "smooth")
        notes.append(f"the calibrator fits {geometry} inputs with the per-position flux "
                     "only; no smooth-flux bound")
    bounds = {f: zero_point_bound(samples, terms, sensor, setup, f) for f in models}
    for f, b in bounds.items():
        if b.reason:
            notes.append(f"{f}: {b.reason}")
    info = local_information(samples, terms, sensor, setup)
    with np.errstate(divide="ignore"):
        local = 1.0 / np.sqrt(info)
    # Information per Å of spectrum, averaged over SMOOTHING Å (and at least the two
    # columns of a Bayer cell, which hold all colours between them).
    window = 2 * max(1, int(round(0.5 * SMOOTHING / setup.dispersion)))  # whole cells
    per_aa = uniform_filter1d(info, window, mode="nearest") / setup.dispersion
    usable, unusable, points = _usable(sensor, setup, per_aa, threshold, window)
    if geometry == "bayer" and "cfa" in sensor.meta:
        notes.append(f"{sensor.name} has a {sensor.meta['cfa']} colour-filter array, which "
                     "the calibrator does not read (2x2 mosaics only): this predicts its "
                     "curves on a Bayer mosaic")
    if "trimmed" in sensor.meta:
        notes.append(f"sensor table: {sensor.meta['trimmed']}")
    if not usable:
        notes.append("no part of the range carries information on λ: every colour "
                     "fraction is flat there")
    return Prediction(sensor=sensor, setup=setup, geometry=geometry, bounds=bounds,
                      local_sigma=local * u.AA, information_per_angstrom=per_aa,
                      threshold=float(threshold), usable=usable, unusable=unusable,
                      stationary=points, paper_sigma=_paper_sigma(sensor, setup, geometry),
                      notes=notes)


def _usable(sensor, setup, per_aa, threshold, window):
    lam = setup.wavelength
    order = np.argsort(lam)
    lam, per_aa = lam[order], per_aa[order]
    points = stationary_points(sensor, lam[0], lam[-1])
    if not np.any(per_aa > 0):
        ok = np.zeros(lam.size, dtype=bool)
    else:
        ok = per_aa >= threshold * np.median(per_aa)
        # A run shorter than the averaging window is a threshold crossing's jitter:
        # it joins its neighbours.
        for a, b in _runs(ok) + _runs(~ok):
            if b - a < window and a > 0 and b < lam.size:
                ok[a:b] = ~ok[a]
    half = 0.5 * setup.dispersion
    usable = [np.array([lam[a], lam[b - 1]]) * u.AA for a, b in _runs(ok)]
    unusable = []
    for a, b in _runs(~ok):
        lo, hi = lam[a] - half, lam[b - 1] + half
        inside = [p for p in points if lo - 5.0 <= p.wavelength <= hi + 5.0
                  or (p.kind == "flat" and p.wavelength <= hi and p.end >= lo)]
        unusable.append((np.array([lam[a], lam[b - 1]]) * u.AA, inside))
    return usable, unusable, points


def _paper_sigma(sensor, setup, geometry):
    """The paper's Eq. 10-11 error of each colour at every pixel (Bayer, stacked)."""
    if geometry == "sequential":
        return None
    lam = setup.wavelength
    qe, _ = sensor.evaluate_angstrom(lam)
    _, slope = sensor.color_fraction_angstrom(lam)
    # Pixels of one colour at a position: half the trace rows on a Bayer mosaic.
    pixels = setup.profile.sum() / (2.0 if geometry == "bayer" else 1.0)
    photons = setup.photons(sensor) * pixels * setup.exposures
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma_f = color_fraction_sigma(qe, qe.sum(axis=0), photons)
        return wavelength_sigma(sigma_f, slope / u.AA)
