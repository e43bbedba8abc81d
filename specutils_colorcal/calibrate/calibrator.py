"""`ColorFractionCalibrator`: a broadband exposure on a colour sensor -> λ(x).

A calibration runs in three separate steps, as photutils' PSF photometry does:

1. **prepare** (`specutils_colorcal.calibrate.prepare`): the input - a raw Bayer frame, samples
   already extracted, a sequential-filter observation - becomes the
   `~specutils_colorcal.fit.samples.Samples` every fit takes;
2. **fit** (`specutils_colorcal.fit`): λ(x) and the nuisances, by the one
   damped Gauss-Newton driver;
3. **assemble** (`specutils_colorcal.calibrate.assemble`): the result becomes a
   `~specutils_colorcal.ColorWavelengthSolution`, with the same QA samples, quality
   numbers, provenance and warnings for every path.

Two estimators:

``method="forward"`` (default)
    Every colour sample is modelled at its true position with the flux at each
    position profiled out (`specutils_colorcal.fit.forward`), or modelled as a smooth
    spline (`specutils_colorcal.fit.smooth_flux`), and λ(x) is a smooth model
    (Chebyshev, Legendre or power series of chosen degree, or a cubic spline) fitted
    to all colours jointly by iteratively reweighted least squares with the photon,
    read and ADC noise of each sample. It converges from the reference solution for
    distortions of several Å and reports failure clearly otherwise.
``method="paper"``
    The paper's estimator, for comparison: 2x2 cells treated as one location at the
    cell centre, each colour fraction inverted alone
    (`specutils_colorcal.paper.estimator`), then the smooth model fitted to those
    per-pixel wavelengths. On a real mosaic the colours of a cell sit at different
    wavelengths, which biases it.

The calibrator holds only its configuration - the sensor, the reference, the detector,
the line-spread function, an `~specutils_colorcal.extract.ExtractionOptions` and a
`~specutils_colorcal.fit.FitOptions` -: ``fit`` keeps no state between calls and changes
nothing it is given, so one configured calibrator can serve many frames, threads at once
and Dask workers; each solution's ``quality["warnings"]`` lists the warnings of its own
fit (see the thread-safety section of the calibration docs).
"""

from __future__ import annotations

import copy

import astropy.units as u
import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.warn import attributed_warnings, warn
from .._utils.validation import as_quantity, positive_float
from .assemble import assemble_paper_solution, assemble_solution
from ..detector import Detector
from .failure import diagnose_failure, diagnosed_error
from .diagnostics import (constrained_range_warning, line_fraction, reference_reversed,
                          second_order_reach, second_order_warning, warn_uncharacterised)
from ..exceptions import CalibrationError, ConvergenceError
from ..extract import ExtractionOptions
from ..extract.trace import TraceFit
from ..lamps.continuum import ContinuumLamp
from ..fit.forward import fisher_information, fit_forward
from ..fit.models import (design_matrix, initial_model, model_wavelengths, project_onto,
                          reference_model)
from ..fit.options import FitOptions
from ..fit.sensor_terms import fitted_nuisances, sensor_terms
from ..fit.systematics import sensor_sensitivity
from ..fit.smooth_flux import fisher_information_smooth, fit_smooth_flux
from ..fit.terms import BackgroundLevels, MeasuredOffsets, default_terms, group_factors
from ..paper.estimator import fit_paper_cells
from .pattern_check import POOR_FIT_CHI2, best_pattern, check_pattern, check_stack, stack_text
from ..fit.zero_point import velocity_zero_point, zero_point_sigma
from .prepare import prepare_input
from ..sensor import resolve_sensor
from ..sensor.lsf import FWHM_PER_SIGMA, convolved_response

__all__ = ["ColorFractionCalibrator", "line_fraction", "velocity_zero_point"]

#: The calibrator's keywords of 0.1 that are now fields of the options objects.
_FIT_KEYWORDS = ("method", "degree", "model", "n_knots", "search_range", "row_balance",
                 "max_iterations", "flux", "flux_knot_spacing", "nuisances")
_EXTRACTION_KEYWORDS = ("background_gap", "background_width", "background_smooth", "reject",
                        "rejection_threshold")
_SPELLINGS = {
    **{k: f"fit=FitOptions({k}=...)" for k in _FIT_KEYWORDS},
    **{k: f"extraction=ExtractionOptions({k}=...)" for k in _EXTRACTION_KEYWORDS},
    "nuisance_priors": "fit=FitOptions(nuisances={name: prior, ...})",
    "background": "extraction=ExtractionOptions(background=...); background='fit' is "
                  "extraction=ExtractionOptions(background='none') with "
                  "fit=FitOptions(background_degree=2)",
    "background_degree": "fit=FitOptions(background_degree=...)",
}
#: The calibrator's attributes of 0.1 -> (options attribute, field).
_OLD_ATTRIBUTES = {
    **{k: ("fit_options", k) for k in _FIT_KEYWORDS if k != "model"},
    **{k: ("extraction_options", k) for k in _EXTRACTION_KEYWORDS},
    "model_kind": ("fit_options", "model"),
}


def _has_bayerpat(data) -> bool:
    frames = data if isinstance(data, (list, tuple)) else [data]
    return all((getattr(f, "meta", None) or {}).get("BAYERPAT") is not None for f in frames)


def _options(extraction, fit, deprecated) -> tuple[ExtractionOptions, FitOptions]:
    """The options of a calibrator: those given, with the 0.1 keywords applied."""
    extraction = ExtractionOptions() if extraction is None else extraction
    fit = FitOptions() if fit is None else fit
    if not isinstance(extraction, ExtractionOptions):
        raise TypeError(f"extraction must be ExtractionOptions, got {type(extraction).__name__}")
    if not isinstance(fit, FitOptions):
        raise TypeError(f"fit must be FitOptions, got {type(fit).__name__}")
    if not deprecated:
        return extraction, fit
    old = deprecated_keywords("ColorFractionCalibrator", deprecated, _SPELLINGS)
    fit_changes = {k: old[k] for k in _FIT_KEYWORDS if k in old}
    ex_changes = {k: old[k] for k in _EXTRACTION_KEYWORDS if k in old}
    if "nuisance_priors" in old:
        names = fit_changes.get("nuisances", tuple(fit.nuisances))
        fit_changes["nuisances"] = FitOptions(nuisances=names).nuisances  # names checked
        priors = old["nuisance_priors"]
        if priors is not None and not isinstance(priors, dict):
            raise TypeError(f"nuisance_priors must be a dict, got {type(priors).__name__}")
        fit_changes["nuisances"] = {
            n: (priors or {}).get("crosstalk" if n == "crosstalk-slope" else n)
            for n in fit_changes["nuisances"]}
    background = old.get("background")
    if background == "fit":
        ex_changes["background"] = "none"
        fit_changes["background_degree"] = old.get("background_degree", 2)
    elif background is not None:
        ex_changes["background"] = background
    return extraction.replace(**ex_changes), fit.replace(**fit_changes)


class ColorFractionCalibrator:
    """Wavelength calibration from the colour fractions of a broadband exposure.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
        The sensor's characterised response (or a built-in name / ECSV path).
    reference : `~astropy.units.Quantity` pair, astropy model, or solution
        The nominal solution used as the starting guess: wavelengths at the first and
        last pixel, a model pixel -> Å, or an earlier `ColorWavelengthSolution`.
    detector : `~specutils_colorcal.detector.Detector`, optional
        Gain, read noise and saturation; default from the frame's ``GAIN``,
        ``RDNOISE``, ``SATURATE`` keywords.
    resolution : float, optional
        FWHM of the spectrograph's line-spread function in pixels: the sensor's curves
        are convolved with that Gaussian (in Å through the reference's mean
        dispersion, `specutils_colorcal.sensor.lsf`) before the fit. Default none
        (a second-order effect for smooth curves).
    lamp : `~specutils_colorcal.lamps.ContinuumLamp`, optional
        The broadband lamp: its photon spectrum (default a 3200 K blackbody, a halogen
        lamp), used only by the second-order nuisance ``FitOptions(nuisances=
        ("order2",))``, and the cut-on of an order-blocking filter in its light path
        (which, like the sensor file's ``order_blocking_filter``, removes the second
        order and its warning).
    min_snr : float
        Refuse a frame whose median signal-to-noise per position is lower.
    extraction : `~specutils_colorcal.extract.ExtractionOptions`, optional
        How the colour samples are extracted from a Bayer frame: the window (a
        ``fit`` call's own ``rows``, ``trace``, ... replace it), the background
        sidebands, the outlier rejection. Default ``ExtractionOptions()``.
    fit : `~specutils_colorcal.fit.FitOptions`, optional
        How the solution is fitted: the estimator (``method``: the forward model or
        the paper's, see the module documentation), the λ(x) model, the search range,
        the flux model, the group gains, a fitted background, the sensor nuisances.
        Default ``FitOptions()``.
    **deprecated
        The keywords of 0.1 (``method``, ``degree``, ``model``, ``n_knots``,
        ``search_range``, ``row_balance``, ``max_iterations``, ``flux``,
        ``flux_knot_spacing``, ``background``, ``background_gap``, ``background_width``,
        ``background_smooth``, ``background_degree``, ``reject``,
        ``rejection_threshold``, ``nuisances``, ``nuisance_priors``), now fields of
        ``extraction`` and ``fit``: they still work, with a `DeprecationWarning`
        naming the new spelling. Any other keyword is a `TypeError`.

    Attributes
    ----------
    sensor, reference, detector, resolution, lamp, min_snr :
        As given (the sensor resolved to a `~specutils_colorcal.SensorResponse`).
    extraction_options : `~specutils_colorcal.extract.ExtractionOptions`
    fit_options : `~specutils_colorcal.fit.FitOptions`

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    >>> from specutils_colorcal.fit import FitOptions
    >>> from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> truth = distorted_solutions(1, 1000, seed=2)[0]
    >>> sim = simulate_bayer_frame(sensor, truth, seed=3)
    >>> cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    >>> solution = cal.fit(sim.ccd, rows=sim.trace_rows)
    >>> err = solution.wavelength() - truth
    >>> bool(abs(err).max() < 5 * solution.wavelength_uncertainty().max())
    True

    Every option is a field of one of two objects:

    >>> smooth = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
    ...                                  fit=FitOptions(flux="smooth", degree=4))
    >>> smooth.fit_options.flux, smooth.extraction_options.background
    ('smooth', 'auto')
    """

    def __init__(self, sensor, reference, *, detector: Detector | None = None,
                 resolution: float | None = None, lamp: ContinuumLamp | None = None,
                 min_snr: float = 10.0, extraction: ExtractionOptions | None = None,
                 fit: FitOptions | None = None, **deprecated) -> None:
        self.sensor = resolve_sensor(sensor)
        self.reference = reference
        reference_model(reference, 2)  # validate the form early
        if detector is not None and not isinstance(detector, Detector):
            raise TypeError(f"detector must be a Detector, got {type(detector).__name__}")
        self.detector = detector
        self.resolution = (None if resolution is None
                           else positive_float(resolution, "resolution"))
        if lamp is not None and not isinstance(lamp, ContinuumLamp):
            raise TypeError(f"lamp must be a ContinuumLamp, got {type(lamp).__name__}")
        self.lamp = lamp
        # the curves the second order sees (the LSF at half its width: `_for_frames`)
        self._order2_sensor = self.sensor
        self.min_snr = positive_float(min_snr, "min_snr", allow_zero=True)
        self.extraction_options, self.fit_options = _options(extraction, fit, deprecated)

    def replace(self, **changes) -> ColorFractionCalibrator:
        """A new calibrator with some of the constructor's arguments changed (``sensor``,
        ``reference``, ``detector``, ``resolution``, ``lamp``, ``min_snr``,
        ``extraction``, ``fit``).

        Examples
        --------
        >>> import astropy.units as u
        >>> from specutils_colorcal import ColorFractionCalibrator, FitOptions
        >>> cal = ColorFractionCalibrator("kai11002-like", [4700, 7000] * u.AA)
        >>> cal.replace(fit=FitOptions(degree=5)).fit_options.degree
        5
        """
        now = {"sensor": self.sensor, "reference": self.reference, "detector": self.detector,
               "resolution": self.resolution, "lamp": self.lamp, "min_snr": self.min_snr,
               "extraction": self.extraction_options, "fit": self.fit_options}
        unknown = sorted(set(changes) - set(now))
        if unknown:
            raise TypeError(f"replace() got an unexpected keyword argument {unknown[0]!r}; "
                            f"it takes {', '.join(now)}")
        now.update(changes)
        return ColorFractionCalibrator(now.pop("sensor"), now.pop("reference"), **now)

    def __repr__(self) -> str:
        fit = self.fit_options
        return (f"<ColorFractionCalibrator sensor={self.sensor.name!r} method={fit.method!r} "
                f"model={fit.model!r} degree={fit.degree}>")

    def __getattr__(self, name):
        # the attributes of 0.1, now fields of the options (only reached when missing)
        if name in _OLD_ATTRIBUTES or name in ("background", "background_degree",
                                               "nuisance_priors"):
            options = self.__dict__.get("fit_options"), self.__dict__.get("extraction_options")
            if None not in options:
                fit, extraction = options
                warn(f"ColorFractionCalibrator.{name} is deprecated and will be removed in the "
                     "next release; read it from .fit_options or .extraction_options",
                     DeprecationWarning)
                if name == "background":
                    return "fit" if fit.background_degree is not None else extraction.background
                if name == "background_degree":
                    return 2 if fit.background_degree is None else fit.background_degree
                if name == "nuisance_priors":
                    return fit.nuisance_priors
                where, field = _OLD_ATTRIBUTES[name]
                value = getattr(self.__dict__[where], field)
                return tuple(value) if name == "nuisances" else value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ------------------------------------------------------------------ helpers
    def initial_model(self, n_pixels: int):
        """(starting model, reference model, reference λ at every pixel) for a frame.

        The starting model is the chosen family fitted to the reference; the sensor
        must cover the reference widened by the search range.
        """
        ref = reference_model(self.reference, n_pixels)
        x = np.arange(n_pixels, dtype=float)
        lam_ref = model_wavelengths(ref, x)
        lo, hi = float(lam_ref.min()), float(lam_ref.max())
        if not np.all(np.isfinite(lam_ref)) or lo <= 0:
            raise ValueError("the reference solution gives non-positive or NaN wavelengths")
        span = self.fit_options.search_range.value
        self.sensor.check_covers(lo * u.AA, hi * u.AA, what="reference")
        constrained_range_warning(self.sensor, lo, hi)
        second_order_warning(self.sensor, lo, hi, cut_on=self._order_filter(),
                             fitted="order2" in self.fit_options.nuisances)
        table = self.sensor.wavelength.to_value(u.AA, equivalencies=u.spectral())
        t_lo, t_hi = float(np.min(table)), float(np.max(table))
        if lo - span < t_lo or hi + span > t_hi:
            # A sensor characterised over exactly the reference (characterize --reference)
            # must still be usable: the fit refuses any step outside the table.
            warn(f"the search range (±{span:g} Angstrom around the reference "
                 f"{lo:.1f}-{hi:.1f} Angstrom) reaches beyond the sensor table "
                 f"({t_lo:.1f}-{t_hi:.1f} Angstrom); the search is clipped to the table")
        fit = self.fit_options
        model0 = initial_model(fit.model, fit.model_degree, (0.0, n_pixels - 1.0),
                               n_knots=fit.n_knots)
        return project_onto(model0, x, lam_ref), ref, lam_ref

    @property
    def order_filter_cut_on(self) -> float:
        """The cut-on (Å) of the order-blocking filter declared (sensor file or lamp; the
        redder), 0 without one."""
        return self._order_filter()

    def _order_filter(self) -> float:
        """The cut-on (Å) of the order-blocking filter declared (sensor file or lamp;
        the redder), 0 without one."""
        cuts = [0.0 if self.lamp is None else self.lamp.cut_on_aa]
        if self.sensor.order_filter is not None:
            cuts.append(float(self.sensor.order_filter.to_value(u.AA)))
        return max(cuts)

    def _second_order(self, n_pixels: int):
        """(sensor, lamp, cut-on) of the ``order2`` nuisance, or None when no
        second-order light can reach the frame's range (an order-blocking filter)."""
        lam = model_wavelengths(reference_model(self.reference, n_pixels),
                                np.array([0.0, n_pixels - 1.0]))
        hi = float(np.max(lam)) + self.fit_options.search_range.value
        cut = self._order_filter()
        if second_order_reach(self.sensor, hi, cut) is None:
            return None
        return self._order2_sensor, self.lamp or ContinuumLamp(), cut

    def _terms(self, prepared, log_gain=None) -> tuple:
        """The nuisance terms of a fit: the group gains, and what the options add."""
        samples = prepared.samples
        fit = self.fit_options
        terms = default_terms(samples, prepared.fit_groups, log_gain)
        if fit.background_degree is not None and prepared.mode == "bayer":
            terms = terms + (BackgroundLevels(len(samples.channels), fit.background_degree,
                                              names=samples.channels),)
        names = tuple(fit.nuisances)
        second = self._second_order(prepared.n_dispersion) if "order2" in names else None
        if "order2" in names and second is None:  # an order-blocking filter: no term
            names = tuple(n for n in names if n != "order2")
        terms = terms + sensor_terms(samples, names, fit.nuisance_priors,
                                     tuple(self.sensor.wavelength_range.value),
                                     position=self.sensor.position, second_order=second)
        if samples.offset_modes is not None and samples.offset_modes.shape[0]:
            # the sidebands' estimate, already subtracted: its uncertainty as modes
            terms = terms + (MeasuredOffsets(samples.offset_modes.shape[0]),)
        return terms

    def _for_frames(self, n: int) -> ColorFractionCalibrator:
        """The calibrator that fits frames of ``n`` pixels along the dispersion: this one,
        or (with a ``resolution``) a copy whose sensor is convolved with the line-spread
        function, in Å through the reference's mean dispersion."""
        if self.resolution is None:
            return self
        ref = reference_model(self.reference, n)
        lam = model_wavelengths(ref, np.array([0.0, n - 1.0]))
        dispersion = abs(float(lam[1] - lam[0])) / (n - 1)
        sigma = self.resolution / FWHM_PER_SIGMA * dispersion
        other = copy.copy(self)
        other.resolution = None
        other.sensor = convolved_response(self.sensor, sigma * u.AA)
        if "order2" in self.fit_options.nuisances:
            # the same pixels span half as many Å in the second order
            other._order2_sensor = convolved_response(self.sensor, 0.5 * sigma * u.AA)
        return other

    def _flux_model(self, prepared) -> str:
        # Sequential-filter observations hold every filter at every position.
        return "per-position" if prepared.mode == "sequential" else self.fit_options.flux

    def _prepare(self, data, *, pattern, rows, trace, trace_width, dispersion_axis,
                 fit_drift, check: bool = True):
        """(prepared input, whether the pattern is to be found) of a call's window."""
        traces = None
        if isinstance(trace, (list, tuple)) and trace and \
                all(isinstance(t, TraceFit) for t in trace):  # the trace found in each frame
            traces, trace = list(trace), None
        options = self.extraction_options.with_window(
            pattern=pattern, rows=rows, trace=trace, trace_width=trace_width,
            dispersion_axis=dispersion_axis)
        auto = options.pattern == "auto"
        if auto:  # the frame's pattern first (relabelled below), or any
            options = options.replace(pattern=None if _has_bayerpat(data) else "RGGB")
        fit_drift = self.fit_options.fit_drift if fit_drift is None else fit_drift
        prepared = prepare_input(self, data, options, traces=traces, fit_drift=fit_drift,
                                 check=check)
        return prepared, auto

    # ------------------------------------------------------------------ fitting
    @attributed_warnings
    def fit(self, data, *, pattern: str | None = None, rows=None, trace=None,
            trace_width: int | None = None, dispersion_axis: int | None = None,
            source: str | None = None, fit_drift: bool | None = None):
        """Fit the wavelength solution of a broadband exposure.

        Parameters
        ----------
        data : `~astropy.nddata.CCDData`, `~specutils_colorcal.extract.ExtractedColors`, \
a sequence of them, or `~specutils_colorcal.sequential.SequentialFilterObservation`
            The raw mosaic (after bias, dark and flat) or samples already extracted;
            several exposures of one set-up, fitted jointly into one solution (the
            flux free per frame and position: lamp flicker; each frame's own noise
            model); or monochrome frames through filters inserted in turn
            (sequential-filter mode; the sensor is then the filter set and only
            ``rows``, ``dispersion_axis``, ``source`` and ``fit_drift`` apply).
        pattern : str, optional
            CFA pattern of ``data[0, 0]``; default the extraction options' (by default
            the frame's ``BAYERPAT``, with its offsets and ``ROWORDER``). ``"auto"``: the
            best-fitting of the four patterns (a warning when it is not ``BAYERPAT``'s).
            A fit that fails or fits poorly tries the other patterns and raises
            `~specutils_colorcal.calibrate.pattern_check.PatternMismatchError` naming the
            one that fits; the calibrator never switches pattern silently.
        rows, trace, trace_width :
            This frame's cross-dispersion window, replacing the extraction options'
            (see `~specutils_colorcal.extract.ExtractionOptions`): fixed rows, a trace to
            follow, or - with neither - the trace is found and followed. For a sequence
            of frames ``trace`` may be a sequence of
            `~specutils_colorcal.extract.trace.TraceFit`, the trace found in each.
        dispersion_axis : int, optional
            1 (columns) or 0; default the extraction options' (1).
        source : str, optional
            Name of the input (file) recorded in the solution's meta.
        fit_drift : bool, optional
            Sequential-filter mode only: fit one lamp-drift factor per exposure jointly
            with λ(x); default the fit options' (True); False fixes them at 1.

        Returns
        -------
        `~specutils_colorcal.ColorWavelengthSolution`
            Its ``quality["warnings"]`` lists the messages of the
            `~specutils_colorcal.exceptions.ColorCalWarning` s of this fit, which are
            also issued (once each, when the fit returns or raises) in the calling thread.

        Raises
        ------
        CalibrationError
            Frame too faint (the SNR found is reported), no usable pixels, no
            wavelength information, no convergence (`ConvergenceError`), or colours
            that fit another CFA pattern
            (`~specutils_colorcal.calibrate.pattern_check.PatternMismatchError`).
        """
        warn_uncharacterised(self.sensor)  # once per process: absolute λ of a built-in curve
        prepared, auto = self._prepare(data, pattern=pattern, rows=rows, trace=trace,
                                       trace_width=trace_width,
                                       dispersion_axis=dispersion_axis, fit_drift=fit_drift)
        # the line-spread function convolves the sensor, not the samples: one extraction
        frame = getattr(data, "data", None) if np.ndim(getattr(data, "data", None)) == 2 else None
        return self._for_frames(prepared.n_dispersion)._fit_prepared(prepared, auto, source,
                                                                     frame)

    def _fit_prepared(self, prepared, auto: bool, source, frame=None):
        """The solution of a prepared input (`fit` after the extraction; ``frame``: the
        raw 2-D frame, for the diagnosis of a failure)."""
        fit = self.fit_options
        model0, ref_model, lam_ref = self.initial_model(prepared.n_dispersion)
        if fit.method == "paper":
            if prepared.mode != "bayer":
                raise CalibrationError(f"method={fit.method!r} has no sequential-filter "
                                       "form; use method='forward'")
            cells = fit_paper_cells(prepared.samples, self.sensor, model0, ref_model,
                                    n_dispersion=prepared.n_dispersion,
                                    search_range=fit.search_range)
            return assemble_paper_solution(self, prepared, cells, ref_model, source)
        flux_model = self._flux_model(prepared)
        built = {}  # the nuisance terms of each input fitted, built once

        def terms_of(candidate):
            if id(candidate) not in built:
                built[id(candidate)] = (candidate, self._terms(candidate))
            return built[id(candidate)][1]

        def run(candidate):
            return self._run(candidate, model0, lam_ref, flux_model, terms_of(candidate))

        if auto and prepared.mode == "bayer":
            prepared, result = self._auto_pattern(prepared, run, lam_ref, frame)
        else:
            result = self._checked_run(prepared, run, lam_ref, frame)
        terms = terms_of(prepared)
        sensitivity = sensor_sensitivity(prepared.samples, self.sensor, result.model,
                                         result.nuisance, terms, result.flux)
        return assemble_solution(self, prepared, result, ref_model, source,
                                 flux_model=flux_model, sensitivity=sensitivity,
                                 nuisances=fitted_nuisances(result, terms))

    def _auto_pattern(self, prepared, run, lam_ref, frame=None):
        """The best-fitting pattern's (prepared, result), with a warning when it is not
        the frame's declared one. When no pattern fits, a frame whose colours run the
        other way than the reference is told so (the hint "reverse the reference" of
        `_check_reversed`, not "no CFA pattern fits"), and so is a cause the frame shows
        (`~specutils_colorcal.calibrate.failure`)."""
        try:
            trial = best_pattern(prepared, self, run)
        except CalibrationError as exc:
            cause = exc.__cause__
            if isinstance(cause, ConvergenceError):
                self._check_reversed(prepared, lam_ref, cause)
                if len(prepared.frames) == 1:
                    found = diagnose_failure(self, prepared, frame)
                    if found:
                        raise diagnosed_error(cause, found) from None
            raise
        declared = prepared.frames[0][0]
        if declared.pattern_source.startswith("BAYERPAT") and trial.pattern != declared.pattern:
            warn(f"{declared.pattern_source} but the colours fit {trial.pattern} at "
                 f"data[0, 0] (pattern='auto'): the solution uses {trial.pattern}; fix "
                 "BAYERPAT, ROWORDER or the Bayer offsets of the frames")
        return trial.prepared, trial.result

    def _checked_run(self, prepared, run, lam_ref, frame=None):
        """The fit, with the other CFA patterns and the mirrored reference tried when it
        fails or fits poorly (`~specutils_colorcal.calibrate.pattern_check`), and a
        failure's cause diagnosed (`~specutils_colorcal.calibrate.failure`; ``frame``:
        the raw 2-D frame, if one was given)."""
        bayer = prepared.mode == "bayer" and bool(prepared.frames)
        try:
            result = run(prepared)
        except CalibrationError as exc:
            if bayer:
                check_pattern(prepared, self, run, np.inf)
            if isinstance(exc, ConvergenceError):
                self._check_reversed(prepared, lam_ref, exc)
            if bayer and len(prepared.frames) > 1:
                found = stack_text(check_stack(prepared, self, run))
                if isinstance(exc, ConvergenceError):
                    raise ConvergenceError(f"{exc}. {found}", params=exc.params,
                                           model=exc.model, iterations=exc.iterations) from None
                raise CalibrationError(f"{exc}. {found}") from exc
            if isinstance(exc, ConvergenceError) and bayer:
                # the frame diagnosed before any advice (calibrate.failure)
                raise diagnosed_error(exc, diagnose_failure(self, prepared, frame)) from None
            raise
        if bayer and result.reduced_chi2 > POOR_FIT_CHI2:
            check_pattern(prepared, self, run, float(result.reduced_chi2))
        return result

    def _check_reversed(self, prepared, lam_ref, exc) -> None:
        if reference_reversed(prepared.samples, self.sensor, lam_ref):
            way = "increases" if lam_ref[-1] < lam_ref[0] else "decreases"
            raise ConvergenceError(
                f"{exc}. The colours say the wavelength {way} along the dispersion axis, "
                "the opposite of the reference: reverse the reference (wavelengths "
                f"{lam_ref[-1]:g},{lam_ref[0]:g} at the first and last pixel instead of "
                f"{lam_ref[0]:g},{lam_ref[-1]:g}) or flip the frame", params=exc.params,
                model=exc.model, iterations=exc.iterations) from None

    def _run(self, prepared, model0, lam_ref, flux_model, terms):
        samples = prepared.samples
        fit = self.fit_options
        kwargs = dict(reference_wavelength=lam_ref[samples.x.astype(int)],
                      search_range=fit.search_range.value,
                      max_iterations=fit.max_iterations, terms=terms)
        if flux_model == "smooth":
            return fit_smooth_flux(samples, self.sensor, model0,
                                   knot_spacing=fit.flux_knot_spacing, **kwargs)
        return fit_forward(samples, self.sensor, model0, **kwargs)

    # ------------------------------------------------------------------ error budget
    def cramer_rao_bound(self, expected, true_wavelength, *, rows=None, trace=None,
                         trace_width: int | None = None, dispersion_axis: int | None = None,
                         pattern: str | None = None, fit_drift: bool | None = None,
                         drift=None) -> dict:
        """The Cramér-Rao bound of this calibrator's model for a noise-free input.

        Parameters
        ----------
        expected : `~astropy.nddata.CCDData` or \
`~specutils_colorcal.sequential.SequentialFilterObservation`
            The frame's *expected* counts (e.g. ``simulate_bayer_frame(noise=False)``),
            or noise-free filter frames (with the lamp-drift nuisances).
        true_wavelength : `~astropy.units.Quantity`
            The true λ at every pixel along the dispersion.
        rows, trace, trace_width, dispersion_axis, pattern :
            As for `fit`.
        fit_drift : bool, optional
            Sequential-filter mode: include the drift nuisances (default the fit
            options').
        drift : mapping or sequence of float, optional
            Sequential-filter mode: the true drift factors (default 1).

        Returns
        -------
        dict
            ``rv_zero_point``: bound on the velocity zero point (m/s, the quantity
            `ColorWavelengthSolution.rv_precision` estimates), ``wavelength``: bound on
            λ at every pixel (Å), ``covariance``: of the model parameters; for a
            sequential-filter observation also ``drift_sigma`` (filter -> bound on the
            relative factor).
        """
        prepared, _ = self._prepare(expected, pattern=pattern, rows=rows, trace=trace,
                                    trace_width=trace_width, dispersion_axis=dispersion_axis,
                                    fit_drift=fit_drift, check=False)
        return self._for_frames(prepared.n_dispersion)._bound(prepared, true_wavelength, drift)

    def _bound(self, prepared, true_wavelength, drift) -> dict:
        """`cramer_rao_bound` of a prepared input."""
        n = prepared.n_dispersion
        model0, _, _ = self.initial_model(n)
        lam_true = as_quantity(true_wavelength, u.AA, "true_wavelength").value
        if lam_true.shape != (n,):
            raise ValueError(f"true_wavelength has shape {lam_true.shape}; the input has {n} "
                             "pixels along the dispersion")
        x_all = np.arange(n, dtype=float)
        truth = project_onto(model0, x_all, lam_true)
        samples = prepared.samples
        log_gain = None
        if prepared.mode == "sequential":
            factors = group_factors(drift, prepared.group_names)
            log_gain = np.log(factors / factors[0])
        terms = self._terms(prepared, log_gain)
        if self._flux_model(prepared) == "smooth":
            info = fisher_information_smooth(samples, self.sensor, truth, terms=terms,
                                             knot_spacing=self.fit_options.flux_knot_spacing)
        else:
            info = fisher_information(samples, self.sensor, truth, terms=terms)
        full = np.linalg.inv(info)
        p = design_matrix(truth, [0.0]).shape[1]
        cov = full[:p, :p]
        B_all = design_matrix(truth, x_all)
        lam = model_wavelengths(truth, x_all)
        sigma_lam = np.sqrt(np.einsum("ij,jk,ik->i", B_all, cov, B_all))
        out = {"rv_zero_point": zero_point_sigma(B_all, lam, cov),
               "wavelength": sigma_lam * u.AA, "covariance": cov}
        if prepared.mode == "sequential":
            out["drift_sigma"] = {name: 0.0 for name in prepared.group_names}
            if prepared.fit_groups:
                for i, name in enumerate(prepared.group_names[1:]):
                    out["drift_sigma"][name] = float(np.sqrt(full[p + i, p + i]))
        return out
