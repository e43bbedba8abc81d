"""An instrument set-up for the planner, and the noise-free samples it would record.

`Setup` describes everything the predicted precision depends on besides the sensor: the
wavelength range spread linearly over the pixels along the dispersion, the lamp, the
detector (well depth, read noise, ADC), the trace (rows across the dispersion and their
relative illumination), the exposures, the geometry of the colours on the detector and
the λ(x) model. `Setup.samples` builds, for a sensor, the *expected* counts the
calibrator would extract - the same `~specutils_colorcal.fit.samples.Samples` that
`~specutils_colorcal.extract.ExtractedColors.forward_data` or a sequential-filter
observation gives it - so the bound is the calibrator's own Fisher information, without
simulating and extracting a frame (`tests/test_planner.py` checks that both agree).

Geometries
----------
``bayer``
    A colour-filter-array mosaic (RGGB): every column holds two colours, one in the
    even rows of the trace and one in the odd rows (red/green, then green/blue), each
    sample at its own column. One exposure records all colours.
``stacked``
    Every colour at every pixel (the paper's idealisation; a three-layer Foveon sensor;
    sequential filters with a perfectly stable lamp). One exposure records all colours.
``sequential``
    A monochrome sensor and one exposure per colour (filter), each exposed so that its
    own brightest pixel reaches ``fill_fraction`` of the well, with one lamp-drift
    factor per exposure fitted (``fit_drift``) as the calibrator does.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import astropy.units as u
import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.validation import as_quantity, positive_float, positive_int
from ..detector import KAI11002, Detector
from ..extract import LABELS
from ..fit.models import initial_model, project_onto
from ..fit.options import FitOptions
from ..fit.samples import Samples
from ..fit.terms import GroupGains
from ..lamps.photons import lamp_photons, source_photons

__all__ = ["Setup", "make_setup", "setup_keywords", "GEOMETRIES", "Geometry",
           "SETUP_KEYWORDS"]

Geometry = Literal["auto", "bayer", "stacked", "sequential"]
GEOMETRIES: tuple[str, ...] = ("auto", "bayer", "stacked", "sequential")
# RGGB: even rows alternate R, G1 along the dispersion, odd rows G2, B.
_RGGB = np.array([[LABELS.index("R"), LABELS.index("G1")],
                  [LABELS.index("G2"), LABELS.index("B")]])


@dataclasses.dataclass(frozen=True)
class Setup:
    """A validated instrument set-up (build it with `make_setup`).

    Attributes
    ----------
    start, end : float
        Wavelength (Å) at the first and the last pixel along the dispersion.
    n_pixels : int
    temperature : `~astropy.units.Quantity` or None
        Blackbody temperature of the lamp (None when ``lamp_spectrum`` is given).
    lamp_spectrum : callable or None
        Relative photon spectrum ``f(wavelength) -> array``.
    detector : `~specutils_colorcal.detector.Detector`
    profile : numpy.ndarray
        Relative illumination of each row across the dispersion (peak 1).
    exposures : float
        Exposures combined (per colour in ``sequential`` geometry); a fraction is an
        exposure budget (e.g. 12 exposures shared by 5 filters).
    fill_fraction : float
        Brightest pixel of one exposure / full well.
    geometry : str
        ``auto``, ``bayer``, ``stacked`` or ``sequential`` (see the module notes).
    fit : `~specutils_colorcal.fit.FitOptions`
        The calibrator's fit the bound is of: its λ(x) ``model`` and ``degree``,
        ``row_balance`` (Bayer geometry: ``auto`` fits the even/odd row gains for traces
        narrower than 2 pixels RMS, as the calibrator does), ``flux_knot_spacing`` (the
        smooth-flux model) and ``fit_drift`` (sequential geometry: one lamp factor per
        exposure); `degree`, `model`, `row_balance`, `flux_knot_spacing` and
        `fit_drift` read them.
    """

    start: float
    end: float
    n_pixels: int
    temperature: u.Quantity | None
    lamp_spectrum: object
    detector: Detector
    profile: np.ndarray
    exposures: float
    fill_fraction: float
    geometry: str
    fit: FitOptions
    _cache: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                     compare=False)

    # ------------------------------------------------------------------ the fit's options
    @property
    def degree(self) -> int:
        """Degree of λ(x) (``fit.degree``)."""
        return self.fit.degree

    @property
    def model(self) -> str:
        """Family of λ(x) (``fit.model``)."""
        return self.fit.model

    @property
    def row_balance(self) -> str:
        """Whether the even/odd row gains are fitted (``fit.row_balance``)."""
        return self.fit.row_balance

    @property
    def flux_knot_spacing(self) -> float:
        """Knot spacing of the smooth-flux model (``fit.flux_knot_spacing``)."""
        return self.fit.flux_knot_spacing

    @property
    def fit_drift(self) -> bool:
        """Whether the lamp drift of sequential exposures is fitted (``fit.fit_drift``)."""
        return self.fit.fit_drift

    # ------------------------------------------------------------------ geometry
    @property
    def rows(self) -> int:
        """Rows across the dispersion in the trace."""
        return int(self.profile.size)

    @property
    def wavelength(self) -> np.ndarray:
        """λ (Å) at every pixel: linear from ``start`` to ``end``."""
        return np.linspace(self.start, self.end, self.n_pixels)

    @property
    def dispersion(self) -> float:
        """Å per pixel (absolute)."""
        return abs(self.end - self.start) / (self.n_pixels - 1)

    @property
    def lamp_label(self) -> str:
        return (f"{self.temperature.to_value(u.K):g} K blackbody" if self.temperature
                is not None else "lamp spectrum")

    def geometry_for(self, sensor) -> str:
        """The geometry used for ``sensor`` (``auto``: the sensor's ``meta['layout']``,
        ``stacked`` for the three-layer Foveon, else ``bayer``)."""
        if self.geometry != "auto":
            return self.geometry
        layout = str(sensor.meta.get("layout", "bayer"))
        return layout if layout in GEOMETRIES[1:] else "bayer"

    def profile_sigma(self) -> float:
        """RMS width (pixels) of the trace profile."""
        rows = np.arange(self.rows, dtype=float)
        w = self.profile / self.profile.sum()
        mean = np.sum(w * rows)
        return float(np.sqrt(np.sum(w * (rows - mean) ** 2)))

    def fits_row_balance(self) -> bool:
        """Whether the calibrator fits the even/odd row gains (Bayer geometry)."""
        if self.row_balance == "auto":
            return self.profile_sigma() < 2.0
        return self.row_balance == "fit"

    def truth(self):
        """The set-up's λ(x) in the calibrator's model family (for the Fisher matrix)."""
        if "truth" not in self._cache:
            x = np.arange(self.n_pixels, dtype=float)
            model0 = initial_model(self.model, self.fit.model_degree, (0.0, self.n_pixels - 1.0))
            self._cache["truth"] = project_onto(model0, x, self.wavelength)
        return self._cache["truth"]

    def replace(self, **changes) -> Setup:
        """A copy with some attributes changed (no re-validation)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ photons
    def _raw_photons(self):
        """The lamp's photons per pixel along the solution, unscaled (cached)."""
        if "raw" not in self._cache:
            lam = self.wavelength
            self._cache["raw"] = (source_photons(lam, self.temperature, self.lamp_spectrum)
                                  * np.abs(np.gradient(lam)))
        return self._cache["raw"]

    def photons(self, sensor) -> np.ndarray:
        """Photons per pixel at the profile's peak, one exposure, the brightest pixel of
        any colour at ``fill_fraction`` of the well."""
        return lamp_photons(self.wavelength * u.AA, sensor, self.detector,
                            temperature=self.temperature, lamp_spectrum=self.lamp_spectrum,
                            fill_fraction=self.fill_fraction, peak_profile=1.0)

    def check_sensor(self, sensor) -> None:
        """Raise `SensorFileError` unless ``sensor`` covers the set-up's range."""
        sensor.check_covers(min(self.start, self.end) * u.AA, max(self.start, self.end) * u.AA,
                            what="wavelength range")

    # ------------------------------------------------------------------ samples
    def samples(self, sensor, colors=None) -> tuple[Samples, tuple]:
        """The expected samples the calibrator would fit, and its nuisance terms.

        ``colors`` (stacked and sequential geometries) uses only those columns of the
        sensor (e.g. a few filters of a catalogue), in that order.
        """
        self.check_sensor(sensor)
        geometry = self.geometry_for(sensor)
        if geometry == "bayer":
            return self._bayer(sensor)
        colors = tuple(sensor.colors) if colors is None else tuple(colors)
        return self._stacked(sensor, colors, sequential=geometry == "sequential")

    def _read_var(self, n_pixels):
        det = self.detector
        return n_pixels * (det.read_noise**2 + det.gain**2 / 12.0)

    def _bayer(self, sensor):
        mapping = sensor.bayer_qe_colors()
        colors = tuple(mapping[label] for label in LABELS)
        n = self.n_pixels
        lam = self.wavelength
        rows = np.arange(self.rows)
        share = np.array([self.profile[rows % 2 == s].sum() for s in (0, 1)])
        n_pix = np.array([np.sum(rows % 2 == s) for s in (0, 1)], dtype=float)
        if np.any(n_pix == 0):
            raise ValueError("the Bayer geometry needs at least 2 rows (one of each colour "
                             "row of the mosaic)")
        cols = np.arange(n)
        label = np.stack([_RGGB[s, cols % 2] for s in (0, 1)])
        qe, _ = sensor.evaluate_angstrom(lam, list(colors))
        q = np.take_along_axis(qe, label, axis=0)
        photons = self.photons(sensor) * self.exposures
        counts = photons[None, :] * q * share[:, None]
        npix = np.broadcast_to(n_pix[:, None] * self.exposures, (2, n)).copy()
        weight = np.broadcast_to((share / share.mean())[:, None], (2, n)).copy()
        samples = Samples(x=cols.astype(float), counts=counts, read_var=self._read_var(npix),
                          weight=weight, color_index=label,
                          group=np.array([[0], [1]]) * np.ones((2, n), dtype=int), gain=1.0,
                          colors=colors, channels=LABELS, n_groups=2, n_pixels=npix,
                          meta={"geometry": "bayer"})
        return samples, (GroupGains(2, free=self.fits_row_balance()),)

    def _stacked(self, sensor, colors, *, sequential: bool):
        k, n = len(colors), self.n_pixels
        if k < 2:
            raise ValueError(f"need at least two colours (filters), got {list(colors)}")
        lam = self.wavelength
        qe, _ = sensor.evaluate_angstrom(lam, colors)
        pixels = float(self.profile.sum())
        raw = self._raw_photons()
        if sequential:
            # Each exposure through its own filter fills the well at its brightest pixel.
            peak = np.nanmax(qe * raw[None, :], axis=1)
            scale = self.fill_fraction * self.detector.well_depth / peak
            weight = np.broadcast_to((scale / scale[0])[:, None], (k, n)).copy()
            flux = raw * scale[0]
        else:
            flux = raw * self.fill_fraction * self.detector.well_depth / np.nanmax(
                qe * raw[None, :])
            weight = np.ones((k, n))
        counts = flux[None, :] * self.exposures * pixels * weight * qe
        npix = np.full((k, n), float(self.rows * self.exposures))
        index = np.arange(k)[:, None] * np.ones((1, n), dtype=int)
        group = index.copy() if sequential else np.zeros((k, n), dtype=int)
        samples = Samples(x=np.arange(n, dtype=float), counts=counts,
                          read_var=self._read_var(npix), weight=weight, color_index=index,
                          group=group, gain=1.0, colors=colors,
                          n_groups=k if sequential else 1, n_pixels=npix,
                          meta={"geometry": "sequential" if sequential else "stacked"})
        if sequential:
            # The exposure-time ratios are the samples' weights; the true drift is 1.
            return samples, (GroupGains(k, free=self.fit_drift, names=colors),)
        return samples, ()


def _profile(rows, profile) -> np.ndarray:
    if profile is None:
        return np.ones(16 if rows is None else positive_int(rows, "rows"))
    prof = np.asarray(profile, dtype=float)
    if prof.ndim != 1 or prof.size < 1 or not np.all(np.isfinite(prof)) or np.any(prof < 0) \
            or not prof.max() > 0:
        raise ValueError("profile must be a 1-D array of finite values >= 0 (the relative "
                         "illumination of each row across the dispersion), not all 0")
    if rows is not None and positive_int(rows, "rows") != prof.size:
        raise ValueError(f"rows={rows} but the profile has {prof.size} values; give one")
    return prof / prof.max()


def _pixels(wavelength_range, n_pixels, dispersion):
    rng = as_quantity(wavelength_range, u.AA, "wavelength_range").value
    rng = np.asarray(rng, dtype=float).ravel()
    if rng.size != 2 or not np.all(np.isfinite(rng)) or rng[0] == rng[1] or rng.min() <= 0:
        raise ValueError(f"wavelength_range must be two different positive wavelengths "
                         f"(first and last pixel), got {wavelength_range!r}")
    span = abs(rng[1] - rng[0])
    if n_pixels is not None and dispersion is not None:
        raise TypeError("give n_pixels or dispersion, not both")
    if dispersion is not None:
        step = float(as_quantity(dispersion, u.AA, "dispersion",
                                 equivalencies=[(u.AA / u.pix, u.AA)]).value)
        if not step > 0:
            raise ValueError(f"dispersion must be > 0, got {dispersion}")
        n_pixels = int(round(span / step)) + 1
    n_pixels = 4008 if n_pixels is None else positive_int(n_pixels, "n_pixels", minimum=8)
    return float(rng[0]), float(rng[1]), n_pixels


#: The keywords of `make_setup` in 0.1 and their new spelling.
_SPELLINGS = {
    "well": "detector=Detector(well_depth=...) (its gain follows the well)",
    "read_noise": "detector=Detector(read_noise=...)",
    "pixel_pitch": "dispersion=pixel_pitch * linear_dispersion (Angstrom per pixel)",
    "linear_dispersion": "dispersion=pixel_pitch * linear_dispersion (Angstrom per pixel)",
    **{k: f"fit=FitOptions({k}=...)"
       for k in ("degree", "model", "row_balance", "flux_knot_spacing", "fit_drift")},
}
#: The keywords of `make_setup`.
SETUP_KEYWORDS = ("lamp", "detector", "rows", "profile", "exposures", "n_pixels", "dispersion",
                  "fill_fraction", "geometry", "fit")
_FIT_KEYWORDS = ("degree", "model", "row_balance", "flux_knot_spacing", "fit_drift")


def setup_keywords(function: str, keywords: dict) -> dict:
    """`make_setup`'s keywords among ``keywords``, its 0.1 ones turned into their new
    spelling with a `DeprecationWarning` naming ``function`` (the public callable that
    took them); any other keyword is a `TypeError` naming it."""
    new = {k: v for k, v in keywords.items() if k in SETUP_KEYWORDS}
    old = deprecated_keywords(function, {k: v for k, v in keywords.items()
                                         if k not in SETUP_KEYWORDS}, _SPELLINGS)
    if not old:
        return new
    fit_changes = {k: old[k] for k in _FIT_KEYWORDS if k in old}
    if fit_changes:
        fit = FitOptions() if new.get("fit") is None else new["fit"]
        if not isinstance(fit, FitOptions):
            raise TypeError(f"fit must be FitOptions, got {type(fit).__name__}")
        new["fit"] = fit.replace(**fit_changes)
    changes = {}
    if old.get("well") is not None:
        changes["well_depth"] = float(as_quantity(old["well"], u.electron, "well").value)
        changes["gain"] = None
    if old.get("read_noise") is not None:
        changes["read_noise"] = float(as_quantity(old["read_noise"], u.electron,
                                                  "read_noise").value)
    if changes:
        detector = KAI11002 if new.get("detector") is None else new["detector"]
        if not isinstance(detector, Detector):
            raise TypeError(f"detector must be a Detector, got {type(detector).__name__}")
        new["detector"] = dataclasses.replace(detector, **changes)
    if old.get("pixel_pitch") is not None:
        if old.get("linear_dispersion") is None:
            raise TypeError("pixel_pitch needs linear_dispersion (Angstrom per mm at the "
                            "detector)")
        if new.get("n_pixels") is not None or new.get("dispersion") is not None:
            raise TypeError("give one of n_pixels, dispersion or pixel_pitch (with "
                            "linear_dispersion)")
        pitch = as_quantity(old["pixel_pitch"], u.mm, "pixel_pitch").value
        lin = as_quantity(old["linear_dispersion"], u.AA / u.mm, "linear_dispersion").value
        new["dispersion"] = pitch * lin * u.AA
    return new


def make_setup(wavelength_range, *, lamp=3200 * u.K, detector: Detector | None = None,
               rows: int | None = None, profile=None, exposures: float = 1,
               n_pixels: int | None = None, dispersion=None, fill_fraction: float = 0.9,
               geometry: Geometry = "auto", fit: FitOptions | None = None,
               **deprecated) -> Setup:
    """A validated `Setup`.

    Parameters
    ----------
    wavelength_range : `~astropy.units.Quantity`
        Wavelength at the first and at the last pixel along the dispersion (the
        solution is taken linear between them).
    lamp : `~astropy.units.Quantity` or callable
        Blackbody temperature of the lamp (default 3200 K, a halogen lamp), or a
        relative photon spectrum ``f(wavelength) -> array``.
    detector : `~specutils_colorcal.detector.Detector`, optional
        Default the paper's KAI-11002 (60,000 e- well, 30 e- read noise, 14 bit).
    rows : int, optional
        Rows across the dispersion summed at every position, evenly lit (default 16);
        ``2`` is the paper's one pixel of each colour per location on a Bayer sensor,
        ``1`` in the stacked and sequential geometries.
    profile : array-like, optional
        Relative illumination of each row instead (e.g. a Gaussian trace).
    exposures : float
        Exposures combined, each filling the brightest pixel to ``fill_fraction`` of
        the well (per filter in the sequential geometry).
    n_pixels : int, optional
        Pixels along the dispersion (default 4008, the paper's).
    dispersion : `~astropy.units.Quantity`, optional
        Å per pixel instead of ``n_pixels`` (a pixel pitch times the linear dispersion
        at the detector, ``9 * u.um * (100 * u.AA / u.mm)``, is one).
    fill_fraction : float
        Brightest pixel / full well (the paper: 90 %).
    geometry : {"auto", "bayer", "stacked", "sequential"}
        How the colours sit on the detector (see the module notes); ``auto``: the
        built-in three-layer sensor is ``stacked``, others ``bayer``.
    fit : `~specutils_colorcal.fit.FitOptions`, optional
        The calibrator's fit: its ``model``, ``degree``, ``row_balance``,
        ``flux_knot_spacing`` and ``fit_drift`` are modelled (default
        ``FitOptions()``).
    **deprecated
        The keywords of 0.1 (``well``, ``read_noise``, ``pixel_pitch``,
        ``linear_dispersion``, ``degree``, ``model``, ``row_balance``,
        ``flux_knot_spacing``, ``fit_drift``), with a `DeprecationWarning` naming the
        new spelling. Any other keyword is a `TypeError`.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.fit import FitOptions
    >>> from specutils_colorcal.planner import make_setup
    >>> setup = make_setup([4700, 7000] * u.AA, rows=4, fit=FitOptions(degree=2))
    >>> setup.n_pixels, setup.rows, setup.degree
    (4008, 4, 2)
    """
    if deprecated:
        return make_setup(wavelength_range, **setup_keywords("make_setup", dict(
            lamp=lamp, detector=detector, rows=rows, profile=profile, exposures=exposures,
            n_pixels=n_pixels, dispersion=dispersion, fill_fraction=fill_fraction,
            geometry=geometry, fit=fit, **deprecated)))
    fit = FitOptions() if fit is None else fit
    if not isinstance(fit, FitOptions):
        raise TypeError(f"fit must be FitOptions, got {type(fit).__name__}")
    start, end, n = _pixels(wavelength_range, n_pixels, dispersion)
    if callable(lamp) and not isinstance(lamp, u.Quantity):
        temperature, spectrum = None, lamp
    else:
        temperature = as_quantity(lamp, u.K, "lamp", equivalencies=u.temperature())
        if temperature.size != 1 or not temperature.value > 0:
            raise ValueError(f"lamp must be one temperature > 0 K, got {lamp}")
        temperature, spectrum = temperature.reshape(()), None
    detector = KAI11002 if detector is None else detector
    if not isinstance(detector, Detector):
        raise TypeError(f"detector must be a Detector, got {type(detector).__name__}")
    if geometry not in GEOMETRIES:
        raise ValueError(f"geometry must be one of {GEOMETRIES}, got {geometry!r}")
    return Setup(start=start, end=end, n_pixels=n, temperature=temperature,
                 lamp_spectrum=spectrum, detector=detector,
                 profile=_profile(rows, profile),
                 exposures=positive_float(exposures, "exposures"),
                 fill_fraction=positive_float(fill_fraction, "fill_fraction"),
                 geometry=geometry, fit=fit)
