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

The calibrator holds only its configuration: ``fit`` keeps no state between calls, so
one configured calibrator can serve many frames (and threads, and Dask workers).
"""

from __future__ import annotations

import copy
from typing import Literal

import astropy.units as u
import numpy as np

from .._utils.warn import warn
from .._utils.validation import as_quantity, positive_float, positive_int
from .assemble import assemble_paper_solution, assemble_solution
from ..detector import Detector
from .diagnostics import constrained_range_warning, line_fraction, reference_reversed
from ..exceptions import CalibrationError, ConvergenceError
from ..fit.forward import fisher_information, fit_forward
from ..fit.models import (KINDS, design_matrix, initial_model, model_wavelengths, project_onto,
                          reference_model)
from ..fit.sensor_terms import check_nuisances, fitted_nuisances, sensor_terms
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

Method = Literal["forward", "paper"]
FluxModel = Literal["per-position", "smooth"]
RowBalance = Literal["auto", "fit", "fixed"]
BackgroundMode = Literal["auto", "sidebands", "fit", "none"]

METHODS: tuple[str, ...] = ("forward", "paper")
FLUX_MODELS: tuple[str, ...] = ("per-position", "smooth")
ROW_BALANCES: tuple[str, ...] = ("auto", "fit", "fixed")
BACKGROUND_MODES: tuple[str, ...] = ("auto", "sidebands", "fit", "none")


def _has_bayerpat(data) -> bool:
    frames = data if isinstance(data, (list, tuple)) else [data]
    return all((getattr(f, "meta", None) or {}).get("BAYERPAT") is not None for f in frames)


def _choice(value, allowed, name: str) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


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
    method : {"forward", "paper"}
        Estimator (see the module documentation).
    degree : int
        Degree of the polynomial λ(x) (for ``model="spline"``: the spline degree).
    model : {"chebyshev", "legendre", "polynomial", "spline"}
        Family of λ(x).
    n_knots : int, optional
        Interior knots of the spline.
    search_range : `~astropy.units.Quantity`
        How far from the reference the solution may move.
    row_balance : {"auto", "fit", "fixed"}
        Whether to fit the relative weight of the two colour rows of the trace
        (needed only for traces narrower than ~2 pixels RMS, where the two rows sample
        the profile differently); ``auto`` fits it only then.
    min_snr : float
        Refuse a frame whose median signal-to-noise per position is lower.
    max_iterations : int
        Iterations of the fit before it is declared not converged.
    flux : {"per-position", "smooth"}
        How the lamp's unknown flux along the dispersion is handled. ``per-position``
        (default) leaves it free at every position: nothing about the lamp is
        assumed, so flux structure of any shape (absorption lines of the sky or the
        Sun included) cannot bias λ. ``smooth`` models log flux as a cubic spline
        with knots every ``flux_knot_spacing`` pixels
        (`specutils_colorcal.fit.smooth_flux`), which lets neighbouring positions
        compare all colours: for a continuum lamp about 30 % lower zero-point error,
        but biased by flux structure narrower than the knot spacing.
    flux_knot_spacing : float
        Knot spacing (pixels) of the smooth flux model. (Sequential-filter
        observations hold every filter at every position and always use
        ``per-position``.)
    background : {"auto", "sidebands", "fit", "none"}
        The background under the trace (a residual bias offset, scattered light):
        ``sidebands`` measures it per colour in rows on both sides of the trace window
        and subtracts it, its variance carried into the noise model
        (`specutils_colorcal.extract.background`); ``fit`` fits an additive level per
        colour, a polynomial of degree ``background_degree`` along the dispersion, with
        the solution (for frames without room for sidebands); ``auto`` (default) uses
        sidebands when the frame has the rows for them, else nothing.
    background_gap, background_width : int, optional
        Rows between the trace window and each sideband (default: the sidebands start
        6 profile widths from the trace) and rows per sideband (default: as many as
        there is room for, up to 256).
    background_smooth : int
        Knot spacing (columns) of the sideband background's spline along the dispersion.
    background_degree : int
        Degree of the fitted background's polynomial (``background="fit"``).
    reject : bool
        Reject outlying pixels (cosmic rays, hot pixels) against the local
        cross-dispersion profile, per colour row (optimal-extraction style).
    rejection_threshold : float
        The rejection threshold in sigma.
    nuisances : sequence of {"gain", "tilt", "shift", "crosstalk"}
        Sensor nuisances fitted with the solution, each with a Gaussian prior and
        marginalised into its covariance (`specutils_colorcal.fit.sensor_terms`): a
        relative gain per channel, its linear change across the sensor table, a
        wavelength shift per sensor curve, the nearest-neighbour crosstalk fraction
        (Bayer frames). Their fitted values and
        sigmas are in the solution's `nuisances
        <specutils_colorcal.ColorWavelengthSolution.nuisances>`. Default none.
    nuisance_priors : dict, optional
        1-sigma priors replacing the defaults (``gain`` 0.02 in log gain, ``tilt``
        0.02, ``shift`` 0.5 Å, ``crosstalk`` 0.05); a shift prior may be a Quantity.
    resolution : float, optional
        FWHM of the spectrograph's line-spread function in pixels: the sensor's curves
        are convolved with that Gaussian (in Å through the reference's mean
        dispersion, `specutils_colorcal.sensor.lsf`) before the fit. Default none
        (a second-order effect for smooth curves).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    >>> from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> truth = distorted_solutions(1, 1000, seed=2)[0]
    >>> sim = simulate_bayer_frame(sensor, truth, seed=3)
    >>> cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    >>> solution = cal.fit(sim.ccd, rows=sim.trace_rows)
    >>> err = solution.wavelength() - truth
    >>> bool(abs(err).max() < 5 * solution.wavelength_uncertainty().max())
    True
    """

    def __init__(self, sensor, reference, *, detector: Detector | None = None,
                 method: Method = "forward", degree: int = 3, model: str = "chebyshev",
                 n_knots: int | None = None, search_range=50 * u.AA,
                 row_balance: RowBalance = "auto", min_snr: float = 10.0,
                 max_iterations: int = 50, flux: FluxModel = "per-position",
                 flux_knot_spacing: float = 16.0, background: BackgroundMode = "auto",
                 background_gap: int | None = None, background_width: int | None = None,
                 background_smooth: int = 512, background_degree: int = 2,
                 reject: bool = True, rejection_threshold: float = 5.0,
                 nuisances=(), nuisance_priors: dict | None = None,
                 resolution: float | None = None) -> None:
        self.sensor = resolve_sensor(sensor)
        self.reference = reference
        reference_model(reference, 2)  # validate the form early
        if detector is not None and not isinstance(detector, Detector):
            raise TypeError(f"detector must be a Detector, got {type(detector).__name__}")
        self.detector = detector
        self.method = _choice(method, METHODS, "method")
        self.degree = positive_int(degree, "degree", minimum=1)
        self.model_kind = _choice(model, KINDS, "model")
        self.n_knots = n_knots
        self.search_range = as_quantity(search_range, u.AA, "search_range")
        self.row_balance = _choice(row_balance, ROW_BALANCES, "row_balance")
        self.min_snr = positive_float(min_snr, "min_snr", allow_zero=True)
        self.max_iterations = positive_int(max_iterations, "max_iterations")
        self.flux = _choice(flux, FLUX_MODELS, "flux")
        self.flux_knot_spacing = positive_float(flux_knot_spacing, "flux_knot_spacing")
        self.background = _choice(background, BACKGROUND_MODES, "background")
        self.background_gap = (None if background_gap is None
                               else positive_int(background_gap, "background_gap", minimum=0))
        self.background_width = (None if background_width is None else
                                 positive_int(background_width, "background_width", minimum=4))
        self.background_smooth = positive_int(background_smooth, "background_smooth")
        self.background_degree = positive_int(background_degree, "background_degree",
                                              minimum=0)
        if not isinstance(reject, (bool, np.bool_)):
            raise TypeError(f"reject must be True or False, got {reject!r}")
        self.reject = bool(reject)
        self.rejection_threshold = positive_float(rejection_threshold, "rejection_threshold")
        self.nuisances, self.nuisance_priors = check_nuisances(nuisances, nuisance_priors)
        self.resolution = (None if resolution is None
                           else positive_float(resolution, "resolution"))

    def __repr__(self) -> str:
        return (f"<ColorFractionCalibrator sensor={self.sensor.name!r} method={self.method!r} "
                f"model={self.model_kind!r} degree={self.degree}>")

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
        span = self.search_range.value
        self.sensor.check_covers(lo * u.AA, hi * u.AA, what="reference")
        constrained_range_warning(self.sensor, lo, hi)
        table = self.sensor.wavelength.to_value(u.AA, equivalencies=u.spectral())
        t_lo, t_hi = float(np.min(table)), float(np.max(table))
        if lo - span < t_lo or hi + span > t_hi:
            # A sensor characterised over exactly the reference (characterize --reference)
            # must still be usable: the fit refuses any step outside the table.
            warn(f"the search range (±{span:g} Angstrom around the reference "
                 f"{lo:.1f}-{hi:.1f} Angstrom) reaches beyond the sensor table "
                 f"({t_lo:.1f}-{t_hi:.1f} Angstrom); the search is clipped to the table")
        degree = 3 if self.model_kind == "spline" else self.degree
        model0 = initial_model(self.model_kind, degree, (0.0, n_pixels - 1.0),
                               n_knots=self.n_knots)
        return project_onto(model0, x, lam_ref), ref, lam_ref

    def _terms(self, prepared, log_gain=None) -> tuple:
        """The nuisance terms of a fit: the group gains, and what the options add."""
        samples = prepared.samples
        terms = default_terms(samples, prepared.fit_groups, log_gain)
        if self.background == "fit" and prepared.mode == "bayer":
            terms = terms + (BackgroundLevels(len(samples.channels), self.background_degree,
                                              names=samples.channels),)
        terms = terms + sensor_terms(samples, self.nuisances, self.nuisance_priors,
                                     tuple(self.sensor.wavelength_range.value))
        if samples.offset_modes is not None and samples.offset_modes.shape[0]:
            # the sidebands' estimate, already subtracted: its uncertainty as modes
            terms = terms + (MeasuredOffsets(samples.offset_modes.shape[0]),)
        return terms

    def _with_lsf(self, n: int) -> ColorFractionCalibrator:
        """A copy whose sensor is convolved with the line-spread function (and no
        ``resolution`` left to apply), for ``n`` pixels along the dispersion."""
        ref = reference_model(self.reference, n)
        lam = model_wavelengths(ref, np.array([0.0, n - 1.0]))
        dispersion = abs(float(lam[1] - lam[0])) / (n - 1)
        sigma = self.resolution / FWHM_PER_SIGMA * dispersion
        other = copy.copy(self)
        other.resolution = None
        other.sensor = convolved_response(self.sensor, sigma * u.AA)
        return other

    def _flux_model(self, prepared) -> str:
        # Sequential-filter observations hold every filter at every position.
        return "per-position" if prepared.mode == "sequential" else self.flux

    # ------------------------------------------------------------------ fitting
    def fit(self, data, *, pattern: str | None = None, rows=None, trace=None,
            trace_width: int | None = None, dispersion_axis: int = 1,
            source: str | None = None, fit_drift: bool = True):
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
            CFA pattern of ``data[0, 0]``; default the frame's ``BAYERPAT`` (with its
            offsets and ``ROWORDER``). ``"auto"``: the best-fitting of the four patterns
            (a warning when it is not ``BAYERPAT``'s). A fit that fails or fits poorly
            tries the other patterns and raises
            `~specutils_colorcal.calibrate.pattern_check.PatternMismatchError` naming the one that
            fits; the calibrator never switches pattern silently.
        rows, trace, trace_width :
            Cross-dispersion window (see `~specutils_colorcal.extract.extract_colors`):
            fixed rows, a trace to follow, or - with neither - the trace is found and
            followed.
        dispersion_axis : int
            1 (columns, default) or 0.
        source : str, optional
            Name of the input (file) recorded in the solution's meta.
        fit_drift : bool
            Sequential-filter mode only: fit one lamp-drift factor per exposure
            jointly with λ(x) (default); False fixes them at 1.

        Returns
        -------
        `~specutils_colorcal.ColorWavelengthSolution`

        Raises
        ------
        CalibrationError
            Frame too faint (the SNR found is reported), no usable pixels, no
            wavelength information, no convergence (`ConvergenceError`), or colours
            that fit another CFA pattern
            (`~specutils_colorcal.calibrate.pattern_check.PatternMismatchError`).
        """
        auto = isinstance(pattern, str) and pattern.strip().lower() == "auto"
        if auto:
            pattern = None if _has_bayerpat(data) else "RGGB"  # relabelled below
        prepared = prepare_input(self, data, pattern=pattern, rows=rows, trace=trace,
                                 trace_width=trace_width, dispersion_axis=dispersion_axis,
                                 fit_drift=fit_drift)
        if self.resolution is not None:  # the same fit with the convolved sensor
            return self._with_lsf(prepared.n_dispersion).fit(
                data, pattern="auto" if auto else pattern, rows=rows, trace=trace,
                trace_width=trace_width, dispersion_axis=dispersion_axis, source=source,
                fit_drift=fit_drift)
        model0, ref_model, lam_ref = self.initial_model(prepared.n_dispersion)
        if self.method == "paper":
            if prepared.mode != "bayer":
                raise CalibrationError(f"method={self.method!r} has no sequential-filter "
                                       "form; use method='forward'")
            cells = fit_paper_cells(prepared.samples, self.sensor, model0, ref_model,
                                    n_dispersion=prepared.n_dispersion,
                                    search_range=self.search_range)
            return assemble_paper_solution(self, prepared, cells, ref_model, source)
        flux_model = self._flux_model(prepared)

        def run(candidate):
            return self._run(candidate, model0, lam_ref, flux_model)

        if auto and prepared.mode == "bayer":
            prepared, result = self._auto_pattern(prepared, run)
        else:
            result = self._checked_run(prepared, run, lam_ref)
        sensitivity = sensor_sensitivity(prepared.samples, self.sensor, result.model,
                                         result.nuisance, self._terms(prepared), result.flux)
        return assemble_solution(self, prepared, result, ref_model, source,
                                 flux_model=flux_model, sensitivity=sensitivity,
                                 nuisances=fitted_nuisances(result, self._terms(prepared)))

    def _auto_pattern(self, prepared, run):
        """The best-fitting pattern's (prepared, result), with a warning when it is not
        the frame's declared one."""
        trial = best_pattern(prepared, self, run)
        declared = prepared.frames[0][0]
        if declared.pattern_source.startswith("BAYERPAT") and trial.pattern != declared.pattern:
            warn(f"{declared.pattern_source} but the colours fit {trial.pattern} at "
                 f"data[0, 0] (pattern='auto'): the solution uses {trial.pattern}; fix "
                 "BAYERPAT, ROWORDER or the Bayer offsets of the frames")
        return trial.prepared, trial.result

    def _checked_run(self, prepared, run, lam_ref):
        """The fit, with the other CFA patterns and the mirrored reference tried when it
        fails or fits poorly (`~specutils_colorcal.calibrate.pattern_check`)."""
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
            if isinstance(exc, ConvergenceError):
                if bayer and self.background != "fit" and all(
                        ex.background.get("method") == "none" for ex, _, _ in prepared.frames):
                    raise ConvergenceError(
                        f"{exc}. No background was subtracted (background="
                        f"{self.background!r}; the frame has no room for sidebands beside "
                        "the trace window, or they were turned off): a frame that still "
                        "holds an offset (bias or dark not subtracted, scattered light) "
                        "fails like this; subtract them (--bias, --dark), give rows that "
                        "leave sidebands, or fit the offset (background='fit', "
                        "--background fit)", params=exc.params, model=exc.model,
                        iterations=exc.iterations) from None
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

    def _run(self, prepared, model0, lam_ref, flux_model):
        samples = prepared.samples
        kwargs = dict(reference_wavelength=lam_ref[samples.x.astype(int)],
                      search_range=self.search_range.value,
                      max_iterations=self.max_iterations,
                      terms=self._terms(prepared))
        if flux_model == "smooth":
            return fit_smooth_flux(samples, self.sensor, model0,
                                   knot_spacing=self.flux_knot_spacing, **kwargs)
        return fit_forward(samples, self.sensor, model0, **kwargs)

    # ------------------------------------------------------------------ error budget
    def cramer_rao_bound(self, expected, true_wavelength, *, rows=None, trace=None,
                         trace_width: int | None = None, dispersion_axis: int = 1,
                         pattern: str | None = None, fit_drift: bool = True,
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
        fit_drift : bool
            Sequential-filter mode: include the drift nuisances (default).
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
        prepared = prepare_input(self, expected, pattern=pattern, rows=rows, trace=trace,
                                 trace_width=trace_width, dispersion_axis=dispersion_axis,
                                 fit_drift=fit_drift, check=False)
        n = prepared.n_dispersion
        if self.resolution is not None:
            return self._with_lsf(n).cramer_rao_bound(
                expected, true_wavelength, rows=rows, trace=trace, trace_width=trace_width,
                dispersion_axis=dispersion_axis, pattern=pattern, fit_drift=fit_drift,
                drift=drift)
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
                                             knot_spacing=self.flux_knot_spacing)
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
